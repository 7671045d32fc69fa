//! The coarse-to-fine pyramid both the direct refinement and the shift search read: 2×2 means, with a
//! bilinear look-up that returns a pixel's value and gradients together.

use crate::features::GrayImage;
use nalgebra::Matrix3;

/// One pyramid level, contiguous rows. Gradients are not stored: [`Level::sample`] interpolates the
/// central differences from the 4×4 neighbourhood it reads anyway, which costs a few loads per sample and
/// saves building two gradient images per level for pixels that are mostly never sampled.
pub(super) struct Level {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) v: Vec<f32>,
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
    pub(super) fn sample(&self, u: f64, v: f64) -> Option<[f32; 3]> {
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
    pub(super) levels: Vec<Level>,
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

/// Level-L coordinates → level-0 coordinates for a 2×2-mean pyramid (pixel centres at integers).
pub(super) fn level_to_full(level: usize) -> Matrix3<f64> {
    let s = (1u32 << level) as f64;
    Matrix3::new(s, 0.0, (s - 1.0) / 2.0, 0.0, s, (s - 1.0) / 2.0, 0.0, 0.0, 1.0)
}
