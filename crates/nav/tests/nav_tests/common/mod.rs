//! A self-contained synthetic dive for the navigation tests: a lawnmower over a flat bottom at 25 m,
//! driven by a simple heading/speed controller with a wandering sway current, observed by a 3-beam DVL
//! (correlated covariance from the beam geometry), a pressure sensor, a compass and a USBL whose fixes
//! come back 0.5–1.2 s after their ping, some of them gross outliers. Every noise is drawn from exactly
//! the covariance its message reports, so a correct filter must be consistent on it.
#![allow(dead_code)]

use nalgebra::{Matrix3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use types::{Depth, DvlVelocity, Heading, Message, TruthPose, VehicleFix, matrix_to_cov3, wrap_angle};

#[derive(Debug, Clone)]
pub struct SynthConfig {
    pub seed: u64,
    pub duration_s: f64,
    /// Fraction of USBL fixes replaced by gross outliers (5–25 m off).
    pub outlier_fraction: f64,
    /// DVL loses bottom lock over [start, start + length), s.
    pub bottom_lock_loss: Option<(f64, f64)>,
    pub fix_period_s: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            duration_s: 900.0,
            outlier_fraction: 0.03,
            bottom_lock_loss: None,
            fix_period_s: 2.0,
        }
    }
}

pub struct SynthDive {
    /// In arrival order.
    pub messages: Vec<Message>,
    pub truth: Vec<TruthPose>,
    /// Every fix sent, with whether it is a gross outlier.
    pub fixes: Vec<(VehicleFix, bool)>,
}

fn sample_cov(rng: &mut ChaCha8Rng, cov: &Matrix3<f64>) -> Vector3<f64> {
    let l = cov.cholesky().expect("SPD").l();
    let n = Vector3::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal));
    l * n
}

/// Covariance of (u, v, w) from three beams tilted 25° with uneven azimuths, σ per beam.
fn dvl_covariance(sigma_beam: f64) -> Matrix3<f64> {
    let tilt = 25f64.to_radians();
    let az = [45f64, 160.0, 280.0].map(f64::to_radians);
    let a = Matrix3::from_fn(|i, j| {
        let b = [tilt.sin() * az[i].cos(), tilt.sin() * az[i].sin(), tilt.cos()];
        b[j]
    });
    (a.transpose() * a).try_inverse().unwrap() * sigma_beam * sigma_beam
}

