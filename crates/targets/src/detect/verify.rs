//! Verification of a candidate: the oriented elliptical template and the outline tests.

use super::config::TargetConfig;
use super::plan::*;

/// Reused buffers of the verification.
#[derive(Default)]
pub(super) struct Scratch {
    /// ⌊√m⌋ for the template's bins.
    isqrt: Vec<u16>,
    sum: Vec<f64>,
    cnt: Vec<f64>,
    ring: Vec<f32>,
    band: Vec<f32>,
}

/// Fits the oriented elliptical template at the scale-space maximum (x, y) and applies the contrast
/// tests; the result is in tile coordinates.
#[allow(clippy::too_many_arguments)]
pub(super) fn verify(
    t: &TileView,
    x: usize,
    y: usize,
    sigma: f64,
    g: &[f32],
    response: &[f32],
    plan: &Plan,
    cfg: &TargetConfig,
    scratch: &mut Scratch,
) -> Option<Candidate> {
    let w = t.w;
    let i = y * w + x;
    let gxx = (g[i - 1] - 2.0 * g[i] + g[i + 1]) as f64;
    let gyy = (g[i - w] - 2.0 * g[i] + g[i + w]) as f64;
    let gxy = 0.25 * (g[i + w + 1] + g[i - w - 1] - g[i - w + 1] - g[i + w - 1]) as f64;
    let half_tr = 0.5 * (gxx + gyy);
    let disc = (0.25 * (gxx - gyy).powi(2) + gxy * gxy).sqrt();
    let (l_near, l_far) = (half_tr + disc, half_tr - disc);
    if l_near >= 0.0 || l_far / l_near > cfg.max_elongation {
        return None;
    }
    // The eigenvector of the curvature nearer zero runs along the shell.
    let theta = 0.5 * (2.0 * gxy).atan2(gxx - gyy);
    let peak = |a: f32, b: f32, c: f32| {
        let den = a - 2.0 * b + c;
        if den.abs() < 1e-12 {
            0.0
        } else {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5) as f64
        }
    };
    let cx = x as f64 + peak(response[i - 1], response[i], response[i + 1]);
    let cy = y as f64 + peak(response[i - w], response[i], response[i + w]);
    let (sn, cs) = theta.sin_cos();
    let all_axes = plan.semi_axes();
    // The window of lengths near the detection scale, whole indices of `all_axes`.
    let window = if cfg.fit_near_scale {
        let lo = all_axes.partition_point(|&a| a < 1.4 * sigma).saturating_sub(1);
        let hi = all_axes
            .partition_point(|&a| a <= 4.2 * sigma)
            .min(all_axes.len() - 1);
        (lo, hi.max(lo + 2).min(all_axes.len() - 1))
    } else {
        (0, all_axes.len() - 1)
    };
    // Fit, then move to the darkening's centroid inside the fitted outline and fit again: a maximum
    // found off the centre of a large dark shell converges onto the same shell as the others.
    let (mut cx, mut cy) = (cx, cy);
    let mut range = window;
    for _ in 0..6 {
        let axes = &all_axes[range.0..=range.1];
        let (k, ia) = fit_template(t, cx, cy, (sn, cs), axes, scratch)?;
        let ia = ia + range.0;
        let on_window_edge =
            (ia == range.0 && range.0 > 0) || (ia == range.1 && range.1 < all_axes.len() - 1);
        if on_window_edge {
            range = (0, all_axes.len() - 1);
            continue;
        }
        if ia == 0 || ia == all_axes.len() - 1 {
            return None; // the best outline is outside the shell size range
        }
        let (a, b) = (all_axes[ia], all_axes[ia] / ASPECTS[k]);
        let m = measure(t, cx, cy, (sn, cs), a, b, cfg.clutter_from_bright_side, scratch)?;
        let moved = (m.centroid[0] - cx).hypot(m.centroid[1] - cy);
        if moved > 0.25 * b {
            (cx, cy) = (m.centroid[0], m.centroid[1]);
            continue;
        }
        if m.contrast < cfg.min_contrast || m.snr < cfg.min_snr || m.sharpness < MIN_SHARPNESS {
            return None;
        }
        if !m.closed_outline() {
            return None;
        }
        return Some(Candidate {
            x: cx,
            y: cy,
            a,
            b,
            theta,
            contrast: m.contrast,
            snr: m.snr,
            sharpness: m.sharpness,
        });
    }
    None // the fit keeps moving: no dark blob of a shell's size is centred here
}

