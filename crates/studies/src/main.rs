//! `studies`: programs that measure a dive's products against the simulator's truth, one subcommand
//! each. They are not benchmarks (they time nothing that a regression would show, and each needs a dive
//! folder made by `inspecsub simulate` + `inspecsub mosaic`), so they live here rather than in
//! `benches/`, where a bare `cargo bench` runs every program it finds.
//!
//! `cargo run --release -p inspecsub-studies -- <study> DIVE [options]`; `RUST_LOG=debug` shows the
//! libraries' diagnostics (the truth check's coarse search and median test).

mod common;
mod echo_truth;
mod feature_truth;
mod frame_detect;
mod geometry_floor;
mod geometry_rays;
mod geometry_truth;
mod nav_consistency;
mod relief_truth;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "studies",
    about = "Measure a dive's products against the simulator's truth"
)]
struct Cli {
    #[command(subcommand)]
    study: Study,
}

#[derive(Subcommand)]
enum Study {
    /// The mosaic's geometry against the truth orthophoto (the "Mosaic geometry" measure).
    GeometryTruth(geometry_truth::Args),
    /// The floor of a planar (or relief-ortho) mosaic from the true cameras, against the truth.
    GeometryFloor(geometry_floor::Args),
    /// The ortho-mosaic's geometric error ray by ray, from the true cameras onto the true bottom.
    GeometryRays(geometry_rays::Args),
    /// The tie points' height map against the true bottom.
    ReliefTruth(relief_truth::Args),
    /// The bundle adjustment's echosounder model against the true first return.
    EchoTruth(echo_truth::Args),
    /// SURF's matched positions against the true projections.
    FeatureTruth(feature_truth::Args),
    /// The time of the multiview count's per-frame shell detection on a dive's frames.
    FrameDetect(frame_detect::Args),
    /// The navigator's NEES, RMSE and 3σ containment over many simulated dives with faults.
    NavConsistency(nav_consistency::Args),
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let (name, result) = match Cli::parse().study {
        Study::GeometryTruth(a) => ("geometry_truth", geometry_truth::run(a)),
        Study::GeometryFloor(a) => ("geometry_floor", geometry_floor::run(a)),
        Study::GeometryRays(a) => ("geometry_rays", geometry_rays::run(a)),
        Study::ReliefTruth(a) => ("relief_truth", relief_truth::run(a)),
        Study::EchoTruth(a) => ("echo_truth", echo_truth::run(a)),
        Study::FeatureTruth(a) => ("feature_truth", feature_truth::run(a)),
        Study::FrameDetect(a) => ("frame_detect", frame_detect::run(a)),
        Study::NavConsistency(a) => ("nav_consistency", nav_consistency::run(a)),
    };
    if let Err(e) = result {
        eprintln!("{name}: {e:#}");
        std::process::exit(1);
    }
}
