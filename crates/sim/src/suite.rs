//! The sensor suite: every sensor of the vehicle and of the surface unit, driven by the vehicle's true
//! state tick after tick, producing the dive log's messages in time order.
//!
//! It knows nothing of how the vehicle moves: the kinematic survey flyer feeds it today, the control stack
//! flying [`crate::vehicle::Vehicle`] will feed it tomorrow (hardware in the loop, paper §3.2). Sensors sample
//! at their own rates on the exact instants `k / rate`, with the truth interpolated inside the tick; the
//! USBL's instants (transponder answer, reply arrival) fall anywhere, so a short history of the vehicle's
//! truth is kept and messages wait in a time-ordered queue until nothing earlier can still be produced.

use crate::boat::Boat;
use crate::config::ScenarioConfig;
use crate::relief::Relief;
use crate::sensors::{Compass, DepthSensor, Dvl, Echosounder, FaultConfig, Housings, VehicleTruth, silenced};
use crate::surface::{AttitudeSample, Gps, Mru, Usbl};
use geo::LocalFrame;
use nalgebra::Vector3;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};
use types::{GpsFix, ImageEvent, Message, SurfaceAttitude, Time};

/// A picture the camera takes: the runner renders it.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageRequest {
    /// 1-based image number (file `images/NNNNNN.png`).
    pub index: u64,
    /// Mid-exposure time, s.
    pub time: Time,
    /// The vehicle's true state then.
    pub truth: VehicleTruth,
}

/// What happened to one USBL ping, as truth for tests and reports.
#[derive(Debug, Clone, PartialEq)]
pub struct PingRecord {
    /// Ping time, s.
    pub ping_time: Time,
    /// Reply arrival time, s (`None` for a dropout).
    pub reply_time: Option<Time>,
    /// When the transponder answered, s.
    pub transponder_time: Time,
    /// True when the reply was a gross outlier.
    pub outlier: bool,
    /// True vehicle position at the transponder time.
    pub vehicle: [f64; 3],
    /// The logged vehicle fix, if one was computed.
    pub fix: Option<types::VehicleFix>,
}

struct Pending {
    time: Time,
    seq: u64,
    msg: Message,
}

impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    fn cmp(&self, o: &Self) -> Ordering {
        // Reversed: BinaryHeap is a max-heap and we pop the earliest.
        o.time.total_cmp(&self.time).then(o.seq.cmp(&self.seq))
    }
}

/// A periodic sampling schedule on the exact instants `phase + k / rate`.
#[derive(Debug, Clone, Copy)]
struct Schedule {
    period: f64,
    k: u64,
}

impl Schedule {
    fn new(rate_hz: f64) -> Self {
        Self {
            period: 1.0 / rate_hz,
            k: 0,
        }
    }
    fn next(&self) -> f64 {
        self.k as f64 * self.period
    }
    /// The next due instant in `(.., t]`, advancing past it.
    fn due(&mut self, t: f64) -> Option<f64> {
        let n = self.next();
        if n <= t + 1e-9 {
            self.k += 1;
            Some(n)
        } else {
            None
        }
    }
}

/// Every sensor of the dive.
pub struct SensorSuite<'a> {
    relief: &'a dyn Relief,
    local: LocalFrame,
    boat: Boat,
    faults: Vec<FaultConfig>,
    dvl: (Dvl, Schedule),
    depth: (DepthSensor, Schedule),
    compass: (Compass, Schedule),
    echo: (Echosounder, Schedule),
    housing: (Housings, Schedule),
    gps: (Gps, Schedule),
    mru: (Mru, Schedule),
    camera: Option<(Schedule, f64)>,
    usbl: Usbl,
    next_ping: Time,
    pending_pings: VecDeque<Time>,
    gps_log: VecDeque<GpsFix>,
    mru_log: VecDeque<SurfaceAttitude>,
    history: VecDeque<VehicleTruth>,
    queue: BinaryHeap<Pending>,
    seq: u64,
    last_truth: Time,
    last_boat_truth: Time,
    images: Vec<ImageRequest>,
    image_count: u64,
    pings: Vec<PingRecord>,
    fix_errors: u64,
}

