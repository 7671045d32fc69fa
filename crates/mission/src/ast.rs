//! The syntax tree of a mission.

/// A position in the source, 1-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Span {
    /// Line.
    pub line: usize,
    /// Column (characters).
    pub column: usize,
}

/// A parameter value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A number.
    Number(f64),
    /// `true` / `false`.
    Bool(bool),
    /// A quoted string.
    Text(String),
    /// A list, e.g. waypoints `[[0, 0], [6, 0]]`.
    List(Vec<Value>),
}

/// `name = value` in a task.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Parameter name.
    pub name: String,
    /// Its value.
    pub value: Value,
    /// Where it was written.
    pub span: Span,
}

/// A statement with its position.
#[derive(Debug, Clone, PartialEq)]
pub struct Stmt {
    /// What it is.
    pub kind: StmtKind,
    /// Where it starts.
    pub span: Span,
}

/// The MCL constructs.
#[derive(Debug, Clone, PartialEq)]
pub enum StmtKind {
    /// Run a behaviour until it reports its outcome.
    Task {
        /// Behaviour name.
        behaviour: String,
        /// Parameters.
        params: Vec<Param>,
    },
    /// One after the other; the first failure fails the sequence.
    Sequence(Vec<Stmt>),
    /// All branches at once.
    Parallel {
        /// `all`: ok when every branch is ok; `any`: the first branch to end decides.
        wait_all: bool,
        /// Branches.
        branches: Vec<Stmt>,
    },
    /// Branch on a condition reported by the vehicle.
    If {
        /// Event / condition name.
        event: String,
        /// Taken when the condition holds.
        then: Box<Stmt>,
        /// Taken otherwise (empty sequence when absent).
        otherwise: Box<Stmt>,
    },
    /// Repeat the body while the condition holds.
    While {
        /// Event / condition name.
        event: String,
        /// Body.
        body: Box<Stmt>,
    },
    /// Repeat the body a fixed number of times.
    Repeat {
        /// How many times.
        times: u32,
        /// Body.
        body: Box<Stmt>,
    },
    /// Fail the body if it has not ended after `seconds`.
    Timeout {
        /// Limit, s.
        seconds: f64,
        /// Body.
        body: Box<Stmt>,
    },
    /// Abort the body and fail when the event fires.
    Monitor {
        /// Event name.
        event: String,
        /// Body.
        body: Box<Stmt>,
    },
    /// Run `body`; if it fails, run `recover`.
    Try {
        /// Body.
        body: Box<Stmt>,
        /// Recovery.
        recover: Box<Stmt>,
    },
    /// Wait a fixed time.
    Wait {
        /// Duration, s.
        seconds: f64,
    },
}

/// A whole mission file.
#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    /// Its name.
    pub name: String,
    /// The body, a sequence.
    pub body: Stmt,
}
