//! Direct receptance of an FE / lumped model (eq. 4.40).
//!
//! `H(ω) = (K − ω² M + iω C)⁻¹` on every line, only the requested rows
//! (outputs) and columns (inputs): one LU factorisation of the dynamic
//! stiffness per line and a solve with the unit loads of the inputs.
//! Structural damping enters through a complex `K` (`K(1 + iη)`).
//!
//! `M`, `K`, `C` are sparse (compressed columns, merged onto one pattern):
//! the fill-reducing ordering and symbolic factorisation are computed once,
//! the numeric factorisation per line, in parallel over lines, with the
//! workspace reused. Small or dense models use a dense LU instead.

use crate::error::{FbsError, Result};
use crate::parallel::for_each_line;
use crate::stack::{all_finite, LinesMut};
use crate::workspace;
use faer::dyn_stack::MemStack;
use faer::linalg::lu::partial_pivoting::{factor as lu_factor, solve as lu_solve};
use faer::linalg::matmul::matmul;
use faer::perm::PermRef;
use faer::sparse::linalg::lu::{factorize_symbolic_lu, LuSymbolicParams, NumericLu, SymbolicLu};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{c64, Accum, Conj, Mat, MatRef, Par};

/// One sparse matrix in compressed-column form (square `n × n`).
pub struct Csc<'a> {
    pub col_ptr: &'a [usize],
    pub row_idx: &'a [usize],
    pub values: &'a [c64],
}

/// `M`, `C`, `K` (and frequency-dependent terms) merged onto one pattern.
///
/// `Z(ω_k) = K − ω_k² M + iω_k C + Σ_j g_j(ω_k) E_j`: the terms `g_j E_j` are
/// element matrices with a per-line complex factor — bushings and mounts
/// with a frequency-dependent stiffness `K_j(ω)`.
pub struct Mck {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Values on the pattern: `[M, C, K, E_0, E_1, …]`.
    vals: Vec<Vec<c64>>,
    /// Per-line factors `g_j` of the terms.
    factors: Vec<Vec<c64>>,
    symbolic: Option<SymbolicLu<usize>>,
}

/// Dense when more than this fraction of entries is non-zero (or `n` small).
const DENSE_FILL: f64 = 0.2;
const DENSE_BELOW: usize = 48;

fn check_csc(name: &str, a: &Csc<'_>, n: usize) -> Result<()> {
    if n.checked_add(1) != Some(a.col_ptr.len())
        || a.col_ptr[0] != 0
        || a.col_ptr[n] != a.row_idx.len()
        || a.row_idx.len() != a.values.len()
    {
        return Err(FbsError::shape(
            name,
            format!("is not a valid compressed-column {n} × {n} matrix"),
        ));
    }
    if a.col_ptr.windows(2).any(|w| w[1] < w[0]) || a.row_idx.iter().any(|&i| i >= n) {
        return Err(FbsError::shape(
            name,
            "has column pointers out of order or row indices out of range",
        ));
    }
    if let Some(t) = a
        .values
        .iter()
        .position(|z| !(z.re.is_finite() && z.im.is_finite()))
    {
        return Err(FbsError::shape(
            name,
            format!("is not finite at stored entry {t}"),
        ));
    }
    Ok(())
}

impl Mck {
    /// Merge the patterns of `M`, `K` and (optionally) `C`, all `n × n`.
    pub fn new(n: usize, m: Csc<'_>, k: Csc<'_>, c: Option<Csc<'_>>) -> Result<Self> {
        Self::with_terms(n, m, k, c, Vec::new())
    }

