//! `inspecsub mosaic`: a dive folder (or a user's images + navigation + camera, or images alone, chained
//! into a local frame and optionally tied to the map by ground control) → `mosaic.tif` (COG),
//! `mosaic.png`, `mosaic.json`, `mosaic-ties.csv`. Parses the arguments, reads the inputs
//! ([`mosaic::inputs`]), runs [`mosaic::pipeline::run`] and shows its progress; the input formats are
//! documented in `docs/mosaic-inputs.md`.

use crate::stdout::out;
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use mosaic::pipeline::{Event, MosaicConfig, Observer};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `inspecsub mosaic`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["dive", "images", "frames", "video"])))]
pub struct MosaicArgs {
    /// Dive folder: `nav.csv` (smoothed navigation), the dive log (altitude, image events), `images/`,
    /// `camera.toml`.
    pub dive: Option<PathBuf>,
    /// Output GeoTIFF; `mosaic.png` and `mosaic.json` are written beside it with the same stem.
    /// Default: `DIVE/mosaic.tif`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Mosaic resolution, metres per pixel (default: the images' median ground sampling distance).
    #[arg(long, value_name = "M_PER_PX", value_parser = pixel_size)]
    pub resolution: Option<f64>,
    /// Georeferenced frames: a folder of GeoTIFF frames (in natural name order) whose own georeference
    /// (position, heading, pixel size, CRS) is the navigation prior. Default output:
    /// `DIR/mosaic/mosaic.tif`.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["dive", "images"])]
    pub frames: Option<PathBuf>,
    /// With `--frames`: σ of each frame's georeferenced position, m.
    #[arg(long, default_value_t = 0.1, requires = "frames")]
    pub frame_sigma_m: f64,
    /// With `--frames`: σ of each frame's georeferenced heading, degrees.
    #[arg(long, default_value_t = 1.0, requires = "frames")]
    pub frame_sigma_deg: f64,
    /// With `--frames`, or `--images` without `--camera`: the camera's horizontal field of view, degrees
    /// (without a calibration the bundle adjustment then estimates the focal length from it).
    #[arg(long, default_value_t = 42.0)]
    pub hfov_deg: f64,
    /// User data: CSV of `time,file` (paths relative to the CSV). Without `--nav` also a folder of
    /// images (natural name order), or a CSV of `file` (optional `time`) in its order: the frames are
    /// chained into a mosaic in a local frame (the first frame's up is north, its right east), in metres
    /// with `--gsd` or `--altitude`, else in pixels; `--gcps` ties it to the map. Default output without
    /// `--nav`: `mosaic/mosaic.tif` in the folder (or beside the CSV).
    #[arg(long, conflicts_with = "dive")]
    pub images: Option<PathBuf>,
    /// A video without navigation: an MP4 (H.264) file, decoded in-process; its keyframes, chosen by the
    /// overlap measured between frames, are written as PNGs with their times (`images.csv`) into
    /// `STEM-keyframes/` beside the output and chained like `--images`. Default output:
    /// `mosaic/mosaic.tif` beside the video.
    #[arg(long, value_name = "FILE.mp4", conflicts_with_all = ["dive", "images", "frames", "nav"])]
    pub video: Option<PathBuf>,
    /// With `--video`: the overlap kept between consecutive keyframes, a fraction (0.6 to 0.9; default
    /// 0.7).
    #[arg(long, value_name = "FRACTION", requires = "video")]
    pub keyframe_overlap: Option<f64>,
    /// Images without navigation: ground metres per pixel at the frames' typical altitude.
    #[arg(long, value_name = "M_PER_PX", requires = "images", conflicts_with_all = ["nav", "altitude"], value_parser = pixel_size)]
    pub gsd: Option<f64>,
    /// Images without navigation: the camera's height above the bottom, m (with the camera's focal
    /// length, from `--camera` or `--hfov-deg`, it gives the scale).
    #[arg(long, value_name = "M", requires = "images", conflicts_with = "nav")]
    pub altitude: Option<f64>,
    /// Images without navigation: ground control points, CSV `image,x,y` (the pixel in that image) and
    /// `easting,northing,epsg` (WGS 84 / UTM), `latitude,longitude` (WGS 84), or `easting,northing`
    /// alone (the site's own local frame, m), with `sigma` (m, default 0.05). Three or more.
    #[arg(long, value_name = "GCPS_CSV", requires = "images", conflicts_with = "nav")]
    pub gcps: Option<PathBuf>,
    /// User data: navigation CSV (`time,latitude,longitude,depth,altitude,yaw`, optional
    /// `roll,pitch,std_x,std_y`).
    #[arg(long, requires = "images")]
    pub nav: Option<PathBuf>,
    /// User data: camera TOML (`width,height,fx,fy,cx,cy`, optional `k1,k2,p1,p2,k3,mount_yaw_deg`; or
    /// OpenCV's `camera_matrix` and `distortion_coefficients`). Without it the camera is a pinhole of
    /// `--hfov-deg` and the bundle adjustment estimates its focal length.
    #[arg(long, requires = "images")]
    pub camera: Option<PathBuf>,
    /// TOML file with optional `[register]`, `[relief]`, `[blend]`, `[output]` and `[grid]` sections.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Largest mosaic accepted, megapixels (a guard against a typo in `--resolution`).
    #[arg(long)]
    pub max_megapixels: Option<u64>,
    /// Also blend images that registration did not link to the main part of the mosaic (they are placed
    /// by the navigation alone, decimetres off their neighbours). By default a group of linked images
    /// is kept only when it has at least a fifth of the largest group's images.
    #[arg(long)]
    pub keep_unlinked: bool,
    /// The paper's planar mosaic: no bundle adjustment, every image placed on a plane by the global
    /// alignment. By default, when the navigation has depth, the cameras are adjusted in 3D with the
    /// bottom's tie points and every image is ortho-rectified on their height map (`docs/mosaic-inputs.md`).
    #[arg(long)]
    pub planar: bool,
    /// Print each stage's wall time to stderr when it ends (for profiling a dive).
    #[arg(long)]
    pub timings: bool,
}

