//! A damaged log — cut anywhere, bytes flipped — gives back everything intact and says what was lost.
//!
//! The expected counts come from the intact file's own index, read with the `mcap` crate: where each
//! message record ends in the file, and which chunk holds which bytes.

use crate::common;

use common::*;
use inspecsub_io::log::{DamageKind, DiveReader, DiveWriter, FoxgloveConfig, WriteConfig};
use std::path::Path;
use types::Message;

struct Intact {
    bytes: Vec<u8>,
    written: Vec<Message>,
    /// File offset where each message record ends, in write order.
    message_ends: Vec<u64>,
    /// (start, end) of each chunk record, and how many messages it holds.
    chunks: Vec<(u64, u64, usize)>,
}

fn intact_log(dir: &Path) -> Intact {
    let config = WriteConfig {
        chunk_size_bytes: 4096,
    };
    // Our channels only: the expected counts below are those of the messages written.
    let no_copies = FoxgloveConfig {
        enabled: false,
        ..FoxgloveConfig::default()
    };
    let mut w = DiveWriter::create_with_foxglove(dir, &info(), &config, &no_copies).unwrap();
    let mut written = Vec::new();
    for k in 0..60 {
        for m in every_type(k as f64 * 0.1, k) {
            w.write(&m).unwrap();
            written.push(m);
        }
        written.push(depth(k as f64 * 0.1 + 0.05, k as f64));
        w.write(written.last().unwrap()).unwrap();
    }
    w.finish().unwrap();
    let bytes = std::fs::read(dir.join("log.mcap")).unwrap();
    let summary = mcap::read::Summary::read(&bytes).unwrap().unwrap();
    let mut ends = Vec::new();
    let mut chunks = Vec::new();
    for ci in &summary.chunk_indexes {
        let data = ci.compressed_data_offset().unwrap();
        // Chunks of definitions only have no message index.
        let indexes = if ci.message_index_offsets.is_empty() {
            Default::default()
        } else {
            summary.read_message_indexes(&bytes, ci).unwrap()
        };
        let mut n = 0;
        for entries in indexes.values() {
            for e in entries {
                let at = (data + e.offset) as usize;
                assert_eq!(bytes[at], 0x05, "message index points at a message record");
                let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap());
                ends.push(at as u64 + 9 + len);
                n += 1;
            }
        }
        // chunk_length counts the whole record, opcode and length prefix included.
        let end = ci.chunk_start_offset + ci.chunk_length;
        assert!(
            matches!(bytes[end as usize], 0x06 | 0x07 | 0x0f),
            "a record follows the chunk"
        );
        chunks.push((ci.chunk_start_offset, end, n));
    }
    ends.sort_unstable();
    assert_eq!(ends.len(), written.len());
    assert!(chunks.len() > 10, "{} chunks", chunks.len());
    Intact {
        bytes,
        written,
        message_ends: ends,
        chunks,
    }
}

/// Writes `bytes` as the log of the dive folder `dir` (which holds the intact `dive.toml`) and
/// reads it all back in file order, and in time order every `n`-th time.
fn read_damaged(dir: &Path, bytes: &[u8]) -> (Vec<Message>, Option<inspecsub_io::RecoveryReport>) {
    std::fs::write(dir.join("log.mcap"), bytes).unwrap();
    let reader = DiveReader::open(dir).unwrap_or_else(|e| panic!("open failed: {e}"));
    assert_eq!(reader.info(), &info());
    let messages: Vec<Message> = reader
        .messages_in_file_order()
        .unwrap()
        .map(|m| m.unwrap_or_else(|e| panic!("read failed: {e}")))
        .collect();
    assert_eq!(reader.message_count(), messages.len() as u64);
    if bytes.len().is_multiple_of(5) {
        assert_eq!(reader.messages().unwrap().count(), messages.len());
    }
    (messages, reader.recovery().cloned())
}

/// A dive folder for the damaged copies: the intact `dive.toml`, the log replaced each time.
fn scratch(src: &Path) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(src.join("dive.toml"), dir.path().join("dive.toml")).unwrap();
    dir
}

/// Whether `part` is `whole` with some messages left out, order kept.
fn is_subsequence(part: &[Message], whole: &[Message]) -> bool {
    let mut it = whole.iter();
    part.iter().all(|p| it.any(|w| w == p))
}

#[test]
fn a_log_cut_anywhere_keeps_every_message_before_the_cut() {
    let src = tempfile::tempdir().unwrap();
    let log = intact_log(src.path());
    let work = scratch(src.path());
    let len = log.bytes.len() as u64;
    let mut cuts: Vec<u64> = (0..120).collect();
    cuts.extend((300..len).step_by(331));
    // Right at, just before and just after record ends.
    for &e in log.message_ends.iter().step_by(29) {
        cuts.extend([e - 1, e, e + 1]);
    }
    cuts.extend([len - 1, len - 8, len - 30]);
    cuts.retain(|&c| c < len);
    for cut in cuts {
        let (messages, report) = read_damaged(work.path(), &log.bytes[..cut as usize]);
        let expected = log.message_ends.iter().filter(|&&e| e <= cut).count();
        assert_eq!(messages.len(), expected, "cut at byte {cut}");
        assert_eq!(messages, log.written[..expected], "cut at byte {cut}");
        let report = report.unwrap_or_else(|| panic!("cut at {cut}: no report"));
        assert_eq!(report.messages_recovered, expected as u64);
        assert!(
            report.damage.iter().any(|d| d.kind == DamageKind::Summary),
            "cut at {cut}"
        );
        // A cut inside the summary section loses no message, only the index.
        assert!(
            report.damage.iter().any(|d| d.kind == DamageKind::Truncated) || expected == log.written.len(),
            "cut at {cut}: {report}"
        );
    }
}

