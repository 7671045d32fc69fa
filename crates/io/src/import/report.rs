//! What an import did with each line: one summary per file, counted by kind, never silent.

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use super::Format;

/// How many line numbers (with what was wrong) a summary keeps for each kind of issue.
pub const FIRST_LINES_KEPT: usize = 5;

/// A kind of thing that went wrong, or that the import decided, on a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Issue {
    /// The checksum does not match the sentence.
    BadChecksum,
    /// The sentence has no `*hh` checksum.
    MissingChecksum,
    /// A sentence type this importer does not read.
    UnsupportedSentence,
    /// A field the message needs is empty or absent.
    MissingField,
    /// The line does not follow the format.
    Malformed,
    /// Bytes that are not UTF-8.
    NonUtf8,
    /// A line over the length bound ([`super::lines::MAX_LINE_BYTES`]).
    LineTooLong,
    /// A NaN or infinite number.
    NonFinite,
    /// The first word is neither the sentence nor a host time.
    BadHostTime,
    /// No host time and no time in or before the sentence.
    NoTime,
    /// A time of day without any date to put it on (no RMC/ZDA, no `--date`).
    NoDate,
    /// Note: a sentence type that is understood but carries nothing this import keeps.
    Ignored,
    /// Note: a comment (`#`) or blank line.
    Comment,
    /// Note: the device says it has no fix / no bottom lock; kept or skipped as documented.
    NoFix,
    /// Note: the accuracy was not in the data and was derived or assumed (documented per format).
    AssumedAccuracy,
    /// Note: the height is not on the ellipsoid or is unknown.
    HeightNotEllipsoidal,
    /// Note: a date that disagrees with the first date of the file.
    DateDisagrees,
    /// Note: the file has no date of its own; the date of another file of the import is used.
    DateAssumed,
    /// Note: a value the importer deliberately did not apply (e.g. a DPT offset to the water line).
    NotApplied,
}

impl Issue {
    /// True for problems with the input; false for notes about choices the importer made.
    pub fn is_error(self) -> bool {
        !matches!(
            self,
            Issue::Ignored
                | Issue::Comment
                | Issue::NoFix
                | Issue::AssumedAccuracy
                | Issue::HeightNotEllipsoidal
                | Issue::DateDisagrees
                | Issue::DateAssumed
                | Issue::NotApplied
        )
    }

    /// A short human name.
    pub fn name(self) -> &'static str {
        match self {
            Issue::BadChecksum => "bad checksum",
            Issue::MissingChecksum => "no checksum",
            Issue::UnsupportedSentence => "unknown sentence",
            Issue::MissingField => "missing field",
            Issue::Malformed => "malformed",
            Issue::NonUtf8 => "non-UTF-8 bytes",
            Issue::LineTooLong => "line over 1 MiB",
            Issue::NonFinite => "NaN/infinite value",
            Issue::BadHostTime => "bad host time",
            Issue::NoTime => "no time",
            Issue::NoDate => "no date",
            Issue::Ignored => "ignored sentence",
            Issue::Comment => "comment/blank line",
            Issue::NoFix => "no fix / no lock",
            Issue::AssumedAccuracy => "accuracy derived",
            Issue::HeightNotEllipsoidal => "height not ellipsoidal",
            Issue::DateDisagrees => "date disagrees",
            Issue::DateAssumed => "date from another file",
            Issue::NotApplied => "value not applied",
        }
    }
}

/// How often one [`Issue`] happened in a file, with the first few lines and what was wrong there.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IssueCount {
    /// Number of lines (or records) with the issue.
    pub count: u64,
    /// The first [`FIRST_LINES_KEPT`] line numbers (1-based) and a detail for each.
    pub first: Vec<(u64, String)>,
}

/// The summary of one imported file.
#[derive(Debug, Clone, PartialEq)]
pub struct FileReport {
    /// The file.
    pub path: PathBuf,
    /// Its format.
    pub format: Format,
    /// Lines read (including bad ones).
    pub lines: u64,
    /// Messages imported, per channel.
    pub messages: BTreeMap<&'static str, u64>,
    /// Issues, by kind.
    pub issues: BTreeMap<Issue, IssueCount>,
    /// Sentence types counted as [`Issue::UnsupportedSentence`] or [`Issue::Ignored`], with their counts.
    pub sentence_types: BTreeMap<String, u64>,
}

impl FileReport {
    pub(crate) fn new(path: PathBuf, format: Format) -> Self {
        Self {
            path,
            format,
            lines: 0,
            messages: BTreeMap::new(),
            issues: BTreeMap::new(),
            sentence_types: BTreeMap::new(),
        }
    }

    /// Counts one occurrence of `issue` on `line`.
    pub(crate) fn add(&mut self, issue: Issue, line: u64, detail: impl Into<String>) {
        let c = self.issues.entry(issue).or_default();
        c.count += 1;
        if c.first.len() < FIRST_LINES_KEPT {
            c.first.push((line, detail.into()));
        }
    }

    /// Counts a sentence type that is not imported.
    pub(crate) fn add_type(&mut self, issue: Issue, line: u64, kind: &str) {
        // Bounded: a corrupt stream must not make the map grow without end.
        let key: String = kind.chars().take(16).collect();
        if self.sentence_types.len() < 64 || self.sentence_types.contains_key(&key) {
            *self.sentence_types.entry(key.clone()).or_default() += 1;
        }
        self.add(issue, line, key);
    }

    /// How many times `issue` happened.
    pub fn count(&self, issue: Issue) -> u64 {
        self.issues.get(&issue).map_or(0, |c| c.count)
    }

    /// Lines with a problem (notes excluded).
    pub fn errors(&self) -> u64 {
        self.issues
            .iter()
            .filter(|(k, _)| k.is_error())
            .map(|(_, c)| c.count)
            .sum()
    }

    /// Messages imported from the file.
    pub fn total_messages(&self) -> u64 {
        self.messages.values().sum()
    }
}

impl fmt::Display for FileReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({}): {} lines, {} messages",
            self.path.display(),
            self.format,
            self.lines,
            self.total_messages()
        )?;
        if !self.messages.is_empty() {
            let per: Vec<String> = self.messages.iter().map(|(c, n)| format!("{c} {n}")).collect();
            write!(f, " ({})", per.join(", "))?;
        }
        write!(f, ", {} bad lines", self.errors())?;
        for (issue, c) in &self.issues {
            let tag = if issue.is_error() { "error" } else { "note" };
            write!(f, "\n  {tag}: {}: {}", issue.name(), c.count)?;
            let first: Vec<String> = c
                .first
                .iter()
                .map(|(l, d)| {
                    if d.is_empty() {
                        format!("line {l}")
                    } else {
                        format!("line {l}: {d}")
                    }
                })
                .collect();
            write!(f, " — {}", first.join("; "))?;
            if c.count > c.first.len() as u64 {
                write!(f, "; …")?;
            }
        }
        if !self.sentence_types.is_empty() {
            let kinds: Vec<String> = self
                .sentence_types
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect();
            write!(f, "\n  sentence types not imported: {}", kinds.join(", "))?;
        }
        Ok(())
    }
}
