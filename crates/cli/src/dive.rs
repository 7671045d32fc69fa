//! `inspecsub dive MISSION.mcl --sim PRESET|WORLD.toml --out DIVE`: flies a mission closed-loop in the
//! simulator (hardware in the loop, §3.2) — the control crate's 10 Hz cycle with the navigator in the
//! loop, the simulator behind the control crate's interface traits — and writes a dive folder in the
//! format of `inspecsub simulate` (log with every sensor, truth, thruster and mission message; images;
//! camera.toml; nav.toml, the online navigator's configuration; truth/ with the trajectory, the
//! targets, the {W} preview and the UTM GeoTIFF orthophoto), so `navigate`, `mosaic`, `targets` and
//! `report` consume it as they do a prescribed-survey simulation.
//!
//! The camera takes pictures while the mission has it on (`StartCamera`), at the rate the mission's first
//! `StartCamera` asks for (the simulated camera has one rate per dive); pictures are rendered in parallel
//! batches, each from its own seed, so the bytes do not depend on the batching.

use crate::staged_folder::StagedFolder;
use crate::stdout::out;
use anyhow::{Context, Result, bail};
use clap::Args;
use control::simulation::{SimPlant, control_config};
use control::{ControlSystem, Mode, OperatorScript};
use dive_io::DiveFolder;
use dive_io::folder::{TruthPoseRow, write_atomic, write_toml};
use indicatif::{ProgressBar, ProgressStyle};
use sim::camera::Renderer;
use sim::suite::ImageRequest;
use sim::{ScenarioConfig, VehicleState};
use std::path::{Path, PathBuf};
use types::Message;

/// Arguments of `inspecsub dive`.
#[derive(Args, Debug)]
pub struct DiveArgs {
    /// The mission (MCL, docs/mcl.md).
    pub mission: PathBuf,
    /// A shipped scenario (mequinenza, clear, test) or a scenario file WORLD.toml.
    #[arg(long = "sim", value_name = "PRESET|WORLD.toml", default_value = "mequinenza")]
    pub sim: String,
    /// The dive folder to write.
    #[arg(long, value_name = "DIVE")]
    pub out: PathBuf,
    /// Operator commands, timed JSON lines (`-` for stdin); implies the semi-autonomous mode.
    #[arg(long, value_name = "FILE")]
    pub teleop: Option<PathBuf>,
    /// Mode: autonomous, semi-autonomous, teleoperated (default: semi-autonomous with --teleop).
    #[arg(long)]
    pub mode: Option<String>,
    /// Inject a fault: `leak@T`, `leak:HOUSING@T`, `overheat@T`, `silent:CHANNEL:SECONDS@T`.
    #[arg(long, value_name = "FAULT@T")]
    pub inject: Vec<String>,
    /// Start position north,east,depth (m) and heading (deg).
    #[arg(
        long,
        value_name = "X,Y,Z,DEG",
        default_value = "0,0,0.5,0",
        allow_hyphen_values = true
    )]
    pub start: String,
    /// Longest dive, s (default: the scenario's duration).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Seed (overrides the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Do not render images (the image events are still logged).
    #[arg(long)]
    pub no_camera: bool,
    /// Replace DIVE if it already holds files (the old folder stays whole until the new one is).
    #[arg(long)]
    pub force: bool,
}

