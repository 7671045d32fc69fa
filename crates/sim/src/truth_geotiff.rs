//! The truth orthophoto as a GeoTIFF in the survey's UTM zone (issue 3, item 6): what a perfect mosaic of
//! the dive would be, in the same map grid the mosaic pipeline writes, so the two compare pixel by pixel.
//!
//! The pixel grid is north-up in UTM (easting, northing), not in {W}: at Mequinenza the UTM grid is turned
//! by the meridian convergence (about −1.8° in zone 31) against the local north, so the bottom is resampled.
//! Each pixel centre goes UTM → {W} through a bilinear map fitted on the corners of the area, exact to well
//! under a micrometre over tens of metres (the projection's scale changes by ~1e-8 per metre there), and the
//! albedo is read through a 1-pixel footprint so the texture does not alias.
//!
//! The file is a plain strip GeoTIFF ([`geo::geotiff::write_gray_strips`]): a truth file, not a product,
//! so no tiles and no overviews.

use crate::world::{Area, Seabed};
use geo::LocalFrame;
use geo::geotiff::NorthUp;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where a truth GeoTIFF lies on the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UtmOrthophotoInfo {
    /// The file, relative to the dive folder.
    pub file: String,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// The UTM zone's EPSG code, the top-left corner and the pixel side (written as the fields
    /// `epsg`, `origin_easting_m`, `origin_northing_m`, `pixel_size_m`).
    #[serde(flatten)]
    pub place: NorthUp,
    /// Pixel value = round(255 · albedo).
    pub encoding: String,
}

/// Why the truth GeoTIFF could not be written.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    /// A geodetic conversion failed.
    #[error("truth orthophoto: {0}")]
    Geo(#[from] geo::GeoError),
    /// The area is empty or the raster would be absurdly large.
    #[error("truth orthophoto: {0}")]
    Size(String),
    /// The GeoTIFF could not be written.
    #[error(transparent)]
    GeoTiff(#[from] geo::geotiff::GeoTiffError),
    /// The file could not be written.
    #[error("{path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

/// Largest raster written, pixels (a 20 × 20 m area at 1 mm/px is 4e8).
const MAX_PIXELS: u64 = 600_000_000;

/// Writes `truth/orthophoto_utm.tif` (+ `.json`) under `dive` covering the {W} rectangle `area` at
/// `pixel_size_m`, in the UTM zone of the dive's origin.
pub fn write_utm_orthophoto(
    seabed: &Seabed,
    local: &LocalFrame,
    area: &Area,
    pixel_size_m: f64,
    dive: &Path,
) -> Result<UtmOrthophotoInfo, TruthError> {
    if !crate::positive(pixel_size_m)
        || !crate::positive(area.north_len_m)
        || !crate::positive(area.east_len_m)
    {
        return Err(TruthError::Size("empty area or non-positive pixel size".into()));
    }
    let zone = geo::standard_zone(&local.origin())?;
    let north_hemi = local.origin().latitude_deg >= 0.0;
    let utm_of = |x: f64, y: f64| geo::to_utm_zone(&local.to_geodetic([x, y, 0.0]), zone, north_hemi);
    let (n0, e0) = (area.north_min_m, area.east_min_m);
    let (n1, e1) = (n0 + area.north_len_m, e0 + area.east_len_m);
    let corners = [utm_of(n0, e0)?, utm_of(n0, e1)?, utm_of(n1, e0)?, utm_of(n1, e1)?];
    let px = pixel_size_m;
    let emin = (corners.iter().map(|u| u.easting_m).fold(f64::INFINITY, f64::min) / px).floor() * px;
    let emax = (corners
        .iter()
        .map(|u| u.easting_m)
        .fold(f64::NEG_INFINITY, f64::max)
        / px)
        .ceil()
        * px;
    let nmin = (corners.iter().map(|u| u.northing_m).fold(f64::INFINITY, f64::min) / px).floor() * px;
    let nmax = (corners
        .iter()
        .map(|u| u.northing_m)
        .fold(f64::NEG_INFINITY, f64::max)
        / px)
        .ceil()
        * px;
    let width = ((emax - emin) / px).round() as u64;
    let height = ((nmax - nmin) / px).round() as u64;
    if width == 0 || height == 0 || width * height > MAX_PIXELS {
        return Err(TruthError::Size(format!("{width} × {height} pixels")));
    }
    // {W} position of the four corners of the UTM rectangle, for the bilinear map.
    let ned_of = |e: f64, n: f64| -> Result<[f64; 2], TruthError> {
        let g = geo::from_utm(&geo::Utm {
            zone,
            north: north_hemi,
            easting_m: e,
            northing_m: n,
        })?;
        let p = local.to_ned(&types::Geodetic {
            height_m: local.origin().height_m,
            ..g
        });
        Ok([p[0], p[1]])
    };
    let (tl, tr, bl, br) = (
        ned_of(emin, nmax)?,
        ned_of(emax, nmax)?,
        ned_of(emin, nmin)?,
        ned_of(emax, nmin)?,
    );
    let (w, h) = (width as usize, height as usize);
    let mut pixels = vec![0u8; w * h];
    pixels.par_chunks_mut(w).enumerate().for_each(|(j, row)| {
        let fy = (j as f64 + 0.5) / h as f64;
        let mut scan = seabed.albedo_scan(px);
        for (i, out) in row.iter_mut().enumerate() {
            let fx = (i as f64 + 0.5) / w as f64;
            let lerp = |k: usize| {
                let top = tl[k] + fx * (tr[k] - tl[k]);
                let bottom = bl[k] + fx * (br[k] - bl[k]);
                top + fy * (bottom - top)
            };
            let a = scan.at(lerp(0), lerp(1));
            *out = (255.0 * a).round().clamp(0.0, 255.0) as u8;
        }
    });

    let dir = dive.join("truth");
    let path = dir.join("orthophoto_utm.tif");
    let fail = |reason: String| TruthError::Write {
        path: path.clone(),
        reason,
    };
    std::fs::create_dir_all(&dir).map_err(|e| fail(e.to_string()))?;
    let place = NorthUp {
        epsg: geo::epsg_code(zone, north_hemi),
        origin_easting_m: emin,
        origin_northing_m: nmax,
        pixel_size_m: px,
    };
    geo::geotiff::write_gray_strips(&path, width as u32, height as u32, &pixels, &place)?;
    let info = UtmOrthophotoInfo {
        file: "truth/orthophoto_utm.tif".into(),
        width: width as u32,
        height: height as u32,
        place,
        encoding: "round(255*albedo)".into(),
    };
    let json = dir.join("orthophoto_utm.json");
    std::fs::write(&json, serde_json::to_string_pretty(&info).unwrap_or_default()).map_err(|e| {
        TruthError::Write {
            path: json.clone(),
            reason: e.to_string(),
        }
    })?;
    Ok(info)
}