/// The template's best (aspect index, semi-axis index) at centre (cx, cy) along the axis (sin, cos):
/// per aspect, darkening summed in bins of the elliptical radius ρ = √(u² + (αv)²) (ρ = a on the
/// outline of the ellipse of semi-axes a, a/α), then every length read off the cumulative sums; the
/// outline maximises the drop of darkening from the inside to a thin band outside.
fn fit_template(
    t: &TileView,
    cx: f64,
    cy: f64,
    (sn, cs): (f64, f64),
    axes: &[f64],
    scratch: &mut Scratch,
) -> Option<(usize, usize)> {
    let w = t.w;
    let a_hi = axes[axes.len() - 1];
    let bin = 0.5;
    let nb = (BAND_OUT * a_hi / bin).ceil() as usize + 2;
    let na = ASPECTS.len();
    scratch.sum.clear();
    scratch.sum.resize(na * nb, 0.0);
    scratch.cnt.clear();
    scratch.cnt.resize(na * nb, 0.0);
    let reach = (BAND_OUT * a_hi).ceil() as isize + 1;
    let (xi, yi) = (cx.round() as isize, cy.round() as isize);
    // The bin of ρ, ⌊ρ / 0.5⌋ = ⌊√(4ρ²)⌋ = isqrt(⌊4ρ²⌋) (the bins' edges fall on integers of 4ρ²), read
    // from a table: ρ < nb·bin ⟺ ⌊4ρ²⌋ < nb².
    debug_assert!(bin == 0.5);
    if scratch.isqrt.len() < nb * nb {
        scratch.isqrt = (0..nb * nb).map(|m| (m as f64).sqrt().floor() as u16).collect();
    }
    let table = &scratch.isqrt[..nb * nb];
    let al2 = ASPECTS.map(|a| a * a);
    let r2_max = (nb * nb) as f64 / 4.0;
    for py in (yi - reach).max(0)..(yi + reach + 1).min(t.h as isize) {
        for px in (xi - reach).max(0)..(xi + reach + 1).min(w as isize) {
            let j = py as usize * w + px as usize;
            if !t.valid[j] {
                continue;
            }
            let (dx, dy) = (px as f64 - cx, py as f64 - cy);
            let u = dx * cs + dy * sn;
            let v = -dx * sn + dy * cs;
            let (uu, vv) = (u * u, v * v);
            // Aspect 1 has the smallest ρ: beyond the last bin there, beyond it for all.
            if uu + vv >= r2_max {
                continue;
            }
            let d = t.dark[j] as f64;
            for (k, &a2) in al2.iter().enumerate() {
                let m = (4.0 * (uu + a2 * vv)) as usize;
                if let Some(&b) = table.get(m) {
                    let b = b as usize;
                    scratch.sum[k * nb + b] += d;
                    scratch.cnt[k * nb + b] += 1.0;
                }
            }
        }
    }
    for k in 0..na {
        for b in 1..nb {
            scratch.sum[k * nb + b] += scratch.sum[k * nb + b - 1];
            scratch.cnt[k * nb + b] += scratch.cnt[k * nb + b - 1];
        }
    }
    let mean_between = |k: usize, r0: f64, r1: f64| -> Option<f64> {
        let b0 = ((r0 / bin).round() as usize).min(nb - 1);
        let b1 = ((r1 / bin).round() as usize).min(nb - 1);
        let (s0, c0) = if b0 == 0 {
            (0.0, 0.0)
        } else {
            (scratch.sum[k * nb + b0 - 1], scratch.cnt[k * nb + b0 - 1])
        };
        let (s1, c1) = (scratch.sum[k * nb + b1 - 1], scratch.cnt[k * nb + b1 - 1]);
        (c1 - c0 >= 2.0).then(|| (s1 - s0) / (c1 - c0))
    };
    let mut best: Option<(f64, usize, usize)> = None;
    for k in 0..na {
        for (ia, &a) in axes.iter().enumerate() {
            let (Some(inner), Some(band)) = (mean_between(k, 0.0, a), mean_between(k, a, BAND_OUT * a))
            else {
                continue;
            };
            let edge = inner - band;
            if best.is_none_or(|b| edge > b.0) {
                best = Some((edge, k, ia));
            }
        }
    }
    best.map(|(_, k, ia)| (k, ia))
}

