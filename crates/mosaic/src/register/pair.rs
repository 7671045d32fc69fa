//! One pair's registration: matching (gated by a prediction, then guided by the first fit), the robust
//! homography fit, direct refinement, and the correlation search for pairs without usable features.

use super::RegisterConfig;
use super::prepared::PreparedImage;
use crate::direct::{DirectConfig, DirectPyramid, refine_direct_pyramids, search_shift};
use crate::features::FeatureSet;
use crate::homography::{
    Correspondence, HomographyEstimator, apply, convex_hull_area, dlt, refine_lm, symmetric_transfer_sq,
};
use crate::matching::{Gate, PointGate, match_features, match_features_near_segments};
use crate::ransac::{AContrario, RansacConfig, UniformSampler, ransac};
use nalgebra::Matrix3;

/// A registered pair.
#[derive(Debug, Clone, PartialEq)]
pub struct PairRegistration {
    /// A pixels → B pixels (prepared, i.e. undistorted when a camera was given).
    pub homography: Matrix3<f64>,
    /// Putative matches (those of the guided pass when its fit was kept).
    pub matches: usize,
    /// RANSAC inliers.
    pub inliers: usize,
    /// RMS transfer error of the inliers under `homography`, pixels.
    pub rms_px: f64,
    /// Whether direct alignment refined the homography.
    pub direct_refined: bool,
    /// Inlier points of A and their images under `homography` in B.
    pub points: Vec<Correspondence>,
}

/// Why a pair was not accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PairFailure {
    /// Too few descriptor matches.
    #[error("{0} matches, too few")]
    FewMatches(usize),
    /// Too few RANSAC inliers.
    #[error("{0} inliers, too few")]
    FewInliers(usize),
    /// The consensus is one that random matches would gather too often to be evidence of an overlap.
    #[error("{inliers} inliers, not significant (log10 NFA {log10_nfa:.1})")]
    NotSignificant {
        /// Inliers of the best consensus.
        inliers: usize,
        /// log₁₀ of its number of false alarms.
        log10_nfa: f64,
    },
    /// The inliers cluster in a small part of the image.
    #[error("inliers poorly spread (hull {hull:.3} of the image, {cells} grid cells)")]
    PoorSpread {
        /// Hull area / image area.
        hull: f64,
        /// Grid cells covered.
        cells: usize,
    },
    /// The homography folds, flips or changes scale implausibly.
    #[error("implausible homography")]
    Implausible,
    /// The correlation search found no unique, well-observed shift, or direct alignment did not confirm it.
    #[error("no unique correlation peak (NCC {ncc:.2}, second {second:.2}, drop {drop:.2})")]
    NoPeak {
        /// Peak NCC.
        ncc: f64,
        /// Highest other local maximum.
        second: f64,
        /// Smallest fall of the NCC around the peak, fraction of the peak.
        drop: f64,
    },
}

