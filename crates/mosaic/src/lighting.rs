//! Compensation of the spots' non-uniform lighting (paper §5.5: "la iluminación no uniforme").
//!
//! The two halogen lamps ride on the vehicle, so their light pattern (and the lens vignetting, and the
//! backscatter veil's shape) is fixed in the *image* frame while the bottom moves under it. Over a dive,
//! the per-pixel statistics of many images therefore see a random sample of the bottom's albedo times one
//! fixed gain. Key decision: model the lighting as one multiplicative flat field `F(u, v)` per dive and
//! estimate `ln F` as the per-cell **median over images** of the block mean of `ln(I + 1)`, smoothed and
//! made zero-mean. The median ignores the few images where a bright rock or a dark hole sits on a cell;
//! working in logs makes the gain additive, so dividing it out is a subtraction and the blending (also in
//! logs) sees images whose exposures differ only by an offset. Each image's cells are taken relative to
//! that image's own median cell, so frames of different exposure (automatic exposure, altitude changes)
//! vote on the *shape* of the field, not on their gain. Clipped pixels (at or above [`SATURATED_DN`])
//! say nothing about the gain there and are left out of the cell means; a cell that is mostly clipped in
//! one image gives no sample for that image. Cells keep memory at `images × (w/cell) × (h/cell)` floats,
//! a few MB for a dive of thousands of images.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Grey levels at or above this are taken as clipped by the sensor (8-bit full scale with the noise
/// and the analogue knee below it): they carry no measure of the scene's brightness.
pub const SATURATED_DN: u8 = 250;

/// A cell of one image is used only when at least this fraction of its pixels is not clipped.
const MIN_UNCLIPPED_FRACTION: f32 = 0.5;

/// A cell of the field needs samples from at least this many images; one with fewer takes its
/// neighbours' value.
const MIN_CELL_SAMPLES: usize = 3;

/// Parameters of the flat-field estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlatFieldConfig {
    /// Side of the square cells whose mean log intensity is collected per image, pixels.
    pub cell_px: usize,
    /// Standard deviation of the Gaussian that smooths the median field, in cells.
    pub smooth_cells: f64,
    /// Fewer images than this give an identity flat field (a median of a handful says nothing).
    pub min_images: usize,
}

impl Default for FlatFieldConfig {
    fn default() -> Self {
        Self {
            cell_px: 8,
            smooth_cells: 0.5,
            min_images: 5,
        }
    }
}

/// Why a flat field could not be estimated.
#[derive(Debug, Error, PartialEq)]
pub enum FlatFieldError {
    /// An image does not have the size of the first one.
    #[error("image {index} is {got_w}×{got_h}, the dive's images are {width}×{height}")]
    Size {
        /// Index of the image in the order added.
        index: usize,
        /// Its width.
        got_w: usize,
        /// Its height.
        got_h: usize,
        /// Expected width.
        width: usize,
        /// Expected height.
        height: usize,
    },
    /// The configuration is unusable.
    #[error("flat field: {0}")]
    Config(String),
}

/// The multiplicative lighting pattern of a dive, stored as `ln F` on a coarse grid of cell centres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlatField {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Cell side, pixels.
    pub cell_px: usize,
    /// Cells across.
    pub cells_x: usize,
    /// Cells down.
    pub cells_y: usize,
    /// `ln F` per cell (row-major), zero mean: dividing by `F` keeps the dive's mean brightness.
    pub log_gain: Vec<f32>,
    /// Images the estimate used.
    pub images: usize,
}

