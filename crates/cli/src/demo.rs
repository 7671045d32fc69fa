//! `inspecsub demo`: the whole chain on a simulated dive — fly the shipped semi-autonomous Mequinenza
//! mission through `dive` (the control architecture and the navigator in the loop, the operator's
//! script driving the lanes, the camera on), navigate with smoothing, mosaic, count mussels, report —
//! with the time of each step and the key figures at the end.

use crate::stdout::out;
use crate::{dive, navigate, process, report_cmd};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Dive folder to write.
    #[arg(long, default_value = "demo-dive")]
    pub out: PathBuf,
    /// Simulator preset.
    #[arg(long, default_value = "mequinenza")]
    pub preset: String,
    /// Seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Fixed exposure (the simulator's default) instead of the camera's automatic exposure. At the
    /// survey's 0.45 m camera height the fixed exposure clips a third of most frames (more over rocks
    /// and during the descent), and clipped frames neither register nor show shells.
    #[arg(long)]
    pub fixed_exposure: bool,
    /// Length of the dive, s: the descent and the first four lanes of the operator's script (the whole
    /// 6 × 2.9 m survey ends at 612 s; pass 620 to fly all of it).
    #[arg(long, default_value_t = 270.0)]
    pub duration: f64,
}

/// The shipped mission and operator script, built in so the demo runs from any folder.
const MISSION: &str = include_str!("../../../missions/mequinenza-semiautonomous.mcl");
const TELEOP: &str = include_str!("../../../missions/mequinenza-teleop.jsonl");
/// Where the operator's script starts the survey (its header says so).
const START: &str = "-2,-1.4,0.5,0";

/// The post-processing navigation of a dive flown with the online configuration `online`: the same,
/// but the horizontal acceleration noise of the offline default ([`nav::NavConfig::default`]).
///
/// Online, the constant-velocity model must follow the controller's accelerations or its gates reject
/// the DVL while the vehicle speeds up and the velocity feedback freezes, hence 0.2 m/s² on every axis
/// (`control::ControlConfig`). Offline, a model that loose lets the acoustic fixes bend the relative
/// track: on the demo dive the smoothed sway velocity runs 5 mm/s off for the 10 s the vehicle hovers,
/// while the DVL's own mean is within 1 mm/s of the truth. The demo vehicle's true horizontal
/// accelerations are 0.04–0.05 m/s² RMS (0.24 at the 99th percentile, in the turns), its heave 0.18
/// (it bobs under the depth controller): the horizontal axes take the offline 0.05, heave and yaw
/// keep the online values (0.05 in heave gates 25 DVL samples out). Measured on the demo dive against
/// `truth/trajectory.csv`: 10 s displacement error 2.1 / 3.0 cm RMS north / east → 1.45 / 1.05 cm,
/// absolute RMSE 0.227 → 0.185 m, no DVL sample gated either way.
fn smoothing_config(online: &nav::NavConfig) -> nav::NavConfig {
    let offline = nav::NavConfig::default().accel_noise_std;
    let mut cfg = online.clone();
    cfg.accel_noise_std[0] = offline[0];
    cfg.accel_noise_std[1] = offline[1];
    cfg
}

/// The simulator's world for the demo: the preset (or world file) with the camera's automatic exposure
/// on unless `--fixed-exposure`, written as `DIVE/demo-world.toml` so the dive records what it flew.
fn world_file(args: &DemoArgs) -> Result<String> {
    if args.fixed_exposure {
        return Ok(args.preset.clone());
    }
    let mut cfg = dive::scenario(&args.preset)?;
    cfg.camera.render.sensor.auto_exposure = true;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let file = args.out.join("demo-world.toml");
    std::fs::write(&file, cfg.to_toml()).with_context(|| format!("writing {}", file.display()))?;
    Ok(file.display().to_string())
}

