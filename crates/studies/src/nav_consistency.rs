//! The navigator's consistency against the simulator's truth (issue 31): many seeded dives of 60–900 s on
//! both survey presets, with faults, each simulated in memory without the camera (the runner's loop
//! without the folder: no image is rendered, so a 900 s dive takes seconds), fed to the navigator in log
//! order and compared with truth at 10 Hz.
//!
//! Per dive: mean NEES (2 dof) of the filtered and of the smoothed horizontal position with the χ² 95 %
//! band for its effective sample count, RMSE filtered / smoothed and their ratio, and the share of truth
//! inside the 3σ ellipse. The done-when of the issue is checked on the whole set: both NEES inside
//! their band on ≥ 90 % of the dives, smoothed ≤ 0.7 × filtered RMSE on every one, truth inside 3σ
//! ≥ 95 % (pooled).
//!
//! Faults, drawn per dive from its seed: USBL gross outliers (10 % of the replies instead of the
//! preset's 3 %) on every other dive, and a loss of DVL bottom lock (a quarter of the dive, at least
//! 15 s, in its second half) on every third.
//!
//! `cargo run --release -p inspecsub-studies -- nav-consistency [--dives 20] [--first-seed 1]
//! [--durations 60,120,...] [--json OUT.json]`; `--first-seed 101` measures unseen seeds the same way.

use anyhow::Context;
use nav::{Evaluation, NavConfig, Truth, evaluate_estimates};
use serde_json::json;
use std::path::PathBuf;
use types::Message;

/// The options of `studies nav-consistency`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// How many dives.
    #[arg(long, default_value_t = 20)]
    dives: usize,
    /// Seed of the first dive; the others follow.
    #[arg(long, default_value_t = 1)]
    first_seed: u64,
    /// Dive lengths, s, used in turn.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "60,120,300,600,900,180,450,240,750,90"
    )]
    durations: Vec<f64>,
    /// Presets, used in turn.
    #[arg(long, value_delimiter = ',', default_value = "mequinenza,clear")]
    presets: Vec<String>,
    /// No faults on any dive.
    #[arg(long)]
    no_faults: bool,
    /// Navigation config (TOML); the offline defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write every figure as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One dive of the study.
#[derive(Debug, Clone)]
struct Case {
    preset: String,
    seed: u64,
    duration_s: f64,
    outlier_probability: Option<f64>,
    lock_loss: Option<(f64, f64)>,
}

impl Case {
    fn faults(&self) -> String {
        let mut f = Vec::new();
        if let Some(p) = self.outlier_probability {
            f.push(format!("usbl {:.0}% out", 100.0 * p));
        }
        if let Some((a, b)) = self.lock_loss {
            f.push(format!("no lock {a:.0}-{b:.0} s"));
        }
        if f.is_empty() { "-".into() } else { f.join(", ") }
    }
}

fn cases(a: &Args) -> Vec<Case> {
    (0..a.dives)
        .map(|i| {
            let duration_s = a.durations[i % a.durations.len()];
            let faults = !a.no_faults;
            let lock_loss = (faults && i % 3 == 2).then(|| {
                let len = (0.25 * duration_s).max(15.0);
                let start = 0.5 * duration_s;
                (start, start + len)
            });
            Case {
                preset: a.presets[i % a.presets.len()].clone(),
                seed: a.first_seed + i as u64,
                duration_s,
                outlier_probability: (faults && i % 2 == 1).then_some(0.10),
                lock_loss,
            }
        })
        .collect()
}

