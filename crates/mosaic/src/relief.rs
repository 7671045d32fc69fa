//! The bottom's relief as a height map in {W}, for ortho-rectification: every mosaic pixel (north, east)
//! takes its depth from the map and is projected into the camera that saw it ([`crate::blend`]), instead
//! of every image being laid on one plane, whose parallax over rocks as tall as the altitude no planar
//! placement can remove.
//!
//! Key decisions:
//! - A regular north/east grid of depths (NED down, m, f32) with bilinear interpolation: the same model the
//!   simulator ray-casts (so the true bottom is represented exactly on its own nodes), cheap enough to
//!   evaluate once per mosaic pixel.
//! - [`HeightMap::from_points`] grids sparse 3D points (the bundle adjustment's tie points) robustly: a
//!   point is rejected when it is far from the median of its neighbourhood's cell medians (further than
//!   [`HeightMapConfig::outlier_k`] robust deviations of that neighbourhood, and at least
//!   [`HeightMapConfig::outlier_min_m`]); each cell then takes the median of its surviving points, and the
//!   cells without one are filled by membrane (Laplace) inpainting — the harmonic surface through the known
//!   cells, solved with [`crate::poisson`]'s multigrid — which is smooth, has no overshoot (maximum
//!   principle: a hole never gets deeper or shallower than its rim) and costs a few V-cycles.
//!
//! **Cell size vs point density.** Choose the cell about the points' spacing (`sqrt(area / points)`), at
//! most 1.5× it: most cells then hold one point or more, the membrane only bridges small holes, and relief
//! finer than two cells is what is lost. The parallax of a depth error δ at a ground distance r from the
//! nadir of a camera at altitude h is δ·r/h, so for the ortho-mosaic's error to stay under a mosaic pixel
//! p the map must be good to about p·h/r (0.7 mm px, h = 0.45 m, r ≈ 0.2 m near where the blend takes an
//! image: ~1.5 mm where the relief is smooth, which the median of a few points' noise gives; at a rock's
//! edge the cell's smoothing is the error). Finer cells than the spacing only make holes for the membrane;
//! coarser ones round the rocks off.
//!
//! Use: grid the bundle adjustment's tie points (`[north, east, down]` in {W}) with
//! `HeightMap::from_points(&points, &HeightMapConfig { cell_m, ..Default::default() })`, give every
//! placement its [`crate::PlacedCamera`], and pass `relief: Some(&map)` in
//! [`crate::output::ProductInputs`] (or [`crate::blend::BlendInputs`]). `benches/geometry_floor.rs`
//! (`--plane dem-truth|dem-sparse`) measures what the demo dive's ortho-mosaic gets from a true and from a
//! sparse, noisy map.

use crate::poisson::{CellKind, PoissonConfig, PoissonSolver};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// What makes a height map unusable.
#[derive(Debug, Error, PartialEq)]
pub enum ReliefError {
    /// The grid's description is inconsistent (sizes, cell, origin).
    #[error("height map: {0}")]
    BadGrid(String),
    /// No usable point to grid.
    #[error("height map from points: {0}")]
    BadPoints(String),
    /// The hole filling's solver refused the problem (a bug if it happens).
    #[error("height map hole filling: {0}")]
    Fill(String),
}

/// A grid's nodes: node (col, row) at north = `north0 + row · cell`, east = `east0 + col · cell`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lattice {
    pub north0: f64,
    pub east0: f64,
    pub cell: f64,
    pub cols: usize,
    pub rows: usize,
}

/// Bottom depth on a regular north/east grid in {W}.
///
/// Node (col, row) is at north = `north0_m + row · cell_m`, east = `east0_m + col · cell_m`; depths are
/// NED down, m; NaN is unknown.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightMap {
    north0_m: f64,
    east0_m: f64,
    cell_m: f64,
    cols: usize,
    rows: usize,
    depth: Vec<f32>,
    min_m: f64,
    max_m: f64,
    /// Per node, whether [`Self::supports`] trusts it (all, for a map given whole).
    trusted: Vec<bool>,
    /// Per node, whether it was measured rather than filled (all, for a map given whole).
    measured: Vec<bool>,
}

