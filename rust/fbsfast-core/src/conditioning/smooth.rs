//! PCA smoothing of FRFs over frequency bands (eqs. 4.26–4.29).
//!
//! In a band of lines, the FRF vectors `{H_j(ω_k)}` — the column of input
//! `j` at line `k`, over all outputs — are the observations. Their matrix
//! `O = [… H_j(ω_k) …]` (outputs × inputs·lines) has the SVD
//! `O = U Σ Vᴴ = U H'` (eq. 4.27): the columns of `U` are the principal
//! output patterns, `H'` the principal components by decreasing variance.
//! Keeping the `r` largest, `Ô = U_r U_rᴴ O` (eqs. 4.28–4.29): every line is
//! projected on the same `r`-dimensional output subspace, and the rejected
//! components are treated as perturbation (noise).
//!
//! `U` and `Σ` come from the Hermitian eigendecomposition of the Gram matrix
//! `O Oᴴ = Σ_k H_k H_kᴴ`, accumulated line by line in parallel (only its
//! lower triangle): one pass over the band, no `outputs × inputs·lines`
//! copy. Singular values below about `1e-8 σ₁` are not resolved by the
//! Gram matrix (they are reported as computed, clipped at zero); the kept
//! subspace is accurate to rounding when it is separated from the rest.
//!
//! That is [`Axis::Inputs`] (one observation per input). [`Axis::Outputs`]
//! smooths the other way: the observations are the rows (one per output
//! and line), the principal patterns live in input space.

use super::{validate_bands, Band};
use crate::error::{FbsError, Result};
use crate::parallel::{for_each_line, pool};
use crate::scaling::Pow2;
use crate::stack::{LinesMut, StackRef};
use crate::workspace;
use faer::dyn_stack::MemStack;
use faer::linalg::evd::{self, ComputeEigenvectors};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::{c64, Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

/// What each observation vector belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// One FRF vector per input and line, over all outputs (eq. 4.26): the
    /// principal patterns are output (response) patterns.
    Inputs,
    /// One FRF vector per output and line, over all inputs: the principal
    /// patterns are input patterns.
    Outputs,
}

/// How many principal components a band keeps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Components {
    /// Exactly `r`.
    Fixed(usize),
    /// The fewest whose squared singular values reach this fraction of the total.
    Energy(f64),
}

/// Per band: the singular values (non-increasing) and the kept count.
#[derive(Clone, Debug, Default)]
pub struct SmoothInfo {
    /// `(n_bands, k)` row-major, `k` the pattern dimension.
    pub singular_values: Vec<f64>,
    pub kept: Vec<usize>,
    pub k: usize,
}

/// Line `k` of `h`, as seen along `axis` (patterns run down the columns).
#[inline]
fn oriented<'a>(h: &StackRef<'a>, k: usize, axis: Axis) -> MatRef<'a, c64> {
    match axis {
        Axis::Inputs => h.line(k),
        Axis::Outputs => h.line(k).transpose(),
    }
}

/// `G = Σ_k H_k H_kᴴ` over `band` (lower triangle), `H_k` multiplied by
/// `scale` if given: one partial sum per fixed block of lines, added in
/// block order (independent of the thread count and of rayon's scheduling);
/// the lines are checked for NaN/Inf on the way.
fn band_gram(
    h: &StackRef<'_>,
    band: &Band,
    axis: Axis,
    d: usize,
    pool: &rayon::ThreadPool,
    scale: Option<Pow2>,
) -> Result<Mat<c64>> {
    let parts: Vec<(Mat<c64>, Option<FbsError>)> = pool.install(|| {
        super::line_blocks(band.start, band.stop, 8)
            .into_par_iter()
            .map(|(b0, b1)| {
                let mut g = match workspace::mat::<c64>(d, d) {
                    Ok(g) => g,
                    Err(e) => return (Mat::zeros(0, 0), Some(e)),
                };
                let mut tmp = Mat::<c64>::zeros(0, 0);
                let mut err = None;
                for k in b0..b1 {
                    if let Err(e) = h.check_line_finite("H", k) {
                        if err.is_none() {
                            err = Some(e);
                        }
                        continue;
                    }
                    let mut hk = oriented(h, k, axis);
                    if let Some(p) = scale {
                        tmp.resize_with(hk.nrows(), hk.ncols(), |_, _| c64::new(0.0, 0.0));
                        p.scale_into(tmp.as_mut(), hk);
                        hk = tmp.as_ref();
                    }
                    triangular::matmul(
                        g.as_mut(),
                        BlockStructure::TriangularLower,
                        Accum::Add,
                        hk,
                        BlockStructure::Rectangular,
                        hk.adjoint(),
                        BlockStructure::Rectangular,
                        c64::new(1.0, 0.0),
                        Par::Seq,
                    );
                }
                (g, err)
            })
            .collect()
    });
    let mut gram = workspace::mat::<c64>(d, d)?;
    let mut err = None;
    for (g, e) in parts {
        err = super::first_error(err, e);
        if err.is_none() {
            gram += g;
        }
    }
    match err {
        Some(e) => Err(e),
        None => Ok(gram),
    }
}