/// Registers `a` to `b` without features: the shift around `gate`'s prediction (within its radius) that
/// maximises the correlation, accepted only when unique and observed in every direction, then polished by
/// direct alignment, which must accept it. The pair's correspondences are a grid of A's points in the
/// overlap and their images under the result.
pub fn register_pair_by_search(
    a: &PreparedImage,
    b: &PreparedImage,
    gate: &Gate,
    cfg: &RegisterConfig,
) -> Result<PairRegistration, PairFailure> {
    let levels = cfg.direct.levels.max(cfg.shift_search.level + 1);
    let (Some(pa), Some(pb)) = (
        DirectPyramid::from_u8(a.width, a.height, &a.pixels, levels),
        DirectPyramid::from_u8(b.width, b.height, &b.pixels, levels),
    ) else {
        return Err(PairFailure::Implausible);
    };
    let no_peak = PairFailure::NoPeak {
        ncc: f64::NAN,
        second: f64::NAN,
        drop: f64::NAN,
    };
    let sr = search_shift(&pa, &pb, &gate.homography, gate.radius_px, &cfg.shift_search).ok_or(no_peak)?;
    let rejected = || PairFailure::NoPeak {
        ncc: sr.ncc,
        second: sr.second_ncc,
        drop: sr.drop,
    };
    if !sr.accepted {
        return Err(rejected());
    }
    // The search is good to a level pixel; the prediction's small rotation and scale errors move A's
    // corners a few pixels more.
    let direct = DirectConfig {
        max_corner_shift_px: cfg.direct.max_corner_shift_px + 2.0 * (1u32 << cfg.shift_search.level) as f64,
        ..cfg.direct.clone()
    };
    let r = refine_direct_pyramids(&pa, &pb, &sr.homography, &direct);
    if !r.accepted {
        return Err(rejected());
    }
    let h = r.homography;
    if !plausible(&h, a.width, a.height) {
        return Err(PairFailure::Implausible);
    }
    // A faint texture pins the shift and rotation far better than the perspective terms, which move the
    // image corners most: the correspondences are taken from the middle of both images only.
    let (nx, ny) = (12, 9);
    let inner = |p: [f64; 2], w: usize, hh: usize| {
        p[0] >= 0.2 * w as f64 && p[1] >= 0.2 * hh as f64 && p[0] <= 0.8 * w as f64 && p[1] <= 0.8 * hh as f64
    };
    let points: Vec<Correspondence> = (0..ny)
        .flat_map(|gy| (0..nx).map(move |gx| (gx, gy)))
        .map(|(gx, gy)| {
            [
                (0.1 + 0.8 * (gx as f64 + 0.5) / nx as f64) * a.width as f64,
                (0.1 + 0.8 * (gy as f64 + 0.5) / ny as f64) * a.height as f64,
            ]
        })
        .map(|p| Correspondence {
            a: p,
            b: apply(&h, p),
        })
        .filter(|c| inner(c.a, a.width, a.height) && inner(c.b, b.width, b.height))
        .collect();
    if points.len() < cfg.min_inliers {
        return Err(PairFailure::FewInliers(points.len()));
    }
    Ok(PairRegistration {
        homography: h,
        matches: 0,
        inliers: points.len(),
        rms_px: 0.0,
        direct_refined: true,
        points,
    })
}

/// True when `h` maps A's frame to a convex quadrilateral of the same orientation and comparable area.
fn plausible(h: &Matrix3<f64>, w: usize, hh: usize) -> bool {
    let c = crate::pairs::footprint(h, w, hh);
    if c.iter().flatten().any(|v| !v.is_finite()) {
        return false;
    }
    let mut sign = 0.0;
    for k in 0..4 {
        let (p, q, r) = (c[k], c[(k + 1) % 4], c[(k + 2) % 4]);
        let z = (q[0] - p[0]) * (r[1] - q[1]) - (q[1] - p[1]) * (r[0] - q[0]);
        if k == 0 {
            sign = z.signum();
        } else if z.signum() != sign {
            return false;
        }
    }
    let area = crate::pairs::overlap_area(&c, &c);
    let a0 = ((w - 1) * (hh - 1)) as f64;
    sign > 0.0 && area > 0.4 * a0 && area < 2.5 * a0
}

/// Correspondences of matched keypoints, A → B.
fn correspondences(
    a: &FeatureSet,
    b: &FeatureSet,
    matches: &[crate::matching::Match],
) -> Vec<Correspondence> {
    matches
        .iter()
        .map(|m| {
            let (ka, kb) = (&a.keypoints[m.a], &b.keypoints[m.b]);
            Correspondence {
                a: [ka.x, ka.y],
                b: [kb.x, kb.y],
            }
        })
        .collect()
}

/// Points of a homography's minimal sample.
const HOMOGRAPHY_SAMPLE: usize = 4;

