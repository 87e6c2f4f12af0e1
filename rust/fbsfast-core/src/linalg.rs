//! Batched SVD, pseudo-inverse and the coupling kernel `x · C⁺ · y`.
//!
//! - [`svd`]: `A = U Σ Vᴴ` per line (eq. 4.13), thin, as
//!   `np.linalg.svd(a, full_matrices=False)`;
//! - [`pinv`]: `A⁺ = V_r Σ_r⁻¹ U_rᴴ` per line (eq. 4.25) with the truncation
//!   rules of [`crate::truncation`];
//! - [`kernel`]: `v = x · C⁺ · y` per line (eqs. 4.12, 4.15, 4.25) without
//!   forming `C⁺`: the factors are applied to the smaller side first.
//!
//! Inputs are strided views; outputs are the caller's C-contiguous buffers,
//! written line by line in parallel.

use crate::error::{FbsError, Result};
use crate::factor::{Factorizer, SolveOptions};
pub use crate::info::Info;
use crate::parallel::for_each_line;
use crate::scaling::{amax, Pow2};
#[cfg(test)]
use crate::stack::row_major;
use crate::stack::{all_finite_slice, row_major_mut, LinesMut, StackRef};
use crate::workspace;
use faer::dyn_stack::MemStack;
use faer::linalg::matmul::matmul;
use faer::linalg::svd::{self as faer_svd, ComputeSvdVectors};
use faer::prelude::ReborrowMut;
use faer::{c64, Accum, Mat, MatMut, MatRef, Par};

/// Thin SVD of every line: `s` is `(n_lines, k)`, `u` `(n_lines, m, k)` and
/// `vh` `(n_lines, k, n)`, all C-contiguous, `k = min(m, n)`.
pub fn svd(
    a: &StackRef<'_>,
    s: &mut [f64],
    uv: Option<(&mut [c64], &mut [c64])>,
    threads: usize,
) -> Result<()> {
    let [nf, m, n] = a.shape();
    let k = m.min(n);
    if s.len() != nf * k {
        return Err(FbsError::shape(
            "s",
            format!("buffer of {} values, need {}", s.len(), nf * k),
        ));
    }
    let compute_uv = uv.is_some();
    let (u_out, vh_out) = match uv {
        Some((u, vh)) => {
            if u.len() != nf * m * k || vh.len() != nf * k * n {
                return Err(FbsError::shape(
                    "u/vh",
                    "output buffers do not match the input shape",
                ));
            }
            (Some(LinesMut::new(u, nf)), Some(LinesMut::new(vh, nf)))
        }
        None => (None, None),
    };
    let s_out = LinesMut::new(s, nf);
    if k == 0 {
        return Ok(());
    }
    let vectors = if compute_uv {
        ComputeSvdVectors::Thin
    } else {
        ComputeSvdVectors::No
    };
    let req = faer_svd::svd_scratch::<c64>(m, n, vectors, vectors, Par::Seq, Default::default());
    let init = || {
        let (um, vm) = if compute_uv {
            (workspace::mat(m, k)?, workspace::mat(n, k)?)
        } else {
            (Mat::zeros(0, 0), Mat::zeros(0, 0))
        };
        Ok((
            workspace::buffer(req)?,
            faer::diag::Diag::<c64>::zeros(k),
            um,
            vm,
            workspace::mat::<c64>(m, n)?,
        ))
    };
    for_each_line(nf, threads, init, |(buf, sd, um, vm, scaled), line| {
        a.check_line_finite("a", line)?;
        let stack = MemStack::new(buf);
        let (uo, vo) = if compute_uv {
            (Some(um.as_mut()), Some(vm.as_mut()))
        } else {
            (None, None)
        };
        // far from 1: decompose 2^e A (exact), scale the singular values back
        let scale = Pow2::of(a.line(line));
        let src = match scale {
            Some(p) => {
                p.scale_into(scaled.as_mut(), a.line(line));
                scaled.as_ref()
            }
            None => a.line(line),
        };
        faer_svd::svd(
            src,
            sd.as_mut(),
            uo,
            vo,
            Par::Seq,
            stack,
            Default::default(),
        )
        .map_err(|_| FbsError::NoConvergence { line })?;
        // SAFETY: the driver hands out each line once.
        let s_line = unsafe { s_out.line(line) };
        let sc = sd.column_vector();
        let back = scale.map(Pow2::inverse);
        for i in 0..k {
            s_line[i] = back.map_or(sc[i].re, |b| b.apply(sc[i].re));
        }
        if let (Some(u_out), Some(vh_out)) = (&u_out, &vh_out) {
            let mut u_dst = row_major_mut(unsafe { u_out.line(line) }, m, k);
            u_dst.copy_from(um.as_ref());
            // vh = Vᴴ: (k × n)
            let mut vh_dst = row_major_mut(unsafe { vh_out.line(line) }, k, n);
            vh_dst.copy_from(vm.as_ref().adjoint());
        }
        Ok(())
    })
}

