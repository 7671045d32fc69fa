//! The gradient-domain solves: the coarse global correction and each fine tile with its Dirichlet ring.

use super::*;
use crate::poisson::{CellKind, PoissonSolver};

/// A raster on a grid coarser by `factor` ([`MosaicGrid::coarsened`]), read at fine pixels: the coarse
/// solution's correction (blended − composite), or the chroma.
pub(super) struct CoarseRaster {
    pub(super) factor: usize,
    pub(super) w: usize,
    pub(super) h: usize,
    /// NaN where the coarse grid has no coverage.
    pub(super) data: Vec<f32>,
}

impl CoarseRaster {
    /// The value at fine pixel (x, y): bilinear over the covered coarse neighbours.
    pub(super) fn at(&self, x: usize, y: usize) -> f32 {
        let f = self.factor as f64;
        let o = (f - 1.0) / 2.0;
        let cx = ((x as f64 - o) / f).clamp(0.0, (self.w - 1) as f64);
        let cy = ((y as f64 - o) / f).clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (cx.floor() as usize, cy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = (cx - x0 as f64, cy - y0 as f64);
        let mut acc = 0.0f64;
        let mut wsum = 0.0f64;
        for (xx, yy, wt) in [
            (x0, y0, (1.0 - fx) * (1.0 - fy)),
            (x1, y0, fx * (1.0 - fy)),
            (x0, y1, (1.0 - fx) * fy),
            (x1, y1, fx * fy),
        ] {
            let v = self.data[yy * self.w + xx];
            if v.is_finite() && wt > 0.0 {
                acc += wt * v as f64;
                wsum += wt;
            }
        }
        if wsum > 0.0 {
            return (acc / wsum) as f32;
        }
        // No covered coarse neighbour (coverage thinner than a coarse cell): the nearest covered in a
        // small window, else no correction.
        let r = 2isize;
        let (mut best, mut bd) = (0.0f32, f64::MAX);
        for dy in -r..=r {
            for dx in -r..=r {
                let (xx, yy) = (x0 as isize + dx, y0 as isize + dy);
                if xx < 0 || yy < 0 || xx as usize >= self.w || yy as usize >= self.h {
                    continue;
                }
                let v = self.data[yy as usize * self.w + xx as usize];
                let d = ((xx as f64 - cx).powi(2) + (yy as f64 - cy).powi(2)).sqrt();
                if v.is_finite() && d < bd {
                    (best, bd) = (v, d);
                }
            }
        }
        best
    }
}

pub(super) struct TileOut {
    pub(super) bx: usize,
    pub(super) bw: usize,
    pub(super) region: Region,
    pub(super) sol: Vec<f32>,
    pub(super) cycles: usize,
    pub(super) residual: f64,
}

/// Solves one region; with `coarse`, the region's outer ring (where it is not the grid's border) is held
/// at composite + upsampled coarse correction, and that is also the initial guess.
pub(super) fn solve_region(
    r: &Region,
    views: &[View],
    cache: &Cache,
    cam: &Cam,
    config: &BlendConfig,
    solver: &PoissonSolver,
    coarse: Option<(&CoarseRaster, [usize; 4])>,
) -> Result<(Vec<f32>, crate::poisson::SolveStats), BlendError> {
    let mut s = config.screening;
    let (w, h) = (r.w, r.h);
    let mut kind: Vec<CellKind> = r
        .label
        .iter()
        .map(|&l| {
            if l == NO_LABEL {
                CellKind::Outside
            } else {
                CellKind::Free
            }
        })
        .collect();
    let mut x: Vec<f32> = r
        .value
        .iter()
        .map(|&v| if v.is_finite() { v } else { 0.0 })
        .collect();
    if let Some((corr, [gx0, gx1, gy0, gy1])) = coarse {
        for y in 0..h {
            for xx in 0..w {
                let p = y * w + xx;
                if kind[p] == CellKind::Outside {
                    continue;
                }
                let (gx, gy) = (r.x0 + xx, r.y0 + y);
                x[p] += corr.at(gx, gy);
                let ring = (xx == 0 && gx > gx0)
                    || (xx + 1 == w && gx + 1 < gx1)
                    || (y == 0 && gy > gy0)
                    || (y + 1 == h && gy + 1 < gy1);
                if ring {
                    kind[p] = CellKind::Fixed;
                }
            }
        }
        if config.level_scale_m.is_some() {
            // The coarse solution was levelled: hold the tile's low frequencies to it everywhere, not
            // only on the ring (a harmonic interpolation from the ring would lose the levelling inside).
            let l = config.margin_px.max(2 * corr.factor).max(8) as f32;
            s = s.max(1.0 / (l * l));
        }
    }
    let b = gradient_rhs(r, views, cache, cam, config.seam_gradients, s, &x);
    let stats = solver.solve(w, h, &kind, &b, s, &mut x)?;
    for (v, k) in x.iter_mut().zip(&kind) {
        if *k == CellKind::Outside {
            *v = f32::NAN;
        }
    }
    Ok((x, stats))
}
