//! Time of the multiview count's per-frame shell detection (`multiview::detect_in_frame`) on a dive's
//! frames: `FRAME_DETECT_DIVE=DIR cargo bench -p inspecsub-targets --bench frame_detect`
//! (`FRAME_DETECT_N`, default 12 frames spread over the dive). Reports wall time and the process's CPU
//! time per frame on one thread (rayon limited to one), the figure that does not depend on the load.

use inspecsub_targets::TargetConfig;
use inspecsub_targets::multiview::{FramePose, RANGE_BANDS, detect_in_frame};

/// CPU time of the whole process (the detection runs on rayon's one worker thread), s.
fn process_cpu_s() -> f64 {
    // SAFETY: an all-zero rusage is a valid value for the call to overwrite.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid rusage for the call to write.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

fn main() {
    let Ok(dive) = std::env::var("FRAME_DETECT_DIVE") else {
        eprintln!("frame_detect: set FRAME_DETECT_DIVE=DIR (a dive folder with images/ and camera.toml)");
        return;
    };
    let n: usize = std::env::var("FRAME_DETECT_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(12);
    rayon::ThreadPoolBuilder::new().num_threads(1).build_global().ok();
    let dive = dive_io::DiveFolder::new(dive);
    let camera = dive.camera().expect("camera.toml");
    let mut files: Vec<_> = std::fs::read_dir(dive.images_dir())
        .expect("images/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    files.sort();
    let step = (files.len() / n.max(1)).max(1);
    // `FRAME_DETECT_BANDS=lo,hi[,lo,hi…]` ranges from the camera (m), `FRAME_DETECT_SPO` scales per octave.
    let bands: Vec<[f64; 2]> = std::env::var("FRAME_DETECT_BANDS").map_or(RANGE_BANDS.to_vec(), |v| {
        let x: Vec<f64> = v.split(',').filter_map(|s| s.parse().ok()).collect();
        x.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
    });
    let cfg = TargetConfig {
        scales_per_octave: std::env::var("FRAME_DETECT_SPO")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(3),
        ..TargetConfig::default()
    };
    let pose = FramePose::level(0.0, [0.0, 0.0, 24.0], 0.0);
    let (mut wall, mut cpu, mut count, mut dets) = (0.0, 0.0, 0usize, 0usize);
    for f in files.iter().step_by(step).take(n) {
        let img = image::open(f).expect("image").into_luma8();
        let gray: Vec<f32> = img.as_raw().iter().map(|&v| f32::from(v)).collect();
        let (t0, c0) = (std::time::Instant::now(), process_cpu_s());
        let d = detect_in_frame(&gray, &camera, &pose, &cfg, &bands).expect("detect");
        wall += t0.elapsed().as_secs_f64();
        cpu += process_cpu_s() - c0;
        count += 1;
        dets += d.len();
    }
    println!(
        "frame_detect: {count} frames, {dets} detections; per frame {:.3} s wall, {:.3} s process CPU",
        wall / count.max(1) as f64,
        cpu / count.max(1) as f64
    );
}
