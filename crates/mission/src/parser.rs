//! Lexer and recursive-descent parser of the MCL. The grammar is in `docs/mcl.md`; it is small enough
//! that a hand-written parser gives better line:column errors than a generator would.

use crate::MissionError;
use crate::ast::{Mission, Param, Span, Stmt, StmtKind, Value};

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    Number(f64),
    Text(String),
    Punct(char),
    End,
}

struct Lexer<'a> {
    chars: std::iter::Peekable<std::str::Chars<'a>>,
    line: usize,
    column: usize,
}

impl<'a> Lexer<'a> {
    fn new(src: &'a str) -> Self {
        Self {
            chars: src.chars().peekable(),
            line: 1,
            column: 1,
        }
    }

    /// Takes one character, counting lines that end in LF, CRLF or a lone CR (old Mac editors), so
    /// every error's line:column matches what the user's editor shows.
    fn bump(&mut self) -> Option<char> {
        let c = self.chars.next()?;
        let ends_line = c == '\n' || (c == '\r' && self.chars.peek() != Some(&'\n'));
        if ends_line {
            self.line += 1;
            self.column = 1;
        } else {
            self.column += 1;
        }
        Some(c)
    }

    fn tokens(mut self) -> Result<Vec<(Tok, Span)>, MissionError> {
        let mut out = Vec::new();
        loop {
            while let Some(&c) = self.chars.peek() {
                if c == '#' {
                    while self.chars.peek().is_some_and(|&c| c != '\n' && c != '\r') {
                        self.bump();
                    }
                } else if c.is_whitespace() || c == ';' {
                    self.bump();
                } else {
                    break;
                }
            }
            let span = Span {
                line: self.line,
                column: self.column,
            };
            let Some(&c) = self.chars.peek() else {
                out.push((Tok::End, span));
                return Ok(out);
            };
            let tok = if c.is_ascii_alphabetic() || c == '_' {
                let mut s = String::new();
                while let Some(&c) = self
                    .chars
                    .peek()
                    .filter(|c| c.is_ascii_alphanumeric() || **c == '_')
                {
                    s.push(c);
                    self.bump();
                }
                Tok::Ident(s)
            } else if c.is_ascii_digit() || c == '-' || c == '+' || c == '.' {
                let mut s = String::new();
                while let Some(&c) = self.chars.peek() {
                    let exponent_sign = (c == '-' || c == '+') && s.ends_with(['e', 'E']);
                    if c.is_ascii_digit() || c == '.' || c == 'e' || c == 'E' || exponent_sign || s.is_empty()
                    {
                        s.push(c);
                        self.bump();
                    } else {
                        break;
                    }
                }
                let v: f64 = s
                    .parse()
                    .map_err(|_| MissionError::at(span, format!("`{s}` is not a number")))?;
                if !v.is_finite() {
                    return Err(MissionError::at(span, format!("`{s}` is not a finite number")));
                }
                Tok::Number(v)
            } else if c == '"' {
                self.bump();
                let mut s = String::new();
                loop {
                    match self.bump() {
                        Some('"') => break,
                        Some('\n' | '\r') | None => {
                            return Err(MissionError::at(span, "unterminated string"));
                        }
                        Some(c) => s.push(c),
                    }
                }
                Tok::Text(s)
            } else if "{}()[],=".contains(c) {
                self.bump();
                Tok::Punct(c)
            } else {
                return Err(MissionError::at(span, format!("unexpected character `{c}`")));
            };
            out.push((tok, span));
        }
    }
}

/// The deepest nesting of statements (and of `[` lists) a mission may have. Real missions nest a
/// handful of levels; the bound keeps the recursive parser, and every recursive pass over the tree
/// after it, far from the thread's stack limit on hostile input.
pub const MAX_NESTING: usize = 100;

struct Parser {
    toks: Vec<(Tok, Span)>,
    pos: usize,
    depth: usize,
}

fn describe(t: &Tok) -> String {
    match t {
        Tok::Ident(s) => format!("`{s}`"),
        Tok::Number(n) => format!("number {n}"),
        Tok::Text(s) => format!("string \"{s}\""),
        Tok::Punct(c) => format!("`{c}`"),
        Tok::End => "end of file".into(),
    }
}

impl Parser {
    fn peek(&self) -> &(Tok, Span) {
        &self.toks[self.pos.min(self.toks.len() - 1)]
    }

    fn next(&mut self) -> (Tok, Span) {
        let t = self.peek().clone();
        if self.pos < self.toks.len() - 1 {
            self.pos += 1;
        }
        t
    }

