//! The whole mosaic pipeline on N synthetic images, stage by stage: features → consecutive pairs →
//! global alignment → non-consecutive candidates (spatial grid) → loop pairs → re-alignment → blend →
//! GeoTIFF + preview + JSON, exactly as `inspecsub mosaic` runs it: both call [`mosaic::pipeline::run`]
//! with the default configuration.
//!
//! The survey is a lawn-mower of legs of `--leg` images (0.4 m apart along a leg, legs 1.0 m apart,
//! altitude ≈ 1.5 m with the paper's 768 × 576 camera: 69% overlap along, 42% across), so N only adds legs
//! and every image keeps the same number of neighbours: the time per image should not grow with N. The
//! bottom is procedural value noise (non-periodic, every scale from 6 mm to 10 cm), viewed through known
//! tilted poses with lens distortion, two spots, a veil and sensor noise; the navigation is the truth plus a
//! correlated error of ≈ 10 cm and 0.6°. Images are rendered once into a cache folder in the temp directory
//! (the first N of one 2,000-image survey, so runs of different N share them) and are not timed.
//!
//! Reports wall and process CPU time (all threads, `CLOCK_PROCESS_CPUTIME_ID`) per stage and per image, the
//! load average, the peak RSS, and the registration's error against the truth.
//!
//! `cargo bench -p inspecsub-mosaic --bench pipeline_bench -- [N] [--threads T] [--leg L] [--resolution M]`
//! (defaults: N 50, 2 threads, legs of 25 images, the median ground sampling distance). N 50 keeps a bare
//! `cargo bench --workspace` to minutes; the time per image is the figure to compare, and it holds at
//! larger N (`-- 300`) because every image keeps the same neighbours.

use inspecsub_mosaic as mosaic;
use mosaic::inputs::MosaicInputs;
use mosaic::pipeline::{Event, MosaicConfig, Observer, Stage};
use mosaic::register::{PoseInput, camera_matrix, nav_similarity};
use nalgebra::Matrix3;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

#[path = "common/cpu_time.rs"]
#[allow(dead_code)]
mod cpu_time;
use cpu_time::cpu_seconds;

/// Images of the survey whose first N every run uses.
const SURVEY: usize = 2000;
const ALONG_M: f64 = 0.4;
const ACROSS_M: f64 = 1.0;
const ALTITUDE_M: f64 = 1.5;

fn hash(mut x: u64) -> u64 {
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
    x ^ (x >> 33)
}