impl<'a> SensorSuite<'a> {
    /// The suite of a (validated) scenario over `relief`.
    pub fn new(cfg: &ScenarioConfig, relief: &'a dyn Relief) -> Self {
        let s = &cfg.sensors;
        let seed = cfg.seed;
        let mut usbl = Usbl::new(s.usbl.clone(), cfg.water.sound_speed_m_s, seed);
        let first_ping = 0.5 * usbl.next_interval();
        Self {
            relief,
            local: LocalFrame::new(cfg.origin.into()),
            boat: Boat::new(cfg.boat.clone(), seed ^ 0xb0a7),
            faults: cfg.faults.clone(),
            dvl: (Dvl::new(s.dvl.clone(), seed), Schedule::new(s.dvl.rate_hz)),
            depth: (
                DepthSensor::new(s.depth.clone(), seed),
                Schedule::new(s.depth.rate_hz),
            ),
            compass: (
                Compass::new(s.compass.clone(), seed),
                Schedule::new(s.compass.rate_hz),
            ),
            echo: (
                Echosounder::new(s.echosounder.clone(), seed),
                Schedule::new(s.echosounder.rate_hz),
            ),
            housing: (
                Housings::new(s.housing.clone(), seed),
                Schedule::new(s.housing.rate_hz),
            ),
            gps: (Gps::new(s.gps.clone(), seed), Schedule::new(s.gps.rate_hz)),
            mru: (Mru::new(s.mru.clone(), seed), Schedule::new(s.mru.rate_hz)),
            camera: cfg.camera.enabled.then(|| {
                (
                    Schedule::new(cfg.camera.rate_hz),
                    cfg.camera.render.sensor.exposure_s,
                )
            }),
            usbl,
            next_ping: first_ping,
            pending_pings: VecDeque::new(),
            gps_log: VecDeque::new(),
            mru_log: VecDeque::new(),
            history: VecDeque::new(),
            queue: BinaryHeap::new(),
            seq: 0,
            last_truth: f64::NEG_INFINITY,
            last_boat_truth: f64::NEG_INFINITY,
            images: Vec::new(),
            image_count: 0,
            pings: Vec::new(),
            fix_errors: 0,
        }
    }

    /// The boat.
    pub fn boat(&self) -> &Boat {
        &self.boat
    }

    /// The local frame of {W}.
    pub fn local_frame(&self) -> &LocalFrame {
        &self.local
    }

    fn push(&mut self, msg: Message) {
        let time = msg.time();
        self.queue.push(Pending {
            time,
            seq: self.seq,
            msg,
        });
        self.seq += 1;
    }

    fn push_truth(&mut self, truth: &VehicleTruth) {
        if truth.time > self.last_truth {
            self.last_truth = truth.time;
            self.push(Message::TruthPose(truth.message()));
        }
    }

    fn push_boat_truth(&mut self, t: Time) {
        if t > self.last_boat_truth {
            self.last_boat_truth = t;
            self.push(Message::TruthBoat(self.boat.truth(t)));
        }
    }

    /// The vehicle truth at `t`, interpolated in the kept history (clamped to its ends).
    pub fn truth_at(&self, t: Time) -> VehicleTruth {
        let h = &self.history;
        let i = h.partition_point(|s| s.time <= t);
        match (i.checked_sub(1).and_then(|j| h.get(j)), h.get(i)) {
            (Some(a), Some(b)) => VehicleTruth::lerp(a, b, t),
            (Some(a), None) => VehicleTruth { time: t, ..*a },
            (None, Some(b)) => VehicleTruth { time: t, ..*b },
            (None, None) => VehicleTruth {
                time: t,
                ..Default::default()
            },
        }
    }

