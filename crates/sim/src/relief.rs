//! The bottom as the acoustic sensors see it: a height field queried point by point, and ray casting into it
//! (echosounder cone, DVL beams).
//!
//! The sensors only need `z = bottom(x, y)`, so they depend on this one-method trait rather than on the
//! seabed generator; tests use analytic bottoms (a plane, a boulder) whose ranges are known exactly.

use nalgebra::Vector3;

/// A bottom surface given as a height field.
pub trait Relief: Sync {
    /// Depth of the bottom (NED z, metres, down positive) below the point (north `x`, east `y`) of {W}.
    fn bottom_z(&self, x: f64, y: f64) -> f64;

    /// Distance along the unit ray `dir` from `origin` to the bottom, if within `max_range`. The default
    /// marches the height field ([`ray_cast`]); a relief with an exact intersector overrides it.
    fn ray_range(&self, origin: Vector3<f64>, dir: Vector3<f64>, max_range: f64) -> Option<f64> {
        march(&|x, y| self.bottom_z(x, y), origin, dir, max_range)
    }
}

/// A flat bottom at a constant depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatBottom(pub f64);

impl Relief for FlatBottom {
    fn bottom_z(&self, _: f64, _: f64) -> f64 {
        self.0
    }
}

/// Largest slope (|∇z|) the ray caster assumes of the relief; ledges steeper than this may be crossed by one
/// step and found a few millimetres late.
const MAX_SLOPE: f64 = 4.0;

/// Distance along the ray `dir` (any length) from `origin` to the first intersection with the relief, if
/// within `max_range` metres.
pub fn ray_cast(relief: &dyn Relief, origin: Vector3<f64>, dir: Vector3<f64>, max_range: f64) -> Option<f64> {
    relief.ray_range(origin, dir.normalize(), max_range)
}

/// Marching with steps bounded by the vertical gap over the steepest slope the relief can have (a
/// conservative "sphere tracing" for height fields), then bisection to 0.1 mm.
fn march(
    bottom: &dyn Fn(f64, f64) -> f64,
    origin: Vector3<f64>,
    dir: Vector3<f64>,
    max_range: f64,
) -> Option<f64> {
    let horiz = dir[0].hypot(dir[1]);
    let gap = |s: f64| {
        let p = origin + dir * s;
        bottom(p[0], p[1]) - p[2]
    };
    let mut s = 0.0;
    let mut g = gap(s);
    if g <= 0.0 {
        return Some(0.0);
    }
    let rate = (dir[2] + MAX_SLOPE * horiz).max(1e-3);
    while s < max_range {
        let prev = s;
        s = (s + (g / rate).max(1e-3)).min(max_range);
        g = gap(s);
        if g <= 0.0 {
            let (mut lo, mut hi) = (prev, s);
            while hi - lo > 1e-4 {
                let mid = 0.5 * (lo + hi);
                if gap(mid) > 0.0 { lo = mid } else { hi = mid }
            }
            return Some(0.5 * (lo + hi));
        }
        if s >= max_range {
            break;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Boulder;
    impl Relief for Boulder {
        fn bottom_z(&self, x: f64, y: f64) -> f64 {
            let r2 = x * x + y * y;
            if r2 < 0.25 {
                10.0 - (0.25 - r2).sqrt()
            } else {
                10.0
            }
        }
    }

    #[test]
    fn a_slanted_ray_hits_a_plane_at_the_geometric_range() {
        let d = Vector3::new(0.3, -0.2, 1.0);
        let r = ray_cast(&FlatBottom(5.0), Vector3::new(1.0, 2.0, 3.0), d, 50.0).unwrap();
        assert!((r - 2.0 * d.norm() / d[2]).abs() < 1e-3, "{r}");
        assert!(ray_cast(&FlatBottom(5.0), Vector3::zeros(), d, 4.0).is_none());
    }

    #[test]
    fn a_vertical_ray_over_a_boulder_reads_its_top() {
        let r = ray_cast(&Boulder, Vector3::new(0.0, 0.0, 8.0), Vector3::z(), 20.0).unwrap();
        assert!((r - 1.5).abs() < 1e-3, "{r}");
    }
}
