//! The downward B/W camera: ray casting into the relief, two halogen spots, turbid water, the sensor
//! (issue 3 item 5; paper §2.1 "Cámaras y focos", §6: visibility 40–80 cm, lights always on, images
//! "a veces demasiado cercanas y a veces completamente oscuras").
//!
//! Key decision: every pixel is a ray cast exactly into the bilinear relief (see `world::grid`), so
//! rocks occlude and shift with the viewpoint just as the real data's parallax breaks the mosaic's planar
//! assumption, and each pixel's albedo is read through its own footprint so nothing aliases (trilinear in
//! the seabed's lazily filled pyramid of the exact albedo, `world::cache`: a patch of bottom is seen in
//! five to ten images, and the procedural texture is the dearest thing a pixel would compute). The water is
//! single-scattering radiative transfer reduced to what a 2 fps simulator can afford: Beer–Lambert on the
//! light → bottom → camera path, and a backscatter veil integrated along the camera ray from the two spots
//! (Henyey–Greenstein phase) on a coarse grid of rays and interpolated in image position and range. The
//! veil is smooth across the image but not in range, so it is tabulated against range per coarse ray and
//! each pixel reads it at its own hit distance: a rock nearer the camera gets less veil, as it should.

mod sensor;
mod water;

use image::GrayImage;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use types::CameraModel;

use crate::world::Seabed;

/// Side of the pixel tiles whose rays are cast as one bundle, pixels.
const TILE_PX: usize = 8;

pub use types::geometry::{VehiclePose, camera_to_vehicle};

/// Where a {W} point appears in the image (distorted pixel), or `None` behind the camera.
pub fn project(camera: &CameraModel, pose: &VehiclePose, p_w: &Vector3<f64>) -> Option<(f64, f64)> {
    pose.camera(camera).project(camera, p_w)
}

/// One halogen spot on its arm (the paper's Aqualex Vario Pro S80).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpotLight {
    /// Lamp position in {V}, m.
    pub position_m: [f64; 3],
    /// The point in {V} the beam axis goes through, m.
    pub aim_m: [f64; 3],
    /// Radiant intensity on the beam axis, W/sr (visible band).
    pub intensity_w_sr: f64,
    /// Half-angle of the beam to the middle of its soft edge, degrees.
    pub half_angle_deg: f64,
    /// Width of the soft edge, degrees (intensity falls from full to zero over it).
    pub edge_deg: f64,
}

/// The water between lights, bottom and camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WaterConfig {
    /// Beam attenuation coefficient c = a + b, 1/m.
    pub attenuation_per_m: f64,
    /// Single-scattering albedo b / c (turbid reservoir water with mineral silt: 0.8–0.9).
    pub scattering_albedo: f64,
    /// Henyey–Greenstein asymmetry g of the scattering phase function (natural waters ≈ 0.85–0.95).
    pub phase_g: f64,
    /// Fraction of the scattering coefficient that blurs the image (small-angle forward scatter).
    pub forward_fraction: f64,
    /// Angular σ of the forward-scatter blur, mrad.
    pub forward_blur_mrad: f64,
    /// Downwelling daylight irradiance at the bottom, W/m² (0 at Mequinenza: sunlight is absorbed within a
    /// few metres, paper §6).
    pub ambient_w_m2: f64,
}

/// The camera's sensor and electronics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Exposure time, s; with `auto_exposure` the longest the camera uses.
    pub exposure_s: f64,
    /// Automatic exposure, as the vehicle's analogue camera has: when the brightest part of the frame
    /// (its 99th percentile, metered before noise) would exceed `auto_exposure_target_dn`, the exposure
    /// is shortened so it reads that level (default off). It never lengthens the exposure, so frames still go dark when
    /// the water swallows the light (above ~1 m at Mequinenza). Off for radiometric tests.
    pub auto_exposure: bool,
    /// Grey level the metered highlights are held at, DN (black level < target ≤ 255).
    pub auto_exposure_target_dn: f64,
    /// Electrons collected per second per unit radiance (W sr⁻¹ m⁻²) reaching a pixel: lens aperture,
    /// pixel area and quantum efficiency together.
    pub responsivity_e: f64,
    /// Electrons per grey level (system gain).
    pub electrons_per_dn: f64,
    /// Read noise, electrons rms.
    pub read_noise_e: f64,
    /// Grey level of no light (black level), DN.
    pub black_level_dn: f64,
    /// Vignetting strength in [0, 1]: brightness falls as 1 − s·(1 − cos⁴θ) off axis.
    pub vignetting: f64,
    /// Add photon and read noise (off for geometry tests).
    pub noise: bool,
}

