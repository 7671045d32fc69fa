//! Our messages as Foxglove's well-known messages: which message of ours feeds which Foxglove channel.
//!
//! Key decision: the bridge is a pure translation with a little memory (the boat's last GPS position
//! for its attitude, the last mission state to log only its changes, each camera's last frame for the
//! image rate), fed one message at a time in the order the log receives them. The writer calls it
//! beside every message it stores, so a log that was written to the end, and a live log that was
//! cut, both carry the Foxglove copy of what they hold. A message whose copy would not be a valid
//! Foxglove message (a position that is no place on Earth, a time past 2106) is stored in our channel
//! and has no copy: the copy is a view, our channel stays the record.

use super::geometry::{
    self, BOAT_FRAME, BOAT_TRUTH_FRAME, MAP_FRAME, VEHICLE_FRAME, VEHICLE_TRUTH_FRAME, WORLD_FRAME,
};
use super::schema::{
    COVARIANCE_KNOWN, CameraCalibration, CompressedImage, FoxgloveSchema, FrameTransform, LocationFix, Log,
    LogLevel, PoseInFrame, Timestamp, Vector3,
};
use super::{FoxgloveConfig, topics};
use crate::log::DiveError;
use base64::Engine;
use geo::LocalFrame;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use types::{CameraModel, DiveInfo, Geodetic, Message};

/// One Foxglove message to write.
#[derive(Debug, Clone, PartialEq)]
pub struct FoxgloveMessage {
    /// Its topic.
    pub topic: String,
    /// Its schema.
    pub schema: FoxgloveSchema,
    /// The JSON body.
    pub data: Vec<u8>,
}

/// Translates a dive's messages into Foxglove messages (see the module doc).
pub struct Bridge {
    config: FoxgloveConfig,
    frame: LocalFrame,
    dive_dir: PathBuf,
    log: PathBuf,
    /// Each camera's model, read on its first frame (`camera.toml` for the down camera).
    cameras: BTreeMap<String, Option<CameraModel>>,
    /// The boat's last GPS position in {W}.
    boat_ned: Option<[f64; 3]>,
    /// Dive-clock time of each camera's last frame copied.
    last_frame: BTreeMap<String, f64>,
    /// Unix ns of the last `map` → `world` transform.
    last_root_ns: Option<u64>,
    mission: Option<MissionSeen>,
    leaks: BTreeMap<String, bool>,
}

#[derive(Debug, Clone, PartialEq)]
struct MissionSeen {
    mode: String,
    state: String,
    active: Vec<String>,
    safety_level: u8,
    abort_reason: Option<String>,
}

impl Bridge {
    /// A bridge for the dive in `dive_dir` (image files are named relative to it), whose log is `log`.
    pub fn new(config: FoxgloveConfig, info: &DiveInfo, dive_dir: &Path, log: &Path) -> Bridge {
        Bridge {
            config,
            frame: LocalFrame::new(info.origin),
            dive_dir: dive_dir.to_path_buf(),
            log: log.to_path_buf(),
            cameras: BTreeMap::new(),
            boat_ned: None,
            last_frame: BTreeMap::new(),
            last_root_ns: None,
            mission: None,
            leaks: BTreeMap::new(),
        }
    }

