//! The reduced camera system's sparsity and storage: which camera blocks the covisibility graph fills,
//! and the per-observation linearisation the Schur complement accumulates into them.

use super::solver::Problem;
use super::{M23, M26, M63};
use faer::Side;
use faer::sparse::SymbolicSparseColMat;
use faer::sparse::linalg::solvers::SymbolicLlt;
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use std::collections::HashMap;

pub(super) fn lin_row6(j: &M26, a: usize) -> Vector6<f64> {
    j.row(a).transpose()
}

pub(super) fn lin_row3(j: &M23, a: usize) -> Vector3<f64> {
    j.row(a).transpose()
}

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct ObsLin {
    pub(super) jc: M26,
    pub(super) jx: M23,
    /// By the intrinsics (zero when none is estimated).
    pub(super) jt: M23,
    pub(super) r: [f64; 2],
    pub(super) w: [f64; 2],
}

pub(super) struct Linearised {
    pub(super) u: Vec<Matrix6<f64>>,
    pub(super) gc: Vec<Vector6<f64>>,
    pub(super) cross: HashMap<(usize, usize), Matrix6<f64>>,
    pub(super) v: Vec<Matrix3<f64>>,
    pub(super) gp: Vec<Vector3<f64>>,
    /// Per coupling slot of [`Pattern`], its W = Jcᵀ w Jx block.
    pub(super) couplings: Vec<M63>,
    /// The intrinsics' rows, when the adjustment estimates them.
    pub(super) intrinsics: Option<IntrinsicsLin>,
}

/// The intrinsics' (focal scale, k1, k2) rows of the normal equations.
pub(super) struct IntrinsicsLin {
    /// Their own block (undamped) and gradient, priors included.
    pub(super) h: Matrix3<f64>,
    pub(super) g: Vector3<f64>,
    /// Per camera, Jcᵀ w Jθ (6 × 3).
    pub(super) cam: Vec<M63>,
    /// Per point, Jθᵀ w Jx (3 × 3).
    pub(super) point: Vec<Matrix3<f64>>,
}

/// The sparsity of the normal equations while the observations stay the same (one [`Problem::solve`]):
/// each point's camera couplings, the reduced camera system's blocks, their compressed-column pattern and
/// its symbolic Cholesky factor. Every iteration and every damping retry of the solve reuses it instead
/// of hashing the blocks and ordering the matrix again; the blocks are summed in the order a per-point
/// list and a block map gave, so the step is the same to the bit.
pub(super) struct Pattern {
    /// Point p's coupling slots are `slot_start[p]..slot_start[p + 1]`, its cameras in the order the
    /// observations (then the range terms) first name them.
    pub(super) slot_start: Vec<usize>,
    pub(super) slot_cam: Vec<usize>,
    /// Per observation, then per range term: its slot, and whether it is the slot's first term.
    pub(super) obs_slot: Vec<(u32, bool)>,
    pub(super) range_slot: Vec<(u32, bool)>,
    /// The observations and the range terms of each point, in their order.
    pub(super) point_obs: Groups<u32>,
    pub(super) point_ranges: Groups<u32>,
    /// The blocks (a, b), b ≤ a, of the reduced camera system, sorted.
    pub(super) blocks: Vec<(usize, usize)>,
    pub(super) diag_block: Vec<u32>,
    /// Per point, per slot pair (camera a's, camera b's ≤ a) in that loop order: (block, slot b); slot
    /// a's pairs are `pairs[slot_pairs[a]..slot_pairs[a + 1]]`.
    pub(super) pairs: Vec<(u32, u32)>,
    pub(super) slot_pairs: Vec<usize>,
    /// One contiguous range of cameras per worker, balanced by their terms.
    pub(super) parts: Vec<CamPart>,
    /// The lower triangle in compressed columns, and per stored value its (block, row, column).
    pub(super) csc: SymbolicSparseColMat<usize>,
    pub(super) gather: Vec<(u32, u8, u8)>,
    /// None when the symbolic factorisation failed (every step then fails, as it would have).
    pub(super) llt: Option<SymbolicLlt<usize>>,
}

