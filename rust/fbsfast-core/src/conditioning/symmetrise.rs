//! Reciprocity symmetrisation of FRF pairs (eqs. 4.30–4.33).
//!
//! For a pair of reciprocal FRFs `a = H_ij(ω)`, `b = H_ji(ω)` over a band of
//! lines, the `2 × n_band` matrix `P = [a; b]` has the SVD `P = U Σ Vᴴ`
//! (eq. 4.31); for a reciprocal structure it is rank one, `u₁ ≈ (1, 1)/√2`.
//! The first principal component gives the rank-1 approximation `u₁ u₁ᴴ P`,
//! and the symmetric estimate is the mean of its two rows (eq. 4.33, with
//! the phase of `u₁` cancelling):
//!
//! ```text
//! ĥ_ij = ĥ_ji = ((u₁₁ + u₂₁)/2) · (ū₁₁ a + ū₂₁ b)
//! ```
//!
//! `u₁` is the leading eigenvector of the 2 × 2 Gram matrix `P Pᴴ`, so a
//! pair costs one pass over its lines to accumulate `P Pᴴ` and one to
//! write `ĥ`. The discarded energy `σ₂² / (σ₁² + σ₂²)` says how
//! non-reciprocal the pair was (0 for a perfectly reciprocal pair).

use super::{validate_bands, Band};
use crate::error::{FbsError, Result};
use crate::parallel::{for_each_line, pool};
use crate::scaling::Pow2;
use crate::stack::{LinesMut, StackRef};
use faer::c64;
use rayon::prelude::*;

/// How a pair is made symmetric.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// First principal component of the pair over each band (eq. 4.33).
    Pca,
    /// The arithmetic mean `(a + b) / 2` on every line.
    Mean,
}

/// Two entries `(row, col)` of every line that should be equal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pair {
    pub a: (usize, usize),
    pub b: (usize, usize),
}

/// `Σ|a|²`, `Σ|b|²`, `Σ a b̄` of a pair over a band: the Gram matrix `P Pᴴ`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairGram {
    pub aa: f64,
    pub bb: f64,
    pub ab: c64,
}

impl PairGram {
    /// The coefficients `(α, β)` of `ĥ = α a + β b` (eq. 4.33) and the
    /// discarded energy fraction `σ₂² / (σ₁² + σ₂²)`.
    pub fn pca_coefficients(&self) -> (c64, c64, f64) {
        let trace = self.aa + self.bb;
        // (a NaN trace is treated as an empty band too)
        if trace.is_nan() || trace <= 0.0 || trace.is_infinite() {
            return (c64::new(0.5, 0.0), c64::new(0.5, 0.0), 0.0);
        }
        // The direction and the energy ratio do not depend on the scale:
        // work on the Gram matrix divided by its trace, whose entries are at
        // most 1 (squares of the raw sums over- and underflow).
        let (aa, bb, ab) = (self.aa / trace, self.bb / trace, self.ab / trace);
        let half_diff = 0.5 * (aa - bb);
        let root = half_diff.hypot(ab.norm());
        let l1 = 0.5 + root;
        let l2 = (0.5 - root).max(0.0);
        // Leading eigenvector of [[aa, ab], [āb, bb]]: pick the better
        // conditioned of the two equivalent forms.
        let (u1, u2) = if half_diff >= 0.0 {
            (c64::new(l1 - bb, 0.0), ab.conj())
        } else {
            (ab, c64::new(l1 - aa, 0.0))
        };
        let norm = (u1.norm_sqr() + u2.norm_sqr()).sqrt();
        if norm.is_nan() || norm <= 0.0 {
            // aa == bb and ab == 0: no preferred direction; fall back to the mean.
            return (c64::new(0.5, 0.0), c64::new(0.5, 0.0), l2);
        }
        let (u1, u2) = (u1 / norm, u2 / norm);
        let mean = (u1 + u2) * 0.5;
        (mean * u1.conj(), mean * u2.conj(), l2)
    }
}

/// Check that pairs are in range, off-diagonal, and use every entry once.
pub fn validate_pairs(pairs: &[Pair], rows: usize, cols: usize) -> Result<()> {
    let mut seen = std::collections::HashSet::new();
    for (i, p) in pairs.iter().enumerate() {
        for e in [p.a, p.b] {
            if e.0 >= rows || e.1 >= cols {
                return Err(FbsError::option(
                    "pairs",
                    format!(
                        "pair {i} refers to entry {:?}, outside the ({rows}, {cols}) FRF matrix",
                        e
                    ),
                ));
            }
            if !seen.insert(e) {
                return Err(FbsError::option(
                    "pairs",
                    format!("entry {:?} appears in more than one pair (pair {i})", e),
                ));
            }
        }
        if p.a == p.b {
            return Err(FbsError::option(
                "pairs",
                format!("pair {i} pairs entry {:?} with itself", p.a),
            ));
        }
    }
    Ok(())
}

