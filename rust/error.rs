//! The one error type of the core. The Python layer maps `InvalidInput` to
//! `ValueError`, `Instability` to `granrs.InstabilityError` and `ThreadPool` to
//! `RuntimeError`.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// A value given by the caller is outside what is accepted; the message names
    /// the value and the accepted range.
    #[error("{0}")]
    InvalidInput(String),
    /// A run went wrong numerically: a non-finite value or an overlap beyond the
    /// stated bound. Names the step and the particle.
    #[error("step {step}: particle {particle}: {cause}")]
    Instability { step: u64, particle: usize, cause: String },
    /// The operating system would not start the threads asked for; names the
    /// count and the system's reason.
    #[error("{0}")]
    ThreadPool(String),
}

pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for an `InvalidInput` error built with `format!`.
#[macro_export]
macro_rules! invalid {
    ($($arg:tt)*) => { $crate::error::Error::InvalidInput(format!($($arg)*)) };
}
