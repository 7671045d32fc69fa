//! Zebra-mussel counting on the mosaic (the Mequinenza question, paper §6 and issue 7): dark, elongated
//! shells of a known length range are found on the georeferenced mosaic, verified against their
//! surroundings, scored against truth and turned into a density map.
//!
//! Method, each step with a physical meaning:
//! 1. **Darkening.** The mosaic is pooled to a working pixel of about 1/8 of the shortest shell, and its
//!    local background is estimated by a grey-level *closing* (max then min filter) with a square wider
//!    than the widest shell: the closing fills every dark object narrower than a shell, so
//!    `D = 1 − I / background` is the fraction of light a shell (or any small dark thing) takes away,
//!    independent of the lights' fall-off, the albedo of the rock and the water's veil.
//! 2. **Candidates.** Dark elongated blobs are maxima over space and scale of the scale-normalised
//!    determinant of the Hessian, σ⁴·det H, of `D`, with both curvatures of the same sign. For a Gaussian
//!    blob of standard deviations (s_a, s_b) it peaks at σ² = s_a·s_b with an eigenvalue ratio equal to
//!    s_a / s_b, so one detector covers every orientation and aspect, and the eigenvectors give the
//!    shell's axis. Lines (cracks, rock edges, seams) have a large ratio and are rejected.
//! 3. **Verification.** An oriented elliptical template is fitted at the candidate: its length (within
//!    the configured range) and aspect maximise the contrast between the inside and a thin band just
//!    outside (the outline). The shell's core must be darker than the surrounding annulus by at least
//!    `min_contrast` *and* by `min_snr` times the texture's spread there; the annulus is summarised by low
//!    quantiles, so neighbouring shells of a cluster (which darken part of it) do not hide a shell.
//!    The outline must then be *closed*: a shell is a separate object, so the darkness must not continue
//!    through both of its ends or two opposite sides (cracks, cables, shadow lines and the dark side of
//!    rock edges do), and the surroundings just outside must be brighter than the core all around but
//!    for a few touching neighbours (at most two adjacent eighths of the outline, four in all): a dark
//!    blob open over a wider arc is a bay or tongue of a larger dark area (silt between rocks, a
//!    shadow's corner), whatever its contrast.
//! 4. **One detection per shell.** Verified candidates are kept strongest first; one whose centre lies
//!    inside an already kept shell's ellipse, or a smaller one within [`PART_REACH`] of a larger one's
//!    (or sharing much of either one's area), is a part of it — the light zigzag bands split a shell
//!    into dark pieces at fine scales.
//!
//! The work is split in overlapping tiles processed in parallel (rayon), so memory stays bounded for a
//! 50-megapixel mosaic and empty parts of the raster cost nothing. Gaussians are three box passes (exact
//! variance), so the cost per scale does not grow with σ.
//!
//! Scoring against the simulator's truth ([`evaluate`]) first removes the mosaic's absolute offset (it is
//! anchored by acoustic navigation, decimetres off, while shells are centimetres apart) by a consensus of
//! the strongest detections over a search radius bounded by the navigation's σ, then counts only the true
//! shells that lie inside the mosaic's coverage, eroded by a margin. The only freedom is one translation
//! for the whole mosaic and one per connected part of it (images that registration linked move
//! together; a part needs ten strong detections agreeing to get its own), so a mosaic whose geometry is
//! wrong inside a part scores badly.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of the detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetConfig {
    /// Shortest shell length, m (zebra mussels: adults 1–3 cm).
    pub min_diameter_m: f64,
    /// Longest shell length, m.
    pub max_diameter_m: f64,
    /// Smallest darkening of a shell's core against its surroundings, as a fraction of the local
    /// background brightness (a shell takes away this much of the light at least). Default 0.16: the
    /// water's veil adds light to shell and bottom alike, so in turbid water a black shell on silt shows
    /// only 0.2–0.3 in a raw frame; an absolute contrast cannot tell shells from texture there, the
    /// signal-to-clutter ratio and the outline tests do.
    pub min_contrast: f64,
    /// Smallest darkening in units of the surrounding texture's spread (signal to clutter). Default 3.5:
    /// a square metre holds about 10⁴ shell-sized places, and texture spots 3σ dark are a per-mille event
    /// (tens per m² on grainy silt), 3.5σ ten times rarer.
    pub min_snr: f64,
    /// Largest ratio of the blob's two curvatures (≈ length / width at the detection scale); above it the
    /// dark thing is a line (crack, edge). Default 4.
    pub max_elongation: f64,
    /// Scales per doubling of σ.
    pub scales_per_octave: usize,
    /// Fit the template only over lengths near the candidate's detection scale (semi-axes 1.4–4.2 σ: a
    /// uniform ellipse of aspect 1–3 peaks at σ = a / (2√α)), widened to the whole range when the best
    /// length lies on the window's edge. Several times cheaper on a range of sizes as wide as a raw
    /// frame's (a shell 0.15–0.75 m from the camera); off by default, the mosaic's count fits the whole
    /// range.
    pub fit_near_scale: bool,
    /// Measure the texture's spread (the signal-to-clutter ratio's unit) on the annulus's brighter part,
    /// its 10–30 % quantiles, instead of its 16–50 % ones: the shells of a colony and their dark halos,
    /// which may fill most of a shell's annulus, then do not count as clutter, but more texture passes.
    /// On in the multiview count's frames (where a strength floor and a second view weed the texture
    /// out: on the demo dive, recall at true poses 0.75 → 0.83); off by default, for the mosaic's count,
    /// whose one view keeps it (on the demo dive's mosaic it would double the false shells).
    pub clutter_from_bright_side: bool,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            min_diameter_m: 0.01,
            max_diameter_m: 0.03,
            min_contrast: 0.16,
            min_snr: 3.5,
            max_elongation: 4.0,
            scales_per_octave: 3,
            fit_near_scale: false,
            clutter_from_bright_side: false,
        }
    }
}

/// Why the detector cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetError {
    /// A configuration field is out of range.
    #[error("targets config: `{field}` {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The raster does not describe an image.
    #[error("mosaic raster: {0}")]
    Raster(String),
    /// The raster is too coarse to resolve the shortest shell.
    #[error(
        "the mosaic's {mm_per_pixel:.2} mm/px cannot resolve shells of {min_length_mm:.1} mm (at least 4 px needed)"
    )]
    TooCoarse {
        /// Ground sampling distance, mm.
        mm_per_pixel: f64,
        /// Shortest shell, mm.
        min_length_mm: f64,
    },
}

impl TargetConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), TargetError> {
        let bad = |field: &'static str, reason: &str| {
            Err(TargetError::Config {
                field,
                reason: reason.to_string(),
            })
        };
        if !(self.min_diameter_m.is_finite() && self.min_diameter_m > 0.0) {
            return bad("min_diameter_m", "must be a positive length");
        }
        if !(self.max_diameter_m.is_finite() && self.max_diameter_m >= self.min_diameter_m) {
            return bad("max_diameter_m", "must be finite and not below min_diameter_m");
        }
        if self.max_diameter_m > 40.0 * self.min_diameter_m {
            return bad("max_diameter_m", "must be within 40× min_diameter_m");
        }
        if !(self.min_contrast.is_finite() && (0.0..1.0).contains(&self.min_contrast)) {
            return bad("min_contrast", "must be in [0, 1)");
        }
        if !(self.min_snr.is_finite() && self.min_snr >= 0.0) {
            return bad("min_snr", "must be finite and non-negative");
        }
        if !(self.max_elongation.is_finite() && self.max_elongation >= 1.0) {
            return bad("max_elongation", "must be at least 1");
        }
        if !(1..=8).contains(&self.scales_per_octave) {
            return bad("scales_per_octave", "must be 1–8");
        }
        Ok(())
    }
}

impl Detection {
    /// Evidence that this is a shell (contrast discounted by a soft outline or busy surroundings), the
    /// order in which detections are kept and the ones trusted to find the georeference offset.
    pub fn strength(&self) -> f64 {
        self.contrast * self.sharpness.min(1.0) * self.snr.min(10.0) / 10.0
    }
}

/// A grey raster with its ground resolution; `valid` marks covered pixels (outside is ignored).
#[derive(Debug, Clone, Copy)]
pub struct Raster<'a> {
    /// Row-major intensities.
    pub data: &'a [f32],
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Covered pixels, or `None` when all are.
    pub valid: Option<&'a [bool]>,
    /// Ground sampling distance, m per pixel.
    pub metres_per_pixel: f64,
}