    /// The Foxglove messages of `msg`, stored at `log_time_ns` (Unix ns).
    pub fn translate(&mut self, msg: &Message, log_time_ns: u64) -> Result<Vec<FoxgloveMessage>, DiveError> {
        let mut out = Vec::new();
        let Some(ts) = Timestamp::from_unix_ns(log_time_ns) else {
            return Ok(out);
        };
        // The fixed root transform, once per second of log time, so that a viewer that seeks
        // anywhere finds it close by.
        if self
            .last_root_ns
            .is_none_or(|t| log_time_ns.abs_diff(t) >= 1_000_000_000)
        {
            self.last_root_ns = Some(log_time_ns);
            push(
                &mut out,
                topics::TF,
                FoxgloveSchema::FrameTransform,
                &FrameTransform {
                    timestamp: ts,
                    parent_frame_id: MAP_FRAME.into(),
                    child_frame_id: WORLD_FRAME.into(),
                    translation: Vector3::from([0.0; 3]),
                    rotation: geometry::world_in_map(),
                },
            );
        }
        match msg {
            Message::Gps(g) => {
                let at = Geodetic {
                    latitude_deg: g.latitude_deg,
                    longitude_deg: g.longitude_deg,
                    height_m: g.height_m,
                };
                if on_earth(&at) {
                    // The GPS covariance is already in the NED axes at the fix.
                    let cov = geometry::covariance_enu(&g.covariance, &nalgebra::Matrix3::identity());
                    if let Some(fix) = location_fix(ts, BOAT_FRAME, &at, cov) {
                        push(&mut out, topics::GPS, FoxgloveSchema::LocationFix, &fix);
                    }
                    let ned = self.frame.to_ned(&at);
                    self.boat_ned = ned.iter().all(|v| v.is_finite()).then_some(ned);
                }
            }
            Message::VehicleFix(f) => {
                let at = self.frame.to_geodetic([f.x, f.y, f.z]);
                if on_earth(&at) {
                    let w_to_local = self.frame.rotation_from_ned_at(&at).transpose();
                    let cov = geometry::covariance_enu(&f.covariance, &w_to_local);
                    if let Some(fix) = location_fix(ts, VEHICLE_FRAME, &at, cov) {
                        push(&mut out, topics::VEHICLE_FIX, FoxgloveSchema::LocationFix, &fix);
                    }
                }
            }
            Message::SurfaceAttitude(a) => {
                if let Some(ned) = self.boat_ned {
                    let tf = transform(
                        ts,
                        WORLD_FRAME,
                        BOAT_FRAME,
                        ned,
                        a.roll_rad,
                        a.pitch_rad,
                        a.yaw_rad,
                    );
                    push_finite(&mut out, topics::TF, FoxgloveSchema::FrameTransform, &tf);
                }
            }
            Message::TruthPose(p) | Message::TruthBoat(p) => {
                let child = if matches!(msg, Message::TruthPose(_)) {
                    VEHICLE_TRUTH_FRAME
                } else {
                    BOAT_TRUTH_FRAME
                };
                let tf = transform(ts, WORLD_FRAME, child, [p.x, p.y, p.z], p.roll, p.pitch, p.yaw);
                push_finite(&mut out, topics::TF, FoxgloveSchema::FrameTransform, &tf);
            }
            Message::Control(c) => {
                let [x, y, z, yaw] = c.estimate;
                // The on-line estimate carries position and heading only: roll and pitch drawn level.
                let tf = transform(ts, WORLD_FRAME, VEHICLE_FRAME, [x, y, z], 0.0, 0.0, yaw);
                push_finite(&mut out, topics::TF, FoxgloveSchema::FrameTransform, &tf);
                let pose = PoseInFrame {
                    timestamp: ts,
                    frame_id: WORLD_FRAME.into(),
                    pose: geometry::pose_ned([x, y, z], 0.0, 0.0, yaw),
                };
                push_finite(&mut out, topics::VEHICLE_POSE, FoxgloveSchema::PoseInFrame, &pose);
            }
            Message::Image(ev) => self.image(ev, ts, &mut out)?,
            Message::Mission(m) => {
                let now = MissionSeen {
                    mode: m.mode.clone(),
                    state: m.state.clone(),
                    active: m.active.clone(),
                    safety_level: m.safety_level,
                    abort_reason: m.abort_reason.clone(),
                };
                let before = self.mission.replace(now.clone());
                let mut line = |level, text: String| {
                    push(
                        &mut out,
                        topics::LOG,
                        FoxgloveSchema::Log,
                        &log_line(ts, level, "mission", text),
                    )
                };
                if before
                    .as_ref()
                    .is_none_or(|b| b.mode != now.mode || b.state != now.state)
                {
                    line(
                        LogLevel::Info,
                        format!("mode {}, mission {}", now.mode, now.state),
                    );
                }
                if before.as_ref().is_none_or(|b| b.active != now.active) && !now.active.is_empty() {
                    line(LogLevel::Info, format!("active: {}", now.active.join(", ")));
                }
                for e in &m.events {
                    line(event_level(e), e.clone());
                }
                if before.as_ref().map_or(0, |b| b.safety_level) != now.safety_level {
                    let level = match now.safety_level {
                        0 => LogLevel::Info,
                        1 => LogLevel::Warning,
                        2 => LogLevel::Error,
                        _ => LogLevel::Fatal,
                    };
                    line(level, format!("safety level {}", now.safety_level));
                }
                if let Some(why) = &now.abort_reason
                    && before
                        .as_ref()
                        .is_none_or(|b| b.abort_reason.as_ref() != Some(why))
                {
                    line(LogLevel::Error, format!("mission aborted: {why}"));
                }
            }
            Message::Housing(h) => {
                let was = self.leaks.insert(h.housing.clone(), h.leak).unwrap_or(false);
                if h.leak != was {
                    let (level, text) = if h.leak {
                        (LogLevel::Fatal, format!("water in the {} housing", h.housing))
                    } else {
                        (LogLevel::Info, format!("the {} housing is dry again", h.housing))
                    };
                    push(
                        &mut out,
                        topics::LOG,
                        FoxgloveSchema::Log,
                        &log_line(ts, level, "housing", text),
                    );
                }
            }
            Message::Dvl(_)
            | Message::Depth(_)
            | Message::Heading(_)
            | Message::Altitude(_)
            | Message::Usbl(_)
            | Message::Thrusters(_) => {}
        }
        Ok(out)
    }

