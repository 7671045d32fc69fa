//! Blending (paper §5.5): from placed images to one seamless mosaic raster.
//!
//! 1. Every output pixel looks into the images that cover it (grid → {W} → inverse homography →
//!    distortion → bilinear sample of the flat-field-compensated log image) and takes the one whose
//!    weight — falling with the distance to the image centre — is highest: the *composite* and its label
//!    map, whose label boundaries are the seams.
//! 2. Gradient domain: inside one label the target gradient is that image's own; across a seam it is the
//!    average of the two images' gradients over that edge (each image sampled on both sides), or zero
//!    ([`SeamGradients`]). The intensities are recovered by solving the screened Poisson equation
//!    `−∇²I + s·I = −div G + s·composite` with Neumann conditions on the coverage mask
//!    ([`crate::poisson`]). Everything happens on `ln(I + 1)`, where the gains of different exposures and
//!    the lighting are offsets, which is what gradient-domain blending removes exactly.
//!
//! Key decision (bounded memory): **coarse global solve + per-tile fine solves.** The whole mosaic is
//! solved once at a coarse resolution (factor 2^k, at most [`BlendConfig::coarse_max_px`] cells, sampled
//! from each image's pyramid level so nothing aliases); that carries every low frequency across the
//! whole survey, which no tile can see. Then the fine mosaic is produced tile by tile, band by band: each
//! tile plus a margin is composited and solved at full resolution with Dirichlet values on its margin's
//! outer ring equal to the *fine composite plus the upsampled coarse correction* (`I_c − composite_c`);
//! the margin lets the boundary's small high-frequency error decay before the tile's core, so tiles agree
//! where they meet. Memory is the coarse problem plus a few tiles plus the images one band touches,
//! whatever the mosaic's size; rows leave through a sink in order (the GeoTIFF writer streams them).
//! When the whole mosaic fits in the coarse cap, the coarse solve *is* the full-resolution solve.
//!
//! **Ortho-rectification.** With a height map of the bottom ([`BlendInputs::relief`]), every placement
//! that carries its 3D camera ([`crate::PlacedCamera`]) is sampled through it instead of its plane
//! homography: grid pixel (c, r) → {W} (n, e) → depth d from the map → X = (n, e, d) → x_c = R_wcᵀ (X − C) →
//! the undistorted pixel K x_c / z_c → distortion → bilinear sample. Grid → {W} is affine, so each view
//! holds one 3×4 matrix P with `K x_c = P · (c, r, d, 1)` and the depth is looked up once per pixel, not
//! once per view. A view's bounding box is its footprint at the map's shallowest and deepest depth (every
//! ray's ground track runs between the two). Occlusion: every ortho-rectified image carries a depth
//! buffer, the height map rasterised into its undistorted frame (the nearest relief along each ray); a
//! mosaic pixel that lies behind it is hidden from that camera, and the best camera that sees it wins
//! (the best hidden one only where none does, so that coverage is the same). Across the edge of an
//! occlusion, where neither camera sees the other's side, the seam keeps the composite's own step (a
//! rock's rim against the floor behind it) instead of asking for none. Placements without a camera keep
//! the homography, and without a relief the blend is what it was, to the byte.

use crate::ImagePlacement;
pub use crate::images::{FileImages, ImageSource, MemoryImages};
use crate::images::{ImageCache, ImageError};
use crate::lighting::{FlatField, FlatFieldConfig, FlatFieldEstimator, SATURATED_DN};
use crate::poisson::{CellKind, PoissonConfig, PoissonError, PoissonSolver};
use crate::surface::HeightMap;
use nalgebra::Matrix3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use thiserror::Error;
use types::CameraModel;

/// Label of a pixel no image covers.
pub const NO_LABEL: u32 = u32::MAX;

/// How gradients across a seam are compensated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeamGradients {
    /// The mean of both images' gradients over the seam edge (keeps texture that crosses the seam).
    Average,
    /// Zero: the seam edge asks for no change at all (the simplest form of Pérez et al.).
    Zero,
}

/// Parameters of the blending; one TOML section `[blend]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BlendConfig {
    /// Side of the square tiles of the fine pass, output pixels (the memory cap of one tile solve).
    pub tile_px: usize,
    /// Margin solved around every tile and thrown away, output pixels.
    pub margin_px: usize,
    /// Most cells of the coarse global solve; a mosaic of at most this many pixels is solved in one piece.
    pub coarse_max_px: usize,
    /// Screening weight `s` (per pixel², dimensionless): how strongly the result is held to the
    /// composite's own level; tiny, so that seams are removed but the mean level is defined.
    pub screening: f32,
    /// Seam-gradient compensation.
    pub seam_gradients: SeamGradients,
    /// Percentiles (0–100) of the blended mosaic mapped to 0 and 255 in the 8-bit output; `None` writes
    /// the blended intensities as they are.
    pub stretch_percentiles: Option<(f64, f64)>,
    /// Estimate and divide out a flat field (the spots' lighting).
    pub compensate_lighting: bool,
    /// Scale of the illumination levelling, m: the blended log intensity minus its mean over a Gaussian
    /// window of this σ (plus the mosaic's median), so that what the flat field cannot model — the
    /// bottom's brightness changing with its range to the spots over relief, and the slow drift that
    /// integrating gradients over hundreds of seams accumulates — is removed and one tone map fits the
    /// whole mosaic. Choose it several times the largest object to be seen (mussels: 1–3 cm); `None`
    /// keeps the gradient solution's own low frequencies.
    pub level_scale_m: Option<f64>,
    /// The flat-field estimate.
    pub flat_field: FlatFieldConfig,
    /// The multigrid solver.
    pub poisson: PoissonConfig,
    /// The occlusion test of the ortho-rectification takes the bottom this much higher (m) where the
    /// height map is not trusted ([`HeightMap::supports`]): nothing there is drawn, and a rock the tie
    /// points and the sweep missed there (a top clipped white by the lights) would hide what lies
    /// behind it from the views beyond it, which draw the rock instead. 0: the map's own depth.
    pub unknown_relief_m: f64,
}

impl Default for BlendConfig {
    fn default() -> Self {
        Self {
            tile_px: 512,
            margin_px: 48,
            coarse_max_px: 2_000_000,
            screening: 1e-6,
            seam_gradients: SeamGradients::Average,
            stretch_percentiles: Some((0.5, 99.5)),
            compensate_lighting: true,
            level_scale_m: None,
            flat_field: FlatFieldConfig::default(),
            poisson: PoissonConfig::default(),
            unknown_relief_m: 0.3,
        }
    }
}

/// What stops a blend.
#[derive(Debug, Error)]
pub enum BlendError {
    /// An image could not be read.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The inputs are unusable.
    #[error("blend: {0}")]
    BadInput(String),
    /// The Poisson solver refused a problem (a bug if it happens: the blender builds the problems).
    #[error(transparent)]
    Poisson(#[from] PoissonError),
    /// The sink refused rows (e.g. the GeoTIFF could not be written).
    #[error("writing the mosaic: {0}")]
    Sink(String),
}

/// The output raster: `width × height` pixels and the affine map from a pixel centre's indices to {W}.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MosaicGrid {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `[north, east] = pixel_to_world · [col, row, 1]` for the centre of pixel (col, row), metres.
    pub pixel_to_world: [[f64; 3]; 2],
}