/// The Gram statistics of every pair over every band: `(n_bands, n_pairs)`.
pub fn pair_gram(
    h: &StackRef<'_>,
    pairs: &[Pair],
    bands: &[Band],
    threads: usize,
) -> Result<Vec<PairGram>> {
    let [nf, rows, cols] = h.shape();
    validate_pairs(pairs, rows, cols)?;
    validate_bands(bands, nf)?;
    let np = pairs.len();
    let mut out = Vec::with_capacity(bands.len() * np);
    let pool = pool(threads)?;
    for band in bands {
        // Stream the band line by line (sequential memory) in fixed blocks of
        // lines, one partial sum per block, added in block order: the sums do
        // not depend on the thread count or on rayon's scheduling.
        let parts: Vec<(Vec<PairGram>, Option<FbsError>)> = pool.install(|| {
            super::line_blocks(band.start, band.stop, 16)
                .into_par_iter()
                .map(|(b0, b1)| {
                    let mut acc = vec![PairGram::default(); np];
                    let mut err = None;
                    for k in b0..b1 {
                        if err.is_none() {
                            if let Err(e) = h.check_line_finite("H", k) {
                                err = Some(e);
                            }
                        }
                        for (g, p) in acc.iter_mut().zip(pairs) {
                            let (a, b) = (h.at(k, p.a.0, p.a.1), h.at(k, p.b.0, p.b.1));
                            g.aa += a.norm_sqr();
                            g.bb += b.norm_sqr();
                            g.ab += a * b.conj();
                        }
                    }
                    (acc, err)
                })
                .collect()
        });
        let mut sums = (vec![PairGram::default(); np], None);
        for (y, ey) in parts {
            for (g, h) in sums.0.iter_mut().zip(&y) {
                g.aa += h.aa;
                g.bb += h.bb;
                g.ab += h.ab;
            }
            sums.1 = super::first_error(sums.1, ey);
        }
        if let Some(e) = sums.1 {
            return Err(e);
        }
        // A pair whose squares over- or underflow (values beyond about
        // 1e±150) is summed again scaled by a power of two: its Gram matrix is
        // then that of the scaled pair (only its ratios are meaningful).
        for (g, p) in sums.0.iter_mut().zip(pairs) {
            let t = g.aa + g.bb;
            let finite = t.is_finite() && g.ab.re.is_finite() && g.ab.im.is_finite();
            if finite && !(t > 0.0 && t < 1e-250) {
                continue;
            }
            let mut amax = 0.0f64;
            for k in band.start..band.stop {
                for z in [h.at(k, p.a.0, p.a.1), h.at(k, p.b.0, p.b.1)] {
                    amax = amax.max(z.re.abs()).max(z.im.abs());
                }
            }
            if let Some(s) = Pow2::to_one(amax) {
                *g = PairGram::default();
                for k in band.start..band.stop {
                    let (a, b) = (
                        s.apply_c(h.at(k, p.a.0, p.a.1)),
                        s.apply_c(h.at(k, p.b.0, p.b.1)),
                    );
                    g.aa += a.norm_sqr();
                    g.bb += b.norm_sqr();
                    g.ab += a * b.conj();
                }
            }
        }
        out.extend(sums.0);
    }
    Ok(out)
}

