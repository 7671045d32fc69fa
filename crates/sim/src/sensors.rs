//! The vehicle's sensors (paper §2.1) with their real rates and errors: DVL, pressure depth, FOG compass,
//! echosounder and the housing sensors, plus fault injection.
//!
//! Each sensor is a small struct owning its own seeded random stream, so adding a sensor or changing one
//! sensor's rate never changes another sensor's noise (the same seed keeps giving the same dive).
//! Defaults are datasheet figures where the datasheet gives one; otherwise the value is an assumption of
//! the sensor's class and says so.

use crate::relief::{Relief, ray_cast};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use types::{Altitude, Depth, DvlVelocity, Heading, HousingStatus, Time};

/// A seeded stream for one named sensor of a dive.
pub(crate) fn stream(seed: u64, name: &str) -> ChaCha8Rng {
    // FNV-1a of the name keeps streams independent of declaration order.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ h.rotate_left(17));
    rng.set_stream(h);
    rng
}

pub(crate) fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// The true state of the vehicle at a sensor's sampling instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleTruth {
    /// Dive-clock time, s.
    pub time: Time,
    /// η = (x, y, z, φ, θ, ψ).
    pub eta: [f64; 6],
    /// ν = (u, v, w, p, q, r) over the ground.
    pub nu: [f64; 6],
}

impl VehicleTruth {
    /// Rotation {V} → {W}.
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_euler_angles(self.eta[3], self.eta[4], self.eta[5])
    }

    /// Position in {W}.
    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.eta[0], self.eta[1], self.eta[2])
    }

    /// Linear interpolation between two samples (yaw across the ±π cut).
    pub fn lerp(a: &Self, b: &Self, time: Time) -> Self {
        let span = b.time - a.time;
        let f = if span > 0.0 {
            ((time - a.time) / span).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let mut eta: [f64; 6] = std::array::from_fn(|i| a.eta[i] + f * (b.eta[i] - a.eta[i]));
        eta[5] = types::wrap_angle(a.eta[5] + f * types::wrap_angle(b.eta[5] - a.eta[5]));
        Self {
            time,
            eta,
            nu: std::array::from_fn(|i| a.nu[i] + f * (b.nu[i] - a.nu[i])),
        }
    }

    /// The ground-truth message.
    pub fn message(&self) -> types::TruthPose {
        let [x, y, z, roll, pitch, yaw] = self.eta;
        let [u, v, w, _, _, r] = self.nu;
        types::TruthPose {
            time: self.time,
            x,
            y,
            z,
            roll,
            pitch,
            yaw,
            u,
            v,
            w,
            r,
        }
    }
}

/// SonTek Argonaut-DVL (1.5 MHz, 3 beams).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DvlConfig {
    /// Output rate, Hz. Default 2 (the Argonaut-DVL outputs up to 10 Hz; bottom-track averaging at a few Hz
    /// is its usual setting on small vehicles).
    pub rate_hz: f64,
    /// Beam tilt from the vertical, degrees. Default 25 (Argonaut-DVL).
    pub beam_angle_deg: f64,
    /// Azimuth of beam 1 from the bow, degrees; the others follow at 120°.
    pub beam_azimuth_deg: f64,
    /// Constant part of the σ of each beam's radial velocity, m/s. Default 0.002 (datasheet: ±0.2 cm/s).
    pub beam_sigma_m_s: f64,
    /// Part of each beam's σ proportional to its radial speed. Default 0.01 (datasheet: ±1 % of measured).
    pub beam_sigma_fraction: f64,
    /// Shortest bottom-track slant range, m. Default 0.3 (datasheet blanking of the 1.5 MHz unit).
    pub min_range_m: f64,
    /// Longest bottom-track slant range, m; lock is lost beyond. Default 15 (datasheet, 1.5 MHz).
    pub max_range_m: f64,
    /// Variance reported for each axis without bottom lock, (m/s)².
    pub no_lock_variance: f64,
    /// Constant part of the σ of each beam's reported slant range to the bottom, m. Default 0.01: the
    /// Argonaut-DVL datasheet gives no per-beam range accuracy, so this is an assumption — the 1 cm
    /// resolution such units report ranges in.
    pub range_sigma_m: f64,
    /// Part of each beam's range σ proportional to the range. Default 0.01 (assumed, the figure usually
    /// quoted for acoustic altimeters: the echo's leading edge spreads over the beam's footprint, and a
    /// sound-speed error alone scales ranges by 0.3–1 %).
    pub range_sigma_fraction: f64,
}

