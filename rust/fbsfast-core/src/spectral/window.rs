//! Data windows of the Welch segments, as `scipy.signal.get_window(name, n)`
//! builds them: the periodic form (`fftbins=True`, the one
//! `scipy.signal.csd` uses), i.e. the symmetric window of length `n + 1`
//! without its last point.
//!
//! Every window but the rectangular one is a generalised cosine window
//! `w_i = Σ_k a_k cos(k φ_i)`, `φ_i = −π + 2π i / n`, `i = 0 … n − 1`
//! (scipy's `general_cosine` on `linspace(−π, π, n + 1)`), with
//!
//! | window            | `a_k`                                                      |
//! |-------------------|------------------------------------------------------------|
//! | Hann              | 0.5, 0.5                                                   |
//! | Hamming           | 0.54, 0.46                                                 |
//! | Blackman–Harris   | 0.35875, 0.48829, 0.14128, 0.01168 (4-term, −92 dB)        |
//! | flat-top          | 0.21557895, 0.41663158, 0.277263158, 0.083578947, 0.006947368 |
//!
//! The two windows of impact testing are not cosine windows:
//!
//! - **force** (`Force { width, taper }`): `w_i = 1` for `i < W`, then a
//!   half-cosine taper of `T` samples, `w_{W+k} = ½ (1 + cos(π (k + 1) / (T + 1)))`,
//!   `k = 0 … T − 1`, then `w_i = 0` up to `n − 1`; `W` and `T` are given in
//!   samples or as fractions of the segment (`round(fraction · n)`), with
//!   `W ≥ 1` and `W + T ≤ n`. It keeps the hammer pulse (and the pre-trigger)
//!   and zeroes the noise of the force channel after it.
//! - **exponential** (`Exponential(decay)`): `w_i = exp(−t_i / τ)`, `t_i = i / fs`,
//!   with `τ` in seconds (`Decay::Tau`) or from the value `e` the window has
//!   at the last sample, `w_{n−1} = e` (`Decay::End`, e.g. 0.01 — how
//!   acquisition software writes it): `τ = (n − 1) / (fs · ln(1/e))`. Every
//!   mode's impulse response `e^{λ t}` becomes `e^{(λ − 1/τ) t}`: the window
//!   adds `σ = 1/τ` to every pole's decay rate, i.e. `1/(τ ω)` to the damping
//!   ratio `σ/ω` of a mode at `ω = 2πf` (see [`Decay::tau`]).

use crate::error::{FbsError, Result};

/// A length of the force window: samples, or a fraction of the segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Span {
    Samples(usize),
    /// `round(fraction · n)` samples, `0 ≤ fraction ≤ 1`.
    Fraction(f64),
}

impl Span {
    fn samples(self, n: usize, name: &str) -> Result<usize> {
        match self {
            Span::Samples(k) => Ok(k),
            Span::Fraction(f) if f.is_finite() && (0.0..=1.0).contains(&f) => {
                Ok((f * n as f64).round() as usize)
            }
            Span::Fraction(f) => Err(FbsError::option(
                name,
                format!("{name} = {f} is not a fraction of the segment in [0, 1]"),
            )),
        }
    }
}

/// The decay of the exponential window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Decay {
    /// The decay constant `τ`, s.
    Tau(f64),
    /// The window's value at the last sample of the segment, `0 < e < 1`.
    End(f64),
}

impl Decay {
    /// The decay constant `τ` (s) on a segment of `n` samples at `fs` Hz;
    /// the damping ratio it adds to a mode at `f` Hz is `1 / (τ · 2π f)`.
    pub fn tau(self, n: usize, fs: f64) -> Result<f64> {
        if !(fs.is_finite() && fs > 0.0) {
            return Err(FbsError::option(
                "fs",
                format!("the exponential window needs a positive sampling rate, got fs = {fs}"),
            ));
        }
        match self {
            Decay::Tau(t) if t.is_finite() && t > 0.0 => Ok(t),
            Decay::Tau(t) => Err(FbsError::option(
                "tau",
                format!("tau = {t} must be a positive decay constant in seconds"),
            )),
            Decay::End(e) if e.is_finite() && e > 0.0 && e < 1.0 => {
                if n < 2 {
                    return Err(FbsError::option(
                        "end",
                        format!(
                            "an end value needs a segment of 2 samples or more, nperseg is {n}"
                        ),
                    ));
                }
                Ok((n - 1) as f64 / (fs * (1.0 / e).ln()))
            }
            Decay::End(e) => Err(FbsError::option(
                "end",
                format!("end = {e} must be the window's final value, 0 < end < 1"),
            )),
        }
    }
}

