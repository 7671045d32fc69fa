//! Issue 31: the navigator's covariance is honest and the smoother earns its keep, on a handful of
//! short simulated dives (both survey presets, with USBL outliers and a loss of DVL bottom lock), each
//! simulated in memory without the camera and compared with the simulator's truth at 10 Hz. The wide
//! study (20 dives of 60–900 s) is `studies nav-consistency`.
//!
//! `cargo test -p inspecsub-nav --test nav_tests consistency:: -- --nocapture` prints the figures.

use inspecsub_nav as nav;
use nav::{Evaluation, NavConfig, Truth, evaluate_estimates};
use types::Message;

struct Dive {
    preset: &'static str,
    seed: u64,
    duration_s: f64,
    outliers: Option<f64>,
    lock_loss: Option<(f64, f64)>,
}

fn simulate(d: &Dive) -> (Vec<Message>, Truth) {
    let mut cfg = sim::sensor_flight::sensor_scenario(d.preset, d.seed, d.duration_s).unwrap();
    if let Some(p) = d.outliers {
        cfg.sensors.usbl.outlier_probability = p;
    }
    cfg.validate("consistency test").unwrap();
    let seabed = sim::build_seabed(&cfg).unwrap();
    let (mut messages, _) = sim::fly_sensors(&cfg, &seabed);
    if let Some((start, end)) = d.lock_loss {
        sim::sensor_flight::lose_bottom_lock(&mut messages, start, end);
    }
    let truth = Truth::from_messages(&messages);
    (messages, truth)
}

fn figures(d: &Dive, cfg: &NavConfig) -> (Evaluation, Evaluation) {
    let (messages, truth) = simulate(d);
    let times: Vec<f64> = (0..=(d.duration_s * 10.0).round() as usize)
        .map(|k| k as f64 * 0.1)
        .collect();
    let run = nav::run(messages, &times, cfg, true);
    let f = evaluate_estimates(&run.filtered, &truth).unwrap();
    let s = evaluate_estimates(run.smoothed.as_ref().unwrap(), &truth).unwrap();
    for (name, e) in [("filtered", &f), ("smoothed", &s)] {
        eprintln!(
            "{} seed {} {:.0} s {name:>9}: {e}",
            d.preset, d.seed, d.duration_s
        );
    }
    (f, s)
}

/// Six short dives, both presets, with faults: USBL outliers (10 % of the replies) on the `clear` ones,
/// a loss of DVL bottom lock on two.
fn dives() -> Vec<Dive> {
    let lock = |d: f64| Some((0.5 * d, 0.75 * d));
    vec![
        Dive {
            preset: "mequinenza",
            seed: 21,
            duration_s: 120.0,
            outliers: None,
            lock_loss: None,
        },
        Dive {
            preset: "clear",
            seed: 22,
            duration_s: 150.0,
            outliers: Some(0.10),
            lock_loss: None,
        },
        Dive {
            preset: "mequinenza",
            seed: 23,
            duration_s: 180.0,
            outliers: None,
            lock_loss: lock(180.0),
        },
        Dive {
            preset: "clear",
            seed: 24,
            duration_s: 120.0,
            outliers: Some(0.10),
            lock_loss: lock(120.0),
        },
        Dive {
            preset: "mequinenza",
            seed: 25,
            duration_s: 240.0,
            outliers: Some(0.10),
            lock_loss: None,
        },
        Dive {
            preset: "clear",
            seed: 26,
            duration_s: 180.0,
            outliers: None,
            lock_loss: None,
        },
    ]
}

#[test]
fn consistency_short_dives_nees_in_band_truth_inside_3_sigma_and_the_smoother_gains() {
    let cfg = NavConfig::default();
    let (mut filtered, mut smoothed) = (Vec::new(), Vec::new());
    for d in dives() {
        let (f, s) = figures(&d, &cfg);
        filtered.push(f);
        smoothed.push(s);
    }
    let k = filtered.len() as f64;
    // A dive's error is dominated by the fix's slowly wandering error, which the whole track shares, so
    // a dive is taken as one independent NEES sample: the band of the mean over k dives.
    let band = nav::anees_band(2.0, k);
    for (name, runs) in [("filtered", &filtered), ("smoothed", &smoothed)] {
        let mean = runs.iter().map(|e| e.anees).sum::<f64>() / k;
        let p = nav::pool(runs).unwrap();
        eprintln!(
            "{name}: mean NEES over {k} dives {mean:.2} in ({:.2}, {:.2}); truth inside 3σ {:.1}%; RMSE {:.3} m",
            band.0,
            band.1,
            100.0 * p.inside_3sigma,
            p.rmse_horizontal_m
        );
        assert!(
            mean >= band.0 && mean <= band.1,
            "{name}: mean NEES {mean:.2} outside {band:?}"
        );
        assert!(p.inside_3sigma >= 0.95, "{name}: {p:?}");
    }
    let (pf, ps) = (nav::pool(&filtered).unwrap(), nav::pool(&smoothed).unwrap());
    let ratio = ps.rmse_horizontal_m / pf.rmse_horizontal_m;
    eprintln!("smoothed / filtered RMSE, pooled: {ratio:.3}");
    assert!(ratio <= 0.8, "smoothed / filtered RMSE {ratio:.3}");
}
