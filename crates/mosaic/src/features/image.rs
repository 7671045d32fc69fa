//! A single-channel f32 raster with a row stride, and the integral image SURF's box filters run on.

/// A grey image of `f32` samples, row-major with a stride (in samples) that may exceed the width.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    width: usize,
    height: usize,
    stride: usize,
    data: Vec<f32>,
}

impl GrayImage {
    /// A zero image.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            stride: width,
            data: vec![0.0; width * height],
        }
    }

    /// Wraps row-major samples; `None` when `data` is shorter than `stride * height` or `stride < width`.
    pub fn from_vec(width: usize, height: usize, stride: usize, data: Vec<f32>) -> Option<Self> {
        (stride >= width && data.len() >= stride * height).then_some(Self {
            width,
            height,
            stride,
            data,
        })
    }

    /// An image whose pixel (x, y) is `f(x, y)`.
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> f32) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Self {
            width,
            height,
            stride: width,
            data,
        }
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row stride, samples.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// One row.
    #[inline]
    pub fn row(&self, y: usize) -> &[f32] {
        &self.data[y * self.stride..y * self.stride + self.width]
    }

    /// One row, mutable.
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [f32] {
        &mut self.data[y * self.stride..y * self.stride + self.width]
    }

    /// Pixel (x, y); panics outside the image (callers index inside their own bounds).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.stride + x]
    }

    /// Bilinear sample at (x, y) in pixel coordinates (centre of the top-left pixel at 0, 0); `None` outside
    /// `[0, w-1] × [0, h-1]`.
    #[inline]
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0) || x > (self.width - 1) as f64 || y > (self.height - 1) as f64 {
            return None;
        }
        let x0 = (x as usize).min(self.width.saturating_sub(2));
        let y0 = (y as usize).min(self.height.saturating_sub(2));
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        let i = y0 * self.stride + x0;
        let (x1, y1) = (
            usize::from(self.width > 1),
            if self.height > 1 { self.stride } else { 0 },
        );
        let top = self.data[i] * (1.0 - fx) + self.data[i + x1] * fx;
        let bot = self.data[i + y1] * (1.0 - fx) + self.data[i + y1 + x1] * fx;
        Some(top * (1.0 - fy) + bot * fy)
    }

    /// Half-resolution image by 2×2 averaging (one pyramid level).
    pub fn downsample2(&self) -> GrayImage {
        let (w, h) = ((self.width / 2).max(1), (self.height / 2).max(1));
        let mut out = GrayImage::new(w, h);
        for y in 0..h {
            let (r0, r1) = (
                self.row((2 * y).min(self.height - 1)),
                self.row((2 * y + 1).min(self.height - 1)),
            );
            let o = out.row_mut(y);
            for (x, v) in o.iter_mut().enumerate() {
                let (a, b) = (2 * x, (2 * x + 1).min(self.width - 1));
                *v = 0.25 * (r0[a] + r0[b] + r1[a] + r1[b]);
            }
        }
        out
    }

    /// Mean and standard deviation of all samples.
    pub fn mean_std(&self) -> (f64, f64) {
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for y in 0..self.height {
            for &v in self.row(y) {
                s += v as f64;
                s2 += (v as f64) * (v as f64);
            }
        }
        let n = (self.width * self.height).max(1) as f64;
        let m = s / n;
        (m, (s2 / n - m * m).max(0.0).sqrt())
    }
}

/// Summed-area table with a zero first row and column: `sum(x0..x1, y0..y1)` in four look-ups.
#[derive(Debug, Clone)]
pub struct IntegralImage {
    width: usize,
    height: usize,
    // (width + 1) × (height + 1); f64 because box sums over large SURF filters cancel catastrophically in f32.
    data: Vec<f64>,
}

impl IntegralImage {
    /// Integral of `img`.
    pub fn new(img: &GrayImage) -> Self {
        let mut me = Self {
            width: 0,
            height: 0,
            data: Vec::new(),
        };
        me.recompute(img);
        me
    }

