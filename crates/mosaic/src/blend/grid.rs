//! The output raster's grid: pixel indices to {W}, and its coarser copies for the global solve.

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// The output raster: `width × height` pixels and the affine map from a pixel centre's indices to {W}.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MosaicGrid {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `[north, east] = pixel_to_world · [col, row, 1]` for the centre of pixel (col, row), metres.
    pub pixel_to_world: [[f64; 3]; 2],
}

impl MosaicGrid {
    /// A grid whose rows run along {W}'s east axis and columns along south; the top-left pixel's
    /// corner is at (`north_max`, `east_min`).
    pub fn north_up(north_max: f64, east_min: f64, pixel_m: f64, width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            pixel_to_world: [
                [0.0, -pixel_m, north_max - 0.5 * pixel_m],
                [pixel_m, 0.0, east_min + 0.5 * pixel_m],
            ],
        }
    }

    /// {W} (north, east) of the centre of pixel (col, row); fractional indices allowed.
    pub fn world(&self, col: f64, row: f64) -> (f64, f64) {
        let m = &self.pixel_to_world;
        (
            m[0][0] * col + m[0][1] * row + m[0][2],
            m[1][0] * col + m[1][1] * row + m[1][2],
        )
    }

    pub(super) fn matrix(&self) -> Matrix3<f64> {
        let m = &self.pixel_to_world;
        Matrix3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], 0.0, 0.0, 1.0,
        )
    }

    /// The grid coarser by `factor`: its pixel (C, R) covers fine pixels `C·f .. C·f + f`.
    pub fn coarsened(&self, factor: usize) -> Self {
        let f = factor as f64;
        let o = (f - 1.0) / 2.0;
        let m = &self.pixel_to_world;
        let row = |r: [f64; 3]| [r[0] * f, r[1] * f, r[0] * o + r[1] * o + r[2]];
        Self {
            width: self.width.div_ceil(factor),
            height: self.height.div_ceil(factor),
            pixel_to_world: [row(m[0]), row(m[1])],
        }
    }
}
