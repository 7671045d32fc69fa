//! Bundle adjustment: the cameras in 3D and the bottom's tie points, from the images' features.
//!
//! Why beyond the paper's §5.3: eq. 13 aligns images by homographies, i.e. it treats the bottom as a
//! plane. Over relief as tall as a fraction of the altitude a feature's position in two images depends
//! on its height as much as on the baseline between them, and one pair cannot tell the two apart: the
//! planar alignment carries that parallax into the cameras along the track, and frames over rock tops,
//! whose content moves with a parallax no homography explains, are not linked at all. Here every camera
//! has a 3D pose and every tie point a 3D position, and each observation is a central projection
//! whatever the relief (Triggs et al., "Bundle adjustment — a modern synthesis").
//!
//! Layout, one job per file: `epipolar` matches and verifies a pair (steps 1–2), `tracks` joins
//! and triangulates (step 3), `solver` adjusts (step 4) over the sparse reduced system of `system`,
//! `echo` models the echosounder's first return, `camera` is the adjustment's camera model and
//! `plane` turns the result into each image's plane; this file holds the public types and the two-pass
//! driver.
//!
//! Method:
//! 1. **Matches** for every pair the registration tried (consecutive, and every footprint overlap the
//!    navigation or the alignment predicted): nearest neighbours with the ratio and mutual checks, gated
//!    by the *epipolar segment*: a feature of A may match only features of B near the projection of its
//!    ray between [`BundleConfig::min_range_m`] and `max_range_factor` × the altitude (a homography gate
//!    cannot predict relief).
//! 2. **Verification** by RANSAC ([`crate::ransac`]) on the epipolar constraint with the cameras'
//!    rotations from the current estimate: two matches give the baseline's direction (t ⟂ r_a × r_b for
//!    both), every match its distance from its epipolar line in pixels. The direction must stay within
//!    [`BundleConfig::max_baseline_angle_deg`] of the current estimate's. Small errors of the rotations
//!    are left to the adjustment: the threshold covers them.
//! 3. **Tracks**: the verified matches joined by union–find; a track that sees one image twice is
//!    dropped. Each is triangulated (least-squares point of its rays) and kept when in front of its
//!    cameras and near its observations.
//! 4. **Adjustment**: Levenberg–Marquardt over the vehicles' poses (north, east, down, roll, pitch, yaw;
//!    the camera is rigidly mounted, [`types::CameraModel::offset_m`]) and the points, with the
//!    reprojection error in pixels under a Huber loss, and priors: the navigation's position (weak,
//!    absolute), its depth (the pressure sensor: tight), its heading, roll and pitch about level (or the
//!    navigation's, when it has them), consecutive displacements held to the navigation's relative error,
//!    and each camera's echosounder range to its first return, the nearest bottom inside its beam, found
//!    on a quadric fitted to the tie points around the beam (what fixes the scale: over boulders the
//!    nearest tie point, or the range on the axis, reads centimetres long). The points are eliminated
//!    (Schur complement) and the reduced camera system, sparse by the
//!    covisibility graph, is solved by faer's sparse Cholesky: the cost of a step grows with the number of
//!    images and observations, not its square. Observations off by more than
//!    [`BundleConfig::outlier_px`], and soundings off their modelled first return by more than
//!    [`BundleConfig::range_outlier_sigma`] (a beam that caught a featureless boulder top), are dropped
//!    and the adjustment run again.
//! 5. **Two passes**: the first matches with the starting cameras (the navigation's: the planar
//!    alignment's carry the relief's parallax into the epipolar check), the second again with the
//!    adjusted ones, *guided*: a feature's segment then spans only the depths of the first pass's tie
//!    points around it in its image (±15 %), so a feature among many alike no longer fails the ratio test
//!    against its twins along a long segment.
//! 6. **The registration's homographies** gate the first pass too: a match may also lie within
//!    `homography_gate_px` of where the pair's homography puts it, so a pair the images registered is
//!    not lost where the starting cameras are centimetres off across its baseline (frames that hover
//!    apart from the lane are linked to it mostly so). The second pass matches with the adjusted
//!    cameras and the guided band alone (the homography's disc would admit a twin at another depth).
//! 7. **Odometry** from the navigation's dead reckoning when it has one (`PoseInput::dead_reckoning`).
//! 8. **Self-calibration** ([`BundleConfig::estimate_focal`], on when a user gives no calibration): one
//!    focal length for every image (and optionally k1, k2) joins the unknowns with a prior about the
//!    assumed one; after the points, it is eliminated by a second Schur complement over the reduced
//!    camera system's factor (three more solves per step). What fixes it is the scale the soundings and
//!    the navigation give to the baselines and heights against the features' motion in pixels.
//!
//! What is left: frames with no image linking them to the lane across a crest are held only by the
//! navigation's velocity, and sit as far off as its error over their time apart.
//!
//! The figures this design was measured by are in `docs/results.md` (bundle adjustment).

