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
