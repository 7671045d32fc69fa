//! Registration benchmarks on synthetic 768×576 turbid-water views (the paper's camera): SURF on one
//! prepared image, image preparation (undistortion + illumination normalisation), and registration of a
//! pair with its features cached (matching, RANSAC, DLT + LM, direct refinement), and the bundle
//! adjustment's epipolar-gated matching of that pair, dense (every pair of features gated) against the
//! keypoint grid's candidates (`matching::match_features_near_segments`), alone and in its first pass's
//! union with the homography's gate.
//!
//! Times are CPU time (see `common/cpu_time.rs`), so a loaded machine does not inflate them.
//!
//! Run: `cargo bench -p inspecsub-mosaic --bench reg_bench`.

use criterion::{Criterion, criterion_group, criterion_main};
use inspecsub_mosaic as mosaic;
use mosaic::direct::{DirectPyramid, refine_direct_pyramids};
use mosaic::features::{FeatureDetector, Surf, Undistorter};
use mosaic::register::{PreparedImage, RegisterConfig, register_pair};
use std::hint::black_box;

#[path = "common/cpu_time.rs"]
mod cpu_time;
use cpu_time::{CpuTime, cpu_seconds};

#[path = "../tests/mosaic_tests/reg_common/mod.rs"]
mod reg_common;
use reg_common::*;

