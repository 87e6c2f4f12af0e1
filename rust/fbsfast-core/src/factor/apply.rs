//! The factors of a line applied: `w = Cc⁺ y` and `w = x Cc⁺` (the two
//! products of the kernel `x · Cc⁺ · y`, eq. 4.12, with the pseudo-inverse
//! of eq. 4.25), and the explicit `Cc⁺` where it is asked for or where
//! forming it is cheaper than applying the factors twice.
//!
//! The left product is the right one of the transposes, `(x Cc⁺)ᵀ =
//! (Ccᵀ)⁺ xᵀ`, and the factors of `Cc` are factors of `Ccᵀ`: from `P Cc =
//! L U` the transposed LU solve; from `Cc = U Σ Vᴴ`, `Ccᵀ = conj(V) Σ Uᵀ`;
//! from a QR, the conjugated factors of the other shape (`Ccᵀ` is wide
//! where `Cc` is tall). So one body serves both sides
//! ([`Factorizer::solve_right`], [`Factorizer::solve_left`]), compiled once
//! per [`Side`]: the side's choices are constants, no branch at run time.

use super::qr::held_q_adjoint;
use super::{Factorizer, Factors};
use faer::dyn_stack::MemStack;
use faer::linalg::householder;
use faer::linalg::lu::partial_pivoting::{inverse as lu_inverse, solve as lu_solve};
use faer::linalg::matmul::{matmul, matmul_with_conj};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place_with_conj, solve_upper_triangular_in_place,
    solve_upper_triangular_in_place_with_conj,
};
use faer::perm::PermRef;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, Conj, Mat, MatMut, MatRef, Par};

/// The side of `Cc⁺` an operand stands on, as a type: [`Right`] or [`Left`].
trait Side {
    /// `w = Cc⁺ y`; otherwise `wᵀ = (Ccᵀ)⁺ xᵀ` for `w = x Cc⁺`.
    const RIGHT: bool;
    /// How a factor of `Cc` enters as a factor of the matrix solved with
    /// (`Cc` or `Ccᵀ`): as it is, or conjugated.
    const CONJ: Conj;
}

/// `w = Cc⁺ y`.
enum Right {}

/// `w = x Cc⁺`, solved as `wᵀ = (Ccᵀ)⁺ xᵀ`.
enum Left {}

impl Side for Right {
    const RIGHT: bool = true;
    const CONJ: Conj = Conj::No;
}

impl Side for Left {
    const RIGHT: bool = false;
    const CONJ: Conj = Conj::Yes;
}

impl Factorizer {
    /// `w = Cc⁺ y` (for `Cc` m × n: `y` is m × q, `w` is n × q).
    pub fn solve_right(&mut self, y: MatRef<'_, c64>, w: MatMut<'_, c64>) {
        self.solve::<Right>(y, w);
    }

    /// `w = x Cc⁺` (for `Cc` m × n: `x` is p × n, `w` is p × m).
    pub fn solve_left(&mut self, x: MatRef<'_, c64>, w: MatMut<'_, c64>) {
        // w Cc = x  ⇔  Ccᵀ wᵀ = xᵀ
        self.solve::<Left>(x.transpose(), w.transpose_mut());
    }

