//! Descriptor matching (§5.1, step 3: "registration based on the Euclidean distance between descriptors"):
//! nearest neighbour with Lowe's ratio test and a mutual (cross) check, optionally gated by a predicted
//! homography.
//!
//! Key decision: brute force as one matrix product, not a k-d tree. With ≤ ~1000 features of 64 dimensions a
//! k-d tree degenerates towards a linear scan anyway (the curse of dimension); instead all squared distances
//! come from ‖a‖² + ‖b‖² − 2 a·b with the dot products of a block of A against all of B computed by faer's
//! SIMD matrix product, and one pass over that block gives both directions at once (each A's two nearest
//! for the ratio test, each B's nearest for the mutual check). The gate (a predicted position from the navigation or the
//! current alignment, within a radius) is what makes matching robust on the low-texture, repetitive
//! bottoms of turbid water: it removes the distant look-alikes before the ratio test sees them.

use crate::features::{Descriptor, FeatureSet};
use crate::homography::apply;
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Matching parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatchConfig {
    /// Lowe's ratio: accept when nearest < ratio × second nearest (distances, not squared).
    pub ratio: f32,
    /// Keep only matches that are also the nearest neighbour seen from the other image.
    pub mutual: bool,
}

impl Default for MatchConfig {
    fn default() -> Self {
        Self {
            ratio: 0.8,
            mutual: true,
        }
    }
}

/// A predicted mapping A → B: a feature of A is compared only with features of B within `radius_px` of where
/// `homography` puts it.
#[derive(Debug, Clone, Copy)]
pub struct Gate {
    /// Predicted homography, A pixels → B pixels.
    pub homography: Matrix3<f64>,
    /// Search radius in B, pixels.
    pub radius_px: f64,
}

/// One putative match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Index into A's features.
    pub a: usize,
    /// Index into B's features.
    pub b: usize,
    /// Euclidean descriptor distance.
    pub distance: f32,
}

/// Rows of A whose distances to all of B are computed in one matrix product (bounds the scratch memory).
const BLOCK: usize = 256;

/// Matches A's features to B's.
pub fn match_features(a: &FeatureSet, b: &FeatureSet, gate: Option<&Gate>, cfg: &MatchConfig) -> Vec<Match> {
    let predicted: Vec<[f64; 2]> = match gate {
        Some(g) => a
            .keypoints
            .iter()
            .map(|k| apply(&g.homography, [k.x, k.y]))
            .collect(),
        None => Vec::new(),
    };
    let r2 = gate.map_or(f64::INFINITY, |g| g.radius_px * g.radius_px);
    let back: Option<Vec<[f64; 2]>> = gate
        .and_then(|g| g.homography.try_inverse())
        .map(|h| b.keypoints.iter().map(|k| apply(&h, [k.x, k.y])).collect());
    let near = |p: [f64; 2], k: &crate::features::Keypoint| (p[0] - k.x).powi(2) + (p[1] - k.y).powi(2) < r2;
    match_features_where(a, b, cfg, |ia, ib| {
        let fwd = gate.is_none() || near(predicted[ia], &b.keypoints[ib]);
        let back = back.as_ref().is_none_or(|pb| near(pb[ib], &a.keypoints[ia]));
        (fwd, back)
    })
}

