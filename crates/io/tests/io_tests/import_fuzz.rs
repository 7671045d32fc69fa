//! Arbitrary bytes and mangled sentences never panic an importer, and every line is accounted for.

use crate::import_common;

use import_common::with_checksum;
use inspecsub_io::import::{self, Format, ImportOptions};
use proptest::prelude::*;
use std::path::Path;

fn import_bytes(format: Format, name: &str, bytes: &[u8]) {
    match import::import_bytes(format, Path::new(name), bytes, &ImportOptions::default()) {
        Ok(imp) => {
            for m in &imp.messages {
                assert!(m.check_finite().is_ok(), "{m:?}");
            }
            let r = &imp.reports[0];
            assert!(r.errors() <= r.lines, "{r}");
            let _ = r.to_string();
        }
        // CSV headers may be rejected; that is an answer, not a panic.
        Err(e) => assert_eq!(format, Format::Csv, "{e}"),
    }
}

/// Sentences close to valid ones: real prefixes with random fields, sometimes a valid checksum.
fn nmea_like() -> impl Strategy<Value = String> {
    let kind = prop::sample::select(vec![
        "GPGGA", "GPGST", "HEHDT", "SDDPT", "GPRMC", "GPZDA", "GPGSV", "PGRME",
    ]);
    let field = prop::sample::select(vec![
        "",
        "0",
        "1",
        "-1",
        "4807.038",
        "N",
        "S",
        "E",
        "W",
        "A",
        "V",
        "T",
        "M",
        "123519",
        "235959.99",
        "nan",
        "inf",
        "1e308",
        "99",
        "9999999999",
        "230394",
        "2012",
        "-05",
        "+",
        ".",
        "12:00",
    ]);
    (
        kind,
        prop::collection::vec(field, 0..16),
        any::<bool>(),
        prop::option::of("[0-9]{10}(\\.[0-9]{1,3})?"),
    )
        .prop_map(|(k, f, sum, host)| {
            let body = format!("{k},{}", f.join(","));
            let s = if sum {
                with_checksum(&body)
            } else {
                format!("${body}*00")
            };
            match host {
                Some(h) => format!("{h} {s}"),
                None => s,
            }
        })
}

fn pd6_like() -> impl Strategy<Value = String> {
    let id = prop::sample::select(vec![
        ":SA", ":TS", ":BI", ":BS", ":BE", ":BD", ":WI", ":ZZ", "BS", ":B",
    ]);
    let field = prop::sample::select(vec![
        "",
        " +24",
        "-32768",
        "A",
        "V",
        "7.13",
        "nan",
        "04081111563644",
        "99999999999999",
        "+",
        "1e400",
        "-0",
    ]);
    (id, prop::collection::vec(field, 0..8)).prop_map(|(i, f)| format!("{i},{}", f.join(",")))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        import_bytes(Format::Nmea, "f.nmea", &bytes);
        import_bytes(Format::Pd6, "f.pd6", &bytes);
        import_bytes(Format::Csv, "depth.csv", &bytes);
        let mut with_header = b"time,depth_m,variance_m2\n".to_vec();
        with_header.extend_from_slice(&bytes);
        import_bytes(Format::Csv, "depth.csv", &with_header);
    }

    #[test]
    fn mangled_nmea_never_panics(lines in prop::collection::vec(nmea_like(), 0..40)) {
        import_bytes(Format::Nmea, "f.nmea", lines.join("\r\n").as_bytes());
    }

    #[test]
    fn mangled_pd6_never_panics(lines in prop::collection::vec(pd6_like(), 0..40)) {
        import_bytes(Format::Pd6, "f.pd6", lines.join("\n").as_bytes());
    }

    #[test]
    fn mangled_csv_rows_never_panic(rows in prop::collection::vec("[-0-9a-zT:.,\" ]{0,40}", 0..30)) {
        let text = format!("time,u,v,w,bottom_lock,{}\n{}", cov_header(), rows.join("\n"));
        import_bytes(Format::Csv, "dvl.csv", text.as_bytes());
    }
}

fn cov_header() -> String {
    (0..9)
        .map(|k| format!("covariance_{}_{}", k / 3, k % 3))
        .collect::<Vec<_>>()
        .join(",")
}
