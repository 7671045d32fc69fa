//! The simulator bound to the control traits for the closed-loop tests and benches: the vehicle's
//! dynamics stepped from the thruster setpoints, the sensor suite fed its true state.

#![allow(dead_code)]

use control::{Actuators, ControlConfig, ControlSystem, Mode, OperatorScript, Sensors};
use sim::relief::Relief;
use sim::{ScenarioConfig, SensorSuite, Vehicle, VehicleState};
use types::{Message, ThrusterSetpoints, Time};

/// The simulated vehicle as sensors + actuators.
pub struct SimPlant<'a> {
    pub vehicle: Vehicle,
    pub suite: SensorSuite<'a>,
    pub time: Time,
    pub tick: f64,
    pub setpoints: [f64; 6],
    pub camera_on: bool,
}

impl<'a> SimPlant<'a> {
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
        }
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
                Message::TruthPose(_) | Message::TruthBoat(_) => {}
                Message::Image(_) if !self.camera_on => {}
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

/// The control configuration matching a scenario's vehicle.
pub fn control_config(cfg: &ScenarioConfig) -> ControlConfig {
    let mut c = ControlConfig::default();
    c.allocation.thrust_matrix = cfg.vehicle.thrust_matrix();
    c.allocation.max_thrust_n = cfg.vehicle.max_thrust_n;
    c.allocation.reverse_thrust_ratio = cfg.vehicle.reverse_thrust_ratio;
    c.velocity.net_buoyancy_n = cfg.vehicle.net_buoyancy_n;
    c
}

/// One sample of a closed-loop run.
#[derive(Debug, Clone)]
pub struct Sample {
    pub time: Time,
    pub truth: VehicleState,
    pub report: control::CycleReport,
    pub mission: Option<types::MissionStatus>,
}

/// Flies `mission` (MCL source) until it ends or `max_s`, one sample per cycle.
pub fn fly(
    cfg: &ScenarioConfig,
    relief: &dyn Relief,
    start: VehicleState,
    mission: &str,
    mode: Mode,
    max_s: f64,
) -> Vec<Sample> {
    let (_, net, _) = mission::load(mission, &mission::Catalogue::ictineu()).expect("mission");
    let ccfg = control_config(cfg);
    let period = ccfg.period_s;
    let mut sys = ControlSystem::new(ccfg, Some(net), mode, OperatorScript::default()).expect("control");
    let mut plant = SimPlant::new(cfg, relief, start);
    let mut out = Vec::new();
    let mut k = 1u64;
    loop {
        let now = k as f64 * period;
        let mut status = None;
        let report = sys.cycle(now, &mut plant, &mut |m: &Message| {
            if let Message::Mission(s) = m {
                status = Some(s.clone());
            }
        });
        out.push(Sample {
            time: now,
            truth: *plant.vehicle.state(),
            report: report.clone(),
            mission: status,
        });
        let ended = matches!(
            report.mission,
            Some(mission::MissionState::Succeeded) | Some(mission::MissionState::Failed)
        );
        if ended || now >= max_s {
            break;
        }
        k += 1;
    }
    out
}
