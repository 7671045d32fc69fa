//! `inspecsub report DIVE` and `inspecsub targets DIVE`.

use crate::stdout::out;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Dive folder; `report.html` is written into it.
    pub dive: PathBuf,
}

/// The shells' least contrast on a mosaic (in the blend's linear intensity, see
/// `targets::mosaic_count::run_targets`): 0.2, above the detector's 0.16 for single turbid frames: the
/// blended mosaic's bare bottom carries a streaky texture that the closed-outline tests do not all reject,
/// and a mosaic has no second view to weed it out.
pub const MOSAIC_MIN_CONTRAST: f64 = 0.2;

/// Arguments of `targets`.
#[derive(Args, Debug)]
pub struct TargetsArgs {
    /// Dive folder holding `mosaic.json` + `mosaic.tif`; `targets.csv` and `density.csv` are written into it.
    pub dive: PathBuf,
    /// Smallest shell diameter, m.
    #[arg(long, default_value_t = 0.01)]
    pub min_diameter: f64,
    /// Largest shell diameter, m.
    #[arg(long, default_value_t = 0.03)]
    pub max_diameter: f64,
    /// Smallest darkening of a shell against its surroundings (fraction of their brightness).
    #[arg(long, default_value_t = MOSAIC_MIN_CONTRAST)]
    pub min_contrast: f64,
}

/// Runs `report`.
pub fn run_report(args: ReportArgs) -> Result<PathBuf> {
    let path = report::dive::write_report(&args.dive)
        .with_context(|| format!("reporting {}", args.dive.display()))?;
    out!("wrote {}", path.display())?;
    Ok(path)
}

/// Runs `targets`; returns the outcome for the demo's summary.
pub fn run_targets(args: TargetsArgs) -> Result<targets::mosaic_count::TargetsOutcome> {
    if !(args.min_diameter > 0.0 && args.max_diameter >= args.min_diameter) {
        anyhow::bail!("--min-diameter must be positive and not above --max-diameter");
    }
    let cfg = targets::TargetConfig {
        min_diameter_m: args.min_diameter,
        max_diameter_m: args.max_diameter,
        min_contrast: args.min_contrast,
        ..Default::default()
    };
    let o = targets::mosaic_count::run_targets(&args.dive, &cfg)
        .with_context(|| format!("targets in {}", args.dive.display()))?;
    targets::mosaic_count::write_targets_score(&args.dive, &o)?;
    out!(
        "{} shells found; wrote targets.csv and density.csv (per m², {} m cells)",
        o.found.len(),
        o.cell_m
    )?;
    if let Some(s) = o.score {
        out!(
            "against truth ({} shells in coverage): precision {:.3}, recall {:.3}{}",
            o.truth_in_coverage,
            s.precision,
            s.recall,
            o.matched_rms_m
                .map(|r| format!(", local position RMS {:.1} mm", r * 1e3))
                .unwrap_or_default()
        )?;
    }
    if let Some(b) = o.matched_bias_m {
        out!(
            "mosaic georeference offset against truth: {:.3} m north, {:.3} m east",
            b[0],
            b[1]
        )?;
    }
    Ok(o)
}
