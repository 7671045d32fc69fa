//! Colour blending against truth: views of a known colour texture, one of them seen through a colour
//! cast (as through more water), placed by their true homographies. The mosaic's colour must be the
//! texture's, without a colour step at the seam, and its luminance the grey blend's, to the byte.

use inspecsub_mosaic as mosaic;
use mosaic::ImagePlacement;
use mosaic::blend::{
    BlendConfig, BlendInputs, BlendedMosaic, MemoryImages, MemoryRgbImages, MosaicGrid, blend_to_memory,
};
use nalgebra::Matrix3;
use std::path::PathBuf;
use types::CameraModel;

use crate::small_camera;

fn camera() -> CameraModel {
    small_camera::small_camera(-0.05)
}

/// The true bottom's linear RGB at {W} (north, east): a textured luminance 50–190 and a chroma that
/// drifts slowly (red patches to the north, bluer to the east).
fn albedo(n: f64, e: f64) -> [f64; 3] {
    let v = (n * 9.0).sin() * (e * 7.0).cos() + 0.6 * (n * 23.0 + e * 17.0).sin();
    let y = 120.0 + 40.0 * v;
    let (r, b) = (1.0 + 0.25 * (n * 2.0).sin(), 1.0 + 0.2 * (e * 1.5).cos());
    // Green chosen so that the luma is y.
    let g = (1.0 - 0.2126 * r - 0.0722 * b) / 0.7152;
    [y * r, y * g, y * b]
}

/// The true chroma ln((C + 1) / (Y + 1)).
fn chroma(rgb: [f64; 3]) -> [f64; 3] {
    let y = 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2];
    rgb.map(|c| ((c + 1.0) / (y + 1.0)).ln())
}

fn placement(cam: &CameraModel, north: f64, east: f64, alt: f64) -> Matrix3<f64> {
    Matrix3::new(
        0.0,
        -alt / cam.fy,
        north + alt * cam.cy / cam.fy,
        alt / cam.fx,
        0.0,
        east - alt * cam.cx / cam.fx,
        0.0,
        0.0,
        1.0,
    )
}

/// Two views 0.7 m apart east; the second sees the bottom through `cast` (per-channel gains).
fn scene(cast: [f64; 3]) -> (Vec<ImagePlacement>, Vec<image::RgbImage>) {
    let cam = camera();
    let mut placements = Vec::new();
    let mut images = Vec::new();
    for (i, (e, gains)) in [(0.0, [1.0; 3]), (0.7, cast)].into_iter().enumerate() {
        let h = placement(&cam, 0.0, e, 1.5);
        images.push(image::RgbImage::from_fn(cam.width, cam.height, |u, v| {
            let (xn, yn) = cam.unproject_normalised(u as f64, v as f64);
            let p = h * nalgebra::Vector3::new(cam.cx + cam.fx * xn, cam.cy + cam.fy * yn, 1.0);
            let c = albedo(p.x / p.z, p.y / p.z);
            image::Rgb(std::array::from_fn(|k| {
                (c[k] * gains[k]).round().clamp(0.0, 255.0) as u8
            }))
        }));
        placements.push(ImagePlacement {
            file: PathBuf::from(format!("img{i}.png")),
            time: i as f64,
            image_to_world: h,
            camera: None,
        });
    }
    (placements, images)
}

fn grid() -> MosaicGrid {
    MosaicGrid::north_up(0.55, -0.75, 0.01, 220, 110)
}

fn blend(
    placements: &[ImagePlacement],
    source: &dyn mosaic::blend::ImageSource,
    config: &BlendConfig,
) -> BlendedMosaic {
    blend_to_memory(
        BlendInputs {
            placements,
            camera: &camera(),
            source,
            grid: &grid(),
            config,
            flat_field: None,
            relief: None,
        },
        &|_, _, _| {},
    )
    .unwrap()
}

/// Per covered pixel, the output chroma minus the truth's, per channel.
fn chroma_error(m: &BlendedMosaic) -> Vec<(usize, [f64; 3])> {
    let g = grid();
    let rgb = m.rgb.as_ref().expect("a colour mosaic");
    (0..m.width * m.height)
        .filter(|&i| m.alpha[i] > 0 && m.gray[i] > 20)
        .map(|i| {
            let (n, e) = g.world((i % m.width) as f64, (i / m.width) as f64);
            let got = chroma(std::array::from_fn(|k| rgb[3 * i + k] as f64));
            let want = chroma(albedo(n, e));
            (i, std::array::from_fn(|k| got[k] - want[k]))
        })
        .collect()
}

/// Mean chroma error of the pixels drawn from each view.
fn per_view_error(m: &BlendedMosaic) -> [[f64; 3]; 2] {
    let mut acc = [[0.0; 3]; 2];
    let mut n = [0usize; 2];
    for (i, e) in chroma_error(m) {
        let l = m.labels[i] as usize;
        for k in 0..3 {
            acc[l][k] += e[k];
        }
        n[l] += 1;
    }
    std::array::from_fn(|l| acc[l].map(|a| a / n[l].max(1) as f64))
}

#[test]
fn a_colour_cast_is_balanced_away_and_the_texture_s_colour_comes_through() {
    // The second view loses red and gains blue, as through more water: ln 0.8 = −0.22 in red.
    let cast = [0.8, 1.0, 1.1];
    let (placements, images) = scene(cast);
    let rgb = MemoryRgbImages(images.clone());
    let config = BlendConfig::default();
    let m = blend(&placements, &rgb, &config);
    let stats = m.stats.colour.clone().expect("colour statistics");
    let e = per_view_error(&m);
    // Balanced: both views' pixels have the same mean error (no step at the seam), which is the two
    // casts' weighted mean (the common cast kept), here half the second view's, within 0.02.
    let step: Vec<f64> = (0..3).map(|k| e[1][k] - e[0][k]).collect();
    assert!(
        step.iter().all(|s| s.abs() < 0.02),
        "colour step {step:?} (errors {e:?})"
    );
    // Unbalanced, the step is the cast itself.
    let plain = blend(
        &placements,
        &rgb,
        &BlendConfig {
            balance_colour: false,
            ..config.clone()
        },
    );
    let e0 = per_view_error(&plain);
    assert!((e0[1][0] - e0[0][0]) < -0.1, "unbalanced red step {e0:?}");
    assert!(
        stats.overlap_chroma_rms_after < 0.2 * stats.overlap_chroma_rms_before,
        "{stats:?}"
    );
    // The texture's own chroma (±0.25 in red across the mosaic) comes through: after the common
    // offset, the per-pixel error is small.
    let errs = chroma_error(&m);
    let mean: Vec<f64> = (0..3)
        .map(|k| errs.iter().map(|(_, e)| e[k]).sum::<f64>() / errs.len() as f64)
        .collect();
    let rms = (errs
        .iter()
        .map(|(_, e)| (0..3).map(|k| (e[k] - mean[k]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / (3 * errs.len()) as f64)
        .sqrt();
    assert!(
        rms < 0.03,
        "chroma RMS after the common offset {rms} (mean {mean:?})"
    );
    // The luminance is the grey blend of the same frames' luma, to the byte.
    let grey = MemoryImages(images.iter().map(mosaic::images::luma).collect());
    let g = blend(&placements, &grey, &config);
    assert!(g.rgb.is_none() && g.stats.colour.is_none());
    assert_eq!(g.gray, m.gray, "the colour mosaic's luminance is the grey mosaic");
    assert_eq!(g.stats.covered_px, m.stats.covered_px);
}
