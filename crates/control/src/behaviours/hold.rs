//! The holding behaviours: terrain following, depth, heading, and the rise to the surface.

use super::law::{K_ALT, K_YAW, K_Z, MAX_VERTICAL_ACCEL, MAX_YAW_RATE, clampf, req, yaw_rate_for};
use super::params::Reader;
use super::{Behaviour, Context, Output, ParamError, Params, Status};

/// AchieveAltitudeDist: terrain following. The target depth is the bottom the vehicle is about to be over
/// minus the altitude: perception's terrain look-ahead (the DVL beams' bottom plane, evaluated where the
/// vehicle will be a second from now) when a recent ping had all three beams on the bottom, otherwise
/// the *filtered* echosounder bottom (median gate + α-β filter on the bottom depth, so the vehicle's own
/// heave is not taken for relief and a fish or a spike is dropped). The heave request is half the
/// bottom's rate under the vehicle (feed-forward: the beams' slope times the velocity, or the α-β rate)
/// plus a proportional correction, rate-limited in value (`max_vertical_speed_mps`) and in change
/// (0.5 m/s²), so a rock seen by one ping does not throw the vehicle up and down as the paper's did. The
/// look-ahead is what lets the thrust-limited descent (≈ 0.4 m/s) start before a ledge drop; climbing, the
/// BottomInspection also slows down (see there).
#[derive(Debug, Clone)]
pub struct AchieveAltitudeDist {
    /// Altitude, m.
    pub altitude_m: f64,
    /// Vertical rate limit, m/s.
    pub max_vertical_speed_mps: f64,
    /// Bottom unseen this long is a failure, s.
    pub lost_s: f64,
    last: Option<f64>,
    lost_since: Option<f64>,
}

impl AchieveAltitudeDist {
    /// From MCL parameters (`altitude_m max_vertical_speed_mps`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut a = Self {
            altitude_m: 1.0,
            max_vertical_speed_mps: 0.3,
            lost_s: 10.0,
            last: None,
            lost_since: None,
        };
        Reader {
            behaviour: "AchieveAltitudeDist",
            params: p,
        }
        .required("altitude_m", &mut a.altitude_m)?;
        a.reconfigure(p)?;
        Ok(a)
    }
}

impl Behaviour for AchieveAltitudeDist {
    fn name(&self) -> &'static str {
        "AchieveAltitudeDist"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        let w = ctx.world;
        let Some(b) = w.bottom.filter(|_| w.nav_ok) else {
            let since = *self.lost_since.get_or_insert(w.time);
            if w.time - since > self.lost_s {
                return Output::new(
                    [None; 4],
                    Status::Failed(format!("bottom lost for {:.0} s", self.lost_s)),
                );
            }
            // Hold the depth while the bottom is unseen.
            self.last = Some(0.0);
            return Output::new([None, None, req(0.0), None], Status::Running);
        };
        self.lost_since = None;
        // With the DVL's beams, the bottom the vehicle is about to be over and the slope it is crossing;
        // without, the echosounder's bottom and half its rate as feed-forward (the α-β rate is a spike
        // over a ledge, and the full spike throws the vehicle past the new level).
        let (bottom, feed_forward) = match b.ahead {
            Some(a) => (a.depth_m, 0.5 * a.rate_mps),
            None => (b.depth_m, 0.5 * b.rate_mps),
        };
        let target_z = bottom - self.altitude_m;
        let raw = clampf(
            feed_forward + K_ALT * (target_z - w.pose[2]),
            self.max_vertical_speed_mps,
        );
        let step = MAX_VERTICAL_ACCEL * ctx.dt;
        let prev = self.last.unwrap_or(w.velocity[2]);
        let wz = prev + (raw - prev).clamp(-step, step);
        self.last = Some(wz);
        Output::new([None, None, req(wz), None], Status::Running)
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        let r = Reader {
            behaviour: "AchieveAltitudeDist",
            params: p,
        };
        r.positive("altitude_m", &mut self.altitude_m)?;
        r.positive("max_vertical_speed_mps", &mut self.max_vertical_speed_mps)?;
        Ok(())
    }
}

