//! The compiled nets behave as the MCL promises: checked by reachability and by executing them against a
//! scripted vehicle.

use inspecsub_mission::{Aal, Catalogue, Executor, MissionState, Task, TaskEvent, load};
use std::collections::HashSet;

#[derive(Default)]
struct ScriptedVehicle {
    running: Vec<String>,
    log: Vec<String>,
    conditions: HashSet<String>,
}

impl Aal for ScriptedVehicle {
    fn start_task(&mut self, task: &Task) {
        self.running.push(task.behaviour.clone());
        self.log.push(format!("start {}", task.behaviour));
    }
    fn stop_task(&mut self, task: &Task) {
        self.running.retain(|b| *b != task.behaviour);
        self.log.push(format!("stop {}", task.behaviour));
    }
    fn condition(&self, name: &str) -> bool {
        self.conditions.contains(name)
    }
}

fn net(src: &str) -> inspecsub_mission::PetriNet {
    load(src, &Catalogue::ictineu())
        .unwrap_or_else(|e| panic!("{e}"))
        .1
}

fn task_id(ex: &Executor, behaviour: &str) -> usize {
    ex.net()
        .tasks
        .iter()
        .find(|t| t.behaviour == behaviour)
        .unwrap()
        .id
}

#[test]
fn shipped_examples_are_accepted() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../missions");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "mcl") {
            let src = std::fs::read_to_string(&path).unwrap();
            let (_, _, analysis) =
                load(&src, &Catalogue::ictineu()).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(
                analysis.ok_reachable || analysis.fail_reachable,
                "{}",
                path.display()
            );
            n += 1;
        }
    }
    assert!(n >= 3, "expected the three shipped missions, found {n}");
}

#[test]
fn a_net_that_can_deadlock_is_rejected_with_its_location() {
    // KeepDepth never ends on its own, so the sequence can never go on to GoTo.
    let src = "mission \"m\" {\n  KeepDepth(depth_m = 5)\n  GoTo(x = 1, y = 1, z = 5, heading_deg = 0)\n}";
    let e = load(src, &Catalogue::ictineu()).unwrap_err();
    assert_eq!((e.line, e.column), (2, 3), "{e}");
    assert!(
        e.message.contains("deadlock") && e.message.contains("KeepDepth"),
        "{e}"
    );
    // The same in `parallel all`: the join waits for KeepHeading forever.
    let src = "mission \"m\" {\n parallel all {\n  KeepHeading(heading_deg = 0)\n  Surface()\n }\n}";
    let e = load(src, &Catalogue::ictineu()).unwrap_err();
    assert!(e.message.contains("deadlock"), "{e}");
    // Under a timeout it is fine.
    net("mission \"m\" { timeout 30 { KeepDepth(depth_m = 5) } }");
}

#[test]
fn sequence_runs_tasks_in_order_and_ends_ok() {
    let mut ex = Executor::new(net(
        "mission \"m\" { StartCamera() GoTo(x = 1, y = 2, z = 3, heading_deg = 90) Surface() }",
    ));
    let mut v = ScriptedVehicle::default();
    assert_eq!(ex.step(0.0, &[], &mut v).unwrap(), MissionState::Running);
    assert_eq!(v.running, ["StartCamera"]);
    let cam = task_id(&ex, "StartCamera");
    ex.step(0.1, &[TaskEvent::Ok(cam)], &mut v).unwrap();
    assert_eq!(v.running, ["GoTo"]);
    let goto = task_id(&ex, "GoTo");
    ex.step(5.0, &[TaskEvent::Ok(goto)], &mut v).unwrap();
    let surface = task_id(&ex, "Surface");
    assert_eq!(
        ex.step(9.0, &[TaskEvent::Ok(surface)], &mut v).unwrap(),
        MissionState::Succeeded
    );
    assert!(v.running.is_empty());
}

#[test]
fn a_leak_aborts_the_monitored_block_and_recovery_surfaces() {
    let src = r#"mission "leak" {
        try {
            monitor leak {
                parallel any {
                    KeepDepth(depth_m = 20)
                    KeepHeading(heading_deg = 45)
                    Teleoperation()
                }
            }
        } recover {
            Surface()
        }
    }"#;
    let mut ex = Executor::new(net(src));
    let mut v = ScriptedVehicle::default();
    ex.step(0.0, &[], &mut v).unwrap();
    let mut running = v.running.clone();
    running.sort();
    assert_eq!(running, ["KeepDepth", "KeepHeading", "Teleoperation"]);
    ex.step(1.0, &[], &mut v).unwrap();
    v.conditions.insert("leak".into());
    ex.step(1.1, &[], &mut v).unwrap();
    assert_eq!(
        v.running,
        ["Surface"],
        "the leak stops every behaviour of the block in the same step"
    );
    let surface = task_id(&ex, "Surface");
    assert_eq!(
        ex.step(30.0, &[TaskEvent::Ok(surface)], &mut v).unwrap(),
        MissionState::Succeeded
    );
}

