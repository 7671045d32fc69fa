//! The time of the multiview count's per-frame shell detection (`multiview::detect_in_frame`) on a dive's
//! frames: wall time and the process's CPU time per frame on one thread (rayon limited to one), the figure
//! that does not depend on the machine's load.
//!
//! `studies frame-detect DIVE [--frames N] [--bands LO,HI[,LO,HI…]] [--scales-per-octave S]` on a dive
//! folder with `images/` and `camera.toml` (e.g. from `inspecsub demo --out DIR`).

use anyhow::Context;
use std::path::PathBuf;
use targets::TargetConfig;
use targets::multiview::{FramePose, RANGE_BANDS, detect_in_frame};

use crate::common::cpu_seconds;

/// The options of `studies frame-detect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dive folder.
    dive: PathBuf,
    /// Frames timed, spread evenly over the dive's images.
    #[arg(long, default_value_t = 12)]
    frames: usize,
    /// Range bands from the camera, m, as `lo,hi` pairs (default: the count's own bands).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    bands: Vec<f64>,
    /// Scales per octave of the detector.
    #[arg(long, default_value_t = 3)]
    scales_per_octave: usize,
}

/// Detects the shells in `--frames` of the dive's frames and prints the time per frame.
pub fn run(args: Args) -> anyhow::Result<()> {
    rayon::ThreadPoolBuilder::new().num_threads(1).build_global().ok();
    let dive = dive_io::DiveFolder::new(&args.dive);
    let camera = dive.camera()?;
    let images = dive.images_dir();
    let mut files: Vec<_> = std::fs::read_dir(&images)
        .with_context(|| images.display().to_string())?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    files.sort();
    let n = args.frames;
    let step = (files.len() / n.max(1)).max(1);
    if !args.bands.len().is_multiple_of(2) {
        anyhow::bail!("--bands: {} values, not lo,hi pairs", args.bands.len());
    }
    let bands: Vec<[f64; 2]> = if args.bands.is_empty() {
        RANGE_BANDS.to_vec()
    } else {
        args.bands.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
    };
    let cfg = TargetConfig {
        scales_per_octave: args.scales_per_octave,
        ..TargetConfig::default()
    };
    let pose = FramePose::level(0.0, [0.0, 0.0, 24.0], 0.0);
    let (mut wall, mut cpu, mut count, mut dets) = (0.0, 0.0, 0usize, 0usize);
    for f in files.iter().step_by(step).take(n) {
        let img = image::open(f)
            .with_context(|| f.display().to_string())?
            .into_luma8();
        let gray: Vec<f32> = img.as_raw().iter().map(|&v| f32::from(v)).collect();
        let (t0, c0) = (std::time::Instant::now(), cpu_seconds());
        let d =
            detect_in_frame(&gray, &camera, &pose, &cfg, &bands).with_context(|| f.display().to_string())?;
        wall += t0.elapsed().as_secs_f64();
        cpu += cpu_seconds() - c0;
        count += 1;
        dets += d.len();
    }
    println!(
        "frame_detect: {count} frames, {dets} detections; per frame {:.3} s wall, {:.3} s process CPU",
        wall / count.max(1) as f64,
        cpu / count.max(1) as f64
    );
    Ok(())
}
