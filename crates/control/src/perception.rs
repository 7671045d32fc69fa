//! Perception (§3.4): what the behaviours know of the vehicle and its surroundings, rebuilt every
//! cycle — the navigator's estimate (the `nav` crate's EKF, fed online), an environment detector for the
//! bottom (filtered echosounder: outlier gate + α-β filter on the *bottom depth*, so the vehicle's own
//! heave is not mistaken for relief), a terrain look-ahead from the DVL's slanted beams, an
//! obstacle-ahead flag, the housings and the sensors' ages — and a dead-reckoned *odometry* position
//! (DVL velocity over the ground rotated by the compass, never touched by a USBL fix), the smooth frame a
//! survey pattern is flown in (REP-105's `odom` beside `map`).
//!
//! The look-ahead exists because a down-looking echosounder cannot see a ledge coming, and its cone
//! keeps reporting a ledge's edge for a while after the vehicle has passed it; the DVL's three beams,
//! tilted 25° from the vertical, hit the bottom ahead of and behind the vehicle. Each ping's three
//! footprints define a local bottom plane, kept in the odometry frame (it does not jump with a USBL fix)
//! and evaluated where the vehicle will be a moment later ([`TerrainAhead`]).

use nav::{NavConfig, Navigator};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use types::{HousingStatus, Message, Time, wrap_angle};

/// Parameters of the environment detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvironmentConfig {
    /// α of the α-β filter on the bottom depth (0–1; lower is smoother).
    pub alpha: f64,
    /// β of the α-β filter (rate gain).
    pub beta: f64,
    /// A reading further than this from the median of the last ones is an outlier, m.
    pub outlier_gate_m: f64,
    /// Readings in the median window.
    pub median_window: usize,
    /// No valid reading for this long: the bottom is lost, s.
    pub bottom_timeout_s: f64,
    /// Look-ahead of the obstacle detector, s.
    pub lookahead_s: f64,
    /// An obstacle is a bottom predicted closer than this within the look-ahead, m.
    pub min_clearance_m: f64,
    /// How far ahead in time the terrain look-ahead predicts the bottom from the DVL's beams, s; 0 turns
    /// the look-ahead off (the echosounder alone).
    pub terrain_lookahead_s: f64,
    /// The DVL's beam tilt from the vertical, degrees. Default 25 (SonTek Argonaut-DVL).
    pub dvl_beam_angle_deg: f64,
    /// Azimuth of the DVL's beam 1 from the bow, degrees; beams 2 and 3 follow at 120° steps clockwise
    /// (seen from above). Default 0 (beam 1 forward).
    pub dvl_beam_azimuth_deg: f64,
    /// A beam footprint further than this from the echosounder's filtered bottom depth is an outlier (a
    /// fish, a side lobe) and the ping is not used, m. Above the tallest ledge the vehicle is to
    /// anticipate.
    pub beam_gate_m: f64,
    /// The beams' bottom plane is not used after this long without a ping that gave one, s.
    pub beam_timeout_s: f64,
}

impl Default for EnvironmentConfig {
    fn default() -> Self {
        Self {
            alpha: 0.6,
            beta: 0.15,
            outlier_gate_m: 0.5,
            median_window: 5,
            bottom_timeout_s: 3.0,
            lookahead_s: 2.0,
            min_clearance_m: 0.25,
            terrain_lookahead_s: 1.0,
            dvl_beam_angle_deg: 25.0,
            dvl_beam_azimuth_deg: 0.0,
            beam_gate_m: 1.0,
            beam_timeout_s: 1.5,
        }
    }
}

/// The bottom as the environment detector sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BottomEstimate {
    /// Filtered bottom depth under the vehicle, m.
    pub depth_m: f64,
    /// Its rate of change in time as the vehicle moves, m/s (positive: the bottom gets deeper).
    pub rate_mps: f64,
    /// Filtered altitude: bottom depth − vehicle depth, m.
    pub altitude_m: f64,
    /// Time of the last valid reading, s.
    pub time: Time,
    /// The bottom where the vehicle will be `terrain_lookahead_s` from now, from the DVL's beams; `None`
    /// without a recent ping with all three beams on the bottom (or with the look-ahead off).
    pub ahead: Option<BottomAhead>,
}