    /// Feeds the vehicle's true state at the end of a tick (times must increase) and samples every sensor
    /// due since the previous tick.
    pub fn advance(&mut self, truth: VehicleTruth) {
        let prev = self.history.back().copied().unwrap_or(truth);
        self.history.push_back(truth);
        while self.history.front().is_some_and(|f| f.time < truth.time - 5.0) {
            self.history.pop_front();
        }
        let t = truth.time;
        let at = |ts: f64| VehicleTruth::lerp(&prev, &truth, ts);
        let relief = self.relief;
        let faults = std::mem::take(&mut self.faults);
        let quiet = |ch: &str, ts: f64| silenced(&faults, ch, ts);

        // Vehicle sensors, in a fixed order so equal times keep a fixed order in the log.
        while let Some(ts) = self.dvl.1.due(t) {
            let vt = at(ts);
            let m = self.dvl.0.measure(&vt, relief);
            self.push_truth(&vt);
            if !quiet("dvl", ts) {
                self.push(Message::Dvl(m));
            }
        }
        while let Some(ts) = self.depth.1.due(t) {
            let vt = at(ts);
            let m = self.depth.0.measure(&vt);
            self.push_truth(&vt);
            if !quiet("depth", ts) {
                self.push(Message::Depth(m));
            }
        }
        while let Some(ts) = self.compass.1.due(t) {
            let vt = at(ts);
            let m = self.compass.0.measure(&vt);
            self.push_truth(&vt);
            if !quiet("heading", ts) {
                self.push(Message::Heading(m));
            }
        }
        while let Some(ts) = self.echo.1.due(t) {
            let vt = at(ts);
            let m = self.echo.0.measure(&vt, relief);
            self.push_truth(&vt);
            if let Some(m) = m.filter(|_| !quiet("altitude", ts)) {
                self.push(Message::Altitude(m));
            }
        }
        while let Some(ts) = self.housing.1.due(t) {
            let ms = self.housing.0.measure(ts, &faults);
            if !quiet("housing", ts) {
                for m in ms {
                    self.push(Message::Housing(m));
                }
            }
        }
        if let Some((sched, exposure)) = self.camera.as_mut() {
            let exposure = *exposure;
            let mut due = Vec::new();
            while let Some(ts) = sched.due(t) {
                due.push(ts);
            }
            for ts in due {
                if quiet("image", ts) {
                    continue;
                }
                let vt = at(ts);
                self.image_count += 1;
                let index = self.image_count;
                self.push_truth(&vt);
                self.push(Message::Image(ImageEvent {
                    time: ts,
                    file: image_file(index),
                    exposure_s: exposure,
                    camera: "down".into(),
                }));
                self.images.push(ImageRequest {
                    index,
                    time: ts,
                    truth: vt,
                });
            }
        }

        // Surface unit.
        while let Some(ts) = self.gps.1.due(t) {
            let f = self.boat.frame(ts);
            let m = self.gps.0.measure(ts, &f, &self.local);
            self.push_boat_truth(ts);
            if !quiet("gps", ts) {
                self.gps_log.push_back(m.clone());
                self.push(Message::Gps(m));
            }
        }
        while let Some(ts) = self.mru.1.due(t) {
            let f = self.boat.frame(ts);
            let m = self.mru.0.measure(ts, &f);
            self.push_boat_truth(ts);
            if !quiet("surface_attitude", ts) {
                self.mru_log.push_back(m.clone());
                self.push(Message::SurfaceAttitude(m));
            }
        }
        while self.gps_log.len() > 2 && self.gps_log[1].time < t - 10.0 {
            self.gps_log.pop_front();
        }
        while self.mru_log.len() > 2 && self.mru_log[1].time < t - 10.0 {
            self.mru_log.pop_front();
        }
        while self.next_ping <= t + 1e-9 {
            self.pending_pings.push_back(self.next_ping);
            self.next_ping += self.usbl.next_interval();
        }
        while let Some(&tp) = self.pending_pings.front() {
            // Wait until the history covers the reply (three one-way trips is a safe margin) and the MRU
            // sample after it has come.
            let d = (self.truth_at(tp).position() - self.boat.frame(tp).position).norm();
            let needed = tp
                + 3.0 * d / self.usbl_sound_speed()
                + self.usbl.config().turnaround_s
                + self.mru.1.period
                + 0.02;
            if t < needed {
                break;
            }
            self.pending_pings.pop_front();
            self.process_ping(tp, &quiet);
        }
        self.faults = faults;
    }

    fn usbl_sound_speed(&self) -> f64 {
        self.usbl.unit_config(0.0, [0.0; 3], 0.0).sound_speed_mps
    }