/// One detected shell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Column of the centre, pixels of the input raster (sub-pixel).
    pub col: f64,
    /// Row of the centre, pixels of the input raster (sub-pixel).
    pub row: f64,
    /// Shell length (long axis of the fitted ellipse), m.
    pub diameter_m: f64,
    /// Shell width (short axis), m.
    pub width_m: f64,
    /// Direction of the long axis in the raster, radians from the +column axis towards +row, in
    /// (−π/2, π/2].
    pub axis_rad: f64,
    /// Darkening of the core against the surroundings, fraction of the local brightness.
    pub contrast: f64,
    /// Darkening over the surrounding texture's spread.
    pub snr: f64,
    /// Sharpness of the outline: the drop of darkening across it over the core's darkening (≈ 1 for a
    /// shell with a crisp edge, ≈ 0.4 for a soft Gaussian-like shadow or stain).
    pub sharpness: f64,
}
/// Separable box blur of half-width `h` (window 2h+1), with edge clamping, on a row-major image.
fn box_blur(src: &[f32], w: usize, h_img: usize, h: usize, dst: &mut [f32]) {
    let mut tmp = vec![0.0f32; src.len()];
    let norm = 1.0 / (2 * h + 1) as f32;
    tmp.par_chunks_mut(w)
        .zip(src.par_chunks(w))
        .for_each(|(out, row)| {
            let at = |i: isize| row[i.clamp(0, w as isize - 1) as usize];
            let mut acc: f32 = (-(h as isize)..=h as isize).map(at).sum();
            let last = w - 1;
            for (x, o) in out.iter_mut().enumerate() {
                *o = acc * norm;
                acc += row[(x + h + 1).min(last)] - row[x.saturating_sub(h)];
            }
        });
    // Columns: process in row-major order, sliding a window of rows.
    let at = |y: isize| y.clamp(0, h_img as isize - 1) as usize;
    let mut acc = vec![0.0f32; w];
    for dy in -(h as isize)..=h as isize {
        let r = &tmp[at(dy) * w..][..w];
        acc.iter_mut().zip(r).for_each(|(a, v)| *a += v);
    }
    for y in 0..h_img {
        let out = &mut dst[y * w..][..w];
        out.iter_mut().zip(&acc).for_each(|(o, a)| *o = a * norm);
        let add = &tmp[at(y as isize + h as isize + 1) * w..][..w];
        let sub = &tmp[at(y as isize - h as isize) * w..][..w];
        for x in 0..w {
            acc[x] += add[x] - sub[x];
        }
    }
}

/// Gaussian blur of standard deviation `sigma` px by three box passes whose variances add up to σ²
/// (Wells 1986): the widths are chosen around the ideal and the remainder taken by the last pass.
fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    let var = sigma * sigma;
    // A box of half-width k has variance ((2k+1)² − 1)/12 = k(k+1)/3.
    let mut remaining = var;
    let mut cur = src.to_vec();
    let mut next = vec![0.0f32; src.len()];
    for pass in (1..=3).rev() {
        let target = remaining / pass as f64;
        let k = ((0.25 + 3.0 * target).sqrt() - 0.5).round().max(0.0) as usize;
        let k = if pass == 1 {
            ((0.25 + 3.0 * remaining).sqrt() - 0.5).round().max(0.0) as usize
        } else {
            k
        };
        if k > 0 {
            box_blur(&cur, w, h, k, &mut next);
            std::mem::swap(&mut cur, &mut next);
        }
        remaining = (remaining - (k * (k + 1)) as f64 / 3.0).max(0.0);
    }
    cur
}

/// Aspect ratios (length / width) the template tries: zebra mussels are about twice as long as wide,
/// from stubby juveniles (and shells seen end-on, nearly round) to slender adults seen from the side.
const ASPECTS: [f64; 6] = [1.0, 1.3, 1.65, 2.05, 2.5, 3.0];

/// The mosaic is pooled so that the shortest shell spans about this many working pixels: enough for
/// its outline, four times cheaper than the full resolution on a 0.6 mm/px mosaic.
const PX_PER_MIN_LENGTH: f64 = 8.0;

/// Working-pixel side of a tile's core (the part whose detections it reports).
const TILE_CORE: usize = 384;

/// Lengths tried by the template, as a ratio between consecutive ones.
const LENGTH_STEP: f64 = 1.08;

/// The template's outline band reaches this far out, in units of the ellipse (1 = on the outline).
const BAND_OUT: f64 = 1.35;

/// Core of the shell, whose mean darkening is the shell's, in ellipse units (inside the blurred edge).
const CORE_Q: f64 = 0.7;

/// The centroid that re-centres the template is taken out to here, in ellipse units.
const CENTROID_Q: f64 = 1.2;

/// Annulus that stands for the surroundings, in ellipse units.
const RING_Q: [f64; 2] = [1.5, 2.3];

/// Largest fraction of a shell's ellipse that may lie inside a stronger one's: shells of a clump overlap
/// a little; pieces of one shell (or templates fitted inside it off its centre) overlap a lot.
const MAX_OVERLAP: f64 = 0.3;

/// Two shells that do not overlap have their centres at least (1 + b_small / b_big) ≥ 1.3 of the
/// larger one's ellipse apart in any direction (shells of 1–3 cm: the smaller is at least a third of the
/// larger); a smaller dark blob whose centre lies within this many of a larger one's ellipse is one of
/// its pieces (the dark parts between the light bands).
const PART_REACH: f64 = 1.25;

/// Smallest outline sharpness (see [`Detection::sharpness`]): shells have a crisp outline, the bottoms
/// of soft shadows and stains that the closing partly fills do not.
const MIN_SHARPNESS: f64 = 0.3;

/// End caps of the shell: beyond the outline along the long axis, from and to these ellipse units, and
/// within this fraction of the half-width across it. A shell is a closed object; a crack, a cable, a
/// shadow line or the dark side of a rock edge continues through both ends.
const CAP_U: [f64; 2] = [1.25, 2.0];
const CAP_V: f64 = 0.6;

/// The surroundings just outside the outline, in ellipse units, cut in [`SECTORS`] angular sectors to
/// test that the shell is darker than its surroundings all around, not a bay or a tongue of a larger
/// dark area (sediment between rocks, a shadow's corner).
const SECTOR_Q: [f64; 2] = [1.15, 1.7];

/// Angular sectors of the outline test.
const SECTORS: usize = 8;

/// A part of the surroundings is "as dark as the shell" when its darkening against the background is
/// above this fraction of the shell's own.
const OPEN_FRACTION: f64 = 0.5;

/// Most contiguous open sectors: a touching neighbour of a colony subtends one or two (≈ 30–70°); three
/// or more (≥ 135°) means the dark blob is a part of something wider than a shell.
const MAX_OPEN_RUN: usize = 2;

/// Most open sectors in all: a shell boxed in by neighbours on more than half its outline cannot be told
/// from a dark patch with a few bright specks.
const MAX_OPEN: usize = 4;

/// Pixels whose background is below this fraction of the mosaic's median brightness are too dark to
/// judge (unlit or shadowed parts: the ratio to the background there is noise).
const DIM_FRACTION: f32 = 0.12;

/// Smallest texture spread used for the signal-to-clutter ratio (sensor noise of a flat 8-bit mosaic).
const SPREAD_FLOOR: f64 = 0.01;

/// The scales, sizes and tiling of one run, all derived from the physical shell size and the raster's
/// resolution.
#[derive(Debug, Clone)]
struct Plan {
    /// Pooling factor from the raster to the working grid.
    factor: usize,
    /// Shell length range, working pixels.
    len_px: [f64; 2],
    /// Half-side of the closing's square, working pixels.
    close_r: usize,
    /// Gaussian scales, working pixels; the first and last only bound the scale maxima.
    sigmas: Vec<f64>,
    /// Context a tile needs around its core, working pixels.
    margin: usize,
}

