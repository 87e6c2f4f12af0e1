//! Which singular values a pseudo-inverse keeps (eqs. 4.23–4.25).
//!
//! With `Cc = U Σ Vᴴ` (eq. 4.13) the truncated pseudo-inverse is
//! `Cc⁺ = V_r Σ_r⁻¹ U_rᴴ` (eq. 4.25): the `r` largest singular values are
//! kept, the others forced to zero. Forcing a singular value to zero
//! constrains the interface in that direction, i.e. stiffens it (§4.2.1).
//!
//! `r` is the smaller of two counts:
//! - by value: singular values strictly above `atol + rtol · σ_max`
//!   (scipy.linalg.pinv's cut-off; numpy's `rcond` is `rtol` with `atol = 0`);
//! - by count: all, the `k` largest (`rank=k`, pyFBS `mode="keep"`), or all
//!   but the `k` smallest (pyFBS `mode="remove"`).
//!
//! The by-value floor always applies, so an exactly zero singular value is
//! never inverted: a singular or zero interface line yields a finite result.

/// The count policy of a truncation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Count {
    /// Keep every singular value above the threshold.
    All,
    /// Keep at most the `k` largest (`rank=k`, pyFBS `trunc=k, mode="keep"`).
    Keep(usize),
    /// Drop the `k` smallest (pyFBS `trunc=k, mode="remove"`).
    Remove(usize),
}

/// A truncation rule for the pseudo-inverse of every line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truncation {
    /// Relative threshold, times the line's largest singular value.
    pub rtol: f64,
    /// Absolute threshold.
    pub atol: f64,
    pub count: Count,
}

/// numpy's default relative cut-off of `np.linalg.pinv`.
pub const NUMPY_RCOND: f64 = 1e-15;

impl Default for Truncation {
    /// `np.linalg.pinv`'s default: drop singular values `<= 1e-15 · σ_max`.
    fn default() -> Self {
        Self {
            rtol: NUMPY_RCOND,
            atol: 0.0,
            count: Count::All,
        }
    }
}

impl Truncation {
    /// The cut-off value for a line whose largest singular value is `smax`.
    #[inline]
    pub fn cutoff(&self, smax: f64) -> f64 {
        self.atol + self.rtol * smax
    }

    /// How many of `n` singular values the count policy alone keeps.
    #[inline]
    pub fn count_kept(&self, n: usize) -> usize {
        match self.count {
            Count::All => n,
            Count::Keep(k) => k.min(n),
            Count::Remove(k) => n.saturating_sub(k),
        }
    }

    /// Whether the count policy keeps all `n` singular values: the one
    /// "keep everything" rule (an LU solve can then stand in for the
    /// pseudo-inverse when the values are all above the cut-off too).
    #[inline]
    pub fn keeps_every_count(&self, n: usize) -> bool {
        self.count_kept(n) == n
    }

    /// How many of the singular values `s` (sorted non-increasing) are kept.
    pub fn kept(&self, s: &[f64]) -> usize {
        let n = s.len();
        if n == 0 {
            return 0;
        }
        let cutoff = self.cutoff(s[0]);
        let by_value = s.iter().take_while(|&&x| x > cutoff).count();
        by_value.min(self.count_kept(n))
    }

    /// Whether this rule keeps every singular value of a line whose singular
    /// values are all within `[σ_max / cond, σ_max]`: when it does, an LU
    /// solve gives the same answer as the pseudo-inverse.
    pub fn keeps_all_with_cond(&self, n: usize, smax: f64, cond: f64) -> bool {
        self.keeps_every_count(n) && smax / cond > self.cutoff(smax)
    }

    /// Whether this rule certainly drops a singular value of a line whose
    /// 2-norm condition number is at least `cond_lower`: then
    /// `σ_min ≤ σ_max / cond_lower < rtol · σ_max ≤ cutoff`.
    pub fn truncates_with_cond_at_least(&self, cond_lower: f64) -> bool {
        cond_lower.is_finite() && self.rtol * cond_lower > 1.0
    }

    /// Reject meaningless thresholds.
    pub fn validate(&self) -> crate::error::Result<()> {
        use crate::error::FbsError;
        if !(self.rtol >= 0.0 && self.rtol.is_finite()) {
            return Err(FbsError::option(
                "rtol",
                format!("must be finite and >= 0, got {}", self.rtol),
            ));
        }
        if !(self.atol >= 0.0 && self.atol.is_finite()) {
            return Err(FbsError::option(
                "atol",
                format!("must be finite and >= 0, got {}", self.atol),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: [f64; 5] = [10.0, 5.0, 1.0, 1e-13, 0.0];

    #[test]
    fn numpy_default_drops_tiny_and_zero() {
        assert_eq!(Truncation::default().kept(&S), 4);
        let zero = [0.0, 0.0];
        assert_eq!(Truncation::default().kept(&zero), 0);
    }

    #[test]
    fn thresholds_and_counts_combine_as_the_minimum() {
        let t = Truncation {
            rtol: 0.2,
            atol: 0.0,
            count: Count::All,
        };
        assert_eq!(t.kept(&S), 2); // cut-off 2.0
        let t = Truncation {
            rtol: 0.0,
            atol: 1.0,
            count: Count::All,
        };
        assert_eq!(t.kept(&S), 2); // strictly above 1.0
        let t = Truncation {
            count: Count::Keep(3),
            ..Default::default()
        };
        assert_eq!(t.kept(&S), 3);
        let t = Truncation {
            count: Count::Remove(1),
            ..Default::default()
        };
        assert_eq!(t.kept(&S), 4); // count says 4, value floor says 4
        let t = Truncation {
            count: Count::Remove(4),
            ..Default::default()
        };
        assert_eq!(t.kept(&S), 1);
        let t = Truncation {
            count: Count::Remove(9),
            ..Default::default()
        };
        assert_eq!(t.kept(&S), 0);
        let t = Truncation {
            count: Count::Keep(9),
            ..Default::default()
        };
        assert_eq!(t.kept(&S), 4);
    }

    #[test]
    fn keeps_all_matches_kept() {
        let t = Truncation {
            rtol: 1e-3,
            atol: 0.0,
            count: Count::All,
        };
        assert!(t.keeps_all_with_cond(4, 1.0, 100.0));
        assert!(!t.keeps_all_with_cond(4, 1.0, 1e4));
        let t = Truncation {
            count: Count::Keep(3),
            ..Default::default()
        };
        assert!(!t.keeps_all_with_cond(4, 1.0, 1.0));
    }

    #[test]
    fn rejects_negative_thresholds() {
        assert!(Truncation {
            rtol: -1.0,
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(Truncation {
            atol: f64::NAN,
            ..Default::default()
        }
        .validate()
        .is_err());
    }
}