impl MosaicGrid {
    /// A grid whose rows run along {W}'s east axis and columns along south; the top-left pixel's
    /// corner is at (`north_max`, `east_min`).
    pub fn north_up(north_max: f64, east_min: f64, pixel_m: f64, width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            pixel_to_world: [
                [0.0, -pixel_m, north_max - 0.5 * pixel_m],
                [pixel_m, 0.0, east_min + 0.5 * pixel_m],
            ],
        }
    }

    /// {W} (north, east) of the centre of pixel (col, row); fractional indices allowed.
    pub fn world(&self, col: f64, row: f64) -> (f64, f64) {
        let m = &self.pixel_to_world;
        (
            m[0][0] * col + m[0][1] * row + m[0][2],
            m[1][0] * col + m[1][1] * row + m[1][2],
        )
    }

    fn matrix(&self) -> Matrix3<f64> {
        let m = &self.pixel_to_world;
        Matrix3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], 0.0, 0.0, 1.0,
        )
    }

    /// The grid coarser by `factor`: its pixel (C, R) covers fine pixels `C·f .. C·f + f`.
    pub fn coarsened(&self, factor: usize) -> Self {
        let f = factor as f64;
        let o = (f - 1.0) / 2.0;
        let m = &self.pixel_to_world;
        let row = |r: [f64; 3]| [r[0] * f, r[1] * f, r[0] * o + r[1] * o + r[2]];
        Self {
            width: self.width.div_ceil(factor),
            height: self.height.div_ceil(factor),
            pixel_to_world: [row(m[0]), row(m[1])],
        }
    }
}

/// Rows of the blended mosaic, handed to the sink top to bottom.
#[derive(Debug)]
pub struct BlendedRows<'a> {
    /// First row.
    pub y0: usize,
    /// Number of rows.
    pub rows: usize,
    /// Row length.
    pub width: usize,
    /// Blended `ln(I + 1)`, NaN outside coverage.
    pub log: &'a [f32],
    /// The plain composite `ln(I + 1)` (highest weight image per pixel), NaN outside coverage.
    pub composite: &'a [f32],
    /// Index of the placement each composite pixel came from, [`NO_LABEL`] outside coverage.
    pub labels: &'a [u32],
    /// 8-bit grey after the tone map, 0 outside coverage.
    pub gray: &'a [u8],
    /// 255 inside coverage, 0 outside.
    pub alpha: &'a [u8],
}

/// What a blend did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlendStats {
    /// Output size.
    pub width: usize,
    /// Output size.
    pub height: usize,
    /// Coarse factor of the global solve (1: solved in one piece at full resolution).
    pub coarse_factor: usize,
    /// Fine tiles solved (0 when the coarse solve was the full one).
    pub tiles: usize,
    /// Covered output pixels.
    pub covered_px: usize,
    /// Most multigrid iterations of any solve.
    pub max_solver_cycles: usize,
    /// Worst final relative residual of any solve.
    pub worst_residual: f64,
    /// Linear intensities mapped to 0 and 255.
    pub tone_range: (f64, f64),
    /// Images that contributed.
    pub images_used: usize,
    /// Images left out, with the reason.
    pub images_skipped: Vec<(PathBuf, String)>,
    /// Images that went into the flat field (0: none estimated).
    pub flat_field_images: usize,
}

/// Progress of a long step: (step name, done, total).
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

/// Everything a blend needs.
pub struct BlendInputs<'a> {
    /// The images' placements in {W}.
    pub placements: &'a [ImagePlacement],
    /// The camera that took them (its distortion is applied when sampling).
    pub camera: &'a CameraModel,
    /// Where the pixels come from.
    pub source: &'a dyn ImageSource,
    /// The output raster.
    pub grid: &'a MosaicGrid,
    /// Parameters.
    pub config: &'a BlendConfig,
    /// A flat field estimated elsewhere; `None` estimates one here when the config asks for it.
    pub flat_field: Option<FlatField>,
    /// The bottom's relief: placements with a [`crate::PlacedCamera`] are ortho-rectified through it
    /// (module documentation); `None` places every image by its homography.
    pub relief: Option<&'a HeightMap>,
}

/// One image as seen from one grid.
#[derive(Debug, Clone)]
struct View {
    index: usize,
    /// Grid pixel indices → homogeneous undistorted image pixel.
    g: [f64; 9],
    /// Ortho-rectified view: (grid column, row, bottom depth, 1) → homogeneous undistorted image pixel
    /// (row-major 3×4), used instead of `g`.
    ortho: Option<[f64; 12]>,
    /// Bounding box in grid pixels, [x0, x1) × [y0, y1).
    bbox: [usize; 4],
    /// Pyramid level to sample.
    level: usize,
}

/// A view's distorted pixel (u, v) of a grid pixel and, for an ortho view, its undistorted pixel and
/// distance along the optical axis (what the occlusion test takes).
type ViewPoint = (f64, f64, Option<(f64, f64, f64)>);

#[derive(Debug, Clone, Copy)]
struct Cam {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    k1: f64,
    k2: f64,
    w: f64,
    h: f64,
    half_u: f64,
    half_v: f64,
}

impl Cam {
    fn new(c: &CameraModel) -> Self {
        let (w, h) = (c.width as f64, c.height as f64);
        Self {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            k1: c.k1,
            k2: c.k2,
            w,
            h,
            half_u: c.cx.max(w - 1.0 - c.cx).max(0.5),
            half_v: c.cy.max(h - 1.0 - c.cy).max(0.5),
        }
    }

