//! Vehicle dynamics of an Ictineu-like open-frame vehicle (Fossen 2011, ch. 6–7), stepped from thruster
//! setpoints.
//!
//! The model is the full 6-DOF rigid body with added mass, Coriolis, linear + quadratic damping and
//! restoring forces, because roll and pitch are not *removed* on the real vehicle: they are passively stable
//! (centre of buoyancy above the centre of gravity) and oscillate a little when the thrusters push. The four
//! controlled degrees of freedom (surge, sway, heave, yaw) are the ones the thrusters act on.
//!
//! Simplifications, each small for a 50 kg vehicle moving at < 1 m/s: the body origin is the centre of
//! gravity, the mass and damping matrices are diagonal (the frame is nearly symmetric about its three planes),
//! and the water current is constant in {W}, entering through the relative velocity ν_r = ν − ν_c in the
//! hydrodynamic terms only (the `M_A ν̇_c` term of a rotating body in a constant current is dropped).
//!
//! Parameter sources: mass 52 kg and the 0.8 × 0.5 × 0.5 m frame from Ribas et al. (2007), "Ictineu AUV wins
//! the first SAUC-E competition", ICRA; slight positive buoyancy from the paper's §2.1 (10.5 l of foam
//! weighing 0.6 kg); 6 Seabotix SBT150/BTD150 thrusters of about 22 N bollard thrust (2.2 kgf, Seabotix
//! datasheet; paper §2.1), 4 horizontal in a rhombus at 45° and 2 vertical. Inertias are those of a uniform
//! box of that size; added masses are ~30–70 % of the rigid mass, the usual range for open-frame ROVs; the
//! quadratic drag is ½ ρ C_d A with C_d ≈ 1.2 and the frame's effective projected areas, which gives the
//! 0.5–0.7 m/s top speeds reported for vehicles of this class.

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use types::{Time, TruthPose};

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// One thruster: where it is, where it pushes, how strong and how quick it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrusterConfig {
    /// Position of the propeller in {V}, m.
    pub position_m: [f64; 3],
    /// Unit direction of the thrust for a positive setpoint, in {V}.
    pub direction: [f64; 3],
}

/// Parameters of the vehicle model. Units SI; damping coefficients are positive magnitudes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleConfig {
    /// Dry mass, kg (Ictineu: 52 kg).
    pub mass_kg: f64,
    /// Moments of inertia about x, y, z of {V} through the centre of gravity, kg·m².
    pub inertia_kg_m2: [f64; 3],
    /// Added mass in surge, sway, heave (kg) and added inertia in roll, pitch, yaw (kg·m²), as positive numbers
    /// (−X_u̇, −Y_v̇, −Z_ẇ, −K_ṗ, −M_q̇, −N_ṙ).
    pub added_mass: [f64; 6],
    /// Linear damping per DOF (u v w p q r): N·s/m or N·m·s/rad.
    pub linear_damping: [f64; 6],
    /// Quadratic damping per DOF: N·s²/m² or N·m·s²/rad².
    pub quadratic_damping: [f64; 6],
    /// Buoyancy minus weight, N; positive means the vehicle floats up with the thrusters off.
    pub net_buoyancy_n: f64,
    /// Height of the centre of buoyancy above the centre of gravity, m (roll/pitch stiffness B·BG).
    pub metacentric_height_m: f64,
    /// Full forward thrust of one thruster, N.
    pub max_thrust_n: f64,
    /// Full reverse thrust as a fraction of the forward one (propellers are designed for one direction).
    pub reverse_thrust_ratio: f64,
    /// First-order time constant of a thruster's thrust following its setpoint, s.
    pub thruster_time_constant_s: f64,
    /// The six thrusters, in the order of [`types::ThrusterSetpoints`]: bow-port, bow-starboard,
    /// stern-port, stern-starboard (horizontal), then port and starboard vertical.
    pub thrusters: [ThrusterConfig; 6],
    /// Water current in {W} (north, east, down), m/s.
    pub current_ned_m_s: [f64; 3],
    /// Largest internal integration step, s; [`Vehicle::step`] subdivides longer steps.
    pub max_step_s: f64,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        let c45 = std::f64::consts::FRAC_1_SQRT_2;
        // Rhombus: the bow pair points forward and inward, the stern pair forward and outward, so equal
        // setpoints give pure surge and the yaw, sway and surge columns are independent.
        let h = |x: f64, y: f64, dy: f64| ThrusterConfig {
            position_m: [x, y, 0.02],
            direction: [c45, dy * c45, 0.0],
        };
        let vert = |y: f64| ThrusterConfig {
            position_m: [0.0, y, 0.0],
            direction: [0.0, 0.0, 1.0],
        };
        Self {
            mass_kg: 52.0,
            // Uniform box 0.8 (x) × 0.5 (y) × 0.5 (z) m: I = m (a² + b²) / 12.
            inertia_kg_m2: [2.17, 3.86, 3.86],
            added_mass: [15.0, 25.0, 35.0, 1.0, 1.5, 1.0],
            linear_damping: [5.0, 6.0, 8.0, 5.0, 6.0, 3.0],
            // ½ ρ C_d A with C_d 1.2 and effective areas 0.2, 0.3, 0.35 m²; rotations estimated from the
            // same drag on the ends of the frame.
            quadratic_damping: [120.0, 180.0, 210.0, 10.0, 15.0, 20.0],
            // The paper's foam (10.5 l, 0.6 kg) trimmed to about 0.5 kgf of positive buoyancy.
            net_buoyancy_n: 4.9,
            // Heavy batteries low and foam high (paper §2.1): a stiff 8 cm.
            metacentric_height_m: 0.08,
            max_thrust_n: 22.0,
            reverse_thrust_ratio: 1.0,
            thruster_time_constant_s: 0.2,
            thrusters: [
                h(0.25, -0.2, 1.0),
                h(0.25, 0.2, -1.0),
                h(-0.25, -0.2, -1.0),
                h(-0.25, 0.2, 1.0),
                vert(-0.2),
                vert(0.2),
            ],
            current_ned_m_s: [0.0, 0.0, 0.0],
            max_step_s: 0.01,
        }
    }
}

