//! Photometric refinement of the height map by a plane sweep over the images.
//!
//! Why: the height map of [`crate::relief`] comes from the bundle adjustment's tie points, and those are
//! features matched between images. Where a rock's top or flank carries none (steep flanks seldom do:
//! the same patch looks different from every side), the membrane bridges the gap with the ground
//! around it, and every view draws that part of the rock where its own parallax puts it, centimetres
//! apart: the mosaic's largest geometric errors. The images themselves
//! say where the bottom is: at the right depth every view that sees a node shows the same texture there.
//!
//! Method (Collins' plane sweep, with the cameras the bundle adjustment estimated), per node of the map
//! that is not level, measured ground already:
//! 1. **Views**: the cameras whose image holds the node, most nadir first; the first is the reference,
//!    the others must stand at least [`SweepConfig::min_baseline_m`] from it (a view beside the reference
//!    sees no parallax and agrees at every depth).
//! 2. **Sweep**: at candidate depths from [`SweepConfig::up_m`] above the map's depth to
//!    [`SweepConfig::down_m`] below it, a level patch of the bottom ([`SweepConfig::patch_m`] square,
//!    `patch_samples`² points) is sampled in every view (bilinear, on images averaged over
//!    `image_scale`² blocks, which also smooths the score along the sweep); the score is the mean
//!    normalised cross-correlation of the other views with the reference. The step is what moves the
//!    most oblique view by [`SweepConfig::step_px`] pixels; the best depth is refined at a quarter of
//!    that, then by a parabola.
//! 3. **Acceptance**: a score of at least [`SweepConfig::min_ncc`], a reference patch with texture
//!    ([`SweepConfig::min_contrast`]) and a peak that stands [`SweepConfig::min_margin`] above any other
//!    (repeated texture, or none, gives several).
//! 4. **Combination**: a node the tie points measured keeps their depth when the sweep agrees within
//!    [`SweepConfig::agree_m`] (they are finer than the sweep on level ground) and takes the sweep's
//!    otherwise; a node they did not measure takes the sweep's. A sweep depth more than
//!    [`SweepConfig::max_median_dev_m`] from the median of its neighbours is dropped (a false peak is
//!    lone; a rock's flank is a slope, whose median is the node's own depth). The map is then rebuilt
//!    from all measured nodes ([`HeightMap`]'s membrane and trust rules), so the sweep also extends the
//!    area the mosaic is drawn on.
//!
//! The nodes are independent, so they run in parallel and the result does not depend on the thread
//! count.

use crate::PlacedCamera;
use crate::images::ImageSource;
pub use crate::surface::SweepConfig;
use crate::surface::{HeightMap, HeightMapConfig, ReliefError};
use image::GrayImage;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use types::CameraModel;
use types::stats::median;

/// What the sweep did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SweepStats {
    /// Nodes swept (seen by two views or more, and not level measured ground).
    pub swept: usize,
    /// Of those, the ones whose best depth was accepted.
    pub confident: usize,
    /// Measured nodes whose depth the sweep confirmed.
    pub confirmed: usize,
    /// Measured nodes whose depth it replaced.
    pub corrected: usize,
    /// Unmeasured nodes it measured.
    pub added: usize,
    /// Accepted depths dropped by the neighbourhood check.
    pub dropped: usize,
}

/// One image for the sweep: its camera and its pixels, averaged over `scale`² blocks.
pub struct SweepImage {
    centre: Vector3<f64>,
    r_cw: Matrix3<f64>,
    scale: f64,
    width: usize,
    height: usize,
    pixels: Vec<f32>,
}

