//! Non-consecutive pair candidates (§5.2): image pairs whose predicted footprints on the bottom overlap,
//! found through a uniform grid hash so that the cost grows linearly with the number of images.
//!
//! Key decision: a grid hash, not an R-tree. Footprints of one dive have nearly one size (the altitude is held
//! by the controller), so a grid with cells of that size puts each footprint in at most four cells and each
//! query touches a bounded number of neighbours: O(n) insertion and O(n) queries with no tree to balance.
//! Exact overlap is then measured by clipping the two convex footprint quadrilaterals (Sutherland–Hodgman).

use crate::homography::apply;
use nalgebra::Matrix3;
use std::collections::HashMap;

/// A footprint on the bottom: the image's four corners in {W} (north, east), metres, in image order.
pub type Footprint = [[f64; 2]; 4];

/// The footprint of an image of `width` × `height` pixels placed by `image_to_world`.
pub fn footprint(image_to_world: &Matrix3<f64>, width: usize, height: usize) -> Footprint {
    let (w, h) = ((width.max(1) - 1) as f64, (height.max(1) - 1) as f64);
    [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]].map(|c| apply(image_to_world, c))
}

fn polygon_area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    if n < 3 {
        return 0.0;
    }
    (0..n)
        .map(|i| p[i][0] * p[(i + 1) % n][1] - p[(i + 1) % n][0] * p[i][1])
        .sum::<f64>()
        .abs()
        / 2.0
}

/// Area of the intersection of two convex quadrilaterals (either winding), m².
pub fn overlap_area(a: &Footprint, b: &Footprint) -> f64 {
    let ccw = |p: &Footprint| -> Vec<[f64; 2]> {
        let s: f64 = (0..4)
            .map(|i| p[i][0] * p[(i + 1) % 4][1] - p[(i + 1) % 4][0] * p[i][1])
            .sum();
        if s >= 0.0 {
            p.to_vec()
        } else {
            p.iter().rev().copied().collect()
        }
    };
    let mut poly = ccw(a);
    let clip = ccw(b);
    let mut next = Vec::with_capacity(8);
    for e in 0..clip.len() {
        let (c0, c1) = (clip[e], clip[(e + 1) % clip.len()]);
        let side = |p: [f64; 2]| (c1[0] - c0[0]) * (p[1] - c0[1]) - (c1[1] - c0[1]) * (p[0] - c0[0]);
        next.clear();
        for k in 0..poly.len() {
            let (p, q) = (poly[k], poly[(k + 1) % poly.len()]);
            let (sp, sq) = (side(p), side(q));
            if sp >= 0.0 {
                next.push(p);
            }
            if (sp >= 0.0) != (sq >= 0.0) {
                let t = sp / (sp - sq);
                next.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
            }
        }
        std::mem::swap(&mut poly, &mut next);
        if poly.is_empty() {
            return 0.0;
        }
    }
    polygon_area(&poly)
}

/// A candidate pair with its predicted overlap as a fraction of the smaller footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Lower image index.
    pub i: usize,
    /// Higher image index.
    pub j: usize,
    /// Predicted overlap / area of the smaller footprint.
    pub overlap: f64,
}

/// All pairs i < j with predicted overlap ≥ `min_overlap` for which `wanted(i, j)` holds, in (i, j) order.
pub fn candidate_pairs(
    footprints: &[Footprint],
    min_overlap: f64,
    mut wanted: impl FnMut(usize, usize) -> bool,
) -> Vec<Candidate> {
    let ok: Vec<bool> = footprints
        .iter()
        .map(|f| f.iter().flatten().all(|v| v.is_finite()) && polygon_area(f) > 0.0)
        .collect();
    let bbox = |f: &Footprint| {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in f {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    };
    let mut extents: Vec<f64> = footprints
        .iter()
        .zip(&ok)
        .filter(|(_, o)| **o)
        .map(|(f, _)| {
            let (lo, hi) = bbox(f);
            (hi[0] - lo[0]).max(hi[1] - lo[1])
        })
        .collect();
    if extents.is_empty() {
        return Vec::new();
    }
    extents.sort_by(f64::total_cmp);
    let cell = extents[extents.len() / 2].max(1e-6);
    let cells_of = |f: &Footprint| {
        let (lo, hi) = bbox(f);
        let c0 = [(lo[0] / cell).floor() as i64, (lo[1] / cell).floor() as i64];
        let c1 = [(hi[0] / cell).floor() as i64, (hi[1] / cell).floor() as i64];
        (c0[0]..=c1[0]).flat_map(move |a| (c0[1]..=c1[1]).map(move |b| (a, b)))
    };
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (k, f) in footprints.iter().enumerate() {
        if ok[k] {
            for c in cells_of(f) {
                grid.entry(c).or_default().push(k);
            }
        }
    }
    let areas: Vec<f64> = footprints.iter().map(|f| polygon_area(f)).collect();
    let mut seen = vec![usize::MAX; footprints.len()];
    let mut out = Vec::new();
    let mut near = Vec::new();
    for (i, f) in footprints.iter().enumerate() {
        if !ok[i] {
            continue;
        }
        near.clear();
        for c in cells_of(f) {
            for &j in grid.get(&c).map(Vec::as_slice).unwrap_or(&[]) {
                if j > i && seen[j] != i {
                    seen[j] = i;
                    near.push(j);
                }
            }
        }
        near.sort_unstable();
        for &j in &near {
            if !wanted(i, j) {
                continue;
            }
            let frac = overlap_area(f, &footprints[j]) / areas[i].min(areas[j]);
            if frac >= min_overlap {
                out.push(Candidate { i, j, overlap: frac });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(n: f64, e: f64, s: f64) -> Footprint {
        [[n, e], [n, e + s], [n + s, e + s], [n + s, e]]
    }

    #[test]
    fn overlap_of_shifted_squares_is_exact() {
        assert!((overlap_area(&square(0.0, 0.0, 1.0), &square(0.5, 0.25, 1.0)) - 0.375).abs() < 1e-12);
        assert_eq!(overlap_area(&square(0.0, 0.0, 1.0), &square(2.0, 0.0, 1.0)), 0.0);
    }

    #[test]
    fn grid_finds_exactly_the_brute_force_pairs() {
        // two legs of a lawnmower, 0.3 m apart along, 0.7 m across, footprints 1 m
        let f: Vec<Footprint> = (0..20)
            .map(|k| {
                if k < 10 {
                    square(0.3 * k as f64, 0.0, 1.0)
                } else {
                    square(0.3 * (19 - k) as f64, 0.7, 1.0)
                }
            })
            .collect();
        let got = candidate_pairs(&f, 0.1, |i, j| j > i + 1);
        let mut brute = Vec::new();
        for i in 0..20 {
            for j in i + 2..20 {
                let o = overlap_area(&f[i], &f[j]);
                if o >= 0.1 {
                    brute.push((i, j));
                }
            }
        }
        assert_eq!(got.iter().map(|c| (c.i, c.j)).collect::<Vec<_>>(), brute);
        assert!(
            got.iter().any(|c| c.i < 10 && c.j >= 10),
            "cross-leg pairs are found"
        );
    }
}
