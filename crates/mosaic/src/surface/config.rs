//! The parameters of the relief stages, TOML sections `[relief]` and `[relief.sweep]`: here, beside the
//! map, because the gridding ([`crate::relief`]) and the sweep ([`crate::sweep`]) both read them.

use serde::{Deserialize, Serialize};

/// How [`HeightMap::from_points`](super::HeightMap::from_points) grids points; TOML section `[relief]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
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
    /// How far from the nearest measured node the map is trusted, m ([`HeightMap::supports`](super::HeightMap::supports)): the
    /// ortho-mosaic leaves the bottom beyond it uncovered rather than draw it off by the membrane's
    /// error times the view's obliquity. About the points' spacing plus a cell.
    pub max_gap_m: f64,
    /// Draw only where the map is trusted (within [`Self::max_gap_m`] of measured relief): the strict
    /// drawing, which leaves the bottom beyond uncovered. Off by default: a user expects every
    /// footprint drawn, so the bottom beyond the trust radius is drawn on the best surface known (the
    /// measured relief extended by the membrane), and the quality raster beside the mosaic says how
    /// far each pixel lies from measured relief.
    pub strict: bool,
    /// A trusted patch of the map smaller than this, m², that no trusted node links to the rest
    /// (8-connected) is not trusted: a few tie points alone in a hole neither they nor the sweep could
    /// measure, with no neighbour to check them against (a rock top clipped white by the lights is
    /// where they gather). 0 keeps them.
    pub min_island_m2: f64,
    /// [`HeightMap::from_tie_points`](super::HeightMap::from_tie_points) keeps a tie point that only two images see when its reprojection
    /// error is at most this, px. Two rays always meet somewhere: a false match along the epipolar line
    /// reprojects as well as a true one, so its error is the only check it gets.
    pub two_view_max_rms_px: f64,
    /// The photometric refinement of the map ([`crate::sweep`]), `[relief.sweep]`.
    pub sweep: SweepConfig,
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
            strict: false,
            min_island_m2: 0.01,
            two_view_max_rms_px: 0.3,
            sweep: SweepConfig::default(),
        }
    }
}

/// Parameters of the sweep; TOML section `[relief.sweep]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepConfig {
    /// Run the sweep (false: the tie points' map as it is).
    pub enabled: bool,
    /// The images are averaged over blocks of this many pixels a side first.
    pub image_scale: u32,
    /// Side of the bottom patch compared, m.
    pub patch_m: f64,
    /// Samples along each side of the patch.
    pub patch_samples: usize,
    /// Views compared per node, the reference included.
    pub max_views: usize,
    /// Least horizontal distance of another view's camera from the reference's, m.
    pub min_baseline_m: f64,
    /// How far above the map's depth the sweep looks, m.
    pub up_m: f64,
    /// How far below it, m.
    pub down_m: f64,
    /// Parallax of the most oblique view per coarse step, pixels of the averaged image.
    pub step_px: f64,
    /// Least mean correlation of the best depth.
    pub min_ncc: f64,
    /// Least standard deviation of the reference patch, grey levels.
    pub min_contrast: f64,
    /// Least margin of the best score over the best one more than two coarse steps away.
    pub min_margin: f64,
    /// A measured node keeps its depth when the sweep's is this close, m.
    pub agree_m: f64,
    /// Measured nodes whose 5 × 5 neighbourhood of measured nodes spans less depth than this are level
    /// ground the sweep skips, m.
    pub smooth_range_m: f64,
    /// A sweep depth further than this from its neighbours' median is dropped, m.
    pub max_median_dev_m: f64,
}

impl Default for SweepConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            image_scale: 2,
            patch_m: 0.024,
            patch_samples: 9,
            max_views: 4,
            min_baseline_m: 0.03,
            up_m: 0.3,
            down_m: 0.08,
            step_px: 2.0,
            min_ncc: 0.85,
            min_contrast: 2.0,
            min_margin: 0.05,
            agree_m: 0.006,
            smooth_range_m: 0.01,
            max_median_dev_m: 0.02,
        }
    }
}
