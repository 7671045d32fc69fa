//! Blending (paper §5.5): from placed images to one seamless mosaic raster.
//!
//! 1. Every output pixel looks into the images that cover it (grid → {W} → inverse homography →
//!    distortion → bilinear sample of the flat-field-compensated log image) and takes the one whose
//!    weight — falling with the distance to the image centre — is highest: the *composite* and its label
//!    map, whose label boundaries are the seams.
//! 2. Gradient domain: inside one label the target gradient is that image's own; across a seam it is the
//!    average of the two images' gradients over that edge (each image sampled on both sides), or zero
//!    ([`SeamGradients`]). The intensities are recovered by solving the screened Poisson equation
//!    `−∇²I + s·I = −div G + s·composite` with Neumann conditions on the coverage mask
//!    ([`crate::poisson`]). Everything happens on `ln(I + 1)`, where the gains of different exposures and
//!    the lighting are offsets, which is what gradient-domain blending removes exactly.
//!
//! Key decision (bounded memory): **coarse global solve + per-tile fine solves.** The whole mosaic is
//! solved once at a coarse resolution (factor 2^k, at most [`BlendConfig::coarse_max_px`] cells, sampled
//! from each image's pyramid level so nothing aliases); that carries every low frequency across the
//! whole survey, which no tile can see. Then the fine mosaic is produced tile by tile, band by band: each
//! tile plus a margin is composited and solved at full resolution with Dirichlet values on its margin's
//! outer ring equal to the *fine composite plus the upsampled coarse correction* (`I_c − composite_c`);
//! the margin lets the boundary's small high-frequency error decay before the tile's core, so tiles agree
//! where they meet. Memory is the coarse problem plus a few tiles plus the images one band touches,
//! whatever the mosaic's size; rows leave through a sink in order (the GeoTIFF writer streams them).
//! When the whole mosaic fits in the coarse cap, the coarse solve *is* the full-resolution solve.
//!
//! **Ortho-rectification.** With a height map of the bottom ([`BlendInputs::relief`]), every placement
//! that carries its 3D camera ([`crate::PlacedCamera`]) is sampled through it instead of its plane
//! homography: grid pixel (c, r) → {W} (n, e) → depth d from the map → X = (n, e, d) → x_c = R_wcᵀ (X − C) →
//! the undistorted pixel K x_c / z_c → distortion → bilinear sample. Grid → {W} is affine, so each view
//! holds one 3×4 matrix P with `K x_c = P · (c, r, d, 1)` and the depth is looked up once per pixel, not
//! once per view. A view's bounding box is its footprint at the map's shallowest and deepest depth (every
//! ray's ground track runs between the two). Occlusion: every ortho-rectified image carries a depth
//! buffer, the height map rasterised into its undistorted frame (the nearest relief along each ray); a
//! mosaic pixel that lies behind it is hidden from that camera, and the best camera that sees it wins
//! (the best hidden one only where none does, so that coverage is the same). Across the edge of an
//! occlusion, where neither camera sees the other's side, the seam keeps the composite's own step (a
//! rock's rim against the floor behind it) instead of asking for none. Placements without a camera keep
//! the homography, and without a relief the blend is what it was, to the byte.

mod camera;
mod chroma;
mod composite;
mod grid;
mod occlusion;
mod solve;
mod source;
mod stages;
mod tone;
mod views;

use camera::Cam;
pub use chroma::{BALANCE_PRIOR, ColourStats};
use composite::{Region, composite, depth_raster, gradient_rhs};
pub use grid::MosaicGrid;
use occlusion::DepthBuffer;
use solve::{CoarseRaster, TileOut, solve_region};
use source::{Cache, Plane, SourceImage};
use stages::{Context, Emitter, coarse_stage, fine_stage, lighting_stage, refresh_cache, stream_coarse};
use tone::{ToneMap, level, tone_map};
use views::{View, views_for};

use crate::ImagePlacement;
pub use crate::images::{FileImages, ImageSource, MemoryImages, MemoryRgbImages};
use crate::images::{ImageCache, ImageError};
use crate::lighting::{FlatField, FlatFieldConfig, FlatFieldEstimator};
use crate::poisson::{PoissonConfig, PoissonError, PoissonSolver};
use crate::surface::HeightMap;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use thiserror::Error;
use types::CameraModel;

/// Label of a pixel no image covers.
pub const NO_LABEL: u32 = u32::MAX;

