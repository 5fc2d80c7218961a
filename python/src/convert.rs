//! numpy arrays in and out: actions and observations checked for shape and dtype, results
//! handed to numpy without a copy where they are fresh.

use crate::errors::{type_error, value_error};
use numpy::ndarray::Array2;
use numpy::{
    PyArray1, PyArray2, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyAnyMethods;

/// The shape an input must have: one row, or `rows` rows, of `cols` values.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Shape {
    /// `(cols,)`.
    Row(usize),
    /// `(rows, cols)`.
    Rows(usize, usize),
    /// `(cols,)` or `(rows, cols)` for any number of rows.
    AnyRows(usize),
}

impl Shape {
    fn fits(self, found: &[usize]) -> bool {
        match (self, found) {
            (Shape::Row(cols) | Shape::AnyRows(cols), [n]) => *n == cols,
            (Shape::Rows(rows, cols), [r, n]) => (*r, *n) == (rows, cols),
            (Shape::AnyRows(cols), [_, n]) => *n == cols,
            _ => false,
        }
    }

    fn expected(self) -> String {
        match self {
            Shape::Row(cols) => Shape::describe(&[cols]),
            Shape::Rows(rows, cols) => Shape::describe(&[rows, cols]),
            Shape::AnyRows(cols) => format!("({cols},) or (batch, {cols})"),
        }
    }

    fn describe(dims: &[usize]) -> String {
        match dims {
            [one] => format!("({one},)"),
            more => format!("({})", more.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
        }
    }
}

/// Reads `value` (a numpy array or anything `numpy.asarray` takes) of real numbers in `shape`
/// into `out` as f64, row after row, and returns the shape found. Floats and integers are
/// taken (f32 exactly); booleans, complex numbers, strings and objects are refused with a
/// `TypeError`, a wrong shape with a `ValueError`, both naming `what` and what was expected.
pub(crate) fn read_f64(value: &Bound<'_, PyAny>, what: &str, shape: Shape, out: &mut Vec<f64>) -> PyResult<Vec<usize>> {
    out.clear();
    if let Ok(array) = value.cast::<PyArrayDyn<f64>>() {
        let array = array.readonly();
        let view = array.as_array();
        check_shape(view.shape(), what, shape)?;
        out.extend(view.iter().copied());
        return Ok(view.shape().to_vec());
    }
    if let Ok(array) = value.cast::<PyArrayDyn<f32>>() {
        let array = array.readonly();
        let view = array.as_array();
        check_shape(view.shape(), what, shape)?;
        out.extend(view.iter().map(|&v| f64::from(v)));
        return Ok(view.shape().to_vec());
    }
    let np = value.py().import("numpy")?;
    let array = match value.cast::<PyUntypedArray>() {
        Ok(array) => array.clone(),
        Err(_) => np.call_method1("asarray", (value,))?.cast_into::<PyUntypedArray>()?,
    };
    let kind = array.dtype().kind();
    if !matches!(kind, b'f' | b'i' | b'u') {
        let dtype = array.dtype().str()?.to_string();
        return Err(type_error(format!(
            "{what} must hold real numbers (float32 or float64), got dtype {dtype}: convert it with .astype(np.float32)"
        )));
    }
    let converted = array.call_method1("astype", ("float64",))?;
    read_f64(&converted, what, shape, out)
}

fn check_shape(found: &[usize], what: &str, shape: Shape) -> PyResult<()> {
    if shape.fits(found) {
        return Ok(());
    }
    Err(value_error(format!("{what} has shape {}, expected {}", Shape::describe(found), shape.expected())))
}

/// Refuses a NaN or infinite value of `values` (rows of `cols`), naming its place.
pub(crate) fn check_finite(values: &[f64], cols: usize, what: &str) -> PyResult<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(at) => {
            Err(value_error(format!("{what}[{}, {}] is {}: values must be finite", at / cols, at % cols, values[at])))
        }
    }
}

/// A fresh `(rows, cols)` array that takes over `values` without a copy.
pub(crate) fn rows_array<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
    rows: usize,
    cols: usize,
) -> Bound<'py, PyArray2<T>> {
    let array = Array2::from_shape_vec((rows, cols), values).expect("rows x cols values");
    PyArray2::from_owned_array(py, array)
}

/// A fresh 1-d array with a copy of `values`.
pub(crate) fn row_array<'py, T: numpy::Element + Copy>(py: Python<'py>, values: &[T]) -> Bound<'py, PyArray1<T>> {
    PyArray1::from_slice(py, values)
}
