//! The payload and the vehicle's safety: the camera switch and the housing alarms.

use super::params::Reader;
use super::{Behaviour, Context, Output, ParamError, Params, Side, Status};
use crate::perception::WorldModel;

/// StartCamera: switches the camera and reports done at once.
#[derive(Debug, Clone)]
pub struct StartCamera {
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// On or off.
    pub enable: bool,
}

impl StartCamera {
    /// From MCL parameters (`rate_hz enable`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut s = Self {
            rate_hz: 2.0,
            enable: true,
        };
        s.reconfigure(p)?;
        Ok(s)
    }
}

impl Behaviour for StartCamera {
    fn name(&self) -> &'static str {
        "StartCamera"
    }
    fn step(&mut self, _: &Context) -> Output {
        Output {
            proposal: [None; 4],
            status: Status::Done,
            side: Some(Side::Camera {
                on: self.enable,
                rate_hz: self.rate_hz,
            }),
        }
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        let r = Reader {
            behaviour: "StartCamera",
            params: p,
        };
        r.positive("rate_hz", &mut self.rate_hz)?;
        r.flag("enable", &mut self.enable)
    }
}

/// Alarms: fails on a leak, over-temperature or over-pressure in any housing.
#[derive(Debug, Clone)]
pub struct Alarms {
    /// Limit, °C.
    pub max_temperature_c: f64,
    /// Limit, Pa.
    pub max_pressure_pa: f64,
}

impl Alarms {
    /// From MCL parameters (`max_temperature_c max_pressure_pa`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut a = Self {
            max_temperature_c: 60.0,
            max_pressure_pa: 1.3e5,
        };
        a.reconfigure(p)?;
        Ok(a)
    }

    /// The first alarm among the housings, as (event name, description).
    pub fn check(&self, world: &WorldModel) -> Option<(&'static str, String)> {
        for h in &world.housings {
            if h.leak {
                return Some(("leak", format!("leak in housing `{}`", h.housing)));
            }
            if h.temperature_c > self.max_temperature_c {
                return Some((
                    "over_temperature",
                    format!("housing `{}` at {:.1} °C", h.housing, h.temperature_c),
                ));
            }
            if h.pressure_pa > self.max_pressure_pa {
                return Some((
                    "over_pressure",
                    format!("housing `{}` at {:.0} Pa", h.housing, h.pressure_pa),
                ));
            }
        }
        None
    }
}

impl Behaviour for Alarms {
    fn name(&self) -> &'static str {
        "Alarms"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        match self.check(ctx.world) {
            Some((_, why)) => Output::new([None; 4], Status::Failed(why)),
            None => Output::new([None; 4], Status::Running),
        }
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        let r = Reader {
            behaviour: "Alarms",
            params: p,
        };
        r.positive("max_temperature_c", &mut self.max_temperature_c)?;
        r.positive("max_pressure_pa", &mut self.max_pressure_pa)
    }
}
