//! The control architecture of the vehicle (paper §3.2–3.4) and its adapter to the Mission Control
//! System (§3.5): the interface traits, perception (the EKF navigator + an environment detector), the
//! behaviours, the coordinator, the velocity controller, the thruster allocation, the operator's
//! commands and modes, the safety supervisor and the 10 Hz cycle that runs them in that order.
//!
//! Key decision: every layer speaks *velocity* per DOF (surge, sway, heave, yaw). Behaviours turn their
//! goals into velocity requests with an activation level; the coordinator merges them by priority (Carreras
//! et al. 2007); one velocity controller and one allocation sit below. So behaviours stay small and
//! independent, blending is meaningful (mixing two velocities is a velocity; mixing two thrust vectors
//! after saturation is not), and the same stack runs teleoperated, semi-autonomous or autonomous — the
//! operator is just one more behaviour. The crate reads and writes the vehicle only through
//! [`interface::Sensors`] and [`interface::Actuators`]; it never knows whether a simulator or the robot
//! is on the other side.
#![deny(missing_docs)]

pub mod aal;
pub mod allocation;
pub mod behaviours;
pub mod coordinator;
pub mod interface;
pub mod operator;
pub mod perception;
#[cfg(feature = "sim")]
pub mod simulation;
pub mod supervisor;
pub mod system;
pub mod velocity;

pub use aal::{BehaviourSet, VehicleAal};
pub use allocation::{Allocation, AllocationConfig, ThrusterAllocator};
pub use interface::{Actuators, Sensors, VehicleInterface};
pub use operator::{Mode, OperatorCommand, OperatorScript};
pub use supervisor::{SafetyConfig, SafetyLevel};
pub use system::{ControlConfig, ControlError, ControlSystem, CycleReport};