/// Everything the renderer needs besides the bottom, the camera model and the pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// The spots (two on the paper's vehicle).
    pub lights: Vec<SpotLight>,
    /// The water.
    pub water: WaterConfig,
    /// The sensor.
    pub sensor: SensorConfig,
    /// Cast shadows from the spots (rocks shadow the bottom, since the lights are off the camera axis).
    /// Off by default: two shadow rays per pixel more than double the render time (see the bench).
    pub shadows: bool,
    /// Longest camera ray followed, m; beyond it the water is opaque.
    pub max_range_m: f64,
    /// Spacing of the coarse rays that sample the backscatter veil, pixels.
    pub veil_grid_px: u32,
    /// Cast exactly only every second pixel's ray in each direction where the bottom is smooth, and take
    /// the others' hit point, normal, range and lighting from those four (see [`Renderer::trace_band`]);
    /// every pixel still reads its own albedo. On by default (about 3× fewer rays); off casts every ray.
    pub ray_lattice: bool,
}

impl Default for WaterConfig {
    fn default() -> Self {
        Self::mequinenza()
    }
}

impl WaterConfig {
    /// Mequinenza (paper §6): very turbid, visibility 40–80 cm with the lights on. c = 2.8 m⁻¹ is an
    /// attenuation length of 36 cm; with b/c = 0.85 the veil outshines the bottom beyond about 1 m of
    /// altitude, which is the reported behaviour.
    pub fn mequinenza() -> Self {
        Self {
            attenuation_per_m: 2.8,
            scattering_albedo: 0.85,
            phase_g: 0.9,
            forward_fraction: 0.5,
            forward_blur_mrad: 4.0,
            ambient_w_m2: 0.0,
        }
    }

    /// Clear lake water: c = 0.25 m⁻¹, a little daylight at the bottom.
    pub fn clear() -> Self {
        Self {
            attenuation_per_m: 0.25,
            scattering_albedo: 0.6,
            phase_g: 0.92,
            forward_fraction: 0.5,
            forward_blur_mrad: 1.0,
            ambient_w_m2: 0.05,
        }
    }
}

impl Default for SensorConfig {
    fn default() -> Self {
        // A high-sensitivity analogue B/W camera digitised to 8 bits: about 5000 e⁻ full scale,
        // read noise ~1.5 DN (typical of 2010-era CCD surveillance cameras). The responsivity is set so
        // that the bottom under both spots reads ~175 DN from 0.45 m (the camera's range at the survey's
        // 0.7 m vehicle altitude) in Mequinenza water, and saturates when the vehicle drops to ~0.5 m.
        Self {
            exposure_s: 0.02,
            // Off by default for now: with it on, the mosaic's gradient-domain blend of frames of
            // different gain came out darker on the demo dive (see the stop note); a world file turns it on.
            auto_exposure: false,
            auto_exposure_target_dn: 220.0,
            responsivity_e: 1.5e6,
            electrons_per_dn: 20.0,
            read_noise_e: 30.0,
            black_level_dn: 4.0,
            vignetting: 0.5,
            noise: true,
        }
    }
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self::mequinenza()
    }
}

impl RenderConfig {
    /// Ictineu's two spots on arms 0.45 m port and starboard of the camera, slightly aft, aimed at the
    /// bottom under the camera at 0.6 m, in Mequinenza water.
    pub fn mequinenza() -> Self {
        let spot = |side: f64| SpotLight {
            position_m: [-0.1, 0.45 * side, 0.2],
            aim_m: [0.0, 0.0, 0.85],
            intensity_w_sr: 10.0,
            half_angle_deg: 35.0,
            edge_deg: 15.0,
        };
        Self {
            lights: vec![spot(-1.0), spot(1.0)],
            water: WaterConfig::mequinenza(),
            sensor: SensorConfig::default(),
            shadows: false,
            max_range_m: 6.0,
            veil_grid_px: 16,
            ray_lattice: true,
        }
    }

