//! The whole mosaic of a dive in one call: inputs → features → matching → pair estimation → global
//! alignment → bundle adjustment → placement screening → height map (tie points, plane sweep) →
//! linked groups → grid → ortho-rectification, exposure, seams and blending → COG GeoTIFF, preview,
//! `mosaic.json`, tie points.
//!
//! Key decision: [`run`] is the one place the stages are chained, as a sequence of named steps a reader
//! can follow top to bottom (OpenCV's stitching pipeline is the model); each step is a function of this
//! module over the previous step's plain data, and each stage behind it ([`crate::register`],
//! [`crate::relief`], [`crate::sweep`], [`crate::output`]) can be run, tested and benchmarked alone. The
//! CLI, the demo and the benchmarks call [`run`]: what a user runs is what is measured. The library says
//! what happens through typed [`Event`]s to an [`Observer`] (progress bars, messages, timings are the
//! caller's business) and never prints.

mod checkpoint;
pub mod control;

pub use checkpoint::Prepared;

use crate::blend::{BlendConfig, FileImages};
use crate::bundle::{BundleStats, TiePoint};
use crate::digest;
use crate::inputs::{CameraPrior, MosaicInputs};
use crate::output::staged::ProductSet;
use crate::output::{GeoGrid, MosaicReport, OutputConfig, ProductInputs, plan_grid, write_products};
use crate::relief::{HeightMap, HeightMapConfig, HeightMapStats};
use crate::sweep::SweepStats;
use crate::{ImagePlacement, MosaicError, RegisterConfig, Registration};
use dive_io::folder::TieRow;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// σ of the illumination levelling of a dive's mosaic, m: five times the longest mussel shell, a third
/// of a frame's footprint at the survey altitude, so that the lights' fall-off is levelled and the
/// shells' contrast is kept.
pub const LEVEL_SCALE_M: f64 = 0.15;

/// Every parameter of the mosaic, one TOML section per stage (`inspecsub mosaic --config FILE`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MosaicConfig {
    /// Features, pairs, global alignment, bundle adjustment.
    pub register: RegisterConfig,
    /// The height map of the bottom and its plane sweep.
    pub relief: HeightMapConfig,
    /// Ortho-rectification, exposure, seams and blending.
    pub blend: BlendConfig,
    /// The GeoTIFF and preview.
    pub output: OutputConfig,
    /// The mosaic's raster.
    pub grid: GridConfig,
    /// Also blend images that registration did not link to the main part of the mosaic (they are
    /// placed by the navigation alone, decimetres off their neighbours). By default, when there is no
    /// height map, a group of linked images is kept only when it has at least a fifth of the largest
    /// group's images.
    pub keep_unlinked: bool,
}

impl Default for MosaicConfig {
    fn default() -> Self {
        Self {
            register: RegisterConfig::default(),
            relief: HeightMapConfig::default(),
            blend: BlendConfig {
                level_scale_m: Some(LEVEL_SCALE_M),
                ..BlendConfig::default()
            },
            output: OutputConfig::default(),
            grid: GridConfig::default(),
            keep_unlinked: false,
        }
    }
}

/// The mosaic's raster.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    /// Metres per pixel; `None`: the images' median ground sampling distance.
    pub resolution_m: Option<f64>,
    /// Largest mosaic accepted, megapixels (a guard against a typo in the resolution).
    pub max_megapixels: u64,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            resolution_m: None,
            max_megapixels: 4000,
        }
    }
}

/// The step of the pipeline that left an image out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LeftOutBy {
    /// The inputs: no pose could be given to it.
    Inputs,
    /// The registration (unreadable, no texture).
    Registration,
    /// The screening of placements the blend cannot draw.
    Screening,
    /// The blend itself.
    Blend,
}