impl Default for DvlConfig {
    fn default() -> Self {
        Self {
            rate_hz: 2.0,
            beam_angle_deg: 25.0,
            beam_azimuth_deg: 0.0,
            beam_sigma_m_s: 0.002,
            beam_sigma_fraction: 0.01,
            min_range_m: 0.3,
            max_range_m: 15.0,
            no_lock_variance: 1.0,
            range_sigma_m: 0.01,
            range_sigma_fraction: 0.01,
        }
    }
}

/// Pressure depth sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthConfig {
    /// Output rate, Hz. Default 10.
    pub rate_hz: f64,
    /// σ, m. Default 0.02 (a 0.1 %-of-full-scale strain gauge over 20 bar has ±0.2 m accuracy, mostly a
    /// bias; its repeatability is ~0.02 m).
    pub sigma_m: f64,
    /// Constant bias (mean error), m. Default 0.
    pub bias_m: f64,
}

impl Default for DepthConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            sigma_m: 0.02,
            bias_m: 0.0,
        }
    }
}

/// Tritech iGC + iFG fibre-optic gyro compass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompassConfig {
    /// Output rate, Hz. Default 10.
    pub rate_hz: f64,
    /// White noise σ, degrees. Default 0.1 (assumption of the FOG class; the iGC alone is ~1° with
    /// magnetic disturbances, which the FOG removes, paper §2.1).
    pub sigma_deg: f64,
    /// Constant drift rate, degrees per hour. Default 1 (tactical-grade FOG class, assumption).
    pub drift_deg_per_h: f64,
    /// Random-walk part of the drift, degrees per √hour. Default 0.1 (assumption).
    pub random_walk_deg_per_sqrt_h: f64,
}

impl Default for CompassConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            sigma_deg: 0.1,
            drift_deg_per_h: 1.0,
            random_walk_deg_per_sqrt_h: 0.1,
        }
    }
}

/// Airmar Smart Sensor echosounder looking down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EchosounderConfig {
    /// Output rate, Hz. Default 5 (assumption; Airmar smart sensors report at 1–10 Hz).
    pub rate_hz: f64,
    /// Full beam width at −3 dB, degrees. Default 10 (Airmar 200–235 kHz transducers: 6–11°).
    pub beam_width_deg: f64,
    /// Constant part of the σ, m. Default 0.01 (assumption: the unit resolves centimetres).
    pub sigma_m: f64,
    /// Part of the σ proportional to the range. Default 0.002 (assumption, sound-speed class error).
    pub sigma_fraction: f64,
    /// Shortest range it reports, m. Default 0.3 (assumption: transducer ring-down).
    pub min_range_m: f64,
    /// Longest range, m. Default 60.
    pub max_range_m: f64,
}

impl Default for EchosounderConfig {
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            beam_width_deg: 10.0,
            sigma_m: 0.01,
            sigma_fraction: 0.002,
            min_range_m: 0.3,
            max_range_m: 60.0,
        }
    }
}

/// The internal sensors of the pressure housings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HousingConfig {
    /// Output rate, Hz. Default 1.
    pub rate_hz: f64,
    /// The housings, by name. Default `electronics`, `batteries` (the paper's two aluminium cylinders).
    pub housings: Vec<String>,
    /// Temperature when the housings were sealed, °C.
    pub initial_temperature_c: f64,
    /// Temperature the electronics settle at, °C.
    pub working_temperature_c: f64,
    /// Time constant of the warm-up, s.
    pub warmup_time_constant_s: f64,
    /// Pressure when sealed, Pa.
    pub sealed_pressure_pa: f64,
    /// Temperature noise σ, °C.
    pub temperature_sigma_c: f64,
    /// Pressure noise σ, Pa.
    pub pressure_sigma_pa: f64,
}

