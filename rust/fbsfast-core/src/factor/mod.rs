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

use crate::cvec;
use crate::error::{FbsError, Result};
pub use crate::householder::{householder_qr, thin_q};
use crate::scaling::Pow2;
use crate::truncation::Truncation;
use crate::workspace;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::{
    cholesky_in_place, cholesky_in_place_scratch, LltRegularization,
};
use faer::linalg::householder;
use faer::linalg::lu::partial_pivoting::{
    factor as lu_factor, inverse as lu_inverse, solve as lu_solve,
};
use faer::linalg::matmul::{matmul, matmul_with_conj};
use faer::linalg::qr::no_pivoting::factor as qr_factor;
use faer::linalg::svd::{self, ComputeSvdVectors};
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::perm::PermRef;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, Conj, Mat, MatMut, MatRef, Par};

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

/// The largest `10 n κ̂₁(R₁)` for which a line of `method="pinv"` is
/// factored by CholeskyQR2 (two Cholesky QR passes, Yamamoto et al., ETNA
/// 44, 2015: orthogonal to rounding for `κ(H) ≲ ε^{-1/2}`; this bound keeps
/// a wide margin below it). Above it the Householder QR runs.
pub const CHOLQR2_COND: f64 = 1e6;

/// `Method::Lu` treats a line as numerically singular, and uses the SVD,
/// above this 1-norm condition estimate (about `0.01 / ε`).
pub const LU_SINGULAR_COND: f64 = 0.01 / f64::EPSILON;

/// How far the estimate of `‖C⁻¹‖₁` goes ([`Factorizer::inv_norm1_estimate`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Estimate {
    /// Reported to the user: zlacn2's five iterations at most.
    Report,
    /// The certificate that an LU gives the pseudo-inverse: one iteration of
    /// Hager's estimator (three sweeps of the factors, the alternating vector
    /// solved with the first). One iteration is usually the converged
    /// estimate (Higham, *Accuracy and Stability*, §15.3), and the
    /// certificate's [`CERTIFY_MARGIN`] covers an estimate 100 times low.
    Certificate,
}

impl Estimate {
    fn iterations(self) -> usize {
        match self {
            Estimate::Report => 5,
            Estimate::Certificate => 2,
        }
    }
}

/// `‖C‖₁` bracketed without square roots: the column sums of `|re| + |im|`
/// (the 1-norm of `C` as a real `2m × n` matrix) are at least the moduli's
/// and at most `√2` times them, so `hi` is that largest sum and `lo = hi/√2`.
/// On Zen 3 the square roots of [`norm1`] cost 5 µs at m = 60 and 23 µs at
/// m = 120, as much as the rest of the certificate.
#[derive(Clone, Copy, Debug)]
struct Norm1Bounds {
    lo: f64,
    hi: f64,
}