/// A pixel size outside any camera's reach (a micrometre to ten kilometres: frame pixels when the
/// scale is unknown, metres otherwise), refused while the arguments are read, before any work.
#[derive(Debug, thiserror::Error)]
#[error("`{0}` is not a pixel size between 1e-6 and 1e4 (metres, or frame pixels without a scale)")]
struct NotAPixelSize(String);

fn pixel_size(s: &str) -> Result<f64, NotAPixelSize> {
    let shown: String = s.chars().take(24).collect();
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| (1e-6..=1e4).contains(v))
        .ok_or(NotAPixelSize(shown))
}

/// The output's checks that need no input read: a folder or a missing parent is refused now, not after
/// the registration.
fn check_out(out: Option<&std::path::Path>) -> Result<()> {
    let Some(out) = out else { return Ok(()) };
    if out.is_dir() {
        bail!(
            "--out {} is a folder; give the GeoTIFF's file name, e.g. {}",
            out.display(),
            out.join("mosaic.tif").display()
        );
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty())
        && !parent.is_dir()
    {
        bail!(
            "--out {}: the folder {} does not exist",
            out.display(),
            parent.display()
        );
    }
    Ok(())
}

/// Runs the command.
pub fn run(args: MosaicArgs) -> Result<()> {
    check_out(args.out.as_deref())?;
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .context("--threads")?;
    }
    let mut config: MosaicConfig = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("{}", p.display()))?
        }
        None => MosaicConfig::default(),
    };
    if args.planar {
        config.register.bundle.enabled = false;
    }
    if args.resolution.is_some() {
        config.grid.resolution_m = args.resolution;
    }
    if let Some(mp) = args.max_megapixels {
        config.grid.max_megapixels = mp;
    }
    config.keep_unlinked |= args.keep_unlinked;
    if let Some(video) = args.video.clone() {
        return run_video(args, &video, config);
    }
    if let (None, Some(images)) = (&args.nav, &args.images) {
        return run_unnavigated(&args, images, config);
    }
    let (inputs, out) = match (&args.dive, &args.images, &args.nav, &args.camera) {
        _ if args.frames.is_some() => {
            let dir = args.frames.as_deref().unwrap_or(std::path::Path::new("."));
            let prior = mosaic::inputs::FramePrior {
                sigma_m: args.frame_sigma_m,
                sigma_yaw_deg: args.frame_sigma_deg,
                hfov_deg: args.hfov_deg,
            };
            (
                mosaic::inputs::frames_inputs(dir, &prior)?,
                args.out
                    .clone()
                    .unwrap_or_else(|| dir.join("mosaic").join("mosaic.tif")),
            )
        }
        (Some(dive), None, _, _) => (
            mosaic::inputs::dive_inputs(dive)?,
            args.out
                .clone()
                .unwrap_or_else(|| dive_io::DiveFolder::new(dive).mosaic_tif()),
        ),
        (None, Some(images), Some(nav), camera) => {
            let Some(out) = args.out.clone() else {
                bail!("--out is required with --images and --nav")
            };
            let source = match camera {
                Some(toml) => mosaic::inputs::CameraSource::File(toml),
                None => mosaic::inputs::CameraSource::FieldOfView(args.hfov_deg),
            };
            // Without a calibration the focal length is a guess: the adjustment estimates it, unless
            // the configuration says otherwise.
            let b = &mut config.register.bundle;
            b.estimate_focal = Some(b.estimate_focal.unwrap_or(camera.is_none()));
            (mosaic::inputs::user_inputs(images, nav, source)?, out)
        }
        _ => bail!("give either a DIVE folder, --frames DIR, or --images/--nav (and --camera)"),
    };
    let mut progress = Progress::new(args.timings);
    let products = mosaic::pipeline::run(&inputs, &config, &out, &mut progress)?;
    progress.finish();
    if let Some(f) = products
        .registration
        .stats
        .bundle
        .as_ref()
        .and_then(|b| b.calibration.as_ref())
    {
        eprintln!("{}", f.summary());
    }
    out!("{}", out.display())?;
    eprintln!(
        "wrote {} ({} images, {} covered px), {} and {}",
        out.display(),
        products.report.blend.images_used,
        products.report.blend.covered_px,
        products.report.preview.display(),
        out.with_extension("json").display()
    );
    Ok(())
}