/// The bottom ahead of the vehicle, from the DVL's beam footprints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BottomAhead {
    /// Bottom depth at the point the vehicle will be over after the look-ahead time, m.
    pub depth_m: f64,
    /// Rate of change of the bottom depth under the vehicle at its present velocity, from the beams'
    /// bottom slope, m/s (positive: the bottom gets deeper).
    pub rate_mps: f64,
}

/// The bottom plane through one ping's three beam footprints, in the odometry frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct BeamPlane {
    time: Time,
    /// Centroid of the footprints (north, east), m.
    centre: [f64; 2],
    /// Largest footprint distance from the centroid, m: the plane is not extrapolated further.
    radius_m: f64,
    /// Bottom depth at the centroid, m.
    depth_m: f64,
    /// ∂depth/∂north, ∂depth/∂east.
    gradient: [f64; 2],
}

/// A plane steeper than this (about 68°) comes from a bad range, not from the bottom.
const MAX_BEAM_GRADIENT: f64 = 2.5;

/// The terrain look-ahead: the local bottom plane of the latest DVL ping whose three beams all saw the
/// bottom, evaluated ahead of the vehicle. The three footprints of a 25° DVL at 0.6 m altitude are 0.28 m
/// from the vehicle, one ahead and two behind either side, so on any course one of them is the bottom the
/// vehicle is about to be over; the plane between them interpolates a ledge into a slope the vertical
/// rate limit can follow. Roll and pitch are taken as zero (the vehicle is passively stable in both and
/// the interface gives no attitude), which shifts a footprint by altitude × tan(tilt) horizontally.
#[derive(Debug, Clone)]
pub struct TerrainAhead {
    /// Unit beam directions in {V} (x forward, y starboard, z down).
    beams: [[f64; 3]; 3],
    /// A footprint further than this from the echosounder's bottom drops the ping, m.
    gate_m: f64,
    plane: Option<BeamPlane>,
    /// Pings not used because a footprint failed the gate or the plane was implausibly steep.
    pub rejected: u64,
}

impl TerrainAhead {
    /// A look-ahead for a DVL with this beam geometry; `gate_m`: see [`EnvironmentConfig::beam_gate_m`].
    pub fn new(beam_angle_deg: f64, beam_azimuth_deg: f64, gate_m: f64) -> Self {
        let a = beam_angle_deg.to_radians();
        let beams = std::array::from_fn(|i| {
            let az = (beam_azimuth_deg + 120.0 * i as f64).to_radians();
            [a.sin() * az.cos(), a.sin() * az.sin(), a.cos()]
        });
        Self {
            beams,
            gate_m,
            plane: None,
            rejected: 0,
        }
    }

