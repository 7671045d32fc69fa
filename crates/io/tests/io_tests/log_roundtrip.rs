//! Write → read of the dive log: every type bit for bit, time order across channels, rejection of
//! bad values at the edge.

use crate::common;

use common::*;
use inspecsub_io::DiveError;
use inspecsub_io::log::{DiveReader, DiveWriter, WriteConfig, read_dive_messages};
use types::{Depth, DvlVelocity, Message};

#[test]
fn every_message_type_round_trips_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let info = info();
    let mut w = DiveWriter::create(dir.path(), &info).unwrap();
    let mut written = Vec::new();
    for k in 0..40 {
        for m in every_type(10.0 + k as f64 * 0.25, k) {
            w.write(&m).unwrap();
            written.push(m);
        }
    }
    let summary = w.finish().unwrap();
    assert_eq!(summary.message_count, written.len() as u64);
    assert_eq!(summary.channel_counts.len(), Message::CHANNELS.len());

    let (info_back, read, recovery) = read_dive_messages(dir.path()).unwrap();
    assert!(recovery.is_none(), "{recovery:?}");
    assert_eq!(info_back, info);
    assert_eq!(info_back.start_unix_s.to_bits(), info.start_unix_s.to_bits());
    assert_eq!(read.len(), written.len());
    // Same times within a batch: ties keep the order they were written in.
    for (a, b) in written.iter().zip(&read) {
        assert!(same_bits(a, b), "{a:?}\n{b:?}");
        assert_eq!(a, b);
    }
    // And the awkward values really are in there, bit for bit.
    let Message::Dvl(DvlVelocity { covariance, .. }) = &read[0] else {
        panic!()
    };
    assert_eq!(covariance[0][1].to_bits(), (-0.0f64).to_bits());
    assert_eq!(covariance[0][2].to_bits(), 5e-324f64.to_bits());
    let Message::Depth(Depth { depth_m, .. }) = &read[1] else {
        panic!()
    };
    assert_eq!(depth_m.to_bits(), AWKWARD[3].to_bits());
}

#[test]
fn messages_come_out_in_time_order_across_channels_and_chunks() {
    let dir = tempfile::tempdir().unwrap();
    // Tiny chunks, so that the merge crosses many overlapping chunks.
    let config = WriteConfig {
        chunk_size_bytes: 2048,
    };
    let mut w = DiveWriter::create_with(dir.path(), &info(), &config).unwrap();
    let mut written = Vec::new();
    for i in 0..2000u32 {
        let t = i as f64 * 0.05;
        written.push(depth(t + 0.001, i as f64));
        if i % 2 == 0 {
            written.push(heading(t + 0.002, i as f64));
        }
        // USBL fixes reach the log 1.3 s after the time they refer to.
        if i % 20 == 0 && t > 1.3 {
            written.push(Message::VehicleFix(types::VehicleFix {
                time: t - 1.3 + 0.0003,
                x: i as f64,
                y: 0.0,
                z: 20.0,
                covariance: types::cov3_diag([0.5, 0.5, 0.2]),
            }));
        }
    }
    for m in &written {
        w.write(m).unwrap();
    }
    w.finish().unwrap();
    let reader = DiveReader::open(dir.path()).unwrap();
    assert!(reader.recovery().is_none());
    assert_eq!(reader.message_count(), written.len() as u64);

    let read: Vec<Message> = reader.messages().unwrap().map(Result::unwrap).collect();
    let mut expected = written.clone();
    expected.sort_by(|a, b| a.time().total_cmp(&b.time()));
    assert_eq!(read, expected);

    let in_file_order: Vec<Message> = reader
        .messages_in_file_order()
        .unwrap()
        .map(Result::unwrap)
        .collect();
    assert_eq!(in_file_order, written);

    let fixes: Vec<Message> = reader
        .messages_on(&["vehicle_fix", "heading"])
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let expected_fixes: Vec<Message> = expected
        .iter()
        .filter(|m| matches!(m.channel(), "vehicle_fix" | "heading"))
        .cloned()
        .collect();
    assert_eq!(fixes, expected_fixes);

    // Our channels (the Foxglove copies beside them are channels the reader does not decode).
    let channels: Vec<_> = reader.channels().into_iter().filter(|c| c.known).collect();
    let names: Vec<&str> = channels.iter().map(|c| c.topic.as_str()).collect();
    assert_eq!(names, ["depth", "heading", "vehicle_fix"]);
    assert_eq!(channels[0].message_count, 2000);
    assert_eq!(channels[0].schema_name, "inspecsub.Depth");
}

