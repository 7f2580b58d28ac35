//! Rust errors as Python exceptions, with the CLI's one-cause messages.
//!
//! Bad input (a blob, a shape, a value) is a `ValueError`; a file that cannot be read or
//! written an `OSError` (its subclass, such as `FileNotFoundError`, when the OS says which).

use pyo3::exceptions::{PyFileExistsError, PyFileNotFoundError, PyOSError, PyPermissionError, PyValueError};
use pyo3::PyErr;

/// An `sf-infer` error (blob, task, input) as a `ValueError` with its own message.
pub fn infer(e: sf_infer::Error) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// An `sf-infer` error about one named argument, e.g. `observation[3]`.
pub fn infer_at(what: &str, e: sf_infer::Error) -> PyErr {
    PyValueError::new_err(format!("{what}: {e}"))
}

/// A value error with a message.
pub fn value(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// An `anyhow` error from `sf-train` as a `ValueError`, its causes joined as the CLI prints them.
pub fn train(e: anyhow::Error) -> PyErr {
    // An I/O failure anywhere in the chain is about a file, not a value.
    if let Some(io) = e.chain().find_map(|c| c.downcast_ref::<std::io::Error>()) {
        return os(io.kind(), format!("{e:#}"));
    }
    PyValueError::new_err(format!("{e:#}"))
}

/// An I/O error on `path` as the matching `OSError` subclass.
pub fn io(path: &std::path::Path, e: &std::io::Error) -> PyErr {
    os(e.kind(), format!("cannot read {}: {e}", path.display()))
}

fn os(kind: std::io::ErrorKind, msg: String) -> PyErr {
    use std::io::ErrorKind::*;
    match kind {
        NotFound => PyFileNotFoundError::new_err(msg),
        PermissionDenied => PyPermissionError::new_err(msg),
        AlreadyExists => PyFileExistsError::new_err(msg),
        _ => PyOSError::new_err(msg),
    }
}
