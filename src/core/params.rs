//! The error of a parameter that fails its check: the key (relative to the table it lives in,
//! e.g. `k`, `pretrain.epochs`, `hog.cell`) and the reason. The spec loader adds the file and
//! the section.

/// A bad parameter value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct ParamError {
    pub key: String,
    pub reason: String,
}

impl ParamError {
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
        }
    }
}
