//! The registration driver (§5.1–5.4): prepare every image once, register consecutive pairs, align
//! globally, then repeatedly look for non-consecutive overlaps with the improved placements and re-align,
//! until no new pair is found.
//!
//! Key decision: each pair is registered with a *prediction* (from the navigation, later from the current
//! alignment) that gates the matching, and every accepted homography is polished by direct alignment of the
//! prepared images before it enters the global alignment, as virtual correspondences (the inlier feature
//! points of A and where the refined homography puts them in B). The features decide *which* pixels belong
//! together; all the pixels decide *where*.

use crate::align::{AlignConfig, NavPrior, PairConstraint, align};
use crate::bundle::{BundleCamera, BundleConfig, BundleInput, BundleStats, TiePoint, bundle_adjust};
use crate::direct::{DirectConfig, DirectPyramid, ShiftSearchConfig, refine_direct_pyramids, search_shift};
use crate::features::{
    FeatureDetector, FeatureSet, GrayImage, NormaliseConfig, Surf, SurfConfig, Undistorter, load_gray,
    normalise_illumination, read_cache, write_cache,
};
use crate::homography::{
    Correspondence, HomographyEstimator, apply, convex_hull_area, dlt, refine_lm, symmetric_transfer_sq,
};
use crate::matching::{Gate, MatchConfig, PointGate, match_features, match_features_near_segments};
use crate::pairs::{candidate_pairs, footprint};
use crate::ransac::{AContrario, RansacConfig, UniformSampler, ransac};
use crate::{ImagePlacement, MosaicError};
use nalgebra::Matrix3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

/// One image and the navigation at its time, as the CLI builds it from nav.csv and the log's altitude.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseInput {
    /// The image file.
    pub file: PathBuf,
    /// Dive-clock time, s.
    pub time: f64,
    /// Vehicle north in {W}, m.
    pub north: f64,
    /// Vehicle east in {W}, m.
    pub east: f64,
    /// Vehicle yaw, radians, clockwise from north.
    pub yaw_rad: f64,
    /// Distance from the camera to the bottom along the optical axis, m.
    pub altitude_m: f64,
    /// Standard deviation of that sounding, m (the echosounder's own); NaN when unknown: the bundle
    /// adjustment's `sigma_altitude_m` then.
    #[serde(default = "f64_nan")]
    pub sigma_altitude: f64,
    /// Standard deviation of north, m.
    pub sigma_north: f64,
    /// Standard deviation of east, m.
    pub sigma_east: f64,
    /// Standard deviation of yaw, radians.
    pub sigma_yaw: f64,
    /// Vehicle depth in {W} (down), m, from the pressure sensor through the navigation; NaN when unknown
    /// (no bundle adjustment then: the mosaic is planar).
    #[serde(default = "f64_nan")]
    pub depth_m: f64,
    /// Standard deviation of the depth, m.
    #[serde(default = "f64_nan")]
    pub sigma_depth: f64,
    /// Vehicle roll and pitch, radians, when the navigation has them (0 otherwise: the survey vehicle is
    /// passively level to tenths of a degree).
    #[serde(default)]
    pub roll_pitch_rad: [f64; 2],
    /// The navigation's dead reckoning at the image's time: its velocity integrated along its heading
    /// from any fixed start, north, east, m; NaN when the navigation has no velocity. The bundle
    /// adjustment's consecutive displacements come from it when both images have it, else from
    /// `north`/`east`: a forward filter's positions jump at every acoustic fix (the 150 s mequinenza
    /// dive's filtered nav.csv: 29 mm RMS over 1 s against 7.5 mm for its velocity integrated), and even a
    /// smoother's may follow them.
    #[serde(default = "f64_nan2")]
    pub dead_reckoning: [f64; 2],
}

fn f64_nan2() -> [f64; 2] {
    [f64::NAN; 2]
}

fn f64_nan() -> f64 {
    f64::NAN
}

