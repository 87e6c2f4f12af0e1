//! Timing probes (ignored tests): `cargo test --release -p fbsfast-core inverse_timing -- --ignored --nocapture`.

/// An `m × n` matrix from the crate's test generator.
fn random_mat(m: usize, n: usize, seed: u64) -> faer::Mat<faer::c64> {
    let v = crate::linalg::tests::random_stack([1, m, n], seed);
    faer::Mat::from_fn(m, n, |i, j| v[i * n + j])
}

mod timing {
    use super::super::*;
    use super::random_mat;
    use crate::factor::zero_strict_upper as zero_upper;
    use crate::regularisation::Filter;
    use faer::linalg::cholesky::llt::factor::{cholesky_in_place, LltRegularization};
    use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
    use faer::Conj;
    use std::time::Instant;

    /// `x ← Qᴴ x` with `Q` the Householder sequence of a QR in place.
    fn apply_qh(basis: &Mat<c64>, coeff: &Mat<c64>, x: MatMut<'_, c64>, stack: &mut MemStack) {
        householder::apply_block_householder_sequence_transpose_on_the_left_in_place_with_conj(
            basis.as_ref(),
            coeff.as_ref(),
            Conj::Yes,
            x,
            Par::Seq,
            stack,
        );
    }

    /// Microseconds per call of `f`, over `reps` calls.
    fn per_call(reps: usize, mut f: impl FnMut()) -> f64 {
        let t = Instant::now();
        for _ in 0..reps {
            f();
        }
        t.elapsed().as_secs_f64() / reps as f64 * 1e6
    }