mod camera;
mod echo;
mod epipolar;
mod error;
mod plane;
mod scale;
mod solver;
mod system;
#[cfg(test)]
mod tests;
mod tracks;

use camera::camera_of;
pub use echo::modelled_first_return;
use epipolar::DepthGuides;
pub use error::BundleError;
pub use plane::image_plane;
pub use scale::{ScaleCheck, ScaleVerdict};
use solver::{Problem, odometry_step, rms};
use tracks::tracks;

use crate::features::FeatureSet;
use crate::matching::MatchConfig;
use crate::pose::{CameraPose, camera_to_vehicle};
use nalgebra::{Matrix3, SMatrix, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

type M23 = SMatrix<f64, 2, 3>;
type M26 = SMatrix<f64, 2, 6>;
type M63 = SMatrix<f64, 6, 3>;
/// d(centre)/dq and d(rotation)/dq of one camera, per parameter.
type CameraDerivatives = ([Vector3<f64>; 6], [Matrix3<f64>; 6]);
/// A pair and its verified matches (feature of i, feature of j).
type PairMatches = ((usize, usize), Vec<(u32, u32)>);

/// Parameters of the bundle adjustment; one TOML section `[register.bundle]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BundleConfig {
    /// Run it (off: the placements are the planar alignment's, as the paper's, and the blend is planar).
    pub enabled: bool,
    /// Matching (ratio, mutual check).
    pub matching: MatchConfig,
    /// Half-width of the epipolar band a match must fall in, pixels (covers the rotations' error).
    pub gate_px: f64,
    /// Nearest point along a ray considered, m from the camera along its optical axis.
    pub min_range_m: f64,
    /// Farthest point along a ray considered, × the camera's altitude.
    pub max_range_factor: f64,
    /// Distance from the epipolar line of a RANSAC inlier, pixels: loose, as the rotations are the current
    /// estimate's.
    pub ransac_threshold_px: f64,
    /// The same in the second pass, matched with the first pass's adjusted cameras, pixels.
    pub second_pass_threshold_px: f64,
    /// Matching passes (each followed by an adjustment): the second matches with the first's cameras.
    pub passes: usize,
    /// After the first pass, a feature's epipolar segment covers only the depths of the tie points its
    /// image sees within this distance of it (guided matching), pixels; 0 keeps the whole range.
    pub guide_radius_px: f64,
    /// Those depths are widened by this fraction on each side.
    pub guide_margin: f64,
    /// RANSAC iterations, at most.
    pub ransac_max_iterations: usize,
    /// The verified baseline direction may differ from the current estimate's by this much, degrees.
    pub max_baseline_angle_deg: f64,
    /// A match is also a candidate within this distance of where the registration's homography of the
    /// pair puts it, pixels (0: the epipolar band alone). The band comes from the cameras as they stand,
    /// so where the navigation is centimetres off it misses the true matches of a pair that the images
    /// themselves registered (the demo dive's hovering frames: 10 of their 11 links to the lane lost).
    /// The homography holds the bottom's dominant plane; relief parallax beyond this stays to the band.
    pub homography_gate_px: f64,
    /// Pairs whose cameras are closer than this are not matched (no parallax to triangulate), m.
    pub min_baseline_m: f64,
    /// A track is triangulated only when two of its rays meet at this angle or more, degrees.
    pub min_triangulation_angle_deg: f64,
    /// A pair contributes only with this many verified matches.
    pub min_pair_inliers: usize,
    /// Standard deviation of a feature's position, pixels.
    pub sigma_px: f64,
    /// Huber threshold of the reprojection error, in units of `sigma_px`.
    pub huber: f64,
    /// Prior standard deviation of roll and pitch about the navigation's (level when it has none), rad.
    pub sigma_tilt_rad: f64,
    /// Smallest standard deviation of the depth prior, m.
    pub sigma_depth_min_m: f64,
    /// Smallest standard deviation of the absolute horizontal prior, m.
    pub sigma_position_min_m: f64,
    /// Smallest standard deviation of the heading prior, rad.
    pub sigma_yaw_min_rad: f64,
    /// Consecutive displacement: standard deviation per metre travelled (relative).
    pub odometry_sigma_rel: f64,
    /// Consecutive displacement: smallest standard deviation, m. The dead reckoning of the smoothed
    /// navigation on the 150 s `mequinenza` survey is off the truth by 1.6 mm RMS over 0.5 s, 2.7 mm over
    /// 1 s and 9 mm over 8 s; 3 mm keeps it honest for the survey's 0.5 s steps. Where no image links
    /// two stretches of a lane (a boulder whose top the lights clip white) the odometry alone places
    /// them: at 4 mm the neighbouring lane's chain outweighed it and put that dive's southern end 1 cm
    /// off (2.01 px against the truth; 1.62 px at 3 mm).
    pub odometry_sigma_min_m: f64,
    /// Standard deviation of an echosounder range against its first return among the tie points, m, for
    /// a camera whose sounding comes without its own.
    pub sigma_altitude_m: f64,
    /// The model's own error, added to a sounding's σ: the first return found on the fitted bottom
    /// against the true one (the unit test's bump: up to 2 mm), m.
    pub sigma_first_return_m: f64,
    /// The echosounder's full beam width, degrees: it reports the nearest bottom inside this cone about
    /// the vehicle's z axis (the first return), which over relief is shorter than the range on its axis.
    /// Default 10 (the usual 200 kHz transducers: 6–11°).
    pub echosounder_beam_deg: f64,
    /// The echosounder's transducer in {V}, m (default: the vehicle's origin).
    pub echosounder_offset_m: [f64; 3],
    /// Observations off by more than this after an adjustment are dropped, pixels.
    pub outlier_px: f64,
    /// A sounding off its modelled first return by more than this many of its σ after an adjustment is
    /// dropped for the rest of the pass. Such a sounding is one the tie points cannot explain: the beam
    /// caught a boulder's top that the lights clip white, where no feature sits, and it reads centimetres
    /// shorter than any first return on the bottom the tie points describe. Held under the Huber loss, each
    /// pulled the whole bottom towards the cameras by a constant amount, and every length of the
    /// mosaic shrank with it (the 150 s `mequinenza` survey: the bottom 2.3 mm high, the lanes 0.5 %
    /// short).
    pub range_outlier_sigma: f64,
    /// Adjustments (each followed by the outlier rejection), at most.
    pub rounds: usize,
    /// Levenberg–Marquardt iterations per adjustment, at most.
    pub max_iterations: usize,
    /// Stop when the relative cost decrease falls below this (the last adjustment of the last pass).
    pub tolerance: f64,
    /// … and the adjustments before it, each followed by dropping outliers (and, after the first pass,
    /// matching again), which need the cameras to a fraction of a pixel, not to the last digit. The robust
    /// loss's reweighting converges linearly: on the 301-image survey three of the six adjustments ran
    /// into `max_iterations`, the last 50 iterations of each gaining 10⁻⁵ to 5·10⁻⁶ of the cost apiece,
    /// half of the adjustment's time; at 10⁻⁵ they stop, and the geometry measured against the truth
    /// is unchanged on five dives (within ±0.2 px, both ways).
    pub coarse_tolerance: f64,
    /// Estimate the focal length in the adjustment (self-calibration, as photogrammetry suites do): one
    /// focal length shared by every image, about the input camera's with [`Self::sigma_focal_rel`]'s
    /// prior, so that it stays put where the data cannot tell. `None` (the library's default): off;
    /// `inspecsub mosaic` turns it on when no calibration (`--camera`) was given.
    pub estimate_focal: Option<bool>,
    /// With [`Self::estimate_focal`], also the radial distortion k1, k2 left in the observations
    /// (the lens's own when the input camera has none), about 0 with [`Self::sigma_distortion`].
    pub estimate_distortion: bool,
    /// Prior standard deviation of the focal length, relative to the input camera's: the default field
    /// of view of an uncalibrated camera is a guess good to a few tens of percent.
    pub sigma_focal_rel: f64,
    /// Prior standard deviation of k1 and k2 about 0.
    pub sigma_distortion: f64,
}

