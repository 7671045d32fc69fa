//! The correlation search of one patch: exhaustive normalised cross-correlation over integer shifts, with
//! the peak's subpixel vertex, its margin over the other local maxima and the patch's texture.

use super::plane::{Integral, Plane};

/// One level of the two pyramids.
pub(super) struct Level {
    pub(super) m: Plane,
    pub(super) t: Plane,
    pub(super) ti: Integral,
}

/// The correlation peak of one patch search.
#[derive(Debug, Clone, Copy)]
pub(super) struct Peak {
    pub(super) d: [f64; 2],
    pub(super) ncc: f64,
    pub(super) margin: f64,
    pub(super) std: f64,
}

/// Exhaustive NCC search of the `n × n` mosaic patch centred at `c` (level pixels) over integer shifts
/// `pred ± radius` in the truth; subpixel by a parabola per axis. `None` when the patch is not fully
/// covered or flat, or the peak lies on the border of the searched window.
pub(super) fn search(lv: &Level, c: [f64; 2], n: usize, pred: [f64; 2], radius: i64) -> Option<Peak> {
    let half = (n / 2) as i64;
    let (x0, y0) = (c[0].round() as i64 - half, c[1].round() as i64 - half);
    let (w, h) = (lv.m.w as i64, lv.m.h as i64);
    if x0 < 0 || y0 < 0 || x0 + n as i64 > w || y0 + n as i64 > h {
        return None;
    }
    let (x0, y0) = (x0 as usize, y0 as usize);
    let mut patch = Vec::with_capacity(n * n);
    for y in y0..y0 + n {
        let row = &lv.m.v[y * lv.m.w + x0..y * lv.m.w + x0 + n];
        if lv.m.ok[y * lv.m.w + x0..y * lv.m.w + x0 + n].iter().any(|&o| !o) {
            return None;
        }
        patch.extend(row.iter().map(|&v| v as f64));
    }
    let nn = (n * n) as f64;
    let mean = patch.iter().sum::<f64>() / nn;
    patch.iter_mut().for_each(|v| *v -= mean);
    let ss = patch.iter().map(|v| v * v).sum::<f64>();
    let std = (ss / nn).sqrt();
    if std < 1e-6 {
        return None;
    }
    let side = (2 * radius + 1) as usize;
    let mut score = vec![f64::NEG_INFINITY; side * side];
    let (px, py) = (pred[0].round() as i64, pred[1].round() as i64);
    let (tw, th) = (lv.t.w as i64, lv.t.h as i64);
    let mut any = false;
    for sy in -radius..=radius {
        let ty = y0 as i64 + py + sy;
        if ty < 0 || ty + n as i64 > th {
            continue;
        }
        for sx in -radius..=radius {
            let tx = x0 as i64 + px + sx;
            if tx < 0 || tx + n as i64 > tw {
                continue;
            }
            let (tx, ty) = (tx as usize, ty as usize);
            let (s, s2, bad) = lv.ti.window(tx, ty, n);
            if bad > 0 {
                continue;
            }
            let var = s2 - s * s / nn;
            if var <= 1e-9 {
                continue;
            }
            let mut dot = 0.0;
            for r in 0..n {
                let trow = &lv.t.v[(ty + r) * lv.t.w + tx..(ty + r) * lv.t.w + tx + n];
                let prow = &patch[r * n..r * n + n];
                dot += prow.iter().zip(trow).map(|(a, &b)| a * b as f64).sum::<f64>();
            }
            score[(sy + radius) as usize * side + (sx + radius) as usize] = dot / (ss * var).sqrt();
            any = true;
        }
    }
    if !any {
        return None;
    }
    let (mut bi, mut best) = (0usize, f64::NEG_INFINITY);
    for (k, &s) in score.iter().enumerate() {
        if s > best {
            best = s;
            bi = k;
        }
    }
    let (bx, by) = (bi % side, bi / side);
    let at = |x: usize, y: usize| score[y * side + x];
    if bx == 0 || by == 0 || bx + 1 == side || by + 1 == side {
        return None;
    }
    let (l, r, u, d) = (at(bx - 1, by), at(bx + 1, by), at(bx, by - 1), at(bx, by + 1));
    if !(l.is_finite() && r.is_finite() && u.is_finite() && d.is_finite()) {
        return None;
    }
    // The best other local maximum, more than two cells from the peak.
    let mut second = f64::NEG_INFINITY;
    for y in 0..side {
        for x in 0..side {
            let s = at(x, y);
            if !s.is_finite() || (x.abs_diff(bx) <= 2 && y.abs_diff(by) <= 2) || s <= second {
                continue;
            }
            let mut is_max = true;
            'n: for yy in y.saturating_sub(1)..(y + 2).min(side) {
                for xx in x.saturating_sub(1)..(x + 2).min(side) {
                    if (xx, yy) != (x, y) && at(xx, yy) > s {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                second = s;
            }
        }
    }
    let vertex = |a: f64, b: f64, c: f64| {
        let den = a - 2.0 * b + c;
        if den < 0.0 {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let dx = (px + bx as i64 - radius) as f64 + vertex(l, best, r);
    let dy = (py + by as i64 - radius) as f64 + vertex(u, best, d);
    // The patch was taken at the rounded centre: the displacement is the same at `c`.
    Some(Peak {
        d: [dx, dy],
        ncc: best,
        margin: if second.is_finite() { best - second } else { 1.0 },
        std,
    })
}
