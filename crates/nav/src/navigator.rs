//! The online navigator: messages in, estimates out, with the robustness a real dive needs.
//!
//! The filter keeps a short history of its steps (each with the posterior it produced). A message older
//! than the newest step — above all the USBL fix, which belongs to its ping time but comes back seconds
//! later — is inserted at its own time and the steps after it are re-propagated, so it is fused where it
//! belongs. Steps leave the history after `history_s`; only then are their outcomes counted and, offline,
//! recorded for the smoother, so a re-propagated step is never counted twice.

use crate::config::{LateFixPolicy, NavConfig};
use crate::ekf::{Block, UpdateOutcome};
use crate::model::{
    BX, FILTER_DIM, FilterMatrix, FilterVector, NavModel, STATE_DIM, X, Y, YAW, Z, propagate_fast,
};
use crate::smoother::{Observation, TrackStep};
use nalgebra::{Matrix1, Vector1, Vector3};
use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use std::collections::VecDeque;
use types::{Gaussian, Message, Time, cov3_to_matrix, wrap_angle};

/// The sensors the navigator fuses (eq. 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Sensor {
    /// DVL velocity (u, v, w).
    Dvl,
    /// Pressure depth (z).
    Depth,
    /// Compass heading (ψ).
    Heading,
    /// Absolute fix from the surface unit (x, y, z).
    Fix,
}

impl Sensor {
    /// All sensors, in report order.
    pub const ALL: [Sensor; 4] = [Sensor::Dvl, Sensor::Depth, Sensor::Heading, Sensor::Fix];

    /// The log channel of the sensor's messages.
    pub fn channel(self) -> &'static str {
        match self {
            Sensor::Dvl => "dvl",
            Sensor::Depth => "depth",
            Sensor::Heading => "heading",
            Sensor::Fix => "vehicle_fix",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Why a message was not fused. Every variant names the channel and the time.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize)]
pub enum Rejection {
    /// A field is NaN or infinite.
    #[error("channel `{channel}` at t = {time} s: field `{field}` is not a finite number")]
    NonFinite {
        /// Channel.
        channel: &'static str,
        /// Message time, s (may itself be the non-finite field).
        time: Time,
        /// Offending field.
        field: &'static str,
    },
    /// The message is older than the previous one of the same channel.
    #[error("channel `{channel}`: time went backwards, t = {time} s after t = {previous} s")]
    TimeWentBackwards {
        /// Channel.
        channel: &'static str,
        /// Message time, s.
        time: Time,
        /// Time of the previous message of the channel, s.
        previous: Time,
    },
    /// The message is older than the history the filter keeps, so it can no longer be fused in place.
    #[error("channel `{channel}` at t = {time} s: older than the kept history (which starts at {oldest} s)")]
    TooLate {
        /// Channel.
        channel: &'static str,
        /// Message time, s.
        time: Time,
        /// Oldest time the filter can still go back to, s.
        oldest: Time,
    },
    /// The message jumps implausibly far ahead of the newest one.
    #[error("channel `{channel}` at t = {time} s: jumps ahead of the newest message (t = {newest} s)")]
    TimeJump {
        /// Channel.
        channel: &'static str,
        /// Message time, s.
        time: Time,
        /// Newest time seen, s.
        newest: Time,
    },
    /// The covariance or variance is not positive definite.
    #[error("channel `{channel}` at t = {time} s: covariance is not positive definite")]
    InvalidCovariance {
        /// Channel.
        channel: &'static str,
        /// Message time, s.
        time: Time,
    },
    /// A DVL message without bottom lock.
    #[error("channel `dvl` at t = {time} s: no bottom lock")]
    NoBottomLock {
        /// Message time, s.
        time: Time,
    },
    /// The filter is not initialised yet (no fix + heading so far), or the message is older than the
    /// initialisation.
    #[error("channel `{channel}` at t = {time} s: the filter is not initialised at that time")]
    NotInitialised {
        /// Channel.
        channel: &'static str,
        /// Message (or query) time, s.
        time: Time,
    },
    /// The innovation fails the χ² gate.
    #[error("channel `{channel}` at t = {time} s: outlier, NIS {nis:.1} > gate {threshold:.1}")]
    Gated {
        /// Channel.
        channel: &'static str,
        /// Message time, s.
        time: Time,
        /// Normalised innovation squared.
        nis: f64,
        /// The χ² threshold.
        threshold: f64,
    },
    /// The innovation covariance is numerically singular.
    #[error("channel `{channel}` at t = {time} s: innovation covariance is singular")]
    Singular {
        /// Channel.
        channel: &'static str,
        /// Message time, s.
        time: Time,
    },
}

/// What `feed` did with an accepted message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fed {
    /// Fused (possibly in the past, re-propagating the later steps).
    Fused,
    /// Kept until the filter can initialise.
    Pending,
    /// A channel the navigator does not use (images, altitude, truth, …).
    Ignored,
}

