//! Teleoperation: the operator's commands in ROV mode.

use super::{Behaviour, Context, Output, ParamError, Params, Request, Status};

/// Teleoperation: the operator's commands, only in ROV mode. DOFs the operator has never touched are
/// left to the other behaviours (semi-autonomous mode: KeepDepth and KeepHeading hold them).
#[derive(Debug, Clone, Default)]
pub struct Teleoperation;

impl Behaviour for Teleoperation {
    fn name(&self) -> &'static str {
        "Teleoperation"
    }
    fn step(&mut self, ctx: &Context) -> Output {
        if !ctx.mode.is_rov() {
            return Output::new(
                [None; 4],
                Status::Failed("teleoperation needs a ROV mode (vehicle is autonomous)".into()),
            );
        }
        let op = ctx.operator;
        let proposal = op.dof.map(|d| {
            d.map(|value| Request {
                value,
                activation: 1.0,
            })
        });
        Output::new(proposal, if op.ended { Status::Done } else { Status::Running })
    }
    fn reconfigure(&mut self, _: &Params) -> Result<(), ParamError> {
        Ok(())
    }
}
