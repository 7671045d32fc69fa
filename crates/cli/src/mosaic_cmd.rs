//! `inspecsub mosaic`: a dive folder (or a user's images + navigation + camera) → `mosaic.tif` (COG),
//! `mosaic.png`, `mosaic.json`. Reads the inputs, builds one `PoseInput` per image, and calls
//! `mosaic::register`, `mosaic::output::plan_grid` and `mosaic::output::write_products`. The input
//! formats are documented in `docs/mosaic-inputs.md`.

use anyhow::{Context, Result, anyhow, bail};
use indicatif::{ProgressBar, ProgressStyle};
use mosaic::PoseInput;
use mosaic::blend::{BlendConfig, FileImages};
use mosaic::output::{OutputConfig, ProductInputs, plan_grid, write_products};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use types::{CameraModel, Geodetic};

/// Arguments of `inspecsub mosaic`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["dive", "images"])))]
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
    /// User data: CSV of `time,file` (paths relative to the CSV).
    #[arg(long, requires_all = ["nav", "camera", "out"], conflicts_with = "dive")]
    pub images: Option<PathBuf>,
    /// User data: navigation CSV (`time,latitude,longitude,depth,altitude,yaw`, optional
    /// `roll,pitch,std_x,std_y`).
    #[arg(long, requires = "images")]
    pub nav: Option<PathBuf>,
    /// User data: camera TOML (`width,height,fx,fy,cx,cy`, optional `k1,k2,p1,p2,k3,mount_yaw_deg`).
    #[arg(long, requires = "images")]
    pub camera: Option<PathBuf>,
    /// TOML file with optional `[register]`, `[blend]` and `[output]` sections.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Largest mosaic accepted, megapixels (a guard against a typo in `--resolution`).
    #[arg(long, default_value_t = 4000)]
    pub max_megapixels: u64,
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

#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct PipelineConfig {
    register: mosaic::RegisterConfig,
    relief: mosaic::relief::HeightMapConfig,
    blend: BlendConfig,
    output: OutputConfig,
}

/// σ of the illumination levelling of a dive's mosaic, m: five times the longest mussel shell, a
/// third of a frame's footprint at the survey altitude.
const LEVEL_SCALE_M: f64 = 0.15;

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            register: mosaic::RegisterConfig::default(),
            relief: Default::default(),
            blend: BlendConfig {
                level_scale_m: Some(LEVEL_SCALE_M),
                ..BlendConfig::default()
            },
            output: OutputConfig::default(),
        }
    }
}