/// `--video`: the clip's keyframes written beside the output, then the images-only path on them.
fn run_video(mut args: MosaicArgs, video: &std::path::Path, config: MosaicConfig) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| {
        let dir = video.parent().map(|p| p.to_path_buf()).unwrap_or_default();
        dir.join("mosaic").join("mosaic.tif")
    });
    let stem = out.file_stem().unwrap_or_default().to_string_lossy();
    let dir = out.with_file_name(format!("{stem}-keyframes"));
    let overlap = args
        .keyframe_overlap
        .unwrap_or(mosaic::inputs::DEFAULT_KEYFRAME_OVERLAP);
    let kf = mosaic::inputs::video_keyframes(video, &dir, overlap, &config.register)?;
    eprintln!(
        "video: {} frames of {}×{} decoded in {:.2} s ({:.1} ms a frame), overlaps tracked in {:.2} s, \
         {} keyframes at {:.0} % overlap in {}",
        kf.frames,
        kf.width,
        kf.height,
        kf.decode_s,
        1e3 * kf.decode_s / kf.frames.max(1) as f64,
        kf.track_s,
        kf.keyframes.len(),
        100.0 * overlap,
        dir.display()
    );
    args.out = Some(out);
    run_unnavigated(&args, &kf.images_csv, config)
}

