//! Ties: points of the bottom seen by several frames, from shells' tracks and the mosaic's registration.

use super::frames::Frame;
use crate::geometry::V3;
use types::CameraModel;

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

/// Smallest inliers of a registered pair whose homography ties its frames (the mosaic keeps pairs from
/// 10; direct alignment refines them all).
pub const TIE_MIN_INLIERS: usize = 15;
