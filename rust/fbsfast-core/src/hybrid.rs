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
//!
//! Scaling: `X = A⁺ D` and `B = E⁺ Y[:, cols]` are invariant under scaling
//! each operator together with its right-hand side, and `Y_SEMM` is
//! homogeneous of degree 1 in `(Y, Y_ov)`. Where an operator's largest entry
//! is outside the range faer's factorisations work in ([`crate::scaling`]),
//! it is formed multiplied by a power of two (exact) that brings it to about
//! 1, with its right-hand side (`D`, and `Y[b_o, cols]` for basic SEMM; the
//! columns of `Y[:, cols]` solved for): the result is then the same for
//! `s·Y` as for `Y` times `s`, from 1e-300 to 1e300, and lines of ordinary
//! data are computed as they are, bit for bit.

use crate::error::{FbsError, Result};
use crate::factor::{Factorizer, SolveOptions};
use crate::parallel::for_each_line;
use crate::scaling::Pow2;
use crate::stack::{all_finite, all_finite_slice, row_major_mut, LinesMut, StackRef};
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
    /// `Y[:, b_i]` (fully extended), row-major: held transposed, `|b_i| × n_o`,
    /// so that one pass over `Y`'s rows writes it contiguously.
    e_t: Mat<c64>,
    qm: Mat<c64>,
    x: Mat<c64>,
    b: Mat<c64>,
    /// `P`, row-major (held transposed): its rows are read with the output's.
    p_t: Mat<c64>,
    /// `Y[rows, :]` (or `Y[rows, b_i]`) where the rows are not the whole line.
    yr: Mat<c64>,
    /// The columns of `Y[:, cols]` solved for, row-major (held transposed).
    yc_t: Mat<c64>,
    /// The positions among `cols` of the columns solved for.
    rest: Vec<usize>,
    /// `P B` of those columns, row-major (held transposed).
    pb_t: Mat<c64>,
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
    // the output's columns that are impacts: (position in cols, impact index)
    let impact_cols: Vec<(usize, usize)> = at
        .cols
        .iter()
        .enumerate()
        .filter(|(_, &c)| impact_of[c] != usize::MAX)
        .map(|(j, &c)| (j, impact_of[c]))
        .collect();
    // Every entry of Y reaches the output (Y − …): a non-finite input then
    // shows in the output, and Y's own check runs only where something failed.
    let covered = rows_all && cols_all;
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
            e_t: workspace::mat(nm, if full { no } else { 0 })?,
            qm: workspace::mat(if full { 0 } else { nc }, ncol)?,
            x: workspace::mat(an, nm)?,
            b: workspace::mat(nm, ncol)?,
            p_t: workspace::mat(nm, nr)?,
            yr: workspace::mat(yr_shape.0, yr_shape.1)?,
            yc_t: workspace::mat(ncol, if full { no } else { 0 })?,
            rest: workspace::vec(ncol, 0usize)?,
            pb_t: workspace::mat(if full { ncol } else { 0 }, nr)?,
        })
    };
    let ctx = Context {
        y,
        overlay,
        at,
        full,
        rows_all,
        cols_all,
        impact_of: &impact_of,
        impact_cols: &impact_cols,
        root_weights,
        nc,
    };
    for_each_line(nf, threads, init, |w, line| {
        overlay.check_line_finite("overlay", line)?;
        if !covered {
            y.check_line_finite("numerical", line)?;
        }
        // SAFETY: the driver hands out each line once.
        let dst = unsafe { lines.line(line) };
        let done = ctx.line(w, line, dst);
        if covered && !matches!(done, Ok(true)) {
            // a failure of a line with a NaN or Inf in Y names Y
            y.check_line_finite("numerical", line)?;
        }
        match done? {
            true => Ok(()),
            false => Err(FbsError::Overflow {
                what: WHAT.into(),
                line,
            }),
        }
    })
}

const WHAT: &str = "the SEMM correction";

/// `2^e` as two factors, each finite for any exponent a line needs (see
/// [`Pow2`]); the identity where no scaling is needed.
#[derive(Clone, Copy)]
struct Factor(f64, f64);

impl Factor {
    fn of(p: Option<Pow2>) -> Self {
        p.map_or(Factor(1.0, 1.0), |Pow2(e)| {
            let h = e / 2;
            Factor(Pow2(h).apply(1.0), Pow2(e - h).apply(1.0))
        })
    }

    #[inline]
    fn times(self, z: c64) -> c64 {
        z * self.0 * self.1
    }
}

/// The largest `|re|`, `|im|` of `z`.
#[inline]
fn amax_c(z: c64) -> f64 {
    z.re.abs().max(z.im.abs())
}

/// What every line of one SEMM call shares.
struct Context<'a> {
    y: &'a StackRef<'a>,
    overlay: &'a StackRef<'a>,
    at: &'a Positions<'a>,
    full: bool,
    rows_all: bool,
    cols_all: bool,
    impact_of: &'a [usize],
    impact_cols: &'a [(usize, usize)],
    root_weights: Option<&'a [f64]>,
    nc: usize,
}

