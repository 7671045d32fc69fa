//! `inspecsub navigate DIVE [--smooth] [--config nav.toml]`: runs the navigator (paper §4) over a dive
//! log and writes `DIVE/nav.csv` and `DIVE/nav.mcap` (both the filtered and the smoothed track with
//! their covariance, as Foxglove's LocationFix and frames); prints what was used, rejected and
//! missing, and — for a simulated dive — how the raw fixes, the filter and the smoother compare with
//! truth.

use crate::exit::InputContext;
use anyhow::{Context, Result, bail};
use clap::Args;
use dive_io::DiveFolder;
use dive_io::folder::NavRow;
use dive_io::log::foxglove::{NavPoint, NavTrack, write_nav_log};
use nav::model::{R, STATE_DIM, U, V, W, X, Y, YAW, Z};
use nav::{Evaluation, NavConfig, NavEstimate, Sensor, Truth};
use std::path::PathBuf;
use types::Message;

/// Arguments of `navigate`.
#[derive(Args)]
pub struct NavigateArgs {
    /// Dive folder (holds `log.mcap`); `nav.csv` and `nav.mcap` are written into it.
    pub dive: PathBuf,
    /// Write the smoothed trajectory (fixed-interval RTS by default, see `smoother.method`) instead of
    /// the forward filter's.
    #[arg(long)]
    pub smooth: bool,
    /// Navigation config (TOML, top level or a `[nav]` table); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Replace an existing `nav.csv` even though the log is damaged (what the damage lost is missing
    /// from the new one).
    #[arg(long)]
    pub force: bool,
}

