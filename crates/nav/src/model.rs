//! The process model of §4.3: the state of eq. 1 and the constant-velocity kinematics of eq. 3 with the
//! acceleration noise of eq. 4–5, linearised for the EKF.

use crate::config::ProcessNoise;
use nalgebra::{SMatrix, SVector};
use types::wrap_angle;

/// Size of the navigation state `[x y z ψ u v w r]` (eq. 1).
pub const STATE_DIM: usize = 8;
/// Index of north x in {W}, m.
pub const X: usize = 0;
/// Index of east y in {W}, m.
pub const Y: usize = 1;
/// Index of down z in {W}, m.
pub const Z: usize = 2;
/// Index of yaw ψ, rad, clockwise from north.
pub const YAW: usize = 3;
/// Index of surge u in {V}, m/s.
pub const U: usize = 4;
/// Index of sway v in {V}, m/s.
pub const V: usize = 5;
/// Index of heave w in {V}, m/s.
pub const W: usize = 6;
/// Index of yaw rate r, rad/s.
pub const R: usize = 7;

/// The navigation state vector.
pub type StateVector = SVector<f64, STATE_DIM>;
/// A covariance (or Jacobian) of the navigation state.
pub type StateMatrix = SMatrix<f64, STATE_DIM, STATE_DIM>;

/// One prediction step: the predicted mean, the Jacobian `F = ∂f/∂x` and the process noise `Q_d`
/// already mapped into the state (`G Q Gᵀ`).
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction<const N: usize> {
    /// Predicted mean.
    pub x: SVector<f64, N>,
    /// Jacobian of the transition at the previous mean.
    pub f: SMatrix<f64, N, N>,
    /// Process noise added over the step.
    pub q: SMatrix<f64, N, N>,
}

/// A process model the filters and smoothers of this crate can run: the navigation model of eq. 3 in
/// production, simple linear models in tests (where the smoothers can be checked against each other).
pub trait ProcessModel<const N: usize> {
    /// Propagates the mean by `dt` seconds and linearises around it.
    fn predict(&self, x: &SVector<f64, N>, dt: f64) -> Prediction<N>;
    /// `a ⊖ b`: the difference of two states, with angles wrapped.
    fn difference(&self, a: &SVector<f64, N>, b: &SVector<f64, N>) -> SVector<f64, N>;
    /// Brings angles back into (-π, π].
    fn normalize(&self, x: &mut SVector<f64, N>);
}

/// Propagates a full Gaussian through a model: `x ← f(x)`, `P ← F P Fᵀ + Q`.
pub fn propagate<const N: usize, M: ProcessModel<N>>(
    model: &M,
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    dt: f64,
) -> (SVector<f64, N>, SMatrix<f64, N, N>, Prediction<N>) {
    let pred = model.predict(x, dt);
    let mut pp = pred.f * p * pred.f.transpose() + pred.q;
    symmetrize(&mut pp);
    (pred.x, pp, pred)
}

/// Replaces a matrix by its symmetric part, undoing round-off asymmetry.
pub fn symmetrize<const N: usize>(p: &mut SMatrix<f64, N, N>) {
    for i in 0..N {
        for j in (i + 1)..N {
            let m = 0.5 * (p[(i, j)] + p[(j, i)]);
            p[(i, j)] = m;
            p[(j, i)] = m;
        }
    }
}

/// The constant-velocity model of eq. 3 for the state of eq. 1.
#[derive(Debug, Clone, PartialEq)]
pub struct NavModel {
    /// Variances of the accelerations [n_u n_v n_w n_r] (the diagonal of Q, eq. 5).
    pub accel_variance: [f64; 4],
    /// How the noise is discretised.
    pub noise: ProcessNoise,
}

impl NavModel {
    /// The model from the standard deviations of the accelerations.
    pub fn new(accel_noise_std: [f64; 4], noise: ProcessNoise) -> Self {
        Self {
            accel_variance: accel_noise_std.map(|s| s * s),
            noise,
        }
    }
}

