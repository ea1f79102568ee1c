//! Errors of the learner. Input problems (bad files, bad arguments) are kept
//! apart from everything else so that the binary can map them to exit code 2.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A scenario or spec file was refused (the message names file, line, key).
    #[error(transparent)]
    Spec(#[from] shieldc::spec::SpecError),
    /// Any other bad input: arguments, inconsistent scenario/table pair.
    #[error("{0}")]
    Input(String),
    /// A table could not be opened, or failed its format or hash check.
    #[error("table {}: {msg}", path.display())]
    Table { path: PathBuf, msg: String },
    #[error("shield query refused: {0}")]
    Query(forshield_runtime::QueryError),
    #[error("environment: {0}")]
    Env(forshield_runtime::EnvError),
    #[error("tensor: {0}")]
    Tensor(#[from] candle_core::Error),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Other(String),
}

impl Error {
    /// Exit code of the command-line contract: 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Spec(_) | Error::Input(_) => 2,
            _ => 1,
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

impl From<forshield_runtime::QueryError> for Error {
    fn from(e: forshield_runtime::QueryError) -> Error {
        Error::Query(e)
    }
}

impl From<forshield_runtime::EnvError> for Error {
    fn from(e: forshield_runtime::EnvError) -> Error {
        Error::Env(e)
    }
}

pub type Result<T> = std::result::Result<T, Error>;
