//! `method="pinv"` lines without an SVD: CholeskyQR2 or Householder QR with a
//! certified 1-norm condition estimate.

use super::*;

use crate::factor::cholqr2;
pub use crate::factor::CHOLQR2_COND;

/// `method="pinv"` on a well-conditioned tall line by CholeskyQR2: `G =
/// HᴴH = L₁L₁ᴴ`, `Q₁ᴴ = L₁⁻¹Hᴴ`, `Q₁ᴴQ₁ = L₂L₂ᴴ`, `Qᴴ = L₂⁻¹Q₁ᴴ`, `R = L₂ᴴL₁ᴴ`
/// — a GEMM and two small Cholesky factors instead of Householder
/// reflections. Returns `false` (nothing written) when the first factor is
/// not certified well-conditioned enough; the Householder QR then runs.
#[allow(clippy::too_many_arguments)]
pub(super) fn cholqr2_line(
    w: &mut Work,
    uv: ScaledU<'_>,
    csd: bool,
    rtol: f64,
    (units, line): (Units, usize),
    report: &mut [f64],
    forces: Option<&mut [c64]>,
) -> Result<bool> {
    let n = w.hl.ncols();
    let Some(kappa1) = cholqr2(
        w.hl.as_ref(),
        w.l1.as_mut(),
        w.l2.as_mut(),
        w.qh.as_mut(),
        w.rr.as_mut(),
        (w.q1h.as_mut(), w.inv_l2.as_mut()),
        MemStack::new(&mut w.buf),
        |n1, inv1| certified(n1 * inv1, n, rtol),
    ) else {
        return Ok(false);
    };
    // f = R⁻¹ Qᴴ u with R⁻¹ = L₁⁻ᴴ L₂⁻ᴴ, at the line's unit scale (scaled back)
    let (residual, norm);
    if csd {
        // P = Qᴴ S Q, S_ff = R⁻¹ P R⁻ᴴ
        uv.product(w.z.as_mut(), w.qh.as_ref());
        gemm(w.zz.as_mut(), w.z.as_ref(), w.qh.as_ref().adjoint());
        let total: f64 = uv.trace();
        let inside: f64 = (0..n).map(|i| w.zz[(i, i)].re).sum();
        residual = units::ldexp((total - inside).max(0.0).sqrt(), -units.u);
        match forces {
            Some(dst) => {
                let mut x = w.zz.as_mut();
                solve_upper_triangular_in_place(w.l2.as_ref().adjoint(), x.rb_mut(), Par::Seq);
                solve_upper_triangular_in_place(w.l1.as_ref().adjoint(), x.rb_mut(), Par::Seq);
                let mut o = row_major_mut(dst, n, n);
                o.copy_from(x.rb().adjoint());
                solve_upper_triangular_in_place(w.l2.as_ref().adjoint(), o.rb_mut(), Par::Seq);
                solve_upper_triangular_in_place(w.l1.as_ref().adjoint(), o.rb_mut(), Par::Seq);
                let tr: f64 = (0..n).map(|j| o[(j, j)].re).sum();
                hermitise(o.rb_mut());
                scale_back(o, units.forces(true), line)?;
                norm = units::ldexp(tr.max(0.0).sqrt(), units.forces(false));
            }
            None => norm = f64::NAN,
        }
    } else {
        let c = uv.ncols();
        uv.product(w.z.as_mut(), w.qh.as_ref());
        let total: f64 = uv.frob2();
        let inside: f64 = (0..c)
            .map(|j| (0..n).map(|i| w.z[(i, j)].norm_sqr()).sum::<f64>())
            .sum();
        residual = units::ldexp((total - inside).max(0.0).sqrt(), -units.u);
        match forces {
            Some(dst) => {
                solve_upper_triangular_in_place(w.l2.as_ref().adjoint(), w.z.as_mut(), Par::Seq);
                solve_upper_triangular_in_place(w.l1.as_ref().adjoint(), w.z.as_mut(), Par::Seq);
                let mut o = row_major_mut(dst, n, c);
                o.copy_from(w.z.as_ref());
                norm = units::ldexp(frob2(o.rb()).sqrt(), units.forces(false));
                scale_back(o, units.forces(false), line)?;
            }
            None => norm = f64::NAN,
        }
    }
    write_certified(report, n, residual, norm, kappa1);
    Ok(true)
}

/// The largest 1-norm condition of `R` (upper triangular) that still
/// certifies the QR answer as numpy's `pinv` answer: `κ₂ ≤ n κ₁` and the
/// Hager–Higham estimate of `‖R⁻¹‖₁` may fall short of it by a small factor
/// (10 allowed), so a line passes when `10 n κ̂₁` is below both `1/rtol`
/// (no singular value would be cut) and `0.01/ε` (QR and SVD agree to
/// rounding).
pub(super) fn certified(kappa1: f64, n: usize, rtol: f64) -> bool {
    let limit = (0.01 / f64::EPSILON).min(if rtol > 0.0 {
        1.0 / rtol
    } else {
        f64::INFINITY
    });
    kappa1.is_finite() && 10.0 * n as f64 * kappa1 < limit
}

pub(super) use crate::factor::triangular_cond1;

/// The certified QR answer: `f = R⁻¹ Qᴴ u`, or `S_ff = R⁻¹ (QᴴSQ)₁₁ R⁻ᴴ`,
/// scaled back; returns `‖f‖` (or `√tr S_ff`).
pub(super) fn solve_certified(
    w: &mut Work,
    dst: Option<&mut [c64]>,
    n: usize,
    c: usize,
    csd: bool,
    (units, line): (Units, usize),
) -> Result<f64> {
    let Some(dst) = dst else {
        return Ok(f64::NAN);
    };
    // at the line's unit scale, scaled back at the end
    if csd {
        // X = R⁻¹ P (in zz's top block), then S_ff = R⁻¹ Xᴴ
        let mut x = w.zz.as_mut().get_mut(..n, ..n);
        solve_upper_triangular_in_place(w.rr.as_ref(), x.rb_mut(), Par::Seq);
        let mut o = row_major_mut(dst, n, n);
        o.copy_from(x.rb().adjoint());
        solve_upper_triangular_in_place(w.rr.as_ref(), o.rb_mut(), Par::Seq);
        let tr: f64 = (0..n).map(|j| o[(j, j)].re).sum();
        hermitise(o.rb_mut());
        scale_back(o, units.forces(true), line)?;
        Ok(units::ldexp(tr.max(0.0).sqrt(), units.forces(false)))
    } else {
        let mut top = w.z.as_mut().get_mut(..n, ..);
        solve_upper_triangular_in_place(w.rr.as_ref(), top.rb_mut(), Par::Seq);
        let mut o = row_major_mut(dst, n, c);
        o.copy_from(top.rb());
        let norm = units::ldexp(frob2(o.rb()).sqrt(), units.forces(false));
        scale_back(o, units.forces(false), line)?;
        Ok(norm)
    }
}

pub(super) fn write_certified(dst: &mut [f64], n: usize, residual: f64, norm: f64, kappa1: f64) {
    dst[0] = n as f64;
    dst[1] = n as f64;
    dst[2] = n as f64;
    dst[3] = residual;
    dst[4] = norm;
    dst[5] = f64::NAN;
    dst[6] = f64::NAN;
    dst[7] = f64::NAN;
    dst[8] = kappa1;
    dst[9] = 1.0;
}