impl FlatField {
    /// A flat field that changes nothing.
    pub fn identity(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            cell_px: width.max(height).max(1),
            cells_x: 1,
            cells_y: 1,
            log_gain: vec![0.0],
            images: 0,
        }
    }

    /// `ln F` at pixel (`u`, `v`) (pixel centres at integers), bilinear between cell centres.
    #[inline]
    pub fn log_gain_at(&self, u: f32, v: f32) -> f32 {
        // Linear between cell centres, and linear extrapolation over the half cell between the outer
        // centres and the image border (the spots' fall-off is steepest there; clamping would flatten it).
        let c = self.cell_px as f32;
        let axis = |p: f32, n: usize| -> (usize, usize, f32) {
            if n < 2 {
                return (0, 0, 0.0);
            }
            let g = ((p + 0.5) / c - 0.5).clamp(-0.5, n as f32 - 0.5);
            let i0 = (g.floor().max(0.0) as usize).min(n - 2);
            (i0, i0 + 1, g - i0 as f32)
        };
        let (x0, x1, fx) = axis(u, self.cells_x);
        let (y0, y1, fy) = axis(v, self.cells_y);
        let at = |x: usize, y: usize| self.log_gain[y * self.cells_x + x];
        let top = at(x0, y0) + fx * (at(x1, y0) - at(x0, y0));
        let bottom = at(x0, y1) + fx * (at(x1, y1) - at(x0, y1));
        top + fy * (bottom - top)
    }

    /// The compensated log image `ln(I + 1) − ln F`, row-major f32.
    pub fn compensate_log(&self, pixels: &[u8], width: usize, height: usize) -> Vec<f32> {
        let lut: Vec<f32> = (0..256).map(|i| (i as f32 + 1.0).ln()).collect();
        let same = width == self.width && height == self.height;
        let mut out = vec![0.0f32; width * height];
        for y in 0..height {
            for x in 0..width {
                let g = if same {
                    self.log_gain_at(x as f32, y as f32)
                } else {
                    0.0
                };
                out[y * width + x] = lut[pixels[y * width + x] as usize] - g;
            }
        }
        out
    }
}

/// Collects images one at a time and estimates their [`FlatField`].
#[derive(Debug, Clone)]
pub struct FlatFieldEstimator {
    config: FlatFieldConfig,
    size: Option<(usize, usize)>,
    /// Per image added, its cells' block means of ln(I+1) (NaN: mostly clipped).
    samples: Vec<Vec<f32>>,
    images: usize,
}

impl FlatFieldEstimator {
    /// An empty estimator.
    pub fn new(config: FlatFieldConfig) -> Result<Self, FlatFieldError> {
        if config.cell_px == 0 || !(config.smooth_cells.is_finite() && config.smooth_cells >= 0.0) {
            return Err(FlatFieldError::Config(format!(
                "cell_px must be > 0 and smooth_cells finite ≥ 0 (got {} and {})",
                config.cell_px, config.smooth_cells
            )));
        }
        Ok(Self {
            config,
            size: None,
            samples: Vec::new(),
            images: 0,
        })
    }

    fn cells(&self, w: usize, h: usize) -> (usize, usize) {
        (w.div_ceil(self.config.cell_px), h.div_ceil(self.config.cell_px))
    }

    /// The per-cell block means of one image (what [`Self::add_cells`] takes), so that callers can
    /// compute them in parallel: the mean of `ln(I + 1)` over the cell's unclipped pixels minus the
    /// median over the image's cells; NaN for a cell that is mostly clipped.
    pub fn cell_means(&self, pixels: &[u8], width: usize, height: usize) -> Vec<f32> {
        let c = self.config.cell_px;
        let (cw, ch) = self.cells(width, height);
        let lut: Vec<f32> = (0..256).map(|i| (i as f32 + 1.0).ln()).collect();
        let mut sum = vec![0.0f32; cw * ch];
        let mut count = vec![0u32; cw * ch];
        let mut all = vec![0u32; cw * ch];
        for y in 0..height {
            let row = &pixels[y * width..(y + 1) * width];
            let cy = y / c;
            for (x, &p) in row.iter().enumerate() {
                let k = cy * cw + x / c;
                all[k] += 1;
                if p < SATURATED_DN {
                    sum[k] += lut[p as usize];
                    count[k] += 1;
                }
            }
        }
        let mut means: Vec<f32> = sum
            .iter()
            .zip(&count)
            .zip(&all)
            .map(|((s, &n), &a)| {
                if n > 0 && n as f32 >= MIN_UNCLIPPED_FRACTION * a as f32 {
                    s / n as f32
                } else {
                    f32::NAN
                }
            })
            .collect();
        let mut finite: Vec<f32> = means.iter().copied().filter(|v| v.is_finite()).collect();
        if finite.is_empty() {
            return means;
        }
        let mid = finite.len() / 2;
        let (_, m, _) = finite.select_nth_unstable_by(mid, f32::total_cmp);
        let m = *m;
        for v in &mut means {
            *v -= m;
        }
        means
    }

