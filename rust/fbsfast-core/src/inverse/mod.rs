//! Inverse source identification per line: blocked forces, interface
//! forces and pseudo-forces from operating responses (component TPA).
//!
//! For each line, with `H` the transfer matrix from the sought forces to
//! the indicator channels (`m × n`) and the operating responses `u`
//! (`m × c`, one column per case) or their cross-spectral density `S_uu`
//! (`m × m`):
//!
//! ```text
//! H = U Σ Vᴴ,   X = V diag(φᵢ/σᵢ) Uᴴ                    (regularised H⁺)
//! f = X u                                               (spectra)
//! S_ff = X S_uu Xᴴ = V D (Uᴴ S_uu U) D Vᴴ,  D = diag(φᵢ/σᵢ)   (CSD)
//! ```
//!
//! with the filter factors `φᵢ` and their parameter chosen per line by
//! [`crate::regularisation`]. Never `X` itself: the products go through the
//! `k = min(m, n)` singular directions. Each line takes the cheapest route
//! that is certified to give the SVD form's answer (reported per line):
//!
//! - `qr`: numpy's `pinv` rule (`Choice::Cutoff`) on a tall line whose
//!   factor is certified well-conditioned by a 1-norm estimate needs no
//!   SVD — CholeskyQR2 for the best-conditioned lines, a Householder QR
//!   with a formed `Q` otherwise: `f = R⁻¹ Qᴴ u`;
//! - `gram`: Tikhonov and TSVD by the eigen-decomposition of `HᴴH` where
//!   the chosen filter discards every direction the squaring cannot
//!   resolve ([`GRAM_TOL`]);
//! - otherwise a thin SVD (of the QR's `R` on a tall `pinv` line that the
//!   estimate refused, of `H` itself elsewhere).
//!
//! Every line is solved at unit scale ([`units`]): `H` and `u` each brought
//! to about 1 by a power of two, the answer and the report scaled back, so
//! that every solver and every choice gives the same answer whatever the
//! data's units (1e-310 … 1e300).

use crate::error::{FbsError, Result};
use crate::factor::{householder_qr, thin_q};
use crate::parallel::for_each_line;
use crate::regularisation::{Choice, Filter, LineChoice, Regularisation, Spectrum};
use crate::scaling::Pow2;
use crate::stack::{row_major_mut, LinesMut, StackRef};
use crate::workspace;
use faer::dyn_stack::MemStack;
use faer::dyn_stack::StackReq;
use faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch as cholesky_scratch;
use faer::linalg::householder;
use faer::linalg::matmul::matmul;
use faer::linalg::qr::no_pivoting::factor as qr_factor;
use faer::linalg::svd::{self as faer_svd, ComputeSvdVectors};
use faer::linalg::triangular_solve::solve_upper_triangular_in_place;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, Mat, MatMut, MatRef, Par};
use units::{scale_back, scale_into, ScaledU, Units};

mod bands;
mod gram;
#[cfg(test)]
mod probe;
mod qr;
#[cfg(test)]
mod tests;
mod units;

pub use bands::identify_in_bands;
use gram::gram_line;
pub use gram::GRAM_TOL;
pub use qr::CHOLQR2_COND;
use qr::{certified, cholqr2_line, solve_certified, triangular_cond1, write_certified};

/// Columns of the per-line report.
pub const REPORT_COLUMNS: [&str; 10] = [
    "parameter",
    "rank",
    "effective_rank",
    "residual",
    "norm",
    "criterion",
    "sigma_max",
    "sigma_min",
    "cond",
    "solver",
];

/// The operating data of an inversion.
pub enum Responses<'a> {
    /// Spectra `(n_lines, m, c)`.
    Spectra(StackRef<'a>),
    /// Cross-spectral densities `(n_lines, m, m)`.
    Csd(StackRef<'a>),
}

impl Responses<'_> {
    fn stack(&self) -> &StackRef<'_> {
        match self {
            Responses::Spectra(s) | Responses::Csd(s) => s,
        }
    }
}

/// Where the inversion writes: the forces `(n_lines, n, c)` or their CSD
/// `(n_lines, n, n)` (optional), the report `(n_lines, 8)` (always) and the
/// criterion curves `(n_lines, 3, n_grid)` of a band choice (optional).
pub struct Outputs<'a> {
    pub forces: Option<&'a mut [c64]>,
    pub report: &'a mut [f64],
    pub curves: Option<&'a mut [f64]>,
}

