//! The mosaic's inputs, in each shape a user brings: a dive folder ([`dive_inputs`]: `nav.csv` from
//! the navigator, the log's altitude and image events, `camera.toml`) or a user's own images and
//! navigation ([`user_inputs`]: `images.csv`, a geodetic `nav.csv`, `camera.toml`; see
//! `docs/mosaic-inputs.md`), or a folder of frames that each carry a GeoTIFF georeference
//! ([`frames_inputs`]), or images without navigation ([`unnavigated_inputs`]: a folder or an
//! `images.csv`, chained into a layout in a local frame; ground control ties it to the map,
//! [`gcps`]). Each gives one [`PoseInput`] per image and the names of the images that
//! could not be given one.
//!
//! Key decision: the tables are read by column name, and every value is checked where it is read, so an
//! error names the file, the line and the column; an image that cannot be placed is listed in
//! [`MosaicInputs::left_out`] with its reason, never dropped silently.

mod chain;
mod dive;
mod frames;
pub mod gcps;
mod series;
mod unnavigated;
mod user;
mod video;

pub use chain::{ChainLink, similarity_b_to_a};
pub use dive::dive_inputs;
pub use frames::{FramePrior, frame_files, frames_inputs};
pub use unnavigated::{
    CARRIER_GRID_SCALE, CARRIER_ORIGIN, Layout, NOMINAL_PIXEL_M, Scale, reseed_from_placements,
    sequence_files, unnavigated_inputs,
};
pub use user::{CameraSource, user_inputs};
pub use video::{
    DEFAULT_KEYFRAME_OVERLAP, KEYFRAME_OVERLAP_RANGE, Keyframe, VideoKeyframes, video_keyframes,
};

use crate::PoseInput;
use std::path::PathBuf;
use types::CameraModel;

/// What the pipeline needs, from either kind of input.
#[derive(Debug, Clone)]
pub struct MosaicInputs {
    /// One pose prior per image, in time order of the source.
    pub poses: Vec<PoseInput>,
    /// The camera.
    pub camera: CameraModel,
    /// What is known of the camera: it decides what the bundle adjustment estimates, unless
    /// `[register.bundle] estimate_focal` says otherwise.
    pub calibration: CameraPrior,
    /// The local frame {W} the poses are in (its origin georeferences the mosaic).
    pub frame: geo::LocalFrame,
    /// Images that could not be given a pose, each with the reason.
    pub left_out: Vec<String>,
}

/// What the inputs know of the camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraPrior {
    /// A calibration: nothing of the camera is estimated.
    Calibrated,
    /// A default field of view and no distortion, a guess: the focal length and the radial distortion
    /// are estimated.
    FieldOfView,
    /// The ground pixel size is known (georeferenced frames), the focal length is only the unit the
    /// cameras' heights above the bottom are given in: the radial distortion is estimated, the focal
    /// length held (estimated with it, it trades against those heights, which the frames fix).
    PixelSize,
}

/// What is wrong with an input file; every variant names the file, and the line and column where one
/// value is at fault.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The file could not be read.
    #[error("reading {}: {source}", file.display())]
    Read {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not what its format says (CSV syntax, TOML syntax, a type).
    #[error("{}: {reason}", file.display())]
    Format {
        /// The file.
        file: PathBuf,
        /// Why.
        reason: String,
    },
    /// A table lacks a column it needs.
    #[error("{}: line 1: missing required column `{column}` (the header has: {header})", file.display())]
    MissingColumn {
        /// The file.
        file: PathBuf,
        /// The missing column.
        column: String,
        /// The columns the header has, sorted, comma-separated.
        header: String,
    },
    /// One value of a table is unusable.
    #[error("{}: line {line}, column {column} (`{name}`): {reason}", file.display())]
    Field {
        /// The file.
        file: PathBuf,
        /// The line (1 is the header).
        line: u64,
        /// The column, from 1.
        column: usize,
        /// The column's name.
        name: String,
        /// Why.
        reason: String,
    },
    /// One line of a table is unusable as a whole.
    #[error("{}: line {line}: {reason}", file.display())]
    Line {
        /// The file.
        file: PathBuf,
        /// The line.
        line: u64,
        /// Why.
        reason: String,
    },
    /// A file of the dive folder (a table, `camera.toml`) could not be read.
    #[error(transparent)]
    Folder(#[from] dive_io::FolderError),
    /// The dive log could not be read, or lacks what the mosaic needs.
    #[error("{}: {reason}", file.display())]
    Log {
        /// The log file (or the dive folder when the log could not be opened).
        file: PathBuf,
        /// Why.
        reason: String,
    },
}
