//! The registration driver (§5.1–5.4): prepare every image once, register consecutive pairs, align
//! globally, then repeatedly look for non-consecutive overlaps with the improved placements and re-align,
//! until no new pair is found.
//!
//! Key decision: each pair is registered with a *prediction* (from the navigation, later from the current
//! alignment) that gates the matching, and every accepted homography is polished by direct alignment of the
//! prepared images before it enters the global alignment, as virtual correspondences (the inlier feature
//! points of A and where the refined homography puts them in B). The features decide *which* pixels belong
//! together; all the pixels decide *where*.
//!
//! Layout, one job per file: `checks` holds the input checks and the camera and navigation geometry,
//! `prepared` the prepared images and the feature cache, `pair` one pair's registration, `state` the
//! state kept while registering and the global alignment step, `handoff` the input of the bundle
//! adjustment; this file holds the public types and the driver, [`register`].

mod checks;
mod handoff;
mod pair;
mod prepared;
mod state;

pub use checks::{camera_matrix, nav_similarity};
pub use pair::{PairFailure, PairRegistration, register_pair, register_pair_by_search};
pub use prepared::PreparedImage;

use crate::align::{AlignConfig, NavPrior};
use crate::bundle::{BundleConfig, BundleStats, TiePoint};
use crate::direct::{DirectConfig, ShiftSearchConfig};
use crate::features::{NormaliseConfig, Surf, SurfConfig, Undistorter};
use crate::matching::MatchConfig;
use crate::pairs::{candidate_pairs, footprint};
use crate::{ImagePlacement, MosaicError};
use checks::validate;
use handoff::bundle_from_state;
use nalgebra::Matrix3;
use prepared::prepare_one;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use state::{Accepted, State, run_alignment};
use std::collections::{HashMap, HashSet};
use std::path::PathBuf;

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
#[serde(default, deny_unknown_fields)]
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
    /// Refit the accepted homography to the whole overlap: least squares over every match (first and
    /// guided pass) within `overlap_radius_fraction` of the image diagonal of where the consensus puts it,
    /// at most `overlap_per_cell` per cell of a 16 × 12 grid over A, clipped at 3 RMS until stable. On a
    /// bottom with relief no homography maps the whole overlap and the consensus is one part of the
    /// relief; the refit is the homography that explains all of it best (each part by its area), which is
    /// what a mosaic's seam needs. It is kept only when its residual RMS exceeds `ransac_threshold_px`
    /// (a parallax the keypoints' localisation does not explain): on a flat bottom the consensus stays.
    pub overlap_refit: bool,
    /// See `overlap_refit`: the parallax a relief can add to a match's transfer error, fraction of the
    /// image diagonal (the ACFR runs' largest is about 3 %).
    pub overlap_radius_fraction: f64,
    /// See `overlap_refit`.
    pub overlap_per_cell: usize,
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
    /// Refine accepted homographies by direct alignment (not those the overlap refit took over: see
    /// `overlap_refit`).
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
            overlap_refit: true,
            overlap_radius_fraction: 0.04,
            overlap_per_cell: 8,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linked_parts_follow_the_pairs() {
        let parts = linked_parts(6, [(0, 1), (1, 2), (4, 3)].into_iter());
        assert_eq!(parts, vec![0, 0, 0, 3, 3, 5]);
    }
}
