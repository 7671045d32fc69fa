//! The simulated reservoir (paper §3.2, hardware in the loop): seabed, boat and surface unit, vehicle,
//! sensors and camera.

pub mod camera;
pub mod world;
