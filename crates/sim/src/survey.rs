//! The kinematic survey flyer: until the control stack closes the loop on [`crate::vehicle::Vehicle`], the
//! vehicle flies a prescribed lawnmower along truth (issue 3, item 6).
//!
//! The horizontal path is a closed form of time (lanes joined by semicircular turns, a trapezoidal speed
//! profile that eases in and out of every leg, the pattern flown forth and back for as long as the dive
//! lasts); the vertical is a first-order follower of the target depth, because in altitude mode that target
//! comes from the rocky relief and a real vehicle cannot follow every ledge. Roll and pitch wobble by a
//! fraction of a degree, as a passively stable frame does.

use crate::Relief;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// How the vehicle's heading is chosen along the survey.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum YawMode {
    /// The bow points along the path (an AUV lawnmower: images rotate 180° between lanes).
    AlongTrack,
    /// The heading stays at the lane direction and the vehicle crabs through the turns (KeepHeading, as the
    /// paper's operators flew at Mequinenza).
    Fixed,
}

/// A lawnmower survey.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurveyConfig {
    /// Centre of the surveyed rectangle in {W} (north, east), m.
    pub center_ne_m: [f64; 2],
    /// Length of the lanes, m.
    pub length_m: f64,
    /// Width across the lanes, m.
    pub width_m: f64,
    /// Distance between lanes, m.
    pub lane_spacing_m: f64,
    /// Direction of the first lane, degrees clockwise from north.
    pub heading_deg: f64,
    /// Altitude above the bottom to keep, m (altitude mode); ignored when `depth_m` is set.
    pub altitude_m: f64,
    /// Depth to keep, m (depth mode), instead of an altitude.
    pub depth_m: Option<f64>,
    /// Cruise speed along the path, m/s.
    pub speed_m_s: f64,
    /// Acceleration at the start and end of each leg, m/s².
    pub acceleration_m_s2: f64,
    /// Heading mode.
    pub yaw_mode: YawMode,
    /// Time constant of the depth follower, s.
    pub depth_time_constant_s: f64,
    /// Largest vertical speed, m/s.
    pub max_vertical_speed_m_s: f64,
    /// Radius over which the bottom is averaged to give the altitude-mode target, m.
    pub bottom_smoothing_m: f64,
    /// Amplitude of the passive roll / pitch wobble, degrees.
    pub wobble_deg: f64,
}

impl Default for SurveyConfig {
    fn default() -> Self {
        Self {
            center_ne_m: [0.0, 0.0],
            length_m: 6.0,
            width_m: 3.0,
            lane_spacing_m: 0.5,
            heading_deg: 0.0,
            altitude_m: 0.7,
            depth_m: None,
            speed_m_s: 0.15,
            acceleration_m_s2: 0.05,
            yaw_mode: YawMode::Fixed,
            depth_time_constant_s: 2.0,
            max_vertical_speed_m_s: 0.2,
            bottom_smoothing_m: 0.4,
            wobble_deg: 0.5,
        }
    }
}

impl SurveyConfig {
    /// Checks the parameters, naming the first bad field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let pos = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err((name.to_string(), "must be positive".to_string()))
            }
        };
        pos("length_m", self.length_m)?;
        pos("lane_spacing_m", self.lane_spacing_m)?;
        pos("speed_m_s", self.speed_m_s)?;
        pos("acceleration_m_s2", self.acceleration_m_s2)?;
        pos("depth_time_constant_s", self.depth_time_constant_s)?;
        pos("max_vertical_speed_m_s", self.max_vertical_speed_m_s)?;
        if !crate::non_negative(self.width_m) {
            return Err(("width_m".into(), "must be non-negative".into()));
        }
        if self.depth_m.is_none() {
            pos("altitude_m", self.altitude_m)?;
        }
        if !crate::non_negative(self.bottom_smoothing_m) || !crate::non_negative(self.wobble_deg) {
            return Err(("bottom_smoothing_m".into(), "must be non-negative".into()));
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy)]
enum Segment {
    Line {
        a: [f64; 2],
        b: [f64; 2],
    },
    Arc {
        c: [f64; 2],
        r: f64,
        start: f64,
        sweep: f64,
    },
}

impl Segment {
    fn length(&self) -> f64 {
        match *self {
            Segment::Line { a, b } => (b[0] - a[0]).hypot(b[1] - a[1]),
            Segment::Arc { r, sweep, .. } => r * sweep.abs(),
        }
    }

    /// Point and unit tangent at arc length `s` from the segment's start.
    fn at(&self, s: f64) -> ([f64; 2], f64) {
        match *self {
            Segment::Line { a, b } => {
                let l = self.length().max(1e-12);
                let f = s / l;
                (
                    [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])],
                    (b[1] - a[1]).atan2(b[0] - a[0]),
                )
            }
            Segment::Arc { c, r, start, sweep } => {
                let ang = start + sweep.signum() * s / r;
                let tangent = ang + sweep.signum() * FRAC_PI_2;
                ([c[0] + r * ang.cos(), c[1] + r * ang.sin()], tangent)
            }
        }
    }
}

