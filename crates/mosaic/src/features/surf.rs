//! SURF (Bay, Tuytelaars & Van Gool 2006), as §5.1 of the paper uses it: the fast-Hessian detector on an
//! integral image over octaves of box filters, a dominant orientation from Haar responses in a sliding 60°
//! window, and the 64-d descriptor of 4×4 sub-regions × (Σdx, Σdy, Σ|dx|, Σ|dy|).
//!
//! Written here rather than taken from a crate: no maintained Rust crate implements SURF (imageproc and kornia
//! carry FAST/ORB/AKAZE-like detectors only), and the paper names SURF.

use super::image::{GrayImage, IntegralImage};
use super::{Descriptor, FeatureDetector, FeatureSet, Keypoint};
use serde::{Deserialize, Serialize};

/// Parameters of the fast-Hessian detector and the descriptor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurfConfig {
    /// Octaves of box-filter sizes (octave o uses 4 filters of sizes 3·(2^(o+1)·(k+1)+1), k = 0..3).
    pub octaves: usize,
    /// Sampling step of the first octave, pixels (doubles each octave). 1 keeps the finest features of small
    /// images; 2 is Bay's default and halves the cost.
    pub initial_step: usize,
    /// Minimum determinant-of-Hessian response (intensities normalised to about [0, 1]).
    pub hessian_threshold: f32,
    /// When fewer than `min_features` pass `hessian_threshold` (a nearly uniform bottom: clear water over
    /// smooth sediment, where the texture is faint but real), features down to this response are kept too.
    pub hessian_floor: f32,
    /// See `hessian_floor`.
    pub min_features: usize,
    /// At most this many features per image, the strongest, spread over a grid …
    pub max_features: usize,
    /// … or this many per megapixel when that is more: a bigger frame of the same bottom shows more of it
    /// at the same detail (or the same area at finer detail), and a fixed budget would leave each of its
    /// regions fewer features than the overlap with a neighbour two frames away needs.
    pub features_per_mpx: usize,
    /// Grid cells across and down used to spread the kept features (turbid images concentrate texture).
    pub spread_grid: [usize; 2],
    /// Skip the orientation (U-SURF): valid only when the images keep their heading.
    pub upright: bool,
}

impl Default for SurfConfig {
    fn default() -> Self {
        Self {
            octaves: 4,
            initial_step: 2,
            hessian_threshold: 2e-4,
            hessian_floor: 5e-5,
            min_features: 500,
            max_features: 1000,
            features_per_mpx: 4000,
            spread_grid: [8, 6],
            upright: false,
        }
    }
}

impl SurfConfig {
    /// How many features an image of `width` × `height` pixels keeps.
    pub fn budget(&self, width: usize, height: usize) -> usize {
        let mpx = (width * height) as f64 * 1e-6;
        self.max_features
            .max((self.features_per_mpx as f64 * mpx).round() as usize)
    }
}

/// The SURF detector + descriptor.
#[derive(Debug, Clone, Default)]
pub struct Surf {
    /// Its parameters.
    pub config: SurfConfig,
}

impl Surf {
    /// A SURF with these parameters.
    pub fn new(config: SurfConfig) -> Self {
        Self { config }
    }
}

/// One layer of the scale space: determinant-of-Hessian responses and Laplacian signs on a grid.
struct ResponseLayer {
    width: usize,
    height: usize,
    step: usize,
    filter: usize,
    response: Vec<f32>,
    laplacian_positive: Vec<bool>,
}

