//! Seeded, band-limited gradient noise: the raw material of the relief and the texture.
//!
//! Written here rather than taken from a noise crate because the renderer needs two things those crates
//! do not expose together: every octave of a fractal sum faded out individually once its wavelength falls
//! below twice the pixel footprint (so a far view averages the grain instead of aliasing it), and a lattice
//! hash keyed by the world seed, so a layer is a pure function of (x, y, seed) with no tables to build.

/// Cell-corner hash (a 32-bit integer mix in the style of Murmur3's finaliser).
#[inline]
fn hash(ix: i32, iy: i32, seed: u32) -> u32 {
    let mut h = (ix as u32).wrapping_mul(0x8da6_b343) ^ (iy as u32).wrapping_mul(0xd816_3841) ^ seed;
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h
}

/// Sixteen unit gradients, evenly spread over the circle.
const GRADIENTS: [(f32, f32); 16] = {
    use std::f32::consts::FRAC_1_SQRT_2 as H;
    // cos/sin of k·22.5°, written out because const fn trigonometry is not available.
    const C8: f32 = 0.923_879_5; // cos 22.5°
    const S8: f32 = 0.382_683_43; // sin 22.5°
    let c = [
        1.0, C8, H, S8, 0.0, -S8, -H, -C8, -1.0, -C8, -H, -S8, 0.0, S8, H, C8,
    ];
    let mut g = [(0.0f32, 0.0f32); 16];
    let mut k = 0;
    while k < 16 {
        g[k] = (c[k], c[(k + 12) % 16]);
        k += 1;
    }
    g
};

#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Gradient (Perlin-style) noise at (x, y) in lattice units; zero mean, roughly within [-1, 1]. (The
/// texture reads it through [`Lattice`], which gives the same values; this is the reference.)
#[cfg(test)]
fn gradient(x: f32, y: f32, seed: u32) -> f32 {
    gradient_with(x, y, |ix, iy| corners(ix, iy, seed))
}

/// The gradients at the four corners of lattice cell (ix, iy): (ix, iy), (ix+1, iy), (ix, iy+1),
/// (ix+1, iy+1).
#[inline]
fn corners(ix: i32, iy: i32, seed: u32) -> [(f32, f32); 4] {
    let g = |cx: i32, cy: i32| GRADIENTS[(hash(cx, cy, seed) >> 28) as usize];
    [g(ix, iy), g(ix + 1, iy), g(ix, iy + 1), g(ix + 1, iy + 1)]
}

/// Gradient noise at (x, y) with the cell's corner gradients supplied by `grads` (so a caller can reuse
/// them between queries in one cell).
#[inline(always)]
fn gradient_with(x: f32, y: f32, grads: impl FnOnce(i32, i32) -> [(f32, f32); 4]) -> f32 {
    // Truncation plus a correction instead of `floor`, which is a libm call on baseline x86-64.
    let (mut ix, mut iy) = (x as i32, y as i32);
    ix -= (x < ix as f32) as i32;
    iy -= (y < iy as f32) as i32;
    let (xf, yf) = (ix as f32, iy as f32);
    let (fx, fy) = (x - xf, y - yf);
    let [g00, g10, g01, g11] = grads(ix, iy);
    let n00 = g00.0 * fx + g00.1 * fy;
    let n10 = g10.0 * (fx - 1.0) + g10.1 * fy;
    let n01 = g01.0 * fx + g01.1 * (fy - 1.0);
    let n11 = g11.0 * (fx - 1.0) + g11.1 * (fy - 1.0);
    let (u, v) = (fade(fx), fade(fy));
    let a = n00 + u * (n10 - n00);
    let b = n01 + u * (n11 - n01);
    // 1.4 brings the 2D Perlin range (±√½) close to ±1.
    1.4 * (a + v * (b - a))
}

/// One gradient-noise field of fixed wavelengths (along north and east) and seed, evaluated at metric
/// points. It remembers the corner gradients of the last lattice cell it was asked about: the texture is
/// evaluated along scan lines, whose successive points mostly fall in the same cell, so most queries skip
/// the four hashes. Values are exactly those of [`gradient`] at `(x / λx, y / λy)` (as f32).
#[derive(Debug, Clone, Copy)]
pub struct Lattice {
    inv_x: f64,
    inv_y: f64,
    seed: u32,
    cell: (i32, i32),
    grads: [(f32, f32); 4],
}

