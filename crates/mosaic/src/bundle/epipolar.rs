//! Matching and verifying one pair along the epipolar geometry of the current cameras (steps 1–2 of
//! the module documentation): the segment gate, the depth guides of the second pass and the RANSAC on
//! the baseline's direction.

use super::camera::{pixel, to_camera};
use super::solver::Problem;
use super::{BundleConfig, BundleInput};
use crate::features::FeatureSet;
use crate::matching::{PointGate, match_features_near_segments};
use crate::ransac::{Estimator, InlierCount, RansacConfig, UniformSampler, ransac};
use nalgebra::{Matrix3, Vector3};

/// The baseline's direction from two matches; residuals are distances from the epipolar line, px².
pub(super) struct BaselineEstimator {
    /// The current estimate's baseline direction (unit), to fix the sign and bound the angle.
    pub(super) t0: Vector3<f64>,
    pub(super) cos_max: f64,
    /// Camera B's rotation (camera → {W}).
    pub(super) r_b: Matrix3<f64>,
    pub(super) focal: f64,
}

/// A match as two rays in {W} (not normalised) and B's normalised image point.
pub(super) struct RayPair {
    pub(super) ra: Vector3<f64>,
    pub(super) rb: Vector3<f64>,
    pub(super) xb: Vector3<f64>,
}

impl Estimator for BaselineEstimator {
    type Model = Vector3<f64>;
    type Datum = RayPair;
    const SAMPLE_SIZE: usize = 2;

    fn fit(&self, data: &[RayPair], sample: &[usize]) -> Option<Vector3<f64>> {
        let n = |d: &RayPair| d.ra.cross(&d.rb);
        let t = n(&data[sample[0]]).cross(&n(&data[sample[1]]));
        let t = t.try_normalize(1e-12)?;
        let t = if t.dot(&self.t0) < 0.0 { -t } else { t };
        (t.dot(&self.t0) >= self.cos_max).then_some(t)
    }

    fn residuals(&self, t: &Vector3<f64>, data: &[RayPair], out: &mut [f64]) {
        for (o, d) in out.iter_mut().zip(data) {
            let nb = self.r_b.transpose() * t.cross(&d.ra);
            let den = nb.x.hypot(nb.y);
            *o = if den > 1e-15 {
                (self.focal * nb.dot(&d.xb) / den).powi(2)
            } else {
                f64::INFINITY
            };
        }
    }
}

/// The verified matches of one pair: (feature of i, feature of j).
/// Per image, the depths (along the optical axis) of the tie points it sees, binned on one grid of pixel
/// cells: where a feature's match may lie once the first pass has seen the bottom.
#[derive(Debug, Clone, Default)]
pub(super) struct DepthGuides {
    pub(super) cell_px: f64,
    pub(super) cols: usize,
    pub(super) rows: usize,
    /// Per image, per cell, the nearest and farthest tie point's depth (∞, −∞ when none); no images
    /// when guiding is off.
    pub(super) cells: Vec<Vec<[f64; 2]>>,
    pub(super) margin: f64,
}

impl DepthGuides {
    /// The guides from the current points (none when guiding is off).
    pub(super) fn new(prob: &Problem<'_>, cams: &[(Vector3<f64>, Matrix3<f64>)], x: &[Vector3<f64>]) -> Self {
        let cfg = prob.cfg;
        if cfg.guide_radius_px.is_nan() || cfg.guide_radius_px <= 0.0 || x.is_empty() {
            return Self::default();
        }
        // A feature looks in its cell and the 8 around it: with cells of half the radius, what it reads
        // lies within 0.5–1.5 radii of it (1 on average).
        let cell_px = 0.5 * cfg.guide_radius_px;
        let (w, h) = (prob.inp.camera.width as f64, prob.inp.camera.height as f64);
        let (cols, rows) = ((w / cell_px).ceil() as usize, (h / cell_px).ceil() as usize);
        let mut cells = vec![vec![[f64::INFINITY, f64::NEG_INFINITY]; cols * rows]; cams.len()];
        for o in &prob.obs {
            let (c, r) = &cams[o.cam as usize];
            let Some(xc) = to_camera(c, r, &x[o.point as usize]) else {
                continue;
            };
            let (cc, rr) = ((o.uv[0] / cell_px) as usize, (o.uv[1] / cell_px) as usize);
            if o.uv[0] < 0.0 || o.uv[1] < 0.0 || cc >= cols || rr >= rows {
                continue;
            }
            let cell = &mut cells[o.cam as usize][rr * cols + cc];
            *cell = [cell[0].min(xc.z), cell[1].max(xc.z)];
        }
        Self {
            cell_px,
            cols,
            rows,
            cells,
            margin: cfg.guide_margin,
        }
    }

    /// The depths a feature of image `cam` at (u, v) may have: those of the tie points in its cell and
    /// the 8 around, widened by the margin; `None` when none is there (or guiding is off).
    pub(super) fn range(&self, cam: usize, u: f64, v: f64) -> Option<[f64; 2]> {
        let cells = self.cells.get(cam)?;
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (c, r) = ((u / self.cell_px) as usize, (v / self.cell_px) as usize);
        let mut lo_hi = [f64::INFINITY, f64::NEG_INFINITY];
        for rr in r.saturating_sub(1)..(r + 2).min(self.rows) {
            for cc in c.saturating_sub(1)..(c + 2).min(self.cols) {
                let [lo, hi] = cells[rr * self.cols + cc];
                lo_hi = [lo_hi[0].min(lo), lo_hi[1].max(hi)];
            }
        }
        (lo_hi[0] <= lo_hi[1]).then(|| [lo_hi[0] * (1.0 - self.margin), lo_hi[1] * (1.0 + self.margin)])
    }
}