/// Matches A's features to B's where `allowed(a, b)` says which candidates each direction may consider:
/// `(A's nearest may be b, B's nearest may be a)`. [`match_features`] is this with a homography gate; the
/// bundle adjustment gates by the epipolar segment, where a homography cannot predict relief.
pub fn match_features_where(
    a: &FeatureSet,
    b: &FeatureSet,
    cfg: &MatchConfig,
    allowed: impl Fn(usize, usize) -> (bool, bool),
) -> Vec<Match> {
    let (na, nb) = (a.len(), b.len());
    if na == 0 || nb == 0 || a.descriptors.len() != na || b.descriptors.len() != nb {
        return Vec::new();
    }
    let ratio2 = cfg.ratio * cfg.ratio;
    let (a2, b2) = (squared_norms(a), squared_norms(b));
    // Forward: (index in B, best², second²) per feature of A; backward: the nearest A of each B.
    let mut forward: Vec<Option<(usize, f32, f32)>> = vec![None; na];
    let mut col_best = vec![(f32::INFINITY, usize::MAX); nb];
    // Only features of equal Laplacian sign are compared: each sign is matched apart, which halves the
    // distance products and the scan over them.
    for sign in [false, true] {
        let ia_of: Vec<usize> = (0..na)
            .filter(|&i| a.keypoints[i].laplacian_positive == sign)
            .collect();
        let ib_of: Vec<usize> = (0..nb)
            .filter(|&i| b.keypoints[i].laplacian_positive == sign)
            .collect();
        let (ma, mb) = (ia_of.len(), ib_of.len());
        if ma == 0 || mb == 0 {
            continue;
        }
        let da: Vec<Descriptor> = ia_of.iter().map(|&i| a.descriptors[i]).collect();
        let db: Vec<Descriptor> = ib_of.iter().map(|&i| b.descriptors[i]).collect();
        let bm = MatRef::from_column_major_slice(db.as_flattened(), 64, mb);
        let mut dots = vec![0.0f32; mb * BLOCK.min(ma)];
        for start in (0..ma).step_by(BLOCK) {
            let len = BLOCK.min(ma - start);
            let am = MatRef::from_column_major_slice(da[start..start + len].as_flattened(), 64, len);
            let dst = MatMut::from_column_major_slice_mut(&mut dots[..mb * len], mb, len);
            matmul(dst, Accum::Replace, bm.transpose(), am, 1.0f32, Par::Seq);
            for (j, col) in dots[..mb * len].chunks_exact(mb).enumerate() {
                let ia = ia_of[start + j];
                let (mut best, mut second, mut idx) = (f32::INFINITY, f32::INFINITY, usize::MAX);
                for (&k, &dot) in ib_of.iter().zip(col) {
                    let d2 = (a2[ia] + b2[k] - 2.0 * dot).max(0.0);
                    // A candidate that can change neither A's two nearest nor B's nearest needs no
                    // gate: the gate (an epipolar segment's distance for the bundle adjustment) costs
                    // more than the distance, and most candidates are far in descriptor space.
                    if d2 >= second && d2 >= col_best[k].0 {
                        continue;
                    }
                    let (fwd_ok, back_ok) = allowed(ia, k);
                    if fwd_ok {
                        if d2 < best {
                            second = best;
                            best = d2;
                            idx = k;
                        } else if d2 < second {
                            second = d2;
                        }
                    }
                    if back_ok && d2 < col_best[k].0 {
                        col_best[k] = (d2, ia);
                    }
                }
                forward[ia] = (idx != usize::MAX).then_some((idx, best, second));
            }
        }
    }
    let mut out = Vec::new();
    for (ia, f) in forward.into_iter().enumerate() {
        let Some((ib, best, second)) = f else { continue };
        keep_match(
            &mut out,
            (ia, ib),
            (best, second),
            ratio2,
            !cfg.mutual || col_best[ib].1 == ia,
        );
    }
    out
}

/// Keeps A's `ia` → B's `ib` (squared descriptor distances `best`, `second`) if it passes the ratio test
/// and, when asked, the mutual check (`mutual_ok`). A lone candidate inside the gate has no second
/// neighbour: it is kept only if close in absolute terms (0.25 ≈ the distance below which SURF matches
/// are almost always right).
fn keep_match(
    out: &mut Vec<Match>,
    (ia, ib): (usize, usize),
    (best, second): (f32, f32),
    ratio2: f32,
    mutual_ok: bool,
) {
    let pass = if second.is_finite() {
        best < ratio2 * second
    } else {
        best < 0.25 * 0.25
    };
    if pass && mutual_ok {
        out.push(Match {
            a: ia,
            b: ib,
            distance: best.sqrt(),
        });
    }
}

