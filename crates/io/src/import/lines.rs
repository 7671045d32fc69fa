//! Lines of a capture, read with a bound on their length.
//!
//! A capture of a serial port can hold anything: binary garbage, a device that never sends a newline.
//! `BufRead::read_line` would grow its buffer without limit on such input, so this reader keeps at most
//! `max_bytes` of a line and skips the rest of an over-long line up to its newline, reporting its length.

use std::io::{self, BufRead};

/// The longest line kept, in bytes: far above any real sentence, far below what hurts memory.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// One line of the input, without its `\n` or `\r\n`.
#[derive(Debug, PartialEq)]
pub(crate) enum RawLine<'a> {
    /// A line of valid UTF-8.
    Text(&'a str),
    /// A line with bytes that are not UTF-8.
    NonUtf8,
    /// A line over the bound; it held this many bytes and was skipped.
    TooLong(u64),
}

/// Reads [`RawLine`]s with their 1-based line numbers.
pub(crate) struct BoundedLines<R> {
    inner: R,
    buf: Vec<u8>,
    max_bytes: usize,
    line_no: u64,
}

impl<R: BufRead> BoundedLines<R> {
    pub(crate) fn new(inner: R, max_bytes: usize) -> Self {
        Self {
            inner,
            buf: Vec::new(),
            max_bytes,
            line_no: 0,
        }
    }

    /// The next line, or `None` at the end of the input.
    pub(crate) fn next_line(&mut self) -> io::Result<Option<(u64, RawLine<'_>)>> {
        self.buf.clear();
        let mut len: u64 = 0;
        let mut too_long = false;
        let mut saw_bytes = false;
        loop {
            let chunk = match self.inner.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if chunk.is_empty() {
                if !saw_bytes {
                    return Ok(None);
                }
                break;
            }
            saw_bytes = true;
            let newline = chunk.iter().position(|&b| b == b'\n');
            let part = &chunk[..newline.unwrap_or(chunk.len())];
            len += part.len() as u64;
            if !too_long {
                if self.buf.len() + part.len() > self.max_bytes {
                    too_long = true;
                    self.buf.clear();
                    self.buf.shrink_to(self.max_bytes);
                } else {
                    self.buf.extend_from_slice(part);
                }
            }
            let consumed = newline.map_or(chunk.len(), |i| i + 1);
            self.inner.consume(consumed);
            if newline.is_some() {
                break;
            }
        }
        self.line_no += 1;
        if too_long {
            return Ok(Some((self.line_no, RawLine::TooLong(len))));
        }
        if self.buf.last() == Some(&b'\r') {
            self.buf.pop();
        }
        let line = match std::str::from_utf8(&self.buf) {
            Ok(s) => RawLine::Text(s),
            Err(_) => RawLine::NonUtf8,
        };
        Ok(Some((self.line_no, line)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn collect(bytes: &[u8], max: usize) -> Vec<(u64, String)> {
        // A tiny buffer makes lines straddle many fill_buf calls.
        let mut r = BoundedLines::new(io::BufReader::with_capacity(3, bytes), max);
        let mut out = Vec::new();
        while let Some((n, l)) = r.next_line().unwrap() {
            out.push((n, format!("{l:?}")));
        }
        out
    }

    #[test]
    fn splits_lines_strips_cr_and_keeps_a_last_line_without_newline() {
        let got = collect(b"ab\r\ncd\n\nef", 100);
        let want: Vec<(u64, String)> = [
            (1, "Text(\"ab\")"),
            (2, "Text(\"cd\")"),
            (3, "Text(\"\")"),
            (4, "Text(\"ef\")"),
        ]
        .iter()
        .map(|(n, s)| (*n, s.to_string()))
        .collect();
        assert_eq!(got, want);
    }

    #[test]
    fn an_over_long_line_is_skipped_with_its_length_and_the_next_line_survives() {
        let mut input = vec![b'x'; 50];
        input.extend_from_slice(b"\nok\n\xff\xfe\n");
        let got = collect(&input, 10);
        assert_eq!(got[0], (1, "TooLong(50)".to_string()));
        assert_eq!(got[1], (2, "Text(\"ok\")".to_string()));
        assert_eq!(got[2], (3, "NonUtf8".to_string()));
    }
}
