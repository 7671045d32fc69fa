//! Direct (intensity-based) refinement of a pair homography over the overlap: "features find the
//! neighbourhood, all the pixels give the sub-pixel answer" (DESIGN.md, turbid water).
//!
//! Gauss–Newton on the sum over A's overlap pixels of ρ((1+g)·B(H x) + b − A(x)), with ρ Huber's loss, over
//! the eight entries of H (h₃₃ = 1, in coordinates normalised per image for conditioning) plus a gain g and
//! bias b that absorb what is left of the lighting difference after normalisation; coarse to fine on a
//! 2×2-mean pyramid.
//!
//! Key decision: forward-additive Lucas–Kanade rather than inverse-compositional. The inverse-compositional
//! trick precomputes the Hessian over a *fixed* template region, but here the overlap (the pixels of A whose
//! warp lands in B) changes at every step and the photometric terms depend on the warped image, so the
//! Hessian must be re-accumulated anyway; forward-additive then costs the same and has no composition to
//! invert. The result is accepted only if it lowers the photometric error and stays within a few pixels of
//! the feature estimate — the feature solution is never made worse.

use crate::features::GrayImage;
use nalgebra::{Matrix3, SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Parameters of the direct refinement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DirectConfig {
    /// Pyramid levels used (1 = full resolution only).
    pub levels: usize,
    /// Gauss–Newton iterations per level, at most.
    pub max_iterations: usize,
    /// Use every n-th pixel of A's rows and columns at full resolution (coarser levels use all).
    pub full_resolution_step: usize,
    /// Huber threshold on the intensity residual (normalised images span about [0, 1]).
    pub huber_delta: f64,
    /// Reject the result when it moves a corner of A by more than this from the feature estimate, pixels.
    pub max_corner_shift_px: f64,
    /// Stop when the largest corner update of an iteration is below this, pixels.
    pub convergence_px: f64,
    /// Require at least this fraction of A's pixels in the overlap.
    pub min_overlap_fraction: f64,
}

impl Default for DirectConfig {
    fn default() -> Self {
        Self {
            levels: 3,
            max_iterations: 15,
            full_resolution_step: 2,
            huber_delta: 0.1,
            max_corner_shift_px: 4.0,
            convergence_px: 0.005,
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
    /// RMS intensity residual over the overlap under the input homography.
    pub rms_before: f64,
    /// RMS intensity residual under the output homography.
    pub rms_after: f64,
    /// Overlap pixels at full resolution (sampled).
    pub overlap_px: usize,
    /// Gauss–Newton iterations over all levels.
    pub iterations: usize,
    /// Largest displacement of A's corners between input and refined homography, pixels.
    pub corner_shift_px: f64,
}

/// One pyramid level of an image with its gradient images.
struct Level {
    img: GrayImage,
    gx: GrayImage,
    gy: GrayImage,
}

impl Level {
    fn new(img: GrayImage) -> Self {
        let (w, h) = (img.width(), img.height());
        let gx = GrayImage::from_fn(w, h, |x, y| {
            let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
            (img.get(r, y) - img.get(l, y)) / (r - l).max(1) as f32
        });
        let gy = GrayImage::from_fn(w, h, |x, y| {
            let (t, b) = (y.saturating_sub(1), (y + 1).min(h - 1));
            (img.get(x, b) - img.get(x, t)) / (b - t).max(1) as f32
        });
        Self { img, gx, gy }
    }
}

/// Level-L coordinates → level-0 coordinates for a 2×2-mean pyramid (pixel centres at integers).
fn level_to_full(level: usize) -> Matrix3<f64> {
    let s = (1u32 << level) as f64;
    Matrix3::new(s, 0.0, (s - 1.0) / 2.0, 0.0, s, (s - 1.0) / 2.0, 0.0, 0.0, 1.0)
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

/// Accumulates the normal equations (or just the cost when `normal` is `None`) at one level.
/// Returns (Σρ, Σr², count).
#[allow(clippy::too_many_arguments)]
fn accumulate(
    a: &GrayImage,
    b: &Level,
    h: &Matrix3<f64>,
    na: &Matrix3<f64>,
    nb: &Matrix3<f64>,
    gain_bias: (f64, f64),
    step: usize,
    delta: f64,
    mut normal: Option<(&mut SMatrix<f64, 10, 10>, &mut SVector<f64, 10>)>,
) -> (f64, f64, usize) {
    let (bw, bh) = (b.img.width() as f64, b.img.height() as f64);
    let (g1, bias) = (1.0 + gain_bias.0, gain_bias.1);
    // Normalised-coordinate homography: p_n = π(Hn x_n); pixel B = Nb⁻¹ p_n. Hn's Jacobian is taken in the
    // normalised frames so that all eight entries have comparable scale.
    let hn = nb * h * na.try_inverse().unwrap_or_else(Matrix3::identity);
    let sb = 1.0 / nb[(0, 0)];
    let (mut cost, mut sq, mut n) = (0.0, 0.0, 0usize);
    for y in (0..a.height()).step_by(step) {
        let row = a.row(y);
        for x in (0..a.width()).step_by(step) {
            let w0 = h[(0, 0)] * x as f64 + h[(0, 1)] * y as f64 + h[(0, 2)];
            let w1 = h[(1, 0)] * x as f64 + h[(1, 1)] * y as f64 + h[(1, 2)];
            let w2 = h[(2, 0)] * x as f64 + h[(2, 1)] * y as f64 + h[(2, 2)];
            let (u, v) = (w0 / w2, w1 / w2);
            if !(u >= 1.0 && v >= 1.0 && u < bw - 2.0 && v < bh - 2.0) {
                continue;
            }
            let Some(ib) = b.img.bilinear(u, v) else { continue };
            let r = g1 * ib as f64 + bias - row[x] as f64;
            let ar = r.abs();
            let wgt = if ar <= delta { 1.0 } else { delta / ar };
            cost += if ar <= delta {
                0.5 * r * r
            } else {
                delta * (ar - 0.5 * delta)
            };
            sq += r * r;
            n += 1;
            let Some((jtj, jtr)) = normal.as_mut() else {
                continue;
            };
            let gx = b.gx.bilinear(u, v).unwrap_or(0.0) as f64 * g1 * sb;
            let gy = b.gy.bilinear(u, v).unwrap_or(0.0) as f64 * g1 * sb;
            // x in A's normalised frame, and the projection's derivative wrt Hn's entries.
            let xa = na * nalgebra::Vector3::new(x as f64, y as f64, 1.0);
            let q = hn * xa;
            let iw = 1.0 / q[2];
            let (pu, pv) = (q[0] * iw, q[1] * iw);
            let mut j = SVector::<f64, 10>::zeros();
            for c in 0..3 {
                j[c] = gx * xa[c] * iw;
                j[3 + c] = gy * xa[c] * iw;
                if c < 2 {
                    j[6 + c] = -(gx * pu + gy * pv) * xa[c] * iw;
                }
            }
            j[8] = ib as f64;
            j[9] = 1.0;
            jtj.syger(wgt, &j, &j, 1.0);
            jtr.axpy(wgt * r, &j, 1.0);
        }
    }
    (cost, sq, n)
}

/// Refines `h_ab` (A pixels → B pixels) by direct alignment of the prepared images `a` and `b`.
pub fn refine_direct(a: &GrayImage, b: &GrayImage, h_ab: &Matrix3<f64>, cfg: &DirectConfig) -> DirectResult {
    let levels = cfg.levels.max(1);
    let mut pa = vec![a.clone()];
    let mut pb = vec![Level::new(b.clone())];
    for l in 1..levels {
        if pa[l - 1].width() < 32 || pa[l - 1].height() < 32 {
            break;
        }
        pa.push(pa[l - 1].downsample2());
        pb.push(Level::new(pb[l - 1].img.downsample2()));
    }
    let mut h = *h_ab;
    let mut gain_bias = (0.0, 0.0);
    let mut iterations = 0;
    let step0 = cfg.full_resolution_step.max(1);
    let (_, sq0, n0) = {
        let na = coord_norm(a.width(), a.height());
        let nb = coord_norm(b.width(), b.height());
        accumulate(a, &pb[0], &h, &na, &nb, (0.0, 0.0), step0, cfg.huber_delta, None)
    };
    let rms_before = (sq0 / n0.max(1) as f64).sqrt();
    let total_sampled = a.height().div_ceil(step0) * a.width().div_ceil(step0);
    let fail = |rms_after: f64, iterations: usize| DirectResult {
        homography: *h_ab,
        accepted: false,
        rms_before,
        rms_after,
        overlap_px: n0,
        iterations,
        corner_shift_px: 0.0,
    };
    if (n0 as f64) < cfg.min_overlap_fraction * total_sampled as f64 || n0 < 100 {
        return fail(rms_before, 0);
    }
    for l in (0..pa.len()).rev() {
        let (al, bl) = (&pa[l], &pb[l]);
        let s = level_to_full(l);
        let Some(s_inv) = s.try_inverse() else { break };
        let mut hl = s_inv * h * s;
        let na = coord_norm(al.width(), al.height());
        let nb = coord_norm(bl.img.width(), bl.img.height());
        let na_inv = na.try_inverse().unwrap();
        let nb_inv = nb.try_inverse().unwrap();
        let step = if l == 0 { step0 } else { 1 };
        for _ in 0..cfg.max_iterations {
            iterations += 1;
            let mut jtj = SMatrix::<f64, 10, 10>::zeros();
            let mut jtr = SVector::<f64, 10>::zeros();
            let (_, _, n) = accumulate(
                al,
                bl,
                &hl,
                &na,
                &nb,
                gain_bias,
                step,
                cfg.huber_delta,
                Some((&mut jtj, &mut jtr)),
            );
            if n < 50 {
                break;
            }
            jtj.fill_upper_triangle_with_lower_triangle();
            for k in 0..10 {
                jtj[(k, k)] *= 1.0 + 1e-6;
                jtj[(k, k)] += 1e-9;
            }
            let Some(delta) = jtj.cholesky().map(|c| c.solve(&(-jtr))) else {
                break;
            };
            let mut hn = nb * hl * na_inv;
            hn /= hn[(2, 2)];
            for k in 0..8 {
                hn[(k / 3, k % 3)] += delta[k];
            }
            let new_hl = nb_inv * hn * na;
            gain_bias.0 += delta[8];
            gain_bias.1 += delta[9];
            let moved = max_corner_distance(&hl, &new_hl, al.width(), al.height());
            hl = new_hl;
            if !moved.is_finite() {
                return fail(f64::NAN, iterations);
            }
            if moved < cfg.convergence_px {
                break;
            }
        }
        h = s * hl * s_inv;
        h /= h[(2, 2)];
    }
    let na = coord_norm(a.width(), a.height());
    let nb = coord_norm(b.width(), b.height());
    let (cost1, sq1, n1) = accumulate(a, &pb[0], &h, &na, &nb, gain_bias, step0, cfg.huber_delta, None);
    let rms_after = (sq1 / n1.max(1) as f64).sqrt();
    let shift = max_corner_distance(h_ab, &h, a.width(), a.height());
    // Compare like with like: the robust cost of the input homography under the fitted gain/bias, per pixel.
    let (cost0, _, n0g) = accumulate(a, &pb[0], h_ab, &na, &nb, gain_bias, step0, cfg.huber_delta, None);
    let better = cost1 / n1.max(1) as f64 <= cost0 / n0g.max(1) as f64 * (1.0 + 1e-3);
    if shift.is_nan() || shift > cfg.max_corner_shift_px || !better || n1 < 100 {
        return fail(rms_after, iterations);
    }
    DirectResult {
        homography: h,
        accepted: true,
        rms_before,
        rms_after,
        overlap_px: n1,
        iterations,
        corner_shift_px: shift,
    }
}
