//! `nav.mcap`: the navigated trajectory in Foxglove's terms, beside `nav.csv`.
//!
//! Each track (`filtered`, `smoothed`) gets a `foxglove.LocationFix` channel (WGS84, the 3σ ellipse
//! from its ENU covariance, heading and velocity: the Map panel), a `foxglove.PoseInFrame` channel and
//! its own frame `vehicle_<track>` in the frame tree (the 3D panel), on the dive's clock, so that it
//! lines up with `log.mcap` when both are opened together. The file is built in memory and written
//! under a temporary name, renamed when complete: a navigation killed half-way leaves no `nav.mcap`
//! that looks whole.

use super::bridge::{self, FoxgloveMessage};
use super::geometry::{self, MAP_FRAME, WORLD_FRAME};
use super::schema::{Color, FoxgloveSchema, FrameTransform, PoseInFrame, Timestamp, Vector3};
use super::{Channels, topics};
use crate::log::{DiveError, PROFILE};
use geo::LocalFrame;
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use types::{Cov3, DiveInfo};

/// One estimate of a navigated track.
#[derive(Debug, Clone, PartialEq)]
pub struct NavPoint {
    /// Dive-clock time, s.
    pub time: f64,
    /// Position in {W} (north, east, down), m.
    pub ned: [f64; 3],
    /// Heading, rad, clockwise from north.
    pub yaw_rad: f64,
    /// Covariance of the position in {W}, m².
    pub covariance: Cov3,
    /// Velocity in {W} (north, east, down), m/s.
    pub velocity_ned: [f64; 3],
}

/// A named track of [`NavPoint`]s (`filtered`, `smoothed`).
#[derive(Debug, Clone, Copy)]
pub struct NavTrack<'a> {
    /// Its name: topics `/foxglove/nav/<name>/…`, frame `vehicle_<name>`.
    pub name: &'a str,
    /// Its estimates, in any order.
    pub points: &'a [NavPoint],
}

/// What [`write_nav_log`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct NavLogSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Points skipped because their time, position or covariance is not finite or out of range.
    pub skipped: u64,
    /// Size of the file, bytes.
    pub bytes: u64,
}

/// Map-panel colours of the tracks, by name; others are drawn in Foxglove's default.
fn track_color(name: &str) -> Option<Color> {
    let (r, g, b) = match name {
        "filtered" => (1.0, 0.55, 0.0),
        "smoothed" => (0.1, 0.45, 1.0),
        _ => return None,
    };
    Some(Color { r, g, b, a: 1.0 })
}