impl VehicleConfig {
    /// The 6×6 thrust configuration matrix: column `i` is the generalised force (X Y Z K M N) of thruster
    /// `i` at 1 N. The control crate's thruster allocation inverts this.
    pub fn thrust_matrix(&self) -> [[f64; 6]; 6] {
        let mut t = [[0.0; 6]; 6];
        for (i, th) in self.thrusters.iter().enumerate() {
            let d = Vector3::from(th.direction).normalize();
            let m = Vector3::from(th.position_m).cross(&d);
            for k in 0..3 {
                t[k][i] = d[k];
                t[k + 3][i] = m[k];
            }
        }
        t
    }

    /// Checks the parameters, naming the first bad field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, m: &str| Err((f.to_string(), m.to_string()));
        if !crate::positive(self.mass_kg) {
            return bad("mass_kg", "must be positive");
        }
        if self.inertia_kg_m2.iter().any(|v| !crate::positive(*v)) {
            return bad("inertia_kg_m2", "must be positive");
        }
        for (name, arr) in [
            ("added_mass", &self.added_mass),
            ("linear_damping", &self.linear_damping),
            ("quadratic_damping", &self.quadratic_damping),
        ] {
            if arr.iter().any(|v| !crate::non_negative(*v)) {
                return bad(name, "must be non-negative");
            }
        }
        if !crate::positive(self.max_thrust_n) {
            return bad("max_thrust_n", "must be positive");
        }
        if !(0.0..=1.0).contains(&self.reverse_thrust_ratio) {
            return bad("reverse_thrust_ratio", "must be within [0, 1]");
        }
        if !crate::positive(self.thruster_time_constant_s) {
            return bad("thruster_time_constant_s", "must be positive");
        }
        if !crate::positive(self.max_step_s) {
            return bad("max_step_s", "must be positive");
        }
        if !self.net_buoyancy_n.is_finite() || !self.metacentric_height_m.is_finite() {
            return bad("net_buoyancy_n", "must be finite");
        }
        if self
            .thrusters
            .iter()
            .any(|t| Vector3::from(t.direction).norm() < 1e-9)
        {
            return bad("thrusters.direction", "must not be zero");
        }
        Ok(())
    }
}

/// The state of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Position and attitude η = (x, y, z, φ, θ, ψ): NED metres and ZYX Euler angles in radians.
    pub eta: [f64; 6],
    /// Body velocity ν = (u, v, w, p, q, r), m/s and rad/s, over the ground.
    pub nu: [f64; 6],
    /// Present thrust of each thruster, N (after the first-order lag).
    pub thrust_n: [f64; 6],
}

impl VehicleState {
    /// A state at rest at `position` with heading `yaw`.
    pub fn at_rest(position: [f64; 3], yaw: f64) -> Self {
        Self {
            eta: [position[0], position[1], position[2], 0.0, 0.0, yaw],
            ..Default::default()
        }
    }