/// How gradients across a seam are compensated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeamGradients {
    /// The mean of both images' gradients over the seam edge (keeps texture that crosses the seam).
    Average,
    /// Zero: the seam edge asks for no change at all (the simplest form of Pérez et al.).
    Zero,
}

/// Parameters of the blending; one TOML section `[blend]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BlendConfig {
    /// Side of the square tiles of the fine pass, output pixels (the memory cap of one tile solve).
    pub tile_px: usize,
    /// Margin solved around every tile and thrown away, output pixels.
    pub margin_px: usize,
    /// Most cells of the coarse global solve; a mosaic of at most this many pixels is solved in one piece.
    pub coarse_max_px: usize,
    /// Screening weight `s` (per pixel², dimensionless): how strongly the result is held to the
    /// composite's own level; tiny, so that seams are removed but the mean level is defined.
    pub screening: f32,
    /// Seam-gradient compensation.
    pub seam_gradients: SeamGradients,
    /// Percentiles (0–100) of the blended mosaic mapped to 0 and 255 in the 8-bit output; `None` writes
    /// the blended intensities as they are.
    pub stretch_percentiles: Option<(f64, f64)>,
    /// Estimate and divide out a flat field (the spots' lighting).
    pub compensate_lighting: bool,
    /// Scale of the illumination levelling, m: the blended log intensity minus its mean over a Gaussian
    /// window of this σ (plus the mosaic's median), so that what the flat field cannot model — the
    /// bottom's brightness changing with its range to the spots over relief, and the slow drift that
    /// integrating gradients over hundreds of seams accumulates — is removed and one tone map fits the
    /// whole mosaic. Choose it several times the largest object to be seen (mussels: 1–3 cm); `None`
    /// keeps the gradient solution's own low frequencies.
    pub level_scale_m: Option<f64>,
    /// The flat-field estimate.
    pub flat_field: FlatFieldConfig,
    /// The multigrid solver.
    pub poisson: PoissonConfig,
    /// The occlusion test of the ortho-rectification takes the bottom this much higher (m) where the
    /// height map is not trusted ([`HeightMap::supports`]): nothing there is drawn, and a rock the tie
    /// points and the sweep missed there (a top clipped white by the lights) would hide what lies
    /// behind it from the views beyond it, which draw the rock instead. 0: the map's own depth.
    pub unknown_relief_m: f64,
    /// Colour frames give a colour mosaic (the module `chroma`); false makes it grey, as grey frames
    /// do.
    pub colour: bool,
    /// Output pixels per chroma cell along each side when the frames are colour (the module
    /// `chroma`'s grid; the coarse solve's factor when that is larger).
    pub chroma_factor: usize,
    /// Balance the frames' colour casts over their overlaps (the module `chroma`); false keeps each
    /// frame's own colour.
    pub balance_colour: bool,
}

impl Default for BlendConfig {
    fn default() -> Self {
        Self {
            tile_px: 512,
            margin_px: 48,
            coarse_max_px: 2_000_000,
            screening: 1e-6,
            seam_gradients: SeamGradients::Average,
            stretch_percentiles: Some((0.5, 99.5)),
            compensate_lighting: true,
            level_scale_m: None,
            flat_field: FlatFieldConfig::default(),
            poisson: PoissonConfig::default(),
            unknown_relief_m: 0.3,
            colour: true,
            chroma_factor: 4,
            balance_colour: true,
        }
    }
}

/// What stops a blend.
#[derive(Debug, Error)]
pub enum BlendError {
    /// An image could not be read.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The inputs are unusable.
    #[error("blend: {0}")]
    BadInput(String),
    /// The Poisson solver refused a problem (a bug if it happens: the blender builds the problems).
    #[error(transparent)]
    Poisson(#[from] PoissonError),
    /// The sink refused rows (e.g. the GeoTIFF could not be written).
    #[error("writing the mosaic: {0}")]
    Sink(String),
}

/// Rows of the blended mosaic, handed to the sink top to bottom.
#[derive(Debug)]
pub struct BlendedRows<'a> {
    /// First row.
    pub y0: usize,
    /// Number of rows.
    pub rows: usize,
    /// Row length.
    pub width: usize,
    /// Blended `ln(I + 1)`, NaN outside coverage.
    pub log: &'a [f32],
    /// The plain composite `ln(I + 1)` (highest weight image per pixel), NaN outside coverage.
    pub composite: &'a [f32],
    /// Index of the placement each composite pixel came from, [`NO_LABEL`] outside coverage.
    pub labels: &'a [u32],
    /// 8-bit grey after the tone map, 0 outside coverage.
    pub gray: &'a [u8],
    /// Colour frames' 8-bit red, green, blue interleaved (`3 × rows × width`, 0 outside coverage), whose
    /// luminance is `gray`; None for grey frames.
    pub rgb: Option<&'a [u8]>,
    /// 255 inside coverage, 0 outside.
    pub alpha: &'a [u8],
}