/// The dive's log in the runner's order (arrival order), its truth, and the horizontal norm of the mean
/// error of its inlier fixes (what no estimator can remove when the fix error wanders slower than the
/// dive is long: the floor of the smoothed RMSE).
fn simulate(c: &Case) -> anyhow::Result<(Vec<Message>, Truth, f64)> {
    let mut cfg = sim::sensor_flight::sensor_scenario(&c.preset, c.seed, c.duration_s)?;
    if let Some(p) = c.outlier_probability {
        cfg.sensors.usbl.outlier_probability = p;
    }
    cfg.validate("nav-consistency")?;
    let seabed = sim::build_seabed(&cfg)?;
    let (mut messages, suite) = sim::fly_sensors(&cfg, &seabed);
    if let Some((start, end)) = c.lock_loss {
        sim::sensor_flight::lose_bottom_lock(&mut messages, start, end);
    }
    let truth = Truth::from_messages(&messages);
    let errors: Vec<[f64; 2]> = suite
        .pings()
        .iter()
        .filter(|p| !p.outlier)
        .filter_map(|p| p.fix.as_ref().map(|f| [f.x - p.vehicle[0], f.y - p.vehicle[1]]))
        .collect();
    let n = errors.len().max(1) as f64;
    let mean = [0, 1].map(|k| errors.iter().map(|e| e[k]).sum::<f64>() / n);
    Ok((messages, truth, mean[0].hypot(mean[1])))
}

struct Row {
    case: Case,
    fix_offset_m: f64,
    filtered: Evaluation,
    smoothed: Evaluation,
}

impl Row {
    fn ratio(&self) -> f64 {
        self.smoothed.rmse_horizontal_m / self.filtered.rmse_horizontal_m
    }
}

fn navigate(c: &Case, cfg: &NavConfig) -> anyhow::Result<Row> {
    let (messages, truth, fix_offset_m) =
        simulate(c).with_context(|| format!("{} seed {}", c.preset, c.seed))?;
    let times: Vec<f64> = (0..=(c.duration_s * 10.0).round() as usize)
        .map(|k| k as f64 * 0.1)
        .collect();
    let run = nav::run(messages, &times, cfg, true);
    let eval = |v: &[nav::NavEstimate]| {
        evaluate_estimates(v, &truth).with_context(|| format!("{} seed {}: no estimate", c.preset, c.seed))
    };
    Ok(Row {
        case: c.clone(),
        fix_offset_m,
        filtered: eval(&run.filtered)?,
        smoothed: eval(run.smoothed.as_deref().unwrap_or_default())?,
    })
}

fn mark(e: &Evaluation) -> &'static str {
    if e.anees_consistent() { "ok" } else { "OUT" }
}

fn evaluation_json(e: &Evaluation) -> serde_json::Value {
    json!({
        "rmse_m": e.rmse_horizontal_m,
        "anees": e.anees,
        "band": [e.anees_band.0, e.anees_band.1],
        "effective_samples": e.effective_samples,
        "inside_3sigma": e.inside_3sigma,
        "consistent": e.anees_consistent(),
    })
}