    /// The same vehicle in clear water (the issue's `clear` preset), with a shorter exposure.
    pub fn clear() -> Self {
        let mut c = Self::mequinenza();
        c.water = WaterConfig::clear();
        c.sensor.exposure_s = 0.004;
        c.max_range_m = 30.0;
        c
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad = |field: String, reason: &str| {
            Err(RenderError::Config {
                field,
                reason: reason.to_string(),
            })
        };
        for (k, l) in self.lights.iter().enumerate() {
            if !l.position_m.iter().chain(&l.aim_m).all(|v| v.is_finite()) {
                return bad(format!("lights[{k}].position_m/aim_m"), "must be finite");
            }
            if (Vector3::from(l.aim_m) - Vector3::from(l.position_m)).norm() < 1e-6 {
                return bad(format!("lights[{k}].aim_m"), "must differ from position_m");
            }
            if !(l.intensity_w_sr.is_finite() && l.intensity_w_sr >= 0.0) {
                return bad(format!("lights[{k}].intensity_w_sr"), "must be non-negative");
            }
            if !(l.half_angle_deg.is_finite() && l.half_angle_deg > 0.0 && l.half_angle_deg < 90.0) {
                return bad(format!("lights[{k}].half_angle_deg"), "must be in (0, 90)");
            }
            if !(l.edge_deg.is_finite() && l.edge_deg >= 0.0 && l.edge_deg < 2.0 * l.half_angle_deg) {
                return bad(
                    format!("lights[{k}].edge_deg"),
                    "must be in [0, 2·half_angle_deg)",
                );
            }
        }
        let w = &self.water;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !nonneg(w.attenuation_per_m) {
            return bad("water.attenuation_per_m".into(), "must be non-negative");
        }
        if !(nonneg(w.scattering_albedo) && w.scattering_albedo <= 1.0) {
            return bad("water.scattering_albedo".into(), "must be in [0, 1]");
        }
        if !(w.phase_g.is_finite() && w.phase_g > -1.0 && w.phase_g < 1.0) {
            return bad("water.phase_g".into(), "must be in (-1, 1)");
        }
        if !(nonneg(w.forward_fraction) && w.forward_fraction <= 1.0) {
            return bad("water.forward_fraction".into(), "must be in [0, 1]");
        }
        if !nonneg(w.forward_blur_mrad) {
            return bad("water.forward_blur_mrad".into(), "must be non-negative");
        }
        if !nonneg(w.ambient_w_m2) {
            return bad("water.ambient_w_m2".into(), "must be non-negative");
        }
        let s = &self.sensor;
        for (f, v) in [
            ("sensor.exposure_s", s.exposure_s),
            ("sensor.responsivity_e", s.responsivity_e),
            ("sensor.read_noise_e", s.read_noise_e),
            ("sensor.black_level_dn", s.black_level_dn),
        ] {
            if !nonneg(v) {
                return bad(f.into(), "must be non-negative");
            }
        }
        if !(s.electrons_per_dn.is_finite() && s.electrons_per_dn > 0.0) {
            return bad("sensor.electrons_per_dn".into(), "must be positive");
        }
        if !(s.auto_exposure_target_dn.is_finite()
            && s.auto_exposure_target_dn > s.black_level_dn
            && s.auto_exposure_target_dn <= 255.0)
        {
            return bad(
                "sensor.auto_exposure_target_dn".into(),
                "must be above the black level and at most 255",
            );
        }
        if !(nonneg(s.vignetting) && s.vignetting <= 1.0) {
            return bad("sensor.vignetting".into(), "must be in [0, 1]");
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > 0.0) {
            return bad("max_range_m".into(), "must be positive");
        }
        if self.veil_grid_px == 0 {
            return bad("veil_grid_px".into(), "must be at least 1");
        }
        Ok(())
    }
}

/// Why a renderer could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A configuration field is out of range.
    #[error("render config: field `{field}`: {reason}")]
    Config {
        /// The field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The camera model is unusable.
    #[error("camera model: {0}")]
    Camera(String),
}

