//! The pipeline's checkpoint before the blend: everything the blend and the GIS layers take as input
//! (the registration with its tie points, the camera, the placements to draw, the height map, the grid),
//! saved in CBOR under a key that is the digest of everything it was computed from.
//!
//! Key decision: the checkpoint is trusted only when its key equals the one the caller computes from
//! the inputs' content and the configuration of every step before the blend; any other file (another
//! key, another format, a damaged one) is ignored and the steps are run again, so a checkpoint can
//! make a run faster but never different. CBOR, not JSON: it stores f64 and f32 bit for bit, NaN (the
//! height map's unknown nodes, the statistics' "not measured") included.

use crate::ImagePlacement;
use crate::bundle::TiePoint;
use crate::output::GeoGrid;
use crate::register::Registration;
use crate::relief::HeightMap;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Version of the checkpoint's layout: a file of another version is not read.
const FORMAT: u32 = 1;

/// What the blend starts from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prepared {
    /// The registration, with its tie points (which its own serialisation leaves out: the checkpoint
    /// keeps them beside it).
    pub registration: Registration,
    /// The camera of every step after the bundle adjustment (its estimate, or the input's).
    pub camera: types::CameraModel,
    /// The placements drawn into the mosaic.
    pub placements: Vec<ImagePlacement>,
    /// The height map the images are ortho-rectified on, if any.
    pub relief: Option<HeightMap>,
    /// The mosaic's grid.
    pub grid: GeoGrid,
}

#[derive(Serialize)]
struct Saving<'a> {
    format: u32,
    key: &'a str,
    prepared: &'a Prepared,
    tie_points: &'a [TiePoint],
}

#[derive(Deserialize)]
struct Loaded {
    format: u32,
    key: String,
    prepared: Prepared,
    tie_points: Vec<TiePoint>,
}

/// The checkpoint at `path` when it was saved under `key`; `None` when there is none, or another key's,
/// or one that cannot be read (said at debug level: recomputing is the remedy).
pub fn load(path: &Path, key: &str) -> Option<Prepared> {
    let file = std::fs::File::open(path).ok()?;
    match ciborium::from_reader::<Loaded, _>(std::io::BufReader::new(file)) {
        Ok(l) if l.format == FORMAT && l.key == key => {
            let mut prepared = l.prepared;
            prepared.registration.tie_points = l.tie_points;
            Some(prepared)
        }
        Ok(_) => None,
        Err(e) => {
            tracing::debug!("{}: not a readable checkpoint ({e}); recomputing", path.display());
            None
        }
    }
}

/// Saves `prepared` under `key` at `path` (written under a temporary name, renamed when complete).
pub fn save(path: &Path, key: &str, prepared: &Prepared) -> Result<(), dive_io::FolderError> {
    let mut bytes = Vec::new();
    ciborium::into_writer(
        &Saving {
            format: FORMAT,
            key,
            prepared,
            tie_points: &prepared.registration.tie_points,
        },
        &mut bytes,
    )
    .map_err(|e| dive_io::FolderError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })?;
    dive_io::folder::write_atomic(path, &bytes)
}
