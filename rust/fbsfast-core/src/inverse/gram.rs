//! Tikhonov and TSVD lines by the eigen-decomposition of the Gram matrix `HᴴH`.

use super::*;

/// The accuracy the normal-equations (Gram) form must certify to be used:
/// its relative deviation from the SVD form, estimated as `10 ε (σ₁/λ)²`
/// (Tikhonov) or `10 ε (σ₁/σ_r)²` (TSVD of rank `r`), must stay below this.
pub const GRAM_TOL: f64 = 1e-8;

/// A regularised line by the eigen-decomposition of the Gram matrix
/// `G = Hᴴ H = V Σ² Vᴴ` (`n × n`, a fraction of an SVD's cost with `m ≫ n`):
/// `g = Hᴴ u`, `qᵢ = ‖vᵢᴴ g‖²` (`= σᵢ² pᵢ`), `f = V diag(φᵢ/σᵢ²) Vᴴ g` and,
/// for a CSD, `S_ff = V D (Vᴴ Hᴴ S H V) D Vᴴ` with `D = diag(φᵢ/σᵢ²)`.
/// Squaring loses the singular values below `√ε σ₁`, so the form is used
/// only where the chosen filter discards them (see [`GRAM_TOL`]); returns
/// `false` (nothing written) for a line the SVD must redo.
#[allow(clippy::too_many_arguments)]
pub(super) fn gram_line(
    w: &mut Work,
    uv: ScaledU<'_>,
    csd: bool,
    reg: &Regularisation,
    given_here: f64,
    units: Units,
    line: usize,
    report: &mut [f64],
    forces: Option<&mut [c64]>,
    curves: Option<&mut [f64]>,
) -> Result<bool> {
    let (m, n) = (w.hl.nrows(), w.hl.ncols());
    gemm(w.gm.as_mut(), w.hl.as_ref().adjoint(), w.hl.as_ref());
    let evd = faer::linalg::evd::self_adjoint_evd(
        w.gm.as_ref(),
        w.gsd.as_mut(),
        Some(w.ev.as_mut()),
        Par::Seq,
        MemStack::new(&mut w.buf),
        Default::default(),
    );
    if evd.is_err() {
        return Ok(false);
    }
    // descending, as singular values
    let ev = w.gsd.column_vector();
    let l1 = ev[n - 1].re.max(0.0);
    for i in 0..n {
        let lam = ev[n - 1 - i].re;
        w.gs[i] = if lam > 0.0 { lam.sqrt() } else { 0.0 };
        for r in 0..n {
            w.vm2[(r, i)] = w.ev[(r, n - 1 - i)];
        }
    }
    let total = if csd {
        // T = Hᴴ S, W = Vᴴ (T H) V
        uv.product(w.gg.as_mut(), w.hl.as_ref().adjoint());
        gemm(w.gm.as_mut(), w.gg.as_ref(), w.hl.as_ref());
        gemm(w.ev.as_mut(), w.vm2.as_ref().adjoint(), w.gm.as_ref());
        gemm(w.ww.as_mut(), w.ev.as_ref(), w.vm2.as_ref());
        uv.trace()
    } else {
        uv.product(w.gg.as_mut(), w.hl.as_ref().adjoint());
        gemm(w.ww.as_mut(), w.vm2.as_ref().adjoint(), w.gg.as_ref());
        uv.frob2()
    };
    // the line at unit scale (`units`): the choice works on σ_s, p = q/σ_s²
    for i in 0..n {
        let q = if csd {
            w.ww[(i, i)].re.max(0.0)
        } else {
            (0..w.ww.ncols()).map(|j| w.ww[(i, j)].norm_sqr()).sum()
        };
        let s = w.gs[i];
        w.gp[i] = if s > 0.0 { q / (s * s) } else { 0.0 };
    }
    let inside: f64 = w.gp.iter().sum();
    let sp = Spectrum {
        s: &w.gs,
        p: &w.gp,
        outside: (total - inside).max(0.0),
        m,
    };
    let chosen = sp.choose(reg, given_here);
    // the deviation bound of the squared form at this choice
    let s1 = w.gs[0];
    let floor = match reg.filter {
        Filter::Tikhonov => chosen.parameter,
        Filter::Tsvd => {
            if chosen.rank == 0 {
                s1
            } else {
                w.gs[chosen.rank - 1]
            }
        }
    };
    // the curves of a band choice read every parameter of their grid, down to
    // far below the line's own choice: there every singular value counts, and
    // each must be resolved by the squared form (the test of the report's σ_min)
    let smin = w.gs[n - 1];
    let resolved_min = smin * smin > 1e3 * f64::EPSILON * s1 * s1;
    let resolved = l1 > 0.0
        && floor > 0.0
        && 10.0 * f64::EPSILON * (s1 / floor).powi(2) <= GRAM_TOL
        && (curves.is_none() || resolved_min);
    if !resolved {
        return Ok(false);
    }
    if let Some(cv) = curves {
        let n_grid = cv.len() / 3;
        let (rho2, rest) = cv.split_at_mut(n_grid);
        let (eta2, dof) = rest.split_at_mut(n_grid);
        sp.curves(reg, rho2, eta2, dof);
    }
    // singular values below √ε σ₁ are not resolved by the squared form (`resolved_min`)
    units.write_report(report, reg, &chosen, &w.gs);
    if !resolved_min {
        report[7] = f64::NAN;
        report[8] = f64::NAN;
    }
    report[9] = 2.0;
    let Some(dst) = forces else {
        return Ok(true);
    };
    // D = φ/σ_s²: the forces at unit scale V D Vᴴ g_s, scaled back at the end
    for i in 0..n {
        let phi = sp.filter(reg, &chosen, i);
        let ss = w.gs[i];
        w.gd[i] = if phi > 0.0 && ss > 0.0 {
            phi / (ss * ss)
        } else {
            0.0
        };
    }
    if csd {
        // S_ff = X S Xᴴ with X = V D Vᴴ Hᴴ formed (n × m): the sandwich
        // V D (Vᴴ Hᴴ S H V) D Vᴴ would weigh the rounding of Hᴴ S H by 1/λ⁴
        for j in 0..n {
            for i in 0..n {
                w.ev[(i, j)] = w.vm2[(i, j)] * w.gd[j];
            }
        }
        gemm(w.gm.as_mut(), w.ev.as_ref(), w.vm2.as_ref().adjoint());
        gemm(w.gg.as_mut(), w.gm.as_ref(), w.hl.as_ref().adjoint());
        uv.product(w.gx.as_mut(), w.gg.as_ref());
        let mut o = row_major_mut(dst, n, n);
        gemm(o.as_mut(), w.gx.as_ref(), w.gg.as_ref().adjoint());
        hermitise(o.rb_mut());
        scale_back(o, units.forces(true), line)?;
    } else {
        let c = w.ww.ncols();
        for j in 0..c {
            for i in 0..n {
                w.ww[(i, j)] *= w.gd[i];
            }
        }
        let mut o = row_major_mut(dst, n, c);
        gemm(o.as_mut(), w.vm2.as_ref(), w.ww.as_ref());
        scale_back(o, units.forces(false), line)?;
    }
    Ok(true)
}
