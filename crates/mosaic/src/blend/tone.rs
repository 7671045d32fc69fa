//! Illumination levelling and the tone map from blended log intensities to 8-bit grey.

/// Maps blended log intensities to 8 bits.
#[derive(Debug, Clone, Copy)]
pub(super) struct ToneMap {
    pub(super) lo: f64,
    pub(super) hi: f64,
}

impl ToneMap {
    #[inline]
    pub(super) fn apply(&self, log: f32) -> u8 {
        let lin = (log as f64).exp() - 1.0;
        let t = (lin - self.lo) / (self.hi - self.lo) * 255.0;
        t.round().clamp(0.0, 255.0) as u8
    }
}

/// Illumination levelling: `v − G_σ * v + median(v)` over the finite values, the Gaussian normalised
/// by the coverage it sees (so the border of the coverage is not pulled towards the nodata).
pub(super) fn level(v: &mut [f32], w: usize, h: usize, sigma_px: f64) {
    let mut finite: Vec<f32> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() || sigma_px < 0.5 {
        return;
    }
    let mid = finite.len() / 2;
    let median = *finite.select_nth_unstable_by(mid, f32::total_cmp).1;
    let val: Vec<f32> = v.iter().map(|&x| if x.is_finite() { x } else { 0.0 }).collect();
    let mask: Vec<f32> = v.iter().map(|&x| if x.is_finite() { 1.0 } else { 0.0 }).collect();
    let (num, den) = rayon::join(|| gauss3(&val, w, h, sigma_px), || gauss3(&mask, w, h, sigma_px));
    for ((x, n), d) in v.iter_mut().zip(&num).zip(&den) {
        if x.is_finite() && *d > 1e-6 {
            *x = *x - n / d + median;
        }
    }
}

/// Gaussian of standard deviation `sigma` as three box passes per axis (zero outside the raster).
pub(super) fn gauss3(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    // Three boxes of width 2r+1 have variance 3·((2r+1)² − 1)/12 = r(r+1).
    let r = ((0.25 + sigma * sigma).sqrt() - 0.5).round().max(1.0) as usize;
    let mut a = src.to_vec();
    let mut b = vec![0.0f32; a.len()];
    let pass = |src: &[f32], dst: &mut [f32], n: usize, stride: usize, lines: usize, step: usize| {
        let norm = 1.0 / (2 * r + 1) as f64;
        for l in 0..lines {
            let at = |i: usize| src[l * step + i * stride] as f64;
            let mut acc: f64 = (0..=r.min(n - 1)).map(at).sum();
            for i in 0..n {
                dst[l * step + i * stride] = (acc * norm) as f32;
                if i + r + 1 < n {
                    acc += at(i + r + 1);
                }
                if i >= r {
                    acc -= at(i - r);
                }
            }
        }
    };
    for _ in 0..3 {
        pass(&a, &mut b, w, 1, h, w);
        std::mem::swap(&mut a, &mut b);
    }
    for _ in 0..3 {
        pass(&a, &mut b, h, w, w, 1);
        std::mem::swap(&mut a, &mut b);
    }
    a
}

pub(super) fn tone_map(log: &[f32], pct: Option<(f64, f64)>) -> ToneMap {
    let Some((plo, phi)) = pct else {
        return ToneMap { lo: 0.0, hi: 255.0 };
    };
    let mut lin: Vec<f64> = log
        .iter()
        .filter(|v| v.is_finite())
        .map(|&v| (v as f64).exp() - 1.0)
        .collect();
    if lin.is_empty() {
        return ToneMap { lo: 0.0, hi: 255.0 };
    }
    lin.sort_by(f64::total_cmp);
    let at = |p: f64| lin[((p / 100.0).clamp(0.0, 1.0) * (lin.len() - 1) as f64).round() as usize];
    let (lo, hi) = (at(plo), at(phi));
    if hi - lo > 1e-6 {
        ToneMap { lo, hi }
    } else {
        ToneMap { lo: 0.0, hi: 255.0 }
    }
}

#[cfg(test)]
mod level_tests {
    use super::*;

    #[test]
    fn levelling_removes_a_slow_ramp_and_keeps_a_small_dark_blob() {
        let (w, h) = (200, 120);
        let blob = |x: usize, y: usize| {
            let d2 = (x as f32 - 100.0).powi(2) + (y as f32 - 60.0).powi(2);
            -0.3 * (-d2 / 18.0).exp()
        };
        let mut v: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                // A drift of 1.5 in log intensity across the raster (×4.5 in brightness), nodata on
                // the left.
                if x < 10 {
                    f32::NAN
                } else {
                    4.0 + 1.5 * x as f32 / w as f32 + blob(x, y)
                }
            })
            .collect();
        level(&mut v, w, h, 25.0);
        let at = |x: usize, y: usize| v[y * w + x];
        assert!(at(5, 5).is_nan(), "nodata stays nodata");
        // The ramp is gone (the ends agree) …
        assert!(
            (at(60, 10) - at(150, 10)).abs() < 0.05,
            "{} vs {}",
            at(60, 10),
            at(150, 10)
        );
        // … and the blob keeps its depth against its surroundings.
        let depth = at(100, 60) - 0.5 * (at(80, 60) + at(120, 60));
        assert!((depth + 0.3).abs() < 0.03, "blob depth {depth}");
    }
}