    /// Adds one image (8-bit grey, row-major).
    pub fn add(&mut self, pixels: &[u8], width: usize, height: usize) -> Result<(), FlatFieldError> {
        let means = self.cell_means(pixels, width, height);
        self.add_cells(means, width, height)
    }

    /// Adds the cell means of one image computed by [`Self::cell_means`].
    pub fn add_cells(&mut self, means: Vec<f32>, width: usize, height: usize) -> Result<(), FlatFieldError> {
        let (w0, h0) = *self.size.get_or_insert((width, height));
        if (width, height) != (w0, h0) {
            return Err(FlatFieldError::Size {
                index: self.images,
                got_w: width,
                got_h: height,
                width: w0,
                height: h0,
            });
        }
        self.samples.push(means);
        self.images += 1;
        Ok(())
    }

    /// The flat field of the images added so far.
    pub fn finish(self) -> FlatField {
        let Some((w, h)) = self.size else {
            return FlatField::identity(1, 1);
        };
        if self.images < self.config.min_images {
            return FlatField::identity(w, h);
        }
        let (cw, ch) = self.cells(w, h);
        let cells = cw * ch;
        // Alternate: the field as the per-cell median of the images' means less their offsets, and each
        // image's offset (its exposure) as the median of its cells less the field. Starting from each
        // image's own median, a frame clipped in the middle does not bias the field there.
        let median_of = |v: &mut Vec<f32>| -> f32 {
            if v.len() < MIN_CELL_SAMPLES {
                return f32::NAN;
            }
            let mid = v.len() / 2;
            *v.select_nth_unstable_by(mid, f32::total_cmp).1
        };
        let mut offsets = vec![0.0f32; self.samples.len()];
        let mut median = vec![f32::NAN; cells];
        let mut scratch = Vec::with_capacity(self.samples.len().max(cells));
        for _ in 0..3 {
            for (c, m) in median.iter_mut().enumerate() {
                scratch.clear();
                scratch.extend(
                    self.samples
                        .iter()
                        .zip(&offsets)
                        .map(|(s, o)| s[c] - o)
                        .filter(|v| v.is_finite()),
                );
                *m = median_of(&mut scratch);
            }
            for (s, o) in self.samples.iter().zip(offsets.iter_mut()) {
                scratch.clear();
                scratch.extend(
                    s.iter()
                        .zip(&median)
                        .map(|(a, b)| a - b)
                        .filter(|v| v.is_finite()),
                );
                let d = median_of(&mut scratch);
                if d.is_finite() {
                    *o = d;
                }
            }
        }
        fill_missing(&mut median, cw, ch);
        gaussian_smooth(&mut median, cw, ch, self.config.smooth_cells);
        let mean = median.iter().map(|&v| v as f64).sum::<f64>() / median.len() as f64;
        let log_gain = median.iter().map(|&v| (v as f64 - mean) as f32).collect();
        FlatField {
            width: w,
            height: h,
            cell_px: self.config.cell_px,
            cells_x: cw,
            cells_y: ch,
            log_gain,
            images: self.images,
        }
    }
}

