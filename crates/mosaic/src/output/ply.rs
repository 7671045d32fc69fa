//! `mosaic-ties.ply`: the bundle adjustment's tie points as a point cloud in the mosaic's UTM zone, for
//! CloudCompare, PDAL, Meshlab or QGIS's point-cloud layer.
//!
//! Key decision: binary little-endian PLY with `double` coordinates — easting, northing and elevation
//! (metres, z up: minus the depth below the surface) — because a UTM northing of millions of metres in
//! a `float` is off by decimetres. Each point keeps how many images see it and its reprojection RMS;
//! tie points carry no colour, so the file has none. The format is a text header and fixed-size records,
//! written here by hand: no maintained PLY crate is among the project's dependencies, and the header is
//! a dozen lines. The file is written under a temporary name and renamed when complete.

use super::{GeoGrid, OutputError};
use crate::bundle::TiePoint;
use std::io::Write;
use std::path::Path;

/// Writes `ties` to `path` (see the module doc); returns the points written.
pub fn write_ties_ply(ties: &[TiePoint], grid: &GeoGrid, path: &Path) -> Result<usize, OutputError> {
    let write_err = |reason: String| OutputError::Write {
        path: path.to_path_buf(),
        reason,
    };
    let mut body = Vec::with_capacity(ties.len() * 32);
    for t in ties {
        let (e, n) = grid.utm_of_world(t.position[0], t.position[1])?;
        for v in [e, n, -t.position[2]] {
            body.extend_from_slice(&v.to_le_bytes());
        }
        body.extend_from_slice(&t.views.to_le_bytes());
        body.extend_from_slice(&t.rms_px.to_le_bytes());
    }
    let header = format!(
        "ply\nformat binary_little_endian 1.0\n\
         comment INSPECSUB tie points of the bundle adjustment\n\
         comment crs EPSG:{epsg} (x easting, y northing, z elevation = minus the depth below the surface, metres)\n\
         element vertex {count}\n\
         property double x\nproperty double y\nproperty double z\n\
         property uint views\nproperty float rms_px\n\
         end_header\n",
        epsg = grid.epsg,
        count = ties.len()
    );
    let mut file = dive_io::folder::AtomicFile::create(path).map_err(|e| write_err(e.to_string()))?;
    file.write_all(header.as_bytes())
        .and_then(|()| file.write_all(&body))
        .map_err(|e| write_err(e.to_string()))?;
    file.commit().map_err(|e| write_err(e.to_string()))?;
    Ok(ties.len())
}
