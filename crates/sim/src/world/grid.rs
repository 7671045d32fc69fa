//! The bottom as a regular grid of depths, bilinear between nodes, with a three-level min/max hierarchy
//! for ray casting.
//!
//! Rays are cast exactly against the bilinear patches: along a ray the patch height is a quadratic in the
//! ray parameter, so the first crossing inside a cell is found in closed form and no step size can skip a
//! thin ledge at a grazing angle. The walk visits super-blocks (64×64 cells), then blocks (8×8 cells),
//! then cells (2D DDA at each level), and descends only where the ray gets deeper than the shallowest
//! point below it, so a ray through the empty water column, or a shadow ray climbing away from the bottom,
//! costs a handful of coarse steps.

use nalgebra::Vector3;

/// Largest box of cells a bundle's bounds are refined over node by node; a wider one keeps its block
/// bounds (reading the nodes would cost more than the few cells more its rays then walk).
const NODE_BOX_CELLS: usize = 100;

/// Cells per block side of the middle level.
pub const BLOCK: usize = 8;
/// Blocks per super-block side of the top level.
pub const SUPER: usize = 8;

/// Where a ray meets the bottom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Ray parameter (distance when the direction is a unit vector), m.
    pub t: f64,
    /// The point in {W}, NED metres.
    pub point: Vector3<f64>,
}

/// Depths (NED z, positive down) on a regular north/east grid.
#[derive(Debug, Clone)]
pub struct HeightGrid {
    /// North of node (0, 0), m.
    pub x0: f64,
    /// East of node (0, 0), m.
    pub y0: f64,
    /// Node spacing, m.
    pub cell: f64,
    /// Nodes along north.
    pub ni: usize,
    /// Nodes along east.
    pub nj: usize,
    /// Depth of node (i, j) at `i * nj + j`, m.
    pub depth: Vec<f32>,
    /// Rock cover of node (i, j) in 0..=255 (empty when the bottom carries no material map).
    pub rock: Vec<u8>,
    bni: usize,
    bnj: usize,
    block_min: Vec<f32>,
    block_max: Vec<f32>,
    sni: usize,
    snj: usize,
    super_min: Vec<f32>,
    super_max: Vec<f32>,
    /// Per node: the depth gradient (∂z/∂x, ∂z/∂y), central differences, one-sided on the border.
    grad: Vec<[f32; 2]>,
    min_depth: f64,
    max_depth: f64,
    /// 1 / cell.
    inv_cell: f64,
}

impl HeightGrid {
    /// A grid from its nodes; builds the hierarchy. `depth.len()` must be `ni * nj`, with ni, nj ≥ 2.
    pub fn new(x0: f64, y0: f64, cell: f64, ni: usize, nj: usize, depth: Vec<f32>, rock: Vec<u8>) -> Self {
        assert!(
            ni >= 2 && nj >= 2 && depth.len() == ni * nj && (rock.is_empty() || rock.len() == depth.len())
        );
        let mut g = Self {
            x0,
            y0,
            cell,
            ni,
            nj,
            depth,
            rock,
            bni: 0,
            bnj: 0,
            block_min: Vec::new(),
            block_max: Vec::new(),
            sni: 0,
            snj: 0,
            super_min: Vec::new(),
            super_max: Vec::new(),
            grad: Vec::new(),
            min_depth: 0.0,
            max_depth: 0.0,
            inv_cell: 1.0 / cell,
        };
        g.rebuild_hierarchy();
        g
    }

