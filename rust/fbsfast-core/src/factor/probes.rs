//! Timing probes, ignored tests run by hand with `--ignored --nocapture`:
//! where the time of a small line's factorisation, certificate and solve
//! goes (issue 17), and how the coupling's gathers read strided rows of `Y`
//! with and without prefetch (BENCHMARKS.md).

use super::condest::{Estimate, Norm1Bounds};
use super::tests::rand_mat;
use super::*;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat};

/// The certificate's pieces on one hot matrix, best of 30 batches (the
/// VM's slow phases do not last a batch):
/// `cargo test --release -p fbsfast-core certificate_timing -- --ignored --nocapture`
#[test]
#[ignore]
fn certificate_timing() {
    for m in [30usize, 60, 120] {
        let a = rand_mat(m, m, 7);
        let mut f = Factorizer::new(m, m, 6, SolveOptions::default()).unwrap();
        assert!(f.lu_in_place(a.as_ref()));
        let reps = (400_000 / (m * m)).max(20);
        let best = |f: &mut Factorizer, g: &mut dyn FnMut(&mut Factorizer)| {
            (0..30)
                .map(|_| {
                    let t = std::time::Instant::now();
                    for _ in 0..reps {
                        g(f);
                    }
                    t.elapsed().as_secs_f64() * 1e6 / reps as f64
                })
                .fold(f64::INFINITY, f64::min)
        };
        let one = best(&mut f, &mut |f| {
            f.probe.fill(c64::new(1.0, 0.0));
            f.lu_solve_probe(false);
        });
        let adj = best(&mut f, &mut |f| {
            f.probe.fill(c64::new(1.0, 0.0));
            f.lu_solve_probe(true);
        });
        let pair = best(&mut f, &mut |f| {
            f.probe.fill(c64::new(1.0, 0.0));
            f.lu_solve_probe_pair();
        });
        let cert = best(&mut f, &mut |f| {
            std::hint::black_box(f.inv_norm1_estimate(Estimate::Certificate));
        });
        let report = best(&mut f, &mut |f| {
            std::hint::black_box(f.inv_norm1_estimate(Estimate::Report));
        });
        let bounds = best(&mut f, &mut |f| {
            std::hint::black_box(Norm1Bounds::of(f.lu.as_ref()));
        });
        let exact = best(&mut f, &mut |f| {
            std::hint::black_box(norm1_with(f.lu.as_ref(), &mut f.probe_tmp_re));
        });
        // the coupling's Cc is row-major: its copy into the factors transposes
        let rm = a.transpose().to_owned();
        let transposing = best(&mut f, &mut |f| {
            f.lu.copy_from(rm.as_ref().transpose());
        });
        let straight = best(&mut f, &mut |f| {
            f.lu.copy_from(a.as_ref());
        });
        println!("m={m}: copy into the factors: from row-major {transposing:.2} us, column-major {straight:.2}");
        println!(
            "m={m}: probe solve {one:.2} us, adjoint {adj:.2}, pair {pair:.2}; \
             estimate: certificate {cert:.2}, report {report:.2}; \
             ‖C‖₁ bounds {bounds:.2}, exact {exact:.2}"
        );
    }
}