    /// `w = A⁺ y` for `A = Cc` ([`Right`]: `y` is m × q, `w` n × q) or
    /// `A = Ccᵀ` ([`Left`]: `y = xᵀ` is n × p, `w` the m × p `wᵀ`), from
    /// the factors of `Cc` held.
    fn solve<S: Side>(&mut self, y: MatRef<'_, c64>, mut w: MatMut<'_, c64>) {
        let q = y.ncols();
        let one = c64::new(1.0, 0.0);
        // A's QR: A = Q̃ R̃ when A is tall, Aᴴ = Q̃ R̃ when wide, with Q̃ =
        // conj(Q), R̃ = conj(R) on the left (S::CONJ)
        let tall = (self.m > self.n) == S::RIGHT;
        match self.factors {
            Factors::Lu if S::RIGHT && q <= crate::small_lu::MAX_RHS => {
                crate::small_lu::solve(self.lu.as_ref(), &self.perm, y, w, &mut self.rhs_rows);
            }
            Factors::Lu => {
                w.copy_from(y);
                let stack = MemStack::new(&mut self.buf);
                let perm = unsafe { PermRef::new_unchecked(&self.perm, &self.perm_inv, self.m) };
                let lu = self.lu.as_ref();
                if S::RIGHT {
                    lu_solve::solve_in_place_with_conj(lu, lu, perm, Conj::No, w, Par::Seq, stack);
                } else {
                    lu_solve::solve_transpose_in_place_with_conj(
                        lu,
                        lu,
                        perm,
                        Conj::No,
                        w,
                        Par::Seq,
                        stack,
                    );
                }
            }
            Factors::Qr if S::RIGHT && tall && !self.q_formed && self.reflect_right(q) => {
                // R⁻¹ (Qᴴ y), Qᴴ y by the reflectors themselves
                let mut t = self.qy.as_mut().subcols_mut(0, q);
                t.copy_from(y);
                householder::apply_block_householder_sequence_transpose_on_the_left_in_place_with_conj(
                    self.qr.as_ref(),
                    self.qr_block.as_ref(),
                    Conj::Yes,
                    t.rb_mut(),
                    Par::Seq,
                    MemStack::new(&mut self.buf),
                );
                w.copy_from(t.rb().subrows(0, self.n));
                solve_upper_triangular_in_place(self.r.as_ref(), w, Par::Seq);
            }
            Factors::Qr if tall => {
                // R̃⁻¹ (Q̃ᴴ y); Qᴴ as q_adjoint holds it, Q̃ᴴ = Qᵀ on the left
                let (qa, conj) = self.q_adjoint();
                let conj = conj.compose(S::CONJ);
                matmul_with_conj(
                    w.rb_mut(),
                    Accum::Replace,
                    qa,
                    conj,
                    y,
                    Conj::No,
                    one,
                    Par::Seq,
                );
                solve_upper_triangular_in_place_with_conj(self.r.as_ref(), S::CONJ, w, Par::Seq);
            }
            Factors::Qr => {
                // Q̃ (R̃⁻ᴴ y): R̃ᴴ t = y is a lower triangular solve
                let k = self.m.min(self.n);
                self.form_q_adjoint();
                let mut t = self.tmp.as_mut().submatrix_mut(0, 0, k, q);
                t.copy_from(y);
                solve_lower_triangular_in_place_with_conj(
                    self.r.as_ref().transpose(),
                    S::CONJ.compose(Conj::Yes),
                    t.rb_mut(),
                    Par::Seq,
                );
                // Qᴴ = conj(qa) (if conj): Q̃ is qaᵀ, conjugated unless on the left
                let (qa, conj) = held_q_adjoint(self.q_in_qh, &self.qh, &self.q);
                let conj = conj.compose(S::CONJ).compose(Conj::Yes);
                matmul_with_conj(
                    w,
                    Accum::Replace,
                    qa.transpose(),
                    conj,
                    t.rb(),
                    Conj::No,
                    one,
                    Par::Seq,
                );
            }
            Factors::Svd => {
                let r = self.rank;
                if r == 0 {
                    w.fill(c64::new(0.0, 0.0));
                    return;
                }
                let (m, n) = (self.m, self.n);
                if n * r * m + n * m * q < r * q * (m + n) {
                    // Ĉ⁺ (the 2^e of a scaled line after the product: 2^e Ĉ⁺
                    // may overflow where 2^e Ĉ⁺ y does not)
                    self.form_pinv();
                    let pinv = self.pinv.as_ref();
                    let a = if S::RIGHT { pinv } else { pinv.transpose() };
                    matmul(w.rb_mut(), Accum::Replace, a, y, one, Par::Seq);
                    self.scale_back::<S>(w);
                    return;
                }
                // A = Ũ Σ Ṽᴴ: Ṽ (Σ_r⁻¹ (Ũ_rᴴ y)), with Ũ = U, Ṽ = V on the
                // right and Ũ = conj(V), Ṽ = conj(U) on the left
                let (u, v) = (self.u.as_ref().subcols(0, r), self.v.as_ref().subcols(0, r));
                let (ut, vt) = if S::RIGHT { (u, v) } else { (v, u) };
                let mut t = self.tmp.as_mut().submatrix_mut(0, 0, r, q);
                matmul_with_conj(
                    t.rb_mut(),
                    Accum::Replace,
                    ut.transpose(),
                    S::CONJ.compose(Conj::Yes),
                    y,
                    Conj::No,
                    one,
                    Par::Seq,
                );
                for i in 0..r {
                    let g = self.inv_s[i];
                    for j in 0..q {
                        t[(i, j)] *= g;
                    }
                }
                matmul_with_conj(
                    w.rb_mut(),
                    Accum::Replace,
                    vt,
                    S::CONJ,
                    t.rb(),
                    Conj::No,
                    one,
                    Par::Seq,
                );
                self.scale_back::<S>(w);
            }
        }
    }