impl Default for BundleConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            matching: MatchConfig::default(),
            gate_px: 30.0,
            min_range_m: 0.05,
            max_range_factor: 2.5,
            ransac_threshold_px: 4.0,
            second_pass_threshold_px: 3.0,
            passes: 2,
            guide_radius_px: 64.0,
            guide_margin: 0.15,
            ransac_max_iterations: 500,
            max_baseline_angle_deg: 30.0,
            homography_gate_px: 24.0,
            min_baseline_m: 0.01,
            min_triangulation_angle_deg: 2.0,
            min_pair_inliers: 12,
            sigma_px: 1.0,
            huber: 2.0,
            sigma_tilt_rad: 0.5f64.to_radians(),
            sigma_depth_min_m: 0.005,
            sigma_position_min_m: 0.01,
            sigma_yaw_min_rad: 0.2f64.to_radians(),
            odometry_sigma_rel: 0.02,
            odometry_sigma_min_m: 0.003,
            sigma_altitude_m: 0.02,
            sigma_first_return_m: 0.003,
            echosounder_beam_deg: 10.0,
            echosounder_offset_m: [0.0; 3],
            outlier_px: 3.0,
            range_outlier_sigma: 3.0,
            rounds: 3,
            max_iterations: 100,
            tolerance: 1e-7,
            coarse_tolerance: 1e-5,
            estimate_focal: None,
            estimate_distortion: false,
            sigma_focal_rel: 0.2,
            sigma_distortion: 0.2,
        }
    }
}

