use super::*;

/// Receptances `Σ_r φ_r(o) φ_r(i) / (ω_r² − ω² + 2iζ_r ω_r ω)` at `omega`.
fn synthesise(omega: &[f64], wn: &[f64], zeta: &[f64], phi: &[&[f64]], refs: &[usize]) -> Vec<c64> {
    let (l, m) = (phi.len(), refs.len());
    let mut h = vec![c64::new(0.0, 0.0); omega.len() * l * m];
    for (k, &w) in omega.iter().enumerate() {
        for o in 0..l {
            for (j, &i) in refs.iter().enumerate() {
                let mut v = c64::new(0.0, 0.0);
                for r in 0..wn.len() {
                    let d = c64::new(wn[r] * wn[r] - w * w, 2.0 * zeta[r] * wn[r] * w);
                    v += c64::new(phi[o][r] * phi[i][r], 0.0) / d;
                }
                h[(k * l + o) * m + j] = v;
            }
        }
    }
    h
}

fn case() -> (Vec<f64>, Vec<c64>, [f64; 3], [f64; 3]) {
    let fnat = [40.0, 42.0, 70.0];
    let zeta = [0.01, 0.015, 0.02];
    let wn: Vec<f64> = fnat.iter().map(|f| 2.0 * PI * f).collect();
    let phi: [&[f64]; 4] = [
        &[1.0, 0.6, 0.3],
        &[0.5, -1.0, 0.8],
        &[-0.7, 0.4, 1.0],
        &[0.2, 0.9, -0.5],
    ];
    let omega: Vec<f64> = (0..400)
        .map(|k| 2.0 * PI * (25.0 + 0.15 * k as f64))
        .collect();
    let h = synthesise(&omega, &wn, &zeta, &phi, &[0, 1]);
    (omega, h, fnat, zeta)
}

#[test]
fn poles_of_clean_data_at_a_sufficient_order() {
    let (omega, h, fnat, zeta) = case();
    let frf = StackRef::from_slice(&h, [omega.len(), 4, 2]);
    let res = lscf(frf, &omega, &LscfParams { max_order: 20 }, 2).unwrap();
    assert_eq!(res.dropped.len(), 20);
    for (r, (&f, &z)) in fnat.iter().zip(&zeta).enumerate() {
        let best = res
            .poles
            .iter()
            .zip(&res.order)
            .filter(|(lam, &n)| n == 16 && lam.re < 0.0)
            .map(|(lam, _)| (lam.norm() / (2.0 * PI), -lam.re / lam.norm()))
            .min_by(|a, b| (a.0 - f).abs().total_cmp(&(b.0 - f).abs()))
            .unwrap();
        assert!((best.0 - f).abs() / f < 1e-6, "mode {r}: {best:?}");
        assert!((best.1 - z).abs() / z < 1e-4, "mode {r}: {best:?}");
    }
    // unit participation vectors, the largest entry real and positive
    for v in res.participation.chunks(2) {
        let n: f64 = v.iter().map(|x| x.norm_sqr()).sum();
        assert!((n - 1.0).abs() < 1e-12);
    }
}

#[test]
fn thread_count_does_not_change_the_poles() {
    let (omega, h, ..) = case();
    let frf = StackRef::from_slice(&h, [omega.len(), 4, 2]);
    let p = LscfParams { max_order: 8 };
    let a = lscf(frf, &omega, &p, 1).unwrap();
    let b = lscf(frf, &omega, &p, 3).unwrap();
    assert_eq!(a.order, b.order);
    for (x, y) in a.poles.iter().zip(&b.poles) {
        assert!((x - y).norm() <= 1e-8 * x.norm());
    }
}

#[test]
fn bad_input_is_named() {
    let (omega, mut h, ..) = case();
    let frf = StackRef::from_slice(&h, [omega.len(), 4, 2]);
    let e = lscf(frf, &omega[..10], &LscfParams { max_order: 4 }, 1).unwrap_err();
    assert!(e.to_string().contains("omega"), "{e}");
    let e = lscf(frf, &omega, &LscfParams { max_order: 0 }, 1).unwrap_err();
    assert!(e.to_string().contains("max_order"), "{e}");
    let short = StackRef::from_slice(&h[..8 * 8], [8, 4, 2]);
    let e = lscf(short, &omega[..8], &LscfParams { max_order: 20 }, 1).unwrap_err();
    assert!(e.to_string().contains("needs at least"), "{e}");
    h[5 * 8 + 3] = c64::new(f64::NAN, 0.0);
    let frf = StackRef::from_slice(&h, [omega.len(), 4, 2]);
    let e = lscf(frf, &omega, &LscfParams { max_order: 4 }, 1).unwrap_err();
    assert!(
        matches!(e, FbsError::NonFinite { at, .. } if at.line == 5),
        "{e}"
    );
}