/// Where the time of a small-interface line goes (issue 17):
/// `cargo test --release -p fbsfast-core small_lu_timing -- --ignored --nocapture`
#[test]
#[ignore]
fn small_lu_timing() {
    for m in [30usize, 60, 120] {
        let q = 6;
        let lines: Vec<Mat<c64>> = (0..64).map(|k| rand_mat(m, m, k as u64)).collect();
        let y = rand_mat(m, q, 99);
        let x = rand_mat(201, m, 98);
        let mut w = Mat::<c64>::zeros(m, q);
        let mut out = Mat::<c64>::zeros(201, q);
        let n = (2_000_000 / (m * m)).max(200);
        let time = |f: &mut dyn FnMut(usize)| {
            let t = std::time::Instant::now();
            for k in 0..n {
                f(k);
            }
            t.elapsed().as_secs_f64() * 1e6 / n as f64
        };
        for (name, method) in [("lu", Method::Lu), ("svd", Method::Svd)] {
            let opts = SolveOptions {
                method,
                ..Default::default()
            };
            let mut f = Factorizer::new(m, m, q, opts).unwrap();
            let t_factor = time(&mut |k| {
                f.factor(lines[k % 64].as_ref(), k).unwrap();
            });
            let t_lu = time(&mut |k| {
                f.lu_in_place(lines[k % 64].as_ref());
            });
            let t_est = time(&mut |_| {
                f.inv_norm1_estimate(Estimate::Report);
            });
            let t_cert = time(&mut |_| {
                f.inv_norm1_estimate(Estimate::Certificate);
            });
            let t_bounds = time(&mut |k| {
                std::hint::black_box(Norm1Bounds::of(lines[k % 64].as_ref()));
            });
            println!("m={m}: certificate's estimate {t_cert:.2} us, norm1 bounds {t_bounds:.2} us");
            let t_probe = time(&mut |_| {
                f.probe.fill(c64::new(1.0, 0.0));
                f.lu_solve_probe(false);
            });
            let t_probe_adj = time(&mut |_| {
                f.probe.fill(c64::new(1.0, 0.0));
                f.lu_solve_probe(true);
            });
            let t_norm = time(&mut |k| {
                std::hint::black_box(norm1(lines[k % 64].as_ref()));
            });
            println!("m={m}: one probe solve {t_probe:.2} us, adjoint {t_probe_adj:.2}, norm1 {t_norm:.2}");
            let t_solve = time(&mut |_| {
                f.solve_right(y.as_ref(), w.as_mut());
            });
            let t_mm = time(&mut |_| {
                matmul(
                    out.as_mut(),
                    Accum::Add,
                    x.as_ref(),
                    w.as_ref(),
                    c64::new(-1.0, 0.0),
                    Par::Seq,
                );
            });
            let xt = rand_mat(m, 201, 97);
            let mut outt = Mat::<c64>::zeros(q, 201);
            let t_mm_rm = time(&mut |_| {
                matmul(
                    outt.as_mut().transpose_mut(),
                    Accum::Add,
                    xt.as_ref().transpose(),
                    w.as_ref(),
                    c64::new(-1.0, 0.0),
                    Par::Seq,
                );
            });
            println!(
                "m={m}: product with row-major x and output (as in the coupling) {t_mm_rm:.1} us"
            );
            println!(
                "m={m} {name}: factor {t_factor:.1} us (lu {t_lu:.1}, estimate {t_est:.1}), {q}-column solve {t_solve:.1}, 201xm x m x{q} product {t_mm:.1}"
            );
        }
    }
}

/// `cargo test --release -p fbsfast-core gather_timing -- --ignored --nocapture`
#[test]
#[ignore]
fn gather_timing() {
    let (nf, n, no, m) = (1024usize, 261usize, 201usize, 60usize);
    let big: Vec<c64> = (0..nf * n * n).map(|i| c64::new(i as f64, 1.0)).collect();
    let contig: Vec<c64> = (0..nf * no * m).map(|i| c64::new(i as f64, 1.0)).collect();
    let mut dst = vec![c64::new(0.0, 0.0); no * m];
    let mut acc = 0.0;
    for pass in 0..2 {
        let t = std::time::Instant::now();
        for l in 0..nf {
            let base = l * n * n;
            for r in 0..no {
                let s = &big[base + r * n + no..base + r * n + n];
                dst[r * m..(r + 1) * m].copy_from_slice(s);
            }
            acc += dst[7].re;
        }
        let strided = t.elapsed().as_secs_f64() * 1e6 / nf as f64;
        let t = std::time::Instant::now();
        for l in 0..nf {
            let base = l * n * n;
            for r in 0..no {
                #[cfg(target_arch = "x86_64")]
                if r + 6 < no {
                    let p = big[base + (r + 6) * n + no..].as_ptr() as *const i8;
                    for cl in (0..m * 16).step_by(64) {
                        unsafe {
                            core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(
                                p.add(cl),
                            )
                        };
                    }
                }
                let s = &big[base + r * n + no..base + r * n + n];
                dst[r * m..(r + 1) * m].copy_from_slice(s);
            }
            acc += dst[7].re;
        }
        let pref = t.elapsed().as_secs_f64() * 1e6 / nf as f64;
        let t = std::time::Instant::now();
        for l in 0..nf {
            dst.copy_from_slice(&contig[l * no * m..(l + 1) * no * m]);
            acc += dst[7].re;
        }
        let cont = t.elapsed().as_secs_f64() * 1e6 / nf as f64;
        println!("pass {pass}: strided {strided:.1} us/line, with prefetch {pref:.1}, contiguous {cont:.1} ({acc})");
    }
}

