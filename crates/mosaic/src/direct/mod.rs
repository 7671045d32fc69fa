//! Direct (intensity-based) refinement of a pair homography over the overlap: "features find the
//! neighbourhood, all the pixels give the sub-pixel answer" (DESIGN.md, turbid water).
//!
//! Gauss–Newton on the sum over sampled pixels x of A of ρ((1+g)·B(H x) + b − A(x)), with ρ Huber's loss,
//! over the eight entries of H (h₃₃ = 1, in coordinates normalised per image for conditioning) plus a gain g
//! and bias b that absorb what is left of the lighting difference after normalisation; coarse to fine on a
//! 2×2-mean pyramid.
//!
//! Key decisions:
//! - Forward-additive Lucas–Kanade rather than inverse-compositional. The inverse-compositional trick
//!   precomputes the Hessian over a *fixed* template region, but here the overlap (the pixels of A whose
//!   warp lands in B) changes at every step and the photometric terms depend on the warped image, so the
//!   Hessian must be re-accumulated anyway; forward-additive then costs the same and has no composition to
//!   invert.
//! - Every level works on about the same number of samples ([`DirectConfig::samples_per_level`]): the
//!   coarsest level uses all its overlap pixels, finer levels keep the strongest-gradient pixel of each
//!   block of A (blocks sized so the count stays constant). Pixels on flat texture carry no information
//!   about the warp, so dropping them costs little accuracy and makes the cost independent of the image
//!   size (Engel et al.'s DSO selects pixels the same way). B's value and gradients are interleaved per
//!   pixel so one bilinear look-up reads all three.
//! - The result is accepted only if it lowers the photometric error and stays within a few pixels of the
//!   feature estimate — the feature solution is never made worse.

mod pyramid;
mod shift;

pub use pyramid::DirectPyramid;
pub use shift::{ShiftResult, ShiftSearchConfig, search_shift};

use crate::features::GrayImage;
use nalgebra::{Matrix3, SMatrix, SVector};
use pyramid::{Level, level_to_full};
use serde::{Deserialize, Serialize};

/// Parameters of the direct refinement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DirectConfig {
    /// Pyramid levels used (1 = full resolution only).
    pub levels: usize,
    /// Gauss–Newton iterations per coarse level, at most.
    pub max_iterations: usize,
    /// Gauss–Newton iterations at full resolution, at most.
    pub full_resolution_iterations: usize,
    /// Samples per level (finer levels keep the strongest-gradient pixel of each block to stay near this).
    pub samples_per_level: usize,
    /// Huber threshold on the intensity residual (normalised images span about [0, 1]).
    pub huber_delta: f64,
    /// Reject the result when it moves a corner of A by more than this from the feature estimate, pixels.
    pub max_corner_shift_px: f64,
    /// Stop at full resolution when the largest corner update of an iteration is below this, pixels.
    pub convergence_px: f64,
    /// Stop a coarse level when its largest corner update, in full-resolution pixels, is below this.
    pub coarse_convergence_px: f64,
    /// Require at least this fraction of A's pixels in the overlap.
    pub min_overlap_fraction: f64,
}

impl Default for DirectConfig {
    fn default() -> Self {
        Self {
            levels: 2,
            max_iterations: 6,
            full_resolution_iterations: 4,
            samples_per_level: 16_000,
            huber_delta: 0.1,
            max_corner_shift_px: 4.0,
            convergence_px: 0.02,
            coarse_convergence_px: 0.1,
            min_overlap_fraction: 0.1,
        }
    }
}

/// What the refinement did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectResult {
    /// The refined homography, A pixels → B pixels (equal to the input when not accepted).
    pub homography: Matrix3<f64>,
    /// Whether the refined homography was accepted.
    pub accepted: bool,
    /// RMS intensity residual over the full-resolution samples under the input homography.
    pub rms_before: f64,
    /// RMS intensity residual under the output homography.
    pub rms_after: f64,
    /// Full-resolution samples in the overlap.
    pub overlap_px: usize,
    /// Gauss–Newton iterations over all levels.
    pub iterations: usize,
    /// Largest displacement of A's corners between input and refined homography, pixels.
    pub corner_shift_px: f64,
}