impl Default for HousingConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1.0,
            housings: vec!["electronics".into(), "batteries".into()],
            initial_temperature_c: 18.0,
            working_temperature_c: 32.0,
            warmup_time_constant_s: 1200.0,
            sealed_pressure_pa: 101_325.0,
            temperature_sigma_c: 0.1,
            pressure_sigma_pa: 30.0,
        }
    }
}

/// A fault injected at a chosen time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FaultConfig {
    /// Water enters a housing: the leak detector trips and the internal pressure starts rising.
    Leak {
        /// Dive-clock time, s.
        time_s: f64,
        /// Which housing.
        housing: String,
        /// Pressure rise, Pa/s, as water compresses the trapped air. Default 50.
        #[serde(default = "default_leak_rate")]
        pressure_rise_pa_per_s: f64,
    },
    /// A housing starts overheating.
    Overheat {
        /// Dive-clock time, s.
        time_s: f64,
        /// Which housing.
        housing: String,
        /// Temperature rise, °C/s. Default 0.05.
        #[serde(default = "default_overheat_rate")]
        rate_c_per_s: f64,
    },
    /// A sensor channel goes silent for a while.
    Silent {
        /// Dive-clock time, s.
        time_s: f64,
        /// The channel (`dvl`, `depth`, `heading`, `altitude`, `usbl`, `gps`, `surface_attitude`, `housing`,
        /// `image`).
        channel: String,
        /// How long, s.
        duration_s: f64,
    },
}

fn default_leak_rate() -> f64 {
    50.0
}
fn default_overheat_rate() -> f64 {
    0.05
}

/// Channels a [`FaultConfig::Silent`] may name.
pub const SILENCEABLE: &[&str] = &[
    "dvl",
    "depth",
    "heading",
    "altitude",
    "usbl",
    "gps",
    "surface_attitude",
    "housing",
    "image",
];

impl FaultConfig {
    /// When the fault starts, s.
    pub fn time_s(&self) -> f64 {
        match self {
            FaultConfig::Leak { time_s, .. }
            | FaultConfig::Overheat { time_s, .. }
            | FaultConfig::Silent { time_s, .. } => *time_s,
        }
    }
}

/// True when `channel` is silenced at `t` by one of `faults`.
pub fn silenced(faults: &[FaultConfig], channel: &str, t: Time) -> bool {
    faults.iter().any(|f| match f {
        FaultConfig::Silent {
            time_s,
            channel: c,
            duration_s,
        } => c == channel && t >= *time_s && t < time_s + duration_s,
        _ => false,
    })
}

/// The DVL.
#[derive(Debug, Clone)]
pub struct Dvl {
    cfg: DvlConfig,
    beams: [Vector3<f64>; 3],
    rng: ChaCha8Rng,
    /// The ranges' own stream, so adding them left the velocity noise of every seed as it was.
    range_rng: ChaCha8Rng,
}

impl Dvl {
    /// A DVL with its own random stream.
    pub fn new(cfg: DvlConfig, seed: u64) -> Self {
        let a = cfg.beam_angle_deg.to_radians();
        let beams = std::array::from_fn(|i| {
            let az = cfg.beam_azimuth_deg.to_radians() + i as f64 * 120f64.to_radians();
            Vector3::new(a.sin() * az.cos(), a.sin() * az.sin(), a.cos())
        });
        Self {
            cfg,
            beams,
            rng: stream(seed, "dvl"),
            range_rng: stream(seed, "dvl_range"),
        }
    }

    /// Unit beam directions in {V}.
    pub fn beams(&self) -> &[Vector3<f64>; 3] {
        &self.beams
    }

