//! The scales, sizes and tiling of one run, and the working grid they apply to.

use super::config::{Raster, TargetConfig, TargetError};
use rayon::prelude::*;

/// Aspect ratios (length / width) the template tries: zebra mussels are about twice as long as wide,
/// from stubby juveniles (and shells seen end-on, nearly round) to slender adults seen from the side.
pub(super) const ASPECTS: [f64; 6] = [1.0, 1.3, 1.65, 2.05, 2.5, 3.0];

/// The mosaic is pooled so that the shortest shell spans about this many working pixels: enough for
/// its outline, four times cheaper than the full resolution on a 0.6 mm/px mosaic.
pub(super) const PX_PER_MIN_LENGTH: f64 = 8.0;

/// Working-pixel side of a tile's core (the part whose detections it reports).
pub(super) const TILE_CORE: usize = 384;

/// Lengths tried by the template, as a ratio between consecutive ones.
pub(super) const LENGTH_STEP: f64 = 1.08;

/// The template's outline band reaches this far out, in units of the ellipse (1 = on the outline).
pub(super) const BAND_OUT: f64 = 1.35;

/// Core of the shell, whose mean darkening is the shell's, in ellipse units (inside the blurred edge).
pub(super) const CORE_Q: f64 = 0.7;

/// The centroid that re-centres the template is taken out to here, in ellipse units.
pub(super) const CENTROID_Q: f64 = 1.2;

/// Annulus that stands for the surroundings, in ellipse units.
pub(super) const RING_Q: [f64; 2] = [1.5, 2.3];

/// Largest fraction of a shell's ellipse that may lie inside a stronger one's: shells of a clump overlap
/// a little; pieces of one shell (or templates fitted inside it off its centre) overlap a lot.
pub(super) const MAX_OVERLAP: f64 = 0.3;

/// Two shells that do not overlap have their centres at least (1 + b_small / b_big) ≥ 1.3 of the
/// larger one's ellipse apart in any direction (shells of 1–3 cm: the smaller is at least a third of the
/// larger); a smaller dark blob whose centre lies within this many of a larger one's ellipse is one of
/// its pieces (the dark parts between the light bands).
pub(super) const PART_REACH: f64 = 1.25;

/// Smallest outline sharpness (see [`Detection::sharpness`]): shells have a crisp outline, the bottoms
/// of soft shadows and stains that the closing partly fills do not.
pub(super) const MIN_SHARPNESS: f64 = 0.3;

/// End caps of the shell: beyond the outline along the long axis, from and to these ellipse units, and
/// within this fraction of the half-width across it. A shell is a closed object; a crack, a cable, a
/// shadow line or the dark side of a rock edge continues through both ends.
pub(super) const CAP_U: [f64; 2] = [1.25, 2.0];
pub(super) const CAP_V: f64 = 0.6;

/// The surroundings just outside the outline, in ellipse units, cut in [`SECTORS`] angular sectors to
/// test that the shell is darker than its surroundings all around, not a bay or a tongue of a larger
/// dark area (sediment between rocks, a shadow's corner).
pub(super) const SECTOR_Q: [f64; 2] = [1.15, 1.7];

/// Angular sectors of the outline test.
pub(super) const SECTORS: usize = 8;

/// A part of the surroundings is "as dark as the shell" when its darkening against the background is
/// above this fraction of the shell's own.
pub(super) const OPEN_FRACTION: f64 = 0.5;

/// Most contiguous open sectors: a touching neighbour of a colony subtends one or two (≈ 30–70°); three
/// or more (≥ 135°) means the dark blob is a part of something wider than a shell.
pub(super) const MAX_OPEN_RUN: usize = 2;

/// Most open sectors in all: a shell boxed in by neighbours on more than half its outline cannot be told
/// from a dark patch with a few bright specks.
pub(super) const MAX_OPEN: usize = 4;

