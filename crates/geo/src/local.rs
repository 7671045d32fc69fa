//! WGS84 ↔ the local NED frame {W}, exact through Earth-centred Earth-fixed (ECEF) coordinates.

use crate::utm::{WGS84_A, WGS84_F};
use crate::{GeoError, check_finite};
use nalgebra::{Matrix3, Vector3};
use types::Geodetic;

const E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// ECEF coordinates (m) of a geodetic position (angles in degrees, height in m).
pub fn geodetic_to_ecef(g: &Geodetic) -> [f64; 3] {
    let (sp, cp) = g.latitude_deg.to_radians().sin_cos();
    let (sl, cl) = g.longitude_deg.to_radians().sin_cos();
    let n = WGS84_A / (1.0 - E2 * sp * sp).sqrt();
    let r = (n + g.height_m) * cp;
    [r * cl, r * sl, (n * (1.0 - E2) + g.height_m) * sp]
}

/// Geodetic position of ECEF coordinates (m).
///
/// Fixed-point iteration on the latitude, φ ← atan2(z + e²·N(φ)·sin φ, p), whose contraction factor is
/// about e² ≈ 0.0067 near the Earth's surface, so a handful of steps reach machine precision everywhere
/// above the Earth's centre region; the height uses the form that stays exact at the poles.
pub fn ecef_to_geodetic(x: [f64; 3]) -> Geodetic {
    let p = x[0].hypot(x[1]);
    let lon = x[1].atan2(x[0]);
    // Start from the geocentric latitude corrected for flattening.
    let mut phi = x[2].atan2(p * (1.0 - E2));
    for _ in 0..30 {
        let s = phi.sin();
        let n = WGS84_A / (1.0 - E2 * s * s).sqrt();
        let next = (x[2] + E2 * n * s).atan2(p);
        let done = (next - phi).abs() < 1e-15;
        phi = next;
        if done {
            break;
        }
    }
    let (s, c) = phi.sin_cos();
    let height = p * c + x[2] * s - WGS84_A * (1.0 - E2 * s * s).sqrt();
    Geodetic {
        latitude_deg: phi.to_degrees(),
        longitude_deg: lon.to_degrees(),
        height_m: height,
    }
}

/// Rotation taking ECEF vectors into the NED axes at a geodetic position.
pub(crate) fn ecef_to_ned_rotation(g: &Geodetic) -> Matrix3<f64> {
    let (sp, cp) = g.latitude_deg.to_radians().sin_cos();
    let (sl, cl) = g.longitude_deg.to_radians().sin_cos();
    Matrix3::new(-sp * cl, -sp * sl, cp, -sl, cl, 0.0, -cp * cl, -cp * sl, -sp)
}

/// The local North-East-Down frame {W} tangent to the WGS84 ellipsoid at a geodetic origin.
///
/// Conversions go through ECEF, so they are exact (to rounding) at any distance and height, not a flat-Earth
/// approximation: "down" is the ellipsoid normal at the origin, not at the point.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalFrame {
    origin: Geodetic,
    origin_ecef: Vector3<f64>,
    /// ECEF → NED at the origin.
    rotation: Matrix3<f64>,
}

impl LocalFrame {
    /// The frame around `origin`. A non-finite origin gives non-finite coordinates; use [`Self::try_new`]
    /// for untrusted input.
    pub fn new(origin: Geodetic) -> Self {
        Self {
            origin,
            origin_ecef: Vector3::from(geodetic_to_ecef(&origin)),
            rotation: ecef_to_ned_rotation(&origin),
        }
    }

    /// The frame around `origin`, refusing a non-finite origin or a latitude beyond ±90°.
    pub fn try_new(origin: Geodetic) -> Result<Self, GeoError> {
        check_finite(origin.latitude_deg, "origin.latitude_deg")?;
        check_finite(origin.longitude_deg, "origin.longitude_deg")?;
        check_finite(origin.height_m, "origin.height_m")?;
        if origin.latitude_deg.abs() > 90.0 {
            return Err(GeoError::LatitudeOutOfRange {
                field: "origin.latitude_deg",
                value: origin.latitude_deg,
                min: -90.0,
                max: 90.0,
            });
        }
        Ok(Self::new(origin))
    }

    /// Its origin.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// NED coordinates (m) of a geodetic position.
    pub fn to_ned(&self, g: &Geodetic) -> [f64; 3] {
        let d = Vector3::from(geodetic_to_ecef(g)) - self.origin_ecef;
        (self.rotation * d).into()
    }

    /// Geodetic position of NED coordinates (m).
    pub fn to_geodetic(&self, ned: [f64; 3]) -> Geodetic {
        let x = self.origin_ecef + self.rotation.transpose() * Vector3::from(ned);
        ecef_to_geodetic(x.into())
    }

    /// The rotation taking vectors in the NED axes at `g` into the axes of this frame. It differs from the
    /// identity by the angle between the two ellipsoid normals (about 1.6e-4 rad per km).
    pub fn rotation_from_ned_at(&self, g: &Geodetic) -> Matrix3<f64> {
        self.rotation * ecef_to_ned_rotation(g).transpose()
    }
}