#[test]
fn timeout_fires_after_its_time_and_not_before() {
    let mut ex = Executor::new(net("mission \"m\" { timeout 10 { KeepDepth(depth_m = 2) } }"));
    let mut v = ScriptedVehicle::default();
    assert_eq!(ex.step(100.0, &[], &mut v).unwrap(), MissionState::Running);
    assert_eq!(ex.step(109.9, &[], &mut v).unwrap(), MissionState::Running);
    assert_eq!(ex.step(110.0, &[], &mut v).unwrap(), MissionState::Failed);
    assert!(v.running.is_empty());
}

#[test]
fn parallel_any_ends_with_the_first_branch_and_stops_the_others() {
    let mut ex = Executor::new(net(
        "mission \"m\" { parallel any { KeepDepth(depth_m = 2) BottomInspection(waypoints = [[0, 0], [1, 0]]) } }",
    ));
    let mut v = ScriptedVehicle::default();
    ex.step(0.0, &[], &mut v).unwrap();
    let bi = task_id(&ex, "BottomInspection");
    assert_eq!(
        ex.step(1.0, &[TaskEvent::Ok(bi)], &mut v).unwrap(),
        MissionState::Succeeded
    );
    assert!(v.running.is_empty(), "{:?}", v.log);
}

#[test]
fn if_while_and_repeat_follow_the_conditions() {
    let src = r#"mission "m" {
        if obstacle_ahead { Surface() } else { StartCamera(enable = false) }
        repeat 3 { wait 1 }
        while bottom_lost { wait 2 }
    }"#;
    let mut ex = Executor::new(net(src));
    let mut v = ScriptedVehicle::default();
    v.conditions.insert("bottom_lost".into());
    ex.step(0.0, &[], &mut v).unwrap();
    assert_eq!(v.running, ["StartCamera"]);
    let cam = task_id(&ex, "StartCamera");
    ex.step(0.0, &[TaskEvent::Ok(cam)], &mut v).unwrap();
    for t in 1..=3 {
        assert_eq!(ex.step(t as f64, &[], &mut v).unwrap(), MissionState::Running);
    }
    // The while loop keeps waiting as long as the bottom is lost.
    assert_eq!(ex.step(9.0, &[], &mut v).unwrap(), MissionState::Running);
    v.conditions.clear();
    assert_eq!(ex.step(11.0, &[], &mut v).unwrap(), MissionState::Succeeded);
}

#[test]
fn empty_loop_on_a_true_condition_is_a_livelock_not_a_hang() {
    let mut ex = Executor::new(net("mission \"m\" { while leak { } Surface() }"));
    let mut v = ScriptedVehicle::default();
    v.conditions.insert("leak".into());
    assert!(ex.step(0.0, &[], &mut v).is_err());
}

#[test]
fn dot_output_names_every_place_and_transition() {
    let n = net("mission \"m\" { timeout 5 { Surface() } }");
    let dot = n.to_dot();
    assert!(dot.starts_with("digraph"));
    assert_eq!(dot.matches("shape=circle").count(), n.places.len());
    assert_eq!(dot.matches("shape=box").count(), n.transitions.len());
    assert!(dot.contains("[after 5 s]"));
}

proptest::proptest! {
    #[test]
    fn parser_never_panics(src in "\\PC{0,200}") {
        let _ = load(&src, &Catalogue::ictineu());
    }

    #[test]
    fn nested_constructs_are_always_one_safe(depth in 1usize..4, kinds in proptest::collection::vec(0u8..6, 4)) {
        let mut body = "Surface()".to_string();
        for k in kinds.iter().take(depth) {
            body = match k {
                0 => format!("timeout 9 {{ {body} }}"),
                1 => format!("monitor leak {{ {body} }}"),
                2 => format!("parallel any {{ {body} Teleoperation() }}"),
                3 => format!("parallel all {{ {body} Surface() }}"),
                4 => format!("try {{ {body} }} recover {{ Surface() }}"),
                _ => format!("repeat 2 {{ {body} }}"),
            };
        }
        let src = format!("mission \"p\" {{ {body} }}");
        let r = load(&src, &Catalogue::ictineu());
        proptest::prop_assert!(r.is_ok(), "{}: {:?}", src, r.err());
    }
}
