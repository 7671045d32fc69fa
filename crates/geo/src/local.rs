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
/// about e² ≈ 0.0067 near the Earth's surface, so a handful of steps reach machine precision; the height
/// uses the form that stays exact at the poles. Valid outside the ellipsoid's evolute (everywhere more than
/// ~43 km from the Earth's centre), where the foot point is unique.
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

#[cfg(test)]
mod tests {
    use super::*;

    fn geo(lat: f64, lon: f64, h: f64) -> Geodetic {
        Geodetic {
            latitude_deg: lat,
            longitude_deg: lon,
            height_m: h,
        }
    }

    /// The worked examples of GeographicLib's `CartConvert(1)` manual (printed to the centimetre):
    /// 33.3°N 44.4°E 6000 m is ECEF (3816209.60, 3737108.55, 3485109.57) and, in the local frame at
    /// 33°N 44°E 20 m, ENU (37288.97, 33374.29, 5783.64). (Its third example, a point 42 km from the Earth's
    /// centre, lies inside the evolute where the nearest foot point is not unique; out of our domain.)
    /// The up value is the one exception to the printed centimetre: the closed form (recomputed outside this
    /// crate in plain double precision) gives 5783.6466, so the manual's last digit is off by one; that
    /// component is held to 1 cm.
    #[test]
    fn cartconvert_manual_examples() {
        let p = geo(33.3, 44.4, 6000.0);
        let x = geodetic_to_ecef(&p);
        for (got, want) in x.iter().zip([3816209.60, 3737108.55, 3485109.57]) {
            assert!((got - want).abs() <= 0.005, "{x:?}");
        }
        let frame = LocalFrame::new(geo(33.0, 44.0, 20.0));
        let ned = frame.to_ned(&p);
        for (got, want, tol) in [
            (ned[0], 33374.29, 0.005),
            (ned[1], 37288.97, 0.005),
            (ned[2], -5783.64, 0.01),
        ] {
            assert!((got - want).abs() <= tol, "{ned:?}");
        }
    }

    #[test]
    fn axes_point_north_east_down() {
        let frame = LocalFrame::new(geo(41.37, 0.27, 120.0));
        let north = frame.to_ned(&geo(41.371, 0.27, 120.0));
        assert!(
            north[0] > 110.0 && north[1].abs() < 1e-6 && north[2] > 0.0,
            "{north:?}"
        );
        let east = frame.to_ned(&geo(41.37, 0.271, 120.0));
        assert!(east[1] > 80.0 && east[0].abs() < 0.01, "{east:?}");
        let down = frame.to_ned(&geo(41.37, 0.27, 95.0));
        assert!((down[2] - 25.0).abs() < 1e-9 && down[0].abs() < 1e-9 && down[1].abs() < 1e-9);
        let o = frame.to_geodetic([0.0, 0.0, 0.0]);
        assert!((o.latitude_deg - 41.37).abs() < 1e-13 && (o.height_m - 120.0).abs() < 1e-8);
    }

    #[test]
    fn a_non_finite_origin_is_refused() {
        assert_eq!(
            LocalFrame::try_new(geo(0.0, f64::NAN, 0.0)).unwrap_err(),
            GeoError::NonFinite {
                field: "origin.longitude_deg"
            }
        );
        assert!(matches!(
            LocalFrame::try_new(geo(91.0, 0.0, 0.0)),
            Err(GeoError::LatitudeOutOfRange { .. })
        ));
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #[test]
            fn ned_to_geodetic_to_ned_round_trips(
                lat in -89.9999f64..89.9999,
                lon in -180.0f64..180.0,
                h in -500.0f64..3000.0,
                n in -50_000.0f64..50_000.0,
                e in -50_000.0f64..50_000.0,
                d in -5_000.0f64..5_000.0,
            ) {
                let frame = LocalFrame::new(geo(lat, lon, h));
                let g = frame.to_geodetic([n, e, d]);
                let back = frame.to_ned(&g);
                let err = (back[0] - n).hypot(back[1] - e).hypot(back[2] - d);
                prop_assert!(err < 1e-6, "{back:?} vs {:?}: {err} m", [n, e, d]);
            }

            #[test]
            fn ecef_to_geodetic_inverts_geodetic_to_ecef(
                lat in -90.0f64..=90.0,
                lon in -180.0f64..180.0,
                h in -10_000.0f64..100_000.0,
            ) {
                let x = geodetic_to_ecef(&geo(lat, lon, h));
                let g = ecef_to_geodetic(x);
                let y = geodetic_to_ecef(&g);
                let err = (x[0] - y[0]).hypot(x[1] - y[1]).hypot(x[2] - y[2]);
                prop_assert!(err < 1e-6, "{lat} {lon} {h} -> {g:?}: {err} m");
                prop_assert!((g.height_m - h).abs() < 1e-6);
            }
        }
    }
}
