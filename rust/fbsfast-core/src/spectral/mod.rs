//! Spectral estimation from time histories: Welch-averaged auto and cross
//! spectra, the first step from a measurement to FRFs (issue 32).
//!
//! A record of `n` samples per channel is cut into `K = ⌊(n − noverlap) / step⌋`
//! segments of `nperseg` samples, `step = nperseg − noverlap` (samples past the
//! last whole segment are not used, as scipy does). Each segment of each
//! channel is detrended (none, its mean, or its least-squares line), multiplied
//! by the window `w` and transformed once with a real FFT, `X_k(f)`. The
//! one-sided estimates are
//!
//! ```text
//! G_uv(f) = c(f) · s · (1/K) Σ_k conj(U_k(f)) · V_k(f)
//! s = 1 / (fs Σ w²)   (scaling "density", units²/Hz)
//! s = 1 / (Σ w)²      (scaling "spectrum", units²)
//! c = 2 on every line but DC and, for even nperseg, Nyquist; 1 there
//! ```
//!
//! which is `scipy.signal.csd(u, v, …, average="mean")` (`conj` on the first
//! argument). From it the matrices of a MIMO measurement with references `x`
//! (inputs) and responses `y`, all per line and all from the same pass:
//!
//! - `G_xx[j, l] = csd(x_l, x_j) = E[X_j conj(X_l)]`: `G_xx = E[x xᴴ]`, Hermitian;
//! - `G_yx[i, j] = csd(x_j, y_i) = E[Y_i conj(X_j)]`: `G_yx = E[y xᴴ]`, so that
//!   `y = H x` gives `G_yx = H G_xx` (H1 = `G_yx G_xx⁻¹`);
//! - `G_yy[i] = csd(y_i, y_i)`, real, and on request the full
//!   `G_yy[i, k] = E[Y_i conj(Y_k)]` (an operating CSD, `S = y yᴴ`).
//!
//! The segments go in blocks of up to 16; per block, each segment of each
//! channel is transformed once, the responses in cache-sized groups, one
//! worker per group, and the products `G_xx += X Xᴴ`, `G_yx += Y Xᴴ`,
//! `Σ|Y|²` and the upper triangle of `Y Yᴴ` are read straight from the
//! transforms' channel-major output, vectorised over lines (AVX-512 where the
//! CPU has it, two responses a pass; else AVX2 + FMA, else a portable loop:
//! the same sums, no transpose to line-major).
//! Every sum is added in segment order whatever the thread count, so a
//! result does not depend on it. A
//! [`WelchAccumulator`] keeps the unscaled sums across chunks of a record
//! (a file read piecewise) and scales them once.

mod welch;
mod window;

pub use welch::{
    welch, Channels, Detrend, Sample, Scaling, Spectra, WelchAccumulator, WelchParams,
};
pub use window::{Decay, Span, Window};