/// A renderer for one camera model and configuration; it precomputes the undistorted ray of every pixel,
/// so a dive builds it once and renders every image through it.
#[derive(Debug, Clone)]
pub struct Renderer {
    camera: CameraModel,
    cfg: RenderConfig,
    /// Per pixel: unit ray in the camera frame, and its angular size (rad).
    rays: Vec<[f32; 4]>,
    /// Per pixel: vignetting factor.
    vignette: Vec<f32>,
}

/// The linear (pre-sensor) image of one render, for tests and tools.
#[derive(Debug, Clone)]
pub struct LinearImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Radiance reaching the camera from the bottom, after attenuation and forward scatter, W sr⁻¹ m⁻².
    pub signal: Vec<f32>,
    /// Backscatter veil radiance, W sr⁻¹ m⁻².
    pub veil: Vec<f32>,
    /// Distance camera → bottom per pixel, m (infinite where the ray saw only water).
    pub range_m: Vec<f32>,
}

/// Where one pixel's ray met the bottom, and how that point is lit.
#[derive(Debug, Clone, Copy)]
struct Hit {
    /// The point in {W}.
    p: Vector3<f64>,
    /// The bottom's unit normal there (upwards, −z).
    n: Vector3<f64>,
    /// Distance from the camera, m.
    t: f64,
    /// Irradiance from the spots and daylight times the transmittance of the way back to the camera
    /// (`water::Water::irradiance`); 0 for albedo-only renders.
    e: f64,
}

impl Hit {
    /// The mean of the lattice hits around a pixel of angular size `pix`, if they are coherent (see
    /// [`Renderer::trace_band`]): all hit, inside a box of 4 × 2 footprints, the footprint being the
    /// nearest hit's range times `pix`.
    ///
    /// The mean normal is not renormalised: neighbours two pixels apart on a smooth surface differ by
    /// a few degrees at most, which shortens it by under 0.1 %.
    #[inline]
    fn coherent_mean<const N: usize>(near: [&Option<Hit>; N], pix: f64) -> Option<Hit> {
        let mut hits = [Hit {
            p: Vector3::zeros(),
            n: Vector3::zeros(),
            t: 0.0,
            e: 0.0,
        }; N];
        for (h, n) in hits.iter_mut().zip(near) {
            *h = (*n)?;
        }
        let (mut lo, mut hi) = (hits[0].p, hits[0].p);
        let mut t_min = hits[0].t;
        for h in &hits[1..] {
            for a in 0..3 {
                lo[a] = lo[a].min(h.p[a]);
                hi[a] = hi[a].max(h.p[a]);
            }
            t_min = t_min.min(h.t);
        }
        let box_m = 8.0 * t_min * pix;
        if hi.x - lo.x > box_m || hi.y - lo.y > box_m || hi.z - lo.z > box_m {
            return None;
        }
        let k = 1.0 / N as f64;
        let mut m = hits[0];
        for h in &hits[1..] {
            m.p += h.p;
            m.n += h.n;
            m.t += h.t;
            m.e += h.e;
        }
        m.p *= k;
        m.n *= k;
        m.t *= k;
        m.e *= k;
        Some(m)
    }
}

/// Per-image geometry in {W}.
struct Frame {
    origin: Vector3<f64>,
    r_wc: Matrix3<f64>,
    lights: Vec<water::LightW>,
}

