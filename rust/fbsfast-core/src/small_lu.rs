//! Partial-pivoting LU of a small square complex matrix and its solve with a
//! few right-hand sides: `P C = L U` in LAPACK's packed form (`zgetrf`,
//! `zgetrs`), the format faer's LU writes, so that every other use of the
//! factors (the probe solves of the condition estimate, `x Cc⁻¹`, the
//! inverse) reads them unchanged.
//!
//! At the interface sizes of a coupling (tens of DoFs, a few input columns)
//! faer's LU and its triangular solve, set up for large matrices, spend much
//! of their time in blocking. Here:
//! - the LU's base case is the unblocked right-looking panel: per pivot, the
//!   interchange, the column scaled, and one sweep of `t −= l·z` that updates
//!   four later columns per pass of `l` (in L1 at these sizes); above
//!   32 × 32 values the columns are split in two recursively, the right half
//!   updated by faer's triangular solve and GEMM. Against faer's LU
//!   (measured 2026-12-15, the `crossover_timing` probe): 1.5× at m = 24,
//!   1.37× at 32–48, 1.2× at 64–96, 1.14× at 120, 1.08× at 160;
//! - the solve keeps the right-hand sides as rows (`q` values side by side),
//!   the pivot row and its swapped parts in registers while it updates the
//!   others: six columns in 1.8 / 6.0 / 20.5 µs at m = 30 / 60 / 120 (faer's
//!   3.4 / 7.6 / 21).
//!
//! Both run on the complex sweeps of `cvec` (AVX2 + FMA where the processor
//! has them).

use crate::cvec;
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_unit_lower_triangular_in_place;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, MatMut, MatRef, Par};

/// The largest `m` that [`crate::factor::Factorizer`] factors here (larger
/// interfaces go to faer's LU; at m = 160 this one is still 1.08× faster,
/// above it is not measured).
pub const MAX_DIM: usize = 160;

/// The most right-hand sides [`crate::factor::Factorizer`] solves here
/// (more go to faer's blocked triangular solve).
pub const MAX_RHS: usize = 8;

/// `|re| + |im|`, LAPACK's pivot measure (`dcabs1`).
#[inline(always)]
fn abs1(z: c64) -> f64 {
    z.re.abs() + z.im.abs()
}

/// Factor the square `a` (unit row stride) in place as `P a = L U`: `L`
/// unit lower below the diagonal, `U` on and above it; `perm[i]` is the row
/// of the original `a` now at row `i`, `perm_inv` its inverse. A zero pivot
/// is left in place (the factorisation goes on, as `zgetf2` does); the
/// caller reads the pivots.
///
/// Up to `PANEL_VALUES` (32 × 32) values the whole matrix is one unblocked panel;
/// above, the columns are split in two recursively (Toledo's recursive LU,
/// as faer's and LAPACK's `zgetrf2`): the left half factored, the right
/// half updated by a triangular solve and one GEMM (faer's), then factored.
pub fn lu_in_place(mut a: MatMut<'_, c64>, perm: &mut [usize], perm_inv: &mut [usize]) {
    let n = a.nrows();
    assert!(a.ncols() == n && perm.len() == n && perm_inv.len() == n);
    assert!(n <= 1 || a.row_stride() == 1, "columns must be contiguous");
    // the row interchanges of each step (LAPACK's ipiv), then the permutation
    let ipiv = perm_inv;
    recursive_lu(a.rb_mut(), ipiv);
    for (i, p) in perm.iter_mut().enumerate() {
        *p = i;
    }
    for (k, &p) in ipiv.iter().enumerate() {
        perm.swap(k, p);
    }
    for (i, &p) in perm.iter().enumerate() {
        ipiv[p] = i;
    }
}

/// The most values (rows × columns) of a panel factored unblocked: a
/// panel that stays in L1 (48 kB) while its columns are swept once per
/// pivot.
const PANEL_VALUES: usize = 32 * 32;