/// What a blend did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlendStats {
    /// Output size.
    pub width: usize,
    /// Output size.
    pub height: usize,
    /// Coarse factor of the global solve (1: solved in one piece at full resolution).
    pub coarse_factor: usize,
    /// Fine tiles solved (0 when the coarse solve was the full one).
    pub tiles: usize,
    /// Covered output pixels.
    pub covered_px: usize,
    /// Most multigrid iterations of any solve.
    pub max_solver_cycles: usize,
    /// Worst final relative residual of any solve.
    pub worst_residual: f64,
    /// Linear intensities mapped to 0 and 255.
    pub tone_range: (f64, f64),
    /// Images that contributed.
    pub images_used: usize,
    /// Images left out, with the reason.
    pub images_skipped: Vec<(PathBuf, String)>,
    /// Images that went into the flat field (0: none estimated).
    pub flat_field_images: usize,
    /// The colour stage, when the frames are colour.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour: Option<ColourStats>,
}

/// Progress of a long step: (step name, done, total).
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

/// Everything a blend needs.
pub struct BlendInputs<'a> {
    /// The images' placements in {W}.
    pub placements: &'a [ImagePlacement],
    /// The camera that took them (its distortion is applied when sampling).
    pub camera: &'a CameraModel,
    /// Where the pixels come from.
    pub source: &'a dyn ImageSource,
    /// The output raster.
    pub grid: &'a MosaicGrid,
    /// Parameters.
    pub config: &'a BlendConfig,
    /// A flat field estimated elsewhere; `None` estimates one here when the config asks for it.
    pub flat_field: Option<FlatField>,
    /// The bottom's relief: placements with a [`crate::PlacedCamera`] are ortho-rectified through it
    /// (module documentation); `None` places every image by its homography.
    pub relief: Option<&'a HeightMap>,
}

