//! The integration tests of `inspecsub-nav`, one module per subject, in one test binary: a file of its own
//! under `tests/` would be a binary of its own, linking the whole dependency tree again (issue 22:
//! CI time). Run one subject with `cargo test -p inspecsub-nav --test nav_tests SUBJECT::`.

mod common;

mod consistency;
mod mequinenza;
mod synthetic;
