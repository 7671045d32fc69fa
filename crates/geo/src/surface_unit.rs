//! The surface unit (paper §2.2): a DGPS, an MRU (Xsens MTi) and a USBL transceiver (Linkquest TrackLink
//! 1500) on one rigid frame, turned into an absolute vehicle position in {W} with its full 3×3 covariance.
//!
//! Geometry: `p = g + M · R(roll, pitch, yaw) · (l + (c/c0)·r·d(bearing, elevation))`, where `g` is the GPS
//! antenna in {W}, `M` the small rotation from the NED axes at the antenna to those of {W} (the ellipsoid
//! normal turns by ~1.6e-4 rad per km), `R` the ZYX attitude of the frame, `l` the lever arm from the
//! antenna to the transceiver in the frame, `r` the device's slant range (computed with its nominal sound
//! speed `c0`, so the true range is `r·c/c0`), and `d` the unit direction of the reply.
//!
//! Key decision: the covariance is propagated to first order with analytic Jacobians over all ten inputs
//! (GPS north/east/down, roll, pitch, yaw, range, bearing, elevation, sound speed). The paper insists the
//! result is not diagonal; first order is exact enough because the angular errors are small (a 1° σ over
//! 40 m leaves a second-order bias of millimetres against metre-sized σ), and the Monte Carlo test below
//! checks it.
//!
//! Time: the transceiver measures the reply's direction in its frame as it is when the reply arrives, so
//! the GPS fix and the attitude passed in must be those at `usbl.time` (the reply); the vehicle position
//! refers to the moment the transponder answered, `(usbl.ping_time + usbl.time) / 2`, which is the time of
//! the returned [`VehicleFix`].

use crate::{GeoError, LocalFrame, check_finite};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};
use types::{GpsFix, SurfaceAttitude, UsblRaw, VehicleFix};

/// Parameters of the surface unit, one TOML section. Defaults are from the datasheets of the paper's
/// hardware; the lever arm and the sound speed belong to each installation and each site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurfaceUnitConfig {
    /// GPS antenna → USBL transceiver acoustic centre, in the surface-unit frame (x forward, y starboard,
    /// z down), m. Default: 1.5 m straight down, a pole mount.
    pub lever_arm_m: [f64; 3],
    /// Sound speed the transceiver assumes when it turns travel time into range, m/s. Default 1500.
    pub nominal_sound_speed_mps: f64,
    /// True mean sound speed along the acoustic path (from a CTD cast or a temperature probe), m/s.
    /// Default 1500: unknown, taken equal to the nominal one.
    pub sound_speed_mps: f64,
    /// Standard deviation of the true sound speed, m/s. Default 3: about ±1 °C of water temperature
    /// uncertainty without a CTD cast.
    pub sound_speed_sigma_mps: f64,
    /// Constant part of the slant-range σ, m. Default 0.2 (TrackLink 1500: range accuracy better than 0.2 m).
    pub range_sigma_m: f64,
    /// Part of the slant-range σ proportional to the range, m/m. Default 0: the proportional error of a
    /// USBL is the sound speed, modelled on its own.
    pub range_sigma_per_m: f64,
    /// σ of the bearing and of the elevation, rad. Default 1° (TrackLink 1500: 1° positioning accuracy;
    /// the MA and HA models reach 0.25° and 0.15°).
    pub angle_sigma_rad: f64,
    /// σ of the MRU's roll, pitch and yaw, rad. Default 0.5°, 0.5°, 1.0° (Xsens MTi static accuracy; its
    /// dynamic accuracy, 2° RMS, is the value to use on a rolling boat).
    pub attitude_sigma_rad: [f64; 3],
    /// Largest accepted time difference between the USBL reply and the GPS fix or the attitude, s.
    /// Default 0.5 (the MTi runs at up to 120 Hz, a DGPS at 1–10 Hz).
    pub max_sample_skew_s: f64,
}

impl Default for SurfaceUnitConfig {
    fn default() -> Self {
        Self {
            lever_arm_m: [0.0, 0.0, 1.5],
            nominal_sound_speed_mps: 1500.0,
            sound_speed_mps: 1500.0,
            sound_speed_sigma_mps: 3.0,
            range_sigma_m: 0.2,
            range_sigma_per_m: 0.0,
            angle_sigma_rad: 1.0f64.to_radians(),
            attitude_sigma_rad: [0.5f64.to_radians(), 0.5f64.to_radians(), 1.0f64.to_radians()],
            max_sample_skew_s: 0.5,
        }
    }
}

