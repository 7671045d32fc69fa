//! Least-squares and consensus similarities between matched points (the global part of the displacement
//! field, removed before the residual is measured).

/// The least-squares similarity `q ≈ [a −b; b a] p + t` (returns a, b, tx, ty).
pub(super) fn fit_similarity(p: &[[f64; 2]], q: &[[f64; 2]]) -> [f64; 4] {
    let n = p.len() as f64;
    let mp = p
        .iter()
        .fold([0.0, 0.0], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let mq = q
        .iter()
        .fold([0.0, 0.0], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let (mut sa, mut sb, mut den) = (0.0, 0.0, 0.0);
    for (a, b) in p.iter().zip(q) {
        let (x, y) = (a[0] - mp[0], a[1] - mp[1]);
        let (u, v) = (b[0] - mq[0], b[1] - mq[1]);
        sa += x * u + y * v;
        sb += x * v - y * u;
        den += x * x + y * y;
    }
    let (a, b) = if den > 0.0 {
        (sa / den, sb / den)
    } else {
        (1.0, 0.0)
    };
    [
        a,
        b,
        mq[0] - (a * mp[0] - b * mp[1]),
        mq[1] - (b * mp[0] + a * mp[1]),
    ]
}

pub(super) fn apply_similarity(s: &[f64; 4], p: [f64; 2]) -> [f64; 2] {
    [s[0] * p[0] - s[1] * p[1] + s[2], s[1] * p[0] + s[0] * p[1] + s[3]]
}

/// The similarity `c ↦ c + d` agreed by most matches (within `tol`), refitted on its inliers.
pub(super) fn consensus_similarity(matches: &[([f64; 2], [f64; 2])], tol: f64) -> [f64; 4] {
    let p: Vec<[f64; 2]> = matches.iter().map(|m| m.0).collect();
    let q: Vec<[f64; 2]> = matches.iter().map(|(c, d)| [c[0] + d[0], c[1] + d[1]]).collect();
    let n = p.len();
    let inliers = |s: &[f64; 4]| -> Vec<usize> {
        (0..n)
            .filter(|&k| {
                let e = apply_similarity(s, p[k]);
                (q[k][0] - e[0]).hypot(q[k][1] - e[1]) <= tol
            })
            .collect()
    };
    // A single match gives a translation hypothesis too (a small mosaic may have few coarse patches).
    let mut best: (usize, [f64; 4]) = (0, [1.0, 0.0, 0.0, 0.0]);
    let stride = (n * n / 60_000).max(1);
    for i in 0..n {
        let t = [1.0, 0.0, q[i][0] - p[i][0], q[i][1] - p[i][1]];
        let c = inliers(&t).len();
        if c > best.0 {
            best = (c, t);
        }
        for j in (i + 1..n).step_by(stride) {
            let s = fit_similarity(&[p[i], p[j]], &[q[i], q[j]]);
            let scale = s[0].hypot(s[1]);
            if !(0.5..2.0).contains(&scale) {
                continue;
            }
            let c = inliers(&s).len();
            if c > best.0 {
                best = (c, s);
            }
        }
    }
    let inl = inliers(&best.1);
    if inl.len() >= 2 {
        let pi: Vec<[f64; 2]> = inl.iter().map(|&k| p[k]).collect();
        let qi: Vec<[f64; 2]> = inl.iter().map(|&k| q[k]).collect();
        fit_similarity(&pi, &qi)
    } else {
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_similarity_fit_recovers_a_known_similarity() {
        let (a, b, tx, ty) = (1.01 * 0.3f64.cos(), 1.01 * 0.3f64.sin(), 5.0, -2.0);
        let p: Vec<[f64; 2]> = (0..20)
            .map(|k| [(k % 5) as f64 * 10.0, (k / 5) as f64 * 7.0])
            .collect();
        let q: Vec<[f64; 2]> = p
            .iter()
            .map(|v| [a * v[0] - b * v[1] + tx, b * v[0] + a * v[1] + ty])
            .collect();
        let s = fit_similarity(&p, &q);
        for (x, y) in s.iter().zip([a, b, tx, ty]) {
            assert!((x - y).abs() < 1e-9, "{s:?}");
        }
    }
}
