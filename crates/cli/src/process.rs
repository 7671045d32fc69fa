//! `inspecsub process DIVE [--config project.toml] [--rerun-from STAGE] [--force]`: the chain navigate
//! → mosaic → targets → report with one configuration file, resumable (`docs/process.md`).
//!
//! Key decision: each stage is skipped when the digest of its configuration and the content of every
//! file it reads are those of its last complete run and its products are still as it left them
//! ([`state`]); a stage's inputs include every earlier stage's products, so a change anywhere reruns
//! exactly what depends on it, and a rerun that rewrites a product with the same bytes stops there.
//! The mosaic stage keeps a checkpoint before its blend (`mosaic::pipeline::run_resumable`), so a run
//! killed during the blend starts there the next time, and the images' features in a cache; neither
//! can change a product's bytes.

mod state;

use crate::exit::InputContext;
use crate::stdout::out;
use crate::{mosaic_cmd, navigate, report_cmd};
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use mosaic::digest::sha256_hex;
use mosaic::pipeline::{Event, MosaicConfig, Observer};
use serde::Deserialize;
use state::{StageRecord, State};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `process`.
#[derive(Args, Debug)]
pub struct ProcessArgs {
    /// Dive folder (`log.mcap`, `camera.toml`, `images/`); every product is written into it, the
    /// state in `DIVE/.inspecsub/`.
    pub dive: PathBuf,
    /// Project configuration (TOML): `[navigate]`, `[mosaic]` (the mosaic's own sections:
    /// `[mosaic.register]`, `[mosaic.blend]`, …), `[targets]`, `[report]`; defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run this stage and every later one even when up to date (the mosaic from its first step, not
    /// from its checkpoint).
    #[arg(long, value_enum)]
    pub rerun_from: Option<Stage>,
    /// Replace products even from a damaged log (passed to `navigate`).
    #[arg(long)]
    pub force: bool,
}

/// The stages, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum Stage {
    /// `navigate --smooth`: `nav.csv`, `nav.mcap`.
    Navigate,
    /// `mosaic`: `mosaic.tif`, `.png`, `.json`, tie points, GIS layers.
    Mosaic,
    /// `targets`: `targets.csv`, `density.csv`, their GIS layers.
    Targets,
    /// `report`: `report.html`.
    Report,
}

const STAGES: [Stage; 4] = [Stage::Navigate, Stage::Mosaic, Stage::Targets, Stage::Report];

impl Stage {
    fn name(self) -> &'static str {
        match self {
            Stage::Navigate => "navigate",
            Stage::Mosaic => "mosaic",
            Stage::Targets => "targets",
            Stage::Report => "report",
        }
    }
}

/// The project file: one section per stage.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProcessConfig {
    /// Keep the images' features in `DIVE/.inspecsub/features` (default: on). A cached feature set is
    /// the one the detector would compute: it saves time, never changes a product.
    pub feature_cache: Option<bool>,
    /// The navigation.
    pub navigate: NavigateStage,
    /// The mosaic: the sections of `inspecsub mosaic --config`.
    pub mosaic: MosaicConfig,
    /// The shell count.
    pub targets: TargetsStage,
    /// The report (no options yet).
    pub report: ReportStage,
}

/// `[navigate]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavigateStage {
    /// Write the smoothed trajectory (default) rather than the forward filter's.
    pub smooth: bool,
    /// `[navigate.filter]`: the navigator's configuration (`navigate --config`); its defaults otherwise.
    pub filter: Option<nav::NavConfig>,
}

impl Default for NavigateStage {
    fn default() -> Self {
        Self {
            smooth: true,
            filter: None,
        }
    }
}

/// `[targets]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetsStage {
    /// Smallest shell diameter, m.
    pub min_diameter_m: f64,
    /// Largest shell diameter, m.
    pub max_diameter_m: f64,
    /// Smallest darkening of a shell against its surroundings.
    pub min_contrast: f64,
}

impl Default for TargetsStage {
    fn default() -> Self {
        Self {
            min_diameter_m: 0.01,
            max_diameter_m: 0.03,
            min_contrast: report_cmd::MOSAIC_MIN_CONTRAST,
        }
    }
}

/// `[report]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReportStage {}

/// Reads the project file; errors name the file, the line and the key.
pub fn read_config(path: &Path) -> Result<ProcessConfig> {
    let text = std::fs::read_to_string(path).input_context(|| format!("reading {}", path.display()))?;
    let cfg: ProcessConfig = toml::from_str(&text).input_context(|| path.display().to_string())?;
    if let Some(f) = &cfg.navigate.filter {
        f.validate()
            .input_context(|| format!("{}: [navigate.filter]", path.display()))?;
    }
    Ok(cfg)
}

/// Paths inside the dive folder.
struct Place {
    dive: PathBuf,
    /// `DIVE/.inspecsub`.
    own: PathBuf,
}

