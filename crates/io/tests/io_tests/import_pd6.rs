//! PD6 import against the Teledyne RDI manual's example ensemble (Pathfinder DVL Guide, P/N 95B-6116-00,
//! April 2018, p. 222: "a realistic output from a Pathfinder locked onto the bottom"; PD13 is PD6 plus
//! the `:RA` line) and the manual's field definitions (Table 50).

use crate::import_common;

use import_common::{close, unix, write};
use inspecsub_io::import::{Format, ImportOptions, Issue, Pd6Options, import_files};
use types::Message;

const MANUAL_EXAMPLE: &str = "\
:SA, -2.31, +1.92, 75.20
:TS,04081111563644,35.0,+21.0, 0.0,1524.0, 0
:RA, 0.00, 71.31, 71.32, 71.32, 71.31
:WI,-32768,-32768,-32768,-32768,V
:WS,-32768,-32768,-32768,V
:WE,-32768,-32768,-32768,V
:WD, +0.00, +0.00, +0.00, 20.00, 0.00
:BI, +24, -6, -20, -4,A
:BS, -13, +21, -20,A
:BE, +17, +18, -20,A
:BD, -0.02, -0.03, +0.02, 7.13, 0.21
";

fn run(text: &str, opts: &ImportOptions) -> inspecsub_io::import::Import {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "dvl.pd6", text);
    import_files(Format::Pd6, &[p], opts).unwrap()
}

#[test]
fn manual_example_ensemble_gives_body_velocity_and_altitude() {
    let imp = run(MANUAL_EXAMPLE, &ImportOptions::default());
    let r = &imp.reports[0];
    assert_eq!(r.errors(), 0, "{r}");
    assert_eq!(r.count(Issue::Ignored), 5, "RA and the four water-mass lines");
    // :TS,04081111563644 = 2004-08-11 11:56:36.44 UTC.
    assert!(close(
        imp.info.start_unix_s,
        unix(2004, 8, 11, 11, 56, 36.44),
        1e-6
    ));
    let Message::Dvl(d) = &imp.messages[0] else {
        panic!("{:?}", imp.messages)
    };
    // :BS, -13, +21, -20,A : transverse −13 mm/s (to port), longitudinal +21 mm/s (forward),
    // normal −20 mm/s (towards the bottom, i.e. down).
    assert!(close(d.u, 0.021, 1e-12) && close(d.v, -0.013, 1e-12) && close(d.w, 0.020, 1e-12));
    assert!(d.bottom_lock);
    assert_eq!(d.time, 0.0);
    // Janus geometry, σ_beam = 0.01 m/s at 30°: var(x)=var(y)=σ²/(2 sin²30°)=2e-4, var(z)=σ²/(4 cos²30°)=1/30000.
    assert!(close(d.covariance[0][0], 2e-4, 1e-15) && close(d.covariance[1][1], 2e-4, 1e-15));
    assert!(close(d.covariance[2][2], 1.0 / 30_000.0, 1e-15) && d.covariance[0][2] == 0.0);
    let Message::Altitude(a) = &imp.messages[1] else {
        panic!()
    };
    assert_eq!(a.altitude_m, 7.13);
    assert_eq!(imp.messages.len(), 2);
}

#[test]
fn heading_from_sa_only_when_asked() {
    let opts = ImportOptions {
        pd6: Pd6Options {
            emit_heading: true,
            ..Default::default()
        },
        ..Default::default()
    };
    let imp = run(MANUAL_EXAMPLE, &opts);
    let Message::Heading(h) = &imp.messages[0] else {
        panic!("{:?}", imp.messages)
    };
    assert!(close(h.yaw_rad, 75.20f64.to_radians(), 1e-12));
}

#[test]
fn bad_values_and_status_v_clear_the_bottom_lock_and_bad_lines_are_counted() {
    let text = "\
:TS,24050110000000,35.0,+10.0, 5.0,1500.0, 0
:BS,-32768, +500, -10,A
:BD, +0.00, +0.00, +0.00, 3.00, 0.00
:TS,24050110000100,35.0,+10.0, 5.0,1500.0, 0
:BS, +1, +500, -10,V
:TS,24050110000200,35.0,+10.0, 5.0,1500.0, 0
:BS, +1, +500
:BS, +1, x, -10,A
:XX,1,2
BS, +1, +2, +3,A
2024-05-01T10:00:05Z :BS, +0, +250, +0,A
:BE, nan, 1, 1, A
";
    let imp = run(text, &ImportOptions::default());
    let r = &imp.reports[0];
    let dvl: Vec<&types::DvlVelocity> = imp
        .messages
        .iter()
        .filter_map(|m| if let Message::Dvl(d) = m { Some(d) } else { None })
        .collect();
    assert_eq!(dvl.len(), 3, "{r}");
    assert!(
        !dvl[0].bottom_lock && dvl[0].v == 0.0 && dvl[0].u == 0.5,
        "−32768 transverse is bad"
    );
    assert!(!dvl[1].bottom_lock && dvl[1].u == 0.5, "status V");
    assert!(dvl[2].bottom_lock && dvl[2].u == 0.25);
    assert!(close(dvl[1].time, 1.0, 1e-9));
    // The host-time line: 2024-05-01T10:00:05Z, 5 s after the first :TS (2024-05-01 10:00:00.00).
    assert!(close(dvl[2].time, 5.0, 1e-6));
    assert!(
        imp.messages.iter().all(|m| !matches!(m, Message::Altitude(_))),
        "no altitude without lock"
    );
    let first = |i: Issue| {
        r.issues
            .get(&i)
            .map(|c| c.first.iter().map(|(l, _)| *l).collect::<Vec<_>>())
    };
    assert_eq!(first(Issue::MissingField), Some(vec![7]));
    assert_eq!(first(Issue::Malformed), Some(vec![8, 12]));
    assert_eq!(first(Issue::UnsupportedSentence), Some(vec![9]));
    assert_eq!(first(Issue::BadHostTime), Some(vec![10]));
    assert_eq!(r.count(Issue::NoFix), 2);
}

#[test]
fn an_ensemble_without_ts_or_host_time_is_reported_not_guessed() {
    let imp = run(":BS, +1, +500, -10,A\n", &ImportOptions::default());
    assert!(imp.messages.is_empty());
    assert_eq!(imp.reports[0].count(Issue::NoTime), 1);
}
