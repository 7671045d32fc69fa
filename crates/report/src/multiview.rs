//! Mussels counted in the photographs themselves and placed in 3D by multi-view triangulation.
//!
//! Why not on the mosaic: the mosaic is a plane. A shell on a boulder 0.3 m high, seen by a camera 0.45 m
//! over the sediment, is drawn where its ray meets the sediment's plane, `h·r/(A − h)` away from its
//! true place (`r` its distance from the nadir): centimetres to decimetres, far beyond a shell's length;
//! and the frames over boulders, whose content moves with a parallax no homography explains, are often
//! not linked into the mosaic at all. Each frame is a central projection whatever the relief, so a shell
//! seen in two frames is a point where two rays meet.
//!
//! Method:
//! 1. **Detection per frame** ([`detect_in_frame`]): the shell detector of [`crate::targets`] on the raw
//!    frame, in two bands of range (the sediment, 0.28–0.75 m from the camera; boulder tops, 0.09–0.3
//!    m), so that a shell's size in pixels is within the detector's length range in one of them. A
//!    detection is a ray (through the undistorted centre) with an angular size.
//! 2. **Association** ([`triangulate`]): two detections of frames close in time are the same shell when
//!    their rays pass within [`MultiViewConfig::ray_tolerance_m`] of each other at a range a camera
//!    over the bottom can have, the physical lengths they imply (angular size × range) agree, and their
//!    axes agree once the camera's rotation between the frames is undone. Pairs are joined greedily,
//!    best first, into tracks of one detection per frame at most, every ray of a track within the
//!    tolerance of the track's least-squares point. A pair that is the only candidate of both its
//!    detections in their two frames may disagree more on the length
//!    ([`MultiViewConfig::unique_length_ratio`], the square of the usual ratio; joined after every
//!    pair that agrees): in a colony the lengths tell neighbours apart, alone the rays' meeting is the
//!    evidence, and the detector's length is least sure where a shell is seen once, towards a border.
//! 3. **Placement**: the track's point minimises the squared distances to its rays; tracks whose points
//!    are closer horizontally than half the longer shell are one shell (a shell split into pieces by its
//!    light bands, a track split by a missed detection).
//! 4. **Poses** ([`refine_poses`]): the smoothed navigation is right to decimetres absolutely and to
//!    about 4 mm horizontally (1 cm with depth) between frames a second apart, and its error drifts by
//!    2–5 cm from lane to lane — a shell is 1–3 cm long; it gives no roll or pitch, and the vehicle
//!    pitches by 0.4° RMS (1.6° at most on the demo dive: 3–12 mm at the bottom). The frames' poses
//!    (camera centre, roll and pitch) are refined on the shells' tracks and on ties from the mosaic's
//!    registration ([`registration_ties`]: a grid of pixels of each registered pair mapped by the
//!    pair's homography, consecutive and across lanes), every ray through its tie's point, consecutive
//!    position corrections held to the navigation's relative error and the attitude to its spread about
//!    level: linear least squares with the points eliminated. Then the shells are associated again with
//!    the fine tolerance.
//! 5. **A shell one frame saw** ([`single_view_candidates`]): a detection in no track is placed where its
//!    ray meets the bottom (the median depth of the three triangulated shells its ray passes nearest,
//!    within [`SINGLE_VIEW_BOTTOM_RADIUS_M`], at their own depth; else of the registration's ties), and
//!    kept when it is strong ([`MultiViewConfig::single_view_min_strength`], 0.15: a shell's median
//!    strength is 0.38, the texture's 0.04) and no other frame contradicts it: a frame that sees the
//!    point from within the detection's range, [`MultiViewConfig::single_view_border_px`] (60 px) or more
//!    inside its image, where the detector finds nine shells in ten, and detected nothing within the
//!    shell's half-length of it. A shell near the border of the frames that see it (the detector finds
//!    57–77 % of those 10–60 px from the border) is then counted from the one that found it; texture,
//!    seen once, is contradicted by the frames that see its place well. Not a shell closer than half
//!    a length to one already counted.
//!
//! Scored ([`evaluate_shells`]) with one translation for the whole dive removed, match radius 1.5 cm,
//! on the true shells that two frames saw whole from within the detection's range (the simulator's
//! `truth/target_views.csv`, [`TruthViews`]: inside the image and not behind the relief, every point of
//! the outline). Every shell is matched to every true shell; a match counts when its true shell is in
//! that coverage and is left out otherwise, and a shell matched to none counts against the precision
//! when two frames see it (through their poses, a half-shell inside the image) — a shell that found its
//! true shell is judged by the truth's coverage, which the simulator knows, not by its own drawn from
//! the estimated poses (before, a shell placed a few millimetres off, where that test saw it in one
//! frame only, left its true shell a miss, and a shell found where one frame only saw the truth whole
//! was a false one). On the 270 s demo dive (`inspecsub demo`, `targets-multiview-score.json`; also
//! `crates/report/tests/targets_multiview.rs`), at the mosaic's bundle-adjusted cameras: precision
//! 0.910, recall 0.883 of 206 true shells (0.915 / 0.883 with the simulator's true poses,
//! `TARGETS_MV_TRUTH_POSES=1`); the 200 s dive of `crates/cli/tests/demo_mussels.rs` 0.926 / 0.820 of
//! 122 (0.934 / 0.811 at the true poses). Before the single-view shells, the lone pairs and the
//! scoring's change: 0.923 / 0.820 and 0.935 / 0.713; the scoring alone gives 0.926 / 0.845 and
//! 0.938 / 0.746, the lone pairs then 0.911 / 0.845 and 0.931 / 0.770. What is left is the per-frame
//! detection: of the true shells two frames saw on the 200 s dive, most of the 22 missed are detected
//! in one frame or none: towards the frames' borders (the lights fall off there, the water's veil does
//! not: 90 % of the shells are found 100 px or more from the border, 57–77 % 10–60 px from it), in the
//! shadow a boulder casts from the lights, on the sediment at a boulder's foot seen from over its top
//! (beyond the range the detector reaches), or in clumps of touching shells, split or merged.

use crate::targets::{Detection, Raster, TargetConfig, TargetError, detect};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use types::CameraModel;

/// A 3-vector.
pub type V3 = [f64; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn axpy(p: V3, s: f64, d: V3) -> V3 {
    [p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]]
}

/// Where a frame was taken: the vehicle's position ({W}, north–east–down, m) and attitude (ZYX Euler
/// angles, rad). The navigation gives no roll or pitch (the survey vehicle is passively stable: tenths of
/// a degree, a degree or so when it manoeuvres), so they are zero unless known (the simulator's truth) or
/// estimated ([`refine_poses`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FramePose {
    /// Dive-clock time, s.
    pub time: f64,
    /// Vehicle origin, [north, east, down] m.
    pub position: V3,
    /// Heading, rad.
    pub yaw: f64,
    /// Pitch, rad.
    #[serde(default)]
    pub pitch: f64,
    /// Roll, rad.
    #[serde(default)]
    pub roll: f64,
}

/// Rotation {V} → {W}, R = Rz(yaw) · Ry(pitch) · Rx(roll), row-major.
fn rotation(yaw: f64, pitch: f64, roll: f64) -> [[f64; 3]; 3] {
    let (sy, cy) = yaw.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sr, cr) = roll.sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

fn mul(r: &[[f64; 3]; 3], v: V3) -> V3 {
    [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
}

fn mul_t(r: &[[f64; 3]; 3], v: V3) -> V3 {
    std::array::from_fn(|c| r[0][c] * v[0] + r[1][c] * v[1] + r[2][c] * v[2])
}

impl FramePose {
    /// A level pose (no roll or pitch).
    pub fn level(time: f64, position: V3, yaw: f64) -> Self {
        Self {
            time,
            position,
            yaw,
            pitch: 0.0,
            roll: 0.0,
        }
    }

    fn rot(&self) -> [[f64; 3]; 3] {
        rotation(self.yaw, self.pitch, self.roll)
    }

    /// The camera's centre in {W}.
    pub fn camera_centre(&self, camera: &CameraModel) -> V3 {
        let o = mul(&self.rot(), camera.offset_m);
        [
            self.position[0] + o[0],
            self.position[1] + o[1],
            self.position[2] + o[2],
        ]
    }

    /// Direction in {W} of the ray through the normalised image point (xn, yn): camera x is {V}'s +y
    /// (starboard), camera y is {V}'s −x (aft), camera z is {V}'s +z (down).
    pub fn ray(&self, xn: f64, yn: f64) -> V3 {
        let d = mul(&self.rot(), [-yn, xn, 1.0]);
        let n = norm(d);
        [d[0] / n, d[1] / n, d[2] / n]
    }

    /// The normalised image point of a {W} point, `None` behind the camera.
    pub fn project(&self, camera: &CameraModel, p: V3) -> Option<(f64, f64)> {
        let v = mul_t(&self.rot(), sub(p, self.camera_centre(camera)));
        // {V} → camera.
        (v[2] > 1e-9).then(|| (v[1] / v[2], -v[0] / v[2]))
    }
}

/// A shell detected in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameDetection {
    /// Distorted pixel of the centre, [column, row].
    pub pixel: [f64; 2],
    /// Unit direction of the ray in {W}.
    pub ray: V3,
    /// Angular length of the shell, rad (its length in m over its range).
    pub angular_length: f64,
    /// Axis of the shell in the undistorted image, rad from +column towards +row.
    pub axis_rad: f64,
    /// Length over width.
    pub aspect: f64,
    /// [`Detection::strength`].
    pub strength: f64,
}

/// One frame's detections with its pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Where it was taken.
    pub pose: FramePose,
    /// What it shows.
    pub detections: Vec<FrameDetection>,
}

/// Ranges from the camera (m) of the detection bands: a shell's length in pixels is `L·f/range`.
pub const RANGE_BANDS: [[f64; 2]; 2] = [[0.28, 0.75], [0.09, 0.3]];

/// How far from a single-view detection's ray the bottom's points that place it may lie, m: a few
/// shell lengths, the reach of a colony.
pub const SINGLE_VIEW_BOTTOM_RADIUS_M: f64 = 0.1;

/// Weakest detection ([`Detection::strength`]) a frame keeps. The raw frames' texture (streaks of the
/// rock, grain of the silt) passes the detector's separate contrast, signal-to-clutter and outline tests
/// barely, each on its own margin; a shell passes most of them well. On the demo dive's frames, against the
/// projected truth: the detections 1.5 shell lengths or more from any true shell have a median strength
/// of 0.04, those on a shell 0.38 (9 in 10 above 0.09); 0.06 drops four in five of the former and
/// 2.5 % of the latter.
pub const FRAME_MIN_STRENGTH: f64 = 0.06;

/// Largest signal-to-clutter floor ([`TargetConfig::min_snr`]) of the frames' detection: in the frames
/// the strength floor ([`FRAME_MIN_STRENGTH`]) and a second view weed out the texture, while a shell in a
/// colony, its annulus busy with its neighbours, often measures 3–3.5.
pub const FRAME_MIN_SNR: f64 = 3.0;

