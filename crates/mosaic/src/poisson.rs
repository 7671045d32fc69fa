//! Multigrid solver for the screened Poisson equation on an irregular mask (paper §5.5, after Kazhdan &
//! Hoppe 2008).
//!
//! The problem, for every [`CellKind::Free`] cell `p` of a `width × height` grid:
//!
//! ```text
//!   Σ_{q ∈ N(p), q not Outside} (x_p − x_q)  +  s · x_p  =  b_p
//! ```
//!
//! i.e. `−∇²x + s·x = b` with the 5-point Laplacian (unit spacing). Edges to [`CellKind::Outside`] cells are
//! absent, which is exactly the Neumann condition `∇x·n = 0` on the mask's boundary; [`CellKind::Fixed`]
//! cells keep the value the caller put in `x` (Dirichlet). With `b_p = Σ_q g_{p→q} + s·c_p` this is the
//! least-squares fit of `x` to a gradient field `g` anchored weakly (screening `s`) to a picture `c`.
//!
//! **Relative residual**, the stopping criterion and what [`SolveStats::residual_history`] reports:
//! `‖b − A x‖₂ / ‖b‖₂` over the free cells of the finest grid, where `A x` is the left-hand side above
//! restricted to the unknowns and `b` is `rhs` plus the couplings `x_q` to fixed neighbours (the
//! right-hand side of the linear system in the unknowns). It is the residual of the very f32 values
//! returned in `x`, computed in the difference form `Σ (x_p − x_q)` (whose terms are exact in f32 for
//! neighbours within a factor 2 of each other) with f64 accumulation of the norm.
//!
//! Key decisions:
//! - Cell-centred multigrid whose coarse cells are 2×2 aggregates ("free if any child is free"), whose
//!   coarse operator is the fine one re-discretised by summing the edges that cross between aggregates
//!   (halved, which is the exact re-discretisation at spacing 2h for full cells and degrades gracefully on
//!   partial ones) and the children's Dirichlet couplings (summed, see `coarsen`), with sum restriction
//!   and mask-renormalised bilinear prolongation (m_p + m_r = 3 > 2, the condition for mesh-independent
//!   V-cycle convergence), red-black Gauss–Seidel smoothing, an exact (dense) solve on the coarsest level;
//!   plain V(2,1)-cycles from the caller's initial guess. They contract by ~0.05–0.1 per cycle with
//!   Neumann boundaries, less (~0.3) where the error jumps at Dirichlet cells.
//! - Everything in f32: the finest level keeps the fixed cells' values in `x` and computes residuals in the
//!   difference form, so the residual is accurate to far below the f32 spacing of the solution; a cycle
//!   that no longer lowers the residual (the solution's own f32 round-off reached) ends the solve.
//! - Every pass over a level is one sweep through memory: the ν red-black Gauss–Seidel sweeps run as a
//!   wavefront (sweep k updates red cells of row t − 2k and black cells of row t − 2k − 1), followed on the
//!   way down by the residual (of the red cells only: the black ones' is zero after their update), summed
//!   straight into the coarse right-hand side, and preceded on the way up by the prolongation, followed by
//!   the residual norm on the finest level. No residual or correction array exists at full size, and
//!   nothing is allocated inside the cycles; the levels' arrays are recycled between solves on a thread.
//! - Rows are split into runs of cells whose stencil is the plain 5-point one (cell and its four
//!   neighbours free, no Dirichlet, the level's uniform screening), found once at setup in blocks of
//!   [`RUN_BLOCK`] cells; those use a kernel that reads only `x` and `b`; the rest reads the per-cell edge
//!   weights. A half-sweep evaluates only the cells of its colour (stride-2 loads, pairs stored whole);
//!   all loops are branch-free and vectorised (AVX2 where the CPU has it, chosen at run time).

use thiserror::Error;

/// What one grid cell is in a [`PoissonSolver`] problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum CellKind {
    /// Not part of the domain (outside the mosaic's coverage): no unknown, no edges.
    Outside = 0,
    /// An unknown.
    Free = 1,
    /// A Dirichlet value: the cell keeps the value given in `x`.
    Fixed = 2,
}

/// Parameters of the multigrid solver.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoissonConfig {
    /// Stop when ‖b − Ax‖₂ / ‖b‖₂ falls below this (see the module documentation).
    pub tolerance: f64,
    /// Give up after this many V-cycles.
    pub max_cycles: usize,
    /// Red-black Gauss–Seidel sweeps before the coarse-grid correction.
    pub pre_smooth: usize,
    /// Red-black Gauss–Seidel sweeps after the coarse-grid correction.
    pub post_smooth: usize,
    /// Stop coarsening when both sides are at most this many cells.
    pub coarsest_side: usize,
    /// Gauss–Seidel sweeps on the coarsest level (it is tiny, so this is cheap and near exact).
    pub coarsest_sweeps: usize,
}

impl Default for PoissonConfig {
    fn default() -> Self {
        Self {
            tolerance: 1e-4,
            max_cycles: 40,
            pre_smooth: 2,
            post_smooth: 1,
            coarsest_side: 4,
            coarsest_sweeps: 60,
        }
    }
}

/// What a solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveStats {
    /// V-cycles run.
    pub cycles: usize,
    /// Relative residual (module documentation) before the first cycle and after each cycle.
    pub residual_history: Vec<f64>,
    /// Cell visits of every pass (smoothing, residual, transfers) over all levels: the solver's work,
    /// independent of the machine.
    pub work: u64,
    /// Number of free cells.
    pub unknowns: usize,
    /// Number of levels of the hierarchy.
    pub levels: usize,
}

impl SolveStats {
    /// The last relative residual.
    pub fn final_residual(&self) -> f64 {
        self.residual_history.last().copied().unwrap_or(0.0)
    }
}

/// A problem the solver cannot take.
#[derive(Debug, Error, PartialEq)]
pub enum PoissonError {
    /// The slices do not have `width × height` elements.
    #[error("poisson: `{field}` has {got} elements, expected width × height = {expected}")]
    Size {
        /// The offending argument.
        field: &'static str,
        /// Its length.
        got: usize,
        /// width × height.
        expected: usize,
    },
    /// The screening is negative or not finite.
    #[error("poisson: screening must be finite and ≥ 0, got {0}")]
    Screening(f32),
    /// A value of `rhs` or of a fixed cell of `x` is NaN or infinite.
    #[error("poisson: `{field}` is not finite at cell ({x}, {y})")]
    NonFinite {
        /// The offending argument.
        field: &'static str,
        /// Column.
        x: usize,
        /// Row.
        y: usize,
    },
}

/// Width of the blocks in which rows are scanned for runs of plain 5-point stencils.
pub const RUN_BLOCK: usize = 8;

/// A cycle that lowers the residual by less than this factor ends the solve (f32 round-off reached).
const STAGNATION: f64 = 0.9;

/// A per-thread pool of the levels' arrays, so that repeated solves on one thread (the blender's tiles, a
/// benchmark) reuse memory instead of faulting fresh pages in (on the project's machines first-touch page
/// faults cost about as much as the whole solve). It keeps at most [`pool::CAP_BYTES`] per thread;
/// [`release_thread_buffers`] empties it.
mod pool {
    use std::cell::RefCell;

    /// Most bytes kept per thread.
    pub const CAP_BYTES: usize = 768 << 20;

    thread_local! {
        static POOL: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
    }

