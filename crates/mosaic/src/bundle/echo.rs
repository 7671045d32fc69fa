//! The echosounder model: the first return of a beam on a quadric fitted to the tie points around it,
//! and the range terms that hold the adjustment's scale to it.

use super::camera::camera_of;
use super::solver::Problem;
use nalgebra::{Matrix6, Vector3, Vector6};
use std::collections::HashMap;

#[derive(Debug, Clone, Copy)]
pub(super) struct RangeObs {
    pub(super) cam: u32,
    pub(super) point: u32,
    /// The measured slant range from the transducer, m.
    pub(super) range: f64,
    /// Its standard deviation, m.
    pub(super) sigma: f64,
}

/// The bottom under a beam is fitted to the tie points within this many times its half-angle (the test's
/// bump: 1.15 leaves the modelled first return 0.03–2 mm long; 2 leaves up to 8 mm).
pub(super) const FIT_BEAM: f64 = 1.15;

/// For each camera with a sounding, a term for its first return: the nearest bottom inside the
/// echosounder's beam, at the current poses.
///
/// The tie points sample the bottom a few centimetres apart, too sparse for the nearest of them to be the
/// first return over a boulder's slope (the test's bump reads up to 12 mm long). So the bottom around the
/// beam is fitted by a quadric (in the camera frame, from the tie points within [`FIT_BEAM`] × its
/// half-angle: wider, and a quadric no longer follows a boulder's crown), the
/// first return is found on it by casting the beam's rays, and the term holds the tie point nearest that
/// return to its range plus their difference on the fitted bottom — the same camera–point structure as an
/// observation, refreshed each round. Too few points around the beam: the nearest tie point inside it.
pub(super) fn range_terms(prob: &Problem<'_>, q: &[Vector6<f64>], x: &[Vector3<f64>]) -> Vec<RangeObs> {
    let half = 0.5 * prob.cfg.echosounder_beam_deg.to_radians();
    let cams: Vec<_> = q.iter().map(|q| camera_of(q, &prob.offset)).collect();
    // Per camera: its points (transducer-centred camera frame) around the beam.
    let mut near: HashMap<u32, Vec<(u32, Vector3<f64>)>> = HashMap::new();
    for o in &prob.obs {
        if !prob.inp.cameras[o.cam as usize].altitude_m.is_finite() || prob.range_outliers.contains(&o.cam) {
            continue;
        }
        let (c, r) = &cams[o.cam as usize];
        // The camera looks along {V} z, the beam's axis.
        let u = r.transpose() * (x[o.point as usize] - c) - prob.echo;
        if in_fit_cone(&u, half) {
            near.entry(o.cam).or_default().push((o.point, u));
        }
    }
    let mut v: Vec<RangeObs> = near
        .into_iter()
        .filter_map(|(cam, pts)| {
            let c = &prob.inp.cameras[cam as usize];
            let measured = c.altitude_m - prob.echo.z;
            let (point, dist) = first_return(&pts, half)?;
            let sigma = if c.sigma_altitude_m > 0.0 {
                c.sigma_altitude_m.hypot(prob.cfg.sigma_first_return_m)
            } else {
                prob.cfg.sigma_altitude_m
            };
            Some(RangeObs {
                cam,
                point,
                range: measured + dist,
                sigma,
            })
        })
        .collect();
    v.sort_unstable_by_key(|r| r.cam);
    v
}

/// The range to the first return the adjustment models for an echosounder of full width `beam_deg`
/// over bottom points given in the transducer's frame (the beam along +z), m: the points within the fit's
/// cone ([`FIT_BEAM`] × the half-angle), a quadric through them and the beam's rays against it, as each
/// sounding's term is built. For benches that hold the model against a simulator's true bottom.
pub fn modelled_first_return(points: &[Vector3<f64>], beam_deg: f64) -> Option<f64> {
    let half = 0.5 * beam_deg.to_radians();
    let pts: Vec<(u32, Vector3<f64>)> = (0u32..)
        .zip(points.iter().copied())
        .filter(|(_, u)| in_fit_cone(u, half))
        .collect();
    let (p, dist) = first_return(&pts, half)?;
    Some(points[p as usize].norm() - dist)
}

/// Whether a point (transducer-centred, the beam along +z) lies in the cone the bottom under a beam of
/// half-angle `half` is fitted over ([`FIT_BEAM`] × it).
pub(super) fn in_fit_cone(u: &Vector3<f64>, half: f64) -> bool {
    u.z > 0.0 && u.z >= (FIT_BEAM * half).min(1.4).cos() * u.norm()
}