pub fn generate(cfg: &SynthConfig) -> SynthDive {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    // Outliers draw from their own stream so that changing their fraction changes nothing else.
    let mut out_rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x05ee_d0f0_u64);
    let std = Normal::new(0.0, 1.0).unwrap();
    let dt = 0.02;
    let depth0 = 25.0;
    // Lawnmower: legs of 20 m along north, 2 m apart.
    let mut waypoints = Vec::new();
    for k in 0..40 {
        let e = 2.0 * k as f64;
        if k % 2 == 0 {
            waypoints.push((0.0, e));
            waypoints.push((20.0, e));
        } else {
            waypoints.push((20.0, e));
            waypoints.push((0.0, e));
        }
    }
    let mut wp = 1;
    let (mut x, mut y, mut z, mut yaw) = (0.0, 0.0, depth0, 0.0f64);
    let (mut u, mut v, mut w, mut r) = (0.0, 0.0, 0.0, 0.0);
    let mut sway_current = 0.0;
    let mut heave_dist = 0.0;
    let dvl_cov = dvl_covariance(0.006);
    let depth_sigma = 0.03;
    let heading_sigma = 0.5f64.to_radians();
    let boat = Vector3::new(30.0, -10.0, 0.5);

    let mut messages: Vec<(f64, Message)> = Vec::new();
    let mut truth = Vec::new();
    let mut fixes = Vec::new();
    let steps = (cfg.duration_s / dt).round() as usize;
    let every = |i: usize, hz: f64| i.is_multiple_of((1.0 / (hz * dt)).round() as usize);
    for i in 0..=steps {
        let t = i as f64 * dt;
        if every(i, 10.0) {
            truth.push(TruthPose {
                time: t,
                x,
                y,
                z,
                roll: 0.0,
                pitch: 0.0,
                yaw,
                u,
                v,
                w,
                r,
            });
        }
        // Sensors at their rates, on this step's true state.
        if every(i, 5.0) && i > 0 {
            let lock = !cfg.bottom_lock_loss.is_some_and(|(s, l)| t >= s && t < s + l);
            let n = sample_cov(&mut rng, &dvl_cov);
            let (mu, mv, mw) = if lock {
                (u + n[0], v + n[1], w + n[2])
            } else {
                (0.0, 0.0, 0.0)
            };
            messages.push((
                t,
                Message::Dvl(DvlVelocity {
                    time: t,
                    u: mu,
                    v: mv,
                    w: mw,
                    covariance: matrix_to_cov3(&dvl_cov),
                    bottom_lock: lock,
                    beam_range_m: [None; 3],
                }),
            ));
        }
        if every(i, 10.0) && i > 0 {
            messages.push((
                t,
                Message::Depth(Depth {
                    time: t,
                    depth_m: z + depth_sigma * std.sample(&mut rng),
                    variance_m2: depth_sigma.powi(2),
                }),
            ));
            messages.push((
                t,
                Message::Heading(Heading {
                    time: t,
                    yaw_rad: wrap_angle(yaw + heading_sigma * std.sample(&mut rng)),
                    variance_rad2: heading_sigma.powi(2),
                }),
            ));
        }
        if every(i, 1.0 / cfg.fix_period_s) {
            let p = Vector3::new(x, y, z);
            let d = p - boat;
            let rho = d.norm();
            let h = (d.x * d.x + d.y * d.y).sqrt();
            let (be, el) = (d.y.atan2(d.x), d.z.atan2(h));
            // Spherical → Cartesian Jacobian at (ρ, β, ε).
            let j = Matrix3::new(
                el.cos() * be.cos(),
                -rho * el.cos() * be.sin(),
                -rho * el.sin() * be.cos(),
                el.cos() * be.sin(),
                rho * el.cos() * be.cos(),
                -rho * el.sin() * be.sin(),
                el.sin(),
                0.0,
                rho * el.cos(),
            );
            let s = Matrix3::from_diagonal(&Vector3::new(
                0.15f64.powi(2),
                1f64.to_radians().powi(2),
                1f64.to_radians().powi(2),
            ));
            let cov = j * s * j.transpose();
            let mut meas = p + sample_cov(&mut rng, &cov);
            let outlier = out_rng.random::<f64>() < cfg.outlier_fraction;
            let (mag, dir): (f64, f64) = (
                out_rng.random_range(5.0..25.0),
                out_rng.random_range(0.0..std::f64::consts::TAU),
            );
            if outlier {
                meas += Vector3::new(mag * dir.cos(), mag * dir.sin(), 0.3 * mag * (dir * 3.0).sin());
            }
            let fix = VehicleFix {
                time: t,
                x: meas.x,
                y: meas.y,
                z: meas.z,
                covariance: matrix_to_cov3(&cov),
            };
            let arrival = t + 2.0 * rho / 1500.0 + 0.45 + 0.7 * rng.random::<f64>();
            messages.push((arrival, Message::VehicleFix(fix.clone())));
            fixes.push((fix, outlier));
        }

        // Guidance and dynamics.
        let (tx, ty) = waypoints[wp.min(waypoints.len() - 1)];
        let (ex, ey) = (tx - x, ty - y);
        if (ex * ex + ey * ey).sqrt() < 0.5 && wp + 1 < waypoints.len() {
            wp += 1;
        }
        let err = wrap_angle(ey.atan2(ex) - yaw);
        let r_cmd = (0.6 * err).clamp(-0.15, 0.15);
        let u_cmd = 0.3 * err.cos().max(0.15);
        let a_r = ((r_cmd - r) / 2.0).clamp(-0.05, 0.05);
        let a_u = ((u_cmd - u) / 4.0).clamp(-0.05, 0.05);
        // A wandering sway (current, tether) and heave disturbance: Ornstein–Uhlenbeck.
        sway_current += -sway_current / 30.0 * dt + 0.004 * dt.sqrt() * std.sample(&mut rng);
        heave_dist += -heave_dist / 20.0 * dt + 0.002 * dt.sqrt() * std.sample(&mut rng);
        let a_v = (sway_current - v) / 5.0;
        let a_w = (0.1 * (depth0 - z) + heave_dist - w) / 5.0;
        x += (u * yaw.cos() - v * yaw.sin()) * dt;
        y += (u * yaw.sin() + v * yaw.cos()) * dt;
        z += w * dt;
        yaw = wrap_angle(yaw + r * dt);
        u += a_u * dt;
        v += a_v * dt;
        w += a_w * dt;
        r += a_r * dt;
    }
    messages.sort_by(|a, b| a.0.total_cmp(&b.0));
    SynthDive {
        messages: messages.into_iter().map(|(_, m)| m).collect(),
        truth,
        fixes,
    }
}

/// Output times at `hz` over the dive.
pub fn grid(duration_s: f64, hz: f64) -> Vec<f64> {
    (0..=(duration_s * hz) as usize).map(|i| i as f64 / hz).collect()
}
