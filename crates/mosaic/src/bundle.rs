//! Bundle adjustment: the cameras in 3D and the bottom's tie points, from the images' features.
//!
//! Why beyond the paper's §5.3: eq. 13 aligns images by homographies, i.e. it treats the bottom as a
//! plane. Over the Mequinenza boulders (0.3–0.5 m of relief seen from 0.45 m) a feature's position in
//! two images depends on its height as much as on the baseline between them, and one pair cannot tell
//! the two apart: the planar alignment puts the cameras 13 mm RMS off along the track, and the frames
//! over boulder tops, whose content moves with a parallax no homography explains, are not linked at
//! all. Here every camera has a 3D pose and every tie point a 3D position, and each observation is a
//! central projection whatever the relief (Triggs et al., "Bundle adjustment — a modern synthesis").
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
//!    alignment's carry the relief's parallax, and started there the epipolar check verified 317 of the
//!    demo dive's 908 pairs, against 545), the second again with the adjusted ones, *guided*: a feature's
//!    segment then spans only the depths of the first pass's tie points around it in its image (±15 %),
//!    so a shell among many alike no longer fails the ratio test against its twins along a long segment
//!    (the demo dive: 541 → 650 pairs verified).
//!
//! 6. **The registration's homographies** gate the first pass too: a match may also lie within
//!    `homography_gate_px` of where the pair's homography puts it, so a pair the images registered is
//!    not lost where the starting cameras are centimetres off across its baseline (the demo dive's 11
//!    hovering frames kept 1 of their 11 links to the lane). The second pass matches with the adjusted
//!    cameras and the guided band alone (the homography's disc would admit a twin at another depth).
//! 7. **Odometry** from the navigation's dead reckoning when it has one (`PoseInput::dead_reckoning`).
//!
//! Measured on the demo dive (`inspecsub demo`, 180 images over 0.5 m boulders): 30,994 tie points,
//! 0.38 px RMS; the cameras 0.47 / 0.23 cm RMS north / east off the simulator's truth after the best
//! translation, 0.25 cm after the best affine map (the smoothed navigation: 2.9 / 4.4 cm; without the
//! homography gate 0.89 / 0.50 and 0.74 cm), scale −0.21 % north, +0.06 % east. What is left: the 11
//! hovering frames sit about 1 cm off, as no image links them to the lane across a boulder crest and
//! the navigation's velocity (about 5 mm RMS per 1 s step) holds them there.

use crate::features::FeatureSet;
use crate::matching::{MatchConfig, PointGate, match_features_near_segments};
use crate::pose::{CameraPose, camera_to_vehicle, vehicle_rotation};
use crate::ransac::{Estimator, InlierCount, RansacConfig, UniformSampler, ransac};
use faer::Side;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};

type M23 = SMatrix<f64, 2, 3>;
type M26 = SMatrix<f64, 2, 6>;
type M63 = SMatrix<f64, 6, 3>;
/// d(centre)/dq and d(rotation)/dq of one camera, per parameter.
type CameraDerivatives = ([Vector3<f64>; 6], [Matrix3<f64>; 6]);
/// A pair and its verified matches (feature of i, feature of j).
type PairMatches = ((usize, usize), Vec<(u32, u32)>);

/// Parameters of the bundle adjustment; one TOML section `[register.bundle]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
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
        }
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
}

impl BundleResult {
    /// Image `i`'s camera.
    pub fn camera(&self, i: usize, camera: &types::CameraModel) -> CameraPose {
        let (p, a) = (self.positions[i], self.attitudes[i]);
        CameraPose::from_vehicle(camera, p[0], p[1], p[2], a[0], a[1], a[2])
    }
}

/// One camera's centre and rotation (camera → {W}) from its 6 parameters.
fn camera_of(q: &Vector6<f64>, offset: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let r_wv = vehicle_rotation(q[3], q[4], q[5]);
    (
        Vector3::new(q[0], q[1], q[2]) + r_wv * offset,
        r_wv * camera_to_vehicle(),
    )
}

/// The plane an image is best placed on after the adjustment: (depth under the camera centre, slope
/// (∂depth/∂north, ∂depth/∂east)), fitted to the tie points it sees, weighted like the blend (falling with
/// the distance from the image centre, where the mosaic takes most of its pixels) and robustly (Huber at
/// 1 cm); with fewer than 12 points, the level plane at the echosounder's range.
pub fn image_plane(
    res: &BundleResult,
    i: usize,
    pose: &CameraPose,
    k: &Matrix3<f64>,
    altitude_m: f64,
) -> (f64, [f64; 2]) {
    let c = Vector3::from(pose.centre);
    let echo = (c.z + altitude_m, [0.0, 0.0]);
    let (cx, cy) = (k[(0, 2)], k[(1, 2)]);
    let rmax = cx.hypot(cy);
    let pts: Vec<(Vector3<f64>, f64)> = res.observed[i]
        .iter()
        .filter_map(|&p| {
            let x = Vector3::from(res.points[p as usize].position);
            let xc = to_camera(&c, &pose.r_wc, &x)?;
            let uv = pixel(k, &xc);
            let w = (1.0 - (uv[0] - cx).hypot(uv[1] - cy) / rmax).max(0.0).powi(2);
            (w > 0.0).then_some((x - c, w))
        })
        .collect();
    if pts.len() < 12 {
        return echo;
    }
    let mut sol = Vector3::new(echo.0 - c.z, 0.0, 0.0);
    for _ in 0..5 {
        let mut a = Matrix3::zeros();
        let mut b = Vector3::zeros();
        for (d, w) in &pts {
            let row = Vector3::new(1.0, d.x, d.y);
            let r = d.z - row.dot(&sol);
            let w = w * huber(r / 0.01, 1.0).0;
            a += w * row * row.transpose();
            b += w * d.z * row;
        }
        let Some(s) = a.cholesky().map(|ch| ch.solve(&b)) else {
            return echo;
        };
        sol = s;
    }
    if !sol.iter().all(|v| v.is_finite()) || sol[0] <= 0.0 {
        return echo;
    }
    (c.z + sol[0], [sol[1].clamp(-1.0, 1.0), sol[2].clamp(-1.0, 1.0)])
}

/// Camera coordinates of `x`, or None behind the camera.
fn to_camera(c: &Vector3<f64>, r: &Matrix3<f64>, x: &Vector3<f64>) -> Option<Vector3<f64>> {
    let xc = r.transpose() * (x - c);
    (xc.z > 1e-6).then_some(xc)
}

fn pixel(k: &Matrix3<f64>, xc: &Vector3<f64>) -> [f64; 2] {
    [
        k[(0, 0)] * xc.x / xc.z + k[(0, 2)],
        k[(1, 1)] * xc.y / xc.z + k[(1, 2)],
    ]
}

/// The baseline's direction from two matches; residuals are distances from the epipolar line, px².
struct BaselineEstimator {
    /// The current estimate's baseline direction (unit), to fix the sign and bound the angle.
    t0: Vector3<f64>,
    cos_max: f64,
    /// Camera B's rotation (camera → {W}).
    r_b: Matrix3<f64>,
    focal: f64,
}

/// A match as two rays in {W} (not normalised) and B's normalised image point.
struct RayPair {
    ra: Vector3<f64>,
    rb: Vector3<f64>,
    xb: Vector3<f64>,
}

impl Estimator for BaselineEstimator {
    type Model = Vector3<f64>;
    type Datum = RayPair;
    const SAMPLE_SIZE: usize = 2;

    fn fit(&self, data: &[RayPair], sample: &[usize]) -> Option<Vector3<f64>> {
        let n = |d: &RayPair| d.ra.cross(&d.rb);
        let t = n(&data[sample[0]]).cross(&n(&data[sample[1]]));
        let t = t.try_normalize(1e-12)?;
        let t = if t.dot(&self.t0) < 0.0 { -t } else { t };
        (t.dot(&self.t0) >= self.cos_max).then_some(t)
    }

    fn residuals(&self, t: &Vector3<f64>, data: &[RayPair], out: &mut [f64]) {
        for (o, d) in out.iter_mut().zip(data) {
            let nb = self.r_b.transpose() * t.cross(&d.ra);
            let den = nb.x.hypot(nb.y);
            *o = if den > 1e-15 {
                (self.focal * nb.dot(&d.xb) / den).powi(2)
            } else {
                f64::INFINITY
            };
        }
    }
}

/// The verified matches of one pair: (feature of i, feature of j).
/// Per image, the depths (along the optical axis) of the tie points it sees, binned on one grid of pixel
/// cells: where a feature's match may lie once the first pass has seen the bottom.
#[derive(Debug, Clone, Default)]
struct DepthGuides {
    cell_px: f64,
    cols: usize,
    rows: usize,
    /// Per image, per cell, the nearest and farthest tie point's depth (∞, −∞ when none); no images
    /// when guiding is off.
    cells: Vec<Vec<[f64; 2]>>,
    margin: f64,
}

impl DepthGuides {
    /// The guides from the current points (none when guiding is off).
    fn new(prob: &Problem<'_>, cams: &[(Vector3<f64>, Matrix3<f64>)], x: &[Vector3<f64>]) -> Self {
        let cfg = prob.cfg;
        if cfg.guide_radius_px.is_nan() || cfg.guide_radius_px <= 0.0 || x.is_empty() {
            return Self::default();
        }
        // A feature looks in its cell and the 8 around it: with cells of half the radius, what it reads
        // lies within 0.5–1.5 radii of it (1 on average).
        let cell_px = 0.5 * cfg.guide_radius_px;
        let (w, h) = (prob.inp.camera.width as f64, prob.inp.camera.height as f64);
        let (cols, rows) = ((w / cell_px).ceil() as usize, (h / cell_px).ceil() as usize);
        let mut cells = vec![vec![[f64::INFINITY, f64::NEG_INFINITY]; cols * rows]; cams.len()];
        for o in &prob.obs {
            let (c, r) = &cams[o.cam as usize];
            let Some(xc) = to_camera(c, r, &x[o.point as usize]) else {
                continue;
            };
            let (cc, rr) = ((o.uv[0] / cell_px) as usize, (o.uv[1] / cell_px) as usize);
            if o.uv[0] < 0.0 || o.uv[1] < 0.0 || cc >= cols || rr >= rows {
                continue;
            }
            let cell = &mut cells[o.cam as usize][rr * cols + cc];
            *cell = [cell[0].min(xc.z), cell[1].max(xc.z)];
        }
        Self {
            cell_px,
            cols,
            rows,
            cells,
            margin: cfg.guide_margin,
        }
    }