/// `P a = L U` of the `r × c` panel `a` (`r ≥ c`) in place; `ipiv[k]`: the
/// row (of this panel) swapped with row `k` at step `k`.
fn recursive_lu(a: MatMut<'_, c64>, ipiv: &mut [usize]) {
    let (r, c) = (a.nrows(), a.ncols());
    if r * c <= PANEL_VALUES || c <= 2 {
        #[cfg(target_arch = "x86_64")]
        if cvec::level() == cvec::AVX2 {
            // SAFETY: the features were detected at run time.
            return unsafe { panel_avx2(a, ipiv) };
        }
        return panel_generic::<{ cvec::PORTABLE }>(a, ipiv);
    }
    let c1 = c / 2;
    let (mut left, mut right) = a.split_at_col_mut(c1);
    recursive_lu(left.rb_mut(), &mut ipiv[..c1]);
    swap_rows(right.rb_mut(), &ipiv[..c1]);
    {
        let (l11, l21) = left.rb().split_at_row(c1);
        let (mut a12, a22) = right.rb_mut().split_at_row_mut(c1);
        solve_unit_lower_triangular_in_place(l11, a12.rb_mut(), Par::Seq);
        matmul(
            a22,
            Accum::Add,
            l21,
            a12.rb(),
            c64::new(-1.0, 0.0),
            Par::Seq,
        );
    }
    let (_, a22) = right.split_at_row_mut(c1);
    recursive_lu(a22, &mut ipiv[c1..]);
    let (_, l21) = left.split_at_row_mut(c1);
    swap_rows(l21, &ipiv[c1..]);
    for p in &mut ipiv[c1..] {
        *p += c1;
    }
}

