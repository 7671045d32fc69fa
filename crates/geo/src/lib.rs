//! Geodesy and the surface unit (paper §2.2).
//!
//! - [`to_utm`] / [`from_utm`]: WGS84 ↔ UTM, any zone, both hemispheres.
//! - [`LocalFrame`]: WGS84 ↔ the local NED frame {W} around a geodetic origin, exact through ECEF.
//! - [`geotiff`]: GeoTIFF read (any affine georeference, grey/RGB ± alpha, 8/16-bit, JPEG) and written
//!   (the mosaic's COG, plain strip rasters).
//! - [`surface_unit`]: DGPS + MRU attitude + USBL → vehicle position in {W} with its full 3×3 covariance.
//!
//! Key decisions. (1) UTM is Karney's 6th-order Krüger series written here, because no well-kept Rust crate
//! is millimetre-accurate across a zone (see the `utm` module); it agrees with Karney's 80-digit test set
//! to a few nanometres. (2) {W} is not a flat-Earth approximation: WGS84 ↔ NED goes through ECEF and is
//! exact at any range and height, and the surface unit rotates its boat-local vectors into {W}'s axes, so a
//! boat kilometres from the origin still gets millimetre geometry. (3) The surface-unit covariance is a
//! first-order propagation with analytic Jacobians of all ten inputs, checked against Monte Carlo.
#![deny(missing_docs)]

pub mod geotiff;
mod local;
pub mod surface_unit;
mod utm;

pub use local::{LocalFrame, ecef_to_geodetic, geodetic_to_ecef};
pub use utm::{Utm, central_meridian_deg, epsg_code, from_utm, standard_zone, to_utm, to_utm_zone};

/// Why a geodetic computation was refused; names the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeoError {
    /// A value is NaN or infinite.
    #[error("field `{field}` is not a finite number")]
    NonFinite {
        /// The offending field.
        field: &'static str,
    },
    /// A latitude outside what the projection covers.
    #[error("field `{field}` = {value}° is out of range ({min}° to {max}°)")]
    LatitudeOutOfRange {
        /// The offending field.
        field: &'static str,
        /// Its value, degrees.
        value: f64,
        /// Lowest accepted, degrees.
        min: f64,
        /// Highest accepted, degrees.
        max: f64,
    },
    /// A position too far from the central meridian of a forced UTM zone (beyond 90° or 3900 km).
    #[error("field `{field}` = {value}° is too far from the central meridian of UTM zone {zone}")]
    TooFarFromMeridian {
        /// The offending field.
        field: &'static str,
        /// Its value, degrees.
        value: f64,
        /// The zone asked for.
        zone: u8,
    },
    /// A UTM zone outside 1–60.
    #[error("UTM zone {0} is invalid (1 to 60)")]
    InvalidZone(u8),
    /// A value that is finite but physically meaningless (negative range, zero sound speed, …).
    #[error("field `{field}` = {value} is invalid: {reason}")]
    Invalid {
        /// The offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// Rejects NaN and infinity, naming the field.
pub(crate) fn check_finite(value: f64, field: &'static str) -> Result<(), GeoError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(GeoError::NonFinite { field })
    }
}
