//! Throughput of the multigrid Poisson solver on one core, to a 1e-4 relative residual.
//!
//! Each problem is solved several times from scratch (every call builds its own hierarchy); the figure is
//! unknowns / thread CPU time (`CLOCK_THREAD_CPUTIME_ID`, so time the shared machine spent elsewhere does
//! not count), with wall time beside it. The first call of each problem also pays the page faults of
//! fresh memory (printed apart as "first call"); later calls reuse the solver's per-thread arrays, as the
//! blender's tiles do. The relative residual is recomputed here, independently of the
//! solver, in f64 on the f32 solution it returns: ‖b − A x‖₂ / ‖b‖₂ over the free cells, with
//! [`apply_operator`] as A.
//!
//! `cargo bench -p inspecsub-mosaic --bench poisson_bench -- [REPEATS]` (default 5)

use inspecsub_mosaic as mosaic;
use mosaic::poisson::{CellKind, PoissonSolver, apply_operator};
use std::time::Instant;

#[path = "common/cpu_time.rs"]
#[allow(dead_code)]
mod cpu_time;
use cpu_time::thread_cpu_seconds;

/// A log-intensity picture: texture, shading and exposure steps every 300 columns (the seams).
fn picture(w: usize, h: usize, steps: bool) -> Vec<f32> {
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let step = if steps && !((x / 300.0) as usize).is_multiple_of(2) {
                0.4
            } else {
                0.0
            };
            4.0 + 0.3 * (x * 0.05).sin() * (y * 0.031).cos() + 0.2 * (x * 0.37 + y * 0.23).sin() + step
        })
        .collect()
}

struct Problem {
    name: String,
    w: usize,
    h: usize,
    kind: Vec<CellKind>,
    rhs: Vec<f32>,
    s: f32,
    /// Initial guess (and Dirichlet values).
    x0: Vec<f32>,
}

/// The whole grid free, the right-hand side the operator applied to a picture with seams, solved from 0.
fn full(n: usize) -> Problem {
    let s = 1e-6f32;
    let kind = vec![CellKind::Free; n * n];
    let img = picture(n, n, true);
    let rhs = apply_operator(n, n, &kind, s, &img)
        .iter()
        .map(|&v| v as f32)
        .collect();
    Problem {
        name: format!("full {n}x{n}, x0 = 0"),
        w: n,
        h: n,
        kind,
        rhs,
        s,
        x0: vec![0.0; n * n],
    }
}

/// The blending problem proper: a coverage with a ragged edge, holes and an island, a Dirichlet ring on
/// two sides (a tile's neighbours), the gradients of the seamless picture anchored weakly to the
/// composite with seams, which is also the initial guess.
fn blend_like(n: usize) -> Problem {
    let s = 1e-6f32;
    let mut kind = vec![CellKind::Outside; n * n];
    let c = n as f64 / 2.0;
    for y in 0..n {
        for x in 0..n {
            let (dx, dy) = (x as f64 + 0.5 - c, y as f64 + 0.5 - c);
            let edge = 0.46 * n as f64 + 0.02 * n as f64 * (dy * 0.05).sin();
            let hole = ((dx - 0.2 * c).powi(2) + dy * dy).sqrt() < 0.05 * n as f64;
            let island = x < n / 16 && y > n - n / 16;
            if (dx.abs() < edge && !hole) || island {
                kind[y * n + x] = CellKind::Free;
            }
        }
    }
    let composite = picture(n, n, true);
    let seamless = picture(n, n, false);
    for y in 0..n {
        for x in [0, n - 1] {
            if kind[y * n + x] == CellKind::Free {
                kind[y * n + x] = CellKind::Fixed;
            }
        }
    }
    // rhs = L(seamless) + s · composite, L the Laplacian of the mask (Fixed cells as neighbours).
    let lap = apply_operator(n, n, &kind, 0.0, &seamless);
    let rhs: Vec<f32> = (0..n * n)
        .map(|i| (lap[i] + s as f64 * composite[i] as f64) as f32)
        .collect();
    let x0 = (0..n * n)
        .map(|i| {
            if kind[i] == CellKind::Fixed {
                seamless[i]
            } else {
                composite[i]
            }
        })
        .collect();
    Problem {
        name: format!("blend-like {n}x{n} (ragged mask, hole, island, Dirichlet sides), x0 = composite"),
        w: n,
        h: n,
        kind,
        rhs,
        s,
        x0,
    }
}

