//! Occlusion for the ortho-rectification: the height map rasterised into each camera's frame as a
//! depth buffer, so a mosaic pixel behind nearer relief is hidden from that camera.

use super::*;
use crate::surface::HeightMap;
use nalgebra::Matrix3;

/// Image pixels per sample of a [`DepthBuffer`].
pub(super) const DEPTH_BUFFER_STEP: f64 = 1.0;

/// The nearest relief along a camera's rays: the height map's cells rasterised (two triangles each,
/// distance along the optical axis interpolated linearly on the image) at every `DEPTH_BUFFER_STEP`-th
/// undistorted pixel; the occlusion test of the ortho-rectification.
pub(super) struct DepthBuffer {
    /// Undistorted pixel of sample (0, 0) (the undistorted image reaches beyond the stored one's frame).
    pub(super) u0: f64,
    pub(super) v0: f64,
    pub(super) w: usize,
    pub(super) h: usize,
    /// Distance along the optical axis, m; infinite where no cell projects.
    pub(super) z: Vec<f32>,
}

impl DepthBuffer {
    pub(super) fn build(
        cam: &Cam,
        placed: &crate::PlacedCamera,
        map: &HeightMap,
        unknown_relief_m: f64,
    ) -> Self {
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
    pub(super) fn hides(&self, uu: f64, vv: f64, z: f64) -> bool {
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
            ..Default::default()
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