impl BundleConfig {
    /// Which of the intrinsics (focal scale, k1, k2) the adjustment estimates.
    pub(crate) fn estimated_intrinsics(&self) -> [bool; 3] {
        let f = self.estimate_focal == Some(true);
        [f, f && self.estimate_distortion, f && self.estimate_distortion]
    }
}

/// The camera the adjustment estimated (self-calibration, [`BundleConfig::estimate_focal`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The input camera's focal length along u, pixels.
    pub focal_px_initial: f64,
    /// The estimate, pixels (fy scales with it).
    pub focal_px: f64,
    /// Its standard deviation from the adjustment's information (observations at `sigma_px`, the
    /// priors), pixels.
    pub focal_sigma_px: f64,
    /// The prior's standard deviation ([`BundleConfig::sigma_focal_rel`] × the input's), pixels.
    #[serde(default)]
    pub prior_sigma_px: f64,
    /// Whether k1, k2 were estimated.
    pub distortion_estimated: bool,
    /// The radial distortion estimated (0 when not).
    pub k1: f64,
    /// The same, r⁴.
    pub k2: f64,
    /// Their standard deviations (0 when not estimated).
    pub k_sigma: [f64; 2],
    /// The a-posteriori standard deviation of unit weight: the reprojection residuals' RMS per
    /// coordinate over their redundancy, in units of [`BundleConfig::sigma_px`]. The σ above are the
    /// information's scaled by it (never below the formal ones), since the features' true scatter, and
    /// whatever the model leaves (relief between the tie points, the lens), is what the observations'
    /// weight should have been.
    #[serde(default)]
    pub sigma_scale: f64,
}

impl Calibration {
    /// One line for a terminal.
    pub fn summary(&self) -> String {
        let rel = 100.0 * (self.focal_px / self.focal_px_initial - 1.0);
        let mut s = format!(
            "focal length estimated: {:.1} ± {:.1} px ({rel:+.1} % from the {:.1} px assumed)",
            self.focal_px, self.focal_sigma_px, self.focal_px_initial
        );
        // Pulled more than twice the prior's σ from a guess the prior already allows to be 20 % off, the
        // estimate is more likely explaining an error of the navigation's scale than the lens.
        if (self.focal_px - self.focal_px_initial).abs() > 2.0 * self.prior_sigma_px {
            s += "; far beyond its prior: the soundings or the navigation's baselines may be what is wrong";
        }
        if self.distortion_estimated {
            s += &format!(
                ", k1 {:.4} ± {:.4}, k2 {:.4} ± {:.4} (unit-weight σ {:.2})",
                self.k1, self.k_sigma[0], self.k2, self.k_sigma[1], self.sigma_scale
            );
        }
        s
    }
}