impl ResponseLayer {
    fn compute(ii: &IntegralImage, step: usize, filter: usize) -> Self {
        let width = ii.width() / step;
        let height = ii.height() / step;
        let mut response = vec![0.0f32; width * height];
        let mut laplacian_positive = vec![false; width * height];
        let l = (filter / 3) as i64;
        let b = ((filter - 1) / 2) as i64;
        let w = filter as i64;
        let inv_area = 1.0 / (w * w) as f64;
        let s = ii.width() as i64 + 1;
        // Every box of the filter at offset (dx, dy, bw, bh) from the centre becomes four constant offsets into
        // the integral image; only centres whose whole filter lies inside the image are evaluated (the others
        // are within the non-maximum suppression's border and never used), so the inner loop has no clamps.
        let corners = |dx: i64, dy: i64, bw: i64, bh: i64| -> [i64; 4] {
            [
                (dy + bh) * s + dx + bw,
                dy * s + dx + bw,
                (dy + bh) * s + dx,
                dy * s + dx,
            ]
        };
        let xx_all = corners(-b, -l + 1, w, 2 * l - 1);
        let xx_mid = corners(-l / 2, -l + 1, l, 2 * l - 1);
        let yy_all = corners(-l + 1, -b, 2 * l - 1, w);
        let yy_mid = corners(-l + 1, -l / 2, 2 * l - 1, l);
        let xy = [
            corners(-l, -l, l, l),
            corners(1, 1, l, l),
            corners(1, -l, l, l),
            corners(-l, 1, l, l),
        ];
        let data = ii.data();
        let sum = |base: i64, c: &[i64; 4]| -> f64 {
            data[(base + c[0]) as usize] - data[(base + c[1]) as usize] - data[(base + c[2]) as usize]
                + data[(base + c[3]) as usize]
        };
        let lo = (b + 1) as usize;
        let (x_hi, y_hi) = (ii.width() as i64 - b - 1, ii.height() as i64 - b - 1);
        for gy in lo.div_ceil(step)..height {
            let r = (gy * step) as i64;
            if r > y_hi {
                break;
            }
            for gx in lo.div_ceil(step)..width {
                let c = (gx * step) as i64;
                if c > x_hi {
                    break;
                }
                let base = r * s + c;
                let dxx = sum(base, &xx_all) - 3.0 * sum(base, &xx_mid);
                let dyy = sum(base, &yy_all) - 3.0 * sum(base, &yy_mid);
                let dxy = sum(base, &xy[0]) + sum(base, &xy[1]) - sum(base, &xy[2]) - sum(base, &xy[3]);
                let (dxx, dyy, dxy) = (dxx * inv_area, dyy * inv_area, dxy * inv_area);
                let k = gy * width + gx;
                response[k] = (dxx * dyy - 0.81 * dxy * dxy) as f32;
                laplacian_positive[k] = dxx + dyy >= 0.0;
            }
        }
        Self {
            width,
            height,
            step,
            filter,
            response,
            laplacian_positive,
        }
    }

    #[inline]
    fn at(&self, x: usize, y: usize) -> f32 {
        self.response[y * self.width + x]
    }
}

/// Haar wavelet responses along x (right half minus left half) and y (bottom half minus top half) of side
/// `s` centred at (x, y). Inside the image the two share the window's corners: 8 reads instead of 16.
#[inline]
fn haar_xy(ii: &IntegralImage, x: i64, y: i64, s: i64) -> (f64, f64) {
    let h = s / 2;
    let (x0, y0) = (x - h, y - h);
    let inside = x0 >= 0 && y0 >= 0 && x0 + s <= ii.width() as i64 && y0 + s <= ii.height() as i64;
    if !inside || s != 2 * h || h < 1 {
        return (
            ii.box_sum(x, y - h, h, s) - ii.box_sum(x - h, y - h, h, s),
            ii.box_sum(x - h, y, s, h) - ii.box_sum(x - h, y - h, s, h),
        );
    }
    // s = 2h (the callers' sides are even): the window is the 3 × 3 corner grid of step h, centre unused.
    let st = ii.width() + 1;
    let d = ii.data();
    let at = |cx: i64, cy: i64| d[cy as usize * st + cx as usize];
    let (x1, x2, y1, y2) = (x0 + h, x0 + 2 * h, y0 + h, y0 + 2 * h);
    let (a00, a10, a20) = (at(x0, y0), at(x1, y0), at(x2, y0));
    let (a01, a21) = (at(x0, y1), at(x2, y1));
    let (a02, a12, a22) = (at(x0, y2), at(x1, y2), at(x2, y2));
    let right = a22 - a20 - a12 + a10;
    let left = a12 - a10 - a02 + a00;
    let bottom = a22 - a21 - a02 + a01;
    let top = a21 - a20 - a01 + a00;
    (right - left, bottom - top)
}

/// Gaussian weights of the orientation's sample grid, (i, j) in −6..=6 (σ = 2.5 grid steps).
fn orientation_weights() -> &'static [[f64; 13]; 13] {
    static W: std::sync::OnceLock<[[f64; 13]; 13]> = std::sync::OnceLock::new();
    W.get_or_init(|| {
        std::array::from_fn(|j| {
            std::array::from_fn(|i| {
                let (i, j) = (i as f64 - 6.0, j as f64 - 6.0);
                (-(i * i + j * j) / (2.0 * 2.5 * 2.5)).exp()
            })
        })
    })
}

