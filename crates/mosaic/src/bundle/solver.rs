//! The adjustment itself (step 4): the problem's costs and priors, Levenberg–Marquardt over the
//! cameras with the points eliminated, and the outlier rounds.

use super::camera::{Intrinsics, camera_of, pixel, to_camera};
use super::echo::{RangeObs, range_terms};
use super::system::{CamPart, IntrinsicsLin, Linearised, ObsLin, Pattern, lin_row3, lin_row6, split_by};
use super::tracks::Obs;
use super::{BundleCamera, BundleConfig, BundleInput, BundleStats, CameraDerivatives, M23, M26, M63};
use faer::Side;
use faer::sparse::SparseColMatRef;
use faer::sparse::linalg::solvers::Llt;
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};

/// The problem's state: parameters and fixed data.
pub(super) struct Problem<'a> {
    pub(super) inp: &'a BundleInput<'a>,
    pub(super) offset: Vector3<f64>,
    /// The echosounder's transducer in the camera frame, m.
    pub(super) echo: Vector3<f64>,
    pub(super) obs: Vec<Obs>,
    pub(super) ranges: Vec<RangeObs>,
    /// Cameras whose sounding this pass dropped ([`BundleConfig::range_outlier_sigma`]).
    pub(super) range_outliers: HashSet<u32>,
    /// (i, j = i + 1, σ) of each odometry term.
    pub(super) odometry: Vec<(usize, usize, f64)>,
    pub(super) cfg: &'a BundleConfig,
    /// The intrinsics as the adjustment stands, and which of them (focal scale, k1, k2) it estimates:
    /// with none the projection is the input's camera matrix, exactly.
    pub(super) intr: IntrinsicsCell,
    pub(super) free: [bool; 3],
}

/// The intrinsics as the adjustment stands, shared with the parallel terms (a lock never held across
/// a computation: read once per cost or linearisation, written when a step is accepted).
#[derive(Debug, Default)]
pub(super) struct IntrinsicsCell(std::sync::Mutex<Intrinsics>);

impl IntrinsicsCell {
    pub(super) fn get(&self) -> Intrinsics {
        // A poisoned lock means a panic elsewhere already: the value is a plain copy.
        *self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub(super) fn set(&self, v: Intrinsics) {
        *self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = v;
    }
}

/// One damped step: cameras, points, intrinsics, and the intrinsics' reduced information matrix.
pub(super) type Step = (Vec<Vector6<f64>>, Vec<Vector3<f64>>, Vector3<f64>, Matrix3<f64>);

pub(super) fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Huber weight and cost of a residual in σ units.
pub(super) fn huber(r: f64, k: f64) -> (f64, f64) {
    let a = r.abs();
    if a <= k {
        (1.0, r * r)
    } else {
        (k / a, 2.0 * k * a - k * k)
    }
}

/// The navigation's displacement from camera `ci` to `cj` (north, east), m: its dead reckoning's when
/// both have one, else its positions'.
pub(super) fn odometry_step(ci: &BundleCamera, cj: &BundleCamera) -> [f64; 2] {
    let (di, dj) = (ci.dead_reckoning, cj.dead_reckoning);
    if di.iter().chain(&dj).all(|v| v.is_finite()) {
        return [dj[0] - di[0], dj[1] - di[1]];
    }
    let (pi, pj) = (&ci.prior_position, &cj.prior_position);
    [pj[0] - pi[0], pj[1] - pi[1]]
}

impl Problem<'_> {
    /// Whether the adjustment estimates intrinsics.
    pub(super) fn calibrating(&self) -> bool {
        self.free.iter().any(|&f| f)
    }

    /// The pixel of camera-frame point `xc` with intrinsics `intr`.
    pub(super) fn project(&self, xc: &Vector3<f64>, intr: &Intrinsics) -> [f64; 2] {
        if self.calibrating() {
            intr.pixel(&self.inp.k, xc)
        } else {
            pixel(&self.inp.k, xc)
        }
    }

