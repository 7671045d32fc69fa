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
mod tone;
mod views;

use camera::Cam;
pub use chroma::{BALANCE_PRIOR, ColourStats};
use composite::{Region, composite, depth_raster, gradient_rhs};
pub use grid::MosaicGrid;
use occlusion::DepthBuffer;
use solve::{CoarseRaster, TileOut, solve_region};
use source::{Cache, Plane, SourceImage};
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
#[serde(default)]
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
    /// Colour frames give a colour mosaic (the module [`chroma`]); false makes it grey, as grey frames
    /// do.
    pub colour: bool,
    /// Output pixels per chroma cell along each side when the frames are colour (the module
    /// [`chroma`]'s grid; the coarse solve's factor when that is larger).
    pub chroma_factor: usize,
    /// Balance the frames' colour casts over their overlaps (the module [`chroma`]); false keeps each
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
/// The stages, in order: [`Context::check`] the inputs; the flat field ([`lighting_stage`], which also
/// finds the images that cannot be read); the coarse global solve ([`coarse_stage`]); the chroma of colour
/// frames ([`chroma::chroma_stage`]); then the output, either the coarse solve itself when it was the
/// full-resolution one ([`stream_coarse`]) or the fine tiles band by band ([`fine_stage`]), every band
/// tone-mapped and coloured by an [`Emitter`].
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

/// What every stage shares: the inputs, the camera, and the images found unreadable so far.
struct Context<'a> {
    placements: &'a [ImagePlacement],
    source: &'a dyn ImageSource,
    grid: &'a MosaicGrid,
    config: &'a BlendConfig,
    relief: Option<&'a HeightMap>,
    cam: Cam,
    /// The camera model's image size.
    size: (u32, u32),
    /// Images left out, with the reason.
    skipped: Mutex<Vec<(usize, String)>>,
}

impl<'a> Context<'a> {
    /// Refuses inputs no blend can use.
    fn check(inputs: &BlendInputs<'a>) -> Result<Self, BlendError> {
        let (grid, config) = (inputs.grid, inputs.config);
        if inputs.placements.is_empty() {
            return Err(BlendError::BadInput("no images to blend".into()));
        }
        if grid.width == 0 || grid.height == 0 {
            return Err(BlendError::BadInput(format!(
                "empty mosaic grid {}×{}",
                grid.width, grid.height
            )));
        }
        if config.tile_px < 16 || config.coarse_max_px < 16 {
            return Err(BlendError::BadInput(format!(
                "tile_px ({}) and coarse_max_px ({}) must be at least 16",
                config.tile_px, config.coarse_max_px
            )));
        }
        if let Some(scale_m) = config.level_scale_m
            && !(scale_m.is_finite() && scale_m > 0.0)
        {
            return Err(BlendError::BadInput(format!(
                "blend.level_scale_m must be a positive number of metres, got {scale_m}"
            )));
        }
        Ok(Self {
            placements: inputs.placements,
            source: inputs.source,
            grid,
            config,
            relief: inputs.relief,
            cam: Cam::new(inputs.camera),
            size: (inputs.camera.width, inputs.camera.height),
            skipped: Mutex::new(Vec::new()),
        })
    }

    /// `img` when it has the camera's size; else None, and image `i` is listed as skipped.
    fn sized<I: image::GenericImageView>(&self, i: usize, img: Result<I, ImageError>) -> Option<I> {
        let (cw, ch) = self.size;
        let why = match img {
            Ok(img) if img.dimensions() == (cw, ch) => return Some(img),
            Ok(img) => format!(
                "is {}×{}, the camera model says {cw}×{ch}",
                img.width(),
                img.height()
            ),
            Err(e) => e.to_string(),
        };
        self.skipped.lock().expect("lock").push((i, why));
        None
    }

    /// Image `i` in grey, None (and listed as skipped) when it cannot be used.
    fn load(&self, i: usize) -> Option<image::GrayImage> {
        self.sized(i, self.source.load(i, &self.placements[i].file))
    }

