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
use crate::workspace;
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

/// One side (rows or columns) of a transformation: the transformed indices
/// and their operator (`L`, `p × transformed.len()` for rows; `R`,
/// `transformed.len() × q` for columns; `None` for the identity), and the
/// indices passed through unchanged after them.
#[derive(Clone, Copy)]
pub struct Side<'a> {
    pub transformed: &'a [usize],
    pub op: Option<MatRef<'a, c64>>,
    pub passed: &'a [usize],
}

impl<'a> Side<'a> {
    /// Only transformed indices.
    pub fn new(transformed: &'a [usize], op: Option<MatRef<'a, c64>>) -> Self {
        Self {
            transformed,
            op,
            passed: &[],
        }
    }
    /// Width of the transformed part of the result.
    fn width(&self, rows: bool) -> usize {
        match self.op {
            None => self.transformed.len(),
            Some(m) if rows => m.nrows(),
            Some(m) => m.ncols(),
        }
    }
    fn check(&self, arg: &str, n: usize, rows: bool) -> Result<()> {
        check_indices(arg, self.transformed, n)?;
        check_indices(arg, self.passed, n)?;
        if let Some(m) = self.op {
            let (inner, name) = if rows {
                (m.ncols(), "left")
            } else {
                (m.nrows(), "right")
            };
            if inner != self.transformed.len() {
                return Err(FbsError::shape(
                    name,
                    format!(
                        "is {} × {} but {} {} are transformed",
                        m.nrows(),
                        m.ncols(),
                        self.transformed.len(),
                        if rows { "rows" } else { "columns" }
                    ),
                ));
            }
            check_finite(name, m)?;
        }
        Ok(())
    }
}

/// `out[k] = L · y[k][rows, cols] · R` for every line (see [`transform`]).
pub fn sandwich(
    y: &StackRef<'_>,
    rows: &[usize],
    left: Option<MatRef<'_, c64>>,
    cols: &[usize],
    right: Option<MatRef<'_, c64>>,
    out: &mut [c64],
    threads: usize,
) -> Result<()> {
    transform(
        y,
        &Side::new(rows, left),
        &Side::new(cols, right),
        out,
        threads,
    )
}

/// The block transformation of every line, written in one pass:
///
/// ```text
/// out[k] = [ L Y[rt, ct] R    L Y[rt, cp] ]
///          [ Y[rp, ct] R      Y[rp, cp]   ]
/// ```
///
/// (`rt`/`rp` the transformed/passed rows, `ct`/`cp` the columns). `out` is
/// C-contiguous `(n_lines, p + |rp|, q + |cp|)`. A non-finite value read is
/// an error naming the first offending line and its row/column in `y`.
pub fn transform(
    y: &StackRef<'_>,
    rows: &Side<'_>,
    cols: &Side<'_>,
    out: &mut [c64],
    threads: usize,
) -> Result<()> {
    let [nf, m, n] = y.shape();
    rows.check("rows", m, true)?;
    cols.check("cols", n, false)?;
    let (rt, rp, ct, cp) = (
        rows.transformed.len(),
        rows.passed.len(),
        cols.transformed.len(),
        cols.passed.len(),
    );
    let (p, q) = (rows.width(true), cols.width(false));
    let (nr, nc) = (p + rp, q + cp);
    if out.len() != nf * nr * nc {
        return Err(FbsError::shape(
            "out",
            format!("buffer of {} does not match ({nf}, {nr}, {nc})", out.len()),
        ));
    }
    if nr * nc == 0 {
        return Ok(());
    }
    // (L G) R costs p·rt·ct + p·ct·q multiply-adds, L (G R) rt·ct·q + p·rt·q.
    let left_first = p * ct * (rt + q) <= rt * q * (ct + p);
    let lines = LinesMut::new(out, nf);
    let init = || {
        let gt = workspace::mat::<c64>(rt, ct + cp)?; // Y[rt, ct ∪ cp]
        let gp = workspace::mat::<c64>(rp, ct)?; // Y[rp, ct]
        let t = match (rows.op, cols.op) {
            (Some(_), Some(_)) if left_first => workspace::mat::<c64>(p, ct)?,
            (Some(_), Some(_)) => workspace::mat::<c64>(rt, q)?,
            _ => Mat::<c64>::zeros(0, 0),
        };
        Ok((gt, gp, t))
    };
    let all_cols: Vec<usize> = cols
        .transformed
        .iter()
        .chain(cols.passed)
        .copied()
        .collect();
    for_each_line(nf, threads, init, |(gt, gp, t), k| {
        let yk = y.line(k);
        let bad = |i: usize, j: usize, v: c64| FbsError::NonFinite {
            arg: "FRF".into(),
            at: Position {
                line: k,
                row: i,
                col: j,
            },
            value: (v.re, v.im),
        };
        gather(yk, rows.transformed, &all_cols, gt.as_mut()).map_err(|(i, j, v)| bad(i, j, v))?;
        gather(yk, rows.passed, cols.transformed, gp.as_mut()).map_err(|(i, j, v)| bad(i, j, v))?;
        // SAFETY: each line is handed to exactly one task.
        let mut dst = row_major_mut(unsafe { lines.line(k) }, nr, nc);
        // passed × passed: straight from y
        gather(
            yk,
            rows.passed,
            cols.passed,
            dst.rb_mut().submatrix_mut(p, q, rp, cp),
        )
        .map_err(|(i, j, v)| bad(i, j, v))?;
        let (top, bottom) = dst.split_at_row_mut(p);
        let (tt, tp) = top.split_at_col_mut(q);
        let (pt, _) = bottom.split_at_col_mut(q);
        apply(
            tt,
            rows.op,
            gt.as_ref().subcols(0, ct),
            cols.op,
            t.as_mut(),
            left_first,
        );
        apply(
            tp,
            rows.op,
            gt.as_ref().subcols(ct, cp),
            None,
            t.as_mut(),
            left_first,
        );
        apply(pt, None, gp.as_ref(), cols.op, t.as_mut(), left_first);
        // finite inputs whose products overflow: an error, never an infinite FRF
        if crate::stack::all_finite_slice(unsafe { lines.line(k) }) {
            Ok(())
        } else {
            Err(FbsError::Overflow {
                what: "the transformed FRF".into(),
                line: k,
            })
        }
    })
}

