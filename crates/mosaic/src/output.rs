//! The georeferenced products of a dive (paper §5, issue 6 item 6): the mosaic grid in the survey's UTM
//! zone, `mosaic.tif` (COG), `mosaic.png` (preview) and `mosaic.json` (placements, pair graph,
//! statistics), and the GIS layers beside it ([`write_layers`]): the height map as a DSM
//! ([`dsm`]), the images' footprints ([`footprints`]) and the tie points as a point cloud ([`ply`]), all
//! on the mosaic's map ([`georef`]).
//!
//! Key decision: the raster is north-up in the **UTM grid**, not in {W}: grid north and true north differ
//! by the meridian convergence (up to ~2° within a zone), which over a few metres is centimetres — the
//! whole error budget. {W} is local NED, so every output pixel is mapped UTM → {W} by an affine map fitted
//! by least squares to exact conversions (`geo`) over the mosaic's extent; its worst residual is reported
//! and is far below a millimetre for any mosaic a dive can make.

pub mod dsm;
pub mod footprints;
mod georef;
pub mod ply;
pub mod staged;

pub use dsm::{DsmSummary, NODATA, write_dsm};
pub use footprints::write_footprints;
pub use ply::write_ties_ply;

use crate::ImagePlacement;
use crate::blend::{
    BlendConfig, BlendError, BlendInputs, BlendStats, BlendedRows, ImageSource, MosaicGrid, Progress, blend,
};
use crate::geotiff::{Bands, CogWriter, GeoTiffError, GeoTiffSpec};
use crate::register::Registration;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;
use types::{CameraModel, Geodetic};