impl SurfaceUnitConfig {
    /// Refuses non-finite values, non-positive sound speeds and negative σ, naming the field.
    pub fn validate(&self) -> Result<(), GeoError> {
        let named = [
            (self.lever_arm_m[0], "lever_arm_m[0]"),
            (self.lever_arm_m[1], "lever_arm_m[1]"),
            (self.lever_arm_m[2], "lever_arm_m[2]"),
            (self.nominal_sound_speed_mps, "nominal_sound_speed_mps"),
            (self.sound_speed_mps, "sound_speed_mps"),
            (self.sound_speed_sigma_mps, "sound_speed_sigma_mps"),
            (self.range_sigma_m, "range_sigma_m"),
            (self.range_sigma_per_m, "range_sigma_per_m"),
            (self.angle_sigma_rad, "angle_sigma_rad"),
            (self.attitude_sigma_rad[0], "attitude_sigma_rad[0]"),
            (self.attitude_sigma_rad[1], "attitude_sigma_rad[1]"),
            (self.attitude_sigma_rad[2], "attitude_sigma_rad[2]"),
            (self.max_sample_skew_s, "max_sample_skew_s"),
        ];
        for (value, field) in named {
            check_finite(value, field)?;
        }
        for (value, field) in [
            (self.nominal_sound_speed_mps, "nominal_sound_speed_mps"),
            (self.sound_speed_mps, "sound_speed_mps"),
        ] {
            if value <= 0.0 {
                return Err(GeoError::Invalid {
                    field,
                    value,
                    reason: "must be positive",
                });
            }
        }
        for (value, field) in named.into_iter().skip(5) {
            if value < 0.0 {
                return Err(GeoError::Invalid {
                    field,
                    value,
                    reason: "must not be negative",
                });
            }
        }
        Ok(())
    }
}

/// The USBL vector in the transceiver frame (x forward, y starboard, z down) from slant range, bearing
/// (from x towards y) and elevation (below the x–y plane, positive down).
pub fn usbl_vector(range_m: f64, bearing_rad: f64, elevation_rad: f64) -> [f64; 3] {
    let (se, ce) = elevation_rad.sin_cos();
    let (sb, cb) = bearing_rad.sin_cos();
    [range_m * ce * cb, range_m * ce * sb, range_m * se]
}

/// Slant range, bearing and elevation of a vector in the transceiver frame (inverse of [`usbl_vector`];
/// bearing in (−π, π], elevation in [−π/2, π/2]).
pub fn usbl_raw_from_vector(v: [f64; 3]) -> (f64, f64, f64) {
    let horizontal = v[0].hypot(v[1]);
    (horizontal.hypot(v[2]), v[1].atan2(v[0]), v[2].atan2(horizontal))
}

/// The rotation from the surface-unit frame to NED for ZYX Euler angles: `Rz(yaw)·Ry(pitch)·Rx(roll)`.
pub fn attitude_matrix(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Matrix3<f64> {
    let [rz, ry, rx] = euler_factors(roll_rad, pitch_rad, yaw_rad);
    rz * ry * rx
}

/// `[Rz(yaw), Ry(pitch), Rx(roll)]`.
fn euler_factors(roll: f64, pitch: f64, yaw: f64) -> [Matrix3<f64>; 3] {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    [
        Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0),
        Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp),
        Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr),
    ]
}

/// `[dRz/dyaw, dRy/dpitch, dRx/droll]`.
fn euler_factor_derivatives(roll: f64, pitch: f64, yaw: f64) -> [Matrix3<f64>; 3] {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    [
        Matrix3::new(-sy, -cy, 0.0, cy, -sy, 0.0, 0.0, 0.0, 0.0),
        Matrix3::new(-sp, 0.0, cp, 0.0, 0.0, 0.0, -cp, 0.0, -sp),
        Matrix3::new(0.0, 0.0, 0.0, 0.0, -sr, -cr, 0.0, cr, -sr),
    ]
}

/// Number of uncertain inputs: GPS (n, e, d), roll, pitch, yaw, device range, bearing, elevation, sound speed.
const N_IN: usize = 10;
type Inputs = SVector<f64, N_IN>;

/// One surface-unit measurement reduced to what the geometry needs.
#[derive(Debug, Clone)]
struct Geometry {
    /// GPS antenna in {W}, m.
    antenna_w: Vector3<f64>,
    /// NED at the antenna → {W} axes.
    to_w: Matrix3<f64>,
    lever_arm: Vector3<f64>,
    nominal_sound_speed: f64,
    /// The inputs at their measured values; the GPS entries are offsets from `antenna_w` in the antenna's
    /// NED axes, zero when measured.
    x: Inputs,
}

