//! GoTo: straight to a point and heading.

use super::law::{K_XY, K_YAW, K_Z, MAX_YAW_RATE, clampf, req, to_body, yaw_rate_for};
use super::params::Reader;
use super::{Behaviour, Context, Output, ParamError, Params, Status};

/// GoTo (x, y, z, ψ): straight to a point and heading; fails when it stops making progress.
#[derive(Debug, Clone)]
pub struct GoTo {
    /// Target north, east, depth, m.
    pub target: [f64; 3],
    /// Target heading, rad.
    pub heading_rad: f64,
    /// Goal radius, m.
    pub tolerance_m: f64,
    /// Cruise speed, m/s.
    pub speed_mps: f64,
    /// No 0.1 m of progress in this long is a failure, s.
    pub stall_s: f64,
    best: Option<(f64, f64)>,
}

impl GoTo {
    /// From MCL parameters (`x y z heading_deg tolerance_m speed_mps`).
    pub fn from_params(p: &Params) -> Result<Self, ParamError> {
        let mut g = Self {
            target: [0.0; 3],
            heading_rad: 0.0,
            tolerance_m: 0.1,
            speed_mps: 0.3,
            stall_s: 60.0,
            best: None,
        };
        let r = Reader {
            behaviour: "GoTo",
            params: p,
        };
        r.required("x", &mut g.target[0])?;
        r.required("y", &mut g.target[1])?;
        r.required("z", &mut g.target[2])?;
        let mut h = 0.0;
        r.required("heading_deg", &mut h)?;
        g.heading_rad = h.to_radians();
        g.reconfigure(p)?;
        Ok(g)
    }
}

impl Behaviour for GoTo {
    fn name(&self) -> &'static str {
        "GoTo"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        let w = ctx.world;
        if !w.nav_ok {
            return Output::new([None; 4], Status::Running);
        }
        let e = [
            self.target[0] - w.pose[0],
            self.target[1] - w.pose[1],
            self.target[2] - w.pose[2],
        ];
        let dh = e[0].hypot(e[1]);
        let d = dh.hypot(e[2]);
        let herr = w.heading_error(self.heading_rad);
        if d < self.tolerance_m && herr.abs() < 5f64.to_radians() {
            return Output::new([req(0.0), req(0.0), req(0.0), req(0.0)], Status::Done);
        }
        match self.best {
            Some((best, _)) if d < best - 0.1 => self.best = Some((d, w.time)),
            Some((_, since)) if w.time - since > self.stall_s => {
                return Output::new(
                    [None; 4],
                    Status::Failed(format!(
                        "no progress for {:.0} s, {d:.2} m from the goal",
                        self.stall_s
                    )),
                );
            }
            None => self.best = Some((d, w.time)),
            _ => {}
        }
        let sp = (K_XY * dh).min(self.speed_mps);
        let (vn, ve) = if dh > 1e-9 {
            (sp * e[0] / dh, sp * e[1] / dh)
        } else {
            (0.0, 0.0)
        };
        let (u, v) = to_body(vn, ve, w.pose[3]);
        let wz = clampf(K_Z * e[2], self.speed_mps);
        let r = yaw_rate_for(w, self.heading_rad, K_YAW, MAX_YAW_RATE);
        Output::new([req(u), req(v), req(wz), req(r)], Status::Running)
    }
    fn reconfigure(&mut self, p: &Params) -> Result<(), ParamError> {
        let r = Reader {
            behaviour: "GoTo",
            params: p,
        };
        r.number("x", &mut self.target[0])?;
        r.number("y", &mut self.target[1])?;
        r.number("z", &mut self.target[2])?;
        let mut h = self.heading_rad.to_degrees();
        r.number("heading_deg", &mut h)?;
        self.heading_rad = h.to_radians();
        r.positive("tolerance_m", &mut self.tolerance_m)?;
        r.positive("speed_mps", &mut self.speed_mps)?;
        self.best = None;
        Ok(())
    }
}
