//! Fuzz the K4ABT CSV number parser: any bytes, any column count and first line number must parse
//! or give an error, never panic; a parsed table has `rows × columns` values, increasing line
//! numbers (stopping at `u64::MAX`), and its values written out again (Rust's shortest round-trip
//! format) parse back to the same bits (NaN as NaN).
#![no_main]

use libfuzzer_sys::fuzz_target;
use skelfuse_core::delimited::parse_delimited;

fuzz_target!(|input: &[u8]| {
    // The first bytes choose the call: columns 1..=8 (0 is an error of its own), the delimiter
    // (';' or ','), the first line number (up to u64::MAX: numbering must not overflow).
    let Some((&head, rest)) = input.split_first() else { return };
    let columns = usize::from(head & 7) + 1;
    let delimiter = if head & 8 == 0 { b';' } else { b',' };
    let (first_line, text) = if rest.len() >= 8 && head & 16 != 0 {
        let (n, text) = rest.split_at(8);
        (u64::from_le_bytes(n.try_into().unwrap_or([0; 8])), text)
    } else {
        (1, rest)
    };
    let Ok(table) = parse_delimited(text, delimiter, columns, first_line) else { return };
    assert_eq!(table.values.len(), table.rows() * columns);
    // Line numbers increase (and stop at u64::MAX rather than overflow).
    assert!(table.lines.windows(2).all(|w| w[0] < w[1] || w[1] == u64::MAX), "line numbers must increase");
    let mut again = String::new();
    for row in table.values.chunks_exact(columns) {
        let fields: Vec<String> = row.iter().map(|v| format!("{v:?}")).collect();
        again.push_str(&fields.join(if delimiter == b';' { ";" } else { "," }));
        again.push('\n');
    }
    let reparsed = parse_delimited(again.as_bytes(), delimiter, columns, 1).expect("written-out table must parse");
    for (a, b) in table.values.iter().zip(&reparsed.values) {
        assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "{a:?} came back as {b:?}");
    }
});
