//! The multigrid Poisson solver against manufactured solutions: it must reach the discrete solution, the
//! residual must fall by a fixed factor per V-cycle, and the work must grow linearly with the grid.

use inspecsub_mosaic as mosaic;
use mosaic::poisson::{CellKind, PoissonConfig, PoissonSolver, apply_operator};
use std::f64::consts::PI;

fn rms(a: &[f32], b: &[f32], kind: &[CellKind]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for i in 0..a.len() {
        if kind[i] == CellKind::Free {
            s += ((a[i] - b[i]) as f64).powi(2);
            n += 1;
        }
    }
    (s / n as f64).sqrt()
}

fn remove_mean(v: &mut [f32], kind: &[CellKind]) {
    let free: Vec<usize> = (0..v.len()).filter(|&i| kind[i] == CellKind::Free).collect();
    let m = free.iter().map(|&i| v[i] as f64).sum::<f64>() / free.len() as f64;
    for &i in &free {
        v[i] -= m as f32;
    }
}

fn strict() -> PoissonSolver {
    PoissonSolver::new(PoissonConfig {
        tolerance: 1e-6,
        ..PoissonConfig::default()
    })
}

#[test]
fn neumann_cosine_converges_at_second_order_to_the_analytic_solution() {
    // −∇²u = 2π² cos(πx) cos(πy) on the unit square, ∂u/∂n = 0: u = cos(πx) cos(πy). Cell-centred grid,
    // unit spacing in the solver, so the right-hand side carries h².
    let mut errors = Vec::new();
    for n in [32usize, 64, 128] {
        let h = 1.0 / n as f64;
        let kind = vec![CellKind::Free; n * n];
        let mut rhs = vec![0.0f32; n * n];
        let mut truth = vec![0.0f32; n * n];
        for y in 0..n {
            for x in 0..n {
                let (px, py) = ((x as f64 + 0.5) * h, (y as f64 + 0.5) * h);
                let u = (PI * px).cos() * (PI * py).cos();
                truth[y * n + x] = u as f32;
                rhs[y * n + x] = (2.0 * PI * PI * u * h * h) as f32;
            }
        }
        let mut x = vec![0.0f32; n * n];
        let stats = strict().solve(n, n, &kind, &rhs, 0.0, &mut x).unwrap();
        assert!(
            stats.final_residual() < 1e-5,
            "n={n}: residual {:?}",
            stats.residual_history
        );
        remove_mean(&mut x, &kind);
        errors.push(rms(&x, &truth, &kind));
    }
    // Second order: halving h divides the error by about 4.
    for w in errors.windows(2) {
        let ratio = w[0] / w[1];
        assert!((3.0..5.0).contains(&ratio), "error ratios {errors:?}");
    }
    assert!(errors[2] < 1e-4, "{errors:?}");
}

/// A disc with a square hole and a separate island: Neumann on every boundary, Dirichlet on a few cells,
/// screening on; the manufactured solution is the discrete one.
fn irregular(n: usize) -> (Vec<CellKind>, Vec<f32>) {
    let c = n as f64 / 2.0;
    let mut kind = vec![CellKind::Outside; n * n];
    let mut truth = vec![0.0f32; n * n];
    for y in 0..n {
        for x in 0..n {
            let (dx, dy) = (x as f64 + 0.5 - c, y as f64 + 0.5 - c);
            let r = (dx * dx + dy * dy).sqrt();
            let in_disc = r < 0.45 * n as f64;
            let in_hole = dx.abs() < 0.1 * n as f64 && dy.abs() < 0.08 * n as f64;
            let island = (x as f64) < 0.1 * n as f64 && (y as f64) < 0.1 * n as f64;
            if (in_disc && !in_hole) || island {
                kind[y * n + x] = CellKind::Free;
            }
            truth[y * n + x] =
                ((x as f64 * 0.07).sin() * 3.0 + (y as f64 * 0.045).cos() * 2.0 + 0.01 * x as f64) as f32;
        }
    }
    for y in (n / 2 - 3)..(n / 2 + 3) {
        kind[y * n + n / 2 + (0.3 * n as f64) as usize] = CellKind::Fixed;
    }
    (kind, truth)
}

#[test]
fn irregular_mask_with_dirichlet_and_screening_recovers_the_discrete_solution() {
    let n = 200;
    let (kind, truth) = irregular(n);
    let s = 1e-3;
    let rhs: Vec<f32> = apply_operator(n, n, &kind, s, &truth)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let mut x: Vec<f32> = (0..n * n)
        .map(|i| if kind[i] == CellKind::Fixed { truth[i] } else { 0.0 })
        .collect();
    let stats = strict().solve(n, n, &kind, &rhs, s, &mut x).unwrap();
    assert!(stats.final_residual() < 1e-6, "{:?}", stats.residual_history);
    let err = rms(&x, &truth, &kind);
    assert!(
        err < 2e-3,
        "rms error {err}, residuals {:?}",
        stats.residual_history
    );
}

#[test]
fn residual_falls_by_a_fixed_factor_per_v_cycle() {
    for n in [128usize, 256] {
        let (kind, truth) = irregular(n);
        let s = 1e-4;
        let rhs: Vec<f32> = apply_operator(n, n, &kind, s, &truth)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let mut x: Vec<f32> = (0..n * n)
            .map(|i| if kind[i] == CellKind::Fixed { truth[i] } else { 0.0 })
            .collect();
        let stats = strict().solve(n, n, &kind, &rhs, s, &mut x).unwrap();
        let h = &stats.residual_history;
        // Every cycle lowers the residual, and on average each divides it by at least 5 (textbook
        // multigrid does 5–10; a smoother alone would need thousands of sweeps on this grid).
        for w in h.windows(2) {
            assert!(w[1] < w[0], "n={n}: residual history {h:?}");
        }
        let mean_factor = (h[0] / h[h.len() - 1]).powf(1.0 / (h.len() - 1) as f64);
        assert!(
            mean_factor > 5.0,
            "n={n}: mean factor {mean_factor}, history {h:?}"
        );
        assert!(stats.cycles <= 12, "n={n}: {} cycles", stats.cycles);
    }
}

#[test]
fn work_per_unknown_is_flat_from_64_to_512_squared() {
    let mut per_unknown = Vec::new();
    for n in [64usize, 128, 256, 512] {
        let kind = vec![CellKind::Free; n * n];
        let truth: Vec<f32> = (0..n * n)
            .map(|i| (((i % n) as f32) * 0.05).sin() + (((i / n) as f32) * 0.03).cos())
            .collect();
        let s = 1e-5;
        let rhs: Vec<f32> = apply_operator(n, n, &kind, s, &truth)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let mut x = vec![0.0f32; n * n];
        let stats = PoissonSolver::default()
            .solve(n, n, &kind, &rhs, s, &mut x)
            .unwrap();
        assert!(stats.final_residual() <= 1e-4);
        per_unknown.push(stats.work as f64 / stats.unknowns as f64);
    }
    let (lo, hi) = per_unknown
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
    assert!(hi / lo < 1.5, "work per unknown {per_unknown:?}");
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let solver = PoissonSolver::default();
    let kind = vec![CellKind::Free; 4];
    let mut x = vec![0.0f32; 4];
    assert!(solver.solve(2, 2, &kind, &[0.0; 3], 0.0, &mut x).is_err());
    assert!(
        solver
            .solve(2, 2, &kind, &[0.0, f32::NAN, 0.0, 0.0], 0.0, &mut x)
            .is_err()
    );
    assert!(solver.solve(2, 2, &kind, &[0.0; 4], -1.0, &mut x).is_err());
}