/// Blends the placed images onto `inputs.grid`, streaming the result to `sink` band by band, top to
/// bottom. Images that cannot be read are left out and listed in the returned stats.
///
/// The stages (module `stages`), in order: `Context::check` the inputs; the flat field (`lighting_stage`, which also
/// finds the images that cannot be read); the coarse global solve (`coarse_stage`); the chroma of colour
/// frames (`chroma::chroma_stage`); then the output, either the coarse solve itself when it was the
/// full-resolution one (`stream_coarse`) or the fine tiles band by band (`fine_stage`), every band
/// tone-mapped and coloured by an `Emitter`.
pub fn blend(
    inputs: BlendInputs<'_>,
    sink: &mut dyn FnMut(&BlendedRows<'_>) -> Result<(), BlendError>,
    progress: Progress<'_>,
) -> Result<BlendStats, BlendError> {
    let ctx = Context::check(&inputs)?;
    let flat = lighting_stage(&ctx, inputs.flat_field, progress)?;
    let usable = ctx.usable();
    let coarse = coarse_stage(&ctx, &flat, &usable, progress)?;
    let colour = chroma::chroma_stage(&ctx, &usable, coarse.factor, progress)?;
    let (chroma, colour_stats) = colour.map_or((None, None), |(c, s)| (Some(c), Some(s)));
    let mut out = Emitter {
        width: ctx.grid.width,
        tone: coarse.tone,
        chroma: chroma.as_ref(),
        sink,
        covered_px: 0,
    };
    let (factor, tone, flat_field_images) = (coarse.factor, coarse.tone, flat.images);
    let tally = if factor == 1 {
        stream_coarse(&ctx, coarse, &mut out, progress)?
    } else {
        fine_stage(&ctx, &flat, &usable, coarse, &mut out, progress)?
    };
    let covered_px = out.covered_px;
    let mut images_skipped: Vec<(PathBuf, String)> = ctx
        .skipped
        .into_inner()
        .expect("lock")
        .into_iter()
        .map(|(i, why)| (ctx.placements[i].file.clone(), why))
        .collect();
    images_skipped.sort();
    images_skipped.dedup();
    Ok(BlendStats {
        width: ctx.grid.width,
        height: ctx.grid.height,
        coarse_factor: factor,
        tiles: tally.tiles,
        covered_px,
        max_solver_cycles: tally.max_cycles,
        worst_residual: tally.worst,
        tone_range: (tone.lo, tone.hi),
        images_used: tally.images_used,
        images_skipped,
        flat_field_images,
        colour: colour_stats,
    })
}

/// Mean intensity step across seams: for every pair of 4-neighbours with different labels, the jump
/// `|v_p − v_q|` minus what the local gradient on both sides predicts (so smooth texture that crosses a
/// seam scores near zero and an exposure step scores its height). Values are any per-pixel quantity
/// (e.g. blended or composite log intensity); NaN pixels are skipped.
pub fn seam_step(values: &[f32], labels: &[u32], width: usize, height: usize) -> f64 {
    let (sum, n) = seam_step_sum(values, labels, width, height);
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// [`seam_step`]'s sum of steps and its count of seam neighbours, to accumulate over row blocks.
pub fn seam_step_sum(values: &[f32], labels: &[u32], width: usize, height: usize) -> (f64, usize) {
    let (mut sum, mut n) = (0.0f64, 0usize);
    let ok = |i: usize| labels[i] != NO_LABEL && values[i].is_finite();
    for y in 0..height {
        for x in 0..width {
            let p = y * width + x;
            for (dx, dy) in [(1usize, 0usize), (0, 1)] {
                let (qx, qy) = (x + dx, y + dy);
                if qx + dx >= width || qy + dy >= height || x < dx || y < dy {
                    continue;
                }
                let q = qy * width + qx;
                let (pp, qq) = ((y - dy) * width + (x - dx), (qy + dy) * width + qx + dx);
                if !(ok(p) && ok(q) && ok(pp) && ok(qq)) || labels[p] == labels[q] {
                    continue;
                }
                let jump = (values[q] - values[p]) as f64;
                let predicted = 0.5 * ((values[p] - values[pp]) as f64 + (values[qq] - values[q]) as f64);
                sum += (jump - predicted).abs();
                n += 1;
            }
        }
    }
    (sum, n)
}

/// The whole blended mosaic in memory (for tests, previews and small mosaics).
#[derive(Debug, Clone)]
pub struct BlendedMosaic {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Blended `ln(I + 1)`, NaN outside.
    pub log: Vec<f32>,
    /// Plain composite `ln(I + 1)`, NaN outside.
    pub composite: Vec<f32>,
    /// Placement index per pixel, [`NO_LABEL`] outside.
    pub labels: Vec<u32>,
    /// 8-bit output.
    pub gray: Vec<u8>,
    /// 8-bit red, green, blue interleaved, when the frames are colour.
    pub rgb: Option<Vec<u8>>,
    /// 8-bit coverage.
    pub alpha: Vec<u8>,
    /// What the blend did.
    pub stats: BlendStats,
}

/// [`blend`] into memory.
pub fn blend_to_memory(inputs: BlendInputs<'_>, progress: Progress<'_>) -> Result<BlendedMosaic, BlendError> {
    let (w, h) = (inputs.grid.width, inputs.grid.height);
    let mut out = BlendedMosaic {
        width: w,
        height: h,
        log: vec![f32::NAN; w * h],
        composite: vec![f32::NAN; w * h],
        labels: vec![NO_LABEL; w * h],
        gray: vec![0; w * h],
        rgb: None,
        alpha: vec![0; w * h],
        stats: BlendStats {
            width: w,
            height: h,
            coarse_factor: 1,
            tiles: 0,
            covered_px: 0,
            max_solver_cycles: 0,
            worst_residual: 0.0,
            tone_range: (0.0, 0.0),
            images_used: 0,
            images_skipped: Vec::new(),
            flat_field_images: 0,
            colour: None,
        },
    };
    let stats = {
        let mut sink = |rows: &BlendedRows<'_>| -> Result<(), BlendError> {
            let span = rows.y0 * w..(rows.y0 + rows.rows) * w;
            out.log[span.clone()].copy_from_slice(rows.log);
            out.composite[span.clone()].copy_from_slice(rows.composite);
            out.labels[span.clone()].copy_from_slice(rows.labels);
            out.gray[span.clone()].copy_from_slice(rows.gray);
            if let Some(rgb) = rows.rgb {
                let all = out.rgb.get_or_insert_with(|| vec![0; 3 * w * h]);
                all[3 * span.start..3 * span.end].copy_from_slice(rgb);
            }
            out.alpha[span].copy_from_slice(rows.alpha);
            Ok(())
        };
        blend(inputs, &mut sink, progress)?
    };
    out.stats = stats;
    Ok(out)
}
