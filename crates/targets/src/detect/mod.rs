//! Zebra-mussel counting on the mosaic (the Mequinenza question, paper §6 and issue 7): dark, elongated
//! shells of a known length range are found on the georeferenced mosaic, verified against their
//! surroundings, scored against truth and turned into a density map.
//!
//! Method, each step with a physical meaning:
//! 1. **Darkening.** The mosaic is pooled to a working pixel of about 1/8 of the shortest shell, and its
//!    local background is estimated by a grey-level *closing* (max then min filter) with a square wider
//!    than the widest shell: the closing fills every dark object narrower than a shell, so
//!    `D = 1 − I / background` is the fraction of light a shell (or any small dark thing) takes away,
//!    independent of the lights' fall-off, the albedo of the rock and the water's veil.
//! 2. **Candidates.** Dark elongated blobs are maxima over space and scale of the scale-normalised
//!    determinant of the Hessian, σ⁴·det H, of `D`, with both curvatures of the same sign. For a Gaussian
//!    blob of standard deviations (s_a, s_b) it peaks at σ² = s_a·s_b with an eigenvalue ratio equal to
//!    s_a / s_b, so one detector covers every orientation and aspect, and the eigenvectors give the
//!    shell's axis. Lines (cracks, rock edges, seams) have a large ratio and are rejected.
//! 3. **Verification.** An oriented elliptical template is fitted at the candidate: its length (within
//!    the configured range) and aspect maximise the contrast between the inside and a thin band just
//!    outside (the outline). The shell's core must be darker than the surrounding annulus by at least
//!    `min_contrast` *and* by `min_snr` times the texture's spread there; the annulus is summarised by low
//!    quantiles, so neighbouring shells of a cluster (which darken part of it) do not hide a shell.
//!    The outline must then be *closed*: a shell is a separate object, so the darkness must not continue
//!    through both of its ends or two opposite sides (cracks, cables, shadow lines and the dark side of
//!    rock edges do), and the surroundings just outside must be brighter than the core all around but
//!    for a few touching neighbours (at most two adjacent eighths of the outline, four in all): a dark
//!    blob open over a wider arc is a bay or tongue of a larger dark area (silt between rocks, a
//!    shadow's corner), whatever its contrast.
//! 4. **One detection per shell.** Verified candidates are kept strongest first; one whose centre lies
//!    inside an already kept shell's ellipse, or a smaller one within [`PART_REACH`] of a larger one's
//!    (or sharing much of either one's area), is a part of it — the light zigzag bands split a shell
//!    into dark pieces at fine scales.
//!
//! The work is split in overlapping tiles processed in parallel (rayon), so memory stays bounded for a
//! 50-megapixel mosaic and empty parts of the raster cost nothing. Gaussians are three box passes (exact
//! variance), so the cost per scale does not grow with σ.

mod config;
mod plan;
mod tile;
mod verify;

pub use config::{Detection, Raster, TargetConfig, TargetError};
use plan::{Candidate, DIM_FRACTION, MAX_OVERLAP, PART_REACH, Plan, TILE_CORE, Work, median_valid};
use rayon::prelude::*;
use tile::detect_tile;

