//! The floor of a planar mosaic on a simulated dive: the same images blended onto the same grid, each
//! placed by the homography of its TRUE camera (the simulator's truth pose, the camera's mounting) onto
//! one bottom plane, then measured against the truth orthophoto exactly as the estimated mosaic is
//! ([`mosaic::truth_check`]). What is left is the relief's parallax: no planar placement of these images
//! can do better on average, however well it is estimated.
//!
//! `studies geometry-floor DIVE [--out DIR]
//! [--plane mean|fit|echo|estimated-level|dem-truth|dem-sparse] [--true-heading]
//! [--tie-spacing M] [--tie-noise M] [--tie-outliers F] [--dem-cell M] [--min-views N]`
//!
//! The `dem-*` modes are no plane: the true cameras ortho-rectify the images through a height map
//! ([`mosaic::relief`]) — `dem-truth` the simulator's own bottom (regenerated from `DIVE/scenario.toml`,
//! on its own nodes, so exact), `dem-sparse` the true bottom sampled only at tie-point-like points (a
//! jittered lattice of `--tie-spacing` m, default 0.015, where at least `--min-views` images, default 2,
//! saw it; `--tie-noise` m of Gaussian noise, default 0.002; a fraction `--tie-outliers`, default 0.03,
//! off by up to ±0.2 m) gridded by [`mosaic::relief::HeightMap::from_points`] at `--dem-cell` m (default
//! 0.02): the DEM quality the bundle adjustment must deliver.
//!
//! Reads `DIVE/mosaic.json` (the estimated mosaic: its grid, its images and their times), `DIVE/camera.toml`,
//! `DIVE/truth/trajectory.csv`, the dive log's altitudes (the bottom plane: the depth of the bottom under
//! each image, truth camera depth + echosounder range, averaged; `--plane fit` fits a tilted plane to
//! them instead; `--plane echo` puts each image on its own level plane at its own sounding, as the
//! navigation's similarity does, to tell the error of the echosounder's scale from that of the positions;
//! `--plane estimated-level` is `echo` with the estimated mosaic's camera positions and headings instead of
//! the true ones, and level cameras: what the estimate's positions give without its homographies' bending;
//! `--true-heading` takes the true heading there instead of the estimate's) and `DIVE/truth/orthophoto_utm.tif`. Writes `DIR/floor.tif` (default `DIVE/floor/`) and
//! prints, for the floor and for the estimated mosaic, the residual after the best similarity,
//! plus the estimated placements' own error against the true-pose placements (image points mapped
//! through both, best similarity removed) — the part of the estimated mosaic's error that is alignment,
//! not parallax.

use anyhow::Context;
use mosaic::blend::{BlendConfig, FileImages};
use mosaic::output::{MosaicReport, OutputConfig, ProductInputs, write_products};
use mosaic::pose::{CameraPose, plane_homography};
use mosaic::relief::{HeightMap, HeightMapConfig};
use mosaic::truth_check::{TruthCheckConfig, read_geotiff, truth_check};
use mosaic::{ImagePlacement, PlacedCamera, register::camera_matrix};
use nalgebra::{Matrix3, Vector3};
use rand::{RngExt, SeedableRng};
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::common::{cpu_seconds, csv_columns, dive_files};

/// The demo's levelling scale (`inspecsub mosaic` on a dive folder), so that both mosaics are blended
/// alike.
const LEVEL_SCALE_M: f64 = 0.15;

struct Truth {
    t: Vec<f64>,
    rows: Vec<[f64; 6]>,
}

impl Truth {
    fn read(path: &Path) -> anyhow::Result<Self> {
        let rows = csv_columns::read_columns(path, ["time", "x", "y", "z", "roll", "pitch", "yaw"])?;
        Ok(Self {
            t: rows.iter().map(|r| r[0]).collect(),
            rows: rows
                .iter()
                .map(|r| [r[1], r[2], r[3], r[4], r[5], r[6]])
                .collect(),
        })
    }

