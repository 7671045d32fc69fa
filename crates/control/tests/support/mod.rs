//! Closed-loop runs for the tests and benches: the control system flying the simulator through
//! [`control::simulation::SimPlant`] (the same plant `inspecsub dive` flies), one sample per cycle.

#![allow(dead_code)]

use control::simulation::{SimPlant, control_config};
use control::{ControlSystem, Mode, OperatorScript};
use sim::relief::Relief;
use sim::{ScenarioConfig, VehicleState};
use types::{Message, Time};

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
    fly_with(cfg, control_config(cfg), relief, start, mission, mode, max_s)
}

/// [`fly`] with a given control configuration.
pub fn fly_with(
    cfg: &ScenarioConfig,
    ccfg: control::ControlConfig,
    relief: &dyn Relief,
    start: VehicleState,
    mission: &str,
    mode: Mode,
    max_s: f64,
) -> Vec<Sample> {
    let (_, net, _) = mission::load(mission, &mission::Catalogue::ictineu()).expect("mission");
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
