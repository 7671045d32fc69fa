//! The control laws the position loops share: full-activation requests, limits, {W} → {V}, heading hold
//! and the loops' gains.

use super::Request;
use crate::perception::WorldModel;

pub(super) fn req(value: f64) -> Option<Request> {
    Some(Request {
        value,
        activation: 1.0,
    })
}

pub(super) fn clampf(x: f64, lim: f64) -> f64 {
    x.clamp(-lim, lim)
}

/// A {W} horizontal velocity rotated into {V} at heading `yaw`.
pub(super) fn to_body(vn: f64, ve: f64, yaw: f64) -> (f64, f64) {
    let (s, c) = yaw.sin_cos();
    (c * vn + s * ve, -s * vn + c * ve)
}

/// Heading hold as a yaw-rate request: proportional with a rate limit.
pub(super) fn yaw_rate_for(world: &WorldModel, heading_rad: f64, gain: f64, max_rate: f64) -> f64 {
    clampf(gain * world.heading_error(heading_rad), max_rate)
}

/// Gains shared by the position loops, 1/s.
pub(super) const K_XY: f64 = 0.6;
pub(super) const K_Z: f64 = 0.5;
pub(super) const K_YAW: f64 = 1.0;
pub(super) const MAX_YAW_RATE: f64 = 0.35;
/// Terrain following: altitude gain (1/s) and vertical acceleration limit (m/s², about what the two
/// vertical thrusters give the 87 kg of vehicle and added mass).
pub(super) const K_ALT: f64 = 1.0;
pub(super) const MAX_VERTICAL_ACCEL: f64 = 0.5;