    /// The pose at `time` (linear; angles through their shortest difference).
    fn at(&self, time: f64) -> Option<[f64; 6]> {
        let (first, last) = (*self.t.first()?, *self.t.last()?);
        // The last image may be taken a tick after the last truth record.
        if time < first - 0.2 || time > last + 0.2 {
            return None;
        }
        let k = self.t.partition_point(|&x| x <= time).clamp(1, self.t.len() - 1);
        let (a, b) = (&self.rows[k - 1], &self.rows[k]);
        let f = ((time - self.t[k - 1]) / (self.t[k] - self.t[k - 1]).max(1e-12)).clamp(0.0, 1.0);
        Some(std::array::from_fn(|i| {
            let d = b[i] - a[i];
            let d = if i >= 3 { types::wrap_angle(d) } else { d };
            a[i] + f * d
        }))
    }
}

fn altitudes(dive: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let reader = dive_io::DiveReader::open(dive)?;
    let mut out = Vec::new();
    for m in reader.messages_on(&["altitude"])? {
        if let types::Message::Altitude(a) = m? {
            out.push((a.time, a.altitude_m));
        }
    }
    Ok(out)
}

fn interp(s: &[(f64, f64)], t: f64) -> Option<f64> {
    if s.len() < 2 || t < s[0].0 - 0.5 || t > s[s.len() - 1].0 + 0.5 {
        return None;
    }
    let k = s.partition_point(|p| p.0 <= t).clamp(1, s.len() - 1);
    let (a, b) = (s[k - 1], s[k]);
    Some(a.1 + ((t - a.0) / (b.0 - a.0).max(1e-12)).clamp(0.0, 1.0) * (b.1 - a.1))
}

/// Image points (undistorted pixels) on a 9×7 grid over the frame.
fn grid_points(w: f64, h: f64) -> Vec<[f64; 2]> {
    let mut v = Vec::new();
    for j in 0..7 {
        for i in 0..9 {
            v.push([
                w * (0.05 + 0.9 * i as f64 / 8.0),
                h * (0.05 + 0.9 * j as f64 / 6.0),
            ]);
        }
    }
    v
}

fn apply(h: &Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
    let q = h * Vector3::new(p[0], p[1], 1.0);
    [q[0] / q[2], q[1] / q[2]]
}

/// RMS of `b − S(a)` after the best similarity S (least squares, closed form), in the points' unit.
fn similarity_rms(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let n = a.len() as f64;
    let ma = a
        .iter()
        .fold([0.0, 0.0], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n]);
    let mb = b
        .iter()
        .fold([0.0, 0.0], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n]);
    let (mut sxx, mut sab, mut sabx) = (0.0, 0.0, 0.0);
    for (p, q) in a.iter().zip(b) {
        let (x, y) = (p[0] - ma[0], p[1] - ma[1]);
        let (u, v) = (q[0] - mb[0], q[1] - mb[1]);
        sxx += x * x + y * y;
        sab += x * u + y * v;
        sabx += x * v - y * u;
    }
    let (c, s) = (sab / sxx, sabx / sxx);
    let mut s2 = 0.0;
    for (p, q) in a.iter().zip(b) {
        let (x, y) = (p[0] - ma[0], p[1] - ma[1]);
        let (u, v) = (c * x - s * y + mb[0], s * x + c * y + mb[1]);
        s2 += (q[0] - u).powi(2) + (q[1] - v).powi(2);
    }
    (s2 / n).sqrt()
}

/// The synthetic tie points of `--plane dem-sparse`.
#[derive(Debug, Clone)]
struct TieSpec {
    spacing_m: f64,
    noise_m: f64,
    outliers: f64,
    cell_m: f64,
    min_views: usize,
}

impl Default for TieSpec {
    fn default() -> Self {
        Self {
            spacing_m: 0.015,
            noise_m: 0.002,
            outliers: 0.03,
            cell_m: 0.02,
            min_views: 2,
        }
    }
}