/// Symmetrise every pair over every band into `out` (`(n_lines, rows,
/// cols)`, C-contiguous, a copy of `h` with the pairs replaced). Returns the
/// discarded energy per band and pair, `(n_bands, n_pairs)` (for the mean,
/// the energy the PCA would discard).
pub fn symmetrise(
    h: &StackRef<'_>,
    pairs: &[Pair],
    bands: &[Band],
    method: Method,
    out: &mut [c64],
    threads: usize,
) -> Result<Vec<f64>> {
    let [nf, rows, cols] = h.shape();
    if out.len() != nf * rows * cols {
        return Err(FbsError::shape("out", "output buffer does not match H"));
    }
    let gram = pair_gram(h, pairs, bands, threads)?;
    let np = pairs.len();
    let coef: Vec<(c64, c64, f64)> = gram
        .iter()
        .map(|g| match method {
            Method::Pca => g.pca_coefficients(),
            Method::Mean => (
                c64::new(0.5, 0.0),
                c64::new(0.5, 0.0),
                g.pca_coefficients().2,
            ),
        })
        .collect();
    // The band of every line (None: copied unchanged).
    let mut band_of = vec![usize::MAX; nf];
    for (i, b) in bands.iter().enumerate() {
        band_of[b.start..b.stop].iter_mut().for_each(|x| *x = i);
    }
    let lines = LinesMut::new(out, nf);
    for_each_line(
        nf,
        threads,
        || Ok(()),
        |_, k| {
            let dst = unsafe { lines.line(k) };
            let b = band_of[k];
            if b == usize::MAX {
                h.check_line_finite("H", k)?; // lines in a band were checked by pair_gram
            }
            for i in 0..rows {
                let row = h.row(k, i);
                for j in 0..cols {
                    dst[i * cols + j] = row.get(j);
                }
            }
            if b != usize::MAX {
                for (p, &(alpha, beta, _)) in pairs.iter().zip(&coef[b * np..(b + 1) * np]) {
                    let v = alpha * h.at(k, p.a.0, p.a.1) + beta * h.at(k, p.b.0, p.b.1);
                    dst[p.a.0 * cols + p.a.1] = v;
                    dst[p.b.0 * cols + p.b.1] = v;
                }
            }
            Ok(())
        },
    )?;
    Ok(coef.iter().map(|c| c.2).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::tests::random_stack;

    fn all_pairs(n: usize) -> Vec<Pair> {
        let mut v = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                v.push(Pair {
                    a: (i, j),
                    b: (j, i),
                });
            }
        }
        v
    }

    #[test]
    fn symmetric_input_is_returned_unchanged() {
        let (nf, n) = (16, 4);
        let mut d = random_stack([nf, n, n], 3);
        for k in 0..nf {
            for i in 0..n {
                for j in 0..i {
                    d[k * n * n + i * n + j] = d[k * n * n + j * n + i];
                }
            }
        }
        let h = StackRef::from_slice(&d, [nf, n, n]);
        let mut out = vec![c64::new(0.0, 0.0); d.len()];
        let bands = [Band { start: 0, stop: 8 }, Band { start: 8, stop: 16 }];
        let e = symmetrise(&h, &all_pairs(n), &bands, Method::Pca, &mut out, 2).unwrap();
        let err = d
            .iter()
            .zip(&out)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(err < 1e-13, "{err}");
        assert!(e.iter().all(|&x| x < 1e-13));
    }

    #[test]
    fn pca_matches_the_mean_of_the_rank_one_rows() {
        // A scaled, noisy copy: b = 1.2 a + small noise.
        let nf = 32;
        let a = random_stack([nf, 1, 1], 4);
        let noise = random_stack([nf, 1, 1], 5);
        let mut d = vec![c64::new(0.0, 0.0); nf * 4];
        for k in 0..nf {
            d[k * 4 + 1] = a[k];
            d[k * 4 + 2] = a[k] * 1.2 + noise[k] * 0.01;
        }
        let h = StackRef::from_slice(&d, [nf, 2, 2]);
        let mut out = vec![c64::new(0.0, 0.0); d.len()];
        let pairs = [Pair {
            a: (0, 1),
            b: (1, 0),
        }];
        let e = symmetrise(
            &h,
            &pairs,
            &[Band { start: 0, stop: nf }],
            Method::Pca,
            &mut out,
            1,
        )
        .unwrap();
        // reference: SVD of the 2 × nf matrix by the 2 × 2 Gram, computed explicitly
        let mut g = PairGram::default();
        for k in 0..nf {
            g.aa += d[k * 4 + 1].norm_sqr();
            g.bb += d[k * 4 + 2].norm_sqr();
            g.ab += d[k * 4 + 1] * d[k * 4 + 2].conj();
        }
        // power iteration for u1
        let (mut u1, mut u2) = (c64::new(1.0, 0.0), c64::new(1.0, 0.0));
        for _ in 0..200 {
            let (v1, v2) = (u1 * g.aa + u2 * g.ab, u1 * g.ab.conj() + u2 * g.bb);
            let nrm = (v1.norm_sqr() + v2.norm_sqr()).sqrt();
            u1 = v1 / nrm;
            u2 = v2 / nrm;
        }
        for k in 0..nf {
            let proj = u1.conj() * d[k * 4 + 1] + u2.conj() * d[k * 4 + 2];
            let want = (u1 + u2) * 0.5 * proj;
            assert!((out[k * 4 + 1] - want).norm() < 1e-12);
            assert_eq!(out[k * 4 + 1], out[k * 4 + 2]);
        }
        assert!(e[0] > 0.0 && e[0] < 1e-3);
    }

    #[test]
    fn bad_pairs_are_rejected() {
        let d = random_stack([2, 3, 3], 1);
        let h = StackRef::from_slice(&d, [2, 3, 3]);
        let mut out = vec![c64::new(0.0, 0.0); d.len()];
        let band = [Band { start: 0, stop: 2 }];
        let bad = [Pair {
            a: (0, 3),
            b: (3, 0),
        }];
        assert!(symmetrise(&h, &bad, &band, Method::Pca, &mut out, 1)
            .unwrap_err()
            .to_string()
            .contains("outside"));
        let dup = [
            Pair {
                a: (0, 1),
                b: (1, 0),
            },
            Pair {
                a: (0, 1),
                b: (2, 0),
            },
        ];
        assert!(symmetrise(&h, &dup, &band, Method::Pca, &mut out, 1)
            .unwrap_err()
            .to_string()
            .contains("more than one"));
    }
}
