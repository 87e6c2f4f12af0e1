//! Per-line factorisation of an interface matrix and its application
//! (eqs. 4.12–4.25).
//!
//! The coupling kernel is `v = x · Cc⁺ · y` (eq. 4.12 with the pseudo-inverse
//! of eq. 4.25). With the SVD `Cc = U Σ Vᴴ` (eq. 4.13) and `r` kept singular
//! values ([`Truncation`]), `Cc⁺ = V_r Σ_r⁻¹ U_rᴴ`; the full pseudo-inverse
//! is only formed when asked for ([`Factorizer::pinv_into`]): `Cc⁺ y` is
//! `V_r (Σ_r⁻¹ (U_rᴴ y))` and `x Cc⁺` is `((x V_r) Σ_r⁻¹) U_rᴴ`.
//!
//! For a well-conditioned square `Cc` an LU factorisation with partial
//! pivoting gives the same `Cc⁻¹` for a fraction of the cost. `Method::Auto`
//! uses LU on a line when a 1-norm condition estimate (Hager–Higham, as
//! LAPACK's `zgecon`) shows that the pseudo-inverse would keep every singular
//! value, and the SVD otherwise. An exactly singular LU always falls back to
//! the SVD, so no method turns a singular line into NaN.
//!
//! A rectangular `Cc` of full rank has `Cc⁺ = R⁻¹ Qᴴ` from the thin QR
//! `Cc = Q R` (tall; `Cc⁺ = Q R⁻ᴴ` from `Cc ᴴ = Q R` when wide). Where the
//! 1-norm condition estimate of `R` certifies that the truncation keeps
//! every singular value (the LU rule with the dimension `min(m, n)`), the
//! pseudo-inverse is applied through `Q` and `R`: a few times cheaper than
//! the SVD vectors, and the same answer to rounding.
//!
//! The module's files, one concept each:
//!
//! - this file: the options, the report of a line ([`LineInfo`]), the
//!   [`Factorizer`] workspace and the policy that picks a factorisation per
//!   line ([`Factorizer::factor`], [`Factorizer::factor_pinv`]) with the
//!   certificate that an LU or QR gives the truncated pseudo-inverse, and the
//!   one LU → SVD retry ([`Factorizer::apply_or_refactor`]);
//! - `lu`: the LU factorisation of a square line and its pivots;
//! - `condest`: the Hager–Higham 1-norm condition estimate (LAPACK's
//!   `zlacn2`) with its probe solves and forward sweeps, the 1-norms and
//!   their square-root-free bounds, the estimate of a triangular factor;
//! - `qr`: the thin QR of a rectangular line, by CholeskyQR2 or Householder;
//! - `svd`: the SVD (eq. 4.13) and the truncation of its singular values (eq. 4.25);
//! - `apply`: the factors applied, `Cc⁺ y` and `x Cc⁺` (one body for both
//!   sides), and the explicit `Cc⁺`;
//! - `tests` and `probes` (test builds only): the unit tests, and the
//!   timing probes run by hand (ignored tests).

mod apply;
mod condest;
mod lu;
#[cfg(test)]
mod probes;
mod qr;
mod svd;
#[cfg(test)]
mod tests;

use self::condest::Estimate;
pub use self::condest::{norm1, norm1_with, triangular_cond1, triangular_norms1};
pub use self::qr::{cholqr2, zero_strict_upper, CHOLQR2_COND};
use crate::error::{FbsError, Result};
pub use crate::householder::{householder_qr, thin_q};
use crate::scaling::Pow2;
use crate::truncation::Truncation;
use crate::workspace;
use faer::dyn_stack::{MemBuffer, StackReq};
use faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch;
use faer::linalg::householder;
use faer::linalg::lu::partial_pivoting::{
    factor as lu_factor, inverse as lu_inverse, solve as lu_solve,
};
use faer::linalg::qr::no_pivoting::factor as qr_factor;
use faer::linalg::svd::{svd_scratch, ComputeSvdVectors};
use faer::{c64, Mat, MatRef, Par};

