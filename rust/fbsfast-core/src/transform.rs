//! Constant left/right transformations of FRF stacks, line by line.
//!
//! The virtual point transformation (VPT) and its consistency filters are,
//! on every line,
//!
//! ```text
//! out(ω_k) = L · Y(ω_k)[rows, cols] · R        (p × r)(r × c)(c × q)
//! ```
//!
//! with `L = T_u` (the weighted pseudo-inverse of the displacement IDMs),
//! `R = T_f` (of the force IDMs), or the filters `F_u = R_u T_u` and
//! `T_f R_fᵀ`. `L` and `R` are frequency independent; either may be absent
//! (the identity), which makes the call a parallel gather of a sub-block.
//! The rows and columns are gathered once per line into a workspace, so the
//! input may have any strides, and the two products are done in the cheaper
//! order.

use crate::error::{FbsError, Position, Result};
use crate::parallel::for_each_line;
use crate::stack::{first_non_finite, row_major_mut, LinesMut, StackRef};
use faer::linalg::matmul::matmul;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, Mat, MatMut, MatRef, Par};

/// Check that every index is below `n`.
fn check_indices(arg: &str, idx: &[usize], n: usize) -> Result<()> {
    match idx.iter().position(|&i| i >= n) {
        None => Ok(()),
        Some(p) => Err(FbsError::shape(
            arg,
            format!("index {} at position {p} is out of range for {n}", idx[p]),
        )),
    }
}

fn check_finite(arg: &str, m: MatRef<'_, c64>) -> Result<()> {
    match first_non_finite(m) {
        None => Ok(()),
        Some((row, col, v)) => Err(FbsError::NonFinite {
            arg: arg.to_string(),
            at: Position { line: 0, row, col },
            value: (v.re, v.im),
        }),
    }
}

/// `out[k] = L · y[k][rows, cols] · R` for every line.
///
/// `left` is `(p, rows.len())` and `right` `(cols.len(), q)`; `None` stands
/// for the identity (`p = rows.len()`, `q = cols.len()`). `out` is the
/// C-contiguous `(n_lines, p, q)` buffer. A non-finite value in the gathered
/// block is an error naming the first offending line (and its row/column in
/// `y`).
pub fn sandwich(
    y: &StackRef<'_>,
    rows: &[usize],
    left: Option<MatRef<'_, c64>>,
    cols: &[usize],
    right: Option<MatRef<'_, c64>>,
    out: &mut [c64],
    threads: usize,
) -> Result<()> {
    let [nf, m, n] = y.shape();
    check_indices("rows", rows, m)?;
    check_indices("cols", cols, n)?;
    let (r, c) = (rows.len(), cols.len());
    if let Some(l) = left {
        if l.ncols() != r {
            return Err(FbsError::shape(
                "left",
                format!("has {} columns but {r} rows are selected", l.ncols()),
            ));
        }
        check_finite("left", l)?;
    }
    if let Some(rm) = right {
        if rm.nrows() != c {
            return Err(FbsError::shape(
                "right",
                format!("has {} rows but {c} columns are selected", rm.nrows()),
            ));
        }
        check_finite("right", rm)?;
    }
    let p = left.map_or(r, |l| l.nrows());
    let q = right.map_or(c, |rm| rm.ncols());
    if out.len() != nf * p * q {
        return Err(FbsError::shape(
            "out",
            format!("buffer of {} does not match ({nf}, {p}, {q})", out.len()),
        ));
    }
    if p * q == 0 {
        return Ok(());
    }
    // (L Y) R costs p·r·c + p·c·q multiply-adds, L (Y R) r·c·q + p·r·q.
    let left_first = p * c * (r + q) <= r * q * (c + p);
    let lines = LinesMut::new(out, nf);
    let init = || {
        let g = Mat::<c64>::zeros(r, c);
        let t = match (left, right) {
            (Some(_), Some(_)) if left_first => Mat::<c64>::zeros(p, c),
            (Some(_), Some(_)) => Mat::<c64>::zeros(r, q),
            _ => Mat::<c64>::zeros(0, 0),
        };
        (g, t)
    };
    for_each_line(nf, threads, init, |(g, t), k| {
        let yk = y.line(k);
        for (a, &i) in rows.iter().enumerate() {
            for (b, &j) in cols.iter().enumerate() {
                g[(a, b)] = yk[(i, j)];
            }
        }
        if let Some((a, b, v)) = first_non_finite(g.as_ref()) {
            return Err(FbsError::NonFinite {
                arg: "FRF".into(),
                at: Position {
                    line: k,
                    row: rows[a],
                    col: cols[b],
                },
                value: (v.re, v.im),
            });
        }
        // SAFETY: each line is handed to exactly one task.
        let dst = row_major_mut(unsafe { lines.line(k) }, p, q);
        apply(dst, left, g.as_ref(), right, t.as_mut(), left_first);
        Ok(())
    })
}