    /// Image `i` in colour; None when it is grey or cannot be used (then listed as skipped).
    fn load_rgb(&self, i: usize) -> Option<image::RgbImage> {
        match self.source.load_rgb(i, &self.placements[i].file) {
            Ok(None) => None,
            Ok(Some(img)) => self.sized(i, Ok(img)),
            Err(e) => self.sized::<image::RgbImage>(i, Err(e)),
        }
    }

    /// The occlusion test's view of the relief, for an image that is ortho-rectified.
    fn zbuf(&self, i: usize) -> Option<DepthBuffer> {
        let (map, placed) = (self.relief?, self.placements[i].camera.as_ref()?);
        Some(DepthBuffer::build(
            &self.cam,
            placed,
            map,
            self.config.unknown_relief_m,
        ))
    }

    /// Which placements are still usable (none of their images was refused so far).
    fn usable(&self) -> Vec<bool> {
        let mut usable = vec![true; self.placements.len()];
        for (i, _) in self.skipped.lock().expect("lock").iter() {
            usable[*i] = false;
        }
        usable
    }

    /// The deepest pyramid level a view may sample: a few pixels left on the image's short side.
    fn max_level(&self) -> usize {
        let (cw, ch) = self.size;
        ((cw.min(ch).max(1) as f64).log2().floor() as usize).saturating_sub(2)
    }
}

/// Loads into `cache` the images of `needed` ((placement, pyramid level) pairs) it lacks, in parallel,
/// and drops the others. An image that `build` cannot make stays out of the cache.
fn refresh_cache<T: Send + Sync>(
    cache: &mut ImageCache<T>,
    needed: &[(usize, usize)],
    build: impl Fn(usize, usize) -> Option<T> + Sync,
) {
    let keep: std::collections::HashSet<usize> = needed.iter().map(|n| n.0).collect();
    cache.retain(|i| keep.contains(i));
    let mut missing: Vec<(usize, usize)> = needed
        .iter()
        .copied()
        .filter(|n| !cache.contains_key(&n.0))
        .collect();
    missing.sort_unstable();
    missing.dedup_by_key(|n| n.0);
    let fresh: Vec<Option<(usize, Arc<T>)>> = missing
        .par_iter()
        .map(|&(i, level)| build(i, level).map(|s| (i, Arc::new(s))))
        .collect();
    cache.extend(fresh.into_iter().flatten());
}

/// Pass 1: the flat field (`given`, or estimated from every image when the config asks for one); on
/// the way, the images that cannot be read are found.
fn lighting_stage(
    ctx: &Context<'_>,
    given: Option<FlatField>,
    progress: Progress<'_>,
) -> Result<FlatField, BlendError> {
    let (cw, ch) = (ctx.size.0 as usize, ctx.size.1 as usize);
    let n = ctx.placements.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    Ok(match given {
        Some(f) => f,
        None if ctx.config.compensate_lighting => {
            let est = FlatFieldEstimator::new(ctx.config.flat_field.clone())
                .map_err(|e| BlendError::BadInput(e.to_string()))?;
            let means: Vec<Option<Vec<f32>>> = (0..n)
                .into_par_iter()
                .map(|i| {
                    let r = ctx.load(i).map(|img| est.cell_means(img.as_raw(), cw, ch));
                    progress(
                        "lighting",
                        done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                        n,
                    );
                    r
                })
                .collect();
            let mut est = est;
            for m in means.into_iter().flatten() {
                est.add_cells(m, cw, ch)
                    .map_err(|e| BlendError::BadInput(e.to_string()))?;
            }
            est.finish()
        }
        None => FlatField::identity(cw, ch),
    })
}

/// The coarse global solve and what the later stages take from it.
struct CoarseSolve {
    /// Coarse factor (1: the solve was the full-resolution one).
    factor: usize,
    /// The coarse composite.
    region: Region,
    /// The blended (and levelled) coarse log intensities.
    solution: Vec<f32>,
    /// The views the composite's labels index.
    views: Vec<View>,
    /// The tone map of the whole mosaic.
    tone: ToneMap,
    tally: SolveTally,
}

