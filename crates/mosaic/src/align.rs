//! Global alignment (§5.3, eq. 13): every image's transform to {W} is adjusted at once so that matched points
//! agree across all accepted pairs, while a navigation prior per image keeps the mosaic anchored in {W}.
//!
//! Parametrisation: image i maps its normalised camera coordinates (x_n, y_n) = ((u−c_x)/f_x, (v−c_y)/f_y) to
//! {W} by `S_i · D_i`, where `S_i` is the navigation's similarity (position, yaw, altitude; fixed) and
//! `D_i = I + Δ_i` a full homography (8 parameters, d₃₃ = 1) near the identity.
//!
//! Key decision: a full homography per image, as the paper does (homographies to the mosaic frame, Ferrer et
//! al. 2007), not a similarity. The vehicle is only passively stable in roll and pitch, and a camera tilted by
//! a few degrees over a plane gives a projective map that no similarity can follow: forcing similarities leaves
//! several pixels of residual at the image edges, exactly where the seams are. What a free homography would
//! otherwise do — drift in scale and shear along a long chain — is held by the prior: the terms of `D_i` are
//! split into translation (σ north/east of the navigation), rotation (σ yaw), scale (σ of the altimeter),
//! affine distortion and perspective (small σ: a downward camera over a near-flat bottom), each weighted by its
//! own uncertainty. Parametrising the *correction* to the navigation keeps every unknown O(1) and the problem
//! well conditioned for dives of any extent.
//!
//! The cost is eq. 13 read as the symmetric transfer error in pixels between the two images of each
//! correspondence, ‖x_i − π(D_i⁻¹ S_i⁻¹ S_j D_j x_j)‖² + ‖x_j − π(D_j⁻¹ S_j⁻¹ S_i D_i x_i)‖² (image space, so
//! that shrinking the mosaic does not lower it), under Huber's loss, plus the whitened prior. It is minimised by
//! Levenberg–Marquardt whose normal equations are block-sparse (one 8×8 block per image and per pair) and are
//! solved by faer's sparse Cholesky (supernodal/simplicial chosen by faer), so the cost of a step grows with
//! the number of pairs, not with the square of the images.

use crate::MosaicError;
use crate::homography::{Correspondence, project_with_jacobian, unit};
use faer::Side;
use faer::sparse::{SparseColMat, Triplet};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Weights and limits of the global alignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlignConfig {
    /// Standard deviation of a correspondence's position, pixels.
    pub sigma_px: f64,
    /// Huber threshold on a correspondence's transfer error, pixels.
    pub huber_px: f64,
    /// Relative standard deviation of the altitude (scale) prior.
    pub sigma_scale_rel: f64,
    /// Standard deviation of the affine-distortion terms of `D_i` (dimensionless).
    pub sigma_affine: f64,
    /// Standard deviation of the perspective terms of `D_i` (normalised coordinates⁻¹; ≈ tan of the tilt).
    pub sigma_perspective: f64,
    /// The scale, affine and perspective σ above hold for an image with this many correspondences (over all
    /// its pairs); an image with more has them shrunk by √(count / this) (0: never). On the flown demo dive
    /// (150 points a pair, ~6 pairs an image) 100 halved the residual against the truth orthophoto. The pixel data's error is not independent
    /// per correspondence: relief parallax bends every homography of a pair the same way, so more points do
    /// not make a bent homography more right, and without this the sheer number of points overrides the
    /// altimeter and the level camera.
    pub prior_reference_points: f64,
    /// Standard deviation of the navigation's displacement between consecutive images, as a fraction of
    /// that displacement (dead reckoning: the error between two images a second apart is far below the
    /// absolute σ); 0 leaves consecutive images tied only by their absolute priors.
    pub odometry_sigma_rel: f64,
    /// … but at least this, metres.
    pub odometry_sigma_min_m: f64,
    /// Levenberg–Marquardt iterations, at most.
    pub max_iterations: usize,
    /// Stop when the relative cost decrease falls below this.
    pub tolerance: f64,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self {
            sigma_px: 0.5,
            huber_px: 2.0,
            sigma_scale_rel: 0.02,
            sigma_affine: 0.01,
            sigma_perspective: 0.05,
            prior_reference_points: 100.0,
            odometry_sigma_rel: 0.0,
            odometry_sigma_min_m: 0.002,
            max_iterations: 50,
            tolerance: 1e-10,
        }
    }
}