/// What the fitted ellipse says about the shell.
struct Measure {
    contrast: f64,
    snr: f64,
    sharpness: f64,
    /// Centroid of the darkening inside the outline, tile pixels.
    centroid: [f64; 2],
    /// Darkening of the two end caps against the background, in the contrast's units.
    caps: [f64; 2],
    /// Darkening of each angular sector of the surroundings against the background (contrast's units);
    /// NaN where not covered.
    sectors: [f64; SECTORS],
}

impl Measure {
    /// Whether the dark blob is a closed object: not continued through both ends or two opposite sides
    /// (a line), and darker than its surroundings all around but for a few neighbours (not a part of a
    /// wider dark area).
    fn closed_outline(&self) -> bool {
        let open = |v: f64| v > OPEN_FRACTION * self.contrast;
        if open(self.caps[0]) && open(self.caps[1]) {
            return false;
        }
        let flags: Vec<bool> = self.sectors.iter().map(|&v| open(v)).collect();
        // Dark on two opposite sides: a line through the blob that the fitted axis missed.
        if (0..SECTORS / 2).any(|k| flags[k] && flags[k + SECTORS / 2]) {
            return false;
        }
        let total = flags.iter().filter(|&&f| f).count();
        if total > MAX_OPEN {
            return false;
        }
        // Longest run of open sectors, around the circle.
        let (mut run, mut best) = (0, 0);
        for k in 0..2 * SECTORS {
            if flags[k % SECTORS] {
                run += 1;
                best = best.max(run);
            } else {
                run = 0;
            }
        }
        best.min(SECTORS) <= MAX_OPEN_RUN
    }
}

