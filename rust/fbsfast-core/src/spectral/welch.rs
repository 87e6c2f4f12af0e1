//! Welch averaging of every needed product in one pass over the segments
//! (see the module docs for the definitions and the conjugation convention).

use super::window::Window;
use crate::c64;
use crate::error::{FbsError, Result};
use crate::parallel::pool;
use rayon::prelude::*;
use realfft::{RealFftPlanner, RealToComplex};
use std::marker::PhantomData;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

/// A sample type of the time data; the estimates are computed in `f64`.
pub trait Sample: Copy + Send + Sync + 'static {
    fn to_f64(self) -> f64;
}
impl Sample for f64 {
    #[inline]
    fn to_f64(self) -> f64 {
        self
    }
}
impl Sample for f32 {
    #[inline]
    fn to_f64(self) -> f64 {
        self as f64
    }
}

/// A read-only, strided view of channels-first time data
/// `(n_channels, n_samples)`: nothing is copied.
#[derive(Clone, Copy, Debug)]
pub struct Channels<'a, T> {
    ptr: *const T,
    n_channels: usize,
    n_samples: usize,
    channel_stride: isize,
    sample_stride: isize,
    _data: PhantomData<&'a T>,
}

// SAFETY: a shared, read-only view of `Sync` data.
unsafe impl<T: Sync> Send for Channels<'_, T> {}
unsafe impl<T: Sync> Sync for Channels<'_, T> {}

impl<'a, T: Sample> Channels<'a, T> {
    /// A C-contiguous `(n_channels, n_samples)` slice.
    pub fn from_slice(data: &'a [T], n_channels: usize, n_samples: usize) -> Self {
        assert_eq!(data.len(), n_channels * n_samples, "data length");
        Channels {
            ptr: data.as_ptr(),
            n_channels,
            n_samples,
            channel_stride: n_samples as isize,
            sample_stride: 1,
            _data: PhantomData,
        }
    }

    /// A view from a pointer and element strides.
    ///
    /// # Safety
    /// Every `ptr + c·channel_stride + t·sample_stride`, `c < n_channels`,
    /// `t < n_samples`, must address an initialised, aligned `T` that stays
    /// alive and unwritten for `'a`.
    pub unsafe fn from_raw_parts(
        ptr: *const T,
        [n_channels, n_samples]: [usize; 2],
        [channel_stride, sample_stride]: [isize; 2],
    ) -> Self {
        Channels {
            ptr,
            n_channels,
            n_samples,
            channel_stride,
            sample_stride,
            _data: PhantomData,
        }
    }

    pub fn n_channels(&self) -> usize {
        self.n_channels
    }
    pub fn n_samples(&self) -> usize {
        self.n_samples
    }

    /// The samples `t0 .. t0 + len` of channel `c` as a slice, where the
    /// sample stride is 1.
    #[inline(always)]
    fn contiguous(&self, c: usize, t0: usize, len: usize) -> Option<&'a [T]> {
        debug_assert!(c < self.n_channels && t0 + len <= self.n_samples);
        // SAFETY: in bounds by the constructor's contract, unit stride.
        (self.sample_stride == 1).then(|| unsafe {
            std::slice::from_raw_parts(
                self.ptr
                    .offset(c as isize * self.channel_stride + t0 as isize),
                len,
            )
        })
    }

    /// Samples `t0 .. t0 + out.len()` of channel `c` times the window `w`,
    /// as `f64`, in one pass; returns their sum (eight lanes: vectorised).
    #[inline(always)]
    fn read_windowed(&self, c: usize, t0: usize, w: &[f64], out: &mut [f64]) -> f64 {
        const L: usize = 8;
        let Some(src) = self.contiguous(c, t0, out.len()) else {
            for (t, (o, w)) in out.iter_mut().zip(w).enumerate() {
                *o = self.get(c, t0 + t) * w;
            }
            return out.iter().sum();
        };
        let mut s = [0.0f64; L];
        let (oc, sc, wc) = (
            out.chunks_exact_mut(L),
            src.chunks_exact(L),
            w.chunks_exact(L),
        );
        let (st, wt) = (sc.remainder(), wc.remainder());
        let mut sum = 0.0;
        let mut tail = 0;
        for ((o, v), w) in oc.zip(sc).zip(wc) {
            for k in 0..L {
                o[k] = v[k].to_f64() * w[k];
                s[k] += o[k];
            }
            tail += L;
        }
        for ((o, v), w) in out[tail..].iter_mut().zip(st).zip(wt) {
            *o = v.to_f64() * w;
            sum += *o;
        }
        sum + s.iter().sum::<f64>()
    }

    /// Samples `t0 .. t0 + out.len()` of channel `c` as `f64`. A unit
    /// sample stride reads a slice (vectorised).
    #[inline(always)]
    fn read(&self, c: usize, t0: usize, out: &mut [f64]) {
        debug_assert!(c < self.n_channels && t0 + out.len() <= self.n_samples);
        if self.sample_stride == 1 {
            // SAFETY: in bounds by the constructor's contract, unit stride.
            let src = unsafe {
                std::slice::from_raw_parts(
                    self.ptr
                        .offset(c as isize * self.channel_stride + t0 as isize),
                    out.len(),
                )
            };
            for (o, v) in out.iter_mut().zip(src) {
                *o = v.to_f64();
            }
        } else {
            for (t, o) in out.iter_mut().enumerate() {
                *o = self.get(c, t0 + t);
            }
        }
    }

    #[inline]
    fn get(&self, c: usize, t: usize) -> f64 {
        debug_assert!(c < self.n_channels && t < self.n_samples);
        // SAFETY: in bounds by the constructor's contract.
        unsafe {
            *self
                .ptr
                .offset(c as isize * self.channel_stride + t as isize * self.sample_stride)
        }
        .to_f64()
    }
}

/// What is removed from each segment before the window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Detrend {
    None,
    /// The segment's mean (scipy's default, `"constant"`).
    Constant,
    /// The segment's least-squares straight line.
    Linear,
}

/// The normalisation of the averaged products.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scaling {
    /// Power spectral density, units²/Hz: `1 / (fs Σ w²)`.
    Density,
    /// Power spectrum, units²: `1 / (Σ w)²`.
    Spectrum,
}

/// The Welch settings, as `scipy.signal.csd` names them.
#[derive(Clone, Debug)]
pub struct WelchParams {
    pub fs: f64,
    pub window: Window,
    pub nperseg: usize,
    pub noverlap: usize,
    pub detrend: Detrend,
    pub scaling: Scaling,
    /// Also accumulate the full response CSD `G_yy[i, k]`.
    pub full_csd: bool,
}

/// The averaged one-sided spectra of a MIMO record, line-major
/// (`n_lines = nperseg / 2 + 1`).
#[derive(Clone, Debug)]
pub struct Spectra {
    pub n_lines: usize,
    /// Segments averaged, `K`.
    pub n_averages: usize,
    /// `(n_lines, n_ref, n_ref)`: `G_xx[j, l] = csd(x_l, x_j)`.
    pub gxx: Vec<c64>,
    /// `(n_lines, n_resp, n_ref)`: `G_yx[i, j] = csd(x_j, y_i)`.
    pub gyx: Vec<c64>,
    /// `(n_lines, n_resp)`: the response auto-spectra `csd(y_i, y_i)`.
    pub gyy: Vec<f64>,
    /// `(n_lines, n_resp, n_resp)` when asked: `G_yy[i, k] = csd(y_k, y_i)`.
    pub gyy_full: Option<Vec<c64>>,
}

impl WelchParams {
    /// The checks that do not depend on the record.
    fn validate_settings(&self) -> Result<()> {
        if !(self.fs.is_finite() && self.fs > 0.0) {
            return Err(FbsError::invalid(
                "fs",
                format!("must be a positive, finite sampling rate, got {}", self.fs),
            ));
        }
        if self.nperseg == 0 {
            return Err(FbsError::invalid("nperseg", "must be at least 1"));
        }
        if self.noverlap >= self.nperseg {
            return Err(FbsError::invalid(
                "noverlap",
                format!(
                    "= {} must be less than nperseg = {}",
                    self.noverlap, self.nperseg
                ),
            ));
        }
        Ok(())
    }