/// Parameters of the whole registration (one TOML section `[register]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RegisterConfig {
    /// Illumination normalisation.
    pub normalise: NormaliseConfig,
    /// SURF.
    pub surf: SurfConfig,
    /// Descriptor matching.
    pub matching: MatchConfig,
    /// The smallest RANSAC inlier threshold on the transfer error in each image, pixels: the keypoints'
    /// own localisation. Above it the threshold is chosen per pair by the a-contrario rule, from the
    /// spread of that pair's residuals (relief, lens, rolling of the vehicle).
    pub ransac_threshold_px: f64,
    /// The largest inlier threshold, as a fraction of the image diagonal: a consensus spread wider than
    /// this is not one surface seen twice.
    pub max_threshold_fraction: f64,
    /// A pair is accepted only when its consensus has log₁₀ NFA at most this: the expected number of
    /// consensus sets that large and that tight among uniformly random matches is below 10^this
    /// (0: fewer than one false alarm expected).
    pub max_log10_nfa: f64,
    /// Match the features a second time inside windows around where the first fit puts them, and fit
    /// again (kept when it finds at least as many inliers).
    pub guided_matching: bool,
    /// The guided windows' radius, as a multiple of the first fit's inlier threshold (relief moves
    /// points off any one homography by about that threshold).
    pub guided_radius_factor: f64,
    /// RANSAC iterations, at most.
    pub ransac_max_iterations: usize,
    /// RANSAC confidence for the adaptive stop.
    pub ransac_confidence: f64,
    /// A pair needs at least this many inliers.
    pub min_inliers: usize,
    /// … whose convex hull covers at least this fraction of the image …
    pub min_hull_fraction: f64,
    /// … and at least this many cells of an 8×6 grid over the image.
    pub min_grid_cells: usize,
    /// Refine accepted homographies by direct alignment.
    pub direct_refinement: bool,
    /// … also when the bundle adjustment runs. Off by default: the adjustment starts from the navigation
    /// and matches its own features, so the pairs' homographies only steer which loop candidates are
    /// tried, and the 301-image Mequinenza dive's mosaic is byte-identical without the refinement (which
    /// was a third of the registration's time). The correlation search fallback still refines, as
    /// its check.
    pub direct_refinement_with_bundle: bool,
    /// Direct alignment parameters.
    pub direct: DirectConfig,
    /// The matching gate's radius is this many σ of the predicted relative position …
    pub gate_sigma: f64,
    /// … but at least this, pixels.
    pub gate_min_px: f64,
    /// Dead-reckoning drift of the navigation, as a fraction of the distance travelled: two images taken
    /// close together along the track are predicted relative to each other far better than their absolute
    /// σ says (their errors are nearly the same), so when the absolute gate fails they are tried with this
    /// relative σ. 0 disables.
    pub relative_drift: f64,
    /// Retry a failed gated pair without the gate.
    pub ungated_fallback: bool,
    /// When features fail on a consecutive pair whose relative gate is at most `search_max_radius_px`,
    /// search the shift by correlation around the navigation's prediction and refine it directly.
    pub search_fallback: bool,
    /// See `search_fallback`, pixels.
    pub search_max_radius_px: f64,
    /// The shift search.
    pub shift_search: ShiftSearchConfig,
    /// Non-consecutive candidates need at least this predicted overlap (fraction of the smaller footprint).
    pub min_overlap: f64,
    /// Loop-detection / optimisation rounds, at most (§5.4).
    pub max_loop_iterations: usize,
    /// At most this many correspondences of a pair enter the global alignment (evenly chosen).
    pub max_points_per_pair: usize,
    /// Global alignment.
    pub align: AlignConfig,
    /// The bundle adjustment after the planar alignment: 3D cameras and tie points.
    pub bundle: BundleConfig,
    /// Where features are cached (e.g. `DIVE/mosaic-cache`); `None` keeps them in memory only.
    pub cache_dir: Option<PathBuf>,
    /// Seed of RANSAC's sampler.
    pub seed: u64,
}

impl Default for RegisterConfig {
    fn default() -> Self {
        Self {
            normalise: NormaliseConfig::default(),
            surf: SurfConfig::default(),
            matching: MatchConfig::default(),
            ransac_threshold_px: 2.0,
            max_threshold_fraction: 0.006,
            max_log10_nfa: 0.0,
            guided_matching: true,
            guided_radius_factor: 2.0,
            ransac_max_iterations: 2000,
            ransac_confidence: 0.999,
            min_inliers: 15,
            min_hull_fraction: 0.02,
            min_grid_cells: 4,
            direct_refinement: true,
            direct_refinement_with_bundle: false,
            direct: DirectConfig::default(),
            gate_sigma: 3.0,
            gate_min_px: 40.0,
            relative_drift: 0.05,
            ungated_fallback: true,
            search_fallback: true,
            search_max_radius_px: 64.0,
            shift_search: ShiftSearchConfig::default(),
            min_overlap: 0.2,
            max_loop_iterations: 5,
            max_points_per_pair: 150,
            align: AlignConfig::default(),
            bundle: BundleConfig::default(),
            cache_dir: None,
            seed: 0x5eed,
        }
    }
}