/// Runs the command.
pub fn run(args: NavigateArgs) -> Result<()> {
    let cfg = match &args.config {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).input_context(|| format!("reading {}", path.display()))?;
            NavConfig::from_toml_str(&text).input_context(|| format!("{}", path.display()))?
        }
        None => NavConfig::default(),
    };
    let reader = dive_io::DiveReader::open(&args.dive)
        .input_context(|| format!("opening the dive log in {}", args.dive.display()))?;
    if let Some(rec) = reader.recovery() {
        let nav_csv = dive_io::DiveFolder::new(&args.dive).nav_csv();
        if nav_csv.exists() && !args.force {
            bail!(
                "{rec}\nthe log is damaged and {} exists: navigating now would replace it with what \
                 could be read; give --force to do so",
                nav_csv.display()
            );
        }
        eprintln!("warning: {rec}\nnavigating what could be read");
    }
    let frame = geo::LocalFrame::try_new(reader.info().origin)
        .with_context(|| format!("{}: dive origin", reader.log_path().display()))?;
    // File order is arrival order: a USBL fix is written when it comes back, after later messages.
    let mut messages = Vec::new();
    for m in reader.messages_in_file_order().context("reading the dive log")? {
        messages.push(m.with_context(|| format!("reading {}", reader.log_path().display()))?);
    }
    let mut truth = Vec::new();
    let mut fixes = Vec::new();
    let mut image_times = Vec::new();
    let (mut t_min, mut t_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for m in &messages {
        match m {
            Message::TruthPose(p) => truth.push(*p),
            Message::VehicleFix(f) => fixes.push(f.clone()),
            Message::Image(e) => image_times.push(e.time),
            _ => {}
        }
        if matches!(
            m,
            Message::Dvl(_) | Message::Depth(_) | Message::Heading(_) | Message::VehicleFix(_)
        ) && m.time().is_finite()
        {
            t_min = t_min.min(m.time());
            t_max = t_max.max(m.time());
        }
    }
    anyhow::ensure!(
        t_min <= t_max,
        "{}: no DVL, depth, compass or vehicle_fix message to navigate with",
        reader.log_path().display()
    );
    let times = output_times(&image_times, t_min, t_max, cfg.output_rate_hz);
    let truth = Truth::new(truth);
    // Always smoothed: `nav.mcap` carries both tracks, whichever one `nav.csv` gets.
    let run = nav::run(messages, &times, &cfg, true);
    anyhow::ensure!(
        !run.filtered.is_empty(),
        "{}: the navigator never initialised (it needs a vehicle_fix and a heading within {} s of it)",
        reader.log_path().display(),
        cfg.init.heading_max_age_s
    );
    let written = if args.smooth {
        run.smoothed.as_ref().expect("asked for")
    } else {
        &run.filtered
    };
    let dive = DiveFolder::new(&args.dive);
    let out = dive.nav_csv();
    let rows: Vec<NavRow> = written.iter().map(|e| nav_row(e, &frame)).collect();
    dive.write_nav(&rows)?;
    let filtered = nav_points(&run.filtered);
    let smoothed = run.smoothed.as_deref().map(nav_points).unwrap_or_default();
    let mut tracks = vec![NavTrack {
        name: "filtered",
        points: &filtered,
    }];
    if !smoothed.is_empty() {
        tracks.push(NavTrack {
            name: "smoothed",
            points: &smoothed,
        });
    }
    let nav_log = dive.root().join(dive_io::log::NAV_LOG_FILE);
    let written_log = write_nav_log(&nav_log, reader.info(), &tracks)
        .with_context(|| format!("writing {}", nav_log.display()))?;

    // Summary.
    let rep = &run.report;
    println!(
        "{}: {} filtered and {} smoothed estimates for Foxglove ({} kB{})",
        nav_log.display(),
        filtered.len(),
        smoothed.len(),
        written_log.bytes.div_ceil(1000),
        if written_log.skipped > 0 {
            format!(", {} not finite and left out", written_log.skipped)
        } else {
            String::new()
        }
    );
    println!(
        "{}: {} rows ({}), {:.1}–{:.1} s",
        out.display(),
        written.len(),
        if args.smooth {
            format!("smoothed, {:?}", cfg.smoother.method).to_lowercase()
        } else {
            "filtered".into()
        },
        written.first().map_or(0.0, |e| e.time),
        written.last().map_or(0.0, |e| e.time),
    );
    println!(
        "{:<12} {:>9} {:>9} {:>9}  rejected by reason",
        "sensor", "received", "fused", "rejected"
    );
    for s in Sensor::ALL {
        let st = rep.sensor(s);
        let reasons = [
            ("outlier", st.gated),
            ("no bottom lock", st.no_bottom_lock),
            ("NaN", st.non_finite),
            ("time backwards", st.time_backwards),
            ("too late", st.too_late),
            ("time jump", st.time_jump),
            ("bad covariance", st.invalid_covariance),
            ("before init", st.before_init),
            ("singular", st.singular),
        ];
        let why: Vec<String> = reasons
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(w, n)| format!("{w} {n}"))
            .collect();
        let mut extra = Vec::new();
        if st.fused_late > 0 {
            extra.push(format!("{} fused at their own earlier time", st.fused_late));
        }
        if st.forced > 0 {
            extra.push(format!("{} forced after repeated rejections", st.forced));
        }
        if st.init > 0 {
            extra.push("used to initialise".to_string());
        }
        println!(
            "{:<12} {:>9} {:>9} {:>9}  {}{}",
            s.channel(),
            st.received,
            st.fused,
            st.rejected(),
            why.join(", "),
            if extra.is_empty() {
                String::new()
            } else {
                format!(" [{}]", extra.join("; "))
            }
        );
    }
    if rep.gaps.is_empty() {
        println!("gaps: none longer than the timeouts");
    } else {
        println!("gaps ({}):", rep.gaps.len());
        for g in rep.gaps.iter().take(20) {
            println!(
                "  {:<12} {:.1}–{:.1} s ({:.1} s)",
                g.sensor.channel(),
                g.start,
                g.end,
                g.end - g.start
            );
        }
        if rep.gaps.len() > 20 {
            println!("  … {} more", rep.gaps.len() - 20);
        }
    }
    for r in rep
        .examples
        .iter()
        .filter(|r| !matches!(r, nav::Rejection::Gated { .. }))
        .take(5)
    {
        println!("rejected: {r}");
    }
    if !truth.is_empty() {
        println!("against truth (horizontal; NEES of 2 dof, 95% band for the effective sample count):");
        let show = |name: &str, e: Option<Evaluation>| match e {
            Some(e) => println!(
                "  {name:<9} RMSE {:.3} m  NEES {:.2} in [{:.2}, {:.2}] {}  truth inside 3σ {:.1}%  ({} samples)",
                e.rmse_horizontal_m,
                e.anees,
                e.anees_band.0,
                e.anees_band.1,
                if e.anees_consistent() { "ok" } else { "OUT" },
                100.0 * e.inside_3sigma,
                e.samples
            ),
            None => println!("  {name:<9} no sample inside the truth span"),
        };
        show("raw fixes", nav::evaluate_fixes(&fixes, &truth));
        show("filtered", nav::evaluate_estimates(&run.filtered, &truth));
        if let Some(s) = &run.smoothed {
            show("smoothed", nav::evaluate_estimates(s, &truth));
        }
    }
    Ok(())
}