    /// Takes one ping's slant ranges (beam order of the device) at `time`, when the vehicle was at
    /// `at` (north, east in the odometry frame; depth), heading `yaw_rad`. `reference` is the
    /// echosounder's bottom depth: a footprint further than the gate from it drops the ping. A ping
    /// without all three ranges clears the plane: the look-ahead then falls back to the echosounder.
    pub fn ping(
        &mut self,
        time: Time,
        ranges: &[Option<f64>; 3],
        at: [f64; 3],
        yaw_rad: f64,
        reference: Option<f64>,
    ) {
        self.plane = None;
        if !(time.is_finite() && at.iter().all(|v| v.is_finite()) && yaw_rad.is_finite()) {
            return;
        }
        let (gate_m, depth_m) = (self.gate_m, at[2]);
        let (s, c) = yaw_rad.sin_cos();
        let mut pts = [[0.0; 3]; 3];
        for (i, p) in pts.iter_mut().enumerate() {
            let Some(r) = ranges[i].filter(|r| r.is_finite() && *r > 0.0) else {
                return;
            };
            let [bx, by, bz] = self.beams[i].map(|b| b * r);
            *p = [at[0] + c * bx - s * by, at[1] + s * bx + c * by, depth_m + bz];
            if reference.is_some_and(|d| (p[2] - d).abs() > gate_m) {
                self.rejected += 1;
                return;
            }
        }
        let centre = [0, 1, 2].map(|k| (pts[0][k] + pts[1][k] + pts[2][k]) / 3.0);
        let (a, b) = (
            [
                pts[1][0] - pts[0][0],
                pts[1][1] - pts[0][1],
                pts[1][2] - pts[0][2],
            ],
            [
                pts[2][0] - pts[0][0],
                pts[2][1] - pts[0][1],
                pts[2][2] - pts[0][2],
            ],
        );
        let det = a[0] * b[1] - a[1] * b[0];
        if det.abs() < 1e-6 {
            return;
        }
        let gradient = [
            (a[2] * b[1] - b[2] * a[1]) / det,
            (a[0] * b[2] - b[0] * a[2]) / det,
        ];
        if gradient[0].hypot(gradient[1]) > MAX_BEAM_GRADIENT {
            self.rejected += 1;
            return;
        }
        let radius_m = pts
            .iter()
            .map(|p| (p[0] - centre[0]).hypot(p[1] - centre[1]))
            .fold(0.0, f64::max);
        self.plane = Some(BeamPlane {
            time,
            centre: [centre[0], centre[1]],
            radius_m,
            depth_m: centre[2],
            gradient,
        });
    }

    /// The bottom at `point` (odometry frame) and its rate under a vehicle moving at `velocity_ne`
    /// (m/s, north-east), from a plane no older than `timeout_s` at `now`; beyond the footprints the plane
    /// is held at its edge, not extrapolated.
    pub fn at(
        &self,
        now: Time,
        point: [f64; 2],
        velocity_ne: [f64; 2],
        timeout_s: f64,
    ) -> Option<BottomAhead> {
        let p = self.plane.filter(|p| now - p.time <= timeout_s)?;
        let mut d = [point[0] - p.centre[0], point[1] - p.centre[1]];
        let l = d[0].hypot(d[1]);
        if l > p.radius_m {
            d = d.map(|v| v * p.radius_m / l);
        }
        let depth_m = p.depth_m + p.gradient[0] * d[0] + p.gradient[1] * d[1];
        let rate_mps = p.gradient[0] * velocity_ne[0] + p.gradient[1] * velocity_ne[1];
        (depth_m.is_finite() && rate_mps.is_finite()).then_some(BottomAhead { depth_m, rate_mps })
    }
}

/// The filtered echosounder and the obstacle detector.
#[derive(Debug, Clone)]
pub struct EnvironmentDetector {
    cfg: EnvironmentConfig,
    recent: VecDeque<f64>,
    state: Option<(f64, f64, Time)>,
    /// Readings rejected as outliers.
    pub outliers: u64,
}

impl EnvironmentDetector {
    /// A detector with no reading yet.
    pub fn new(cfg: EnvironmentConfig) -> Self {
        Self {
            cfg,
            recent: VecDeque::new(),
            state: None,
            outliers: 0,
        }
    }

    /// Feeds one echosounder range taken at `time` when the vehicle was at depth `vehicle_depth_m`.
    pub fn feed(&mut self, time: Time, altitude_m: f64, vehicle_depth_m: f64) {
        if !(altitude_m.is_finite() && vehicle_depth_m.is_finite()) {
            return;
        }
        let b = vehicle_depth_m + altitude_m;
        let mut sorted: Vec<f64> = self.recent.iter().copied().collect();
        self.recent.push_back(b);
        while self.recent.len() > self.cfg.median_window.max(1) {
            self.recent.pop_front();
        }
        if sorted.len() >= 3 {
            sorted.sort_by(f64::total_cmp);
            let med = sorted[sorted.len() / 2];
            if (b - med).abs() > self.cfg.outlier_gate_m {
                self.outliers += 1;
                return;
            }
        }
        self.state = Some(match self.state {
            None => (b, 0.0, time),
            Some((d, r, t0)) => {
                let dt = (time - t0).max(1e-3);
                let pred = d + r * dt;
                let e = b - pred;
                (pred + self.cfg.alpha * e, r + self.cfg.beta * e / dt, time)
            }
        });
    }