/// Gaussian weights of the descriptor's 20 × 20 samples (σ = 3.3 s: independent of the scale s).
fn descriptor_weights() -> &'static [[f64; 20]; 20] {
    static W: std::sync::OnceLock<[[f64; 20]; 20]> = std::sync::OnceLock::new();
    W.get_or_init(|| {
        std::array::from_fn(|l| {
            std::array::from_fn(|k| {
                let (u, v) = (k as f64 - 9.5, l as f64 - 9.5);
                (-(u * u + v * v) / (2.0 * 3.3 * 3.3)).exp()
            })
        })
    })
}

impl FeatureDetector for Surf {
    fn name(&self) -> String {
        let c = &self.config;
        format!(
            "surf64-o{}-s{}-t{:e}-f{:e}-m{}-n{}-d{}-g{}x{}-u{}",
            c.octaves,
            c.initial_step,
            c.hessian_threshold,
            c.hessian_floor,
            c.min_features,
            c.max_features,
            c.features_per_mpx,
            c.spread_grid[0],
            c.spread_grid[1],
            c.upright
        )
    }

    fn detect(&self, image: &GrayImage) -> FeatureSet {
        let ii = IntegralImage::new(image);
        let cfg = &self.config;
        let floor = cfg.hessian_floor.min(cfg.hessian_threshold);
        let mut kps = detect_keypoints(&ii, cfg, floor);
        if kps.iter().filter(|k| k.response > cfg.hessian_threshold).count() >= cfg.min_features {
            kps.retain(|k| k.response > cfg.hessian_threshold);
        }
        let budget = self.config.budget(image.width(), image.height());
        select_spread(&mut kps, image.width(), image.height(), budget, &self.config);
        // Described in row-major order of bands a few descriptor windows tall: each keypoint's Haar
        // samples then read integral-image rows its predecessors have just brought into the cache (in
        // the order of their responses they jump across the whole image, several times the cache, and
        // the Haar reads were the largest cost of a pair). The set keeps the order of the responses.
        let band = 64.0;
        let mut order: Vec<usize> = (0..kps.len()).collect();
        order.sort_by(|&p, &q| {
            let (p, q) = (&kps[p], &kps[q]);
            ((p.y / band) as i64)
                .cmp(&((q.y / band) as i64))
                .then(p.x.total_cmp(&q.x))
                .then(p.y.total_cmp(&q.y))
        });
        let mut descriptors = vec![[0.0f32; 64]; kps.len()];
        for k in order {
            let kp = &mut kps[k];
            if !self.config.upright {
                kp.orientation_rad = orientation(&ii, kp);
            }
            descriptors[k] = descriptor(&ii, kp);
        }
        FeatureSet {
            keypoints: kps,
            descriptors,
        }
    }
}

fn detect_keypoints(ii: &IntegralImage, cfg: &SurfConfig, threshold: f32) -> Vec<Keypoint> {
    let mut out = Vec::new();
    let step0 = cfg.initial_step.max(1);
    for o in 0..cfg.octaves {
        let step = step0 << o;
        if ii.width() / step < 8 || ii.height() / step < 8 {
            break;
        }
        let layers: Vec<ResponseLayer> = (0..4)
            .map(|k| ResponseLayer::compute(ii, step, 3 * ((1 << (o + 1)) * (k + 1) + 1)))
            .collect();
        for m in 1..3 {
            let (bot, mid, top) = (&layers[m - 1], &layers[m], &layers[m + 1]);
            // One grid step beyond the largest filter, so that every neighbour read below was computed.
            let border = (top.filter / 2 + 1).div_ceil(step) + 1;
            if mid.width <= 2 * border || mid.height <= 2 * border {
                continue;
            }
            for y in border..mid.height - border {
                for x in border..mid.width - border {
                    let v = mid.at(x, y);
                    if v <= threshold || !is_local_max(v, x, y, bot, mid, top) {
                        continue;
                    }
                    if let Some(kp) = interpolate(x, y, bot, mid, top) {
                        out.push(kp);
                    }
                }
            }
        }
    }
    out
}

#[inline]
fn is_local_max(
    v: f32,
    x: usize,
    y: usize,
    bot: &ResponseLayer,
    mid: &ResponseLayer,
    top: &ResponseLayer,
) -> bool {
    for layer in [bot, mid, top] {
        for yy in y - 1..=y + 1 {
            for xx in x - 1..=x + 1 {
                if std::ptr::eq(layer, mid) && xx == x && yy == y {
                    continue;
                }
                if layer.at(xx, yy) >= v {
                    return false;
                }
            }
        }
    }
    true
}

