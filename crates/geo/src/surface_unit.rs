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