/// Runs the detector on a raw grey frame in each band of ranges from the camera (m) and turns the
/// detections into rays; the same shell found in two bands is kept once (the stronger). Detections
/// weaker than [`FRAME_MIN_STRENGTH`] are dropped.
pub fn detect_in_frame(
    gray: &[f32],
    camera: &CameraModel,
    pose: &FramePose,
    cfg: &TargetConfig,
    bands: &[[f64; 2]],
) -> Result<Vec<FrameDetection>, TargetError> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    if gray.len() != w * h {
        return Err(TargetError::Raster(format!(
            "{} samples for the camera's {w} × {h}",
            gray.len()
        )));
    }
    let f = 0.5 * (camera.fx + camera.fy);
    let mut all: Vec<(Detection, f64)> = Vec::new();
    for &band in bands {
        // A nominal ground sampling distance at the band's geometric mean range, and the length range
        // widened so that it holds every shell of the band in pixels.
        let mid = (band[0] * band[1]).sqrt();
        let mpp = mid / f;
        let bcfg = TargetConfig {
            min_diameter_m: cfg.min_diameter_m * mid / band[1],
            max_diameter_m: cfg.max_diameter_m * mid / band[0],
            fit_near_scale: true,
            min_snr: cfg.min_snr.min(FRAME_MIN_SNR),
            clutter_from_bright_side: true,
            ..cfg.clone()
        };
        let r = Raster {
            data: gray,
            width: w,
            height: h,
            valid: None,
            metres_per_pixel: mpp,
        };
        for d in detect(&r, &bcfg)? {
            if d.strength() >= FRAME_MIN_STRENGTH {
                all.push((d, mpp));
            }
        }
    }
    // One per shell: strongest first, a detection whose centre lies inside a kept one's ellipse (or the
    // other way round) is the same shell seen in the other band.
    all.sort_by(|a, b| b.0.strength().total_cmp(&a.0.strength()));
    let mut kept: Vec<(Detection, f64)> = Vec::new();
    for (d, mpp) in all {
        let inside = |a: &Detection, ampp: f64, x: f64, y: f64| {
            let (sn, cs) = a.axis_rad.sin_cos();
            let (dx, dy) = (x - a.col, y - a.row);
            let u = (dx * cs + dy * sn) / (0.5 * a.diameter_m / ampp);
            let v = (-dx * sn + dy * cs) / (0.5 * a.width_m / ampp);
            u * u + v * v <= 1.0
        };
        if kept
            .iter()
            .any(|(k, kmpp)| inside(k, *kmpp, d.col, d.row) || inside(&d, mpp, k.col, k.row))
        {
            continue;
        }
        kept.push((d, mpp));
    }
    Ok(kept
        .iter()
        .map(|(d, mpp)| {
            let (xn, yn) = camera.unproject_normalised(d.col, d.row);
            // The length's two ends, undistorted, give the angular length and the axis.
            let half = 0.5 * d.diameter_m / mpp;
            let (sn, cs) = d.axis_rad.sin_cos();
            let (x0, y0) = camera.unproject_normalised(d.col - half * cs, d.row - half * sn);
            let (x1, y1) = camera.unproject_normalised(d.col + half * cs, d.row + half * sn);
            let r2 = xn * xn + yn * yn;
            FrameDetection {
                pixel: [d.col, d.row],
                ray: pose.ray(xn, yn),
                // A flat shell's normalised length is its length over its depth, and the depth is the
                // range times the cosine of the ray's angle to the optical axis.
                angular_length: (x1 - x0).hypot(y1 - y0) / (1.0 + r2).sqrt(),
                axis_rad: (y1 - y0).atan2(x1 - x0),
                aspect: (d.diameter_m / d.width_m.max(1e-9)).max(1.0),
                strength: d.strength(),
            }
        })
        .collect())
}

/// How detections of several frames are joined into shells.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultiViewConfig {
    /// Largest time between two frames whose detections may be the same shell, s.
    pub max_gap_s: f64,
    /// Largest distance between the rays of one shell (and from each ray to the shell's point) once the
    /// frames' positions are refined on the tracks, m: the detector's centring (a pixel or two, about
    /// a millimetre) and what the refinement leaves.
    pub ray_tolerance_m: f64,
    /// The same on the navigation's positions, before the refinement, m: its relative error over a few
    /// seconds (half a centimetre a second).
    pub coarse_tolerance_m: f64,
    /// Rounds of refinement of the frames' positions and association.
    pub refine_rounds: usize,
    /// Standard deviation of a ray's distance from its shell in the refinement, m.
    pub ray_sigma_m: f64,
    /// The navigation's relative error between frames, m per √s.
    pub nav_step_sigma_m: f64,
    /// The navigation's absolute error, m.
    pub nav_abs_sigma_m: f64,
    /// Smallest miss of a tie's ray from its point that drops the tie, over 3, m.
    pub tie_sigma_floor_m: f64,
    /// Standard deviation of the frames' roll and pitch about level, rad, for their estimation in the
    /// refinement (0: the frames are taken as level).
    pub attitude_sigma_rad: f64,
    /// Range window from the camera along the ray, m.
    pub range_m: [f64; 2],
    /// Largest ratio between the lengths two detections imply for one shell.
    pub max_length_ratio: f64,
    /// Largest difference of the axes of two detections of one shell, rad (only for shells elongated
    /// enough to have an axis).
    pub max_axis_diff_rad: f64,
    /// Shortest and longest physical shell length accepted, m.
    pub length_m: [f64; 2],
    /// Fewest frames that must see a shell of a track (a detection of one frame alone is kept by the
    /// rule of [`Self::single_view_min_strength`]).
    pub min_views: usize,
    /// Largest ratio between the lengths of two detections that are each other's only candidate in
    /// their two frames (rays meeting within the tolerance at a range, length and axis a shell can
    /// have): alone, the meeting of the rays is the evidence, and the detector's length is least sure
    /// where a shell is seen once and alone, towards the frames' borders.
    pub unique_length_ratio: f64,
    /// Weakest detection kept from a single frame, [`Detection::strength`] (infinite: none; see the
    /// module's method, step 5).
    pub single_view_min_strength: f64,
    /// A single-view detection is dropped when another frame sees its point this far or more inside
    /// its image, from within the detection's range, and detected nothing there, px.
    pub single_view_border_px: f64,
}

impl Default for MultiViewConfig {
    fn default() -> Self {
        Self {
            max_gap_s: 3.5,
            ray_tolerance_m: 0.004,
            coarse_tolerance_m: 0.012,
            refine_rounds: 2,
            ray_sigma_m: 0.003,
            nav_step_sigma_m: 0.005,
            nav_abs_sigma_m: 0.1,
            tie_sigma_floor_m: 0.002,
            attitude_sigma_rad: 0.01,
            range_m: [0.07, 0.8],
            max_length_ratio: 1.45,
            max_axis_diff_rad: 0.5,
            length_m: [0.007, 0.036],
            min_views: 2,
            unique_length_ratio: 2.1,
            single_view_min_strength: 0.15,
            single_view_border_px: 60.0,
        }
    }
}

/// A shell placed in 3D.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Shell {
    /// [north, east, down] in {W}, m.
    pub position: V3,
    /// Length, m (median over the views).
    pub length_m: f64,
    /// Frames that saw it.
    pub views: usize,
    /// RMS distance of its rays from the point, m.
    pub residual_m: f64,
    /// Summed strength of its detections.
    pub strength: f64,
}

/// Least-squares meeting point of rays (centre, unit direction): Σ (I − d dᵀ)(P − C) = 0.
fn meet(rays: &[(V3, V3)]) -> Option<V3> {
    let mut a = [[0.0f64; 3]; 3];
    let mut b = [0.0f64; 3];
    for (c, d) in rays {
        for i in 0..3 {
            for j in 0..3 {
                let m = f64::from(u8::from(i == j)) - d[i] * d[j];
                a[i][j] += m;
                b[i] += m * c[j];
            }
        }
    }
    solve3(a, b)
}

