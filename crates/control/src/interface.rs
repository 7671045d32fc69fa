//! The interface module (§3.2): what the control architecture reads and writes, as two traits. Real
//! drivers and the simulator both implement them; nothing above this module knows which one it talks to.

use types::{Message, ThrusterSetpoints, Time};

/// The vehicle's sensors.
pub trait Sensors {
    /// Appends to `out` every sensor message that arrived up to `now`, in arrival order.
    fn read(&mut self, now: Time, out: &mut Vec<Message>);
}

/// The vehicle's actuators.
pub trait Actuators {
    /// Sets the six thrusters (normalised to [−1, 1], order of [`ThrusterSetpoints`]).
    fn thrusters(&mut self, setpoints: &ThrusterSetpoints);
    /// Switches the downward camera on at `rate_hz`, or off.
    fn camera(&mut self, time: Time, on: bool, rate_hz: f64);
}

/// A vehicle's whole interface: its sensors and its actuators (usually one driver object, or the
/// simulator).
pub trait VehicleInterface: Sensors + Actuators {}

impl<T: Sensors + Actuators> VehicleInterface for T {}
