//! The simulated reservoir (paper §3.2, hardware in the loop; §2 for the vehicle and the surface unit, §6
//! for the Mequinenza site): the seabed, the anchored boat with its surface unit, the vehicle's dynamics,
//! every sensor with its real rate and errors, the downward camera, and the runner that writes a complete
//! dive folder with its ground truth.
//!
//! Key decision: the *motion* and the *measurement* of the vehicle are separate. [`SensorSuite`] turns a
//! stream of true states into the dive log's messages and knows nothing of who moves the vehicle: today the
//! kinematic [`survey::SurveyFlyer`] flies a prescribed lawnmower along truth; the control stack will fly
//! [`vehicle::Vehicle`] (Fossen dynamics stepped from thruster setpoints) and feed the same suite, so the
//! same world and sensors serve both.
//!
//! Running a dive from code:
//! ```no_run
//! use inspecsub_sim as sim;
//! let cfg = sim::ScenarioConfig::preset("mequinenza").unwrap();
//! let summary = sim::run_scenario(&cfg, std::path::Path::new("DIVE"), &mut |p| {
//!     eprintln!("{:.0}/{:.0} s", p.sim_time_s, p.duration_s)
//! })
//! .unwrap();
//! println!("{} messages, {} images", summary.log.message_count, summary.images);
//! ```
#![deny(missing_docs)]

pub mod boat;
pub mod camera;
pub mod config;
pub mod relief;
pub mod scenario;
pub mod sensor_flight;
pub mod sensors;
pub mod suite;
pub mod surface;
pub mod survey;
pub mod target_views;
pub mod truth_geotiff;
pub mod vehicle;
pub mod world;

pub use config::{ConfigError, PRESETS, ScenarioConfig};
pub use relief::Relief;
pub use scenario::{Progress, RunSummary, SimError, Stage, build_seabed, dive_info, run_scenario};
pub use sensor_flight::fly_sensors;
pub use sensors::VehicleTruth;
pub use suite::SensorSuite;
pub use vehicle::{Vehicle, VehicleConfig, VehicleState};

/// `v > 0`, false for NaN: the check every configuration value goes through.
pub(crate) fn positive(v: f64) -> bool {
    v > 0.0
}

/// `v ≥ 0`, false for NaN.
pub(crate) fn non_negative(v: f64) -> bool {
    v >= 0.0
}
