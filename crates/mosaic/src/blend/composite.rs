//! The composite (each pixel from the image of highest weight, with its label) and the gradient field
//! the Poisson solve is asked for, over one region of the grid.

use super::*;
use crate::surface::HeightMap;
use rayon::prelude::*;

/// One rectangle of a grid, composited and ready to solve.
pub(super) struct Region {
    pub(super) x0: usize,
    pub(super) y0: usize,
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) label: Vec<u32>,
    pub(super) value: Vec<f32>,
    /// Bottom depth per pixel when an ortho view takes part (NaN: unknown), else empty.
    pub(super) depth: Vec<f32>,
}

impl Region {
    /// The bottom depth at region pixel (x, y) (NaN without one).
    #[inline]
    pub(super) fn depth(&self, x: usize, y: usize) -> f32 {
        self.depth.get(y * self.w + x).copied().unwrap_or(f32::NAN)
    }
}

/// Composites a rectangle: per pixel the highest-weight view and its sample. `relief` is the height map
/// and the grid the views are on, needed when any view is ortho-rectified.
pub(super) fn composite(
    views: &[View],
    cands: &[usize],
    cache: &Cache,
    cam: &Cam,
    rect: [usize; 4],
    relief: Option<(&HeightMap, &MosaicGrid)>,
) -> Region {
    let [x0, x1, y0, y1] = rect;
    let (w, h) = (x1 - x0, y1 - y0);
    let mut label = vec![NO_LABEL; w * h];
    let mut value = vec![f32::NAN; w * h];
    let relief = relief.filter(|_| cands.iter().any(|&k| views[k].ortho.is_some()));
    let depth = relief.map_or_else(Vec::new, |(map, grid)| depth_raster(map, grid, rect));
    label
        .par_chunks_mut(w)
        .zip(value.par_chunks_mut(w))
        .enumerate()
        .for_each(|(ry, (lrow, vrow))| {
            let y = y0 + ry;
            let row_cands: Vec<(usize, &View, &SourceImage)> = cands
                .iter()
                .copied()
                .filter(|&k| views[k].bbox[2] <= y && y < views[k].bbox[3])
                .map(|k| (k, &views[k], &cache[&views[k].index]))
                .collect();
            let drow = depth.get(ry * w..(ry + 1) * w);
            for rx in 0..w {
                let x = x0 + rx;
                let d = drow.map_or(f32::NAN, |r| r[rx]);
                let (mut best, mut best_w, mut best_uv) = (usize::MAX, 0.0, (0.0, 0.0));
                // The best view that the relief hides the pixel from, taken only if no view sees it.
                let (mut hidden, mut hidden_w, mut hidden_uv) = (usize::MAX, 0.0, (0.0, 0.0));
                for &(k, v, src) in &row_cands {
                    if x < v.bbox[0] || x >= v.bbox[1] {
                        continue;
                    }
                    let Some((u, vv, z)) = cam.view_point_z(v, x as f64, y as f64, d) else {
                        continue;
                    };
                    let mut wt = cam.weight(u, vv);
                    // Clipping only lowers the weight: a view that cannot beat either leader is done
                    // with before its occlusion and clipping tests (the same choice, far fewer lookups).
                    if wt <= best_w && wt <= hidden_w {
                        continue;
                    }
                    // A clipped sample says nothing of the scene: any unclipped view wins over it.
                    if src.clipped_at(v.level, u, vv) {
                        wt *= 1e-12;
                    }
                    let seen =
                        z.is_none_or(|(uu, vu, zz)| src.zbuf.as_ref().is_none_or(|b| !b.hides(uu, vu, zz)));
                    if !seen {
                        if wt > hidden_w {
                            (hidden, hidden_w, hidden_uv) = (k, wt, (u, vv));
                        }
                    } else if wt > best_w {
                        (best, best_w, best_uv) = (k, wt, (u, vv));
                    }
                }
                if best == usize::MAX {
                    (best, best_uv) = (hidden, hidden_uv);
                }
                if best != usize::MAX {
                    let v = &views[best];
                    lrow[rx] = best as u32;
                    vrow[rx] = cache[&v.index].sample(v.level, best_uv.0, best_uv.1);
                }
            }
        });
    Region {
        x0,
        y0,
        w,
        h,
        label,
        value,
        depth,
    }
}

