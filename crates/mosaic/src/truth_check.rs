//! The mosaic's geometry measured against a truth orthophoto (issue 6, "Mosaic geometry"): the truth is
//! resampled onto the mosaic's grid through both georeferences, the local displacement field between the two
//! is measured by normalised cross-correlation of patches, the best similarity is removed by least squares,
//! and what is left is the mosaic's internal geometric error; the similarity's translation is its absolute
//! (georeference) error, to be compared with the navigation's own uncertainty.
//!
//! Key decision: coarse to fine over a pyramid of *both* images on the mosaic's grid. The absolute error
//! can be as large as the navigation's σ (decimetres, hundreds of mosaic pixels) while the local error to be
//! measured is a pixel; one exhaustive search at a ~1 cm level per coarse patch finds the first, and a small
//! search per level refines each fine patch from there, so the cost is a few hundred multiply-adds per pixel
//! of the mosaic whatever the error. A displacement is kept only where the mosaic patch is textured and the
//! correlation peak is high, inside the searched window and clearly above any other local peak: a wrong
//! match would otherwise read as geometric error.
//!
//! Validation: the false matches that pass the peak tests anyway (a rock flank's shading, absent from the
//! albedo truth, slides a patch tens of pixels along the rock's rim) are few but would rule an RMS. Before the similarity is fitted, the displacement field (less a global similarity
//! fitted to the matches that agree with the coarse search) goes through the normalised median test of
//! particle-image velocimetry ([`median_test`], Westerweel & Scarano 2005): a patch that disagrees with its
//! grid neighbours' median by more than `median_threshold` times their own spread (+ `median_epsilon_px`) is
//! rejected; an error shared by a region of patches, as a misplaced image's is, survives (but for the
//! region's corners). The similarity and `residual_rms_px`, `residual_median_px`, `residual_p95_px`,
//! `residual_max_px` and the offset use the validated patches only; `residual_rms_raw_px` (and `_p95_raw_`,
//! `_max_raw_`) are the same residuals over all the measured patches, after the same similarity, and
//! `patches_rejected` says how many were left out, so nothing is hidden.
//!
//! Limits: the simulator's truth is *albedo*, the mosaic shows albedo under the vehicle's lamps and the
//! relief's shading (ripples, rock faces), so only patches whose texture is albedo (stains, shells, rock
//! outlines) pass the peak tests, the fewer the less the water and the lamps mark the bottom. The coarse
//! stage searches translations only: a mosaic off by more than ~10% in scale or a few degrees in rotation
//! matches few patches (the `studies geometry-truth` program warns when so).

