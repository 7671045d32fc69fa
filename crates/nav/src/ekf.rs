//! The measurement update of §4.4 (eq. 6–8) for one sensor block.
//!
//! Every sensor of eq. 6 observes some components of the state directly, so a block's `H` is a row
//! selection of the identity, given here by the indices it picks. The `R` of eq. 8 is block-diagonal
//! across sensors, and the model is linear in the measurement, so fusing the blocks present at a step one
//! after the other is algebraically the stacked update with the `H` of that step; doing it per block is
//! what lets each sensor be gated with its own χ² threshold.

use crate::model::{STATE_DIM, StateMatrix, StateVector, symmetrize};
use nalgebra::{SMatrix, SVector};
use types::wrap_angle;

/// One sensor block: `z = H x + m`, `m ~ N(0, R)`, `H` picking `indices`.
#[derive(Debug, Clone, PartialEq)]
pub struct Block<const M: usize> {
    /// The measurement.
    pub z: SVector<f64, M>,
    /// Which state component each row observes.
    pub indices: [usize; M],
    /// Measurement covariance.
    pub r: SMatrix<f64, M, M>,
    /// Row holding an angle, whose innovation is wrapped.
    pub angle_row: Option<usize>,
    /// Covariance to gate with, when it differs from the one fused with (`None`: `r`).
    pub gate_r: Option<SMatrix<f64, M, M>>,
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// Fused; the squared Mahalanobis distance of the innovation (NIS).
    Fused {
        /// Normalised innovation squared.
        nis: f64,
    },
    /// Rejected by the gate; nothing changed.
    Gated {
        /// Normalised innovation squared.
        nis: f64,
    },
    /// The innovation covariance is not positive definite; nothing changed.
    Singular,
}

impl<const M: usize> Block<M> {
    /// The innovation `z - H x`, angle wrapped.
    pub fn innovation(&self, x: &StateVector) -> SVector<f64, M> {
        let mut y = SVector::<f64, M>::from_fn(|i, _| self.z[i] - x[self.indices[i]]);
        if let Some(a) = self.angle_row {
            y[a] = wrap_angle(y[a]);
        }
        y
    }

    /// The dense `H` (M × 8).
    pub fn h(&self) -> SMatrix<f64, M, STATE_DIM> {
        let mut h = SMatrix::<f64, M, STATE_DIM>::zeros();
        for (i, &j) in self.indices.iter().enumerate() {
            h[(i, j)] = 1.0;
        }
        h
    }

    /// Fuses the block into `(x, p)` unless its NIS exceeds `gate` (use `f64::INFINITY` for no gate).
    /// Joseph form, then symmetrised, so `p` stays symmetric positive definite.
    pub fn update(&self, x: &mut StateVector, p: &mut StateMatrix, gate: f64) -> UpdateOutcome {
        let y = self.innovation(x);
        // P Hᵀ is a column selection of P, H P Hᵀ a principal submatrix.
        let pht = SMatrix::<f64, STATE_DIM, M>::from_fn(|i, k| p[(i, self.indices[k])]);
        let s = SMatrix::<f64, M, M>::from_fn(|a, b| p[(self.indices[a], self.indices[b])]) + self.r;
        let Some(chol) = s.cholesky() else {
            return UpdateOutcome::Singular;
        };
        let nis = match &self.gate_r {
            None => y.dot(&chol.solve(&y)),
            Some(gr) => {
                let sg = SMatrix::<f64, M, M>::from_fn(|a, b| p[(self.indices[a], self.indices[b])]) + gr;
                match sg.cholesky() {
                    Some(c) => y.dot(&c.solve(&y)),
                    None => return UpdateOutcome::Singular,
                }
            }
        };
        if !nis.is_finite() {
            return UpdateOutcome::Singular;
        }
        if nis > gate {
            return UpdateOutcome::Gated { nis };
        }
        // K = P Hᵀ S⁻¹, from S Kᵀ = H P.
        let k = chol.solve(&pht.transpose()).transpose();
        *x += k * y;
        x[crate::model::YAW] = wrap_angle(x[crate::model::YAW]);
        let mut ikh = StateMatrix::identity();
        for (c, &j) in self.indices.iter().enumerate() {
            for i in 0..STATE_DIM {
                ikh[(i, j)] -= k[(i, c)];
            }
        }
        *p = ikh * *p * ikh.transpose() + k * self.r * k.transpose();
        symmetrize(p);
        UpdateOutcome::Fused { nis }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{X, Y, YAW, Z};

    fn spd() -> StateMatrix {
        let a =
            StateMatrix::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 * 0.1 + if i == j { 1.0 } else { 0.0 });
        a * a.transpose()
    }