impl Lattice {
    /// The field of wavelengths `wx_m` (north) and `wy_m` (east), m.
    pub fn new(wx_m: f64, wy_m: f64, seed: u32) -> Self {
        Self::with_inverse(1.0 / wx_m, 1.0 / wy_m, seed)
    }

    fn with_inverse(inv_x: f64, inv_y: f64, seed: u32) -> Self {
        Self {
            inv_x,
            inv_y,
            seed,
            // No query reaches this cell (it is 2³¹ wavelengths away).
            cell: (i32::MIN, i32::MIN),
            grads: [(0.0, 0.0); 4],
        }
    }

    /// The noise at (x, y), m.
    #[inline(always)]
    pub fn at(&mut self, x: f64, y: f64) -> f32 {
        let (lx, ly) = ((x * self.inv_x) as f32, (y * self.inv_y) as f32);
        gradient_with(lx, ly, |ix, iy| {
            if self.cell != (ix, iy) {
                self.cell = (ix, iy);
                self.grads = corners(ix, iy, self.seed);
            }
            self.grads
        })
    }
}

/// [`fbm`] with the footprint fixed: the octave weights are worked out once and each octave remembers
/// its last lattice cell's gradients (as [`Lattice`] does), so evaluating a scan line costs little more
/// than the arithmetic of the octaves it keeps. Gives the same values as [`fbm`] with the same arguments.
///
/// The octaves are kept as four lanes of plain arrays and evaluated lane by lane in straight-line loops,
/// which the compiler turns into 4-wide SSE arithmetic: the same IEEE operations in the same order as
/// one octave at a time, so the values are bit for bit those of the scalar [`Lattice`] (tested), at a
/// third of the cost — this is the inner loop of the texture cache and the truth orthophoto.
#[derive(Debug, Clone)]
pub struct Fbm {
    /// Per octave: 1 / wavelength (0 for lanes past `kept`, which then evaluate to 0 and are not summed).
    inv: [f64; MAX_OCTAVES],
    seed: [u32; MAX_OCTAVES],
    /// Per octave: the lattice cell whose corner gradients `grads` holds.
    cell_x: [i32; MAX_OCTAVES],
    cell_y: [i32; MAX_OCTAVES],
    /// Corner gradients per octave, corner-major: [g00.x, g00.y, g10.x, g10.y, g01.x, g01.y, g11.x, g11.y].
    grads: [[f32; MAX_OCTAVES]; 8],
    weights: [f32; MAX_OCTAVES],
    kept: usize,
    /// 1 / (sum of every octave's amplitude), 0 without octaves.
    inv_norm: f32,
}

/// Most octaves an [`Fbm`] holds.
pub const MAX_OCTAVES: usize = 4;

impl Fbm {
    /// The field of [`fbm`]`(·, ·, wavelength_m, octaves, gain, footprint_m, seed)`; at most
    /// [`MAX_OCTAVES`] octaves (more are dropped).
    pub fn new(wavelength_m: f32, octaves: u32, gain: f32, footprint_m: f32, seed: u32) -> Self {
        let octaves = octaves.min(MAX_OCTAVES as u32);
        // The normaliser counts every octave, evaluated or not, so a far view is the same field minus its
        // fine detail rather than a rescaled one.
        let mut norm = 0.0;
        let mut amp = 1.0;
        for _ in 0..octaves {
            norm += amp;
            amp *= gain;
        }
        let mut f = Self {
            inv: [0.0; MAX_OCTAVES],
            seed: [0; MAX_OCTAVES],
            // Lanes in use start on a cell no query reaches (2³¹ wavelengths away); the others sit on
            // cell (0, 0) with zero gradients, where they stay.
            cell_x: [0; MAX_OCTAVES],
            cell_y: [0; MAX_OCTAVES],
            grads: [[0.0; MAX_OCTAVES]; 8],
            weights: [0.0; MAX_OCTAVES],
            kept: 0,
            inv_norm: if norm > 0.0 { 1.0 / norm } else { 0.0 },
        };
        let mut amp = 1.0;
        let mut lambda = wavelength_m;
        for o in 0..octaves as usize {
            let w = band_weight(lambda, footprint_m);
            if w <= 0.0 {
                break;
            }
            f.inv[o] = 1.0 / lambda as f64;
            f.seed[o] = seed.wrapping_add((o as u32).wrapping_mul(0x9e37_79b9));
            f.cell_x[o] = i32::MIN;
            f.cell_y[o] = i32::MIN;
            f.weights[o] = w * amp;
            f.kept += 1;
            amp *= gain;
            lambda *= 0.5;
        }
        f
    }

