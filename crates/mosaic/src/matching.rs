//! Descriptor matching (§5.1, step 3: "registration based on the Euclidean distance between descriptors"):
//! nearest neighbour with Lowe's ratio test and a mutual (cross) check, optionally gated by a predicted
//! homography.
//!
//! Key decision: brute force with early exit, not a k-d tree. With ≤ ~1000 features of 64 dimensions a k-d
//! tree degenerates towards a linear scan anyway (the curse of dimension), while the brute-force inner loop
//! is a contiguous, branch-light dot product the compiler vectorises; the partial-distance early exit and the
//! Laplacian-sign test skip most of the work. The gate (a predicted position from the navigation or the
//! current alignment, within a radius) is what makes matching robust on the low-texture, repetitive
//! bottoms of turbid water: it removes the distant look-alikes before the ratio test sees them.

use crate::features::{Descriptor, FeatureSet};
use crate::homography::apply;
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

/// Squared distance, abandoning once it exceeds `bound` (checked every 16 dimensions).
#[inline]
fn dist2_bounded(x: &Descriptor, y: &Descriptor, bound: f32) -> f32 {
    let mut s = 0.0f32;
    for (cx, cy) in x.chunks_exact(16).zip(y.chunks_exact(16)) {
        let mut part = 0.0f32;
        for k in 0..16 {
            let d = cx[k] - cy[k];
            part += d * d;
        }
        s += part;
        if s > bound {
            return s;
        }
    }
    s
}

/// Nearest and second-nearest squared distances of `d` among `candidates` of `set` with the same Laplacian
/// sign; returns (index, best², second²).
fn nearest_two(
    d: &Descriptor,
    sign: bool,
    set: &FeatureSet,
    allowed: &mut dyn FnMut(usize) -> bool,
) -> Option<(usize, f32, f32)> {
    let (mut best, mut second, mut idx) = (f32::INFINITY, f32::INFINITY, usize::MAX);
    for (k, (kp, e)) in set.keypoints.iter().zip(&set.descriptors).enumerate() {
        if kp.laplacian_positive != sign || !allowed(k) {
            continue;
        }
        let s = dist2_bounded(d, e, second);
        if s < best {
            second = best;
            best = s;
            idx = k;
        } else if s < second {
            second = s;
        }
    }
    (idx != usize::MAX).then_some((idx, best, second))
}

/// Matches A's features to B's.
pub fn match_features(a: &FeatureSet, b: &FeatureSet, gate: Option<&Gate>, cfg: &MatchConfig) -> Vec<Match> {
    let ratio2 = cfg.ratio * cfg.ratio;
    let predicted: Vec<[f64; 2]> = match gate {
        Some(g) => a
            .keypoints
            .iter()
            .map(|k| apply(&g.homography, [k.x, k.y]))
            .collect(),
        None => Vec::new(),
    };
    let r2 = gate.map_or(f64::INFINITY, |g| g.radius_px * g.radius_px);
    let inv = gate.and_then(|g| g.homography.try_inverse());
    let mut out = Vec::new();
    for (ia, (ka, da)) in a.keypoints.iter().zip(&a.descriptors).enumerate() {
        let mut allowed = |k: usize| {
            gate.is_none() || {
                let (p, q) = (predicted[ia], &b.keypoints[k]);
                (p[0] - q.x).powi(2) + (p[1] - q.y).powi(2) < r2
            }
        };
        let Some((ib, best, second)) = nearest_two(da, ka.laplacian_positive, b, &mut allowed) else {
            continue;
        };
        // A lone candidate inside the gate has no second neighbour: accept it only if it is close in
        // absolute terms (0.25 ≈ the distance below which SURF matches are almost always right).
        let pass = if second.is_finite() {
            best < ratio2 * second
        } else {
            best < 0.25 * 0.25
        };
        if !pass {
            continue;
        }
        if cfg.mutual {
            let kb = &b.keypoints[ib];
            let pb = inv.map(|h| apply(&h, [kb.x, kb.y]));
            let mut back = |k: usize| {
                pb.is_none_or(|p| {
                    let q = &a.keypoints[k];
                    (p[0] - q.x).powi(2) + (p[1] - q.y).powi(2) < r2
                })
            };
            match nearest_two(&b.descriptors[ib], kb.laplacian_positive, a, &mut back) {
                Some((ja, _, _)) if ja == ia => {}
                _ => continue,
            }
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