/// The horizontal lawnmower path and its timing.
#[derive(Debug, Clone)]
struct Path {
    segments: Vec<Segment>,
    starts: Vec<f64>,
    length: f64,
}

impl Path {
    fn lawnmower(c: &SurveyConfig) -> Self {
        let h = c.heading_deg.to_radians();
        let along = [h.cos(), h.sin()];
        let across = [-h.sin(), h.cos()];
        let lanes = ((c.width_m / c.lane_spacing_m).floor() as usize + 1).max(1);
        let w = (lanes - 1) as f64 * c.lane_spacing_m;
        let pt = |a: f64, x: f64| {
            [
                c.center_ne_m[0] + a * along[0] + x * across[0],
                c.center_ne_m[1] + a * along[1] + x * across[1],
            ]
        };
        let half = c.length_m / 2.0;
        let r = c.lane_spacing_m / 2.0;
        let mut segments = Vec::new();
        for i in 0..lanes {
            let x = -w / 2.0 + i as f64 * c.lane_spacing_m;
            let dir = if i % 2 == 0 { 1.0 } else { -1.0 };
            segments.push(Segment::Line {
                a: pt(-dir * half, x),
                b: pt(dir * half, x),
            });
            if i + 1 < lanes {
                // Semicircle beyond the lane end, from lane x to lane x + spacing, turning towards +across.
                let centre = pt(dir * half, x + r);
                let start = (-across[1]).atan2(-across[0]);
                // Turning from heading `dir·along` towards +across is clockwise (positive) in NED when dir > 0.
                segments.push(Segment::Arc {
                    c: centre,
                    r,
                    start,
                    sweep: dir * PI,
                });
            }
        }
        let mut starts = Vec::with_capacity(segments.len());
        let mut length = 0.0;
        for s in &segments {
            starts.push(length);
            length += s.length();
        }
        Self {
            segments,
            starts,
            length,
        }
    }

    fn at(&self, s: f64) -> ([f64; 2], f64) {
        let s = s.clamp(0.0, self.length);
        let i = self.starts.partition_point(|&st| st <= s).saturating_sub(1);
        self.segments[i].at(s - self.starts[i])
    }
}

/// Distance along a leg of length `l` after time `t` with a trapezoidal speed profile; also its duration.
fn trapezoid(l: f64, v: f64, a: f64, t: f64) -> (f64, f64) {
    let ta = v / a;
    let (ta, v) = if a * ta * ta > l {
        ((l / a).sqrt(), (l * a).sqrt())
    } else {
        (ta, v)
    };
    let cruise = (l - a * ta * ta) / v;
    let total = 2.0 * ta + cruise;
    let t = t.clamp(0.0, total);
    let s = if t < ta {
        0.5 * a * t * t
    } else if t < ta + cruise {
        0.5 * a * ta * ta + v * (t - ta)
    } else {
        let d = total - t;
        l - 0.5 * a * d * d
    };
    (s, total)
}

/// Pose and velocity produced by the flyer at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlyerState {
    /// η = (x, y, z, φ, θ, ψ).
    pub eta: [f64; 6],
    /// ν = (u, v, w, p, q, r), body frame.
    pub nu: [f64; 6],
}

/// The survey flyer.
#[derive(Debug, Clone)]
pub struct SurveyFlyer {
    cfg: SurveyConfig,
    path: Path,
    leg_time: f64,
    spin_time: f64,
    z: f64,
    phases: [f64; 2],
}

const SPIN_RATE: f64 = 0.3;

impl SurveyFlyer {
    /// A flyer for `cfg` (validated), starting at the first lane on its target depth.
    pub fn new(cfg: SurveyConfig, relief: &dyn Relief, seed: u64) -> Self {
        let path = Path::lawnmower(&cfg);
        let (_, leg_time) = trapezoid(path.length, cfg.speed_m_s, cfg.acceleration_m_s2, 0.0);
        let spin_time = if cfg.yaw_mode == YawMode::AlongTrack {
            PI / SPIN_RATE
        } else {
            0.0
        };
        let phases = [
            (seed % 1000) as f64 * 0.001 * TAU,
            (seed % 777) as f64 / 777.0 * TAU,
        ];
        let mut f = Self {
            cfg,
            path,
            leg_time,
            spin_time,
            z: 0.0,
            phases,
        };
        let (p, _) = f.horizontal(0.0);
        f.z = f.target_z(p, relief);
        f
    }

    /// Horizontal position and yaw at time `t`.
    fn horizontal(&self, t: f64) -> ([f64; 2], f64) {
        let cycle = self.leg_time + self.spin_time;
        let k = (t / cycle).floor().max(0.0);
        let tl = t - k * cycle;
        let forward = (k as u64).is_multiple_of(2);
        let (s, _) = trapezoid(
            self.path.length,
            self.cfg.speed_m_s,
            self.cfg.acceleration_m_s2,
            tl,
        );
        let s_path = if forward { s } else { self.path.length - s };
        let (p, tangent) = self.path.at(s_path);
        let yaw = match self.cfg.yaw_mode {
            YawMode::Fixed => self.cfg.heading_deg.to_radians(),
            YawMode::AlongTrack => {
                let base = if forward { tangent } else { tangent + PI };
                if tl > self.leg_time {
                    // Spin in place at the end of the leg towards the reversed heading.
                    base + SPIN_RATE * (tl - self.leg_time)
                } else {
                    base
                }
            }
        };
        (p, types::wrap_angle(yaw))
    }

