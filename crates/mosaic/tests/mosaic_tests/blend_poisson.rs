//! The multigrid Poisson solver against manufactured solutions: it must reach the discrete solution, the
//! residual must fall by a fixed factor per V-cycle, and the work must grow linearly with the grid.
//!
//! The solver works in f32 and reports the relative residual ‖b − Ax‖/‖b‖ of the f32 values it returns,
//! so the tolerances here are those f32 can reach (the round-off of a solution of magnitude ~5 is
//! ~1e-5 of ‖b‖ on these smooth problems), not the 1e-6 of the earlier f64 solver.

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
        tolerance: 1e-5,
        ..PoissonConfig::default()
    })
}

/// ‖b − A x‖ / ‖b‖ over the free cells, recomputed in f64 from the returned f32 solution, with b = rhs
/// plus the couplings to fixed neighbours (the definition of the solver's documentation).
fn relative_residual(n: usize, kind: &[CellKind], rhs: &[f32], s: f32, x: &[f32]) -> f64 {
    let ax = apply_operator(n, n, kind, s, x);
    let (mut rr, mut bb) = (0.0f64, 0.0f64);
    for i in 0..n * n {
        if kind[i] != CellKind::Free {
            continue;
        }
        let (xx, y) = (i % n, i / n);
        let nbrs = [
            (xx > 0).then(|| i - 1),
            (xx + 1 < n).then(|| i + 1),
            (y > 0).then(|| i - n),
            (y + 1 < n).then(|| i + n),
        ];
        let fixed: f64 = nbrs
            .into_iter()
            .flatten()
            .filter(|&q| kind[q] == CellKind::Fixed)
            .map(|q| x[q] as f64)
            .sum();
        // apply_operator counts a fixed neighbour as (x_p − x_q): its x_q belongs to b.
        let b = rhs[i] as f64 + fixed;
        let a = ax[i] + fixed;
        rr += (b - a) * (b - a);
        bb += b * b;
    }
    (rr / bb).sqrt()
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
        let stats = PoissonSolver::default()
            .solve(n, n, &kind, &rhs, 0.0, &mut x)
            .unwrap();
        // The right-hand side carries h², so ‖b‖ is small next to the f32 round-off of a solution of
        // magnitude 1: the reachable relative residual is ~1e-4 at n = 128.
        assert!(
            stats.final_residual() <= 3e-4,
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

/// The right-hand side that makes `truth` the discrete solution, and a start that holds the fixed cells
/// at their truth and the free ones at 0.
fn problem_from_truth(n: usize, kind: &[CellKind], s: f32, truth: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let rhs = apply_operator(n, n, kind, s, truth)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let x = (0..n * n)
        .map(|i| if kind[i] == CellKind::Fixed { truth[i] } else { 0.0 })
        .collect();
    (rhs, x)
}

#[test]
fn irregular_mask_with_dirichlet_and_screening_recovers_the_discrete_solution() {
    let n = 200;
    let (kind, truth) = irregular(n);
    let s = 1e-3;
    let (rhs, mut x) = problem_from_truth(n, &kind, s, &truth);
    let stats = strict().solve(n, n, &kind, &rhs, s, &mut x).unwrap();
    assert!(stats.final_residual() < 1e-5, "{:?}", stats.residual_history);
    let check = relative_residual(n, &kind, &rhs, s, &x);
    assert!(
        (check / stats.final_residual() - 1.0).abs() < 0.01,
        "{check} vs {:?}",
        stats.residual_history
    );
    let err = rms(&x, &truth, &kind);
    assert!(
        err < 2e-3,
        "rms error {err}, residuals {:?}",
        stats.residual_history
    );
}

/// The coverage of a blending tile: a disc larger than the grid (so clipped by it) with a hole, a
/// separate island, and the Dirichlet ring of the neighbouring tiles' values wherever the coverage meets
/// the grid's border.
fn tile(n: usize) -> (Vec<CellKind>, Vec<f32>) {
    let (_, truth) = irregular(n);
    let c = n as f64 / 2.0;
    let mut kind = vec![CellKind::Outside; n * n];
    for y in 0..n {
        for x in 0..n {
            let (dx, dy) = (x as f64 + 0.5 - 0.6 * c, y as f64 + 0.5 - c);
            let in_disc = (dx * dx + dy * dy).sqrt() < 0.62 * n as f64;
            let in_hole = (dx - 0.1 * n as f64).abs() < 0.08 * n as f64 && dy.abs() < 0.06 * n as f64;
            let island = x > n - n / 8 && y > n - n / 8 && x < n - 2;
            if (in_disc && !in_hole) || island {
                let border = x == 0 || y == 0 || x + 1 == n || y + 1 == n;
                kind[y * n + x] = if border && !island {
                    CellKind::Fixed
                } else {
                    CellKind::Free
                };
            }
        }
    }
    (kind, truth)
}

#[test]
fn residual_falls_by_a_fixed_factor_per_v_cycle() {
    // Neumann boundaries with holes and islands, and a tile's Dirichlet ring, from x = 0 (so the error
    // jumps at the ring): each cycle divides the residual by at least 3 on average (about 13 on the first
    // cycle, 3 on later ones, whose error sits at the ring, which the aggregated coarse levels represent
    // coarsely; a smoother alone would need thousands of sweeps on this grid).
    for n in [128usize, 256] {
        let (kind, truth) = tile(n);
        let s = 1e-4;
        let rhs: Vec<f32> = apply_operator(n, n, &kind, s, &truth)
            .iter()
            .map(|&v| v as f32)
            .collect();
        let mut x: Vec<f32> = (0..n * n)
            .map(|i| if kind[i] == CellKind::Fixed { truth[i] } else { 0.0 })
            .collect();
        let stats = PoissonSolver::default()
            .solve(n, n, &kind, &rhs, s, &mut x)
            .unwrap();
        let h = &stats.residual_history;
        for w in h.windows(2) {
            assert!(w[1] < w[0], "n={n}: residual history {h:?}");
        }
        let mean_factor = (h[0] / h[h.len() - 1]).powf(1.0 / (h.len() - 1) as f64);
        assert!(
            mean_factor > 3.0,
            "n={n}: mean factor {mean_factor}, history {h:?}"
        );
        assert!(stats.cycles <= 10, "n={n}: {} cycles", stats.cycles);
        assert!(stats.final_residual() <= 1e-4, "n={n}: {h:?}");
    }
}

#[test]
fn isolated_dirichlet_cells_inside_the_domain_still_converge() {
    // A short line of fixed cells in the middle of the domain (not the blender's case): the aggregated
    // coarse levels represent such pins poorly, so cycles contract less (about 0.4), but steadily.
    let n = 128;
    let (kind, truth) = irregular(n);
    let s = 1e-4;
    let (rhs, mut x) = problem_from_truth(n, &kind, s, &truth);
    let stats = PoissonSolver::default()
        .solve(n, n, &kind, &rhs, s, &mut x)
        .unwrap();
    let h = &stats.residual_history;
    for w in h.windows(2) {
        assert!(w[1] < 0.7 * w[0], "residual history {h:?}");
    }
    assert!(stats.final_residual() <= 1e-4, "{h:?}");
    assert!(relative_residual(n, &kind, &rhs, s, &x) <= 1e-4);
}

#[test]
fn known_solution_on_a_tile_mask_to_a_1e4_residual() {
    // The blending configuration at the default settings: ragged coverage with a hole and an island,
    // a Dirichlet ring, weak screening, a poor initial guess (NaN on some cells, which counts as 0).
    let n = 300;
    let (kind, truth) = tile(n);
    let s = 1e-6;
    let rhs: Vec<f32> = apply_operator(n, n, &kind, s, &truth)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let mut x: Vec<f32> = (0..n * n)
        .map(|i| match kind[i] {
            CellKind::Fixed => truth[i],
            _ if i % 97 == 0 => f32::NAN,
            _ => 1.0,
        })
        .collect();
    let stats = PoissonSolver::default()
        .solve(n, n, &kind, &rhs, s, &mut x)
        .unwrap();
    let check = relative_residual(n, &kind, &rhs, s, &x);
    assert!(
        check <= 1e-4,
        "recomputed residual {check}, history {:?}",
        stats.residual_history
    );
    assert!(
        (check / stats.final_residual() - 1.0).abs() < 0.01,
        "{check} vs {:?}",
        stats.residual_history
    );
    // The island has no Dirichlet cell and almost no screening: its level is free, so compare after
    // removing each component's mean; the main part is anchored by the ring.
    let island: Vec<bool> = (0..n * n)
        .map(|i| (i % n) > n - n / 8 && (i / n) > n - n / 8)
        .collect();
    let mut e_main = Vec::new();
    let mut e_island = Vec::new();
    for i in 0..n * n {
        if kind[i] == CellKind::Free {
            let e = (x[i] - truth[i]) as f64;
            if island[i] {
                e_island.push(e)
            } else {
                e_main.push(e)
            }
        }
    }
    let spread = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|e| (e - m) * (e - m)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let main_rms = (e_main.iter().map(|e| e * e).sum::<f64>() / e_main.len() as f64).sqrt();
    // At a 1e-4 residual (‖b‖ includes the ring's values) the smoothest error modes remain at ~1e-2.
    assert!(main_rms < 3e-2, "rms error {main_rms} (truth amplitude ~5)");
    assert!(
        spread(&e_island) < 5e-3,
        "island error spread {}",
        spread(&e_island)
    );
}

#[test]
fn repeated_solves_reuse_memory_and_give_identical_results() {
    // The solver recycles its arrays on each thread: a solve after a larger one must not see stale data.
    let (kind, truth) = tile(160);
    let s = 1e-4;
    let rhs: Vec<f32> = apply_operator(160, 160, &kind, s, &truth)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let x0: Vec<f32> = (0..160 * 160)
        .map(|i| if kind[i] == CellKind::Fixed { truth[i] } else { 0.0 })
        .collect();
    let solver = PoissonSolver::default();
    let mut first = x0.clone();
    solver.solve(160, 160, &kind, &rhs, s, &mut first).unwrap();
    let (big_kind, big_truth) = irregular(400);
    let big_rhs: Vec<f32> = apply_operator(400, 400, &big_kind, s, &big_truth)
        .iter()
        .map(|&v| v as f32 * 3.0)
        .collect();
    let mut big = vec![7.0f32; 400 * 400];
    solver.solve(400, 400, &big_kind, &big_rhs, s, &mut big).unwrap();
    let mut again = x0.clone();
    solver.solve(160, 160, &kind, &rhs, s, &mut again).unwrap();
    mosaic::poisson::release_thread_buffers();
    let mut fresh = x0;
    solver.solve(160, 160, &kind, &rhs, s, &mut fresh).unwrap();
    assert!(first.iter().zip(&again).all(|(a, b)| a.to_bits() == b.to_bits()));
    assert!(first.iter().zip(&fresh).all(|(a, b)| a.to_bits() == b.to_bits()));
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