/// Pixels whose background is below this fraction of the mosaic's median brightness are too dark to
/// judge (unlit or shadowed parts: the ratio to the background there is noise).
pub(super) const DIM_FRACTION: f32 = 0.12;

/// Smallest texture spread used for the signal-to-clutter ratio (sensor noise of a flat 8-bit mosaic).
pub(super) const SPREAD_FLOOR: f64 = 0.01;

/// The scales, sizes and tiling of one run, all derived from the physical shell size and the raster's
/// resolution.
#[derive(Debug, Clone)]
pub(super) struct Plan {
    /// Pooling factor from the raster to the working grid.
    pub(super) factor: usize,
    /// Shell length range, working pixels.
    pub(super) len_px: [f64; 2],
    /// Half-side of the closing's square, working pixels.
    pub(super) close_r: usize,
    /// Gaussian scales, working pixels; the first and last only bound the scale maxima.
    pub(super) sigmas: Vec<f64>,
    /// Context a tile needs around its core, working pixels.
    pub(super) margin: usize,
}

impl Plan {
    pub(super) fn new(cfg: &TargetConfig, metres_per_pixel: f64) -> Result<Self, TargetError> {
        let min_px = cfg.min_diameter_m / metres_per_pixel;
        if min_px < 4.0 {
            return Err(TargetError::TooCoarse {
                mm_per_pixel: metres_per_pixel * 1e3,
                min_length_mm: cfg.min_diameter_m * 1e3,
            });
        }
        let factor = (min_px / PX_PER_MIN_LENGTH).floor().max(1.0) as usize;
        let mpp = metres_per_pixel * factor as f64;
        let len_px = [cfg.min_diameter_m / mpp, cfg.max_diameter_m / mpp];
        // The closing must not fit inside the widest shell, nor inside a small clump of touching shells
        // (a square twice the longest shell wide); the exact contrast is measured later against the
        // shell's own surroundings, so a background a little too bright only lowers the candidates'
        // strength, never the verified contrast.
        let close_r = len_px[1].ceil() as usize + 1;
        // A uniform ellipse of semi-axes (a, b) has the second moments of a Gaussian of standard
        // deviations (a/2, b/2), whose σ⁴·det H peaks at σ² = (a/2)(b/2).
        let sigma_of = |len: f64, aspect: f64| 0.25 * len / aspect.sqrt();
        let lo = (0.8 * sigma_of(len_px[0], ASPECTS[ASPECTS.len() - 1])).max(0.8);
        let hi = 1.25 * sigma_of(len_px[1], ASPECTS[0]);
        let spo = cfg.scales_per_octave as f64;
        let n = ((hi / lo).log2() * spo).ceil().max(1.0) as usize + 1;
        let sigmas: Vec<f64> = (0..n + 2)
            .map(|k| lo * 2f64.powf((k as f64 - 1.0) / spo))
            .collect();
        let a_max = 0.5 * 1.3 * len_px[1];
        let margin = 3 * close_r
            + (3.0 * sigmas[sigmas.len() - 1]).ceil() as usize
            + (RING_Q[1] * a_max).ceil() as usize
            + 3;
        Ok(Self {
            factor,
            len_px,
            close_r,
            sigmas,
            margin,
        })
    }

    /// Semi-axis lengths the template tries, working pixels.
    pub(super) fn semi_axes(&self) -> Vec<f64> {
        let (lo, hi) = (0.5 * 0.75 * self.len_px[0], 0.5 * 1.3 * self.len_px[1]);
        let n = ((hi / lo).ln() / LENGTH_STEP.ln()).ceil() as usize + 1;
        (0..n).map(|k| lo * LENGTH_STEP.powi(k as i32)).collect()
    }
}

/// The raster on the working grid (pooled by `factor`; a pooled pixel is valid when all its inputs are).
pub(super) struct Work {
    pub(super) data: Vec<f32>,
    pub(super) valid: Vec<bool>,
    pub(super) width: usize,
    pub(super) height: usize,
}

