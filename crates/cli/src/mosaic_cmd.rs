//! `inspecsub mosaic`: a dive folder (or a user's images + navigation + camera) → `mosaic.tif` (COG),
//! `mosaic.png`, `mosaic.json`, `mosaic-ties.csv`. Parses the arguments, reads the inputs
//! ([`mosaic::inputs`]), runs [`mosaic::pipeline::run`] and shows its progress; the input formats are
//! documented in `docs/mosaic-inputs.md`.

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use mosaic::pipeline::{Event, MosaicConfig, Observer};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `inspecsub mosaic`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["dive", "images", "frames"])))]
pub struct MosaicArgs {
    /// Dive folder: `nav.csv` (smoothed navigation), the dive log (altitude, image events), `images/`,
    /// `camera.toml`.
    pub dive: Option<PathBuf>,
    /// Output GeoTIFF; `mosaic.png` and `mosaic.json` are written beside it with the same stem.
    /// Default: `DIVE/mosaic.tif`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Mosaic resolution, metres per pixel (default: the images' median ground sampling distance).
    #[arg(long, value_name = "M_PER_PX")]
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
    /// User data: CSV of `time,file` (paths relative to the CSV).
    #[arg(long, requires_all = ["nav", "out"], conflicts_with = "dive")]
    pub images: Option<PathBuf>,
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

/// Runs the command.
pub fn run(args: MosaicArgs) -> Result<()> {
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
                bail!("--out is required with --images")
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
    println!("{}", out.display());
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
