//! The done-when figures, on the self-contained synthetic dive of `common` (truth known).

use crate::common;

use common::{SynthConfig, generate, grid};
use inspecsub_nav as nav;
use nav::{Evaluation, LateFixPolicy, NavConfig, Sensor, Truth, evaluate_estimates, evaluate_fixes};

/// The synthetic USBL errors are white: no correlated share.
fn white() -> NavConfig {
    NavConfig {
        fix_correlated_sigma_m: [0.0; 3],
        ..NavConfig::default()
    }
}

struct Figures {
    raw_all: Evaluation,
    raw_inliers: Evaluation,
    filtered: Evaluation,
    smoothed: Evaluation,
    run: nav::OfflineRun,
}

fn navigate(sc: &SynthConfig, cfg: &NavConfig) -> Figures {
    let dive = generate(sc);
    let truth = Truth::new(dive.truth.clone());
    let run = nav::run(dive.messages.clone(), &grid(sc.duration_s, 10.0), cfg, true);
    let all: Vec<_> = dive.fixes.iter().map(|(f, _)| f.clone()).collect();
    let inl: Vec<_> = dive
        .fixes
        .iter()
        .filter(|(_, o)| !o)
        .map(|(f, _)| f.clone())
        .collect();
    Figures {
        raw_all: evaluate_fixes(&all, &truth).unwrap(),
        raw_inliers: evaluate_fixes(&inl, &truth).unwrap(),
        filtered: evaluate_estimates(&run.filtered, &truth).unwrap(),
        smoothed: evaluate_estimates(run.smoothed.as_ref().unwrap(), &truth).unwrap(),
        run,
    }
}

fn show(name: &str, e: &Evaluation) {
    eprintln!("{name:>10}: {e}");
}

#[test]
fn filtered_halves_the_usbl_error_smoothing_cuts_it_further_and_both_are_consistent() {
    // Three seeds, as the Monte-Carlo check: RMSE ratios per seed, consistency pooled.
    let (mut filtered, mut smoothed) = (Vec::new(), Vec::new());
    for seed in [1, 2, 3] {
        let f = navigate(
            &SynthConfig {
                seed,
                ..Default::default()
            },
            &white(),
        );
        eprintln!("seed {seed}");
        show("raw all", &f.raw_all);
        show("raw inlier", &f.raw_inliers);
        show("filtered", &f.filtered);
        show("smoothed", &f.smoothed);
        assert!(f.filtered.rmse_horizontal_m <= 0.5 * f.raw_inliers.rmse_horizontal_m);
        assert!(f.smoothed.rmse_horizontal_m <= 0.7 * f.filtered.rmse_horizontal_m);
        for e in [&f.filtered, &f.smoothed] {
            assert!(e.inside_3sigma >= 0.9, "{e:?}");
        }
        filtered.push(f.filtered);
        smoothed.push(f.smoothed);
    }
    for (name, runs) in [("filtered", &filtered), ("smoothed", &smoothed)] {
        let p = nav::pool(runs).unwrap();
        show(&format!("{name} ×3"), &p);
        assert!(p.inside_3sigma >= 0.95, "{p:?}");
        assert!(p.anees_consistent(), "{p:?}");
    }
}

#[test]
fn ten_percent_gross_outliers_grow_the_rmse_by_at_most_20_percent() {
    for seed in [1, 2, 3] {
        let cfg = white();
        let clean = navigate(
            &SynthConfig {
                seed,
                outlier_fraction: 0.0,
                ..Default::default()
            },
            &cfg,
        );
        let sc = SynthConfig {
            seed,
            outlier_fraction: 0.10,
            ..Default::default()
        };
        let dirty = navigate(&sc, &cfg);
        eprintln!("seed {seed}");
        show("clean", &clean.filtered);
        show("10% out", &dirty.filtered);
        show("clean sm", &clean.smoothed);
        show("10% sm", &dirty.smoothed);
        let outliers = generate(&sc).fixes.iter().filter(|(_, o)| *o).count() as u64;
        let fix = dirty.run.report.sensor(Sensor::Fix);
        eprintln!(
            "{outliers} outliers injected, {} gated, {} forced",
            fix.gated, fix.forced
        );
        assert!(outliers > 20);
        assert!(
            fix.gated >= outliers * 9 / 10 && fix.gated <= outliers + 5,
            "{fix:?}"
        );
        assert!(dirty.filtered.rmse_horizontal_m <= 1.2 * clean.filtered.rmse_horizontal_m);
        assert!(dirty.smoothed.rmse_horizontal_m <= 1.2 * clean.smoothed.rmse_horizontal_m);
    }
}

#[test]
fn sixty_seconds_without_bottom_lock_grow_sigma_and_truth_stays_inside_3_sigma() {
    for seed in [1, 2, 3] {
        let sc = SynthConfig {
            seed,
            bottom_lock_loss: Some((300.0, 60.0)),
            ..Default::default()
        };
        let dive = generate(&sc);
        let truth = Truth::new(dive.truth.clone());
        let run = nav::run(dive.messages, &grid(sc.duration_s, 10.0), &white(), true);
        let at =
            |v: &[nav::NavEstimate], t: f64| v.iter().find(|e| (e.time - t).abs() < 1e-6).unwrap().clone();
        let sigma = |e: &nav::NavEstimate| (e.std(0).powi(2) + e.std(1).powi(2)).sqrt();
        let before = sigma(&at(&run.filtered, 299.0));
        let late = sigma(&at(&run.filtered, 359.0));
        eprintln!("seed {seed}: horizontal σ {before:.3} m before, {late:.3} m at the end of the gap");
        assert!(late > 1.5 * before);
        assert!(at(&run.filtered, 330.0).stale.dvl && !at(&run.filtered, 299.0).stale.dvl);
        for v in [&run.filtered, run.smoothed.as_ref().unwrap()] {
            let gap: Vec<_> = v
                .iter()
                .filter(|e| e.time >= 300.0 && e.time < 360.0)
                .cloned()
                .collect();
            let ev = nav::evaluate_estimates(&gap, &truth).unwrap();
            show("in gap", &ev);
            assert!(ev.inside_3sigma >= 0.95, "seed {seed}: {ev:?}");
        }
        let gap = run
            .report
            .gaps
            .iter()
            .find(|g| g.sensor == Sensor::Dvl)
            .expect("a DVL gap");
        assert!(
            (gap.start - 299.8).abs() < 0.01 && (gap.end - 360.0).abs() < 0.01,
            "{gap:?}"
        );
        assert_eq!(run.report.sensor(Sensor::Dvl).no_bottom_lock, 300);
    }
}

#[test]
fn a_delayed_fix_fused_at_its_ping_time_beats_fusing_it_at_arrival() {
    for seed in [1, 2, 3] {
        let sc = SynthConfig {
            seed,
            ..Default::default()
        };
        let ping = navigate(&sc, &white());
        let arrival = navigate(
            &sc,
            &NavConfig {
                late_fix_policy: LateFixPolicy::Arrival,
                ..white()
            },
        );
        eprintln!("seed {seed}");
        show("ping time", &ping.filtered);
        show("arrival", &arrival.filtered);
        assert!(ping.filtered.rmse_horizontal_m < 0.8 * arrival.filtered.rmse_horizontal_m);
        assert!(ping.run.report.sensor(Sensor::Fix).fused_late > 400);
    }
}
