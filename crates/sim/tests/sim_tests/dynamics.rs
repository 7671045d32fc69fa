//! Vehicle dynamics against closed-form balances: terminal velocities where thrust equals damping, rising
//! with zero thrust because of the positive buoyancy, drifting with the current, the thrusters' lag and
//! saturation, and roll/pitch passively stable.

use inspecsub_sim as sim;
use sim::{Vehicle, VehicleConfig, VehicleState};

fn run(v: &mut Vehicle, sp: [f64; 6], seconds: f64) {
    for _ in 0..(seconds / 0.1) as usize {
        v.step(&sp, 0.1);
    }
}

/// Speed at which thrust `f` balances linear + quadratic damping.
fn terminal(f: f64, lin: f64, quad: f64) -> f64 {
    let s = f.signum();
    let f = f.abs();
    s * (-lin + (lin * lin + 4.0 * quad * f).sqrt()) / (2.0 * quad)
}

/// A neutrally buoyant vehicle, so horizontal tests are not disturbed by rising.
fn neutral() -> VehicleConfig {
    VehicleConfig {
        net_buoyancy_n: 0.0,
        current_ned_m_s: [0.0; 3],
        ..VehicleConfig::default()
    }
}

#[test]
fn full_surge_reaches_the_speed_where_thrust_equals_damping() {
    let cfg = neutral();
    let mut v = Vehicle::new(cfg.clone(), VehicleState::at_rest([0.0, 0.0, 20.0], 0.3));
    run(&mut v, [1.0, 1.0, 1.0, 1.0, 0.0, 0.0], 90.0);
    let f = 4.0 * cfg.max_thrust_n * std::f64::consts::FRAC_1_SQRT_2;
    let want = terminal(f, cfg.linear_damping[0], cfg.quadratic_damping[0]);
    let s = v.state();
    assert!((s.nu[0] - want).abs() < 0.005 * want, "u {} vs {want}", s.nu[0]);
    assert!(
        s.nu[1].abs() < 1e-6 && s.nu[5].abs() < 1e-6,
        "no sway, no yaw: {:?}",
        s.nu
    );
    // It went where it points.
    assert!((s.eta[1].atan2(s.eta[0]) - 0.3).abs() < 1e-3);
    // Roll and pitch stay small (thrusters 2 cm below the centre of gravity pitch it a little).
    assert!(
        s.eta[3].abs() < 1f64.to_radians() && s.eta[4].abs() < 3f64.to_radians(),
        "{:?}",
        s.eta
    );
}

#[test]
fn sway_and_yaw_reach_their_balances() {
    let cfg = neutral();
    let t = cfg.thrust_matrix();
    // Sway: bow-port and stern-starboard forward... the rhombus column signs give pure sway for (+, −, −, +)
    // or its negative; pick the one that pushes starboard.
    let sway = if t[1][0] > 0.0 {
        [1.0, -1.0, -1.0, 1.0, 0.0, 0.0]
    } else {
        [-1.0, 1.0, 1.0, -1.0, 0.0, 0.0]
    };
    let mut v = Vehicle::new(cfg.clone(), VehicleState::at_rest([0.0; 3], 0.0));
    run(&mut v, sway, 90.0);
    let f = 4.0 * cfg.max_thrust_n * std::f64::consts::FRAC_1_SQRT_2;
    let want = terminal(f, cfg.linear_damping[1], cfg.quadratic_damping[1]);
    assert!(
        (v.state().nu[1] - want).abs() < 0.01 * want,
        "v {} vs {want}",
        v.state().nu[1]
    );
    assert!(v.state().nu[0].abs() < 1e-6);

    let yaw = if t[5][0] > 0.0 {
        [1.0, -1.0, 1.0, -1.0, 0.0, 0.0]
    } else {
        [-1.0, 1.0, -1.0, 1.0, 0.0, 0.0]
    };
    let mut v = Vehicle::new(cfg.clone(), VehicleState::at_rest([0.0; 3], 0.0));
    run(&mut v, yaw, 60.0);
    let n: f64 = (0..4).map(|i| t[5][i] * yaw[i] * cfg.max_thrust_n).sum();
    let want = terminal(n, cfg.linear_damping[5], cfg.quadratic_damping[5]);
    assert!(
        (v.state().nu[5] - want).abs() < 0.01 * want.abs(),
        "r {} vs {want}",
        v.state().nu[5]
    );
    assert!(v.state().nu[0].hypot(v.state().nu[1]) < 1e-3, "turns on the spot");
}