    /// Recomputes the block bounds after the nodes changed.
    pub fn rebuild_hierarchy(&mut self) {
        let (ci, cj) = (self.ni - 1, self.nj - 1);
        self.bni = ci.div_ceil(BLOCK);
        self.bnj = cj.div_ceil(BLOCK);
        self.block_min = vec![f32::INFINITY; self.bni * self.bnj];
        self.block_max = vec![f32::NEG_INFINITY; self.bni * self.bnj];
        for bi in 0..self.bni {
            let i1 = ((bi + 1) * BLOCK).min(ci);
            for bj in 0..self.bnj {
                let j1 = ((bj + 1) * BLOCK).min(cj);
                let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                for i in bi * BLOCK..=i1 {
                    for &d in &self.depth[i * self.nj + bj * BLOCK..=i * self.nj + j1] {
                        lo = lo.min(d);
                        hi = hi.max(d);
                    }
                }
                self.block_min[bi * self.bnj + bj] = lo;
                self.block_max[bi * self.bnj + bj] = hi;
            }
        }
        self.sni = self.bni.div_ceil(SUPER);
        self.snj = self.bnj.div_ceil(SUPER);
        self.super_min = vec![f32::INFINITY; self.sni * self.snj];
        self.super_max = vec![f32::NEG_INFINITY; self.sni * self.snj];
        for bi in 0..self.bni {
            for bj in 0..self.bnj {
                let k = (bi / SUPER) * self.snj + bj / SUPER;
                self.super_min[k] = self.super_min[k].min(self.block_min[bi * self.bnj + bj]);
                self.super_max[k] = self.super_max[k].max(self.block_max[bi * self.bnj + bj]);
            }
        }
        self.grad = (0..self.ni * self.nj)
            .map(|k| {
                let (gx, gy) = self.node_gradient(k / self.nj, k % self.nj);
                [gx as f32, gy as f32]
            })
            .collect();
        let lo = self.block_min.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = self.block_max.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        self.min_depth = lo as f64;
        self.max_depth = hi as f64;
    }

    /// (shallowest, deepest) depth of the grid, m.
    pub fn depth_range(&self) -> (f64, f64) {
        (self.min_depth, self.max_depth)
    }

    /// North extent (max) of the grid, m.
    pub fn x1(&self) -> f64 {
        self.x0 + (self.ni - 1) as f64 * self.cell
    }

    /// East extent (max) of the grid, m.
    pub fn y1(&self) -> f64 {
        self.y0 + (self.nj - 1) as f64 * self.cell
    }

    #[inline]
    fn node(&self, i: usize, j: usize) -> f32 {
        self.depth[i * self.nj + j]
    }

    /// Cell index and fraction of a coordinate, clamped to the grid.
    #[inline]
    fn locate(&self, x: f64, y: f64) -> (usize, usize, f64, f64) {
        // Through i32, whose conversions are single instructions (f64 ↔ usize take a dozen on x86-64);
        // `max`/`min` drop a NaN to the grid's first cell.
        let gi = ((x - self.x0) * self.inv_cell).max(0.0).min((self.ni - 1) as f64);
        let gj = ((y - self.y0) * self.inv_cell).max(0.0).min((self.nj - 1) as f64);
        let i = (gi as i32).min(self.ni as i32 - 2);
        let j = (gj as i32).min(self.nj as i32 - 2);
        (i as usize, j as usize, gi - i as f64, gj - j as f64)
    }

    /// Bilinear depth at (x, y), m; outside the grid the edge value.
    #[inline]
    pub fn depth_at(&self, x: f64, y: f64) -> f64 {
        let (i, j, s, r) = self.locate(x, y);
        let h00 = self.node(i, j) as f64;
        let h10 = self.node(i + 1, j) as f64;
        let h01 = self.node(i, j + 1) as f64;
        let h11 = self.node(i + 1, j + 1) as f64;
        let a = h00 + s * (h10 - h00);
        let b = h01 + s * (h11 - h01);
        a + r * (b - a)
    }

    /// Index of the south-west node of the cell holding (x, y) and the offsets (north, east) inside it
    /// in [0, 1]: the bilinear weights for any per-node layer of the same shape.
    #[inline]
    pub fn cell_of(&self, x: f64, y: f64) -> (usize, f32, f32) {
        let (i, j, s, r) = self.locate(x, y);
        (i * self.nj + j, s as f32, r as f32)
    }

    /// Bilinear rock cover at (x, y) in [0, 1] (0 without a material map).
    #[inline]
    pub fn rock_at(&self, x: f64, y: f64) -> f32 {
        if self.rock.is_empty() {
            return 0.0;
        }
        let (i, j, s, r) = self.locate(x, y);
        let (s, r) = (s as f32, r as f32);
        let n = |i: usize, j: usize| self.rock[i * self.nj + j] as f32;
        let a = n(i, j) + s * (n(i + 1, j) - n(i, j));
        let b = n(i, j + 1) + s * (n(i + 1, j + 1) - n(i, j + 1));
        (a + r * (b - a)) * (1.0 / 255.0)
    }

