//! The integration tests of `inspecsub-io`, one module per subject, in one test binary: a file of its own
//! under `tests/` would be a binary of its own, linking the whole dependency tree again (issue 22:
//! CI time). Run one subject with `cargo test -p inspecsub-io --test io_tests SUBJECT::`.

mod common;
mod import_common;

mod added_columns;
mod folder;
mod foxglove_schemas;
mod import_csv;
mod import_export;
mod import_fuzz;
mod import_nmea;
mod import_pd6;
mod log_export_stats;
mod log_foxglove;
mod log_recovery;
mod log_roundtrip;
