//! CSV export (columns by field name, values that read back bit for bit) and the channel statistics
//! `log info` prints (rates, gaps, clocks going backwards).

use crate::common;

use common::*;
use inspecsub_io::log::{DiveReader, DiveWriter, LogStats, export_csv};
use types::Message;

#[test]
fn export_writes_one_csv_per_channel_with_named_columns() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = DiveWriter::create(dir.path(), &info()).unwrap();
    let mut written = Vec::new();
    for k in 0..25 {
        for m in every_type(100.0 + k as f64 * 0.2, k) {
            w.write(&m).unwrap();
            written.push(m);
        }
    }
    w.finish().unwrap();
    let out = dir.path().join("csv");
    let reader = DiveReader::open(dir.path()).unwrap();
    let summary = export_csv(&reader, &out).unwrap();
    assert_eq!(summary.files.len(), Message::CHANNELS.len());

    let read = |channel: &str| {
        let mut r = csv::Reader::from_path(out.join(format!("{channel}.csv"))).unwrap();
        let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
        let rows: Vec<Vec<String>> = r
            .records()
            .map(|r| r.unwrap().iter().map(String::from).collect())
            .collect();
        (header, rows)
    };
    let (header, rows) = read("truth_pose");
    assert_eq!(
        header,
        ["time", "x", "y", "z", "roll", "pitch", "yaw", "u", "v", "w", "r"]
    );
    assert_eq!(rows.len(), 25);
    let (header, rows) = read("image");
    assert_eq!(header, ["time", "file", "exposure_s", "camera"]);
    assert_eq!(rows[3][1], "images/000003.png");
    let (header, _) = read("housing");
    assert_eq!(
        header,
        ["time", "housing", "leak", "temperature_c", "pressure_pa"]
    );
    let (header, rows) = read("dvl");
    let mut expected = vec!["time", "u", "v", "w"];
    let cov: Vec<String> = (0..3)
        .flat_map(|i| (0..3).map(move |j| format!("covariance_{i}_{j}")))
        .collect();
    expected.extend(cov.iter().map(String::as_str));
    expected.extend([
        "bottom_lock",
        "beam_range_m_0",
        "beam_range_m_1",
        "beam_range_m_2",
    ]);
    assert_eq!(header, expected);

    // Values read back with the same bits as written.
    for (row, m) in rows.iter().zip(written.iter().filter(|m| m.channel() == "dvl")) {
        let Message::Dvl(d) = m else { unreachable!() };
        let f = |i: usize| row[i].parse::<f64>().unwrap().to_bits();
        assert_eq!(f(0), d.time.to_bits());
        assert_eq!(f(1), d.u.to_bits());
        assert_eq!(f(2), d.v.to_bits());
        for i in 0..3 {
            for j in 0..3 {
                assert_eq!(
                    f(4 + 3 * i + j),
                    d.covariance[i][j].to_bits(),
                    "{}",
                    row[4 + 3 * i + j]
                );
            }
        }
        assert_eq!(row[13], d.bottom_lock.to_string());
        for b in 0..3 {
            match d.beam_range_m[b] {
                Some(r) => assert_eq!(f(14 + b), r.to_bits()),
                None => assert_eq!(row[14 + b], "", "a beam without bottom is an empty cell"),
            }
        }
    }
    let (header, rows) = read("thrusters");
    assert_eq!(header[6], "setpoints_5");
    assert_eq!(rows.len(), 25);
}

#[test]
fn log_info_finds_rates_gaps_and_clocks_going_backwards() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = DiveWriter::create(dir.path(), &info()).unwrap();
    // depth at 10 Hz with a 1.2 s silence after 5.0 s and a clock that steps back 0.25 s at 8.0 s;
    // heading at 20 Hz, clean.
    let mut depth_times: Vec<f64> = (0..=50).map(|i| i as f64 * 0.1).collect();
    depth_times.extend((0..20).map(|i| 6.2 + i as f64 * 0.1));
    depth_times.extend((0..10).map(|i| 7.85 + i as f64 * 0.1));
    for (i, t) in depth_times.iter().enumerate() {
        w.write(&depth(*t, i as f64)).unwrap();
        for j in 0..2 {
            let th = i as f64 * 0.1 + j as f64 * 0.05;
            w.write(&heading(th, 0.0)).unwrap();
        }
    }
    w.finish().unwrap();
    let reader = DiveReader::open(dir.path()).unwrap();
    let stats = LogStats::from_reader(&reader).unwrap();
    assert_eq!(stats.message_count(), depth_times.len() as u64 * 3);

    let d = stats.channel("depth").unwrap();
    assert_eq!(d.count, depth_times.len() as u64);
    assert!((d.median_period_s.unwrap() - 0.1).abs() < 1e-9);
    assert_eq!(d.gaps.len(), 1, "{:?}", d.gaps);
    assert!((d.gaps[0].from_s - 5.0).abs() < 1e-9 && (d.gaps[0].to_s - 6.2).abs() < 1e-9);
    assert_eq!(d.backwards.len(), 1);
    assert_eq!(d.backwards[0].index, 71);
    assert!((d.backwards[0].from_s - 8.1).abs() < 1e-9 && (d.backwards[0].to_s - 7.85).abs() < 1e-9);
    assert!((d.first_s, d.last_s) == (0.0, depth_times[80]));
    // The data is kept: every depth is there.
    assert_eq!(reader.messages_on(&["depth"]).unwrap().count(), depth_times.len());

    let h = stats.channel("heading").unwrap();
    assert!(h.gaps.is_empty() && h.backwards.is_empty());
    assert!(
        (h.mean_rate_hz.unwrap() - 20.0).abs() < 0.01,
        "{:?}",
        h.mean_rate_hz
    );
    assert!((h.span_s() - 8.05).abs() < 1e-9);
}
