//! Colour: the mosaic's chroma, balanced across frames and carried coarser than the luminance that the
//! Poisson blend solves.
//!
//! A pixel's chroma is the log ratio `ρ_c = ln((C + 1) / (Y + 1))` of each of red, green and blue to its
//! luma `Y` (the weights of [`crate::images::luma`]), so the output recombines as
//! `C = (Y_out + 1)·exp(ρ_c) − 1` around the blended, tone-mapped luminance `Y_out` — which is, to the
//! byte, the grey mosaic of the same frames.
//!
//! Key decision: **chroma is smooth where luminance is not.** The eye reads detail in luminance and
//! tolerates chroma at a fraction of the resolution (as every image codec's chroma subsampling does), so
//! chroma lives on a grid [`BlendConfig::chroma_factor`] times coarser than the mosaic (the coarse solve's
//! grid when that is coarser still, which bounds its memory whatever the survey's size), where each cell
//! is the *feathered average* of the views that see it — weights [`Cam::weight`], falling to zero on
//! every image's border, so a frame's chroma fades in instead of stepping at a seam — and is upsampled
//! bilinearly to every output pixel. No gradient solve is needed for it: the cost over a grey mosaic is
//! one colour decode per frame and one pass over a coarse grid.
//!
//! **Balance.** The water between camera and bottom tints a frame by its range (red is absorbed first),
//! so the same bottom has a different cast in two frames; a white-balance gain is an offset in ρ. Each
//! frame gets a gain `g_i` per channel minimising, over the cells two frames both see,
//!
//! `Σ_pairs W_ij (g_i − g_j + d_ij)² + λ Σ_i W_i g_i²`,
//!
//! where `d_ij` is the weighted mean of `ρ_i − ρ_j` over the pair's common cells (weights: the product of
//! the two feather weights, so the frames' borders, where vignetting tints most, count least), `W_i`
//! the frame's own weight and λ = [`BALANCE_PRIOR`]. The regulariser ties a frame without overlap to
//! its own cast, and at the optimum the `W`-weighted mean of the gains is exactly zero, so the mosaic
//! keeps the frames' common cast. The system is a weighted graph Laplacian plus a positive diagonal,
//! solved by conjugate gradients.

use super::*;
use crate::lighting::SATURATED_DN;
use std::collections::BTreeMap;

/// Weight λ of the gain regulariser relative to the overlaps: small, so that overlaps decide, yet enough
/// to define the gains of frames with no overlap.
pub const BALANCE_PRIOR: f64 = 0.01;

/// Luma weights of red, green, blue (Rec. 709, those of [`crate::images::luma`]).
const LUMA: [f32; 3] = [0.2126, 0.7152, 0.0722];

/// What the colour stage did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourStats {
    /// Output pixels per chroma cell along each side.
    pub chroma_factor: usize,
    /// Frames whose colour went into the mosaic.
    pub colour_images: usize,
    /// Pairs of frames that overlap on the chroma grid.
    pub overlaps: usize,
    /// RMS over overlaps (weighted) and channels of the frames' chroma difference `d_ij`, before the
    /// gains: the colour step a seam would show (log ratio, ≈ relative).
    pub overlap_chroma_rms_before: f64,
    /// The same after the gains: `g_i − g_j + d_ij`.
    pub overlap_chroma_rms_after: f64,
    /// Largest gain of any frame and channel, absolute (log ratio).
    pub max_gain: f64,
}

/// A frame's chroma at one pyramid level: ρ for red, green and blue, the share of clipped sensor pixels
/// pooled alike, and the relief as its camera sees it.
pub(super) struct ChromaImage {
    rho: [Plane; 3],
    clipped: Plane,
    pub(super) zbuf: Option<DepthBuffer>,
}

