//! The thin QR of a rectangular line of full rank (eqs. 4.13–4.25 without
//! the SVD): `Cc = Q R` when tall, `Ccᴴ = Q R` when wide, so that `Cc⁺ =
//! R⁻¹ Qᴴ` (tall) or `Q R⁻ᴴ` (wide) wherever the 1-norm condition estimate
//! of `R` certifies that the truncation keeps every singular value
//! (`σ(C) = σ(R)`).
//!
//! A tall line of `m ≥ 3n` is factored by CholeskyQR2 (Yamamoto et al.,
//! ETNA 44, 2015: GEMMs and two small Cholesky factors, `Qᴴ` formed on the
//! way) where its first factor is well enough conditioned
//! ([`CHOLQR2_COND`]); every other line by the blocked Householder QR of
//! [`crate::householder`], whose `Q` is formed on first need.

use super::condest::triangular_norms1;
use super::{Factorizer, Factors, LineInfo, Used};
use crate::householder::{householder_qr, thin_q};
use faer::dyn_stack::MemStack;
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, LltRegularization};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, Conj, Mat, MatMut, MatRef, Par};

/// The largest `10 n κ̂₁(R₁)` for which a line of `method="pinv"` is
/// factored by CholeskyQR2 (two Cholesky QR passes, Yamamoto et al., ETNA
/// 44, 2015: orthogonal to rounding for `κ(H) ≲ ε^{-1/2}`; this bound keeps
/// a wide margin below it). Above it the Householder QR runs.
pub const CHOLQR2_COND: f64 = 1e6;

impl Factorizer {
    /// Thin QR of a rectangular `c` (of `cᴴ` when wide) with `Q` formed,
    /// held as the factors where `R`'s 1-norm condition estimate certifies
    /// that the truncation keeps every singular value (`σ(C) = σ(R)`; the
    /// rule of [`Self::lu_agrees_with_pinv`] with `k = min(m, n)` and the
    /// [`CERTIFY_MARGIN`](super::CERTIFY_MARGIN)); `None` otherwise (the SVD
    /// decides).
    pub(super) fn factor_qr(&mut self, c: MatRef<'_, c64>) -> Option<LineInfo> {
        let (m, n) = (self.m, self.n);
        if m >= 3 * n {
            if let Some(info) = self.factor_cholqr2(c) {
                return Some(info);
            }
        }
        if m > n {
            self.qr.copy_from(c);
        } else {
            self.qr.copy_from(c.adjoint());
        }
        householder_qr(
            self.qr.as_mut(),
            self.qr_block.as_mut(),
            self.r.as_mut(),
            MemStack::new(&mut self.buf),
        );
        self.hold_certified_qr(false)
    }

    /// CholeskyQR2 of a tall `c` (Yamamoto et al., ETNA 44, 2015): `G = CᴴC
    /// = L₁L₁ᴴ`, `Q₁ = C L₁⁻ᴴ`, `Q₁ᴴQ₁ = L₂L₂ᴴ`, `Q = Q₁ L₂⁻ᴴ`, `R = L₂ᴴL₁ᴴ`:
    /// GEMMs and two small Cholesky factors instead of Householder
    /// reflections, `Q` formed on the way; where `R₁ = L₁ᴴ` is certified by
    /// [`CHOLQR2_COND`] (orthogonal to rounding) and the truncation keeps
    /// everything. `None`: the Householder QR decides.
    fn factor_cholqr2(&mut self, c: MatRef<'_, c64>) -> Option<LineInfo> {
        let n = self.n;
        let one = c64::new(1.0, 0.0);
        let mut qh = std::mem::replace(&mut self.qh, Mat::zeros(0, 0));
        let mut r1 = std::mem::replace(&mut self.l12, Mat::zeros(0, 0));
        let done = cholqr2(
            c,
            self.l1.as_mut(),
            self.l2.as_mut(),
            qh.as_mut(),
            r1.as_mut(),
            (self.q1h.as_mut(), self.inv_l2.as_mut()),
            MemStack::new(&mut self.buf),
            |n1, inv1| super::self_keeps_all(&self.opts, n, n1, inv1),
        );
        self.qh = qh;
        self.l12 = r1;
        done?;
        // R = L₂ᴴ L₁ᴴ = (L₁ L₂)ᴴ
        matmul(
            self.l12.as_mut(),
            Accum::Replace,
            self.l1.as_ref(),
            self.l2.as_ref(),
            one,
            Par::Seq,
        );
        self.r.copy_from(self.l12.as_ref().adjoint());
        self.hold_certified_qr(true)
    }