fn apply(
    mut dst: MatMut<'_, c64>,
    left: Option<MatRef<'_, c64>>,
    g: MatRef<'_, c64>,
    right: Option<MatRef<'_, c64>>,
    mut t: MatMut<'_, c64>,
    left_first: bool,
) {
    let one = c64::new(1.0, 0.0);
    match (left, right) {
        (None, None) => dst.copy_from(g),
        (Some(l), None) => matmul(dst, Accum::Replace, l, g, one, Par::Seq),
        (None, Some(rm)) => matmul(dst, Accum::Replace, g, rm, one, Par::Seq),
        (Some(l), Some(rm)) => {
            if left_first {
                matmul(t.rb_mut(), Accum::Replace, l, g, one, Par::Seq);
                matmul(dst, Accum::Replace, t.rb(), rm, one, Par::Seq);
            } else {
                matmul(t.rb_mut(), Accum::Replace, g, rm, one, Par::Seq);
                matmul(dst, Accum::Replace, l, t.rb(), one, Par::Seq);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn val(k: usize, i: usize, j: usize) -> c64 {
        c64::new((k * 100 + i * 10 + j) as f64, (i as f64) - (j as f64))
    }

    #[test]
    fn matches_naive_products_any_order() {
        let (nf, m, n) = (5, 6, 7);
        let data: Vec<c64> = (0..nf * m * n)
            .map(|x| val(x / (m * n), (x / n) % m, x % n))
            .collect();
        let y = StackRef::from_slice(&data, [nf, m, n]);
        let rows = [4, 0, 2];
        let cols = [6, 1, 3, 5];
        let l = Mat::<c64>::from_fn(2, 3, |i, j| c64::new(1.0 + i as f64, j as f64 - 0.5));
        // q = 9 > c = 4 forces the L-first order; q = 1 the other.
        for q in [1usize, 9] {
            let rm = Mat::<c64>::from_fn(4, q, |i, j| c64::new(i as f64 * 0.3, 1.0 - j as f64));
            let mut out = vec![c64::new(0.0, 0.0); nf * 2 * q];
            sandwich(&y, &rows, Some(l.as_ref()), &cols, Some(rm.as_ref()), &mut out, 2).unwrap();
            for k in 0..nf {
                for a in 0..2 {
                    for b in 0..q {
                        let mut want = c64::new(0.0, 0.0);
                        for (ri, &i) in rows.iter().enumerate() {
                            for (ci, &j) in cols.iter().enumerate() {
                                want += l[(a, ri)] * val(k, i, j) * rm[(ci, b)];
                            }
                        }
                        let got = out[(k * 2 + a) * q + b];
                        assert!((got - want).norm() <= 1e-9 * want.norm().max(1.0));
                    }
                }
            }
        }
        // identity on both sides: a gather
        let mut out = vec![c64::new(0.0, 0.0); nf * 3 * 4];
        sandwich(&y, &rows, None, &cols, None, &mut out, 1).unwrap();
        assert_eq!(out[(2 * 3 + 1) * 4 + 2], val(2, 0, 3));
    }

    #[test]
    fn errors_name_the_argument_and_line() {
        let (nf, m, n) = (3, 2, 2);
        let mut data: Vec<c64> = vec![c64::new(1.0, 0.0); nf * m * n];
        data[2 * m * n + 1] = c64::new(f64::NAN, 0.0);
        let y = StackRef::from_slice(&data, [nf, m, n]);
        let mut out = vec![c64::new(0.0, 0.0); nf * 4];
        let e = sandwich(&y, &[0, 1], None, &[0, 1], None, &mut out, 2).unwrap_err();
        assert_eq!(e.line(), Some(2));
        let e = sandwich(&y, &[0, 2], None, &[0, 1], None, &mut out, 1).unwrap_err();
        assert!(e.to_string().contains("rows"));
        let l = Mat::<c64>::zeros(2, 3);
        let e = sandwich(&y, &[0, 1], Some(l.as_ref()), &[0, 1], None, &mut out, 1).unwrap_err();
        assert!(e.to_string().contains("left"));
    }
}