/// One image's vehicle pose as the adjustment starts, and the navigation's prior on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BundleCamera {
    /// Initial vehicle position, north, east, down, m.
    pub position: [f64; 3],
    /// Initial roll, pitch, yaw, rad.
    pub attitude: [f64; 3],
    /// The navigation's position, m (consecutive differences are the odometry, unless both cameras have
    /// a dead reckoning).
    pub prior_position: [f64; 3],
    /// Its standard deviations, m.
    pub sigma_position: [f64; 3],
    /// The navigation's roll, pitch, yaw, rad.
    pub prior_attitude: [f64; 3],
    /// Their standard deviations, rad.
    pub sigma_attitude: [f64; 3],
    /// The echosounder's range less the camera's mounting depth below the transducer
    /// (`offset_m` z − `echosounder_offset_m` z): the camera's altitude over a level bottom, m; NaN when
    /// unknown. The adjustment compares the range with the nearest tie point inside the beam.
    pub altitude_m: f64,
    /// The sounding's standard deviation, m; NaN: [`BundleConfig::sigma_altitude_m`].
    pub sigma_altitude_m: f64,
    /// The navigation's dead-reckoned north, east (its velocity integrated), m; NaN when it has none.
    /// Consecutive differences are the odometry where both cameras have it.
    pub dead_reckoning: [f64; 2],
}

/// Everything the adjustment needs.
pub struct BundleInput<'a> {
    /// Each image's features, in undistorted pixels.
    pub features: Vec<&'a FeatureSet>,
    /// Normalised camera coordinates → undistorted pixels.
    pub k: Matrix3<f64>,
    /// The camera's mounting ({V}, m).
    pub camera: &'a types::CameraModel,
    /// Per image, the starting pose and priors.
    pub cameras: Vec<BundleCamera>,
    /// Image pairs to match (i < j).
    pub pairs: Vec<(usize, usize)>,
    /// Per pair, the registration's homography (undistorted pixels of i → of j) when it registered it.
    pub homographies: Vec<Option<Matrix3<f64>>>,
    /// RANSAC seed.
    pub seed: u64,
}

/// A triangulated bottom point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TiePoint {
    /// North, east, down, m.
    pub position: [f64; 3],
    /// Images that see it.
    pub views: u32,
    /// Its observations' RMS reprojection error, pixels.
    pub rms_px: f32,
}

/// What the adjustment did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BundleStats {
    /// Pairs matched.
    pub pairs_matched: usize,
    /// Pairs with enough verified matches.
    pub pairs_verified: usize,
    /// Verified matches.
    pub matches: usize,
    /// Points kept at the end.
    pub points: usize,
    /// Observations kept at the end.
    pub observations: usize,
    /// Images that observe at least one point.
    pub cameras_tied: usize,
    /// RMS reprojection error before the first adjustment, pixels.
    pub rms_px_initial: f64,
    /// RMS reprojection error at the end, pixels.
    pub rms_px: f64,
    /// Levenberg–Marquardt iterations, all rounds.
    pub iterations: usize,
    /// Observations dropped as outliers.
    pub outliers: usize,
    /// Soundings held as the last pass ended.
    #[serde(default)]
    pub soundings: usize,
    /// Soundings the last pass dropped ([`BundleConfig::range_outlier_sigma`]).
    #[serde(default)]
    pub soundings_rejected: usize,
    /// What the soundings said of the adjustment's scale (none without soundings).
    #[serde(default)]
    pub scale: Option<ScaleCheck>,
    /// The camera estimated, when [`BundleConfig::estimate_focal`] is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
}

