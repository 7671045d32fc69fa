//! The messages every part exchanges. Each has a `time` on the dive clock; angles in radians, SI units.
//! [`Message`] names the log channel of each.

use crate::{Cov3, Time};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A value whose numbers can be checked for NaN / infinity before they enter the system.
trait FiniteField {
    fn all_finite(&self) -> bool;
}
impl FiniteField for f64 {
    fn all_finite(&self) -> bool {
        self.is_finite()
    }
}
impl<T: FiniteField, const N: usize> FiniteField for [T; N] {
    fn all_finite(&self) -> bool {
        self.iter().all(FiniteField::all_finite)
    }
}
impl<T: FiniteField> FiniteField for Vec<T> {
    fn all_finite(&self) -> bool {
        self.iter().all(FiniteField::all_finite)
    }
}
impl<T: FiniteField> FiniteField for Option<T> {
    fn all_finite(&self) -> bool {
        self.as_ref().is_none_or(FiniteField::all_finite)
    }
}
macro_rules! always_finite {
    ($($t:ty),*) => { $(impl FiniteField for $t { fn all_finite(&self) -> bool { true } })* };
}
always_finite!(bool, String, u8, u16, u32, u64, i32, i64);

/// A message field that is NaN or infinite.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("channel `{channel}`: field `{field}` is not a finite number")]
pub struct NonFinite {
    /// The channel of the message.
    pub channel: &'static str,
    /// The offending field.
    pub field: &'static str,
}

/// Defines the [`Message`] enum: one variant per log channel, with its channel name.
macro_rules! messages {
    ($( $(#[$doc:meta])* $variant:ident($ty:ident) = $channel:literal { $($field:ident),* $(,)? } ),* $(,)?) => {
        /// Any message of the system; the variant fixes the log channel.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "channel", content = "message", rename_all = "snake_case")]
        pub enum Message {
            $( $(#[$doc])* $variant($ty), )*
        }

        impl Message {
            /// Every channel name, in declaration order.
            pub const CHANNELS: &'static [&'static str] = &[$($channel),*];

            /// The log channel this message belongs to.
            pub fn channel(&self) -> &'static str {
                match self { $( Message::$variant(_) => $channel, )* }
            }

            /// The dive-clock time the measurement refers to.
            pub fn time(&self) -> Time {
                match self { $( Message::$variant(m) => m.time, )* }
            }

            /// The time, for the edge that converts a device clock into the dive clock.
            pub fn time_mut(&mut self) -> &mut Time {
                match self { $( Message::$variant(m) => &mut m.time, )* }
            }

            /// Rejects NaN and infinite values, naming the field.
            pub fn check_finite(&self) -> Result<(), NonFinite> {
                match self {
                    $( Message::$variant(m) => {
                        $( if !FiniteField::all_finite(&m.$field) {
                            return Err(NonFinite { channel: $channel, field: stringify!($field) });
                        } )*
                        Ok(())
                    } )*
                }
            }

            /// Serialises the inner message (without the channel tag) as JSON.
            pub fn to_json(&self) -> serde_json_value::Result {
                match self { $( Message::$variant(m) => serde_json_value::to(m), )* }
            }

            /// The JSON Schema of a channel's messages, for viewers such as Foxglove.
            pub fn json_schema(channel: &str) -> Option<schemars::Schema> {
                match channel {
                    $( $channel => Some(schemars::schema_for!($ty)), )*
                    _ => None,
                }
            }

            /// The schema name of a channel's messages.
            pub fn schema_name(channel: &str) -> Option<&'static str> {
                match channel {
                    $( $channel => Some(concat!("inspecsub.", stringify!($ty))), )*
                    _ => None,
                }
            }

            /// Parses the inner message of `channel` from JSON bytes.
            pub fn from_json(channel: &str, bytes: &[u8]) -> Result<Message, FromJsonError> {
                match channel {
                    $( $channel => serde_json_value::from::<$ty>(bytes).map(Message::$variant), )*
                    other => Err(FromJsonError::UnknownChannel(other.to_string())),
                }
            }
        }
    };
}

/// Why a message could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum FromJsonError {
    /// The channel is not one of [`Message::CHANNELS`].
    #[error("unknown channel `{0}`")]
    UnknownChannel(String),
    /// The bytes are not a valid message of the channel.
    #[error("{0}")]
    Invalid(String),
}