    /// The bottom at `now` for a vehicle at `vehicle_depth_m`, or `None` when lost.
    pub fn bottom(&self, now: Time, vehicle_depth_m: f64) -> Option<BottomEstimate> {
        let (d, r, t) = self.state?;
        if now - t > self.cfg.bottom_timeout_s {
            return None;
        }
        // The rate comes from a noisy difference: bound it so one bad pair cannot throw the vehicle.
        let r = r.clamp(-1.0, 1.0);
        let depth = d + r * (now - t).max(0.0);
        Some(BottomEstimate {
            depth_m: depth,
            rate_mps: r,
            altitude_m: depth - vehicle_depth_m,
            time: t,
            ahead: None,
        })
    }

    /// Whether the bottom, extrapolated along its trend, comes within the clearance in the look-ahead.
    pub fn obstacle_ahead(&self, now: Time, vehicle_depth_m: f64, vertical_speed_mps: f64) -> bool {
        self.bottom(now, vehicle_depth_m).is_some_and(|b| {
            let h = self.cfg.lookahead_s;
            let ahead =
                b.depth_m + b.rate_mps.min(0.0) * h - (vehicle_depth_m + vertical_speed_mps.max(0.0) * h);
            ahead < self.cfg.min_clearance_m
        })
    }
}

/// Dead reckoning from the DVL and the compass alone: continuous (no fix ever moves it) and precise over
/// minutes, drifting slowly over hours. Its origin is where the first DVL reading found the vehicle; only
/// differences of it mean anything.
#[derive(Debug, Clone, Default)]
pub struct Odometry {
    heading: Option<f64>,
    /// (time, position north-east, velocity north-east) at the last fused DVL reading.
    last: Option<(Time, [f64; 2], [f64; 2])>,
    /// DVL readings refused as far off the navigator's velocity.
    pub rejected: u64,
}

/// A DVL reading further than this from the navigator's velocity is an outlier for the odometry, m/s.
const ODOMETRY_GATE_MPS: f64 = 0.3;

/// Readings further apart than this are not bridged: the odometry holds its velocity no longer, s.
const ODOMETRY_MAX_GAP_S: f64 = 5.0;

impl Odometry {
    /// Takes a compass heading.
    pub fn heading(&mut self, yaw_rad: f64) {
        if yaw_rad.is_finite() {
            self.heading = Some(yaw_rad);
        }
    }

    /// Takes a DVL reading at `time`; `reference` is the navigator's body velocity (u, v), when it has
    /// one, to gate outliers against. Readings without bottom lock or heading are ignored.
    pub fn dvl(&mut self, time: Time, u: f64, v: f64, lock: bool, reference: Option<[f64; 2]>) {
        let Some(yaw) = self.heading else { return };
        if !(lock && u.is_finite() && v.is_finite() && time.is_finite()) {
            return;
        }
        if reference.is_some_and(|r| (r[0] - u).hypot(r[1] - v) > ODOMETRY_GATE_MPS) {
            self.rejected += 1;
            return;
        }
        let (s, c) = yaw.sin_cos();
        let vel = [c * u - s * v, s * u + c * v];
        self.last = Some(match self.last {
            Some((t0, p, v0)) if time > t0 => {
                // Trapezoid between readings; a long gap is bridged at the held velocity only so far.
                let dt = (time - t0).min(ODOMETRY_MAX_GAP_S);
                let p = [
                    p[0] + 0.5 * (v0[0] + vel[0]) * dt,
                    p[1] + 0.5 * (v0[1] + vel[1]) * dt,
                ];
                (time, p, vel)
            }
            Some(last) => last,
            None => (time, [0.0; 2], vel),
        });
    }

