//! WGS84 ↔ UTM.

use crate::GeoError;
use serde::{Deserialize, Serialize};
use types::Geodetic;

/// A UTM coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Utm {
    /// Zone, 1–60.
    pub zone: u8,
    /// True for the northern hemisphere (false northing 0), false for the southern (10 000 km).
    pub north: bool,
    /// Easting, m, with the 500 km false easting.
    pub easting_m: f64,
    /// Northing, m, with the hemisphere's false northing.
    pub northing_m: f64,
}

/// The EPSG code of a WGS84 UTM zone: 326zz north, 327zz south.
pub fn epsg_code(zone: u8, north: bool) -> u32 {
    (if north { 32600 } else { 32700 }) + u32::from(zone)
}

/// The standard zone of a position, with the Norway and Svalbard exceptions.
pub fn standard_zone(g: &Geodetic) -> Result<u8, GeoError> {
    let _ = g;
    todo!()
}

/// UTM in the standard zone of the position (hemisphere from the sign of the latitude).
pub fn to_utm(g: &Geodetic) -> Result<Utm, GeoError> {
    let _ = g;
    todo!()
}

/// UTM in a forced zone and hemisphere.
pub fn to_utm_zone(g: &Geodetic, zone: u8, north: bool) -> Result<Utm, GeoError> {
    let _ = (g, zone, north);
    todo!()
}

/// The geodetic position of a UTM coordinate; height 0.
pub fn from_utm(u: &Utm) -> Result<Geodetic, GeoError> {
    let _ = u;
    todo!()
}