/// Every image time and a fixed-rate grid over `[t_min, t_max]`, sorted, without duplicates.
fn output_times(images: &[f64], t_min: f64, t_max: f64, rate_hz: f64) -> Vec<f64> {
    let period = 1.0 / rate_hz;
    let first = (t_min / period).ceil() as i64;
    let last = (t_max / period).floor() as i64;
    let mut times: Vec<f64> = (first..=last).map(|k| k as f64 * period).collect();
    times.extend(
        images
            .iter()
            .copied()
            .filter(|t| t.is_finite() && *t >= t_min && *t <= t_max),
    );
    times.sort_by(f64::total_cmp);
    times.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    times
}

/// The `nav.csv` row of an estimate: angles in degrees at the file's edge (yaw in [0, 360)), the
/// position also as WGS84 latitude and longitude.
fn nav_row(e: &NavEstimate, frame: &geo::LocalFrame) -> NavRow {
    let m = &e.state.mean;
    debug_assert_eq!(m.len(), STATE_DIM);
    let g = frame.to_geodetic([m[X], m[Y], m[Z]]);
    NavRow {
        time: e.time,
        x: m[X],
        y: m[Y],
        z: m[Z],
        yaw_deg: m[YAW].to_degrees().rem_euclid(360.0),
        u: m[U],
        v: m[V],
        w: m[W],
        r_deg_s: m[R].to_degrees(),
        latitude_deg: g.latitude_deg,
        longitude_deg: g.longitude_deg,
        std_x: e.std(X),
        std_y: e.std(Y),
        std_z: e.std(Z),
        std_yaw_deg: e.std(YAW).to_degrees(),
    }
}

/// The estimates as `nav.mcap` points: position, heading, position covariance, and the velocity
/// turned from {V} into {W} by the heading (the navigator's state has no roll or pitch).
fn nav_points(estimates: &[NavEstimate]) -> Vec<NavPoint> {
    estimates
        .iter()
        .map(|e| {
            let m = &e.state.mean;
            let c = &e.state.cov;
            let (s, co) = m[YAW].sin_cos();
            NavPoint {
                time: e.time,
                ned: [m[X], m[Y], m[Z]],
                yaw_rad: m[YAW],
                covariance: std::array::from_fn(|i| std::array::from_fn(|j| c[(X + i, X + j)])),
                velocity_ned: [co * m[U] - s * m[V], s * m[U] + co * m[V], m[W]],
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_times_merge_images_into_the_grid() {
        let t = output_times(&[0.25, 0.3, 9.0], 0.05, 0.52, 10.0);
        assert_eq!(t, vec![0.1, 0.2, 0.25, 0.3, 0.4, 0.5]);
    }
}