    /// The depths a feature of image `cam` at (u, v) may have: those of the tie points in its cell and
    /// the 8 around, widened by the margin; `None` when none is there (or guiding is off).
    fn range(&self, cam: usize, u: f64, v: f64) -> Option<[f64; 2]> {
        let cells = self.cells.get(cam)?;
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (c, r) = ((u / self.cell_px) as usize, (v / self.cell_px) as usize);
        let mut lo_hi = [f64::INFINITY, f64::NEG_INFINITY];
        for rr in r.saturating_sub(1)..(r + 2).min(self.rows) {
            for cc in c.saturating_sub(1)..(c + 2).min(self.cols) {
                let [lo, hi] = cells[rr * self.cols + cc];
                lo_hi = [lo_hi[0].min(lo), lo_hi[1].max(hi)];
            }
        }
        (lo_hi[0] <= lo_hi[1]).then(|| [lo_hi[0] * (1.0 - self.margin), lo_hi[1] * (1.0 + self.margin)])
    }
}

fn match_pair(
    inp: &BundleInput<'_>,
    cams: &[(Vector3<f64>, Matrix3<f64>)],
    guides: &DepthGuides,
    (i, j): (usize, usize),
    homography: Option<&Matrix3<f64>>,
    threshold_px: f64,
    cfg: &BundleConfig,
) -> Vec<(u32, u32)> {
    let ((ci, ri), (cj, rj)) = (cams[i], cams[j]);
    let base = cj - ci;
    if base.norm() < cfg.min_baseline_m {
        return Vec::new();
    }
    let k_inv = inp.k.try_inverse().unwrap_or_else(Matrix3::identity);
    let (fa, fb) = (inp.features[i], inp.features[j]);
    let norm = |u: f64, v: f64| k_inv * Vector3::new(u, v, 1.0);
    let zmax = |a: f64| cfg.max_range_factor * if a.is_finite() { a } else { 1.0 };
    // Each feature's epipolar segment in the other image: its ray between the depths it may have (the
    // whole range, or what the tie points around it say).
    let segments = |f: &FeatureSet, (c0, r0): (Vector3<f64>, Matrix3<f64>), (c1, r1), z1: f64, cam: usize| {
        f.keypoints
            .iter()
            .map(|kp| {
                let d = r0 * norm(kp.x, kp.y);
                let range = guides.range(cam, kp.x, kp.y).unwrap_or([cfg.min_range_m, z1]);
                let ends = range.map(|z| to_camera(&c1, &r1, &(c0 + z * d)).map(|xc| pixel(&inp.k, &xc)));
                match ends {
                    [Some(a), Some(b)] => Some([a, b]),
                    _ => None,
                }
            })
            .collect::<Vec<_>>()
    };
    let seg_a = segments(fa, (ci, ri), (cj, rj), zmax(inp.cameras[i].altitude_m), i);
    let seg_b = segments(fb, (cj, rj), (ci, ri), zmax(inp.cameras[j].altitude_m), j);
    // Where the registration's homography (and its inverse) sends each feature; none without one.
    let h_gate = cfg.homography_gate_px;
    let transfer = |h: &Matrix3<f64>, f: &FeatureSet| -> Vec<Option<[f64; 2]>> {
        f.keypoints
            .iter()
            .map(|kp| {
                let p = h * Vector3::new(kp.x, kp.y, 1.0);
                (p.z.abs() > 1e-12).then(|| [p.x / p.z, p.y / p.z])
            })
            .collect()
    };
    let (h_a, h_b) = match homography
        .filter(|_| h_gate > 0.0)
        .and_then(|h| Some((h, h.try_inverse()?)))
    {
        Some((h, h_inv)) => (transfer(h, fa), transfer(&h_inv, fb)),
        None => (Vec::new(), Vec::new()),
    };
    // The band or the homography's transfer: candidates from a grid of the keypoints near either.
    let points = PointGate {
        a: &h_a,
        b: &h_b,
        radius_px: h_gate,
    };
    let matches =
        match_features_near_segments(fa, fb, &cfg.matching, &seg_a, &seg_b, cfg.gate_px, Some(&points));
    verify_pair(inp, (i, j), (ri, rj), base, &matches, threshold_px, cfg)
}

/// The candidate matches of a pair that the baseline's RANSAC verifies (rotations fixed), when enough.
fn verify_pair(
    inp: &BundleInput<'_>,
    (i, j): (usize, usize),
    (ri, rj): (Matrix3<f64>, Matrix3<f64>),
    base: Vector3<f64>,
    matches: &[crate::matching::Match],
    threshold_px: f64,
    cfg: &BundleConfig,
) -> Vec<(u32, u32)> {
    let (fa, fb) = (inp.features[i], inp.features[j]);
    let k_inv = inp.k.try_inverse().unwrap_or_else(Matrix3::identity);
    let norm = |u: f64, v: f64| k_inv * Vector3::new(u, v, 1.0);
    if matches.len() < cfg.min_pair_inliers {
        return Vec::new();
    }
    let data: Vec<RayPair> = matches
        .iter()
        .map(|m| {
            let (ka, kb) = (&fa.keypoints[m.a], &fb.keypoints[m.b]);
            let xb = norm(kb.x, kb.y);
            RayPair {
                ra: ri * norm(ka.x, ka.y),
                rb: rj * xb,
                xb,
            }
        })
        .collect();
    let est = BaselineEstimator {
        t0: base.normalize(),
        cos_max: cfg.max_baseline_angle_deg.to_radians().cos(),
        r_b: rj,
        focal: 0.5 * (inp.k[(0, 0)] + inp.k[(1, 1)]),
    };
    let consensus = InlierCount {
        threshold_sq: threshold_px.powi(2),
    };
    let rc = RansacConfig {
        max_iterations: cfg.ransac_max_iterations,
        min_iterations: 30,
        confidence: 0.999,
    };
    let mut sampler = UniformSampler::new(inp.seed ^ ((i as u64) << 32 | j as u64));
    let Some(res) = ransac(&est, &consensus, &mut sampler, &data, &rc) else {
        return Vec::new();
    };
    if res.inlier_count < cfg.min_pair_inliers {
        return Vec::new();
    }
    let inl = res.inliers;
    matches
        .iter()
        .zip(&inl)
        .filter(|(_, ok)| **ok)
        .map(|(m, _)| (m.a as u32, m.b as u32))
        .collect()
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// One observation: camera, point, undistorted pixel.
#[derive(Debug, Clone, Copy)]
struct Obs {
    cam: u32,
    point: u32,
    uv: [f64; 2],
}

/// The echosounder range of one camera against one point: the point's distance from the transducer.
#[derive(Debug, Clone, Copy)]
struct RangeObs {
    cam: u32,
    point: u32,
    /// The measured slant range from the transducer, m.
    range: f64,
    /// Its standard deviation, m.
    sigma: f64,
}

/// Least-squares point of rays (centre, direction); None when ill-conditioned.
fn triangulate(rays: &[(Vector3<f64>, Vector3<f64>)]) -> Option<Vector3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (c, d) in rays {
        let d = d.normalize();
        let m = Matrix3::identity() - d * d.transpose();
        a += m;
        b += m * c;
    }
    let eig = a.symmetric_eigenvalues();
    if eig.min() < 1e-6 * rays.len() as f64 {
        return None;
    }
    a.cholesky().map(|ch| ch.solve(&b))
}

/// The problem's state: parameters and fixed data.
struct Problem<'a> {
    inp: &'a BundleInput<'a>,
    offset: Vector3<f64>,
    /// The echosounder's transducer in the camera frame, m.
    echo: Vector3<f64>,
    obs: Vec<Obs>,
    ranges: Vec<RangeObs>,
    /// Cameras whose sounding this pass dropped ([`BundleConfig::range_outlier_sigma`]).
    range_outliers: HashSet<u32>,
    /// (i, j = i + 1, σ) of each odometry term.
    odometry: Vec<(usize, usize, f64)>,
    cfg: &'a BundleConfig,
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Huber weight and cost of a residual in σ units.
fn huber(r: f64, k: f64) -> (f64, f64) {
    let a = r.abs();
    if a <= k {
        (1.0, r * r)
    } else {
        (k / a, 2.0 * k * a - k * k)
    }
}

/// The navigation's displacement from camera `ci` to `cj` (north, east), m: its dead reckoning's when
/// both have one, else its positions'.
fn odometry_step(ci: &BundleCamera, cj: &BundleCamera) -> [f64; 2] {
    let (di, dj) = (ci.dead_reckoning, cj.dead_reckoning);
    if di.iter().chain(&dj).all(|v| v.is_finite()) {
        return [dj[0] - di[0], dj[1] - di[1]];
    }
    let (pi, pj) = (&ci.prior_position, &cj.prior_position);
    [pj[0] - pi[0], pj[1] - pi[1]]
}