    fn target_z(&self, p: [f64; 2], relief: &dyn Relief) -> f64 {
        if let Some(d) = self.cfg.depth_m {
            return d;
        }
        let r = self.cfg.bottom_smoothing_m;
        let mut sum = relief.bottom_z(p[0], p[1]);
        let n = 8;
        for i in 0..n {
            let a = TAU * i as f64 / n as f64;
            sum += relief.bottom_z(p[0] + r * a.cos(), p[1] + r * a.sin());
        }
        sum / (n + 1) as f64 - self.cfg.altitude_m
    }

    /// Advances the depth follower to time `t` (by `dt`) and returns the state at `t`.
    pub fn advance(&mut self, t: f64, dt: f64, relief: &dyn Relief) -> FlyerState {
        let (p, _) = self.horizontal(t);
        let target = self.target_z(p, relief);
        let vmax = self.cfg.max_vertical_speed_m_s;
        let zdot = if dt > 0.0 {
            ((target - self.z) / self.cfg.depth_time_constant_s).clamp(-vmax, vmax)
        } else {
            0.0
        };
        self.z += zdot * dt;
        self.state(t, zdot)
    }

    /// The state at `t` with the present depth and vertical speed `zdot`.
    fn state(&self, t: f64, zdot: f64) -> FlyerState {
        let h = 1e-3;
        let (p, yaw) = self.horizontal(t);
        let (pa, ya) = self.horizontal(t - h);
        let (pb, yb) = self.horizontal(t + h);
        let vn = (pb[0] - pa[0]) / (2.0 * h);
        let ve = (pb[1] - pa[1]) / (2.0 * h);
        let yaw_rate = types::wrap_angle(yb - ya) / (2.0 * h);
        let amp = self.cfg.wobble_deg.to_radians();
        let (w1, w2) = (TAU / 2.3, TAU / 2.9);
        let roll = amp * (w1 * t + self.phases[0]).sin();
        let pitch = amp * (w2 * t + self.phases[1]).sin();
        let droll = amp * w1 * (w1 * t + self.phases[0]).cos();
        let dpitch = amp * w2 * (w2 * t + self.phases[1]).cos();
        let rot = nalgebra::Rotation3::from_euler_angles(roll, pitch, yaw);
        let body = rot.inverse() * nalgebra::Vector3::new(vn, ve, zdot);
        // Body rates from Euler rates (inverse of Fossen eq. 2.41).
        let (sphi, cphi) = roll.sin_cos();
        let (sth, cth) = pitch.sin_cos();
        let pr = droll - sth * yaw_rate;
        let qr = cphi * dpitch + sphi * cth * yaw_rate;
        let rr = -sphi * dpitch + cphi * cth * yaw_rate;
        FlyerState {
            eta: [p[0], p[1], self.z, roll, pitch, yaw],
            nu: [body[0], body[1], body[2], pr, qr, rr],
        }
    }

    /// Duration of one pass over the whole pattern, s.
    pub fn pass_duration_s(&self) -> f64 {
        self.leg_time
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Flat(f64);
    impl Relief for Flat {
        fn bottom_z(&self, _: f64, _: f64) -> f64 {
            self.0
        }
    }

    #[test]
    fn the_lawnmower_covers_the_rectangle_and_is_continuous() {
        let cfg = SurveyConfig::default();
        let path = Path::lawnmower(&cfg);
        let mut prev = path.at(0.0).0;
        let mut max_n: f64 = 0.0;
        let mut max_e: f64 = 0.0;
        let n = 20000;
        for i in 1..=n {
            let (p, _) = path.at(path.length * i as f64 / n as f64);
            assert!((p[0] - prev[0]).hypot(p[1] - prev[1]) < 2.0 * path.length / n as f64 + 1e-9);
            prev = p;
            max_n = max_n.max(p[0].abs());
            max_e = max_e.max(p[1].abs());
        }
        assert!((max_e - 1.5).abs() < 1e-6, "{max_e}");
        assert!((3.0..=3.0 + 0.25 + 1e-6).contains(&max_n), "{max_n}");
    }

    #[test]
    fn body_velocity_matches_the_speed_and_altitude_is_held() {
        let cfg = SurveyConfig::default();
        let relief = Flat(25.0);
        let mut f = SurveyFlyer::new(cfg.clone(), &relief, 1);
        let dt = 0.01;
        for i in 0..6000 {
            let s = f.advance(i as f64 * dt, dt, &relief);
            let speed = s.nu[0].hypot(s.nu[1]);
            assert!(speed <= cfg.speed_m_s + 1e-6, "{speed}");
            assert!((s.eta[2] - (25.0 - cfg.altitude_m)).abs() < 1e-9);
            if i == 3000 {
                assert!((speed - cfg.speed_m_s).abs() < 1e-3, "cruise {speed}");
            }
        }
    }
}