    /// The field at (x, y), m: the four lanes in SSE2 registers (every x86-64 has them), written out
    /// because the compiler vectorises the portable loops below only in part.
    #[cfg(target_arch = "x86_64")]
    #[inline]
    pub fn at(&mut self, x: f64, y: f64) -> f32 {
        // SAFETY: SSE2 is part of the x86-64 baseline, so every x86-64 CPU runs it.
        unsafe { self.at_sse2(x, y) }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "sse2")]
    #[inline]
    fn at_sse2(&mut self, x: f64, y: f64) -> f32 {
        use std::arch::x86_64::*;
        let lanes = |a: &[f32; MAX_OCTAVES]| _mm_setr_ps(a[0], a[1], a[2], a[3]);
        let scaled = |p: f64| {
            let v = _mm_set1_pd(p);
            let lo = _mm_cvtpd_ps(_mm_mul_pd(v, _mm_setr_pd(self.inv[0], self.inv[1])));
            let hi = _mm_cvtpd_ps(_mm_mul_pd(v, _mm_setr_pd(self.inv[2], self.inv[3])));
            _mm_movelh_ps(lo, hi)
        };
        let (lx, ly) = (scaled(x), scaled(y));
        // Truncation, minus one where that rounded up (negative coordinates): floor.
        let floor = |l: __m128| {
            let t = _mm_cvttps_epi32(l);
            _mm_add_epi32(t, _mm_castps_si128(_mm_cmplt_ps(l, _mm_cvtepi32_ps(t))))
        };
        let (ix, iy) = (floor(lx), floor(ly));
        let cells = |c: &[i32; MAX_OCTAVES]| _mm_setr_epi32(c[0], c[1], c[2], c[3]);
        let same = _mm_and_si128(
            _mm_cmpeq_epi32(ix, cells(&self.cell_x)),
            _mm_cmpeq_epi32(iy, cells(&self.cell_y)),
        );
        let kept_mask = (1 << self.kept) - 1;
        if _mm_movemask_ps(_mm_castsi128_ps(same)) & kept_mask != kept_mask {
            // The finest octave moves every few texels, so this is not rare: the lanes come straight
            // out of the registers.
            let lanes_i = |c: __m128i| {
                [
                    _mm_cvtsi128_si32(c),
                    _mm_cvtsi128_si32(_mm_shuffle_epi32::<0b01_01_01_01>(c)),
                    _mm_cvtsi128_si32(_mm_shuffle_epi32::<0b10_10_10_10>(c)),
                    _mm_cvtsi128_si32(_mm_shuffle_epi32::<0b11_11_11_11>(c)),
                ]
            };
            self.enter(&lanes_i(ix), &lanes_i(iy));
        }
        let g = &self.grads;
        let one = _mm_set1_ps(1.0);
        let fx = _mm_sub_ps(lx, _mm_cvtepi32_ps(ix));
        let fy = _mm_sub_ps(ly, _mm_cvtepi32_ps(iy));
        let (fx1, fy1) = (_mm_sub_ps(fx, one), _mm_sub_ps(fy, one));
        let dot = |gx: &[f32; MAX_OCTAVES], gy: &[f32; MAX_OCTAVES], dx: __m128, dy: __m128| {
            _mm_add_ps(_mm_mul_ps(lanes(gx), dx), _mm_mul_ps(lanes(gy), dy))
        };
        let n00 = dot(&g[0], &g[1], fx, fy);
        let n10 = dot(&g[2], &g[3], fx1, fy);
        let n01 = dot(&g[4], &g[5], fx, fy1);
        let n11 = dot(&g[6], &g[7], fx1, fy1);
        // fade(t) = t·t·t·(t·(t·6 − 15) + 10), in the scalar order.
        let fade4 = |t: __m128| {
            let inner = _mm_add_ps(
                _mm_mul_ps(t, _mm_sub_ps(_mm_mul_ps(t, _mm_set1_ps(6.0)), _mm_set1_ps(15.0))),
                _mm_set1_ps(10.0),
            );
            _mm_mul_ps(_mm_mul_ps(_mm_mul_ps(t, t), t), inner)
        };
        let (u, v) = (fade4(fx), fade4(fy));
        let a = _mm_add_ps(n00, _mm_mul_ps(u, _mm_sub_ps(n10, n00)));
        let b = _mm_add_ps(n01, _mm_mul_ps(u, _mm_sub_ps(n11, n01)));
        let val = _mm_mul_ps(_mm_set1_ps(1.4), _mm_add_ps(a, _mm_mul_ps(v, _mm_sub_ps(b, a))));
        let wv = _mm_mul_ps(lanes(&self.weights), val);
        // Summed in octave order, as the scalar sum is.
        let lane = [
            _mm_cvtss_f32(wv),
            _mm_cvtss_f32(_mm_shuffle_ps::<0b01_01_01_01>(wv, wv)),
            _mm_cvtss_f32(_mm_shuffle_ps::<0b10_10_10_10>(wv, wv)),
            _mm_cvtss_f32(_mm_shuffle_ps::<0b11_11_11_11>(wv, wv)),
        ];
        let mut sum = 0.0;
        for l in &lane[..self.kept] {
            sum += l;
        }
        sum * self.inv_norm
    }

    /// The field at (x, y), m (portable lanes).
    #[cfg(not(target_arch = "x86_64"))]
    #[inline]
    pub fn at(&mut self, x: f64, y: f64) -> f32 {
        const L: usize = MAX_OCTAVES;
        let (mut lx, mut ly) = ([0f32; L], [0f32; L]);
        for o in 0..L {
            lx[o] = (x * self.inv[o]) as f32;
            ly[o] = (y * self.inv[o]) as f32;
        }
        // Truncation plus a correction instead of `floor` (see `gradient_with`).
        let (mut ix, mut iy) = ([0i32; L], [0i32; L]);
        for o in 0..L {
            ix[o] = lx[o] as i32;
            iy[o] = ly[o] as i32;
            ix[o] -= (lx[o] < ix[o] as f32) as i32;
            iy[o] -= (ly[o] < iy[o] as f32) as i32;
        }
        let mut moved = false;
        for o in 0..L {
            moved |= (ix[o] != self.cell_x[o]) | (iy[o] != self.cell_y[o]);
        }
        if moved {
            self.enter(&ix, &iy);
        }
        let g = &self.grads;
        let mut val = [0f32; L];
        for o in 0..L {
            let (fx, fy) = (lx[o] - ix[o] as f32, ly[o] - iy[o] as f32);
            let n00 = g[0][o] * fx + g[1][o] * fy;
            let n10 = g[2][o] * (fx - 1.0) + g[3][o] * fy;
            let n01 = g[4][o] * fx + g[5][o] * (fy - 1.0);
            let n11 = g[6][o] * (fx - 1.0) + g[7][o] * (fy - 1.0);
            let (u, v) = (fade(fx), fade(fy));
            let a = n00 + u * (n10 - n00);
            let b = n01 + u * (n11 - n01);
            val[o] = self.weights[o] * (1.4 * (a + v * (b - a)));
        }
        // Summed in octave order, as the scalar sum is.
        let mut sum = 0.0;
        for v in &val[..self.kept] {
            sum += v;
        }
        sum * self.inv_norm
    }

    /// Loads the corner gradients of the cells the kept octaves moved into.
    fn enter(&mut self, ix: &[i32; MAX_OCTAVES], iy: &[i32; MAX_OCTAVES]) {
        for o in 0..self.kept {
            if (ix[o], iy[o]) != (self.cell_x[o], self.cell_y[o]) {
                (self.cell_x[o], self.cell_y[o]) = (ix[o], iy[o]);
                let c = corners(ix[o], iy[o], self.seed[o]);
                for (k, (gx, gy)) in c.into_iter().enumerate() {
                    self.grads[2 * k][o] = gx;
                    self.grads[2 * k + 1][o] = gy;
                }
            }
        }
    }
}

