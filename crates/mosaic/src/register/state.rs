//! The registration's state (the prepared images, the navigation priors, the current placements), the
//! gates it predicts for a pair, and the global alignment step over the accepted pairs.

use super::pair::{PairRegistration, register_pair, register_pair_by_search};
use super::prepared::PreparedImage;
use super::{PairKind, PoseInput, Progress, RegisterConfig, Stage};
use crate::MosaicError;
use crate::align::{NavPrior, PairConstraint, align};
use crate::homography::{Correspondence, apply};
use crate::matching::Gate;
use nalgebra::Matrix3;

/// Everything known about the images while registering.
pub(super) struct State<'a> {
    pub(super) poses: Vec<&'a PoseInput>,
    pub(super) images: Vec<PreparedImage>,
    pub(super) priors: Vec<NavPrior>,
    pub(super) k: Matrix3<f64>,
    pub(super) k_inv: Matrix3<f64>,
    pub(super) current: Vec<Matrix3<f64>>,
    pub(super) gsd: Vec<f64>,
    /// Distance travelled from the first image to each image along the navigation, m.
    pub(super) path_m: Vec<f64>,
}

impl State<'_> {
    /// Predicted homography i → j (pixels) from world_from_normalised placements, and a gate radius from
    /// the absolute σ of both positions.
    pub(super) fn gate(
        &self,
        i: usize,
        j: usize,
        placements: &[Matrix3<f64>],
        cfg: &RegisterConfig,
    ) -> Option<Gate> {
        self.gate_with(i, j, placements, cfg, false)
    }

    /// The gates to try for a pair predicted by the navigation: the absolute one, then, when it is clearly
    /// tighter, the relative one (drift over the path between the two images). The tight gate comes second
    /// so that a pair the absolute gate registers is registered exactly as without it.
    pub(super) fn nav_gates(
        &self,
        i: usize,
        j: usize,
        nav: &[Matrix3<f64>],
        cfg: &RegisterConfig,
    ) -> Vec<Option<Gate>> {
        let abs = self.gate_with(i, j, nav, cfg, false);
        let rel = self.gate_with(i, j, nav, cfg, true);
        match (rel, abs) {
            (Some(r), Some(a)) if r.radius_px < 0.8 * a.radius_px => vec![Some(a), Some(r)],
            _ => vec![abs],
        }
    }

    fn gate_with(
        &self,
        i: usize,
        j: usize,
        placements: &[Matrix3<f64>],
        cfg: &RegisterConfig,
        relative: bool,
    ) -> Option<Gate> {
        let h = self.k * placements[j].try_inverse()? * placements[i] * self.k_inv;
        let (pi, pj) = (self.poses[i], self.poses[j]);
        let mut sig_m =
            (pi.sigma_north.max(pi.sigma_east).powi(2) + pj.sigma_north.max(pj.sigma_east).powi(2)).sqrt();
        if relative {
            sig_m = sig_m.min(cfg.relative_drift.max(0.0) * (self.path_m[j] - self.path_m[i]).abs());
        }
        let half_diag = 0.5 * ((self.images[i].width.pow(2) + self.images[i].height.pow(2)) as f64).sqrt();
        let sig_px =
            (sig_m / self.gsd[i].min(self.gsd[j])).hypot((pi.sigma_yaw.hypot(pj.sigma_yaw)) * half_diag);
        Some(Gate {
            homography: h,
            radius_px: (cfg.gate_sigma * sig_px).max(cfg.gate_min_px),
        })
    }

    /// Tries the gates in order; when all fail and `search` is given (a tight prediction), the
    /// correlation search.
    pub(super) fn try_pair(
        &self,
        i: usize,
        j: usize,
        gates: &[Option<Gate>],
        search: Option<&Gate>,
        cfg: &RegisterConfig,
    ) -> Option<PairRegistration> {
        let seed = cfg.seed ^ ((i as u64) << 32 | j as u64);
        for g in gates {
            if let Ok(r) = register_pair(&self.images[i], &self.images[j], g.as_ref(), cfg, seed) {
                return Some(r);
            }
        }
        let g = search.filter(|g| cfg.search_fallback && g.radius_px <= cfg.search_max_radius_px)?;
        register_pair_by_search(&self.images[i], &self.images[j], g, cfg).ok()
    }
}

pub(super) struct Accepted {
    pub(super) i: usize,
    pub(super) j: usize,
    pub(super) kind: PairKind,
    pub(super) reg: PairRegistration,
}

fn constraints(acc: &[Accepted], k_inv: &Matrix3<f64>, max_points: usize) -> Vec<PairConstraint> {
    acc.iter()
        .map(|a| {
            let n = a.reg.points.len();
            let stride = n.div_ceil(max_points.max(1)).max(1);
            let points = a
                .reg
                .points
                .iter()
                .step_by(stride)
                .map(|c| Correspondence {
                    a: apply(k_inv, c.a),
                    b: apply(k_inv, c.b),
                })
                .collect();
            PairConstraint {
                i: a.i,
                j: a.j,
                points,
            }
        })
        .collect()
}

pub(super) fn run_alignment(
    st: &State<'_>,
    accepted: &[Accepted],
    cfg: &RegisterConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<crate::align::AlignResult, MosaicError> {
    progress(Progress {
        stage: Stage::Alignment,
        done: 0,
        total: 1,
    });
    let cons = constraints(accepted, &st.k_inv, cfg.max_points_per_pair);
    let focal = 0.5 * (st.k[(0, 0)] + st.k[(1, 1)]);
    let r = align(&st.priors, &cons, focal, &cfg.align)?;
    progress(Progress {
        stage: Stage::Alignment,
        done: 1,
        total: 1,
    });
    Ok(r)
}