/// ‖b − A x‖ / ‖b‖ over free cells, b = rhs + the couplings to fixed cells (as the solver defines it).
fn relative_residual(p: &Problem, x: &[f32]) -> f64 {
    let ax = apply_operator(p.w, p.h, &p.kind, p.s, x);
    let (mut rr, mut bb) = (0.0f64, 0.0f64);
    for y in 0..p.h {
        for xx in 0..p.w {
            let i = y * p.w + xx;
            if p.kind[i] != CellKind::Free {
                continue;
            }
            let mut b = p.rhs[i] as f64;
            let nbrs = [
                (xx > 0).then(|| i - 1),
                (xx + 1 < p.w).then(|| i + 1),
                (y > 0).then(|| i - p.w),
                (y + 1 < p.h).then(|| i + p.w),
            ];
            for q in nbrs.into_iter().flatten() {
                if p.kind[q] == CellKind::Fixed {
                    b += x[q] as f64;
                }
            }
            // apply_operator counts the fixed neighbours as (x_p − x_q): move x_q to the right.
            let mut a = ax[i];
            for q in nbrs.into_iter().flatten() {
                if p.kind[q] == CellKind::Fixed {
                    a += x[q] as f64;
                }
            }
            rr += (b - a) * (b - a);
            bb += b * b;
        }
    }
    (rr / bb.max(1e-300)).sqrt()
}

fn run(p: &Problem, repeats: usize) {
    let solver = PoissonSolver::default();
    let unknowns = p.kind.iter().filter(|&&k| k == CellKind::Free).count();
    let (mut cpu, mut wall) = (Vec::new(), Vec::new());
    let mut last = None;
    for _ in 0..repeats {
        let mut x = p.x0.clone();
        let (c0, w0) = (thread_cpu_seconds(), Instant::now());
        let st = solver
            .solve(p.w, p.h, &p.kind, &p.rhs, p.s, &mut x)
            .expect("valid problem");
        cpu.push(thread_cpu_seconds() - c0);
        wall.push(w0.elapsed().as_secs_f64());
        last = Some((x, st));
    }
    let (x, st) = last.expect("repeats ≥ 1");
    let check = relative_residual(p, &x);
    // The first call faults its memory in; the figures are those of the later (warm) calls.
    let first = cpu[0];
    if cpu.len() > 1 {
        cpu.remove(0);
        wall.remove(0);
    }
    cpu.sort_by(f64::total_cmp);
    wall.sort_by(f64::total_cmp);
    let med = |v: &[f64]| v[v.len() / 2];
    println!(
        "{}: {:.2} M unknowns; first call {:.1} ms cpu ({:.1} Mpx/s)",
        p.name,
        unknowns as f64 / 1e6,
        first * 1e3,
        unknowns as f64 / first / 1e6
    );
    println!(
        "  warm calls: cpu {:.1} ms median ({:.1} min), wall {:.1} ms median  ->  {:.1} Mpx/s per core (median cpu), {:.1} best",
        med(&cpu) * 1e3,
        cpu[0] * 1e3,
        med(&wall) * 1e3,
        unknowns as f64 / med(&cpu) / 1e6,
        unknowns as f64 / cpu[0] / 1e6,
    );
    println!(
        "  {} V-cycles, {} levels; relative residual: solver {:.2e}, recomputed here {:.2e} (target 1e-4)",
        st.cycles,
        st.levels,
        st.final_residual(),
        check,
    );
    println!(
        "  history {:?}",
        st.residual_history
            .iter()
            .map(|r| format!("{r:.1e}"))
            .collect::<Vec<_>>()
    );
    assert!(check <= 1e-4, "{}: residual {check:.2e} above 1e-4", p.name);
}

fn main() {
    let repeats: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(5)
        .max(1);
    run(&full(2048), repeats);
    run(&blend_like(2048), repeats);
    run(&full(4096), repeats.div_ceil(2));
}
