//! Compatibility and equilibrium operators `Bu`, `Bf` (m × n).
//!
//! In LM-FBS, `Bu u = 0` states interface compatibility and `Bfᵀ λ` the
//! interface forces; both are usually *signed Boolean*: each row holds a
//! `+1` on a DoF of one substructure and a `−1` on the matching DoF of the
//! other (or a single `1` for a connection to ground). Multiplying by such a
//! matrix is a gather and a difference, so a sparse-row operator is applied
//! as index lists with weights and never as a dense product
//! ([`Constraint::Sparse`]). A general dense `B` (e.g. a weighted, reduced
//! interface) is kept dense and applied with matrix products when its rows
//! are too full for gathers to pay off ([`Constraint::Dense`]).

use crate::error::{FbsError, Result};
use faer::{c64, Mat, MatRef};

/// A constraint row entry: the DoF (global column) and its weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Entry {
    pub dof: usize,
    pub weight: c64,
}

/// An `m × n` operator as sparse rows or a dense matrix.
#[derive(Clone, Debug)]
pub enum Constraint {
    Sparse {
        n_cols: usize,
        rows: Vec<Vec<Entry>>,
    },
    Dense(Mat<c64>),
}

impl Constraint {
    /// From a row-major dense `(m, n)` matrix: sparse rows when that is
    /// cheaper (signed Boolean or a few entries per row), dense otherwise.
    pub fn from_dense(name: &str, m: usize, n: usize, data: &[c64]) -> Result<Self> {
        if data.len() != m * n {
            return Err(FbsError::shape(name, "buffer does not match (m, n)"));
        }
        check_finite(name, data, n)?;
        let mut rows = Vec::with_capacity(m);
        let mut nnz = 0usize;
        for i in 0..m {
            let row: Vec<Entry> = (0..n)
                .filter(|&j| data[i * n + j] != c64::new(0.0, 0.0))
                .map(|j| Entry {
                    dof: j,
                    weight: data[i * n + j],
                })
                .collect();
            nnz += row.len();
            rows.push(row);
        }
        // Gathers cost about (nnz/m)² per interface entry, the dense products
        // about n²/m: keep rows sparse while they are the cheaper of the two.
        let per_row = nnz as f64 / m.max(1) as f64;
        if per_row * per_row <= (n * n) as f64 / m.max(1) as f64 {
            Ok(Constraint::Sparse { n_cols: n, rows })
        } else {
            Ok(Constraint::Dense(Mat::from_fn(m, n, |i, j| {
                data[i * n + j]
            })))
        }
    }

    /// From compressed sparse rows (`indptr` of length m + 1).
    pub fn from_csr(
        name: &str,
        m: usize,
        n: usize,
        indptr: &[usize],
        indices: &[usize],
        weights: &[c64],
    ) -> Result<Self> {
        if m.checked_add(1) != Some(indptr.len())
            || indptr[0] != 0
            || indptr[m] != indices.len()
            || indices.len() != weights.len()
        {
            return Err(FbsError::shape(name, "inconsistent sparse (CSR) arrays"));
        }
        if indptr.windows(2).any(|w| w[0] > w[1]) {
            return Err(FbsError::shape(name, "CSR indptr is not non-decreasing"));
        }
        check_finite(name, weights, 1)?;
        let mut rows = Vec::with_capacity(m);
        for i in 0..m {
            let (a, b) = (indptr[i], indptr[i + 1]);
            if a > b {
                return Err(FbsError::shape(name, "CSR indptr is not non-decreasing"));
            }
            let mut row = Vec::with_capacity(b - a);
            for t in a..b {
                if indices[t] >= n {
                    return Err(FbsError::shape(
                        name,
                        format!("row {i} refers to DoF {} but Y has {n} DoFs", indices[t]),
                    ));
                }
                if weights[t] != c64::new(0.0, 0.0) {
                    row.push(Entry {
                        dof: indices[t],
                        weight: weights[t],
                    });
                }
            }
            rows.push(row);
        }
        Ok(Constraint::Sparse { n_cols: n, rows })
    }

    pub fn nrows(&self) -> usize {
        match self {
            Constraint::Sparse { rows, .. } => rows.len(),
            Constraint::Dense(b) => b.nrows(),
        }
    }

