//! Dive-log throughput: small messages (depth) written to and read back from `log.mcap`, one core.
//!
//! `cargo bench -p inspecsub-io --bench log_throughput`; criterion reports elements per second
//! (messages/s). The goal of issue 2 is ≥ 500 000 messages/s each way.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use inspecsub_io::log::{DiveReader, DiveWriter};
use types::{Depth, DiveInfo, Geodetic, Message};

const N: u64 = 200_000;

fn info() -> DiveInfo {
    DiveInfo {
        origin: Geodetic {
            latitude_deg: 41.35,
            longitude_deg: 0.14,
            height_m: 95.0,
        },
        start_unix_s: 1_338_465_600.0,
        description: "bench".into(),
        simulated: true,
    }
}

fn depth(i: u64) -> Message {
    Message::Depth(Depth {
        time: i as f64 * 0.01,
        depth_m: 20.0 + (i % 1000) as f64 * 1e-3,
        variance_m2: 4e-4,
    })
}

fn write_log(dir: &std::path::Path) {
    let mut w = DiveWriter::create(dir, &info()).unwrap();
    for i in 0..N {
        w.write(&depth(i)).unwrap();
    }
    w.finish().unwrap();
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let mut g = c.benchmark_group("dive_log");
    g.throughput(Throughput::Elements(N));
    g.sample_size(10);
    g.bench_function("write_depth", |b| b.iter(|| write_log(dir.path())));
    write_log(dir.path());
    g.bench_function("read_depth_time_order", |b| {
        b.iter(|| {
            let reader = DiveReader::open(dir.path()).unwrap();
            let n = reader.messages().unwrap().filter(|m| m.is_ok()).count();
            assert_eq!(n as u64, N);
        })
    });
    g.bench_function("read_depth_file_order", |b| {
        b.iter(|| {
            let reader = DiveReader::open(dir.path()).unwrap();
            let n = reader
                .messages_in_file_order()
                .unwrap()
                .filter(|m| m.is_ok())
                .count();
            assert_eq!(n as u64, N);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
