//! Fast, strict parsing of delimiter-separated numeric text (the K4ABT CSV exports).
//!
//! A K4ABT export is ~1 MB of `;`-separated numbers per camera; parsing it with the standard
//! library's float parser here is several times faster than NumPy's tokenizer, and the errors name
//! the line and column. Every non-blank line must have exactly `columns` fields; `\r\n` line ends
//! and spaces around fields are accepted; anything that is not a number is an error (no silent NaN).

use thiserror::Error;

/// Errors of [`parse_delimited`]. Lines are 1-based, counted from `first_line`.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum DelimitedError {
    /// A line has the wrong number of fields.
    #[error("line {line}: expected {expected} fields, got {got}")]
    FieldCount {
        /// Line number.
        line: u64,
        /// Fields expected per line.
        expected: usize,
        /// Fields found.
        got: usize,
    },
    /// A field is not a number.
    #[error("line {line}, column {column}: {token:?} is not a number")]
    NotANumber {
        /// Line number.
        line: u64,
        /// 1-based column.
        column: usize,
        /// The offending text (at most 40 bytes, lossily decoded).
        token: String,
    },
    /// `columns` must be at least 1.
    #[error("columns must be >= 1")]
    NoColumns,
}

/// Parsed rows: row-major `values[rows, columns]` and the line number of each row.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// Number of columns.
    pub columns: usize,
    /// Row-major values, `rows * columns` long.
    pub values: Vec<f64>,
    /// 1-based line number of every row (blank lines are skipped, so numbers can jump).
    pub lines: Vec<u64>,
}

impl Table {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.lines.len()
    }
}

const TOKEN_SHOWN: usize = 40;

/// Parse `text` (lines of `columns` numbers separated by `delimiter`); the first line is `first_line`
/// (line numbers stop at `u64::MAX`).
pub fn parse_delimited(text: &[u8], delimiter: u8, columns: usize, first_line: u64) -> Result<Table, DelimitedError> {
    if columns == 0 {
        return Err(DelimitedError::NoColumns);
    }
    let estimated_rows = text.len() / (columns * 4).max(1) + 1;
    let mut table = Table { columns, values: Vec::with_capacity(estimated_rows * columns), lines: Vec::new() };
    for (i, raw_line) in text.split(|&b| b == b'\n').enumerate() {
        let line = raw_line.strip_suffix(b"\r").unwrap_or(raw_line);
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let number = first_line.saturating_add(i as u64); // a caller's huge first line must not overflow
        let got = line.iter().filter(|&&b| b == delimiter).count() + 1;
        if got != columns {
            return Err(DelimitedError::FieldCount { line: number, expected: columns, got });
        }
        for (c, field) in line.split(|&b| b == delimiter).enumerate() {
            table.values.push(parse_field(field).ok_or_else(|| DelimitedError::NotANumber {
                line: number,
                column: c + 1,
                token: String::from_utf8_lossy(&field[..field.len().min(TOKEN_SHOWN)]).trim().to_string(),
            })?);
        }
        table.lines.push(number);
    }
    Ok(table)
}

fn parse_field(field: &[u8]) -> Option<f64> {
    let text = std::str::from_utf8(field).ok()?.trim();
    if text.is_empty() {
        return None;
    }
    text.parse::<f64>().ok()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn parses_rows_with_crlf_spaces_and_blank_lines() {
        let t = parse_delimited(b"1;2.5;-3e2\r\n\n 4 ; nan;0\n", b';', 3, 2).unwrap();
        assert_eq!(t.rows(), 2);
        assert_eq!(t.lines, vec![2, 4]);
        assert_eq!(&t.values[..4], &[1.0, 2.5, -300.0, 4.0]);
        assert!(t.values[4].is_nan());
    }

    #[test]
    fn names_line_and_column_of_bad_input() {
        assert_eq!(
            parse_delimited(b"1;2\n3;4;5\n", b';', 2, 1).unwrap_err(),
            DelimitedError::FieldCount { line: 2, expected: 2, got: 3 }
        );
        let err = parse_delimited(b"1;2\n3;abc\n", b';', 2, 10).unwrap_err();
        assert_eq!(err, DelimitedError::NotANumber { line: 11, column: 2, token: "abc".into() });
        assert_eq!(err.to_string(), "line 11, column 2: \"abc\" is not a number");
        assert!(matches!(parse_delimited(b"1;\n", b';', 2, 1), Err(DelimitedError::NotANumber { column: 2, .. })));
        assert!(matches!(parse_delimited(b"\xff;1\n", b';', 2, 1), Err(DelimitedError::NotANumber { column: 1, .. })));
        assert_eq!(parse_delimited(b"", b';', 0, 1).unwrap_err(), DelimitedError::NoColumns);
    }

    #[test]
    fn line_numbers_stop_at_the_largest_instead_of_overflowing() {
        // Found by the fuzz target delimited_parse.
        let t = parse_delimited(b"1
2
3
", b';', 1, u64::MAX - 1).unwrap();
        assert_eq!(t.lines, vec![u64::MAX - 1, u64::MAX, u64::MAX]);
    }

    proptest! {
        #[test]
        fn formatted_numbers_parse_back(values in proptest::collection::vec(-1e9f64..1e9, 1..60), columns in 1usize..6) {
            let rows = values.len() / columns;
            prop_assume!(rows > 0);
            let mut text = String::new();
            for r in 0..rows {
                let line: Vec<String> = (0..columns).map(|c| format!("{}", values[r * columns + c])).collect();
                text.push_str(&line.join(";"));
                text.push('\n');
            }
            let t = parse_delimited(text.as_bytes(), b';', columns, 1).unwrap();
            prop_assert_eq!(&t.values[..], &values[..rows * columns]);
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200), columns in 1usize..5) {
            let _ = parse_delimited(&bytes, b';', columns, 1);
        }
    }
}