/// How each line's interface problem is solved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// SVD pseudo-inverse on every line.
    Svd,
    /// LU on every line; SVD only where LU meets an exactly singular matrix.
    Lu,
    /// LU where the condition estimate is at most `cond_limit` and the
    /// truncation would keep every singular value; SVD elsewhere.
    Auto { cond_limit: f64 },
}

/// The options of a batched solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveOptions {
    pub method: Method,
    pub truncation: Truncation,
    /// Every line's singular values are wanted (for the report): `Svd`
    /// then computes them even where an LU solve is certified to give the
    /// same pseudo-inverse (see [`Factorizer::factor_pinv`]).
    pub singular_values: bool,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            method: Method::Svd,
            truncation: Truncation::default(),
            singular_values: false,
        }
    }
}

/// Safety factor of the certificate that a truncation keeps every singular
/// value, on top of the norm-equivalence bounds: it covers a condition
/// estimate up to 100 times below the true 1-norm condition number.
pub const CERTIFY_MARGIN: f64 = 100.0;

/// `Method::Lu` treats a line as numerically singular, and uses the SVD,
/// above this 1-norm condition estimate (about `0.01 / ε`).
pub const LU_SINGULAR_COND: f64 = 0.01 / f64::EPSILON;

/// How a line was solved, as reported: `Svd` is the (truncated) SVD
/// pseudo-inverse with every singular value known, `Lu` an LU solve, `Qr`
/// the pseudo-inverse of a certified full-rank rectangular line by its QR.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Used {
    Svd = 0,
    Lu = 1,
    /// A certified thin QR of a rectangular line.
    Qr = 2,
}

/// Which factors the workspace holds for the current line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Factors {
    /// LU of a square matrix: its inverse is applied.
    Lu,
    /// Thin SVD vectors: the truncated pseudo-inverse is applied.
    Svd,
    /// Thin QR of a rectangular matrix (of `Cᴴ` when wide): `Q` formed, `R`.
    Qr,
}

/// What is reported per line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineInfo {
    /// Kept singular values (the full size for an LU line).
    pub rank: usize,
    /// 2-norm condition number σ_max/σ_min for an SVD line, the 1-norm
    /// estimate for an LU line; `inf` for a singular line.
    pub cond: f64,
    pub used: Used,
}

impl Default for LineInfo {
    fn default() -> Self {
        LineInfo {
            rank: 0,
            cond: f64::NAN,
            used: Used::Svd,
        }
    }
}