    /// A camera frame as JPEG, at most [`FoxgloveConfig::image_rate_hz`] per camera, with the
    /// camera's frame in {V}.
    fn image(
        &mut self,
        ev: &types::ImageEvent,
        ts: Timestamp,
        out: &mut Vec<FoxgloveMessage>,
    ) -> Result<(), DiveError> {
        let rate = self.config.image_rate_hz;
        // 0, negative or NaN: no frames.
        if rate.is_nan() || rate <= 0.0 {
            return Ok(());
        }
        // A frame is due once a period has passed since the last one copied; the small tolerance
        // keeps a camera that fires exactly at the rate from skipping every other frame.
        let due = self
            .last_frame
            .get(&ev.camera)
            .is_none_or(|last| ev.time - last >= 1.0 / rate - 1e-6 || ev.time < *last);
        if !due {
            return Ok(());
        }
        let path = self.dive_dir.join(&ev.file);
        // An event whose picture is not (yet) on disk has no frame: a camera that is switched off in
        // a simulation, or an import without its pictures, still logs its events.
        if !path.is_file() {
            return Ok(());
        }
        let jpeg = encode_jpeg(&path, &self.config).map_err(|reason| DiveError::Image {
            path: self.log.clone(),
            file: path.clone(),
            reason,
        })?;
        self.last_frame.insert(ev.camera.clone(), ev.time);
        let frame = geometry::camera_frame(&ev.camera);
        let model = self.camera(&ev.camera)?;
        if let Some(rotation) = geometry::camera_in_vehicle(&ev.camera) {
            let offset = model.as_ref().map_or([0.0; 3], |m| m.offset_m);
            let tf = FrameTransform {
                timestamp: ts,
                parent_frame_id: VEHICLE_FRAME.into(),
                child_frame_id: frame.clone(),
                translation: Vector3::from(offset),
                rotation,
            };
            push_finite(out, topics::TF, FoxgloveSchema::FrameTransform, &tf);
        }
        // The calibration of the picture as copied (shrunk or not), when the model is of its size.
        if let Some(m) = model.filter(|m| (m.width, m.height) == jpeg.source_size) {
            let cal = calibration(ts, &frame, &m, jpeg.size);
            push_finite(
                out,
                &topics::camera_calibration(&ev.camera),
                FoxgloveSchema::CameraCalibration,
                &cal,
            );
        }
        let img = CompressedImage {
            timestamp: ts,
            frame_id: frame,
            data: base64::engine::general_purpose::STANDARD.encode(&jpeg.bytes),
            format: "jpeg".into(),
        };
        push(
            out,
            &topics::camera(&ev.camera),
            FoxgloveSchema::CompressedImage,
            &img,
        );
        Ok(())
    }

