//! Zebra mussels counted on a dive (the Mequinenza question, paper §6): on the georeferenced mosaic
//! ([`detect`], [`mosaic_count`]) and in the frames themselves, placed in 3D by triangulation
//! ([`multiview`]); each count scored against the simulator's truth ([`score`]) and turned into a
//! density map ([`density`]).
//!
//! Key decision: one shell detector ([`detect()`]) serves both counts. It works in physical units (a
//! shell's length in metres over the raster's ground sampling distance), so the mosaic and a raw frame
//! differ only in the raster and the range of lengths in pixels. The mosaic's count is cheap and
//! georeferenced but draws the relief onto a plane; the frames' count sees the shells on the boulders
//! where they are. The dive folder's files are named, read and written by
//! [`dive_io::DiveFolder`]; [`dive_files`] reshapes what the counts take from it.
#![deny(missing_docs)]

pub mod density;
pub mod detect;
pub mod dive_files;
pub mod error;
mod filters;
pub mod geometry;
pub mod gis;
pub mod mosaic_count;
pub mod multiview;
pub mod score;

pub use detect::{Detection, Raster, TargetConfig, TargetError, detect};
pub use error::DiveFileError;
pub use filters::erode_mask;
