//! `mosaic-dsm.tif`: the bottom's height map the mosaic was ortho-rectified on, as a GIS reads a
//! terrain model — one Float32 band of depth below the surface (m, positive down), a nodata value where
//! the relief was not measured, in the mosaic's CRS.
//!
//! Key decision: the raster is of the mosaic's grid family — the same CRS and origin, a cell of a whole
//! number of mosaic pixels (the nearest to the height map's own cell) — so a DSM cell covers exactly
//! `k × k` mosaic pixels and the two layers overlay without resampling. Each cell takes the height
//! map's bilinear depth at its centre where the map is trusted ([`HeightMap::supports`]: near tie
//! points, or in a hole they enclose); the membrane's extension beyond the measured relief, which the
//! mosaic may draw on, is a guess and is nodata here (the mosaic's quality raster says where it drew on
//! it).

use super::{GeoGrid, OutputConfig, OutputError};
use crate::geotiff::{CogWriter, GeoTiffSpec};
use crate::surface::HeightMap;
use geo::geotiff::FloatBand;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The value of `mosaic-dsm.tif`'s and `density.tif`'s pixels without data.
pub const NODATA: f32 = -9999.0;

/// What [`write_dsm`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DsmSummary {
    /// The file.
    pub path: PathBuf,
    /// Cell side, m (a whole number of mosaic pixels).
    pub cell_m: f64,
    /// Mosaic pixels per cell side.
    pub cell_px: u32,
    /// Columns, rows.
    pub size: (u32, u32),
    /// Cells with a depth.
    pub cells_with_depth: u64,
}

/// Writes `map` as a Float32 COG on `grid`'s family to `path`.
pub fn write_dsm(
    map: &HeightMap,
    grid: &GeoGrid,
    output: &OutputConfig,
    path: &Path,
) -> Result<DsmSummary, OutputError> {
    let k = (map.cell_m() / grid.pixel_size_m).round().max(1.0);
    let too_big = |what: &str| OutputError::Grid(format!("height map raster too {what}"));
    let cols = u32::try_from(grid.grid.width.div_ceil(k as usize)).map_err(|_| too_big("wide"))?;
    let rows = u32::try_from(grid.grid.height.div_ceil(k as usize)).map_err(|_| too_big("tall"))?;
    let spec = GeoTiffSpec {
        width: cols,
        height: rows,
        epsg: grid.epsg,
        origin_easting_m: grid.origin_easting_m,
        origin_northing_m: grid.origin_northing_m,
        pixel_size_m: k * grid.pixel_size_m,
        tile_px: output.tile_px,
        deflate_level: output.deflate_level,
    };
    let band = FloatBand {
        nodata: NODATA,
        description: "depth below the surface".into(),
        unit: "m".into(),
    };
    let mut writer = CogWriter::float32(path, spec, band)?;
    let mut row = vec![NODATA; cols as usize];
    let mut with_depth = 0u64;
    for r in 0..rows {
        for (c, v) in row.iter_mut().enumerate() {
            // The cell's centre in mosaic pixels: cell (c, r) covers pixels [c·k, (c + 1)·k).
            let (pc, pr) = ((c as f64 + 0.5) * k - 0.5, (f64::from(r) + 0.5) * k - 0.5);
            let (n, e) = grid.grid.world(pc, pr);
            let d = if map.supports(n, e) {
                map.depth_at(n, e)
            } else {
                f64::NAN
            };
            *v = if d.is_finite() {
                with_depth += 1;
                d as f32
            } else {
                NODATA
            };
        }
        writer.write_f32_rows(&row, 1)?;
    }
    writer.finish()?;
    Ok(DsmSummary {
        path: path.to_path_buf(),
        cell_m: k * grid.pixel_size_m,
        cell_px: k as u32,
        size: (cols, rows),
        cells_with_depth: with_depth,
    })
}
