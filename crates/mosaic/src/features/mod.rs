//! Features (§5.1): illumination normalisation, lens undistortion, SURF keypoints and descriptors, and the
//! on-disk cache that makes each image's features computed once.
//!
//! Key decision: every later stage (matching, RANSAC, direct refinement) works on the *prepared* image, the
//! camera frame illumination-normalised and resampled onto the undistorted pinhole grid, so that a homography
//! holds exactly between two views of a plane and brightness constancy holds between two views lit by the
//! vehicle's own moving spots. The detector is a trait ([`FeatureDetector`]) so another method can sit beside
//! SURF and be compared on the same prepared images.

mod image;
pub mod surf;

pub use image::{GrayImage, IntegralImage};
pub use surf::{Surf, SurfConfig};

use crate::MosaicError;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::Path;

/// A 64-d SURF descriptor, unit length.
pub type Descriptor = [f32; 64];

/// An interest point in prepared-image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Column, pixels (centre of the top-left pixel = 0).
    pub x: f64,
    /// Row, pixels.
    pub y: f64,
    /// Scale σ, pixels (1.2 × filter size / 9).
    pub scale: f64,
    /// Dominant orientation, radians, atan2(dy, dx) in image axes.
    pub orientation_rad: f64,
    /// Determinant-of-Hessian response.
    pub response: f32,
    /// Sign of the Laplacian (bright blob on dark or dark on bright); matching compares only equal signs.
    pub laplacian_positive: bool,
}

/// Keypoints and their descriptors, index-aligned.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeatureSet {
    /// The keypoints.
    pub keypoints: Vec<Keypoint>,
    /// One descriptor per keypoint, contiguous for the matcher's inner loop.
    pub descriptors: Vec<Descriptor>,
}

impl FeatureSet {
    /// Number of features.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }
}

/// A keypoint detector + descriptor extractor.
pub trait FeatureDetector: Send + Sync {
    /// A name that changes whenever a parameter that changes the output changes (the cache key).
    fn name(&self) -> String;
    /// Detects and describes the features of a prepared image.
    fn detect(&self, image: &GrayImage) -> FeatureSet;
}

/// How images are prepared before detection and direct alignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NormaliseConfig {
    /// Side of the box over which local mean and contrast are taken, as a fraction of the image's shorter
    /// side. Larger than the texture, smaller than the spots' fall-off.
    pub window_fraction: f64,
    /// Contrast floor, as a fraction of the image's median local standard deviation: keeps flat, dark corners
    /// from having their noise stretched into texture (the role of CLAHE's clip limit).
    pub contrast_floor: f64,
}

impl Default for NormaliseConfig {
    fn default() -> Self {
        Self {
            window_fraction: 0.15,
            contrast_floor: 0.3,
        }
    }
}