impl SweepImage {
    /// The image `full` (as stored, distorted) taken by `camera`, averaged over `scale`² blocks.
    pub fn new(camera: &PlacedCamera, full: &GrayImage, scale: u32) -> Self {
        let s = scale.max(1) as usize;
        let (w, h) = (full.width() as usize / s, full.height() as usize / s);
        let raw = full.as_raw();
        let stride = full.width() as usize;
        let norm = 1.0 / (s * s) as f32;
        let mut pixels = vec![0.0f32; w * h];
        for (y, row) in pixels.chunks_mut(w.max(1)).enumerate().take(h) {
            for (x, p) in row.iter_mut().enumerate() {
                let mut sum = 0u32;
                for yy in y * s..(y + 1) * s {
                    sum += raw[yy * stride + x * s..yy * stride + (x + 1) * s]
                        .iter()
                        .map(|&v| v as u32)
                        .sum::<u32>();
                }
                *p = sum as f32 * norm;
            }
        }
        Self {
            centre: Vector3::from(camera.centre),
            r_cw: Matrix3::from_row_slice(&camera.r_wc).transpose(),
            scale: s as f64,
            width: w,
            height: h,
            pixels,
        }
    }

    /// The averaged image's (distorted) pixel of bottom point `x` ({W}), or None behind the camera.
    #[inline]
    fn project(&self, cam: &CameraModel, x: &Vector3<f64>) -> Option<(f64, f64)> {
        let q = self.r_cw * (x - self.centre);
        if q.z <= 1e-3 {
            return None;
        }
        let (u, v) = cam.project_normalised(q.x / q.z, q.y / q.z);
        Some(((u + 0.5) / self.scale - 0.5, (v + 0.5) / self.scale - 0.5))
    }

    /// The level patch centred on `x`, `half` m a side from its centre with `n`² samples, into `out`;
    /// false when part of it falls outside the image. The patch is mapped by the projection's affine
    /// approximation about its centre (a 2.4 cm patch bends by a hundredth of a pixel).
    fn patch(&self, cam: &CameraModel, x: &Vector3<f64>, half: f64, n: usize, out: &mut Vec<f32>) -> bool {
        out.clear();
        let (Some(c), Some(pn), Some(pe)) = (
            self.project(cam, x),
            self.project(cam, &(x + Vector3::new(half, 0.0, 0.0))),
            self.project(cam, &(x + Vector3::new(0.0, half, 0.0))),
        ) else {
            return false;
        };
        let (dn, de) = ((pn.0 - c.0, pn.1 - c.1), (pe.0 - c.0, pe.1 - c.1));
        // The patch is a parallelogram on the image: inside when its corners are (with a margin for
        // rounding along the rows), and then every sample's 2 × 2 neighbourhood is.
        let (umax, vmax) = (self.width as f64 - 1.001, self.height as f64 - 1.001);
        let inside = |a: f64, b: f64| {
            let (u, v) = (c.0 + a * dn.0 + b * de.0, c.1 + a * dn.1 + b * de.1);
            u >= 0.0 && v >= 0.0 && u < umax && v < vmax
        };
        if !(inside(-1.0, -1.0) && inside(-1.0, 1.0) && inside(1.0, -1.0) && inside(1.0, 1.0)) {
            return false;
        }
        let step = 2.0 / (n - 1).max(1) as f64;
        let (w, p) = (self.width, &self.pixels);
        for i in 0..n {
            let a = -1.0 + i as f64 * step;
            let (u0, v0) = (c.0 + a * dn.0 - de.0, c.1 + a * dn.1 - de.1);
            for j in 0..n {
                let b = j as f64 * step;
                let (u, v) = ((u0 + b * de.0).max(0.0), (v0 + b * de.1).max(0.0));
                let (x, y) = (u as usize, v as usize);
                let (fx, fy) = ((u - x as f64) as f32, (v - y as f64) as f32);
                let k = y * w + x;
                let top = p[k] + fx * (p[k + 1] - p[k]);
                let bottom = p[k + w] + fx * (p[k + w + 1] - p[k + w]);
                out.push(top + fy * (bottom - top));
            }
        }
        true
    }
}

