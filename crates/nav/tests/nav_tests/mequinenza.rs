//! The done-when figures on the simulator's `mequinenza` preset (paper §6) as it is — 600 s over
//! the 6 × 3 m survey 25 m deep — for three seeds, the camera off. Each dive is simulated in memory (the
//! runner's loop without the folder), fed to the navigator in log order, and every estimate is compared
//! with the simulator's truth.
//!
//! `cargo test -p inspecsub-nav --test nav_tests mequinenza:: -- --nocapture` prints the figures per seed.

use inspecsub_nav as nav;
use nav::{Evaluation, NavConfig, NavEstimate, Sensor, Truth, evaluate_estimates, evaluate_fixes};
use sim::ScenarioConfig;
use sim::world::Seabed;
use std::sync::OnceLock;
use types::{Message, VehicleFix};

const SEEDS: [u64; 3] = [1, 2, 3];

/// The bottom is the costly part of a simulation and depends only on the seed: built once per seed for
/// all the tests of this file.
static SEABEDS: [OnceLock<Seabed>; 3] = [const { OnceLock::new() }; 3];

fn preset(seed: u64) -> ScenarioConfig {
    let mut cfg = ScenarioConfig::preset("mequinenza").unwrap();
    cfg.seed = seed;
    cfg.camera.enabled = false;
    cfg.truth.orthophoto = false;
    cfg
}

struct SimDive {
    messages: Vec<Message>,
    truth: Truth,
    /// Fixes of replies that were not gross outliers (the simulator's truth says which).
    inlier_fixes: Vec<VehicleFix>,
    /// Fixes computed from gross-outlier replies.
    outlier_fixes: u64,
    duration_s: f64,
}

/// Simulates the preset for `seed`, with `outliers` the probability that a USBL reply is a gross
/// outlier (multipath: 2–20 m too long, off in direction). Every ping draws all its random numbers up
/// front, so runs differing only in `outliers` see the same noise everywhere else.
fn simulate(seed: u64, outliers: f64) -> SimDive {
    let mut cfg = preset(seed);
    cfg.sensors.usbl.outlier_probability = outliers;
    cfg.validate("mequinenza test").unwrap();
    let seabed = SEABEDS[(seed - 1) as usize].get_or_init(|| sim::build_seabed(&cfg).unwrap());
    let (messages, suite) = sim::fly_sensors(&cfg, seabed);
    let truth = Truth::from_messages(&messages);
    let pings = suite.pings();
    SimDive {
        inlier_fixes: pings
            .iter()
            .filter(|p| !p.outlier)
            .filter_map(|p| p.fix.clone())
            .collect(),
        outlier_fixes: pings.iter().filter(|p| p.outlier && p.fix.is_some()).count() as u64,
        messages,
        truth,
        duration_s: cfg.duration_s,
    }
}

fn show(name: &str, e: &Evaluation) {
    eprintln!("{name:>12}: {e}");
}

struct Figures {
    raw: Evaluation,
    filtered: Evaluation,
    smoothed: Evaluation,
    run: nav::OfflineRun,
}

/// Navigates at 10 Hz over the dive, filtered and smoothed (RTS, the default).
fn navigate(dive: &SimDive, cfg: &NavConfig) -> Figures {
    let times: Vec<f64> = (0..=(dive.duration_s * 10.0).round() as usize)
        .map(|k| k as f64 * 0.1)
        .collect();
    let run = nav::run(dive.messages.clone(), &times, cfg, true);
    Figures {
        raw: evaluate_fixes(&dive.inlier_fixes, &dive.truth).unwrap(),
        filtered: evaluate_estimates(&run.filtered, &dive.truth).unwrap(),
        smoothed: evaluate_estimates(run.smoothed.as_ref().unwrap(), &dive.truth).unwrap(),
        run,
    }
}

#[test]
fn mequinenza_filter_halves_the_usbl_error_smoother_cuts_it_further_both_consistent() {
    let cfg = NavConfig::default();
    let (mut filtered, mut smoothed) = (Vec::new(), Vec::new());
    for seed in SEEDS {
        let f = navigate(
            &simulate(seed, preset(seed).sensors.usbl.outlier_probability),
            &cfg,
        );
        let (fr, sf) = (
            f.filtered.rmse_horizontal_m / f.raw.rmse_horizontal_m,
            f.smoothed.rmse_horizontal_m / f.filtered.rmse_horizontal_m,
        );
        eprintln!("seed {seed}: filtered/raw {fr:.3}, smoothed/filtered {sf:.3}");
        show("raw inliers", &f.raw);
        show("filtered", &f.filtered);
        show("smoothed", &f.smoothed);
        assert!(fr <= 0.5, "seed {seed}: filtered / raw USBL RMSE {fr:.3}");
        assert!(sf <= 0.7, "seed {seed}: smoothed / filtered RMSE {sf:.3}");
        for e in [&f.filtered, &f.smoothed] {
            assert!(e.inside_3sigma >= 0.95, "seed {seed}: {e:?}");
        }
        filtered.push(f.filtered);
        smoothed.push(f.smoothed);
    }
    // One dive holds only a handful of independent NEES samples (errors live for tens of seconds), so
    // consistency is judged on the three seeds pooled.
    for (name, runs) in [("filtered", &filtered), ("smoothed", &smoothed)] {
        let p = nav::pool(runs).unwrap();
        show(&format!("{name} ×3"), &p);
        assert!(p.inside_3sigma >= 0.95, "{name}: {p:?}");
        assert!(p.anees_consistent(), "{name}: {p:?}");
    }
}

