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
//! 1. **Detection per frame** ([`detect_in_frame`]): the shell detector of [`crate::detect`] on the raw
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
//! when two frames see it (through their poses, a half-shell inside the image). A shell that found its
//! true shell is judged by the truth's coverage, which the simulator knows, not by its own drawn from
//! the estimated poses: a shell placed a few millimetres off may fall where the estimated poses see it
//! in one frame only, and its true shell would be a miss though it was found. The figures of this
//! build are in `docs/results.md`.
//!
//! What limits the count is the per-frame detection: a shell seen by two frames but missed is mostly
//! detected in one frame or none — towards the frames' borders (the lights fall off there, the water's
//! veil does not), in the shadow a boulder casts from the lights, on the sediment at a boulder's foot
//! seen from over its top (beyond the range the detector reaches), or in clumps of touching shells,
//! split or merged.
//!
//! The steps are one module each, in the order of the method: [`frames`] (detection per frame and the
//! dive's frames), [`associate`] (tracks and their shells), [`ties`] and [`poses`] (the pose
//! refinement), [`single_view`], [`triangulate`] (the driver), [`evaluate`] (the score) and [`run`]
//! (a dive folder's count and its products). The camera geometry they share is [`crate::geometry`].

pub mod associate;
pub mod config;
pub mod evaluate;
pub mod frames;
pub mod poses;
pub mod run;
pub mod single_view;
pub mod ties;
pub mod triangulate;

pub use crate::dive_files::{
    NavTrack, TruthViews, read_nav, read_truth_3d, read_truth_track, read_truth_views,
};
pub use crate::geometry::{FramePose, V3};
pub use associate::Shell;
pub use config::MultiViewConfig;
pub use evaluate::{MultiViewEvaluation, evaluate_shells, views_of};
pub use frames::{
    FRAME_MIN_SNR, FRAME_MIN_STRENGTH, Frame, FrameDetection, RANGE_BANDS, detect_in_frame, dive_frames,
    dive_frames_where,
};
pub use poses::{refine_poses, with_adjusted_cameras};
pub use run::{MultiViewOutcome, MultiViewScore, read_multiview_score, run_dive};
pub use single_view::{OtherView, SINGLE_VIEW_BOTTOM_RADIUS_M, SingleView, single_view_candidates};
pub use ties::{TIE_MIN_INLIERS, Tie, registration_ties};
pub use triangulate::{single_views, triangulate, triangulate_with_centres, triangulate_with_poses};