    /// A vector of `n` elements, from the pool when a large enough one is there (the smallest such): its
    /// contents are then arbitrary (the caller writes every element it reads); a new one is zeroed.
    pub fn take(n: usize) -> Vec<f32> {
        let found = POOL.with_borrow_mut(|p| {
            let best = p
                .iter()
                .enumerate()
                .filter(|(_, v)| v.capacity() >= n)
                .min_by_key(|(_, v)| v.capacity())
                .map(|(i, _)| i);
            best.map(|i| p.swap_remove(i))
        });
        match found {
            Some(mut v) => {
                if v.len() >= n {
                    v.truncate(n);
                } else {
                    v.resize(n, 0.0);
                }
                v
            }
            None => vec![0.0; n],
        }
    }

    /// Returns a vector to the pool (dropped if the pool would exceed its cap).
    pub fn give(v: Vec<f32>) {
        if v.capacity() == 0 {
            return;
        }
        POOL.with_borrow_mut(|p| {
            let held: usize = p.iter().map(|v| v.capacity() * 4).sum();
            if held + v.capacity() * 4 <= CAP_BYTES {
                p.push(v);
            }
        });
    }

    /// Frees everything the pool holds on this thread.
    pub fn clear() {
        POOL.with_borrow_mut(|p| *p = Vec::new());
    }
}

/// Frees the memory the solver keeps on the calling thread for its next solve (see the module docs).
pub fn release_thread_buffers() {
    pool::clear();
}

/// Row scratch of a level (all `nx` long), allocated once at setup.
#[derive(Default)]
struct Scratch {
    /// Residual of the row being smoothed.
    tmp: Vec<f32>,
    /// Residual of the previous (odd) row, waiting for its partner to be restricted.
    pending: Vec<f32>,
    /// Residual of the current row for the tail stages.
    cur: Vec<f32>,
    /// The finest level's constant `extra` (screening), as a row.
    const_extra: Vec<f32>,
    /// Coarse rows interpolated horizontally to the fine width for the prolongation: values and masks,
    /// a ring of three coarse rows, tagged with the coarse row they hold.
    hv: [Vec<f32>; 3],
    hm: [Vec<f32>; 3],
    htag: [usize; 3],
}

/// One level of the hierarchy, stored padded by one Outside cell on every side so that stencils need no
/// bounds checks. Cell (column j, row y) of the padded grid is at `y * nx + j`, interior `1..=w × 1..=h`.
struct Level {
    w: usize,
    h: usize,
    nx: usize,
    /// Weight of the edge between cell i and i+1.
    wx: Vec<f32>,
    /// Weight of the edge between cell i and i+nx.
    wy: Vec<f32>,
    /// 1 / diagonal for free cells, 0 elsewhere (this is what "free" means below).
    inv: Vec<f32>,
    /// Diagonal minus the edge weights (screening plus the Dirichlet part); empty on the finest level,
    /// where it is the constant screening and the Dirichlet edges are real edges to the fixed cells.
    extra: Vec<f32>,
    x: Vec<f32>,
    b: Vec<f32>,
    /// Runs `[start, end)` (padded columns) of plain 5-point stencils, row by row: row y's runs are
    /// `runs[row_runs[y]..row_runs[y + 1]]`.
    runs: Vec<[u32; 2]>,
    row_runs: Vec<u32>,
    /// `extra` and `inv` of the cells inside runs.
    s_u: f32,
    inv_u: f32,
    /// Setup only (coarse levels): screening and Dirichlet parts of `extra`, for the next coarsening.
    screen: Vec<f32>,
    dir: Vec<f32>,
    scratch: Scratch,
    /// On the coarsest level, when it is small enough: its matrix factored, for an exact solve.
    dense: Option<Dense>,
}

/// Most unknowns for which the coarsest level is solved exactly rather than by sweeps.
const DENSE_MAX: usize = 256;

/// The coarsest level's matrix as a dense Cholesky factor (f64). Gauss–Seidel alone converges slowly on
/// the near-constant mode when the screening is weak (Neumann boundaries everywhere), which then limits
/// the whole cycle; the exact solve does not. A vanishing pivot (a component with no screening nor
/// Dirichlet cell: the constant is free) pins that unknown to 0, which solves any consistent system.
struct Dense {
    /// Padded index of each unknown.
    cells: Vec<usize>,
    /// Row-major lower factor.
    l: Vec<f64>,
}

impl Dense {
    fn new(lv: &Level) -> Option<Dense> {
        let nx = lv.nx;
        let cells: Vec<usize> = (1..=lv.h)
            .flat_map(|y| (1..=lv.w).map(move |j| y * nx + j))
            .filter(|&i| lv.inv[i] > 0.0)
            .collect();
        let n = cells.len();
        if n == 0 || n > DENSE_MAX {
            return None;
        }
        let index = |i: usize| cells.binary_search(&i).ok();
        let mut a = vec![0.0f64; n * n];
        for (r, &i) in cells.iter().enumerate() {
            a[r * n + r] = 1.0 / lv.inv[i] as f64;
            for (q, w) in [
                (i - 1, lv.wx[i - 1]),
                (i + 1, lv.wx[i]),
                (i - nx, lv.wy[i - nx]),
                (i + nx, lv.wy[i]),
            ] {
                if let Some(c) = index(q) {
                    a[r * n + c] -= w as f64;
                }
            }
        }
        let scale = (0..n).map(|r| a[r * n + r]).fold(0.0f64, f64::max);
        for j in 0..n {
            let d = a[j * n + j] - (0..j).map(|k| a[j * n + k] * a[j * n + k]).sum::<f64>();
            let ljj = if d > 1e-10 * scale { d.sqrt() } else { 0.0 };
            a[j * n + j] = ljj;
            for i in j + 1..n {
                let v = a[i * n + j] - (0..j).map(|k| a[i * n + k] * a[j * n + k]).sum::<f64>();
                a[i * n + j] = if ljj > 0.0 { v / ljj } else { 0.0 };
            }
        }
        for r in 0..n {
            for c in r + 1..n {
                a[r * n + c] = 0.0;
            }
        }
        Some(Dense { cells, l: a })
    }

    /// x = A⁻¹ b on the level's unknowns.
    fn solve(&self, lv: &mut Level) {
        let n = self.cells.len();
        let l = &self.l;
        let mut y: Vec<f64> = self.cells.iter().map(|&i| lv.b[i] as f64).collect();
        for j in 0..n {
            let v = y[j] - (0..j).map(|k| l[j * n + k] * y[k]).sum::<f64>();
            y[j] = if l[j * n + j] > 0.0 { v / l[j * n + j] } else { 0.0 };
        }
        for j in (0..n).rev() {
            let v = y[j] - (j + 1..n).map(|k| l[k * n + j] * y[k]).sum::<f64>();
            y[j] = if l[j * n + j] > 0.0 { v / l[j * n + j] } else { 0.0 };
        }
        for (&i, &v) in self.cells.iter().zip(&y) {
            lv.x[i] = v as f32;
        }
    }
}

/// The diagonal from the four edge weights and the extra part; one expression for every level, so that
/// the uniform runs' constants are bitwise those of their cells.
#[inline(always)]
fn diagonal(wl: f32, wr: f32, wu: f32, wd: f32, extra: f32) -> f32 {
    ((wl + wr) + (wu + wd)) + extra
}

#[inline(always)]
fn free_f(inv: f32) -> f32 {
    if inv > 0.0 { 1.0 } else { 0.0 }
}

impl Level {
    fn len(&self) -> usize {
        self.nx * (self.h + 2)
    }