/// `--images` without `--nav`: the frames chained into a layout in a local frame, the pipeline run on
/// it (tied to the map first when `--gcps` is given), the products re-stated in the local frame when
/// no map control georeferences them.
fn run_unnavigated(args: &MosaicArgs, images: &std::path::Path, mut config: MosaicConfig) -> Result<()> {
    use mosaic::inputs::Scale;
    let scale = match (args.gsd, args.altitude) {
        (Some(g), _) => Scale::Gsd(g),
        (None, Some(a)) => Scale::Altitude(a),
        (None, None) => Scale::Pixels,
    };
    let source = match &args.camera {
        Some(toml) => mosaic::inputs::CameraSource::File(toml),
        None => mosaic::inputs::CameraSource::FieldOfView(args.hfov_deg),
    };
    let out = args.out.clone().unwrap_or_else(|| {
        let dir = if images.is_dir() {
            images.to_path_buf()
        } else {
            images.parent().map(|p| p.to_path_buf()).unwrap_or_default()
        };
        dir.join("mosaic").join("mosaic.tif")
    });
    let chain_bar = std::sync::Mutex::new(Progress::new(args.timings));
    let (inputs, layout) =
        mosaic::inputs::unnavigated_inputs(images, source, scale, &config.register, &|d, t| {
            if let Ok(mut p) = chain_bar.lock() {
                p.update("chain", d, t);
            }
        })?;
    if let Ok(mut p) = chain_bar.lock() {
        p.finish();
    }
    let control = args
        .gcps
        .as_deref()
        .map(|g| mosaic::inputs::gcps::read_gcps(g, &layout.files))
        .transpose()?;
    let metric = scale.metric() || control.is_some();
    // The mosaic's resolution is in its own units: pixels of the first frame when the scale is unknown.
    let unit_m = if metric { 1.0 } else { layout.pixel_m };
    let georeferenced = control.as_ref().is_some_and(|c| c.georeferenced);
    if georeferenced {
        config.grid.resolution_m = args.resolution.or(config.grid.resolution_m);
    } else {
        // In {L} the mosaic's pixel is the resolution asked for (default: one pixel of the first frame, or
        // its ground size rounded to 0.1 mm), on the carrier grid that many metres times its scale.
        let r = match args.resolution.or(config.grid.resolution_m.map(|m| m / unit_m)) {
            Some(r) => r,
            None if metric => (layout.pixel_m * 1e4).round().max(1.0) / 1e4,
            None => 1.0,
        };
        config.grid.resolution_m = Some(r * unit_m * mosaic::inputs::CARRIER_GRID_SCALE);
    }
    let scale_says = match (&control, scale) {
        (Some(c), _) if c.georeferenced => "ground control (on the map)".to_string(),
        (Some(_), _) => "ground control (the site's local frame, m)".to_string(),
        (None, Scale::Gsd(g)) => format!("--gsd {g} m/px"),
        (None, Scale::Altitude(a)) => format!("--altitude {a} m with the camera's focal length"),
        (None, Scale::Pixels) => "unknown: the mosaic is in pixels of the first frame".to_string(),
    };
    eprintln!(
        "no navigation: {} frames chained ({} links), scale from {scale_says}",
        layout.files.len(),
        layout.links.len()
    );
    let mut progress = LocalProgress {
        inner: Progress::new(args.timings),
        unit_m: if georeferenced { None } else { Some(unit_m) },
        metric,
    };
    let (products, control_report) = match &control {
        Some(c) => {
            let (p, r) =
                mosaic::pipeline::control::run_with_control(&inputs, c, &config, &out, &mut progress)?;
            (p, Some(r))
        }
        None => (
            mosaic::pipeline::run(&inputs, &config, &out, &mut progress)?,
            None,
        ),
    };
    progress.inner.finish();
    if !georeferenced {
        let mut tifs = vec![out.clone()];
        if let Some(q) = &products.report.relief_quality {
            tifs.push(q.raster.clone());
        }
        for t in &tifs {
            mosaic::local_frame::restate_geotiff(t, &products.grid, unit_m, metric)?;
        }
        // The GIS layers are in map coordinates (UTM, WGS84), which a mosaic without georeference
        // does not have: drawn on the carrier grid they would sit somewhere on Earth, wrongly.
        let l = &products.layers;
        let map_layers = [
            l.dsm.as_ref().map(|d| d.path.clone()),
            Some(l.footprints.clone()),
            l.ties_ply.clone(),
        ];
        for path in map_layers.into_iter().flatten() {
            std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
        }
        eprintln!(
            "no map layers (DSM, footprints, tie points in UTM): the mosaic has no georeference; give --gcps for them"
        );
    }
    let note = serde_json::json!({
        "navigation": "none: the frames were chained",
        "crs": if georeferenced {
            format!("EPSG:{} (tied to the map by ground control)", products.grid.epsg)
        } else {
            "local engineering frame: x = east = the first frame's image right, y = north = its image up, \
             origin at its principal point (the `grid` section describes the carrier grid the mosaic was \
             planned on)"
                .to_string()
        },
        "units": if metric { "metre" } else { "pixel of the first frame" },
        "scale_from": scale_says,
        "nominal_pixel_m": if metric { serde_json::Value::Null } else { layout.pixel_m.into() },
        "chain": layout.links,
        "control": control_report,
    });
    mosaic::local_frame::annotate_json(&out.with_extension("json"), "local_frame", note)?;
    if let Some(r) = &control_report {
        eprintln!(
            "ground control: {} points, the chained layout {:.4} m RMS off them after a scale of {:.4} and \
             {:.2}°; the mosaic {:.4} m RMS (largest {:.4} m) after {} run(s)",
            r.mosaic.points,
            r.layout.rms_m,
            r.layout.scale,
            r.layout.rotation_deg,
            r.mosaic.rms_m,
            r.mosaic.max_m,
            r.runs
        );
    }
    out!("{}", out.display())?;
    eprintln!(
        "wrote {} ({} images, {} covered px) in {}, {} and {}",
        out.display(),
        products.report.blend.images_used,
        products.report.blend.covered_px,
        if georeferenced {
            format!("EPSG:{}", products.grid.epsg)
        } else if metric {
            "a local engineering frame (metres)".to_string()
        } else {
            "a local engineering frame (pixels)".to_string()
        },
        products.report.preview.display(),
        out.with_extension("json").display()
    );
    Ok(())
}