impl Place {
    fn state(&self) -> PathBuf {
        self.own.join("process.json")
    }
    fn checkpoint(&self) -> PathBuf {
        self.own.join("mosaic-prepared.cbor")
    }
}

/// The files a stage reads besides the earlier stages' products, relative to the dive folder.
fn own_inputs(stage: Stage, dive: &Path) -> Vec<PathBuf> {
    let folder = dive_io::DiveFolder::new(dive);
    let rel = |p: PathBuf| p.strip_prefix(dive).map(Path::to_path_buf).unwrap_or(p);
    let mut files = vec![rel(folder.log_mcap())];
    if matches!(stage, Stage::Mosaic | Stage::Report) {
        files.push(rel(folder.camera_toml()));
    }
    if stage == Stage::Mosaic {
        let images = folder.images_dir();
        let mut listed: Vec<PathBuf> = std::fs::read_dir(&images)
            .map(|d| {
                d.flatten()
                    .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
                    .map(|e| rel(e.path()))
                    .collect()
            })
            .unwrap_or_default();
        listed.sort();
        files.extend(listed);
    }
    files.retain(|f| dive.join(f).is_file());
    files
}

/// The digest of a stage's configuration (the feature cache left out: it does not change results).
fn config_digest(stage: Stage, cfg: &ProcessConfig) -> String {
    let section = match stage {
        Stage::Navigate => format!("{:?}", cfg.navigate),
        Stage::Mosaic => format!("{:?}", cfg.mosaic),
        Stage::Targets => format!("{:?}", cfg.targets),
        Stage::Report => format!("{:?}", cfg.report),
    };
    sha256_hex(
        format!(
            "inspecsub {} {}\n{section}",
            env!("CARGO_PKG_VERSION"),
            stage.name()
        )
        .as_bytes(),
    )
}

/// Runs the command.
pub fn run(args: ProcessArgs) -> Result<()> {
    let start = Instant::now();
    dive_io::DiveFolder::open(&args.dive).input_context(|| format!("process {}", args.dive.display()))?;
    let config = match &args.config {
        Some(path) => read_config(path)?,
        None => ProcessConfig::default(),
    };
    let place = Place {
        dive: args.dive.clone(),
        own: args.dive.join(".inspecsub"),
    };
    let mut state = State::load(&place.state())?;
    if let Some(from) = args.rerun_from {
        for s in STAGES.iter().filter(|&&s| s >= from) {
            state.stages.remove(s.name());
        }
        if from <= Stage::Mosaic {
            match std::fs::remove_file(place.checkpoint()) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(e).context(format!("removing {}", place.checkpoint().display()));
                }
                _ => {}
            }
        }
        // Saved now: a run stopped before the forced stages end leaves them to be run by the next.
        state.save(&place.state())?;
    }
    let mut ran = 0;
    let mut products: Vec<PathBuf> = Vec::new();
    for stage in STAGES {
        let mut inputs = own_inputs(stage, &place.dive);
        inputs.extend(products.iter().cloned());
        inputs.sort();
        inputs.dedup();
        let record = state.stages.get(stage.name());
        let digest = config_digest(stage, &config);
        let now = state::fingerprints(&place.dive, &inputs, record.map(|r| &r.inputs))?;
        let stale = match record {
            None => Some("not run yet".to_string()),
            Some(r) => state::out_of_date(&place.dive, r, &digest, &now).or_else(|| {
                (stage == Stage::Mosaic)
                    .then(|| {
                        mosaic::output::staged::check_complete(
                            &dive_io::DiveFolder::new(&place.dive).mosaic_tif(),
                        )
                        .err()
                    })
                    .flatten()
            }),
        };
        let Some(why) = stale else {
            eprintln!("{}: up to date", stage.name());
            products.extend(record.map(|r| r.outputs.keys().cloned()).into_iter().flatten());
            continue;
        };
        eprintln!("\n== {} ({why}) ==", stage.name());
        let t = Instant::now();
        let before = state::snapshot(&place.dive);
        run_stage(stage, &config, &args, &place, &now)
            .with_context(|| format!("process: the {} stage", stage.name()))?;
        let written = state::written(&before, &state::snapshot(&place.dive));
        let outputs = state::fingerprints(&place.dive, &written, None)?;
        products.extend(written);
        state.stages.insert(
            stage.name().to_string(),
            StageRecord {
                config: digest,
                inputs: now,
                outputs,
            },
        );
        state.save(&place.state())?;
        eprintln!("time: {}: {:.2} s", stage.name(), t.elapsed().as_secs_f64());
        ran += 1;
    }
    if ran == 0 {
        out!(
            "{}: every stage is up to date, nothing to do ({:.3} s)",
            args.dive.display(),
            start.elapsed().as_secs_f64()
        )?;
    } else {
        out!(
            "{}: {ran} of {} stages run in {:.1} s",
            args.dive.display(),
            STAGES.len(),
            start.elapsed().as_secs_f64()
        )?;
    }
    Ok(())
}