    /// The intrinsics' prior σ: the focal scale's about 1, k1's and k2's about 0.
    fn intrinsic_sigma(&self) -> [f64; 3] {
        let (f, k) = (self.cfg.sigma_focal_rel, self.cfg.sigma_distortion);
        [f, k, k]
    }

    /// Whitened residuals of the intrinsics' prior (0 for those held).
    fn intrinsic_prior(&self, intr: &Intrinsics) -> Vector3<f64> {
        let sig = self.intrinsic_sigma();
        let centre = Intrinsics::default().theta;
        Vector3::from_fn(|k, _| {
            if self.free[k] {
                (intr.theta[k] - centre[k]) / sig[k]
            } else {
                0.0
            }
        })
    }

    pub(super) fn odometry_step(&self, i: usize, j: usize) -> [f64; 2] {
        odometry_step(&self.inp.cameras[i], &self.inp.cameras[j])
    }

    pub(super) fn prior_residuals(&self, i: usize, q: &Vector6<f64>) -> Vector6<f64> {
        let c = &self.inp.cameras[i];
        let mut r = Vector6::zeros();
        for k in 0..3 {
            r[k] = (q[k] - c.prior_position[k]) / c.sigma_position[k];
            r[3 + k] = wrap(q[3 + k] - c.prior_attitude[k]) / c.sigma_attitude[k];
        }
        r
    }

    pub(super) fn cost(&self, q: &[Vector6<f64>], x: &[Vector3<f64>]) -> f64 {
        self.cost_at(q, x, &self.intr.get())
    }

    /// The cost with intrinsics `intr`.
    pub(super) fn cost_at(&self, q: &[Vector6<f64>], x: &[Vector3<f64>], intr: &Intrinsics) -> f64 {
        let cams: Vec<_> = q.iter().map(|q| camera_of(q, &self.offset)).collect();
        let s = self.cfg.sigma_px;
        let per_obs: Vec<f64> = self
            .obs
            .par_iter()
            .map(|o| {
                let (c, r) = &cams[o.cam as usize];
                match to_camera(c, r, &x[o.point as usize]) {
                    Some(xc) => {
                        let p = self.project(&xc, intr);
                        huber((p[0] - o.uv[0]) / s, self.cfg.huber).1
                            + huber((p[1] - o.uv[1]) / s, self.cfg.huber).1
                    }
                    None => 1e6,
                }
            })
            .collect();
        // Summed in order: a parallel reduction's tree (and its rounding) depends on the scheduling.
        let mut cost: f64 = per_obs.iter().sum();
        for (i, qi) in q.iter().enumerate() {
            cost += self.prior_residuals(i, qi).norm_squared();
        }
        for &(i, j, sig) in &self.odometry {
            let d = self.odometry_step(i, j);
            for k in 0..2 {
                cost += (((q[j][k] - q[i][k]) - d[k]) / sig).powi(2);
            }
        }
        for ro in &self.ranges {
            let s = self.sounding_range(&cams[ro.cam as usize], &x[ro.point as usize]);
            cost += huber((s - ro.range) / ro.sigma, self.cfg.huber).1;
        }
        if self.calibrating() {
            cost += self.intrinsic_prior(intr).norm_squared();
        }
        cost
    }

    /// The distance from the echosounder's transducer of camera `cam` (centre, rotation) to point `x`.
    pub(super) fn sounding_range(&self, cam: &(Vector3<f64>, Matrix3<f64>), x: &Vector3<f64>) -> f64 {
        let (c, r) = cam;
        (r.transpose() * (x - c) - self.echo).norm()
    }

