//! Poly-reference LSCF (PolyMAX): poles and modal participation vectors of
//! every model order `n = 1..n_max` from one assembly of the reduced normal
//! equations.
//!
//! Sources: P. Guillaume, P. Verboven, S. Vanlanduit, H. Van der Auweraer,
//! B. Peeters, "A poly-reference implementation of the least-squares complex
//! frequency-domain estimator", IMAC XXI, 2003; B. Peeters, H. Van der
//! Auweraer, P. Guillaume, J. Leuridan, "The PolyMAX frequency-domain method:
//! a new standard for modal parameter estimation?", Shock and Vibration 11,
//! 2004 (equation numbers below are that paper's).
//!
//! # The model (eqs. 1–2)
//!
//! Each output `o` (a `1 × m` row over the `m` inputs, the references) is a
//! right matrix fraction in the z-domain basis `ξ = exp(−iωΔt)`,
//! `Δt = 1/(2 f_max) = π/ω_max` of the band:
//!
//! ```text
//! H_o(ω) ≈ N_o(ω) D(ω)⁻¹,   N_o = Σ_{j=0..n} ξʲ β_oj (1 × m),   D = Σ_{j=0..n} ξʲ α_j (m × m)
//! ```
//!
//! with real coefficients (the poles come in conjugate pairs).
//!
//! # The normal equations (eqs. 3–7)
//!
//! The linearised error `E_o(ω_k) = N_o(ω_k) − H_o(ω_k) D(ω_k)` over the `N_f`
//! lines of the band (unit weighting) gives, with `Γ` the rows
//! `[ξ_k⁰ … ξ_kⁿ]` and `Υ_o` the rows `[ξ_k⁰ … ξ_kⁿ] ⊗ H_o(ω_k)`,
//! `R = Re ΓᴴΓ`, `S_o = Re ΓᴴΥ_o`, `T_o = Re Υ_oᴴΥ_o`. Eliminating the
//! numerators `β_o = −R⁻¹S_o α` leaves the reduced normal equations
//!
//! ```text
//! M = Σ_o (T_o − S_oᵀ R⁻¹ S_o)          ((n+1)m × (n+1)m, eq. 7)
//! ```
//!
//! `R` is the same for every output (unit weighting). Because `|ξ| = 1`,
//! `conj(ξⁱ)ξʲ = ξ^{j−i}` and every matrix is block Toeplitz:
//! `R[i,j] = Re r_{j−i}`, `S_o[i,(j,b)] = Re s_o[j−i]_b`,
//! `Σ_o T_o[(i,a),(j,b)] = Re t_{j−i}[a,b]` with `r_d = Σ_k ξ_k^d`,
//! `s_o[d] = Σ_k ξ_k^d H_o(ω_k)` (a GEMM per output) and
//! `t_d = Σ_k ξ_k^d Σ_o H_o(ω_k)ᴴH_o(ω_k)` (`t_{−d} = t_dᴴ`).
//!
//! # Every order from one assembly
//!
//! With `R = LLᵀ` (Cholesky, at `n_max`), the leading `(n+1)`-block of `L`
//! is the Cholesky factor of the order-`n` `R` and `L⁻¹` is lower
//! triangular, so with `X_o = L⁻¹S_o` and its rows `x_{o,r}`:
//!
//! ```text
//! M_n = T[:k,:k] − Σ_{r ≤ n} Σ_o x_{o,r}[:k]ᵀ x_{o,r}[:k],   k = (n+1)m
//! ```
//!
//! — the exact least-squares system of order `n`, not a truncation of the
//! `n_max` one. The `X_o` are not kept: the outputs are taken in groups,
//! each group's running `Σ_{r ≤ n} Σ_o x_{o,r}ᵀx_{o,r}` is added, order by
//! order, into that order's `P_n = Σ_{r ≤ n} Σ_o x_{o,r}[:k]ᵀ x_{o,r}[:k]`
//! (symmetric: lower triangles), so the memory is `Σ_n k_n(k_n+1)/2` doubles however
//! many outputs there are. A numerator basis function numerically dependent on the
//! lower ones (a band much narrower than `[0, f_max]` at a high order: the
//! condition of `R` grows exponentially) has a Cholesky pivot at rounding
//! level; it adds nothing to the span of the numerator, so its row `x_{o,r}`
//! is dropped, which is the least-squares projection onto the others.
//!
//! # Denominator, poles, participation vectors (eqs. 8–10)
//!
//! With the constraint `α_n = I` the least-squares denominator is
//! `[α_0; …; α_{n−1}] = −M_n[:nm,:nm]⁻¹ M_n[:nm, nm:]`. The roots of
//! `det D(ξ)` are the eigenvalues of the block companion matrix
//!
//! ```text
//! C = [ 0  I  0 … 0 ; … ; 0 … 0  I ; −α_0ᵀ −α_1ᵀ … −α_{n−1}ᵀ ]   (nm × nm)
//! ```
//!
//! whose eigenvectors `[l; ξl; …; ξⁿ⁻¹l]` hold the modal participation
//! vector `l`, a left null vector of `D(ξ)` (`lᵀD(ξ) = 0`: `H` has the
//! residue `ψ lᵀ`). Only the eigenvalues are computed (measured: about
//! half the time of the full decomposition at orders 1–64 on 4
//! references); `l` is then the smallest right singular vector of the
//! `m × m` matrix `D(ξ)ᵀ`, `D(ξ) = ξⁿI + Σ_j ξʲα_j` by Horner.
//!
//! Since `ξ = e^{−sΔt}`, a root `ξ_r` is the continuous-time pole
//! `λ_r = −ln(ξ_r)/Δt` (principal log: `|Im λ| ≤ π/Δt = ω_max`); stable
//! (`Re λ < 0`) is `|ξ_r| > 1`.
//!
//! Of each conjugate pair the positive-frequency pole is returned; a real
//! root `ξ > 0` is a real pole (over-damped, `ζ > 1` with a partner);
//! negative real roots (a pole at the Nyquist frequency `f_max` with no
//! conjugate) and zero roots have no continuous-time pole and are only
//! counted, per order. Stable and unstable poles are both returned.