    /// The camera's model: `camera.toml` for the down camera when the dive folder has one (its
    /// centre in {V} and its lens); none otherwise (drawn at {V}'s origin, no calibration).
    fn camera(&mut self, camera: &str) -> Result<Option<CameraModel>, DiveError> {
        if let Some(m) = self.cameras.get(camera) {
            return Ok(m.clone());
        }
        let folder = crate::folder::DiveFolder::new(&self.dive_dir);
        let model = if camera == "down" && folder.camera_toml().is_file() {
            Some(folder.camera()?)
        } else {
            None
        };
        self.cameras.insert(camera.to_string(), model.clone());
        Ok(model)
    }
}

/// A finite latitude within ±90° and a finite longitude and height.
fn on_earth(g: &Geodetic) -> bool {
    g.latitude_deg.is_finite()
        && g.latitude_deg.abs() <= 90.0
        && g.longitude_deg.is_finite()
        && g.height_m.is_finite()
}

/// A fix with its full ENU covariance; `None` when the covariance is not finite.
pub(crate) fn location_fix(
    ts: Timestamp,
    frame: &str,
    at: &Geodetic,
    cov_enu: [f64; 9],
) -> Option<LocationFix> {
    cov_enu.iter().all(|v| v.is_finite()).then(|| LocationFix {
        timestamp: ts,
        frame_id: frame.into(),
        latitude: at.latitude_deg,
        longitude: at.longitude_deg,
        altitude: at.height_m,
        position_covariance: cov_enu,
        position_covariance_type: COVARIANCE_KNOWN,
        heading: None,
        velocity: None,
        color: None,
    })
}

/// The transform of a body at `ned` with ZYX Euler angles, in `parent`.
pub(crate) fn transform(
    ts: Timestamp,
    parent: &str,
    child: &str,
    ned: [f64; 3],
    roll: f64,
    pitch: f64,
    yaw: f64,
) -> FrameTransform {
    let pose = geometry::pose_ned(ned, roll, pitch, yaw);
    FrameTransform {
        timestamp: ts,
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: pose.position,
        rotation: pose.orientation,
    }
}

/// The level of a mission event, by the supervisor's prefixes (`warning: …`, `abort: …`,
/// `emergency: …`); other events (tasks started and ended) are information.
fn event_level(event: &str) -> LogLevel {
    let head = event.split(':').next().unwrap_or("");
    match head {
        "warning" => LogLevel::Warning,
        "abort" | "mission aborted" => LogLevel::Error,
        "emergency" => LogLevel::Fatal,
        _ => LogLevel::Info,
    }
}

fn log_line(ts: Timestamp, level: LogLevel, name: &str, message: String) -> Log {
    Log {
        timestamp: ts,
        level,
        message,
        name: name.into(),
        file: name.into(),
        line: 0,
    }
}

