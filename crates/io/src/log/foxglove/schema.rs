//! Foxglove's well-known messages as serde structs, and the JSON Schema each channel carries.
//!
//! Field names, nesting and enum values are Foxglove's (`foxglove.LocationFix`, `foxglove.CompressedImage`,
//! `foxglove.FrameTransform`, `foxglove.PoseInFrame`, `foxglove.Log`): Foxglove picks its panels by the
//! schema name, and its JSON decoder reads the schema for two things only, which the schemas here carry
//! as Foxglove publishes them: an object titled `time` is a `{sec, nsec}` timestamp, and a string with
//! `contentEncoding: base64` is a bytes field. `tests/foxglove_schemas.rs` checks every message and every
//! schema against Foxglove's own definitions (the `foxglove-schemas-protobuf` package), not against
//! this file.

use serde::Serialize;
use serde_json::{Value, json};

/// A Foxglove timestamp: Unix seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Timestamp {
    /// Whole seconds since 1970-01-01 UTC.
    pub sec: u32,
    /// Nanoseconds within the second, 0 to 999 999 999.
    pub nsec: u32,
}

impl Timestamp {
    /// The timestamp of an MCAP log time (Unix nanoseconds); `None` past 2106, where `sec` overflows.
    pub fn from_unix_ns(ns: u64) -> Option<Timestamp> {
        Some(Timestamp {
            sec: u32::try_from(ns / 1_000_000_000).ok()?,
            nsec: (ns % 1_000_000_000) as u32,
        })
    }
}

/// `foxglove.Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Vector3 { x, y, z }
    }
}

/// `foxglove.Quaternion` (x, y, z, w; unit length).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Position in the frame, m.
    pub position: Vector3,
    /// Orientation in the frame.
    pub orientation: Quaternion,
}

/// `foxglove.Color` (each component 0 to 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha.
    pub a: f64,
}

/// `foxglove.PositionCovarianceType.KNOWN`: the full covariance is given.
pub const COVARIANCE_KNOWN: u8 = 3;

/// `foxglove.LocationFix`: a WGS84 position; the Map panel draws it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocationFix {
    /// Time of the fix.
    pub timestamp: Timestamp,
    /// Frame of the sensor; the position is that of the frame's origin.
    pub frame_id: String,
    /// Latitude, degrees.
    pub latitude: f64,
    /// Longitude, degrees.
    pub longitude: f64,
    /// Height above the WGS84 ellipsoid, m.
    pub altitude: f64,
    /// Covariance of (east, north, up) on the tangent plane at the position, m², row-major.
    pub position_covariance: [f64; 9],
    /// `foxglove.PositionCovarianceType` (0 unknown, 1 approximated, 2 diagonal known, 3 known).
    pub position_covariance_type: u8,
    /// Heading, rad, clockwise from north, when known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heading: Option<f64>,
    /// Velocity in local east-north-up, m/s, when known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vector3>,
    /// Colour the Map panel draws the fix in.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub color: Option<Color>,
}

/// `foxglove.CompressedImage`: an encoded picture; the Image panel shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompressedImage {
    /// Time of mid-exposure.
    pub timestamp: Timestamp,
    /// The camera's frame (optical: x right, y down, z along the axis).
    pub frame_id: String,
    /// The encoded bytes, base64 (Foxglove's JSON form of a bytes field).
    pub data: String,
    /// `jpeg`, `png`, `webp` or `avif`.
    pub format: String,
}

/// `foxglove.CameraCalibration`: a pinhole camera's intrinsics; the 3D panel projects the camera's
/// images into the scene with it, the Image panel can undistort.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraCalibration {
    /// Time of the calibration (that of the frame it goes with).
    pub timestamp: Timestamp,
    /// The camera's optical frame.
    pub frame_id: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// `plumb_bob` (OpenCV's k1, k2, p1, p2, k3) or `rational_polynomial`.
    pub distortion_model: String,
    /// Distortion coefficients in the model's order.
    #[serde(rename = "D")]
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major 3×3 (fx, cx, fy, cy in pixels).
    #[serde(rename = "K")]
    pub k: [f64; 9],
    /// Rectification rotation, row-major 3×3 (identity: a single camera).
    #[serde(rename = "R")]
    pub r: [f64; 9],
    /// Projection matrix, row-major 3×4.
    #[serde(rename = "P")]
    pub p: [f64; 12],
}

