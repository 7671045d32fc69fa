//! Is there lens distortion left in the ACFR frames, or did the vehicle's processing chain undistort them
//! before writing their georeference? An estimator independent of the bundle adjustment: the verified
//! matches of every consecutive pair of a run, each pair mapped by its own homography (the plane the
//! pair's bottom is closest to), with one radial distortion shared by all the run's frames undistorting
//! both ends first. A homography cannot mimic a distortion symmetric about the image centre in both
//! frames, and relief's parallax is along the baseline, not about the centre; so a lens left in the
//! images shows as a k1 of one sign that lowers every run's residual far beyond the one parameter it
//! adds, pair after pair, on five different bottoms (flat sand and rugose rock alike), while undistorted
//! frames give k1 ≈ 0 and no gain. The runs come from five datasets (five deployments, maybe five
//! cameras or housings), so their k1 need not be equal. A pincushion (k1 > 0) is what a lens behind a
//! flat port shows: the refraction alone gives k1 = (n² − 1)/2 ≈ 0.38, less the lens's own barrel.

use inspecsub_mosaic as mosaic;

use mosaic::features::{Surf, load_gray};
use mosaic::homography::{Correspondence, apply, dlt, refine_lm};
use mosaic::matching::{Gate, match_features};
use mosaic::register::{PreparedImage, RegisterConfig, register_pair};

use crate::acfr::{acfr, runs};

/// The focal length the radial terms are normalised by: the 42° horizontal field of view that
/// `--frames` assumes for these 1360-px frames (the bundle adjustment's, so the two k1 compare).
fn focal_px(width: f64) -> f64 {
    0.5 * width / 21f64.to_radians().tan()
}

/// A match farther than this from where the pair's registered homography puts it is left out, pixels:
/// it bounds relief's parallax, not the lens (at most ~25 px at the corners for k1 = 0.3).
const GATE_PX: f64 = 40.0;

/// Residuals above this after the fit are not the lens's (mismatches, parallax of tall relief), pixels.
const INLIER_PX: f64 = 6.0;

/// Frames of each run used (their consecutive pairs): the first four keep the test quick (five and the
/// eight give the same verdict).
const FRAMES: usize = 4;

/// The lens: pixel = c + f·u·(1 + k1 |u|²) for the undistorted normalised point u.
#[derive(Clone, Copy)]
struct Lens {
    c: [f64; 2],
    f: f64,
    k1: f64,
}

impl Lens {
    /// The undistorted pixel of observed pixel `p` (fixed-point inversion: converges for |k1 r²| < 0.3).
    fn undistort(&self, p: [f64; 2]) -> [f64; 2] {
        let d = [(p[0] - self.c[0]) / self.f, (p[1] - self.c[1]) / self.f];
        let mut u = d;
        for _ in 0..20 {
            let r2 = u[0] * u[0] + u[1] * u[1];
            let s = 1.0 + self.k1 * r2;
            u = [d[0] / s, d[1] / s];
        }
        [self.c[0] + self.f * u[0], self.c[1] + self.f * u[1]]
    }
}

/// Each pair's matches, undistorted by `lens`, against their pair's least-squares homography: the squared
/// forward transfer errors, all pairs together.
fn residuals_sq(pairs: &[Vec<Correspondence>], lens: &Lens) -> Vec<Vec<f64>> {
    pairs
        .iter()
        .map(|corr| {
            let und: Vec<Correspondence> = corr
                .iter()
                .map(|c| Correspondence {
                    a: lens.undistort(c.a),
                    b: lens.undistort(c.b),
                })
                .collect();
            let Some(h0) = dlt(&und) else {
                return vec![f64::INFINITY; und.len()];
            };
            let h = refine_lm(&h0, &und, 20);
            und.iter()
                .map(|c| {
                    let q = apply(&h, c.a);
                    (q[0] - c.b[0]).powi(2) + (q[1] - c.b[1]).powi(2)
                })
                .collect()
        })
        .collect()
}

fn rss(r: &[Vec<f64>]) -> (f64, usize) {
    let all = r.iter().flatten();
    (all.clone().sum(), all.count())
}

/// The scan's step in k1 (from −0.4 to 0.8).
const STEP: f64 = 0.04;

/// The k1 of least residual over `pairs`, by a scan then a parabola through the best three.
fn best_k1(pairs: &[Vec<Correspondence>], base: Lens) -> f64 {
    let ks: Vec<f64> = (-10..=20).map(|i| STEP * i as f64).collect();
    let costs: Vec<f64> = ks
        .iter()
        .map(|&k1| rss(&residuals_sq(pairs, &Lens { k1, ..base })).0)
        .collect();
    let i = (1..costs.len() - 1)
        .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))
        .unwrap();
    let (a, b, c) = (costs[i - 1], costs[i], costs[i + 1]);
    let den = a - 2.0 * b + c;
    let t = if den > 0.0 { 0.5 * (a - c) / den } else { 0.0 };
    ks[i] + STEP * t.clamp(-1.0, 1.0)
}