impl Renderer {
    /// Validates `cfg` and precomputes the pixel rays of `camera`.
    pub fn new(camera: &CameraModel, cfg: &RenderConfig) -> Result<Self, RenderError> {
        cfg.validate()?;
        let c = camera;
        if c.width == 0 || c.height == 0 || c.width > 16384 || c.height > 16384 {
            return Err(RenderError::Camera(format!(
                "image size {}×{} out of range",
                c.width, c.height
            )));
        }
        if !(c.fx.is_finite() && c.fy.is_finite() && c.fx > 0.0 && c.fy > 0.0) {
            return Err(RenderError::Camera("focal lengths must be positive".into()));
        }
        if ![c.cx, c.cy]
            .iter()
            .chain(&c.distortion())
            .chain(&c.offset_m)
            .all(|v| v.is_finite())
        {
            return Err(RenderError::Camera(
                "principal point, distortion and offset must be finite".into(),
            ));
        }
        let (w, h) = (c.width as usize, c.height as usize);
        let dir = |u: f64, v: f64| {
            let (xn, yn) = c.unproject_normalised(u, v);
            Vector3::new(xn, yn, 1.0).normalize()
        };
        let rows: Vec<Vec<([f32; 4], f32)>> = (0..h)
            .into_par_iter()
            .map(|v| {
                (0..w)
                    .map(|u| {
                        let d = dir(u as f64, v as f64);
                        // Angular pixel size from the neighbouring rays (geometric mean of both axes).
                        let du = (dir(u as f64 + 0.5, v as f64) - dir(u as f64 - 0.5, v as f64)).norm();
                        let dv = (dir(u as f64, v as f64 + 0.5) - dir(u as f64, v as f64 - 0.5)).norm();
                        let cos4 = d.z.powi(4);
                        let vig = 1.0 - cfg.sensor.vignetting * (1.0 - cos4);
                        (
                            [d.x as f32, d.y as f32, d.z as f32, (du * dv).sqrt() as f32],
                            vig as f32,
                        )
                    })
                    .collect()
            })
            .collect();
        let mut rays = Vec::with_capacity(w * h);
        let mut vignette = Vec::with_capacity(w * h);
        for row in rows {
            for (r, v) in row {
                rays.push(r);
                vignette.push(v);
            }
        }
        Ok(Self {
            camera: camera.clone(),
            cfg: cfg.clone(),
            rays,
            vignette,
        })
    }

    /// The camera model.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The configuration.
    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    fn frame(&self, pose: &VehiclePose) -> Frame {
        let r_wv = pose.rotation();
        let p = pose.position();
        let camera = pose.camera(&self.camera);
        let lights = self
            .cfg
            .lights
            .iter()
            .map(|l| water::LightW::new(l, &p, &r_wv))
            .collect();
        Frame {
            origin: Vector3::from(camera.centre),
            r_wc: camera.r_wc,
            lights,
        }
    }

    #[inline]
    fn ray_w(&self, frame: &Frame, k: usize) -> (Vector3<f64>, f64) {
        let r = self.rays[k];
        (
            frame.r_wc * Vector3::new(r[0] as f64, r[1] as f64, r[2] as f64),
            r[3] as f64,
        )
    }

