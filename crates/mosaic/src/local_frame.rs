//! The products of a mosaic without navigation in its local engineering frame {L}
//! ([`crate::inputs::unnavigated_inputs`]): the GeoTIFFs the pipeline wrote on its carrier grid (UTM
//! zone 31 on its central meridian, [`crate::inputs::CARRIER_ORIGIN`]) are re-stated in {L}, and
//! `mosaic.json` says what the frame and the scale are.
//!
//! Key decision: the pipeline plans and writes every raster on a UTM grid; rather than a second writer,
//! the three georeferencing tags of the written file are rewritten in place (same types, same counts, so
//! no byte moves): `ModelPixelScale` and `ModelTiepoint` in {L} (east = x, north = y; metres, or the
//! first frame's pixels when the scale is unknown), and a GeoKey directory of a user-defined model
//! (`GTModelTypeGeoKey` = 32767), which GDAL reads as a local engineering CRS (`LOCAL_CS`) in the
//! units of `ProjLinearUnitsGeoKey` (9001 metre; for pixels user-defined, 32767). The carrier sits where
//! UTM's convergence is 0 and its scale constant to 1e-10, so {L} is the grid's exact affine image. No
//! TIFF crate edits tags in place, hence the few lines of hand-written TIFF here.

use crate::output::GeoGrid;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// `ModelPixelScaleTag`.
const TAG_PIXEL_SCALE: u16 = 33550;
/// `ModelTiepointTag`.
const TAG_TIEPOINT: u16 = 33922;
/// `GeoKeyDirectoryTag`.
const TAG_GEOKEYS: u16 = 34735;
/// GeoTIFF's "user-defined" key value.
const USER_DEFINED: u16 = 32767;
/// EPSG's metre.
const METRE: u16 = 9001;

/// The GeoKey directory of {L}: version 1.1.0, four keys as the writer's (model user-defined, pixels as
/// areas, projected CRS user-defined, linear unit metre or user-defined).
fn local_geokeys(metric: bool) -> [u16; 20] {
    let unit = if metric { METRE } else { USER_DEFINED };
    [
        1,
        1,
        0,
        4,
        1024,
        0,
        1,
        USER_DEFINED,
        1025,
        0,
        1,
        1,
        3072,
        0,
        1,
        USER_DEFINED,
        3076,
        0,
        1,
        unit,
    ]
}

/// Why a product could not be re-stated in {L}.
#[derive(Debug, thiserror::Error)]
pub enum LocalFrameError {
    /// Reading or writing the file.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not the GeoTIFF the pipeline writes.
    #[error("{}: {reason}", file.display())]
    Format {
        /// The file.
        file: PathBuf,
        /// Why.
        reason: String,
    },
}

/// {L}'s georeference of a grid: the top-left corner of pixel (0, 0) (east, north) and the pixel's
/// size, in `unit_m` metres.
pub fn local_georeference(grid: &GeoGrid, unit_m: f64) -> ([f64; 2], [f64; 2]) {
    let p = &grid.grid.pixel_to_world;
    // pixel_to_world is at pixel centres; the corner is half a pixel up and left.
    let corner = |r: &[f64; 3]| r[2] - 0.5 * r[0] - 0.5 * r[1];
    (
        [corner(&p[1]) / unit_m, corner(&p[0]) / unit_m],
        [p[1][0].hypot(p[0][0]) / unit_m, p[0][1].hypot(p[1][1]) / unit_m],
    )
}

