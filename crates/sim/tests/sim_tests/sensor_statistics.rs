//! Sensor errors against truth: over long runs each sensor's error has its configured mean and σ (within
//! 10 %), the DVL and USBL errors agree with the covariances their messages carry (mean NEES inside the χ²
//! 95 % band), the USBL has its configured outlier and dropout rates, and the paper's ping/reply failure
//! appears when the boat rolls.

use inspecsub_sim as sim;
use nalgebra::{Matrix3, Vector3};
use sim::relief::FlatBottom;
use sim::surface::AttitudeSample;
use sim::{ScenarioConfig, SensorSuite, VehicleTruth};
use types::Message;

/// A vehicle circling at 0.3 m/s, 20 m deep, heading along its track.
fn circling(t: f64) -> VehicleTruth {
    let (r, speed) = (8.0, 0.3);
    let w = speed / r;
    let a = w * t;
    VehicleTruth {
        time: t,
        eta: [
            r * a.cos(),
            r * a.sin(),
            20.0,
            0.0,
            0.0,
            types::wrap_angle(a + std::f64::consts::FRAC_PI_2),
        ],
        nu: [speed, 0.0, 0.0, 0.0, 0.0, w],
    }
}

fn base() -> ScenarioConfig {
    let mut cfg = ScenarioConfig::preset("test").unwrap();
    cfg.camera.enabled = false;
    cfg.faults.clear();
    cfg.sensors.gps.correlation_time_s = 0.0;
    cfg.sensors.compass.drift_deg_per_h = 0.0;
    cfg.sensors.compass.random_walk_deg_per_sqrt_h = 0.0;
    cfg.sensors.depth.bias_m = 0.05;
    cfg
}

/// Runs the suite over a flat bottom at 21 m for `duration` s and returns every message.
fn fly(
    cfg: &ScenarioConfig,
    duration: f64,
    truth: &dyn Fn(f64) -> VehicleTruth,
) -> (Vec<Message>, Vec<sim::suite::PingRecord>, sim::boat::Boat) {
    let bottom = FlatBottom(21.0);
    let mut suite = SensorSuite::new(cfg, &bottom);
    let mut out = Vec::new();
    let n = (duration / cfg.tick_s) as u64;
    for i in 0..=n {
        let t = i as f64 * cfg.tick_s;
        suite.advance(truth(t));
        out.extend(suite.drain(t - 2.0));
    }
    out.extend(suite.drain_all());
    (out, suite.pings().to_vec(), suite.boat().clone())
}

fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (
        m,
        (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt(),
    )
}

fn assert_sigma(name: &str, errors: &[f64], mean: f64, sigma: f64) {
    assert!(errors.len() > 500, "{name}: only {} samples", errors.len());
    let (m, s) = mean_sd(errors);
    assert!(
        (s - sigma).abs() < 0.1 * sigma,
        "{name}: σ {s} vs configured {sigma}"
    );
    assert!(
        (m - mean).abs() < 0.1 * sigma.max(mean.abs()),
        "{name}: mean {m} vs configured {mean}"
    );
}

/// The two-sided 95 % band of the mean of `n` χ²(k) variables (normal approximation, fine for n k > 100).
fn chi2_band(n: usize, k: usize) -> (f64, f64) {
    let half = 1.96 * (2.0 * k as f64 / n as f64).sqrt();
    (k as f64 - half, k as f64 + half)
}

