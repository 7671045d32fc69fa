//! The integration tests of `inspecsub`, one module per subject, in one test binary: a file of its own
//! under `tests/` would be a binary of its own, linking the whole dependency tree again (issue 22:
//! CI time). Run one subject with `cargo test -p inspecsub --test cli_tests SUBJECT::`.

mod damaged_input;
mod demo_mussels;
mod dive_exposure;
mod gis_layers;
mod log_import;
mod mission_check;
mod mosaic_unnavigated;
mod navigate_foxglove;
mod process;
mod register;