    /// `w *= 2^e` of a line decomposed scaled: `Cc⁺ = 2^e Ĉ⁺` (see `scale`).
    fn scale_back<S: Side>(&self, w: MatMut<'_, c64>) {
        if let Some(p) = self.scale {
            // (in the caller's orientation: w's own unit stride)
            if S::RIGHT {
                p.scale_in_place(w);
            } else {
                p.scale_in_place(w.transpose_mut());
            }
        }
    }

    /// Whether `Qᴴ y` for `q` columns of a tall QR line is cheaper through
    /// the reflectors (about `(2m − n) n q` multiply-adds) than by forming
    /// `Q` (`(m − n/3) n²`) and a GEMM (`m n q`).
    fn reflect_right(&self, q: usize) -> bool {
        let (m, n, q) = (self.m as f64, self.n as f64, q as f64);
        (2.0 * m - n) * n * q < (m - n / 3.0) * n * n + m * n * q
    }

    /// The full pseudo-inverse `Cc⁺ = V_r Σ_r⁻¹ U_rᴴ` (n × m) of an SVD line.
    pub fn pinv_into(&mut self, mut out: MatMut<'_, c64>) {
        self.pinv_unscaled_into(out.rb_mut());
        if let (Some(p), Factors::Svd) = (self.scale, self.factors) {
            if self.rank > 0 {
                p.scale_in_place(out);
            }
        }
    }

    /// [`Self::pinv_into`] of the matrix decomposed: `Ĉ⁺` of a scaled line.
    fn pinv_unscaled_into(&mut self, out: MatMut<'_, c64>) {
        let r = self.rank;
        let mut out = out;
        if self.factors == Factors::Lu {
            // Nothing truncated: the pseudo-inverse is the inverse.
            let stack = MemStack::new(&mut self.buf);
            let perm = unsafe { PermRef::new_unchecked(&self.perm, &self.perm_inv, self.m) };
            lu_inverse::inverse(
                out,
                self.lu.as_ref(),
                self.lu.as_ref(),
                perm,
                Par::Seq,
                stack,
            );
            return;
        }
        if self.factors == Factors::Qr {
            if self.m > self.n {
                // R⁻¹ Qᴴ
                match self.q_adjoint() {
                    (qa, Conj::No) => out.copy_from(qa),
                    (qa, Conj::Yes) => out.copy_from(qa.conjugate()),
                }
                solve_upper_triangular_in_place(self.r.as_ref(), out, Par::Seq);
            } else {
                // Q R⁻ᴴ
                self.form_q();
                out.copy_from(self.q.as_ref());
                solve_upper_triangular_in_place(
                    self.r.as_ref().conjugate(),
                    out.transpose_mut(),
                    Par::Seq,
                );
            }
            return;
        }
        if r == 0 {
            out.fill(c64::new(0.0, 0.0));
            return;
        }
        // Σ_r⁻¹ U_rᴴ = (U_r Σ_r⁻¹)ᴴ since Σ is real.
        for j in 0..r {
            let g = self.inv_s[j];
            for i in 0..self.m {
                self.scaled_u[(i, j)] = self.u[(i, j)] * g;
            }
        }
        matmul(
            out.rb_mut(),
            Accum::Replace,
            self.v.as_ref().subcols(0, r),
            self.scaled_u.as_ref().subcols(0, r).adjoint(),
            c64::new(1.0, 0.0),
            Par::Seq,
        );
    }

    /// `Ĉ⁺` (unscaled) into the internal buffer.
    fn form_pinv(&mut self) {
        let mut p = std::mem::replace(&mut self.pinv, Mat::zeros(0, 0));
        self.pinv_unscaled_into(p.as_mut());
        self.pinv = p;
    }
}
