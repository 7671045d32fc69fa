//! The estimated ortho-mosaic's geometric error from the simulator's truth, ray by ray, independent of
//! what the pixels look like.
//!
//! `studies geometry-rays DIVE [--ties FILE.csv] [--step PX]
//! [--cell M] [--max-gap M] [--no-sweep] [--sweep-toml TOML] [--unknown-relief M]`
//!
//! For mosaic pixels on a lattice (`--step`, default 24 px): the pixel's point on the estimated height
//! map (the bundle adjustment's tie points `DIVE/mosaic-ties.csv`, or `--ties`, gridded as `inspecsub
//! mosaic` grids them, [`mosaic::relief::HeightMap::from_tie_points`], with the default `[relief]` but
//! for `--cell` and `--max-gap`, refined by the plane sweep as the mosaic is unless `--no-sweep`,
//! [`mosaic::sweep`]; only where the map [`mosaic::relief::HeightMap::supports`] it, as the
//! blend draws),
//! the image the blend would take there (the covering image whose pixel is nearest its centre among
//! those that see the point over the map), that image's pixel, and where the TRUE camera of that image
//! (`DIVE/truth/trajectory.csv`) sees through that pixel on the TRUE bottom (`DIVE/scenario.toml`): the
//! mosaic draws that true point at the pixel's place. Prints the displacement's RMS after the best
//! similarity in mosaic pixels, and the worst places (one per 96 px patch).

use anyhow::Context;
use mosaic::output::MosaicReport;
use mosaic::pose::CameraPose;
use mosaic::relief::HeightMap;
use nalgebra::{Matrix3, Vector3};
use std::path::PathBuf;

use crate::common::{dive_files, swept, ties, truth_poses};

/// The options of `studies geometry-rays`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dive folder.
    dive: PathBuf,
    /// The tie points (default `DIVE/mosaic-ties.csv`).
    #[arg(long, value_name = "FILE.csv")]
    ties: Option<PathBuf>,
    /// Spacing of the measured mosaic pixels.
    #[arg(long, value_name = "PX", default_value_t = 24)]
    step: usize,
    /// The height map's cell, m.
    #[arg(long, value_name = "M")]
    cell: Option<f64>,
    /// The widest gap the height map fills, m.
    #[arg(long, value_name = "M")]
    max_gap: Option<f64>,
    /// The height map from the tie points alone, not refined by the plane sweep.
    #[arg(long)]
    no_sweep: bool,
    /// The sweep's parameters as TOML (`'min_ncc = 0.8'`, the others at their defaults).
    #[arg(long, value_name = "TOML")]
    sweep_toml: Option<String>,
    /// The relief the blend assumes where the height map does not reach, m.
    #[arg(long, value_name = "M")]
    unknown_relief: Option<f64>,
}

