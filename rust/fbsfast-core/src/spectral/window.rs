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

use crate::error::{FbsError, Result};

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
            Window::Boxcar | Window::Custom(_) => &[],
        }
    }

    /// The `n` periodic window values.
    pub fn values(&self, n: usize) -> Result<Vec<f64>> {
        match self {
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
                Ok(w.clone())
            }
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
    fn names_and_custom_lengths_are_checked() {
        assert!(matches!(
            Window::from_name("kaiser"),
            Err(FbsError::Option { .. })
        ));
        assert!(Window::Custom(vec![1.0; 3]).values(4).is_err());
        assert_eq!(Window::from_name("rectangular").unwrap(), Window::Boxcar);
    }
}