/// `foxglove.CameraCalibration` of `model` for its picture resized to `size`: OpenCV's pinhole and
/// `plumb_bob` distortion (k1, k2, p1, p2, k3), which the model is. Resizing scales the focal
/// lengths, and the principal point about the pixel edges (pixel centres sit at half-integers of the
/// edge-based scale), while the distortion acts on normalised coordinates and does not change.
fn calibration(ts: Timestamp, frame: &str, model: &CameraModel, size: (u32, u32)) -> CameraCalibration {
    let sx = f64::from(size.0) / f64::from(model.width);
    let sy = f64::from(size.1) / f64::from(model.height);
    let (fx, fy) = (model.fx * sx, model.fy * sy);
    let (cx, cy) = ((model.cx + 0.5) * sx - 0.5, (model.cy + 0.5) * sy - 0.5);
    CameraCalibration {
        timestamp: ts,
        frame_id: frame.into(),
        width: size.0,
        height: size.1,
        distortion_model: "plumb_bob".into(),
        d: vec![model.k1, model.k2, model.p1, model.p2, model.k3],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

/// A picture as JPEG.
struct Jpeg {
    bytes: Vec<u8>,
    /// Width and height of the file read, pixels.
    source_size: (u32, u32),
    /// Width and height of the JPEG, pixels.
    size: (u32, u32),
}

/// Reads an image file, shrinks it to the configured longest side, and encodes it as JPEG.
fn encode_jpeg(path: &Path, config: &FoxgloveConfig) -> Result<Jpeg, String> {
    let img = image::ImageReader::open(path)
        .map_err(|e| e.to_string())?
        .with_guessed_format()
        .map_err(|e| e.to_string())?
        .decode()
        .map_err(|e| e.to_string())?;
    let source_size = (img.width(), img.height());
    let side = config.image_max_side_px.max(1);
    let img = if img.width().max(img.height()) > side {
        img.resize(side, side, image::imageops::FilterType::Triangle)
    } else {
        img
    };
    // JPEG holds 8-bit grey or RGB only: 16-bit and alpha pictures are reduced first.
    let img = if img.color().has_color() {
        image::DynamicImage::ImageRgb8(img.to_rgb8())
    } else {
        image::DynamicImage::ImageLuma8(img.to_luma8())
    };
    let mut bytes = Vec::new();
    let encoder =
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, config.jpeg_quality.clamp(1, 100));
    img.write_with_encoder(encoder).map_err(|e| e.to_string())?;
    Ok(Jpeg {
        bytes,
        source_size,
        size: (img.width(), img.height()),
    })
}

fn push<T: Serialize>(out: &mut Vec<FoxgloveMessage>, topic: &str, schema: FoxgloveSchema, msg: &T) {
    out.push(FoxgloveMessage {
        topic: topic.to_string(),
        schema,
        data: serde_json::to_vec(msg).expect("Foxglove messages are plain data"),
    });
}

/// Pushes `msg` unless a number in it is not finite (serde_json would write it as `null`).
fn push_finite<T: Serialize>(out: &mut Vec<FoxgloveMessage>, topic: &str, schema: FoxgloveSchema, msg: &T) {
    let value = serde_json::to_value(msg).expect("Foxglove messages are plain data");
    if all_numbers_finite(&value) {
        push(out, topic, schema, msg);
    }
}

fn all_numbers_finite(v: &serde_json::Value) -> bool {
    match v {
        serde_json::Value::Null => false,
        serde_json::Value::Array(a) => a.iter().all(all_numbers_finite),
        serde_json::Value::Object(o) => o.values().all(all_numbers_finite),
        _ => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_calibration_shrunk_by_half_keeps_the_principal_point_on_the_same_scene_point() {
        let m = CameraModel {
            width: 768,
            height: 576,
            fx: 800.0,
            fy: 810.0,
            cx: 383.5,
            cy: 287.5,
            k1: -0.2,
            ..CameraModel::default()
        };
        let ts = Timestamp { sec: 1, nsec: 0 };
        let c = calibration(ts, "camera_down", &m, (384, 288));
        assert_eq!((c.width, c.height), (384, 288));
        assert_eq!((c.k[0], c.k[4]), (400.0, 405.0));
        // The centre of a 768-wide image (383.5) is the centre of the 384-wide one (191.5).
        assert_eq!((c.k[2], c.k[5]), (191.5, 143.5));
        assert_eq!(c.d[0], -0.2);
        assert_eq!(&c.p[..4], &[400.0, 0.0, 191.5, 0.0]);
    }
}