/// Counters of one sensor.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SensorStats {
    /// Messages received.
    pub received: u64,
    /// Messages fused.
    pub fused: u64,
    /// Of the fused, how many arrived after later messages and were fused at their own time.
    pub fused_late: u64,
    /// Fused although they failed the gate, after too many rejections in a row.
    pub forced: u64,
    /// Rejected by the χ² gate.
    pub gated: u64,
    /// NaN or infinite fields.
    pub non_finite: u64,
    /// Time went backwards on the channel.
    pub time_backwards: u64,
    /// Older than the kept history.
    pub too_late: u64,
    /// Jumped ahead in time.
    pub time_jump: u64,
    /// Covariance not positive definite.
    pub invalid_covariance: u64,
    /// DVL without bottom lock.
    pub no_bottom_lock: u64,
    /// Before the filter was initialised.
    pub before_init: u64,
    /// Innovation covariance singular.
    pub singular: u64,
    /// Used to initialise the filter.
    pub init: u64,
}

impl SensorStats {
    /// Messages not fused for any reason.
    pub fn rejected(&self) -> u64 {
        self.gated
            + self.non_finite
            + self.time_backwards
            + self.too_late
            + self.time_jump
            + self.invalid_covariance
            + self.no_bottom_lock
            + self.before_init
            + self.singular
    }
}

/// A stretch during which a sensor contributed nothing for longer than its timeout.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Gap {
    /// The silent sensor.
    pub sensor: Sensor,
    /// Last fused message before the gap (or the initialisation), s.
    pub start: Time,
    /// First fused message after it (or the end of the data), s.
    pub end: Time,
}

/// Everything the navigator counted.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct NavReport {
    /// Per sensor, in [`Sensor::ALL`] order.
    pub sensors: [SensorStats; 4],
    /// Sensor gaps longer than the timeouts.
    pub gaps: Vec<Gap>,
    /// The first rejections, with their channel and time (at most [`NavReport::MAX_EXAMPLES`]).
    pub examples: Vec<Rejection>,
    /// Messages of channels the navigator does not use.
    pub ignored: u64,
    /// Time the filter was initialised, s.
    pub init_time: Option<Time>,
    /// Newest time processed, s.
    pub end_time: Option<Time>,
}

impl NavReport {
    /// How many rejections are kept as examples.
    pub const MAX_EXAMPLES: usize = 32;

    /// Counters of one sensor.
    pub fn sensor(&self, s: Sensor) -> &SensorStats {
        &self.sensors[s.index()]
    }

    fn note(&mut self, r: Rejection) {
        if self.examples.len() < Self::MAX_EXAMPLES {
            self.examples.push(r);
        }
    }
}

/// Which sensors are past their timeout at an estimate's time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Stale {
    /// No DVL velocity for longer than its timeout (silence or lost bottom lock).
    pub dvl: bool,
    /// No depth.
    pub depth: bool,
    /// No heading.
    pub heading: bool,
    /// No absolute fix.
    pub fix: bool,
}

impl Stale {
    /// True when any sensor timed out.
    pub fn any(&self) -> bool {
        self.dvl || self.depth || self.heading || self.fix
    }
}

/// The navigator's answer: the state of eq. 1 with its covariance at a time.
#[derive(Debug, Clone, PartialEq)]
pub struct NavEstimate {
    /// Time of the estimate, s.
    pub time: Time,
    /// Mean and covariance of `[x y z ψ u v w r]`.
    pub state: Gaussian<STATE_DIM>,
    /// Sensors past their timeout.
    pub stale: Stale,
}

impl NavEstimate {
    /// Position (x, y, z) in {W}, m.
    pub fn position(&self) -> Vector3<f64> {
        self.state.mean.fixed_rows::<3>(0).into_owned()
    }

    /// Yaw, rad, clockwise from north.
    pub fn yaw_rad(&self) -> f64 {
        self.state.mean[YAW]
    }

    /// Standard deviation of state component `i` (see the index constants in [`crate::model`]).
    pub fn std(&self, i: usize) -> f64 {
        self.state.std(i)
    }
}

#[derive(Debug, Clone)]
enum Measurement {
    Dvl(Block<3>),
    Depth(Block<1>),
    Heading(Block<1>),
    /// The block (with its white covariance) and the variances taken out of it as correlated.
    Fix(Block<3>, [f64; 3]),
    Epoch,
}

impl Measurement {
    fn sensor(&self) -> Option<Sensor> {
        match self {
            Measurement::Dvl(_) => Some(Sensor::Dvl),
            Measurement::Depth(_) => Some(Sensor::Depth),
            Measurement::Heading(_) => Some(Sensor::Heading),
            Measurement::Fix(..) => Some(Sensor::Fix),
            Measurement::Epoch => None,
        }
    }