/// Quadratic fit of the response in (x, y, scale) around a discrete maximum (Brown & Lowe 2002).
fn interpolate(
    x: usize,
    y: usize,
    bot: &ResponseLayer,
    mid: &ResponseLayer,
    top: &ResponseLayer,
) -> Option<Keypoint> {
    let v = mid.at(x, y) as f64;
    let r = |l: &ResponseLayer, dx: isize, dy: isize| {
        l.at((x as isize + dx) as usize, (y as isize + dy) as usize) as f64
    };
    let dx = (r(mid, 1, 0) - r(mid, -1, 0)) / 2.0;
    let dy = (r(mid, 0, 1) - r(mid, 0, -1)) / 2.0;
    let ds = (r(top, 0, 0) - r(bot, 0, 0)) / 2.0;
    let dxx = r(mid, 1, 0) + r(mid, -1, 0) - 2.0 * v;
    let dyy = r(mid, 0, 1) + r(mid, 0, -1) - 2.0 * v;
    let dss = r(top, 0, 0) + r(bot, 0, 0) - 2.0 * v;
    let dxy = (r(mid, 1, 1) - r(mid, -1, 1) - r(mid, 1, -1) + r(mid, -1, -1)) / 4.0;
    let dxs = (r(top, 1, 0) - r(top, -1, 0) - r(bot, 1, 0) + r(bot, -1, 0)) / 4.0;
    let dys = (r(top, 0, 1) - r(top, 0, -1) - r(bot, 0, 1) + r(bot, 0, -1)) / 4.0;
    let h = nalgebra::Matrix3::new(dxx, dxy, dxs, dxy, dyy, dys, dxs, dys, dss);
    let off = -h.try_inverse()? * nalgebra::Vector3::new(dx, dy, ds);
    if off.iter().any(|o| o.abs() >= 0.5 || !o.is_finite()) {
        return None;
    }
    let step = mid.step as f64;
    let filter = mid.filter as f64 + off[2] * (mid.filter - bot.filter) as f64;
    Some(Keypoint {
        x: (x as f64 + off[0]) * step,
        y: (y as f64 + off[1]) * step,
        scale: 1.2 * filter / 9.0,
        orientation_rad: 0.0,
        response: v as f32,
        laplacian_positive: mid.laplacian_positive[y * mid.width + x],
    })
}

/// Keeps the strongest `budget`, at most a fair share per grid cell first so that a bright, textured
/// corner of a turbid image does not take them all.
fn select_spread(kps: &mut Vec<Keypoint>, width: usize, height: usize, budget: usize, cfg: &SurfConfig) {
    kps.sort_by(|a, b| b.response.total_cmp(&a.response));
    if kps.len() <= budget {
        return;
    }
    let [gx, gy] = [cfg.spread_grid[0].max(1), cfg.spread_grid[1].max(1)];
    let cap = budget.div_ceil(gx * gy);
    let mut count = vec![0usize; gx * gy];
    let mut keep = vec![false; kps.len()];
    let mut kept = 0;
    for (k, kp) in kps.iter().enumerate() {
        let cx = ((kp.x / width as f64 * gx as f64) as usize).min(gx - 1);
        let cy = ((kp.y / height as f64 * gy as f64) as usize).min(gy - 1);
        if count[cy * gx + cx] < cap && kept < budget {
            count[cy * gx + cx] += 1;
            keep[k] = true;
            kept += 1;
        }
    }
    for k in keep.iter_mut() {
        if kept >= budget {
            break;
        }
        if !*k {
            *k = true;
            kept += 1;
        }
    }
    let mut it = keep.iter();
    kps.retain(|_| *it.next().unwrap_or(&false));
}

/// Nearest integer of a pixel coordinate (halves away from zero for the coordinates of an image and its
/// border, > −2²⁰): a cast, not `f64::round`, which is a libm call on the baseline x86-64 target and was a
/// tenth of the descriptor's time.
#[inline]
fn round_px(v: f64) -> i64 {
    const OFFSET: f64 = (1u64 << 20) as f64;
    (v + (OFFSET + 0.5)) as i64 - (1i64 << 20)
}

/// One turn of [`pseudo_angle`].
const PSEUDO_TURN: f64 = 4.0;

