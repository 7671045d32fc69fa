//! Navigation quantities over time, interpolated at each image's time, and the dead reckoning from the
//! navigation's body velocity.

/// Samples of one quantity over time, interpolated linearly (angles unwrapped first).
pub(super) struct Series {
    t: Vec<f64>,
    v: Vec<f64>,
}

impl Series {
    /// The samples `(time, value)` in time order; `angle`: radians, unwrapped so that interpolation
    /// never crosses ±π the long way.
    pub(super) fn new(mut pairs: Vec<(f64, f64)>, angle: bool) -> Self {
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (t, mut v): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
        if angle {
            for i in 1..v.len() {
                let d = types::wrap_angle(v[i] - v[i - 1]);
                v[i] = v[i - 1] + d;
            }
        }
        Self { t, v }
    }

    /// The first and last sample times.
    pub(super) fn span(&self) -> Option<(f64, f64)> {
        Some((*self.t.first()?, *self.t.last()?))
    }

    /// The value at `time`; `None` outside the samples' span (no extrapolation).
    pub(super) fn at(&self, time: f64) -> Option<f64> {
        let (t0, t1) = self.span()?;
        if time < t0 || time > t1 {
            return None;
        }
        let k = self.t.partition_point(|&x| x <= time);
        if k == 0 {
            return Some(self.v[0]);
        }
        if k == self.t.len() {
            return Some(self.v[k - 1]);
        }
        let (ta, tb) = (self.t[k - 1], self.t[k]);
        let f = if tb > ta { (time - ta) / (tb - ta) } else { 0.0 };
        Some(self.v[k - 1] + f * (self.v[k] - self.v[k - 1]))
    }
}

/// The navigation's dead reckoning (north, east, m, from its first sample): its body velocity
/// (`(time, [u surge, v sway])`, m/s) turned by its heading and integrated by the trapezoid rule; empty
/// series without velocity. Hand-written: a running sum, nothing a crate would add.
pub(super) fn dead_reckoning(mut velocity: Vec<(f64, [f64; 2])>, yaw: &Series) -> [Series; 2] {
    velocity.sort_by(|a, b| a.0.total_cmp(&b.0));
    let world: Vec<(f64, [f64; 2])> = velocity
        .iter()
        .map(|&(t, [u, v])| {
            let (s, c) = yaw.at(t).unwrap_or(0.0).sin_cos();
            (t, [u * c - v * s, u * s + v * c])
        })
        .collect();
    let (mut north, mut east) = (Vec::with_capacity(world.len()), Vec::with_capacity(world.len()));
    let mut acc = [0.0f64; 2];
    for (k, &(t, vel)) in world.iter().enumerate() {
        if let Some(&(t0, v0)) = k.checked_sub(1).map(|p| &world[p]) {
            for a in 0..2 {
                acc[a] += 0.5 * (v0[a] + vel[a]) * (t - t0);
            }
        }
        north.push((t, acc[0]));
        east.push((t, acc[1]));
    }
    [Series::new(north, false), Series::new(east, false)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_interpolates_and_unwraps_angles() {
        let s = Series::new(vec![(0.0, 3.1), (1.0, -3.1)], true);
        let mid = s.at(0.5).unwrap();
        assert!(
            (types::wrap_angle(mid) - std::f64::consts::PI).abs() < 1e-9,
            "{mid}"
        );
        assert!(s.at(1.5).is_none());
        let l = Series::new(vec![(2.0, 4.0), (0.0, 0.0)], false);
        assert_eq!(l.at(1.0), Some(2.0));
    }

    /// The dead reckoning integrates the navigation's body velocity along its heading (against the
    /// closed form of a constant velocity and a turn); without velocity there is none.
    #[test]
    fn the_dead_reckoning_integrates_the_velocity_along_the_heading() {
        let times: Vec<f64> = (0..=100).map(|k| k as f64 * 0.1).collect();
        // Heading east for 5 s, then north-east; surge 0.1 m/s, sway 0.05 m/s to starboard.
        let yaw = Series::new(
            times
                .iter()
                .map(|&t| (t, if t < 5.0 { 90f64 } else { 45.0 }.to_radians()))
                .collect(),
            true,
        );
        let velocity = times.iter().map(|&t| (t, [0.1, 0.05])).collect();
        let [n, e] = dead_reckoning(velocity, &yaw);
        // East: north −0.05, east +0.1 m/s. North-east: surge and sway turned by 45°.
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let (vn, ve) = (0.1 * c - 0.05 * c, 0.1 * c + 0.05 * c);
        let want = |t: f64| {
            if t <= 5.0 {
                [-0.05 * t, 0.1 * t]
            } else {
                [-0.25 + vn * (t - 5.0), 0.5 + ve * (t - 5.0)]
            }
        };
        // The heading turns within one 0.1 s step at 5 s: the trapezoid averages the two velocities over it
        // (4.3 mm from the sudden turn assumed here).
        for t in [2.0, 4.9, 7.5, 10.0] {
            let (got, w) = ([n.at(t).unwrap(), e.at(t).unwrap()], want(t));
            let tol = if t > 4.9 { 5e-3 } else { 1e-9 };
            assert!(
                (got[0] - w[0]).abs() < tol && (got[1] - w[1]).abs() < tol,
                "t {t}: {got:?} vs {w:?}"
            );
        }
        let [n, e] = dead_reckoning(Vec::new(), &yaw);
        assert!(n.at(0.5).is_none() && e.at(0.5).is_none());
    }
}
