//! The mosaic's Cloud-Optimised GeoTIFF writer lives in [`geo::geotiff`], with the project's other GeoTIFF
//! writer and its reader; this path names it for the mosaic's callers.

pub use geo::geotiff::{Bands, CogWriter, GeoTiffError, GeoTiffSpec};