impl Problem<'_> {
    fn odometry_step(&self, i: usize, j: usize) -> [f64; 2] {
        odometry_step(&self.inp.cameras[i], &self.inp.cameras[j])
    }

    fn prior_residuals(&self, i: usize, q: &Vector6<f64>) -> Vector6<f64> {
        let c = &self.inp.cameras[i];
        let mut r = Vector6::zeros();
        for k in 0..3 {
            r[k] = (q[k] - c.prior_position[k]) / c.sigma_position[k];
            r[3 + k] = wrap(q[3 + k] - c.prior_attitude[k]) / c.sigma_attitude[k];
        }
        r
    }

    fn cost(&self, q: &[Vector6<f64>], x: &[Vector3<f64>]) -> f64 {
        let cams: Vec<_> = q.iter().map(|q| camera_of(q, &self.offset)).collect();
        let s = self.cfg.sigma_px;
        let per_obs: Vec<f64> = self
            .obs
            .par_iter()
            .map(|o| {
                let (c, r) = &cams[o.cam as usize];
                match to_camera(c, r, &x[o.point as usize]) {
                    Some(xc) => {
                        let p = pixel(&self.inp.k, &xc);
                        huber((p[0] - o.uv[0]) / s, self.cfg.huber).1
                            + huber((p[1] - o.uv[1]) / s, self.cfg.huber).1
                    }
                    None => 1e6,
                }
            })
            .collect();
        // Summed in order: a parallel reduction's tree (and its rounding) depends on the scheduling.
        let mut cost: f64 = per_obs.iter().sum();
        for (i, qi) in q.iter().enumerate() {
            cost += self.prior_residuals(i, qi).norm_squared();
        }
        for &(i, j, sig) in &self.odometry {
            let d = self.odometry_step(i, j);
            for k in 0..2 {
                cost += (((q[j][k] - q[i][k]) - d[k]) / sig).powi(2);
            }
        }
        for ro in &self.ranges {
            let s = self.sounding_range(&cams[ro.cam as usize], &x[ro.point as usize]);
            cost += huber((s - ro.range) / ro.sigma, self.cfg.huber).1;
        }
        cost
    }

    /// The distance from the echosounder's transducer of camera `cam` (centre, rotation) to point `x`.
    fn sounding_range(&self, cam: &(Vector3<f64>, Matrix3<f64>), x: &Vector3<f64>) -> f64 {
        let (c, r) = cam;
        (r.transpose() * (x - c) - self.echo).norm()
    }

    /// Rounds of Levenberg–Marquardt, each followed by dropping the outliers; returns the iterations.
    /// The last pass ends with an adjustment to [`BundleConfig::tolerance`], the others stop at
    /// [`BundleConfig::coarse_tolerance`].
    fn adjust(
        &mut self,
        q: &mut [Vector6<f64>],
        x: &mut Vec<Vector3<f64>>,
        stats: &mut BundleStats,
        last_pass: bool,
    ) -> Result<usize, String> {
        let cfg = self.cfg;
        let rounds = cfg.rounds.max(1);
        let mut iterations = 0;
        for round in 0..rounds {
            self.ranges = range_terms(self, q, x);
            let last_round = round + 1 == rounds;
            let fine = last_pass && last_round;
            let tol = if fine { cfg.tolerance } else { cfg.coarse_tolerance };
            iterations += self.solve(q, x, tol)?;
            if last_round {
                break;
            }
            if self.drop_outliers(q, x, stats) == 0 {
                // Nothing left to drop: this round was the last, so finish it to the fine tolerance.
                if last_pass {
                    iterations += self.solve(q, x, cfg.tolerance)?;
                }
                break;
            }
        }
        Ok(iterations)
    }

    /// Drops the observations off by more than the outlier threshold (or out of their camera's sight),
    /// then the points left with fewer than two views; returns the observations dropped.
    fn drop_outliers(
        &mut self,
        q: &[Vector6<f64>],
        x: &mut Vec<Vector3<f64>>,
        stats: &mut BundleStats,
    ) -> usize {
        let (_, errs) = rms(self, q, x);
        let before = self.obs.len();
        let keep: Vec<Obs> = self
            .obs
            .iter()
            .zip(&errs)
            .filter(|(_, e)| **e <= self.cfg.outlier_px)
            .map(|(o, _)| *o)
            .collect();
        stats.outliers += before - keep.len();
        // Soundings, against the points as the adjustment left them (before compaction renumbers them).
        let cams: Vec<_> = q.iter().map(|q| camera_of(q, &self.offset)).collect();
        let mut dropped_ranges = 0;
        for ro in &self.ranges {
            let s = self.sounding_range(&cams[ro.cam as usize], &x[ro.point as usize]);
            if (s - ro.range).abs() > self.cfg.range_outlier_sigma * ro.sigma
                && self.range_outliers.insert(ro.cam)
            {
                dropped_ranges += 1;
            }
        }
        // The next round's `range_terms` leaves the dropped soundings out.
        let (xs, os) = compact(x, keep);
        *x = xs;
        self.obs = os;
        before - self.obs.len() + dropped_ranges
    }

    /// Levenberg–Marquardt; returns the iterations taken.
    fn solve(&self, q: &mut [Vector6<f64>], x: &mut [Vector3<f64>], tolerance: f64) -> Result<usize, String> {
        let n = q.len();
        let cfg = self.cfg;
        let mut lambda = 1e-3;
        let mut cost = self.cost(q, x);
        let mut iterations = 0;
        let pattern = Pattern::new(self, n, x.len());
        for _ in 0..cfg.max_iterations {
            iterations += 1;
            let lin = self.linearise(&pattern, q, x);
            let mut accepted = false;
            for _ in 0..8 {
                match self.step(&lin, &pattern, lambda, n) {
                    Some((dq, dx)) => {
                        let qn: Vec<Vector6<f64>> = q.iter().zip(&dq).map(|(a, b)| a + b).collect();
                        let xn: Vec<Vector3<f64>> = x.iter().zip(&dx).map(|(a, b)| a + b).collect();
                        let c1 = self.cost(&qn, &xn);
                        if c1 < cost {
                            let rel = (cost - c1) / cost.max(1e-300);
                            q.copy_from_slice(&qn);
                            x.copy_from_slice(&xn);
                            cost = c1;
                            lambda = (lambda * 0.3).max(1e-9);
                            accepted = rel > tolerance;
                            break;
                        }
                        lambda *= 10.0;
                    }
                    None => lambda *= 10.0,
                }
            }
            if !accepted {
                break;
            }
        }
        Ok(iterations)
    }

    fn linearise(&self, pattern: &Pattern, q: &[Vector6<f64>], x: &[Vector3<f64>]) -> Linearised {
        let n = q.len();
        let off = self.offset;
        let cams: Vec<_> = q.iter().map(|q| camera_of(q, &off)).collect();
        // d(centre)/dq and d(R)/dq per camera, by central differences (exact to ~1e-10).
        let derivs: Vec<CameraDerivatives> = q
            .iter()
            .map(|qi| {
                let h = 1e-6;
                let mut dc = [Vector3::zeros(); 6];
                let mut dr = [Matrix3::zeros(); 6];
                for k in 0..6 {
                    let (mut a, mut b) = (*qi, *qi);
                    a[k] += h;
                    b[k] -= h;
                    let ((ca, ra), (cb, rb)) = (camera_of(&a, &off), camera_of(&b, &off));
                    dc[k] = (ca - cb) / (2.0 * h);
                    dr[k] = (ra - rb) / (2.0 * h);
                }
                (dc, dr)
            })
            .collect();
        let s2 = 1.0 / (self.cfg.sigma_px * self.cfg.sigma_px);
        let (fx, fy) = (self.inp.k[(0, 0)], self.inp.k[(1, 1)]);
        let obs: Vec<ObsLin> = self
            .obs
            .par_iter()
            .map(|o| {
                let (c, r) = &cams[o.cam as usize];
                let xp = x[o.point as usize];
                let d = xp - c;
                let xc = r.transpose() * d;
                if xc.z <= 1e-6 {
                    return ObsLin::default();
                }
                let p = pixel(&self.inp.k, &xc);
                let res = [p[0] - o.uv[0], p[1] - o.uv[1]];
                let w: [f64; 2] =
                    std::array::from_fn(|a| s2 * huber(res[a] * self.cfg.sigma_px.recip(), self.cfg.huber).0);
                let jp = M23::new(
                    fx / xc.z,
                    0.0,
                    -fx * xc.x / (xc.z * xc.z),
                    0.0,
                    fy / xc.z,
                    -fy * xc.y / (xc.z * xc.z),
                );
                let (dc, dr) = &derivs[o.cam as usize];
                let mut jc = M26::zeros();
                for k in 0..6 {
                    let dxc = dr[k].transpose() * d - r.transpose() * dc[k];
                    jc.set_column(k, &(jp * dxc));
                }
                let jx = jp * r.transpose();
                ObsLin { jc, jx, r: res, w }
            })
            .collect();
        // Priors and odometry on the cameras.
        let mut u = vec![Matrix6::zeros(); n];
        let mut gc = vec![Vector6::zeros(); n];
        for (i, qi) in q.iter().enumerate() {
            let c = &self.inp.cameras[i];
            let r = self.prior_residuals(i, qi);
            for k in 0..6 {
                let s = if k < 3 {
                    c.sigma_position[k]
                } else {
                    c.sigma_attitude[k - 3]
                };
                u[i][(k, k)] += 1.0 / (s * s);
                gc[i][k] += r[k] / s;
            }
        }
        let mut cross: HashMap<(usize, usize), Matrix6<f64>> = HashMap::new();
        for &(i, j, sig) in &self.odometry {
            let d = self.odometry_step(i, j);
            let w = 1.0 / (sig * sig);
            for k in 0..2 {
                let r = (q[j][k] - q[i][k]) - d[k];
                u[i][(k, k)] += w;
                u[j][(k, k)] += w;
                gc[i][k] -= w * r;
                gc[j][k] += w * r;
                cross.entry((j, i)).or_insert_with(Matrix6::zeros)[(k, k)] -= w;
            }
        }
        // Echosounder ranges: the point's distance from the transducer (fixed in the camera frame).
        let mut ranges = Vec::with_capacity(self.ranges.len());
        for ro in &self.ranges {
            let (ci, (c, r)) = (ro.cam as usize, &cams[ro.cam as usize]);
            let d = x[ro.point as usize] - c;
            let u = r.transpose() * d - self.echo;
            let s = u.norm();
            let res = s - ro.range;
            let sa = ro.sigma;
            let w = huber(res / sa, self.cfg.huber).0 / (sa * sa);
            let (dc, dr) = &derivs[ci];
            let e = u / s.max(1e-9);
            let jc = Vector6::from_fn(|k, _| e.dot(&(dr[k].transpose() * d - r.transpose() * dc[k])));
            let jx: Vector3<f64> = r * e;
            ranges.push((jc, jx, res, w));
        }
        // Accumulate the normal equations (undamped); the damping is the step's. Each camera's and each
        // point's sums take its terms in the observations' order (the same sums, to the bit, as one pass
        // over the observations), in parallel over cameras and over points.
        let m = x.len();
        let pat = pattern;
        // Each worker owns a range of cameras and scans every term in order, so that the terms are read
        // in memory order and each camera's sum keeps it.
        let cams_of = |part: &CamPart| part.cams.clone();
        let u_parts = split_by(&mut u, pat.parts.iter().map(cams_of));
        let gc_parts = split_by(&mut gc, pat.parts.iter().map(cams_of));
        pat.parts
            .par_iter()
            .zip(u_parts)
            .zip(gc_parts)
            .for_each(|((part, us), gs)| {
                let c0 = part.cams.start;
                for (o, l) in self.obs.iter().zip(&obs) {
                    let c = o.cam as usize;
                    if !part.cams.contains(&c) {
                        continue;
                    }
                    for a in 0..2 {
                        let jc = lin_row6(&l.jc, a);
                        us[c - c0] += l.w[a] * jc * jc.transpose();
                        gs[c - c0] += l.w[a] * l.r[a] * jc;
                    }
                }
                // Ranges couple a camera and a point like an observation.
                for (ro, (jc, _, r, w)) in self.ranges.iter().zip(&ranges) {
                    let c = ro.cam as usize;
                    if part.cams.contains(&c) {
                        us[c - c0] += *w * jc * jc.transpose();
                        gs[c - c0] += *w * *r * jc;
                    }
                }
            });
        let mut v = vec![Matrix3::zeros(); m];
        let mut gp = vec![Vector3::zeros(); m];
        let mut couplings = vec![M63::zeros(); pat.slot_cam.len()];
        let mut per_point: Vec<&mut [M63]> = Vec::with_capacity(m);
        let mut rest = couplings.as_mut_slice();
        for p in 0..m {
            let (mine, tail) = rest.split_at_mut(pat.slot_start[p + 1] - pat.slot_start[p]);
            per_point.push(mine);
            rest = tail;
        }
        per_point
            .into_par_iter()
            .zip(v.par_iter_mut())
            .zip(gp.par_iter_mut())
            .enumerate()
            .for_each(|(p, ((slots, vp), gpp))| {
                let base = pat.slot_start[p];
                let mut couple = |(slot, first): (u32, bool), w: M63| {
                    let e = &mut slots[slot as usize - base];
                    if first {
                        *e = w;
                    } else {
                        *e += w;
                    }
                };
                for &k in pat.point_obs.of(p) {
                    let l = &obs[k as usize];
                    let mut wb = M63::zeros();
                    for a in 0..2 {
                        let (jc, jx) = (lin_row6(&l.jc, a), lin_row3(&l.jx, a));
                        *vp += l.w[a] * jx * jx.transpose();
                        *gpp += l.w[a] * l.r[a] * jx;
                        wb += l.w[a] * jc * jx.transpose();
                    }
                    couple(pat.obs_slot[k as usize], wb);
                }
                for &k in pat.point_ranges.of(p) {
                    let (jc, jx, r, w) = &ranges[k as usize];
                    *vp += *w * jx * jx.transpose();
                    *gpp += *w * *r * jx;
                    couple(pat.range_slot[k as usize], *w * jc * jx.transpose());
                }
            });
        Linearised {
            u,
            gc,
            v,
            gp,
            couplings,
            cross,
        }
    }

    /// One damped Gauss–Newton step (points eliminated).
    #[allow(clippy::type_complexity)]
    fn step(
        &self,
        lin: &Linearised,
        pattern: &Pattern,
        lambda: f64,
        n: usize,
    ) -> Option<(Vec<Vector6<f64>>, Vec<Vector3<f64>>)> {
        let (mut u, gc, v, gp) = (lin.u.clone(), &lin.gc, &lin.v, &lin.gp);
        let m = v.len();
        for ui in &mut u {
            for k in 0..6 {
                ui[(k, k)] = ui[(k, k)] * (1.0 + lambda) + 1e-12;
            }
        }
        let v_inv: Vec<Matrix3<f64>> = v
            .par_iter()
            .map(|vp| {
                let mut vp = *vp;
                for k in 0..3 {
                    vp[(k, k)] = vp[(k, k)] * (1.0 + lambda) + 1e-12;
                }
                vp.try_inverse()
            })
            .collect::<Option<_>>()?;
        // Reduced camera system S δc = rhs.
        let pat = pattern;
        let mut s = vec![Matrix6::zeros(); pat.blocks.len()];
        for (&(a, b), blk) in &lin.cross {
            s[pat.block(a, b)?] = *blk;
        }
        let mut rhs: Vec<Vector6<f64>> = gc.iter().map(|g| -g).collect();
        // Each worker owns a range of cameras (and so of blocks (a, ·)) and scans every point's terms in
        // the points' order.
        let s_parts = split_by(&mut s, pat.parts.iter().map(|p| p.blocks.clone()));
        let rhs_parts = split_by(&mut rhs, pat.parts.iter().map(|p| p.cams.clone()));
        pat.parts
            .par_iter()
            .zip(s_parts)
            .zip(rhs_parts)
            .for_each(|((part, ss), rs)| {
                let (c0, k0) = (part.cams.start, part.blocks.start);
                for (p, vi) in v_inv.iter().enumerate() {
                    for sa in pat.slot_start[p]..pat.slot_start[p + 1] {
                        let a = pat.slot_cam[sa];
                        if !part.cams.contains(&a) {
                            continue;
                        }
                        let wv = lin.couplings[sa] * vi;
                        rs[a - c0] += wv * gp[p];
                        for &(blk, sb) in &pat.pairs[pat.slot_pairs[sa]..pat.slot_pairs[sa + 1]] {
                            ss[blk as usize - k0] -= wv * lin.couplings[sb as usize].transpose();
                        }
                    }
                }
                for a in part.cams.clone() {
                    ss[pat.diag_block[a] as usize - k0] += u[a];
                }
            });
        let values: Vec<f64> = pat
            .gather
            .iter()
            .map(|&(b, r, c)| s[b as usize][(r as usize, c as usize)])
            .collect();
        let mat = SparseColMatRef::new(pat.csc.as_ref(), &values);
        let llt = Llt::try_new_with_symbolic(pat.llt.clone()?, mat, Side::Lower).ok()?;
        use faer::linalg::solvers::Solve;
        let dim = 6 * n;
        let b = faer::Col::<f64>::from_fn(dim, |k| rhs[k / 6][k % 6]);
        let sol = llt.solve(&b);
        let dq: Vec<Vector6<f64>> = (0..n).map(|i| Vector6::from_fn(|k, _| sol[6 * i + k])).collect();
        if dq.iter().any(|d| !d.iter().all(|v| v.is_finite())) {
            return None;
        }
        let dx: Vec<Vector3<f64>> = (0..m)
            .into_par_iter()
            .map(|p| {
                let mut b = -gp[p];
                for k in pat.slot_start[p]..pat.slot_start[p + 1] {
                    b -= lin.couplings[k].transpose() * dq[pat.slot_cam[k]];
                }
                v_inv[p] * b
            })
            .collect();
        Some((dq, dx))
    }
}

