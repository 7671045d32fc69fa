//! The Petri net a mission compiles to, and the compiler. Each construct becomes a block with `begin`,
//! `ok` and `fail` places (Palomeras et al. 2009); the places of a block are numbered contiguously, so
//! aborting it is one reset arc over a range.

use crate::MissionError;
use crate::ast::{Mission, Span, Stmt, StmtKind, Value};
use crate::catalogue::Catalogue;
use std::fmt::Write;
use std::ops::Range;

/// Index of a place.
pub type PlaceId = usize;
/// Index of a task (a behaviour instance of the mission).
pub type TaskId = usize;

/// A place of the net.
#[derive(Debug, Clone, PartialEq)]
pub struct Place {
    /// Readable name, e.g. `GoTo#3.running`.
    pub name: String,
    /// The statement it comes from.
    pub span: Span,
}

/// What must hold, besides marked inputs, for a transition to fire.
#[derive(Debug, Clone, PartialEq)]
pub enum Guard {
    /// Nothing.
    Always,
    /// The task reported its goal reached.
    TaskOk(TaskId),
    /// The task reported a failure.
    TaskFail(TaskId),
    /// The vehicle reports the event / condition.
    Event(String),
    /// The vehicle does not report the event / condition.
    NotEvent(String),
    /// The (single) input place has been marked for this many seconds.
    After(f64),
}

/// What firing a transition asks of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Nothing.
    None,
    /// Enable the task's behaviour with its parameters.
    Start(TaskId),
    /// Disable the task's behaviour.
    Stop(TaskId),
}

/// A transition: consumes its inputs, empties its reset places, marks its outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Readable name.
    pub name: String,
    /// Input places (all must be marked).
    pub inputs: Vec<PlaceId>,
    /// Output places.
    pub outputs: Vec<PlaceId>,
    /// Places emptied when it fires (aborting a block).
    pub resets: Range<PlaceId>,
    /// Extra firing condition.
    pub guard: Guard,
    /// Action sent through the AAL.
    pub action: Action,
}

/// A behaviour instance of the mission, with every parameter resolved (defaults filled in).
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// Its id.
    pub id: TaskId,
    /// Behaviour name.
    pub behaviour: String,
    /// Parameters, in the catalogue's order.
    pub params: Vec<(String, Value)>,
    /// Where it was written.
    pub span: Span,
    /// The place marked while it runs.
    pub running: PlaceId,
}

impl Task {
    /// The numeric parameter `name`.
    pub fn number(&self, name: &str) -> Option<f64> {
        self.params
            .iter()
            .find(|(n, _)| n == name)
            .and_then(|(_, v)| match v {
                Value::Number(x) => Some(*x),
                _ => None,
            })
    }

    /// The boolean parameter `name`.
    pub fn flag(&self, name: &str) -> Option<bool> {
        self.params
            .iter()
            .find(|(n, _)| n == name)
            .and_then(|(_, v)| match v {
                Value::Bool(b) => Some(*b),
                _ => None,
            })
    }

    /// The list-of-points parameter `name`.
    pub fn points(&self, name: &str) -> Option<Vec<[f64; 2]>> {
        let (_, Value::List(items)) = self.params.iter().find(|(n, _)| n == name)? else {
            return None;
        };
        items
            .iter()
            .map(|p| match p {
                Value::List(xy) => match xy.as_slice() {
                    [Value::Number(x), Value::Number(y)] => Some([*x, *y]),
                    _ => None,
                },
                _ => None,
            })
            .collect()
    }
}

/// A compiled mission.
#[derive(Debug, Clone, PartialEq)]
pub struct PetriNet {
    /// Mission name.
    pub name: String,
    /// Places.
    pub places: Vec<Place>,
    /// Transitions.
    pub transitions: Vec<Transition>,
    /// Tasks.
    pub tasks: Vec<Task>,
    /// Initially marked place.
    pub start: PlaceId,
    /// Marked when the mission succeeded.
    pub ok: PlaceId,
    /// Marked when the mission failed.
    pub fail: PlaceId,
}

