//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong when loading a scenario or building and running a simulation.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The scenario file could not be read.
    #[error("cannot read scenario file {path}: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// The scenario is not valid TOML or does not match the schema. The TOML error's own
    /// message carries the line, column and offending key.
    #[error("scenario TOML: {0}")]
    Toml(#[from] toml::de::Error),
    /// A setting parsed but has a forbidden value; `key` is its dotted path in the TOML.
    #[error("{key}: {message}")]
    Invalid {
        /// Dotted key path, e.g. `spacecraft.inertia_kg_m2`.
        key: String,
        /// What is wrong, including the offending value.
        message: String,
    },
    /// A spherical-harmonic coefficient file could not be parsed.
    #[error("coefficient file, line {line}: {message}")]
    Coefficients {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A field was requested outside the time span covered by the coefficients.
    #[error("time {unix_s} s (Unix) is outside the field model's validity {start_s}..={end_s}")]
    OutOfRange {
        /// Requested time, Unix seconds.
        unix_s: f64,
        /// Start of validity, Unix seconds.
        start_s: f64,
        /// End of validity, Unix seconds.
        end_s: f64,
    },
    /// `Simulation::advance` was given a negative or non-finite interval.
    #[error("advance: dt_s must be finite and >= 0, got {0}")]
    BadInterval(f64),
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(key: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            key: key.into(),
            message: message.into(),
        }
    }
}