impl ChromaImage {
    /// Box-filters the channels to `level` (ratio of means: averaging before the logarithm keeps sensor
    /// noise out of the ratio) and takes their log ratios to the luma.
    pub(super) fn build(rgb: &image::RgbImage, level: usize) -> Self {
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let plane = |f: &dyn Fn(&image::Rgb<u8>) -> f32| Plane {
            w,
            h,
            data: rgb.pixels().map(f).collect(),
        };
        let mut chans: [Plane; 3] = std::array::from_fn(|c| plane(&|p| p[c] as f32));
        let mut clipped = plane(&|p| {
            if p.0.iter().any(|&v| v >= SATURATED_DN) {
                1.0
            } else {
                0.0
            }
        });
        for _ in 0..level {
            chans = chans.map(|p| p.half());
            clipped = clipped.half();
        }
        let (lw, lh) = (clipped.w, clipped.h);
        let luma: Vec<f32> = (0..lw * lh)
            .map(|i| (0..3).map(|c| LUMA[c] * chans[c].data[i]).sum())
            .collect();
        let rho = std::array::from_fn(|c| Plane {
            w: lw,
            h: lh,
            data: chans[c]
                .data
                .iter()
                .zip(&luma)
                .map(|(&v, &y)| ((v + 1.0) / (y + 1.0)).ln())
                .collect(),
        });
        Self {
            rho,
            clipped,
            zbuf: None,
        }
    }

