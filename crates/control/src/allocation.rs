//! Thruster allocation (§3.4, last stage of the SCA): a generalised force in the four controlled DOFs
//! (X, Y, Z, N) → one thrust per thruster.
//!
//! The vehicle's 6×6 configuration matrix maps the six thrusts to (X Y Z K M N); roll and pitch are not
//! controlled, so only its rows X, Y, Z and N are kept: a 4×6 matrix `B` of rank 4. The minimum-norm
//! solution is `f = Bᵀ(BBᵀ)⁻¹ τ` (the right pseudo-inverse; `(TᵀT)⁻¹Tᵀ` on the full 6×6 is singular).
//!
//! Saturation keeps direction and priority: when `B⁺τ` leaves the thrust box, the DOFs are served in
//! priority groups, highest first; each group's demand is scaled by the largest factor in [0, 1] that
//! still fits the capacity the higher groups left. Inside a group every DOF gets the same factor, so the
//! direction of the most important DOFs is kept exactly and only their magnitude shrinks.

use nalgebra::{Matrix4, SMatrix, Vector4, Vector6};
use serde::{Deserialize, Serialize};

/// Rows of the 6×6 configuration matrix that are controlled: X, Y, Z, N.
pub const CONTROLLED_ROWS: [usize; 4] = [0, 1, 2, 5];

/// Limits and priorities of the allocation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AllocationConfig {
    /// Column `i` is the generalised force (X Y Z K M N) of thruster `i` at 1 N.
    pub thrust_matrix: [[f64; 6]; 6],
    /// Full forward thrust of one thruster, N (Seabotix SBT150: about 22 N).
    pub max_thrust_n: f64,
    /// Full reverse thrust as a fraction of the forward one.
    pub reverse_thrust_ratio: f64,
    /// Priority of surge, sway, heave, yaw: higher is served first; equal values form one group.
    /// Default: heave (depth is safety), then yaw (the camera's heading), then surge and sway together.
    pub priority: [u8; 4],
}

impl Default for AllocationConfig {
    fn default() -> Self {
        // Ictineu's rhombus: bow pair forward-inward, stern pair forward-outward at 45°, 0.25 m fore/aft,
        // 0.2 m port/starboard, 0.05 m below the centre; two vertical thrusters 0.2 m port and starboard.
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let thrusters: [([f64; 3], [f64; 3]); 6] = [
            ([0.25, -0.2, 0.05], [c, c, 0.0]),
            ([0.25, 0.2, 0.05], [c, -c, 0.0]),
            ([-0.25, -0.2, 0.05], [c, -c, 0.0]),
            ([-0.25, 0.2, 0.05], [c, c, 0.0]),
            ([0.0, -0.2, 0.0], [0.0, 0.0, 1.0]),
            ([0.0, 0.2, 0.0], [0.0, 0.0, 1.0]),
        ];
        Self {
            thrust_matrix: configuration_matrix(&thrusters),
            max_thrust_n: 22.0,
            reverse_thrust_ratio: 1.0,
            priority: [1, 1, 3, 2],
        }
    }
}

/// The 6×6 configuration matrix of thrusters given as (position in {V}, unit direction).
pub fn configuration_matrix(thrusters: &[([f64; 3], [f64; 3]); 6]) -> [[f64; 6]; 6] {
    let mut t = [[0.0; 6]; 6];
    for (i, (p, d)) in thrusters.iter().enumerate() {
        let m = [
            p[1] * d[2] - p[2] * d[1],
            p[2] * d[0] - p[0] * d[2],
            p[0] * d[1] - p[1] * d[0],
        ];
        for k in 0..3 {
            t[k][i] = d[k];
            t[k + 3][i] = m[k];
        }
    }
    t
}

/// Why an allocation cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AllocationError {
    /// The thrusters do not span the four controlled DOFs.
    #[error("allocation: the thrusters do not span surge, sway, heave and yaw (rank < 4)")]
    RankDeficient,
    /// A limit is not positive / not in range.
    #[error("allocation: field `{0}` out of range")]
    BadField(&'static str),
}

/// The result of one allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Thrust per thruster, N.
    pub thrust_n: [f64; 6],
    /// The same normalised to [−1, 1] of full thrust, the actuators' setpoints.
    pub setpoints: [f64; 6],
    /// The generalised force the thrusts deliver in X, Y, Z, N.
    pub achieved: [f64; 4],
    /// Per DOF, the factor its demand was scaled by (1 unless saturated).
    pub scale: [f64; 4],
}

impl Allocation {
    /// True when some demand could not be met in full.
    pub fn saturated(&self) -> bool {
        self.scale.iter().any(|&s| s < 1.0)
    }
}

