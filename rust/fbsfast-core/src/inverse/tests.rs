//! Unit tests of the inversion.

mod basics {
    use super::super::*;
    use crate::regularisation::{Filter, Grid};
    use crate::stack::row_major;

    /// A random stack from the crate's test generator, the seed advanced per call.
    fn data(nf: usize, m: usize, n: usize, seed: &mut u64) -> Vec<c64> {
        *seed += 1;
        crate::linalg::tests::random_stack([nf, m, n], *seed)
    }

    #[test]
    fn least_squares_recovers_consistent_forces() {
        let (nf, m, n, c) = (3, 9, 4, 2);
        let mut seed = 7;
        let h = data(nf, m, n, &mut seed);
        let f = data(nf, n, c, &mut seed);
        let mut u = vec![c64::new(0.0, 0.0); nf * m * c];
        for k in 0..nf {
            let hv = row_major(&h[k * m * n..(k + 1) * m * n], m, n);
            let fv = row_major(&f[k * n * c..(k + 1) * n * c], n, c);
            let uv = row_major_mut(&mut u[k * m * c..(k + 1) * m * c], m, c);
            gemm(uv, hv, fv);
        }
        let reg = Regularisation {
            filter: Filter::Tsvd,
            choice: Choice::Cutoff(1e-15),
            grid: Grid::default(),
        };
        let mut x = vec![c64::new(0.0, 0.0); nf * n * c];
        let mut rep = vec![0.0; nf * 10];
        identify(
            &StackRef::from_slice(&h, [nf, m, n]),
            &Responses::Spectra(StackRef::from_slice(&u, [nf, m, c])),
            &reg,
            None,
            Outputs {
                forces: Some(&mut x),
                report: &mut rep,
                curves: None,
            },
            2,
        )
        .unwrap();
        for (a, b) in x.iter().zip(&f) {
            assert!((a - b).norm() < 1e-12, "{a} vs {b}");
        }
        assert_eq!(rep[1], n as f64);
    }
}

mod csd {
    use super::super::*;
    use crate::regularisation::{Filter, Grid};
    use crate::stack::row_major;

    /// The CSD form equals the spectra form's `F Fᴴ / c` for `S = U Uᴴ / c`,
    /// for every solver (QR, Gram EVD, SVD) and both filters.
    #[test]
    fn csd_is_the_spectra_outer_product() {
        let (nf, m, n, c) = (4, 12, 5, 7);
        let h = crate::linalg::tests::random_stack([nf, m, n], 11);
        let u = crate::linalg::tests::random_stack([nf, m, c], 12);
        let mut s = vec![c64::new(0.0, 0.0); nf * m * m];
        for k in 0..nf {
            let uk = row_major(&u[k * m * c..(k + 1) * m * c], m, c);
            let sk = row_major_mut(&mut s[k * m * m..(k + 1) * m * m], m, m);
            matmul(
                sk,
                Accum::Replace,
                uk,
                uk.adjoint(),
                c64::new(1.0 / c as f64, 0.0),
                Par::Seq,
            );
        }
        let hs = StackRef::from_slice(&h, [nf, m, n]);
        for (filter, choice, given) in [
            (Filter::Tsvd, Choice::Cutoff(1e-15), 0.0),
            (Filter::Tikhonov, Choice::Fixed, 0.3),
            (Filter::Tikhonov, Choice::Fixed, 1e-7),
            (Filter::Tsvd, Choice::Fixed, 3.0),
        ] {
            let reg = Regularisation {
                filter,
                choice,
                grid: Grid::default(),
            };
            let g = vec![given; nf];
            let mut f = vec![c64::new(0.0, 0.0); nf * n * c];
            let mut sf = vec![c64::new(0.0, 0.0); nf * n * n];
            let (mut r1, mut r2) = (vec![0.0; nf * 10], vec![0.0; nf * 10]);
            let out = |forces, report| Outputs {
                forces: Some(forces),
                report,
                curves: None,
            };
            identify(
                &hs,
                &Responses::Spectra(StackRef::from_slice(&u, [nf, m, c])),
                &reg,
                Some(&g),
                out(&mut f, &mut r1),
                1,
            )
            .unwrap();
            identify(
                &hs,
                &Responses::Csd(StackRef::from_slice(&s, [nf, m, m])),
                &reg,
                Some(&g),
                out(&mut sf, &mut r2),
                2,
            )
            .unwrap();
            for k in 0..nf {
                let fk = row_major(&f[k * n * c..(k + 1) * n * c], n, c);
                let mut ffh = Mat::<c64>::zeros(n, n);
                matmul(
                    ffh.as_mut(),
                    Accum::Replace,
                    fk,
                    fk.adjoint(),
                    c64::new(1.0 / c as f64, 0.0),
                    Par::Seq,
                );
                let sk = row_major(&sf[k * n * n..(k + 1) * n * n], n, n);
                let scale = ffh.norm_max();
                for j in 0..n {
                    for i in 0..n {
                        assert!(
                            (sk[(i, j)] - ffh[(i, j)]).norm() <= 1e-9 * scale,
                            "{filter:?} {choice:?} {given}"
                        );
                    }
                }
            }
            assert_eq!(r1[9], r2[9], "same solver for spectra and CSD");
        }
    }
}

