//! The anchored boat that carries the surface unit (paper §2.2, §6): slow drift inside its watch circle,
//! weather-vaning into the wind, and rolling, pitching, yawing and heaving with the sea state.
//!
//! Key decision: the boat's motion is a closed-form function of time (sums of sinusoids), not an integrated
//! state, because the USBL model must evaluate the transceiver's pose at the exact ping and reply instants,
//! which fall between simulation ticks. The wave motion is a random-phase discretisation of a
//! Pierson–Moskowitz spectrum (frequencies jittered inside their bins so the record does not repeat), scaled
//! so that each degree of freedom has the configured significant amplitude (= 2σ).

use nalgebra::{Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use types::{Time, TruthPose};

/// The sea state as felt by the surface-unit frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SeaStateConfig {
    /// Significant roll amplitude (2σ), degrees.
    pub roll_deg: f64,
    /// Significant pitch amplitude (2σ), degrees.
    pub pitch_deg: f64,
    /// Significant yaw oscillation (2σ) about the weather-vane heading, degrees.
    pub yaw_deg: f64,
    /// Significant heave amplitude (2σ), m.
    pub heave_m: f64,
    /// Peak period of the wave spectrum, s (a small boat in a reservoir chop: 2–4 s).
    pub peak_period_s: f64,
    /// Number of sinusoids per degree of freedom.
    pub components: u32,
}

impl Default for SeaStateConfig {
    fn default() -> Self {
        Self {
            roll_deg: 2.0,
            pitch_deg: 1.0,
            yaw_deg: 1.0,
            heave_m: 0.05,
            peak_period_s: 3.0,
            components: 24,
        }
    }
}

impl SeaStateConfig {
    /// Flat calm: the boat does not rotate.
    pub fn calm() -> Self {
        Self {
            roll_deg: 0.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
            heave_m: 0.0,
            ..Self::default()
        }
    }
}

/// The boat at anchor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoatConfig {
    /// Anchor position in {W} (north, east), m.
    pub anchor_ne_m: [f64; 2],
    /// Radius of the watch circle the boat swings in, m (several anchors keep it small, paper §6).
    pub watch_circle_m: f64,
    /// Period of the slow drift around the circle, s.
    pub drift_period_s: f64,
    /// Direction the wind blows from, degrees clockwise from north; the bow points into it.
    pub wind_from_deg: f64,
    /// How far the wind direction wanders either side of its mean, degrees.
    pub wind_wander_deg: f64,
    /// Position of the surface-unit frame origin (the DGPS antenna) in the boat frame (x bow, y starboard,
    /// z down) relative to the boat's centre of rotation at the waterline, m. The paper's unit was lashed on
    /// the port quarter.
    pub surface_unit_mount_m: [f64; 3],
    /// The waves.
    pub sea: SeaStateConfig,
}

impl Default for BoatConfig {
    fn default() -> Self {
        Self {
            anchor_ne_m: [0.0, 0.0],
            watch_circle_m: 1.0,
            drift_period_s: 180.0,
            wind_from_deg: 300.0,
            wind_wander_deg: 20.0,
            surface_unit_mount_m: [-2.0, -0.8, -1.2],
            sea: SeaStateConfig::default(),
        }
    }
}

/// A sum of sinusoids: `Σ aᵢ sin(ωᵢ t + φᵢ)`.
#[derive(Debug, Clone, PartialEq)]
struct WaveSum {
    parts: Vec<(f64, f64, f64)>,
}

impl WaveSum {
    /// A random-phase Pierson–Moskowitz record with standard deviation `sigma`.
    fn pierson_moskowitz(sigma: f64, peak_period_s: f64, n: u32, rng: &mut ChaCha8Rng) -> Self {
        let n = n.max(1) as usize;
        let wp = TAU / peak_period_s;
        let (lo, hi) = (0.6 * wp, 3.0 * wp);
        let dw = (hi - lo) / n as f64;
        let mut parts: Vec<(f64, f64, f64)> = (0..n)
            .map(|i| {
                let w = lo + (i as f64 + rng.random::<f64>()) * dw;
                let s = w.powi(-5) * (-1.25 * (wp / w).powi(4)).exp();
                ((s * dw).sqrt(), w, rng.random::<f64>() * TAU)
            })
            .collect();
        // Scale so that Σ a²/2 = σ².
        let var: f64 = parts.iter().map(|p| p.0 * p.0 / 2.0).sum();
        let k = if var > 0.0 { sigma / var.sqrt() } else { 0.0 };
        for p in &mut parts {
            p.0 *= k;
        }
        Self { parts }
    }

    fn at(&self, t: f64) -> f64 {
        self.parts.iter().map(|&(a, w, p)| a * (w * t + p).sin()).sum()
    }
}

