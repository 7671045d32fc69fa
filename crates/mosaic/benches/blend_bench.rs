//! Benchmarks of the blending half: the multigrid Poisson solve on a 2048 × 2048 grid to a 1e-4 relative
//! residual (one core: the solver itself is sequential; tiles run in parallel), and end-to-end blending
//! throughput (output megapixels per second) of a block of 768 × 576 views.
//!
//! The Poisson solve is timed in CPU time (see `common/cpu_time.rs`), blending in wall time.
//!
//! `cargo bench -p inspecsub-mosaic --bench blend_bench`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use inspecsub_mosaic as mosaic;
use mosaic::ImagePlacement;
use mosaic::blend::{BlendConfig, BlendInputs, MemoryImages, MosaicGrid, blend_to_memory};
use mosaic::poisson::{CellKind, PoissonSolver};
use nalgebra::Matrix3;
use std::hint::black_box;

#[path = "common/cpu_time.rs"]
mod cpu_time;
use cpu_time::CpuTime;
use std::path::PathBuf;
use types::CameraModel;

/// A gradient-domain-like problem: the divergence of a textured image's gradients with a few exposure
/// steps (seams), plus the screening anchor.
fn problem(n: usize) -> (Vec<CellKind>, Vec<f32>, f32) {
    let img: Vec<f32> = (0..n * n)
        .map(|i| {
            let (x, y) = ((i % n) as f32, (i / n) as f32);
            let step = if ((x / 300.0) as usize).is_multiple_of(2) {
                0.0
            } else {
                0.4
            };
            4.0 + 0.3 * (x * 0.05).sin() * (y * 0.031).cos() + 0.2 * (x * 0.37 + y * 0.23).sin() + step
        })
        .collect();
    let s = 1e-6f32;
    let kind = vec![CellKind::Free; n * n];
    let rhs: Vec<f32> = mosaic::poisson::apply_operator(n, n, &kind, s, &img)
        .iter()
        .map(|&v| v as f32)
        .collect();
    (kind, rhs, s)
}

fn poisson(c: &mut Criterion<CpuTime>) {
    let n = 2048;
    let (kind, rhs, s) = problem(n);
    let solver = PoissonSolver::default();
    let mut x = vec![0.0f32; n * n];
    let st = solver.solve(n, n, &kind, &rhs, s, &mut x).unwrap();
    eprintln!(
        "poisson {n}x{n}: {} cycles, relative residual {:.2e} (history {:?})",
        st.cycles,
        st.final_residual(),
        st.residual_history
            .iter()
            .map(|r| format!("{r:.1e}"))
            .collect::<Vec<_>>()
    );
    let mut g = c.benchmark_group("poisson");
    g.sample_size(10);
    g.throughput(Throughput::Elements((n * n) as u64));
    g.bench_function("multigrid_2048x2048_to_1e-4", |b| {
        b.iter(|| {
            let mut x = vec![0.0f32; n * n];
            let st = solver.solve(n, n, &kind, &rhs, s, &mut x).unwrap();
            assert!(st.final_residual() <= 1e-4);
            black_box(x)
        })
    });
    g.finish();
}

fn scene() -> (Vec<ImagePlacement>, MemoryImages, CameraModel, MosaicGrid) {
    let cam = CameraModel::ictineu_downward();
    let alt = 1.5;
    let gsd = alt / cam.fx;
    let mut placements = Vec::new();
    let mut images = Vec::new();
    for row in 0..3 {
        for col in 0..3 {
            let (n, e) = (-(row as f64) * 0.6, col as f64 * 0.8);
            let k = Matrix3::new(0.0, -gsd, gsd * cam.cy, gsd, 0.0, -gsd * cam.cx, 0.0, 0.0, 1.0);
            let h = Matrix3::new(1.0, 0.0, n, 0.0, 1.0, e, 0.0, 0.0, 1.0) * k;
            let gain = 0.8 + 0.05 * (row * 3 + col) as f64;
            images.push(image::GrayImage::from_fn(cam.width, cam.height, |u, v| {
                let (xn, yn) = cam.unproject_normalised(u as f64, v as f64);
                let p = h * nalgebra::Vector3::new(cam.cx + cam.fx * xn, cam.cy + cam.fy * yn, 1.0);
                let a = 120.0 + 50.0 * ((p.x * 13.0).sin() * (p.y * 11.0).cos());
                image::Luma([(a * gain).clamp(0.0, 255.0) as u8])
            }));
            placements.push(ImagePlacement {
                file: PathBuf::from(format!("{row}_{col}.png")),
                time: 0.0,
                image_to_world: h,
                camera: None,
            });
        }
    }
    let (w, hgt) = (
        ((2.0 * 0.8 + 1.73) / gsd) as usize,
        ((2.0 * 0.6 + 1.3) / gsd) as usize,
    );
    let grid = MosaicGrid::north_up(0.65, -0.87, gsd, w, hgt);
    (placements, MemoryImages(images), cam, grid)
}

fn blending(c: &mut Criterion) {
    let (placements, images, cam, grid) = scene();
    let mut g = c.benchmark_group("blend");
    g.sample_size(10);
    g.throughput(Throughput::Elements((grid.width * grid.height) as u64));
    for (name, config) in [
        (
            "one_piece",
            BlendConfig {
                compensate_lighting: false,
                ..BlendConfig::default()
            },
        ),
        (
            "tiled",
            BlendConfig {
                compensate_lighting: false,
                coarse_max_px: 250_000,
                ..BlendConfig::default()
            },
        ),
    ] {
        g.bench_function(format!("3x3_views_768x576_{name}"), |b| {
            b.iter(|| {
                let out = blend_to_memory(
                    BlendInputs {
                        placements: &placements,
                        camera: &cam,
                        source: &images,
                        grid: &grid,
                        config: &config,
                        flat_field: None,
                        relief: None,
                    },
                    &|_, _, _| {},
                )
                .unwrap();
                black_box(out.gray.len())
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(CpuTime);
    targets = poisson
}
criterion_group!(benches, blending);
criterion_main!(cpu, benches);