/// A segment window.
#[derive(Clone, Debug, PartialEq)]
pub enum Window {
    /// Rectangular (scipy's `boxcar`): all ones.
    Boxcar,
    Hann,
    Hamming,
    /// 4-term Blackman–Harris (scipy's `blackmanharris`).
    BlackmanHarris,
    /// scipy's `flattop` (amplitude-accurate spectra).
    Flattop,
    /// The caller's own window values, one per segment sample.
    Custom(Vec<f64>),
    /// The force window of impact testing (module docs).
    Force {
        width: Span,
        taper: Span,
    },
    /// The exponential window of impact testing (module docs).
    Exponential(Decay),
}

impl Window {
    /// The window named as `scipy.signal.get_window` names it (`boxcar`,
    /// `rectangular`, `hann`, `hamming`, `blackmanharris`, `flattop`).
    pub fn from_name(name: &str) -> Result<Window> {
        Ok(match name {
            "boxcar" | "rectangular" | "rect" | "ones" => Window::Boxcar,
            "hann" | "hanning" => Window::Hann,
            "hamming" => Window::Hamming,
            "blackmanharris" | "blackman-harris" => Window::BlackmanHarris,
            "flattop" | "flat-top" => Window::Flattop,
            other => {
                return Err(FbsError::option(
                    "window",
                    format!(
                        "unknown window {other:?}; use 'boxcar' (rectangular), 'hann', 'hamming', \
                         'blackmanharris', 'flattop' or an array of nperseg values"
                    ),
                ))
            }
        })
    }