/// An epipolar segment in the other image, pixels: a feature's ray between the depths it may have.
pub type Segment = [[f64; 2]; 2];

/// Squared distance from `p` to the segment `s`, pixels².
pub fn segment_dist_sq(p: [f64; 2], s: &Segment) -> f64 {
    let (d0, d1) = (s[1][0] - s[0][0], s[1][1] - s[0][1]);
    let (e0, e1) = (p[0] - s[0][0], p[1] - s[0][1]);
    let l2 = d0 * d0 + d1 * d1;
    let t = if l2 > 0.0 {
        ((e0 * d0 + e1 * d1) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (e0 - t * d0).powi(2) + (e1 - t * d1).powi(2)
}

/// Keypoints bucketed on a square grid, to find those near a segment without testing them all.
struct KeypointGrid {
    cell: f64,
    x0: f64,
    y0: f64,
    cols: usize,
    rows: usize,
    /// Per cell, `start[c]..start[c + 1]` in `items`; each cell's items ascending.
    start: Vec<usize>,
    items: Vec<u32>,
}

impl KeypointGrid {
    fn new(f: &FeatureSet, cell: f64) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for k in f.keypoints.iter().filter(|k| k.x.is_finite() && k.y.is_finite()) {
            (x0, y0, x1, y1) = (x0.min(k.x), y0.min(k.y), x1.max(k.x), y1.max(k.y));
        }
        if x0 > x1 {
            (x0, y0, x1, y1) = (0.0, 0.0, 0.0, 0.0);
        }
        let cols = ((x1 - x0) / cell) as usize + 1;
        let rows = ((y1 - y0) / cell) as usize + 1;
        let at = |k: &crate::features::Keypoint| {
            (k.x.is_finite() && k.y.is_finite()).then(|| {
                let c = (((k.x - x0) / cell) as usize).min(cols - 1);
                let r = (((k.y - y0) / cell) as usize).min(rows - 1);
                r * cols + c
            })
        };
        let mut start = vec![0usize; cols * rows + 1];
        for c in f.keypoints.iter().filter_map(at) {
            start[c + 1] += 1;
        }
        for c in 0..cols * rows {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; start[cols * rows]];
        for (i, c) in f
            .keypoints
            .iter()
            .enumerate()
            .filter_map(|(i, k)| Some((i, at(k)?)))
        {
            items[fill[c]] = i as u32;
            fill[c] += 1;
        }
        Self {
            cell,
            x0,
            y0,
            cols,
            rows,
            start,
            items,
        }
    }

    /// Appends to `out` every keypoint of `f` (the set the grid was built on) closer than √`r2` to `s`
    /// and with the given Laplacian sign, ascending.
    fn near(&self, f: &FeatureSet, s: &Segment, r2: f64, laplacian_positive: bool, out: &mut Vec<u32>) {
        let r = r2.sqrt();
        let lo = |a: f64, b: f64, o: f64, n: usize| {
            (((a.min(b) - r - o) / self.cell).floor().max(0.0) as usize).min(n)
        };
        let hi = |a: f64, b: f64, o: f64, n: usize| {
            let v = ((a.max(b) + r - o) / self.cell).floor();
            if v < 0.0 {
                None
            } else {
                Some((v as usize).min(n - 1))
            }
        };
        let (c0, r0) = (
            lo(s[0][0], s[1][0], self.x0, self.cols),
            lo(s[0][1], s[1][1], self.y0, self.rows),
        );
        let (Some(c1), Some(r1)) = (
            hi(s[0][0], s[1][0], self.x0, self.cols),
            hi(s[0][1], s[1][1], self.y0, self.rows),
        ) else {
            return;
        };
        let from = out.len();
        // A cell is visited when its centre is within the radius plus half its diagonal of the segment.
        let reach = r + self.cell * std::f64::consts::FRAC_1_SQRT_2;
        for cr in r0..=r1 {
            for cc in c0..=c1 {
                let centre = [
                    self.x0 + (cc as f64 + 0.5) * self.cell,
                    self.y0 + (cr as f64 + 0.5) * self.cell,
                ];
                if segment_dist_sq(centre, s) > reach * reach {
                    continue;
                }
                let c = cr * self.cols + cc;
                for &i in &self.items[self.start[c]..self.start[c + 1]] {
                    let k = &f.keypoints[i as usize];
                    if k.laplacian_positive == laplacian_positive && segment_dist_sq([k.x, k.y], s) < r2 {
                        out.push(i);
                    }
                }
            }
        }
        out[from..].sort_unstable();
    }

    /// Clears `out` and fills it with every keypoint of `f` with the given Laplacian sign that any of
    /// `gates` (a segment and its radius²) allows, ascending; a missing segment or a radius² that is not
    /// positive allows nothing.
    fn near_any(
        &self,
        f: &FeatureSet,
        gates: &[(Option<Segment>, f64)],
        laplacian_positive: bool,
        out: &mut Vec<u32>,
    ) {
        out.clear();
        let mut sources = 0;
        for (s, r2) in gates {
            if let Some(s) = s.as_ref().filter(|_| *r2 > 0.0) {
                let from = out.len();
                self.near(f, s, *r2, laplacian_positive, out);
                sources += usize::from(out.len() > from);
            }
        }
        if sources > 1 {
            out.sort_unstable();
            out.dedup();
        }
    }
}

/// Predicted positions in the other image, each with the same radius: the second way into the gate of
/// [`match_features_near_segments`] (the bundle adjustment's first pass: where the
/// registration's homography sends a feature, and its inverse sends B's).
#[derive(Debug, Clone, Copy)]
pub struct PointGate<'a> {
    /// Per feature of A, its predicted position in B; `None` (or past the end of the slice): none.
    pub a: &'a [Option<[f64; 2]>],
    /// Per feature of B, its predicted position in A; `None` (or past the end of the slice): none.
    pub b: &'a [Option<[f64; 2]>],
    /// Radius around a prediction, pixels.
    pub radius_px: f64,
}

