//! Light transport in the water: spots, Beer–Lambert attenuation, shadows, forward-scatter blur and the
//! single-scattering backscatter veil.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::{Frame, Renderer, SpotLight, WaterConfig};
use crate::world::Seabed;

/// A spot placed in {W} for one image.
pub struct LightW {
    pos: Vector3<f64>,
    axis: Vector3<f64>,
    intensity: f64,
    cos_inner: f64,
    cos_outer: f64,
}

impl LightW {
    /// The spot `l` of a vehicle at `p` with attitude `r_wv`.
    pub fn new(l: &SpotLight, p: &Vector3<f64>, r_wv: &Matrix3<f64>) -> Self {
        let pos_v = Vector3::from(l.position_m);
        let axis = (r_wv * (Vector3::from(l.aim_m) - pos_v)).normalize();
        let (half, edge) = (l.half_angle_deg.to_radians(), l.edge_deg.to_radians());
        Self {
            pos: p + r_wv * pos_v,
            axis,
            intensity: l.intensity_w_sr,
            cos_inner: (half - 0.5 * edge).max(0.0).cos(),
            cos_outer: (half + 0.5 * edge).min(std::f64::consts::FRAC_PI_2).cos(),
        }
    }

    /// Beam profile in direction `dir` (unit, from the lamp outwards): 1 inside the cone, a smoothstep
    /// across the soft edge, 0 outside.
    #[inline]
    fn profile(&self, dir: &Vector3<f64>) -> f64 {
        let c = dir.dot(&self.axis);
        if c >= self.cos_inner {
            1.0
        } else if c <= self.cos_outer {
            0.0
        } else {
            let t = (c - self.cos_outer) / (self.cos_inner - self.cos_outer);
            t * t * (3.0 - 2.0 * t)
        }
    }
}

/// The water's optical coefficients.
pub struct Water {
    c: f64,
    b: f64,
    g: f64,
    b_forward: f64,
    ambient: f64,
}

impl Water {
    /// From the configuration.
    pub fn new(w: &WaterConfig) -> Self {
        let b = w.attenuation_per_m * w.scattering_albedo;
        Self {
            c: w.attenuation_per_m,
            b,
            g: w.phase_g,
            b_forward: b * w.forward_fraction,
            ambient: w.ambient_w_m2,
        }
    }

    /// Beer–Lambert transmittance over `d` metres.
    #[inline]
    pub fn transmittance(&self, d: f64) -> f64 {
        (-self.c * d).exp()
    }

    /// Irradiance on the bottom at `p` (normal `n`) from the spots (inverse square, beam profile,
    /// attenuation along the lamp → bottom path, optional shadow ray) and the daylight, times the
    /// transmittance of a further `then_m` metres of water (the way back to the camera: one exponential
    /// per lamp for the whole lamp → bottom → camera path instead of two).
    #[inline]
    pub fn irradiance(
        &self,
        seabed: &Seabed,
        lights: &[LightW],
        p: &Vector3<f64>,
        n: &Vector3<f64>,
        shadows: bool,
        then_m: f64,
    ) -> f64 {
        let mut e = if self.ambient > 0.0 {
            self.ambient * (0.5 - 0.5 * n.z) * self.transmittance(then_m)
        } else {
            0.0
        };
        for l in lights {
            let to_light = l.pos - p;
            let d = to_light.norm();
            if d < 1e-6 {
                continue;
            }
            let w = to_light / d;
            let cos_n = n.dot(&w);
            if cos_n <= 0.0 {
                continue;
            }
            let prof = l.profile(&(-w));
            if prof <= 0.0 {
                continue;
            }
            if shadows && seabed.intersect_ray(&(p + n * 0.003), &w, d - 0.01).is_some() {
                continue;
            }
            e += l.intensity * prof * cos_n / (d * d) * self.transmittance(d + then_m);
        }
        e
    }

    /// Henyey–Greenstein phase function, 1/sr.
    #[inline]
    fn phase(&self, cos_theta: f64) -> f64 {
        let g = self.g;
        let den = 1.0 + g * g - 2.0 * g * cos_theta;
        (1.0 - g * g) / (4.0 * std::f64::consts::PI * den * den.sqrt())
    }