/// The truncated pseudo-inverse of every line: `out` is `(n_lines, n, m)`
/// for an `(n_lines, m, n)` input.
pub fn pinv(
    a: &StackRef<'_>,
    opts: &SolveOptions,
    out: &mut [c64],
    with_sv: bool,
    threads: usize,
) -> Result<Info> {
    opts.truncation.validate()?;
    let [nf, m, n] = a.shape();
    if out.len() != nf * n * m {
        return Err(FbsError::shape(
            "out",
            "output buffer does not match the input shape",
        ));
    }
    let mut info = Info::new(nf, m.min(n), with_sv)?;
    {
        let out_lines = LinesMut::new(out, nf);
        let info_lines = info.writer();
        let svd_only = SolveOptions {
            method: crate::factor::Method::Svd,
            singular_values: with_sv,
            ..*opts
        };
        let atol = opts.truncation.atol;
        let init = || Ok((Factorizer::new(m, n, 1, svd_only)?, workspace::mat(m, n)?));
        for_each_line(nf, threads, init, |(f, scaled), line| {
            a.check_line_finite("a", line)?;
            // far from 1: every factorisation (LU, QR, SVD) of Ĉ = 2^e C,
            // exact, so that none works among subnormals; C⁺ = 2^e Ĉ⁺
            let (e, c) = brought_to_one(a.line(line), scaled);
            f.set_atol(e.map_or(atol, |p| p.apply(atol)));
            let li = f.factor_pinv(c, line)?;
            // SAFETY: the driver hands out each line once.
            let dst = unsafe { out_lines.line(line) };
            let li = f.apply_or_refactor(li, c, line, "the pseudo-inverse", |f| {
                let mut out = row_major_mut(dst, n, m);
                f.pinv_into(out.rb_mut());
                if let Some(p) = e {
                    p.scale_in_place(out);
                }
                Ok(all_finite_slice(dst))
            })?;
            unsafe { info_lines.put_scaled(line, li, f, e.map(Pow2::inverse)) };
            Ok(())
        })?;
    }
    Ok(info)
}

