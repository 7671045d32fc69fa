//! Zebra-mussel counting on the mosaic (the Mequinenza question): dark shells of a known size range are
//! found as scale-space blobs, checked for contrast against their surroundings, scored against truth and
//! turned into a density map.
//!
//! Method: the mosaic is first divided by its local mean (lighting and albedo changes vanish, a shell
//! becomes a negative contrast spot), then the scale-normalised Laplacian of Gaussian σ²∇²G is evaluated
//! at scales σ = r/√2 for radii spanning the size range, where it peaks for a disk of radius r (Lindeberg).
//! Maxima over space and scale above a threshold, confirmed by the disk-versus-ring contrast, are targets.
//! Gaussians are three box passes (exact variance), so the cost per scale does not grow with σ.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of the detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetConfig {
    /// Smallest shell diameter, m (zebra mussels: 1–3 cm).
    pub min_diameter_m: f64,
    /// Largest shell diameter, m.
    pub max_diameter_m: f64,
    /// Smallest darkening of a shell against its surroundings, as a fraction of the local brightness.
    pub min_contrast: f64,
    /// Scales per doubling of the radius.
    pub scales_per_octave: usize,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            min_diameter_m: 0.01,
            max_diameter_m: 0.03,
            min_contrast: 0.2,
            scales_per_octave: 4,
        }
    }
}

/// A grey raster with its ground resolution; `valid` marks covered pixels (outside is ignored).
#[derive(Debug, Clone, Copy)]
pub struct Raster<'a> {
    /// Row-major intensities.
    pub data: &'a [f32],
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Covered pixels, or `None` when all are.
    pub valid: Option<&'a [bool]>,
    /// Ground sampling distance, m per pixel.
    pub metres_per_pixel: f64,
}

/// One detected shell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Column of the centre, pixels (sub-pixel).
    pub col: f64,
    /// Row of the centre, pixels (sub-pixel).
    pub row: f64,
    /// Estimated diameter, m.
    pub diameter_m: f64,
    /// Darkening against the surrounding ring, fraction of the local brightness.
    pub contrast: f64,
}

/// Separable box blur of half-width `h` (window 2h+1), with edge clamping, on a row-major image.
fn box_blur(src: &[f32], w: usize, h_img: usize, h: usize, dst: &mut [f32]) {
    let mut tmp = vec![0.0f32; src.len()];
    let norm = 1.0 / (2 * h + 1) as f32;
    tmp.par_chunks_mut(w)
        .zip(src.par_chunks(w))
        .for_each(|(out, row)| {
            let at = |i: isize| row[i.clamp(0, w as isize - 1) as usize];
            let mut acc: f32 = (-(h as isize)..=h as isize).map(at).sum();
            for (x, o) in out.iter_mut().enumerate() {
                *o = acc * norm;
                acc += at(x as isize + h as isize + 1) - at(x as isize - h as isize);
            }
        });
    // Columns: process in row-major order, sliding a window of rows.
    let at = |y: isize| y.clamp(0, h_img as isize - 1) as usize;
    let mut acc = vec![0.0f32; w];
    for dy in -(h as isize)..=h as isize {
        let r = &tmp[at(dy) * w..][..w];
        acc.iter_mut().zip(r).for_each(|(a, v)| *a += v);
    }
    for y in 0..h_img {
        let out = &mut dst[y * w..][..w];
        out.iter_mut().zip(&acc).for_each(|(o, a)| *o = a * norm);
        let add = &tmp[at(y as isize + h as isize + 1) * w..][..w];
        let sub = &tmp[at(y as isize - h as isize) * w..][..w];
        for x in 0..w {
            acc[x] += add[x] - sub[x];
        }
    }
}

/// Gaussian blur of standard deviation `sigma` px by three box passes whose variances add up to σ²
/// (Wells 1986): the widths are chosen around the ideal and the remainder taken by the last pass.
fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    let var = sigma * sigma;
    // A box of half-width k has variance ((2k+1)² − 1)/12 = k(k+1)/3.
    let mut remaining = var;
    let mut cur = src.to_vec();
    let mut next = vec![0.0f32; src.len()];
    for pass in (1..=3).rev() {
        let target = remaining / pass as f64;
        let k = ((0.25 + 3.0 * target).sqrt() - 0.5).round().max(0.0) as usize;
        let k = if pass == 1 {
            ((0.25 + 3.0 * remaining).sqrt() - 0.5).round().max(0.0) as usize
        } else {
            k
        };
        if k > 0 {
            box_blur(&cur, w, h, k, &mut next);
            std::mem::swap(&mut cur, &mut next);
        }
        remaining = (remaining - (k * (k + 1)) as f64 / 3.0).max(0.0);
    }
    cur
}

