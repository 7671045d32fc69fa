//! The height map of a dive's tie points against the simulator's true bottom.
//!
//! `studies relief-truth DIVE [--ties FILE.csv] [--cell M]
//! [--max-gap M] [--offset NORTH EAST] [--sweep] [--sweep-toml TOML]`
//!
//! Grids the bundle adjustment's tie points (`DIVE/mosaic-ties.csv`, or `--ties`) as `inspecsub mosaic`
//! does ([`mosaic::relief::HeightMap::from_tie_points`], default `[relief]` but for `--cell` and
//! `--max-gap`) and compares it on a 2 mm lattice, where the map supports the mosaic, with the true
//! bottom (regenerated from `DIVE/scenario.toml`), by the true local slope: where the bottom is near
//! level, and on the flanks of rocks, where the ortho-mosaic's parallax comes from. `--offset`: the
//! estimate's horizontal offset from the truth, m (`geometry_truth` prints it), removed first; the
//! depth offset (the median on level ground) is removed too. `--sweep` (or `--sweep-toml` with the
//! `[relief.sweep]` parameters) also measures the map refined by the plane sweep as `inspecsub mosaic`
//! refines it ([`mosaic::sweep`], from the cameras in `DIVE/mosaic.json`).

use anyhow::Context;
use mosaic::relief::{HeightMap, HeightMapConfig};
use std::path::PathBuf;

use crate::common::{dive_files, swept, ties};

fn stats(v: &mut [f64]) -> String {
    if v.is_empty() {
        return "none".into();
    }
    let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    v.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    let q = |f: f64| v[((v.len() - 1) as f64 * f) as usize].abs() * 1000.0;
    format!(
        "{} nodes: RMS {:.1} mm, median {:.1}, p90 {:.1}, p99 {:.1} mm",
        v.len(),
        rms * 1000.0,
        q(0.5),
        q(0.9),
        q(0.99)
    )
}

/// The options of `studies relief-truth`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dive folder.
    dive: PathBuf,
    /// The tie points (default `DIVE/mosaic-ties.csv`).
    #[arg(long, value_name = "FILE.csv")]
    ties: Option<PathBuf>,
    /// The height map's cell, m.
    #[arg(long, value_name = "M")]
    cell: Option<f64>,
    /// The widest gap the height map fills, m.
    #[arg(long, value_name = "M")]
    max_gap: Option<f64>,
    /// The estimate's horizontal offset from the truth (mosaic − truth), m.
    #[arg(long, num_args = 2, value_names = ["NORTH", "EAST"], allow_negative_numbers = true)]
    offset: Option<Vec<f64>>,
    /// Also measure the map refined by the plane sweep.
    #[arg(long)]
    sweep: bool,
    /// The sweep's parameters as TOML (`'up_m = 0.45'`, the others at their defaults); implies `--sweep`.
    #[arg(long, value_name = "TOML")]
    sweep_toml: Option<String>,
}

/// Grids the tie points, compares the map with the true bottom and prints the figures.
pub fn run(args: Args) -> anyhow::Result<()> {
    let dive = args.dive;
    let ties = args.ties.unwrap_or_else(|| dive.join("mosaic-ties.csv"));
    let mut config = HeightMapConfig::default();
    config.max_gap_m = args.max_gap.unwrap_or(config.max_gap_m);
    config.cell_m = args.cell.unwrap_or(config.cell_m);
    let offset = args.offset.map_or([0.0; 2], |o| [o[0], o[1]]);
    let mut sweep = args.sweep;
    if let Some(text) = &args.sweep_toml {
        sweep = true;
        config.sweep = toml::from_str(text).context("--sweep-toml")?;
    }
    let tie_points = ties::read_ties(&ties)?;
    let scen = dive.join("scenario.toml");
    let cfg = sim::ScenarioConfig::load(&scen).with_context(|| scen.display().to_string())?;
    let seabed = sim::build_seabed(&cfg).with_context(|| format!("{}: the bottom", scen.display()))?;
    let t0 = std::time::Instant::now();
    let (map, st) = HeightMap::from_tie_points(&tie_points, &config)?;
    println!(
        "{} points, {} rejected; {} cells measured, {} filled; cell {} m ({:.2} s)",
        st.points,
        st.rejected,
        st.cells_measured,
        st.cells_filled,
        config.cell_m,
        t0.elapsed().as_secs_f64()
    );
    let mut maps = vec![("tie points", map)];
    if sweep {
        let report = dive_files::read_report(&dive)?;
        let camera = dive_files::read_camera(&dive)?;
        let t0 = std::time::Instant::now();
        let (refined, st) = swept::refine(&report, &camera, &maps[0].1, &config)?;
        println!(
            "sweep: {} nodes swept, {} accepted: {} confirmed, {} corrected, {} added, {} dropped ({:.2} s)",
            st.swept,
            st.confident,
            st.confirmed,
            st.corrected,
            st.added,
            st.dropped,
            t0.elapsed().as_secs_f64()
        );
        maps.push(("swept", refined));
    }
    for (name, map) in &maps {
        let [level, between, flank] = compare(map, &seabed, offset);
        println!("{name}:");
        println!("  level (slope < 0.3):   {level}");
        println!("  moderate (0.3–1):      {between}");
        println!("  flanks (slope > 1):    {flank}");
    }
    Ok(())
}

/// The map against the true bottom where it supports the mosaic, on a 2 mm lattice (between the nodes
/// too, where the blend samples it), by the true slope; the depth offset on level ground (its median,
/// map − truth: a bias of the scale shows here) removed and reported.
fn compare(map: &HeightMap, seabed: &sim::world::Seabed, offset: [f64; 2]) -> [String; 3] {
    let (n0, e0) = map.origin();
    let (cols, rows) = map.size();
    let cell = map.cell_m();
    let (mut level, mut flank, mut between) = (Vec::new(), Vec::new(), Vec::new());
    let step = 0.002;
    let (nn, ne) = (
        ((rows - 1) as f64 * cell / step) as usize,
        ((cols - 1) as f64 * cell / step) as usize,
    );
    for i in 0..nn {
        for j in 0..ne {
            let (n, e) = (n0 + i as f64 * step, e0 + j as f64 * step);
            if !map.supports(n, e) {
                continue;
            }
            let (tn, te) = (n - offset[0], e - offset[1]);
            let t = seabed.height_at(tn, te);
            let h = 0.005;
            let gn = (seabed.height_at(tn + h, te) - seabed.height_at(tn - h, te)) / (2.0 * h);
            let ge = (seabed.height_at(tn, te + h) - seabed.height_at(tn, te - h)) / (2.0 * h);
            let slope = gn.hypot(ge);
            let err = map.depth_at(n, e) - t;
            if slope < 0.3 {
                level.push(err);
            } else if slope > 1.0 {
                flank.push(err);
            } else {
                between.push(err);
            }
        }
    }
    let mut l: Vec<f64> = level.clone();
    l.sort_by(f64::total_cmp);
    let dz = if l.is_empty() { 0.0 } else { l[l.len() / 2] };
    for v in level.iter_mut().chain(between.iter_mut()).chain(flank.iter_mut()) {
        *v -= dz;
    }
    [
        format!("{} (offset {:+.1} mm removed)", stats(&mut level), dz * 1000.0),
        stats(&mut between),
        stats(&mut flank),
    ]
}
