//! `inspecsub simulate`: fly a simulated dive into a dive folder (the `sim` crate does the work).

use crate::staged_folder::StagedFolder;
use crate::stdout::out;
use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `inspecsub simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// A shipped scenario: mequinenza (turbid, rocky, 25 m deep), clear (the easy case), test (tiny).
    #[arg(long, conflicts_with = "world")]
    pub preset: Option<String>,
    /// A scenario file (TOML: world, boat, vehicle, sensors, survey, camera, faults, duration, seed).
    #[arg(long, value_name = "FILE.toml")]
    pub world: Option<PathBuf>,
    /// Seed of every random stream (overrides the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Length of the dive, s (overrides the scenario's).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// The dive folder to write.
    #[arg(long, value_name = "DIVE")]
    pub out: PathBuf,
    /// Worker threads for rendering and truth products (default: one per core). The output does not
    /// depend on it: every image draws its noise from its own seeded streams.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    pub threads: Option<u16>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Replace DIVE if it already holds files (the old folder stays whole until the new one is).
    #[arg(long)]
    pub force: bool,
}

/// Runs the subcommand.
pub fn run(args: SimulateArgs) -> Result<()> {
    let mut cfg = match (&args.preset, &args.world) {
        (Some(p), None) => sim::ScenarioConfig::preset(p)?,
        (None, Some(f)) => sim::ScenarioConfig::load(f)?,
        (None, None) => sim::ScenarioConfig::preset("mequinenza")?,
        (Some(_), Some(_)) => bail!("give --preset or --world, not both"),
    };
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(d) = args.duration {
        cfg.duration_s = d;
    }
    let source = args
        .world
        .as_ref()
        .map_or_else(|| format!("preset `{}`", cfg.name), |p| p.display().to_string());
    cfg.validate(&source)?;
    if let Some(w) = lane_overlap_warning(&cfg) {
        eprintln!("warning: {source}: {w}");
    }

    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1000)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} {msg:<16} [{bar:40}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let staged = StagedFolder::begin(&args.out, args.force)?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = args.threads {
        pool = pool.num_threads(n as usize);
    }
    let pool = pool.build().context("starting the worker threads")?;
    let started = Instant::now();
    let summary = pool
        .install(|| {
            sim::run_scenario(&cfg, staged.path(), &mut |p| {
                let msg = match p.stage {
                    sim::Stage::World => "building seabed".to_string(),
                    sim::Stage::Dive => format!("{:.0} s, {} img", p.sim_time_s, p.images),
                    sim::Stage::Truth => "truth files".to_string(),
                    sim::Stage::Done => "done".to_string(),
                };
                bar.set_message(msg);
                bar.set_position((1000.0 * p.sim_time_s / p.duration_s).clamp(0.0, 1000.0) as u64);
            })
        })
        .with_context(|| format!("simulating {source} into {}", args.out.display()))?;
    staged.commit()?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let (pings, outliers, dropouts) = summary.pings;
    out!(
        "{}: {:.0} s simulated in {:.1} s ({:.0}× real time): {} messages, {} images, {} USBL pings ({} outliers, {} dropouts)",
        args.out.display(),
        cfg.duration_s,
        wall,
        cfg.duration_s / wall.max(1e-9),
        summary.log.message_count,
        summary.images,
        pings,
        outliers,
        dropouts
    )?;
    Ok(())
}

/// The survey's side overlap, when the camera is on and its lanes leave neighbouring images too little
/// of each other (under 10 % of the footprint across) to register: the mosaic's strips then sit where the
/// navigation puts them, centimetres apart. Pinhole footprint across the lanes (image u is starboard),
/// from the camera's height over the bottom: the survey's altitude less the camera's mounting below the
/// vehicle's origin.
fn lane_overlap_warning(cfg: &sim::ScenarioConfig) -> Option<String> {
    let (sv, cam) = (&cfg.survey, &cfg.camera.model);
    let height = sv.altitude_m - cam.offset_m[2];
    let across = height * cam.width as f64 / cam.fx;
    let overlap = 1.0 - sv.lane_spacing_m / across;
    let lanes = (sv.width_m / sv.lane_spacing_m).floor() as usize + 1;
    (cfg.camera.enabled && lanes > 1 && height > 0.0 && overlap < 0.1).then(|| {
        format!(
            "the survey's lanes are {:.2} m apart and the camera sees {across:.2} m across from {height:.2} m over \
             the bottom: {:.0} % side overlap. Neighbouring lanes will not register with each other and the \
             mosaic's strips will sit where the navigation puts them; lanes at most {:.2} m apart give 30 %",
            sv.lane_spacing_m,
            100.0 * overlap,
            0.7 * across
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_wider_than_the_footprint_are_warned_of() {
        let mut cfg = sim::ScenarioConfig::preset("mequinenza").unwrap();
        // The preset's own 0.375 m lanes share 28 % of the footprint.
        assert!(lane_overlap_warning(&cfg).is_none());
        // 0.5 m lanes, the camera 0.45 m over the bottom seeing 0.52 m across.
        cfg.survey.lane_spacing_m = 0.5;
        let w = lane_overlap_warning(&cfg).expect("a warning");
        assert!(w.contains("0.50 m apart") && w.contains("0.52 m across"), "{w}");
        // The operator's script's 0.26 m lanes overlap by half.
        cfg.survey.lane_spacing_m = 0.26;
        assert!(lane_overlap_warning(&cfg).is_none());
        // The clear preset's 1.2 m lanes leave 17 % of its 1.44 m footprint: enough in clear water.
        assert!(lane_overlap_warning(&sim::ScenarioConfig::preset("clear").unwrap()).is_none());
        cfg.survey.lane_spacing_m = 0.5;
        cfg.camera.enabled = false;
        assert!(lane_overlap_warning(&cfg).is_none());
    }
}
