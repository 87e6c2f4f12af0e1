//! The 1-norm condition estimate of an LU line, `κ̂₁ = ‖C‖₁ · est(‖C⁻¹‖₁)`:
//! Hager's estimator with Higham's refinements as LAPACK's `zlacn2` (Higham,
//! *Accuracy and Stability*, Alg. 15.4), run to convergence for the report
//! or one iteration for the certificate that an LU gives the truncated
//! pseudo-inverse (eq. 4.25).
//!
//! Its probe solves are plain column sweeps over the packed LU factors,
//! compiled for the widest vector unit the processor has; the first sweep
//! carries the alternating vector along. `‖C‖₁` is exact ([`norm1`]) or
//! bracketed without square roots ([`Norm1Bounds`]); the estimate of a
//! triangular factor ([`triangular_norms1`]) certifies a QR line.

use super::Factorizer;
use crate::cvec::{self, modulus};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Mat, MatRef, Par};

/// How far the estimate of `‖C⁻¹‖₁` goes ([`Factorizer::inv_norm1_estimate`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Estimate {
    /// Reported to the user: zlacn2's five iterations at most.
    Report,
    /// The certificate that an LU gives the pseudo-inverse: one iteration of
    /// Hager's estimator (three sweeps of the factors, the alternating vector
    /// solved with the first). One iteration is usually the converged
    /// estimate (Higham, *Accuracy and Stability*, §15.3), and the
    /// certificate's [`CERTIFY_MARGIN`](super::CERTIFY_MARGIN) covers an estimate 100 times low.
    Certificate,
}

impl Estimate {
    fn iterations(self) -> usize {
        match self {
            Estimate::Report => 5,
            Estimate::Certificate => 2,
        }
    }
}

/// `‖C‖₁` bracketed without square roots: the column sums of `|re| + |im|`
/// (the 1-norm of `C` as a real `2m × n` matrix) are at least the moduli's
/// and at most `√2` times them, so `hi` is that largest sum and `lo = hi/√2`.
/// On Zen 3 the square roots of [`norm1`] cost 5 µs at m = 60 and 23 µs at
/// m = 120, as much as the rest of the certificate.
#[derive(Clone, Copy, Debug)]
pub(super) struct Norm1Bounds {
    pub(super) lo: f64,
    pub(super) hi: f64,
}

impl Norm1Bounds {
    /// Of a matrix with unit row stride (the LU's copy of a line).
    /// (`inline`: compiled into the LU's copy-and-norm, as it was when the
    /// two shared a module.)
    #[inline]
    pub(super) fn of(c: MatRef<'_, c64>) -> Self {
        let (m, n) = c.shape();
        let mut hi = 0.0f64;
        for j in 0..n {
            let col: &[f64] = if m == 0 {
                &[]
            } else {
                assert!(m == 1 || c.row_stride() == 1);
                // SAFETY: column j of a matrix with unit row stride is m
                // consecutive values, 2m consecutive f64.
                unsafe { std::slice::from_raw_parts(c.ptr_at(0, j) as *const f64, 2 * m) }
            };
            // sixteen partial sums: four vector additions in flight, not one
            // (an addition's latency would bound the loop)
            let mut acc = [0.0f64; 16];
            let chunks = col.chunks_exact(16);
            let rest: f64 = chunks.remainder().iter().map(|v| v.abs()).sum();
            for ch in chunks {
                for k in 0..16 {
                    acc[k] += ch[k].abs();
                }
            }
            hi = hi.max(acc.iter().sum::<f64>() + rest);
        }
        Norm1Bounds {
            lo: hi / std::f64::consts::SQRT_2,
            hi,
        }
    }
}