fn lin_row6(j: &M26, a: usize) -> Vector6<f64> {
    j.row(a).transpose()
}

fn lin_row3(j: &M23, a: usize) -> Vector3<f64> {
    j.row(a).transpose()
}

#[derive(Debug, Clone, Copy, Default)]
struct ObsLin {
    jc: M26,
    jx: M23,
    r: [f64; 2],
    w: [f64; 2],
}

struct Linearised {
    u: Vec<Matrix6<f64>>,
    gc: Vec<Vector6<f64>>,
    cross: HashMap<(usize, usize), Matrix6<f64>>,
    v: Vec<Matrix3<f64>>,
    gp: Vec<Vector3<f64>>,
    /// Per coupling slot of [`Pattern`], its W = Jcᵀ w Jx block.
    couplings: Vec<M63>,
}

/// The sparsity of the normal equations while the observations stay the same (one [`Problem::solve`]):
/// each point's camera couplings, the reduced camera system's blocks, their compressed-column pattern and
/// its symbolic Cholesky factor. Every iteration and every damping retry of the solve reuses it instead
/// of hashing the blocks and ordering the matrix again; the blocks are summed in the order a per-point
/// list and a block map gave, so the step is the same to the bit.
struct Pattern {
    /// Point p's coupling slots are `slot_start[p]..slot_start[p + 1]`, its cameras in the order the
    /// observations (then the range terms) first name them.
    slot_start: Vec<usize>,
    slot_cam: Vec<usize>,
    /// Per observation, then per range term: its slot, and whether it is the slot's first term.
    obs_slot: Vec<(u32, bool)>,
    range_slot: Vec<(u32, bool)>,
    /// The observations and the range terms of each point, in their order.
    point_obs: Groups<u32>,
    point_ranges: Groups<u32>,
    /// The blocks (a, b), b ≤ a, of the reduced camera system, sorted.
    blocks: Vec<(usize, usize)>,
    diag_block: Vec<u32>,
    /// Per point, per slot pair (camera a's, camera b's ≤ a) in that loop order: (block, slot b); slot
    /// a's pairs are `pairs[slot_pairs[a]..slot_pairs[a + 1]]`.
    pairs: Vec<(u32, u32)>,
    slot_pairs: Vec<usize>,
    /// One contiguous range of cameras per worker, balanced by their terms.
    parts: Vec<CamPart>,
    /// The lower triangle in compressed columns, and per stored value its (block, row, column).
    csc: SymbolicSparseColMat<usize>,
    gather: Vec<(u32, u8, u8)>,
    /// None when the symbolic factorisation failed (every step then fails, as it would have).
    llt: Option<SymbolicLlt<usize>>,
}