/// Workspace and factors of one line of an `(m × n)` interface matrix.
///
/// One per parallel task, reused for every line of its range: nothing is
/// allocated per line.
pub struct Factorizer {
    m: usize,
    n: usize,
    opts: SolveOptions,
    // SVD factors: C = U Σ Vᴴ, thin.
    u: Mat<c64>,
    v: Mat<c64>,
    s: faer::diag::Diag<c64>,
    /// The singular values of the line itself (scaled back).
    sv: Vec<f64>,
    /// `1/σ̂` of the kept values of the matrix decomposed (scaled, see `scale`).
    inv_s: Vec<f64>,
    rank: usize,
    /// A line far from 1 is decomposed as `Ĉ = 2^e C` ([`crate::scaling`]):
    /// `Cc⁺ = 2^e Ĉ⁺`; `scaled` holds `Ĉ`.
    scale: Option<Pow2>,
    scaled: Mat<c64>,
    // LU factors (square only), in place.
    lu: Mat<c64>,
    perm: Vec<usize>,
    perm_inv: Vec<usize>,
    probe: Mat<c64>,
    probe_tmp: Vec<c64>,
    probe_tmp_re: Vec<f64>,
    /// The right-hand sides of a few-column LU solve, as rows
    /// ([`crate::small_lu::solve`]).
    rhs_rows: Vec<c64>,
    /// `1 / u_ii` of the LU held: the probe solves multiply by it (a
    /// division that does not overflow costs six).
    diag_inv: Vec<c64>,
    // Intermediates of x·V_r and U_rᴴ·y, and the explicit Cc⁺ when applying
    // it to many vectors is cheaper than applying the factors twice.
    tmp: Mat<c64>,
    pinv: Mat<c64>,
    scaled_u: Mat<c64>,
    last_inv_norm1: f64,
    /// Largest over smallest pivot modulus of the last LU (an upper estimate).
    pivot_ratio: f64,
    /// The smallest `max(|re|, |im|)` of a pivot of the last LU.
    min_pivot: f64,
    // QR factors (rectangular only): the Householder form of `C` (tall) or
    // `Cᴴ` (wide), its block factor, the thin `Q` formed and `R`.
    qr: Mat<c64>,
    qr_block: Mat<c64>,
    q: Mat<c64>,
    r: Mat<c64>,
    /// Whether `q` holds the thin `Q` of the current line (formed on first
    /// need: a few right-hand sides are cheaper through the reflectors).
    q_formed: bool,
    /// Whether the thin `Q` of the current (tall) line is held as `Qᴴ` in
    /// `qh` instead, as CholeskyQR2 forms it: every tall product reads `Qᴴ`,
    /// so it is not transposed into `q`.
    q_in_qh: bool,
    /// `Qᴴ y` of a tall line applied through the reflectors.
    qy: Mat<c64>,
    /// The two Cholesky factors of CholeskyQR2 (tall lines, `m ≥ 3n`),
    /// their product, and `Qᴴ` as CholeskyQR2 forms it.
    qh: Mat<c64>,
    /// CholeskyQR2's scratch: `Q₁ᴴ` and `L₂⁻¹`.
    q1h: Mat<c64>,
    inv_l2: Mat<c64>,
    l1: Mat<c64>,
    l2: Mat<c64>,
    l12: Mat<c64>,
    factors: Factors,
    buf: MemBuffer,
}

