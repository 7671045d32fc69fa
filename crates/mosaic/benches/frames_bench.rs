//! Time per real frame, end to end: every georeferenced frame folder under a root (default the shared
//! ACFR runs, `shared/data/underwater/acfr/`) mosaicked as `inspecsub mosaic --frames DIR` does — the
//! library's `pipeline::run` at the frames' own resolution, colour, the lens self-calibrated — with the
//! wall and CPU time per frame (issue 23's target: 1.5 s per 1360 × 1024 frame on 2 cores).
//!
//! `cargo bench -p inspecsub-mosaic --bench frames_bench [-- ROOT] [--threads N]`. Without the data it
//! says so and ends: a bare `cargo bench --workspace` must run anywhere.

#[path = "common/cpu_time.rs"]
#[allow(dead_code)] // the criterion measurement is not used: this bench times whole runs
mod cpu_time;
use cpu_time::cpu_seconds;
use inspecsub_mosaic as mosaic;
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let mut root = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/underwater/acfr"
    ));
    let mut threads = 2;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--threads" => threads = args.next().and_then(|v| v.parse().ok()).unwrap_or(threads),
            // Criterion-style flags cargo passes to every bench.
            "--bench" => {}
            other if !other.starts_with('-') => root = PathBuf::from(other),
            _ => {}
        }
    }
    let Ok(entries) = std::fs::read_dir(&root) else {
        println!("frames_bench: no frame folders at {} (skipped)", root.display());
        return;
    };
    let mut runs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    runs.sort();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    let out_root = std::env::temp_dir().join(format!("inspecsub-frames-bench-{}", std::process::id()));
    println!(
        "run          frames  size        wall s  CPU s  wall s/frame  CPU s/frame  ({threads} threads)"
    );
    let (mut frames_all, mut wall_all, mut cpu_all) = (0usize, 0.0, 0.0);
    for run in &runs {
        let prior = mosaic::inputs::FramePrior::default();
        let inputs = match mosaic::inputs::frames_inputs(run, &prior) {
            Ok(i) => i,
            Err(e) => {
                println!("{}: not a frame folder ({e})", run.display());
                continue;
            }
        };
        let config = mosaic::pipeline::MosaicConfig::default();
        let out = out_root
            .join(run.file_name().unwrap_or_default())
            .join("mosaic.tif");
        let (t0, c0) = (Instant::now(), cpu_seconds());
        let result =
            pool.install(|| mosaic::pipeline::run(&inputs, &config, &out, &mut mosaic::pipeline::Quiet));
        let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
        if let Err(e) = result {
            println!("{}: failed: {e}", run.display());
            continue;
        }
        let n = inputs.poses.len();
        println!(
            "{:<12} {n:>6}  {}×{}  {wall:>7.2}  {cpu:>5.2}  {:>12.2}  {:>11.2}",
            run.file_name().unwrap_or_default().to_string_lossy(),
            inputs.camera.width,
            inputs.camera.height,
            wall / n as f64,
            cpu / n as f64
        );
        (frames_all, wall_all, cpu_all) = (frames_all + n, wall_all + wall, cpu_all + cpu);
    }
    if frames_all > 0 {
        println!(
            "all          {frames_all:>6}              {wall_all:>7.2}  {cpu_all:>5.2}  {:>12.2}  {:>11.2}  load {}",
            wall_all / frames_all as f64,
            cpu_all / frames_all as f64,
            std::fs::read_to_string("/proc/loadavg")
                .unwrap_or_default()
                .trim()
        );
    }
    let _ = std::fs::remove_dir_all(&out_root);
}