/// Parses `--inject` values.
fn parse_fault(s: &str) -> Result<sim::sensors::FaultConfig> {
    use sim::sensors::FaultConfig;
    let Some((what, t)) = s.rsplit_once('@') else {
        bail!("--inject `{s}`: expected FAULT@T, e.g. leak@40")
    };
    let time_s: f64 = t
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite() && *t >= 0.0)
        .with_context(|| format!("--inject `{s}`: bad time `{t}`"))?;
    let parts: Vec<&str> = what.split(':').collect();
    Ok(match parts.as_slice() {
        ["leak"] => FaultConfig::Leak {
            time_s,
            housing: "batteries".into(),
            pressure_rise_pa_per_s: 50.0,
        },
        ["leak", h] => FaultConfig::Leak {
            time_s,
            housing: (*h).into(),
            pressure_rise_pa_per_s: 50.0,
        },
        ["overheat"] => FaultConfig::Overheat {
            time_s,
            housing: "electronics".into(),
            rate_c_per_s: 0.5,
        },
        ["overheat", h] => FaultConfig::Overheat {
            time_s,
            housing: (*h).into(),
            rate_c_per_s: 0.5,
        },
        ["silent", ch, d] => {
            let duration_s: f64 = d
                .parse()
                .with_context(|| format!("--inject `{s}`: bad duration `{d}`"))?;
            if !sim::sensors::SILENCEABLE.contains(ch) {
                bail!(
                    "--inject `{s}`: unknown channel `{ch}` (known: {})",
                    sim::sensors::SILENCEABLE.join(", ")
                );
            }
            FaultConfig::Silent {
                time_s,
                channel: (*ch).into(),
                duration_s,
            }
        }
        _ => bail!(
            "--inject `{s}`: unknown fault (leak, leak:HOUSING, overheat, overheat:HOUSING, silent:CHANNEL:SECONDS)"
        ),
    })
}

/// The simulator's world named by `--sim`: a world file (`.toml`, or any existing file) or a preset name.
pub fn scenario(sim: &str) -> Result<ScenarioConfig> {
    let path = Path::new(sim);
    Ok(if sim.ends_with(".toml") || path.is_file() {
        ScenarioConfig::load(path)?
    } else {
        ScenarioConfig::preset(sim)?
    })
}

/// What a dive flew, for callers that go on with the folder (the demo).
#[derive(Debug, Clone)]
pub struct DiveOutcome {
    /// Dive-clock length, s.
    pub duration_s: f64,
    /// Images written.
    pub images: u64,
    /// The mission's final state (`succeeded`, `aborted`, `running` when cut by the duration…).
    pub state: String,
    /// The abort reason, if aborted.
    pub abort_reason: Option<String>,
}

/// Runs the subcommand: reads the mission and the operator's script named by `args`.
pub fn run(args: DiveArgs) -> Result<()> {
    let src = std::fs::read_to_string(&args.mission)
        .with_context(|| format!("reading {}", args.mission.display()))?;
    let operator = match &args.teleop {
        None => None,
        Some(p) if p.as_os_str() == "-" => {
            Some(OperatorScript::from_reader(std::io::stdin().lock(), "stdin")?)
        }
        Some(p) => {
            let f = std::fs::File::open(p).with_context(|| format!("reading {}", p.display()))?;
            Some(OperatorScript::from_reader(
                std::io::BufReader::new(f),
                &p.display().to_string(),
            )?)
        }
    };
    fly(&args, &src, operator).map(|_| ())
}

