//! The exhaustive shift search that registers a pair where features find too little, as a starting point
//! for the direct refinement.

use super::pyramid::{DirectPyramid, level_to_full};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Parameters of the exhaustive shift search that registers a pair when features find too little
/// (nearly uniform bottoms: clear water over smooth sediment).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShiftSearchConfig {
    /// Pyramid level searched (0 = full resolution, 1 = half …), capped by the pyramid.
    pub level: usize,
    /// Every this many pixels of the level is compared (in both directions).
    pub sample_step: usize,
    /// The peak's normalised cross-correlation must reach this.
    pub min_ncc: f64,
    /// Any other local maximum must stay below this fraction of the peak (a repetitive or one-directional
    /// texture — ripples — gives several nearly equal maxima).
    pub max_second_ratio: f64,
    /// `probe_px` away from the peak in each of 8 directions (level pixels) the correlation must have
    /// fallen by at least this fraction of the peak: the shift is observed in every direction.
    pub min_drop: f64,
    /// See `min_drop`.
    pub probe_px: usize,
    /// Need at least this many compared pixels at the peak.
    pub min_samples: usize,
}

impl Default for ShiftSearchConfig {
    fn default() -> Self {
        Self {
            level: 1,
            sample_step: 2,
            min_ncc: 0.2,
            max_second_ratio: 0.8,
            min_drop: 0.2,
            probe_px: 3,
            min_samples: 2000,
        }
    }
}

/// What the shift search found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftResult {
    /// `h_ab` followed by the best shift in B, A pixels → B pixels.
    pub homography: Matrix3<f64>,
    /// The shift, full-resolution pixels of B.
    pub shift_px: [f64; 2],
    /// NCC at the peak.
    pub ncc: f64,
    /// Highest other local maximum of the NCC (−1 when none).
    pub second_ncc: f64,
    /// Smallest fall of the NCC `probe_px` away from the peak.
    pub drop: f64,
    /// Whether the peak passed every test of [`ShiftSearchConfig`].
    pub accepted: bool,
}

