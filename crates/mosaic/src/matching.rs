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
#[serde(default)]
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
    let sq_norm = |d: &Descriptor| d.iter().map(|v| v * v).sum::<f32>();
    let (a2, b2): (Vec<f32>, Vec<f32>) = (
        a.descriptors.iter().map(sq_norm).collect(),
        b.descriptors.iter().map(sq_norm).collect(),
    );
    let bm = MatRef::from_column_major_slice(b.descriptors.as_flattened(), 64, nb);
    let mut dots = vec![0.0f32; nb * BLOCK.min(na)];
    // Forward: (index in B, best², second²) per feature of A; backward: the nearest A of each B.
    let mut forward: Vec<Option<(usize, f32, f32)>> = vec![None; na];
    let mut col_best = vec![(f32::INFINITY, usize::MAX); nb];
    for start in (0..na).step_by(BLOCK) {
        let len = BLOCK.min(na - start);
        let am = MatRef::from_column_major_slice(a.descriptors[start..start + len].as_flattened(), 64, len);
        let dst = MatMut::from_column_major_slice_mut(&mut dots[..nb * len], nb, len);
        matmul(dst, Accum::Replace, bm.transpose(), am, 1.0f32, Par::Seq);
        for (j, col) in dots[..nb * len].chunks_exact(nb).enumerate() {
            let ia = start + j;
            let ka = &a.keypoints[ia];
            let (mut best, mut second, mut idx) = (f32::INFINITY, f32::INFINITY, usize::MAX);
            for (k, kb) in b.keypoints.iter().enumerate() {
                if kb.laplacian_positive != ka.laplacian_positive {
                    continue;
                }
                let d2 = (a2[ia] + b2[k] - 2.0 * col[k]).max(0.0);
                // A candidate that can change neither A's two nearest nor B's nearest needs no gate:
                // the gate (an epipolar segment's distance for the bundle adjustment) costs more than
                // the distance, and most candidates are far in descriptor space.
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
    let mut out = Vec::new();
    for (ia, f) in forward.into_iter().enumerate() {
        let Some((ib, best, second)) = f else { continue };
        // A lone candidate inside the gate has no second neighbour: accept it only if it is close in
        // absolute terms (0.25 ≈ the distance below which SURF matches are almost always right).
        let pass = if second.is_finite() {
            best < ratio2 * second
        } else {
            best < 0.25 * 0.25
        };
        if !pass || (cfg.mutual && col_best[ib].1 != ia) {
            continue;
        }
        out.push(Match {
            a: ia,
            b: ib,
            distance: best.sqrt(),
        });
    }
    out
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