/// Why the products could not be made.
#[derive(Debug, Error)]
pub enum OutputError {
    /// Blending failed.
    #[error(transparent)]
    Blend(#[from] BlendError),
    /// The GeoTIFF could not be written.
    #[error(transparent)]
    GeoTiff(#[from] GeoTiffError),
    /// A coordinate conversion failed.
    #[error("georeferencing: {0}")]
    Geo(String),
    /// The inputs give no usable grid.
    #[error("mosaic grid: {0}")]
    Grid(String),
    /// Writing a file failed.
    #[error("{path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// The mosaic grid with its place on Earth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeoGrid {
    /// The raster and its pixel → {W} map.
    pub grid: MosaicGrid,
    /// UTM zone 1–60.
    pub zone: u8,
    /// Northern hemisphere.
    pub north: bool,
    /// EPSG code of the zone (326zz / 327zz).
    pub epsg: u32,
    /// Easting of the top-left corner of pixel (0, 0), m.
    pub origin_easting_m: f64,
    /// Northing of the top-left corner of pixel (0, 0), m.
    pub origin_northing_m: f64,
    /// Pixel side, m.
    pub pixel_size_m: f64,
    /// Worst error of the affine UTM → {W} map over the extent, m.
    pub affine_residual_m: f64,
}

/// Points along an image's border, in undistorted pixels.
fn border_points(camera: &CameraModel, per_side: usize) -> Vec<(f64, f64)> {
    let (w, h) = (camera.width as f64 - 1.0, camera.height as f64 - 1.0);
    let mut pts = Vec::new();
    for i in 0..per_side {
        let t = i as f64 / per_side as f64;
        for (u, v) in [(t * w, 0.0), (w, t * h), ((1.0 - t) * w, h), (0.0, (1.0 - t) * h)] {
            let (xn, yn) = camera.unproject_normalised(u, v);
            pts.push((camera.cx + camera.fx * xn, camera.cy + camera.fy * yn));
        }
    }
    pts
}

fn apply(h: &Matrix3<f64>, u: f64, v: f64) -> Option<(f64, f64)> {
    let p = h * Vector3::new(u, v, 1.0);
    (p.z.abs() > 1e-12 && p.x.is_finite() && p.y.is_finite()).then(|| (p.x / p.z, p.y / p.z))
}

/// Why each placement cannot be drawn, or None when it can: its homography must map the whole image
/// border (and a margin beyond it, which the blend's undistortion reaches) in front of the camera to
/// finite points, its footprint must be within a factor 5 of the placements' median size, and a 3D
/// camera must look down (within 60° of the vertical). A registration that failed for one image (a
/// plane fitted through too few tie points, a camera turned by the adjustment) then leaves that image
/// out instead of stopping the mosaic or stretching its grid over hectares.
pub fn screen_placements(placements: &[ImagePlacement], camera: &CameraModel) -> Vec<Option<String>> {
    let border = border_points(camera, 8);
    let (cx, cy) = (camera.cx, camera.cy);
    // The border pushed 10 % further from the principal point.
    let wide: Vec<(f64, f64)> = border
        .iter()
        .map(|&(u, v)| (cx + 1.1 * (u - cx), cy + 1.1 * (v - cy)))
        .collect();
    let diameter = |p: &ImagePlacement| -> Result<f64, String> {
        let mut pts = Vec::with_capacity(wide.len());
        // The homography's scale is free: the principal point fixes which sign of w is in front.
        let front = (p.image_to_world * Vector3::new(cx, cy, 1.0)).z.signum();
        for &(u, v) in &wide {
            let q = p.image_to_world * Vector3::new(u, v, 1.0);
            let w = q.z * front;
            if !(w > 1e-12 && q.x.is_finite() && q.y.is_finite()) {
                return Err("its placement maps part of the image beyond the horizon".into());
            }
            pts.push((q.x / q.z, q.y / q.z));
        }
        Ok(pts
            .iter()
            .flat_map(|a| pts.iter().map(move |b| (a.0 - b.0).hypot(a.1 - b.1)))
            .fold(0.0, f64::max))
    };
    let sizes: Vec<Result<f64, String>> = placements.iter().map(diameter).collect();
    let mut ok: Vec<f64> = sizes.iter().filter_map(|s| s.as_ref().ok().copied()).collect();
    ok.sort_by(f64::total_cmp);
    let median = ok.get(ok.len() / 2).copied().unwrap_or(f64::NAN);
    placements
        .iter()
        .zip(&sizes)
        .map(|(p, size)| match size {
            Err(e) => Some(e.clone()),
            Ok(d) if median > 0.0 && (*d > 5.0 * median || *d < 0.2 * median) => Some(format!(
                "its footprint is {d:.2} m across against the images' median {median:.2} m"
            )),
            _ => p.camera.as_ref().filter(|c| c.r_wc[8] < 0.5).map(|c| {
                format!(
                    "its camera looks {:.0}° off the vertical",
                    c.r_wc[8].clamp(-1.0, 1.0).acos().to_degrees()
                )
            }),
        })
        .collect()
}

/// Median ground sampling distance of the placements: metres per undistorted pixel at the principal
/// point. `None` without placements.
pub fn ground_sampling_distance(placements: &[ImagePlacement], camera: &CameraModel) -> Option<f64> {
    let mut gsd: Vec<f64> = placements
        .iter()
        .filter_map(|p| {
            let h = &p.image_to_world;
            let c = apply(h, camera.cx, camera.cy)?;
            let du = apply(h, camera.cx + 1.0, camera.cy)?;
            let dv = apply(h, camera.cx, camera.cy + 1.0)?;
            let det = ((du.0 - c.0) * (dv.1 - c.1) - (du.1 - c.1) * (dv.0 - c.0)).abs();
            let g = det.sqrt();
            (g.is_finite() && g > 0.0).then_some(g)
        })
        .collect();
    if gsd.is_empty() {
        return None;
    }
    gsd.sort_by(f64::total_cmp);
    Some(gsd[gsd.len() / 2])
}

/// Plans the north-up UTM raster covering every placement: the zone of the footprints' centre, the
/// given resolution (default: the median ground sampling distance rounded to 0.1 mm), the origin snapped
/// to whole pixels. Refuses grids over `max_pixels`.
pub fn plan_grid(
    placements: &[ImagePlacement],
    camera: &CameraModel,
    frame: &geo::LocalFrame,
    resolution_m: Option<f64>,
    max_pixels: u64,
) -> Result<GeoGrid, OutputError> {
    let res = match resolution_m {
        Some(r) if r.is_finite() && r > 0.0 => r,
        Some(r) => {
            return Err(OutputError::Grid(format!(
                "resolution must be a positive number of metres, got {r}"
            )));
        }
        None => {
            let g = ground_sampling_distance(placements, camera)
                .ok_or_else(|| OutputError::Grid("no placement gives a ground sampling distance".into()))?;
            ((g * 1e4).round() / 1e4).max(1e-4)
        }
    };
    let border = border_points(camera, 8);
    let mut world = Vec::new();
    for p in placements {
        for &(u, v) in &border {
            match apply(&p.image_to_world, u, v) {
                Some(nw) => world.push(nw),
                None => {
                    return Err(OutputError::Grid(format!(
                        "placement of {} maps its border to infinity",
                        p.file.display()
                    )));
                }
            }
        }
    }
    if world.is_empty() {
        return Err(OutputError::Grid("no placements".into()));
    }
    let geo_err = |e: geo::GeoError| OutputError::Geo(e.to_string());
    let (cn, ce) = world.iter().fold((0.0, 0.0), |(a, b), w| (a + w.0, b + w.1));
    let centre = frame.to_geodetic([cn / world.len() as f64, ce / world.len() as f64, 0.0]);
    let zone_of = geo::to_utm(&centre).map_err(geo_err)?;
    let (zone, north) = (zone_of.zone, zone_of.north);
    let to_utm = |n: f64, e: f64| -> Result<(f64, f64), OutputError> {
        let u = geo::to_utm_zone(&frame.to_geodetic([n, e, 0.0]), zone, north).map_err(geo_err)?;
        Ok((u.easting_m, u.northing_m))
    };
    let (mut e0, mut e1, mut n0, mut n1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(n, e) in &world {
        let (ue, un) = to_utm(n, e)?;
        e0 = e0.min(ue);
        e1 = e1.max(ue);
        n0 = n0.min(un);
        n1 = n1.max(un);
    }
    let origin_e = (e0 / res).floor() * res;
    let origin_n = (n1 / res).ceil() * res;
    let width = ((e1 - origin_e) / res).ceil().max(1.0) as u64;
    let height = ((origin_n - n0) / res).ceil().max(1.0) as u64;
    if width.saturating_mul(height) > max_pixels {
        return Err(OutputError::Grid(format!(
            "{width}×{height} pixels at {res} m/px exceeds the limit of {max_pixels}; choose a coarser --resolution"
        )));
    }
    // Affine UTM → {W} by least squares over a 5×5 lattice (coordinates relative to the origin).
    let mut samples = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            let de = (e1 - origin_e) * i as f64 / 4.0;
            let dn = (n0 - origin_n) * j as f64 / 4.0;
            let g = geo::from_utm(&geo::Utm {
                zone,
                north,
                easting_m: origin_e + de,
                northing_m: origin_n + dn,
            })
            .map_err(geo_err)?;
            let ned = frame.to_ned(&Geodetic {
                height_m: frame.origin().height_m,
                ..g
            });
            samples.push((de, dn, ned[0], ned[1]));
        }
    }
    let mut ata = Matrix3::zeros();
    let mut atn = Vector3::zeros();
    let mut ate = Vector3::zeros();
    for &(de, dn, wn, we) in &samples {
        let a = Vector3::new(de, dn, 1.0);
        ata += a * a.transpose();
        atn += a * wn;
        ate += a * we;
    }
    let inv = ata
        .try_inverse()
        .ok_or_else(|| OutputError::Grid("degenerate extent".into()))?;
    let (cn, ce) = (inv * atn, inv * ate);
    let affine_residual_m = samples
        .iter()
        .map(|&(de, dn, wn, we)| {
            let a = Vector3::new(de, dn, 1.0);
            ((cn.dot(&a) - wn).powi(2) + (ce.dot(&a) - we).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    // Pixel centre (c, r): de = (c + ½)·res, dn = −(r + ½)·res.
    let row = |k: &Vector3<f64>| {
        [
            k[0] * res,
            -k[1] * res,
            k[0] * 0.5 * res - k[1] * 0.5 * res + k[2],
        ]
    };
    let grid = MosaicGrid {
        width: width as usize,
        height: height as usize,
        pixel_to_world: [row(&cn), row(&ce)],
    };
    Ok(GeoGrid {
        grid,
        zone,
        north,
        epsg: geo::epsg_code(zone, north),
        origin_easting_m: origin_e,
        origin_northing_m: origin_n,
        pixel_size_m: res,
        affine_residual_m,
    })
}

/// Where the products go and how they are made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputConfig {
    /// GeoTIFF tile side, pixels.
    pub tile_px: u32,
    /// Deflate level 0–9. The default, 5, compresses a dive's tiles 2.2× faster than 6 for 1 % more bytes.
    pub deflate_level: u32,
    /// Longest side of the PNG preview, pixels.
    pub preview_max_px: u32,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            tile_px: 256,
            deflate_level: 5,
            preview_max_px: 2048,
        }
    }
}

/// One image in `mosaic.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageEntry {
    /// The file.
    pub file: PathBuf,
    /// Dive-clock time, s.
    pub time: f64,
    /// Undistorted pixel → {W} (north, east), row-major 3×3.
    pub image_to_world: [f64; 9],
    /// Undistorted pixel → mosaic pixel (column, row), row-major 3×3.
    pub image_to_mosaic: [f64; 9],
}

