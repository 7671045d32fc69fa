//! The behaviours of §3.4. Each one reads the world model and proposes, for the DOFs it cares about, a
//! velocity setpoint in {V} with an activation level in [0, 1]; the coordinator merges the proposals by
//! priority. Each has typed parameters (the names and units of `mission::Catalogue::ictineu`), can be
//! reconfigured while enabled, and reports its goal reached or a failure.
//!
//! Position loops live here (a behaviour turns a position goal into a velocity request); the velocity
//! loop and the thrusters are below the coordinator, so every behaviour speaks the same language.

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

/// Reads parameters with their behaviour's name for errors.
struct Reader<'a> {
    behaviour: &'static str,
    params: &'a Params,
}

impl Reader<'_> {
    fn get(&self, name: &str) -> Option<&Value> {
        self.params.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }
    fn err(&self, name: &str, message: &str) -> ParamError {
        ParamError {
            behaviour: self.behaviour,
            param: name.into(),
            message: message.into(),
        }
    }
    fn number(&self, name: &str, slot: &mut f64) -> Result<(), ParamError> {
        match self.get(name) {
            None => Ok(()),
            Some(Value::Number(x)) if x.is_finite() => {
                *slot = *x;
                Ok(())
            }
            Some(_) => Err(self.err(name, "expected a finite number")),
        }
    }
    fn positive(&self, name: &str, slot: &mut f64) -> Result<(), ParamError> {
        let mut v = *slot;
        self.number(name, &mut v)?;
        if v.is_nan() || v <= 0.0 {
            return Err(self.err(name, "must be positive"));
        }
        *slot = v;
        Ok(())
    }
    fn required(&self, name: &str, slot: &mut f64) -> Result<(), ParamError> {
        if self.get(name).is_none() {
            return Err(self.err(name, "required"));
        }
        self.number(name, slot)
    }
    fn flag(&self, name: &str, slot: &mut bool) -> Result<(), ParamError> {
        match self.get(name) {
            None => Ok(()),
            Some(Value::Bool(b)) => {
                *slot = *b;
                Ok(())
            }
            Some(_) => Err(self.err(name, "expected true or false")),
        }
    }
}

fn req(value: f64) -> Option<Request> {
    Some(Request {
        value,
        activation: 1.0,
    })
}

fn clampf(x: f64, lim: f64) -> f64 {
    x.clamp(-lim, lim)
}

/// A {W} horizontal velocity rotated into {V} at heading `yaw`.
fn to_body(vn: f64, ve: f64, yaw: f64) -> (f64, f64) {
    let (s, c) = yaw.sin_cos();
    (c * vn + s * ve, -s * vn + c * ve)
}

/// Heading hold as a yaw-rate request: proportional with a rate limit.
fn yaw_rate_for(world: &WorldModel, heading_rad: f64, gain: f64, max_rate: f64) -> f64 {
    clampf(gain * world.heading_error(heading_rad), max_rate)
}

/// Gains shared by the position loops, 1/s.
const K_XY: f64 = 0.6;
const K_Z: f64 = 0.5;
const K_YAW: f64 = 1.0;
const MAX_YAW_RATE: f64 = 0.35;
/// Terrain following: altitude gain (1/s) and vertical acceleration limit (m/s², about what the two
/// vertical thrusters give the 87 kg of vehicle and added mass).
const K_ALT: f64 = 1.0;
const MAX_VERTICAL_ACCEL: f64 = 0.5;

/// GoTo (x, y, z, ψ): straight to a point and heading; fails when it stops making progress.
#[derive(Debug, Clone)]
pub struct GoTo {
    /// Target north, east, depth, m.
    pub target: [f64; 3],
    /// Target heading, rad.
    pub heading_rad: f64,
    /// Goal radius, m.
    pub tolerance_m: f64,
    /// Cruise speed, m/s.
    pub speed_mps: f64,
    /// No 0.1 m of progress in this long is a failure, s.
    pub stall_s: f64,
    best: Option<(f64, f64)>,
}