/// What the pipeline tells its observer, in the order it happens.
#[derive(Debug)]
pub enum Event<'a> {
    /// An image left out, and why.
    LeftOut {
        /// The step that left it out.
        by: LeftOutBy,
        /// The image and the reason.
        what: &'a str,
    },
    /// The images with a pose prior (navigation, or a chained layout) the pipeline starts from.
    Images(usize),
    /// Progress within a stage (`stage` changes when a new one begins).
    Progress {
        /// The stage.
        stage: Stage<'a>,
        /// Items done.
        done: usize,
        /// Items in the stage.
        total: usize,
    },
    /// A stage ended (for timings).
    StageEnd(&'a str),
    /// The registration's pair graph.
    Registered {
        /// Pairs registered.
        pairs: usize,
        /// RMS after the global alignment, px.
        rms_px: f64,
        /// Rounds of loop detection.
        loop_rounds: usize,
    },
    /// The bundle adjustment's figures.
    Bundle(&'a BundleStats),
    /// The tie points' height map.
    HeightMap {
        /// What gridding did.
        stats: &'a HeightMapStats,
        /// Tie points offered.
        ties: usize,
        /// Its configuration.
        config: &'a HeightMapConfig,
    },
    /// No height map: every image is placed on its own plane.
    NoHeightMap(&'a str),
    /// The plane sweep's refinement of the height map.
    Sweep {
        /// Images swept.
        images: usize,
        /// What it did.
        stats: &'a SweepStats,
    },
    /// The plane sweep could not run: the tie points' map is used.
    SweepNotRun(&'a str),
    /// Images not linked by registration to a large enough group, left out.
    Unlinked {
        /// How many.
        dropped: usize,
        /// The smallest group kept, images.
        min_group: usize,
    },
    /// The mosaic's grid.
    Grid(&'a GeoGrid),
    /// The tie points' CSV written.
    WroteTies(&'a Path),
    /// Everything before the blend read back from this checkpoint: the run starts at the blend.
    Resumed(&'a Path),
}

impl std::fmt::Display for Event<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Event::LeftOut { by, what } => match by {
                LeftOutBy::Inputs | LeftOutBy::Registration => write!(f, "left out: {what}"),
                LeftOutBy::Screening => write!(f, "left out of the mosaic: {what}"),
                LeftOutBy::Blend => write!(f, "left out of the blend: {what}"),
            },
            Event::Images(n) => write!(f, "{n} images with a pose prior"),
            Event::Progress { stage, done, total } => write!(f, "{stage}: {done}/{total}"),
            Event::StageEnd(stage) => write!(f, "{stage}: done"),
            Event::Registered {
                pairs,
                rms_px,
                loop_rounds,
            } => write!(
                f,
                "registration: {pairs} pairs, RMS {rms_px:.2} px after global alignment, {loop_rounds} loop rounds"
            ),
            Event::Bundle(b) => {
                write!(
                    f,
                    "bundle adjustment: {} tie points in {} images, RMS {:.2} px; scale from {} soundings ({} dropped: \
                     their first return is not on the bottom the tie points describe)",
                    b.points, b.cameras_tied, b.rms_px, b.soundings, b.soundings_rejected
                )?;
                match &b.scale {
                    Some(check) => write!(f, "; {check}"),
                    None => write!(f, "; no sounding: the scale is the navigation's baselines alone"),
                }
            }
            Event::HeightMap { stats, ties, config } => {
                write!(
                    f,
                    "height map: {} of {ties} tie points gridded ({} rejected as outliers), {} cells of {} m \
                     measured, {} filled; ",
                    stats.points, stats.rejected, stats.cells_measured, config.cell_m, stats.cells_filled,
                )?;
                if config.strict {
                    write!(
                        f,
                        "the mosaic is drawn within {} m of a measured cell",
                        config.max_gap_m
                    )
                } else {
                    write!(
                        f,
                        "the mosaic is drawn on it everywhere, trusted within {} m of a measured cell",
                        config.max_gap_m
                    )
                }
            }
            Event::NoHeightMap(why) => {
                write!(
                    f,
                    "no height map ({why}): every image is placed on its own plane instead"
                )
            }
            Event::Sweep { images, stats } => write!(
                f,
                "height map sweep over {images} images: {} nodes swept, {} accepted ({} confirmed the tie points, {} \
                 corrected them, {} measured where they had none, {} dropped as lone)",
                stats.swept, stats.confident, stats.confirmed, stats.corrected, stats.added, stats.dropped
            ),
            Event::SweepNotRun(why) => {
                write!(f, "height map sweep not run ({why}): the tie points' map is used")
            }
            Event::Unlinked { dropped, min_group } => write!(
                f,
                "left out of the mosaic: {dropped} images not linked by registration to a group of at \
                 least {min_group} images (placed by the navigation alone; keep_unlinked blends them)"
            ),
            Event::Grid(g) => write!(
                f,
                "mosaic grid: {}×{} px at {} m/px, EPSG:{} (UTM {}{})",
                g.grid.width,
                g.grid.height,
                g.pixel_size_m,
                g.epsg,
                g.zone,
                if g.north { 'N' } else { 'S' }
            ),
            Event::WroteTies(p) => write!(f, "wrote {} (the bundle adjustment's tie points)", p.display()),
            Event::Resumed(p) => write!(
                f,
                "resumed from {}: registration, bundle adjustment and height map as the last run left them; \
                 starting at the blend",
                p.display()
            ),
        }
    }
}

/// A stage that reports progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage<'a> {
    /// A step of the registration.
    Register(crate::register::Stage),
    /// A step of drawing and writing the products, by name.
    Products(&'a str),
}

impl std::fmt::Display for Stage<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stage::Register(s) => write!(f, "{s:?}"),
            Stage::Products(s) => f.write_str(s),
        }
    }
}