    /// A level of `w`×`h` cells (plus a one-cell border of zeros); the interior of its arrays is
    /// arbitrary until the caller fills it (every interior element is written before it is read).
    fn empty(w: usize, h: usize, finest: bool) -> Level {
        let nx = w + 2;
        let n = nx * (h + 2);
        let take = || {
            let mut v = pool::take(n);
            zero_border(&mut v, nx, h);
            v
        };
        let row = || vec![0.0f32; nx];
        Level {
            w,
            h,
            nx,
            wx: take(),
            wy: take(),
            inv: take(),
            extra: if finest { Vec::new() } else { take() },
            x: take(),
            b: take(),
            runs: Vec::new(),
            row_runs: vec![0; h + 3],
            s_u: 0.0,
            inv_u: 0.0,
            screen: if finest { Vec::new() } else { take() },
            dir: if finest { Vec::new() } else { take() },
            dense: None,
            scratch: Scratch {
                tmp: row(),
                pending: row(),
                cur: row(),
                const_extra: Vec::new(),
                hv: [Vec::new(), Vec::new(), Vec::new()],
                hm: [Vec::new(), Vec::new(), Vec::new()],
                htag: [usize::MAX; 3],
            },
        }
    }

    /// Hands the big arrays back to the thread's pool.
    fn recycle(self) {
        for v in [
            self.wx,
            self.wy,
            self.inv,
            self.extra,
            self.x,
            self.b,
            self.screen,
            self.dir,
        ] {
            pool::give(v);
        }
    }

    fn runs_of(&self, y: usize) -> &[[u32; 2]] {
        &self.runs[self.row_runs[y] as usize..self.row_runs[y + 1] as usize]
    }

    /// Runs of a coarse level from its arrays.
    fn find_runs_from_weights(&mut self) {
        let (nx, s_u, inv_u) = (self.nx, self.s_u, self.inv_u);
        let (wx, wy, ex, inv) = (&self.wx, &self.wy, &self.extra, &self.inv);
        self.runs.clear();
        for y in 1..=self.h {
            push_runs(&mut self.runs, &mut self.row_runs, self.w, y, |j| {
                (0..RUN_BLOCK).all(|k| {
                    let i = y * nx + j + k;
                    wx[i - 1] == 1.0
                        && wx[i] == 1.0
                        && wy[i - nx] == 1.0
                        && wy[i] == 1.0
                        && ex[i] == s_u
                        && inv[i] == inv_u
                })
            });
        }
        self.row_runs[self.h + 2] = self.runs.len() as u32;
    }
}

/// Zeroes the one-cell border of a padded `nx` × (h + 2) array.
fn zero_border(v: &mut [f32], nx: usize, h: usize) {
    v[..nx].iter_mut().for_each(|a| *a = 0.0);
    v[(h + 1) * nx..].iter_mut().for_each(|a| *a = 0.0);
    for y in 1..=h {
        v[y * nx] = 0.0;
        v[y * nx + nx - 1] = 0.0;
    }
}

/// Records the runs of row y (called for y = 1..=h in order) from a per-block predicate on the block's
/// first padded column.
fn push_runs(
    runs: &mut Vec<[u32; 2]>,
    row_runs: &mut [u32],
    w: usize,
    y: usize,
    mut block_uniform: impl FnMut(usize) -> bool,
) {
    let mut j = 1;
    let mut open: Option<usize> = None;
    while j + RUN_BLOCK <= w + 1 {
        if block_uniform(j) {
            open.get_or_insert(j);
        } else if let Some(s) = open.take() {
            runs.push([s as u32, j as u32]);
        }
        j += RUN_BLOCK;
    }
    if let Some(s) = open {
        runs.push([s as u32, j as u32]);
    }
    row_runs[y + 1] = runs.len() as u32;
}

/// The rows of a level that the stencil of row `y` reads: `x` above, on and below, the weights, the
/// inverse diagonal and the right-hand side.
struct RowSlices<'a> {
    xu: &'a [f32],
    xc: &'a [f32],
    xd: &'a [f32],
    wx: &'a [f32],
    wyu: &'a [f32],
    wyd: &'a [f32],
    inv: &'a [f32],
    b: &'a [f32],
}

impl<'a> RowSlices<'a> {
    #[inline(always)]
    fn of(l: &'a Level, y: usize) -> Self {
        let nx = l.nx;
        let rs = y * nx;
        Self {
            xu: &l.x[rs - nx..rs],
            xc: &l.x[rs..rs + nx],
            xd: &l.x[rs + nx..rs + 2 * nx],
            wx: &l.wx[rs..rs + nx],
            wyu: &l.wy[rs - nx..rs],
            wyd: &l.wy[rs..rs + nx],
            inv: &l.inv[rs..rs + nx],
            b: &l.b[rs..rs + nx],
        }
    }
}

/// Splits the columns `1..=w` of row `y` into its plain-stencil runs (`plain`) and the stretches between
/// them, in order, and calls `f(a, e, plain)` on each `[a, e)`.
#[inline(always)]
fn for_each_run(l: &Level, y: usize, mut f: impl FnMut(usize, usize, bool)) {
    let mut a = 1usize;
    for &[u0, u1] in l.runs_of(y) {
        let (u0, u1) = (u0 as usize, u1 as usize);
        f(a, u0, false);
        f(u0, u1, true);
        a = u1;
    }
    f(a, l.w + 1, false);
}

/// Residual of row `y` of a level over columns `1..=w` into `out` (0 on cells that are not free; the
/// padding entries of `out` are left as they are, i.e. 0).
#[inline(always)]
fn row_residual(l: &Level, extra_row: &[f32], y: usize, out: &mut [f32]) {
    let r = RowSlices::of(l, y);
    for_each_run(l, y, |a, e, plain| {
        if plain {
            uniform(r.xu, r.xc, r.xd, r.b, l.s_u, a, e, out)
        } else {
            general(
                r.xu, r.xc, r.xd, r.wx, r.wyu, r.wyd, extra_row, r.inv, r.b, a, e, out,
            )
        }
    });
}

/// The residual with per-cell weights over `[a, e)`, masked to free cells.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn general(
    xu: &[f32],
    xc: &[f32],
    xd: &[f32],
    wx: &[f32],
    wyu: &[f32],
    wyd: &[f32],
    ex: &[f32],
    inv: &[f32],
    b: &[f32],
    a: usize,
    e: usize,
    out: &mut [f32],
) {
    if e <= a {
        return;
    }
    let n = e - a;
    let (xl, xm, xr) = (&xc[a - 1..e - 1], &xc[a..e], &xc[a + 1..e + 1]);
    let (wl, wr) = (&wx[a - 1..e - 1], &wx[a..e]);
    let (xu, xd, wu, wd) = (&xu[a..e], &xd[a..e], &wyu[a..e], &wyd[a..e]);
    let (ex, inv, b, out) = (&ex[a..e], &inv[a..e], &b[a..e], &mut out[a..e]);
    for j in 0..n {
        let x = xm[j];
        let r = b[j]
            - wl[j] * (x - xl[j])
            - wr[j] * (x - xr[j])
            - wu[j] * (x - xu[j])
            - wd[j] * (x - xd[j])
            - ex[j] * x;
        out[j] = if inv[j] > 0.0 { r } else { 0.0 };
    }
}