    /// The position at `now` (north, east, m, in the odometry's own origin), extrapolated at the last
    /// velocity; `None` before the first reading or after a gap longer than the DVL may be silent.
    pub fn position(&self, now: Time) -> Option<[f64; 2]> {
        let (t, p, v) = self.last?;
        let dt = now - t;
        (dt <= ODOMETRY_MAX_GAP_S).then(|| {
            let dt = dt.max(0.0);
            [p[0] + v[0] * dt, p[1] + v[1] * dt]
        })
    }
}

/// What the behaviours and the supervisor see in one cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldModel {
    /// Cycle time, s.
    pub time: Time,
    /// The navigator is initialised and gives an estimate.
    pub nav_ok: bool,
    /// x, y, z in {W} (m) and yaw (rad).
    pub pose: [f64; 4],
    /// u, v, w (m/s) and r (rad/s) in {V}.
    pub velocity: [f64; 4],
    /// Horizontal position standard deviation, m.
    pub position_std_m: f64,
    /// No absolute fix for longer than the navigator's timeout.
    pub fix_stale: bool,
    /// No DVL velocity for longer than its timeout.
    pub dvl_stale: bool,
    /// The latest pressure depth, m (the supervisor checks depth limits on the raw sensor).
    pub depth_measured_m: Option<f64>,
    /// Dead-reckoned position (north, east, m) in the odometry's own origin: see [`Odometry`].
    pub odometry_m: Option<[f64; 2]>,
    /// The bottom, when seen.
    pub bottom: Option<BottomEstimate>,
    /// The bottom, extrapolated along its trend, is about to come too close.
    pub obstacle_ahead: bool,
    /// The latest status of every housing.
    pub housings: Vec<HousingStatus>,
    /// Arrival time of the last message per vehicle sensor channel (`dvl`, `depth`, `heading`,
    /// `altitude`, `housing`, `vehicle_fix`).
    pub last_seen: Vec<(&'static str, Time)>,
}

impl WorldModel {
    /// Age at this cycle of the last message of `channel`, s (∞ if never seen).
    pub fn age(&self, channel: &str) -> f64 {
        self.last_seen
            .iter()
            .find(|(c, _)| *c == channel)
            .map_or(f64::INFINITY, |(_, t)| self.time - t)
    }

    /// Heading error `target − yaw` wrapped to (−π, π].
    pub fn heading_error(&self, target_rad: f64) -> f64 {
        wrap_angle(target_rad - self.pose[3])
    }
}

const WATCHED: [&str; 6] = ["dvl", "depth", "heading", "altitude", "housing", "vehicle_fix"];

/// The perception module: the navigator, the environment detector and the bookkeeping.
#[derive(Debug, Clone)]
pub struct Perception {
    nav: Navigator,
    env: EnvironmentDetector,
    terrain: TerrainAhead,
    env_cfg: EnvironmentConfig,
    odometry: Odometry,
    housings: Vec<HousingStatus>,
    last_seen: [Option<Time>; 6],
    depth_measured: Option<f64>,
    /// Messages the navigator refused (counted, not fatal: the navigator's report says why).
    pub nav_rejections: u64,
}

impl Perception {
    /// Perception with a fresh navigator.
    pub fn new(nav: NavConfig, env: EnvironmentConfig) -> Self {
        Self {
            nav: Navigator::new(nav),
            terrain: TerrainAhead::new(env.dvl_beam_angle_deg, env.dvl_beam_azimuth_deg, env.beam_gate_m),
            env: EnvironmentDetector::new(env.clone()),
            env_cfg: env,
            odometry: Odometry::default(),
            housings: Vec::new(),
            last_seen: [None; 6],
            depth_measured: None,
            nav_rejections: 0,
        }
    }

    /// The navigator.
    pub fn navigator(&self) -> &Navigator {
        &self.nav
    }

    /// The dead reckoning.
    pub fn odometry(&self) -> &Odometry {
        &self.odometry
    }