    /// Blends each pixel of `signal` towards its Gaussian blur (σ = `sigma_px`) by the fraction of light
    /// forward-scattered over its range, 1 − exp(−b_f · range).
    pub fn forward_scatter(&self, signal: &mut [f32], range: &[f32], w: usize, h: usize, sigma_px: f64) {
        if sigma_px < 0.3 || self.b_forward <= 0.0 {
            return;
        }
        let radius = (3.0 * sigma_px).ceil() as usize;
        let kernel: Vec<f32> = {
            let k: Vec<f64> = (0..=2 * radius)
                .map(|i| {
                    let x = i as f64 - radius as f64;
                    (-0.5 * x * x / (sigma_px * sigma_px)).exp()
                })
                .collect();
            let s: f64 = k.iter().sum();
            k.iter().map(|v| (v / s) as f32).collect()
        };
        let mut tmp = vec![0f32; w * h];
        tmp.par_chunks_mut(w)
            .zip(signal.par_chunks(w))
            .for_each(|(out, row)| {
                // The row with its end pixels repeated `radius` times, so every tap is a plain slice
                // (tap by tap over the whole row: the loops vectorise).
                let mut padded = Vec::with_capacity(w + 2 * radius);
                padded.extend(std::iter::repeat_n(row[0], radius));
                padded.extend_from_slice(row);
                padded.extend(std::iter::repeat_n(row[w - 1], radius));
                for (k, kw) in kernel.iter().enumerate() {
                    for (o, p) in out.iter_mut().zip(&padded[k..k + w]) {
                        *o += kw * p;
                    }
                }
            });
        let bf = self.b_forward as f32;
        signal
            .par_chunks_mut(w)
            .zip(range.par_chunks(w))
            .enumerate()
            .for_each(|(v, (out, rrow))| {
                let mut blurred = vec![0f32; w];
                for (k, kw) in kernel.iter().enumerate() {
                    let vv = (v + k).saturating_sub(radius).min(h - 1);
                    for (b, t) in blurred.iter_mut().zip(&tmp[vv * w..(vv + 1) * w]) {
                        *b += kw * t;
                    }
                }
                for ((o, b), r) in out.iter_mut().zip(&blurred).zip(rrow) {
                    let f = 1.0 - (-bf * r.min(1e3)).exp();
                    *o += f * (b - *o);
                }
            });
    }

