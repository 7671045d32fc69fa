//! The Architecture Abstraction Layer (§3.5) of this vehicle: the MCS's actions (start / stop a task)
//! become enabled / disabled behaviours with their priority; the behaviours' outcomes become
//! [`mission::TaskEvent`]s; the perception and the supervisor answer the mission's conditions.

use crate::behaviours::{Behaviour, ParamError, Params, build};
use mission::{Aal, Task, TaskEvent, TaskId};

/// One behaviour instance, enabled or not.
#[derive(Debug)]
pub struct Slot {
    /// Name for the log, e.g. `KeepDepth#2`.
    pub label: String,
    /// The mission task it runs, if any.
    pub task: Option<TaskId>,
    /// Priority in the coordinator (higher wins).
    pub priority: u8,
    /// Enabled: it runs and takes part in the coordination.
    pub enabled: bool,
    /// The behaviour.
    pub behaviour: Box<dyn Behaviour>,
}

/// The behaviours of the vehicle, as the MCS and the supervisor manage them.
#[derive(Debug, Default)]
pub struct BehaviourSet {
    /// The slots.
    pub slots: Vec<Slot>,
}

impl BehaviourSet {
    /// Adds an enabled behaviour and returns its index.
    pub fn enable(
        &mut self,
        label: String,
        task: Option<TaskId>,
        priority: u8,
        behaviour: Box<dyn Behaviour>,
    ) -> usize {
        self.slots.push(Slot {
            label,
            task,
            priority,
            enabled: true,
            behaviour,
        });
        self.slots.len() - 1
    }

    /// Disables (and drops) the behaviours of a task.
    pub fn disable_task(&mut self, task: TaskId) {
        self.slots.retain(|s| s.task != Some(task));
    }

    /// Drops every behaviour.
    pub fn clear(&mut self) {
        self.slots.clear();
    }

    /// Reconfigures a running behaviour in place (its state and priority are kept).
    pub fn reconfigure(&mut self, index: usize, params: &Params) -> Result<(), ParamError> {
        match self.slots.get_mut(index) {
            Some(s) => s.behaviour.reconfigure(params),
            None => Err(ParamError {
                behaviour: "?",
                param: format!("slot {index}"),
                message: "no such behaviour".into(),
            }),
        }
    }

    /// Labels of the enabled behaviours.
    pub fn active(&self) -> Vec<String> {
        self.slots
            .iter()
            .filter(|s| s.enabled)
            .map(|s| s.label.clone())
            .collect()
    }
}

/// The AAL: behaviours, pending outcomes and the conditions of this cycle.
#[derive(Debug, Default)]
pub struct VehicleAal {
    /// The behaviours.
    pub behaviours: BehaviourSet,
    /// Outcomes not yet given to the executor.
    pub pending: Vec<TaskEvent>,
    /// Conditions true this cycle (`leak`, `bottom_lost`, …).
    pub conditions: Vec<&'static str>,
    /// What happened (for the timeline).
    pub events: Vec<String>,
}

impl Aal for VehicleAal {
    fn start_task(&mut self, task: &Task) {
        let label = format!("{}#{}", task.behaviour, task.id);
        match build(&task.behaviour, &task.params) {
            Ok((b, priority)) => {
                self.behaviours.enable(label.clone(), Some(task.id), priority, b);
                self.events.push(format!("start {label}"));
            }
            Err(e) => {
                self.events.push(format!("cannot start {label}: {e}"));
                self.pending.push(TaskEvent::Fail(task.id));
            }
        }
    }

    fn stop_task(&mut self, task: &Task) {
        self.behaviours.disable_task(task.id);
        self.events.push(format!("stop {}#{}", task.behaviour, task.id));
    }

    fn condition(&self, name: &str) -> bool {
        self.conditions.contains(&name)
    }
}