mod units {
    use super::super::*;
    use crate::regularisation::{Filter, Grid};

    fn solve(
        h: &[c64],
        u: &[c64],
        shape: [usize; 4],
        reg: &Regularisation,
        given: &[f64],
    ) -> (Vec<c64>, Vec<f64>) {
        let [nf, m, n, c] = shape;
        let mut f = vec![c64::new(0.0, 0.0); nf * n * c];
        let mut rep = vec![0.0; nf * REPORT_COLUMNS.len()];
        let needs = matches!(reg.choice, Choice::Fixed | Choice::Discrepancy);
        identify(
            &StackRef::from_slice(h, [nf, m, n]),
            &Responses::Spectra(StackRef::from_slice(u, [nf, m, c])),
            reg,
            needs.then_some(given),
            Outputs {
                forces: Some(&mut f),
                report: &mut rep,
                curves: None,
            },
            2,
        )
        .unwrap();
        (f, rep)
    }

    /// `H 2^k`, `u 2^k` (subnormal included): the same forces bit for bit,
    /// for every filter and choice, and the residual `2^k` times.
    #[test]
    fn a_power_of_two_scale_changes_nothing_but_the_units() {
        let (nf, m, n, c) = (3, 7, 3, 2);
        let h = crate::linalg::tests::random_stack([nf, m, n], 21);
        let u = crate::linalg::tests::random_stack([nf, m, c], 22);
        let rules = [
            (Filter::Tsvd, Choice::Cutoff(1e-15)),
            (Filter::Tsvd, Choice::Gcv),
            (Filter::Tsvd, Choice::LCurve),
            (Filter::Tsvd, Choice::Discrepancy),
            (Filter::Tikhonov, Choice::Gcv),
            (Filter::Tikhonov, Choice::LCurve),
            (Filter::Tikhonov, Choice::Discrepancy),
            (Filter::Tikhonov, Choice::Fixed),
        ];
        for k in [-1060, -996, 996] {
            let s = units::ldexp(1.0, k);
            // (subnormal H keeps fewer digits: compare with those digits at unit scale)
            let hs: Vec<c64> = h.iter().map(|z| z * s).collect();
            let us: Vec<c64> = u.iter().map(|z| z * s).collect();
            let back = |v: &[c64]| -> Vec<c64> {
                v.iter()
                    .map(|z| c64::new(units::ldexp(z.re, -k), units::ldexp(z.im, -k)))
                    .collect()
            };
            let (h1, u1) = (back(&hs), back(&us));
            for (filter, choice) in rules {
                let reg = Regularisation {
                    filter,
                    choice,
                    grid: Grid::default(),
                };
                // (powers of two: the given λ and target are exact in the units of subnormal data too)
                let one_given = vec![if choice == Choice::Fixed { 0.0625 } else { 1.0 }; nf];
                let given: Vec<f64> = one_given.iter().map(|g| g * s).collect();
                let (f1, r1) = solve(&h1, &u1, [nf, m, n, c], &reg, &one_given);
                let (fs, rs) = solve(&hs, &us, [nf, m, n, c], &reg, &given);
                assert_eq!(f1, fs, "{k} {filter:?} {choice:?}");
                for line in 0..nf {
                    let (a, b) = (r1[line * 10 + 3], rs[line * 10 + 3]);
                    // (a subnormal report holds fewer digits: its ulp, 2^-1074, at unit scale)
                    let ulp = units::ldexp(1.0, -1074 - k);
                    assert!(
                        (units::ldexp(b, -k) - a).abs() <= 1e-12 * a.abs() + ulp,
                        "{k} {filter:?} {choice:?}: residual {b} vs {a}"
                    );
                    assert_eq!(r1[line * 10 + 1], rs[line * 10 + 1]);
                }
            }
        }
    }

    /// λ = 0 on a rank-deficient line is the minimum-norm solution: the
    /// numerically zero singular value is filtered out, as `pinv` does.
    #[test]
    fn lambda_zero_is_the_pseudo_inverse() {
        let (nf, m, n, c) = (2, 6, 3, 2);
        let mut h = crate::linalg::tests::random_stack([nf, m, n], 31);
        for k in 0..nf * m {
            h[k * n + 2] = h[k * n];
        }
        let u = crate::linalg::tests::random_stack([nf, m, c], 32);
        let tik = Regularisation {
            filter: Filter::Tikhonov,
            choice: Choice::Fixed,
            grid: Grid::default(),
        };
        let pinv = Regularisation {
            filter: Filter::Tsvd,
            choice: Choice::Cutoff(1e-15),
            grid: Grid::default(),
        };
        let (f0, _) = solve(&h, &u, [nf, m, n, c], &tik, &[0.0; 2]);
        let (fp, _) = solve(&h, &u, [nf, m, n, c], &pinv, &[0.0; 2]);
        let scale = fp.iter().map(|z| z.norm()).fold(0.0, f64::max);
        for (a, b) in f0.iter().zip(&fp) {
            assert!((a - b).norm() <= 1e-10 * scale, "{a} vs {b}");
        }
    }
}