/// Weight of a component of wavelength `wavelength_m` seen through a pixel footprint `footprint_m`:
/// one above four footprints, zero at the Nyquist limit (two footprints), smooth in between.
#[inline]
pub fn band_weight(wavelength_m: f32, footprint_m: f32) -> f32 {
    let t = ((wavelength_m / footprint_m.max(1e-6)) - 2.0) * 0.5;
    smoothstep01(t)
}

/// Fractal sum of `octaves` octaves of gradient noise, the first of wavelength `wavelength_m`, each next
/// one half as long and `gain` times as strong, divided by the sum of the amplitudes: a zero-mean field in
/// roughly [-1, 1]. Octaves finer than the footprint allows are dropped (their mean, zero, is what a pixel
/// sees). At most [`MAX_OCTAVES`] octaves are summed.
#[inline]
pub fn fbm(x: f64, y: f64, wavelength_m: f32, octaves: u32, gain: f32, footprint_m: f32, seed: u32) -> f32 {
    Fbm::new(wavelength_m, octaves, gain, footprint_m, seed).at(x, y)
}

/// Smoothstep on [0, 1] (clamped).
#[inline]
pub fn smoothstep01(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Smoothstep from `e0` to `e1` (either order).
#[inline]
pub fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    smoothstep01((x - e0) / (e1 - e0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_noise_is_zero_mean_bounded_and_seeded() {
        let (mut s, mut s2, mut mx) = (0.0f64, 0.0f64, 0.0f32);
        let n = 200;
        for i in 0..n {
            for j in 0..n {
                let v = gradient(i as f32 * 0.173, j as f32 * 0.191, 7);
                s += v as f64;
                s2 += (v * v) as f64;
                mx = mx.max(v.abs());
            }
        }
        let m = s / (n * n) as f64;
        let sd = (s2 / (n * n) as f64 - m * m).sqrt();
        assert!(m.abs() < 0.03, "mean {m}");
        assert!(sd > 0.15 && sd < 0.5, "sd {sd}");
        assert!(mx <= 1.05, "max {mx}");
        assert_ne!(gradient(3.3, 4.4, 1), gradient(3.3, 4.4, 2));
    }

    #[test]
    fn the_scan_line_fields_equal_the_pointwise_ones() {
        let mut f = Fbm::new(0.006, 3, 0.7, 0.0007, 11);
        let mut l = Lattice::new(0.004, 0.004, 5);
        for k in 0..2000 {
            let (x, y) = (3.1 + k as f64 * 0.0005, -2.7 + (k % 37) as f64 * 0.0011);
            assert_eq!(f.at(x, y), fbm(x, y, 0.006, 3, 0.7, 0.0007, 11));
            assert_eq!(
                l.at(x, y),
                gradient((x * (1.0 / 0.004)) as f32, (y * (1.0 / 0.004)) as f32, 5)
            );
        }
    }

    #[test]
    fn the_four_lane_fbm_equals_one_lattice_per_octave_bit_for_bit() {
        // The scalar definition: each octave its own Lattice, summed in order.
        let reference = |x: f64, y: f64, lambda: f32, octaves: u32, gain: f32, fp: f32, seed: u32| {
            let (mut norm, mut amp) = (0.0f32, 1.0f32);
            for _ in 0..octaves {
                norm += amp;
                amp *= gain;
            }
            let (mut sum, mut amp, mut l) = (0.0f32, 1.0f32, lambda);
            for o in 0..octaves {
                let w = band_weight(l, fp);
                if w <= 0.0 {
                    break;
                }
                let inv = 1.0 / l as f64;
                let mut lat = Lattice::with_inverse(inv, inv, seed.wrapping_add(o.wrapping_mul(0x9e37_79b9)));
                sum += w * amp * lat.at(x, y);
                amp *= gain;
                l *= 0.5;
            }
            sum * (1.0 / norm)
        };
        for (lambda, octaves, gain, fp) in
            [(0.006, 3, 0.7, 0.0005), (0.04, 3, 0.5, 0.004), (0.7, 4, 0.5, 0.0)]
        {
            let mut f = Fbm::new(lambda, octaves, gain, fp, 99);
            for k in 0..5000 {
                // Scan lines and jumps, both signs of the coordinates.
                let (x, y) = (
                    -3.7 + (k / 50) as f64 * 0.0131,
                    2.9 - (k % 50) as f64 * 0.00047 * (1 + k % 3) as f64,
                );
                let (a, b) = (f.at(x, y), reference(x, y, lambda, octaves, gain, fp, 99));
                assert_eq!(a.to_bits(), b.to_bits(), "{a} vs {b} at ({x}, {y}), λ {lambda}");
            }
        }
    }

    #[test]
    fn octaves_below_nyquist_are_dropped() {
        // With a footprint of 1 m, a 1 mm grain contributes nothing.
        assert_eq!(fbm(1.23, 4.56, 0.001, 3, 0.5, 1.0, 3), 0.0);
        assert!(band_weight(0.01, 0.001) == 1.0 && band_weight(0.002, 0.001) == 0.0);
    }
}
