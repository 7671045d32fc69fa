//! `inspecsub process`: a second run does nothing, a change reruns only what depends on it, the
//! feature cache and the checkpoint never change a product's bytes, a kill during the blend leaves
//! the previous products whole and the next run resumes at the blend to the same bytes, and a
//! misspelt key or a missing dive is bad input (exit 3) named with its file and line.

use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_inspecsub");

/// The test preset's 3.9 mm mosaic resolves shells of 2 cm and more (four pixels across).
const PROJECT: &str = "[targets]\nmin_diameter_m = 0.02\nmax_diameter_m = 0.04\n";

struct Run {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

fn run(args: &[&str], env: &[(&str, &str)]) -> Run {
    let out = Command::new(BIN)
        .args(args)
        .envs(env.iter().copied())
        .output()
        .unwrap();
    Run {
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// A simulated dive and its project file.
fn dive(tmp: &Path) -> (String, String) {
    let dive = tmp.join("dive");
    let d = dive.to_str().unwrap().to_string();
    let r = run(&["simulate", "--preset", "test", "--quiet", "--out", &d], &[]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let project = tmp.join("project.toml");
    std::fs::write(&project, PROJECT).unwrap();
    (d, project.to_str().unwrap().to_string())
}

fn process(dive: &str, project: &str, extra: &[&str], env: &[(&str, &str)]) -> Run {
    run(&[&["process", dive, "--config", project], extra].concat(), env)
}

/// The mosaic's products of a dive, by name, with their bytes.
fn mosaic_set(dive: &str) -> Vec<(String, Vec<u8>)> {
    let mut set: Vec<_> = std::fs::read_dir(dive)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("mosaic"))
        .map(|n| {
            let bytes = std::fs::read(Path::new(dive).join(&n)).unwrap();
            (n, bytes)
        })
        .collect();
    set.sort();
    set
}

/// Names of the entries of the dive folder.
fn names(dive: &str) -> Vec<String> {
    let mut n: Vec<_> = std::fs::read_dir(dive)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

#[test]
fn a_second_run_does_nothing_and_a_change_reruns_only_what_depends_on_it() {
    let tmp = tempfile::tempdir().unwrap();
    let (d, project) = dive(tmp.path());
    let first = process(&d, &project, &[], &[]);
    assert_eq!(first.code, Some(0), "{}", first.stderr);
    assert!(first.stdout.contains("4 of 4 stages run"), "{}", first.stdout);
    let products = mosaic_set(&d);
    for want in ["mosaic.tif", "mosaic.png", "mosaic.json", "mosaic-dsm.tif"] {
        assert!(
            products.iter().any(|(n, _)| n == want),
            "{want} missing: {:?}",
            names(&d)
        );
    }
    for want in ["nav.csv", "targets.csv", "report.html"] {
        assert!(Path::new(&d).join(want).is_file(), "{want} missing");
    }
    let tif = Path::new(&d).join("mosaic.tif");
    let mtime = std::fs::metadata(&tif).unwrap().modified().unwrap();

    let second = process(&d, &project, &[], &[]);
    assert_eq!(second.code, Some(0), "{}", second.stderr);
    assert!(second.stdout.contains("nothing to do"), "{}", second.stdout);
    for stage in ["navigate", "mosaic", "targets", "report"] {
        assert!(
            second.stderr.contains(&format!("{stage}: up to date")),
            "{}",
            second.stderr
        );
    }
    assert_eq!(
        std::fs::metadata(&tif).unwrap().modified().unwrap(),
        mtime,
        "a product was rewritten"
    );

    // A change of the shell count's configuration reruns the count and the report, nothing before.
    std::fs::write(&project, format!("{PROJECT}min_contrast = 0.25\n")).unwrap();
    let changed = process(&d, &project, &[], &[]);
    assert_eq!(changed.code, Some(0), "{}", changed.stderr);
    assert!(
        changed.stderr.contains("mosaic: up to date"),
        "{}",
        changed.stderr
    );
    assert!(
        changed.stderr.contains("== targets (its configuration changed)"),
        "{}",
        changed.stderr
    );
    assert!(changed.stderr.contains("== report"), "{}", changed.stderr);

    // The mosaic again from its first step, its features now read from the cache the first run
    // filled: the same bytes.
    let again = process(&d, &project, &["--rerun-from", "mosaic"], &[]);
    assert_eq!(again.code, Some(0), "{}", again.stderr);
    assert!(!again.stderr.contains("resumed from"), "{}", again.stderr);
    assert!(again.stderr.contains("registration:"), "{}", again.stderr);
    assert!(
        Path::new(&d)
            .join(".inspecsub/features")
            .read_dir()
            .unwrap()
            .next()
            .is_some()
    );
    assert!(
        mosaic_set(&d) == products,
        "the feature cache changed the mosaic's products"
    );
}

#[test]
fn a_kill_during_the_blend_leaves_the_previous_set_and_the_rerun_resumes_to_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let (d, project) = dive(tmp.path());
    let first = process(&d, &project, &[], &[]);
    assert_eq!(first.code, Some(0), "{}", first.stderr);
    let uninterrupted = mosaic_set(&d);
    let before = names(&d);

    // Stopped at the blend's first rows as kill -9 would stop it (no clean-up).
    let killed = process(
        &d,
        &project,
        &["--rerun-from", "mosaic"],
        &[("INSPECSUB_KILL_AT_BLEND", "1")],
    );
    assert_ne!(killed.code, Some(0), "{}", killed.stderr);
    assert!(
        killed.stderr.contains("mosaic: blend started"),
        "{}",
        killed.stderr
    );
    assert!(
        mosaic_set(&d) == uninterrupted,
        "the previous products were touched"
    );
    // Nothing new beside them but the hidden staging folder.
    let left: Vec<_> = names(&d).into_iter().filter(|n| !before.contains(n)).collect();
    assert_eq!(left, [".mosaic.partial"], "{left:?}");

    let resumed = process(&d, &project, &[], &[]);
    assert_eq!(resumed.code, Some(0), "{}", resumed.stderr);
    assert!(resumed.stderr.contains("resumed from"), "{}", resumed.stderr);
    assert!(!resumed.stderr.contains("registration:"), "{}", resumed.stderr);
    assert!(
        mosaic_set(&d) == uninterrupted,
        "the resumed mosaic differs from the uninterrupted run's"
    );
    assert_eq!(names(&d), before);
}

#[test]
fn a_misspelt_key_or_a_missing_dive_is_bad_input_named_with_its_place() {
    let tmp = tempfile::tempdir().unwrap();
    let (d, project) = dive(tmp.path());
    std::fs::write(&project, "[mosaic.register.bundle]\nestimate_focall = true\n").unwrap();
    let bad = process(&d, &project, &[], &[]);
    assert_eq!(bad.code, Some(3), "{}", bad.stderr);
    for want in ["project.toml", "line 2", "estimate_focall"] {
        assert!(bad.stderr.contains(want), "{want}: {}", bad.stderr);
    }
    let missing = tmp.path().join("no-such-dive");
    let r = run(&["process", missing.to_str().unwrap()], &[]);
    assert_eq!(r.code, Some(3), "{}", r.stderr);
    assert_eq!(run(&["process", &d, "--rerun-from", "blend"], &[]).code, Some(2));
}
