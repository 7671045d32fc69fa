//! The Mission Control System of the paper's §3.5 (Palomeras et al. 2009): a mission written in the
//! Mission Control Language (MCL, `docs/mcl.md`) is parsed, type-checked against the behaviours the
//! vehicle offers, compiled to a Petri net, proved safe by reachability, and executed by firing
//! transitions on events, sending actions to the control architecture through the [`Aal`] trait.
//!
//! Key decision: every MCL construct compiles to a Petri-net *block* with one `begin`, one `ok` and one
//! `fail` place, and blocks compose only through those places. Aborting a block (timeout, monitor,
//! the first branch of a `parallel any`) uses *reset arcs* that empty every place of the block, so the
//! composition stays 1-safe by construction and the reachability check can prove it. The mission knows
//! behaviours only as names with typed parameters and possible outcomes ([`Catalogue`]); which code runs
//! them is the AAL's business, so the same mission runs on the simulator and on the robot.
#![deny(missing_docs)]

mod analysis;
mod ast;
mod catalogue;
mod check;
mod executor;
mod net;
mod parser;

pub use analysis::{Analysis, AnalysisError, analyse};
pub use ast::{Mission, Param, Span, Stmt, StmtKind, Value};
pub use catalogue::{BehaviourSpec, Catalogue, Outcomes, ParamKind, ParamSpec};
pub use check::check;
pub use executor::{Aal, Executor, ExecutorError, MissionState, TaskEvent};
pub use net::{Action, Guard, PetriNet, Place, PlaceId, Task, TaskId, Transition, compile};
pub use parser::parse;

/// A problem in a mission file, located at line:column.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{line}:{column}: {message}")]
pub struct MissionError {
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

impl MissionError {
    pub(crate) fn at(span: Span, message: impl Into<String>) -> Self {
        Self {
            line: span.line,
            column: span.column,
            message: message.into(),
        }
    }
}

/// Parses, type-checks, compiles and analyses a mission: what `inspecsub mission check` does.
pub fn load(source: &str, catalogue: &Catalogue) -> Result<(Mission, PetriNet, Analysis), MissionError> {
    let mission = parse(source)?;
    check(&mission, catalogue)?;
    let net = compile(&mission, catalogue)?;
    let analysis = analyse(&net, 1_000_000).map_err(|e| e.into_mission_error(&net))?;
    Ok((mission, net, analysis))
}
