//! A shell one frame saw: placed where its ray meets the bottom, kept unless another frame contradicts it.

use super::associate::Shell;
use super::config::MultiViewConfig;
use super::frames::{Frame, RANGE_BANDS};
use super::ties::Tie;
use crate::geometry::{V3, axpy, closest, meet, mul, norm, ray_distance, sub};
use types::CameraModel;

/// How far from a single-view detection's ray the bottom's points that place it may lie, m: a few
/// shell lengths, the reach of a colony.
pub const SINGLE_VIEW_BOTTOM_RADIUS_M: f64 = 0.1;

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
