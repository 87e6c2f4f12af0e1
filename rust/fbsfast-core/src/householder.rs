//! Householder QR of a tall matrix in faer's blocked form (the thin QR of
//! eqs. 4.25's rectangular lines and of the force inversion).
//!
//! The factorisation is the textbook blocked one (LAPACK `zgeqrf`): each
//! panel of `bs` columns is reduced column by column, its reflectors are
//! accumulated into the upper triangular `T` of the UT transform
//! (`H₁ ⋯ H_b = I − V T⁻¹ Vᴴ`, `T_ii = τ_i`, `T_il = v_iᴴ v_l`; Joffrain et
//! al., ACM TOMS 32, 2006), and the trailing columns are updated by faer's
//! block reflector (GEMMs). The result is exactly faer's format — reflectors
//! `v = (1, v₂, …)` below the diagonal, `R` on and above it, `T` of block
//! `j` in `block[0..bs, j..j + bs]` — so faer's routines apply `Q` and form
//! it ([`thin_q`]).
//!
//! Why not faer's `qr_in_place`: it computes two robust (scaled, three
//! accumulator) 2-norms per column through a generic SIMD dispatch, which
//! at the sizes of an interface or SEMM operator (100–500 rows) cost more
//! than the reflections themselves (about 11 % of a SEMM line by perf).
//! Here a column's norm is one plain sum of squares, and the robust norm
//! runs only where that sum could have under- or overflowed.

use crate::cvec;
use faer::dyn_stack::MemStack;
use faer::linalg::householder;
use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::linalg::qr::no_pivoting::factor as qr_factor;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, Conj, MatMut, MatRef, Par};

/// Below this sum of squares (and for a non-finite one) the column's norm
/// is recomputed with faer's scaled `norm_l2`: the squares of entries
/// under about `1e-146` lose precision as subnormals.
const SUMSQ_SAFE_MIN: f64 = 1e-280;

/// The panel width of [`householder_qr`] for `k` columns: 16 (at most
/// `k`). Measured on SEMM's 120 × 100 operator (paired runs, one core): 16
/// beat faer's recommended 8 and 32 (a wider panel does more of its work in
/// the column-by-column part, a narrower one makes the trailing GEMMs thin).
pub fn block_size(k: usize) -> usize {
    k.clamp(1, 16)
}

/// Householder QR of a tall `a` (`m × n`, `m ≥ n`) in place (faer's
/// blocked form, `block` its `bs × n` factor), with `R` copied into `r`
/// (`n × n`, zeros below the diagonal).
pub fn householder_qr(
    mut a: MatMut<'_, c64>,
    block: MatMut<'_, c64>,
    mut r: MatMut<'_, c64>,
    stack: &mut MemStack,
) {
    if a.row_stride() == 1 && a.nrows() >= a.ncols() {
        blocked_qr(a.rb_mut(), block, stack);
    } else {
        qr_factor::qr_in_place(a.rb_mut(), block, Par::Seq, stack, Default::default());
    }
    let n = r.ncols();
    for j in 0..n {
        for i in 0..n {
            r[(i, j)] = if i <= j {
                a[(i, j)]
            } else {
                c64::new(0.0, 0.0)
            };
        }
    }
}

/// The thin `Q` (`m × n`) of a Householder QR held as `basis` and `block`
/// (a Householder product of `n` columns: applying it is then a GEMM,
/// several times faster than applying the reflectors to many columns).
pub fn thin_q(
    basis: MatRef<'_, c64>,
    block: MatRef<'_, c64>,
    mut q: MatMut<'_, c64>,
    stack: &mut MemStack,
) {
    q.fill(c64::new(0.0, 0.0));
    for i in 0..q.ncols() {
        q[(i, i)] = c64::new(1.0, 0.0);
    }
    householder::apply_block_householder_sequence_on_the_left_in_place_with_conj(
        basis,
        block,
        Conj::No,
        q,
        Par::Seq,
        stack,
    );
}