fn solve3(a: [[f64; 3]; 3], b: V3) -> Option<V3> {
    let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    if det.abs() < 1e-12 {
        return None;
    }
    let col = |k: usize| -> f64 {
        let mut m = a;
        for (r, row) in m.iter_mut().enumerate() {
            row[k] = b[r];
        }
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    Some([col(0) / det, col(1) / det, col(2) / det])
}

/// Distance of point `p` from the ray (c, d), and its range along it.
fn ray_distance(p: V3, c: V3, d: V3) -> (f64, f64) {
    let v = sub(p, c);
    let s = dot(v, d);
    (norm(axpy(v, -s, d)), s)
}

/// Joins the frames' detections into shells (see the module's method): associates with a tolerance
/// that covers the navigation's relative error, refines the frames' positions on the tracks, and
/// associates again with the fine tolerance.
pub fn triangulate(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> Vec<Shell> {
    triangulate_with_centres(frames, camera, ties, cfg).0
}

/// [`triangulate`], with the frames' refined camera centres.
pub fn triangulate_with_centres(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> (Vec<Shell>, Vec<V3>) {
    let (shells, refined) = triangulate_with_poses(frames, camera, ties, cfg);
    let centres = refined.iter().map(|f| f.pose.camera_centre(camera)).collect();
    (shells, centres)
}

/// [`triangulate`], with the frames at their refined poses (rays turned with them).
pub fn triangulate_with_poses(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> (Vec<Shell>, Vec<Frame>) {
    let (shells, cur, _) = triangulate_all(frames, camera, ties, cfg);
    (shells, cur)
}

/// The single-view candidates of [`triangulate`] (kept or not), for the study of the rule.
pub fn single_views(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> Vec<SingleView> {
    triangulate_all(frames, camera, ties, cfg).2
}

fn triangulate_all(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> (Vec<Shell>, Vec<Frame>, Vec<SingleView>) {
    let mut cur: Vec<Frame> = frames.to_vec();
    let rounds = cfg.refine_rounds;
    for round in 0..=rounds {
        let tol = if round == 0 {
            cfg.coarse_tolerance_m
        } else {
            cfg.ray_tolerance_m
        };
        let centres: Vec<V3> = cur.iter().map(|f| f.pose.camera_centre(camera)).collect();
        let tracks = associate(&cur, &centres, tol, cfg);
        if round == rounds {
            let mut shells = shells_of(&cur, &centres, &tracks, cfg);
            let singles = single_view_candidates(frames, &cur, camera, ties, &tracks, &shells, cfg);
            let mut add: Vec<Shell> = singles
                .iter()
                .filter(|c| c.accepted(cfg))
                .map(|c| c.shell)
                .collect();
            add.sort_by(|a, b| b.strength.total_cmp(&a.strength));
            merge_apart(&mut shells, add);
            return (shells, cur, singles);
        }
        let mut all: Vec<Tie> = ties.to_vec();
        all.extend(
            tracks
                .iter()
                .filter(|t| t.len() >= 2)
                .map(|t| t.iter().map(|&(i, k)| (i, frames[i].detections[k].ray)).collect()),
        );
        cur = refine_poses(frames, camera, &all, cfg);
    }
    (Vec::new(), cur, Vec::new())
}

/// Another frame's view of where a single-view detection was placed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OtherView {
    /// The frame.
    pub frame: usize,
    /// Distance of the point's projection from the image's nearest border, px.
    pub border_px: f64,
    /// Range from the frame's camera, m.
    pub range_m: f64,
    /// Distance from the projection to the frame's nearest detection, px (infinite without one).
    pub nearest_px: f64,
    /// That detection.
    pub nearest: Option<usize>,
    /// Closest approach of the frame's detections' rays to this one's, at ranges in the window, m.
    pub nearest_ray_m: f64,
    /// The shell's half-length at that range, px.
    pub half_length_px: f64,
}

/// A detection that no other frame's joined: placed where its ray meets the bottom near it.
#[derive(Debug, Clone, PartialEq)]
pub struct SingleView {
    /// The frame and the detection.
    pub frame: usize,
    /// Index in the frame's detections.
    pub detection: usize,
    /// The shell it would be (one view).
    pub shell: Shell,
    /// The bottom's points it was placed by.
    pub support: usize,
    /// The other frames that see the point from within the detection's range.
    pub others: Vec<OtherView>,
}

impl SingleView {
    /// Whether it is kept: strong enough, and no other frame sees its point
    /// [`MultiViewConfig::single_view_border_px`] or more inside its image without a detection within
    /// the shell's half-length of it.
    pub fn accepted(&self, cfg: &MultiViewConfig) -> bool {
        self.shell.strength >= cfg.single_view_min_strength
            && self.support > 0
            && self
                .others
                .iter()
                .filter(|o| o.border_px >= cfg.single_view_border_px && o.nearest_px > o.half_length_px)
                .count()
                == 0
    }
}

/// The detections of no track of two frames or more, each placed where its ray meets the bottom (see
/// the module's method, step 5), with the other frames that see that point from within the detection's
/// range. `frames` at the poses `ties` were drawn at, `cur` at the refined ones; `shells` those of the
/// tracks.
pub fn single_view_candidates(
    frames: &[Frame],
    cur: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    tracks: &[Vec<(usize, usize)>],
    shells: &[Shell],
    cfg: &MultiViewConfig,
) -> Vec<SingleView> {
    let centres: Vec<V3> = cur.iter().map(|f| f.pose.camera_centre(camera)).collect();
    // The rotation taking each frame's rays from the ties' poses to the refined ones.
    let turn: Vec<[[f64; 3]; 3]> = frames
        .iter()
        .zip(cur)
        .map(|(a, b)| {
            let (ra, rb) = (a.pose.rot(), b.pose.rot());
            std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| rb[i][k] * ra[j][k]).sum()))
        })
        .collect();
    let in_range = |r: f64| (cfg.range_m[0]..=cfg.range_m[1]).contains(&r);
    let mut bottom: Vec<V3> = shells.iter().map(|s| s.position).collect();
    bottom.extend(ties.iter().filter_map(|t| {
        let rays: Vec<(V3, V3)> = t.iter().map(|&(i, d)| (centres[i], mul(&turn[i], d))).collect();
        let p = meet(&rays)?;
        rays.iter()
            .all(|&(c, d)| {
                let (dist, s) = ray_distance(p, c, d);
                dist <= cfg.ray_tolerance_m && in_range(s)
            })
            .then_some(p)
    }));
    let max_range = RANGE_BANDS.iter().map(|b| b[1]).fold(0.0, f64::max);
    let (w, h) = (camera.width as f64, camera.height as f64);
    let f = 0.5 * (camera.fx + camera.fy);
    let mut out = Vec::new();
    for t in tracks.iter().filter(|t| t.len() == 1) {
        let (i, k) = t[0];
        let d = &cur[i].detections[k];
        let c = centres[i];
        if d.ray[2] <= 1e-6 {
            continue;
        }
        let at = |z: f64| axpy(c, (z - c[2]) / d.ray[2], d.ray);
        // The bottom's points the ray passes near at their own depth (a shell on a boulder's top is
        // where its ray meets the top, one beside it where the ray goes on to the sediment): the
        // triangulated shells, which follow the relief, else the registration's ties (the plane its
        // homographies were fitted on). The median depth of the three nearest.
        let ns = shells.len();
        let near_of = |pts: &[V3]| -> Vec<(f64, f64)> {
            let mut v: Vec<(f64, f64)> = pts
                .iter()
                .filter(|b| b[2] > c[2])
                .map(|b| {
                    let q = at(b[2]);
                    ((b[0] - q[0]).hypot(b[1] - q[1]), b[2])
                })
                .filter(|x| x.0 < SINGLE_VIEW_BOTTOM_RADIUS_M)
                .collect();
            v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
            v
        };
        let mut near = near_of(&bottom[..ns]);
        if near.is_empty() {
            near = near_of(&bottom[ns..]);
        }
        let support = near.len();
        if near.is_empty() {
            continue;
        }
        let mut zs: Vec<f64> = near.iter().take(3).map(|x| x.1).collect();
        zs.sort_by(f64::total_cmp);
        let z = zs[zs.len() / 2];
        let p = at(z);
        let range = norm(sub(p, c));
        let length = d.angular_length * range;
        if !in_range(range) || !(cfg.length_m[0]..=cfg.length_m[1]).contains(&length) {
            continue;
        }
        let others = cur
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .filter_map(|(j, fj)| {
                let r = norm(sub(p, centres[j]));
                if r > max_range {
                    return None;
                }
                let (xn, yn) = fj.pose.project(camera, p)?;
                let (u, v) = camera.project_normalised(xn, yn);
                let border = u.min(v).min(w - 1.0 - u).min(h - 1.0 - v);
                if border < 0.0 {
                    return None;
                }
                let (nearest, nearest_px) = fj
                    .detections
                    .iter()
                    .enumerate()
                    .map(|(k, e)| (Some(k), (e.pixel[0] - u).hypot(e.pixel[1] - v)))
                    .fold((None, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
                let nearest_ray_m = fj
                    .detections
                    .iter()
                    .filter_map(|e| closest(c, d.ray, centres[j], e.ray))
                    .filter(|&(_, s, t)| in_range(s) && in_range(t))
                    .map(|x| x.0)
                    .fold(f64::INFINITY, f64::min);
                Some(OtherView {
                    frame: j,
                    nearest_ray_m,
                    border_px: border,
                    range_m: r,
                    nearest_px,
                    nearest,
                    half_length_px: 0.5 * length * f / r,
                })
            })
            .collect();
        out.push(SingleView {
            frame: i,
            detection: k,
            shell: Shell {
                position: p,
                length_m: length,
                views: 1,
                residual_m: 0.0,
                strength: d.strength,
            },
            support,
            others,
        });
    }
    out
}

/// A point of the bottom seen by several frames, as (frame, unit ray in {W}) observations: a shell's
/// track, or a correspondence of the mosaic's registration.
pub type Tie = Vec<(usize, V3)>;

/// The ties of the mosaic's registration: for every registered pair (consecutive or across lanes) with
/// enough inliers, a grid of pixels of the first frame mapped by the pair's homography into the second,
/// both turned into rays. A homography is exact only for the plane it was fitted on, so a tie over
/// relief is off by its parallax; the refinement weighs ties down by their residuals.
pub fn registration_ties(
    report: &mosaic::output::MosaicReport,
    frames: &[Frame],
    camera: &CameraModel,
    min_inliers: usize,
    across_lanes_only: bool,
) -> Vec<Tie> {
    let Some(reg) = &report.registration else {
        return Vec::new();
    };
    // Placement index → frame index, by time.
    let frame_at = |t: f64| {
        let k = frames.partition_point(|f| f.pose.time < t - 1e-3);
        (k < frames.len() && (frames[k].pose.time - t).abs() < 1e-3).then_some(k)
    };
    let idx: Vec<Option<usize>> = reg.placements.iter().map(|p| frame_at(p.time)).collect();
    let (w, h) = (camera.width as f64, camera.height as f64);
    let mut ties = Vec::new();
    for pr in &reg.pairs {
        if pr.inliers < min_inliers || (across_lanes_only && pr.kind == mosaic::PairKind::Consecutive) {
            continue;
        }
        let (Some(Some(i)), Some(Some(j))) = (idx.get(pr.i), idx.get(pr.j)) else {
            continue;
        };
        let hm = &pr.homography;
        for gy in 0..4 {
            for gx in 0..5 {
                let (u, v) = (w * (0.1 + 0.2 * gx as f64), h * (0.125 + 0.25 * gy as f64));
                let z = hm[6] * u + hm[7] * v + hm[8];
                if z.abs() < 1e-9 {
                    continue;
                }
                let uj = (hm[0] * u + hm[1] * v + hm[2]) / z;
                let vj = (hm[3] * u + hm[4] * v + hm[5]) / z;
                if !(uj > 20.0 && vj > 20.0 && uj < w - 20.0 && vj < h - 20.0) {
                    continue;
                }
                let ray = |f: &Frame, u: f64, v: f64| {
                    f.pose
                        .ray((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy)
                };
                ties.push(vec![(*i, ray(&frames[*i], u, v)), (*j, ray(&frames[*j], uj, vj))]);
            }
        }
    }
    ties
}

fn skew(v: V3) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(0.0, -v[2], v[1], v[2], 0.0, -v[0], -v[1], v[0], 0.0)
}

/// Rotation by the rotation vector `w` (Rodrigues).
fn rotation_vector(w: V3) -> [[f64; 3]; 3] {
    let th = norm(w);
    if th < 1e-15 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let k = [w[0] / th, w[1] / th, w[2] / th];
    let (s, c) = th.sin_cos();
    let kx = skew(k);
    let r = nalgebra::Matrix3::identity() + kx * s + kx * kx * (1.0 - c);
    std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)]))
}

/// A frame's pose corrected by a shift of the vehicle's origin `dc` and a small rotation `dw` (rotation
/// vector in {W}); its detections' rays turned with it.
fn corrected(frame: &Frame, dc: V3, dw: V3) -> Frame {
    let r0 = frame.pose.rot();
    let q = rotation_vector(dw);
    let r: [[f64; 3]; 3] =
        std::array::from_fn(|i| std::array::from_fn(|j| dot(q[i], [r0[0][j], r0[1][j], r0[2][j]])));
    // ZYX Euler angles of R = Rz(ψ) Ry(θ) Rx(φ).
    let pitch = (-r[2][0]).clamp(-1.0, 1.0).asin();
    let roll = r[2][1].atan2(r[2][2]);
    let yaw = r[1][0].atan2(r[0][0]);
    let pose = FramePose {
        time: frame.pose.time,
        position: axpy(frame.pose.position, 1.0, dc),
        yaw,
        pitch,
        roll,
    };
    let detections = frame
        .detections
        .iter()
        .map(|d| FrameDetection {
            ray: mul(&q, d.ray),
            ..*d
        })
        .collect();
    Frame { pose, detections }
}

/// The frames started at the mosaic's bundle-adjusted cameras where `mosaic.json` has them (3D poses
/// with roll and pitch, tied by the features over the boulders too; 0.9 / 0.5 cm RMS off the truth on the
/// demo dive, against the smoothed navigation's 2.9 / 4.4 cm), the navigation's elsewhere.
pub fn with_adjusted_cameras(
    report: &mosaic::output::MosaicReport,
    frames: Vec<Frame>,
    camera: &CameraModel,
) -> Vec<Frame> {
    let Some(reg) = &report.registration else {
        return frames;
    };
    let mut by_time: Vec<(f64, mosaic::PlacedCamera)> = reg
        .placements
        .iter()
        .filter_map(|p| p.camera.map(|c| (p.time, c)))
        .collect();
    by_time.sort_by(|a, b| a.0.total_cmp(&b.0));
    frames
        .into_iter()
        .map(|f| {
            let k = by_time.partition_point(|(t, _)| *t < f.pose.time - 1e-6);
            let Some((_, c)) = by_time.get(k).filter(|(t, _)| (t - f.pose.time).abs() < 1e-6) else {
                return f;
            };
            at_camera(&f, c, camera)
        })
        .collect()
}