impl Work {
    pub(super) fn pool(raster: &Raster, f: usize) -> Self {
        let (w, h) = (raster.width / f, raster.height / f);
        let mut data = vec![0.0f32; w * h];
        let mut valid = vec![false; w * h];
        let norm = 1.0 / (f * f) as f32;
        data.par_chunks_mut(w.max(1))
            .zip(valid.par_chunks_mut(w.max(1)))
            .enumerate()
            .for_each(|(y, (drow, vrow))| {
                for x in 0..w {
                    let (mut s, mut ok) = (0.0f32, true);
                    for dy in 0..f {
                        let base = (y * f + dy) * raster.width + x * f;
                        for dx in 0..f {
                            s += raster.data[base + dx];
                            ok &= raster.valid.is_none_or(|v| v[base + dx]);
                        }
                    }
                    drow[x] = s * norm;
                    vrow[x] = ok;
                }
            });
        Self {
            data,
            valid,
            width: w,
            height: h,
        }
    }
}

/// Median of the covered working pixels (a sample of them: it only sets the dimness floor).
pub(super) fn median_valid(work: &Work) -> f32 {
    let step = (work.data.len() / 100_000).max(1);
    let mut v: Vec<f32> = work
        .data
        .iter()
        .zip(&work.valid)
        .step_by(step)
        .filter(|(_, ok)| **ok)
        .map(|(d, _)| *d)
        .collect();
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f32::total_cmp).1
}

/// A verified shell on the working grid.
#[derive(Debug, Clone, Copy)]
pub(super) struct Candidate {
    pub(super) x: f64,
    pub(super) y: f64,
    /// Semi-axes, working pixels.
    pub(super) a: f64,
    pub(super) b: f64,
    pub(super) theta: f64,
    pub(super) contrast: f64,
    pub(super) snr: f64,
    pub(super) sharpness: f64,
}

impl Candidate {
    /// Evidence that this is a shell: its contrast, discounted when the outline is soft or the
    /// surroundings are busy (the signal-to-clutter ratio saturates at 10).
    pub(super) fn strength(&self) -> f64 {
        self.contrast * self.sharpness.min(1.0) * self.snr.min(10.0) / 10.0
    }

    /// Fraction of this ellipse's area inside `other`'s (sampled on a 9 × 9 grid of its box).
    pub(super) fn overlap(&self, other: &Candidate) -> f64 {
        let (sn, cs) = self.theta.sin_cos();
        let (mut inside, mut total) = (0usize, 0usize);
        for i in 0..9 {
            for j in 0..9 {
                let (u, v) = ((i as f64 - 4.0) / 4.0, (j as f64 - 4.0) / 4.0);
                if u * u + v * v > 1.0 {
                    continue;
                }
                let (du, dv) = (u * self.a, v * self.b);
                total += 1;
                if other.contains(self.x + du * cs - dv * sn, self.y + du * sn + dv * cs, 1.0) {
                    inside += 1;
                }
            }
        }
        inside as f64 / total.max(1) as f64
    }

    /// Whether (x, y) lies inside this shell's ellipse scaled by `s`.
    pub(super) fn contains(&self, x: f64, y: f64, s: f64) -> bool {
        let (dx, dy) = (x - self.x, y - self.y);
        let (sn, cs) = self.theta.sin_cos();
        let u = (dx * cs + dy * sn) / (s * self.a);
        let v = (-dx * sn + dy * cs) / (s * self.b);
        u * u + v * v <= 1.0
    }
}

/// Per-tile buffers and the tile's place on the working grid.
pub(super) struct TileView<'a> {
    /// Darkening `1 − I / background`, 0 where not covered.
    pub(super) dark: &'a [f32],
    pub(super) valid: &'a [bool],
    pub(super) w: usize,
    pub(super) h: usize,
}
