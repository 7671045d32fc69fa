//! Generic CSV import: the header names the channel's fields; errors name file, line and column.

use crate::import_common;

use import_common::{close, unix, write};
use inspecsub_io::import::{CsvTime, Format, ImportError, ImportOptions, Issue, csv_columns, import_files};
use std::path::PathBuf;
use types::Message;

fn run(name: &str, text: &str, opts: &ImportOptions) -> Result<inspecsub_io::import::Import, ImportError> {
    let dir = tempfile::tempdir().unwrap();
    let p: PathBuf = write(dir.path(), name, text);
    let r = import_files(Format::Csv, &[p], opts);
    drop(dir);
    r
}

#[test]
fn depth_csv_with_iso_times_and_the_channel_from_the_file_name() {
    let text = "time,depth_m,variance_m2\n2024-05-01T10:00:00Z,1.5,0.01\n2024-05-01T10:00:00.5Z,1.75,0.01\n";
    let imp = run("depth.csv", text, &ImportOptions::default()).unwrap();
    assert!(close(imp.info.start_unix_s, unix(2024, 5, 1, 10, 0, 0.0), 1e-6));
    let Message::Depth(d) = &imp.messages[1] else {
        panic!()
    };
    assert_eq!((d.time, d.depth_m, d.variance_m2), (0.5, 1.75, 0.01));
}

#[test]
fn dvl_csv_with_flattened_covariance_in_any_column_order() {
    let cols = csv_columns("dvl").unwrap();
    assert_eq!(cols[..4], ["time", "u", "v", "w"]);
    assert!(cols.contains(&"covariance_1_2".to_string()) && cols.contains(&"bottom_lock".to_string()));
    let mut header = cols.clone();
    header[1..].reverse();
    let row: Vec<String> = header
        .iter()
        .map(|c| match c.as_str() {
            "time" => "12.5".into(),
            "u" => "0.3".into(),
            "bottom_lock" => "true".into(),
            "covariance_1_2" => "0.002".into(),
            _ => "0".into(),
        })
        .collect();
    let text = format!("{}\n{}\n", header.join(","), row.join(","));
    let opts = ImportOptions {
        channel: Some("dvl".into()),
        csv_time: CsvTime::Dive,
        ..Default::default()
    };
    let imp = run("x.csv", &text, &opts).unwrap();
    let Message::Dvl(d) = &imp.messages[0] else {
        panic!()
    };
    assert_eq!(
        (d.time, d.u, d.covariance[1][2], d.bottom_lock),
        (12.5, 0.3, 0.002, true)
    );
}

#[test]
fn unknown_and_missing_columns_reject_the_file_naming_line_and_column() {
    let e = run(
        "depth.csv",
        "time,depth_m,variance_m2,colour\n1,2,3,4\n",
        &ImportOptions::default(),
    )
    .unwrap_err();
    let ImportError::CsvHeader {
        line,
        column,
        ref message,
        ..
    } = e
    else {
        panic!("{e}")
    };
    assert_eq!((line, column), (1, 4));
    assert!(
        message.contains("colour") && e.to_string().contains("depth.csv"),
        "{e}"
    );
    let e = run("depth.csv", "time,depth_m\n1,2\n", &ImportOptions::default()).unwrap_err();
    assert!(e.to_string().contains("missing column `variance_m2`"), "{e}");
    let e = run(
        "depth.csv",
        "depth_m,time,variance_m2\n",
        &ImportOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            ImportError::CsvHeader {
                line: 1,
                column: 1,
                ..
            }
        ),
        "{e}"
    );
    let e = run("nosuch.csv", "time\n", &ImportOptions::default()).unwrap_err();
    assert!(matches!(e, ImportError::UnknownChannel { .. }), "{e}");
}

#[test]
fn bad_rows_are_counted_with_their_lines() {
    let text = "time,depth_m,variance_m2\n0,1,0.1\n1,NaN,0.1\n2,x,0.1\n3,1\n4,inf,0.1\n5,2,0.1\n";
    let imp = run("depth.csv", text, &ImportOptions::default()).unwrap();
    let r = &imp.reports[0];
    assert_eq!(imp.messages.len(), 2);
    let first = |i: Issue| r.issues[&i].first.iter().map(|(l, _)| *l).collect::<Vec<_>>();
    assert_eq!(first(Issue::NonFinite), vec![3, 6]);
    assert_eq!(first(Issue::Malformed), vec![4]);
    assert_eq!(first(Issue::MissingField), vec![5]);
    assert!(r.to_string().contains("column 2 `depth_m`"), "{r}");
    assert!(imp.warnings.iter().any(|w| w.contains("no absolute time")));
}

#[test]
fn dvl_beam_ranges_read_with_an_empty_cell_as_no_bottom_and_an_older_file_without_them() {
    let opts = ImportOptions {
        channel: Some("dvl".into()),
        csv_time: CsvTime::Dive,
        ..Default::default()
    };
    let cols = csv_columns("dvl").unwrap();
    assert_eq!(
        cols[cols.len() - 3..],
        ["beam_range_m_0", "beam_range_m_1", "beam_range_m_2"]
    );
    let cell = |c: &str| match c {
        "time" => "1.5",
        "bottom_lock" => "true",
        "beam_range_m_0" => "0.66",
        "beam_range_m_1" => "",
        "beam_range_m_2" => "0.71",
        _ => "0",
    };
    let row: Vec<&str> = cols.iter().map(|c| cell(c)).collect();
    let imp = run(
        "x.csv",
        &format!("{}\n{}\n", cols.join(","), row.join(",")),
        &opts,
    )
    .unwrap();
    let Message::Dvl(d) = &imp.messages[0] else {
        panic!()
    };
    assert_eq!(d.beam_range_m, [Some(0.66), None, Some(0.71)]);
    // A file written before the beam ranges existed.
    let old = &cols[..cols.len() - 3];
    let row: Vec<&str> = old.iter().map(|c| cell(c)).collect();
    let imp = run("x.csv", &format!("{}\n{}\n", old.join(","), row.join(",")), &opts).unwrap();
    let Message::Dvl(d) = &imp.messages[0] else {
        panic!()
    };
    assert_eq!((d.bottom_lock, d.beam_range_m), (true, [None; 3]));
    // A required column is still required.
    let short: Vec<&String> = cols.iter().filter(|c| *c != "bottom_lock").collect();
    let text = format!(
        "{}\n",
        short.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(",")
    );
    assert!(matches!(
        run("x.csv", &text, &opts),
        Err(ImportError::CsvHeader { .. })
    ));
}
