//! The surface unit (§2.2).

use crate::{GeoError, LocalFrame};
use serde::{Deserialize, Serialize};
use types::{GpsFix, SurfaceAttitude, UsblRaw, VehicleFix};

/// Parameters of the surface unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SurfaceUnitConfig {
    /// GPS antenna → USBL transceiver, in the surface-unit frame (x forward, y starboard, z down), m.
    pub lever_arm_m: [f64; 3],
    /// Sound speed the transceiver assumes when it turns travel time into range, m/s.
    pub nominal_sound_speed_mps: f64,
    /// True mean sound speed along the path, m/s.
    pub sound_speed_mps: f64,
    /// Standard deviation of the true sound speed, m/s.
    pub sound_speed_sigma_mps: f64,
    /// Constant part of the range σ, m.
    pub range_sigma_m: f64,
    /// Part of the range σ proportional to range, m/m.
    pub range_sigma_per_m: f64,
    /// σ of bearing and elevation, rad.
    pub angle_sigma_rad: f64,
    /// σ of the MRU roll, pitch, yaw, rad.
    pub attitude_sigma_rad: [f64; 3],
}

impl Default for SurfaceUnitConfig {
    fn default() -> Self {
        Self {
            lever_arm_m: [0.0, 0.0, 1.0],
            nominal_sound_speed_mps: 1500.0,
            sound_speed_mps: 1500.0,
            sound_speed_sigma_mps: 2.0,
            range_sigma_m: 0.1,
            range_sigma_per_m: 0.0,
            angle_sigma_rad: 1.0f64.to_radians(),
            attitude_sigma_rad: [0.5f64.to_radians(), 0.5f64.to_radians(), 1.0f64.to_radians()],
        }
    }
}

/// The USBL vector in the transceiver frame from slant range, bearing and elevation.
pub fn usbl_vector(range_m: f64, bearing_rad: f64, elevation_rad: f64) -> [f64; 3] {
    let (se, ce) = elevation_rad.sin_cos();
    let (sb, cb) = bearing_rad.sin_cos();
    [range_m * ce * cb, range_m * ce * sb, range_m * se]
}

/// Slant range, bearing and elevation of a vector in the transceiver frame (inverse of [`usbl_vector`]).
pub fn usbl_raw_from_vector(v: [f64; 3]) -> (f64, f64, f64) {
    let horizontal = v[0].hypot(v[1]);
    (horizontal.hypot(v[2]), v[1].atan2(v[0]), v[2].atan2(horizontal))
}

/// The surface unit: turns one GPS fix, one attitude and one USBL reply into a vehicle fix in {W}.
#[derive(Debug, Clone)]
pub struct SurfaceUnit {
    cfg: SurfaceUnitConfig,
    frame: LocalFrame,
}

impl SurfaceUnit {
    /// A surface unit with its parameters, expressing fixes in `frame`.
    pub fn new(cfg: SurfaceUnitConfig, frame: LocalFrame) -> Self {
        Self { cfg, frame }
    }

    /// The vehicle position in {W} with its full covariance.
    pub fn vehicle_fix(
        &self,
        gps: &GpsFix,
        attitude: &SurfaceAttitude,
        usbl: &UsblRaw,
    ) -> Result<VehicleFix, GeoError> {
        let _ = (gps, attitude, usbl, &self.cfg, &self.frame);
        todo!()
    }
}