mod serde_json_value {
    use super::FromJsonError;
    pub type Result = std::result::Result<Vec<u8>, serde_json::Error>;
    pub fn to<T: serde::Serialize>(m: &T) -> Result {
        serde_json::to_vec(m)
    }
    pub fn from<T: serde::de::DeserializeOwned>(b: &[u8]) -> std::result::Result<T, FromJsonError> {
        serde_json::from_slice(b).map_err(|e| FromJsonError::Invalid(e.to_string()))
    }
}

messages! {
    /// Doppler velocity log.
    Dvl(DvlVelocity) = "dvl" { time, u, v, w, covariance, beam_range_m },
    /// Pressure depth.
    Depth(Depth) = "depth" { time, depth_m, variance_m2 },
    /// Compass heading.
    Heading(Heading) = "heading" { time, yaw_rad, variance_rad2 },
    /// Echosounder altitude above the bottom.
    Altitude(Altitude) = "altitude" { time, altitude_m, variance_m2 },
    /// Raw USBL reply, in the transceiver frame.
    Usbl(UsblRaw) = "usbl" { time, ping_time, slant_range_m, bearing_rad, elevation_rad },
    /// Attitude of the surface-unit frame (MRU).
    SurfaceAttitude(SurfaceAttitude) = "surface_attitude" { time, roll_rad, pitch_rad, yaw_rad },
    /// DGPS fix of the surface unit.
    Gps(GpsFix) = "gps" { time, latitude_deg, longitude_deg, height_m, covariance },
    /// Absolute vehicle position in {W} computed by the surface unit.
    VehicleFix(VehicleFix) = "vehicle_fix" { time, x, y, z, covariance },
    /// A picture was taken.
    Image(ImageEvent) = "image" { time, exposure_s },
    /// Thruster commands.
    Thrusters(ThrusterSetpoints) = "thrusters" { time, setpoints },
    /// Internal housing sensors.
    Housing(HousingStatus) = "housing" { time, temperature_c, pressure_pa },
    /// Ground-truth vehicle pose (simulated dives only).
    TruthPose(TruthPose) = "truth_pose" { time, x, y, z, roll, pitch, yaw, u, v, w, r },
    /// Ground-truth pose of the surface-unit frame (simulated dives only).
    TruthBoat(TruthPose) = "truth_boat" { time, x, y, z, roll, pitch, yaw, u, v, w, r },
    /// The mission and safety timeline, one per control cycle: mode, active behaviours, events, abort.
    Mission(MissionStatus) = "mission" { time },
    /// The control loop, one per control cycle: setpoints, estimates and forces per DOF.
    Control(ControlStatus) = "control" { time, velocity_setpoint, velocity_estimate, force_demand_n, force_achieved_n, estimate },
}

/// Velocity over the bottom in {V} from the DVL (m/s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DvlVelocity {
    /// Dive-clock time, s.
    pub time: Time,
    /// Surge, m/s.
    pub u: f64,
    /// Sway, m/s.
    pub v: f64,
    /// Heave, m/s.
    pub w: f64,
    /// Covariance of (u, v, w), (m/s)²; full, because the beams are shared by all three components.
    pub covariance: Cov3,
    /// True when the beams see the bottom; velocities are meaningless otherwise.
    pub bottom_lock: bool,
    /// Slant range along each beam to the bottom, m, in the device's beam order (beam 1 first); `None`
    /// where that beam found no bottom. Logs written before the field existed read as all `None`.
    #[serde(default)]
    pub beam_range_m: [Option<f64>; 3],
}

/// Depth below the surface from the pressure sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Depth {
    /// Dive-clock time, s.
    pub time: Time,
    /// Depth, m, down positive.
    pub depth_m: f64,
    /// Variance, m².
    pub variance_m2: f64,
}

/// Heading from the compass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Heading {
    /// Dive-clock time, s.
    pub time: Time,
    /// Yaw ψ, rad, clockwise from true north.
    pub yaw_rad: f64,
    /// Variance, rad².
    pub variance_rad2: f64,
}