    /// The QR just computed (`R` in `r`; the reflectors in `qr`, or `Qᴴ` in
    /// `qh` where CholeskyQR2 formed it: `q_in_qh`) held as the line's
    /// factors where `R`'s 1-norm condition estimate certifies that the
    /// truncation keeps every singular value; `None` otherwise.
    fn hold_certified_qr(&mut self, q_in_qh: bool) -> Option<LineInfo> {
        let k = self.m.min(self.n);
        let (norm1, inv_norm1) = triangular_norms1(self.r.as_ref());
        if !self.qr_keeps_all(k, norm1, inv_norm1) {
            return None;
        }
        self.q_formed = q_in_qh;
        self.q_in_qh = q_in_qh;
        self.factors = Factors::Qr;
        self.rank = k;
        self.scale = None;
        Some(LineInfo {
            rank: k,
            cond: norm1 * inv_norm1,
            used: Used::Qr,
        })
    }

    /// The thin `Q` of the current QR line, formed once (a Householder
    /// product of `k` columns): applying it is then a GEMM.
    pub(super) fn form_q(&mut self) {
        if self.q_formed {
            return;
        }
        debug_assert!(!self.q_in_qh);
        thin_q(
            self.qr.as_ref(),
            self.qr_block.as_ref(),
            self.q.as_mut(),
            MemStack::new(&mut self.buf),
        );
        self.q_formed = true;
    }

    /// `Qᴴ` of the current QR line (formed if need be): where CholeskyQR2
    /// left it (a tall line), or the adjoint of the formed `Q`. Returned as
    /// a matrix and whether it is to be conjugated (`Qᴴ = conj(Qᵀ)`), for
    /// `matmul_with_conj`.
    pub(super) fn q_adjoint(&mut self) -> (MatRef<'_, c64>, Conj) {
        self.form_q_adjoint();
        held_q_adjoint(self.q_in_qh, &self.qh, &self.q)
    }

    /// Form what [`held_q_adjoint`] reads of the current QR line: `Q`,
    /// unless CholeskyQR2 left `Qᴴ`.
    pub(super) fn form_q_adjoint(&mut self) {
        if !self.q_in_qh {
            self.form_q();
        }
    }
}

/// [`Factorizer::q_adjoint`] of a line whose `Q` or `Qᴴ` is formed
/// ([`Factorizer::form_q_adjoint`]), from the fields it reads: for a caller
/// that holds other fields of the factorizer at the same time.
pub(super) fn held_q_adjoint<'a>(
    q_in_qh: bool,
    qh: &'a Mat<c64>,
    q: &'a Mat<c64>,
) -> (MatRef<'a, c64>, Conj) {
    if q_in_qh {
        (qh.as_ref(), Conj::No)
    } else {
        (q.as_ref().transpose(), Conj::Yes)
    }
}

