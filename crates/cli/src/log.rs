//! `inspecsub log …`: look into a dive log and get its data out.
//!
//! To add a `log` subcommand: one variant in [`LogCommand`] (its arguments in a struct, in its own
//! file when it is more than a few lines) and one arm in [`run`].

use crate::stdout::{StdoutError, out};
use anyhow::Context;
use clap::{Args, Subcommand};
use dive_io::log::{ChannelStats, DiveReader, LogStats, export_csv};
use std::path::PathBuf;

/// The `log` subcommands.
#[derive(Subcommand)]
pub enum LogCommand {
    /// Channels, message counts, rates, time span, gaps and clock problems of a dive log.
    Info(InfoArgs),
    /// Write one CSV per channel (`<channel>.csv`: `time`, then the message's fields).
    Export(ExportArgs),
    /// Import raw captures of real devices (NMEA 0183, RDI PD6, CSV) into a dive folder.
    Import(crate::import_cmd::ImportArgs),
}

/// Arguments of `log info`.
#[derive(Args)]
pub struct InfoArgs {
    /// The dive folder (or its log.mcap).
    pub dive: PathBuf,
    /// How many gaps and backward steps to list per channel.
    #[arg(long, default_value_t = 10)]
    pub max_listed: usize,
}

/// Arguments of `log export`.
#[derive(Args)]
pub struct ExportArgs {
    /// The dive folder (or its log.mcap).
    pub dive: PathBuf,
    /// Folder to write the CSV files into (created if needed).
    #[arg(long, value_name = "DIR")]
    pub csv: PathBuf,
}

/// Runs a `log` subcommand.
pub fn run(command: LogCommand) -> anyhow::Result<()> {
    match command {
        LogCommand::Info(args) => info(&args),
        LogCommand::Export(args) => export(&args),
        LogCommand::Import(args) => crate::import_cmd::run(&args),
    }
}

fn open(dive: &std::path::Path) -> anyhow::Result<DiveReader> {
    let reader = DiveReader::open(dive).with_context(|| format!("cannot open dive {}", dive.display()))?;
    if let Some(report) = reader.recovery() {
        eprintln!("warning: {report}");
    }
    Ok(reader)
}

fn info(args: &InfoArgs) -> anyhow::Result<()> {
    let reader = open(&args.dive)?;
    let info = reader.info();
    out!("dive:        {}", args.dive.display())?;
    out!("log:         {}", reader.log_path().display())?;
    if !info.description.is_empty() {
        out!("description: {}", info.description)?;
    }
    out!(
        "origin:      {:.8}° {:.8}° {:.3} m (WGS84){}",
        info.origin.latitude_deg,
        info.origin.longitude_deg,
        info.origin.height_m,
        if info.simulated { ", simulated" } else { "" }
    )?;
    out!("clock zero:  {} Unix s", info.start_unix_s)?;
    for c in reader.channels().iter().filter(|c| !c.known) {
        // Our own copies in Foxglove's schemas (docs/foxglove.md) are for its panels; anything else
        // another tool wrote.
        let (what, why) = if c.schema_name.starts_with("foxglove.") {
            ("Foxglove copy", "for Foxglove's panels")
        } else {
            ("foreign channel", "not read")
        };
        out!(
            "{what} `{}` ({}, {} messages): {why}",
            c.topic,
            c.schema_name,
            c.message_count
        )?;
    }
    let stats = LogStats::from_reader(&reader)?;
    match stats.time_range() {
        Some((a, b)) => out!(
            "messages:    {} from {a:.3} s to {b:.3} s ({:.3} s)",
            stats.message_count(),
            b - a
        )?,
        None => out!("messages:    none")?,
    }
    out!()?;
    out!(
        "{:<18} {:>9} {:>10} {:>11} {:>11} {:>11} {:>6} {:>9}",
        "channel",
        "messages",
        "rate Hz",
        "first s",
        "last s",
        "span s",
        "gaps",
        "backward"
    )?;
    for c in &stats.channels {
        out!(
            "{:<18} {:>9} {:>10} {:>11.3} {:>11.3} {:>11.3} {:>6} {:>9}",
            c.channel,
            c.count,
            c.mean_rate_hz.map_or("-".into(), |r| format!("{r:.3}")),
            c.first_s,
            c.last_s,
            c.span_s(),
            c.gaps.len(),
            c.backwards.len()
        )?;
    }
    for c in &stats.channels {
        print_problems(c, args.max_listed)?;
    }
    Ok(())
}

fn print_problems(c: &ChannelStats, max_listed: usize) -> Result<(), StdoutError> {
    if c.gaps.is_empty() && c.backwards.is_empty() && c.repeated == 0 {
        return Ok(());
    }
    out!()?;
    let period = c.median_period_s.map_or("-".into(), |p| format!("{p:.4} s"));
    out!("{}: median period {period}", c.channel)?;
    for g in c.gaps.iter().take(max_listed) {
        out!(
            "  gap       {:.3} s → {:.3} s ({:.3} s)",
            g.from_s,
            g.to_s,
            g.duration_s()
        )?;
    }
    if c.gaps.len() > max_listed {
        out!("  … and {} more gaps", c.gaps.len() - max_listed)?;
    }
    for b in c.backwards.iter().take(max_listed) {
        out!(
            "  backwards message #{}: {:.6} s after {:.6} s ({:.6} s back; kept)",
            b.index,
            b.to_s,
            b.from_s,
            b.from_s - b.to_s
        )?;
    }
    if c.backwards.len() > max_listed {
        out!("  … and {} more backward steps", c.backwards.len() - max_listed)?;
    }
    if c.repeated > 0 {
        out!("  {} messages repeat the time of the one before", c.repeated)?;
    }
    Ok(())
}

fn export(args: &ExportArgs) -> anyhow::Result<()> {
    let reader = open(&args.dive)?;
    let summary = export_csv(&reader, &args.csv)
        .with_context(|| format!("cannot export {} to {}", args.dive.display(), args.csv.display()))?;
    for (channel, (path, rows)) in &summary.files {
        out!("{channel:<18} {rows:>9} rows  {}", path.display())?;
    }
    Ok(())
}