/// Writes `path` (normally `DIVE/nav.mcap`) with the tracks of the dive of `info`.
pub fn write_nav_log(path: &Path, info: &DiveInfo, tracks: &[NavTrack]) -> Result<NavLogSummary, DiveError> {
    let frame = LocalFrame::try_new(info.origin).map_err(|e| DiveError::InvalidInfo {
        path: path.to_path_buf(),
        field: "origin",
        reason: e.to_string(),
    })?;
    let start_ns = (info.start_unix_s * 1e9).round() as i128;
    let mut skipped = 0u64;
    // (log time, track index, point index): the file in time order, tracks interleaved.
    let mut messages: Vec<(u64, usize, usize, FoxgloveMessage)> = Vec::new();
    for (ti, track) in tracks.iter().enumerate() {
        for (pi, p) in track.points.iter().enumerate() {
            let ns = u64::try_from(start_ns + (p.time * 1e9).round() as i128).ok();
            match ns.and_then(|ns| Some((ns, point_messages(track.name, p, &frame, ns)?))) {
                Some((ns, msgs)) => messages.extend(msgs.into_iter().map(|m| (ns, ti, pi, m))),
                None => skipped += 1,
            }
        }
    }
    messages.sort_by_key(|(ns, ti, pi, _)| (*ns, *ti, *pi));

    let mut bytes = Cursor::new(Vec::new());
    let err = |source| DiveError::Mcap {
        path: path.to_path_buf(),
        source,
    };
    let mut mcap = mcap::WriteOptions::new()
        .profile(PROFILE)
        .compression(None)
        .create(&mut bytes)
        .map_err(err)?;
    let info_json = serde_json::to_string(info).map_err(|e| DiveError::InvalidInfo {
        path: path.to_path_buf(),
        field: "(all)",
        reason: e.to_string(),
    })?;
    mcap.write_metadata(&mcap::records::Metadata {
        name: "inspecsub.nav".into(),
        metadata: BTreeMap::from([
            ("dive_info".to_string(), info_json),
            (
                "tracks".to_string(),
                tracks.iter().map(|t| t.name).collect::<Vec<_>>().join(","),
            ),
        ]),
    })
    .map_err(err)?;
    let mut channels = Channels::default();
    // The fixed root transform once per second of the trajectory, as in `log.mcap`.
    let mut last_root: Option<u64> = None;
    for (ns, _, _, m) in &messages {
        if last_root.is_none_or(|t| ns.abs_diff(t) >= 1_000_000_000)
            && let Some(ts) = Timestamp::from_unix_ns(*ns)
        {
            last_root = Some(*ns);
            let root = FrameTransform {
                timestamp: ts,
                parent_frame_id: MAP_FRAME.into(),
                child_frame_id: WORLD_FRAME.into(),
                translation: Vector3::from([0.0; 3]),
                rotation: geometry::world_in_map(),
            };
            let msg = FoxgloveMessage {
                topic: topics::TF.into(),
                schema: FoxgloveSchema::FrameTransform,
                data: json(&root),
            };
            channels.write(&mut mcap, &msg, *ns, path)?;
        }
        channels.write(&mut mcap, m, *ns, path)?;
    }
    mcap.finish().map_err(err)?;
    drop(mcap);
    let bytes = bytes.into_inner();
    crate::folder::write_atomic(path, &bytes)?;
    Ok(NavLogSummary {
        path: path.to_path_buf(),
        counts: channels.counts(),
        skipped,
        bytes: bytes.len() as u64,
    })
}

/// The fix, pose and transform of one point; `None` when any of them would not be finite.
fn point_messages(track: &str, p: &NavPoint, frame: &LocalFrame, ns: u64) -> Option<Vec<FoxgloveMessage>> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(&p.ned)
        || !finite(&p.velocity_ned)
        || !p.yaw_rad.is_finite()
        || !finite(p.covariance.as_flattened())
    {
        return None;
    }
    let ts = Timestamp::from_unix_ns(ns)?;
    let at = frame.to_geodetic(p.ned);
    if !(at.latitude_deg.abs() <= 90.0 && at.longitude_deg.is_finite() && at.height_m.is_finite()) {
        return None;
    }
    let w_to_local = frame.rotation_from_ned_at(&at).transpose();
    let cov = geometry::covariance_enu(&p.covariance, &w_to_local);
    let child = geometry::nav_frame(track);
    let mut fix = bridge::location_fix(ts, &child, &at, cov)?;
    fix.heading = Some(p.yaw_rad.rem_euclid(std::f64::consts::TAU));
    let v = w_to_local * nalgebra::Vector3::from(p.velocity_ned);
    fix.velocity = Some(Vector3 {
        x: v[1],
        y: v[0],
        z: -v[2],
    });
    fix.color = track_color(track);
    let pose = PoseInFrame {
        timestamp: ts,
        frame_id: WORLD_FRAME.into(),
        pose: geometry::pose_ned(p.ned, 0.0, 0.0, p.yaw_rad),
    };
    let tf = bridge::transform(ts, WORLD_FRAME, &child, p.ned, 0.0, 0.0, p.yaw_rad);
    Some(vec![
        FoxgloveMessage {
            topic: topics::nav_fix(track),
            schema: FoxgloveSchema::LocationFix,
            data: json(&fix),
        },
        FoxgloveMessage {
            topic: topics::nav_pose(track),
            schema: FoxgloveSchema::PoseInFrame,
            data: json(&pose),
        },
        FoxgloveMessage {
            topic: topics::TF.into(),
            schema: FoxgloveSchema::FrameTransform,
            data: json(&tf),
        },
    ])
}

fn json<T: serde::Serialize>(msg: &T) -> Vec<u8> {
    serde_json::to_vec(msg).expect("Foxglove messages are plain data")
}
