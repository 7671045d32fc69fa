//! Throughput of the navigator: EKF predict + update steps per second, the navigator on a dive, and
//! RTS-smoothing a 1-hour dive with 10 Hz output.
//!
//! `cargo bench -p inspecsub-nav --bench nav`
//!
//! Every benchmark runs twice: `wall/…` in wall-clock time (criterion's default) and `cpu/…` in the CPU
//! time of the benchmarking thread (Linux `/proc/thread-self/schedstat`), which is the one-core figure
//! on a machine that other jobs share: wall time there also counts the time the core spent elsewhere.
//! The scheduler may account CPU time in ticks of a few milliseconds, so every measured routine runs
//! for tens of milliseconds or more and samples are flat (the same iteration count each).

#[path = "../tests/nav_tests/common/mod.rs"]
mod common;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use inspecsub_nav as nav;
use nalgebra::{Matrix3, Vector3};
use nav::ekf::Block;
use nav::model::{BX, FilterMatrix, FilterVector, NavModel, ProcessModel, U, V, W, X, Y, Z};
use nav::{NavConfig, Navigator, ProcessNoise};
use std::hint::black_box;

/// CPU time of the calling thread, ns, as the scheduler accounts it.
struct ThreadCpuTime;

static WALL: WallTime = WallTime;

fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .expect("/proc/thread-self/schedstat (Linux) is needed for the cpu/ benchmarks")
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns().saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        // Nanoseconds, like wall time.
        WALL.formatter()
    }
}

/// Predict + update steps per iteration of the step benchmarks.
const STEPS: u64 = 20_000;

fn start() -> (FilterVector, FilterMatrix) {
    let mut x = FilterVector::zeros();
    x[Z] = 25.0;
    x[3] = 0.3;
    x[U] = 0.3;
    (x, FilterMatrix::identity() * 0.1)
}

fn ekf_steps<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    let model = NavModel::new([0.02; 4], ProcessNoise::Continuous, [0.3, 0.3, 1.0], 30.0);
    let dvl = Block::direct(
        Vector3::new(0.3, 0.01, 0.0),
        [U, V, W],
        Matrix3::new(1e-4, 2e-5, 0.0, 2e-5, 1e-4, 1e-5, 0.0, 1e-5, 4e-5),
    );
    let fix = Block {
        also: Some([BX, BX + 1, BX + 2]),
        ..Block::direct(
            Vector3::new(0.1, -0.2, 25.0),
            [X, Y, Z],
            Matrix3::new(0.25, 0.02, 0.0, 0.02, 0.25, 0.0, 0.0, 0.0, 0.1),
        )
    };
    let mut g = c.benchmark_group(format!("{clock}/ekf"));
    g.sampling_mode(SamplingMode::Flat);
    g.sample_size(20);
    g.throughput(Throughput::Elements(STEPS));
    for (name, block, dt) in [("DVL", &dvl, 0.2), ("USBL fix with fix error", &fix, 1.5)] {
        g.bench_function(format!("predict+update {name}"), |b| {
            b.iter(|| {
                let (mut x, mut p) = start();
                for _ in 0..STEPS {
                    model.propagate_in_place(&mut x, &mut p, dt);
                    black_box(block.update(&mut x, &mut p, f64::INFINITY));
                }
                black_box(x)
            })
        });
    }
    // The same through the navigator (history, gating, bookkeeping) on a synthetic dive.
    let dive = common::generate(&common::SynthConfig {
        duration_s: 3600.0,
        ..Default::default()
    });
    g.sample_size(10);
    g.throughput(Throughput::Elements(dive.messages.len() as u64));
    g.bench_function("Navigator::feed, 1-hour dive", |b| {
        b.iter(|| {
            let mut n = Navigator::new(NavConfig::default());
            for m in &dive.messages {
                let _ = black_box(n.feed(m));
            }
            black_box(n.report())
        })
    });
    g.finish();
}

fn smoothing<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    let dive = common::generate(&common::SynthConfig {
        duration_s: 3600.0,
        ..Default::default()
    });
    let times = common::grid(3600.0, 10.0);
    let mut nav = Navigator::recording(NavConfig::default());
    let mut next = 0;
    for m in &dive.messages {
        while nav.is_initialised() && next < times.len() && times[next] < m.time() {
            let _ = nav.mark_epoch(times[next]);
            next += 1;
        }
        let _ = nav.feed(m);
    }
    let model = nav.model().clone();
    let (_, track) = nav.finish();
    let track = track.unwrap();
    let mut g = c.benchmark_group(format!("{clock}/smoother"));
    g.sampling_mode(SamplingMode::Flat);
    g.sample_size(10);
    g.throughput(Throughput::Elements(track.len() as u64));
    g.bench_function("RTS, 1-hour dive (10 Hz output + every sensor step)", |b| {
        b.iter(|| black_box(nav::smoother::rts(&model, &track)))
    });
    g.finish();
}

fn wall(c: &mut Criterion) {
    ekf_steps(c, "wall");
    smoothing(c, "wall");
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    ekf_steps(c, "cpu");
    smoothing(c, "cpu");
}

criterion_group!(wall_time, wall);
criterion_group! {
    name = cpu_time;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_time, cpu_time);
