//! What can stop the bundle adjustment before it starts: its input is inconsistent.

/// Why [`super::bundle_adjust`] returned no result.
///
/// The adjustment itself cannot fail: a Levenberg–Marquardt step whose normal system is singular (the
/// sparse Cholesky factorisation fails) is retried with a larger damping, and the iterations stop when
/// no step lowers the cost. Only an input the adjustment cannot read is an error.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BundleError {
    /// [`super::BundleInput::features`] does not hold one feature set per camera.
    #[error("{features} feature sets for {cameras} cameras")]
    FeatureCount {
        /// The feature sets given.
        features: usize,
        /// The cameras given.
        cameras: usize,
    },
}