/// The content of `mosaic.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MosaicReport {
    /// The GeoTIFF written.
    pub geotiff: PathBuf,
    /// The preview written.
    pub preview: PathBuf,
    /// The raster's georeference.
    pub grid: GeoGrid,
    /// Per image.
    pub images: Vec<ImageEntry>,
    /// The registration (pair graph, residual statistics, skipped images), when there was one.
    pub registration: Option<Registration>,
    /// What the blending did.
    pub blend: BlendStats,
    /// How much of the mosaic was drawn on measured relief, with the quality raster's path
    /// ([`crate::quality`]); none for a planar mosaic.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relief_quality: Option<crate::quality::ReliefQuality>,
    /// The step left across the seams between images ([`crate::quality::SeamConsistency`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seams: Option<crate::quality::SeamConsistency>,
}

/// Everything [`write_products`] needs.
pub struct ProductInputs<'a> {
    /// The placements to blend.
    pub placements: &'a [ImagePlacement],
    /// The registration they came from (for `mosaic.json`), if any.
    pub registration: Option<&'a Registration>,
    /// The camera.
    pub camera: &'a CameraModel,
    /// The images.
    pub source: &'a dyn ImageSource,
    /// The georeferenced grid ([`plan_grid`]).
    pub grid: &'a GeoGrid,
    /// Blending parameters.
    pub blend: &'a BlendConfig,
    /// Output parameters.
    pub output: &'a OutputConfig,
    /// The bottom's relief, to ortho-rectify the placements that carry a camera
    /// ([`BlendInputs::relief`]).
    pub relief: Option<&'a crate::relief::HeightMap>,
}

