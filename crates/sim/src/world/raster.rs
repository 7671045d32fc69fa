//! A bottom from a user's rasters: an orthophoto (albedo) and an optional height map.
//!
//! Raster convention (the one every orthophoto uses): north up, row 0 the northern edge, column 0 the
//! western edge; a raster is placed by the NED position of the centre of its top-left pixel and its
//! (square) pixel size. The albedo is sampled through a mip pyramid, trilinear in the footprint, so the
//! contract of [`super::Seabed::albedo_filtered`] holds for a raster exactly as for the procedural texture.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::WorldError;
use super::grid::HeightGrid;

/// Where a user's orthophoto and height map are and how they sit in {W}.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrthophotoSpec {
    /// The orthophoto: PNG or TIFF, grey or colour (converted to luma), 8 or 16 bit.
    pub albedo_path: PathBuf,
    /// Its pixel size, m.
    pub metres_per_pixel: f64,
    /// North of the centre of its top-left pixel, m.
    pub north_m: f64,
    /// East of the centre of its top-left pixel, m.
    pub east_m: f64,
    /// Optional height map: PNG or TIFF with one channel (8/16-bit integer or 32-bit float), the elevation
    /// above `bottom_depth_m`, up positive, in units of `height_scale_m`.
    #[serde(default)]
    pub height_path: Option<PathBuf>,
    /// Height map pixel size, m; default the orthophoto's.
    #[serde(default)]
    pub height_metres_per_pixel: Option<f64>,
    /// Height map top-left pixel centre (north, east), m; default the orthophoto's.
    #[serde(default)]
    pub height_origin_m: Option<[f64; 2]>,
    /// Metres per stored height unit. Default 1 (float maps in metres); e.g. 0.001 for 16-bit millimetres.
    #[serde(default = "one")]
    pub height_scale_m: f64,
    /// Depth (NED z) of elevation zero, m. Default 25.
    #[serde(default = "default_depth")]
    pub bottom_depth_m: f64,
}

fn one() -> f64 {
    1.0
}

fn default_depth() -> f64 {
    25.0
}

/// An albedo raster in memory, values in [0, 1], row-major, row 0 north.
#[derive(Debug, Clone, PartialEq)]
pub struct AlbedoRaster {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height * width` albedos.
    pub data: Vec<f32>,
    /// Pixel size, m.
    pub metres_per_pixel: f64,
    /// North of the top-left pixel centre, m.
    pub north_m: f64,
    /// East of the top-left pixel centre, m.
    pub east_m: f64,
}

/// A depth raster in memory (NED z, positive down), row-major, row 0 north.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightRaster {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height * width` depths, m.
    pub depth_m: Vec<f32>,
    /// Pixel size, m.
    pub metres_per_pixel: f64,
    /// North of the top-left pixel centre, m.
    pub north_m: f64,
    /// East of the top-left pixel centre, m.
    pub east_m: f64,
}