#[test]
fn participation_vectors_are_the_shapes_at_the_references() {
    // the null vector of D(ξ)ᵀ (no companion eigenvectors): at the references
    // (DoFs 0 and 1) the participation vector of each mode is its shape there
    let (omega, h, fnat, _) = case();
    let shapes = [[1.0, 0.5], [0.6, -1.0], [0.3, 0.8]];
    let frf = StackRef::from_slice(&h, [omega.len(), 4, 2]);
    let res = lscf(frf, &omega, &LscfParams { max_order: 20 }, 1).unwrap();
    for (f, phi) in fnat.iter().zip(&shapes) {
        let i = (0..res.poles.len())
            .filter(|&i| res.order[i] == 20 && res.poles[i].re < 0.0)
            .min_by(|&a, &b| {
                let fa = res.poles[a].norm() / (2.0 * PI);
                let fb = res.poles[b].norm() / (2.0 * PI);
                (fa - f).abs().total_cmp(&(fb - f).abs())
            })
            .unwrap();
        let l = &res.participation[2 * i..2 * i + 2];
        let dot = l[0].conj() * phi[0] + l[1].conj() * phi[1];
        let mac = dot.norm_sqr()
            / ((l[0].norm_sqr() + l[1].norm_sqr()) * (phi[0] * phi[0] + phi[1] * phi[1]));
        assert!(mac >= 1.0 - 1e-8, "{f} Hz: MAC {mac}");
    }
}

#[test]
fn xi_rows_are_the_powers_of_xi() {
    // E[k, d + n_max] = ξ_k^d for d = −n_max..n_max from the stored d >= 0: the sin_cos of every power
    let omega: Vec<f64> = (0..40).map(|k| 3.0 + 17.3 * k as f64).collect();
    let (dt, nmax) = (PI / omega[39], 64);
    let half = Mat::<c64>::from_fn(40, nmax + 1, |k, d| {
        let (sn, cs) = (-(omega[k] * dt) * d as f64).sin_cos();
        c64::new(cs, sn)
    });
    let mut e = Mat::<c64>::zeros(30, 2 * nmax + 1);
    xi_rows(half.as_ref(), nmax, 10, e.as_mut());
    for kk in 0..30 {
        for d in 0..=2 * nmax {
            let p = d as f64 - nmax as f64;
            let (sn, cs) = (-(omega[10 + kk] * dt) * p).sin_cos();
            assert_eq!(e[(kk, d)], c64::new(cs, sn), "line {kk}, power {p}");
        }
    }
}

#[test]
fn packed_columns_tile_the_lower_triangle() {
    let k = 9;
    let mut next = 0;
    for j in 0..k {
        assert_eq!(packed(k, j), next);
        next += k - j;
    }
    assert_eq!(next, k * (k + 1) / 2);
}

#[test]
fn eigenvalues_of_a_companion_matrix_are_its_roots() {
    // (ξ − 1)(ξ + 2)(ξ² + 1): companion of ξ⁴ + ξ³ − ξ² + ξ − 2, unblocked and blocked sizes
    let roots = [
        c64::new(1.0, 0.0),
        c64::new(-2.0, 0.0),
        c64::new(0.0, 1.0),
        c64::new(0.0, -1.0),
    ];
    let coef = [-2.0, 1.0, -1.0, 1.0]; // a_0..a_3 of ξ⁴ + a_3ξ³ + …
    let mut c = Mat::<f64>::zeros(4, 4);
    for i in 0..3 {
        c[(i, i + 1)] = 1.0;
    }
    for j in 0..4 {
        c[(3, j)] = -coef[j];
    }
    let s = eigenvalues(c.as_ref()).unwrap();
    for r in roots {
        assert!(s.iter().any(|x| (x - r).norm() < 1e-12), "{r} not in {s:?}");
    }
    // a larger one than EIG_BLOCKED (pseudo-random entries): faer's default path's eigenvalues
    let n = EIG_BLOCKED + 20;
    let mut seed = 12345u64;
    let a = Mat::<f64>::from_fn(n, n, |_, _| {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    });
    let mine = eigenvalues(a.as_ref()).unwrap();
    let theirs = a.eigenvalues().unwrap();
    assert_eq!(mine.len(), n);
    for x in &mine {
        let near = theirs
            .iter()
            .map(|y| (x - y).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(near < 1e-9, "{x}: nearest of faer's default {near:e}");
    }
}