    /// Where a tall line's time goes (`cargo test --release -p fbsfast-core
    /// inverse_timing -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn inverse_timing() {
        let (m, n, c, reps) = (120, 48, 200, 200);
        let h = random_mat(m, n, 3);
        let u = random_mat(m, c, 4);
        for bs in [4usize, 8, 16, 24, 48] {
            let mut a = h.clone();
            let mut qc = Mat::<c64>::zeros(bs, n);
            let req = StackReq::any_of(&[
                qr_factor::qr_in_place_scratch::<c64>(m, n, bs, Par::Seq, Default::default()),
        cholesky_scratch::<c64>(n, Par::Seq, Default::default()),
                householder::apply_block_householder_sequence_transpose_on_the_left_in_place_scratch::<c64>(m, bs, c),
            ]);
            let mut buf = faer::dyn_stack::MemBuffer::new(req);
            let t = Instant::now();
            for _ in 0..reps {
                a.copy_from(&h);
                qr_factor::qr_in_place(
                    a.as_mut(),
                    qc.as_mut(),
                    Par::Seq,
                    MemStack::new(&mut buf),
                    Default::default(),
                );
            }
            let t_qr = t.elapsed().as_secs_f64() / reps as f64 * 1e6;
            let mut z = u.clone();
            let t = Instant::now();
            for _ in 0..reps {
                z.copy_from(&u);
                apply_qh(&a, &qc, z.as_mut(), MemStack::new(&mut buf));
            }
            let t_ap = t.elapsed().as_secs_f64() / reps as f64 * 1e6;
            println!("bs {bs}: QR {t_qr:.0} us, Q^H u {t_ap:.0} us");
        }
        let full = random_mat(n, n, 5);
        let r = Mat::<c64>::from_fn(n, n, |i, j| {
            if i <= j {
                full[(i, j)]
            } else {
                c64::new(0.0, 0.0)
            }
        });
        let req = faer_svd::svd_scratch::<c64>(
            n,
            n,
            ComputeSvdVectors::Thin,
            ComputeSvdVectors::Thin,
            Par::Seq,
            Default::default(),
        );
        let mut buf = faer::dyn_stack::MemBuffer::new(req);
        let (mut sd, mut um, mut vm) = (
            faer::diag::Diag::<c64>::zeros(n),
            Mat::<c64>::zeros(n, n),
            Mat::<c64>::zeros(n, n),
        );
        let us = per_call(reps, || {
            faer_svd::svd(
                r.as_ref(),
                sd.as_mut(),
                Some(um.as_mut()),
                Some(vm.as_mut()),
                Par::Seq,
                MemStack::new(&mut buf),
                Default::default(),
            )
            .unwrap();
        });
        println!("SVD of R (n x n, vectors) {us:.0} us");
        let mut g = Mat::<c64>::zeros(n, n);
        let us = per_call(reps, || {
            gemm(g.as_mut(), h.as_ref().adjoint(), h.as_ref());
        });
        println!("H^H H {us:.0} us");
        let req = faer::linalg::evd::self_adjoint_evd_scratch::<c64>(
            n,
            faer::linalg::evd::ComputeEigenvectors::Yes,
            Par::Seq,
            Default::default(),
        );
        let mut buf = faer::dyn_stack::MemBuffer::new(req);
        let us = per_call(reps, || {
            faer::linalg::evd::self_adjoint_evd(
                g.as_ref(),
                sd.as_mut(),
                Some(um.as_mut()),
                Par::Seq,
                MemStack::new(&mut buf),
                Default::default(),
            )
            .unwrap();
        });
        println!("self-adjoint EVD of H^H H (vectors) {us:.0} us");
        let mut out = Mat::<c64>::zeros(n, c);
        let us = per_call(reps, || {
            gemm(out.as_mut(), h.as_ref().adjoint(), u.as_ref());
        });
        println!("H^H u (n x m x c) {us:.0} us");
        // the operating data arrive row-major (cases fastest): the same product from such a view
        let u_rows: Vec<c64> = (0..m * c).map(|k| u[(k / c, k % c)]).collect();
        let uv = crate::stack::row_major(&u_rows, m, c);
        let us = per_call(reps, || {
            gemm(out.as_mut(), h.as_ref().adjoint(), uv);
        });
        println!("H^H u, u row-major {us:.0} us");
        let mut uc = Mat::<c64>::zeros(m, c);
        let us = per_call(reps, || {
            uc.copy_from(uv);
        });
        println!("copy u row-major -> col-major {us:.0} us");
        {
            let mut gm = Mat::<c64>::zeros(n, n);
            gemm(gm.as_mut(), h.as_ref().adjoint(), h.as_ref());
            let mut l = gm.clone();
            let mut buf = faer::dyn_stack::MemBuffer::new(cholesky_scratch::<c64>(
                n,
                Par::Seq,
                Default::default(),
            ));
            let reg0 = LltRegularization {
                dynamic_regularization_delta: 0.0,
                dynamic_regularization_epsilon: 0.0,
            };
            let us = per_call(reps, || {
                l.copy_from(&gm);
                cholesky_in_place(
                    l.as_mut(),
                    reg0,
                    Par::Seq,
                    MemStack::new(&mut buf),
                    Default::default(),
                )
                .unwrap();
            });
            println!("cholesky n x n {us:.0} us");
            zero_upper(l.as_mut());
            let mut y = Mat::<c64>::zeros(n, m);
            let us = per_call(reps, || {
                y.copy_from(h.as_ref().adjoint());
                solve_lower_triangular_in_place(l.as_ref(), y.as_mut(), Par::Seq);
            });
            println!("lower solve n x n, {m} rhs {us:.0} us");
            let mut zc = Mat::<c64>::zeros(n, c);
            let us = per_call(reps, || {
                zc.copy_from(u.as_ref().get(..n, ..));
                solve_upper_triangular_in_place(l.as_ref().adjoint(), zc.as_mut(), Par::Seq);
            });
            println!("upper (adjoint) solve n x n, {c} rhs {us:.0} us");
            let lu = l.as_ref().adjoint().to_owned();
            let us = per_call(reps, || {
                zc.copy_from(u.as_ref().get(..n, ..));
                solve_upper_triangular_in_place(lu.as_ref(), zc.as_mut(), Par::Seq);
            });
            println!("upper (owned) solve n x n, {c} rhs {us:.0} us");
        }
        // the whole kernel on a stack of lines, one thread
        let nf = 64;
        let hs: Vec<c64> = (0..nf * m * n).map(|k| h[((k / n) % m, k % n)]).collect();
        let us_: Vec<c64> = (0..nf).flat_map(|_| u_rows.iter().copied()).collect();
        let mut fo = vec![c64::new(0.0, 0.0); nf * n * c];
        let mut rep = vec![0.0; nf * REPORT_COLUMNS.len()];
        for (name, filter, choice) in [
            ("pinv", Filter::Tsvd, Choice::Cutoff(1e-15)),
            ("tikhonov fixed", Filter::Tikhonov, Choice::Fixed),
            ("tikhonov gcv", Filter::Tikhonov, Choice::Gcv),
        ] {
            let reg = Regularisation {
                filter,
                choice,
                grid: crate::regularisation::Grid::default(),
            };
            let g = vec![0.5; nf];
            let us = per_call(5, || {
                identify(
                    &StackRef::from_slice(&hs, [nf, m, n]),
                    &Responses::Spectra(StackRef::from_slice(&us_, [nf, m, c])),
                    &reg,
                    Some(&g),
                    Outputs {
                        forces: Some(&mut fo),
                        report: &mut rep,
                        curves: None,
                    },
                    1,
                )
                .unwrap();
            });
            println!(
                "identify {name}: {:.0} us/line (solver {})",
                us / nf as f64,
                rep[9]
            );
        }
        let us = per_call(reps, || {
            let _ = triangular_cond1(r.as_ref());
        });
        println!("cond estimate {us:.0} us");
    }
}

mod profile {
    use super::super::*;

    /// `perf record` target: the pinv kernel only (ignored).
    #[test]
    #[ignore]
    fn identify_profile() {
        let (nf, m, n, c) = (64, 120, 48, 200);
        let h = crate::linalg::tests::random_stack([nf, m, n], 5);
        let u = crate::linalg::tests::random_stack([nf, m, c], 6);
        let mut f = vec![c64::new(0.0, 0.0); nf * n * c];
        let mut rep = vec![0.0; nf * REPORT_COLUMNS.len()];
        let choice = match std::env::var("FBS_PROFILE").as_deref() {
            Ok("tikhonov") => (crate::regularisation::Filter::Tikhonov, Choice::Gcv),
            _ => (crate::regularisation::Filter::Tsvd, Choice::Cutoff(1e-15)),
        };
        let reg = Regularisation {
            filter: choice.0,
            choice: choice.1,
            grid: Default::default(),
        };
        for _ in 0..20 {
            identify(
                &StackRef::from_slice(&h, [nf, m, n]),
                &Responses::Spectra(StackRef::from_slice(&u, [nf, m, c])),
                &reg,
                None,
                Outputs {
                    forces: Some(&mut f),
                    report: &mut rep,
                    curves: None,
                },
                1,
            )
            .unwrap();
        }
    }
}
