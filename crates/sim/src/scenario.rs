//! Running a scenario into a dive folder: the seabed, the survey flyer, the sensor suite, the camera, the
//! log and the truth files.
//!
//! Determinism: every random draw comes from a ChaCha stream named by its sensor and seeded by the scenario,
//! messages are written in (time, production order), and images are rendered in parallel batches but each
//! from its own seed (the image number), written in order. The same scenario and seed give the same bytes.

use crate::camera::{RenderError, Renderer, VehiclePose};
use crate::config::{ConfigError, ScenarioConfig};
use crate::relief::Relief;
use crate::sensors::VehicleTruth;
use crate::suite::{ImageRequest, SensorSuite};
use crate::survey::SurveyFlyer;
use crate::truth_geotiff::{TruthError, write_utm_orthophoto};
use crate::world::{Area, OrthoView, Seabed, WorldError};
use dive_io::folder::{TruthPoseRow, write_atomic};
use dive_io::{DiveError, DiveFolder, DiveSummary, DiveWriter, FolderError};
use nalgebra::Vector3;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use types::{DiveInfo, Message};

impl Relief for Seabed {
    fn bottom_z(&self, x: f64, y: f64) -> f64 {
        self.height_at(x, y)
    }

    fn ray_range(&self, origin: Vector3<f64>, dir: Vector3<f64>, max_range: f64) -> Option<f64> {
        self.intersect_ray(&origin, &dir, max_range).map(|h| h.t)
    }
}

/// Why a simulation failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The seabed could not be built.
    #[error("world: {0}")]
    World(#[from] WorldError),
    /// A raster the scenario names could not be used (unreadable, wrong format or size).
    #[error("world: field `{field}`: {source}")]
    Raster {
        /// The scenario field naming the file: `orthophoto.albedo_path` or `orthophoto.height_path`.
        field: &'static str,
        /// What went wrong, with the file's path.
        source: WorldError,
    },
    /// The camera could not be set up.
    #[error("camera: {0}")]
    Render(#[from] RenderError),
    /// The dive log could not be written.
    #[error(transparent)]
    Dive(#[from] DiveError),
    /// Another file of the dive folder could not be written (boxed: the error names file, line and
    /// field, and would make every `Result` of the simulator as large).
    #[error(transparent)]
    Folder(Box<FolderError>),
    /// The truth GeoTIFF could not be written.
    #[error(transparent)]
    Truth(#[from] TruthError),
    /// An image could not be encoded or written.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        source: image::ImageError,
    },
}

impl From<FolderError> for SimError {
    fn from(e: FolderError) -> Self {
        SimError::Folder(Box::new(e))
    }
}

/// Where a running simulation stands, for a progress bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Simulated time reached, s.
    pub sim_time_s: f64,
    /// Length of the dive, s.
    pub duration_s: f64,
    /// Images written so far.
    pub images: u64,
    /// What is being done.
    pub stage: Stage,
}

/// The stages of [`run_scenario`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Building the seabed.
    World,
    /// Flying the dive.
    Dive,
    /// Writing the truth files.
    Truth,
    /// Done.
    Done,
}

/// What a finished simulation wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// The dive log's summary.
    pub log: DiveSummary,
    /// Images written.
    pub images: u64,
    /// USBL pings sent, replies that were gross outliers, and pings without a reply.
    pub pings: (u64, u64, u64),
    /// Replies the surface unit could not turn into a fix.
    pub fix_errors: u64,
}

/// How far behind the newest tick the runner drains the sensors: nothing produced later can be older
/// than that (the USBL's reply is the longest a message waits).
pub const DRAIN_LAG_S: f64 = 2.0;

/// Builds the bottom of a scenario.
pub fn build_seabed(cfg: &ScenarioConfig) -> Result<Seabed, WorldError> {
    match &cfg.orthophoto {
        Some(spec) => Seabed::from_orthophoto(spec),
        None => Seabed::generate(&cfg.world, cfg.seed),
    }
}

