//! FRF synthesis from modal models (eqs. 4.41–4.43).
//!
//! Every form of modal superposition is, line by line,
//!
//! ```text
//! H(ω_k) = L · diag(d(ω_k)) · R        (p × r)(r × r)(r × q)
//! ```
//!
//! with `L` the mode shapes at the outputs, `R` the (transposed) shapes at
//! the inputs and `d_r(ω)` the modal receptance of mode `r`:
//!
//! - real modes, proportional viscous damping (eq. 4.41):
//!   `L = Φ_o`, `R = Φ_iᵀ`, `d_r = 1 / (ω_r² − ω² + 2iζ_r ω_r ω)`;
//!   structural damping uses `ω_r² (1 + iη_r)` in the denominator;
//! - complex modes, general viscous damping (eqs. 4.42–4.43): the `N` modes
//!   and their conjugates, `L = [Ψ_o, Ψ̄_o]`, `R = [Ψ_iᵀ; Ψ_iᴴ]`,
//!   `d = [1/(a_r (iω − λ_r)), 1/(ā_r (iω − λ̄_r))]`.
//!
//! Mobility and accelerance multiply `d` by `(iω)^k`. The modal receptances
//! are cheap (computed by the caller); the per-line work is one product of
//! `p × r × q` multiply-adds, run in parallel over lines. When the shapes
//! are real, the product is done as two real products (`L diag(Re d) R` and
//! `L diag(Im d) R`), half the arithmetic of a complex one.

use crate::error::{FbsError, Position, Result};
use crate::parallel::for_each_line;
use crate::stack::{all_finite, LinesMut, StackRef};
use crate::workspace;
use faer::linalg::matmul::matmul;
use faer::{c64, Accum, MatMut, MatRef, Par};

/// Mode shapes at the outputs and inputs, real or complex.
pub enum Shapes<'a> {
    /// `L` (p × r) and `R` (r × q), real.
    Real(MatRef<'a, f64>, MatRef<'a, f64>),
    /// `L` (p × r) and `R` (r × q), complex.
    Complex(MatRef<'a, c64>, MatRef<'a, c64>),
}

impl Shapes<'_> {
    fn dims(&self) -> (usize, usize, usize, usize) {
        match self {
            Shapes::Real(l, r) => (l.nrows(), l.ncols(), r.nrows(), r.ncols()),
            Shapes::Complex(l, r) => (l.nrows(), l.ncols(), r.nrows(), r.ncols()),
        }
    }
}