/// Whoever follows the pipeline: a CLI's progress bars and messages, a benchmark's clock, a test.
/// `Send` because the parallel stages report from worker threads (through a lock).
pub trait Observer: Send {
    /// One event, in order.
    fn event(&mut self, event: &Event<'_>);
}

/// An observer that ignores everything.
#[derive(Debug, Default)]
pub struct Quiet;

impl Observer for Quiet {
    fn event(&mut self, _: &Event<'_>) {}
}

/// What went wrong in the pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// No image could be given a pose.
    #[error("no image has navigation: nothing to mosaic")]
    NoImages,
    /// The registration failed.
    #[error("registration: {0}")]
    Registration(#[from] MosaicError),
    /// Planning the grid or writing the products failed.
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
    /// A product of the dive folder could not be written.
    #[error(transparent)]
    Folder(#[from] dive_io::FolderError),
    /// A file could not be written.
    #[error("writing {}: {source}", file.display())]
    Write {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// What [`run`] made.
#[derive(Debug)]
pub struct Products {
    /// The registration: pair graph, placements, tie points, statistics.
    pub registration: Registration,
    /// The placements drawn into the mosaic.
    pub placements: Vec<ImagePlacement>,
    /// The bottom's height map the images were ortho-rectified on, when there was one.
    pub relief: Option<HeightMap>,
    /// The mosaic's grid.
    pub grid: GeoGrid,
    /// The content of `mosaic.json`.
    pub report: MosaicReport,
    /// The GeoTIFF written.
    pub tif: PathBuf,
    /// The tie points' CSV, when the bundle adjustment made tie points.
    pub ties: Option<PathBuf>,
    /// The GIS layers beside the mosaic: DSM, footprints, tie points' PLY.
    pub layers: crate::output::Layers,
}

/// The observer behind a lock, so that the parallel stages can report.
struct Shared<'o>(Mutex<&'o mut dyn Observer>);

impl Shared<'_> {
    fn send(&self, event: Event<'_>) {
        // A poisoned lock means an observer panicked: its messages are lost, the mosaic is not.
        if let Ok(mut o) = self.0.lock() {
            o.event(&event);
        }
    }

    fn left_out(&self, by: LeftOutBy, what: &str) {
        self.send(Event::LeftOut { by, what });
    }
}

/// Makes the mosaic of `inputs` into `out` (a `.tif`; `.png`, `.json` and `-ties.csv` beside it with
/// the same stem), telling `observer` what happens.
pub fn run(
    inputs: &MosaicInputs,
    config: &MosaicConfig,
    out: &Path,
    observer: &mut dyn Observer,
) -> Result<Products, PipelineError> {
    run_resumable(inputs, config, out, None, observer)
}

/// Where [`run_resumable`] keeps its checkpoint before the blend, and the digest of the inputs' content
/// (images, navigation, camera: what the caller read them from) that keys it with the configuration.
#[derive(Debug, Clone, Copy)]
pub struct Resume<'a> {
    /// The checkpoint file (e.g. `DIVE/.inspecsub/mosaic-prepared.cbor`).
    pub checkpoint: &'a Path,
    /// Digest of the content of every file the inputs were read from.
    pub inputs_digest: &'a str,
}

/// [`run`], resumable: with `resume`, everything before the blend (registration, bundle adjustment,
/// height map, screening, grid) is saved to a checkpoint keyed by the inputs' digest and the
/// configuration of those steps, and a later run with the same key starts at the blend. The products
/// are written as one set ([`crate::output::staged`]): a run stopped at any point leaves the previous
/// set whole, or the previous set and a hidden staging folder.
pub fn run_resumable(
    inputs: &MosaicInputs,
    config: &MosaicConfig,
    out: &Path,
    resume: Option<Resume<'_>>,
    observer: &mut dyn Observer,
) -> Result<Products, PipelineError> {
    let obs = Shared(Mutex::new(observer));
    for why in &inputs.left_out {
        obs.left_out(LeftOutBy::Inputs, why);
    }
    if inputs.poses.is_empty() {
        return Err(PipelineError::NoImages);
    }
    obs.send(Event::Images(inputs.poses.len()));
    let resolved;
    let config = match self_calibration(inputs, config) {
        Some(c) => {
            resolved = c;
            &resolved
        }
        None => config,
    };
    let key = resume.map(|r| checkpoint_key(r.inputs_digest, inputs, config));
    let loaded = resume
        .zip(key.as_deref())
        .and_then(|(r, k)| checkpoint::load(r.checkpoint, k));
    let prepared = match (loaded, resume) {
        (Some(p), Some(r)) => {
            obs.send(Event::Resumed(r.checkpoint));
            for s in &p.registration.skipped {
                obs.left_out(
                    LeftOutBy::Registration,
                    &format!("{}: {}", s.file.display(), s.reason),
                );
            }
            p
        }
        _ => {
            let p = prepare(inputs, config, &obs)?;
            if let Some((r, k)) = resume.zip(key.as_deref()) {
                checkpoint::save(r.checkpoint, k, &p)?;
            }
            p
        }
    };
    let products = ProductSet::begin(out)?;
    let staged = products.staged_tif();
    let mut report = draw(&prepared, &config.blend, &config.output, &staged, &obs)?;
    let staged_ties = write_ties(&prepared.registration.tie_points, &staged)?;
    let mut layers = crate::output::write_layers(
        &crate::output::LayerInputs {
            registration: &prepared.registration,
            drawn: &prepared.placements,
            relief: prepared.relief.as_ref(),
            camera: &prepared.camera,
            grid: &prepared.grid,
            output: &config.output,
        },
        &staged,
    )?;
    // `mosaic.json` names the products where they will be, not where they were written.
    report.geotiff = products.final_path(&report.geotiff);
    report.preview = products.final_path(&report.preview);
    if let Some(q) = &mut report.relief_quality {
        q.raster = products.final_path(&q.raster);
    }
    crate::output::write_report_json(&report, &staged.with_extension("json"))?;
    let ties = staged_ties.map(|t| products.final_path(&t));
    if let Some(d) = &mut layers.dsm {
        d.path = products.final_path(&d.path);
    }
    layers.footprints = products.final_path(&layers.footprints);
    layers.ties_ply = layers.ties_ply.map(|t| products.final_path(&t));
    products.commit()?;
    if let Some(t) = &ties {
        obs.send(Event::WroteTies(t));
    }
    for (file, why) in &report.blend.images_skipped {
        obs.left_out(LeftOutBy::Blend, &format!("{}: {why}", file.display()));
    }
    let Prepared {
        registration,
        placements,
        relief,
        grid,
        ..
    } = prepared;
    Ok(Products {
        registration,
        placements,
        relief,
        grid,
        report,
        tif: out.to_path_buf(),
        ties,
        layers,
    })
}

/// The checkpoint's key: the inputs' content digest, the poses and camera read from them, and the
/// configuration of every step before the blend (the feature cache's folder left out: it changes
/// where features are kept, not what they are), with the library's version.
fn checkpoint_key(inputs_digest: &str, inputs: &MosaicInputs, config: &MosaicConfig) -> String {
    let mut register = config.register.clone();
    register.cache_dir = None;
    digest::sha256_hex(
        format!(
            "inspecsub-mosaic {}\n{inputs_digest}\n{:?}\n{:?}\n{:?}\n{:?}\n{register:?}\n{:?}\n{:?}\n{}",
            env!("CARGO_PKG_VERSION"),
            inputs.poses,
            inputs.camera,
            inputs.calibration,
            inputs.frame,
            config.relief,
            config.grid,
            config.keep_unlinked
        )
        .as_bytes(),
    )
}

/// Everything before the blend: registration, screening, height map, linked groups, grid.
fn prepare(
    inputs: &MosaicInputs,
    config: &MosaicConfig,
    obs: &Shared<'_>,
) -> Result<Prepared, PipelineError> {
    let registration = register_images(inputs, config, obs)?;
    // A focal length the bundle adjustment estimated is the camera of every stage after it.
    let calibrated;
    let inputs = match &registration.camera {
        Some(camera) => {
            calibrated = MosaicInputs {
                camera: camera.clone(),
                ..inputs.clone()
            };
            &calibrated
        }
        None => inputs,
    };
    let drawable = screen(&registration, inputs, obs);
    let relief = height_map(&registration, &drawable.placements, inputs, config, obs);
    let placements = if config.keep_unlinked || relief.is_some() {
        drawable.placements
    } else {
        linked_groups(&registration, drawable, obs)
    };
    let grid = plan_grid(
        &placements,
        &inputs.camera,
        &inputs.frame,
        config.grid.resolution_m,
        config.grid.max_megapixels.saturating_mul(1_000_000),
    )?;
    obs.send(Event::Grid(&grid));
    Ok(Prepared {
        camera: inputs.camera.clone(),
        registration,
        placements,
        relief,
        grid,
    })
}

/// The configuration with the self-calibration on, when the camera is a guess
/// ([`MosaicInputs::calibration`]) and `[register.bundle] estimate_focal` leaves it to the inputs: the
/// radial distortion is then estimated, and the focal length too unless the ground pixel size is known,
/// as photogrammetry suites do with an unknown camera. A real lens behind a flat port has a strong
/// pincushion that, left unmodelled, domes a survey: the cameras tilt outward by degrees and the bottom
/// recedes, and the scale with it.
fn self_calibration(inputs: &MosaicInputs, config: &MosaicConfig) -> Option<MosaicConfig> {
    /// The focal length's σ when it is held, relative.
    const HELD: f64 = 1e-4;
    if inputs.calibration == CameraPrior::Calibrated || config.register.bundle.estimate_focal.is_some() {
        return None;
    }
    let mut c = config.clone();
    let b = &mut c.register.bundle;
    b.estimate_focal = Some(true);
    b.estimate_distortion = true;
    if inputs.calibration == CameraPrior::PixelSize {
        b.sigma_focal_rel = HELD;
    }
    Some(c)
}

/// Features, pairs, global alignment, loops and the bundle adjustment ([`crate::register`]).
fn register_images(
    inputs: &MosaicInputs,
    config: &MosaicConfig,
    obs: &Shared<'_>,
) -> Result<Registration, PipelineError> {
    let registration = crate::register(
        &inputs.poses,
        &inputs.camera,
        &config.register,
        &|p: crate::register::Progress| {
            obs.send(Event::Progress {
                stage: Stage::Register(p.stage),
                done: p.done,
                total: p.total,
            })
        },
    )?;
    obs.send(Event::StageEnd(
        "registration (from the last stage: the bundle adjustment)",
    ));
    for s in &registration.skipped {
        obs.left_out(
            LeftOutBy::Registration,
            &format!("{}: {}", s.file.display(), s.reason),
        );
    }
    obs.send(Event::Registered {
        pairs: registration.pairs.len(),
        rms_px: registration.stats.rms_px,
        loop_rounds: registration.stats.loop_iterations,
    });
    Ok(registration)
}

/// The placements the blend can draw, and their indices among the registration's.
struct Drawable {
    placements: Vec<ImagePlacement>,
    index: Vec<usize>,
}

/// Leaves out the placements the blend cannot draw ([`crate::output::screen_placements`]) before they
/// size the grid.
fn screen(registration: &Registration, inputs: &MosaicInputs, obs: &Shared<'_>) -> Drawable {
    let problems = crate::output::screen_placements(&registration.placements, &inputs.camera);
    let index: Vec<usize> = (0..registration.placements.len())
        .filter(|&i| match &problems[i] {
            Some(why) => {
                let file = registration.placements[i].file.display();
                obs.left_out(LeftOutBy::Screening, &format!("{file}: {why}"));
                false
            }
            None => true,
        })
        .collect();
    let placements = index
        .iter()
        .map(|&i| registration.placements[i].clone())
        .collect();
    Drawable { placements, index }
}

/// The bottom's height map from the bundle adjustment's tie points, refined by the plane sweep over the
/// images when `[relief.sweep]` asks for it; `None` without a bundle adjustment or with too few tie
/// points to grid (a dive of a few frames), when every image keeps its own plane.
fn height_map(
    registration: &Registration,
    drawable: &[ImagePlacement],
    inputs: &MosaicInputs,
    config: &MosaicConfig,
    obs: &Shared<'_>,
) -> Option<HeightMap> {
    let bundle = registration.stats.bundle.as_ref()?;
    if registration.tie_points.is_empty() {
        return None;
    }
    obs.send(Event::Bundle(bundle));
    let relief = &config.relief;
    let cover = footprints_extent(drawable, &inputs.camera);
    let map = match HeightMap::from_tie_points_covering(&registration.tie_points, relief, cover) {
        Ok((map, stats)) => {
            obs.send(Event::HeightMap {
                stats: &stats,
                ties: registration.tie_points.len(),
                config: relief,
            });
            map
        }
        Err(e) => {
            obs.send(Event::NoHeightMap(&e.to_string()));
            return None;
        }
    };
    if !relief.sweep.enabled {
        return Some(map.with_strict_drawing(relief.strict));
    }
    let images = crate::sweep::load_images(drawable, &FileImages, relief.sweep.image_scale);
    let out = match crate::sweep::refine_height_map(&map, &images, &inputs.camera, relief, &relief.sweep) {
        Ok((refined, stats)) => {
            obs.send(Event::Sweep {
                images: images.len(),
                stats: &stats,
            });
            refined
        }
        Err(e) => {
            obs.send(Event::SweepNotRun(&e.to_string()));
            map
        }
    };
    obs.send(Event::StageEnd("height map sweep"));
    Some(out.with_strict_drawing(relief.strict))
}

/// North min, north max, east min, east max (m, {W}) of the images' footprints on their planes: the
/// bottom the height map must give a surface to.
fn footprints_extent(placements: &[ImagePlacement], camera: &types::CameraModel) -> Option<[f64; 4]> {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let corners = [[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]];
    let mut extent: Option<[f64; 4]> = None;
    for p in placements {
        for c in corners {
            let [n, e] = crate::homography::apply(&p.image_to_world, c);
            if !(n.is_finite() && e.is_finite()) {
                continue;
            }
            let x = extent.get_or_insert([n, n, e, e]);
            *x = [x[0].min(n), x[1].max(n), x[2].min(e), x[3].max(e)];
        }
    }
    extent
}

/// Without a height map the planar placements of images registration did not link to the main part of
/// the mosaic rest on the navigation alone, decimetres off their neighbours: a group of linked images
/// is kept only when it has at least a fifth of the largest group's images.
fn linked_groups(registration: &Registration, drawable: Drawable, obs: &Shared<'_>) -> Vec<ImagePlacement> {
    let part = registration.linked_parts();
    let mut size: HashMap<usize, usize> = HashMap::new();
    for &k in &part {
        *size.entry(k).or_default() += 1;
    }
    let largest = size.values().copied().max().unwrap_or(0);
    let keep: Vec<bool> = part.iter().map(|k| 5 * size[k] >= largest).collect();
    let dropped = keep.iter().filter(|&&k| !k).count();
    let Drawable {
        mut placements,
        index,
    } = drawable;
    if dropped > 0 {
        obs.send(Event::Unlinked {
            dropped,
            min_group: largest.div_ceil(5),
        });
        // `keep` follows the registration's placements, `placements` only the drawable ones.
        let mut k = index.iter().map(|&i| keep[i]);
        placements.retain(|_| k.next().unwrap_or(true));
    }
    placements
}

/// Ortho-rectifies, levels, blends and writes the GeoTIFF, the preview and `mosaic.json`
/// ([`crate::output::write_products`]).
fn draw(
    prepared: &Prepared,
    blend: &BlendConfig,
    output: &OutputConfig,
    out: &Path,
    obs: &Shared<'_>,
) -> Result<MosaicReport, PipelineError> {
    let report = write_products(
        ProductInputs {
            placements: &prepared.placements,
            registration: Some(&prepared.registration),
            camera: &prepared.camera,
            source: &FileImages,
            grid: &prepared.grid,
            blend,
            output,
            relief: prepared.relief.as_ref(),
        },
        out,
        &|stage, done, total| {
            obs.send(Event::Progress {
                stage: Stage::Products(stage),
                done,
                total,
            })
        },
    )?;
    obs.send(Event::StageEnd("writing"));
    Ok(report)
}

/// Writes the bundle adjustment's tie points beside the mosaic, when there are any.
fn write_ties(ties: &[TiePoint], out: &Path) -> Result<Option<PathBuf>, PipelineError> {
    if ties.is_empty() {
        return Ok(None);
    }
    // The sparse point cloud of the bottom in {W} (the dive's local frame), the images that see each
    // point and its reprojection error.
    let path = dive_io::folder::ties_beside(out);
    let rows: Vec<TieRow> = ties
        .iter()
        .map(|t| TieRow::at(t.position, t.views, t.rms_px))
        .collect();
    dive_io::folder::write_rows(&path, &rows)?;
    Ok(Some(path))
}