/// The residual of the plain 5-point stencil with screening `s` over `[a, e)` (all cells free).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn uniform(xu: &[f32], xc: &[f32], xd: &[f32], b: &[f32], s: f32, a: usize, e: usize, out: &mut [f32]) {
    if e <= a {
        return;
    }
    let n = e - a;
    let (xl, xm, xr) = (&xc[a - 1..e - 1], &xc[a..e], &xc[a + 1..e + 1]);
    let (xu, xd, b, out) = (&xu[a..e], &xd[a..e], &b[a..e], &mut out[a..e]);
    for j in 0..n {
        let x = xm[j];
        out[j] = b[j] - (x - xl[j]) - (x - xr[j]) - (x - xu[j]) - (x - xd[j]) - s * x;
    }
}

/// The residual of row `y` on the cells of parity `p` (`j % 2 == p`) only, into `out`, 0 on the other
/// cells of `1..=w` (the padding entries stay 0). Stride-2 loads, pairs stored whole, so it vectorises.
#[inline(always)]
fn colour_residual(l: &Level, extra_row: &[f32], y: usize, p: usize, out: &mut [f32]) {
    let r = RowSlices::of(l, y);
    for_each_run(l, y, |a, e, plain| {
        if plain {
            uniform_c(r.xu, r.xc, r.xd, r.b, l.s_u, p, a, e, out)
        } else {
            general_c(
                r.xu, r.xc, r.xd, r.wx, r.wyu, r.wyd, extra_row, r.inv, r.b, p, a, e, out,
            )
        }
    });
}

/// The cells of parity `p` in `[a, e)` as the range they span (every other cell) and the same range one
/// cell to the left, or `None` when there are none; writes 0 at `a` when it is skipped.
#[inline(always)]
fn colour_span(
    p: usize,
    a: usize,
    e: usize,
    out: &mut [f32],
) -> Option<(std::ops::Range<usize>, std::ops::Range<usize>)> {
    if e <= a {
        return None;
    }
    let j0 = if a % 2 == p { a } else { a + 1 };
    if j0 > a {
        out[a] = 0.0;
    }
    let m = (e.saturating_sub(j0)).div_ceil(2);
    (m > 0).then(|| (j0..j0 + 2 * m, j0 - 1..j0 - 1 + 2 * m))
}

/// [`general`] on the cells of one parity of `[a, e)`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn general_c(
    xu: &[f32],
    xc: &[f32],
    xd: &[f32],
    wx: &[f32],
    wyu: &[f32],
    wyd: &[f32],
    ex: &[f32],
    inv: &[f32],
    b: &[f32],
    p: usize,
    a: usize,
    e: usize,
    out: &mut [f32],
) {
    let Some((r, l)) = colour_span(p, a, e, out) else {
        return;
    };
    let it = out[r.clone()]
        .chunks_exact_mut(2)
        .zip(xc[l.clone()].chunks_exact(2))
        .zip(xc[r.clone()].chunks_exact(2))
        .zip(wx[l].chunks_exact(2))
        .zip(xu[r.clone()].chunks_exact(2).zip(xd[r.clone()].chunks_exact(2)))
        .zip(wyu[r.clone()].chunks_exact(2).zip(wyd[r.clone()].chunks_exact(2)))
        .zip(ex[r.clone()].chunks_exact(2).zip(inv[r.clone()].chunks_exact(2)))
        .zip(b[r].chunks_exact(2));
    for (((((((o, xa), xb), wa), (u, d)), (wu, wd)), (exv, iv)), bv) in it {
        let x = xb[0];
        let r = bv[0]
            - wa[0] * (x - xa[0])
            - wa[1] * (x - xb[1])
            - wu[0] * (x - u[0])
            - wd[0] * (x - d[0])
            - exv[0] * x;
        o[0] = if iv[0] > 0.0 { r } else { 0.0 };
        o[1] = 0.0;
    }
}

/// [`uniform`] on the cells of one parity of `[a, e)`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn uniform_c(
    xu: &[f32],
    xc: &[f32],
    xd: &[f32],
    b: &[f32],
    s: f32,
    p: usize,
    a: usize,
    e: usize,
    out: &mut [f32],
) {
    let Some((r, l)) = colour_span(p, a, e, out) else {
        return;
    };
    let it = out[r.clone()]
        .chunks_exact_mut(2)
        .zip(xc[l].chunks_exact(2))
        .zip(xc[r.clone()].chunks_exact(2))
        .zip(xu[r.clone()].chunks_exact(2).zip(xd[r.clone()].chunks_exact(2)))
        .zip(b[r].chunks_exact(2));
    for ((((o, xa), xb), (u, d)), bv) in it {
        let x = xb[0];
        o[0] = bv[0] - (x - xa[0]) - (x - xb[1]) - (x - u[0]) - (x - d[0]) - s * x;
        o[1] = 0.0;
    }
}

/// One red-black colour on row y: x += inv · r on the cells of that colour (the residual is computed on
/// those cells only and is 0 on the others, so the update itself is one contiguous loop).
#[inline(always)]
fn smooth_row(l: &mut Level, sc: &mut Scratch, y: usize, colour: usize) {
    let extra_row: &[f32] = if l.extra.is_empty() {
        &sc.const_extra
    } else {
        &l.extra[y * l.nx..(y + 1) * l.nx]
    };
    colour_residual(l, extra_row, y, (y + colour) & 1, &mut sc.tmp);
    let nx = l.nx;
    let rs = y * nx;
    let inv = &l.inv[rs..rs + nx];
    let x = &mut l.x[rs..rs + nx];
    let t = &sc.tmp[..];
    let mut a = 1usize;
    let runs = &l.runs[l.row_runs[y] as usize..l.row_runs[y + 1] as usize];
    for &[u0, u1] in runs {
        let (u0, u1) = (u0 as usize, u1 as usize);
        for ((xv, &iv), &tv) in x[a..u0].iter_mut().zip(&inv[a..u0]).zip(&t[a..u0]) {
            *xv += iv * tv;
        }
        let iu = l.inv_u;
        for (xv, &tv) in x[u0..u1].iter_mut().zip(&t[u0..u1]) {
            *xv += iu * tv;
        }
        a = u1;
    }
    let e = l.w + 1;
    for ((xv, &iv), &tv) in x[a..e].iter_mut().zip(&inv[a..e]).zip(&t[a..e]) {
        *xv += iv * tv;
    }
}

/// Σ v² with a fixed order (eight lanes), so that it vectorises and stays deterministic.
#[inline(always)]
fn sum_sq(v: &[f32]) -> f64 {
    let mut acc = [0.0f32; 8];
    let chunks = v.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..8 {
            acc[k] += c[k] * c[k];
        }
    }
    let mut s: f64 = acc.iter().map(|&a| a as f64).sum();
    for &r in rest {
        s += (r * r) as f64;
    }
    s
}

/// What a pass does after its smoothing sweeps, row by row.
enum Tail<'a> {
    None,
    /// Accumulate ‖r‖² (finest level, for the stopping test).
    Norm(&'a mut f64),
    /// Sum the residual over 2×2 aggregates into the coarse level's `b` (and zero its `x`).
    Restrict(&'a mut Level),
}

/// One sweep through a level's memory: optionally the prolongation of `coarse`'s correction, then `nu`
/// red-black Gauss–Seidel sweeps as a wavefront, then the tail. Returns the cell visits.
///
/// The same code compiled twice: for the baseline x86-64 (SSE2, 4 lanes) and, chosen at run time where
/// the CPU has it, for AVX2 (8 lanes). No fused multiply-add is generated in either, so both give
/// bitwise the same results.
fn pass(l: &mut Level, prolong: Option<&Level>, nu: usize, tail: Tail) -> u64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above), the only requirement of `pass_avx2`.
            return unsafe { pass_avx2(l, prolong, nu, tail) };
        }
    }
    pass_impl(l, prolong, nu, tail)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pass_avx2(l: &mut Level, prolong: Option<&Level>, nu: usize, tail: Tail) -> u64 {
    pass_impl(l, prolong, nu, tail)
}