/// A pixel of A used by the solver: normalised coordinates and its intensity.
#[derive(Clone, Copy)]
struct Sample {
    xn: f64,
    yn: f64,
    a: f32,
}

/// Normalisation of an image's pixel coordinates to about [−1, 1].
fn coord_norm(w: usize, h: usize) -> Matrix3<f64> {
    let s = 2.0 / w.max(h) as f64;
    Matrix3::new(
        s,
        0.0,
        -s * (w as f64 - 1.0) / 2.0,
        0.0,
        s,
        -s * (h as f64 - 1.0) / 2.0,
        0.0,
        0.0,
        1.0,
    )
}

fn corners(w: usize, h: usize) -> [[f64; 2]; 4] {
    let (w, h) = ((w - 1) as f64, (h - 1) as f64);
    [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]
}

fn max_corner_distance(h1: &Matrix3<f64>, h2: &Matrix3<f64>, w: usize, hh: usize) -> f64 {
    corners(w, hh)
        .iter()
        .map(|&c| {
            let (p, q) = (crate::homography::apply(h1, c), crate::homography::apply(h2, c));
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}

/// The warp of one level in the solver's parameterisation: normalised A → normalised B (h₃₃ = 1), and the
/// affine map from normalised B back to B's pixels.
#[derive(Clone, Copy)]
struct Warp {
    hn: Matrix3<f64>,
    /// Pixel = p_n / s + c.
    inv_s: f64,
    cu: f64,
    cv: f64,
}

impl Warp {
    fn new(h_pix: &Matrix3<f64>, na: &Matrix3<f64>, nb: &Matrix3<f64>) -> Option<Self> {
        let mut hn = nb * h_pix * na.try_inverse()?;
        if hn[(2, 2)].abs() < 1e-12 {
            return None;
        }
        hn /= hn[(2, 2)];
        let s = nb[(0, 0)];
        Some(Self {
            hn,
            inv_s: 1.0 / s,
            cu: -nb[(0, 2)] / s,
            cv: -nb[(1, 2)] / s,
        })
    }

    fn to_pixels(self, na: &Matrix3<f64>, nb: &Matrix3<f64>) -> Option<Matrix3<f64>> {
        Some(nb.try_inverse()? * self.hn * na)
    }
}

/// The last point of a Levenberg–Marquardt run whose cost was not raised, with its normal equations.
struct Accepted {
    cost: f64,
    jtj: [f64; 55],
    jtr: [f64; 10],
    warp: Warp,
    gain_bias: (f64, f64),
}

/// Photometric sums over the samples: Σρ, Σr², count.
#[derive(Clone, Copy, Default)]
struct Cost {
    robust: f64,
    sq: f64,
    n: usize,
}

/// Accumulates the cost and, when `normal` is given, the normal equations (upper triangle, packed).
fn accumulate(
    samples: &[Sample],
    b: &Level,
    warp: &Warp,
    gain_bias: (f64, f64),
    delta: f64,
    mut normal: Option<(&mut [f64; 55], &mut [f64; 10])>,
) -> Cost {
    let (g1, bias) = (1.0 + gain_bias.0, gain_bias.1);
    let [h00, h01, h02, h10, h11, h12, h20, h21, _]: [f64; 9] = crate::homography::flat(&warp.hn).into();
    let gs = g1 * warp.inv_s;
    let mut c = Cost::default();
    // The outer products are summed in f32 over chunks of samples (12-wide rows the compiler vectorises)
    // and the chunks in f64, which keeps f64 accuracy at a fraction of the cost.
    const CHUNK: usize = 128;
    let (mut chunk, mut chunk_r, mut in_chunk) = ([[0.0f32; 12]; 10], [0.0f32; 12], 0usize);
    let flush = |chunk: &mut [[f32; 12]; 10],
                 chunk_r: &mut [f32; 12],
                 normal: &mut Option<(&mut [f64; 55], &mut [f64; 10])>| {
        if let Some((jtj, jtr)) = normal.as_mut() {
            let mut k = 0;
            for (p, row) in chunk.iter().enumerate() {
                for &v in &row[p..10] {
                    jtj[k] += v as f64;
                    k += 1;
                }
                jtr[p] += chunk_r[p] as f64;
            }
        }
        *chunk = [[0.0; 12]; 10];
        *chunk_r = [0.0; 12];
    };
    for s in samples {
        let q0 = h00 * s.xn + h01 * s.yn + h02;
        let q1 = h10 * s.xn + h11 * s.yn + h12;
        let iw = 1.0 / (h20 * s.xn + h21 * s.yn + 1.0);
        let (pu, pv) = (q0 * iw, q1 * iw);
        let Some([ib, gxb, gyb]) = b.sample(pu * warp.inv_s + warp.cu, pv * warp.inv_s + warp.cv) else {
            continue;
        };
        let r = g1 * ib as f64 + bias - s.a as f64;
        let ar = r.abs();
        let wgt = if ar <= delta { 1.0 } else { delta / ar };
        c.robust += if ar <= delta {
            0.5 * r * r
        } else {
            delta * (ar - 0.5 * delta)
        };
        c.sq += r * r;
        c.n += 1;
        if normal.is_none() {
            continue;
        }
        // ∂I_B/∂p_n (normalised B coordinates), then the projection's derivative wrt Hn's entries.
        let (gx, gy) = (gxb as f64 * gs * iw, gyb as f64 * gs * iw);
        let gp = -(gx * pu + gy * pv);
        let j: [f32; 12] = [
            (gx * s.xn) as f32,
            (gx * s.yn) as f32,
            gx as f32,
            (gy * s.xn) as f32,
            (gy * s.yn) as f32,
            gy as f32,
            (gp * s.xn) as f32,
            (gp * s.yn) as f32,
            ib,
            1.0,
            0.0,
            0.0,
        ];
        let (wf, wr) = (wgt as f32, (wgt * r) as f32);
        for (p, row) in chunk.iter_mut().enumerate() {
            let wp = wf * j[p];
            for (acc, &jq) in row.iter_mut().zip(&j) {
                *acc += wp * jq;
            }
        }
        for (acc, &jq) in chunk_r.iter_mut().zip(&j) {
            *acc += wr * jq;
        }
        in_chunk += 1;
        if in_chunk == CHUNK {
            flush(&mut chunk, &mut chunk_r, &mut normal);
            in_chunk = 0;
        }
    }
    if in_chunk > 0 {
        flush(&mut chunk, &mut chunk_r, &mut normal);
    }
    c
}

/// Picks the samples of level `a` for warp `warp` into a `bw`×`bh` image: every overlap pixel when
/// `block` is 1, else the strongest-gradient pixel of each `block`×`block` block (whose warp lands inside
/// B by `margin` pixels).
fn select_samples(
    a: &Level,
    na: &Matrix3<f64>,
    warp: &Warp,
    bw: usize,
    bh: usize,
    block: usize,
) -> Vec<Sample> {
    let margin = 2.0;
    let inside = |x: usize, y: usize| {
        let xa = na * nalgebra::Vector3::new(x as f64, y as f64, 1.0);
        let q = warp.hn * xa;
        let (u, v) = (
            q[0] / q[2] * warp.inv_s + warp.cu,
            q[1] / q[2] * warp.inv_s + warp.cv,
        );
        (u >= margin && v >= margin && u < bw as f64 - 1.0 - margin && v < bh as f64 - 1.0 - margin)
            .then_some((xa[0], xa[1]))
    };
    let mut out = Vec::new();
    let (x_end, y_end) = (a.w.saturating_sub(1), a.h.saturating_sub(1));
    if x_end <= 1 || y_end <= 1 {
        return out;
    }
    let nbx = (x_end - 1).div_ceil(block);
    let mut g2 = vec![0.0f32; a.w];
    let mut best = vec![(0.0f32, 0usize, 0usize); nbx];
    for by in (1..y_end).step_by(block) {
        best.iter_mut().for_each(|b| *b = (0.0, 0, 0));
        for y in by..(by + block).min(y_end) {
            // One row of squared central-difference gradients (a loop the compiler vectorises) …
            let (up, row, down) = (
                &a.v[(y - 1) * a.w..y * a.w],
                &a.v[y * a.w..(y + 1) * a.w],
                &a.v[(y + 1) * a.w..(y + 2) * a.w],
            );
            for x in 1..x_end {
                let gx = 0.5 * (row[x + 1] - row[x - 1]);
                let gy = 0.5 * (down[x] - up[x]);
                g2[x] = gx * gx + gy * gy;
            }
            // … then the running maximum of each block.
            for (k, b) in best.iter_mut().enumerate() {
                let x0 = 1 + k * block;
                for (x, &g) in g2[x0..(x0 + block).min(x_end)].iter().enumerate() {
                    if g > b.0 {
                        *b = (g, x0 + x, y);
                    }
                }
            }
        }
        for &(g, x, y) in &best {
            if g <= 0.0 {
                continue;
            }
            if let Some((xn, yn)) = inside(x, y) {
                out.push(Sample {
                    xn,
                    yn,
                    a: a.v[y * a.w + x],
                });
            }
        }
    }
    out
}

/// Refines `h_ab` (A pixels → B pixels) by direct alignment of the prepared images `a` and `b`.
pub fn refine_direct(a: &GrayImage, b: &GrayImage, h_ab: &Matrix3<f64>, cfg: &DirectConfig) -> DirectResult {
    let levels = cfg.levels.max(1);
    refine_direct_pyramids(
        &DirectPyramid::new(a, levels),
        &DirectPyramid::new(b, levels),
        h_ab,
        cfg,
    )
}

/// [`refine_direct`] on pyramids built beforehand (so an image taking part in several pairs is prepared
/// once).
pub fn refine_direct_pyramids(
    pa: &DirectPyramid,
    pb: &DirectPyramid,
    h_ab: &Matrix3<f64>,
    cfg: &DirectConfig,
) -> DirectResult {
    let nl = pa.levels.len().min(pb.levels.len()).min(cfg.levels.max(1));
    let (a0, b0) = (&pa.levels[0], &pb.levels[0]);
    let norms = |l: usize| {
        (
            coord_norm(pa.levels[l].w, pa.levels[l].h),
            coord_norm(pb.levels[l].w, pb.levels[l].h),
        )
    };
    let (na0, nb0) = norms(0);
    let fail = |rms_before: f64, rms_after: f64, overlap_px: usize, iterations: usize| DirectResult {
        homography: *h_ab,
        accepted: false,
        rms_before,
        rms_after,
        overlap_px,
        iterations,
        corner_shift_px: 0.0,
    };
    let Some(w0) = Warp::new(h_ab, &na0, &nb0) else {
        return fail(f64::NAN, f64::NAN, 0, 0);
    };
    // The overlap fraction (level independent) from the coarsest level, where every pixel is cheap.
    let coarse = nl - 1;
    let (nac, nbc) = norms(coarse);
    let s_c = level_to_full(coarse);
    let s_c_inv = s_c.try_inverse().expect("scaling");
    let Some(wc) = Warp::new(&(s_c_inv * h_ab * s_c), &nac, &nbc) else {
        return fail(f64::NAN, f64::NAN, 0, 0);
    };
    let (la, lb) = (&pa.levels[coarse], &pb.levels[coarse]);
    let coarse_all = select_samples(la, &nac, &wc, lb.w, lb.h, 1);
    let overlap_fraction = coarse_all.len() as f64 / (la.w * la.h) as f64;
    let target = cfg.samples_per_level.max(100) as f64;
    let block_for = |l: usize| {
        let lv = &pa.levels[l];
        let expected = overlap_fraction * (lv.w * lv.h) as f64;
        ((expected / target).sqrt().floor() as usize).max(1)
    };
    // Full-resolution samples judge the result, so they are chosen once, under the input homography.
    let full = select_samples(a0, &na0, &w0, b0.w, b0.h, block_for(0));
    let c0 = accumulate(&full, b0, &w0, (0.0, 0.0), cfg.huber_delta, None);
    let rms_before = (c0.sq / c0.n.max(1) as f64).sqrt();
    if overlap_fraction < cfg.min_overlap_fraction || c0.n < 100 {
        return fail(rms_before, rms_before, c0.n, 0);
    }

    let mut h = *h_ab;
    let mut gain_bias = (0.0, 0.0);
    let mut iterations = 0;
    for l in (0..nl).rev() {
        let (al, bl) = (&pa.levels[l], &pb.levels[l]);
        let s = level_to_full(l);
        let s_inv = s.try_inverse().expect("scaling");
        let (na, nb) = norms(l);
        let Some(mut warp) = Warp::new(&(s_inv * h * s), &na, &nb) else {
            return fail(rms_before, f64::NAN, c0.n, iterations);
        };
        let selected;
        let samples: &[Sample] = if l == 0 {
            &full
        } else if l == coarse && block_for(l) == 1 {
            &coarse_all
        } else {
            selected = select_samples(al, &na, &warp, bl.w, bl.h, block_for(l));
            &selected
        };
        let (max_it, tol) = if l == 0 {
            (cfg.full_resolution_iterations, cfg.convergence_px)
        } else {
            (cfg.max_iterations, cfg.coarse_convergence_px)
        };
        // Convergence is judged where the data are: the corners of the samples' bounding box, in
        // full-resolution pixels (A's own corners may lie far outside the overlap, where the warp is an
        // extrapolation that moves much more than anything the data see).
        let bbox = samples.iter().fold(
            [f64::INFINITY, f64::INFINITY, -f64::INFINITY, -f64::INFINITY],
            |b, s| [b[0].min(s.xn), b[1].min(s.yn), b[2].max(s.xn), b[3].max(s.yn)],
        );
        let to_full_px = warp.inv_s * (1u32 << l) as f64;
        let moved = |w1: &Warp, w2: &Warp| {
            [
                [bbox[0], bbox[1]],
                [bbox[2], bbox[1]],
                [bbox[2], bbox[3]],
                [bbox[0], bbox[3]],
            ]
            .iter()
            .map(|&c| {
                let (p, q) = (
                    crate::homography::apply(&w1.hn, c),
                    crate::homography::apply(&w2.hn, c),
                );
                (p[0] - q[0]).hypot(p[1] - q[1]) * to_full_px
            })
            .fold(0.0, f64::max)
        };
        // Levenberg–Marquardt: a step that raises the cost is taken back and the damping raised; the
        // normal equations of the last accepted point are kept so a retry costs no pass over the data.
        let mut lambda = 1e-4f64;
        let mut accepted: Option<Accepted> = None;
        let mut unverified = false;
        for _ in 0..max_it {
            iterations += 1;
            let (mut jtj, mut jtr) = ([0.0f64; 55], [0.0f64; 10]);
            let c = accumulate(
                samples,
                bl,
                &warp,
                gain_bias,
                cfg.huber_delta,
                Some((&mut jtj, &mut jtr)),
            );
            unverified = false;
            if c.n < 50 {
                break;
            }
            let cost = c.robust / c.n as f64;
            match &accepted {
                Some(prev) if cost > prev.cost => {
                    (jtj, jtr, warp, gain_bias) = (prev.jtj, prev.jtr, prev.warp, prev.gain_bias);
                    lambda *= 10.0;
                }
                _ => {
                    lambda = (lambda * 0.1).max(1e-7);
                    accepted = Some(Accepted {
                        cost,
                        jtj,
                        jtr,
                        warp,
                        gain_bias,
                    });
                }
            }
            let mut m = SMatrix::<f64, 10, 10>::zeros();
            let mut k = 0;
            for p in 0..10 {
                for q in p..10 {
                    m[(p, q)] = jtj[k];
                    m[(q, p)] = jtj[k];
                    k += 1;
                }
                m[(p, p)] = m[(p, p)] * (1.0 + lambda) + 1e-9;
            }
            let Some(step) = m.cholesky().map(|ch| ch.solve(&(-SVector::<f64, 10>::from(jtr)))) else {
                break;
            };
            let old = warp;
            for k in 0..8 {
                warp.hn[(k / 3, k % 3)] += step[k];
            }
            gain_bias.0 += step[8];
            gain_bias.1 += step[9];
            unverified = true;
            let d = moved(&old, &warp);
            if !d.is_finite() {
                return fail(rms_before, f64::NAN, c0.n, iterations);
            }
            if d < tol {
                break;
            }
        }
        if unverified && let Some(prev) = &accepted {
            let c = accumulate(samples, bl, &warp, gain_bias, cfg.huber_delta, None);
            if c.n < 50 || c.robust / c.n as f64 > prev.cost {
                (warp, gain_bias) = (prev.warp, prev.gain_bias);
            }
        }
        let Some(hl) = warp.to_pixels(&na, &nb) else {
            return fail(rms_before, f64::NAN, c0.n, iterations);
        };
        h = s * hl * s_inv;
        h /= h[(2, 2)];
    }
    let Some(w1) = Warp::new(&h, &na0, &nb0) else {
        return fail(rms_before, f64::NAN, c0.n, iterations);
    };
    let c1 = accumulate(&full, b0, &w1, gain_bias, cfg.huber_delta, None);
    let rms_after = (c1.sq / c1.n.max(1) as f64).sqrt();
    let shift = max_corner_distance(h_ab, &h, a0.w, a0.h);
    // Compare like with like: the robust cost of the input homography under the fitted gain/bias, per sample.
    let c0g = accumulate(&full, b0, &w0, gain_bias, cfg.huber_delta, None);
    let better = c1.robust / c1.n.max(1) as f64 <= c0g.robust / c0g.n.max(1) as f64 * (1.0 + 1e-3);
    if shift.is_nan() || shift > cfg.max_corner_shift_px || !better || c1.n < 100 {
        return fail(rms_before, rms_after, c0.n, iterations);
    }
    DirectResult {
        homography: h,
        accepted: true,
        rms_before,
        rms_after,
        overlap_px: c1.n,
        iterations,
        corner_shift_px: shift,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth random-looking texture (sum of incommensurate sinusoids), 0..1.
    fn texture(w: usize, h: usize, map: impl Fn(f64, f64) -> (f64, f64)) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let (u, v) = map(x as f64, y as f64);
            (0.5 + 0.2 * (u * 0.11 + v * 0.07).sin() * (v * 0.13 - u * 0.05).cos()
                + 0.1 * (u * 0.31 + 0.7).sin() * (v * 0.27).sin()
                + 0.08 * ((u * 0.5 + v * 0.43).sin())) as f32
        })
    }

    #[test]
    fn recovers_a_known_homography_from_a_two_pixel_error() {
        let truth = Matrix3::new(0.98, -0.05, 40.0, 0.04, 1.01, -20.0, 2e-5, -1e-5, 1.0);
        let inv = truth.try_inverse().unwrap();
        let (w, h) = (400, 300);
        let a = texture(w, h, |x, y| (x, y));
        // B(p) = A(H⁻¹ p): then B(H x) = A(x).
        let b = texture(w, h, |u, v| {
            let p = crate::homography::apply(&inv, [u, v]);
            (p[0], p[1])
        });
        let start = Matrix3::new(1.0, 0.0, 2.0, 0.0, 1.0, -1.5, 0.0, 0.0, 1.0) * truth;
        let r = refine_direct(&a, &b, &start, &DirectConfig::default());
        assert!(r.accepted, "{r:?}");
        let err = max_corner_distance(&r.homography, &truth, w, h);
        assert!(err < 0.05, "corner error {err} px");
        assert!(r.rms_after < r.rms_before);
    }
}