impl GoTo {
    /// From MCL parameters (`x y z heading_deg tolerance_m speed_mps`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut g = Self {
            target: [0.0; 3],
            heading_rad: 0.0,
            tolerance_m: 0.1,
            speed_mps: 0.3,
            stall_s: 60.0,
            best: None,
        };
        let r = Reader {
            behaviour: "GoTo",
            params: p,
        };
        r.required("x", &mut g.target[0])?;
        r.required("y", &mut g.target[1])?;
        r.required("z", &mut g.target[2])?;
        let mut h = 0.0;
        r.required("heading_deg", &mut h)?;
        g.heading_rad = h.to_radians();
        g.reconfigure(p)?;
        Ok(g)
    }
}

impl Behaviour for GoTo {
    fn name(&self) -> &'static str {
        "GoTo"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        let w = ctx.world;
        if !w.nav_ok {
            return Output::new([None; 4], Status::Running);
        }
        let e = [
            self.target[0] - w.pose[0],
            self.target[1] - w.pose[1],
            self.target[2] - w.pose[2],
        ];
        let dh = e[0].hypot(e[1]);
        let d = dh.hypot(e[2]);
        let herr = w.heading_error(self.heading_rad);
        if d < self.tolerance_m && herr.abs() < 5f64.to_radians() {
            return Output::new([req(0.0), req(0.0), req(0.0), req(0.0)], Status::Done);
        }
        match self.best {
            Some((best, _)) if d < best - 0.1 => self.best = Some((d, w.time)),
            Some((_, since)) if w.time - since > self.stall_s => {
                return Output::new(
                    [None; 4],
                    Status::Failed(format!(
                        "no progress for {:.0} s, {d:.2} m from the goal",
                        self.stall_s
                    )),
                );
            }
            None => self.best = Some((d, w.time)),
            _ => {}
        }
        let sp = (K_XY * dh).min(self.speed_mps);
        let (vn, ve) = if dh > 1e-9 {
            (sp * e[0] / dh, sp * e[1] / dh)
        } else {
            (0.0, 0.0)
        };
        let (u, v) = to_body(vn, ve, w.pose[3]);
        let wz = clampf(K_Z * e[2], self.speed_mps);
        let r = yaw_rate_for(w, self.heading_rad, K_YAW, MAX_YAW_RATE);
        Output::new([req(u), req(v), req(wz), req(r)], Status::Running)
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        let r = Reader {
            behaviour: "GoTo",
            params: p,
        };
        r.number("x", &mut self.target[0])?;
        r.number("y", &mut self.target[1])?;
        r.number("z", &mut self.target[2])?;
        let mut h = self.heading_rad.to_degrees();
        r.number("heading_deg", &mut h)?;
        self.heading_rad = h.to_radians();
        r.positive("tolerance_m", &mut self.tolerance_m)?;
        r.positive("speed_mps", &mut self.speed_mps)?;
        self.best = None;
        Ok(())
    }
}

/// BottomInspection: follows 2D waypoints omnidirectionally (the rhombus moves sideways as well as
/// forwards) at a fixed heading, along the straight segments between them: the along-track velocity is
/// fed forward on the segment's tangent, the cross-track error is corrected by a PI (the integral takes
/// the water current the velocity loop leaves), and the vehicle slows before each corner so it does not
/// overshoot the lane.
///
/// The pattern is flown in a *smooth odometry frame* (REP-105's `odom`, as against `map`): anchored to the
/// navigator's estimate when the behaviour starts, then moved only by the navigator's velocity (DVL +
/// compass). The navigator's position in {W} is pulled by every USBL fix, and through the fix the DGPS
/// wander (σ ≈ 0.5 m, tens of seconds): a vehicle that followed it would draw wavy, unevenly spaced lanes,
/// which is exactly what a mosaic cannot stand. In odometry the lanes come out straight and at their
/// spacing; the whole pattern sits where the navigator believed the start to be (its error at that moment,
/// which the offline smoother later measures and the mosaic's georeference absorbs). Dead-reckoning drift
/// over a 6 × 3 m pattern is centimetres (DVL σ 0.2 cm/s, FOG compass 1°/h). `absolute = true` follows the
/// navigator's {W} estimate instead (long transects, where drift would outgrow the USBL's error).
#[derive(Debug, Clone)]
pub struct BottomInspection {
    /// Waypoints (north, east), m.
    pub waypoints: Vec<[f64; 2]>,
    /// Heading held, rad.
    pub heading_rad: f64,
    /// Speed along the segments, m/s.
    pub speed_mps: f64,
    /// Waypoint radius, m.
    pub tolerance_m: f64,
    /// Cross-track proportional gain, 1/s.
    pub cross_gain: f64,
    /// Cross-track integral gain, 1/s².
    pub cross_integral_gain: f64,
    /// Follow the navigator's {W} estimate instead of the odometry frame.
    pub absolute: bool,
    /// Below this altitude the vehicle slows down (to a crawl at half of it), m.
    pub slow_altitude_m: f64,
    /// Bottom rise rate the terrain following can match; a faster rise slows the vehicle, m/s.
    pub climb_mps: f64,
    start: Option<[f64; 2]>,
    index: usize,
    segment_since: f64,
    odometry: Option<Odometry>,
    anchor: Option<[f64; 2]>,
    cross_integral: f64,
}