    fn validate(&self, n_samples: usize) -> Result<()> {
        self.validate_settings()?;
        if self.nperseg > n_samples {
            return Err(FbsError::invalid(
                "nperseg",
                format!(
                    "= {} is longer than the record ({n_samples} samples per channel)",
                    self.nperseg
                ),
            ));
        }
        Ok(())
    }

    /// The number of segments of a record of `n_samples`.
    pub fn n_segments(&self, n_samples: usize) -> usize {
        let step = self.nperseg - self.noverlap;
        (n_samples - self.noverlap) / step
    }
}

/// The running, unscaled sums `Σ_k` of the products (module docs) over the
/// segments seen so far, line-major like [`Spectra`]; the full response CSD
/// on its upper triangle.
struct Sums {
    gxx: Vec<c64>,
    gyx: Vec<c64>,
    gyy: Vec<f64>,
    gyy_full: Option<Vec<c64>>,
}

/// Welch averaging over a record handed over in pieces (a file read in
/// chunks): every [`add`](Self::add) adds the products of a chunk's whole
/// segments to the running sums, [`finish`](Self::finish) scales them once.
/// Chunks that start at segment starts `k · step` and overlap the next by
/// `noverlap` samples hold exactly the segments of the whole record, so the
/// result is the one-call [`welch`]'s (the same sums in the same order).
///
/// Per block of up to `MAX_BLOCK` segments the references' segments are
/// transformed once, then the responses' in groups small enough for their
/// spectra to stay in cache (all responses at once for the full CSD). The
/// products are read straight from the transforms' channel-major output,
/// vectorised over lines (`cross`: per strip of lines and pair of channels
/// the sum over the block's segments, with the conjugation in it; no
/// transpose to line-major): `G_xx += X Xᴴ`, `G_yx += Y Xᴴ`, `G_yy += Σ |Y|²`
/// and the upper triangle of `Y Yᴴ`. Transforms run in parallel over
/// (channel, segment), the groups' products one worker a group (the full
/// CSD's over runs of lines); every sum is added in segment order whatever
/// the thread count, so results do not depend on it.
pub struct WelchAccumulator {
    params: WelchParams,
    window: Vec<f64>,
    n_channels: usize,
    references: Vec<usize>,
    responses: Vec<usize>,
    plan: Arc<dyn RealToComplex<f64>>,
    sums: Sums,
    n_averages: usize,
    /// An `add` failed half-way: the sums are not those of whole chunks.
    failed: bool,
}

impl WelchAccumulator {
    /// Empty sums for records of `n_channels` channels (errors: the settings,
    /// a channel index out of range, a window of the wrong length).
    pub fn new(
        params: &WelchParams,
        n_channels: usize,
        references: &[usize],
        responses: &[usize],
    ) -> Result<Self> {
        params.validate_settings()?;
        for (name, list) in [("references", references), ("responses", responses)] {
            if let Some(&c) = list.iter().find(|&&c| c >= n_channels) {
                return Err(FbsError::invalid(
                    name,
                    format!("names channel {c} but the data has {n_channels} channels"),
                ));
            }
        }
        let n = params.nperseg;
        let n_lines = n / 2 + 1;
        let (nr, ny) = (references.len(), responses.len());
        Ok(WelchAccumulator {
            window: params.window.sampled(n, params.fs)?,
            params: params.clone(),
            n_channels,
            references: references.to_vec(),
            responses: responses.to_vec(),
            plan: RealFftPlanner::<f64>::new().plan_fft_forward(n),
            sums: Sums {
                gxx: vec![c64::ZERO; n_lines * nr * nr],
                gyx: vec![c64::ZERO; n_lines * ny * nr],
                gyy: vec![0.0; n_lines * ny],
                gyy_full: params.full_csd.then(|| vec![c64::ZERO; n_lines * ny * ny]),
            },
            n_averages: 0,
            failed: false,
        })
    }

    /// Segments added so far.
    pub fn n_averages(&self) -> usize {
        self.n_averages
    }

    pub fn n_references(&self) -> usize {
        self.references.len()
    }

    pub fn n_responses(&self) -> usize {
        self.responses.len()
    }

    /// Add the products of every whole segment of `data`, whose first sample
    /// is sample `first_sample` of the record (named in errors only); returns
    /// the segments added (none for a chunk shorter than `nperseg`).
    ///
    /// Errors: a chunk with another channel count; the first NaN/Inf sample
    /// (by channel, then sample) that a segment reads, after which the
    /// accumulator refuses further use.
    pub fn add<T: Sample>(
        &mut self,
        data: Channels<'_, T>,
        first_sample: usize,
        threads: usize,
    ) -> Result<usize> {
        if self.failed {
            return Err(FbsError::invalid(
                "x",
                "an earlier chunk failed; the sums are incomplete (start a new accumulator)",
            ));
        }
        if data.n_channels != self.n_channels {
            return Err(FbsError::invalid(
                "x",
                format!(
                    "has {} channels but the accumulator was made for {}",
                    data.n_channels, self.n_channels
                ),
            ));
        }
        let (n, ns) = (self.params.nperseg, data.n_samples);
        if ns < n {
            return Ok(0);
        }
        let k_seg = self.params.n_segments(ns);
        let ok = pool(threads)?.install(|| self.add_blocks(&data, k_seg));
        if !ok {
            self.failed = true;
            let mut used: Vec<usize> = self.references.clone();
            used.extend(&self.responses);
            used.sort_unstable();
            used.dedup();
            let step = n - self.params.noverlap;
            return Err(first_non_finite(
                &data,
                &used,
                (k_seg - 1) * step + n,
                first_sample,
            ));
        }
        self.n_averages += k_seg;
        Ok(k_seg)
    }

    /// The scaled estimates (module docs) of the segments added. Errors: no
    /// segment was added, or an `add` failed.
    pub fn finish(self) -> Result<Spectra> {
        if self.failed {
            return Err(FbsError::invalid(
                "x",
                "an earlier chunk failed; the sums are incomplete",
            ));
        }
        let p = &self.params;
        let k_seg = self.n_averages;
        if k_seg == 0 {
            return Err(FbsError::invalid(
                "nperseg",
                format!("= {}: no whole segment was added", p.nperseg),
            ));
        }
        let n = p.nperseg;
        let n_lines = n / 2 + 1;
        let (nr, ny) = (self.references.len(), self.responses.len());
        let w = &self.window;
        let base = 1.0 / k_seg as f64
            * match p.scaling {
                Scaling::Density => 1.0 / (p.fs * w.iter().map(|w| w * w).sum::<f64>()),
                Scaling::Spectrum => 1.0 / w.iter().sum::<f64>().powi(2),
            };
        // one-sided: the power of the negative frequencies folded onto the positive
        let scale = |l: usize| {
            if l == 0 || (n.is_multiple_of(2) && l == n_lines - 1) {
                base
            } else {
                2.0 * base
            }
        };
        fn rescale<T: std::ops::MulAssign<f64>>(
            a: &mut [T],
            per_line: usize,
            f: impl Fn(usize) -> f64,
        ) {
            if per_line == 0 {
                return;
            }
            for (l, chunk) in a.chunks_mut(per_line).enumerate() {
                let s = f(l);
                chunk.iter_mut().for_each(|v| *v *= s);
            }
        }
        let mut t = self.sums;
        rescale(&mut t.gxx, nr * nr, scale);
        rescale(&mut t.gyx, ny * nr, scale);
        rescale(&mut t.gyy, ny, scale);
        if let Some(g) = &mut t.gyy_full {
            rescale(g, ny * ny, scale);
            mirror_lower(g, ny);
        }
        Ok(Spectra {
            n_lines,
            n_averages: k_seg,
            gxx: t.gxx,
            gyx: t.gyx,
            gyy: t.gyy,
            gyy_full: t.gyy_full,
        })
    }