    /// Central-difference gradient (∂z/∂x, ∂z/∂y) at node (i, j), one-sided on the border.
    #[inline]
    fn node_gradient(&self, i: usize, j: usize) -> (f64, f64) {
        let (im, ip) = (i.saturating_sub(1), (i + 1).min(self.ni - 1));
        let (jm, jp) = (j.saturating_sub(1), (j + 1).min(self.nj - 1));
        let gx = (self.node(ip, j) - self.node(im, j)) as f64 / ((ip - im) as f64 * self.cell);
        let gy = (self.node(i, jp) - self.node(i, jm)) as f64 / ((jp - jm) as f64 * self.cell);
        (gx, gy)
    }

    /// Unit normal of the bottom at (x, y), pointing into the water (up, −z in NED). Gradients are taken at
    /// the nodes (kept from [`Self::rebuild_hierarchy`]) and interpolated, so shading is smooth across
    /// cells (no faceting at the grid spacing).
    #[inline]
    pub fn normal_at(&self, x: f64, y: f64) -> Vector3<f64> {
        let (k, s, r) = self.cell_of(x, y);
        let g = &self.grad;
        let (a, b, c, d) = (g[k], g[k + self.nj], g[k + 1], g[k + self.nj + 1]);
        let lerp2 = |n: usize| {
            let lo = a[n] + s * (b[n] - a[n]);
            let hi = c[n] + s * (d[n] - c[n]);
            (lo + r * (hi - lo)) as f64
        };
        // One reciprocal square root and three products, not a norm and three divisions.
        let (gx, gy) = (lerp2(0), lerp2(1));
        let inv = 1.0 / (gx * gx + gy * gy + 1.0).sqrt();
        Vector3::new(gx * inv, gy * inv, -inv)
    }

    /// The first point where the ray `origin + t·dir`, t in [0, t_max], meets the bottom (the bilinear
    /// surface over the grid). Rays leaving the grid's footprint miss.
    pub fn intersect(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, t_max: f64) -> Option<RayHit> {
        self.intersect_after(origin, dir, 0.0, t_max)
    }