/// A homography fitted robustly to one set of correspondences.
struct RobustFit {
    h: Matrix3<f64>,
    /// The inliers under `h`.
    inliers: Vec<Correspondence>,
    /// The inlier threshold on the per-image transfer distance, pixels.
    threshold_px: f64,
    /// log₁₀ NFA of the consensus (the a-contrario evidence that it is not chance).
    log10_nfa: f64,
}

/// The inlier threshold's bounds for a pair: at least the keypoints' own localisation
/// (`ransac_threshold_px`), at most `max_threshold_fraction` of the image diagonal, beyond which the
/// points no longer describe one surface seen twice.
fn threshold_bounds(a: &PreparedImage, b: &PreparedImage, cfg: &RegisterConfig) -> (f64, f64) {
    let diag = (a.width.max(b.width) as f64).hypot(a.height.max(b.height) as f64);
    let floor = cfg.ransac_threshold_px.max(0.1);
    (floor, (cfg.max_threshold_fraction * diag).max(floor))
}

/// AC-RANSAC over `corr`, then DLT + LM on the inliers and inliers re-collected once at the threshold
/// the evidence chose (never below the keypoints' localisation floor).
fn robust_fit(
    corr: &[Correspondence],
    a: &PreparedImage,
    b: &PreparedImage,
    cfg: &RegisterConfig,
    min_consensus: usize,
    seed: u64,
) -> Result<RobustFit, PairFailure> {
    let (floor, ceiling) = threshold_bounds(a, b, cfg);
    let area = (a.width.max(b.width) * a.height.max(b.height)) as f64;
    let consensus = AContrario::new(HOMOGRAPHY_SAMPLE, area, ceiling);
    let rc = RansacConfig {
        max_iterations: cfg.ransac_max_iterations,
        min_iterations: 50,
        confidence: cfg.ransac_confidence,
    };
    let best = ransac(
        &HomographyEstimator,
        &consensus,
        &mut UniformSampler::new(seed),
        corr,
        &rc,
    )
    .ok_or(PairFailure::FewInliers(0))?;
    let (h0, h0_inv) = best.model;
    let mut res = vec![0.0; corr.len()];
    let eval = |h: &Matrix3<f64>, hi: &Matrix3<f64>, res: &mut [f64]| {
        for (r, c) in res.iter_mut().zip(corr) {
            *r = symmetric_transfer_sq(h, hi, c);
        }
        consensus.evaluate(res)
    };
    let fit0 = eval(&h0, &h0_inv, &mut res).ok_or(PairFailure::FewInliers(0))?;
    let select = |h: &Matrix3<f64>, hi: &Matrix3<f64>, t: f64| -> Vec<Correspondence> {
        let t2 = 2.0 * t * t;
        corr.iter()
            .filter(|c| symmetric_transfer_sq(h, hi, c) <= t2)
            .copied()
            .collect()
    };
    let mut t = fit0.threshold_px.clamp(floor, ceiling);
    let mut inl = select(&h0, &h0_inv, t);
    if inl.len() < min_consensus {
        return Err(PairFailure::FewInliers(inl.len()));
    }
    let mut h = refine_lm(&dlt(&inl).unwrap_or(h0), &inl, 20);
    let mut log10_nfa = fit0.log10_nfa;
    if let Some(hi) = h.try_inverse()
        && let Some(fit) = eval(&h, &hi, &mut res)
    {
        t = fit.threshold_px.clamp(floor, ceiling);
        log10_nfa = log10_nfa.min(fit.log10_nfa);
        let again = select(&h, &hi, t);
        if again.len() >= min_consensus {
            h = refine_lm(&h, &again, 20);
            inl = again;
        }
    }
    // The a-contrario threshold bounds the consensus from outside: it stops where random matches would
    // start to explain the residuals, so on a bottom with relief it also takes in points well off the
    // dominant surface, and a least-squares fit over them bends towards them. The final inliers are those
    // inside the 95 % radius of the consensus' own residual spread (σ from the median distance, robust to
    // the tail: the median of an isotropic 2-d Gaussian's radius is 1.177 σ, its 95 % radius 2.448 σ),
    // iterated until the set no longer changes; never wider than the a-contrario threshold.
    let mut dist: Vec<f64> = Vec::with_capacity(corr.len());
    for _ in 0..5 {
        let Some(hi) = h.try_inverse() else { break };
        dist.clear();
        dist.extend(
            inl.iter()
                .map(|c| (0.5 * symmetric_transfer_sq(&h, &hi, c)).sqrt()),
        );
        let mid = dist.len() / 2;
        let median = *dist.select_nth_unstable_by(mid, f64::total_cmp).1;
        let t_core = (2.448 * median / 1.177).clamp(floor, t);
        let core = select(&h, &hi, t_core);
        if core.len() < min_consensus || core.len() == inl.len() {
            break;
        }
        h = refine_lm(&h, &core, 20);
        inl = core;
        t = t_core;
    }
    Ok(RobustFit {
        h,
        inliers: inl,
        threshold_px: t,
        log10_nfa,
    })
}