/// The allocator: the pseudo-inverse and the limits, computed once.
#[derive(Debug, Clone)]
pub struct ThrusterAllocator {
    b: SMatrix<f64, 4, 6>,
    pinv: SMatrix<f64, 6, 4>,
    hi: f64,
    lo: f64,
    groups: Vec<Vec<usize>>,
}

impl ThrusterAllocator {
    /// Builds the allocator; fails when the controlled rows have rank < 4 or a limit is bad.
    pub fn new(cfg: &AllocationConfig) -> Result<Self, AllocationError> {
        if !(cfg.max_thrust_n > 0.0 && cfg.max_thrust_n.is_finite()) {
            return Err(AllocationError::BadField("max_thrust_n"));
        }
        if !(0.0..=1.0).contains(&cfg.reverse_thrust_ratio) {
            return Err(AllocationError::BadField("reverse_thrust_ratio"));
        }
        let b = SMatrix::<f64, 4, 6>::from_fn(|r, c| cfg.thrust_matrix[CONTROLLED_ROWS[r]][c]);
        let bbt: Matrix4<f64> = b * b.transpose();
        // Conditioning check relative to the matrix scale, so metres vs. centimetres lever arms both work.
        let svd = bbt.svd(false, false);
        let (smax, smin) = (svd.singular_values.max(), svd.singular_values.min());
        if smin.is_nan() || smin <= 1e-9 * smax.max(1e-300) {
            return Err(AllocationError::RankDeficient);
        }
        let inv = bbt.try_inverse().ok_or(AllocationError::RankDeficient)?;
        let pinv = b.transpose() * inv;
        let mut levels: Vec<u8> = cfg.priority.to_vec();
        levels.sort_unstable_by(|a, b| b.cmp(a));
        levels.dedup();
        let groups = levels
            .iter()
            .map(|l| (0..4).filter(|&d| cfg.priority[d] == *l).collect())
            .collect();
        Ok(Self {
            b,
            pinv,
            hi: cfg.max_thrust_n,
            lo: -cfg.max_thrust_n * cfg.reverse_thrust_ratio,
            groups,
        })
    }

    /// The 4×6 matrix B (rows X, Y, Z, N).
    pub fn matrix(&self) -> &SMatrix<f64, 4, 6> {
        &self.b
    }

    /// The generalised force (X, Y, Z, N) of a set of thrusts.
    pub fn force_of(&self, thrust_n: &[f64; 6]) -> [f64; 4] {
        let f = self.b * Vector6::from_column_slice(thrust_n);
        [f[0], f[1], f[2], f[3]]
    }

    /// Thrust limits (reverse, forward), N.
    pub fn limits(&self) -> (f64, f64) {
        (self.lo, self.hi)
    }

    /// Allocates the demand `tau` (X, Y, Z in N, N in N·m). Non-finite components count as 0.
    pub fn allocate(&self, tau: [f64; 4]) -> Allocation {
        let tau = tau.map(|x| if x.is_finite() { x } else { 0.0 });
        let full = self.pinv * Vector4::from(tau);
        let (f, scale) = if self.fits(&full) {
            (full, [1.0; 4])
        } else {
            let mut f = Vector6::zeros();
            let mut scale = [0.0; 4];
            for g in &self.groups {
                let mut part = Vector4::zeros();
                for &d in g {
                    part[d] = tau[d];
                }
                let dir = self.pinv * part;
                let a = self.max_step(&f, &dir);
                f += a * dir;
                for &d in g {
                    scale[d] = if tau[d] == 0.0 { 1.0 } else { a };
                }
            }
            (f, scale)
        };
        let thrust_n: [f64; 6] = std::array::from_fn(|i| f[i].clamp(self.lo, self.hi));
        let setpoints = thrust_n.map(|t| {
            if t >= 0.0 {
                t / self.hi
            } else if self.lo < 0.0 {
                -t / self.lo
            } else {
                0.0
            }
        });
        Allocation {
            thrust_n,
            setpoints,
            achieved: self.force_of(&thrust_n),
            scale,
        }
    }

    fn fits(&self, f: &Vector6<f64>) -> bool {
        let tol = 1e-9 * self.hi;
        f.iter().all(|&x| x <= self.hi + tol && x >= self.lo - tol)
    }