/// `out[k] = L diag(d[k]) R` for every line; `d` is `(n_lines, 1, r)`,
/// `out` `(n_lines, p, q)` C-contiguous.
pub fn modal_sum(
    shapes: &Shapes<'_>,
    d: &StackRef<'_>,
    out: &mut [c64],
    threads: usize,
) -> Result<()> {
    let (p, r, r2, q) = shapes.dims();
    if r != r2 {
        return Err(FbsError::shape(
            "shapes",
            format!("output shapes have {r} modes but input shapes have {r2}"),
        ));
    }
    let [nf, one, rd] = d.shape();
    if one != 1 || rd != r {
        return Err(FbsError::shape(
            "modal receptances",
            format!("must be (n_lines, {r}), got ({nf}, {rd})"),
        ));
    }
    if out.len() != nf * p * q {
        return Err(FbsError::shape(
            "out",
            "output buffer does not match (n_lines, p, q)",
        ));
    }
    check_shapes(shapes)?;
    let lines = LinesMut::new(out, nf);
    // Scale the smaller of L (p × r) and R (r × q) by d.
    let scale_left = p <= q;
    match shapes {
        Shapes::Complex(l, rm) => {
            let init = || {
                if scale_left {
                    workspace::mat::<c64>(p, r)
                } else {
                    workspace::mat::<c64>(r, q)
                }
            };
            for_each_line(nf, threads, init, |t, k| {
                d.check_line_finite("modal receptances", k)?;
                let dk = d.line(k);
                if scale_left {
                    for j in 0..r {
                        let s = dk[(0, j)];
                        for i in 0..p {
                            t[(i, j)] = l[(i, j)] * s;
                        }
                    }
                } else {
                    for j in 0..q {
                        for i in 0..r {
                            t[(i, j)] = dk[(0, i)] * rm[(i, j)];
                        }
                    }
                }
                let dst = crate::stack::row_major_mut(unsafe { lines.line(k) }, p, q);
                // (diag(d) Lᵀ) R or L (diag(d) R): the scaled side is the smaller one
                let (a, b) = if scale_left {
                    (t.as_ref(), *rm)
                } else {
                    (*l, t.as_ref())
                };
                matmul(dst, Accum::Replace, a, b, c64::new(1.0, 0.0), Par::Seq);
                finite_line(unsafe { lines.line(k) }, k)
            })
        }
        Shapes::Real(l, rm) => {
            let init = || {
                let (a, b) = if scale_left { (p, r) } else { (r, q) };
                Ok((workspace::mat::<f64>(a, b)?, workspace::mat::<f64>(a, b)?))
            };
            for_each_line(nf, threads, init, |(tre, tim), k| {
                d.check_line_finite("modal receptances", k)?;
                let dk = d.line(k);
                if scale_left {
                    for j in 0..r {
                        let s = dk[(0, j)];
                        for i in 0..p {
                            tre[(i, j)] = l[(i, j)] * s.re;
                            tim[(i, j)] = l[(i, j)] * s.im;
                        }
                    }
                } else {
                    for j in 0..q {
                        for i in 0..r {
                            let s = dk[(0, i)];
                            tre[(i, j)] = s.re * rm[(i, j)];
                            tim[(i, j)] = s.im * rm[(i, j)];
                        }
                    }
                }
                let (re, im) = split_complex(unsafe { lines.line(k) }, p, q);
                for (dst, t) in [(re, tre.as_ref()), (im, tim.as_ref())] {
                    let (a, b) = if scale_left { (t, *rm) } else { (*l, t) };
                    matmul(dst, Accum::Replace, a, b, 1.0, Par::Seq);
                }
                finite_line(unsafe { lines.line(k) }, k)
            })
        }
    }
}

/// Finite inputs whose sum overflows (shapes or receptances near the f64
/// limits) are an error naming the line, never an infinite FRF.
fn finite_line(dst: &[c64], line: usize) -> Result<()> {
    if crate::stack::all_finite_slice(dst) {
        Ok(())
    } else {
        Err(FbsError::Overflow {
            what: "the modal sum".into(),
            line,
        })
    }
}

/// Views of the real and imaginary parts of a row-major complex `(p, q)` buffer.
fn split_complex(data: &mut [c64], p: usize, q: usize) -> (MatMut<'_, f64>, MatMut<'_, f64>) {
    assert_eq!(data.len(), p * q);
    let base = data.as_mut_ptr() as *mut f64;
    // SAFETY: c64 is two f64 (re, im) — num_complex::Complex is repr(C); the
    // two views interleave (stride 2) and never overlap.
    unsafe {
        (
            MatMut::from_raw_parts_mut(base, p, q, 2 * q as isize, 2),
            MatMut::from_raw_parts_mut(base.add(1), p, q, 2 * q as isize, 2),
        )
    }
}