/// Cells of the grid over A that balances the overlap refit (the study's reference uses the same).
const OVERLAP_GRID: [usize; 2] = [16, 12];

/// The least-squares homography of the overlap (`RegisterConfig::overlap_refit`), from `h` (the
/// consensus' fit), over `cands`; with the correspondences it rests on. `None` when too few remain.
fn overlap_refit(
    h: &Matrix3<f64>,
    cands: &[Correspondence],
    a: &PreparedImage,
    b: &PreparedImage,
    cfg: &RegisterConfig,
    min_points: usize,
) -> Option<(Matrix3<f64>, Vec<Correspondence>, f64)> {
    let diag = (a.width.max(b.width) as f64).hypot(a.height.max(b.height) as f64);
    let radius = cfg.overlap_radius_fraction * diag;
    // Duplicates (the same pair of points from both passes) counted once, in a fixed order.
    let mut near: Vec<Correspondence> = cands
        .iter()
        .filter(|c| {
            let p = apply(h, c.a);
            (p[0] - c.b[0]).hypot(p[1] - c.b[1]) < radius
        })
        .copied()
        .collect();
    let key = |c: &Correspondence| [c.a[0], c.a[1], c.b[0], c.b[1]].map(f64::to_bits);
    near.sort_by_key(key);
    near.dedup_by_key(|c| key(c));
    let [nx, ny] = OVERLAP_GRID;
    let cell = |c: &Correspondence| {
        let cx = ((c.a[0] / a.width as f64 * nx as f64).max(0.0) as usize).min(nx - 1);
        let cy = ((c.a[1] / a.height as f64 * ny as f64).max(0.0) as usize).min(ny - 1);
        cy * nx + cx
    };
    let mut by_cell: Vec<Vec<Correspondence>> = vec![Vec::new(); nx * ny];
    for c in near {
        by_cell[cell(&c)].push(c);
    }
    // Evenly chosen within a cell: the first, the last and those between at equal steps of the cell's
    // (deterministic) order.
    let k = cfg.overlap_per_cell.max(1);
    let mut set: Vec<Correspondence> = Vec::new();
    for v in &by_cell {
        if v.len() <= k {
            set.extend_from_slice(v);
        } else {
            let mut picked: Vec<usize> = (0..k)
                .map(|i| ((i * (v.len() - 1)) as f64 / (k - 1).max(1) as f64).round() as usize)
                .collect();
            picked.dedup();
            set.extend(picked.into_iter().map(|i| v[i]));
        }
    }
    let mut h = *h;
    let mut rms = f64::INFINITY;
    for _ in 0..20 {
        if set.len() < min_points {
            return None;
        }
        h = refine_lm(&dlt(&set).unwrap_or(h), &set, 20);
        let hi = h.try_inverse()?;
        let d: Vec<f64> = set
            .iter()
            .map(|c| (0.5 * symmetric_transfer_sq(&h, &hi, c)).sqrt())
            .collect();
        rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
        if d.iter().all(|&v| v <= 3.0 * rms) {
            break;
        }
        let mut it = d.iter();
        set.retain(|_| it.next().is_some_and(|&v| v <= 3.0 * rms));
    }
    Some((h, set, rms))
}

