//! A source image as the blend samples it: the flat-field-compensated log intensities and their 2× box
//! pyramid, with the clipped pixels pooled alike.

use super::*;
use crate::images::ImageCache;
use crate::lighting::{FlatField, SATURATED_DN};

/// A compensated log image and its 2× box pyramid.
pub(super) struct SourceImage {
    /// Levels kept; `levels[k]` is None when level k was dropped to save memory.
    pub(super) levels: Vec<Option<Plane>>,
    /// Per kept level, the fraction of clipped sensor pixels (at or above [`SATURATED_DN`]) pooled like
    /// the intensities; None when the image has no clipped pixel.
    pub(super) clipped: Option<Vec<Option<Plane>>>,
    /// The relief as its camera sees it, when the image is ortho-rectified.
    pub(super) zbuf: Option<DepthBuffer>,
}

pub(super) struct Plane {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) data: Vec<f32>,
}

impl Plane {
    pub(super) fn half(&self) -> Plane {
        let (w, h) = (self.w.div_ceil(2), self.h.div_ceil(2));
        let mut data = vec![0.0; w * h];
        for y in 0..h {
            let (y0, y1) = (2 * y, (2 * y + 1).min(self.h - 1));
            for x in 0..w {
                let (x0, x1) = (2 * x, (2 * x + 1).min(self.w - 1));
                let a = &self.data;
                data[y * w + x] = 0.25
                    * (a[y0 * self.w + x0] + a[y0 * self.w + x1] + a[y1 * self.w + x0] + a[y1 * self.w + x1]);
            }
        }
        Plane { w, h, data }
    }

    #[inline]
    pub(super) fn bilinear(&self, u: f64, v: f64) -> f32 {
        let u = u.clamp(0.0, (self.w - 1) as f64);
        let v = v.clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (u.floor() as usize, v.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
        let a = &self.data;
        let top = a[y0 * self.w + x0] + fx * (a[y0 * self.w + x1] - a[y0 * self.w + x0]);
        let bot = a[y1 * self.w + x0] + fx * (a[y1 * self.w + x1] - a[y1 * self.w + x0]);
        top + fy * (bot - top)
    }
}

impl SourceImage {
    pub(super) fn build(img: &image::GrayImage, flat: &FlatField, keep_from: usize, keep_to: usize) -> Self {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let pyramid = |mut plane: Plane| {
            let mut levels = Vec::new();
            for k in 0..=keep_to {
                let next = (k < keep_to).then(|| plane.half());
                levels.push((k >= keep_from).then_some(plane));
                match next {
                    Some(p) => plane = p,
                    None => break,
                }
            }
            levels
        };
        let levels = pyramid(Plane {
            w,
            h,
            data: flat.compensate_log(img.as_raw(), w, h),
        });
        let clipped = img.as_raw().iter().any(|&p| p >= SATURATED_DN).then(|| {
            pyramid(Plane {
                w,
                h,
                data: img
                    .as_raw()
                    .iter()
                    .map(|&p| if p >= SATURATED_DN { 1.0 } else { 0.0 })
                    .collect(),
            })
        });
        Self {
            levels,
            clipped,
            zbuf: None,
        }
    }

    /// Whether the sample at (`u`, `v`) touches a clipped sensor pixel.
    #[inline]
    pub(super) fn clipped_at(&self, level: usize, u: f64, v: f64) -> bool {
        let Some(c) = &self.clipped else { return false };
        let p = c[level].as_ref().expect("level kept");
        let s = (1u32 << level) as f64;
        p.bilinear((u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5) > 0.0
    }

    #[inline]
    pub(super) fn sample(&self, level: usize, u: f64, v: f64) -> f32 {
        let p = self.levels[level].as_ref().expect("level kept");
        let s = (1u32 << level) as f64;
        p.bilinear((u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5)
    }
}

/// The loaded source images, by placement index.
pub(super) type Cache = ImageCache<SourceImage>;