    /// One measurement: the velocity from the three beams' radial speeds, and each beam's slant range
    /// to the bottom (`None` for a beam whose bottom is nearer than the blanking or beyond the range).
    pub fn measure(&mut self, truth: &VehicleTruth, relief: &dyn Relief) -> DvlVelocity {
        let rot = truth.rotation();
        let hits: [Option<f64>; 3] = std::array::from_fn(|i| {
            ray_cast(
                relief,
                truth.position(),
                rot * self.beams[i],
                self.cfg.max_range_m + 1.0,
            )
            .filter(|r| *r >= self.cfg.min_range_m && *r <= self.cfg.max_range_m)
        });
        let lock = hits.iter().all(Option::is_some);
        // Draw the noise whether or not the bottom is seen, so losing lock does not shift later samples.
        let n: [f64; 3] = std::array::from_fn(|_| gauss(&mut self.rng));
        let nr: [f64; 3] = std::array::from_fn(|_| gauss(&mut self.range_rng));
        let beam_range_m = std::array::from_fn(|i| {
            hits[i].map(|r| {
                let s = self.cfg.range_sigma_m.hypot(self.cfg.range_sigma_fraction * r);
                (r + s * nr[i]).max(0.0)
            })
        });
        if !lock {
            let v = self.cfg.no_lock_variance;
            return DvlVelocity {
                time: truth.time,
                u: 0.0,
                v: 0.0,
                w: 0.0,
                covariance: types::cov3_diag([v.sqrt(); 3]),
                bottom_lock: false,
                beam_range_m,
            };
        }
        let vel = Vector3::new(truth.nu[0], truth.nu[1], truth.nu[2]);
        let b = Matrix3::from_rows(&[
            self.beams[0].transpose(),
            self.beams[1].transpose(),
            self.beams[2].transpose(),
        ]);
        let radial = b * vel;
        let mut measured = Vector3::zeros();
        let mut var = Vector3::zeros();
        for i in 0..3 {
            let s = self.beam_sigma(radial[i]);
            measured[i] = radial[i] + s * n[i];
            // The device knows only its measured radial speed, so its reported σ uses that.
            var[i] = self.beam_sigma(measured[i]).powi(2);
        }
        let binv = b.try_inverse().unwrap_or_else(Matrix3::identity);
        let v = binv * measured;
        let cov = binv * Matrix3::from_diagonal(&var) * binv.transpose();
        DvlVelocity {
            time: truth.time,
            u: v[0],
            v: v[1],
            w: v[2],
            covariance: types::matrix_to_cov3(&cov),
            bottom_lock: true,
            beam_range_m,
        }
    }

    fn beam_sigma(&self, radial: f64) -> f64 {
        self.cfg
            .beam_sigma_m_s
            .hypot(self.cfg.beam_sigma_fraction * radial)
    }
}

/// The pressure depth sensor.
#[derive(Debug, Clone)]
pub struct DepthSensor {
    cfg: DepthConfig,
    rng: ChaCha8Rng,
}

impl DepthSensor {
    /// A depth sensor with its own random stream.
    pub fn new(cfg: DepthConfig, seed: u64) -> Self {
        Self {
            cfg,
            rng: stream(seed, "depth"),
        }
    }

    /// One measurement.
    pub fn measure(&mut self, truth: &VehicleTruth) -> Depth {
        let depth_m = truth.eta[2] + self.cfg.bias_m + self.cfg.sigma_m * gauss(&mut self.rng);
        Depth {
            time: truth.time,
            depth_m,
            variance_m2: self.cfg.sigma_m.powi(2),
        }
    }
}

/// The FOG compass: white noise on top of a drift that grows linearly plus a random walk.
#[derive(Debug, Clone)]
pub struct Compass {
    cfg: CompassConfig,
    rng: ChaCha8Rng,
    walk_rad: f64,
    last_time: Option<Time>,
}

impl Compass {
    /// A compass with its own random stream.
    pub fn new(cfg: CompassConfig, seed: u64) -> Self {
        Self {
            cfg,
            rng: stream(seed, "heading"),
            walk_rad: 0.0,
            last_time: None,
        }
    }

    /// The drift (everything but the white noise) at the last measurement, rad.
    pub fn drift_rad(&self, t: Time) -> f64 {
        self.cfg.drift_deg_per_h.to_radians() / 3600.0 * t + self.walk_rad
    }