/// Uniform in [−1, 1) from integer coordinates.
fn lattice(ix: i64, iy: i64, octave: u64) -> f64 {
    let h =
        hash((ix as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (iy as u64).rotate_left(29) ^ octave << 58);
    (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Reflectance of the bottom at (north, east), about 0.5 ± 0.15: value noise over five octaves.
fn albedo(n: f64, e: f64) -> f64 {
    let mut s = 0.0;
    for (o, (wave, weight)) in [
        (0.006, 0.6),
        (0.012, 0.8),
        (0.024, 1.0),
        (0.048, 1.0),
        (0.096, 0.8),
    ]
    .into_iter()
    .enumerate()
    {
        let (x, y) = (n / wave, e / wave);
        let (fx, fy) = (x.floor(), y.floor());
        let (ix, iy) = (fx as i64, fy as i64);
        let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
        let (tx, ty) = (smooth(x - fx), smooth(y - fy));
        let o = o as u64;
        let a = lattice(ix, iy, o) + tx * (lattice(ix + 1, iy, o) - lattice(ix, iy, o));
        let b = lattice(ix, iy + 1, o) + tx * (lattice(ix + 1, iy + 1, o) - lattice(ix, iy + 1, o));
        s += weight * (a + ty * (b - a));
    }
    (0.5 + 0.28 * s).clamp(0.0, 1.0)
}

/// Standard-normal-like noise from a hash (sum of four uniforms, σ = 1).
fn noise(seed: u64) -> f64 {
    let h = hash(seed);
    let u = |k: u32| ((h >> (16 * k)) & 0xffff) as f64 / 65536.0;
    (u(0) + u(1) + u(2) + u(3) - 2.0) * 3.0f64.sqrt()
}

/// An AR(1) sequence with standard deviation `sigma` and correlation `rho` from one image to the next.
fn ar1(len: usize, sigma: f64, rho: f64, seed: u64) -> Vec<f64> {
    let mut v = Vec::with_capacity(len);
    let mut x = sigma * noise(seed);
    for k in 0..len {
        v.push(x);
        x = rho * x + sigma * (1.0 - rho * rho).sqrt() * noise(seed ^ (k as u64 + 1) << 20);
    }
    v
}

struct Shot {
    truth: Matrix3<f64>,
    pose: PoseInput,
}

/// The survey: truth placements (normalised camera → {W}) and the navigation's poses.
fn survey(camera: &types::CameraModel, leg: usize, dir: &Path) -> Vec<Shot> {
    let (dn, de, dyaw) = (
        ar1(SURVEY, 0.1, 0.98, 11),
        ar1(SURVEY, 0.1, 0.98, 12),
        ar1(SURVEY, 0.01, 0.95, 13),
    );
    (0..SURVEY)
        .map(|k| {
            let (l, s) = (k / leg, k % leg);
            let forward = l % 2 == 0;
            let along = if forward { s } else { leg - 1 - s } as f64 * ALONG_M;
            let j = |c: u64| noise((k as u64) << 8 | c);
            let north = along + 0.02 * j(1);
            let east = l as f64 * ACROSS_M + 0.02 * j(2);
            let yaw = if forward { 0.0 } else { std::f64::consts::PI } + 0.02 * j(3);
            let altitude = ALTITUDE_M + 0.03 * j(4);
            let tilt = [0.02 * j(5), 0.02 * j(6)];
            let truth_pose = PoseInput {
                file: PathBuf::new(),
                time: k as f64,
                north,
                east,
                yaw_rad: yaw,
                altitude_m: altitude,
                sigma_north: 0.0,
                sigma_east: 0.0,
                sigma_yaw: 0.0,
                depth_m: f64::NAN,
                sigma_depth: f64::NAN,
                sigma_altitude: f64::NAN,
                roll_pitch_rad: [0.0; 2],
                dead_reckoning: [f64::NAN; 2],
            };
            let truth = nav_similarity(&truth_pose, camera)
                * Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, tilt[0], tilt[1], 1.0);
            let pose = PoseInput {
                file: dir.join(format!("img_{k:05}.png")),
                time: k as f64,
                north: north + dn[k],
                east: east + de[k],
                yaw_rad: yaw + dyaw[k],
                altitude_m: altitude + 0.01 * j(7),
                sigma_north: 0.15,
                sigma_east: 0.15,
                sigma_yaw: 0.02,
                depth_m: f64::NAN,
                sigma_depth: f64::NAN,
                sigma_altitude: f64::NAN,
                roll_pitch_rad: [0.0; 2],
                dead_reckoning: [f64::NAN; 2],
            };
            Shot { truth, pose }
        })
        .collect()
}

/// Renders the view through `truth` (distorted pixels, as the camera records them); `lut` holds each
/// pixel's normalised coordinates.
fn render(
    camera: &types::CameraModel,
    lut: &[(f64, f64)],
    truth: &Matrix3<f64>,
    seed: u64,
) -> image::GrayImage {
    let (w, h) = (camera.width, camera.height);
    image::GrayImage::from_fn(w, h, |u, v| {
        let (xn, yn) = lut[v as usize * w as usize + u as usize];
        let p = truth * nalgebra::Vector3::new(xn, yn, 1.0);
        let r = albedo(p.x / p.z, p.y / p.z);
        let (x, y) = (u as f64 / w as f64, v as f64 / h as f64);
        let spot = |cx: f64| (-((x - cx).powi(2) + (y - 0.45).powi(2)) / (2.0 * 0.25 * 0.25)).exp();
        let light = 0.85 * (0.6 * spot(0.3) + 0.6 * spot(0.7)).min(1.0);
        let i = 0.1 + light * r + 0.01 * noise(seed << 24 ^ (v as u64) << 12 ^ u as u64);
        image::Luma([(i * 255.0).round().clamp(0.0, 255.0) as u8])
    })
}

/// Renders the images not yet in the cache folder.
fn ensure_images(camera: &types::CameraModel, shots: &[Shot]) -> usize {
    let missing: Vec<(usize, &Shot)> = shots
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.pose.file.exists())
        .collect();
    if missing.is_empty() {
        return 0;
    }
    let lut: Vec<(f64, f64)> = (0..camera.height as usize * camera.width as usize)
        .map(|k| {
            let (u, v) = (k % camera.width as usize, k / camera.width as usize);
            camera.unproject_normalised(u as f64, v as f64)
        })
        .collect();
    missing.par_iter().for_each(|(k, s)| {
        let img = render(camera, &lut, &s.truth, *k as u64 + 1);
        let tmp = s.pose.file.with_extension("part.png");
        let file = std::fs::File::create(&tmp).expect("create image");
        let enc = image::codecs::png::PngEncoder::new_with_quality(
            std::io::BufWriter::new(file),
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        );
        img.write_with_encoder(enc).expect("write image");
        std::fs::rename(&tmp, &s.pose.file).expect("rename image");
    });
    missing.len()
}

#[derive(Clone, Copy)]
struct Clock {
    wall: Instant,
    cpu: f64,
}

impl Clock {
    fn now() -> Self {
        Self {
            wall: Instant::now(),
            cpu: cpu_seconds(),
        }
    }
}

/// Stage boundaries seen through the progress callbacks: (label, when it began).
#[derive(Default)]
struct Timeline {
    events: Mutex<Vec<(String, Clock)>>,
}

impl Timeline {
    fn mark(&self, label: &str) {
        let mut ev = self.events.lock().expect("timeline");
        if ev.last().is_none_or(|(l, _)| l != label) {
            ev.push((label.to_string(), Clock::now()));
        }
    }

    /// Per label (in first-seen order), total (wall s, CPU s), up to `end`.
    fn totals(&self, end: Clock) -> Vec<(String, f64, f64)> {
        let ev = self.events.lock().expect("timeline");
        let mut out: Vec<(String, f64, f64)> = Vec::new();
        for (k, (label, t0)) in ev.iter().enumerate() {
            let t1 = ev.get(k + 1).map_or(end, |e| e.1);
            let (w, c) = ((t1.wall - t0.wall).as_secs_f64(), t1.cpu - t0.cpu);
            match out.iter_mut().find(|o| &o.0 == label) {
                Some(o) => {
                    o.1 += w;
                    o.2 += c;
                }
                None => out.push((label.clone(), w, c)),
            }
        }
        out
    }
}

/// The timeline's label of a progress event.
fn stage_label(stage: Stage<'_>, done: usize, total: usize) -> String {
    use mosaic::register::Stage as R;
    match stage {
        Stage::Register(R::Features) => "features".into(),
        Stage::Register(R::Consecutive) => "consecutive pairs".into(),
        Stage::Register(R::Loops(_)) => "loop pairs".into(),
        Stage::Register(R::Bundle) => "bundle adjustment".into(),
        // After an alignment until the next stage: the candidate search over the footprints.
        Stage::Register(R::Alignment) if done == total => "loop candidates".into(),
        Stage::Register(R::Alignment) => "global alignment".into(),
        Stage::Products(s) => format!("blend: {s}"),
    }
}

/// The pipeline's events as stage boundaries on the timeline.
impl Observer for &Timeline {
    fn event(&mut self, event: &Event<'_>) {
        match event {
            Event::Progress { stage, done, total } => self.mark(&stage_label(*stage, *done, *total)),
            Event::StageEnd(s) if s.starts_with("registration") => self.mark("height map and sweep"),
            Event::StageEnd("height map sweep") => self.mark("plan grid"),
            _ => {}
        }
    }
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn peak_rss_mb() -> f64 {
    // SAFETY: getrusage writes one rusage through a valid pointer.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    if rc == 0 {
        ru.ru_maxrss as f64 / 1024.0
    } else {
        f64::NAN
    }
}

struct Args {
    n: usize,
    threads: usize,
    leg: usize,
    resolution: Option<f64>,
}

fn args() -> Args {
    let mut a = Args {
        n: 50,
        threads: 2,
        leg: 25,
        resolution: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(s) = it.next() {
        let mut value = |name: &str| -> f64 {
            it.next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{name} needs a number"))
        };
        match s.as_str() {
            "--threads" => a.threads = value("--threads") as usize,
            "--leg" => a.leg = value("--leg") as usize,
            "--resolution" => a.resolution = Some(value("--resolution")),
            "--bench" => {}
            other => match other.parse() {
                Ok(n) => a.n = n,
                Err(_) => panic!("unknown argument {other}"),
            },
        }
    }
    assert!((2..=SURVEY).contains(&a.n), "N must be 2..={SURVEY}");
    assert!(a.leg >= 2 && a.threads >= 1, "--leg ≥ 2, --threads ≥ 1");
    a
}

fn main() {
    let a = args();
    rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build_global()
        .expect("thread pool");
    let camera = types::CameraModel::ictineu_downward();
    let dir = std::env::temp_dir().join(format!("inspecsub-pipeline-bench-v1-leg{}", a.leg));
    std::fs::create_dir_all(&dir).expect("cache folder");
    let all = survey(&camera, a.leg, &dir);
    let shots = &all[..a.n];
    let t = Instant::now();
    let made = ensure_images(&camera, shots);
    if made > 0 {
        eprintln!(
            "rendered {made} images into {} in {:.1} s",
            dir.display(),
            t.elapsed().as_secs_f64()
        );
    }
    let poses: Vec<PoseInput> = shots.iter().map(|s| s.pose.clone()).collect();
    let frame = geo::LocalFrame::new(types::Geodetic {
        latitude_deg: 41.35,
        longitude_deg: 0.1,
        height_m: 0.0,
    });
    let out_dir = std::env::temp_dir().join(format!("inspecsub-pipeline-bench-out-{}", std::process::id()));
    std::fs::create_dir_all(&out_dir).expect("output folder");
    let tif = out_dir.join("mosaic.tif");

    let load0 = load_average();
    let timeline = Timeline::default();
    let start = Clock::now();
    let inputs = MosaicInputs {
        poses: poses.clone(),
        camera: camera.clone(),
        calibration: mosaic::inputs::CameraPrior::Calibrated,
        frame,
        left_out: Vec::new(),
    };
    let mut config = MosaicConfig::default();
    config.grid.resolution_m = a.resolution;
    let products = mosaic::pipeline::run(&inputs, &config, &tif, &mut &timeline).expect("mosaic");
    let (registration, grid, report) = (&products.registration, &products.grid, &products.report);
    let end = Clock::now();
    let load1 = load_average();

    // Accuracy against the truth: the undistorted image's corners and centre through both placements, after
    // removing the best similarity (the mosaic's absolute pose is the navigation's, not the images').
    let k_inv = camera_matrix(&camera).try_inverse().expect("camera");
    let (w, h) = (camera.width as f64 - 1.0, camera.height as f64 - 1.0);
    let probe = [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [w / 2.0, h / 2.0]];
    let err = |placed: &dyn Fn(usize) -> Matrix3<f64>| -> f64 {
        let (mut p, mut q) = (Vec::new(), Vec::new());
        for (k, s) in shots.iter().enumerate() {
            let truth = s.truth * k_inv;
            for c in probe {
                p.push(mosaic::homography::apply(&placed(k), c));
                q.push(mosaic::homography::apply(&truth, c));
            }
        }
        // Similarity q ≈ a·p + b in complex numbers: a = Σ conj(p̃) q̃ / Σ |p̃|² on the centred points.
        let m = p.len() as f64;
        let mean = |v: &[[f64; 2]]| {
            v.iter()
                .fold([0.0, 0.0], |s, x| [s[0] + x[0] / m, s[1] + x[1] / m])
        };
        let (pm, qm) = (mean(&p), mean(&q));
        let (mut re, mut im, mut norm) = (0.0, 0.0, 0.0);
        for (a, b) in p.iter().zip(&q) {
            let (x, y) = ([a[0] - pm[0], a[1] - pm[1]], [b[0] - qm[0], b[1] - qm[1]]);
            re += x[0] * y[0] + x[1] * y[1];
            im += x[0] * y[1] - x[1] * y[0];
            norm += x[0] * x[0] + x[1] * x[1];
        }
        let (ar, ai) = (re / norm, im / norm);
        let s2: f64 = p
            .iter()
            .zip(&q)
            .map(|(a, b)| {
                let x = [a[0] - pm[0], a[1] - pm[1]];
                let fit = [ar * x[0] - ai * x[1] + qm[0], ai * x[0] + ar * x[1] + qm[1]];
                (fit[0] - b[0]).powi(2) + (fit[1] - b[1]).powi(2)
            })
            .sum();
        (s2 / m).sqrt()
    };
    let gsd = ALTITUDE_M / camera.fx;
    let by_file: std::collections::HashMap<&Path, usize> = registration
        .placements
        .iter()
        .enumerate()
        .map(|(k, p)| (p.file.as_path(), k))
        .collect();
    assert_eq!(by_file.len(), a.n, "every image is placed");
    let reg_err = err(&|k| registration.placements[by_file[shots[k].pose.file.as_path()]].image_to_world);
    let nav_err = err(&|k| nav_similarity(&shots[k].pose, &camera) * k_inv);

    let tif_mb = std::fs::metadata(&tif)
        .map(|m| m.len() as f64 / 1e6)
        .unwrap_or(0.0);
    let (wall, cpu) = ((end.wall - start.wall).as_secs_f64(), end.cpu - start.cpu);
    println!(
        "pipeline_bench N={} ({} threads, legs of {}), load average {load0} → {load1}",
        a.n, a.threads, a.leg
    );
    println!(
        "registration: {} pairs ({} tried), {} loop rounds, RMS {:.2} px; placement error vs truth after the best \
         similarity {:.1} mm = {:.2} px RMS (navigation {:.1} mm)",
        registration.pairs.len(),
        registration.stats.pairs_tried,
        registration.stats.loop_iterations,
        registration.stats.rms_px,
        reg_err * 1e3,
        reg_err / gsd,
        nav_err * 1e3
    );
    println!(
        "mosaic: {}×{} = {:.1} Mpx at {:.2} mm/px, {} images blended, {} tiles, GeoTIFF {tif_mb:.1} MB",
        report.blend.width,
        report.blend.height,
        (report.blend.width * report.blend.height) as f64 / 1e6,
        grid.pixel_size_m * 1e3,
        report.blend.images_used,
        report.blend.tiles,
    );
    println!(
        "{:<34} {:>9} {:>9} {:>11} {:>11}",
        "stage", "wall s", "CPU s", "wall ms/img", "CPU ms/img"
    );
    for (label, w, c) in timeline.totals(end) {
        println!(
            "{label:<34} {w:>9.2} {c:>9.2} {:>11.1} {:>11.1}",
            1e3 * w / a.n as f64,
            1e3 * c / a.n as f64
        );
    }
    println!(
        "{:<34} {wall:>9.2} {cpu:>9.2} {:>11.1} {:>11.1}",
        "TOTAL",
        1e3 * wall / a.n as f64,
        1e3 * cpu / a.n as f64
    );
    println!(
        "CPU / wall {:.2} of {} threads; idle-machine estimate {:.1} s wall (CPU / threads); peak RSS {:.0} MB",
        cpu / wall,
        a.threads,
        cpu / a.threads as f64,
        peak_rss_mb()
    );
    let _ = std::fs::remove_dir_all(&out_dir);
}