/// Finds dark shells in `raster`.
pub fn detect(raster: &Raster, cfg: &TargetConfig) -> Vec<Detection> {
    let (w, h) = (raster.width, raster.height);
    if w < 8 || h < 8 || raster.data.len() != w * h || raster.metres_per_pixel <= 0.0 {
        return Vec::new();
    }
    let valid = |i: usize| raster.valid.is_none_or(|v| v[i]);
    let r_min = cfg.min_diameter_m / 2.0 / raster.metres_per_pixel;
    let r_max = cfg.max_diameter_m / 2.0 / raster.metres_per_pixel;
    if r_min < 0.7 {
        return Vec::new(); // shells below ~1.5 px cannot be told from noise
    }
    // Local mean over a window several shells wide, counting covered pixels only.
    let mask: Vec<f32> = (0..w * h).map(|i| if valid(i) { 1.0 } else { 0.0 }).collect();
    let masked: Vec<f32> = raster.data.iter().zip(&mask).map(|(v, m)| v * m).collect();
    let sigma_bg = 3.0 * r_max;
    let num = gaussian_blur(&masked, w, h, sigma_bg);
    let den = gaussian_blur(&mask, w, h, sigma_bg);
    let contrast: Vec<f32> = (0..w * h)
        .map(|i| {
            if mask[i] > 0.0 && den[i] > 0.3 && num[i] > 1e-6 {
                raster.data[i] * den[i] / num[i] - 1.0
            } else {
                0.0
            }
        })
        .collect();

    let octaves = (r_max / r_min).log2().max(0.0);
    let n_scales = ((octaves * cfg.scales_per_octave as f64).ceil() as usize + 1).max(2);
    let radii: Vec<f64> = (0..n_scales + 2)
        .map(|k| r_min * 2f64.powf((k as f64 - 1.0) / cfg.scales_per_octave as f64))
        .collect();
    let responses: Vec<Vec<f32>> = radii
        .iter()
        .map(|&r| {
            let s = r / std::f64::consts::SQRT_2;
            let g = gaussian_blur(&contrast, w, h, s);
            let s2 = (s * s) as f32;
            let mut out = vec![0.0f32; w * h];
            out.par_chunks_mut(w)
                .enumerate()
                .skip(1)
                .take(h - 2)
                .for_each(|(y, row)| {
                    for (x, out) in row.iter_mut().enumerate().take(w - 1).skip(1) {
                        let i = y * w + x;
                        *out = s2 * (g[i - 1] + g[i + 1] + g[i - w] + g[i + w] - 4.0 * g[i]);
                    }
                });
            out
        })
        .collect();

    // A dark disk of contrast C gives a normalised-LoG peak of 2C/e at σ = r/√2.
    let threshold = (0.5 * 2.0 / std::f64::consts::E * cfg.min_contrast) as f32;
    let margin = (2.5 * r_max).ceil() as usize + 1;
    let mut found: Vec<(f32, Detection)> = (1..radii.len() - 1)
        .into_par_iter()
        .flat_map_iter(|k| {
            let (below, here, above) = (&responses[k - 1], &responses[k], &responses[k + 1]);
            let mut out = Vec::new();
            for y in margin..h.saturating_sub(margin) {
                for x in margin..w.saturating_sub(margin) {
                    let i = y * w + x;
                    let v = here[i];
                    if v < threshold || !valid(i) {
                        continue;
                    }
                    let is_max = [below, here, above].iter().all(|l| {
                        (-1isize..=1).all(|dy| {
                            (-1isize..=1).all(|dx| {
                                let j = (i as isize + dy * w as isize + dx) as usize;
                                std::ptr::eq(*l, here) && j == i || l[j] < v
                            })
                        })
                    });
                    if !is_max {
                        continue;
                    }
                    let r = radii[k];
                    if let Some(d) = confirm(&contrast, raster, x, y, r, here, cfg) {
                        out.push((v, d));
                    }
                }
            }
            out
        })
        .collect();
    // Strongest first; a weaker detection overlapping a kept one is the same shell at another scale.
    found.sort_by(|a, b| {
        b.0.total_cmp(&a.0)
            .then(a.1.row.total_cmp(&b.1.row))
            .then(a.1.col.total_cmp(&b.1.col))
    });
    let mut kept: Vec<Detection> = Vec::new();
    for (_, d) in found {
        let rd = d.diameter_m / 2.0 / raster.metres_per_pixel;
        if kept.iter().all(|k| {
            let rk = k.diameter_m / 2.0 / raster.metres_per_pixel;
            (k.col - d.col).hypot(k.row - d.row) > 0.75 * rd.max(rk)
        }) {
            kept.push(d);
        }
    }
    kept.sort_by(|a, b| a.row.total_cmp(&b.row).then(a.col.total_cmp(&b.col)));
    kept
}

