//! `inspecsub log import`: raw captures of real devices (NMEA 0183, RDI PD6, CSV) → a dive folder.

use crate::stdout::out;
use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use dive_io::DiveWriter;
use dive_io::import::{CsvTime, Format, ImportOptions, NaiveDate, import_files, parse_date};
use std::path::PathBuf;

/// Format of the capture files.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FormatArg {
    /// NMEA 0183: GGA, GST, HDT, DPT, RMC, ZDA.
    Nmea,
    /// Teledyne RDI PD6 (ASCII DVL output).
    Pd6,
    /// CSV with a header; first column `time`, then the channel's fields by name.
    Csv,
}

/// How the `time` column of a CSV is written.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum CsvTimeArg {
    /// ISO 8601 if it has a `-`, Unix seconds if ≥ 1e9, dive seconds otherwise.
    Auto,
    /// Seconds on the dive clock.
    Dive,
    /// Unix seconds (UTC).
    Unix,
    /// ISO 8601 / RFC 3339.
    Iso,
}

/// Arguments of `log import`.
#[derive(Args, Debug)]
pub struct ImportArgs {
    /// Format of the capture files.
    #[arg(long, value_enum)]
    pub format: FormatArg,
    /// Capture files (a line may start with the host time it was received, then a space).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// The dive folder to write (its log.mcap and dive.toml; an existing log only with --force).
    #[arg(long, value_name = "DIVE")]
    pub out: PathBuf,
    /// Replace the log of a DIVE that already has one.
    #[arg(long)]
    pub force: bool,
    /// CSV: the channel of the rows (default: the file name, e.g. depth.csv → depth).
    #[arg(long)]
    pub channel: Option<String>,
    /// CSV: how the `time` column is written.
    #[arg(long, value_enum, default_value = "auto")]
    pub csv_time: CsvTimeArg,
    /// NMEA: UTC date of a capture that has no RMC/ZDA and no host times.
    #[arg(long, value_name = "YYYY-MM-DD", value_parser = date)]
    pub date: Option<NaiveDate>,
    /// Description stored with the dive (site, vehicle, operator).
    #[arg(long, default_value = "")]
    pub description: String,
    /// TOML file with import options (the fields of `ImportOptions`, units SI); flags override it.
    #[arg(long, value_name = "TOML")]
    pub config: Option<PathBuf>,
    /// PD6: also write the `:SA` heading of the DVL as heading messages.
    #[arg(long)]
    pub pd6_heading: bool,
    /// PD6: σ of one beam's velocity, m/s.
    #[arg(long, value_name = "M_PER_S")]
    pub beam_sigma: Option<f64>,
    /// PD6: beam angle of the DVL, degrees.
    #[arg(long, value_name = "DEG")]
    pub beam_angle: Option<f64>,
    /// Fail (exit 1) when any line of any file had an error, after writing the dive.
    #[arg(long)]
    pub strict: bool,
}

/// A `--date` that does not read as YYYY-MM-DD.
#[derive(Debug, thiserror::Error)]
#[error("`{0}` is not a date YYYY-MM-DD")]
struct NotADate(String);

fn date(s: &str) -> Result<NaiveDate, NotADate> {
    parse_date(s).ok_or_else(|| NotADate(s.to_string()))
}

fn options(args: &ImportArgs) -> anyhow::Result<ImportOptions> {
    let mut o = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            toml::from_str(&text).with_context(|| format!("{}: not valid import options", p.display()))?
        }
        None => ImportOptions::default(),
    };
    if args.channel.is_some() {
        o.channel.clone_from(&args.channel);
    }
    o.csv_time = match args.csv_time {
        CsvTimeArg::Auto => CsvTime::Auto,
        CsvTimeArg::Dive => CsvTime::Dive,
        CsvTimeArg::Unix => CsvTime::Unix,
        CsvTimeArg::Iso => CsvTime::Iso,
    };
    o.date = args.date.or(o.date);
    if !args.description.is_empty() {
        o.description.clone_from(&args.description);
    }
    o.pd6.emit_heading |= args.pd6_heading;
    if let Some(s) = args.beam_sigma {
        if !(s.is_finite() && s > 0.0) {
            bail!("--beam-sigma must be a positive number of m/s, not {s}");
        }
        o.pd6.beam_sigma_mps = s;
    }
    if let Some(a) = args.beam_angle {
        if !(f64::EPSILON..90.0).contains(&a) {
            bail!("--beam-angle must be between 0 and 90 degrees, not {a}");
        }
        o.pd6.beam_angle_rad = a.to_radians();
    }
    Ok(o)
}

/// Runs `log import`: reads every file, prints one summary per file, writes the dive.
pub fn run(args: &ImportArgs) -> anyhow::Result<()> {
    let log = dive_io::DiveFolder::new(&args.out).log_mcap();
    if log.exists() && !args.force {
        bail!(
            "{} already holds a dive log; give --force to replace it",
            args.out.display()
        );
    }
    let opts = options(args)?;
    let format = match args.format {
        FormatArg::Nmea => Format::Nmea,
        FormatArg::Pd6 => Format::Pd6,
        FormatArg::Csv => Format::Csv,
    };
    let import = import_files(format, &args.files, &opts)?;
    for r in &import.reports {
        out!("{r}")?;
    }
    for w in &import.warnings {
        eprintln!("warning: {w}");
    }
    if import.messages.is_empty() {
        bail!("nothing to import: no file gave a message (see the summaries above)");
    }
    let mut writer = DiveWriter::create(&args.out, &import.info)
        .with_context(|| format!("cannot create dive {}", args.out.display()))?;
    for m in &import.messages {
        writer
            .write(m)
            .with_context(|| format!("writing dive {}", args.out.display()))?;
    }
    writer
        .finish()
        .with_context(|| format!("finishing dive {}", args.out.display()))?;
    out!(
        "wrote {} messages to {} (clock zero {} Unix s, origin {:.8}° {:.8}° {:.3} m)",
        import.messages.len(),
        args.out.display(),
        import.info.start_unix_s,
        import.info.origin.latitude_deg,
        import.info.origin.longitude_deg,
        import.info.origin.height_m
    )?;
    let bad: u64 = import.reports.iter().map(|r| r.errors()).sum();
    if args.strict && bad > 0 {
        bail!("{bad} bad lines (--strict)");
    }
    Ok(())
}