#[test]
fn with_zero_thrust_the_positive_buoyancy_makes_it_rise_at_its_terminal_speed() {
    let cfg = VehicleConfig {
        current_ned_m_s: [0.0; 3],
        ..VehicleConfig::default()
    };
    assert!(cfg.net_buoyancy_n > 0.0);
    let mut v = Vehicle::new(cfg.clone(), VehicleState::at_rest([0.0, 0.0, 20.0], 0.0));
    run(&mut v, [0.0; 6], 60.0);
    let want = -terminal(
        cfg.net_buoyancy_n,
        cfg.linear_damping[2],
        cfg.quadratic_damping[2],
    );
    let s = v.state();
    assert!(s.eta[2] < 20.0 - 1.0, "rose to {}", s.eta[2]);
    assert!(
        (s.nu[2] - want).abs() < 0.01 * want.abs(),
        "w {} vs {want}",
        s.nu[2]
    );
    // Both vertical thrusters pushing down at the right setpoint hold it: 2·T = B − W.
    let hold = cfg.net_buoyancy_n / (2.0 * cfg.max_thrust_n);
    let mut start = VehicleState::at_rest([0.0, 0.0, 20.0], 0.0);
    start.thrust_n[4] = hold * cfg.max_thrust_n;
    start.thrust_n[5] = hold * cfg.max_thrust_n;
    let mut v = Vehicle::new(cfg, start);
    run(&mut v, [0.0, 0.0, 0.0, 0.0, hold, hold], 60.0);
    assert!(
        (v.state().eta[2] - 20.0).abs() < 1e-6,
        "held at {}",
        v.state().eta[2]
    );
}

#[test]
fn with_zero_thrust_it_drifts_with_the_current() {
    let cfg = VehicleConfig {
        net_buoyancy_n: 0.0,
        current_ned_m_s: [0.1, -0.05, 0.0],
        ..VehicleConfig::default()
    };
    let mut v = Vehicle::new(cfg, VehicleState::at_rest([0.0; 3], 0.7));
    run(&mut v, [0.0; 6], 200.0);
    let s = v.state();
    let r = s.rotation();
    let ground = r * nalgebra::Vector3::new(s.nu[0], s.nu[1], s.nu[2]);
    assert!(
        (ground[0] - 0.1).abs() < 2e-3 && (ground[1] + 0.05).abs() < 2e-3,
        "{ground}"
    );
}

#[test]
fn thrusters_lag_by_their_time_constant_and_saturate() {
    let cfg = neutral();
    let tau = cfg.thruster_time_constant_s;
    let mut v = Vehicle::new(cfg.clone(), VehicleState::default());
    v.step(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0], tau);
    let want = 0.5 * cfg.max_thrust_n * (1.0 - (-1.0f64).exp());
    assert!(
        (v.state().thrust_n[0] - want).abs() < 1e-9,
        "{} vs {want}",
        v.state().thrust_n[0]
    );
    let mut a = Vehicle::new(cfg.clone(), VehicleState::default());
    let mut b = Vehicle::new(cfg, VehicleState::default());
    run(&mut a, [1.0; 6], 5.0);
    run(&mut b, [3.0; 6], 5.0);
    assert_eq!(a.state(), b.state());
    let mut c = Vehicle::new(neutral(), VehicleState::default());
    run(&mut c, [f64::NAN; 6], 1.0);
    assert!(
        c.state().nu.iter().all(|x| x.abs() < 1e-12),
        "NaN setpoints count as zero"
    );
}

#[test]
fn a_roll_disturbance_dies_out_passively() {
    let cfg = neutral();
    let mut s = VehicleState::at_rest([0.0; 3], 0.0);
    s.eta[3] = 10f64.to_radians();
    s.eta[4] = -5f64.to_radians();
    let mut v = Vehicle::new(cfg, s);
    let mut peak_after_5s: f64 = 0.0;
    for i in 0..300 {
        v.step(&[0.0; 6], 0.1);
        if i >= 50 {
            peak_after_5s = peak_after_5s.max(v.state().eta[3].abs());
        }
    }
    assert!(
        peak_after_5s < 3f64.to_radians(),
        "roll still {}°",
        peak_after_5s.to_degrees()
    );
    assert!(v.state().eta[3].abs() < 0.2f64.to_radians() && v.state().eta[4].abs() < 0.2f64.to_radians());
}
