//! `inspecsub log import` end to end: summaries printed, the dive written, exit codes 0 / 1 / 2.

use std::process::Command;

fn inspecsub(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_inspecsub"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn pd6_capture_becomes_a_dive_and_bad_usage_exits_2() {
    let dir = std::env::temp_dir().join(format!("inspecsub-log-import-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let pd6 = dir.join("dvl.pd6");
    // The Teledyne RDI Pathfinder guide's example ensemble (p. 222), plus one line missing fields.
    std::fs::write(
        &pd6,
        ":SA, -2.31, +1.92, 75.20\n:TS,04081111563644,35.0,+21.0, 0.0,1524.0, 0\n:BS, -13, +21, -20,A\n\
         :BD, -0.02, -0.03, +0.02, 7.13, 0.21\n:BS,1,2\n",
    )
    .unwrap();
    let dive = dir.join("dive");
    let (p, d) = (pd6.to_str().unwrap(), dive.to_str().unwrap());
    let (code, stdout, stderr) = inspecsub(&["log", "import", "--format", "pd6", p, "--out", d]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(
        stdout.contains("2 messages (altitude 1, dvl 1), 1 bad lines"),
        "{stdout}"
    );
    assert!(stdout.contains("line 5: :BS needs 4 fields"), "{stdout}");
    assert!(dive.join("log.mcap").is_file());
    // A dive that has a log keeps it unless the user says --force.
    let (code, _, stderr) = inspecsub(&["log", "import", "--format", "pd6", p, "--out", d]);
    assert_eq!(code, 1);
    assert!(stderr.contains("--force"), "{stderr}");
    let (code, _, stderr) = inspecsub(&[
        "log", "import", "--format", "pd6", p, "--out", d, "--strict", "--force",
    ]);
    assert_eq!(code, 1);
    assert!(stderr.contains("bad lines (--strict)"), "{stderr}");
    let (code, ..) = inspecsub(&["log", "import", "--format", "pd0", p, "--out", d]);
    assert_eq!(code, 2);
    let empty = dir.join("empty.pd6");
    std::fs::write(&empty, "").unwrap();
    let (code, _, stderr) = inspecsub(&[
        "log",
        "import",
        "--format",
        "pd6",
        empty.to_str().unwrap(),
        "--out",
        d,
        "--force",
    ]);
    assert_eq!(code, 1);
    assert!(stderr.contains("nothing to import"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}