/// Ties an error about one of the scenario's rasters to the field that names it.
fn name_raster_field(cfg: &ScenarioConfig, e: WorldError) -> SimError {
    let path = match &e {
        WorldError::Image { path, .. } | WorldError::Io { path, .. } | WorldError::Raster { path, .. } => {
            path
        }
        _ => return SimError::World(e),
    };
    let Some(spec) = &cfg.orthophoto else {
        return SimError::World(e);
    };
    let field = if *path == spec.albedo_path {
        "orthophoto.albedo_path"
    } else if spec.height_path.as_ref() == Some(path) {
        "orthophoto.height_path"
    } else {
        return SimError::World(e);
    };
    SimError::Raster { field, source: e }
}

/// The dive's anchor as stored in the log.
pub fn dive_info(cfg: &ScenarioConfig) -> DiveInfo {
    DiveInfo {
        origin: cfg.origin.into(),
        start_unix_s: cfg.start_unix_s,
        description: if cfg.description.is_empty() {
            format!("simulated dive, scenario `{}`, seed {}", cfg.name, cfg.seed)
        } else {
            format!(
                "{} (simulated, scenario `{}`, seed {})",
                cfg.description, cfg.name, cfg.seed
            )
        },
        simulated: true,
    }
}

/// Simulates the scenario into the dive folder `out` (created if needed): `log.mcap`, `dive.toml`,
/// `images/NNNNNN.png`, `camera.toml`, `scenario.toml` and `truth/`: `orthophoto_utm.tif` (the bottom at
/// `truth.orthophoto_m_per_px` in the UTM zone, + `.json`), a {W}-aligned `orthophoto.png` preview,
/// `targets.csv` (mussels), `target_views.csv` (which pictures saw which mussels, whole or in part:
/// [`crate::target_views`]) and `trajectory.csv` (true pose at 10 Hz).
/// `progress` is called a few hundred times over the run.
pub fn run_scenario(
    cfg: &ScenarioConfig,
    out: &Path,
    progress: &mut dyn FnMut(&Progress),
) -> Result<RunSummary, SimError> {
    cfg.validate(&format!("scenario `{}`", cfg.name))?;
    let mut report = |sim_time_s: f64, images: u64, stage: Stage| {
        progress(&Progress {
            sim_time_s,
            duration_s: cfg.duration_s,
            images,
            stage,
        })
    };
    report(0.0, 0, Stage::World);
    let seabed = build_seabed(cfg).map_err(|e| name_raster_field(cfg, e))?;
    let renderer = if cfg.camera.enabled {
        Some(Renderer::new(&cfg.camera.model, &cfg.camera.render)?)
    } else {
        None
    };

    let mut writer = DiveWriter::create(out, &dive_info(cfg))?;
    let dive = DiveFolder::new(out);
    dive.write_camera(&cfg.camera.model)?;
    write_atomic(&dive.scenario_toml(), cfg.to_toml().as_bytes())?;
    let mut traj = dive.create_truth_trajectory()?;

    let mut flyer = SurveyFlyer::new(cfg.survey.clone(), &seabed, cfg.seed);
    let mut suite = SensorSuite::new(cfg, &seabed);
    let batch = if cfg.camera.batch > 0 {
        cfg.camera.batch
    } else {
        4 * rayon::current_num_threads()
    };
    let dt = cfg.tick_s;
    let ticks = (cfg.duration_s / dt).round() as u64;
    let traj_every = ((0.1 / dt).round() as u64).max(1);
    let report_every = (ticks / 200).max(1);
    let mut images = 0u64;
    // Messages drained from the suite wait here until every picture among them has been rendered, so each
    // image event carries the exposure its frame was actually taken with (automatic exposure).
    let mut log = ExposureLog::default();
    let mut i = 0u64;
    let mut rendering: Vec<ImageRequest> = Vec::new();
    // Every rendered picture's true pose, for `truth/target_views.csv`.
    let mut shots: Vec<crate::target_views::Shot> = Vec::new();
    loop {
        // The previous batch renders on the pool while this thread flies the dive on to the next one.
        let mut rendered: Option<Result<Vec<(u64, f64)>, SimError>> = None;
        let stepped: Result<(), SimError> = rayon::in_place_scope(|sc| {
            if let Some(r) = &renderer
                && !rendering.is_empty()
            {
                let (reqs, seabed, slot) = (&rendering, &seabed, &mut rendered);
                sc.spawn(move |_| *slot = Some(render_batch_exposed(r, seabed, reqs, out, cfg.seed)));
            }
            while i <= ticks {
                let t = i as f64 * dt;
                let s = flyer.advance(t, if i == 0 { 0.0 } else { dt }, &seabed);
                let truth = VehicleTruth {
                    time: t,
                    eta: s.eta,
                    nu: s.nu,
                };
                suite.advance(truth);
                if i.is_multiple_of(traj_every) {
                    traj.write(&TruthPoseRow::of_state(t, s.eta, s.nu))?;
                }
                log.hold(suite.drain(t - DRAIN_LAG_S));
                log.flush(&mut writer)?;
                if i.is_multiple_of(report_every) {
                    report(t, images, Stage::Dive);
                }
                i += 1;
                if renderer.is_some() && suite.images_waiting() >= batch {
                    break;
                }
            }
            Ok(())
        });
        if let Some(done) = rendered {
            for (index, exposure_s) in done? {
                log.exposed(index, exposure_s);
            }
            images += rendering.len() as u64;
        }
        stepped?;
        log.flush(&mut writer)?;
        rendering = suite.take_images();
        if renderer.is_none() {
            rendering.clear();
        }
        shots.extend(rendering.iter().map(crate::target_views::Shot::of));
        if rendering.is_empty() && i > ticks {
            break;
        }
    }
    log.hold(
        suite
            .drain_all()
            .into_iter()
            .filter(|m| m.time() <= cfg.duration_s),
    );
    log.flush(&mut writer)?;
    log.finish(&mut writer)?;
    traj.finish()?;
    let pings = suite.pings();
    let ping_counts = (
        pings.len() as u64,
        pings
            .iter()
            .filter(|p| p.outlier && p.reply_time.is_some())
            .count() as u64,
        pings.iter().filter(|p| p.reply_time.is_none()).count() as u64,
    );
    let fix_errors = suite.fix_errors();
    drop(suite);
    let log = writer.finish()?;

    report(cfg.duration_s, images, Stage::Truth);
    // The surveyed rectangle (turns included) plus the margin, as its north/east bounding box.
    let sv = &cfg.survey;
    let (sh, ch) = sv.heading_deg.to_radians().sin_cos();
    let (along, across) = (
        sv.length_m + sv.lane_spacing_m + 2.0 * cfg.truth.margin_m,
        sv.width_m + 2.0 * cfg.truth.margin_m,
    );
    let area = Area::centred(
        sv.center_ne_m[0],
        sv.center_ne_m[1],
        ch.abs() * along + sh.abs() * across,
        sh.abs() * along + ch.abs() * across,
    );
    // A {W}-aligned preview (and the targets) beside the full-resolution UTM GeoTIFF.
    let view = OrthoView {
        area,
        metres_per_pixel: cfg.truth.orthophoto_m_per_px.max(0.005),
    };
    seabed.write_truth(out, &view)?;
    if let Some(r) = &renderer {
        crate::target_views::write_dive_target_views(out, &seabed, r.camera(), &view, &shots)?;
    }
    if cfg.truth.orthophoto {
        let local = geo::LocalFrame::new(cfg.origin.into());
        write_utm_orthophoto(&seabed, &local, &area, cfg.truth.orthophoto_m_per_px, out)?;
    }
    report(cfg.duration_s, images, Stage::Done);
    Ok(RunSummary {
        log,
        images,
        pings: ping_counts,
        fix_errors,
    })
}