    /// The products of segments `0..k_seg` of `data`, block by block; false
    /// at a non-finite sample. Runs inside the caller's pool.
    fn add_blocks<T: Sample>(&mut self, data: &Channels<'_, T>, k_seg: usize) -> bool {
        let p = &self.params;
        let n = p.nperseg;
        let n_lines = n / 2 + 1;
        let (nr, ny) = (self.references.len(), self.responses.len());
        let line_bytes = n_lines * std::mem::size_of::<c64>();
        // b segments per block: the references' block within BLOCK_BYTES
        let b_max = (BLOCK_BYTES / (nr.max(1) * line_bytes)).clamp(1, MAX_BLOCK.min(k_seg));
        // responses per group: their block within GROUP_BYTES, so that the
        // products read it from cache; the full CSD needs every response at once
        let group = if p.full_csd {
            ny
        } else {
            (GROUP_BYTES / (b_max * line_bytes)).clamp(1, ny.max(1))
        };
        let tm = (n as f64 - 1.0) / 2.0;
        let prep = Prep {
            window: &self.window,
            detrend: p.detrend,
            tm,
            stt: (0..n).map(|t| (t as f64 - tm).powi(2)).sum(),
            step: n - p.noverlap,
            plan: &*self.plan,
        };
        let groups: Vec<std::ops::Range<usize>> = (0..ny)
            .step_by(group.max(1))
            .map(|i| i..(i + group).min(ny))
            .collect();
        let out = Out::new(&mut self.sums);
        let responses = &self.responses;
        let row = padded(n_lines);
        let mut xspec = vec![c64::ZERO; nr * b_max * row];
        // one buffer of a group's spectra per worker (the full CSD: one group)
        let workers = if p.full_csd {
            1
        } else {
            rayon::current_num_threads().clamp(1, groups.len().max(1))
        };
        let mut ybufs: Vec<Vec<c64>> = (0..workers)
            .map(|_| vec![c64::ZERO; group.min(ny) * b_max * row])
            .collect();
        for s0 in (0..k_seg).step_by(b_max) {
            let b = b_max.min(k_seg - s0);
            let xs = &mut xspec[..nr * b * row];
            if !prep.transform(data, &self.references, s0, b, xs, true) {
                return false;
            }
            let x = &xspec[..nr * b * row];
            let base = Block {
                x,
                y: &[],
                b,
                nr,
                ny,
                rows: 0..0,
                n_lines,
                with_gxx: true,
            };
            if p.full_csd {
                // every response in one group: in parallel over channels, then lines
                let ys = &mut ybufs[0][..ny * b * row];
                if !prep.transform(data, responses, s0, b, ys, true) {
                    return false;
                }
                products(
                    &out,
                    Block {
                        y: ys,
                        rows: 0..ny,
                        ..base
                    },
                    true,
                );
                continue;
            }
            // G_xx, then the groups, taken by the workers in turn (each group
            // transformed and multiplied by one worker, into its own rows):
            // a worker that is held up does not hold the others
            let next = AtomicUsize::new(0);
            let failed = AtomicBool::new(false);
            ybufs.par_iter_mut().for_each(|buf| loop {
                let item = next.fetch_add(1, Ordering::Relaxed);
                if item > groups.len() || failed.load(Ordering::Relaxed) {
                    break;
                }
                if item == 0 {
                    products(&out, base.clone(), false);
                    continue;
                }
                let g = groups[item - 1].clone();
                let ys = &mut buf[..g.len() * b * row];
                if !prep.transform(data, &responses[g.clone()], s0, b, ys, false) {
                    failed.store(true, Ordering::Relaxed);
                    break;
                }
                products(
                    &out,
                    Block {
                        y: ys,
                        rows: g,
                        with_gxx: false,
                        ..base.clone()
                    },
                    false,
                );
            });
            if failed.load(Ordering::Relaxed) {
                return false;
            }
        }
        true
    }
}

/// The bytes of the references' spectra of one block.
const BLOCK_BYTES: usize = 16 << 20;
/// The most segments of one block (the inner dimension of the products).
const MAX_BLOCK: usize = 16;
/// The bytes of a group of responses' spectra of one block (in cache, one
/// group per worker).
const GROUP_BYTES: usize = 8 << 20;
/// Lines of one products task (when in parallel over lines; whole strips).
const LINES_PER_TASK: usize = 64;

/// What turns a segment of samples into its spectrum.
struct Prep<'a> {
    window: &'a [f64],
    detrend: Detrend,
    tm: f64,
    stt: f64,
    step: usize,
    plan: &'a dyn RealToComplex<f64>,
}

impl Prep<'_> {
    /// The spectra of segments `s0 .. s0 + b` of `channels`, channel-major:
    /// channel `u`, segment `s` at `out[(u·b + s)·row ..][..n_lines]` (rows
    /// of [`padded`] lines; the padding is left as it is: zero). In
    /// parallel; false at a non-finite sample. A worker takes the segments
    /// of one channel in order, so the overlap of one is still in cache for
    /// the next.
    fn transform<T: Sample>(
        &self,
        data: &Channels<'_, T>,
        channels: &[usize],
        s0: usize,
        b: usize,
        out: &mut [c64],
        parallel: bool,
    ) -> bool {
        let n_lines = self.window.len() / 2 + 1;
        if out.is_empty() {
            return true;
        }
        let buffers = || (self.plan.make_input_vec(), self.plan.make_scratch_vec());
        let row = padded(n_lines);
        let one = |(input, scratch): &mut (Vec<f64>, Vec<c64>),
                   (k, spectrum): (usize, &mut [c64])| {
            let (c, s) = (channels[k / b], s0 + k % b);
            if !self.segment(data, c, s * self.step, input) {
                return false;
            }
            self.plan
                .process_with_scratch(input, &mut spectrum[..n_lines], scratch)
                .expect("FFT buffers have the planned lengths");
            true
        };
        if parallel {
            out.par_chunks_mut(row)
                .enumerate()
                .map_init(buffers, one)
                .all(|ok| ok)
        } else {
            let mut buf = buffers();
            out.chunks_mut(row)
                .enumerate()
                .all(|item| one(&mut buf, item))
        }
    }

    /// Samples `t0 .. t0 + nperseg` of channel `c`, detrended and windowed,
    /// into `input`; false when one is not finite. Compiled for AVX2 where
    /// the CPU has it (the f32 → f64 conversion four samples at a time).
    fn segment<T: Sample>(
        &self,
        data: &Channels<'_, T>,
        c: usize,
        t0: usize,
        input: &mut [f64],
    ) -> bool {
        #[cfg(target_arch = "x86_64")]
        if crate::cvec::level() == crate::cvec::AVX2 {
            // SAFETY: the CPU has AVX2 and FMA.
            return unsafe { self.segment_avx2(data, c, t0, input) };
        }
        self.segment_any(data, c, t0, input)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn segment_avx2<T: Sample>(
        &self,
        data: &Channels<'_, T>,
        c: usize,
        t0: usize,
        input: &mut [f64],
    ) -> bool {
        self.segment_any(data, c, t0, input)
    }

    /// [`segment`](Self::segment) at any level. Without detrending one pass
    /// reads, windows and sums the samples (the sum only to find a non-finite
    /// one: `v·w` is finite exactly when `v` is); else one pass reads them
    /// and sums `Σ v` (and `Σ (t − tm) v`), one removes the trend and applies
    /// the window. A non-finite sample makes the sum non-finite.
    #[inline(always)]
    fn segment_any<T: Sample>(
        &self,
        data: &Channels<'_, T>,
        c: usize,
        t0: usize,
        input: &mut [f64],
    ) -> bool {
        let w = self.window;
        if self.detrend == Detrend::None {
            let sum = data.read_windowed(c, t0, w, input);
            return sum.is_finite() || input.iter().all(|v| v.is_finite());
        }
        data.read(c, t0, input);
        let linear = self.detrend == Detrend::Linear;
        let (sum, tsum) = lane_sums(input, self.tm, linear);
        if !sum.is_finite() && input.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let n = input.len() as f64;
        match self.detrend {
            Detrend::None => unreachable!("handled above"),
            Detrend::Constant => {
                let m = sum / n;
                input.iter_mut().zip(w).for_each(|(v, w)| *v = (*v - m) * w);
            }
            Detrend::Linear => {
                let (m, slope) = (sum / n, tsum / self.stt);
                let mut dt = -self.tm;
                for (v, w) in input.iter_mut().zip(w) {
                    *v = (*v - (m + slope * dt)) * w;
                    dt += 1.0; // exact: half-integers
                }
            }
        }
        true
    }
}

