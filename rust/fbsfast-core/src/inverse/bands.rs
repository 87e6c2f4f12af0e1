//! One regularisation parameter per band of lines, in one call: the
//! criterion curves of every line (a pass without forces), reduced per band
//! ([`crate::regularisation::band_parameters`]), then every line solved with
//! its band's parameter — the same per-line kernels as [`super::identify`].

use super::{identify_scaled, BandPass, Outputs, Responses, REPORT_COLUMNS};
use crate::error::{FbsError, Result};
use crate::regularisation::{band_parameters, band_search, BandCurves, Choice, Regularisation};
use crate::stack::StackRef;
use crate::workspace;

/// [`identify`] with the parameter chosen per band: `band[line]` is the band
/// of each line (`0..n_bands`); `given` is the discrepancy target `τ δ` per
/// line where the choice needs one. `out.curves` must be None (the curves
/// are this call's own).
pub fn identify_in_bands(
    h: &StackRef<'_>,
    responses: &Responses<'_>,
    reg: &Regularisation,
    given: Option<&[f64]>,
    band: &[usize],
    out: Outputs<'_>,
    threads: usize,
) -> Result<()> {
    let [nf, m, n] = h.shape();
    if band.len() != nf {
        return Err(FbsError::shape(
            "band",
            format!("{} band indices for {nf} lines", band.len()),
        ));
    }
    if let Some(k) = band.iter().position(|&b| b >= nf.max(1)) {
        return Err(FbsError::invalid(
            "band",
            format!("index {} at line {k} is not a band of {nf} lines", band[k]),
        ));
    }
    if !matches!(
        reg.choice,
        Choice::Gcv | Choice::LCurve | Choice::Discrepancy
    ) {
        return Err(FbsError::option(
            "band",
            "a band choice needs choice 'gcv', 'lcurve' or 'discrepancy'",
        ));
    }
    if out.curves.is_some() {
        return Err(FbsError::option("curves", "a band choice writes no curves"));
    }
    let (search, n_grid) = band_search(reg, m.min(n));
    let mut curves = workspace::vec(nf * 3 * n_grid, 0.0)?;
    let mut first = workspace::vec(nf * REPORT_COLUMNS.len(), 0.0)?;
    let mut exponents = workspace::vec(2 * nf, 0i32)?;
    identify_scaled(
        h,
        responses,
        &search,
        given,
        Outputs {
            forces: None,
            report: &mut first,
            curves: Some(&mut curves),
        },
        Some(BandPass::Curves(&mut exponents)),
        threads,
    )?;
    let sigma_max: Vec<f64> = first
        .chunks_exact(REPORT_COLUMNS.len())
        .map(|r| r[6])
        .collect();
    let (solve, values) = band_parameters(
        reg,
        &search,
        &BandCurves {
            curves: &curves,
            n_grid,
            sigma_max: &sigma_max,
            exponents: &exponents,
        },
        band,
        m,
        given,
    );
    identify_scaled(
        h,
        responses,
        &solve,
        Some(&values),
        out,
        Some(BandPass::Solve),
        threads,
    )
}