/// `v = x · C⁺ · y` for every line (eq. 4.12 with eq. 4.25): `x` is
/// `(n_lines, p, n)`, `C` `(n_lines, m, n)`, `y` `(n_lines, m, q)`, `out`
/// `(n_lines, p, q)`.
pub fn kernel(
    x: &StackRef<'_>,
    c: &StackRef<'_>,
    y: &StackRef<'_>,
    opts: &SolveOptions,
    out: &mut [c64],
    with_sv: bool,
    threads: usize,
) -> Result<Info> {
    opts.truncation.validate()?;
    let [nf, m, n] = c.shape();
    let [nx, p, nn] = x.shape();
    let [ny, mm, q] = y.shape();
    if nx != nf || ny != nf {
        return Err(FbsError::shape(
            "x/C/y",
            format!("different numbers of lines: x has {nx}, C has {nf}, y has {ny}"),
        ));
    }
    if nn != n {
        return Err(FbsError::shape("x", format!("has {nn} columns but C has {n} columns (x @ pinv(C) needs x.shape[-1] == C.shape[-1])")));
    }
    if mm != m {
        return Err(FbsError::shape(
            "y",
            format!(
                "has {mm} rows but C has {m} rows (pinv(C) @ y needs y.shape[-2] == C.shape[-2])"
            ),
        ));
    }
    if out.len() != nf * p * q {
        return Err(FbsError::shape(
            "out",
            "output buffer does not match (n_lines, p, q)",
        ));
    }
    let mut info = Info::new(nf, m.min(n), with_sv)?;
    {
        let out_lines = LinesMut::new(out, nf);
        let info_lines = info.writer();
        // Apply C⁺ to the thinner side: Cc⁺ y (n × q) when q ≤ p, else x Cc⁺ (p × m).
        let right = q <= p;
        let atol = opts.truncation.atol;
        let init = || {
            let w = if right {
                workspace::mat(n, q)?
            } else {
                workspace::mat(p, m)?
            };
            let opts = SolveOptions {
                singular_values: with_sv,
                ..*opts
            };
            let f = Factorizer::new(m, n, if right { q } else { p }, opts)?;
            // room for C, the small side and the big side brought to 1
            let (small, big) = if right {
                ((m, q), (p, n))
            } else {
                ((p, n), (m, q))
            };
            let scaled = (
                workspace::mat(m, n)?,
                workspace::mat(small.0, small.1)?,
                workspace::mat(big.0, big.1)?,
            );
            Ok((f, w, scaled))
        };
        for_each_line(nf, threads, init, |(f, w, (cs, ss, bs)), line| {
            // C is checked before its factorisation (by the pass that finds
            // its size: NaN or inf where an entry is not finite); x and y
            // (the bulk of the bytes) through the result, which any
            // non-finite value of theirs reaches: no second pass over them
            let cmax = amax(c.line(line));
            if !cmax.is_finite() {
                c.check_line_finite("C", line)?;
            }
            // C and the small side (y, or x when p < q) far from 1 are
            // brought to about 1 by a power of two (exact), so that no
            // intermediate (Uᴴ y, x V, the LU solves, an explicit Ĉ⁺) leaves
            // the normal range where the result does not; the big side only
            // where the product with it does ([`times_big_side`]):
            // x C⁺ y = 2^(e_C − e_x − e_y) x̂ Ĉ⁺ ŷ.
            let (ec, cl) = scaled_by(Pow2::for_max(cmax), c.line(line), cs);
            let (small, big) = if right {
                (y.line(line), x.line(line))
            } else {
                (x.line(line), y.line(line))
            };
            let (es, sl) = brought_to_one(small, ss);
            f.set_atol(ec.map_or(atol, |p| p.apply(atol)));
            let li = f.factor(cl, line)?;
            // SAFETY: the driver hands out each line once.
            let dst = unsafe { out_lines.line(line) };
            let li = f.apply_or_refactor(li, cl, line, "x @ pinv(C) @ y", |f| {
                let mut out = row_major_mut(dst, p, q);
                if right {
                    f.solve_right(sl, w.rb_mut());
                } else {
                    f.solve_left(sl, w.rb_mut());
                }
                let eb = times_big_side(out.rb_mut(), w.as_ref(), big, bs, right);
                let back = Pow2::exponent(ec) - Pow2::exponent(es) - eb.unwrap_or(0);
                Pow2::scale_in_place_by(back, out);
                // a product kept unscaled is finite, and so it stays unless scaled
                let finite = (eb.is_none() && back == 0) || all_finite_slice(dst);
                if !finite {
                    x.check_line_finite("x", line)?;
                    y.check_line_finite("y", line)?;
                }
                Ok(finite)
            })?;
            unsafe { info_lines.put_scaled(line, li, f, ec.map(Pow2::inverse)) };
            Ok(())
        })?;
    }
    Ok(info)
}

/// The smallest largest modulus of an unscaled product `x · w` (or `w · y`)
/// that [`times_big_side`] keeps.
///
/// With gradual underflow each real product or fused multiply-add is
/// `fl(a·b + c) = (a·b + c)(1 + δ) + η`, `|δ| ≤ u = 2⁻⁵³`, `|η| ≤ 2⁻¹⁰⁷⁵`
/// (η ≠ 0 only where the result is subnormal), and sums are exact there.
/// An entry of `out = x·w` (inner dimension n, complex: 2n real products
/// per component) is then computed with
/// `|fl(out)ᵢⱼ − outᵢⱼ| ≤ γ₂ₙ Σₖ |xᵢₖ||wₖⱼ| + 2n·2⁻¹⁰⁷⁵·(1 + γ₂ₙ)`:
/// the first term is the error of the same product scaled to 1 (the
/// normwise bound the scaled path also has), the second is the price of
/// not scaling. For `max |out| ≥ 2⁻³³²` (≈ 1e-100) and any `n < 2⁶⁰` the
/// second term is below `2⁻⁶⁸⁰ max |out|` — nothing against `u·max|out|`.
/// Overflow needs no bound: an infinity never returns to a finite value,
/// so a finite `out` had only finite intermediates, and its error is the
/// first term alone.
const KEPT_UNSCALED_MIN: f64 = crate::scaling::SAFE_SMALL;

