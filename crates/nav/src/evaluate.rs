//! Checking a trajectory against simulator truth: horizontal RMSE, the average normalised estimation
//! error squared (NEES) with its χ² 95 % band, and how often truth lies inside the 3σ ellipse.
//!
//! The samples of a trajectory are strongly correlated in time (10 Hz output, errors that live for
//! tens of seconds), so the χ² band of the average NEES is computed for the *effective* number of
//! independent samples, estimated from the autocorrelation of the NEES series (initial positive
//! sequence, as for Monte-Carlo chains). With independent samples it reduces to the textbook band.

use crate::navigator::NavEstimate;
use nalgebra::{Matrix2, Vector2};
use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use types::{Time, TruthPose, VehicleFix, wrap_angle};

/// Truth poses, sorted by time, interpolated linearly between samples.
#[derive(Debug, Clone)]
pub struct Truth {
    poses: Vec<TruthPose>,
}

impl Truth {
    /// Truth from the `truth_pose` messages of a dive (any order; non-finite ones are dropped).
    pub fn new(mut poses: Vec<TruthPose>) -> Self {
        poses.retain(|p| p.time.is_finite() && p.x.is_finite() && p.y.is_finite());
        poses.sort_by(|a, b| a.time.total_cmp(&b.time));
        Self { poses }
    }

    /// Truth from the `truth_pose` messages among a dive's messages.
    pub fn from_messages(messages: &[types::Message]) -> Self {
        Self::new(
            messages
                .iter()
                .filter_map(|m| match m {
                    types::Message::TruthPose(p) => Some(*p),
                    _ => None,
                })
                .collect(),
        )
    }

    /// True when no pose is known.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Position (x, y, z) and yaw at `t`; `None` outside the sampled span.
    pub fn at(&self, t: Time) -> Option<([f64; 3], f64)> {
        let i = self.poses.partition_point(|p| p.time <= t);
        if i == 0 || (i == self.poses.len() && self.poses[i - 1].time < t) {
            return None;
        }
        let a = &self.poses[i - 1];
        if i == self.poses.len() || a.time == t {
            return Some(([a.x, a.y, a.z], a.yaw));
        }
        let b = &self.poses[i];
        let s = (t - a.time) / (b.time - a.time);
        let l = |u: f64, v: f64| u + s * (v - u);
        Some((
            [l(a.x, b.x), l(a.y, b.y), l(a.z, b.z)],
            wrap_angle(a.yaw + s * wrap_angle(b.yaw - a.yaw)),
        ))
    }
}

/// How a horizontal trajectory compares with truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// Samples compared (those inside the truth span).
    pub samples: usize,
    /// Root-mean-square horizontal error, m.
    pub rmse_horizontal_m: f64,
    /// Average NEES of the horizontal position (2 degrees of freedom: 2.0 for a consistent filter).
    pub anees: f64,
    /// Effective number of independent samples behind the average.
    pub effective_samples: f64,
    /// χ² 95 % band of the average NEES for that many samples.
    pub anees_band: (f64, f64),
    /// Fraction of samples with truth inside the 3σ horizontal ellipse (Mahalanobis² ≤ 9; 98.9 % for a
    /// consistent Gaussian).
    pub inside_3sigma: f64,
}

impl Evaluation {
    /// The average NEES is inside its band: neither over- nor under-confident.
    pub fn anees_consistent(&self) -> bool {
        self.anees >= self.anees_band.0 && self.anees <= self.anees_band.1
    }
}

/// One line of the figures, as the tests and studies print them.
impl std::fmt::Display for Evaluation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rmse {:.3} m  anees {:.2} band ({:.2}, {:.2}) n_eff {:.0}  inside 3σ {:.1}%",
            self.rmse_horizontal_m,
            self.anees,
            self.anees_band.0,
            self.anees_band.1,
            self.effective_samples,
            100.0 * self.inside_3sigma
        )
    }
}

/// Compares `(time, horizontal mean, horizontal covariance)` samples with truth. `None` when no sample
/// falls inside the truth span or a covariance is singular everywhere.
pub fn evaluate_horizontal(
    samples: impl IntoIterator<Item = (Time, Vector2<f64>, Matrix2<f64>)>,
    truth: &Truth,
) -> Option<Evaluation> {
    let mut se = 0.0;
    let mut nees = Vec::new();
    let mut inside = 0usize;
    for (t, mean, cov) in samples {
        let Some((p, _)) = truth.at(t) else { continue };
        let Some(chol) = cov.cholesky() else { continue };
        let e = mean - Vector2::new(p[0], p[1]);
        se += e.norm_squared();
        let d2 = e.dot(&chol.solve(&e));
        inside += usize::from(d2 <= 9.0);
        nees.push(d2);
    }
    let n = nees.len();
    if n == 0 {
        return None;
    }
    let anees = nees.iter().sum::<f64>() / n as f64;
    let neff = effective_samples(&nees);
    let band = band(2.0, neff);
    Some(Evaluation {
        samples: n,
        rmse_horizontal_m: (se / n as f64).sqrt(),
        anees,
        effective_samples: neff,
        anees_band: band,
        inside_3sigma: inside as f64 / n as f64,
    })
}

/// Pools evaluations of independent runs (Monte-Carlo seeds) into one: sample-weighted RMSE, average
/// NEES and containment, effective samples added, and the band for the pooled count.
pub fn pool(runs: &[Evaluation]) -> Option<Evaluation> {
    let n: usize = runs.iter().map(|e| e.samples).sum();
    if n == 0 {
        return None;
    }
    let w =
        |f: &dyn Fn(&Evaluation) -> f64| runs.iter().map(|e| e.samples as f64 * f(e)).sum::<f64>() / n as f64;
    let neff: f64 = runs.iter().map(|e| e.effective_samples).sum();
    Some(Evaluation {
        samples: n,
        rmse_horizontal_m: w(&|e| e.rmse_horizontal_m.powi(2)).sqrt(),
        anees: w(&|e| e.anees),
        effective_samples: neff,
        anees_band: band(2.0, neff),
        inside_3sigma: w(&|e| e.inside_3sigma),
    })
}