    /// Rounds of Levenberg–Marquardt, each followed by dropping the outliers; returns the iterations.
    /// The last pass ends with an adjustment to [`BundleConfig::tolerance`], the others stop at
    /// [`BundleConfig::coarse_tolerance`].
    pub(super) fn adjust(
        &mut self,
        q: &mut [Vector6<f64>],
        x: &mut Vec<Vector3<f64>>,
        stats: &mut BundleStats,
        last_pass: bool,
    ) -> usize {
        let cfg = self.cfg;
        let rounds = cfg.rounds.max(1);
        let mut iterations = 0;
        for round in 0..rounds {
            self.ranges = range_terms(self, q, x);
            let last_round = round + 1 == rounds;
            let fine = last_pass && last_round;
            let tol = if fine { cfg.tolerance } else { cfg.coarse_tolerance };
            iterations += self.solve(q, x, tol);
            if last_round {
                break;
            }
            if self.drop_outliers(q, x, stats) == 0 {
                // Nothing left to drop: this round was the last, so finish it to the fine tolerance.
                if last_pass {
                    iterations += self.solve(q, x, cfg.tolerance);
                }
                break;
            }
        }
        iterations
    }

    /// Drops the observations off by more than the outlier threshold (or out of their camera's sight),
    /// then the points left with fewer than two views; returns the observations dropped.
    pub(super) fn drop_outliers(
        &mut self,
        q: &[Vector6<f64>],
        x: &mut Vec<Vector3<f64>>,
        stats: &mut BundleStats,
    ) -> usize {
        let (_, errs) = rms(self, q, x);
        let before = self.obs.len();
        let keep: Vec<Obs> = self
            .obs
            .iter()
            .zip(&errs)
            .filter(|(_, e)| **e <= self.cfg.outlier_px)
            .map(|(o, _)| *o)
            .collect();
        stats.outliers += before - keep.len();
        // Soundings, against the points as the adjustment left them (before compaction renumbers them).
        let cams: Vec<_> = q.iter().map(|q| camera_of(q, &self.offset)).collect();
        let modelled: Vec<f64> = self
            .ranges
            .iter()
            .map(|ro| self.sounding_range(&cams[ro.cam as usize], &x[ro.point as usize]))
            .collect();
        let verdict = super::scale::judge(&self.ranges, &modelled, self.cfg.range_outlier_sigma);
        let mut dropped_ranges = 0;
        for (ro, off) in self.ranges.iter().zip(&verdict.outlier) {
            if *off && self.range_outliers.insert(ro.cam) {
                dropped_ranges += 1;
            }
        }
        if !self.ranges.is_empty() {
            stats.scale = Some(verdict.summary.after(stats.scale));
        }
        // The next round's `range_terms` leaves the dropped soundings out.
        let (xs, os) = compact(x, keep);
        *x = xs;
        self.obs = os;
        before - self.obs.len() + dropped_ranges
    }

    /// The intrinsics' covariance at the current state (the inverse of their information with the
    /// cameras and points eliminated, undamped); None when not estimated or singular.
    pub(super) fn intrinsics_covariance(
        &self,
        q: &[Vector6<f64>],
        x: &[Vector3<f64>],
    ) -> Option<Matrix3<f64>> {
        if !self.calibrating() {
            return None;
        }
        let pattern = Pattern::new(self, q.len(), x.len());
        let lin = self.linearise(&pattern, q, x);
        let (_, _, _, info) = self.step(&lin, &pattern, 0.0, q.len())?;
        info.try_inverse()
    }