/// Runs the command.
pub fn run(args: MosaicArgs) -> Result<()> {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .context("--threads")?;
    }
    let mut config: PipelineConfig = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("{}", p.display()))?
        }
        None => PipelineConfig::default(),
    };
    let inputs = match (&args.dive, &args.images) {
        (Some(dive), None) => dive_inputs(dive)?,
        (None, Some(images)) => user_inputs(
            images,
            args.nav.as_deref().expect("clap"),
            args.camera.as_deref().expect("clap"),
        )?,
        _ => bail!("give either a DIVE folder or --images/--nav/--camera"),
    };
    let out = match (&args.out, &args.dive) {
        (Some(o), _) => o.clone(),
        (None, Some(d)) => d.join("mosaic.tif"),
        (None, None) => bail!("--out is required with --images"),
    };
    for why in &inputs.left_out {
        eprintln!("left out: {why}");
    }
    if inputs.poses.is_empty() {
        bail!("no image has navigation: nothing to mosaic");
    }
    eprintln!("{} images with navigation", inputs.poses.len());

    if args.planar {
        config.register.bundle.enabled = false;
    }
    let bars = Bars {
        timings: args.timings.then(|| Mutex::new(std::time::Instant::now())),
        ..Bars::default()
    };
    let registration = mosaic::register(
        &inputs.poses,
        &inputs.camera,
        &config.register,
        &|p: mosaic::register::Progress| bars.update(&format!("{:?}", p.stage), p.done, p.total),
    )
    .context("registration")?;
    bars.finish();
    bars.lap("registration (from the last stage: the bundle adjustment)");
    for s in &registration.skipped {
        eprintln!("left out: {}: {}", s.file.display(), s.reason);
    }
    eprintln!(
        "registration: {} pairs, RMS {:.2} px after global alignment, {} loop rounds",
        registration.pairs.len(),
        registration.stats.rms_px,
        registration.stats.loop_iterations
    );
    // Placements the blend cannot draw are left out here, before they size the grid.
    let problems = mosaic::output::screen_placements(&registration.placements, &inputs.camera);
    let drawable_index: Vec<usize> = (0..registration.placements.len())
        .filter(|&i| match &problems[i] {
            Some(why) => {
                eprintln!(
                    "left out of the mosaic: {}: {why}",
                    registration.placements[i].file.display()
                );
                false
            }
            None => true,
        })
        .collect();
    let drawable: Vec<mosaic::ImagePlacement> = drawable_index
        .iter()
        .map(|&i| registration.placements[i].clone())
        .collect();
    let relief = match registration.stats.bundle.as_ref() {
        Some(b) if !registration.tie_points.is_empty() => {
            eprintln!(
                "bundle adjustment: {} tie points in {} images, RMS {:.2} px; scale from {} soundings ({} dropped: \
                 their first return is not on the bottom the tie points describe)",
                b.points, b.cameras_tied, b.rms_px, b.soundings, b.soundings_rejected
            );
            match mosaic::relief::HeightMap::from_tie_points(&registration.tie_points, &config.relief) {
                Ok((map, st)) => {
                    eprintln!(
                        "height map: {} of {} tie points gridded ({} rejected as outliers), {} cells of {} m \
                         measured, {} filled; the mosaic is drawn within {} m of a measured cell",
                        st.points,
                        registration.tie_points.len(),
                        st.rejected,
                        st.cells_measured,
                        config.relief.cell_m,
                        st.cells_filled,
                        config.relief.max_gap_m
                    );
                    Some(sweep_relief(
                        map,
                        &drawable,
                        &inputs.camera,
                        &config.relief,
                        &bars,
                    ))
                }
                // Too few tie points to grid (a dive of a few frames): the images keep their planes.
                Err(e) => {
                    eprintln!("no height map ({e}): every image is placed on its own plane instead");
                    None
                }
            }
        }
        _ => None,
    };
    let mut placements = drawable;
    if !args.keep_unlinked && relief.is_none() {
        let part = registration.linked_parts();
        let mut size: HashMap<usize, usize> = HashMap::new();
        for &k in &part {
            *size.entry(k).or_default() += 1;
        }
        let largest = size.values().copied().max().unwrap_or(0);
        let keep: Vec<bool> = part.iter().map(|k| 5 * size[k] >= largest).collect();
        let dropped = keep.iter().filter(|&&k| !k).count();
        if dropped > 0 {
            eprintln!(
                "left out of the mosaic: {dropped} images not linked by registration to a group of at \
                 least {} images (placed by the navigation alone; --keep-unlinked blends them)",
                largest.div_ceil(5)
            );
            // `keep` follows the registration's placements, `placements` only the drawable ones.
            let mut k = drawable_index.iter().map(|&i| keep[i]);
            placements.retain(|_| k.next().expect("one flag per placement"));
        }
    }
    let grid = plan_grid(
        &placements,
        &inputs.camera,
        &inputs.frame,
        args.resolution,
        args.max_megapixels.saturating_mul(1_000_000),
    )?;
    eprintln!(
        "mosaic grid: {}×{} px at {} m/px, EPSG:{} (UTM {}{})",
        grid.grid.width,
        grid.grid.height,
        grid.pixel_size_m,
        grid.epsg,
        grid.zone,
        if grid.north { 'N' } else { 'S' }
    );
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let report = write_products(
        ProductInputs {
            placements: &placements,
            registration: Some(&registration),
            camera: &inputs.camera,
            source: &FileImages,
            grid: &grid,
            blend: &config.blend,
            output: &config.output,
            relief: relief.as_ref(),
        },
        &out,
        &|stage, done, total| bars.update(stage, done, total),
    )?;
    bars.finish();
    bars.lap("writing");
    if !registration.tie_points.is_empty() {
        let ties = tie_points_path(&out);
        write_tie_points(&ties, &registration.tie_points)
            .with_context(|| format!("writing {}", ties.display()))?;
        eprintln!("wrote {} (the bundle adjustment's tie points)", ties.display());
    }
    for (file, why) in &report.blend.images_skipped {
        eprintln!("left out of the blend: {}: {why}", file.display());
    }
    println!("{}", out.display());
    eprintln!(
        "wrote {} ({} images, {} covered px), {} and {}",
        out.display(),
        report.blend.images_used,
        report.blend.covered_px,
        report.preview.display(),
        out.with_extension("json").display()
    );
    Ok(())
}

/// The tie points' height map refined by the plane sweep over the images ([`mosaic::sweep`]) when
/// `[relief.sweep]` asks for it; the map as it is when the sweep cannot run.
fn sweep_relief(
    map: mosaic::relief::HeightMap,
    placements: &[mosaic::ImagePlacement],
    camera: &types::CameraModel,
    relief: &mosaic::relief::HeightMapConfig,
    bars: &Bars,
) -> mosaic::relief::HeightMap {
    let cfg = &relief.sweep;
    if !cfg.enabled {
        return map;
    }
    let images = mosaic::sweep::load_images(placements, &FileImages, cfg.image_scale);
    let out = match mosaic::sweep::refine_height_map(&map, &images, camera, relief, cfg) {
        Ok((refined, st)) => {
            eprintln!(
                "height map sweep over {} images: {} nodes swept, {} accepted ({} confirmed the tie points, {} \
                 corrected them, {} measured where they had none, {} dropped as lone)",
                images.len(),
                st.swept,
                st.confident,
                st.confirmed,
                st.corrected,
                st.added,
                st.dropped
            );
            refined
        }
        Err(e) => {
            eprintln!("height map sweep not run ({e}): the tie points' map is used");
            map
        }
    };
    bars.lap("height map sweep");
    out
}