/// Identify the forces of every line (see the module docs). `given` is the
/// per-line parameter of `Choice::Fixed` or the residual target of
/// `Choice::Discrepancy`.
pub fn identify(
    h: &StackRef<'_>,
    responses: &Responses<'_>,
    reg: &Regularisation,
    given: Option<&[f64]>,
    out: Outputs<'_>,
    threads: usize,
) -> Result<()> {
    identify_scaled(h, responses, reg, given, out, None, threads)
}

/// The passes of a band choice, in each line's own units (see [`units`]):
/// a band sums the curves of lines whose true values may lie beyond the
/// floating-point range, and its `λ` of a subnormal line is a number of
/// few digits in the data's units.
pub(crate) enum BandPass<'a> {
    /// The curves pass: `out.curves` and the report's `σ_max` in the line's
    /// units, the exponents `(h, u)` of each line written here (`2 × n_lines`).
    Curves(&'a mut [i32]),
    /// The solve pass: a given `λ` is in the line's units.
    Solve,
}

/// [`identify`], for a pass of a band choice ([`BandPass`]).
pub(crate) fn identify_scaled(
    h: &StackRef<'_>,
    responses: &Responses<'_>,
    reg: &Regularisation,
    given: Option<&[f64]>,
    out: Outputs<'_>,
    pass: Option<BandPass<'_>>,
    threads: usize,
) -> Result<()> {
    let [nf, m, n] = h.shape();
    let u = responses.stack();
    let [nfu, mu, c] = u.shape();
    let csd = matches!(responses, Responses::Csd(_));
    if nfu != nf {
        return Err(FbsError::shape(
            "responses",
            format!("{nfu} lines, but the FRFs have {nf}"),
        ));
    }
    if mu != m {
        return Err(FbsError::shape(
            "responses",
            format!("{mu} channels, but the FRFs have {m} indicator rows"),
        ));
    }
    if csd && c != m {
        return Err(FbsError::shape(
            "responses",
            format!("a CSD must be (n_lines, {m}, {m}), got ({nf}, {mu}, {c})"),
        ));
    }
    let needs_given = matches!(
        reg.choice,
        Choice::Fixed | Choice::Discrepancy | Choice::Above
    );
    if let Some(k) = given.and_then(|g| g.iter().position(|v| !(v.is_finite() && *v >= 0.0))) {
        return Err(FbsError::invalid(
            "parameter",
            format!(
                "must be finite and >= 0 on every line (line {k}: {})",
                given.unwrap()[k]
            ),
        ));
    }
    match given {
        Some(g) if g.len() != nf => {
            return Err(FbsError::shape(
                "parameter",
                format!("{} values for {nf} lines", g.len()),
            ))
        }
        None if needs_given => {
            return Err(FbsError::option(
                "parameter",
                "a fixed parameter or a discrepancy target is needed per line",
            ))
        }
        _ => {}
    }
    let nc = if csd { n } else { c };
    let forces = match out.forces {
        Some(f) => {
            if f.len() != nf * n * nc {
                return Err(FbsError::shape(
                    "forces",
                    "buffer does not match the output shape",
                ));
            }
            Some(LinesMut::new(f, nf))
        }
        None => None,
    };
    if out.report.len() != nf * REPORT_COLUMNS.len() {
        return Err(FbsError::shape("report", "buffer is not (n_lines, 10)"));
    }
    let report = LinesMut::new(out.report, nf);
    let n_grid = match &out.curves {
        Some(cv) => {
            if nf == 0 || cv.len() % (3 * nf) != 0 || cv.is_empty() {
                return Err(FbsError::shape(
                    "curves",
                    "buffer is not (n_lines, 3, n_grid)",
                ));
            }
            cv.len() / (3 * nf)
        }
        None => 0,
    };
    let curves = out.curves.map(|cv| LinesMut::new(cv, nf));
    let given_in_line_units = matches!(pass, Some(BandPass::Solve));
    let exponents = match pass {
        Some(BandPass::Curves(e)) if e.len() != 2 * nf => {
            return Err(FbsError::shape("exponents", "buffer is not (n_lines, 2)"));
        }
        Some(BandPass::Curves(e)) => Some(LinesMut::new(e, nf)),
        _ => None,
    };
    if nf == 0 {
        return Ok(());
    }
    let k = m.min(n);
    // tall lines (the usual case: more indicators than forces) are reduced by
    // a QR first, H = Q R: the SVD is then of the n × n R, and Qᴴ u gives the
    // power outside the range of H directly, without a cancelling difference
    let gram = !matches!(reg.choice, Choice::Cutoff(_));
    let tall = m >= n && !gram;
    let gn = if gram { n } else { 0 };
    let bs = if tall {
        crate::householder::block_size(m.min(n))
    } else {
        1
    };
    let cz = if csd { m } else { c };
    let (sm, sn) = if tall { (n, n) } else { (m, n) };
    let req = StackReq::any_of(&[
        faer_svd::svd_scratch::<c64>(
            sm,
            sn,
            ComputeSvdVectors::Thin,
            ComputeSvdVectors::Thin,
            Par::Seq,
            Default::default(),
        ),
        qr_factor::qr_in_place_scratch::<c64>(m, n, bs, Par::Seq, Default::default()),
        cholesky_scratch::<c64>(n, Par::Seq, Default::default()),
        householder::apply_block_householder_sequence_on_the_left_in_place_scratch::<c64>(m, bs, n),
        faer::linalg::evd::self_adjoint_evd_scratch::<c64>(
            gn,
            faer::linalg::evd::ComputeEigenvectors::Yes,
            Par::Seq,
            Default::default(),
        ),
    ]);
    let init = || {
        Ok((
            workspace::mat::<c64>(m, cz)?,
            Work {
                buf: workspace::buffer(req)?,
                sd: faer::diag::Diag::<c64>::zeros(k),
                gsd: faer::diag::Diag::<c64>::zeros(gn),
                um: workspace::mat(sm, k)?,
                vm: workspace::mat(n, k)?,
                hl: workspace::mat(m, n)?,
                qc: workspace::mat(bs, if tall { n } else { 0 })?,
                rr: workspace::mat(if tall { n } else { 0 }, n)?,
                qm: workspace::mat(if tall { m } else { 0 }, n)?,
                qh: workspace::mat(if tall { n } else { 0 }, m)?,
                q1h: workspace::mat(if tall { n } else { 0 }, m)?,
                inv_l2: workspace::mat(if tall { n } else { 0 }, if tall { n } else { 0 })?,
                l1: workspace::mat(if tall { n } else { 0 }, n)?,
                l2: workspace::mat(if tall { n } else { 0 }, n)?,
                z: workspace::mat(if tall { n } else { 0 }, cz)?,
                zz: workspace::mat(if tall && csd { n } else { 0 }, n)?,
                beta: workspace::mat(
                    k,
                    if csd {
                        k.max(if tall { 0 } else { m })
                    } else {
                        c
                    },
                )?,
                proj: workspace::mat(k, if csd { k } else { 0 })?,
                mid: workspace::mat(n, if csd { k } else { c })?,
                s: vec![0.0; k],
                p: vec![0.0; k],
                d: vec![0.0; k],
                gm: workspace::mat(gn, gn)?,
                ev: workspace::mat(gn, gn)?,
                vm2: workspace::mat(gn, gn)?,
                gg: workspace::mat(gn, if csd { m } else { c })?,
                ww: workspace::mat(gn, if csd { gn } else { c })?,
                gx: workspace::mat(gn, if csd { m } else { 0 })?,
                gs: vec![0.0; gn],
                gp: vec![0.0; gn],
                gd: vec![0.0; gn],
            },
        ))
    };
    for_each_line(nf, threads, init, |(ul, w), line| {
        // the line at unit scale: H and u each brought near 1 by a power of
        // two (the same pass checks that they are finite)
        let hv = h.line(line);
        let Some(units) = Units::of(hv, u.line(line), csd) else {
            h.check_line_finite("frf", line)?;
            u.check_line_finite("responses", line)?;
            return Err(FbsError::non_finite(
                "frf",
                format!("is not finite at line {line}"),
                Some(line),
            ));
        };
        scale_into(w.hl.as_mut(), hv, units.h);
        let uv = ScaledU::new(u.line(line), units.data(csd), ul);
        if let Some(e) = &exponents {
            // SAFETY: the driver hands out each line once.
            unsafe { e.line(line) }.copy_from_slice(&[units.h, units.u]);
        }
        let g = given.map_or(0.0, |g| g[line]);
        let given_here = if given_in_line_units {
            g
        } else {
            units.given(reg, g)
        };
        // the curves pass of a band choice reports σ_max in the line's units
        let line_sigma = |rep: &mut [f64], s_max: f64| {
            if exponents.is_some() {
                rep[6] = s_max;
            }
        };
        if gram && n > 0 {
            // SAFETY: the driver hands out each line once.
            let rep = unsafe { report.line(line) };
            let done = gram_line(
                w,
                uv,
                csd,
                reg,
                given_here,
                units,
                line,
                rep,
                forces.as_ref().map(|f| unsafe { f.line(line) }),
                curves.as_ref().map(|cv| unsafe { cv.line(line) }),
            )?;
            if done {
                line_sigma(rep, w.gs[0]);
                return Ok(());
            }
        }
        let outside;
        if tall {
            if let Choice::Cutoff(rtol) = reg.choice {
                // SAFETY: the driver hands out each line once.
                let done = cholqr2_line(
                    w,
                    uv,
                    csd,
                    rtol,
                    (units, line),
                    unsafe { report.line(line) },
                    forces.as_ref().map(|f| unsafe { f.line(line) }),
                )?;
                if done {
                    return Ok(());
                }
            }
            let stack = MemStack::new(&mut w.buf);
            householder_qr(w.hl.as_mut(), w.qc.as_mut(), w.rr.as_mut(), stack);
            // the thin Q formed once, then z = Qᴴ u (spectra) or Qᴴ S Q (CSD)
            // by GEMMs, several times faster than applying the reflectors to
            // the c (or m) columns
            thin_q(w.hl.as_ref(), w.qc.as_ref(), w.qm.as_mut(), stack);
            uv.product(w.z.as_mut(), w.qm.as_ref().adjoint());
            if csd {
                gemm(w.zz.as_mut(), w.z.as_ref(), w.qm.as_ref());
                let total: f64 = uv.trace();
                let inside: f64 = (0..n).map(|i| w.zz[(i, i)].re).sum();
                outside = (total - inside).max(0.0);
            } else {
                let total: f64 = uv.frob2();
                let inside: f64 = (0..c)
                    .map(|j| (0..n).map(|i| w.z[(i, j)].norm_sqr()).sum::<f64>())
                    .sum();
                outside = (total - inside).max(0.0);
            }
            if let Choice::Cutoff(rtol) = reg.choice {
                let kappa = triangular_cond1(w.rr.as_ref());
                if certified(kappa, n, rtol) {
                    let dst = forces.as_ref().map(|f| unsafe { f.line(line) });
                    let norm = solve_certified(w, dst, n, c, csd, (units, line))?;
                    let rep = unsafe { report.line(line) };
                    let residual = units::ldexp(outside.sqrt(), -units.u);
                    write_certified(rep, n, residual, norm, kappa);
                    return Ok(());
                }
            }
            faer_svd::svd(
                w.rr.as_ref(),
                w.sd.as_mut(),
                Some(w.um.as_mut()),
                Some(w.vm.as_mut()),
                Par::Seq,
                stack,
                Default::default(),
            )
            .map_err(|_| FbsError::NoConvergence { line })?;
            if csd {
                // P = Urᴴ (Qᴴ S Q)₁₁ Ur
                let top = w.zz.as_ref().get(..n, ..n);
                gemm(w.beta.as_mut(), w.um.as_ref().adjoint(), top);
                gemm(w.proj.as_mut(), w.beta.as_ref(), w.um.as_ref());
            } else {
                let top = w.z.as_ref().get(..n, ..);
                gemm(w.beta.as_mut(), w.um.as_ref().adjoint(), top);
            }
        } else {
            faer_svd::svd(
                w.hl.as_ref(),
                w.sd.as_mut(),
                Some(w.um.as_mut()),
                Some(w.vm.as_mut()),
                Par::Seq,
                MemStack::new(&mut w.buf),
                Default::default(),
            )
            .map_err(|_| FbsError::NoConvergence { line })?;
            uv.product(w.beta.as_mut(), w.um.as_ref().adjoint());
            let total = if csd {
                gemm(w.proj.as_mut(), w.beta.as_ref(), w.um.as_ref());
                uv.trace()
            } else {
                uv.frob2()
            };
            let inside: f64 = if csd {
                (0..k).map(|i| w.proj[(i, i)].re).sum()
            } else {
                (0..k)
                    .map(|i| (0..c).map(|j| w.beta[(i, j)].norm_sqr()).sum::<f64>())
                    .sum()
            };
            outside = (total - inside).max(0.0);
        }
        // the choice works in the line's units (its squares stay finite),
        // the report is scaled back
        let sc = w.sd.column_vector();
        for i in 0..k {
            w.s[i] = sc[i].re;
        }
        // power along each left singular vector
        for i in 0..k {
            w.p[i] = if csd {
                w.proj[(i, i)].re.max(0.0)
            } else {
                (0..c).map(|j| w.beta[(i, j)].norm_sqr()).sum()
            };
        }
        let sp = Spectrum {
            s: &w.s,
            p: &w.p,
            outside,
            m,
        };
        if let Some(cv) = &curves {
            // SAFETY: the driver hands out each line once.
            let line_curves = unsafe { cv.line(line) };
            let (rho2, rest) = line_curves.split_at_mut(n_grid);
            let (eta2, dof) = rest.split_at_mut(n_grid);
            // in the line's units: the band choice reads them with `exponents`
            sp.curves(reg, rho2, eta2, dof);
        }
        let chosen = sp.choose(reg, given_here);
        let rep = unsafe { report.line(line) };
        units.write_report(rep, reg, &chosen, &w.s);
        line_sigma(rep, w.s.first().copied().unwrap_or(0.0));
        let Some(forces) = &forces else {
            return Ok(());
        };
        // φ/σ_s: the forces at unit scale, scaled back at the end
        for i in 0..k {
            let phi = sp.filter(reg, &chosen, i);
            w.d[i] = if phi > 0.0 { phi / w.s[i] } else { 0.0 };
        }
        let dst = unsafe { forces.line(line) };
        if csd {
            // V D P D Vᴴ
            for j in 0..k {
                for i in 0..k {
                    w.proj[(i, j)] *= w.d[i] * w.d[j];
                }
            }
            gemm(w.mid.as_mut(), w.vm.as_ref(), w.proj.as_ref());
            let mut o = row_major_mut(dst, n, n);
            gemm(o.as_mut(), w.mid.as_ref(), w.vm.as_ref().adjoint());
            hermitise(o.rb_mut());
            scale_back(o, units.forces(true), line)?;
        } else {
            // V (D β)
            for j in 0..c {
                for i in 0..k {
                    w.beta[(i, j)] *= w.d[i];
                }
            }
            let mut o = row_major_mut(dst, n, c);
            gemm(o.as_mut(), w.vm.as_ref(), w.beta.as_ref());
            scale_back(o, units.forces(false), line)?;
        }
        Ok(())
    })
}