    /// The same with frequency-dependent terms `(E_j, g_j)`, `g_j` one
    /// factor per line.
    pub fn with_terms(
        n: usize,
        m: Csc<'_>,
        k: Csc<'_>,
        c: Option<Csc<'_>>,
        terms: Vec<(Csc<'_>, Vec<c64>)>,
    ) -> Result<Self> {
        // check every matrix before allocating anything of size n
        let given = [Some(&m), Some(&k), c.as_ref()];
        for (name, a) in ["M", "K", "C"]
            .iter()
            .zip(given)
            .filter_map(|(nm, a)| a.map(|a| (nm, a)))
        {
            check_csc(name, a, n)?;
        }
        for (j, (e, _)) in terms.iter().enumerate() {
            check_csc(&format!("term {j}"), e, n)?;
        }
        let zero_ptr = vec![0usize; n + 1];
        let no_c = Csc {
            col_ptr: &zero_ptr,
            row_idx: &[],
            values: &[],
        };
        let c = c.unwrap_or(no_c);
        let mut mats: Vec<(String, &Csc<'_>)> =
            vec![("M".into(), &m), ("C".into(), &c), ("K".into(), &k)];
        for (j, (e, _)) in terms.iter().enumerate() {
            mats.push((format!("term {j}"), e));
        }
        let slots = mats.len();
        let mut col_ptr = vec![0usize; n + 1];
        let mut row_idx = Vec::new();
        let mut vals: Vec<Vec<c64>> = vec![Vec::new(); slots];
        let mut acc: Vec<c64> = vec![c64::new(0.0, 0.0); n * slots];
        let mut mark = vec![usize::MAX; n];
        let mut rows: Vec<usize> = Vec::new();
        for j in 0..n {
            rows.clear();
            for (s, (_, a)) in mats.iter().enumerate() {
                for t in a.col_ptr[j]..a.col_ptr[j + 1] {
                    let i = a.row_idx[t];
                    if mark[i] != j {
                        mark[i] = j;
                        acc[i * slots..(i + 1) * slots].fill(c64::new(0.0, 0.0));
                        rows.push(i);
                    }
                    acc[i * slots + s] += a.values[t];
                }
            }
            // A diagonal entry always: the factorisation needs one per column.
            if mark[j] != j {
                mark[j] = j;
                acc[j * slots..(j + 1) * slots].fill(c64::new(0.0, 0.0));
                rows.push(j);
            }
            rows.sort_unstable();
            for &i in &rows {
                row_idx.push(i);
                for (s, v) in vals.iter_mut().enumerate() {
                    v.push(acc[i * slots + s]);
                }
            }
            col_ptr[j + 1] = row_idx.len();
        }
        let factors = terms.into_iter().map(|(_, g)| g).collect();
        let mut this = Mck {
            n,
            col_ptr,
            row_idx,
            vals,
            factors,
            symbolic: None,
        };
        if !this.dense() {
            let sym =
                SymbolicSparseColMatRef::new_checked(n, n, &this.col_ptr, None, &this.row_idx);
            // Supernodal: on FE patterns (3 DoFs per node, 2-D meshes) it beats the
            // simplicial variant faer picks by default (measured when this was chosen).
            let params = LuSymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            };
            this.symbolic = Some(factorize_symbolic_lu(sym, params).map_err(|_| {
                FbsError::shape(
                    "M/C/K",
                    "the symbolic LU factorisation failed (out of memory?)",
                )
            })?);
        }
        Ok(this)
    }

    pub fn n(&self) -> usize {
        self.n
    }

    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Whether the dense path is used.
    pub fn dense(&self) -> bool {
        self.n < DENSE_BELOW || self.nnz() as f64 > DENSE_FILL * (self.n * self.n) as f64
    }

    /// `Z(ω_k) = K − ω² M + iω C + Σ_j g_j[k] E_j` on the merged pattern.
    fn dynamic_stiffness(&self, line: usize, w: f64, z: &mut [c64]) {
        let (iw, w2) = (c64::new(0.0, w), w * w);
        let (m, c, k) = (&self.vals[0], &self.vals[1], &self.vals[2]);
        for (t, z) in z.iter_mut().enumerate() {
            *z = k[t] + iw * c[t] - m[t] * w2;
        }
        for (e, g) in self.vals[3..].iter().zip(&self.factors) {
            let gk = g[line];
            for (z, e) in z.iter_mut().zip(e) {
                *z += gk * e;
            }
        }
    }

    /// Receptance rows `outputs` × columns `inputs` at the circular
    /// frequencies `omega` into `out` (`(n_lines, p, q)`, C-contiguous).
    pub fn receptance(
        &self,
        omega: &[f64],
        outputs: &[usize],
        inputs: &[usize],
        out: &mut [c64],
        threads: usize,
    ) -> Result<()> {
        self.response(
            omega,
            Outputs::Rows(outputs),
            Loads::Unit(inputs),
            out,
            threads,
        )
    }

    /// The response at `outputs` (DoFs, or combinations `P x` of them) to
    /// each column of `loads` (unit loads at DoFs, or given load vectors
    /// `n × q`), into `out` (`(n_lines, p, q)`): `P Z(ω)⁻¹ L` per line.
    pub fn response(
        &self,
        omega: &[f64],
        outputs: Outputs<'_>,
        loads: Loads<'_>,
        out: &mut [c64],
        threads: usize,
    ) -> Result<()> {
        let (n, nf) = (self.n, omega.len());
        let check = |name: &str, sel: &[usize]| -> Result<()> {
            if let Some(&bad) = sel.iter().find(|&&g| g >= n) {
                return Err(FbsError::shape(
                    name,
                    format!("DoF {bad} is out of range for {n} DoFs"),
                ));
            }
            if sel.is_empty() {
                return Err(FbsError::shape(name, "is empty"));
            }
            Ok(())
        };
        let p = match outputs {
            Outputs::Rows(rows) => {
                check("outputs", rows)?;
                rows.len()
            }
            Outputs::Project(pm) => {
                check_dense(
                    "projection",
                    pm,
                    pm.nrows() >= 1 && pm.ncols() == n,
                    "(p ≥ 1, {n})",
                    n,
                )?;
                pm.nrows()
            }
        };
        let q = match loads {
            Loads::Unit(inputs) => {
                check("inputs", inputs)?;
                inputs.len()
            }
            Loads::Vectors(v) => {
                check_dense(
                    "loads",
                    v,
                    v.nrows() == n && v.ncols() >= 1,
                    "({n}, q ≥ 1)",
                    n,
                )?;
                v.ncols()
            }
        };
        if let Some(k) = omega.iter().position(|w| !w.is_finite()) {
            return Err(FbsError::non_finite(
                "freq",
                format!("is not finite at line {k}"),
                Some(k),
            ));
        }
        for (j, g) in self.factors.iter().enumerate() {
            if g.len() != nf {
                return Err(FbsError::shape(
                    format!("term {j}"),
                    format!("has {} factors for {nf} lines", g.len()),
                ));
            }
            if let Some(k) = g
                .iter()
                .position(|z| !(z.re.is_finite() && z.im.is_finite()))
            {
                return Err(FbsError::non_finite(
                    format!("term {j}"),
                    format!("factor is not finite at line {k}"),
                    Some(k),
                ));
            }
        }
        if out.len() != nf * p * q {
            return Err(FbsError::shape(
                "out",
                "output buffer does not match (n_lines, outputs, inputs)",
            ));
        }
        let lines = LinesMut::new(out, nf);
        let singular = |k: usize| FbsError::Singular {
            what: "the dynamic stiffness K − ω²M + iωC".into(),
            line: k,
        };
        // `proj` is a per-thread p × q buffer, used by `Outputs::Project` only
        let write = |rhs: &Mat<c64>, proj: &mut Mat<c64>, k: usize| {
            let dst = unsafe { lines.line(k) };
            match outputs {
                Outputs::Rows(rows) => {
                    for (a, &o) in rows.iter().enumerate() {
                        for b in 0..q {
                            dst[a * q + b] = rhs[(o, b)];
                        }
                    }
                }
                Outputs::Project(pm) => {
                    matmul(
                        proj.as_mut(),
                        Accum::Replace,
                        pm,
                        rhs.as_ref(),
                        c64::new(1.0, 0.0),
                        Par::Seq,
                    );
                    for a in 0..p {
                        for b in 0..q {
                            dst[a * q + b] = proj[(a, b)];
                        }
                    }
                }
            }
        };
        let proj_dims = match outputs {
            Outputs::Rows(_) => (0, 0),
            Outputs::Project(_) => (p, q),
        };
        if self.dense() {
            let req = faer::dyn_stack::StackReq::any_of(&[
                lu_factor::lu_in_place_scratch::<usize, c64>(n, n, Par::Seq, Default::default()),
                lu_solve::solve_in_place_scratch::<usize, c64>(n, q, Par::Seq),
            ]);
            let init = || {
                Ok((
                    workspace::mat::<c64>(n, n)?,
                    workspace::cvec(self.nnz())?,
                    workspace::vec(n, 0usize)?,
                    workspace::vec(n, 0usize)?,
                    workspace::mat::<c64>(n, q)?,
                    workspace::buffer(req)?,
                    workspace::mat::<c64>(proj_dims.0, proj_dims.1)?,
                ))
            };
            for_each_line(
                nf,
                threads,
                init,
                |(a, z, perm, perm_inv, rhs, buf, proj), k| {
                    self.dynamic_stiffness(k, omega[k], z);
                    a.fill(c64::new(0.0, 0.0));
                    for j in 0..n {
                        for t in self.col_ptr[j]..self.col_ptr[j + 1] {
                            a[(self.row_idx[t], j)] = z[t];
                        }
                    }
                    lu_factor::lu_in_place(
                        a.as_mut(),
                        perm,
                        perm_inv,
                        Par::Seq,
                        MemStack::new(buf),
                        Default::default(),
                    );
                    if (0..n).any(|i| {
                        let d = a[(i, i)];
                        !(d.re != 0.0 || d.im != 0.0)
                    }) {
                        return Err(singular(k));
                    }
                    fill_loads(rhs, &loads);
                    let pr = unsafe { PermRef::new_unchecked(perm, perm_inv, n) };
                    lu_solve::solve_in_place_with_conj(
                        a.as_ref(),
                        a.as_ref(),
                        pr,
                        Conj::No,
                        rhs.as_mut(),
                        Par::Seq,
                        MemStack::new(buf),
                    );
                    if !all_finite(rhs.as_ref()) {
                        return Err(singular(k));
                    }
                    write(rhs, proj, k);
                    Ok(())
                },
            )
        } else {
            let sym = self.symbolic.as_ref().expect("symbolic factorisation");
            let req = faer::dyn_stack::StackReq::any_of(&[
                sym.factorize_numeric_lu_scratch::<c64>(Par::Seq, Default::default()),
                sym.solve_in_place_scratch::<c64>(q, Par::Seq),
            ]);
            let init = || {
                Ok((
                    NumericLu::<usize, c64>::new(),
                    workspace::cvec(self.nnz())?,
                    workspace::mat::<c64>(n, q)?,
                    workspace::buffer(req)?,
                    workspace::mat::<c64>(proj_dims.0, proj_dims.1)?,
                ))
            };
            for_each_line(nf, threads, init, |(num, z, rhs, buf, proj), k| {
                self.dynamic_stiffness(k, omega[k], z);
                let pattern =
                    SymbolicSparseColMatRef::new_checked(n, n, &self.col_ptr, None, &self.row_idx);
                let a = SparseColMatRef::new(pattern, z);
                let lu = sym
                    .factorize_numeric_lu(num, a, Par::Seq, MemStack::new(buf), Default::default())
                    .map_err(|_| singular(k))?;
                fill_loads(rhs, &loads);
                lu.solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, MemStack::new(buf));
                if !all_finite(rhs.as_ref()) {
                    return Err(singular(k));
                }
                write(rhs, proj, k);
                Ok(())
            })
        }
    }
}

