//! The plane-to-plane homography of eq. 9: normalised DLT solved as the eigenvector of AᵀA with the smallest
//! eigenvalue (eq. 10–12), the RANSAC estimator built on it, Levenberg–Marquardt refinement on the symmetric
//! transfer error, and the spread test that accepts a pair.
//!
//! Key decision: DLT runs on Hartley-normalised coordinates (centroid at 0, mean distance √2). Without it
//! AᵀA mixes entries of order 1 and of order 10⁵ (pixel²) and its smallest eigenvector is dominated by
//! rounding — the eigen-solution of the paper is only as good as that conditioning.

use crate::ransac::Estimator;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// A point correspondence: `a` in the first image maps to `b` in the second, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Point in image A.
    pub a: [f64; 2],
    /// Point in image B.
    pub b: [f64; 2],
}

/// Applies a homography to a point (with the homogeneous division); non-finite when the point maps to
/// infinity.
#[inline]
pub fn apply(h: &Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
    let w = h[(2, 0)] * p[0] + h[(2, 1)] * p[1] + h[(2, 2)];
    [
        (h[(0, 0)] * p[0] + h[(0, 1)] * p[1] + h[(0, 2)]) / w,
        (h[(1, 0)] * p[0] + h[(1, 1)] * p[1] + h[(1, 2)]) / w,
    ]
}

/// Scales `h` so that h₃₃ = 1 (or ‖h‖ = 1 when h₃₃ vanishes).
pub fn normalise_scale(h: Matrix3<f64>) -> Matrix3<f64> {
    if h[(2, 2)].abs() > 1e-12 {
        h / h[(2, 2)]
    } else {
        h / h.norm()
    }
}

/// Hartley's similarity that moves the points' centroid to 0 and their mean distance to √2.
fn hartley(points: impl Iterator<Item = [f64; 2]> + Clone) -> Option<Matrix3<f64>> {
    let n = points.clone().count() as f64;
    let (sx, sy) = points.clone().fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
    let (mx, my) = (sx / n, sy / n);
    let d = points
        .map(|p| ((p[0] - mx).powi(2) + (p[1] - my).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    if d.is_nan() || d <= 1e-12 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / d;
    Some(Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0))
}

/// Normalised DLT over `corr` (≥ 4): minimises ‖Ah‖ subject to ‖h‖ = 1 through the eigenvector of AᵀA with
/// the smallest eigenvalue (eq. 10–12). `None` for degenerate configurations.
pub fn dlt(corr: &[Correspondence]) -> Option<Matrix3<f64>> {
    dlt_iter(corr.iter().copied())
}

/// [`dlt`] over any re-iterable sequence (RANSAC passes a minimal sample without copying).
pub fn dlt_iter(corr: impl Iterator<Item = Correspondence> + Clone) -> Option<Matrix3<f64>> {
    if corr.clone().count() < 4 {
        return None;
    }
    let ta = hartley(corr.clone().map(|c| c.a))?;
    let tb = hartley(corr.clone().map(|c| c.b))?;
    // AᵀA accumulated row pair by row pair: A is 2n×9 but only its 9×9 Gram matrix is needed.
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for c in corr {
        let [x, y] = apply(&ta, c.a);
        let [xp, yp] = apply(&tb, c.b);
        let r1 = SVector::<f64, 9>::from([x, y, 1.0, 0.0, 0.0, 0.0, -xp * x, -xp * y, -xp]);
        let r2 = SVector::<f64, 9>::from([0.0, 0.0, 0.0, x, y, 1.0, -yp * x, -yp * y, -yp]);
        ata.syger(1.0, &r1, &r1, 1.0);
        ata.syger(1.0, &r2, &r2, 1.0);
    }
    ata.fill_upper_triangle_with_lower_triangle();
    let eig = ata.symmetric_eigen();
    let (k, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = eig.eigenvectors.column(k);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let h = tb.try_inverse()? * hn * ta;
    let h = normalise_scale(h);
    (h.iter().all(|v| v.is_finite()) && h.determinant().abs() > 1e-12).then_some(h)
}

/// Squared symmetric transfer error ‖b − H a‖² + ‖a − H⁻¹ b‖².
#[inline]
pub fn symmetric_transfer_sq(h: &Matrix3<f64>, h_inv: &Matrix3<f64>, c: &Correspondence) -> f64 {
    let fb = apply(h, c.a);
    let fa = apply(h_inv, c.b);
    let e = (c.b[0] - fb[0]).powi(2)
        + (c.b[1] - fb[1]).powi(2)
        + (c.a[0] - fa[0]).powi(2)
        + (c.a[1] - fa[1]).powi(2);
    if e.is_finite() { e } else { f64::INFINITY }
}

/// True when three of the four points are (nearly) collinear, relative to their spread: such a sample fits
/// a family of homographies.
fn sample_degenerate(p: [[f64; 2]; 4]) -> bool {
    let span = (0..4)
        .flat_map(|i| (0..4).map(move |j| (i, j)))
        .map(|(i, j)| (p[i][0] - p[j][0]).powi(2) + (p[i][1] - p[j][1]).powi(2))
        .fold(0.0, f64::max);
    let tri = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs()
    };
    [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]
        .iter()
        .any(|&(i, j, k)| tri(p[i], p[j], p[k]) < 1e-3 * span)
}

/// Orientation of the triangle (a, b, c): +1, −1 (or 0).
fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).signum()
}