/// The responses of forces through transfer paths, per line: `Y f`
/// (`(n_lines, p, c)` from spectra `(n_lines, n, c)`) or `Y S_ff Yᴴ`
/// (`(n_lines, p, p)` from a CSD `(n_lines, n, n)`, exactly Hermitian).
pub fn predict(
    y: &StackRef<'_>,
    forces: &Responses<'_>,
    out: &mut [c64],
    threads: usize,
) -> Result<()> {
    let [nf, p, n] = y.shape();
    let f = forces.stack();
    let [nff, nn, c] = f.shape();
    let csd = matches!(forces, Responses::Csd(_));
    if nff != nf || nn != n || (csd && c != n) {
        return Err(FbsError::shape(
            "forces",
            format!("({nff}, {nn}, {c}) does not fit FRFs of shape ({nf}, {p}, {n})"),
        ));
    }
    let q = if csd { p } else { c };
    if out.len() != nf * p * q {
        return Err(FbsError::shape(
            "out",
            "buffer does not match the output shape",
        ));
    }
    let lines = LinesMut::new(out, nf);
    let init = || workspace::mat::<c64>(p, if csd { n } else { 0 });
    for_each_line(nf, threads, init, |t, line| {
        y.check_line_finite("frf", line)?;
        f.check_line_finite("forces", line)?;
        // SAFETY: the driver hands out each line once.
        let mut o = row_major_mut(unsafe { lines.line(line) }, p, q);
        if csd {
            gemm(t.as_mut(), y.line(line), f.line(line));
            gemm(o.as_mut(), t.as_ref(), y.line(line).adjoint());
            for i in 0..p {
                o[(i, i)].im = 0.0;
                for j in 0..i {
                    let z = (o[(i, j)] + o[(j, i)].conj()) * 0.5;
                    o[(i, j)] = z;
                    o[(j, i)] = z.conj();
                }
            }
        } else {
            gemm(o.as_mut(), y.line(line), f.line(line));
        }
        Ok(())
    })
}

