//! GeoTIFF, read and written in one place: the Cloud-Optimised GeoTIFF of the mosaic and of the Float32
//! layers (height map, density) ([`CogWriter`]), the
//! simulator's plain strip GeoTIFF of a truth raster ([`write_gray_strips`]), and a reader for any
//! 8/16-bit grey, grey + alpha, RGB or RGBA GeoTIFF with its georeference ([`read`]).
//!
//! Key decision: the georeference is one affine map, GDAL's six-coefficient geotransform
//! ([`GeoTransform`]), whatever the file says it with. A north-up raster carries `ModelPixelScale` +
//! `ModelTiepoint`; a frame from a vehicle's camera, turned by its heading, carries a full
//! `ModelTransformation`; a `PixelIsPoint` raster names pixel centres instead of corners. The reader turns
//! every form into the map from pixel corners (the `PixelIsArea` convention GDAL reports), so a caller
//! handles rotated frames and north-up mosaics alike, and a caller that needs north-up square pixels asks
//! [`GeoTransform::north_up_pixel_m`] and says so when it is not.
//!
//! The writers share the GeoKey directory ([`projected_geokeys`]): a projected CRS by EPSG code, pixels as
//! areas, metres.

mod cog;
mod keys;
mod read;
mod strip;

pub use cog::{Bands, CogWriter, FloatBand, GeoTiffSpec};
pub use keys::projected_geokeys;
pub use read::{Crs, GeoImage, GeoReference, GeoTransform, Layout, Samples, read, read_header};
pub use strip::{NorthUp, write_gray_strips};

use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a GeoTIFF could not be written or read.
#[derive(Debug, Error)]
pub enum GeoTiffError {
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The failure.
        source: std::io::Error,
    },
    /// The spec or the rows are inconsistent.
    #[error("geotiff: {0}")]
    Invalid(String),
    /// The `tiff` crate's encoder failed on a strip GeoTIFF.
    #[error("{path}: {source}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// The failure (boxed: the `tiff` crate's error is large).
        source: Box<tiff::TiffError>,
    },
    /// A file could not be read as a GeoTIFF of the kinds [`read`] takes.
    #[error("{path}: {problem}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: ReadProblem,
    },
}

/// What is wrong with a GeoTIFF that [`read`] refuses.
#[derive(Debug, Error)]
pub enum ReadProblem {
    /// The TIFF structure or its compressed data.
    #[error("{0}")]
    Tiff(Box<tiff::TiffError>),
    /// A georeferencing tag is missing, too short or not finite.
    #[error("{tag}: {reason}")]
    Tag {
        /// The tag's name.
        tag: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A sample layout the reader does not take (palette, CMYK, float, 32-bit …).
    #[error("unsupported {0}")]
    Unsupported(String),
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> GeoTiffError + '_ {
    move |source| GeoTiffError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(crate) fn read_err(path: &Path) -> impl FnOnce(ReadProblem) -> GeoTiffError + '_ {
    move |problem| GeoTiffError::Read {
        path: path.to_path_buf(),
        problem,
    }
}

impl From<tiff::TiffError> for ReadProblem {
    fn from(e: tiff::TiffError) -> Self {
        ReadProblem::Tiff(Box::new(e))
    }
}