/// Runs the demo.
pub fn run(args: DemoArgs) -> Result<()> {
    let dive = args.out.clone();
    let folder = dive_io::DiveFolder::new(&dive);
    let sim = world_file(&args)?;
    let mut times: Vec<(&str, f64)> = Vec::new();
    let mut step = |name: &'static str, f: &mut dyn FnMut() -> Result<()>| -> Result<()> {
        eprintln!("\n== {name} ==");
        let t = Instant::now();
        f()?;
        times.push((name, t.elapsed().as_secs_f64()));
        Ok(())
    };
    let mut flown = None;
    step("dive (semi-autonomous)", &mut || {
        let a = dive::DiveArgs {
            mission: "missions/mequinenza-semiautonomous.mcl".into(),
            sim: sim.clone(),
            out: dive.clone(),
            teleop: Some("missions/mequinenza-teleop.jsonl".into()),
            mode: None,
            inject: vec![],
            start: START.into(),
            duration: Some(args.duration),
            seed: args.seed,
            no_camera: false,
            // The demo owns its folder: a second demo replaces the first one's dive whole.
            force: true,
        };
        let operator = control::OperatorScript::from_reader(
            std::io::Cursor::new(TELEOP),
            "missions/mequinenza-teleop.jsonl",
        )?;
        flown = Some(dive::fly(&a, MISSION, Some(operator))?);
        Ok(())
    })?;
    if let Some(f) = &flown
        && f.images < 2
    {
        anyhow::bail!(
            "the dive took {} images in {:.0} s: nothing to mosaic",
            f.images,
            f.duration_s
        );
    }
    step("navigate (EKF + smoother)", &mut || {
        let online = folder.nav_toml();
        let text = std::fs::read_to_string(&online).with_context(|| online.display().to_string())?;
        let cfg = nav::NavConfig::from_toml_str(&text).with_context(|| online.display().to_string())?;
        // Written into the dive folder: `inspecsub navigate DIVE --smooth --config DIVE/nav-smooth.toml`
        // reruns the smoothing, and the report's navigation section reruns it with the same file.
        let path = folder.nav_smooth_toml();
        dive_io::folder::write_toml(&path, &smoothing_config(&cfg))?;
        navigate::run(navigate::NavigateArgs {
            dive: dive.clone(),
            smooth: true,
            config: Some(path),
            force: false,
        })
    })?;
    step("mosaic", &mut || {
        // `process`'s mosaic stage: the same products, with its checkpoint and feature cache.
        process::mosaic_stage(&dive, &process::ProcessConfig::default())
    })?;
    let mut outcome = None;
    step("count mussels", &mut || {
        outcome = Some(report_cmd::run_targets(report_cmd::TargetsArgs {
            dive: dive.clone(),
            min_diameter: 0.01,
            max_diameter: 0.03,
            min_contrast: report_cmd::MOSAIC_MIN_CONTRAST,
        })?);
        Ok(())
    })?;
    // The shells counted in the frames themselves and triangulated (`targets::multiview`): the mosaic is
    // a plane, and a shell on a boulder, or under a part the mosaic placed a few centimetres off, is
    // drawn away from its place; each frame is a central projection whatever the relief.
    let mut multiview = None;
    step("count mussels (multiview)", &mut || {
        // Two scales per octave, not three: the frames' detection is most of the step, and two scales
        // cost about three quarters of the CPU of three for the same recall and a slightly lower
        // precision (the figures are in docs/results.md).
        let cfg = targets::TargetConfig {
            scales_per_octave: 2,
            ..Default::default()
        };
        let o = targets::multiview::run_dive(&dive, &cfg, &targets::multiview::MultiViewConfig::default())
            .with_context(|| format!("multiview count in {}", dive.display()))?;
        out!(
            "{} shells triangulated from {} frames ({} registration ties); wrote targets-multiview.csv",
            o.shells.len(),
            o.frames,
            o.ties
        )?;
        if let Some(e) = &o.evaluation {
            out!(
                "against truth ({} shells seen by two frames): precision {:.3}, recall {:.3}",
                e.truth_in_coverage,
                e.score.precision,
                e.score.recall
            )?;
        }
        multiview = Some(o);
        Ok(())
    })?;
    step("report", &mut || {
        report_cmd::run_report(report_cmd::ReportArgs { dive: dive.clone() }).map(|_| ())
    })?;

    out!("\nINSPECSUB demo — done. Files in {}:", dive.display())?;
    for p in [
        folder.log_mcap(),
        folder.images_dir(),
        folder.nav_smooth_toml(),
        folder.nav_csv(),
        folder.mosaic_tif(),
        folder.mosaic_png(),
        folder.mosaic_json(),
        folder.targets_csv(),
        folder.targets_multiview_csv(),
        folder.density_csv(),
        folder.report_html(),
    ] {
        if p.exists() {
            out!("  {}", p.display())?;
        }
    }
    if let Some(f) = &flown {
        out!(
            "Dive: {:.0} s flown, mission {}{}, {} images",
            f.duration_s,
            f.state,
            f.abort_reason
                .as_deref()
                .map(|r| format!(" ({r})"))
                .unwrap_or_default(),
            f.images
        )?;
    }
    out!("Time per step:")?;
    for (name, s) in &times {
        out!("  {name:<28} {s:7.1} s")?;
    }
    out!(
        "  {:<28} {:7.1} s",
        "total",
        times.iter().map(|t| t.1).sum::<f64>()
    )?;
    if let Ok(data) = report::dive::gather(&dive) {
        out!("Key figures:")?;
        for (k, v) in data
            .summary
            .iter()
            .filter(|(k, _)| k.contains("RMSE") || k.contains("Mosaic") || k.contains("error"))
        {
            out!("  {k}: {v}")?;
        }
    }
    if let Some(o) = outcome
        && let Some(s) = o.score
    {
        out!(
            "  Mussels on the mosaic: {} found, precision {:.3}, recall {:.3} against truth",
            o.found.len(),
            s.precision,
            s.recall
        )?;
    }
    if let Some(o) = &multiview
        && let Some(e) = &o.evaluation
    {
        out!(
            "  Mussels in the frames (multiview): {} found, precision {:.3}, recall {:.3} against truth",
            o.shells.len(),
            e.score.precision,
            e.score.recall
        )?;
    }
    out!("Open {} in a browser.", folder.report_html().display())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_smoothing_config_tightens_only_the_horizontal_acceleration_noise() {
        let online = control::ControlConfig::default().nav;
        let smooth = smoothing_config(&online);
        let offline = nav::NavConfig::default().accel_noise_std;
        assert_eq!(smooth.accel_noise_std[..2], offline[..2]);
        assert_eq!(smooth.accel_noise_std[2..], online.accel_noise_std[2..]);
        assert!(smooth.accel_noise_std[0] < online.accel_noise_std[0]);
        let rest = nav::NavConfig {
            accel_noise_std: online.accel_noise_std,
            ..smooth.clone()
        };
        assert_eq!(rest, online);
        // What the demo writes reads back as the same configuration.
        let text = toml::to_string(&smooth).unwrap();
        assert_eq!(nav::NavConfig::from_toml_str(&text).unwrap(), smooth);
    }
}