    /// Levenberg–Marquardt; returns the iterations taken. It cannot fail: a step whose normal system is
    /// singular (the Cholesky factorisation fails) is retried with ten times the damping.
    pub(super) fn solve(&self, q: &mut [Vector6<f64>], x: &mut [Vector3<f64>], tolerance: f64) -> usize {
        let n = q.len();
        let cfg = self.cfg;
        let mut lambda = 1e-3;
        let mut cost = self.cost(q, x);
        let mut iterations = 0;
        let pattern = Pattern::new(self, n, x.len());
        for _ in 0..cfg.max_iterations {
            iterations += 1;
            let lin = self.linearise(&pattern, q, x);
            let mut accepted = false;
            for _ in 0..8 {
                match self.step(&lin, &pattern, lambda, n) {
                    Some((dq, dx, dt, _)) => {
                        let qn: Vec<Vector6<f64>> = q.iter().zip(&dq).map(|(a, b)| a + b).collect();
                        let xn: Vec<Vector3<f64>> = x.iter().zip(&dx).map(|(a, b)| a + b).collect();
                        let it = self.intr.get();
                        let itn = Intrinsics {
                            theta: std::array::from_fn(|k| it.theta[k] + dt[k]),
                        };
                        let c1 = self.cost_at(&qn, &xn, &itn);
                        if c1 < cost {
                            let rel = (cost - c1) / cost.max(1e-300);
                            q.copy_from_slice(&qn);
                            x.copy_from_slice(&xn);
                            self.intr.set(itn);
                            cost = c1;
                            lambda = (lambda * 0.3).max(1e-9);
                            accepted = rel > tolerance;
                            break;
                        }
                        lambda *= 10.0;
                    }
                    None => lambda *= 10.0,
                }
            }
            if !accepted {
                break;
            }
        }
        iterations
    }

