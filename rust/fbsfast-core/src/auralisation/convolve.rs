//! Overlap-add block convolution of many inputs through many paths (see the
//! module docs for the equations).

use crate::error::{FbsError, Result};
use crate::parallel::pool;
use faer::MatRef;
use rayon::prelude::*;
use realfft::num_complex::Complex;
use realfft::num_traits::Float;
use realfft::{ComplexToReal, FftNum, RealFftPlanner, RealToComplex};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Samples of the total summed per task (a few hundred kB of rows in cache).
const TOTAL_CHUNK: usize = 1 << 14;

/// The FFT length for filters of `filter_len` samples: of the powers of two
/// `2 L` and `4 L` (rounded up), the one with the least FFT work per output
/// sample, `N log₂N / (N − L + 1)`, the longer taken only where it saves
/// 5 %. Longer FFTs save little more and cost memory and cache: the filter
/// spectra take `8 N` bytes per path (measured on case 21, L = 8192: N =
/// 16384 1.5–2x slower, 65536 as slow or slower than 32768, 2026-12-25).
pub fn fft_len_auto(filter_len: usize) -> usize {
    let l = filter_len.max(1);
    let cost = |n: usize| (n as f64) * (n as f64).log2() / ((n - l + 1) as f64);
    let short = (2 * l).next_power_of_two().max(2);
    if cost(2 * short) < 0.95 * cost(short) {
        2 * short
    } else {
        short
    }
}

/// The precision a convolver computes and writes in: its FFTs, products,
/// overlap-add and outputs. The filter spectra are transformed in `f64` and
/// rounded once; the inputs are read as `f64` and rounded on the way in.
/// `f32` halves the output bytes and runs rustfft's AVX path on twice the
/// lanes, for a relative error of about `1e-6` of the signal's peak (the
/// FFT's `O(ε log₂N)` with `ε = 6e-8`), below any 24-bit WAV's resolution.
pub trait Real: FftNum + Float + Default {
    fn round_from(v: f64) -> Self;
}
impl Real for f64 {
    #[inline]
    fn round_from(v: f64) -> Self {
        v
    }
}
impl Real for f32 {
    #[inline]
    fn round_from(v: f64) -> Self {
        v as f32
    }
}

/// A mutable, row-strided view of `(n_rows, len)` rows of `T` with unit
/// sample stride: the outputs a call writes (rows written by different
/// tasks never overlap).
#[derive(Debug)]
pub struct Rows<T = f64> {
    ptr: *mut T,
    n_rows: usize,
    len: usize,
    stride: isize,
}

impl<T> Clone for Rows<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Rows<T> {}

// SAFETY: tasks write disjoint rows (or disjoint ranges of one row).
unsafe impl<T: Send> Send for Rows<T> {}
unsafe impl<T: Send> Sync for Rows<T> {}

impl<T> Rows<T> {
    /// A C-contiguous `(n_rows, len)` slice.
    pub fn from_slice(data: &mut [T], n_rows: usize, len: usize) -> Self {
        assert_eq!(data.len(), n_rows * len, "rows length");
        Rows {
            ptr: data.as_mut_ptr(),
            n_rows,
            len,
            stride: len as isize,
        }
    }

    /// A view from a pointer and a row stride (elements).
    ///
    /// # Safety
    /// `ptr + r·stride + j`, `r < n_rows`, `j < len`, must address distinct,
    /// initialised, aligned `T` that nothing else reads or writes while
    /// the view is used.
    pub unsafe fn from_raw_parts(ptr: *mut T, n_rows: usize, len: usize, stride: isize) -> Self {
        Rows {
            ptr,
            n_rows,
            len,
            stride,
        }
    }