    /// Integral of the squares of `img` (for local variance).
    pub fn of_squares(img: &GrayImage) -> Self {
        let (w, h) = (img.width(), img.height());
        let mut data = vec![0.0; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut run = 0.0;
            for (x, &v) in img.row(y).iter().enumerate() {
                run += (v as f64) * (v as f64);
                data[(y + 1) * (w + 1) + x + 1] = data[y * (w + 1) + x + 1] + run;
            }
        }
        Self {
            width: w,
            height: h,
            data,
        }
    }

    /// Recomputes in place, reusing the buffer.
    pub fn recompute(&mut self, img: &GrayImage) {
        let (w, h) = (img.width(), img.height());
        self.width = w;
        self.height = h;
        self.data.clear();
        self.data.resize((w + 1) * (h + 1), 0.0);
        for y in 0..h {
            let mut run = 0.0;
            for (x, &v) in img.row(y).iter().enumerate() {
                run += v as f64;
                self.data[(y + 1) * (w + 1) + x + 1] = self.data[y * (w + 1) + x + 1] + run;
            }
        }
    }

    /// Width of the source image.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The table, (width + 1) × (height + 1), row-major: entry (x, y) is the sum over [0, x) × [0, y).
    pub fn data(&self) -> &[f64] {
        &self.data
    }

    /// Height of the source image.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Sum over the rectangle with top-left (x, y) and size (w, h), clipped to the image.
    #[inline]
    pub fn box_sum(&self, x: i64, y: i64, w: i64, h: i64) -> f64 {
        let x0 = x.clamp(0, self.width as i64) as usize;
        let y0 = y.clamp(0, self.height as i64) as usize;
        let x1 = (x + w).clamp(0, self.width as i64) as usize;
        let y1 = (y + h).clamp(0, self.height as i64) as usize;
        if x1 <= x0 || y1 <= y0 {
            return 0.0;
        }
        let s = self.width + 1;
        self.data[y1 * s + x1] - self.data[y0 * s + x1] - self.data[y1 * s + x0] + self.data[y0 * s + x0]
    }

    /// Number of pixels of the clipped rectangle (for means near the border).
    #[inline]
    pub fn box_area(&self, x: i64, y: i64, w: i64, h: i64) -> f64 {
        let x0 = x.clamp(0, self.width as i64);
        let y0 = y.clamp(0, self.height as i64);
        let x1 = (x + w).clamp(0, self.width as i64);
        let y1 = (y + h).clamp(0, self.height as i64);
        ((x1 - x0).max(0) * (y1 - y0).max(0)) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_sum_matches_brute_force_and_clips() {
        let img = GrayImage::from_fn(7, 5, |x, y| (x * 3 + y * 11 % 7) as f32);
        let ii = IntegralImage::new(&img);
        let brute = |x0: usize, y0: usize, x1: usize, y1: usize| -> f64 {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .map(|(x, y)| img.get(x, y) as f64)
                .sum()
        };
        assert_eq!(ii.box_sum(1, 1, 3, 2), brute(1, 1, 4, 3));
        assert_eq!(ii.box_sum(-2, -2, 4, 4), brute(0, 0, 2, 2));
        assert_eq!(ii.box_sum(5, 3, 10, 10), brute(5, 3, 7, 5));
        assert_eq!(ii.box_area(5, 3, 10, 10), 4.0);
    }

    #[test]
    fn bilinear_interpolates_a_ramp_exactly() {
        let img = GrayImage::from_fn(6, 4, |x, y| (2 * x + 5 * y) as f32);
        let v = img.bilinear(2.25, 1.5).unwrap();
        assert!((v - (4.5 + 7.5)).abs() < 1e-5);
        assert!(img.bilinear(5.0, 3.0).is_some());
        assert!(img.bilinear(5.01, 0.0).is_none());
    }
}
