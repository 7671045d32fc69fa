//! Navigation (paper §4): the EKF navigator of the vehicle and the trajectory smoother of §4.5.
//!
//! - [`model`]: the state `[x y z ψ u v w r]` (eq. 1) and the constant-velocity model (eq. 3–5); the
//!   filter also carries the fix's slowly wandering error (DGPS) as three Gauss–Markov states, so that
//!   correlated fixes neither make it over-confident nor need a heuristic inflation. Estimates are the
//!   eq. 1 marginal.
//! - [`ekf`]: the measurement update of one sensor block (eq. 6–8), Joseph form, χ² gate.
//! - [`navigator`]: the online filter — initialisation (eq. 2), gating, timeouts, late USBL fixes.
//! - [`smoother`]: the augmented-state smoother of §4.5 and the fixed-interval RTS smoother.
//! - [`offline`]: a whole dive through the same navigator, then smoothed.
//! - [`evaluate`]: RMSE, NEES and 3σ containment against simulator truth.
//!
//! Key decision: the navigator is one filter with a short history of its own steps rather than a
//! filter plus special cases. A message older than the newest step — the USBL fix, which belongs to its
//! ping time but arrives seconds later — is inserted where it belongs and the steps after it are
//! re-propagated; the same history answers `estimate_at` for recent times, and the steps that leave it
//! are what the smoothers run on. Online (control loop at 10 Hz) and offline (`inspecsub navigate`) are
//! therefore the same code fed the same way.
#![deny(missing_docs)]

pub mod config;
pub mod ekf;
pub mod evaluate;
mod linalg;
pub mod model;
pub mod navigator;
pub mod offline;
pub mod smoother;

pub use config::{ConfigError, LateFixPolicy, NavConfig, ProcessNoise, SmootherMethod};
pub use evaluate::{Evaluation, Truth, anees_band, evaluate_estimates, evaluate_fixes, pool};
pub use navigator::{Fed, Gap, NavEstimate, NavReport, Navigator, Rejection, Sensor, SensorStats, Stale};
pub use offline::{OfflineRun, run};
