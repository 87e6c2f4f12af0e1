//! Complex vector kernels of the one-vector sweeps: the LU probe solves of
//! the condition estimate (Hager–Higham) and the Householder reflections.
//!
//! `t −= a·z` and `Σ conj(aᵢ)·bᵢ` on interleaved `(re, im)` data, each in a
//! portable form and an AVX2 + FMA form. The portable form leaves the
//! compiler to vectorise the complex product, which it does by splitting and
//! re-interleaving the parts (three shuffles per two values); the AVX2 form
//! keeps them interleaved: one in-lane swap and one `fmaddsub` per two
//! values. The callers compiled with AVX2 + FMA (after run-time detection)
//! call the `_avx2` forms.

use faer::c64;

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

/// [`axpy_neg`] with AVX2 + FMA: `a·z = a·re(z) ∓ swap(a)·im(z)` by one
/// `fmaddsub` on the interleaved parts.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn axpy_neg_avx2(t: &mut [c64], a: &[c64], z: c64) {
    use std::arch::x86_64::*;
    let n = t.len().min(a.len());
    let (zr, zi) = (_mm256_set1_pd(z.re), _mm256_set1_pd(z.im));
    let (tp, ap) = (t.as_mut_ptr() as *mut f64, a.as_ptr() as *const f64);
    let mut i = 0;
    while i + 2 <= n {
        // SAFETY: values i, i+1 < n of both slices: doubles 2i..2i+4.
        unsafe {
            let av = _mm256_loadu_pd(ap.add(2 * i));
            // [a.im·zi, a.re·zi] per value; even lanes a.re·zr − a.im·zi,
            // odd lanes a.im·zr + a.re·zi: the product a·z
            let p = _mm256_mul_pd(_mm256_permute_pd::<0b0101>(av), zi);
            let prod = _mm256_fmaddsub_pd(av, zr, p);
            let tv = _mm256_loadu_pd(tp.add(2 * i));
            _mm256_storeu_pd(tp.add(2 * i), _mm256_sub_pd(tv, prod));
        }
        i += 2;
    }
    if i < n {
        t[i] -= a[i] * z;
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

    /// The AVX2 forms equal the portable ones for every length up to 11
    /// (the vector loops' tails included).
    #[test]
    fn the_avx2_kernels_equal_the_portable_ones() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            let (a, b) = (random_stack([1, 1, 11], 1), random_stack([1, 1, 11], 2));
            let z = c64::new(0.7, -1.3);
            for n in 0..=11 {
                let (mut t1, mut t2) = (b[..n].to_vec(), b[..n].to_vec());
                axpy_neg(&mut t1, &a[..n], z);
                // SAFETY: the features are present.
                unsafe { axpy_neg_avx2(&mut t2, &a[..n], z) };
                for (u, v) in t1.iter().zip(&t2) {
                    assert!((u - v).norm() < 1e-14, "axpy n = {n}");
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
