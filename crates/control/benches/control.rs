//! Closed-loop speed (simulator + control, no camera) and the cost of one control cycle.

extern crate inspecsub_control as control;

#[path = "../tests/support/mod.rs"]
mod support;

use criterion::{Criterion, criterion_group, criterion_main};
use sim::{ScenarioConfig, VehicleState};
use std::time::Duration;

fn scenario() -> ScenarioConfig {
    let mut cfg = ScenarioConfig::preset("mequinenza").unwrap();
    cfg.world.area = sim::world::Area {
        north_min_m: -3.0,
        east_min_m: -3.0,
        north_len_m: 12.0,
        east_len_m: 9.0,
    };
    cfg.world.cell_m = 0.02;
    cfg.camera.enabled = false;
    cfg.faults.clear();
    cfg
}

const HOLD: &str = "mission \"hold\" {\n  parallel any {\n    KeepDepth(depth_m = 24)\n    KeepHeading(heading_deg = 30)\n    wait 600\n  }\n}\n";

fn closed_loop(c: &mut Criterion) {
    let cfg = scenario();
    let seabed = sim::build_seabed(&cfg).unwrap();
    let mut g = c.benchmark_group("closed_loop");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    // 60 s of dive per iteration: real-time factor = 60 s / measured time.
    g.bench_function("60s_keep_depth_no_camera", |b| {
        b.iter(|| {
            support::fly(
                &cfg,
                &seabed,
                VehicleState::at_rest([1.0, 0.0, 23.0], 0.0),
                HOLD,
                control::Mode::Autonomous,
                60.0,
            )
        })
    });
    g.finish();
}

/// One control cycle alone: the sensors' messages of 0.1 s are recorded once, then replayed into a
/// warmed-up control system so only the cycle is timed.
fn one_cycle(c: &mut Criterion) {
    use control::{Actuators, ControlSystem, OperatorScript, Sensors};
    struct Replay(Vec<types::Message>);
    impl Sensors for Replay {
        fn read(&mut self, now: f64, out: &mut Vec<types::Message>) {
            for m in &self.0 {
                let mut m = m.clone();
                *m.time_mut() = now - 0.05;
                out.push(m);
            }
        }
    }
    impl Actuators for Replay {
        fn thrusters(&mut self, _: &types::ThrusterSetpoints) {}
        fn camera(&mut self, _: f64, _: bool, _: f64) {}
    }
    let cfg = scenario();
    let seabed = sim::build_seabed(&cfg).unwrap();
    let (_, net, _) = mission::load(HOLD, &mission::Catalogue::ictineu()).unwrap();
    let mut sys = ControlSystem::new(
        control::simulation::control_config(&cfg),
        Some(net),
        control::Mode::Autonomous,
        OperatorScript::default(),
    )
    .unwrap();
    let mut plant =
        control::simulation::SimPlant::new(&cfg, &seabed, VehicleState::at_rest([1.0, 0.0, 23.0], 0.0));
    let mut k = 1u64;
    let mut last = Vec::new();
    while k < 300 {
        let now = k as f64 * 0.1;
        last.clear();
        plant.read(now, &mut last);
        let mut replay = Replay(last.clone());
        sys.cycle(now, &mut replay, &mut |_| {});
        k += 1;
    }
    // Depth, heading and DVL of one cycle, the typical load.
    let mut replay = Replay(
        last.into_iter()
            .filter(|m| {
                matches!(
                    m,
                    types::Message::Depth(_)
                        | types::Message::Heading(_)
                        | types::Message::Dvl(_)
                        | types::Message::Altitude(_)
                )
            })
            .collect(),
    );
    c.bench_function("one_control_cycle", |b| {
        b.iter(|| {
            let now = k as f64 * 0.1;
            k += 1;
            sys.cycle(now, &mut replay, &mut |_| {})
        })
    });
}

criterion_group!(benches, closed_loop, one_cycle);
criterion_main!(benches);