    fn process_ping(&mut self, tp: Time, quiet: &dyn Fn(&str, f64) -> bool) {
        let history = &self.history;
        let vehicle_at = |t: Time| {
            let i = history.partition_point(|s| s.time <= t);
            let s = match (i.checked_sub(1).and_then(|j| history.get(j)), history.get(i)) {
                (Some(a), Some(b)) => VehicleTruth::lerp(a, b, t),
                (Some(a), None) => *a,
                (None, Some(b)) => *b,
                (None, None) => VehicleTruth::default(),
            };
            s.position()
        };
        let out = self.usbl.ping(tp, &self.boat, &vehicle_at);
        let vehicle: [f64; 3] = vehicle_at(out.transponder_time).into();
        let tt = self.truth_at(out.transponder_time);
        self.push(Message::TruthPose(tt.message()));
        self.push_boat_truth_any(tp);
        let mut record = PingRecord {
            ping_time: tp,
            reply_time: out.raw.as_ref().map(|r| r.time),
            transponder_time: out.transponder_time,
            outlier: out.outlier,
            vehicle,
            fix: None,
        };
        if let Some(raw) = out.raw.filter(|r| !quiet("usbl", r.time)) {
            self.push_boat_truth_any(raw.time);
            // The computer combines the reply with the latest DGPS fix and the MRU sample of its design.
            let gps = self.gps_log.iter().rev().find(|g| g.time <= raw.time).cloned();
            let att = match self.usbl.config().attitude_sample {
                // The paper's unit: the sample it had read when it sent the ping.
                AttitudeSample::Ping => self.mru_log.iter().rev().find(|a| a.time <= tp).cloned(),
                // The corrected unit waits for the next MRU sample and interpolates to the reply's arrival.
                AttitudeSample::Reply => self.attitude_at(raw.time),
            };
            if let (Some(gps), Some(att)) = (gps, att) {
                let skew = 1.5 * self.gps.1.period + 0.1;
                match self
                    .usbl
                    .vehicle_fix(&raw, &gps, &att, self.mru.0.sigma_rad(), skew, &self.local)
                {
                    Ok(fix) => {
                        record.fix = Some(fix.clone());
                        self.push(Message::VehicleFix(fix));
                    }
                    Err(_) => self.fix_errors += 1,
                }
            }
            self.push(Message::Usbl(raw));
        }
        self.pings.push(record);
    }

    /// The logged MRU attitude interpolated at `t` (the nearest sample at the ends of the log).
    fn attitude_at(&self, t: Time) -> Option<SurfaceAttitude> {
        let log = &self.mru_log;
        let i = log.partition_point(|a| a.time <= t);
        match (i.checked_sub(1).and_then(|j| log.get(j)), log.get(i)) {
            (Some(a), Some(b)) if b.time > a.time => {
                let f = (t - a.time) / (b.time - a.time);
                Some(SurfaceAttitude {
                    time: t,
                    roll_rad: a.roll_rad + f * (b.roll_rad - a.roll_rad),
                    pitch_rad: a.pitch_rad + f * (b.pitch_rad - a.pitch_rad),
                    yaw_rad: types::wrap_angle(a.yaw_rad + f * types::wrap_angle(b.yaw_rad - a.yaw_rad)),
                })
            }
            (Some(a), _) => Some(a.clone()),
            (None, b) => b.cloned(),
        }
    }

    fn push_boat_truth_any(&mut self, t: Time) {
        self.push(Message::TruthBoat(self.boat.truth(t)));
    }

    /// Removes and returns, in time order, the queued messages no later than `upto`.
    pub fn drain(&mut self, upto: Time) -> Vec<Message> {
        let mut out = Vec::new();
        while self.queue.peek().is_some_and(|p| p.time <= upto) {
            out.push(self.queue.pop().expect("peeked").msg);
        }
        out
    }

    /// Removes and returns every queued message, in time order.
    pub fn drain_all(&mut self) -> Vec<Message> {
        self.drain(f64::INFINITY)
    }

    /// Removes and returns the pictures taken since the last call.
    pub fn take_images(&mut self) -> Vec<ImageRequest> {
        std::mem::take(&mut self.images)
    }

    /// Number of pictures queued and not yet taken by [`Self::take_images`].
    pub fn images_waiting(&self) -> usize {
        self.images.len()
    }

    /// Truth of every ping so far.
    pub fn pings(&self) -> &[PingRecord] {
        &self.pings
    }

    /// Replies the surface unit refused to turn into a fix (missing samples, invalid values).
    pub fn fix_errors(&self) -> u64 {
        self.fix_errors
    }

    /// The compass drift (its error without white noise) at `t`, rad.
    pub fn compass_drift_rad(&self, t: Time) -> f64 {
        self.compass.0.drift_rad(t)
    }

    /// Position of the USBL transceiver at `t`.
    pub fn transceiver_at(&self, t: Time) -> Vector3<f64> {
        let f = self.boat.frame(t);
        f.position + f.rotation() * Vector3::from(self.usbl.config().lever_arm_m)
    }
}

/// The file name of image `index`, relative to the dive folder ([`dive_io::DiveFolder::image_name`]).
pub fn image_file(index: u64) -> String {
    dive_io::DiveFolder::image_name(index)
}