/// [`match_features_where`] with the bundle adjustment's epipolar gate, or its union with `points`:
/// A's feature `ia` may match B's features within `gate_px` of `seg_a[ia]` (its segment in B) or within
/// `points.radius_px` of `points.a[ia]`, and B's `ib` may take as its nearest A's features within
/// `gate_px` of `seg_b[ib]` or near `points.b[ib]`; `None` allows nothing. The same matches as the dense
/// matcher with that gate (up to the rounding of descriptor distances), but only the distances of
/// candidates inside the gate are computed: the candidates come from a grid of each image's keypoints,
/// where the dense matcher computes and gates every pair of features.
pub fn match_features_near_segments(
    a: &FeatureSet,
    b: &FeatureSet,
    cfg: &MatchConfig,
    seg_a: &[Option<Segment>],
    seg_b: &[Option<Segment>],
    gate_px: f64,
    points: Option<&PointGate<'_>>,
) -> Vec<Match> {
    let (na, nb) = (a.len(), b.len());
    if na == 0
        || nb == 0
        || a.descriptors.len() != na
        || b.descriptors.len() != nb
        || seg_a.len() != na
        || seg_b.len() != nb
    {
        return Vec::new();
    }
    // A radius that is not positive (or NaN) allows nothing through its side of the gate.
    let positive_sq = |r: f64| if r > 0.0 { r * r } else { 0.0 };
    let r2 = positive_sq(gate_px);
    let none: &[Option<[f64; 2]>] = &[];
    let (pt_a, pt_b, rp2) = points.map_or((none, none, 0.0), |p| (p.a, p.b, positive_sq(p.radius_px)));
    if r2 == 0.0 && rp2 == 0.0 {
        return Vec::new();
    }
    let ratio2 = cfg.ratio * cfg.ratio;
    let (a2, b2) = (squared_norms(a), squared_norms(b));
    let d2 = |ia: usize, ib: usize| {
        let dot: f32 = a.descriptors[ia]
            .iter()
            .zip(&b.descriptors[ib])
            .map(|(x, y)| x * y)
            .sum();
        (a2[ia] + b2[ib] - 2.0 * dot).max(0.0)
    };
    let cell = r2.max(rp2).sqrt().max(4.0);
    let (grid_a, grid_b) = (KeypointGrid::new(a, cell), KeypointGrid::new(b, cell));
    // A point is the segment of zero length there.
    let point = |pts: &[Option<[f64; 2]>], i: usize| pts.get(i).copied().flatten().map(|p| [p, p]);
    let mut cands = Vec::new();
    // Backward: the nearest A of each B among those its gate allows (ascending A: the first of equals).
    let col_best: Vec<(f32, usize)> = (0..nb)
        .map(|ib| {
            let mut best = (f32::INFINITY, usize::MAX);
            let lap = b.keypoints[ib].laplacian_positive;
            grid_a.near_any(a, &[(seg_b[ib], r2), (point(pt_b, ib), rp2)], lap, &mut cands);
            for &ia in &cands {
                let d = d2(ia as usize, ib);
                if d < best.0 {
                    best = (d, ia as usize);
                }
            }
            best
        })
        .collect();
    let mut out = Vec::new();
    for (ia, seg) in seg_a.iter().enumerate() {
        let lap = a.keypoints[ia].laplacian_positive;
        grid_b.near_any(b, &[(*seg, r2), (point(pt_a, ia), rp2)], lap, &mut cands);
        let (mut best, mut second, mut idx) = (f32::INFINITY, f32::INFINITY, usize::MAX);
        for &ib in &cands {
            let d = d2(ia, ib as usize);
            if d < best {
                second = best;
                best = d;
                idx = ib as usize;
            } else if d < second {
                second = d;
            }
        }
        if idx == usize::MAX {
            continue;
        }
        keep_match(
            &mut out,
            (ia, idx),
            (best, second),
            ratio2,
            !cfg.mutual || col_best[idx].1 == ia,
        );
    }
    out
}