struct Work {
    buf: faer::dyn_stack::MemBuffer,
    sd: faer::diag::Diag<c64>,
    gsd: faer::diag::Diag<c64>,
    um: Mat<c64>,
    vm: Mat<c64>,
    hl: Mat<c64>,
    qc: Mat<c64>,
    rr: Mat<c64>,
    qm: Mat<c64>,
    qh: Mat<c64>,
    /// CholeskyQR2's scratch (`Q₁ᴴ`, `L₂⁻¹`).
    q1h: Mat<c64>,
    inv_l2: Mat<c64>,
    l1: Mat<c64>,
    l2: Mat<c64>,
    z: Mat<c64>,
    zz: Mat<c64>,
    beta: Mat<c64>,
    proj: Mat<c64>,
    mid: Mat<c64>,
    s: Vec<f64>,
    p: Vec<f64>,
    d: Vec<f64>,
    gm: Mat<c64>,
    ev: Mat<c64>,
    vm2: Mat<c64>,
    gg: Mat<c64>,
    ww: Mat<c64>,
    gx: Mat<c64>,
    gs: Vec<f64>,
    gp: Vec<f64>,
    gd: Vec<f64>,
}

fn write_report(dst: &mut [f64], c: &LineChoice, s: &[f64]) {
    dst[0] = c.parameter;
    dst[1] = c.rank as f64;
    dst[2] = c.effective_rank;
    dst[3] = c.residual;
    dst[4] = c.norm;
    dst[5] = c.criterion;
    let (smax, smin) = (
        s.first().copied().unwrap_or(0.0),
        s.last().copied().unwrap_or(0.0),
    );
    dst[6] = smax;
    dst[7] = smin;
    dst[8] = if smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };
    dst[9] = 0.0;
}