    /// The ground-truth message of this state.
    pub fn truth(&self, time: Time) -> TruthPose {
        let mut truth = TruthPose::of_state(time, self.eta, self.nu);
        truth.yaw = types::wrap_angle(truth.yaw);
        truth
    }

    /// Rotation {V} → {W}.
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_euler_angles(self.eta[3], self.eta[4], self.eta[5])
    }

    /// This state as the sample a [`crate::SensorSuite`] is fed at `time`.
    pub fn sample(&self, time: Time) -> crate::VehicleTruth {
        crate::VehicleTruth {
            time,
            eta: self.eta,
            nu: self.nu,
        }
    }
}

/// The simulated vehicle: [`VehicleConfig`] + [`VehicleState`], stepped by [`Vehicle::step`].
#[derive(Debug, Clone)]
pub struct Vehicle {
    cfg: VehicleConfig,
    state: VehicleState,
    mass: [f64; 6],
    thrust_matrix: [[f64; 6]; 6],
}

impl Vehicle {
    /// A vehicle with the given parameters and initial state. The configuration should have passed
    /// [`VehicleConfig::validate`].
    pub fn new(cfg: VehicleConfig, state: VehicleState) -> Self {
        let m = cfg.mass_kg;
        let i = cfg.inertia_kg_m2;
        let a = cfg.added_mass;
        let mass = [
            m + a[0],
            m + a[1],
            m + a[2],
            i[0] + a[3],
            i[1] + a[4],
            i[2] + a[5],
        ];
        let thrust_matrix = cfg.thrust_matrix();
        Self {
            cfg,
            state,
            mass,
            thrust_matrix,
        }
    }

    /// The present state.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// The parameters.
    pub fn config(&self) -> &VehicleConfig {
        &self.cfg
    }

    /// Replaces the water current ({W}, m/s).
    pub fn set_current(&mut self, current_ned_m_s: [f64; 3]) {
        self.cfg.current_ned_m_s = current_ned_m_s;
    }

    /// Advances the vehicle by `dt` seconds with the thruster `setpoints` (normalised to [−1, 1] of full
    /// thrust; values beyond are saturated, NaN counts as 0) held constant over the step.
    pub fn step(&mut self, setpoints: &[f64; 6], dt: f64) {
        if !crate::positive(dt) {
            return;
        }
        let n = (dt / self.cfg.max_step_s).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let cmd: [f64; 6] = std::array::from_fn(|i| {
            let s = if setpoints[i].is_finite() {
                setpoints[i].clamp(-1.0, 1.0)
            } else {
                0.0
            };
            let full = if s >= 0.0 {
                self.cfg.max_thrust_n
            } else {
                self.cfg.max_thrust_n * self.cfg.reverse_thrust_ratio
            };
            s * full
        });
        let alpha = 1.0 - (-h / self.cfg.thruster_time_constant_s).exp();
        for _ in 0..n {
            // Thrust lag integrated exactly; the rigid body by RK4 with the thrust of the sub-step's start.
            let tau = self.generalised_force(&self.state.thrust_n);
            let s0 = (self.state.eta, self.state.nu);
            let k1 = self.derivative(&s0.0, &s0.1, &tau);
            let s1 = add(&s0, &k1, h / 2.0);
            let k2 = self.derivative(&s1.0, &s1.1, &tau);
            let s2 = add(&s0, &k2, h / 2.0);
            let k3 = self.derivative(&s2.0, &s2.1, &tau);
            let s3 = add(&s0, &k3, h);
            let k4 = self.derivative(&s3.0, &s3.1, &tau);
            for j in 0..6 {
                self.state.eta[j] += h / 6.0 * (k1.0[j] + 2.0 * k2.0[j] + 2.0 * k3.0[j] + k4.0[j]);
                self.state.nu[j] += h / 6.0 * (k1.1[j] + 2.0 * k2.1[j] + 2.0 * k3.1[j] + k4.1[j]);
            }
            self.state.eta[5] = types::wrap_angle(self.state.eta[5]);
            for (t, c) in self.state.thrust_n.iter_mut().zip(cmd) {
                *t += (c - *t) * alpha;
            }
        }
    }

    /// τ = T · f: the generalised force of the thrusts.
    pub fn generalised_force(&self, thrust_n: &[f64; 6]) -> [f64; 6] {
        std::array::from_fn(|k| (0..6).map(|i| self.thrust_matrix[k][i] * thrust_n[i]).sum())
    }