/// Gives every NaN cell (clipped in too many images to say anything) the mean of its finite neighbours,
/// growing outwards ring by ring; all NaN → all zero.
fn fill_missing(v: &mut [f32], w: usize, h: usize) {
    if v.iter().all(|x| !x.is_finite()) {
        v.iter_mut().for_each(|x| *x = 0.0);
        return;
    }
    while v.iter().any(|x| !x.is_finite()) {
        let prev = v.to_vec();
        for y in 0..h {
            for x in 0..w {
                if prev[y * w + x].is_finite() {
                    continue;
                }
                let (mut acc, mut n) = (0.0f32, 0u32);
                for (dx, dy) in [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)] {
                    let (sx, sy) = (x as isize + dx, y as isize + dy);
                    if sx >= 0 && sy >= 0 && (sx as usize) < w && (sy as usize) < h {
                        let q = prev[sy as usize * w + sx as usize];
                        if q.is_finite() {
                            acc += q;
                            n += 1;
                        }
                    }
                }
                if n > 0 {
                    v[y * w + x] = acc / n as f32;
                }
            }
        }
    }
}

/// Separable Gaussian blur with normalised weights at the borders (no darkening at the edges).
fn gaussian_smooth(v: &mut [f32], w: usize, h: usize, sigma: f64) {
    if sigma <= 0.0 {
        return;
    }
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let mut tmp = vec![0.0f32; v.len()];
    let pass = |src: &[f32], dst: &mut [f32], horizontal: bool| {
        for y in 0..h {
            for x in 0..w {
                let (mut acc, mut wsum) = (0.0f32, 0.0f32);
                for (k, &kw) in kernel.iter().enumerate() {
                    let d = k as isize - r;
                    let (sx, sy) = if horizontal {
                        (x as isize + d, y as isize)
                    } else {
                        (x as isize, y as isize + d)
                    };
                    if sx >= 0 && sy >= 0 && (sx as usize) < w && (sy as usize) < h {
                        acc += kw * src[sy as usize * w + sx as usize];
                        wsum += kw;
                    }
                }
                dst[y * w + x] = acc / wsum;
            }
        }
    };
    pass(v, &mut tmp, true);
    pass(&tmp, v, false);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vignetted frame of a textured scene at a given exposure gain, clipped at 255.
    fn frame(w: usize, h: usize, shift: usize, gain: f64) -> Vec<u8> {
        let mut v = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 / w as f64 - 0.5, y as f64 / h as f64 - 0.5);
                let light = (-(dx * dx + dy * dy) * 4.0).exp();
                let texture = 0.7 + 0.3 * (((x + shift) * 7 + y * 13) % 11) as f64 / 10.0;
                v[y * w + x] = (gain * 120.0 * light * texture).round().min(255.0) as u8;
            }
        }
        v
    }

    #[test]
    fn exposure_and_clipping_do_not_bend_the_flat_field() {
        let (w, h) = (64, 48);
        let estimate = |gains: &[f64]| {
            let mut est = FlatFieldEstimator::new(FlatFieldConfig::default()).unwrap();
            for (i, &g) in gains.iter().enumerate() {
                est.add(&frame(w, h, 3 * i, g), w, h).unwrap();
            }
            est.finish()
        };
        let reference = estimate(&[1.0; 9]);
        // Over half the frames are long exposures clipped in the middle (3 × 120 DN > 255).
        let mixed = estimate(&[1.0, 3.0, 0.7, 3.0, 1.3, 3.0, 0.8, 3.0, 3.0]);
        let (mut worst, mut range) = (0.0f32, 0.0f32);
        for (a, b) in reference.log_gain.iter().zip(&mixed.log_gain) {
            worst = worst.max((a - b).abs());
            range = range.max(a.abs());
        }
        assert!(range > 0.5, "the vignetting should be strong: {range}");
        assert!(
            worst < 0.05,
            "clipped and re-exposed frames moved the field by {worst}"
        );
    }
}