    pub(super) fn linearise(&self, pattern: &Pattern, q: &[Vector6<f64>], x: &[Vector3<f64>]) -> Linearised {
        let n = q.len();
        let off = self.offset;
        let cams: Vec<_> = q.iter().map(|q| camera_of(q, &off)).collect();
        // d(centre)/dq and d(R)/dq per camera, by central differences (exact to ~1e-10).
        let derivs: Vec<CameraDerivatives> = q
            .iter()
            .map(|qi| {
                let h = 1e-6;
                let mut dc = [Vector3::zeros(); 6];
                let mut dr = [Matrix3::zeros(); 6];
                for k in 0..6 {
                    let (mut a, mut b) = (*qi, *qi);
                    a[k] += h;
                    b[k] -= h;
                    let ((ca, ra), (cb, rb)) = (camera_of(&a, &off), camera_of(&b, &off));
                    dc[k] = (ca - cb) / (2.0 * h);
                    dr[k] = (ra - rb) / (2.0 * h);
                }
                (dc, dr)
            })
            .collect();
        let s2 = 1.0 / (self.cfg.sigma_px * self.cfg.sigma_px);
        let (fx, fy) = (self.inp.k[(0, 0)], self.inp.k[(1, 1)]);
        let (intr, calibrating) = (self.intr.get(), self.calibrating());
        let obs: Vec<ObsLin> = self
            .obs
            .par_iter()
            .map(|o| {
                let (c, r) = &cams[o.cam as usize];
                let xp = x[o.point as usize];
                let d = xp - c;
                let xc = r.transpose() * d;
                if xc.z <= 1e-6 {
                    return ObsLin::default();
                }
                let (p, jp, jt) = if calibrating {
                    let (jp, mut jt) = intr.jacobians(&self.inp.k, &xc);
                    for (k, free) in self.free.iter().enumerate() {
                        if !free {
                            jt.set_column(k, &nalgebra::Vector2::zeros());
                        }
                    }
                    (intr.pixel(&self.inp.k, &xc), jp, jt)
                } else {
                    let jp = M23::new(
                        fx / xc.z,
                        0.0,
                        -fx * xc.x / (xc.z * xc.z),
                        0.0,
                        fy / xc.z,
                        -fy * xc.y / (xc.z * xc.z),
                    );
                    (pixel(&self.inp.k, &xc), jp, M23::zeros())
                };
                let res = [p[0] - o.uv[0], p[1] - o.uv[1]];
                let w: [f64; 2] =
                    std::array::from_fn(|a| s2 * huber(res[a] * self.cfg.sigma_px.recip(), self.cfg.huber).0);
                let (dc, dr) = &derivs[o.cam as usize];
                let mut jc = M26::zeros();
                for k in 0..6 {
                    let dxc = dr[k].transpose() * d - r.transpose() * dc[k];
                    jc.set_column(k, &(jp * dxc));
                }
                let jx = jp * r.transpose();
                ObsLin {
                    jc,
                    jx,
                    jt,
                    r: res,
                    w,
                }
            })
            .collect();
        // Priors and odometry on the cameras.
        let mut u = vec![Matrix6::zeros(); n];
        let mut gc = vec![Vector6::zeros(); n];
        for (i, qi) in q.iter().enumerate() {
            let c = &self.inp.cameras[i];
            let r = self.prior_residuals(i, qi);
            for k in 0..6 {
                let s = if k < 3 {
                    c.sigma_position[k]
                } else {
                    c.sigma_attitude[k - 3]
                };
                u[i][(k, k)] += 1.0 / (s * s);
                gc[i][k] += r[k] / s;
            }
        }
        let mut cross: HashMap<(usize, usize), Matrix6<f64>> = HashMap::new();
        for &(i, j, sig) in &self.odometry {
            let d = self.odometry_step(i, j);
            let w = 1.0 / (sig * sig);
            for k in 0..2 {
                let r = (q[j][k] - q[i][k]) - d[k];
                u[i][(k, k)] += w;
                u[j][(k, k)] += w;
                gc[i][k] -= w * r;
                gc[j][k] += w * r;
                cross.entry((j, i)).or_insert_with(Matrix6::zeros)[(k, k)] -= w;
            }
        }
        // Echosounder ranges: the point's distance from the transducer (fixed in the camera frame).
        let mut ranges = Vec::with_capacity(self.ranges.len());
        for ro in &self.ranges {
            let (ci, (c, r)) = (ro.cam as usize, &cams[ro.cam as usize]);
            let d = x[ro.point as usize] - c;
            let u = r.transpose() * d - self.echo;
            let s = u.norm();
            let res = s - ro.range;
            let sa = ro.sigma;
            let w = huber(res / sa, self.cfg.huber).0 / (sa * sa);
            let (dc, dr) = &derivs[ci];
            let e = u / s.max(1e-9);
            let jc = Vector6::from_fn(|k, _| e.dot(&(dr[k].transpose() * d - r.transpose() * dc[k])));
            let jx: Vector3<f64> = r * e;
            ranges.push((jc, jx, res, w));
        }
        // Accumulate the normal equations (undamped); the damping is the step's. Each camera's and each
        // point's sums take its terms in the observations' order (the same sums, to the bit, as one pass
        // over the observations), in parallel over cameras and over points.
        let m = x.len();
        let pat = pattern;
        // Each worker owns a range of cameras and scans every term in order, so that the terms are read
        // in memory order and each camera's sum keeps it.
        let cams_of = |part: &CamPart| part.cams.clone();
        let u_parts = split_by(&mut u, pat.parts.iter().map(cams_of));
        let gc_parts = split_by(&mut gc, pat.parts.iter().map(cams_of));
        pat.parts
            .par_iter()
            .zip(u_parts)
            .zip(gc_parts)
            .for_each(|((part, us), gs)| {
                let c0 = part.cams.start;
                for (o, l) in self.obs.iter().zip(&obs) {
                    let c = o.cam as usize;
                    if !part.cams.contains(&c) {
                        continue;
                    }
                    for a in 0..2 {
                        let jc = lin_row6(&l.jc, a);
                        us[c - c0] += l.w[a] * jc * jc.transpose();
                        gs[c - c0] += l.w[a] * l.r[a] * jc;
                    }
                }
                // Ranges couple a camera and a point like an observation.
                for (ro, (jc, _, r, w)) in self.ranges.iter().zip(&ranges) {
                    let c = ro.cam as usize;
                    if part.cams.contains(&c) {
                        us[c - c0] += *w * jc * jc.transpose();
                        gs[c - c0] += *w * *r * jc;
                    }
                }
            });
        let mut v = vec![Matrix3::zeros(); m];
        let mut gp = vec![Vector3::zeros(); m];
        let mut couplings = vec![M63::zeros(); pat.slot_cam.len()];
        let mut per_point: Vec<&mut [M63]> = Vec::with_capacity(m);
        let mut rest = couplings.as_mut_slice();
        for p in 0..m {
            let (mine, tail) = rest.split_at_mut(pat.slot_start[p + 1] - pat.slot_start[p]);
            per_point.push(mine);
            rest = tail;
        }
        per_point
            .into_par_iter()
            .zip(v.par_iter_mut())
            .zip(gp.par_iter_mut())
            .enumerate()
            .for_each(|(p, ((slots, vp), gpp))| {
                let base = pat.slot_start[p];
                let mut couple = |(slot, first): (u32, bool), w: M63| {
                    let e = &mut slots[slot as usize - base];
                    if first {
                        *e = w;
                    } else {
                        *e += w;
                    }
                };
                for &k in pat.point_obs.of(p) {
                    let l = &obs[k as usize];
                    let mut wb = M63::zeros();
                    for a in 0..2 {
                        let (jc, jx) = (lin_row6(&l.jc, a), lin_row3(&l.jx, a));
                        *vp += l.w[a] * jx * jx.transpose();
                        *gpp += l.w[a] * l.r[a] * jx;
                        wb += l.w[a] * jc * jx.transpose();
                    }
                    couple(pat.obs_slot[k as usize], wb);
                }
                for &k in pat.point_ranges.of(p) {
                    let (jc, jx, r, w) = &ranges[k as usize];
                    *vp += *w * jx * jx.transpose();
                    *gpp += *w * *r * jx;
                    couple(pat.range_slot[k as usize], *w * jc * jx.transpose());
                }
            });
        let intrinsics = calibrating.then(|| self.linearise_intrinsics(&intr, &obs, n, m));
        Linearised {
            u,
            gc,
            v,
            gp,
            couplings,
            cross,
            intrinsics,
        }
    }

