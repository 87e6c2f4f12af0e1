//! The LU factorisation with partial pivoting of a square line, `P C = L U`,
//! held in place: [`crate::small_lu`]'s unblocked LU up to its size, faer's
//! above. Its pivots give the singularity test of `Method::Lu` and, with
//! the 1-norm of the line copied into the factors, the inputs of the
//! condition estimate (the `condest` module).

use super::condest::{norm1_with, Estimate, Norm1Bounds};
use super::{Factorizer, Factors, LineInfo, Used, LU_SINGULAR_COND};
use crate::cvec;
use crate::error::Result;
use faer::dyn_stack::MemStack;
use faer::linalg::lu::partial_pivoting::factor as lu_factor;
use faer::{c64, MatRef, Par};

impl Factorizer {
    /// LU of a square `c` with its 1-norm condition estimate; `None` if a
    /// pivot is exactly zero or not finite.
    pub(super) fn factor_lu(&mut self, c: MatRef<'_, c64>) -> Option<LineInfo> {
        let norm1 = self.lu_with_norm1(c)?;
        Some(self.estimated(norm1))
    }

    /// LU of `c` held as the current factors, and `‖c‖₁`; `None` if a pivot
    /// is exactly zero or not finite.
    fn lu_with_norm1(&mut self, c: MatRef<'_, c64>) -> Option<f64> {
        self.lu_with(c, norm1_with)
    }

    /// LU of `c` held as the current factors, and `‖c‖₁` bracketed without
    /// square roots ([`Norm1Bounds`]); `None` if a pivot is exactly zero or
    /// not finite.
    pub(super) fn lu_with_norm1_bounds(&mut self, c: MatRef<'_, c64>) -> Option<Norm1Bounds> {
        self.lu_with(c, |lu, _| Norm1Bounds::of(lu))
    }

    /// `c` copied into the factors, `norm` of that copy (with scratch of
    /// `2m` values), then the LU held as the current factors; `None` if a
    /// pivot is exactly zero or not finite.
    fn lu_with<T>(
        &mut self,
        c: MatRef<'_, c64>,
        norm: impl FnOnce(MatRef<'_, c64>, &mut [f64]) -> T,
    ) -> Option<T> {
        self.lu.copy_from(c);
        let value = norm(self.lu.as_ref(), &mut self.probe_tmp_re);
        if !self.factor_held_lu() {
            return None;
        }
        self.factors = Factors::Lu;
        self.rank = self.m;
        Some(value)
    }

    /// The report of the LU line held, with its 1-norm condition estimate.
    fn estimated(&mut self, norm1: f64) -> LineInfo {
        LineInfo {
            rank: self.m,
            cond: norm1 * self.inv_norm1_estimate(Estimate::Report),
            used: Used::Lu,
        }
    }

    /// An LU without a condition estimate; the SVD where the line is
    /// numerically singular by its pivots: one zero or not finite, or the
    /// largest pivot modulus more than [`LU_SINGULAR_COND`] times the
    /// smallest (a pivot at rounding level of the others: the redundant
    /// constraints of a doubly connected DoF give one). The reported `cond`
    /// is NaN: not estimated.
    pub fn factor_lu_plain(&mut self, c: MatRef<'_, c64>, line: usize) -> Result<LineInfo> {
        if self.m == self.n && self.lu_in_place(c) && self.pivot_ratio <= LU_SINGULAR_COND {
            self.factors = Factors::Lu;
            self.rank = self.m;
            return Ok(LineInfo {
                rank: self.m,
                cond: f64::NAN,
                used: Used::Lu,
            });
        }
        self.factor_svd(c, line)
    }

    /// LU of `c` into the workspace; whether every pivot is non-zero and
    /// finite. Records the ratio of the largest to the smallest pivot modulus.
    pub(super) fn lu_in_place(&mut self, c: MatRef<'_, c64>) -> bool {
        self.lu.copy_from(c);
        self.factor_held_lu()
    }

    /// [`Self::lu_in_place`] of the matrix already copied into `lu`.
    fn factor_held_lu(&mut self) -> bool {
        if self.m <= crate::small_lu::MAX_DIM {
            crate::small_lu::lu_in_place(self.lu.as_mut(), &mut self.perm, &mut self.perm_inv);
        } else {
            let stack = MemStack::new(&mut self.buf);
            lu_factor::lu_in_place(
                self.lu.as_mut(),
                &mut self.perm,
                &mut self.perm_inv,
                Par::Seq,
                stack,
                Default::default(),
            );
        }
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for i in 0..self.m {
            let d = self.lu[(i, i)];
            let a = d.re.abs().max(d.im.abs());
            lo = lo.min(a);
            hi = hi.max(a);
            self.diag_inv[i] = cvec::recip(d);
        }
        // max(|re|, |im|) is within √2 of the modulus
        self.pivot_ratio = hi / lo * std::f64::consts::SQRT_2;
        self.min_pivot = lo;
        lo > 0.0 && hi.is_finite()
    }
}