    /// One measurement.
    pub fn measure(&mut self, truth: &VehicleTruth) -> Heading {
        let dt = self.last_time.map_or(0.0, |l| (truth.time - l).max(0.0));
        self.last_time = Some(truth.time);
        let q = self.cfg.random_walk_deg_per_sqrt_h.to_radians() / 3600f64.sqrt();
        self.walk_rad += q * dt.sqrt() * gauss(&mut self.rng);
        let sigma = self.cfg.sigma_deg.to_radians();
        let yaw = truth.eta[5] + self.drift_rad(truth.time) + sigma * gauss(&mut self.rng);
        Heading {
            time: truth.time,
            yaw_rad: types::wrap_angle(yaw),
            variance_rad2: sigma * sigma,
        }
    }
}

/// The echosounder: the first return inside its beam cone.
#[derive(Debug, Clone)]
pub struct Echosounder {
    cfg: EchosounderConfig,
    rays: Vec<Vector3<f64>>,
    rng: ChaCha8Rng,
}

impl Echosounder {
    /// An echosounder with its own random stream.
    pub fn new(cfg: EchosounderConfig, seed: u64) -> Self {
        let half = cfg.beam_width_deg.to_radians() / 2.0;
        // The axis and two rings (half and full half-angle): the first echo comes from the nearest point in
        // the cone, which over a boulder is off the axis.
        let mut rays = vec![Vector3::z()];
        for (ring, n) in [(0.5, 6), (1.0, 12)] {
            for k in 0..n {
                let az = std::f64::consts::TAU * k as f64 / n as f64;
                let a = ring * half;
                rays.push(Vector3::new(a.sin() * az.cos(), a.sin() * az.sin(), a.cos()));
            }
        }
        Self {
            cfg,
            rays,
            rng: stream(seed, "altitude"),
        }
    }

    /// The true first-return range, if the bottom is within range.
    pub fn true_range(&self, truth: &VehicleTruth, relief: &dyn Relief) -> Option<f64> {
        let rot = truth.rotation();
        self.rays
            .iter()
            .filter_map(|d| ray_cast(relief, truth.position(), rot * d, self.cfg.max_range_m))
            .min_by(f64::total_cmp)
    }

    /// One measurement; `None` when nothing echoes within the working range.
    pub fn measure(&mut self, truth: &VehicleTruth, relief: &dyn Relief) -> Option<Altitude> {
        let n = gauss(&mut self.rng);
        let r = self.true_range(truth, relief)?;
        if r < self.cfg.min_range_m {
            return None;
        }
        let sigma = self.cfg.sigma_m.hypot(self.cfg.sigma_fraction * r);
        Some(Altitude {
            time: truth.time,
            altitude_m: r + sigma * n,
            variance_m2: sigma * sigma,
        })
    }
}

/// The housing sensors, with their faults.
#[derive(Debug, Clone)]
pub struct Housings {
    cfg: HousingConfig,
    rng: ChaCha8Rng,
}

impl Housings {
    /// The housing sensors with their own random stream.
    pub fn new(cfg: HousingConfig, seed: u64) -> Self {
        Self {
            cfg,
            rng: stream(seed, "housing"),
        }
    }