impl HeightMap {
    /// A map from its nodes (row-major: `depth[row · cols + col]`); NaN nodes are unknown.
    pub fn new(
        north0_m: f64,
        east0_m: f64,
        cell_m: f64,
        cols: usize,
        rows: usize,
        depth: Vec<f32>,
    ) -> Result<Self, ReliefError> {
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(ReliefError::BadGrid(format!(
                "cell_m must be a positive number of metres, got {cell_m}"
            )));
        }
        if !(north0_m.is_finite() && east0_m.is_finite()) {
            return Err(ReliefError::BadGrid(format!(
                "origin ({north0_m}, {east0_m}) is not finite"
            )));
        }
        if cols < 2 || rows < 2 || depth.len() != cols * rows {
            return Err(ReliefError::BadGrid(format!(
                "{cols} × {rows} nodes (at least 2 × 2) with {} depths",
                depth.len()
            )));
        }
        if depth.iter().any(|d| d.is_infinite()) {
            return Err(ReliefError::BadGrid("an infinite depth (unknown is NaN)".into()));
        }
        let (mut min_m, mut max_m) = (f64::INFINITY, f64::NEG_INFINITY);
        for &d in depth.iter().filter(|d| d.is_finite()) {
            min_m = min_m.min(d as f64);
            max_m = max_m.max(d as f64);
        }
        if !min_m.is_finite() {
            return Err(ReliefError::BadGrid("every node is unknown".into()));
        }
        Ok(Self {
            north0_m,
            east0_m,
            cell_m,
            cols,
            rows,
            trusted: vec![true; depth.len()],
            measured: vec![true; depth.len()],
            depth,
            min_m,
            max_m,
        })
    }

    /// A map sampling `depth(north, east)` on its nodes.
    pub fn from_fn(
        north0_m: f64,
        east0_m: f64,
        cell_m: f64,
        cols: usize,
        rows: usize,
        depth: impl Fn(f64, f64) -> f64,
    ) -> Result<Self, ReliefError> {
        let d = (0..rows * cols)
            .map(|k| {
                let (r, c) = (k / cols, k % cols);
                depth(north0_m + r as f64 * cell_m, east0_m + c as f64 * cell_m) as f32
            })
            .collect();
        Self::new(north0_m, east0_m, cell_m, cols, rows, d)
    }

    /// North, east of node (0, 0), m.
    pub fn origin(&self) -> (f64, f64) {
        (self.north0_m, self.east0_m)
    }

    /// Node spacing, m.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// Columns (along east) and rows (along north) of nodes.
    pub fn size(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// The nodes, row-major.
    pub fn nodes(&self) -> &[f32] {
        &self.depth
    }

    /// Per node (row-major), whether it was measured (took points) rather than filled.
    pub fn measured(&self) -> &[bool] {
        &self.measured
    }

    /// Per node (row-major), whether [`Self::supports`] trusts it.
    pub fn trusted(&self) -> &[bool] {
        &self.trusted
    }

    /// The grid's nodes.
    pub(crate) fn lattice(&self) -> Lattice {
        Lattice {
            north0: self.north0_m,
            east0: self.east0_m,
            cell: self.cell_m,
            cols: self.cols,
            rows: self.rows,
        }
    }

    /// Row-major indices of the nodes within `radius` nodes of node `k` (a square window clipped to the
    /// grid), `k` itself included.
    pub(crate) fn window(&self, k: usize, radius: usize) -> impl Iterator<Item = usize> + use<> {
        let (cols, rows) = (self.cols, self.rows);
        let (r, c) = (k / cols, k % cols);
        let (r0, r1) = (r.saturating_sub(radius), (r + radius).min(rows - 1));
        let (c0, c1) = (c.saturating_sub(radius), (c + radius).min(cols - 1));
        (r0..=r1).flat_map(move |rr| (c0..=c1).map(move |cc| rr * cols + cc))
    }

    /// Untrusts every 8-connected patch of trusted nodes with fewer than `min_nodes` nodes.
    fn drop_islands(&mut self, min_nodes: usize) {
        let mut seen = vec![false; self.trusted.len()];
        for start in 0..self.trusted.len() {
            if !self.trusted[start] || seen[start] {
                continue;
            }
            seen[start] = true;
            let mut patch = vec![start];
            let mut i = 0;
            while i < patch.len() {
                for j in self.window(patch[i], 1) {
                    if self.trusted[j] && !seen[j] {
                        seen[j] = true;
                        patch.push(j);
                    }
                }
                i += 1;
            }
            if patch.len() < min_nodes {
                for k in patch {
                    self.trusted[k] = false;
                }
            }
        }
    }

    /// The node nearest (north, east), row-major, or None beyond the grid.
    #[inline]
    pub fn nearest_node(&self, north: f64, east: f64) -> Option<usize> {
        let gr = ((north - self.north0_m) / self.cell_m).round();
        let gc = ((east - self.east0_m) / self.cell_m).round();
        (gr >= 0.0 && gc >= 0.0 && gr < self.rows as f64 && gc < self.cols as f64)
            .then(|| gr as usize * self.cols + gc as usize)
    }

    /// Whether the map is measured near (north, east): its nearest node lies within
    /// [`HeightMapConfig::max_gap_m`] of a node that took tie points, or in a hole that such nodes
    /// enclose (always, for a map given whole). Inside a hole the membrane interpolates its rim; beyond
    /// the points' outer edge it only extrapolates, and a view far from its nadir draws the bottom there
    /// centimetres to decimetres off (on the demo dive, 3–10 cm beyond 3 cm from the nearest tie point).
    #[inline]
    pub fn supports(&self, north: f64, east: f64) -> bool {
        self.nearest_node(north, east).is_some_and(|k| self.trusted[k])
    }

    /// (shallowest, deepest) known depth, m.
    pub fn depth_range(&self) -> (f64, f64) {
        (self.min_m, self.max_m)
    }

    /// Bilinear depth at (north, east), m: NaN beyond half a cell outside the nodes or where a node it
    /// needs is unknown.
    #[inline]
    pub fn depth_at(&self, north: f64, east: f64) -> f64 {
        let gr = (north - self.north0_m) / self.cell_m;
        let gc = (east - self.east0_m) / self.cell_m;
        let (rmax, cmax) = ((self.rows - 1) as f64, (self.cols - 1) as f64);
        // The comparisons are false for NaN too.
        if !(gr >= -0.5 && gr <= rmax + 0.5 && gc >= -0.5 && gc <= cmax + 0.5) {
            return f64::NAN;
        }
        let (gr, gc) = (gr.clamp(0.0, rmax), gc.clamp(0.0, cmax));
        let (r0, c0) = ((gr as usize).min(self.rows - 2), (gc as usize).min(self.cols - 2));
        let (fr, fc) = (gr - r0 as f64, gc - c0 as f64);
        let k = r0 * self.cols + c0;
        let d = &self.depth;
        let (a, b, c, e) = (
            d[k] as f64,
            d[k + 1] as f64,
            d[k + self.cols] as f64,
            d[k + self.cols + 1] as f64,
        );
        let south = a + fc * (b - a);
        let north = c + fc * (e - c);
        south + fr * (north - south)
    }
}

