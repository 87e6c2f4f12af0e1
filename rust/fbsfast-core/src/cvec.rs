//! Complex vector kernels of the sweeps over a factorisation: the LU probe
//! solves of the condition estimate (Hager–Higham), the Householder
//! reflections, and the small LU and its solve ([`crate::small_lu`]).
//!
//! `t −= a·z`, `t ← t·z` and `Σ conj(aᵢ)·bᵢ` on interleaved `(re, im)` data,
//! each in a portable form and an AVX2 + FMA form. The portable form leaves
//! the compiler to vectorise the complex product, which it does by splitting
//! and re-interleaving the parts (three shuffles per two values); the AVX2
//! form keeps them interleaved: one in-lane swap and two FMAs per two
//! values. A caller compiled for a level ([`level`]) passes it as a const
//! parameter to the `_for` forms, which call the kernel directly so that it
//! inlines into the caller's loop. Also here: `1/z` and `a/b` without the
//! under- or overflow of `|z|²`.

use faer::c64;

/// The portable kernels (any processor).
pub(crate) const PORTABLE: u8 = 0;
/// The AVX2 + FMA kernels (256-bit, two complex values per register).
pub(crate) const AVX2: u8 = 1;

/// The widest kernel level the processor runs (detected once, then cached
/// by the standard library).
///
/// There is no AVX-512 level: on the project's Xeon a 512-bit FMA issues at
/// the rate of a 256-bit one, yet AVX-512 forms of these kernels (four values
/// per register, masked tails) were slower on the short sweeps of small
/// matrices (measured 2026-12-15: LU 35 against 29 µs at m = 60, the
/// six-column solve 38 against 13 µs, a probe solve 2.5 against 2.0 µs).
#[inline]
pub(crate) fn level() -> u8 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        return AVX2;
    }
    PORTABLE
}

/// [`axpy_neg`], or its AVX2 form in a caller compiled for that
/// level (`L`): a direct call, so that the kernel inlines into the caller's
/// loop (through a function pointer each short sweep paid a call).
#[inline(always)]
pub(crate) fn axpy_neg_for<const L: u8>(t: &mut [c64], a: &[c64], z: c64) {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: a level above PORTABLE is passed only by functions
        // compiled with its features and called after `level()` found them.
        if L == AVX2 {
            return unsafe { axpy_neg_avx2(t, a, z) };
        }
    }
    axpy_neg(t, a, z)
}

/// [`dot_conj`], or its AVX2 form (see [`axpy_neg_for`]).
#[inline(always)]
pub(crate) fn dot_conj_for<const L: u8>(a: &[c64], b: &[c64]) -> c64 {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: as in `axpy_neg_for`.
        if L == AVX2 {
            return unsafe { dot_conj_avx2(a, b) };
        }
    }
    dot_conj(a, b)
}

/// `|z|` without `hypot`'s cost (ten times slower), falling back to it
/// only where `re² + im²` over- or underflows.
#[inline(always)]
pub fn modulus(z: c64) -> f64 {
    let s = z.re * z.re + z.im * z.im;
    if s.is_normal() {
        s.sqrt()
    } else {
        z.norm()
    }
}

/// `1 / z` without the under- or overflow of `|z|²` (`num_complex`'s
/// division squares the parts: a `z` near `1e-300` would give `∞`, one
/// near `1e160` would give 0).
#[inline(always)]
pub(crate) fn recip(z: c64) -> c64 {
    let s = z.re.abs().max(z.im.abs());
    let w = c64::new(z.re / s, z.im / s);
    w.conj() / (w.norm_sqr() * s)
}

/// `a / b` without the under- or overflow of `|b|²` (see [`recip`]): both
/// scaled by `max(|re b|, |im b|)` first.
#[inline(always)]
pub(crate) fn div(a: c64, b: c64) -> c64 {
    let s = b.re.abs().max(b.im.abs());
    let (a, w) = (c64::new(a.re / s, a.im / s), c64::new(b.re / s, b.im / s));
    a * w.conj() / w.norm_sqr()
}

/// `t ← t · z`, or its AVX2 form in a caller compiled for that level (see
/// [`axpy_neg_for`]).
#[inline(always)]
pub(crate) fn scale_for<const L: u8>(t: &mut [c64], z: c64) {
    #[cfg(target_arch = "x86_64")]
    if L == AVX2 {
        // SAFETY: as in `axpy_neg_for`.
        return unsafe { scale_avx2(t, z) };
    }
    for ti in t.iter_mut() {
        *ti *= z;
    }
}