/// Matches inside windows of `radius_px` around where `h` puts each of A's features in B (and its
/// inverse each of B's in A): only the candidates inside a window are compared, found through a grid of
/// the keypoints, so the pass costs a small fraction of the unguided one.
fn match_guided(
    a: &PreparedImage,
    b: &PreparedImage,
    h: &Matrix3<f64>,
    radius_px: f64,
    cfg: &RegisterConfig,
) -> Vec<crate::matching::Match> {
    let Some(hi) = h.try_inverse() else {
        return Vec::new();
    };
    let fa: Vec<Option<[f64; 2]>> = a
        .features
        .keypoints
        .iter()
        .map(|k| Some(apply(h, [k.x, k.y])))
        .collect();
    let fb: Vec<Option<[f64; 2]>> = b
        .features
        .keypoints
        .iter()
        .map(|k| Some(apply(&hi, [k.x, k.y])))
        .collect();
    let points = PointGate {
        a: &fa,
        b: &fb,
        radius_px,
    };
    let (none_a, none_b) = (vec![None; fa.len()], vec![None; fb.len()]);
    match_features_near_segments(
        &a.features,
        &b.features,
        &cfg.matching,
        &none_a,
        &none_b,
        0.0,
        Some(&points),
    )
}

/// Registers prepared image `a` to `b`, optionally gated by a prediction.
///
/// The first fit is AC-RANSAC on the ratio-tested, mutual matches: its threshold follows this pair's
/// residuals (relief spreads any one homography's over several pixels on real photographs) and the pair
/// is accepted on the a-contrario evidence of its consensus (`max_log10_nfa`) and its spread over the
/// image. Then, when `guided_matching` is on, the features are matched again inside windows around where
/// that homography puts them: the window removes the distant look-alikes that made the ratio test drop
/// true matches, so the final fit rests on many more, better spread points. With `overlap_refit` the
/// homography is then the least-squares one of the whole overlap (see [`RegisterConfig::overlap_refit`]):
/// on a bottom with relief the consensus is one part of it, and the overlap's fit is what the mosaic's
/// seams and the global alignment need.
pub fn register_pair(
    a: &PreparedImage,
    b: &PreparedImage,
    gate: Option<&Gate>,
    cfg: &RegisterConfig,
    seed: u64,
) -> Result<PairRegistration, PairFailure> {
    // The first consensus must be both large enough (`min_inliers`) and far from chance (its NFA): a
    // handful of matches on a faint bottom can be significant and still pin the perspective terms
    // poorly, and the guided pass would only add points to that fit.
    let min_first = cfg.min_inliers.max(HOMOGRAPHY_SAMPLE + 1);
    let matches = match_features(&a.features, &b.features, gate, &cfg.matching);
    if matches.len() < min_first {
        return Err(PairFailure::FewMatches(matches.len()));
    }
    let corr = correspondences(&a.features, &b.features, &matches);
    let first = robust_fit(&corr, a, b, cfg, min_first, seed)?;
    if first.log10_nfa > cfg.max_log10_nfa {
        return Err(PairFailure::NotSignificant {
            inliers: first.inliers.len(),
            log10_nfa: first.log10_nfa,
        });
    }
    if !plausible(&first.h, a.width, a.height) {
        return Err(PairFailure::Implausible);
    }
    let mut n_matches = matches.len();
    let (mut h, mut inl) = (first.h, first.inliers);
    let mut all = corr;
    if cfg.guided_matching {
        let (floor, _) = threshold_bounds(a, b, cfg);
        let guided = match_guided(
            a,
            b,
            &h,
            (cfg.guided_radius_factor * first.threshold_px).max(2.0 * floor),
            cfg,
        );
        let gcorr = correspondences(&a.features, &b.features, &guided);
        // The window was placed by the first fit; the second keeps it only if it finds at least as much.
        if let Ok(second) = robust_fit(&gcorr, a, b, cfg, min_first, seed ^ 0x9e37_79b9)
            && second.inliers.len() >= inl.len()
            && plausible(&second.h, a.width, a.height)
        {
            h = second.h;
            inl = second.inliers;
            n_matches = guided.len();
        }
        all.extend(gcorr);
    }
    if inl.len() < cfg.min_inliers {
        return Err(PairFailure::FewInliers(inl.len()));
    }
    let pts: Vec<[f64; 2]> = inl.iter().map(|c| c.a).collect();
    let hull = convex_hull_area(&pts) / (a.width * a.height) as f64;
    let mut cells = [false; 48];
    for p in &pts {
        let cx = ((p[0] / a.width as f64 * 8.0) as usize).min(7);
        let cy = ((p[1] / a.height as f64 * 6.0) as usize).min(5);
        cells[cy * 8 + cx] = true;
    }
    let ncells = cells.iter().filter(|c| **c).count();
    if hull < cfg.min_hull_fraction || ncells < cfg.min_grid_cells {
        return Err(PairFailure::PoorSpread { hull, cells: ncells });
    }
    // The virtual correspondences of the pair: the consensus', or the overlap's when refitted.
    let mut support = inl.clone();
    // The refit takes over only where the overlap's residuals show a parallax beyond the keypoints' own
    // localisation (`ransac_threshold_px`): on a flat bottom the consensus' core is the tighter estimate.
    let (floor, _) = threshold_bounds(a, b, cfg);
    let mut relief = false;
    if cfg.overlap_refit
        && let Some((ho, set, rms)) = overlap_refit(&h, &all, a, b, cfg, min_first)
        && rms > floor
        && plausible(&ho, a.width, a.height)
    {
        h = ho;
        support = set;
        relief = true;
        // The guided windows were centred on the consensus' part of the relief: matched again around
        // the overlap's homography, within the parallax a relief can add, the other parts gain the
        // matches their look-alikes elsewhere had taken from them, and the overlap is fitted once more.
        if cfg.guided_matching {
            let diag = (a.width.max(b.width) as f64).hypot(a.height.max(b.height) as f64);
            let radius = (cfg.overlap_radius_fraction * diag).max(2.0 * floor);
            let guided = match_guided(a, b, &h, radius, cfg);
            all.extend(correspondences(&a.features, &b.features, &guided));
            if let Some((ho, set, _)) = overlap_refit(&h, &all, a, b, cfg, min_first)
                && plausible(&ho, a.width, a.height)
            {
                h = ho;
                support = set;
            }
        }
    }
    let mut direct_refined = false;
    // Where the overlap shows relief, one homography aligning all the pixels is no better defined than
    // one through all the features, and the overlap's fit is the one wanted: no direct refinement.
    if cfg.direct_refinement && !relief {
        let levels = cfg.direct.levels;
        let pyramids = DirectPyramid::from_u8(a.width, a.height, &a.pixels, levels)
            .zip(DirectPyramid::from_u8(b.width, b.height, &b.pixels, levels));
        let r = pyramids.map(|(pa, pb)| refine_direct_pyramids(&pa, &pb, &h, &cfg.direct));
        if let Some(r) = r.filter(|r| r.accepted) {
            h = r.homography;
            direct_refined = true;
        }
    }
    let hi = h.try_inverse().ok_or(PairFailure::Implausible)?;
    let rms_px =
        (inl.iter().map(|c| symmetric_transfer_sq(&h, &hi, c)).sum::<f64>() / (2 * inl.len()) as f64).sqrt();
    let points = support
        .iter()
        .map(|c| Correspondence {
            a: c.a,
            b: apply(&h, c.a),
        })
        .collect();
    Ok(PairRegistration {
        homography: h,
        matches: n_matches,
        inliers: inl.len(),
        rms_px,
        direct_refined,
        points,
    })
}