/// `foxglove.FrameTransform`: the pose of a child frame in its parent; the 3D panel builds its frame
/// tree from these.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameTransform {
    /// Time the transform holds at.
    pub timestamp: Timestamp,
    /// The parent frame.
    pub parent_frame_id: String,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's origin in the parent, m.
    pub translation: Vector3,
    /// The rotation taking child-frame vectors into the parent frame.
    pub rotation: Quaternion,
}

/// `foxglove.PoseInFrame`: one pose in a frame; the 3D panel draws it as an arrow.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseInFrame {
    /// Time of the pose.
    pub timestamp: Timestamp,
    /// The frame the pose is in.
    pub frame_id: String,
    /// The pose.
    pub pose: Pose,
}

/// `foxglove.Log.Level`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogLevel {
    /// 2.
    Info,
    /// 3.
    Warning,
    /// 4.
    Error,
    /// 5.
    Fatal,
}

impl Serialize for LogLevel {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(match self {
            LogLevel::Info => 2,
            LogLevel::Warning => 3,
            LogLevel::Error => 4,
            LogLevel::Fatal => 5,
        })
    }
}

/// `foxglove.Log`: a line of text; the Log panel lists them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Log {
    /// Time of the event.
    pub timestamp: Timestamp,
    /// Severity.
    pub level: LogLevel,
    /// The text.
    pub message: String,
    /// The process or node that logged it (here: the channel it comes from).
    pub name: String,
    /// Source file (the log channel's name: no source file produced these lines).
    pub file: String,
    /// Source line (0: none).
    pub line: u32,
}

/// The Foxglove schemas this crate writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FoxgloveSchema {
    /// `foxglove.LocationFix`.
    LocationFix,
    /// `foxglove.CompressedImage`.
    CompressedImage,
    /// `foxglove.CameraCalibration`.
    CameraCalibration,
    /// `foxglove.FrameTransform`.
    FrameTransform,
    /// `foxglove.PoseInFrame`.
    PoseInFrame,
    /// `foxglove.Log`.
    Log,
}