/// The adjusted poses and points.
#[derive(Debug, Clone)]
pub struct BundleResult {
    /// Vehicle positions, north, east, down, m.
    pub positions: Vec<[f64; 3]>,
    /// Vehicle roll, pitch, yaw, rad.
    pub attitudes: Vec<[f64; 3]>,
    /// The points.
    pub points: Vec<TiePoint>,
    /// For each image, the indices of the points it observes.
    pub observed: Vec<Vec<u32>>,
    /// Statistics.
    pub stats: BundleStats,
    /// The input camera with the focal length (and distortion) estimated, when it was
    /// ([`BundleConfig::estimate_focal`]).
    pub camera: Option<types::CameraModel>,
}

impl BundleResult {
    /// Image `i`'s camera.
    pub fn camera(&self, i: usize, camera: &types::CameraModel) -> CameraPose {
        let (p, a) = (self.positions[i], self.attitudes[i]);
        CameraPose::from_vehicle(camera, p[0], p[1], p[2], a[0], a[1], a[2])
    }
}

/// A camera's starting state: position, then roll, pitch, yaw.
fn start_of(c: &BundleCamera) -> Vector6<f64> {
    let (p, a) = (c.position, c.attitude);
    Vector6::new(p[0], p[1], p[2], a[0], a[1], a[2])
}

/// Runs the bundle adjustment.
///
/// # Errors
/// [`BundleError::FeatureCount`] when `inp` does not hold one feature set per camera.
pub fn bundle_adjust(inp: &BundleInput<'_>, cfg: &BundleConfig) -> Result<BundleResult, BundleError> {
    let n = inp.cameras.len();
    if inp.features.len() != n {
        return Err(BundleError::FeatureCount {
            features: inp.features.len(),
            cameras: n,
        });
    }
    let offset = Vector3::from(inp.camera.offset_m);
    // Camera frame → {V} is fixed: the transducer's lever arm from the camera, in the camera frame.
    let echo = camera_to_vehicle().transpose() * (Vector3::from(cfg.echosounder_offset_m) - offset);
    let q0: Vec<Vector6<f64>> = inp.cameras.iter().map(start_of).collect();
    let mut stats = BundleStats::default();
    let odometry: Vec<(usize, usize, f64)> = (1..n)
        .map(|j| {
            // Its σ grows with the distance travelled, the dead reckoning's when there is one: a filter's
            // positions jump by decimetres as it converges, which made its steps look long and loose.
            let d = odometry_step(&inp.cameras[j - 1], &inp.cameras[j]);
            let dist = d[0].hypot(d[1]);
            (
                j - 1,
                j,
                (cfg.odometry_sigma_rel * dist).max(cfg.odometry_sigma_min_m),
            )
        })
        .collect();
    let mut q = q0;
    let mut prob = Problem {
        inp,
        offset,
        echo,
        obs: Vec::new(),
        ranges: Vec::new(),
        range_outliers: HashSet::new(),
        odometry,
        cfg,
        intr: solver::IntrinsicsCell::default(),
        free: cfg.estimated_intrinsics(),
    };
    let mut x = Vec::new();
    let mut guides = DepthGuides::default();
    for pass in 0..cfg.passes.max(1) {
        let cams: Vec<_> = q.iter().map(|q| camera_of(q, &offset)).collect();
        let threshold = if pass == 0 {
            cfg.ransac_threshold_px
        } else {
            guides = DepthGuides::new(&prob, &cams, &x);
            cfg.second_pass_threshold_px
        };
        // The registration's homographies find the pairs the starting cameras cannot; the second pass
        // matches with the adjusted cameras, which hold those links, and its guided band keeps the
        // depths the first pass saw (a homography's gate admits a wrong twin along the epipolar line
        // at another depth, which two views cannot tell).
        let homographies: &[Option<Matrix3<f64>>] = if pass == 0 { &inp.homographies } else { &[] };
        // Self-calibrating, the later passes match with the focal length the earlier estimated (the
        // distortion estimated is left to the adjustment).
        let scaled;
        let matching = if prob.calibrating() && pass > 0 {
            scaled = with_focal_scale(inp, prob.intr.get().theta[0]);
            &scaled
        } else {
            inp
        };
        let (points, obs) = tracks(matching, &cams, &guides, threshold, homographies, cfg, &mut stats);
        x = points;
        prob.obs = obs;
        prob.range_outliers.clear();
        if pass == 0 {
            stats.rms_px_initial = rms(&prob, &q, &x).0;
        }
        stats.iterations += prob.adjust(&mut q, &mut x, &mut stats, pass + 1 == cfg.passes.max(1));
    }
    stats.soundings = prob.ranges.len();
    stats.soundings_rejected = prob.range_outliers.len();
    // The last round's outliers, and the points that drifted out of sight, leave the result.
    prob.drop_outliers(&q, &mut x, &mut stats);
    let (rms_px, errs) = rms(&prob, &q, &x);
    stats.rms_px = rms_px;
    stats.points = x.len();
    stats.observations = prob.obs.len();
    let mut observed: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut sq = vec![(0.0f64, 0u32); x.len()];
    for (o, e) in prob.obs.iter().zip(&errs) {
        observed[o.cam as usize].push(o.point);
        sq[o.point as usize].0 += e * e;
        sq[o.point as usize].1 += 1;
    }
    stats.cameras_tied = observed.iter().filter(|v| !v.is_empty()).count();
    let camera = prob.calibrating().then(|| {
        let cov = prob
            .intrinsics_covariance(&q, &x)
            .unwrap_or_else(|| Matrix3::from_element(f64::NAN));
        let [s, k1, k2] = prob.intr.get().theta;
        let scale = unit_weight_sigma(&errs, n_free(&prob, x.len()), cfg.sigma_px);
        let sd = |k: usize| {
            if prob.free[k] {
                scale.max(1.0) * cov[(k, k)].max(0.0).sqrt()
            } else {
                0.0
            }
        };
        let c = inp.camera;
        stats.calibration = Some(Calibration {
            focal_px_initial: inp.k[(0, 0)],
            focal_px: s * inp.k[(0, 0)],
            focal_sigma_px: sd(0) * inp.k[(0, 0)],
            prior_sigma_px: cfg.sigma_focal_rel * inp.k[(0, 0)],
            distortion_estimated: prob.free[1],
            k1,
            k2,
            k_sigma: [sd(1), sd(2)],
            sigma_scale: scale,
        });
        types::CameraModel {
            fx: s * inp.k[(0, 0)],
            fy: s * inp.k[(1, 1)],
            k1: c.k1 + k1,
            k2: c.k2 + k2,
            ..c.clone()
        }
    });
    Ok(BundleResult {
        positions: q.iter().map(|q| [q[0], q[1], q[2]]).collect(),
        attitudes: q.iter().map(|q| [q[3], q[4], q[5]]).collect(),
        points: x
            .iter()
            .zip(&sq)
            .map(|(p, &(s, c))| TiePoint {
                position: [p.x, p.y, p.z],
                views: c,
                rms_px: (s / c.max(1) as f64).sqrt() as f32,
            })
            .collect(),
        observed,
        stats,
        camera,
    })
}