/// Blends and writes `tif` plus `mosaic.png` and `mosaic.json` beside it (same stem: `X.tif` →
/// `X.png`, `X.json`). Returns the report written to the JSON. Colour frames give an RGB + alpha
/// GeoTIFF and an RGBA preview, grey frames grey + alpha: the blend says which with its first rows.
pub fn write_products(
    inputs: ProductInputs<'_>,
    tif: &Path,
    progress: Progress<'_>,
) -> Result<MosaicReport, OutputError> {
    let g = inputs.grid;
    let spec = GeoTiffSpec {
        width: u32::try_from(g.grid.width).map_err(|_| OutputError::Grid("too wide".into()))?,
        height: u32::try_from(g.grid.height).map_err(|_| OutputError::Grid("too tall".into()))?,
        epsg: g.epsg,
        origin_easting_m: g.origin_easting_m,
        origin_northing_m: g.origin_northing_m,
        pixel_size_m: g.pixel_size_m,
        tile_px: inputs.output.tile_px,
        deflate_level: inputs.output.deflate_level,
    };
    CogWriter::check(&spec)?;
    let mut writer: Option<CogWriter> = None;
    let mut preview = Preview::new(g.grid.width, g.grid.height, inputs.output.preview_max_px as usize);
    let mut quality = inputs
        .relief
        .map(|map| crate::quality::QualityRaster::new(tif, spec.clone(), map, &g.grid));
    let mut seams = crate::quality::SeamMeter::default();
    let mut sink = |rows: &BlendedRows<'_>| -> Result<(), BlendError> {
        let sink_err = |e: GeoTiffError| BlendError::Sink(e.to_string());
        seams.add(rows);
        if let Some(q) = &mut quality {
            q.write(rows).map_err(sink_err)?;
        }
        let w = match &mut writer {
            Some(w) => w,
            None => {
                let bands = if rows.rgb.is_some() {
                    Bands::RgbAlpha
                } else {
                    Bands::GrayAlpha
                };
                writer.insert(CogWriter::with_bands(tif, spec.clone(), bands).map_err(sink_err)?)
            }
        };
        match rows.rgb {
            Some(rgb) => w.write_rgb_rows(rgb, rows.alpha, rows.rows),
            None => w.write_rows(rows.gray, rows.alpha, rows.rows),
        }
        .map_err(sink_err)?;
        preview.add(rows);
        Ok(())
    };
    let stats = blend(
        BlendInputs {
            placements: inputs.placements,
            camera: inputs.camera,
            source: inputs.source,
            grid: &g.grid,
            config: inputs.blend,
            flat_field: None,
            relief: inputs.relief,
        },
        &mut sink,
        progress,
    )?;
    writer
        .ok_or_else(|| OutputError::Grid("the blend gave no rows".into()))?
        .finish()?;
    let relief_quality = match quality {
        Some(q) => q.finish()?,
        None => None,
    };
    let png = tif.with_extension("png");
    preview.save(&png)?;
    let m = Matrix3::new(
        g.grid.pixel_to_world[0][0],
        g.grid.pixel_to_world[0][1],
        g.grid.pixel_to_world[0][2],
        g.grid.pixel_to_world[1][0],
        g.grid.pixel_to_world[1][1],
        g.grid.pixel_to_world[1][2],
        0.0,
        0.0,
        1.0,
    );
    let m_inv = m
        .try_inverse()
        .ok_or_else(|| OutputError::Grid("singular grid".into()))?;
    let flat = |h: &Matrix3<f64>| -> [f64; 9] {
        let h = h / if h[(2, 2)].abs() > 1e-300 { h[(2, 2)] } else { 1.0 };
        std::array::from_fn(|i| h[(i / 3, i % 3)])
    };
    let images = inputs
        .placements
        .iter()
        .map(|p| ImageEntry {
            file: p.file.clone(),
            time: p.time,
            image_to_world: flat(&p.image_to_world),
            image_to_mosaic: flat(&(m_inv * p.image_to_world)),
        })
        .collect();
    let report = MosaicReport {
        geotiff: tif.to_path_buf(),
        preview: png,
        grid: g.clone(),
        images,
        registration: inputs.registration.cloned(),
        blend: stats,
        relief_quality,
        seams: seams.finish(),
    };
    write_report_json(&report, &tif.with_extension("json"))?;
    Ok(report)
}