    pub fn ncols(&self) -> usize {
        match self {
            Constraint::Sparse { n_cols, .. } => *n_cols,
            Constraint::Dense(b) => b.ncols(),
        }
    }

    pub fn is_sparse(&self) -> bool {
        matches!(self, Constraint::Sparse { .. })
    }

    /// Every entry is 0 or ±1.
    pub fn is_signed_boolean(&self) -> bool {
        let unit = |w: c64| w.im == 0.0 && (w.re == 1.0 || w.re == -1.0);
        match self {
            Constraint::Sparse { rows, .. } => rows.iter().flatten().all(|e| unit(e.weight)),
            Constraint::Dense(_) => false,
        }
    }

    /// A dense copy (for the dense coupling path).
    pub fn to_dense(&self) -> Mat<c64> {
        match self {
            Constraint::Dense(b) => b.clone(),
            Constraint::Sparse { n_cols, rows } => {
                let mut b = Mat::zeros(rows.len(), *n_cols);
                for (i, row) in rows.iter().enumerate() {
                    for e in row {
                        b[(i, e.dof)] += e.weight;
                    }
                }
                b
            }
        }
    }

    /// The DoFs the operator touches.
    pub fn support(&self) -> Vec<bool> {
        let mut used = vec![false; self.ncols()];
        match self {
            Constraint::Sparse { rows, .. } => {
                rows.iter().flatten().for_each(|e| used[e.dof] = true)
            }
            Constraint::Dense(b) => {
                for j in 0..b.ncols() {
                    used[j] = (0..b.nrows()).any(|i| b[(i, j)] != c64::new(0.0, 0.0));
                }
            }
        }
        used
    }

    /// Dense view (only for `Dense`).
    pub fn dense(&self) -> Option<MatRef<'_, c64>> {
        match self {
            Constraint::Dense(b) => Some(b.as_ref()),
            _ => None,
        }
    }
}

fn check_finite(name: &str, data: &[c64], ncols: usize) -> Result<()> {
    if let Some(t) = data
        .iter()
        .position(|z| !(z.re.is_finite() && z.im.is_finite()))
    {
        return Err(FbsError::non_finite(
            name,
            format!(
                "is not finite at index ({}, {})",
                t / ncols.max(1),
                t % ncols.max(1)
            ),
            None,
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(x: f64) -> c64 {
        c64::new(x, 0.0)
    }

    #[test]
    fn malformed_csr_is_an_error_not_a_panic() {
        // indptr ends right but goes down on the way: rows would overrun `indices`
        let e =
            Constraint::from_csr("Bu", 2, 2, &[0, 5, 2], &[0, 1], &[c(1.), c(-1.)]).unwrap_err();
        assert!(e.to_string().contains("non-decreasing"), "{e}");
        // m + 1 overflows
        assert!(Constraint::from_csr("Bu", usize::MAX, 2, &[], &[], &[]).is_err());
    }

    #[test]
    fn signed_boolean_becomes_sparse_rows() {
        // two constraints between DoFs (0, 3) and (1, 4)
        let b = [
            c(1.),
            c(0.),
            c(0.),
            c(-1.),
            c(0.),
            c(0.),
            c(1.),
            c(0.),
            c(0.),
            c(-1.),
        ];
        let op = Constraint::from_dense("Bu", 2, 5, &b).unwrap();
        assert!(op.is_sparse() && op.is_signed_boolean());
        assert_eq!(op.support(), vec![true, true, false, true, true]);
        let d = op.to_dense();
        assert_eq!(d[(1, 4)], c(-1.));
    }

    #[test]
    fn full_rows_stay_dense() {
        let b: Vec<c64> = (0..2 * 4).map(|k| c(k as f64 + 1.0)).collect();
        let op = Constraint::from_dense("B", 2, 4, &b).unwrap();
        assert!(!op.is_sparse());
    }

    #[test]
    fn csr_out_of_range_is_an_error() {
        let e = Constraint::from_csr("Bu", 1, 3, &[0, 1], &[5], &[c(1.)]).unwrap_err();
        assert!(e.to_string().contains("DoF 5"));
    }
}
