//! Python glue for `skelfuse_core::delimited`: strict, fast parsing of numeric CSV text.

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use skelfuse_core::delimited::parse_delimited;

use crate::errors::{error, Kind};

/// `(values float64[rows, columns], line numbers int64[rows])`.
type ParsedTable<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<i64>>);

/// parse_delimited_f64(data, delimiter, columns, first_line, source)
///
/// Parse `data` (bytes: lines of `columns` numbers separated by the one-byte `delimiter`) into
/// float64[rows, columns] plus int64[rows] 1-based line numbers (the first line of `data` is
/// `first_line`). A malformed line raises RecordingError naming `source`, the line and the column.
#[pyfunction]
fn parse_delimited_f64<'py>(
    py: Python<'py>,
    data: &[u8],
    delimiter: &str,
    columns: usize,
    first_line: u64,
    source: &str,
) -> PyResult<ParsedTable<'py>> {
    let &[delimiter] = delimiter.as_bytes() else {
        return Err(error(Kind::Value, format!("delimiter must be one byte, got {delimiter:?}")));
    };
    let parsed = py.detach(|| parse_delimited(data, delimiter, columns, first_line));
    let table = parsed.map_err(|e| error(Kind::Recording, format!("{source}: {e}")))?;
    let rows = table.rows();
    let lines: Array1<i64> = table.lines.iter().map(|&l| l as i64).collect();
    let values = Array2::from_shape_vec((rows, columns), table.values)
        .map_err(|e| error(Kind::Recording, format!("{source}: {e}")))?;
    Ok((values.into_pyarray(py), lines.into_pyarray(py)))
}

/// Register the parser on the `skelfuse._core` module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(parse_delimited_f64, m)?)?;
    Ok(())
}
