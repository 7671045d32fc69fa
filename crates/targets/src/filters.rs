//! Image filters of the detector and the coverage: Gaussian blur by box passes, running max / min.

use rayon::prelude::*;

/// Separable box blur of half-width `h` (window 2h+1), with edge clamping, on a row-major image.
fn box_blur(src: &[f32], w: usize, h_img: usize, h: usize, dst: &mut [f32]) {
    let mut tmp = vec![0.0f32; src.len()];
    let norm = 1.0 / (2 * h + 1) as f32;
    tmp.par_chunks_mut(w)
        .zip(src.par_chunks(w))
        .for_each(|(out, row)| {
            let at = |i: isize| row[i.clamp(0, w as isize - 1) as usize];
            let mut acc: f32 = (-(h as isize)..=h as isize).map(at).sum();
            let last = w - 1;
            for (x, o) in out.iter_mut().enumerate() {
                *o = acc * norm;
                acc += row[(x + h + 1).min(last)] - row[x.saturating_sub(h)];
            }
        });
    // Columns: process in row-major order, sliding a window of rows.
    let at = |y: isize| y.clamp(0, h_img as isize - 1) as usize;
    let mut acc = vec![0.0f32; w];
    for dy in -(h as isize)..=h as isize {
        let r = &tmp[at(dy) * w..][..w];
        acc.iter_mut().zip(r).for_each(|(a, v)| *a += v);
    }
    for y in 0..h_img {
        let out = &mut dst[y * w..][..w];
        out.iter_mut().zip(&acc).for_each(|(o, a)| *o = a * norm);
        let add = &tmp[at(y as isize + h as isize + 1) * w..][..w];
        let sub = &tmp[at(y as isize - h as isize) * w..][..w];
        for x in 0..w {
            acc[x] += add[x] - sub[x];
        }
    }
}

/// Gaussian blur of standard deviation `sigma` px by three box passes whose variances add up to σ²
/// (Wells 1986): the widths are chosen around the ideal and the remainder taken by the last pass.
pub(crate) fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    let var = sigma * sigma;
    // A box of half-width k has variance ((2k+1)² − 1)/12 = k(k+1)/3.
    let mut remaining = var;
    let mut cur = src.to_vec();
    let mut next = vec![0.0f32; src.len()];
    for pass in (1..=3).rev() {
        let target = remaining / pass as f64;
        let k = ((0.25 + 3.0 * target).sqrt() - 0.5).round().max(0.0) as usize;
        let k = if pass == 1 {
            ((0.25 + 3.0 * remaining).sqrt() - 0.5).round().max(0.0) as usize
        } else {
            k
        };
        if k > 0 {
            box_blur(&cur, w, h, k, &mut next);
            std::mem::swap(&mut cur, &mut next);
        }
        remaining = (remaining - (k * (k + 1)) as f64 / 3.0).max(0.0);
    }
    cur
}

/// Max or min of a line over the window `[i − r, i + r]` (outside the line counts as `identity`), in
/// three comparisons per sample whatever `r` (van Herk 1992, Gil & Werman 1993). Written here because
/// the image crates' morphology works on 8-bit images with disk masks and costs O(r) per pixel.
fn running_extreme<T: Copy + PartialOrd>(
    line: &[T],
    r: usize,
    identity: T,
    take_max: bool,
    scratch: &mut [Vec<T>; 3],
    out: &mut [T],
) {
    let pick = |a: T, b: T| if (a < b) == take_max { b } else { a };
    let k = 2 * r + 1;
    let n = line.len();
    let len = (n + 2 * r).div_ceil(k) * k;
    let [pad, g, h] = scratch;
    pad.clear();
    pad.resize(len, identity);
    pad[r..r + n].copy_from_slice(line);
    g.clear();
    g.extend_from_slice(pad);
    h.clear();
    h.extend_from_slice(pad);
    for b in (0..len).step_by(k) {
        for i in b + 1..b + k {
            g[i] = pick(g[i - 1], g[i]);
        }
        for i in (b..b + k - 1).rev() {
            h[i] = pick(h[i + 1], h[i]);
        }
    }
    for (i, o) in out.iter_mut().enumerate().take(n) {
        *o = pick(h[i], g[i + 2 * r]);
    }
}

