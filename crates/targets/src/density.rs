//! Shells per square metre on a regular grid.

use serde::{Deserialize, Serialize};

/// Shells per square metre on a regular grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DensityMap {
    /// North of the grid's south-west corner, m.
    pub north0: f64,
    /// East of the grid's south-west corner, m.
    pub east0: f64,
    /// Cell size, m.
    pub cell_m: f64,
    /// Cells north.
    pub rows: usize,
    /// Cells east.
    pub cols: usize,
    /// Density per cell, shells/m², row 0 southmost.
    pub per_m2: Vec<f64>,
}

/// Counts `points` ([north, east], m) into cells of `cell_m` over their bounding box.
pub fn density(points: &[[f64; 2]], cell_m: f64) -> DensityMap {
    let (mut n0, mut e0, mut n1, mut e1) =
        (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in points {
        n0 = n0.min(p[0]);
        e0 = e0.min(p[1]);
        n1 = n1.max(p[0]);
        e1 = e1.max(p[1]);
    }
    if points.is_empty() {
        return DensityMap {
            north0: 0.0,
            east0: 0.0,
            cell_m,
            rows: 0,
            cols: 0,
            per_m2: vec![],
        };
    }
    let (n0, e0) = ((n0 / cell_m).floor() * cell_m, (e0 / cell_m).floor() * cell_m);
    let rows = (((n1 - n0) / cell_m).floor() as usize + 1).min(10_000);
    let cols = (((e1 - e0) / cell_m).floor() as usize + 1).min(10_000);
    let mut per_m2 = vec![0.0; rows * cols];
    for p in points {
        let r = (((p[0] - n0) / cell_m) as usize).min(rows - 1);
        let c = (((p[1] - e0) / cell_m) as usize).min(cols - 1);
        per_m2[r * cols + c] += 1.0 / (cell_m * cell_m);
    }
    DensityMap {
        north0: n0,
        east0: e0,
        cell_m,
        rows,
        cols,
        per_m2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_counts_per_square_metre() {
        let d = density(&[[0.1, 0.1], [0.2, 0.3], [1.5, 0.1]], 1.0);
        assert_eq!((d.rows, d.cols), (2, 1));
        assert_eq!(d.per_m2, vec![2.0, 1.0]);
    }
}