/// The bottom depth at every pixel of rectangle `rect` of `grid`, NaN where the map does not draw
/// ([`HeightMap::draws`]: no ortho-rectified view draws where the depth is NaN).
pub(super) fn depth_raster(map: &HeightMap, grid: &MosaicGrid, rect: [usize; 4]) -> Vec<f32> {
    let [x0, x1, y0, y1] = rect;
    let w = x1 - x0;
    let mut depth = vec![f32::NAN; w * (y1 - y0)];
    depth.par_chunks_mut(w).enumerate().for_each(|(ry, drow)| {
        for (rx, d) in drow.iter_mut().enumerate() {
            let (n, e) = grid.world((x0 + rx) as f64, (y0 + ry) as f64);
            if map.draws(n, e) {
                *d = map.depth_at(n, e) as f32;
            }
        }
    });
    depth
}

/// Sample of view `k` at grid pixel (x, y), whose bottom depth is `depth`, if it covers it.
#[inline]
pub(super) fn sample_view(
    views: &[View],
    cache: &Cache,
    cam: &Cam,
    k: usize,
    x: usize,
    y: usize,
    depth: f32,
) -> Option<f32> {
    let v = &views[k];
    let src = &cache[&v.index];
    cam.view_point(v, src.zbuf.as_ref(), x as f64, y as f64, depth)
        .filter(|p| p.2)
        .map(|(u, vv, _)| src.sample(v.level, u, vv))
}

/// The right-hand side `Σ_q g_{p→q} + s·composite_p` of a region.
pub(super) fn gradient_rhs(
    r: &Region,
    views: &[View],
    cache: &Cache,
    cam: &Cam,
    mode: SeamGradients,
    s: f32,
    anchor: &[f32],
) -> Vec<f32> {
    let (w, h) = (r.w, r.h);
    let mut b = vec![0.0f32; w * h];
    let edge = |p: usize, q: usize, px: usize, py: usize, qx: usize, qy: usize| -> f32 {
        let (la, lb) = (r.label[p], r.label[q]);
        if la == lb {
            return r.value[p] - r.value[q];
        }
        if mode == SeamGradients::Zero {
            return 0.0;
        }
        let (gx, gy, hx, hy) = (r.x0 + px, r.y0 + py, r.x0 + qx, r.y0 + qy);
        let a_q = sample_view(views, cache, cam, la as usize, hx, hy, r.depth(qx, qy));
        let b_p = sample_view(views, cache, cam, lb as usize, gx, gy, r.depth(px, py));
        let mut acc = 0.0;
        let mut n = 0;
        if let Some(aq) = a_q {
            acc += r.value[p] - aq;
            n += 1;
        }
        if let Some(bp) = b_p {
            acc += bp - r.value[q];
            n += 1;
        }
        if n > 0 {
            acc / n as f32
        } else if views[la as usize].ortho.is_some() || views[lb as usize].ortho.is_some() {
            // Across an occlusion's edge neither camera sees the other's side: the step between them is
            // the scene's own (a rock's rim against the floor behind it), kept as it is.
            r.value[p] - r.value[q]
        } else {
            0.0
        }
    };
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if r.label[p] == NO_LABEL {
                continue;
            }
            b[p] += s * anchor[p];
            if x + 1 < w && r.label[p + 1] != NO_LABEL {
                let g = edge(p, p + 1, x, y, x + 1, y);
                b[p] += g;
                b[p + 1] -= g;
            }
            if y + 1 < h && r.label[p + w] != NO_LABEL {
                let g = edge(p, p + w, x, y, x, y + 1);
                b[p] += g;
                b[p + w] -= g;
            }
        }
    }
    b
}