/// Writes `mosaic.json` (under a temporary name, renamed when complete).
pub fn write_report_json(report: &MosaicReport, json: &Path) -> Result<(), OutputError> {
    let err = |reason: String| OutputError::Write {
        path: json.to_path_buf(),
        reason,
    };
    let text = serde_json::to_string_pretty(report).map_err(|e| err(e.to_string()))?;
    dive_io::folder::write_atomic(json, text.as_bytes()).map_err(|e| err(e.to_string()))
}

/// Everything [`write_layers`] needs: what the pipeline made.
pub struct LayerInputs<'a> {
    /// The registration: every placement, the pair graph, the tie points.
    pub registration: &'a Registration,
    /// The placements the mosaic blended.
    pub drawn: &'a [ImagePlacement],
    /// The height map the mosaic was drawn on, if any.
    pub relief: Option<&'a crate::relief::HeightMap>,
    /// The camera.
    pub camera: &'a CameraModel,
    /// The mosaic's grid.
    pub grid: &'a GeoGrid,
    /// Tiles and compression of the DSM.
    pub output: &'a OutputConfig,
}

/// The GIS layers written beside a mosaic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layers {
    /// The height map as a DSM, when the mosaic had one.
    pub dsm: Option<DsmSummary>,
    /// The images' footprints.
    pub footprints: PathBuf,
    /// The tie points' point cloud, when the bundle adjustment made tie points.
    pub ties_ply: Option<PathBuf>,
}