fn check_shapes(shapes: &Shapes<'_>) -> Result<()> {
    let bad = |what: &str, i: usize, j: usize| {
        Err(FbsError::NonFinite {
            arg: what.to_string(),
            at: Position {
                line: 0,
                row: i,
                col: j,
            },
            value: (f64::NAN, 0.0),
        })
    };
    match shapes {
        Shapes::Real(l, r) => {
            for (what, m) in [("output shapes", l), ("input shapes", r)] {
                for j in 0..m.ncols() {
                    for i in 0..m.nrows() {
                        if !m[(i, j)].is_finite() {
                            return bad(what, i, j);
                        }
                    }
                }
            }
        }
        Shapes::Complex(l, r) => {
            for (what, m) in [("output shapes", l), ("input shapes", r)] {
                if !all_finite(*m) {
                    let (i, j, _) = crate::stack::first_non_finite(*m).unwrap();
                    return bad(what, i, j);
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `out[k] = L diag(d_k) R` on every line, entry by entry.
    fn assert_modal_sum(out: &[c64], l: MatRef<'_, c64>, dd: &[c64], rm: MatRef<'_, c64>) {
        let (p, r, q) = (l.nrows(), l.ncols(), rm.ncols());
        for k in 0..dd.len() / r {
            for i in 0..p {
                for j in 0..q {
                    let want: c64 = (0..r).map(|m| l[(i, m)] * dd[k * r + m] * rm[(m, j)]).sum();
                    assert!((out[k * p * q + i * q + j] - want).norm() < 1e-12);
                }
            }
        }
    }
    use crate::linalg::tests::random_stack;
    use faer::Mat;

    #[test]
    fn real_and_complex_shapes_give_the_explicit_sum() {
        let (nf, p, r, q) = (5, 4, 3, 6);
        let lr = Mat::from_fn(p, r, |i, j| (i as f64 + 1.0) * 0.3 - j as f64 * 0.7);
        let rr = Mat::from_fn(r, q, |i, j| (i * j) as f64 * 0.1 - 0.4);
        let dd = random_stack([nf, 1, r], 3);
        let d = StackRef::from_slice(&dd, [nf, 1, r]);
        let mut out_r = vec![c64::new(0.0, 0.0); nf * p * q];
        modal_sum(&Shapes::Real(lr.as_ref(), rr.as_ref()), &d, &mut out_r, 2).unwrap();
        let lc = Mat::from_fn(p, r, |i, j| c64::new(lr[(i, j)], 0.0));
        let rc = Mat::from_fn(r, q, |i, j| c64::new(rr[(i, j)], 0.0));
        for (pp, qq) in [(p, q), (q, p)] {
            // exercise both scaling sides with complex shapes
            let l2 = Mat::from_fn(pp, r, |i, j| c64::new(i as f64 - j as f64, 0.5 * j as f64));
            let r2 = Mat::from_fn(r, qq, |i, j| c64::new(0.2 * i as f64, j as f64 - 1.0));
            let mut out_c = vec![c64::new(0.0, 0.0); nf * pp * qq];
            modal_sum(
                &Shapes::Complex(l2.as_ref(), r2.as_ref()),
                &d,
                &mut out_c,
                1,
            )
            .unwrap();
            assert_modal_sum(&out_c, l2.as_ref(), &dd, r2.as_ref());
        }
        assert_modal_sum(&out_r, lc.as_ref(), &dd, rc.as_ref());
    }

    #[test]
    fn bad_inputs_are_refused() {
        let l = Mat::from_fn(2, 3, |_, _| 1.0);
        let r = Mat::from_fn(2, 2, |_, _| 1.0);
        let dd = vec![c64::new(1.0, 0.0); 3];
        let d = StackRef::from_slice(&dd, [1, 1, 3]);
        let mut out = vec![c64::new(0.0, 0.0); 4];
        assert!(
            modal_sum(&Shapes::Real(l.as_ref(), r.as_ref()), &d, &mut out, 1)
                .unwrap_err()
                .to_string()
                .contains("modes")
        );
        let mut l = Mat::from_fn(2, 3, |_, _| 1.0);
        l[(1, 2)] = f64::NAN;
        let r = Mat::from_fn(3, 2, |_, _| 1.0);
        let e = modal_sum(&Shapes::Real(l.as_ref(), r.as_ref()), &d, &mut out, 1).unwrap_err();
        assert!(e.to_string().contains("output shapes"), "{e}");
    }
}