    /// Traces image rows `v0..v0 + rows` (`v0` even) and calls `out(k, dir, pixel_angle, hit)` for each
    /// pixel whose ray meets the bottom, `k` the pixel's index inside the band; `light(p, n, t)` gives a
    /// hit's lighting ([`Hit::e`]).
    ///
    /// The rays of each 8×8 tile are a thin bundle: the depths its relief spans (see
    /// [`Seabed::bundle_depth_bounds`]) tell each ray where to start looking, so a ray walks a cell or two
    /// instead of the hierarchy from the camera down.
    ///
    /// With `ray_lattice`, only the pixels of even row and column are cast first. A pixel between lattice
    /// pixels takes the mean of their hits when they are *coherent*: all met the bottom, within a box of
    /// four nominal footprints of their spacing (the hit points of two pixels two apart lie two
    /// footprints apart on a surface facing the camera, eight at the 75° incidence where shading clamps).
    /// The relief is a continuous height field of centimetre cells, so a surface that met neither
    /// neighbour's ray cannot cut between them within millimetres of both hits: the pixel's own hit
    /// lies between theirs, and linear interpolation misses it by the surface's curvature over two
    /// footprints (hundredths of a pixel on the simulator's relief). Any other pixel — beside an occluding
    /// edge, a miss, a steep wall, a grid as fine as the footprint — is cast exactly. Lighting is smooth
    /// in position and normal, so it is interpolated too, except with cast shadows, whose edges are not.
    fn trace_band(
        &self,
        seabed: &Seabed,
        frame: &Frame,
        v0: usize,
        rows: usize,
        light: impl Fn(&Vector3<f64>, &Vector3<f64>, f64) -> f64,
        mut out: impl FnMut(usize, &Vector3<f64>, f64, &Hit),
    ) {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let o = frame.origin;
        let lattice = self.cfg.ray_lattice;
        // The band's last odd row is interpolated towards the next band's first row.
        let rows_ext = if lattice { (rows + 1).min(h - v0) } else { rows };
        // The band's rays in {W} (with their angular size), turned once for the three passes below.
        let rays: Vec<(Vector3<f64>, f64)> = (v0 * w..(v0 + rows_ext) * w)
            .map(|k| self.ray_w(frame, k))
            .collect();
        let ray = |u: usize, v: usize| rays[(v - v0) * w + u];
        let tops: Vec<Option<f64>> = (0..w)
            .step_by(TILE_PX)
            .map(|u0| {
                let (mut sx, mut sy) = (
                    [f64::INFINITY, f64::NEG_INFINITY],
                    [f64::INFINITY, f64::NEG_INFINITY],
                );
                let mut down = true;
                for v in v0..v0 + rows_ext {
                    for u in u0..(u0 + TILE_PX).min(w) {
                        let d = ray(u, v).0;
                        down &= d.z > 1e-6;
                        let (mx, my) = (d.x / d.z, d.y / d.z);
                        sx = [sx[0].min(mx), sx[1].max(mx)];
                        sy = [sy[0].min(my), sy[1].max(my)];
                    }
                }
                if down {
                    seabed.bundle_depth_bounds(&o, sx, sy).map(|b| b.0)
                } else {
                    None
                }
            })
            .collect();
        let cast = |u: usize, d: &Vector3<f64>| {
            // A micrometre shallower than the bound, so rounding never starts a ray past its hit.
            let t_lo = tops[u / TILE_PX].map_or(0.0, |z| ((z - 1e-6 - o.z) / d.z).max(0.0));
            seabed
                .intersect_ray_after(&o, d, t_lo, self.cfg.max_range_m)
                .map(|hit| {
                    let p = hit.point;
                    let n = seabed.normal_at(p.x, p.y);
                    Hit {
                        p,
                        n,
                        t: hit.t,
                        e: light(&p, &n, hit.t),
                    }
                })
        };
        if !lattice {
            for v in v0..v0 + rows {
                for u in 0..w {
                    let (d, pix) = ray(u, v);
                    if let Some(hit) = cast(u, &d) {
                        out((v - v0) * w + u, &d, pix, &hit);
                    }
                }
            }
            return;
        }
        let lw = w.div_ceil(2);
        let grid: Vec<Option<Hit>> = (v0..v0 + rows_ext)
            .step_by(2)
            .flat_map(|v| (0..w).step_by(2).map(move |u| (u, v)))
            .map(|(u, v)| cast(u, &ray(u, v).0))
            .collect();
        for v in v0..v0 + rows {
            let odd_v = v % 2 == 1;
            // The lattice rows at or above and below this row.
            let (above, below) = ((v - v0) / 2 * lw, ((v - v0) / 2 + 1) * lw);
            let no_row_below = odd_v && v + 1 >= v0 + rows_ext;
            for u in 0..w {
                let (d, pix) = ray(u, v);
                let odd_u = u % 2 == 1;
                let c = u / 2;
                let mean = match (odd_u, odd_v) {
                    (false, false) => {
                        if let Some(hit) = &grid[above + c] {
                            out((v - v0) * w + u, &d, pix, hit);
                        }
                        continue;
                    }
                    _ if no_row_below || (odd_u && u + 1 >= w) => None,
                    (true, false) => Hit::coherent_mean([&grid[above + c], &grid[above + c + 1]], pix),
                    (false, true) => Hit::coherent_mean([&grid[above + c], &grid[below + c]], pix),
                    (true, true) => Hit::coherent_mean(
                        [
                            &grid[above + c],
                            &grid[above + c + 1],
                            &grid[below + c],
                            &grid[below + c + 1],
                        ],
                        pix,
                    ),
                };
                let hit = match mean {
                    Some(mut hit) => {
                        if self.cfg.shadows {
                            hit.e = light(&hit.p, &hit.n, hit.t);
                        }
                        Some(hit)
                    }
                    None => cast(u, &d),
                };
                if let Some(hit) = hit {
                    out((v - v0) * w + u, &d, pix, &hit);
                }
            }
        }
    }