impl Plan {
    fn new(cfg: &TargetConfig, metres_per_pixel: f64) -> Result<Self, TargetError> {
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
    fn semi_axes(&self) -> Vec<f64> {
        let (lo, hi) = (0.5 * 0.75 * self.len_px[0], 0.5 * 1.3 * self.len_px[1]);
        let n = ((hi / lo).ln() / LENGTH_STEP.ln()).ceil() as usize + 1;
        (0..n).map(|k| lo * LENGTH_STEP.powi(k as i32)).collect()
    }
}

/// Max or min of a line over the window `[i − r, i + r]` (outside the line counts as `identity`), in
/// three comparisons per sample whatever `r` (van Herk 1992, Gil & Werman 1993). Written here because
/// the image crates' morphology works on 8-bit images with disk masks and costs O(r) per pixel.
fn running_extreme<T: Copy + PartialOrd>(
    line: &[T],
    r: usize,
    identity: T,
    take_max: bool,
    scratch: &mut [Vec<T>; 3],
    out: &mut [T],
) {
    let pick = |a: T, b: T| if (a < b) == take_max { b } else { a };
    let k = 2 * r + 1;
    let n = line.len();
    let len = (n + 2 * r).div_ceil(k) * k;
    let [pad, g, h] = scratch;
    pad.clear();
    pad.resize(len, identity);
    pad[r..r + n].copy_from_slice(line);
    g.clear();
    g.extend_from_slice(pad);
    h.clear();
    h.extend_from_slice(pad);
    for b in (0..len).step_by(k) {
        for i in b + 1..b + k {
            g[i] = pick(g[i - 1], g[i]);
        }
        for i in (b..b + k - 1).rev() {
            h[i] = pick(h[i + 1], h[i]);
        }
    }
    for (i, o) in out.iter_mut().enumerate().take(n) {
        *o = pick(h[i], g[i + 2 * r]);
    }
}

/// Separable square max or min filter of half-side `r` on a row-major image, in place.
fn square_extreme<T: Copy + PartialOrd + Send + Sync>(
    img: &mut [T],
    w: usize,
    h: usize,
    r: usize,
    identity: T,
    take_max: bool,
) {
    let mut scratch: [Vec<T>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    let mut line: Vec<T> = Vec::with_capacity(w.max(h));
    let mut out: Vec<T> = vec![identity; w.max(h)];
    for y in 0..h {
        line.clear();
        line.extend_from_slice(&img[y * w..(y + 1) * w]);
        running_extreme(&line, r, identity, take_max, &mut scratch, &mut out[..w]);
        img[y * w..(y + 1) * w].copy_from_slice(&out[..w]);
    }
    for x in 0..w {
        line.clear();
        line.extend((0..h).map(|y| img[y * w + x]));
        running_extreme(&line, r, identity, take_max, &mut scratch, &mut out[..h]);
        for y in 0..h {
            img[y * w + x] = out[y];
        }
    }
}

/// `valid` shrunk by `r` pixels (square structuring element): a pixel stays valid when every pixel
/// within `r` (Chebyshev distance) is. Pixels beyond the raster count as not covered.
pub fn erode_mask(valid: &[bool], width: usize, height: usize, r: usize) -> Vec<bool> {
    let mut m: Vec<u8> = valid.iter().map(|&v| v as u8).collect();
    if m.len() != width * height {
        return vec![false; valid.len()];
    }
    // Rows are independent: split them over threads, then the columns in vertical strips.
    m.par_chunks_mut(width).for_each(|row| {
        let mut scratch: [Vec<u8>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        let line = row.to_vec();
        running_extreme(&line, r, 0, false, &mut scratch, row);
    });
    let strips: Vec<(usize, Vec<u8>)> = (0..width)
        .step_by(64)
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|x0| {
            let x1 = (x0 + 64).min(width);
            let mut scratch: [Vec<u8>; 3] = [Vec::new(), Vec::new(), Vec::new()];
            let mut out = vec![0u8; (x1 - x0) * height];
            let mut line = vec![0u8; height];
            let mut col = vec![0u8; height];
            for x in x0..x1 {
                for (y, l) in line.iter_mut().enumerate() {
                    *l = m[y * width + x];
                }
                running_extreme(&line, r, 0, false, &mut scratch, &mut col);
                for y in 0..height {
                    out[y * (x1 - x0) + x - x0] = col[y];
                }
            }
            (x0, out)
        })
        .collect();
    let mut res = vec![false; width * height];
    for (x0, out) in strips {
        let sw = out.len() / height.max(1);
        for y in 0..height {
            for dx in 0..sw {
                res[y * width + x0 + dx] = out[y * sw + dx] > 0;
            }
        }
    }
    res
}

/// The raster on the working grid (pooled by `factor`; a pooled pixel is valid when all its inputs are).
struct Work {
    data: Vec<f32>,
    valid: Vec<bool>,
    width: usize,
    height: usize,
}

impl Work {
    fn pool(raster: &Raster, f: usize) -> Self {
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
fn median_valid(work: &Work) -> f32 {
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
struct Candidate {
    x: f64,
    y: f64,
    /// Semi-axes, working pixels.
    a: f64,
    b: f64,
    theta: f64,
    contrast: f64,
    snr: f64,
    sharpness: f64,
}

impl Candidate {
    /// Evidence that this is a shell: its contrast, discounted when the outline is soft or the
    /// surroundings are busy (the signal-to-clutter ratio saturates at 10).
    fn strength(&self) -> f64 {
        self.contrast * self.sharpness.min(1.0) * self.snr.min(10.0) / 10.0
    }

    /// Fraction of this ellipse's area inside `other`'s (sampled on a 9 × 9 grid of its box).
    fn overlap(&self, other: &Candidate) -> f64 {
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
    fn contains(&self, x: f64, y: f64, s: f64) -> bool {
        let (dx, dy) = (x - self.x, y - self.y);
        let (sn, cs) = self.theta.sin_cos();
        let u = (dx * cs + dy * sn) / (s * self.a);
        let v = (-dx * sn + dy * cs) / (s * self.b);
        u * u + v * v <= 1.0
    }
}

/// Finds dark shells in `raster`.
pub fn detect(raster: &Raster, cfg: &TargetConfig) -> Result<Vec<Detection>, TargetError> {
    cfg.validate()?;
    let (w, h) = (raster.width, raster.height);
    if raster.data.len() != w * h {
        return Err(TargetError::Raster(format!(
            "{} samples for {w} × {h} pixels",
            raster.data.len()
        )));
    }
    if raster.valid.is_some_and(|v| v.len() != w * h) {
        return Err(TargetError::Raster(
            "coverage mask size differs from the raster".into(),
        ));
    }
    if !(raster.metres_per_pixel.is_finite() && raster.metres_per_pixel > 0.0) {
        return Err(TargetError::Raster(format!(
            "ground sampling distance {} m/px is not positive",
            raster.metres_per_pixel
        )));
    }
    let plan = Plan::new(cfg, raster.metres_per_pixel)?;
    let work = Work::pool(raster, plan.factor);
    if work.width < 8 || work.height < 8 {
        return Ok(Vec::new());
    }
    let dim = DIM_FRACTION * median_valid(&work);
    // A raster no larger than a tile with its margins is one tile: tiles overlap by their margins (the
    // closing's and the template's reach), which on a camera frame would be most of the work.
    let core = if work.width * work.height <= (TILE_CORE + 2 * plan.margin).pow(2) {
        work.width.max(work.height)
    } else {
        TILE_CORE
    };
    let mut cores = Vec::new();
    for y0 in (0..work.height).step_by(core) {
        for x0 in (0..work.width).step_by(core) {
            cores.push([x0, y0, (x0 + core).min(work.width), (y0 + core).min(work.height)]);
        }
    }
    let found: Vec<Candidate> = cores
        .par_iter()
        .flat_map_iter(|core| detect_tile(&work, &plan, cfg, dim, *core))
        .collect();
    let kept = suppress(found, plan.len_px[1]);
    let f = plan.factor as f64;
    let mpp = raster.metres_per_pixel * f;
    let mut out: Vec<Detection> = kept
        .iter()
        .map(|c| {
            let mut axis = c.theta;
            if axis <= -std::f64::consts::FRAC_PI_2 {
                axis += std::f64::consts::PI;
            } else if axis > std::f64::consts::FRAC_PI_2 {
                axis -= std::f64::consts::PI;
            }
            Detection {
                col: (c.x + 0.5) * f - 0.5,
                row: (c.y + 0.5) * f - 0.5,
                diameter_m: 2.0 * c.a * mpp,
                width_m: 2.0 * c.b * mpp,
                axis_rad: axis,
                contrast: c.contrast,
                snr: c.snr,
                sharpness: c.sharpness,
            }
        })
        .collect();
    out.sort_by(|a, b| a.row.total_cmp(&b.row).then(a.col.total_cmp(&b.col)));
    Ok(out)
}

/// Strongest first, drops a candidate whose centre is inside a kept shell's outline or whose outline
/// contains a kept shell's centre (shells of a colony touch and overlap a little, but a shell does not
/// lie on another's middle), or which shares more than [`MAX_OVERLAP`] of either one's area with a kept
/// one: the dark pieces between a shell's light bands are parts of it, not shells.
fn suppress(mut found: Vec<Candidate>, cell: f64) -> Vec<Candidate> {
    // Equal evidence, the template explaining more of the dark blob first: the ellipses that fit inside
    // a large shell off its centre are then parts of it.
    let rank = |c: &Candidate| c.strength() * (c.a * c.b).powf(0.25);
    found.sort_by(|p, q| {
        rank(q)
            .total_cmp(&rank(p))
            .then(q.contrast.total_cmp(&p.contrast))
            .then(p.y.total_cmp(&q.y))
            .then(p.x.total_cmp(&q.x))
    });
    let key = |x: f64, y: f64| ((x / cell).floor() as i64, (y / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = std::collections::HashMap::new();
    let mut kept: Vec<Candidate> = Vec::new();
    for c in found {
        let (kx, ky) = key(c.x, c.y);
        let clash = (kx - 1..=kx + 1).any(|gx| {
            (ky - 1..=ky + 1).any(|gy| {
                grid.get(&(gx, gy)).into_iter().flatten().any(|&j| {
                    let k = &kept[j];
                    let (big, small) = if k.a >= c.a { (k, &c) } else { (&c, k) };
                    big.contains(small.x, small.y, PART_REACH)
                        || small.contains(big.x, big.y, 1.0)
                        || c.overlap(k) > MAX_OVERLAP
                        || k.overlap(&c) > MAX_OVERLAP
                })
            })
        });
        if !clash {
            grid.entry((kx, ky)).or_default().push(kept.len());
            kept.push(c);
        }
    }
    kept
}

/// Per-tile buffers and the tile's place on the working grid.
struct TileView<'a> {
    /// Darkening `1 − I / background`, 0 where not covered.
    dark: &'a [f32],
    valid: &'a [bool],
    w: usize,
    h: usize,
}

/// Detection on one tile: darkening, Hessian scale space, maxima inside the core, verification.
fn detect_tile(work: &Work, plan: &Plan, cfg: &TargetConfig, dim: f32, core: [usize; 4]) -> Vec<Candidate> {
    let [cx0, cy0, cx1, cy1] = core;
    let core_has_data = (cy0..cy1).any(|y| {
        work.valid[y * work.width + cx0..y * work.width + cx1]
            .iter()
            .any(|&v| v)
    });
    if !core_has_data {
        return Vec::new();
    }
    let m = plan.margin;
    let (x0, y0) = (cx0.saturating_sub(m), cy0.saturating_sub(m));
    let (x1, y1) = ((cx1 + m).min(work.width), (cy1 + m).min(work.height));
    let (tw, th) = (x1 - x0, y1 - y0);
    let mut img = vec![0.0f32; tw * th];
    let mut valid = vec![false; tw * th];
    for y in 0..th {
        let src = (y0 + y) * work.width + x0;
        img[y * tw..(y + 1) * tw].copy_from_slice(&work.data[src..src + tw]);
        valid[y * tw..(y + 1) * tw].copy_from_slice(&work.valid[src..src + tw]);
    }
    let dark = darkening(&img, &valid, tw, th, plan.close_r, dim);
    let view = TileView {
        dark: &dark,
        valid: &valid,
        w: tw,
        h: th,
    };

    // σ⁴·det H of the darkening where both curvatures are negative (a bright blob in `dark`), level by
    // level: three at a time are kept (a maximum is compared with the levels below and above).
    let level = |s: f64| -> (Vec<f32>, Vec<f32>) {
        let g = gaussian_blur(&dark, tw, th, s);
        let s4 = (s * s * s * s) as f32;
        let mut r = vec![0.0f32; tw * th];
        for y in 1..th - 1 {
            for x in 1..tw - 1 {
                let i = y * tw + x;
                let gxx = g[i - 1] - 2.0 * g[i] + g[i + 1];
                let gyy = g[i - tw] - 2.0 * g[i] + g[i + tw];
                let gxy = 0.25 * (g[i + tw + 1] + g[i - tw - 1] - g[i - tw + 1] - g[i + tw - 1]);
                let det = gxx * gyy - gxy * gxy;
                if gxx < 0.0 && gyy < 0.0 && det > 0.0 {
                    r[i] = s4 * det;
                }
            }
        }
        (g, r)
    };

    // A Gaussian blob of darkening C and aspect ≤ 3 peaks at σ⁴·det H ≥ C²/30; half the smallest
    // contrast leaves room for the difference between a shell and a Gaussian.
    let threshold = ((0.5 * cfg.min_contrast).powi(2) / 30.0) as f32;
    let mut out = Vec::new();
    let mut scratch = Scratch::default();
    let (lx0, ly0) = ((cx0 - x0).max(1), (cy0 - y0).max(1));
    let (lx1, ly1) = ((cx1 - x0).min(tw - 1), (cy1 - y0).min(th - 1));
    let n_levels = plan.sigmas.len();
    let mut prev = level(plan.sigmas[0]);
    let mut cur = level(plan.sigmas[1]);
    for k in 1..n_levels - 1 {
        let next = level(plan.sigmas[k + 1]);
        let (below, here, above) = (&prev.1, &cur.1, &next.1);
        for y in ly0..ly1 {
            for x in lx0..lx1 {
                let i = y * tw + x;
                let v = here[i];
                if v < threshold || !valid[i] {
                    continue;
                }
                let is_max = (-1isize..=1).all(|dy| {
                    (-1isize..=1).all(|dx| {
                        let j = (i as isize + dy * tw as isize + dx) as usize;
                        below[j] < v && above[j] < v && (j == i || here[j] < v)
                    })
                });
                if !is_max {
                    continue;
                }
                let sigma = plan.sigmas[k];
                if let Some(mut c) = verify(&view, x, y, sigma, &cur.0, here, plan, cfg, &mut scratch) {
                    c.x += x0 as f64;
                    c.y += y0 as f64;
                    out.push(c);
                }
            }
        }
        prev = std::mem::replace(&mut cur, next);
    }
    out
}

/// `1 − I / background` with the background a grey closing (dark things narrower than `r` removed),
/// smoothed over the covered pixels; 0 outside coverage.
fn darkening(img: &[f32], valid: &[bool], w: usize, h: usize, r: usize, dim: f32) -> Vec<f32> {
    let mut bg: Vec<f32> = img
        .iter()
        .zip(valid)
        .map(|(&v, &ok)| if ok { v } else { f32::NEG_INFINITY })
        .collect();
    square_extreme(&mut bg, w, h, r, f32::NEG_INFINITY, true);
    for v in bg.iter_mut() {
        if *v == f32::NEG_INFINITY {
            *v = f32::INFINITY;
        }
    }
    square_extreme(&mut bg, w, h, r, f32::INFINITY, false);
    let mask: Vec<f32> = valid.iter().map(|&v| v as u8 as f32).collect();
    let masked: Vec<f32> = bg
        .iter()
        .zip(valid)
        .map(|(&b, &ok)| if ok && b.is_finite() { b } else { 0.0 })
        .collect();
    let s = 0.5 * r as f64;
    let num = gaussian_blur(&masked, w, h, s);
    let den = gaussian_blur(&mask, w, h, s);
    (0..w * h)
        .map(|i| {
            if !valid[i] || den[i] < 0.2 {
                return 0.0;
            }
            let b = num[i] / den[i];
            if b > dim.max(1e-6) {
                (1.0 - img[i] / b).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect()
}

/// Reused buffers of the verification.
#[derive(Default)]
struct Scratch {
    /// ⌊√m⌋ for the template's bins.
    isqrt: Vec<u16>,
    sum: Vec<f64>,
    cnt: Vec<f64>,
    ring: Vec<f32>,
    band: Vec<f32>,
}

/// Fits the oriented elliptical template at the scale-space maximum (x, y) and applies the contrast
/// tests; the result is in tile coordinates.
#[allow(clippy::too_many_arguments)]
fn verify(
    t: &TileView,
    x: usize,
    y: usize,
    sigma: f64,
    g: &[f32],
    response: &[f32],
    plan: &Plan,
    cfg: &TargetConfig,
    scratch: &mut Scratch,
) -> Option<Candidate> {
    let w = t.w;
    let i = y * w + x;
    let gxx = (g[i - 1] - 2.0 * g[i] + g[i + 1]) as f64;
    let gyy = (g[i - w] - 2.0 * g[i] + g[i + w]) as f64;
    let gxy = 0.25 * (g[i + w + 1] + g[i - w - 1] - g[i - w + 1] - g[i + w - 1]) as f64;
    let half_tr = 0.5 * (gxx + gyy);
    let disc = (0.25 * (gxx - gyy).powi(2) + gxy * gxy).sqrt();
    let (l_near, l_far) = (half_tr + disc, half_tr - disc);
    if l_near >= 0.0 || l_far / l_near > cfg.max_elongation {
        return None;
    }
    // The eigenvector of the curvature nearer zero runs along the shell.
    let theta = 0.5 * (2.0 * gxy).atan2(gxx - gyy);
    let peak = |a: f32, b: f32, c: f32| {
        let den = a - 2.0 * b + c;
        if den.abs() < 1e-12 {
            0.0
        } else {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5) as f64
        }
    };
    let cx = x as f64 + peak(response[i - 1], response[i], response[i + 1]);
    let cy = y as f64 + peak(response[i - w], response[i], response[i + w]);
    let (sn, cs) = theta.sin_cos();
    let all_axes = plan.semi_axes();
    // The window of lengths near the detection scale, whole indices of `all_axes`.
    let window = if cfg.fit_near_scale {
        let lo = all_axes.partition_point(|&a| a < 1.4 * sigma).saturating_sub(1);
        let hi = all_axes
            .partition_point(|&a| a <= 4.2 * sigma)
            .min(all_axes.len() - 1);
        (lo, hi.max(lo + 2).min(all_axes.len() - 1))
    } else {
        (0, all_axes.len() - 1)
    };
    // Fit, then move to the darkening's centroid inside the fitted outline and fit again: a maximum
    // found off the centre of a large dark shell converges onto the same shell as the others.
    let (mut cx, mut cy) = (cx, cy);
    let mut range = window;
    for _ in 0..6 {
        let axes = &all_axes[range.0..=range.1];
        let (k, ia) = fit_template(t, cx, cy, (sn, cs), axes, scratch)?;
        let ia = ia + range.0;
        let on_window_edge =
            (ia == range.0 && range.0 > 0) || (ia == range.1 && range.1 < all_axes.len() - 1);
        if on_window_edge {
            range = (0, all_axes.len() - 1);
            continue;
        }
        if ia == 0 || ia == all_axes.len() - 1 {
            return None; // the best outline is outside the shell size range
        }
        let (a, b) = (all_axes[ia], all_axes[ia] / ASPECTS[k]);
        let m = measure(t, cx, cy, (sn, cs), a, b, cfg.clutter_from_bright_side, scratch)?;
        let moved = (m.centroid[0] - cx).hypot(m.centroid[1] - cy);
        if moved > 0.25 * b {
            (cx, cy) = (m.centroid[0], m.centroid[1]);
            continue;
        }
        if m.contrast < cfg.min_contrast || m.snr < cfg.min_snr || m.sharpness < MIN_SHARPNESS {
            return None;
        }
        if !m.closed_outline() {
            return None;
        }
        return Some(Candidate {
            x: cx,
            y: cy,
            a,
            b,
            theta,
            contrast: m.contrast,
            snr: m.snr,
            sharpness: m.sharpness,
        });
    }
    None // the fit keeps moving: no dark blob of a shell's size is centred here
}

/// The template's best (aspect index, semi-axis index) at centre (cx, cy) along the axis (sin, cos):
/// per aspect, darkening summed in bins of the elliptical radius ρ = √(u² + (αv)²) (ρ = a on the
/// outline of the ellipse of semi-axes a, a/α), then every length read off the cumulative sums; the
/// outline maximises the drop of darkening from the inside to a thin band outside.
fn fit_template(
    t: &TileView,
    cx: f64,
    cy: f64,
    (sn, cs): (f64, f64),
    axes: &[f64],
    scratch: &mut Scratch,
) -> Option<(usize, usize)> {
    let w = t.w;
    let a_hi = axes[axes.len() - 1];
    let bin = 0.5;
    let nb = (BAND_OUT * a_hi / bin).ceil() as usize + 2;
    let na = ASPECTS.len();
    scratch.sum.clear();
    scratch.sum.resize(na * nb, 0.0);
    scratch.cnt.clear();
    scratch.cnt.resize(na * nb, 0.0);
    let reach = (BAND_OUT * a_hi).ceil() as isize + 1;
    let (xi, yi) = (cx.round() as isize, cy.round() as isize);
    // The bin of ρ, ⌊ρ / 0.5⌋ = ⌊√(4ρ²)⌋ = isqrt(⌊4ρ²⌋) (the bins' edges fall on integers of 4ρ²), read
    // from a table: ρ < nb·bin ⟺ ⌊4ρ²⌋ < nb².
    debug_assert!(bin == 0.5);
    if scratch.isqrt.len() < nb * nb {
        scratch.isqrt = (0..nb * nb).map(|m| (m as f64).sqrt().floor() as u16).collect();
    }
    let table = &scratch.isqrt[..nb * nb];
    let al2 = ASPECTS.map(|a| a * a);
    let r2_max = (nb * nb) as f64 / 4.0;
    for py in (yi - reach).max(0)..(yi + reach + 1).min(t.h as isize) {
        for px in (xi - reach).max(0)..(xi + reach + 1).min(w as isize) {
            let j = py as usize * w + px as usize;
            if !t.valid[j] {
                continue;
            }
            let (dx, dy) = (px as f64 - cx, py as f64 - cy);
            let u = dx * cs + dy * sn;
            let v = -dx * sn + dy * cs;
            let (uu, vv) = (u * u, v * v);
            // Aspect 1 has the smallest ρ: beyond the last bin there, beyond it for all.
            if uu + vv >= r2_max {
                continue;
            }
            let d = t.dark[j] as f64;
            for (k, &a2) in al2.iter().enumerate() {
                let m = (4.0 * (uu + a2 * vv)) as usize;
                if let Some(&b) = table.get(m) {
                    let b = b as usize;
                    scratch.sum[k * nb + b] += d;
                    scratch.cnt[k * nb + b] += 1.0;
                }
            }
        }
    }
    for k in 0..na {
        for b in 1..nb {
            scratch.sum[k * nb + b] += scratch.sum[k * nb + b - 1];
            scratch.cnt[k * nb + b] += scratch.cnt[k * nb + b - 1];
        }
    }
    let mean_between = |k: usize, r0: f64, r1: f64| -> Option<f64> {
        let b0 = ((r0 / bin).round() as usize).min(nb - 1);
        let b1 = ((r1 / bin).round() as usize).min(nb - 1);
        let (s0, c0) = if b0 == 0 {
            (0.0, 0.0)
        } else {
            (scratch.sum[k * nb + b0 - 1], scratch.cnt[k * nb + b0 - 1])
        };
        let (s1, c1) = (scratch.sum[k * nb + b1 - 1], scratch.cnt[k * nb + b1 - 1]);
        (c1 - c0 >= 2.0).then(|| (s1 - s0) / (c1 - c0))
    };
    let mut best: Option<(f64, usize, usize)> = None;
    for k in 0..na {
        for (ia, &a) in axes.iter().enumerate() {
            let (Some(inner), Some(band)) = (mean_between(k, 0.0, a), mean_between(k, a, BAND_OUT * a))
            else {
                continue;
            };
            let edge = inner - band;
            if best.is_none_or(|b| edge > b.0) {
                best = Some((edge, k, ia));
            }
        }
    }
    best.map(|(_, k, ia)| (k, ia))
}

/// What the fitted ellipse says about the shell.
struct Measure {
    contrast: f64,
    snr: f64,
    sharpness: f64,
    /// Centroid of the darkening inside the outline, tile pixels.
    centroid: [f64; 2],
    /// Darkening of the two end caps against the background, in the contrast's units.
    caps: [f64; 2],
    /// Darkening of each angular sector of the surroundings against the background (contrast's units);
    /// NaN where not covered.
    sectors: [f64; SECTORS],
}

impl Measure {
    /// Whether the dark blob is a closed object: not continued through both ends or two opposite sides
    /// (a line), and darker than its surroundings all around but for a few neighbours (not a part of a
    /// wider dark area).
    fn closed_outline(&self) -> bool {
        let open = |v: f64| v > OPEN_FRACTION * self.contrast;
        if open(self.caps[0]) && open(self.caps[1]) {
            return false;
        }
        let flags: Vec<bool> = self.sectors.iter().map(|&v| open(v)).collect();
        // Dark on two opposite sides: a line through the blob that the fitted axis missed.
        if (0..SECTORS / 2).any(|k| flags[k] && flags[k + SECTORS / 2]) {
            return false;
        }
        let total = flags.iter().filter(|&&f| f).count();
        if total > MAX_OPEN {
            return false;
        }
        // Longest run of open sectors, around the circle.
        let (mut run, mut best) = (0, 0);
        for k in 0..2 * SECTORS {
            if flags[k % SECTORS] {
                run += 1;
                best = best.max(run);
            } else {
                run = 0;
            }
        }
        best.min(SECTORS) <= MAX_OPEN_RUN
    }
}

/// Contrast of the core against the surrounding annulus, outline sharpness and centroid for the
/// ellipse of semi-axes (a, b) at (cx, cy); `None` when the shell or too much of its surroundings is
/// not covered.
#[allow(clippy::too_many_arguments)]
fn measure(
    t: &TileView,
    cx: f64,
    cy: f64,
    (sn, cs): (f64, f64),
    a: f64,
    b: f64,
    bright_side: bool,
    scratch: &mut Scratch,
) -> Option<Measure> {
    let w = t.w;
    let (xi, yi) = (cx.round() as isize, cy.round() as isize);
    let reach = (RING_Q[1] * a).ceil() as isize + 1;
    let (mut core_sum, mut core_n, mut in_sum, mut in_n) = (0.0f64, 0usize, 0.0f64, 0usize);
    let (mut wx, mut wy, mut ws) = (0.0f64, 0.0f64, 0.0f64);
    let mut ring_total = 0usize;
    let (mut cap_sum, mut cap_n) = ([0.0f64; 2], [0usize; 2]);
    let (mut sec_sum, mut sec_n) = ([0.0f64; SECTORS], [0usize; SECTORS]);
    scratch.ring.clear();
    scratch.band.clear();
    for py in yi - reach..=yi + reach {
        for px in xi - reach..=xi + reach {
            let (dx, dy) = (px as f64 - cx, py as f64 - cy);
            let u = (dx * cs + dy * sn) / a;
            let v = (-dx * sn + dy * cs) / b;
            let q = (u * u + v * v).sqrt();
            if q > RING_Q[1] {
                continue;
            }
            let inside = px >= 0 && py >= 0 && (px as usize) < w && (py as usize) < t.h;
            let j = if inside { py as usize * w + px as usize } else { 0 };
            let ok = inside && t.valid[j];
            if ok {
                let d = t.dark[j] as f64;
                if (CAP_U[0]..=CAP_U[1]).contains(&u.abs()) && v.abs() <= CAP_V {
                    let k = usize::from(u > 0.0);
                    cap_sum[k] += d;
                    cap_n[k] += 1;
                }
                if (SECTOR_Q[0]..=SECTOR_Q[1]).contains(&q) {
                    let ang = v.atan2(u) + std::f64::consts::PI;
                    let k = ((ang / std::f64::consts::TAU * SECTORS as f64) as usize).min(SECTORS - 1);
                    sec_sum[k] += d;
                    sec_n[k] += 1;
                }
            }
            if q <= CENTROID_Q && ok {
                // Slightly beyond the outline, so a template fitted inside a larger dark blob is pulled
                // towards the blob's centre.
                let d = t.dark[j] as f64;
                wx += d * px as f64;
                wy += d * py as f64;
                ws += d;
            }
            if q <= 1.0 {
                if !ok {
                    return None; // the shell itself is not fully covered
                }
                let d = t.dark[j] as f64;
                in_sum += d;
                in_n += 1;
                if q <= CORE_Q {
                    core_sum += d;
                    core_n += 1;
                }
            } else if q <= BAND_OUT {
                if ok {
                    scratch.band.push(t.dark[j]);
                }
            } else if q >= RING_Q[0] {
                ring_total += 1;
                if ok {
                    scratch.ring.push(t.dark[j]);
                }
            }
        }
    }
    if core_n == 0 || scratch.band.is_empty() || scratch.ring.len() * 10 < ring_total * 6 {
        return None;
    }
    scratch.ring.sort_by(f32::total_cmp);
    let quantile = |v: &[f32], p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64;
    // In units of the surroundings' own brightness: the darkening d is 1 − I/B, so the relative drop
    // from the ring to the core is (d_core − d_ring) / (1 − d_ring), whatever the background B.
    let background = quantile(&scratch.ring, 0.3);
    let unit = (1.0 - background).max(0.05);
    // The texture's spread: 1 σ of a Gaussian texture from the 16–50 % quantiles, or from the brighter
    // part, 10–30 % (0.76 σ apart), above which the shells of a colony and their dark halos lie.
    let spread = if bright_side {
        (quantile(&scratch.ring, 0.3) - quantile(&scratch.ring, 0.1)) / 0.76
    } else {
        quantile(&scratch.ring, 0.5) - quantile(&scratch.ring, 0.16)
    };
    let spread = (spread / unit).max(SPREAD_FLOOR);
    let contrast = (core_sum / core_n as f64 - background) / unit;
    // The band's median: neighbours touching less than half the outline do not blunt it.
    scratch.band.sort_by(f32::total_cmp);
    let band = quantile(&scratch.band, 0.5);
    let sharpness = (in_sum / in_n as f64 - band) / unit / contrast.max(1e-9);
    let rel = |s: f64, n: usize| {
        if n == 0 {
            f64::NAN
        } else {
            (s / n as f64 - background) / unit
        }
    };
    Some(Measure {
        contrast,
        snr: contrast / spread,
        sharpness,
        centroid: if ws > 0.0 { [wx / ws, wy / ws] } else { [cx, cy] },
        caps: [rel(cap_sum[0], cap_n[0]), rel(cap_sum[1], cap_n[1])],
        sectors: std::array::from_fn(|k| rel(sec_sum[k], sec_n[k])),
    })
}

/// Detection quality against truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Detections matched to a true shell.
    pub true_positives: usize,
    /// Detections with no true shell nearby.
    pub false_positives: usize,
    /// True shells not detected.
    pub false_negatives: usize,
    /// TP / (TP + FP).
    pub precision: f64,
    /// TP / (TP + FN).
    pub recall: f64,
}

/// One-to-one matches `(detection, truth, distance)` within `radius_m`, closest pairs first.
pub fn match_pairs(detected: &[[f64; 2]], truth: &[[f64; 2]], radius_m: f64) -> Vec<(usize, usize, f64)> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    // Grid hash of the truth so matching stays linear in the number of shells.
    let cell = radius_m.max(1e-6);
    let key = |p: &[f64; 2]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = std::collections::HashMap::new();
    for (j, t) in truth.iter().enumerate() {
        grid.entry(key(t)).or_default().push(j);
    }
    for (i, d) in detected.iter().enumerate() {
        let (kx, ky) = key(d);
        for gx in kx - 1..=kx + 1 {
            for gy in ky - 1..=ky + 1 {
                for &j in grid.get(&(gx, gy)).into_iter().flatten() {
                    let dist = (d[0] - truth[j][0]).hypot(d[1] - truth[j][1]);
                    if dist <= radius_m {
                        pairs.push((dist, i, j));
                    }
                }
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut used_d, mut used_t) = (vec![false; detected.len()], vec![false; truth.len()]);
    let mut out = Vec::new();
    for (dist, i, j) in pairs {
        if !used_d[i] && !used_t[j] {
            used_d[i] = true;
            used_t[j] = true;
            out.push((i, j, dist));
        }
    }
    out
}

/// Matches detections to true positions one-to-one, closest pairs first, within `radius_m`.
pub fn score(detected: &[[f64; 2]], truth: &[[f64; 2]], radius_m: f64) -> Score {
    let tp = match_pairs(detected, truth, radius_m).len();
    let fp = detected.len() - tp;
    let fn_ = truth.len() - tp;
    let ratio = |a: usize, b: usize| {
        if a + b == 0 {
            1.0
        } else {
            a as f64 / (a + b) as f64
        }
    };
    Score {
        true_positives: tp,
        false_positives: fp,
        false_negatives: fn_,
        precision: ratio(tp, fp),
        recall: ratio(tp, fn_),
    }
}

/// The translation `o` that brings `detected + o` onto `truth` (both [north, east], m), with the number
/// of one-to-one matches within `match_radius_m` that support it.
///
/// Consensus in two stages: every pair closer than `search_radius_m` (bound it by the navigation's σ)
/// votes for its offset in bins of half the match radius; the few best 3 × 3 neighbourhoods are then
/// each refined by the median residual of their one-to-one matches, and the offset with the most matches
/// wins (ties: the smaller offset). A cluster of shells voting against another cluster makes a broad
/// histogram ridge but few one-to-one matches, so the second stage is what makes it robust; pass only
/// the strongest detections, so false ones do not outvote the true.
pub fn consensus_offset(
    detected: &[[f64; 2]],
    truth: &[[f64; 2]],
    search_radius_m: f64,
    match_radius_m: f64,
) -> Option<([f64; 2], usize)> {
    if detected.is_empty() || truth.is_empty() || !(search_radius_m > 0.0 && match_radius_m > 0.0) {
        return None;
    }
    let bin = (0.5 * match_radius_m).max(search_radius_m / 200.0);
    let half = (search_radius_m / bin).ceil() as i64;
    let side = (2 * half + 1) as usize;
    let mut votes = vec![0u32; side * side];
    let r2 = search_radius_m * search_radius_m;
    for d in detected {
        for t in truth {
            let (dn, de) = (t[0] - d[0], t[1] - d[1]);
            if dn * dn + de * de <= r2 {
                let (bn, be) = ((dn / bin).round() as i64 + half, (de / bin).round() as i64 + half);
                votes[bn as usize * side + be as usize] += 1;
            }
        }
    }
    let at = |n: i64, e: i64| -> u32 {
        if n < 0 || e < 0 || n >= side as i64 || e >= side as i64 {
            0
        } else {
            votes[n as usize * side + e as usize]
        }
    };
    let mut peaks: Vec<(u32, i64, i64)> = Vec::new();
    for n in 0..side as i64 {
        for e in 0..side as i64 {
            if at(n, e) == 0 {
                continue;
            }
            let s: u32 = (-1..=1)
                .flat_map(|a| (-1..=1).map(move |b| (a, b)))
                .map(|(a, b)| at(n + a, e + b))
                .sum();
            peaks.push((s, n, e));
        }
    }
    peaks.sort_by(|p, q| q.0.cmp(&p.0).then(p.1.cmp(&q.1)).then(p.2.cmp(&q.2)));
    let mut seeds: Vec<[f64; 2]> = Vec::new();
    for &(_, n, e) in &peaks {
        let o = [(n - half) as f64 * bin, (e - half) as f64 * bin];
        if seeds
            .iter()
            .all(|s| (s[0] - o[0]).hypot(s[1] - o[1]) > 2.0 * match_radius_m)
        {
            seeds.push(o);
        }
        if seeds.len() == 12 {
            break;
        }
    }
    let mut shifted = vec![[0.0; 2]; detected.len()];
    let mut best: Option<([f64; 2], usize)> = None;
    for seed in seeds {
        let mut o = seed;
        let mut support = 0;
        for _ in 0..5 {
            for (s, d) in shifted.iter_mut().zip(detected) {
                *s = [d[0] + o[0], d[1] + o[1]];
            }
            let pairs = match_pairs(&shifted, truth, match_radius_m);
            support = pairs.len();
            if pairs.is_empty() {
                break;
            }
            let median = |c: usize| {
                let mut r: Vec<f64> = pairs
                    .iter()
                    .map(|&(i, j, _)| truth[j][c] - shifted[i][c])
                    .collect();
                r.sort_by(f64::total_cmp);
                r[r.len() / 2]
            };
            let step = [median(0), median(1)];
            o = [o[0] + step[0], o[1] + step[1]];
            if step[0].hypot(step[1]) < 1e-4 {
                break;
            }
        }
        let better = match best {
            None => true,
            Some((b, n)) => support > n || (support == n && o[0].hypot(o[1]) < b[0].hypot(b[1])),
        };
        if better && o[0].hypot(o[1]) <= search_radius_m + match_radius_m {
            best = Some((o, support));
        }
    }
    best
}

/// How detections on a mosaic are scored against truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvaluationConfig {
    /// A detection within this distance of a true shell (after the offset) finds it, m.
    pub match_radius_m: f64,
    /// Largest georeference offset searched, m (about 3σ of the navigation).
    pub search_radius_m: f64,
    /// How many of the strongest detections vote for an offset.
    pub strongest: usize,
    /// Strong detections of a connected part of the mosaic (images linked by registration) that must
    /// agree on an offset of its own; a part with fewer takes the offset of the whole mosaic.
    pub min_component_support: usize,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        Self {
            match_radius_m: 0.015,
            search_radius_m: 1.0,
            strongest: 200,
            min_component_support: 10,
        }
    }
}

/// The georeference error of one connected part of the mosaic: one translation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ComponentOffset {
    /// The part (as numbered by the caller's `component`).
    pub component: usize,
    /// Added to this part's detections to bring them onto truth, [north, east] m.
    pub offset_m: [f64; 2],
    /// Strong detections that agree with it (one-to-one matches); 0 when the part took the whole
    /// mosaic's offset.
    pub support: usize,
    /// Detections of this part inside the coverage.
    pub detections: usize,
}

/// Detections against truth on the covered part of a mosaic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Precision and recall over the covered area.
    pub score: Score,
    /// The whole mosaic's offset: minus its georeference error.
    pub offset_m: [f64; 2],
    /// The offset of every connected part that has detections, most detections first.
    pub components: Vec<ComponentOffset>,
    /// True shells inside the coverage.
    pub truth_in_coverage: usize,
    /// Detections inside the coverage.
    pub detected_in_coverage: usize,
    /// RMS distance of matched detections from their shells after the offset, m (the mosaic's local
    /// geometric error at the shells).
    pub matched_rms_m: Option<f64>,
}

/// Scores `detected` ([north, east] on the mosaic, m, with a strength each: higher is surer) against
/// `truth`. `covered(p)` says whether a point of the mosaic (before the offset) is inside the area that
/// can be counted — the mosaic's coverage eroded by a margin; only truth that falls there after the
/// offset, and detections there, are scored. `component(p)` names the connected part of the mosaic a
/// covered point belongs to (images linked by registration move together; unlinked parts are each
/// placed by the navigation alone).
///
/// Few parameters, so the score cannot be flattered: one translation for the whole mosaic
/// ([`consensus_offset`] on the strongest detections), and one translation of its own for a connected
/// part whose strongest detections agree on it ([`EvaluationConfig::min_component_support`]); no
/// rotation, no scale, no piece that is not a part of the mosaic.
pub fn evaluate(
    detected: &[[f64; 2]],
    strength: &[f64],
    truth: &[[f64; 2]],
    cfg: &EvaluationConfig,
    covered: impl Fn([f64; 2]) -> bool,
    component: impl Fn([f64; 2]) -> usize,
) -> Evaluation {
    let inside: Vec<usize> = (0..detected.len()).filter(|&i| covered(detected[i])).collect();
    let strongest = |members: &[usize]| -> Vec<[f64; 2]> {
        let mut order = members.to_vec();
        order.sort_by(|&a, &b| {
            let (sa, sb) = (
                strength.get(a).copied().unwrap_or(0.0),
                strength.get(b).copied().unwrap_or(0.0),
            );
            sb.total_cmp(&sa).then(a.cmp(&b))
        });
        order
            .iter()
            .take(cfg.strongest.max(1))
            .map(|&i| detected[i])
            .collect()
    };
    let global = consensus_offset(
        &strongest(&inside),
        truth,
        cfg.search_radius_m,
        cfg.match_radius_m,
    )
    .filter(|&(_, n)| n >= 3)
    .map_or([0.0, 0.0], |(o, _)| o);
    let comp_of: Vec<usize> = inside.iter().map(|&i| component(detected[i])).collect();
    let mut members: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
    for (&i, &c) in inside.iter().zip(&comp_of) {
        members.entry(c).or_default().push(i);
    }
    let mut components: Vec<ComponentOffset> = members
        .iter()
        .map(|(&c, m)| {
            let own = (m.len() >= cfg.min_component_support.max(3))
                .then(|| consensus_offset(&strongest(m), truth, cfg.search_radius_m, cfg.match_radius_m))
                .flatten()
                .filter(|&(_, n)| n >= cfg.min_component_support.max(3));
            ComponentOffset {
                component: c,
                offset_m: own.map_or(global, |o| o.0),
                support: own.map_or(0, |o| o.1),
                detections: m.len(),
            }
        })
        .collect();
    components.sort_by(|a, b| {
        b.detections
            .cmp(&a.detections)
            .then(a.component.cmp(&b.component))
    });
    let offset_of = |c: usize| {
        components
            .iter()
            .find(|k| k.component == c)
            .map_or(global, |k| k.offset_m)
    };
    let aligned: Vec<[f64; 2]> = inside
        .iter()
        .zip(&comp_of)
        .map(|(&i, &c)| {
            let o = offset_of(c);
            [detected[i][0] + o[0], detected[i][1] + o[1]]
        })
        .collect();
    // A true shell is in coverage when it falls, by some part's offset, on covered mosaic of that part
    // (parts without detections take the whole mosaic's offset).
    let truth_in: Vec<[f64; 2]> = truth
        .iter()
        .filter(|t| {
            let back = |o: [f64; 2]| [t[0] - o[0], t[1] - o[1]];
            let p = back(global);
            (covered(p) && offset_of(component(p)) == global)
                || components.iter().any(|k| {
                    let p = back(k.offset_m);
                    covered(p) && component(p) == k.component
                })
        })
        .copied()
        .collect();
    let pairs = match_pairs(&aligned, &truth_in, cfg.match_radius_m);
    let rms = (!pairs.is_empty())
        .then(|| (pairs.iter().map(|p| p.2 * p.2).sum::<f64>() / pairs.len() as f64).sqrt());
    Evaluation {
        score: score(&aligned, &truth_in, cfg.match_radius_m),
        offset_m: global,
        components,
        truth_in_coverage: truth_in.len(),
        detected_in_coverage: aligned.len(),
        matched_rms_m: rms,
    }
}

/// Which connected part of a mosaic a point belongs to: the part of the blended image whose centre is
/// nearest (the blend takes each pixel from the image it is most central in).
#[derive(Debug, Clone, PartialEq)]
pub struct ComponentMap {
    /// Image centres on the ground, [north, east] m.
    centres: Vec<[f64; 2]>,
    /// Part of each image.
    part: Vec<usize>,
}

impl ComponentMap {
    /// From the blended images' centres on the ground and their connected part (e.g. from
    /// [`mosaic::Registration::linked_parts`]).
    pub fn new(centres: Vec<[f64; 2]>, part: Vec<usize>) -> Self {
        Self { centres, part }
    }

    /// The part of point `p` ([north, east] m); 0 without images.
    pub fn at(&self, p: [f64; 2]) -> usize {
        self.centres
            .iter()
            .zip(&self.part)
            .map(|(c, &k)| ((c[0] - p[0]).powi(2) + (c[1] - p[1]).powi(2), k))
            .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
            .map_or(0, |(_, k)| k)
    }
}

/// Shells per square metre on a regular grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DensityMap {
    /// North of the grid's south-west corner, m.
    pub north0: f64,
    /// East of the grid's south-west corner, m.
    pub east0: f64,
    /// Cell size, m.
    pub cell_m: f64,
    /// Cells north.
    pub rows: usize,
    /// Cells east.
    pub cols: usize,
    /// Density per cell, shells/m², row 0 southmost.
    pub per_m2: Vec<f64>,
}

/// Counts `points` ([north, east], m) into cells of `cell_m` over their bounding box.
pub fn density(points: &[[f64; 2]], cell_m: f64) -> DensityMap {
    let (mut n0, mut e0, mut n1, mut e1) =
        (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in points {
        n0 = n0.min(p[0]);
        e0 = e0.min(p[1]);
        n1 = n1.max(p[0]);
        e1 = e1.max(p[1]);
    }
    if points.is_empty() {
        return DensityMap {
            north0: 0.0,
            east0: 0.0,
            cell_m,
            rows: 0,
            cols: 0,
            per_m2: vec![],
        };
    }
    let (n0, e0) = ((n0 / cell_m).floor() * cell_m, (e0 / cell_m).floor() * cell_m);
    let rows = (((n1 - n0) / cell_m).floor() as usize + 1).min(10_000);
    let cols = (((e1 - e0) / cell_m).floor() as usize + 1).min(10_000);
    let mut per_m2 = vec![0.0; rows * cols];
    for p in points {
        let r = (((p[0] - n0) / cell_m) as usize).min(rows - 1);
        let c = (((p[1] - e0) / cell_m) as usize).min(cols - 1);
        per_m2[r * cols + c] += 1.0 / (cell_m * cell_m);
    }
    DensityMap {
        north0: n0,
        east0: e0,
        cell_m,
        rows,
        cols,
        per_m2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default detector over a whole image with no coverage mask.
    fn detect_default(img: &[f32], w: usize, h: usize, mpp: f64) -> Vec<Detection> {
        let r = Raster {
            data: img,
            width: w,
            height: h,
            valid: None,
            metres_per_pixel: mpp,
        };
        detect(&r, &TargetConfig::default()).unwrap()
    }

    #[test]
    fn three_box_passes_have_the_gaussian_variance() {
        // Blur an impulse and measure its second moment.
        let (w, h) = (101, 101);
        let mut img = vec![0.0f32; w * h];
        img[50 * w + 50] = 1.0;
        for sigma in [1.5, 3.0, 6.0] {
            let b = gaussian_blur(&img, w, h, sigma);
            let (mut m, mut var) = (0.0, 0.0);
            for x in 0..w {
                let v = b[50 * w + x] as f64;
                m += v;
                var += v * (x as f64 - 50.0).powi(2);
            }
            let measured = (var / m).sqrt();
            assert!(
                (measured - sigma).abs() < 0.12 * sigma,
                "σ {sigma}: measured {measured}"
            );
        }
    }

    #[test]
    fn scoring_matches_one_to_one() {
        let truth = [[0.0, 0.0], [1.0, 0.0]];
        let det = [[0.005, 0.0], [0.006, 0.0], [3.0, 3.0]];
        let s = score(&det, &truth, 0.015);
        assert_eq!(
            (s.true_positives, s.false_positives, s.false_negatives),
            (1, 2, 1)
        );
        assert!((s.precision - 1.0 / 3.0).abs() < 1e-12 && (s.recall - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_offset_is_found_among_clustered_false_detections() {
        use rand::{RngExt, SeedableRng};
        // Colonies of shells 2–3 cm apart; the detector finds 70% of them, 3 mm off, and as many false
        // ones, themselves clustered like shells (dark rock texture): the case where a plain vote of
        // all pairs locks on a colony-to-colony offset.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let colony = |rng: &mut rand_chacha::ChaCha8Rng, n: usize| -> Vec<[f64; 2]> {
            let c = [rng.random_range(-2.0..2.0), rng.random_range(-1.0..1.0)];
            let mut pts: Vec<[f64; 2]> = Vec::new();
            while pts.len() < n {
                let p = [
                    c[0] + rng.random_range(-0.08..0.08),
                    c[1] + rng.random_range(-0.08..0.08),
                ];
                if pts.iter().all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 0.02) {
                    pts.push(p);
                }
            }
            pts
        };
        let truth: Vec<[f64; 2]> = (0..6).flat_map(|_| colony(&mut rng, 30)).collect();
        let true_offset = [0.62, -0.41];
        let mut det: Vec<[f64; 2]> = Vec::new();
        for t in &truth {
            if rng.random::<f64>() < 0.7 {
                let (en, ee) = (rng.random_range(-0.003..0.003), rng.random_range(-0.003..0.003));
                det.push([t[0] - true_offset[0] + en, t[1] - true_offset[1] + ee]);
            }
        }
        let n_true = det.len();
        det.extend((0..5).flat_map(|_| colony(&mut rng, 26)));
        assert!(det.len() - n_true >= n_true / 2 + 10);
        let (o, support) = consensus_offset(&det, &truth, 1.0, 0.015).unwrap();
        assert!(
            (o[0] - true_offset[0]).hypot(o[1] - true_offset[1]) < 0.004,
            "{o:?} supported by {support}"
        );
        assert!(support >= n_true * 9 / 10, "{support} of {n_true}");
        // An offset beyond the search radius is not invented.
        let far: Vec<[f64; 2]> = truth.iter().map(|t| [t[0] + 3.0, t[1]]).collect();
        let got = consensus_offset(&far, &truth, 1.0, 0.015);
        // Colonies cross colonies at some offsets, by chance: a few matches, far fewer than the true
        // offset's.
        assert!(got.is_none_or(|(_, s)| s * 6 < det.len()), "{got:?}");
    }

    /// Shells on a randomly jittered 8 cm lattice over 2 × 1 m (north 0..2, east 0..1).
    fn lattice() -> Vec<[f64; 2]> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut v = Vec::new();
        for i in 0..25 {
            for j in 0..13 {
                // Jittered so no offset but the true one lines the lattice up.
                v.push([
                    i as f64 * 0.08 + rng.random_range(-0.01..0.01),
                    j as f64 * 0.08 + rng.random_range(-0.01..0.01),
                ]);
            }
        }
        v
    }

    #[test]
    fn one_translation_per_linked_part_and_nothing_more() {
        let truth = lattice();
        // Two parts: north of 1 m off by (0.21, −0.13), south of it by (0.25, 0.3).
        let off = [[0.21, -0.13], [0.25, 0.3]];
        let det: Vec<[f64; 2]> = truth
            .iter()
            .map(|t| {
                let o = off[usize::from(t[0] < 1.0)];
                [t[0] - o[0], t[1] - o[1]]
            })
            .collect();
        let strength = vec![1.0; det.len()];
        // The parts as the mosaic sees them: by the detections' own (shifted) positions.
        let mosaic_part = |p: [f64; 2]| usize::from(p[0] < 0.77);
        let covered = |_: [f64; 2]| true;
        let cfg = EvaluationConfig::default();
        let ev = evaluate(&det, &strength, &truth, &cfg, covered, mosaic_part);
        assert_eq!(ev.components.len(), 2);
        for c in &ev.components {
            let want = off[c.component];
            assert!(
                (c.offset_m[0] - want[0]).hypot(c.offset_m[1] - want[1]) < 1e-6,
                "{c:?}"
            );
        }
        assert!(
            ev.score.recall > 0.95 && ev.score.precision > 0.95,
            "{:?}",
            ev.score
        );
        // Scored as one part, the same detections can only fit half the mosaic.
        let ev1 = evaluate(&det, &strength, &truth, &cfg, covered, |_| 0);
        assert_eq!(ev1.components.len(), 1);
        assert!(
            ev1.score.recall < 0.65 && ev1.score.precision < 0.65,
            "{:?}",
            ev1.score
        );
        // A rotated mosaic (a geometric error inside one part) is not absorbed: no rotation is fitted.
        let (sn, cs) = 0.05f64.sin_cos();
        let rotated: Vec<[f64; 2]> = truth
            .iter()
            .map(|t| [cs * t[0] - sn * t[1], sn * t[0] + cs * t[1]])
            .collect();
        let evr = evaluate(&rotated, &strength, &truth, &cfg, covered, |_| 0);
        assert!(evr.score.recall < 0.5, "{:?}", evr.score);
    }

    #[test]
    fn component_map_gives_the_part_of_the_nearest_centre() {
        let map = ComponentMap::new(vec![[0.0, 0.0], [1.0, 0.0]], vec![0, 3]);
        assert_eq!(map.at([0.2, 0.1]), 0);
        assert_eq!(map.at([0.8, -0.1]), 3);
    }

    #[test]
    fn erosion_shrinks_the_coverage_by_the_margin() {
        let (w, h) = (40, 30);
        let valid: Vec<bool> = (0..w * h)
            .map(|i| (5..35).contains(&(i % w)) && (4..26).contains(&(i / w)))
            .collect();
        let e = erode_mask(&valid, w, h, 3);
        for y in 0..h {
            for x in 0..w {
                let expect = (8..32).contains(&x) && (7..23).contains(&y);
                assert_eq!(e[y * w + x], expect, "({x}, {y})");
            }
        }
    }

    #[test]
    fn one_dark_shell_is_found_once_at_its_centre_with_its_size_and_axis() {
        // A 24 × 12 mm ellipse at 0.5 mm/px, long axis at 30° from the columns, 55% darker than the
        // ground, on a gentle illumination gradient.
        let (w, h, mpp) = (240, 220, 0.0005);
        let (cx, cy, axis) = (121.3, 108.6, 30f64.to_radians());
        let (a, b) = (0.012 / mpp, 0.006 / mpp);
        let img: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let (dx, dy) = (x - cx, y - cy);
                let u = (dx * axis.cos() + dy * axis.sin()) / a;
                let v = (-dx * axis.sin() + dy * axis.cos()) / b;
                let ground = 120.0 + 0.2 * x;
                (if u * u + v * v <= 1.0 {
                    0.45 * ground
                } else {
                    ground
                }) as f32
            })
            .collect();
        let found = detect_default(&img, w, h, mpp);
        assert_eq!(found.len(), 1, "{found:?}");
        let d = found[0];
        assert!((d.col - cx).hypot(d.row - cy) < 1.5, "{d:?}");
        assert!((d.diameter_m - 0.024).abs() < 0.004, "{d:?}");
        assert!((d.width_m - 0.012).abs() < 0.004, "{d:?}");
        assert!((d.axis_rad - axis).abs() < 0.15, "{d:?}");
        assert!((d.contrast - 0.55).abs() < 0.08, "{d:?}");
        // Too coarse a raster is an error that says why, not an empty answer.
        let coarse = Raster {
            data: &img,
            width: w,
            height: h,
            valid: None,
            metres_per_pixel: 0.004,
        };
        assert!(matches!(
            detect(&coarse, &TargetConfig::default()),
            Err(TargetError::TooCoarse { .. })
        ));
    }

    #[test]
    fn cracks_and_the_edges_of_dark_areas_are_not_shells() {
        use rand::{RngExt, SeedableRng};
        // 1 mm/px: grainy ground with a lighting gradient, eight shells (two touching pairs), a winding
        // crack 3 mm wide and as dark as a shell running in from the frame's edge, and a band of darker
        // silt with a wavy edge. (A tongue of the silt shell-sized and open on less than 135° would be
        // taken for a shell: the outline test only knows the surroundings.)
        let (w, h, mpp) = (640, 420, 0.001);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let shells: [(f64, f64, f64, f64); 8] = [
            (60.0, 60.0, 24.0, 0.3),
            (150.0, 80.0, 14.0, 1.2),
            (90.0, 170.0, 20.0, -0.6),
            (110.0, 184.0, 16.0, 0.9), // touches the previous one
            (200.0, 250.0, 28.0, 2.0),
            (60.0, 320.0, 11.0, 0.0),
            (250.0, 120.0, 18.0, -1.2),
            (250.0, 141.0, 18.0, -1.0), // side by side with the previous one
        ];
        let grain: Vec<f64> = (0..w * h).map(|_| rng.random_range(-0.04..0.04)).collect();
        let img: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let mut v = 0.5 * (1.0 + grain[i]) * (0.7 + 0.3 * x / w as f64);
                // Crack: in from the top edge, winding down to the right edge.
                let yc = 0.5 * (x - 330.0) + 10.0 * (x / 30.0).sin();
                if x > 330.0 && (y - yc).abs() < 1.5 {
                    v *= 0.5;
                }
                // Darker silt below a wavy edge, 12 px high waves 150 px apart.
                if x > 330.0 && y > 300.0 - 6.0 * (1.0 + (x / 24.0).sin()) {
                    v *= 0.6;
                }
                for &(sx, sy, len, ang) in &shells {
                    let (dx, dy) = (x - sx, y - sy);
                    let u = (dx * ang.cos() + dy * ang.sin()) / (0.5 * len);
                    let q = (-dx * ang.sin() + dy * ang.cos()) / (0.275 * len);
                    if u * u + q * q <= 1.0 {
                        v *= 0.4;
                    }
                }
                v as f32
            })
            .collect();
        let found = detect_default(&img, w, h, mpp);
        let det: Vec<[f64; 2]> = found.iter().map(|d| [d.col, d.row]).collect();
        let truth: Vec<[f64; 2]> = shells.iter().map(|s| [s.0, s.1]).collect();
        let s = score(&det, &truth, 5.0);
        assert_eq!(
            (s.true_positives, s.false_positives),
            (shells.len(), 0),
            "{found:?}"
        );
    }

    #[test]
    fn density_counts_per_square_metre() {
        let d = density(&[[0.1, 0.1], [0.2, 0.3], [1.5, 0.1]], 1.0);
        assert_eq!((d.rows, d.cols), (2, 1));
        assert_eq!(d.per_m2, vec![2.0, 1.0]);
    }
}
