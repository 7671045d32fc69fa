//! SURF's feature positions against the simulator's exact projections: do the images themselves carry a
//! bias of the mosaic's scale?
//!
//! For pairs of images `GAP` apart along the dive (every third pair after the descent, 40 at most), the
//! features of both are detected on the prepared images (undistorted, normalised) and matched as the
//! registration matches them. Each feature of A is cast from A's TRUE camera (`DIVE/truth/trajectory.csv`)
//! onto the TRUE bottom (`DIVE/scenario.toml`) and projected into B's true camera; matches within 2 px
//! of that prediction are kept (the rest are false matches). Prints the measured parallax over the
//! true one per image axis (1 when the features sit where the geometry puts them; below 1 shrinks the
//! baselines the bundle adjustment recovers) and the residual's mean and slope against the position in
//! B (a position-dependent bias: vignetting, the lights' fall-off).
//!
//! `studies feature-truth DIVE [GAP]` after `inspecsub mosaic DIVE`
//! (it takes the images and their times from `mosaic.json`).

use anyhow::Context;
use mosaic::features::{Surf, Undistorter, load_gray};
use mosaic::pose::CameraPose;
use mosaic::register::PreparedImage;
use nalgebra::Vector3;
use std::path::PathBuf;

use crate::common::{dive_files, truth_poses};

/// The options of `studies feature-truth`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dive folder.
    dive: PathBuf,
    /// Images between the two of a pair.
    #[arg(default_value_t = 1)]
    gap: usize,
}

/// Measures SURF's matched positions against the true projections and prints the figures.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (dive, gap) = (args.dive, args.gap);
    let report = dive_files::read_report(&dive)?;
    let camera = dive_files::read_camera(&dive)?;
    let truth = truth_poses::TruthPoses::read(&dive)?;
    let scen = dive.join("scenario.toml");
    let cfg = sim::ScenarioConfig::load(&scen).with_context(|| scen.display().to_string())?;
    let seabed = sim::build_seabed(&cfg).with_context(|| format!("{}: the bottom", scen.display()))?;
    let placements = &report
        .registration
        .as_ref()
        .context("mosaic.json has no registration")?
        .placements;
    let rcfg = mosaic::RegisterConfig::default();
    let und = Undistorter::new(&camera);
    let surf = Surf::new(rcfg.surf.clone());
    let (fx, fy, cx, cy) = (camera.fx, camera.fy, camera.cx, camera.cy);
    let pose = |t: f64| {
        truth
            .at(t)
            .map(|p| CameraPose::from_vehicle(&camera, p[0], p[1], p[2], p[3], p[4], p[5]))
    };
    let prepare = |f: &std::path::Path| -> anyhow::Result<PreparedImage> {
        let raw = load_gray(f).with_context(|| f.display().to_string())?;
        PreparedImage::new(&raw, Some(&und), &surf, &rcfg).with_context(|| f.display().to_string())
    };
    // Σ measured·true and Σ true² of the parallax per axis; (position in B from the principal point,
    // residual) per kept match.
    let (mut s_mt, mut s_tt) = ([0.0f64; 2], [0.0f64; 2]);
    let mut resid: Vec<([f64; 2], [f64; 2])> = Vec::new();
    let mut pairs = 0;
    for i in (0..placements.len().saturating_sub(gap)).step_by(3) {
        let (a, b) = (&placements[i], &placements[i + gap]);
        // After the descent, and only images taken one after another (no gap in the sequence).
        if a.time < 20.0 || b.time - a.time > 0.6 * gap as f64 {
            continue;
        }
        let (Some(pa), Some(pb)) = (pose(a.time), pose(b.time)) else {
            continue;
        };
        let (ia, ib) = (prepare(&a.file)?, prepare(&b.file)?);
        let ca = Vector3::from(pa.centre);
        for m in mosaic::matching::match_features(&ia.features, &ib.features, None, &rcfg.matching) {
            let (ka, kb) = (&ia.features.keypoints[m.a], &ib.features.keypoints[m.b]);
            let dir = pa.r_wc * Vector3::new((ka.x - cx) / fx, (ka.y - cy) / fy, 1.0);
            let Some(hit) = seabed.intersect_ray(&ca, &dir, 5.0) else {
                continue;
            };
            let xc = pb.r_wc.transpose() * (ca + dir * hit.t - Vector3::from(pb.centre));
            let predicted = [fx * xc.x / xc.z + cx, fy * xc.y / xc.z + cy];
            let r = [kb.x - predicted[0], kb.y - predicted[1]];
            if xc.z <= 0.0 || r[0].hypot(r[1]) > 2.0 {
                continue;
            }
            for k in 0..2 {
                let measured = [kb.x - ka.x, kb.y - ka.y][k];
                let true_p = [predicted[0] - ka.x, predicted[1] - ka.y][k];
                s_mt[k] += measured * true_p;
                s_tt[k] += true_p * true_p;
            }
            resid.push(([kb.x - cx, kb.y - cy], r));
        }
        pairs += 1;
        if pairs >= 40 {
            break;
        }
    }
    if resid.is_empty() {
        anyhow::bail!("{}: no pair of images with matches to measure", dive.display());
    }
    println!(
        "{pairs} pairs {gap} apart, {} matches within 2 px of the true projection",
        resid.len()
    );
    println!(
        "parallax measured / true: u {:.5}, v {:.5}",
        s_mt[0] / s_tt[0].max(1e-12),
        s_mt[1] / s_tt[1].max(1e-12)
    );
    let n = resid.len() as f64;
    for (k, axis) in ["u", "v"].iter().enumerate() {
        let mx = resid.iter().map(|r| r.0[k]).sum::<f64>() / n;
        let my = resid.iter().map(|r| r.1[k]).sum::<f64>() / n;
        let sxy: f64 = resid.iter().map(|r| (r.0[k] - mx) * (r.1[k] - my)).sum();
        let sxx: f64 = resid.iter().map(|r| (r.0[k] - mx).powi(2)).sum();
        println!(
            "residual along {axis}: mean {my:+.3} px, slope against the position {:+.6} px per px",
            sxy / sxx.max(1e-12)
        );
    }
    Ok(())
}