/// `frame` moved to the camera `c` (its rays turned with it): the vehicle's pose is the camera's less
/// its mounting ([`mosaic::pose::camera_to_vehicle`], [`CameraModel::offset_m`]).
fn at_camera(frame: &Frame, c: &mosaic::PlacedCamera, camera: &CameraModel) -> Frame {
    let r_wv = nalgebra::Matrix3::from_row_slice(&c.r_wc) * mosaic::pose::camera_to_vehicle().transpose();
    let lever = r_wv * nalgebra::Vector3::from(camera.offset_m);
    let position = sub(c.centre, [lever.x, lever.y, lever.z]);
    // The rotation taking the frame's present attitude to the adjusted one, as a vector in {W}.
    let r0 = frame.pose.rot();
    let m = r_wv * nalgebra::Matrix3::from_fn(|i, j| r0[j][i]);
    let w = nalgebra::Rotation3::from_matrix(&m).scaled_axis();
    corrected(frame, sub(position, frame.pose.position), [w.x, w.y, w.z])
}

/// The frames' poses that best explain the ties (every ray through its tie's point), tied to the
/// navigation: consecutive position corrections differ by the navigation's relative error,
/// [`MultiViewConfig::nav_step_sigma_m`] per √s, each stays within
/// [`MultiViewConfig::nav_abs_sigma_m`] of the navigation, and each frame's roll and pitch (which the
/// navigation does not give: a degree of pitch moves the bottom 0.45 m below by 8 mm) within
/// [`MultiViewConfig::attitude_sigma_rad`] of its pose's. The heading's error (hundredths of a degree:
/// a tenth of a millimetre at the bottom) is not estimated. Linearised about the frames' poses, so the
/// problem is linear: a rotation `ω` moves the ray at range `s` by `ω × (o + s·d)` (`o` the camera's
/// lever arm); each tie's point is eliminated (Schur complement) and the frames' corrections solved at
/// once; ties whose rays miss their point by more than 3σ are dropped and the solve repeated.
/// `ties` hold rays at the frames' given poses.
pub fn refine_poses(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> Vec<Frame> {
    let n = frames.len();
    // Unknowns per frame: the origin's shift (3) and, with attitude, the rotation about north and east.
    let na = if cfg.attitude_sigma_rad > 0.0 { 2 } else { 0 };
    let nu = 3 + na;
    let nav: Vec<V3> = frames.iter().map(|f| f.pose.camera_centre(camera)).collect();
    let lever: Vec<V3> = frames
        .iter()
        .map(|f| mul(&f.pose.rot(), camera.offset_m))
        .collect();
    // Each tie's point from the given poses, for the rays' ranges in the linearisation.
    let jac: Vec<Vec<nalgebra::SMatrix<f64, 3, 5>>> = ties
        .iter()
        .map(|tie| {
            let rays: Vec<(V3, V3)> = tie.iter().map(|&(i, d)| (nav[i], d)).collect();
            let p = meet(&rays);
            tie.iter()
                .map(|&(i, d)| {
                    let s = p.map_or(0.45, |p| ray_distance(p, nav[i], d).1);
                    let arm = axpy(lever[i], s, d);
                    let mut j = nalgebra::SMatrix::<f64, 3, 5>::zeros();
                    j.fixed_view_mut::<3, 3>(0, 0)
                        .copy_from(&nalgebra::Matrix3::identity());
                    // ω × arm = −[arm]× ω, ω = (ωN, ωE, 0).
                    let m = -skew(arm);
                    j.fixed_view_mut::<3, 2>(0, 3)
                        .copy_from(&m.fixed_view::<3, 2>(0, 0));
                    j
                })
                .collect()
        })
        .collect();
    let mut x = nalgebra::DVector::<f64>::zeros(nu * n);
    let mut active: Vec<bool> = vec![true; ties.len()];
    let m_of = |d: V3| -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::from_fn(|r, c| f64::from(u8::from(r == c)) - d[r] * d[c])
    };
    let shift_of = |x: &nalgebra::DVector<f64>, i: usize, j: &nalgebra::SMatrix<f64, 3, 5>| -> V3 {
        let mut u = nalgebra::SVector::<f64, 5>::zeros();
        for k in 0..nu {
            u[k] = x[nu * i + k];
        }
        let v = j * u;
        [v[0], v[1], v[2]]
    };
    for _ in 0..4 {
        let mut h = nalgebra::DMatrix::<f64>::zeros(nu * n, nu * n);
        let mut g = nalgebra::DVector::<f64>::zeros(nu * n);
        let w = 1.0 / cfg.ray_sigma_m.powi(2);
        for ((tie, jt), _) in ties.iter().zip(&jac).zip(&active).filter(|(_, a)| **a) {
            let ms: Vec<nalgebra::Matrix3<f64>> = tie.iter().map(|(_, d)| m_of(*d) * w).collect();
            let a: nalgebra::Matrix3<f64> = ms.iter().sum();
            let Some(ai) = a.try_inverse() else { continue };
            let cs: Vec<nalgebra::Vector3<f64>> = tie
                .iter()
                .map(|(i, _)| nalgebra::Vector3::from(nav[*i]))
                .collect();
            // Q = diag(W M_k) − (W M_k) A⁻¹ (W M_l); normal equations Q (C + J δ) = 0.
            for (k, (ik, _)) in tie.iter().enumerate() {
                let jk = jt[k].columns(0, nu);
                for (l, (il, _)) in tie.iter().enumerate() {
                    let mut q = -(ms[k] * ai * ms[l]);
                    if k == l {
                        q += ms[k];
                    }
                    let jl = jt[l].columns(0, nu);
                    let hb = jk.transpose() * q * jl;
                    let gb = jk.transpose() * (q * cs[l]);
                    for r in 0..nu {
                        for c in 0..nu {
                            h[(nu * ik + r, nu * il + c)] += hb[(r, c)];
                        }
                        g[nu * ik + r] -= gb[r];
                    }
                }
            }
        }
        let w_abs = 1.0 / cfg.nav_abs_sigma_m.powi(2);
        let w_att = if na > 0 {
            1.0 / cfg.attitude_sigma_rad.powi(2)
        } else {
            0.0
        };
        for i in 0..n {
            for r in 0..3 {
                h[(nu * i + r, nu * i + r)] += w_abs;
            }
            for r in 3..nu {
                h[(nu * i + r, nu * i + r)] += w_att;
            }
            if i + 1 < n {
                let dt = (frames[i + 1].pose.time - frames[i].pose.time).abs().max(0.05);
                let w = 1.0 / (cfg.nav_step_sigma_m.powi(2) * dt);
                for r in 0..3 {
                    let (a, b) = (nu * i + r, nu * (i + 1) + r);
                    h[(a, a)] += w;
                    h[(b, b)] += w;
                    h[(a, b)] -= w;
                    h[(b, a)] -= w;
                }
            }
        }
        let Some(ch) = h.cholesky() else { break };
        x = ch.solve(&g);
        // Drop the ties the solution does not explain.
        let mut dropped = 0;
        for ((tie, jt), act) in ties.iter().zip(&jac).zip(active.iter_mut()) {
            if !*act {
                continue;
            }
            // A ray turned by ω is, near its tie's point, the ray moved by J δ.
            let rays: Vec<(V3, V3)> = tie
                .iter()
                .zip(jt)
                .map(|(&(i, d), j)| (axpy(nav[i], 1.0, shift_of(&x, i, j)), d))
                .collect();
            let bad = meet(&rays).is_none_or(|p| {
                rays.iter()
                    .any(|&(c, d)| ray_distance(p, c, d).0 > 3.0 * cfg.ray_sigma_m.max(cfg.tie_sigma_floor_m))
            });
            if bad {
                *act = false;
                dropped += 1;
            }
        }
        if dropped == 0 {
            break;
        }
    }
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let dc = [x[nu * i], x[nu * i + 1], x[nu * i + 2]];
            let dw = if na > 0 {
                [x[nu * i + 3], x[nu * i + 4], 0.0]
            } else {
                [0.0; 3]
            };
            corrected(f, dc, dw)
        })
        .collect()
}

/// Tracks of (frame, detection): pairs of detections of frames close in time whose rays meet within
/// `tol`, at a range and with a length and axis a shell can have, joined greedily, closest first.
fn associate(frames: &[Frame], centres: &[V3], tol: f64, cfg: &MultiViewConfig) -> Vec<Vec<(usize, usize)>> {
    let mut start = Vec::with_capacity(frames.len() + 1);
    let mut n = 0;
    for f in frames {
        start.push(n);
        n += f.detections.len();
    }
    start.push(n);
    let frame_of: Vec<usize> = (0..frames.len())
        .flat_map(|i| std::iter::repeat_n(i, frames[i].detections.len()))
        .collect();
    let det = |g: usize| &frames[frame_of[g]].detections[g - start[frame_of[g]]];
    let axis_ok = |a: &FrameDetection, b: &FrameDetection, dyaw: f64| {
        if a.aspect < 1.4 || b.aspect < 1.4 {
            return true;
        }
        let mut d = (a.axis_rad - b.axis_rad - dyaw).rem_euclid(std::f64::consts::PI);
        if d > std::f64::consts::FRAC_PI_2 {
            d = std::f64::consts::PI - d;
        }
        d <= cfg.max_axis_diff_rad
    };
    let in_range = |r: f64| (cfg.range_m[0]..=cfg.range_m[1]).contains(&r);
    // Candidate pairs (cost, g1, g2).
    let mut pairs: Vec<(f64, usize, usize)> = (0..frames.len())
        .into_par_iter()
        .flat_map_iter(|i| {
            let mut out = Vec::new();
            for j in i + 1..frames.len() {
                if (frames[j].pose.time - frames[i].pose.time).abs() > cfg.max_gap_s {
                    continue;
                }
                let (ci, cj) = (centres[i], centres[j]);
                if (ci[0] - cj[0]).hypot(ci[1] - cj[1]) > 2.0 * cfg.range_m[1] {
                    continue;
                }
                // The camera turns with the yaw; an image axis turns the other way.
                let dyaw = frames[j].pose.yaw - frames[i].pose.yaw;
                // (detection of i, detection of j, ray distance, length ratio) of the pairs whose rays
                // meet at a range, length and axis a shell can have, whatever their lengths' ratio.
                let mut cand: Vec<(usize, usize, f64, f64)> = Vec::new();
                for (a, da) in frames[i].detections.iter().enumerate() {
                    for (b, db) in frames[j].detections.iter().enumerate() {
                        let Some((dist, s, t)) = closest(ci, da.ray, cj, db.ray) else {
                            continue;
                        };
                        if dist > tol || !in_range(s) || !in_range(t) {
                            continue;
                        }
                        let (la, lb) = (da.angular_length * s, db.angular_length * t);
                        let l = (la * lb).sqrt();
                        if !(cfg.length_m[0]..=cfg.length_m[1]).contains(&l) {
                            continue;
                        }
                        if !axis_ok(da, db, -dyaw) {
                            continue;
                        }
                        cand.push((a, b, dist, la.max(lb) / la.min(lb)));
                    }
                }
                let mut n_a = vec![0usize; frames[i].detections.len()];
                let mut n_b = vec![0usize; frames[j].detections.len()];
                for &(a, b, _, _) in &cand {
                    n_a[a] += 1;
                    n_b[b] += 1;
                }
                for &(a, b, dist, ratio) in &cand {
                    // Closer rays first; a length mismatch counts as a fraction of the tolerance. A pair
                    // that is the only one of both its detections may disagree more on the length (see
                    // `MultiViewConfig::unique_length_ratio`); it comes after every pair that agrees.
                    let cost = dist + 0.5 * tol * (ratio - 1.0);
                    if ratio <= cfg.max_length_ratio {
                        out.push((cost, start[i] + a, start[j] + b));
                    } else if ratio <= cfg.unique_length_ratio && n_a[a] == 1 && n_b[b] == 1 {
                        out.push((1.0 + cost, start[i] + a, start[j] + b));
                    }
                }
            }
            out
        })
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut track_of: Vec<usize> = (0..n).collect();
    let mut members: Vec<Vec<usize>> = (0..n).map(|g| vec![g]).collect();
    let rays_of =
        |m: &[usize]| -> Vec<(V3, V3)> { m.iter().map(|&g| (centres[frame_of[g]], det(g).ray)).collect() };
    for &(_, g1, g2) in &pairs {
        let (t1, t2) = (track_of[g1], track_of[g2]);
        if t1 == t2 {
            continue;
        }
        // One detection per frame.
        let frames1: std::collections::HashSet<usize> = members[t1].iter().map(|&g| frame_of[g]).collect();
        if members[t2].iter().any(|&g| frames1.contains(&frame_of[g])) {
            continue;
        }
        let mut all = members[t1].clone();
        all.extend_from_slice(&members[t2]);
        let rays = rays_of(&all);
        let Some(p) = meet(&rays) else { continue };
        let ok = rays.iter().all(|&(c, d)| {
            let (dist, s) = ray_distance(p, c, d);
            dist <= tol && in_range(s)
        });
        if !ok {
            continue;
        }
        let (keep, drop) = if members[t1].len() >= members[t2].len() {
            (t1, t2)
        } else {
            (t2, t1)
        };
        let moved = std::mem::take(&mut members[drop]);
        for &g in &moved {
            track_of[g] = keep;
        }
        members[keep].extend(moved);
    }
    members
        .into_iter()
        .filter(|m| !m.is_empty())
        .map(|m| {
            m.into_iter()
                .map(|g| (frame_of[g], g - start[frame_of[g]]))
                .collect()
        })
        .collect()
}