/// Writes the GIS layers of the mosaic `tif` beside it (`docs/gis-layers.md`): `STEM-dsm.tif`,
/// `STEM-footprints.geojson`, `STEM-ties.ply`.
pub fn write_layers(inputs: &LayerInputs<'_>, tif: &Path) -> Result<Layers, OutputError> {
    let dsm = match inputs.relief {
        Some(map) => Some(write_dsm(
            map,
            inputs.grid,
            inputs.output,
            &dive_io::folder::dsm_beside(tif),
        )?),
        None => None,
    };
    let footprints = dive_io::folder::footprints_beside(tif);
    write_footprints(
        inputs.registration,
        inputs.drawn,
        inputs.relief,
        inputs.camera,
        inputs.grid,
        &footprints,
    )?;
    let ties = &inputs.registration.tie_points;
    let ties_ply = if ties.is_empty() {
        None
    } else {
        let path = dive_io::folder::ties_ply_beside(tif);
        write_ties_ply(ties, inputs.grid, &path)?;
        Some(path)
    };
    Ok(Layers {
        dsm,
        footprints,
        ties_ply,
    })
}

/// A box-filtered preview accumulated from streamed rows (grey + alpha or RGB + alpha, as the rows
/// come, so uncovered stays transparent).
struct Preview {
    factor: usize,
    w: usize,
    h: usize,
    /// Colour samples per pixel: 1 (grey) or 3 (RGB), set by the first rows.
    channels: usize,
    /// Per pixel, `channels` sums.
    sum: Vec<u32>,
    count: Vec<u32>,
    total: Vec<u32>,
}

impl Preview {
    fn new(width: usize, height: usize, max_px: usize) -> Self {
        let mut factor = 1;
        while width.div_ceil(factor).max(height.div_ceil(factor)) > max_px.max(1) {
            factor += 1;
        }
        let (w, h) = (width.div_ceil(factor), height.div_ceil(factor));
        Self {
            factor,
            w,
            h,
            channels: 0,
            sum: Vec::new(),
            count: vec![0; w * h],
            total: vec![0; w * h],
        }
    }