/// Follows the rays of a lattice of mosaic pixels to the true bottom and prints the displacement.
pub fn run(args: Args) -> anyhow::Result<()> {
    let unknown_relief_m = args
        .unknown_relief
        .unwrap_or(mosaic::blend::BlendConfig::default().unknown_relief_m);
    let dive = args.dive;
    let ties = args.ties.unwrap_or_else(|| dive.join("mosaic-ties.csv"));
    let step = args.step;
    let mut config = mosaic::relief::HeightMapConfig::default();
    config.cell_m = args.cell.unwrap_or(config.cell_m);
    config.max_gap_m = args.max_gap.unwrap_or(config.max_gap_m);
    if let Some(text) = &args.sweep_toml {
        config.sweep = toml::from_str(text).context("--sweep-toml")?;
    }
    if args.no_sweep {
        config.sweep.enabled = false;
    }
    let report: MosaicReport = dive_files::read_report(&dive)?;
    let camera = dive_files::read_camera(&dive)?;
    let truth = truth_poses::TruthPoses::read(&dive)?;
    let (map, _) = HeightMap::from_tie_points(&ties::read_ties(&ties)?, &config)
        .with_context(|| ties.display().to_string())?;
    let map = if config.sweep.enabled {
        swept::refine(&report, &camera, &map, &config)?.0
    } else {
        map
    };
    let scen = dive.join("scenario.toml");
    let cfg = sim::ScenarioConfig::load(&scen).with_context(|| scen.display().to_string())?;
    let seabed = sim::build_seabed(&cfg).with_context(|| format!("{}: the bottom", scen.display()))?;
    let registration = report
        .registration
        .as_ref()
        .context("mosaic.json has no registration")?;
    struct View {
        centre: Vector3<f64>,
        r_wc: Matrix3<f64>,
        true_pose: CameraPose,
    }
    let views: Vec<View> = registration
        .placements
        .iter()
        .filter_map(|p| {
            let c = p.camera.as_ref()?;
            let t = truth.at(p.time)?;
            Some(View {
                centre: Vector3::from(c.centre),
                r_wc: Matrix3::from_row_slice(&c.r_wc),
                true_pose: CameraPose::from_vehicle(&camera, t[0], t[1], t[2], t[3], t[4], t[5]),
            })
        })
        .collect();
    let grid = &report.grid.grid;
    let px = (grid.pixel_to_world[0][0].powi(2) + grid.pixel_to_world[1][0].powi(2)).sqrt();
    let (fx, fy, cx, cy) = (camera.fx, camera.fy, camera.cx, camera.cy);
    let (w, h) = (camera.width as f64, camera.height as f64);
    let mut samples: Vec<Sample> = Vec::new();
    let (mut occluded_best, mut no_view) = (0usize, 0usize);
    for r in (step / 2..grid.height).step_by(step) {
        for c in (step / 2..grid.width).step_by(step) {
            let (n, e) = grid.world(c as f64, r as f64);
            let d = map.depth_at(n, e);
            if !d.is_finite() || !map.supports(n, e) {
                continue;
            }
            let x = Vector3::new(n, e, d);
            let mut best: Option<(f64, usize, [f64; 2], bool)> = None;
            for (k, v) in views.iter().enumerate() {
                let xc = v.r_wc.transpose() * (x - v.centre);
                if xc.z <= 0.0 {
                    continue;
                }
                let (u, vv) = (fx * xc.x / xc.z + cx, fy * xc.y / xc.z + cy);
                if u < 0.0 || vv < 0.0 || u >= w || vv >= h {
                    continue;
                }
                // Hidden when the ray from the point to the camera passes under the map.
                let to_cam = v.centre - x;
                let len = to_cam.norm();
                let hidden = (1..)
                    .map(|i| i as f64 * 0.004)
                    .take_while(|&s| s < len - 0.01)
                    .any(|s| {
                        let p = x + to_cam * (s / len);
                        // The blend's occlusion test takes the bottom higher where the map is a guess.
                        let raise = if map.supports(p.x, p.y) {
                            0.0
                        } else {
                            unknown_relief_m
                        };
                        map.depth_at(p.x, p.y) - raise < p.z - 0.002
                    });
                let score = ((u - cx) / w).hypot((vv - cy) / h) + if hidden { 10.0 } else { 0.0 };
                if best.is_none_or(|b| score < b.0) {
                    best = Some((score, k, [xc.x / xc.z, xc.y / xc.z], hidden));
                }
            }
            let Some((_, k, xn, hidden)) = best else {
                no_view += 1;
                continue;
            };
            occluded_best += hidden as usize;
            let tp = &views[k].true_pose;
            let dir = tp.r_wc * Vector3::new(xn[0], xn[1], 1.0);
            let o = Vector3::from(tp.centre);
            let Some(hit) = seabed.intersect_ray(&o, &dir, 5.0) else {
                continue;
            };
            let t = o + dir * hit.t;
            samples.push(([c as f64, r as f64], [n, e], [t.x, t.y]));
        }
    }
    let m = samples.len() as f64;
    let mut res = similarity_residuals(&samples, px);
    let (sa, sb, ma, mb) = similarity(&samples);
    let rms = (res.iter().map(|r| r.0 * r.0).sum::<f64>() / m).sqrt();
    res.sort_by(|a, b| a.0.total_cmp(&b.0));
    let q = |f: f64| res[((res.len() - 1) as f64 * f) as usize].0;
    println!(
        "{} samples (step {step} px; {no_view} seen by no image, best image hidden at {occluded_best}): \
         residual after the best similarity RMS {rms:.2} px, median {:.2}, p95 {:.2}, p99 {:.2}, max {:.2}; \
         scale {:+.5}, offset mosaic − truth N {:+.4} E {:+.4} m",
        res.len(),
        q(0.5),
        q(0.95),
        q(0.99),
        q(1.0),
        sa.hypot(sb) - 1.0,
        mb[0] - ma[0],
        mb[1] - ma[1]
    );
    // The measure, in truth: 96 px patches (as `geometry_truth` measures them), each the median
    // of its samples (at least half of them covered), the best similarity of the patches removed.
    let patch = 96usize;
    let mut cells: std::collections::BTreeMap<(usize, usize), Vec<usize>> = Default::default();
    for (i, s) in samples.iter().enumerate() {
        cells
            .entry((s.0[0] as usize / patch, s.0[1] as usize / patch))
            .or_default()
            .push(i);
    }
    let per_patch = (patch / step).pow(2);
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let patches: Vec<([f64; 2], [f64; 2], [f64; 2])> = cells
        .iter()
        .filter(|(_, v)| 2 * v.len() >= per_patch)
        .map(|(&(c, r), v)| {
            let mut m: [Vec<f64>; 4] = Default::default();
            for &i in v {
                m[0].push(samples[i].1[0]);
                m[1].push(samples[i].1[1]);
                m[2].push(samples[i].2[0]);
                m[3].push(samples[i].2[1]);
            }
            let pos = [((c * patch + patch / 2) as f64), ((r * patch + patch / 2) as f64)];
            (
                pos,
                [med(&mut m[0]), med(&mut m[1])],
                [med(&mut m[2]), med(&mut m[3])],
            )
        })
        .collect();
    let mut pres = similarity_residuals(&patches, px);
    let prms = (pres.iter().map(|r| r.0 * r.0).sum::<f64>() / pres.len() as f64).sqrt();
    pres.sort_by(|a, b| a.0.total_cmp(&b.0));
    let pq = |f: f64| pres[((pres.len() - 1) as f64 * f) as usize].0;
    println!(
        "{} patches of {patch} px: residual after their best similarity RMS {prms:.2} px, median {:.2}, p95 {:.2}, max {:.2}",
        pres.len(),
        pq(0.5),
        pq(0.95),
        pq(1.0)
    );
    let tot: f64 = res.iter().map(|r| r.0 * r.0).sum();
    let over = |t: f64| res.iter().filter(|r| r.0 > t).map(|r| r.0 * r.0).sum::<f64>() / tot;
    println!(
        "share of the sum of squares beyond 5 px {:.2}, beyond 10 px {:.2}, beyond 30 px {:.2}",
        over(5.0),
        over(10.0),
        over(30.0)
    );
    // The worst places, one per 96 px patch (a bad spot covers many samples).
    let mut seen = std::collections::HashSet::new();
    let worst = res
        .iter()
        .rev()
        .filter(|r| seen.insert((r.1[0] as usize / patch, r.1[1] as usize / patch)));
    for r in worst.take(15) {
        let (n, e) = grid.world(r.1[0], r.1[1]);
        let (tn, te) = (n - (mb[0] - ma[0]), e - (mb[1] - ma[1]));
        println!(
            "  at ({:.0}, {:.0}) px: {:.1} px ({:+.1}, {:+.1}); map depth {:.3} m, true depth there {:.3} m (offset removed)",
            r.1[0],
            r.1[1],
            r.0,
            r.2[0],
            r.2[1],
            map.depth_at(n, e),
            seabed.height_at(tn, te)
        );
    }
    Ok(())
}