/// `DIR/STEM-ties.csv` beside `DIR/STEM.tif`.
pub fn tie_points_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or("mosaic".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}-ties.csv"))
}

/// The sparse point cloud of the bottom: `north_m,east_m,down_m` in {W} (the dive's local frame),
/// the images that see each point and its reprojection error.
fn write_tie_points(path: &Path, ties: &[mosaic::bundle::TiePoint]) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(f, "north_m,east_m,down_m,views,rms_px")?;
    for t in ties {
        let [n, e, d] = t.position;
        writeln!(f, "{n:.5},{e:.5},{d:.5},{},{:.3}", t.views, t.rms_px)?;
    }
    f.flush()
}

/// One progress bar per stage, replaced when the stage changes.
#[derive(Default)]
struct Bars {
    current: Mutex<Option<(String, ProgressBar)>>,
    /// With `--timings`: when the current stage began.
    timings: Option<Mutex<std::time::Instant>>,
}

impl Bars {
    /// With `--timings`, prints the wall time since the last lap under `what`.
    fn lap(&self, what: &str) {
        if let Some(t) = &self.timings
            && let Ok(mut t) = t.lock()
        {
            let now = std::time::Instant::now();
            eprintln!("time: {what}: {:.2} s", (now - *t).as_secs_f64());
            *t = now;
        }
    }

    fn update(&self, stage: &str, done: usize, total: usize) {
        let Ok(mut cur) = self.current.lock() else { return };
        if cur.as_ref().is_none_or(|(s, _)| s != stage) {
            if let Some((s, b)) = cur.take() {
                b.finish();
                self.lap(&s);
            }
            let b = ProgressBar::new(total as u64);
            let style = ProgressStyle::with_template("{prefix:>20} [{bar:40}] {pos}/{len} {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar());
            b.set_style(style.progress_chars("=> "));
            b.set_prefix(stage.to_string());
            *cur = Some((stage.to_string(), b));
        }
        if let Some((_, b)) = cur.as_ref() {
            b.set_length(total as u64);
            b.set_position(done as u64);
        }
    }

    fn finish(&self) {
        if let Ok(mut cur) = self.current.lock()
            && let Some((s, b)) = cur.take()
        {
            b.finish();
            self.lap(&s);
        }
    }
}

/// What the pipeline needs, from either kind of input.
struct Inputs {
    poses: Vec<PoseInput>,
    camera: CameraModel,
    frame: geo::LocalFrame,
    /// Images that could not be given a pose, with the reason.
    left_out: Vec<String>,
}

/// A table read by column name: the header, then rows of fields, with line numbers for messages.
struct Table {
    path: PathBuf,
    columns: HashMap<String, usize>,
    rows: Vec<(u64, csv::StringRecord)>,
}

impl Table {
    fn read(path: &Path) -> Result<Self> {
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_path(path)
            .with_context(|| format!("opening {}", path.display()))?;
        let header = rdr
            .headers()
            .with_context(|| format!("{}: reading the header", path.display()))?
            .clone();
        let columns = header
            .iter()
            .enumerate()
            .map(|(i, h)| (h.to_ascii_lowercase(), i))
            .collect();
        let mut rows = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| anyhow!("{}: {e}", path.display()))?;
            let line = rec.position().map_or(0, |p| p.line());
            rows.push((line, rec));
        }
        Ok(Self {
            path: path.to_path_buf(),
            columns,
            rows,
        })
    }

    fn require(&self, name: &str) -> Result<usize> {
        self.columns.get(name).copied().ok_or_else(|| {
            let mut have: Vec<&str> = self.columns.keys().map(String::as_str).collect();
            have.sort();
            anyhow!(
                "{}: line 1: missing required column `{name}` (the header has: {})",
                self.path.display(),
                have.join(", ")
            )
        })
    }

    fn number(&self, line: u64, rec: &csv::StringRecord, col: usize, name: &str) -> Result<f64> {
        let raw = rec.get(col).unwrap_or("");
        let v: f64 = raw.parse().map_err(|_| {
            anyhow!(
                "{}: line {line}, column {} (`{name}`): `{raw}` is not a number",
                self.path.display(),
                col + 1
            )
        })?;
        if !v.is_finite() {
            bail!(
                "{}: line {line}, column {} (`{name}`): `{raw}` is not finite",
                self.path.display(),
                col + 1
            );
        }
        Ok(v)
    }
}

