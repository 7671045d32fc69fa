//! Completing a height map from its measured nodes: the membrane (Laplace) fill of the others, solved
//! with [`crate::poisson`]'s multigrid, and the trust rule [`HeightMap::supports`] reads.
//!
//! Inside a hole the membrane interpolates its rim, smoothly and without overshoot (maximum principle);
//! beyond the measured nodes' outer edge it only extrapolates, so trust ends a gap's width from them.

use super::{HeightMap, Lattice, ReliefError};
use crate::poisson::{CellKind, PoissonConfig, PoissonSolver};
use types::stats::median;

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
        let Some(reference) = median(&mut known) else {
            return Err(ReliefError::BadGrid(
                "no measured cell to complete the map from".into(),
            ));
        };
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
        map.gap_m = gap;
        Ok((map, cells_filled, fill_cycles))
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
