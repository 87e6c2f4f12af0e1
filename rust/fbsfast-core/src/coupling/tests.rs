//! The unit tests of the coupling: every path (sparse and dense operators,
//! flexibility, selections, rectangular blocks, negated blocks, rows read in
//! place) against a dense reference, the errors named, and the queries
//! against the coupled FRF.

use super::couple::{x_views, MIN_VIEW_WIDTH};
use super::*;
use crate::constraint::Constraint;
use crate::error::FbsError;
use crate::factor::{Method, SolveOptions, Used};
use crate::linalg::tests::{max_abs_diff, random_stack};
use crate::stack::{row_major, StackRef};
use faer::linalg::solvers::DenseSolveCore;
use faer::{Mat, MatRef};

/// A dense reference `Y − Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y` for tests.
pub(crate) fn reference(
    y: MatRef<'_, c64>,
    bu: MatRef<'_, c64>,
    bf: MatRef<'_, c64>,
    gamma: Option<MatRef<'_, c64>>,
) -> Mat<c64> {
    let ybf = y * bf.transpose();
    let mut c = bu * &ybf;
    if let Some(g) = gamma {
        c += g;
    }
    let cinv = c.as_ref().thin_svd().expect("svd").pseudoinverse();
    y - &ybf * &cinv * (bu * y)
}

/// Two random symmetric substructures coupled at `pairs` of DoFs.
fn problem(
    nf: usize,
    na: usize,
    nb: usize,
    pairs: &[(usize, usize)],
) -> (Vec<c64>, Vec<c64>, Vec<c64>) {
    let sym = |d: Vec<c64>, n: usize| -> Vec<c64> {
        let mut s = d.clone();
        for l in 0..nf {
            for i in 0..n {
                for j in 0..n {
                    s[l * n * n + i * n + j] = d[l * n * n + i * n + j] + d[l * n * n + j * n + i];
                }
            }
        }
        s
    };
    let ya = sym(random_stack([nf, na, na], 21), na);
    let yb = sym(random_stack([nf, nb, nb], 22), nb);
    let n = na + nb;
    let mut b = vec![ZERO; pairs.len() * n];
    for (k, &(a, bb)) in pairs.iter().enumerate() {
        b[k * n + a] = ONE;
        b[k * n + na + bb] = -ONE;
    }
    (ya, yb, b)
}

/// `sel`, or every one of `n` DoFs.
fn all(sel: &Option<Vec<usize>>, n: usize) -> Vec<usize> {
    sel.clone().unwrap_or_else(|| (0..n).collect())
}

fn blockdiag(ya: MatRef<'_, c64>, yb: MatRef<'_, c64>) -> Mat<c64> {
    let (na, nb) = (ya.nrows(), yb.nrows());
    Mat::from_fn(na + nb, na + nb, |i, j| {
        if i < na && j < na {
            ya[(i, j)]
        } else if i >= na && j >= na {
            yb[(i - na, j - na)]
        } else {
            ZERO
        }
    })
}