/// Each descriptor's squared norm (for the distances as |a|² + |b|² − 2 a·b).
fn squared_norms(set: &FeatureSet) -> Vec<f32> {
    set.descriptors
        .iter()
        .map(|d: &Descriptor| d.iter().map(|v| v * v).sum::<f32>())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::Keypoint;

    fn set(descs: &[[f32; 2]], xs: &[f64]) -> FeatureSet {
        let mut s = FeatureSet::default();
        for (d, &x) in descs.iter().zip(xs) {
            let mut v = [0.0f32; 64];
            v[0] = d[0];
            v[1] = d[1];
            s.descriptors.push(v);
            s.keypoints.push(Keypoint {
                x,
                y: 0.0,
                scale: 2.0,
                orientation_rad: 0.0,
                response: 1.0,
                laplacian_positive: true,
            });
        }
        s
    }

    /// The matches by the definition: every pair's distance, no pruning.
    fn reference(
        a: &FeatureSet,
        b: &FeatureSet,
        cfg: &MatchConfig,
        allowed: impl Fn(usize, usize) -> (bool, bool),
    ) -> Vec<(usize, usize)> {
        let d2 = |i: usize, k: usize| -> f32 {
            a.descriptors[i]
                .iter()
                .zip(&b.descriptors[k])
                .map(|(x, y)| (x - y) * (x - y))
                .sum()
        };
        let same =
            |i: usize, k: usize| a.keypoints[i].laplacian_positive == b.keypoints[k].laplacian_positive;
        let mut out = Vec::new();
        for i in 0..a.len() {
            let mut c: Vec<(f32, usize)> = (0..b.len())
                .filter(|&k| same(i, k) && allowed(i, k).0)
                .map(|k| (d2(i, k), k))
                .collect();
            c.sort_by(|x, y| x.0.total_cmp(&y.0));
            let Some(&(best, k)) = c.first() else { continue };
            let pass = match c.get(1) {
                Some(&(second, _)) => best < cfg.ratio * cfg.ratio * second,
                None => best < 0.25 * 0.25,
            };
            let back = (0..a.len())
                .filter(|&j| same(j, k) && allowed(j, k).1)
                .min_by(|&x, &y| d2(x, k).total_cmp(&d2(y, k)));
            if pass && back == Some(i) {
                out.push((i, k));
            }
        }
        out
    }

    #[test]
    fn pruned_matching_finds_what_the_definition_finds() {
        let mut seed = 12345u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32) / (1u64 << 24) as f32
        };
        let mut random_set = |n: usize, twin_of: Option<&FeatureSet>| {
            let mut s = FeatureSet::default();
            for i in 0..n {
                let mut d = [0.0f32; 64];
                for v in d.iter_mut() {
                    *v = rnd() - 0.5;
                }
                if let Some(t) = twin_of.filter(|t| i < t.len() && i % 3 == 0) {
                    // A third of B are noisy twins of A: real matches among the look-alikes.
                    for (v, w) in d.iter_mut().zip(&t.descriptors[i]) {
                        *v = w + 0.05 * *v;
                    }
                }
                let sign = rnd() < 0.5;
                s.descriptors.push(d);
                s.keypoints.push(Keypoint {
                    x: 640.0 * rnd() as f64,
                    y: 480.0 * rnd() as f64,
                    scale: 2.0,
                    orientation_rad: 0.0,
                    response: 1.0,
                    laplacian_positive: match twin_of.filter(|t| i < t.len() && i % 3 == 0) {
                        Some(t) => t.keypoints[i].laplacian_positive,
                        None => sign,
                    },
                });
            }
            s
        };
        let a = random_set(300, None);
        let b = random_set(280, Some(&a));
        let cfg = MatchConfig::default();
        // A gate unlike any homography's: each direction its own band.
        let allowed = |i: usize, k: usize| ((i * 7 + k * 3) % 5 != 1, (i + 2 * k) % 4 != 1);
        let got: Vec<(usize, usize)> = match_features_where(&a, &b, &cfg, allowed)
            .iter()
            .map(|m| (m.a, m.b))
            .collect();
        let want = reference(&a, &b, &cfg, allowed);
        assert!(want.len() > 20, "the reference found only {} matches", want.len());
        assert_eq!(got, want);
    }

    /// A uniform number in [0, 1) per call, from a linear congruential generator.
    fn lcg(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f64) / (1u64 << 24) as f64
        }
    }

    /// Two views of `n` random features: two thirds of A are seen again in B, shifted by `shift`, with
    /// noisy descriptors; the rest are new.
    fn shifted_views(rnd: &mut impl FnMut() -> f64, n: usize, shift: [f64; 2]) -> (FeatureSet, FeatureSet) {
        let mut a = FeatureSet::default();
        let mut b = FeatureSet::default();
        for i in 0..n {
            let d: [f32; 64] = std::array::from_fn(|_| (rnd() - 0.5) as f32);
            let kp = Keypoint {
                x: 640.0 * rnd(),
                y: 480.0 * rnd(),
                scale: 2.0,
                orientation_rad: 0.0,
                response: 1.0,
                laplacian_positive: rnd() < 0.5,
            };
            let (bd, bk) = if i % 3 != 0 {
                let bd: [f32; 64] = std::array::from_fn(|k| d[k] + 0.05 * (rnd() - 0.5) as f32);
                (
                    bd,
                    Keypoint {
                        x: kp.x + shift[0] + 3.0 * rnd(),
                        y: kp.y + shift[1] - 3.0 * rnd(),
                        ..kp
                    },
                )
            } else {
                let bd: [f32; 64] = std::array::from_fn(|_| (rnd() - 0.5) as f32);
                (
                    bd,
                    Keypoint {
                        x: 640.0 * rnd(),
                        y: 480.0 * rnd(),
                        laplacian_positive: rnd() < 0.5,
                        ..kp
                    },
                )
            };
            a.descriptors.push(d);
            a.keypoints.push(kp);
            b.descriptors.push(bd);
            b.keypoints.push(bk);
        }
        (a, b)
    }

    /// Per keypoint, a segment through where it is seen in the other view (`offset` away), of random
    /// length and direction (some long, like a first pass's), a few missing.
    fn segments_through(
        rnd: &mut impl FnMut() -> f64,
        f: &FeatureSet,
        offset: [f64; 2],
    ) -> Vec<Option<Segment>> {
        f.keypoints
            .iter()
            .map(|k| {
                let (x, y) = (k.x + offset[0], k.y + offset[1]);
                let (len, ang, t) = (300.0 * rnd() * rnd(), 6.3 * rnd(), rnd());
                let (dx, dy) = (len * ang.cos(), len * ang.sin());
                (rnd() > 0.05).then_some([[x - t * dx, y - t * dy], [x + (1.0 - t) * dx, y + (1.0 - t) * dy]])
            })
            .collect()
    }

    /// The dense matcher's pairs with the gate `allowed` (A's feature, B's feature, which is the direction).
    fn dense_pairs(
        a: &FeatureSet,
        b: &FeatureSet,
        cfg: &MatchConfig,
        allowed: impl Fn(&Keypoint, &Keypoint, usize, bool) -> bool,
    ) -> Vec<(usize, usize)> {
        match_features_where(a, b, cfg, |ia, ib| {
            let (ka, kb) = (&a.keypoints[ia], &b.keypoints[ib]);
            (allowed(ka, kb, ia, true), allowed(kb, ka, ib, false))
        })
        .iter()
        .map(|m| (m.a, m.b))
        .collect()
    }

    fn pairs(m: &[Match]) -> Vec<(usize, usize)> {
        m.iter().map(|m| (m.a, m.b)).collect()
    }

    #[test]
    fn segment_gated_matching_finds_what_the_dense_matcher_finds() {
        let mut rnd = lcg(987);
        let shift = [37.0, -12.0];
        let (a, b) = shifted_views(&mut rnd, 400, shift);
        let seg_a = segments_through(&mut rnd, &a, shift);
        let seg_b = segments_through(&mut rnd, &b, [-shift[0], -shift[1]]);
        let cfg = MatchConfig::default();
        for gate in [4.0, 30.0] {
            let dense = dense_pairs(&a, &b, &cfg, |_, k, i, fwd| {
                let s = if fwd { &seg_a[i] } else { &seg_b[i] };
                s.as_ref()
                    .is_some_and(|s| segment_dist_sq([k.x, k.y], s) < gate * gate)
            });
            let sparse = pairs(&match_features_near_segments(
                &a, &b, &cfg, &seg_a, &seg_b, gate, None,
            ));
            assert!(
                dense.len() > 50,
                "gate {gate}: the dense matcher found only {}",
                dense.len()
            );
            assert_eq!(sparse, dense, "gate {gate}");
        }
    }

    #[test]
    fn segment_or_point_gated_matching_finds_what_the_dense_matcher_finds() {
        let mut rnd = lcg(4242);
        let shift = [-21.0, 44.0];
        let (a, b) = shifted_views(&mut rnd, 400, shift);
        let mut seg_a = segments_through(&mut rnd, &a, shift);
        let mut seg_b = segments_through(&mut rnd, &b, [-shift[0], -shift[1]]);
        // A third of the segments miss the truth by far (a wrong depth range): there only the point may
        // let the true match in.
        for s in seg_a.iter_mut().chain(seg_b.iter_mut()).flatten() {
            if rnd() < 0.33 {
                *s = s.map(|p| [p[0] + 120.0, p[1] - 90.0]);
            }
        }
        // Predictions near the truth, off by up to ±20 px (a homography ignores relief), some missing.
        let mut predict = |f: &FeatureSet, offset: [f64; 2]| -> Vec<Option<[f64; 2]>> {
            f.keypoints
                .iter()
                .map(|k| {
                    let p = [
                        k.x + offset[0] + 40.0 * (rnd() - 0.5),
                        k.y + offset[1] + 40.0 * (rnd() - 0.5),
                    ];
                    (rnd() > 0.1).then_some(p)
                })
                .collect()
        };
        let pt_a = predict(&a, shift);
        let pt_b = predict(&b, [-shift[0], -shift[1]]);
        let cfg = MatchConfig::default();
        for (gate, point_px) in [(30.0, 24.0), (4.0, 24.0), (24.0, 4.0)] {
            let points = PointGate {
                a: &pt_a,
                b: &pt_b,
                radius_px: point_px,
            };
            let dense = dense_pairs(&a, &b, &cfg, |_, k, i, fwd| {
                let (s, p) = if fwd {
                    (&seg_a[i], pt_a[i])
                } else {
                    (&seg_b[i], pt_b[i])
                };
                s.as_ref()
                    .is_some_and(|s| segment_dist_sq([k.x, k.y], s) < gate * gate)
                    || p.is_some_and(|p| (p[0] - k.x).powi(2) + (p[1] - k.y).powi(2) < point_px * point_px)
            });
            let sparse = pairs(&match_features_near_segments(
                &a,
                &b,
                &cfg,
                &seg_a,
                &seg_b,
                gate,
                Some(&points),
            ));
            let band_only = pairs(&match_features_near_segments(
                &a, &b, &cfg, &seg_a, &seg_b, gate, None,
            ));
            assert!(
                dense.len() > 50 && dense.len() > band_only.len(),
                "gate {gate}, {point_px}: the union found {} matches, the band alone {}",
                dense.len(),
                band_only.len()
            );
            assert_eq!(sparse, dense, "gate {gate}, {point_px}");
        }
        // No segments: the points alone; no points: the band alone.
        let none = vec![None; a.len()];
        let none_b = vec![None; b.len()];
        let points = PointGate {
            a: &pt_a,
            b: &pt_b,
            radius_px: 24.0,
        };
        let dense = dense_pairs(&a, &b, &cfg, |_, k, i, fwd| {
            let p = if fwd { pt_a[i] } else { pt_b[i] };
            p.is_some_and(|p| (p[0] - k.x).powi(2) + (p[1] - k.y).powi(2) < 24.0 * 24.0)
        });
        assert!(dense.len() > 50, "the points alone found only {}", dense.len());
        let sparse = match_features_near_segments(&a, &b, &cfg, &none, &none_b, 30.0, Some(&points));
        assert_eq!(pairs(&sparse), dense);
        let empty = PointGate {
            a: &[],
            b: &[],
            radius_px: 24.0,
        };
        assert_eq!(
            match_features_near_segments(&a, &b, &cfg, &seg_a, &seg_b, 30.0, Some(&empty)),
            match_features_near_segments(&a, &b, &cfg, &seg_a, &seg_b, 30.0, None)
        );
    }

    #[test]
    fn ratio_and_mutual_checks_reject_ambiguous_matches() {
        let a = set(&[[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]], &[0.0, 10.0, 20.0]);
        // B: a clear twin of a0, two near-equal look-alikes of a1, nothing like a2.
        let b = set(
            &[[0.98, 0.02], [0.0, 0.99], [0.0, 1.01], [-1.0, -1.0]],
            &[0.0, 10.0, 50.0, 90.0],
        );
        let m = match_features(&a, &b, None, &MatchConfig::default());
        assert_eq!(m.iter().map(|m| (m.a, m.b)).collect::<Vec<_>>(), vec![(0, 0)]);
        // With a gate of 15 px around the identity, b2 drops out of a1's candidates and a1 ↔ b1 is accepted.
        let g = Gate {
            homography: Matrix3::identity(),
            radius_px: 15.0,
        };
        let m = match_features(&a, &b, Some(&g), &MatchConfig::default());
        assert!(m.iter().any(|m| (m.a, m.b) == (1, 1)));
    }
}