/// Normalised cross-correlation of two equally long samples; None when either is flat.
fn ncc(a: &[f32], b: &[f32]) -> Option<f64> {
    let n = a.len() as f64;
    let (ma, mb) = (
        a.iter().map(|&v| v as f64).sum::<f64>() / n,
        b.iter().map(|&v| v as f64).sum::<f64>() / n,
    );
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (x as f64 - ma, y as f64 - mb);
        sab += x * y;
        saa += x * x;
        sbb += y * y;
    }
    (saa > 1e-9 && sbb > 1e-9).then(|| sab / (saa * sbb).sqrt())
}

/// Standard deviation of a sample.
fn std_dev(a: &[f32]) -> f64 {
    let n = a.len() as f64;
    let m = a.iter().map(|&v| v as f64).sum::<f64>() / n;
    (a.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n).sqrt()
}

/// The views of one node and what scoring a depth needs.
struct NodeSweep<'a> {
    cam: &'a CameraModel,
    images: &'a [SweepImage],
    /// Reference first.
    views: Vec<usize>,
    north: f64,
    east: f64,
    half: f64,
    n: usize,
}

impl NodeSweep<'_> {
    /// Mean correlation of the other views with the reference at `depth`, and the reference patch's
    /// standard deviation; None where the reference does not hold the patch or no other view does.
    fn score(&self, depth: f64, n: usize, a: &mut Vec<f32>, b: &mut Vec<f32>) -> Option<(f64, f64)> {
        let x = Vector3::new(self.north, self.east, depth);
        if !self.images[self.views[0]].patch(self.cam, &x, self.half, n, a) {
            return None;
        }
        let (mut sum, mut count) = (0.0, 0usize);
        for &v in &self.views[1..] {
            if self.images[v].patch(self.cam, &x, self.half, n, b)
                && let Some(c) = ncc(a, b)
            {
                sum += c;
                count += 1;
            }
        }
        (count > 0).then(|| (sum / count as f64, std_dev(a)))
    }

    /// Pixels of the most oblique view's parallax per metre of depth at `depth`.
    fn parallax_rate(&self, depth: f64) -> f64 {
        let x0 = Vector3::new(self.north, self.east, depth);
        let x1 = Vector3::new(self.north, self.east, depth + 0.01);
        self.views
            .iter()
            .filter_map(|&v| {
                let (a, b) = (
                    self.images[v].project(self.cam, &x0)?,
                    self.images[v].project(self.cam, &x1)?,
                );
                Some((b.0 - a.0).hypot(b.1 - a.1) / 0.01)
            })
            .fold(0.0, f64::max)
    }

    /// The accepted depth between `lo` and `hi` (module documentation, steps 2–3).
    fn best_depth(&self, lo: f64, hi: f64, cfg: &SweepConfig) -> Option<f64> {
        let rate = self.parallax_rate(0.5 * (lo + hi));
        if rate.is_nan() || rate <= 0.0 {
            return None;
        }
        let step = (cfg.step_px / rate).clamp(0.001, 0.01);
        let steps = ((hi - lo) / step).ceil() as usize;
        let (mut a, mut b) = (Vec::new(), Vec::new());
        // The coarse scan on every other sample of the patch: a quarter of the cost, the same peak.
        let coarse_n = if self.n >= 7 { self.n.div_ceil(2) } else { self.n };
        let coarse: Vec<f64> = (0..=steps)
            .map(|k| {
                self.score(lo + k as f64 * step, coarse_n, &mut a, &mut b)
                    .map_or(f64::NEG_INFINITY, |s| s.0)
            })
            .collect();
        let kb = (0..coarse.len()).fold(0, |best, k| if coarse[k] > coarse[best] { k } else { best });
        let second = coarse
            .iter()
            .enumerate()
            .filter(|&(k, _)| k.abs_diff(kb) > 2)
            .map(|(_, &s)| s)
            .fold(f64::NEG_INFINITY, f64::max);
        // Fine: ±1 coarse step at a quarter of it, then a parabola through the best and its neighbours.
        let d0 = lo + kb as f64 * step;
        let fine_step = 0.25 * step;
        let fine: Vec<(f64, f64)> = (-4..=4)
            .map(|k| {
                let d = d0 + k as f64 * fine_step;
                (
                    d,
                    self.score(d, self.n, &mut a, &mut b)
                        .map_or(f64::NEG_INFINITY, |s| s.0),
                )
            })
            .collect();
        let kf = (0..fine.len()).fold(0, |best, k| if fine[k].1 > fine[best].1 { k } else { best });
        let (mut d, s) = fine[kf];
        if kf > 0 && kf + 1 < fine.len() {
            let (sm, sp) = (fine[kf - 1].1, fine[kf + 1].1);
            let curv = sm - 2.0 * s + sp;
            if curv < 0.0 && sm.is_finite() && sp.is_finite() {
                d += (0.5 * (sm - sp) / curv).clamp(-0.5, 0.5) * fine_step;
            }
        }
        let (score, contrast) = self.score(d, self.n, &mut a, &mut b)?;
        let score = score.max(s);
        (score >= cfg.min_ncc && contrast >= cfg.min_contrast && score - second >= cfg.min_margin)
            .then_some(d)
    }
}

