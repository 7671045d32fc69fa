//! Type check: behaviours exist, parameters exist, have the right type and range, required ones are
//! present, events are known.

use crate::MissionError;
use crate::ast::{Mission, Stmt, StmtKind, Value};
use crate::catalogue::{Catalogue, ParamKind};

/// Checks `mission` against `catalogue`; the first problem is returned with its line:column.
pub fn check(mission: &Mission, catalogue: &Catalogue) -> Result<(), MissionError> {
    stmt(&mission.body, catalogue)
}

fn event(name: &str, s: &Stmt, cat: &Catalogue) -> Result<(), MissionError> {
    if cat.has_event(name) {
        Ok(())
    } else {
        let known: Vec<_> = cat.events.iter().map(|(e, _)| *e).collect();
        Err(MissionError::at(
            s.span,
            format!("unknown event `{name}`; known events: {}", known.join(", ")),
        ))
    }
}

fn stmt(s: &Stmt, cat: &Catalogue) -> Result<(), MissionError> {
    match &s.kind {
        StmtKind::Task { behaviour, params } => {
            let Some(spec) = cat.behaviour(behaviour) else {
                let known: Vec<_> = cat.behaviours.iter().map(|b| b.name).collect();
                return Err(MissionError::at(
                    s.span,
                    format!(
                        "unknown behaviour `{behaviour}`; known behaviours: {}",
                        known.join(", ")
                    ),
                ));
            };
            for (i, p) in params.iter().enumerate() {
                if params[..i].iter().any(|q| q.name == p.name) {
                    return Err(MissionError::at(
                        p.span,
                        format!("parameter `{}` given twice", p.name),
                    ));
                }
                let Some(ps) = spec.params.iter().find(|q| q.name == p.name) else {
                    let known: Vec<_> = spec.params.iter().map(|q| q.name).collect();
                    return Err(MissionError::at(
                        p.span,
                        format!(
                            "`{behaviour}` has no parameter `{}`; its parameters: {}",
                            p.name,
                            known.join(", ")
                        ),
                    ));
                };
                let ok = match (&ps.kind, &p.value) {
                    (ParamKind::Number { min, max, unit }, Value::Number(v)) => {
                        if v < min || v > max {
                            return Err(MissionError::at(
                                p.span,
                                format!("`{}` = {v} is out of range [{min}, {max}] {unit}", p.name),
                            ));
                        }
                        true
                    }
                    (ParamKind::Bool, Value::Bool(_)) => true,
                    (ParamKind::Points2, Value::List(points)) => {
                        !points.is_empty()
                            && points.iter().all(|pt| {
                                matches!(pt, Value::List(xy) if xy.len() == 2
                                    && xy.iter().all(|c| matches!(c, Value::Number(_))))
                            })
                    }
                    _ => false,
                };
                if !ok {
                    let want = match ps.kind {
                        ParamKind::Number { unit, .. } => format!("a number in {unit}"),
                        ParamKind::Bool => "true or false".into(),
                        ParamKind::Points2 => "a non-empty list of [x, y] points".into(),
                    };
                    return Err(MissionError::at(p.span, format!("`{}` must be {want}", p.name)));
                }
            }
            if let Some(missing) = spec
                .params
                .iter()
                .find(|q| q.default.is_none() && !params.iter().any(|p| p.name == q.name))
            {
                return Err(MissionError::at(
                    s.span,
                    format!(
                        "`{behaviour}` needs parameter `{}` ({})",
                        missing.name, missing.doc
                    ),
                ));
            }
            Ok(())
        }
        StmtKind::Sequence(v) | StmtKind::Parallel { branches: v, .. } => {
            v.iter().try_for_each(|x| stmt(x, cat))
        }
        StmtKind::If {
            event: e,
            then,
            otherwise,
        } => {
            event(e, s, cat)?;
            stmt(then, cat)?;
            stmt(otherwise, cat)
        }
        StmtKind::While { event: e, body } | StmtKind::Monitor { event: e, body } => {
            event(e, s, cat)?;
            stmt(body, cat)
        }
        StmtKind::Repeat { body, .. } | StmtKind::Timeout { body, .. } => stmt(body, cat),
        StmtKind::Try { body, recover } => {
            stmt(body, cat)?;
            stmt(recover, cat)
        }
        StmtKind::Wait { .. } => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use crate::{Catalogue, check, parse};

    fn err(src: &str) -> String {
        let m = parse(src).unwrap();
        check(&m, &Catalogue::ictineu()).unwrap_err().to_string()
    }

    #[test]
    fn unknown_behaviour_and_bad_parameters_are_located() {
        assert!(
            err("mission \"m\" {\n  Hover(depth_m = 2)\n}").starts_with("2:3: unknown behaviour `Hover`")
        );
        assert!(
            err("mission \"m\" {\n KeepDepth(depth_m = -3)\n}")
                .starts_with("2:12: `depth_m` = -3 is out of range")
        );
        assert!(err("mission \"m\" { KeepDepth(depth = 3) }").contains("has no parameter `depth`"));
        assert!(err("mission \"m\" { KeepDepth() }").contains("needs parameter `depth_m`"));
        assert!(err("mission \"m\" { StartCamera(enable = 3) }").contains("must be true or false"));
        assert!(err("mission \"m\" { BottomInspection(waypoints = [[1, 2, 3]]) }").contains("[x, y] points"));
        assert!(err("mission \"m\" { monitor flood { wait 1 } }").contains("unknown event `flood`"));
    }
}