impl Factorizer {
    /// A workspace for `(m × n)` matrices, applied to at most `max_rhs`
    /// columns on the right (`Cc⁺ y`) or rows on the left (`x Cc⁺`);
    /// [`FbsError::Memory`] if it does not fit in memory.
    pub fn new(m: usize, n: usize, max_rhs: usize, opts: SolveOptions) -> Result<Self> {
        let k = m.min(n);
        let square = m == n;
        let par = Par::Seq;
        let mut req = vec![
            svd_scratch::<c64>(
                m,
                n,
                ComputeSvdVectors::Thin,
                ComputeSvdVectors::Thin,
                par,
                Default::default(),
            ),
            svd_scratch::<c64>(
                m,
                n,
                ComputeSvdVectors::No,
                ComputeSvdVectors::No,
                par,
                Default::default(),
            ),
        ];
        if square {
            req.push(lu_factor::lu_in_place_scratch::<usize, c64>(
                m,
                m,
                par,
                Default::default(),
            ));
            let cols = max_rhs.max(1);
            req.push(lu_solve::solve_in_place_scratch::<usize, c64>(m, cols, par));
            req.push(lu_solve::solve_transpose_in_place_scratch::<usize, c64>(
                m, cols, par,
            ));
            req.push(lu_inverse::inverse_scratch::<usize, c64>(m, par));
        }
        let big = if square { 0 } else { m.max(n) };
        let qk = if square { 0 } else { k };
        let bs = if square || k == 0 {
            1
        } else {
            crate::householder::block_size(k)
        };
        if !square {
            req.push(qr_factor::qr_in_place_scratch::<c64>(
                big,
                k,
                bs,
                par,
                Default::default(),
            ));
            req.push(
                householder::apply_block_householder_sequence_on_the_left_in_place_scratch::<c64>(
                    big, bs, k,
                ),
            );
            req.push(
                householder::apply_block_householder_sequence_transpose_on_the_left_in_place_scratch::<
                    c64,
                >(big, bs, max_rhs.max(1)),
            );
            req.push(cholesky_in_place_scratch::<c64>(k, par, Default::default()));
        }
        let lu_dim = if square { m } else { 0 };
        let chol = if m >= 3 * n { n } else { 0 };
        // the largest buffers first: once they fit, the k-vectors do
        let (u, v) = (workspace::mat(m, k)?, workspace::mat(n, k)?);
        Ok(Self {
            m,
            n,
            opts,
            u,
            v,
            s: faer::diag::Diag::zeros(k),
            sv: workspace::vec(k, 0.0)?,
            inv_s: workspace::vec(k, 0.0)?,
            rank: 0,
            scale: None,
            scaled: workspace::mat(m, n)?,
            lu: workspace::mat(lu_dim, lu_dim)?,
            perm: workspace::vec(lu_dim, 0)?,
            perm_inv: workspace::vec(lu_dim, 0)?,
            probe: workspace::mat(lu_dim, 2)?,
            probe_tmp: workspace::vec(2 * lu_dim, c64::new(0.0, 0.0))?,
            probe_tmp_re: workspace::vec(lu_dim, 0.0)?,
            diag_inv: workspace::vec(lu_dim, c64::new(0.0, 0.0))?,
            rhs_rows: workspace::vec(
                lu_dim * (max_rhs.min(crate::small_lu::MAX_RHS) + 1),
                c64::new(0.0, 0.0),
            )?,
            tmp: workspace::mat(k, max_rhs.max(1))?,
            pinv: workspace::mat(n, m)?,
            scaled_u: workspace::mat(m, k)?,
            last_inv_norm1: f64::NAN,
            pivot_ratio: f64::NAN,
            min_pivot: f64::NAN,
            qr: workspace::mat(big, qk)?,
            qr_block: workspace::mat(if square { 0 } else { bs }, qk)?,
            q: workspace::mat(big, qk)?,
            r: workspace::mat(qk, qk)?,
            q_formed: false,
            q_in_qh: false,
            qy: workspace::mat(if m > n { m } else { 0 }, max_rhs.max(1))?,
            qh: workspace::mat(chol, if chol > 0 { m } else { 0 })?,
            q1h: workspace::mat(chol, if chol > 0 { m } else { 0 })?,
            inv_l2: workspace::mat(chol, chol)?,
            l1: workspace::mat(chol, chol)?,
            l2: workspace::mat(chol, chol)?,
            l12: workspace::mat(chol, chol)?,
            factors: Factors::Svd,
            buf: workspace::buffer(StackReq::any_of(&req))?,
        })
    }

    pub fn shape(&self) -> (usize, usize) {
        (self.m, self.n)
    }

    /// The singular values of the last SVD line (all of them, not only the kept).
    pub fn singular_values(&self) -> &[f64] {
        &self.sv
    }

    /// Replace the absolute truncation threshold (for a line the caller
    /// factors as `2^e C`: the threshold of `C` times `2^e`).
    pub fn set_atol(&mut self, atol: f64) {
        self.opts.truncation.atol = atol;
    }

    /// Whether the current line is applied through an LU or QR
    /// factorisation (the fallback of an overflowing result is then the SVD).
    pub fn holds_lu(&self) -> bool {
        self.factors != Factors::Svd
    }