/// The navigation prior of one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavPrior {
    /// Normalised camera coordinates → {W} (north, east), the similarity of the navigation.
    pub similarity: Matrix3<f64>,
    /// Standard deviation of the camera centre's north, metres.
    pub sigma_north_m: f64,
    /// Standard deviation of the camera centre's east, metres.
    pub sigma_east_m: f64,
    /// Standard deviation of the yaw, radians.
    pub sigma_yaw_rad: f64,
}

/// The correspondences of one accepted pair, in normalised camera coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct PairConstraint {
    /// First image.
    pub i: usize,
    /// Second image.
    pub j: usize,
    /// `a` in image i, `b` in image j, normalised camera coordinates.
    pub points: Vec<Correspondence>,
}

/// The solution.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignResult {
    /// Per image, normalised camera coordinates → {W}: `S_i · D_i`.
    pub world_from_normalised: Vec<Matrix3<f64>>,
    /// Levenberg–Marquardt iterations run.
    pub iterations: usize,
    /// Per pair, RMS symmetric transfer error after alignment, pixels (one per [`PairConstraint`]).
    pub pair_rms_px: Vec<f64>,
    /// RMS transfer error over all correspondences, pixels.
    pub rms_px: f64,
    /// Largest transfer error of any correspondence, pixels.
    pub max_px: f64,
    /// RMS of the whitened prior residuals (≈ 1 when the navigation's σ are honest).
    pub prior_rms: f64,
}

const P: usize = 8;

/// D = I + Δ from the 8 parameters (row-major entries but d₃₃).
fn delta_matrix(p: &[f64]) -> Matrix3<f64> {
    Matrix3::new(1.0 + p[0], p[1], p[2], p[3], 1.0 + p[4], p[5], p[6], p[7], 1.0)
}

/// The prior's residual rows (whitened) as a constant 8×8 matrix Pm with r = Pm · p (rows past 7 unused).
fn prior_matrix(prior: &NavPrior, cfg: &AlignConfig) -> SMatrix<f64, 8, 8> {
    let l = prior.similarity.fixed_view::<2, 2>(0, 0);
    let scale = (l.determinant().abs()).sqrt().max(1e-12);
    let mut m = SMatrix::<f64, 8, 8>::zeros();
    // Camera centre's offset in {W} = L · (p2, p5).
    let (sn, se) = (prior.sigma_north_m.max(1e-9), prior.sigma_east_m.max(1e-9));
    m[(0, 2)] = l[(0, 0)] / sn;
    m[(0, 5)] = l[(0, 1)] / sn;
    m[(1, 2)] = l[(1, 0)] / se;
    m[(1, 5)] = l[(1, 1)] / se;
    // Rotation (c − b)/2 and scale (a + d)/2 of the linear part, relative to the navigation.
    let sy = prior.sigma_yaw_rad.max(1e-9);
    m[(2, 3)] = 0.5 / sy;
    m[(2, 1)] = -0.5 / sy;
    let ss = cfg.sigma_scale_rel.max(1e-9);
    m[(3, 0)] = 0.5 / ss;
    m[(3, 4)] = 0.5 / ss;
    let sa = cfg.sigma_affine.max(1e-9);
    m[(4, 0)] = 0.5 / sa;
    m[(4, 4)] = -0.5 / sa;
    m[(5, 1)] = 0.5 / sa;
    m[(5, 3)] = 0.5 / sa;
    let sp = cfg.sigma_perspective.max(1e-9);
    m[(6, 6)] = 1.0 / sp;
    m[(7, 7)] = 1.0 / sp;
    let _ = scale;
    m
}