/// Finds dark shells in `raster`.
pub fn detect(raster: &Raster, cfg: &TargetConfig) -> Result<Vec<Detection>, TargetError> {
    cfg.validate()?;
    let (w, h) = (raster.width, raster.height);
    if raster.data.len() != w * h {
        return Err(TargetError::Raster(format!(
            "{} samples for {w} × {h} pixels",
            raster.data.len()
        )));
    }
    if raster.valid.is_some_and(|v| v.len() != w * h) {
        return Err(TargetError::Raster(
            "coverage mask size differs from the raster".into(),
        ));
    }
    if !(raster.metres_per_pixel.is_finite() && raster.metres_per_pixel > 0.0) {
        return Err(TargetError::Raster(format!(
            "ground sampling distance {} m/px is not positive",
            raster.metres_per_pixel
        )));
    }
    let plan = Plan::new(cfg, raster.metres_per_pixel)?;
    let work = Work::pool(raster, plan.factor);
    if work.width < 8 || work.height < 8 {
        return Ok(Vec::new());
    }
    let dim = DIM_FRACTION * median_valid(&work);
    // A raster no larger than a tile with its margins is one tile: tiles overlap by their margins (the
    // closing's and the template's reach), which on a camera frame would be most of the work.
    let core = if work.width * work.height <= (TILE_CORE + 2 * plan.margin).pow(2) {
        work.width.max(work.height)
    } else {
        TILE_CORE
    };
    let mut cores = Vec::new();
    for y0 in (0..work.height).step_by(core) {
        for x0 in (0..work.width).step_by(core) {
            cores.push([x0, y0, (x0 + core).min(work.width), (y0 + core).min(work.height)]);
        }
    }
    let found: Vec<Candidate> = cores
        .par_iter()
        .flat_map_iter(|core| detect_tile(&work, &plan, cfg, dim, *core))
        .collect();
    let kept = suppress(found, plan.len_px[1]);
    let f = plan.factor as f64;
    let mpp = raster.metres_per_pixel * f;
    let mut out: Vec<Detection> = kept
        .iter()
        .map(|c| {
            let mut axis = c.theta;
            if axis <= -std::f64::consts::FRAC_PI_2 {
                axis += std::f64::consts::PI;
            } else if axis > std::f64::consts::FRAC_PI_2 {
                axis -= std::f64::consts::PI;
            }
            Detection {
                col: (c.x + 0.5) * f - 0.5,
                row: (c.y + 0.5) * f - 0.5,
                diameter_m: 2.0 * c.a * mpp,
                width_m: 2.0 * c.b * mpp,
                axis_rad: axis,
                contrast: c.contrast,
                snr: c.snr,
                sharpness: c.sharpness,
            }
        })
        .collect();
    out.sort_by(|a, b| a.row.total_cmp(&b.row).then(a.col.total_cmp(&b.col)));
    Ok(out)
}

