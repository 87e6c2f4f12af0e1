//! Errors of the per-line numerics.
//!
//! Small enums, not strings (as faer does): the binding layer turns them into
//! Python exceptions, `ValueError` for bad input and `numpy.linalg.LinAlgError`
//! for a decomposition that did not converge.

use std::fmt;

/// Where a value sits in a stack of matrices `(n_lines, rows, cols)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Position {
    pub line: usize,
    pub row: usize,
    pub col: usize,
}

/// Everything that can go wrong in a batched call.
#[derive(Clone, Debug, PartialEq)]
pub enum FbsError {
    /// An argument's shape does not fit the others.
    Shape { arg: String, message: String },
    /// An argument does not fit the others, told in a whole sentence that
    /// names it (e.g. "Bu has 8 columns but Y has 9 DoFs …").
    Invalid { arg: String, sentence: String },
    /// An input holds NaN or ±Inf at a position of a stack.
    NonFinite {
        arg: String,
        at: Position,
        value: (f64, f64),
    },
    /// An input holds NaN or ±Inf where no stack position describes it (a
    /// variant of a sweep, a load vector, a frequency): `detail` says where.
    NonFiniteValue {
        arg: String,
        detail: String,
        line: Option<usize>,
    },
    /// A result came out non-finite although every input was finite
    /// (overflow: the kept singular values span more than f64 can hold).
    Overflow { what: String, line: usize },
    /// A workspace or buffer could not be allocated (`bytes` asked for).
    Memory { what: String, bytes: usize },
    /// The SVD iteration did not converge on a line.
    NoConvergence { line: usize },
    /// A matrix that must be inverted is singular on a line.
    Singular { what: String, line: usize },
    /// An option is out of its domain.
    Option { name: String, message: String },
}

impl FbsError {
    pub fn shape(arg: impl Into<String>, message: impl Into<String>) -> Self {
        FbsError::Shape {
            arg: arg.into(),
            message: message.into(),
        }
    }
    /// A non-finite input value: `detail` completes the sentence "`arg` …",
    /// e.g. "variant 3 is not finite at line 7".
    pub fn non_finite(
        arg: impl Into<String>,
        detail: impl Into<String>,
        line: Option<usize>,
    ) -> Self {
        FbsError::NonFiniteValue {
            arg: arg.into(),
            detail: detail.into(),
            line,
        }
    }
    /// `arg` does not fit: `rest` completes the sentence "`arg` …".
    pub fn invalid(arg: &str, rest: impl std::fmt::Display) -> Self {
        FbsError::Invalid {
            arg: arg.into(),
            sentence: format!("{arg} {rest}"),
        }
    }
    pub fn option(name: impl Into<String>, message: impl Into<String>) -> Self {
        FbsError::Option {
            name: name.into(),
            message: message.into(),
        }
    }
    /// The frequency line the error belongs to, if any (used to keep the first one).
    pub fn line(&self) -> Option<usize> {
        match self {
            FbsError::NonFinite { at, .. } => Some(at.line),
            FbsError::NonFiniteValue { line, .. } => *line,
            FbsError::Overflow { line, .. }
            | FbsError::NoConvergence { line }
            | FbsError::Singular { line, .. } => Some(*line),
            _ => None,
        }
    }
}

impl fmt::Display for FbsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FbsError::Shape { arg, message } => write!(f, "{arg}: {message}"),
            FbsError::Invalid { sentence, .. } => f.write_str(sentence),
            FbsError::NonFinite { arg, at, value } => {
                let v = if value.1 == 0.0 {
                    format!("{}", value.0)
                } else {
                    format!("{}{:+}j", value.0, value.1)
                };
                write!(
                    f,
                    "{arg} is not finite ({v}) at line {}, row {}, column {} (first offending line)",
                    at.line, at.row, at.col
                )
            }
            FbsError::NonFiniteValue { arg, detail, .. } => write!(f, "{arg} {detail}"),
            FbsError::Overflow { what, line } => write!(
                f,
                "{what} overflowed to a non-finite value at line {line} although the inputs are \
                 finite; truncate the pseudo-inverse (rtol/atol/rank) or check the data's scaling"
            ),
            FbsError::NoConvergence { line } => {
                write!(f, "SVD did not converge at line {line}")
            }
            FbsError::Singular { what, line } => write!(f, "{what} is singular at line {line}"),
            FbsError::Option { name, message } => write!(f, "{name}: {message}"),
            FbsError::Memory { what, bytes } => write!(
                f,
                "cannot allocate {bytes} bytes for {what}: the problem is too large for this machine"
            ),
        }
    }
}

impl std::error::Error for FbsError {}

pub type Result<T, E = FbsError> = std::result::Result<T, E>;