fn check(
    method: Method,
    dense_b: bool,
    flex: bool,
    rows: Option<Vec<usize>>,
    cols: Option<Vec<usize>>,
) {
    let (nf, na, nb) = (4, 5, 6);
    let pairs = [(1, 0), (3, 2), (4, 5)];
    let (ya, yb, b) = problem(nf, na, nb, &pairs);
    let n = na + nb;
    let m = pairs.len();
    let gamma = random_stack([nf, m, m], 23);
    let sa = StackRef::from_slice(&ya, [nf, na, na]);
    let sb = StackRef::from_slice(&yb, [nf, nb, nb]);
    let y = BlockDiag::new(vec![sa, sb], vec!["Y[0]".into(), "Y[1]".into()]).unwrap();
    let mut bd = b.clone();
    if dense_b {
        // a dense, weighted operator: the same constraints mixed by a full matrix
        let mix = random_stack([1, m, m], 24);
        bd = (0..m * n)
            .map(|t| {
                (0..m)
                    .map(|k| mix[(t / n) * m + k] * b[k * n + t % n])
                    .sum()
            })
            .collect();
    }
    let bu = if dense_b {
        Constraint::Dense(Mat::from_fn(m, n, |i, j| bd[i * n + j]))
    } else {
        Constraint::from_dense("Bu", m, n, &bd).unwrap()
    };
    assert_eq!(bu.is_sparse(), !dense_b);
    let fl = if flex {
        Flexibility::Full(StackRef::from_slice(&gamma, [nf, m, m]))
    } else {
        Flexibility::None
    };
    let lay = Layout::new(y.specs().to_vec(), bu.clone(), Some(bu)).unwrap();
    let (rs, cs) = (all(&rows, n), all(&cols, n));
    let cp = lay.coupling(y.stacks(), fl, &rs, &cs).unwrap();
    let (p, q) = cp.out_shape();
    let mut out = vec![ZERO; nf * p * q];
    cp.run(
        &SolveOptions {
            method,
            ..Default::default()
        },
        &mut out,
        false,
        2,
    )
    .unwrap();
    let rows = rows.unwrap_or_else(|| (0..n).collect());
    let cols = cols.unwrap_or_else(|| (0..n).collect());
    let bm = row_major(&bd, m, n);
    for l in 0..nf {
        let yfull = blockdiag(sa.line(l), sb.line(l));
        let g = StackRef::from_slice(&gamma, [nf, m, m]);
        let r = reference(yfull.as_ref(), bm, bm, flex.then(|| g.line(l)));
        for (i, &gi) in rows.iter().enumerate() {
            for (j, &gj) in cols.iter().enumerate() {
                let d = (out[l * p * q + i * q + j] - r[(gi, gj)]).norm();
                assert!(
                    d < 1e-9 * (1.0 + r[(gi, gj)].norm()),
                    "{method:?} dense={dense_b} line {l} ({gi},{gj}): {d}"
                );
            }
        }
    }
}

/// A Boolean interface on consecutive DoFs: `x`'s rows are read as a
/// view of `Y` (the path of `x_views`), also for a negated block, a
/// weighted `Bf` run, rows that cross from one block to the other and
/// inputs in either block; against the dense reference.
#[test]
fn interface_rows_read_in_place_match_dense_reference() {
    // narrow interfaces gather x; from MIN_VIEW_WIDTH it is read in place
    for width in [4, MIN_VIEW_WIDTH + 2] {
        rows_read_in_place_match_dense_reference(width);
    }
}

