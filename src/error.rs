//! Errors that say exactly what went wrong: which file, which line and column (or which field),
//! what was found and what was expected.

use std::fmt;
use std::path::{Path, PathBuf};

/// One located problem in a user's input.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnostic {
    /// The file the problem is in, as the user named it (or as joined from the dataset folder).
    pub file: PathBuf,
    /// 1-based line, when the problem has one.
    pub line: Option<usize>,
    /// 1-based column, when the problem has one.
    pub column: Option<usize>,
    /// The field (JSON path such as `segments[1].mass_kg`, or a CSV column name), when known.
    pub field: Option<String>,
    /// What was found and what was expected, e.g. ``found `abc`, expected a number``.
    pub message: String,
}

impl Diagnostic {
    /// A diagnostic of `file` with `message` and no position or field yet.
    pub fn new(file: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Diagnostic { file: file.as_ref().to_path_buf(), line: None, column: None, field: None, message: message.into() }
    }
    /// Set the 1-based line and column.
    pub fn at(mut self, line: usize, column: usize) -> Self {
        self.line = Some(line);
        self.column = Some(column);
        self
    }
    /// Set the 1-based line (no column).
    pub fn line(mut self, line: usize) -> Self {
        self.line = Some(line);
        self
    }
    /// Set the field (JSON path or CSV column name).
    pub fn field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }
}

impl fmt::Display for Diagnostic {
    /// ``file:line:column: field `x`: message`` (the parts that are known).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
            if let Some(c) = self.column {
                write!(f, ":{c}")?;
            }
        }
        write!(f, ": ")?;
        if let Some(field) = &self.field {
            write!(f, "field `{field}`: ")?;
        }
        write!(f, "{}", self.message)
    }
}

/// Every error occufit returns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad user input: one or more located diagnostics (exit status 2).
    #[error("{}", join(.0))]
    Input(Vec<Diagnostic>),
    /// A file could not be read or written.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file or folder the operation was on.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A request that cannot be carried out (bad combination of options, unsupported model).
    #[error("{0}")]
    Invalid(String),
    /// The caller stopped the work (its observer's `cancelled`); files already written are
    /// complete, no further ones were written.
    #[error("interrupted")]
    Cancelled,
}

fn join(d: &[Diagnostic]) -> String {
    d.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("\n")
}

impl Error {
    /// [`Error::Input`] with the single diagnostic `d`.
    pub fn input(d: Diagnostic) -> Self {
        Error::Input(vec![d])
    }
    /// [`Error::Io`] on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), source }
    }
    /// Process exit status: 2 for anything the user's input or request caused.
    pub fn exit_code(&self) -> i32 {
        2
    }
}

/// The crate's result type, with [`Error`] by default.
pub type Result<T, E = Error> = std::result::Result<T, E>;