    fn expect_punct(&mut self, c: char) -> Result<Span, MissionError> {
        match self.next() {
            (Tok::Punct(p), s) if p == c => Ok(s),
            (t, s) => Err(MissionError::at(
                s,
                format!("expected `{c}`, found {}", describe(&t)),
            )),
        }
    }

    fn ident(&mut self, what: &str) -> Result<(String, Span), MissionError> {
        match self.next() {
            (Tok::Ident(s), span) => Ok((s, span)),
            (t, s) => Err(MissionError::at(
                s,
                format!("expected {what}, found {}", describe(&t)),
            )),
        }
    }

    fn number(&mut self, what: &str) -> Result<(f64, Span), MissionError> {
        match self.next() {
            (Tok::Number(v), span) => Ok((v, span)),
            (t, s) => Err(MissionError::at(
                s,
                format!("expected {what}, found {}", describe(&t)),
            )),
        }
    }

    fn mission(&mut self) -> Result<Mission, MissionError> {
        let (kw, span) = self.ident("`mission`")?;
        if kw != "mission" {
            return Err(MissionError::at(
                span,
                format!("a mission file starts with `mission \"name\" {{`, found `{kw}`"),
            ));
        }
        let name = match self.next() {
            (Tok::Text(s), _) => s,
            (t, s) => {
                return Err(MissionError::at(
                    s,
                    format!("expected the mission's name in quotes, found {}", describe(&t)),
                ));
            }
        };
        let body = self.block(span)?;
        match self.next() {
            (Tok::End, _) => Ok(Mission { name, body }),
            (t, s) => Err(MissionError::at(
                s,
                format!("expected end of file after the mission, found {}", describe(&t)),
            )),
        }
    }

    fn block(&mut self, span: Span) -> Result<Stmt, MissionError> {
        self.expect_punct('{')?;
        let mut body = Vec::new();
        loop {
            match self.peek() {
                (Tok::Punct('}'), _) => {
                    self.next();
                    return Ok(Stmt {
                        kind: StmtKind::Sequence(body),
                        span,
                    });
                }
                (Tok::End, s) => return Err(MissionError::at(*s, "unclosed `{`: expected `}`")),
                _ => body.push(self.stmt()?),
            }
        }
    }

    fn boxed_block(&mut self, span: Span) -> Result<Box<Stmt>, MissionError> {
        Ok(Box::new(self.block(span)?))
    }

    /// Runs `parse` one nesting level deeper, refusing past [`MAX_NESTING`].
    fn nested<T>(
        &mut self,
        parse: impl FnOnce(&mut Self) -> Result<T, MissionError>,
    ) -> Result<T, MissionError> {
        if self.depth >= MAX_NESTING {
            return Err(MissionError::at(
                self.peek().1,
                format!("nested more than {MAX_NESTING} levels deep"),
            ));
        }
        self.depth += 1;
        let out = parse(self);
        self.depth -= 1;
        out
    }

    fn stmt(&mut self) -> Result<Stmt, MissionError> {
        self.nested(Self::unnested_stmt)
    }

