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

use crate::features::GrayImage;
use nalgebra::{Matrix3, SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Parameters of the direct refinement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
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

/// One pyramid level, contiguous rows. Gradients are not stored: [`Level::sample`] interpolates the
/// central differences from the 4×4 neighbourhood it reads anyway, which costs a few loads per sample and
/// saves building two gradient images per level for pixels that are mostly never sampled.
struct Level {
    w: usize,
    h: usize,
    v: Vec<f32>,
}

impl Level {
    fn new(img: &GrayImage) -> Self {
        let (w, h) = (img.width(), img.height());
        let mut v = Vec::with_capacity(w * h);
        for y in 0..h {
            v.extend_from_slice(img.row(y));
        }
        Self { w, h, v }
    }

    /// Half resolution by 2×2 means (pixel centres as in [`level_to_full`]).
    fn downsample(&self) -> Self {
        let (w, h) = (self.w / 2, self.h / 2);
        let mut v = Vec::with_capacity(w * h);
        for y in 0..h {
            let (r0, r1) = (&self.v[2 * y * self.w..], &self.v[(2 * y + 1) * self.w..]);
            v.extend((0..w).map(|x| 0.25 * (r0[2 * x] + r0[2 * x + 1] + r1[2 * x] + r1[2 * x + 1])));
        }
        Self { w, h, v }
    }

    /// Bilinear value and central-difference gradients at (u, v); `None` unless inside
    /// `[1, w−2) × [1, h−2)` (so the 4×4 neighbourhood exists).
    #[inline]
    fn sample(&self, u: f64, v: f64) -> Option<[f32; 3]> {
        if !(u >= 1.0 && v >= 1.0 && u < (self.w - 2) as f64 && v < (self.h - 2) as f64) {
            return None;
        }
        let (x0, y0) = (u as usize, v as usize);
        let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
        let w = self.w;
        let i = y0 * w + x0;
        // Rows y0 and y0+1 at columns x0−1 ..= x0+2; columns x0, x0+1 at rows y0−1 and y0+2.
        let row = |at: usize| -> [f32; 4] { self.v[at - 1..at + 3].try_into().expect("4 samples") };
        let [a0, a1, a2, a3] = row(i);
        let [b0, b1, b2, b3] = row(i + w);
        let [_, t0, t1, _] = row(i - w);
        let [_, d0, d1, _] = row(i + 2 * w);
        let (w00, w01, w10, w11) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
        let val = w00 * a1 + w01 * a2 + w10 * b1 + w11 * b2;
        let gx = 0.5 * (w00 * (a2 - a0) + w01 * (a3 - a1) + w10 * (b2 - b0) + w11 * (b3 - b1));
        let gy = 0.5 * (w00 * (b1 - t0) + w01 * (b2 - t1) + w10 * (d0 - a1) + w11 * (d1 - a2));
        Some([val, gx, gy])
    }
}

/// A coarse-to-fine pyramid of one image, built once and reusable across pairs.
pub struct DirectPyramid {
    levels: Vec<Level>,
}

impl DirectPyramid {
    /// Builds up to `levels` levels (stopping before a side drops under 32 pixels).
    pub fn new(img: &GrayImage, levels: usize) -> Self {
        Self::from_level0(Level::new(img), levels)
    }

    /// From 8-bit pixels (row-major, `width × height`, 255 = 1.0), without an intermediate image;
    /// `None` when the sizes disagree.
    pub fn from_u8(width: usize, height: usize, pixels: &[u8], levels: usize) -> Option<Self> {
        (pixels.len() == width * height && width >= 4 && height >= 4).then(|| {
            let v = pixels.iter().map(|&p| p as f32 * (1.0 / 255.0)).collect();
            Self::from_level0(
                Level {
                    w: width,
                    h: height,
                    v,
                },
                levels,
            )
        })
    }

    fn from_level0(level0: Level, levels: usize) -> Self {
        let mut out = vec![level0];
        while out.len() < levels.max(1) {
            let last = out.last().expect("non-empty");
            if last.w < 64 || last.h < 64 {
                break;
            }
            out.push(last.downsample());
        }
        Self { levels: out }
    }
}

/// A pixel of A used by the solver: normalised coordinates and its intensity.
#[derive(Clone, Copy)]
struct Sample {
    xn: f64,
    yn: f64,
    a: f32,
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

/// Parameters of the exhaustive shift search that registers a pair when features find too little
/// (nearly uniform bottoms: clear water over smooth sediment).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ShiftSearchConfig {
    /// Pyramid level searched (0 = full resolution, 1 = half …), capped by the pyramid.
    pub level: usize,
    /// Every this many pixels of the level is compared (in both directions).
    pub sample_step: usize,
    /// The peak's normalised cross-correlation must reach this.
    pub min_ncc: f64,
    /// Any other local maximum must stay below this fraction of the peak (a repetitive or one-directional
    /// texture — ripples — gives several nearly equal maxima).
    pub max_second_ratio: f64,
    /// `probe_px` away from the peak in each of 8 directions (level pixels) the correlation must have
    /// fallen by at least this fraction of the peak: the shift is observed in every direction.
    pub min_drop: f64,
    /// See `min_drop`.
    pub probe_px: usize,
    /// Need at least this many compared pixels at the peak.
    pub min_samples: usize,
}

impl Default for ShiftSearchConfig {
    fn default() -> Self {
        Self {
            level: 1,
            sample_step: 2,
            min_ncc: 0.2,
            max_second_ratio: 0.8,
            min_drop: 0.2,
            probe_px: 3,
            min_samples: 2000,
        }
    }
}

/// What the shift search found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftResult {
    /// `h_ab` followed by the best shift in B, A pixels → B pixels.
    pub homography: Matrix3<f64>,
    /// The shift, full-resolution pixels of B.
    pub shift_px: [f64; 2],
    /// NCC at the peak.
    pub ncc: f64,
    /// Highest other local maximum of the NCC (−1 when none).
    pub second_ncc: f64,
    /// Smallest fall of the NCC `probe_px` away from the peak.
    pub drop: f64,
    /// Whether the peak passed every test of [`ShiftSearchConfig`].
    pub accepted: bool,
}