    fn cosine_terms(&self) -> &'static [f64] {
        match self {
            Window::Hann => &[0.5, 0.5],
            Window::Hamming => &[0.54, 0.46],
            Window::BlackmanHarris => &[0.35875, 0.48829, 0.14128, 0.01168],
            Window::Flattop => &[
                0.215_578_95,
                0.416_631_58,
                0.277_263_158,
                0.083_578_947,
                0.006_947_368,
            ],
            Window::Boxcar | Window::Custom(_) | Window::Force { .. } | Window::Exponential(_) => {
                &[]
            }
        }
    }

    /// The `n` window values of a segment sampled at `fs` Hz (only the
    /// exponential window with `τ` in seconds depends on `fs`).
    pub fn sampled(&self, n: usize, fs: f64) -> Result<Vec<f64>> {
        match self {
            Window::Exponential(decay) => {
                let tau = decay.tau(n, fs)?;
                // exp(−i/(τ fs)) in one step per sample would accumulate rounding: one exp each
                let rate = 1.0 / (tau * fs);
                Ok((0..n).map(|i| (-(i as f64) * rate).exp()).collect())
            }
            _ => self.values(n),
        }
    }

    /// The `n` periodic window values (the exponential window only with an
    /// end value: `τ` in seconds needs [`Window::sampled`]).
    pub fn values(&self, n: usize) -> Result<Vec<f64>> {
        match self {
            Window::Force { width, taper } => {
                let w = width.samples(n, "width")?;
                let t = taper.samples(n, "taper")?;
                if w == 0 {
                    return Err(FbsError::option(
                        "width",
                        format!("the force window keeps no sample (width {w} of {n})"),
                    ));
                }
                if w + t > n {
                    return Err(FbsError::option(
                        "width",
                        format!(
                            "the force window (width {w} + taper {t} samples) is longer than the \
                             segment (nperseg = {n})"
                        ),
                    ));
                }
                let mut v = vec![0.0; n];
                v[..w].fill(1.0);
                for k in 0..t {
                    let x = std::f64::consts::PI * (k + 1) as f64 / (t + 1) as f64;
                    v[w + k] = 0.5 * (1.0 + x.cos());
                }
                Ok(v)
            }
            Window::Exponential(Decay::End(_)) => self.sampled(n, 1.0),
            Window::Exponential(Decay::Tau(_)) => Err(FbsError::option(
                "tau",
                "an exponential window with tau in seconds needs the sampling rate (Window::sampled)",
            )),
            Window::Boxcar => Ok(vec![1.0; n]),
            Window::Custom(w) => {
                if w.len() != n {
                    return Err(FbsError::invalid(
                        "window",
                        format!("has {} values but nperseg is {n}", w.len()),
                    ));
                }
                if let Some(i) = w.iter().position(|v| !v.is_finite()) {
                    return Err(FbsError::non_finite(
                        "window",
                        format!("is not finite ({}) at sample {i}", w[i]),
                        None,
                    ));
                }
                if w.iter().all(|v| *v == 0.0) {
                    return Err(FbsError::invalid(
                        "window",
                        "is zero at every sample: the spectra would be 0/0".to_string(),
                    ));
                }
                Ok(w.clone())
            }
            // scipy's length guard: a window of one sample is [1] (the formula gives 0)
            _ if n == 1 => Ok(vec![1.0]),
            _ => {
                let a = self.cosine_terms();
                // scipy: fac = linspace(-pi, pi, n + 1), the last point dropped
                let step = 2.0 * std::f64::consts::PI / n as f64;
                Ok((0..n)
                    .map(|i| {
                        let fac = -std::f64::consts::PI + i as f64 * step;
                        a.iter()
                            .enumerate()
                            .map(|(k, ak)| ak * (k as f64 * fac).cos())
                            .sum()
                    })
                    .collect())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hann_is_the_periodic_raised_cosine() {
        let n = 8;
        let w = Window::Hann.values(n).unwrap();
        for (i, wi) in w.iter().enumerate() {
            let t = 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos();
            assert!((wi - t).abs() < 1e-15, "{i}: {wi} {t}");
        }
        assert!(w[0].abs() < 1e-15 && (w[4] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn one_sample_windows_are_one_and_zero_windows_refused() {
        for name in ["hann", "hamming", "blackmanharris", "flattop", "boxcar"] {
            assert_eq!(
                Window::from_name(name).unwrap().values(1).unwrap(),
                vec![1.0]
            );
        }
        let e = Window::Custom(vec![0.0; 4]).values(4).unwrap_err();
        assert!(e.to_string().contains("zero at every sample"), "{e}");
    }

    #[test]
    fn names_and_custom_lengths_are_checked() {
        assert!(matches!(
            Window::from_name("kaiser"),
            Err(FbsError::Option { .. })
        ));
        assert!(Window::Custom(vec![1.0; 3]).values(4).is_err());
        assert_eq!(Window::from_name("rectangular").unwrap(), Window::Boxcar);
    }

    #[test]
    fn force_window_is_flat_then_tapered_then_zero() {
        let w = Window::Force {
            width: Span::Samples(3),
            taper: Span::Samples(3),
        }
        .values(10)
        .unwrap();
        assert_eq!(&w[..3], &[1.0, 1.0, 1.0]);
        assert!((w[3] - 0.5 * (1.0 + (std::f64::consts::PI / 4.0).cos())).abs() < 1e-15);
        assert!((w[4] - 0.5).abs() < 1e-15);
        assert_eq!(&w[6..], &[0.0; 4]);
        let f = Window::Force {
            width: Span::Fraction(0.25),
            taper: Span::Fraction(0.0),
        };
        assert_eq!(
            f.values(8).unwrap(),
            [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        );
        for (width, taper) in [(0, 0), (5, 6)] {
            let bad = Window::Force {
                width: Span::Samples(width),
                taper: Span::Samples(taper),
            };
            assert!(matches!(bad.values(10), Err(FbsError::Option { .. })));
        }
    }

    #[test]
    fn exponential_window_decays_to_its_end_value() {
        let (n, fs) = (101, 50.0);
        let w = Window::Exponential(Decay::End(0.01))
            .sampled(n, fs)
            .unwrap();
        assert_eq!(w[0], 1.0);
        assert!((w[n - 1] - 0.01).abs() < 1e-15);
        let tau = Decay::End(0.01).tau(n, fs).unwrap();
        let v = Window::Exponential(Decay::Tau(tau)).sampled(n, fs).unwrap();
        assert!(w.iter().zip(&v).all(|(a, b)| (a - b).abs() < 1e-15));
        assert!(Window::Exponential(Decay::Tau(0.1)).values(n).is_err());
        for bad in [
            Decay::End(1.0),
            Decay::End(0.0),
            Decay::Tau(-1.0),
            Decay::Tau(f64::NAN),
        ] {
            assert!(matches!(bad.tau(n, fs), Err(FbsError::Option { .. })));
        }
    }
}
