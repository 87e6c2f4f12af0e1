//! The other results of a coupling, from the same gathers and
//! factorisation as the coupled FRF: the gathered blocks of the kernel form
//! (eq. 4.12), the coupled FRF with its adjoint factors (first-order
//! uncertainty propagation and sensitivities), the interface forces
//! (eqs. 4.7–4.11) and the singular values of the interface matrix
//! (§4.1–4.2.1); and the problem as a [`LineSource`], so that variant
//! sweeps and the Monte Carlo read its blocks in place, line by line.

use super::couple::{Bufs, Coupling, Work};
use super::ONE;
use crate::error::{FbsError, Result};
use crate::factor::SolveOptions;
use crate::info::Info;
use crate::parallel::for_each_line;
use crate::scaling::Pow2;
use crate::stack::{all_finite_slice, row_major, row_major_mut, LinesMut};
use crate::sweep::LineSource;
use crate::workspace;
use faer::linalg::matmul::matmul;
use faer::{c64, Accum, MatMut, Par};

impl Coupling<'_> {
    /// The gathered blocks of the kernel form, line by line: `Cc = Bu Y Bfᵀ + Γ`
    /// (m × m), `x = (Y Bfᵀ)[R,:]` (p × m), `y = (Bu Y)[:,Q]` (m × q) and
    /// `Y[R,Q]` (p × q), each `(n_lines, …)` row-major, so that
    /// `Y_C = Y[R,Q] − x Cc⁺ y` (eq. 4.12). Transfer path analysis and
    /// connector sweeps work on these.
    pub fn blocks(
        &self,
        c_out: &mut [c64],
        x_out: &mut [c64],
        y_out: &mut [c64],
        d_out: &mut [c64],
        threads: usize,
    ) -> Result<()> {
        self.check_selection()?;
        let nf = self.n_lines();
        let (p, q) = self.out_shape();
        let m = self.n_constraints();
        if c_out.len() != nf * m * m
            || x_out.len() != nf * p * m
            || y_out.len() != nf * m * q
            || d_out.len() != nf * p * q
        {
            return Err(FbsError::shape(
                "out",
                "block buffers do not match the problem",
            ));
        }
        let (cl, xl, yl, dl) = (
            LinesMut::new(c_out, nf),
            LinesMut::new(x_out, nf),
            LinesMut::new(y_out, nf),
            LinesMut::new(d_out, nf),
        );
        let init = || self.work(SolveOptions::default(), 1, p, false, (0, 0));
        for_each_line(nf, threads, init, |wk, line| {
            let b = &mut wk.b;
            self.gather(b, line)?;
            // SAFETY: the driver hands out each line once.
            let d = unsafe { dl.line(line) };
            self.gather_direct_rows(line, 0, p, d);
            if !all_finite_slice(d) {
                return Err(self.locate_non_finite(line));
            }
            unsafe {
                cl.line(line).copy_from_slice(&b.c);
                xl.line(line).copy_from_slice(&b.x);
                yl.line(line).copy_from_slice(&b.yy);
            }
            Ok(())
        })
    }

    /// The coupled FRF with its adjoint factors, from one factorisation per
    /// line and the blocks read in place: `Y_C = Y[R,Q] − a y` `(n_lines, p,
    /// q)`, `a = x Cc⁻¹` `(n_lines, p, m)` and `b = Cc⁻¹ y` `(n_lines, m,
    /// q)`, so that `∂Y_C = −a ∂Cc b` (what first-order uncertainty
    /// propagation and sensitivities need; the blocks are never gathered into
    /// memory). The interface matrix must be invertible: a truncated
    /// pseudo-inverse has no such derivative, and a line that needs one is an
    /// [`FbsError::Singular`] — the rule of [`crate::sweep::adjoints`] on
    /// gathered blocks.
    pub fn adjoints(
        &self,
        opts: &SolveOptions,
        yc: &mut [c64],
        a: &mut [c64],
        b: &mut [c64],
        threads: usize,
    ) -> Result<()> {
        opts.truncation.validate()?;
        self.check_selection()?;
        let nf = self.n_lines();
        let (p, q) = self.out_shape();
        let m = self.n_constraints();
        if yc.len() != nf * p * q || a.len() != nf * p * m || b.len() != nf * m * q {
            return Err(FbsError::shape(
                "out",
                "adjoint buffers do not match the problem",
            ));
        }
        let (yl, al, bl) = (
            LinesMut::new(yc, nf),
            LinesMut::new(a, nf),
            LinesMut::new(b, nf),
        );
        // x's rows all one view of Y (a Boolean interface): read in place,
        // checked through `a`, which any non-finite value of x reaches
        let x_in_place = self.dense.is_none() && self.x_view.first() == Some(&p);
        let init = || self.work(*opts, p.max(q), p, x_in_place, (0, 0));
        for_each_line(nf, threads, init, |wk, line| {
            let Work { f, b: bufs } = wk;
            self.gather(bufs, line)?;
            let c = row_major(&bufs.c, m, m);
            let li = crate::sweep::factor_invertible(f, c, line)?;
            // SAFETY: the driver hands out each line once.
            let (ya, aa, ba) = unsafe { (yl.line(line), al.line(line), bl.line(line)) };
            let (xb, xl0) = self.row_owner[0];
            f.apply_or_refactor(li, c, line, crate::sweep::ADJOINTS, |f| {
                if x_in_place {
                    let (l0, w) = self.layout.bf_whole[xb].expect("x_view implies bf_whole");
                    let x = self.ys[xb].line(line).submatrix(xl0, l0, p, m);
                    f.solve_left(x, row_major_mut(aa, p, m));
                    if w != ONE {
                        aa.iter_mut().for_each(|z| *z *= w);
                    }
                } else {
                    f.solve_left(row_major(&bufs.x, p, m), row_major_mut(aa, p, m));
                }
                f.solve_right(row_major(&bufs.yy, m, q), row_major_mut(ba, m, q));
                self.gather_direct_rows(line, 0, p, ya);
                matmul(
                    row_major_mut(ya, p, q),
                    Accum::Add,
                    row_major(aa, p, m),
                    row_major(&bufs.yy, m, q),
                    -ONE,
                    Par::Seq,
                );
                if all_finite_slice(ya) && all_finite_slice(aa) && all_finite_slice(ba) {
                    return Ok(true);
                }
                // Y[R,Q] is checked through the result: a NaN there reaches it.
                match self.locate_non_finite(line) {
                    e @ FbsError::NonFinite { .. } => Err(e),
                    _ => Ok(false),
                }
            })?;
            Ok(())
        })
    }

    /// The interface forces per unit input, `λ = Cc⁺ y = (Bu Y Bfᵀ + Γ)⁺ (Bu
    /// Y)[:, Q]` (m × q per line; eqs. 4.7–4.11: `R = −λ` is the force on the
    /// first substructure of each pair), into `lam` `(n_lines, m, q)`; with
    /// `terms`, also `x = (Y Bfᵀ)[R,:]` `(n_lines, p, m)` and `Y[R,Q]`
    /// `(n_lines, p, q)`, so that the coupled FRF is `Y[R,Q] − x λ` and its
    /// path contributions are the terms of that product.
    pub fn forces(
        &self,
        opts: &SolveOptions,
        lam: &mut [c64],
        terms: Option<(&mut [c64], &mut [c64])>,
        with_sv: bool,
        threads: usize,
    ) -> Result<Info> {
        opts.truncation.validate()?;
        if self.q == 0 {
            return Err(FbsError::shape("cols", "is empty"));
        }
        let nf = self.n_lines();
        let (p, q) = self.out_shape();
        let m = self.n_constraints();
        let with_terms = terms.is_some();
        if lam.len() != nf * m * q {
            return Err(FbsError::shape(
                "out",
                "force buffer does not match (n_lines, m, q)",
            ));
        }
        let (x_out, d_out) = match terms {
            Some((x, d)) => {
                if x.len() != nf * p * m || d.len() != nf * p * q {
                    return Err(FbsError::shape(
                        "out",
                        "term buffers do not match the problem",
                    ));
                }
                (Some(LinesMut::new(x, nf)), Some(LinesMut::new(d, nf)))
            }
            None => (None, None),
        };
        let mut info = Info::new(nf, m, with_sv)?;
        let opts = SolveOptions {
            singular_values: with_sv,
            ..*opts
        };
        {
            let lam_lines = LinesMut::new(lam, nf);
            let info_lines = info.writer();
            let x_rows = if with_terms { p } else { 0 };
            let init = || self.work(opts, q, x_rows, false, (0, 0));
            for_each_line(nf, threads, init, |wk, line| {
                let Work { f, b } = wk;
                self.gather(b, line)?;
                let c = row_major(&b.c, m, m);
                // SAFETY: the driver hands out each line once.
                let dst = unsafe { lam_lines.line(line) };
                let li = f.factor(c, line)?;
                let li = f.apply_or_refactor(li, c, line, "the interface forces", |f| {
                    f.solve_right(row_major(&b.yy, m, q), row_major_mut(dst, m, q));
                    Ok(all_finite_slice(dst))
                })?;
                if let (Some(xo), Some(dd)) = (&x_out, &d_out) {
                    let d = unsafe { dd.line(line) };
                    self.gather_direct_rows(line, 0, p, d);
                    if !all_finite_slice(d) {
                        return Err(self.locate_non_finite(line));
                    }
                    unsafe { xo.line(line) }.copy_from_slice(&b.x);
                }
                unsafe { info_lines.put(line, li, f) };
                Ok(())
            })?;
        }
        Ok(info)
    }

    /// The singular values of `Cc = Bu Y Bfᵀ + Γ` of every line,
    /// `(n_lines, m)` row-major, non-increasing; the coupling itself is not
    /// computed (diagnostics of the interface problem, §4.1–4.2.1).
    pub fn interface_singular_values(&self, threads: usize) -> Result<Vec<f64>> {
        use faer::linalg::svd::{self, ComputeSvdVectors};
        let nf = self.n_lines();
        let m = self.n_constraints();
        let mut sv = workspace::vec(nf.saturating_mul(m), 0.0)?;
        let lines = LinesMut::new(&mut sv, nf);
        let req = svd::svd_scratch::<c64>(
            m,
            m,
            ComputeSvdVectors::No,
            ComputeSvdVectors::No,
            Par::Seq,
            Default::default(),
        );
        let init = || {
            Ok((
                self.work(SolveOptions::default(), 1, 0, false, (0, 0))?,
                faer::diag::Diag::<c64>::zeros(m),
                workspace::buffer(req)?,
            ))
        };
        for_each_line(nf, threads, init, |(wk, s, buf), line| {
            self.gather(&mut wk.b, line)?;
            // far from 1: decompose 2^e Cc (exact, in place), scale back below
            let scale = Pow2::of(row_major(&wk.b.c, m, m));
            if let Some(p) = scale {
                p.scale_in_place(row_major_mut(&mut wk.b.c, m, m));
            }
            svd::svd(
                row_major(&wk.b.c, m, m),
                s.as_mut(),
                None,
                None,
                Par::Seq,
                faer::dyn_stack::MemStack::new(buf),
                Default::default(),
            )
            .map_err(|_| FbsError::NoConvergence { line })?;
            // SAFETY: the driver hands out each line once.
            let out = unsafe { lines.line(line) };
            let sc = s.column_vector();
            let back = scale.map(Pow2::inverse);
            for i in 0..m {
                out[i] = back.map_or(sc[i].re, |b| b.apply(sc[i].re));
            }
            Ok(())
        })?;
        Ok(sv)
    }
}

