//! The importer's error type.

use crate::data::DataError;
use std::path::{Path, PathBuf};

use super::pickle;

/// Errors of the importer: each names the file (or folder) and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The reader's error is part of the message (not a `source`, which would print it twice).
    #[error("{path}: not a readable pickle of the supported subset: {error}")]
    Pickle {
        path: PathBuf,
        /// Boxed: the reader's errors carry the limit they hit, and `Result`s stay small.
        error: Box<pickle::PickleError>,
    },
    #[error("{path}: {msg}")]
    Content { path: PathBuf, msg: String },
    #[error("{path}: {msg}")]
    Folder { path: PathBuf, msg: String },
    /// `--out` would replace (delete) the folder the import reads.
    #[error("{src}: the source lies inside --out {out}; writing the dataset there would delete it (choose an --out outside the source)")]
    SourceInsideOut { src: PathBuf, out: PathBuf },
    #[error(transparent)]
    Write(#[from] DataError),
}

impl ImportError {
    /// Everything about the source files is bad input; failing to write the dataset is not.
    pub fn is_input(&self) -> bool {
        match self {
            Self::Write(e) => e.is_input(),
            _ => true,
        }
    }
}

pub(super) fn content(path: &Path, msg: impl Into<String>) -> ImportError {
    ImportError::Content {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}