    #[test]
    fn sequential_blocks_equal_the_stacked_update_of_eq_6() {
        let x0 = StateVector::from_column_slice(&[1.0, 2.0, 3.0, 0.5, 0.1, 0.2, 0.0, 0.01]);
        let p0 = spd();
        let fix = Block {
            z: nalgebra::Vector3::new(1.5, 1.7, 3.2),
            indices: [X, Y, Z],
            r: nalgebra::Matrix3::new(0.5, 0.1, 0.05, 0.1, 0.4, 0.02, 0.05, 0.02, 0.3),
            angle_row: None,
            gate_r: None,
        };
        let compass = Block {
            z: nalgebra::Vector1::new(0.6),
            indices: [YAW],
            r: nalgebra::Matrix1::new(0.01),
            angle_row: Some(0),
            gate_r: None,
        };
        let (mut x, mut p) = (x0, p0);
        fix.update(&mut x, &mut p, f64::INFINITY);
        compass.update(&mut x, &mut p, f64::INFINITY);

        // Stacked: H (4×8), R block-diagonal, standard Kalman form.
        let mut h = SMatrix::<f64, 4, 8>::zeros();
        h.fixed_view_mut::<3, 8>(0, 0).copy_from(&fix.h());
        h.fixed_view_mut::<1, 8>(3, 0).copy_from(&compass.h());
        let mut r = nalgebra::Matrix4::zeros();
        r.fixed_view_mut::<3, 3>(0, 0).copy_from(&fix.r);
        r[(3, 3)] = 0.01;
        let z = nalgebra::Vector4::new(1.5, 1.7, 3.2, 0.6);
        let s = h * p0 * h.transpose() + r;
        let k = p0 * h.transpose() * s.try_inverse().unwrap();
        let xs = x0 + k * (z - h * x0);
        let ps = (StateMatrix::identity() - k * h) * p0;
        assert!((x - xs).abs().max() < 1e-12);
        assert!((p - ps).abs().max() < 1e-12);
    }

    #[test]
    fn heading_innovation_wraps_across_north() {
        let mut x = StateVector::zeros();
        x[YAW] = 3.1;
        let mut p = StateMatrix::identity() * 0.01;
        let b = Block {
            z: nalgebra::Vector1::new(-3.1),
            indices: [YAW],
            r: nalgebra::Matrix1::new(0.01),
            angle_row: Some(0),
            gate_r: None,
        };
        assert!(matches!(
            b.update(&mut x, &mut p, 9.0),
            UpdateOutcome::Fused { .. }
        ));
        // Halfway between 3.1 and -3.1 the short way round is ±π.
        assert!((x[YAW].abs() - std::f64::consts::PI).abs() < 1e-9, "{}", x[YAW]);
    }

    #[test]
    fn gated_block_changes_nothing() {
        let mut x = StateVector::zeros();
        let mut p = StateMatrix::identity();
        let b = Block {
            z: nalgebra::Vector1::new(10.0),
            indices: [Z],
            r: nalgebra::Matrix1::new(1.0),
            angle_row: None,
            gate_r: None,
        };
        let out = b.update(&mut x, &mut p, 9.0);
        assert!(matches!(out, UpdateOutcome::Gated { nis } if (nis - 50.0).abs() < 1e-9));
        assert_eq!((x, p), (StateVector::zeros(), StateMatrix::identity()));
    }
}