impl Geometry {
    /// Vehicle position in {W} for inputs `x`.
    fn position(&self, x: &Inputs) -> Vector3<f64> {
        let gps = Vector3::new(x[0], x[1], x[2]);
        let att = attitude_matrix(x[3], x[4], x[5]);
        let range = x[6] * x[9] / self.nominal_sound_speed;
        let v = Vector3::from(usbl_vector(range, x[7], x[8]));
        self.antenna_w + self.to_w * (gps + att * (self.lever_arm + v))
    }

    /// ∂position/∂inputs at the measured inputs.
    fn jacobian(&self) -> SMatrix<f64, 3, N_IN> {
        let x = &self.x;
        let [rz, ry, rx] = euler_factors(x[3], x[4], x[5]);
        let [drz, dry, drx] = euler_factor_derivatives(x[3], x[4], x[5]);
        let att = rz * ry * rx;
        let (scale, b, e) = (x[9] / self.nominal_sound_speed, x[7], x[8]);
        let range = x[6] * scale;
        let (sb, cb) = b.sin_cos();
        let (se, ce) = e.sin_cos();
        let dir = Vector3::new(ce * cb, ce * sb, se);
        let arm = self.lever_arm + range * dir;
        let ma = self.to_w * att;
        let mut j = SMatrix::<f64, 3, N_IN>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.to_w);
        j.set_column(3, &(self.to_w * rz * ry * drx * arm));
        j.set_column(4, &(self.to_w * rz * dry * rx * arm));
        j.set_column(5, &(self.to_w * drz * ry * rx * arm));
        j.set_column(6, &(ma * (scale * dir)));
        j.set_column(7, &(ma * (range * Vector3::new(-ce * sb, ce * cb, 0.0))));
        j.set_column(8, &(ma * (range * Vector3::new(-se * cb, -se * sb, ce))));
        j.set_column(9, &(ma * (x[6] / self.nominal_sound_speed * dir)));
        j
    }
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

    /// Its parameters.
    pub fn config(&self) -> &SurfaceUnitConfig {
        &self.cfg
    }

    /// The frame {W} it reports in.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// The vehicle position in {W} with its full covariance. `gps` and `attitude` are those at the reply's
    /// arrival (`usbl.time`, within `max_sample_skew_s`); the fix refers to `(usbl.ping_time + usbl.time)/2`.
    pub fn vehicle_fix(
        &self,
        gps: &GpsFix,
        attitude: &SurfaceAttitude,
        usbl: &UsblRaw,
    ) -> Result<VehicleFix, GeoError> {
        let geometry = self.geometry(gps, attitude, Some(usbl))?;
        let p = geometry.position(&geometry.x);
        let cov = self.input_covariance(gps, usbl.slant_range_m);
        let j = geometry.jacobian();
        let c = j * cov * j.transpose();
        let c = 0.5 * (c + c.transpose());
        Ok(VehicleFix {
            time: 0.5 * (usbl.ping_time + usbl.time),
            x: p[0],
            y: p[1],
            z: p[2],
            covariance: types::matrix_to_cov3(&c),
        })
    }

    /// What the transceiver would report for a vehicle at `vehicle_w` ({W}, m), with the boat at `gps` and
    /// `attitude`: (device slant range at the nominal sound speed, bearing, elevation). The simulator's
    /// inverse of [`Self::vehicle_fix`] without noise.
    pub fn expected_usbl(
        &self,
        gps: &GpsFix,
        attitude: &SurfaceAttitude,
        vehicle_w: [f64; 3],
    ) -> Result<(f64, f64, f64), GeoError> {
        for (i, field) in ["vehicle_w[0]", "vehicle_w[1]", "vehicle_w[2]"]
            .into_iter()
            .enumerate()
        {
            check_finite(vehicle_w[i], field)?;
        }
        let geometry = self.geometry(gps, attitude, None)?;
        let att = attitude_matrix(geometry.x[3], geometry.x[4], geometry.x[5]);
        let in_frame = att.transpose()
            * (geometry.to_w.transpose() * (Vector3::from(vehicle_w) - geometry.antenna_w))
            - geometry.lever_arm;
        let (range, bearing, elevation) = usbl_raw_from_vector(in_frame.into());
        Ok((
            range * self.cfg.nominal_sound_speed_mps / self.cfg.sound_speed_mps,
            bearing,
            elevation,
        ))
    }

    /// Validates the inputs and reduces them to the geometry; without `usbl` the USBL inputs are zero.
    fn geometry(
        &self,
        gps: &GpsFix,
        attitude: &SurfaceAttitude,
        usbl: Option<&UsblRaw>,
    ) -> Result<Geometry, GeoError> {
        self.cfg.validate()?;
        check_gps(gps)?;
        for (value, field) in [
            (attitude.time, "attitude.time"),
            (attitude.roll_rad, "attitude.roll_rad"),
            (attitude.pitch_rad, "attitude.pitch_rad"),
            (attitude.yaw_rad, "attitude.yaw_rad"),
        ] {
            check_finite(value, field)?;
        }
        let (range, bearing, elevation) = match usbl {
            Some(u) => {
                check_usbl(u)?;
                for (t, field) in [(gps.time, "gps.time"), (attitude.time, "attitude.time")] {
                    let skew = (t - u.time).abs();
                    if skew > self.cfg.max_sample_skew_s {
                        return Err(GeoError::Invalid {
                            field,
                            value: t,
                            reason: "further from the USBL reply time than max_sample_skew_s",
                        });
                    }
                }
                (u.slant_range_m, u.bearing_rad, u.elevation_rad)
            }
            None => (0.0, 0.0, 0.0),
        };
        let antenna = types::Geodetic {
            latitude_deg: gps.latitude_deg,
            longitude_deg: gps.longitude_deg,
            height_m: gps.height_m,
        };
        let mut x = Inputs::zeros();
        x[3] = attitude.roll_rad;
        x[4] = attitude.pitch_rad;
        x[5] = attitude.yaw_rad;
        x[6] = range;
        x[7] = bearing;
        x[8] = elevation;
        x[9] = self.cfg.sound_speed_mps;
        Ok(Geometry {
            antenna_w: Vector3::from(self.frame.to_ned(&antenna)),
            to_w: self.frame.rotation_from_ned_at(&antenna),
            lever_arm: Vector3::from(self.cfg.lever_arm_m),
            nominal_sound_speed: self.cfg.nominal_sound_speed_mps,
            x,
        })
    }

    /// Covariance of the ten inputs: the GPS block as given, the rest independent.
    fn input_covariance(&self, gps: &GpsFix, device_range_m: f64) -> SMatrix<f64, N_IN, N_IN> {
        let mut c = SMatrix::<f64, N_IN, N_IN>::zeros();
        let g = types::cov3_to_matrix(&gps.covariance);
        c.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(0.5 * (g + g.transpose())));
        let cfg = &self.cfg;
        let range_sigma = cfg.range_sigma_m + cfg.range_sigma_per_m * device_range_m;
        let sigmas = [
            cfg.attitude_sigma_rad[0],
            cfg.attitude_sigma_rad[1],
            cfg.attitude_sigma_rad[2],
            range_sigma,
            cfg.angle_sigma_rad,
            cfg.angle_sigma_rad,
            cfg.sound_speed_sigma_mps,
        ];
        for (i, s) in sigmas.into_iter().enumerate() {
            c[(3 + i, 3 + i)] = s * s;
        }
        c
    }
}

