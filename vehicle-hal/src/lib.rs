//! Vehicle hardware abstraction for evkit (work in progress).
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod clock;
pub mod command;
pub mod error;
pub mod hardware;
pub mod lifecycle;
pub mod protocol;

pub use error::{Error, ErrorKind};
pub mod driver;
pub mod emulator;
pub mod memory_can;
pub mod sim;