/// Searches every integer shift of B (at the configured pyramid level) within `radius_px` full-resolution
/// pixels for the one that best aligns A warped by `h_ab`, by normalised cross-correlation over the
/// overlap; the answer is accepted only when the peak is high, unique and falls off in every direction.
///
/// Key decision: A is warped once onto B's grid; each shift is then a plain sum over shifted pixels, with
/// no interpolation, so the search costs (2r + 1)² × (pixels / step²) multiply–adds and needs no FFT. The
/// result is only a starting point (one level pixel), to be polished by [`refine_direct_pyramids`].
pub fn search_shift(
    pa: &DirectPyramid,
    pb: &DirectPyramid,
    h_ab: &Matrix3<f64>,
    radius_px: f64,
    cfg: &ShiftSearchConfig,
) -> Option<ShiftResult> {
    let l = cfg.level.min(pa.levels.len().min(pb.levels.len()) - 1);
    let (al, bl) = (&pa.levels[l], &pb.levels[l]);
    let s = level_to_full(l);
    let hl = s.try_inverse()? * h_ab * s;
    let hl_inv = hl.try_inverse()?;
    let step = cfg.sample_step.max(1);
    let scale = (1u32 << l) as f64;
    let r = (radius_px / scale).ceil().clamp(1.0, 256.0) as i64;
    // A on B's grid (sampled every `step`), NaN outside A.
    let (gw, gh) = (bl.w.div_ceil(step), bl.h.div_ceil(step));
    let mut aw = vec![f32::NAN; gw * gh];
    for gy in 0..gh {
        for gx in 0..gw {
            let p = crate::homography::apply(&hl_inv, [(gx * step) as f64, (gy * step) as f64]);
            if let Some([v, _, _]) = al.sample(p[0], p[1]) {
                aw[gy * gw + gx] = v;
            }
        }
    }
    let side = (2 * r + 1) as usize;
    let mut ncc = vec![f64::NEG_INFINITY; side * side];
    let mut count = vec![0usize; side * side];
    for dy in -r..=r {
        for dx in -r..=r {
            let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut n) =
                (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0);
            for gy in 0..gh {
                let y = (gy * step) as i64 + dy;
                if y < 0 || y >= bl.h as i64 {
                    continue;
                }
                let brow = &bl.v[y as usize * bl.w..(y as usize + 1) * bl.w];
                let arow = &aw[gy * gw..(gy + 1) * gw];
                let (mut ra, mut rb, mut raa, mut rbb, mut rab, mut rn) =
                    (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32, 0);
                for (gx, &a) in arow.iter().enumerate() {
                    let x = (gx * step) as i64 + dx;
                    if a.is_nan() || x < 0 || x >= bl.w as i64 {
                        continue;
                    }
                    let b = brow[x as usize];
                    ra += a;
                    rb += b;
                    raa += a * a;
                    rbb += b * b;
                    rab += a * b;
                    rn += 1;
                }
                sa += ra as f64;
                sb += rb as f64;
                saa += raa as f64;
                sbb += rbb as f64;
                sab += rab as f64;
                n += rn;
            }
            let k = (dy + r) as usize * side + (dx + r) as usize;
            count[k] = n;
            if n >= cfg.min_samples.max(10) {
                let nf = n as f64;
                let va = saa - sa * sa / nf;
                let vb = sbb - sb * sb / nf;
                if va > 0.0 && vb > 0.0 {
                    ncc[k] = (sab - sa * sb / nf) / (va * vb).sqrt();
                }
            }
        }
    }
    let (best_k, &best) = ncc.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    if !best.is_finite() {
        return None;
    }
    let (bx, by) = ((best_k % side) as i64, (best_k / side) as i64);
    let at = |x: i64, y: i64| -> f64 {
        if x < 0 || y < 0 || x >= side as i64 || y >= side as i64 {
            f64::NEG_INFINITY
        } else {
            ncc[y as usize * side + x as usize]
        }
    };
    // The highest other local maximum (8-neighbourhood), away from the peak's own neighbours.
    let mut second = -1.0f64;
    for y in 0..side as i64 {
        for x in 0..side as i64 {
            let v = at(x, y);
            if !v.is_finite() || ((x - bx).abs() <= 1 && (y - by).abs() <= 1) || v <= second {
                continue;
            }
            let is_max =
                (-1..=1).all(|ey| (-1..=1).all(|ex| (ex == 0 && ey == 0) || at(x + ex, y + ey) <= v));
            if is_max {
                second = v;
            }
        }
    }
    let p = cfg.probe_px.max(1) as i64;
    let drop = [
        (1, 0),
        (1, 1),
        (0, 1),
        (-1, 1),
        (-1, 0),
        (-1, -1),
        (0, -1),
        (1, -1),
    ]
    .iter()
    .map(|&(ex, ey)| {
        let v = at(bx + ex * p, by + ey * p);
        if v.is_finite() {
            (best - v) / best.abs().max(1e-12)
        } else {
            f64::INFINITY
        }
    })
    .fold(f64::INFINITY, f64::min);
    let inner = (bx - r).abs() < r && (by - r).abs() < r;
    let accepted = inner
        && best >= cfg.min_ncc
        && second < cfg.max_second_ratio * best
        && drop >= cfg.min_drop
        && count[best_k] >= cfg.min_samples;
    let shift_px = [(bx - r) as f64 * scale, (by - r) as f64 * scale];
    let t = Matrix3::new(1.0, 0.0, shift_px[0], 0.0, 1.0, shift_px[1], 0.0, 0.0, 1.0);
    Some(ShiftResult {
        homography: t * h_ab,
        shift_px,
        ncc: best,
        second_ncc: second,
        drop,
        accepted,
    })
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

    /// Fine random texture (hash noise smoothed by a 3×3 box): unique at every shift.
    fn grain(w: usize, h: usize, map: impl Fn(f64, f64) -> (f64, f64)) -> GrayImage {
        let noise = |x: i64, y: i64| {
            let mut v = (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663)) as u64;
            v ^= v >> 13;
            v = v.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((v >> 40) & 0xffff) as f64 / 65535.0
        };
        // Value noise on a 2-px lattice, bilinearly interpolated (smooth, so gradients exist).
        let lattice = |u: f64, v: f64| {
            let (fu, fv) = ((u / 2.0).floor(), (v / 2.0).floor());
            let (tu, tv) = (u / 2.0 - fu, v / 2.0 - fv);
            let (iu, iv) = (fu as i64, fv as i64);
            (1.0 - tu) * (1.0 - tv) * noise(iu, iv)
                + tu * (1.0 - tv) * noise(iu + 1, iv)
                + (1.0 - tu) * tv * noise(iu, iv + 1)
                + tu * tv * noise(iu + 1, iv + 1)
        };
        GrayImage::from_fn(w, h, |x, y| {
            let (u, v) = map(x as f64, y as f64);
            (0.3 + 0.4 * lattice(u, v)) as f32
        })
    }

    #[test]
    fn shift_search_finds_a_large_offset_on_faint_grain_and_direct_polishes_it() {
        let truth = Matrix3::new(1.0, 0.01, 23.0, -0.01, 1.0, -31.0, 0.0, 0.0, 1.0);
        let inv = truth.try_inverse().unwrap();
        let (w, h) = (320, 240);
        let a = grain(w, h, |x, y| (x, y));
        let b = grain(w, h, |u, v| {
            let p = crate::homography::apply(&inv, [u, v]);
            (p[0], p[1])
        });
        let (pa, pb) = (DirectPyramid::new(&a, 2), DirectPyramid::new(&b, 2));
        // The prediction is 17 px off: far outside direct alignment's basin.
        let start = Matrix3::new(1.0, 0.0, 6.0, 0.0, 1.0, -20.0, 0.0, 0.0, 1.0);
        let r = search_shift(&pa, &pb, &start, 30.0, &ShiftSearchConfig::default()).unwrap();
        assert!(r.accepted, "{r:?}");
        let err = max_corner_distance(&r.homography, &truth, w, h);
        assert!(err < 6.0, "search corner error {err} px");
        let cfg = DirectConfig {
            max_corner_shift_px: 8.0,
            ..DirectConfig::default()
        };
        let d = refine_direct_pyramids(&pa, &pb, &r.homography, &cfg);
        assert!(d.accepted, "{d:?}");
        let err = max_corner_distance(&d.homography, &truth, w, h);
        assert!(err < 0.3, "refined corner error {err} px");
    }

    #[test]
    fn shift_search_rejects_stripes_it_cannot_locate_along() {
        // Stripes: the shift along them is unobservable.
        let stripes = |dx: f64, dy: f64| {
            GrayImage::from_fn(320, 240, move |x, y| {
                (0.5 + 0.3 * ((x as f64 + dx + y as f64 + dy) * 0.4).sin()) as f32
            })
        };
        let (pa, pb) = (
            DirectPyramid::new(&stripes(0.0, 0.0), 2),
            DirectPyramid::new(&stripes(5.0, 0.0), 2),
        );
        let r = search_shift(
            &pa,
            &pb,
            &Matrix3::identity(),
            30.0,
            &ShiftSearchConfig::default(),
        )
        .unwrap();
        assert!(!r.accepted, "{r:?}");
    }
}