/// The homography as a RANSAC estimator over correspondences; residual = symmetric transfer error.
#[derive(Debug, Clone, Copy, Default)]
pub struct HomographyEstimator;

impl Estimator for HomographyEstimator {
    type Model = (Matrix3<f64>, Matrix3<f64>);
    type Datum = Correspondence;
    const SAMPLE_SIZE: usize = 4;

    fn fit(&self, data: &[Correspondence], sample: &[usize]) -> Option<Self::Model> {
        let pa = [0, 1, 2, 3].map(|k| data[sample[k]].a);
        let pb = [0, 1, 2, 3].map(|k| data[sample[k]].b);
        if sample_degenerate(pa) || sample_degenerate(pb) {
            return None;
        }
        // A homography of a plane seen from one side keeps the orientation of every triangle: a sample that
        // flips one cannot be all inliers (cheap early rejection, as in OpenCV's `checkSubset`).
        for (i, j, k) in [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)] {
            if orient(pa[i], pa[j], pa[k]) != orient(pb[i], pb[j], pb[k]) {
                return None;
            }
        }
        let h = dlt_iter(sample.iter().map(|&k| data[k]))?;
        Some((h, h.try_inverse()?))
    }

    fn residuals(&self, model: &Self::Model, data: &[Correspondence], out: &mut [f64]) {
        for (o, c) in out.iter_mut().zip(data) {
            *o = symmetric_transfer_sq(&model.0, &model.1, c);
        }
    }
}

/// Projection π(M x) of homogeneous `x` and its Jacobian with respect to the 9 entries of M (row-major).
#[inline]
pub(crate) fn project_with_jacobian(m: &Matrix3<f64>, x: &Vector3<f64>) -> ([f64; 2], SMatrix<f64, 2, 9>) {
    let w = m * x;
    let iw = 1.0 / w[2];
    let p = [w[0] * iw, w[1] * iw];
    let mut j = SMatrix::<f64, 2, 9>::zeros();
    for c in 0..3 {
        j[(0, c)] = x[c] * iw;
        j[(1, 3 + c)] = x[c] * iw;
        j[(0, 6 + c)] = -p[0] * x[c] * iw;
        j[(1, 6 + c)] = -p[1] * x[c] * iw;
    }
    (p, j)
}

/// Matrix with a one at row-major entry `k`.
#[inline]
pub(crate) fn unit(k: usize) -> Matrix3<f64> {
    let mut e = Matrix3::zeros();
    e[(k / 3, k % 3)] = 1.0;
    e
}

/// Row-major flattening of a 3×3 matrix.
#[inline]
pub(crate) fn flat(m: &Matrix3<f64>) -> SVector<f64, 9> {
    SVector::<f64, 9>::from([
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)],
    ])
}