/// The sweep's images: the placements that carry a camera, loaded from `source` in parallel and
/// averaged by `scale`; an image that does not load is left out of the sweep (the blend names it).
pub fn load_images(
    placements: &[crate::ImagePlacement],
    source: &dyn ImageSource,
    scale: u32,
) -> Vec<SweepImage> {
    placements
        .par_iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let camera = p.camera.as_ref()?;
            let full = source.load(i, &p.file).ok()?;
            Some(SweepImage::new(camera, &full, scale))
        })
        .collect()
}

/// The images by their cameras' horizontal position, in cells of the largest footprint's radius.
struct NearViews<'a> {
    images: &'a [SweepImage],
    cam: &'a CameraModel,
    reach: f64,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl<'a> NearViews<'a> {
    fn new(images: &'a [SweepImage], cam: &'a CameraModel, map: &HeightMap, cfg: &SweepConfig) -> Self {
        let (_, deepest) = map.depth_range();
        let diag = ((cam.width as f64 / cam.fx).powi(2) + (cam.height as f64 / cam.fy).powi(2)).sqrt() * 0.5;
        let reach = images
            .iter()
            .map(|im| (deepest + cfg.down_m - im.centre.z).max(0.0) * diag * 1.3)
            .fold(0.05, f64::max);
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, im) in images.iter().enumerate() {
            cells
                .entry((
                    (im.centre.x / reach).floor() as i64,
                    (im.centre.y / reach).floor() as i64,
                ))
                .or_default()
                .push(i);
        }
        Self {
            images,
            cam,
            reach,
            cells,
        }
    }

    /// The images holding bottom point `x` at least `margin` pixels inside their frame, as (horizontal
    /// distance of the camera from `x`, image), nearest first.
    fn of(&self, x: &Vector3<f64>, margin: f64) -> Vec<(f64, usize)> {
        let (kn, ke) = (
            (x.x / self.reach).floor() as i64,
            (x.y / self.reach).floor() as i64,
        );
        let mut near = Vec::new();
        for dn in -1..=1 {
            for de in -1..=1 {
                for &i in self.cells.get(&(kn + dn, ke + de)).map_or(&[][..], |v| &v[..]) {
                    let im = &self.images[i];
                    let Some((u, v)) = im.project(self.cam, x) else {
                        continue;
                    };
                    let (w, h) = (im.width as f64 - 1.0 - margin, im.height as f64 - 1.0 - margin);
                    if u >= margin && v >= margin && u < w && v < h {
                        near.push(((im.centre.x - x.x).hypot(im.centre.y - x.y), i));
                    }
                }
            }
        }
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        near
    }
}