struct Block {
    begin: PlaceId,
    ok: PlaceId,
    fail: PlaceId,
    range: Range<PlaceId>,
}

struct Compiler<'c> {
    cat: &'c Catalogue,
    net: PetriNet,
}

/// Upper bound on places, so `repeat 1000 { repeat 1000 { … } }` is refused instead of exhausting memory.
const MAX_PLACES: usize = 200_000;

impl Compiler<'_> {
    fn place(&mut self, name: String, span: Span) -> Result<PlaceId, MissionError> {
        if self.net.places.len() >= MAX_PLACES {
            return Err(MissionError::at(
                span,
                format!("mission too large: more than {MAX_PLACES} places"),
            ));
        }
        self.net.places.push(Place { name, span });
        Ok(self.net.places.len() - 1)
    }

    fn arc(&mut self, name: String, inputs: Vec<PlaceId>, outputs: Vec<PlaceId>, guard: Guard) {
        self.transition(name, inputs, outputs, 0..0, guard, Action::None);
    }

    fn transition(
        &mut self,
        name: String,
        inputs: Vec<PlaceId>,
        outputs: Vec<PlaceId>,
        resets: Range<PlaceId>,
        guard: Guard,
        action: Action,
    ) {
        self.net.transitions.push(Transition {
            name,
            inputs,
            outputs,
            resets,
            guard,
            action,
        });
    }

    fn block(&mut self, s: &Stmt) -> Result<Block, MissionError> {
        let label = match &s.kind {
            StmtKind::Task { behaviour, .. } => behaviour.clone(),
            StmtKind::Sequence(_) => "sequence".into(),
            StmtKind::Parallel { wait_all: true, .. } => "parallel-all".into(),
            StmtKind::Parallel { wait_all: false, .. } => "parallel-any".into(),
            StmtKind::If { .. } => "if".into(),
            StmtKind::While { .. } => "while".into(),
            StmtKind::Repeat { .. } => "repeat".into(),
            StmtKind::Timeout { .. } => "timeout".into(),
            StmtKind::Monitor { .. } => "monitor".into(),
            StmtKind::Try { .. } => "try".into(),
            StmtKind::Wait { .. } => "wait".into(),
        };
        let tag = format!("{label}@{}:{}", s.span.line, s.span.column);
        let first = self.net.places.len();
        let begin = self.place(format!("{tag}.begin"), s.span)?;
        let ok = self.place(format!("{tag}.ok"), s.span)?;
        let fail = self.place(format!("{tag}.fail"), s.span)?;
        match &s.kind {
            StmtKind::Task { behaviour, params } => {
                let spec = self.cat.behaviour(behaviour).ok_or_else(|| {
                    MissionError::at(
                        s.span,
                        format!("unknown behaviour `{behaviour}` (run the type check first)"),
                    )
                })?;
                let running = self.place(format!("{tag}.running"), s.span)?;
                let id = self.net.tasks.len();
                let resolved = spec
                    .params
                    .iter()
                    .filter_map(|ps| {
                        let v = params.iter().find(|p| p.name == ps.name).map(|p| p.value.clone());
                        v.or_else(|| ps.default.clone()).map(|v| (ps.name.to_string(), v))
                    })
                    .collect();
                self.net.tasks.push(Task {
                    id,
                    behaviour: behaviour.clone(),
                    params: resolved,
                    span: s.span,
                    running,
                });
                self.transition(
                    format!("{tag}.start"),
                    vec![begin],
                    vec![running],
                    0..0,
                    Guard::Always,
                    Action::Start(id),
                );
                if spec.outcomes.ok {
                    self.transition(
                        format!("{tag}.done"),
                        vec![running],
                        vec![ok],
                        0..0,
                        Guard::TaskOk(id),
                        Action::Stop(id),
                    );
                }
                if spec.outcomes.fail {
                    self.transition(
                        format!("{tag}.failed"),
                        vec![running],
                        vec![fail],
                        0..0,
                        Guard::TaskFail(id),
                        Action::Stop(id),
                    );
                }
            }
            StmtKind::Sequence(items) => {
                let mut at = begin;
                for item in items {
                    let b = self.block(item)?;
                    self.arc(format!("{tag}.next"), vec![at], vec![b.begin], Guard::Always);
                    self.arc(format!("{tag}.abort"), vec![b.fail], vec![fail], Guard::Always);
                    at = b.ok;
                }
                self.arc(format!("{tag}.end"), vec![at], vec![ok], Guard::Always);
            }
            StmtKind::Parallel { wait_all, branches } => {
                let blocks = branches
                    .iter()
                    .map(|b| self.block(b))
                    .collect::<Result<Vec<_>, _>>()?;
                let all = first + 3..self.net.places.len();
                self.arc(
                    format!("{tag}.fork"),
                    vec![begin],
                    blocks.iter().map(|b| b.begin).collect(),
                    Guard::Always,
                );
                if blocks.is_empty() {
                    self.arc(format!("{tag}.empty"), vec![begin], vec![ok], Guard::Always);
                }
                for b in &blocks {
                    self.transition(
                        format!("{tag}.branch-failed"),
                        vec![b.fail],
                        vec![fail],
                        all.clone(),
                        Guard::Always,
                        Action::None,
                    );
                    if !wait_all {
                        self.transition(
                            format!("{tag}.first-done"),
                            vec![b.ok],
                            vec![ok],
                            all.clone(),
                            Guard::Always,
                            Action::None,
                        );
                    }
                }
                if *wait_all && !blocks.is_empty() {
                    self.arc(
                        format!("{tag}.join"),
                        blocks.iter().map(|b| b.ok).collect(),
                        vec![ok],
                        Guard::Always,
                    );
                }
            }
            StmtKind::If {
                event,
                then,
                otherwise,
            } => {
                let t = self.block(then)?;
                let e = self.block(otherwise)?;
                self.arc(
                    format!("{tag}.then"),
                    vec![begin],
                    vec![t.begin],
                    Guard::Event(event.clone()),
                );
                self.arc(
                    format!("{tag}.else"),
                    vec![begin],
                    vec![e.begin],
                    Guard::NotEvent(event.clone()),
                );
                for b in [&t, &e] {
                    self.arc(format!("{tag}.ok"), vec![b.ok], vec![ok], Guard::Always);
                    self.arc(format!("{tag}.fail"), vec![b.fail], vec![fail], Guard::Always);
                }
            }
            StmtKind::While { event, body } => {
                let b = self.block(body)?;
                self.arc(
                    format!("{tag}.enter"),
                    vec![begin],
                    vec![b.begin],
                    Guard::Event(event.clone()),
                );
                self.arc(
                    format!("{tag}.exit"),
                    vec![begin],
                    vec![ok],
                    Guard::NotEvent(event.clone()),
                );
                self.arc(format!("{tag}.again"), vec![b.ok], vec![begin], Guard::Always);
                self.arc(format!("{tag}.fail"), vec![b.fail], vec![fail], Guard::Always);
            }
            StmtKind::Repeat { times, body } => {
                let mut at = begin;
                for _ in 0..*times {
                    let b = self.block(body)?;
                    self.arc(format!("{tag}.next"), vec![at], vec![b.begin], Guard::Always);
                    self.arc(format!("{tag}.fail"), vec![b.fail], vec![fail], Guard::Always);
                    at = b.ok;
                }
                self.arc(format!("{tag}.end"), vec![at], vec![ok], Guard::Always);
            }
            StmtKind::Timeout { seconds, body } => {
                let watch = self.place(format!("{tag}.timer"), s.span)?;
                self.guarded_body(&tag, begin, ok, fail, watch, body, Guard::After(*seconds))?;
            }
            StmtKind::Monitor { event, body } => {
                let watch = self.place(format!("{tag}.watch"), s.span)?;
                self.guarded_body(&tag, begin, ok, fail, watch, body, Guard::Event(event.clone()))?;
            }
            StmtKind::Try { body, recover } => {
                let b = self.block(body)?;
                let r = self.block(recover)?;
                self.arc(format!("{tag}.run"), vec![begin], vec![b.begin], Guard::Always);
                self.arc(format!("{tag}.ok"), vec![b.ok], vec![ok], Guard::Always);
                self.arc(
                    format!("{tag}.recover"),
                    vec![b.fail],
                    vec![r.begin],
                    Guard::Always,
                );
                self.arc(format!("{tag}.recovered"), vec![r.ok], vec![ok], Guard::Always);
                self.arc(format!("{tag}.fail"), vec![r.fail], vec![fail], Guard::Always);
            }
            StmtKind::Wait { seconds } => {
                self.arc(
                    format!("{tag}.elapsed"),
                    vec![begin],
                    vec![ok],
                    Guard::After(*seconds),
                );
            }
        }
        Ok(Block {
            begin,
            ok,
            fail,
            range: first..self.net.places.len(),
        })
    }

    /// Timeout and monitor: the body runs beside a watch place; the guard on the watch aborts the body.
    #[allow(clippy::too_many_arguments)]
    fn guarded_body(
        &mut self,
        tag: &str,
        begin: PlaceId,
        ok: PlaceId,
        fail: PlaceId,
        watch: PlaceId,
        body: &Stmt,
        guard: Guard,
    ) -> Result<(), MissionError> {
        let b = self.block(body)?;
        self.arc(
            format!("{tag}.arm"),
            vec![begin],
            vec![b.begin, watch],
            Guard::Always,
        );
        self.arc(format!("{tag}.ok"), vec![b.ok, watch], vec![ok], Guard::Always);
        self.arc(
            format!("{tag}.fail"),
            vec![b.fail, watch],
            vec![fail],
            Guard::Always,
        );
        self.transition(
            format!("{tag}.abort"),
            vec![watch],
            vec![fail],
            b.range,
            guard,
            Action::None,
        );
        Ok(())
    }
}

