//! The error of a configuration check: which key, and what is wrong with its value.
//!
//! Its own module so that every table's checks (`[mqtt]`, `[metrics]`, `[archive]` and the
//! daemon's own) return the same type without importing the configuration they are part of;
//! the loader then places it in the file (line and column) from the key's path.

/// A value the checks refuse: the key's dotted path (`input.baud`) and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct KeyError {
    pub key: String,
    pub message: String,
}

impl KeyError {
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> KeyError {
        KeyError {
            key: key.into(),
            message: message.into(),
        }
    }
}