/// Separable square max or min filter of half-side `r` on a row-major image, in place.
pub(crate) fn square_extreme<T: Copy + PartialOrd + Send + Sync>(
    img: &mut [T],
    w: usize,
    h: usize,
    r: usize,
    identity: T,
    take_max: bool,
) {
    let mut scratch: [Vec<T>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    let mut line: Vec<T> = Vec::with_capacity(w.max(h));
    let mut out: Vec<T> = vec![identity; w.max(h)];
    for y in 0..h {
        line.clear();
        line.extend_from_slice(&img[y * w..(y + 1) * w]);
        running_extreme(&line, r, identity, take_max, &mut scratch, &mut out[..w]);
        img[y * w..(y + 1) * w].copy_from_slice(&out[..w]);
    }
    for x in 0..w {
        line.clear();
        line.extend((0..h).map(|y| img[y * w + x]));
        running_extreme(&line, r, identity, take_max, &mut scratch, &mut out[..h]);
        for y in 0..h {
            img[y * w + x] = out[y];
        }
    }
}

/// `valid` shrunk by `r` pixels (square structuring element): a pixel stays valid when every pixel
/// within `r` (Chebyshev distance) is. Pixels beyond the raster count as not covered.
pub fn erode_mask(valid: &[bool], width: usize, height: usize, r: usize) -> Vec<bool> {
    let mut m: Vec<u8> = valid.iter().map(|&v| v as u8).collect();
    if m.len() != width * height {
        return vec![false; valid.len()];
    }
    // Rows are independent: split them over threads, then the columns in vertical strips.
    m.par_chunks_mut(width).for_each(|row| {
        let mut scratch: [Vec<u8>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        let line = row.to_vec();
        running_extreme(&line, r, 0, false, &mut scratch, row);
    });
    let strips: Vec<(usize, Vec<u8>)> = (0..width)
        .step_by(64)
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|x0| {
            let x1 = (x0 + 64).min(width);
            let mut scratch: [Vec<u8>; 3] = [Vec::new(), Vec::new(), Vec::new()];
            let mut out = vec![0u8; (x1 - x0) * height];
            let mut line = vec![0u8; height];
            let mut col = vec![0u8; height];
            for x in x0..x1 {
                for (y, l) in line.iter_mut().enumerate() {
                    *l = m[y * width + x];
                }
                running_extreme(&line, r, 0, false, &mut scratch, &mut col);
                for y in 0..height {
                    out[y * (x1 - x0) + x - x0] = col[y];
                }
            }
            (x0, out)
        })
        .collect();
    let mut res = vec![false; width * height];
    for (x0, out) in strips {
        let sw = out.len() / height.max(1);
        for y in 0..height {
            for dx in 0..sw {
                res[y * width + x0 + dx] = out[y * sw + dx] > 0;
            }
        }
    }
    res
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_box_passes_have_the_gaussian_variance() {
        // Blur an impulse and measure its second moment.
        let (w, h) = (101, 101);
        let mut img = vec![0.0f32; w * h];
        img[50 * w + 50] = 1.0;
        for sigma in [1.5, 3.0, 6.0] {
            let b = gaussian_blur(&img, w, h, sigma);
            let (mut m, mut var) = (0.0, 0.0);
            for x in 0..w {
                let v = b[50 * w + x] as f64;
                m += v;
                var += v * (x as f64 - 50.0).powi(2);
            }
            let measured = (var / m).sqrt();
            assert!(
                (measured - sigma).abs() < 0.12 * sigma,
                "σ {sigma}: measured {measured}"
            );
        }
    }

    #[test]
    fn erosion_shrinks_the_coverage_by_the_margin() {
        let (w, h) = (40, 30);
        let valid: Vec<bool> = (0..w * h)
            .map(|i| (5..35).contains(&(i % w)) && (4..26).contains(&(i / w)))
            .collect();
        let e = erode_mask(&valid, w, h, 3);
        for y in 0..h {
            for x in 0..w {
                let expect = (8..32).contains(&x) && (7..23).contains(&y);
                assert_eq!(e[y * w + x], expect, "({x}, {y})");
            }
        }
    }
}