    /// ρ at (`u`, `v`) of the stored image and the share of clipped pixels there.
    #[inline]
    fn sample(&self, level: usize, u: f64, v: f64) -> ([f32; 3], f32) {
        let s = (1u32 << level) as f64;
        let (x, y) = ((u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5);
        (
            std::array::from_fn(|c| self.rho[c].bilinear(x, y)),
            self.clipped.bilinear(x, y),
        )
    }
}

/// One view's chroma at one cell.
#[derive(Debug, Clone, Copy)]
struct Sample {
    /// Index into the chroma views.
    view: u32,
    rho: [f32; 3],
    /// Feather weight, lowered where sensor pixels clip.
    w: f32,
}

/// The chroma grid's samples, cell by cell (compressed rows: cell i's samples are
/// `samples[starts[i]..starts[i + 1]]`, in view order).
struct Samples {
    starts: Vec<usize>,
    samples: Vec<Sample>,
}

/// The mosaic's chroma, ready to recombine with the luminance.
pub(super) struct Chroma {
    /// ρ of red, green and blue on the chroma grid, NaN where no colour view sees a cell.
    planes: [CoarseRaster; 3],
}

impl Chroma {
    /// The RGB of the output pixel (x, y) whose tone-mapped luminance is `y8`.
    #[inline]
    pub(super) fn rgb(&self, x: usize, y: usize, y8: u8) -> [u8; 3] {
        let base = y8 as f32 + 1.0;
        std::array::from_fn(|c| {
            let rho = self.planes[c].at(x, y);
            (base * rho.exp() - 1.0).round().clamp(0.0, 255.0) as u8
        })
    }
}

/// The colour stage: `None` when the frames are grey (the first usable frame has no colour), else the
/// balanced chroma on its coarse grid. `coarse_factor` is the coarse solve's.
pub(super) fn chroma_stage(
    ctx: &Context<'_>,
    usable: &[bool],
    coarse_factor: usize,
    progress: Progress<'_>,
) -> Result<Option<(Chroma, ColourStats)>, BlendError> {
    let config = ctx.config;
    if !config.colour {
        return Ok(None);
    }
    let first = (0..ctx.placements.len())
        .filter(|&i| usable[i])
        .find_map(|i| ctx.source.load_rgb(i, &ctx.placements[i].file).ok());
    if !matches!(first, Some(Some(_))) {
        return Ok(None);
    }
    let factor = coarse_factor.max(config.chroma_factor.max(1));
    let cgrid = ctx.grid.coarsened(factor);
    let max_level = ctx.max_level();
    let views = views_for(&cgrid, ctx.placements, usable, &ctx.cam, max_level, ctx.relief)?;
    let samples = sample_views(ctx, &cgrid, &views, progress);
    let colour_images = {
        let mut seen = vec![false; views.len()];
        for s in &samples.samples {
            seen[s.view as usize] = true;
        }
        seen.iter().filter(|&&s| s).count()
    };
    let pairs = overlaps(&samples);
    let gains = if config.balance_colour {
        balance(views.len(), &pairs)
    } else {
        vec![[0.0; 3]; views.len()]
    };
    let (before, after) = overlap_rms(&pairs, &gains);
    let mut planes: [Vec<f32>; 3] = std::array::from_fn(|_| vec![f32::NAN; cgrid.width * cgrid.height]);
    for (i, win) in samples.starts.windows(2).enumerate() {
        let cell = &samples.samples[win[0]..win[1]];
        let wsum: f64 = cell.iter().map(|s| s.w as f64).sum();
        if wsum <= 0.0 {
            continue;
        }
        for (c, plane) in planes.iter_mut().enumerate() {
            let acc: f64 = cell
                .iter()
                .map(|s| s.w as f64 * (s.rho[c] as f64 + gains[s.view as usize][c]))
                .sum();
            plane[i] = (acc / wsum) as f32;
        }
    }
    let stats = ColourStats {
        chroma_factor: factor,
        colour_images,
        overlaps: pairs.len(),
        overlap_chroma_rms_before: before,
        overlap_chroma_rms_after: after,
        max_gain: gains.iter().flatten().fold(0.0, |m: f64, g| m.max(g.abs())),
    };
    let planes = planes.map(|data| CoarseRaster {
        factor,
        w: cgrid.width,
        h: cgrid.height,
        data,
    });
    Ok(Some((Chroma { planes }, stats)))
}

/// Every colour view's chroma at every chroma cell it sees, streamed band by band so that only the
/// frames one band touches are held.
fn sample_views(ctx: &Context<'_>, cgrid: &MosaicGrid, views: &[View], progress: Progress<'_>) -> Samples {
    let (w, h) = (cgrid.width, cgrid.height);
    let band = ctx.config.tile_px;
    let mut cache: ImageCache<ChromaImage> = ImageCache::default();
    let mut starts = Vec::with_capacity(w * h + 1);
    starts.push(0);
    let mut samples = Vec::new();
    for by in (0..h).step_by(band) {
        let bh = band.min(h - by);
        let band_views: Vec<usize> = (0..views.len())
            .filter(|&k| views[k].bbox[2] < by + bh && views[k].bbox[3] > by)
            .collect();
        let levels: Vec<(usize, usize)> = band_views
            .iter()
            .map(|&k| (views[k].index, views[k].level))
            .collect();
        refresh_cache(&mut cache, &levels, |i, level| {
            let rgb = ctx.load_rgb(i)?;
            let mut c = ChromaImage::build(&rgb, level);
            c.zbuf = ctx.zbuf(i);
            Some(c)
        });
        let band_views: Vec<usize> = band_views
            .into_iter()
            .filter(|&k| cache.contains_key(&views[k].index))
            .collect();
        let relief = ctx
            .relief
            .filter(|_| band_views.iter().any(|&k| views[k].ortho.is_some()));
        let depth = relief.map(|map| depth_raster(map, cgrid, [0, w, by, by + bh]));
        let rows: Vec<Vec<(usize, Sample)>> = (by..by + bh)
            .into_par_iter()
            .map(|y| {
                let mut row = Vec::new();
                // The views the relief hides the cell from, used only where none sees it (as the
                // composite draws the luminance there from the best hidden view).
                let mut hidden = Vec::new();
                let row_views: Vec<usize> = band_views
                    .iter()
                    .copied()
                    .filter(|&k| views[k].bbox[2] <= y && y < views[k].bbox[3])
                    .collect();
                for x in 0..w {
                    let d = depth.as_ref().map_or(f32::NAN, |d| d[(y - by) * w + x]);
                    let seen_before = row.len();
                    hidden.clear();
                    for &k in &row_views {
                        let v = &views[k];
                        if x < v.bbox[0] || x >= v.bbox[1] {
                            continue;
                        }
                        let img = &cache[&v.index];
                        let Some((u, vv, seen)) =
                            ctx.cam.view_point(v, img.zbuf.as_ref(), x as f64, y as f64, d)
                        else {
                            continue;
                        };
                        let (rho, clipped) = img.sample(v.level, u, vv);
                        let wt = ctx.cam.weight(u, vv) as f32 * (1.0 - clipped).powi(2);
                        if wt > 0.0 && rho.iter().all(|r| r.is_finite()) {
                            let s = Sample {
                                view: k as u32,
                                rho,
                                w: wt,
                            };
                            if seen {
                                row.push((x, s));
                            } else {
                                hidden.push((x, s));
                            }
                        }
                    }
                    if row.len() == seen_before {
                        row.append(&mut hidden);
                    }
                }
                row
            })
            .collect();
        for row in rows {
            let mut it = row.into_iter().peekable();
            for x in 0..w {
                while let Some((_, s)) = it.next_if(|(sx, _)| *sx == x) {
                    samples.push(s);
                }
                starts.push(samples.len());
            }
        }
        progress("colour", by + bh, h);
    }
    Samples { starts, samples }
}

/// Per pair of views (i < j) that share cells: Σ wᵢwⱼ and Σ wᵢwⱼ (ρᵢ − ρⱼ) per channel; per view its
/// own Σ wᵢ² under the key (i, i).
type Pairs = BTreeMap<(u32, u32), (f64, [f64; 3])>;

fn overlaps(samples: &Samples) -> Pairs {
    let mut pairs = Pairs::new();
    for win in samples.starts.windows(2) {
        let cell = &samples.samples[win[0]..win[1]];
        for (a, sa) in cell.iter().enumerate() {
            let own = pairs.entry((sa.view, sa.view)).or_default();
            own.0 += (sa.w as f64).powi(2);
            for sb in &cell[a + 1..] {
                let wt = sa.w as f64 * sb.w as f64;
                let e = pairs.entry((sa.view, sb.view)).or_default();
                e.0 += wt;
                for c in 0..3 {
                    e.1[c] += wt * (sa.rho[c] - sb.rho[c]) as f64;
                }
            }
        }
    }
    pairs
}

/// The gains minimising the module's energy, per view and channel (zero for a view without samples).
fn balance(n: usize, pairs: &Pairs) -> Vec<[f64; 3]> {
    // A g = b with A = diag(D) − W: D_i = Σ_j W_ij + λ W_i, b_i = −Σ_j W_ij d_{i→j}.
    let mut diag = vec![0.0f64; n];
    let mut b = vec![[0.0f64; 3]; n];
    let mut edges: Vec<(usize, usize, f64)> = Vec::new();
    for (&(i, j), &(wt, sum)) in pairs {
        let (i, j) = (i as usize, j as usize);
        if i == j {
            diag[i] += BALANCE_PRIOR * wt;
            continue;
        }
        if wt <= 0.0 {
            continue;
        }
        diag[i] += wt;
        diag[j] += wt;
        edges.push((i, j, wt));
        for c in 0..3 {
            // d_{i→j} = sum / wt; W_ij d_{i→j} = sum, and d_{j→i} = −d_{i→j}.
            b[i][c] -= sum[c];
            b[j][c] += sum[c];
        }
    }
    let apply = |x: &[f64], out: &mut [f64]| {
        for (o, (d, v)) in out.iter_mut().zip(diag.iter().zip(x)) {
            *o = d * v;
        }
        for &(i, j, wt) in &edges {
            out[i] -= wt * x[j];
            out[j] -= wt * x[i];
        }
    };
    let mut gains = vec![[0.0f64; 3]; n];
    for c in 0..3 {
        let rhs: Vec<f64> = b.iter().map(|v| v[c]).collect();
        let x = conjugate_gradients(&apply, &diag, &rhs);
        for (g, v) in gains.iter_mut().zip(x) {
            g[c] = v;
        }
    }
    gains
}

/// Jacobi-preconditioned conjugate gradients for the SPD system `apply(x) = b` restricted to the
/// unknowns with a positive diagonal (the others stay 0).
fn conjugate_gradients(apply: &dyn Fn(&[f64], &mut [f64]), diag: &[f64], b: &[f64]) -> Vec<f64> {
    let n = b.len();
    let inv: Vec<f64> = diag
        .iter()
        .map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 })
        .collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut x = vec![0.0; n];
    let mut r: Vec<f64> = b
        .iter()
        .zip(&inv)
        .map(|(v, m)| if *m > 0.0 { *v } else { 0.0 })
        .collect();
    let mut z: Vec<f64> = r.iter().zip(&inv).map(|(a, m)| a * m).collect();
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let tol = 1e-20 * dot(&r, &r).max(1e-300);
    let mut ap = vec![0.0; n];
    for _ in 0..4 * n + 10 {
        if dot(&r, &r) <= tol {
            break;
        }
        apply(&p, &mut ap);
        let pap = dot(&p, &ap);
        if pap <= 0.0 {
            break;
        }
        let alpha = rz / pap;
        for k in 0..n {
            x[k] += alpha * p[k];
            r[k] -= alpha * ap[k];
        }
        z = r.iter().zip(&inv).map(|(a, m)| a * m).collect();
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        for k in 0..n {
            p[k] = z[k] + beta * p[k];
        }
    }
    x
}