#[test]
fn mequinenza_ten_percent_usbl_outliers_grow_the_rmse_by_at_most_20_percent() {
    let cfg = NavConfig::default();
    for seed in SEEDS {
        let clean = navigate(&simulate(seed, 0.0), &cfg);
        let dive = simulate(seed, 0.10);
        let dirty = navigate(&dive, &cfg);
        let fix = dirty.run.report.sensor(Sensor::Fix);
        let (gf, gs) = (
            dirty.filtered.rmse_horizontal_m / clean.filtered.rmse_horizontal_m,
            dirty.smoothed.rmse_horizontal_m / clean.smoothed.rmse_horizontal_m,
        );
        eprintln!(
            "seed {seed}: {} outlier fixes, {} gated, {} forced; RMSE ×{gf:.3} filtered, ×{gs:.3} smoothed",
            dive.outlier_fixes, fix.gated, fix.forced
        );
        show("clean", &clean.filtered);
        show("10% out", &dirty.filtered);
        show("clean sm", &clean.smoothed);
        show("10% out sm", &dirty.smoothed);
        assert!(
            dive.outlier_fixes >= 25,
            "seed {seed}: {} outliers",
            dive.outlier_fixes
        );
        assert!(
            fix.gated >= dive.outlier_fixes * 8 / 10,
            "seed {seed}: {} of {} outliers gated",
            fix.gated,
            dive.outlier_fixes
        );
        assert!(
            gf <= 1.2 && gs <= 1.2,
            "seed {seed}: RMSE grew ×{gf:.3} / ×{gs:.3}"
        );
    }
}

#[test]
fn mequinenza_a_minute_without_bottom_lock_grows_sigma_and_truth_stays_inside_3_sigma() {
    let cfg = NavConfig::default();
    let (start, end) = (300.0, 360.0);
    for seed in SEEDS {
        let mut dive = simulate(seed, preset(seed).sensors.usbl.outlier_probability);
        let mut lost = 0;
        for m in &mut dive.messages {
            if let Message::Dvl(d) = m
                && d.time >= start
                && d.time < end
            {
                d.bottom_lock = false;
                lost += 1;
            }
        }
        let f = navigate(&dive, &cfg);
        let at = |v: &[NavEstimate], t: f64| v.iter().find(|e| (e.time - t).abs() < 1e-6).unwrap().clone();
        let sigma = |e: &NavEstimate| (e.std(0).powi(2) + e.std(1).powi(2)).sqrt();
        let before = sigma(&at(&f.run.filtered, start - 1.0));
        let late = sigma(&at(&f.run.filtered, end - 1.0));
        eprintln!("seed {seed}: horizontal σ {before:.3} m before the gap, {late:.3} m at its end");
        assert!(late > 1.5 * before, "seed {seed}: σ {before} → {late}");
        assert!(at(&f.run.filtered, start + 30.0).stale.dvl && !at(&f.run.filtered, start - 1.0).stale.dvl);
        for (name, v) in [
            ("filtered", &f.run.filtered),
            ("smoothed", f.run.smoothed.as_ref().unwrap()),
        ] {
            let gap: Vec<_> = v
                .iter()
                .filter(|e| e.time >= start && e.time < end)
                .cloned()
                .collect();
            let ev = evaluate_estimates(&gap, &dive.truth).unwrap();
            show(&format!("{name} gap"), &ev);
            assert!(ev.inside_3sigma >= 0.95, "seed {seed} {name}: {ev:?}");
        }
        let rep = &f.run.report;
        // The preset's own lock losses (a rock too close for the beams) come on top.
        assert!(rep.sensor(Sensor::Dvl).no_bottom_lock >= lost);
        assert!(
            rep.gaps
                .iter()
                .any(|g| g.sensor == Sensor::Dvl && g.start < start && g.end >= end),
            "{:?}",
            rep.gaps
        );
    }
}
