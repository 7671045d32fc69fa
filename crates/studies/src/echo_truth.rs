//! The echosounder model of the bundle adjustment against the simulator's true bottom: what bias of the
//! scale the modelled first return carries.
//!
//! The adjustment's scale comes from each image's sounding: the echosounder reports the nearest bottom
//! in its beam (the first return), and the adjustment models it on a quadric fitted to the tie points
//! around the beam ([`bundle::modelled_first_return`]). Here, at every image of a simulated dive, from
//! the true vehicle pose:
//! - the true first return, on 331 rays through the beam (denser than the simulator's own 19);
//! - the simulator's sounding without its noise (`Echosounder::true_range`);
//! - the model on the true bottom, sampled where the mosaic's tie points lie (their horizontal place,
//!   less the mosaic's absolute offset, at the true height): the model's own bias, free of the tie
//!   points' noise;
//! - the model on the tie points as the adjustment left them, moved by the offset, in the true pose's
//!   frame.
//!
//! A first return modelled longer than the truth makes the adjustment pull the bottom towards the
//! camera, and every length of the mosaic shrinks by the same fraction of the camera's height.
//!
//! `studies echo-truth DIVE [--offset NORTH EAST] [--each]` after
//! `inspecsub mosaic DIVE` (the offset: `geometry_truth`'s absolute offset, mosaic − truth; `--each`: a
//! line per sounding).

use anyhow::Context;
use mosaic::bundle;
use nalgebra::{Rotation3, Vector3};
use std::path::PathBuf;

use crate::common::{dive_files, ties, truth_poses};

fn summary(name: &str, v: &mut [f64]) {
    if v.is_empty() {
        println!("{name}: none");
        return;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    v.sort_by(f64::total_cmp);
    let q = |f: f64| v[((v.len() - 1) as f64 * f) as usize] * 1000.0;
    println!(
        "{name}: {} soundings, mean {:+.2} mm, median {:+.2}, RMS {:.2}, p5 {:+.2}, p95 {:+.2} mm",
        v.len(),
        mean * 1000.0,
        q(0.5),
        rms * 1000.0,
        q(0.05),
        q(0.95)
    );
}

/// The options of `studies echo-truth`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dive folder.
    dive: PathBuf,
    /// The mosaic's absolute offset (mosaic − truth, `geometry-truth` prints it), m.
    #[arg(long, num_args = 2, value_names = ["NORTH", "EAST"], allow_negative_numbers = true)]
    offset: Option<Vec<f64>>,
    /// A line per sounding.
    #[arg(long)]
    each: bool,
}

/// Compares the modelled first return with the true one at every image and prints the figures.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (dive, each) = (args.dive, args.each);
    let offset = args.offset.map_or([0.0; 2], |o| [o[0], o[1]]);
    let scen = dive.join("scenario.toml");
    let cfg = sim::ScenarioConfig::load(&scen).with_context(|| scen.display().to_string())?;
    let seabed = sim::build_seabed(&cfg).with_context(|| format!("{}: the bottom", scen.display()))?;
    let report = dive_files::read_report(&dive)?;
    let placements = &report
        .registration
        .as_ref()
        .context("mosaic.json has no registration")?
        .placements;
    let traj = truth_poses::TruthPoses::read(&dive)?;
    let tie_points = ties::read_ties(&dive.join("mosaic-ties.csv"))?;
    let echo_cfg = cfg.sensors.echosounder.clone();
    let beam = echo_cfg.beam_width_deg;
    let echo = sim::sensors::Echosounder::new(echo_cfg.clone(), 0);
    let half = 0.5 * beam.to_radians();
    // Tie points by 5 cm bins for the search around each beam.
    let bin = 0.05;
    let mut grid: std::collections::HashMap<(i64, i64), Vec<[f64; 3]>> = Default::default();
    for t in &tie_points {
        let p = [
            t.position[0] - offset[0],
            t.position[1] - offset[1],
            t.position[2],
        ];
        grid.entry(((p[0] / bin).floor() as i64, (p[1] / bin).floor() as i64))
            .or_default()
            .push(p);
    }
    let (mut sim_err, mut model_true, mut model_ties) = (Vec::new(), Vec::new(), Vec::new());
    for pl in placements {
        let Some(eta) = traj.at(pl.time) else {
            continue;
        };
        let truth = sim::VehicleTruth {
            time: pl.time,
            eta,
            nu: [0.0; 6],
        };
        let rot: Rotation3<f64> = truth.rotation();
        let origin = truth.position();
        let mut dense = f64::INFINITY;
        for ring in 0..=10 {
            let n = if ring == 0 { 1 } else { 6 * ring };
            let al = half * ring as f64 / 10.0;
            for j in 0..n {
                let az = std::f64::consts::TAU * j as f64 / n as f64;
                let d = Vector3::new(al.sin() * az.cos(), al.sin() * az.sin(), al.cos());
                if let Some(r) = sim::relief::ray_cast(&seabed, origin, rot * d, echo_cfg.max_range_m) {
                    dense = dense.min(r);
                }
            }
        }
        if !dense.is_finite() {
            continue;
        }
        if let Some(r) = echo.true_range(&truth, &seabed) {
            sim_err.push(r - dense);
        }
        // Points around the beam's footprint.
        let reach = dense * (1.5 * half).tan() + bin;
        let (cn, ce) = ((origin.x / bin).floor() as i64, (origin.y / bin).floor() as i64);
        let nb = (reach / bin).ceil() as i64 + 1;
        let (mut on_truth, mut as_tied) = (Vec::new(), Vec::new());
        for i in -nb..=nb {
            for j in -nb..=nb {
                for p in grid.get(&(cn + i, ce + j)).into_iter().flatten() {
                    let h = seabed.height_at(p[0], p[1]);
                    on_truth.push(rot.inverse() * (Vector3::new(p[0], p[1], h) - origin));
                    as_tied.push(rot.inverse() * (Vector3::new(p[0], p[1], p[2]) - origin));
                }
            }
        }
        let on_truth = bundle::modelled_first_return(&on_truth, beam);
        let as_tied = bundle::modelled_first_return(&as_tied, beam);
        model_true.extend(on_truth.map(|r| r - dense));
        model_ties.extend(as_tied.map(|r| r - dense));
        if each {
            let mm = |r: Option<f64>| r.map_or("-".to_string(), |r| format!("{:+.1}", (r - dense) * 1000.0));
            println!(
                "{} t {:.1} N {:+.2} E {:+.2}: first return {dense:.3} m; model on the true bottom {} mm, as adjusted {} mm",
                pl.file.display(),
                pl.time,
                origin.x,
                origin.y,
                mm(on_truth),
                mm(as_tied)
            );
        }
    }
    println!(
        "{}: {} placements, beam {beam}°, errors against the true first return (331 rays):",
        dive.display(),
        placements.len()
    );
    summary("simulator's sounding (19 rays, no noise)", &mut sim_err);
    summary("model on the true bottom at the tie points", &mut model_true);
    summary("model on the tie points as adjusted", &mut model_ties);
    Ok(())
}
