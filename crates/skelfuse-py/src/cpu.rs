//! `cpu_features()` and `check_simd()`: which SIMD path the core runs on this CPU (`skelfuse.simd`).

use pyo3::prelude::*;
use pyo3::types::PyDict;
use skelfuse_core::simd;

use crate::errors::{error, Kind};

/// What the core knows of this CPU: `cpu` (the model name), `arch`, `supported` (the SIMD paths
/// this CPU runs, narrowest first), `best` (what runs when `SKELFUSE_SIMD` is unset), `requested`
/// (the variable's value as read once at start, or None), `path` (what every kernel runs) and
/// `error` (why the request was refused, or None).
#[pyfunction]
fn cpu_features(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("cpu", simd::cpu_model())?;
    d.set_item("arch", std::env::consts::ARCH)?;
    d.set_item("supported", simd::supported().iter().map(|p| p.name()).collect::<Vec<_>>())?;
    d.set_item("best", simd::best().name())?;
    d.set_item("requested", std::env::var(simd::ENV_VAR).ok())?;
    d.set_item("path", simd::path().name())?;
    d.set_item("error", simd::selected().err().map(|e| e.to_string()))?;
    Ok(d)
}

/// Raise `InputValueError` (a `SkelfuseError` and `ValueError`) if `SKELFUSE_SIMD` asks for a path
/// this CPU lacks or one that does not exist; `import skelfuse` calls it, so the request fails at
/// once rather than running other code than asked.
#[pyfunction]
fn check_simd() -> PyResult<()> {
    simd::selected().map(|_| ()).map_err(|e| error(Kind::Value, e.to_string()))
}

/// Add the functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(cpu_features, m)?)?;
    m.add_function(wrap_pyfunction!(check_simd, m)?)
}