impl Pattern {
    fn new(prob: &Problem<'_>, n: usize, m: usize) -> Self {
        let mut cams_of: Vec<Vec<usize>> = vec![Vec::new(); m];
        let mut local = |cam: usize, point: usize| -> (usize, bool) {
            let list = &mut cams_of[point];
            match list.iter().position(|&c| c == cam) {
                Some(k) => (k, false),
                None => {
                    list.push(cam);
                    (list.len() - 1, true)
                }
            }
        };
        let obs_local: Vec<_> = prob
            .obs
            .iter()
            .map(|o| (o.point as usize, local(o.cam as usize, o.point as usize)))
            .collect();
        let range_local: Vec<_> = prob
            .ranges
            .iter()
            .map(|r| (r.point as usize, local(r.cam as usize, r.point as usize)))
            .collect();
        let mut slot_start = Vec::with_capacity(m + 1);
        slot_start.push(0);
        for list in &cams_of {
            slot_start.push(slot_start.last().expect("start") + list.len());
        }
        let slot_cam: Vec<usize> = cams_of.concat();
        let global = |v: Vec<(usize, (usize, bool))>| -> Vec<(u32, bool)> {
            v.into_iter()
                .map(|(p, (k, first))| ((slot_start[p] + k) as u32, first))
                .collect()
        };
        let (obs_slot, range_slot) = (global(obs_local), global(range_local));
        let mut keys: Vec<(usize, usize)> = Vec::new();
        for p in 0..m {
            let cams = &slot_cam[slot_start[p]..slot_start[p + 1]];
            for &a in cams {
                keys.extend(cams.iter().filter(|&&b| b <= a).map(|&b| (a, b)));
            }
        }
        keys.extend(prob.odometry.iter().map(|&(i, j, _)| (j, i)));
        keys.extend((0..n).map(|i| (i, i)));
        keys.sort_unstable();
        keys.dedup();
        let find = |a: usize, b: usize| keys.binary_search(&(a, b)).expect("key listed") as u32;
        let mut pairs = Vec::new();
        let mut slot_pairs = Vec::with_capacity(slot_cam.len() + 1);
        let mut work = vec![0usize; n];
        for p in 0..m {
            let slots = slot_start[p]..slot_start[p + 1];
            for sa in slots.clone() {
                let a = slot_cam[sa];
                slot_pairs.push(pairs.len());
                for sb in slots.clone().filter(|&sb| slot_cam[sb] <= a) {
                    pairs.push((find(a, slot_cam[sb]), sb as u32));
                    work[a] += 1;
                }
            }
        }
        slot_pairs.push(pairs.len());
        for o in &prob.obs {
            work[o.cam as usize] += 1;
        }
        let diag_block: Vec<u32> = (0..n).map(|i| find(i, i)).collect();
        let workers = rayon::current_num_threads().clamp(1, n.max(1));
        let total: usize = work.iter().sum();
        let mut parts = Vec::with_capacity(workers);
        let (mut c0, mut acc) = (0, 0);
        for w in 0..workers {
            let target = total * (w + 1) / workers;
            let mut c1 = c0;
            while c1 < n && (acc < target || w + 1 == workers) {
                acc += work[c1];
                c1 += 1;
            }
            // Blocks (a, ·) of cameras c0..c1 are contiguous in the sorted keys.
            let k0 = keys.partition_point(|&(a, _)| a < c0);
            let k1 = keys.partition_point(|&(a, _)| a < c1);
            parts.push(CamPart {
                cams: c0..c1,
                blocks: k0..k1,
            });
            c0 = c1;
        }
        let numbered = |v: Vec<(usize, usize)>, groups: usize| {
            Groups::new(groups, v.into_iter().enumerate().map(|(k, (g, _))| (g, k as u32)))
        };
        let point_obs = numbered(prob.obs.iter().map(|o| (o.point as usize, 0)).collect(), m);
        let point_ranges = numbered(prob.ranges.iter().map(|o| (o.point as usize, 0)).collect(), m);
        // Column 6b + c holds rows 6a + r of the blocks (a, b), a ≥ b, and r ≥ c on the diagonal.
        let dim = 6 * n;
        let mut cols: Vec<Vec<(usize, u32, u8, u8)>> = vec![Vec::new(); dim];
        for (k, &(a, b)) in keys.iter().enumerate() {
            for r in 0..6 {
                for c in 0..6 {
                    if a != b || c <= r {
                        cols[6 * b + c].push((6 * a + r, k as u32, r as u8, c as u8));
                    }
                }
            }
        }
        let mut col_ptr = Vec::with_capacity(dim + 1);
        let mut row_idx = Vec::new();
        let mut gather = Vec::new();
        col_ptr.push(0);
        for mut col in cols {
            col.sort_unstable_by_key(|e| e.0);
            for (row, k, r, c) in col {
                row_idx.push(row);
                gather.push((k, r, c));
            }
            col_ptr.push(row_idx.len());
        }
        let csc = SymbolicSparseColMat::new_checked(dim, dim, col_ptr, None, row_idx);
        let llt = SymbolicLlt::try_new(csc.as_ref(), Side::Lower).ok();
        Self {
            slot_start,
            slot_cam,

            obs_slot,
            range_slot,
            point_obs,
            point_ranges,
            blocks: keys,
            diag_block,
            pairs,
            slot_pairs,
            parts,
            csc,
            gather,
            llt,
        }
    }

    /// The index of block (a, b) (None: not in the pattern, a bug).
    fn block(&self, a: usize, b: usize) -> Option<usize> {
        self.blocks.binary_search(&(a, b)).ok()
    }
}

/// A worker's share of the cameras, and the blocks (a, ·) of the reduced system they own.
struct CamPart {
    cams: std::ops::Range<usize>,
    blocks: std::ops::Range<usize>,
}

/// `v` cut into the consecutive `ranges` (which cover it from the start, in order).
fn split_by<T>(v: &mut [T], ranges: impl Iterator<Item = std::ops::Range<usize>>) -> Vec<&mut [T]> {
    let mut out = Vec::new();
    let (mut rest, mut at) = (v, 0);
    for r in ranges {
        let (head, tail) = std::mem::take(&mut rest)[r.start - at..].split_at_mut(r.len());
        out.push(head);
        (rest, at) = (tail, r.end);
    }
    out
}

/// Items grouped by a key `0..groups`, each group in the items' order (compressed rows).
struct Groups<T> {
    start: Vec<usize>,
    items: Vec<T>,
}

impl<T: Copy + Default> Groups<T> {
    fn new(groups: usize, items: impl IntoIterator<Item = (usize, T)>) -> Self {
        let items: Vec<(usize, T)> = items.into_iter().collect();
        let mut start = vec![0usize; groups + 1];
        for &(g, _) in &items {
            start[g + 1] += 1;
        }
        for g in 0..groups {
            start[g + 1] += start[g];
        }
        let mut next = start.clone();
        let mut out = vec![T::default(); items.len()];
        for (g, t) in items {
            out[next[g]] = t;
            next[g] += 1;
        }
        Self { start, items: out }
    }

    fn of(&self, g: usize) -> &[T] {
        &self.items[self.start[g]..self.start[g + 1]]
    }
}

/// Matches every pair, verifies, joins the matches into tracks and triangulates them with `cams`.
fn tracks(
    inp: &BundleInput<'_>,
    cams: &[(Vector3<f64>, Matrix3<f64>)],
    guides: &DepthGuides,
    threshold_px: f64,
    homographies: &[Option<Matrix3<f64>>],
    cfg: &BundleConfig,
    stats: &mut BundleStats,
) -> (Vec<Vector3<f64>>, Vec<Obs>) {
    let n = inp.cameras.len();
    // 1–2: verified matches per pair.
    let verified: Vec<PairMatches> = inp
        .pairs
        .par_iter()
        .enumerate()
        .filter(|(_, (i, j))| i < j && *j < n)
        .map(|(k, &(i, j))| {
            let h = homographies.get(k).and_then(Option::as_ref);
            (
                (i, j),
                match_pair(inp, cams, guides, (i, j), h, threshold_px, cfg),
            )
        })
        .collect();
    stats.pairs_matched = verified.len();
    stats.pairs_verified = 0;
    stats.matches = 0;
    // 3: tracks.
    let mut base = vec![0u32; n + 1];
    for i in 0..n {
        base[i + 1] = base[i] + inp.features[i].len() as u32;
    }
    let mut parent: Vec<u32> = (0..base[n]).collect();
    for ((i, j), ms) in &verified {
        if ms.is_empty() {
            continue;
        }
        stats.pairs_verified += 1;
        stats.matches += ms.len();
        for &(a, b) in ms {
            let (ra, rb) = (find(&mut parent, base[*i] + a), find(&mut parent, base[*j] + b));
            if ra != rb {
                parent[ra.max(rb) as usize] = ra.min(rb);
            }
        }
    }
    let mut used = vec![false; base[n] as usize];
    for ((i, j), ms) in &verified {
        for &(a, b) in ms {
            used[(base[*i] + a) as usize] = true;
            used[(base[*j] + b) as usize] = true;
        }
    }
    let mut groups: HashMap<u32, Vec<(u32, u32)>> = HashMap::new();
    for (i, (b, set)) in base.iter().zip(&inp.features).enumerate() {
        for f in 0..set.len() as u32 {
            let id = b + f;
            if used[id as usize] {
                let root = find(&mut parent, id);
                groups.entry(root).or_default().push((i as u32, f));
            }
        }
    }
    let mut roots: Vec<u32> = groups.keys().copied().collect();
    roots.sort_unstable();
    let k_inv = inp.k.try_inverse().unwrap_or_else(Matrix3::identity);
    let mut points = Vec::new();
    let mut obs = Vec::new();
    for root in roots {
        let g = &groups[&root];
        if g.len() < 2 || g.windows(2).any(|w| w[0].0 == w[1].0) {
            continue; // one image twice: an ambiguous track
        }
        let uv: Vec<[f64; 2]> = g
            .iter()
            .map(|&(i, f)| {
                let kp = &inp.features[i as usize].keypoints[f as usize];
                [kp.x, kp.y]
            })
            .collect();
        let rays: Vec<_> = g
            .iter()
            .zip(&uv)
            .map(|(&(i, _), p)| {
                let (c, r) = cams[i as usize];
                (c, r * (k_inv * Vector3::new(p[0], p[1], 1.0)))
            })
            .collect();
        // Rays nearly parallel give a point whose depth the adjustment cannot hold.
        let angle = rays
            .iter()
            .flat_map(|a| rays.iter().map(move |b| a.1.angle(&b.1)))
            .fold(0.0, f64::max);
        if angle < cfg.min_triangulation_angle_deg.to_radians() {
            continue;
        }
        let Some(x) = triangulate(&rays) else { continue };
        // In front of every camera and not absurdly far from its observations (the starting poses may be
        // centimetres off: the adjustment and its outlier rounds judge the rest).
        let ok = g.iter().zip(&uv).all(|(&(i, _), p)| {
            let (c, r) = &cams[i as usize];
            to_camera(c, r, &x).is_some_and(|xc| {
                let q = pixel(&inp.k, &xc);
                let alt = inp.cameras[i as usize].altitude_m;
                let far = cfg.max_range_factor * if alt.is_finite() { alt } else { 1.0 };
                xc.z > 0.5 * cfg.min_range_m
                    && xc.z < far
                    && (q[0] - p[0]).hypot(q[1] - p[1]) < 4.0 * cfg.gate_px
            })
        });
        if !ok {
            continue;
        }
        let pid = points.len() as u32;
        points.push(x);
        for (&(i, _), p) in g.iter().zip(&uv) {
            obs.push(Obs {
                cam: i,
                point: pid,
                uv: *p,
            });
        }
    }
    (points, obs)
}

