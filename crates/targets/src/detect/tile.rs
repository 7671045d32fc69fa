//! Detection on one tile of the working grid: darkening, Hessian scale space, maxima inside the core.

use super::config::TargetConfig;
use super::plan::{Candidate, Plan, TileView, Work};
use super::verify::{Scratch, verify};
use crate::filters::{gaussian_blur, square_extreme};

/// Detection on one tile: darkening, Hessian scale space, maxima inside the core, verification.
pub(super) fn detect_tile(
    work: &Work,
    plan: &Plan,
    cfg: &TargetConfig,
    dim: f32,
    core: [usize; 4],
) -> Vec<Candidate> {
    let [cx0, cy0, cx1, cy1] = core;
    let core_has_data = (cy0..cy1).any(|y| {
        work.valid[y * work.width + cx0..y * work.width + cx1]
            .iter()
            .any(|&v| v)
    });
    if !core_has_data {
        return Vec::new();
    }
    let m = plan.margin;
    let (x0, y0) = (cx0.saturating_sub(m), cy0.saturating_sub(m));
    let (x1, y1) = ((cx1 + m).min(work.width), (cy1 + m).min(work.height));
    let (tw, th) = (x1 - x0, y1 - y0);
    let mut img = vec![0.0f32; tw * th];
    let mut valid = vec![false; tw * th];
    for y in 0..th {
        let src = (y0 + y) * work.width + x0;
        img[y * tw..(y + 1) * tw].copy_from_slice(&work.data[src..src + tw]);
        valid[y * tw..(y + 1) * tw].copy_from_slice(&work.valid[src..src + tw]);
    }
    let dark = darkening(&img, &valid, tw, th, plan.close_r, dim);
    let view = TileView {
        dark: &dark,
        valid: &valid,
        w: tw,
        h: th,
    };

    // σ⁴·det H of the darkening where both curvatures are negative (a bright blob in `dark`), level by
    // level: three at a time are kept (a maximum is compared with the levels below and above).
    let level = |s: f64| -> (Vec<f32>, Vec<f32>) {
        let g = gaussian_blur(&dark, tw, th, s);
        let s4 = (s * s * s * s) as f32;
        let mut r = vec![0.0f32; tw * th];
        for y in 1..th - 1 {
            for x in 1..tw - 1 {
                let i = y * tw + x;
                let gxx = g[i - 1] - 2.0 * g[i] + g[i + 1];
                let gyy = g[i - tw] - 2.0 * g[i] + g[i + tw];
                let gxy = 0.25 * (g[i + tw + 1] + g[i - tw - 1] - g[i - tw + 1] - g[i + tw - 1]);
                let det = gxx * gyy - gxy * gxy;
                if gxx < 0.0 && gyy < 0.0 && det > 0.0 {
                    r[i] = s4 * det;
                }
            }
        }
        (g, r)
    };

    // A Gaussian blob of darkening C and aspect ≤ 3 peaks at σ⁴·det H ≥ C²/30; half the smallest
    // contrast leaves room for the difference between a shell and a Gaussian.
    let threshold = ((0.5 * cfg.min_contrast).powi(2) / 30.0) as f32;
    let mut out = Vec::new();
    let mut scratch = Scratch::default();
    let (lx0, ly0) = ((cx0 - x0).max(1), (cy0 - y0).max(1));
    let (lx1, ly1) = ((cx1 - x0).min(tw - 1), (cy1 - y0).min(th - 1));
    let n_levels = plan.sigmas.len();
    let mut prev = level(plan.sigmas[0]);
    let mut cur = level(plan.sigmas[1]);
    for k in 1..n_levels - 1 {
        let next = level(plan.sigmas[k + 1]);
        let (below, here, above) = (&prev.1, &cur.1, &next.1);
        for y in ly0..ly1 {
            for x in lx0..lx1 {
                let i = y * tw + x;
                let v = here[i];
                if v < threshold || !valid[i] {
                    continue;
                }
                let is_max = (-1isize..=1).all(|dy| {
                    (-1isize..=1).all(|dx| {
                        let j = (i as isize + dy * tw as isize + dx) as usize;
                        below[j] < v && above[j] < v && (j == i || here[j] < v)
                    })
                });
                if !is_max {
                    continue;
                }
                let sigma = plan.sigmas[k];
                if let Some(mut c) = verify(&view, x, y, sigma, &cur.0, here, plan, cfg, &mut scratch) {
                    c.x += x0 as f64;
                    c.y += y0 as f64;
                    out.push(c);
                }
            }
        }
        prev = std::mem::replace(&mut cur, next);
    }
    out
}

/// `1 − I / background` with the background a grey closing (dark things narrower than `r` removed),
/// smoothed over the covered pixels; 0 outside coverage.
fn darkening(img: &[f32], valid: &[bool], w: usize, h: usize, r: usize, dim: f32) -> Vec<f32> {
    let mut bg: Vec<f32> = img
        .iter()
        .zip(valid)
        .map(|(&v, &ok)| if ok { v } else { f32::NEG_INFINITY })
        .collect();
    square_extreme(&mut bg, w, h, r, f32::NEG_INFINITY, true);
    for v in bg.iter_mut() {
        if *v == f32::NEG_INFINITY {
            *v = f32::INFINITY;
        }
    }
    square_extreme(&mut bg, w, h, r, f32::INFINITY, false);
    let mask: Vec<f32> = valid.iter().map(|&v| v as u8 as f32).collect();
    let masked: Vec<f32> = bg
        .iter()
        .zip(valid)
        .map(|(&b, &ok)| if ok && b.is_finite() { b } else { 0.0 })
        .collect();
    let s = 0.5 * r as f64;
    let num = gaussian_blur(&masked, w, h, s);
    let den = gaussian_blur(&mask, w, h, s);
    (0..w * h)
        .map(|i| {
            if !valid[i] || den[i] < 0.2 {
                return 0.0;
            }
            let b = num[i] / den[i];
            if b > dim.max(1e-6) {
                (1.0 - img[i] / b).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect()
}