/// A monotonic stand-in for the angle of (x, y) in [0, 2π): in [0, 4), 0 along +x, 1 along +y, 2
/// along −x, 3 along −y (the "diamond angle"). Sorting and windowing by it is sorting and windowing by
/// the angle, at the cost of a division instead of an `atan2`; the zero vector is at 0, as atan2 puts it.
#[inline]
fn pseudo_angle(x: f64, y: f64) -> f64 {
    let l1 = x.abs() + y.abs();
    if l1 == 0.0 {
        return 0.0;
    }
    let p = y / l1;
    if x < 0.0 {
        2.0 - p
    } else if y < 0.0 {
        PSEUDO_TURN + p
    } else {
        p
    }
}

/// The orientation's sliding windows: starts every 0.15 rad round the circle, each [start, start + π/3),
/// as pseudo-angles (a window ending past a full turn ends past [`PSEUDO_TURN`]).
fn orientation_windows() -> &'static [(f64, f64)] {
    static W: std::sync::OnceLock<Vec<(f64, f64)>> = std::sync::OnceLock::new();
    W.get_or_init(|| {
        let two_pi = std::f64::consts::TAU;
        let at = |a: f64| {
            let turns = (a / two_pi).floor();
            let r = a - turns * two_pi;
            pseudo_angle(r.cos(), r.sin()) + turns * PSEUDO_TURN
        };
        let mut out = Vec::new();
        let mut start = 0.0;
        while start < two_pi {
            out.push((at(start), at(start + std::f64::consts::FRAC_PI_3)));
            start += 0.15;
        }
        out
    })
}

/// Dominant orientation: Haar responses of side 4s at the points of radius 6s, Gaussian (σ = 2.5s) weighted,
/// summed in a 60° window slid around the circle; the longest sum gives the angle.
///
/// The responses are sorted by angle once and each window's sum is a difference of prefix sums over the
/// sorted circle (taken twice round), so the 42 windows cost one sort instead of 42 passes over them.
fn orientation(ii: &IntegralImage, kp: &Keypoint) -> f64 {
    const N: usize = 109;
    let s = round_px(kp.scale).max(1);
    let (xc, yc) = (round_px(kp.x), round_px(kp.y));
    let weights = orientation_weights();
    let mut resp = [(0.0f64, 0.0f64, 0.0f64); N];
    let mut n = 0;
    for j in -6i64..=6 {
        for i in -6i64..=6 {
            if i * i + j * j >= 36 {
                continue;
            }
            let g = weights[(j + 6) as usize][(i + 6) as usize];
            let (hx, hy) = haar_xy(ii, xc + i * s, yc + j * s, 4 * s);
            let (rx, ry) = (g * hx, g * hy);
            resp[n] = (rx, ry, pseudo_angle(rx, ry));
            n += 1;
        }
    }
    let resp = &mut resp[..n];
    resp.sort_unstable_by(|p, q| p.2.total_cmp(&q.2));
    // Prefix sums over the circle twice round: entry k + n is entry k one turn later.
    let mut angle = [0.0f64; 2 * N + 1];
    let mut px = [0.0f64; 2 * N + 1];
    let mut py = [0.0f64; 2 * N + 1];
    for k in 0..2 * n {
        let (rx, ry, a) = resp[k % n];
        angle[k] = if k < n { a } else { a + PSEUDO_TURN };
        px[k + 1] = px[k] + rx;
        py[k + 1] = py[k] + ry;
    }
    angle[2 * n] = f64::INFINITY;
    let (mut best, mut best_ang) = (0.0, 0.0);
    let (mut lo, mut hi) = (0usize, 0usize);
    for &(start, end) in orientation_windows() {
        // The window is the angles in [start, start + π/3), as pseudo-angles.
        while lo < n && angle[lo] < start {
            lo += 1;
        }
        hi = hi.max(lo);
        while angle[hi] < end {
            hi += 1;
        }
        let (sx, sy) = (px[hi] - px[lo], py[hi] - py[lo]);
        let m = sx * sx + sy * sy;
        if m > best {
            best = m;
            best_ang = sy.atan2(sx);
        }
    }
    best_ang
}