/// A camera's starting state: position, then roll, pitch, yaw.
fn start_of(c: &BundleCamera) -> Vector6<f64> {
    let (p, a) = (c.position, c.attitude);
    Vector6::new(p[0], p[1], p[2], a[0], a[1], a[2])
}

/// Runs the bundle adjustment.
pub fn bundle_adjust(inp: &BundleInput<'_>, cfg: &BundleConfig) -> Result<BundleResult, String> {
    let n = inp.cameras.len();
    if inp.features.len() != n {
        return Err(format!("{} feature sets for {n} cameras", inp.features.len()));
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
        let (points, obs) = tracks(inp, &cams, &guides, threshold, homographies, cfg, &mut stats);
        x = points;
        prob.obs = obs;
        prob.range_outliers.clear();
        if pass == 0 {
            stats.rms_px_initial = rms(&prob, &q, &x).0;
        }
        stats.iterations += prob.adjust(&mut q, &mut x, &mut stats, pass + 1 == cfg.passes.max(1))?;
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
    })
}

/// RMS reprojection error and each observation's error, pixels.
fn rms(prob: &Problem<'_>, q: &[Vector6<f64>], x: &[Vector3<f64>]) -> (f64, Vec<f64>) {
    let cams: Vec<_> = q.iter().map(|q| camera_of(q, &prob.offset)).collect();
    let errs: Vec<f64> = prob
        .obs
        .iter()
        .map(|o| {
            let (c, r) = &cams[o.cam as usize];
            let alt = prob.inp.cameras[o.cam as usize].altitude_m;
            let far = prob.cfg.max_range_factor * if alt.is_finite() { alt } else { 1.0 };
            // A point that left the range a camera can see counts as lost.
            to_camera(c, r, &x[o.point as usize])
                .filter(|xc| xc.z > 0.5 * prob.cfg.min_range_m && xc.z < far)
                .map_or(f64::INFINITY, |xc| {
                    let p = pixel(&prob.inp.k, &xc);
                    (p[0] - o.uv[0]).hypot(p[1] - o.uv[1])
                })
        })
        .collect();
    let fin: Vec<f64> = errs.iter().copied().filter(|e| e.is_finite()).collect();
    let r = (fin.iter().map(|e| e * e).sum::<f64>() / fin.len().max(1) as f64).sqrt();
    (r, errs)
}

/// Keeps the points with two or more observations, renumbered.
fn compact(x: &[Vector3<f64>], obs: Vec<Obs>) -> (Vec<Vector3<f64>>, Vec<Obs>) {
    let mut count = vec![0u32; x.len()];
    for o in &obs {
        count[o.point as usize] += 1;
    }
    let mut map = vec![u32::MAX; x.len()];
    let mut xs = Vec::new();
    for (p, &c) in count.iter().enumerate() {
        if c >= 2 {
            map[p] = xs.len() as u32;
            xs.push(x[p]);
        }
    }
    let os = obs
        .into_iter()
        .filter(|o| map[o.point as usize] != u32::MAX)
        .map(|o| Obs {
            point: map[o.point as usize],
            ..o
        })
        .collect();
    (xs, os)
}

/// The bottom under a beam is fitted to the tie points within this many times its half-angle (the test's
/// bump: 1.15 leaves the modelled first return 0.03–2 mm long; 2 leaves up to 8 mm).
const FIT_BEAM: f64 = 1.15;

/// For each camera with a sounding, a term for its first return: the nearest bottom inside the
/// echosounder's beam, at the current poses.
///
/// The tie points sample the bottom a few centimetres apart, too sparse for the nearest of them to be the
/// first return over a boulder's slope (the test's bump reads up to 12 mm long). So the bottom around the
/// beam is fitted by a quadric (in the camera frame, from the tie points within [`FIT_BEAM`] × its
/// half-angle: wider, and a quadric no longer follows a boulder's crown), the
/// first return is found on it by casting the beam's rays, and the term holds the tie point nearest that
/// return to its range plus their difference on the fitted bottom — the same camera–point structure as an
/// observation, refreshed each round. Too few points around the beam: the nearest tie point inside it.
fn range_terms(prob: &Problem<'_>, q: &[Vector6<f64>], x: &[Vector3<f64>]) -> Vec<RangeObs> {
    let half = 0.5 * prob.cfg.echosounder_beam_deg.to_radians();
    let cams: Vec<_> = q.iter().map(|q| camera_of(q, &prob.offset)).collect();
    // Per camera: its points (transducer-centred camera frame) around the beam.
    let mut near: HashMap<u32, Vec<(u32, Vector3<f64>)>> = HashMap::new();
    for o in &prob.obs {
        if !prob.inp.cameras[o.cam as usize].altitude_m.is_finite() || prob.range_outliers.contains(&o.cam) {
            continue;
        }
        let (c, r) = &cams[o.cam as usize];
        // The camera looks along {V} z, the beam's axis.
        let u = r.transpose() * (x[o.point as usize] - c) - prob.echo;
        if in_fit_cone(&u, half) {
            near.entry(o.cam).or_default().push((o.point, u));
        }
    }
    let mut v: Vec<RangeObs> = near
        .into_iter()
        .filter_map(|(cam, pts)| {
            let c = &prob.inp.cameras[cam as usize];
            let measured = c.altitude_m - prob.echo.z;
            let (point, dist) = first_return(&pts, half)?;
            let sigma = if c.sigma_altitude_m > 0.0 {
                c.sigma_altitude_m.hypot(prob.cfg.sigma_first_return_m)
            } else {
                prob.cfg.sigma_altitude_m
            };
            Some(RangeObs {
                cam,
                point,
                range: measured + dist,
                sigma,
            })
        })
        .collect();
    v.sort_unstable_by_key(|r| r.cam);
    v
}

/// The range to the first return the adjustment models for an echosounder of full width `beam_deg`
/// over bottom points given in the transducer's frame (the beam along +z), m: the points within the fit's
/// cone ([`FIT_BEAM`] × the half-angle), a quadric through them and the beam's rays against it, as each
/// sounding's term is built. For benches that hold the model against a simulator's true bottom.
pub fn modelled_first_return(points: &[Vector3<f64>], beam_deg: f64) -> Option<f64> {
    let half = 0.5 * beam_deg.to_radians();
    let pts: Vec<(u32, Vector3<f64>)> = (0u32..)
        .zip(points.iter().copied())
        .filter(|(_, u)| in_fit_cone(u, half))
        .collect();
    let (p, dist) = first_return(&pts, half)?;
    Some(points[p as usize].norm() - dist)
}

/// Whether a point (transducer-centred, the beam along +z) lies in the cone the bottom under a beam of
/// half-angle `half` is fitted over ([`FIT_BEAM`] × it).
fn in_fit_cone(u: &Vector3<f64>, half: f64) -> bool {
    u.z > 0.0 && u.z >= (FIT_BEAM * half).min(1.4).cos() * u.norm()
}

/// The first return among points around a beam (transducer-centred, the beam along +z): the point to
/// hold and how much farther it lies than the first return on the bottom fitted to them, m.
fn first_return(pts: &[(u32, Vector3<f64>)], half: f64) -> Option<(u32, f64)> {
    let cos_half = half.cos();
    let inside = pts.iter().filter(|(_, u)| u.z >= cos_half * u.norm());
    let nearest = inside.min_by(|a, b| a.1.norm().total_cmp(&b.1.norm()))?;
    let Some(f) = fit_quadric(pts) else {
        return Some((nearest.0, 0.0));
    };
    // The beam's rays (axis and five rings out to its edge) against z = f(x, y).
    let mut best: Option<Vector3<f64>> = None;
    for ring in 0..=5 {
        let a = half * ring as f64 / 5.0;
        let n = if ring == 0 { 1 } else { 6 * ring };
        for k in 0..n {
            let az = std::f64::consts::TAU * k as f64 / n as f64;
            let d = Vector3::new(a.sin() * az.cos(), a.sin() * az.sin(), a.cos());
            if let Some(l) = f.ray(&d)
                && best.is_none_or(|b| l < b.norm())
            {
                best = Some(d * l);
            }
        }
    }
    let Some(hit) = best else {
        return Some((nearest.0, 0.0));
    };
    // The tie point nearest the return on the fitted bottom holds the term.
    let (p, u) = pts
        .iter()
        .min_by(|a, b| (a.1 - hit).norm().total_cmp(&(b.1 - hit).norm()))?;
    Some((*p, u.norm() - hit.norm()))
}