/// CholeskyQR2 of a tall `a` (`m × n`; Yamamoto et al., ETNA 44, 2015):
/// `G = AᴴA = L₁L₁ᴴ`, `Q₁ᴴ = L₁⁻¹Aᴴ`, `Q₁ᴴQ₁ = L₂L₂ᴴ`, `Qᴴ = L₂⁻¹Q₁ᴴ` into
/// `qh` (`n × m`), the factors in `l1`, `l2` (`R = L₂ᴴL₁ᴴ`): GEMMs and two
/// small Cholesky factors instead of Householder reflections. After the
/// first factor, `R₁ = L₁ᴴ` (written into `r1`, its condition that of `A`
/// to rounding) must pass [`CHOLQR2_COND`] — orthogonality to rounding —
/// and the caller's `accept(‖R₁‖₁, ‖R₁⁻¹‖₁)`. Returns `κ̂₁(R₁)`, or `None`
/// where a factor fails or a check refuses (nothing usable written).
/// `scratch`: an `n × m` and an `n × n` buffer. The one CholeskyQR2 of the
/// kernels and of the force inversion.
#[allow(clippy::too_many_arguments)]
pub fn cholqr2(
    a: MatRef<'_, c64>,
    mut l1: MatMut<'_, c64>,
    mut l2: MatMut<'_, c64>,
    qh: MatMut<'_, c64>,
    mut r1: MatMut<'_, c64>,
    scratch: (MatMut<'_, c64>, MatMut<'_, c64>),
    stack: &mut MemStack,
    accept: impl FnOnce(f64, f64) -> bool,
) -> Option<f64> {
    let one = c64::new(1.0, 0.0);
    let n = a.ncols();
    let reg0 = LltRegularization {
        dynamic_regularization_delta: 0.0,
        dynamic_regularization_epsilon: 0.0,
    };
    // the Grams' lower halves only: the Cholesky factor reads no more
    lower_gram(l1.rb_mut(), a.adjoint());
    cholesky_in_place(l1.rb_mut(), reg0, Par::Seq, stack, Default::default()).ok()?;
    zero_strict_upper(l1.rb_mut());
    r1.copy_from(l1.rb().adjoint());
    let (n1, inv1) = triangular_norms1(r1.rb());
    let kappa1 = n1 * inv1;
    if !(kappa1.is_finite() && 10.0 * n as f64 * kappa1 <= CHOLQR2_COND && accept(n1, inv1)) {
        return None;
    }
    // Q₁ᴴ = L₁⁻¹ Aᴴ by a triangular solve: backward stable, which the
    // second pass needs of the first
    let (mut q1, mut inv_l2) = scratch;
    q1.copy_from(a.adjoint());
    solve_lower_triangular_in_place(l1.rb(), q1.rb_mut(), Par::Seq);
    lower_gram(l2.rb_mut(), q1.rb());
    cholesky_in_place(l2.rb_mut(), reg0, Par::Seq, stack, Default::default()).ok()?;
    zero_strict_upper(l2.rb_mut());
    // Qᴴ = L₂⁻¹ Q₁ᴴ: L₂ is the identity to O(κ²ε), so its explicit inverse
    // and a GEMM (several times the triangular solve's rate) lose nothing
    invert_lower_triangular(inv_l2.rb_mut(), l2.rb(), Par::Seq);
    zero_strict_upper(inv_l2.rb_mut());
    matmul(qh, Accum::Replace, inv_l2.rb(), q1.rb(), one, Par::Seq);
    Some(kappa1)
}

/// The lower half (diagonal included) of `g = h hᴴ`; the strict upper
/// half is left as it was.
fn lower_gram<H: faer::traits::Conjugate<Canonical = c64>>(g: MatMut<'_, c64>, h: MatRef<'_, H>) {
    use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
    tri_matmul(
        g,
        BlockStructure::TriangularLower,
        Accum::Replace,
        h,
        BlockStructure::Rectangular,
        h.adjoint(),
        BlockStructure::Rectangular,
        c64::new(1.0, 0.0),
        Par::Seq,
    );
}

/// Zero the strictly upper part of a (Cholesky) factor faer leaves unspecified.
pub fn zero_strict_upper(mut l: MatMut<'_, c64>) {
    for j in 1..l.ncols() {
        for i in 0..j.min(l.nrows()) {
            l[(i, j)] = c64::new(0.0, 0.0);
        }
    }
}
