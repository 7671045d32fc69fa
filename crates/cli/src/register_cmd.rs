//! `inspecsub register`: the pairwise registration of the mosaic pipeline (features, matching, RANSAC,
//! DLT + LM, direct refinement) on images a user names, without a dive: one pair on the command line or
//! many from a CSV. Calls `mosaic::register::{PreparedImage, register_pair}`; the images are taken as they
//! are (no lens undistortion), so the homography maps A's stored pixels to B's.

use anyhow::{Context, Result, bail};
use mosaic::features::{Surf, load_gray};
use mosaic::register::{PairFailure, PreparedImage, register_pair};
use mosaic::{MosaicError, RegisterConfig};
use rayon::prelude::*;
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `inspecsub register`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["a", "pairs"])))]
pub struct RegisterArgs {
    /// First image (its pixels are the homography's domain).
    #[arg(requires = "b")]
    pub a: Option<PathBuf>,
    /// Second image.
    pub b: Option<PathBuf>,
    /// CSV with columns `a,b` (image paths relative to the CSV's folder), one pair per row.
    #[arg(long, conflicts_with_all = ["a", "b"])]
    pub pairs: Option<PathBuf>,
    /// One JSON object per pair and line: `a`, `b`, `homography` (row-major 3×3, A pixels → B pixels;
    /// null when the pair fails), `inliers`, `matches`, and `error` when it failed.
    #[arg(long)]
    pub json: bool,
    /// TOML file with an optional `[register]` section (the mosaic's registration parameters).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Default, serde::Deserialize)]
#[serde(default)]
struct FileConfig {
    register: RegisterConfig,
}

/// The outcome of one pair, as printed.
#[derive(Debug, serde::Serialize)]
struct PairLine {
    a: String,
    b: String,
    homography: Option<[f64; 9]>,
    inliers: usize,
    matches: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

/// Runs the command; fails (exit 1) when an image cannot be read, after printing every pair.
pub fn run(args: RegisterArgs) -> Result<()> {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .context("--threads")?;
    }
    let cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<FileConfig>(&text)
                .with_context(|| format!("{}", p.display()))?
                .register
        }
        None => RegisterConfig::default(),
    };
    let pairs: Vec<(PathBuf, PathBuf)> = match (&args.a, &args.b, &args.pairs) {
        (Some(a), Some(b), None) => vec![(a.clone(), b.clone())],
        (None, None, Some(csv)) => read_pairs(csv)?,
        _ => bail!("give two images or --pairs PAIRS.csv"),
    };
    let detector = Surf::new(cfg.surf.clone());
    // Every image is prepared once, however many pairs it is in.
    let mut files: Vec<&PathBuf> = pairs.iter().flat_map(|(a, b)| [a, b]).collect();
    files.sort();
    files.dedup();
    let prepared: HashMap<&PathBuf, Result<PreparedImage, MosaicError>> = files
        .par_iter()
        .map(|&f| {
            let img = load_gray(f).and_then(|raw| PreparedImage::new(&raw, None, &detector, &cfg));
            (f, img)
        })
        .collect();
    let lines: Vec<PairLine> = pairs
        .par_iter()
        .enumerate()
        .map(|(k, (a, b))| register_one(a, b, &prepared, &cfg, k as u64))
        .collect();
    let mut unreadable = 0;
    let mut out = std::io::stdout().lock();
    let mut open = true;
    for line in &lines {
        // A reader that stops early (`| head`) closes the pipe: the rest is not wanted, which is no error.
        if open {
            let written = if args.json {
                writeln!(out, "{}", serde_json::to_string(line).context("JSON")?)
            } else {
                print_human(&mut out, line)
            };
            match written {
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => open = false,
                r => r.context("writing to stdout")?,
            }
        }
        if line
            .error
            .as_deref()
            .is_some_and(|e| e.starts_with("cannot read"))
        {
            unreadable += 1;
        }
    }
    if unreadable > 0 {
        bail!(
            "{unreadable} of {} pairs name an image that cannot be read",
            lines.len()
        );
    }
    Ok(())
}

fn register_one(
    a: &PathBuf,
    b: &PathBuf,
    prepared: &HashMap<&PathBuf, Result<PreparedImage, MosaicError>>,
    cfg: &RegisterConfig,
    seed: u64,
) -> PairLine {
    let mut line = PairLine {
        a: a.display().to_string(),
        b: b.display().to_string(),
        homography: None,
        inliers: 0,
        matches: 0,
        error: None,
    };
    let (pa, pb) = match (&prepared[a], &prepared[b]) {
        (Ok(pa), Ok(pb)) => (pa, pb),
        (Err(e), _) | (_, Err(e)) => {
            line.error = Some(e.to_string());
            return line;
        }
    };
    match register_pair(pa, pb, None, cfg, cfg.seed ^ seed) {
        Ok(r) => {
            let h = r.homography / r.homography[(2, 2)];
            line.homography = Some(std::array::from_fn(|k| h[(k / 3, k % 3)]));
            line.inliers = r.inliers;
            line.matches = r.matches;
        }
        Err(e) => {
            line.matches =
                mosaic::matching::match_features(&pa.features, &pb.features, None, &cfg.matching).len();
            if let PairFailure::FewInliers(n) | PairFailure::NotSignificant { inliers: n, .. } = e {
                line.inliers = n;
            }
            line.error = Some(e.to_string());
        }
    }
    line
}

fn print_human(out: &mut impl Write, line: &PairLine) -> std::io::Result<()> {
    match (&line.homography, &line.error) {
        (Some(h), _) => writeln!(
            out,
            "{} -> {}: {} inliers of {} matches\n  [{:12.6} {:12.6} {:12.4}]\n  [{:12.6} {:12.6} {:12.4}]\n  [{:12.3e} {:12.3e} {:12.6}]",
            line.a, line.b, line.inliers, line.matches, h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]
        ),
        (None, e) => writeln!(
            out,
            "{} -> {}: failed ({}; {} matches)",
            line.a,
            line.b,
            e.as_deref().unwrap_or("unknown"),
            line.matches
        ),
    }
}

/// Reads `a,b` rows; paths are relative to the CSV's folder.
fn read_pairs(csv_path: &Path) -> Result<Vec<(PathBuf, PathBuf)>> {
    let base = csv_path.parent().unwrap_or(Path::new("."));
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(csv_path)
        .with_context(|| format!("reading {}", csv_path.display()))?;
    let headers = rd
        .headers()
        .with_context(|| format!("{}: header", csv_path.display()))?
        .clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: no column `{name}` (need `a,b`)", csv_path.display()))
    };
    let (ia, ib) = (col("a")?, col("b")?);
    let mut out = Vec::new();
    for (k, rec) in rd.records().enumerate() {
        let line = k + 2;
        let rec = rec.with_context(|| format!("{}: line {line}", csv_path.display()))?;
        let field = |i: usize, name: &str| match rec.get(i) {
            Some(v) if !v.is_empty() => Ok(base.join(v)),
            _ => bail!("{}: line {line}: `{name}` is empty", csv_path.display()),
        };
        out.push((field(ia, "a")?, field(ib, "b")?));
    }
    if out.is_empty() {
        bail!("{}: no pairs", csv_path.display());
    }
    Ok(out)
}