impl FoxgloveSchema {
    /// The schema name Foxglove recognises.
    pub fn name(self) -> &'static str {
        match self {
            FoxgloveSchema::LocationFix => "foxglove.LocationFix",
            FoxgloveSchema::CompressedImage => "foxglove.CompressedImage",
            FoxgloveSchema::CameraCalibration => "foxglove.CameraCalibration",
            FoxgloveSchema::FrameTransform => "foxglove.FrameTransform",
            FoxgloveSchema::PoseInFrame => "foxglove.PoseInFrame",
            FoxgloveSchema::Log => "foxglove.Log",
        }
    }

    /// The JSON Schema document of the schema (every field Foxglove defines, optional ones included).
    pub fn json_schema(self) -> Value {
        let (description, properties, required): (&str, Value, &[&str]) = match self {
            FoxgloveSchema::LocationFix => (
                "A navigation satellite fix for any Global Navigation Satellite System",
                json!({
                    "timestamp": time("Timestamp of the message"),
                    "frame_id": string("Frame for the sensor. Latitude and longitude readings are at the origin of the frame."),
                    "latitude": number("Latitude in degrees"),
                    "longitude": number("Longitude in degrees"),
                    "altitude": number("Altitude in meters"),
                    "position_covariance": {
                        "type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9,
                        "description": "Position covariance (m^2) on the tangent plane through the position, East, North and Up (ENU), row-major"
                    },
                    "position_covariance_type": {
                        "title": "foxglove.PositionCovarianceType",
                        "description": "How the position covariance is known",
                        "oneOf": [
                            {"title": "UNKNOWN", "const": 0},
                            {"title": "APPROXIMATED", "const": 1},
                            {"title": "DIAGONAL_KNOWN", "const": 2},
                            {"title": "KNOWN", "const": 3}
                        ]
                    },
                    "heading": number("Heading (yaw angle), in radians, measured clockwise from north"),
                    "velocity": vector3("Velocity in local East-North-Up (ENU) frame in m/s"),
                    "color": {
                        "title": "foxglove.Color", "description": "Color used to visualize the location",
                        "type": "object",
                        "properties": {"r": number("Red, 0 to 1"), "g": number("Green, 0 to 1"), "b": number("Blue, 0 to 1"), "a": number("Alpha, 0 to 1")},
                        "required": ["r", "g", "b", "a"]
                    },
                    "metadata": {
                        "type": "array",
                        "items": {
                            "title": "foxglove.KeyValuePair", "type": "object",
                            "properties": {"key": string("Key"), "value": string("Value")},
                            "required": ["key", "value"]
                        },
                        "description": "Additional metadata of the fix"
                    }
                }),
                &[
                    "timestamp",
                    "frame_id",
                    "latitude",
                    "longitude",
                    "altitude",
                    "position_covariance",
                    "position_covariance_type",
                ],
            ),
            FoxgloveSchema::CompressedImage => (
                "A compressed image",
                json!({
                    "timestamp": time("Timestamp of image"),
                    "frame_id": string("Frame of reference for the image. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image."),
                    "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
                    "format": string("Image format: jpeg, png, webp or avif")
                }),
                &["timestamp", "frame_id", "data", "format"],
            ),
            FoxgloveSchema::CameraCalibration => (
                "Camera calibration parameters",
                json!({
                    "timestamp": time("Timestamp of calibration data"),
                    "frame_id": string("Frame of reference for the camera. The origin of the frame is the optical center of the camera. +x points to the right in the image, +y points down, and +z points into the plane of the image."),
                    "width": {"type": "integer", "minimum": 0, "description": "Image width"},
                    "height": {"type": "integer", "minimum": 0, "description": "Image height"},
                    "distortion_model": string("Name of distortion model: plumb_bob, rational_polynomial or kannala_brandt"),
                    "D": numbers(None, "Distortion parameters"),
                    "K": numbers(Some(9), "Intrinsic camera matrix (3x3 row-major matrix)"),
                    "R": numbers(Some(9), "Rectification matrix (3x3 row-major matrix)"),
                    "P": numbers(Some(12), "Projection/camera matrix (3x4 row-major matrix)")
                }),
                &[
                    "timestamp",
                    "frame_id",
                    "width",
                    "height",
                    "distortion_model",
                    "D",
                    "K",
                    "R",
                    "P",
                ],
            ),
            FoxgloveSchema::FrameTransform => (
                "A transform between two reference frames in 3D space",
                json!({
                    "timestamp": time("Timestamp of transform"),
                    "parent_frame_id": string("Name of the parent frame"),
                    "child_frame_id": string("Name of the child frame"),
                    "translation": vector3("Translation component of the transform"),
                    "rotation": quaternion("Rotation component of the transform")
                }),
                &[
                    "timestamp",
                    "parent_frame_id",
                    "child_frame_id",
                    "translation",
                    "rotation",
                ],
            ),
            FoxgloveSchema::PoseInFrame => (
                "A timestamped pose for an object or reference frame in 3D space",
                json!({
                    "timestamp": time("Timestamp of pose"),
                    "frame_id": string("Frame of reference for pose position and orientation"),
                    "pose": {
                        "title": "foxglove.Pose", "description": "Pose in 3D space", "type": "object",
                        "properties": {
                            "position": vector3("Point denoting position in 3D space"),
                            "orientation": quaternion("Quaternion denoting orientation in 3D space")
                        },
                        "required": ["position", "orientation"]
                    }
                }),
                &["timestamp", "frame_id", "pose"],
            ),
            FoxgloveSchema::Log => (
                "A log message",
                json!({
                    "timestamp": time("Timestamp of log message"),
                    "level": {
                        "title": "foxglove.LogLevel",
                        "description": "Log level",
                        "oneOf": [
                            {"title": "UNKNOWN", "const": 0},
                            {"title": "DEBUG", "const": 1},
                            {"title": "INFO", "const": 2},
                            {"title": "WARNING", "const": 3},
                            {"title": "ERROR", "const": 4},
                            {"title": "FATAL", "const": 5}
                        ]
                    },
                    "message": string("Log message"),
                    "name": string("Process or node name"),
                    "file": string("Filename"),
                    "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}
                }),
                &["timestamp", "level", "message", "name", "file", "line"],
            ),
        };
        json!({
            "title": self.name(),
            "description": description,
            "type": "object",
            "properties": properties,
            "required": required,
        })
    }
}

