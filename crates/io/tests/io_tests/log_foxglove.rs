//! Foxglove's own reader (the Python `mcap` package, 1.6.0 in CI) opens our logs: topics, schema
//! names and encodings, message counts, and JSON that decodes to the fields we wrote.

use crate::common;

use common::*;
use inspecsub_io::log::{DiveWriter, WriteConfig};
use std::process::Command;
use types::Message;

const SCRIPT: &str = r#"
import json, sys
from mcap.reader import make_reader
counts, schemas, encodings, first = {}, {}, {}, {}
last_time = -1
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    header = reader.get_header()
    info = [m for m in reader.iter_metadata() if m.name == "inspecsub.dive"]
    for schema, channel, message in reader.iter_messages(log_time_order=True):
        assert message.log_time >= last_time, "not in log-time order"
        last_time = message.log_time
        body = json.loads(message.data)
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        schemas[channel.topic] = [schema.name, schema.encoding, sorted(json.loads(schema.data)["properties"])]
        encodings[channel.topic] = channel.message_encoding
        first.setdefault(channel.topic, body)
    stats = reader.get_summary().statistics
print(json.dumps({
    "profile": header.profile,
    "counts": counts,
    "schemas": schemas,
    "encodings": encodings,
    "first": first,
    "stats_count": stats.message_count,
    "dive_info": json.loads(info[0].metadata["dive_info"]) if info else None,
}))
"#;

fn python_has_mcap() -> bool {
    Command::new("python3")
        .args(["-c", "import mcap"])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn foxglove_python_reader_opens_the_log() {
    if !python_has_mcap() {
        let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "0" && v != "false");
        assert!(
            !ci,
            "CI is set but python3 cannot `import mcap` (pip install mcap==1.6.0)"
        );
        eprintln!("SKIPPED foxglove_python_reader_opens_the_log: python3 cannot `import mcap`");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut w = DiveWriter::create_with(
        dir.path(),
        &info(),
        &WriteConfig {
            chunk_size_bytes: 8192,
        },
    )
    .unwrap();
    let mut written = Vec::new();
    // Written slightly out of time order, as real sensors deliver.
    for k in (0..50).rev().step_by(2).chain((0..50).step_by(2)) {
        for m in every_type(k as f64 * 0.1, k) {
            w.write(&m).unwrap();
            written.push(m);
        }
    }
    let summary = w.finish().unwrap();
    let log = summary.log;

    let out = Command::new("python3")
        .arg("-c")
        .arg(SCRIPT)
        .arg(&log)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python reader failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    assert_eq!(got["profile"], "inspecsub");
    // Every message is counted: ours and the Foxglove copies beside them.
    let copies: u64 = summary.foxglove_counts.values().sum();
    assert_eq!(got["stats_count"], written.len() as u64 + copies);
    assert_eq!(got["dive_info"], serde_json::to_value(info()).unwrap());
    for channel in Message::CHANNELS {
        let n = written.iter().filter(|m| m.channel() == *channel).count();
        assert_eq!(got["counts"][channel], n, "{channel}");
        assert_eq!(got["encodings"][channel], "json");
        let schema = &got["schemas"][channel];
        assert_eq!(schema[0], Message::schema_name(channel).unwrap());
        assert_eq!(schema[1], "jsonschema");
        // The schema lists exactly the fields of the messages.
        let first = written.iter().find(|m| m.channel() == *channel).unwrap();
        let body: serde_json::Value = serde_json::from_slice(&first.to_json().unwrap()).unwrap();
        let mut fields: Vec<&String> = body.as_object().unwrap().keys().collect();
        fields.sort();
        let listed: Vec<&str> = schema[2]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(listed, fields, "{channel}");
    }
    // Log-time order: the first depth Python sees is the earliest one, decoded to our values.
    let earliest = written
        .iter()
        .filter(|m| m.channel() == "depth")
        .min_by(|a, b| a.time().total_cmp(&b.time()))
        .unwrap();
    let expected: serde_json::Value = serde_json::from_slice(&earliest.to_json().unwrap()).unwrap();
    assert_eq!(got["first"]["depth"], expected);
}