#[test]
fn vehicle_sensor_errors_have_their_configured_mean_and_sigma() {
    let cfg = base();
    let (msgs, _, _) = fly(&cfg, 300.0, &circling);
    let s = &cfg.sensors;
    let mut depth = Vec::new();
    let mut heading = Vec::new();
    let mut altitude = Vec::new();
    let mut dvl_nees = Vec::new();
    let mut dvl_err = Vec::new();
    for m in &msgs {
        match m {
            Message::Depth(d) => depth.push(d.depth_m - circling(d.time).eta[2]),
            Message::Heading(h) => heading.push(types::wrap_angle(h.yaw_rad - circling(h.time).eta[5])),
            Message::Altitude(a) => altitude.push(a.altitude_m - 1.0),
            Message::Dvl(d) => {
                assert!(d.bottom_lock);
                let t = circling(d.time);
                let e = Vector3::new(d.u - t.nu[0], d.v - t.nu[1], d.w - t.nu[2]);
                let c = types::cov3_to_matrix(&d.covariance);
                dvl_nees.push(e.dot(&(c.try_inverse().unwrap() * e)));
                dvl_err.push((e, c));
            }
            _ => {}
        }
    }
    assert_sigma("depth", &depth, s.depth.bias_m, s.depth.sigma_m);
    assert_sigma("heading", &heading, 0.0, s.compass.sigma_deg.to_radians());
    let alt_sigma = s.echosounder.sigma_m.hypot(s.echosounder.sigma_fraction * 1.0);
    assert_sigma("altitude", &altitude, 0.0, alt_sigma);
    // DVL: the sample covariance of the errors matches the reported one, and the NEES is χ²(3).
    let n = dvl_err.len();
    let sample = dvl_err
        .iter()
        .fold(Matrix3::zeros(), |a, (e, _)| a + e * e.transpose())
        / n as f64;
    let reported = dvl_err.iter().fold(Matrix3::zeros(), |a, (_, c)| a + c) / n as f64;
    for i in 0..3 {
        let (a, b) = (sample[(i, i)].sqrt(), reported[(i, i)].sqrt());
        assert!((a - b).abs() < 0.1 * b, "DVL axis {i}: σ {a} vs reported {b}");
    }
    let nees = dvl_nees.iter().sum::<f64>() / n as f64;
    let (lo, hi) = chi2_band(n, 3);
    assert!(
        nees > lo && nees < hi,
        "DVL mean NEES {nees} outside [{lo}, {hi}]"
    );
}

#[test]
fn compass_drift_grows_at_its_configured_rate() {
    let mut cfg = base();
    cfg.sensors.compass.drift_deg_per_h = 36.0;
    let (msgs, _, _) = fly(&cfg, 100.0, &circling);
    // Least-squares slope of the heading error against time.
    let pts: Vec<(f64, f64)> = msgs
        .iter()
        .filter_map(|m| {
            if let Message::Heading(h) = m {
                Some((h.time, types::wrap_angle(h.yaw_rad - circling(h.time).eta[5])))
            } else {
                None
            }
        })
        .collect();
    let n = pts.len() as f64;
    let (mt, me) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let slope = pts.iter().map(|p| (p.0 - mt) * (p.1 - me)).sum::<f64>()
        / pts.iter().map(|p| (p.0 - mt).powi(2)).sum::<f64>();
    let want = 36f64.to_radians() / 3600.0;
    assert!(
        (slope - want).abs() < 0.05 * want,
        "drift {slope} rad/s, want {want}"
    );
}