/// Levenberg–Marquardt on the symmetric transfer error over `corr`, starting from `h`, in Hartley-normalised
/// coordinates with h₃₃ fixed to 1 (8 parameters). Returns the refined homography (pixels to pixels).
pub fn refine_lm(h: &Matrix3<f64>, corr: &[Correspondence], iterations: usize) -> Matrix3<f64> {
    let (Some(ta), Some(tb)) = (
        hartley(corr.iter().map(|c| c.a)),
        hartley(corr.iter().map(|c| c.b)),
    ) else {
        return *h;
    };
    let (Some(ta_inv), Some(tb_inv)) = (ta.try_inverse(), tb.try_inverse()) else {
        return *h;
    };
    let norm: Vec<Correspondence> = corr
        .iter()
        .map(|c| Correspondence {
            a: apply(&ta, c.a),
            b: apply(&tb, c.b),
        })
        .collect();
    let mut hn = normalise_scale(tb * h * ta_inv);
    let cost = |hn: &Matrix3<f64>| -> f64 {
        match hn.try_inverse() {
            Some(inv) => norm.iter().map(|c| symmetric_transfer_sq(hn, &inv, c)).sum(),
            None => f64::INFINITY,
        }
    };
    let mut c0 = cost(&hn);
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let Some(hinv) = hn.try_inverse() else { break };
        let mut jtj = SMatrix::<f64, 8, 8>::zeros();
        let mut jtr = SVector::<f64, 8>::zeros();
        // d(H⁻¹)/dh_k = −H⁻¹ E_k H⁻¹, precomputed per parameter.
        let dinv: [SVector<f64, 9>; 8] = std::array::from_fn(|k| flat(&(-hinv * unit(k) * hinv)));
        for c in &norm {
            let (pb, jb) = project_with_jacobian(&hn, &Vector3::new(c.a[0], c.a[1], 1.0));
            let (pa, ja) = project_with_jacobian(&hinv, &Vector3::new(c.b[0], c.b[1], 1.0));
            let r = SVector::<f64, 4>::from([c.b[0] - pb[0], c.b[1] - pb[1], c.a[0] - pa[0], c.a[1] - pa[1]]);
            let mut j = SMatrix::<f64, 4, 8>::zeros();
            for k in 0..8 {
                j[(0, k)] = -jb[(0, k)];
                j[(1, k)] = -jb[(1, k)];
                let d = ja * dinv[k];
                j[(2, k)] = -d[0];
                j[(3, k)] = -d[1];
            }
            jtj += j.transpose() * j;
            jtr += j.transpose() * r;
        }
        let mut improved = false;
        for _ in 0..6 {
            let mut a = jtj;
            for k in 0..8 {
                a[(k, k)] *= 1.0 + lambda;
            }
            let Some(delta) = a.cholesky().map(|ch| ch.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let mut cand = hn;
            for k in 0..8 {
                cand[(k / 3, k % 3)] += delta[k];
            }
            let c1 = cost(&cand);
            if c1 < c0 {
                let done = (c0 - c1) < 1e-12 * c0.max(1e-300);
                hn = cand;
                c0 = c1;
                lambda = (lambda * 0.3).max(1e-9);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    normalise_scale(tb_inv * hn * ta)
}

/// Area of the convex hull of `points` (Andrew's monotone chain), pixels².
pub fn convex_hull_area(points: &[[f64; 2]]) -> f64 {
    if points.len() < 3 {
        return 0.0;
    }
    let mut p: Vec<[f64; 2]> = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross =
        |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    let n = hull.len();
    (0..n)
        .map(|i| hull[i][0] * hull[(i + 1) % n][1] - hull[(i + 1) % n][0] * hull[i][1])
        .sum::<f64>()
        .abs()
        / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> Matrix3<f64> {
        Matrix3::new(1.02, -0.15, 35.0, 0.12, 0.97, -20.0, 2e-4, -1e-4, 1.0)
    }

    fn grid(h: &Matrix3<f64>) -> Vec<Correspondence> {
        (0..6)
            .flat_map(|i| {
                (0..5).map(move |j| [40.0 + 50.0 * i as f64 + 3.0 * j as f64, 30.0 + 45.0 * j as f64])
            })
            .map(|a| Correspondence { a, b: apply(h, a) })
            .collect()
    }

    #[test]
    fn dlt_recovers_an_exact_homography_to_1e9() {
        let h = dlt(&grid(&truth())).unwrap();
        assert!((h - truth()).abs().max() < 1e-9, "{h}");
        // the minimal case too
        let c = grid(&truth());
        let h4 = dlt(&[c[0], c[5], c[24], c[29]]).unwrap();
        assert!((h4 - truth()).abs().max() < 1e-9);
    }

    #[test]
    fn lm_lowers_the_symmetric_transfer_error_on_noisy_points() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = Normal::new(0.0, 0.3).unwrap();
        let mut c = grid(&truth());
        for k in &mut c {
            k.b[0] += n.sample(&mut rng);
            k.b[1] += n.sample(&mut rng);
            k.a[0] += n.sample(&mut rng);
        }
        let cost = |h: &Matrix3<f64>| {
            c.iter()
                .map(|k| symmetric_transfer_sq(h, &h.try_inverse().unwrap(), k))
                .sum::<f64>()
        };
        let h0 = dlt(&c).unwrap();
        let h1 = refine_lm(&h0, &c, 20);
        assert!(cost(&h1) <= cost(&h0));
        let err = grid(&truth()).into_iter().map(|k| {
            let p = apply(&h1, k.a);
            ((p[0] - k.b[0]).powi(2) + (p[1] - k.b[1]).powi(2)).sqrt()
        });
        let e = (err.map(|e| e * e).sum::<f64>() / 30.0).sqrt();
        assert!(
            e < 0.5,
            "rms error {e}, dlt cost {}, lm cost {}",
            cost(&h0),
            cost(&h1)
        );
    }

    #[test]
    fn hull_area_of_a_square_with_inner_points() {
        let p = [
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 1.0],
            [0.5, 1.5],
        ];
        assert!((convex_hull_area(&p) - 4.0).abs() < 1e-12);
    }
}
