//! Any bytes fed to the nmea importer: no panic, every kept message finite.
#![no_main]

use inspecsub_io::import::{Format, ImportOptions, import_bytes};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(imp) = import_bytes(
        Format::Nmea,
        Path::new("capture.nmea"),
        data,
        &ImportOptions::default(),
    ) {
        assert!(imp.messages.iter().all(|m| m.check_finite().is_ok()));
        let _ = imp.reports.iter().map(ToString::to_string).count();
    }
});