    fn observation(&self) -> Option<Observation<FILTER_DIM>> {
        match self {
            Measurement::Dvl(b) | Measurement::Fix(b, _) => Some(Observation::from_block(b)),
            Measurement::Depth(b) | Measurement::Heading(b) => Some(Observation::from_block(b)),
            Measurement::Epoch => None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Outcome {
    Fused { forced: bool },
    Gated { nis: f64, threshold: f64 },
    Singular,
    Epoch,
}

#[derive(Debug, Clone)]
struct Step {
    time: Time,
    meas: Measurement,
    late: bool,
    x: FilterVector,
    p: FilterMatrix,
    outcome: Outcome,
    /// Messages rejected in a row per sensor, after this step.
    runs: [u32; 4],
}

#[derive(Debug, Clone)]
struct Pending {
    time: Time,
    meas: Measurement,
}

/// χ² thresholds per sensor.
#[derive(Debug, Clone, Copy)]
struct Gates([f64; 4]);

impl Gates {
    fn new(cfg: &NavConfig) -> Self {
        let g = &cfg.gating;
        if !g.enabled {
            return Gates([f64::INFINITY; 4]);
        }
        let q = |dof: f64, p: f64| {
            ChiSquared::new(dof)
                .map(|c| c.inverse_cdf(p))
                .unwrap_or(f64::INFINITY)
        };
        Gates([
            q(3.0, g.dvl_probability),
            q(1.0, g.depth_probability),
            q(1.0, g.heading_probability),
            q(3.0, g.fix_probability),
        ])
    }
}

/// The EKF navigator of §4 with gating, timeouts, late-fix handling and an optional record for the
/// smoother.
#[derive(Debug, Clone)]
pub struct Navigator {
    cfg: NavConfig,
    model: NavModel,
    gates: Gates,
    /// Before initialisation: the messages seen, waiting for a fix and a heading.
    pre_init: Vec<Pending>,
    /// After initialisation: the state before the first kept step…
    base: Option<(Time, FilterVector, FilterMatrix, [u32; 4])>,
    /// …and the kept steps.
    steps: VecDeque<Step>,
    newest: Option<Time>,
    last_time: [Option<Time>; 4],
    /// Last fused time per sensor, counting kept steps (for the online staleness flags).
    last_fused: [Time; 4],
    /// Last fused time per sensor among finalised steps (for the gap report).
    last_final_fused: [Time; 4],
    report: NavReport,
    record: Option<Vec<TrackStep<FILTER_DIM>>>,
}

impl Navigator {
    /// A navigator that keeps no record (online use).
    pub fn new(cfg: NavConfig) -> Self {
        let model = NavModel::from_config(&cfg);
        let gates = Gates::new(&cfg);
        Self {
            cfg,
            model,
            gates,
            pre_init: Vec::new(),
            base: None,
            steps: VecDeque::new(),
            newest: None,
            last_time: [None; 4],
            last_fused: [f64::NEG_INFINITY; 4],
            last_final_fused: [f64::NEG_INFINITY; 4],
            report: NavReport::default(),
            record: None,
        }
    }

    /// A navigator that records every finalised step, for the smoothers (offline use).
    pub fn recording(cfg: NavConfig) -> Self {
        let mut n = Self::new(cfg);
        n.record = Some(Vec::new());
        n
    }

    /// The configuration.
    pub fn config(&self) -> &NavConfig {
        &self.cfg
    }

    /// The process model the filter runs.
    pub fn model(&self) -> &NavModel {
        &self.model
    }

    /// True once the first fix and a heading have set the state (eq. 2).
    pub fn is_initialised(&self) -> bool {
        self.base.is_some()
    }

    /// Newest message time processed, s.
    pub fn newest_time(&self) -> Option<Time> {
        self.newest
    }

    /// Feeds one message as it arrives. Messages of other channels are ignored; a rejected message is
    /// counted in the report and returned as the error.
    pub fn feed(&mut self, msg: &Message) -> Result<Fed, Rejection> {
        let channel = msg.channel();
        let sensor = match msg {
            Message::Dvl(_) => Sensor::Dvl,
            Message::Depth(_) => Sensor::Depth,
            Message::Heading(_) => Sensor::Heading,
            Message::VehicleFix(_) => Sensor::Fix,
            _ => {
                self.report.ignored += 1;
                return Ok(Fed::Ignored);
            }
        };
        let i = sensor.index();
        self.report.sensors[i].received += 1;
        let time = msg.time();
        if let Err(e) = msg.check_finite() {
            self.report.sensors[i].non_finite += 1;
            return Err(self.reject(Rejection::NonFinite {
                channel,
                time,
                field: e.field,
            }));
        }
        if let Some(previous) = self.last_time[i]
            && time < previous
        {
            self.report.sensors[i].time_backwards += 1;
            return Err(self.reject(Rejection::TimeWentBackwards {
                channel,
                time,
                previous,
            }));
        }
        if let Some(newest) = self.newest
            && time > newest + self.cfg.max_forward_jump_s
        {
            self.report.sensors[i].time_jump += 1;
            return Err(self.reject(Rejection::TimeJump {
                channel,
                time,
                newest,
            }));
        }
        let meas = match Self::measurement(msg) {
            Ok(Measurement::Fix(mut b, _)) => {
                let taken = self.white_fix_part(&mut b);
                Measurement::Fix(b, taken)
            }
            Ok(m) => m,
            Err(r) => {
                match r {
                    Rejection::NoBottomLock { .. } => self.report.sensors[i].no_bottom_lock += 1,
                    _ => self.report.sensors[i].invalid_covariance += 1,
                }
                self.last_time[i] = Some(time);
                return Err(self.reject(r));
            }
        };
        if self.base.is_none() {
            self.last_time[i] = Some(time);
            self.newest = Some(self.newest.map_or(time, |n| n.max(time)));
            self.pre_init.push(Pending { time, meas });
            self.try_initialise();
            return Ok(Fed::Pending);
        }
        let result = self.insert(time, meas);
        if result.is_ok() || !matches!(result, Err(Rejection::TooLate { .. })) {
            self.last_time[i] = Some(time);
        }
        result
    }

    /// Asks that the record hold a step at `t` (an output time for the smoother). Offline use.
    pub fn mark_epoch(&mut self, t: Time) -> Result<(), Rejection> {
        if !t.is_finite() {
            return Err(Rejection::NonFinite {
                channel: "epoch",
                time: t,
                field: "time",
            });
        }
        if self.base.is_none() {
            return Err(Rejection::NotInitialised {
                channel: "epoch",
                time: t,
            });
        }
        self.insert(t, Measurement::Epoch).map(|_| ())
    }

    /// The estimate at `t`: the filter predicted to `t` from the newest step at or before it, without
    /// changing the filter. `t` may lie in the kept history, or ahead of the newest message.
    pub fn estimate_at(&self, t: Time) -> Result<NavEstimate, Rejection> {
        let not_init = Rejection::NotInitialised {
            channel: "estimate",
            time: t,
        };
        let Some((bt, bx, bp, _)) = &self.base else {
            return Err(not_init);
        };
        if !t.is_finite() {
            return Err(Rejection::NonFinite {
                channel: "estimate",
                time: t,
                field: "time",
            });
        }
        if t < *bt {
            return Err(Rejection::TooLate {
                channel: "estimate",
                time: t,
                oldest: *bt,
            });
        }
        let n = self.steps.partition_point(|s| s.time <= t);
        let (t0, x0, p0) = match n {
            0 => (*bt, bx, bp),
            n => {
                let s = &self.steps[n - 1];
                (s.time, &s.x, &s.p)
            }
        };
        let (x, p) = propagate_fast(&self.model, x0, p0, t - t0);
        Ok(NavEstimate {
            time: t,
            state: marginal(&x, &p),
            stale: self.stale_at(t),
        })
    }

    /// The counters so far, including the steps still in the history.
    pub fn report(&self) -> NavReport {
        let mut r = self.report.clone();
        for s in &self.steps {
            Self::count(&mut r, s);
        }
        r.end_time = self.newest;
        r
    }

    /// Ends the run: finalises every kept step, closes the gap report at the newest time and returns the
    /// report and, for a recording navigator, the track for the smoothers.
    pub fn finish(mut self) -> (NavReport, Option<Vec<TrackStep<FILTER_DIM>>>) {
        for p in std::mem::take(&mut self.pre_init) {
            if let Some(s) = p.meas.sensor() {
                self.report.sensors[s.index()].before_init += 1;
            }
        }
        while let Some(s) = self.steps.pop_front() {
            self.finalise(s);
        }
        if let (Some(end), Some(_)) = (self.newest, self.report.init_time) {
            for s in Sensor::ALL {
                let last = self.last_final_fused[s.index()];
                if end - last > self.timeout(s) {
                    self.report.gaps.push(Gap {
                        sensor: s,
                        start: last,
                        end,
                    });
                }
            }
        }
        self.report.gaps.sort_by(|a, b| a.start.total_cmp(&b.start));
        self.report.end_time = self.newest;
        (self.report, self.record)
    }

    /// Leaves in a fix's covariance only its white part and returns the variances taken out: the
    /// reported covariance holds the correlated share too (the DGPS σ of its GST), which the fix-error
    /// states carry. A fix that reports less than the configured share on an axis gives at most 90 % of
    /// that axis; if what is left is not positive definite, half as much is tried, and so on.
    fn white_fix_part(&self, b: &mut Block<3>) -> [f64; 3] {
        let mut taken: [f64; 3] =
            std::array::from_fn(|i| (self.cfg.fix_correlated_sigma_m[i].powi(2)).min(0.9 * b.r[(i, i)]));
        for _ in 0..8 {
            let mut r = b.r;
            for (i, t) in taken.iter().enumerate() {
                r[(i, i)] -= t;
            }
            if r.cholesky().is_some() {
                b.r = r;
                return taken;
            }
            taken = taken.map(|t| 0.5 * t);
        }
        [0.0; 3]
    }

    fn reject(&mut self, r: Rejection) -> Rejection {
        self.report.note(r.clone());
        r
    }

    fn timeout(&self, s: Sensor) -> f64 {
        let t = &self.cfg.timeouts;
        match s {
            Sensor::Dvl => t.dvl_s,
            Sensor::Depth => t.depth_s,
            Sensor::Heading => t.heading_s,
            Sensor::Fix => t.fix_s,
        }
    }

    fn stale_at(&self, t: Time) -> Stale {
        let f = |s: Sensor| t - self.last_fused[s.index()] > self.timeout(s);
        Stale {
            dvl: f(Sensor::Dvl),
            depth: f(Sensor::Depth),
            heading: f(Sensor::Heading),
            fix: f(Sensor::Fix),
        }
    }

    fn measurement(msg: &Message) -> Result<Measurement, Rejection> {
        let spd3 = |c: &types::Cov3, channel, time| {
            let m = cov3_to_matrix(c);
            let sym = (m - m.transpose()).abs().max() <= 1e-9 * m.abs().max().max(1e-300);
            if sym && m.cholesky().is_some() {
                Ok(m)
            } else {
                Err(Rejection::InvalidCovariance { channel, time })
            }
        };
        Ok(match msg {
            Message::Dvl(d) => {
                if !d.bottom_lock {
                    return Err(Rejection::NoBottomLock { time: d.time });
                }
                let r = spd3(&d.covariance, "dvl", d.time)?;
                Measurement::Dvl(Block::direct(
                    Vector3::new(d.u, d.v, d.w),
                    [crate::model::U, crate::model::V, crate::model::W],
                    r,
                ))
            }
            Message::Depth(d) => {
                if d.variance_m2 <= 0.0 {
                    return Err(Rejection::InvalidCovariance {
                        channel: "depth",
                        time: d.time,
                    });
                }
                Measurement::Depth(Block::direct(
                    Vector1::new(d.depth_m),
                    [Z],
                    Matrix1::new(d.variance_m2),
                ))
            }
            Message::Heading(h) => {
                if h.variance_rad2 <= 0.0 {
                    return Err(Rejection::InvalidCovariance {
                        channel: "heading",
                        time: h.time,
                    });
                }
                Measurement::Heading(Block {
                    angle_row: Some(0),
                    ..Block::direct(
                        Vector1::new(wrap_angle(h.yaw_rad)),
                        [YAW],
                        Matrix1::new(h.variance_rad2),
                    )
                })
            }
            Message::VehicleFix(f) => {
                let r = spd3(&f.covariance, "vehicle_fix", f.time)?;
                Measurement::Fix(
                    Block {
                        also: Some([BX, BX + 1, BX + 2]),
                        ..Block::direct(Vector3::new(f.x, f.y, f.z), [X, Y, Z], r)
                    },
                    [0.0; 3],
                )
            }
            other => unreachable!("channel `{}` is filtered before", other.channel()),
        })
    }

    /// Eq. 2: from the newest fix and the compass reading nearest to it in time.
    fn try_initialise(&mut self) {
        let Some(fi) = self
            .pre_init
            .iter()
            .rposition(|p| matches!(p.meas, Measurement::Fix(..)))
        else {
            self.trim_pre_init();
            return;
        };
        let t0 = self.pre_init[fi].time;
        let heading = self
            .pre_init
            .iter()
            .enumerate()
            .filter(|(_, p)| matches!(p.meas, Measurement::Heading(_)))
            .map(|(k, p)| (k, (p.time - t0).abs()))
            .filter(|&(_, d)| d <= self.cfg.init.heading_max_age_s)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((hi, _)) = heading else {
            self.trim_pre_init();
            return;
        };
        let (Measurement::Fix(fix, taken), Measurement::Heading(h)) =
            (&self.pre_init[fi].meas, &self.pre_init[hi].meas)
        else {
            unreachable!()
        };
        // The fix is p + b + v, the fix error b at its stationary spread, v white: the position takes the
        // fix's whole reported covariance (white + taken), its error anti-correlated with that of b = 0.
        let mut x = FilterVector::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&fix.z);
        x[YAW] = h.z[0];
        let mut p = FilterMatrix::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&fix.r);
        for (k, &var) in self.model.fix_bias_variance.iter().enumerate() {
            p[(k, k)] += taken[k];
            p[(k, BX + k)] = -taken[k];
            p[(BX + k, k)] = -taken[k];
            p[(BX + k, BX + k)] = var;
        }
        p[(YAW, YAW)] = h.r[(0, 0)];
        let iv = &self.cfg.init;
        for k in 0..3 {
            p[(4 + k, 4 + k)] = iv.velocity_std_m_s[k].powi(2);
        }
        p[(7, 7)] = iv.yaw_rate_std_rad_s.powi(2);
        self.base = Some((t0, x, p, [0; 4]));
        self.report.init_time = Some(t0);
        self.report.sensors[Sensor::Fix.index()].init += 1;
        self.report.sensors[Sensor::Heading.index()].init += 1;
        for s in Sensor::ALL {
            self.last_fused[s.index()] = t0;
            self.last_final_fused[s.index()] = t0;
        }
        if let Some(rec) = &mut self.record {
            rec.push(TrackStep {
                time: t0,
                x,
                p,
                observations: Vec::new(),
                epoch: false,
            });
        }
        let pending = std::mem::take(&mut self.pre_init);
        let mut replay: Vec<Pending> = Vec::new();
        for (k, pm) in pending.into_iter().enumerate() {
            if k == fi || k == hi {
                continue;
            }
            if pm.time >= t0 {
                replay.push(pm);
            } else if let Some(s) = pm.meas.sensor() {
                self.report.sensors[s.index()].before_init += 1;
            }
        }
        replay.sort_by(|a, b| a.time.total_cmp(&b.time));
        for pm in replay {
            // Errors are counted inside; nothing else to do with them here.
            let _ = self.insert(pm.time, pm.meas);
        }
    }

    fn trim_pre_init(&mut self) {
        let Some(newest) = self.newest else { return };
        let keep_from = newest - self.cfg.history_s;
        let mut dropped = [0u64; 4];
        self.pre_init.retain(|p| {
            let keep = p.time >= keep_from;
            if !keep && let Some(s) = p.meas.sensor() {
                dropped[s.index()] += 1;
            }
            keep
        });
        for (k, d) in dropped.iter().enumerate() {
            self.report.sensors[k].before_init += d;
        }
    }

    fn insert(&mut self, mut time: Time, meas: Measurement) -> Result<Fed, Rejection> {
        let sensor = meas.sensor();
        let channel = sensor.map_or("epoch", Sensor::channel);
        let (bt, ..) = self.base.as_ref().expect("initialised");
        let bt = *bt;
        let newest_step = self.steps.back().map_or(bt, |s| s.time);
        if sensor == Some(Sensor::Fix) && self.cfg.late_fix_policy == LateFixPolicy::Arrival {
            time = time.max(newest_step);
        }
        if time < bt {
            if let Some(s) = sensor {
                if self.report.init_time.is_some_and(|t0| time < t0) {
                    self.report.sensors[s.index()].before_init += 1;
                    return Err(self.reject(Rejection::NotInitialised { channel, time }));
                }
                self.report.sensors[s.index()].too_late += 1;
            }
            let r = Rejection::TooLate {
                channel,
                time,
                oldest: bt,
            };
            // An output time before the data is no rejection worth an example.
            return Err(if sensor.is_some() { self.reject(r) } else { r });
        }
        let at = self.steps.partition_point(|s| s.time <= time);
        let late = at < self.steps.len();
        let step = Step {
            time,
            meas,
            late,
            x: FilterVector::zeros(),
            p: FilterMatrix::zeros(),
            outcome: Outcome::Epoch,
            runs: [0; 4],
        };
        self.steps.insert(at, step);
        for k in at..self.steps.len() {
            self.process(k);
        }
        let outcome = self.steps[at].outcome;
        if let Some(s) = sensor
            && matches!(outcome, Outcome::Fused { .. })
        {
            self.last_fused[s.index()] = self.last_fused[s.index()].max(time);
        }
        self.newest = Some(self.newest.map_or(time, |n| n.max(time)));
        let horizon = self.newest.unwrap_or(time) - self.cfg.history_s;
        while self.steps.front().is_some_and(|s| s.time < horizon) {
            let s = self.steps.pop_front().expect("non-empty");
            self.finalise(s);
        }
        match outcome {
            Outcome::Fused { .. } | Outcome::Epoch => Ok(Fed::Fused),
            Outcome::Gated { nis, threshold } => Err(Rejection::Gated {
                channel,
                time,
                nis,
                threshold,
            }),
            Outcome::Singular => Err(Rejection::Singular { channel, time }),
        }
    }

    /// Recomputes step `k` from the state before it.
    fn process(&mut self, k: usize) {
        let (t0, x0, p0, mut runs) = if k == 0 {
            let (t, x, p, r) = self.base.as_ref().expect("initialised");
            (*t, *x, *p, *r)
        } else {
            let s = &self.steps[k - 1];
            (s.time, s.x, s.p, s.runs)
        };
        let step = &self.steps[k];
        let (mut x, mut p) = propagate_fast(&self.model, &x0, &p0, step.time - t0);
        let outcome = match step.meas.sensor() {
            None => Outcome::Epoch,
            Some(sensor) => {
                let i = sensor.index();
                let gate = self.gates.0[i];
                let max_run = self.cfg.gating.max_consecutive_rejections;
                let forced = gate.is_finite() && max_run > 0 && runs[i] >= max_run;
                let g = if forced { f64::INFINITY } else { gate };
                let u = match &step.meas {
                    Measurement::Dvl(b) | Measurement::Fix(b, _) => b.update(&mut x, &mut p, g),
                    Measurement::Depth(b) | Measurement::Heading(b) => b.update(&mut x, &mut p, g),
                    Measurement::Epoch => unreachable!("epochs have no sensor"),
                };
                match u {
                    UpdateOutcome::Fused { .. } => {
                        runs[i] = 0;
                        Outcome::Fused { forced }
                    }
                    UpdateOutcome::Gated { nis } => {
                        runs[i] += 1;
                        Outcome::Gated { nis, threshold: gate }
                    }
                    UpdateOutcome::Singular => Outcome::Singular,
                }
            }
        };
        let step = &mut self.steps[k];
        step.x = x;
        step.p = p;
        step.outcome = outcome;
        step.runs = runs;
    }

    fn count(r: &mut NavReport, s: &Step) {
        let Some(sensor) = s.meas.sensor() else { return };
        let st = &mut r.sensors[sensor.index()];
        match s.outcome {
            Outcome::Fused { forced } => {
                st.fused += 1;
                st.fused_late += u64::from(s.late);
                st.forced += u64::from(forced);
            }
            Outcome::Gated { .. } => st.gated += 1,
            Outcome::Singular => st.singular += 1,
            Outcome::Epoch => {}
        }
    }

    fn finalise(&mut self, s: Step) {
        Self::count(&mut self.report, &s);
        let channel = s.meas.sensor().map_or("epoch", Sensor::channel);
        match s.outcome {
            Outcome::Gated { nis, threshold } => self.report.note(Rejection::Gated {
                channel,
                time: s.time,
                nis,
                threshold,
            }),
            Outcome::Singular => self.report.note(Rejection::Singular {
                channel,
                time: s.time,
            }),
            Outcome::Fused { .. } => {
                let sensor = s.meas.sensor().expect("a fused step has a sensor");
                let last = self.last_final_fused[sensor.index()];
                if s.time - last > self.timeout(sensor) {
                    self.report.gaps.push(Gap {
                        sensor,
                        start: last,
                        end: s.time,
                    });
                }
                self.last_final_fused[sensor.index()] = s.time;
            }
            Outcome::Epoch => {}
        }
        if let Some(rec) = &mut self.record {
            let observations = match s.outcome {
                Outcome::Fused { .. } => s.meas.observation().into_iter().collect(),
                _ => Vec::new(),
            };
            rec.push(TrackStep {
                time: s.time,
                x: s.x,
                p: s.p,
                observations,
                epoch: matches!(s.meas, Measurement::Epoch),
            });
        }
        self.base = Some((s.time, s.x, s.p, s.runs));
    }
}

/// The paper's state (eq. 1) out of the filter's: the marginal of its first components.
pub(crate) fn marginal(x: &FilterVector, p: &FilterMatrix) -> Gaussian<STATE_DIM> {
    Gaussian::new(
        x.fixed_rows::<STATE_DIM>(0).into_owned(),
        p.fixed_view::<STATE_DIM, STATE_DIM>(0, 0).into_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use types::{Depth, DvlVelocity, Heading, VehicleFix, cov3_diag};

    fn fix(t: f64, x: f64, y: f64) -> Message {
        Message::VehicleFix(VehicleFix {
            time: t,
            x,
            y,
            z: 20.0,
            covariance: cov3_diag([0.5, 0.5, 0.5]),
        })
    }
    fn heading(t: f64, yaw: f64) -> Message {
        Message::Heading(Heading {
            time: t,
            yaw_rad: yaw,
            variance_rad2: 1e-4,
        })
    }
    fn dvl(t: f64, u: f64, lock: bool) -> Message {
        Message::Dvl(DvlVelocity {
            time: t,
            u,
            v: 0.0,
            w: 0.0,
            covariance: [[1e-4, 2e-5, 0.0], [2e-5, 1e-4, 0.0], [0.0, 0.0, 1e-4]],
            bottom_lock: lock,
            beam_range_m: [None; 3],
        })
    }
    fn depth(t: f64, d: f64) -> Message {
        Message::Depth(Depth {
            time: t,
            depth_m: d,
            variance_m2: 1e-3,
        })
    }

    fn started() -> Navigator {
        let mut n = Navigator::new(NavConfig::default());
        assert_eq!(n.feed(&heading(0.0, 0.3)).unwrap(), Fed::Pending);
        assert_eq!(n.feed(&fix(0.0, 1.0, 2.0)).unwrap(), Fed::Pending);
        assert!(n.is_initialised());
        n
    }

    #[test]
    fn initialises_from_the_first_fix_and_the_compass_as_eq_2() {
        let n = started();
        let e = n.estimate_at(0.0).unwrap();
        assert_eq!(e.position(), Vector3::new(1.0, 2.0, 20.0));
        assert!((e.yaw_rad() - 0.3).abs() < 1e-12);
        assert!((e.std(X) - 0.5).abs() < 1e-12 && (e.std(YAW) - 0.01).abs() < 1e-12);
        assert!((e.std(crate::model::U) - 0.1).abs() < 1e-12);
        assert_eq!(e.state.mean.fixed_rows::<4>(4).norm(), 0.0);
    }

    #[test]
    fn nan_and_time_going_backwards_are_rejected_with_channel_and_time() {
        let mut n = started();
        n.feed(&depth(1.0, 20.0)).unwrap();
        let e = n.feed(&depth(2.0, f64::NAN)).unwrap_err();
        assert_eq!(
            e,
            Rejection::NonFinite {
                channel: "depth",
                time: 2.0,
                field: "depth_m"
            }
        );
        let e = n.feed(&depth(0.5, 20.0)).unwrap_err();
        assert_eq!(
            e,
            Rejection::TimeWentBackwards {
                channel: "depth",
                time: 0.5,
                previous: 1.0
            }
        );
        assert!(
            e.to_string().contains("depth") && e.to_string().contains("0.5"),
            "{e}"
        );
        let e = n.feed(&dvl(f64::NAN, 0.2, true)).unwrap_err();
        assert!(
            matches!(
                e,
                Rejection::NonFinite {
                    channel: "dvl",
                    field: "time",
                    ..
                }
            ),
            "{e:?}"
        );
        let e = n.feed(&depth(5000.0, 20.0)).unwrap_err();
        assert!(matches!(e, Rejection::TimeJump { channel: "depth", .. }), "{e:?}");
        let r = n.report();
        let d = r.sensor(Sensor::Depth);
        assert_eq!(
            (d.fused, d.non_finite, d.time_backwards, d.time_jump),
            (1, 1, 1, 1)
        );
        assert_eq!(r.sensor(Sensor::Dvl).non_finite, 1);
        assert_eq!(r.examples.len(), 4);
    }

    #[test]
    fn estimate_at_predicts_without_changing_the_filter() {
        let mut n = started();
        n.feed(&dvl(0.2, 0.2, true)).unwrap();
        n.feed(&dvl(0.4, 0.2, true)).unwrap();
        let a = n.estimate_at(2.0).unwrap();
        let b = n.estimate_at(2.0).unwrap();
        assert_eq!(a, b);
        // Moving at ~0.2 m/s along yaw 0.3 for 1.6 s past the last DVL reading.
        let s = n.estimate_at(0.4).unwrap().state.mean;
        let (u, v, psi) = (s[crate::model::U], s[crate::model::V], s[YAW]);
        let d = a.position() - n.estimate_at(0.4).unwrap().position();
        let expected = 1.6 * Vector3::new(u * psi.cos() - v * psi.sin(), u * psi.sin() + v * psi.cos(), s[6]);
        assert!((d - expected).norm() < 1e-9 && u > 0.1, "{d} {expected}");
        assert!(a.std(X) > n.estimate_at(0.4).unwrap().std(X));
        assert_eq!(n.newest_time(), Some(0.4));
        assert!(matches!(n.estimate_at(-1.0), Err(Rejection::TooLate { .. })));
    }

    #[test]
    fn a_late_fix_is_fused_at_its_own_time() {
        // Two navigators see the same data; one gets the fix late (after later DVL readings).
        let msgs: Vec<Message> = (1..=20).map(|k| dvl(0.1 * k as f64, 0.2, true)).collect();
        let late_fix = fix(1.0, 1.0 + 0.2 * 0.3f64.cos() + 0.3, 2.0 + 0.2 * 0.3f64.sin());
        let mut in_order = started();
        let mut late = started();
        for m in &msgs {
            in_order.feed(m).unwrap();
            if m.time() == 1.0 {
                in_order.feed(&late_fix).unwrap();
            }
            late.feed(m).unwrap();
        }
        late.feed(&late_fix).unwrap();
        let (a, b) = (in_order.estimate_at(2.0).unwrap(), late.estimate_at(2.0).unwrap());
        assert!((a.state.mean - b.state.mean).abs().max() < 1e-12);
        assert!((a.state.cov - b.state.cov).abs().max() < 1e-12);
        assert_eq!(late.report().sensor(Sensor::Fix).fused_late, 1);
    }

    #[test]
    fn too_old_messages_are_rejected_and_bottom_lock_loss_is_a_reported_gap() {
        let mut n = started();
        for k in 1..=290 {
            let t = 0.1 * k as f64;
            // Bottom lock lost from 10 s to 20 s.
            let _ = n.feed(&dvl(t, 0.2, !(10.0..20.0).contains(&t)));
            n.feed(&heading(t, 0.3)).unwrap();
            if k == 150 || k == 250 {
                assert_eq!(n.estimate_at(t).unwrap().stale.dvl, k == 150);
            }
        }
        let e = n.feed(&fix(5.0, 0.0, 0.0)).unwrap_err();
        assert!(
            matches!(
                e,
                Rejection::TooLate {
                    channel: "vehicle_fix",
                    ..
                }
            ),
            "{e:?}"
        );
        let (rep, _) = n.finish();
        assert_eq!(rep.sensor(Sensor::Dvl).no_bottom_lock, 100);
        let dvl_gaps: Vec<_> = rep.gaps.iter().filter(|g| g.sensor == Sensor::Dvl).collect();
        assert_eq!(dvl_gaps.len(), 1);
        assert!((dvl_gaps[0].start - 9.9).abs() < 1e-6 && (dvl_gaps[0].end - 20.0).abs() < 1e-6);
        // No fix after the first one, but the fix timeout (30 s) is not reached in 29 s of data; no depth
        // sensor at all: one gap over the whole run.
        let others: Vec<_> = rep.gaps.iter().filter(|g| g.sensor != Sensor::Dvl).collect();
        assert_eq!(others.len(), 1);
        assert_eq!((others[0].sensor, others[0].start), (Sensor::Depth, 0.0));
    }

    #[test]
    fn messages_before_the_first_fix_wait_and_the_older_ones_are_counted() {
        let mut n = Navigator::new(NavConfig::default());
        n.feed(&depth(0.5, 20.0)).unwrap();
        n.feed(&heading(1.0, 0.0)).unwrap();
        n.feed(&depth(1.5, 20.0)).unwrap();
        assert!(!n.is_initialised());
        assert!(matches!(
            n.estimate_at(1.0),
            Err(Rejection::NotInitialised { .. })
        ));
        n.feed(&fix(1.2, 0.0, 0.0)).unwrap();
        assert!(n.is_initialised());
        let r = n.report();
        assert_eq!(r.sensor(Sensor::Depth).before_init, 1);
        assert_eq!(r.sensor(Sensor::Depth).fused, 1);
        assert_eq!(r.init_time, Some(1.2));
    }

    #[test]
    fn covariance_stays_symmetric_positive_definite() {
        let mut n = started();
        for k in 1..2000 {
            let t = 0.05 * k as f64;
            let m = match k % 4 {
                0 => dvl(t, 0.3, true),
                1 => heading(t, wrap_angle(0.3 + 0.01 * t)),
                2 => depth(t, 20.0),
                _ if k % 40 == 3 => fix(t, 1.0 + 0.3 * t, 2.0),
                _ => continue,
            };
            let _ = n.feed(&m);
            let p = n.estimate_at(t).unwrap().state.cov;
            assert!((p - p.transpose()).abs().max() == 0.0);
            assert!(p.symmetric_eigenvalues().min() > 0.0, "t = {t}");
        }
    }

    #[test]
    fn a_sensor_cannot_be_locked_out_by_a_wrong_start() {
        // Started as if still, but already moving at 0.6 m/s: the first readings fail the gate, then
        // the run of rejections forces one in and the rest agree with it.
        let mut n = started();
        let mut gated = 0;
        for k in 1..=50 {
            if let Err(Rejection::Gated { .. }) = n.feed(&dvl(0.2 * k as f64, 0.6, true)) {
                gated += 1;
            }
        }
        let r = n.report();
        let d = r.sensor(Sensor::Dvl);
        assert_eq!((gated, d.gated, d.forced), (5, 5, 1));
        assert_eq!(d.fused, 45);
        assert!((n.estimate_at(10.0).unwrap().state.mean[crate::model::U] - 0.6).abs() < 0.01);
    }
}