/// The residuals of every correspondence of one pair (no Jacobians): `eval_corr` over `pc.points`.
fn pair_residuals<'a>(
    d: &'a [Matrix3<f64>],
    dinv: &'a [Matrix3<f64>],
    pc: &'a PairConstraint,
    t: &'a Matrix3<f64>,
    t_inv: &'a Matrix3<f64>,
    f: f64,
) -> impl Iterator<Item = SVector<f64, 4>> + 'a {
    pc.points
        .iter()
        .map(move |c| eval_corr(&d[pc.i], &d[pc.j], &dinv[pc.i], &dinv[pc.j], t, t_inv, c, f, None))
}

/// Per-correspondence evaluation: the two transfer residuals (pixels, 4 numbers) and optionally their
/// Jacobians with respect to p_i and p_j.
#[allow(clippy::too_many_arguments)]
fn eval_corr(
    d_i: &Matrix3<f64>,
    d_j: &Matrix3<f64>,
    d_i_inv: &Matrix3<f64>,
    d_j_inv: &Matrix3<f64>,
    t: &Matrix3<f64>,
    t_inv: &Matrix3<f64>,
    c: &Correspondence,
    f: f64,
    jac: Option<(&mut SMatrix<f64, 4, 8>, &mut SMatrix<f64, 4, 8>)>,
) -> SVector<f64, 4> {
    let m = d_i_inv * t * d_j; // j → i
    let n = d_j_inv * t_inv * d_i; // i → j
    let xj = Vector3::new(c.b[0], c.b[1], 1.0);
    let xi = Vector3::new(c.a[0], c.a[1], 1.0);
    let (pi, jm) = project_with_jacobian(&m, &xj);
    let (pj, jn) = project_with_jacobian(&n, &xi);
    let r = SVector::<f64, 4>::from([
        f * (c.a[0] - pi[0]),
        f * (c.a[1] - pi[1]),
        f * (c.b[0] - pj[0]),
        f * (c.b[1] - pj[1]),
    ]);
    if let Some((ji, jj)) = jac {
        let a_m = d_i_inv * t; // dM/dp_j = A E_k
        let b_n = d_j_inv * t_inv; // dN/dp_i = B E_k
        for k in 0..P {
            let e = unit(k);
            let dm_dj = crate::homography::flat(&(a_m * e));
            let dm_di = crate::homography::flat(&(-(d_i_inv * e * m)));
            let dn_di = crate::homography::flat(&(b_n * e));
            let dn_dj = crate::homography::flat(&(-(d_j_inv * e * n)));
            let (a1, a2) = (jm * dm_di, jm * dm_dj);
            let (b1, b2) = (jn * dn_di, jn * dn_dj);
            ji[(0, k)] = -f * a1[0];
            ji[(1, k)] = -f * a1[1];
            ji[(2, k)] = -f * b1[0];
            ji[(3, k)] = -f * b1[1];
            jj[(0, k)] = -f * a2[0];
            jj[(1, k)] = -f * a2[1];
            jj[(2, k)] = -f * b2[0];
            jj[(3, k)] = -f * b2[1];
        }
    }
    r
}

#[inline]
fn huber_weight(norm: f64, delta: f64) -> f64 {
    if norm <= delta { 1.0 } else { delta / norm }
}

#[inline]
fn huber_cost(norm: f64, delta: f64) -> f64 {
    if norm <= delta {
        0.5 * norm * norm
    } else {
        delta * (norm - 0.5 * delta)
    }
}

