//! The mosaic count as GIS layers (`docs/gis-layers.md`): `targets.geojson`, the shells as points, and
//! `density.tif`, shells per m² on the mosaic's UTM grid.
//!
//! Key decisions:
//! - A shell's place on the map is that of the mosaic pixel it was found at ([`GeoGrid::utm_of_pixel`]),
//!   so a target's easting and northing fall on the shell in `mosaic.tif` by construction, and its
//!   latitude and longitude are that point's exact inverse projection.
//! - `targets.geojson` is RFC 7946: WGS84 longitude, latitude, no CRS member (GDAL/OGR reports WGS 84);
//!   the mosaic's easting, northing and EPSG code are properties, with every column of `targets.csv`.
//! - `density.tif`'s cells are whole blocks of mosaic pixels from the mosaic's origin (the same grid
//!   family), and a cell's density is its shells over the area the count looked at in it (the pixels
//!   it could count on: covered and on measured relief), not over the cell's area, so a cell at the
//!   mosaic's edge is not diluted by bottom nobody saw. A cell less than half looked at is nodata: its
//!   density would rest on too little bottom.

use crate::error::DiveFileError;
use dive_io::folder::{TargetRow, write_atomic};
use geo::geotiff::{CogWriter, FloatBand, GeoTiffSpec};
use mosaic::output::{GeoGrid, NODATA, OutputConfig};
use serde_json::{Value, json};
use std::path::Path;

/// Writes `rows` (the rows of `targets.csv`) to `path` as GeoJSON points.
pub fn write_targets_geojson(path: &Path, rows: &[TargetRow]) -> Result<(), DiveFileError> {
    let number = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    let features: Vec<Value> = rows
        .iter()
        .enumerate()
        .map(|(id, t)| {
            json!({
                "type": "Feature",
                "id": id,
                "geometry": {
                    "type": "Point",
                    "coordinates": [
                        (t.longitude_deg * 1e9).round() / 1e9,
                        (t.latitude_deg * 1e9).round() / 1e9,
                    ],
                },
                "properties": {
                    "x": number(t.x),
                    "y": number(t.y),
                    "easting_m": number(t.easting_m),
                    "northing_m": number(t.northing_m),
                    "epsg": t.epsg,
                    "diameter_m": number(t.diameter_m),
                    "width_m": number(t.width_m),
                    "heading_deg": number(t.heading_deg),
                    "contrast": number(t.contrast),
                    "snr": number(t.snr),
                },
            })
        })
        .collect();
    let doc = json!({ "type": "FeatureCollection", "name": "targets", "features": features });
    let text = serde_json::to_string(&doc).map_err(|e| DiveFileError::file(path, e))?;
    Ok(write_atomic(path, text.as_bytes())?)
}

/// What [`write_density_tif`] wrote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DensityRaster {
    /// Cell side, m (a whole number of mosaic pixels).
    pub cell_m: f64,
    /// Columns, rows.
    pub size: (u32, u32),
    /// Cells with a density.
    pub cells_with_data: u64,
}

/// Writes `density.tif`: the shells at mosaic pixels `found` (column, row) per m² of the pixels `valid`
/// (row-major over the mosaic), in cells of about `cell_m` on `grid`'s family.
pub fn write_density_tif(
    path: &Path,
    found: &[(f64, f64)],
    valid: &[bool],
    grid: &GeoGrid,
    cell_m: f64,
) -> Result<DensityRaster, DiveFileError> {
    let (w, h) = (grid.grid.width, grid.grid.height);
    if valid.len() != w * h {
        return Err(DiveFileError::file(
            path,
            "coverage mask differs from the mosaic's grid",
        ));
    }
    let k = (cell_m / grid.pixel_size_m).round().max(1.0) as usize;
    let (cols, rows) = (w.div_ceil(k), h.div_ceil(k));
    let mut looked = vec![0u64; cols * rows];
    for (i, _) in valid.iter().enumerate().filter(|v| *v.1) {
        looked[(i / w / k) * cols + (i % w) / k] += 1;
    }
    let mut shells = vec![0u64; cols * rows];
    for &(c, r) in found {
        let (c, r) = (c.round(), r.round());
        if c >= 0.0 && r >= 0.0 && (c as usize) < w && (r as usize) < h {
            shells[(r as usize / k) * cols + c as usize / k] += 1;
        }
    }
    let px_area = grid.pixel_size_m * grid.pixel_size_m;
    let half = (k * k) as u64 / 2;
    let mut with_data = 0u64;
    let values: Vec<f32> = looked
        .iter()
        .zip(&shells)
        .map(|(&n, &s)| {
            if n > 0 && n >= half {
                with_data += 1;
                (s as f64 / (n as f64 * px_area)) as f32
            } else {
                NODATA
            }
        })
        .collect();
    let too_big = || DiveFileError::file(path, "density raster too large");
    let out = OutputConfig::default();
    let spec = GeoTiffSpec {
        width: u32::try_from(cols).map_err(|_| too_big())?,
        height: u32::try_from(rows).map_err(|_| too_big())?,
        epsg: grid.epsg,
        origin_easting_m: grid.origin_easting_m,
        origin_northing_m: grid.origin_northing_m,
        pixel_size_m: k as f64 * grid.pixel_size_m,
        tile_px: out.tile_px,
        deflate_level: out.deflate_level,
    };
    let band = FloatBand {
        nodata: NODATA,
        description: "zebra mussels per square metre".into(),
        unit: "1/m2".into(),
    };
    let geotiff = |e: geo::geotiff::GeoTiffError| DiveFileError::file(path, e);
    let mut writer = CogWriter::float32(path, spec, band).map_err(geotiff)?;
    writer.write_f32_rows(&values, rows).map_err(geotiff)?;
    writer.finish().map_err(geotiff)?;
    Ok(DensityRaster {
        cell_m: k as f64 * grid.pixel_size_m,
        size: (cols as u32, rows as u32),
        cells_with_data: with_data,
    })
}
