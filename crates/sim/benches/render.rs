//! Rendering speed of the downward camera at its real resolution (768×576) over the Mequinenza bottom,
//! with everything on (shadows, veil, forward scatter, noise), and the seabed generation it needs.
//!
//! `cargo bench -p inspecsub-sim --bench render` reports ms per image; the budget is a 10-minute
//! dive at 2 fps (1200 images) in under a minute on 2 cores, with everything else the dive does.

use criterion::{Criterion, criterion_group, criterion_main};
use inspecsub_sim::camera::{CameraPose, RenderConfig, Renderer};
use inspecsub_sim::world::{Area, Seabed, SeabedConfig};
use types::CameraModel;

fn bench(c: &mut Criterion) {
    let cfg = SeabedConfig {
        area: Area::centred(0.0, 0.0, 10.0, 6.0),
        ..SeabedConfig::mequinenza()
    };
    let mut g = c.benchmark_group("seabed");
    g.sample_size(10);
    g.bench_function("generate_10x6m_1cm", |b| {
        b.iter(|| Seabed::generate(&cfg, 1).unwrap())
    });
    g.finish();

    let seabed = Seabed::generate(&cfg, 1).unwrap();
    let cam = CameraModel::ictineu_downward();
    let mut g = c.benchmark_group("render_768x576");
    g.sample_size(20);
    for (name, rc) in [
        ("mequinenza", RenderConfig::mequinenza()),
        ("mequinenza_no_shadows", {
            let mut r = RenderConfig::mequinenza();
            r.shadows = false;
            r
        }),
    ] {
        let r = Renderer::new(&cam, &rc).unwrap();
        let mut k = 0u64;
        g.bench_function(name, |b| {
            b.iter(|| {
                // Walk along a lane 0.7 m above the bottom (vehicle altitude), one image per 10 cm.
                k += 1;
                let x = -4.0 + (k % 80) as f64 * 0.1;
                let pose = CameraPose::level(x, 0.5, seabed.height_at(x, 0.5) - 0.7, 0.0);
                r.render(&seabed, &pose, k)
            })
        });
    }
    let r = Renderer::new(&cam, &RenderConfig::mequinenza()).unwrap();
    g.bench_function("albedo_only", |b| {
        b.iter(|| {
            r.render_albedo(
                &seabed,
                &CameraPose::level(0.0, 0.5, seabed.height_at(0.0, 0.5) - 0.7, 0.0),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