    /// The intrinsics' rows of the normal equations: their own block and gradient (with the prior), and
    /// their couplings to each camera and each point. A held intrinsic keeps a unit diagonal and no
    /// coupling, so its step is 0.
    fn linearise_intrinsics(&self, intr: &Intrinsics, obs: &[ObsLin], n: usize, m: usize) -> IntrinsicsLin {
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut cam = vec![M63::zeros(); n];
        let mut point = vec![Matrix3::zeros(); m];
        for (o, l) in self.obs.iter().zip(obs) {
            for a in 0..2 {
                let (jt, jc, jx) = (lin_row3(&l.jt, a), lin_row6(&l.jc, a), lin_row3(&l.jx, a));
                h += l.w[a] * jt * jt.transpose();
                g += l.w[a] * l.r[a] * jt;
                cam[o.cam as usize] += l.w[a] * jc * jt.transpose();
                point[o.point as usize] += l.w[a] * jt * jx.transpose();
            }
        }
        let (r, sig) = (self.intrinsic_prior(intr), self.intrinsic_sigma());
        for k in 0..3 {
            if self.free[k] {
                h[(k, k)] += 1.0 / (sig[k] * sig[k]);
                g[k] += r[k] / sig[k];
            } else {
                h[(k, k)] = 1.0;
            }
        }
        IntrinsicsLin { h, g, cam, point }
    }

