//! Operator commands (ROV mode, §3.4 Teleoperation): timed JSON lines, one command per line, from a file
//! or stdin, e.g. `{"t": 90, "surge_mps": 0.15}`. A command holds until the next one changes it; a
//! field left out keeps its previous value. Blank lines and lines starting with `#` are skipped.

use serde::{Deserialize, Serialize};
use std::io::BufRead;

/// The control modes of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// ROV: the operator drives every DOF; no mission.
    Teleoperated,
    /// The vehicle holds depth and heading, the operator drives the horizontal plane (Mequinenza).
    SemiAutonomous,
    /// The mission alone drives; operator commands are ignored.
    Autonomous,
}

impl Mode {
    /// The name written in files and the log.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Teleoperated => "teleoperated",
            Mode::SemiAutonomous => "semi_autonomous",
            Mode::Autonomous => "autonomous",
        }
    }

    /// ROV modes accept operator commands.
    pub fn is_rov(self) -> bool {
        !matches!(self, Mode::Autonomous)
    }
}

/// One line of an operator script.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorCommand {
    /// Dive-clock time the command takes effect, s.
    pub t: f64,
    /// Forward speed, m/s.
    pub surge_mps: Option<f64>,
    /// Starboard speed, m/s.
    pub sway_mps: Option<f64>,
    /// Downward speed, m/s; when never given the vehicle's depth behaviour keeps the DOF.
    pub heave_mps: Option<f64>,
    /// Turn rate, degrees per second clockwise; when never given the heading behaviour keeps the DOF.
    pub yaw_rate_dps: Option<f64>,
    /// Switch mode.
    pub mode: Option<Mode>,
    /// The operator ends the teleoperation (the Teleoperation behaviour reports its goal reached).
    #[serde(default)]
    pub end: bool,
}

/// What the operator is asking for at a given time: the accumulated effect of the commands so far.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OperatorState {
    /// Surge, sway, heave (m/s) and yaw rate (rad/s); `None` for a DOF the operator has not touched.
    pub dof: [Option<f64>; 4],
    /// Mode requested.
    pub mode: Option<Mode>,
    /// The operator ended the teleoperation.
    pub ended: bool,
}

/// A bad operator script, naming the file and line.
#[derive(Debug, thiserror::Error)]
pub enum OperatorError {
    /// A line is not a valid command.
    #[error("{file}:{line}: {message}")]
    Line {
        /// The source.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The source could not be read.
    #[error("{file}: {source}")]
    Io {
        /// The source.
        file: String,
        /// The error.
        source: std::io::Error,
    },
}

/// A whole script, sorted by time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OperatorScript {
    commands: Vec<OperatorCommand>,
    next: usize,
    state: OperatorState,
}

impl OperatorScript {
    /// Reads a script; `file` names the source in errors. Times must not decrease.
    pub fn from_reader(mut reader: impl BufRead, file: &str) -> Result<Self, OperatorError> {
        let mut whole = String::new();
        reader
            .read_to_string(&mut whole)
            .map_err(|source| OperatorError::Io {
                file: file.into(),
                source,
            })?;
        let mut commands: Vec<OperatorCommand> = Vec::new();
        for (i, line) in types::text::lines(&whole).enumerate() {
            let text = line.trim();
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            let bad = |message: String| OperatorError::Line {
                file: file.into(),
                line: i + 1,
                message,
            };
            let c: OperatorCommand = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
            let fields = [Some(c.t), c.surge_mps, c.sway_mps, c.heave_mps, c.yaw_rate_dps];
            if fields.iter().flatten().any(|x| !x.is_finite()) {
                return Err(bad("a number is not finite".into()));
            }
            if c.t < 0.0 {
                return Err(bad(format!("time {} is negative", c.t)));
            }
            if let Some(prev) = commands.last()
                && c.t < prev.t
            {
                return Err(bad(format!(
                    "time {} is before the previous command's {}",
                    c.t, prev.t
                )));
            }
            let speeds = [c.surge_mps, c.sway_mps, c.heave_mps].into_iter().flatten();
            if speeds.into_iter().any(|v| v.abs() > 1.0) {
                return Err(bad("speeds must be within ±1 m/s".into()));
            }
            if c.yaw_rate_dps.is_some_and(|r| r.abs() > 60.0) {
                return Err(bad("yaw_rate_dps must be within ±60 °/s".into()));
            }
            commands.push(c);
        }
        Ok(Self {
            commands,
            next: 0,
            state: OperatorState::default(),
        })
    }

    /// The commands.
    pub fn commands(&self) -> &[OperatorCommand] {
        &self.commands
    }

    /// Applies every command up to `now` (times must not go back) and returns the operator's state.
    pub fn advance(&mut self, now: f64) -> OperatorState {
        while let Some(c) = self.commands.get(self.next).filter(|c| c.t <= now) {
            let s = &mut self.state;
            for (k, v) in [
                c.surge_mps,
                c.sway_mps,
                c.heave_mps,
                c.yaw_rate_dps.map(f64::to_radians),
            ]
            .into_iter()
            .enumerate()
            {
                if v.is_some() {
                    s.dof[k] = v;
                }
            }
            if c.mode.is_some() {
                s.mode = c.mode;
            }
            s.ended |= c.end;
            self.next += 1;
        }
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_accumulate_and_hold() {
        let src = "# lawnmower\n{\"t\": 1, \"surge_mps\": 0.2}\n\n{\"t\": 5, \"sway_mps\": 0.1, \"surge_mps\": 0}\n{\"t\": 9, \"end\": true}\n";
        let mut s = OperatorScript::from_reader(src.as_bytes(), "x.jsonl").unwrap();
        assert_eq!(s.advance(0.5).dof, [None; 4]);
        assert_eq!(s.advance(2.0).dof, [Some(0.2), None, None, None]);
        let st = s.advance(6.0);
        assert_eq!(st.dof, [Some(0.0), Some(0.1), None, None]);
        assert!(!st.ended);
        assert!(s.advance(9.0).ended);
    }

    #[test]
    fn a_bad_line_is_named() {
        let src = "{\"t\": 1, \"surge_mps\": 0.2}\n{\"t\": 0.5}\n";
        let e = OperatorScript::from_reader(src.as_bytes(), "x.jsonl")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.jsonl:2:"), "{e}");
        let e = OperatorScript::from_reader("{\"t\": 1, \"warp\": 9}".as_bytes(), "y")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("y:1:") && e.contains("warp"), "{e}");
    }

    #[test]
    fn cr_and_crlf_scripts_read_like_lf_ones() {
        let lf = "{\"t\": 1, \"surge_mps\": 0.2}\n# note\n{\"t\": 0.5}\n";
        for ending in ["\r", "\r\n"] {
            let e = OperatorScript::from_reader(lf.replace('\n', ending).as_bytes(), "x.jsonl")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("x.jsonl:3:"), "{ending:?}: {e}");
        }
        let good = "{\"t\": 1, \"surge_mps\": 0.2}\r{\"t\": 9, \"end\": true}\r";
        let mut s = OperatorScript::from_reader(good.as_bytes(), "x.jsonl").unwrap();
        assert_eq!(s.advance(2.0).dof, [Some(0.2), None, None, None]);
        assert!(s.advance(9.0).ended);
    }
}