/// Altitude above the bottom from the echosounder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Altitude {
    /// Dive-clock time, s.
    pub time: Time,
    /// Range to the bottom, m.
    pub altitude_m: f64,
    /// Variance, m².
    pub variance_m2: f64,
}

/// A raw USBL reply as the transceiver reports it, in the transceiver frame (x forward, y starboard, z down).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct UsblRaw {
    /// Dive-clock time the reply arrived, s.
    pub time: Time,
    /// Dive-clock time of the interrogation ping, s: the position refers to (ping + reply)/2.
    pub ping_time: Time,
    /// Slant range, m, computed by the device with its nominal sound speed.
    pub slant_range_m: f64,
    /// Bearing, rad, from the transceiver's x axis towards y.
    pub bearing_rad: f64,
    /// Elevation, rad, below the transceiver's x–y plane (positive down).
    pub elevation_rad: f64,
}

/// Attitude of the surface-unit frame from the MRU (roll, pitch, yaw, ZYX Euler angles).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SurfaceAttitude {
    /// Dive-clock time, s.
    pub time: Time,
    /// Roll, rad.
    pub roll_rad: f64,
    /// Pitch, rad.
    pub pitch_rad: f64,
    /// Yaw, rad, clockwise from north.
    pub yaw_rad: f64,
}

/// A GPS fix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GpsFix {
    /// Dive-clock time, s.
    pub time: Time,
    /// Latitude, degrees.
    pub latitude_deg: f64,
    /// Longitude, degrees.
    pub longitude_deg: f64,
    /// Height above the ellipsoid, m.
    pub height_m: f64,
    /// Covariance of (north, east, down), m².
    pub covariance: Cov3,
}

/// An absolute vehicle position in {W}, e.g. from the surface unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VehicleFix {
    /// Dive-clock time the position refers to, s.
    pub time: Time,
    /// North, m.
    pub x: f64,
    /// East, m.
    pub y: f64,
    /// Down, m.
    pub z: f64,
    /// Covariance of (x, y, z), m²; not diagonal in general.
    pub covariance: Cov3,
}

/// A picture taken by a camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ImageEvent {
    /// Dive-clock time of mid-exposure, s.
    pub time: Time,
    /// Path of the image file, relative to the dive folder (e.g. `images/000001.png`).
    pub file: String,
    /// Exposure time, s.
    pub exposure_s: f64,
    /// Which camera: `down` or `forward`.
    pub camera: String,
}

/// Thruster setpoints, normalised to [-1, 1] of full thrust.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ThrusterSetpoints {
    /// Dive-clock time, s.
    pub time: Time,
    /// One per thruster: 4 horizontal (rhombus: bow-port, bow-starboard, stern-port, stern-starboard),
    /// then 2 vertical.
    pub setpoints: [f64; 6],
}

/// Internal sensors of one pressure housing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HousingStatus {
    /// Dive-clock time, s.
    pub time: Time,
    /// Which housing (e.g. `electronics`, `batteries`).
    pub housing: String,
    /// Water detected.
    pub leak: bool,
    /// Internal temperature, °C.
    pub temperature_c: f64,
    /// Internal pressure, Pa (absolute).
    pub pressure_pa: f64,
}

/// A true pose and body velocity (simulated dives only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TruthPose {
    /// Dive-clock time, s.
    pub time: Time,
    /// North in {W}, m.
    pub x: f64,
    /// East in {W}, m.
    pub y: f64,
    /// Down in {W}, m.
    pub z: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad, clockwise from north.
    pub yaw: f64,
    /// Surge, m/s.
    pub u: f64,
    /// Sway, m/s.
    pub v: f64,
    /// Heave, m/s.
    pub w: f64,
    /// Yaw rate, rad/s.
    pub r: f64,
}

impl TruthPose {
    /// The truth of a vehicle state: pose `eta` = `[x, y, z, roll, pitch, yaw]` and body velocity
    /// `nu` = `[u, v, w, p, q, r]` (Fossen's notation), at `time`; the yaw as the state has it (not
    /// wrapped).
    pub fn of_state(time: Time, eta: [f64; 6], nu: [f64; 6]) -> Self {
        let [x, y, z, roll, pitch, yaw] = eta;
        let [u, v, w, _, _, r] = nu;
        Self {
            time,
            x,
            y,
            z,
            roll,
            pitch,
            yaw,
            u,
            v,
            w,
            r,
        }
    }
}