/// `Σ v` and, when `linear`, `Σ (t − tm) v`, over eight lanes (vectorised;
/// a single running sum would wait on each addition).
#[inline(always)]
fn lane_sums(v: &[f64], tm: f64, linear: bool) -> (f64, f64) {
    const L: usize = 8;
    let mut s = [0.0f64; L];
    let mut st = [0.0f64; L];
    let chunks = v.chunks_exact(L);
    let tail = chunks.remainder();
    for (q, c) in chunks.enumerate() {
        for k in 0..L {
            s[k] += c[k];
        }
        if linear {
            let base = (q * L) as f64 - tm;
            for k in 0..L {
                st[k] += (base + k as f64) * c[k];
            }
        }
    }
    let t0 = v.len() - tail.len();
    let mut sum: f64 = s.iter().sum();
    let mut tsum: f64 = st.iter().sum();
    for (k, x) in tail.iter().enumerate() {
        sum += x;
        tsum += ((t0 + k) as f64 - tm) * x;
    }
    (sum, tsum)
}

/// One block's spectra and where its products go.
#[derive(Clone)]
struct Block<'a> {
    /// References: `x[(j·b + s)·row + l]`, rows of [`padded`] lines.
    x: &'a [c64],
    /// The group's responses: `y[(i·b + s)·row + l]`, `i` in `rows`.
    y: &'a [c64],
    b: usize,
    nr: usize,
    ny: usize,
    /// The responses of the group.
    rows: std::ops::Range<usize>,
    n_lines: usize,
    with_gxx: bool,
}

/// A raw pointer handed to the tasks that write disjoint parts of the sums.
#[derive(Clone, Copy)]
struct Shared<T>(*mut T);
// SAFETY: each task writes only its own lines (or, per line, its own rows).
unsafe impl<T: Send> Send for Shared<T> {}
unsafe impl<T: Send> Sync for Shared<T> {}
impl<T> Shared<T> {
    fn new(v: &mut [T]) -> Self {
        Shared(v.as_mut_ptr())
    }
    /// # Safety
    /// `start .. start + len` within the slice and not aliased by another task.
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice(&self, start: usize, len: usize) -> &mut [T] {
        // SAFETY: by the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(start), len) }
    }
}

/// The sums as the tasks write them: each block's tasks write disjoint
/// parts (lines, or a group's rows of every line), and the `&mut Sums` they
/// come from is held for as long as they are used.
struct Out {
    gxx: Shared<c64>,
    gyx: Shared<c64>,
    gyy: Shared<f64>,
    full: Option<Shared<c64>>,
}

impl Out {
    fn new(sums: &mut Sums) -> Self {
        Out {
            gxx: Shared::new(&mut sums.gxx),
            gyx: Shared::new(&mut sums.gyx),
            gyy: Shared::new(&mut sums.gyy),
            full: sums.gyy_full.as_deref_mut().map(Shared::new),
        }
    }
}

/// Complex lines of one strip of the AVX2 and portable products kernel:
/// `2·STRIP` f64, one AVX2 register.
const STRIP: usize = 2;
const W: usize = 2 * STRIP;
/// Complex lines of one strip of the AVX-512 kernel (one 512-bit register);
/// the rows are padded to whole strips of it.
const STRIP512: usize = 4;
/// Channels of the second factor taken at once (their sums in registers).
const J: usize = 4;
/// The AVX-512 level of the products kernel (`cvec` stops at AVX2, which
/// its short sweeps prefer; these long sums do not).
const AVX512: u8 = 2;

/// The products kernel's level: AVX-512 where the CPU has it (the
/// registers twice as wide and twice as many), else `cvec`'s.
fn products_level() -> u8 {
    #[cfg(target_arch = "x86_64")]
    if crate::cvec::level() == crate::cvec::AVX2 && std::arch::is_x86_feature_detected!("avx512f") {
        return AVX512;
    }
    crate::cvec::level()
}

/// Lines of a row of spectra, `n_lines` rounded up to whole strips.
fn padded(n_lines: usize) -> usize {
    n_lines.div_ceil(STRIP512) * STRIP512
}

/// `Σ_s a_s conj(b_js)` for one strip of lines (f64 offset `o` in each row of
/// `row` f64) of the channels `a` and `bs` (rows `s·row` apart), as sums of
/// the interleaved products `p = a·b_j` and `q = swap(a)·b_j`: per line,
/// `re = p₀ + p₁`, `im = q₀ − q₁` (`(a_r + i a_i)(b_r − i b_i)`). Straight
/// f64 loops over a register of lines: vectorised, no transpose.
#[inline(always)]
fn strip<const L: u8>(
    a: &[f64],
    bs: &[&[f64]; J],
    b: usize,
    row: usize,
    o: usize,
) -> [[c64; STRIP]; J] {
    let mut p = [[0.0f64; W]; J];
    let mut q = [[0.0f64; W]; J];
    #[cfg(target_arch = "x86_64")]
    if L == crate::cvec::AVX2 {
        use std::arch::x86_64::*;
        // SAFETY: `L == AVX2` only in callers compiled for AVX2 and FMA;
        // every load is of W f64 inside the rows (checked by the slicing).
        unsafe {
            let mut pv = [_mm256_setzero_pd(); J];
            let mut qv = [_mm256_setzero_pd(); J];
            for s in 0..b {
                let y = _mm256_loadu_pd(a[s * row + o..][..W].as_ptr());
                let ys = _mm256_permute_pd::<0b0101>(y);
                for jj in 0..J {
                    let x = _mm256_loadu_pd(bs[jj][s * row + o..][..W].as_ptr());
                    pv[jj] = _mm256_fmadd_pd(y, x, pv[jj]);
                    qv[jj] = _mm256_fmadd_pd(ys, x, qv[jj]);
                }
            }
            for jj in 0..J {
                _mm256_storeu_pd(p[jj].as_mut_ptr(), pv[jj]);
                _mm256_storeu_pd(q[jj].as_mut_ptr(), qv[jj]);
            }
        }
    }
    if L != crate::cvec::AVX2 {
        for s in 0..b {
            let y: &[f64; W] = a[s * row + o..][..W].try_into().unwrap();
            for jj in 0..J {
                let x: &[f64; W] = bs[jj][s * row + o..][..W].try_into().unwrap();
                for e in 0..W {
                    p[jj][e] += y[e] * x[e];
                    q[jj][e] += y[e ^ 1] * x[e];
                }
            }
        }
    }
    let mut out = [[c64::ZERO; STRIP]; J];
    for jj in 0..J {
        for dl in 0..STRIP {
            out[jj][dl] = c64::new(
                p[jj][2 * dl] + p[jj][2 * dl + 1],
                q[jj][2 * dl] - q[jj][2 * dl + 1],
            );
        }
    }
    out
}

/// `Σ_s |a_s|²` for one strip of lines.
#[inline(always)]
fn strip_norm<const L: u8>(a: &[f64], b: usize, row: usize, o: usize) -> [f64; STRIP] {
    let mut p = [0.0f64; W];
    for s in 0..b {
        let y: &[f64; W] = a[s * row + o..][..W].try_into().unwrap();
        for e in 0..W {
            if L == crate::cvec::AVX2 {
                p[e] = y[e].mul_add(y[e], p[e]);
            } else {
                p[e] += y[e] * y[e];
            }
        }
    }
    std::array::from_fn(|dl| p[2 * dl] + p[2 * dl + 1])
}

/// Lines per tile of the products kernels: the tile's rows of a response
/// pair and of the references stay in L2.
const TILE_LINES: usize = 64;

/// Channel `u`'s `len` values of the block `m` (channels one after another).
#[inline(always)]
fn ch(m: &[f64], u: usize, len: usize) -> &[f64] {
    &m[u * len..][..len]
}