    fn unnested_stmt(&mut self) -> Result<Stmt, MissionError> {
        let (word, span) = self.ident("a statement")?;
        let kind = match word.as_str() {
            "sequence" => return self.block(span),
            "parallel" => {
                let (mode, ms) = self.ident("`all` or `any`")?;
                let wait_all = match mode.as_str() {
                    "all" => true,
                    "any" => false,
                    _ => {
                        return Err(MissionError::at(
                            ms,
                            format!("expected `all` or `any`, found `{mode}`"),
                        ));
                    }
                };
                let StmtKind::Sequence(branches) = self.block(span)?.kind else {
                    unreachable!()
                };
                StmtKind::Parallel { wait_all, branches }
            }
            "if" => {
                let (event, _) = self.ident("an event name")?;
                let then = self.boxed_block(span)?;
                let otherwise = if matches!(self.peek(), (Tok::Ident(w), _) if w == "else") {
                    let (_, es) = self.next();
                    if matches!(self.peek(), (Tok::Ident(w), _) if w == "if") {
                        Box::new(self.stmt()?)
                    } else {
                        self.boxed_block(es)?
                    }
                } else {
                    Box::new(Stmt {
                        kind: StmtKind::Sequence(vec![]),
                        span,
                    })
                };
                StmtKind::If {
                    event,
                    then,
                    otherwise,
                }
            }
            "while" => {
                let (event, _) = self.ident("an event name")?;
                StmtKind::While {
                    event,
                    body: self.boxed_block(span)?,
                }
            }
            "monitor" => {
                let (event, _) = self.ident("an event name")?;
                StmtKind::Monitor {
                    event,
                    body: self.boxed_block(span)?,
                }
            }
            "repeat" => {
                let (n, ns) = self.number("a repetition count")?;
                if !(1.0..=1000.0).contains(&n) || n.fract() != 0.0 {
                    return Err(MissionError::at(
                        ns,
                        format!("repeat count must be a whole number in 1..=1000, found {n}"),
                    ));
                }
                StmtKind::Repeat {
                    times: n as u32,
                    body: self.boxed_block(span)?,
                }
            }
            "timeout" => {
                let (seconds, ts) = self.number("a time in seconds")?;
                if seconds <= 0.0 {
                    return Err(MissionError::at(
                        ts,
                        format!("timeout must be positive, found {seconds}"),
                    ));
                }
                StmtKind::Timeout {
                    seconds,
                    body: self.boxed_block(span)?,
                }
            }
            "wait" => {
                let (seconds, ts) = self.number("a time in seconds")?;
                if seconds < 0.0 {
                    return Err(MissionError::at(
                        ts,
                        format!("wait must not be negative, found {seconds}"),
                    ));
                }
                StmtKind::Wait { seconds }
            }
            "try" => {
                let body = self.boxed_block(span)?;
                let (kw, ks) = self.ident("`recover`")?;
                if kw != "recover" {
                    return Err(MissionError::at(
                        ks,
                        format!("expected `recover` after a try block, found `{kw}`"),
                    ));
                }
                StmtKind::Try {
                    body,
                    recover: self.boxed_block(ks)?,
                }
            }
            "mission" | "else" | "recover" | "all" | "any" => {
                return Err(MissionError::at(
                    span,
                    format!("`{word}` cannot start a statement"),
                ));
            }
            _ => {
                self.expect_punct('(')?;
                let mut params = Vec::new();
                if !matches!(self.peek(), (Tok::Punct(')'), _)) {
                    loop {
                        let (name, ps) = self.ident("a parameter name")?;
                        self.expect_punct('=')?;
                        let value = self.value()?;
                        params.push(Param {
                            name,
                            value,
                            span: ps,
                        });
                        match self.next() {
                            (Tok::Punct(','), _) => continue,
                            (Tok::Punct(')'), _) => break,
                            (t, s) => {
                                return Err(MissionError::at(
                                    s,
                                    format!("expected `,` or `)`, found {}", describe(&t)),
                                ));
                            }
                        }
                    }
                } else {
                    self.next();
                }
                StmtKind::Task {
                    behaviour: word,
                    params,
                }
            }
        };
        Ok(Stmt { kind, span })
    }

    fn value(&mut self) -> Result<Value, MissionError> {
        self.nested(Self::unnested_value)
    }

    fn unnested_value(&mut self) -> Result<Value, MissionError> {
        match self.next() {
            (Tok::Number(v), _) => Ok(Value::Number(v)),
            (Tok::Text(s), _) => Ok(Value::Text(s)),
            (Tok::Ident(w), _) if w == "true" => Ok(Value::Bool(true)),
            (Tok::Ident(w), _) if w == "false" => Ok(Value::Bool(false)),
            (Tok::Punct('['), _) => {
                let mut items = Vec::new();
                if matches!(self.peek(), (Tok::Punct(']'), _)) {
                    self.next();
                    return Ok(Value::List(items));
                }
                loop {
                    items.push(self.value()?);
                    match self.next() {
                        (Tok::Punct(','), _) => continue,
                        (Tok::Punct(']'), _) => return Ok(Value::List(items)),
                        (t, s) => {
                            return Err(MissionError::at(
                                s,
                                format!("expected `,` or `]`, found {}", describe(&t)),
                            ));
                        }
                    }
                }
            }
            (t, s) => Err(MissionError::at(
                s,
                format!("expected a value, found {}", describe(&t)),
            )),
        }
    }
}