/// KeepDepth: holds a depth (proportional on depth, limited rate). Runs until aborted.
#[derive(Debug, Clone)]
pub struct KeepDepth {
    /// Depth, m.
    pub depth_m: f64,
    /// Vertical rate limit, m/s.
    pub max_vertical_speed_mps: f64,
}

impl KeepDepth {
    /// From MCL parameters (`depth_m`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut k = Self {
            depth_m: 0.0,
            max_vertical_speed_mps: 0.3,
        };
        Reader {
            behaviour: "KeepDepth",
            params: p,
        }
        .required("depth_m", &mut k.depth_m)?;
        Ok(k)
    }
}

impl Behaviour for KeepDepth {
    fn name(&self) -> &'static str {
        "KeepDepth"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        let w = ctx.world;
        let z = if w.nav_ok {
            Some(w.pose[2])
        } else {
            w.depth_measured_m
        };
        let Some(z) = z else {
            return Output::new([None; 4], Status::Running);
        };
        Output::new(
            [
                None,
                None,
                req(clampf(K_Z * (self.depth_m - z), self.max_vertical_speed_mps)),
                None,
            ],
            Status::Running,
        )
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        Reader {
            behaviour: "KeepDepth",
            params: p,
        }
        .number("depth_m", &mut self.depth_m)
    }
}

/// KeepHeading: holds a heading. Runs until aborted.
#[derive(Debug, Clone)]
pub struct KeepHeading {
    /// Heading, rad.
    pub heading_rad: f64,
}

impl KeepHeading {
    /// From MCL parameters (`heading_deg`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut h = 0.0;
        Reader {
            behaviour: "KeepHeading",
            params: p,
        }
        .required("heading_deg", &mut h)?;
        Ok(Self {
            heading_rad: h.to_radians(),
        })
    }
}

impl Behaviour for KeepHeading {
    fn name(&self) -> &'static str {
        "KeepHeading"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        if !ctx.world.nav_ok {
            return Output::new([None; 4], Status::Running);
        }
        Output::new(
            [
                None,
                None,
                None,
                req(yaw_rate_for(ctx.world, self.heading_rad, K_YAW, MAX_YAW_RATE)),
            ],
            Status::Running,
        )
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        let mut h = self.heading_rad.to_degrees();
        Reader {
            behaviour: "KeepHeading",
            params: p,
        }
        .number("heading_deg", &mut h)?;
        self.heading_rad = h.to_radians();
        Ok(())
    }
}

/// Surface: rises at a fixed rate, holding still in the plane; done at the surface. Works on the raw
/// depth sensor when the navigator is lost, because it is what an abort runs.
#[derive(Debug, Clone)]
pub struct Surface {
    /// Ascent rate, m/s.
    pub speed_mps: f64,
    /// Depth counted as the surface, m.
    pub surface_depth_m: f64,
}

impl Surface {
    /// From MCL parameters (`speed_mps`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut s = Self {
            speed_mps: 0.25,
            surface_depth_m: 0.3,
        };
        s.reconfigure(p)?;
        Ok(s)
    }
}

impl Behaviour for Surface {
    fn name(&self) -> &'static str {
        "Surface"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        let w = ctx.world;
        let z = w.depth_measured_m.or(w.nav_ok.then_some(w.pose[2]));
        let status = if z.is_some_and(|z| z < self.surface_depth_m) {
            Status::Done
        } else {
            Status::Running
        };
        Output::new([req(0.0), req(0.0), req(-self.speed_mps), req(0.0)], status)
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        Reader {
            behaviour: "Surface",
            params: p,
        }
        .positive("speed_mps", &mut self.speed_mps)
    }
}