/// Shells of the tracks seen by enough frames, placed by their rays; tracks whose points are closer
/// horizontally than half the longer one's length are one shell (the pieces of a shell its light bands
/// split, or a track split by a missed detection): two shells lying on the bottom do not cover half of
/// each other, and a track's depth, along the rays, is several times less certain than its place across
/// them (frames 0.1 m apart at 0.45 m), so it is not compared.
fn shells_of(
    frames: &[Frame],
    centres: &[V3],
    tracks: &[Vec<(usize, usize)>],
    cfg: &MultiViewConfig,
) -> Vec<Shell> {
    let mut shells: Vec<Shell> = tracks
        .iter()
        .filter(|m| m.len() >= cfg.min_views.max(2))
        .filter_map(|m| {
            let rays: Vec<(V3, V3)> = m
                .iter()
                .map(|&(i, k)| (centres[i], frames[i].detections[k].ray))
                .collect();
            let p = meet(&rays)?;
            let mut lengths: Vec<f64> = m
                .iter()
                .map(|&(i, k)| {
                    let d = &frames[i].detections[k];
                    d.angular_length * ray_distance(p, centres[i], d.ray).1
                })
                .collect();
            lengths.sort_by(f64::total_cmp);
            let res = (rays
                .iter()
                .map(|&(c, d)| ray_distance(p, c, d).0.powi(2))
                .sum::<f64>()
                / rays.len() as f64)
                .sqrt();
            Some(Shell {
                position: p,
                length_m: lengths[lengths.len() / 2],
                views: m.len(),
                residual_m: res,
                strength: m.iter().map(|&(i, k)| frames[i].detections[k].strength).sum(),
            })
        })
        .collect();
    shells.sort_by(|a, b| b.views.cmp(&a.views).then(b.strength.total_cmp(&a.strength)));
    let mut out: Vec<Shell> = Vec::new();
    merge_apart(&mut out, shells);
    out
}

/// Closest approach of two rays: (distance, range along the first, range along the second).
/// Appends the shells of `add`, in order, that lie no closer horizontally than half the longer shell to
/// one already in `out` (the closer ones are the same shell, seen again).
fn merge_apart(out: &mut Vec<Shell>, add: impl IntoIterator<Item = Shell>) {
    for s in add {
        if out.iter().any(|k| {
            (k.position[0] - s.position[0]).hypot(k.position[1] - s.position[1])
                < 0.5 * k.length_m.max(s.length_m)
        }) {
            continue;
        }
        out.push(s);
    }
}

fn closest(c1: V3, d1: V3, c2: V3, d2: V3) -> Option<(f64, f64, f64)> {
    let w = sub(c1, c2);
    let b = dot(d1, d2);
    let den = 1.0 - b * b;
    if den < 1e-9 {
        return None;
    }
    let (d, e) = (dot(d1, w), dot(d2, w));
    let s = (b * e - d) / den;
    let t = (e - b * d) / den;
    let p1 = axpy(c1, s, d1);
    let p2 = axpy(c2, t, d2);
    Some((norm(sub(p1, p2)), s, t))
}

/// The frames of a dive folder: `camera.toml`, the log's down-camera image events, `nav.csv`
/// (smoothed navigation: `time,x,y,z,yaw`, yaw in degrees), each image detected.
pub fn dive_frames(
    dive: &std::path::Path,
    cfg: &TargetConfig,
    bands: &[[f64; 2]],
    every: usize,
) -> Result<(CameraModel, Vec<Frame>), crate::dive::ReportError> {
    dive_frames_where(dive, cfg, bands, every, &|_| true)
}

/// [`dive_frames`] of the images whose time `keep` accepts.
pub fn dive_frames_where(
    dive: &std::path::Path,
    cfg: &TargetConfig,
    bands: &[[f64; 2]],
    every: usize,
    keep: &(dyn Fn(f64) -> bool + Sync),
) -> Result<(CameraModel, Vec<Frame>), crate::dive::ReportError> {
    use crate::dive::ReportError;
    let err = |path: &std::path::Path, reason: String| ReportError::File {
        path: path.to_path_buf(),
        reason,
    };
    let cam_path = dive.join("camera.toml");
    let text = std::fs::read_to_string(&cam_path).map_err(|e| err(&cam_path, e.to_string()))?;
    let camera: CameraModel = toml::from_str(&text).map_err(|e| err(&cam_path, e.to_string()))?;
    let nav = read_nav(&dive.join("nav.csv"))?;
    let reader = dive_io::DiveReader::open(dive)?;
    let mut events = Vec::new();
    for m in reader.messages_on(&["image"])? {
        if let types::Message::Image(e) = m?
            && (e.camera == "down" || e.camera.is_empty())
        {
            events.push(e);
        }
    }
    events.sort_by(|a, b| a.time.total_cmp(&b.time));
    let events: Vec<_> = events
        .into_iter()
        .filter(|e| keep(e.time))
        .step_by(every.max(1))
        .collect();
    let frames: Vec<Result<Option<Frame>, ReportError>> = events
        .par_iter()
        .map(|e| {
            let Some(pose) = nav.at(e.time) else {
                return Ok(None);
            };
            let path = dive.join(&e.file);
            let img = image::open(&path)
                .map_err(|x| err(&path, x.to_string()))?
                .into_luma8();
            if (img.width(), img.height()) != (camera.width, camera.height) {
                return Err(err(
                    &path,
                    format!(
                        "{} × {} but camera.toml says {} × {}",
                        img.width(),
                        img.height(),
                        camera.width,
                        camera.height
                    ),
                ));
            }
            let gray: Vec<f32> = img.as_raw().iter().map(|&v| f32::from(v)).collect();
            let detections =
                detect_in_frame(&gray, &camera, &pose, cfg, bands).map_err(|x| err(&path, x.to_string()))?;
            Ok(Some(Frame { pose, detections }))
        })
        .collect();
    let mut out = Vec::new();
    for f in frames {
        if let Some(f) = f? {
            out.push(f);
        }
    }
    Ok((camera, out))
}

/// A pose track (the smoothed navigation, or the simulator's truth), interpolated linearly (angles on
/// the circle).
pub struct NavTrack {
    /// time, north, east, down, yaw, pitch, roll.
    rows: Vec<[f64; 7]>,
}

impl NavTrack {
    /// The pose at `t`, `None` outside the track.
    pub fn at(&self, t: f64) -> Option<FramePose> {
        let r = &self.rows;
        if r.is_empty() || t < r[0][0] || t > r[r.len() - 1][0] {
            return None;
        }
        let k = r.partition_point(|x| x[0] <= t).clamp(1, r.len() - 1);
        let (a, b) = (r[k - 1], r[k]);
        let f = if b[0] > a[0] {
            (t - a[0]) / (b[0] - a[0])
        } else {
            0.0
        };
        let lerp = |i: usize| a[i] + f * (b[i] - a[i]);
        let angle = |i: usize| {
            let d =
                (b[i] - a[i] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            a[i] + f * d
        };
        Some(FramePose {
            time: t,
            position: [lerp(1), lerp(2), lerp(3)],
            yaw: angle(4),
            pitch: angle(5),
            roll: angle(6),
        })
    }
}

/// The named numeric columns of a CSV file, row by row; the error names the file, the line and the column.
fn read_columns<const N: usize>(
    path: &std::path::Path,
    names: [&str; N],
) -> Result<Vec<[f64; N]>, crate::dive::ReportError> {
    let err = |reason: String| crate::dive::ReportError::File {
        path: path.to_path_buf(),
        reason,
    };
    let mut rdr = csv::Reader::from_path(path).map_err(|e| err(e.to_string()))?;
    let headers = rdr.headers().map_err(|e| err(e.to_string()))?.clone();
    let cols: Vec<usize> = names
        .iter()
        .map(|n| {
            headers
                .iter()
                .position(|h| h == *n)
                .ok_or_else(|| err(format!("no `{n}` column")))
        })
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();
    for (line, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| err(e.to_string()))?;
        let mut row = [0.0; N];
        for (k, &c) in cols.iter().enumerate() {
            row[k] = rec
                .get(c)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(format!(
                        "line {}: column `{}` is not a number",
                        line + 2,
                        &headers[c]
                    ))
                })?;
        }
        rows.push(row);
    }
    Ok(rows)
}

/// Reads `nav.csv` (`time,x,y,z,yaw`, yaw in degrees); level poses.
pub fn read_nav(path: &std::path::Path) -> Result<NavTrack, crate::dive::ReportError> {
    let rows = read_columns(path, ["time", "x", "y", "z", "yaw"])?;
    let mut rows: Vec<[f64; 7]> = rows
        .iter()
        .map(|r| [r[0], r[1], r[2], r[3], r[4].to_radians(), 0.0, 0.0])
        .collect();
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(NavTrack { rows })
}