/// z = c₀ + c₁x + c₂y + c₃x² + c₄xy + c₅y² fitted to points by least squares, once refitted without those
/// off by more than three times the RMS.
struct Quadric([f64; 6]);

fn fit_quadric(pts: &[(u32, Vector3<f64>)]) -> Option<Quadric> {
    const MIN_POINTS: usize = 12;
    let row = |u: &Vector3<f64>| Vector6::new(1.0, u.x, u.y, u.x * u.x, u.x * u.y, u.y * u.y);
    let solve = |use_pt: &dyn Fn(&Vector3<f64>) -> bool| -> Option<Quadric> {
        let (mut a, mut b, mut n) = (Matrix6::zeros(), Vector6::zeros(), 0);
        for (_, u) in pts.iter().filter(|(_, u)| use_pt(u)) {
            let r = row(u);
            a += r * r.transpose();
            b += r * u.z;
            n += 1;
        }
        if n < MIN_POINTS {
            return None;
        }
        let c = a.cholesky()?.solve(&b);
        Some(Quadric([c[0], c[1], c[2], c[3], c[4], c[5]]))
    };
    let q = solve(&|_| true)?;
    let res = |u: &Vector3<f64>| u.z - q.at(u.x, u.y);
    let rms = (pts.iter().map(|(_, u)| res(u).powi(2)).sum::<f64>() / pts.len() as f64).sqrt();
    solve(&|u| res(u).abs() <= 3.0 * rms + 1e-6)
}

impl Quadric {
    fn at(&self, x: f64, y: f64) -> f64 {
        let c = &self.0;
        c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y
    }

