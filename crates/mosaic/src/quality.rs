//! How much to trust each pixel of an ortho-mosaic — `X-quality.tif` beside `X.tif`, and its summary in
//! `mosaic.json` — and how consistent its seams are.
//!
//! Key decision: the mosaic draws every footprint (the default, [`HeightMapConfig::strict`] off), also
//! where the height map is a guess — the membrane's extension of the measured relief — because a user
//! expects the bottom the frames saw. What the ortho-rectification cannot vouch for there is the
//! position: a pixel drawn on a guessed depth sits off by the depth's error times the view's obliquity.
//! So the quality raster says, per pixel, whether the relief under it was measured (0) or how far the
//! nearest measured relief is, in centimetres (1–254; 254 also for farther), with the mosaic's alpha.
//! An analysis that needs true positions (counting shells, measuring) keeps to the 0 pixels.
//!
//! [`HeightMapConfig::strict`]: crate::surface::HeightMapConfig::strict

use crate::blend::{BlendedRows, MosaicGrid};
use crate::geotiff::{Bands, CogWriter, GeoTiffError, GeoTiffSpec};
use crate::surface::HeightMap;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The quality raster beside mosaic `tif`: `X.tif` → `X-quality.tif`.
pub fn quality_beside(tif: &Path) -> PathBuf {
    let stem = tif
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    tif.with_file_name(format!("{stem}-quality.tif"))
}

/// The quality raster's summary in `mosaic.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReliefQuality {
    /// The raster written ([`quality_beside`]).
    pub raster: PathBuf,
    /// Pixels drawn.
    pub drawn_px: u64,
    /// Share of them drawn on measured relief (within the trust radius of measured cells).
    pub on_measured_relief: f64,
    /// Median distance of the others to the nearest measured relief, m (0 when there are none).
    pub beyond_median_m: f64,
    /// Its 95th percentile, m (0.01 m steps, capped at 2.54 m).
    pub beyond_p95_m: f64,
}

/// The raster being written as the blend streams its rows, and its histogram.
pub(crate) struct QualityRaster<'a> {
    path: PathBuf,
    spec: GeoTiffSpec,
    writer: Option<CogWriter>,
    map: &'a HeightMap,
    grid: &'a MosaicGrid,
    /// Pixels per class: 0 measured, 1–254 centimetres beyond.
    histogram: [u64; 255],
}

impl<'a> QualityRaster<'a> {
    /// A raster of `spec`'s grid (the mosaic's) beside `tif`, of the relief `map` on `grid`.
    pub(crate) fn new(tif: &Path, spec: GeoTiffSpec, map: &'a HeightMap, grid: &'a MosaicGrid) -> Self {
        Self {
            path: quality_beside(tif),
            spec,
            writer: None,
            map,
            grid,
            histogram: [0; 255],
        }
    }

    /// The class of the pixels of `rows` the mosaic drew, written with the mosaic's alpha.
    pub(crate) fn write(&mut self, rows: &BlendedRows<'_>) -> Result<(), GeoTiffError> {
        let w = match &mut self.writer {
            Some(w) => w,
            None => self.writer.insert(CogWriter::with_bands(
                &self.path,
                self.spec.clone(),
                Bands::GrayAlpha,
            )?),
        };
        let mut class = vec![0u8; rows.rows * rows.width];
        for (k, c) in class.iter_mut().enumerate() {
            if rows.alpha[k] == 0 {
                continue;
            }
            let (x, y) = (k % rows.width, rows.y0 + k / rows.width);
            let (n, e) = self.grid.world(x as f64, y as f64);
            *c = if self.map.supports(n, e) {
                0
            } else {
                (self.map.gap_at(n, e) * 100.0).round().clamp(1.0, 254.0) as u8
            };
            self.histogram[*c as usize] += 1;
        }
        w.write_rows(&class, rows.alpha, rows.rows)
    }

    /// Finishes the raster; its summary.
    pub(crate) fn finish(self) -> Result<Option<ReliefQuality>, GeoTiffError> {
        let Some(w) = self.writer else { return Ok(None) };
        w.finish()?;
        let drawn: u64 = self.histogram.iter().sum();
        let beyond = &self.histogram[1..];
        let count: u64 = beyond.iter().sum();
        let percentile = |q: f64| -> f64 {
            let target = (q * count as f64).ceil().max(1.0) as u64;
            let mut seen = 0;
            for (cm, &n) in beyond.iter().enumerate() {
                seen += n;
                if seen >= target {
                    return (cm + 1) as f64 / 100.0;
                }
            }
            0.0
        };
        Ok(Some(ReliefQuality {
            raster: self.path,
            drawn_px: drawn,
            on_measured_relief: if drawn > 0 {
                self.histogram[0] as f64 / drawn as f64
            } else {
                0.0
            },
            beyond_median_m: if count > 0 { percentile(0.5) } else { 0.0 },
            beyond_p95_m: if count > 0 { percentile(0.95) } else { 0.0 },
        }))
    }
}

/// Seam consistency in `mosaic.json`: the intensity step across the seams between images, blended and
/// in the plain composite ([`crate::blend::seam_step`], log intensity, over the rows as written).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeamConsistency {
    /// Seam neighbours measured.
    pub seam_pairs: u64,
    /// Mean step across the seams of the blended mosaic, ln units.
    pub blended_step: f64,
    /// The same in the composite before blending.
    pub unblended_step: f64,
    /// Their ratio: how much of the seams' step the blending left (0 = seamless).
    pub ratio: f64,
}

/// Accumulates [`SeamConsistency`] over the blend's row blocks (a seam along a block boundary is not
/// counted: a sample, not a census).
#[derive(Default)]
pub(crate) struct SeamMeter {
    blended: f64,
    unblended: f64,
    pairs: u64,
}

impl SeamMeter {
    /// Adds the seams of one block of rows.
    pub(crate) fn add(&mut self, rows: &BlendedRows<'_>) {
        let (b, n) = crate::blend::seam_step_sum(rows.log, rows.labels, rows.width, rows.rows);
        let (u, _) = crate::blend::seam_step_sum(rows.composite, rows.labels, rows.width, rows.rows);
        self.blended += b;
        self.unblended += u;
        self.pairs += n as u64;
    }

    /// The summary; none without a seam.
    pub(crate) fn finish(self) -> Option<SeamConsistency> {
        (self.pairs > 0).then(|| {
            let n = self.pairs as f64;
            SeamConsistency {
                seam_pairs: self.pairs,
                blended_step: self.blended / n,
                unblended_step: self.unblended / n,
                ratio: if self.unblended > 0.0 {
                    self.blended / self.unblended
                } else {
                    0.0
                },
            }
        })
    }
}
