//! Reading a behaviour's named parameters, with the behaviour's name in every error.

use super::ParamError;
use super::Params;
use mission::Value;

/// Reads parameters with their behaviour's name for errors.
pub(super) struct Reader<'a> {
    pub(super) behaviour: &'static str,
    pub(super) params: &'a Params,
}

impl Reader<'_> {
    pub(super) fn get(&self, name: &str) -> Option<&Value> {
        self.params.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }
    pub(super) fn err(&self, name: &str, message: &str) -> ParamError {
        ParamError {
            behaviour: self.behaviour,
            param: name.into(),
            message: message.into(),
        }
    }
    pub(super) fn number(&self, name: &str, slot: &mut f64) -> Result<(), ParamError> {
        match self.get(name) {
            None => Ok(()),
            Some(Value::Number(x)) if x.is_finite() => {
                *slot = *x;
                Ok(())
            }
            Some(_) => Err(self.err(name, "expected a finite number")),
        }
    }
    pub(super) fn positive(&self, name: &str, slot: &mut f64) -> Result<(), ParamError> {
        let mut v = *slot;
        self.number(name, &mut v)?;
        if v.is_nan() || v <= 0.0 {
            return Err(self.err(name, "must be positive"));
        }
        *slot = v;
        Ok(())
    }
    pub(super) fn required(&self, name: &str, slot: &mut f64) -> Result<(), ParamError> {
        if self.get(name).is_none() {
            return Err(self.err(name, "required"));
        }
        self.number(name, slot)
    }
    pub(super) fn flag(&self, name: &str, slot: &mut bool) -> Result<(), ParamError> {
        match self.get(name) {
            None => Ok(()),
            Some(Value::Bool(b)) => {
                *slot = *b;
                Ok(())
            }
            Some(_) => Err(self.err(name, "expected true or false")),
        }
    }
}
