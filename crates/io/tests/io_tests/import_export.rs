//! Import → dive log → CSV export: the exported values are the ones the manual and the sentences say,
//! and an exported CSV imports back to the same messages.

use crate::import_common;

use import_common::{close, real_block, unix, write};
use inspecsub_io::import::{CsvTime, Format, ImportOptions, import_files};
use inspecsub_io::{DiveReader, DiveWriter, export_csv};
use std::collections::HashMap;
use std::path::Path;

fn write_dive(dir: &Path, imp: &inspecsub_io::import::Import) {
    let mut w = DiveWriter::create(dir, &imp.info).unwrap();
    for m in &imp.messages {
        w.write(m).unwrap();
    }
    w.finish().unwrap();
}

fn read_csv(path: &Path) -> Vec<HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_string).collect();
    r.records()
        .map(|rec| {
            header
                .iter()
                .cloned()
                .zip(rec.unwrap().iter().map(str::to_string))
                .collect()
        })
        .collect()
}

fn num(row: &HashMap<String, String>, k: &str) -> f64 {
    row[k].parse().unwrap()
}

#[test]
fn pd6_manual_example_and_real_nmea_survive_the_log_and_the_export() {
    let tmp = tempfile::tempdir().unwrap();
    let pd6 = write(
        tmp.path(),
        "dvl.pd6",
        ":SA, -2.31, +1.92, 75.20\n:TS,04081111563644,35.0,+21.0, 0.0,1524.0, 0\n:BI, +24, -6, -20, -4,A\n\
         :BS, -13, +21, -20,A\n:BE, +17, +18, -20,A\n:BD, -0.02, -0.03, +0.02, 7.13, 0.21\n",
    );
    let imp = import_files(Format::Pd6, &[pd6], &ImportOptions::default()).unwrap();
    let dive = tmp.path().join("dive");
    write_dive(&dive, &imp);
    let out = tmp.path().join("csv");
    export_csv(&DiveReader::open(&dive).unwrap(), &out).unwrap();
    let dvl = read_csv(&out.join("dvl.csv"));
    // :BS, -13, +21, -20,A (mm/s) → u = +0.021, v = −0.013, w = +0.020 m/s.
    assert_eq!(dvl.len(), 1);
    assert_eq!(
        (num(&dvl[0], "u"), num(&dvl[0], "v"), num(&dvl[0], "w")),
        (0.021, -0.013, 0.020)
    );
    assert_eq!(dvl[0]["bottom_lock"], "true");
    assert_eq!(num(&read_csv(&out.join("altitude.csv"))[0], "altitude_m"), 7.13);
    let reader = DiveReader::open(&dive).unwrap();
    assert!(close(
        reader.info().start_unix_s,
        unix(2004, 8, 11, 11, 56, 36.44),
        1e-6
    ));

    let nmea = write(tmp.path(), "gps.nmea", real_block("humminbird-M37.log"));
    let imp = import_files(Format::Nmea, &[nmea], &ImportOptions::default()).unwrap();
    let dive = tmp.path().join("dive2");
    write_dive(&dive, &imp);
    let out2 = tmp.path().join("csv2");
    export_csv(&DiveReader::open(&dive).unwrap(), &out2).unwrap();
    let gps = read_csv(&out2.join("gps.csv"));
    // $INGGA,194104,4426.1138,N,07140.5536,W,… ; 194108 ; 194112.
    let want = [
        (4426.1138, 7140.5536, 3.0),
        (4426.1149, 7140.5455, 7.0),
        (4426.1165, 7140.5380, 11.0),
    ];
    assert_eq!(gps.len(), 3);
    for (row, (lat, lon, t)) in gps.iter().zip(want) {
        let dm = |v: f64| (v / 100.0).floor() + (v % 100.0) / 60.0;
        assert!(close(num(row, "latitude_deg"), dm(lat), 1e-9), "{row:?}");
        assert!(close(num(row, "longitude_deg"), -dm(lon), 1e-9), "{row:?}");
        assert!(close(num(row, "time"), t, 1e-6), "{row:?}");
        assert_eq!(num(row, "height_m"), if t == 3.0 { 267.9 } else { 268.0 });
    }

    // The exported CSV is importable as it is, and gives back the same messages.
    let again = import_files(
        Format::Csv,
        &[out2.join("gps.csv")],
        &ImportOptions {
            csv_time: CsvTime::Dive,
            ..Default::default()
        },
    )
    .unwrap();
    let original: Vec<_> = imp
        .messages
        .iter()
        .filter(|m| m.channel() == "gps")
        .cloned()
        .collect();
    assert_eq!(again.messages, original);
}