    pub fn n_rows(&self) -> usize {
        self.n_rows
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Samples `a..b` of row `r`.
    ///
    /// # Safety
    /// No other live reference may overlap the same samples.
    #[allow(clippy::mut_from_ref)]
    unsafe fn span(&self, r: usize, a: usize, b: usize) -> &mut [T] {
        debug_assert!(r < self.n_rows && a <= b && b <= self.len);
        // SAFETY: in bounds by the constructor's contract; disjoint by the caller's
        unsafe {
            std::slice::from_raw_parts_mut(
                self.ptr.offset(r as isize * self.stride + a as isize),
                b - a,
            )
        }
    }
}

/// Overlap-add convolution of `n_inputs` signals through `n_paths` impulse
/// responses, path `p` from input `input_of[p]` to target `target_of[p]`;
/// the tails carried between calls make it a stream. `T` is the precision
/// of the transforms and the outputs ([`Real`]).
pub struct Convolver<T: Real = f64> {
    n: usize,
    l: usize,
    hop: usize,
    n_inputs: usize,
    n_targets: usize,
    input_of: Vec<usize>,
    target_of: Vec<usize>,
    /// `(n_paths, N/2 + 1)`: `rfft(h_p, N) / N` (the inverse FFT is unnormalised).
    spectra: Vec<Complex<T>>,
    /// The last `L − 1` samples of each path's block convolutions not yet emitted.
    tails: Vec<Vec<T>>,
    /// Samples emitted since the start (error messages count from it).
    done: usize,
    fwd: Arc<dyn RealToComplex<T>>,
    inv: Arc<dyn ComplexToReal<T>>,
}

/// Samples `t0 .. t0 + out.len()` of row `r` of `m`; the first non-finite sample's offset, if any.
#[inline]
fn read_row<T: Real>(m: MatRef<'_, f64>, r: usize, t0: usize, out: &mut [T]) -> Option<usize> {
    if m.col_stride() == 1 {
        // SAFETY: in bounds (checked by the caller), unit stride along the row.
        let src = unsafe {
            std::slice::from_raw_parts(
                m.as_ptr().offset(r as isize * m.row_stride() + t0 as isize),
                out.len(),
            )
        };
        out.iter_mut()
            .zip(src)
            .for_each(|(o, &v)| *o = T::round_from(v));
    } else {
        for (j, o) in out.iter_mut().enumerate() {
            *o = T::round_from(m[(r, t0 + j)]);
        }
    }
    if out.iter().all(|v| v.is_finite()) {
        None
    } else {
        out.iter().position(|v| !v.is_finite())
    }
}

impl<T: Real> Convolver<T> {
    /// A convolver of the impulse responses `filters` `(n_paths, L)`; the FFT
    /// length `fft_len` (None: [`fft_len_auto`]) must be at least `L`.
    pub fn new(
        filters: MatRef<'_, f64>,
        target_of: &[usize],
        input_of: &[usize],
        n_targets: usize,
        n_inputs: usize,
        fft_len: Option<usize>,
        threads: usize,
    ) -> Result<Self> {
        let (np, l) = (filters.nrows(), filters.ncols());
        if np == 0 || l == 0 {
            return Err(FbsError::shape(
                "filters",
                format!("must hold at least one path of at least one sample, got ({np}, {l})"),
            ));
        }
        for (name, v, top) in [
            ("targets", target_of, n_targets),
            ("inputs", input_of, n_inputs),
        ] {
            if v.len() != np {
                return Err(FbsError::invalid(
                    name,
                    format!(
                        "has {} entries for the {np} paths (rows of filters)",
                        v.len()
                    ),
                ));
            }
            if let Some((p, &i)) = v.iter().enumerate().find(|(_, &i)| i >= top) {
                return Err(FbsError::invalid(
                    name,
                    format!("[{p}] = {i} is out of range: there are {top}"),
                ));
            }
        }
        for p in 0..np {
            for k in 0..l {
                let v = filters[(p, k)];
                if !v.is_finite() {
                    return Err(FbsError::non_finite(
                        "filters",
                        format!("of path {p} is not finite ({v}) at sample {k}"),
                        None,
                    ));
                }
            }
        }
        let n = fft_len.unwrap_or_else(|| fft_len_auto(l));
        if n < l || n < 2 {
            return Err(FbsError::option(
                "fft_len",
                format!("= {n} must be at least the impulse response's length {l} (and 2)"),
            ));
        }
        let mut planner = RealFftPlanner::<T>::new();
        let fwd = planner.plan_fft_forward(n);
        let inv = planner.plan_fft_inverse(n);
        let nl = n / 2 + 1;
        let mut spectra = vec![Complex::<T>::default(); np * nl];
        let scale = 1.0 / n as f64;
        // the filters' spectra in f64 whatever T: rounded once, not transformed in T
        let fwd64 = RealFftPlanner::<f64>::new().plan_fft_forward(n);
        pool(threads)?.install(|| {
            spectra.par_chunks_mut(nl).enumerate().for_each_init(
                || {
                    (
                        fwd64.make_input_vec(),
                        fwd64.make_output_vec(),
                        fwd64.make_scratch_vec(),
                    )
                },
                |(buf, spec, scr), (p, out)| {
                    for (k, b) in buf.iter_mut().enumerate() {
                        *b = if k < l { filters[(p, k)] * scale } else { 0.0 };
                    }
                    fwd64
                        .process_with_scratch(buf, spec, scr)
                        .expect("FFT buffers have the planned lengths");
                    for (o, v) in out.iter_mut().zip(spec.iter()) {
                        *o = Complex::new(T::round_from(v.re), T::round_from(v.im));
                    }
                },
            )
        });
        Ok(Convolver {
            n,
            l,
            hop: n - l + 1,
            n_inputs,
            n_targets,
            input_of: input_of.to_vec(),
            target_of: target_of.to_vec(),
            spectra,
            tails: vec![vec![T::zero(); l - 1]; np],
            done: 0,
            fwd,
            inv,
        })
    }

