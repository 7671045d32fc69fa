//! Each image as seen from one grid: its homography or ortho-rectifying projection, bounding box and
//! pyramid level.

use super::*;
use crate::ImagePlacement;
use crate::surface::HeightMap;
use nalgebra::Matrix3;
use std::path::Path;

/// One image as seen from one grid.
#[derive(Debug, Clone)]
pub(super) struct View {
    pub(super) index: usize,
    /// Grid pixel indices → homogeneous undistorted image pixel.
    pub(super) g: [f64; 9],
    /// Ortho-rectified view: (grid column, row, bottom depth, 1) → homogeneous undistorted image pixel
    /// (row-major 3×4), used instead of `g`.
    pub(super) ortho: Option<[f64; 12]>,
    /// Bounding box in grid pixels, [x0, x1) × [y0, y1).
    pub(super) bbox: [usize; 4],
    /// Pyramid level to sample.
    pub(super) level: usize,
}

/// The views of every usable placement on `grid`, or an error naming a degenerate placement.
pub(super) fn views_for(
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
pub(super) struct OrthoRays {
    /// Normalised pixel → ray in {W}, and the camera centre.
    pub(super) r_wc: Matrix3<f64>,
    pub(super) centre: nalgebra::Vector3<f64>,
    pub(super) k_inv: [f64; 4],
    /// Depths to intersect, m.
    pub(super) depths: [f64; 2],
    pub(super) m_inv: Matrix3<f64>,
}

impl OrthoRays {
    /// Grid points where the ray of undistorted pixel (uu, vv) crosses the two depths; None when the ray
    /// does not point down.
    pub(super) fn ground_track(&self, uu: f64, vv: f64) -> Option<[(f64, f64); 2]> {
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
pub(super) fn ortho_view(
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