/// Contrast of the core against the surrounding annulus, outline sharpness and centroid for the
/// ellipse of semi-axes (a, b) at (cx, cy); `None` when the shell or too much of its surroundings is
/// not covered.
#[allow(clippy::too_many_arguments)]
fn measure(
    t: &TileView,
    cx: f64,
    cy: f64,
    (sn, cs): (f64, f64),
    a: f64,
    b: f64,
    bright_side: bool,
    scratch: &mut Scratch,
) -> Option<Measure> {
    let w = t.w;
    let (xi, yi) = (cx.round() as isize, cy.round() as isize);
    let reach = (RING_Q[1] * a).ceil() as isize + 1;
    let (mut core_sum, mut core_n, mut in_sum, mut in_n) = (0.0f64, 0usize, 0.0f64, 0usize);
    let (mut wx, mut wy, mut ws) = (0.0f64, 0.0f64, 0.0f64);
    let mut ring_total = 0usize;
    let (mut cap_sum, mut cap_n) = ([0.0f64; 2], [0usize; 2]);
    let (mut sec_sum, mut sec_n) = ([0.0f64; SECTORS], [0usize; SECTORS]);
    scratch.ring.clear();
    scratch.band.clear();
    for py in yi - reach..=yi + reach {
        for px in xi - reach..=xi + reach {
            let (dx, dy) = (px as f64 - cx, py as f64 - cy);
            let u = (dx * cs + dy * sn) / a;
            let v = (-dx * sn + dy * cs) / b;
            let q = (u * u + v * v).sqrt();
            if q > RING_Q[1] {
                continue;
            }
            let inside = px >= 0 && py >= 0 && (px as usize) < w && (py as usize) < t.h;
            let j = if inside { py as usize * w + px as usize } else { 0 };
            let ok = inside && t.valid[j];
            if ok {
                let d = t.dark[j] as f64;
                if (CAP_U[0]..=CAP_U[1]).contains(&u.abs()) && v.abs() <= CAP_V {
                    let k = usize::from(u > 0.0);
                    cap_sum[k] += d;
                    cap_n[k] += 1;
                }
                if (SECTOR_Q[0]..=SECTOR_Q[1]).contains(&q) {
                    let ang = v.atan2(u) + std::f64::consts::PI;
                    let k = ((ang / std::f64::consts::TAU * SECTORS as f64) as usize).min(SECTORS - 1);
                    sec_sum[k] += d;
                    sec_n[k] += 1;
                }
            }
            if q <= CENTROID_Q && ok {
                // Slightly beyond the outline, so a template fitted inside a larger dark blob is pulled
                // towards the blob's centre.
                let d = t.dark[j] as f64;
                wx += d * px as f64;
                wy += d * py as f64;
                ws += d;
            }
            if q <= 1.0 {
                if !ok {
                    return None; // the shell itself is not fully covered
                }
                let d = t.dark[j] as f64;
                in_sum += d;
                in_n += 1;
                if q <= CORE_Q {
                    core_sum += d;
                    core_n += 1;
                }
            } else if q <= BAND_OUT {
                if ok {
                    scratch.band.push(t.dark[j]);
                }
            } else if q >= RING_Q[0] {
                ring_total += 1;
                if ok {
                    scratch.ring.push(t.dark[j]);
                }
            }
        }
    }
    if core_n == 0 || scratch.band.is_empty() || scratch.ring.len() * 10 < ring_total * 6 {
        return None;
    }
    scratch.ring.sort_by(f32::total_cmp);
    let quantile = |v: &[f32], p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64;
    // In units of the surroundings' own brightness: the darkening d is 1 − I/B, so the relative drop
    // from the ring to the core is (d_core − d_ring) / (1 − d_ring), whatever the background B.
    let background = quantile(&scratch.ring, 0.3);
    let unit = (1.0 - background).max(0.05);
    // The texture's spread: 1 σ of a Gaussian texture from the 16–50 % quantiles, or from the brighter
    // part, 10–30 % (0.76 σ apart), above which the shells of a colony and their dark halos lie.
    let spread = if bright_side {
        (quantile(&scratch.ring, 0.3) - quantile(&scratch.ring, 0.1)) / 0.76
    } else {
        quantile(&scratch.ring, 0.5) - quantile(&scratch.ring, 0.16)
    };
    let spread = (spread / unit).max(SPREAD_FLOOR);
    let contrast = (core_sum / core_n as f64 - background) / unit;
    // The band's median: neighbours touching less than half the outline do not blunt it.
    scratch.band.sort_by(f32::total_cmp);
    let band = quantile(&scratch.band, 0.5);
    let sharpness = (in_sum / in_n as f64 - band) / unit / contrast.max(1e-9);
    let rel = |s: f64, n: usize| {
        if n == 0 {
            f64::NAN
        } else {
            (s / n as f64 - background) / unit
        }
    };
    Some(Measure {
        contrast,
        snr: contrast / spread,
        sharpness,
        centroid: if ws > 0.0 { [wx / ws, wy / ws] } else { [cx, cy] },
        caps: [rel(cap_sum[0], cap_n[0]), rel(cap_sum[1], cap_n[1])],
        sectors: std::array::from_fn(|k| rel(sec_sum[k], sec_n[k])),
    })
}