/// The 64-d descriptor on a 20s × 20s window rotated to the keypoint's orientation.
fn descriptor(ii: &IntegralImage, kp: &Keypoint) -> Descriptor {
    let mut d = [0.0f32; 64];
    let s = kp.scale;
    let (c, sn) = (kp.orientation_rad.cos(), kp.orientation_rad.sin());
    let haar = (2 * round_px(s)).max(2);
    let weights = descriptor_weights();
    for (l, row) in weights.iter().enumerate() {
        let v = (l as f64 - 9.5) * s;
        for (k, &g) in row.iter().enumerate() {
            let u = (k as f64 - 9.5) * s;
            let x = round_px(kp.x + u * c - v * sn);
            let y = round_px(kp.y + u * sn + v * c);
            let (rx, ry) = haar_xy(ii, x, y, haar);
            let du = (g * (rx * c + ry * sn)) as f32;
            let dv = (g * (-rx * sn + ry * c)) as f32;
            let bin = ((l / 5) * 4 + k / 5) * 4;
            d[bin] += du;
            d[bin + 1] += dv;
            d[bin + 2] += du.abs();
            d[bin + 3] += dv.abs();
        }
    }
    let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt();
    if norm > 0.0 {
        d.iter_mut().for_each(|v| *v /= norm);
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sliding 60° window summed directly, for every start: what the prefix sums must reproduce.
    fn orientation_by_direct_sums(ii: &IntegralImage, kp: &Keypoint) -> f64 {
        let s = kp.scale.round().max(1.0) as i64;
        let (xc, yc) = (kp.x.round() as i64, kp.y.round() as i64);
        let two_pi = std::f64::consts::TAU;
        let mut resp = Vec::new();
        for j in -6i64..=6 {
            for i in -6i64..=6 {
                if i * i + j * j < 36 {
                    let g = orientation_weights()[(j + 6) as usize][(i + 6) as usize];
                    let (hx, hy) = haar_xy(ii, xc + i * s, yc + j * s, 4 * s);
                    resp.push((g * hx, g * hy, (g * hy).atan2(g * hx).rem_euclid(two_pi)));
                }
            }
        }
        let (mut best, mut best_ang, mut start) = (0.0, 0.0, 0.0);
        while start < two_pi {
            let (mut sx, mut sy) = (0.0, 0.0);
            for &(rx, ry, a) in &resp {
                if (a - start).rem_euclid(two_pi) < std::f64::consts::FRAC_PI_3 {
                    sx += rx;
                    sy += ry;
                }
            }
            if sx * sx + sy * sy > best {
                best = sx * sx + sy * sy;
                best_ang = f64::atan2(sy, sx);
            }
            start += 0.15;
        }
        best_ang
    }

    #[test]
    fn orientation_by_prefix_sums_equals_the_direct_window_sums() {
        let img = GrayImage::from_fn(120, 100, |x, y| {
            let (x, y) = (x as f32, y as f32);
            (0.5 + 0.3 * (0.31 * x + 0.17 * y).sin() * (0.07 * x * y / 50.0).cos() + 0.1 * (0.9 * y).sin())
                .clamp(0.0, 1.0)
        });
        let ii = IntegralImage::new(&img);
        let mut n = 0;
        for (x, y, scale) in [
            (60.0, 50.0, 1.6),
            (30.5, 40.2, 2.4),
            (90.0, 70.0, 3.2),
            (10.0, 12.0, 1.2),
        ] {
            let kp = Keypoint {
                x,
                y,
                scale,
                orientation_rad: 0.0,
                response: 1.0,
                laplacian_positive: true,
            };
            let (fast, direct) = (orientation(&ii, &kp), orientation_by_direct_sums(&ii, &kp));
            assert!(
                (fast - direct).abs() < 1e-9,
                "({x}, {y}) s {scale}: {fast} vs {direct}"
            );
            n += 1;
        }
        assert_eq!(n, 4);
    }

    #[test]
    fn shared_corner_haar_equals_the_two_box_sums_inside_and_at_the_border() {
        let img = GrayImage::from_fn(37, 29, |x, y| {
            ((x * 7 + y * 13) % 11) as f32 / 11.0 + (x * y) as f32 * 1e-3
        });
        let ii = IntegralImage::new(&img);
        let mut fast = 0;
        for s in [2i64, 4, 6, 8, 12] {
            for y in -3..32 {
                for x in -3..40 {
                    let h = s / 2;
                    let rx = ii.box_sum(x, y - h, h, s) - ii.box_sum(x - h, y - h, h, s);
                    let ry = ii.box_sum(x - h, y, s, h) - ii.box_sum(x - h, y - h, s, h);
                    let (hx, hy) = haar_xy(&ii, x, y, s);
                    assert!(
                        (hx - rx).abs() < 1e-9 && (hy - ry).abs() < 1e-9,
                        "({x}, {y}) s {s}"
                    );
                    fast += usize::from(x - h >= 0 && y - h >= 0 && x + h <= 37 && y + h <= 29);
                }
            }
        }
        assert!(fast > 1000, "the shared-corner path was exercised {fast} times");
    }
}