/// Strongest first, drops a candidate whose centre is inside a kept shell's outline or whose outline
/// contains a kept shell's centre (shells of a colony touch and overlap a little, but a shell does not
/// lie on another's middle), or which shares more than [`MAX_OVERLAP`] of either one's area with a kept
/// one: the dark pieces between a shell's light bands are parts of it, not shells.
fn suppress(mut found: Vec<Candidate>, cell: f64) -> Vec<Candidate> {
    // Equal evidence, the template explaining more of the dark blob first: the ellipses that fit inside
    // a large shell off its centre are then parts of it.
    let rank = |c: &Candidate| c.strength() * (c.a * c.b).powf(0.25);
    found.sort_by(|p, q| {
        rank(q)
            .total_cmp(&rank(p))
            .then(q.contrast.total_cmp(&p.contrast))
            .then(p.y.total_cmp(&q.y))
            .then(p.x.total_cmp(&q.x))
    });
    let key = |x: f64, y: f64| ((x / cell).floor() as i64, (y / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = std::collections::HashMap::new();
    let mut kept: Vec<Candidate> = Vec::new();
    for c in found {
        let (kx, ky) = key(c.x, c.y);
        let clash = (kx - 1..=kx + 1).any(|gx| {
            (ky - 1..=ky + 1).any(|gy| {
                grid.get(&(gx, gy)).into_iter().flatten().any(|&j| {
                    let k = &kept[j];
                    let (big, small) = if k.a >= c.a { (k, &c) } else { (&c, k) };
                    big.contains(small.x, small.y, PART_REACH)
                        || small.contains(big.x, big.y, 1.0)
                        || c.overlap(k) > MAX_OVERLAP
                        || k.overlap(&c) > MAX_OVERLAP
                })
            })
        });
        if !clash {
            grid.entry((kx, ky)).or_default().push(kept.len());
            kept.push(c);
        }
    }
    kept
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::score;

    /// The default detector over a whole image with no coverage mask.
    fn detect_default(img: &[f32], w: usize, h: usize, mpp: f64) -> Vec<Detection> {
        let r = Raster {
            data: img,
            width: w,
            height: h,
            valid: None,
            metres_per_pixel: mpp,
        };
        detect(&r, &TargetConfig::default()).unwrap()
    }

    #[test]
    fn one_dark_shell_is_found_once_at_its_centre_with_its_size_and_axis() {
        // A 24 × 12 mm ellipse at 0.5 mm/px, long axis at 30° from the columns, 55% darker than the
        // ground, on a gentle illumination gradient.
        let (w, h, mpp) = (240, 220, 0.0005);
        let (cx, cy, axis) = (121.3, 108.6, 30f64.to_radians());
        let (a, b) = (0.012 / mpp, 0.006 / mpp);
        let img: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let (dx, dy) = (x - cx, y - cy);
                let u = (dx * axis.cos() + dy * axis.sin()) / a;
                let v = (-dx * axis.sin() + dy * axis.cos()) / b;
                let ground = 120.0 + 0.2 * x;
                (if u * u + v * v <= 1.0 {
                    0.45 * ground
                } else {
                    ground
                }) as f32
            })
            .collect();
        let found = detect_default(&img, w, h, mpp);
        assert_eq!(found.len(), 1, "{found:?}");
        let d = found[0];
        assert!((d.col - cx).hypot(d.row - cy) < 1.5, "{d:?}");
        assert!((d.diameter_m - 0.024).abs() < 0.004, "{d:?}");
        assert!((d.width_m - 0.012).abs() < 0.004, "{d:?}");
        assert!((d.axis_rad - axis).abs() < 0.15, "{d:?}");
        assert!((d.contrast - 0.55).abs() < 0.08, "{d:?}");
        // Too coarse a raster is an error that says why, not an empty answer.
        let coarse = Raster {
            data: &img,
            width: w,
            height: h,
            valid: None,
            metres_per_pixel: 0.004,
        };
        assert!(matches!(
            detect(&coarse, &TargetConfig::default()),
            Err(TargetError::TooCoarse { .. })
        ));
    }

    #[test]
    fn cracks_and_the_edges_of_dark_areas_are_not_shells() {
        use rand::{RngExt, SeedableRng};
        // 1 mm/px: grainy ground with a lighting gradient, eight shells (two touching pairs), a winding
        // crack 3 mm wide and as dark as a shell running in from the frame's edge, and a band of darker
        // silt with a wavy edge. (A tongue of the silt shell-sized and open on less than 135° would be
        // taken for a shell: the outline test only knows the surroundings.)
        let (w, h, mpp) = (640, 420, 0.001);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let shells: [(f64, f64, f64, f64); 8] = [
            (60.0, 60.0, 24.0, 0.3),
            (150.0, 80.0, 14.0, 1.2),
            (90.0, 170.0, 20.0, -0.6),
            (110.0, 184.0, 16.0, 0.9), // touches the previous one
            (200.0, 250.0, 28.0, 2.0),
            (60.0, 320.0, 11.0, 0.0),
            (250.0, 120.0, 18.0, -1.2),
            (250.0, 141.0, 18.0, -1.0), // side by side with the previous one
        ];
        let grain: Vec<f64> = (0..w * h).map(|_| rng.random_range(-0.04..0.04)).collect();
        let img: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let mut v = 0.5 * (1.0 + grain[i]) * (0.7 + 0.3 * x / w as f64);
                // Crack: in from the top edge, winding down to the right edge.
                let yc = 0.5 * (x - 330.0) + 10.0 * (x / 30.0).sin();
                if x > 330.0 && (y - yc).abs() < 1.5 {
                    v *= 0.5;
                }
                // Darker silt below a wavy edge, 12 px high waves 150 px apart.
                if x > 330.0 && y > 300.0 - 6.0 * (1.0 + (x / 24.0).sin()) {
                    v *= 0.6;
                }
                for &(sx, sy, len, ang) in &shells {
                    let (dx, dy) = (x - sx, y - sy);
                    let u = (dx * ang.cos() + dy * ang.sin()) / (0.5 * len);
                    let q = (-dx * ang.sin() + dy * ang.cos()) / (0.275 * len);
                    if u * u + q * q <= 1.0 {
                        v *= 0.4;
                    }
                }
                v as f32
            })
            .collect();
        let found = detect_default(&img, w, h, mpp);
        let det: Vec<[f64; 2]> = found.iter().map(|d| [d.col, d.row]).collect();
        let truth: Vec<[f64; 2]> = shells.iter().map(|s| [s.0, s.1]).collect();
        let s = score(&det, &truth, 5.0);
        assert_eq!(
            (s.true_positives, s.false_positives),
            (shells.len(), 0),
            "{found:?}"
        );
    }
}
