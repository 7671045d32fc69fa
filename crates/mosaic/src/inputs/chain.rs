//! The chain of an image sequence without navigation: each frame registered to the one before it (or,
//! when that fails, to one of the few before), each registration reduced to a similarity, and the
//! similarities composed from the first frame, so that every frame gets a place in the first frame's
//! pixels: the initial layout the pipeline then refines as if it were navigation.
//!
//! Key decision: the pairs are registered by the registration's own public pair API
//! ([`register_pair`], ungated: there is no prediction to gate with), so a chained pair is accepted by
//! the same evidence (a-contrario significance, spread, plausibility) as a navigated one; a
//! registration's homography is reduced to the least-squares similarity of its inlier points because
//! composing full homographies lets the perspective terms of every pair add up along the chain, while
//! a downward camera's frame-to-frame motion is a similarity to first order.

use crate::MosaicError;
use crate::features::{Surf, Undistorter, load_gray};
use crate::homography::Correspondence;
use crate::matching::Gate;
use crate::register::{PreparedImage, RegisterConfig, register_pair, register_pair_by_search};
use nalgebra::Matrix3;
use rayon::prelude::*;
use std::path::PathBuf;

/// How many earlier frames a frame is tried against when it does not register to its predecessor
/// (a blurred or featureless frame between two good ones).
const LOOKBACK: usize = 3;

/// Radius of the constant-velocity prediction's gate, as a fraction of the image diagonal: a frame the
/// ungated matching cannot register is matched, then searched by correlation, near where its
/// predecessor's motion repeated would put it (the vehicle's speed changes little from frame to frame;
/// on Skerki the fifth frame's motion repeated puts the sixth 100–120 px from where it registers).
const PREDICTED_GATE_FRACTION: f64 = 0.25;

/// One link of the chain: `child` registered to `parent`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ChainLink {
    /// The earlier frame.
    pub parent: usize,
    /// The later frame.
    pub child: usize,
    /// RANSAC inliers of the pair.
    pub inliers: usize,
    /// RMS of the inliers about the similarity the link keeps, pixels (the homography's own RMS is the
    /// registration's; this one says how far from a similarity the pair's motion is).
    pub similarity_rms_px: f64,
}

/// The chained layout of a sequence.
#[derive(Debug, Clone)]
pub struct Chain {
    /// Per frame, its undistorted pixels → the first chained frame's undistorted pixels (a similarity);
    /// `None` for a frame that could not be read or chained.
    pub to_root: Vec<Option<Matrix3<f64>>>,
    /// The links that placed the frames, in the order they were made.
    pub links: Vec<ChainLink>,
    /// Frames left out, with the reason.
    pub left_out: Vec<(usize, String)>,
}

/// The least-squares similarity taking each correspondence's `b` to its `a` (x' = p x − q y + tx,
/// y' = q x + p y + ty), and the RMS of the residuals, pixels; `None` for fewer than two distinct points.
pub fn similarity_b_to_a(points: &[Correspondence]) -> Option<(Matrix3<f64>, f64)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mean = |f: &dyn Fn(&Correspondence) -> [f64; 2]| {
        let s = points.iter().fold([0.0, 0.0], |s, c| {
            let p = f(c);
            [s[0] + p[0], s[1] + p[1]]
        });
        [s[0] / n, s[1] / n]
    };
    let (ma, mb) = (mean(&|c| c.a), mean(&|c| c.b));
    let (mut sxx, mut p, mut q) = (0.0, 0.0, 0.0);
    for c in points {
        let (x, y) = (c.b[0] - mb[0], c.b[1] - mb[1]);
        let (u, v) = (c.a[0] - ma[0], c.a[1] - ma[1]);
        sxx += x * x + y * y;
        p += x * u + y * v;
        q += x * v - y * u;
    }
    if sxx <= f64::EPSILON {
        return None;
    }
    let (p, q) = (p / sxx, q / sxx);
    let t = [ma[0] - (p * mb[0] - q * mb[1]), ma[1] - (q * mb[0] + p * mb[1])];
    let s = Matrix3::new(p, -q, t[0], q, p, t[1], 0.0, 0.0, 1.0);
    let ss: f64 = points
        .iter()
        .map(|c| {
            let r = crate::homography::apply(&s, c.b);
            (r[0] - c.a[0]).powi(2) + (r[1] - c.a[1]).powi(2)
        })
        .sum();
    Some((s, (ss / n).sqrt()))
}