#[test]
fn nan_and_infinity_are_rejected_with_the_field_named() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = DiveWriter::create(dir.path(), &info()).unwrap();
    w.write(&depth(0.0, 1.0)).unwrap();
    let err = w.write(&depth(0.1, f64::NAN)).unwrap_err();
    let DiveError::NonFinite { source, index, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!((source.channel, source.field, *index), ("depth", "depth_m", 1));
    assert!(err.to_string().contains("depth_m"), "{err}");
    let inf = Message::Dvl(DvlVelocity {
        time: 0.2,
        u: 0.0,
        v: 0.0,
        w: 0.0,
        covariance: [[1.0, 0.0, 0.0], [0.0, 1.0, f64::NEG_INFINITY], [0.0, 0.0, 1.0]],
        bottom_lock: true,
        beam_range_m: [None; 3],
    });
    let err = w.write(&inf).unwrap_err();
    assert!(
        err.to_string().contains("`dvl`") && err.to_string().contains("covariance"),
        "{err}"
    );
    let err = w.write(&depth(f64::INFINITY, 1.0)).unwrap_err();
    assert!(err.to_string().contains("`time`"), "{err}");
    // The writer carries on; the log holds only the good messages.
    w.write(&depth(0.3, 2.0)).unwrap();
    w.finish().unwrap();
    let (_, read, _) = read_dive_messages(dir.path()).unwrap();
    assert_eq!(read, [depth(0.0, 1.0), depth(0.3, 2.0)]);
}

#[test]
fn bad_dive_info_and_times_before_the_epoch_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let mut bad = info();
    bad.origin.latitude_deg = f64::NAN;
    let err = DiveWriter::create(dir.path(), &bad).err().unwrap();
    assert!(err.to_string().contains("origin.latitude_deg"), "{err}");
    bad.origin.latitude_deg = 91.0;
    assert!(DiveWriter::create(dir.path(), &bad).is_err());

    let mut at_epoch = info();
    at_epoch.start_unix_s = 0.0;
    let mut w = DiveWriter::create(dir.path(), &at_epoch).unwrap();
    let err = w.write(&depth(-1.0, 1.0)).unwrap_err();
    assert!(
        matches!(err, DiveError::TimeOutOfRange { channel: "depth", .. }),
        "{err}"
    );
}

#[test]
fn the_same_messages_give_the_same_bytes() {
    let write = |dir: &std::path::Path| {
        let mut w = DiveWriter::create(dir, &info()).unwrap();
        for k in 0..30 {
            for m in every_type(k as f64, k) {
                w.write(&m).unwrap();
            }
        }
        w.finish().unwrap();
        std::fs::read(dir.join("log.mcap")).unwrap()
    };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    assert_eq!(write(a.path()), write(b.path()));
}

#[test]
fn a_writer_dropped_without_finish_still_leaves_a_complete_log() {
    let dir = tempfile::tempdir().unwrap();
    {
        let mut w = DiveWriter::create(dir.path(), &info()).unwrap();
        for i in 0..100 {
            w.write(&depth(i as f64, 1.0)).unwrap();
        }
    }
    let reader = DiveReader::open(dir.path()).unwrap();
    assert!(reader.recovery().is_none());
    assert_eq!(reader.message_count(), 100);
}

#[test]
fn a_folder_without_a_log_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let err = DiveReader::open(dir.path()).err().unwrap();
    assert!(matches!(err, DiveError::NoLog { .. }), "{err}");
    assert!(err.to_string().contains("log.mcap"), "{err}");
}

#[test]
fn the_log_file_itself_can_be_opened() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = DiveWriter::create(dir.path(), &info()).unwrap();
    w.write(&depth(1.0, 2.0)).unwrap();
    let log = w.finish().unwrap().log;
    let reader = DiveReader::open(&log).unwrap();
    assert_eq!(reader.message_count(), 1);
    assert!(dir.path().join("images").is_dir());
    let toml: types::DiveInfo =
        toml::from_str(&std::fs::read_to_string(dir.path().join("dive.toml")).unwrap()).unwrap();
    assert_eq!(toml, info());
}
