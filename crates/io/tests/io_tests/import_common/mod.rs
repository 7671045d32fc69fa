//! Helpers shared by the import tests; none of them uses the importer.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// Unix seconds of a UTC civil date and time, by H. Hinnant's days-from-civil algorithm (independent of
/// the chrono code the importer uses).
pub fn unix(y: i64, m: i64, d: i64, hh: i64, mm: i64, ss: f64) -> f64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    (days * 86_400 + hh * 3600 + mm * 60) as f64 + ss
}

/// XOR checksum of an NMEA body (between `$` and `*`), written out by hand.
pub fn with_checksum(body: &str) -> String {
    let c = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{c:02X}")
}

/// The block of `real_sentences.txt` whose `# source:` line contains `needle`.
pub fn real_block(needle: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/nmea/real_sentences.txt");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut out = String::new();
    let mut inside = false;
    for line in text.lines() {
        if line.starts_with("# source:") {
            inside = line.contains(needle);
            continue;
        }
        if inside && line.starts_with('$') {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(!out.is_empty(), "no block for {needle}");
    out
}

/// Writes `content` to `name` in `dir`.
pub fn write(dir: &Path, name: &str, content: impl AsRef<[u8]>) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    p
}

pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}