#[inline(always)]
fn pass_impl(l: &mut Level, prolong: Option<&Level>, nu: usize, mut tail: Tail) -> u64 {
    let mut sc = std::mem::take(&mut l.scratch);
    let h = l.h;
    let lag0 = usize::from(prolong.is_some());
    let tail_lag = lag0 + 2 * nu;
    let last = h + tail_lag;
    if prolong.is_some() {
        sc.htag = [usize::MAX; 3]; // the coarse correction is new
    }
    if let Tail::Restrict(c) = &mut tail {
        // Coarse x starts at zero; its padding rows are never written.
        c.x.iter_mut().for_each(|v| *v = 0.0);
    }
    for t in 1..=last {
        if let Some(c) = prolong
            && t <= h
        {
            prolong_row(c, l, &mut sc, t);
        }
        for k in 0..nu {
            let yr = t as isize - lag0 as isize - 2 * k as isize;
            if yr >= 1 && yr as usize <= h {
                smooth_row(l, &mut sc, yr as usize, 0);
            }
            let yb = yr - 1;
            if yb >= 1 && yb as usize <= h {
                smooth_row(l, &mut sc, yb as usize, 1);
            }
        }
        if matches!(tail, Tail::None) || t < 1 + tail_lag {
            continue;
        }
        let y = t - tail_lag;
        let extra_row: &[f32] = if l.extra.is_empty() {
            &sc.const_extra
        } else {
            &l.extra[y * l.nx..(y + 1) * l.nx]
        };
        if nu > 0 && matches!(tail, Tail::Restrict(_)) {
            // After a red-black sweep the black cells' residual is zero: only the red ones are computed.
            colour_residual(l, extra_row, y, y & 1, &mut sc.cur);
        } else {
            row_residual(l, extra_row, y, &mut sc.cur);
        }
        match &mut tail {
            Tail::None => {}
            Tail::Norm(acc) => **acc += sum_sq(&sc.cur[1..=l.w]),
            Tail::Restrict(c) => {
                if y % 2 == 1 && y < h {
                    std::mem::swap(&mut sc.pending, &mut sc.cur);
                } else {
                    let (top, bottom): (&[f32], &[f32]) = if y % 2 == 1 {
                        // Odd last row: no partner below (the padding row's residual is 0).
                        sc.tmp.iter_mut().for_each(|v| *v = 0.0);
                        (&sc.cur, &sc.tmp)
                    } else {
                        (&sc.pending, &sc.cur)
                    };
                    let cy = y.div_ceil(2);
                    let cs = cy * c.nx;
                    let cb = &mut c.b[cs + 1..cs + 1 + c.w];
                    for (o, (t2, b2)) in cb
                        .iter_mut()
                        .zip(top[1..].chunks_exact(2).zip(bottom[1..].chunks_exact(2)))
                    {
                        *o = (t2[0] + t2[1]) + (b2[0] + b2[1]);
                    }
                }
            }
        }
    }
    let n = l.len() as u64;
    l.scratch = sc;
    n * (nu as u64 + lag0 as u64 + u64::from(!matches!(tail, Tail::None)))
}

/// Adds the coarse correction to fine row y by bilinear interpolation between the centres of free
/// coarse cells (9-3-3-1), renormalised where some of the four coarse neighbours are not free (they hold
/// x = 0, so they drop out of the sum and the norm restores the weight). Separable: each coarse row is
/// interpolated horizontally once (cached in a ring of three) and fine rows mix two of those.
#[inline(always)]
fn prolong_row(c: &Level, l: &mut Level, sc: &mut Scratch, y: usize) {
    let cy = y.div_ceil(2);
    let other = if y % 2 == 1 { cy - 1 } else { cy + 1 };
    let slot_own = horizontal(c, sc, cy);
    let slot_other = horizontal(c, sc, other);
    let rs = y * l.nx;
    let nx = l.nx;
    let x = &mut l.x[rs..rs + nx];
    let inv = &l.inv[rs..rs + nx];
    let (vo, vn) = (&sc.hv[slot_own][..nx], &sc.hv[slot_other][..nx]);
    let (mo, mn) = (&sc.hm[slot_own][..nx], &sc.hm[slot_other][..nx]);
    // Cells in runs are free (their own parent is free, so the norm is positive): no mask to read.
    let mut a = 1usize;
    let runs = &l.runs[l.row_runs[y] as usize..l.row_runs[y + 1] as usize];
    for &[u0, u1] in runs {
        let (u0, u1) = (u0 as usize, u1 as usize);
        for j in a..u0 {
            let v = 0.75 * vo[j] + 0.25 * vn[j];
            let m = 0.75 * mo[j] + 0.25 * mn[j];
            x[j] += if inv[j] > 0.0 { v / m } else { 0.0 };
        }
        for j in u0..u1 {
            let v = 0.75 * vo[j] + 0.25 * vn[j];
            let m = 0.75 * mo[j] + 0.25 * mn[j];
            x[j] += v / m;
        }
        a = u1;
    }
    for j in a..l.w + 1 {
        let v = 0.75 * vo[j] + 0.25 * vn[j];
        let m = 0.75 * mo[j] + 0.25 * mn[j];
        x[j] += if inv[j] > 0.0 { v / m } else { 0.0 };
    }
}

/// Ensures coarse row `cy`, interpolated horizontally to the fine width, is in the ring; returns its slot.
#[inline(always)]
fn horizontal(c: &Level, sc: &mut Scratch, cy: usize) -> usize {
    let slot = cy % 3;
    if sc.htag[slot] == cy {
        return slot;
    }
    sc.htag[slot] = cy;
    let cs = cy * c.nx;
    let r = &c.x[cs..cs + c.nx];
    let f = &c.inv[cs..cs + c.nx];
    let (hv, hm) = (&mut sc.hv[slot], &mut sc.hm[slot]);
    // Fine columns 2c − 1 and 2c (padded) are the children of coarse column c (c = 1..=cw).
    for ((pv, pm), (wr, wf)) in hv[1..]
        .chunks_exact_mut(2)
        .zip(hm[1..].chunks_exact_mut(2))
        .zip(r.windows(3).zip(f.windows(3)))
    {
        pv[0] = 0.75 * wr[1] + 0.25 * wr[0];
        pv[1] = 0.75 * wr[1] + 0.25 * wr[2];
        let (f0, f1, f2) = (free_f(wf[0]), free_f(wf[1]), free_f(wf[2]));
        pm[0] = 0.75 * f1 + 0.25 * f0;
        pm[1] = 0.75 * f1 + 0.25 * f2;
    }
    slot
}

/// Per fine row, what coarsening needs (all `nx` long, 0 on padding): free mask, screening and
/// Dirichlet parts of the diagonal of free cells, weights of the free–free edges to the right and down.
struct RowProps {
    f: Vec<f32>,
    s: Vec<f32>,
    d: Vec<f32>,
    e: Vec<f32>,
    v: Vec<f32>,
}

impl RowProps {
    fn new(nx: usize) -> Self {
        let z = || vec![0.0f32; nx];
        RowProps {
            f: z(),
            s: z(),
            d: z(),
            e: z(),
            v: z(),
        }
    }

