//! How detections of several frames are joined into shells.

use serde::{Deserialize, Serialize};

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