    /// Takes one sensor message as it arrives (`arrival` = the cycle time that read it).
    pub fn feed(&mut self, msg: &Message, arrival: Time) {
        let ch = msg.channel();
        if let Some(i) = WATCHED.iter().position(|c| *c == ch) {
            self.last_seen[i] = Some(arrival);
        }
        if self.nav.feed(msg).is_err() {
            self.nav_rejections += 1;
        }
        match msg {
            Message::Depth(d) if d.depth_m.is_finite() => self.depth_measured = Some(d.depth_m),
            Message::Heading(h) => self.odometry.heading(h.yaw_rad),
            Message::Dvl(d) => {
                let reference = self
                    .nav
                    .estimate_at(d.time)
                    .ok()
                    .map(|e| [e.state.mean[4], e.state.mean[5]]);
                self.odometry.dvl(d.time, d.u, d.v, d.bottom_lock, reference);
                self.ping(d);
            }
            Message::Altitude(a) => {
                let z = self
                    .nav
                    .estimate_at(a.time)
                    .map(|e| e.position()[2])
                    .ok()
                    .or(self.depth_measured);
                if let Some(z) = z {
                    self.env.feed(a.time, a.altitude_m, z);
                }
            }
            Message::Housing(h) => match self.housings.iter_mut().find(|x| x.housing == h.housing) {
                Some(x) => *x = h.clone(),
                None => self.housings.push(h.clone()),
            },
            _ => {}
        }
    }

    /// The terrain look-ahead.
    pub fn terrain(&self) -> &TerrainAhead {
        &self.terrain
    }

    /// Feeds a DVL ping's beam ranges to the look-ahead, placed where the odometry and the navigator put
    /// the vehicle at the ping's time.
    fn ping(&mut self, d: &types::DvlVelocity) {
        let cfg = &self.env_cfg;
        if cfg.terrain_lookahead_s <= 0.0 {
            return;
        }
        let (Some(at), Ok(est)) = (self.odometry.position(d.time), self.nav.estimate_at(d.time)) else {
            return;
        };
        let z = est.position()[2];
        let reference = self.env.bottom(d.time, z).map(|b| b.depth_m);
        let yaw = est.state.mean[3];
        self.terrain
            .ping(d.time, &d.beam_range_m, [at[0], at[1], z], yaw, reference);
    }

    /// The bottom ahead at `now`: the look-ahead plane where the vehicle will be after
    /// `terrain_lookahead_s` at its present velocity.
    fn ahead(&self, now: Time, yaw: f64, velocity: [f64; 4]) -> Option<BottomAhead> {
        let cfg = &self.env_cfg;
        if cfg.terrain_lookahead_s <= 0.0 {
            return None;
        }
        let at = self.odometry.position(now)?;
        let (s, c) = yaw.sin_cos();
        let v = [
            c * velocity[0] - s * velocity[1],
            s * velocity[0] + c * velocity[1],
        ];
        let h = cfg.terrain_lookahead_s;
        self.terrain
            .at(now, [at[0] + v[0] * h, at[1] + v[1] * h], v, cfg.beam_timeout_s)
    }