    /// [`Self::intersect`] for a ray known to meet nothing before `t_lo` (from [`Self::bundle_bounds`]):
    /// the walk starts there over the cells themselves, and takes the hierarchy only if the ray goes on
    /// for more than a few cells (a pixel beside a ledge whose bundle bound is set by the ledge's top).
    /// The same first crossing as [`Self::intersect`].
    pub fn intersect_after(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t_lo: f64,
        t_max: f64,
    ) -> Option<RayHit> {
        // Work in grid units: gx = (x − x0)/cell, gy = (y − y0)/cell, z in metres.
        let inv_cell = 1.0 / self.cell;
        let ox = (origin.x - self.x0) * inv_cell;
        let oy = (origin.y - self.y0) * inv_cell;
        let (dx, dy, dz) = (dir.x * inv_cell, dir.y * inv_cell, dir.z);
        let (oz, ci, cj) = (origin.z, (self.ni - 1) as f64, (self.nj - 1) as f64);

        // Clip to the slab between the shallowest and deepest point, and to the grid's footprint (by the
        // direction's reciprocals, which the walks below use too: three divisions a ray, not eight).
        let ray = Ray::new(ox, oy, oz, dx, dy, dz);
        let (mut t0, mut t1) = (t_lo.max(0.0), t_max);
        if dz.abs() < 1e-12 {
            if oz < self.min_depth || oz > self.max_depth {
                return None;
            }
        } else {
            // Padded by a micrometre so a flat bottom (min = max) still leaves an interval to search.
            let idz = 1.0 / dz;
            let ta = (self.min_depth - 1e-6 - oz) * idz;
            let tb = (self.max_depth + 1e-6 - oz) * idz;
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        for (o, d, id, hi) in [(ox, dx, ray.idx, ci), (oy, dy, ray.idy, cj)] {
            if d.abs() < 1e-15 {
                if o < 0.0 || o > hi {
                    return None;
                }
            } else {
                let ta = (0.0 - o) * id;
                let tb = (hi - o) * id;
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if t0 > t1 {
            return None;
        }

        if t_lo > 0.0 {
            // Cell by cell from the bound; past CELL_WALK cells the hierarchy takes over where this left.
            const CELL_WALK: usize = 12;
            let mut steps = 0;
            let mut resume = t0;
            let (ci, cj) = (self.ni - 1, self.nj - 1);
            let hit = dda(&ray, t0, t1, 1.0, ci, cj, |i, j, ca, cb| {
                steps += 1;
                if steps > CELL_WALK {
                    resume = ca;
                    return Some(f64::NAN);
                }
                self.cell_hit(&ray, i, j, ca, cb)
            });
            match hit {
                Some(t) if t.is_nan() => t0 = resume,
                hit => {
                    return hit.map(|t| RayHit {
                        t,
                        point: origin + dir * t,
                    });
                }
            }
        }
        let bsize = BLOCK as f64;
        let idz = 1.0 / dz;
        let zmax = |ta: f64, tb: f64| (oz + dz * ta).max(oz + dz * tb);
        let hit = dda(
            &ray,
            t0,
            t1,
            (BLOCK * SUPER) as f64,
            self.sni,
            self.snj,
            |si, sj, sa, sb| {
                let top = self.super_min[si * self.snj + sj] as f64;
                if zmax(sa, sb) < top {
                    return None;
                }
                // Nothing is met before the ray gets as deep as the shallowest point below it.
                let sa = if dz > 0.0 { sa.max((top - oz) * idz) } else { sa };
                let (b0i, b0j) = (si * SUPER, sj * SUPER);
                let sub = Ray {
                    ox: ray.ox - (b0i * BLOCK) as f64,
                    oy: ray.oy - (b0j * BLOCK) as f64,
                    ..ray
                };
                let (nbi, nbj) = (SUPER.min(self.bni - b0i), SUPER.min(self.bnj - b0j));
                dda(&sub, sa, sb, bsize, nbi, nbj, |lbi, lbj, ta, tb| {
                    let (bi, bj) = (b0i + lbi, b0j + lbj);
                    let top = self.block_min[bi * self.bnj + bj] as f64;
                    if zmax(ta, tb) < top {
                        // The ray stays above the block's highest point.
                        return None;
                    }
                    let ta = if dz > 0.0 { ta.max((top - oz) * idz) } else { ta };
                    let (i0, j0) = (bi * BLOCK, bj * BLOCK);
                    let ni = BLOCK.min(self.ni - 1 - i0);
                    let nj = BLOCK.min(self.nj - 1 - j0);
                    let cells = Ray {
                        ox: ray.ox - i0 as f64,
                        oy: ray.oy - j0 as f64,
                        ..ray
                    };
                    dda(&cells, ta, tb, 1.0, ni, nj, |li, lj, ca, cb| {
                        self.cell_hit(&ray, i0 + li, j0 + lj, ca, cb)
                    })
                })
            },
        );
        hit.map(|t| RayHit {
            t,
            point: origin + dir * t,
        })
    }

    /// Depth bounds (shallowest, deepest) of the first hit of every ray of a bundle from one origin
    /// (x, y, z in {W}) going down with horizontal slopes (dx/dz, dy/dz) inside `slope_x` × `slope_y`: no
    /// ray of the bundle meets the bottom shallower than the first bound, or first meets it deeper than the
    /// second. `None` where the bundle points up or its footprint leaves the grid (cast those rays whole).
    ///
    /// The footprint of the bundle between two depths is a box; the bottom under the box has a shallowest
    /// and a deepest point, which narrow the depths, which shrink the box. Iterated on the super-blocks'
    /// bounds, the blocks', then the nodes (a bilinear patch lies between its corners), it converges in a few rounds to
    /// the relief the bundle can actually reach, so each pixel's ray starts within centimetres of its hit.
    pub fn bundle_bounds(
        &self,
        origin: &Vector3<f64>,
        slope_x: [f64; 2],
        slope_y: [f64; 2],
    ) -> Option<(f64, f64)> {
        let inv = self.inv_cell;
        let (ox, oy, oz) = ((origin.x - self.x0) * inv, (origin.y - self.y0) * inv, origin.z);
        let (mut zt, mut zb) = (self.min_depth.max(oz), self.max_depth);
        if zb <= zt || !(slope_x[0] <= slope_x[1] && slope_y[0] <= slope_y[1]) {
            return None;
        }
        let (ci, cj) = ((self.ni - 1) as f64, (self.nj - 1) as f64);
        // The box of the bundle between depths zt and zb, in cells, or None when it leaves the grid.
        let footprint = |zt: f64, zb: f64| {
            let (za, zd) = ((zt - oz) * inv, (zb - oz) * inv);
            let lo = |o: f64, m: f64| o + (m * za).min(m * zd);
            let hi = |o: f64, m: f64| o + (m * za).max(m * zd);
            let b = [
                lo(ox, slope_x[0]),
                hi(ox, slope_x[1]),
                lo(oy, slope_y[0]),
                hi(oy, slope_y[1]),
            ];
            (b[0] >= 0.0 && b[1] < ci && b[2] >= 0.0 && b[3] < cj).then_some(b)
        };
        // The bounds of the cells' level-sized groups over the box: (min, max, groups per row) per level.
        let levels: [(usize, &[f32], &[f32], usize); 3] = [
            (BLOCK * SUPER, &self.super_min, &self.super_max, self.snj),
            (BLOCK, &self.block_min, &self.block_max, self.bnj),
            (1, &[], &[], 0),
        ];
        for (level, mins, maxs, stride) in levels {
            for _ in 0..6 {
                let b = footprint(zt, zb)?;
                let (i0, i1) = (b[0] as usize / level, b[1] as usize / level);
                let (j0, j1) = (b[2] as usize / level, b[3] as usize / level);
                if level == 1 && (i1 - i0 + 1) * (j1 - j0 + 1) > NODE_BOX_CELLS {
                    break;
                }
                let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                if level > 1 {
                    for bi in i0..=i1 {
                        let row = bi * stride;
                        lo = mins[row + j0..=row + j1].iter().fold(lo, |a, &v| a.min(v));
                        hi = maxs[row + j0..=row + j1].iter().fold(hi, |a, &v| a.max(v));
                    }
                } else {
                    // Cells i0..=i1 have nodes i0..=i1 + 1.
                    for i in i0..=i1 + 1 {
                        for &d in &self.depth[i * self.nj + j0..=i * self.nj + j1 + 1] {
                            lo = lo.min(d);
                            hi = hi.max(d);
                        }
                    }
                }
                let (nt, nb) = (zt.max(lo as f64), zb.min(hi as f64));
                // Settled within a millimetre: a ray walks that much further for free, another round is dearer.
                let settled = nt - zt < 1e-3 && zb - nb < 1e-3;
                (zt, zb) = (nt, nb.max(nt));
                if settled {
                    break;
                }
            }
        }
        Some((zt, zb))
    }

    /// Exact first crossing of the ray with the bilinear patch of cell (i, j) over [ta, tb].
    #[inline(always)]
    fn cell_hit(&self, ray: &Ray, i: usize, j: usize, ta: f64, tb: f64) -> Option<f64> {
        let h00 = self.node(i, j) as f64;
        let h10 = self.node(i + 1, j) as f64;
        let h01 = self.node(i, j + 1) as f64;
        let h11 = self.node(i + 1, j + 1) as f64;
        let (za, zb) = (ray.oz + ray.dz * ta, ray.oz + ray.dz * tb);
        let lo = h00.min(h10).min(h01).min(h11);
        if za.max(zb) < lo {
            return None;
        }
        // Patch h(s, r) = a + b s + c r + d s r with s, r the offsets inside the cell.
        let (a, b, c, d) = (h00, h10 - h00, h01 - h00, h00 - h10 - h01 + h11);
        let s0 = ray.ox - i as f64;
        let r0 = ray.oy - j as f64;
        // f(t) = z(t) − h(t) = f0 + f1 t + f2 t²; the ray is under the bottom where f ≥ 0.
        let f0 = ray.oz - (a + b * s0 + c * r0 + d * s0 * r0);
        let f1 = ray.dz - (b * ray.dx + c * ray.dy + d * (s0 * ray.dy + r0 * ray.dx));
        let f2 = -d * ray.dx * ray.dy;
        let f = |t: f64| f0 + t * (f1 + t * f2);
        let fa = f(ta);
        if fa >= 0.0 {
            return Some(ta);
        }
        // Where f peaks inside the interval (if it does), a crossing may lie before it even when f(tb) < 0.
        let mut end = tb;
        if f(tb) < 0.0 {
            if f2 >= 0.0 {
                return None;
            }
            let tp = -f1 / (2.0 * f2);
            if !(tp > ta && tp < tb) || f(tp) < 0.0 {
                return None;
            }
            end = tp;
        }
        Some(root_in(f, ta, end, f0, f1, f2))
    }
}

/// A ray in grid units (x, y in cells, z in metres), with the reciprocals of its horizontal direction
/// (the DDA's steps, multiplied instead of divided on every level).
#[derive(Clone, Copy)]
struct Ray {
    ox: f64,
    oy: f64,
    oz: f64,
    dx: f64,
    dy: f64,
    dz: f64,
    idx: f64,
    idy: f64,
}

impl Ray {
    fn new(ox: f64, oy: f64, oz: f64, dx: f64, dy: f64, dz: f64) -> Self {
        let inv = |d: f64| if d != 0.0 { 1.0 / d } else { 0.0 };
        Self {
            ox,
            oy,
            oz,
            dx,
            dy,
            dz,
            idx: inv(dx),
            idy: inv(dy),
        }
    }
}

/// The crossing of f from negative at `ta` to non-negative at `tb`: the quadratic's root in the interval,
/// polished by a few bisection steps if rounding put it outside.
#[inline]
fn root_in(f: impl Fn(f64) -> f64, ta: f64, tb: f64, f0: f64, f1: f64, f2: f64) -> f64 {
    let candidate = if f2.abs() < 1e-12 * (f1.abs() + 1e-30) {
        -f0 / f1
    } else {
        let disc = (f1 * f1 - 4.0 * f2 * f0).max(0.0).sqrt();
        // Numerically stable pair of roots.
        let q = -0.5 * (f1 + f1.signum() * disc);
        let (r1, r2) = (q / f2, if q != 0.0 { f0 / q } else { f64::NAN });
        let inside = |r: f64| r.is_finite() && r >= ta - 1e-9 && r <= tb + 1e-9;
        match (inside(r1), inside(r2)) {
            (true, true) => r1.min(r2),
            (true, false) => r1,
            (false, true) => r2,
            _ => f64::NAN,
        }
    };
    if candidate.is_finite() && candidate >= ta - 1e-9 && candidate <= tb + 1e-9 {
        return candidate.clamp(ta, tb);
    }
    let (mut lo, mut hi) = (ta, tb);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid) >= 0.0 { hi = mid } else { lo = mid }
    }
    hi
}

/// 2D DDA (Amanatides & Woo) over square cells of side `size` in the ray's units, from t0 to t1, over
/// cells [0, ni) × [0, nj); calls `visit(i, j, t_enter, t_exit)` in order until it returns a hit.
#[inline]
fn dda<F>(ray: &Ray, t0: f64, t1: f64, size: f64, ni: usize, nj: usize, mut visit: F) -> Option<f64>
where
    F: FnMut(usize, usize, f64, f64) -> Option<f64>,
{
    // `size` is a power of two at every level, so its reciprocal is exact.
    let inv_size = 1.0 / size;
    let px = (ray.ox + ray.dx * t0) * inv_size;
    let py = (ray.oy + ray.dy * t0) * inv_size;
    // Truncation equals `floor` once clamped at 0, and is not a libm call.
    let mut i = (px as i64).clamp(0, ni as i64 - 1);
    let mut j = (py as i64).clamp(0, nj as i64 - 1);
    let axis = |d: f64, id: f64, cell: i64, o: f64| -> (i64, f64, f64) {
        if d > 0.0 {
            let next = ((cell + 1) as f64 * size - o) * id;
            (1, next, size * id)
        } else if d < 0.0 {
            let next = (cell as f64 * size - o) * id;
            (-1, next, -size * id)
        } else {
            (0, f64::INFINITY, f64::INFINITY)
        }
    };
    let (si, mut ti, dti) = axis(ray.dx, ray.idx, i, ray.ox);
    let (sj, mut tj, dtj) = axis(ray.dy, ray.idy, j, ray.oy);
    let mut t = t0;
    loop {
        let t_exit = ti.min(tj).min(t1);
        if let Some(hit) = visit(i as usize, j as usize, t, t_exit) {
            return Some(hit);
        }
        if t_exit >= t1 {
            return None;
        }
        t = t_exit;
        if ti < tj {
            i += si;
            ti += dti;
        } else {
            j += sj;
            tj += dtj;
        }
        if i < 0 || j < 0 || i >= ni as i64 || j >= nj as i64 {
            return None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tilted(n: usize) -> HeightGrid {
        // z = 10 + 0.3 x − 0.2 y on a 1 cm grid.
        let cell = 0.01;
        let mut d = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                d.push((10.0 + 0.3 * i as f64 * cell - 0.2 * j as f64 * cell) as f32);
            }
        }
        HeightGrid::new(0.0, 0.0, cell, n, n, d, Vec::new())
    }

    #[test]
    fn rays_hit_a_plane_where_algebra_says() {
        let g = tilted(101);
        for (o, dir) in [
            (Vector3::new(0.3, 0.4, 9.0), Vector3::new(0.0, 0.0, 1.0)),
            (Vector3::new(0.3, 0.4, 9.0), Vector3::new(0.2, -0.1, 1.0)),
            // Grazing: 8.5° below the horizontal, against the slope.
            (Vector3::new(0.7, 0.2, 9.97), Vector3::new(-0.5, 0.3, 0.087)),
        ] {
            let d = dir.normalize();
            // Plane: z − 0.3 x + 0.2 y = 10.
            let t = (10.0 - (o.z - 0.3 * o.x + 0.2 * o.y)) / (d.z - 0.3 * d.x + 0.2 * d.y);
            let hit = g.intersect(&o, &d, 100.0).expect("hit");
            assert!(t > 0.0 && (hit.t - t).abs() < 1e-5, "{} vs {}", hit.t, t);
        }
    }

    #[test]
    fn a_grazing_ray_does_not_pass_through_a_one_cell_spike() {
        let n = 200;
        let mut d = vec![5.0f32; n * n];
        d[100 * n + 150] = 4.0; // a needle 1 m tall at x = 1.00, y = 1.50
        let g = HeightGrid::new(0.0, 0.0, 0.01, n, n, d, Vec::new());
        // Nearly horizontal ray at 4.9 m depth, along +y through x = 1.0.
        let o = Vector3::new(1.0, 0.0, 4.9);
        let dir = Vector3::new(0.0, 1.0, 0.001).normalize();
        let hit = g.intersect(&o, &dir, 10.0).expect("hit the needle");
        assert!((hit.point.y - 1.49).abs() < 0.011, "{:?}", hit.point);
        // And a ray pointing up from under the water column never hits.
        assert!(
            g.intersect(&Vector3::new(1.0, 1.0, 3.0), &Vector3::new(0.0, 0.0, -1.0), 10.0)
                .is_none()
        );
    }

    /// The first hit by brute force: every cell's exact patch over the ray's stay in that cell.
    fn brute_force(g: &HeightGrid, o: &Vector3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<f64> {
        let inv = 1.0 / g.cell;
        let ray = Ray::new(
            (o.x - g.x0) * inv,
            (o.y - g.y0) * inv,
            o.z,
            d.x * inv,
            d.y * inv,
            d.z,
        );
        let mut best: Option<f64> = None;
        for i in 0..g.ni - 1 {
            for j in 0..g.nj - 1 {
                let (mut ta, mut tb) = (0.0f64, t_max);
                for (o, d, lo) in [(ray.ox, ray.dx, i as f64), (ray.oy, ray.dy, j as f64)] {
                    if d == 0.0 {
                        if o < lo || o > lo + 1.0 {
                            tb = -1.0;
                        }
                    } else {
                        let (a, b) = ((lo - o) / d, (lo + 1.0 - o) / d);
                        ta = ta.max(a.min(b));
                        tb = tb.min(a.max(b));
                    }
                }
                if ta <= tb
                    && let Some(t) = g.cell_hit(&ray, i, j, ta, tb)
                {
                    best = Some(best.map_or(t, |b: f64| b.min(t)));
                }
            }
        }
        best
    }

    #[test]
    fn a_bundle_started_at_its_depth_bound_finds_the_brute_force_hit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // 1 cm nodes over 1.6 × 1.2 m, gentle roughness with boulder-like spikes and a ledge, so bundles
        // straddle steps where the bound is set by a top the ray itself misses.
        let (ni, nj) = (161, 121);
        let depth: Vec<f32> = (0..ni * nj)
            .map(|k| {
                let (i, j) = (k / nj, k % nj);
                let spike = if rng.random::<f64>() < 0.01 { -0.25 } else { 0.0 };
                let ledge = if i > 90 { 0.3 } else { 0.0 };
                (10.0 + 0.01 * rng.random::<f64>() + spike + ledge + 0.002 * j as f64) as f32
            })
            .collect();
        let g = HeightGrid::new(0.0, 0.0, 0.01, ni, nj, depth, Vec::new());
        let (mut bounded, mut checked) = (0, 0);
        for b in 0..300 {
            let o = Vector3::new(
                0.3 + rng.random::<f64>() * 1.0,
                0.3 + rng.random::<f64>() * 0.6,
                9.3 + rng.random::<f64>() * 0.3,
            );
            // A bundle like an 8 × 8 pixel tile somewhere in a 70° field of view.
            let (cx, cy) = (rng.random::<f64>() * 1.4 - 0.7, rng.random::<f64>() * 1.0 - 0.5);
            let rays: Vec<Vector3<f64>> = (0..16)
                .map(|_| {
                    Vector3::new(
                        cx + 0.011 * rng.random::<f64>(),
                        cy + 0.011 * rng.random::<f64>(),
                        1.0,
                    )
                    .normalize()
                })
                .collect();
            let slope = |f: fn(&Vector3<f64>) -> f64| {
                rays.iter()
                    .map(f)
                    .fold([f64::INFINITY, f64::NEG_INFINITY], |a, v| {
                        [a[0].min(v), a[1].max(v)]
                    })
            };
            let (sx, sy) = (slope(|d| d.x / d.z), slope(|d| d.y / d.z));
            let Some((top, bottom)) = g.bundle_bounds(&o, sx, sy) else {
                continue;
            };
            bounded += 1;
            for d in &rays {
                let brute = brute_force(&g, &o, d, 3.0).expect("every ray meets this bottom");
                let depth_hit = o.z + d.z * brute;
                assert!(
                    depth_hit >= top - 1e-9 && depth_hit <= bottom + 1e-9,
                    "bundle {b}: hit at {depth_hit} outside [{top}, {bottom}]"
                );
                let t_lo = ((top - 1e-6 - o.z) / d.z).max(0.0);
                let fast = g.intersect_after(&o, d, t_lo, 3.0).expect("hit").t;
                assert!(
                    (fast - brute).abs() < 1e-7,
                    "bundle {b}: started {fast} brute {brute}"
                );
                checked += 1;
            }
        }
        assert!(
            bounded > 150 && checked > 2400,
            "{bounded} bundles, {checked} rays"
        );
    }

    #[test]
    fn the_hierarchical_walk_finds_the_same_first_hit_as_brute_force() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // 37 × 29 nodes (odd sizes exercise the partial nodes of every level), rough with spikes.
        let (ni, nj) = (37, 29);
        let depth: Vec<f32> = (0..ni * nj)
            .map(|_| {
                let spike = if rng.random::<f64>() < 0.05 { -0.3 } else { 0.0 };
                (5.0 + 0.05 * rng.random::<f64>() + spike) as f32
            })
            .collect();
        let g = HeightGrid::new(1.0, -2.0, 0.02, ni, nj, depth, Vec::new());
        let (mut hits, mut misses) = (0, 0);
        for k in 0..3000 {
            let o = Vector3::new(
                1.0 + rng.random::<f64>() * 0.72,
                -2.0 + rng.random::<f64>() * 0.56,
                4.3 + rng.random::<f64>() * 0.68,
            );
            // Steep, grazing, horizontal and upward rays; a few exactly along the axes.
            let mut d = Vector3::new(
                rng.random::<f64>() - 0.5,
                rng.random::<f64>() - 0.5,
                rng.random::<f64>() * 1.4 - 0.4,
            );
            match k % 10 {
                0 => d.x = 0.0,
                1 => d.y = 0.0,
                2 => d = Vector3::new(0.0, 0.0, 1.0),
                _ => {}
            }
            let d = d.normalize();
            let walk = g.intersect(&o, &d, 3.0).map(|h| h.t);
            let brute = brute_force(&g, &o, &d, 3.0);
            match (walk, brute) {
                (Some(a), Some(b)) => {
                    assert!((a - b).abs() < 1e-7, "ray {k}: walk {a} brute {b}");
                    hits += 1;
                }
                (None, None) => misses += 1,
                _ => panic!("ray {k} from {o:?} along {d:?}: walk {walk:?} brute {brute:?}"),
            }
        }
        assert!(hits > 1000 && misses > 300, "{hits} hits {misses} misses");
    }

    #[test]
    fn normals_point_up_and_follow_the_slope() {
        let g = tilted(51);
        let n = g.normal_at(0.2, 0.2);
        let expect = Vector3::new(0.3, -0.2, -1.0).normalize();
        // f32 depths near 10 m carry ~1 µm of rounding, i.e. 1e-4 of slope over a 1 cm cell.
        assert!((n - expect).norm() < 1e-3, "{n:?}");
    }
}
