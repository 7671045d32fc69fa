//! The height map of a dive's tie points against the simulator's true bottom.
//!
//! `cargo bench -p inspecsub-mosaic --bench relief_truth -- DIVE [--ties FILE.csv] [--cell M]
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

use inspecsub_mosaic as mosaic;
use mosaic::relief::{HeightMap, HeightMapConfig};
use std::path::PathBuf;

#[path = "common/offset_arg.rs"]
mod offset_arg;
#[path = "common/ties.rs"]
mod ties;

#[path = "common/dive_files.rs"]
mod dive_files;
#[path = "common/swept.rs"]
mod swept;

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

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1).filter(|a| a != "--bench");
    let usage = "usage: relief_truth DIVE [--ties FILE.csv] [--cell M] [--max-gap M] [--offset NORTH EAST] [--sweep] [--sweep-toml TOML]";
    let dive = PathBuf::from(args.next().ok_or(usage)?);
    let mut ties = dive.join("mosaic-ties.csv");
    let mut config = HeightMapConfig::default();
    let mut offset = [0.0f64; 2];
    let mut sweep = false;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--ties" => ties = PathBuf::from(args.next().ok_or(usage)?),
            "--max-gap" => {
                config.max_gap_m = args
                    .next()
                    .ok_or("--max-gap needs metres")?
                    .parse()
                    .map_err(|e| format!("--max-gap: {e}"))?
            }
            "--cell" => {
                config.cell_m = args
                    .next()
                    .ok_or("--cell needs metres")?
                    .parse()
                    .map_err(|e| format!("--cell: {e}"))?
            }
            "--offset" => offset = offset_arg::parse(&mut args)?,
            "--sweep" => sweep = true,
            // `--sweep-toml 'up_m = 0.45'`: the sweep's parameters, TOML, the others at their defaults.
            "--sweep-toml" => {
                sweep = true;
                config.sweep = toml::from_str(&args.next().ok_or("--sweep-toml needs TOML")?)
                    .map_err(|e| format!("--sweep-toml: {e}"))?
            }
            other => return Err(format!("unknown argument {other}; {usage}")),
        }
    }
    let tie_points = ties::read_ties(&ties)?;
    let scen = dive.join("scenario.toml");
    let cfg = sim::ScenarioConfig::load(&scen).map_err(|e| format!("{}: {e}", scen.display()))?;
    let seabed = sim::build_seabed(&cfg).map_err(|e| format!("{}: the bottom: {e}", scen.display()))?;
    let t0 = std::time::Instant::now();
    let (map, st) = HeightMap::from_tie_points(&tie_points, &config).map_err(|e| e.to_string())?;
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

fn main() {
    if let Err(e) = run() {
        eprintln!("relief_truth: {e}");
        std::process::exit(1);
    }
}