    /// Fills the props of fine row y (1..=h; anything else is padding: zeros).
    fn fill(&mut self, l: &Level, y: usize, s: f32) {
        let nx = l.nx;
        if y == 0 || y > l.h {
            for v in [&mut self.f, &mut self.s, &mut self.d, &mut self.e, &mut self.v] {
                v.iter_mut().for_each(|a| *a = 0.0);
            }
            return;
        }
        let rs = y * nx;
        let (iu, ic, id) = (
            &l.inv[rs - nx..rs],
            &l.inv[rs..rs + nx],
            &l.inv[rs + nx..rs + 2 * nx],
        );
        let (wx, wyu, wyd) = (&l.wx[rs..rs + nx], &l.wy[rs - nx..rs], &l.wy[rs..rs + nx]);
        let n = nx - 2;
        let (f, sr, dr, e, v) = (
            &mut self.f[1..=n],
            &mut self.s[1..=n],
            &mut self.d[1..=n],
            &mut self.e[1..=n],
            &mut self.v[1..=n],
        );
        let (il, im, ir, iuu, idd) = (&ic[..n], &ic[1..=n], &ic[2..n + 2], &iu[1..=n], &id[1..=n]);
        let (wl, wr, wu, wd) = (&wx[..n], &wx[1..=n], &wyu[1..=n], &wyd[1..=n]);
        for j in 0..n {
            let fm = free_f(im[j]);
            let (fl, fr, fu, fd) = (free_f(il[j]), free_f(ir[j]), free_f(iuu[j]), free_f(idd[j]));
            f[j] = fm;
            e[j] = wr[j] * fm * fr;
            v[j] = wd[j] * fm * fd;
            if l.extra.is_empty() {
                // Finest level: edges with a weight to cells that are not free go to fixed cells.
                let dd = wl[j] * (1.0 - fl) + wr[j] * (1.0 - fr) + wu[j] * (1.0 - fu) + wd[j] * (1.0 - fd);
                sr[j] = fm * s;
                dr[j] = fm * dd;
            }
        }
        if !l.extra.is_empty() {
            let (ls, ld) = (&l.screen[rs + 1..rs + 1 + n], &l.dir[rs + 1..rs + 1 + n]);
            for j in 0..n {
                sr[j] = f[j] * ls[j];
                dr[j] = f[j] * ld[j];
            }
        }
    }
}

/// The next coarser level (2×2 aggregates) of `f`; `s` is the screening (for the finest level, whose
/// `extra` is implicit). Coarse Dirichlet couplings are the children's summed (not halved like edges):
/// the aggregate stands for its free children, which sit closer to the fixed cells than its centre; halving
/// made the coarse correction near a Dirichlet cell too weak and plain V-cycles diverge there.
fn coarsen(f: &Level, s: f32) -> Level {
    let (cw, ch) = (f.w.div_ceil(2), f.h.div_ceil(2));
    let mut c = Level::empty(cw, ch, false);
    let cnx = c.nx;
    let (mut pa, mut pb) = (RowProps::new(f.nx), RowProps::new(f.nx));
    for cy in 1..=ch {
        pa.fill(f, 2 * cy - 1, s);
        pb.fill(f, 2 * cy, s);
        let cs = cy * cnx;
        let rng = cs + 1..cs + 1 + cw;
        let (cwx, cwy, cinv, cex, csc, cdi) = (
            &mut c.wx[rng.clone()],
            &mut c.wy[rng.clone()],
            &mut c.inv[rng.clone()],
            &mut c.extra[rng.clone()],
            &mut c.screen[rng.clone()],
            &mut c.dir[rng],
        );
        fn p2(v: &[f32], cw: usize) -> &[f32] {
            &v[1..1 + 2 * cw]
        }
        let (fa, fb, sa, sb, da, db) = (
            p2(&pa.f, cw),
            p2(&pb.f, cw),
            p2(&pa.s, cw),
            p2(&pb.s, cw),
            p2(&pa.d, cw),
            p2(&pb.d, cw),
        );
        let (ea, eb, vb) = (p2(&pa.e, cw), p2(&pb.e, cw), p2(&pb.v, cw));
        for k in 0..cw {
            let (j0, j1) = (2 * k, 2 * k + 1);
            let any = (fa[j0] + fa[j1]) + (fb[j0] + fb[j1]);
            let screen = (sa[j0] + sa[j1]) + (sb[j0] + sb[j1]);
            let dir = (da[j0] + da[j1]) + (db[j0] + db[j1]);
            let free = any > 0.0;
            cwx[k] = 0.5 * (ea[j1] + eb[j1]);
            cwy[k] = 0.5 * (vb[j0] + vb[j1]);
            csc[k] = if free { screen } else { 0.0 };
            cdi[k] = if free { dir } else { 0.0 };
            cex[k] = if free { screen + dir } else { 0.0 };
            cinv[k] = if free { 1.0 } else { 0.0 }; // marks the cell free until the diagonal is known
        }
    }
    finish_inv(&mut c);
    let s_f = if f.extra.is_empty() { s } else { f.s_u };
    c.s_u = (s_f + s_f) + (s_f + s_f);
    c.inv_u = 1.0 / diagonal(1.0, 1.0, 1.0, 1.0, c.s_u);
    c.find_runs_from_weights();
    c
}

/// Turns the free marks in `inv` into 1 / diagonal (0 where the diagonal vanishes).
fn finish_inv(c: &mut Level) {
    let (nx, w) = (c.nx, c.w);
    for y in 1..=c.h {
        let rs = y * nx;
        let (wx, wyu, wyd, ex) = (
            &c.wx[rs..rs + nx],
            &c.wy[rs - nx..rs],
            &c.wy[rs..rs + nx],
            &c.extra[rs..rs + nx],
        );
        let inv = &mut c.inv[rs + 1..rs + 1 + w];
        let (wl, wr, wu, wd, e) = (&wx[..w], &wx[1..=w], &wyu[1..=w], &wyd[1..=w], &ex[1..=w]);
        for j in 0..w {
            let d = diagonal(wl[j], wr[j], wu[j], wd[j], e[j]);
            inv[j] = if inv[j] > 0.0 && d > 0.0 { 1.0 / d } else { 0.0 };
        }
    }
}

/// Links `fine` to the next coarser level: the prolongation's row ring, sized to the fine width.
fn link_levels(fine: &mut Level) {
    let n = fine.nx + 2;
    fine.scratch.hv = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    fine.scratch.hm = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    fine.scratch.htag = [usize::MAX; 3];
}

/// The screened Poisson multigrid solver; see the module documentation for the equation.
#[derive(Debug, Clone, Default)]
pub struct PoissonSolver {
    /// Its parameters.
    pub config: PoissonConfig,
}

impl PoissonSolver {
    /// A solver with the given parameters.
    pub fn new(config: PoissonConfig) -> Self {
        Self { config }
    }

