//! Reachability analysis: explores every marking the net can reach, treating each guard as something
//! the environment may or may not grant (events can come or not, timers can expire), and proves that the
//! net is 1-safe and that no reachable marking is dead except the two ends (mission ok, mission failed).

use crate::MissionError;
use crate::net::{PetriNet, PlaceId};
use std::collections::{HashSet, VecDeque};

/// What the analysis proved.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    /// Reachable markings.
    pub markings: usize,
    /// Whether the mission can end ok (false: it can only end by failing, e.g. it runs until an alarm).
    pub ok_reachable: bool,
    /// Whether the mission can end failed.
    pub fail_reachable: bool,
}

/// Why a net is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    /// Firing `transition` would put a second token in `place`.
    #[error("the net is not 1-safe: transition {transition} puts a second token in place {place}")]
    NotSafe {
        /// Transition index.
        transition: usize,
        /// Place index.
        place: PlaceId,
    },
    /// A reachable marking, not an end, where nothing can fire.
    #[error("the mission can deadlock with tokens in places {marked:?}")]
    Deadlock {
        /// The marked places.
        marked: Vec<PlaceId>,
    },
    /// More markings than the limit.
    #[error("the mission has more than {0} reachable markings; split it")]
    TooLarge(usize),
}

impl AnalysisError {
    /// Locates the error in the mission source: the statement of the innermost stuck place.
    pub fn into_mission_error(self, net: &PetriNet) -> MissionError {
        match &self {
            AnalysisError::NotSafe { place, .. } => {
                MissionError::at(net.places[*place].span, self.to_string())
            }
            AnalysisError::Deadlock { marked } => {
                let names: Vec<String> = marked
                    .iter()
                    .map(|&p| {
                        let pl = &net.places[p];
                        format!("{} ({}:{})", pl.name, pl.span.line, pl.span.column)
                    })
                    .collect();
                let at = marked
                    .iter()
                    .map(|&p| net.places[p].span)
                    .max_by_key(|s| (s.line, s.column));
                let hint = marked
                    .iter()
                    .find_map(|&p| net.tasks.iter().find(|t| t.running == p))
                    .map(|t| {
                        format!(
                            "; `{}` never ends by itself: run it in `parallel any` or under `timeout`",
                            t.behaviour
                        )
                    })
                    .unwrap_or_default();
                MissionError::at(
                    at.unwrap_or_default(),
                    format!(
                        "the mission can deadlock: stuck with tokens in {}{hint}",
                        names.join(", ")
                    ),
                )
            }
            AnalysisError::TooLarge(_) => MissionError::at(net.places[net.start].span, self.to_string()),
        }
    }
}

type Marking = Vec<u64>;

fn has(m: &Marking, p: PlaceId) -> bool {
    m[p / 64] >> (p % 64) & 1 == 1
}
fn set(m: &mut Marking, p: PlaceId, on: bool) {
    if on {
        m[p / 64] |= 1 << (p % 64);
    } else {
        m[p / 64] &= !(1 << (p % 64));
    }
}

/// Explores the reachable markings (at most `limit`).
pub fn analyse(net: &PetriNet, limit: usize) -> Result<Analysis, AnalysisError> {
    let words = net.places.len().div_ceil(64);
    let mut start = vec![0u64; words];
    set(&mut start, net.start, true);
    let mut seen: HashSet<Marking> = HashSet::from([start.clone()]);
    let mut queue = VecDeque::from([start]);
    let (mut ok_reachable, mut fail_reachable) = (false, false);
    let only = |m: &Marking, p: PlaceId| {
        let mut e = vec![0u64; words];
        set(&mut e, p, true);
        *m == e
    };
    while let Some(m) = queue.pop_front() {
        if only(&m, net.ok) {
            ok_reachable = true;
            continue;
        }
        if only(&m, net.fail) {
            fail_reachable = true;
            continue;
        }
        let mut any = false;
        for (ti, t) in net.transitions.iter().enumerate() {
            if !t.inputs.iter().all(|&p| has(&m, p)) {
                continue;
            }
            any = true;
            let mut next = m.clone();
            for &p in &t.inputs {
                set(&mut next, p, false);
            }
            for p in t.resets.clone() {
                set(&mut next, p, false);
            }
            for &p in &t.outputs {
                if has(&next, p) {
                    return Err(AnalysisError::NotSafe {
                        transition: ti,
                        place: p,
                    });
                }
                set(&mut next, p, true);
            }
            if seen.insert(next.clone()) {
                if seen.len() > limit {
                    return Err(AnalysisError::TooLarge(limit));
                }
                queue.push_back(next);
            }
        }
        if !any {
            let marked = (0..net.places.len()).filter(|&p| has(&m, p)).collect();
            return Err(AnalysisError::Deadlock { marked });
        }
    }
    Ok(Analysis {
        markings: seen.len(),
        ok_reachable,
        fail_reachable,
    })
}
