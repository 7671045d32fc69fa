//! `inspecsub mission check FILE [--dot]`: parse, type-check, compile and prove a mission (the `mission`
//! crate does the work; this file prints).

use crate::stdout::{out, out_raw};
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// Arguments of `inspecsub mission`.
#[derive(Args, Debug)]
pub struct MissionArgs {
    #[command(subcommand)]
    command: MissionCommand,
}

#[derive(Subcommand, Debug)]
enum MissionCommand {
    /// Parse, type-check behaviours and parameters, build the Petri net and prove by reachability that it
    /// is 1-safe and cannot deadlock; prints a summary, or the error as FILE:line:column: message.
    Check {
        /// The mission file (MCL, see docs/mcl.md).
        file: PathBuf,
        /// Print the Petri net in Graphviz DOT instead of the summary.
        #[arg(long)]
        dot: bool,
    },
    /// List the behaviours, their parameters (with units and defaults) and the events a mission may use.
    Behaviours,
}

/// Runs the subcommand.
pub fn run(args: MissionArgs) -> Result<()> {
    match args.command {
        MissionCommand::Check { file, dot } => check(&file, dot),
        MissionCommand::Behaviours => {
            out_raw!("{}", catalogue_text(&mission::Catalogue::ictineu()))?;
            Ok(())
        }
    }
}

fn check(file: &std::path::Path, dot: bool) -> Result<()> {
    let src = std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let (m, net, analysis) = match mission::load(&src, &mission::Catalogue::ictineu()) {
        Ok(x) => x,
        Err(e) => bail!("{}:{}:{}: {}", file.display(), e.line, e.column, e.message),
    };
    if dot {
        out_raw!("{}", net.to_dot())?;
        return Ok(());
    }
    out!(
        "{}: mission \"{}\" ok: {} tasks, {} places, {} transitions, {} reachable markings, 1-safe, no deadlock",
        file.display(),
        m.name,
        net.tasks.len(),
        net.places.len(),
        net.transitions.len(),
        analysis.markings
    )?;
    out!(
        "  ends: ok {}, fail {}",
        if analysis.ok_reachable {
            "reachable"
        } else {
            "unreachable"
        },
        if analysis.fail_reachable {
            "reachable"
        } else {
            "unreachable"
        }
    )?;
    for t in &net.tasks {
        let params: Vec<String> = t
            .params
            .iter()
            .map(|(n, v)| format!("{n}={}", value_text(v)))
            .collect();
        out!(
            "  task {} {}:{} {}({})",
            t.id,
            t.span.line,
            t.span.column,
            t.behaviour,
            params.join(", ")
        )?;
    }
    Ok(())
}

fn value_text(v: &mission::Value) -> String {
    match v {
        mission::Value::Number(x) => format!("{x}"),
        mission::Value::Bool(b) => format!("{b}"),
        mission::Value::Text(s) => format!("\"{s}\""),
        mission::Value::List(items) => {
            let inner: Vec<String> = items.iter().map(value_text).collect();
            format!("[{}]", inner.join(", "))
        }
    }
}

fn catalogue_text(cat: &mission::Catalogue) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for b in &cat.behaviours {
        let outcomes = match (b.outcomes.ok, b.outcomes.fail) {
            (true, true) => "ok | fail",
            (true, false) => "ok",
            (false, true) => "fail",
            (false, false) => "runs until aborted",
        };
        let _ = writeln!(s, "{} — {} [{outcomes}]", b.name, b.doc);
        for p in &b.params {
            let kind = match &p.kind {
                mission::ParamKind::Number { min, max, unit } => format!("number in [{min}, {max}] {unit}"),
                mission::ParamKind::Bool => "bool".into(),
                mission::ParamKind::Points2 => "list of [x, y] points, m".into(),
            };
            let default = p
                .default
                .as_ref()
                .map_or("required".into(), |v| format!("default {}", value_text(v)));
            let _ = writeln!(s, "    {}: {kind}, {default} — {}", p.name, p.doc);
        }
    }
    let _ = writeln!(s, "events:");
    for (e, doc) in &cat.events {
        let _ = writeln!(s, "    {e} — {doc}");
    }
    s
}
