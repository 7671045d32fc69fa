//! The simulator behind the interface traits (hardware in the loop, §3.2): one implementation shared by
//! `inspecsub dive`, the closed-loop tests and the benches. The vehicle's dynamics are stepped from the
//! thruster setpoints at the simulator's tick up to each cycle's time, the sensor suite is fed the true
//! state, and the control sees only sensor messages: the truth messages are kept aside (for the dive
//! log) or dropped, and pictures are passed on only while the camera is on.
//!
//! Behind the `sim` feature (on by default): a build for the real vehicle leaves it out with
//! `default-features = false` and so does not link the simulator.

use crate::{Actuators, ControlConfig, Sensors};
use sim::relief::Relief;
use sim::{ScenarioConfig, SensorSuite, Vehicle, VehicleState};
use std::collections::HashSet;
use types::{Message, ThrusterSetpoints, Time};

/// The simulated vehicle as [`Sensors`] + [`Actuators`].
pub struct SimPlant<'a> {
    /// The vehicle's dynamics.
    pub vehicle: Vehicle,
    /// Its sensors.
    pub suite: SensorSuite<'a>,
    /// Simulated time the vehicle has been stepped to, s.
    pub time: Time,
    /// The simulator's tick, s.
    pub tick: f64,
    /// The thruster setpoints last written (−1…1).
    pub setpoints: [f64; 6],
    /// The camera is on (pictures reach the control and the log).
    pub camera_on: bool,
    /// Keep the truth messages in [`SimPlant::truth`] (for a dive log) instead of dropping them.
    pub record_truth: bool,
    /// The truth messages read since the caller last drained them (only with `record_truth`).
    pub truth: Vec<Message>,
    /// Files of the pictures passed on while the camera was on (the ones to render).
    pub kept_images: HashSet<String>,
}

impl<'a> SimPlant<'a> {
    /// The scenario's vehicle at `start`, in its water current, with its sensor suite over `relief`.
    pub fn new(cfg: &ScenarioConfig, relief: &'a dyn Relief, start: VehicleState) -> Self {
        let mut vehicle = Vehicle::new(cfg.vehicle.clone(), start);
        vehicle.set_current(cfg.water.current_ned_m_s);
        let mut suite = SensorSuite::new(cfg, relief);
        suite.advance(vehicle.state().sample(0.0));
        Self {
            vehicle,
            suite,
            time: 0.0,
            tick: cfg.tick_s,
            setpoints: [0.0; 6],
            camera_on: false,
            record_truth: false,
            truth: Vec::new(),
            kept_images: HashSet::new(),
        }
    }

    /// The true state of the vehicle.
    pub fn state(&self) -> &VehicleState {
        self.vehicle.state()
    }
}

impl Sensors for SimPlant<'_> {
    fn read(&mut self, now: Time, out: &mut Vec<Message>) {
        while self.time + 0.5 * self.tick < now {
            self.vehicle.step(&self.setpoints, self.tick);
            self.time += self.tick;
            self.suite.advance(self.vehicle.state().sample(self.time));
        }
        for m in self.suite.drain(now) {
            match m {
                Message::TruthPose(_) | Message::TruthBoat(_) => {
                    if self.record_truth {
                        self.truth.push(m);
                    }
                }
                Message::Image(ref e) => {
                    if self.camera_on {
                        self.kept_images.insert(e.file.clone());
                        out.push(m);
                    }
                }
                m => out.push(m),
            }
        }
    }
}

impl Actuators for SimPlant<'_> {
    fn thrusters(&mut self, sp: &ThrusterSetpoints) {
        self.setpoints = sp.setpoints;
    }
    fn camera(&mut self, _: Time, on: bool, _: f64) {
        self.camera_on = on;
    }
}

/// The control configuration matching a scenario's vehicle: its thrusters (configuration matrix, thrust,
/// reverse ratio), its net buoyancy and its DVL's beam geometry; everything else the defaults.
pub fn control_config(cfg: &ScenarioConfig) -> ControlConfig {
    let mut c = ControlConfig::default();
    c.environment.dvl_beam_angle_deg = cfg.sensors.dvl.beam_angle_deg;
    c.environment.dvl_beam_azimuth_deg = cfg.sensors.dvl.beam_azimuth_deg;
    c.allocation.thrust_matrix = cfg.vehicle.thrust_matrix();
    c.allocation.max_thrust_n = cfg.vehicle.max_thrust_n;
    c.allocation.reverse_thrust_ratio = cfg.vehicle.reverse_thrust_ratio;
    c.velocity.net_buoyancy_n = cfg.vehicle.net_buoyancy_n;
    c
}