/// Which step found a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PairKind {
    /// Images i and i + 1.
    Consecutive,
    /// A non-consecutive overlap (trajectory crossing, neighbouring leg).
    Loop,
}

/// One accepted pair, for `mosaic.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairReport {
    /// Index of the first image in [`Registration::placements`].
    pub i: usize,
    /// Index of the second image.
    pub j: usize,
    /// How it was found.
    pub kind: PairKind,
    /// Putative descriptor matches.
    pub matches: usize,
    /// RANSAC inliers.
    pub inliers: usize,
    /// RMS transfer error of the inliers under the final pair homography, pixels.
    pub rms_px: f64,
    /// Whether direct alignment refined the homography.
    pub direct_refined: bool,
    /// Undistorted pixels of i → undistorted pixels of j, row-major.
    pub homography: [f64; 9],
    /// RMS transfer error of its correspondences after global alignment, pixels.
    pub aligned_rms_px: f64,
}

/// An image that could not be used at all.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkippedImage {
    /// The file.
    pub file: PathBuf,
    /// Why.
    pub reason: String,
}

/// Residual statistics of the registration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegistrationStats {
    /// Loop-detection rounds run (§5.4).
    pub loop_iterations: usize,
    /// Pairs tried.
    pub pairs_tried: usize,
    /// RMS transfer error over all correspondences after global alignment, pixels.
    pub rms_px: f64,
    /// Largest transfer error, pixels.
    pub max_px: f64,
    /// RMS of the whitened navigation-prior residuals.
    pub prior_rms: f64,
    /// Images placed by the navigation alone (no accepted pair), indices into the placements.
    pub unconstrained: Vec<usize>,
    /// The bundle adjustment's, when it ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bundle: Option<BundleStats>,
}

/// The result: placements for the blender, the pair graph and statistics for `mosaic.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Registration {
    /// One per image that could be read, in input order.
    pub placements: Vec<ImagePlacement>,
    /// Accepted pairs.
    pub pairs: Vec<PairReport>,
    /// Images left out, with the reason.
    pub skipped: Vec<SkippedImage>,
    /// Statistics.
    pub stats: RegistrationStats,
    /// The bundle adjustment's tie points on the bottom ({W}, north, east, down), for the height map;
    /// not written to `mosaic.json`.
    #[serde(skip)]
    pub tie_points: Vec<TiePoint>,
    /// The camera with the focal length the bundle adjustment estimated
    /// ([`BundleConfig::estimate_focal`]), which the placements are through; None: the input's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<types::CameraModel>,
}

impl Registration {
    /// The connected parts of the registration graph: per placement, the smallest placement index of the
    /// images it is linked to through accepted pairs. Images in different parts share no constraint,
    /// so their relative placement is the navigation's alone.
    pub fn linked_parts(&self) -> Vec<usize> {
        linked_parts(self.placements.len(), self.pairs.iter().map(|p| (p.i, p.j)))
    }
}

/// Connected parts of `n` images linked by `pairs` (union–find): per image the smallest index in its
/// part.
pub fn linked_parts(n: usize, pairs: impl Iterator<Item = (usize, usize)>) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for (i, j) in pairs {
        if i < n && j < n {
            let (a, b) = (root(&mut parent, i), root(&mut parent, j));
            parent[a.max(b)] = a.min(b);
        }
    }
    (0..n).map(|i| root(&mut parent, i)).collect()
}

/// A progress report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// The step.
    pub stage: Stage,
    /// Items done.
    pub done: usize,
    /// Items in the step.
    pub total: usize,
}

/// Steps of the registration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Loading, preparing and describing images.
    Features,
    /// Registering consecutive pairs.
    Consecutive,
    /// Registering non-consecutive candidates in round `n`.
    Loops(usize),
    /// Global alignment.
    Alignment,
    /// The bundle adjustment (one step: it reports no progress of its own).
    Bundle,
}

/// A prepared image: illumination-normalised on the undistorted grid (8-bit to keep a long dive in memory),
/// with its features.
#[derive(Debug, Clone)]
pub struct PreparedImage {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
    /// Its features.
    pub features: FeatureSet,
}

impl PreparedImage {
    /// Prepares a raw grey image: undistort (when `undistorter` is given), normalise, detect.
    pub fn new(
        raw: &GrayImage,
        undistorter: Option<&Undistorter>,
        detector: &dyn FeatureDetector,
        cfg: &RegisterConfig,
    ) -> Result<Self, MosaicError> {
        let img = prepare_pixels(raw, undistorter, cfg)?;
        let features = detector.detect(&img);
        Ok(Self::from_parts(&img, features))
    }