/// The last pattern position.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Odometry {
    position: [f64; 2],
}

impl BottomInspection {
    /// From MCL parameters (`waypoints heading_deg speed_mps tolerance_m`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut b = Self {
            waypoints: vec![],
            heading_rad: 0.0,
            speed_mps: 0.15,
            tolerance_m: 0.08,
            cross_gain: 1.0,
            cross_integral_gain: 0.1,
            absolute: false,
            slow_altitude_m: 0.4,
            climb_mps: 0.1,
            start: None,
            index: 0,
            segment_since: 0.0,
            odometry: None,
            anchor: None,
            cross_integral: 0.0,
        };
        b.reconfigure(p)?;
        if b.waypoints.is_empty() {
            return Err(ParamError {
                behaviour: "BottomInspection",
                param: "waypoints".into(),
                message: "required".into(),
            });
        }
        Ok(b)
    }

    /// The segment being followed (from, to) and its index, `None` when finished.
    pub fn segment(&self) -> Option<([f64; 2], [f64; 2], usize)> {
        let to = *self.waypoints.get(self.index)?;
        let from = if self.index == 0 {
            self.start?
        } else {
            self.waypoints[self.index - 1]
        };
        Some((from, to, self.index))
    }

    /// The position the pattern is flown in (north, east, m): the odometry frame's, or the navigator's
    /// when `absolute`. `None` before the first step.
    pub fn pattern_position(&self) -> Option<[f64; 2]> {
        self.odometry.map(|o| o.position)
    }

    /// How much of the lane speed the terrain allows, in [0.1, 1]: a down-looking echosounder sees a rock
    /// only when the vehicle is over it, so the vehicle slows while the bottom rises faster than it can
    /// climb (`climb_mps`) and while it is closer to the bottom than `slow_altitude_m`, and the terrain
    /// following catches up instead of the vehicle running into the ledge.
    fn terrain_factor(&self, w: &WorldModel) -> f64 {
        let Some(b) = w.bottom else { return 1.0 };
        let rising = (-b.rate_mps).max(0.0);
        let by_rate = (self.climb_mps / rising.max(1e-9)).min(1.0);
        let lo = self.slow_altitude_m;
        let by_clearance = ((b.altitude_m - 0.5 * lo) / (0.5 * lo)).clamp(0.0, 1.0);
        by_rate.min(by_clearance).max(0.1)
    }

    /// The pattern position this cycle: the odometry plus the anchor taken when the pattern started (or
    /// when the odometry came back after a gap, keeping the pattern position continuous); the navigator's
    /// estimate while there is no odometry or when `absolute`.
    fn track(&mut self, w: &WorldModel) -> [f64; 2] {
        let nav = [w.pose[0], w.pose[1]];
        let p = match (w.odometry_m, self.absolute) {
            (Some(o), false) => {
                let last = self.odometry.map_or(nav, |l| l.position);
                let anchor = *self.anchor.get_or_insert([last[0] - o[0], last[1] - o[1]]);
                [o[0] + anchor[0], o[1] + anchor[1]]
            }
            _ => {
                self.anchor = None;
                self.odometry
                    .map_or(nav, |l| if self.absolute { nav } else { l.position })
            }
        };
        self.odometry = Some(Odometry { position: p });
        p
    }
}