    /// Solves in place: `x` holds the initial guess on free cells (a non-finite guess counts as 0) and the
    /// Dirichlet values on fixed cells; on return free cells hold the solution (other cells are
    /// untouched). All slices are row-major `width × height`.
    pub fn solve(
        &self,
        width: usize,
        height: usize,
        kind: &[CellKind],
        rhs: &[f32],
        screening: f32,
        x: &mut [f32],
    ) -> Result<SolveStats, PoissonError> {
        let expected = width * height;
        for (field, got) in [("kind", kind.len()), ("rhs", rhs.len()), ("x", x.len())] {
            if got != expected {
                return Err(PoissonError::Size { field, got, expected });
            }
        }
        if !(screening.is_finite() && screening >= 0.0) {
            return Err(PoissonError::Screening(screening));
        }

        if expected == 0 {
            return Ok(SolveStats {
                cycles: 0,
                residual_history: vec![0.0],
                work: 0,
                unknowns: 0,
                levels: 0,
            });
        }
        let (finest, unknowns, b_norm, r0_norm, bad) = finest_level(width, height, kind, rhs, screening, x);
        if bad && let Some(e) = first_non_finite(width, kind, rhs, x) {
            finest.recycle();
            return Err(e);
        }
        let mut levels = vec![finest];
        let side = self.config.coarsest_side.max(1);
        while levels.last().is_some_and(|l| l.w.max(l.h) > side) {
            let last = levels.len() - 1;
            let c = coarsen(&levels[last], screening);
            link_levels(&mut levels[last]);
            levels.push(c);
        }
        if let Some(last) = levels.last_mut() {
            last.dense = Dense::new(last);
        }
        for l in &mut levels[1..] {
            pool::give(std::mem::take(&mut l.screen));
            pool::give(std::mem::take(&mut l.dir));
        }
        let b_norm = b_norm.max(1e-30);
        let mut work = 0u64;
        work += levels[0].len() as u64;
        let mut history = vec![r0_norm / b_norm];
        let mut cycles = 0usize;
        while cycles < self.config.max_cycles && history.last().is_some_and(|&r| r > self.config.tolerance) {
            let mut acc = 0.0f64;
            work += self.v_cycle(&mut levels, 0, Some(&mut acc));
            cycles += 1;
            let r = acc.sqrt() / b_norm;
            let prev = history.last().copied().unwrap_or(f64::INFINITY);
            history.push(r);
            if r.is_nan() || r >= STAGNATION * prev {
                break; // round-off reached (or NaN): further cycles cannot help
            }
        }
        let l0 = &levels[0];
        for (y, (xrow, krow)) in x
            .chunks_exact_mut(width)
            .zip(kind.chunks_exact(width))
            .enumerate()
        {
            let src = &l0.x[(y + 1) * l0.nx + 1..(y + 1) * l0.nx + 1 + width];
            for ((xv, &k), &sv) in xrow.iter_mut().zip(krow).zip(src) {
                if k == CellKind::Free {
                    *xv = sv;
                }
            }
        }
        let levels_len = levels.len();
        levels.into_iter().for_each(Level::recycle);
        Ok(SolveStats {
            cycles,
            residual_history: history,
            work,
            unknowns,
            levels: levels_len,
        })
    }

    /// One V-cycle from `level` down; on the finest level `norm` receives ‖r‖² after the cycle. Returns
    /// the work done.
    fn v_cycle(&self, levels: &mut [Level], level: usize, norm: Option<&mut f64>) -> u64 {
        if level + 1 == levels.len() {
            let lv = &mut levels[level];
            if level > 0
                && let Some(d) = lv.dense.take()
            {
                // Exact: the coarsest level of a hierarchy solves for a correction from x = 0.
                d.solve(lv);
                lv.dense = Some(d);
                return (lv.len() * 4) as u64 + pass(lv, None, 0, tail_up(norm));
            }
            return pass(lv, None, self.config.coarsest_sweeps, tail_up(norm));
        }
        let mut work = {
            let (fine, coarse) = levels.split_at_mut(level + 1);
            pass(
                &mut fine[level],
                None,
                self.config.pre_smooth,
                Tail::Restrict(&mut coarse[0]),
            )
        };
        work += self.v_cycle(levels, level + 1, None);
        let (fine, coarse) = levels.split_at_mut(level + 1);
        work + pass(
            &mut fine[level],
            Some(&coarse[0]),
            self.config.post_smooth,
            tail_up(norm),
        )
    }
}

fn tail_up(n: Option<&mut f64>) -> Tail<'_> {
    match n {
        Some(a) => Tail::Norm(a),
        None => Tail::None,
    }
}

/// Whether a free cell's `rhs` or a fixed cell's `x` is not finite.
#[inline(always)]
fn bad_input(k: CellKind, r: f32, v: f32) -> bool {
    (k == CellKind::Free && !r.is_finite()) || (k == CellKind::Fixed && !v.is_finite())
}

/// The first non-finite `rhs` of a free cell or `x` of a fixed cell, as an error (looked for once
/// [`finest_level`] has seen one).
fn first_non_finite(width: usize, kind: &[CellKind], rhs: &[f32], x: &[f32]) -> Option<PoissonError> {
    for (i, ((&k, &r), &v)) in kind.iter().zip(rhs).zip(x.iter()).enumerate() {
        if bad_input(k, r, v) {
            let field = if k == CellKind::Free { "rhs" } else { "x" };
            return Some(PoissonError::NonFinite {
                field,
                x: i % width,
                y: i / width,
            });
        }
    }
    None
}

