//! The unit tests of the factorizer: every use of the LU factors against
//! faer's own LU, the probe solves and the condition estimate against the
//! inverse, the 1-norm bounds.

use super::condest::{Estimate, Norm1Bounds};
use super::*;
use faer::Mat;

pub(super) fn rand_mat(m: usize, n: usize, seed: u64) -> Mat<c64> {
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