/// Searches every integer shift of B (at the configured pyramid level) within `radius_px` full-resolution
/// pixels for the one that best aligns A warped by `h_ab`, by normalised cross-correlation over the
/// overlap; the answer is accepted only when the peak is high, unique and falls off in every direction.
///
/// Key decision: A is warped once onto B's grid; each shift is then a plain sum over shifted pixels, with
/// no interpolation, so the search costs (2r + 1)² × (pixels / step²) multiply–adds and needs no FFT. The
/// result is only a starting point (one level pixel), to be polished by [`refine_direct_pyramids`].
pub fn search_shift(
    pa: &DirectPyramid,
    pb: &DirectPyramid,
    h_ab: &Matrix3<f64>,
    radius_px: f64,
    cfg: &ShiftSearchConfig,
) -> Option<ShiftResult> {
    let l = cfg.level.min(pa.levels.len().min(pb.levels.len()) - 1);
    let (al, bl) = (&pa.levels[l], &pb.levels[l]);
    let s = level_to_full(l);
    let hl = s.try_inverse()? * h_ab * s;
    let hl_inv = hl.try_inverse()?;
    let step = cfg.sample_step.max(1);
    let scale = (1u32 << l) as f64;
    let r = (radius_px / scale).ceil().clamp(1.0, 256.0) as i64;
    // A on B's grid (sampled every `step`), NaN outside A.
    let (gw, gh) = (bl.w.div_ceil(step), bl.h.div_ceil(step));
    let mut aw = vec![f32::NAN; gw * gh];
    for gy in 0..gh {
        for gx in 0..gw {
            let p = crate::homography::apply(&hl_inv, [(gx * step) as f64, (gy * step) as f64]);
            if let Some([v, _, _]) = al.sample(p[0], p[1]) {
                aw[gy * gw + gx] = v;
            }
        }
    }
    let side = (2 * r + 1) as usize;
    let mut ncc = vec![f64::NEG_INFINITY; side * side];
    let mut count = vec![0usize; side * side];
    for dy in -r..=r {
        for dx in -r..=r {
            let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut n) =
                (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0);
            for gy in 0..gh {
                let y = (gy * step) as i64 + dy;
                if y < 0 || y >= bl.h as i64 {
                    continue;
                }
                let brow = &bl.v[y as usize * bl.w..(y as usize + 1) * bl.w];
                let arow = &aw[gy * gw..(gy + 1) * gw];
                let (mut ra, mut rb, mut raa, mut rbb, mut rab, mut rn) =
                    (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32, 0);
                for (gx, &a) in arow.iter().enumerate() {
                    let x = (gx * step) as i64 + dx;
                    if a.is_nan() || x < 0 || x >= bl.w as i64 {
                        continue;
                    }
                    let b = brow[x as usize];
                    ra += a;
                    rb += b;
                    raa += a * a;
                    rbb += b * b;
                    rab += a * b;
                    rn += 1;
                }
                sa += ra as f64;
                sb += rb as f64;
                saa += raa as f64;
                sbb += rbb as f64;
                sab += rab as f64;
                n += rn;
            }
            let k = (dy + r) as usize * side + (dx + r) as usize;
            count[k] = n;
            if n >= cfg.min_samples.max(10) {
                let nf = n as f64;
                let va = saa - sa * sa / nf;
                let vb = sbb - sb * sb / nf;
                if va > 0.0 && vb > 0.0 {
                    ncc[k] = (sab - sa * sb / nf) / (va * vb).sqrt();
                }
            }
        }
    }
    let (best_k, &best) = ncc.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    if !best.is_finite() {
        return None;
    }
    let (bx, by) = ((best_k % side) as i64, (best_k / side) as i64);
    let at = |x: i64, y: i64| -> f64 {
        if x < 0 || y < 0 || x >= side as i64 || y >= side as i64 {
            f64::NEG_INFINITY
        } else {
            ncc[y as usize * side + x as usize]
        }
    };
    // The highest other local maximum (8-neighbourhood), away from the peak's own neighbours.
    let mut second = -1.0f64;
    for y in 0..side as i64 {
        for x in 0..side as i64 {
            let v = at(x, y);
            if !v.is_finite() || ((x - bx).abs() <= 1 && (y - by).abs() <= 1) || v <= second {
                continue;
            }
            let is_max =
                (-1..=1).all(|ey| (-1..=1).all(|ex| (ex == 0 && ey == 0) || at(x + ex, y + ey) <= v));
            if is_max {
                second = v;
            }
        }
    }
    let p = cfg.probe_px.max(1) as i64;
    let drop = [
        (1, 0),
        (1, 1),
        (0, 1),
        (-1, 1),
        (-1, 0),
        (-1, -1),
        (0, -1),
        (1, -1),
    ]
    .iter()
    .map(|&(ex, ey)| {
        let v = at(bx + ex * p, by + ey * p);
        if v.is_finite() {
            (best - v) / best.abs().max(1e-12)
        } else {
            f64::INFINITY
        }
    })
    .fold(f64::INFINITY, f64::min);
    let inner = (bx - r).abs() < r && (by - r).abs() < r;
    let accepted = inner
        && best >= cfg.min_ncc
        && second < cfg.max_second_ratio * best
        && drop >= cfg.min_drop
        && count[best_k] >= cfg.min_samples;
    let shift_px = [(bx - r) as f64 * scale, (by - r) as f64 * scale];
    let t = Matrix3::new(1.0, 0.0, shift_px[0], 0.0, 1.0, shift_px[1], 0.0, 0.0, 1.0);
    Some(ShiftResult {
        homography: t * h_ab,
        shift_px,
        ncc: best,
        second_ncc: second,
        drop,
        accepted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::direct::{DirectConfig, max_corner_distance, refine_direct_pyramids};
    use crate::features::GrayImage;

    /// Fine random texture (hash noise smoothed by a 3×3 box): unique at every shift.
    fn grain(w: usize, h: usize, map: impl Fn(f64, f64) -> (f64, f64)) -> GrayImage {
        let noise = |x: i64, y: i64| {
            let mut v = (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663)) as u64;
            v ^= v >> 13;
            v = v.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((v >> 40) & 0xffff) as f64 / 65535.0
        };
        // Value noise on a 2-px lattice, bilinearly interpolated (smooth, so gradients exist).
        let lattice = |u: f64, v: f64| {
            let (fu, fv) = ((u / 2.0).floor(), (v / 2.0).floor());
            let (tu, tv) = (u / 2.0 - fu, v / 2.0 - fv);
            let (iu, iv) = (fu as i64, fv as i64);
            (1.0 - tu) * (1.0 - tv) * noise(iu, iv)
                + tu * (1.0 - tv) * noise(iu + 1, iv)
                + (1.0 - tu) * tv * noise(iu, iv + 1)
                + tu * tv * noise(iu + 1, iv + 1)
        };
        GrayImage::from_fn(w, h, |x, y| {
            let (u, v) = map(x as f64, y as f64);
            (0.3 + 0.4 * lattice(u, v)) as f32
        })
    }

    #[test]
    fn shift_search_finds_a_large_offset_on_faint_grain_and_direct_polishes_it() {
        let truth = Matrix3::new(1.0, 0.01, 23.0, -0.01, 1.0, -31.0, 0.0, 0.0, 1.0);
        let inv = truth.try_inverse().unwrap();
        let (w, h) = (320, 240);
        let a = grain(w, h, |x, y| (x, y));
        let b = grain(w, h, |u, v| {
            let p = crate::homography::apply(&inv, [u, v]);
            (p[0], p[1])
        });
        let (pa, pb) = (DirectPyramid::new(&a, 2), DirectPyramid::new(&b, 2));
        // The prediction is 17 px off: far outside direct alignment's basin.
        let start = Matrix3::new(1.0, 0.0, 6.0, 0.0, 1.0, -20.0, 0.0, 0.0, 1.0);
        let r = search_shift(&pa, &pb, &start, 30.0, &ShiftSearchConfig::default()).unwrap();
        assert!(r.accepted, "{r:?}");
        let err = max_corner_distance(&r.homography, &truth, w, h);
        assert!(err < 6.0, "search corner error {err} px");
        let cfg = DirectConfig {
            max_corner_shift_px: 8.0,
            ..DirectConfig::default()
        };
        let d = refine_direct_pyramids(&pa, &pb, &r.homography, &cfg);
        assert!(d.accepted, "{d:?}");
        let err = max_corner_distance(&d.homography, &truth, w, h);
        assert!(err < 0.3, "refined corner error {err} px");
    }

    #[test]
    fn shift_search_rejects_stripes_it_cannot_locate_along() {
        // Stripes: the shift along them is unobservable.
        let stripes = |dx: f64, dy: f64| {
            GrayImage::from_fn(320, 240, move |x, y| {
                (0.5 + 0.3 * ((x as f64 + dx + y as f64 + dy) * 0.4).sin()) as f32
            })
        };
        let (pa, pb) = (
            DirectPyramid::new(&stripes(0.0, 0.0), 2),
            DirectPyramid::new(&stripes(5.0, 0.0), 2),
        );
        let r = search_shift(
            &pa,
            &pb,
            &Matrix3::identity(),
            30.0,
            &ShiftSearchConfig::default(),
        )
        .unwrap();
        assert!(!r.accepted, "{r:?}");
    }
}
