//! Association of the frames' detections into tracks, and the tracks' shells.

use super::config::MultiViewConfig;
use super::frames::{Frame, FrameDetection};
use crate::geometry::{V3, closest, meet, ray_distance};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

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

/// Tracks of (frame, detection): pairs of detections of frames close in time whose rays meet within
/// `tol`, at a range and with a length and axis a shell can have, joined greedily, closest first.
pub(super) fn associate(
    frames: &[Frame],
    centres: &[V3],
    tol: f64,
    cfg: &MultiViewConfig,
) -> Vec<Vec<(usize, usize)>> {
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
pub(super) fn shells_of(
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

/// Appends the shells of `add`, in order, that lie no closer horizontally than half the longer shell to
/// one already in `out` (the closer ones are the same shell, seen again).
pub(super) fn merge_apart(out: &mut Vec<Shell>, add: impl IntoIterator<Item = Shell>) {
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