/// `out = big · w` (`right`) or `w · big`, where `big` is the side of
/// `x C⁺ y` left to the last product (`x`: p × n with p = 201 in a
/// typical FBS line, the bulk of the bytes) and `w = Ĉ⁺ ŷ` (or `x̂ Ĉ⁺`).
///
/// The product is first formed with `big` as it is, without a pass over
/// it to find its size: that is kept where it is finite and its largest
/// modulus at least [`KEPT_UNSCALED_MIN`] (then it is as accurate as the
/// scaled one, see there), i.e. for all ordinary data, bit for bit the
/// unscaled formula. Otherwise (`big` far from 1 and the product under-
/// or overflowing, or a non-finite or zero line) `big` is brought to
/// about 1 in `scratch` and the product redone; returns `Some(e)` then,
/// with `2^e` the scaling of `big` (0: none was needed), None where the
/// first product was kept.
fn times_big_side(
    mut out: MatMut<'_, c64>,
    w: MatRef<'_, c64>,
    big: MatRef<'_, c64>,
    scratch: &mut Mat<c64>,
    right: bool,
) -> Option<i32> {
    let one = c64::new(1.0, 0.0);
    let product = |out: MatMut<'_, c64>, b: MatRef<'_, c64>| {
        if right {
            matmul(out, Accum::Replace, b, w, one, Par::Seq);
        } else {
            matmul(out, Accum::Replace, w, b, one, Par::Seq);
        }
    };
    product(out.rb_mut(), big);
    // NaN or inf where an entry is not finite
    let top = amax(out.as_ref());
    if top.is_finite() && top >= KEPT_UNSCALED_MIN {
        return None;
    }
    let (eb, bl) = brought_to_one(big, scratch);
    product(out, bl);
    Some(Pow2::exponent(eb))
}

/// `src`, or `2^e src` in `dst` where `src` is far from 1 ([`Pow2::of`]).
fn brought_to_one<'a>(
    src: MatRef<'a, c64>,
    dst: &'a mut Mat<c64>,
) -> (Option<Pow2>, MatRef<'a, c64>) {
    scaled_by(Pow2::of(src), src, dst)
}