/// `‖A‖_F²`, read in memory order (the operating data arrive row-major: a
/// column-wise walk would touch a new cache line at every element).
fn frob2(a: MatRef<'_, c64>) -> f64 {
    let (r, c) = (a.nrows(), a.ncols());
    if a.row_stride().unsigned_abs() >= a.col_stride().unsigned_abs() {
        (0..r)
            .map(|i| (0..c).map(|j| a[(i, j)].norm_sqr()).sum::<f64>())
            .sum()
    } else {
        (0..c)
            .map(|j| (0..r).map(|i| a[(i, j)].norm_sqr()).sum::<f64>())
            .sum()
    }
}

/// `dst = a · b` on this thread (every product of a line runs sequentially:
/// the lines are the parallel axis).
#[inline]
fn gemm<L, R>(dst: MatMut<'_, c64>, a: MatRef<'_, L>, b: MatRef<'_, R>)
where
    L: faer::traits::Conjugate<Canonical = c64>,
    R: faer::traits::Conjugate<Canonical = c64>,
{
    matmul(dst, Accum::Replace, a, b, c64::new(1.0, 0.0), Par::Seq);
}

/// Make a square result exactly Hermitian with real auto-spectra (rounding).
fn hermitise(mut o: MatMut<'_, c64>) {
    for i in 0..o.nrows() {
        o[(i, i)].im = 0.0;
        for j in 0..i {
            let z = (o[(i, j)] + o[(j, i)].conj()) * 0.5;
            o[(i, j)] = z;
            o[(j, i)] = z.conj();
        }
    }
}
