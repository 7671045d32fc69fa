//! The rasters the check compares: a north-up GeoTIFF's first image as grey levels with its coverage and
//! georeference, and the truth resampled onto the mosaic's grid.

use super::plane::{box_down, fill_plane};
use crate::MosaicError;
use std::path::Path;

/// A north-up raster in a projected CRS (a GeoTIFF's first image): grey levels, coverage, geotransform.
#[derive(Debug, Clone, PartialEq)]
pub struct GeoRaster {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Grey levels, row-major.
    pub gray: Vec<f32>,
    /// Covered pixels (alpha > 0; all when the raster has no alpha).
    pub valid: Vec<bool>,
    /// Easting of the top-left corner of pixel (0, 0), m.
    pub origin_easting_m: f64,
    /// Northing of the top-left corner of pixel (0, 0), m.
    pub origin_northing_m: f64,
    /// Pixel side, m.
    pub pixel_size_m: f64,
    /// The projected CRS's EPSG code, when the GeoTIFF names one.
    pub epsg: Option<u32>,
}

impl GeoRaster {
    /// Continuous pixel coordinates (column, row; pixel centres at integers) of a projected point.
    pub fn pixel_of(&self, easting_m: f64, northing_m: f64) -> (f64, f64) {
        (
            (easting_m - self.origin_easting_m) / self.pixel_size_m - 0.5,
            (self.origin_northing_m - northing_m) / self.pixel_size_m - 0.5,
        )
    }

    /// The projected point (easting, northing) of continuous pixel coordinates.
    pub fn point_of(&self, col: f64, row: f64) -> (f64, f64) {
        (
            self.origin_easting_m + (col + 0.5) * self.pixel_size_m,
            self.origin_northing_m - (row + 0.5) * self.pixel_size_m,
        )
    }

    /// Bilinear sample at continuous pixel coordinates; `None` outside the coverage.
    pub fn sample(&self, col: f64, row: f64) -> Option<f32> {
        if !(col >= 0.0 && row >= 0.0) {
            return None;
        }
        let (c0, r0) = (col.floor() as usize, row.floor() as usize);
        if c0 + 1 >= self.width || r0 + 1 >= self.height {
            // The last row/column: exact hits only.
            let (c, r) = (col.round() as usize, row.round() as usize);
            let exact = (col - c as f64).abs() < 1e-9 && (row - r as f64).abs() < 1e-9;
            if exact && c < self.width && r < self.height && self.valid[r * self.width + c] {
                return Some(self.gray[r * self.width + c]);
            }
            return None;
        }
        let (fx, fy) = ((col - c0 as f64) as f32, (row - r0 as f64) as f32);
        let k = r0 * self.width + c0;
        let w = self.width;
        if !(self.valid[k] && self.valid[k + 1] && self.valid[k + w] && self.valid[k + w + 1]) {
            return None;
        }
        let g = &self.gray;
        let top = g[k] + (g[k + 1] - g[k]) * fx;
        let bot = g[k + w] + (g[k + w + 1] - g[k + w]) * fx;
        Some(top + (bot - top) * fy)
    }

    /// The raster averaged over `k × k` blocks (same corner, pixel `k` times larger); a block is covered
    /// only when all its pixels are.
    pub fn box_down(&self, k: usize) -> GeoRaster {
        let k = k.max(1);
        let img = box_down(&self.gray, &self.valid, self.width, self.height, k);
        GeoRaster {
            width: img.w,
            height: img.h,
            gray: img.v,
            valid: img.ok,
            origin_easting_m: self.origin_easting_m,
            origin_northing_m: self.origin_northing_m,
            pixel_size_m: self.pixel_size_m * k as f64,
            epsg: self.epsg,
        }
    }
}

/// Reads the first (full-resolution) image of an 8-bit grey (optionally grey + alpha) north-up GeoTIFF
/// with square pixels ([`geo::geotiff::read`]); a rotated or colour raster is refused, naming the file.
pub fn read_geotiff(path: &Path) -> Result<GeoRaster, MosaicError> {
    use geo::geotiff::GeoTiffError;
    let img = geo::geotiff::read(path).map_err(|e| {
        let reason = match e {
            GeoTiffError::Read { problem, .. } => problem.to_string(),
            GeoTiffError::Io { source, .. } => source.to_string(),
            other => other.to_string(),
        };
        MosaicError::Image {
            file: path.to_path_buf(),
            reason,
        }
    })?;
    GeoRaster::from_geo_image(img, path)
}

impl GeoRaster {
    /// The raster of a GeoTIFF image read by [`geo::geotiff::read`]: 8-bit grey or grey + alpha, north-up
    /// with square pixels; anything else is refused, naming `file` (where the image was read from).
    pub fn from_geo_image(img: geo::geotiff::GeoImage, file: &Path) -> Result<GeoRaster, MosaicError> {
        use geo::geotiff::{Layout, Samples};
        let refuse = |reason: String| MosaicError::Image {
            file: file.to_path_buf(),
            reason,
        };
        let t = img.georef.transform;
        let px = t.north_up_pixel_m().ok_or_else(|| {
            refuse(format!(
                "pixels must be square, positive and north-up, geotransform = {:?}",
                t.0
            ))
        })?;
        let Samples::U8(data) = img.samples else {
            return Err(refuse("expected 8-bit samples".into()));
        };
        let (gray, valid): (Vec<f32>, Vec<bool>) = match img.layout {
            Layout::GrayAlpha => data.chunks_exact(2).map(|p| (p[0] as f32, p[1] > 0)).unzip(),
            Layout::Gray => data.iter().map(|&g| (g as f32, true)).unzip(),
            other => return Err(refuse(format!("unsupported colour type {other:?}"))),
        };
        Ok(GeoRaster {
            width: img.width,
            height: img.height,
            gray,
            valid,
            origin_easting_m: t.0[0],
            origin_northing_m: t.0[3],
            pixel_size_m: px,
            epsg: match img.georef.crs {
                Some(geo::geotiff::Crs::Projected(c)) => Some(c),
                _ => None,
            },
        })
    }
}

/// Resamples `truth` onto `mosaic`'s grid (bilinear, after a box prefilter when the truth is much finer),
/// through both georeferences.
pub fn resample_onto(truth: &GeoRaster, mosaic: &GeoRaster) -> (Vec<f32>, Vec<bool>) {
    let k = (mosaic.pixel_size_m / truth.pixel_size_m).floor() as usize;
    let pre;
    let src = if k >= 2 {
        pre = truth.box_down(k);
        &pre
    } else {
        truth
    };
    let p = fill_plane(mosaic.width, mosaic.height, |c, r| {
        let (e, nth) = mosaic.point_of(c as f64, r as f64);
        let (tc, tr) = src.pixel_of(e, nth);
        src.sample(tc, tr).map_or((0.0, false), |g| (g, true))
    });
    (p.v, p.ok)
}