use crate::MosaicError;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A north-up raster in a projected CRS (a GeoTIFF's first image): grey levels, coverage, geotransform.
#[derive(Debug, Clone, PartialEq)]
pub struct GeoRaster {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Grey levels, row-major.
    pub gray: Vec<f32>,
    /// Covered pixels (alpha > 0; all when the raster has no alpha).
    pub valid: Vec<bool>,
    /// Easting of the top-left corner of pixel (0, 0), m.
    pub origin_easting_m: f64,
    /// Northing of the top-left corner of pixel (0, 0), m.
    pub origin_northing_m: f64,
    /// Pixel side, m.
    pub pixel_size_m: f64,
    /// The projected CRS's EPSG code, when the GeoTIFF names one.
    pub epsg: Option<u32>,
}

impl GeoRaster {
    /// Continuous pixel coordinates (column, row; pixel centres at integers) of a projected point.
    pub fn pixel_of(&self, easting_m: f64, northing_m: f64) -> (f64, f64) {
        (
            (easting_m - self.origin_easting_m) / self.pixel_size_m - 0.5,
            (self.origin_northing_m - northing_m) / self.pixel_size_m - 0.5,
        )
    }

    /// The projected point (easting, northing) of continuous pixel coordinates.
    pub fn point_of(&self, col: f64, row: f64) -> (f64, f64) {
        (
            self.origin_easting_m + (col + 0.5) * self.pixel_size_m,
            self.origin_northing_m - (row + 0.5) * self.pixel_size_m,
        )
    }

    /// Bilinear sample at continuous pixel coordinates; `None` outside the coverage.
    pub fn sample(&self, col: f64, row: f64) -> Option<f32> {
        if !(col >= 0.0 && row >= 0.0) {
            return None;
        }
        let (c0, r0) = (col.floor() as usize, row.floor() as usize);
        if c0 + 1 >= self.width || r0 + 1 >= self.height {
            // The last row/column: exact hits only.
            let (c, r) = (col.round() as usize, row.round() as usize);
            let exact = (col - c as f64).abs() < 1e-9 && (row - r as f64).abs() < 1e-9;
            if exact && c < self.width && r < self.height && self.valid[r * self.width + c] {
                return Some(self.gray[r * self.width + c]);
            }
            return None;
        }
        let (fx, fy) = ((col - c0 as f64) as f32, (row - r0 as f64) as f32);
        let k = r0 * self.width + c0;
        let w = self.width;
        if !(self.valid[k] && self.valid[k + 1] && self.valid[k + w] && self.valid[k + w + 1]) {
            return None;
        }
        let g = &self.gray;
        let top = g[k] + (g[k + 1] - g[k]) * fx;
        let bot = g[k + w] + (g[k + w + 1] - g[k + w]) * fx;
        Some(top + (bot - top) * fy)
    }

    /// The raster averaged over `k × k` blocks (same corner, pixel `k` times larger); a block is covered
    /// only when all its pixels are.
    pub fn box_down(&self, k: usize) -> GeoRaster {
        let k = k.max(1);
        let img = box_down(&self.gray, &self.valid, self.width, self.height, k);
        GeoRaster {
            width: img.w,
            height: img.h,
            gray: img.v,
            valid: img.ok,
            origin_easting_m: self.origin_easting_m,
            origin_northing_m: self.origin_northing_m,
            pixel_size_m: self.pixel_size_m * k as f64,
            epsg: self.epsg,
        }
    }
}

/// Reads the first (full-resolution) image of an 8-bit grey (optionally grey + alpha) north-up GeoTIFF
/// with square pixels ([`geo::geotiff::read`]); a rotated or colour raster is refused, naming the file.
pub fn read_geotiff(path: &Path) -> Result<GeoRaster, MosaicError> {
    use geo::geotiff::{GeoTiffError, Layout, Samples};
    let refuse = |reason: String| MosaicError::Image {
        file: path.to_path_buf(),
        reason,
    };
    let img = geo::geotiff::read(path).map_err(|e| match e {
        GeoTiffError::Read { problem, .. } => refuse(problem.to_string()),
        GeoTiffError::Io { source, .. } => refuse(source.to_string()),
        other => refuse(other.to_string()),
    })?;
    let t = img.georef.transform;
    let px = t.north_up_pixel_m().ok_or_else(|| {
        refuse(format!(
            "pixels must be square, positive and north-up, geotransform = {:?}",
            t.0
        ))
    })?;
    let Samples::U8(data) = img.samples else {
        return Err(refuse("expected 8-bit samples".into()));
    };
    let (gray, valid): (Vec<f32>, Vec<bool>) = match img.layout {
        Layout::GrayAlpha => data.chunks_exact(2).map(|p| (p[0] as f32, p[1] > 0)).unzip(),
        Layout::Gray => data.iter().map(|&g| (g as f32, true)).unzip(),
        other => return Err(refuse(format!("unsupported colour type {other:?}"))),
    };
    Ok(GeoRaster {
        width: img.width,
        height: img.height,
        gray,
        valid,
        origin_easting_m: t.0[0],
        origin_northing_m: t.0[3],
        pixel_size_m: px,
        epsg: match img.georef.crs {
            Some(geo::geotiff::Crs::Projected(c)) => Some(c),
            _ => None,
        },
    })
}

/// Parameters of the measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TruthCheckConfig {
    /// Side of a full-resolution patch, mosaic pixels.
    pub patch_px: usize,
    /// Spacing of the patch grid, mosaic pixels.
    pub step_px: usize,
    /// Largest absolute offset searched, m (a few navigation σ).
    pub search_m: f64,
    /// Pixel size of the coarse level of the exhaustive search, m (the pyramid level nearest to it).
    pub coarse_pixel_m: f64,
    /// Lowest accepted normalised cross-correlation at the peak.
    pub min_ncc: f64,
    /// Least margin of the peak over any other local maximum of the correlation.
    pub min_margin: f64,
    /// Lowest standard deviation of a mosaic patch, grey levels (texture).
    pub min_std: f64,
    /// Normalised median test (see [`median_test`]): a patch is rejected when its normalised residual
    /// exceeds this (Westerweel & Scarano 2005 use 2).
    pub median_threshold: f64,
    /// The test's ε, mosaic pixels: the variation from patch to patch that never counts as disagreement
    /// (a patch is rejected only beyond `median_threshold · (r_m + ε)`, at least 1 px by default).
    /// Westerweel & Scarano (2005) take 0.1 px, the noise of a PIV correlation peak; a mosaic's genuine
    /// field varies more between patches 96 px apart (the relief's parallax, a distortion's curvature,
    /// one-sided neighbourhoods at the coverage's edge), so an ε of PIV's size rejects the extremes of a
    /// smooth distortion as if they were false matches (`tests/truth_check.rs` holds such a field).
    pub median_epsilon_px: f64,
    /// Fewest measured neighbours a patch is tested against: its 8 grid neighbours when that many are
    /// measured, else its 24 in the 5 × 5 block; a patch with fewer still is not tested and kept.
    pub median_min_neighbours: usize,
    /// Most passes of the test (1: the paper's single pass; each further pass re-tests the kept patches
    /// against their kept neighbours only; passes stop early when one rejects nothing).
    pub median_passes: usize,
}

impl Default for TruthCheckConfig {
    fn default() -> Self {
        Self {
            patch_px: 96,
            step_px: 96,
            search_m: 0.6,
            coarse_pixel_m: 0.01,
            min_ncc: 0.6,
            min_margin: 0.1,
            min_std: 4.0,
            median_threshold: 2.0,
            median_epsilon_px: 0.5,
            median_min_neighbours: 3,
            median_passes: 2,
        }
    }
}

/// One measured patch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PatchDisplacement {
    /// Patch centre on the mosaic, pixels (column, row).
    pub at_px: [f64; 2],
    /// Where the mosaic's content at `at_px` lies in the truth, relative to `at_px`, mosaic pixels
    /// (column, row): truth(at + d) ≈ mosaic(at).
    pub d_px: [f64; 2],
    /// What is left of `d_px` after the best similarity, mosaic pixels.
    pub residual_px: [f64; 2],
    /// Correlation at the peak.
    pub ncc: f64,
    /// The normalised median test's residual ([`median_test`]); `None` when the patch had too few measured
    /// neighbours to be tested.
    #[serde(default)]
    pub median_residual: Option<f64>,
    /// Rejected by the normalised median test: left out of the similarity and of the validated figures.
    #[serde(default)]
    pub rejected: bool,
}