    pub fn fft_len(&self) -> usize {
        self.n
    }
    pub fn filter_len(&self) -> usize {
        self.l
    }
    /// Input samples per block, `N − L + 1`.
    pub fn hop(&self) -> usize {
        self.hop
    }
    pub fn n_paths(&self) -> usize {
        self.input_of.len()
    }
    /// Samples emitted since the start (or the last [`Convolver::reset`]).
    pub fn samples_done(&self) -> usize {
        self.done
    }

    /// Back to silence: the tails are cleared.
    pub fn reset(&mut self) {
        self.tails.iter_mut().for_each(|t| t.fill(T::zero()));
        self.done = 0;
    }

    /// The next `m` samples: `input` `(n_inputs, m)` in, every path's
    /// signal into `paths` `(n_paths, m)` and, with `total`, each target's
    /// sum of its paths into `total` `(n_targets, m)`. A non-finite input
    /// sample is refused (naming input and sample) and the stream reset.
    pub fn process(
        &mut self,
        input: MatRef<'_, f64>,
        paths: Rows<T>,
        total: Option<Rows<T>>,
        threads: usize,
    ) -> Result<()> {
        let m = input.ncols();
        if input.nrows() != self.n_inputs {
            return Err(FbsError::shape(
                "input",
                format!(
                    "has {} rows for the {} inputs",
                    input.nrows(),
                    self.n_inputs
                ),
            ));
        }
        if paths.n_rows() != self.n_paths() || paths.len() != m {
            return Err(FbsError::shape(
                "paths",
                format!(
                    "has shape ({}, {}), expected ({}, {m})",
                    paths.n_rows(),
                    paths.len(),
                    self.n_paths()
                ),
            ));
        }
        if let Some(t) = &total {
            if t.n_rows() != self.n_targets || t.len() != m {
                return Err(FbsError::shape(
                    "total",
                    format!(
                        "has shape ({}, {}), expected ({}, {m})",
                        t.n_rows(),
                        t.len(),
                        self.n_targets
                    ),
                ));
            }
        }
        let pool = pool(threads)?;
        let r = pool.install(|| self.hops(input, paths));
        if let Err(e) = r {
            self.reset();
            return Err(e);
        }
        if let Some(t) = total {
            pool.install(|| self.sum_paths(paths, t));
        }
        self.done += m;
        Ok(())
    }

    /// Every hop of the call: the inputs' spectra, then the paths.
    fn hops(&mut self, input: MatRef<'_, f64>, paths: Rows<T>) -> Result<()> {
        let (n, nl, hop, m) = (self.n, self.n / 2 + 1, self.hop, input.ncols());
        let mut xspec = crate::workspace::vec(self.n_inputs * nl, Complex::<T>::default())?;
        let bad = AtomicUsize::new(usize::MAX); // the first (input, sample) that is not finite, as input·m + t
        let (fwd, inv) = (&self.fwd, &self.inv);
        let (spectra, input_of) = (&self.spectra, &self.input_of);
        let even = n.is_multiple_of(2);
        let mut h0 = 0;
        while h0 < m {
            let s = hop.min(m - h0);
            xspec.par_chunks_mut(nl).enumerate().for_each_init(
                || (fwd.make_input_vec(), fwd.make_scratch_vec()),
                |(buf, scr), (q, out)| {
                    if let Some(j) = read_row(input, q, h0, &mut buf[..s]) {
                        bad.fetch_min(q * m + h0 + j, Ordering::Relaxed);
                    }
                    buf[s..].fill(T::zero());
                    fwd.process_with_scratch(buf, out, scr)
                        .expect("FFT buffers have the planned lengths");
                },
            );
            let b = bad.load(Ordering::Relaxed);
            if b != usize::MAX {
                let (q, t) = (b / m, b % m);
                let v = input[(q, t)];
                let (at, what) = (
                    self.done + t,
                    if v.is_finite() {
                        // finite in f64, infinite once rounded to the precision of the synthesis
                        format!(" ({v:e}: beyond the range of float32; synthesise in float64)")
                    } else {
                        String::new()
                    },
                );
                return Err(FbsError::non_finite(
                    "input",
                    format!("{q} is not finite at sample {at}{what}"),
                    None,
                ));
            }
            let xs = &xspec;
            self.tails.par_iter_mut().enumerate().for_each_init(
                || {
                    (
                        inv.make_input_vec(),
                        inv.make_output_vec(),
                        inv.make_scratch_vec(),
                    )
                },
                |(spec, y, scr), (p, tail)| {
                    let x = &xs[input_of[p] * nl..][..nl];
                    let h = &spectra[p * nl..][..nl];
                    for ((o, a), b) in spec.iter_mut().zip(x).zip(h) {
                        *o = a * b;
                    }
                    // the DC and Nyquist products of real spectra are real
                    spec[0].im = T::zero();
                    if even {
                        spec[nl - 1].im = T::zero();
                    }
                    inv.process_with_scratch(spec, y, scr)
                        .expect("FFT buffers have the planned lengths");
                    // SAFETY: path p's row is written by this task only
                    let row = unsafe { paths.span(p, h0, h0 + s) };
                    overlap_add(row, tail, y);
                },
            );
            h0 += s;
        }
        Ok(())
    }

