//! RANSAC (Fischler & Bolles 1981), written once for every model we fit.
//!
//! Key decision: the loop is split into three orthogonal parts so each can vary alone: an [`Estimator`]
//! (a model from a minimal sample, the residual of each datum under a model), a [`Consensus`] (residuals →
//! a score and an inlier mask: plain inlier count or MSAC's truncated quadratic), and a [`Sampler`] (which
//! minimal subsets to draw: uniform here, PROSAC-like orderings later). The adaptive stopping rule (stop when
//! the chance of having missed an all-inlier sample falls below 1 − confidence) lives in the loop, once.
//!
//! The consensus is where the inlier threshold lives, so it is also where a threshold can be *chosen*:
//! [`AContrario`] takes, per model, the threshold that makes its consensus least likely to be chance
//! (Moisan & Stival 2004; Moisan, Moulon & Monasse 2012), so that a pair of real photographs, whose relief
//! spreads the residuals of any one homography over several pixels, is scored on its own evidence rather
//! than on a threshold set for flat views.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Fits a model from a minimal sample and scores data under it.
pub trait Estimator {
    /// The model (e.g. a homography).
    type Model: Clone;
    /// One datum (e.g. a point correspondence).
    type Datum;
    /// Size of a minimal sample.
    const SAMPLE_SIZE: usize;
    /// The model through the data at `sample`; `None` for a degenerate sample.
    fn fit(&self, data: &[Self::Datum], sample: &[usize]) -> Option<Self::Model>;
    /// Squared residual of every datum under `model`, written into `out` (same length as `data`).
    fn residuals(&self, model: &Self::Model, data: &[Self::Datum], out: &mut [f64]);
}

/// Turns residuals into a score (higher is better) and an inlier mask.
pub trait Consensus {
    /// Scores `residuals_sq`, writing the inlier mask; returns (score, inlier count).
    fn score(&self, residuals_sq: &[f64], inliers: &mut [bool]) -> (f64, usize);
}

/// Draws minimal samples.
pub trait Sampler {
    /// Writes `out.len()` distinct indices below `n`.
    fn sample(&mut self, n: usize, out: &mut [usize]);
}

/// Inliers are residuals below a threshold; the score is their number.
#[derive(Debug, Clone, Copy)]
pub struct InlierCount {
    /// Squared inlier threshold.
    pub threshold_sq: f64,
}

impl Consensus for InlierCount {
    fn score(&self, r: &[f64], inliers: &mut [bool]) -> (f64, usize) {
        let mut n = 0;
        for (m, &e) in inliers.iter_mut().zip(r) {
            *m = e < self.threshold_sq;
            n += *m as usize;
        }
        (n as f64, n)
    }
}

/// MSAC (Torr & Zisserman 2000): every datum costs min(r², t²), so among models with as many inliers the
/// tighter one wins.
#[derive(Debug, Clone, Copy)]
pub struct Msac {
    /// Squared inlier threshold.
    pub threshold_sq: f64,
}

impl Consensus for Msac {
    fn score(&self, r: &[f64], inliers: &mut [bool]) -> (f64, usize) {
        let mut n = 0;
        let mut cost = 0.0;
        for (m, &e) in inliers.iter_mut().zip(r) {
            *m = e < self.threshold_sq;
            n += *m as usize;
            cost += e.min(self.threshold_sq);
        }
        (-cost, n)
    }
}

/// A-contrario consensus (AC-RANSAC / ORSA): for a model and its `n` residuals sorted ascending, the
/// number of false alarms of taking the `k` smallest as inliers is
///
/// NFA(k) = (n − s) · C(n, k) · C(k, s) · (π e_k² / A)^(k − s),
///
/// with `s` the minimal sample size, `e_k` the `k`-th smallest residual (a distance in pixels) and `A` the
/// image area: the expected number of models, over all the ways to pick a sample and a consensus, that
/// would gather `k` points within `e_k` if the matches were uniformly random. The score is −log₁₀ of the
/// smallest NFA over `k`; its `k` sets the inliers, so the threshold adapts to each model and each pair.
/// Residuals given to [`Consensus::score`] are squared *symmetric* transfer errors (two images), halved
/// here into a mean squared distance per image.
#[derive(Debug)]
pub struct AContrario {
    /// Minimal sample size of the model (4 for a homography).
    pub sample_size: usize,
    /// log₁₀(π / A), with A the image area in pixels².
    log_alpha0: f64,
    /// The largest threshold considered, pixels²: a consensus spread wider than this is not one model.
    max_sq: f64,
    /// log₁₀ k! for k = 0..=n (grown on demand).
    log_fact: std::cell::RefCell<Vec<f64>>,
    /// Scratch: the sorted residuals.
    sorted: std::cell::RefCell<Vec<f64>>,
}

/// What the a-contrario rule says about one model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AContrarioFit {
    /// log₁₀ of the smallest number of false alarms (below 0: fewer than one expected by chance).
    pub log10_nfa: f64,
    /// The chosen inlier threshold on the per-image distance, pixels.
    pub threshold_px: f64,
    /// Number of inliers at that threshold.
    pub inliers: usize,
}