    /// One damped Gauss–Newton step (points eliminated; the intrinsics, when estimated, by a second
    /// Schur complement over the reduced camera system's factor).
    pub(super) fn step(&self, lin: &Linearised, pattern: &Pattern, lambda: f64, n: usize) -> Option<Step> {
        let (mut u, gc, v, gp) = (lin.u.clone(), &lin.gc, &lin.v, &lin.gp);
        let m = v.len();
        for ui in &mut u {
            for k in 0..6 {
                ui[(k, k)] = ui[(k, k)] * (1.0 + lambda) + 1e-12;
            }
        }
        let v_inv: Vec<Matrix3<f64>> = v
            .par_iter()
            .map(|vp| {
                let mut vp = *vp;
                for k in 0..3 {
                    vp[(k, k)] = vp[(k, k)] * (1.0 + lambda) + 1e-12;
                }
                vp.try_inverse()
            })
            .collect::<Option<_>>()?;
        // Reduced camera system S δc = rhs.
        let pat = pattern;
        let mut s = vec![Matrix6::zeros(); pat.blocks.len()];
        for (&(a, b), blk) in &lin.cross {
            s[pat.block(a, b)?] = *blk;
        }
        let mut rhs: Vec<Vector6<f64>> = gc.iter().map(|g| -g).collect();
        // Each worker owns a range of cameras (and so of blocks (a, ·)) and scans every point's terms in
        // the points' order.
        let s_parts = split_by(&mut s, pat.parts.iter().map(|p| p.blocks.clone()));
        let rhs_parts = split_by(&mut rhs, pat.parts.iter().map(|p| p.cams.clone()));
        pat.parts
            .par_iter()
            .zip(s_parts)
            .zip(rhs_parts)
            .for_each(|((part, ss), rs)| {
                let (c0, k0) = (part.cams.start, part.blocks.start);
                for (p, vi) in v_inv.iter().enumerate() {
                    for sa in pat.slot_start[p]..pat.slot_start[p + 1] {
                        let a = pat.slot_cam[sa];
                        if !part.cams.contains(&a) {
                            continue;
                        }
                        let wv = lin.couplings[sa] * vi;
                        rs[a - c0] += wv * gp[p];
                        for &(blk, sb) in &pat.pairs[pat.slot_pairs[sa]..pat.slot_pairs[sa + 1]] {
                            ss[blk as usize - k0] -= wv * lin.couplings[sb as usize].transpose();
                        }
                    }
                }
                for a in part.cams.clone() {
                    ss[pat.diag_block[a] as usize - k0] += u[a];
                }
            });
        let values: Vec<f64> = pat
            .gather
            .iter()
            .map(|&(b, r, c)| s[b as usize][(r as usize, c as usize)])
            .collect();
        let mat = SparseColMatRef::new(pat.csc.as_ref(), &values);
        let llt = Llt::try_new_with_symbolic(pat.llt.clone()?, mat, Side::Lower).ok()?;
        use faer::linalg::solvers::Solve;
        let dim = 6 * n;
        let b = faer::Col::<f64>::from_fn(dim, |k| rhs[k / 6][k % 6]);
        let sol = llt.solve(&b);
        let mut dq: Vec<Vector6<f64>> = (0..n).map(|i| Vector6::from_fn(|k, _| sol[6 * i + k])).collect();
        let (mut dt, mut info) = (Vector3::zeros(), Matrix3::identity());
        if let Some(th) = &lin.intrinsics {
            // Points eliminated: S δc + B δθ = rhs_c, Bᵀ δc + C δθ = rhs_θ; then δθ from C − Bᵀ S⁻¹ B.
            let mut bc = th.cam.clone();
            let mut c = th.h;
            for k in 0..3 {
                c[(k, k)] = c[(k, k)] * (1.0 + lambda) + 1e-12;
            }
            let mut rt = -th.g;
            for (p, vi) in v_inv.iter().enumerate() {
                let wtv = th.point[p] * vi;
                c -= wtv * th.point[p].transpose();
                rt += wtv * gp[p];
                for sa in pat.slot_start[p]..pat.slot_start[p + 1] {
                    bc[pat.slot_cam[sa]] -= lin.couplings[sa] * wtv.transpose();
                }
            }
            let y: Vec<faer::Col<f64>> = (0..3)
                .map(|k| llt.solve(&faer::Col::<f64>::from_fn(dim, |r| bc[r / 6][(r % 6, k)])))
                .collect();
            // Bᵀ v for a column v of the reduced camera system.
            let bt = |v: &dyn Fn(usize) -> f64| {
                Vector3::from_fn(|r, _| (0..dim).map(|i| bc[i / 6][(i % 6, r)] * v(i)).sum::<f64>())
            };
            let mut m = c;
            for (k, yk) in y.iter().enumerate() {
                m.set_column(k, &(c.column(k) - bt(&|i| yk[i])));
            }
            let rt = rt - bt(&|i| sol[i]);
            dt = m.try_inverse()? * rt;
            for (i, d) in dq.iter_mut().enumerate() {
                for r in 0..6 {
                    d[r] -= (0..3).map(|k| y[k][6 * i + r] * dt[k]).sum::<f64>();
                }
            }
            if !dt.iter().all(|v| v.is_finite()) {
                return None;
            }
            info = m;
        }
        if dq.iter().any(|d| !d.iter().all(|v| v.is_finite())) {
            return None;
        }
        let dx: Vec<Vector3<f64>> = (0..m)
            .into_par_iter()
            .map(|p| {
                let mut b = -gp[p];
                for k in pat.slot_start[p]..pat.slot_start[p + 1] {
                    b -= lin.couplings[k].transpose() * dq[pat.slot_cam[k]];
                }
                if let Some(th) = &lin.intrinsics {
                    b -= th.point[p].transpose() * dt;
                }
                v_inv[p] * b
            })
            .collect();
        Some((dq, dx, dt, info))
    }
}