impl Context<'_> {
    /// Line `line` of the hybrid model into `dst` (`|rows| × |cols|`, C
    /// order); whether every value written is finite.
    fn line(&self, w: &mut Work, line: usize, dst: &mut [c64]) -> Result<bool> {
        let (y, at, full, nc) = (self.y, self.at, self.full, self.nc);
        let (ob, ib) = (at.channels, at.impacts);
        let [_, no, ni] = y.shape();
        let (nr, ncol) = (at.rows.len(), at.cols.len());
        let one = c64::new(1.0, 0.0);
        let yl = y.line(line);
        let ovl = self.overlay.line(line);
        let sw = self.root_weights.map(|r| &r[line * nc..(line + 1) * nc]);
        let g = |k: usize| sw.map_or(1.0, |s| s[k]);
        // the compatibility operator's scale (of Y's entries, before the weights ≤ 1)
        let mut top = 0.0f64;
        for &r in ob {
            let row = y.row(line, r);
            if full {
                for c in 0..ni {
                    top = top.max(amax_c(row.get(c)));
                }
            } else {
                for &c in ib {
                    top = top.max(amax_c(row.get(c)));
                }
            }
        }
        let sa = Factor::of(Pow2::for_max(top));
        // the compatibility equations (rows by √w) and D = Y[b_o, b_i] − Y_ov, both scaled by sa
        for (k, &r) in ob.iter().enumerate() {
            let gk = g(k);
            let row = y.row(line, r);
            for (j, &c) in ib.iter().enumerate() {
                w.d[(k, j)] = sa.times(row.get(c) - ovl[(k, j)]) * gk;
            }
            if full {
                for c in 0..ni {
                    w.a[(k, c)] = sa.times(row.get(c)) * gk;
                }
            } else {
                for (j, &c) in ib.iter().enumerate() {
                    w.a[(k, j)] = sa.times(row.get(c)) * gk;
                }
            }
        }
        // X = A⁺ D
        let li = w.comp.factor(w.a.as_ref(), line)?;
        let Work {
            comp: fc,
            eq: fe,
            a,
            d,
            e_t,
            qm,
            x,
            b,
            p_t,
            yr,
            yc_t,
            rest,
            pb_t,
        } = w;
        fc.apply_or_refactor(li, a.as_ref(), line, WHAT, |f| {
            f.solve_right(d.as_ref(), x.as_mut());
            Ok(all_finite(x.as_ref()))
        })?;
        // P = Y[rows, :] X (fully extended) or Y[rows, b_i] X (basic)
        let left = if full && self.rows_all {
            yl
        } else {
            for (i, &r) in at.rows.iter().enumerate() {
                let row = y.row(line, r);
                if full {
                    for c in 0..ni {
                        yr[(i, c)] = row.get(c);
                    }
                } else {
                    for (k, &c) in ib.iter().enumerate() {
                        yr[(i, k)] = row.get(c);
                    }
                }
            }
            yr.as_ref()
        };
        let mut p = p_t.as_mut().transpose_mut();
        matmul(p.rb_mut(), Accum::Replace, left, x.as_ref(), one, Par::Seq);
        let Some(fe) = fe else {
            // basic: B = Y_rem⁺ (√w Y[b_o, cols]), Y_SEMM = Y − P B (the right-hand side scaled
            // like Y_rem, so that B has Y's scale back)
            for (k, &r) in ob.iter().enumerate() {
                let gk = g(k);
                let row = y.row(line, r);
                for (j, &c) in at.cols.iter().enumerate() {
                    qm[(k, j)] = sa.times(row.get(c)) * gk;
                }
            }
            fc.solve_right(qm.as_ref(), b.as_mut());
            for (orow, &r) in dst.chunks_exact_mut(ncol.max(1)).zip(at.rows) {
                self.copy_row(line, r, orow);
            }
            let o = row_major_mut(dst, nr, ncol);
            matmul(o, Accum::Add, p.rb(), b.as_ref(), -one, Par::Seq);
            return Ok(all_finite_slice(dst));
        };
        // fully extended: B = E⁺ Y[:, cols], E = Y[:, b_i]. One pass over Y's
        // rows gathers E and the columns of Y[:, cols] that are not impacts.
        let mut n_rest = 0;
        for (j, &c) in at.cols.iter().enumerate() {
            if self.impact_of[c] == usize::MAX {
                rest[n_rest] = j;
                n_rest += 1;
            }
        }
        let mut top = 0.0f64;
        for r in 0..no {
            let row = y.row(line, r);
            for (j, &c) in ib.iter().enumerate() {
                let v = row.get(c);
                top = top.max(amax_c(v));
                e_t[(j, r)] = v;
            }
            for (k, &j) in rest[..n_rest].iter().enumerate() {
                yc_t[(k, r)] = row.get(at.cols[j]);
            }
        }
        // E far from 1: E and the columns solved for, scaled together (B is invariant)
        if let Some(p) = Pow2::for_max(top) {
            p.scale_in_place(e_t.as_mut());
            p.scale_in_place(yc_t.as_mut().subrows_mut(0, n_rest));
        }
        let e = e_t.as_ref().transpose();
        let li = fe.factor(e, line)?;
        // Y[:, b_i] is the operator itself: where nothing is truncated, its
        // columns of E⁺ Y are exactly the identity's and are not solved for;
        // otherwise they are (their Y columns are E's).
        let exact = li.rank == ib.len();
        if !exact {
            for &(j, k) in self.impact_cols {
                rest[n_rest] = j;
                yc_t.row_mut(n_rest).copy_from(e_t.row(k));
                n_rest += 1;
            }
        }
        let q = yc_t.as_ref().subrows(0, n_rest).transpose();
        let mut br = b.as_mut().subcols_mut(0, n_rest);
        fe.apply_or_refactor(li, e, line, WHAT, |f| {
            f.solve_right(q, br.rb_mut());
            Ok(all_finite(br.rb()))
        })?;
        // T = P B of the columns solved for, row-major
        matmul(
            pb_t.as_mut().subrows_mut(0, n_rest).transpose_mut(),
            Accum::Replace,
            p.rb(),
            b.as_ref().subcols(0, n_rest),
            one,
            Par::Seq,
        );
        // Y_SEMM = Y − T (solved columns) − P (impacts' columns, where
        // exact): one pass over the output's rows
        let mut finite = true;
        for (i, orow) in dst.chunks_exact_mut(ncol.max(1)).take(nr).enumerate() {
            self.copy_row(line, at.rows[i], orow);
            let t = &pb_t.col_as_slice(i)[..n_rest];
            for (&j, &v) in rest[..n_rest].iter().zip(t) {
                orow[j] -= v;
            }
            if exact {
                let pi = p_t.col_as_slice(i);
                for &(j, k) in self.impact_cols {
                    orow[j] -= pi[k];
                }
            }
            finite &= all_finite_slice(orow);
        }
        Ok(finite)
    }

    /// `Y[r, cols]` into `orow`.
    fn copy_row(&self, line: usize, r: usize, orow: &mut [c64]) {
        let row = self.y.row(line, r);
        match row.as_slice() {
            Some(s) if self.cols_all => orow.copy_from_slice(s),
            _ => {
                for (o, &c) in orow.iter_mut().zip(self.at.cols) {
                    *o = row.get(c);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic graded data: rows and columns over a few decades.
    fn data(nf: usize, no: usize, ni: usize, seed: u64) -> Vec<c64> {
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        let mut v = Vec::with_capacity(nf * no * ni);
        for _ in 0..nf {
            for i in 0..no {
                for j in 0..ni {
                    let g = 10f64.powi(-((i % 3) as i32) - ((j % 2) as i32));
                    v.push(c64::new(next(), next()) * g);
                }
            }
        }
        v
    }

    fn run(
        y: &[c64],
        ov: &[c64],
        shape: [usize; 3],
        at: &Positions<'_>,
        kind: Kind,
    ) -> Result<Vec<c64>> {
        let [nf, _, _] = shape;
        let mut out = vec![c64::new(0.0, 0.0); nf * at.rows.len() * at.cols.len()];
        let opts = SolveOptions::default();
        semm(
            &StackRef::from_slice(y, shape),
            &StackRef::from_slice(ov, [nf, at.channels.len(), at.impacts.len()]),
            at,
            kind,
            None,
            &opts,
            &opts,
            &mut out,
            1,
        )?;
        Ok(out)
    }

    #[test]
    fn semm_of_scaled_data_is_the_scaled_semm() {
        let (nf, no, ni) = (4, 7, 5);
        let y = data(nf, no, ni, 1);
        let mut ov = data(nf, 3, 2, 2);
        for k in 0..nf {
            for c in 0..3 {
                for j in 0..2 {
                    ov[(k * 3 + c) * 2 + j] =
                        y[(k * no + c) * ni + j] * 1.1 + ov[(k * 3 + c) * 2 + j] * 0.01;
                }
            }
        }
        let (rows, cols): (Vec<usize>, Vec<usize>) = ((0..no).collect(), (0..ni).collect());
        let at = Positions {
            channels: &[0, 1, 2],
            impacts: &[0, 1],
            rows: &rows,
            cols: &cols,
        };
        for kind in [Kind::FullyExtended, Kind::Basic] {
            let base = run(&y, &ov, [nf, no, ni], &at, kind).unwrap();
            let norm = base.iter().map(|z| z.norm()).fold(0.0, f64::max);
            for s in [1e-300, 1e-200, 1e200, 1e300] {
                let ys: Vec<c64> = y.iter().map(|&z| z * s).collect();
                let ovs: Vec<c64> = ov.iter().map(|&z| z * s).collect();
                let got = run(&ys, &ovs, [nf, no, ni], &at, kind).unwrap();
                let err = got
                    .iter()
                    .zip(&base)
                    .map(|(g, b)| (g * (1.0 / s) - b).norm())
                    .fold(0.0, f64::max);
                assert!(err < 1e-12 * norm, "{kind:?} at {s:e}: {err:e} of {norm:e}");
            }
        }
    }
}
