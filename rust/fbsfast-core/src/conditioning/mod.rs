//! Pre-processing of FRFs before coupling (§4.2.2, eqs. 4.26–4.33).
//!
//! Near the assembly's resonances the interface matrix `Cc` is nearly
//! singular, so noise and non-reciprocity in the measured FRFs dominate the
//! coupled result (§4.1). Two PCA-based filters reduce them:
//!
//! - [`smooth`]: per frequency band, the principal components of the FRF
//!   vectors (eqs. 4.26–4.29); the `r` largest are kept, the rest rejected
//!   as perturbation;
//! - [`symmetrise`]: per reciprocal pair `(H_ij, H_ji)` and band, the first
//!   principal component of the `2 × n_band` matrix of the pair gives one
//!   symmetric estimate `ĥ_ij = ĥ_ji` (eqs. 4.30–4.33).
//!
//! Both work on bands of lines ([`Band`]); lines outside every band are
//! copied unchanged.

pub mod smooth;
pub mod symmetrise;

use crate::error::{FbsError, Result};

/// A half-open range of frequency lines `start..stop`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Band {
    pub start: usize,
    pub stop: usize,
}

impl Band {
    pub fn len(&self) -> usize {
        self.stop - self.start
    }
    pub fn is_empty(&self) -> bool {
        self.stop <= self.start
    }
}

/// Check that `bands` are non-empty, within `0..n_lines` and do not overlap.
pub fn validate_bands(bands: &[Band], n_lines: usize) -> Result<()> {
    if bands.is_empty() {
        return Err(FbsError::option("bands", "no band given"));
    }
    let mut sorted: Vec<Band> = bands.to_vec();
    sorted.sort_by_key(|b| b.start);
    for (i, b) in bands.iter().enumerate() {
        if b.is_empty() {
            return Err(FbsError::option(
                "bands",
                format!("band {i} ({}..{}) is empty", b.start, b.stop),
            ));
        }
        if b.stop > n_lines {
            return Err(FbsError::option(
                "bands",
                format!(
                    "band {i} ({}..{}) reaches beyond the {n_lines} lines",
                    b.start, b.stop
                ),
            ));
        }
    }
    for w in sorted.windows(2) {
        if w[1].start < w[0].stop {
            return Err(FbsError::option(
                "bands",
                format!(
                    "bands {}..{} and {}..{} overlap",
                    w[0].start, w[0].stop, w[1].start, w[1].stop
                ),
            ));
        }
    }
    Ok(())
}

/// The error of the earlier line (for parallel reductions).
pub(crate) fn first_error(a: Option<FbsError>, b: Option<FbsError>) -> Option<FbsError> {
    match (a, b) {
        (Some(x), Some(y)) => Some(if x.line() <= y.line() { x } else { y }),
        (x, None) => x,
        (None, y) => y,
    }
}

/// `[start, stop)` cut into consecutive blocks of `len` lines (the last one
/// shorter): the fixed units of a deterministic parallel reduction.
pub(crate) fn line_blocks(start: usize, stop: usize, len: usize) -> Vec<(usize, usize)> {
    (start..stop)
        .step_by(len.max(1))
        .map(|b| (b, (b + len.max(1)).min(stop)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_are_validated() {
        let b = |s, e| Band { start: s, stop: e };
        assert!(validate_bands(&[b(0, 4), b(4, 8)], 8).is_ok());
        assert!(validate_bands(&[b(0, 4), b(3, 8)], 8)
            .unwrap_err()
            .to_string()
            .contains("overlap"));
        assert!(validate_bands(&[b(0, 9)], 8)
            .unwrap_err()
            .to_string()
            .contains("beyond"));
        assert!(validate_bands(&[b(2, 2)], 8)
            .unwrap_err()
            .to_string()
            .contains("empty"));
        assert!(validate_bands(&[], 8).is_err());
    }
}