/// Weighted RMS over overlaps and channels of `d_ij` and of `g_i − g_j + d_ij`.
fn overlap_rms(pairs: &Pairs, gains: &[[f64; 3]]) -> (f64, f64) {
    let (mut w, mut before, mut after) = (0.0, 0.0, 0.0);
    for (&(i, j), &(wt, sum)) in pairs {
        if i == j || wt <= 0.0 {
            continue;
        }
        for c in 0..3 {
            let d = sum[c] / wt;
            before += wt * d * d;
            after += wt * (gains[i as usize][c] - gains[j as usize][c] + d).powi(2);
        }
        w += 3.0 * wt;
    }
    if w > 0.0 {
        ((before / w).sqrt(), (after / w).sqrt())
    } else {
        (0.0, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cells seen by views with the given ρ per view (the scene's own chroma plus each view's cast).
    fn samples_of(cells: &[Vec<(u32, [f32; 3])>]) -> Samples {
        let mut starts = vec![0];
        let mut samples = Vec::new();
        for cell in cells {
            for &(view, rho) in cell {
                samples.push(Sample { view, rho, w: 1.0 });
            }
            starts.push(samples.len());
        }
        Samples { starts, samples }
    }

    #[test]
    fn gains_remove_a_known_cast_and_keep_the_common_one() {
        // Three frames along a track: frame 0 and 1 overlap, 1 and 2 overlap. Frame 1 is seen through
        // more water (redder is lost: ρ_R −0.2, ρ_B +0.1 against the others); the scene's chroma varies.
        let cast = [[0.0f32, 0.0, 0.0], [-0.2, 0.0, 0.1], [0.0, 0.0, 0.0]];
        let scene = |k: usize| [0.05 * (k % 5) as f32, -0.02, -0.1 + 0.01 * (k % 3) as f32];
        let plus = |a: [f32; 3], b: [f32; 3]| std::array::from_fn(|c| a[c] + b[c]);
        let mut cells = Vec::new();
        for k in 0..40 {
            // Cells 0..10 only frame 0, 10..20 frames 0 and 1, 20..30 frames 1 and 2, 30..40 frame 2.
            let seen: &[u32] = match k / 10 {
                0 => &[0],
                1 => &[0, 1],
                2 => &[1, 2],
                _ => &[2],
            };
            cells.push(
                seen.iter()
                    .map(|&v| (v, plus(scene(k), cast[v as usize])))
                    .collect(),
            );
        }
        let s = samples_of(&cells);
        let pairs = overlaps(&s);
        let g = balance(3, &pairs);
        // Every frame's corrected cast is the same: the step between them is gone …
        for c in 0..3 {
            let corrected: Vec<f64> = (0..3).map(|v| cast[v][c] as f64 + g[v][c]).collect();
            assert!(
                (corrected[0] - corrected[1]).abs() < 3e-3 && (corrected[1] - corrected[2]).abs() < 3e-3,
                "channel {c}: {corrected:?}"
            );
        }
        let (before, after) = overlap_rms(&pairs, &g);
        assert!(before > 0.1 && after < 3e-3, "before {before}, after {after}");
        // … and the weighted mean gain is zero: the common cast is the frames' (frame 1 moves most).
        let own: Vec<f64> = (0..3).map(|v| pairs[&(v as u32, v as u32)].0).collect();
        for c in 0..3 {
            let mean: f64 =
                own.iter().zip(&g).map(|(w, gv)| w * gv[c]).sum::<f64>() / own.iter().sum::<f64>();
            assert!(mean.abs() < 1e-9, "channel {c}: mean gain {mean}");
        }
        assert!(g[1][0] > 0.1 && g[1][0] > 1.5 * g[0][0].abs(), "{g:?}");
    }

    #[test]
    fn a_frame_without_overlap_keeps_its_own_colour() {
        let s = samples_of(&[vec![(0, [0.3, 0.0, -0.3])], vec![(1, [-0.1, 0.0, 0.1])]]);
        let g = balance(2, &overlaps(&s));
        assert!(g.iter().flatten().all(|v| v.abs() < 1e-12), "{g:?}");
    }

    #[test]
    fn chroma_is_the_log_ratio_to_luma_and_recombines_to_the_colour() {
        // A uniform orange frame: ρ at level 0 and 2, and the recombination around its own luma.
        let (r, g, b) = (200u8, 120u8, 40u8);
        let img = image::RgbImage::from_pixel(16, 12, image::Rgb([r, g, b]));
        let y = 0.2126 * r as f32 + 0.7152 * g as f32 + 0.0722 * b as f32;
        for level in [0, 2] {
            let c = ChromaImage::build(&img, level);
            let (rho, clipped) = c.sample(level, 7.3, 5.1);
            assert_eq!(clipped, 0.0);
            for (k, v) in [r, g, b].into_iter().enumerate() {
                let want = ((v as f32 + 1.0) / (y + 1.0)).ln();
                assert!(
                    (rho[k] - want).abs() < 1e-5,
                    "level {level} channel {k}: {} vs {want}",
                    rho[k]
                );
            }
            let planes = rho.map(|v| CoarseRaster {
                factor: 1,
                w: 1,
                h: 1,
                data: vec![v],
            });
            let luma8 = crate::images::luma(&img).get_pixel(0, 0)[0];
            let got = Chroma { planes }.rgb(0, 0, luma8);
            for (k, v) in [r, g, b].into_iter().enumerate() {
                assert!(
                    (got[k] as i32 - v as i32).abs() <= 1,
                    "{got:?} vs {:?}",
                    [r, g, b]
                );
            }
        }
        // A clipped frame says so.
        let white = image::RgbImage::from_pixel(8, 8, image::Rgb([255, 255, 255]));
        assert_eq!(ChromaImage::build(&white, 1).sample(1, 3.0, 3.0).1, 1.0);
    }
}