#[test]
fn surface_unit_errors_match_their_sigma_and_the_fix_covariance() {
    let mut cfg = base();
    cfg.boat.sea = sim::boat::SeaStateConfig::calm();
    cfg.sensors.usbl.attitude_sample = AttitudeSample::Reply;
    let (msgs, pings, boat) = fly(&cfg, 1500.0, &circling);
    let local = geo::LocalFrame::new(cfg.origin.into());
    let s = &cfg.sensors;
    let (mut gn, mut ge, mut gd, mut roll, mut yaw) = (vec![], vec![], vec![], vec![], vec![]);
    for m in &msgs {
        match m {
            Message::Gps(g) => {
                let ned = local.to_ned(&types::Geodetic {
                    latitude_deg: g.latitude_deg,
                    longitude_deg: g.longitude_deg,
                    height_m: g.height_m,
                });
                let p = boat.frame(g.time).position;
                gn.push(ned[0] - p[0]);
                ge.push(ned[1] - p[1]);
                gd.push(ned[2] - p[2]);
            }
            Message::SurfaceAttitude(a) => {
                let f = boat.frame(a.time);
                roll.push(a.roll_rad - f.euler[0]);
                yaw.push(types::wrap_angle(a.yaw_rad - f.euler[2]));
            }
            _ => {}
        }
    }
    assert_sigma("gps north", &gn, 0.0, s.gps.sigma_horizontal_m);
    assert_sigma("gps east", &ge, 0.0, s.gps.sigma_horizontal_m);
    assert_sigma("gps down", &gd, 0.0, s.gps.sigma_vertical_m);
    assert_sigma("mru roll", &roll, 0.0, s.mru.sigma_deg[0].to_radians());
    assert_sigma("mru yaw", &yaw, 0.0, s.mru.sigma_deg[2].to_radians());

    // USBL: dropout and outlier rates (binomial 3σ), range error σ, and the fix NEES.
    let n = pings.len() as f64;
    let p_drop = s.usbl.dropout_probability;
    let drops = pings.iter().filter(|p| p.reply_time.is_none()).count() as f64;
    assert!(
        (drops - n * p_drop).abs() < 3.0 * (n * p_drop * (1.0 - p_drop)).sqrt(),
        "{drops} dropouts of {n}"
    );
    let replies: Vec<_> = pings.iter().filter(|p| p.reply_time.is_some()).collect();
    let nr = replies.len() as f64;
    let p_out = s.usbl.outlier_probability;
    let outs = replies.iter().filter(|p| p.outlier).count() as f64;
    assert!(
        (outs - nr * p_out).abs() < 3.0 * (nr * p_out * (1.0 - p_out)).sqrt(),
        "{outs} outliers of {nr}"
    );
    let raws: Vec<&types::UsblRaw> = msgs
        .iter()
        .filter_map(|m| if let Message::Usbl(u) = m { Some(u) } else { None })
        .collect();
    assert_eq!(raws.len(), replies.len());
    let usbl = sim::surface::Usbl::new(s.usbl.clone(), cfg.water.sound_speed_m_s, 0);
    let mut range_z = Vec::new();
    let mut nees = Vec::new();
    for (p, raw) in replies.iter().zip(&raws) {
        assert_eq!(p.reply_time, Some(raw.time));
        assert!(
            raw.time > raw.ping_time && raw.time - raw.ping_time < 0.1,
            "acoustic delay {}",
            raw.time - raw.ping_time
        );
        if p.outlier {
            continue;
        }
        let v = Vector3::from(p.vehicle);
        let arm = Vector3::from(s.usbl.lever_arm_m);
        let tx = |t: f64| {
            let f = boat.frame(t);
            f.position + f.rotation() * arm
        };
        let true_range = 0.5
            * ((v - tx(raw.ping_time)).norm() + (v - tx(raw.time)).norm())
            * s.usbl.nominal_sound_speed_m_s
            / cfg.water.sound_speed_m_s;
        range_z.push((raw.slant_range_m - true_range) / usbl.config().range_sigma(true_range));
        let fix = p.fix.as_ref().expect("every reply gets a fix");
        let e = Vector3::new(fix.x, fix.y, fix.z) - v;
        let c = types::cov3_to_matrix(&fix.covariance);
        nees.push(e.dot(&(c.try_inverse().unwrap() * e)));
    }
    assert_sigma("usbl range / σ(range)", &range_z, 0.0, 1.0);
    let m = nees.iter().sum::<f64>() / nees.len() as f64;
    // The fix covariance includes a 3 m/s sound-speed σ the simulated water does not have: allow the
    // lower side a little slack for it.
    let (lo, hi) = chi2_band(nees.len(), 3);
    assert!(
        m > lo - 0.15 && m < hi,
        "vehicle_fix mean NEES {m} outside [{lo}, {hi}]"
    );
}