impl Factorizer {
    /// Hager–Higham estimate of ‖C⁻¹‖₁ from the LU factors (LAPACK zlacn2),
    /// as far as `how` asks.
    pub(super) fn inv_norm1_estimate(&mut self, how: Estimate) -> f64 {
        let n = self.m;
        let est = if n == 1 {
            1.0 / modulus(self.lu[(0, 0)])
        } else {
            self.hager_higham(how.iterations())
        };
        self.last_inv_norm1 = est;
        est
    }

    /// Hager's estimator (Higham, *Accuracy and Stability*, Alg. 15.4) with
    /// at most `iterations` iterations and zlacn2's alternating vector, which
    /// guards against a poor local maximum. The alternating vector is solved
    /// with the first probe, in one sweep of the factors.
    fn hager_higham(&mut self, iterations: usize) -> f64 {
        let n = self.m;
        let nf = n as f64;
        for i in 0..n {
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            self.probe[(i, 0)] = c64::new(1.0 / nf, 0.0);
            self.probe[(i, 1)] = c64::new(sign * (1.0 + i as f64 / (nf - 1.0)), 0.0);
        }
        self.lu_solve_probe_pair();
        let alt = 2.0 * (0..n).map(|i| modulus(self.probe[(i, 1)])).sum::<f64>() / (3.0 * nf);
        let mut est = self.probe_norm1();
        self.probe_to_signs();
        self.lu_solve_probe(true);
        let mut j = self.probe_argmax();
        for iter in 2..=iterations {
            for i in 0..n {
                self.probe[(i, 0)] = c64::new(if i == j { 1.0 } else { 0.0 }, 0.0);
            }
            self.lu_solve_probe(false);
            let new = self.probe_norm1();
            if new <= est {
                break;
            }
            est = new;
            if iter == iterations {
                break;
            }
            self.probe_to_signs();
            self.lu_solve_probe(true);
            let jlast = j;
            j = self.probe_argmax();
            if modulus(self.probe[(jlast, 0)]) == modulus(self.probe[(j, 0)]) {
                break;
            }
        }
        est.max(alt)
    }

    /// `probe ← C⁻¹ probe` (or `C⁻ᴴ probe`) from the packed factors of
    /// `P C = L U`, one vector: plain column sweeps over the factors, which
    /// for one right-hand side cost a fraction of a general triangular
    /// solve's set-up (the estimate does five to seven of them per line).
    pub(super) fn lu_solve_probe(&mut self, adjoint: bool) {
        let b = self.probe.col_as_slice_mut(0);
        let (lu, perm, dinv, t) = (
            self.lu.as_ref(),
            &self.perm,
            &self.diag_inv,
            &mut self.probe_tmp,
        );
        solve_vec(lu, perm, dinv, t, b, adjoint);
    }

    /// Both columns of `probe` ← `C⁻¹ probe`, in one sweep of the factors.
    pub(super) fn lu_solve_probe_pair(&mut self) {
        let (first, second) = self.probe.as_mut().split_at_col_mut(1);
        let (Some(b0), Some(b1)) = (
            first.col_mut(0).try_as_col_major_mut(),
            second.col_mut(0).try_as_col_major_mut(),
        ) else {
            unreachable!("the columns of a faer Mat are contiguous")
        };
        solve_vec_pair(
            self.lu.as_ref(),
            &self.perm,
            &self.diag_inv,
            &mut self.probe_tmp,
            [b0.as_slice_mut(), b1.as_slice_mut()],
        );
    }

    fn probe_norm1(&self) -> f64 {
        (0..self.m).map(|i| modulus(self.probe[(i, 0)])).sum()
    }

    fn probe_to_signs(&mut self) {
        for i in 0..self.m {
            let z = self.probe[(i, 0)];
            let a = modulus(z);
            self.probe[(i, 0)] = if a > f64::MIN_POSITIVE {
                z / a
            } else {
                c64::new(1.0, 0.0)
            };
        }
    }

    fn probe_argmax(&self) -> usize {
        let mut best = 0;
        let mut val = -1.0;
        for i in 0..self.m {
            let a = modulus(self.probe[(i, 0)]);
            if a > val {
                val = a;
                best = i;
            }
        }
        best
    }
}

