//! `inspecsub navigate` writes `nav.mcap` beside `nav.csv`: a simulated dive navigated, its
//! Foxglove tracks read back with Foxglove's Python `mcap` reader and checked against the
//! simulator's truth (each fix's 3σ ellipse from its own covariance) and against `nav.csv`.
//!
//! Needs python3 with `mcap` (`.ci/run` installs it); skipped with a message when it is missing,
//! except under CI. `PYTHON` names another interpreter.

use std::process::Command;

const READ_FIXES: &str = r#"
import json, sys
from mcap.reader import make_reader
out = {}
with open(sys.argv[1], "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
        if schema.name == "foxglove.LocationFix":
            m = json.loads(message.data)
            out.setdefault(channel.topic, []).append([message.log_time, m["latitude"], m["longitude"],
                                                     m["altitude"], m["position_covariance"]])
print(json.dumps(out))
"#;

fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".into())
}

fn inspecsub(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_inspecsub"))
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "inspecsub {args:?}:\n{text}");
    text
}

#[test]
fn navigate_writes_both_tracks_to_nav_mcap_and_truth_lies_inside_their_covariance() {
    let has_mcap = Command::new(python())
        .args(["-c", "import mcap"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_mcap {
        let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "0" && v != "false");
        assert!(!ci, "CI is set but {} cannot `import mcap`", python());
        eprintln!(
            "SKIPPED navigate_writes_both_tracks_to_nav_mcap: {} cannot `import mcap`",
            python()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let dive = dir.path().join("dive");
    let d = dive.to_str().unwrap();
    inspecsub(&[
        "simulate",
        "--preset",
        "test",
        "--duration",
        "40",
        "--out",
        d,
        "--quiet",
    ]);
    let printed = inspecsub(&["navigate", d]);
    assert!(printed.contains("nav.mcap"), "{printed}");
    let nav_mcap = dive.join("nav.mcap");
    let out = Command::new(python())
        .arg("-c")
        .arg(READ_FIXES)
        .arg(&nav_mcap)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let tracks: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let reader = dive_io::DiveReader::open(&dive).unwrap();
    let info = reader.info().clone();
    let frame = geo::LocalFrame::new(info.origin);
    let mut truth: Vec<types::TruthPose> = Vec::new();
    for m in reader.messages_on(&["truth_pose"]).unwrap() {
        if let types::Message::TruthPose(p) = m.unwrap() {
            truth.push(p);
        }
    }
    let truth_at = |t: f64| -> [f64; 3] {
        let i = truth.partition_point(|p| p.time < t).clamp(1, truth.len() - 1);
        let (a, b) = (&truth[i - 1], &truth[i]);
        let s = ((t - a.time) / (b.time - a.time)).clamp(0.0, 1.0);
        [
            a.x + s * (b.x - a.x),
            a.y + s * (b.y - a.y),
            a.z + s * (b.z - a.z),
        ]
    };
    let start_ns = (info.start_unix_s * 1e9).round() as i128;
    let nav_csv = dive_io::DiveFolder::new(&dive).read_nav().unwrap();
    for name in ["filtered", "smoothed"] {
        let fixes = tracks[format!("/foxglove/nav/{name}/fix")].as_array().unwrap();
        assert_eq!(fixes.len(), nav_csv.len(), "{name}: one fix per nav.csv row");
        let mut inside = 0;
        for (k, fx) in fixes.iter().enumerate() {
            let t = (fx[0].as_u64().unwrap() as i128 - start_ns) as f64 * 1e-9;
            let g = types::Geodetic {
                latitude_deg: fx[1].as_f64().unwrap(),
                longitude_deg: fx[2].as_f64().unwrap(),
                height_m: fx[3].as_f64().unwrap(),
            };
            let ned = frame.to_ned(&g);
            let tr = truth_at(t);
            // East, north error against the ENU covariance's horizontal block.
            let (e, n) = (ned[1] - tr[1], ned[0] - tr[0]);
            let c: Vec<f64> = fx[4]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            let (a, b, d) = (c[0], c[1], c[4]);
            let det = a * d - b * b;
            assert!(
                det > 0.0 && a > 0.0,
                "{name} fix {k}: covariance {c:?} not positive definite"
            );
            let m2 = (d * e * e - 2.0 * b * e * n + a * n * n) / det;
            if m2 <= 11.83 {
                inside += 1;
            }
            if name == "filtered" {
                // nav.csv holds the filtered track (no --smooth): the same estimate.
                let row = &nav_csv[k];
                assert!((row.time - t).abs() < 1e-6, "{} vs {t}", row.time);
                assert!((row.latitude_deg - g.latitude_deg).abs() < 1e-8);
                assert!((row.longitude_deg - g.longitude_deg).abs() < 1e-8);
            }
        }
        let share = inside as f64 / fixes.len() as f64;
        eprintln!(
            "{name}: {} fixes, truth inside 3σ for {:.1} %",
            fixes.len(),
            100.0 * share
        );
        // 3σ (99.7 % for 2 dof) of a consistent estimator; 90 % leaves room for the correlation
        // of successive estimates.
        assert!(
            share >= 0.9,
            "{name}: truth inside 3σ for {:.1} % of fixes",
            100.0 * share
        );
    }
    assert!(
        !std::fs::read_dir(&dive).unwrap().any(|e| e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains("partial")),
        "a temporary file was left behind"
    );
}