/// Rewrites the georeference of the GeoTIFF `tif` (written on `grid`) in {L}, in units of `unit_m`
/// metres (1 for metres; `metric` false: pixels of the first frame, `unit_m` the nominal pixel size).
pub fn restate_geotiff(tif: &Path, grid: &GeoGrid, unit_m: f64, metric: bool) -> Result<(), LocalFrameError> {
    let io = |source| LocalFrameError::Io {
        file: tif.to_path_buf(),
        source,
    };
    let bad = |reason: &str| LocalFrameError::Format {
        file: tif.to_path_buf(),
        reason: reason.to_string(),
    };
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(tif)
        .map_err(io)?;
    let mut head = [0u8; 16];
    f.read_exact(&mut head).map_err(io)?;
    if &head[0..2] != b"II" {
        return Err(bad("not a little-endian TIFF"));
    }
    let big = match u16::from_le_bytes([head[2], head[3]]) {
        42 => false,
        43 => true,
        _ => return Err(bad("not a TIFF")),
    };
    let ifd = if big {
        u64::from_le_bytes(head[8..16].try_into().unwrap_or([0; 8]))
    } else {
        u64::from(u32::from_le_bytes(head[4..8].try_into().unwrap_or([0; 4])))
    };
    f.seek(SeekFrom::Start(ifd)).map_err(io)?;
    let count = if big {
        let mut b = [0u8; 8];
        f.read_exact(&mut b).map_err(io)?;
        u64::from_le_bytes(b)
    } else {
        let mut b = [0u8; 2];
        f.read_exact(&mut b).map_err(io)?;
        u64::from(u16::from_le_bytes(b))
    };
    let entry = if big { 20 } else { 12 };
    let mut entries = vec![0u8; (count as usize).saturating_mul(entry)];
    f.read_exact(&mut entries).map_err(io)?;
    // Each tag's value count and where its values are (all three are too long to sit in the entry).
    let place = |tag: u16| -> Option<(u64, u64)> {
        entries.chunks_exact(entry).find_map(|e| {
            (u16::from_le_bytes([e[0], e[1]]) == tag).then(|| {
                if big {
                    (
                        u64::from_le_bytes(e[4..12].try_into().unwrap_or([0; 8])),
                        u64::from_le_bytes(e[12..20].try_into().unwrap_or([0; 8])),
                    )
                } else {
                    (
                        u64::from(u32::from_le_bytes(e[4..8].try_into().unwrap_or([0; 4]))),
                        u64::from(u32::from_le_bytes(e[8..12].try_into().unwrap_or([0; 4]))),
                    )
                }
            })
        })
    };
    let (corner, size) = local_georeference(grid, unit_m);
    let scale = [size[0], size[1], 0.0];
    let tie = [0.0, 0.0, 0.0, corner[0], corner[1], 0.0];
    let keys = local_geokeys(metric);
    let (Some(ps), Some(tp), Some(gk)) = (place(TAG_PIXEL_SCALE), place(TAG_TIEPOINT), place(TAG_GEOKEYS))
    else {
        return Err(bad("no GeoTIFF georeference tags in its first directory"));
    };
    if ps.0 != 3 || tp.0 != 6 || gk.0 != keys.len() as u64 {
        return Err(bad(
            "its georeference tags are not the pipeline's (3 scales, 1 tie point, 4 GeoKeys)",
        ));
    }
    let doubles = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let shorts: Vec<u8> = keys.iter().flat_map(|x| x.to_le_bytes()).collect();
    for (at, bytes) in [(ps.1, doubles(&scale)), (tp.1, doubles(&tie)), (gk.1, shorts)] {
        f.seek(SeekFrom::Start(at)).map_err(io)?;
        f.write_all(&bytes).map_err(io)?;
    }
    f.sync_all().map_err(io)
}

/// Adds `value` under `key` at the top of the JSON object in `json` (`mosaic.json`), keeping the rest.
pub fn annotate_json(json: &Path, key: &str, value: serde_json::Value) -> Result<(), LocalFrameError> {
    let io = |source| LocalFrameError::Io {
        file: json.to_path_buf(),
        source,
    };
    let text = std::fs::read_to_string(json).map_err(io)?;
    let mut doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| LocalFrameError::Format {
        file: json.to_path_buf(),
        reason: e.to_string(),
    })?;
    let Some(obj) = doc.as_object_mut() else {
        return Err(LocalFrameError::Format {
            file: json.to_path_buf(),
            reason: "not a JSON object".into(),
        });
    };
    obj.insert(key.to_string(), value);
    let out = serde_json::to_string_pretty(&doc).map_err(|e| LocalFrameError::Format {
        file: json.to_path_buf(),
        reason: e.to_string(),
    })?;
    std::fs::write(json, out).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_local_georeference_is_the_grid_corner() {
        let grid = GeoGrid {
            grid: crate::blend::MosaicGrid {
                width: 10,
                height: 5,
                // north = 2 − 0.01 (row + ½)... at pixel centres; east = −1 + 0.01 col.
                pixel_to_world: [[0.0, -0.01, 2.0 - 0.005], [0.01, 0.0, -1.0 + 0.005]],
            },
            zone: 31,
            north: true,
            epsg: 32631,
            origin_easting_m: 0.0,
            origin_northing_m: 0.0,
            pixel_size_m: 0.01,
            affine_residual_m: 0.0,
        };
        let (corner, size) = local_georeference(&grid, 1.0);
        assert!(
            (corner[0] + 1.0).abs() < 1e-12 && (corner[1] - 2.0).abs() < 1e-12,
            "{corner:?}"
        );
        assert!((size[0] - 0.01).abs() < 1e-12 && (size[1] - 0.01).abs() < 1e-12);
        let (corner, size) = local_georeference(&grid, 1e-3);
        assert!((corner[0] + 1000.0).abs() < 1e-9 && (size[0] - 10.0).abs() < 1e-9);
    }
}