/// Solver figures over the solves so far.
#[derive(Debug, Clone, Copy, Default)]
struct SolveTally {
    tiles: usize,
    max_cycles: usize,
    worst: f64,
    images_used: usize,
}

/// Pass 2: the whole mosaic solved once at a coarse resolution (module documentation), levelled, and
/// the tone map taken from it.
fn coarse_stage(
    ctx: &Context<'_>,
    flat: &FlatField,
    usable: &[bool],
    progress: Progress<'_>,
) -> Result<CoarseSolve, BlendError> {
    let (grid, config) = (ctx.grid, ctx.config);
    let mut factor = 1usize;
    while grid.width.div_ceil(factor) * grid.height.div_ceil(factor) > config.coarse_max_px {
        factor *= 2;
    }
    let coarse_grid = if factor == 1 {
        grid.clone()
    } else {
        grid.coarsened(factor)
    };
    let coarse_views = views_for(
        &coarse_grid,
        ctx.placements,
        usable,
        &ctx.cam,
        ctx.max_level(),
        ctx.relief,
    )?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let loaded: Vec<Option<(usize, Arc<SourceImage>)>> = coarse_views
        .par_iter()
        .map(|v| {
            let r = ctx.load(v.index).map(|img| {
                let mut s = SourceImage::build(&img, flat, v.level, v.level);
                s.zbuf = ctx.zbuf(v.index);
                (v.index, Arc::new(s))
            });
            progress(
                "coarse: loading",
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
                coarse_views.len(),
            );
            r
        })
        .collect();
    let coarse_cache: Cache = loaded.into_iter().flatten().collect();
    let coarse_views: Vec<View> = coarse_views
        .into_iter()
        .filter(|v| coarse_cache.contains_key(&v.index))
        .collect();
    let all: Vec<usize> = (0..coarse_views.len()).collect();
    if coarse_views.is_empty() {
        return Err(BlendError::BadInput(
            "no readable image covers the mosaic grid".into(),
        ));
    }
    let solver = PoissonSolver::new(config.poisson.clone());
    let rect = [0, coarse_grid.width, 0, coarse_grid.height];
    progress("coarse: solving", 0, 1);
    let region = composite(
        &coarse_views,
        &all,
        &coarse_cache,
        &ctx.cam,
        rect,
        ctx.relief.map(|m| (m, &coarse_grid)),
    );
    let (mut solution, stats0) = solve_region(
        &region,
        &coarse_views,
        &coarse_cache,
        &ctx.cam,
        config,
        &solver,
        None,
    )?;
    if let Some(scale_m) = config.level_scale_m {
        let m = &coarse_grid.pixel_to_world;
        let pixel_m = (m[0][0] * m[1][1] - m[0][1] * m[1][0]).abs().sqrt();
        level(
            &mut solution,
            coarse_grid.width,
            coarse_grid.height,
            scale_m / pixel_m,
        );
    }
    progress("coarse: solving", 1, 1);
    let tone = tone_map(&solution, config.stretch_percentiles);
    let images_in_coarse: std::collections::HashSet<u32> =
        region.label.iter().copied().filter(|&l| l != NO_LABEL).collect();
    if images_in_coarse.is_empty() {
        return Err(BlendError::BadInput("no image covers the mosaic grid".into()));
    }
    Ok(CoarseSolve {
        factor,
        region,
        solution,
        views: coarse_views,
        tone,
        tally: SolveTally {
            tiles: 0,
            max_cycles: stats0.cycles,
            worst: stats0.final_residual(),
            images_used: images_in_coarse.len(),
        },
    })
}

