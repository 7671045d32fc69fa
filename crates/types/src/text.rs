//! Lines of user text files, whatever their line endings.
//!
//! `str::lines` and `BufRead::lines` end a line at LF only; a file written with CR alone (old Mac tools,
//! some loggers) would read as one line and be rejected whole. Every text file a user hands us is split
//! here instead.

/// The lines of `text`, each without its ending; a line ends at LF, CRLF or a lone CR. A final line
/// without an ending is kept; an ending at the very end adds no empty line (as `str::lines`).
pub fn lines(text: &str) -> impl Iterator<Item = &str> {
    let mut rest = text;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let Some(end) = rest.find(['\n', '\r']) else {
            return Some(std::mem::take(&mut rest));
        };
        let line = &rest[..end];
        let width = if rest[end..].starts_with("\r\n") { 2 } else { 1 };
        rest = &rest[end + width..];
        Some(line)
    })
}

#[cfg(test)]
mod tests {
    use super::lines;

    #[test]
    fn lf_crlf_and_lone_cr_split_alike() {
        let want = ["a", "", "b c", "d"];
        for text in [
            "a\n\nb c\nd",
            "a\r\n\r\nb c\r\nd\r\n",
            "a\r\rb c\rd\r",
            "a\r\n\rb c\nd",
        ] {
            assert_eq!(lines(text).collect::<Vec<_>>(), want, "{text:?}");
        }
        assert_eq!(lines("").count(), 0);
        assert_eq!(lines("\n").collect::<Vec<_>>(), [""]);
    }
}