impl Pattern {
    pub(super) fn new(prob: &Problem<'_>, n: usize, m: usize) -> Self {
        let mut cams_of: Vec<Vec<usize>> = vec![Vec::new(); m];
        let mut local = |cam: usize, point: usize| -> (usize, bool) {
            let list = &mut cams_of[point];
            match list.iter().position(|&c| c == cam) {
                Some(k) => (k, false),
                None => {
                    list.push(cam);
                    (list.len() - 1, true)
                }
            }
        };
        let obs_local: Vec<_> = prob
            .obs
            .iter()
            .map(|o| (o.point as usize, local(o.cam as usize, o.point as usize)))
            .collect();
        let range_local: Vec<_> = prob
            .ranges
            .iter()
            .map(|r| (r.point as usize, local(r.cam as usize, r.point as usize)))
            .collect();
        let mut slot_start = Vec::with_capacity(m + 1);
        slot_start.push(0);
        for list in &cams_of {
            slot_start.push(slot_start.last().expect("start") + list.len());
        }
        let slot_cam: Vec<usize> = cams_of.concat();
        let global = |v: Vec<(usize, (usize, bool))>| -> Vec<(u32, bool)> {
            v.into_iter()
                .map(|(p, (k, first))| ((slot_start[p] + k) as u32, first))
                .collect()
        };
        let (obs_slot, range_slot) = (global(obs_local), global(range_local));
        let mut keys: Vec<(usize, usize)> = Vec::new();
        for p in 0..m {
            let cams = &slot_cam[slot_start[p]..slot_start[p + 1]];
            for &a in cams {
                keys.extend(cams.iter().filter(|&&b| b <= a).map(|&b| (a, b)));
            }
        }
        keys.extend(prob.odometry.iter().map(|&(i, j, _)| (j, i)));
        keys.extend((0..n).map(|i| (i, i)));
        keys.sort_unstable();
        keys.dedup();
        let find = |a: usize, b: usize| keys.binary_search(&(a, b)).expect("key listed") as u32;
        let mut pairs = Vec::new();
        let mut slot_pairs = Vec::with_capacity(slot_cam.len() + 1);
        let mut work = vec![0usize; n];
        for p in 0..m {
            let slots = slot_start[p]..slot_start[p + 1];
            for sa in slots.clone() {
                let a = slot_cam[sa];
                slot_pairs.push(pairs.len());
                for sb in slots.clone().filter(|&sb| slot_cam[sb] <= a) {
                    pairs.push((find(a, slot_cam[sb]), sb as u32));
                    work[a] += 1;
                }
            }
        }
        slot_pairs.push(pairs.len());
        for o in &prob.obs {
            work[o.cam as usize] += 1;
        }
        let diag_block: Vec<u32> = (0..n).map(|i| find(i, i)).collect();
        let workers = rayon::current_num_threads().clamp(1, n.max(1));
        let total: usize = work.iter().sum();
        let mut parts = Vec::with_capacity(workers);
        let (mut c0, mut acc) = (0, 0);
        for w in 0..workers {
            let target = total * (w + 1) / workers;
            let mut c1 = c0;
            while c1 < n && (acc < target || w + 1 == workers) {
                acc += work[c1];
                c1 += 1;
            }
            // Blocks (a, ·) of cameras c0..c1 are contiguous in the sorted keys.
            let k0 = keys.partition_point(|&(a, _)| a < c0);
            let k1 = keys.partition_point(|&(a, _)| a < c1);
            parts.push(CamPart {
                cams: c0..c1,
                blocks: k0..k1,
            });
            c0 = c1;
        }
        let numbered = |v: Vec<(usize, usize)>, groups: usize| {
            Groups::new(groups, v.into_iter().enumerate().map(|(k, (g, _))| (g, k as u32)))
        };
        let point_obs = numbered(prob.obs.iter().map(|o| (o.point as usize, 0)).collect(), m);
        let point_ranges = numbered(prob.ranges.iter().map(|o| (o.point as usize, 0)).collect(), m);
        // Column 6b + c holds rows 6a + r of the blocks (a, b), a ≥ b, and r ≥ c on the diagonal.
        let dim = 6 * n;
        let mut cols: Vec<Vec<(usize, u32, u8, u8)>> = vec![Vec::new(); dim];
        for (k, &(a, b)) in keys.iter().enumerate() {
            for r in 0..6 {
                for c in 0..6 {
                    if a != b || c <= r {
                        cols[6 * b + c].push((6 * a + r, k as u32, r as u8, c as u8));
                    }
                }
            }
        }
        let mut col_ptr = Vec::with_capacity(dim + 1);
        let mut row_idx = Vec::new();
        let mut gather = Vec::new();
        col_ptr.push(0);
        for mut col in cols {
            col.sort_unstable_by_key(|e| e.0);
            for (row, k, r, c) in col {
                row_idx.push(row);
                gather.push((k, r, c));
            }
            col_ptr.push(row_idx.len());
        }
        let csc = SymbolicSparseColMat::new_checked(dim, dim, col_ptr, None, row_idx);
        let llt = SymbolicLlt::try_new(csc.as_ref(), Side::Lower).ok();
        Self {
            slot_start,
            slot_cam,

            obs_slot,
            range_slot,
            point_obs,
            point_ranges,
            blocks: keys,
            diag_block,
            pairs,
            slot_pairs,
            parts,
            csc,
            gather,
            llt,
        }
    }

    /// The index of block (a, b) (None: not in the pattern, a bug).
    pub(super) fn block(&self, a: usize, b: usize) -> Option<usize> {
        self.blocks.binary_search(&(a, b)).ok()
    }
}

/// A worker's share of the cameras, and the blocks (a, ·) of the reduced system they own.
pub(super) struct CamPart {
    pub(super) cams: std::ops::Range<usize>,
    pub(super) blocks: std::ops::Range<usize>,
}

/// `v` cut into the consecutive `ranges` (which cover it from the start, in order).
pub(super) fn split_by<T>(
    v: &mut [T],
    ranges: impl Iterator<Item = std::ops::Range<usize>>,
) -> Vec<&mut [T]> {
    let mut out = Vec::new();
    let (mut rest, mut at) = (v, 0);
    for r in ranges {
        let (head, tail) = std::mem::take(&mut rest)[r.start - at..].split_at_mut(r.len());
        out.push(head);
        (rest, at) = (tail, r.end);
    }
    out
}

/// Items grouped by a key `0..groups`, each group in the items' order (compressed rows).
pub(super) struct Groups<T> {
    pub(super) start: Vec<usize>,
    pub(super) items: Vec<T>,
}

impl<T: Copy + Default> Groups<T> {
    pub(super) fn new(groups: usize, items: impl IntoIterator<Item = (usize, T)>) -> Self {
        let items: Vec<(usize, T)> = items.into_iter().collect();
        let mut start = vec![0usize; groups + 1];
        for &(g, _) in &items {
            start[g + 1] += 1;
        }
        for g in 0..groups {
            start[g + 1] += start[g];
        }
        let mut next = start.clone();
        let mut out = vec![T::default(); items.len()];
        for (g, t) in items {
            out[next[g]] = t;
            next[g] += 1;
        }
        Self { start, items: out }
    }

    pub(super) fn of(&self, g: usize) -> &[T] {
        &self.items[self.start[g]..self.start[g + 1]]
    }
}
