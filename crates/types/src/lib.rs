//! The vocabulary every INSPECSUB crate speaks: one dive clock, the frames, Gaussian estimates and the
//! messages exchanged between sensors, the navigator, the controller, the log and the mosaic (paper §3, §4.1).
//!
//! Key decision: messages are plain structs of named SI scalars and fixed-size arrays, with serde and
//! JSON Schema derives, and no linear-algebra types inside. The dive log stores them as JSON whose schema
//! Foxglove can show, the CSV export flattens them by field name, and each consumer converts to
//! `nalgebra` at its own edge ([`cov3_to_matrix`], [`matrix_to_cov3`]). Keeping the wire form flat and
//! self-describing is what lets a user open a dive in tools that never heard of us.
#![deny(missing_docs)]

mod camera;
mod frames;
mod gaussian;
pub mod geometry;
mod messages;
pub mod stats;
pub mod text;

pub use camera::{CameraModel, Lens};
pub use frames::{DiveInfo, Geodetic, wrap_angle};
pub use gaussian::Gaussian;
pub use messages::*;

/// Seconds on the dive clock: one clock for every computer of the system, synchronised before the dive
/// (paper §2.2). Zero is [`DiveInfo::start_unix_s`].
pub type Time = f64;

/// A 3×3 covariance in its wire form (row-major), in the squared units of the quantity it belongs to.
pub type Cov3 = [[f64; 3]; 3];

/// Converts a wire covariance into a `nalgebra` matrix.
pub fn cov3_to_matrix(c: &Cov3) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::from_fn(|i, j| c[i][j])
}

/// Converts a `nalgebra` matrix into the wire form.
pub fn matrix_to_cov3(m: &nalgebra::Matrix3<f64>) -> Cov3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// A diagonal wire covariance from standard deviations.
pub fn cov3_diag(sigma: [f64; 3]) -> Cov3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        c[i][i] = sigma[i] * sigma[i];
    }
    c
}