/// The finest level in one pass over the rows: edge weights (an edge joins two cells that are not
/// Outside and not both Fixed), the fixed values and the initial guess in `x`, `b` = rhs on free cells,
/// the diagonal, the runs of plain stencils. Returns it with the number of unknowns, ‖b‖₂ (b with the
/// fixed couplings, module documentation), the initial ‖b − A x‖₂ and whether an input was not finite. Branch-free row loops over f32 masks of the kinds.
fn finest_level(
    w: usize,
    h: usize,
    kind: &[CellKind],
    rhs: &[f32],
    s: f32,
    x_in: &[f32],
) -> (Level, usize, f64, f64, bool) {
    let mut l = Level::empty(w, h, true);
    let nx = l.nx;
    l.scratch.const_extra = vec![s; nx];
    l.s_u = s;
    l.inv_u = 1.0 / diagonal(1.0, 1.0, 1.0, 1.0, s);
    // Masks of padded rows y − 1, y, y + 1: free, not outside; and the fixed values of row y + 1.
    let z = || vec![0.0f32; nx];
    let (mut fu, mut fc, mut fd) = (z(), z(), z());
    let (mut nu, mut nc, mut nd) = (z(), z(), z());
    let mut xd = z();
    let mut tmp = z();
    let masks = |gy: usize, f: &mut [f32], n: &mut [f32], xv: &mut [f32]| {
        let k = &kind[gy * w..(gy + 1) * w];
        let xr = &x_in[gy * w..(gy + 1) * w];
        for (((fo, no), xo), (&k, &xi)) in f[1..=w]
            .iter_mut()
            .zip(n[1..=w].iter_mut())
            .zip(xv[1..=w].iter_mut())
            .zip(k.iter().zip(xr))
        {
            *fo = if k == CellKind::Free { 1.0 } else { 0.0 };
            *no = if k != CellKind::Outside { 1.0 } else { 0.0 };
            *xo = if k != CellKind::Outside && xi.is_finite() {
                xi
            } else {
                0.0
            };
        }
    };
    let mut xc_dummy = z();
    if h > 0 {
        masks(0, &mut fd, &mut nd, &mut xd);
    }
    let mut unknowns = 0usize;
    let mut bb = 0.0f64;
    let mut rr = 0.0f64;
    let mut r0 = z();
    let mut bad = false;
    l.runs.clear();
    for y in 1..=h {
        // Rotate: (u, c, d) ← (c, d, next).
        std::mem::swap(&mut fu, &mut fc);
        std::mem::swap(&mut fc, &mut fd);
        std::mem::swap(&mut nu, &mut nc);
        std::mem::swap(&mut nc, &mut nd);
        std::mem::swap(&mut xc_dummy, &mut xd);
        if y < h {
            masks(y, &mut fd, &mut nd, &mut xd);
        } else {
            fd.iter_mut().for_each(|v| *v = 0.0);
            nd.iter_mut().for_each(|v| *v = 0.0);
            xd.iter_mut().for_each(|v| *v = 0.0);
        }
        let rs = y * nx;
        let gy = y - 1;
        unknowns += fc[1..=w].iter().filter(|&&v| v > 0.0).count();
        {
            // Non-finite input, found with a branch-free scan of the row (reported by the caller).
            let (k, r, xi) = (
                &kind[gy * w..(gy + 1) * w],
                &rhs[gy * w..(gy + 1) * w],
                &x_in[gy * w..(gy + 1) * w],
            );
            bad |= k
                .iter()
                .zip(r)
                .zip(xi)
                .fold(false, |acc, ((&k, &r), &v)| acc | bad_input(k, r, v));
        }
        l.x[rs + 1..rs + 1 + w].copy_from_slice(&xc_dummy[1..=w]);
        {
            let rr = &rhs[gy * w..(gy + 1) * w];
            for ((bo, &r), &f) in l.b[rs + 1..rs + 1 + w].iter_mut().zip(rr).zip(&fc[1..=w]) {
                *bo = if f > 0.0 { r } else { 0.0 };
            }
        }
        edges(
            &mut l.wx[rs + 1..rs + 1 + w],
            &nc[1..=w],
            &nc[2..w + 2],
            &fc[1..=w],
            &fc[2..w + 2],
        );
        edges(
            &mut l.wy[rs + 1..rs + 1 + w],
            &nc[1..=w],
            &nd[1..=w],
            &fc[1..=w],
            &fd[1..=w],
        );
        let (wx, wyu, wyd) = (&l.wx[rs..rs + nx], &l.wy[rs - nx..rs], &l.wy[rs..rs + nx]);
        let (wl, wr, wu, wd) = (&wx[..w], &wx[1..=w], &wyu[1..=w], &wyd[1..=w]);
        inverse_diagonal(&mut l.inv[rs + 1..rs + 1 + w], [wl, wr, wu, wd], &fc[1..=w], s);
        {
            // b with the couplings to fixed neighbours (not outside, not free).
            let xr = &l.x[rs - nx..rs + 2 * nx];
            let xs = [&xr[nx..nx + w], &xr[nx + 2..nx + 2 + w], &xr[1..=w], &xd[1..=w]];
            let fs = [&fc[..w], &fc[2..w + 2], &fu[1..=w], &fd[1..=w]];
            let ns = [&nc[..w], &nc[2..w + 2], &nu[1..=w], &nd[1..=w]];
            fixed_couplings(
                &mut tmp[1..=w],
                &l.b[rs + 1..rs + 1 + w],
                &fc[1..=w],
                [wl, wr, wu, wd],
                xs,
                fs,
                ns,
            );
            bb += sum_sq(&tmp[1..=w]);
        }
        // Runs: a cell whose four neighbours are free inside the grid has the plain stencil.
        {
            product5(
                &mut tmp[1..=w],
                [&fc[..w], &fc[1..=w], &fc[2..w + 2], &fu[1..=w], &fd[1..=w]],
            );
            let t = &tmp;
            push_runs(&mut l.runs, &mut l.row_runs, w, y, |j| {
                t[j..j + RUN_BLOCK].iter().all(|&v| v == 1.0)
            });
        }
        // The initial residual of row y − 1, whose neighbourhood is complete now (rows still in cache).
        if y >= 2 {
            row_residual(&l, &l.scratch.const_extra, y - 1, &mut r0);
            rr += sum_sq(&r0[1..=w]);
        }
    }
    if h >= 1 {
        row_residual(&l, &l.scratch.const_extra, h, &mut r0);
        rr += sum_sq(&r0[1..=w]);
    }
    l.row_runs[h + 2] = l.runs.len() as u32;
    (l, unknowns, bb.sqrt(), rr.sqrt(), bad)
}

/// Edge weights from the masks of both ends: an edge joins two cells that are not outside, one free.
fn edges(out: &mut [f32], na: &[f32], nb: &[f32], fa: &[f32], fb: &[f32]) {
    let n = out.len();
    let (na, nb, fa, fb) = (&na[..n], &nb[..n], &fa[..n], &fb[..n]);
    for j in 0..n {
        out[j] = na[j] * nb[j] * (fa[j] + fb[j] - fa[j] * fb[j]);
    }
}

/// 1 / diagonal on free cells, 0 elsewhere.
fn inverse_diagonal(out: &mut [f32], w: [&[f32]; 4], free: &[f32], s: f32) {
    let n = out.len();
    let (wl, wr, wu, wd, f) = (&w[0][..n], &w[1][..n], &w[2][..n], &w[3][..n], &free[..n]);
    for j in 0..n {
        let d = diagonal(wl[j], wr[j], wu[j], wd[j], s);
        out[j] = if f[j] > 0.0 && d > 0.0 { 1.0 / d } else { 0.0 };
    }
}

/// `b` plus the values of the fixed neighbours (masks: not outside but not free), on free cells.
fn fixed_couplings(
    out: &mut [f32],
    b: &[f32],
    free: &[f32],
    w: [&[f32]; 4],
    x: [&[f32]; 4],
    f: [&[f32]; 4],
    nout: [&[f32]; 4],
) {
    let n = out.len();
    let (b, fm) = (&b[..n], &free[..n]);
    let w = w.map(|v| &v[..n]);
    let x = x.map(|v| &v[..n]);
    let f = f.map(|v| &v[..n]);
    let no = nout.map(|v| &v[..n]);
    let sel = |nn: f32, ff: f32, v: f32| if nn - ff > 0.0 { v } else { 0.0 };
    for j in 0..n {
        let v = b[j]
            + w[0][j] * sel(no[0][j], f[0][j], x[0][j])
            + w[1][j] * sel(no[1][j], f[1][j], x[1][j])
            + w[2][j] * sel(no[2][j], f[2][j], x[2][j])
            + w[3][j] * sel(no[3][j], f[3][j], x[3][j]);
        out[j] = if fm[j] > 0.0 { v } else { 0.0 };
    }
}

/// out = a · b · c · d · e.
fn product5(out: &mut [f32], v: [&[f32]; 5]) {
    let n = out.len();
    let v = v.map(|a| &a[..n]);
    for j in 0..n {
        out[j] = v[0][j] * v[1][j] * v[2][j] * v[3][j] * v[4][j];
    }
}

/// Applies the operator of the module documentation to `x` (on free cells; 0 elsewhere), for tests and
/// for callers that want to check a solution.
pub fn apply_operator(width: usize, height: usize, kind: &[CellKind], screening: f32, x: &[f32]) -> Vec<f64> {
    let mut out = vec![0.0; width * height];
    for y in 0..height {
        for xx in 0..width {
            let i = y * width + xx;
            if kind[i] != CellKind::Free {
                continue;
            }
            let mut acc = screening as f64 * x[i] as f64;
            let nbrs = [
                (xx > 0).then(|| i - 1),
                (xx + 1 < width).then(|| i + 1),
                (y > 0).then(|| i - width),
                (y + 1 < height).then(|| i + width),
            ];
            for q in nbrs.into_iter().flatten() {
                if kind[q] != CellKind::Outside {
                    acc += x[i] as f64 - x[q] as f64;
                }
            }
            out[i] = acc;
        }
    }
    out
}
