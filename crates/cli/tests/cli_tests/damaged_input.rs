//! Faults a user meets: a damaged dive log, output into a closed pipe or a full disk, a dive folder
//! that already holds a dive. Each must be said, never lost silently and never a panic.

use std::path::Path;
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_inspecsub");

/// Runs the binary to completion: exit status and stderr.
fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn simulate(dive: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let d = dive.to_str().unwrap();
    let args = [
        &[
            "simulate",
            "--preset",
            "test",
            "--duration",
            "20",
            "--quiet",
            "--out",
            d,
        ],
        extra,
    ]
    .concat();
    run(&args)
}

#[test]
fn a_damaged_log_is_said_by_navigate_and_mosaic_with_every_image_it_cost() {
    let tmp = tempfile::tempdir().unwrap();
    let dive = tmp.path().join("dive");
    assert_eq!(simulate(&dive, &[]).0, Some(0));
    let d = dive.to_str().unwrap();
    assert_eq!(run(&["navigate", d]).0, Some(0));
    // The image events of the intact log: which image was taken when.
    let reader = dive_io::DiveReader::open(&dive).unwrap();
    let taken: Vec<(String, f64)> = reader
        .messages_on(&["image"])
        .unwrap()
        .map(|m| match m.unwrap() {
            types::Message::Image(e) => (e.file, e.time),
            other => panic!("not an image event: {other:?}"),
        })
        .collect();
    drop(reader);
    let log = dive.join("log.mcap");
    let mut bytes = std::fs::read(&log).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x40;
    std::fs::write(&log, bytes).unwrap();

    // navigate would replace a good nav.csv with what the damaged log still holds: it asks for --force.
    let nav_before = std::fs::read(dive.join("nav.csv")).unwrap();
    let (code, stderr) = run(&["navigate", d]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("damaged log") && stderr.contains("--force"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(dive.join("nav.csv")).unwrap(), nav_before);

    let (code, stderr) = run(&["mosaic", d, "--resolution", "0.004"]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("damaged log"), "{stderr}");
    let span = stderr
        .split("lost messages lie between ")
        .nth(1)
        .and_then(|rest| rest.split_once(" s and "))
        .and_then(|(a, rest)| {
            Some((
                a.parse::<f64>().ok()?,
                rest.split(' ').next()?.parse::<f64>().ok()?,
            ))
        })
        .unwrap_or_else(|| panic!("no time span in: {stderr}"));
    // Every image taken inside the lost span is named, and only images taken within it (one taken at
    // the span's very ends may have shared its time with a surviving message).
    let named: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("its image event is not in the damaged log"))
        .collect();
    let inside = |t: f64| span.0 < t && t < span.1;
    let within = |t: f64| span.0 <= t && t <= span.1;
    let is_named = |f: &str| named.iter().any(|l| l.contains(f));
    assert!(
        taken.iter().any(|(_, t)| inside(*t)),
        "the flipped byte cost no image: {stderr}"
    );
    for (f, t) in &taken {
        if inside(*t) {
            assert!(is_named(f), "{f} (t = {t} s) lost but not named: {stderr}");
        } else if !within(*t) {
            assert!(
                !is_named(f),
                "{f} (t = {t} s) named but its event is outside the lost span"
            );
        }
    }
    assert_eq!(
        named.len(),
        taken.iter().filter(|(f, _)| is_named(f)).count(),
        "{stderr}"
    );
}

#[test]
fn a_closed_pipe_ends_quietly_and_a_full_disk_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let dive = tmp.path().join("dive");
    assert_eq!(simulate(&dive, &[]).0, Some(0));
    for args in [vec!["channels"], vec!["log", "info", dive.to_str().unwrap()]] {
        // A pipe whose reader is gone before the command starts, as after `| head -0`.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let out = Command::new(BIN)
            .args(&args)
            .stdout(writer)
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(141), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");

        if Path::new("/dev/full").exists() {
            let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
            let out = Command::new(BIN).args(&args).stdout(full).output().unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
            assert!(
                stderr.contains("writing to standard output"),
                "{args:?}: {stderr}"
            );
            assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        }
    }
}

#[test]
fn an_existing_dive_is_replaced_only_with_force_and_then_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let dive = tmp.path().join("dive");
    assert_eq!(simulate(&dive, &[]).0, Some(0));
    std::fs::write(dive.join("nav.csv"), "an old navigation").unwrap();
    let (code, stderr) = simulate(&dive, &[]);
    assert_eq!(code, Some(1));
    assert!(stderr.contains("--force"), "{stderr}");
    assert!(
        dive.join("nav.csv").exists(),
        "the refused run touched the old dive"
    );
    assert_eq!(simulate(&dive, &["--force"]).0, Some(0));
    assert!(
        !dive.join("nav.csv").exists(),
        "an old nav.csv survived beside the new log"
    );
    // Nothing is left beside the dive: no staging folder, no moved-aside old one.
    let names: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["dive"]);
}

#[test]
fn absurd_mosaic_arguments_are_refused_before_any_input_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    // The dive does not exist: an argument error that comes first proves nothing was read.
    let missing = tmp.path().join("no-such-dive");
    let m = missing.to_str().unwrap();
    let (code, stderr) = run(&["mosaic", m, "--resolution", "1e-300"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("`1e-300` is not a pixel size"), "{stderr}");
    assert!(stderr.len() < 400, "{stderr}");
    let folder = tmp.path().to_str().unwrap();
    let (code, stderr) = run(&["mosaic", m, "--out", folder]);
    assert_eq!(code, Some(1));
    assert!(stderr.contains("is a folder"), "{stderr}");
    let (code, stderr) = run(&["mosaic", m, "--out", &format!("{folder}/absent/m.tif")]);
    assert_eq!(code, Some(1));
    assert!(stderr.contains("does not exist"), "{stderr}");
}