type Sample = ([f64; 2], [f64; 2], [f64; 2]);

/// The best similarity (least squares) from the samples' true points to their mosaic points:
/// (a, b, true centroid, mosaic centroid), the map q = mq + [a −b; b a] (p − mp).
fn similarity(samples: &[Sample]) -> (f64, f64, [f64; 2], [f64; 2]) {
    let m = samples.len() as f64;
    let (mut ma, mut mb) = ([0.0; 2], [0.0; 2]);
    for s in samples {
        for i in 0..2 {
            ma[i] += s.2[i] / m;
            mb[i] += s.1[i] / m;
        }
    }
    let (mut sxx, mut a1, mut a2) = (0.0, 0.0, 0.0);
    for s in samples {
        let (p, q) = ([s.2[0] - ma[0], s.2[1] - ma[1]], [s.1[0] - mb[0], s.1[1] - mb[1]]);
        sxx += p[0] * p[0] + p[1] * p[1];
        a1 += p[0] * q[0] + p[1] * q[1];
        a2 += p[0] * q[1] - p[1] * q[0];
    }
    (a1 / sxx, a2 / sxx, ma, mb)
}

/// Per sample: |residual| px, its mosaic pixel, the residual (north, east) px, after [`similarity`].
fn similarity_residuals(samples: &[Sample], px: f64) -> Vec<(f64, [f64; 2], [f64; 2])> {
    let (sa, sb, ma, mb) = similarity(samples);
    samples
        .iter()
        .map(|s| {
            let p = [s.2[0] - ma[0], s.2[1] - ma[1]];
            let pred = [mb[0] + sa * p[0] - sb * p[1], mb[1] + sb * p[0] + sa * p[1]];
            let d = [(s.1[0] - pred[0]) / px, (s.1[1] - pred[1]) / px];
            (d[0].hypot(d[1]), s.0, d)
        })
        .collect()
}