/// `t −= a · z`, in real arithmetic on the interleaved parts so that it
/// vectorises.
#[inline(always)]
pub(crate) fn axpy_neg(t: &mut [c64], a: &[c64], z: c64) {
    for (ti, ai) in t.iter_mut().zip(a) {
        ti.re -= ai.re * z.re - ai.im * z.im;
        ti.im -= ai.re * z.im + ai.im * z.re;
    }
}

/// `Σ conj(a_i) b_i` with four partial sums (a sequential float sum does
/// not vectorise).
#[inline(always)]
pub(crate) fn dot_conj(a: &[c64], b: &[c64]) -> c64 {
    let (mut re, mut im) = ([0.0f64; 4], [0.0f64; 4]);
    let (ac, bc) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for k in 0..4 {
            re[k] += x[k].re * y[k].re + x[k].im * y[k].im;
            im[k] += x[k].re * y[k].im - x[k].im * y[k].re;
        }
    }
    let mut out = c64::new(re.iter().sum(), im.iter().sum());
    for (x, y) in ar.iter().zip(br) {
        out += x.conj() * y;
    }
    out
}

/// [`axpy_neg`] with AVX2 + FMA, two FMAs per two values on the
/// interleaved parts: `t − a·re(z)`, then `+ swap(a)·(im z, −im z)`.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn axpy_neg_avx2(t: &mut [c64], a: &[c64], z: c64) {
    use std::arch::x86_64::*;
    let n = t.len().min(a.len());
    // lanes (re, im): re −= a.re·zr − a.im·zi, im −= a.im·zr + a.re·zi
    let zr = _mm256_set1_pd(z.re);
    let zi = _mm256_set_pd(-z.im, z.im, -z.im, z.im);
    let (tp, ap) = (t.as_mut_ptr() as *mut f64, a.as_ptr() as *const f64);
    let mut i = 0;
    while i + 4 <= n {
        // SAFETY: values i..i+4 < n of both slices: doubles 2i..2i+8.
        unsafe {
            let (a0, a1) = (
                _mm256_loadu_pd(ap.add(2 * i)),
                _mm256_loadu_pd(ap.add(2 * i + 4)),
            );
            let t0 = _mm256_fnmadd_pd(a0, zr, _mm256_loadu_pd(tp.add(2 * i)));
            let t1 = _mm256_fnmadd_pd(a1, zr, _mm256_loadu_pd(tp.add(2 * i + 4)));
            let t0 = _mm256_fmadd_pd(_mm256_permute_pd::<0b0101>(a0), zi, t0);
            let t1 = _mm256_fmadd_pd(_mm256_permute_pd::<0b0101>(a1), zi, t1);
            _mm256_storeu_pd(tp.add(2 * i), t0);
            _mm256_storeu_pd(tp.add(2 * i + 4), t1);
        }
        i += 4;
    }
    if i + 2 <= n {
        // SAFETY: values i, i+1 < n.
        unsafe {
            let a0 = _mm256_loadu_pd(ap.add(2 * i));
            let t0 = _mm256_fnmadd_pd(a0, zr, _mm256_loadu_pd(tp.add(2 * i)));
            let t0 = _mm256_fmadd_pd(_mm256_permute_pd::<0b0101>(a0), zi, t0);
            _mm256_storeu_pd(tp.add(2 * i), t0);
        }
        i += 2;
    }
    if i < n {
        t[i] -= a[i] * z;
    }
}

/// `t ← t · z` with AVX2 + FMA: `t·re(z) ∓ swap(t)·im(z)`, one multiply and
/// one FMA per two values.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn scale_avx2(t: &mut [c64], z: c64) {
    use std::arch::x86_64::*;
    let n = t.len();
    let zr = _mm256_set1_pd(z.re);
    // lanes (re, im): re = t.re·zr − t.im·zi, im = t.im·zr + t.re·zi
    let zi = _mm256_set_pd(z.im, -z.im, z.im, -z.im);
    let tp = t.as_mut_ptr() as *mut f64;
    let mut i = 0;
    while i + 2 <= n {
        // SAFETY: values i, i+1 < n.
        unsafe {
            let v = _mm256_loadu_pd(tp.add(2 * i));
            let u = _mm256_mul_pd(v, zr);
            _mm256_storeu_pd(
                tp.add(2 * i),
                _mm256_fmadd_pd(_mm256_permute_pd::<0b0101>(v), zi, u),
            );
        }
        i += 2;
    }
    if i < n {
        t[i] *= z;
    }
}