/// One pair's contribution to the normal equations: its diagonal blocks, the off-diagonal block and the
/// gradients.
#[derive(Default)]
struct PairBlocks {
    hii: SMatrix<f64, 8, 8>,
    hij: SMatrix<f64, 8, 8>,
    hjj: SMatrix<f64, 8, 8>,
    gi: SVector<f64, 8>,
    gj: SVector<f64, 8>,
}

/// The navigation's displacement between consecutive images i, i+1, whitened: r = A_i p_i + A_j p_j − 0
/// (linear: the camera centre of image k moves by L_k (p₂, p₅) from the navigation's).
struct Odometry {
    i: usize,
    j: usize,
    a_i: SMatrix<f64, 2, 8>,
    a_j: SMatrix<f64, 2, 8>,
}

fn odometry_terms(priors: &[NavPrior], cfg: &AlignConfig) -> Vec<Odometry> {
    if cfg.odometry_sigma_rel <= 0.0 {
        return Vec::new();
    }
    priors
        .windows(2)
        .enumerate()
        .map(|(i, w)| {
            let (si, sj) = (&w[0].similarity, &w[1].similarity);
            let dist = (sj[(0, 2)] / sj[(2, 2)] - si[(0, 2)] / si[(2, 2)])
                .hypot(sj[(1, 2)] / sj[(2, 2)] - si[(1, 2)] / si[(2, 2)]);
            let sigma = (cfg.odometry_sigma_rel * dist)
                .max(cfg.odometry_sigma_min_m)
                .max(1e-9);
            let block = |s: &Matrix3<f64>, sign: f64| {
                let mut a = SMatrix::<f64, 2, 8>::zeros();
                for r in 0..2 {
                    a[(r, 2)] = sign * s[(r, 0)] / sigma;
                    a[(r, 5)] = sign * s[(r, 1)] / sigma;
                }
                a
            };
            Odometry {
                i,
                j: i + 1,
                a_i: block(si, -1.0),
                a_j: block(sj, 1.0),
            }
        })
        .collect()
}

impl Odometry {
    fn residual(&self, p: &[f64]) -> SVector<f64, 2> {
        self.a_i * SVector::<f64, 8>::from_column_slice(&p[P * self.i..P * self.i + P])
            + self.a_j * SVector::<f64, 8>::from_column_slice(&p[P * self.j..P * self.j + P])
    }
}

struct Problem<'a> {
    priors: &'a [NavPrior],
    pairs: &'a [PairConstraint],
    t: Vec<(Matrix3<f64>, Matrix3<f64>)>,
    prior_m: Vec<SMatrix<f64, 8, 8>>,
    odometry: Vec<Odometry>,
    f: f64,
    cfg: &'a AlignConfig,
}

impl Problem<'_> {
    fn cost(&self, p: &[f64]) -> f64 {
        let n = self.priors.len();
        let d: Vec<Matrix3<f64>> = (0..n).map(|i| delta_matrix(&p[P * i..P * i + P])).collect();
        let Some(dinv) = d.iter().map(|m| m.try_inverse()).collect::<Option<Vec<_>>>() else {
            return f64::INFINITY;
        };
        let delta = self.cfg.huber_px / self.cfg.sigma_px;
        // Per pair in parallel, summed in pair order so that the result does not depend on the threads.
        let per_pair: Vec<f64> = self
            .pairs
            .par_iter()
            .zip(&self.t)
            .map(|(pc, (t, ti))| {
                let mut c = 0.0;
                for r in pair_residuals(&d, &dinv, pc, t, ti, self.f) {
                    let r = r / self.cfg.sigma_px;
                    c += huber_cost(r.fixed_rows::<2>(0).norm(), delta)
                        + huber_cost(r.fixed_rows::<2>(2).norm(), delta);
                }
                c
            })
            .collect();
        let mut c: f64 = per_pair.iter().sum();
        for i in 0..n {
            let r = self.prior_m[i] * SVector::<f64, 8>::from_column_slice(&p[P * i..P * i + P]);
            c += 0.5 * r.norm_squared();
        }
        for o in &self.odometry {
            c += 0.5 * o.residual(p).norm_squared();
        }
        if c.is_finite() { c } else { f64::INFINITY }
    }
}

