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
//! albedo truth, slides a patch tens of pixels along the rock's rim) are few but would rule an RMS. Before
//! the similarity is fitted, the displacement field (less a global similarity fitted to the matches that
//! agree with the coarse search) goes through the normalised median test of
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

mod median_test;
mod plane;
mod raster;
mod search;
mod similarity;

pub use median_test::{MedianTest, median_test};
pub use raster::{GeoRaster, read_geotiff, resample_onto};

use crate::MosaicError;
use plane::{Integral, Plane};
use rayon::prelude::*;
use search::{Level, Peak, search};
use serde::{Deserialize, Serialize};
use similarity::{apply_similarity, consensus_similarity, fit_similarity};

/// Parameters of the measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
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

/// A fine patch's peak, its centre (level-0 pixels) and its (column, row) on the patch grid.
type Found = (Peak, [f64; 2], [i64; 2]);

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
    // matches but only as fine as the coarse level (a scale a few tenths of a percent off leaves a gradient
    // of a quarter pixel per 96 px patch, which the test would read as disagreement); so it is refitted to
    // the fine patches that agree with it as the coarse seeds do.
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