    fn from_parts(img: &GrayImage, features: FeatureSet) -> Self {
        let mut pixels = Vec::with_capacity(img.width() * img.height());
        for y in 0..img.height() {
            pixels.extend(
                img.row(y)
                    .iter()
                    .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8),
            );
        }
        Self {
            width: img.width(),
            height: img.height(),
            pixels,
            features,
        }
    }

    /// The prepared pixels as f32 in [0, 1].
    pub fn image(&self) -> GrayImage {
        GrayImage::from_vec(
            self.width,
            self.height,
            self.width,
            self.pixels.iter().map(|&p| p as f32 / 255.0).collect(),
        )
        .expect("w·h pixels")
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }
}

fn prepare_pixels(
    raw: &GrayImage,
    undistorter: Option<&Undistorter>,
    cfg: &RegisterConfig,
) -> Result<GrayImage, MosaicError> {
    let und = match undistorter {
        Some(u) => u.apply(raw)?,
        None => raw.clone(),
    };
    Ok(normalise_illumination(&und, &cfg.normalise))
}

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
/// true matches, so the final fit rests on many more, better spread points.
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
    let mut direct_refined = false;
    if cfg.direct_refinement {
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
    let points = inl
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

/// Normalised camera coordinates → undistorted pixels.
pub fn camera_matrix(camera: &types::CameraModel) -> Matrix3<f64> {
    Matrix3::new(
        camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0,
    )
}

/// The navigation's similarity for one image: normalised camera coordinates (x_n, y_n) → {W} (north, east).
///
/// The ray through (x_n, y_n) meets the bottom at altitude·(x_n, y_n) in the camera frame; camera x is {V}'s
/// +y (starboard), camera y is {V}'s −x (aft); then the camera offset in {V}, the yaw, and the position.
pub fn nav_similarity(pose: &PoseInput, camera: &types::CameraModel) -> Matrix3<f64> {
    let (s, c) = pose.yaw_rad.sin_cos();
    let a = pose.altitude_m;
    let (ox, oy) = (camera.offset_m[0], camera.offset_m[1]);
    let tn = pose.north + c * ox - s * oy;
    let te = pose.east + s * ox + c * oy;
    Matrix3::new(-a * s, -a * c, tn, a * c, -a * s, te, 0.0, 0.0, 1.0)
}

fn cache_key(
    detector: &dyn FeatureDetector,
    cfg: &RegisterConfig,
    camera: &types::CameraModel,
    file: &Path,
) -> String {
    let meta = std::fs::metadata(file).ok();
    let len = meta.as_ref().map_or(0, |m| m.len());
    let mtime = meta
        .and_then(|m| m.modified().ok())
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    format!(
        "{}|{:?}|{}x{} {} {} {} {} {:?}|{len}|{mtime}",
        detector.name(),
        cfg.normalise,
        camera.width,
        camera.height,
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        camera.distortion()
    )
}

fn cache_path(dir: &Path, file: &Path) -> PathBuf {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    file.hash(&mut h);
    let stem = file
        .file_stem()
        .map_or_else(|| "image".into(), |s| s.to_string_lossy().into_owned());
    dir.join(format!("{stem}-{:016x}.surf", h.finish()))
}

fn prepare_one(
    pose: &PoseInput,
    camera: &types::CameraModel,
    und: Option<&Undistorter>,
    detector: &Surf,
    cfg: &RegisterConfig,
) -> Result<PreparedImage, MosaicError> {
    let raw = load_gray(&pose.file)?;
    if raw.width() != camera.width as usize || raw.height() != camera.height as usize {
        return Err(MosaicError::Image {
            file: pose.file.clone(),
            reason: format!(
                "{}×{} but the camera is {}×{}",
                raw.width(),
                raw.height(),
                camera.width,
                camera.height
            ),
        });
    }
    let img = prepare_pixels(&raw, und, cfg).map_err(|e| MosaicError::Image {
        file: pose.file.clone(),
        reason: e.to_string(),
    })?;
    let (_, std) = raw.mean_std();
    if std < 1e-3 {
        return Err(MosaicError::Image {
            file: pose.file.clone(),
            reason: "no texture (uniform image)".into(),
        });
    }
    let features = match &cfg.cache_dir {
        Some(dir) => {
            let key = cache_key(detector, cfg, camera, &pose.file);
            let path = cache_path(dir, &pose.file);
            match read_cache(&path, &key)? {
                Some(f) => f,
                None => {
                    let f = detector.detect(&img);
                    write_cache(&path, &key, &f)?;
                    f
                }
            }
        }
        None => detector.detect(&img),
    };
    Ok(PreparedImage::from_parts(&img, features))
}

fn validate(images: &[PoseInput], camera: &types::CameraModel) -> Result<(), MosaicError> {
    if images.is_empty() {
        return Err(MosaicError::BadInput("no images".into()));
    }
    if !(camera.fx > 0.0 && camera.fy > 0.0 && camera.width >= 16 && camera.height >= 16) {
        return Err(MosaicError::BadInput(format!(
            "camera model unusable: {camera:?}"
        )));
    }
    for p in images {
        let fields = [
            ("time", p.time),
            ("north", p.north),
            ("east", p.east),
            ("yaw_rad", p.yaw_rad),
            ("altitude_m", p.altitude_m),
            ("sigma_north", p.sigma_north),
            ("sigma_east", p.sigma_east),
            ("sigma_yaw", p.sigma_yaw),
        ];
        if let Some((name, v)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return Err(MosaicError::BadInput(format!(
                "{}: {name} is {v}",
                p.file.display()
            )));
        }
        if p.altitude_m <= 0.0 {
            return Err(MosaicError::BadInput(format!(
                "{}: altitude_m is {} (must be > 0)",
                p.file.display(),
                p.altitude_m
            )));
        }
    }
    Ok(())
}

/// Everything known about the images while registering.
struct State<'a> {
    poses: Vec<&'a PoseInput>,
    images: Vec<PreparedImage>,
    priors: Vec<NavPrior>,
    k: Matrix3<f64>,
    k_inv: Matrix3<f64>,
    current: Vec<Matrix3<f64>>,
    gsd: Vec<f64>,
    /// Distance travelled from the first image to each image along the navigation, m.
    path_m: Vec<f64>,
}