    fn add(&mut self, rows: &BlendedRows<'_>) {
        let (colour, c) = match rows.rgb {
            Some(rgb) => (rgb, 3),
            None => (rows.gray, 1),
        };
        if self.channels == 0 {
            self.channels = c;
            self.sum = vec![0; c * self.w * self.h];
        }
        let c = c.min(self.channels);
        for r in 0..rows.rows {
            let py = (rows.y0 + r) / self.factor;
            for x in 0..rows.width {
                let i = py * self.w + x / self.factor;
                let k = r * rows.width + x;
                self.total[i] += 1;
                if rows.alpha[k] > 0 {
                    for (s, &v) in self.sum[self.channels * i..self.channels * i + c]
                        .iter_mut()
                        .zip(&colour[c * k..c * (k + 1)])
                    {
                        *s += v as u32;
                    }
                    self.count[i] += 1;
                }
            }
        }
    }

    fn save(&self, path: &Path) -> Result<(), OutputError> {
        let c = self.channels.max(1);
        let pixel = |i: usize| -> ([u8; 3], u8) {
            let (n, t) = (self.count[i], self.total[i].max(1));
            let mean = |s: u32| (s + n / 2).checked_div(n).unwrap_or(0) as u8;
            let v = std::array::from_fn(|k| self.sum.get(c * i + k.min(c - 1)).map_or(0, |&s| mean(s)));
            (v, ((n * 255 + t / 2) / t) as u8)
        };
        let (w, h) = (self.w as u32, self.h as u32);
        let saved = if c == 3 {
            image::RgbaImage::from_fn(w, h, |x, y| {
                let (v, a) = pixel((y * w + x) as usize);
                image::Rgba([v[0], v[1], v[2], a])
            })
            .save(path)
        } else {
            image::GrayAlphaImage::from_fn(w, h, |x, y| {
                let (v, a) = pixel((y * w + x) as usize);
                image::LumaA([v[0], a])
            })
            .save(path)
        };
        saved.map_err(|e| OutputError::Write {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn placement(h: Matrix3<f64>, camera: Option<crate::PlacedCamera>) -> ImagePlacement {
        ImagePlacement {
            file: "x.png".into(),
            time: 0.0,
            image_to_world: h,
            camera,
        }
    }

    #[test]
    fn placements_that_cannot_be_drawn_are_named() {
        let cam = CameraModel::ictineu_downward();
        // 1 mm per pixel about the principal point, north along −v, east along u.
        let good = |n0: f64| {
            let (cx, cy) = (cam.cx, cam.cy);
            Matrix3::new(
                0.0,
                -0.001,
                n0 + 0.001 * cy,
                0.001,
                0.0,
                -0.001 * cx,
                0.0,
                0.0,
                1.0,
            )
        };
        let down = crate::PlacedCamera {
            centre: [0.0, 0.0, 9.5],
            r_wc: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        };
        // Tilted 70° about the east axis.
        let (s, c) = 70f64.to_radians().sin_cos();
        let tilted = crate::PlacedCamera {
            r_wc: [0.0, -c, s, 1.0, 0.0, 0.0, 0.0, -s, c],
            ..down
        };
        let mut horizon = good(0.0);
        // w crosses zero inside the image: part of it maps beyond the horizon.
        horizon[(2, 1)] = -1.5 / cam.height as f64;
        let mut huge = good(0.0);
        huge.fixed_view_mut::<2, 3>(0, 0).scale_mut(20.0);
        let placements = [
            placement(good(0.0), Some(down)),
            placement(good(0.3), None),
            placement(good(0.6), None),
            placement(horizon, None),
            placement(huge, None),
            placement(good(0.9), Some(tilted)),
        ];
        let why = screen_placements(&placements, &cam);
        assert!(why[..3].iter().all(Option::is_none), "{why:?}");
        assert!(
            why[3].as_deref().is_some_and(|w| w.contains("horizon")),
            "{why:?}"
        );
        assert!(
            why[4].as_deref().is_some_and(|w| w.contains("footprint")),
            "{why:?}"
        );
        assert!(why[5].as_deref().is_some_and(|w| w.contains("70°")), "{why:?}");
    }
}