/// Turns blended bands into output rows (tone map, alpha, colour) and hands them to the sink.
struct Emitter<'s, 'c> {
    width: usize,
    tone: ToneMap,
    chroma: Option<&'c chroma::Chroma>,
    sink: &'s mut dyn FnMut(&BlendedRows<'_>) -> Result<(), BlendError>,
    covered_px: usize,
}

impl Emitter<'_, '_> {
    fn emit(
        &mut self,
        y0: usize,
        rows: usize,
        log: &[f32],
        comp: &[f32],
        labels: &[u32],
    ) -> Result<(), BlendError> {
        let tone = self.tone;
        // One exp() per pixel: on the band's rows in parallel (the tiles wait for the sink).
        let gray: Vec<u8> = log
            .par_iter()
            .with_min_len(4096)
            .map(|&v| if v.is_finite() { tone.apply(v) } else { 0 })
            .collect();
        let alpha: Vec<u8> = log.iter().map(|&v| if v.is_finite() { 255 } else { 0 }).collect();
        let width = self.width;
        let rgb: Option<Vec<u8>> = self.chroma.map(|c| {
            let mut rgb = vec![0u8; 3 * gray.len()];
            rgb.par_chunks_mut(3)
                .with_min_len(4096)
                .enumerate()
                .for_each(|(i, px)| {
                    if alpha[i] > 0 {
                        px.copy_from_slice(&c.rgb(i % width, y0 + i / width, gray[i]));
                    }
                });
            rgb
        });
        self.covered_px += alpha.iter().filter(|&&a| a > 0).count();
        (self.sink)(&BlendedRows {
            y0,
            rows,
            width,
            log,
            composite: comp,
            labels,
            gray: &gray,
            rgb: rgb.as_deref(),
            alpha: &alpha,
        })
    }
}

/// The coarse solve was the full-resolution one: streams it out in bands.
fn stream_coarse(
    ctx: &Context<'_>,
    coarse: CoarseSolve,
    out: &mut Emitter<'_, '_>,
    progress: Progress<'_>,
) -> Result<SolveTally, BlendError> {
    let grid = ctx.grid;
    let band = ctx.config.tile_px;
    let labels: Vec<u32> = coarse
        .region
        .label
        .iter()
        .map(|&l| {
            if l == NO_LABEL {
                NO_LABEL
            } else {
                coarse.views[l as usize].index as u32
            }
        })
        .collect();
    for y0 in (0..grid.height).step_by(band) {
        let rows = band.min(grid.height - y0);
        let span = y0 * grid.width..(y0 + rows) * grid.width;
        out.emit(
            y0,
            rows,
            &coarse.solution[span.clone()],
            &coarse.region.value[span.clone()],
            &labels[span],
        )?;
        progress("blending", y0 + rows, grid.height);
    }
    Ok(coarse.tally)
}

