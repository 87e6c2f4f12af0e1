//! The SVD of a line, `Cc = U Σ Vᴴ` (eq. 4.13), and the truncation of its
//! singular values (eq. 4.25): the factors of the pseudo-inverse
//! `Cc⁺ = V_r Σ_r⁻¹ U_rᴴ` where no LU or QR is certified to give it, and the
//! values alone where they decide between the two.
//!
//! A line far from 1 is decomposed as `Ĉ = 2^e C` ([`crate::scaling`]); its
//! singular values are scaled back as they are read.

use super::{Factorizer, Factors, LineInfo, Used};
use crate::error::{FbsError, Result};
use crate::scaling::Pow2;
use faer::dyn_stack::MemStack;
use faer::linalg::svd;
use faer::{c64, MatRef, Par};

impl Factorizer {
    /// Thin SVD of `c` with its vectors and the truncation of eq. 4.25.
    pub fn factor_svd(&mut self, c: MatRef<'_, c64>, line: usize) -> Result<LineInfo> {
        let k = self.m.min(self.n);
        self.factors = Factors::Svd;
        if k == 0 {
            self.rank = 0;
            return Ok(LineInfo {
                rank: 0,
                cond: 1.0,
                used: Used::Svd,
            });
        }
        self.decompose(c, line, true)
    }

    /// The singular values of a line (`k > 0`) and what the truncation keeps
    /// of them, by an SVD without vectors (cheaper than one with them); the
    /// factors held are not replaced.
    pub(super) fn singular_values_of(
        &mut self,
        c: MatRef<'_, c64>,
        line: usize,
    ) -> Result<LineInfo> {
        self.decompose(c, line, false)
    }

    /// The SVD of `c` (scaled by a power of two where it is far from 1),
    /// with the thin vectors or without, and its singular values read.
    fn decompose(&mut self, c: MatRef<'_, c64>, line: usize, vectors: bool) -> Result<LineInfo> {
        self.scale = Pow2::of(c);
        let src = match self.scale {
            Some(p) => {
                p.scale_into(self.scaled.as_mut(), c);
                self.scaled.as_ref()
            }
            None => c,
        };
        let (u, v) = if vectors {
            (Some(self.u.as_mut()), Some(self.v.as_mut()))
        } else {
            (None, None)
        };
        let stack = MemStack::new(&mut self.buf);
        svd::svd(
            src,
            self.s.as_mut(),
            u,
            v,
            Par::Seq,
            stack,
            Default::default(),
        )
        .map_err(|_| FbsError::NoConvergence { line })?;
        Ok(self.read_singular_values(LineInfo {
            rank: 0,
            cond: 0.0,
            used: Used::Svd,
        }))
    }

    /// Copy the singular values out of faer's diagonal, apply the truncation.
    fn read_singular_values(&mut self, mut info: LineInfo) -> LineInfo {
        let k = self.m.min(self.n);
        let s = self.s.column_vector();
        let back = self.scale.map(Pow2::inverse);
        for i in 0..k {
            self.sv[i] = back.map_or(s[i].re, |b| b.apply(s[i].re));
        }
        self.rank = self.opts.truncation.kept(&self.sv);
        for i in 0..self.rank {
            self.inv_s[i] = 1.0 / s[i].re;
        }
        let smin = self.sv[k - 1];
        info.rank = self.rank;
        info.cond = if smin > 0.0 {
            self.sv[0] / smin
        } else {
            f64::INFINITY
        };
        info
    }
}
