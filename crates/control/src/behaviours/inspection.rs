//! BottomInspection: the survey pattern, flown in a smooth odometry frame.

use super::law::{K_YAW, MAX_YAW_RATE, clampf, req, to_body, yaw_rate_for};
use super::params::Reader;
use super::{Behaviour, Context, Output, ParamError, Params, Status};
use crate::perception::WorldModel;
use mission::Value;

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