/// Reads the simulator's `truth/trajectory.csv` (`time,x,y,z,roll,pitch,yaw`, radians); `None` without
/// truth.
pub fn read_truth_track(dive: &std::path::Path) -> Result<Option<NavTrack>, crate::dive::ReportError> {
    let path = dive.join("truth").join("trajectory.csv");
    if !path.exists() {
        return Ok(None);
    }
    let rows = read_columns(&path, ["time", "x", "y", "z", "yaw", "pitch", "roll"])?;
    let mut rows: Vec<[f64; 7]> = rows;
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(Some(NavTrack { rows }))
}

/// Reads `truth/targets.csv` with depth (`x,y,z`, {W}); `None` without truth.
pub fn read_truth_3d(dive: &std::path::Path) -> Result<Option<Vec<V3>>, crate::dive::ReportError> {
    let path = dive.join("truth").join("targets.csv");
    if !path.exists() {
        return Ok(None);
    }
    read_columns(&path, ["x", "y", "z"]).map(Some)
}

/// The simulator's record of which pictures saw each true shell whole (`truth/target_views.csv`, see
/// `sim::target_views`): inside the image and not hidden behind the relief, every point of its outline.
/// A camera over a boulder's top does not see the sediment at the boulder's foot on its far side, though
/// the shells there are inside its field of view.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TruthViews {
    /// Per row of `truth/targets.csv`: (picture time s, range m) of the pictures that saw it whole.
    pub whole: Vec<Vec<(f64, f64)>>,
}

impl TruthViews {
    /// How many of `frames` (matched by time, to a millisecond) saw true shell `target` whole from no
    /// farther than `max_range_m`.
    pub fn count(&self, target: usize, frames: &[Frame], max_range_m: f64) -> usize {
        self.whole.get(target).map_or(0, |views| {
            views
                .iter()
                .filter(|(t, r)| *r <= max_range_m && frames.iter().any(|f| (f.pose.time - t).abs() < 1e-3))
                .count()
        })
    }
}

/// Reads `truth/target_views.csv` (`time,target,range_m,visible_fraction`; other columns ignored) for
/// `targets` true shells; `None` when the dive has none (a dive simulated before it was written, or no
/// truth). A row naming a shell outside `truth/targets.csv` is an error naming its line.
pub fn read_truth_views(
    dive: &std::path::Path,
    targets: usize,
) -> Result<Option<TruthViews>, crate::dive::ReportError> {
    let path = dive.join("truth").join("target_views.csv");
    if !path.exists() {
        return Ok(None);
    }
    let rows = read_columns(&path, ["time", "target", "range_m", "visible_fraction"])?;
    let mut whole = vec![Vec::new(); targets];
    for (line, r) in rows.iter().enumerate() {
        let k = r[1] as usize;
        if r[1] < 0.0 || r[1].fract() != 0.0 || k >= targets {
            return Err(crate::dive::ReportError::File {
                path,
                reason: format!(
                    "line {}: target {} is not a row of truth/targets.csv ({targets} shells)",
                    line + 2,
                    r[1]
                ),
            });
        }
        if r[3] >= 1.0 {
            whole[k].push((r[0], r[2]));
        }
    }
    Ok(Some(TruthViews { whole }))
}

/// How many frames see the {W} point `p` whole (inside the image by `margin_px` at least) from no
/// farther than `max_range_m`.
pub fn views_of(frames: &[Frame], camera: &CameraModel, p: V3, margin_px: f64, max_range_m: f64) -> usize {
    frames
        .iter()
        .filter(|f| {
            norm(sub(p, f.pose.camera_centre(camera))) <= max_range_m
                && f.pose.project(camera, p).is_some_and(|(xn, yn)| {
                    let (u, v) = camera.project_normalised(xn, yn);
                    u >= margin_px
                        && v >= margin_px
                        && u <= camera.width as f64 - 1.0 - margin_px
                        && v <= camera.height as f64 - 1.0 - margin_px
                })
        })
        .count()
}

/// Shells against truth: one translation for the whole dive (the navigation's absolute error), found
/// by [`crate::targets::consensus_offset`] on the strongest shells; the true shells counted are those
/// that at least `min_views` frames saw whole from within `max_range_m` (by the simulator's
/// [`TruthViews`] when the dive has them, which know what the relief hides; else through the frames'
/// poses after the translation, as if nothing hid anything): the
/// water's visibility (40–80 cm at Mequinenza) is why the survey flies 0.45 m over the bottom, and a
/// shell farther away than the detection's range bands ([`RANGE_BANDS`]) is a few pixels of veil. The
/// shells scored are those in the same coverage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiViewEvaluation {
    /// Precision and recall.
    pub score: crate::targets::Score,
    /// Added to the shells to bring them onto truth, [north, east] m.
    pub offset_m: [f64; 2],
    /// True shells seen by enough frames.
    pub truth_in_coverage: usize,
    /// RMS horizontal error of the matched shells, m.
    pub matched_rms_m: Option<f64>,
}

/// Scores `shells` against `truth` (see [`MultiViewEvaluation`]).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_shells(
    shells: &[Shell],
    truth: &[V3],
    frames: &[Frame],
    camera: &CameraModel,
    match_radius_m: f64,
    search_radius_m: f64,
    min_views: usize,
    max_range_m: f64,
    truth_views: Option<&TruthViews>,
) -> MultiViewEvaluation {
    let mut order: Vec<usize> = (0..shells.len()).collect();
    order.sort_by(|&a, &b| shells[b].strength.total_cmp(&shells[a].strength).then(a.cmp(&b)));
    let strongest: Vec<[f64; 2]> = order
        .iter()
        .take(200)
        .map(|&i| [shells[i].position[0], shells[i].position[1]])
        .collect();
    let t2: Vec<[f64; 2]> = truth.iter().map(|t| [t[0], t[1]]).collect();
    let o = crate::targets::consensus_offset(&strongest, &t2, search_radius_m, match_radius_m)
        .filter(|&(_, n)| n >= 3)
        .map_or([0.0, 0.0], |(o, _)| o);
    let f = 0.5 * (camera.fx + camera.fy);
    // Which true shells are in the coverage, and which shells.
    let truth_in: Vec<bool> = truth
        .iter()
        .enumerate()
        .map(|(k, t)| match truth_views {
            Some(tv) => tv.count(k, frames, max_range_m) >= min_views,
            None => {
                let p = [t[0] - o[0], t[1] - o[1], t[2]];
                // The shell's half-length (the longest) at its range, about 0.45 m.
                views_of(frames, camera, p, 0.015 * f / 0.45, max_range_m) >= min_views
            }
        })
        .collect();
    let shell_in: Vec<bool> = shells
        .iter()
        .map(|s| views_of(frames, camera, s.position, 0.015 * f / 0.45, max_range_m) >= min_views)
        .collect();
    // Every shell is matched to every true shell (one to one); then a match counts when its true shell
    // is in the coverage, and is left out otherwise (a shell found where the truth says two frames did
    // not see it whole, not a false one); a shell matched to no true shell counts against the precision
    // when it is in the coverage itself (as the mosaic's count scores only its detections inside the
    // mosaic's coverage: a shell at the edge of the frames, seen whole by one frame and in part by
    // another, is neither counted against the truth nor for it). A shell's own coverage is drawn through
    // the frames' estimated poses from its estimated place, the truth's from what the simulator knows;
    // so a shell that found its true shell is judged by the latter.
    let aligned: Vec<[f64; 2]> = shells
        .iter()
        .map(|s| [s.position[0] + o[0], s.position[1] + o[1]])
        .collect();
    let t2: Vec<[f64; 2]> = truth.iter().map(|t| [t[0], t[1]]).collect();
    let pairs: Vec<(usize, usize, f64)> = crate::targets::match_pairs(&aligned, &t2, match_radius_m);
    let mut matched = vec![false; shells.len()];
    for p in &pairs {
        matched[p.0] = true;
    }
    let counted: Vec<&(usize, usize, f64)> = pairs.iter().filter(|p| truth_in[p.1]).collect();
    let tp = counted.len();
    let fp = (0..shells.len()).filter(|&k| shell_in[k] && !matched[k]).count();
    let n_in = truth_in.iter().filter(|x| **x).count();
    let ratio = |a: usize, b: usize| {
        if a + b == 0 {
            1.0
        } else {
            a as f64 / (a + b) as f64
        }
    };
    let rms = (!counted.is_empty())
        .then(|| (counted.iter().map(|p| p.2 * p.2).sum::<f64>() / counted.len() as f64).sqrt());
    MultiViewEvaluation {
        score: crate::targets::Score {
            true_positives: tp,
            false_positives: fp,
            false_negatives: n_in - tp,
            precision: ratio(tp, fp),
            recall: ratio(tp, n_in - tp),
        },
        offset_m: o,
        truth_in_coverage: n_in,
        matched_rms_m: rms,
    }
}

/// What the multiview count of a dive found, and its score against truth when the dive has it.
#[derive(Debug, Clone)]
pub struct MultiViewOutcome {
    /// The shells, {W}.
    pub shells: Vec<Shell>,
    /// Frames detected.
    pub frames: usize,
    /// Registration ties used.
    pub ties: usize,
    /// Against `truth/targets.csv`.
    pub evaluation: Option<MultiViewEvaluation>,
}

/// The figures of `targets-multiview-score.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiViewScore {
    /// Shells found.
    pub found: usize,
    /// Frames detected.
    pub frames: usize,
    /// Against truth.
    pub evaluation: Option<MultiViewEvaluation>,
}

/// Smallest inliers of a registered pair whose homography ties its frames (the mosaic keeps pairs from
/// 10; direct alignment refines them all).
pub const TIE_MIN_INLIERS: usize = 15;