impl State<'_> {
    /// Predicted homography i → j (pixels) from world_from_normalised placements, and a gate radius from
    /// the absolute σ of both positions.
    fn gate(&self, i: usize, j: usize, placements: &[Matrix3<f64>], cfg: &RegisterConfig) -> Option<Gate> {
        self.gate_with(i, j, placements, cfg, false)
    }

    /// The gates to try for a pair predicted by the navigation: the absolute one, then, when it is clearly
    /// tighter, the relative one (drift over the path between the two images). The tight gate comes second
    /// so that a pair the absolute gate registers is registered exactly as without it.
    fn nav_gates(&self, i: usize, j: usize, nav: &[Matrix3<f64>], cfg: &RegisterConfig) -> Vec<Option<Gate>> {
        let abs = self.gate_with(i, j, nav, cfg, false);
        let rel = self.gate_with(i, j, nav, cfg, true);
        match (rel, abs) {
            (Some(r), Some(a)) if r.radius_px < 0.8 * a.radius_px => vec![Some(a), Some(r)],
            _ => vec![abs],
        }
    }

    fn gate_with(
        &self,
        i: usize,
        j: usize,
        placements: &[Matrix3<f64>],
        cfg: &RegisterConfig,
        relative: bool,
    ) -> Option<Gate> {
        let h = self.k * placements[j].try_inverse()? * placements[i] * self.k_inv;
        let (pi, pj) = (self.poses[i], self.poses[j]);
        let mut sig_m =
            (pi.sigma_north.max(pi.sigma_east).powi(2) + pj.sigma_north.max(pj.sigma_east).powi(2)).sqrt();
        if relative {
            sig_m = sig_m.min(cfg.relative_drift.max(0.0) * (self.path_m[j] - self.path_m[i]).abs());
        }
        let half_diag = 0.5 * ((self.images[i].width.pow(2) + self.images[i].height.pow(2)) as f64).sqrt();
        let sig_px =
            (sig_m / self.gsd[i].min(self.gsd[j])).hypot((pi.sigma_yaw.hypot(pj.sigma_yaw)) * half_diag);
        Some(Gate {
            homography: h,
            radius_px: (cfg.gate_sigma * sig_px).max(cfg.gate_min_px),
        })
    }

    /// Tries the gates in order; when all fail and `search` is given (a tight prediction), the
    /// correlation search.
    fn try_pair(
        &self,
        i: usize,
        j: usize,
        gates: &[Option<Gate>],
        search: Option<&Gate>,
        cfg: &RegisterConfig,
    ) -> Option<PairRegistration> {
        let seed = cfg.seed ^ ((i as u64) << 32 | j as u64);
        for g in gates {
            if let Ok(r) = register_pair(&self.images[i], &self.images[j], g.as_ref(), cfg, seed) {
                return Some(r);
            }
        }
        let g = search.filter(|g| cfg.search_fallback && g.radius_px <= cfg.search_max_radius_px)?;
        register_pair_by_search(&self.images[i], &self.images[j], g, cfg).ok()
    }
}

