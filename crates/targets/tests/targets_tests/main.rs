//! The integration tests of `inspecsub-targets`, one module per subject, in one test binary: a file of its own
//! under `tests/` would be a binary of its own, linking the whole dependency tree again (issue 22:
//! CI time). Run one subject with `cargo test -p inspecsub-targets --test targets_tests SUBJECT::`.

mod gis_layers;
mod targets_dive;
mod targets_multiview;
mod targets_sim;
mod targets_truth;
