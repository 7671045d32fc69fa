//! Registration benchmarks on synthetic 768×576 turbid-water views (the paper's camera): SURF on one
//! prepared image, image preparation (undistortion + illumination normalisation), and registration of a
//! pair with its features cached (matching, RANSAC, DLT + LM, direct refinement).
//!
//! Run: `cargo bench -p inspecsub-mosaic --bench reg_bench`.

use criterion::{Criterion, criterion_group, criterion_main};
use inspecsub_mosaic as mosaic;
use mosaic::features::{FeatureDetector, Surf, Undistorter};
use mosaic::register::{PreparedImage, RegisterConfig, register_pair};
use std::hint::black_box;

#[path = "../tests/reg_common/mod.rs"]
mod reg_common;
use reg_common::*;

fn bench(c: &mut Criterion) {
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
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