fn bench(c: &mut Criterion<CpuTime>) {
    let cam = types::CameraModel::ictineu_downward();
    let bed = Seabed::new(1300, 1100, 3, -1.2, -1.3);
    let wa = true_world_from_normalised(0.0, 0.0, 0.0, 1.5, [0.0, 0.0]);
    let wb = true_world_from_normalised(0.45, 0.05, 0.08, 1.5, [0.01, 0.0]);
    let (ra, rb) = (
        render(&bed, &cam, &wa, Water::default(), 1),
        render(&bed, &cam, &wb, Water::default(), 2),
    );
    let cfg = RegisterConfig::default();
    let und = Undistorter::new(&cam);
    let surf = Surf::new(cfg.surf.clone());
    let a = PreparedImage::new(&ra, Some(&und), &surf, &cfg).unwrap();
    let b = PreparedImage::new(&rb, Some(&und), &surf, &cfg).unwrap();
    let img = a.image();
    eprintln!("features: A {} B {}", a.features.len(), b.features.len());
    let feat = RegisterConfig {
        direct_refinement: false,
        ..cfg.clone()
    };
    let h = register_pair(&a, &b, None, &feat, 1).unwrap().homography;
    let (ia, ib) = (a.image(), b.image());
    let levels = cfg.direct.levels;
    let (mut best_pyr, mut best_gn, mut r) = (f64::INFINITY, f64::INFINITY, None);
    for _ in 0..10 {
        let t = cpu_seconds();
        let (pa, pb) = (DirectPyramid::new(&ia, levels), DirectPyramid::new(&ib, levels));
        let t1 = cpu_seconds();
        r = Some(refine_direct_pyramids(&pa, &pb, &h, &cfg.direct));
        best_pyr = best_pyr.min(t1 - t);
        best_gn = best_gn.min(cpu_seconds() - t1);
    }
    let truth = k(&cam) * wb.try_inverse().unwrap() * wa * k(&cam).try_inverse().unwrap();
    let corner_err = |hm: &nalgebra::Matrix3<f64>| {
        let (w, hh) = ((cam.width - 1) as f64, (cam.height - 1) as f64);
        let mut e: Vec<f64> = [[0.0, 0.0], [w, 0.0], [w, hh], [0.0, hh]]
            .iter()
            .map(|&c| {
                let (p, q) = (
                    mosaic::homography::apply(hm, c),
                    mosaic::homography::apply(&truth, c),
                );
                (p[0] - q[0]).hypot(p[1] - q[1])
            })
            .collect();
        e.sort_by(f64::total_cmp);
        (e[1] + e[2]) / 2.0
    };
    eprintln!(
        "median corner error vs truth: features {:.3} px, direct {:.3} px",
        corner_err(&h),
        corner_err(&r.as_ref().unwrap().homography)
    );
    eprintln!(
        "direct refinement, CPU time (best of 10): pyramids {:.2} ms, solve {:.2} ms: {r:?}",
        best_pyr * 1e3,
        best_gn * 1e3
    );
    let mut g = c.benchmark_group("registration");
    g.sample_size(10);
    g.bench_function("surf_768x576", |bn| {
        bn.iter(|| black_box(surf.detect(black_box(&img))))
    });
    g.bench_function("prepare_768x576", |bn| {
        bn.iter(|| {
            let u = und.apply(black_box(&ra)).unwrap();
            black_box(mosaic::features::normalise_illumination(&u, &cfg.normalise))
        })
    });
    g.bench_function("pair_768x576_cached_features", |bn| {
        bn.iter(|| black_box(register_pair(&a, &b, None, &cfg, 1).unwrap()))
    });
    let no_direct = RegisterConfig {
        direct_refinement: false,
        ..cfg.clone()
    };
    g.bench_function("pair_768x576_cached_features_no_direct", |bn| {
        bn.iter(|| black_box(register_pair(&a, &b, None, &no_direct, 1).unwrap()))
    });
    // The bundle adjustment's gate: each feature's segment in the other image, through where the pair's
    // homography puts it, along the image's v axis (the baseline's direction): 240 px long as in its first
    // pass over the whole depth range, 40 px as in its guided second pass; 30 px either side; the first
    // pass also lets in what lies within 24 px of the homography's transfer.
    use mosaic::matching::{
        MatchConfig, PointGate, Segment, match_features_near_segments, match_features_where, segment_dist_sq,
    };
    let h_inv = h.try_inverse().unwrap();
    let segs =
        |f: &mosaic::features::FeatureSet, m: &nalgebra::Matrix3<f64>, len: f64| -> Vec<Option<Segment>> {
            f.keypoints
                .iter()
                .map(|k| {
                    let p = mosaic::homography::apply(m, [k.x, k.y]);
                    Some([[p[0], p[1] - 0.5 * len], [p[0], p[1] + 0.5 * len]])
                })
                .collect()
        };
    let mcfg = MatchConfig::default();
    let gate = 30.0f64;
    let transfer = |f: &mosaic::features::FeatureSet, m: &nalgebra::Matrix3<f64>| -> Vec<Option<[f64; 2]>> {
        f.keypoints
            .iter()
            .map(|k| Some(mosaic::homography::apply(m, [k.x, k.y])))
            .collect()
    };
    let (ta, tb) = (transfer(&a.features, &h), transfer(&b.features, &h_inv));
    for (name, len, point_px) in [
        ("first_pass_240px", 240.0, 0.0),
        ("first_pass_240px_or_homography_24px", 240.0, 24.0),
        ("guided_40px", 40.0, 0.0),
    ] {
        let (sa, sb) = (segs(&a.features, &h, len), segs(&b.features, &h_inv, len));
        let near = |s: &Option<Segment>, t: Option<[f64; 2]>, k: &mosaic::features::Keypoint| {
            s.as_ref()
                .is_some_and(|s| segment_dist_sq([k.x, k.y], s) < gate * gate)
                || t.is_some_and(|t| (t[0] - k.x).powi(2) + (t[1] - k.y).powi(2) < point_px * point_px)
        };
        let dense = || {
            match_features_where(&a.features, &b.features, &mcfg, |ia, ib| {
                (
                    near(&sa[ia], ta[ia], &b.features.keypoints[ib]),
                    near(&sb[ib], tb[ib], &a.features.keypoints[ia]),
                )
            })
        };
        let points = PointGate {
            a: &ta,
            b: &tb,
            radius_px: point_px,
        };
        let grid =
            || match_features_near_segments(&a.features, &b.features, &mcfg, &sa, &sb, gate, Some(&points));
        let (md, mg) = (dense(), grid());
        let same = md.iter().map(|m| (m.a, m.b)).eq(mg.iter().map(|m| (m.a, m.b)));
        eprintln!(
            "epipolar matching {name}: dense {} matches, grid {} (same: {same})",
            md.len(),
            mg.len()
        );
        g.bench_function(format!("epipolar_match_{name}_dense"), |bn| {
            bn.iter(|| black_box(dense()))
        });
        g.bench_function(format!("epipolar_match_{name}_grid"), |bn| {
            bn.iter(|| black_box(grid()))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().with_measurement(CpuTime);
    targets = bench
}
criterion_main!(benches);