/// The verified matches of a pair of frames, as observed (distorted) pixels.
fn pair_matches(a: &PreparedImage, b: &PreparedImage, cfg: &RegisterConfig) -> Vec<Correspondence> {
    let r = register_pair(a, b, None, cfg, cfg.seed).unwrap_or_else(|e| panic!("{e}"));
    let gate = Gate {
        homography: r.homography,
        radius_px: GATE_PX,
    };
    match_features(&a.features, &b.features, Some(&gate), &cfg.matching)
        .iter()
        .map(|m| {
            let (p, q) = (&a.features.keypoints[m.a], &b.features.keypoints[m.b]);
            Correspondence {
                a: [p.x, p.y],
                b: [q.x, q.y],
            }
        })
        .collect()
}

/// Keeps the matches within [`INLIER_PX`] of their pair's fit under `lens`.
fn inliers(pairs: &[Vec<Correspondence>], lens: &Lens) -> Vec<Vec<Correspondence>> {
    let r = residuals_sq(pairs, lens);
    pairs
        .iter()
        .zip(&r)
        .map(|(p, r)| {
            p.iter()
                .zip(r)
                .filter(|(_, e)| **e < INLIER_PX * INLIER_PX)
                .map(|(c, _)| *c)
                .collect()
        })
        .collect()
}

/// One run's verdict.
struct RunLens {
    k1: f64,
    rms_held_px: f64,
    rms_free_px: f64,
    /// (RSS₀ − RSS₁) / (RSS₁ / (N − p)): the F statistic of the one parameter added.
    f_stat: f64,
    /// k1 of each pair alone.
    per_pair: Vec<f64>,
}

fn run_lens(run: &std::path::Path, cfg: &RegisterConfig, detector: &Surf) -> RunLens {
    let imgs: Vec<PreparedImage> = (1..=FRAMES)
        .map(|k| {
            let raw = load_gray(&run.join(format!("{k}.tif"))).unwrap_or_else(|e| panic!("{e}"));
            PreparedImage::new(&raw, None, detector, cfg).unwrap()
        })
        .collect();
    let (w, h) = (imgs[0].width() as f64, imgs[0].height() as f64);
    let base = Lens {
        c: [0.5 * (w - 1.0), 0.5 * (h - 1.0)],
        f: focal_px(w),
        k1: 0.0,
    };
    let raw: Vec<Vec<Correspondence>> = (0..FRAMES - 1)
        .map(|i| pair_matches(&imgs[i], &imgs[i + 1], cfg))
        .collect();
    // The inliers chosen with no lens, the lens fitted, the inliers chosen again with it: neither model
    // is favoured by which matches it is judged on.
    let k_first = best_k1(&inliers(&raw, &base), base);
    let set = inliers(&raw, &Lens { k1: k_first, ..base });
    let k1 = best_k1(&set, base);
    let (rss0, n) = rss(&residuals_sq(&set, &base));
    let (rss1, _) = rss(&residuals_sq(&set, &Lens { k1, ..base }));
    let p = 8 * set.len() + 1;
    let per_pair = set
        .iter()
        .map(|s| best_k1(std::slice::from_ref(s), base))
        .collect();
    RunLens {
        k1,
        rms_held_px: (rss0 / n as f64).sqrt(),
        rms_free_px: (rss1 / n as f64).sqrt(),
        f_stat: (rss0 - rss1) / (rss1 / (n - p) as f64),
        per_pair,
    }
}

#[test]
fn the_acfr_frames_keep_one_radial_distortion_across_five_bottoms() {
    let Some(root) = acfr() else { return };
    let cfg = RegisterConfig::default();
    let detector = Surf::new(cfg.surf.clone());
    let mut ks = Vec::new();
    for run in &runs(&root) {
        let name = run.file_name().unwrap().to_string_lossy().into_owned();
        let r = run_lens(run, &cfg, &detector);
        println!(
            "{name}: k1 {:.3} (pairs {:?}), residual {:.2} px with k1 = 0, {:.2} px with it, F {:.0}",
            r.k1,
            r.per_pair
                .iter()
                .map(|k| (k * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            r.rms_held_px,
            r.rms_free_px,
            r.f_stat
        );
        ks.push((name, r));
    }
    // Every run: the lens lowers the residual far beyond the one degree of freedom it adds (F ≫ 10.8,
    // χ²₁'s 99.9 % point; the residuals of one pair are correlated by its relief, hence the margin), and
    // at least two thirds of its pairs alone say the same sign.
    for (name, r) in &ks {
        let positive = r.per_pair.iter().filter(|&&k| k > 0.0).count();
        assert!(
            r.k1 > 0.0 && r.f_stat > 100.0 && positive * 3 >= 2 * r.per_pair.len(),
            "{name}: k1 {:.3}, F {:.1}, {positive} of {} pairs positive",
            r.k1,
            r.f_stat,
            r.per_pair.len()
        );
    }
}