/// Pose of the surface-unit frame at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramePose {
    /// Origin (the DGPS antenna) in {W}, m.
    pub position: Vector3<f64>,
    /// Roll, pitch, yaw (ZYX), rad.
    pub euler: [f64; 3],
}

impl FramePose {
    /// Rotation frame → {W}.
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_euler_angles(self.euler[0], self.euler[1], self.euler[2])
    }
}

/// The boat: a closed-form function of time.
#[derive(Debug, Clone)]
pub struct Boat {
    cfg: BoatConfig,
    roll: WaveSum,
    pitch: WaveSum,
    yaw: WaveSum,
    heave: WaveSum,
    phases: [f64; 3],
}

impl Boat {
    /// A boat whose waves and drift are drawn from `seed`.
    pub fn new(cfg: BoatConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = &cfg.sea;
        let n = s.components;
        let roll = WaveSum::pierson_moskowitz(s.roll_deg.to_radians() / 2.0, s.peak_period_s, n, &mut rng);
        let pitch = WaveSum::pierson_moskowitz(s.pitch_deg.to_radians() / 2.0, s.peak_period_s, n, &mut rng);
        let yaw =
            WaveSum::pierson_moskowitz(s.yaw_deg.to_radians() / 2.0, 2.0 * s.peak_period_s, n, &mut rng);
        let heave = WaveSum::pierson_moskowitz(s.heave_m / 2.0, s.peak_period_s, n, &mut rng);
        let phases = [
            rng.random::<f64>() * TAU,
            rng.random::<f64>() * TAU,
            rng.random::<f64>() * TAU,
        ];
        Self {
            cfg,
            roll,
            pitch,
            yaw,
            heave,
            phases,
        }
    }

    /// Pose of the boat's centre of rotation at the waterline: position and (roll, pitch, yaw).
    fn hull(&self, t: f64) -> (Vector3<f64>, [f64; 3]) {
        let c = &self.cfg;
        let p = c.drift_period_s.max(1.0);
        let wander = c.wind_wander_deg.to_radians()
            * (0.7 * (TAU * t / p + self.phases[0]).sin()
                + 0.3 * (TAU * t / (2.7 * p) + self.phases[1]).sin());
        let wind_from = c.wind_from_deg.to_radians() + wander;
        // The boat lies downwind of the anchor, at a radius that breathes with the gusts.
        let radius = c.watch_circle_m * (0.75 + 0.25 * (TAU * t / (0.63 * p) + self.phases[2]).sin());
        let to = wind_from + PI;
        let pos = Vector3::new(
            c.anchor_ne_m[0] + radius * to.cos(),
            c.anchor_ne_m[1] + radius * to.sin(),
            self.heave.at(t),
        );
        (
            pos,
            [
                self.roll.at(t),
                self.pitch.at(t),
                types::wrap_angle(wind_from + self.yaw.at(t)),
            ],
        )
    }

    /// Pose of the surface-unit frame at time `t`.
    pub fn frame(&self, t: f64) -> FramePose {
        let (p, e) = self.hull(t);
        let r = Rotation3::from_euler_angles(e[0], e[1], e[2]);
        FramePose {
            position: p + r * Vector3::from(self.cfg.surface_unit_mount_m),
            euler: e,
        }
    }

    /// Ground truth of the surface-unit frame, with body velocities by central differences of the closed form.
    pub fn truth(&self, t: Time) -> TruthPose {
        let h = 1e-3;
        let f = self.frame(t);
        let (a, b) = (self.frame(t - h), self.frame(t + h));
        let vel = f.rotation().inverse() * ((b.position - a.position) / (2.0 * h));
        let r = types::wrap_angle(b.euler[2] - a.euler[2]) / (2.0 * h);
        TruthPose {
            time: t,
            x: f.position[0],
            y: f.position[1],
            z: f.position[2],
            roll: f.euler[0],
            pitch: f.euler[1],
            yaw: f.euler[2],
            u: vel[0],
            v: vel[1],
            w: vel[2],
            r,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &BoatConfig {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roll_has_its_significant_amplitude_and_the_boat_stays_in_its_circle() {
        let boat = Boat::new(BoatConfig::default(), 7);
        let n = 20000;
        let rolls: Vec<f64> = (0..n).map(|i| boat.frame(i as f64 * 0.1).euler[0]).collect();
        let sd = (rolls.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
        assert!(
            (2.0 * sd - 2f64.to_radians()).abs() < 0.15 * 2f64.to_radians(),
            "roll 2σ = {}°",
            2.0 * sd.to_degrees()
        );
        for i in 0..2000 {
            let (p, _) = boat.hull(i as f64);
            assert!(p[0].hypot(p[1]) <= 1.0 + 1e-9);
        }
    }
}