/// The map `map` refined by the sweep over `images` (module documentation); `relief` gives the trust
/// rule of the rebuilt map ([`HeightMapConfig::max_gap_m`]).
pub fn refine_height_map(
    map: &HeightMap,
    images: &[SweepImage],
    cam: &CameraModel,
    relief: &HeightMapConfig,
    cfg: &SweepConfig,
) -> Result<(HeightMap, SweepStats), ReliefError> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if cfg.patch_samples < 2 || !positive(cfg.patch_m) || cfg.max_views < 2 || !positive(cfg.step_px) {
        return Err(ReliefError::BadPoints(format!(
            "relief.sweep: patch_samples ({}) ≥ 2, patch_m ({}) > 0, max_views ({}) ≥ 2 and step_px ({}) > 0",
            cfg.patch_samples, cfg.patch_m, cfg.max_views, cfg.step_px
        )));
    }
    let (cols, rows) = map.size();
    let (north0, east0) = map.origin();
    let cell = map.cell_m();
    let nodes = map.nodes();
    let measured = map.measured();
    let near_views = NearViews::new(images, cam, map, cfg);
    let level = |k: usize| {
        if !measured[k] {
            return false;
        }
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for kk in map.window(k, 2).filter(|&kk| measured[kk]) {
            lo = lo.min(nodes[kk]);
            hi = hi.max(nodes[kk]);
        }
        ((hi - lo) as f64) < cfg.smooth_range_m
    };
    let half = 0.5 * cfg.patch_m;
    let result: Vec<Option<f64>> = (0..rows * cols)
        .into_par_iter()
        .with_min_len(cols.max(1))
        .map(|k| {
            let d0 = nodes[k] as f64;
            if d0.is_nan() || level(k) {
                return None;
            }
            let (north, east) = (
                north0 + (k / cols) as f64 * cell,
                east0 + (k % cols) as f64 * cell,
            );
            let x = Vector3::new(north, east, d0);
            let near = near_views.of(&x, 2.0);
            let &(_, reference) = near.first()?;
            let rc = images[reference].centre;
            let mut views = vec![reference];
            for &(_, i) in &near[1..] {
                let c = images[i].centre;
                if (c.x - rc.x).hypot(c.y - rc.y) >= cfg.min_baseline_m {
                    views.push(i);
                    if views.len() == cfg.max_views {
                        break;
                    }
                }
            }
            if views.len() < 2 {
                return None;
            }
            let shallowest = views
                .iter()
                .map(|&v| images[v].centre.z)
                .fold(f64::NEG_INFINITY, f64::max);
            let lo = (d0 - cfg.up_m).max(shallowest + 0.05);
            let hi = d0 + cfg.down_m;
            if lo >= hi {
                return None;
            }
            let node = NodeSweep {
                cam,
                images,
                views,
                north,
                east,
                half,
                n: cfg.patch_samples,
            };
            Some(node.best_depth(lo, hi, cfg).unwrap_or(f64::NAN))
        })
        .collect();
    let mut stats = SweepStats {
        swept: result.iter().filter(|r| r.is_some()).count(),
        confident: result.iter().filter(|r| r.is_some_and(|d| !d.is_nan())).count(),
        ..SweepStats::default()
    };
    // The measured cells, then the sweep's depths where they differ or the ties had none.
    let mut cells: Vec<f64> = (0..rows * cols)
        .map(|k| if measured[k] { nodes[k] as f64 } else { f64::NAN })
        .collect();
    let mut from_sweep = vec![false; rows * cols];
    for (k, r) in result.iter().enumerate() {
        let Some(d) = r.filter(|d| !d.is_nan()) else {
            continue;
        };
        if measured[k] && (d - nodes[k] as f64).abs() <= cfg.agree_m {
            stats.confirmed += 1;
            continue;
        }
        cells[k] = d;
        from_sweep[k] = true;
    }
    // The neighbourhood check, against the cells as they stand before it.
    let before = cells.clone();
    let mut nb = Vec::with_capacity(8);
    for k in (0..rows * cols).filter(|&k| from_sweep[k]) {
        nb.clear();
        nb.extend(
            map.window(k, 1)
                .filter(|&kk| kk != k)
                .map(|kk| before[kk])
                .filter(|v| !v.is_nan()),
        );
        let keep =
            nb.len() >= 2 && median(&mut nb).is_some_and(|m| (before[k] - m).abs() <= cfg.max_median_dev_m);
        if !keep {
            stats.dropped += 1;
            cells[k] = if measured[k] { nodes[k] as f64 } else { f64::NAN };
        } else if measured[k] {
            stats.corrected += 1;
        } else {
            stats.added += 1;
        }
    }
    // A hole the sweep could not measure either (its top clipped white by the lights, or no texture) is
    // not trusted beyond the ties' reach just because ground ties ring it: a rock the ties missed is
    // that too, and the membrane would lay it flat.
    let distrust: Vec<bool> = (0..rows * cols)
        .map(|k| cells[k].is_nan() && result[k].is_some_and(f64::is_nan))
        .collect();
    let (refined, _, _) = HeightMap::from_cells(
        map.lattice(),
        &cells,
        relief.max_gap_m,
        relief.min_island_m2,
        &distrust,
    )?;
    Ok((refined, stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    const GROUND: f64 = 10.0;

    /// A smooth 8 cm bump on level ground.
    fn bottom(n: f64, e: f64) -> f64 {
        GROUND - 0.08 * (-(n * n + e * e) / (2.0 * 0.06f64.powi(2))).exp()
    }

    /// Value noise on a 4 mm lattice: texture with no repeat; flat within `.1` m of the origin.
    struct Texture(Vec<f32>, f64);

    impl Texture {
        const N: usize = 200;
        const CELL: f64 = 0.004;
        fn new() -> Self {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            Self(
                (0..Self::N * Self::N)
                    .map(|_| rng.random_range(40.0..220.0))
                    .collect(),
                0.0,
            )
        }
        fn at(&self, n: f64, e: f64) -> f64 {
            if n.hypot(e) < self.1 {
                return 250.0;
            }
            let h = Self::N as f64 / 2.0;
            let (x, y) = (
                (e / Self::CELL + h).clamp(0.0, h * 2.0 - 2.0),
                (n / Self::CELL + h).clamp(0.0, h * 2.0 - 2.0),
            );
            let (i, j) = (x as usize, y as usize);
            let (fx, fy) = (x - i as f64, y - j as f64);
            let v = |i: usize, j: usize| self.0[j * Self::N + i] as f64;
            let top = v(i, j) + fx * (v(i + 1, j) - v(i, j));
            let bot = v(i, j + 1) + fx * (v(i + 1, j + 1) - v(i, j + 1));
            top + fy * (bot - top)
        }
    }

    fn camera() -> CameraModel {
        CameraModel {
            width: 320,
            height: 240,
            fx: 400.0,
            fy: 400.0,
            cx: 159.5,
            cy: 119.5,
            k1: 0.0,
            k2: 0.0,
            offset_m: [0.0; 3],
            ..Default::default()
        }
    }

    /// Looking down, image u along east, v along south.
    fn placed(n: f64, e: f64) -> PlacedCamera {
        PlacedCamera {
            centre: [n, e, GROUND - 0.5],
            r_wc: [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        }
    }

    /// The image of the bottom from `p`: each pixel's ray meets the bottom where a fixed-point iteration
    /// on the depth converges (the bump's slope times the rays' obliquity is well under 1).
    fn render(p: &PlacedCamera, cam: &CameraModel, tex: &Texture) -> GrayImage {
        let r = Matrix3::from_row_slice(&p.r_wc);
        let c = Vector3::from(p.centre);
        GrayImage::from_fn(cam.width, cam.height, |u, v| {
            let ray = r * Vector3::new((u as f64 - cam.cx) / cam.fx, (v as f64 - cam.cy) / cam.fy, 1.0);
            let mut d = GROUND;
            for _ in 0..40 {
                let l = (d - c.z) / ray.z;
                d = bottom(c.x + l * ray.x, c.y + l * ray.y);
            }
            let l = (d - c.z) / ray.z;
            image::Luma([tex.at(c.x + l * ray.x, c.y + l * ray.y).round() as u8])
        })
    }

    fn images(tex: &Texture) -> Vec<SweepImage> {
        let cam = camera();
        [
            (-0.06, -0.06),
            (-0.06, 0.06),
            (0.06, -0.06),
            (0.06, 0.06),
            (0.0, 0.0),
        ]
        .iter()
        .map(|&(n, e)| {
            let p = placed(n, e);
            SweepImage::new(&p, &render(&p, &cam, tex), 2)
        })
        .collect()
    }

    /// Tie points on the level ground around the bump only, as features that failed on its top leave
    /// it; the map with no margin.
    fn ring_map() -> (HeightMap, HeightMapConfig) {
        let mut ties = Vec::new();
        for i in -15..=15 {
            for j in -15..=15 {
                let (n, e) = (i as f64 * 0.01, j as f64 * 0.01);
                if n.hypot(e) > 0.12 {
                    ties.push([n, e, bottom(n, e)]);
                }
            }
        }
        let relief = HeightMapConfig {
            margin_m: 0.0,
            ..HeightMapConfig::default()
        };
        (HeightMap::from_points(&ties, &relief).unwrap().0, relief)
    }

    #[test]
    fn the_sweep_finds_a_bump_the_tie_points_missed() {
        let (cam, images) = (camera(), images(&Texture::new()));
        let (map, relief) = ring_map();
        assert!(
            (map.depth_at(0.0, 0.0) - bottom(0.0, 0.0)).abs() > 0.07,
            "the membrane bridges the bump"
        );
        let (refined, st) = refine_height_map(&map, &images, &cam, &relief, &SweepConfig::default()).unwrap();
        assert!(st.added >= 20, "{st:?}");
        // Every node the sweep measured on the bump is within 4 mm of the truth.
        let (cols, rows) = refined.size();
        let (n0, e0) = refined.origin();
        let mut errors = Vec::new();
        for k in 0..cols * rows {
            let (n, e) = (n0 + (k / cols) as f64 * 0.02, e0 + (k % cols) as f64 * 0.02);
            if refined.measured()[k] && !map.measured()[k] {
                errors.push((refined.nodes()[k] as f64 - bottom(n, e)).abs());
            }
        }
        let worst = errors.iter().copied().fold(0.0, f64::max);
        assert!(
            errors.len() == st.added && worst < 0.004,
            "{} nodes, worst {worst} m",
            errors.len()
        );
        assert!((refined.depth_at(0.0, 0.0) - bottom(0.0, 0.0)).abs() < 0.004);
        assert!(refined.supports(0.0, 0.0));
    }

    #[test]
    fn a_blank_bump_is_no_longer_trusted() {
        let mut tex = Texture::new();
        tex.1 = 0.07;
        let (map, relief) = ring_map();
        // The ring of ties encloses the bump: the membrane's flat guess is trusted …
        assert!(map.supports(0.0, 0.0));
        let (refined, st) =
            refine_height_map(&map, &images(&tex), &camera(), &relief, &SweepConfig::default()).unwrap();
        // … until the sweep finds no texture there either (it still measures the blank's rim, where its
        // patch reaches texture).
        assert!(
            !refined.supports(0.0, 0.0) && !refined.supports(0.01, -0.01),
            "{st:?}"
        );
        assert!(refined.supports(0.13, 0.0) && refined.supports(0.0, -0.14));
    }
}