/// The height map of a `dem-*` mode over the mosaic grid (plus a margin), with its error against the
/// true bottom printed.
fn height_map(
    dive: &Path,
    grid: &mosaic::blend::MosaicGrid,
    placements: &[ImagePlacement],
    camera: &types::CameraModel,
    plane: &str,
    ties: &TieSpec,
) -> anyhow::Result<HeightMap> {
    let (w0, c0) = (Instant::now(), cpu_seconds());
    let scen = dive.join("scenario.toml");
    let cfg = sim::ScenarioConfig::load(&scen).with_context(|| scen.display().to_string())?;
    let seabed = sim::build_seabed(&cfg).with_context(|| format!("{}: the bottom", scen.display()))?;
    let (mut n0, mut n1, mut e0, mut e1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (c, r) in corners(grid.width as f64, grid.height as f64) {
        let (n, e) = grid.world(c - 0.5, r - 0.5);
        (n0, n1, e0, e1) = (n0.min(n), n1.max(n), e0.min(e), e1.max(e));
    }
    // The simulator's own nodes (its relief is bilinear on them), so that `dem-truth` is exact.
    let area = seabed.area();
    let cell = if cfg.orthophoto.is_none() {
        cfg.world.cell_m
    } else {
        0.005
    };
    let snap = |v: f64, o: f64| o + ((v - o) / cell).floor() * cell;
    let (tn0, te0) = (snap(n0 - 0.1, area.north_min_m), snap(e0 - 0.1, area.east_min_m));
    let rows = ((n1 + 0.1 - tn0) / cell).ceil() as usize + 1;
    let cols = ((e1 + 0.1 - te0) / cell).ceil() as usize + 1;
    let truth = HeightMap::from_fn(tn0, te0, cell, cols, rows, |n, e| seabed.height_at(n, e))?;
    let (lo, hi) = truth.depth_range();
    println!(
        "true bottom: {cols} × {rows} nodes of {cell} m, depth {lo:.3}–{hi:.3} m ({:.1} s wall)",
        w0.elapsed().as_secs_f64()
    );
    if plane == "dem-truth" {
        return Ok(truth);
    }
    // Where the images saw the bottom: inside the footprint (on its echo plane) of `min_views` images.
    let inv: Vec<(Matrix3<f64>, [f64; 4])> = placements
        .iter()
        .filter_map(|p| {
            let hi = p.image_to_world.try_inverse()?;
            let (mut a, mut b, mut c, mut d) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for (u, v) in corners(camera.width as f64, camera.height as f64) {
                let q = apply(&p.image_to_world, [u, v]);
                (a, b, c, d) = (a.min(q[0]), b.max(q[0]), c.min(q[1]), d.max(q[1]));
            }
            Some((hi, [a, b, c, d]))
        })
        .collect();
    let seen = |n: f64, e: f64| {
        inv.iter()
            .filter(|(hi, bb)| {
                if n < bb[0] || n > bb[1] || e < bb[2] || e > bb[3] {
                    return false;
                }
                let q = apply(hi, [n, e]);
                q[0] >= 0.0 && q[1] >= 0.0 && q[0] <= camera.width as f64 && q[1] <= camera.height as f64
            })
            .count()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20_261_218);
    let normal = rand_distr::Normal::new(0.0, ties.noise_m.max(1e-12))?;
    let s = ties.spacing_m;
    let (mut pts, mut truth_at) = (Vec::new(), Vec::new());
    let (ni, nj) = (((n1 - n0) / s) as usize + 1, ((e1 - e0) / s) as usize + 1);
    for i in 0..ni {
        for j in 0..nj {
            let n = n0 + (i as f64 + rng.random_range(0.0..1.0)) * s;
            let e = e0 + (j as f64 + rng.random_range(0.0..1.0)) * s;
            let noise = rand_distr::Distribution::sample(&normal, &mut rng);
            let outlier = rng.random_range(0.0..1.0) < ties.outliers;
            let off = rng.random_range(-0.2..0.2);
            if seen(n, e) < ties.min_views {
                continue;
            }
            let d = seabed.height_at(n, e);
            truth_at.push([n, e, d]);
            pts.push([n, e, d + if outlier { off } else { noise }]);
        }
    }
    let hcfg = HeightMapConfig {
        cell_m: ties.cell_m,
        ..HeightMapConfig::default()
    };
    let (map, st) = HeightMap::from_points(&pts, &hcfg)?;
    // The map's error against the truth where the points are (the part of the mosaic that matters).
    let mut err: Vec<f64> = truth_at
        .iter()
        .map(|p| (map.depth_at(p[0], p[1]) - p[2]).abs())
        .filter(|v| v.is_finite())
        .collect();
    err.sort_by(f64::total_cmp);
    let rms = (err.iter().map(|v| v * v).sum::<f64>() / err.len().max(1) as f64).sqrt();
    let q = |f: f64| {
        err.get(((err.len() as f64 - 1.0) * f) as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    println!(
        "sparse DEM: {} points ({s} m lattice seen by ≥ {} images, noise {} m, {:.0} % outliers), {} rejected; \
         {} cells of {} m measured, {} filled ({} cycles); error vs the truth at the points: RMS {:.2} mm, \
         median {:.2}, p95 {:.2}, p99 {:.2} mm ({:.1} s wall / {:.1} s CPU)",
        st.points,
        ties.min_views,
        ties.noise_m,
        ties.outliers * 100.0,
        st.rejected,
        st.cells_measured,
        ties.cell_m,
        st.cells_filled,
        st.fill_cycles,
        rms * 1e3,
        q(0.5) * 1e3,
        q(0.95) * 1e3,
        q(0.99) * 1e3,
        w0.elapsed().as_secs_f64(),
        cpu_seconds() - c0
    );
    Ok(map)
}

/// How to clamp a number of `--tie-*`, `--dem-cell` or `--min-views`: finite and non-negative.
fn non_negative(v: &str) -> anyhow::Result<f64> {
    v.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite() && *x >= 0.0)
        .with_context(|| format!("{v}: not a non-negative number"))
}

/// The options of `studies geometry-floor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dive folder.
    dive: PathBuf,
    /// Where `floor.tif` goes (default `DIVE/floor/`).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// The bottom the true cameras project onto: mean|fit|echo|estimated-level|dem-truth|dem-sparse.
    #[arg(long, default_value = "mean")]
    plane: String,
    /// `estimated-level` with the true headings.
    #[arg(long)]
    true_heading: bool,
    /// `dem-sparse`: spacing of the tie-point-like lattice, m.
    #[arg(long, value_name = "M", value_parser = non_negative)]
    tie_spacing: Option<f64>,
    /// `dem-sparse`: σ of the points' Gaussian noise, m.
    #[arg(long, value_name = "M", value_parser = non_negative)]
    tie_noise: Option<f64>,
    /// `dem-sparse`: fraction of points off by up to ±0.2 m.
    #[arg(long, value_name = "F", value_parser = non_negative)]
    tie_outliers: Option<f64>,
    /// `dem-sparse`: the height map's cell, m.
    #[arg(long, value_name = "M", value_parser = non_negative)]
    dem_cell: Option<f64>,
    /// `dem-sparse`: the fewest images that must see a point.
    #[arg(long, value_name = "N", value_parser = non_negative)]
    min_views: Option<f64>,
}

/// Blends the floor mosaic from the true cameras, measures it and the estimated mosaic against the
/// truth, and prints the figures.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (dive, out, plane, true_heading) = (args.dive, args.out, args.plane, args.true_heading);
    let mut ties = TieSpec::default();
    if let Some(v) = args.tie_spacing {
        ties.spacing_m = v.max(1e-3);
    }
    if let Some(v) = args.tie_noise {
        ties.noise_m = v;
    }
    if let Some(v) = args.tie_outliers {
        ties.outliers = v.min(1.0);
    }
    if let Some(v) = args.dem_cell {
        ties.cell_m = v.max(1e-3);
    }
    if let Some(v) = args.min_views {
        ties.min_views = v.max(1.0) as usize;
    }
    let modes = [
        "mean",
        "fit",
        "echo",
        "estimated-level",
        "dem-truth",
        "dem-sparse",
    ];
    if !modes.contains(&plane.as_str()) {
        anyhow::bail!("--plane {plane}: one of {}", modes.join(", "));
    }
    let dem = plane.starts_with("dem-");
    let fit = plane == "fit";
    let out = out.unwrap_or_else(|| dive.join("floor"));
    let (w0, c0) = (Instant::now(), cpu_seconds());
    let report: MosaicReport = dive_files::read_report(&dive)?;
    let camera = dive_files::read_camera(&dive)?;
    let truth = Truth::read(&dive.join("truth").join("trajectory.csv"))?;
    let alt = altitudes(&dive)?;
    let k_inv = camera_matrix(&camera)
        .try_inverse()
        .context("singular camera matrix")?;

    // The true camera poses and the depth of the bottom under each (truth vehicle depth + echosounder).
    let mut poses = Vec::new();
    let mut bottom = Vec::new();
    for im in &report.images {
        let p = truth
            .at(im.time)
            .with_context(|| format!("{}: t = {} outside the truth", im.file.display(), im.time))?;
        let a = interp(&alt, im.time).context("image outside the altitudes")?;
        let pose = CameraPose::from_vehicle(&camera, p[0], p[1], p[2], p[3], p[4], p[5]);
        bottom.push([p[0], p[1], p[2] + a]);
        poses.push(pose);
    }
    let n = bottom.len() as f64;
    // Plane depth = d0 + gn·(north − n̄) + ge·(east − ē).
    let mean = bottom.iter().fold([0.0; 3], |s, b| {
        [s[0] + b[0] / n, s[1] + b[1] / n, s[2] + b[2] / n]
    });
    let (mut gn, mut ge) = (0.0, 0.0);
    if fit {
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for b in &bottom {
            let (x, y, z) = (b[0] - mean[0], b[1] - mean[1], b[2] - mean[2]);
            a11 += x * x;
            a12 += x * y;
            a22 += y * y;
            b1 += x * z;
            b2 += y * z;
        }
        let det = a11 * a22 - a12 * a12;
        gn = (a22 * b1 - a12 * b2) / det;
        ge = (a11 * b2 - a12 * b1) / det;
    }
    let sd = (bottom
        .iter()
        .map(|b| (b[2] - mean[2] - gn * (b[0] - mean[0]) - ge * (b[1] - mean[1])).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    println!(
        "bottom plane: depth {:.3} m at ({:.2}, {:.2}), slope {gn:+.4} N {ge:+.4} E; bottom under the images \
         off it by {sd:.3} m RMS",
        mean[2], mean[0], mean[1]
    );
    let (mut tilt2, mut h2) = (0.0, 0.0);
    let placements: Vec<ImagePlacement> = report
        .images
        .iter()
        .zip(poses.iter().zip(&bottom))
        .map(|(im, (pose, sounding))| {
            let depth = if plane == "echo" || plane == "estimated-level" || dem {
                sounding[2]
            } else {
                mean[2] + gn * (pose.centre[0] - mean[0]) + ge * (pose.centre[1] - mean[1])
            };
            let axis = pose.r_wc * Vector3::z();
            tilt2 += axis[0].hypot(axis[1]).asin().powi(2);
            h2 += (depth - pose.centre[2]).powi(2);
            let pose = if plane == "estimated-level" {
                // Where the estimate puts the principal point, and its heading (the estimate's Jacobian there).
                let he = Matrix3::from_row_slice(&im.image_to_world) * camera_matrix(&camera);
                let c = apply(&he, [0.0, 0.0]);
                let dx = apply(&he, [1e-4, 0.0]);
                let yaw = if true_heading {
                    truth.at(im.time).map_or(0.0, |p| p[5])
                } else {
                    (-(dx[0] - c[0])).atan2(dx[1] - c[1])
                };
                CameraPose {
                    centre: [c[0], c[1], pose.centre[2]],
                    r_wc: mosaic::pose::vehicle_rotation(0.0, 0.0, yaw) * mosaic::pose::camera_to_vehicle(),
                }
            } else {
                *pose
            };
            // The plane through the image's point on the mean plane, with the mean plane's slope.
            let h = plane_homography(&pose, depth, [gn, ge]);
            ImagePlacement {
                file: im.file.clone(),
                time: im.time,
                image_to_world: h * k_inv,
                camera: dem.then(|| PlacedCamera {
                    centre: pose.centre,
                    r_wc: std::array::from_fn(|i| pose.r_wc[(i / 3, i % 3)]),
                }),
            }
        })
        .collect();
    println!(
        "true cameras: {} images, optical axis off the vertical {:.2}° RMS, camera height over the plane {:.3} m RMS",
        placements.len(),
        (tilt2 / n).sqrt().to_degrees(),
        (h2 / n).sqrt()
    );

    // The estimated placements against the true-pose ones: image points through both, in mosaic pixels.
    let px = report.grid.pixel_size_m;
    let (w, h) = (camera.width as f64, camera.height as f64);
    let (mut est_pts, mut tru_pts) = (Vec::new(), Vec::new());
    for (im, tp) in report.images.iter().zip(&placements) {
        let he = Matrix3::from_row_slice(&im.image_to_world);
        for p in grid_points(w, h) {
            let (a, b) = (apply(&he, p), apply(&tp.image_to_world, p));
            est_pts.push([a[0] / px, a[1] / px]);
            tru_pts.push([b[0] / px, b[1] / px]);
        }
    }
    println!(
        "estimated placements vs true-pose placements (9×7 points an image, best similarity removed): \
         RMS {:.2} mosaic px",
        similarity_rms(&est_pts, &tru_pts)
    );

    let relief = if dem {
        Some(height_map(
            &dive,
            &report.grid.grid,
            &placements,
            &camera,
            &plane,
            &ties,
        )?)
    } else {
        None
    };

    std::fs::create_dir_all(&out).with_context(|| out.display().to_string())?;
    let tif = out.join("floor.tif");
    let blend = BlendConfig {
        level_scale_m: Some(LEVEL_SCALE_M),
        ..BlendConfig::default()
    };
    write_products(
        ProductInputs {
            placements: &placements,
            registration: None,
            camera: &camera,
            source: &FileImages,
            grid: &report.grid,
            blend: &blend,
            output: &OutputConfig::default(),
            relief: relief.as_ref(),
        },
        &tif,
        &|_, _, _| {},
    )?;
    let (w1, c1) = (Instant::now(), cpu_seconds());
    let t = read_geotiff(&dive.join("truth").join("orthophoto_utm.tif"))?;
    let cfg = TruthCheckConfig::default();
    for (name, file) in [
        ("floor (true poses)", tif.clone()),
        ("estimated", dive.join("mosaic.tif")),
    ] {
        let m = read_geotiff(&file)?;
        match truth_check(&m, &t, &cfg) {
            Ok(r) => {
                let js = out.join(format!("{}.json", name.split(' ').next().unwrap_or("check")));
                if let Ok(text) = serde_json::to_string(&r) {
                    let _ = std::fs::write(&js, text);
                }
                println!(
                    "{name:<20} residual RMS {:.2} px ({:.2} mm), median {:.2}, p95 {:.2}; {} of {} patches, \
                 {} rejected by the median test (raw RMS {:.2} px, p95 {:.2}); \
                 scale {:+.4}, rotation {:+.3}°, offset N {:+.4} E {:+.4} m",
                    r.residual_rms_px,
                    r.residual_rms_px * r.mosaic_pixel_m * 1e3,
                    r.residual_median_px,
                    r.residual_p95_px,
                    r.patches_used,
                    r.patches_tried,
                    r.patches_rejected,
                    r.residual_rms_raw_px,
                    r.residual_p95_raw_px,
                    r.scale_error,
                    r.rotation_deg,
                    r.offset_north_east_m[0],
                    r.offset_north_east_m[1]
                );
                // The RMS is the measure, but a handful of false matches (a patch dominated by the
                // shading of a rock's flank, which the albedo truth has not, sliding along the edge) rule
                // it; what the rest of the patches say tells geometry from them.
                let within: Vec<f64> = r
                    .patches
                    .iter()
                    .map(|p| p.residual_px[0].hypot(p.residual_px[1]))
                    .filter(|&d| d < 10.0)
                    .collect();
                println!(
                    "{:<20} {} patches within 10 px: RMS {:.2} px ({} beyond)",
                    "",
                    within.len(),
                    (within.iter().map(|d| d * d).sum::<f64>() / within.len().max(1) as f64).sqrt(),
                    r.patches.len() - within.len()
                );
            }
            Err(e) => println!("{name:<20} truth check failed: {e}"),
        }
    }
    let (w2, c2) = (Instant::now(), cpu_seconds());
    println!(
        "time: blend {:.1} s wall / {:.1} s CPU, checks {:.1} s wall / {:.1} s CPU",
        (w1 - w0).as_secs_f64(),
        c1 - c0,
        (w2 - w1).as_secs_f64(),
        c2 - c1
    );
    Ok(())
}

/// The four corners of a `w` × `h` rectangle at the origin.
fn corners(w: f64, h: f64) -> [(f64, f64); 4] {
    [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
}