/// Runs the study.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        !a.durations.is_empty() && !a.presets.is_empty(),
        "no duration or no preset"
    );
    let cfg = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| p.display().to_string())?;
            NavConfig::from_toml_str(&text).with_context(|| p.display().to_string())?
        }
        None => NavConfig::default(),
    };
    println!(
        "{:<10} {:>4} {:>5}  {:<26} {:>7} {:>7} {:>5}  {:>6} {:>13} {:>3}  {:>6} {:>13} {:>3}  {:>6} {:>6} {:>6}",
        "preset",
        "seed",
        "dur",
        "faults",
        "rmse f",
        "rmse s",
        "s/f",
        "NEES f",
        "band",
        "",
        "NEES s",
        "band",
        "",
        "3σ f",
        "3σ s",
        "offset"
    );
    let mut rows = Vec::new();
    for c in cases(&a) {
        let r = navigate(&c, &cfg)?;
        let (f, s) = (&r.filtered, &r.smoothed);
        println!(
            "{:<10} {:>4} {:>5.0}  {:<26} {:>7.3} {:>7.3} {:>5.2}  {:>6.2} {:>6.2}-{:<6.2} {:>3}  {:>6.2} {:>6.2}-{:<6.2} {:>3}  {:>5.1}% {:>5.1}% {:>6.3}",
            c.preset,
            c.seed,
            c.duration_s,
            c.faults(),
            f.rmse_horizontal_m,
            s.rmse_horizontal_m,
            r.ratio(),
            f.anees,
            f.anees_band.0,
            f.anees_band.1,
            mark(f),
            s.anees,
            s.anees_band.0,
            s.anees_band.1,
            mark(s),
            100.0 * f.inside_3sigma,
            100.0 * s.inside_3sigma,
            r.fix_offset_m
        );
        rows.push(r);
    }
    let n = rows.len() as f64;
    let share = |p: &dyn Fn(&Row) -> bool| rows.iter().filter(|r| p(r)).count() as f64 / n;
    let both_consistent = share(&|r| r.filtered.anees_consistent() && r.smoothed.anees_consistent());
    let gains = share(&|r| r.ratio() <= 0.7);
    let pooled_f = nav::pool(&rows.iter().map(|r| r.filtered.clone()).collect::<Vec<_>>());
    let pooled_s = nav::pool(&rows.iter().map(|r| r.smoothed.clone()).collect::<Vec<_>>());
    let (Some(pf), Some(ps)) = (pooled_f, pooled_s) else {
        anyhow::bail!("no dive evaluated");
    };
    let worst_ratio = rows.iter().map(Row::ratio).fold(0.0, f64::max);
    println!(
        "\nboth NEES inside the band on {:.0}% of {} dives (done-when ≥ 90%); smoothed ≤ 0.7 × filtered on \
         {:.0}% (done-when 100%, worst {:.2}); truth inside 3σ {:.1}% filtered, {:.1}% smoothed (≥ 95%)",
        100.0 * both_consistent,
        rows.len(),
        100.0 * gains,
        worst_ratio,
        100.0 * pf.inside_3sigma,
        100.0 * ps.inside_3sigma
    );
    println!(
        "pooled: NEES filtered {:.2} in [{:.2}, {:.2}], smoothed {:.2} in [{:.2}, {:.2}]; RMSE {:.3} / {:.3} m",
        pf.anees,
        pf.anees_band.0,
        pf.anees_band.1,
        ps.anees,
        ps.anees_band.0,
        ps.anees_band.1,
        pf.rmse_horizontal_m,
        ps.rmse_horizontal_m
    );
    // Each dive as one independent NEES sample (its error is mostly the fix's slowly wandering error,
    // shared by the whole track): the conservative Monte-Carlo band of the mean over the dives.
    let dive_band = nav::anees_band(2.0, n);
    let mean_nees = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).sum::<f64>() / n;
    let (mf, ms) = (mean_nees(&|r| r.filtered.anees), mean_nees(&|r| r.smoothed.anees));
    println!(
        "mean of the dives' NEES (one sample per dive): filtered {mf:.2}, smoothed {ms:.2}, band [{:.2}, {:.2}]",
        dive_band.0, dive_band.1
    );
    if let Some(path) = &a.json {
        let v = json!({
            "dives": rows.iter().map(|r| json!({
                "preset": r.case.preset,
                "seed": r.case.seed,
                "duration_s": r.case.duration_s,
                "faults": r.case.faults(),
                "filtered": evaluation_json(&r.filtered),
                "smoothed": evaluation_json(&r.smoothed),
                "smoothed_over_filtered": r.ratio(),
                "fix_offset_m": r.fix_offset_m,
            })).collect::<Vec<_>>(),
            "both_consistent_share": both_consistent,
            "gain_share": gains,
            "worst_ratio": worst_ratio,
            "mean_nees_filtered": mf,
            "mean_nees_smoothed": ms,
            "dive_band": [dive_band.0, dive_band.1],
            "pooled_filtered": evaluation_json(&pf),
            "pooled_smoothed": evaluation_json(&ps),
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)?)
            .with_context(|| path.display().to_string())?;
    }
    Ok(())
}