/// `b ← C⁻¹ b` (or `C⁻ᴴ b`) for one vector from the packed factors `lu`
/// of `P C = L U` and `1/u_ii` (`dinv`; `t`: scratch of the same length),
/// compiled for the widest vector unit the processor has.
fn solve_vec(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: &mut [c64],
    adjoint: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if cvec::level() == cvec::AVX2 {
        // SAFETY: the features were detected at run time.
        return unsafe { solve_vec_avx2(lu, perm, dinv, t, b, adjoint) };
    }
    solve_vec_generic::<{ cvec::PORTABLE }>(lu, perm, dinv, t, b, adjoint)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn solve_vec_avx2(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: &mut [c64],
    adjoint: bool,
) {
    solve_vec_generic::<{ cvec::AVX2 }>(lu, perm, dinv, t, b, adjoint)
}

/// `L`: the kernel level the caller is compiled for ([`cvec::level`]).
#[inline(always)]
fn solve_vec_generic<const L: u8>(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: &mut [c64],
    adjoint: bool,
) {
    let n = b.len();
    let col = |j: usize| -> &[c64] {
        // SAFETY: the factors are a column-major n × n matrix (unit row stride).
        unsafe { std::slice::from_raw_parts(lu.ptr_at(0, j), n) }
    };
    if !adjoint {
        forward_sweeps::<L, 1>(lu, perm, dinv, [&mut t[..n]], [b]);
    } else {
        // Cᴴ = Uᴴ Lᴴ P: Uᴴ w = b, Lᴴ v = w, x = Pᵀ v
        for j in 0..n {
            let c = col(j);
            let dot = cvec::dot_conj_for::<L>(&c[..j], &b[..j]);
            b[j] = (b[j] - dot) * dinv[j].conj();
        }
        for j in (0..n).rev() {
            let dot = cvec::dot_conj_for::<L>(&col(j)[j + 1..n], &b[j + 1..n]);
            b[j] -= dot;
        }
        for i in 0..n {
            t[perm[i]] = b[i];
        }
        b.copy_from_slice(&t[..n]);
    }
}

/// `b ← C⁻¹ b` for two vectors at once ([`solve_vec`]'s forward sweeps):
/// each column of the factors is read from L2 once, for the first vector,
/// and from L1 for the second. `t`: scratch of twice the length.
fn solve_vec_pair(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: [&mut [c64]; 2],
) {
    #[cfg(target_arch = "x86_64")]
    if cvec::level() == cvec::AVX2 {
        // SAFETY: the features were detected at run time.
        return unsafe { solve_vec_pair_avx2(lu, perm, dinv, t, b) };
    }
    solve_vec_pair_generic::<{ cvec::PORTABLE }>(lu, perm, dinv, t, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn solve_vec_pair_avx2(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: [&mut [c64]; 2],
) {
    solve_vec_pair_generic::<{ cvec::AVX2 }>(lu, perm, dinv, t, b)
}

#[inline(always)]
fn solve_vec_pair_generic<const L: u8>(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: [&mut [c64]; 2],
) {
    let n = b[0].len();
    let (t0, t1) = t[..2 * n].split_at_mut(n);
    forward_sweeps::<L, 2>(lu, perm, dinv, [t0, t1], b);
}

/// `b_k ← C⁻¹ b_k = U⁻¹ L⁻¹ P b_k` for `N` vectors from the packed factors
/// (`dinv`: `1/u_ii`; `t`: scratch of the same length per vector), column
/// sweeps: each column of the factors serves every vector while it is in
/// L1. A column whose multipliers are all zero is skipped (the estimate's
/// unit vectors start with zeros: nothing to sweep).
#[inline(always)]
fn forward_sweeps<const L: u8, const N: usize>(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: [&mut [c64]; N],
    b: [&mut [c64]; N],
) {
    let n = b[0].len();
    assert!(dinv.len() >= n && perm.len() >= n);
    assert!(b.iter().all(|b| b.len() == n) && t.iter().all(|t| t.len() == n));
    let col = |j: usize| -> &[c64] {
        // SAFETY: the factors are a column-major n × n matrix (unit row stride).
        unsafe { std::slice::from_raw_parts(lu.ptr_at(0, j), n) }
    };
    let zero = c64::new(0.0, 0.0);
    let mut t = t;
    for (t, b) in t.iter_mut().zip(&b) {
        for i in 0..n {
            t[i] = b[perm[i]];
        }
    }
    // L U x = P b
    for j in 0..n {
        let c = &col(j)[j + 1..n];
        let z: [c64; N] = std::array::from_fn(|k| t[k][j]);
        if z.iter().all(|&z| z == zero) {
            continue;
        }
        for (t, &z) in t.iter_mut().zip(&z) {
            cvec::axpy_neg_for::<L>(&mut t[j + 1..n], c, z);
        }
    }
    for j in (0..n).rev() {
        let c = &col(j)[..j];
        for t in t.iter_mut() {
            let z = t[j] * dinv[j];
            t[j] = z;
            cvec::axpy_neg_for::<L>(&mut t[..j], c, z);
        }
    }
    for (t, b) in t.iter().zip(b) {
        b.copy_from_slice(t);
    }
}

/// `κ₁(R) = ‖R‖₁ ‖R⁻¹‖₁`, the inverse's norm by Hager's estimator (Higham,
/// *Accuracy and Stability*, Alg. 15.4): a few triangular solves of `n²`.
pub fn triangular_cond1(r: MatRef<'_, c64>) -> f64 {
    let (norm1, inv1) = triangular_norms1(r);
    norm1 * inv1
}

/// `(‖R‖₁, ‖R⁻¹‖₁)` of an upper triangular `R`, the second by Hager's
/// estimator (see [`triangular_cond1`]); `‖R⁻¹‖₁ = ∞` for a zero pivot.
pub fn triangular_norms1(r: MatRef<'_, c64>) -> (f64, f64) {
    let n = r.nrows();
    if n == 0 {
        return (1.0, 1.0);
    }
    // (moduli by `modulus`: a plain square root where no part over- or underflows)
    let norm1 = (0..n)
        .map(|j| (0..=j).map(|i| modulus(r[(i, j)])).sum::<f64>())
        .fold(0.0, f64::max);
    if (0..n).any(|i| r[(i, i)] == c64::new(0.0, 0.0)) {
        return (norm1, f64::INFINITY);
    }
    // one buffer for the estimator's vectors x, y, z and the alternative
    let mut w = Mat::<c64>::zeros(n, 4);
    let norm1_of = |v: faer::ColRef<'_, c64>| v.iter().map(|&z| modulus(z)).sum::<f64>();
    w.col_mut(0).fill(c64::new(1.0 / n as f64, 0.0));
    let mut est = 0.0f64;
    let mut last_j = usize::MAX;
    for _ in 0..5 {
        let (x, mut rest) = w.as_mut().split_at_col_mut(1);
        let (mut y, mut z) = rest.rb_mut().split_at_col_mut(1);
        y.copy_from(x.rb());
        solve_upper_triangular_in_place(r, y.rb_mut(), Par::Seq);
        let y1 = norm1_of(y.rb().col(0));
        if !y1.is_finite() {
            return (norm1, f64::INFINITY);
        }
        if y1 <= est {
            break;
        }
        est = y1;
        let mut z = z.rb_mut().subcols_mut(0, 1);
        for i in 0..n {
            let v = y[(i, 0)];
            let a = modulus(v);
            z[(i, 0)] = if a > 0.0 { v / a } else { c64::new(1.0, 0.0) };
        }
        solve_lower_triangular_in_place(r.adjoint(), z.rb_mut(), Par::Seq);
        let (j, zmax) = (0..n)
            .map(|i| (i, modulus(z[(i, 0)])))
            .fold((0, -1.0), |a, b| if b.1 > a.1 { b } else { a });
        let ztx: f64 = (0..n).map(|i| (z[(i, 0)].conj() * x[(i, 0)]).re).sum();
        if zmax <= ztx || j == last_j {
            break;
        }
        last_j = j;
        let mut x = x;
        x.fill(c64::new(0.0, 0.0));
        x[(j, 0)] = c64::new(1.0, 0.0);
    }
    // Higham's alternative vector guards against the estimator's worst cases
    let mut alt = w.as_mut().subcols_mut(3, 1);
    for i in 0..n {
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        alt[(i, 0)] = c64::new(sign * (1.0 + i as f64 / (n.max(2) - 1) as f64), 0.0);
    }
    solve_upper_triangular_in_place(r, alt.rb_mut(), Par::Seq);
    let alt1 = norm1_of(alt.rb().col(0)) * 2.0 / (3.0 * n as f64);
    (norm1, est.max(alt1))
}

/// The 1-norm (largest column sum of moduli) of a matrix.
///
/// Summed along the unit stride with `√(re² + im²)` (vectorised); only a
/// result that over- or underflows is summed again with [`modulus`].
pub fn norm1(c: MatRef<'_, c64>) -> f64 {
    norm1_with(c, &mut vec![0.0; c.ncols()])
}

/// [`norm1`] with the caller's scratch of at least `c.ncols()` column sums.
pub fn norm1_with(c: MatRef<'_, c64>, sums: &mut [f64]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if cvec::level() == cvec::AVX2 {
        // SAFETY: the features are present.
        return unsafe { norm1_avx2(c, sums) };
    }
    norm1_generic(c, sums)
}

/// [`norm1_with`] compiled with AVX2: the square roots four at a time (the
/// generic build takes them two at a time, a third of the certified path's
/// cost at m = 60).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn norm1_avx2(c: MatRef<'_, c64>, sums: &mut [f64]) -> f64 {
    norm1_generic(c, sums)
}

#[inline(always)]
fn norm1_generic(c: MatRef<'_, c64>, sums: &mut [f64]) -> f64 {
    let (m, n) = c.shape();
    let quick = |z: &c64| (z.re * z.re + z.im * z.im).sqrt();
    let fast = if c.col_stride() == 1 && m > 0 {
        // row-major: accumulate the column sums row by row
        let sums = &mut sums[..n];
        sums.fill(0.0);
        for i in 0..m {
            // SAFETY: row i of a matrix with unit column stride is n consecutive values.
            let row = unsafe { std::slice::from_raw_parts(c.ptr_at(i, 0), n) };
            sums.iter_mut().zip(row).for_each(|(s, z)| *s += quick(z));
        }
        sums.iter().copied().fold(0.0, f64::max)
    } else if c.row_stride() == 1 && n > 0 {
        (0..n)
            .map(|j| {
                // SAFETY: column j of a matrix with unit row stride is m consecutive values.
                let col = unsafe { std::slice::from_raw_parts(c.ptr_at(0, j), m) };
                // four partial sums: a sequential float sum does not vectorise
                let mut acc = [0.0f64; 4];
                let chunks = col.chunks_exact(4);
                let rest: f64 = chunks.remainder().iter().map(quick).sum();
                for ch in chunks {
                    for k in 0..4 {
                        acc[k] += quick(&ch[k]);
                    }
                }
                acc.iter().sum::<f64>() + rest
            })
            .fold(0.0, f64::max)
    } else {
        f64::NAN
    };
    if fast.is_normal() && fast < f64::MAX / 4.0 && fast > 1e-150 {
        return fast;
    }
    (0..n)
        .map(|j| (0..m).map(|i| modulus(c[(i, j)])).sum::<f64>())
        .fold(0.0, f64::max)
}