/// Whether prefetched rows of `x` arrive while the line computes, and
/// how they must be asked for (BENCHMARKS.md, issue 17): case 15's `x`
/// (201 pieces of m values at a stride of m + 201) copied once per line
/// over 1024 lines, (a) alone, without and with a prefetch four rows
/// ahead; (b) at m = 60, after an FMA loop on L1 data, its cache lines
/// asked for before the loop in one burst, or spread over the loop's
/// 200 steps (15 lines a step) or 40 steps (75 a step); a second copy
/// reads them from L2.
/// `cargo test --release -p fbsfast-core prefetch_pacing_timing -- --ignored --nocapture`
#[test]
#[ignore]
fn prefetch_pacing_timing() {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let (nf, no) = (1024usize, 201usize);
        let pf = |p: *const c64| unsafe { _mm_prefetch::<_MM_HINT_T0>(p as *const i8) };
        for m in [30usize, 60, 120] {
            let n = m + no;
            let big = vec![c64::new(1.0, 2.0); nf * n * n];
            let mut dst = vec![c64::new(0.0, 0.0); no * m];
            let piece = |l: usize, r: usize| &big[l * n * n + r * n + no..][..m];
            let copy = |l: usize, dst: &mut [c64]| {
                for r in 0..no {
                    dst[r * m..(r + 1) * m].copy_from_slice(piece(l, r));
                }
            };
            // (a) the strided copy alone
            let mut alone = [f64::INFINITY; 2];
            for _pass in 0..3 {
                for (v, best) in alone.iter_mut().enumerate() {
                    let t = std::time::Instant::now();
                    for l in 0..nf {
                        for r in 0..no {
                            if v == 1 && r + 4 < no {
                                let p = piece(l, r + 4);
                                (0..m).step_by(4).for_each(|k| pf(&p[k]));
                            }
                            dst[r * m..(r + 1) * m].copy_from_slice(piece(l, r));
                        }
                    }
                    *best = best.min(t.elapsed().as_secs_f64() * 1e6 / nf as f64);
                }
            }
            let gbs = |us: f64| (no * m * 16) as f64 / us / 1e3;
            println!(
                "m={m}: strided copy {:.1} us ({:.1} GB/s), prefetch 4 rows ahead {:.1} us ({:.1} GB/s)",
                alone[0],
                gbs(alone[0]),
                alone[1],
                gbs(alone[1])
            );
            if m != 60 {
                continue;
            }
            // (b) the copy after compute, the lines asked for in different ways
            let lines: Vec<(usize, usize)> = (0..no)
                .flat_map(|r| (0..m).step_by(4).map(move |k| (r, k)))
                .collect();
            let mut acc = [1.0f64; 8];
            for (what, steps) in [
                ("none", 0usize),
                ("burst", 1),
                ("200 steps", 200),
                ("40 steps", 40),
            ] {
                let (mut work, mut after, mut again) = (0.0, 0.0, 0.0);
                for l in 0..nf {
                    let t0 = std::time::Instant::now();
                    if steps == 1 {
                        lines.iter().for_each(|&(r, k)| pf(&piece(l, r)[k]));
                    }
                    let per = if steps > 1 {
                        lines.len().div_ceil(steps)
                    } else {
                        0
                    };
                    for step in 0..200 {
                        for _ in 0..40 {
                            for a in acc.iter_mut() {
                                *a = a.mul_add(0.999_999, 1e-9);
                            }
                        }
                        if per > 0 && step < steps {
                            let from = step * per;
                            for &(r, k) in lines.iter().skip(from).take(per) {
                                pf(&piece(l, r)[k]);
                            }
                        }
                    }
                    let t1 = std::time::Instant::now();
                    copy(l, &mut dst);
                    let t2 = std::time::Instant::now();
                    copy(l, &mut dst);
                    let t3 = std::time::Instant::now();
                    work += (t1 - t0).as_secs_f64();
                    after += (t2 - t1).as_secs_f64();
                    again += (t3 - t2).as_secs_f64();
                }
                let us = |t: f64| t * 1e6 / nf as f64;
                println!(
                    "m=60, prefetch {what}: compute {:.1} us, copy after {:.1} us, again (L2) {:.1} us ({:.1})",
                    us(work),
                    us(after),
                    us(again),
                    acc[0] + dst[7].re
                );
            }
        }
    }
}