/// The blocked QR of a column-major tall `a` into faer's format; `block`
/// is `bs × n` and the scratch is faer's `qr_in_place_scratch(m, n, bs)`.
fn blocked_qr(mut a: MatMut<'_, c64>, mut block: MatMut<'_, c64>, stack: &mut MemStack) {
    let (m, n) = a.shape();
    let bs = block.nrows().max(1);
    let one = c64::new(1.0, 0.0);
    let mut p0 = 0;
    while p0 < n {
        let pb = bs.min(n - p0);
        for j in p0..p0 + pb {
            let tau = reflect(a.rb_mut(), j, p0 + pb);
            block[(j - p0, j)] = c64::new(tau, 0.0);
        }
        // the strict upper part of the panel's T: v_iᴴ v_l, v unit lower
        {
            let v = a.rb().get(p0..m, p0..p0 + pb);
            let (v0, v1) = v.split_at_row(pb);
            let mut t = block.rb_mut().get_mut(0..pb, p0..p0 + pb);
            tri_matmul(
                t.rb_mut(),
                BlockStructure::UnitTriangularUpper,
                Accum::Replace,
                v0.adjoint(),
                BlockStructure::UnitTriangularUpper,
                v0,
                BlockStructure::UnitTriangularLower,
                one,
                Par::Seq,
            );
            tri_matmul(
                t.rb_mut(),
                BlockStructure::UnitTriangularUpper,
                Accum::Add,
                v1.adjoint(),
                BlockStructure::Rectangular,
                v1,
                BlockStructure::Rectangular,
                one,
                Par::Seq,
            );
        }
        if p0 + pb < n {
            let (v, rest) = a.rb_mut().get_mut(p0..m, ..).split_at_col_mut(p0 + pb);
            householder::apply_block_householder_transpose_on_the_left_in_place_with_conj(
                v.rb().get(.., p0..p0 + pb),
                block.rb().get(0..pb, p0..p0 + pb),
                Conj::Yes,
                rest,
                Par::Seq,
                stack,
            );
        }
        p0 += pb;
    }
}

/// The reflector of column `j` (rows `j..`), faer's convention
/// (`make_householder_in_place`: `v₀ = 1`, `β = −sign(x₀)‖x‖` written to
/// the diagonal, `τ = ‖v‖²/2`), applied to columns `j+1..end`; returns `τ`
/// (`∞` for an identity reflector: a zero column below the diagonal).
fn reflect(a: MatMut<'_, c64>, j: usize, end: usize) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if cvec::level() == cvec::AVX2 {
        // SAFETY: the features are present.
        return unsafe { reflect_avx2(a, j, end) };
    }
    reflect_generic::<{ cvec::PORTABLE }>(a, j, end)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn reflect_avx2(a: MatMut<'_, c64>, j: usize, end: usize) -> f64 {
    reflect_generic::<{ cvec::AVX2 }>(a, j, end)
}

#[inline(always)]
fn reflect_generic<const L: u8>(mut a: MatMut<'_, c64>, j: usize, end: usize) -> f64 {
    let m = a.nrows();
    let cs = a.col_stride();
    let base = a.rb_mut().as_ptr_mut();
    // SAFETY: `a` is column-major (row stride 1, checked by the caller): column
    // `c` is `m` consecutive values at `base + c·cs`, and the columns taken
    // here (j, then each c > j in turn) are distinct, so never aliased.
    let col = |c: usize| unsafe { std::slice::from_raw_parts_mut(base.offset(c as isize * cs), m) };
    let x = col(j);
    let (head, tail) = x[j..].split_first_mut().expect("j < m");
    let s = sum_squares(tail);
    // (a sum that underflowed to 0 may still be a non-zero column)
    let tail_norm = if s.is_finite() && s > SUMSQ_SAFE_MIN {
        s.sqrt()
    } else {
        faer::ColRef::from_slice(tail).norm_l2()
    };
    let mut head_norm = cvec::modulus(*head);
    if head_norm < f64::MIN_POSITIVE {
        *head = c64::new(0.0, 0.0);
        head_norm = 0.0;
    }
    if tail_norm < f64::MIN_POSITIVE {
        return f64::INFINITY;
    }
    let norm = head_norm.hypot(tail_norm);
    let sign = if head_norm != 0.0 {
        *head / head_norm
    } else {
        c64::new(1.0, 0.0)
    };
    let signed = sign * norm;
    let hwb_inv = cvec::recip(*head + signed);
    for t in tail.iter_mut() {
        *t *= hwb_inv;
    }
    *head = -signed;
    let g = tail_norm * cvec::modulus(hwb_inv);
    let tau = 0.5 * (1.0 + g * g);
    let v: &[c64] = tail;
    for c in j + 1..end {
        // x ← x − v (vᴴ x) / τ
        let y = col(c);
        let (yh, yt) = y[j..].split_first_mut().expect("j < m");
        let k = -(*yh + cvec::dot_conj_for::<L>(v, yt)) / tau;
        *yh += k;
        cvec::axpy_neg_for::<L>(yt, v, -k);
    }
    tau
}