fn time(description: &str) -> Value {
    // Foxglove's JSON decoder knows a timestamp by this title.
    json!({
        "type": "object", "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "description": description
    })
}

fn string(description: &str) -> Value {
    json!({"type": "string", "description": description})
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn numbers(len: Option<usize>, description: &str) -> Value {
    let mut v = json!({"type": "array", "items": {"type": "number"}, "description": description});
    if let Some(n) = len {
        v["minItems"] = json!(n);
        v["maxItems"] = json!(n);
    }
    v
}

fn vector3(description: &str) -> Value {
    json!({
        "title": "foxglove.Vector3", "description": description, "type": "object",
        "properties": {"x": number("x coordinate length"), "y": number("y coordinate length"), "z": number("z coordinate length")},
        "required": ["x", "y", "z"]
    })
}

fn quaternion(description: &str) -> Value {
    json!({
        "title": "foxglove.Quaternion", "description": description, "type": "object",
        "properties": {"x": number("x value"), "y": number("y value"), "z": number("z value"), "w": number("w value")},
        "required": ["x", "y", "z", "w"]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timestamp_splits_nanoseconds_and_refuses_what_does_not_fit() {
        let t = Timestamp::from_unix_ns(1_338_465_600_123_456_789).unwrap();
        assert_eq!((t.sec, t.nsec), (1_338_465_600, 123_456_789));
        assert!(Timestamp::from_unix_ns(u64::MAX).is_none());
    }

    #[test]
    fn every_serialised_field_is_in_the_schema() {
        let t = Timestamp { sec: 1, nsec: 2 };
        let fix = LocationFix {
            timestamp: t,
            frame_id: "vehicle".into(),
            latitude: 41.0,
            longitude: 0.1,
            altitude: -3.0,
            position_covariance: [0.0; 9],
            position_covariance_type: COVARIANCE_KNOWN,
            heading: Some(0.5),
            velocity: Some([0.1, 0.2, 0.0].into()),
            color: Some(Color {
                r: 1.0,
                g: 0.0,
                b: 0.0,
                a: 1.0,
            }),
        };
        let body = serde_json::to_value(&fix).unwrap();
        let schema = FoxgloveSchema::LocationFix.json_schema();
        for key in body.as_object().unwrap().keys() {
            assert!(schema["properties"].get(key).is_some(), "{key}");
        }
        let log = Log {
            timestamp: t,
            level: LogLevel::Error,
            message: "abort".into(),
            name: "mission".into(),
            file: "mission".into(),
            line: 0,
        };
        let body = serde_json::to_value(&log).unwrap();
        assert_eq!(body["level"], 4);
        let schema = FoxgloveSchema::Log.json_schema();
        for key in body.as_object().unwrap().keys() {
            assert!(schema["properties"].get(key).is_some(), "{key}");
        }
    }
}