    /// Factor line `line`'s matrix `c` per the options: the policy of every
    /// coupling and kernel ("LU where certified, else SVD").
    ///
    /// - `Svd`: [`Self::factor_pinv`], the truncated pseudo-inverse (an LU
    ///   stands in where it is certified to give the same answer);
    /// - `Lu`: [`Self::factor_lu_plain`], LU with singularity detection from
    ///   its pivots; where the report is asked for, with its condition
    ///   estimate as well, the SVD also where that is above [`LU_SINGULAR_COND`];
    /// - `Auto`: LU where the estimate is at most `cond_limit` and the
    ///   truncation keeps everything, the pseudo-inverse elsewhere.
    ///
    /// Apply the factors through [`Self::apply_or_refactor`], which redoes a
    /// line whose LU result overflows with the SVD.
    pub fn factor(&mut self, c: MatRef<'_, c64>, line: usize) -> Result<LineInfo> {
        debug_assert_eq!(c.shape(), (self.m, self.n));
        match self.opts.method {
            Method::Svd => self.factor_pinv(c, line),
            _ if self.m != self.n => self.factor_pinv(c, line),
            // Without a report only singularity matters: the pivots tell it,
            // and the condition estimate (as costly as the LU at m = 60) is skipped.
            Method::Lu if !self.opts.singular_values => self.factor_lu_plain(c, line),
            Method::Lu => match self.factor_lu(c) {
                Some(info) if info.cond <= LU_SINGULAR_COND => Ok(info),
                _ => self.factor_pinv(c, line),
            },
            Method::Auto { cond_limit } => match self.factor_lu(c) {
                Some(info)
                    if info.cond <= cond_limit && self.lu_agrees_with_pinv(info.cond, 1.0) =>
                {
                    Ok(info)
                }
                _ => self.factor_pinv(c, line),
            },
        }
    }

    /// The truncated SVD pseudo-inverse of eq. 4.25.
    ///
    /// Where the truncation keeps every singular value of a square line,
    /// `Cc⁺ = Cc⁻¹` and an LU factorisation applies it, far cheaper than the
    /// SVD vectors. That is known either from an LU with its 1-norm
    /// condition estimate, when bounds with a [`CERTIFY_MARGIN`] prove that no
    /// singular value reaches the cut-off (singular values not wanted), or
    /// from the singular values themselves (an SVD without vectors, cheaper
    /// than one with them). Only a truncated (or rectangular) line computes
    /// the singular vectors.
    pub fn factor_pinv(&mut self, c: MatRef<'_, c64>, line: usize) -> Result<LineInfo> {
        let k = self.m.min(self.n);
        let may_keep_all = self.opts.truncation.keeps_every_count(k);
        if self.m == self.n && k > 0 && may_keep_all && !self.opts.singular_values {
            let t = self.opts.truncation;
            let mf = self.m as f64;
            if let Some(norm1) = self.lu_with_norm1_bounds(c) {
                // A line that will be truncated goes to the SVD with vectors at
                // once, without the estimate or a values-only SVD. The pivots
                // bound κ₂ from below: σ_max ≥ ‖C‖₁/√m, and with |l_ij| ≤ 1,
                // σ_min ≤ ‖L‖₂ min|u_ii| ≤ m · √2 · (min of max(|re|, |im|)).
                let pivots_bound =
                    norm1.lo / (mf.sqrt() * mf * std::f64::consts::SQRT_2 * self.min_pivot);
                if t.truncates_with_cond_at_least(pivots_bound) {
                    return self.factor_svd(c, line);
                }
                let inv_norm1 = self.inv_norm1_estimate(Estimate::Certificate);
                // κ₁ from above for the certificate (to the estimate's accuracy) ...
                let info = LineInfo {
                    rank: self.m,
                    cond: norm1.hi * inv_norm1,
                    used: Used::Lu,
                };
                if self.lu_agrees_with_pinv(info.cond, CERTIFY_MARGIN) {
                    return Ok(info);
                }
                // ... and from below to send a truncated line on: the estimate
                // is a lower bound of ‖C⁻¹‖₁, and κ₂ ≥ κ₁ / m
                if t.truncates_with_cond_at_least(norm1.lo * inv_norm1 / mf) {
                    return self.factor_svd(c, line);
                }
            }
        }
        if self.m != self.n && k > 0 && may_keep_all && !self.opts.singular_values {
            if let Some(info) = self.factor_qr(c) {
                return Ok(info);
            }
        }
        if self.m == self.n && k > 0 && may_keep_all {
            let info = self.singular_values_of(c, line)?;
            if info.rank == k && self.lu_in_place(c) {
                self.factors = Factors::Lu;
                return Ok(info);
            }
        }
        self.factor_svd(c, line)
    }

