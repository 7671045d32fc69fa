//! Tracks (step 3): the verified matches of every pair joined by union–find, triangulated into tie
//! points and observations.

use super::camera::{pixel, to_camera};
use super::epipolar::{DepthGuides, match_pair};
use super::{BundleConfig, BundleInput, BundleStats, PairMatches};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use std::collections::HashMap;

pub(super) fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// One observation: camera, point, undistorted pixel.
#[derive(Debug, Clone, Copy)]
pub(super) struct Obs {
    pub(super) cam: u32,
    pub(super) point: u32,
    pub(super) uv: [f64; 2],
}

/// The echosounder range of one camera against one point: the point's distance from the transducer.
/// Least-squares point of rays (centre, direction); None when ill-conditioned.
pub(super) fn triangulate(rays: &[(Vector3<f64>, Vector3<f64>)]) -> Option<Vector3<f64>> {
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

/// Matches every pair, verifies, joins the matches into tracks and triangulates them with `cams`.
pub(super) fn tracks(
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
