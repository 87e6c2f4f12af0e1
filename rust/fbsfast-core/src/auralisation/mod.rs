//! Time-domain synthesis of responses and path contributions (issue 34): the
//! way back from spectra to signals an engineer can listen to.
//!
//! A path `p` takes the force time history `f_q(t)` of its input `q = q(p)`
//! to its target `t = t(p)` through the impulse response `h_p` of length `L`
//! (the FRF `H_tq` made an impulse response on the Python side, where the
//! causality and leakage handling is chosen). Its share of the target's
//! response is the discrete convolution
//!
//! ```text
//! y_p[n] = Σ_{k=0}^{L-1} h_p[k] · f_q[n − k]          (f_q[n] = 0 for n < 0)
//! y_t[n] = Σ_{p : t(p) = t} y_p[n]                      (the total: the sum of its paths)
//! ```
//!
//! computed by overlap-add block convolution (Oppenheim & Schafer,
//! *Discrete-Time Signal Processing*, 3rd ed., §8.7.3): the input is cut
//! into hops of `B = N − L + 1` samples; each hop is zero-padded to the FFT
//! length `N`, transformed once per input (shared by every path leaving
//! it), multiplied by the path's `rfft(h_p, N)` and transformed back; the
//! `N` samples of the linear convolution of the hop are added at its
//! position, the last `L − 1` carried to the next hop as the path's tail.
//! Because the tails are state, a signal may be fed in chunks of any length
//! (streaming: memory is the outputs of the chunk, the tails and one
//! spectrum per input).
//!
//! The inputs of a hop are transformed in parallel (rayon over inputs), then
//! the paths (rayon over paths); each path is computed by the same
//! sequential code whatever the thread count, and the total is the sum of
//! its paths in path order, so the results do not depend on the threads.
//!
//! The convolver is generic over its precision ([`Real`]: `f64`, or `f32`
//! with half the output bytes and twice the FFT's SIMD lanes); the filter
//! spectra are computed in `f64` and rounded once, so an `f32` path's
//! error is the FFT's rounding in `f32`, about `4e-7` of its peak on case
//! 21 (`N = 32768`).

mod convolve;

pub use convolve::{fft_len_auto, Convolver, Real, Rows};