struct Accepted {
    i: usize,
    j: usize,
    kind: PairKind,
    reg: PairRegistration,
}

fn constraints(acc: &[Accepted], k_inv: &Matrix3<f64>, max_points: usize) -> Vec<PairConstraint> {
    acc.iter()
        .map(|a| {
            let n = a.reg.points.len();
            let stride = n.div_ceil(max_points.max(1)).max(1);
            let points = a
                .reg
                .points
                .iter()
                .step_by(stride)
                .map(|c| Correspondence {
                    a: apply(k_inv, c.a),
                    b: apply(k_inv, c.b),
                })
                .collect();
            PairConstraint {
                i: a.i,
                j: a.j,
                points,
            }
        })
        .collect()
}

/// Registers a dive's images: consecutive pairs, global alignment, loop detection until no new pair.
pub fn register(
    images: &[PoseInput],
    camera: &types::CameraModel,
    cfg: &RegisterConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Registration, MosaicError> {
    validate(images, camera)?;
    let und = Undistorter::new(camera);
    let und = (!und.is_identity()).then_some(und);
    let detector = Surf::new(cfg.surf.clone());
    let total = images.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    progress(Progress {
        stage: Stage::Features,
        done: 0,
        total,
    });
    let prepared: Vec<Result<PreparedImage, MosaicError>> = images
        .par_iter()
        .map(|p| {
            let r = prepare_one(p, camera, und.as_ref(), &detector, cfg);
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(Progress {
                stage: Stage::Features,
                done: d,
                total,
            });
            r
        })
        .collect();
    let mut skipped = Vec::new();
    let mut poses = Vec::new();
    let mut imgs = Vec::new();
    for (p, r) in images.iter().zip(prepared) {
        match r {
            Ok(img) => {
                poses.push(p);
                imgs.push(img);
            }
            Err(MosaicError::Cache { file, reason }) => return Err(MosaicError::Cache { file, reason }),
            Err(e) => skipped.push(SkippedImage {
                file: p.file.clone(),
                reason: e.to_string(),
            }),
        }
    }
    let n = imgs.len();
    if n == 0 {
        return Err(MosaicError::BadInput(format!(
            "none of the {total} images could be used; first: {}",
            skipped[0].reason
        )));
    }
    let k = camera_matrix(camera);
    let k_inv = k
        .try_inverse()
        .ok_or_else(|| MosaicError::BadInput("singular camera matrix".into()))?;
    let priors: Vec<NavPrior> = poses
        .iter()
        .map(|p| NavPrior {
            similarity: nav_similarity(p, camera),
            sigma_north_m: p.sigma_north,
            sigma_east_m: p.sigma_east,
            sigma_yaw_rad: p.sigma_yaw,
        })
        .collect();
    let focal = 0.5 * (camera.fx + camera.fy);
    let gsd: Vec<f64> = poses.iter().map(|p| p.altitude_m / focal).collect();
    let nav: Vec<Matrix3<f64>> = priors.iter().map(|p| p.similarity).collect();
    let path_m: Vec<f64> = std::iter::once(0.0)
        .chain(poses.windows(2).scan(0.0, |d, w| {
            *d += (w[1].north - w[0].north).hypot(w[1].east - w[0].east);
            Some(*d)
        }))
        .collect();
    // The adjustment needs the navigation's depth (the pressure sensor): without it the cameras' heights,
    // hence the relief, are not observable apart from the tie points themselves.
    let bundle_runs = cfg.bundle.enabled && n >= 2 && poses.iter().all(|p| p.depth_m.is_finite());
    let pair_cfg;
    let cfg = if bundle_runs && cfg.direct_refinement && !cfg.direct_refinement_with_bundle {
        pair_cfg = RegisterConfig {
            direct_refinement: false,
            ..cfg.clone()
        };
        &pair_cfg
    } else {
        cfg
    };
    let mut st = State {
        poses,
        images: imgs,
        priors,
        k,
        k_inv,
        current: nav.clone(),
        gsd,
        path_m,
    };

    // §5.1: consecutive pairs.
    let done = std::sync::atomic::AtomicUsize::new(0);
    let cons: Vec<(usize, Option<PairRegistration>)> = (0..n.saturating_sub(1))
        .into_par_iter()
        .map(|i| {
            let mut gates = st.nav_gates(i, i + 1, &nav, cfg);
            let tight = gates.last().copied().flatten();
            if cfg.ungated_fallback {
                gates.push(None);
            }
            let r = st.try_pair(i, i + 1, &gates, tight.as_ref(), cfg);
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(Progress {
                stage: Stage::Consecutive,
                done: d,
                total: n - 1,
            });
            (i, r)
        })
        .collect();
    let mut accepted: Vec<Accepted> = cons
        .into_iter()
        .filter_map(|(i, r)| {
            r.map(|reg| Accepted {
                i,
                j: i + 1,
                kind: PairKind::Consecutive,
                reg,
            })
        })
        .collect();
    let mut tried: HashSet<(usize, usize)> = (0..n.saturating_sub(1)).map(|i| (i, i + 1)).collect();

    let mut result = run_alignment(&st, &accepted, cfg, progress)?;
    st.current = result.world_from_normalised.clone();

    // §5.2–5.4: non-consecutive pairs from the navigation and the current alignment, until none is new.
    let mut loop_iterations = 0;
    let (w, h) = (camera.width as usize, camera.height as usize);
    while loop_iterations < cfg.max_loop_iterations {
        loop_iterations += 1;
        let fp_nav: Vec<_> = nav.iter().map(|s| footprint(&(s * k_inv), w, h)).collect();
        let fp_cur: Vec<_> = st.current.iter().map(|s| footprint(&(s * k_inv), w, h)).collect();
        let mut cands: Vec<(usize, usize)> =
            candidate_pairs(&fp_cur, cfg.min_overlap, |i, j| !tried.contains(&(i, j)))
                .into_iter()
                .chain(candidate_pairs(&fp_nav, cfg.min_overlap, |i, j| {
                    !tried.contains(&(i, j))
                }))
                .map(|c| (c.i, c.j))
                .collect();
        cands.sort_unstable();
        cands.dedup();
        if cands.is_empty() {
            break;
        }
        tried.extend(cands.iter().copied());
        let done = std::sync::atomic::AtomicUsize::new(0);
        let stage = Stage::Loops(loop_iterations);
        let found: Vec<Accepted> = cands
            .par_iter()
            .filter_map(|&(i, j)| {
                let mut gates = vec![st.gate(i, j, &st.current, cfg)];
                if cfg.ungated_fallback {
                    gates.extend(st.nav_gates(i, j, &nav, cfg));
                }
                let r = st.try_pair(i, j, &gates, None, cfg);
                let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress(Progress {
                    stage,
                    done: d,
                    total: cands.len(),
                });
                r.map(|reg| Accepted {
                    i,
                    j,
                    kind: PairKind::Loop,
                    reg,
                })
            })
            .collect();
        if found.is_empty() {
            break;
        }
        accepted.extend(found);
        result = run_alignment(&st, &accepted, cfg, progress)?;
        st.current = result.world_from_normalised.clone();
    }

    let mut constrained = vec![false; n];
    for a in &accepted {
        constrained[a.i] = true;
        constrained[a.j] = true;
    }
    let mut placements: Vec<ImagePlacement> = (0..n)
        .map(|i| ImagePlacement {
            file: st.poses[i].file.clone(),
            time: st.poses[i].time,
            image_to_world: st.current[i] * k_inv,
            camera: None,
        })
        .collect();
    let mut bundle = None;
    let mut tie_points = Vec::new();
    let mut calibrated = None;
    if bundle_runs {
        let mut pairs: Vec<(usize, usize)> = tried.iter().copied().collect();
        pairs.sort_unstable();
        let registered: HashMap<(usize, usize), Matrix3<f64>> =
            accepted.iter().map(|a| ((a.i, a.j), a.reg.homography)).collect();
        let homographies = pairs.iter().map(|p| registered.get(p).copied()).collect();
        progress(Progress {
            stage: Stage::Bundle,
            done: 0,
            total: 1,
        });
        let res = bundle_from_state(&st, camera, pairs, homographies, cfg)?;
        progress(Progress {
            stage: Stage::Bundle,
            done: 1,
            total: 1,
        });
        // A self-calibrated camera places the images through its own camera matrix.
        let (k_b, k_b_inv) = match &res.camera {
            Some(c) => {
                let k = camera_matrix(c);
                (k, k.try_inverse().unwrap_or(k_inv))
            }
            None => (st.k, k_inv),
        };
        for (i, p) in placements.iter_mut().enumerate() {
            let pose = res.camera(i, camera);
            let (depth, slope) = crate::bundle::image_plane(&res, i, &pose, &k_b, st.poses[i].altitude_m);
            p.image_to_world = crate::pose::plane_homography(&pose, depth, slope) * k_b_inv;
            p.camera = Some(crate::PlacedCamera {
                centre: pose.centre,
                r_wc: std::array::from_fn(|k| pose.r_wc[(k / 3, k % 3)]),
            });
        }
        bundle = Some(res.stats.clone());
        tie_points = res.points;
        calibrated = res.camera;
    }
    let pairs = accepted
        .iter()
        .zip(&result.pair_rms_px)
        .map(|(a, &rms)| {
            let hm = a.reg.homography;
            PairReport {
                i: a.i,
                j: a.j,
                kind: a.kind,
                matches: a.reg.matches,
                inliers: a.reg.inliers,
                rms_px: a.reg.rms_px,
                direct_refined: a.reg.direct_refined,
                homography: std::array::from_fn(|k| hm[(k / 3, k % 3)]),
                aligned_rms_px: rms,
            }
        })
        .collect();
    Ok(Registration {
        placements,
        pairs,
        skipped,
        stats: RegistrationStats {
            loop_iterations,
            pairs_tried: tried.len(),
            rms_px: result.rms_px,
            max_px: result.max_px,
            prior_rms: result.prior_rms,
            unconstrained: (0..n).filter(|&i| !constrained[i]).collect(),
            bundle,
        },
        tie_points,
        camera: calibrated,
    })
}

/// The bundle adjustment started from the navigation (position, heading, depth; roll and pitch when it
/// has them, else level), which is also its prior. Not from the planar alignment: its cameras carry the
/// relief's parallax (centimetres along the track over the boulders), and started there the epipolar
/// check verified 317 of the demo dive's 908 pairs against 545 from the navigation, and the cameras
/// ended 2.7 / 3.8 cm RMS off the truth north / east instead of 1.4 / 1.1 cm.
fn bundle_from_state(
    st: &State<'_>,
    camera: &types::CameraModel,
    pairs: Vec<(usize, usize)>,
    homographies: Vec<Option<Matrix3<f64>>>,
    cfg: &RegisterConfig,
) -> Result<crate::bundle::BundleResult, MosaicError> {
    let b = &cfg.bundle;
    let cameras: Vec<BundleCamera> = st
        .poses
        .iter()
        .map(|p| {
            let [roll, pitch] = p.roll_pitch_rad;
            let yaw = p.yaw_rad;
            let s = if p.sigma_depth.is_finite() {
                p.sigma_depth
            } else {
                0.0
            };
            let (depth, sigma_depth) = (p.depth_m, s.max(b.sigma_depth_min_m));
            let position = [p.north, p.east, depth];
            BundleCamera {
                position,
                attitude: [roll, pitch, yaw],
                prior_position: [p.north, p.east, depth],
                sigma_position: [
                    p.sigma_north.max(b.sigma_position_min_m),
                    p.sigma_east.max(b.sigma_position_min_m),
                    sigma_depth,
                ],
                prior_attitude: [roll, pitch, p.yaw_rad],
                sigma_attitude: [
                    b.sigma_tilt_rad,
                    b.sigma_tilt_rad,
                    p.sigma_yaw.max(b.sigma_yaw_min_rad),
                ],
                altitude_m: p.altitude_m,
                sigma_altitude_m: p.sigma_altitude,
                dead_reckoning: p.dead_reckoning,
            }
        })
        .collect();
    let input = BundleInput {
        features: st.images.iter().map(|im| &im.features).collect(),
        k: st.k,
        camera,
        cameras,
        pairs,
        homographies,
        seed: cfg.seed,
    };
    bundle_adjust(&input, b).map_err(MosaicError::Bundle)
}

fn run_alignment(
    st: &State<'_>,
    accepted: &[Accepted],
    cfg: &RegisterConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<crate::align::AlignResult, MosaicError> {
    progress(Progress {
        stage: Stage::Alignment,
        done: 0,
        total: 1,
    });
    let cons = constraints(accepted, &st.k_inv, cfg.max_points_per_pair);
    let focal = 0.5 * (st.k[(0, 0)] + st.k[(1, 1)]);
    let r = align(&st.priors, &cons, focal, &cfg.align)?;
    progress(Progress {
        stage: Stage::Alignment,
        done: 1,
        total: 1,
    });
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linked_parts_follow_the_pairs() {
        let parts = linked_parts(6, [(0, 1), (1, 2), (4, 3)].into_iter());
        assert_eq!(parts, vec![0, 0, 0, 3, 3, 5]);
    }
}