/// Pass 3: the fine mosaic tile by tile, band by band, each tile held to the upsampled coarse solve on
/// its margin (module documentation).
fn fine_stage(
    ctx: &Context<'_>,
    flat: &FlatField,
    usable: &[bool],
    coarse: CoarseSolve,
    out: &mut Emitter<'_, '_>,
    progress: Progress<'_>,
) -> Result<SolveTally, BlendError> {
    let (grid, config, cam) = (ctx.grid, ctx.config, &ctx.cam);
    let mut tally = coarse.tally;
    let corr = CoarseRaster {
        factor: coarse.factor,
        w: grid.width.div_ceil(coarse.factor),
        h: grid.height.div_ceil(coarse.factor),
        data: coarse
            .solution
            .iter()
            .zip(&coarse.region.value)
            .map(|(s, v)| s - v)
            .collect(),
    };
    drop(coarse);
    let solver = PoissonSolver::new(config.poisson.clone());
    let fine_views = views_for(grid, ctx.placements, usable, cam, 0, ctx.relief)?;
    let mut cache = Cache::default();
    let (t, m) = (config.tile_px, config.margin_px);
    // Which placements a fine pixel came from (a flag per placement: a set insert per pixel was a
    // second of the blend's serial assembly).
    let mut used = vec![false; ctx.placements.len()];
    for by in (0..grid.height).step_by(t) {
        let bh = t.min(grid.height - by);
        let (ry0, ry1) = (by.saturating_sub(m), (by + bh + m).min(grid.height));
        let band_views: Vec<usize> = (0..fine_views.len())
            .filter(|&k| fine_views[k].bbox[2] < ry1 && fine_views[k].bbox[3] > ry0)
            .collect();
        let needed: Vec<(usize, usize)> = band_views.iter().map(|&k| (fine_views[k].index, 0)).collect();
        refresh_cache(&mut cache, &needed, |i, _| {
            ctx.load(i).map(|img| {
                let mut s = SourceImage::build(&img, flat, 0, 0);
                s.zbuf = ctx.zbuf(i);
                s
            })
        });
        let band_views: Vec<usize> = band_views
            .into_iter()
            .filter(|&k| cache.contains_key(&fine_views[k].index))
            .collect();
        let xs: Vec<usize> = (0..grid.width).step_by(t).collect();
        let results: Vec<Result<TileOut, BlendError>> = xs
            .par_iter()
            .map(|&bx| {
                let bw = t.min(grid.width - bx);
                let rect = [bx.saturating_sub(m), (bx + bw + m).min(grid.width), ry0, ry1];
                let cands: Vec<usize> = band_views
                    .iter()
                    .copied()
                    .filter(|&k| fine_views[k].bbox[0] < rect[1] && fine_views[k].bbox[1] > rect[0])
                    .collect();
                let region = composite(
                    &fine_views,
                    &cands,
                    &cache,
                    cam,
                    rect,
                    ctx.relief.map(|m| (m, grid)),
                );
                let (sol, st) = solve_region(
                    &region,
                    &fine_views,
                    &cache,
                    cam,
                    config,
                    &solver,
                    Some((&corr, [0, grid.width, 0, grid.height])),
                )?;
                Ok(TileOut {
                    bx,
                    bw,
                    region,
                    sol,
                    cycles: st.cycles,
                    residual: st.final_residual(),
                })
            })
            .collect();
        let mut log = vec![f32::NAN; bh * grid.width];
        let mut comp = vec![f32::NAN; bh * grid.width];
        let mut labels = vec![NO_LABEL; bh * grid.width];
        for r in results {
            let tile = r?;
            tally.tiles += 1;
            tally.max_cycles = tally.max_cycles.max(tile.cycles);
            tally.worst = tally.worst.max(tile.residual);
            let reg = &tile.region;
            for yy in 0..bh {
                let ry = by + yy - reg.y0;
                for xx in 0..tile.bw {
                    let rx = tile.bx + xx - reg.x0;
                    let src = ry * reg.w + rx;
                    let dst = yy * grid.width + tile.bx + xx;
                    log[dst] = tile.sol[src];
                    comp[dst] = reg.value[src];
                    let l = reg.label[src];
                    labels[dst] = if l == NO_LABEL {
                        NO_LABEL
                    } else {
                        fine_views[l as usize].index as u32
                    };
                    if l != NO_LABEL {
                        used[labels[dst] as usize] = true;
                    }
                }
            }
        }
        out.emit(by, bh, &log, &comp, &labels)?;
        progress("blending", by + bh, grid.height);
    }
    tally.images_used = used.iter().filter(|&&u| u).count();
    Ok(tally)
}

/// Mean intensity step across seams: for every pair of 4-neighbours with different labels, the jump
/// `|v_p − v_q|` minus what the local gradient on both sides predicts (so smooth texture that crosses a
/// seam scores near zero and an exposure step scores its height). Values are any per-pixel quantity
/// (e.g. blended or composite log intensity); NaN pixels are skipped.
pub fn seam_step(values: &[f32], labels: &[u32], width: usize, height: usize) -> f64 {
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
    if n == 0 { 0.0 } else { sum / n as f64 }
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
