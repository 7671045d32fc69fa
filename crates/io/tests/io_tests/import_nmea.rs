//! NMEA import against values read by hand from real sentences (tests/data/nmea, from pynmea2 and gpsd
//! captures of real receivers) and against the definitions of NMEA 0183 fields.

use crate::import_common;

use import_common::{close, real_block, unix, with_checksum, write};
use inspecsub_io::import::{Format, ImportOptions, Issue, NaiveDate, import_files};
use types::Message;

fn gps(m: &[Message]) -> Vec<&types::GpsFix> {
    m.iter()
        .filter_map(|m| if let Message::Gps(g) = m { Some(g) } else { None })
        .collect()
}

fn import_text(name: &str, text: &str, opts: &ImportOptions) -> inspecsub_io::import::Import {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), name, text);
    import_files(Format::Nmea, &[p], opts).unwrap()
}

#[test]
fn humminbird_capture_gives_fixes_and_echosounder_altitudes_on_the_rmc_date() {
    let imp = import_text(
        "humminbird.nmea",
        &real_block("humminbird-M37.log"),
        &ImportOptions::default(),
    );
    let r = &imp.reports[0];
    assert_eq!(r.errors(), 0, "{r}");
    assert_eq!(r.messages.get("gps"), Some(&3));
    assert_eq!(r.messages.get("altitude"), Some(&11));
    // Clock zero: the first DPT takes the time of the RMC before it, 2006-09-16 19:41:01 UTC.
    assert_eq!(imp.info.start_unix_s, unix(2006, 9, 16, 19, 41, 1.0));
    let fixes = gps(&imp.messages);
    // $INGGA,194104,4426.1138,N,07140.5536,W,2,10,0.9,267.9,M,,,, : 44° 26.1138' N, 71° 40.5536' W.
    let f = fixes[0];
    assert!(close(f.latitude_deg, 44.0 + 26.1138 / 60.0, 1e-12));
    assert!(close(f.longitude_deg, -(71.0 + 40.5536 / 60.0), 1e-12));
    assert!(
        close(f.height_m, 267.9, 1e-9),
        "no geoid separation: MSL height kept"
    );
    assert!(close(f.time, 3.0, 1e-6));
    // DGPS (quality 2), HDOP 0.9, no GST: σ per horizontal axis = 0.9 × UERE_dgps / √2.
    let axis = 0.9 * ImportOptions::default().nmea.uere_dgps_m / 2f64.sqrt();
    assert!(close(f.covariance[0][0], axis * axis, 1e-12));
    assert_eq!(f.covariance[0][1], 0.0);
    assert_eq!(imp.info.origin.latitude_deg, f.latitude_deg);
    assert!(r.count(Issue::HeightNotEllipsoidal) == 3 && r.count(Issue::AssumedAccuracy) == 3);
    // $INDPT,2.1,0.0 then $INDPT,2.0,0.0: depth below the transducer, offset 0.
    let alts: Vec<f64> = imp
        .messages
        .iter()
        .filter_map(|m| {
            if let Message::Altitude(a) = m {
                Some(a.altitude_m)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(alts[..4], [2.1, 2.0, 2.1, 2.1]);
}

#[test]
fn polarx2_gst_error_ellipse_gives_the_full_horizontal_covariance() {
    let imp = import_text(
        "polarx2.nmea",
        &real_block("polarx2.log"),
        &ImportOptions::default(),
    );
    let r = &imp.reports[0];
    assert_eq!(r.errors(), 0, "{r}");
    let f = gps(&imp.messages)[0];
    assert!(close(f.latitude_deg, 38.0 + 44.24011 / 60.0, 1e-12));
    assert!(close(f.longitude_deg, -(9.0 + 8.43828 / 60.0), 1e-12));
    // $GPGST,112257.00,0.387,317.719,3.872,1.791,317.563,10.659,180.746: the receiver's own σ lat / σ lon
    // are reproduced by the ellipse (a = 317.719, b = 3.872, θ = 1.791°) to the printed digits …
    assert!(close(f.covariance[0][0].sqrt(), 317.563, 0.01));
    assert!(close(f.covariance[1][1].sqrt(), 10.659, 0.01));
    // … and the north-east term is (a² − b²) sin θ cos θ = 3152.9 m² (by hand), correlation 0.93.
    assert!(close(f.covariance[0][1], 3152.9, 0.5));
    assert_eq!(f.covariance[0][1], f.covariance[1][0]);
    // This GGA has no altitude (`1,03,10.5,,,,,,`): the height is unknown, 0 m with σ 100 m, whatever
    // GST's σ height says.
    assert_eq!(f.height_m, 0.0);
    assert!(close(f.covariance[2][2].sqrt(), 100.0, 1e-9));
    assert_eq!(imp.info.origin.height_m, 0.0);
    assert!(
        imp.warnings.iter().any(|w| w.contains("no GPS fix has a height")),
        "{:?}",
        imp.warnings
    );
    // ZDA 22/03/2012 with empty zone fields gives the date.
    assert_eq!(imp.info.start_unix_s, unix(2012, 3, 22, 11, 22, 57.0));
}

#[test]
fn skytraq_gst_with_an_inconsistent_ellipse_falls_back_to_sigma_lat_lon() {
    let imp = import_text(
        "skytraq.nmea",
        &real_block("skytraq-dgps.log"),
        &ImportOptions::default(),
    );
    let r = &imp.reports[0];
    assert_eq!(r.errors(), 0, "{r}");
    let f = gps(&imp.messages)[0];
    // $GPGGA,213121.000,…,2,07,1.2,1102.537,M,-20.300,M : ellipsoidal height = 1102.537 − 20.300.
    assert!(close(f.height_m, 1082.237, 1e-9));
    // $GPGST,213121.000,16.1,22.2,10.2,2.0,0.4,0.6,1.4 (after its GGA): σ lat 0.4, lon 0.6, alt 1.4.
    assert!(close(f.covariance[0][0], 0.16, 1e-12) && close(f.covariance[1][1], 0.36, 1e-12));
    assert!(close(f.covariance[2][2], 1.96, 1e-12) && f.covariance[0][1] == 0.0);
    assert!(r.count(Issue::AssumedAccuracy) >= 1, "the ellipse was refused");
}

#[test]
fn ublox_southern_fix_with_gst_sigmas_only() {
    let imp = import_text(
        "f9p.nmea",
        &real_block("ublox-zed-f9p"),
        &ImportOptions::default(),
    );
    let f = gps(&imp.messages)[0];
    // $GNGGA,003956.00,4552.65403,S,17030.00668,E,1,12,0.64,14.2,M,1.8,M,,
    assert!(close(f.latitude_deg, -(45.0 + 52.65403 / 60.0), 1e-12));
    assert!(close(f.longitude_deg, 170.0 + 30.00668 / 60.0, 1e-12));
    assert!(close(f.height_m, 16.0, 1e-9));
    // $GNGST,003956.00,235111,,,,2.3,3.5,4.0
    assert!(close(f.covariance[0][0], 2.3 * 2.3, 1e-9) && close(f.covariance[1][1], 3.5 * 3.5, 1e-9));
    assert!(close(f.covariance[2][2], 16.0, 1e-9));
    assert_eq!(imp.info.start_unix_s, unix(2019, 4, 12, 0, 39, 56.0));
}

#[test]
fn headings_from_hdt_in_radians_and_an_empty_hdt_is_counted() {
    let imp = import_text("hemi.nmea", &real_block("hemi.log"), &ImportOptions::default());
    let r = &imp.reports[0];
    assert_eq!(r.count(Issue::MissingField), 2, "{r}");
    let yaws: Vec<f64> = imp
        .messages
        .iter()
        .filter_map(|m| {
            if let Message::Heading(h) = m {
                Some(h.yaw_rad)
            } else {
                None
            }
        })
        .collect();
    // $GPHDT,274.07,T → 274.07° = −85.93° wrapped into (−π, π].
    assert!(close(yaws[0], (274.07f64 - 360.0).to_radians(), 1e-12));
    assert_eq!(yaws.len(), 4);
    // The two empty HDTs are on lines 2 and 3 of the block.
    let lines: Vec<u64> = r.issues[&Issue::MissingField]
        .first
        .iter()
        .map(|(l, _)| *l)
        .collect();
    assert_eq!(lines, vec![2, 3]);
}

#[test]
fn zeus_dpt_positive_offset_is_not_added_and_heights_use_the_geoid() {
    let imp = import_text(
        "zeus.nmea",
        &real_block("bundg_zeus_9.log"),
        &ImportOptions::default(),
    );
    let r = &imp.reports[0];
    assert_eq!(r.errors(), 0, "{r}");
    assert_eq!(r.count(Issue::NotApplied), 5);
    let first_alt = imp.messages.iter().find_map(|m| {
        if let Message::Altitude(a) = m {
            Some(a.altitude_m)
        } else {
            None
        }
    });
    assert_eq!(first_alt, Some(6.0));
    // $GPGGA,094846,5250.9431,N,00518.6687,E,1,12,0.60,-5,M,46.8,M : h = −5 + 46.8.
    assert!(close(gps(&imp.messages)[0].height_m, 41.8, 1e-9));
}

#[test]
fn rst39_ten_hertz_fixes_and_headings_on_the_receiver_epoch() {
    let imp = import_text("rst39.nmea", &real_block("rst39.log"), &ImportOptions::default());
    let r = &imp.reports[0];
    assert_eq!(r.errors(), 0, "{r}");
    assert_eq!(r.messages.get("gps"), Some(&20));
    let t0 = unix(2014, 2, 19, 20, 41, 32.10);
    assert!(close(imp.info.start_unix_s, t0, 1e-6));
    // $GPHDT,25.50,T follows $GPGGA,204133.00: it takes that epoch.
    let h = imp
        .messages
        .iter()
        .find_map(|m| {
            if let Message::Heading(h) = m {
                Some(h)
            } else {
                None
            }
        })
        .unwrap();
    assert!(close(h.time, unix(2014, 2, 19, 20, 41, 33.0) - t0, 1e-6));
    assert!(close(h.yaw_rad, 25.5f64.to_radians(), 1e-12));
}

#[test]
fn readme_gga_without_a_date_needs_one_and_then_uses_the_geoid() {
    let gga = "$GPGGA,184353.07,1929.045,S,02410.506,E,1,04,2.6,100.00,M,-33.9,M,,0000*6D\n";
    let imp = import_text("readme.nmea", gga, &ImportOptions::default());
    assert_eq!(imp.reports[0].count(Issue::NoDate), 1);
    assert!(imp.messages.is_empty());

    let opts = ImportOptions {
        date: NaiveDate::from_ymd_opt(2024, 5, 1),
        ..Default::default()
    };
    let imp = import_text("readme.nmea", gga, &opts);
    let f = gps(&imp.messages)[0];
    assert!(close(f.latitude_deg, -(19.0 + 29.045 / 60.0), 1e-12));
    assert!(close(f.longitude_deg, 24.1751, 1e-12));
    assert!(close(f.height_m, 66.1, 1e-9));
    // Autonomous fix, HDOP 2.6: horizontal 2-D σ = 2.6 × UERE; vertical = 1.5 × that.
    let o: &inspecsub_io::import::NmeaOptions = &opts.nmea;
    assert!(close(
        f.covariance[0][0] + f.covariance[1][1],
        (2.6 * o.uere_gps_m).powi(2),
        1e-9
    ));
    assert!(close(
        f.covariance[2][2],
        (o.vertical_over_horizontal * 2.6 * o.uere_gps_m).powi(2),
        1e-9
    ));
    assert!(close(
        imp.info.start_unix_s,
        unix(2024, 5, 1, 18, 43, 53.07),
        1e-6
    ));
}

#[test]
fn whole_real_file_reads_without_a_bad_line() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/nmea/real_sentences.txt");
    let opts = ImportOptions {
        date: NaiveDate::from_ymd_opt(1994, 3, 23),
        ..Default::default()
    };
    let imp = import_files(Format::Nmea, &[path], &opts).unwrap();
    let r = &imp.reports[0];
    // Every sentence has a valid checksum; the only "errors" are the two empty HDT headings.
    assert_eq!(
        r.count(Issue::BadChecksum) + r.count(Issue::Malformed) + r.count(Issue::UnsupportedSentence),
        0,
        "{r}"
    );
    assert_eq!(r.count(Issue::MissingField), 2, "{r}");
    assert!(r.count(Issue::NoFix) >= 4, "{r}");
    // Counted in the file by hand: 45 GGA of which 3 have fix quality 0, 8 HDT with a heading, 16 DPT.
    assert_eq!(r.messages.get("gps"), Some(&42), "{r}");
    assert_eq!(r.messages.get("heading"), Some(&8), "{r}");
    assert_eq!(r.messages.get("altitude"), Some(&16), "{r}");
}

#[test]
fn host_time_prefix_sets_the_clock_and_the_sentence_time_is_not_used() {
    let hdt = with_checksum("HEHDT,90.0,T");
    let text = format!(
        "2024-05-01T10:00:00.500Z {hdt}\n1714557601.5 {hdt}\n{}\n",
        "2024-05-01T10:00:00.000Z $INDPT,2.1,0.0*44"
    );
    let imp = import_text("host.nmea", &text, &ImportOptions::default());
    assert_eq!(imp.reports[0].errors(), 0, "{}", imp.reports[0]);
    assert!(close(imp.info.start_unix_s, unix(2024, 5, 1, 10, 0, 0.0), 1e-6));
    let times: Vec<f64> = imp.messages.iter().map(Message::time).collect();
    // Files keep their order (the DPT line came last although it is earliest).
    assert_eq!(times.len(), 3);
    assert!(close(times[0], 0.5, 1e-6) && close(times[1], 1.5, 1e-6) && close(times[2], 0.0, 1e-6));
    assert!(imp.warnings.iter().any(|w| w.contains("no valid GPS fix")));
}

#[test]
fn bad_input_is_counted_once_per_kind_with_line_numbers_and_never_stops_the_file() {
    let good = with_checksum("HEHDT,10.0,T");
    let mut bad_sum = good.clone();
    bad_sum.replace_range(
        bad_sum.len() - 2..,
        if good.ends_with("00") { "01" } else { "00" },
    );
    let mut bytes = Vec::new();
    let mut push = |s: &[u8]| {
        bytes.extend_from_slice(s);
        bytes.push(b'\n');
    };
    push(b"1714557600 $HEHDT,10.0,T*00"); // 1: bad checksum (with host time)
    push(bad_sum.as_bytes()); // 2: bad checksum
    push(with_checksum("GPGSV,3,1,11,03,03,111,00").as_bytes()); // 3: unknown to this importer
    push(with_checksum("GPGGA,123519,4807.038,N").as_bytes()); // 4: missing fields
    push(b"$GPHDT,\xff\xfe,T*00"); // 5: non-UTF-8
    push(&vec![b'$'; 2 * 1024 * 1024]); // 6: over 1 MiB
    push(with_checksum("HEHDT,nan,T").as_bytes()); // 7: NaN
    push(b"$HEHDT,10.0,T"); // 8: no checksum
    push(b"garbage $HEHDT,10.0,T*00"); // 9: not a host time
    push(format!("1714557602 {good}").as_bytes()); // 10: good
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "bad.nmea", &bytes);
    let imp = import_files(Format::Nmea, &[p], &ImportOptions::default()).unwrap();
    let r = &imp.reports[0];
    let lines = |i: Issue| {
        r.issues
            .get(&i)
            .map(|c| c.first.iter().map(|(l, _)| *l).collect::<Vec<_>>())
    };
    assert_eq!(lines(Issue::BadChecksum), Some(vec![1, 2]));
    assert_eq!(lines(Issue::UnsupportedSentence), Some(vec![3]));
    assert_eq!(lines(Issue::MissingField), Some(vec![4]));
    assert_eq!(lines(Issue::NonUtf8), Some(vec![5]));
    assert_eq!(lines(Issue::LineTooLong), Some(vec![6]));
    assert_eq!(lines(Issue::NonFinite), Some(vec![7]));
    assert_eq!(lines(Issue::MissingChecksum), Some(vec![8]));
    assert_eq!(lines(Issue::BadHostTime), Some(vec![9]));
    assert_eq!(r.errors(), 9);
    assert_eq!(r.lines, 10);
    assert_eq!(imp.messages.len(), 1);
    // One summary that names the file, each kind, and the lines.
    let text = r.to_string();
    for needle in [
        "bad.nmea",
        "bad checksum: 2",
        "line 1",
        "line 2",
        "GSV 1",
        "line over 1 MiB: 1",
        "NaN",
        "line 7",
    ] {
        assert!(text.contains(needle), "`{needle}` not in:\n{text}");
    }
}

#[test]
fn midnight_rollover_moves_to_the_next_day() {
    let text = [
        with_checksum("GPZDA,235959.00,31,12,2023,00,00"),
        with_checksum("GPGGA,235959.50,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
        with_checksum("GPGGA,000000.50,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
    ]
    .join("\n");
    let imp = import_text("midnight.nmea", &text, &ImportOptions::default());
    let f = gps(&imp.messages);
    assert!(close(
        imp.info.start_unix_s,
        unix(2023, 12, 31, 23, 59, 59.5),
        1e-6
    ));
    assert!(close(f[1].time, 1.0, 1e-6));
    // 4807.038 N, 01131.000 E: the NMEA standard's own GGA example position.
    assert!(
        close(f[0].latitude_deg, 48.1173, 1e-12) && close(f[0].longitude_deg, 11.516_666_666_666_667, 1e-12)
    );
    assert!(close(f[0].height_m, 545.4 + 46.9, 1e-9));
}

#[test]
fn a_file_without_a_date_takes_the_date_of_another_file_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let dated = write(
        dir.path(),
        "a.nmea",
        format!("{}\n", with_checksum("GPZDA,120000.00,01,05,2024,00,00")),
    );
    let gga = with_checksum("GPGGA,120001.00,4807.038,N,01131.000,E,2,08,0.9,545.4,M,46.9,M,,");
    let undated = write(dir.path(), "b.nmea", format!("{gga}\n"));
    let imp = import_files(Format::Nmea, &[undated, dated], &ImportOptions::default()).unwrap();
    assert_eq!(imp.reports[0].count(Issue::DateAssumed), 1, "{}", imp.reports[0]);
    assert!(close(imp.info.start_unix_s, unix(2024, 5, 1, 12, 0, 1.0), 1e-6));
    assert!(matches!(
        import_files(Format::Nmea, &[], &ImportOptions::default()),
        Err(inspecsub_io::import::ImportError::NoFiles)
    ));
}
