//! The camera as the blend samples it: undistorted ↔ distorted pixels, and each pixel's weight.

use super::*;
use types::{CameraModel, Lens};

/// A view's distorted pixel (u, v) of a grid pixel and, for an ortho view, its undistorted pixel and
/// distance along the optical axis (what the occlusion test takes).
pub(super) type ViewPoint = (f64, f64, Option<(f64, f64, f64)>);

#[derive(Debug, Clone, Copy)]
pub(super) struct Cam {
    pub(super) fx: f64,
    pub(super) fy: f64,
    pub(super) cx: f64,
    pub(super) cy: f64,
    /// The lens's distortion ([`types::Lens`], the one implementation).
    pub(super) lens: Lens,
    pub(super) w: f64,
    pub(super) h: f64,
    pub(super) half_u: f64,
    pub(super) half_v: f64,
}

impl Cam {
    pub(super) fn new(c: &CameraModel) -> Self {
        let (w, h) = (c.width as f64, c.height as f64);
        Self {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            lens: c.lens(),
            w,
            h,
            half_u: c.cx.max(w - 1.0 - c.cx).max(0.5),
            half_v: c.cy.max(h - 1.0 - c.cy).max(0.5),
        }
    }

    /// Distorted pixel of grid pixel (c, r) through view `g`, or None outside the image.
    #[inline]
    pub(super) fn image_point(&self, g: &[f64; 9], c: f64, r: f64) -> Option<(f64, f64)> {
        let z = g[6] * c + g[7] * r + g[8];
        if z <= 0.0 {
            return None;
        }
        let uu = (g[0] * c + g[1] * r + g[2]) / z;
        let vv = (g[3] * c + g[4] * r + g[5]) / z;
        self.distort(uu, vv)
    }

    /// Distorted pixel of grid pixel (c, r), whose bottom depth is `depth`, through `view`, and whether
    /// the camera sees that bottom point (false when `zbuf` says the relief hides it; always true for a
    /// plane view); None outside the image (or where an ortho view has no depth).
    #[inline]
    pub(super) fn view_point(
        &self,
        view: &View,
        zbuf: Option<&DepthBuffer>,
        c: f64,
        r: f64,
        depth: f32,
    ) -> Option<(f64, f64, bool)> {
        let (u, v, z) = self.view_point_z(view, c, r, depth)?;
        let seen = z.is_none_or(|(uu, vv, z)| zbuf.is_none_or(|b| !b.hides(uu, vv, z)));
        Some((u, v, seen))
    }

    /// [`Cam::view_point`] without the occlusion test: the distorted pixel and, for an ortho view, the
    /// undistorted pixel and distance along the optical axis that the test needs.
    #[inline]
    pub(super) fn view_point_z(&self, view: &View, c: f64, r: f64, depth: f32) -> Option<ViewPoint> {
        let Some(p) = &view.ortho else {
            return self.image_point(&view.g, c, r).map(|(u, v)| (u, v, None));
        };
        let d = depth as f64;
        // z is the point's distance along the optical axis (K's last row is (0, 0, 1)); a NaN depth
        // makes it NaN.
        let z = p[8] * c + p[9] * r + p[10] * d + p[11];
        if z.is_nan() || z <= 0.0 {
            return None;
        }
        let uu = (p[0] * c + p[1] * r + p[2] * d + p[3]) / z;
        let vv = (p[4] * c + p[5] * r + p[6] * d + p[7]) / z;
        self.distort(uu, vv).map(|(u, v)| (u, v, Some((uu, vv, z))))
    }

    /// Stored (distorted) pixel → undistorted pixel ([`Lens::undistort_pixel`]).
    pub(super) fn undistort(&self, u: f64, v: f64) -> (f64, f64) {
        self.lens.undistort_pixel(u, v)
    }

    /// Undistorted pixel → stored (distorted) pixel, or None outside the image.
    #[inline]
    pub(super) fn distort(&self, uu: f64, vv: f64) -> Option<(f64, f64)> {
        let (u, v) = self.lens.distort_pixel(uu, vv);
        (u >= 0.0 && v >= 0.0 && u <= self.w - 1.0 && v <= self.h - 1.0).then_some((u, v))
    }

    /// The blending weight: highest at the image centre, zero on its border.
    #[inline]
    pub(super) fn weight(&self, u: f64, v: f64) -> f64 {
        let dx = ((u - self.cx) / self.half_u).min(1.0);
        let dy = ((v - self.cy) / self.half_v).min(1.0);
        (1.0 - dx * dx) * (1.0 - dy * dy) + 1e-9
    }
}
