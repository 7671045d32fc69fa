//! CPU time per image of a dive-like sequence: the downward camera at 768×576 over a freshly generated
//! Mequinenza bottom, 0.7 m above it, advancing 7.5 cm per image (0.15 m/s at 2 fps) along a lane, so
//! every image pays for the strip of bottom it sees first (the albedo cache filling) as a dive does.
//!
//! `cargo bench -p inspecsub-sim --bench dive_frames [-- FRAMES]` prints, for the albedo-only render and
//! the full render (water, spots, sensor) plus PNG encoding, the process CPU time per image (user + sys,
//! from getrusage, so it counts every worker thread and is not inflated by other jobs on a shared machine)
//! and the wall time per image, and their ratio (the cores kept busy).

use std::time::Instant;

use inspecsub_sim::camera::{RenderConfig, Renderer, VehiclePose};
use inspecsub_sim::world::{Area, Seabed, SeabedConfig};
use types::CameraModel;

/// Process CPU time (user + system, all threads), s.
fn cpu_s() -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn main() {
    let frames: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(40);
    let cfg = SeabedConfig {
        area: Area::centred(0.0, 0.0, 10.0, 6.0),
        ..SeabedConfig::mequinenza()
    };
    let cam = CameraModel::ictineu_downward();
    let pose = |seabed: &Seabed, k: usize| {
        let x = -3.5 + k as f64 * 0.075;
        VehiclePose::level(x, 0.5, seabed.height_at(x, 0.5) - 0.7, 0.0)
    };
    let (c0, w0) = (cpu_s(), Instant::now());
    let seabed = Seabed::generate(&cfg, 1).expect("seabed");
    println!(
        "seabed 10 x 6 m: {:.0} ms cpu, {:.0} ms wall",
        1e3 * (cpu_s() - c0),
        1e3 * w0.elapsed().as_secs_f64()
    );
    let r = Renderer::new(&cam, &RenderConfig::mequinenza()).expect("renderer");
    let report = |name: &str, cpu: f64, wall: f64| {
        println!(
            "{name}: {:.1} ms cpu/image, {:.1} ms wall/image ({:.2} cores), {frames} images",
            1e3 * cpu / frames as f64,
            1e3 * wall / frames as f64,
            cpu / wall.max(1e-9)
        );
    };

    // Albedo only, cold cache (a fresh bottom each run so the cache starts empty).
    let fresh = Seabed::generate(&cfg, 1).expect("seabed");
    let (c0, w0) = (cpu_s(), Instant::now());
    for k in 0..frames {
        std::hint::black_box(r.render_albedo(&fresh, &pose(&fresh, k)));
    }
    report(
        "albedo only, cold cache",
        cpu_s() - c0,
        w0.elapsed().as_secs_f64(),
    );
    println!("  albedo cache {:.1} MB", fresh.albedo_cache_bytes() as f64 / 1e6);
    let (c0, w0) = (cpu_s(), Instant::now());
    for k in 0..frames {
        std::hint::black_box(r.render_albedo(&fresh, &pose(&fresh, k)));
    }
    report(
        "albedo only, warm cache",
        cpu_s() - c0,
        w0.elapsed().as_secs_f64(),
    );

    // The full picture and its PNG, cold cache, images in parallel batches of 8 as the dive renders them.
    let (c0, w0) = (cpu_s(), Instant::now());
    let mut bytes = 0usize;
    for chunk in (0..frames).collect::<Vec<_>>().chunks(8) {
        use rayon::prelude::*;
        bytes += chunk
            .par_iter()
            .map(|&k| {
                let img = r.render(&seabed, &pose(&seabed, k), k as u64);
                let mut png = Vec::new();
                img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                    .expect("png");
                png.len()
            })
            .sum::<usize>();
    }
    report(
        "full render + png, cold cache",
        cpu_s() - c0,
        w0.elapsed().as_secs_f64(),
    );
    println!("  mean png {:.0} kB", bytes as f64 / frames as f64 / 1e3);
}
