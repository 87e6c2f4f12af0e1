//! System Equivalent Model Mixing (SEMM), one fused pass per line.
//!
//! With the parent `Y` (the numerical model, `n_o × n_i` per line), the
//! overlay's channels `b_o` and impacts `b_i` (positions in `Y`), the
//! overlay `Y_ov` (`|b_o| × |b_i|`) and `D = Y[b_o, b_i] − Y_ov`
//! (Klaassen et al., MSSP 105, 2018):
//!
//! ```text
//! fully extended (eq. 31):  Y_SEMM = Y − (Y · Y[b_o, :]⁺ D) · (Y[:, b_i]⁺ Y)
//! basic (eq. 21):           Y_SEMM = Y − (Y[:, b_i] · Y_rem⁺ D) · (Y_rem⁺ Y[b_o, :]),  Y_rem = Y[b_o, b_i]
//! ```
//!
//! Every factor is formed in the line's workspace straight from `Y` (no
//! gathered copies of the operators in memory); each pseudo-inverse goes
//! through a [`Factorizer`] (the policy of every kernel: a certified QR for
//! a full-rank rectangular operator, the truncated SVD otherwise), and the
//! products are ordered through the thin `|b_i|` side. Optional per-line
//! channel weights `√w` scale the compatibility equations' rows (of `Y_rem`
//! or `Y[b_o, :]`, `D` and, for basic SEMM, `Y[b_o, :]`). A subset of the
//! hybrid model's rows and columns may be asked for (expansion).

use crate::error::{FbsError, Result};
use crate::factor::{Factorizer, SolveOptions};
use crate::parallel::for_each_line;
use crate::stack::{all_finite_slice, row_major_mut, LinesMut, StackRef};
use crate::workspace;
use faer::linalg::matmul::matmul;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, Mat, Par};

/// The SEMM type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Basic,
    /// Fully extended; its SVD-filtered form is the same with truncating
    /// options for the two operators.
    FullyExtended,
}

/// The index sets of a SEMM: the overlay's channels and impacts in the
/// parent, and the rows and columns of the hybrid model computed.
pub struct Positions<'a> {
    pub channels: &'a [usize],
    pub impacts: &'a [usize],
    pub rows: &'a [usize],
    pub cols: &'a [usize],
}

struct Work {
    /// Factors of the compatibility operator (`Y_rem` for basic SEMM).
    comp: Factorizer,
    /// Factors of the equilibrium operator (fully extended only).
    eq: Option<Factorizer>,
    a: Mat<c64>,
    d: Mat<c64>,
    e: Mat<c64>,
    qm: Mat<c64>,
    x: Mat<c64>,
    b: Mat<c64>,
    p: Mat<c64>,
    /// `Y[rows, :]` (or `Y[rows, b_i]`) and `Y[:, cols]` where they are not
    /// the whole line.
    yr: Mat<c64>,
    yc: Mat<c64>,
    /// The positions among `cols` of the columns solved for.
    rest: Vec<usize>,
    /// `P B` of those columns.
    pb: Mat<c64>,
}

fn every(idx: &[usize], n: usize) -> bool {
    idx.len() == n && idx.iter().enumerate().all(|(i, &c)| i == c)
}

