//! The crate's errors.

use thiserror::Error;

/// A CDR message that cannot be decoded: where (byte offset in the message, header included)
/// and why.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("CDR byte {offset}: {reason}")]
pub struct CdrError {
    /// Byte offset in the message.
    pub offset: usize,
    /// What is wrong.
    pub reason: String,
}

impl CdrError {
    pub(crate) fn new(offset: usize, reason: impl Into<String>) -> Self {
        Self {
            offset,
            reason: reason.into(),
        }
    }
}

/// Everything that can go wrong reading or writing a bag. Each variant names the file, topic or
/// type concerned.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum BagError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The MCAP container is corrupt or truncated. Every message before `after_messages` was
    /// read.
    #[error("{path}: the MCAP container is broken after {after_messages} messages{}: {reason}",
        last_time.map(|t| format!(" (last log time {:.9} s)", t as f64 * 1e-9)).unwrap_or_default())]
    Container {
        /// The file.
        path: String,
        /// Messages read before the damage.
        after_messages: usize,
        /// Log time (ns) of the last good message.
        last_time: Option<u64>,
        /// What the MCAP reader said.
        reason: String,
    },
    /// A topic's messages are not of a type this crate decodes, or not CDR.
    #[error("topic `{topic}`: {reason}")]
    Unsupported {
        /// The topic.
        topic: String,
        /// Its type, encoding and what is not supported.
        reason: String,
    },
    /// A topic has a different type from the one asked for.
    #[error("topic `{topic}` carries `{found}`, not `{expected}`")]
    WrongType {
        /// The topic.
        topic: String,
        /// The type asked for.
        expected: String,
        /// The type in the bag.
        found: String,
    },
    /// A topic the caller needs is not in the bag.
    #[error("no topic `{topic}` in the bag (topics: {available})")]
    MissingTopic {
        /// The topic.
        topic: String,
        /// The bag's topics, comma-separated.
        available: String,
    },
    /// One message could not be decoded.
    #[error("topic `{topic}` ({type_name}), message {index} at {time:.9} s: {source}")]
    Decode {
        /// The topic.
        topic: String,
        /// Its type.
        type_name: String,
        /// Index of the message in the topic (0-based).
        index: usize,
        /// Its log time (s).
        time: f64,
        /// Why.
        source: CdrError,
    },
    /// The MCAP writer failed.
    #[error("writing {path}: {reason}")]
    Write {
        /// The file.
        path: String,
        /// What the MCAP writer said.
        reason: String,
    },
    /// One CDR payload decoded on its own, outside a bag (`Message::decode`).
    #[error(transparent)]
    Cdr(#[from] CdrError),
}

/// The crate's one top-level error (the evkit convention: `crate::Error`): every fallible call
/// of the crate converts into it with `?`.
pub type Error = BagError;

/// `Result` with the crate's [`Error`](type@Error).
pub type Result<T> = std::result::Result<T, Error>;