/// Confirms a scale-space maximum: the disk must be darker than the ring around it, with every ring
/// pixel covered; returns the sub-pixel detection.
fn confirm(
    contrast: &[f32],
    raster: &Raster,
    x: usize,
    y: usize,
    r: f64,
    response: &[f32],
    cfg: &TargetConfig,
) -> Option<Detection> {
    let w = raster.width;
    let (mut inner, mut n_in, mut ring, mut n_ring) = (0.0f64, 0usize, 0.0f64, 0usize);
    let reach = (2.2 * r).ceil() as isize;
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            let d = ((dx * dx + dy * dy) as f64).sqrt();
            let j = ((y as isize + dy) * w as isize + x as isize + dx) as usize;
            if raster.valid.is_some_and(|v| !v[j]) {
                return None;
            }
            if d <= 0.7 * r {
                inner += contrast[j] as f64;
                n_in += 1;
            } else if d >= 1.4 * r && d <= 2.2 * r {
                ring += contrast[j] as f64;
                n_ring += 1;
            }
        }
    }
    let darkening = ring / n_ring.max(1) as f64 - inner / n_in.max(1) as f64;
    if darkening < cfg.min_contrast {
        return None;
    }
    // Sub-pixel centre: parabola through the response at the neighbours.
    let i = y * w + x;
    let peak = |a: f32, b: f32, c: f32| {
        let den = a - 2.0 * b + c;
        if den.abs() < 1e-12 {
            0.0
        } else {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5) as f64
        }
    };
    let dx = peak(response[i - 1], response[i], response[i + 1]);
    let dy = peak(response[i - w], response[i], response[i + w]);
    Some(Detection {
        col: x as f64 + dx,
        row: y as f64 + dy,
        diameter_m: 2.0 * r * raster.metres_per_pixel,
        contrast: darkening,
    })
}

/// Detection quality against truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Detections matched to a true shell.
    pub true_positives: usize,
    /// Detections with no true shell nearby.
    pub false_positives: usize,
    /// True shells not detected.
    pub false_negatives: usize,
    /// TP / (TP + FP).
    pub precision: f64,
    /// TP / (TP + FN).
    pub recall: f64,
}