/// One thread's gather buffers of a [`Coupling`] read as a [`LineSource`].
pub struct GatherScratch {
    bufs: Bufs,
    direct: Vec<c64>,
}

/// The coupling problem as the source of a sweep's or a Monte Carlo's
/// blocks: each line gathered from the substructures' FRFs into the task's
/// scratch (its connectors' `Γ` in `Cc`), never a whole stack in memory.
impl LineSource for Coupling<'_> {
    type Scratch = GatherScratch;

    fn dims(&self) -> Result<(usize, usize, usize, usize)> {
        self.check_selection()?;
        let (p, q) = self.out_shape();
        Ok((self.n_lines(), self.n_constraints(), p, q))
    }

    fn scratch(&self) -> Result<Self::Scratch> {
        let (p, q) = self.out_shape();
        let bufs = self.work(SolveOptions::default(), 1, p, false, (0, 0))?.b;
        Ok(GatherScratch {
            bufs,
            direct: workspace::cvec(p * q)?,
        })
    }

    fn fill(
        &self,
        GatherScratch { bufs, direct }: &mut GatherScratch,
        line: usize,
        [mut c, mut x, mut y, mut d]: [MatMut<'_, c64>; 4],
    ) -> Result<()> {
        let m = self.n_constraints();
        let (p, q) = self.out_shape();
        self.gather(bufs, line)?;
        self.gather_direct_rows(line, 0, p, direct);
        if !all_finite_slice(direct) {
            return Err(self.locate_non_finite(line));
        }
        c.copy_from(row_major(&bufs.c, m, m));
        x.copy_from(row_major(&bufs.x, p, m));
        y.copy_from(row_major(&bufs.yy, m, q));
        d.copy_from(row_major(direct, p, q));
        Ok(())
    }
}