/// Runs one stage; `inputs` are its input files as fingerprinted now.
fn run_stage(
    stage: Stage,
    config: &ProcessConfig,
    args: &ProcessArgs,
    place: &Place,
    inputs: &state::Files,
) -> Result<()> {
    let dive = place.dive.clone();
    match stage {
        Stage::Navigate => {
            let filter = match &config.navigate.filter {
                Some(f) => {
                    let path = place.own.join("navigate.toml");
                    dive_io::folder::write_toml(&path, f)?;
                    Some(path)
                }
                None => None,
            };
            navigate::run(navigate::NavigateArgs {
                dive,
                smooth: config.navigate.smooth,
                config: filter,
                force: args.force,
            })
        }
        Stage::Mosaic => run_mosaic(config, place, inputs),
        Stage::Targets => report_cmd::run_targets(report_cmd::TargetsArgs {
            dive,
            min_diameter: config.targets.min_diameter_m,
            max_diameter: config.targets.max_diameter_m,
            min_contrast: config.targets.min_contrast,
        })
        .map(|_| ()),
        Stage::Report => report_cmd::run_report(report_cmd::ReportArgs { dive }).map(|_| ()),
    }
}

/// The mosaic stage of `dive` alone (the demo's mosaic step): its inputs fingerprinted as `process`
/// does, the pipeline run with its checkpoint and feature cache.
pub fn mosaic_stage(dive: &Path, config: &ProcessConfig) -> Result<()> {
    let place = Place {
        dive: dive.to_path_buf(),
        own: dive.join(".inspecsub"),
    };
    let mut files = own_inputs(Stage::Mosaic, dive);
    let nav = dive_io::DiveFolder::new(dive).nav_csv();
    files.extend(nav.strip_prefix(dive).ok().map(Path::to_path_buf));
    files.sort();
    files.dedup();
    let inputs = state::fingerprints(dive, &files, None)?;
    run_mosaic(config, &place, &inputs)
}

/// The mosaic stage: the pipeline with its checkpoint and, unless turned off, the feature cache.
fn run_mosaic(config: &ProcessConfig, place: &Place, inputs: &state::Files) -> Result<()> {
    let folder = dive_io::DiveFolder::new(&place.dive);
    let mosaic_inputs = mosaic::inputs::dive_inputs(&place.dive)
        .input_context(|| format!("reading the mosaic's inputs in {}", place.dive.display()))?;
    let mut cfg = config.mosaic.clone();
    if config.feature_cache.unwrap_or(true) && cfg.register.cache_dir.is_none() {
        cfg.register.cache_dir = Some(place.own.join("features"));
        std::fs::create_dir_all(place.own.join("features"))
            .with_context(|| format!("creating {}", place.own.join("features").display()))?;
    }
    let listing: String = inputs
        .iter()
        .map(|(rel, f)| format!("{} {}\n", f.sha256, rel.display()))
        .collect();
    let digest = sha256_hex(listing.as_bytes());
    let checkpoint = place.checkpoint();
    let mut progress = BlendWatch {
        inner: mosaic_cmd::Progress::new(false),
        blending: false,
    };
    let products = mosaic::pipeline::run_resumable(
        &mosaic_inputs,
        &cfg,
        &folder.mosaic_tif(),
        Some(mosaic::pipeline::Resume {
            checkpoint: &checkpoint,
            inputs_digest: &digest,
        }),
        &mut progress,
    )?;
    progress.inner.finish();
    eprintln!(
        "wrote {} ({} images, {} covered px)",
        products.tif.display(),
        products.report.blend.images_used,
        products.report.blend.covered_px
    );
    Ok(())
}

/// The environment variable that stops the process at the blend's first rows, as `kill -9` would (no
/// clean-up, no flush): the fault-injection hook of the resume tests (`docs/process.md`).
pub const KILL_AT_BLEND: &str = "INSPECSUB_KILL_AT_BLEND";

/// The mosaic's progress, saying when the blend starts (on stderr, for whoever watches the run).
struct BlendWatch {
    inner: mosaic_cmd::Progress,
    blending: bool,
}

impl Observer for BlendWatch {
    fn event(&mut self, event: &Event<'_>) {
        if let Event::Progress {
            stage: mosaic::pipeline::Stage::Products(_),
            done,
            ..
        } = event
            && *done > 0
            && !self.blending
        {
            self.blending = true;
            eprintln!("mosaic: blend started");
            if std::env::var_os(KILL_AT_BLEND).is_some() {
                std::process::abort();
            }
        }
        self.inner.event(event);
    }
}