/// The result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthCheck {
    /// Mosaic pixel side, m.
    pub mosaic_pixel_m: f64,
    /// Patches tried (fully covered by both rasters).
    pub patches_tried: usize,
    /// Patches measured (textured, clear peak), validated or not.
    pub patches_used: usize,
    /// Of `patches_used`, those rejected by the normalised median test ([`median_test`]): left out of the
    /// similarity and of every figure below but the `_raw` ones. The validated patches are
    /// `patches_used − patches_rejected`.
    #[serde(default)]
    pub patches_rejected: usize,
    /// Of the validated patches, those with too few measured neighbours to be tested (kept).
    #[serde(default)]
    pub patches_untested: usize,
    /// The measured patches, rejected ones included (flagged).
    pub patches: Vec<PatchDisplacement>,
    /// RMS of the residual displacement of the validated patches after the best similarity fitted to them,
    /// mosaic pixels (the measure).
    pub residual_rms_px: f64,
    /// Median residual length of the validated patches, mosaic pixels.
    pub residual_median_px: f64,
    /// 95th percentile of the residual length of the validated patches, mosaic pixels.
    pub residual_p95_px: f64,
    /// Largest residual length of the validated patches, mosaic pixels.
    pub residual_max_px: f64,
    /// RMS of the residual displacement of all the measured patches, rejected ones included, after the same
    /// similarity (fitted to the validated ones), mosaic pixels: the figure without the median test.
    #[serde(default)]
    pub residual_rms_raw_px: f64,
    /// 95th percentile of the residual length of all the measured patches, mosaic pixels.
    #[serde(default)]
    pub residual_p95_raw_px: f64,
    /// Largest residual length of all the measured patches, mosaic pixels.
    #[serde(default)]
    pub residual_max_raw_px: f64,
    /// The mosaic's position minus the truth's, (north, east), m, at the validated patches' centroid.
    pub offset_north_east_m: [f64; 2],
    /// The similarity's scale minus 1 (mosaic too small when positive: truth = scale · mosaic).
    pub scale_error: f64,
    /// The similarity's rotation, degrees, counter-clockwise seen from above (east towards north): the truth
    /// is the mosaic turned by this much.
    pub rotation_deg: f64,
}

/// A grey plane with its coverage.
#[derive(Debug, Clone)]
struct Plane {
    w: usize,
    h: usize,
    v: Vec<f32>,
    ok: Vec<bool>,
}

impl Plane {
    fn box_down(&self, k: usize) -> Plane {
        box_down(&self.v, &self.ok, self.w, self.h, k)
    }
}

/// A `w × h` plane whose pixel (column, row) is `f(column, row)` = (value, covered), rows in parallel.
fn fill_plane(w: usize, h: usize, f: impl Fn(usize, usize) -> (f32, bool) + Sync) -> Plane {
    let mut v = vec![0.0f32; w * h];
    let mut ok = vec![false; w * h];
    v.par_chunks_mut(w.max(1))
        .zip(ok.par_chunks_mut(w.max(1)))
        .enumerate()
        .for_each(|(r, (vr, okr))| {
            for c in 0..w {
                (vr[c], okr[c]) = f(c, r);
            }
        });
    Plane { w, h, v, ok }
}

/// The `w × h` plane (`v`, `ok`) averaged over `k × k` blocks; a block is covered only when all its pixels are.
fn box_down(v: &[f32], ok: &[bool], w: usize, h: usize, k: usize) -> Plane {
    fill_plane(w / k, h / k, |c, r| {
        let (mut s, mut all) = (0.0f32, true);
        for y in r * k..(r + 1) * k {
            let row = y * w;
            for x in c * k..(c + 1) * k {
                all &= ok[row + x];
                s += v[row + x];
            }
        }
        (s / (k * k) as f32, all)
    })
}

/// Summed-area tables of one plane: values, squares and uncovered counts, for O(1) window statistics.
struct Integral {
    w1: usize,
    s: Vec<f64>,
    s2: Vec<f64>,
    bad: Vec<u32>,
}

impl Integral {
    fn new(p: &Plane) -> Self {
        let w1 = p.w + 1;
        let mut s = vec![0.0; w1 * (p.h + 1)];
        let mut s2 = vec![0.0; w1 * (p.h + 1)];
        let mut bad = vec![0u32; w1 * (p.h + 1)];
        for r in 0..p.h {
            let (mut a, mut a2, mut b) = (0.0, 0.0, 0u32);
            for c in 0..p.w {
                let x = p.v[r * p.w + c] as f64;
                a += x;
                a2 += x * x;
                b += u32::from(!p.ok[r * p.w + c]);
                let k = (r + 1) * w1 + c + 1;
                s[k] = s[k - w1] + a;
                s2[k] = s2[k - w1] + a2;
                bad[k] = bad[k - w1] + b;
            }
        }
        Self { w1, s, s2, bad }
    }

    /// (sum, sum of squares, uncovered count) over the window [x0, x0+n) × [y0, y0+n).
    fn window(&self, x0: usize, y0: usize, n: usize) -> (f64, f64, u32) {
        let w1 = self.w1;
        let (a, b, c, d) = (
            y0 * w1 + x0,
            y0 * w1 + x0 + n,
            (y0 + n) * w1 + x0,
            (y0 + n) * w1 + x0 + n,
        );
        (
            self.s[d] - self.s[b] - self.s[c] + self.s[a],
            self.s2[d] - self.s2[b] - self.s2[c] + self.s2[a],
            // (d + a) − (b + c): in this order no partial sum goes below zero.
            (self.bad[d] + self.bad[a]) - (self.bad[b] + self.bad[c]),
        )
    }
}

