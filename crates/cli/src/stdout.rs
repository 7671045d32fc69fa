//! Standard output that reports its write errors instead of panicking.
//!
//! `println!` panics when standard output is a closed pipe (`inspecsub log info D | head -1`) or a full
//! disk (`> /dev/full`). The command's output goes through [`out!`] instead, which hands the failure back
//! as a [`StdoutError`]; `main` ends quietly on a closed pipe and names the error otherwise.

use std::io::{self, Write};

/// Writing to standard output failed.
#[derive(Debug, thiserror::Error)]
#[error("writing to standard output")]
pub struct StdoutError(#[source] pub io::Error);

impl StdoutError {
    /// The reader of a pipe went away: the user asked for no more output, so there is nothing to report.
    pub fn is_closed_pipe(&self) -> bool {
        self.0.kind() == io::ErrorKind::BrokenPipe
    }
}

/// Writes `text` to standard output and flushes it, so that a failure shows here and not at exit.
pub fn write(text: std::fmt::Arguments<'_>) -> Result<(), StdoutError> {
    let mut out = io::stdout().lock();
    out.write_fmt(text)
        .and_then(|()| out.flush())
        .map_err(StdoutError)
}

/// `println!` that returns `Result<(), StdoutError>`.
macro_rules! out {
    () => {
        $crate::stdout::write(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::stdout::write(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` that returns `Result<(), StdoutError>`.
macro_rules! out_raw {
    ($($arg:tt)*) => {
        $crate::stdout::write(format_args!($($arg)*))
    };
}

pub(crate) use {out, out_raw};
