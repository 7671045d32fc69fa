//! Synthetic truth for the registration tests: a band-limited random "seabed" texture at 2 mm/px and a
//! turbid-water camera that views it from known poses (spot-light fall-off, backscatter veil, forward-scatter
//! blur, sensor noise, lens distortion).
#![allow(dead_code)]

use inspecsub_mosaic as mosaic;

use mosaic::features::GrayImage;
use nalgebra::Matrix3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Metres per texture pixel.
pub const RES_M: f64 = 0.002;

/// The seabed: reflectance in about [0, 1] on a grid; texture pixel (c, r) is at north = n0 + r·RES, east =
/// e0 + c·RES.
pub struct Seabed {
    pub tex: GrayImage,
    pub n0: f64,
    pub e0: f64,
}

/// Separable box blur of radius r, applied in place (three passes ≈ a Gaussian of σ ≈ r).
fn box_blur(img: &mut [f32], w: usize, h: usize, r: usize) {
    let mut tmp = vec![0.0f32; w.max(h)];
    let norm = 1.0 / (2 * r + 1) as f32;
    for y in 0..h {
        let row = &mut img[y * w..(y + 1) * w];
        let mut acc: f32 = (0..=2 * r).map(|k| row[k.saturating_sub(r).min(w - 1)]).sum();
        for x in 0..w {
            tmp[x] = acc * norm;
            let add = row[(x + r + 1).min(w - 1)];
            let sub = row[x.saturating_sub(r)];
            acc += add - sub;
        }
        row.copy_from_slice(&tmp[..w]);
    }
    for x in 0..w {
        let at = |y: usize| y * w + x;
        let mut acc: f32 = (0..=2 * r).map(|k| img[at(k.saturating_sub(r).min(h - 1))]).sum();
        for y in 0..h {
            tmp[y] = acc * norm;
            acc += img[at((y + r + 1).min(h - 1))] - img[at(y.saturating_sub(r))];
        }
        for y in 0..h {
            img[at(y)] = tmp[y];
        }
    }
}

impl Seabed {
    /// A `w` × `h` texture: white noise filtered at scales 2–32 texture pixels (a 1/f-like spectrum like
    /// gravel on sand), contrast-normalised to mean 0.5, σ 0.15.
    pub fn new(w: usize, h: usize, seed: u64, n0: f64, e0: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let normal = Normal::new(0.0f32, 1.0).unwrap();
        let mut sum = vec![0.0f32; w * h];
        for (scale, weight) in [(2usize, 0.6f32), (4, 0.8), (8, 1.0), (16, 1.0), (32, 0.8)] {
            let mut layer: Vec<f32> = (0..w * h).map(|_| normal.sample(&mut rng)).collect();
            for _ in 0..3 {
                box_blur(&mut layer, w, h, scale / 2);
            }
            let sd = (layer.iter().map(|v| v * v).sum::<f32>() / layer.len() as f32).sqrt();
            for (s, l) in sum.iter_mut().zip(&layer) {
                *s += weight * l / sd;
            }
        }
        let sd = (sum.iter().map(|v| v * v).sum::<f32>() / sum.len() as f32).sqrt();
        let data = sum
            .iter()
            .map(|v| (0.5 + 0.15 * v / sd).clamp(0.0, 1.0))
            .collect();
        Self {
            tex: GrayImage::from_vec(w, h, w, data).unwrap(),
            n0,
            e0,
        }
    }

    /// Reflectance at (north, east); `None` off the texture.
    pub fn at(&self, north: f64, east: f64) -> Option<f32> {
        self.tex
            .bilinear((east - self.e0) / RES_M, (north - self.n0) / RES_M)
    }

    /// Extent: (north_max, east_max).
    pub fn max(&self) -> (f64, f64) {
        (
            self.n0 + (self.tex.height() - 1) as f64 * RES_M,
            self.e0 + (self.tex.width() - 1) as f64 * RES_M,
        )
    }
}