/// `src`, or `2^e src` in `dst` for a scaling `Some(2^e)`.
fn scaled_by<'a>(
    scale: Option<Pow2>,
    src: MatRef<'a, c64>,
    dst: &'a mut Mat<c64>,
) -> (Option<Pow2>, MatRef<'a, c64>) {
    match scale {
        Some(p) => {
            p.scale_into(dst.as_mut(), src);
            (Some(p), dst.as_ref())
        }
        None => (None, src),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::factor::{Method, Used};
    use crate::truncation::{Count, Truncation};

    /// A deterministic pseudo-random complex stack.
    pub(crate) fn random_stack(shape: [usize; 3], seed: u64) -> Vec<c64> {
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        (0..shape.iter().product::<usize>())
            .map(|_| c64::new(next(), next()))
            .collect()
    }

    /// The largest modulus of an entrywise difference.
    pub(crate) fn max_abs_diff(a: &[c64], b: &[c64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn svd_reconstructs_each_line() {
        for (m, n) in [(5, 5), (7, 4), (3, 6)] {
            let data = random_stack([3, m, n], 1);
            let a = StackRef::from_slice(&data, [3, m, n]);
            let k = m.min(n);
            let mut s = vec![0.0; 3 * k];
            let mut u = vec![c64::new(0.0, 0.0); 3 * m * k];
            let mut vh = vec![c64::new(0.0, 0.0); 3 * k * n];
            svd(&a, &mut s, Some((&mut u, &mut vh)), 2).unwrap();
            for l in 0..3 {
                let um = row_major(&u[l * m * k..(l + 1) * m * k], m, k);
                let vm = row_major(&vh[l * k * n..(l + 1) * k * n], k, n);
                let rec = Mat::from_fn(m, n, |i, j| {
                    (0..k)
                        .map(|t| um[(i, t)] * s[l * k + t] * vm[(t, j)])
                        .sum::<c64>()
                });
                let err = (0..m)
                    .flat_map(|i| (0..n).map(move |j| (i, j)))
                    .map(|(i, j)| (rec[(i, j)] - a.at(l, i, j)).norm())
                    .fold(0.0, f64::max);
                assert!(err < 1e-12, "{m}x{n}: {err}");
                assert!(s[l * k..(l + 1) * k].windows(2).all(|w| w[0] >= w[1]));
            }
        }
    }

    #[test]
    fn pinv_satisfies_the_penrose_conditions() {
        let (m, n) = (6, 4);
        let data = random_stack([2, m, n], 2);
        let a = StackRef::from_slice(&data, [2, m, n]);
        let mut out = vec![c64::new(0.0, 0.0); 2 * n * m];
        let info = pinv(&a, &SolveOptions::default(), &mut out, true, 1).unwrap();
        for l in 0..2 {
            let p = row_major(&out[l * n * m..(l + 1) * n * m], n, m);
            let al = a.line(l);
            let apa = al * p * al;
            let err = (0..m)
                .flat_map(|i| (0..n).map(move |j| (i, j)))
                .map(|(i, j)| (apa[(i, j)] - al[(i, j)]).norm())
                .fold(0.0, f64::max);
            assert!(err < 1e-12);
            assert_eq!(info.lines[l].rank, 4);
        }
    }

    #[test]
    fn zero_line_gives_zero_pinv_and_rank_zero() {
        let data = vec![c64::new(0.0, 0.0); 9];
        let a = StackRef::from_slice(&data, [1, 3, 3]);
        let mut out = vec![c64::new(1.0, 0.0); 9];
        let info = pinv(&a, &SolveOptions::default(), &mut out, false, 1).unwrap();
        assert!(out.iter().all(|z| *z == c64::new(0.0, 0.0)));
        assert_eq!(info.lines[0].rank, 0);
        assert!(info.lines[0].cond.is_infinite());
    }

    #[test]
    fn kernel_equals_explicit_product_for_every_method() {
        let (nf, p, m, q) = (5, 7, 4, 3);
        let xd = random_stack([nf, p, m], 3);
        let cd = random_stack([nf, m, m], 4);
        let yd = random_stack([nf, m, q], 5);
        let (x, c, y) = (
            StackRef::from_slice(&xd, [nf, p, m]),
            StackRef::from_slice(&cd, [nf, m, m]),
            StackRef::from_slice(&yd, [nf, m, q]),
        );
        let mut pv = vec![c64::new(0.0, 0.0); nf * m * m];
        pinv(&c, &SolveOptions::default(), &mut pv, false, 1).unwrap();
        for method in [Method::Svd, Method::Lu, Method::Auto { cond_limit: 1e8 }] {
            let opts = SolveOptions {
                method,
                ..Default::default()
            };
            let mut out = vec![c64::new(0.0, 0.0); nf * p * q];
            kernel(&x, &c, &y, &opts, &mut out, false, 2).unwrap();
            for l in 0..nf {
                let pl = row_major(&pv[l * m * m..(l + 1) * m * m], m, m);
                let refm = x.line(l) * pl * y.line(l);
                let ol = row_major(&out[l * p * q..(l + 1) * p * q], p, q);
                let err = (0..p)
                    .flat_map(|i| (0..q).map(move |j| (i, j)))
                    .map(|(i, j)| (ol[(i, j)] - refm[(i, j)]).norm())
                    .fold(0.0, f64::max);
                assert!(err < 1e-10, "{method:?}: {err}");
            }
        }
    }

    #[test]
    fn kernel_left_application_matches_right() {
        // p < q exercises x Cc⁺ first.
        let (nf, p, m, q) = (3, 2, 5, 6);
        let xd = random_stack([nf, p, m], 6);
        let cd = random_stack([nf, m, m], 7);
        let yd = random_stack([nf, m, q], 8);
        let (x, c, y) = (
            StackRef::from_slice(&xd, [nf, p, m]),
            StackRef::from_slice(&cd, [nf, m, m]),
            StackRef::from_slice(&yd, [nf, m, q]),
        );
        let mut a = vec![c64::new(0.0, 0.0); nf * p * q];
        let mut b = a.clone();
        kernel(&x, &c, &y, &SolveOptions::default(), &mut a, false, 1).unwrap();
        let lu = SolveOptions {
            method: Method::Lu,
            ..Default::default()
        };
        kernel(&x, &c, &y, &lu, &mut b, false, 1).unwrap();
        assert!(max_abs_diff(&a, &b) < 1e-10);
    }

    /// Full-rank rectangular lines go through a certified thin QR: the
    /// same answer as the SVD pseudo-inverse, tall and wide, applied from
    /// either side; a rank-deficient line still takes the SVD.
    #[test]
    fn rectangular_lines_by_qr_match_the_svd() {
        // 16 × 4: CholeskyQR2 (m ≥ 3n); 9 × 4 and 4 × 9: Householder
        for (m, n) in [(9usize, 4usize), (4, 9), (16, 4)] {
            let nf = 4;
            let mut cd = random_stack([nf, m, n], 21);
            // line 3: graded columns (κ ≈ 1e6): past CholeskyQR2's bound, still certified for the QR
            if m > n {
                for i in 0..m {
                    for j in 0..n {
                        cd[(3 * m + i) * n + j] *= 10f64.powi(-2 * j as i32);
                    }
                }
            }
            // line 2: rank 2 (rows or columns repeated)
            for i in 0..m {
                for j in 2..n {
                    cd[(2 * m + i) * n + j] = cd[(2 * m + i) * n + j % 2];
                }
            }
            let c = StackRef::from_slice(&cd, [nf, m, n]);
            for (p, q) in [(2usize, 7usize), (7, 2)] {
                let xd = random_stack([nf, p, n], 22);
                let yd = random_stack([nf, m, q], 23);
                let x = StackRef::from_slice(&xd, [nf, p, n]);
                let y = StackRef::from_slice(&yd, [nf, m, q]);
                let mut fast = vec![c64::new(0.0, 0.0); nf * p * q];
                let mut slow = fast.clone();
                // without the singular values asked for, the QR stands in
                let info =
                    kernel(&x, &c, &y, &SolveOptions::default(), &mut fast, false, 2).unwrap();
                kernel(&x, &c, &y, &SolveOptions::default(), &mut slow, true, 1).unwrap();
                assert_eq!(info.lines[0].used, Used::Qr, "{m}x{n}");
                assert_eq!(info.lines[3].used, Used::Qr, "{m}x{n} graded");
                assert_eq!(info.lines[2].used, Used::Svd, "{m}x{n}");
                assert_eq!(info.lines[2].rank, 2);
                let scale = slow.iter().map(|z| z.norm()).fold(0.0, f64::max);
                assert!(
                    max_abs_diff(&fast, &slow) < 1e-12 * scale,
                    "{m}x{n} {p}x{q}"
                );
            }
            // the explicit pseudo-inverse too
            let mut a = vec![c64::new(0.0, 0.0); nf * n * m];
            let mut b = a.clone();
            pinv(&c, &SolveOptions::default(), &mut a, false, 1).unwrap();
            pinv(&c, &SolveOptions::default(), &mut b, true, 1).unwrap();
            let scale = b.iter().map(|z| z.norm()).fold(0.0, f64::max);
            assert!(max_abs_diff(&a, &b) < 1e-12 * scale, "pinv {m}x{n}");
        }
    }

    #[test]
    fn auto_falls_back_to_svd_on_singular_lines() {
        let m = 4;
        let mut cd = random_stack([2, m, m], 9);
        // line 1: rank 2 (two identical pairs of rows)
        for j in 0..m {
            cd[16 + 2 * m + j] = cd[16 + j];
            cd[16 + 3 * m + j] = cd[16 + m + j];
        }
        let c = StackRef::from_slice(&cd, [2, m, m]);
        let eye: Vec<c64> = (0..2 * m * m)
            .map(|k| {
                if (k % (m * m)) % (m + 1) == 0 {
                    c64::new(1.0, 0.0)
                } else {
                    c64::new(0.0, 0.0)
                }
            })
            .collect();
        let e = StackRef::from_slice(&eye, [2, m, m]);
        let mut out = vec![c64::new(0.0, 0.0); 2 * m * m];
        let opts = SolveOptions {
            method: Method::Auto { cond_limit: 1e8 },
            truncation: Truncation {
                rtol: 1e-10,
                atol: 0.0,
                count: Count::All,
            },
            singular_values: true,
        };
        let info = kernel(&e, &c, &e, &opts, &mut out, true, 1).unwrap();
        assert_eq!(info.lines[0].used, Used::Lu);
        assert_eq!(info.lines[1].used, Used::Svd);
        assert_eq!(info.lines[1].rank, 2);
        assert!(out.iter().all(|z| z.re.is_finite() && z.im.is_finite()));
        let sv = info.singular_values.unwrap();
        assert!(sv[..m].iter().all(|v| v.is_nan()));
        assert!(sv[m..].iter().all(|v| v.is_finite()));
    }

    /// pinv and kernel write every entry of their output on every path (LU,
    /// QR of a tall or wide line, truncated SVD, a zero line): the Python
    /// layer hands them uninitialised arrays. NaN-filled and zero-filled
    /// outputs give the same result.
    #[test]
    fn pinv_and_kernel_write_every_output_entry() {
        let nan = c64::new(f64::NAN, f64::NAN);
        for (m, n) in [(6, 6), (7, 4), (4, 7)] {
            let nf = 3;
            let mut a = random_stack([nf, m, n], 31);
            // line 1 of rank 2 (truncated by the SVD), line 2 zero
            let (u, v) = (random_stack([1, m, 2], 32), random_stack([1, 2, n], 33));
            for i in 0..m {
                for j in 0..n {
                    a[m * n + i * n + j] = (0..2).map(|k| u[i * 2 + k] * v[k * n + j]).sum();
                    a[2 * m * n + i * n + j] = c64::new(0.0, 0.0);
                }
            }
            let av = StackRef::from_slice(&a, [nf, m, n]);
            let (p, q) = (5, 3);
            let x = random_stack([nf, p, n], 34);
            let y = random_stack([nf, m, q], 35);
            let (xv, yv) = (
                StackRef::from_slice(&x, [nf, p, n]),
                StackRef::from_slice(&y, [nf, m, q]),
            );
            for method in [Method::Svd, Method::Lu, Method::Auto { cond_limit: 1e8 }] {
                let opts = SolveOptions {
                    method,
                    truncation: Truncation {
                        rtol: 1e-10,
                        ..Default::default()
                    },
                    ..Default::default()
                };
                let run_pinv = |fill: c64| {
                    let mut out = vec![fill; nf * n * m];
                    pinv(&av, &opts, &mut out, false, 2).unwrap();
                    out
                };
                let run_kernel = |fill: c64| {
                    let mut out = vec![fill; nf * p * q];
                    kernel(&xv, &av, &yv, &opts, &mut out, false, 2).unwrap();
                    out
                };
                let zero = c64::new(0.0, 0.0);
                assert_eq!(
                    run_pinv(nan).iter().filter(|z| z.re.is_nan()).count(),
                    0,
                    "pinv {m}x{n} {method:?}"
                );
                assert_eq!(max_abs_diff(&run_pinv(nan), &run_pinv(zero)), 0.0);
                assert_eq!(
                    run_kernel(nan).iter().filter(|z| z.re.is_nan()).count(),
                    0,
                    "kernel {m}x{n} {method:?}"
                );
                assert_eq!(max_abs_diff(&run_kernel(nan), &run_kernel(zero)), 0.0);
            }
        }
    }

    #[test]
    fn condition_estimate_is_close_to_the_true_one_norm_condition() {
        let m = 8;
        let cd = random_stack([1, m, m], 10);
        let c = StackRef::from_slice(&cd, [1, m, m]);
        let eye: Vec<c64> = (0..m * m)
            .map(|k| {
                if k % (m + 1) == 0 {
                    c64::new(1.0, 0.0)
                } else {
                    c64::new(0.0, 0.0)
                }
            })
            .collect();
        let e = StackRef::from_slice(&eye, [1, m, m]);
        let mut inv = vec![c64::new(0.0, 0.0); m * m];
        let opts = SolveOptions {
            method: Method::Lu,
            ..Default::default()
        };
        // the estimate is made where the report is asked for (with_sv)
        let info = kernel(&e, &c, &e, &opts, &mut inv, true, 1).unwrap();
        let exact = crate::factor::norm1(c.line(0)) * crate::factor::norm1(row_major(&inv, m, m));
        let est = info.lines[0].cond;
        // Hager–Higham is a lower bound, almost always within a factor 3.
        assert!(
            est <= exact * (1.0 + 1e-12) && est >= exact / 3.0,
            "est {est} exact {exact}"
        );
    }

    #[test]
    fn non_finite_input_names_argument_and_first_line() {
        let (nf, m) = (6, 3);
        let mut cd = random_stack([nf, m, m], 11);
        cd[4 * 9 + 5] = c64::new(f64::NAN, 0.0);
        cd[2 * 9 + 7] = c64::new(0.0, f64::INFINITY);
        let c = StackRef::from_slice(&cd, [nf, m, m]);
        let mut out = vec![c64::new(0.0, 0.0); nf * m * m];
        for threads in [1, 2] {
            let err = pinv(&c, &SolveOptions::default(), &mut out, false, threads).unwrap_err();
            match err {
                FbsError::NonFinite { arg, at, .. } => {
                    assert_eq!(arg, "a");
                    assert_eq!((at.line, at.row, at.col), (2, 2, 1));
                }
                e => panic!("{e:?}"),
            }
        }
    }

    /// The last product keeps the big side unscaled where the product is
    /// in range (bit for bit the plain product, also for a big side far
    /// from 1), and redoes it with the big side brought to 1 where the
    /// product under- or overflows.
    #[test]
    fn big_side_is_scaled_only_where_its_product_leaves_the_range() {
        let (p, n, q) = (9, 5, 2);
        let bd = random_stack([1, p, n], 31);
        let wd = random_stack([1, n, q], 32);
        let b0 = row_major(&bd, p, n);
        let w0 = row_major(&wd, n, q);
        let plain = |b: MatRef<'_, c64>, w: MatRef<'_, c64>, right: bool| {
            if right {
                b * w
            } else {
                w * b
            }
        };
        for right in [true, false] {
            // left: out = w · y with y = b0ᵀ (n × p) and w = w0ᵀ (q × n)
            let (bv, wv) = if right {
                (b0, w0)
            } else {
                (b0.transpose(), w0.transpose())
            };
            let mut scratch = Mat::<c64>::zeros(bv.nrows(), bv.ncols());
            let (r, c) = if right { (p, q) } else { (q, p) };
            // (scale of b, of w, expected exponent: None = kept unscaled)
            for (eb, ew, redo) in [
                (0, 0, None),
                (700, 0, None),
                (-300, 0, None),
                (-1000, 0, Some(1000)),
                (1000, 100, Some(-1000)),
            ] {
                let b = Mat::from_fn(bv.nrows(), bv.ncols(), |i, j| Pow2(eb).apply_c(bv[(i, j)]));
                let w = Mat::from_fn(wv.nrows(), wv.ncols(), |i, j| Pow2(ew).apply_c(wv[(i, j)]));
                let mut out = Mat::<c64>::zeros(r, c);
                let got = times_big_side(out.as_mut(), w.as_ref(), b.as_ref(), &mut scratch, right);
                assert_eq!(got, redo, "right {right}, 2^{eb}");
                let e = eb + ew + redo.unwrap_or(0);
                // the unit-scale product, scaled as out is
                let want = plain(bv, wv, right);
                let want = Mat::from_fn(r, c, |i, j| Pow2(e).apply_c(want[(i, j)]));
                if redo.is_none() {
                    assert_eq!(
                        out,
                        plain(b.as_ref(), w.as_ref(), right),
                        "right {right}, 2^{eb}"
                    );
                }
                let top = (0..r)
                    .flat_map(|i| (0..c).map(move |j| (i, j)))
                    .map(|(i, j)| want[(i, j)].norm())
                    .fold(0.0, f64::max);
                let err = (0..r)
                    .flat_map(|i| (0..c).map(move |j| (i, j)))
                    .map(|(i, j)| (out[(i, j)] - want[(i, j)]).norm())
                    .fold(0.0, f64::max);
                assert!(err <= 1e-14 * top, "right {right}, 2^{eb}: {err} / {top}");
            }
            // a NaN in the big side: redone (unscaled), and the NaN reaches out
            let mut b = Mat::from_fn(bv.nrows(), bv.ncols(), |i, j| bv[(i, j)]);
            b[(1, 1)] = c64::new(f64::NAN, 0.0);
            let mut out = Mat::<c64>::zeros(r, c);
            let got = times_big_side(out.as_mut(), wv, b.as_ref(), &mut scratch, right);
            assert_eq!(got, Some(0));
            assert!(amax(out.as_ref()).is_nan());
        }
    }
}
