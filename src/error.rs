//! The crate's error type. Every variant names what was wrong and where.

use std::path::PathBuf;

/// Result alias used by every fallible function of the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors reported by `pfg`. Library code returns these instead of panicking on user input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("cannot access '{path}': {source}")]
    Io {
        /// The path that failed.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The URDF text is not valid XML or does not follow the URDF schema.
    #[error("cannot parse URDF '{origin}': {message}")]
    UrdfParse {
        /// File name or `"<string>"`.
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// The robot description is inconsistent (duplicate names, dangling joints, cycles…).
    #[error("invalid robot model '{model}': {message}")]
    InvalidModel {
        /// The model's name.
        model: String,
        /// What is wrong.
        message: String,
    },
    /// A link name was asked for that the model does not have.
    #[error("robot model '{model}' has no link named '{link}' (links: {available})")]
    UnknownLink {
        /// The model's name.
        model: String,
        /// The missing link.
        link: String,
        /// Comma-separated list of the model's links.
        available: String,
    },
    /// The tip link is not a descendant of the base link.
    #[error("robot model '{model}': no kinematic path from base link '{base}' to tip link '{tip}'")]
    NoPath {
        /// The model's name.
        model: String,
        /// Base link name.
        base: String,
        /// Tip link name.
        tip: String,
    },
    /// A joint on the requested chain has a type a serial PoE chain cannot represent.
    #[error(
        "joint '{joint}' on the chain has unsupported type '{kind}' (supported: fixed, revolute, continuous, prismatic)"
    )]
    UnsupportedJoint {
        /// The joint's name.
        joint: String,
        /// Its type as written in the model.
        kind: String,
    },
    /// A revolute or prismatic joint has no usable `<limit lower upper>`.
    #[error(
        "joint '{joint}' of type {kind} has no usable limits (lower {lower}, upper {upper}); add <limit lower=.. upper=..> or declare it continuous"
    )]
    MissingLimits {
        /// The joint's name.
        joint: String,
        /// Its type.
        kind: String,
        /// Lower bound as read.
        lower: f64,
        /// Upper bound as read.
        upper: f64,
    },
    /// A chain has more movable joints than the allocation-free kernels support.
    #[error("chain '{chain}' has {dof} movable joints; at most {max} are supported")]
    TooManyJoints {
        /// Chain description.
        chain: String,
        /// Movable joints found.
        dof: usize,
        /// The supported maximum ([`crate::kinematics::MAX_DOF`]).
        max: usize,
    },
    /// A slice or tensor has the wrong length or shape.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// What was being passed.
        what: String,
        /// Expected length or shape.
        expected: String,
        /// Length or shape received.
        got: String,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("{what} is not finite: {value}")]
    NonFinite {
        /// What was checked.
        what: String,
        /// The offending value, formatted.
        value: String,
    },
    /// A tensor operation failed (candle's message; shapes, dtypes, devices).
    #[error("tensor operation failed: {0}")]
    Tensor(#[from] candle_core::Error),
    /// An option or argument is out of its valid range.
    #[error("invalid value for {what}: {message}")]
    InvalidArgument {
        /// The option or argument name.
        what: String,
        /// Why it is invalid.
        message: String,
    },
    /// A file that holds a result of another kind would be replaced (an evaluation of another
    /// protocol or checkpoint); nothing was written.
    #[error("refusing to replace '{path}': {message}")]
    WouldOverwrite {
        /// The file kept.
        path: PathBuf,
        /// What it holds, what would replace it, and how to go on.
        message: String,
    },
    /// Data-parallel training across processes failed or found the processes disagreeing
    /// (feature `mpi`; see [`crate::rl::distributed`]).
    #[error("distributed training (rank {rank} of {size}): {message}")]
    Distributed {
        /// This process's rank.
        rank: usize,
        /// The number of processes.
        size: usize,
        /// What went wrong.
        message: String,
    },
}

impl Error {
    /// Shorthand for a [`Error::Shape`] error on a slice length.
    pub fn len_mismatch(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Error::Shape {
            what: what.into(),
            expected: format!("length {expected}"),
            got: format!("length {got}"),
        }
    }
}