/// Samples of a navigation quantity over time, interpolated linearly (angles unwrapped first).
struct Series {
    t: Vec<f64>,
    v: Vec<f64>,
}

impl Series {
    fn new(mut pairs: Vec<(f64, f64)>, angle: bool) -> Self {
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (t, mut v): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
        if angle {
            for i in 1..v.len() {
                let d = types::wrap_angle(v[i] - v[i - 1]);
                v[i] = v[i - 1] + d;
            }
        }
        Self { t, v }
    }

    fn span(&self) -> Option<(f64, f64)> {
        Some((*self.t.first()?, *self.t.last()?))
    }

    fn at(&self, time: f64) -> Option<f64> {
        let (t0, t1) = self.span()?;
        if time < t0 || time > t1 {
            return None;
        }
        let k = self.t.partition_point(|&x| x <= time);
        if k == 0 {
            return Some(self.v[0]);
        }
        if k == self.t.len() {
            return Some(self.v[k - 1]);
        }
        let (ta, tb) = (self.t[k - 1], self.t[k]);
        let f = if tb > ta { (time - ta) / (tb - ta) } else { 0.0 };
        Some(self.v[k - 1] + f * (self.v[k] - self.v[k - 1]))
    }
}

/// The navigation's dead reckoning (north, east, m, from its first sample): its body velocity
/// (`(time, [u surge, v sway])`, m/s) turned by its heading and integrated by the trapezoid rule; empty
/// series without velocity. Hand-written: a running sum, nothing a crate would add.
fn dead_reckoning(mut velocity: Vec<(f64, [f64; 2])>, yaw: &Series) -> [Series; 2] {
    velocity.sort_by(|a, b| a.0.total_cmp(&b.0));
    let world: Vec<(f64, [f64; 2])> = velocity
        .iter()
        .map(|&(t, [u, v])| {
            let (s, c) = yaw.at(t).unwrap_or(0.0).sin_cos();
            (t, [u * c - v * s, u * s + v * c])
        })
        .collect();
    let (mut north, mut east) = (Vec::with_capacity(world.len()), Vec::with_capacity(world.len()));
    let mut acc = [0.0f64; 2];
    for (k, &(t, vel)) in world.iter().enumerate() {
        if let Some(&(t0, v0)) = k.checked_sub(1).map(|p| &world[p]) {
            for a in 0..2 {
                acc[a] += 0.5 * (v0[a] + vel[a]) * (t - t0);
            }
        }
        north.push((t, acc[0]));
        east.push((t, acc[1]));
    }
    [Series::new(north, false), Series::new(east, false)]
}

