//! The one error type of the engine: every malformed input maps to a variant, nothing panics.

use alloc::string::String;
use core::fmt;

/// Why loading a model, building a context or running a query failed.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// The bytes are not a valid safetensors file (truncated, bad header, bad offsets...).
    Format(String),
    /// The file's checksum does not match its bytes: it was damaged after it was written.
    Checksum { expected: u32, found: u32 },
    /// A metadata key that the format requires is absent.
    MissingMetadata(&'static str),
    /// A metadata value could not be parsed or is out of its allowed range.
    BadMetadata { key: &'static str, value: String },
    /// The configuration is internally inconsistent (for example E not divisible by the heads).
    InconsistentConfig(&'static str),
    /// The file was written by a newer or unknown version of the format.
    UnsupportedVersion(String),
    /// A tensor the configuration requires is not in the file.
    MissingTensor(String),
    /// The file holds a tensor the configuration does not know.
    UnexpectedTensor(String),
    /// A tensor has a shape other than the configuration implies.
    WrongShape {
        name: String,
        expected: alloc::vec::Vec<usize>,
        found: alloc::vec::Vec<usize>,
    },
    /// A tensor has a dtype other than F32, F16 or BF16 (or I8 where int8 is allowed).
    UnsupportedDtype { name: String, dtype: String },
    /// A tensor holds NaN or infinity.
    NonFiniteWeight(String),
    /// An int8 matrix's scales include one that is zero, negative, NaN or infinite.
    BadScale(String),
    /// The context has fewer than two transitions (no standard deviation exists).
    ContextTooSmall(usize),
    /// State or action dimension outside 1..=max.
    DimsOutOfRange {
        what: &'static str,
        dims: usize,
        max: usize,
    },
    /// A row has a different length from the declared dims.
    RowLength {
        what: &'static str,
        row: usize,
        expected: usize,
        found: usize,
    },
    /// A value is NaN or infinite.
    NonFinite { what: &'static str, row: usize },
    /// A discrete action is not an integer index in 0..n.
    BadDiscreteAction { row: usize, value: f32, n: usize },
    /// Output buffers of the wrong length.
    OutputLength { expected: usize, found: usize },
    /// The context was encoded by a model of another configuration.
    ContextModelMismatch,
    /// `step` before `reset`, or after the episode ended.
    NotReset,
    /// The context holds no episode start to reset from.
    NoEpisodeStarts,
    /// A context ensemble needs 1..=64 members.
    EnsembleSize(usize),
    /// A planner's settings or action space are out of range (the message says which).
    BadPlan(&'static str),
    /// A context snapshot is malformed or does not fit the model (the message says how).
    Snapshot(&'static str),
    /// Bases for a closed-form baseline, one an output, of the wrong count.
    BaselineBases { expected: usize, found: usize },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Format(m) => write!(f, "not a valid safetensors file: {m}"),
            Error::MissingMetadata(k) => write!(f, "metadata key `{k}` is missing"),
            Error::BadMetadata { key, value } => {
                write!(f, "metadata `{key}` has bad value `{value}`")
            }
            Error::InconsistentConfig(m) => write!(f, "inconsistent configuration: {m}"),
            Error::UnsupportedVersion(v) => write!(f, "unsupported format version `{v}`"),
            Error::MissingTensor(n) => write!(f, "tensor `{n}` is missing"),
            Error::UnexpectedTensor(n) => write!(f, "unexpected tensor `{n}`"),
            Error::WrongShape {
                name,
                expected,
                found,
            } => {
                write!(
                    f,
                    "tensor `{name}` has shape {found:?}, expected {expected:?}"
                )
            }
            Error::UnsupportedDtype { name, dtype } => {
                write!(
                    f,
                    "tensor `{name}` has dtype {dtype}; F32, F16 and BF16 are supported, and I8 for the weight matrices of a version-3 file"
                )
            }
            Error::NonFiniteWeight(n) => write!(f, "tensor `{n}` holds NaN or infinity"),
            Error::Checksum { expected, found } => write!(
                f,
                "checksum mismatch: the file says crc32 {expected:08x}, its bytes give {found:08x} (the file is damaged)"
            ),
            Error::BadScale(n) => write!(
                f,
                "int8 scales `{n}` hold a value that is not finite and positive"
            ),
            Error::ContextTooSmall(n) => {
                write!(f, "context has {n} transitions; at least 2 are needed")
            }
            Error::DimsOutOfRange { what, dims, max } => {
                write!(f, "{what} dimension {dims} is outside 1..={max}")
            }
            Error::RowLength {
                what,
                row,
                expected,
                found,
            } => {
                write!(
                    f,
                    "{what} of row {row} has {found} values, expected {expected}"
                )
            }
            Error::NonFinite { what, row } => write!(f, "{what} of row {row} is NaN or infinite"),
            Error::BadDiscreteAction { row, value, n } => {
                write!(
                    f,
                    "discrete action {value} of row {row} is not an index in 0..{n}"
                )
            }
            Error::OutputLength { expected, found } => {
                write!(f, "output buffer has {found} values, expected {expected}")
            }
            Error::ContextModelMismatch => write!(f, "context was encoded by a different model"),
            Error::NotReset => write!(f, "simulator must be reset before stepping"),
            Error::NoEpisodeStarts => write!(f, "context holds no episode start"),
            Error::BadPlan(m) => write!(f, "planner: {m}"),
            Error::Snapshot(m) => write!(f, "context snapshot: {m}"),
            Error::BaselineBases { expected, found } => write!(
                f,
                "{found} bases for the closed-form baseline, expected {expected} (one a state dimension, and the reward)"
            ),
            Error::EnsembleSize(k) => {
                write!(f, "a context ensemble needs 1 to 64 members, not {k}")
            }
        }
    }
}

impl core::error::Error for Error {}
