//! The blend's stages (module documentation of [`super`]): what they share ([`Context`]), the flat
//! field, the coarse global solve, and the output — the coarse solve streamed out or the fine tiles —
//! through an [`Emitter`] that tone-maps and colours each band.

use super::*;

/// What every stage shares: the inputs, the camera, and the images found unreadable so far.
pub(super) struct Context<'a> {
    pub(super) placements: &'a [ImagePlacement],
    pub(super) source: &'a dyn ImageSource,
    pub(super) grid: &'a MosaicGrid,
    pub(super) config: &'a BlendConfig,
    pub(super) relief: Option<&'a HeightMap>,
    pub(super) cam: Cam,
    /// The camera model's image size.
    pub(super) size: (u32, u32),
    /// Images left out, with the reason.
    pub(super) skipped: Mutex<Vec<(usize, String)>>,
}

impl<'a> Context<'a> {
    /// Refuses inputs no blend can use.
    pub(super) fn check(inputs: &BlendInputs<'a>) -> Result<Self, BlendError> {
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
    pub(super) fn load(&self, i: usize) -> Option<image::GrayImage> {
        self.sized(i, self.source.load(i, &self.placements[i].file))
    }

    /// Image `i` in colour; None when it is grey or cannot be used (then listed as skipped).
    pub(super) fn load_rgb(&self, i: usize) -> Option<image::RgbImage> {
        match self.source.load_rgb(i, &self.placements[i].file) {
            Ok(None) => None,
            Ok(Some(img)) => self.sized(i, Ok(img)),
            Err(e) => self.sized::<image::RgbImage>(i, Err(e)),
        }
    }

    /// The occlusion test's view of the relief, for an image that is ortho-rectified.
    pub(super) fn zbuf(&self, i: usize) -> Option<DepthBuffer> {
        let (map, placed) = (self.relief?, self.placements[i].camera.as_ref()?);
        Some(DepthBuffer::build(
            &self.cam,
            placed,
            map,
            self.config.unknown_relief_m,
        ))
    }

    /// Which placements are still usable (none of their images was refused so far).
    pub(super) fn usable(&self) -> Vec<bool> {
        let mut usable = vec![true; self.placements.len()];
        for (i, _) in self.skipped.lock().expect("lock").iter() {
            usable[*i] = false;
        }
        usable
    }

    /// The deepest pyramid level a view may sample: a few pixels left on the image's short side.
    pub(super) fn max_level(&self) -> usize {
        let (cw, ch) = self.size;
        ((cw.min(ch).max(1) as f64).log2().floor() as usize).saturating_sub(2)
    }
}

/// Loads into `cache` the images of `needed` ((placement, pyramid level) pairs) it lacks, in parallel,
/// and drops the others. An image that `build` cannot make stays out of the cache.
pub(super) fn refresh_cache<T: Send + Sync>(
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
pub(super) fn lighting_stage(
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
pub(super) struct CoarseSolve {
    /// Coarse factor (1: the solve was the full-resolution one).
    pub(super) factor: usize,
    /// The coarse composite.
    pub(super) region: Region,
    /// The blended (and levelled) coarse log intensities.
    pub(super) solution: Vec<f32>,
    /// The views the composite's labels index.
    pub(super) views: Vec<View>,
    /// The tone map of the whole mosaic.
    pub(super) tone: ToneMap,
    pub(super) tally: SolveTally,
}

/// Solver figures over the solves so far.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SolveTally {
    pub(super) tiles: usize,
    pub(super) max_cycles: usize,
    pub(super) worst: f64,
    pub(super) images_used: usize,
}

/// Pass 2: the whole mosaic solved once at a coarse resolution (module documentation), levelled, and
/// the tone map taken from it.
pub(super) fn coarse_stage(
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
pub(super) struct Emitter<'s, 'c> {
    pub(super) width: usize,
    pub(super) tone: ToneMap,
    pub(super) chroma: Option<&'c chroma::Chroma>,
    pub(super) sink: &'s mut dyn FnMut(&BlendedRows<'_>) -> Result<(), BlendError>,
    pub(super) covered_px: usize,
}

impl Emitter<'_, '_> {
    pub(super) fn emit(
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
pub(super) fn stream_coarse(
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
pub(super) fn fine_stage(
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