/// Renders a batch of pictures in parallel and writes them under `out`, in order. Each picture's noise
/// comes from its own seed (the image number), so the bytes depend only on the scenario, the seed and the
/// pose, never on batching or threads. Returns how many pictures were written.
pub fn render_batch(
    r: &Renderer,
    seabed: &Seabed,
    batch: &[ImageRequest],
    out: &Path,
    seed: u64,
) -> Result<u64, SimError> {
    render_batch_exposed(r, seabed, batch, out, seed).map(|v| v.len() as u64)
}

/// [`render_batch`], returning (image number, exposure time the frame was taken with, s) per picture,
/// in the batch's order: the configured exposure, or the shorter one automatic exposure chose.
pub fn render_batch_exposed(
    r: &Renderer,
    seabed: &Seabed,
    batch: &[ImageRequest],
    out: &Path,
    seed: u64,
) -> Result<Vec<(u64, f64)>, SimError> {
    batch
        .par_iter()
        .map(|req| {
            let pose = VehiclePose::from_eta(req.truth.eta);
            // One noise seed per image, so the bytes do not depend on batching or threads.
            let (img, exposure_s) = r.render_exposed(
                seabed,
                &pose,
                seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ req.index,
            );
            let path = out.join(crate::suite::image_file(req.index));
            let png = encode_png(&img).map_err(|source| SimError::Image {
                path: path.clone(),
                source,
            })?;
            write_atomic(&path, &png)?;
            Ok((req.index, exposure_s))
        })
        .collect()
}