/// [`dot_conj`] with AVX2 + FMA: the sums of `a·b` and `a·swap(b)` per
/// lane, combined at the end (`re = Σ a.re b.re + a.im b.im`,
/// `im = Σ a.re b.im − a.im b.re`).
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn dot_conj_avx2(a: &[c64], b: &[c64]) -> c64 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len());
    let (ap, bp) = (a.as_ptr() as *const f64, b.as_ptr() as *const f64);
    let z = _mm256_setzero_pd();
    // two accumulator pairs: the FMA latency, not its throughput, bounds one
    let (mut s0, mut s1, mut w0, mut w1) = (z, z, z, z);
    let mut i = 0;
    while i + 4 <= n {
        // SAFETY: values i..i+4 < n of both slices.
        unsafe {
            let (a0, a1) = (
                _mm256_loadu_pd(ap.add(2 * i)),
                _mm256_loadu_pd(ap.add(2 * i + 4)),
            );
            let (b0, b1) = (
                _mm256_loadu_pd(bp.add(2 * i)),
                _mm256_loadu_pd(bp.add(2 * i + 4)),
            );
            s0 = _mm256_fmadd_pd(a0, b0, s0);
            s1 = _mm256_fmadd_pd(a1, b1, s1);
            w0 = _mm256_fmadd_pd(a0, _mm256_permute_pd::<0b0101>(b0), w0);
            w1 = _mm256_fmadd_pd(a1, _mm256_permute_pd::<0b0101>(b1), w1);
        }
        i += 4;
    }
    let (mut s, mut w) = ([0.0f64; 4], [0.0f64; 4]);
    // SAFETY: s and w hold four doubles each.
    unsafe {
        _mm256_storeu_pd(s.as_mut_ptr(), _mm256_add_pd(s0, s1));
        _mm256_storeu_pd(w.as_mut_ptr(), _mm256_add_pd(w0, w1));
    }
    // s: [re·re, im·im] per value; w: [a.re·b.im, a.im·b.re] per value
    let mut out = c64::new(s.iter().sum(), (w[0] - w[1]) + (w[2] - w[3]));
    for k in i..n {
        out += a[k].conj() * b[k];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::tests::random_stack;

    /// `recip` and `div` hold where `|z|²` under- or overflows.
    #[test]
    fn division_survives_extreme_magnitudes() {
        for scale in [1e-300, 1e-160, 1.0, 1e160, 1e300] {
            let b = c64::new(0.6, -0.8) * scale;
            let r = recip(b);
            assert!(
                (r * b - c64::new(1.0, 0.0)).norm() < 1e-15,
                "recip at {scale}"
            );
            let a = c64::new(-1.5, 2.0) * scale;
            assert!((div(a, b) - c64::new(-1.5, 2.0) / c64::new(0.6, -0.8)).norm() < 1e-14);
        }
    }

    /// The AVX2 forms equal the portable ones for every length up to 19
    /// (the vector loops' tails included).
    #[test]
    fn the_avx2_kernels_equal_the_portable_ones() {
        #[cfg(target_arch = "x86_64")]
        if level() == AVX2 {
            let (a, b) = (random_stack([1, 1, 19], 1), random_stack([1, 1, 19], 2));
            let z = c64::new(0.7, -1.3);
            for n in 0..=19 {
                let (mut t1, mut t2) = (b[..n].to_vec(), b[..n].to_vec());
                axpy_neg(&mut t1, &a[..n], z);
                // SAFETY: the features are present.
                unsafe { axpy_neg_avx2(&mut t2, &a[..n], z) };
                for (u, v) in t1.iter().zip(&t2) {
                    assert!((u - v).norm() < 1e-14, "axpy n = {n}");
                }
                let (mut s1, mut s2) = (b[..n].to_vec(), b[..n].to_vec());
                scale_for::<PORTABLE>(&mut s1, z);
                // SAFETY: the features are present.
                unsafe { scale_avx2(&mut s2, z) };
                for (u, v) in s1.iter().zip(&s2) {
                    assert!((u - v).norm() < 1e-14, "scale n = {n}");
                }
                let want: c64 = a[..n].iter().zip(&b[..n]).map(|(x, y)| x.conj() * y).sum();
                let d1 = dot_conj(&a[..n], &b[..n]);
                // SAFETY: the features are present.
                let d2 = unsafe { dot_conj_avx2(&a[..n], &b[..n]) };
                assert!(
                    (d1 - want).norm() < 1e-13 && (d2 - want).norm() < 1e-13,
                    "dot n = {n}"
                );
            }
        }
    }
}