/// Matches detections to true positions one-to-one, closest pairs first, within `radius_m`.
pub fn score(detected: &[[f64; 2]], truth: &[[f64; 2]], radius_m: f64) -> Score {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    // Grid hash of the truth so matching stays linear in the number of shells.
    let cell = radius_m.max(1e-6);
    let key = |p: &[f64; 2]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = std::collections::HashMap::new();
    for (j, t) in truth.iter().enumerate() {
        grid.entry(key(t)).or_default().push(j);
    }
    for (i, d) in detected.iter().enumerate() {
        let (kx, ky) = key(d);
        for gx in kx - 1..=kx + 1 {
            for gy in ky - 1..=ky + 1 {
                for &j in grid.get(&(gx, gy)).into_iter().flatten() {
                    let dist = (d[0] - truth[j][0]).hypot(d[1] - truth[j][1]);
                    if dist <= radius_m {
                        pairs.push((dist, i, j));
                    }
                }
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut used_d, mut used_t) = (vec![false; detected.len()], vec![false; truth.len()]);
    let mut tp = 0;
    for (_, i, j) in pairs {
        if !used_d[i] && !used_t[j] {
            used_d[i] = true;
            used_t[j] = true;
            tp += 1;
        }
    }
    let fp = detected.len() - tp;
    let fn_ = truth.len() - tp;
    let ratio = |a: usize, b: usize| {
        if a + b == 0 {
            1.0
        } else {
            a as f64 / (a + b) as f64
        }
    };
    Score {
        true_positives: tp,
        false_positives: fp,
        false_negatives: fn_,
        precision: ratio(tp, fp),
        recall: ratio(tp, fn_),
    }
}

/// The translation that best brings `detected` onto `truth` (both [north, east], m): a vote over all
/// pairwise offsets up to `max_offset_m` in bins of `bin_m`, refined by the mean offset of the pairs in
/// the winning bin's neighbourhood. The mosaic is anchored by acoustic navigation, so its absolute
/// position is off by decimetres while shells are centimetres apart: counting is scored after removing
/// this offset, and the offset itself is reported as the mosaic's georeference error.
pub fn best_offset(
    detected: &[[f64; 2]],
    truth: &[[f64; 2]],
    max_offset_m: f64,
    bin_m: f64,
) -> Option<[f64; 2]> {
    if detected.is_empty() || truth.is_empty() || bin_m <= 0.0 {
        return None;
    }
    let mut votes: std::collections::HashMap<(i64, i64), usize> = std::collections::HashMap::new();
    for d in detected {
        for t in truth {
            let (dn, de) = (t[0] - d[0], t[1] - d[1]);
            if dn.abs() <= max_offset_m && de.abs() <= max_offset_m {
                *votes
                    .entry(((dn / bin_m).round() as i64, (de / bin_m).round() as i64))
                    .or_default() += 1;
            }
        }
    }
    // Sum over 3×3 bins so an offset on a bin edge is not split; ties broken by the key for determinism.
    let score_at = |k: &(i64, i64)| -> usize {
        (-1..=1)
            .flat_map(|a| (-1..=1).map(move |b| (a, b)))
            .map(|(a, b)| votes.get(&(k.0 + a, k.1 + b)).copied().unwrap_or(0))
            .sum()
    };
    let best = votes
        .keys()
        .map(|k| (score_at(k), *k))
        .max_by(|a, b| a.0.cmp(&b.0).then(b.1.cmp(&a.1)))?
        .1;
    let centre = [best.0 as f64 * bin_m, best.1 as f64 * bin_m];
    let (mut sum, mut n) = ([0.0, 0.0], 0usize);
    for d in detected {
        for t in truth {
            let (dn, de) = (t[0] - d[0], t[1] - d[1]);
            if (dn - centre[0]).abs() <= 1.5 * bin_m && (de - centre[1]).abs() <= 1.5 * bin_m {
                sum[0] += dn;
                sum[1] += de;
                n += 1;
            }
        }
    }
    Some(if n > 0 {
        [sum[0] / n as f64, sum[1] / n as f64]
    } else {
        centre
    })
}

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
    fn three_box_passes_have_the_gaussian_variance() {
        // Blur an impulse and measure its second moment.
        let (w, h) = (101, 101);
        let mut img = vec![0.0f32; w * h];
        img[50 * w + 50] = 1.0;
        for sigma in [1.5, 3.0, 6.0] {
            let b = gaussian_blur(&img, w, h, sigma);
            let (mut m, mut var) = (0.0, 0.0);
            for x in 0..w {
                let v = b[50 * w + x] as f64;
                m += v;
                var += v * (x as f64 - 50.0).powi(2);
            }
            let measured = (var / m).sqrt();
            assert!(
                (measured - sigma).abs() < 0.12 * sigma,
                "σ {sigma}: measured {measured}"
            );
        }
    }

    #[test]
    fn scoring_matches_one_to_one() {
        let truth = [[0.0, 0.0], [1.0, 0.0]];
        let det = [[0.005, 0.0], [0.006, 0.0], [3.0, 3.0]];
        let s = score(&det, &truth, 0.015);
        assert_eq!(
            (s.true_positives, s.false_positives, s.false_negatives),
            (1, 2, 1)
        );
        assert!((s.precision - 1.0 / 3.0).abs() < 1e-12 && (s.recall - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_offset_between_two_copies_of_a_point_set_is_found() {
        let truth: Vec<[f64; 2]> = (0..40)
            .map(|i| [(i as f64 * 0.37).sin() * 2.0, (i as f64 * 0.91).cos() * 3.0])
            .collect();
        let shifted: Vec<[f64; 2]> = truth.iter().map(|p| [p[0] - 0.234, p[1] + 0.517]).collect();
        let o = best_offset(&shifted, &truth, 1.5, 0.01).unwrap();
        assert!(
            (o[0] - 0.234).abs() < 1e-9 && (o[1] + 0.517).abs() < 1e-9,
            "{o:?}"
        );
    }

    #[test]
    fn density_counts_per_square_metre() {
        let d = density(&[[0.1, 0.1], [0.2, 0.3], [1.5, 0.1]], 1.0);
        assert_eq!((d.rows, d.cols), (2, 1));
        assert_eq!(d.per_m2, vec![2.0, 1.0]);
    }
}
