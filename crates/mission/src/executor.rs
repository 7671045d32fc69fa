//! The executor: keeps the marking, fires enabled transitions when events arrive or time passes, and
//! sends the transitions' actions to the control architecture through the [`Aal`].

use crate::net::{Action, Guard, PetriNet, Task, TaskId};

/// The Architecture Abstraction Layer (§3.5): adapts the MCS's actions and events to one control
/// architecture. The control crate implements it for the vehicle.
pub trait Aal {
    /// Enable the task's behaviour with its parameters.
    fn start_task(&mut self, task: &Task);
    /// Disable the task's behaviour.
    fn stop_task(&mut self, task: &Task);
    /// Whether the vehicle currently reports the event / condition `name` (e.g. `leak`).
    fn condition(&self, name: &str) -> bool;
}

/// An outcome reported by a running behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskEvent {
    /// The task reached its goal.
    Ok(TaskId),
    /// The task failed.
    Fail(TaskId),
}

/// Where the mission stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionState {
    /// Still running.
    Running,
    /// Ended ok.
    Succeeded,
    /// Ended failed.
    Failed,
}

/// A run-time fault of the executor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExecutorError {
    /// Transitions keep firing without time passing (e.g. `while c { }` with `c` true).
    #[error("mission livelock: more than {0} transitions fired in one step (an empty loop?)")]
    Livelock(usize),
}

/// Runs a [`PetriNet`].
#[derive(Debug, Clone)]
pub struct Executor {
    net: PetriNet,
    /// When each place was marked, or `None`.
    marked: Vec<Option<f64>>,
    /// Task whose running place this is.
    running_task: Vec<Option<TaskId>>,
    started: bool,
}

const MAX_FIRINGS_PER_STEP: usize = 100_000;

impl Executor {
    /// An executor with the start place marked; nothing fires until the first [`Executor::step`].
    pub fn new(net: PetriNet) -> Self {
        let mut running_task = vec![None; net.places.len()];
        for t in &net.tasks {
            running_task[t.running] = Some(t.id);
        }
        let marked = vec![None; net.places.len()];
        Self {
            net,
            marked,
            running_task,
            started: false,
        }
    }

    /// The net being run.
    pub fn net(&self) -> &PetriNet {
        &self.net
    }

    /// The tasks currently running.
    pub fn running_tasks(&self) -> impl Iterator<Item = &Task> {
        self.net.tasks.iter().filter(|t| self.marked[t.running].is_some())
    }

    /// The mission's state.
    pub fn state(&self) -> MissionState {
        if self.marked[self.net.ok].is_some() {
            MissionState::Succeeded
        } else if self.marked[self.net.fail].is_some() {
            MissionState::Failed
        } else {
            MissionState::Running
        }
    }

    /// Advances to time `now` (s) with the task outcomes reported since the last step: fires every
    /// enabled transition, in net order, until none is enabled.
    pub fn step(
        &mut self,
        now: f64,
        events: &[TaskEvent],
        aal: &mut dyn Aal,
    ) -> Result<MissionState, ExecutorError> {
        if !self.started {
            self.started = true;
            self.marked[self.net.start] = Some(now);
        }
        let mut pending: Vec<TaskEvent> = events.to_vec();
        let mut firings = 0;
        loop {
            let mut fired = false;
            for ti in 0..self.net.transitions.len() {
                let t = &self.net.transitions[ti];
                if !t.inputs.iter().all(|&p| self.marked[p].is_some()) {
                    continue;
                }
                let enabled = match &t.guard {
                    Guard::Always => true,
                    Guard::TaskOk(id) => take(&mut pending, TaskEvent::Ok(*id)),
                    Guard::TaskFail(id) => take(&mut pending, TaskEvent::Fail(*id)),
                    Guard::Event(e) => aal.condition(e),
                    Guard::NotEvent(e) => !aal.condition(e),
                    Guard::After(sec) => self.marked[t.inputs[0]].is_some_and(|since| now - since >= *sec),
                };
                if !enabled {
                    continue;
                }
                firings += 1;
                if firings > MAX_FIRINGS_PER_STEP {
                    return Err(ExecutorError::Livelock(MAX_FIRINGS_PER_STEP));
                }
                fired = true;
                let t = t.clone();
                for &p in &t.inputs {
                    self.marked[p] = None;
                }
                for p in t.resets.clone() {
                    if self.marked[p].take().is_some()
                        && let Some(id) = self.running_task[p]
                    {
                        aal.stop_task(&self.net.tasks[id]);
                    }
                }
                for &p in &t.outputs {
                    self.marked[p] = Some(now);
                }
                match t.action {
                    Action::None => {}
                    Action::Start(id) => aal.start_task(&self.net.tasks[id]),
                    Action::Stop(id) => aal.stop_task(&self.net.tasks[id]),
                }
            }
            if !fired {
                return Ok(self.state());
            }
        }
    }
}

/// Removes `e` from `pending` if present.
fn take(pending: &mut Vec<TaskEvent>, e: TaskEvent) -> bool {
    match pending.iter().position(|&x| x == e) {
        Some(i) => {
            pending.swap_remove(i);
            true
        }
        None => false,
    }
}