/// Local mean/contrast normalisation: out = (I − μ_w) / sqrt(σ_w² + (k σ̃)²), mapped to about [0, 1], with σ̃
/// the median local standard deviation.
///
/// In turbid water the image is I = L·R + B: the lights' fall-off L multiplies the bottom's reflectance R and
/// the backscatter veil B adds to it, both slowly varying. Subtracting the local mean removes B and dividing
/// by the local contrast removes L, so two views lit from different places agree pixel by pixel.
pub fn normalise_illumination(img: &GrayImage, cfg: &NormaliseConfig) -> GrayImage {
    let (w, h) = (img.width(), img.height());
    let ii = IntegralImage::new(img);
    let ii2 = IntegralImage::of_squares(img);
    let r = ((cfg.window_fraction * w.min(h) as f64) / 2.0).round().max(2.0) as i64;
    let local_var = |x: usize, y: usize| {
        let (x0, y0, side) = (x as i64 - r, y as i64 - r, 2 * r + 1);
        let n = ii.box_area(x0, y0, side, side);
        let m = ii.box_sum(x0, y0, side, side) / n;
        (ii2.box_sum(x0, y0, side, side) / n - m * m).max(0.0)
    };
    // The floor follows the image's typical *local* contrast (median over a sparse grid), not its global
    // spread, which the lights' fall-off itself inflates.
    let mut sample: Vec<f64> = (0..h)
        .step_by(8)
        .flat_map(|y| (0..w).step_by(8).map(move |x| (x, y)))
        .map(|(x, y)| local_var(x, y))
        .collect();
    let mid = sample.len() / 2;
    let typical_var = if sample.is_empty() {
        0.0
    } else {
        *sample.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let floor2 = cfg.contrast_floor.powi(2) * typical_var + 1e-12;
    let mut out = GrayImage::new(w, h);
    for y in 0..h {
        let row = img.row(y);
        let (y0, side) = (y as i64 - r, 2 * r + 1);
        let o = out.row_mut(y);
        for x in 0..w {
            let x0 = x as i64 - r;
            let n = ii.box_area(x0, y0, side, side);
            let m = ii.box_sum(x0, y0, side, side) / n;
            let var = (ii2.box_sum(x0, y0, side, side) / n - m * m).max(0.0);
            let z = (row[x] as f64 - m) / (var + floor2).sqrt();
            o[x] = (0.5 + z / 6.0).clamp(0.0, 1.0) as f32;
        }
    }
    out
}

/// Resamples camera images onto the undistorted pinhole grid of the same size; the map is computed once.
#[derive(Debug, Clone)]
pub struct Undistorter {
    width: usize,
    height: usize,
    map: Vec<(f32, f32)>,
}

impl Undistorter {
    /// The map for `camera`: undistorted pixel (u, v) ← distorted pixel project(unproject_pinhole(u, v)).
    pub fn new(camera: &types::CameraModel) -> Self {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut map = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let xn = (u as f64 - camera.cx) / camera.fx;
                let yn = (v as f64 - camera.cy) / camera.fy;
                let (ud, vd) = camera.project_normalised(xn, yn);
                map.push((ud as f32, vd as f32));
            }
        }
        Self {
            width: w,
            height: h,
            map,
        }
    }

    /// True when the camera has no distortion to undo (the map is the identity).
    pub fn is_identity(&self) -> bool {
        self.map.iter().enumerate().all(|(k, &(u, v))| {
            let (x, y) = ((k % self.width) as f32, (k / self.width) as f32);
            (u - x).abs() < 1e-4 && (v - y).abs() < 1e-4
        })
    }

    /// The undistorted image; samples that fall outside the source repeat its nearest border pixel.
    pub fn apply(&self, img: &GrayImage) -> Result<GrayImage, MosaicError> {
        if img.width() != self.width || img.height() != self.height {
            return Err(MosaicError::BadInput(format!(
                "image is {}×{} but the camera model is {}×{}",
                img.width(),
                img.height(),
                self.width,
                self.height
            )));
        }
        let (wm, hm) = ((self.width - 1) as f64, (self.height - 1) as f64);
        let mut out = GrayImage::new(self.width, self.height);
        for y in 0..self.height {
            let o = out.row_mut(y);
            let m = &self.map[y * self.width..(y + 1) * self.width];
            for (px, &(u, v)) in o.iter_mut().zip(m) {
                *px = img
                    .bilinear((u as f64).clamp(0.0, wm), (v as f64).clamp(0.0, hm))
                    .unwrap_or(0.0);
            }
        }
        Ok(out)
    }
}

/// Loads an image file as grey f32 in [0, 1].
pub fn load_gray(path: &Path) -> Result<GrayImage, MosaicError> {
    let img = ::image::open(path)
        .map_err(|e| MosaicError::Image {
            file: path.to_path_buf(),
            reason: e.to_string(),
        })?
        .to_luma32f();
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w < 16 || h < 16 {
        return Err(MosaicError::Image {
            file: path.to_path_buf(),
            reason: format!("too small ({w}×{h})"),
        });
    }
    Ok(GrayImage::from_vec(w, h, w, img.into_raw()).expect("buffer of w·h"))
}

const CACHE_MAGIC: &[u8; 8] = b"ISFEAT01";

/// Writes a feature set to `path` (little-endian binary: magic, key, count, then per feature 6 numbers and
/// 64 floats). The key binds the cache to the detector's parameters and the source file's size and time.
pub fn write_cache(path: &Path, key: &str, set: &FeatureSet) -> Result<(), MosaicError> {
    let err = |e: std::io::Error| MosaicError::Cache {
        file: path.to_path_buf(),
        reason: e.to_string(),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(err)?;
    }
    let mut buf = Vec::with_capacity(32 + key.len() + set.len() * (8 * 5 + 4 + 64 * 4));
    buf.extend_from_slice(CACHE_MAGIC);
    buf.extend_from_slice(&(key.len() as u64).to_le_bytes());
    buf.extend_from_slice(key.as_bytes());
    buf.extend_from_slice(&(set.len() as u64).to_le_bytes());
    for (kp, d) in set.keypoints.iter().zip(&set.descriptors) {
        for v in [kp.x, kp.y, kp.scale, kp.orientation_rad] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&kp.response.to_le_bytes());
        buf.push(kp.laplacian_positive as u8);
        for v in d {
            buf.extend_from_slice(&v.to_le_bytes());
        }
    }
    // Write then rename, so that an interrupted run never leaves a truncated cache behind.
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).map_err(err)?;
    f.write_all(&buf).map_err(err)?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(err)
}