/// Whether a Gram matrix is finite and its trace not in the underflow
/// range (where the eigenvalues lose their digits).
fn gram_in_range(g: &Mat<c64>) -> bool {
    let mut trace = 0.0;
    for j in 0..g.ncols() {
        for i in j..g.nrows() {
            let z = g[(i, j)];
            if !(z.re.is_finite() && z.im.is_finite()) {
                return false;
            }
        }
        trace += g[(j, j)].re;
    }
    !(trace > 0.0 && trace < 1e-250)
}

/// The largest `|re|`, `|im|` of the band's lines.
fn band_amax(h: &StackRef<'_>, band: &Band) -> f64 {
    let mut amax = 0.0f64;
    for k in band.start..band.stop {
        let l = h.line(k);
        for j in 0..l.ncols() {
            for i in 0..l.nrows() {
                let z = l[(i, j)];
                amax = amax.max(z.re.abs()).max(z.im.abs());
            }
        }
    }
    amax
}

/// Smooth every band of `h` into `out` (`(n_lines, rows, cols)`,
/// C-contiguous). Lines outside the bands are copied unchanged.
pub fn smooth(
    h: &StackRef<'_>,
    bands: &[Band],
    components: Components,
    axis: Axis,
    out: &mut [c64],
    threads: usize,
) -> Result<SmoothInfo> {
    let [nf, rows, cols] = h.shape();
    if out.len() != nf * rows * cols {
        return Err(FbsError::shape("out", "output buffer does not match H"));
    }
    validate_bands(bands, nf)?;
    // d: pattern dimension, w: observations per line.
    let (d, w) = match axis {
        Axis::Inputs => (rows, cols),
        Axis::Outputs => (cols, rows),
    };
    match components {
        Components::Fixed(r) => {
            for (i, b) in bands.iter().enumerate() {
                let max = d.min(w * b.len());
                if r == 0 || r > max {
                    return Err(FbsError::option(
                        "n_components",
                        format!(
                            "must be between 1 and {max} for band {i} ({}..{}: {d} patterns, {} observations), got {r}",
                            b.start,
                            b.stop,
                            w * b.len()
                        ),
                    ));
                }
            }
        }
        Components::Energy(f) => {
            if !(f > 0.0 && f <= 1.0) {
                return Err(FbsError::option(
                    "energy",
                    format!("must be in (0, 1], got {f}"),
                ));
            }
        }
    }
    let pool = pool(threads)?;
    let mut info = SmoothInfo {
        singular_values: Vec::with_capacity(bands.len() * d),
        kept: Vec::new(),
        k: d,
    };
    let mut bases: Vec<Mat<c64>> = Vec::with_capacity(bands.len());
    let evd_req = evd::self_adjoint_evd_scratch::<c64>(
        d,
        ComputeEigenvectors::Yes,
        Par::Seq,
        Default::default(),
    );
    for band in bands {
        let mut scale = None;
        let mut gram = band_gram(h, band, axis, d, &pool, None)?;
        if !gram_in_range(&gram) {
            // the squares left the floating-point range (values beyond about
            // 1e±150): accumulate the band scaled by a power of two
            let amax = band_amax(h, band);
            scale = Pow2::to_one(amax);
            if scale.is_some() {
                gram = band_gram(h, band, axis, d, &pool, scale)?;
            }
        }
        let mut eig = faer::diag::Diag::<c64>::zeros(d);
        let mut u = workspace::mat::<c64>(d, d)?;
        let mut buf = workspace::buffer(evd_req)?;
        evd::self_adjoint_evd(
            gram.as_ref(),
            eig.as_mut(),
            Some(u.as_mut()),
            Par::Seq,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .map_err(|_| FbsError::NoConvergence { line: band.start })?;
        // Eigenvalues come non-decreasing: reverse to get σ₁ ≥ σ₂ ≥ …
        let ev = eig.column_vector();
        let back = scale.map(Pow2::inverse);
        let sv: Vec<f64> = (0..d)
            .rev()
            .map(|i| {
                let s = ev[i].re.max(0.0).sqrt();
                back.map_or(s, |b| b.apply(s))
            })
            .collect();
        let r = match components {
            Components::Fixed(r) => r,
            Components::Energy(f) => {
                let total: f64 = sv.iter().map(|s| s * s).sum();
                let mut acc = 0.0;
                let mut r = d;
                for (i, s) in sv.iter().enumerate() {
                    acc += s * s;
                    if acc >= f * total * (1.0 - 1e-12) {
                        r = i + 1;
                        break;
                    }
                }
                r.max(1)
            }
        };
        // U_r: the eigenvectors of the r largest eigenvalues.
        let basis = Mat::from_fn(d, r, |i, j| u[(i, d - 1 - j)]);
        info.singular_values.extend_from_slice(&sv);
        info.kept.push(r);
        bases.push(basis);
    }
    let mut band_of = vec![usize::MAX; nf];
    for (i, b) in bands.iter().enumerate() {
        band_of[b.start..b.stop].iter_mut().for_each(|x| *x = i);
    }
    let max_r = info.kept.iter().copied().max().unwrap_or(0);
    let lines = LinesMut::new(out, nf);
    for_each_line(
        nf,
        threads,
        || workspace::mat::<c64>(max_r, w),
        |t, k| {
            let dst = unsafe { lines.line(k) };
            // The output line viewed like the input (patterns down the columns).
            let o: MatMut<'_, c64> = match axis {
                Axis::Inputs => crate::stack::row_major_mut(dst, rows, cols),
                Axis::Outputs => crate::stack::row_major_mut(dst, rows, cols).transpose_mut(),
            };
            let hk = oriented(h, k, axis);
            match band_of[k] {
                usize::MAX => {
                    h.check_line_finite("H", k)?;
                    let mut o = o;
                    o.copy_from(hk);
                }
                b => {
                    // Ĥ_k = U_r (U_rᴴ H_k)   (eq. 4.29)
                    let ur = bases[b].as_ref();
                    let r = ur.ncols();
                    let mut tk = t.as_mut().submatrix_mut(0, 0, r, w);
                    matmul(
                        tk.as_mut(),
                        Accum::Replace,
                        ur.adjoint(),
                        hk,
                        c64::new(1.0, 0.0),
                        Par::Seq,
                    );
                    matmul(
                        o,
                        Accum::Replace,
                        ur,
                        tk.as_ref(),
                        c64::new(1.0, 0.0),
                        Par::Seq,
                    );
                }
            }
            Ok(())
        },
    )?;
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::tests::random_stack;

    #[test]
    fn all_components_return_the_input() {
        let (nf, p, q) = (12, 5, 3);
        let d = random_stack([nf, p, q], 7);
        let h = StackRef::from_slice(&d, [nf, p, q]);
        let mut out = vec![c64::new(0.0, 0.0); d.len()];
        for (axis, k) in [(Axis::Inputs, p), (Axis::Outputs, q)] {
            let info = smooth(
                &h,
                &[Band { start: 0, stop: 6 }, Band { start: 6, stop: 12 }],
                Components::Fixed(k),
                axis,
                &mut out,
                2,
            )
            .unwrap();
            let err = d
                .iter()
                .zip(&out)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            assert!(err < 1e-12, "{axis:?}: {err}");
            assert_eq!(info.kept, vec![k, k]);
        }
    }

    #[test]
    fn low_rank_data_is_recovered_from_noise_free_patterns() {
        // H_k = A C_k with A (p × 2): rank-2 output space; 2 components reproduce it.
        let (nf, p, q) = (10, 6, 4);
        let a = random_stack([1, p, 2], 8);
        let c = random_stack([nf, 2, q], 9);
        let mut d = vec![c64::new(0.0, 0.0); nf * p * q];
        for k in 0..nf {
            for i in 0..p {
                for j in 0..q {
                    d[k * p * q + i * q + j] = (0..2)
                        .map(|t| a[i * 2 + t] * c[k * 2 * q + t * q + j])
                        .sum();
                }
            }
        }
        let h = StackRef::from_slice(&d, [nf, p, q]);
        let mut out = vec![c64::new(0.0, 0.0); d.len()];
        let info = smooth(
            &h,
            &[Band { start: 0, stop: nf }],
            Components::Energy(0.999999),
            Axis::Inputs,
            &mut out,
            1,
        )
        .unwrap();
        assert_eq!(info.kept, vec![2]);
        let err = d
            .iter()
            .zip(&out)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(err < 1e-12);
        assert!(info.singular_values[2] < 1e-6 * info.singular_values[0]);
    }

    #[test]
    fn too_many_components_is_an_error() {
        let d = random_stack([2, 4, 1], 1);
        let h = StackRef::from_slice(&d, [2, 4, 1]);
        let mut out = vec![c64::new(0.0, 0.0); d.len()];
        // band of 2 lines × 1 input = 2 observations: at most 2 components
        let e = smooth(
            &h,
            &[Band { start: 0, stop: 2 }],
            Components::Fixed(3),
            Axis::Inputs,
            &mut out,
            1,
        )
        .unwrap_err();
        assert!(e.to_string().contains("between 1 and 2"), "{e}");
    }
}