/// The dive-folder mode: `nav.csv` from the navigator, the log's altitude and image events,
/// `camera.toml` as a `types::CameraModel`.
fn dive_inputs(dive: &Path) -> Result<Inputs> {
    let cam_path = dive.join("camera.toml");
    let camera: CameraModel = toml::from_str(
        &std::fs::read_to_string(&cam_path).with_context(|| format!("reading {}", cam_path.display()))?,
    )
    .with_context(|| format!("{}", cam_path.display()))?;
    let reader = dive_io::DiveReader::open(dive)
        .with_context(|| format!("opening the dive log in {}", dive.display()))?;
    let frame = geo::LocalFrame::new(reader.info().origin);
    let mut altitude = Vec::new();
    let mut events = Vec::new();
    for msg in reader
        .messages_on(&["altitude", "image"])
        .context("reading the dive log")?
    {
        match msg.context("reading the dive log")? {
            types::Message::Altitude(a) => altitude.push((a.time, a.altitude_m, a.variance_m2)),
            types::Message::Image(e) if e.camera == "down" || e.camera.is_empty() => events.push(e),
            _ => {}
        }
    }
    if altitude.is_empty() {
        bail!(
            "{}: the dive log has no altitude messages: the mosaic needs the altimeter for scale",
            reader.log_path().display()
        );
    }
    let nav_path = dive.join("nav.csv");
    let nav = Table::read(&nav_path)?;
    let cols: Vec<usize> = ["time", "x", "y", "yaw", "std_x", "std_y", "std_yaw", "z", "std_z"]
        .iter()
        .map(|c| nav.require(c))
        .collect::<Result<_>>()?;
    // The body velocity, when nav.csv has it, for the dead reckoning.
    let vel_cols = nav.columns.get("u").zip(nav.columns.get("v"));
    let mut series: Vec<Vec<(f64, f64)>> = vec![Vec::new(); 8];
    let mut velocity = Vec::new();
    for (line, rec) in &nav.rows {
        let t = nav.number(*line, rec, cols[0], "time")?;
        let names = ["x", "y", "yaw", "std_x", "std_y", "std_yaw", "z", "std_z"];
        for k in 0..8 {
            let mut v = nav.number(*line, rec, cols[k + 1], names[k])?;
            if k == 2 || k == 5 {
                v = v.to_radians();
            }
            series[k].push((t, v));
        }
        if let Some((&cu, &cv)) = vel_cols {
            velocity.push((
                t,
                [nav.number(*line, rec, cu, "u")?, nav.number(*line, rec, cv, "v")?],
            ));
        }
    }
    let [x, y, yaw, sx, sy, syaw, z, sz]: [Series; 8] =
        std::array::from_fn(|k| Series::new(std::mem::take(&mut series[k]), k == 2));
    let [dr_north, dr_east] = dead_reckoning(velocity, &yaw);
    let alt = Series::new(altitude.iter().map(|a| (a.0, a.1)).collect(), false);
    let alt_var = Series::new(altitude.iter().map(|a| (a.0, a.2)).collect(), false);
    let mut poses = Vec::new();
    let mut left_out = Vec::new();
    for e in events {
        let file = dive.join(&e.file);
        let (Some(n), Some(ea), Some(ps), Some(a)) =
            (x.at(e.time), y.at(e.time), yaw.at(e.time), alt.at(e.time))
        else {
            left_out.push(format!(
                "{}: taken at t = {:.3} s, outside the span of nav.csv or of the altitude",
                file.display(),
                e.time
            ));
            continue;
        };
        poses.push(PoseInput {
            file,
            time: e.time,
            north: n,
            east: ea,
            yaw_rad: types::wrap_angle(ps),
            // The echosounder measures from the vehicle's origin; the camera sits offset_m[2] below it.
            altitude_m: a - camera.offset_m[2],
            // The echosounder's own σ (a variance of 0 or less is no σ at all).
            sigma_altitude: alt_var
                .at(e.time)
                .filter(|v| *v > 0.0)
                .map_or(f64::NAN, f64::sqrt),
            sigma_north: sx.at(e.time).unwrap_or(0.5),
            sigma_east: sy.at(e.time).unwrap_or(0.5),
            sigma_yaw: syaw.at(e.time).unwrap_or(0.03),
            depth_m: z.at(e.time).unwrap_or(f64::NAN),
            sigma_depth: sz.at(e.time).unwrap_or(f64::NAN),
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [
                dr_north.at(e.time).unwrap_or(f64::NAN),
                dr_east.at(e.time).unwrap_or(f64::NAN),
            ],
        });
    }
    Ok(Inputs {
        poses,
        camera,
        frame,
        left_out,
    })
}

/// `camera.toml` of a user's own vehicle.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct UserCamera {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default)]
    k1: f64,
    #[serde(default)]
    k2: f64,
    #[serde(default)]
    p1: f64,
    #[serde(default)]
    p2: f64,
    #[serde(default)]
    k3: f64,
    #[serde(default)]
    mount_yaw_deg: f64,
}

