//! Gaussian estimates: a mean and its covariance, of any fixed dimension.

use nalgebra::{SMatrix, SVector};

/// A Gaussian estimate of an `N`-vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian<const N: usize> {
    /// The mean.
    pub mean: SVector<f64, N>,
    /// The covariance, symmetric positive (semi-)definite.
    pub cov: SMatrix<f64, N, N>,
}

impl<const N: usize> Gaussian<N> {
    /// A new estimate.
    pub fn new(mean: SVector<f64, N>, cov: SMatrix<f64, N, N>) -> Self {
        Self { mean, cov }
    }

    /// Squared Mahalanobis distance of `x` from the mean; `None` when the covariance is singular.
    pub fn mahalanobis2(&self, x: &SVector<f64, N>) -> Option<f64> {
        let d = x - self.mean;
        let chol = self.cov.cholesky()?;
        Some(d.dot(&chol.solve(&d)))
    }

    /// Standard deviation of component `i`.
    pub fn std(&self, i: usize) -> f64 {
        self.cov[(i, i)].max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    #[test]
    fn mahalanobis_of_one_sigma_on_an_axis_is_one() {
        let g = Gaussian::new(Vector2::new(1.0, 2.0), Matrix2::new(4.0, 0.0, 0.0, 9.0));
        assert!((g.mahalanobis2(&Vector2::new(3.0, 2.0)).unwrap() - 1.0).abs() < 1e-12);
        assert!((g.mahalanobis2(&Vector2::new(1.0, -1.0)).unwrap() - 1.0).abs() < 1e-12);
        assert!((g.std(1) - 3.0).abs() < 1e-12);
    }
}