/// The χ² 95 % band of an average NEES of `dof` degrees of freedom over `neff` independent samples.
/// Pooling dives with one sample each (the least a dive holds: its error is dominated by the fix's
/// slowly wandering error, shared by the whole track) gives the conservative band of a Monte-Carlo set.
pub fn anees_band(dof: f64, neff: f64) -> (f64, f64) {
    band(dof, neff)
}

fn band(dof: f64, neff: f64) -> (f64, f64) {
    ChiSquared::new(dof * neff)
        .map(|c| (c.inverse_cdf(0.025) / neff, c.inverse_cdf(0.975) / neff))
        .unwrap_or((0.0, f64::INFINITY))
}

/// Evaluates navigator estimates.
pub fn evaluate_estimates(estimates: &[NavEstimate], truth: &Truth) -> Option<Evaluation> {
    evaluate_horizontal(
        estimates.iter().map(|e| {
            (
                e.time,
                e.state.mean.fixed_rows::<2>(0).into_owned(),
                e.state.cov.fixed_view::<2, 2>(0, 0).into_owned(),
            )
        }),
        truth,
    )
}

/// Evaluates raw absolute fixes with their own covariances, at the time they refer to.
pub fn evaluate_fixes(fixes: &[VehicleFix], truth: &Truth) -> Option<Evaluation> {
    evaluate_horizontal(
        fixes.iter().map(|f| {
            let c = types::cov3_to_matrix(&f.covariance);
            (
                f.time,
                Vector2::new(f.x, f.y),
                c.fixed_view::<2, 2>(0, 0).into_owned(),
            )
        }),
        truth,
    )
}

/// Effective sample size of a correlated series: n / (1 + 2 Σ ρ_k), summing the autocorrelations in
/// pairs while the pair sums stay positive (Geyer's initial positive sequence).
pub fn effective_samples(series: &[f64]) -> f64 {
    let n = series.len();
    if n < 4 {
        return n as f64;
    }
    let mean = series.iter().sum::<f64>() / n as f64;
    let c: Vec<f64> = series.iter().map(|v| v - mean).collect();
    let var = c.iter().map(|v| v * v).sum::<f64>() / n as f64;
    if var <= 0.0 {
        return n as f64;
    }
    let rho = |k: usize| c[..n - k].iter().zip(&c[k..]).map(|(a, b)| a * b).sum::<f64>() / (n as f64 * var);
    let mut sum = 0.0;
    let mut k = 1;
    while k + 1 < n {
        let pair = rho(k) + rho(k + 1);
        if pair <= 0.0 {
            break;
        }
        sum += pair;
        k += 2;
    }
    (n as f64 / (1.0 + 2.0 * sum)).clamp(1.0, n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn pose(t: f64, x: f64, y: f64) -> TruthPose {
        TruthPose {
            time: t,
            x,
            y,
            z: 0.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
            u: 0.0,
            v: 0.0,
            w: 0.0,
            r: 0.0,
        }
    }

    #[test]
    fn consistent_gaussian_samples_pass_and_overconfident_ones_fail() {
        let truth = Truth::new(
            (0..2001)
                .map(|i| pose(i as f64 * 0.5, 0.1 * i as f64, 1.0))
                .collect(),
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = Normal::new(0.0, 1.0).unwrap();
        let cov = Matrix2::new(0.5, 0.2, 0.2, 0.3);
        let l = cov.cholesky().unwrap().l();
        let samples: Vec<_> = (0..1000)
            .map(|i| {
                let t = i as f64 + 0.25;
                let (p, _) = truth.at(t).unwrap();
                let e = l * Vector2::new(n.sample(&mut rng), n.sample(&mut rng));
                (t, Vector2::new(p[0], p[1]) + e, cov)
            })
            .collect();
        let ev = evaluate_horizontal(samples.clone(), &truth).unwrap();
        assert_eq!(ev.samples, 1000);
        assert!(ev.anees_consistent(), "{ev:?}");
        assert!(ev.inside_3sigma > 0.97, "{ev:?}");
        assert!((ev.rmse_horizontal_m - 0.8f64.sqrt()).abs() < 0.08, "{ev:?}");
        let over = evaluate_horizontal(samples.into_iter().map(|(t, m, c)| (t, m, c * 0.5)), &truth).unwrap();
        assert!(!over.anees_consistent(), "{over:?}");
    }

    #[test]
    fn correlated_series_have_fewer_effective_samples() {
        let white: Vec<f64> = (0..1000).map(|i| ((i * 7919) % 1000) as f64).collect();
        let smooth: Vec<f64> = (0..1000).map(|i| (i as f64 / 50.0).sin()).collect();
        assert!(effective_samples(&white) > 300.0);
        assert!(effective_samples(&smooth) < 50.0);
    }

    #[test]
    fn truth_interpolates_and_refuses_outside() {
        let truth = Truth::new(vec![pose(1.0, 0.0, 0.0), pose(0.0, 2.0, 0.0)]);
        assert_eq!(truth.at(0.5).unwrap().0[0], 1.0);
        assert!(truth.at(-0.1).is_none() && truth.at(1.1).is_none());
        assert_eq!(truth.at(1.0).unwrap().0[0], 0.0);
    }
}