/// The test camera: 320×240, ≈ 60° × 46° field of view, mild barrel distortion, centred on {V}.
pub fn camera() -> types::CameraModel {
    types::CameraModel {
        width: 320,
        height: 240,
        fx: 280.0,
        fy: 280.0,
        cx: 159.5,
        cy: 119.5,
        k1: -0.05,
        k2: 0.0,
        offset_m: [0.0, 0.0, 0.0],
        ..Default::default()
    }
}

/// True normalised-camera → {W} map of a view: the navigation similarity, optionally tilted by a small
/// perspective term (roll/pitch of a passively stable vehicle).
pub fn true_world_from_normalised(
    north: f64,
    east: f64,
    yaw: f64,
    altitude: f64,
    tilt: [f64; 2],
) -> Matrix3<f64> {
    let (s, c) = yaw.sin_cos();
    let a = altitude;
    let sim = Matrix3::new(-a * s, -a * c, north, a * c, -a * s, east, 0.0, 0.0, 1.0);
    sim * Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, tilt[0], tilt[1], 1.0)
}

/// Turbid-water rendering options.
#[derive(Clone, Copy)]
pub struct Water {
    pub veil: f32,
    pub spot_gain: f32,
    pub blur: bool,
    pub noise_sigma: f32,
}

impl Default for Water {
    fn default() -> Self {
        Self {
            veil: 0.12,
            spot_gain: 0.8,
            blur: true,
            noise_sigma: 0.01,
        }
    }
}

/// Renders the view of `seabed` through `cam` placed by `world_from_normalised` (distorted pixels, as the
/// camera records them). Outside the texture the bottom is a flat 0.5.
pub fn render(
    seabed: &Seabed,
    cam: &types::CameraModel,
    world_from_normalised: &Matrix3<f64>,
    water: Water,
    seed: u64,
) -> GrayImage {
    let (w, h) = (cam.width as usize, cam.height as usize);
    // Supersample 2×2 against aliasing of the finest texture scale.
    let mut img = GrayImage::from_fn(w, h, |u, v| {
        let mut acc = 0.0;
        for (du, dv) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
            let (xn, yn) = cam.unproject_normalised(u as f64 + du, v as f64 + dv);
            let p = mosaic::homography::apply(world_from_normalised, [xn, yn]);
            acc += seabed.at(p[0], p[1]).unwrap_or(0.5);
        }
        let r = acc / 4.0;
        // Two halogen spots on arms left and right of the camera, falling off steeply.
        let (x, y) = (u as f32 / w as f32, v as f32 / h as f32);
        let spot = |cx: f32| (-((x - cx).powi(2) + (y - 0.45).powi(2)) / (2.0 * 0.22 * 0.22)).exp();
        let light = water.spot_gain * (0.55 * spot(0.3) + 0.55 * spot(0.7)).min(1.0);
        water.veil + light * r
    });
    if water.blur {
        let src = img.clone();
        let k = [0.25f32, 0.5, 0.25];
        img = GrayImage::from_fn(w, h, |x, y| {
            let mut s = 0.0;
            for (dy, ky) in k.iter().enumerate() {
                for (dx, kx) in k.iter().enumerate() {
                    let xx = (x + dx).saturating_sub(1).min(w - 1);
                    let yy = (y + dy).saturating_sub(1).min(h - 1);
                    s += kx * ky * src.get(xx, yy);
                }
            }
            s
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0f32, water.noise_sigma.max(1e-9)).unwrap();
    for y in 0..h {
        for v in img.row_mut(y) {
            *v = (*v + n.sample(&mut rng)).clamp(0.0, 1.0);
        }
    }
    img
}

/// Writes an image as an 8-bit PNG.
pub fn save_png(img: &GrayImage, path: &std::path::Path) {
    let mut buf = image::GrayImage::new(img.width() as u32, img.height() as u32);
    for y in 0..img.height() {
        for (x, v) in img.row(y).iter().enumerate() {
            buf.put_pixel(x as u32, y as u32, image::Luma([(v * 255.0).round() as u8]));
        }
    }
    buf.save(path).unwrap();
}

/// Camera matrix K (normalised → undistorted pixels).
pub fn k(cam: &types::CameraModel) -> Matrix3<f64> {
    Matrix3::new(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0)
}

/// A fresh, empty temporary directory for one test.
pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("inspecsub-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