impl Norm1Bounds {
    /// Of a matrix with unit row stride (the LU's copy of a line).
    fn of(c: MatRef<'_, c64>) -> Self {
        let (m, n) = c.shape();
        let mut hi = 0.0f64;
        for j in 0..n {
            let col: &[f64] = if m == 0 {
                &[]
            } else {
                assert!(m == 1 || c.row_stride() == 1);
                // SAFETY: column j of a matrix with unit row stride is m
                // consecutive values, 2m consecutive f64.
                unsafe { std::slice::from_raw_parts(c.ptr_at(0, j) as *const f64, 2 * m) }
            };
            // sixteen partial sums: four vector additions in flight, not one
            // (an addition's latency would bound the loop)
            let mut acc = [0.0f64; 16];
            let chunks = col.chunks_exact(16);
            let rest: f64 = chunks.remainder().iter().map(|v| v.abs()).sum();
            for ch in chunks {
                for k in 0..16 {
                    acc[k] += ch[k].abs();
                }
            }
            hi = hi.max(acc.iter().sum::<f64>() + rest);
        }
        Norm1Bounds {
            lo: hi / std::f64::consts::SQRT_2,
            hi,
        }
    }
}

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
            svd::svd_scratch::<c64>(
                m,
                n,
                ComputeSvdVectors::Thin,
                ComputeSvdVectors::Thin,
                par,
                Default::default(),
            ),
            svd::svd_scratch::<c64>(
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
            self.scale = Pow2::of(c);
            let src = match self.scale {
                Some(p) => {
                    p.scale_into(self.scaled.as_mut(), c);
                    self.scaled.as_ref()
                }
                None => c,
            };
            let stack = MemStack::new(&mut self.buf);
            svd::svd(
                src,
                self.s.as_mut(),
                None,
                None,
                Par::Seq,
                stack,
                Default::default(),
            )
            .map_err(|_| FbsError::NoConvergence { line })?;
            let info = self.read_singular_values(LineInfo {
                rank: 0,
                cond: 0.0,
                used: Used::Svd,
            });
            if info.rank == k && self.lu_in_place(c) {
                self.factors = Factors::Lu;
                return Ok(info);
            }
        }
        self.factor_svd(c, line)
    }

    /// Thin QR of a rectangular `c` (of `cᴴ` when wide) with `Q` formed,
    /// held as the factors where `R`'s 1-norm condition estimate certifies
    /// that the truncation keeps every singular value (`σ(C) = σ(R)`; the
    /// rule of [`Self::lu_agrees_with_pinv`] with `k = min(m, n)` and the
    /// [`CERTIFY_MARGIN`]); `None` otherwise (the SVD decides).
    fn factor_qr(&mut self, c: MatRef<'_, c64>) -> Option<LineInfo> {
        let (m, n) = (self.m, self.n);
        let k = m.min(n);
        if m >= 3 * n {
            if let Some(info) = self.factor_cholqr2(c) {
                return Some(info);
            }
        }
        if m > n {
            self.qr.copy_from(c);
        } else {
            self.qr.copy_from(c.adjoint());
        }
        householder_qr(
            self.qr.as_mut(),
            self.qr_block.as_mut(),
            self.r.as_mut(),
            MemStack::new(&mut self.buf),
        );
        let (norm1, inv_norm1) = triangular_norms1(self.r.as_ref());
        if !self.qr_keeps_all(k, norm1, inv_norm1) {
            return None;
        }
        let cond1 = norm1 * inv_norm1;
        self.q_formed = false;
        self.q_in_qh = false;
        self.factors = Factors::Qr;
        self.rank = k;
        self.scale = None;
        Some(LineInfo {
            rank: k,
            cond: cond1,
            used: Used::Qr,
        })
    }

    /// Whether the truncation keeps every singular value of a line whose
    /// triangular factor has the 1-norms `norm1`, `inv_norm1` (the rule of
    /// [`Self::lu_agrees_with_pinv`] with `k` and the [`CERTIFY_MARGIN`]).
    fn qr_keeps_all(&self, k: usize, norm1: f64, inv_norm1: f64) -> bool {
        self_keeps_all(&self.opts, k, norm1, inv_norm1)
    }

    /// CholeskyQR2 of a tall `c` (Yamamoto et al., ETNA 44, 2015): `G = CᴴC
    /// = L₁L₁ᴴ`, `Q₁ = C L₁⁻ᴴ`, `Q₁ᴴQ₁ = L₂L₂ᴴ`, `Q = Q₁ L₂⁻ᴴ`, `R = L₂ᴴL₁ᴴ`:
    /// GEMMs and two small Cholesky factors instead of Householder
    /// reflections, `Q` formed on the way; where `R₁ = L₁ᴴ` is certified by
    /// [`CHOLQR2_COND`] (orthogonal to rounding) and the truncation keeps
    /// everything. `None`: the Householder QR decides.
    fn factor_cholqr2(&mut self, c: MatRef<'_, c64>) -> Option<LineInfo> {
        let n = self.n;
        let one = c64::new(1.0, 0.0);
        let mut qh = std::mem::replace(&mut self.qh, Mat::zeros(0, 0));
        let mut r1 = std::mem::replace(&mut self.l12, Mat::zeros(0, 0));
        let done = cholqr2(
            c,
            self.l1.as_mut(),
            self.l2.as_mut(),
            qh.as_mut(),
            r1.as_mut(),
            (self.q1h.as_mut(), self.inv_l2.as_mut()),
            MemStack::new(&mut self.buf),
            |n1, inv1| self_keeps_all(&self.opts, n, n1, inv1),
        );
        self.qh = qh;
        self.l12 = r1;
        done?;
        // R = L₂ᴴ L₁ᴴ = (L₁ L₂)ᴴ
        matmul(
            self.l12.as_mut(),
            Accum::Replace,
            self.l1.as_ref(),
            self.l2.as_ref(),
            one,
            Par::Seq,
        );
        self.r.copy_from(self.l12.as_ref().adjoint());
        let (n1, inv1) = triangular_norms1(self.r.as_ref());
        if !self.qr_keeps_all(n, n1, inv1) {
            return None;
        }
        self.q_formed = true;
        self.q_in_qh = true;
        self.factors = Factors::Qr;
        self.rank = n;
        self.scale = None;
        Some(LineInfo {
            rank: n,
            cond: n1 * inv1,
            used: Used::Qr,
        })
    }

    /// The thin `Q` of the current QR line, formed once (a Householder
    /// product of `k` columns): applying it is then a GEMM.
    fn form_q(&mut self) {
        if self.q_formed {
            return;
        }
        debug_assert!(!self.q_in_qh);
        thin_q(
            self.qr.as_ref(),
            self.qr_block.as_ref(),
            self.q.as_mut(),
            MemStack::new(&mut self.buf),
        );
        self.q_formed = true;
    }

    /// `Qᴴ` of the current tall QR line (formed if need be): where
    /// CholeskyQR2 left it, or the adjoint of the formed `Q`. Returned as a
    /// matrix and whether it is to be conjugated (`Qᴴ = conj(Qᵀ)`), for
    /// `matmul_with_conj`.
    fn q_adjoint(&mut self) -> (MatRef<'_, c64>, Conj) {
        if self.q_in_qh {
            return (self.qh.as_ref(), Conj::No);
        }
        self.form_q();
        (self.q.as_ref().transpose(), Conj::Yes)
    }

    /// Thin SVD of `c` with its vectors and the truncation of eq. 4.25.
    pub fn factor_svd(&mut self, c: MatRef<'_, c64>, line: usize) -> Result<LineInfo> {
        let k = self.m.min(self.n);
        self.factors = Factors::Svd;
        if k == 0 {
            self.rank = 0;
            return Ok(LineInfo {
                rank: 0,
                cond: 1.0,
                used: Used::Svd,
            });
        }
        self.scale = Pow2::of(c);
        let src = match self.scale {
            Some(p) => {
                p.scale_into(self.scaled.as_mut(), c);
                self.scaled.as_ref()
            }
            None => c,
        };
        let stack = MemStack::new(&mut self.buf);
        svd::svd(
            src,
            self.s.as_mut(),
            Some(self.u.as_mut()),
            Some(self.v.as_mut()),
            Par::Seq,
            stack,
            Default::default(),
        )
        .map_err(|_| FbsError::NoConvergence { line })?;
        Ok(self.read_singular_values(LineInfo {
            rank: 0,
            cond: 0.0,
            used: Used::Svd,
        }))
    }

    /// Copy the singular values out of faer's diagonal, apply the truncation.
    fn read_singular_values(&mut self, mut info: LineInfo) -> LineInfo {
        let k = self.m.min(self.n);
        let s = self.s.column_vector();
        let back = self.scale.map(Pow2::inverse);
        for i in 0..k {
            self.sv[i] = back.map_or(s[i].re, |b| b.apply(s[i].re));
        }
        self.rank = self.opts.truncation.kept(&self.sv);
        for i in 0..self.rank {
            self.inv_s[i] = 1.0 / s[i].re;
        }
        let smin = self.sv[k - 1];
        info.rank = self.rank;
        info.cond = if smin > 0.0 {
            self.sv[0] / smin
        } else {
            f64::INFINITY
        };
        info
    }

    /// LU of a square `c` with its 1-norm condition estimate; `None` if a
    /// pivot is exactly zero or not finite.
    fn factor_lu(&mut self, c: MatRef<'_, c64>) -> Option<LineInfo> {
        let norm1 = self.lu_with_norm1(c)?;
        Some(self.estimated(norm1))
    }

    /// LU of `c` held as the current factors, and `‖c‖₁`; `None` if a pivot
    /// is exactly zero or not finite.
    fn lu_with_norm1(&mut self, c: MatRef<'_, c64>) -> Option<f64> {
        self.lu_with(c, norm1_with)
    }

    /// LU of `c` held as the current factors, and `‖c‖₁` bracketed without
    /// square roots ([`Norm1Bounds`]); `None` if a pivot is exactly zero or
    /// not finite.
    fn lu_with_norm1_bounds(&mut self, c: MatRef<'_, c64>) -> Option<Norm1Bounds> {
        self.lu_with(c, |lu, _| Norm1Bounds::of(lu))
    }

    /// `c` copied into the factors, `norm` of that copy (with scratch of
    /// `2m` values), then the LU held as the current factors; `None` if a
    /// pivot is exactly zero or not finite.
    fn lu_with<T>(
        &mut self,
        c: MatRef<'_, c64>,
        norm: impl FnOnce(MatRef<'_, c64>, &mut [f64]) -> T,
    ) -> Option<T> {
        self.lu.copy_from(c);
        let value = norm(self.lu.as_ref(), &mut self.probe_tmp_re);
        if !self.factor_held_lu() {
            return None;
        }
        self.factors = Factors::Lu;
        self.rank = self.m;
        Some(value)
    }

    /// The report of the LU line held, with its 1-norm condition estimate.
    fn estimated(&mut self, norm1: f64) -> LineInfo {
        LineInfo {
            rank: self.m,
            cond: norm1 * self.inv_norm1_estimate(Estimate::Report),
            used: Used::Lu,
        }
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

    /// An LU without a condition estimate; the SVD where the line is
    /// numerically singular by its pivots: one zero or not finite, or the
    /// largest pivot modulus more than [`LU_SINGULAR_COND`] times the
    /// smallest (a pivot at rounding level of the others: the redundant
    /// constraints of a doubly connected DoF give one). The reported `cond`
    /// is NaN: not estimated.
    pub fn factor_lu_plain(&mut self, c: MatRef<'_, c64>, line: usize) -> Result<LineInfo> {
        if self.m == self.n && self.lu_in_place(c) && self.pivot_ratio <= LU_SINGULAR_COND {
            self.factors = Factors::Lu;
            self.rank = self.m;
            return Ok(LineInfo {
                rank: self.m,
                cond: f64::NAN,
                used: Used::Lu,
            });
        }
        self.factor_svd(c, line)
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

    /// LU of `c` into the workspace; whether every pivot is non-zero and
    /// finite. Records the ratio of the largest to the smallest pivot modulus.
    fn lu_in_place(&mut self, c: MatRef<'_, c64>) -> bool {
        self.lu.copy_from(c);
        self.factor_held_lu()
    }

    /// [`Self::lu_in_place`] of the matrix already copied into `lu`.
    fn factor_held_lu(&mut self) -> bool {
        if self.m <= crate::small_lu::MAX_DIM {
            crate::small_lu::lu_in_place(self.lu.as_mut(), &mut self.perm, &mut self.perm_inv);
        } else {
            let stack = MemStack::new(&mut self.buf);
            lu_factor::lu_in_place(
                self.lu.as_mut(),
                &mut self.perm,
                &mut self.perm_inv,
                Par::Seq,
                stack,
                Default::default(),
            );
        }
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for i in 0..self.m {
            let d = self.lu[(i, i)];
            let a = d.re.abs().max(d.im.abs());
            lo = lo.min(a);
            hi = hi.max(a);
            self.diag_inv[i] = cvec::recip(d);
        }
        // max(|re|, |im|) is within √2 of the modulus
        self.pivot_ratio = hi / lo * std::f64::consts::SQRT_2;
        self.min_pivot = lo;
        lo > 0.0 && hi.is_finite()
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

    /// Hager–Higham estimate of ‖C⁻¹‖₁ from the LU factors (LAPACK zlacn2),
    /// as far as `how` asks.
    fn inv_norm1_estimate(&mut self, how: Estimate) -> f64 {
        let n = self.m;
        let est = if n == 1 {
            1.0 / modulus(self.lu[(0, 0)])
        } else {
            self.hager_higham(how.iterations())
        };
        self.last_inv_norm1 = est;
        est
    }

    /// Hager's estimator (Higham, *Accuracy and Stability*, Alg. 15.4) with
    /// at most `iterations` iterations and zlacn2's alternating vector, which
    /// guards against a poor local maximum. The alternating vector is solved
    /// with the first probe, in one sweep of the factors.
    fn hager_higham(&mut self, iterations: usize) -> f64 {
        let n = self.m;
        let nf = n as f64;
        for i in 0..n {
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            self.probe[(i, 0)] = c64::new(1.0 / nf, 0.0);
            self.probe[(i, 1)] = c64::new(sign * (1.0 + i as f64 / (nf - 1.0)), 0.0);
        }
        self.lu_solve_probe_pair();
        let alt = 2.0 * (0..n).map(|i| modulus(self.probe[(i, 1)])).sum::<f64>() / (3.0 * nf);
        let mut est = self.probe_norm1();
        self.probe_to_signs();
        self.lu_solve_probe(true);
        let mut j = self.probe_argmax();
        for iter in 2..=iterations {
            for i in 0..n {
                self.probe[(i, 0)] = c64::new(if i == j { 1.0 } else { 0.0 }, 0.0);
            }
            self.lu_solve_probe(false);
            let new = self.probe_norm1();
            if new <= est {
                break;
            }
            est = new;
            if iter == iterations {
                break;
            }
            self.probe_to_signs();
            self.lu_solve_probe(true);
            let jlast = j;
            j = self.probe_argmax();
            if modulus(self.probe[(jlast, 0)]) == modulus(self.probe[(j, 0)]) {
                break;
            }
        }
        est.max(alt)
    }

    /// `probe ← C⁻¹ probe` (or `C⁻ᴴ probe`) from the packed factors of
    /// `P C = L U`, one vector: plain column sweeps over the factors, which
    /// for one right-hand side cost a fraction of a general triangular
    /// solve's set-up (the estimate does five to seven of them per line).
    fn lu_solve_probe(&mut self, adjoint: bool) {
        let b = self.probe.col_as_slice_mut(0);
        solve_vec(
            self.lu.as_ref(),
            &self.perm,
            &self.diag_inv,
            &mut self.probe_tmp,
            b,
            adjoint,
        );
    }

    /// Both columns of `probe` ← `C⁻¹ probe`, in one sweep of the factors.
    fn lu_solve_probe_pair(&mut self) {
        let (first, second) = self.probe.as_mut().split_at_col_mut(1);
        let (Some(b0), Some(b1)) = (
            first.col_mut(0).try_as_col_major_mut(),
            second.col_mut(0).try_as_col_major_mut(),
        ) else {
            unreachable!("the columns of a faer Mat are contiguous")
        };
        solve_vec_pair(
            self.lu.as_ref(),
            &self.perm,
            &self.diag_inv,
            &mut self.probe_tmp,
            [b0.as_slice_mut(), b1.as_slice_mut()],
        );
    }

    fn probe_norm1(&self) -> f64 {
        (0..self.m).map(|i| modulus(self.probe[(i, 0)])).sum()
    }

    fn probe_to_signs(&mut self) {
        for i in 0..self.m {
            let z = self.probe[(i, 0)];
            let a = modulus(z);
            self.probe[(i, 0)] = if a > f64::MIN_POSITIVE {
                z / a
            } else {
                c64::new(1.0, 0.0)
            };
        }
    }

    fn probe_argmax(&self) -> usize {
        let mut best = 0;
        let mut val = -1.0;
        for i in 0..self.m {
            let a = modulus(self.probe[(i, 0)]);
            if a > val {
                val = a;
                best = i;
            }
        }
        best
    }

    /// `w = Cc⁺ y` (for `Cc` m × n: `y` is m × q, `w` is n × q).
    pub fn solve_right(&mut self, y: MatRef<'_, c64>, mut w: MatMut<'_, c64>) {
        let q = y.ncols();
        match self.factors {
            Factors::Lu if q <= crate::small_lu::MAX_RHS => {
                crate::small_lu::solve(self.lu.as_ref(), &self.perm, y, w, &mut self.rhs_rows);
            }
            Factors::Lu => {
                w.copy_from(y);
                let stack = MemStack::new(&mut self.buf);
                let perm = unsafe { PermRef::new_unchecked(&self.perm, &self.perm_inv, self.m) };
                lu_solve::solve_in_place_with_conj(
                    self.lu.as_ref(),
                    self.lu.as_ref(),
                    perm,
                    Conj::No,
                    w,
                    Par::Seq,
                    stack,
                );
            }
            Factors::Qr if self.m > self.n && !self.q_formed && self.reflect_right(q) => {
                // R⁻¹ (Qᴴ y), Qᴴ y by the reflectors themselves
                let mut t = self.qy.as_mut().subcols_mut(0, q);
                t.copy_from(y);
                householder::apply_block_householder_sequence_transpose_on_the_left_in_place_with_conj(
                    self.qr.as_ref(),
                    self.qr_block.as_ref(),
                    Conj::Yes,
                    t.rb_mut(),
                    Par::Seq,
                    MemStack::new(&mut self.buf),
                );
                w.copy_from(t.rb().subrows(0, self.n));
                solve_upper_triangular_in_place(self.r.as_ref(), w, Par::Seq);
            }
            Factors::Qr if self.m > self.n => {
                // R⁻¹ (Qᴴ y)
                let (qa, conj) = self.q_adjoint();
                matmul_with_conj(
                    w.rb_mut(),
                    Accum::Replace,
                    qa,
                    conj,
                    y,
                    Conj::No,
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                solve_upper_triangular_in_place(self.r.as_ref(), w, Par::Seq);
            }
            Factors::Qr => {
                // Q (R⁻ᴴ y)
                self.form_q();
                let mut t = self.tmp.as_mut().submatrix_mut(0, 0, self.m, q);
                t.copy_from(y);
                solve_lower_triangular_in_place(self.r.as_ref().adjoint(), t.rb_mut(), Par::Seq);
                matmul(
                    w,
                    Accum::Replace,
                    self.q.as_ref(),
                    t.rb(),
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
            }
            Factors::Svd => {
                let r = self.rank;
                if r == 0 {
                    w.fill(c64::new(0.0, 0.0));
                    return;
                }
                let (m, n) = (self.m, self.n);
                if n * r * m + n * m * q < r * q * (m + n) {
                    self.form_pinv();
                    matmul(
                        w,
                        Accum::Replace,
                        self.pinv.as_ref(),
                        y,
                        c64::new(1.0, 0.0),
                        Par::Seq,
                    );
                    return;
                }
                let mut t = self.tmp.as_mut().submatrix_mut(0, 0, r, q);
                matmul(
                    t.rb_mut(),
                    Accum::Replace,
                    self.u.as_ref().subcols(0, r).adjoint(),
                    y,
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                for i in 0..r {
                    let g = self.inv_s[i];
                    for j in 0..q {
                        t[(i, j)] *= g;
                    }
                }
                matmul(
                    w.rb_mut(),
                    Accum::Replace,
                    self.v.as_ref().subcols(0, r),
                    t.rb(),
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                if let Some(p) = self.scale {
                    p.scale_in_place(w);
                }
            }
        }
    }

    /// Whether `Qᴴ y` for `q` columns of a tall QR line is cheaper through
    /// the reflectors (about `(2m − n) n q` multiply-adds) than by forming
    /// `Q` (`(m − n/3) n²`) and a GEMM (`m n q`).
    fn reflect_right(&self, q: usize) -> bool {
        let (m, n, q) = (self.m as f64, self.n as f64, q as f64);
        (2.0 * m - n) * n * q < (m - n / 3.0) * n * n + m * n * q
    }

    /// `w = x Cc⁺` (for `Cc` m × n: `x` is p × n, `w` is p × m).
    pub fn solve_left(&mut self, x: MatRef<'_, c64>, mut w: MatMut<'_, c64>) {
        let p = x.nrows();
        match self.factors {
            Factors::Lu => {
                // w C = x  ⇔  Cᵀ wᵀ = xᵀ
                w.copy_from(x);
                let stack = MemStack::new(&mut self.buf);
                let perm = unsafe { PermRef::new_unchecked(&self.perm, &self.perm_inv, self.m) };
                lu_solve::solve_transpose_in_place_with_conj(
                    self.lu.as_ref(),
                    self.lu.as_ref(),
                    perm,
                    Conj::No,
                    w.transpose_mut(),
                    Par::Seq,
                    stack,
                );
            }
            Factors::Qr if self.m > self.n => {
                // (x R⁻¹) Qᴴ: t R = x is Rᵀ tᵀ = xᵀ
                let mut tmp = std::mem::replace(&mut self.tmp, Mat::zeros(0, 0));
                let mut t = tmp.as_mut().submatrix_mut(0, 0, self.n, p);
                t.copy_from(x.transpose());
                solve_lower_triangular_in_place(self.r.as_ref().transpose(), t.rb_mut(), Par::Seq);
                let (qa, conj) = self.q_adjoint();
                matmul_with_conj(
                    w,
                    Accum::Replace,
                    t.rb().transpose(),
                    Conj::No,
                    qa,
                    conj,
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                self.tmp = tmp;
            }
            Factors::Qr => {
                // (x Q) R⁻ᴴ: w Rᴴ = s is conj(R) wᵀ = sᵀ
                self.form_q();
                matmul(
                    w.rb_mut(),
                    Accum::Replace,
                    x,
                    self.q.as_ref(),
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                solve_upper_triangular_in_place(
                    self.r.as_ref().conjugate(),
                    w.transpose_mut(),
                    Par::Seq,
                );
            }
            Factors::Svd => {
                let r = self.rank;
                if r == 0 {
                    w.fill(c64::new(0.0, 0.0));
                    return;
                }
                let (m, n) = (self.m, self.n);
                if n * r * m + p * n * m < p * r * (n + m) {
                    self.form_pinv();
                    matmul(
                        w,
                        Accum::Replace,
                        x,
                        self.pinv.as_ref(),
                        c64::new(1.0, 0.0),
                        Par::Seq,
                    );
                    return;
                }
                // tmp is k × max_rhs; use its transpose as the p × r buffer.
                let mut t = self.tmp.as_mut().submatrix_mut(0, 0, r, p).transpose_mut();
                matmul(
                    t.rb_mut(),
                    Accum::Replace,
                    x,
                    self.v.as_ref().subcols(0, r),
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                for j in 0..r {
                    let g = self.inv_s[j];
                    for i in 0..p {
                        t[(i, j)] *= g;
                    }
                }
                matmul(
                    w.rb_mut(),
                    Accum::Replace,
                    t.rb(),
                    self.u.as_ref().subcols(0, r).adjoint(),
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                if let Some(p) = self.scale {
                    p.scale_in_place(w);
                }
            }
        }
    }

    /// The full pseudo-inverse `Cc⁺ = V_r Σ_r⁻¹ U_rᴴ` (n × m) of an SVD line.
    pub fn pinv_into(&mut self, out: MatMut<'_, c64>) {
        let r = self.rank;
        let mut out = out;
        if self.factors == Factors::Lu {
            // Nothing truncated: the pseudo-inverse is the inverse.
            let stack = MemStack::new(&mut self.buf);
            let perm = unsafe { PermRef::new_unchecked(&self.perm, &self.perm_inv, self.m) };
            lu_inverse::inverse(
                out,
                self.lu.as_ref(),
                self.lu.as_ref(),
                perm,
                Par::Seq,
                stack,
            );
            return;
        }
        if self.factors == Factors::Qr {
            if self.m > self.n {
                // R⁻¹ Qᴴ
                match self.q_adjoint() {
                    (qa, Conj::No) => out.copy_from(qa),
                    (qa, Conj::Yes) => out.copy_from(qa.conjugate()),
                }
                solve_upper_triangular_in_place(self.r.as_ref(), out, Par::Seq);
            } else {
                // Q R⁻ᴴ
                self.form_q();
                out.copy_from(self.q.as_ref());
                solve_upper_triangular_in_place(
                    self.r.as_ref().conjugate(),
                    out.transpose_mut(),
                    Par::Seq,
                );
            }
            return;
        }
        if r == 0 {
            out.fill(c64::new(0.0, 0.0));
            return;
        }
        // Σ_r⁻¹ U_rᴴ = (U_r Σ_r⁻¹)ᴴ since Σ is real.
        for j in 0..r {
            let g = self.inv_s[j];
            for i in 0..self.m {
                self.scaled_u[(i, j)] = self.u[(i, j)] * g;
            }
        }
        matmul(
            out.rb_mut(),
            Accum::Replace,
            self.v.as_ref().subcols(0, r),
            self.scaled_u.as_ref().subcols(0, r).adjoint(),
            c64::new(1.0, 0.0),
            Par::Seq,
        );
        if let Some(p) = self.scale {
            p.scale_in_place(out);
        }
    }

    /// `Cc⁺` into the internal buffer.
    fn form_pinv(&mut self) {
        let mut p = std::mem::replace(&mut self.pinv, Mat::zeros(0, 0));
        self.pinv_into(p.as_mut());
        self.pinv = p;
    }
}

/// `b ← C⁻¹ b` (or `C⁻ᴴ b`) for one vector from the packed factors `lu`
/// of `P C = L U` and `1/u_ii` (`dinv`; `t`: scratch of the same length),
/// compiled for the widest vector unit the processor has.
fn solve_vec(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: &mut [c64],
    adjoint: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if cvec::level() == cvec::AVX2 {
        // SAFETY: the features were detected at run time.
        return unsafe { solve_vec_avx2(lu, perm, dinv, t, b, adjoint) };
    }
    solve_vec_generic::<{ cvec::PORTABLE }>(lu, perm, dinv, t, b, adjoint)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn solve_vec_avx2(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: &mut [c64],
    adjoint: bool,
) {
    solve_vec_generic::<{ cvec::AVX2 }>(lu, perm, dinv, t, b, adjoint)
}

/// `L`: the kernel level the caller is compiled for ([`cvec::level`]).
#[inline(always)]
fn solve_vec_generic<const L: u8>(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: &mut [c64],
    adjoint: bool,
) {
    let n = b.len();
    let col = |j: usize| -> &[c64] {
        // SAFETY: the factors are a column-major n × n matrix (unit row stride).
        unsafe { std::slice::from_raw_parts(lu.ptr_at(0, j), n) }
    };
    if !adjoint {
        forward_sweeps::<L, 1>(lu, perm, dinv, [&mut t[..n]], [b]);
    } else {
        // Cᴴ = Uᴴ Lᴴ P: Uᴴ w = b, Lᴴ v = w, x = Pᵀ v
        for j in 0..n {
            let c = col(j);
            let dot = cvec::dot_conj_for::<L>(&c[..j], &b[..j]);
            b[j] = (b[j] - dot) * dinv[j].conj();
        }
        for j in (0..n).rev() {
            let dot = cvec::dot_conj_for::<L>(&col(j)[j + 1..n], &b[j + 1..n]);
            b[j] -= dot;
        }
        for i in 0..n {
            t[perm[i]] = b[i];
        }
        b.copy_from_slice(&t[..n]);
    }
}

/// `b ← C⁻¹ b` for two vectors at once ([`solve_vec`]'s forward sweeps):
/// each column of the factors is read from L2 once, for the first vector,
/// and from L1 for the second. `t`: scratch of twice the length.
fn solve_vec_pair(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: [&mut [c64]; 2],
) {
    #[cfg(target_arch = "x86_64")]
    if cvec::level() == cvec::AVX2 {
        // SAFETY: the features were detected at run time.
        return unsafe { solve_vec_pair_avx2(lu, perm, dinv, t, b) };
    }
    solve_vec_pair_generic::<{ cvec::PORTABLE }>(lu, perm, dinv, t, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn solve_vec_pair_avx2(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: [&mut [c64]; 2],
) {
    solve_vec_pair_generic::<{ cvec::AVX2 }>(lu, perm, dinv, t, b)
}

#[inline(always)]
fn solve_vec_pair_generic<const L: u8>(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: &mut [c64],
    b: [&mut [c64]; 2],
) {
    let n = b[0].len();
    let (t0, t1) = t[..2 * n].split_at_mut(n);
    forward_sweeps::<L, 2>(lu, perm, dinv, [t0, t1], b);
}

/// `b_k ← C⁻¹ b_k = U⁻¹ L⁻¹ P b_k` for `N` vectors from the packed factors
/// (`dinv`: `1/u_ii`; `t`: scratch of the same length per vector), column
/// sweeps: each column of the factors serves every vector while it is in
/// L1. A column whose multipliers are all zero is skipped (the estimate's
/// unit vectors start with zeros: nothing to sweep).
#[inline(always)]
fn forward_sweeps<const L: u8, const N: usize>(
    lu: MatRef<'_, c64>,
    perm: &[usize],
    dinv: &[c64],
    t: [&mut [c64]; N],
    b: [&mut [c64]; N],
) {
    let n = b[0].len();
    assert!(dinv.len() >= n && perm.len() >= n);
    assert!(b.iter().all(|b| b.len() == n) && t.iter().all(|t| t.len() == n));
    let col = |j: usize| -> &[c64] {
        // SAFETY: the factors are a column-major n × n matrix (unit row stride).
        unsafe { std::slice::from_raw_parts(lu.ptr_at(0, j), n) }
    };
    let zero = c64::new(0.0, 0.0);
    let mut t = t;
    for (t, b) in t.iter_mut().zip(&b) {
        for i in 0..n {
            t[i] = b[perm[i]];
        }
    }
    // L U x = P b
    for j in 0..n {
        let c = &col(j)[j + 1..n];
        let z: [c64; N] = std::array::from_fn(|k| t[k][j]);
        if z.iter().all(|&z| z == zero) {
            continue;
        }
        for (t, &z) in t.iter_mut().zip(&z) {
            cvec::axpy_neg_for::<L>(&mut t[j + 1..n], c, z);
        }
    }
    for j in (0..n).rev() {
        let c = &col(j)[..j];
        for t in t.iter_mut() {
            let z = t[j] * dinv[j];
            t[j] = z;
            cvec::axpy_neg_for::<L>(&mut t[..j], c, z);
        }
    }
    for (t, b) in t.iter().zip(b) {
        b.copy_from_slice(t);
    }
}

/// `κ₁(R) = ‖R‖₁ ‖R⁻¹‖₁`, the inverse's norm by Hager's estimator (Higham,
/// *Accuracy and Stability*, Alg. 15.4): a few triangular solves of `n²`.
pub fn triangular_cond1(r: MatRef<'_, c64>) -> f64 {
    let (norm1, inv1) = triangular_norms1(r);
    norm1 * inv1
}

/// `(‖R‖₁, ‖R⁻¹‖₁)` of an upper triangular `R`, the second by Hager's
/// estimator (see [`triangular_cond1`]); `‖R⁻¹‖₁ = ∞` for a zero pivot.
pub fn triangular_norms1(r: MatRef<'_, c64>) -> (f64, f64) {
    let n = r.nrows();
    if n == 0 {
        return (1.0, 1.0);
    }
    // (moduli by `modulus`: a plain square root where no part over- or underflows)
    let norm1 = (0..n)
        .map(|j| (0..=j).map(|i| modulus(r[(i, j)])).sum::<f64>())
        .fold(0.0, f64::max);
    if (0..n).any(|i| r[(i, i)] == c64::new(0.0, 0.0)) {
        return (norm1, f64::INFINITY);
    }
    // one buffer for the estimator's vectors x, y, z and the alternative
    let mut w = Mat::<c64>::zeros(n, 4);
    let norm1_of = |v: faer::ColRef<'_, c64>| v.iter().map(|&z| modulus(z)).sum::<f64>();
    w.col_mut(0).fill(c64::new(1.0 / n as f64, 0.0));
    let mut est = 0.0f64;
    let mut last_j = usize::MAX;
    for _ in 0..5 {
        let (x, mut rest) = w.as_mut().split_at_col_mut(1);
        let (mut y, mut z) = rest.rb_mut().split_at_col_mut(1);
        y.copy_from(x.rb());
        solve_upper_triangular_in_place(r, y.rb_mut(), Par::Seq);
        let y1 = norm1_of(y.rb().col(0));
        if !y1.is_finite() {
            return (norm1, f64::INFINITY);
        }
        if y1 <= est {
            break;
        }
        est = y1;
        let mut z = z.rb_mut().subcols_mut(0, 1);
        for i in 0..n {
            let v = y[(i, 0)];
            let a = modulus(v);
            z[(i, 0)] = if a > 0.0 { v / a } else { c64::new(1.0, 0.0) };
        }
        solve_lower_triangular_in_place(r.adjoint(), z.rb_mut(), Par::Seq);
        let (j, zmax) = (0..n)
            .map(|i| (i, modulus(z[(i, 0)])))
            .fold((0, -1.0), |a, b| if b.1 > a.1 { b } else { a });
        let ztx: f64 = (0..n).map(|i| (z[(i, 0)].conj() * x[(i, 0)]).re).sum();
        if zmax <= ztx || j == last_j {
            break;
        }
        last_j = j;
        let mut x = x;
        x.fill(c64::new(0.0, 0.0));
        x[(j, 0)] = c64::new(1.0, 0.0);
    }
    // Higham's alternative vector guards against the estimator's worst cases
    let mut alt = w.as_mut().subcols_mut(3, 1);
    for i in 0..n {
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        alt[(i, 0)] = c64::new(sign * (1.0 + i as f64 / (n.max(2) - 1) as f64), 0.0);
    }
    solve_upper_triangular_in_place(r, alt.rb_mut(), Par::Seq);
    let alt1 = norm1_of(alt.rb().col(0)) * 2.0 / (3.0 * n as f64);
    (norm1, est.max(alt1))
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

/// CholeskyQR2 of a tall `a` (`m × n`; Yamamoto et al., ETNA 44, 2015):
/// `G = AᴴA = L₁L₁ᴴ`, `Q₁ᴴ = L₁⁻¹Aᴴ`, `Q₁ᴴQ₁ = L₂L₂ᴴ`, `Qᴴ = L₂⁻¹Q₁ᴴ` into
/// `qh` (`n × m`), the factors in `l1`, `l2` (`R = L₂ᴴL₁ᴴ`): GEMMs and two
/// small Cholesky factors instead of Householder reflections. After the
/// first factor, `R₁ = L₁ᴴ` (written into `r1`, its condition that of `A`
/// to rounding) must pass [`CHOLQR2_COND`] — orthogonality to rounding —
/// and the caller's `accept(‖R₁‖₁, ‖R₁⁻¹‖₁)`. Returns `κ̂₁(R₁)`, or `None`
/// where a factor fails or a check refuses (nothing usable written).
/// `scratch`: an `n × m` and an `n × n` buffer. The one CholeskyQR2 of the
/// kernels and of the force inversion.
#[allow(clippy::too_many_arguments)]
pub fn cholqr2(
    a: MatRef<'_, c64>,
    mut l1: MatMut<'_, c64>,
    mut l2: MatMut<'_, c64>,
    qh: MatMut<'_, c64>,
    mut r1: MatMut<'_, c64>,
    scratch: (MatMut<'_, c64>, MatMut<'_, c64>),
    stack: &mut MemStack,
    accept: impl FnOnce(f64, f64) -> bool,
) -> Option<f64> {
    let one = c64::new(1.0, 0.0);
    let n = a.ncols();
    let reg0 = LltRegularization {
        dynamic_regularization_delta: 0.0,
        dynamic_regularization_epsilon: 0.0,
    };
    // the Grams' lower halves only: the Cholesky factor reads no more
    lower_gram(l1.rb_mut(), a.adjoint());
    cholesky_in_place(l1.rb_mut(), reg0, Par::Seq, stack, Default::default()).ok()?;
    zero_strict_upper(l1.rb_mut());
    r1.copy_from(l1.rb().adjoint());
    let (n1, inv1) = triangular_norms1(r1.rb());
    let kappa1 = n1 * inv1;
    if !(kappa1.is_finite() && 10.0 * n as f64 * kappa1 <= CHOLQR2_COND && accept(n1, inv1)) {
        return None;
    }
    // Q₁ᴴ = L₁⁻¹ Aᴴ by a triangular solve: backward stable, which the
    // second pass needs of the first
    let (mut q1, mut inv_l2) = scratch;
    q1.copy_from(a.adjoint());
    solve_lower_triangular_in_place(l1.rb(), q1.rb_mut(), Par::Seq);
    lower_gram(l2.rb_mut(), q1.rb());
    cholesky_in_place(l2.rb_mut(), reg0, Par::Seq, stack, Default::default()).ok()?;
    zero_strict_upper(l2.rb_mut());
    // Qᴴ = L₂⁻¹ Q₁ᴴ: L₂ is the identity to O(κ²ε), so its explicit inverse
    // and a GEMM (several times the triangular solve's rate) lose nothing
    invert_lower_triangular(inv_l2.rb_mut(), l2.rb(), Par::Seq);
    zero_strict_upper(inv_l2.rb_mut());
    matmul(qh, Accum::Replace, inv_l2.rb(), q1.rb(), one, Par::Seq);
    Some(kappa1)
}

/// The lower half (diagonal included) of `g = h hᴴ`; the strict upper
/// half is left as it was.
fn lower_gram<H: faer::traits::Conjugate<Canonical = c64>>(g: MatMut<'_, c64>, h: MatRef<'_, H>) {
    use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
    tri_matmul(
        g,
        BlockStructure::TriangularLower,
        Accum::Replace,
        h,
        BlockStructure::Rectangular,
        h.adjoint(),
        BlockStructure::Rectangular,
        c64::new(1.0, 0.0),
        Par::Seq,
    );
}

/// Zero the strictly upper part of a (Cholesky) factor faer leaves unspecified.
pub fn zero_strict_upper(mut l: MatMut<'_, c64>) {
    for j in 1..l.ncols() {
        for i in 0..j.min(l.nrows()) {
            l[(i, j)] = c64::new(0.0, 0.0);
        }
    }
}

/// The 1-norm (largest column sum of moduli) of a matrix.
///
/// Summed along the unit stride with `√(re² + im²)` (vectorised); only a
/// result that over- or underflows is summed again with [`modulus`].
pub fn norm1(c: MatRef<'_, c64>) -> f64 {
    norm1_with(c, &mut vec![0.0; c.ncols()])
}

/// [`norm1`] with the caller's scratch of at least `c.ncols()` column sums.
pub fn norm1_with(c: MatRef<'_, c64>, sums: &mut [f64]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if cvec::level() == cvec::AVX2 {
        // SAFETY: the features are present.
        return unsafe { norm1_avx2(c, sums) };
    }
    norm1_generic(c, sums)
}

/// [`norm1_with`] compiled with AVX2: the square roots four at a time (the
/// generic build takes them two at a time, a third of the certified path's
/// cost at m = 60).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn norm1_avx2(c: MatRef<'_, c64>, sums: &mut [f64]) -> f64 {
    norm1_generic(c, sums)
}

#[inline(always)]
fn norm1_generic(c: MatRef<'_, c64>, sums: &mut [f64]) -> f64 {
    let (m, n) = c.shape();
    let quick = |z: &c64| (z.re * z.re + z.im * z.im).sqrt();
    let fast = if c.col_stride() == 1 && m > 0 {
        // row-major: accumulate the column sums row by row
        let sums = &mut sums[..n];
        sums.fill(0.0);
        for i in 0..m {
            // SAFETY: row i of a matrix with unit column stride is n consecutive values.
            let row = unsafe { std::slice::from_raw_parts(c.ptr_at(i, 0), n) };
            sums.iter_mut().zip(row).for_each(|(s, z)| *s += quick(z));
        }
        sums.iter().copied().fold(0.0, f64::max)
    } else if c.row_stride() == 1 && n > 0 {
        (0..n)
            .map(|j| {
                // SAFETY: column j of a matrix with unit row stride is m consecutive values.
                let col = unsafe { std::slice::from_raw_parts(c.ptr_at(0, j), m) };
                // four partial sums: a sequential float sum does not vectorise
                let mut acc = [0.0f64; 4];
                let chunks = col.chunks_exact(4);
                let rest: f64 = chunks.remainder().iter().map(quick).sum();
                for ch in chunks {
                    for k in 0..4 {
                        acc[k] += quick(&ch[k]);
                    }
                }
                acc.iter().sum::<f64>() + rest
            })
            .fold(0.0, f64::max)
    } else {
        f64::NAN
    };
    if fast.is_normal() && fast < f64::MAX / 4.0 && fast > 1e-150 {
        return fast;
    }
    (0..n)
        .map(|j| (0..m).map(|i| modulus(c[(i, j)])).sum::<f64>())
        .fold(0.0, f64::max)
}

/// (Defined with the other complex scalar helpers, in `cvec`.)
pub use crate::cvec::modulus;

#[cfg(test)]
mod probe {
    use super::*;
    use faer::Mat;

    fn rand_mat(m: usize, n: usize, seed: u64) -> Mat<c64> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / (1u64 << 53) as f64 - 0.5
        };
        Mat::from_fn(m, n, |_, _| c64::new(next(), next()))
    }

    /// The inverse by faer's own LU: a reference independent of the
    /// factorizer (and of `small_lu`) under test.
    fn dense_inverse(a: &Mat<c64>) -> Mat<c64> {
        use faer::linalg::solvers::DenseSolveCore;
        a.partial_piv_lu().inverse()
    }

    /// Every use of the LU factors — `Cc⁻¹ y` (few and many columns),
    /// `x Cc⁻¹` and the inverse (the probe solves: the next test) — equals
    /// faer's own LU inverse, on both sides of the size where the
    /// factorisation passes from `small_lu` (unblocked, then recursive) to
    /// faer's LU.
    #[test]
    fn lu_factors_serve_every_solve_across_the_small_lu_cutover() {
        let cut = crate::small_lu::MAX_DIM;
        for n in [5usize, 33, 100, cut, cut + 1, cut + 9] {
            let a = rand_mat(n, n, n as u64 + 11);
            let inv = dense_inverse(&a);
            let opts = SolveOptions {
                method: Method::Lu,
                ..Default::default()
            };
            let mut f = Factorizer::new(n, n, 12, opts).unwrap();
            f.factor(a.as_ref(), 0).unwrap();
            assert!(f.holds_lu(), "n {n}");
            let close = |got: MatRef<'_, c64>, want: &Mat<c64>, what: &str| {
                let err = (got - want).norm_l2() / want.norm_l2();
                assert!(err < 1e-11, "n {n} {what}: {err:e}");
            };
            for q in [1usize, 6, 12] {
                let y = rand_mat(n, q, 5);
                let mut w = Mat::<c64>::zeros(n, q);
                f.solve_right(y.as_ref(), w.as_mut());
                close(w.as_ref(), &(&inv * &y), "solve_right");
                let x = rand_mat(q, n, 6);
                let mut w = Mat::<c64>::zeros(q, n);
                f.solve_left(x.as_ref(), w.as_mut());
                close(w.as_ref(), &(&x * &inv), "solve_left");
            }
            let mut p = Mat::<c64>::zeros(n, n);
            f.pinv_into(p.as_mut());
            close(p.as_ref(), &inv, "inverse");
        }
    }

    #[test]
    fn probe_solves_match_the_inverse() {
        // 100: the recursive small LU; MAX_DIM + 1: faer's LU
        for n in [1usize, 2, 7, 31, 100, crate::small_lu::MAX_DIM + 1] {
            let a = rand_mat(n, n, n as u64 + 3);
            let inv = dense_inverse(&a);
            let mut f = Factorizer::new(n, n, 1, SolveOptions::default()).unwrap();
            assert!(f.lu_in_place(a.as_ref()));
            let b = rand_mat(n, 1, 7);
            for adjoint in [false, true] {
                f.probe
                    .col_as_slice_mut(0)
                    .copy_from_slice(b.col_as_slice(0));
                f.lu_solve_probe(adjoint);
                let op = if adjoint {
                    inv.adjoint().to_owned()
                } else {
                    inv.clone()
                };
                let want = &op * &b;
                let err = (0..n)
                    .map(|i| (f.probe[(i, 0)] - want[(i, 0)]).norm())
                    .fold(0.0, f64::max);
                assert!(
                    err < 1e-10 * want.norm_max().max(1.0),
                    "n {n} adjoint {adjoint}: {err}"
                );
            }
        }
    }

    #[test]
    fn condition_estimate_brackets_the_true_norm() {
        for (k, n) in [(0u64, 5usize), (1, 30), (2, 60), (3, 61)] {
            let mut a = rand_mat(n, n, 100 + k);
            // a graded, ill-conditioned variant as well
            for scale in [1.0f64, 1e-6] {
                for j in 0..n {
                    for i in 0..n {
                        a[(i, j)] *= c64::new(scale.powf(j as f64 / n as f64), 0.0);
                    }
                }
                let exact = norm1(a.as_ref()) * norm1(dense_inverse(&a).as_ref());
                let mut f = Factorizer::new(n, n, 1, SolveOptions::default()).unwrap();
                let est = f.factor_lu(a.as_ref()).unwrap().cond;
                assert!(
                    est <= exact * (1.0 + 1e-9),
                    "n {n}: estimate {est} above {exact}"
                );
                assert!(
                    est >= exact / 10.0,
                    "n {n}: estimate {est} far below {exact}"
                );
                assert_eq!(norm1(a.as_ref()), {
                    let mut sums = vec![0.0; n];
                    norm1_with(a.as_ref().transpose().transpose(), &mut sums)
                });
                // the certificate's one-iteration estimate of ‖C⁻¹‖₁: a lower
                // bound, not far below, never above the five-iteration one
                let inv_exact = norm1(dense_inverse(&a).as_ref());
                let report = f.inv_norm1_estimate(Estimate::Report);
                let cert = f.inv_norm1_estimate(Estimate::Certificate);
                assert!(
                    cert <= report && report <= inv_exact * (1.0 + 1e-9),
                    "n {n}: certificate {cert}, report {report}, exact {inv_exact}"
                );
                assert!(
                    cert >= inv_exact / 10.0,
                    "n {n}: certificate {cert} far below {inv_exact}"
                );
            }
        }
    }

    /// `‖C‖₁ ∈ [lo, hi]` with `hi ≤ √2 ‖C‖₁`, at both ends: real entries
    /// (`hi` exact), entries of equal real and imaginary parts (`lo` exact).
    #[test]
    fn norm1_bounds_bracket_the_norm() {
        for n in [1usize, 3, 8, 17, 60] {
            let a = rand_mat(n, n, 40 + n as u64);
            let real = Mat::<c64>::from_fn(n, n, |i, j| c64::new(a[(i, j)].re, 0.0));
            let diag = Mat::<c64>::from_fn(n, n, |i, j| c64::new(a[(i, j)].re, a[(i, j)].re));
            for (what, c) in [("random", &a), ("real", &real), ("re = im", &diag)] {
                let exact = norm1(c.as_ref());
                let b = Norm1Bounds::of(c.as_ref());
                let tol = 1e-14 * exact;
                assert!(
                    b.lo <= exact + tol && exact <= b.hi + tol,
                    "n {n} {what}: {} ≤ {exact} ≤ {}",
                    b.lo,
                    b.hi
                );
                assert!(b.hi <= std::f64::consts::SQRT_2 * exact + tol);
                match what {
                    "real" => assert!((b.hi - exact).abs() <= tol, "n {n}: {} vs {exact}", b.hi),
                    "re = im" => assert!((b.lo - exact).abs() <= tol, "n {n}: {} vs {exact}", b.lo),
                    _ => {}
                }
            }
        }
    }

    /// The pair solve of the estimate's first sweep is two single solves.
    #[test]
    fn probe_pair_solve_is_two_single_solves() {
        for n in [1usize, 2, 5, 30, 33] {
            let a = rand_mat(n, n, 60 + n as u64);
            let mut f = Factorizer::new(n, n, 1, SolveOptions::default()).unwrap();
            assert!(f.lu_in_place(a.as_ref()));
            let b = rand_mat(n, 2, 61);
            let mut want = b.clone();
            for k in 0..2 {
                f.probe
                    .col_as_slice_mut(0)
                    .copy_from_slice(b.col_as_slice(k));
                f.lu_solve_probe(false);
                want.col_as_slice_mut(k)
                    .copy_from_slice(f.probe.col_as_slice(0));
            }
            f.probe.copy_from(&b);
            f.lu_solve_probe_pair();
            let err = (&f.probe - &want).norm_max();
            assert!(err <= 1e-12 * want.norm_max(), "n {n}: {err}");
        }
    }

    /// The certificate's pieces on one hot matrix, best of 30 batches (the
    /// VM's slow phases do not last a batch):
    /// `cargo test --release -p fbsfast-core certificate_timing -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn certificate_timing() {
        for m in [30usize, 60, 120] {
            let a = rand_mat(m, m, 7);
            let mut f = Factorizer::new(m, m, 6, SolveOptions::default()).unwrap();
            assert!(f.lu_in_place(a.as_ref()));
            let reps = (400_000 / (m * m)).max(20);
            let best = |f: &mut Factorizer, g: &mut dyn FnMut(&mut Factorizer)| {
                (0..30)
                    .map(|_| {
                        let t = std::time::Instant::now();
                        for _ in 0..reps {
                            g(f);
                        }
                        t.elapsed().as_secs_f64() * 1e6 / reps as f64
                    })
                    .fold(f64::INFINITY, f64::min)
            };
            let one = best(&mut f, &mut |f| {
                f.probe.fill(c64::new(1.0, 0.0));
                f.lu_solve_probe(false);
            });
            let adj = best(&mut f, &mut |f| {
                f.probe.fill(c64::new(1.0, 0.0));
                f.lu_solve_probe(true);
            });
            let pair = best(&mut f, &mut |f| {
                f.probe.fill(c64::new(1.0, 0.0));
                f.lu_solve_probe_pair();
            });
            let cert = best(&mut f, &mut |f| {
                std::hint::black_box(f.inv_norm1_estimate(Estimate::Certificate));
            });
            let report = best(&mut f, &mut |f| {
                std::hint::black_box(f.inv_norm1_estimate(Estimate::Report));
            });
            let bounds = best(&mut f, &mut |f| {
                std::hint::black_box(Norm1Bounds::of(f.lu.as_ref()));
            });
            let exact = best(&mut f, &mut |f| {
                std::hint::black_box(norm1_with(f.lu.as_ref(), &mut f.probe_tmp_re));
            });
            // the coupling's Cc is row-major: its copy into the factors transposes
            let rm = a.transpose().to_owned();
            let transposing = best(&mut f, &mut |f| {
                f.lu.copy_from(rm.as_ref().transpose());
            });
            let straight = best(&mut f, &mut |f| {
                f.lu.copy_from(a.as_ref());
            });
            println!("m={m}: copy into the factors: from row-major {transposing:.2} us, column-major {straight:.2}");
            println!(
                "m={m}: probe solve {one:.2} us, adjoint {adj:.2}, pair {pair:.2}; \
                 estimate: certificate {cert:.2}, report {report:.2}; \
                 ‖C‖₁ bounds {bounds:.2}, exact {exact:.2}"
            );
        }
    }

    /// Where the time of a small-interface line goes (issue 17):
    /// `cargo test --release -p fbsfast-core small_lu_timing -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn small_lu_timing() {
        for m in [30usize, 60, 120] {
            let q = 6;
            let lines: Vec<Mat<c64>> = (0..64).map(|k| rand_mat(m, m, k as u64)).collect();
            let y = rand_mat(m, q, 99);
            let x = rand_mat(201, m, 98);
            let mut w = Mat::<c64>::zeros(m, q);
            let mut out = Mat::<c64>::zeros(201, q);
            let n = (2_000_000 / (m * m)).max(200);
            let time = |f: &mut dyn FnMut(usize)| {
                let t = std::time::Instant::now();
                for k in 0..n {
                    f(k);
                }
                t.elapsed().as_secs_f64() * 1e6 / n as f64
            };
            for (name, method) in [("lu", Method::Lu), ("svd", Method::Svd)] {
                let opts = SolveOptions {
                    method,
                    ..Default::default()
                };
                let mut f = Factorizer::new(m, m, q, opts).unwrap();
                let t_factor = time(&mut |k| {
                    f.factor(lines[k % 64].as_ref(), k).unwrap();
                });
                let t_lu = time(&mut |k| {
                    f.lu_in_place(lines[k % 64].as_ref());
                });
                let t_est = time(&mut |_| {
                    f.inv_norm1_estimate(Estimate::Report);
                });
                let t_cert = time(&mut |_| {
                    f.inv_norm1_estimate(Estimate::Certificate);
                });
                let t_bounds = time(&mut |k| {
                    std::hint::black_box(Norm1Bounds::of(lines[k % 64].as_ref()));
                });
                println!(
                    "m={m}: certificate's estimate {t_cert:.2} us, norm1 bounds {t_bounds:.2} us"
                );
                let t_probe = time(&mut |_| {
                    f.probe.fill(c64::new(1.0, 0.0));
                    f.lu_solve_probe(false);
                });
                let t_probe_adj = time(&mut |_| {
                    f.probe.fill(c64::new(1.0, 0.0));
                    f.lu_solve_probe(true);
                });
                let t_norm = time(&mut |k| {
                    std::hint::black_box(norm1(lines[k % 64].as_ref()));
                });
                println!("m={m}: one probe solve {t_probe:.2} us, adjoint {t_probe_adj:.2}, norm1 {t_norm:.2}");
                let t_solve = time(&mut |_| {
                    f.solve_right(y.as_ref(), w.as_mut());
                });
                let t_mm = time(&mut |_| {
                    matmul(
                        out.as_mut(),
                        Accum::Add,
                        x.as_ref(),
                        w.as_ref(),
                        c64::new(-1.0, 0.0),
                        Par::Seq,
                    );
                });
                let xt = rand_mat(m, 201, 97);
                let mut outt = Mat::<c64>::zeros(q, 201);
                let t_mm_rm = time(&mut |_| {
                    matmul(
                        outt.as_mut().transpose_mut(),
                        Accum::Add,
                        xt.as_ref().transpose(),
                        w.as_ref(),
                        c64::new(-1.0, 0.0),
                        Par::Seq,
                    );
                });
                println!("m={m}: product with row-major x and output (as in the coupling) {t_mm_rm:.1} us");
                println!(
                    "m={m} {name}: factor {t_factor:.1} us (lu {t_lu:.1}, estimate {t_est:.1}), {q}-column solve {t_solve:.1}, 201xm x m x{q} product {t_mm:.1}"
                );
            }
        }
    }
}

#[cfg(test)]
mod probe_gather {
    use faer::c64;

    /// `cargo test --release -p fbsfast-core gather_timing -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn gather_timing() {
        let (nf, n, no, m) = (1024usize, 261usize, 201usize, 60usize);
        let big: Vec<c64> = (0..nf * n * n).map(|i| c64::new(i as f64, 1.0)).collect();
        let contig: Vec<c64> = (0..nf * no * m).map(|i| c64::new(i as f64, 1.0)).collect();
        let mut dst = vec![c64::new(0.0, 0.0); no * m];
        let mut acc = 0.0;
        for pass in 0..2 {
            let t = std::time::Instant::now();
            for l in 0..nf {
                let base = l * n * n;
                for r in 0..no {
                    let s = &big[base + r * n + no..base + r * n + n];
                    dst[r * m..(r + 1) * m].copy_from_slice(s);
                }
                acc += dst[7].re;
            }
            let strided = t.elapsed().as_secs_f64() * 1e6 / nf as f64;
            let t = std::time::Instant::now();
            for l in 0..nf {
                let base = l * n * n;
                for r in 0..no {
                    #[cfg(target_arch = "x86_64")]
                    if r + 6 < no {
                        let p = big[base + (r + 6) * n + no..].as_ptr() as *const i8;
                        for cl in (0..m * 16).step_by(64) {
                            unsafe {
                                core::arch::x86_64::_mm_prefetch::<
                                    { core::arch::x86_64::_MM_HINT_T0 },
                                >(p.add(cl))
                            };
                        }
                    }
                    let s = &big[base + r * n + no..base + r * n + n];
                    dst[r * m..(r + 1) * m].copy_from_slice(s);
                }
                acc += dst[7].re;
            }
            let pref = t.elapsed().as_secs_f64() * 1e6 / nf as f64;
            let t = std::time::Instant::now();
            for l in 0..nf {
                dst.copy_from_slice(&contig[l * no * m..(l + 1) * no * m]);
                acc += dst[7].re;
            }
            let cont = t.elapsed().as_secs_f64() * 1e6 / nf as f64;
            println!("pass {pass}: strided {strided:.1} us/line, with prefetch {pref:.1}, contiguous {cont:.1} ({acc})");
        }
    }

    /// Whether prefetched rows of `x` arrive while the line computes, and
    /// how they must be asked for (BENCHMARKS.md, issue 17): case 15's `x`
    /// (201 pieces of m values at a stride of m + 201) copied once per line
    /// over 1024 lines, (a) alone, without and with a prefetch four rows
    /// ahead; (b) at m = 60, after an FMA loop on L1 data, its cache lines
    /// asked for before the loop in one burst, or spread over the loop's
    /// 200 steps (15 lines a step) or 40 steps (75 a step); a second copy
    /// reads them from L2.
    /// `cargo test --release -p fbsfast-core prefetch_pacing_timing -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn prefetch_pacing_timing() {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            let (nf, no) = (1024usize, 201usize);
            let pf = |p: *const c64| unsafe { _mm_prefetch::<_MM_HINT_T0>(p as *const i8) };
            for m in [30usize, 60, 120] {
                let n = m + no;
                let big = vec![c64::new(1.0, 2.0); nf * n * n];
                let mut dst = vec![c64::new(0.0, 0.0); no * m];
                let piece = |l: usize, r: usize| &big[l * n * n + r * n + no..][..m];
                let copy = |l: usize, dst: &mut [c64]| {
                    for r in 0..no {
                        dst[r * m..(r + 1) * m].copy_from_slice(piece(l, r));
                    }
                };
                // (a) the strided copy alone
                let mut alone = [f64::INFINITY; 2];
                for _pass in 0..3 {
                    for (v, best) in alone.iter_mut().enumerate() {
                        let t = std::time::Instant::now();
                        for l in 0..nf {
                            for r in 0..no {
                                if v == 1 && r + 4 < no {
                                    let p = piece(l, r + 4);
                                    (0..m).step_by(4).for_each(|k| pf(&p[k]));
                                }
                                dst[r * m..(r + 1) * m].copy_from_slice(piece(l, r));
                            }
                        }
                        *best = best.min(t.elapsed().as_secs_f64() * 1e6 / nf as f64);
                    }
                }
                let gbs = |us: f64| (no * m * 16) as f64 / us / 1e3;
                println!(
                    "m={m}: strided copy {:.1} us ({:.1} GB/s), prefetch 4 rows ahead {:.1} us ({:.1} GB/s)",
                    alone[0],
                    gbs(alone[0]),
                    alone[1],
                    gbs(alone[1])
                );
                if m != 60 {
                    continue;
                }
                // (b) the copy after compute, the lines asked for in different ways
                let lines: Vec<(usize, usize)> = (0..no)
                    .flat_map(|r| (0..m).step_by(4).map(move |k| (r, k)))
                    .collect();
                let mut acc = [1.0f64; 8];
                for (what, steps) in [
                    ("none", 0usize),
                    ("burst", 1),
                    ("200 steps", 200),
                    ("40 steps", 40),
                ] {
                    let (mut work, mut after, mut again) = (0.0, 0.0, 0.0);
                    for l in 0..nf {
                        let t0 = std::time::Instant::now();
                        if steps == 1 {
                            lines.iter().for_each(|&(r, k)| pf(&piece(l, r)[k]));
                        }
                        let per = if steps > 1 {
                            lines.len().div_ceil(steps)
                        } else {
                            0
                        };
                        for step in 0..200 {
                            for _ in 0..40 {
                                for a in acc.iter_mut() {
                                    *a = a.mul_add(0.999_999, 1e-9);
                                }
                            }
                            if per > 0 && step < steps {
                                let from = step * per;
                                for &(r, k) in lines.iter().skip(from).take(per) {
                                    pf(&piece(l, r)[k]);
                                }
                            }
                        }
                        let t1 = std::time::Instant::now();
                        copy(l, &mut dst);
                        let t2 = std::time::Instant::now();
                        copy(l, &mut dst);
                        let t3 = std::time::Instant::now();
                        work += (t1 - t0).as_secs_f64();
                        after += (t2 - t1).as_secs_f64();
                        again += (t3 - t2).as_secs_f64();
                    }
                    let us = |t: f64| t * 1e6 / nf as f64;
                    println!(
                        "m=60, prefetch {what}: compute {:.1} us, copy after {:.1} us, again (L2) {:.1} us ({:.1})",
                        us(work),
                        us(after),
                        us(again),
                        acc[0] + dst[7].re
                    );
                }
            }
        }
    }
}