/// How [`HeightMap::from_points`] grids points; TOML section `[relief]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HeightMapConfig {
    /// Node spacing, m: about the points' spacing (module documentation).
    pub cell_m: f64,
    /// Margin of the grid beyond the points' extent, m (filled smoothly from the nearest points): cover the
    /// parts of the images no tie point reaches.
    pub margin_m: f64,
    /// Radius of the neighbourhood a point is judged against, cells.
    pub outlier_radius_cells: usize,
    /// A cell's points are rejected when fewer than this many other measured cells lie in that
    /// neighbourhood: nothing can tell a lone false match from the bottom.
    pub min_neighbours: usize,
    /// A point further from its neighbourhood's median than this many robust deviations (1.4826 · MAD of
    /// the neighbourhood's cell medians) is an outlier …
    pub outlier_k: f64,
    /// … and at least this far, m (so that a flat, noise-free neighbourhood does not reject its noise):
    /// about three times the points' own noise.
    pub outlier_min_m: f64,
    /// How far from the nearest measured node the map is trusted, m ([`HeightMap::supports`]): the
    /// ortho-mosaic leaves the bottom beyond it uncovered rather than draw it off by the membrane's
    /// error times the view's obliquity. About the points' spacing plus a cell.
    pub max_gap_m: f64,
    /// A trusted patch of the map smaller than this, m², that no trusted node links to the rest
    /// (8-connected) is not trusted: a few tie points alone in a hole neither they nor the sweep could
    /// measure, with no neighbour to check them against. On the 150 s `mequinenza` survey such islands
    /// sat on a boulder top clipped white, 10–18 cm off the true bottom, and the mosaic drew clipped white
    /// in them 250–320 px off. 0 keeps them.
    pub min_island_m2: f64,
    /// [`HeightMap::from_tie_points`] keeps a tie point that only two images see when its reprojection
    /// error is at most this, px. Two rays always meet somewhere: a false match along the epipolar line
    /// reprojects as well as a true one, so its error is the only check it gets (on the demo dive 4 % of
    /// the two-view points are 2 cm or more off the true bottom, against 0.1–0.3 % of those seen three
    /// times or more; their median error is 0.81 px against 0.13 px for the good ones).
    pub two_view_max_rms_px: f64,
    /// The photometric refinement of the map ([`crate::sweep`]), `[relief.sweep]`.
    pub sweep: crate::sweep::SweepConfig,
}

impl Default for HeightMapConfig {
    fn default() -> Self {
        Self {
            cell_m: 0.02,
            margin_m: 0.3,
            outlier_radius_cells: 2,
            min_neighbours: 2,
            outlier_k: 4.0,
            outlier_min_m: 0.006,
            max_gap_m: 0.025,
            min_island_m2: 0.01,
            two_view_max_rms_px: 0.3,
            sweep: crate::sweep::SweepConfig::default(),
        }
    }
}

/// What [`HeightMap::from_points`] did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeightMapStats {
    /// Finite points given.
    pub points: usize,
    /// Points rejected as outliers.
    pub rejected: usize,
    /// Cells that took the median of their points.
    pub cells_measured: usize,
    /// Cells filled by the membrane.
    pub cells_filled: usize,
    /// Multigrid cycles of the fill.
    pub fill_cycles: usize,
}