/// The rows of a direct solve's result.
#[derive(Clone, Copy)]
pub enum Outputs<'a> {
    /// The response at these DoFs.
    Rows(&'a [usize]),
    /// Combinations `P x` of the DoFs (`p × n`): e.g. the mode shapes at
    /// physical DoFs when the model is in generalised (modal) coordinates.
    Project(MatRef<'a, c64>),
}

/// A dense argument (loads, projection): the shape `ok` (else an error
/// saying it must be `want`, with `{n}` filled in) and finite entries.
fn check_dense(name: &str, m: MatRef<'_, c64>, ok: bool, want: &str, n: usize) -> Result<()> {
    if !ok {
        return Err(FbsError::shape(
            name,
            format!(
                "must be {}, got ({}, {})",
                want.replace("{n}", &n.to_string()),
                m.nrows(),
                m.ncols()
            ),
        ));
    }
    if let Some((i, j, _)) = crate::stack::first_non_finite(m) {
        return Err(FbsError::non_finite(
            name,
            format!("is not finite at row {i}, column {j}"),
            None,
        ));
    }
    Ok(())
}

/// The right-hand sides of a direct solve.
#[derive(Clone, Copy)]
pub enum Loads<'a> {
    /// Unit loads at these DoFs: the receptance columns.
    Unit(&'a [usize]),
    /// Given load vectors (`n × q`).
    Vectors(MatRef<'a, c64>),
}

/// `rhs = [e_{inputs[0]}, …]` or the given vectors.
fn fill_loads(rhs: &mut Mat<c64>, loads: &Loads<'_>) {
    match loads {
        Loads::Unit(inputs) => {
            rhs.fill(c64::new(0.0, 0.0));
            for (b, &i) in inputs.iter().enumerate() {
                rhs[(i, b)] = c64::new(1.0, 0.0);
            }
        }
        Loads::Vectors(v) => rhs.copy_from(*v),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CSC view of `(col_ptr, row_idx, values)`.
    fn csc<'a>(col_ptr: &'a [usize], row_idx: &'a [usize], values: &'a [c64]) -> Csc<'a> {
        Csc {
            col_ptr,
            row_idx,
            values,
        }
    }

    /// CSC arrays `(col_ptr, row_idx, values)` of K, then of M.
    type CscPair = (
        Vec<usize>,
        Vec<usize>,
        Vec<c64>,
        Vec<usize>,
        Vec<usize>,
        Vec<c64>,
    );

    /// A chain of `n` unit masses and springs k, grounded at DoF 0, as CSC.
    fn chain(n: usize, k: f64) -> CscPair {
        let (mut kp, mut ki, mut kv) = (vec![0], vec![], vec![]);
        for j in 0..n {
            for i in j.saturating_sub(1)..(j + 2).min(n) {
                let v = if i == j {
                    if j == 0 || j == n - 1 {
                        if j == 0 {
                            2.0 * k
                        } else {
                            k
                        }
                    } else {
                        2.0 * k
                    }
                } else {
                    -k
                };
                ki.push(i);
                kv.push(c64::new(v, 0.0));
            }
            kp.push(ki.len());
        }
        let mp: Vec<usize> = (0..=n).collect();
        let mi: Vec<usize> = (0..n).collect();
        let mv = vec![c64::new(1.0, 0.0); n];
        (mp, mi, mv, kp, ki, kv)
    }

    fn dense_ref(n: usize, mck: &Mck, w: f64) -> Mat<c64> {
        let mut z = vec![c64::new(0.0, 0.0); mck.nnz()];
        mck.dynamic_stiffness(0, w, &mut z);
        let mut a = Mat::<c64>::zeros(n, n);
        for j in 0..n {
            for t in mck.col_ptr[j]..mck.col_ptr[j + 1] {
                a[(mck.row_idx[t], j)] = z[t];
            }
        }
        use faer::linalg::solvers::DenseSolveCore;
        a.partial_piv_lu().inverse()
    }

    /// The chain with a stiffness-proportional damper `C = 1e-4 K`.
    fn damped_chain(n: usize) -> Mck {
        let (mp, mi, mv, kp, ki, kv) = chain(n, 1e4);
        let cv: Vec<c64> = kv.iter().map(|x| x * 1e-4).collect();
        let csc = |col_ptr, row_idx, values| Csc {
            col_ptr,
            row_idx,
            values,
        };
        Mck::new(
            n,
            csc(&mp, &mi, &mv),
            csc(&kp, &ki, &kv),
            Some(csc(&kp, &ki, &cv)),
        )
        .unwrap()
    }

    #[test]
    fn sparse_and_dense_paths_equal_the_inverse() {
        for n in [10, 200] {
            let mck = damped_chain(n);
            assert_eq!(mck.dense(), n < DENSE_BELOW);
            let omega = [3.0, 50.0, 120.0];
            let (outs, ins) = (vec![0, n - 1, n / 2], vec![n / 3, 0]);
            let mut out = vec![c64::new(0.0, 0.0); 3 * 3 * 2];
            mck.receptance(&omega, &outs, &ins, &mut out, 2).unwrap();
            for (k, &w) in omega.iter().enumerate() {
                let h = dense_ref(n, &mck, w);
                for (a, &o) in outs.iter().enumerate() {
                    for (b, &i) in ins.iter().enumerate() {
                        let (g, want) = (out[k * 6 + a * 2 + b], h[(o, i)]);
                        assert!(
                            (g - want).norm() < 1e-10 * want.norm(),
                            "n={n} line {k}: {g} vs {want}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn a_projection_of_the_outputs_equals_p_times_the_rows() {
        // P Z⁻¹ L on both paths equals P times the full inverse times L
        for n in [10, 200] {
            let mck = damped_chain(n);
            let pm = Mat::<c64>::from_fn(3, n, |i, j| {
                c64::new(((i + 1) * (j + 2) % 7) as f64 - 3.0, (i * j % 5) as f64)
            });
            let lm = Mat::<c64>::from_fn(n, 2, |i, j| c64::new((i % 3) as f64, (j + i % 2) as f64));
            let omega = [3.0, 77.0];
            let mut out = vec![c64::new(0.0, 0.0); 2 * 3 * 2];
            mck.response(
                &omega,
                Outputs::Project(pm.as_ref()),
                Loads::Vectors(lm.as_ref()),
                &mut out,
                2,
            )
            .unwrap();
            for (k, &w) in omega.iter().enumerate() {
                let want = &pm * dense_ref(n, &mck, w) * &lm;
                for a in 0..3 {
                    for b in 0..2 {
                        let g = out[k * 6 + a * 2 + b];
                        let e = want[(a, b)];
                        assert!(
                            (g - e).norm() < 1e-9 * e.norm().max(1e-12),
                            "n={n}: {g} vs {e}"
                        );
                    }
                }
            }
            let bad = Mat::<c64>::zeros(3, n + 1);
            assert!(mck
                .response(
                    &omega,
                    Outputs::Project(bad.as_ref()),
                    Loads::Unit(&[0]),
                    &mut out[..6],
                    1
                )
                .is_err());
        }
    }

    #[test]
    fn frequency_dependent_terms_are_added_per_line() {
        // K(ω) on the spring between DoFs 0 and 1 equals a constant K of that value per line.
        let n = 5;
        let (mp, mi, mv, kp, ki, kv) = chain(n, 1e3);
        let (ep, ei) = (vec![0, 2, 4, 4, 4, 4], vec![0, 1, 0, 1]);
        let ev = vec![
            c64::new(1.0, 0.0),
            c64::new(-1.0, 0.0),
            c64::new(-1.0, 0.0),
            c64::new(1.0, 0.0),
        ];
        let omega = [10.0, 40.0];
        let g = vec![c64::new(500.0, 20.0), c64::new(900.0, 80.0)];
        let with = Mck::with_terms(
            n,
            csc(&mp, &mi, &mv),
            csc(&kp, &ki, &kv),
            None,
            vec![(csc(&ep, &ei, &ev), g.clone())],
        )
        .unwrap();
        let mut out = vec![c64::new(0.0, 0.0); 2 * n * n];
        let all: Vec<usize> = (0..n).collect();
        with.receptance(&omega, &all, &all, &mut out, 1).unwrap();
        for (line, &w) in omega.iter().enumerate() {
            let mut kk = kv.clone();
            // add g E into K's pattern (entries (0,0), (1,0), (0,1), (1,1))
            for j in 0..2 {
                for t in kp[j]..kp[j + 1] {
                    if ki[t] < 2 {
                        kk[t] += g[line] * if ki[t] == j { 1.0 } else { -1.0 };
                    }
                }
            }
            let plain = Mck::new(n, csc(&mp, &mi, &mv), csc(&kp, &ki, &kk), None).unwrap();
            let mut want = vec![c64::new(0.0, 0.0); n * n];
            plain.receptance(&[w], &all, &all, &mut want, 1).unwrap();
            for t in 0..n * n {
                assert!(
                    (out[line * n * n + t] - want[t]).norm() < 1e-12 * want[t].norm().max(1e-12)
                );
            }
        }
        // a factor per line is required
        let bad = Mck::with_terms(
            n,
            csc(&mp, &mi, &mv),
            csc(&kp, &ki, &kv),
            None,
            vec![(csc(&ep, &ei, &ev), vec![c64::new(1.0, 0.0)])],
        )
        .unwrap();
        assert!(bad
            .receptance(&omega, &[0], &[0], &mut out[..2], 1)
            .unwrap_err()
            .to_string()
            .contains("1 factors for 2 lines"));
    }

    #[test]
    fn a_size_that_does_not_fit_the_matrices_is_checked_before_allocating() {
        let (kp, ki, kv, mp, mi, mv) = chain(3, 1e3);
        let k = csc(&kp, &ki, &kv);
        let m = csc(&mp, &mi, &mv);
        // n = 10^15 would ask for petabytes if allocated before the check
        assert!(Mck::new(1_000_000_000_000_000, m, k, None).is_err());
        let k = csc(&kp, &ki, &kv);
        let m = csc(&mp, &mi, &mv);
        assert!(Mck::new(usize::MAX, m, k, None).is_err());
    }

    #[test]
    fn a_singular_line_is_an_error_naming_it() {
        // free-free (no grounding spring): Z(0) = K is singular
        let n = 60;
        let (mp, mi, mv, _, _, _) = chain(n, 1e4);
        let (mut kp, mut ki, mut kv) = (vec![0], vec![], vec![]);
        for j in 0..n {
            for i in j.saturating_sub(1)..(j + 2).min(n) {
                let d = if j == 0 || j == n - 1 { 1.0 } else { 2.0 };
                ki.push(i);
                kv.push(c64::new(if i == j { d } else { -1.0 }, 0.0));
            }
            kp.push(ki.len());
        }
        let mck = Mck::new(n, csc(&mp, &mi, &mv), csc(&kp, &ki, &kv), None).unwrap();
        let mut out = vec![c64::new(0.0, 0.0); 2];
        let e = mck
            .receptance(&[1.37, 0.0], &[0], &[1], &mut out, 1)
            .unwrap_err();
        assert_eq!(e.line(), Some(1), "{e}");
    }
}