impl AContrario {
    /// The rule for models of `sample_size` points on an image of `area_px` pixels², considering
    /// thresholds up to `max_threshold_px`.
    pub fn new(sample_size: usize, area_px: f64, max_threshold_px: f64) -> Self {
        Self {
            sample_size,
            log_alpha0: (std::f64::consts::PI / area_px.max(1.0)).log10(),
            max_sq: max_threshold_px * max_threshold_px,
            log_fact: std::cell::RefCell::new(vec![0.0]),
            sorted: std::cell::RefCell::new(Vec::new()),
        }
    }

    /// The best NFA of a model from its squared symmetric residuals; `None` when fewer than
    /// `sample_size + 1` residuals are finite and under the largest threshold.
    pub fn evaluate(&self, residuals_sq: &[f64]) -> Option<AContrarioFit> {
        let n = residuals_sq.len();
        let s = self.sample_size;
        let mut lf = self.log_fact.borrow_mut();
        while lf.len() <= n {
            let k = lf.len();
            let v = lf[k - 1] + (k as f64).log10();
            lf.push(v);
        }
        let mut sorted = self.sorted.borrow_mut();
        sorted.clear();
        sorted.extend(
            residuals_sq
                .iter()
                .map(|r| 0.5 * r)
                .filter(|r| r.is_finite() && *r <= self.max_sq),
        );
        if sorted.len() <= s {
            return None;
        }
        sorted.sort_unstable_by(f64::total_cmp);
        let log_ns = ((n - s) as f64).log10();
        let mut best: Option<AContrarioFit> = None;
        for (i, &e2) in sorted.iter().enumerate().skip(s) {
            let k = i + 1;
            // An exact fit (a residual of zero) cannot be scored by its spread; the next one can.
            let e2 = e2.max(1e-6);
            let log_comb = lf[n] - lf[k] - lf[n - k] + lf[k] - lf[s] - lf[k - s];
            let l = log_ns + log_comb + (k - s) as f64 * (self.log_alpha0 + e2.log10());
            if best.is_none_or(|b| l < b.log10_nfa) {
                best = Some(AContrarioFit {
                    log10_nfa: l,
                    threshold_px: e2.sqrt(),
                    inliers: k,
                });
            }
        }
        best
    }
}

impl Consensus for AContrario {
    fn score(&self, r: &[f64], inliers: &mut [bool]) -> (f64, usize) {
        let Some(fit) = self.evaluate(r) else {
            inliers.iter_mut().for_each(|m| *m = false);
            return (f64::NEG_INFINITY, 0);
        };
        let t2 = 2.0 * fit.threshold_px * fit.threshold_px;
        let mut n = 0;
        for (m, &e) in inliers.iter_mut().zip(r) {
            *m = e <= t2;
            n += *m as usize;
        }
        (-fit.log10_nfa, n)
    }
}

/// Uniform sampling without replacement from a seeded ChaCha generator (deterministic).
#[derive(Debug, Clone)]
pub struct UniformSampler {
    rng: ChaCha8Rng,
}

impl UniformSampler {
    /// A sampler seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        use rand::SeedableRng;
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Sampler for UniformSampler {
    fn sample(&mut self, n: usize, out: &mut [usize]) {
        let k = out.len();
        let mut filled = 0;
        while filled < k {
            let c = self.rng.random_range(0..n);
            if !out[..filled].contains(&c) {
                out[filled] = c;
                filled += 1;
            }
        }
    }
}

/// Limits of the loop.
#[derive(Debug, Clone, Copy)]
pub struct RansacConfig {
    /// Never more iterations than this.
    pub max_iterations: usize,
    /// Never fewer than this (guards the adaptive rule against a lucky early sample).
    pub min_iterations: usize,
    /// Probability of having drawn at least one all-inlier sample when the loop stops.
    pub confidence: f64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self {
            max_iterations: 2000,
            min_iterations: 50,
            confidence: 0.999,
        }
    }
}

/// The best model found.
#[derive(Debug, Clone)]
pub struct RansacResult<M> {
    /// The model of the best minimal sample (refit on the inliers is the caller's business).
    pub model: M,
    /// Inlier mask over the data.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub inlier_count: usize,
    /// Iterations run.
    pub iterations: usize,
}

/// Iterations needed so that an all-inlier sample of size `s` was drawn with probability `confidence`
/// when a fraction `w` of the data are inliers.
pub fn adaptive_iterations(w: f64, s: usize, confidence: f64) -> usize {
    let ws = w.clamp(0.0, 1.0).powi(s as i32);
    if ws <= f64::EPSILON {
        return usize::MAX;
    }
    if ws >= 1.0 - 1e-12 {
        return 1;
    }
    ((1.0 - confidence).ln() / (1.0 - ws).ln()).ceil().max(1.0) as usize
}