    /// The picture the camera takes at `pose`: 8-bit grey, noise drawn from `rng_seed` (ChaCha8, one
    /// stream per row, so the bytes do not depend on the thread count).
    pub fn render(&self, seabed: &Seabed, pose: &VehiclePose, rng_seed: u64) -> GrayImage {
        self.render_exposed(seabed, pose, rng_seed).0
    }

    /// [`Self::render`], with the exposure time the picture was taken with, s: the configured
    /// `sensor.exposure_s`, or the shorter one automatic exposure chose for this frame.
    pub fn render_exposed(&self, seabed: &Seabed, pose: &VehiclePose, rng_seed: u64) -> (GrayImage, f64) {
        let lin = self.render_linear(seabed, pose);
        sensor::expose(&lin, &self.vignette, &self.cfg.sensor, rng_seed)
    }

    /// Radiances before the sensor: bottom signal (attenuated, forward-scattered), veil, range.
    pub fn render_linear(&self, seabed: &Seabed, pose: &VehiclePose) -> LinearImage {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let frame = self.frame(pose);
        let water = water::Water::new(&self.cfg.water);
        let mut signal = vec![0f32; w * h];
        let mut range = vec![f32::INFINITY; w * h];
        signal
            .par_chunks_mut(w * TILE_PX)
            .zip(range.par_chunks_mut(w * TILE_PX))
            .enumerate()
            .for_each(|(band, (sband, rband))| {
                self.trace_band(
                    seabed,
                    &frame,
                    band * TILE_PX,
                    sband.len() / w,
                    |p, n, t| water.irradiance(seabed, &frame.lights, p, n, self.cfg.shadows, t),
                    |k, d, pix, hit| {
                        let cos_view = (-hit.n.dot(d)).max(0.25);
                        let albedo = seabed.albedo_sampled(hit.p.x, hit.p.y, hit.t * pix / cos_view);
                        sband[k] = (albedo / std::f64::consts::PI * hit.e) as f32;
                        rband[k] = hit.t as f32;
                    },
                );
            });
        let sigma_px = self.cfg.water.forward_blur_mrad * 1e-3 * self.camera.fx;
        water.forward_scatter(&mut signal, &range, w, h, sigma_px);
        let veil = water.veil(self, &frame, &range, self.cfg.veil_grid_px as usize);
        LinearImage {
            width: w,
            height: h,
            signal,
            veil,
            range_m: range,
        }
    }

    /// The albedo seen through the camera at `pose` with no water, light or sensor: grey =
    /// round(255·albedo), 0 where a ray meets no bottom. The geometry reference for tests.
    pub fn render_albedo(&self, seabed: &Seabed, pose: &VehiclePose) -> GrayImage {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let frame = self.frame(pose);
        let mut buf = vec![0u8; w * h];
        buf.par_chunks_mut(w * TILE_PX)
            .enumerate()
            .for_each(|(band, out)| {
                let light = |_: &Vector3<f64>, _: &Vector3<f64>, _: f64| 0.0;
                self.trace_band(
                    seabed,
                    &frame,
                    band * TILE_PX,
                    out.len() / w,
                    light,
                    |k, d, pix, hit| {
                        let cos_view = (-hit.n.dot(d)).max(0.25);
                        let a = seabed.albedo_sampled(hit.p.x, hit.p.y, hit.t * pix / cos_view);
                        out[k] = (255.0 * a).round().clamp(0.0, 255.0) as u8;
                    },
                );
            });
        GrayImage::from_raw(w as u32, h as u32, buf).expect("buffer sized to the image")
    }
}

/// Renders one picture (builds a [`Renderer`]; a dive should build one and reuse it).
pub fn render(
    seabed: &Seabed,
    camera: &CameraModel,
    cfg: &RenderConfig,
    pose: &VehiclePose,
    rng_seed: u64,
) -> Result<GrayImage, RenderError> {
    Ok(Renderer::new(camera, cfg)?.render(seabed, pose, rng_seed))
}

/// The albedo through the camera without water, light or sensor (see [`Renderer::render_albedo`]).
pub fn render_truth_albedo(
    seabed: &Seabed,
    camera: &CameraModel,
    cfg: &RenderConfig,
    pose: &VehiclePose,
) -> Result<GrayImage, RenderError> {
    Ok(Renderer::new(camera, cfg)?.render_albedo(seabed, pose))
}
