//! Simulates a preset into a folder and prints the wall time: the speed measurement of issue 3
//! (`cargo run --release -p inspecsub-sim --example simulate -- mequinenza /tmp/DIVE [duration_s [nocamera]]`).

use inspecsub_sim as sim;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let preset = args.get(1).map_or("mequinenza", String::as_str);
    let out = std::path::PathBuf::from(args.get(2).map_or("/tmp/inspecsub-sim-example", String::as_str));
    let mut cfg = sim::ScenarioConfig::preset(preset)?;
    if let Some(d) = args.get(3) {
        cfg.duration_s = d.parse()?;
    }
    // `nocamera`: time the dynamics, sensors and log alone.
    if args.get(4).is_some_and(|a| a == "nocamera") {
        cfg.camera.enabled = false;
        cfg.truth.orthophoto = false;
    }
    let start = Instant::now();
    let mut marks = Vec::new();
    let s = sim::run_scenario(&cfg, &out, &mut |p| {
        marks.push((p.stage, start.elapsed().as_secs_f64()))
    })?;
    let wall = start.elapsed().as_secs_f64();
    let world = marks
        .iter()
        .find(|m| m.0 == sim::Stage::Dive)
        .map_or(0.0, |m| m.1);
    let truth = marks
        .iter()
        .find(|m| m.0 == sim::Stage::Truth)
        .map_or(wall, |m| m.1);
    println!(
        "{preset}: {:.0} s dive, {} messages, {} images in {wall:.1} s ({:.0}× real time): seabed {world:.1} s, dive {:.1} s, truth {:.1} s",
        cfg.duration_s,
        s.log.message_count,
        s.images,
        cfg.duration_s / wall,
        truth - world,
        wall - truth
    );
    Ok(())
}