/// One level of the two pyramids.
struct Level {
    m: Plane,
    t: Plane,
    ti: Integral,
}

/// The correlation peak of one patch search.
#[derive(Debug, Clone, Copy)]
struct Peak {
    d: [f64; 2],
    ncc: f64,
    margin: f64,
    std: f64,
}

/// A fine patch's peak, its centre (level-0 pixels) and its (column, row) on the patch grid.
type Found = (Peak, [f64; 2], [i64; 2]);

/// Exhaustive NCC search of the `n × n` mosaic patch centred at `c` (level pixels) over integer shifts
/// `pred ± radius` in the truth; subpixel by a parabola per axis. `None` when the patch is not fully
/// covered or flat, or the peak lies on the border of the searched window.
fn search(lv: &Level, c: [f64; 2], n: usize, pred: [f64; 2], radius: i64) -> Option<Peak> {
    let half = (n / 2) as i64;
    let (x0, y0) = (c[0].round() as i64 - half, c[1].round() as i64 - half);
    let (w, h) = (lv.m.w as i64, lv.m.h as i64);
    if x0 < 0 || y0 < 0 || x0 + n as i64 > w || y0 + n as i64 > h {
        return None;
    }
    let (x0, y0) = (x0 as usize, y0 as usize);
    let mut patch = Vec::with_capacity(n * n);
    for y in y0..y0 + n {
        let row = &lv.m.v[y * lv.m.w + x0..y * lv.m.w + x0 + n];
        if lv.m.ok[y * lv.m.w + x0..y * lv.m.w + x0 + n].iter().any(|&o| !o) {
            return None;
        }
        patch.extend(row.iter().map(|&v| v as f64));
    }
    let nn = (n * n) as f64;
    let mean = patch.iter().sum::<f64>() / nn;
    patch.iter_mut().for_each(|v| *v -= mean);
    let ss = patch.iter().map(|v| v * v).sum::<f64>();
    let std = (ss / nn).sqrt();
    if std < 1e-6 {
        return None;
    }
    let side = (2 * radius + 1) as usize;
    let mut score = vec![f64::NEG_INFINITY; side * side];
    let (px, py) = (pred[0].round() as i64, pred[1].round() as i64);
    let (tw, th) = (lv.t.w as i64, lv.t.h as i64);
    let mut any = false;
    for sy in -radius..=radius {
        let ty = y0 as i64 + py + sy;
        if ty < 0 || ty + n as i64 > th {
            continue;
        }
        for sx in -radius..=radius {
            let tx = x0 as i64 + px + sx;
            if tx < 0 || tx + n as i64 > tw {
                continue;
            }
            let (tx, ty) = (tx as usize, ty as usize);
            let (s, s2, bad) = lv.ti.window(tx, ty, n);
            if bad > 0 {
                continue;
            }
            let var = s2 - s * s / nn;
            if var <= 1e-9 {
                continue;
            }
            let mut dot = 0.0;
            for r in 0..n {
                let trow = &lv.t.v[(ty + r) * lv.t.w + tx..(ty + r) * lv.t.w + tx + n];
                let prow = &patch[r * n..r * n + n];
                dot += prow.iter().zip(trow).map(|(a, &b)| a * b as f64).sum::<f64>();
            }
            score[(sy + radius) as usize * side + (sx + radius) as usize] = dot / (ss * var).sqrt();
            any = true;
        }
    }
    if !any {
        return None;
    }
    let (mut bi, mut best) = (0usize, f64::NEG_INFINITY);
    for (k, &s) in score.iter().enumerate() {
        if s > best {
            best = s;
            bi = k;
        }
    }
    let (bx, by) = (bi % side, bi / side);
    let at = |x: usize, y: usize| score[y * side + x];
    if bx == 0 || by == 0 || bx + 1 == side || by + 1 == side {
        return None;
    }
    let (l, r, u, d) = (at(bx - 1, by), at(bx + 1, by), at(bx, by - 1), at(bx, by + 1));
    if !(l.is_finite() && r.is_finite() && u.is_finite() && d.is_finite()) {
        return None;
    }
    // The best other local maximum, more than two cells from the peak.
    let mut second = f64::NEG_INFINITY;
    for y in 0..side {
        for x in 0..side {
            let s = at(x, y);
            if !s.is_finite() || (x.abs_diff(bx) <= 2 && y.abs_diff(by) <= 2) || s <= second {
                continue;
            }
            let mut is_max = true;
            'n: for yy in y.saturating_sub(1)..(y + 2).min(side) {
                for xx in x.saturating_sub(1)..(x + 2).min(side) {
                    if (xx, yy) != (x, y) && at(xx, yy) > s {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                second = s;
            }
        }
    }
    let vertex = |a: f64, b: f64, c: f64| {
        let den = a - 2.0 * b + c;
        if den < 0.0 {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let dx = (px + bx as i64 - radius) as f64 + vertex(l, best, r);
    let dy = (py + by as i64 - radius) as f64 + vertex(u, best, d);
    // The patch was taken at the rounded centre: the displacement is the same at `c`.
    Some(Peak {
        d: [dx, dy],
        ncc: best,
        margin: if second.is_finite() { best - second } else { 1.0 },
        std,
    })
}

/// The least-squares similarity `q ≈ [a −b; b a] p + t` (returns a, b, tx, ty).
fn fit_similarity(p: &[[f64; 2]], q: &[[f64; 2]]) -> [f64; 4] {
    let n = p.len() as f64;
    let mp = p
        .iter()
        .fold([0.0, 0.0], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let mq = q
        .iter()
        .fold([0.0, 0.0], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let (mut sa, mut sb, mut den) = (0.0, 0.0, 0.0);
    for (a, b) in p.iter().zip(q) {
        let (x, y) = (a[0] - mp[0], a[1] - mp[1]);
        let (u, v) = (b[0] - mq[0], b[1] - mq[1]);
        sa += x * u + y * v;
        sb += x * v - y * u;
        den += x * x + y * y;
    }
    let (a, b) = if den > 0.0 {
        (sa / den, sb / den)
    } else {
        (1.0, 0.0)
    };
    [
        a,
        b,
        mq[0] - (a * mp[0] - b * mp[1]),
        mq[1] - (b * mp[0] + a * mp[1]),
    ]
}

fn apply_similarity(s: &[f64; 4], p: [f64; 2]) -> [f64; 2] {
    [s[0] * p[0] - s[1] * p[1] + s[2], s[1] * p[0] + s[0] * p[1] + s[3]]
}

/// The similarity `c ↦ c + d` agreed by most matches (within `tol`), refitted on its inliers.
fn consensus_similarity(matches: &[([f64; 2], [f64; 2])], tol: f64) -> [f64; 4] {
    let p: Vec<[f64; 2]> = matches.iter().map(|m| m.0).collect();
    let q: Vec<[f64; 2]> = matches.iter().map(|(c, d)| [c[0] + d[0], c[1] + d[1]]).collect();
    let n = p.len();
    let inliers = |s: &[f64; 4]| -> Vec<usize> {
        (0..n)
            .filter(|&k| {
                let e = apply_similarity(s, p[k]);
                (q[k][0] - e[0]).hypot(q[k][1] - e[1]) <= tol
            })
            .collect()
    };
    // A single match gives a translation hypothesis too (a small mosaic may have few coarse patches).
    let mut best: (usize, [f64; 4]) = (0, [1.0, 0.0, 0.0, 0.0]);
    let stride = (n * n / 60_000).max(1);
    for i in 0..n {
        let t = [1.0, 0.0, q[i][0] - p[i][0], q[i][1] - p[i][1]];
        let c = inliers(&t).len();
        if c > best.0 {
            best = (c, t);
        }
        for j in (i + 1..n).step_by(stride) {
            let s = fit_similarity(&[p[i], p[j]], &[q[i], q[j]]);
            let scale = s[0].hypot(s[1]);
            if !(0.5..2.0).contains(&scale) {
                continue;
            }
            let c = inliers(&s).len();
            if c > best.0 {
                best = (c, s);
            }
        }
    }
    let inl = inliers(&best.1);
    if inl.len() >= 2 {
        let pi: Vec<[f64; 2]> = inl.iter().map(|&k| p[k]).collect();
        let qi: Vec<[f64; 2]> = inl.iter().map(|&k| q[k]).collect();
        fit_similarity(&pi, &qi)
    } else {
        best.1
    }
}

/// The median of `v` (the mean of the two middle values when their number is even); `v` is reordered.
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The outcome of [`median_test`], one entry per vector.
#[derive(Debug, Clone, PartialEq)]
pub struct MedianTest {
    /// The normalised residual of the vector's last test (the one that rejected it, for a rejected
    /// vector); `None` when it had too few measured neighbours to be tested.
    pub residual: Vec<Option<f64>>,
    /// Rejected as an outlier.
    pub rejected: Vec<bool>,
    /// Passes run (the last one rejected nothing).
    pub passes: usize,
}

/// The normalised median test of a displacement field (Westerweel & Scarano 2005, "Universal outlier
/// detection for PIV data", Exp. Fluids 39:1096): `cells[k]` is vector `k`'s (column, row) on the patch
/// grid, `d[k]` its displacement, px.
///
/// A vector's neighbours are the measured vectors among its 8 grid neighbours, or among the 24 of its
/// 5 × 5 block when fewer than `cfg.median_min_neighbours` of the 8 are measured; with fewer still it is not
/// tested, and kept. With `m` the neighbours' component-wise median and `r_m` the median of their distances
/// `|d_i − m|`, its normalised residual is `|d − m| / (r_m + ε)` (`ε` = `cfg.median_epsilon_px`), and it is
/// rejected above `cfg.median_threshold`. Lengths are Euclidean (the paper writes the test per component;
/// the length form does not depend on the axes). The test is repeated, up to `cfg.median_passes` passes in
/// all, on the vectors still kept, each against its kept neighbours only, until a pass rejects nothing:
/// two or three neighbouring false matches that slid the same way along one rock rim are each other's
/// majority in the first pass, not once their rejected neighbours are gone (the true-pose ortho-mosaic of
/// the demo dive: one pass leaves a 39 px match, two leave none over 1.6 px). More passes peel regions of
/// genuine but steeply varying error (the estimated mosaic's worst region loses patches at each pass),
/// hence the default of 2.
///
/// A false match differs from its neighbours and is rejected; an error shared by a region of patches (a
/// misplaced image covers some 6 × 8 of them) is its own neighbours' median and survives, but for the
/// region's corners, whose 8 neighbours are mostly outside it (and any region of fewer than about 3 × 3
/// patches). A smooth field's gradient widens `r_m`: remove the global similarity from `d` first.
pub fn median_test(cells: &[[i64; 2]], d: &[[f64; 2]], cfg: &TruthCheckConfig) -> MedianTest {
    let at: std::collections::HashMap<[i64; 2], usize> =
        cells.iter().enumerate().map(|(k, &c)| (c, k)).collect();
    let min_n = cfg.median_min_neighbours.max(1);
    let mut residual = vec![None; cells.len()];
    let mut rejected = vec![false; cells.len()];
    let mut passes = 0;
    loop {
        passes += 1;
        let kept_neighbours = |c: [i64; 2], reach: i64| -> Vec<usize> {
            let mut out = Vec::new();
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    if (dx, dy) != (0, 0)
                        && let Some(&k) = at.get(&[c[0] + dx, c[1] + dy])
                        && !rejected[k]
                    {
                        out.push(k);
                    }
                }
            }
            out
        };
        let tested: Vec<(usize, Option<f64>)> = (0..cells.len())
            .filter(|&k| !rejected[k])
            .map(|k| {
                let mut nb = kept_neighbours(cells[k], 1);
                if nb.len() < min_n {
                    nb = kept_neighbours(cells[k], 2);
                }
                if nb.len() < min_n {
                    return (k, None);
                }
                let mut xs: Vec<f64> = nb.iter().map(|&i| d[i][0]).collect();
                let mut ys: Vec<f64> = nb.iter().map(|&i| d[i][1]).collect();
                let m = [median(&mut xs), median(&mut ys)];
                let mut rs: Vec<f64> = nb
                    .iter()
                    .map(|&i| (d[i][0] - m[0]).hypot(d[i][1] - m[1]))
                    .collect();
                let rm = median(&mut rs);
                (
                    k,
                    Some((d[k][0] - m[0]).hypot(d[k][1] - m[1]) / (rm + cfg.median_epsilon_px)),
                )
            })
            .collect();
        let mut any = false;
        for (k, r) in tested {
            residual[k] = r;
            // A NaN residual (a NaN displacement) is rejected too.
            if r.is_some_and(|r| r > cfg.median_threshold || r.is_nan()) {
                rejected[k] = true;
                any = true;
            }
        }
        if !any || passes >= cfg.median_passes {
            break;
        }
    }
    MedianTest {
        residual,
        rejected,
        passes,
    }
}

/// Resamples `truth` onto `mosaic`'s grid (bilinear, after a box prefilter when the truth is much finer),
/// through both georeferences.
pub fn resample_onto(truth: &GeoRaster, mosaic: &GeoRaster) -> (Vec<f32>, Vec<bool>) {
    let k = (mosaic.pixel_size_m / truth.pixel_size_m).floor() as usize;
    let pre;
    let src = if k >= 2 {
        pre = truth.box_down(k);
        &pre
    } else {
        truth
    };
    let p = fill_plane(mosaic.width, mosaic.height, |c, r| {
        let (e, nth) = mosaic.point_of(c as f64, r as f64);
        let (tc, tr) = src.pixel_of(e, nth);
        src.sample(tc, tr).map_or((0.0, false), |g| (g, true))
    });
    (p.v, p.ok)
}

/// Measures the mosaic's geometry against the truth orthophoto (both in the same projected CRS).
pub fn truth_check(
    mosaic: &GeoRaster,
    truth: &GeoRaster,
    cfg: &TruthCheckConfig,
) -> Result<TruthCheck, MosaicError> {
    if let (Some(a), Some(b)) = (mosaic.epsg, truth.epsg)
        && a != b
    {
        return Err(MosaicError::BadInput(format!(
            "the mosaic is in EPSG:{a}, the truth in EPSG:{b}"
        )));
    }
    if cfg.patch_px < 8 || cfg.step_px == 0 {
        return Err(MosaicError::BadInput(format!(
            "truth check: patch_px {} (≥ 8) and step_px {} (> 0)",
            cfg.patch_px, cfg.step_px
        )));
    }
    if !(cfg.median_threshold > 0.0 && cfg.median_epsilon_px > 0.0) {
        return Err(MosaicError::BadInput(format!(
            "truth check: median_threshold {} and median_epsilon_px {} must be positive",
            cfg.median_threshold, cfg.median_epsilon_px
        )));
    }
    let (tv, tok) = resample_onto(truth, mosaic);
    let t = Plane {
        w: mosaic.width,
        h: mosaic.height,
        v: tv,
        ok: tok,
    };
    let base = Level {
        m: Plane {
            w: mosaic.width,
            h: mosaic.height,
            v: mosaic.gray.clone(),
            ok: mosaic.valid.clone(),
        },
        ti: Integral::new(&t),
        t,
    };
    let px_m = mosaic.pixel_size_m;
    let coarse = ((cfg.coarse_pixel_m / px_m).log2().round().max(0.0) as usize).min(8);
    let mut levels = vec![base];
    for _ in 0..coarse {
        let prev = levels.last().expect("level 0 is there");
        if prev.m.w < 64 || prev.m.h < 64 {
            break;
        }
        let (m, t) = (prev.m.box_down(2), prev.t.box_down(2));
        let ti = Integral::new(&t);
        levels.push(Level { m, t, ti });
    }
    let top = levels.len() - 1;
    let f_top = (1usize << top) as f64;

    // Coarse: exhaustive search over the whole offset range on a grid of patches at the top level.
    let cn = 32usize.min(levels[top].m.w.min(levels[top].m.h) / 2).max(8);
    let radius_top = ((cfg.search_m / (px_m * f_top)).ceil() as i64).max(2);
    let lt = &levels[top];
    let mut coarse_centres = Vec::new();
    let mut y = cn as f64 / 2.0;
    while y + cn as f64 / 2.0 <= lt.m.h as f64 {
        let mut x = cn as f64 / 2.0;
        while x + cn as f64 / 2.0 <= lt.m.w as f64 {
            coarse_centres.push([x, y]);
            x += cn as f64 / 2.0;
        }
        y += cn as f64 / 2.0;
    }
    let coarse_found: Vec<([f64; 2], [f64; 2])> = coarse_centres
        .par_iter()
        .filter_map(|&c| {
            let p = search(lt, c, cn, [0.0, 0.0], radius_top)?;
            (p.ncc >= cfg.min_ncc && p.margin >= cfg.min_margin).then(|| {
                let c0 = [(c[0] + 0.5) * f_top - 0.5, (c[1] + 0.5) * f_top - 0.5];
                (c0, [p.d[0] * f_top, p.d[1] * f_top])
            })
        })
        .collect();
    if coarse_found.is_empty() {
        return Err(MosaicError::BadInput(format!(
            "truth check: no coarse patch of the mosaic found in the truth within {} m",
            cfg.search_m
        )));
    }
    // The coarse matches' consensus similarity (two-point hypotheses, all pairs up to a few hundred
    // matches): false coarse matches must not seed the fine search.
    let tol = 4.0 * f_top;
    let sim = consensus_similarity(&coarse_found, tol);
    let seeds: Vec<([f64; 2], [f64; 2])> = coarse_found
        .iter()
        .copied()
        .filter(|(c, d)| {
            let s = apply_similarity(&sim, *c);
            (c[0] + d[0] - s[0]).hypot(c[1] + d[1] - s[1]) <= tol
        })
        .collect();
    tracing::debug!(
        "coarse level {top}: {} of {} patches found, {} agree with the similarity {sim:?}",
        coarse_found.len(),
        coarse_centres.len(),
        seeds.len()
    );
    if seeds.len() < 3 {
        return Err(MosaicError::BadInput(format!(
            "truth check: only {} coarse patches agree on where the mosaic lies in the truth",
            seeds.len()
        )));
    }

    // Fine: every patch of the level-0 grid, seeded by its nearest coarse patch, refined level by level.
    let mut centres = Vec::new();
    let mut cells = Vec::new();
    let half = cfg.patch_px as f64 / 2.0;
    let mut y = half;
    for row in 0i64.. {
        if y + half > mosaic.height as f64 {
            break;
        }
        let mut x = half;
        for col in 0i64.. {
            if x + half > mosaic.width as f64 {
                break;
            }
            centres.push([x, y]);
            cells.push([col, row]);
            x += cfg.step_px as f64;
        }
        y += cfg.step_px as f64;
    }
    let near_r2 = (cn as f64 * f_top).powi(2);
    let results: Vec<Option<Found>> = centres
        .par_iter()
        .zip(&cells)
        .map(|(&c, &cell)| {
            let s = apply_similarity(&sim, c);
            let mut pred = [s[0] - c[0], s[1] - c[1]];
            let mut bestd2 = near_r2;
            for (cc, d) in &seeds {
                let d2 = (cc[0] - c[0]).powi(2) + (cc[1] - c[1]).powi(2);
                if d2 < bestd2 {
                    bestd2 = d2;
                    pred = *d;
                }
            }
            for l in (1..top).rev() {
                let f = (1usize << l) as f64;
                let n = (cfg.patch_px >> l).max(24);
                let cl = [(c[0] + 0.5) / f - 0.5, (c[1] + 0.5) / f - 0.5];
                if let Some(p) = search(&levels[l], cl, n, [pred[0] / f, pred[1] / f], 4) {
                    pred = [p.d[0] * f, p.d[1] * f];
                }
            }
            let p = search(&levels[0], c, cfg.patch_px, pred, 3)?;
            (p.ncc >= cfg.min_ncc && p.margin >= cfg.min_margin && p.std >= cfg.min_std)
                .then_some((p, c, cell))
        })
        .collect();
    let patches_tried = centres
        .iter()
        .filter(|c| {
            let (x0, y0) = ((c[0] - half) as usize, (c[1] - half) as usize);
            (y0..y0 + cfg.patch_px).all(|y| {
                (x0..x0 + cfg.patch_px)
                    .all(|x| mosaic.valid[y * mosaic.width + x] && levels[0].t.ok[y * mosaic.width + x])
            })
        })
        .count();
    let found: Vec<Found> = results.into_iter().flatten().collect();
    if found.len() < 3 {
        return Err(MosaicError::BadInput(format!(
            "truth check: only {} textured patches with a clear correlation peak",
            found.len()
        )));
    }
    // Validation before the fit: the normalised median test on the field less a global similarity, so that
    // what is left varies little from patch to patch. The coarse consensus similarity is robust to false
    // matches but only as fine as the coarse level (its scale off by 0.3% on the demo dive: 0.25 px of
    // gradient per patch); refitted to the fine patches that agree with it as the coarse seeds do.
    let q: Vec<[f64; 2]> = found
        .iter()
        .map(|(pk, c, _)| [c[0] + pk.d[0], c[1] + pk.d[1]])
        .collect();
    let agree: Vec<usize> = (0..found.len())
        .filter(|&k| {
            let s = apply_similarity(&sim, found[k].1);
            (q[k][0] - s[0]).hypot(q[k][1] - s[1]) <= tol
        })
        .collect();
    let detrend = if agree.len() >= 3 {
        let pa: Vec<[f64; 2]> = agree.iter().map(|&k| found[k].1).collect();
        let qa: Vec<[f64; 2]> = agree.iter().map(|&k| q[k]).collect();
        fit_similarity(&pa, &qa)
    } else {
        sim
    };
    let field: Vec<[f64; 2]> = found
        .iter()
        .zip(&q)
        .map(|((_, c, _), qq)| {
            let s = apply_similarity(&detrend, *c);
            [qq[0] - s[0], qq[1] - s[1]]
        })
        .collect();
    let found_cells: Vec<[i64; 2]> = found.iter().map(|f| f.2).collect();
    let MedianTest {
        residual: tests,
        rejected,
        passes,
    } = median_test(&found_cells, &field, cfg);
    let kept: Vec<usize> = (0..found.len()).filter(|&k| !rejected[k]).collect();
    tracing::debug!(
        "median test: {} of {} rejected in {passes} passes",
        found.len() - kept.len(),
        found.len()
    );
    if kept.len() < 3 {
        return Err(MosaicError::BadInput(format!(
            "truth check: only {} of {} measured patches pass the normalised median test",
            kept.len(),
            found.len()
        )));
    }
    let p_kept: Vec<[f64; 2]> = kept.iter().map(|&k| found[k].1).collect();
    let q_kept: Vec<[f64; 2]> = kept.iter().map(|&k| q[k]).collect();
    let [a, b, tx, ty] = fit_similarity(&p_kept, &q_kept);
    let mut patches = Vec::with_capacity(found.len());
    for (k, ((pk, c, _), qq)) in found.iter().zip(&q).enumerate() {
        let s = [a * c[0] - b * c[1] + tx, b * c[0] + a * c[1] + ty];
        patches.push(PatchDisplacement {
            at_px: *c,
            d_px: pk.d,
            residual_px: [qq[0] - s[0], qq[1] - s[1]],
            ncc: pk.ncc,
            median_residual: tests[k],
            rejected: rejected[k],
        });
    }
    // (RMS, median, p95, max) of the residual lengths of the patches `keep` selects.
    let stats = |keep: &dyn Fn(&PatchDisplacement) -> bool| {
        let mut lens: Vec<f64> = patches
            .iter()
            .filter(|p| keep(p))
            .map(|p| p.residual_px[0].hypot(p.residual_px[1]))
            .collect();
        lens.sort_by(f64::total_cmp);
        let pct = |f: f64| lens[((lens.len() - 1) as f64 * f).round() as usize];
        let rms = (lens.iter().map(|l| l * l).sum::<f64>() / lens.len() as f64).sqrt();
        [rms, pct(0.5), pct(0.95), lens[lens.len() - 1]]
    };
    let [rms, med, p95, max] = stats(&|p| !p.rejected);
    let [rms_raw, _, p95_raw, max_raw] = stats(&|_| true);
    let n = kept.len() as f64;
    let mean_d = kept.iter().fold([0.0, 0.0], |s, &k| {
        [s[0] + found[k].0.d[0] / n, s[1] + found[k].0.d[1] / n]
    });
    let patches_rejected = found.len() - kept.len();
    Ok(TruthCheck {
        mosaic_pixel_m: px_m,
        patches_tried,
        patches_used: found.len(),
        patches_rejected,
        patches_untested: tests.iter().filter(|t| t.is_none()).count(),
        patches,
        residual_rms_px: rms,
        residual_median_px: med,
        residual_p95_px: p95,
        residual_max_px: max,
        residual_rms_raw_px: rms_raw,
        residual_p95_raw_px: p95_raw,
        residual_max_raw_px: max_raw,
        // The mosaic shows at x what truly lies at x + d: the mosaic is displaced by −d (rows run south).
        offset_north_east_m: [mean_d[1] * px_m, -mean_d[0] * px_m],
        scale_error: a.hypot(b) - 1.0,
        // Rows run south: a turn by +θ on the raster's (column, row) axes is −θ on (east, north).
        rotation_deg: -b.atan2(a).to_degrees(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integral_windows_equal_brute_force_sums_over_holes() {
        // Uncovered pixels scattered so that window corners see every ordering of the partial counts.
        let (w, h) = (23, 17);
        let plane = Plane {
            w,
            h,
            v: (0..w * h).map(|k| ((k * 37) % 11) as f32).collect(),
            ok: (0..w * h).map(|k| (k * 7919) % 5 != 0).collect(),
        };
        let ii = Integral::new(&plane);
        for n in [1, 4, 9] {
            for y0 in 0..=h - n {
                for x0 in 0..=w - n {
                    let (mut s, mut s2, mut bad) = (0.0, 0.0, 0u32);
                    for y in y0..y0 + n {
                        for x in x0..x0 + n {
                            let v = plane.v[y * w + x] as f64;
                            s += v;
                            s2 += v * v;
                            bad += u32::from(!plane.ok[y * w + x]);
                        }
                    }
                    let got = ii.window(x0, y0, n);
                    assert!(
                        (got.0 - s).abs() < 1e-9 && (got.1 - s2).abs() < 1e-9,
                        "({x0}, {y0}, {n})"
                    );
                    assert_eq!(got.2, bad, "({x0}, {y0}, {n})");
                }
            }
        }
    }

    #[test]
    fn the_similarity_fit_recovers_a_known_similarity() {
        let (a, b, tx, ty) = (1.01 * 0.3f64.cos(), 1.01 * 0.3f64.sin(), 5.0, -2.0);
        let p: Vec<[f64; 2]> = (0..20)
            .map(|k| [(k % 5) as f64 * 10.0, (k / 5) as f64 * 7.0])
            .collect();
        let q: Vec<[f64; 2]> = p
            .iter()
            .map(|v| [a * v[0] - b * v[1] + tx, b * v[0] + a * v[1] + ty])
            .collect();
        let s = fit_similarity(&p, &q);
        for (x, y) in s.iter().zip([a, b, tx, ty]) {
            assert!((x - y).abs() < 1e-9, "{s:?}");
        }
    }
}