    /// One reading of every housing at time `t`.
    pub fn measure(&mut self, t: Time, faults: &[FaultConfig]) -> Vec<HousingStatus> {
        let c = &self.cfg;
        let mut out = Vec::with_capacity(c.housings.len());
        for name in &c.housings {
            let warm = 1.0 - (-t / c.warmup_time_constant_s.max(1e-9)).exp();
            let mut temp =
                c.initial_temperature_c + (c.working_temperature_c - c.initial_temperature_c) * warm;
            let mut leak = false;
            let mut extra_pa = 0.0;
            for f in faults {
                match f {
                    FaultConfig::Leak {
                        time_s,
                        housing,
                        pressure_rise_pa_per_s,
                    } if housing == name && t >= *time_s => {
                        leak = true;
                        extra_pa += pressure_rise_pa_per_s * (t - time_s);
                    }
                    FaultConfig::Overheat {
                        time_s,
                        housing,
                        rate_c_per_s,
                    } if housing == name && t >= *time_s => {
                        temp += rate_c_per_s * (t - time_s);
                    }
                    _ => {}
                }
            }
            // A sealed volume of air: p ∝ T (kelvin).
            let pressure =
                c.sealed_pressure_pa * (temp + 273.15) / (c.initial_temperature_c + 273.15) + extra_pa;
            out.push(HousingStatus {
                time: t,
                housing: name.clone(),
                leak,
                temperature_c: temp + c.temperature_sigma_c * gauss(&mut self.rng),
                pressure_pa: pressure + c.pressure_sigma_pa * gauss(&mut self.rng),
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::relief::FlatBottom;

    fn truth(u: f64, v: f64, w: f64) -> VehicleTruth {
        VehicleTruth {
            time: 1.0,
            eta: [0.0, 0.0, 20.0, 0.0, 0.0, 0.3],
            nu: [u, v, w, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn dvl_loses_lock_beyond_its_range() {
        let mut dvl = Dvl::new(DvlConfig::default(), 1);
        assert!(dvl.measure(&truth(0.2, 0.0, 0.0), &FlatBottom(21.0)).bottom_lock);
        assert!(!dvl.measure(&truth(0.2, 0.0, 0.0), &FlatBottom(40.0)).bottom_lock);
        assert!(!dvl.measure(&truth(0.2, 0.0, 0.0), &FlatBottom(20.1)).bottom_lock);
    }

    /// A ledge across the north axis: 21 m deep up to 0.2 m north, 21.5 m beyond.
    struct Ledge;
    impl Relief for Ledge {
        fn bottom_z(&self, x: f64, _: f64) -> f64 {
            if x < 0.2 { 21.0 } else { 21.5 }
        }
    }

    #[test]
    fn dvl_beam_ranges_see_a_ledge_ahead_and_carry_the_configured_noise() {
        let cfg = DvlConfig::default();
        let cos = cfg.beam_angle_deg.to_radians().cos();
        let mut dvl = Dvl::new(cfg.clone(), 3);
        let level = VehicleTruth {
            eta: [0.0, 0.0, 20.0, 0.0, 0.0, 0.0],
            ..truth(0.2, 0.0, 0.0)
        };
        // Beam 1 looks forward, past the ledge; beams 2 and 3 look back, before it.
        let (mut e, mut e2, n) = ([0.0; 3], [0.0; 3], 2000);
        for _ in 0..n {
            let m = dvl.measure(&level, &Ledge);
            for (b, want) in [1.5 / cos, 1.0 / cos, 1.0 / cos].into_iter().enumerate() {
                let d = m.beam_range_m[b].unwrap() - want;
                e[b] += d / n as f64;
                e2[b] += d * d / n as f64;
            }
        }
        for b in 0..3 {
            let want = cfg
                .range_sigma_m
                .hypot(cfg.range_sigma_fraction * [1.5, 1.0, 1.0][b] / cos);
            let sd = (e2[b] - e[b] * e[b]).sqrt();
            assert!(
                e[b].abs() < 4.0 * want / (n as f64).sqrt(),
                "beam {b}: bias {}",
                e[b]
            );
            assert!((sd / want - 1.0).abs() < 0.1, "beam {b}: σ {sd} vs {want}");
        }
        // No bottom within the range (or inside the blanking): no range, and no lock.
        let m = dvl.measure(&level, &FlatBottom(40.0));
        assert_eq!((m.bottom_lock, m.beam_range_m), (false, [None; 3]));
        assert_eq!(dvl.measure(&level, &FlatBottom(20.1)).beam_range_m, [None; 3]);
    }

    #[test]
    fn dvl_covariance_is_correlated_through_the_beams() {
        let mut dvl = Dvl::new(DvlConfig::default(), 1);
        let m = dvl.measure(&truth(0.3, 0.1, 0.0), &FlatBottom(21.0));
        let c = types::cov3_to_matrix(&m.covariance);
        assert!(c[(0, 1)].abs() > 1e-3 * c[(0, 0)], "{c}");
        assert!(
            c[(0, 0)] > c[(2, 2)],
            "horizontal is worse than vertical with 25° beams"
        );
    }
}