fn check_gps(gps: &GpsFix) -> Result<(), GeoError> {
    for (value, field) in [
        (gps.time, "gps.time"),
        (gps.latitude_deg, "gps.latitude_deg"),
        (gps.longitude_deg, "gps.longitude_deg"),
        (gps.height_m, "gps.height_m"),
    ] {
        check_finite(value, field)?;
    }
    if gps.latitude_deg.abs() > 90.0 {
        return Err(GeoError::LatitudeOutOfRange {
            field: "gps.latitude_deg",
            value: gps.latitude_deg,
            min: -90.0,
            max: 90.0,
        });
    }
    if gps.covariance.iter().flatten().any(|v| !v.is_finite()) {
        return Err(GeoError::NonFinite {
            field: "gps.covariance",
        });
    }
    for i in 0..3 {
        if gps.covariance[i][i] < 0.0 {
            return Err(GeoError::Invalid {
                field: "gps.covariance",
                value: gps.covariance[i][i],
                reason: "negative variance on the diagonal",
            });
        }
    }
    let c = types::cov3_to_matrix(&gps.covariance);
    let min_eigenvalue = (0.5 * (c + c.transpose())).symmetric_eigenvalues().min();
    if min_eigenvalue < -1e-9 * c.trace().max(1e-12) {
        return Err(GeoError::Invalid {
            field: "gps.covariance",
            value: min_eigenvalue,
            reason: "not positive semi-definite (smallest eigenvalue given)",
        });
    }
    Ok(())
}