/// Parses MCL source into a [`Mission`]; errors name line:column.
pub fn parse(source: &str) -> Result<Mission, MissionError> {
    let toks = Lexer::new(source).tokens()?;
    Parser {
        toks,
        pos: 0,
        depth: 0,
    }
    .mission()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_construct() {
        let m = parse(
            r#"mission "all" {
                StartCamera(rate_hz = 2)
                parallel any { KeepDepth(depth = 22.5) ; Teleoperation() }
                if leak { Surface() } else { wait 3 }
                while low_visibility { wait 1 }
                repeat 2 { GoTo(x = 1, y = -2e0, z = 20, yaw = 90) }
                timeout 60 { monitor leak { BottomInspection(waypoints = [[0, 0], [6, 0]], heading = 0) } }
                try { GoTo(x = 0, y = 0, z = 1, yaw = 0) } recover { Surface() }
            }"#,
        )
        .unwrap();
        let StmtKind::Sequence(body) = &m.body.kind else {
            panic!()
        };
        assert_eq!(body.len(), 7);
        assert_eq!(m.name, "all");
        assert_eq!(body[1].span, Span { line: 3, column: 17 });
    }

    #[test]
    fn syntax_errors_name_line_and_column() {
        let e = parse("mission \"x\" {\n  KeepDepth(depth 3)\n}").unwrap_err();
        assert_eq!((e.line, e.column), (2, 19), "{e}");
        let e = parse("mission \"x\" {\n  GoTo(x = 1,\n").unwrap_err();
        assert_eq!(e.line, 3, "{e}");
        let e = parse("mission \"x\" { repeat 2.5 { wait 1 } }").unwrap_err();
        assert_eq!((e.line, e.column), (1, 22), "{e}");
    }

    #[test]
    fn deep_nesting_is_refused_with_a_position_not_a_stack_overflow() {
        for (open, close) in [("try { ", " } recover { wait 1 }"), ("sequence { ", " }")] {
            let depth = 10_000;
            let src = format!(
                "mission \"deep\" {{ {}wait 1{} }}",
                open.repeat(depth),
                close.repeat(depth)
            );
            let e = parse(&src).unwrap_err();
            assert!(e.to_string().contains("nested more than"), "{e}");
            assert_eq!(e.line, 1);
        }
        let unclosed = format!("mission \"deep\" {{ {}", "try { ".repeat(8_000));
        assert!(
            parse(&unclosed)
                .unwrap_err()
                .to_string()
                .contains("nested more than")
        );
        let lists = format!("mission \"l\" {{ GoTo(x = {}0) }}", "[".repeat(5_000));
        assert!(
            parse(&lists)
                .unwrap_err()
                .to_string()
                .contains("nested more than")
        );
        // The bound itself is reachable: a mission nested just below it parses.
        let ok = format!(
            "mission \"ok\" {{ {}wait 1{} }}",
            "sequence { ".repeat(MAX_NESTING - 1),
            " }".repeat(MAX_NESTING - 1)
        );
        parse(&ok).unwrap();
    }

    #[test]
    fn cr_crlf_and_lf_line_endings_give_the_same_positions() {
        let lf = "mission \"x\" {\n  # note\n  wait 1\n  KeepDepth(depth 3)\n}";
        for ending in ["\n", "\r\n", "\r"] {
            let src = lf.replace('\n', ending);
            let e = parse(&src).unwrap_err();
            assert_eq!((e.line, e.column), (4, 19), "ending {ending:?}: {e}");
        }
    }

    /// Token soups near the grammar: mostly wrong, sometimes a small valid mission.
    fn mcl_soup() -> impl proptest::strategy::Strategy<Value = String> {
        use proptest::prelude::*;
        let token = prop::sample::select(vec![
            "mission",
            "\"m\"",
            "{",
            "}",
            "(",
            ")",
            "[",
            "]",
            ",",
            "=",
            ";",
            "\n",
            "\r",
            "# c\n",
            "sequence",
            "parallel",
            "all",
            "any",
            "if",
            "else",
            "while",
            "monitor",
            "repeat",
            "timeout",
            "try",
            "recover",
            "wait",
            "leak",
            "low_visibility",
            "1",
            "-2.5e3",
            "1e400",
            "0",
            "true",
            "GoTo",
            "x",
            "y",
            "z",
            "yaw",
            "Surface",
            "KeepDepth",
            "depth",
            "\"unterminated",
            "\u{1b}",
        ]);
        prop::collection::vec(token, 0..60).prop_map(|t| t.join(" "))
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config::with_cases(2000))]
        /// Whatever the text, checking a mission answers (a mission or a positioned error): it never
        /// panics, and an error's position lies inside the text.
        #[test]
        fn any_text_gets_an_answer_never_a_panic(src in proptest::prop_oneof![mcl_soup(), ".{0,200}"]) {
            match crate::load(&src, &crate::Catalogue::ictineu()) {
                Ok(_) => {}
                Err(e) => {
                    // Line ends as the lexer counts them: LF, CRLF, a lone CR.
                    let ends = src.matches('\n').count() + src.matches('\r').count() - src.matches("\r\n").count();
                    proptest::prop_assert!(e.line >= 1 && e.line <= ends + 1, "{e} in {src:?}");
                }
            }
        }
    }
}