    /// Whether the truncation keeps every singular value of a line whose
    /// triangular factor has the 1-norms `norm1`, `inv_norm1` (the rule of
    /// [`Self::lu_agrees_with_pinv`] with `k` and the [`CERTIFY_MARGIN`]).
    fn qr_keeps_all(&self, k: usize, norm1: f64, inv_norm1: f64) -> bool {
        self_keeps_all(&self.opts, k, norm1, inv_norm1)
    }

    /// The policy of variant sweeps: with `Method::Lu` always
    /// [`Self::factor_lu_plain`] (also where a report is asked for: for many
    /// solves of well-posed matrices the condition estimate costs more than
    /// the factorisation; BENCHMARKS.md case 12); any other method as
    /// [`Self::factor`].
    pub fn factor_uncertified(&mut self, c: MatRef<'_, c64>, line: usize) -> Result<LineInfo> {
        if self.opts.method != Method::Lu {
            return self.factor(c, line);
        }
        self.factor_lu_plain(c, line)
    }

    /// Run `apply` on the current factors (it returns whether every value it
    /// wrote is finite). Where an LU factorisation gave a non-finite result —
    /// a tiny but non-zero pivot — the line `c` is refactored by the SVD and
    /// `apply` runs again; a result that still overflows is an
    /// [`FbsError::Overflow`] naming `what`. The one home of the LU → SVD
    /// retry; returns the report of the factors finally used.
    pub fn apply_or_refactor(
        &mut self,
        info: LineInfo,
        c: MatRef<'_, c64>,
        line: usize,
        what: &str,
        mut apply: impl FnMut(&mut Self) -> Result<bool>,
    ) -> Result<LineInfo> {
        if apply(self)? {
            return Ok(info);
        }
        if self.holds_lu() {
            let info = self.factor_svd(c, line)?;
            if apply(self)? {
                return Ok(info);
            }
        }
        Err(FbsError::Overflow {
            what: what.into(),
            line,
        })
    }

    /// Whether the LU answer equals the truncated pseudo-inverse's.
    ///
    /// With `κ₂ ≤ m·κ₁`, `σ_max ≤ √m‖C‖₁` and `σ_min ≥ 1/(√m‖C⁻¹‖₁)`, the
    /// smallest singular value is above the cut-off `atol + rtol·σ_max` if
    /// `atol·√m·‖C⁻¹‖₁ + rtol·m·κ₁ < 1`; `margin` multiplies the left side
    /// against an estimate below the true norms.
    fn lu_agrees_with_pinv(&self, cond1: f64, margin: f64) -> bool {
        let t = &self.opts.truncation;
        let m = self.m as f64;
        let inv_norm1 = self.last_inv_norm1;
        t.keeps_every_count(self.m)
            && cond1.is_finite()
            && margin * (t.atol * m.sqrt() * inv_norm1 + t.rtol * m * cond1) < 1.0
    }
}

/// The rule of [`Factorizer::qr_keeps_all`] on the options alone (usable
/// while the factorizer's buffers are borrowed).
fn self_keeps_all(opts: &SolveOptions, k: usize, norm1: f64, inv_norm1: f64) -> bool {
    let t = &opts.truncation;
    let kf = k as f64;
    let cond1 = norm1 * inv_norm1;
    cond1.is_finite()
        && t.keeps_every_count(k)
        && CERTIFY_MARGIN * (t.atol * kf.sqrt() * inv_norm1 + t.rtol * kf * cond1) < 1.0
}

/// (Defined with the other complex scalar helpers, in `cvec`.)
pub use crate::cvec::modulus;