impl Behaviour for BottomInspection {
    fn name(&self) -> &'static str {
        "BottomInspection"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        let w = ctx.world;
        if !w.nav_ok {
            return Output::new([None; 4], Status::Running);
        }
        let p = self.track(w);
        if self.start.is_none() {
            self.start = Some(p);
            self.segment_since = w.time;
        }
        let r = yaw_rate_for(w, self.heading_rad, K_YAW, MAX_YAW_RATE);
        loop {
            let Some((a, b, _)) = self.segment() else {
                return Output::new([req(0.0), req(0.0), None, req(r)], Status::Done);
            };
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = dx.hypot(dy);
            let to_end = (b[0] - p[0]).hypot(b[1] - p[1]);
            let along = if len > 1e-9 {
                ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len
            } else {
                len
            };
            if to_end < self.tolerance_m || along >= len {
                self.index += 1;
                self.segment_since = w.time;
                self.cross_integral = 0.0;
                continue;
            }
            let budget = 3.0 * len / self.speed_mps + 60.0;
            if w.time - self.segment_since > budget {
                return Output::new(
                    [None; 4],
                    Status::Failed(format!(
                        "waypoint {} not reached in {budget:.0} s",
                        self.index + 1
                    )),
                );
            }
            let (tn, te) = if len > 1e-9 {
                (dx / len, dy / len)
            } else {
                (0.0, 0.0)
            };
            // Signed cross-track error, positive to the right of the segment.
            let cross = -(p[0] - a[0]) * te + (p[1] - a[1]) * tn;
            let remaining = len - along;
            // Decelerate to the corner at a comfortable 0.05 m/s² (v² = 2 a d), never below a crawl.
            let v_along =
                self.speed_mps.min((2.0 * 0.05 * remaining).sqrt()).max(0.03) * self.terrain_factor(w);
            // The integral is what holds the lane against the current: kept bounded, and kept only
            // while near the lane so the approach to a new lane does not wind it.
            if cross.abs() < 0.2 {
                self.cross_integral = clampf(self.cross_integral + cross * ctx.dt, 0.5);
            }
            let v_cross = clampf(
                -self.cross_gain * cross - self.cross_integral_gain * self.cross_integral,
                self.speed_mps,
            );
            let (vn, ve) = (v_along * tn - v_cross * te, v_along * te + v_cross * tn);
            let (u, v) = to_body(vn, ve, w.pose[3]);
            return Output::new([req(u), req(v), None, req(r)], Status::Running);
        }
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        let r = Reader {
            behaviour: "BottomInspection",
            params: p,
        };
        if let Some(v) = r.get("waypoints") {
            let pts = match v {
                Value::List(items) => items
                    .iter()
                    .map(|it| match it {
                        Value::List(xy) => match xy.as_slice() {
                            [Value::Number(x), Value::Number(y)] if x.is_finite() && y.is_finite() => {
                                Some([*x, *y])
                            }
                            _ => None,
                        },
                        _ => None,
                    })
                    .collect::<Option<Vec<_>>>(),
                _ => None,
            };
            match pts {
                Some(pts) if !pts.is_empty() => {
                    self.waypoints = pts;
                    self.index = 0;
                    self.start = None;
                }
                _ => return Err(r.err("waypoints", "expected a non-empty list of [x, y] points")),
            }
        }
        let mut h = self.heading_rad.to_degrees();
        r.number("heading_deg", &mut h)?;
        self.heading_rad = h.to_radians();
        r.positive("speed_mps", &mut self.speed_mps)?;
        r.positive("tolerance_m", &mut self.tolerance_m)?;
        let was = self.absolute;
        r.flag("absolute", &mut self.absolute)?;
        if was != self.absolute {
            self.odometry = None;
            self.anchor = None;
        }
        Ok(())
    }
}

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

/// Teleoperation: the operator's commands, only in ROV mode. DOFs the operator has never touched are
/// left to the other behaviours (semi-autonomous mode: KeepDepth and KeepHeading hold them).
#[derive(Debug, Clone, Default)]
pub struct Teleoperation;

impl Behaviour for Teleoperation {
    fn name(&self) -> &'static str {
        "Teleoperation"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        if !ctx.mode.is_rov() {
            return Output::new(
                [None; 4],
                Status::Failed("teleoperation needs a ROV mode (vehicle is autonomous)".into()),
            );
        }
        let op = ctx.operator;
        let proposal = op.dof.map(|d| {
            d.map(|value| Request {
                value,
                activation: 1.0,
            })
        });
        Output::new(proposal, if op.ended { Status::Done } else { Status::Running })
    }
    fn reconfigure(&mut self, _: &Params) -> Result<(), ParamError> {
        Ok(())
    }
}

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