/// `dst = y[rows, cols]`, or the first non-finite value read (its position in `y`).
fn gather(
    y: MatRef<'_, c64>,
    rows: &[usize],
    cols: &[usize],
    mut dst: MatMut<'_, c64>,
) -> std::result::Result<(), (usize, usize, c64)> {
    let mut finite = true;
    for (a, &i) in rows.iter().enumerate() {
        for (b, &j) in cols.iter().enumerate() {
            let v = y[(i, j)];
            finite &= v.re.is_finite() & v.im.is_finite();
            dst[(a, b)] = v;
        }
    }
    if finite {
        return Ok(());
    }
    for &i in rows {
        for &j in cols {
            let v = y[(i, j)];
            if !(v.re.is_finite() && v.im.is_finite()) {
                return Err((i, j, v));
            }
        }
    }
    Ok(())
}

fn apply(
    mut dst: MatMut<'_, c64>,
    left: Option<MatRef<'_, c64>>,
    g: MatRef<'_, c64>,
    right: Option<MatRef<'_, c64>>,
    mut t: MatMut<'_, c64>,
    left_first: bool,
) {
    if dst.nrows() * dst.ncols() == 0 {
        return;
    }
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
            sandwich(
                &y,
                &rows,
                Some(l.as_ref()),
                &cols,
                Some(rm.as_ref()),
                &mut out,
                2,
            )
            .unwrap();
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
    fn block_form_passes_channels_through() {
        let (nf, m, n) = (3, 5, 4);
        let data: Vec<c64> = (0..nf * m * n)
            .map(|x| val(x / (m * n), (x / n) % m, x % n))
            .collect();
        let y = StackRef::from_slice(&data, [nf, m, n]);
        let l = Mat::<c64>::from_fn(2, 2, |i, j| c64::new(1.0 + i as f64, j as f64));
        let rm = Mat::<c64>::from_fn(2, 3, |i, j| c64::new(j as f64 - i as f64, 0.5));
        let rows = Side {
            transformed: &[3, 1],
            op: Some(l.as_ref()),
            passed: &[0, 4],
        };
        let cols = Side {
            transformed: &[2, 0],
            op: Some(rm.as_ref()),
            passed: &[3],
        };
        let (nr, nc) = (4, 4);
        let mut out = vec![c64::new(0.0, 0.0); nf * nr * nc];
        transform(&y, &rows, &cols, &mut out, 2).unwrap();
        // the dense reference: L ⊕ I and R ⊕ I around Y[[3,1,0,4], [2,0,3]]
        let rr = [3usize, 1, 0, 4];
        let cc = [2usize, 0, 3];
        let big_l = Mat::<c64>::from_fn(4, 4, |i, j| match (i < 2, j < 2) {
            (true, true) => l[(i, j)],
            (false, false) if i == j => c64::new(1.0, 0.0),
            _ => c64::new(0.0, 0.0),
        });
        let big_r = Mat::<c64>::from_fn(3, 4, |i, j| match (i < 2, j < 3) {
            (true, true) => rm[(i, j)],
            (false, false) => c64::new(1.0, 0.0),
            _ => c64::new(0.0, 0.0),
        });
        for k in 0..nf {
            for a in 0..nr {
                for b in 0..nc {
                    let mut want = c64::new(0.0, 0.0);
                    for (ri, &i) in rr.iter().enumerate() {
                        for (ci, &j) in cc.iter().enumerate() {
                            want += big_l[(a, ri)] * val(k, i, j) * big_r[(ci, b)];
                        }
                    }
                    let got = out[(k * nr + a) * nc + b];
                    assert!(
                        (got - want).norm() <= 1e-9 * want.norm().max(1.0),
                        "{k} {a} {b}"
                    );
                }
            }
        }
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
