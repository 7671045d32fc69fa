//! The normalised median test of particle-image velocimetry, which rejects the displacement vectors that
//! disagree with their grid neighbours.

use super::TruthCheckConfig;

/// The median of a non-empty `v` (NaN for none, which the callers never pass); `v` is reordered.
fn median(v: &mut [f64]) -> f64 {
    types::stats::median(v).unwrap_or(f64::NAN)
}

/// The outcome of [`median_test`], one entry per vector.
#[derive(Debug, Clone, PartialEq)]
pub struct MedianTest {
    /// The normalised residual of the vector's last test (the one that rejected it, for a rejected
    /// vector); `None` when it had too few measured neighbours to be tested.
    pub residual: Vec<Option<f64>>,
    /// Rejected as an outlier.
    pub rejected: Vec<bool>,
    /// Passes run (the last one rejected nothing).
    pub passes: usize,
}

/// The normalised median test of a displacement field (Westerweel & Scarano 2005, "Universal outlier
/// detection for PIV data", Exp. Fluids 39:1096): `cells[k]` is vector `k`'s (column, row) on the patch
/// grid, `d[k]` its displacement, px.
///
/// A vector's neighbours are the measured vectors among its 8 grid neighbours, or among the 24 of its
/// 5 × 5 block when fewer than `cfg.median_min_neighbours` of the 8 are measured; with fewer still it is not
/// tested, and kept. With `m` the neighbours' component-wise median and `r_m` the median of their distances
/// `|d_i − m|`, its normalised residual is `|d − m| / (r_m + ε)` (`ε` = `cfg.median_epsilon_px`), and it is
/// rejected above `cfg.median_threshold`. Lengths are Euclidean (the paper writes the test per component;
/// the length form does not depend on the axes). The test is repeated, up to `cfg.median_passes` passes in
/// all, on the vectors still kept, each against its kept neighbours only, until a pass rejects nothing:
/// two or three neighbouring false matches that slid the same way along one rock rim are each other's
/// majority in the first pass, not once their rejected neighbours are gone. More passes peel regions of
/// genuine but steeply varying error (the estimated mosaic's worst region loses patches at each pass),
/// hence the default of 2.
///
/// A false match differs from its neighbours and is rejected; an error shared by a region of patches (a
/// misplaced image covers some 6 × 8 of them) is its own neighbours' median and survives, but for the
/// region's corners, whose 8 neighbours are mostly outside it (and any region of fewer than about 3 × 3
/// patches). A smooth field's gradient widens `r_m`: remove the global similarity from `d` first.
pub fn median_test(cells: &[[i64; 2]], d: &[[f64; 2]], cfg: &TruthCheckConfig) -> MedianTest {
    let at: std::collections::HashMap<[i64; 2], usize> =
        cells.iter().enumerate().map(|(k, &c)| (c, k)).collect();
    let min_n = cfg.median_min_neighbours.max(1);
    let mut residual = vec![None; cells.len()];
    let mut rejected = vec![false; cells.len()];
    let mut passes = 0;
    loop {
        passes += 1;
        let kept_neighbours = |c: [i64; 2], reach: i64| -> Vec<usize> {
            let mut out = Vec::new();
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    if (dx, dy) != (0, 0)
                        && let Some(&k) = at.get(&[c[0] + dx, c[1] + dy])
                        && !rejected[k]
                    {
                        out.push(k);
                    }
                }
            }
            out
        };
        let tested: Vec<(usize, Option<f64>)> = (0..cells.len())
            .filter(|&k| !rejected[k])
            .map(|k| {
                let mut nb = kept_neighbours(cells[k], 1);
                if nb.len() < min_n {
                    nb = kept_neighbours(cells[k], 2);
                }
                if nb.len() < min_n {
                    return (k, None);
                }
                let mut xs: Vec<f64> = nb.iter().map(|&i| d[i][0]).collect();
                let mut ys: Vec<f64> = nb.iter().map(|&i| d[i][1]).collect();
                let m = [median(&mut xs), median(&mut ys)];
                let mut rs: Vec<f64> = nb
                    .iter()
                    .map(|&i| (d[i][0] - m[0]).hypot(d[i][1] - m[1]))
                    .collect();
                let rm = median(&mut rs);
                (
                    k,
                    Some((d[k][0] - m[0]).hypot(d[k][1] - m[1]) / (rm + cfg.median_epsilon_px)),
                )
            })
            .collect();
        let mut any = false;
        for (k, r) in tested {
            residual[k] = r;
            // A NaN residual (a NaN displacement) is rejected too.
            if r.is_some_and(|r| r > cfg.median_threshold || r.is_nan()) {
                rejected[k] = true;
                any = true;
            }
        }
        if !any || passes >= cfg.median_passes {
            break;
        }
    }
    MedianTest {
        residual,
        rejected,
        passes,
    }
}