    /// Distorted pixel of grid pixel (c, r) through view `g`, or None outside the image.
    #[inline]
    fn image_point(&self, g: &[f64; 9], c: f64, r: f64) -> Option<(f64, f64)> {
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
    fn view_point(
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
    fn view_point_z(&self, view: &View, c: f64, r: f64, depth: f32) -> Option<ViewPoint> {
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

    /// Stored (distorted) pixel → undistorted pixel, by fixed-point iteration.
    fn undistort(&self, u: f64, v: f64) -> (f64, f64) {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let r2 = x * x + y * y;
            let d = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
            x = xd / d;
            y = yd / d;
        }
        (self.cx + self.fx * x, self.cy + self.fy * y)
    }

    /// Undistorted pixel → stored (distorted) pixel, or None outside the image.
    #[inline]
    fn distort(&self, uu: f64, vv: f64) -> Option<(f64, f64)> {
        let (xn, yn) = ((uu - self.cx) / self.fx, (vv - self.cy) / self.fy);
        let r2 = xn * xn + yn * yn;
        let d = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        let (u, v) = (self.cx + self.fx * xn * d, self.cy + self.fy * yn * d);
        (u >= 0.0 && v >= 0.0 && u <= self.w - 1.0 && v <= self.h - 1.0).then_some((u, v))
    }

    /// The blending weight: highest at the image centre, zero on its border.
    #[inline]
    fn weight(&self, u: f64, v: f64) -> f64 {
        let dx = ((u - self.cx) / self.half_u).min(1.0);
        let dy = ((v - self.cy) / self.half_v).min(1.0);
        (1.0 - dx * dx) * (1.0 - dy * dy) + 1e-9
    }
}

/// Image pixels per sample of a [`DepthBuffer`].
const DEPTH_BUFFER_STEP: f64 = 1.0;

/// The nearest relief along a camera's rays: the height map's cells rasterised (two triangles each,
/// distance along the optical axis interpolated linearly on the image) at every `DEPTH_BUFFER_STEP`-th
/// undistorted pixel; the occlusion test of the ortho-rectification.
struct DepthBuffer {
    /// Undistorted pixel of sample (0, 0) (the undistorted image reaches beyond the stored one's frame).
    u0: f64,
    v0: f64,
    w: usize,
    h: usize,
    /// Distance along the optical axis, m; infinite where no cell projects.
    z: Vec<f32>,
}

impl DepthBuffer {
    fn build(cam: &Cam, placed: &crate::PlacedCamera, map: &HeightMap, unknown_relief_m: f64) -> Self {
        let s = DEPTH_BUFFER_STEP;
        let n = 16;
        let mut border = Vec::with_capacity(4 * (n + 1));
        for i in 0..=n {
            let t = i as f64 / n as f64;
            for (u, v) in [
                (t * (cam.w - 1.0), 0.0),
                (t * (cam.w - 1.0), cam.h - 1.0),
                (0.0, t * (cam.h - 1.0)),
                (cam.w - 1.0, t * (cam.h - 1.0)),
            ] {
                border.push(cam.undistort(u, v));
            }
        }
        let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(uu, vv) in &border {
            (u0, u1, v0, v1) = (u0.min(uu), u1.max(uu), v0.min(vv), v1.max(vv));
        }
        let (u0, v0) = (u0.floor() - s, v0.floor() - s);
        let w = ((u1 - u0) / s).ceil() as usize + 2;
        let h = ((v1 - v0) / s).ceil() as usize + 2;
        let mut z = vec![f32::INFINITY; w * h];
        let r_wc = Matrix3::from_row_slice(&placed.r_wc);
        let c = nalgebra::Vector3::from(placed.centre);
        let k = Matrix3::new(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0);
        let a = k * r_wc.transpose();
        // The cells any ray can meet: between the rays' points at the shallowest and deepest relief.
        let (lo, hi) = map.depth_range();
        let near = (lo - unknown_relief_m).max(c.z + 1e-3);
        let (mut n0, mut n1, mut e0, mut e1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(uu, vv) in &border {
            let ray = r_wc * nalgebra::Vector3::new((uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy, 1.0);
            if ray.z <= 1e-6 {
                continue;
            }
            for d in [near, hi] {
                let l = ((d - c.z) / ray.z).max(0.0);
                let (pn, pe) = (c.x + l * ray.x, c.y + l * ray.y);
                (n0, n1, e0, e1) = (n0.min(pn), n1.max(pn), e0.min(pe), e1.max(pe));
            }
        }
        let empty = |z| Self { u0, v0, w, h, z };
        let (north0, east0) = map.origin();
        let (cols, rows) = map.size();
        let cell = map.cell_m();
        if n0 > n1 || e0 > e1 {
            return empty(z);
        }
        let range = |a: f64, b: f64, o: f64, len: usize| {
            let i0 = ((a - o) / cell).floor() - 1.0;
            let i1 = ((b - o) / cell).ceil() + 1.0;
            (
                i0.clamp(0.0, (len - 1) as f64) as usize,
                i1.clamp(0.0, (len - 1) as f64) as usize,
            )
        };
        let (r0, r1) = range(n0, n1, north0, rows);
        let (c0, c1) = range(e0, e1, east0, cols);
        if r0 >= r1 || c0 >= c1 {
            return empty(z);
        }
        // The nodes on the image: (u / s, v / s, distance), NaN where unknown or behind the camera.
        let nc = c1 - c0 + 1;
        let (nodes, trusted) = (map.nodes(), map.trusted());
        let proj: Vec<[f64; 3]> = (r0..=r1)
            .flat_map(|r| (c0..=c1).map(move |cc| (r, cc)))
            .map(|(r, cc)| {
                let k = r * cols + cc;
                let d = nodes[k] as f64 - if trusted[k] { 0.0 } else { unknown_relief_m };
                let x = nalgebra::Vector3::new(north0 + r as f64 * cell, east0 + cc as f64 * cell, d) - c;
                let q = a * x;
                if d.is_nan() || q.z <= 1e-6 {
                    [f64::NAN; 3]
                } else {
                    [(q.x / q.z - u0) / s, (q.y / q.z - v0) / s, q.z]
                }
            })
            .collect();
        // Scan-line rasterisation (cost ∝ pixels covered: relief near the camera's own depth projects
        // into huge triangles); 1/z is affine on the image, so it is what is interpolated.
        let mut tri = |p: [f64; 3], q: [f64; 3], t: [f64; 3]| {
            if p.iter().chain(&q).chain(&t).any(|v| v.is_nan()) {
                return;
            }
            let y0 = p[1].min(q[1]).min(t[1]).ceil().max(0.0);
            let y1 = p[1].max(q[1]).max(t[1]).floor().min((h - 1) as f64);
            if y0 > y1 {
                return;
            }
            let det = (q[0] - p[0]) * (t[1] - p[1]) - (t[0] - p[0]) * (q[1] - p[1]);
            if det.abs() < 1e-12 {
                return;
            }
            let inv = [1.0 / p[2], 1.0 / q[2], 1.0 / t[2]];
            for y in y0 as usize..=y1 as usize {
                let yf = y as f64;
                let (mut xl, mut xr) = (f64::INFINITY, f64::NEG_INFINITY);
                for (a, b) in [(p, q), (q, t), (t, p)] {
                    if (a[1] <= yf && yf <= b[1]) || (b[1] <= yf && yf <= a[1]) {
                        let x = if a[1] == b[1] {
                            xl = xl.min(a[0].min(b[0]));
                            a[0].max(b[0])
                        } else {
                            a[0] + (yf - a[1]) / (b[1] - a[1]) * (b[0] - a[0])
                        };
                        xl = xl.min(x);
                        xr = xr.max(x);
                    }
                }
                let xa = (xl - 1e-9).ceil().max(0.0);
                let xb = (xr + 1e-9).floor().min((w - 1) as f64);
                if xa > xb {
                    continue;
                }
                for x in xa as usize..=xb as usize {
                    let (dx, dy) = (x as f64 - p[0], yf - p[1]);
                    let b1 = ((dx * (t[1] - p[1]) - (t[0] - p[0]) * dy) / det).clamp(0.0, 1.0);
                    let b2 = (((q[0] - p[0]) * dy - dx * (q[1] - p[1])) / det).clamp(0.0, 1.0 - b1);
                    let zz = (1.0 / ((1.0 - b1 - b2) * inv[0] + b1 * inv[1] + b2 * inv[2])) as f32;
                    let cell = &mut z[y * w + x];
                    if zz < *cell {
                        *cell = zz;
                    }
                }
            }
        };
        for r in 0..r1 - r0 {
            for cc in 0..nc - 1 {
                let k = r * nc + cc;
                let (p00, p01, p10, p11) = (proj[k], proj[k + 1], proj[k + nc], proj[k + nc + 1]);
                tri(p00, p01, p10);
                tri(p01, p11, p10);
            }
        }
        Self { u0, v0, w, h, z }
    }

    /// Whether the relief hides a point at undistorted pixel (uu, vv), `z` m along the optical axis:
    /// it lies behind the nearest relief of any of the four buffer samples around it by more than the
    /// rasterisation's own error (1 % of the distance + 3 mm). Conservative at a silhouette: the far
    /// side's pixels next to it count as hidden, so that no sample of the near side's edge is taken
    /// for them while another camera sees them.
    #[inline]
    fn hides(&self, uu: f64, vv: f64, z: f64) -> bool {
        let (gx, gy) = (
            (uu - self.u0) / DEPTH_BUFFER_STEP,
            (vv - self.v0) / DEPTH_BUFFER_STEP,
        );
        if !(gx >= 0.0 && gy >= 0.0) {
            return false;
        }
        let (x0, y0) = ((gx as usize).min(self.w - 1), (gy as usize).min(self.h - 1));
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let near = self.z[y0 * self.w + x0]
            .min(self.z[y0 * self.w + x1])
            .min(self.z[y1 * self.w + x0])
            .min(self.z[y1 * self.w + x1]) as f64;
        z > near * 1.01 + 0.003
    }
}

/// A compensated log image and its 2× box pyramid.
struct SourceImage {
    /// Levels kept; `levels[k]` is None when level k was dropped to save memory.
    levels: Vec<Option<Plane>>,
    /// Per kept level, the fraction of clipped sensor pixels (at or above [`SATURATED_DN`]) pooled like
    /// the intensities; None when the image has no clipped pixel.
    clipped: Option<Vec<Option<Plane>>>,
    /// The relief as its camera sees it, when the image is ortho-rectified.
    zbuf: Option<DepthBuffer>,
}

struct Plane {
    w: usize,
    h: usize,
    data: Vec<f32>,
}

impl Plane {
    fn half(&self) -> Plane {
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
    fn bilinear(&self, u: f64, v: f64) -> f32 {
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
    fn build(img: &image::GrayImage, flat: &FlatField, keep_from: usize, keep_to: usize) -> Self {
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
    fn clipped_at(&self, level: usize, u: f64, v: f64) -> bool {
        let Some(c) = &self.clipped else { return false };
        let p = c[level].as_ref().expect("level kept");
        let s = (1u32 << level) as f64;
        p.bilinear((u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5) > 0.0
    }

    #[inline]
    fn sample(&self, level: usize, u: f64, v: f64) -> f32 {
        let p = self.levels[level].as_ref().expect("level kept");
        let s = (1u32 << level) as f64;
        p.bilinear((u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5)
    }
}

/// The loaded source images, by placement index.
type Cache = ImageCache<SourceImage>;

/// The views of every usable placement on `grid`, or an error naming a degenerate placement.
fn views_for(
    grid: &MosaicGrid,
    placements: &[ImagePlacement],
    usable: &[bool],
    cam: &Cam,
    max_level: usize,
    relief: Option<&HeightMap>,
) -> Result<Vec<View>, BlendError> {
    let m = grid.matrix();
    let m_inv = m
        .try_inverse()
        .ok_or_else(|| BlendError::BadInput("the mosaic grid's pixel-to-world map is singular".into()))?;
    let mut views = Vec::new();
    let camera_model = |u: f64, v: f64| cam.undistort(u, v);
    for (index, p) in placements.iter().enumerate() {
        if !usable[index] {
            continue;
        }
        let h = p.image_to_world;
        let h_inv = h
            .try_inverse()
            .filter(|_| h.iter().all(|v| v.is_finite()))
            .ok_or_else(|| {
                BlendError::BadInput(format!(
                    "placement of {} has a singular or non-finite homography",
                    p.file.display()
                ))
            })?;
        let g = h_inv * m;
        let to_grid = m_inv * h;
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let n = 24;
        let mut border = Vec::with_capacity(4 * n);
        for i in 0..n {
            let t = i as f64 / n as f64;
            border.push((t * (cam.w - 1.0), 0.0));
            border.push((cam.w - 1.0, t * (cam.h - 1.0)));
            border.push(((1.0 - t) * (cam.w - 1.0), cam.h - 1.0));
            border.push((0.0, (1.0 - t) * (cam.h - 1.0)));
        }
        let mut ok = true;
        let ortho = match (relief, &p.camera) {
            (Some(map), Some(placed)) => Some(ortho_view(&m, &m_inv, cam, placed, map, &p.file)?),
            _ => None,
        };
        for &(u, v) in &border {
            let (uu, vv) = camera_model(u, v);
            let q = to_grid * nalgebra::Vector3::new(uu, vv, 1.0);
            if q.z <= 0.0 || !q.x.is_finite() || !q.y.is_finite() {
                ok = false;
                break;
            }
            let (gx, gy) = (q.x / q.z, q.y / q.z);
            x0 = x0.min(gx);
            y0 = y0.min(gy);
            x1 = x1.max(gx);
            y1 = y1.max(gy);
        }
        if !ok {
            return Err(BlendError::BadInput(format!(
                "placement of {} puts the image behind the camera",
                p.file.display()
            )));
        }
        if let Some((_, p_ortho)) = &ortho {
            // Every ray's ground track lies between its points at the map's shallowest and deepest depth.
            (x0, y0, x1, y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            for &(u, v) in &border {
                let (uu, vv) = camera_model(u, v);
                let track = p_ortho.ground_track(uu, vv).ok_or_else(|| {
                    BlendError::BadInput(format!(
                        "the camera of {} looks at or above the horizon",
                        p.file.display()
                    ))
                })?;
                for (gx, gy) in track {
                    x0 = x0.min(gx);
                    y0 = y0.min(gy);
                    x1 = x1.max(gx);
                    y1 = y1.max(gy);
                }
            }
        }
        let clip = |v: f64, hi: usize| v.clamp(0.0, hi as f64) as usize;
        let bbox = [
            clip(x0.floor() - 1.0, grid.width),
            clip(x1.ceil() + 2.0, grid.width),
            clip(y0.floor() - 1.0, grid.height),
            clip(y1.ceil() + 2.0, grid.height),
        ];
        if bbox[0] >= bbox[1] || bbox[2] >= bbox[3] {
            continue; // entirely off this grid
        }
        // Image pixels per grid pixel near the image centre → pyramid level.
        let c = to_grid * nalgebra::Vector3::new(cam.cx, cam.cy, 1.0);
        let (gc, gr) = (c.x / c.z, c.y / c.z);
        let at = |dc: f64, dr: f64| {
            let q = h_inv * m * nalgebra::Vector3::new(gc + dc, gr + dr, 1.0);
            (q.x / q.z, q.y / q.z)
        };
        let (p0, pu, pv) = (at(0.0, 0.0), at(1.0, 0.0), at(0.0, 1.0));
        let det = ((pu.0 - p0.0) * (pv.1 - p0.1) - (pu.1 - p0.1) * (pv.0 - p0.0)).abs();
        let footprint = det.sqrt();
        let level = if footprint >= 2.0 {
            (footprint.log2().floor() as usize).min(max_level)
        } else {
            0
        };
        let gm: [f64; 9] = std::array::from_fn(|i| g[(i / 3, i % 3)]);
        views.push(View {
            index,
            g: gm,
            ortho: ortho.map(|o| o.0),
            bbox,
            level,
        });
    }
    Ok(views)
}

/// An ortho-rectified view's rays, for its bounding box.
struct OrthoRays {
    /// Normalised pixel → ray in {W}, and the camera centre.
    r_wc: Matrix3<f64>,
    centre: nalgebra::Vector3<f64>,
    k_inv: [f64; 4],
    /// Depths to intersect, m.
    depths: [f64; 2],
    m_inv: Matrix3<f64>,
}

impl OrthoRays {
    /// Grid points where the ray of undistorted pixel (uu, vv) crosses the two depths; None when the ray
    /// does not point down.
    fn ground_track(&self, uu: f64, vv: f64) -> Option<[(f64, f64); 2]> {
        let [fx, fy, cx, cy] = self.k_inv;
        let ray = self.r_wc * nalgebra::Vector3::new((uu - cx) / fx, (vv - cy) / fy, 1.0);
        if ray.z.is_nan() || ray.z <= 1e-3 * ray.norm() {
            return None;
        }
        Some(self.depths.map(|d| {
            // `ortho_view` checked that the depths are below the camera.
            let lambda = (d - self.centre.z) / ray.z;
            let q = self.m_inv
                * nalgebra::Vector3::new(
                    self.centre.x + lambda * ray.x,
                    self.centre.y + lambda * ray.y,
                    1.0,
                );
            (q.x / q.z, q.y / q.z)
        }))
    }
}

/// The 3×4 matrix (grid column, row, depth, 1) → homogeneous undistorted pixel of a placed camera on the
/// grid whose pixel → {W} map is `m`, and its rays.
fn ortho_view(
    m: &Matrix3<f64>,
    m_inv: &Matrix3<f64>,
    cam: &Cam,
    placed: &crate::PlacedCamera,
    relief: &HeightMap,
    file: &Path,
) -> Result<([f64; 12], OrthoRays), BlendError> {
    let r_wc = Matrix3::from_row_slice(&placed.r_wc);
    let c = nalgebra::Vector3::from(placed.centre);
    if !(r_wc.iter().all(|v| v.is_finite()) && c.iter().all(|v| v.is_finite())) {
        return Err(BlendError::BadInput(format!(
            "placement of {} has a non-finite camera",
            file.display()
        )));
    }
    let k = Matrix3::new(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0);
    let a = k * r_wc.transpose();
    let t = -(a * c);
    let mut p = [0.0; 12];
    for i in 0..3 {
        p[4 * i] = a[(i, 0)] * m[(0, 0)] + a[(i, 1)] * m[(1, 0)];
        p[4 * i + 1] = a[(i, 0)] * m[(0, 1)] + a[(i, 1)] * m[(1, 1)];
        p[4 * i + 2] = a[(i, 2)];
        p[4 * i + 3] = a[(i, 0)] * m[(0, 2)] + a[(i, 1)] * m[(1, 2)] + t[i];
    }
    let (lo, hi) = relief.depth_range();
    // A camera below the shallowest relief sees the bottom from its nadir outwards.
    let near = lo.max(c.z + 1e-3 * (hi - c.z).abs().max(1e-3));
    if hi <= near {
        return Err(BlendError::BadInput(format!(
            "the camera of {} is below the whole height map (camera depth {:.3} m, deepest bottom {hi:.3} m)",
            file.display(),
            c.z
        )));
    }
    let rays = OrthoRays {
        r_wc,
        centre: c,
        k_inv: [cam.fx, cam.fy, cam.cx, cam.cy],
        depths: [near, hi],
        m_inv: *m_inv,
    };
    Ok((p, rays))
}

/// One rectangle of a grid, composited and ready to solve.
struct Region {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
    label: Vec<u32>,
    value: Vec<f32>,
    /// Bottom depth per pixel when an ortho view takes part (NaN: unknown), else empty.
    depth: Vec<f32>,
}

impl Region {
    /// The bottom depth at region pixel (x, y) (NaN without one).
    #[inline]
    fn depth(&self, x: usize, y: usize) -> f32 {
        self.depth.get(y * self.w + x).copied().unwrap_or(f32::NAN)
    }
}

/// Composites a rectangle: per pixel the highest-weight view and its sample. `relief` is the height map
/// and the grid the views are on, needed when any view is ortho-rectified.
fn composite(
    views: &[View],
    cands: &[usize],
    cache: &Cache,
    cam: &Cam,
    rect: [usize; 4],
    relief: Option<(&HeightMap, &MosaicGrid)>,
) -> Region {
    let [x0, x1, y0, y1] = rect;
    let (w, h) = (x1 - x0, y1 - y0);
    let mut label = vec![NO_LABEL; w * h];
    let mut value = vec![f32::NAN; w * h];
    let relief = relief.filter(|_| cands.iter().any(|&k| views[k].ortho.is_some()));
    let mut depth = Vec::new();
    if let Some((map, grid)) = relief {
        depth = vec![f32::NAN; w * h];
        depth.par_chunks_mut(w).enumerate().for_each(|(ry, drow)| {
            for (rx, d) in drow.iter_mut().enumerate() {
                let (n, e) = grid.world((x0 + rx) as f64, (y0 + ry) as f64);
                // Where the map is a guess, no ortho-rectified view draws (a NaN depth places none).
                if map.supports(n, e) {
                    *d = map.depth_at(n, e) as f32;
                }
            }
        });
    }
    label
        .par_chunks_mut(w)
        .zip(value.par_chunks_mut(w))
        .enumerate()
        .for_each(|(ry, (lrow, vrow))| {
            let y = y0 + ry;
            let row_cands: Vec<(usize, &View, &SourceImage)> = cands
                .iter()
                .copied()
                .filter(|&k| views[k].bbox[2] <= y && y < views[k].bbox[3])
                .map(|k| (k, &views[k], &cache[&views[k].index]))
                .collect();
            let drow = depth.get(ry * w..(ry + 1) * w);
            for rx in 0..w {
                let x = x0 + rx;
                let d = drow.map_or(f32::NAN, |r| r[rx]);
                let (mut best, mut best_w, mut best_uv) = (usize::MAX, 0.0, (0.0, 0.0));
                // The best view that the relief hides the pixel from, taken only if no view sees it.
                let (mut hidden, mut hidden_w, mut hidden_uv) = (usize::MAX, 0.0, (0.0, 0.0));
                for &(k, v, src) in &row_cands {
                    if x < v.bbox[0] || x >= v.bbox[1] {
                        continue;
                    }
                    let Some((u, vv, z)) = cam.view_point_z(v, x as f64, y as f64, d) else {
                        continue;
                    };
                    let mut wt = cam.weight(u, vv);
                    // Clipping only lowers the weight: a view that cannot beat either leader is done
                    // with before its occlusion and clipping tests (the same choice, far fewer lookups).
                    if wt <= best_w && wt <= hidden_w {
                        continue;
                    }
                    // A clipped sample says nothing of the scene: any unclipped view wins over it.
                    if src.clipped_at(v.level, u, vv) {
                        wt *= 1e-12;
                    }
                    let seen =
                        z.is_none_or(|(uu, vu, zz)| src.zbuf.as_ref().is_none_or(|b| !b.hides(uu, vu, zz)));
                    if !seen {
                        if wt > hidden_w {
                            (hidden, hidden_w, hidden_uv) = (k, wt, (u, vv));
                        }
                    } else if wt > best_w {
                        (best, best_w, best_uv) = (k, wt, (u, vv));
                    }
                }
                if best == usize::MAX {
                    (best, best_uv) = (hidden, hidden_uv);
                }
                if best != usize::MAX {
                    let v = &views[best];
                    lrow[rx] = best as u32;
                    vrow[rx] = cache[&v.index].sample(v.level, best_uv.0, best_uv.1);
                }
            }
        });
    Region {
        x0,
        y0,
        w,
        h,
        label,
        value,
        depth,
    }
}

/// Sample of view `k` at grid pixel (x, y), whose bottom depth is `depth`, if it covers it.
#[inline]
fn sample_view(
    views: &[View],
    cache: &Cache,
    cam: &Cam,
    k: usize,
    x: usize,
    y: usize,
    depth: f32,
) -> Option<f32> {
    let v = &views[k];
    let src = &cache[&v.index];
    cam.view_point(v, src.zbuf.as_ref(), x as f64, y as f64, depth)
        .filter(|p| p.2)
        .map(|(u, vv, _)| src.sample(v.level, u, vv))
}

/// The right-hand side `Σ_q g_{p→q} + s·composite_p` of a region.
fn gradient_rhs(
    r: &Region,
    views: &[View],
    cache: &Cache,
    cam: &Cam,
    mode: SeamGradients,
    s: f32,
    anchor: &[f32],
) -> Vec<f32> {
    let (w, h) = (r.w, r.h);
    let mut b = vec![0.0f32; w * h];
    let edge = |p: usize, q: usize, px: usize, py: usize, qx: usize, qy: usize| -> f32 {
        let (la, lb) = (r.label[p], r.label[q]);
        if la == lb {
            return r.value[p] - r.value[q];
        }
        if mode == SeamGradients::Zero {
            return 0.0;
        }
        let (gx, gy, hx, hy) = (r.x0 + px, r.y0 + py, r.x0 + qx, r.y0 + qy);
        let a_q = sample_view(views, cache, cam, la as usize, hx, hy, r.depth(qx, qy));
        let b_p = sample_view(views, cache, cam, lb as usize, gx, gy, r.depth(px, py));
        let mut acc = 0.0;
        let mut n = 0;
        if let Some(aq) = a_q {
            acc += r.value[p] - aq;
            n += 1;
        }
        if let Some(bp) = b_p {
            acc += bp - r.value[q];
            n += 1;
        }
        if n > 0 {
            acc / n as f32
        } else if views[la as usize].ortho.is_some() || views[lb as usize].ortho.is_some() {
            // Across an occlusion's edge neither camera sees the other's side: the step between them is
            // the scene's own (a rock's rim against the floor behind it), kept as it is.
            r.value[p] - r.value[q]
        } else {
            0.0
        }
    };
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if r.label[p] == NO_LABEL {
                continue;
            }
            b[p] += s * anchor[p];
            if x + 1 < w && r.label[p + 1] != NO_LABEL {
                let g = edge(p, p + 1, x, y, x + 1, y);
                b[p] += g;
                b[p + 1] -= g;
            }
            if y + 1 < h && r.label[p + w] != NO_LABEL {
                let g = edge(p, p + w, x, y, x, y + 1);
                b[p] += g;
                b[p + w] -= g;
            }
        }
    }
    b
}

/// The coarse solution's correction (blended − composite), upsampled to fine pixels.
struct CoarseCorrection {
    factor: usize,
    w: usize,
    h: usize,
    /// NaN where the coarse grid has no coverage.
    corr: Vec<f32>,
}

impl CoarseCorrection {
    fn at(&self, x: usize, y: usize) -> f32 {
        let f = self.factor as f64;
        let o = (f - 1.0) / 2.0;
        let cx = ((x as f64 - o) / f).clamp(0.0, (self.w - 1) as f64);
        let cy = ((y as f64 - o) / f).clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (cx.floor() as usize, cy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = (cx - x0 as f64, cy - y0 as f64);
        let mut acc = 0.0f64;
        let mut wsum = 0.0f64;
        for (xx, yy, wt) in [
            (x0, y0, (1.0 - fx) * (1.0 - fy)),
            (x1, y0, fx * (1.0 - fy)),
            (x0, y1, (1.0 - fx) * fy),
            (x1, y1, fx * fy),
        ] {
            let v = self.corr[yy * self.w + xx];
            if v.is_finite() && wt > 0.0 {
                acc += wt * v as f64;
                wsum += wt;
            }
        }
        if wsum > 0.0 {
            return (acc / wsum) as f32;
        }
        // No covered coarse neighbour (coverage thinner than a coarse cell): the nearest covered in a
        // small window, else no correction.
        let r = 2isize;
        let (mut best, mut bd) = (0.0f32, f64::MAX);
        for dy in -r..=r {
            for dx in -r..=r {
                let (xx, yy) = (x0 as isize + dx, y0 as isize + dy);
                if xx < 0 || yy < 0 || xx as usize >= self.w || yy as usize >= self.h {
                    continue;
                }
                let v = self.corr[yy as usize * self.w + xx as usize];
                let d = ((xx as f64 - cx).powi(2) + (yy as f64 - cy).powi(2)).sqrt();
                if v.is_finite() && d < bd {
                    (best, bd) = (v, d);
                }
            }
        }
        best
    }
}

/// Maps blended log intensities to 8 bits.
#[derive(Debug, Clone, Copy)]
struct ToneMap {
    lo: f64,
    hi: f64,
}

impl ToneMap {
    #[inline]
    fn apply(&self, log: f32) -> u8 {
        let lin = (log as f64).exp() - 1.0;
        let t = (lin - self.lo) / (self.hi - self.lo) * 255.0;
        t.round().clamp(0.0, 255.0) as u8
    }
}

/// Blends the placed images onto `inputs.grid`, streaming the result to `sink` band by band, top to
/// bottom. Images that cannot be read are left out and listed in the returned stats.
pub fn blend(
    inputs: BlendInputs<'_>,
    sink: &mut dyn FnMut(&BlendedRows<'_>) -> Result<(), BlendError>,
    progress: Progress<'_>,
) -> Result<BlendStats, BlendError> {
    let BlendInputs {
        placements,
        camera,
        source,
        grid,
        config,
        flat_field,
        relief,
    } = inputs;
    if placements.is_empty() {
        return Err(BlendError::BadInput("no images to blend".into()));
    }
    if grid.width == 0 || grid.height == 0 {
        return Err(BlendError::BadInput(format!(
            "empty mosaic grid {}×{}",
            grid.width, grid.height
        )));
    }
    if config.tile_px < 16 || config.coarse_max_px < 16 {
        return Err(BlendError::BadInput(format!(
            "tile_px ({}) and coarse_max_px ({}) must be at least 16",
            config.tile_px, config.coarse_max_px
        )));
    }
    let cam = Cam::new(camera);
    let (cw, ch) = (camera.width, camera.height);
    let skipped: Mutex<Vec<(usize, String)>> = Mutex::new(Vec::new());
    let load = |i: usize| -> Option<image::GrayImage> {
        let file = &placements[i].file;
        match source.load(i, file) {
            Ok(img) if (img.width(), img.height()) == (cw, ch) => Some(img),
            Ok(img) => {
                let why = format!(
                    "is {}×{}, the camera model says {cw}×{ch}",
                    img.width(),
                    img.height()
                );
                skipped.lock().expect("lock").push((i, why));
                None
            }
            Err(e) => {
                skipped.lock().expect("lock").push((i, e.to_string()));
                None
            }
        }
    };

    // The occlusion test's view of the relief, for the images that are ortho-rectified.
    let zbuf_for = |i: usize| -> Option<DepthBuffer> {
        let (map, placed) = (relief?, placements[i].camera.as_ref()?);
        Some(DepthBuffer::build(&cam, placed, map, config.unknown_relief_m))
    };

    // Pass 1: the flat field (and which images can be read at all).
    let n = placements.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let flat = match flat_field {
        Some(f) => f,
        None if config.compensate_lighting => {
            let est = FlatFieldEstimator::new(config.flat_field.clone())
                .map_err(|e| BlendError::BadInput(e.to_string()))?;
            let means: Vec<Option<Vec<f32>>> = (0..n)
                .into_par_iter()
                .map(|i| {
                    let r = load(i).map(|img| est.cell_means(img.as_raw(), cw as usize, ch as usize));
                    progress(
                        "lighting",
                        done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                        n,
                    );
                    r
                })
                .collect();
            let mut est = est;
            for m in means.into_iter().flatten() {
                est.add_cells(m, cw as usize, ch as usize)
                    .map_err(|e| BlendError::BadInput(e.to_string()))?;
            }
            est.finish()
        }
        None => FlatField::identity(cw as usize, ch as usize),
    };
    let mut usable = vec![true; n];
    for (i, _) in skipped.lock().expect("lock").iter() {
        usable[*i] = false;
    }

    // Pass 2: the coarse global solve.
    let mut factor = 1usize;
    while grid.width.div_ceil(factor) * grid.height.div_ceil(factor) > config.coarse_max_px {
        factor *= 2;
    }
    let coarse_grid = if factor == 1 {
        grid.clone()
    } else {
        grid.coarsened(factor)
    };
    let max_level = ((cw.min(ch).max(1) as f64).log2().floor() as usize).saturating_sub(2);
    let coarse_views = views_for(&coarse_grid, placements, &usable, &cam, max_level, relief)?;
    done.store(0, std::sync::atomic::Ordering::Relaxed);
    let loaded: Vec<Option<(usize, Arc<SourceImage>)>> = coarse_views
        .par_iter()
        .map(|v| {
            let r = load(v.index).map(|img| {
                let mut s = SourceImage::build(&img, &flat, v.level, v.level);
                s.zbuf = zbuf_for(v.index);
                (v.index, Arc::new(s))
            });
            progress(
                "coarse: loading",
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                coarse_views.len(),
            );
            r
        })
        .collect();
    let coarse_cache: Cache = loaded.into_iter().flatten().collect();
    let coarse_views: Vec<View> = coarse_views
        .into_iter()
        .filter(|v| coarse_cache.contains_key(&v.index))
        .collect();
    let all: Vec<usize> = (0..coarse_views.len()).collect();
    if coarse_views.is_empty() {
        return Err(BlendError::BadInput(
            "no readable image covers the mosaic grid".into(),
        ));
    }
    let solver = PoissonSolver::new(config.poisson.clone());
    let rect = [0, coarse_grid.width, 0, coarse_grid.height];
    progress("coarse: solving", 0, 1);
    let region = composite(
        &coarse_views,
        &all,
        &coarse_cache,
        &cam,
        rect,
        relief.map(|m| (m, &coarse_grid)),
    );
    let (mut solution, stats0) =
        solve_region(&region, &coarse_views, &coarse_cache, &cam, config, &solver, None)?;
    if let Some(scale_m) = config.level_scale_m {
        let m = &coarse_grid.pixel_to_world;
        let pixel_m = (m[0][0] * m[1][1] - m[0][1] * m[1][0]).abs().sqrt();
        if !(scale_m.is_finite() && scale_m > 0.0) {
            return Err(BlendError::BadInput(format!(
                "blend.level_scale_m must be a positive number of metres, got {scale_m}"
            )));
        }
        level(
            &mut solution,
            coarse_grid.width,
            coarse_grid.height,
            scale_m / pixel_m,
        );
    }
    progress("coarse: solving", 1, 1);
    let mut max_cycles = stats0.cycles;
    let mut worst = stats0.final_residual();
    let tone = tone_map(&solution, config.stretch_percentiles);
    let mut images_in_coarse: std::collections::HashSet<u32> =
        region.label.iter().copied().filter(|&l| l != NO_LABEL).collect();
    let covered_coarse = region.label.iter().filter(|&&l| l != NO_LABEL).count();
    if covered_coarse == 0 {
        return Err(BlendError::BadInput("no image covers the mosaic grid".into()));
    }

    let mut covered_px = 0usize;
    let mut tiles = 0usize;
    let mut emit =
        |y0: usize, rows: usize, log: &[f32], comp: &[f32], labels: &[u32]| -> Result<usize, BlendError> {
            // One exp() per pixel: on the band's rows in parallel (the tiles wait for the sink).
            let gray: Vec<u8> = log
                .par_iter()
                .with_min_len(4096)
                .map(|&v| if v.is_finite() { tone.apply(v) } else { 0 })
                .collect();
            let alpha: Vec<u8> = log.iter().map(|&v| if v.is_finite() { 255 } else { 0 }).collect();
            let covered = alpha.iter().filter(|&&a| a > 0).count();
            sink(&BlendedRows {
                y0,
                rows,
                width: grid.width,
                log,
                composite: comp,
                labels,
                gray: &gray,
                alpha: &alpha,
            })?;
            Ok(covered)
        };

    let images_used;
    if factor == 1 {
        // The coarse solve was the full-resolution one: stream it out in bands.
        let band = config.tile_px;
        let labels: Vec<u32> = region
            .label
            .iter()
            .map(|&l| {
                if l == NO_LABEL {
                    NO_LABEL
                } else {
                    coarse_views[l as usize].index as u32
                }
            })
            .collect();
        for y0 in (0..grid.height).step_by(band) {
            let rows = band.min(grid.height - y0);
            let span = y0 * grid.width..(y0 + rows) * grid.width;
            covered_px += emit(
                y0,
                rows,
                &solution[span.clone()],
                &region.value[span.clone()],
                &labels[span],
            )?;
            progress("blending", y0 + rows, grid.height);
        }
        images_used = images_in_coarse.len();
    } else {
        let corr = CoarseCorrection {
            factor,
            w: coarse_grid.width,
            h: coarse_grid.height,
            corr: solution.iter().zip(&region.value).map(|(s, v)| s - v).collect(),
        };
        drop(coarse_cache);
        images_in_coarse.clear();
        let fine_views = views_for(grid, placements, &usable, &cam, 0, relief)?;
        let mut cache = Cache::default();
        let (t, m) = (config.tile_px, config.margin_px);
        // Which placements a fine pixel came from (a flag per placement: a set insert per pixel was a
        // second of the blend's serial assembly).
        let mut used = vec![false; placements.len()];
        for by in (0..grid.height).step_by(t) {
            let bh = t.min(grid.height - by);
            let (ry0, ry1) = (by.saturating_sub(m), (by + bh + m).min(grid.height));
            let band_views: Vec<usize> = (0..fine_views.len())
                .filter(|&k| fine_views[k].bbox[2] < ry1 && fine_views[k].bbox[3] > ry0)
                .collect();
            let needed: std::collections::HashSet<usize> =
                band_views.iter().map(|&k| fine_views[k].index).collect();
            cache.retain(|i| needed.contains(i));
            let missing: Vec<usize> = needed
                .iter()
                .copied()
                .filter(|i| !cache.contains_key(i))
                .collect();
            let fresh: Vec<Option<(usize, Arc<SourceImage>)>> = missing
                .par_iter()
                .map(|&i| {
                    load(i).map(|img| {
                        let mut s = SourceImage::build(&img, &flat, 0, 0);
                        s.zbuf = zbuf_for(i);
                        (i, Arc::new(s))
                    })
                })
                .collect();
            cache.extend(fresh.into_iter().flatten());
            let band_views: Vec<usize> = band_views
                .into_iter()
                .filter(|&k| cache.contains_key(&fine_views[k].index))
                .collect();
            let xs: Vec<usize> = (0..grid.width).step_by(t).collect();
            let results: Vec<Result<TileOut, BlendError>> = xs
                .par_iter()
                .map(|&bx| {
                    let bw = t.min(grid.width - bx);
                    let rect = [bx.saturating_sub(m), (bx + bw + m).min(grid.width), ry0, ry1];
                    let cands: Vec<usize> = band_views
                        .iter()
                        .copied()
                        .filter(|&k| fine_views[k].bbox[0] < rect[1] && fine_views[k].bbox[1] > rect[0])
                        .collect();
                    let region =
                        composite(&fine_views, &cands, &cache, &cam, rect, relief.map(|m| (m, grid)));
                    let (sol, st) = solve_region(
                        &region,
                        &fine_views,
                        &cache,
                        &cam,
                        config,
                        &solver,
                        Some((&corr, [0, grid.width, 0, grid.height])),
                    )?;
                    Ok(TileOut {
                        bx,
                        bw,
                        region,
                        sol,
                        cycles: st.cycles,
                        residual: st.final_residual(),
                    })
                })
                .collect();
            let mut log = vec![f32::NAN; bh * grid.width];
            let mut comp = vec![f32::NAN; bh * grid.width];
            let mut labels = vec![NO_LABEL; bh * grid.width];
            for r in results {
                let tile = r?;
                tiles += 1;
                max_cycles = max_cycles.max(tile.cycles);
                worst = worst.max(tile.residual);
                let reg = &tile.region;
                for yy in 0..bh {
                    let ry = by + yy - reg.y0;
                    for xx in 0..tile.bw {
                        let rx = tile.bx + xx - reg.x0;
                        let src = ry * reg.w + rx;
                        let dst = yy * grid.width + tile.bx + xx;
                        log[dst] = tile.sol[src];
                        comp[dst] = reg.value[src];
                        let l = reg.label[src];
                        labels[dst] = if l == NO_LABEL {
                            NO_LABEL
                        } else {
                            fine_views[l as usize].index as u32
                        };
                        if l != NO_LABEL {
                            used[labels[dst] as usize] = true;
                        }
                    }
                }
            }
            covered_px += emit(by, bh, &log, &comp, &labels)?;
            progress("blending", by + bh, grid.height);
        }
        images_used = used.iter().filter(|&&u| u).count();
    }
    let mut images_skipped: Vec<(PathBuf, String)> = skipped
        .into_inner()
        .expect("lock")
        .into_iter()
        .map(|(i, why)| (placements[i].file.clone(), why))
        .collect();
    images_skipped.sort();
    images_skipped.dedup();
    Ok(BlendStats {
        width: grid.width,
        height: grid.height,
        coarse_factor: factor,
        tiles,
        covered_px,
        max_solver_cycles: max_cycles,
        worst_residual: worst,
        tone_range: (tone.lo, tone.hi),
        images_used,
        images_skipped,
        flat_field_images: flat.images,
    })
}

struct TileOut {
    bx: usize,
    bw: usize,
    region: Region,
    sol: Vec<f32>,
    cycles: usize,
    residual: f64,
}

/// Solves one region; with `coarse`, the region's outer ring (where it is not the grid's border) is held
/// at composite + upsampled coarse correction, and that is also the initial guess.
fn solve_region(
    r: &Region,
    views: &[View],
    cache: &Cache,
    cam: &Cam,
    config: &BlendConfig,
    solver: &PoissonSolver,
    coarse: Option<(&CoarseCorrection, [usize; 4])>,
) -> Result<(Vec<f32>, crate::poisson::SolveStats), BlendError> {
    let mut s = config.screening;
    let (w, h) = (r.w, r.h);
    let mut kind: Vec<CellKind> = r
        .label
        .iter()
        .map(|&l| {
            if l == NO_LABEL {
                CellKind::Outside
            } else {
                CellKind::Free
            }
        })
        .collect();
    let mut x: Vec<f32> = r
        .value
        .iter()
        .map(|&v| if v.is_finite() { v } else { 0.0 })
        .collect();
    if let Some((corr, [gx0, gx1, gy0, gy1])) = coarse {
        for y in 0..h {
            for xx in 0..w {
                let p = y * w + xx;
                if kind[p] == CellKind::Outside {
                    continue;
                }
                let (gx, gy) = (r.x0 + xx, r.y0 + y);
                x[p] += corr.at(gx, gy);
                let ring = (xx == 0 && gx > gx0)
                    || (xx + 1 == w && gx + 1 < gx1)
                    || (y == 0 && gy > gy0)
                    || (y + 1 == h && gy + 1 < gy1);
                if ring {
                    kind[p] = CellKind::Fixed;
                }
            }
        }
        if config.level_scale_m.is_some() {
            // The coarse solution was levelled: hold the tile's low frequencies to it everywhere, not
            // only on the ring (a harmonic interpolation from the ring would lose the levelling inside).
            let l = config.margin_px.max(2 * corr.factor).max(8) as f32;
            s = s.max(1.0 / (l * l));
        }
    }
    let b = gradient_rhs(r, views, cache, cam, config.seam_gradients, s, &x);
    let stats = solver.solve(w, h, &kind, &b, s, &mut x)?;
    for (v, k) in x.iter_mut().zip(&kind) {
        if *k == CellKind::Outside {
            *v = f32::NAN;
        }
    }
    Ok((x, stats))
}

/// Illumination levelling: `v − G_σ * v + median(v)` over the finite values, the Gaussian normalised
/// by the coverage it sees (so the border of the coverage is not pulled towards the nodata).
fn level(v: &mut [f32], w: usize, h: usize, sigma_px: f64) {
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
fn gauss3(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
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

fn tone_map(log: &[f32], pct: Option<(f64, f64)>) -> ToneMap {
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

/// Mean intensity step across seams: for every pair of 4-neighbours with different labels, the jump
/// `|v_p − v_q|` minus what the local gradient on both sides predicts (so smooth texture that crosses a
/// seam scores near zero and an exposure step scores its height). Values are any per-pixel quantity
/// (e.g. blended or composite log intensity); NaN pixels are skipped.
pub fn seam_step(values: &[f32], labels: &[u32], width: usize, height: usize) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    let ok = |i: usize| labels[i] != NO_LABEL && values[i].is_finite();
    for y in 0..height {
        for x in 0..width {
            let p = y * width + x;
            for (dx, dy) in [(1usize, 0usize), (0, 1)] {
                let (qx, qy) = (x + dx, y + dy);
                if qx + dx >= width || qy + dy >= height || x < dx || y < dy {
                    continue;
                }
                let q = qy * width + qx;
                let (pp, qq) = ((y - dy) * width + (x - dx), (qy + dy) * width + qx + dx);
                if !(ok(p) && ok(q) && ok(pp) && ok(qq)) || labels[p] == labels[q] {
                    continue;
                }
                let jump = (values[q] - values[p]) as f64;
                let predicted = 0.5 * ((values[p] - values[pp]) as f64 + (values[qq] - values[q]) as f64);
                sum += (jump - predicted).abs();
                n += 1;
            }
        }
    }
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// The whole blended mosaic in memory (for tests, previews and small mosaics).
#[derive(Debug, Clone)]
pub struct BlendedMosaic {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Blended `ln(I + 1)`, NaN outside.
    pub log: Vec<f32>,
    /// Plain composite `ln(I + 1)`, NaN outside.
    pub composite: Vec<f32>,
    /// Placement index per pixel, [`NO_LABEL`] outside.
    pub labels: Vec<u32>,
    /// 8-bit output.
    pub gray: Vec<u8>,
    /// 8-bit coverage.
    pub alpha: Vec<u8>,
    /// What the blend did.
    pub stats: BlendStats,
}

/// [`blend`] into memory.
pub fn blend_to_memory(inputs: BlendInputs<'_>, progress: Progress<'_>) -> Result<BlendedMosaic, BlendError> {
    let (w, h) = (inputs.grid.width, inputs.grid.height);
    let mut out = BlendedMosaic {
        width: w,
        height: h,
        log: vec![f32::NAN; w * h],
        composite: vec![f32::NAN; w * h],
        labels: vec![NO_LABEL; w * h],
        gray: vec![0; w * h],
        alpha: vec![0; w * h],
        stats: BlendStats {
            width: w,
            height: h,
            coarse_factor: 1,
            tiles: 0,
            covered_px: 0,
            max_solver_cycles: 0,
            worst_residual: 0.0,
            tone_range: (0.0, 0.0),
            images_used: 0,
            images_skipped: Vec::new(),
            flat_field_images: 0,
        },
    };
    let stats = {
        let mut sink = |rows: &BlendedRows<'_>| -> Result<(), BlendError> {
            let span = rows.y0 * w..(rows.y0 + rows.rows) * w;
            out.log[span.clone()].copy_from_slice(rows.log);
            out.composite[span.clone()].copy_from_slice(rows.composite);
            out.labels[span.clone()].copy_from_slice(rows.labels);
            out.gray[span.clone()].copy_from_slice(rows.gray);
            out.alpha[span].copy_from_slice(rows.alpha);
            Ok(())
        };
        blend(inputs, &mut sink, progress)?
    };
    out.stats = stats;
    Ok(out)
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

#[cfg(test)]
mod occlusion_tests {
    use super::*;
    use crate::surface::Lattice;

    /// Level ground at 10 m with a 12 cm hole at (0, 0.12) that nothing measured and that is not
    /// trusted ([`HeightMap::supports`]), as the sweep leaves a rock's blank top.
    fn ground_with_blank_hole() -> HeightMap {
        let (cols, rows, cell) = (61, 61, 0.02);
        let (north0, east0) = (-0.6, -0.6);
        let at = |k: usize| {
            (
                north0 + (k / cols) as f64 * cell,
                east0 + (k % cols) as f64 * cell,
            )
        };
        let inside = |k: usize| {
            let (n, e) = at(k);
            n.hypot(e - 0.12) < 0.06
        };
        let cells: Vec<f64> = (0..cols * rows)
            .map(|k| if inside(k) { f64::NAN } else { 10.0 })
            .collect();
        let distrust: Vec<bool> = (0..cols * rows).map(inside).collect();
        let lattice = Lattice {
            north0,
            east0,
            cell,
            cols,
            rows,
        };
        let (map, _, _) = HeightMap::from_cells(lattice, &cells, 0.025, 0.0, &distrust).unwrap();
        assert!(!map.supports(0.0, 0.12) && map.supports(0.0, 0.0));
        map
    }

    /// Whether the relief hides ground point (north, east, 10) from a camera 0.5 m above (0, `east`).
    fn hidden_from(map: &HeightMap, camera_east: f64, unknown_relief_m: f64) -> bool {
        let model = CameraModel {
            width: 320,
            height: 240,
            fx: 200.0,
            fy: 200.0,
            cx: 159.5,
            cy: 119.5,
            k1: 0.0,
            k2: 0.0,
            offset_m: [0.0; 3],
        };
        let cam = Cam::new(&model);
        // Looking down, image u along east.
        let placed = crate::PlacedCamera {
            centre: [0.0, camera_east, 9.5],
            r_wc: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        };
        let zbuf = DepthBuffer::build(&cam, &placed, map, unknown_relief_m);
        // The ground point (0, 0, 10) in the camera: x = east offset, y = −north offset, z = 0.5 m.
        let (x, y, z) = (-camera_east, 0.0, 0.5);
        let (uu, vv) = (cam.cx + cam.fx * x / z, cam.cy + cam.fy * y / z);
        assert!(uu >= 0.0 && uu < cam.w);
        zbuf.hides(uu, vv, z)
    }

    #[test]
    fn unknown_bottom_hides_what_lies_behind_it() {
        let map = ground_with_blank_hole();
        // Seen from beyond the hole, its line of sight passes 0.17–0.31 m over the hole's unknown
        // bottom: hidden when that may be a 0.3 m rock, not when the membrane's guess is believed …
        assert!(hidden_from(&map, 0.25, 0.3));
        assert!(!hidden_from(&map, 0.25, 0.0));
        // … and seen from the other side, where the hole is not in the way, never.
        assert!(!hidden_from(&map, -0.25, 0.3));
    }
}