/// Runs RANSAC; `None` when there are fewer data than a minimal sample or no sample gave a model.
pub fn ransac<E: Estimator, C: Consensus, S: Sampler>(
    estimator: &E,
    consensus: &C,
    sampler: &mut S,
    data: &[E::Datum],
    config: &RansacConfig,
) -> Option<RansacResult<E::Model>> {
    let n = data.len();
    if n < E::SAMPLE_SIZE {
        return None;
    }
    let mut sample = vec![0usize; E::SAMPLE_SIZE];
    let mut residuals = vec![0.0; n];
    let mut mask = vec![false; n];
    let mut best: Option<(f64, RansacResult<E::Model>)> = None;
    let mut needed = config.max_iterations;
    let mut it = 0;
    while it < needed.max(config.min_iterations).min(config.max_iterations) {
        it += 1;
        sampler.sample(n, &mut sample);
        let Some(model) = estimator.fit(data, &sample) else {
            continue;
        };
        estimator.residuals(&model, data, &mut residuals);
        let (score, count) = consensus.score(&residuals, &mut mask);
        if best.as_ref().is_none_or(|(s, _)| score > *s) {
            needed = adaptive_iterations(count as f64 / n as f64, E::SAMPLE_SIZE, config.confidence);
            match &mut best {
                Some((s, r)) => {
                    *s = score;
                    r.model = model;
                    r.inliers.copy_from_slice(&mask);
                    r.inlier_count = count;
                }
                None => {
                    best = Some((
                        score,
                        RansacResult {
                            model,
                            inliers: mask.clone(),
                            inlier_count: count,
                            iterations: 0,
                        },
                    ))
                }
            }
        }
    }
    best.map(|(_, mut r)| {
        r.iterations = it;
        r
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 1-d line y = a x + b, to test the loop apart from any image model.
    struct Line;
    impl Estimator for Line {
        type Model = (f64, f64);
        type Datum = (f64, f64);
        const SAMPLE_SIZE: usize = 2;
        fn fit(&self, d: &[(f64, f64)], s: &[usize]) -> Option<(f64, f64)> {
            let ((x0, y0), (x1, y1)) = (d[s[0]], d[s[1]]);
            if (x1 - x0).abs() < 1e-9 {
                return None;
            }
            let a = (y1 - y0) / (x1 - x0);
            Some((a, y0 - a * x0))
        }
        fn residuals(&self, m: &(f64, f64), d: &[(f64, f64)], out: &mut [f64]) {
            for (o, &(x, y)) in out.iter_mut().zip(d) {
                *o = (y - m.0 * x - m.1).powi(2);
            }
        }
    }

    #[test]
    fn finds_the_line_among_sixty_percent_outliers_and_stops_early() {
        let mut data: Vec<(f64, f64)> = (0..40).map(|i| (i as f64, 2.0 * i as f64 - 3.0)).collect();
        data.extend((0..60).map(|i| (i as f64 * 0.7, ((i * 37) % 101) as f64)));
        let r = ransac(
            &Line,
            &Msac { threshold_sq: 0.01 },
            &mut UniformSampler::new(1),
            &data,
            &RansacConfig::default(),
        )
        .unwrap();
        assert!((r.model.0 - 2.0).abs() < 1e-9 && (r.model.1 + 3.0).abs() < 1e-9);
        assert_eq!(r.inlier_count, 40);
        assert!(r.iterations < 200, "{} iterations", r.iterations);
    }

    #[test]
    fn a_contrario_threshold_follows_the_inliers_noise_and_rejects_chance() {
        // 60 inliers with residuals spread up to 3 px (as relief spreads them), 140 uniform outliers
        // over a 1000 × 1000 image: the chosen threshold covers the inliers and stops before the outliers.
        let mut r: Vec<f64> = (0..60).map(|i| 2.0 * (0.05 * i as f64).powi(2)).collect();
        r.extend((0..140).map(|i| 2.0 * (40.0 + 3.0 * i as f64).powi(2)));
        let ac = AContrario::new(4, 1e6, 100.0);
        let fit = ac.evaluate(&r).unwrap();
        assert_eq!(fit.inliers, 60, "{fit:?}");
        assert!(fit.log10_nfa < -20.0, "{fit:?}");
        // Residuals that are all chance (uniform distances over the image) have no meaningful consensus.
        let chance: Vec<f64> = (0..200)
            .map(|i| 2.0 * 1e6 / std::f64::consts::PI * ((i as f64 + 0.5) / 200.0))
            .collect();
        let fit = AContrario::new(4, 1e6, 1e4).evaluate(&chance).unwrap();
        assert!(fit.log10_nfa > 0.0, "{fit:?}");
    }

    #[test]
    fn adaptive_count_matches_the_closed_form() {
        // w = 0.5, s = 4, p = 0.99: ln(0.01)/ln(1 − 1/16) = 71.4 → 72.
        assert_eq!(adaptive_iterations(0.5, 4, 0.99), 72);
        assert_eq!(adaptive_iterations(1.0, 4, 0.99), 1);
    }
}