/// `Σ |x_i|²` with four partial sums (vectorises).
#[inline(always)]
fn sum_squares(x: &[c64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let chunks = x.chunks_exact(4);
    let rest = chunks.remainder();
    for ch in chunks {
        for k in 0..4 {
            acc[k] += ch[k].re * ch[k].re + ch[k].im * ch[k].im;
        }
    }
    let mut s: f64 = acc.iter().sum();
    for z in rest {
        s += z.re * z.re + z.im * z.im;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::tests::random_stack;
    use faer::dyn_stack::{MemBuffer, StackReq};
    use faer::Mat;

    fn scratch(m: usize, n: usize, bs: usize) -> MemBuffer {
        MemBuffer::new(StackReq::any_of(&[
            qr_factor::qr_in_place_scratch::<c64>(m, n, bs, Par::Seq, Default::default()),
            householder::apply_block_householder_sequence_on_the_left_in_place_scratch::<c64>(
                m, bs, n,
            ),
        ]))
    }

    /// The same factors as faer's `qr_in_place` (to rounding), and `Q R = A`
    /// with `Q` orthonormal, for shapes around the block size, graded and
    /// rank-deficient columns.
    #[test]
    fn blocked_qr_is_faers_qr_with_plain_norms() {
        for (m, n, bs, seed) in [
            (7, 7, 4, 1u64),
            (40, 13, 4, 2),
            (120, 100, 16, 3),
            (65, 33, 32, 4),
            (9, 1, 8, 5),
            (50, 20, 1, 6),
        ] {
            for case in 0..3 {
                let d = random_stack([1, m, n], seed);
                let mut a = Mat::from_fn(m, n, |i, j| d[i * n + j]);
                if case == 0 && seed == 5 {
                    // entries near 1e-300: every square underflows
                    for z in a.as_mut().col_iter_mut().flat_map(|c| c.iter_mut()) {
                        *z *= 1e-300;
                    }
                }
                if case == 1 {
                    // graded columns, down to 1e-150 (the robust norm's range)
                    for j in 0..n {
                        let g = 10f64.powf(-150.0 * j as f64 / n.max(2) as f64);
                        for i in 0..m {
                            a[(i, j)] *= g;
                        }
                    }
                }
                if case == 2 && n > 2 {
                    // a repeated column and a zero column (an identity reflector)
                    for i in 0..m {
                        a[(i, 1)] = a[(i, 0)];
                        a[(i, n - 1)] = c64::new(0.0, 0.0);
                    }
                }
                let mut ours = a.clone();
                let mut theirs = a.clone();
                let (mut hb, mut hf) = (Mat::<c64>::zeros(bs, n), Mat::<c64>::zeros(bs, n));
                let (mut r, mut q) = (Mat::<c64>::zeros(n, n), Mat::<c64>::zeros(m, n));
                let mut buf = scratch(m, n, bs);
                householder_qr(
                    ours.as_mut(),
                    hb.as_mut(),
                    r.as_mut(),
                    MemStack::new(&mut buf),
                );
                thin_q(
                    ours.as_ref(),
                    hb.as_ref(),
                    q.as_mut(),
                    MemStack::new(&mut buf),
                );
                let scale = a.norm_l2();
                let qr = &q * &r;
                let e = (&qr - &a).norm_l2();
                assert!(
                    e <= 1e-13 * scale,
                    "Q R = A ({m}x{n}, case {case}): {e:e} vs {scale:e}"
                );
                let qq = q.adjoint() * &q;
                let eye = Mat::<c64>::identity(n, n);
                assert!(
                    (&qq - &eye).norm_l2() < 1e-13,
                    "Q orthonormal ({m}x{n}, case {case})"
                );
                if case != 2 {
                    // faer's own QR reveals the rank (a staircase form): compared where full
                    qr_factor::qr_in_place(
                        theirs.as_mut(),
                        hf.as_mut(),
                        Par::Seq,
                        MemStack::new(&mut buf),
                        Default::default(),
                    );
                    // the same reflectors and R (the factor T too: same format)
                    let d_a = (&ours - &theirs).norm_l2() / theirs.norm_l2();
                    // (an empty tail, the last column of a square matrix, is τ = ∞ in both)
                    let fin = |z: c64| z.re.is_finite() && z.im.is_finite();
                    let (mut dh, mut nh) = (0.0f64, 0.0f64);
                    // each block's T is upper triangular: what lies below its
                    // diagonal is scratch, which faer's recursion fills with
                    // sub-block factors depending on its blocking thresholds
                    for jj in 0..n {
                        for ii in 0..=(jj % bs) {
                            let (x, y) = (hb[(ii, jj)], hf[(ii, jj)]);
                            assert_eq!(fin(x), fin(y), "the same identity reflectors");
                            if fin(x) {
                                dh += (x - y).norm_sqr();
                                nh += y.norm_sqr();
                            }
                        }
                    }
                    let d_h = (dh / nh).sqrt();
                    assert!(
                        d_a < 1e-12 && d_h < 1e-12,
                        "{m}x{n} case {case}: {d_a:e} {d_h:e}"
                    );
                }
            }
        }
    }
}