pub(super) fn match_pair(
    inp: &BundleInput<'_>,
    cams: &[(Vector3<f64>, Matrix3<f64>)],
    guides: &DepthGuides,
    (i, j): (usize, usize),
    homography: Option<&Matrix3<f64>>,
    threshold_px: f64,
    cfg: &BundleConfig,
) -> Vec<(u32, u32)> {
    let ((ci, ri), (cj, rj)) = (cams[i], cams[j]);
    let base = cj - ci;
    if base.norm() < cfg.min_baseline_m {
        return Vec::new();
    }
    let k_inv = inp.k.try_inverse().unwrap_or_else(Matrix3::identity);
    let (fa, fb) = (inp.features[i], inp.features[j]);
    let norm = |u: f64, v: f64| k_inv * Vector3::new(u, v, 1.0);
    let zmax = |a: f64| cfg.max_range_factor * if a.is_finite() { a } else { 1.0 };
    // Each feature's epipolar segment in the other image: its ray between the depths it may have (the
    // whole range, or what the tie points around it say).
    let segments = |f: &FeatureSet, (c0, r0): (Vector3<f64>, Matrix3<f64>), (c1, r1), z1: f64, cam: usize| {
        f.keypoints
            .iter()
            .map(|kp| {
                let d = r0 * norm(kp.x, kp.y);
                let range = guides.range(cam, kp.x, kp.y).unwrap_or([cfg.min_range_m, z1]);
                let ends = range.map(|z| to_camera(&c1, &r1, &(c0 + z * d)).map(|xc| pixel(&inp.k, &xc)));
                match ends {
                    [Some(a), Some(b)] => Some([a, b]),
                    _ => None,
                }
            })
            .collect::<Vec<_>>()
    };
    let seg_a = segments(fa, (ci, ri), (cj, rj), zmax(inp.cameras[i].altitude_m), i);
    let seg_b = segments(fb, (cj, rj), (ci, ri), zmax(inp.cameras[j].altitude_m), j);
    // Where the registration's homography (and its inverse) sends each feature; none without one.
    let h_gate = cfg.homography_gate_px;
    let transfer = |h: &Matrix3<f64>, f: &FeatureSet| -> Vec<Option<[f64; 2]>> {
        f.keypoints
            .iter()
            .map(|kp| {
                let p = h * Vector3::new(kp.x, kp.y, 1.0);
                (p.z.abs() > 1e-12).then(|| [p.x / p.z, p.y / p.z])
            })
            .collect()
    };
    let (h_a, h_b) = match homography
        .filter(|_| h_gate > 0.0)
        .and_then(|h| Some((h, h.try_inverse()?)))
    {
        Some((h, h_inv)) => (transfer(h, fa), transfer(&h_inv, fb)),
        None => (Vec::new(), Vec::new()),
    };
    // The band or the homography's transfer: candidates from a grid of the keypoints near either.
    let points = PointGate {
        a: &h_a,
        b: &h_b,
        radius_px: h_gate,
    };
    let matches =
        match_features_near_segments(fa, fb, &cfg.matching, &seg_a, &seg_b, cfg.gate_px, Some(&points));
    verify_pair(inp, (i, j), (ri, rj), base, &matches, threshold_px, cfg)
}

/// The candidate matches of a pair that the baseline's RANSAC verifies (rotations fixed), when enough.
pub(super) fn verify_pair(
    inp: &BundleInput<'_>,
    (i, j): (usize, usize),
    (ri, rj): (Matrix3<f64>, Matrix3<f64>),
    base: Vector3<f64>,
    matches: &[crate::matching::Match],
    threshold_px: f64,
    cfg: &BundleConfig,
) -> Vec<(u32, u32)> {
    let (fa, fb) = (inp.features[i], inp.features[j]);
    let k_inv = inp.k.try_inverse().unwrap_or_else(Matrix3::identity);
    let norm = |u: f64, v: f64| k_inv * Vector3::new(u, v, 1.0);
    if matches.len() < cfg.min_pair_inliers {
        return Vec::new();
    }
    let data: Vec<RayPair> = matches
        .iter()
        .map(|m| {
            let (ka, kb) = (&fa.keypoints[m.a], &fb.keypoints[m.b]);
            let xb = norm(kb.x, kb.y);
            RayPair {
                ra: ri * norm(ka.x, ka.y),
                rb: rj * xb,
                xb,
            }
        })
        .collect();
    let est = BaselineEstimator {
        t0: base.normalize(),
        cos_max: cfg.max_baseline_angle_deg.to_radians().cos(),
        r_b: rj,
        focal: 0.5 * (inp.k[(0, 0)] + inp.k[(1, 1)]),
    };
    let consensus = InlierCount {
        threshold_sq: threshold_px.powi(2),
    };
    let rc = RansacConfig {
        max_iterations: cfg.ransac_max_iterations,
        min_iterations: 30,
        confidence: 0.999,
    };
    let mut sampler = UniformSampler::new(inp.seed ^ ((i as u64) << 32 | j as u64));
    let Some(res) = ransac(&est, &consensus, &mut sampler, &data, &rc) else {
        return Vec::new();
    };
    if res.inlier_count < cfg.min_pair_inliers {
        return Vec::new();
    }
    let inl = res.inliers;
    matches
        .iter()
        .zip(&inl)
        .filter(|(_, ok)| **ok)
        .map(|(m, _)| (m.a as u32, m.b as u32))
        .collect()
}
