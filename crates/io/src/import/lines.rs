//! Lines of a capture, read with a bound on their length.
//!
//! A capture of a serial port can hold anything: binary garbage, a device that never sends a newline.
//! `BufRead::read_line` would grow its buffer without limit on such input, so this reader keeps at most
//! `max_bytes` of a line and skips the rest of an over-long line up to its newline, reporting its length.

use std::io::{self, BufRead};

/// The longest line kept, in bytes: far above any real sentence, far below what hurts memory.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// One line of the input, without its `\n`, `\r\n` or lone `\r`.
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
    /// The last line ended in `\r`: a `\n` right after it belongs to that line end (CRLF).
    after_cr: bool,
}

impl<R: BufRead> BoundedLines<R> {
    pub(crate) fn new(inner: R, max_bytes: usize) -> Self {
        Self {
            inner,
            buf: Vec::new(),
            max_bytes,
            line_no: 0,
            after_cr: false,
        }
    }

    /// The next line, or `None` at the end of the input. A line ends at LF, CRLF or a lone CR: some
    /// loggers and old Mac tools write CR alone, and reading such a capture as one line would lose it
    /// whole.
    pub(crate) fn next_line(&mut self) -> io::Result<Option<(u64, RawLine<'_>)>> {
        self.buf.clear();
        if std::mem::take(&mut self.after_cr) {
            let chunk = loop {
                match self.inner.fill_buf() {
                    Ok(c) => break c,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(e) => return Err(e),
                }
            };
            if chunk.first() == Some(&b'\n') {
                self.inner.consume(1);
            }
        }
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
            let newline = chunk.iter().position(|&b| b == b'\n' || b == b'\r');
            self.after_cr = newline.is_some_and(|i| chunk[i] == b'\r');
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
    fn a_lone_cr_ends_a_line_like_lf_and_crlf() {
        let lf = collect(b"ab\ncd\n\nef\n", 100);
        assert_eq!(collect(b"ab\rcd\r\ref\r", 100), lf);
        assert_eq!(collect(b"ab\r\ncd\r\n\r\nef\r\n", 100), lf);
        assert_eq!(collect(b"ab\rcd\n\r\nef", 100), lf);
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