/// Flies the mission source `src` (named by `args.mission` in errors) with the operator's script, per the
/// rest of `args` (`args.teleop` is not read: `operator` is the script).
pub fn fly(args: &DiveArgs, src: &str, operator: Option<OperatorScript>) -> Result<DiveOutcome> {
    let (m, net, _) = mission::load(src, &mission::Catalogue::ictineu()).map_err(|e| {
        anyhow::anyhow!(
            "{}:{}:{}: {}",
            args.mission.display(),
            e.line,
            e.column,
            e.message
        )
    })?;
    let mut cfg = scenario(&args.sim)?;
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(d) = args.duration {
        cfg.duration_s = d;
    }
    for f in &args.inject {
        cfg.faults.push(parse_fault(f)?);
    }
    if args.no_camera {
        cfg.camera.enabled = false;
    }
    if let Some(rate) = net
        .tasks
        .iter()
        .filter(|t| t.behaviour == "StartCamera" && t.flag("enable") != Some(false))
        .find_map(|t| t.number("rate_hz"))
    {
        cfg.camera.rate_hz = rate;
    }
    cfg.validate(&args.sim)?;
    let start: Vec<f64> = args
        .start
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .context("--start: expected X,Y,Z,DEG")?;
    let [x0, y0, z0, h0] = start[..] else {
        bail!("--start: expected four numbers X,Y,Z,DEG")
    };
    let mode = match (args.mode.as_deref(), &operator) {
        (None, Some(_)) | (Some("semi-autonomous" | "semi_autonomous"), _) => Mode::SemiAutonomous,
        (None, None) | (Some("autonomous"), _) => Mode::Autonomous,
        (Some("teleoperated"), _) => Mode::Teleoperated,
        (Some(o), _) => bail!("--mode `{o}`: expected autonomous, semi-autonomous or teleoperated"),
    };
    let operator = operator.unwrap_or_default();

    let seabed = sim::build_seabed(&cfg).context("building the seabed")?;
    let renderer = if cfg.camera.enabled {
        Some(Renderer::new(&cfg.camera.model, &cfg.camera.render)?)
    } else {
        None
    };
    let mut ccfg = control_config(&cfg);
    // The virtual cage: the modelled bottom and a margin around it (transects may leave the model).
    let (area, cage_margin) = (seabed.area(), 15.0);
    ccfg.safety.cage = Some(control::supervisor::Cage {
        north_m: [
            area.north_min_m - cage_margin,
            area.north_min_m + area.north_len_m + cage_margin,
        ],
        east_m: [
            area.east_min_m - cage_margin,
            area.east_min_m + area.east_len_m + cage_margin,
        ],
    });
    let period = ccfg.period_s;
    let mut sys = ControlSystem::new(ccfg, (mode != Mode::Teleoperated).then_some(net), mode, operator)?;

    let staged = StagedFolder::begin(&args.out, args.force)?;
    let out = staged.path();
    let mut writer = dive_io::DiveWriter::create(out, &sim::dive_info(&cfg))?;
    let dive = DiveFolder::new(out);
    dive.write_camera(&cfg.camera.model)?;
    write_atomic(&dive.scenario_toml(), cfg.to_toml().as_bytes())?;
    write_atomic(&dive.mission_mcl(), src.as_bytes())?;
    // The navigator configuration the vehicle ran with: `navigate --config DIVE/nav.toml` reruns it
    // offline with the same process noise (a controlled vehicle accelerates more than the offline
    // default expects).
    write_toml(&dive.nav_toml(), &sys.config().nav)?;
    let mut traj = dive.create_truth_trajectory()?;

    // The simulator behind the control crate's interface; truth goes to the log, not to the control.
    let start = VehicleState::at_rest([x0, y0, z0], h0.to_radians());
    let mut plant = SimPlant::new(&cfg, &seabed, start);
    plant.record_truth = true;

    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} {msg:<22} [{bar:40}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let (mut images, mut k, mut ended_at) = (0u64, 1u64, None::<f64>);
    let (mut bounds, mut last_state) = (
        [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY],
        String::new(),
    );
    let batch = if cfg.camera.batch > 0 {
        cfg.camera.batch
    } else {
        4 * rayon::current_num_threads()
    };
    let mut pending: Vec<ImageRequest> = Vec::new();
    // Every picture's true pose, for `truth/target_views.csv`.
    let mut shots: Vec<sim::target_views::Shot> = Vec::new();
    // Messages wait here until the pictures among them are rendered, so each image event logs the
    // exposure automatic exposure chose for its frame.
    let mut log = sim::scenario::ExposureLog::default();
    let render = |r: &sim::camera::Renderer,
                  batch: &[ImageRequest],
                  log: &mut sim::scenario::ExposureLog|
     -> anyhow::Result<u64> {
        for (index, exposure_s) in sim::scenario::render_batch_exposed(r, &seabed, batch, out, cfg.seed)? {
            log.exposed(index, exposure_s);
        }
        Ok(batch.len() as u64)
    };
    loop {
        let now = k as f64 * period;
        let report = sys.cycle(now, &mut plant, &mut |msg: &Message| {
            if let Message::Mission(s) = msg {
                for e in &s.events {
                    bar.suspend(|| eprintln!("{now:8.1} s  {e}"));
                }
                last_state.clone_from(&s.state);
            }
            log.hold([msg.clone()]);
        });
        log.hold(plant.truth.drain(..));
        let s = *plant.vehicle.state();
        traj.write(&TruthPoseRow::of_state(now, s.eta, s.nu))?;
        let [x, y, ..] = s.eta;
        bounds = [
            bounds[0].min(x),
            bounds[1].max(x),
            bounds[2].min(y),
            bounds[3].max(y),
        ];
        let reqs: Vec<ImageRequest> = plant
            .suite
            .take_images()
            .into_iter()
            .filter(|q| plant.kept_images.contains(&sim::suite::image_file(q.index)))
            .collect();
        shots.extend(reqs.iter().map(sim::target_views::Shot::of));
        pending.extend(reqs);
        if pending.len() >= batch
            && let Some(r) = &renderer
        {
            images += render(r, &pending, &mut log)?;
            pending.clear();
        }
        log.flush(&mut writer)?;
        if k % 50 == 0 {
            bar.set_message(format!("{now:.0} s, {} img", images + pending.len() as u64));
            bar.set_position((1000.0 * now / cfg.duration_s).clamp(0.0, 1000.0) as u64);
        }
        let done = matches!(
            report.mission,
            Some(mission::MissionState::Succeeded | mission::MissionState::Failed)
        ) || (report.aborted && s.eta[2] < 0.3);
        if done && ended_at.is_none() {
            ended_at = Some(now);
        }
        if ended_at.is_some_and(|t| now >= t + 2.0) || now >= cfg.duration_s {
            break;
        }
        k += 1;
    }
    if let Some(r) = &renderer {
        images += render(r, &pending, &mut log)?;
    }
    traj.finish()?;
    let end = k as f64 * period;
    log.hold(
        plant
            .suite
            .drain_all()
            .into_iter()
            .filter(|m| m.time() <= end && !matches!(m, Message::Image(_))),
    );
    log.flush(&mut writer)?;
    log.finish(&mut writer)?;
    let summary = writer.finish()?;
    bar.set_message("truth files");
    // Truth orthophoto over the flown area.
    let margin = cfg.truth.margin_m.max(0.5);
    let view = sim::world::OrthoView {
        area: sim::world::Area {
            north_min_m: bounds[0] - margin,
            east_min_m: bounds[2] - margin,
            north_len_m: bounds[1] - bounds[0] + 2.0 * margin,
            east_len_m: bounds[3] - bounds[2] + 2.0 * margin,
        },
        metres_per_pixel: cfg.truth.orthophoto_m_per_px.max(0.005),
    };
    seabed.write_truth(out, &view)?;
    if let Some(r) = &renderer {
        sim::target_views::write_dive_target_views(out, &seabed, r.camera(), &view, &shots)?;
    }
    if cfg.truth.orthophoto {
        let local = geo::LocalFrame::new(cfg.origin.into());
        sim::truth_geotiff::write_utm_orthophoto(
            &seabed,
            &local,
            &view.area,
            cfg.truth.orthophoto_m_per_px,
            out,
        )?;
    }
    staged.commit()?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    out!(
        "{}: mission \"{}\" {} ({}) after {end:.1} s, flown in {wall:.1} s ({:.0}× real time): {} messages, {images} images{}",
        args.out.display(),
        m.name,
        last_state,
        mode.name(),
        end / wall.max(1e-9),
        summary.message_count,
        sys.abort_reason()
            .map(|r| format!("; aborted: {r}"))
            .unwrap_or_default()
    )?;
    Ok(DiveOutcome {
        duration_s: end,
        images,
        state: last_state,
        abort_reason: sys.abort_reason().map(str::to_string),
    })
}
