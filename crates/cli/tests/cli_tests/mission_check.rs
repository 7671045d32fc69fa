//! `inspecsub mission check` on the built binary: every shipped mission is accepted; a syntax error, an
//! unknown behaviour, a bad parameter and a deadlocking net are rejected with FILE:line:column.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_inspecsub"))
}

fn missions_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../missions")
}

/// Writes `src` to a temporary mission file and runs `mission check` on it.
fn check_source(name: &str, src: &str) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("inspecsub-mission-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, src).unwrap();
    let out = bin().args(["mission", "check"]).arg(&path).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn accepts_every_shipped_mission() {
    let mut n = 0;
    for e in std::fs::read_dir(missions_dir()).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "mcl") {
            let out = bin().args(["mission", "check"]).arg(&p).output().unwrap();
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success(),
                "{}: {}",
                p.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(stdout.contains("no deadlock"), "{stdout}");
            let dot = bin()
                .args(["mission", "check", "--dot"])
                .arg(&p)
                .output()
                .unwrap();
            assert!(dot.status.success());
            assert!(String::from_utf8_lossy(&dot.stdout).starts_with("digraph"));
            n += 1;
        }
    }
    assert!(n >= 3, "only {n} shipped missions found");
}

#[test]
fn rejects_a_syntax_error_with_line_and_column() {
    let (code, _, err) = check_source("syntax.mcl", "mission \"x\" {\n  KeepDepth(depth_m 3)\n}\n");
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("syntax.mcl:2:21:"), "{err}");
}

#[test]
fn rejects_an_unknown_behaviour() {
    let (code, _, err) = check_source(
        "unknown.mcl",
        "mission \"x\" {\n  Surface()\n  Hover(time = 3)\n}\n",
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("unknown.mcl:3:3:"), "{err}");
    assert!(err.contains("Hover"), "{err}");
}

#[test]
fn rejects_a_bad_parameter() {
    let (code, _, err) = check_source(
        "param.mcl",
        "mission \"x\" {\n  GoTo(x = 1, y = 2, z = -4, heading_deg = 0)\n}\n",
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("param.mcl:2:"), "{err}");
    assert!(err.contains('z'), "{err}");
}

#[test]
fn rejects_a_mission_that_can_deadlock() {
    // KeepDepth never ends by itself, so the sequence can never go on to Surface.
    let (code, _, err) = check_source(
        "deadlock.mcl",
        "mission \"x\" {\n  KeepDepth(depth_m = 3)\n  Surface()\n}\n",
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("deadlock.mcl:2:3:"), "{err}");
    assert!(err.contains("deadlock"), "{err}");
}