use crate::error::{FbsError, Result};
use crate::parallel::pool;
use crate::stack::StackRef;
use crate::workspace;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self, EvdParams};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::linalg::solvers::Solve;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{c64, Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;
use std::f64::consts::PI;
use std::sync::Mutex;

/// The settings of one estimation.
#[derive(Clone, Copy, Debug)]
pub struct LscfParams {
    /// The highest model order; every order `1..=max_order` is estimated.
    pub max_order: usize,
}

/// The poles of every order, flattened in order of increasing model order.
#[derive(Clone, Debug, Default)]
pub struct LscfPoles {
    /// The sampling time of the z-domain basis, `π/ω_max`.
    pub dt: f64,
    /// `m`, the length of a participation vector.
    pub n_inputs: usize,
    /// The model order of each pole.
    pub order: Vec<usize>,
    /// Continuous-time poles `λ` (rad/s): `Im λ > 0`, or real.
    pub poles: Vec<c64>,
    /// Row-major `(n_poles, m)` participation vectors, unit 2-norm, the
    /// largest entry real and positive.
    pub participation: Vec<c64>,
    /// Per order `1..=max_order`: companion eigenvalues with no
    /// continuous-time pole (negative real, zero, non-finite), and all `nm`
    /// of an order whose denominator system is singular.
    pub dropped: Vec<usize>,
}

/// The fewest lines in the band for `order` with `n_outputs × n_inputs`
/// FRFs: `l·m·(2N_f − (n+1))` real equations must exceed the `n·m²`
/// denominator unknowns left after the numerators are eliminated.
pub fn min_lines(order: usize, n_outputs: usize, n_inputs: usize) -> usize {
    let l = n_outputs.max(1);
    (order + 1 + (order * n_inputs).div_ceil(l) + 1).div_ceil(2)
}

fn validate(frf: &StackRef<'_>, omega: &[f64], params: &LscfParams) -> Result<()> {
    let [nf, l, m] = frf.shape();
    if l == 0 {
        return Err(FbsError::invalid(
            "frf",
            "has no outputs (response channels)",
        ));
    }
    if m == 0 {
        return Err(FbsError::invalid("frf", "has no inputs (references)"));
    }
    if params.max_order == 0 {
        return Err(FbsError::option("max_order", "must be at least 1, got 0"));
    }
    if omega.len() != nf {
        return Err(FbsError::shape(
            "omega",
            format!("has {} values but frf has {nf} lines", omega.len()),
        ));
    }
    for (k, w) in omega.iter().enumerate() {
        if !w.is_finite() || *w < 0.0 || (k > 0 && *w <= omega[k - 1]) {
            return Err(FbsError::invalid(
                "omega",
                format!("must be finite, non-negative and increasing; line {k} is {w} rad/s"),
            ));
        }
    }
    let need = min_lines(params.max_order, l, m);
    if nf < need {
        return Err(FbsError::invalid(
            "frf",
            format!(
                "has {nf} lines but model order {} with {l} outputs and {m} inputs needs at least {need}",
                params.max_order
            ),
        ));
    }
    for k in 0..nf {
        frf.check_line_finite("frf", k)?;
    }
    Ok(())
}

/// Cholesky `R = LLᵀ` of the Toeplitz `R[i,j] = r[|i−j|]`, dropping the
/// columns whose pivot is at rounding level: those get a unit diagonal and
/// no off-diagonal entries, and `keep[j] = false` (their row of `L⁻¹S` is
/// set to 0 by the caller).
fn cholesky_dropping(r: &[f64]) -> (Mat<f64>, Vec<bool>) {
    let n1 = r.len();
    let mut l = Mat::<f64>::zeros(n1, n1);
    let mut keep = vec![true; n1];
    let tol = 16.0 * n1 as f64 * f64::EPSILON * r[0];
    for j in 0..n1 {
        let d = r[0] - (0..j).map(|p| l[(j, p)] * l[(j, p)]).sum::<f64>();
        if d <= tol {
            keep[j] = false;
            l[(j, j)] = 1.0;
            continue;
        }
        let dj = d.sqrt();
        l[(j, j)] = dj;
        for i in j + 1..n1 {
            let s = r[i - j] - (0..j).map(|p| l[(i, p)] * l[(j, p)]).sum::<f64>();
            l[(i, j)] = s / dj;
        }
    }
    (l, keep)
}

/// The poles and participation vectors of one order from its reduced
/// normal equations `[A B]` (`A = M_n[:nm,:nm]`, `B = M_n[:nm, nm:]`).
struct OrderPoles {
    poles: Vec<c64>,
    participation: Vec<c64>,
    dropped: usize,
}

/// The left null vector `l` of `D(ξ)` (`lᵀD(ξ) = 0`, i.e. `D(ξ)ᵀl = 0`):
/// the smallest right singular vector of `D(ξ)ᵀ`, with `D(ξ) = ξⁿI −
/// Σ_j ξʲ sol_j` by Horner (rescaled at each step: only the direction
/// counts) and `sol_j = sol[jm..(j+1)m, :] = −α_j`. It is the last block
/// of the companion eigenvector of `ξ` up to a factor, found here without
/// the eigenvectors of the whole `nm × nm` companion matrix.
fn participation(sol: MatRef<'_, f64>, n: usize, m: usize, xi: c64) -> Option<Vec<c64>> {
    if m == 1 {
        return Some(vec![c64::new(1.0, 0.0)]);
    }
    // d = sc · (the partial Horner sum): the factor keeps it in range
    let (mut d, mut sc) = (Mat::<c64>::identity(m, m), 1.0f64);
    for j in (0..n).rev() {
        let mut big = 0.0f64;
        for q in 0..m {
            for p in 0..m {
                let v = d[(q, p)] * xi - c64::new(sc * sol[(j * m + q, p)], 0.0);
                d[(q, p)] = v;
                big = big.max(v.norm());
            }
        }
        if !(big.is_finite() && big > 0.0) {
            return None;
        }
        let inv = 1.0 / big;
        for q in 0..m {
            for p in 0..m {
                d[(q, p)] *= inv;
            }
        }
        sc *= inv;
    }
    let svd = d.transpose().to_owned().svd().ok()?;
    let v = svd.V();
    Some((0..m).map(|p| v[(p, m - 1)]).collect())
}

/// The eigenvalues of a real square matrix (faer's real Schur form, no
/// eigenvectors): the companion step of every order, and what the
/// benchmark's floor times on one matrix of the largest order. `None` when
/// the QR iteration does not converge.
pub fn eigenvalues(c: MatRef<'_, f64>) -> Option<Vec<c64>> {
    let n = c.nrows();
    // sequential: the orders are solved in parallel already. Unblocked QR
    // (small bulges) up to EIG_BLOCKED: measured 15 % faster than faer's
    // multishift default (from 75) on companion matrices of 4-256
    let par = Par::Seq;
    let mut params: EvdParams = <EvdParams as faer::Auto<f64>>::auto();
    params.schur.blocking_threshold = EIG_BLOCKED;
    let spec: faer::Spec<EvdParams, f64> = params.into();
    let mut s_re = faer::diag::Diag::<f64>::zeros(n);
    let mut s_im = faer::diag::Diag::<f64>::zeros(n);
    let mut mem = MemBuffer::try_new(evd::evd_scratch::<f64>(
        n,
        evd::ComputeEigenvectors::No,
        evd::ComputeEigenvectors::No,
        par,
        spec,
    ))
    .ok()?;
    evd::evd_real(
        c,
        s_re.as_mut(),
        s_im.as_mut(),
        None,
        None,
        par,
        MemStack::new(&mut mem),
        spec,
    )
    .ok()?;
    Some((0..n).map(|i| c64::new(s_re[i], s_im[i])).collect())
}

/// The largest matrix whose real Schur form is found by the unblocked QR
/// iteration (see [`eigenvalues`]).
const EIG_BLOCKED: usize = 300;

fn order_poles(n: usize, m: usize, a: Mat<f64>, b: Mat<f64>, dt: f64) -> OrderPoles {
    let nm = n * m;
    let none = OrderPoles {
        poles: Vec::new(),
        participation: Vec::new(),
        dropped: nm,
    };
    // sol = A⁻¹B = −[α_0; …; α_{n−1}]
    let sol = a.partial_piv_lu().solve(&b);
    if !sol.col_iter().all(|c| c.iter().all(|v| v.is_finite())) {
        return none;
    }
    let mut c = Mat::<f64>::zeros(nm, nm);
    for i in 0..nm - m {
        c[(i, i + m)] = 1.0;
    }
    // last block row, block column j: −α_jᵀ, i.e. C[nm−m+p, jm+q] = sol[jm+q, p]
    for jq in 0..nm {
        for p in 0..m {
            c[(nm - m + p, jq)] = sol[(jq, p)];
        }
    }
    // eigenvalues only: the participation vectors come from D(ξ) (m × m)
    let Some(s) = eigenvalues(c.as_ref()) else {
        return none;
    };
    let mut out = OrderPoles {
        poles: Vec::with_capacity(nm / 2 + 1),
        participation: Vec::with_capacity((nm / 2 + 1) * m),
        dropped: 0,
    };
    for &xi in &s {
        let finite = xi.re.is_finite() && xi.im.is_finite();
        let lam = if !finite || xi == c64::new(0.0, 0.0) {
            None
        } else if xi.im == 0.0 {
            // real root: a real pole if positive, else a Nyquist root
            (xi.re > 0.0).then(|| c64::new(-xi.re.ln() / dt, 0.0))
        } else if xi.im < 0.0 {
            // Im λ = −arg ξ / Δt > 0: the positive-frequency pole of the pair
            Some(c64::new(-xi.norm().ln() / dt, -xi.im.atan2(xi.re) / dt))
        } else {
            continue; // the conjugate, counted with its partner
        };
        let (Some(lam), Some(v)) = (lam, lam.and_then(|_| participation(sol.as_ref(), n, m, xi)))
        else {
            out.dropped += 1;
            continue;
        };
        let big =
            v.iter().copied().fold(
                c64::new(0.0, 0.0),
                |a, x| if x.norm() > a.norm() { x } else { a },
            );
        let norm = v.iter().map(|x| x.norm_sqr()).sum::<f64>().sqrt();
        if norm.is_nan() || norm <= 0.0 || !lam.re.is_finite() || !lam.im.is_finite() {
            out.dropped += 1;
            continue;
        }
        let scale = big.conj() / (big.norm() * norm);
        out.poles.push(lam);
        out.participation.extend(v.iter().map(|x| *x * scale));
    }
    out
}

/// Where column `j` of a `k × k` lower triangle packed by columns starts.
fn packed(k: usize, j: usize) -> usize {
    j * (2 * k + 1 - j) / 2
}

/// Rows `k0..k0 + out.nrows()` of `E[k, d + n_max] = ξ_k^d`, `d = −n_max..n_max`,
/// from `half[k, d] = ξ_k^d`, `d = 0..n_max` (`ξ^{−d} = conj(ξ^d)`, exactly
/// what `sin_cos` of `−dθ` gives): the full `N_f × (2n_max + 1)` matrix is
/// never stored.
fn xi_rows(half: MatRef<'_, c64>, nmax: usize, k0: usize, mut out: MatMut<'_, c64>) {
    for d in 0..=nmax {
        for kk in 0..out.nrows() {
            let z = half[(k0 + kk, d)];
            out[(kk, nmax + d)] = z;
            out[(kk, nmax - d)] = z.conj();
        }
    }
}

/// Outputs per assembly task: their `X_o` (`GROUP × (n+1) × (n+1)m`) are
/// the only per-output storage, so memory does not grow with the outputs.
const GROUP: usize = 32;

/// Lines per block of the `s_o` GEMM (the group's FRFs are gathered this
/// many lines at a time).
const LINES: usize = 256;

/// The poles and participation vectors of every model order `1..=max_order`
/// of the FRFs `frf` `(N_f, l outputs, m inputs)` at the angular frequencies
/// `omega` (rad/s, the lines of the band), on `threads` workers: see the
/// module documentation for the equations.
///
/// The outputs are taken in groups of [`GROUP`], in parallel; a group's
/// `X_o = L⁻¹S_o` are summed into the running `Q_r = Σ_{r' ≤ r} Σ_{o ∈
/// group} x_{o,r'}ᵀx_{o,r'}` (lower triangle) and `Q_n[:k,:k]` into the
/// order-`n` accumulator `P_n` (`k = (n+1)m`), so no `X_o` outlives its
/// group: memory `Σ_n k_n(k_n+1)/2` doubles for the accumulators (packed lower
/// triangles) plus a group's
/// `X` per worker. The orders are then solved in parallel, largest first.
pub fn lscf(
    frf: StackRef<'_>,
    omega: &[f64],
    params: &LscfParams,
    threads: usize,
) -> Result<LscfPoles> {
    validate(&frf, omega, params)?;
    let [nf, l, m] = frf.shape();
    let nmax = params.max_order;
    let (n1, nd) = (nmax + 1, 2 * nmax + 1);
    let w = n1 * m;
    let dt = PI / omega[nf - 1];
    let pool = pool(threads)?;
    pool.install(|| {
        // half[k, d] = ξ_k^d, d = 0..n_max: E[k, d + n_max] = ξ_k^d for d = −n_max..n_max
        // is made from it a block of lines at a time (xi_rows)
        let mut half = workspace::mat::<c64>(nf, n1)?;
        for d in 0..n1 {
            for k in 0..nf {
                let (sn, cs) = (-(omega[k] * dt) * d as f64).sin_cos();
                half[(k, d)] = c64::new(cs, sn);
            }
        }
        let r: Vec<f64> = (0..n1)
            .map(|d| half.col(d).iter().map(|z| z.re).sum())
            .collect();
        let (lfac, keep) = cholesky_dropping(&r);

        // P_n, n = 1..n_max: lower triangles of k × k, packed by columns
        let acc = (1..=nmax)
            .map(|n| {
                let k = (n + 1) * m;
                workspace::vec(k * (k + 1) / 2, 0.0f64).map(Mutex::new)
            })
            .collect::<Result<Vec<_>>>()?;
        // per group: s_o = Eᵀ H_o, X_o = L⁻¹ S_o (row-major (n+1) × (n+1)m),
        // their Q_r into the P_n, and the sum over outputs of H_oᴴ H_o per line
        let q = (0..l.div_ceil(GROUP))
            .into_par_iter()
            .map(|g| -> Result<Vec<c64>> {
                let (o0, go) = (g * GROUP, GROUP.min(l - g * GROUP));
                let mut q = workspace::cvec(nf * m * m)?;
                // s_o for the group's outputs at once (column i·m + b of output o0 + i):
                // one GEMM per block of lines over go·m columns, not a skinny one per output
                let cols = go * m;
                let mut hc = workspace::mat::<c64>(LINES.min(nf), cols)?;
                let mut sg = workspace::mat::<c64>(nd, cols)?;
                let mut eg = workspace::mat::<c64>(LINES.min(nf), nd)?;
                for k0 in (0..nf).step_by(LINES) {
                    let kc = LINES.min(nf - k0);
                    xi_rows(half.as_ref(), nmax, k0, eg.subrows_mut(0, kc));
                    for c in 0..cols {
                        let (o, b) = (o0 + c / m, c % m);
                        for kk in 0..kc {
                            hc[(kk, c)] = frf.at(k0 + kk, o, b);
                        }
                    }
                    for kk in 0..kc {
                        let qk = &mut q[(k0 + kk) * m * m..(k0 + kk + 1) * m * m];
                        for i in 0..go {
                            for a in 0..m {
                                let ha = hc[(kk, i * m + a)].conj();
                                for b in 0..m {
                                    qk[a * m + b] += ha * hc[(kk, i * m + b)];
                                }
                            }
                        }
                    }
                    let accum = if k0 == 0 { Accum::Replace } else { Accum::Add };
                    matmul(
                        sg.as_mut(),
                        accum,
                        eg.subrows(0, kc).transpose(),
                        hc.subrows(0, kc),
                        c64::new(1.0, 0.0),
                        Par::Seq,
                    );
                }
                drop(hc);
                drop(eg);
                let mut x = workspace::vec(go * n1 * w, 0.0f64)?;
                for (i, xo) in x.chunks_mut(n1 * w).enumerate() {
                    for ii in 0..n1 {
                        let row = &mut xo[ii * w..(ii + 1) * w];
                        if !keep[ii] {
                            row.fill(0.0);
                            continue;
                        }
                        for j in 0..n1 {
                            for b in 0..m {
                                row[j * m + b] = sg[(j + nmax - ii, i * m + b)].re;
                            }
                        }
                    }
                    let xm = MatMut::from_row_major_slice_mut(xo, n1, w);
                    solve_lower_triangular_in_place(lfac.as_ref(), xm, Par::Seq);
                }
                let mut qr = workspace::mat::<f64>(w, w)?;
                for (rr, &kept) in keep.iter().enumerate() {
                    if kept {
                        // SAFETY: rows i·(n+1)(n+1)m + r·(n+1)m of x, each w long, lie in x
                        let yr = unsafe {
                            MatRef::from_raw_parts(
                                x.as_ptr().add(rr * w),
                                go,
                                w,
                                (n1 * w) as isize,
                                1,
                            )
                        };
                        tri_matmul(
                            qr.as_mut(),
                            BlockStructure::TriangularLower,
                            Accum::Add,
                            yr.transpose(),
                            BlockStructure::Rectangular,
                            yr,
                            BlockStructure::Rectangular,
                            1.0,
                            Par::Seq,
                        );
                    }
                    if rr == 0 {
                        continue;
                    }
                    let k = (rr + 1) * m;
                    let mut pn = acc[rr - 1].lock().unwrap_or_else(|e| e.into_inner());
                    for j in 0..k {
                        let off = packed(k, j);
                        let col = &mut pn[off..off + k - j];
                        for (ii, v) in col.iter_mut().enumerate() {
                            *v += qr[(j + ii, j)];
                        }
                    }
                }
                Ok(q)
            })
            .try_reduce_with(|mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += *y);
                Ok(a)
            })
            .expect("at least one output")?;

        // t_d = Σ_k ξ_k^d Q_k, d = 0..n_max, and T[(i,a),(j,b)] = Re t_{j−i}[a,b]
        let qm = MatRef::from_row_major_slice(&q, nf, m * m);
        let mut tm = workspace::mat::<c64>(n1, m * m)?;
        let one = c64::new(1.0, 0.0);
        matmul(
            tm.as_mut(),
            Accum::Replace,
            half.transpose(),
            qm,
            one,
            Par::Seq,
        );
        drop(half);
        drop(q);
        let t_at = |i: usize, a: usize, j: usize, b: usize| {
            if j >= i {
                tm[(j - i, a * m + b)].re
            } else {
                tm[(i - j, b * m + a)].re
            }
        };

        // every order from its M_n = T[:k,:k] − P_n, in parallel, largest first
        let orders: Vec<usize> = (1..=nmax).rev().collect();
        let mut results = orders
            .into_par_iter()
            .with_max_len(1)
            .map(|n| -> Result<(usize, OrderPoles)> {
                let (nm, k) = (n * m, (n + 1) * m);
                let pn = acc[n - 1].lock().unwrap_or_else(|e| e.into_inner());
                let p_at = |i: usize, j: usize| {
                    if i >= j {
                        pn[packed(k, j) + i - j]
                    } else {
                        pn[packed(k, i) + j - i]
                    }
                };
                let mut a = workspace::mat::<f64>(nm, nm)?;
                let mut b = workspace::mat::<f64>(nm, m)?;
                for cj in 0..k {
                    for ci in 0..nm {
                        let v = t_at(ci / m, ci % m, cj / m, cj % m) - p_at(ci, cj);
                        if cj < nm {
                            a[(ci, cj)] = v;
                        } else {
                            b[(ci, cj - nm)] = v;
                        }
                    }
                }
                drop(pn);
                Ok((n, order_poles(n, m, a, b, dt)))
            })
            .collect::<Result<Vec<_>>>()?;
        results.sort_by_key(|(n, _)| *n);
        let total: usize = results.iter().map(|(_, o)| o.poles.len()).sum();
        let mut out = LscfPoles {
            dt,
            n_inputs: m,
            order: Vec::with_capacity(total),
            poles: Vec::with_capacity(total),
            participation: Vec::with_capacity(total * m),
            dropped: Vec::with_capacity(nmax),
        };
        for (n, o) in results {
            out.order.extend(std::iter::repeat_n(n, o.poles.len()));
            out.poles.extend(o.poles);
            out.participation.extend(o.participation);
            out.dropped.push(o.dropped);
        }
        Ok(out)
    })
}

#[cfg(test)]
mod tests;
