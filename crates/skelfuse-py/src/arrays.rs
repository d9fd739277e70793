//! Checked access to numpy arrays: dtype, shape and contiguity are verified up front, and the error
//! says what was expected and what came.

use numpy::{Element, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::{error, Kind};

/// Borrow `obj` as a read-only array of `T`; a wrong dtype or a non-array is a `ShapeError`.
/// Non-contiguous arrays are accepted (read through a copy, see [`contiguous`]).
pub fn readonly<'py, T: Element>(obj: &Bound<'py, PyAny>, what: &str, dtype: &str) -> PyResult<PyReadonlyArrayDyn<'py, T>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<T>>() {
        return Ok(a.readonly());
    }
    let got = match obj.cast::<PyUntypedArray>() {
        Ok(a) => format!("an array of dtype {}", a.dtype().str().map(|s| s.to_string()).unwrap_or_default()),
        Err(_) => format!("a {}", obj.get_type().name().map(|s| s.to_string()).unwrap_or_default()),
    };
    Err(error(Kind::Shape, format!("{what}: expected a numpy array of dtype {dtype}, got {got} (convert with np.asarray(x, dtype=np.{dtype}))")))
}

/// The array's data as a slice in C (row-major) order: borrowed when C-contiguous, else copied once
/// in logical order. (`as_slice` also succeeds on a Fortran-ordered array, whose memory is in
/// column-major order: borrowing that would read every value at the wrong index.)
pub fn contiguous<'a, T: Element + Clone>(a: &'a PyReadonlyArrayDyn<'_, T>) -> std::borrow::Cow<'a, [T]> {
    if a.is_c_contiguous() {
        if let Ok(s) = a.as_slice() {
            return std::borrow::Cow::Borrowed(s);
        }
    }
    std::borrow::Cow::Owned(a.as_array().iter().cloned().collect())
}

/// Describe a shape with named axes, e.g. `(K=3, J=32, 3)`.
pub fn describe(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    format!("({})", parts.join(", "))
}

/// Check that `shape` ends with `suffix` and has `lead` more leading axes (`None`: any number).
pub fn expect_suffix(what: &str, shape: &[usize], suffix: &[usize], lead: Option<usize>, expected: &str) -> PyResult<()> {
    let ok = shape.len() >= suffix.len()
        && shape[shape.len() - suffix.len()..] == *suffix
        && lead.is_none_or(|l| shape.len() == suffix.len() + l);
    if ok {
        Ok(())
    } else {
        Err(error(Kind::Shape, format!("{what}: expected shape {expected}, got {}", describe(shape))))
    }
}