/// The first return among points around a beam (transducer-centred, the beam along +z): the point to
/// hold and how much farther it lies than the first return on the bottom fitted to them, m.
pub(super) fn first_return(pts: &[(u32, Vector3<f64>)], half: f64) -> Option<(u32, f64)> {
    let cos_half = half.cos();
    let inside = pts.iter().filter(|(_, u)| u.z >= cos_half * u.norm());
    let nearest = inside.min_by(|a, b| a.1.norm().total_cmp(&b.1.norm()))?;
    let Some(f) = fit_quadric(pts) else {
        return Some((nearest.0, 0.0));
    };
    // The beam's rays (axis and five rings out to its edge) against z = f(x, y).
    let mut best: Option<Vector3<f64>> = None;
    for ring in 0..=5 {
        let a = half * ring as f64 / 5.0;
        let n = if ring == 0 { 1 } else { 6 * ring };
        for k in 0..n {
            let az = std::f64::consts::TAU * k as f64 / n as f64;
            let d = Vector3::new(a.sin() * az.cos(), a.sin() * az.sin(), a.cos());
            if let Some(l) = f.ray(&d)
                && best.is_none_or(|b| l < b.norm())
            {
                best = Some(d * l);
            }
        }
    }
    let Some(hit) = best else {
        return Some((nearest.0, 0.0));
    };
    // The tie point nearest the return on the fitted bottom holds the term.
    let (p, u) = pts
        .iter()
        .min_by(|a, b| (a.1 - hit).norm().total_cmp(&(b.1 - hit).norm()))?;
    Some((*p, u.norm() - hit.norm()))
}

/// z = c₀ + c₁x + c₂y + c₃x² + c₄xy + c₅y² fitted to points by least squares, once refitted without those
/// off by more than three times the RMS.
pub(super) struct Quadric([f64; 6]);

pub(super) fn fit_quadric(pts: &[(u32, Vector3<f64>)]) -> Option<Quadric> {
    pub(super) const MIN_POINTS: usize = 12;
    let row = |u: &Vector3<f64>| Vector6::new(1.0, u.x, u.y, u.x * u.x, u.x * u.y, u.y * u.y);
    let solve = |use_pt: &dyn Fn(&Vector3<f64>) -> bool| -> Option<Quadric> {
        let (mut a, mut b, mut n) = (Matrix6::zeros(), Vector6::zeros(), 0);
        for (_, u) in pts.iter().filter(|(_, u)| use_pt(u)) {
            let r = row(u);
            a += r * r.transpose();
            b += r * u.z;
            n += 1;
        }
        if n < MIN_POINTS {
            return None;
        }
        let c = a.cholesky()?.solve(&b);
        Some(Quadric([c[0], c[1], c[2], c[3], c[4], c[5]]))
    };
    let q = solve(&|_| true)?;
    let res = |u: &Vector3<f64>| u.z - q.at(u.x, u.y);
    let rms = (pts.iter().map(|(_, u)| res(u).powi(2)).sum::<f64>() / pts.len() as f64).sqrt();
    solve(&|u| res(u).abs() <= 3.0 * rms + 1e-6)
}

impl Quadric {
    pub(super) fn at(&self, x: f64, y: f64) -> f64 {
        let c = &self.0;
        c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y
    }

    /// Distance along the unit ray d (from the origin) to the surface: the smallest positive root of
    /// λ d_z = f(λ d_x, λ d_y).
    pub(super) fn ray(&self, d: &Vector3<f64>) -> Option<f64> {
        let c = &self.0;
        let (a2, a1, a0) = (
            c[3] * d.x * d.x + c[4] * d.x * d.y + c[5] * d.y * d.y,
            c[1] * d.x + c[2] * d.y - d.z,
            c[0],
        );
        if a2.abs() < 1e-12 {
            return (a1.abs() > 1e-12).then(|| -a0 / a1).filter(|l| *l > 0.0);
        }
        let disc = a1 * a1 - 4.0 * a2 * a0;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        let (r1, r2) = ((-a1 - s) / (2.0 * a2), (-a1 + s) / (2.0 * a2));
        [r1.min(r2), r1.max(r2)].into_iter().find(|l| *l > 0.0)
    }
}