/// Reads a feature set written by [`write_cache`]; `Ok(None)` when absent or written under another key.
pub fn read_cache(path: &Path, key: &str) -> Result<Option<FeatureSet>, MosaicError> {
    let mut bytes = Vec::new();
    match std::fs::File::open(path) {
        Ok(mut f) => f.read_to_end(&mut bytes).map_err(|e| MosaicError::Cache {
            file: path.to_path_buf(),
            reason: e.to_string(),
        })?,
        Err(_) => return Ok(None),
    };
    let bad = || MosaicError::Cache {
        file: path.to_path_buf(),
        reason: "truncated or corrupt".into(),
    };
    let mut p = 0usize;
    let mut take = |n: usize| -> Result<&[u8], MosaicError> {
        let s = bytes.get(p..p + n).ok_or_else(bad)?;
        p += n;
        Ok(s)
    };
    if take(8)? != CACHE_MAGIC {
        return Ok(None);
    }
    let klen = u64::from_le_bytes(take(8)?.try_into().unwrap()) as usize;
    if take(klen)? != key.as_bytes() {
        return Ok(None);
    }
    let n = u64::from_le_bytes(take(8)?.try_into().unwrap()) as usize;
    let mut set = FeatureSet {
        keypoints: Vec::with_capacity(n.min(1 << 20)),
        descriptors: Vec::new(),
    };
    let f64_at = |s: &[u8]| f64::from_le_bytes(s.try_into().unwrap());
    for _ in 0..n {
        let rec = take(8 * 4 + 4 + 1 + 64 * 4)?;
        let mut d = [0.0f32; 64];
        for (k, v) in d.iter_mut().enumerate() {
            let o = 37 + 4 * k;
            *v = f32::from_le_bytes(rec[o..o + 4].try_into().unwrap());
        }
        set.keypoints.push(Keypoint {
            x: f64_at(&rec[0..8]),
            y: f64_at(&rec[8..16]),
            scale: f64_at(&rec[16..24]),
            orientation_rad: f64_at(&rec[24..32]),
            response: f32::from_le_bytes(rec[32..36].try_into().unwrap()),
            laplacian_positive: rec[36] != 0,
        });
        set.descriptors.push(d);
    }
    Ok(Some(set))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_removes_a_multiplicative_fall_off_and_an_additive_veil() {
        let tex = |x: usize, y: usize| 0.5 + 0.3 * ((x as f32 * 0.7).sin() * (y as f32 * 0.45).cos());
        let flat = GrayImage::from_fn(160, 120, tex);
        let lit = GrayImage::from_fn(160, 120, |x, y| {
            let l = (-(((x as f32 - 40.0).powi(2) + (y as f32 - 30.0).powi(2)) / 5000.0)).exp();
            0.1 + 0.8 * l * tex(x, y)
        });
        let cfg = NormaliseConfig::default();
        let (a, b) = (
            normalise_illumination(&flat, &cfg),
            normalise_illumination(&lit, &cfg),
        );
        // Compare where the spot gives at least 40% of its peak (beyond, the contrast floor takes over on
        // purpose, to keep the noise of dark corners down).
        let mut err = 0.0f64;
        for y in 0..120 {
            for x in 0..160 {
                let l = (-(((x as f32 - 40.0).powi(2) + (y as f32 - 30.0).powi(2)) / 5000.0)).exp();
                if l > 0.4 {
                    err = err.max((a.get(x, y) - b.get(x, y)).abs() as f64);
                }
            }
        }
        assert!(err < 0.08, "max difference {err}");
    }

    #[test]
    fn cache_round_trips_and_rejects_another_key() {
        let dir = std::env::temp_dir().join(format!("inspecsub-cache-{}", std::process::id()));
        let path = dir.join("a.feat");
        let set = FeatureSet {
            keypoints: vec![Keypoint {
                x: 1.5,
                y: 2.25,
                scale: 3.0,
                orientation_rad: -0.5,
                response: 0.01,
                laplacian_positive: true,
            }],
            descriptors: vec![[0.125; 64]],
        };
        write_cache(&path, "k1", &set).unwrap();
        assert_eq!(read_cache(&path, "k1").unwrap(), Some(set));
        assert_eq!(read_cache(&path, "k2").unwrap(), None);
        std::fs::remove_dir_all(dir).ok();
    }
}
