//! A large mosaic end to end through the streaming path: procedural 768 × 576 views on a lawn-mower
//! survey (rendered when the blender loads them, so the images themselves take no memory), blended
//! tiled into a COG GeoTIFF. Prints the size, the time and the throughput; run it under
//! `/usr/bin/time -v` for the peak memory:
//!
//! `cargo bench -p inspecsub-mosaic --bench blend_large -- [MEGAPIXELS]` (default 4, so that a bare
//! `cargo bench --workspace` takes seconds here; the streaming path's memory bound shows at 100 and more).

use inspecsub_mosaic as mosaic;
use mosaic::ImagePlacement;
use mosaic::blend::{BlendConfig, BlendError, BlendInputs, BlendedRows, ImageSource, MosaicGrid, blend};
use mosaic::geotiff::{CogWriter, GeoTiffSpec};
use nalgebra::Matrix3;
use std::path::{Path, PathBuf};
use std::time::Instant;
use types::CameraModel;

struct Procedural {
    camera: CameraModel,
    placements: Vec<ImagePlacement>,
}

fn albedo(n: f64, e: f64) -> f64 {
    120.0 + 40.0 * ((n * 9.0).sin() * (e * 7.0).cos()) + 30.0 * (n * 41.0 + e * 37.0).sin()
}

impl ImageSource for Procedural {
    fn load(&self, index: usize, _file: &Path) -> Result<image::GrayImage, mosaic::images::ImageError> {
        let h = self.placements[index].image_to_world;
        let cam = &self.camera;
        let gain = 0.8 + 0.4 * ((index * 7919) % 100) as f64 / 100.0;
        Ok(image::GrayImage::from_fn(cam.width, cam.height, |u, v| {
            let (xn, yn) = ((u as f64 - cam.cx) / cam.fx, (v as f64 - cam.cy) / cam.fy);
            let p = h * nalgebra::Vector3::new(cam.cx + cam.fx * xn, cam.cy + cam.fy * yn, 1.0);
            let light = 1.0 - 0.35 * (xn * xn + yn * yn);
            image::Luma([(albedo(p.x / p.z, p.y / p.z) * gain * light).clamp(0.0, 255.0) as u8])
        }))
    }
}

fn main() {
    let mpx: f64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(4.0);
    let camera = CameraModel {
        k1: 0.0,
        k2: 0.0,
        ..CameraModel::ictineu_downward()
    };
    let alt = 1.5;
    let gsd = alt / camera.fx;
    // Footprint 1.73 m × 1.30 m; legs 1.0 m apart, a picture every 0.6 m.
    let side_m = (mpx * 1e6).sqrt() * gsd;
    let mut placements = Vec::new();
    let (mut leg, mut north) = (0, 0.0);
    while north < side_m {
        let mut east = 0.0;
        while east < side_m {
            let e = if leg % 2 == 0 { east } else { side_m - east };
            let k = Matrix3::new(
                0.0,
                -gsd,
                gsd * camera.cy,
                gsd,
                0.0,
                -gsd * camera.cx,
                0.0,
                0.0,
                1.0,
            );
            let h = Matrix3::new(1.0, 0.0, -north, 0.0, 1.0, e, 0.0, 0.0, 1.0) * k;
            let i = placements.len();
            placements.push(ImagePlacement {
                file: PathBuf::from(format!("{i}.png")),
                time: i as f64,
                image_to_world: h,
                camera: None,
            });
            east += 0.6;
        }
        north += 1.0;
        leg += 1;
    }
    let (w, h) = ((side_m / gsd) as usize, (side_m / gsd) as usize);
    let grid = MosaicGrid::north_up(0.5, -0.5, gsd, w, h);
    let source = Procedural {
        camera: camera.clone(),
        placements: placements.clone(),
    };
    let config = BlendConfig::default();
    let out = std::env::temp_dir().join(format!("inspecsub-blend-large-{}.tif", std::process::id()));
    let spec = GeoTiffSpec {
        width: w as u32,
        height: h as u32,
        epsg: 32631,
        origin_easting_m: 300_000.0,
        origin_northing_m: 4_600_000.0,
        pixel_size_m: gsd,
        tile_px: 256,
        deflate_level: 6,
    };
    let mut writer = CogWriter::create(&out, spec).expect("create");
    let t = Instant::now();
    let mut sink = |rows: &BlendedRows<'_>| -> Result<(), BlendError> {
        writer
            .write_rows(rows.gray, rows.alpha, rows.rows)
            .map_err(|e| BlendError::Sink(e.to_string()))
    };
    let stats = blend(
        BlendInputs {
            placements: &placements,
            camera: &camera,
            source: &source,
            grid: &grid,
            config: &config,
            flat_field: None,
            relief: None,
        },
        &mut sink,
        &|_, _, _| {},
    )
    .expect("blend");
    writer.finish().expect("finish");
    let secs = t.elapsed().as_secs_f64();
    let size = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
    println!(
        "{w}x{h} = {:.1} Mpx from {} views: {secs:.1} s, {:.2} Mpx/s ({} threads), coarse factor {}, {} tiles, \
         max {} PCG iterations, worst residual {:.1e}, GeoTIFF {:.1} MB",
        (w * h) as f64 / 1e6,
        placements.len(),
        (w * h) as f64 / 1e6 / secs,
        rayon::current_num_threads(),
        stats.coarse_factor,
        stats.tiles,
        stats.max_solver_cycles,
        stats.worst_residual,
        size as f64 / 1e6
    );
    let _ = std::fs::remove_file(&out);
}
