//! Optimal one-to-one assignment (the linear sum assignment problem) for small cost matrices, with
//! gating: which body of a camera is which person.
//!
//! [`linear_sum_assignment`] solves min Σ cost[i, σ(i)] over the matchings of a rectangular matrix
//! (min(N, M) pairs) by shortest augmenting paths with potentials (the Hungarian method in the
//! Jonker–Volgenant / e-maxx formulation, O(n² m)): exact, and for the few bodies a camera sees a
//! matter of microseconds. [`gated_assignment`] never pairs entries above a gate;
//! [`gated_assignment_per_group`] solves one gated problem per group of rows (per camera: one
//! camera gives a person at most one body).
//!
//! Matrices are flat, row-major `f64` slices of shape `[rows, cols]`.

use super::AssociationError;

/// One matched pair: `(row, col)`.
pub type Pair = (usize, usize);

/// A minimum-cost matching of `cost` `[rows, cols]` (finite entries): `min(rows, cols)` pairs,
/// sorted by row, like `scipy.optimize.linear_sum_assignment`.
pub fn linear_sum_assignment(cost: &[f64], rows: usize, cols: usize) -> Result<Vec<Pair>, AssociationError> {
    check_matrix(cost, rows, cols)?;
    if let Some(i) = cost.iter().position(|c| !c.is_finite()) {
        return Err(AssociationError::NotFinite { row: i / cols, col: i % cols, value: cost[i] });
    }
    if rows <= cols {
        return Ok(hungarian(cost, rows, cols));
    }
    let transposed: Vec<f64> = (0..cols * rows).map(|i| cost[(i % rows) * cols + i / rows]).collect();
    let mut pairs: Vec<Pair> = hungarian(&transposed, cols, rows).into_iter().map(|(c, r)| (r, c)).collect();
    pairs.sort_unstable();
    Ok(pairs)
}

/// A minimum-cost matching of `cost` `[rows, cols]` that never pairs an entry above `gate` or a
/// non-finite one; such rows and columns stay unmatched. Among the matchings with the most allowed
/// pairs it is the cheapest: forbidden pairs cost more than every allowed pair together, so the
/// optimum uses one only when nothing else is left, and those are removed from the result.
pub fn gated_assignment(cost: &[f64], rows: usize, cols: usize, gate: f64) -> Result<Vec<Pair>, AssociationError> {
    check_matrix(cost, rows, cols)?;
    let allowed = |c: f64| c.is_finite() && c <= gate;
    let allowed_sum: f64 = cost.iter().filter(|&&c| allowed(c)).map(|c| c.abs()).sum();
    let forbidden = allowed_sum * 2.0 + 1.0;
    let gated: Vec<f64> = cost.iter().map(|&c| if allowed(c) { c } else { forbidden }).collect();
    let pairs = linear_sum_assignment(&gated, rows, cols)?;
    Ok(pairs.into_iter().filter(|&(r, c)| allowed(cost[r * cols + c])).collect())
}

/// One [`gated_assignment`] per group of rows: rows with the same `group_of_row` value compete for
/// the columns, rows of different groups do not (the same column can take one row of each group).
/// Returns the column of each row, `None` when it stayed unmatched.
pub fn gated_assignment_per_group(
    cost: &[f64],
    rows: usize,
    cols: usize,
    group_of_row: &[i64],
    gate: f64,
) -> Result<Vec<Option<usize>>, AssociationError> {
    check_matrix(cost, rows, cols)?;
    if group_of_row.len() != rows {
        return Err(AssociationError::Length { what: "group_of_row", expected: rows, got: group_of_row.len() });
    }
    let mut col_of_row = vec![None; rows];
    let mut done = vec![false; rows];
    let mut members = Vec::with_capacity(rows);
    let mut sub = Vec::with_capacity(cost.len());
    for first in 0..rows {
        if done[first] {
            continue;
        }
        members.clear();
        members.extend((first..rows).filter(|&r| group_of_row[r] == group_of_row[first]));
        sub.clear();
        for &r in &members {
            done[r] = true;
            sub.extend_from_slice(&cost[r * cols..(r + 1) * cols]);
        }
        for (r, c) in gated_assignment(&sub, members.len(), cols, gate)? {
            col_of_row[members[r]] = Some(c);
        }
    }
    Ok(col_of_row)
}

fn check_matrix(cost: &[f64], rows: usize, cols: usize) -> Result<(), AssociationError> {
    if cost.len() == rows * cols {
        Ok(())
    } else {
        Err(AssociationError::Length { what: "cost", expected: rows * cols, got: cost.len() })
    }
}

/// Shortest augmenting paths with potentials, for `rows <= cols` and finite costs; pairs by row.
fn hungarian(cost: &[f64], rows: usize, cols: usize) -> Vec<Pair> {
    // 1-based as in the e-maxx formulation: column 0 is the virtual start, row 0 means "free".
    let mut u = vec![0.0f64; rows + 1];
    let mut v = vec![0.0f64; cols + 1];
    let mut row_of_col = vec![0usize; cols + 1];
    let mut way = vec![0usize; cols + 1];
    let mut min_to = vec![f64::INFINITY; cols + 1];
    let mut used = vec![false; cols + 1];
    for i in 1..=rows {
        row_of_col[0] = i;
        let mut j0 = 0;
        min_to.fill(f64::INFINITY);
        used.fill(false);
        loop {
            used[j0] = true;
            let i0 = row_of_col[j0];
            let (mut delta, mut j1) = (f64::INFINITY, 0);
            for j in 1..=cols {
                if used[j] {
                    continue;
                }
                let reduced = cost[(i0 - 1) * cols + (j - 1)] - u[i0] - v[j];
                if reduced < min_to[j] {
                    min_to[j] = reduced;
                    way[j] = j0;
                }
                if min_to[j] < delta {
                    delta = min_to[j];
                    j1 = j;
                }
            }
            if j1 == 0 {
                break; // unreachable with finite costs and rows <= cols; never loop forever
            }
            for j in 0..=cols {
                if used[j] {
                    u[row_of_col[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_to[j] -= delta;
                }
            }
            j0 = j1;
            if row_of_col[j0] == 0 {
                break;
            }
        }
        while j0 != 0 {
            let j1 = way[j0];
            row_of_col[j0] = row_of_col[j1];
            j0 = j1;
        }
    }
    let mut pairs: Vec<Pair> = (1..=cols).filter(|&j| row_of_col[j] != 0).map(|j| (row_of_col[j] - 1, j - 1)).collect();
    pairs.sort_unstable();
    pairs
}