/// PNG bytes of a picture (lossless; the fast deflate setting: a noisy 8-bit frame hardly compresses
/// further at the slower ones, and the encoder is a large share of a frame's cost otherwise).
pub fn encode_png(img: &image::GrayImage) -> Result<Vec<u8>, image::ImageError> {
    use image::ImageEncoder;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new_with_quality(
        &mut png,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Adaptive,
    )
    .write_image(
        img.as_raw(),
        img.width(),
        img.height(),
        image::ExtendedColorType::L8,
    )?;
    Ok(png)
}

/// The dive log's messages held back until the pictures among them are rendered, so each image event
/// carries the exposure its frame was actually taken with (automatic exposure). Used by `run_scenario`
/// and by the closed-loop `inspecsub dive`: hold every message in log order, report each rendered
/// picture with [`Self::exposed`], [`Self::flush`] after each batch, [`Self::finish`] at the end.
#[derive(Debug, Default)]
pub struct ExposureLog {
    held: std::collections::VecDeque<Message>,
    /// Exposure of rendered pictures whose event is still held, by image file.
    known: std::collections::HashMap<String, f64>,
}

impl ExposureLog {
    /// Queues messages, in log order.
    pub fn hold(&mut self, msgs: impl IntoIterator<Item = Message>) {
        self.held.extend(msgs);
    }

    /// Picture `index` was rendered with `exposure_s`.
    pub fn exposed(&mut self, index: u64, exposure_s: f64) {
        self.known.insert(crate::suite::image_file(index), exposure_s);
    }

    /// Writes the held messages up to the first picture not rendered yet.
    pub fn flush(&mut self, writer: &mut DiveWriter) -> Result<(), SimError> {
        while let Some(m) = self.held.front_mut() {
            if let Message::Image(ev) = m {
                match self.known.remove(&ev.file) {
                    Some(e) => ev.exposure_s = e,
                    None => return Ok(()),
                }
            }
            let m = self.held.pop_front().expect("front exists");
            writer.write(&m)?;
        }
        Ok(())
    }

    /// Writes whatever is left (pictures never rendered keep their configured exposure).
    pub fn finish(&mut self, writer: &mut DiveWriter) -> Result<(), SimError> {
        for m in self.held.drain(..) {
            writer.write(&m)?;
        }
        Ok(())
    }
}
