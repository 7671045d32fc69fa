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

use crate::surface::Lattice;
pub use crate::surface::{HeightMap, HeightMapConfig, ReliefError};
use serde::{Deserialize, Serialize};
use types::stats::median;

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

/// `scratch` holding `values` only.
fn scratch_of(scratch: &mut Vec<f64>, values: impl Iterator<Item = f64>) -> &mut Vec<f64> {
    scratch.clear();
    scratch.extend(values);
    scratch
}

/// The value at the origin of a surface fitted to `pts` ([x, y, value]) and the outlier bound about it:
/// the median's level first, then a least-squares quadric (a plane with fewer than 12 points) through the
/// points within 3 robust deviations of the median (so that a slope or a bump does not make its own points
/// outliers), its residuals' robust deviation setting the bound.
fn robust_plane(pts: &[[f64; 3]], scratch: &mut Vec<f64>, config: &HeightMapConfig) -> (f64, f64) {
    let bound = |mad: f64| (config.outlier_k * 1.4826 * mad).max(config.outlier_min_m);
    // No point, no judgement: a NaN bound rejects nothing it is compared with.
    let Some(centre) = median(scratch_of(scratch, pts.iter().map(|p| p[2]))) else {
        return (f64::NAN, f64::NAN);
    };
    for v in scratch.iter_mut() {
        *v = (*v - centre).abs();
    }
    let mad = median(scratch).unwrap_or(f64::NAN);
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
    let mad_fit = median(scratch_of(
        scratch,
        pts.iter().map(|p| (p[2] - centre - fit(p[0], p[1])).abs()),
    ))
    .unwrap_or(f64::NAN);
    (centre + sol[0], bound(mad_fit))
}

impl HeightMap {
    /// Grids the bundle adjustment's tie points ([`Self::from_points`]), those seen by two images only
    /// when they reproject within [`HeightMapConfig::two_view_max_rms_px`].
    pub fn from_tie_points(
        ties: &[crate::bundle::TiePoint],
        config: &HeightMapConfig,
    ) -> Result<(Self, HeightMapStats), ReliefError> {
        Self::from_tie_points_covering(ties, config, None)
    }

    /// [`Self::from_tie_points`] on a grid that also covers `cover` (north min, north max, east min,
    /// east max, m): the images' footprints, so that the bottom the tie points do not reach — a
    /// footprint's outer edge, a blank patch — still has a surface to be drawn on, the measured relief
    /// extended by the membrane.
    pub fn from_tie_points_covering(
        ties: &[crate::bundle::TiePoint],
        config: &HeightMapConfig,
        cover: Option<[f64; 4]>,
    ) -> Result<(Self, HeightMapStats), ReliefError> {
        let pts: Vec<[f64; 3]> = ties
            .iter()
            .filter(|t| t.views >= 3 || t.rms_px as f64 <= config.two_view_max_rms_px)
            .map(|t| t.position)
            .collect();
        Self::grid_points(&pts, config, cover)
    }

    /// Grids sparse points `[north, east, down]` (m, {W}) as the module documentation says: the grid
    /// covers their extent plus `config.margin_m`; non-finite points are ignored.
    pub fn from_points(
        points: &[[f64; 3]],
        config: &HeightMapConfig,
    ) -> Result<(Self, HeightMapStats), ReliefError> {
        Self::grid_points(points, config, None)
    }

    /// [`Self::from_points`], the grid also covering `cover` when given.
    fn grid_points(
        points: &[[f64; 3]],
        config: &HeightMapConfig,
        cover: Option<[f64; 4]>,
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
        if let Some([cn0, cn1, ce0, ce1]) = cover.filter(|c| c.iter().all(|v| v.is_finite())) {
            (n0, n1, e0, e1) = (n0.min(cn0), n1.max(cn1), e0.min(ce0), e1.max(ce1));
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
            // A cell too isolated to be judged against its neighbours is not believed: a lone false
            // match seen twice reprojects as well as a true one, and nothing else can tell them apart.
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
