//! Foxglove's well-known channels beside ours, so that Foxglove's Map, Image, 3D and Log panels show a
//! dive as it is (`docs/foxglove.md` says which channel feeds which panel).
//!
//! Key decision: the copies are JSON with the `jsonschema` schema encoding, Foxglove's own JSON form
//! of its schemas (schema names `foxglove.*`, `{sec, nsec}` timestamps, bytes as base64). The rest of
//! the log is JSON already, so the copies need serde only: no protobuf code generator, no C library,
//! and the log stays readable by anything that reads JSON. The price is size (base64 images are a
//! third larger than their bytes), which the image rate bounds ([`FoxgloveConfig`]).
//!
//! - [`schema`]: the messages and their JSON Schemas;
//! - [`geometry`]: the frame tree, quaternions, ENU covariances;
//! - [`bridge`]: which message of ours becomes which Foxglove message;
//! - [`nav_log`]: `nav.mcap`, the navigated trajectory in Foxglove's terms.
//!
//! Our channels are unchanged: the copies are extra channels (ids from [`FIRST_CHANNEL_ID`]) that
//! [`crate::DiveReader`] lists as channels it does not decode.

pub mod bridge;
pub mod geometry;
pub mod nav_log;
pub mod schema;

use super::{DiveError, SCHEMA_ENCODING};
use schema::FoxgloveSchema;
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::Path;

pub use bridge::{Bridge, FoxgloveMessage};
pub use nav_log::{NavLogSummary, NavPoint, NavTrack, write_nav_log};

/// The topics of the Foxglove channels.
pub mod topics {
    /// `foxglove.LocationFix` of the surface unit's GPS.
    pub const GPS: &str = "/foxglove/gps";
    /// `foxglove.LocationFix` of the absolute vehicle fixes (USBL through the surface unit).
    pub const VEHICLE_FIX: &str = "/foxglove/vehicle_fix";
    /// `foxglove.FrameTransform` of every frame: map → world → vehicle, boat, camera.
    pub const TF: &str = "/foxglove/tf";
    /// `foxglove.PoseInFrame` of the vehicle's on-line estimate.
    pub const VEHICLE_POSE: &str = "/foxglove/vehicle_pose";
    /// `foxglove.Log` of mission steps, events, alarms and leaks.
    pub const LOG: &str = "/foxglove/log";

    /// `foxglove.LocationFix` of navigated track `track` in `nav.mcap` (`/foxglove/nav/smoothed/fix`).
    pub fn nav_fix(track: &str) -> String {
        format!("/foxglove/nav/{track}/fix")
    }

    /// `foxglove.PoseInFrame` of navigated track `track` in `nav.mcap`.
    pub fn nav_pose(track: &str) -> String {
        format!("/foxglove/nav/{track}/pose")
    }

    /// `foxglove.CompressedImage` of camera `camera` (`/foxglove/camera/down`).
    pub fn camera(camera: &str) -> String {
        format!("/foxglove/camera/{camera}")
    }

    /// `foxglove.CameraCalibration` of camera `camera` (`/foxglove/camera/down/calibration`).
    pub fn camera_calibration(camera: &str) -> String {
        format!("/foxglove/camera/{camera}/calibration")
    }
}

/// The first MCAP channel id of the Foxglove channels; ours are numbered from 1 and stay below it.
pub const FIRST_CHANNEL_ID: u16 = 1000;

/// Message encoding of the Foxglove channels.
pub const MESSAGE_ENCODING: &str = "json";

/// How the Foxglove channels of a dive log are written.
#[derive(Debug, Clone, PartialEq)]
pub struct FoxgloveConfig {
    /// Write the Foxglove channels at all.
    pub enabled: bool,
    /// Camera frames copied as JPEG, per camera, Hz; 0 copies none. Default 1 Hz: the Image panel
    /// follows the dive, and a 768×576 frame (~50 kB as JPEG) per second keeps the log within a
    /// few times its size without pictures. Every picture stays in `images/`.
    pub image_rate_hz: f64,
    /// Longest side of a copied frame, pixels; larger pictures are shrunk. Default 1024.
    pub image_max_side_px: u32,
    /// JPEG quality, 1 to 100. Default 80.
    pub jpeg_quality: u8,
}

impl Default for FoxgloveConfig {
    fn default() -> Self {
        FoxgloveConfig {
            enabled: true,
            image_rate_hz: 1.0,
            image_max_side_px: 1024,
            jpeg_quality: 80,
        }
    }
}

/// The Foxglove channels of one MCAP file: schemas and channels registered on first use, each in a
/// chunk of its own (as our channels are), so that damage to a chunk of messages never takes a
/// definition with it.
#[derive(Debug, Default)]
pub struct Channels {
    schemas: BTreeMap<FoxgloveSchema, u16>,
    topics: BTreeMap<String, Slot>,
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    id: u16,
    sequence: u32,
    count: u64,
}

impl Channels {
    /// Writes `msg` at `log_time_ns` into `mcap`, defining its channel first if needed.
    pub fn write<W: Write + Seek>(
        &mut self,
        mcap: &mut mcap::Writer<W>,
        msg: &FoxgloveMessage,
        log_time_ns: u64,
        log: &Path,
    ) -> Result<(), DiveError> {
        let err = |source| DiveError::Mcap {
            path: log.to_path_buf(),
            source,
        };
        if !self.topics.contains_key(&msg.topic) {
            let next = FIRST_CHANNEL_ID as usize + self.topics.len();
            let id = u16::try_from(next).map_err(|_| DiveError::Encode {
                path: log.to_path_buf(),
                channel: "foxglove",
                reason: format!("more than {} Foxglove topics", u16::MAX - FIRST_CHANNEL_ID),
            })?;
            mcap.flush().map_err(err)?;
            let schema_id = match self.schemas.get(&msg.schema) {
                Some(id) => *id,
                None => {
                    let data =
                        serde_json::to_vec(&msg.schema.json_schema()).expect("a JSON value serialises");
                    let id = mcap
                        .add_schema(msg.schema.name(), SCHEMA_ENCODING, &data)
                        .map_err(err)?;
                    self.schemas.insert(msg.schema, id);
                    id
                }
            };
            mcap.add_channel_with_id(id, schema_id, &msg.topic, MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(err)?;
            mcap.flush().map_err(err)?;
            self.topics.insert(
                msg.topic.clone(),
                Slot {
                    id,
                    sequence: 0,
                    count: 0,
                },
            );
        }
        let slot = self.topics.get_mut(&msg.topic).expect("just defined");
        let header = mcap::records::MessageHeader {
            channel_id: slot.id,
            sequence: slot.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        mcap.write_to_known_channel(&header, &msg.data).map_err(err)?;
        slot.sequence = slot.sequence.wrapping_add(1);
        slot.count += 1;
        Ok(())
    }

    /// Messages written per topic.
    pub fn counts(&self) -> BTreeMap<String, u64> {
        self.topics.iter().map(|(t, s)| (t.clone(), s.count)).collect()
    }
}