    /// (η̇, ν̇) at a state under the generalised force τ.
    fn derivative(&self, eta: &[f64; 6], nu: &[f64; 6], tau: &[f64; 6]) -> ([f64; 6], [f64; 6]) {
        let (phi, theta, psi) = (eta[3], eta[4], eta[5]);
        let rot = Rotation3::from_euler_angles(phi, theta, psi);
        let v = Vector3::new(nu[0], nu[1], nu[2]);
        let w = Vector3::new(nu[3], nu[4], nu[5]);
        // Kinematics, Fossen eq. 2.40: ṗ = R v; Euler rates from the body rates (singular only at θ = ±90°).
        let pdot = rot * v;
        let (sp, cp) = phi.sin_cos();
        let (st, ct) = theta.sin_cos();
        let ct = if ct.abs() < 1e-6 { 1e-6f64.copysign(ct) } else { ct };
        let phidot = w[0] + sp * st / ct * w[1] + cp * st / ct * w[2];
        let thetadot = cp * w[1] - sp * w[2];
        let psidot = sp / ct * w[1] + cp / ct * w[2];

        // Hydrodynamic terms act on the velocity relative to the water.
        let vc = rot.inverse() * Vector3::from(self.cfg.current_ned_m_s);
        let vr = v - vc;
        let m = &self.mass;
        let mr = |a: &Vector3<f64>| Vector3::new(m[3] * a[0], m[4] * a[1], m[5] * a[2]);
        let added = Vector3::new(
            self.cfg.added_mass[0],
            self.cfg.added_mass[1],
            self.cfg.added_mass[2],
        );
        // Coriolis–centripetal, Fossen eq. 6.43 for diagonal inertia: [ω × M₁₁v ; v × M₁₁v + ω × M₂₂ω],
        // rigid body on ν and added mass on ν_r.
        let mrb_v = self.cfg.mass_kg * v;
        let ma_vr = added.component_mul(&vr);
        let c_lin = w.cross(&mrb_v) + w.cross(&ma_vr);
        let c_ang = vr.cross(&ma_vr) + w.cross(&mr(&w));
        let rel = [vr[0], vr[1], vr[2], w[0], w[1], w[2]];
        let d: [f64; 6] = std::array::from_fn(|i| {
            (self.cfg.linear_damping[i] + self.cfg.quadratic_damping[i] * rel[i].abs()) * rel[i]
        });
        // Restoring forces, Fossen eq. 4.6 with r_g = 0 and r_b = (0, 0, −BG).
        let weight = self.cfg.mass_kg * GRAVITY;
        let buoy = weight + self.cfg.net_buoyancy_n;
        let wb = weight - buoy;
        let bg = buoy * self.cfg.metacentric_height_m;
        let g = [wb * st, -wb * ct * sp, -wb * ct * cp, bg * ct * sp, bg * st, 0.0];
        let c = [c_lin[0], c_lin[1], c_lin[2], c_ang[0], c_ang[1], c_ang[2]];
        let nudot: [f64; 6] = std::array::from_fn(|i| (tau[i] - c[i] - d[i] - g[i]) / m[i]);
        ([pdot[0], pdot[1], pdot[2], phidot, thetadot, psidot], nudot)
    }
}

type Pair = ([f64; 6], [f64; 6]);

fn add(s: &Pair, k: &Pair, h: f64) -> Pair {
    (
        std::array::from_fn(|i| s.0[i] + h * k.0[i]),
        std::array::from_fn(|i| s.1[i] + h * k.1[i]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn equal_horizontal_setpoints_give_pure_surge() {
        let cfg = VehicleConfig::default();
        let v = Vehicle::new(cfg, VehicleState::default());
        let tau = v.generalised_force(&[10.0, 10.0, 10.0, 10.0, 0.0, 0.0]);
        assert!((tau[0] - 40.0 * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9);
        assert!(tau[1].abs() < 1e-12 && tau[5].abs() < 1e-12 && tau[3].abs() < 1e-12);
    }

    #[test]
    fn the_rhombus_spans_surge_sway_and_yaw() {
        let t = VehicleConfig::default().thrust_matrix();
        // The 3×3 block (X, Y, N) × (first three thrusters) must be invertible.
        let m = Matrix3::from_fn(|r, c| t[[0, 1, 5][r]][c]);
        assert!(m.determinant().abs() > 1e-3);
    }
}