/// Apply the interchanges `k ↔ ipiv[k]` in order to the rows of `a`.
fn swap_rows(mut a: MatMut<'_, c64>, ipiv: &[usize]) {
    for (k, &p) in ipiv.iter().enumerate() {
        if p != k {
            for j in 0..a.ncols() {
                let t = a[(k, j)];
                a[(k, j)] = a[(p, j)];
                a[(p, j)] = t;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn panel_avx2(a: MatMut<'_, c64>, ipiv: &mut [usize]) {
    panel_generic::<{ cvec::AVX2 }>(a, ipiv)
}

/// The unblocked LU of an `r × c` panel (`r ≥ c`, unit row stride): per
/// pivot, the interchange within the panel, the column below it scaled,
/// and `t −= l·z` over each later column. `L`: the kernel level the caller
/// is compiled for ([`cvec::level`]).
#[inline(always)]
fn panel_generic<const L: u8>(a: MatMut<'_, c64>, ipiv: &mut [usize]) {
    let (r, c) = (a.nrows(), a.ncols());
    assert!(r >= c && ipiv.len() == c);
    assert!(r <= 1 || a.row_stride() == 1, "columns must be contiguous");
    let cs = a.col_stride();
    let base = a.as_ptr_mut();
    // SAFETY (every `col`): column j < c of an r-row matrix with unit row
    // stride is r contiguous values at base + j·cs; two columns borrowed at
    // once are always distinct.
    let col = |j: usize| unsafe { std::slice::from_raw_parts_mut(base.offset(j as isize * cs), r) };
    for k in 0..c {
        let p = {
            let ck = col(k);
            let mut p = k;
            let mut best = abs1(ck[k]);
            for (i, &z) in ck.iter().enumerate().skip(k + 1) {
                let v = abs1(z);
                if v > best {
                    best = v;
                    p = i;
                }
            }
            p
        };
        ipiv[k] = p;
        if p != k {
            for j in 0..c {
                col(j).swap(k, p);
            }
        }
        let ck = col(k);
        let piv = ck[k];
        if piv == c64::new(0.0, 0.0) {
            continue;
        }
        let below = &mut ck[k + 1..];
        if piv.re.abs().max(piv.im.abs()) >= 4.0 / f64::MAX {
            cvec::scale_for::<L>(below, cvec::recip(piv));
        } else {
            // 1/piv would overflow
            for z in below.iter_mut() {
                *z = cvec::div(*z, piv);
            }
        }
        let l = below.as_ptr();
        let len = r - k - 1;
        // four (then two, one) later columns per sweep of l
        let at = |j: usize| col(j)[k + 1..].as_mut_ptr();
        let z = |j: usize| col(j)[k];
        let mut j = k + 1;
        // SAFETY (the sweeps): columns j.. > k of the panel, `len` values
        // below row k each, distinct from l (column k) and from each other.
        while j + 4 <= c {
            let cols = [at(j), at(j + 1), at(j + 2), at(j + 3)];
            unsafe { sweep::<L, 4>(cols, l, [z(j), z(j + 1), z(j + 2), z(j + 3)], len) };
            j += 4;
        }
        if j + 2 <= c {
            unsafe { sweep::<L, 2>([at(j), at(j + 1)], l, [z(j), z(j + 1)], len) };
            j += 2;
        }
        if j < c {
            unsafe { sweep::<L, 1>([at(j)], l, [z(j)], len) };
        }
    }
}

/// `t_j −= a·z_j` for the `N` columns `t_j` (each `len` values) in one
/// sweep of `a`: each value of `a` loaded once for all of them.
///
/// # Safety
/// `a` and every `t_j` hold `len` values; no `t_j` overlaps `a` or another.
#[inline(always)]
unsafe fn sweep<const L: u8, const N: usize>(
    t: [*mut c64; N],
    a: *const c64,
    z: [c64; N],
    len: usize,
) {
    #[cfg(target_arch = "x86_64")]
    if L == cvec::AVX2 {
        // SAFETY: L == AVX2 only in callers compiled for AVX2 + FMA; the
        // slices as the caller promises.
        return unsafe { sweep_avx2::<N>(t, a, z, len) };
    }
    for j in 0..N {
        // SAFETY: as the caller promises.
        let (tj, aj) = unsafe {
            (
                std::slice::from_raw_parts_mut(t[j], len),
                std::slice::from_raw_parts(a, len),
            )
        };
        cvec::axpy_neg_for::<{ cvec::PORTABLE }>(tj, aj, z[j]);
    }
}

/// [`sweep`] with AVX2 + FMA (the two-FMA form of
/// [`cvec::axpy_neg_avx2`], the swapped `a` shared by every column).
///
/// # Safety
/// As [`sweep`]; the CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn sweep_avx2<const N: usize>(t: [*mut c64; N], a: *const c64, z: [c64; N], len: usize) {
    use std::arch::x86_64::*;
    let zr = z.map(|z| _mm256_set1_pd(z.re));
    let zi = z.map(|z| _mm256_set_pd(-z.im, z.im, -z.im, z.im));
    let tp = t.map(|t| t as *mut f64);
    let ap = a as *const f64;
    let mut i = 0;
    // SAFETY (both blocks): values i (and i + 1) < len of every slice.
    while i + 2 <= len {
        unsafe {
            let av = _mm256_loadu_pd(ap.add(2 * i));
            let sw = _mm256_permute_pd::<0b0101>(av);
            for j in 0..N {
                let p = tp[j].add(2 * i);
                let u = _mm256_fnmadd_pd(av, zr[j], _mm256_loadu_pd(p));
                _mm256_storeu_pd(p, _mm256_fmadd_pd(sw, zi[j], u));
            }
        }
        i += 2;
    }
    if i < len {
        unsafe {
            for j in 0..N {
                *t[j].add(i) -= *a.add(i) * z[j];
            }
        }
    }
}

/// `w ← C⁻¹ y` from the packed factors `lu` of `P C = L U` (`lu` with unit
/// row stride, `y` and `w` `m × q` of any strides); `rows`: scratch of at
/// least `m·q` values (`q` rounded up to even), which holds the right-hand
/// sides as rows.
pub fn solve(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    y: MatRef<'_, c64>,
    w: MatMut<'_, c64>,
    rows: &mut [c64],
) {
    #[cfg(target_arch = "x86_64")]
    if cvec::level() == cvec::AVX2 {
        // SAFETY: the features were detected at run time.
        return unsafe { solve_avx2(lu, perm, y, w, rows) };
    }
    solve_generic::<{ cvec::PORTABLE }>(lu, perm, y, w, rows)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn solve_avx2(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    y: MatRef<'_, c64>,
    w: MatMut<'_, c64>,
    rows: &mut [c64],
) {
    solve_generic::<{ cvec::AVX2 }>(lu, perm, y, w, rows)
}

/// `L`: the kernel level the caller is compiled for ([`cvec::level`]).
#[inline(always)]
fn solve_generic<const L: u8>(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    y: MatRef<'_, c64>,
    mut w: MatMut<'_, c64>,
    rows: &mut [c64],
) {
    let (n, q) = (lu.nrows(), y.ncols());
    assert!(y.nrows() == n && w.nrows() == n && w.ncols() == q && rows.len() >= n * q);
    assert!(n <= 1 || lu.row_stride() == 1, "columns must be contiguous");
    if q == 0 {
        return;
    }
    // rows of an even width in registers: the padding stays zero
    let by_registers = L == cvec::AVX2 && q <= MAX_REGISTER_RHS;
    let qp = if by_registers {
        q.next_multiple_of(2)
    } else {
        q
    };
    assert!(
        rows.len() >= n * qp,
        "rows: scratch of n × q (q rounded up to even)"
    );
    let x = &mut rows[..n * qp];
    for i in 0..n {
        for j in 0..q {
            x[i * qp + j] = y[(perm[i], j)];
        }
        x[i * qp + q..(i + 1) * qp].fill(c64::new(0.0, 0.0));
    }
    #[cfg(target_arch = "x86_64")]
    if by_registers {
        // SAFETY: L == AVX2 only in callers compiled for AVX2 + FMA; x holds
        // n rows of qp values.
        unsafe {
            match qp / 2 {
                1 => solve_rows_avx2::<1>(lu, x),
                2 => solve_rows_avx2::<2>(lu, x),
                3 => solve_rows_avx2::<3>(lu, x),
                _ => solve_rows_avx2::<4>(lu, x),
            }
        }
    } else {
        solve_rows(lu, x, q);
    }
    #[cfg(not(target_arch = "x86_64"))]
    solve_rows(lu, x, q);
    for i in 0..n {
        for j in 0..q {
            w[(i, j)] = x[i * qp + j];
        }
    }
}

/// The most right-hand sides [`solve`] holds in registers (four AVX2
/// registers of two values, and their swapped parts).
const MAX_REGISTER_RHS: usize = 8;

/// `x ← U⁻¹ L⁻¹ x` for `x` `n` rows of `q` values (the right-hand sides as
/// rows), portable: row `k`, final, updates the rows below (`L`), then,
/// divided by `u_kk`, the rows above (`U`).
fn solve_rows(lu: MatRef<'_, c64>, x: &mut [c64], q: usize) {
    let n = lu.nrows();
    let col = |j: usize| -> &[c64] {
        // SAFETY: column j of the n × n factors, unit row stride.
        unsafe { std::slice::from_raw_parts(lu.ptr_at(0, j), n) }
    };
    for k in 0..n {
        let (done, rest) = x.split_at_mut((k + 1) * q);
        let xk = &done[k * q..];
        for (i, &l) in col(k).iter().enumerate().skip(k + 1) {
            let r = (i - k - 1) * q;
            cvec::axpy_neg_for::<{ cvec::PORTABLE }>(&mut rest[r..r + q], xk, l);
        }
    }
    for k in (0..n).rev() {
        let c = col(k);
        let (above, from_k) = x.split_at_mut(k * q);
        let xk = &mut from_k[..q];
        let r = cvec::recip(c[k]);
        for z in xk.iter_mut() {
            *z *= r;
        }
        for (i, &u) in c[..k].iter().enumerate() {
            cvec::axpy_neg_for::<{ cvec::PORTABLE }>(&mut above[i * q..(i + 1) * q], xk, u);
        }
    }
}

/// [`solve_rows`] with AVX2 + FMA for rows of `2C` values: row `k` and its
/// swapped parts stay in `2C` registers while it updates every other row
/// (two FMAs per two values, the [`cvec::axpy_neg_avx2`] form); up to six
/// values a row, rows `k` and `k + 1` together (the rows they update are
/// loaded and stored once for both).
///
/// # Safety
/// The CPU must have AVX2 and FMA; `x` holds `n` rows of `2C` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn solve_rows_avx2<const C: usize>(lu: MatRef<'_, c64>, x: &mut [c64]) {
    use std::arch::x86_64::*;
    let n = lu.nrows();
    let w = 2 * C;
    assert!(x.len() >= n * w);
    let xp = x.as_mut_ptr() as *mut f64;
    let alt = _mm256_set_pd(-1.0, 1.0, -1.0, 1.0);
    // SAFETY (every block): rows i, k < n of x (n·2C values) and entries
    // of the n × n factors (unit row stride).
    let update = |k: usize, rows: std::ops::Range<usize>| unsafe {
        let col = lu.ptr_at(0, k) as *const f64;
        let mut a = [_mm256_setzero_pd(); C];
        let mut sw = [_mm256_setzero_pd(); C];
        for c in 0..C {
            a[c] = _mm256_loadu_pd(xp.add(2 * (k * w + 2 * c)));
            sw[c] = _mm256_permute_pd::<0b0101>(a[c]);
        }
        for i in rows {
            let lr = _mm256_broadcast_sd(&*col.add(2 * i));
            let li = _mm256_mul_pd(_mm256_broadcast_sd(&*col.add(2 * i + 1)), alt);
            for c in 0..C {
                let p = xp.add(2 * (i * w + 2 * c));
                let t = _mm256_fnmadd_pd(a[c], lr, _mm256_loadu_pd(p));
                _mm256_storeu_pd(p, _mm256_fmadd_pd(sw[c], li, t));
            }
        }
    };
    // row k final: divided by u_kk
    let scale = |x: &mut [c64], k: usize| {
        let r = cvec::recip(lu[(k, k)]);
        for z in &mut x[k * w..(k + 1) * w] {
            *z *= r;
        }
    };
    if C <= 3 {
        // two pivot rows per sweep: half the loads and stores of the rows
        // updated, four FMAs per register between a load and a store (1.2×
        // on the Zen 3 VM at m = 60 and 120, six columns; four registers of
        // rows would need 16 for the pivot rows alone)
        let update2 = |k: usize, rows: std::ops::Range<usize>| unsafe {
            let col0 = lu.ptr_at(0, k) as *const f64;
            let col1 = lu.ptr_at(0, k + 1) as *const f64;
            let mut a0 = [_mm256_setzero_pd(); C];
            let mut s0 = [_mm256_setzero_pd(); C];
            let mut a1 = [_mm256_setzero_pd(); C];
            let mut s1 = [_mm256_setzero_pd(); C];
            for c in 0..C {
                a0[c] = _mm256_loadu_pd(xp.add(2 * (k * w + 2 * c)));
                s0[c] = _mm256_permute_pd::<0b0101>(a0[c]);
                a1[c] = _mm256_loadu_pd(xp.add(2 * ((k + 1) * w + 2 * c)));
                s1[c] = _mm256_permute_pd::<0b0101>(a1[c]);
            }
            for i in rows {
                let lr0 = _mm256_broadcast_sd(&*col0.add(2 * i));
                let li0 = _mm256_mul_pd(_mm256_broadcast_sd(&*col0.add(2 * i + 1)), alt);
                let lr1 = _mm256_broadcast_sd(&*col1.add(2 * i));
                let li1 = _mm256_mul_pd(_mm256_broadcast_sd(&*col1.add(2 * i + 1)), alt);
                for c in 0..C {
                    let p = xp.add(2 * (i * w + 2 * c));
                    let t = _mm256_fnmadd_pd(a0[c], lr0, _mm256_loadu_pd(p));
                    let t = _mm256_fmadd_pd(s0[c], li0, t);
                    let t = _mm256_fnmadd_pd(a1[c], lr1, t);
                    _mm256_storeu_pd(p, _mm256_fmadd_pd(s1[c], li1, t));
                }
            }
        };
        let mut k = 0;
        while k + 1 < n {
            update(k, k + 1..k + 2);
            update2(k, k + 2..n);
            k += 2;
        }
        if k < n {
            update(k, k + 1..n);
        }
        let mut k = n;
        while k >= 2 {
            // rows k − 1 and k − 2 final, then both update the rows above
            scale(x, k - 1);
            update(k - 1, k - 2..k - 1);
            scale(x, k - 2);
            update2(k - 2, 0..k - 2);
            k -= 2;
        }
        if k == 1 {
            scale(x, 0);
        }
        return;
    }
    for k in 0..n {
        update(k, k + 1..n);
    }
    for k in (0..n).rev() {
        scale(x, k);
        update(k, 0..k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    pub(super) fn rand_mat(m: usize, n: usize, seed: u64) -> Mat<c64> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        Mat::from_fn(m, n, |_, _| c64::new(next(), next()))
    }

    fn rel(a: MatRef<'_, c64>, b: MatRef<'_, c64>) -> f64 {
        (a - b).norm_l2() / b.norm_l2()
    }

    /// The portable kernels, unblocked on the whole matrix.
    fn portable_lu(a: MatMut<'_, c64>, perm: &mut [usize], inv: &mut [usize]) {
        panel_generic::<{ cvec::PORTABLE }>(a, inv);
        for (i, p) in perm.iter_mut().enumerate() {
            *p = i;
        }
        for (k, &p) in inv.iter().enumerate() {
            perm.swap(k, p);
        }
        for (i, &p) in perm.iter().enumerate() {
            inv[p] = i;
        }
    }

    /// `P C = L U` holds, with `L` unit lower and `|l_ij| ≤ √2` (partial
    /// pivoting by `|re| + |im|`, which is within √2 of the modulus), on
    /// both code paths.
    #[test]
    fn factors_reproduce_the_matrix() {
        let sizes = [1usize, 2, 3, 7, 30, 61, 97, 130].map(|n| (n, 1.0));
        // magnitudes where |z|² under- or overflows (the pivots' reciprocals)
        let extreme = [(2usize, 1e160), (5, 1e-160), (4, 1e-300), (3, 1e300)];
        for (n, scale) in sizes.into_iter().chain(extreme) {
            let c = rand_mat(n, n, n as u64) * faer::Scale(c64::new(scale, 0.0));
            let mut factors = Vec::new();
            for avx2 in [false, true] {
                let mut lu = c.clone();
                let (mut perm, mut inv) = (vec![0; n], vec![0; n]);
                if avx2 {
                    lu_in_place(lu.as_mut(), &mut perm, &mut inv);
                } else {
                    portable_lu(lu.as_mut(), &mut perm, &mut inv);
                }
                let l = Mat::from_fn(n, n, |i, j| match i.cmp(&j) {
                    std::cmp::Ordering::Greater => lu[(i, j)],
                    std::cmp::Ordering::Equal => c64::new(1.0, 0.0),
                    _ => c64::new(0.0, 0.0),
                });
                let u = Mat::from_fn(n, n, |i, j| {
                    if i <= j {
                        lu[(i, j)]
                    } else {
                        c64::new(0.0, 0.0)
                    }
                });
                let pc = Mat::from_fn(n, n, |i, j| c[(perm[i], j)]);
                assert!(
                    rel((&l * &u).as_ref(), pc.as_ref()) < 1e-14,
                    "n = {n}, scale {scale}"
                );
                factors.push((lu.clone(), perm.clone()));
                for i in 0..n {
                    assert_eq!(inv[perm[i]], i);
                    for j in 0..i {
                        assert!(l[(i, j)].norm() <= std::f64::consts::SQRT_2 + 1e-12);
                    }
                }
            }
            // the lane grouping (and the blocking above the panel size)
            // changes rounding only: the same pivots, factors equal to 1e-12
            let ((l0, p0), (l1, p1)) = (&factors[0], &factors[1]);
            assert_eq!(p0, p1, "n = {n}: pivots");
            assert!(rel(l1.as_ref(), l0.as_ref()) < 1e-12, "n = {n}: factors");
        }
    }

    /// The solve equals faer's on the same factors (and `C w = y`), for 1 to
    /// 9 right-hand sides and a strided `y`, on both code paths.
    #[test]
    fn solve_matches_the_dense_solution() {
        // odd and even sizes: the sweeps take the pivot rows two at a time
        for n in [1usize, 2, 3, 5, 30, 31, 64] {
            let c = rand_mat(n, n, 7 + n as u64);
            let mut lu = c.clone();
            let (mut perm, mut inv) = (vec![0; n], vec![0; n]);
            lu_in_place(lu.as_mut(), &mut perm, &mut inv);
            for q in 1usize..=9 {
                // rows of a transposed matrix: a y with row stride q
                let yt = rand_mat(q, n, 3);
                let y = yt.as_ref().transpose();
                let mut rows = vec![c64::new(0.0, 0.0); n * q.next_multiple_of(2)];
                for avx2 in [false, true] {
                    let mut w = Mat::<c64>::from_fn(n, q, |_, _| c64::new(f64::NAN, 0.0));
                    if avx2 {
                        solve(lu.as_ref(), &perm, y, w.as_mut(), &mut rows);
                    } else {
                        solve_generic::<{ cvec::PORTABLE }>(
                            lu.as_ref(),
                            &perm,
                            y,
                            w.as_mut(),
                            &mut rows,
                        );
                    }
                    assert!(rel((&c * &w).as_ref(), y) < 1e-12, "n = {n}, q = {q}");
                }
            }
        }
    }
}

#[cfg(test)]
mod probe {
    use super::*;
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::lu::partial_pivoting::factor as lu_factor;
    use faer::{Mat, Par};

    /// `cargo test --release -p fbsfast-core solve_timing -- --ignored --nocapture`:
    /// the few-column solve against faer's (the factors of one LU).
    #[test]
    #[ignore]
    fn solve_timing() {
        use faer::linalg::lu::partial_pivoting::solve as lu_solve;
        use faer::perm::PermRef;
        for m in [30usize, 60, 120] {
            for q in [2usize, 6] {
                let mut lu = super::tests::rand_mat(m, m, 3);
                let (mut perm, mut inv) = (vec![0usize; m], vec![0usize; m]);
                lu_in_place(lu.as_mut(), &mut perm, &mut inv);
                let y = super::tests::rand_mat(m, q, 5);
                let mut w = Mat::<c64>::zeros(m, q);
                let mut rows = vec![c64::new(0.0, 0.0); m * 8];
                let mut buf = MemBuffer::new(lu_solve::solve_in_place_scratch::<usize, c64>(
                    m,
                    q,
                    Par::Seq,
                ));
                let n = 20_000 / m;
                let mut time = |small: bool| {
                    let t = std::time::Instant::now();
                    for _ in 0..n {
                        if small {
                            solve(lu.as_ref(), &perm, y.as_ref(), w.as_mut(), &mut rows);
                        } else {
                            w.copy_from(y.as_ref());
                            // SAFETY: perm and inv are inverse permutations of 0..m.
                            let p = unsafe { PermRef::new_unchecked(&perm, &inv, m) };
                            lu_solve::solve_in_place_with_conj(
                                lu.as_ref(),
                                lu.as_ref(),
                                p,
                                faer::Conj::No,
                                w.as_mut(),
                                Par::Seq,
                                MemStack::new(&mut buf),
                            );
                        }
                    }
                    t.elapsed().as_secs_f64() * 1e6 / n as f64
                };
                let (f1, s1, f2, s2) = (time(false), time(true), time(false), time(true));
                println!(
                    "m={m} q={q}: faer {:.2} us, small {:.2} us",
                    f1.min(f2),
                    s1.min(s2)
                );
            }
        }
    }

    /// Where this LU stops beating faer's (the choice of [`MAX_DIM`]):
    /// `cargo test --release -p fbsfast-core crossover_timing -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn crossover_timing() {
        for m in [16usize, 24, 32, 40, 48, 56, 64, 80, 96, 120, 160] {
            let lines: Vec<Mat<c64>> = (0..32).map(|k| super::tests::rand_mat(m, m, k)).collect();
            let mut lu = Mat::<c64>::zeros(m, m);
            let (mut perm, mut inv) = (vec![0usize; m], vec![0usize; m]);
            let mut buf = MemBuffer::new(lu_factor::lu_in_place_scratch::<usize, c64>(
                m,
                m,
                Par::Seq,
                Default::default(),
            ));
            let n = (4_000_000 / (m * m * m / 8 + 1)).clamp(200, 20_000);
            let mut time = |small: bool| {
                let t = std::time::Instant::now();
                for k in 0..n {
                    lu.copy_from(lines[k % 32].as_ref());
                    if small {
                        lu_in_place(lu.as_mut(), &mut perm, &mut inv);
                    } else {
                        lu_factor::lu_in_place(
                            lu.as_mut(),
                            &mut perm,
                            &mut inv,
                            Par::Seq,
                            MemStack::new(&mut buf),
                            Default::default(),
                        );
                    }
                }
                t.elapsed().as_secs_f64() * 1e6 / n as f64
            };
            let (f1, s1, f2, s2) = (time(false), time(true), time(false), time(true));
            println!(
                "m={m}: faer {:.2} us, small {:.2} us",
                f1.min(f2),
                s1.min(s2)
            );
        }
    }
}