/// Horizontal error of the non-outlier fixes, and the error predicted by the boat's rotation between ping
/// and reply (the rotation angle times the slant range).
fn fix_errors(attitude: AttitudeSample, roll_deg: f64) -> (f64, f64) {
    let mut cfg = base();
    cfg.boat.sea = sim::boat::SeaStateConfig {
        roll_deg,
        pitch_deg: roll_deg / 2.0,
        yaw_deg: 0.0,
        heave_m: 0.0,
        peak_period_s: 2.5,
        components: 24,
    };
    cfg.sensors.usbl.attitude_sample = attitude;
    // Quiet sensors, so the geometry error stands out.
    cfg.sensors.mru.sigma_deg = [0.01, 0.01, 0.01];
    cfg.sensors.gps.sigma_horizontal_m = 0.01;
    cfg.sensors.gps.sigma_vertical_m = 0.01;
    cfg.sensors.gps.rate_hz = 50.0;
    cfg.sensors.mru.rate_hz = 100.0;
    cfg.sensors.usbl.range_sigma_m = 0.001;
    cfg.sensors.usbl.range_sigma_per_m = 0.0;
    cfg.sensors.usbl.angle_sigma_deg = 0.001;
    cfg.sensors.usbl.angle_sigma_per_100m_deg = 0.0;
    cfg.sensors.usbl.outlier_probability = 0.0;
    let (_, pings, boat) = fly(&cfg, 300.0, &circling);
    let (mut err, mut pred) = (0.0, 0.0);
    let mut n = 0.0;
    for p in &pings {
        let (Some(fix), Some(tr)) = (&p.fix, p.reply_time) else {
            continue;
        };
        let e = (fix.x - p.vehicle[0]).hypot(fix.y - p.vehicle[1]);
        let (a, b) = (boat.frame(p.ping_time).rotation(), boat.frame(tr).rotation());
        let angle = (a.inverse() * b).angle();
        let range = (Vector3::from(p.vehicle) - boat.frame(tr).position).norm();
        err += e;
        pred += angle * range;
        n += 1.0;
    }
    (err / n, pred / n)
}

#[test]
fn the_fix_goes_wrong_when_the_boat_rolls_between_ping_and_reply() {
    let (ping_rough, predicted) = fix_errors(AttitudeSample::Ping, 12.0);
    let (reply_rough, _) = fix_errors(AttitudeSample::Reply, 12.0);
    let (ping_calm, _) = fix_errors(AttitudeSample::Ping, 0.0);
    eprintln!(
        "mean horizontal fix error: ping-time attitude {ping_rough:.3} m (predicted {predicted:.3} m), reply-time {reply_rough:.3} m, calm {ping_calm:.3} m"
    );
    // The paper's unit is wrong in a rolling sea by about the rotation during the acoustic round trip…
    assert!(ping_rough > 0.05, "rough-sea error {ping_rough} m");
    assert!(
        (ping_rough - predicted).abs() < 0.35 * predicted,
        "error {ping_rough} m vs predicted {predicted} m"
    );
    // …and right in a calm one; the unit that uses the reply-time attitude is right in both.
    assert!(
        ping_calm < 0.2 * ping_rough,
        "calm {ping_calm} vs rough {ping_rough}"
    );
    assert!(
        reply_rough < 0.2 * ping_rough,
        "reply-time attitude {reply_rough} vs ping-time {ping_rough}"
    );
}

#[test]
fn over_a_boulder_the_echosounder_reads_the_boulder() {
    let mut cfg = ScenarioConfig::preset("test").unwrap();
    cfg.camera.enabled = false;
    let seabed = sim::build_seabed(&cfg).unwrap();
    // The highest and a low point of the middle of the bottom.
    let (mut hi, mut lo) = ((0.0, 0.0, f64::INFINITY), (0.0, 0.0, f64::NEG_INFINITY));
    for i in 0..100 {
        for j in 0..100 {
            let (x, y) = (-2.0 + 0.04 * i as f64, -2.0 + 0.04 * j as f64);
            let z = seabed.height_at(x, y);
            if z < hi.2 {
                hi = (x, y, z);
            }
            if z > lo.2 {
                lo = (x, y, z);
            }
        }
    }
    assert!(
        lo.2 - hi.2 > 0.15,
        "the test bottom has relief: {} m",
        lo.2 - hi.2
    );
    let echo = sim::sensors::Echosounder::new(cfg.sensors.echosounder.clone(), 1);
    let at = |x: f64, y: f64| VehicleTruth {
        time: 0.0,
        eta: [x, y, lo.2 - 2.0, 0.0, 0.0, 0.0],
        nu: [0.0; 6],
    };
    let over_rock = echo.true_range(&at(hi.0, hi.1), &seabed).unwrap();
    let over_low = echo.true_range(&at(lo.0, lo.1), &seabed).unwrap();
    // The first echo inside the cone is at most the range straight down, and the top of the boulder is seen.
    assert!(over_rock <= hi.2 - (lo.2 - 2.0) + 1e-4, "{over_rock}");
    assert!(
        (over_low - over_rock) > 0.8 * (lo.2 - hi.2),
        "over the rock {over_rock} m, over the low {over_low} m"
    );
}
