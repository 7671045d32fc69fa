//! The command's exit status, by what went wrong: 0 done, 1 internal failure (a bug, a disk that
//! refused a write), 2 bad usage (clap's own status for bad arguments), 3 bad input data (a file that
//! cannot be read or parsed, a configuration with a wrong key or value, data that give nothing to
//! work on), 141 a closed output pipe (see `main`). `docs/cli.md` documents them.
//!
//! Key decision: the classification is typed. A command marks the errors of reading its inputs with
//! [`InputError`] (attached as `anyhow` context, so the message chain is unchanged but for its own
//! line), and the libraries' own input-error types count without a mark; nothing looks at the text.

use std::fmt;

/// Bad usage (clap exits with it for bad arguments).
pub const USAGE: u8 = 2;
/// Bad input data.
pub const INPUT: u8 = 3;
/// Internal failure.
pub const INTERNAL: u8 = 1;

/// The marker of an error in the input data: what was being read.
#[derive(Debug)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Marks a result's error as bad input data, with what was being read.
pub trait InputContext<T> {
    /// The error, if any, marked as [`InputError`] with `what` as its context line.
    fn input_context<S: Into<String>>(self, what: impl FnOnce() -> S) -> anyhow::Result<T>;
}

impl<T, E: Into<anyhow::Error>> InputContext<T> for Result<T, E> {
    fn input_context<S: Into<String>>(self, what: impl FnOnce() -> S) -> anyhow::Result<T> {
        self.map_err(|e| e.into().context(InputError(what().into())))
    }
}

/// Bad usage found by a command after parsing (a combination of arguments clap cannot express).
#[derive(Debug)]
pub struct UsageError(pub String);

impl fmt::Display for UsageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// The exit status of a failed command.
pub fn code(e: &anyhow::Error) -> u8 {
    if e.downcast_ref::<UsageError>().is_some() {
        return USAGE;
    }
    let input = e.downcast_ref::<InputError>().is_some()
        || e.chain().any(|c| {
            c.is::<mosaic::inputs::InputError>()
                || c.is::<toml::de::Error>()
                || c.is::<nav::ConfigError>()
                || matches!(
                    c.downcast_ref::<mosaic::pipeline::PipelineError>(),
                    Some(mosaic::pipeline::PipelineError::NoImages)
                )
        });
    if input { INPUT } else { INTERNAL }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn input_errors_are_told_apart_from_failures_through_any_context() {
        let read: Result<(), std::io::Error> = Err(std::io::Error::other("line 3: bad field"));
        let marked = read
            .input_context(|| "reading nav.csv")
            .context("navigating DIVE")
            .unwrap_err();
        assert_eq!(code(&marked), INPUT);
        assert_eq!(
            format!("{marked:#}"),
            "navigating DIVE: reading nav.csv: line 3: bad field"
        );
        let toml_err = toml::from_str::<toml::Table>("a = ").unwrap_err();
        assert_eq!(
            code(&anyhow::Error::from(toml_err).context("project.toml")),
            INPUT
        );
        let failure = anyhow::Error::from(std::io::Error::other("disk full")).context("writing mosaic.tif");
        assert_eq!(code(&failure), INTERNAL);
        assert_eq!(
            code(&anyhow::Error::new(UsageError("--x needs --y".into()))),
            USAGE
        );
    }
}
