//! The photomosaic pipeline of the paper's §5: features → matching → registration → non-consecutive
//! pairs → global alignment → blending → georeferenced output.
//!
//! Key decision: every stage is a plain function over plain data, and the stages meet in one contract,
//! [`ImagePlacement`]: a homography from an image's *undistorted* pixel coordinates to metres in {W}.
//! Registration and alignment produce placements; blending and output consume them; a user with
//! placements from elsewhere can run the second half alone.

#![deny(missing_docs)]

use std::path::PathBuf;

// Registration half (§5.1–5.4).
pub mod align;
pub mod blend;
pub mod bundle;
pub mod digest;
pub mod direct;
pub mod features;
pub mod geotiff;
pub mod homography;
pub mod images;
pub mod inputs;
pub mod lighting;
pub mod local_frame;
pub mod matching;
pub mod output;
pub mod pairs;
pub mod pipeline;
pub mod poisson;
pub mod pose;
pub mod quality;
pub mod ransac;
pub mod register;
pub mod relief;
pub mod surface;
pub mod sweep;
pub mod truth_check;

pub use register::{PairKind, PairReport, PoseInput, RegisterConfig, Registration, register};

/// What can go wrong in the mosaic pipeline; every variant names the file or the item at fault.
#[derive(Debug, thiserror::Error)]
pub enum MosaicError {
    /// An image could not be read or decoded.
    #[error("cannot read image {file}: {reason}")]
    Image {
        /// The image file.
        file: PathBuf,
        /// Why.
        reason: String,
    },
    /// The input is unusable as given (empty, non-finite, inconsistent sizes).
    #[error("bad input: {0}")]
    BadInput(String),
    /// A cache file could not be written or read.
    #[error("feature cache {file}: {reason}")]
    Cache {
        /// The cache file.
        file: PathBuf,
        /// Why.
        reason: String,
    },
    /// The global alignment's linear system could not be solved.
    #[error("global alignment failed: {0}")]
    Alignment(String),
    /// The bundle adjustment was given an input it cannot read.
    #[error("bundle adjustment failed: {0}")]
    Bundle(#[from] bundle::BundleError),
}

/// Where one image lies on the bottom.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImagePlacement {
    /// The image file.
    pub file: PathBuf,
    /// Dive-clock time of the image, s.
    pub time: f64,
    /// Maps homogeneous undistorted pixel coordinates `[u, v, 1]` (pinhole with the camera's fx, fy, cx, cy;
    /// apply the camera's distortion to reach the stored pixel) to `[north, east, 1]` in {W}, metres.
    pub image_to_world: nalgebra::Matrix3<f64>,
    /// The camera that took the image, when the registration estimated it in 3D (the bundle adjustment):
    /// with a height map of the bottom the image is ortho-rectified through it instead of the plane that
    /// `image_to_world` stands for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<PlacedCamera>,
}

/// A camera in {W}: its optical centre (north, east, down, m) and its rotation camera frame → {W}
/// (row-major; camera x = image u, y = image v, z = the optical axis).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlacedCamera {
    /// North, east, down of the optical centre, m.
    pub centre: [f64; 3],
    /// Camera → {W}, row-major.
    pub r_wc: [f64; 9],
}