/// The median of `v` (reordered), the mean of the middle two for an even count; `v` not empty.
pub(crate) fn median(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    let (_, &mut m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    if v.len() % 2 == 1 {
        m
    } else {
        let lo = v[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + m)
    }
}

/// The value at the origin of a surface fitted to `pts` ([x, y, value]) and the outlier bound about it:
/// the median's level first, then a least-squares quadric (a plane with fewer than 12 points) through the
/// points within 3 robust deviations of the median (so that a slope or a bump does not make its own points
/// outliers), its residuals' robust deviation setting the bound.
fn robust_plane(pts: &[[f64; 3]], scratch: &mut Vec<f64>, config: &HeightMapConfig) -> (f64, f64) {
    let bound = |mad: f64| (config.outlier_k * 1.4826 * mad).max(config.outlier_min_m);
    scratch.clear();
    scratch.extend(pts.iter().map(|p| p[2]));
    let centre = median(scratch);
    for v in scratch.iter_mut() {
        *v = (*v - centre).abs();
    }
    let mad = median(scratch);
    if pts.len() < 6 {
        return (centre, bound(mad));
    }
    let keep = (3.0 * 1.4826 * mad).max(config.outlier_min_m);
    let terms = if pts.len() >= 12 { 6 } else { 3 };
    let basis = |x: f64, y: f64| [1.0, x, y, x * x, x * y, y * y];
    // Normal equations of v = Σ a_i basis_i(x, y) over the kept points.
    let mut m = nalgebra::DMatrix::<f64>::zeros(terms, terms);
    let mut rhs = nalgebra::DVector::<f64>::zeros(terms);
    for p in pts.iter().filter(|p| (p[2] - centre).abs() <= keep) {
        let b = basis(p[0], p[1]);
        for i in 0..terms {
            rhs[i] += b[i] * (p[2] - centre);
            for j in 0..terms {
                m[(i, j)] += b[i] * b[j];
            }
        }
    }
    let Some(sol) = m.lu().solve(&rhs) else {
        return (centre, bound(mad));
    };
    let fit = |x: f64, y: f64| {
        let b = basis(x, y);
        (0..terms).map(|i| sol[i] * b[i]).sum::<f64>()
    };
    scratch.clear();
    scratch.extend(pts.iter().map(|p| (p[2] - centre - fit(p[0], p[1])).abs()));
    let mad_fit = median(scratch);
    (centre + sol[0], bound(mad_fit))
}

/// Distance of every node to the nearest node flagged in `from`, m: the two-pass chamfer transform
/// with steps 1 and √2 (Borgefors 1986), within 8 % of the Euclidean distance, which is all a trust
/// radius needs (written here: a few lines, no crate of ours has it).
fn gap_distances(from: &[bool], cols: usize, rows: usize, cell: f64) -> Vec<f32> {
    let diag = std::f32::consts::SQRT_2;
    let mut d: Vec<f32> = from
        .iter()
        .map(|&f| if f { 0.0 } else { f32::INFINITY })
        .collect();
    for r in 0..rows {
        for c in 0..cols {
            let k = r * cols + c;
            let mut v = d[k];
            if c > 0 {
                v = v.min(d[k - 1] + 1.0);
            }
            if r > 0 {
                v = v.min(d[k - cols] + 1.0);
                if c > 0 {
                    v = v.min(d[k - cols - 1] + diag);
                }
                if c + 1 < cols {
                    v = v.min(d[k - cols + 1] + diag);
                }
            }
            d[k] = v;
        }
    }
    for r in (0..rows).rev() {
        for c in (0..cols).rev() {
            let k = r * cols + c;
            let mut v = d[k];
            if c + 1 < cols {
                v = v.min(d[k + 1] + 1.0);
            }
            if r + 1 < rows {
                v = v.min(d[k + cols] + 1.0);
                if c + 1 < cols {
                    v = v.min(d[k + cols + 1] + diag);
                }
                if c > 0 {
                    v = v.min(d[k + cols - 1] + diag);
                }
            }
            d[k] = v;
        }
    }
    d.iter().map(|v| v * cell as f32).collect()
}

/// The nodes within `max_gap_m` of a measured node, and those beyond it that the near ones enclose (not
/// reached from the grid's border through far nodes: a 4-connected flood fill).
fn trusted_nodes(gap_m: &[f32], cols: usize, rows: usize, max_gap_m: f64) -> Vec<bool> {
    let far = |k: usize| gap_m[k] as f64 > max_gap_m;
    let mut outside = vec![false; gap_m.len()];
    let mut stack: Vec<usize> = (0..gap_m.len())
        .filter(|&k| {
            let (r, c) = (k / cols, k % cols);
            (r == 0 || c == 0 || r + 1 == rows || c + 1 == cols) && far(k)
        })
        .collect();
    for &k in &stack {
        outside[k] = true;
    }
    while let Some(k) = stack.pop() {
        let (r, c) = (k / cols, k % cols);
        let mut visit = |j: usize| {
            if !outside[j] && far(j) {
                outside[j] = true;
                stack.push(j);
            }
        };
        if c > 0 {
            visit(k - 1);
        }
        if c + 1 < cols {
            visit(k + 1);
        }
        if r > 0 {
            visit(k - cols);
        }
        if r + 1 < rows {
            visit(k + cols);
        }
    }
    outside.iter().map(|o| !o).collect()
}

impl HeightMap {
    /// A map from its measured cells (row-major, NaN where unmeasured, at least one measured): the
    /// others filled by the membrane, trusted within `max_gap_m` of a measured one or in a hole they
    /// enclose, unless `distrust` (row-major, or empty) says otherwise for the latter, and not in a
    /// trusted patch smaller than `min_island_m2` ([`HeightMapConfig::min_island_m2`]). Returns the map,
    /// the cells filled and the fill's multigrid cycles.
    pub(crate) fn from_cells(
        lattice: Lattice,
        med: &[f64],
        max_gap_m: f64,
        min_island_m2: f64,
        distrust: &[bool],
    ) -> Result<(Self, usize, usize), ReliefError> {
        let Lattice {
            north0,
            east0,
            cell,
            cols,
            rows,
        } = lattice;
        let cells_measured = med.iter().filter(|v| !v.is_nan()).count();
        // Membrane fill, about the measured cells' median so that f32 keeps sub-micrometre steps.
        let mut known: Vec<f64> = med.iter().copied().filter(|v| !v.is_nan()).collect();
        let reference = median(&mut known);
        let kind: Vec<CellKind> = med
            .iter()
            .map(|v| {
                if v.is_nan() {
                    CellKind::Free
                } else {
                    CellKind::Fixed
                }
            })
            .collect();
        let mut x: Vec<f32> = med
            .iter()
            .map(|&v| if v.is_nan() { 0.0 } else { (v - reference) as f32 })
            .collect();
        let cells_filled = rows * cols - cells_measured;
        let mut fill_cycles = 0;
        if cells_filled > 0 {
            let solver = PoissonSolver::new(PoissonConfig {
                tolerance: 1e-6,
                max_cycles: 200,
                ..PoissonConfig::default()
            });
            let rhs = vec![0.0f32; rows * cols];
            let st = solver
                .solve(cols, rows, &kind, &rhs, 0.0, &mut x)
                .map_err(|e| ReliefError::Fill(e.to_string()))?;
            fill_cycles = st.cycles;
        }
        let depth = x.iter().map(|&v| (v as f64 + reference) as f32).collect();
        let mut map = Self::new(north0, east0, cell, cols, rows, depth)?;
        let measured: Vec<bool> = kind.iter().map(|k| *k == CellKind::Fixed).collect();
        let gap = gap_distances(&measured, cols, rows, cell);
        map.trusted = trusted_nodes(&gap, cols, rows, max_gap_m);
        for (k, _) in distrust
            .iter()
            .enumerate()
            .filter(|&(k, &d)| d && gap[k] as f64 > max_gap_m)
        {
            map.trusted[k] = false;
        }
        let min_nodes = (min_island_m2 / (cell * cell)).ceil();
        if min_nodes > 1.0 {
            map.drop_islands(min_nodes.min(1e9) as usize);
        }
        map.measured = measured;
        Ok((map, cells_filled, fill_cycles))
    }

    /// Grids the bundle adjustment's tie points ([`Self::from_points`]), those seen by two images only
    /// when they reproject within [`HeightMapConfig::two_view_max_rms_px`].
    pub fn from_tie_points(
        ties: &[crate::bundle::TiePoint],
        config: &HeightMapConfig,
    ) -> Result<(Self, HeightMapStats), ReliefError> {
        let pts: Vec<[f64; 3]> = ties
            .iter()
            .filter(|t| t.views >= 3 || t.rms_px as f64 <= config.two_view_max_rms_px)
            .map(|t| t.position)
            .collect();
        Self::from_points(&pts, config)
    }

    /// Grids sparse points `[north, east, down]` (m, {W}) as the module documentation says: the grid
    /// covers their extent plus `config.margin_m`; non-finite points are ignored.
    pub fn from_points(
        points: &[[f64; 3]],
        config: &HeightMapConfig,
    ) -> Result<(Self, HeightMapStats), ReliefError> {
        let cell = config.cell_m;
        if !(cell.is_finite() && cell > 0.0) {
            return Err(ReliefError::BadPoints(format!(
                "relief.cell_m must be a positive number of metres, got {cell}"
            )));
        }
        if !(config.margin_m.is_finite() && config.margin_m >= 0.0) {
            return Err(ReliefError::BadPoints(format!(
                "relief.margin_m must be a non-negative number of metres, got {}",
                config.margin_m
            )));
        }
        if !(config.outlier_k.is_finite() && config.outlier_k > 0.0 && config.outlier_min_m >= 0.0) {
            return Err(ReliefError::BadPoints(format!(
                "relief.outlier_k ({}) must be positive and relief.outlier_min_m ({}) non-negative",
                config.outlier_k, config.outlier_min_m
            )));
        }
        if config.min_island_m2.is_nan() || config.min_island_m2 < 0.0 {
            return Err(ReliefError::BadPoints(format!(
                "relief.min_island_m2 must be a non-negative area in m² (0: keep every patch), got {}",
                config.min_island_m2
            )));
        }
        if config.max_gap_m.is_nan() || config.max_gap_m < 0.0 {
            return Err(ReliefError::BadPoints(format!(
                "relief.max_gap_m must be a non-negative number of metres (inf: trust the whole map), got {}",
                config.max_gap_m
            )));
        }
        let pts: Vec<[f64; 3]> = points
            .iter()
            .copied()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
        if pts.is_empty() {
            return Err(ReliefError::BadPoints("no finite point".into()));
        }
        let (mut n0, mut n1, mut e0, mut e1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in &pts {
            (n0, n1, e0, e1) = (n0.min(p[0]), n1.max(p[0]), e0.min(p[1]), e1.max(p[1]));
        }
        let m = config.margin_m;
        let north0 = ((n0 - m) / cell).floor() * cell;
        let east0 = ((e0 - m) / cell).floor() * cell;
        let rows = (((n1 + m - north0) / cell).ceil() as usize + 1).max(2);
        let cols = (((e1 + m - east0) / cell).ceil() as usize + 1).max(2);
        // About 40 bytes a cell while gridding.
        if (rows as u64) * (cols as u64) > 50_000_000 {
            return Err(ReliefError::BadPoints(format!(
                "{cols} × {rows} cells of {cell} m: the points spread too far for that cell"
            )));
        }
        // Each point belongs to its nearest node's cell.
        let cell_of = |p: &[f64; 3]| {
            let r = (((p[0] - north0) / cell).round() as usize).min(rows - 1);
            let c = (((p[1] - east0) / cell).round() as usize).min(cols - 1);
            r * cols + c
        };
        let mut order: Vec<(usize, f64)> = pts.iter().map(|p| (cell_of(p), p[2])).collect();
        order.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        // Cell medians of all points.
        let cell_medians = |pts: &[(usize, f64)]| {
            let mut med = vec![f64::NAN; rows * cols];
            let mut i = 0;
            while i < pts.len() {
                let k = pts[i].0;
                let j = i + pts[i..].partition_point(|q| q.0 == k);
                let v = &pts[i..j];
                let mid = v.len() / 2;
                med[k] = if v.len() % 2 == 1 {
                    v[mid].1
                } else {
                    0.5 * (v[mid - 1].1 + v[mid].1)
                };
                i = j;
            }
            med
        };
        let med0 = cell_medians(&order);
        // The neighbourhood's robust plane at the cell and its robust deviation, per measured cell.
        let rad = config.outlier_radius_cells as isize;
        let mut bound = vec![(f64::NAN, f64::NAN); rows * cols];
        let mut nb: Vec<[f64; 3]> = Vec::new();
        let mut scratch = Vec::new();
        for (k, b) in bound.iter_mut().enumerate() {
            if med0[k].is_nan() {
                continue;
            }
            let (r, c) = ((k / cols) as isize, (k % cols) as isize);
            nb.clear();
            for dr in -rad..=rad {
                for dc in -rad..=rad {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= rows as isize || cc >= cols as isize {
                        continue;
                    }
                    let v = med0[rr as usize * cols + cc as usize];
                    if !v.is_nan() {
                        nb.push([dr as f64, dc as f64, v]);
                    }
                }
            }
            // A cell too isolated to be judged against its neighbours is not believed: on the demo dive
            // such lone points (two views, a good reprojection) are the ones 0.3–0.6 m off the bottom.
            if nb.len() <= config.min_neighbours {
                continue;
            }
            *b = robust_plane(&nb, &mut scratch, config);
        }
        let kept: Vec<(usize, f64)> = order
            .iter()
            .copied()
            .filter(|&(k, d)| (d - bound[k].0).abs() <= bound[k].1)
            .collect();
        let rejected = order.len() - kept.len();
        let med = cell_medians(&kept);
        let cells_measured = med.iter().filter(|v| !v.is_nan()).count();
        if cells_measured == 0 {
            return Err(ReliefError::BadPoints(
                "every point was rejected as an outlier".into(),
            ));
        }
        let (map, cells_filled, fill_cycles) = Self::from_cells(
            Lattice {
                north0,
                east0,
                cell,
                cols,
                rows,
            },
            &med,
            config.max_gap_m,
            config.min_island_m2,
            &[],
        )?;
        Ok((
            map,
            HeightMapStats {
                points: pts.len(),
                rejected,
                cells_measured,
                cells_filled,
                fill_cycles,
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn bump(n: f64, e: f64) -> f64 {
        20.0 - 0.2 * (-((n - 0.5).powi(2) + (e + 0.3).powi(2)) / (2.0 * 0.15f64.powi(2))).exp() + 0.05 * n
    }

    #[test]
    fn bilinear_reproduces_a_plane_and_is_unknown_outside() {
        let m = HeightMap::from_fn(-1.0, 2.0, 0.1, 21, 11, |n, e| 10.0 + 0.3 * n - 0.2 * e).unwrap();
        for (n, e) in [(-0.95, 2.03), (-0.04, 3.77), (-1.0, 2.0), (0.0, 4.0)] {
            let want = 10.0 + 0.3 * n - 0.2 * e;
            assert!((m.depth_at(n, e) - want).abs() < 1e-5, "{n} {e}");
        }
        assert!(m.depth_at(-1.2, 2.5).is_nan() && m.depth_at(0.0, 4.2).is_nan());
        assert!(m.depth_at(f64::NAN, 2.5).is_nan());
        let (lo, hi) = m.depth_range();
        assert!((lo - (10.0 - 0.3 - 0.8)).abs() < 1e-5 && (hi - (10.0 - 0.4)).abs() < 1e-5);
        assert!(HeightMap::new(0.0, 0.0, 0.0, 2, 2, vec![0.0; 4]).is_err());
        assert!(HeightMap::new(0.0, 0.0, 1.0, 2, 2, vec![f32::NAN; 4]).is_err());
    }

    #[test]
    fn sparse_noisy_points_with_outliers_give_the_bump() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut pts = Vec::new();
        // Jittered 1.5 cm lattice over 1 × 1 m, 2 mm noise, 4 % gross outliers, a 20 × 20 cm gap.
        for i in 0..67 {
            for j in 0..67 {
                let n = i as f64 * 0.015 + rng.random_range(-0.006..0.006);
                let e = -0.8 + j as f64 * 0.015 + rng.random_range(-0.006..0.006);
                if (0.6..0.8).contains(&n) && (-0.6..-0.4).contains(&e) {
                    continue;
                }
                let noise = (rng.random::<f64>() - 0.5) * 2.0 * 0.002 * 3f64.sqrt();
                let mut d = bump(n, e) + noise;
                if rng.random::<f64>() < 0.04 {
                    d += rng.random_range(-0.3..0.3);
                }
                pts.push([n, e, d]);
            }
        }
        let (map, st) = HeightMap::from_points(&pts, &HeightMapConfig::default()).unwrap();
        assert!(st.rejected > pts.len() / 40, "{st:?}");
        assert!(st.cells_filled > 0 && st.cells_measured > 1000, "{st:?}");
        let (mut s2, mut worst, mut k) = (0.0f64, 0.0f64, 0);
        for i in 0..50 {
            for j in 0..50 {
                let (n, e) = (0.05 + i as f64 * 0.018, -0.75 + j as f64 * 0.018);
                let err = map.depth_at(n, e) - bump(n, e);
                s2 += err * err;
                // The gap is bridged by a membrane, which cannot know the bump's curvature there.
                let in_gap = (0.59..0.81).contains(&n) && (-0.61..-0.39).contains(&e);
                if in_gap {
                    assert!(err.abs() < 0.02, "gap {n} {e}: {err}");
                } else {
                    worst = worst.max(err.abs());
                }
                k += 1;
            }
        }
        // The map vouches for itself where points are and in the gap they enclose, not in the margin.
        assert!(map.supports(0.3, -0.2) && map.supports(0.7, -0.5) && map.supports(0.02, -0.78));
        assert!(!map.supports(-0.2, -0.5) && !map.supports(0.5, -1.1) && !map.supports(1.1, -0.5));
        // A gap open to the outside is not enclosed.
        let open: Vec<[f64; 3]> = pts
            .iter()
            .copied()
            .filter(|p| !(p[0] > 0.6 && p[1] > -0.6 && p[1] < -0.4))
            .collect();
        let (map_open, _) = HeightMap::from_points(&open, &HeightMapConfig::default()).unwrap();
        assert!(!map_open.supports(0.8, -0.5) && map_open.supports(0.8, -0.2));
        let whole = HeightMap::from_fn(0.0, 0.0, 0.1, 3, 3, |_, _| 1.0).unwrap();
        assert!(whole.supports(0.05, 0.19) && !whole.supports(0.5, 0.1));
        let rms = (s2 / k as f64).sqrt();
        // The bump's curvature over a 2 cm cell costs ~1 mm; the median of a few points' noise ~1 mm.
        assert!(rms < 0.002 && worst < 0.012, "rms {rms} worst {worst}");
        // Without the rejection the outliers show.
        let loose = HeightMapConfig {
            outlier_k: 1e9,
            outlier_min_m: 1e9,
            ..HeightMapConfig::default()
        };
        let (bad, st) = HeightMap::from_points(&pts, &loose).unwrap();
        assert_eq!(st.rejected, 0);
        let worst_bad = (0..2500)
            .map(|q| {
                let (n, e) = (0.05 + (q / 50) as f64 * 0.018, -0.75 + (q % 50) as f64 * 0.018);
                (bad.depth_at(n, e) - bump(n, e)).abs()
            })
            .fold(0.0, f64::max);
        assert!(worst_bad > 3.0 * worst, "{worst_bad} vs {worst}");
    }

    #[test]
    fn the_membrane_bridges_a_hole_without_overshoot() {
        // Points only on a ring: the inside is filled between the rim's depths.
        let mut pts = Vec::new();
        for k in 0..400 {
            let a = k as f64 * std::f64::consts::TAU / 400.0;
            pts.push([a.cos(), a.sin(), 5.0 + 0.1 * a.cos()]);
        }
        let cfg = HeightMapConfig {
            margin_m: 0.1,
            ..HeightMapConfig::default()
        };
        let (map, st) = HeightMap::from_points(&pts, &cfg).unwrap();
        assert!(st.cells_filled > st.cells_measured);
        // The harmonic function with these boundary values is 5 + 0.1·n inside the disc.
        for (n, e) in [(0.0, 0.0), (0.5, 0.2), (-0.4, -0.5)] {
            let d = map.depth_at(n, e);
            assert!((d - (5.0 + 0.1 * n)).abs() < 0.004, "{n} {e}: {d}");
        }
        let (lo, hi) = map.depth_range();
        assert!(lo >= 4.9 - 1e-6 && hi <= 5.1 + 1e-6);
        assert!(HeightMap::from_points(&[[f64::NAN, 0.0, 0.0]], &cfg).is_err());
    }

    #[test]
    fn a_small_patch_of_ties_alone_is_not_trusted() {
        // A 0.4 m square of ground ties, and 0.3 m beside it a 4 cm cluster 15 cm higher (a few ties on
        // a boulder's top): the cluster is measured, but alone.
        let mut pts = Vec::new();
        for i in 0..=40 {
            for j in 0..=40 {
                pts.push([i as f64 * 0.01, j as f64 * 0.01, 5.0]);
            }
        }
        for i in 0..=4 {
            for j in 0..=4 {
                pts.push([0.2 + i as f64 * 0.01, 0.7 + j as f64 * 0.01, 4.85]);
            }
        }
        let cfg = HeightMapConfig {
            margin_m: 0.1,
            ..HeightMapConfig::default()
        };
        let (map, _) = HeightMap::from_points(&pts, &cfg).unwrap();
        assert!(
            (map.depth_at(0.22, 0.72) - 4.85).abs() < 1e-3,
            "the cluster is gridded"
        );
        assert!(map.supports(0.2, 0.2) && !map.supports(0.22, 0.72));
        let keep = HeightMapConfig {
            min_island_m2: 0.0,
            ..cfg
        };
        let (map, _) = HeightMap::from_points(&pts, &keep).unwrap();
        assert!(map.supports(0.2, 0.2) && map.supports(0.22, 0.72));
    }

    #[test]
    fn two_view_ties_must_reproject_well_and_lone_points_are_not_believed() {
        let tie = |n: f64, e: f64, views: u32, rms_px: f32, down: f64| crate::bundle::TiePoint {
            position: [n, e, down],
            views,
            rms_px,
        };
        // A 15 × 15 lattice of good ties at 1.5 cm; a two-view tie 0.5 m too deep with a poor
        // reprojection among them; a lone tie 0.3 m off, 0.2 m away from the rest.
        let mut ties: Vec<_> = (0..225)
            .map(|k| {
                tie(
                    (k / 15) as f64 * 0.015,
                    (k % 15) as f64 * 0.015,
                    2 + (k % 3) as u32,
                    0.1,
                    10.0,
                )
            })
            .collect();
        ties.push(tie(0.1, 0.1, 2, 0.8, 10.5));
        ties.push(tie(0.45, 0.1, 2, 0.1, 10.3));
        let (map, st) = HeightMap::from_tie_points(&ties, &HeightMapConfig::default()).unwrap();
        assert_eq!(st.points, 226, "{st:?}");
        assert_eq!(st.rejected, 1, "{st:?}");
        assert!((map.depth_at(0.1, 0.1) - 10.0).abs() < 1e-6);
        assert!((map.depth_at(0.45, 0.1) - 10.0).abs() < 1e-3);
        assert!(map.supports(0.1, 0.1) && !map.supports(0.45, 0.1));
        let bad = HeightMapConfig {
            max_gap_m: -1.0,
            ..HeightMapConfig::default()
        };
        assert!(HeightMap::from_tie_points(&ties, &bad).is_err());
        let bad = HeightMapConfig {
            min_island_m2: f64::NAN,
            ..HeightMapConfig::default()
        };
        let err = HeightMap::from_tie_points(&ties, &bad).unwrap_err().to_string();
        assert!(err.contains("min_island_m2"), "{err}");
    }
}
