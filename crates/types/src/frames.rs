//! Frames and the geodetic anchor of a dive.
//!
//! - {W}: the world frame, North-East-Down, metres from [`DiveInfo::origin`].
//! - {V}: the vehicle body frame of Fossen: x forward, y starboard, z down; yaw ψ clockwise from north.
//! - {M}: the mosaic frame, and {i}: image i's pixel frame, belong to the mosaic crate.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A WGS84 position. Degrees only because that is how every file and receiver writes them; geodesy
/// converts to radians inside.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Geodetic {
    /// Latitude, degrees, north positive.
    pub latitude_deg: f64,
    /// Longitude, degrees, east positive.
    pub longitude_deg: f64,
    /// Height above the WGS84 ellipsoid, metres, up positive.
    pub height_m: f64,
}

/// What anchors a dive in space and time; stored with the dive log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DiveInfo {
    /// Origin of {W}.
    pub origin: Geodetic,
    /// UTC time of dive-clock zero, Unix seconds.
    pub start_unix_s: f64,
    /// Free text: site, vehicle, operator.
    pub description: String,
    /// True when the dive was produced by the simulator, so truth channels are present.
    pub simulated: bool,
}

/// Wraps an angle into (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let r = (a + PI).rem_euclid(2.0 * PI) - PI;
    if r <= -PI { r + 2.0 * PI } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
        assert!((wrap_angle(-0.5 - 4.0 * PI) + 0.5).abs() < 1e-12);
    }
}