    /// The backscatter veil per pixel: in-scattered spot light (single scattering, HG phase, attenuated
    /// lamp → scatterer → camera) integrated along each ray of a coarse grid up to a range table, then read
    /// per pixel at its own range with bilinear weights between the grid rays.
    pub fn veil(&self, r: &Renderer, frame: &Frame, range: &[f32], step: usize) -> Vec<f32> {
        let (w, h) = (r.camera.width as usize, r.camera.height as usize);
        let mut out = vec![0f32; w * h];
        if self.b <= 0.0 {
            return out;
        }
        let nu = (w - 1).div_ceil(step) + 1;
        let nv = (h - 1).div_ceil(step) + 1;
        const K: usize = 48;
        // Beyond ~12 attenuation lengths nothing more reaches the camera.
        let s_max = r.cfg.max_range_m.min(12.0 / self.c.max(1e-6));
        let ds = s_max / K as f64;
        let node_px = |k: usize, n: usize| (k * step).min(n - 1);
        let ambient_inf = self.b / self.c.max(1e-9) * self.ambient / (4.0 * std::f64::consts::PI);
        let inv_ds = (1.0 / ds) as f32;
        // The range position a pixel reads its tables at: entry k and k + 1.
        let position = |rng: f32| {
            // Ranges are non-negative; through i32, a single instruction (f32 → usize takes a dozen).
            let x = (rng * inv_ds).min(K as f32);
            let k = (x as i32).clamp(0, K as i32 - 1) as usize;
            (k, x - k as f32)
        };
        // Grid node and weight of a pixel coordinate along one axis (the same for every row or column).
        let axis = |p: usize, n_nodes: usize, n_px: usize| {
            let k = (p / step).min(n_nodes - 2);
            let (p0, p1) = (node_px(k, n_px), node_px(k + 1, n_px));
            let f = if p1 > p0 {
                (p - p0) as f32 / (p1 - p0) as f32
            } else {
                0.0
            };
            (k, f)
        };
        let columns: Vec<(usize, f32)> = (0..w).map(|u| axis(u, nu, w)).collect();
        // How far each node's table is read: the last entry any pixel of the four cells around it
        // needs. The sum along a ray is cumulative, so stopping there changes no entry that is read;
        // with the bottom at 0.6 m it spares four fifths of the integration.
        let (cu, cv) = (nu - 1, nv - 1);
        let mut cell_need = vec![0usize; cu * cv];
        cell_need.par_chunks_mut(cu).enumerate().for_each(|(kv, need)| {
            // The farthest range in each cell (position is monotonic in range; NaN counts as far).
            let mut far = vec![0f32; cu];
            for v in (0..h).filter(|&v| axis(v, nv, h).0 == kv) {
                for (&(ku, _), &rng) in columns.iter().zip(&range[v * w..(v + 1) * w]) {
                    far[ku] = if rng.is_nan() {
                        f32::INFINITY
                    } else {
                        far[ku].max(rng)
                    };
                }
            }
            for (n, f) in need.iter_mut().zip(&far) {
                *n = position(*f).0 + 1;
            }
        });
        let last: Vec<usize> = (0..nu * nv)
            .map(|node| {
                let (ku, kv) = (node % nu, node / nu);
                let mut m = 0;
                for ckv in kv.saturating_sub(1)..(kv + 1).min(cv) {
                    for cku in ku.saturating_sub(1)..(ku + 1).min(cu) {
                        m = m.max(cell_need[ckv * cu + cku]);
                    }
                }
                m
            })
            .collect();
        let tables: Vec<[f32; K + 1]> = (0..nu * nv)
            .into_par_iter()
            .map(|node| {
                let (ku, kv) = (node % nu, node / nu);
                let (d, _) = r.ray_w(frame, node_px(kv, h) * w + node_px(ku, w));
                let mut t = [0f32; K + 1];
                let mut acc = 0.0;
                // exp(−c·s) at the step midpoints and ends, by one factor a step.
                let step_t = self.transmittance(ds);
                let (mut t_mid, mut t_end) = (self.transmittance(0.5 * ds), 1.0);
                for (k, slot) in t.iter_mut().enumerate().take(last[node] + 1).skip(1) {
                    let s = (k as f64 - 0.5) * ds;
                    let x = frame.origin + d * s;
                    let mut dl = 0.0;
                    for l in &frame.lights {
                        let to_light = l.pos - x;
                        let rl = to_light.norm().max(0.05);
                        let wl = to_light / rl;
                        let prof = l.profile(&(-wl));
                        if prof <= 0.0 {
                            continue;
                        }
                        dl +=
                            l.intensity * prof / (rl * rl) * self.transmittance(rl) * self.phase(wl.dot(&d));
                    }
                    t_end *= step_t;
                    acc += self.b * dl * t_mid * ds;
                    t_mid *= step_t;
                    *slot = (acc + ambient_inf * (1.0 - t_end)) as f32;
                }
                t
            })
            .collect();
        out.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
            let (kv, fv) = axis(v, nv, h);
            // The tables of the node rows above and below this pixel row.
            let (upper, lower) = (
                &tables[kv * nu..(kv + 1) * nu],
                &tables[(kv + 1) * nu..(kv + 2) * nu],
            );
            for ((o, &(ku, fu)), &rng) in row.iter_mut().zip(&columns).zip(&range[v * w..(v + 1) * w]) {
                // One range position for the four tables around the pixel (k ≤ K − 1: no index check).
                let (k, f) = position(rng);
                let at = |t: &[f32; K + 1]| t[k] + f * (t[k + 1] - t[k]);
                let (b00, b10) = (at(&upper[ku]), at(&upper[ku + 1]));
                let (b01, b11) = (at(&lower[ku]), at(&lower[ku + 1]));
                let a = b00 + fu * (b10 - b00);
                let b = b01 + fu * (b11 - b01);
                *o = a + fv * (b - a);
            }
        });
        out
    }
}
