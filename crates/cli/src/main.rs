//! `inspecsub`: the command line. Thin by design: it parses arguments, shows progress and calls the
//! library crates; nothing here knows how a fix is computed or a mosaic blended.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod demo;
mod dive;
mod exit;
mod import_cmd;
mod log;
mod mission_cmd;
mod mosaic_cmd;
mod navigate;
mod process;
mod register_cmd;
mod report_cmd;
mod simulate;
mod staged_folder;
mod stdout;

#[derive(Parser)]
#[command(
    name = "inspecsub",
    version,
    about = "Underwater visual inspection: from a dive to a georeferenced photomosaic",
    after_long_help = "Exit status: 0 done; 1 internal failure; 2 bad usage (arguments); 3 bad input data \
                       (a file that cannot be read or parsed, a configuration key or value that is wrong, data that \
                       give nothing to work on); 141 output pipe closed. See docs/cli.md."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// More diagnostics from the libraries on stderr (`-v` info, `-vv` debug); `RUST_LOG` overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Only errors from the libraries' diagnostics (`-q`).
    #[arg(short = 'q', long, global = true, conflicts_with = "verbose")]
    errors_only: bool,
}

/// The libraries' `tracing` diagnostics on stderr, at the level `-v` / `-q` ask for (warnings by default).
fn init_diagnostics(verbose: u8, errors_only: bool) {
    let level = match (errors_only, verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    // A second subscriber (a test harness that set one) is not an error worth stopping for.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

#[derive(Subcommand)]
enum Command {
    /// List the channels every dive log may hold.
    Channels,
    /// Look into a dive log: `info`, `export` (CSV), `import` (raw device captures).
    Log {
        #[command(subcommand)]
        command: log::LogCommand,
    },
    /// Check a mission (MCL): parse, type-check, compile to a Petri net, prove it safe (`--dot` prints it).
    #[command(alias = "missions")]
    Mission(mission_cmd::MissionArgs),
    /// Fly a mission closed-loop in the simulator (navigator in the loop) into a dive folder.
    Dive(dive::DiveArgs),
    /// Build the georeferenced photomosaic (mosaic.tif, mosaic.png, mosaic.json) of a dive or of your own
    /// images + navigation.
    Mosaic(mosaic_cmd::MosaicArgs),
    /// Register image pairs (SURF, RANSAC, DLT + LM, direct refinement): the homography A → B, one pair
    /// from the command line or many from `--pairs PAIRS.csv`.
    Register(register_cmd::RegisterArgs),
    /// Navigate a dive (EKF of §4, outlier gates, late USBL fixes; `--smooth` for the smoothed
    /// trajectory) into DIVE/nav.csv, with a report of every sensor and, on simulated dives, the error.
    Navigate(navigate::NavigateArgs),
    /// The whole chain on a simulated dive: simulate, navigate, mosaic, count mussels, report.
    Demo(demo::DemoArgs),
    /// Write DIVE/report.html: mission timeline, trajectories and errors, coverage, mosaic, figures.
    Report(report_cmd::ReportArgs),
    /// Count zebra mussels on the dive's mosaic: DIVE/targets.csv, DIVE/density.csv, precision/recall
    /// against the simulator's truth.
    Targets(report_cmd::TargetsArgs),
    /// Fly a simulated dive (vehicle, surface unit, sensors, camera) into a dive folder with its truth.
    Simulate(simulate::SimulateArgs),
    /// The chain navigate → mosaic → targets → report with one configuration file, each stage skipped
    /// when its inputs and configuration are those of its last run; a mosaic killed during its blend
    /// resumes there (docs/process.md).
    Process(process::ProcessArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_diagnostics(cli.verbose, cli.errors_only);
    let result: anyhow::Result<()> = match cli.command {
        Command::Channels => types::Message::CHANNELS
            .iter()
            .try_for_each(|c| stdout::out!("{c}"))
            .map_err(anyhow::Error::from),
        Command::Log { command } => log::run(command),
        Command::Mission(args) => mission_cmd::run(args),
        Command::Dive(args) => dive::run(args),
        Command::Mosaic(args) => mosaic_cmd::run(args),
        Command::Navigate(args) => navigate::run(args),
        Command::Register(args) => register_cmd::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Process(args) => process::run(args),
        Command::Report(args) => report_cmd::run_report(args).map(|_| ()),
        Command::Targets(args) => report_cmd::run_targets(args).map(|_| ()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`| head`) ends the command as it ends `cat`: quietly, with the status a shell
        // reports for a process stopped by SIGPIPE (128 + 13), so `set -o pipefail` scripts see the same.
        Err(e)
            if e.downcast_ref::<stdout::StdoutError>()
                .is_some_and(|e| e.is_closed_pipe()) =>
        {
            ExitCode::from(141)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit::code(&e))
        }
    }
}