    /// The world model at `now`.
    pub fn world(&self, now: Time) -> WorldModel {
        let est = self.nav.estimate_at(now).ok();
        let (nav_ok, pose, velocity, std, fix_stale, dvl_stale) = match &est {
            Some(e) => {
                let m = &e.state.mean;
                let std = (e.std(0).powi(2) + e.std(1).powi(2)).sqrt();
                (
                    true,
                    [m[0], m[1], m[2], wrap_angle(m[3])],
                    [m[4], m[5], m[6], m[7]],
                    std,
                    e.stale.fix,
                    e.stale.dvl,
                )
            }
            None => (false, [0.0; 4], [0.0; 4], f64::INFINITY, true, true),
        };
        let z = if nav_ok {
            pose[2]
        } else {
            self.depth_measured.unwrap_or(0.0)
        };
        let last_seen = WATCHED
            .iter()
            .zip(self.last_seen)
            .filter_map(|(c, t)| t.map(|t| (*c, t)))
            .collect();
        WorldModel {
            time: now,
            nav_ok,
            pose,
            velocity,
            position_std_m: std,
            fix_stale,
            dvl_stale,
            depth_measured_m: self.depth_measured,
            odometry_m: self.odometry.position(now),
            bottom: self.env.bottom(now, z).map(|b| BottomEstimate {
                ahead: if nav_ok {
                    self.ahead(now, pose[3], velocity)
                } else {
                    None
                },
                ..b
            }),
            obstacle_ahead: self.env.obstacle_ahead(now, z, velocity[2]),
            housings: self.housings.clone(),
            last_seen,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_follows_a_slope_and_rejects_a_spike() {
        let mut d = EnvironmentDetector::new(EnvironmentConfig::default());
        // Vehicle at 24 m over a bottom deepening at 0.05 m/s; one reading hits a fish.
        for k in 0..50 {
            let t = k as f64 * 0.2;
            let alt = if k == 30 { 0.2 } else { 1.0 + 0.05 * t };
            d.feed(t, alt, 24.0);
        }
        let b = d.bottom(9.8, 24.0).unwrap();
        assert!((b.depth_m - (25.0 + 0.05 * 9.8)).abs() < 0.02, "{b:?}");
        assert!((b.rate_mps - 0.05).abs() < 0.02, "{b:?}");
        assert_eq!(d.outliers, 1);
        assert!(
            d.bottom(20.0, 24.0).is_none(),
            "bottom must be lost after the timeout"
        );
    }

    #[test]
    fn odometry_dead_reckons_and_drops_an_outlier() {
        let mut o = Odometry::default();
        assert!(o.position(0.0).is_none());
        // Heading east (90°), 0.2 m/s forward and 0.1 m/s to starboard (south) for 10 s at 2 Hz.
        o.heading(std::f64::consts::FRAC_PI_2);
        for k in 0..=20 {
            let t = k as f64 * 0.5;
            let (u, v) = if k == 7 { (1.5, 0.0) } else { (0.2, 0.1) };
            o.dvl(t, u, v, true, Some([0.2, 0.1]));
        }
        let p = o.position(10.0).unwrap();
        assert!((p[0] - -1.0).abs() < 1e-9 && (p[1] - 2.0).abs() < 1e-9, "{p:?}");
        assert_eq!(o.rejected, 1);
        // Extrapolated a little, then given up after a long silence.
        assert!((o.position(11.0).unwrap()[1] - 2.2).abs() < 1e-9);
        assert!(o.position(20.0).is_none());
    }

    /// Slant ranges of a 25° DVL at (north, east, depth) with heading `yaw` over a bottom `z(north,
    /// east)`, by marching each beam (1 mm steps).
    fn ranges(p: [f64; 3], yaw: f64, z: impl Fn(f64, f64) -> f64) -> [Option<f64>; 3] {
        let t = TerrainAhead::new(25.0, 0.0, 1.0);
        let (s, c) = yaw.sin_cos();
        t.beams.map(|b| {
            let d = [c * b[0] - s * b[1], s * b[0] + c * b[1], b[2]];
            (1..5000)
                .map(|k| k as f64 * 1e-3)
                .find(|r| p[2] + r * d[2] >= z(p[0] + r * d[0], p[1] + r * d[1]))
        })
    }

    #[test]
    fn the_beams_see_a_ledge_drop_before_the_vehicle_is_over_it_on_any_heading() {
        let cos = 25f64.to_radians().cos();
        // A drop of 0.5 m, 0.1 m ahead of a vehicle 0.6 m above the upper level, heading north, then east.
        for (yaw, ahead) in [(0.0, [1.0, 0.0]), (std::f64::consts::FRAC_PI_2, [0.0, 1.0])] {
            let ledge = |n: f64, e: f64| {
                if n * ahead[0] + e * ahead[1] < 0.1 {
                    25.0
                } else {
                    25.5
                }
            };
            let r = ranges([0.0, 0.0, 24.4], yaw, ledge);
            assert!(
                (r[0].unwrap() - 1.1 / cos).abs() < 2e-3,
                "beam 1 sees the lower level: {r:?}"
            );
            let mut t = TerrainAhead::new(25.0, 0.0, 1.0);
            t.ping(1.0, &r, [0.0, 0.0, 24.4], yaw, Some(25.0));
            // 0.15 m/s towards the ledge, asked for 1 s ahead.
            let v = [0.15 * ahead[0], 0.15 * ahead[1]];
            let a = t.at(1.2, [0.18 * ahead[0], 0.18 * ahead[1]], v, 1.5).unwrap();
            // The plane runs from the rear footprints (−0.14 m, upper level) to beam 1's (0.51 m, lower):
            // 0.18 m ahead it is 0.25 m down, while the echosounder still reads the upper level.
            assert!(a.depth_m > 25.2, "the drop ahead is seen: {a:?}");
            assert!(a.rate_mps > 0.1, "the bottom deepens along the course: {a:?}");
            // Behind the vehicle the plane stays near the upper level.
            let back = t.at(1.2, [-0.14 * ahead[0], -0.14 * ahead[1]], v, 1.5).unwrap();
            assert!((back.depth_m - 25.0).abs() < 0.05, "{back:?}");
        }
    }

    #[test]
    fn a_flat_bottom_is_level_ahead_and_a_lost_beam_an_outlier_or_an_old_ping_give_nothing() {
        let flat = |_: f64, _: f64| 25.0;
        let r = ranges([2.0, -1.0, 24.4], 0.7, flat);
        let mut t = TerrainAhead::new(25.0, 0.0, 1.0);
        t.ping(3.0, &r, [2.0, -1.0, 24.4], 0.7, Some(25.0));
        let a = t.at(3.1, [2.1, -0.9], [0.1, 0.1], 1.5).unwrap();
        assert!(
            (a.depth_m - 25.0).abs() < 2e-3 && a.rate_mps.abs() < 1e-2,
            "{a:?}"
        );
        // Far outside the footprints the plane is held at its edge, not extrapolated.
        assert!((t.at(3.1, [50.0, 0.0], [0.1, 0.0], 1.5).unwrap().depth_m - 25.0).abs() < 5e-3);
        assert!(t.at(4.6, [2.1, -0.9], [0.1, 0.1], 1.5).is_none(), "too old");
        let mut lost = r;
        lost[1] = None;
        t.ping(3.5, &lost, [2.0, -1.0, 24.4], 0.7, Some(25.0));
        assert!(
            t.at(3.6, [2.1, -0.9], [0.1, 0.1], 1.5).is_none(),
            "a lost beam is a fallback"
        );
        let mut fish = r;
        fish[2] = Some(0.1);
        t.ping(4.0, &r, [2.0, -1.0, 24.4], 0.7, Some(25.0));
        t.ping(4.5, &fish, [2.0, -1.0, 24.4], 0.7, Some(25.0));
        assert!(
            t.at(4.6, [2.1, -0.9], [0.1, 0.1], 1.5).is_none(),
            "an outlier drops the ping"
        );
        assert_eq!(t.rejected, 1);
        t.ping(
            5.0,
            &[Some(f64::NAN), Some(0.7), Some(0.7)],
            [2.0, -1.0, 24.4],
            0.7,
            None,
        );
        assert!(t.at(5.1, [2.1, -0.9], [0.1, 0.1], 1.5).is_none());
    }

    #[test]
    fn a_rising_bottom_is_an_obstacle_ahead() {
        let mut d = EnvironmentDetector::new(EnvironmentConfig::default());
        for k in 0..30 {
            let t = k as f64 * 0.2;
            d.feed(t, 1.0 - 0.15 * t, 24.0);
        }
        assert!(d.obstacle_ahead(5.8, 24.0, 0.0));
        let mut flat = EnvironmentDetector::new(EnvironmentConfig::default());
        for k in 0..30 {
            flat.feed(k as f64 * 0.2, 1.0, 24.0);
        }
        assert!(!flat.obstacle_ahead(5.8, 24.0, 0.0));
    }
}