/// The user-data mode: `images.csv`, `nav.csv` (geodetic), `camera.toml`.
fn user_inputs(images_csv: &Path, nav_csv: &Path, camera_toml: &Path) -> Result<Inputs> {
    let text =
        std::fs::read_to_string(camera_toml).with_context(|| format!("reading {}", camera_toml.display()))?;
    let uc: UserCamera = toml::from_str(&text).with_context(|| format!("{}", camera_toml.display()))?;
    for (name, v) in [("p1", uc.p1), ("p2", uc.p2), ("k3", uc.k3)] {
        if v != 0.0 {
            bail!(
                "{}: `{name}` = {v}: only the radial k1, k2 distortion is modelled; undistort the images first or set {name} = 0",
                camera_toml.display()
            );
        }
    }
    for (name, v) in [("fx", uc.fx), ("fy", uc.fy)] {
        if !(v.is_finite() && v > 0.0) {
            bail!(
                "{}: `{name}` must be a positive number of pixels, got {v}",
                camera_toml.display()
            );
        }
    }
    if uc.width == 0 || uc.height == 0 {
        bail!("{}: width and height must be positive", camera_toml.display());
    }
    let camera = CameraModel {
        width: uc.width,
        height: uc.height,
        fx: uc.fx,
        fy: uc.fy,
        cx: uc.cx,
        cy: uc.cy,
        k1: uc.k1,
        k2: uc.k2,
        offset_m: [0.0; 3],
    };
    let mount_yaw = uc.mount_yaw_deg.to_radians();

    let nav = Table::read(nav_csv)?;
    let req: Vec<usize> = ["time", "latitude", "longitude", "depth", "altitude", "yaw"]
        .iter()
        .map(|c| nav.require(c))
        .collect::<Result<_>>()?;
    let opt = |n: &str| nav.columns.get(n).copied();
    let (c_roll, c_pitch, c_sx, c_sy) = (opt("roll"), opt("pitch"), opt("std_x"), opt("std_y"));
    let mut frame: Option<geo::LocalFrame> = None;
    let mut s: Vec<Vec<(f64, f64)>> = vec![Vec::new(); 9];
    for (line, rec) in &nav.rows {
        let num = |col: usize, name: &str| nav.number(*line, rec, col, name);
        let t = num(req[0], "time")?;
        let lat = num(req[1], "latitude")?;
        let lon = num(req[2], "longitude")?;
        let depth = num(req[3], "depth")?;
        let alt = num(req[4], "altitude")?;
        let yaw = num(req[5], "yaw")?.to_radians();
        if !(-90.0..=90.0).contains(&lat) || !(-180.0..=180.0).contains(&lon) {
            bail!(
                "{}: line {line}: latitude {lat} / longitude {lon} out of range",
                nav_csv.display()
            );
        }
        if alt <= 0.0 {
            bail!(
                "{}: line {line}, column {} (`altitude`): {alt} m is not above the bottom",
                nav_csv.display(),
                req[4] + 1
            );
        }
        let roll = c_roll
            .map(|c| num(c, "roll"))
            .transpose()?
            .unwrap_or(0.0)
            .to_radians();
        let pitch = c_pitch
            .map(|c| num(c, "pitch"))
            .transpose()?
            .unwrap_or(0.0)
            .to_radians();
        let g = Geodetic {
            latitude_deg: lat,
            longitude_deg: lon,
            height_m: 0.0,
        };
        let f = frame.get_or_insert_with(|| geo::LocalFrame::new(g));
        let ned = f.to_ned(&g);
        s[0].push((t, ned[0]));
        s[1].push((t, ned[1]));
        s[2].push((t, yaw + mount_yaw));
        s[3].push((t, alt));
        s[4].push((t, c_sx.map(|c| num(c, "std_x")).transpose()?.unwrap_or(0.5)));
        s[5].push((t, c_sy.map(|c| num(c, "std_y")).transpose()?.unwrap_or(0.5)));
        s[6].push((t, depth));
        s[7].push((t, roll));
        s[8].push((t, pitch));
    }
    let frame = frame.ok_or_else(|| anyhow!("{}: no navigation rows", nav_csv.display()))?;
    let [n, e, yaw, alt, sx, sy, depth, roll, pitch]: [Series; 9] =
        std::array::from_fn(|k| Series::new(std::mem::take(&mut s[k]), k == 2 || k == 7 || k == 8));

    let images = Table::read(images_csv)?;
    let (ct, cf) = (images.require("time")?, images.require("file")?);
    let base = images_csv.parent().unwrap_or(Path::new("."));
    let mut poses = Vec::new();
    let mut left_out = Vec::new();
    for (line, rec) in &images.rows {
        let t = images.number(*line, rec, ct, "time")?;
        let rel = rec.get(cf).unwrap_or("");
        if rel.is_empty() {
            bail!(
                "{}: line {line}, column {} (`file`): empty path",
                images_csv.display(),
                cf + 1
            );
        }
        let file = base.join(rel);
        let (Some(pn), Some(pe), Some(py), Some(pa)) = (n.at(t), e.at(t), yaw.at(t), alt.at(t)) else {
            let (t0, t1) = n.span().unwrap_or((0.0, 0.0));
            left_out.push(format!(
                "{} ({}: line {line}): time {t} s is outside the navigation's span {t0}–{t1} s",
                file.display(),
                images_csv.display()
            ));
            continue;
        };
        if !file.is_file() {
            left_out.push(format!(
                "{} ({}: line {line}): no such file",
                file.display(),
                images_csv.display()
            ));
            continue;
        }
        poses.push(PoseInput {
            file,
            time: t,
            north: pn,
            east: pe,
            yaw_rad: types::wrap_angle(py),
            altitude_m: pa,
            sigma_north: sx.at(t).unwrap_or(0.5),
            sigma_east: sy.at(t).unwrap_or(0.5),
            sigma_yaw: 2f64.to_radians(),
            depth_m: depth.at(t).unwrap_or(f64::NAN),
            sigma_depth: 0.05,
            sigma_altitude: f64::NAN,
            roll_pitch_rad: [roll.at(t).unwrap_or(0.0), pitch.at(t).unwrap_or(0.0)],
            dead_reckoning: [f64::NAN; 2],
        });
    }
    Ok(Inputs {
        poses,
        camera,
        frame,
        left_out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_interpolates_and_unwraps_angles() {
        let s = Series::new(vec![(0.0, 3.1), (1.0, -3.1)], true);
        let mid = s.at(0.5).unwrap();
        assert!(
            (types::wrap_angle(mid) - std::f64::consts::PI).abs() < 1e-9,
            "{mid}"
        );
        assert!(s.at(1.5).is_none());
        let l = Series::new(vec![(2.0, 4.0), (0.0, 0.0)], false);
        assert_eq!(l.at(1.0), Some(2.0));
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    /// The dead reckoning integrates the navigation's body velocity along its heading (against the
    /// closed form of a constant velocity and a turn); without velocity there is none.
    #[test]
    fn the_dead_reckoning_integrates_the_velocity_along_the_heading() {
        let times: Vec<f64> = (0..=100).map(|k| k as f64 * 0.1).collect();
        // Heading east for 5 s, then north-east; surge 0.1 m/s, sway 0.05 m/s to starboard.
        let yaw = Series::new(
            times
                .iter()
                .map(|&t| (t, if t < 5.0 { 90f64 } else { 45.0 }.to_radians()))
                .collect(),
            true,
        );
        let velocity = times.iter().map(|&t| (t, [0.1, 0.05])).collect();
        let [n, e] = dead_reckoning(velocity, &yaw);
        // East: north −0.05, east +0.1 m/s. North-east: surge and sway turned by 45°.
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let (vn, ve) = (0.1 * c - 0.05 * c, 0.1 * c + 0.05 * c);
        let want = |t: f64| {
            if t <= 5.0 {
                [-0.05 * t, 0.1 * t]
            } else {
                [-0.25 + vn * (t - 5.0), 0.5 + ve * (t - 5.0)]
            }
        };
        // The heading turns within one 0.1 s step at 5 s: the trapezoid averages the two velocities over it
        // (4.3 mm from the sudden turn assumed here).
        for t in [2.0, 4.9, 7.5, 10.0] {
            let (got, w) = ([n.at(t).unwrap(), e.at(t).unwrap()], want(t));
            let tol = if t > 4.9 { 5e-3 } else { 1e-9 };
            assert!(
                (got[0] - w[0]).abs() < tol && (got[1] - w[1]).abs() < tol,
                "t {t}: {got:?} vs {w:?}"
            );
        }
        let [n, e] = dead_reckoning(Vec::new(), &yaw);
        assert!(n.at(0.5).is_none() && e.at(0.5).is_none());
    }

    #[test]
    fn user_inputs_name_the_file_line_and_column_of_bad_values() {
        let dir = std::env::temp_dir().join(format!("inspecsub-mosaic-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cam = write(
            &dir,
            "camera.toml",
            "width = 768\nheight = 576\nfx = 665\nfy = 665\ncx = 383.5\ncy = 287.5\n",
        );
        let imgs = write(&dir, "images.csv", "time,file\n1.0,a.png\n50.0,b.png\n");
        std::fs::write(dir.join("a.png"), b"").unwrap();
        let nav = write(
            &dir,
            "nav.csv",
            "time,latitude,longitude,depth,yaw\n0,41.0,0.5,20,0\n",
        );
        let e = user_inputs(&imgs, &nav, &cam).err().unwrap().to_string();
        assert!(
            e.contains("nav.csv") && e.contains("missing required column `altitude`"),
            "{e}"
        );
        let nav = write(
            &dir,
            "nav.csv",
            "time,latitude,longitude,depth,altitude,yaw\n0,41.0,0.5,20,1.5,0\n2,41.0,0.50001,20,1.5,abc\n",
        );
        let e = user_inputs(&imgs, &nav, &cam).err().unwrap().to_string();
        assert!(
            e.contains("line 3") && e.contains("column 6") && e.contains("`yaw`"),
            "{e}"
        );
        let nav = write(
            &dir,
            "nav.csv",
            "time,latitude,longitude,depth,altitude,yaw\n0,41.0,0.5,20,1.5,0\n2,41.0,0.50001,20,1.5,10\n",
        );
        let inputs = user_inputs(&imgs, &nav, &cam).unwrap();
        assert_eq!(inputs.poses.len(), 1);
        assert!((inputs.poses[0].yaw_rad - 5f64.to_radians()).abs() < 1e-9);
        assert!(inputs.poses[0].east > 0.0);
        assert_eq!(inputs.left_out.len(), 1);
        assert!(
            inputs.left_out[0].contains("b.png") && inputs.left_out[0].contains("outside"),
            "{:?}",
            inputs.left_out
        );
        let cam2 = write(
            &dir,
            "camera2.toml",
            "width = 768\nheight = 576\nfx = 665\nfy = 665\ncx = 383.5\ncy = 287.5\np1 = 0.001\n",
        );
        let e = user_inputs(&imgs, &nav, &cam2).err().unwrap().to_string();
        assert!(e.contains("camera2.toml") && e.contains("p1"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Smooth multi-octave value noise in [0, 1] at (north, east) metres: a bottom with texture at every
    /// scale, so that features can be found.
    fn bottom(n: f64, e: f64) -> f64 {
        let hash = |i: i64, j: i64, k: u64| {
            let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                ^ k;
            h ^= h >> 29;
            h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
            h ^= h >> 32;
            (h % 10_000) as f64 / 10_000.0
        };
        let mut v = 0.0;
        let mut amp = 0.5;
        for (k, cell) in [0.2f64, 0.08, 0.03, 0.012].iter().enumerate() {
            let (x, y) = (n / cell, e / cell);
            let (i, j) = (x.floor(), y.floor());
            let (fx, fy) = (x - i, y - j);
            let s = |t: f64| t * t * (3.0 - 2.0 * t);
            let (sx, sy) = (s(fx), s(fy));
            let (i, j) = (i as i64, j as i64);
            let a = hash(i, j, k as u64) * (1.0 - sy) + hash(i, j + 1, k as u64) * sy;
            let b = hash(i + 1, j, k as u64) * (1.0 - sy) + hash(i + 1, j + 1, k as u64) * sy;
            v += amp * (a * (1.0 - sx) + b * sx);
            amp *= 0.6;
        }
        v / 1.2
    }

    #[test]
    fn user_data_end_to_end_gives_a_geotiff_in_the_right_utm_zone() {
        let dir = std::env::temp_dir().join(format!("inspecsub-mosaic-e2e-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("img")).unwrap();
        let cam = CameraModel {
            width: 320,
            height: 240,
            fx: 300.0,
            fy: 300.0,
            cx: 159.5,
            cy: 119.5,
            k1: 0.0,
            k2: 0.0,
            offset_m: [0.0; 3],
        };
        write(
            &dir,
            "camera.toml",
            "width = 320\nheight = 240\nfx = 300\nfy = 300\ncx = 159.5\ncy = 119.5\n",
        );
        let origin = Geodetic {
            latitude_deg: 41.4,
            longitude_deg: 0.35,
            height_m: 0.0,
        };
        let frame = geo::LocalFrame::new(origin);
        let alt = 1.5;
        let mut nav = String::from("time,latitude,longitude,depth,altitude,yaw\n");
        let mut imgs = String::from("time,file\n");
        for i in 0..6 {
            let (n0, e0) = (0.02 * (i % 2) as f64, 0.35 * i as f64);
            let g = frame.to_geodetic([n0, e0, 0.0]);
            nav.push_str(&format!(
                "{},{:.10},{:.10},25,{alt},0\n",
                i as f64, g.latitude_deg, g.longitude_deg
            ));
            let img = image::GrayImage::from_fn(cam.width, cam.height, |u, v| {
                let (xn, yn) = ((u as f64 - cam.cx) / cam.fx, (v as f64 - cam.cy) / cam.fy);
                let light = 1.0 - 0.3 * (xn * xn + yn * yn);
                image::Luma([(40.0 + 200.0 * bottom(n0 - yn * alt, e0 + xn * alt) * light) as u8])
            });
            img.save(dir.join(format!("img/{i}.png"))).unwrap();
            imgs.push_str(&format!("{}.0,img/{i}.png\n", i));
        }
        let nav_p = write(&dir, "nav.csv", &nav);
        let imgs_p = write(&dir, "images.csv", &imgs);
        let out = dir.join("out/mosaic.tif");
        run(MosaicArgs {
            dive: None,
            out: Some(out.clone()),
            resolution: Some(0.01),
            images: Some(imgs_p),
            nav: Some(nav_p),
            camera: Some(dir.join("camera.toml")),
            config: None,
            threads: None,
            max_megapixels: 100,
            keep_unlinked: false,
            planar: false,
            timings: false,
        })
        .unwrap();
        assert!(out.with_extension("png").is_file() && out.with_extension("json").is_file());
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap()).unwrap();
        assert_eq!(report["grid"]["epsg"], 32631);
        assert_eq!(report["images"].as_array().unwrap().len(), 6);
        // The mosaic's UTM extent holds the first camera's nadir point.
        let u = geo::to_utm(&origin).unwrap();
        let (e0, n0) = (
            report["grid"]["origin_easting_m"].as_f64().unwrap(),
            report["grid"]["origin_northing_m"].as_f64().unwrap(),
        );
        let w = report["grid"]["grid"]["width"].as_f64().unwrap() * 0.01;
        let h = report["grid"]["grid"]["height"].as_f64().unwrap() * 0.01;
        assert!(
            u.easting_m > e0 && u.easting_m < e0 + w && u.northing_m < n0 && u.northing_m > n0 - h,
            "{report}"
        );
        if std::env::var("KEEP_E2E").is_err() {
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}