/// The pipeline's events for a mosaic in its local frame: the grid is told in {L}'s units, not on the
/// carrier grid it was planned on.
struct LocalProgress {
    inner: Progress,
    /// Metres of {L}'s unit; None when ground control put the mosaic on the map.
    unit_m: Option<f64>,
    metric: bool,
}

impl Observer for LocalProgress {
    fn event(&mut self, event: &Event<'_>) {
        match (event, self.unit_m) {
            (Event::Grid(g), Some(unit)) => eprintln!(
                "mosaic grid: {}×{} px at {:.6} {}/px, in the local engineering frame",
                g.grid.width,
                g.grid.height,
                g.pixel_size_m / mosaic::inputs::CARRIER_GRID_SCALE / unit,
                if self.metric { "m" } else { "px" }
            ),
            _ => self.inner.event(event),
        }
    }
}

/// The pipeline's events on the terminal: one progress bar per stage, replaced when the stage changes,
/// every message on stderr, and with `--timings` each stage's wall time when it ends.
pub struct Progress {
    bar: Option<(String, ProgressBar)>,
    /// With `--timings`: when the current stage began.
    lap_start: Option<Instant>,
}

impl Progress {
    /// Bars and messages; `timings`: also each stage's wall time.
    pub fn new(timings: bool) -> Self {
        Self {
            bar: None,
            lap_start: timings.then(Instant::now),
        }
    }

    fn lap(&mut self, what: &str) {
        if let Some(t) = &mut self.lap_start {
            let now = Instant::now();
            eprintln!("time: {what}: {:.2} s", (now - *t).as_secs_f64());
            *t = now;
        }
    }

    /// Ends the current bar.
    pub fn finish(&mut self) {
        if let Some((stage, bar)) = self.bar.take() {
            bar.finish();
            self.lap(&stage);
        }
    }

    fn update(&mut self, stage: &str, done: usize, total: usize) {
        if self.bar.as_ref().is_none_or(|(s, _)| s != stage) {
            self.finish();
            let bar = ProgressBar::new(total as u64);
            let style = ProgressStyle::with_template("{prefix:>20} [{bar:40}] {pos}/{len} {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar());
            bar.set_style(style.progress_chars("=> "));
            bar.set_prefix(stage.to_string());
            self.bar = Some((stage.to_string(), bar));
        }
        if let Some((_, bar)) = &self.bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
    }
}

impl Observer for Progress {
    fn event(&mut self, event: &Event<'_>) {
        match event {
            Event::Progress { stage, done, total } => self.update(&stage.to_string(), *done, *total),
            Event::StageEnd(stage) => {
                self.finish();
                self.lap(stage);
            }
            other => eprintln!("{other}"),
        }
    }
}
