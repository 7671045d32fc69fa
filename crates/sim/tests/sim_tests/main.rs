//! The integration tests of `inspecsub-sim`, one module per subject, in one test binary: a file of its own
//! under `tests/` would be a binary of its own, linking the whole dependency tree again (issue 22:
//! CI time). Run one subject with `cargo test -p inspecsub-sim --test sim_tests SUBJECT::`.

mod camera_geometry;
mod camera_lattice;
mod camera_water;
mod dynamics;
mod scenario_config;
mod scenario_run;
mod sensor_statistics;
mod world_seabed;