fn check_usbl(u: &UsblRaw) -> Result<(), GeoError> {
    for (value, field) in [
        (u.time, "usbl.time"),
        (u.ping_time, "usbl.ping_time"),
        (u.slant_range_m, "usbl.slant_range_m"),
        (u.bearing_rad, "usbl.bearing_rad"),
        (u.elevation_rad, "usbl.elevation_rad"),
    ] {
        check_finite(value, field)?;
    }
    if u.slant_range_m <= 0.0 {
        return Err(GeoError::Invalid {
            field: "usbl.slant_range_m",
            value: u.slant_range_m,
            reason: "must be positive",
        });
    }
    if u.elevation_rad.abs() > std::f64::consts::FRAC_PI_2 {
        return Err(GeoError::Invalid {
            field: "usbl.elevation_rad",
            value: u.elevation_rad,
            reason: "outside −π/2 to π/2",
        });
    }
    if u.ping_time > u.time {
        return Err(GeoError::Invalid {
            field: "usbl.ping_time",
            value: u.ping_time,
            reason: "after the reply time",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Rotation3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};
    use types::Geodetic;

    const DEG: f64 = std::f64::consts::PI / 180.0;

    fn gps_at(g: Geodetic, covariance: types::Cov3) -> GpsFix {
        GpsFix {
            time: 100.0,
            latitude_deg: g.latitude_deg,
            longitude_deg: g.longitude_deg,
            height_m: g.height_m,
            covariance,
        }
    }

    fn attitude(roll: f64, pitch: f64, yaw: f64) -> SurfaceAttitude {
        SurfaceAttitude {
            time: 100.0,
            roll_rad: roll,
            pitch_rad: pitch,
            yaw_rad: yaw,
        }
    }

    fn usbl(range: f64, bearing: f64, elevation: f64) -> UsblRaw {
        UsblRaw {
            time: 100.0,
            ping_time: 99.94,
            slant_range_m: range,
            bearing_rad: bearing,
            elevation_rad: elevation,
        }
    }

    /// A configuration whose only uncertainty is the one the test names.
    fn exact_config() -> SurfaceUnitConfig {
        SurfaceUnitConfig {
            lever_arm_m: [0.0; 3],
            sound_speed_sigma_mps: 0.0,
            range_sigma_m: 0.0,
            angle_sigma_rad: 0.0,
            attitude_sigma_rad: [0.0; 3],
            ..SurfaceUnitConfig::default()
        }
    }

    const SITE: Geodetic = Geodetic {
        latitude_deg: 41.37,
        longitude_deg: 0.27,
        height_m: 48.0,
    };

    #[test]
    fn attitude_matrix_is_zyx_as_nalgebra_builds_it() {
        let (r, p, y) = (0.17, -0.05, 2.3);
        let ours = attitude_matrix(r, p, y);
        let theirs = Rotation3::from_euler_angles(r, p, y).into_inner();
        assert!((ours - theirs).abs().max() < 1e-15);
    }

    #[test]
    fn usbl_vector_follows_the_transceiver_conventions_and_inverts() {
        let v = usbl_vector(10.0, 90.0 * DEG, 0.0);
        assert!((v[0]).abs() < 1e-12 && (v[1] - 10.0).abs() < 1e-12 && v[2].abs() < 1e-12);
        let v = usbl_vector(10.0, 0.0, 90.0 * DEG);
        assert!((v[2] - 10.0).abs() < 1e-12, "positive elevation points down");
        for (r, b, e) in [(39.05, 1.1, 0.69), (5.0, -3.0, -0.2), (120.0, 0.0, 1.5)] {
            let (r2, b2, e2) = usbl_raw_from_vector(usbl_vector(r, b, e));
            assert!((r - r2).abs() < 1e-12 && (b - b2).abs() < 1e-12 && (e - e2).abs() < 1e-12);
        }
    }

    /// Worked by hand: a boat heading east (yaw 90°), level, transceiver 1.5 m below the antenna, reply
    /// straight ahead at sin(elevation) = 0.6, device range 50 m at 1500 m/s in water of 1530 m/s.
    /// True range 50·1530/1500 = 51 m → (40.8, 0, 30.6) in the frame, + lever arm → (40.8, 0, 32.1);
    /// heading east turns frame x into east: NED (0, 40.8, 32.1).
    #[test]
    fn hand_computed_geometry_heading_east_with_sound_speed_correction() {
        let cfg = SurfaceUnitConfig {
            lever_arm_m: [0.0, 0.0, 1.5],
            sound_speed_mps: 1530.0,
            ..exact_config()
        };
        let unit = SurfaceUnit::new(cfg, LocalFrame::new(SITE));
        let fix = unit
            .vehicle_fix(
                &gps_at(SITE, [[0.0; 3]; 3]),
                &attitude(0.0, 0.0, 90.0 * DEG),
                &usbl(50.0, 0.0, 0.6f64.asin()),
            )
            .unwrap();
        assert!(
            fix.x.abs() < 1e-9 && (fix.y - 40.8).abs() < 1e-9 && (fix.z - 32.1).abs() < 1e-9,
            "{fix:?}"
        );
        assert!(
            (fix.time - 99.97).abs() < 1e-12,
            "the fix refers to the ping/reply midpoint"
        );
    }

    /// Worked by hand: the boat rolled 10° to starboard, the reply abeam to starboard 30 m out and 25 m down
    /// in the frame. Rx(10°) maps (0, 30, 25) to (0, 30·cos10° − 25·sin10°, 30·sin10° + 25·cos10°)
    /// = (0, 29.544233 − 4.341204, 5.209445 + 24.620194) = (0, 25.203028, 29.829639).
    #[test]
    fn hand_computed_geometry_rolled_boat() {
        let unit = SurfaceUnit::new(exact_config(), LocalFrame::new(SITE));
        let (r, b, e) = usbl_raw_from_vector([0.0, 30.0, 25.0]);
        let fix = unit
            .vehicle_fix(
                &gps_at(SITE, [[0.0; 3]; 3]),
                &attitude(10.0 * DEG, 0.0, 0.0),
                &usbl(r, b, e),
            )
            .unwrap();
        assert!(fix.x.abs() < 1e-9, "{fix:?}");
        assert!(
            (fix.y - 25.203028).abs() < 1e-5 && (fix.z - 29.829639).abs() < 1e-5,
            "{fix:?}"
        );
    }

    /// Worked by hand: reply ahead at 30° elevation, range 40 m, boat level heading north. Range error moves
    /// the fix along d = (cos30°, 0, sin30°), elevation error across it along t = (−sin30°, 0, cos30°) by
    /// 40 m per radian, bearing and yaw errors sideways (east) by the horizontal distance 40·cos30° per
    /// radian, and the GPS error adds as it is. So, with one σa for both angles,
    /// C = σr²·d dᵀ + (40σa)²·t tᵀ + (40·cos30°)²(σa² + σψ²)·e_E e_Eᵀ + C_gps.
    #[test]
    fn hand_computed_covariance() {
        let (sr, se, sy) = (0.3, 0.01, 0.02);
        let cfg = SurfaceUnitConfig {
            range_sigma_m: sr,
            angle_sigma_rad: se,
            attitude_sigma_rad: [0.0, 0.0, sy],
            ..exact_config()
        };
        let gps_cov = [[0.25, 0.05, 0.0], [0.05, 0.16, 0.0], [0.0, 0.0, 0.81]];
        let unit = SurfaceUnit::new(cfg, LocalFrame::new(SITE));
        let fix = unit
            .vehicle_fix(
                &gps_at(SITE, gps_cov),
                &attitude(0.0, 0.0, 0.0),
                &usbl(40.0, 0.0, 30.0 * DEG),
            )
            .unwrap();
        let (c, s) = ((30.0 * DEG).cos(), (30.0 * DEG).sin());
        let d = Vector3::new(c, 0.0, s);
        let t = Vector3::new(-s, 0.0, c);
        let east = Vector3::new(0.0, 1.0, 0.0);
        let want = sr * sr * d * d.transpose()
            + (40.0 * se).powi(2) * t * t.transpose()
            + (40.0 * c).powi(2) * (se * se + sy * sy) * east * east.transpose()
            + types::cov3_to_matrix(&gps_cov);
        let got = types::cov3_to_matrix(&fix.covariance);
        assert!((got - want).abs().max() < 1e-12, "{got} vs {want}");
    }

    /// The realistic case of the issue: transponder 25 m below and 30 m out from a boat rolling 10°, with a
    /// correlated DGPS covariance and the default datasheet σ. First-order propagation against 10^5 Monte
    /// Carlo samples of all ten inputs, element by element relative to the diagonal.
    #[test]
    fn propagated_covariance_matches_monte_carlo_and_is_not_diagonal() {
        let cfg = SurfaceUnitConfig {
            lever_arm_m: [0.4, -0.3, 1.5],
            sound_speed_mps: 1485.0,
            ..SurfaceUnitConfig::default()
        };
        // The frame's origin lies ~300 m from the boat, so the NED-at-antenna → {W} rotation is exercised.
        let origin = Geodetic {
            latitude_deg: 41.3675,
            longitude_deg: 0.2685,
            height_m: 45.0,
        };
        let unit = SurfaceUnit::new(cfg, LocalFrame::new(origin));
        let gps_cov = [[0.36, 0.06, 0.02], [0.06, 0.25, -0.03], [0.02, -0.03, 0.81]];
        let gps = gps_at(SITE, gps_cov);
        let att = attitude(10.0 * DEG, 2.0 * DEG, 35.0 * DEG);
        // The vehicle: 30 m horizontally from the transceiver (towards 120°), 25 m below it.
        let antenna = Vector3::from(unit.frame().to_ned(&SITE));
        let transceiver =
            antenna + attitude_matrix(10.0 * DEG, 2.0 * DEG, 35.0 * DEG) * Vector3::new(0.4, -0.3, 1.5);
        let az = 120.0 * DEG;
        let vehicle = transceiver + Vector3::new(30.0 * az.cos(), 30.0 * az.sin(), 25.0);
        let (r, b, e) = unit.expected_usbl(&gps, &att, vehicle.into()).unwrap();
        let ping = usbl(r, b, e);
        let fix = unit.vehicle_fix(&gps, &att, &ping).unwrap();
        let p = Vector3::new(fix.x, fix.y, fix.z);
        assert!(
            (p - vehicle).norm() < 1e-6,
            "the geometry inverts: {p} vs {vehicle}"
        );
        let propagated = types::cov3_to_matrix(&fix.covariance);

        let geometry = unit.geometry(&gps, &att, Some(&ping)).unwrap();
        let input_cov = unit.input_covariance(&gps, r);
        let chol = input_cov
            .cholesky()
            .expect("input covariance is positive definite")
            .l();
        let mut rng = ChaCha8Rng::seed_from_u64(20120701);
        let n = 100_000;
        let (mut sum, mut sum2) = (Vector3::zeros(), Matrix3::zeros());
        for _ in 0..n {
            let z = Inputs::from_fn(|_, _| StandardNormal.sample(&mut rng));
            let q = geometry.position(&(geometry.x + chol * z)) - p;
            sum += q;
            sum2 += q * q.transpose();
        }
        let mean = sum / n as f64;
        let mc = (sum2 - n as f64 * mean * mean.transpose()) / (n as f64 - 1.0);
        let mut worst = 0.0f64;
        for i in 0..3 {
            for j in 0..3 {
                let scale = (propagated[(i, i)] * propagated[(j, j)]).sqrt();
                let rel = (mc[(i, j)] - propagated[(i, j)]).abs() / scale;
                assert!(
                    rel <= 0.05,
                    "element ({i},{j}): MC {} vs propagated {}",
                    mc[(i, j)],
                    propagated[(i, j)]
                );
                worst = worst.max(rel);
            }
        }
        let corr = |i: usize, j: usize| propagated[(i, j)] / (propagated[(i, i)] * propagated[(j, j)]).sqrt();
        let (ne, nd, ed) = (corr(0, 1), corr(0, 2), corr(1, 2));
        println!(
            "propagated σ = ({:.3}, {:.3}, {:.3}) m, correlations NE {ne:.3} ND {nd:.3} ED {ed:.3}; \
             worst MC difference {:.2}% of the diagonal scale",
            propagated[(0, 0)].sqrt(),
            propagated[(1, 1)].sqrt(),
            propagated[(2, 2)].sqrt(),
            100.0 * worst
        );
        assert!(
            ne.abs().max(nd.abs()).max(ed.abs()) > 0.2,
            "the covariance should be far from diagonal"
        );
    }

    /// A boat 6 km from the origin of {W}: the fix must equal the vehicle's position computed the long way,
    /// ECEF of the antenna + the boat-local NED vector turned into ECEF, then back into {W} by geodetic
    /// coordinates. A flat-Earth composition would be off by ~5 cm here.
    #[test]
    fn a_boat_far_from_the_origin_keeps_exact_geometry() {
        let cfg = SurfaceUnitConfig {
            lever_arm_m: [0.5, 0.2, 1.5],
            ..exact_config()
        };
        let frame = LocalFrame::new(Geodetic {
            latitude_deg: 41.33,
            longitude_deg: 0.22,
            height_m: 40.0,
        });
        let unit = SurfaceUnit::new(cfg, frame.clone());
        let att = attitude(0.1, -0.04, 1.2);
        let (r, b, e) = (45.0, -0.8, 0.9);
        let fix = unit
            .vehicle_fix(&gps_at(SITE, [[0.0; 3]; 3]), &att, &usbl(r, b, e))
            .unwrap();
        let local = attitude_matrix(0.1, -0.04, 1.2)
            * (Vector3::new(0.5, 0.2, 1.5) + Vector3::from(usbl_vector(r, b, e)));
        let ecef = Vector3::from(crate::geodetic_to_ecef(&SITE))
            + crate::local::ecef_to_ned_rotation(&SITE).transpose() * local;
        let want = frame.to_ned(&crate::ecef_to_geodetic(ecef.into()));
        let err = (fix.x - want[0]).hypot(fix.y - want[1]).hypot(fix.z - want[2]);
        assert!(err < 1e-6, "{fix:?} vs {want:?}");
        let flat = Vector3::from(frame.to_ned(&SITE)) + local;
        assert!(
            (flat - Vector3::from(want)).norm() > 0.01,
            "the test should be sensitive to curvature"
        );
    }

    #[test]
    fn expected_usbl_inverts_vehicle_fix() {
        let cfg = SurfaceUnitConfig {
            lever_arm_m: [1.0, 0.5, 2.0],
            sound_speed_mps: 1470.0,
            ..Default::default()
        };
        let unit = SurfaceUnit::new(
            cfg,
            LocalFrame::new(Geodetic {
                height_m: 0.0,
                ..SITE
            }),
        );
        let gps = gps_at(SITE, [[0.04, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.09]]);
        let att = attitude(-0.12, 0.07, -2.5);
        for target in [[10.0, -20.0, 30.0], [-150.0, 80.0, 60.0], [0.5, 0.5, 5.0]] {
            let (r, b, e) = unit.expected_usbl(&gps, &att, target).unwrap();
            let fix = unit.vehicle_fix(&gps, &att, &usbl(r, b, e)).unwrap();
            let err = (fix.x - target[0])
                .hypot(fix.y - target[1])
                .hypot(fix.z - target[2]);
            assert!(err < 1e-9, "{target:?} -> {fix:?}");
        }
    }

    #[test]
    fn bad_input_is_refused_naming_the_field() {
        let unit = SurfaceUnit::new(SurfaceUnitConfig::default(), LocalFrame::new(SITE));
        let gps = gps_at(SITE, [[0.04, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.09]]);
        let att = attitude(0.0, 0.0, 0.0);
        let ok = usbl(40.0, 0.3, 0.6);
        let field = |r: Result<VehicleFix, GeoError>| match r.unwrap_err() {
            GeoError::NonFinite { field } | GeoError::Invalid { field, .. } => field,
            GeoError::LatitudeOutOfRange { field, .. } => field,
            other => panic!("unexpected {other}"),
        };
        assert_eq!(
            field(unit.vehicle_fix(&gps, &attitude(f64::NAN, 0.0, 0.0), &ok)),
            "attitude.roll_rad"
        );
        assert_eq!(
            field(unit.vehicle_fix(&gps, &att, &usbl(-1.0, 0.3, 0.6))),
            "usbl.slant_range_m"
        );
        assert_eq!(
            field(unit.vehicle_fix(&gps, &att, &usbl(40.0, 0.3, 2.0))),
            "usbl.elevation_rad"
        );
        assert_eq!(
            field(unit.vehicle_fix(&gps, &att, &usbl(40.0, f64::INFINITY, 0.6))),
            "usbl.bearing_rad"
        );
        let late = SurfaceAttitude {
            time: 103.0,
            ..att.clone()
        };
        assert_eq!(field(unit.vehicle_fix(&gps, &late, &ok)), "attitude.time");
        let far = GpsFix {
            latitude_deg: 95.0,
            ..gps.clone()
        };
        assert_eq!(field(unit.vehicle_fix(&far, &att, &ok)), "gps.latitude_deg");
        let mut bad_cov = gps.clone();
        bad_cov.covariance[1][1] = -0.1;
        assert_eq!(field(unit.vehicle_fix(&bad_cov, &att, &ok)), "gps.covariance");
        let mut not_psd = gps.clone();
        not_psd.covariance[0][1] = 0.5;
        not_psd.covariance[1][0] = 0.5;
        assert_eq!(field(unit.vehicle_fix(&not_psd, &att, &ok)), "gps.covariance");
        let cfg = SurfaceUnitConfig {
            nominal_sound_speed_mps: 0.0,
            ..Default::default()
        };
        let unit = SurfaceUnit::new(cfg, LocalFrame::new(SITE));
        assert_eq!(
            field(unit.vehicle_fix(&gps, &att, &ok)),
            "nominal_sound_speed_mps"
        );
    }

    #[test]
    fn config_round_trips_through_serde_and_keeps_defaults() {
        let cfg: SurfaceUnitConfig = serde_json::from_str(r#"{"lever_arm_m": [0.1, 0.2, 1.0]}"#).unwrap();
        assert_eq!(cfg.lever_arm_m, [0.1, 0.2, 1.0]);
        assert_eq!(cfg.nominal_sound_speed_mps, 1500.0);
        assert!(cfg.validate().is_ok());
        assert!(serde_json::from_str::<SurfaceUnitConfig>(r#"{"lever_arm": [0, 0, 1]}"#).is_err());
    }
}