/// Compiles a type-checked mission into its Petri net.
pub fn compile(mission: &Mission, catalogue: &Catalogue) -> Result<PetriNet, MissionError> {
    let mut c = Compiler {
        cat: catalogue,
        net: PetriNet {
            name: mission.name.clone(),
            places: vec![],
            transitions: vec![],
            tasks: vec![],
            start: 0,
            ok: 0,
            fail: 0,
        },
    };
    let b = c.block(&mission.body)?;
    c.net.start = b.begin;
    c.net.ok = b.ok;
    c.net.fail = b.fail;
    Ok(c.net)
}

impl PetriNet {
    /// The net in Graphviz DOT: places as circles, transitions as boxes labelled with their guard,
    /// reset arcs dashed to the first and last place of the range they empty.
    pub fn to_dot(&self) -> String {
        let mut s = format!("digraph \"{}\" {{\n  rankdir=TB;\n", self.name.replace('"', "'"));
        for (i, p) in self.places.iter().enumerate() {
            let extra = if i == self.start { ", style=bold" } else { "" };
            let _ = writeln!(s, "  p{i} [shape=circle, label=\"{}\"{extra}];", p.name);
        }
        for (i, t) in self.transitions.iter().enumerate() {
            let guard = match &t.guard {
                Guard::Always => String::new(),
                Guard::TaskOk(id) => format!("\\n[{} ok]", self.tasks[*id].behaviour),
                Guard::TaskFail(id) => format!("\\n[{} fail]", self.tasks[*id].behaviour),
                Guard::Event(e) => format!("\\n[{e}]"),
                Guard::NotEvent(e) => format!("\\n[not {e}]"),
                Guard::After(sec) => format!("\\n[after {sec} s]"),
            };
            let _ = writeln!(s, "  t{i} [shape=box, label=\"{}{guard}\"];", t.name);
            for p in &t.inputs {
                let _ = writeln!(s, "  p{p} -> t{i};");
            }
            for p in &t.outputs {
                let _ = writeln!(s, "  t{i} -> p{p};");
            }
            if !t.resets.is_empty() {
                let _ = writeln!(
                    s,
                    "  t{i} -> p{} [style=dashed, label=\"reset p{}..p{}\"];",
                    t.resets.start,
                    t.resets.start,
                    t.resets.end - 1
                );
            }
        }
        s.push_str("}\n");
        s
    }
}