/// RMS reprojection error and each observation's error, pixels.
pub(super) fn rms(prob: &Problem<'_>, q: &[Vector6<f64>], x: &[Vector3<f64>]) -> (f64, Vec<f64>) {
    let cams: Vec<_> = q.iter().map(|q| camera_of(q, &prob.offset)).collect();
    let intr = prob.intr.get();
    let errs: Vec<f64> = prob
        .obs
        .iter()
        .map(|o| {
            let (c, r) = &cams[o.cam as usize];
            let alt = prob.inp.cameras[o.cam as usize].altitude_m;
            let far = prob.cfg.max_range_factor * if alt.is_finite() { alt } else { 1.0 };
            // A point that left the range a camera can see counts as lost.
            to_camera(c, r, &x[o.point as usize])
                .filter(|xc| xc.z > 0.5 * prob.cfg.min_range_m && xc.z < far)
                .map_or(f64::INFINITY, |xc| {
                    let p = prob.project(&xc, &intr);
                    (p[0] - o.uv[0]).hypot(p[1] - o.uv[1])
                })
        })
        .collect();
    let fin: Vec<f64> = errs.iter().copied().filter(|e| e.is_finite()).collect();
    let r = (fin.iter().map(|e| e * e).sum::<f64>() / fin.len().max(1) as f64).sqrt();
    (r, errs)
}

/// Keeps the points with two or more observations, renumbered.
pub(super) fn compact(x: &[Vector3<f64>], obs: Vec<Obs>) -> (Vec<Vector3<f64>>, Vec<Obs>) {
    let mut count = vec![0u32; x.len()];
    for o in &obs {
        count[o.point as usize] += 1;
    }
    let mut map = vec![u32::MAX; x.len()];
    let mut xs = Vec::new();
    for (p, &c) in count.iter().enumerate() {
        if c >= 2 {
            map[p] = xs.len() as u32;
            xs.push(x[p]);
        }
    }
    let os = obs
        .into_iter()
        .filter(|o| map[o.point as usize] != u32::MAX)
        .map(|o| Obs {
            point: map[o.point as usize],
            ..o
        })
        .collect();
    (xs, os)
}