    /// Distance along the unit ray d (from the origin) to the surface: the smallest positive root of
    /// λ d_z = f(λ d_x, λ d_y).
    fn ray(&self, d: &Vector3<f64>) -> Option<f64> {
        let c = &self.0;
        let (a2, a1, a0) = (
            c[3] * d.x * d.x + c[4] * d.x * d.y + c[5] * d.y * d.y,
            c[1] * d.x + c[2] * d.y - d.z,
            c[0],
        );
        if a2.abs() < 1e-12 {
            return (a1.abs() > 1e-12).then(|| -a0 / a1).filter(|l| *l > 0.0);
        }
        let disc = a1 * a1 - 4.0 * a2 * a0;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        let (r1, r2) = ((-a1 - s) / (2.0 * a2), (-a1 + s) / (2.0 * a2));
        [r1.min(r2), r1.max(r2)].into_iter().find(|l| *l > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{FeatureSet, Keypoint};

    /// A bottom point's own descriptor (unique per point: matching is exact, the geometry is the test).
    fn descriptor(p: usize) -> [f32; 64] {
        let mut d = [0f32; 64];
        let mut s = p as u64 * 2654435761 + 12345;
        for v in d.iter_mut() {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            *v = (s % 1000) as f32 / 1000.0 - 0.5;
        }
        d
    }

    /// The features a camera sees of the bottom points: their exact undistorted pixels.
    fn view(
        camera: &types::CameraModel,
        k: &Matrix3<f64>,
        (c, r): (Vector3<f64>, Matrix3<f64>),
        world: &[Vector3<f64>],
    ) -> FeatureSet {
        let mut set = FeatureSet::default();
        for (p, w) in world.iter().enumerate() {
            if let Some(xc) = to_camera(&c, &r, w) {
                let uv = pixel(k, &xc);
                if uv[0] > 0.0 && uv[1] > 0.0 && uv[0] < camera.width as f64 && uv[1] < camera.height as f64 {
                    set.keypoints.push(Keypoint {
                        x: uv[0],
                        y: uv[1],
                        scale: 2.0,
                        orientation_rad: 0.0,
                        response: 1.0,
                        laplacian_positive: true,
                    });
                    set.descriptors.push(descriptor(p));
                }
            }
        }
        set
    }

    /// Two cameras 0.14 m apart along the track over a flat bottom, the second started 8 cm off across
    /// the baseline (the demo dive's hovering frames against the lane): its epipolar band misses every
    /// true match, and the pair is lost; with the registration's homography of the pair as a second gate
    /// the true matches are found and verified.
    #[test]
    fn the_registration_homography_finds_a_pair_the_starting_cameras_miss() {
        let camera = types::CameraModel::ictineu_downward();
        let k = crate::register::camera_matrix(&camera);
        let world: Vec<Vector3<f64>> = (-30..=30)
            .flat_map(|a| (-30..=30).map(move |b| Vector3::new(a as f64 * 0.011, b as f64 * 0.013, 10.0)))
            .collect();
        let truth = [[0.0, 0.0, 9.3], [0.14, 0.0, 9.3]];
        let poses: Vec<_> = truth
            .iter()
            .map(|t| {
                let p = CameraPose::from_vehicle(&camera, t[0], t[1], t[2], 0.0, 0.0, 0.0);
                (Vector3::from(p.centre), p.r_wc)
            })
            .collect();
        let sets: Vec<FeatureSet> = poses.iter().map(|&p| view(&camera, &k, p, &world)).collect();
        // The plane's homography A → B from the true correspondences.
        let corr: Vec<crate::homography::Correspondence> = world
            .iter()
            .filter_map(|w| {
                let (a, b) = (
                    to_camera(&poses[0].0, &poses[0].1, w)?,
                    to_camera(&poses[1].0, &poses[1].1, w)?,
                );
                Some(crate::homography::Correspondence {
                    a: pixel(&k, &a),
                    b: pixel(&k, &b),
                })
            })
            .collect();
        let h = crate::homography::dlt(&corr).unwrap();
        let start = |i: usize, east: f64| BundleCamera {
            position: [truth[i][0], truth[i][1] + east, truth[i][2]],
            attitude: [0.0; 3],
            prior_position: [truth[i][0], truth[i][1] + east, truth[i][2]],
            sigma_position: [0.05; 3],
            prior_attitude: [0.0; 3],
            sigma_attitude: [0.01; 3],
            altitude_m: 0.45,
            sigma_altitude_m: 0.01,
            dead_reckoning: [f64::NAN; 2],
        };
        let inp = BundleInput {
            features: sets.iter().collect(),
            k,
            camera: &camera,
            cameras: vec![start(0, 0.0), start(1, 0.08)],
            pairs: vec![(0, 1)],
            homographies: vec![None],
            seed: 3,
        };
        let cfg = BundleConfig::default();
        let cams: Vec<_> = inp
            .cameras
            .iter()
            .map(|c| camera_of(&start_of(c), &Vector3::from(camera.offset_m)))
            .collect();
        let truth_matches = |ms: &[(u32, u32)]| {
            ms.iter()
                .filter(|&&(a, b)| sets[0].descriptors[a as usize] == sets[1].descriptors[b as usize])
                .count()
        };
        let without = match_pair(&inp, &cams, &DepthGuides::default(), (0, 1), None, 4.0, &cfg);
        assert!(
            without.is_empty(),
            "{} matches found without the homography",
            without.len()
        );
        let with = match_pair(&inp, &cams, &DepthGuides::default(), (0, 1), Some(&h), 4.0, &cfg);
        let common = sets[0].len().min(sets[1].len()) / 2;
        assert!(with.len() > common / 2, "{} of ~{common} found", with.len());
        assert_eq!(truth_matches(&with), with.len(), "a false match passed");
        // Off, the gate finds nothing again.
        let off = BundleConfig {
            homography_gate_px: 0.0,
            ..cfg.clone()
        };
        assert!(match_pair(&inp, &cams, &DepthGuides::default(), (0, 1), Some(&h), 4.0, &off).is_empty());
    }

    /// A feature's guided depths are those of the tie points in its cell and the 8 around, widened by the
    /// margin; with none there, it keeps the whole ray.
    #[test]
    fn a_depth_guide_bounds_a_feature_by_the_tie_points_around_it() {
        let mut cells = vec![[f64::INFINITY, f64::NEG_INFINITY]; 12];
        cells[4 + 1] = [0.40, 0.45];
        cells[4 + 2] = [0.30, 0.50];
        let mut g = DepthGuides {
            cell_px: 32.0,
            cols: 4,
            rows: 3,
            cells: vec![cells],
            margin: 0.1,
        };
        let r = g.range(0, 40.0, 40.0).unwrap();
        assert!(
            (r[0] - 0.27).abs() < 1e-12 && (r[1] - 0.55).abs() < 1e-12,
            "{r:?}"
        );
        // The cells around those read them too.
        assert!(g.range(0, 120.0, 80.0).is_some());
        assert!(g.range(0, 5.0, 90.0).is_some());
        assert_eq!(g.range(0, -1.0, 40.0), None);
        // An image the guides do not cover, and guiding off.
        assert_eq!(g.range(1, 40.0, 40.0), None);
        assert_eq!(DepthGuides::default().range(0, 40.0, 40.0), None);
        // Two cells from the tie points: nothing to go by.
        g.cells[0][4 + 2] = [f64::INFINITY, f64::NEG_INFINITY];
        assert_eq!(g.range(0, 110.0, 10.0), None);
    }

    /// The relief scenes' bottom: a 0.25 m bump on a level floor 10 m down.
    fn bump_bottom(n: f64, e: f64) -> f64 {
        10.0 - 0.25 * (-((n - 0.3).powi(2) + e * e) / 0.02).exp()
    }

    /// The relief scenes' vehicle attitudes (roll, pitch, yaw): tilted by up to 0.6°.
    fn bump_attitude(i: usize) -> [f64; 3] {
        [0.01 * (i as f64).sin(), 0.008 * (i as f64).cos(), 0.02]
    }

    /// Sixteen cameras in two lanes 0.3 m apart (the second flown back) over [`bump_bottom`], 0.7 m up,
    /// seeing a 0.02 m lattice of bottom points, each with its own descriptor; and each camera's true
    /// first return: the nearest bottom inside the echosounder's 10° cone at the vehicle's origin, found on
    /// a 2 mm grid of the continuous bottom (finer than the tie points).
    struct BumpScene {
        camera: types::CameraModel,
        k: Matrix3<f64>,
        world: Vec<Vector3<f64>>,
        truth: Vec<[f64; 3]>,
        sets: Vec<FeatureSet>,
        first_returns: Vec<f64>,
    }

    fn bump_scene() -> BumpScene {
        let camera = types::CameraModel::ictineu_downward();
        let k = crate::register::camera_matrix(&camera);
        let mut world = Vec::new();
        for a in -40..=60 {
            for b in -45..=45 {
                let (n, e) = (a as f64 * 0.02 + 0.003 * (b % 3) as f64, b as f64 * 0.02);
                world.push(Vector3::new(n, e, bump_bottom(n, e)));
            }
        }
        let truth: Vec<[f64; 3]> = (0..16)
            .map(|i| {
                let (lane, k) = (i / 8, i % 8);
                let n = if lane == 0 { k } else { 7 - k } as f64 * 0.1;
                [n, lane as f64 * 0.3 - 0.15, 9.3]
            })
            .collect();
        let mut sets = Vec::new();
        for (i, t) in truth.iter().enumerate() {
            let a = bump_attitude(i);
            let cam = CameraPose::from_vehicle(&camera, t[0], t[1], t[2], a[0], a[1], a[2]);
            sets.push(view(&camera, &k, (Vector3::from(cam.centre), cam.r_wc), &world));
        }
        let cos_half = 5f64.to_radians().cos();
        let first_returns = (0..truth.len())
            .map(|i| {
                let (t, a) = (Vector3::from(truth[i]), bump_attitude(i));
                let axis = vehicle_rotation(a[0], a[1], a[2]) * Vector3::z();
                let mut best = f64::INFINITY;
                for gn in -50..=50 {
                    for ge in -50..=50 {
                        let (n, e) = (t.x + gn as f64 * 0.002, t.y + ge as f64 * 0.002);
                        let d = Vector3::new(n, e, bump_bottom(n, e)) - t;
                        if d.dot(&axis) >= cos_half * d.norm() {
                            best = best.min(d.norm());
                        }
                    }
                }
                best
            })
            .collect();
        BumpScene {
            camera,
            k,
            world,
            truth,
            sets,
            first_returns,
        }
    }

    impl BumpScene {
        /// The adjustment's input: cameras started off by up to 2 cm along the track and level, and
        /// `sounding(i)` = (range, σ) of camera i's echosounder.
        fn input(&self, sounding: impl Fn(usize) -> (f64, f64)) -> BundleInput<'_> {
            let truth = &self.truth;
            let cameras = truth
                .iter()
                .enumerate()
                .map(|(i, t)| {
                    let start = [t[0] + 0.02 * ((i % 3) as f64 - 1.0), t[1] + 0.005, t[2]];
                    let (range, sigma) = sounding(i);
                    BundleCamera {
                        position: start,
                        attitude: [0.0, 0.0, 0.02],
                        prior_position: start,
                        sigma_position: [0.05, 0.05, 0.005],
                        prior_attitude: [0.0, 0.0, 0.02],
                        sigma_attitude: [0.03, 0.03, 0.01],
                        // The sounding less the camera's mounting depth below the transducer.
                        altitude_m: range - self.camera.offset_m[2],
                        sigma_altitude_m: sigma,
                        dead_reckoning: [f64::NAN; 2],
                    }
                })
                .collect();
            BundleInput {
                features: self.sets.iter().collect(),
                k: self.k,
                camera: &self.camera,
                cameras,
                pairs: (0..16)
                    .flat_map(|i| (i + 1..16).map(move |j| (i, j)))
                    .filter(|&(i, j)| (truth[i][0] - truth[j][0]).hypot(truth[i][1] - truth[j][1]) < 0.35)
                    .collect(),
                homographies: Vec::new(),
                seed: 1,
            }
        }

        /// The reconstruction's points against the true bottom once the gauge is removed (the priors
        /// started 5 mm east and up to 2 cm along the track of the truth, so the whole reconstruction
        /// may sit off by a translation, the cameras' mean offset): signed height errors, m (negative:
        /// the point lies above the bottom, nearer the cameras).
        fn point_errors(&self, res: &BundleResult) -> Vec<f64> {
            let shift = self
                .truth
                .iter()
                .zip(&res.positions)
                .map(|(t, p)| Vector3::from(*p) - Vector3::from(*t))
                .sum::<Vector3<f64>>()
                / self.truth.len() as f64;
            res.points
                .iter()
                .map(|p| {
                    let q = Vector3::from(p.position) - shift;
                    q.z - bump_bottom(q.x, q.y)
                })
                .collect()
        }
    }

    /// Cameras over a bumpy bottom (a 0.25 m bump seen from 0.45 m) seeing a lattice of points with unique
    /// descriptors, started 2 cm off along the track and level (they are tilted by up to 0.6°): the
    /// adjustment must recover the baselines and put the points on the bottom.
    #[test]
    fn the_adjustment_recovers_cameras_over_relief() {
        let scene = bump_scene();
        let (camera, world, truth) = (&scene.camera, &scene.world, &scene.truth);
        // Exact soundings, each with its own σ, which the adjustment must use: the configured fallback
        // below is too loose to hold the scale.
        let input = scene.input(|i| (scene.first_returns[i], 0.0015));
        let cfg = BundleConfig {
            odometry_sigma_min_m: 0.05,
            // Exact soundings in this test; the tie points sample the bump 2 cm apart, so the first return
            // modelled on them is off by up to 2 mm.
            sigma_first_return_m: 0.0015,
            sigma_altitude_m: 1.0,
            // This scene's cameras tilt by up to 0.6°.
            sigma_tilt_rad: 2f64.to_radians(),
            ..BundleConfig::default()
        };
        // The first return modelled from the true tie points (a quadric over them) is within 2.5 mm of the
        // true one on every camera; the nearest tie point inside the beam is up to 23 mm long.
        for (i, t) in truth.iter().enumerate() {
            let a = bump_attitude(i);
            let cam = CameraPose::from_vehicle(camera, t[0], t[1], t[2], a[0], a[1], a[2]);
            let (c, r) = (Vector3::from(cam.centre), cam.r_wc);
            let echo = camera_to_vehicle().transpose() * (-Vector3::from(camera.offset_m));
            let pts: Vec<Vector3<f64>> = world.iter().map(|w| r.transpose() * (w - c) - echo).collect();
            let modelled = modelled_first_return(&pts, cfg.echosounder_beam_deg).unwrap();
            let err = modelled - scene.first_returns[i];
            assert!(err.abs() < 2.5e-3, "camera {i}: first return off by {err} m");
        }
        let res = bundle_adjust(&input, &cfg).unwrap();
        assert!(res.stats.points > 500, "{:?}", res.stats);
        // Noise-free observations; the priors, 2 cm off on purpose, leave a few hundredths of a pixel.
        assert!(res.stats.rms_px < 0.1, "{:?}", res.stats);
        // The reconstruction's relative geometry: consecutive baselines to a millimetre.
        for i in 1..16 {
            let d = |v: &[[f64; 3]], i: usize| Vector3::from(v[i]) - Vector3::from(v[i - 1]);
            let err = (d(&res.positions, i) - d(truth, i)).norm();
            assert!(err < 1e-3, "baseline {i}: {err} m; {:?}", res.stats);
        }
        // Points on the bump lie on the true bottom.
        let mut errs: Vec<f64> = scene.point_errors(&res).iter().map(|e| e.abs()).collect();
        errs.sort_by(f64::total_cmp);
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        let p99 = errs[errs.len() * 99 / 100];
        assert!(
            rms < 2e-3 && p99 < 3e-3,
            "rms {rms}, p99 {p99}, max {}",
            errs[errs.len() - 1]
        );
    }

    /// The same scene with centimetre soundings, three of which caught something the tie points do not
    /// describe (a boulder top the lights clip white) and read 6 cm short. Held under the Huber loss they
    /// pull the whole bottom towards the cameras, and the scale with it; dropped, they leave the bottom
    /// where the other soundings put it.
    #[test]
    fn soundings_the_tie_points_cannot_explain_are_dropped() {
        let scene = bump_scene();
        let short = [2usize, 7, 11];
        let input = scene.input(|i| {
            let r = scene.first_returns[i];
            (if short.contains(&i) { r - 0.06 } else { r }, 0.01)
        });
        let cfg = BundleConfig {
            odometry_sigma_min_m: 0.05,
            sigma_first_return_m: 0.0015,
            sigma_tilt_rad: 2f64.to_radians(),
            ..BundleConfig::default()
        };
        let bias = |cfg: &BundleConfig| {
            let res = bundle_adjust(&input, cfg).unwrap();
            let e = scene.point_errors(&res);
            (e.iter().sum::<f64>() / e.len() as f64, res.stats)
        };
        let (kept, stats) = bias(&BundleConfig {
            range_outlier_sigma: f64::INFINITY,
            ..cfg.clone()
        });
        assert_eq!(stats.soundings_rejected, 0);
        assert!(
            kept < -3e-3,
            "held, the short soundings lift the bottom {kept} m; {stats:?}"
        );
        let (dropped, stats) = bias(&cfg);
        assert_eq!((stats.soundings, stats.soundings_rejected), (13, 3), "{stats:?}");
        assert!(dropped.abs() < 1e-3, "bottom {dropped} m off; {stats:?}");
    }
}