impl ProcessModel<STATE_DIM> for NavModel {
    fn predict(&self, x: &StateVector, t: f64) -> Prediction<STATE_DIM> {
        let (s, c) = x[YAW].sin_cos();
        let (u, v) = (x[U], x[V]);
        let mut xn = *x;
        xn[X] += (u * c - v * s) * t;
        xn[Y] += (u * s + v * c) * t;
        xn[Z] += x[W] * t;
        xn[YAW] = wrap_angle(x[YAW] + x[R] * t);

        let mut f = StateMatrix::identity();
        f[(X, YAW)] = -(u * s + v * c) * t;
        f[(X, U)] = c * t;
        f[(X, V)] = -s * t;
        f[(Y, YAW)] = (u * c - v * s) * t;
        f[(Y, U)] = s * t;
        f[(Y, V)] = c * t;
        f[(Z, W)] = t;
        f[(YAW, R)] = t;

        // Position-position, position-velocity and velocity-velocity weights of one acceleration
        // variance: (t²/2)², (t²/2)·t, t² for eq. 3 literally; t³/3, t²/2, t for white acceleration.
        let (pp, pv, vv) = match self.noise {
            ProcessNoise::PiecewiseConstant => (t.powi(4) / 4.0, t.powi(3) / 2.0, t * t),
            ProcessNoise::Continuous => (t.powi(3) / 3.0, t * t / 2.0, t),
        };
        let [qu, qv, qw, qr] = self.accel_variance;
        let mut q = StateMatrix::zeros();
        // Surge/sway noise is body-frame; the position rows see it rotated by ψ (G of eq. 3).
        q[(X, X)] = pp * (qu * c * c + qv * s * s);
        q[(Y, Y)] = pp * (qu * s * s + qv * c * c);
        q[(X, Y)] = pp * (qu - qv) * s * c;
        q[(Y, X)] = q[(X, Y)];
        q[(X, U)] = pv * qu * c;
        q[(X, V)] = -pv * qv * s;
        q[(Y, U)] = pv * qu * s;
        q[(Y, V)] = pv * qv * c;
        q[(U, X)] = q[(X, U)];
        q[(V, X)] = q[(X, V)];
        q[(U, Y)] = q[(Y, U)];
        q[(V, Y)] = q[(Y, V)];
        q[(U, U)] = vv * qu;
        q[(V, V)] = vv * qv;
        q[(Z, Z)] = pp * qw;
        q[(Z, W)] = pv * qw;
        q[(W, Z)] = pv * qw;
        q[(W, W)] = vv * qw;
        q[(YAW, YAW)] = pp * qr;
        q[(YAW, R)] = pv * qr;
        q[(R, YAW)] = pv * qr;
        q[(R, R)] = vv * qr;
        Prediction { x: xn, f, q }
    }

    fn difference(&self, a: &StateVector, b: &StateVector) -> StateVector {
        let mut d = a - b;
        d[YAW] = wrap_angle(d[YAW]);
        d
    }

    fn normalize(&self, x: &mut StateVector) {
        x[YAW] = wrap_angle(x[YAW]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(noise: ProcessNoise) -> NavModel {
        NavModel::new([0.1, 0.2, 0.05, 0.01], noise)
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = model(ProcessNoise::Continuous);
        let x = StateVector::from_column_slice(&[1.0, -2.0, 20.0, 2.9, 0.4, -0.1, 0.05, 0.2]);
        let dt = 0.7;
        let p = m.predict(&x, dt);
        for j in 0..STATE_DIM {
            let h = 1e-6;
            let mut xp = x;
            xp[j] += h;
            let mut xm = x;
            xm[j] -= h;
            let d = m.difference(&m.predict(&xp, dt).x, &m.predict(&xm, dt).x) / (2.0 * h);
            for i in 0..STATE_DIM {
                assert!(
                    (d[i] - p.f[(i, j)]).abs() < 1e-7,
                    "F[{i},{j}] {} vs {}",
                    p.f[(i, j)],
                    d[i]
                );
            }
        }
    }

    #[test]
    fn piecewise_constant_noise_is_g_q_gt_of_eq_3() {
        let m = model(ProcessNoise::PiecewiseConstant);
        let x = StateVector::from_column_slice(&[0.0, 0.0, 0.0, 0.8, 0.3, 0.1, 0.0, 0.0]);
        let t = 0.5;
        let (s, c) = x[YAW].sin_cos();
        let h = t * t / 2.0;
        let mut g = SMatrix::<f64, 8, 4>::zeros();
        g[(X, 0)] = h * c;
        g[(X, 1)] = -h * s;
        g[(Y, 0)] = h * s;
        g[(Y, 1)] = h * c;
        g[(Z, 2)] = h;
        g[(YAW, 3)] = h;
        g[(U, 0)] = t;
        g[(V, 1)] = t;
        g[(W, 2)] = t;
        g[(R, 3)] = t;
        let q = nalgebra::Matrix4::from_diagonal(&nalgebra::Vector4::from(m.accel_variance));
        let expected = g * q * g.transpose();
        assert!((m.predict(&x, t).q - expected).abs().max() < 1e-15);
    }

    #[test]
    fn continuous_noise_does_not_depend_on_the_step_count() {
        let m = model(ProcessNoise::Continuous);
        let x = StateVector::from_column_slice(&[0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let p0 = StateMatrix::identity() * 1e-4;
        let (_, one, _) = propagate(&m, &x, &p0, 2.0);
        let (mut xs, mut ps) = (x, p0);
        for _ in 0..20 {
            let (a, b, _) = propagate(&m, &xs, &ps, 0.1);
            (xs, ps) = (a, b);
        }
        assert!((one - ps).abs().max() < 1e-12, "{}", (one - ps).abs().max());
    }
}