#[test]
fn a_flipped_byte_costs_at_most_the_chunk_it_lands_in() {
    let src = tempfile::tempdir().unwrap();
    let log = intact_log(src.path());
    let work = scratch(src.path());
    let len = log.bytes.len();
    let mut flips: Vec<usize> = (0..120).collect();
    flips.extend((200..len).step_by(401));
    flips.extend(len - 60..len);
    for (n, &at) in flips.iter().enumerate() {
        let mut bytes = log.bytes.clone();
        bytes[at] ^= 1 << (n % 8);
        let (messages, report) = read_damaged(work.path(), &bytes);
        assert!(
            is_subsequence(&messages, &log.written),
            "flip at byte {at}: messages changed"
        );
        let lost = log.written.len() - messages.len();
        let in_chunk = log
            .chunks
            .iter()
            .find(|(s, e, _)| (*s as usize) <= at && at < *e as usize)
            .map_or(0, |c| c.2);
        assert!(
            lost <= in_chunk,
            "flip at byte {at}: lost {lost}, its chunk held {in_chunk}"
        );
        if lost > 0 {
            let report = report.unwrap_or_else(|| panic!("flip at {at}: {lost} lost, no report"));
            assert!(
                report
                    .damage
                    .iter()
                    .any(|d| d.offset as usize <= at && d.end.is_some_and(|e| at < e as usize)),
                "flip at {at}: the report does not locate it: {report}"
            );
            assert_eq!(
                report.messages_lost(),
                Some(lost as u64),
                "flip at {at}: {report}"
            );
            // The report says when: every lost message lies in the time span the damage names (to the
            // log's nanosecond clock).
            let lost_times = lost_messages(&messages, &log.written).map(Message::time);
            let (first, last) = lost_times.fold((f64::MAX, f64::MIN), |(a, b), t| (a.min(t), b.max(t)));
            assert!(
                report.damage.iter().any(|d| {
                    d.between_s.0.is_none_or(|a| a <= first + 1e-9)
                        && d.between_s.1.is_none_or(|b| last <= b + 1e-9)
                        && d.between_s != (None, None)
                }),
                "flip at {at}: lost {first}..{last} s, not within any span of {report}"
            );
        }
    }
}

/// The messages of `written` that `read` (a subsequence of it) lacks.
fn lost_messages<'a>(read: &'a [Message], written: &'a [Message]) -> impl Iterator<Item = &'a Message> {
    let mut kept = read.iter().peekable();
    written.iter().filter(move |m| {
        if kept.peek() == Some(m) {
            kept.next();
            false
        } else {
            true
        }
    })
}

#[test]
fn a_flipped_byte_in_a_log_without_summary_is_found_by_scanning() {
    let src = tempfile::tempdir().unwrap();
    let log = intact_log(src.path());
    let work = scratch(src.path());
    // Cut off the summary: the scanner has no chunk index to jump with.
    let data_end = log.chunks.last().unwrap().1 as usize;
    let whole = log
        .message_ends
        .iter()
        .filter(|&&e| e as usize <= data_end)
        .count();
    assert_eq!(whole, log.written.len());
    for (n, &(start, end, held)) in log.chunks.iter().enumerate().skip(1).step_by(3) {
        for at in [
            start as usize,
            start as usize + 1,
            start as usize + 20,
            (start + end) as usize / 2,
        ] {
            let mut bytes = log.bytes[..data_end + 3].to_vec();
            bytes[at] ^= 0x10 << (n % 4);
            let (messages, report) = read_damaged(work.path(), &bytes);
            assert!(is_subsequence(&messages, &log.written), "flip at byte {at}");
            let lost = log.written.len() - messages.len();
            assert!(lost <= held, "flip at byte {at}: lost {lost}, chunk held {held}");
            let report = report.unwrap();
            if lost > 0 {
                assert!(
                    report
                        .damage
                        .iter()
                        .any(|d| d.offset as usize <= at && d.end.is_some_and(|e| at < e as usize)),
                    "flip at {at}: {report}"
                );
            }
        }
    }
}

#[test]
fn a_crash_while_a_chunk_was_written_keeps_its_complete_messages() {
    // What a crash leaves: the chunk's placeholder header (lengths all ones) and part of its records.
    let src = tempfile::tempdir().unwrap();
    let log = intact_log(src.path());
    let work = scratch(src.path());
    let &(start, end, _) = log.chunks.iter().rev().find(|c| c.2 > 10).unwrap();
    let start = start as usize;
    let mut bytes = log.bytes.clone();
    bytes[start + 1..start + 9].copy_from_slice(&u64::MAX.to_le_bytes());
    bytes[start + 25..start + 33].copy_from_slice(&u64::MAX.to_le_bytes()); // uncompressed_size
    bytes[start + 33..start + 37].copy_from_slice(&u32::MAX.to_le_bytes()); // crc
    bytes[start + 41..start + 49].copy_from_slice(&u64::MAX.to_le_bytes()); // records length
    let cut = (start + end as usize) / 2;
    let (messages, report) = read_damaged(work.path(), &bytes[..cut]);
    let expected = log.message_ends.iter().filter(|&&e| e as usize <= cut).count();
    assert_eq!(messages, log.written[..expected]);
    let report = report.unwrap();
    let salvaged: u64 = report.damage.iter().map(|d| d.messages_salvaged).sum();
    let before_chunk = log.message_ends.iter().filter(|&&e| (e as usize) < start).count();
    assert_eq!(salvaged as usize, expected - before_chunk, "{report}");
    assert!(salvaged > 0);
}