/// One control cycle of the mission and safety timeline (paper §3.4–3.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MissionStatus {
    /// Cycle time, s.
    pub time: Time,
    /// `teleoperated`, `semi_autonomous` or `autonomous`.
    pub mode: String,
    /// `running`, `succeeded`, `failed`, `aborted` or `idle` (no mission).
    pub state: String,
    /// The enabled behaviours, e.g. `KeepDepth#2`.
    pub active: Vec<String>,
    /// What happened in this cycle: tasks started / ended, events, alarms.
    pub events: Vec<String>,
    /// Safety level: 0 ok, 1 warning, 2 abort and surface, 3 emergency (thrusters off).
    pub safety_level: u8,
    /// Why the mission was aborted, once it has been.
    pub abort_reason: Option<String>,
}

/// One control cycle of the velocity loop, per DOF in the order surge, sway, heave, yaw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControlStatus {
    /// Cycle time, s.
    pub time: Time,
    /// Coordinated velocity setpoint: m/s (u, v, w) and rad/s (r).
    pub velocity_setpoint: [f64; 4],
    /// Estimated velocity, same units.
    pub velocity_estimate: [f64; 4],
    /// Force / moment the velocity controller asked for, N and N·m.
    pub force_demand_n: [f64; 4],
    /// What the thrusters deliver after saturation, N and N·m.
    pub force_achieved_n: [f64; 4],
    /// Navigator estimate x, y, z (m, {W}) and yaw (rad).
    pub estimate: [f64; 4],
    /// Filtered altitude above the bottom, m, when the bottom is seen.
    pub altitude_m: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_is_rejected_with_its_field_named() {
        let m = Message::Depth(Depth {
            time: 1.0,
            depth_m: f64::NAN,
            variance_m2: 0.01,
        });
        let e = m.check_finite().unwrap_err();
        assert_eq!((e.channel, e.field), ("depth", "depth_m"));
        let m = Message::Dvl(DvlVelocity {
            time: 1.0,
            u: 0.1,
            v: 0.0,
            w: 0.0,
            covariance: [[1.0, 0.0, 0.0], [0.0, f64::INFINITY, 0.0], [0.0, 0.0, 1.0]],
            bottom_lock: true,
            beam_range_m: [Some(0.7), None, Some(0.7)],
        });
        assert_eq!(m.check_finite().unwrap_err().field, "covariance");
    }

    #[test]
    fn every_channel_has_a_schema_and_a_unique_name() {
        let mut names = Message::CHANNELS.to_vec();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), Message::CHANNELS.len());
        for c in Message::CHANNELS {
            assert!(Message::json_schema(c).is_some(), "{c}");
        }
    }

    #[test]
    fn json_round_trip_through_the_channel_name() {
        let m = Message::Usbl(UsblRaw {
            time: 10.5,
            ping_time: 10.46,
            slant_range_m: 25.25,
            bearing_rad: -0.75,
            elevation_rad: 1.2,
        });
        let bytes = m.to_json().unwrap();
        assert_eq!(Message::from_json(m.channel(), &bytes).unwrap(), m);
        assert!(matches!(
            Message::from_json("nope", &bytes),
            Err(FromJsonError::UnknownChannel(_))
        ));
    }

    #[test]
    fn a_dvl_message_without_beam_ranges_reads_as_no_ranges_and_a_nan_range_is_named() {
        let old = br#"{"time":2.0,"u":0.1,"v":0.0,"w":0.0,"covariance":[[1,0,0],[0,1,0],[0,0,1]],"bottom_lock":true}"#;
        let Message::Dvl(d) = Message::from_json("dvl", old).unwrap() else {
            unreachable!()
        };
        assert_eq!(d.beam_range_m, [None; 3]);
        let mut d = d;
        d.beam_range_m = [Some(0.66), None, Some(0.7)];
        let m = Message::Dvl(d.clone());
        assert_eq!(Message::from_json("dvl", &m.to_json().unwrap()).unwrap(), m);
        d.beam_range_m[2] = Some(f64::NAN);
        assert_eq!(Message::Dvl(d).check_finite().unwrap_err().field, "beam_range_m");
    }
}