/// Chains `files` in their order: every frame prepared as the registration prepares it (undistorted by
/// `camera`, illumination-normalised, SURF), each registered to its predecessor, or to one of the
/// [`LOOKBACK`] before it; frames of the first chained frame's piece get their place, and a frame that
/// links to no earlier one starts a new piece. Only the largest piece is kept: a piece no registration
/// links to the rest has no place relative to it without navigation; the others are left out with the
/// reason. `progress(done, total)` counts the pairs registered.
pub fn chain(
    files: &[PathBuf],
    camera: &types::CameraModel,
    cfg: &RegisterConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Chain {
    let und = Undistorter::new(camera);
    let und = (!und.is_identity()).then_some(und);
    let detector = Surf::new(cfg.surf.clone());
    let prepared: Vec<Result<PreparedImage, MosaicError>> = files
        .par_iter()
        .map(|f| {
            let raw = load_gray(f)?;
            if (raw.width(), raw.height()) != (camera.width as usize, camera.height as usize) {
                return Err(MosaicError::BadInput(format!(
                    "{}×{} px, but the camera is {}×{}",
                    raw.width(),
                    raw.height(),
                    camera.width,
                    camera.height
                )));
            }
            PreparedImage::new(&raw, und.as_ref(), &detector, cfg)
        })
        .collect();
    let n = files.len();
    let total = n.saturating_sub(1);
    let done = std::sync::atomic::AtomicUsize::new(0);
    // The consecutive pairs in parallel, then the look-back for the frames whose predecessor failed.
    let consecutive: Vec<Option<(ChainLink, Matrix3<f64>)>> = (0..total)
        .into_par_iter()
        .map(|i| {
            let r = pair_similarity(&prepared, i, i + 1, cfg);
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(d, total);
            r
        })
        .collect();
    let mut to_parent: Vec<Option<(ChainLink, Matrix3<f64>)>> = vec![None; n];
    for (i, c) in consecutive.into_iter().enumerate() {
        to_parent[i + 1] = c;
    }
    for j in 1..n {
        if to_parent[j].is_some() || prepared[j].is_err() {
            continue;
        }
        to_parent[j] = (2..=LOOKBACK.min(j)).find_map(|back| pair_similarity(&prepared, j - back, j, cfg));
        if to_parent[j].is_none() {
            // The predecessor's motion (its pixels → its parent's) repeated: j−1's pixels → j's.
            let gate = to_parent[j - 1]
                .as_ref()
                .and_then(|(_, s)| s.try_inverse())
                .map(|homography| Gate {
                    homography,
                    radius_px: PREDICTED_GATE_FRACTION
                        * f64::from(camera.width).hypot(f64::from(camera.height)),
                });
            if let Some(g) = gate {
                to_parent[j] = predicted_similarity(&prepared, j - 1, j, &g, cfg);
            }
        }
    }
    // Pieces: a frame without a parent starts one.
    let mut piece = vec![usize::MAX; n];
    let mut to_root: Vec<Option<Matrix3<f64>>> = vec![None; n];
    let mut links = Vec::new();
    let mut left_out = Vec::new();
    let mut pieces = 0;
    for j in 0..n {
        if let Err(e) = &prepared[j] {
            left_out.push((j, e.to_string()));
            continue;
        }
        match &to_parent[j] {
            Some((link, s)) if piece[link.parent] != usize::MAX => {
                piece[j] = piece[link.parent];
                to_root[j] = to_root[link.parent].map(|r| r * s);
                links.push(link.clone());
            }
            _ => {
                piece[j] = pieces;
                pieces += 1;
                to_root[j] = Some(Matrix3::identity());
            }
        }
    }
    let mut size = vec![0usize; pieces];
    for &p in piece.iter().filter(|&&p| p != usize::MAX) {
        size[p] += 1;
    }
    // The largest piece, the earliest on a tie.
    let main = (0..pieces).max_by_key(|&p| (size[p], std::cmp::Reverse(p)));
    for j in 0..n {
        if piece[j] != usize::MAX && Some(piece[j]) != main {
            left_out.push((
                j,
                format!(
                    "registers to none of the {LOOKBACK} frames before it, nor they to the main sequence: \
                     without navigation its piece of {} frames has no place beside the other {}",
                    size[piece[j]],
                    main.map_or(0, |m| size[m])
                ),
            ));
            to_root[j] = None;
        }
    }
    left_out.sort_by_key(|(j, _)| *j);
    // The main piece's first frame is the root: its pixels are the layout's.
    if let Some(inv) = (0..n)
        .find(|&j| to_root[j].is_some())
        .and_then(|root| to_root[root].and_then(|r| r.try_inverse()))
    {
        for t in to_root.iter_mut().flatten() {
            *t = inv * *t;
        }
    }
    links.retain(|l| to_root[l.child].is_some());
    Chain {
        to_root,
        links,
        left_out,
    }
}

/// Registers `j` to `i` near `gate`'s prediction: gated matching, then the correlation search
/// ([`register_pair_by_search`]).
fn predicted_similarity(
    prepared: &[Result<PreparedImage, MosaicError>],
    i: usize,
    j: usize,
    gate: &Gate,
    cfg: &RegisterConfig,
) -> Option<(ChainLink, Matrix3<f64>)> {
    let (Ok(a), Ok(b)) = (&prepared[i], &prepared[j]) else {
        return None;
    };
    let seed = cfg.seed ^ (((i as u64) << 32) | j as u64);
    let search = RegisterConfig {
        search_max_radius_px: gate.radius_px,
        ..cfg.clone()
    };
    let reg = register_pair(a, b, Some(gate), cfg, seed)
        .or_else(|_| register_pair_by_search(a, b, gate, &search))
        .ok()?;
    let (s, rms) = similarity_b_to_a(&reg.points)?;
    Some((
        ChainLink {
            parent: i,
            child: j,
            inliers: reg.inliers,
            similarity_rms_px: rms,
        },
        s,
    ))
}

/// Registers `j` to `i` and returns the link and the similarity `j` pixels → `i` pixels.
fn pair_similarity(
    prepared: &[Result<PreparedImage, MosaicError>],
    i: usize,
    j: usize,
    cfg: &RegisterConfig,
) -> Option<(ChainLink, Matrix3<f64>)> {
    let (Ok(a), Ok(b)) = (&prepared[i], &prepared[j]) else {
        return None;
    };
    let reg = register_pair(a, b, None, cfg, cfg.seed ^ (((i as u64) << 32) | j as u64)).ok()?;
    let (s, rms) = similarity_b_to_a(&reg.points)?;
    Some((
        ChainLink {
            parent: i,
            child: j,
            inliers: reg.inliers,
            similarity_rms_px: rms,
        },
        s,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_similarity_of_exact_points_is_exact() {
        let truth = Matrix3::new(0.9, -0.2, 12.0, 0.2, 0.9, -3.0, 0.0, 0.0, 1.0);
        let points: Vec<Correspondence> = [[0.0, 0.0], [100.0, 0.0], [30.0, 80.0], [200.0, 150.0]]
            .iter()
            .map(|&b| Correspondence {
                a: crate::homography::apply(&truth, b),
                b,
            })
            .collect();
        let (s, rms) = similarity_b_to_a(&points).unwrap();
        assert!((s - truth).abs().max() < 1e-9, "{s}");
        assert!(rms < 1e-9);
        assert!(similarity_b_to_a(&points[..1]).is_none());
    }
}
