//! The ray lattice (`RenderConfig::ray_lattice`: every second ray cast, the rest interpolated where the
//! bottom is smooth) against casting every ray, over the rocky Mequinenza relief with boulders and
//! ledges, level and tilted: the same hits, ranges and pictures.

use inspecsub_sim::camera::{LinearImage, RenderConfig, Renderer, VehiclePose};
use inspecsub_sim::world::{Area, Seabed, SeabedConfig};
use types::CameraModel;

fn renderers(lattice: bool) -> Renderer {
    let cfg = RenderConfig {
        ray_lattice: lattice,
        ..RenderConfig::mequinenza()
    };
    Renderer::new(&CameraModel::ictineu_downward(), &cfg).unwrap()
}

/// Poses over the roughest relief of the area (where occlusion is worst): the window of 0.4 m whose
/// heights span most, seen from its centre 0.35–0.6 m above its highest point.
fn poses(sb: &Seabed) -> Vec<VehiclePose> {
    let window = |cx: f64, cy: f64| {
        let (mut lo, mut hi) = ((f64::INFINITY, 0.0, 0.0), (f64::NEG_INFINITY, 0.0, 0.0));
        for i in -4..=4 {
            for j in -4..=4 {
                let (x, y) = (cx + 0.05 * i as f64, cy + 0.05 * j as f64);
                let z = sb.height_at(x, y);
                if z < lo.0 {
                    lo = (z, x, y);
                }
                hi.0 = f64::max(hi.0, z);
            }
        }
        (hi.0 - lo.0, (lo.0, cx, cy))
    };
    let mut best = (0.0, (0.0, 0.0, 0.0));
    for i in 0..21 {
        for j in 0..21 {
            let w = window(-1.0 + 0.1 * i as f64, -1.0 + 0.1 * j as f64);
            if w.0 > best.0 {
                best = w;
            }
        }
    }
    let (span, (top, x, y)) = best;
    eprintln!("relief span {span:.3} m in the window at ({x:.2}, {y:.2})");
    vec![
        VehiclePose::level(x, y, top - 0.35, 0.3),
        VehiclePose {
            roll: 0.08,
            pitch: -0.06,
            ..VehiclePose::level(x + 0.1, y - 0.1, top - 0.5, 1.9)
        },
        VehiclePose::level(x - 0.2, y + 0.15, top - 0.6, -0.7),
    ]
}

#[test]
fn the_lattice_sees_what_casting_every_ray_sees() {
    let cfg = SeabedConfig {
        area: Area::centred(0.0, 0.0, 3.5, 3.5),
        ..SeabedConfig::mequinenza()
    };
    let sb = Seabed::generate(&cfg, 11).unwrap();
    let (lattice, exact) = (renderers(true), renderers(false));
    let (mut n, mut hit_differs, mut range_off, mut signal_off) = (0usize, 0usize, 0usize, 0usize);
    let mut rel_sum = 0.0;
    for pose in poses(&sb) {
        let (a, b): (LinearImage, LinearImage) =
            (lattice.render_linear(&sb, &pose), exact.render_linear(&sb, &pose));
        let relief_span = {
            let finite: Vec<f32> = b.range_m.iter().copied().filter(|r| r.is_finite()).collect();
            let lo = finite.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = finite.iter().copied().fold(0.0, f32::max);
            hi - lo
        };
        // Each pose must look at real relief, or the test would prove nothing about occlusion.
        assert!(relief_span > 0.15, "range span {relief_span} m at {pose:?}");
        for k in 0..a.signal.len() {
            let (ra, rb) = (a.range_m[k], b.range_m[k]);
            if ra.is_finite() != rb.is_finite() {
                hit_differs += 1;
                continue;
            }
            if !rb.is_finite() {
                continue;
            }
            n += 1;
            if (ra - rb).abs() > 1e-3 {
                range_off += 1;
            }
            let (sa, sb) = (a.signal[k] as f64, b.signal[k] as f64);
            let rel = (sa - sb).abs() / sb.max(1e-12);
            rel_sum += rel;
            if rel > 0.02 {
                signal_off += 1;
            }
        }
    }
    let frac = |c: usize| c as f64 / n as f64;
    let mean_rel = rel_sum / n as f64;
    eprintln!(
        "{n} pixels: hit differs {hit_differs}, range off > 1 mm {:.5}, signal off > 2% {:.5}, mean rel {mean_rel:.2e}",
        frac(range_off),
        frac(signal_off)
    );
    assert!(
        frac(hit_differs) < 1e-4,
        "{hit_differs} pixels hit in one render only"
    );
    assert!(
        frac(range_off) < 5e-4,
        "range off by > 1 mm at {:.5} of pixels",
        frac(range_off)
    );
    assert!(
        frac(signal_off) < 1e-3,
        "signal off by > 2 % at {:.5} of pixels",
        frac(signal_off)
    );
    assert!(mean_rel < 5e-4, "mean relative signal difference {mean_rel:.2e}");
}

#[test]
fn the_lattice_keeps_the_albedo_picture() {
    let cfg = SeabedConfig {
        area: Area::centred(0.0, 0.0, 3.5, 3.5),
        ..SeabedConfig::mequinenza()
    };
    let sb = Seabed::generate(&cfg, 12).unwrap();
    let (lattice, exact) = (renderers(true), renderers(false));
    let (mut n, mut big, mut sum) = (0usize, 0usize, 0u64);
    for pose in poses(&sb) {
        let (a, b) = (lattice.render_albedo(&sb, &pose), exact.render_albedo(&sb, &pose));
        for (pa, pb) in a.as_raw().iter().zip(b.as_raw()) {
            let d = pa.abs_diff(*pb);
            n += 1;
            sum += d as u64;
            big += usize::from(d > 8);
        }
    }
    let mean = sum as f64 / n as f64;
    eprintln!("albedo: mean abs difference {mean:.3} grey, {big} of {n} pixels off by > 8");
    assert!(mean < 0.3, "mean abs difference {mean:.3} grey levels");
    assert!(
        (big as f64) < 5e-5 * n as f64,
        "{big} pixels off by > 8 grey levels"
    );
}
