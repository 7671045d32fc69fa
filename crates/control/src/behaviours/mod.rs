//! The behaviours of §3.4. Each one reads the world model and proposes, for the DOFs it cares about, a
//! velocity setpoint in {V} with an activation level in [0, 1]; the coordinator merges the proposals by
//! priority. Each has typed parameters (the names and units of `mission::Catalogue::ictineu`), can be
//! reconfigured while enabled, and reports its goal reached or a failure.
//!
//! Position loops live here (a behaviour turns a position goal into a velocity request); the velocity
//! loop and the thrusters are below the coordinator, so every behaviour speaks the same language.
mod goto;
mod hold;
mod inspection;
mod law;
mod operator;
mod params;
mod payload;

pub use goto::GoTo;
pub use hold::{AchieveAltitudeDist, KeepDepth, KeepHeading, Surface};
pub use inspection::BottomInspection;
pub use operator::Teleoperation;
pub use payload::{Alarms, StartCamera};

use crate::operator::{Mode, OperatorState};
use crate::perception::WorldModel;
use mission::Value;

/// Surge, sway, heave, yaw.
pub const DOF_NAMES: [&str; 4] = ["surge", "sway", "heave", "yaw"];

/// One DOF of a proposal: a velocity setpoint (m/s, or rad/s for yaw) and how strongly it is wanted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    /// Setpoint.
    pub value: f64,
    /// Activation in [0, 1].
    pub activation: f64,
}

/// What a behaviour asks for in one cycle.
pub type Proposal = [Option<Request>; 4];

/// How a behaviour stands.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Still working.
    Running,
    /// Goal reached.
    Done,
    /// Failed, with the reason.
    Failed(String),
}

/// A request to an actuator other than the thrusters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Side {
    /// Switch the downward camera on (with its rate, Hz) or off.
    Camera {
        /// On or off.
        on: bool,
        /// Frame rate, Hz.
        rate_hz: f64,
    },
}

/// A behaviour's output for one cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// Velocity requests per DOF.
    pub proposal: Proposal,
    /// Status after this cycle.
    pub status: Status,
    /// Side requests.
    pub side: Option<Side>,
}

impl Output {
    fn new(proposal: Proposal, status: Status) -> Self {
        Self {
            proposal,
            status,
            side: None,
        }
    }
}

/// What a behaviour sees each cycle.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    /// Perception.
    pub world: &'a WorldModel,
    /// The operator's commands so far.
    pub operator: &'a OperatorState,
    /// The vehicle's mode.
    pub mode: Mode,
    /// Cycle period, s.
    pub dt: f64,
}

/// A bad parameter given to a behaviour.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{behaviour}: parameter `{param}`: {message}")]
pub struct ParamError {
    /// Behaviour.
    pub behaviour: &'static str,
    /// Parameter.
    pub param: String,
    /// What is wrong.
    pub message: String,
}

/// Named parameter values, as a mission task carries them.
pub type Params = [(String, Value)];

/// A behaviour of the reactive layer.
pub trait Behaviour: Send + std::fmt::Debug {
    /// Its name (the MCL name).
    fn name(&self) -> &'static str;
    /// One cycle.
    fn step(&mut self, ctx: &Context) -> Output;
    /// Replaces its parameters at run time; missing ones keep their values.
    fn reconfigure(&mut self, params: &Params) -> Result<(), ParamError>;
}

/// Builds the behaviour `name` from its parameters, with its default priority (higher wins):
/// safety first (Surface), then the operator, then terrain following over depth holding, then the
/// horizontal goals.
pub fn build(name: &str, params: &Params) -> Result<(Box<dyn Behaviour>, u8), ParamError> {
    let unknown = || ParamError {
        behaviour: "?",
        param: name.into(),
        message: "unknown behaviour".into(),
    };
    Ok(match name {
        "Surface" => (Box::new(Surface::from_params(params)?), 100),
        "Alarms" => (Box::new(Alarms::from_params(params)?), 90),
        "Teleoperation" => (Box::new(Teleoperation), 80),
        "AchieveAltitudeDist" => (Box::new(AchieveAltitudeDist::from_params(params)?), 60),
        "KeepDepth" => (Box::new(KeepDepth::from_params(params)?), 50),
        "KeepHeading" => (Box::new(KeepHeading::from_params(params)?), 50),
        "BottomInspection" => (Box::new(BottomInspection::from_params(params)?), 40),
        "GoTo" => (Box::new(GoTo::from_params(params)?), 30),
        "StartCamera" => (Box::new(StartCamera::from_params(params)?), 10),
        _ => return Err(unknown()),
    })
}