/// The multiview count of a dive folder (images, `camera.toml`, `nav.csv`, `mosaic.json` for the
/// registration's ties): detects shells in every frame, triangulates them, writes `targets-multiview.csv` (`x,y,z,length_m,views,
/// residual_m,strength`, {W}) and, when the dive has truth, scores them (match radius: the largest
/// shell's radius, 1.5 cm) into `targets-multiview-score.json`.
pub fn run_dive(
    dive: &std::path::Path,
    cfg: &TargetConfig,
    mv: &MultiViewConfig,
) -> Result<MultiViewOutcome, crate::dive::ReportError> {
    let err = |path: &std::path::Path, reason: String| crate::dive::ReportError::File {
        path: path.to_path_buf(),
        reason,
    };
    let mpath = dive.join("mosaic.json");
    let text = std::fs::read_to_string(&mpath).map_err(|e| err(&mpath, e.to_string()))?;
    let report: mosaic::output::MosaicReport =
        serde_json::from_str(&text).map_err(|e| err(&mpath, e.to_string()))?;
    let max_range = RANGE_BANDS.iter().map(|b| b[1]).fold(0.0, f64::max);
    let (camera, frames) = dive_frames(dive, cfg, &RANGE_BANDS, 1)?;
    let frames = with_adjusted_cameras(&report, frames, &camera);
    let ties = registration_ties(&report, &frames, &camera, TIE_MIN_INLIERS, false);
    let shells = triangulate(&frames, &camera, &ties, mv);
    let out = dive.join("targets-multiview.csv");
    let mut csv = String::from("x,y,z,length_m,views,residual_m,strength\n");
    for k in &shells {
        csv.push_str(&format!(
            "{:.4},{:.4},{:.4},{:.4},{},{:.4},{:.3}\n",
            k.position[0], k.position[1], k.position[2], k.length_m, k.views, k.residual_m, k.strength
        ));
    }
    std::fs::write(&out, csv).map_err(|e| err(&out, e.to_string()))?;
    let evaluation = match read_truth_3d(dive)? {
        Some(truth) => {
            let views = read_truth_views(dive, truth.len())?;
            Some(evaluate_shells(
                &shells,
                &truth,
                &frames,
                &camera,
                0.5 * cfg.max_diameter_m,
                crate::dive::offset_search_radius(dive),
                mv.min_views.max(2),
                max_range,
                views.as_ref(),
            ))
        }
        None => None,
    };
    let score = MultiViewScore {
        found: shells.len(),
        frames: frames.len(),
        evaluation: evaluation.clone(),
    };
    let spath = dive.join("targets-multiview-score.json");
    let text = serde_json::to_string_pretty(&score).map_err(|e| err(&spath, e.to_string()))?;
    std::fs::write(&spath, text).map_err(|e| err(&spath, e.to_string()))?;
    Ok(MultiViewOutcome {
        shells,
        frames: frames.len(),
        ties: ties.len(),
        evaluation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_moved_to_an_adjusted_camera_takes_its_pose_and_turns_its_rays() {
        let cam = CameraModel::ictineu_downward();
        let nav = FramePose::level(3.0, [1.0, 2.0, 20.0], 0.7);
        let truth = FramePose {
            time: 3.0,
            position: [1.02, 1.99, 20.01],
            yaw: 0.71,
            pitch: 0.015,
            roll: -0.01,
        };
        // A shell seen by the true camera; its ray as the detector drew it at the navigation's pose.
        let p = [1.1, 2.05, 20.6];
        let (xn, yn) = truth.project(&cam, p).unwrap();
        let frame = Frame {
            pose: nav,
            detections: vec![FrameDetection {
                pixel: [0.0, 0.0],
                ray: nav.ray(xn, yn),
                angular_length: 0.03,
                axis_rad: 0.0,
                aspect: 1.0,
                strength: 1.0,
            }],
        };
        let c = mosaic::pose::CameraPose::from_vehicle(
            &cam,
            truth.position[0],
            truth.position[1],
            truth.position[2],
            truth.roll,
            truth.pitch,
            truth.yaw,
        );
        let placed = mosaic::PlacedCamera {
            centre: c.centre,
            r_wc: std::array::from_fn(|k| c.r_wc[(k / 3, k % 3)]),
        };
        let moved = at_camera(&frame, &placed, &cam);
        let q = moved.pose;
        assert!(norm(sub(q.position, truth.position)) < 1e-9, "{q:?}");
        for (a, b) in [(q.yaw, truth.yaw), (q.pitch, truth.pitch), (q.roll, truth.roll)] {
            assert!((a - b).abs() < 1e-9, "{q:?}");
        }
        // The turned ray passes through the shell from the true camera centre.
        let (d, s) = ray_distance(p, q.camera_centre(&cam), moved.detections[0].ray);
        assert!(d < 1e-9 && s > 0.0, "{d} {s}");
    }

    #[test]
    fn rays_and_projection_agree() {
        let cam = CameraModel::ictineu_downward();
        let pose = FramePose {
            time: 0.0,
            position: [1.0, 2.0, 20.0],
            yaw: 0.7,
            pitch: 0.02,
            roll: -0.03,
        };
        let p = [1.1, 2.05, 20.6];
        let (xn, yn) = pose.project(&cam, p).unwrap();
        let c = pose.camera_centre(&cam);
        let (d, s) = ray_distance(p, c, pose.ray(xn, yn));
        assert!(d < 1e-12 && s > 0.0, "{d} {s}");
    }

    #[test]
    fn two_views_of_points_at_several_heights_meet_at_them() {
        let cam = CameraModel::ictineu_downward();
        let poses = [0.0, 0.15, 0.3].map(|n| FramePose::level(n * 5.0, [n, 0.0, 24.3], 0.05));
        // Shells on the sediment and on a boulder top, 0.2 m below the camera.
        let truth = [[0.1, 0.02, 25.0], [0.16, -0.05, 24.75], [0.2, 0.04, 24.75]];
        let frames: Vec<Frame> = poses
            .iter()
            .map(|pose| Frame {
                pose: *pose,
                detections: truth
                    .iter()
                    .filter_map(|&p| {
                        let (xn, yn) = pose.project(&cam, p)?;
                        let range = norm(sub(p, pose.camera_centre(&cam)));
                        Some(FrameDetection {
                            pixel: [0.0, 0.0],
                            ray: pose.ray(xn, yn),
                            angular_length: 0.02 / range,
                            axis_rad: 0.0,
                            aspect: 1.0,
                            strength: 1.0,
                        })
                    })
                    .collect(),
            })
            .collect();
        let cfg = MultiViewConfig {
            attitude_sigma_rad: std::env::var("ATT").map_or(0.01, |v| v.parse().unwrap()),
            ..Default::default()
        };
        let shells = triangulate(&frames, &cam, &[], &cfg);
        assert_eq!(shells.len(), truth.len(), "{shells:?}");
        for t in truth {
            assert!(
                shells
                    .iter()
                    .any(|s| norm(sub(s.position, t)) < 1e-6 && s.views == 3),
                "{t:?}: {shells:?}"
            );
        }
    }

    #[test]
    fn ties_across_lanes_take_out_the_navigations_drift_between_them() {
        // Two lanes 0.3 m apart flown north then south; the navigation is right on the first and 3 cm
        // north, 2 cm east off on the second. Points of the bottom (flat, 0.45 m below the cameras) seen
        // by frames of both lanes tie them.
        let cam = CameraModel::ictineu_downward();
        let mut frames = Vec::new();
        let mut truth_centres = Vec::new();
        for k in 0..12 {
            let (lane, n) = if k < 6 {
                (0.0, k as f64 * 0.15)
            } else {
                (0.3, (11 - k) as f64 * 0.15)
            };
            // The turn between the lanes takes half a minute, over which the navigation drifts.
            let true_pose = FramePose::level(
                if k < 6 { k as f64 } else { k as f64 + 30.0 },
                [n, lane, 24.3],
                0.0,
            );
            truth_centres.push(true_pose.camera_centre(&cam));
            let off = if k < 6 { [0.0, 0.0] } else { [0.03, 0.02] };
            let nav_pose = FramePose {
                position: [n + off[0], lane + off[1], 24.3],
                ..true_pose
            };
            frames.push((
                true_pose,
                Frame {
                    pose: nav_pose,
                    detections: vec![],
                },
            ));
        }
        let mut ties = Vec::new();
        for gn in 0..16 {
            for ge in 0..8 {
                let p = [-0.1 + gn as f64 * 0.06, -0.1 + ge as f64 * 0.07, 25.0];
                let tie: Tie = frames
                    .iter()
                    .enumerate()
                    .filter_map(|(i, (t, _))| {
                        let (xn, yn) = t.project(&cam, p)?;
                        let (u, v) = cam.project_normalised(xn, yn);
                        (u > 0.0 && v > 0.0 && u < 767.0 && v < 575.0).then(|| (i, t.ray(xn, yn)))
                    })
                    .collect();
                if tie.len() >= 2 {
                    ties.push(tie);
                }
            }
        }
        let frames: Vec<Frame> = frames.into_iter().map(|(_, f)| f).collect();
        let nav: Vec<V3> = frames.iter().map(|f| f.pose.camera_centre(&cam)).collect();
        let refined: Vec<V3> = refine_poses(&frames, &cam, &ties, &MultiViewConfig::default())
            .iter()
            .map(|f| f.pose.camera_centre(&cam))
            .collect();
        // The lanes agree again: the same offset for every frame (the absolute one stays free, pulled
        // to the navigation's mean).
        let err: Vec<V3> = refined
            .iter()
            .zip(&truth_centres)
            .map(|(r, t)| sub(*r, *t))
            .collect();
        let before = nav.iter().zip(&truth_centres).map(|(r, t)| sub(*r, *t));
        let spread = |e: &mut dyn Iterator<Item = V3>| {
            let v: Vec<V3> = e.collect();
            let m: V3 = std::array::from_fn(|c| v.iter().map(|x| x[c]).sum::<f64>() / v.len() as f64);
            v.iter().map(|x| norm(sub(*x, m))).fold(0.0, f64::max)
        };
        let (s0, s1) = (spread(&mut before.into_iter()), spread(&mut err.iter().copied()));
        assert!(
            s0 > 0.015 && s1 < 0.002,
            "spread before {s0}, after {s1}: {err:?}"
        );
    }

    #[test]
    fn the_frames_pitch_and_roll_are_estimated_from_the_ties() {
        // One lane flown north, level navigation but a vehicle that pitches and rolls by up to a degree
        // (the simulator's survey: 0.4° RMS, 1.6° at most); the navigation's positions are right. Points
        // of a bottom with relief (sediment 0.45 m and boulder tops 0.25 m below the cameras) tie them.
        let cam = CameraModel::ictineu_downward();
        let mut frames = Vec::new();
        let mut truth = Vec::new();
        for k in 0..10 {
            let t = k as f64;
            let pitch = 0.015 * (1.3 * t).sin();
            let roll = 0.008 * (0.7 * t + 1.0).cos();
            let true_pose = FramePose {
                pitch,
                roll,
                ..FramePose::level(t, [0.12 * t, 0.0, 24.3], 0.02)
            };
            truth.push(true_pose);
            frames.push(Frame {
                pose: FramePose::level(t, true_pose.position, true_pose.yaw),
                detections: vec![],
            });
        }
        let mut points = Vec::new();
        for gn in 0..24 {
            for ge in 0..7 {
                let depth = if (gn + ge) % 3 == 0 { 24.8 } else { 25.0 };
                points.push([-0.15 + gn as f64 * 0.06, -0.2 + ge as f64 * 0.065, depth + 0.25]);
            }
        }
        let mut ties = Vec::new();
        for &p in &points {
            let tie: Tie = truth
                .iter()
                .enumerate()
                .filter_map(|(i, t)| {
                    let (xn, yn) = t.project(&cam, p)?;
                    let (u, v) = cam.project_normalised(xn, yn);
                    if !(u > 0.0 && v > 0.0 && u < 767.0 && v < 575.0) {
                        return None;
                    }
                    // The ray as the level navigation sees the same pixel.
                    Some((i, frames[i].pose.ray(xn, yn)))
                })
                .collect();
            if tie.len() >= 2 {
                ties.push(tie);
            }
        }
        // Where each frame's optical axis meets the sediment, against the truth.
        // Where rays through a few pixels meet the sediment and a boulder top, against the truth.
        let foot_err = |poses: &[FramePose]| -> f64 {
            let mut e = Vec::new();
            for (p, t) in poses.iter().zip(&truth) {
                for depth in [25.05, 25.25] {
                    for (xn, yn) in [(0.0, 0.0), (0.3, -0.2), (-0.3, 0.2)] {
                        let foot = |q: &FramePose| {
                            let (c, d) = (q.camera_centre(&cam), q.ray(xn, yn));
                            axpy(c, (depth - c[2]) / d[2], d)
                        };
                        e.push(norm(sub(foot(p), foot(t))));
                    }
                }
            }
            (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt()
        };
        let nav: Vec<FramePose> = frames.iter().map(|f| f.pose).collect();
        let level_cfg = MultiViewConfig {
            attitude_sigma_rad: 0.0,
            ..MultiViewConfig::default()
        };
        let refined = |cfg: &MultiViewConfig| -> Vec<FramePose> {
            refine_poses(&frames, &cam, &ties, cfg)
                .iter()
                .map(|f| f.pose)
                .collect()
        };
        let (e_nav, e_level, e_att) = (
            foot_err(&nav),
            foot_err(&refined(&level_cfg)),
            foot_err(&refined(&MultiViewConfig::default())),
        );
        assert!(
            e_nav > 0.004 && e_att < 0.3 * e_nav && e_att < e_level,
            "ground error RMS: navigation {e_nav}, refined level {e_level}, refined with attitude {e_att}"
        );
    }

    /// A detection of the shell at `p` as `pose` sees it, `None` outside the image.
    fn seen(
        cam: &CameraModel,
        pose: &FramePose,
        p: V3,
        length: f64,
        strength: f64,
    ) -> Option<FrameDetection> {
        let (xn, yn) = pose.project(cam, p)?;
        let (u, v) = cam.project_normalised(xn, yn);
        if !(u > 5.0 && v > 5.0 && u < cam.width as f64 - 6.0 && v < cam.height as f64 - 6.0) {
            return None;
        }
        let range = norm(sub(p, pose.camera_centre(cam)));
        Some(FrameDetection {
            pixel: [u, v],
            ray: pose.ray(xn, yn),
            angular_length: length / range,
            axis_rad: 0.0,
            aspect: 1.0,
            strength,
        })
    }

    #[test]
    fn a_shell_one_frame_saw_is_kept_and_a_detection_its_neighbours_contradict_is_not() {
        // A lane flown north over flat sediment 0.45 m below the cameras, a frame every 5 cm; a colony of
        // shells every frame sees (they place the bottom). Shell A lies on the southern border of the
        // second frame (14 px from it, where the detector finds few shells) and well inside the first,
        // which alone detects it. Detection B of the first frame is texture: the frames after it see its
        // place well inside their images and detect nothing there. C is like A but weak.
        let cam = CameraModel::ictineu_downward();
        let poses: Vec<FramePose> = (0..5)
            .map(|k| FramePose::level(k as f64, [0.05 * k as f64, 0.0, 24.5], 0.0))
            .collect();
        let cz = poses[0].camera_centre(&cam)[2];
        let bottom = cz + 0.45;
        let on_bottom = |pose: &FramePose, u: f64, v: f64| {
            let (xn, yn) = cam.unproject_normalised(u, v);
            let (c, d) = (pose.camera_centre(&cam), pose.ray(xn, yn));
            axpy(c, (bottom - c[2]) / d[2], d)
        };
        let a = on_bottom(&poses[1], 430.0, 575.0 - 14.0);
        let b = [0.08, -0.0775, bottom];
        let c = on_bottom(&poses[1], 250.0, 575.0 - 14.0);
        // Shells of several lengths, scattered (a regular grid's rays meet in ghosts).
        let frac = |x: f64| x - x.floor();
        let colony: Vec<(V3, f64)> = (0..8)
            .flat_map(|i| (0..4).map(move |j| (i, j)))
            .map(|(i, j)| {
                let h = frac(0.618_034 * (4 * i + j) as f64);
                let k = frac(0.414_214 * (4 * i + j) as f64);
                (
                    [
                        -0.1 + 0.04 * i as f64 + 0.012 * (h - 0.5),
                        -0.11 + 0.065 * j as f64 + 0.02 * (k - 0.5),
                        bottom,
                    ],
                    0.012 + 0.016 * k,
                )
            })
            .collect();
        let frames: Vec<Frame> = poses
            .iter()
            .enumerate()
            .map(|(k, pose)| {
                let mut detections: Vec<FrameDetection> = colony
                    .iter()
                    .filter_map(|&(p, l)| seen(&cam, pose, p, l, 0.5))
                    .collect();
                if k == 0 {
                    detections.push(seen(&cam, pose, a, 0.02, 0.4).unwrap());
                    detections.push(seen(&cam, pose, b, 0.015, 0.4).unwrap());
                    detections.push(seen(&cam, pose, c, 0.02, 0.1).unwrap());
                }
                Frame {
                    pose: *pose,
                    detections,
                }
            })
            .collect();
        // The scene is as described: A and C whole in the first two frames only, B in all.
        for (p, n) in [(a, 2), (b, 5), (c, 2)] {
            assert_eq!(views_of(&frames, &cam, p, 10.0, 0.75), n, "{p:?}");
        }
        let near =
            |shells: &[Shell], p: V3, r: f64| shells.iter().find(|s| norm(sub(s.position, p)) < r).copied();
        let cfg = MultiViewConfig::default();
        let shells = triangulate(&frames, &cam, &[], &cfg);
        let got = near(&shells, a, 0.002).unwrap_or_else(|| panic!("A not kept: {shells:?}"));
        assert_eq!(got.views, 1);
        assert!((got.length_m - 0.02).abs() < 1e-3, "{got:?}");
        assert!(near(&shells, b, 0.01).is_none(), "B kept: {shells:?}");
        assert!(near(&shells, c, 0.01).is_none(), "C kept: {shells:?}");
        // The colony whole, and nothing else.
        assert_eq!(shells.len(), colony.len() + 1, "{shells:?}");
        // Without the rule, A is lost.
        let off = MultiViewConfig {
            single_view_min_strength: f64::INFINITY,
            ..MultiViewConfig::default()
        };
        assert!(near(&triangulate(&frames, &cam, &[], &off), a, 0.01).is_none());
    }

    #[test]
    fn two_lone_detections_of_one_shell_are_joined_though_their_lengths_disagree() {
        // One shell, two frames; the detector's lengths differ by 1.8 (one view at its border). Nothing
        // else in either frame is a candidate for either detection.
        let cam = CameraModel::ictineu_downward();
        let poses = [0.0, 0.1].map(|n| FramePose::level(n * 10.0, [n, 0.0, 24.5], 0.0));
        let p = [0.05, 0.1, 25.0];
        let frames: Vec<Frame> = poses
            .iter()
            .zip([0.02, 0.036])
            .map(|(pose, l)| Frame {
                pose: *pose,
                detections: vec![seen(&cam, pose, p, l, 0.4).unwrap()],
            })
            .collect();
        let shells = triangulate(&frames, &cam, &[], &MultiViewConfig::default());
        assert!(
            shells.len() == 1 && shells[0].views == 2 && norm(sub(shells[0].position, p)) < 1e-6,
            "{shells:?}"
        );
        let strict = MultiViewConfig {
            unique_length_ratio: MultiViewConfig::default().max_length_ratio,
            ..MultiViewConfig::default()
        };
        assert!(
            triangulate(&frames, &cam, &[], &strict)
                .iter()
                .all(|s| s.views < 2)
        );
    }

    #[test]
    fn a_shell_that_found_its_true_shell_is_judged_by_the_truths_coverage() {
        // Two frames 5 cm apart. T0: in the coverage (the simulator says both frames saw it whole), its
        // shell placed 7 mm off, where the frames' poses put it less than a half-shell from the second
        // frame's border: found. T1: one frame saw it whole; its shell is neither for nor against. S2: a
        // shell in the coverage with no true shell: false. S3: outside the coverage, no true shell: left
        // out.
        let cam = CameraModel::ictineu_downward();
        let poses = [0.0, 0.05].map(|n| FramePose::level(n * 10.0, [n, 0.0, 24.5], 0.0));
        let frames: Vec<Frame> = poses
            .iter()
            .map(|pose| Frame {
                pose: *pose,
                detections: Vec::new(),
            })
            .collect();
        let at = |pose: &FramePose, u: f64, v: f64| {
            let (xn, yn) = cam.unproject_normalised(u, v);
            let (c, d) = (pose.camera_centre(&cam), pose.ray(xn, yn));
            axpy(c, 0.45 / d[2], d)
        };
        let t0 = at(&poses[1], 600.0, 575.0 - 25.0);
        let s0 = at(&poses[1], 600.0, 575.0 - 15.0);
        let t1 = at(&poses[0], 200.0, 30.0);
        let s2 = at(&poses[0], 380.0, 300.0);
        let s3 = at(&poses[0], 380.0, 5.0);
        let margin = 0.015 * 0.5 * (cam.fx + cam.fy) / 0.45;
        assert_eq!(views_of(&frames, &cam, s0, margin, 0.75), 1);
        assert_eq!(views_of(&frames, &cam, s2, margin, 0.75), 2);
        let shell = |p: V3| Shell {
            position: p,
            length_m: 0.02,
            views: 2,
            residual_m: 0.0,
            strength: 1.0,
        };
        let shells = [
            shell(s0),
            shell([t1[0] + 0.003, t1[1], t1[2]]),
            shell(s2),
            shell(s3),
        ];
        let tv = TruthViews {
            whole: vec![vec![(0.0, 0.45), (0.5, 0.45)], vec![(0.0, 0.45)]],
        };
        let ev = evaluate_shells(&shells, &[t0, t1], &frames, &cam, 0.015, 0.1, 2, 0.75, Some(&tv));
        let sc = ev.score;
        assert_eq!(ev.truth_in_coverage, 1, "{ev:?}");
        assert_eq!(
            (sc.true_positives, sc.false_positives, sc.false_negatives),
            (1, 1, 0),
            "{ev:?}"
        );
    }

    #[test]
    fn a_true_shell_counts_only_in_the_frames_that_saw_it_whole() {
        let dir = std::env::temp_dir().join(format!("inspecsub-truth-views-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("truth")).unwrap();
        let path = dir.join("truth").join("target_views.csv");
        std::fs::write(
            &path,
            "image,time,target,col,row,range_m,visible_fraction\n\
             images/000001.png,0.000,0,100.00,100.00,0.4500,1.000\n\
             images/000002.png,0.500,0,300.00,100.00,0.4600,1.000\n\
             images/000003.png,1.000,0,500.00,100.00,0.9000,1.000\n\
             images/000002.png,0.500,1,20.00,100.00,0.4500,0.556\n\
             images/000003.png,1.000,1,220.00,100.00,0.4500,1.000\n",
        )
        .unwrap();
        let frames: Vec<Frame> = [0.0, 0.5, 1.0]
            .iter()
            .map(|&t| Frame {
                pose: FramePose::level(t, [0.0, 0.0, 24.5], 0.0),
                detections: Vec::new(),
            })
            .collect();
        let tv = read_truth_views(&dir, 2).unwrap().unwrap();
        // Shell 0: whole in three frames, one of them farther than the range asked for.
        assert_eq!(tv.count(0, &frames, 0.75), 2);
        assert_eq!(tv.count(0, &frames, 1.0), 3);
        // Shell 1: partly hidden (or outside the image) in one frame, whole in the other.
        assert_eq!(tv.count(1, &frames, 0.75), 1);
        // Only the frames given count.
        assert_eq!(tv.count(0, &frames[..1], 0.75), 1);
        // A row naming a shell that `truth/targets.csv` does not have is an error naming its line.
        let e = read_truth_views(&dir, 1).unwrap_err().to_string();
        assert!(e.contains("target_views.csv") && e.contains("line 5"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(read_truth_views(&dir, 1).unwrap().is_none());
    }
}
