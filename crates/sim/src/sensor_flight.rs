//! The survey flown with the sensors alone: no camera, no controller, no log. What the navigator's tests
//! and studies fly, many dives at a time, in the order `run_scenario` writes the messages.

use crate::scenario::DRAIN_LAG_S;
use crate::world::Seabed;
use crate::{ScenarioConfig, SensorSuite, VehicleTruth};
use types::Message;

/// Flies `cfg`'s survey over `seabed` for `cfg.duration_s`: the sensors' messages in the order the
/// runner logs them (each tick drains what is [`DRAIN_LAG_S`] older than it), none after the dive's end,
/// and the suite, whose pings hold each USBL fix's truth.
pub fn fly_sensors<'a>(cfg: &ScenarioConfig, seabed: &'a Seabed) -> (Vec<Message>, SensorSuite<'a>) {
    let mut flyer = crate::survey::SurveyFlyer::new(cfg.survey.clone(), seabed, cfg.seed);
    let mut suite = SensorSuite::new(cfg, seabed);
    let mut messages = Vec::new();
    let ticks = (cfg.duration_s / cfg.tick_s).round() as u64;
    for i in 0..=ticks {
        let t = i as f64 * cfg.tick_s;
        let s = flyer.advance(t, if i == 0 { 0.0 } else { cfg.tick_s }, seabed);
        suite.advance(VehicleTruth {
            time: t,
            eta: s.eta,
            nu: s.nu,
        });
        messages.extend(suite.drain(t - DRAIN_LAG_S));
    }
    messages.extend(
        suite
            .drain_all()
            .into_iter()
            .filter(|m| m.time() <= cfg.duration_s),
    );
    (messages, suite)
}

/// Takes the DVL's bottom lock away over `[start_s, end_s)`: the fault of a vehicle that climbs out of
/// the DVL's range or flies over a soft bottom that does not return the beams.
pub fn lose_bottom_lock(messages: &mut [Message], start_s: f64, end_s: f64) {
    for m in messages {
        if let Message::Dvl(v) = m
            && v.time >= start_s
            && v.time < end_s
        {
            v.bottom_lock = false;
        }
    }
}

/// A preset's scenario for [`fly_sensors`]: `seed` and `duration_s` set, the camera and the truth
/// orthophoto off (nothing of them is flown).
pub fn sensor_scenario(
    preset: &str,
    seed: u64,
    duration_s: f64,
) -> Result<ScenarioConfig, crate::ConfigError> {
    let mut cfg = ScenarioConfig::preset(preset)?;
    cfg.seed = seed;
    cfg.duration_s = duration_s;
    cfg.camera.enabled = false;
    cfg.truth.orthophoto = false;
    Ok(cfg)
}
