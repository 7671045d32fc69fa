//! The bottom's relief as data: [`HeightMap`], depths on a regular north/east grid of {W} with the rule
//! of where they are trusted, and the parameters of the stages that build and refine it.
//!
//! Key decision: this module is a leaf. [`crate::relief`] grids tie points into a map, [`crate::sweep`]
//! refines one with the images and [`crate::blend`] ortho-rectifies through one; all three meet here and
//! none depends on another, so each can be run and tested alone. How a map is completed from the nodes
//! that were measured — the membrane fill of the holes and the trust radius about the measured nodes —
//! belongs to the map itself ([`fill`]): both builders end with it, so it is written once.

mod config;
mod fill;

pub use config::{HeightMapConfig, SweepConfig};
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
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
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
    /// Per node, its distance to the nearest measured node, m (0 for a map given whole).
    gap_m: Vec<f32>,
    /// Whether [`Self::draws`] keeps to the trusted nodes ([`HeightMapConfig::strict`]).
    strict: bool,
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
            gap_m: vec![0.0; depth.len()],
            strict: false,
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
    /// centimetres to decimetres off.
    #[inline]
    pub fn supports(&self, north: f64, east: f64) -> bool {
        self.nearest_node(north, east).is_some_and(|k| self.trusted[k])
    }

    /// The map drawing as [`HeightMapConfig::strict`] says.
    pub fn with_strict_drawing(mut self, strict: bool) -> Self {
        self.strict = strict;
        self
    }

    /// Whether the ortho-mosaic draws the bottom at (north, east): where the map is trusted
    /// ([`Self::supports`]) when the drawing is strict, else wherever the map has a depth.
    #[inline]
    pub fn draws(&self, north: f64, east: f64) -> bool {
        if self.strict {
            self.supports(north, east)
        } else {
            self.nearest_node(north, east)
                .is_some_and(|k| self.depth[k].is_finite())
        }
    }

    /// Distance from (north, east)'s nearest node to the nearest measured node, m: 0 on measured
    /// relief, NaN beyond the grid. How far the surface drawn there is a guess.
    #[inline]
    pub fn gap_at(&self, north: f64, east: f64) -> f64 {
        self.nearest_node(north, east)
            .map_or(f64::NAN, |k| f64::from(self.gap_m[k]))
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
