//! anf's errors as Python exceptions, and no Rust panic across the boundary.

use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use std::fmt::Display;
use std::panic::{AssertUnwindSafe, catch_unwind};

/// A `ValueError` carrying anf's message.
pub(crate) fn value_error(error: impl Display) -> PyErr {
    PyValueError::new_err(error.to_string())
}

/// A `TypeError` carrying `message`.
pub(crate) fn type_error(message: impl Display) -> PyErr {
    PyTypeError::new_err(message.to_string())
}

/// The error of a method called after `close()`, as Python's files raise it.
pub(crate) fn closed(what: &str) -> PyErr {
    PyValueError::new_err(format!("{what} is closed: make a new one"))
}

/// Runs `body`, turning a panic into a `RuntimeError`. pyo3 would raise a `PanicException`,
/// which derives from `BaseException`, so `except Exception` would not catch it. Inputs are
/// validated before they reach anf's crates, so a panic here is a bug in anf.
pub(crate) fn guard<T>(body: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(result) => result,
        Err(payload) => {
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic without a message".to_owned());
            Err(PyRuntimeError::new_err(format!("anf internal error (please report it): {message}")))
        }
    }
}