    /// `total[t] = Σ_{p : t(p) = t} paths[p]`, in path order.
    fn sum_paths(&self, paths: Rows<T>, total: Rows<T>) {
        let m = paths.len();
        let chunks = m.div_ceil(TOTAL_CHUNK);
        (0..self.n_targets * chunks)
            .into_par_iter()
            .for_each(|task| {
                let (t, c) = (task / chunks, task % chunks);
                let (a, b) = (c * TOTAL_CHUNK, ((c + 1) * TOTAL_CHUNK).min(m));
                // SAFETY: each (target, chunk) is one task; paths are only read here
                let out = unsafe { total.span(t, a, b) };
                out.fill(T::zero());
                for (p, _) in self.target_of.iter().enumerate().filter(|(_, &tp)| tp == t) {
                    let src = unsafe { paths.span(p, a, b) };
                    out.iter_mut()
                        .zip(src.iter())
                        .for_each(|(o, &v)| *o = *o + v);
                }
            });
    }

    /// The FFTs alone of `n_samples` samples through this convolver's plan
    /// (each hop: one forward FFT per input, one inverse per path, on zero
    /// data): the floor the benchmark reads the convolution against.
    pub fn fft_floor(&self, n_samples: usize, threads: usize) -> Result<()> {
        let nl = self.n / 2 + 1;
        let mut xspec = crate::workspace::vec(self.n_inputs * nl, Complex::<T>::default())?;
        let (fwd, inv) = (&self.fwd, &self.inv);
        pool(threads)?.install(|| {
            for _ in 0..n_samples.div_ceil(self.hop) {
                xspec.par_chunks_mut(nl).for_each_init(
                    || (fwd.make_input_vec(), fwd.make_scratch_vec()),
                    |(buf, scr), out| {
                        buf.fill(T::zero());
                        fwd.process_with_scratch(buf, out, scr)
                            .expect("planned lengths");
                    },
                );
                let xs = &xspec;
                (0..self.n_paths()).into_par_iter().for_each_init(
                    || {
                        (
                            inv.make_input_vec(),
                            inv.make_output_vec(),
                            inv.make_scratch_vec(),
                        )
                    },
                    |(spec, y, scr), p| {
                        let q = self.input_of[p];
                        spec.copy_from_slice(&xs[q * nl..][..nl]);
                        inv.process_with_scratch(spec, y, scr)
                            .expect("planned lengths");
                    },
                );
            }
        });
        Ok(())
    }
}

/// Add the block convolution `y` (its first `row.len() + tail.len()`
/// samples) at the hop's position: `row = y[..s] + tail` (the part of the
/// tail that falls in the hop), and the new tail the rest.
fn overlap_add<T: Real>(row: &mut [T], tail: &mut [T], y: &[T]) {
    let (s, t) = (row.len(), tail.len());
    if s >= t {
        for j in 0..t {
            row[j] = y[j] + tail[j];
        }
        row[t..].copy_from_slice(&y[t..s]);
        tail.copy_from_slice(&y[s..s + t]);
    } else {
        for j in 0..s {
            row[j] = y[j] + tail[j];
        }
        for j in 0..t - s {
            tail[j] = tail[s + j] + y[s + j];
        }
        tail[t - s..].copy_from_slice(&y[t..t + s]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn direct(h: &[f64], x: &[f64]) -> Vec<f64> {
        (0..x.len())
            .map(|n| (0..h.len().min(n + 1)).map(|k| h[k] * x[n - k]).sum())
            .collect()
    }

    /// Every path of a 3-path, 2-input, 2-target convolver against the direct
    /// sum, fed in chunks of several lengths; the totals the sums of their paths.
    fn equals_direct_convolution<T: Real + Into<f64>>(tol: f64) {
        let (l, m) = (37, 1000);
        let h: Vec<f64> = (0..2 * l)
            .map(|k| ((k * 7 % 11) as f64 - 5.0) / (1.0 + k as f64))
            .collect();
        let x: Vec<f64> = (0..2 * m)
            .map(|k| ((k * 13 % 17) as f64 - 8.0).sin())
            .collect();
        let filters = MatRef::from_row_major_slice(&h, 2, l);
        let inputs = MatRef::from_row_major_slice(&x, 2, m);
        // paths: (target 0, input 1), (target 0, input 0), (target 1, input 1)
        let (tg, ip) = ([0, 0, 1], [1, 0, 1]);
        let fr = |p: usize| [0usize, 1, 0][p];
        for fft_len in [Some(64), Some(100), None] {
            for chunk in [m, 1, 29, 300] {
                let filt = faer::Mat::<f64>::from_fn(3, l, |p, k| filters[(fr(p), k)]);
                let mut c = Convolver::<T>::new(filt.as_ref(), &tg, &ip, 2, 2, fft_len, 2).unwrap();
                let mut paths = vec![T::zero(); 3 * m];
                let mut total = vec![T::zero(); 2 * m];
                let mut a = 0;
                while a < m {
                    let b = (a + chunk).min(m);
                    let mut pp = vec![T::zero(); 3 * (b - a)];
                    let mut tt = vec![T::zero(); 2 * (b - a)];
                    c.process(
                        inputs.subcols(a, b - a),
                        Rows::from_slice(&mut pp, 3, b - a),
                        Some(Rows::from_slice(&mut tt, 2, b - a)),
                        2,
                    )
                    .unwrap();
                    for p in 0..3 {
                        paths[p * m + a..p * m + b]
                            .copy_from_slice(&pp[p * (b - a)..(p + 1) * (b - a)]);
                    }
                    for t in 0..2 {
                        total[t * m + a..t * m + b]
                            .copy_from_slice(&tt[t * (b - a)..(t + 1) * (b - a)]);
                    }
                    a = b;
                }
                for p in 0..3 {
                    let want = direct(
                        &h[fr(p) * l..(fr(p) + 1) * l],
                        &x[ip[p] * m..(ip[p] + 1) * m],
                    );
                    let peak = want.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                    let err = want
                        .iter()
                        .zip(&paths[p * m..(p + 1) * m])
                        .map(|(a, &b)| (a - b.into()).abs())
                        .fold(0.0, f64::max);
                    assert!(
                        err < tol * peak,
                        "path {p}, fft {fft_len:?}, chunk {chunk}: {err} of {peak}"
                    );
                }
                for j in 0..m {
                    assert_eq!(total[j], paths[j] + paths[m + j]);
                    assert_eq!(total[m + j], paths[2 * m + j]);
                }
            }
        }
    }

    #[test]
    fn equals_direct_convolution_in_any_chunks() {
        equals_direct_convolution::<f64>(1e-13);
    }

    #[test]
    fn float32_equals_direct_convolution_to_its_rounding() {
        // single precision: ~1e-7 per rounding, O(log₂N) of them through the FFTs
        equals_direct_convolution::<f32>(2e-6);
    }

    #[test]
    fn refuses_non_finite_input_and_resets() {
        let h = [1.0, 0.5];
        let mut x = vec![1.0; 20];
        x[13] = f64::NAN;
        let mut c = Convolver::new(
            MatRef::from_row_major_slice(&h, 1, 2),
            &[0],
            &[0],
            1,
            1,
            Some(4),
            1,
        )
        .unwrap();
        let mut out = vec![0.0; 20];
        let e = c
            .process(
                MatRef::from_row_major_slice(&x, 1, 20),
                Rows::from_slice(&mut out, 1, 20),
                None,
                1,
            )
            .unwrap_err();
        assert!(e.to_string().contains("sample 13"), "{e}");
        assert_eq!(c.samples_done(), 0);
    }

    #[test]
    fn auto_length() {
        assert_eq!(fft_len_auto(8192), 32768);
        assert!(fft_len_auto(1) >= 2);
    }
}