fn rows_read_in_place_match_dense_reference(width: usize) {
    let (nf, na, nb) = (3, 60, 70);
    let pairs: Vec<(usize, usize)> = (0..width).map(|k| (2 + k, 1 + k)).collect();
    let (ya, yb, b) = problem(nf, na, nb, &pairs);
    let (n, m) = (na + nb, pairs.len());
    let sa = StackRef::from_slice(&ya, [nf, na, na]);
    let sb = StackRef::from_slice(&yb, [nf, nb, nb]);
    let y = BlockDiag::new(vec![sa, sb], vec!["A".into(), "B".into()]).unwrap();
    // Bf: Bu with B's entries scaled by 2 (one weighted run per block)
    let bf: Vec<c64> = (0..m * n)
        .map(|t| if t % n >= na { b[t] * 2.0 } else { b[t] })
        .collect();
    // B's rows only (one view); A's then B's (a view each); a short
    // run of A's rows first (gathered); reversed rows (gathered)
    let cases: [(Vec<usize>, Vec<usize>); 4] = [
        ((na + 5..n).collect(), vec![0, 1]),
        ((0..n).collect(), vec![0, na + 7, na + 30]),
        ((20..n).collect(), vec![na + 1, 3]),
        ((na..n).rev().collect(), (0..na).collect()),
    ];
    for negated in [false, true] {
        let mut specs = y.specs().to_vec();
        specs[1].negated = negated;
        let bu = Constraint::from_dense("Bu", m, n, &b).unwrap();
        let bfc = Constraint::from_dense("Bf", m, n, &bf).unwrap();
        let lay = Layout::new(specs, bu, Some(bfc)).unwrap();
        let s = if negated { -ONE } else { ONE };
        for (rows, cols) in &cases {
            let cp = lay
                .coupling(y.stacks(), Flexibility::None, rows, cols)
                .unwrap();
            let (p, q) = cp.out_shape();
            for threads in [1, 2] {
                // (NaN-filled: every entry must be written)
                let mut out = vec![c64::new(f64::NAN, 0.0); nf * p * q];
                let opts = SolveOptions {
                    method: Method::Lu,
                    ..Default::default()
                };
                cp.run(&opts, &mut out, false, threads).unwrap();
                // the adjoints read x in place too: a = x Cc⁻¹, Y_C again
                let nan = c64::new(f64::NAN, 0.0);
                let (mut yc, mut a) = (vec![nan; nf * p * q], vec![nan; nf * p * m]);
                let mut bq = vec![nan; nf * m * q];
                cp.adjoints(&opts, &mut yc, &mut a, &mut bq, threads)
                    .unwrap();
                for l in 0..nf {
                    let yb_l = Mat::from_fn(nb, nb, |i, j| s * sb.line(l)[(i, j)]);
                    let yfull = blockdiag(sa.line(l), yb_l.as_ref());
                    let (bum, bfm) = (row_major(&b, m, n), row_major(&bf, m, n));
                    let r = reference(yfull.as_ref(), bum, bfm, None);
                    let ybf = &yfull * bfm.transpose();
                    let cinv = (bum * &ybf).as_ref().partial_piv_lu().inverse();
                    let a_ref = &ybf * &cinv;
                    for (i, &gi) in rows.iter().enumerate() {
                        for (j, &gj) in cols.iter().enumerate() {
                            let want = r[(gi, gj)];
                            let d = (out[l * p * q + i * q + j] - want).norm();
                            let e = (yc[l * p * q + i * q + j] - want).norm();
                            assert!(
                                d.max(e) < 1e-9 * (1.0 + want.norm()),
                                "negated={negated} line {l} ({gi},{gj}): {d} {e}"
                            );
                        }
                        for k in 0..m {
                            let want = a_ref[(gi, k)];
                            let d = (a[l * p * m + i * m + k] - want).norm();
                            assert!(d < 1e-9 * (1.0 + want.norm()), "a line {l} ({gi},{k}): {d}");
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn x_views_count_rows_of_one_block_in_order() {
    let owner = [(1, 4), (1, 5), (1, 6), (0, 0), (1, 7), (1, 9), (1, 10)];
    assert_eq!(
        x_views(&owner, &[None, Some((0, ONE))]),
        vec![3, 2, 1, 0, 1, 2, 1]
    );
    assert_eq!(x_views(&owner, &[None, None]), vec![0; 7]);
}

#[test]
fn full_output_matches_dense_reference() {
    for method in [Method::Svd, Method::Lu, Method::Auto { cond_limit: 1e8 }] {
        check(method, false, false, None, None);
        check(method, false, true, None, None);
    }
}

#[test]
fn selected_blocks_match_dense_reference() {
    check(
        Method::Svd,
        false,
        true,
        Some(vec![10, 0, 7, 7]),
        Some(vec![2, 9]),
    );
    check(
        Method::Lu,
        false,
        false,
        Some(vec![3]),
        Some(vec![0, 1, 2, 3, 4, 5, 6, 8]),
    );
}

#[test]
fn dense_operator_matches_dense_reference() {
    check(Method::Svd, true, true, None, Some(vec![1, 4]));
}

#[test]
fn interface_singular_values_match_the_coupling_info() {
    let (nf, na, nb) = (3, 4, 5);
    let (ya, yb, b) = problem(nf, na, nb, &[(0, 1), (2, 3)]);
    let (sa, sb) = (
        StackRef::from_slice(&ya, [nf, na, na]),
        StackRef::from_slice(&yb, [nf, nb, nb]),
    );
    for dense in [false, true] {
        let y = BlockDiag::new(vec![sa, sb], vec!["Y[0]".into(), "Y[1]".into()]).unwrap();
        let bu = if dense {
            Constraint::Dense(Mat::from_fn(2, na + nb, |i, j| b[i * (na + nb) + j]))
        } else {
            Constraint::from_dense("Bu", 2, na + nb, &b).unwrap()
        };
        let lay = Layout::new(y.specs().to_vec(), bu, None).unwrap();
        let cp = lay
            .coupling(y.stacks(), Flexibility::None, &[0], &[0])
            .unwrap();
        let sv = lay
            .coupling(y.stacks(), Flexibility::None, &[], &[])
            .unwrap()
            .interface_singular_values(2)
            .unwrap();
        let mut out = vec![ZERO; nf];
        let info = cp.run(&SolveOptions::default(), &mut out, true, 1).unwrap();
        let want = info.singular_values.unwrap();
        for (a, w) in sv.iter().zip(&want) {
            assert!((a - w).abs() < 1e-12 * (1.0 + w.abs()));
        }
    }
}

#[test]
fn bad_shapes_are_named() {
    let ya = random_stack([2, 3, 3], 1);
    let mk =
        || BlockDiag::new(vec![StackRef::from_slice(&ya, [2, 3, 3])], vec!["Y".into()]).unwrap();
    let b = Constraint::from_dense("Bu", 1, 4, &[ONE, ZERO, ZERO, -ONE]).unwrap();
    let e = Layout::new(mk().specs().to_vec(), b, None).err().unwrap();
    assert!(
        e.to_string().contains("Bu has 4 columns but Y has 3 DoFs")
            || e.to_string().contains("4 columns"),
        "{e}"
    );
    let b = Constraint::from_dense("Bu", 1, 3, &[ONE, ZERO, -ONE]).unwrap();
    let y = mk();
    let lay = Layout::new(y.specs().to_vec(), b, None).unwrap();
    let e = lay
        .coupling(y.stacks(), Flexibility::None, &[3], &[0])
        .err()
        .unwrap();
    assert!(e.to_string().contains("rows"), "{e}");
}

#[test]
fn nan_in_an_unused_entry_does_not_reach_the_dense_path() {
    // DoF 1 is outside supp(B), rows and cols: a NaN there must not matter.
    let (nf, n) = (2, 4);
    let mut ya = random_stack([nf, n, n], 31);
    let clean = ya.clone();
    ya[n * n + n + 1] = c64::new(f64::NAN, 0.0); // line 1, (1, 1)
    ya[n * n + 3 * n + 1] = c64::new(f64::NAN, 0.0); // line 1, (3, 1)
    let b = Mat::from_fn(1, n, |_, j| [ONE, ZERO, c64::new(0.5, 0.2), -ONE][j]);
    let run = |data: &[c64]| {
        let y = BlockDiag::new(
            vec![StackRef::from_slice(data, [nf, n, n])],
            vec!["Y".into()],
        )
        .unwrap();
        let lay = Layout::new(
            y.specs().to_vec(),
            Constraint::Dense(b.clone()),
            Some(Constraint::Dense(b.clone())),
        )
        .unwrap();
        let cp = lay
            .coupling(y.stacks(), Flexibility::None, &[0, 2], &[0, 3])
            .unwrap();
        let mut out = vec![ZERO; nf * 4];
        cp.run(&SolveOptions::default(), &mut out, false, 1)
            .map(|_| out)
    };
    assert_eq!(run(&ya).unwrap(), run(&clean).unwrap());
    // a NaN in a used entry is still reported, with its position
    let mut bad = clean.clone();
    bad[n * n + 2 * n + 3] = c64::new(0.0, f64::INFINITY); // line 1, (2, 3)
    match run(&bad) {
        Err(FbsError::NonFinite { at, .. }) => assert_eq!((at.line, at.row, at.col), (1, 2, 3)),
        other => panic!("{other:?}"),
    }
}

#[test]
fn lu_falls_back_to_the_svd_on_redundant_constraints() {
    // The same constraint twice: Cc is singular up to rounding on every line.
    let (nf, na, nb) = (6, 5, 6);
    let (ya, yb, b) = problem(nf, na, nb, &[(1, 0), (3, 2)]);
    let n = na + nb;
    let mut b3 = b.clone();
    b3.extend_from_slice(&b[n..2 * n]);
    let (sa, sb) = (
        StackRef::from_slice(&ya, [nf, na, na]),
        StackRef::from_slice(&yb, [nf, nb, nb]),
    );
    let solve = |bm: &[c64], m: usize, method| {
        let y = BlockDiag::new(vec![sa, sb], vec!["Y[0]".into(), "Y[1]".into()]).unwrap();
        let op = Constraint::from_dense("Bu", m, n, bm).unwrap();
        let lay = Layout::new(y.specs().to_vec(), op, None).unwrap();
        let every: Vec<usize> = (0..n).collect();
        let cp = lay
            .coupling(y.stacks(), Flexibility::None, &every, &every)
            .unwrap();
        let mut out = vec![ZERO; nf * n * n];
        let info = cp
            .run(
                &SolveOptions {
                    method,
                    ..Default::default()
                },
                &mut out,
                false,
                1,
            )
            .unwrap();
        (out, info)
    };
    let (want, _) = solve(&b, 2, Method::Svd);
    let (got, info) = solve(&b3, 3, Method::Lu);
    assert!(
        info.lines
            .iter()
            .all(|l| l.used == Used::Svd && l.rank == 2),
        "{:?}",
        info.lines
    );
    let err = max_abs_diff(&got, &want);
    assert!(err < 1e-8, "{err}");
}

#[test]
fn rectangular_blocks_with_maps_match_the_square_problem() {
    // Square problem, then the same with each block stored as a
    // rectangular (outputs × inputs) stack holding only the needed DoFs.
    let (nf, na, nb) = (3, 5, 6);
    let pairs = [(1, 0), (3, 2)];
    let (ya, yb, b) = problem(nf, na, nb, &pairs);
    let n = na + nb;
    let (sa, sb) = (
        StackRef::from_slice(&ya, [nf, na, na]),
        StackRef::from_slice(&yb, [nf, nb, nb]),
    );
    let rows = vec![0, 4, na + 5];
    let cols = vec![2, na + 1];
    let y = BlockDiag::new(vec![sa, sb], vec!["A".into(), "B".into()]).unwrap();
    let op = Constraint::from_dense("Bu", 2, n, &b).unwrap();
    let lay = Layout::new(y.specs().to_vec(), op.clone(), None).unwrap();
    let cp = lay
        .coupling(y.stacks(), Flexibility::None, &rows, &cols)
        .unwrap();
    let mut want = vec![ZERO; nf * 6];
    cp.run(&SolveOptions::default(), &mut want, false, 1)
        .unwrap();
    // A: outputs {0, 4, 1, 3} (rows + interface), inputs {2, 1, 3}; B: outputs {5, 0, 2}, inputs {1, 0, 2}
    let pick = |data: &[c64], nd: usize, outs: &[usize], ins: &[usize]| -> Vec<c64> {
        let mut v = Vec::new();
        for l in 0..nf {
            for &o in outs {
                for &i in ins {
                    v.push(data[l * nd * nd + o * nd + i]);
                }
            }
        }
        v
    };
    let (ao, ai) = ([0usize, 4, 1, 3], [2usize, 1, 3]);
    let (bo, bi) = ([5usize, 0, 2], [1usize, 0, 2]);
    let (ra, rb) = (pick(&ya, na, &ao, &ai), pick(&yb, nb, &bo, &bi));
    let map = |set: &[usize], nd: usize| -> Vec<Option<usize>> {
        (0..nd).map(|d| set.iter().position(|&x| x == d)).collect()
    };
    let y = BlockDiag::with_maps(
        vec![
            StackRef::from_slice(&ra, [nf, 4, 3]),
            StackRef::from_slice(&rb, [nf, 3, 3]),
        ],
        vec!["A".into(), "B".into()],
        vec![map(&ao, na), map(&bo, nb)],
        vec![map(&ai, na), map(&bi, nb)],
    )
    .unwrap();
    let lay = Layout::new(y.specs().to_vec(), op.clone(), None).unwrap();
    let cp = lay
        .coupling(y.stacks(), Flexibility::None, &rows, &cols)
        .unwrap();
    let mut got = vec![ZERO; nf * 6];
    cp.run(&SolveOptions::default(), &mut got, false, 2)
        .unwrap();
    let err = max_abs_diff(&got, &want);
    assert!(err < 1e-12, "{err}");
    // the kernel blocks reproduce the coupling: Y_C = direct − x Cc⁻¹ y
    let (m, p, q) = (2, 3, 2);
    let (mut c, mut x, mut yy, mut d) = (
        vec![ZERO; nf * m * m],
        vec![ZERO; nf * p * m],
        vec![ZERO; nf * m * q],
        vec![ZERO; nf * p * q],
    );
    cp.blocks(&mut c, &mut x, &mut yy, &mut d, 1).unwrap();
    for l in 0..nf {
        let cl = row_major(&c[l * 4..(l + 1) * 4], m, m);
        let inv = cl.partial_piv_lu().inverse();
        let k = row_major(&x[l * p * m..(l + 1) * p * m], p, m)
            * &inv
            * row_major(&yy[l * m * q..(l + 1) * m * q], m, q);
        for i in 0..p {
            for j in 0..q {
                assert!(
                    (d[l * p * q + i * q + j] - k[(i, j)] - got[l * p * q + i * q + j]).norm()
                        < 1e-12
                );
            }
        }
    }
    // a DoF without an output row cannot be a requested row
    let y = BlockDiag::with_maps(
        vec![
            StackRef::from_slice(&ra, [nf, 4, 3]),
            StackRef::from_slice(&rb, [nf, 3, 3]),
        ],
        vec!["A".into(), "B".into()],
        vec![map(&ao, na), map(&bo, nb)],
        vec![map(&ai, na), map(&bi, nb)],
    )
    .unwrap();
    let lay = Layout::new(y.specs().to_vec(), op, None).unwrap();
    let e = lay
        .coupling(y.stacks(), Flexibility::None, &[2], &cols)
        .err()
        .unwrap();
    assert!(e.to_string().contains("not an output"), "{e}");
}

#[test]
fn nan_in_a_used_entry_is_located() {
    let mut ya = random_stack([3, 3, 3], 1);
    ya[2 * 9 + 3 + 2] = c64::new(f64::NAN, 0.0); // line 2, row 1, col 2
    let y = BlockDiag::new(vec![StackRef::from_slice(&ya, [3, 3, 3])], vec!["Y".into()]).unwrap();
    let b = Constraint::from_dense("Bu", 1, 3, &[ONE, ZERO, -ONE]).unwrap();
    let lay = Layout::new(y.specs().to_vec(), b, None).unwrap();
    let cp = lay
        .coupling(y.stacks(), Flexibility::None, &[0, 1, 2], &[0, 1, 2])
        .unwrap();
    let mut out = vec![ZERO; 27];
    match cp.run(&SolveOptions::default(), &mut out, false, 2) {
        Err(FbsError::NonFinite { arg, at, .. }) => {
            assert_eq!(arg, "Y");
            assert_eq!((at.line, at.row, at.col), (2, 1, 2));
        }
        other => panic!("{other:?}"),
    }
}

/// `Coupling::blocks` of every line: `[Cc, x, y, Y[R,Q]]`.
fn gathered_blocks(cp: &Coupling<'_>) -> [Vec<c64>; 4] {
    let (nf, m) = (cp.n_lines(), cp.n_constraints());
    let (p, q) = cp.out_shape();
    let mut bl = [
        vec![ZERO; nf * m * m],
        vec![ZERO; nf * p * m],
        vec![ZERO; nf * m * q],
        vec![ZERO; nf * p * q],
    ];
    let [c, x, y, d] = &mut bl;
    cp.blocks(c, x, y, d, 1).unwrap();
    bl
}

/// `(run, blocks, forces, singular values)` of one layout and data.
#[allow(clippy::type_complexity)]
fn everything(
    lay: &Layout,
    ys: &[StackRef<'_>],
    dense: bool,
) -> (Vec<c64>, [Vec<c64>; 4], [Vec<c64>; 3], Vec<f64>) {
    let (rows, cols) = ([0usize, 6, 8, 2], [1usize, 9]);
    let cp = lay.coupling(ys, Flexibility::None, &rows, &cols).unwrap();
    assert_eq!(cp.uses_gathers(), !dense);
    let (nf, m, p, q) = (lay.n_lines(), lay.n_constraints(), rows.len(), cols.len());
    let mut out = vec![ZERO; nf * p * q];
    cp.run(&SolveOptions::default(), &mut out, false, 2)
        .unwrap();
    let bl = gathered_blocks(&cp);
    let mut fo = [
        vec![ZERO; nf * m * q],
        vec![ZERO; nf * p * m],
        vec![ZERO; nf * p * q],
    ];
    {
        let [l, x, d] = &mut fo;
        cp.forces(&SolveOptions::default(), l, Some((x, d)), false, 2)
            .unwrap();
    }
    let sv = lay
        .coupling(ys, Flexibility::None, &[], &[])
        .unwrap()
        .interface_singular_values(1)
        .unwrap();
    (out, bl, fo, sv)
}

#[test]
fn a_negated_block_is_the_negated_data_without_a_copy() {
    let (nf, na, nb) = (3, 5, 6);
    // scattered interface DoFs (Cc summed from zeros), and consecutive
    // ones (the first block's rows written into Cc: `cc_first`)
    for (pairs, whole) in [
        (&[(1, 0), (3, 2), (4, 5)][..], false),
        (&[(3, 0), (4, 1)][..], true),
    ] {
        for negated in [0usize, 1] {
            negated_block_case(nf, na, nb, pairs, whole, negated);
        }
    }
}

fn negated_block_case(
    nf: usize,
    na: usize,
    nb: usize,
    pairs: &[(usize, usize)],
    whole: bool,
    negated: usize,
) {
    let mi = pairs.len();
    let (ya, yb, b) = problem(nf, na, nb, pairs);
    let (nega, negb): (Vec<c64>, Vec<c64>) = (
        ya.iter().map(|z| -z).collect(),
        yb.iter().map(|z| -z).collect(),
    );
    let n = na + nb;
    for dense in [false, true] {
        let op = || {
            if dense {
                Constraint::Dense(Mat::from_fn(mi, n, |i, j| b[i * n + j]))
            } else {
                Constraint::from_dense("Bu", mi, n, &b).unwrap()
            }
        };
        let (sa, sb) = (
            StackRef::from_slice(&ya, [nf, na, na]),
            StackRef::from_slice(&yb, [nf, nb, nb]),
        );
        let (sna, snb) = (
            StackRef::from_slice(&nega, [nf, na, na]),
            StackRef::from_slice(&negb, [nf, nb, nb]),
        );
        let copied = Layout::new(
            vec![
                BlockSpec::square("A", sa.shape()),
                BlockSpec::square("B", sb.shape()),
            ],
            op(),
            None,
        )
        .unwrap();
        let mut specs = vec![
            BlockSpec::square("A", sa.shape()),
            BlockSpec::square("B", sb.shape()),
        ];
        specs[negated].negated = true;
        let signed = Layout::new(specs, op(), None).unwrap();
        if !dense {
            assert_eq!(signed.cc_first.is_some(), whole, "pairs {pairs:?}");
        }
        let given = if negated == 0 { [sna, sb] } else { [sa, snb] };
        let want = everything(&copied, &given, dense);
        let got = everything(&signed, &[sa, sb], dense);
        let case = format!("dense={dense}, negated block {negated}, pairs {pairs:?}");
        assert!(max_abs_diff(&got.0, &want.0) < 1e-12, "run, {case}");
        for k in 0..4 {
            assert!(
                max_abs_diff(&got.1[k], &want.1[k]) < 1e-12,
                "blocks[{k}], {case}"
            );
        }
        for k in 0..3 {
            assert!(
                max_abs_diff(&got.2[k], &want.2[k]) < 1e-12,
                "forces[{k}], {case}"
            );
        }
        let dsv = got
            .3
            .iter()
            .zip(&want.3)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(dsv < 1e-12, "singular values, {case}");
    }
}

#[test]
fn forces_are_the_kernel_of_the_blocks() {
    let (nf, na, nb) = (4, 5, 6);
    let (ya, yb, b) = problem(nf, na, nb, &[(1, 0), (3, 2), (4, 5)]);
    let n = na + nb;
    let (sa, sb) = (
        StackRef::from_slice(&ya, [nf, na, na]),
        StackRef::from_slice(&yb, [nf, nb, nb]),
    );
    let y = BlockDiag::new(vec![sa, sb], vec!["A".into(), "B".into()]).unwrap();
    let lay = Layout::new(
        y.specs().to_vec(),
        Constraint::from_dense("Bu", 3, n, &b).unwrap(),
        None,
    )
    .unwrap();
    let (out, bl, fo, _) = everything(&lay, y.stacks(), false);
    let (m, p, q) = (3, 4, 2);
    assert!(max_abs_diff(&fo[1], &bl[1]) < 1e-15, "x");
    assert!(max_abs_diff(&fo[2], &bl[3]) < 1e-15, "Y[R,Q]");
    for l in 0..nf {
        let c = row_major(&bl[0][l * m * m..(l + 1) * m * m], m, m);
        let lam =
            c.partial_piv_lu().inverse() * row_major(&bl[2][l * m * q..(l + 1) * m * q], m, q);
        let got = row_major(&fo[0][l * m * q..(l + 1) * m * q], m, q);
        let x = row_major(&fo[1][l * p * m..(l + 1) * p * m], p, m);
        let yc = row_major(&fo[2][l * p * q..(l + 1) * p * q], p, q) - x * &lam;
        for i in 0..m {
            for j in 0..q {
                assert!((got[(i, j)] - lam[(i, j)]).norm() < 1e-10);
            }
        }
        for i in 0..p {
            for j in 0..q {
                assert!((yc[(i, j)] - out[l * p * q + i * q + j]).norm() < 1e-10);
            }
        }
    }
}

#[test]
fn adjoints_in_place_equal_the_adjoints_of_the_gathered_blocks() {
    let (nf, na, nb) = (4, 5, 6);
    let (ya, yb, b) = problem(nf, na, nb, &[(1, 0), (3, 2), (4, 5)]);
    let n = na + nb;
    let (sa, sb) = (
        StackRef::from_slice(&ya, [nf, na, na]),
        StackRef::from_slice(&yb, [nf, nb, nb]),
    );
    let (rows, cols) = ([0usize, 6, 8, 2], [1usize, 9]);
    let (m, p, q) = (3, rows.len(), cols.len());
    for dense in [false, true] {
        let bu = if dense {
            Constraint::Dense(Mat::from_fn(3, n, |i, j| b[i * n + j]))
        } else {
            Constraint::from_dense("Bu", 3, n, &b).unwrap()
        };
        let specs = vec![
            BlockSpec::square("A", sa.shape()),
            BlockSpec::square("B", sb.shape()),
        ];
        let lay = Layout::new(specs, bu, None).unwrap();
        let cp = lay
            .coupling(&[sa, sb], Flexibility::None, &rows, &cols)
            .unwrap();
        let bl = gathered_blocks(&cp);
        let gathered = crate::sweep::Blocks {
            cc: StackRef::from_slice(&bl[0], [nf, m, m]),
            x: StackRef::from_slice(&bl[1], [nf, p, m]),
            y: StackRef::from_slice(&bl[2], [nf, m, q]),
            d: StackRef::from_slice(&bl[3], [nf, p, q]),
        };
        let opts = SolveOptions {
            method: Method::Lu,
            ..Default::default()
        };
        let mut want = [
            vec![ZERO; nf * p * q],
            vec![ZERO; nf * p * m],
            vec![ZERO; nf * m * q],
        ];
        {
            let [yc, a, bb] = &mut want;
            crate::sweep::adjoints(&gathered, &opts, yc, a, bb, 1).unwrap();
        }
        let mut coupled = vec![ZERO; nf * p * q];
        cp.run(&opts, &mut coupled, false, 1).unwrap();
        for threads in [1, 3] {
            let mut got = [
                vec![ZERO; nf * p * q],
                vec![ZERO; nf * p * m],
                vec![ZERO; nf * m * q],
            ];
            {
                let [yc, a, bb] = &mut got;
                cp.adjoints(&opts, yc, a, bb, threads).unwrap();
            }
            for (k, what) in ["Y_C", "a", "b"].iter().enumerate() {
                let err = max_abs_diff(&got[k], &want[k]);
                assert!(
                    err < 1e-13,
                    "{what}, dense={dense}, threads={threads}: {err}"
                );
            }
            assert!(
                max_abs_diff(&got[0], &coupled) < 1e-12,
                "Y_C is the coupling"
            );
        }
        // wrong buffers are an error, not a panic
        let mut short = vec![ZERO; 1];
        let (mut a, mut bb) = (vec![ZERO; nf * p * m], vec![ZERO; nf * m * q]);
        assert!(cp.adjoints(&opts, &mut short, &mut a, &mut bb, 1).is_err());
    }
}