/// The block's channels `a` (`na` of them) against `b_ch` (`nb`), over
/// the lines `l0 .. l1` in tiles whose rows stay in L2: `emit(l, i, j0, v)`
/// with `v[k] = Σ_s a_is conj(b_js)`, `j = j0 + k`, for `j ≥ i` (`upper`) or
/// every `j` (a run of up to [`J`] channels at a time);
/// `norm(l, i, Σ_s |a_is|²)` when given. Every sum runs over the segments
/// in order, whatever the caller's tiling or thread: the results depend on
/// neither.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn cross<const L: u8, E: FnMut(usize, usize, usize, &[c64]), N: FnMut(usize, usize, f64)>(
    a: &[f64],
    na: usize,
    bm: &[f64],
    nb: usize,
    b: usize,
    n_lines: usize,
    (l0, l1): (usize, usize),
    upper: bool,
    emit: &mut E,
    mut norm: Option<&mut N>,
) {
    let row = 2 * padded(n_lines);
    for t0 in (l0..l1).step_by(TILE_LINES) {
        let t1 = (t0 + TILE_LINES).min(l1);
        for i in 0..na {
            let ai = ch(a, i, b * row);
            if let Some(norm) = norm.as_mut() {
                for l in (t0..t1).step_by(STRIP) {
                    let v = strip_norm::<L>(ai, b, row, 2 * l);
                    for (dl, v) in v.iter().enumerate().take(n_lines - l) {
                        norm(l + dl, i, *v);
                    }
                }
            }
            for j0 in (if upper { i } else { 0 }..nb).step_by(J) {
                let bs: [&[f64]; J] =
                    std::array::from_fn(|jj| ch(bm, (j0 + jj).min(nb - 1), b * row));
                let nj = J.min(nb - j0);
                for l in (t0..t1).step_by(STRIP) {
                    let v = strip::<L>(ai, &bs, b, row, 2 * l);
                    for dl in 0..STRIP.min(n_lines - l) {
                        let run: [c64; J] = v.map(|per_line| per_line[dl]);
                        emit(l + dl, i, j0, &run[..nj]);
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
fn cross_avx2<E: FnMut(usize, usize, usize, &[c64]), N: FnMut(usize, usize, f64)>(
    a: &[f64],
    na: usize,
    bm: &[f64],
    nb: usize,
    b: usize,
    n_lines: usize,
    lines: (usize, usize),
    upper: bool,
    emit: &mut E,
    norm: Option<&mut N>,
) {
    cross::<{ crate::cvec::AVX2 }, E, N>(a, na, bm, nb, b, n_lines, lines, upper, emit, norm)
}

/// [`cross`] at the machine's level.
#[allow(clippy::too_many_arguments)]
fn cross_at<E: FnMut(usize, usize, usize, &[c64]), N: FnMut(usize, usize, f64)>(
    a: &[f64],
    na: usize,
    bm: &[f64],
    nb: usize,
    b: usize,
    n_lines: usize,
    lines: (usize, usize),
    upper: bool,
    emit: &mut E,
    norm: Option<&mut N>,
) {
    #[cfg(target_arch = "x86_64")]
    match products_level() {
        // SAFETY: the CPU has AVX-512F, AVX2 and FMA.
        AVX512 => {
            return unsafe { cross_avx512(a, na, bm, nb, b, n_lines, lines, upper, emit, norm) }
        }
        // SAFETY: the CPU has AVX2 and FMA.
        crate::cvec::AVX2 => {
            return unsafe { cross_avx2(a, na, bm, nb, b, n_lines, lines, upper, emit, norm) }
        }
        _ => {}
    }
    cross::<{ crate::cvec::PORTABLE }, E, N>(a, na, bm, nb, b, n_lines, lines, upper, emit, norm)
}

/// `Σ_s a_rs conj(b_js)` (and `Σ_s |a_rs|²` when `NORM`) for one strip of
/// [`STRIP512`] lines (f64 offset `o`) of two channels `a` against [`J`]
/// channels `bs`, with AVX-512: the sums `p = a·b_j` and `q = a·swap(b_j)`
/// in 16 registers (each `b_j` load and swap serves both rows; 32 registers
/// hold them), then per line `re = p₀ + p₁`, `im = q₁ − q₀` as in
/// [`strip`] (the same products, the same rounding), transposed in
/// registers so that each line's `J` sums come out contiguous:
/// `out[r][dl][jj]`.
///
/// # Safety
/// The CPU must have AVX-512F (bounds are checked by the slicing).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
#[inline]
unsafe fn strip_avx512<const NORM: bool>(
    a: [&[f64]; 2],
    bs: &[&[f64]; J],
    b: usize,
    row: usize,
    o: usize,
) -> ([[[c64; J]; STRIP512]; 2], [[f64; 2 * STRIP512]; 2]) {
    use std::arch::x86_64::*;
    const W512: usize = 2 * STRIP512;
    const SWAP: i32 = 0b0101_0101;
    let mut out = [[[c64::ZERO; J]; STRIP512]; 2];
    let mut norms = [[0.0f64; W512]; 2];
    // SAFETY: the caller's contract; every load is of W512 f64 inside a row.
    unsafe {
        let z = _mm512_setzero_pd();
        let (mut p, mut q, mut nv) = ([[z; J]; 2], [[z; J]; 2], [z; 2]);
        for s in 0..b {
            let y = [
                _mm512_loadu_pd(a[0][s * row + o..][..W512].as_ptr()),
                _mm512_loadu_pd(a[1][s * row + o..][..W512].as_ptr()),
            ];
            for jj in 0..J {
                let x = _mm512_loadu_pd(bs[jj][s * row + o..][..W512].as_ptr());
                let xs = _mm512_permute_pd::<SWAP>(x);
                for r in 0..2 {
                    p[r][jj] = _mm512_fmadd_pd(y[r], x, p[r][jj]);
                    q[r][jj] = _mm512_fmadd_pd(y[r], xs, q[r][jj]);
                }
            }
            if NORM {
                for r in 0..2 {
                    nv[r] = _mm512_fmadd_pd(y[r], y[r], nv[r]);
                }
            }
        }
        for r in 0..2 {
            // per line (re, im) of Σ a conj(b_j): lanes (p₀ + p₁, q₁ − q₀)
            // (no closure here: it would not inherit the target features)
            let mut v = [z; J];
            for jj in 0..J {
                let re = _mm512_add_pd(p[r][jj], _mm512_permute_pd::<SWAP>(p[r][jj]));
                let im = _mm512_sub_pd(q[r][jj], _mm512_permute_pd::<SWAP>(q[r][jj]));
                v[jj] = _mm512_mask_blend_pd(0b1010_1010, re, im);
            }
            // the 4 x 4 transpose of complex (128-bit) entries: lines x channels
            let t0 = _mm512_shuffle_f64x2::<0b0100_0100>(v[0], v[1]);
            let t1 = _mm512_shuffle_f64x2::<0b1110_1110>(v[0], v[1]);
            let t2 = _mm512_shuffle_f64x2::<0b0100_0100>(v[2], v[3]);
            let t3 = _mm512_shuffle_f64x2::<0b1110_1110>(v[2], v[3]);
            let lines = [
                _mm512_shuffle_f64x2::<0b1000_1000>(t0, t2),
                _mm512_shuffle_f64x2::<0b1101_1101>(t0, t2),
                _mm512_shuffle_f64x2::<0b1000_1000>(t1, t3),
                _mm512_shuffle_f64x2::<0b1101_1101>(t1, t3),
            ];
            for (dl, v) in lines.iter().enumerate() {
                // a c64 is two f64 (re, im), repr(C): J of them are W512 f64
                _mm512_storeu_pd(out[r][dl].as_mut_ptr().cast::<f64>(), *v);
            }
            if NORM {
                _mm512_storeu_pd(norms[r].as_mut_ptr(), nv[r]);
            }
        }
    }
    (out, norms)
}

/// [`cross`] with AVX-512: two channels of `a` at a time against a run of
/// [`J`] of `b_ch` ([`strip_avx512`]), the norms in the same pass as the
/// first run. The same sums, in the same order, as [`cross`] at the AVX2
/// level: the results are bit for bit the same.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx512f,avx2,fma")]
fn cross_avx512<E: FnMut(usize, usize, usize, &[c64]), N: FnMut(usize, usize, f64)>(
    a: &[f64],
    na: usize,
    bm: &[f64],
    nb: usize,
    b: usize,
    n_lines: usize,
    (l0, l1): (usize, usize),
    upper: bool,
    emit: &mut E,
    mut norm: Option<&mut N>,
) {
    let row = 2 * padded(n_lines);
    // a cache line of each row two strips ahead: measured at 40 segments,
    // one thread, 0.41 s a call (median of 12) against 0.52 s without, and
    // against 0.53 s for the AVX2 kernel (4 and 16 lines: 0.43 and 0.42 s)
    const PREFETCH_LINES: usize = 8;
    for t0 in (l0..l1).step_by(TILE_LINES) {
        let t1 = (t0 + TILE_LINES).min(l1);
        for i in (0..na).step_by(2) {
            // an odd last channel runs as a pair with itself, emitted once
            let rows = [i, (i + 1).min(na - 1)];
            let n_rows = if i + 1 < na { 2 } else { 1 };
            let ai = [ch(a, rows[0], b * row), ch(a, rows[1], b * row)];
            let js = if upper { i } else { 0 };
            if js >= nb {
                if let Some(norm) = norm.as_mut() {
                    for &r in &rows[..n_rows] {
                        for l in (t0..t1).step_by(STRIP) {
                            let v = strip_norm::<{ crate::cvec::AVX2 }>(
                                ch(a, r, b * row),
                                b,
                                row,
                                2 * l,
                            );
                            for (dl, v) in v.iter().enumerate().take(n_lines - l) {
                                norm(l + dl, r, *v);
                            }
                        }
                    }
                }
                continue;
            }
            for j0 in (js..nb).step_by(J) {
                let bs: [&[f64]; J] =
                    std::array::from_fn(|jj| ch(bm, (j0 + jj).min(nb - 1), b * row));
                let nj = J.min(nb - j0);
                let with_norm = j0 == js && norm.is_some();
                for l in (t0..t1).step_by(STRIP512) {
                    // the pair's rows PREFETCH_LINES ahead: 2·b streams of
                    // 64-KB stride are more than the hardware prefetcher follows
                    if 2 * (l + PREFETCH_LINES + STRIP512) <= row {
                        for a in ai {
                            for s in 0..b {
                                let at = &a[s * row + 2 * (l + PREFETCH_LINES)];
                                // a hint only: it reads nothing
                                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                                    (at as *const f64).cast::<i8>(),
                                );
                            }
                        }
                    }
                    // SAFETY: the CPU has AVX-512F (this function's features).
                    let (v, n) = unsafe {
                        if with_norm {
                            strip_avx512::<true>(ai, &bs, b, row, 2 * l)
                        } else {
                            strip_avx512::<false>(ai, &bs, b, row, 2 * l)
                        }
                    };
                    for r in 0..n_rows {
                        // upper: the second row's run starts on the diagonal
                        let k0 = if upper { rows[r] - j0.min(rows[r]) } else { 0 }.min(nj);
                        if k0 < nj {
                            for (dl, run) in v[r].iter().enumerate().take(n_lines - l) {
                                emit(l + dl, rows[r], j0 + k0, &run[k0..nj]);
                            }
                        }
                        if with_norm {
                            let norm = norm.as_mut().expect("with_norm");
                            for dl in 0..STRIP512.min(n_lines - l) {
                                norm(l + dl, rows[r], n[r][2 * dl] + n[r][2 * dl + 1]);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The f64 view of interleaved complex values.
fn reals(z: &[c64]) -> &[f64] {
    // SAFETY: a `c64` is two `f64` (re, im), `repr(C)`.
    unsafe { std::slice::from_raw_parts(z.as_ptr().cast::<f64>(), 2 * z.len()) }
}

/// Add a block's products, straight from the channel-major spectra that
/// [`Prep::transform`] wrote ([`cross`]: vectorised over lines, no
/// transpose): `G_xx += X Xᴴ` (when asked), `G_yx[rows] += Y Xᴴ`,
/// `G_yy[rows] += Σ_s |Y|²` and the upper triangle of `G_yy_full += Y Yᴴ`;
/// in parallel over runs of lines when asked.
fn products(out: &Out, blk: Block<'_>, parallel: bool) {
    let Block {
        x,
        y,
        b,
        nr,
        ny,
        n_lines,
        ..
    } = blk;
    let (i0, g) = (blk.rows.start, blk.rows.len());
    let (x, y) = (reals(x), reals(y));
    // SAFETY (every write below): line l's G_xx belongs to this call alone,
    // and its rows `rows` of G_yx, G_yy (and, the full CSD taking every
    // response in one group, its G_yy_full) too; a parallel call gives each
    // task its own lines.
    let run = |l0: usize, l1: usize| {
        if blk.with_gxx && nr > 0 {
            let mut emit = |l: usize, j: usize, k: usize, v: &[c64]| {
                let d = unsafe { out.gxx.slice((l * nr + j) * nr + k, v.len()) };
                d.iter_mut().zip(v).for_each(|(d, v)| *d += v);
            };
            cross_at(
                x,
                nr,
                x,
                nr,
                b,
                n_lines,
                (l0, l1),
                false,
                &mut emit,
                None::<&mut fn(usize, usize, f64)>,
            );
        }
        if g == 0 {
            return;
        }
        let mut norm =
            |l: usize, i: usize, v: f64| unsafe { out.gyy.slice(l * ny + i0 + i, 1)[0] += v };
        if nr > 0 {
            let mut emit = |l: usize, i: usize, j: usize, v: &[c64]| {
                let d = unsafe { out.gyx.slice((l * ny + i0 + i) * nr + j, v.len()) };
                d.iter_mut().zip(v).for_each(|(d, v)| *d += v);
            };
            cross_at(
                y,
                g,
                x,
                nr,
                b,
                n_lines,
                (l0, l1),
                false,
                &mut emit,
                Some(&mut norm),
            );
        }
        match &out.full {
            Some(f) => {
                debug_assert!(i0 == 0 && g == ny);
                let mut emit = |l: usize, i: usize, k: usize, v: &[c64]| {
                    let d = unsafe { f.slice((l * ny + i) * ny + k, v.len()) };
                    d.iter_mut().zip(v).for_each(|(d, v)| *d += v);
                };
                let norm = (nr == 0).then_some(&mut norm);
                cross_at(y, g, y, g, b, n_lines, (l0, l1), true, &mut emit, norm);
            }
            None if nr == 0 => {
                let mut none = |_: usize, _: usize, _: usize, _: &[c64]| {};
                cross_at(
                    y,
                    g,
                    y,
                    0,
                    b,
                    n_lines,
                    (l0, l1),
                    false,
                    &mut none,
                    Some(&mut norm),
                );
            }
            None => {}
        }
    };
    if parallel {
        let runs = n_lines.div_ceil(LINES_PER_TASK);
        (0..runs)
            .into_par_iter()
            .for_each(|r| run(r * LINES_PER_TASK, ((r + 1) * LINES_PER_TASK).min(n_lines)));
    } else {
        run(0, n_lines);
    }
}

/// Welch estimates of `G_xx`, `G_yx`, `G_yy` (and the full response CSD) of
/// the channels `references` (x) and `responses` (y) of `data`, over
/// `threads` workers: a [`WelchAccumulator`] given the whole record.
///
/// Errors name the argument: `nperseg` longer than the record, `noverlap`
/// not below `nperseg`, a channel index out of range, a window of the wrong
/// length, and the first NaN/Inf sample (by channel, then sample) that a
/// segment reads.
pub fn welch<T: Sample>(
    data: Channels<'_, T>,
    references: &[usize],
    responses: &[usize],
    params: &WelchParams,
    threads: usize,
) -> Result<Spectra> {
    params.validate(data.n_samples)?;
    let mut acc = WelchAccumulator::new(params, data.n_channels, references, responses)?;
    acc.add(data, 0, threads)?;
    acc.finish()
}

/// Fill the lower triangle of each `(n, n)` matrix with the conjugate of
/// the upper one (a Hermitian CSD accumulated on its upper triangle).
fn mirror_lower(g: &mut [c64], n: usize) {
    if n == 0 {
        return;
    }
    for m in g.chunks_exact_mut(n * n) {
        for i in 0..n {
            for k in 0..i {
                m[i * n + k] = m[k * n + i].conj();
            }
        }
    }
}

/// The first NaN/Inf sample of the first `used` samples of `channels`
/// (sorted), by channel, then sample; sample indices counted from
/// `first_sample` (the chunk's place in the record).
fn first_non_finite<T: Sample>(
    data: &Channels<'_, T>,
    channels: &[usize],
    used: usize,
    first_sample: usize,
) -> FbsError {
    for &c in channels {
        if let Some(t) = (0..used).find(|&t| !data.get(c, t).is_finite()) {
            return FbsError::non_finite(
                "x",
                format!(
                    "is not finite ({}) at channel {c}, sample {} (the first such sample of the \
                     channels used)",
                    data.get(c, t),
                    first_sample + t
                ),
                None,
            );
        }
    }
    unreachable!("a segment saw a non-finite sample")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic pseudo-random sequence (no dependency).
    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    /// The naive DFT estimate, straight from the definition.
    fn naive_csd(u: &[f64], v: &[f64], p: &WelchParams) -> Vec<c64> {
        let n = p.nperseg;
        let step = n - p.noverlap;
        let k = p.n_segments(u.len());
        let w = p.window.sampled(n, p.fs).unwrap();
        let nl = n / 2 + 1;
        let prep = |x: &[f64]| -> Vec<f64> {
            let m = x.iter().sum::<f64>() / n as f64;
            let tm = (n as f64 - 1.0) / 2.0;
            let slope = x
                .iter()
                .enumerate()
                .map(|(t, v)| (t as f64 - tm) * (v - m))
                .sum::<f64>()
                / (0..n).map(|t| (t as f64 - tm).powi(2)).sum::<f64>();
            x.iter()
                .enumerate()
                .map(|(t, v)| {
                    let d = match p.detrend {
                        Detrend::None => *v,
                        Detrend::Constant => v - m,
                        Detrend::Linear => v - m - slope * (t as f64 - tm),
                    };
                    d * w[t]
                })
                .collect()
        };
        let dft = |x: &[f64], f: usize| -> c64 {
            x.iter()
                .enumerate()
                .map(|(t, v)| {
                    let a = -2.0 * std::f64::consts::PI * (f * t) as f64 / n as f64;
                    c64::new(v * a.cos(), v * a.sin())
                })
                .fold(c64::ZERO, |a, b| a + b)
        };
        let scale = match p.scaling {
            Scaling::Density => 1.0 / (p.fs * w.iter().map(|x| x * x).sum::<f64>()),
            Scaling::Spectrum => 1.0 / w.iter().sum::<f64>().powi(2),
        };
        (0..nl)
            .map(|f| {
                let mut acc = c64::ZERO;
                for s in 0..k {
                    let a = prep(&u[s * step..s * step + n]);
                    let b = prep(&v[s * step..s * step + n]);
                    acc += dft(&a, f).conj() * dft(&b, f);
                }
                let c = if f == 0 || (n.is_multiple_of(2) && f == nl - 1) {
                    1.0
                } else {
                    2.0
                };
                acc * (c * scale / k as f64)
            })
            .collect()
    }

    fn close(a: c64, b: c64, scale: f64) -> bool {
        (a - b).norm() <= 1e-12 * scale
    }

    #[test]
    fn equals_the_naive_dft_for_every_setting() {
        let ns = 200;
        let x: Vec<f64> = [noise(ns, 1), noise(ns, 2), noise(ns, 3)].concat();
        let data = Channels::from_slice(&x, 3, ns);
        let ch = |c: usize| &x[c * ns..(c + 1) * ns];
        for window in [
            Window::Boxcar,
            Window::Hann,
            Window::Hamming,
            Window::BlackmanHarris,
            Window::Flattop,
        ] {
            for detrend in [Detrend::None, Detrend::Constant, Detrend::Linear] {
                for scaling in [Scaling::Density, Scaling::Spectrum] {
                    for (nperseg, noverlap) in [(32, 16), (33, 10), (200, 0)] {
                        let p = WelchParams {
                            fs: 50.0,
                            window: window.clone(),
                            nperseg,
                            noverlap,
                            detrend,
                            scaling,
                            full_csd: true,
                        };
                        for threads in [1, 3] {
                            let s = welch(data, &[0, 1], &[2, 0], &p, threads).unwrap();
                            let nl = s.n_lines;
                            assert_eq!(s.n_averages, p.n_segments(ns));
                            let x01 = naive_csd(ch(1), ch(0), &p); // G_xx[0, 1] = csd(x1, x0)
                            let y2x0 = naive_csd(ch(0), ch(2), &p); // G_yx[0, 0] = csd(x0, y2)
                            let y2 = naive_csd(ch(2), ch(2), &p);
                            let y02 = naive_csd(ch(2), ch(0), &p); // full[1, 0] = csd(y2, y0)
                            let top = y2.iter().map(|z| z.norm()).fold(1.0f64, f64::max);
                            for l in 0..nl {
                                assert!(close(s.gxx[l * 4 + 1], x01[l], top), "{p:?} {l}");
                                assert!(close(s.gyx[l * 4], y2x0[l], top), "{p:?} {l}");
                                assert!((s.gyy[l * 2] - y2[l].re).abs() <= 1e-12 * top);
                                let full = s.gyy_full.as_ref().unwrap();
                                assert!(close(full[l * 4 + 2], y02[l], top), "{p:?} {l}");
                                // a channel that is reference and response: G_yx[1, 0] = G_xx[0, 0]
                                assert!(close(s.gyx[l * 4 + 2], s.gxx[l * 4], top));
                            }
                        }
                    }
                }
            }
        }
    }

    fn params(nperseg: usize, noverlap: usize, full_csd: bool) -> WelchParams {
        WelchParams {
            fs: 10.0,
            window: Window::Hann,
            nperseg,
            noverlap,
            detrend: Detrend::Linear,
            scaling: Scaling::Density,
            full_csd,
        }
    }

    #[test]
    fn chunks_at_segment_starts_give_the_whole_record() {
        let (nc, ns) = (4, 1000);
        let x = noise(nc * ns, 11);
        let p = params(64, 24, true);
        let step = 40;
        let whole = welch(Channels::from_slice(&x, nc, ns), &[0, 3], &[1, 2, 3], &p, 2).unwrap();
        let k = p.n_segments(ns);
        let mut acc = WelchAccumulator::new(&p, nc, &[0, 3], &[1, 2, 3]).unwrap();
        // chunks of 5, 1 and the rest of the segments; each overlaps the next
        for (k0, k1) in [(0, 5), (5, 6), (6, k)] {
            let (t0, t1) = (k0 * step, (k1 - 1) * step + 64);
            let chunk: Vec<f64> = (0..nc)
                .flat_map(|c| x[c * ns + t0..c * ns + t1].to_vec())
                .collect();
            let added = acc
                .add(Channels::from_slice(&chunk, nc, t1 - t0), t0, 1)
                .unwrap();
            assert_eq!(added, k1 - k0);
        }
        let parts = acc.finish().unwrap();
        assert_eq!(parts.n_averages, whole.n_averages);
        let top = whole.gyy.iter().fold(0.0f64, |a, b| a.max(*b));
        for (a, b) in parts.gyx.iter().zip(&whole.gyx) {
            assert!(close(*a, *b, top));
        }
        for (a, b) in parts
            .gyy_full
            .unwrap()
            .iter()
            .zip(whole.gyy_full.as_ref().unwrap())
        {
            assert!(close(*a, *b, top));
        }
        for (a, b) in parts.gyy.iter().zip(&whole.gyy) {
            assert!((a - b).abs() <= 1e-12 * top);
        }
    }

    #[test]
    fn response_groups_and_threads_do_not_change_the_sums() {
        // 20 responses of 4097 lines in blocks of 16 segments: more than
        // GROUP_BYTES, so the responses go in two groups
        let (n, nc) = (8192, 21);
        let ns = 4096 * 17;
        let x: Vec<f32> = noise(nc * ns, 5).iter().map(|v| *v as f32).collect();
        let data = Channels::from_slice(&x, nc, ns);
        let p = params(n, n / 2, false);
        let resp: Vec<usize> = (1..nc).collect();
        let all = welch(data, &[0], &resp, &p, 1).unwrap();
        assert!(resp.len() * 16 * (n / 2 + 1) * 16 > GROUP_BYTES);
        assert_eq!(all.n_averages, 16);
        let nl = all.n_lines;
        for (i, &c) in resp.iter().enumerate().step_by(7) {
            let one = welch(data, &[0], &[c], &p, 1).unwrap();
            for l in 0..nl {
                assert!(close(
                    one.gyx[l],
                    all.gyx[l * resp.len() + i],
                    one.gyy[l].max(1e-300)
                ));
                assert_eq!(one.gyy[l], all.gyy[l * resp.len() + i]);
            }
        }
        // the thread count changes nothing, not even the rounding
        let three = welch(data, &[0], &resp, &p, 3).unwrap();
        assert_eq!(three.gyx, all.gyx);
        assert_eq!(three.gyy, all.gyy);
        assert_eq!(three.gxx, all.gxx);
    }

    /// One kernel level's sums `(pairs, norms)` of `a` (`na` channels)
    /// against `m` (`nb`), `v[(l·na + i)·nb + j]`, `n[l·na + i]`.
    #[allow(clippy::type_complexity)]
    fn kernel_sums(
        level: u8,
        (a, na): (&[c64], usize),
        (m, nb): (&[c64], usize),
        (b, nl): (usize, usize),
        upper: bool,
    ) -> (Vec<c64>, Vec<f64>) {
        let (mut v, mut n) = (vec![c64::ZERO; nl * na * nb], vec![0.0; nl * na]);
        let mut emit = |l: usize, i: usize, j0: usize, z: &[c64]| {
            for (k, z) in z.iter().enumerate() {
                v[(l * na + i) * nb + j0 + k] += z;
            }
        };
        let mut norm = |l: usize, i: usize, x: f64| n[l * na + i] += x;
        let (a, m) = (reals(a), reals(m));
        let lines = (0, nl);
        match level {
            crate::cvec::PORTABLE => cross::<{ crate::cvec::PORTABLE }, _, _>(
                a,
                na,
                m,
                nb,
                b,
                nl,
                lines,
                upper,
                &mut emit,
                Some(&mut norm),
            ),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: asked for only where the CPU has AVX2 and FMA.
            crate::cvec::AVX2 => unsafe {
                cross_avx2(
                    a,
                    na,
                    m,
                    nb,
                    b,
                    nl,
                    lines,
                    upper,
                    &mut emit,
                    Some(&mut norm),
                )
            },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: asked for only where the CPU has AVX-512F.
            AVX512 => unsafe {
                cross_avx512(
                    a,
                    na,
                    m,
                    nb,
                    b,
                    nl,
                    lines,
                    upper,
                    &mut emit,
                    Some(&mut norm),
                )
            },
            _ => unreachable!(),
        }
        (v, n)
    }

    #[test]
    fn every_kernel_level_gives_the_sums() {
        // 3 (odd: the AVX-512 pairs' tail), 6 (a run of J and a tail) and 0
        // channels, 5 segments, 7 lines (rows padded to 8): every pair and
        // every norm of each level the CPU runs against the sums by
        // definition; AVX2 and AVX-512 are the same sums: bit for bit equal
        let (b, nl) = (5, 7);
        let row = padded(nl);
        assert_eq!(row, 8);
        let spectra = |nc: usize, seed: u64| -> Vec<c64> {
            let v = noise(2 * nc * b * row, seed);
            let mut z: Vec<c64> = v.chunks(2).map(|p| c64::new(p[0], p[1])).collect();
            for r in z.chunks_mut(row) {
                r[nl..].iter_mut().for_each(|x| *x = c64::ZERO); // the padding
            }
            z
        };
        let mut levels = vec![crate::cvec::PORTABLE];
        if crate::cvec::level() == crate::cvec::AVX2 {
            levels.push(crate::cvec::AVX2);
        }
        if products_level() == AVX512 {
            levels.push(AVX512);
        }
        let (a, m6) = (spectra(3, 1), spectra(6, 2));
        for (m, nb, upper) in [
            (&m6, 6, false),
            (&a, 3, true),
            (&m6, 0, false),
            (&m6, 2, false),
        ] {
            let m = &m[..nb * b * row];
            let mut seen: Vec<(Vec<c64>, Vec<f64>)> = vec![];
            for &level in &levels {
                let (v, n) = kernel_sums(level, (&a, 3), (m, nb), (b, nl), upper);
                for l in 0..nl {
                    for i in 0..3 {
                        let yi = |s: usize| a[(i * b + s) * row + l];
                        let nrm: f64 = (0..b).map(|s| yi(s).norm_sqr()).sum();
                        assert!((n[l * 3 + i] - nrm).abs() <= 1e-14 * nrm, "{level} {l} {i}");
                        for j in 0..nb {
                            let got = v[(l * 3 + i) * nb + j];
                            if upper && j < i {
                                assert_eq!(got, c64::ZERO, "{level}: lower triangle {l} {i} {j}");
                                continue;
                            }
                            let want: c64 = (0..b)
                                .map(|s| yi(s) * m[(j * b + s) * row + l].conj())
                                .fold(c64::ZERO, |x, y| x + y);
                            assert!(
                                (got - want).norm() <= 1e-14 * nrm.max(1.0),
                                "{level} {nb} {upper}: {l} {i} {j}"
                            );
                        }
                    }
                }
                seen.push((v, n));
            }
            if seen.len() == 3 {
                assert_eq!(
                    seen[1], seen[2],
                    "AVX2 and AVX-512, nb = {nb}, upper = {upper}"
                );
            }
        }
    }

    #[test]
    fn a_failed_chunk_spends_the_accumulator() {
        let mut x = noise(200, 2);
        x[100 + 30] = f64::NAN;
        let p = params(20, 10, false);
        let mut acc = WelchAccumulator::new(&p, 2, &[0], &[1]).unwrap();
        let e = acc
            .add(Channels::from_slice(&x, 2, 100), 500, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("channel 1, sample 530"), "{e}");
        let e = acc
            .add(Channels::from_slice(&noise(200, 3), 2, 100), 0, 1)
            .unwrap_err();
        assert!(e.to_string().contains("earlier chunk failed"));
        assert!(acc.finish().is_err());
        let empty = WelchAccumulator::new(&p, 2, &[0], &[1]).unwrap();
        assert!(empty
            .finish()
            .unwrap_err()
            .to_string()
            .starts_with("nperseg"));
    }

    #[test]
    fn strided_f32_reads_like_contiguous_f64() {
        let ns = 100;
        let a: Vec<f32> = noise(2 * ns, 7).iter().map(|v| *v as f32).collect();
        // (2, ns) read as its transpose's view: sample stride 2
        let inter: Vec<f32> = (0..ns).flat_map(|t| [a[t], a[ns + t]]).collect();
        let view = unsafe { Channels::from_raw_parts(inter.as_ptr(), [2, ns], [1, 2]) };
        let wide: Vec<f64> = a.iter().map(|v| *v as f64).collect();
        let p = WelchParams {
            fs: 1.0,
            window: Window::Hann,
            nperseg: 20,
            noverlap: 10,
            detrend: Detrend::Linear,
            scaling: Scaling::Spectrum,
            full_csd: false,
        };
        let s = welch(view, &[0], &[1], &p, 2).unwrap();
        let t = welch(Channels::from_slice(&wide, 2, ns), &[0], &[1], &p, 1).unwrap();
        for (u, v) in s.gyx.iter().zip(&t.gyx) {
            assert!((u - v).norm() < 1e-14);
        }
    }

    #[test]
    fn bad_input_names_the_argument() {
        let mut x = noise(100, 3);
        let p = |nperseg, noverlap| WelchParams {
            fs: 1.0,
            window: Window::Hann,
            nperseg,
            noverlap,
            detrend: Detrend::Constant,
            scaling: Scaling::Density,
            full_csd: false,
        };
        let d = Channels::from_slice(&x, 2, 50);
        let msg = |r: Result<Spectra>| r.unwrap_err().to_string();
        assert!(msg(welch(d, &[0], &[1], &p(51, 0), 1)).starts_with("nperseg"));
        assert!(msg(welch(d, &[0], &[1], &p(10, 10), 1)).starts_with("noverlap"));
        assert!(msg(welch(d, &[2], &[1], &p(10, 5), 1)).starts_with("references"));
        x[50 + 17] = f64::NAN;
        x[50 + 40] = f64::INFINITY;
        let d = Channels::from_slice(&x, 2, 50);
        let m = msg(welch(d, &[0], &[1], &p(10, 5), 2));
        assert!(m.contains("channel 1, sample 17"), "{m}");
    }
}