/// The unknowns the reprojections determine: six per camera tied, three per point, the intrinsics free.
fn n_free(prob: &Problem<'_>, points: usize) -> usize {
    let tied: HashSet<u32> = prob.obs.iter().map(|o| o.cam).collect();
    6 * tied.len() + 3 * points + prob.free.iter().filter(|&&f| f).count()
}

/// √(Σ e² / σ² / (2·observations − unknowns)) over the finite reprojection errors `errs` (pixels, each
/// the length of a 2-vector); NaN without redundancy.
fn unit_weight_sigma(errs: &[f64], unknowns: usize, sigma_px: f64) -> f64 {
    let fin: Vec<f64> = errs.iter().copied().filter(|e| e.is_finite()).collect();
    let redundancy = (2 * fin.len()).saturating_sub(unknowns);
    if redundancy == 0 {
        return f64::NAN;
    }
    (fin.iter().map(|e| e * e).sum::<f64>() / (sigma_px * sigma_px) / redundancy as f64).sqrt()
}

/// `inp` with its camera matrix's focal lengths scaled by `s` (what the matching of a self-calibrating
/// pass uses).
fn with_focal_scale<'a>(inp: &BundleInput<'a>, s: f64) -> BundleInput<'a> {
    let mut k = inp.k;
    k[(0, 0)] *= s;
    k[(1, 1)] *= s;
    BundleInput {
        features: inp.features.clone(),
        k,
        camera: inp.camera,
        cameras: inp.cameras.clone(),
        pairs: inp.pairs.clone(),
        homographies: inp.homographies.clone(),
        seed: inp.seed,
    }
}
