//! Grey planes with their coverage, their box pyramid and their summed-area tables (O(1) window sums).

use rayon::prelude::*;

/// A grey plane with its coverage.
#[derive(Debug, Clone)]
pub(super) struct Plane {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) v: Vec<f32>,
    pub(super) ok: Vec<bool>,
}

impl Plane {
    pub(super) fn box_down(&self, k: usize) -> Plane {
        box_down(&self.v, &self.ok, self.w, self.h, k)
    }
}

/// A `w × h` plane whose pixel (column, row) is `f(column, row)` = (value, covered), rows in parallel.
pub(super) fn fill_plane(w: usize, h: usize, f: impl Fn(usize, usize) -> (f32, bool) + Sync) -> Plane {
    let mut v = vec![0.0f32; w * h];
    let mut ok = vec![false; w * h];
    v.par_chunks_mut(w.max(1))
        .zip(ok.par_chunks_mut(w.max(1)))
        .enumerate()
        .for_each(|(r, (vr, okr))| {
            for c in 0..w {
                (vr[c], okr[c]) = f(c, r);
            }
        });
    Plane { w, h, v, ok }
}

/// The `w × h` plane (`v`, `ok`) averaged over `k × k` blocks; a block is covered only when all its pixels are.
pub(super) fn box_down(v: &[f32], ok: &[bool], w: usize, h: usize, k: usize) -> Plane {
    fill_plane(w / k, h / k, |c, r| {
        let (mut s, mut all) = (0.0f32, true);
        for y in r * k..(r + 1) * k {
            let row = y * w;
            for x in c * k..(c + 1) * k {
                all &= ok[row + x];
                s += v[row + x];
            }
        }
        (s / (k * k) as f32, all)
    })
}

/// Summed-area tables of one plane: values, squares and uncovered counts, for O(1) window statistics.
pub(super) struct Integral {
    w1: usize,
    s: Vec<f64>,
    s2: Vec<f64>,
    bad: Vec<u32>,
}

impl Integral {
    pub(super) fn new(p: &Plane) -> Self {
        let w1 = p.w + 1;
        let mut s = vec![0.0; w1 * (p.h + 1)];
        let mut s2 = vec![0.0; w1 * (p.h + 1)];
        let mut bad = vec![0u32; w1 * (p.h + 1)];
        for r in 0..p.h {
            let (mut a, mut a2, mut b) = (0.0, 0.0, 0u32);
            for c in 0..p.w {
                let x = p.v[r * p.w + c] as f64;
                a += x;
                a2 += x * x;
                b += u32::from(!p.ok[r * p.w + c]);
                let k = (r + 1) * w1 + c + 1;
                s[k] = s[k - w1] + a;
                s2[k] = s2[k - w1] + a2;
                bad[k] = bad[k - w1] + b;
            }
        }
        Self { w1, s, s2, bad }
    }

    /// (sum, sum of squares, uncovered count) over the window [x0, x0+n) × [y0, y0+n).
    pub(super) fn window(&self, x0: usize, y0: usize, n: usize) -> (f64, f64, u32) {
        let w1 = self.w1;
        let (a, b, c, d) = (
            y0 * w1 + x0,
            y0 * w1 + x0 + n,
            (y0 + n) * w1 + x0,
            (y0 + n) * w1 + x0 + n,
        );
        (
            self.s[d] - self.s[b] - self.s[c] + self.s[a],
            self.s2[d] - self.s2[b] - self.s2[c] + self.s2[a],
            // (d + a) − (b + c): in this order no partial sum goes below zero.
            (self.bad[d] + self.bad[a]) - (self.bad[b] + self.bad[c]),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integral_windows_equal_brute_force_sums_over_holes() {
        // Uncovered pixels scattered so that window corners see every ordering of the partial counts.
        let (w, h) = (23, 17);
        let plane = Plane {
            w,
            h,
            v: (0..w * h).map(|k| ((k * 37) % 11) as f32).collect(),
            ok: (0..w * h).map(|k| (k * 7919) % 5 != 0).collect(),
        };
        let ii = Integral::new(&plane);
        for n in [1, 4, 9] {
            for y0 in 0..=h - n {
                for x0 in 0..=w - n {
                    let (mut s, mut s2, mut bad) = (0.0, 0.0, 0u32);
                    for y in y0..y0 + n {
                        for x in x0..x0 + n {
                            let v = plane.v[y * w + x] as f64;
                            s += v;
                            s2 += v * v;
                            bad += u32::from(!plane.ok[y * w + x]);
                        }
                    }
                    let got = ii.window(x0, y0, n);
                    assert!(
                        (got.0 - s).abs() < 1e-9 && (got.1 - s2).abs() < 1e-9,
                        "({x0}, {y0}, {n})"
                    );
                    assert_eq!(got.2, bad, "({x0}, {y0}, {n})");
                }
            }
        }
    }
}
