//! Rendering speed of the downward camera at its real resolution (768×576) over the Mequinenza bottom
//! (veil, forward scatter, noise; with and without shadow rays), and the seabed generation it needs.
//!
//! `cargo bench -p inspecsub-sim --bench render` reports ms per image. The camera walks a lane one image
//! per 10 cm and comes back over it, so after the first pass the albedo cache (`world::cache`) is warm:
//! this is the steady-state cost of an image, without the cache filling a dive pays for each newly seen
//! strip of bottom. The budget (a 10-minute dive at 2 fps, 1200 images, in under a minute on 2
//! cores, with everything else the dive does) is measured on the whole dive instead:
//! `time target/release/inspecsub simulate --preset mequinenza --duration 600 --out /tmp/sim600`
//! (or `cargo run --release -p inspecsub-sim --example simulate -- mequinenza /tmp/sim600 600`, which
//! splits the time into seabed, dive and truth files).

use criterion::{Criterion, criterion_group, criterion_main};
use inspecsub_sim::camera::{RenderConfig, Renderer, VehiclePose};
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
        ("mequinenza_shadows", {
            let mut r = RenderConfig::mequinenza();
            r.shadows = true;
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
                let pose = VehiclePose::level(x, 0.5, seabed.height_at(x, 0.5) - 0.7, 0.0);
                r.render(&seabed, &pose, k)
            })
        });
    }
    let r = Renderer::new(&cam, &RenderConfig::mequinenza()).unwrap();
    g.bench_function("albedo_only", |b| {
        b.iter(|| {
            r.render_albedo(
                &seabed,
                &VehiclePose::level(0.0, 0.5, seabed.height_at(0.0, 0.5) - 0.7, 0.0),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