    /// Largest `a` in [0, 1] with `lo ≤ f + a·d ≤ hi` (f itself inside the box).
    fn max_step(&self, f: &Vector6<f64>, d: &Vector6<f64>) -> f64 {
        let mut a: f64 = 1.0;
        for i in 0..6 {
            if d[i] > 1e-15 {
                a = a.min(((self.hi - f[i]) / d[i]).max(0.0));
            } else if d[i] < -1e-15 {
                a = a.min(((self.lo - f[i]) / d[i]).max(0.0));
            }
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn alloc() -> ThrusterAllocator {
        ThrusterAllocator::new(&AllocationConfig::default()).unwrap()
    }

    #[test]
    fn the_full_6x6_is_singular_but_the_4x6_has_rank_4() {
        let t = AllocationConfig::default().thrust_matrix;
        let m6 = nalgebra::Matrix6::from_fn(|r, c| t[r][c]);
        // Horizontal thrusters sit in one plane and the vertical pair on one axis: TᵀT is singular.
        assert!((m6.transpose() * m6).determinant().abs() < 1e-9);
        let a = alloc();
        assert_eq!(a.matrix().rank(1e-9), 4);
    }

    #[test]
    fn pure_surge_uses_the_four_horizontal_thrusters_equally() {
        let a = alloc().allocate([20.0, 0.0, 0.0, 0.0]);
        for i in 0..4 {
            assert!(
                (a.thrust_n[i] - 20.0 / 4.0 * std::f64::consts::SQRT_2).abs() < 1e-9,
                "{:?}",
                a.thrust_n
            );
        }
        assert!(a.thrust_n[4].abs() < 1e-12 && a.thrust_n[5].abs() < 1e-12);
    }

    #[test]
    fn a_rank_deficient_layout_is_refused() {
        let mut cfg = AllocationConfig::default();
        // Vertical thrusters turned horizontal: no heave any more.
        for row in cfg.thrust_matrix.iter_mut() {
            row[4] = 0.0;
            row[5] = 0.0;
        }
        assert_eq!(
            ThrusterAllocator::new(&cfg).unwrap_err(),
            AllocationError::RankDeficient
        );
    }

    #[test]
    fn saturated_heave_keeps_priority_over_surge() {
        let a = alloc().allocate([200.0, 0.0, 60.0, 0.0]);
        // Heave (highest) fully served up to the capacity of two vertical thrusters, 44 N.
        assert!((a.achieved[2] - 44.0).abs() < 1e-9, "{:?}", a.achieved);
        assert!(a.achieved[0] > 0.0 && a.achieved[0] < 200.0);
        assert!(a.saturated());
    }

    proptest! {
        #[test]
        fn demands_inside_the_envelope_are_reproduced_exactly(
            f in prop::array::uniform6(-22.0f64..22.0),
        ) {
            // Any force a feasible thrust vector makes is inside the envelope; the pseudo-inverse's
            // minimum-norm answer must reproduce it whenever it fits the box.
            let al = alloc();
            let tau = al.force_of(&f);
            let pinv = al.pinv * Vector4::from(tau);
            prop_assume!(al.fits(&pinv));
            let a = al.allocate(tau);
            for k in 0..4 {
                prop_assert!((a.achieved[k] - tau[k]).abs() < 1e-9 * (1.0 + tau[k].abs()), "{:?} vs {:?}", a.achieved, tau);
            }
            prop_assert!(!a.saturated());
        }

        #[test]
        fn outside_the_envelope_the_highest_priority_direction_is_kept(
            tau in prop::array::uniform4(-300.0f64..300.0),
            p in prop::array::uniform4(0u8..3),
        ) {
            let cfg = AllocationConfig { priority: p, ..AllocationConfig::default() };
            let al = ThrusterAllocator::new(&cfg).unwrap();
            let a = al.allocate(tau);
            let (lo, hi) = al.limits();
            for t in a.thrust_n {
                prop_assert!(t >= lo - 1e-9 && t <= hi + 1e-9);
            }
            for s in a.setpoints {
                prop_assert!((-1.0 - 1e-12..=1.0 + 1e-12).contains(&s));
            }
            // The highest-priority group: achieved = α·demand, one α for the group, α in [0, 1].
            let top = *p.iter().max().unwrap();
            let group: Vec<usize> = (0..4).filter(|&d| p[d] == top).collect();
            let alpha = a.scale[group[0]];
            prop_assert!((0.0..=1.0).contains(&alpha));
            for &d in &group {
                prop_assert!((a.achieved[d] - alpha * tau[d]).abs() < 1e-6 * (1.0 + tau[d].abs()),
                    "dof {d}: {} vs {alpha}·{}", a.achieved[d], tau[d]);
            }
            // …and it is the largest α that fits: a bit more would leave the box.
            if alpha < 1.0 {
                let mut part = Vector4::zeros();
                for &d in &group { part[d] = tau[d]; }
                let more = al.pinv * part * (alpha + 1e-6);
                prop_assert!(!al.fits(&more) || group.iter().all(|&d| tau[d].abs() < 1e-9));
            }
        }
    }
}
