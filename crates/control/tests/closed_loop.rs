//! Closed loop in the simulator, navigator in the loop, measured against the simulator's truth (no
//! camera, for speed): the acceptance numbers.

extern crate inspecsub_control as control;

mod support;

use control::Mode;
use control::simulation::control_config;
use sim::relief::Relief;
use sim::{ScenarioConfig, VehicleState};
use support::{Sample, fly, fly_with};

/// The rocky Mequinenza bottom, trimmed to the survey's surroundings and on a 2 cm grid so the test is
/// quick; everything else (sensors, boat, USBL, current) is the preset's.
fn rocky() -> ScenarioConfig {
    let mut cfg = ScenarioConfig::preset("mequinenza").unwrap();
    cfg.world.area = sim::world::Area {
        north_min_m: -3.0,
        east_min_m: -3.0,
        north_len_m: 12.0,
        east_len_m: 9.0,
    };
    cfg.world.cell_m = 0.02;
    cfg.camera.enabled = false;
    cfg.faults.clear();
    cfg
}

fn shipped(name: &str) -> String {
    std::fs::read_to_string(format!("{}/../../missions/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn active(s: &Sample, behaviour: &str) -> bool {
    s.mission
        .as_ref()
        .is_some_and(|m| m.active.iter().any(|a| a.starts_with(behaviour)))
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Distance from p to the polyline.
fn cross_track(p: [f64; 2], wps: &[[f64; 2]]) -> f64 {
    wps.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let d = [b[0] - a[0], b[1] - a[1]];
            let l2 = d[0] * d[0] + d[1] * d[1];
            let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0);
            (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
        })
        .fold(f64::INFINITY, f64::min)
}

/// Signed cross-track error of p on the steady part of a lane: the segments at least 2 m long (the 0.5 m
/// cross-overs between lanes are turns), less 0.5 m at either end (entering and leaving the turn), within
/// half a lane spacing. `None` elsewhere.
fn lane_error(p: [f64; 2], wps: &[[f64; 2]]) -> Option<f64> {
    wps.windows(2)
        .filter_map(|w| {
            let (a, b) = (w[0], w[1]);
            let d = [b[0] - a[0], b[1] - a[1]];
            let len = d[0].hypot(d[1]);
            let t = [d[0] / len, d[1] / len];
            let along = (p[0] - a[0]) * t[0] + (p[1] - a[1]) * t[1];
            let cross = -(p[0] - a[0]) * t[1] + (p[1] - a[1]) * t[0];
            (len >= 2.0 && along > 0.5 && along < len - 0.5 && cross.abs() < 0.25).then_some(cross)
        })
        .min_by(|a, b| a.abs().total_cmp(&b.abs()))
}

/// What one bottom inspection measured.
struct Figures {
    lane_rms: f64,
    alt_rms: f64,
    head_max_deg: f64,
    /// Altitude error RMS over the 2 s after each drop of the true bottom (see [`drop_windows`]), m.
    drop_rms: f64,
    /// Drops flown over.
    drops: usize,
}

/// A drop: the true bottom under the vehicle deepens by more than 0.3 m within 0.5 s (5 cycles). Marks the
/// cycles from 1 s before each drop (where an anticipating vehicle starts down) to 2 s after it.
fn drop_windows(bottom: &[f64]) -> (Vec<bool>, usize) {
    let mut mark = vec![false; bottom.len()];
    let (mut drops, mut last) = (0, None);
    for k in 5..bottom.len() {
        if bottom[k] - bottom[k - 5] > 0.3 {
            if last.is_none_or(|l| k > l + 20) {
                drops += 1;
            }
            last = Some(k);
            for m in &mut mark[k.saturating_sub(15)..(k + 20).min(bottom.len())] {
                *m = true;
            }
        }
    }
    (mark, drops)
}

fn bottom_inspection(cfg: &ScenarioConfig) -> Figures {
    bottom_inspection_with(cfg, control_config(cfg))
}

fn bottom_inspection_with(cfg: &ScenarioConfig, ccfg: control::ControlConfig) -> Figures {
    let seabed = sim::build_seabed(cfg).unwrap();
    let src = shipped("bottom-inspection.mcl");
    let (_, net, _) = mission::load(&src, &mission::Catalogue::ictineu()).unwrap();
    let wps = net
        .tasks
        .iter()
        .find(|t| t.behaviour == "BottomInspection")
        .unwrap()
        .points("waypoints")
        .unwrap();
    let start = VehicleState::at_rest([0.0, 0.0, 23.5], 0.0);
    let run = fly_with(cfg, ccfg, &seabed, start, &src, Mode::Autonomous, 900.0);
    let last = run.last().unwrap();
    assert_eq!(
        last.report.mission,
        Some(mission::MissionState::Succeeded),
        "{:?}",
        last.mission
    );
    let inspecting: Vec<&Sample> = run.iter().filter(|s| active(s, "BottomInspection")).collect();
    assert!(
        inspecting.len() > 1000,
        "inspection lasted only {} cycles",
        inspecting.len()
    );
    let first = inspecting[0];
    let placement = [
        first.truth.eta[0] - first.report.world.pose[0],
        first.truth.eta[1] - first.report.world.pose[1],
    ];
    let placement_sigma = first.report.world.position_std_m;
    let t0 = first.time;
    let (mut lane, mut lane_abs, mut all, mut absolute, mut alt, mut head) =
        (vec![], vec![], vec![], vec![], vec![], 0.0f64);
    let (mut under, mut alt_all) = (vec![], vec![]);
    for s in &inspecting {
        let [x, y, z, _, _, yaw] = s.truth.eta;
        let shape = [x - placement[0], y - placement[1]];
        if let Some(e) = lane_error(shape, &wps) {
            lane.push(e);
        }
        if let Some(e) = lane_error([x, y], &wps) {
            lane_abs.push(e);
        }
        all.push(cross_track(shape, &wps));
        absolute.push(cross_track([x, y], &wps));
        head = head.max(types::wrap_angle(yaw).abs());
        if s.time > t0 + 15.0 {
            alt.push(seabed.bottom_z(x, y) - z - 0.6);
            under.push(seabed.bottom_z(x, y));
            alt_all.push(seabed.bottom_z(x, y) - z - 0.6);
        }
    }
    let (mark, drops) = drop_windows(&under);
    let at_drops: Vec<f64> = alt_all
        .iter()
        .zip(&mark)
        .filter(|(_, m)| **m)
        .map(|(e, _)| *e)
        .collect();
    let max = |v: &[f64]| v.iter().map(|a| a.abs()).fold(0.0, f64::max);
    let f = Figures {
        lane_rms: rms(&lane),
        alt_rms: rms(&alt),
        head_max_deg: head.to_degrees(),
        drop_rms: rms(&at_drops),
        drops,
    };
    eprintln!(
        "bottom inspection, seed {}: {:.0} s; cross-track on the lanes RMS {:.3} m (max {:.3}, {} of {} cycles), \
         whole pattern incl. turns RMS {:.3} m; pattern placement error ({:.2}, {:.2}) m, navigator σ {placement_sigma:.2} m; \
         absolute (placement included) on the lanes RMS {:.3} m, whole pattern RMS {:.3} m; altitude RMS {:.3} m (max {:.3}), \
         around {} drops RMS {:.3} m; heading max {:.2}°",
        cfg.seed,
        inspecting.len() as f64 * 0.1,
        f.lane_rms,
        max(&lane),
        lane.len(),
        inspecting.len(),
        rms(&all),
        placement[0],
        placement[1],
        rms(&lane_abs),
        rms(&absolute),
        f.alt_rms,
        max(&alt),
        f.drops,
        f.drop_rms,
        f.head_max_deg
    );
    assert!(lane.len() * 2 > inspecting.len(), "too few cycles on the lanes");
    assert!(
        placement[0].hypot(placement[1]) <= 3.0 * placement_sigma,
        "placement error {placement:?} beyond 3σ = {:.2} m",
        3.0 * placement_sigma
    );
    f
}

/// The acceptance over the rocky Mequinenza bottom, everything measured against the simulator's
/// truth (true pose, true seabed height):
/// - cross-track: the true position's signed distance to the lane it is on, in the steady part of the
///   lanes (the 6 m lanes less 0.5 m at either end; the 0.5 m cross-overs and the turns are excluded), after
///   removing the pattern's placement error — the navigator's error at the moment the pattern was anchored
///   (truth − estimate at the first inspection cycle, not fitted). The pattern is flown in the DVL odometry
///   frame, so its placement is the navigator's (USBL + DGPS, σ ≈ 0.5 m) and its shape the controller's;
///   the placement error is checked against the navigator's own σ and printed with the absolute figure;
/// - altitude: true seabed height under the vehicle − true depth − 0.6 m, from 15 s into the inspection
///   (the AchieveAltitudeDist leaves the GoTo's 1.5 m by then);
/// - heading: the true yaw over the whole inspection, turns included.
#[test]
fn autonomous_bottom_inspection_over_the_rocky_bottom() {
    let f = bottom_inspection(&rocky());
    assert!(f.lane_rms <= 0.10, "cross-track RMS {:.3} m", f.lane_rms);
    assert!(f.alt_rms <= 0.08, "altitude RMS {:.3} m", f.alt_rms);
    assert!(f.head_max_deg <= 2.0, "heading error {:.2}°", f.head_max_deg);
}

/// The same mission over other rocky seabeds (other seeds of the preset): the same three targets on every
/// one. Seed 4 has the tallest ledges (0.45–0.5 m); with the echosounder alone it flew at 0.096–0.104 m
/// altitude RMS whatever the gains (see the look-ahead test below), with the DVL's beams it is inside.
/// Run with `--ignored`.
#[test]
#[ignore = "a survey of three other seabeds (about 3 s in release)"]
fn bottom_inspection_over_other_rocky_seabeds() {
    for seed in 2..=4 {
        let mut cfg = rocky();
        cfg.seed = seed;
        let f = bottom_inspection(&cfg);
        assert!(
            f.lane_rms <= 0.10,
            "seed {seed}: cross-track RMS {:.3} m",
            f.lane_rms
        );
        assert!(f.alt_rms <= 0.08, "seed {seed}: altitude RMS {:.3} m", f.alt_rms);
        assert!(
            f.head_max_deg <= 2.0,
            "seed {seed}: heading {:.2}°",
            f.head_max_deg
        );
    }
}

/// The terrain look-ahead against the echosounder alone, over seed 4's ledges, against truth. Without the
/// DVL's beams the error is the drops off the tallest ledges: the echosounder's 10° cone keeps seeing a
/// ledge's edge for ~0.6 s after the vehicle has passed it, and the two vertical thrusters (2 × 22 N
/// against 4.9 N of buoyancy) descend at 0.4 m/s at most, so each drop left ~0.5 m of error for ~1.5 s
/// whatever the gains (swept before: altitude gain 0.8–1.5, descent limit 0.3–0.5 m/s, acceleration limit
/// 0.5–1 m/s², rate feed-forward 0.5–1, α 0.6–0.9: 0.096–0.104 m). The beams' footprints, 0.28 m from
/// the vehicle at 0.6 m altitude, show the drop a second or more before the vehicle is over it.
/// Run with `--ignored` (two surveys, about 2 s in release).
#[test]
#[ignore = "two surveys of seed 4 (about 2 s in release)"]
fn the_dvl_look_ahead_removes_the_ledge_drop_error() {
    let mut cfg = rocky();
    cfg.seed = 4;
    let with = bottom_inspection(&cfg);
    let mut echo_only = control_config(&cfg);
    echo_only.environment.terrain_lookahead_s = 0.0;
    let without = bottom_inspection_with(&cfg, echo_only);
    eprintln!(
        "seed 4, altitude RMS: with the look-ahead {:.3} m ({:.3} m around {} drops), echosounder alone {:.3} m \
         ({:.3} m around {} drops)",
        with.alt_rms, with.drop_rms, with.drops, without.alt_rms, without.drop_rms, without.drops
    );
    assert!(with.drops >= 3 && without.drops >= 3, "too few drops to compare");
    assert!(
        with.drop_rms < 0.7 * without.drop_rms,
        "around the drops: {:.3} m with, {:.3} m without",
        with.drop_rms,
        without.drop_rms
    );
    assert!(
        without.alt_rms > 0.08,
        "the echosounder alone was expected to miss on seed 4"
    );
    assert!(with.alt_rms <= 0.08, "altitude RMS {:.3} m", with.alt_rms);
}

#[test]
fn keep_depth_holds_within_5_cm() {
    let cfg = rocky();
    let seabed = sim::build_seabed(&cfg).unwrap();
    let src = "mission \"hold\" {\n  parallel any {\n    KeepDepth(depth_m = 24)\n    KeepHeading(heading_deg = 30)\n    wait 150\n  }\n}\n";
    let run = fly(
        &cfg,
        &seabed,
        VehicleState::at_rest([1.0, 0.0, 23.0], 0.0),
        src,
        Mode::Autonomous,
        200.0,
    );
    assert_eq!(
        run.last().unwrap().report.mission,
        Some(mission::MissionState::Succeeded)
    );
    let errs: Vec<f64> = run
        .iter()
        .filter(|s| s.time > 40.0)
        .map(|s| s.truth.eta[2] - 24.0)
        .collect();
    let worst = errs.iter().map(|e| e.abs()).fold(0.0, f64::max);
    eprintln!(
        "keep depth: RMS {:.4} m, worst {worst:.4} m over {} cycles",
        rms(&errs),
        errs.len()
    );
    assert!(worst <= 0.05, "depth error up to {worst:.3} m");
}

#[test]
fn an_injected_leak_aborts_within_one_cycle_and_surfaces() {
    let mut cfg = rocky();
    cfg.faults = vec![sim::sensors::FaultConfig::Leak {
        time_s: 40.0,
        housing: "batteries".into(),
        pressure_rise_pa_per_s: 50.0,
    }];
    let seabed = sim::build_seabed(&cfg).unwrap();
    let src = shipped("leak-handling.mcl");
    let run = fly(
        &cfg,
        &seabed,
        VehicleState::at_rest([0.0, 0.0, 10.0], 0.0),
        &src,
        Mode::Autonomous,
        200.0,
    );
    let first_leak = run
        .iter()
        .position(|s| s.report.world.housings.iter().any(|h| h.leak))
        .expect("the leak must be seen");
    let s = &run[first_leak];
    assert!(s.time >= 40.0 && s.time < 41.2, "leak seen at {}", s.time);
    // The cycle that reads the leak aborts and commands the ascent.
    assert!(s.report.aborted, "not aborted in the cycle that saw the leak");
    let m = s.mission.as_ref().unwrap();
    assert_eq!(m.state, "aborted");
    assert!(m.abort_reason.as_deref().unwrap().contains("leak"), "{m:?}");
    assert!(m.active.iter().any(|a| a.starts_with("Surface")), "{m:?}");
    assert!(
        s.report.setpoint[2] < run[first_leak - 1].report.setpoint[2] && s.report.setpoint[2] < 0.0,
        "heave setpoint {:?}",
        s.report.setpoint
    );
    let surfaced = run.iter().find(|s| s.truth.eta[2] < 0.3).map(|s| s.time);
    eprintln!(
        "leak seen at {:.1} s, aborted in the same cycle, at the surface at {surfaced:?} s",
        s.time
    );
    assert!(
        surfaced.is_some_and(|t| t < s.time + 80.0),
        "did not reach the surface: {:?}",
        run.last().unwrap().truth.eta
    );
}

#[test]
#[ignore]
fn debug_trace() {
    let cfg = rocky();
    let seabed = sim::build_seabed(&cfg).unwrap();
    let src = "mission \"hold\" {\n  parallel any {\n    KeepDepth(depth_m = 24)\n    KeepHeading(heading_deg = 30)\n    wait 150\n  }\n}\n";
    let run = fly(
        &cfg,
        &seabed,
        VehicleState::at_rest([1.0, 0.0, 9.0], 0.0),
        src,
        Mode::Autonomous,
        100.0,
    );
    for s in run.iter().step_by(10) {
        let w = &s.report.world;
        eprintln!(
            "{:6.1} u {:6.3}/{:6.3} v {:6.3}/{:6.3} yaw {:6.3}/{:6.3} sp {:6.3} {:6.3} r {:6.3}/{:6.3} dvl_stale {}",
            s.time,
            s.truth.nu[0],
            w.velocity[0],
            s.truth.nu[1],
            w.velocity[1],
            s.truth.eta[5],
            w.pose[3],
            s.report.setpoint[0],
            s.report.setpoint[1],
            s.truth.nu[5],
            w.velocity[3],
            w.dvl_stale
        );
    }
}