/// Aligns all images. `focal_px` converts normalised residuals to pixels (the camera's mean focal length).
pub fn align(
    priors: &[NavPrior],
    pairs: &[PairConstraint],
    focal_px: f64,
    cfg: &AlignConfig,
) -> Result<AlignResult, MosaicError> {
    let n = priors.len();
    if n == 0 {
        return Err(MosaicError::BadInput("no images to align".into()));
    }
    let mut t = Vec::with_capacity(pairs.len());
    for pc in pairs {
        if pc.i >= n || pc.j >= n || pc.i == pc.j {
            return Err(MosaicError::BadInput(format!(
                "pair ({}, {}) names an image outside 0..{n}",
                pc.i, pc.j
            )));
        }
        let si_inv = priors[pc.i].similarity.try_inverse().ok_or_else(|| {
            MosaicError::BadInput(format!(
                "navigation similarity of image {} is singular (altitude 0?)",
                pc.i
            ))
        })?;
        let m = si_inv * priors[pc.j].similarity;
        let mi = m
            .try_inverse()
            .ok_or_else(|| MosaicError::BadInput(format!("image {} has a singular prior", pc.j)))?;
        t.push((m, mi));
    }
    let mut points_of = vec![0usize; n];
    for pc in pairs {
        points_of[pc.i] += pc.points.len();
        points_of[pc.j] += pc.points.len();
    }
    let prior_m = priors
        .iter()
        .zip(&points_of)
        .map(|(p, &count)| {
            let mut m = prior_matrix(p, cfg);
            if cfg.prior_reference_points > 0.0 {
                let w = (count as f64 / cfg.prior_reference_points).max(1.0).sqrt();
                // Rows 3.. are the scale, affine and perspective terms; position and yaw stay the
                // navigation's.
                for r in 3..8 {
                    for c in 0..P {
                        m[(r, c)] *= w;
                    }
                }
            }
            m
        })
        .collect();
    let prob = Problem {
        priors,
        pairs,
        t,
        prior_m,
        odometry: odometry_terms(priors, cfg),
        f: focal_px,
        cfg,
    };
    let dim = P * n;
    let mut p = vec![0.0; dim];
    let mut cost = prob.cost(&p);
    let mut lambda = 1e-4;
    let mut iterations = 0;
    let delta = cfg.huber_px / cfg.sigma_px;
    // Block storage: diagonal blocks per image, one off-diagonal block per pair.
    let mut diag = vec![SMatrix::<f64, 8, 8>::zeros(); n];
    let mut off = vec![SMatrix::<f64, 8, 8>::zeros(); pairs.len()];
    let mut odo_off = vec![SMatrix::<f64, 8, 8>::zeros(); prob.odometry.len()];
    let mut g = vec![0.0; dim];
    let mut triplets: Vec<Triplet<usize, usize, f64>> = Vec::with_capacity(36 * n + 64 * pairs.len());
    while iterations < cfg.max_iterations {
        iterations += 1;
        let d: Vec<Matrix3<f64>> = (0..n).map(|i| delta_matrix(&p[P * i..P * i + P])).collect();
        let dinv: Vec<Matrix3<f64>> = d
            .iter()
            .map(|m| m.try_inverse().unwrap_or_else(Matrix3::identity))
            .collect();
        diag.iter_mut().for_each(|b| b.fill(0.0));
        off.iter_mut().for_each(|b| b.fill(0.0));
        g.iter_mut().for_each(|v| *v = 0.0);
        // The blocks of every pair in parallel (the bulk of a step), then added up in pair order.
        let blocks: Vec<PairBlocks> = pairs
            .par_iter()
            .zip(&prob.t)
            .map(|(pc, (tm, ti))| {
                let (mut ji, mut jj) = (SMatrix::<f64, 4, 8>::zeros(), SMatrix::<f64, 4, 8>::zeros());
                let mut b = PairBlocks::default();
                for corr in &pc.points {
                    let r = eval_corr(
                        &d[pc.i],
                        &d[pc.j],
                        &dinv[pc.i],
                        &dinv[pc.j],
                        tm,
                        ti,
                        corr,
                        prob.f,
                        Some((&mut ji, &mut jj)),
                    ) / cfg.sigma_px;
                    let w1 = huber_weight(r.fixed_rows::<2>(0).norm(), delta);
                    let w2 = huber_weight(r.fixed_rows::<2>(2).norm(), delta);
                    let w = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::<f64, 4>::from([w1, w1, w2, w2]))
                        / (cfg.sigma_px * cfg.sigma_px);
                    let wji = w * ji;
                    let wjj = w * jj;
                    b.hii += ji.transpose() * wji;
                    b.hij += ji.transpose() * wjj;
                    b.hjj += jj.transpose() * wjj;
                    let rr = r * cfg.sigma_px;
                    b.gi += wji.transpose() * rr;
                    b.gj += wjj.transpose() * rr;
                }
                b
            })
            .collect();
        for (k, (pc, b)) in pairs.iter().zip(&blocks).enumerate() {
            diag[pc.i] += b.hii;
            diag[pc.j] += b.hjj;
            off[k] = b.hij;
            for q in 0..P {
                g[P * pc.i + q] += b.gi[q];
                g[P * pc.j + q] += b.gj[q];
            }
        }
        for i in 0..n {
            let pm = &prob.prior_m[i];
            diag[i] += pm.transpose() * pm;
            let gp = pm.transpose() * (pm * SVector::<f64, 8>::from_column_slice(&p[P * i..P * i + P]));
            for q in 0..P {
                g[P * i + q] += gp[q];
            }
        }
        for (o, blk) in prob.odometry.iter().zip(odo_off.iter_mut()) {
            diag[o.i] += o.a_i.transpose() * o.a_i;
            diag[o.j] += o.a_j.transpose() * o.a_j;
            *blk = o.a_i.transpose() * o.a_j;
            let r = o.residual(&p);
            let (gi, gj) = (o.a_i.transpose() * r, o.a_j.transpose() * r);
            for q in 0..P {
                g[P * o.i + q] += gi[q];
                g[P * o.j + q] += gj[q];
            }
        }
        let grad_norm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        if grad_norm < 1e-12 {
            break;
        }
        let mut accepted = false;
        for _ in 0..10 {
            triplets.clear();
            for (i, b) in diag.iter().enumerate() {
                for r in 0..P {
                    for c in 0..=r {
                        let v = if r == c {
                            b[(r, c)] * (1.0 + lambda) + 1e-12
                        } else {
                            b[(r, c)]
                        };
                        triplets.push(Triplet::new(P * i + r, P * i + c, v));
                    }
                }
            }
            for (k, pc) in pairs.iter().enumerate() {
                // Lower triangle: row block max(i, j), column block min(i, j).
                let (lo, hi, blk) = if pc.i < pc.j {
                    (pc.i, pc.j, off[k].transpose())
                } else {
                    (pc.j, pc.i, off[k])
                };
                for r in 0..P {
                    for c in 0..P {
                        triplets.push(Triplet::new(P * hi + r, P * lo + c, blk[(r, c)]));
                    }
                }
            }
            // Odometry blocks (i < j = i + 1): row block j, column block i; duplicates with a pair's block
            // are summed by the triplet assembly.
            for (o, blk) in prob.odometry.iter().zip(&odo_off) {
                let t = blk.transpose();
                for r in 0..P {
                    for c in 0..P {
                        triplets.push(Triplet::new(P * o.j + r, P * o.i + c, t[(r, c)]));
                    }
                }
            }
            let a = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &triplets)
                .map_err(|e| MosaicError::Alignment(format!("{e:?}")))?;
            let step = match a.sp_cholesky(Side::Lower) {
                Ok(llt) => {
                    use faer::linalg::solvers::Solve;
                    let rhs = faer::Col::<f64>::from_fn(dim, |k| -g[k]);
                    llt.solve(&rhs)
                }
                Err(_) => {
                    lambda *= 10.0;
                    continue;
                }
            };
            let cand: Vec<f64> = (0..dim).map(|k| p[k] + step[k]).collect();
            let c1 = prob.cost(&cand);
            if c1 < cost {
                let rel = (cost - c1) / cost.max(1e-300);
                p = cand;
                cost = c1;
                lambda = (lambda * 0.2).max(1e-12);
                accepted = rel > cfg.tolerance;
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    // Statistics.
    let d: Vec<Matrix3<f64>> = (0..n).map(|i| delta_matrix(&p[P * i..P * i + P])).collect();
    let dinv: Vec<Matrix3<f64>> = d
        .iter()
        .map(|m| m.try_inverse().unwrap_or_else(Matrix3::identity))
        .collect();
    let (mut sum2, mut count, mut max_px) = (0.0, 0usize, 0.0f64);
    let mut pair_rms_px = Vec::with_capacity(pairs.len());
    for (k, pc) in pairs.iter().enumerate() {
        let (tm, ti) = &prob.t[k];
        let mut s2 = 0.0;
        for r in pair_residuals(&d, &dinv, pc, tm, ti, prob.f) {
            let (e1, e2) = (
                r.fixed_rows::<2>(0).norm_squared(),
                r.fixed_rows::<2>(2).norm_squared(),
            );
            s2 += e1 + e2;
            max_px = max_px.max(e1.sqrt()).max(e2.sqrt());
        }
        let m = 2 * pc.points.len();
        pair_rms_px.push(if m > 0 { (s2 / m as f64).sqrt() } else { 0.0 });
        sum2 += s2;
        count += m;
    }
    let prior2: f64 = (0..n)
        .map(|i| {
            (prob.prior_m[i] * SVector::<f64, 8>::from_column_slice(&p[P * i..P * i + P])).norm_squared()
        })
        .sum();
    Ok(AlignResult {
        world_from_normalised: (0..n).map(|i| priors[i].similarity * d[i]).collect(),
        iterations,
        pair_rms_px,
        rms_px: if count > 0 {
            (sum2 / count as f64).sqrt()
        } else {
            0.0
        },
        max_px,
        prior_rms: (prior2 / (8 * n) as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim(n: f64, e: f64, yaw: f64, a: f64) -> Matrix3<f64> {
        let (c, s) = (yaw.cos(), yaw.sin());
        // p_V = a (−y_n, x_n); world = R(yaw) p_V + (n, e)
        Matrix3::new(-a * s, -a * c, n, a * c, -a * s, e, 0.0, 0.0, 1.0)
    }

    #[test]
    fn three_images_in_a_chain_are_pulled_onto_the_image_truth_and_keep_the_prior_mean() {
        // Truth: images 0.3 m apart north at 1 m altitude; the navigation says image 1 is 2 cm east.
        let truth = [
            sim(0.0, 0.0, 0.0, 1.0),
            sim(0.3, 0.0, 0.0, 1.0),
            sim(0.6, 0.0, 0.0, 1.0),
        ];
        let nav = [
            sim(0.0, 0.0, 0.0, 1.0),
            sim(0.3, 0.02, 0.0, 1.0),
            sim(0.6, 0.0, 0.0, 1.0),
        ];
        let priors: Vec<NavPrior> = nav
            .iter()
            .map(|s| NavPrior {
                similarity: *s,
                sigma_north_m: 0.05,
                sigma_east_m: 0.05,
                sigma_yaw_rad: 0.02,
            })
            .collect();
        let mut pairs = Vec::new();
        for (i, j) in [(0usize, 1usize), (1, 2), (0, 2)] {
            let m = truth[j].try_inverse().unwrap() * truth[i];
            let points = (0..25)
                .map(|k| {
                    let a = [-0.3 + 0.15 * (k % 5) as f64, -0.2 + 0.1 * (k / 5) as f64];
                    Correspondence {
                        a,
                        b: crate::homography::apply(&m, a),
                    }
                })
                .filter(|c| c.b[0].abs() < 0.5 && c.b[1].abs() < 0.4)
                .collect();
            pairs.push(PairConstraint { i, j, points });
        }
        let r = align(&priors, &pairs, 500.0, &AlignConfig::default()).unwrap();
        assert!(r.rms_px < 1e-3, "rms {}", r.rms_px);
        // Relative geometry from the images: image 1 sits between 0 and 2 to 1e-4 m.
        let c: Vec<[f64; 2]> = r
            .world_from_normalised
            .iter()
            .map(|h| crate::homography::apply(h, [0.0, 0.0]))
            .collect();
        assert!(((c[1][1] - (c[0][1] + c[2][1]) / 2.0).abs()) < 1e-4, "{c:?}");
        // Absolute: the 2 cm offset is shared out, the mean east is the prior mean 0.02/3.
        let mean_e = (c[0][1] + c[1][1] + c[2][1]) / 3.0;
        assert!((mean_e - 0.02 / 3.0).abs() < 1e-3, "mean east {mean_e}");
    }

    #[test]
    fn an_image_no_pair_reaches_follows_its_neighbour_through_the_odometry() {
        // The images say image 1 lies 2 cm east of where the navigation puts it relative to image 0 (held by
        // a tight prior); image 2 is registered to nothing. Its absolute prior is loose, so without the
        // odometry it stays where the navigation put it; with it, it moves with image 1 (the navigation's
        // displacement 1 → 2 is trusted to 1.5 cm, not its absolute position to 1 m).
        let nav = [
            sim(0.0, 0.0, 0.0, 1.0),
            sim(0.3, 0.0, 0.0, 1.0),
            sim(0.6, 0.0, 0.0, 1.0),
        ];
        let truth1 = sim(0.3, 0.02, 0.0, 1.0);
        let priors: Vec<NavPrior> = nav
            .iter()
            .enumerate()
            .map(|(k, s)| NavPrior {
                similarity: *s,
                sigma_north_m: if k == 0 { 0.001 } else { 1.0 },
                sigma_east_m: if k == 0 { 0.001 } else { 1.0 },
                sigma_yaw_rad: 0.02,
            })
            .collect();
        let m = truth1.try_inverse().unwrap() * nav[0];
        let points: Vec<Correspondence> = (0..25)
            .map(|k| {
                let a = [-0.3 + 0.15 * (k % 5) as f64, -0.2 + 0.1 * (k / 5) as f64];
                Correspondence {
                    a,
                    b: crate::homography::apply(&m, a),
                }
            })
            .collect();
        let pairs = vec![PairConstraint { i: 0, j: 1, points }];
        let east = |cfg: &AlignConfig| {
            let r = align(&priors, &pairs, 500.0, cfg).unwrap();
            let c: Vec<[f64; 2]> = r
                .world_from_normalised
                .iter()
                .map(|h| crate::homography::apply(h, [0.0, 0.0]))
                .collect();
            [c[1][1], c[2][1]]
        };
        let without = east(&AlignConfig::default());
        assert!(
            (without[0] - 0.02).abs() < 1e-3 && without[1].abs() < 1e-4,
            "{without:?}"
        );
        let with = east(&AlignConfig {
            odometry_sigma_rel: 0.05,
            ..AlignConfig::default()
        });
        assert!((with[0] - 0.02).abs() < 3e-3, "{with:?}");
        assert!((with[1] - with[0]).abs() < 1e-3, "{with:?}");
    }
}