/// The hybrid model `Y_SEMM[rows, cols]` of every line into `out`
/// `(n_lines, |rows|, |cols|)` (C order). `root_weights` `(n_lines,
/// |b_o|)` C order, `√w`, optional. `comp` and `eq` are the options of the
/// two operators' pseudo-inverses (`eq` unused by basic SEMM).
#[allow(clippy::too_many_arguments)]
pub fn semm(
    y: &StackRef<'_>,
    overlay: &StackRef<'_>,
    at: &Positions<'_>,
    kind: Kind,
    root_weights: Option<&[f64]>,
    comp: &SolveOptions,
    eq: &SolveOptions,
    out: &mut [c64],
    threads: usize,
) -> Result<()> {
    comp.truncation.validate()?;
    eq.truncation.validate()?;
    let [nf, no, ni] = y.shape();
    let [nfo, nc, nm] = overlay.shape();
    let (ob, ib) = (at.channels, at.impacts);
    if nfo != nf || nc != ob.len() || nm != ib.len() {
        return Err(FbsError::shape(
            "overlay",
            format!(
                "is ({nfo}, {nc}, {nm}); expected ({nf}, {}, {}): the parent's lines, the channels and impacts",
                ob.len(),
                ib.len()
            ),
        ));
    }
    for (name, idx, bound) in [
        ("channels", ob, no),
        ("impacts", ib, ni),
        ("rows", at.rows, no),
        ("cols", at.cols, ni),
    ] {
        if let Some(&i) = idx.iter().find(|&&i| i >= bound) {
            return Err(FbsError::shape(
                name,
                format!("position {i} is outside the parent's {bound}"),
            ));
        }
    }
    if let Some(w) = root_weights {
        if w.len() != nf * nc {
            return Err(FbsError::shape(
                "weights",
                format!("{} values for ({nf}, {nc})", w.len()),
            ));
        }
        if let Some(i) = w.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(FbsError::invalid(
                "weights",
                format!(
                    "must be finite and >= 0 (line {}, channel {})",
                    i / nc.max(1),
                    i % nc.max(1)
                ),
            ));
        }
    }
    let (nr, ncol) = (at.rows.len(), at.cols.len());
    if out.len() != nf * nr * ncol {
        return Err(FbsError::shape(
            "out",
            "buffer does not match (n_lines, rows, cols)",
        ));
    }
    if nf == 0 {
        return Ok(());
    }
    let full = kind == Kind::FullyExtended;
    // the compatibility operator: Y[b_o, :] (fully extended) or Y_rem
    let an = if full { ni } else { nm };
    let lines = LinesMut::new(out, nf);
    let (rows_all, cols_all) = (every(at.rows, no), every(at.cols, ni));
    // the impact index of each parent column (usize::MAX: not an impact)
    let mut impact_of = vec![usize::MAX; ni];
    for (k, &c) in ib.iter().enumerate() {
        impact_of[c] = k;
    }
    let yr_shape = match (full, rows_all) {
        (true, true) => (0, 0),
        (true, false) => (nr, ni),
        (false, _) => (nr, nm),
    };
    let init = || {
        Ok(Work {
            comp: Factorizer::new(nc, an, nm.max(ncol), *comp)?,
            eq: if full {
                Some(Factorizer::new(no, nm, ncol, *eq)?)
            } else {
                None
            },
            a: workspace::mat(nc, an)?,
            d: workspace::mat(nc, nm)?,
            e: workspace::mat(if full { no } else { 0 }, nm)?,
            qm: workspace::mat(if full { 0 } else { nc }, ncol)?,
            x: workspace::mat(an, nm)?,
            b: workspace::mat(nm, ncol)?,
            p: workspace::mat(nr, nm)?,
            yr: workspace::mat(yr_shape.0, yr_shape.1)?,
            yc: workspace::mat(if full { no } else { 0 }, ncol)?,
            rest: workspace::vec(ncol, 0usize)?,
            pb: workspace::mat(if full { nr } else { 0 }, ncol)?,
        })
    };
    let one = c64::new(1.0, 0.0);
    for_each_line(nf, threads, init, |w, line| {
        y.check_line_finite("numerical", line)?;
        overlay.check_line_finite("overlay", line)?;
        let yl = y.line(line);
        let ovl = overlay.line(line);
        let sw = root_weights.map(|r| &r[line * nc..(line + 1) * nc]);
        let g = |k: usize| sw.map_or(1.0, |s| s[k]);
        // the compatibility equations (rows by √w) and D = Y[b_o, b_i] − Y_ov
        for (k, &r) in ob.iter().enumerate() {
            let gk = g(k);
            for (j, &c) in ib.iter().enumerate() {
                w.d[(k, j)] = (yl[(r, c)] - ovl[(k, j)]) * gk;
            }
            if full {
                for c in 0..ni {
                    w.a[(k, c)] = yl[(r, c)] * gk;
                }
            } else {
                for (j, &c) in ib.iter().enumerate() {
                    w.a[(k, j)] = yl[(r, c)] * gk;
                }
            }
        }
        let what = "the SEMM correction";
        // X = A⁺ D
        let li = w.comp.factor(w.a.as_ref(), line)?;
        let Work {
            comp: fc,
            eq: fe,
            a,
            d,
            e,
            qm,
            x,
            b,
            p,
            yr,
            yc,
            rest,
            pb,
        } = w;
        fc.apply_or_refactor(li, a.as_ref(), line, what, |f| {
            f.solve_right(d.as_ref(), x.as_mut());
            Ok(x.col_iter()
                .all(|c| c.iter().all(|z| z.re.is_finite() && z.im.is_finite())))
        })?;
        // (columns solved, whether the impacts' columns are the identity's)
        let mut split = None;
        // B = E⁺ Q: the equilibrium operator Y[:, b_i] applied to Y[:, cols]
        // (fully extended), or Y_rem⁺ (√w Y[b_o, cols]) (basic)
        if let Some(fe) = fe {
            for (j, &c) in ib.iter().enumerate() {
                for r in 0..no {
                    e[(r, j)] = yl[(r, c)];
                }
            }
            let li = fe.factor(e.as_ref(), line)?;
            // Y[:, b_i] is the operator itself: where nothing is truncated,
            // its columns of E⁺ Y are exactly the identity's, and only the
            // other columns are solved for
            let exact = li.rank == nm;
            let mut n_rest = 0;
            for (j, &c) in at.cols.iter().enumerate() {
                if exact && impact_of[c] != usize::MAX {
                    continue;
                }
                rest[n_rest] = j;
                for r in 0..no {
                    yc[(r, n_rest)] = yl[(r, c)];
                }
                n_rest += 1;
            }
            let q = yc.as_ref().subcols(0, n_rest);
            let mut br = b.as_mut().subcols_mut(0, n_rest);
            fe.apply_or_refactor(li, e.as_ref(), line, what, |f| {
                f.solve_right(q, br.rb_mut());
                Ok(br
                    .rb()
                    .col_iter()
                    .all(|c| c.iter().all(|z| z.re.is_finite() && z.im.is_finite())))
            })?;
            split = Some((n_rest, exact));
        } else {
            for (k, &r) in ob.iter().enumerate() {
                let gk = g(k);
                for (j, &c) in at.cols.iter().enumerate() {
                    qm[(k, j)] = yl[(r, c)] * gk;
                }
            }
            fc.solve_right(qm.as_ref(), b.as_mut());
        }
        // P = Y[rows, :] X (fully extended) or Y[rows, b_i] X (basic)
        let left = if full && rows_all {
            yl
        } else {
            for (i, &r) in at.rows.iter().enumerate() {
                if full {
                    for c in 0..ni {
                        yr[(i, c)] = yl[(r, c)];
                    }
                } else {
                    for (k, &c) in ib.iter().enumerate() {
                        yr[(i, k)] = yl[(r, c)];
                    }
                }
            }
            yr.as_ref()
        };
        matmul(p.as_mut(), Accum::Replace, left, x.as_ref(), one, Par::Seq);
        // SAFETY: the driver hands out each line once.
        let dst = unsafe { lines.line(line) };
        let mut o = row_major_mut(dst, nr, ncol);
        if rows_all && cols_all {
            o.copy_from(yl);
        } else {
            for (i, &r) in at.rows.iter().enumerate() {
                for (j, &c) in at.cols.iter().enumerate() {
                    o[(i, j)] = yl[(r, c)];
                }
            }
        }
        match split {
            Some((n_rest, exact)) => {
                // Y − P B with B's solved columns compact in b and, where
                // exact, the impacts' columns of B the identity's: P itself
                let mut t = pb.as_mut().subcols_mut(0, n_rest);
                matmul(
                    t.rb_mut(),
                    Accum::Replace,
                    p.rb(),
                    b.rb().subcols(0, n_rest),
                    one,
                    Par::Seq,
                );
                for (k, &j) in rest[..n_rest].iter().enumerate() {
                    for i in 0..nr {
                        o[(i, j)] -= t[(i, k)];
                    }
                }
                if exact {
                    for (j, &c) in at.cols.iter().enumerate() {
                        let k = impact_of[c];
                        if k != usize::MAX {
                            for i in 0..nr {
                                o[(i, j)] -= p[(i, k)];
                            }
                        }
                    }
                }
            }
            None => matmul(o, Accum::Add, p.rb(), b.rb(), -one, Par::Seq),
        }
        if !all_finite_slice(dst) {
            return Err(FbsError::Overflow {
                what: what.into(),
                line,
            });
        }
        Ok(())
    })
}