fn raster_err(path: &Path, reason: impl Into<String>) -> WorldError {
    WorldError::Raster {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Reads the rasters of `spec`.
pub fn load(spec: &OrthophotoSpec) -> Result<(AlbedoRaster, Option<HeightRaster>), WorldError> {
    let p = &spec.albedo_path;
    if !(spec.metres_per_pixel.is_finite() && spec.metres_per_pixel > 0.0) {
        return Err(raster_err(p, "metres_per_pixel must be positive"));
    }
    if !(spec.north_m.is_finite() && spec.east_m.is_finite() && spec.bottom_depth_m.is_finite()) {
        return Err(raster_err(p, "north_m, east_m and bottom_depth_m must be finite"));
    }
    let img = image::ImageReader::open(p)
        .map_err(|source| WorldError::Io {
            path: p.clone(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| WorldError::Io {
            path: p.clone(),
            source,
        })?
        .decode()
        .map_err(|source| WorldError::Image {
            path: p.clone(),
            source,
        })?;
    let luma = img.to_luma32f();
    let albedo = AlbedoRaster {
        width: luma.width() as usize,
        height: luma.height() as usize,
        data: luma.into_raw().into_iter().map(|v| v.clamp(0.0, 1.0)).collect(),
        metres_per_pixel: spec.metres_per_pixel,
        north_m: spec.north_m,
        east_m: spec.east_m,
    };
    let height = match &spec.height_path {
        None => None,
        Some(hp) => {
            let (w, h, raw) = read_scalar_raster(hp)?;
            let mpp = spec.height_metres_per_pixel.unwrap_or(spec.metres_per_pixel);
            if !(mpp.is_finite() && mpp > 0.0) {
                return Err(raster_err(hp, "height_metres_per_pixel must be positive"));
            }
            if !spec.height_scale_m.is_finite() {
                return Err(raster_err(hp, "height_scale_m must be finite"));
            }
            let [hn, he] = spec.height_origin_m.unwrap_or([spec.north_m, spec.east_m]);
            let mut depth_m = Vec::with_capacity(raw.len());
            for (k, v) in raw.iter().enumerate() {
                if !v.is_finite() {
                    return Err(raster_err(
                        hp,
                        format!("non-finite height at row {}, column {}", k / w, k % w),
                    ));
                }
                depth_m.push((spec.bottom_depth_m - v * spec.height_scale_m) as f32);
            }
            Some(HeightRaster {
                width: w,
                height: h,
                depth_m,
                metres_per_pixel: mpp,
                north_m: hn,
                east_m: he,
            })
        }
    };
    Ok((albedo, height))
}

/// One channel of a PNG or TIFF as raw values (no normalisation): (width, height, values).
fn read_scalar_raster(path: &Path) -> Result<(usize, usize, Vec<f64>), WorldError> {
    let img = image::ImageReader::open(path)
        .map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .decode()
        .map_err(|source| WorldError::Image {
            path: path.to_path_buf(),
            source,
        })?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    use image::DynamicImage as D;
    let values: Vec<f64> = match &img {
        D::ImageLuma8(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        D::ImageLuma16(b) => b.as_raw().iter().map(|&v| v as f64).collect(),
        D::ImageRgb32F(b) => b.as_raw().chunks_exact(3).map(|p| p[0] as f64).collect(),
        D::ImageRgba32F(b) => b.as_raw().chunks_exact(4).map(|p| p[0] as f64).collect(),
        _ => {
            return Err(raster_err(
                path,
                format!("height map must have one channel, found {:?}", img.color()),
            ));
        }
    };
    Ok((w, h, values))
}

/// The relief grid of a bottom made from rasters.
pub fn grid_from(
    albedo: &AlbedoRaster,
    height: Option<&HeightRaster>,
    bottom_depth_m: f64,
) -> Result<HeightGrid, WorldError> {
    let mem = Path::new("<memory>");
    if albedo.width < 2 || albedo.height < 2 || albedo.data.len() != albedo.width * albedo.height {
        return Err(raster_err(
            mem,
            "albedo raster must be at least 2×2 with width·height values",
        ));
    }
    if !(albedo.metres_per_pixel.is_finite() && albedo.metres_per_pixel > 0.0) {
        return Err(raster_err(mem, "albedo metres_per_pixel must be positive"));
    }
    match height {
        Some(h) => {
            if h.width < 2 || h.height < 2 || h.depth_m.len() != h.width * h.height {
                return Err(raster_err(
                    mem,
                    "height raster must be at least 2×2 with width·height values",
                ));
            }
            if !(h.metres_per_pixel.is_finite() && h.metres_per_pixel > 0.0) {
                return Err(raster_err(mem, "height metres_per_pixel must be positive"));
            }
            if let Some(k) = h.depth_m.iter().position(|d| !d.is_finite()) {
                return Err(raster_err(
                    mem,
                    format!("non-finite depth at row {}, column {}", k / h.width, k % h.width),
                ));
            }
            // Grid row i runs north, raster row 0 is the northern edge: flip.
            let mut depth = Vec::with_capacity(h.depth_m.len());
            for i in 0..h.height {
                let r = h.height - 1 - i;
                depth.extend_from_slice(&h.depth_m[r * h.width..(r + 1) * h.width]);
            }
            let x0 = h.north_m - (h.height - 1) as f64 * h.metres_per_pixel;
            Ok(HeightGrid::new(
                x0,
                h.east_m,
                h.metres_per_pixel,
                h.height,
                h.width,
                depth,
                Vec::new(),
            ))
        }
        None => {
            if !bottom_depth_m.is_finite() {
                return Err(raster_err(mem, "bottom_depth_m must be finite"));
            }
            // A flat bottom needs no resolution: a coarse grid over the orthophoto's footprint.
            let mpp = albedo.metres_per_pixel;
            let north_len = (albedo.height - 1) as f64 * mpp;
            let east_len = (albedo.width - 1) as f64 * mpp;
            let cell = (north_len.max(east_len) / 64.0).max(mpp);
            let ni = (north_len / cell).ceil() as usize + 1;
            let nj = (east_len / cell).ceil() as usize + 1;
            let x0 = albedo.north_m - north_len;
            Ok(HeightGrid::new(
                x0,
                albedo.east_m,
                cell,
                ni.max(2),
                nj.max(2),
                vec![bottom_depth_m as f32; ni.max(2) * nj.max(2)],
                Vec::new(),
            ))
        }
    }
}

#[derive(Debug, Clone)]
struct Level {
    w: usize,
    h: usize,
    data: Vec<f32>,
}

/// An albedo raster with its mip pyramid (2×2 box reduction per level).
#[derive(Debug, Clone)]
pub struct MipAlbedo {
    levels: Vec<Level>,
    mpp: f64,
    north_m: f64,
    east_m: f64,
}

impl MipAlbedo {
    /// Builds the pyramid.
    pub fn new(r: AlbedoRaster) -> Result<Self, WorldError> {
        let mut levels = vec![Level {
            w: r.width,
            h: r.height,
            data: r.data,
        }];
        while levels.last().is_some_and(|l| l.w > 1 || l.h > 1) {
            let l = levels.last().expect("non-empty");
            let (w, h) = (l.w.div_ceil(2), l.h.div_ceil(2));
            let mut data = vec![0.0f32; w * h];
            for r in 0..h {
                for c in 0..w {
                    let mut s = 0.0;
                    let mut n = 0.0;
                    for rr in 2 * r..(2 * r + 2).min(l.h) {
                        for cc in 2 * c..(2 * c + 2).min(l.w) {
                            s += l.data[rr * l.w + cc];
                            n += 1.0;
                        }
                    }
                    data[r * w + c] = s / n;
                }
            }
            levels.push(Level { w, h, data });
        }
        Ok(Self {
            levels,
            mpp: r.metres_per_pixel,
            north_m: r.north_m,
            east_m: r.east_m,
        })
    }

    fn bilinear(&self, k: usize, fr: f64, fc: f64) -> f32 {
        let l = &self.levels[k];
        let scale = (1u64 << k) as f64;
        // Level-0 pixel coordinates → level-k ones (pixel centres at integer coordinates).
        let r = ((fr + 0.5) / scale - 0.5).clamp(0.0, (l.h - 1) as f64);
        let c = ((fc + 0.5) / scale - 0.5).clamp(0.0, (l.w - 1) as f64);
        let (r0, c0) = (
            (r as usize).min(l.h.saturating_sub(2)),
            (c as usize).min(l.w.saturating_sub(2)),
        );
        let (r1, c1) = ((r0 + 1).min(l.h - 1), (c0 + 1).min(l.w - 1));
        let (tr, tc) = ((r - r0 as f64) as f32, (c - c0 as f64) as f32);
        let p = |rr: usize, cc: usize| l.data[rr * l.w + cc];
        let a = p(r0, c0) + tc * (p(r0, c1) - p(r0, c0));
        let b = p(r1, c0) + tc * (p(r1, c1) - p(r1, c0));
        a + tr * (b - a)
    }

    /// Albedo at (x, y) through a footprint `fp` (m): trilinear over the pyramid.
    pub fn sample(&self, x: f64, y: f64, fp: f32) -> f32 {
        let fr = (self.north_m - x) / self.mpp;
        let fc = (y - self.east_m) / self.mpp;
        let lod = ((fp as f64) / self.mpp)
            .log2()
            .clamp(0.0, (self.levels.len() - 1) as f64);
        let k = lod.floor() as usize;
        let t = (lod - k as f64) as f32;
        let a = self.bilinear(k, fr, fc);
        if t <= 0.0 || k + 1 >= self.levels.len() {
            return a;
        }
        a + t * (self.bilinear(k + 1, fr, fc) - a)
    }
}
