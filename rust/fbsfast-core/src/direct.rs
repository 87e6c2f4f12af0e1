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
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::lu::partial_pivoting::{factor as lu_factor, solve as lu_solve};
use faer::perm::PermRef;
use faer::sparse::linalg::lu::{factorize_symbolic_lu, NumericLu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{c64, Conj, Mat, Par};

/// One sparse matrix in compressed-column form (square `n × n`).
pub struct Csc<'a> {
    pub col_ptr: &'a [usize],
    pub row_idx: &'a [usize],
    pub values: &'a [c64],
}

/// `M`, `C`, `K` merged onto one sparsity pattern.
pub struct Mck {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    m: Vec<c64>,
    c: Vec<c64>,
    k: Vec<c64>,
    symbolic: Option<SymbolicLu<usize>>,
}

/// Dense when more than this fraction of entries is non-zero (or `n` small).
const DENSE_FILL: f64 = 0.2;
const DENSE_BELOW: usize = 48;

impl Mck {
    /// Merge the patterns of `M`, `K` and (optionally) `C`, all `n × n`.
    pub fn new(n: usize, m: Csc<'_>, k: Csc<'_>, c: Option<Csc<'_>>) -> Result<Self> {
        let mats: Vec<(&str, &Csc<'_>)> = [("M", Some(&m)), ("K", Some(&k)), ("C", c.as_ref())]
            .into_iter()
            .filter_map(|(s, x)| x.map(|x| (s, x)))
            .collect();
        for (name, a) in &mats {
            if a.col_ptr.len() != n + 1 || a.col_ptr[0] != 0 || a.col_ptr[n] != a.row_idx.len() || a.row_idx.len() != a.values.len() {
                return Err(FbsError::shape(*name, format!("is not a valid compressed-column {n} × {n} matrix")));
            }
            if a.col_ptr.windows(2).any(|w| w[1] < w[0]) || a.row_idx.iter().any(|&i| i >= n) {
                return Err(FbsError::shape(*name, "has column pointers out of order or row indices out of range"));
            }
            if let Some(t) = a.values.iter().position(|z| !(z.re.is_finite() && z.im.is_finite())) {
                return Err(FbsError::shape(*name, format!("is not finite at stored entry {t}")));
            }
        }
        let mut col_ptr = vec![0usize; n + 1];
        let mut row_idx = Vec::new();
        let (mut mv, mut cv, mut kv) = (Vec::new(), Vec::new(), Vec::new());
        let mut acc: Vec<[c64; 3]> = vec![[c64::new(0.0, 0.0); 3]; n];
        let mut mark = vec![usize::MAX; n];
        let mut rows: Vec<usize> = Vec::new();
        for j in 0..n {
            rows.clear();
            for (name, a) in &mats {
                let s = match *name {
                    "M" => 0,
                    "C" => 1,
                    _ => 2,
                };
                for t in a.col_ptr[j]..a.col_ptr[j + 1] {
                    let i = a.row_idx[t];
                    if mark[i] != j {
                        mark[i] = j;
                        acc[i] = [c64::new(0.0, 0.0); 3];
                        rows.push(i);
                    }
                    acc[i][s] += a.values[t];
                }
            }
            // A diagonal entry always: the factorisation needs one per column.
            if mark[j] != j {
                mark[j] = j;
                acc[j] = [c64::new(0.0, 0.0); 3];
                rows.push(j);
            }
            rows.sort_unstable();
            for &i in &rows {
                row_idx.push(i);
                mv.push(acc[i][0]);
                cv.push(acc[i][1]);
                kv.push(acc[i][2]);
            }
            col_ptr[j + 1] = row_idx.len();
        }
        let mut this = Mck { n, col_ptr, row_idx, m: mv, c: cv, k: kv, symbolic: None };
        if !this.dense() {
            let sym = SymbolicSparseColMatRef::new_checked(n, n, &this.col_ptr, None, &this.row_idx);
            this.symbolic = Some(
                factorize_symbolic_lu(sym, Default::default())
                    .map_err(|_| FbsError::shape("M/C/K", "the symbolic LU factorisation failed (out of memory?)"))?,
            );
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

    /// `Z(ω) = K − ω² M + iω C` on the merged pattern.
    fn dynamic_stiffness(&self, w: f64, z: &mut [c64]) {
        let (iw, w2) = (c64::new(0.0, w), w * w);
        for (t, z) in z.iter_mut().enumerate() {
            *z = self.k[t] + iw * self.c[t] - self.m[t] * w2;
        }
    }

    /// Receptance rows `outputs` × columns `inputs` at the circular
    /// frequencies `omega` into `out` (`(n_lines, p, q)`, C-contiguous).
    pub fn receptance(&self, omega: &[f64], outputs: &[usize], inputs: &[usize], out: &mut [c64], threads: usize) -> Result<()> {
        let (n, p, q, nf) = (self.n, outputs.len(), inputs.len(), omega.len());
        for (name, sel) in [("outputs", outputs), ("inputs", inputs)] {
            if let Some(&bad) = sel.iter().find(|&&g| g >= n) {
                return Err(FbsError::shape(name, format!("DoF {bad} is out of range for {n} DoFs")));
            }
            if sel.is_empty() {
                return Err(FbsError::shape(name, "is empty"));
            }
        }
        if let Some(k) = omega.iter().position(|w| !w.is_finite()) {
            return Err(FbsError::shape("freq", format!("is not finite at line {k}")));
        }
        if out.len() != nf * p * q {
            return Err(FbsError::shape("out", "output buffer does not match (n_lines, outputs, inputs)"));
        }
        let lines = LinesMut::new(out, nf);
        let singular = |k: usize| FbsError::Singular { what: "the dynamic stiffness K − ω²M + iωC".into(), line: k };
        let write = |rhs: &Mat<c64>, k: usize| {
            let dst = unsafe { lines.line(k) };
            for (a, &o) in outputs.iter().enumerate() {
                for b in 0..q {
                    dst[a * q + b] = rhs[(o, b)];
                }
            }
        };
        if self.dense() {
            let req = faer::dyn_stack::StackReq::any_of(&[
                lu_factor::lu_in_place_scratch::<usize, c64>(n, n, Par::Seq, Default::default()),
                lu_solve::solve_in_place_scratch::<usize, c64>(n, q, Par::Seq),
            ]);
            let init = || (Mat::<c64>::zeros(n, n), vec![c64::new(0.0, 0.0); self.nnz()], vec![0usize; n], vec![0usize; n], Mat::<c64>::zeros(n, q), MemBuffer::new(req));
            for_each_line(nf, threads, init, |(a, z, perm, perm_inv, rhs, buf), k| {
                self.dynamic_stiffness(omega[k], z);
                a.fill(c64::new(0.0, 0.0));
                for j in 0..n {
                    for t in self.col_ptr[j]..self.col_ptr[j + 1] {
                        a[(self.row_idx[t], j)] = z[t];
                    }
                }
                lu_factor::lu_in_place(a.as_mut(), perm, perm_inv, Par::Seq, MemStack::new(buf), Default::default());
                if (0..n).any(|i| {
                    let d = a[(i, i)];
                    !(d.re != 0.0 || d.im != 0.0)
                }) {
                    return Err(singular(k));
                }
                unit_columns(rhs, inputs);
                let pr = unsafe { PermRef::new_unchecked(perm, perm_inv, n) };
                lu_solve::solve_in_place_with_conj(a.as_ref(), a.as_ref(), pr, Conj::No, rhs.as_mut(), Par::Seq, MemStack::new(buf));
                if !all_finite(rhs.as_ref()) {
                    return Err(singular(k));
                }
                write(rhs, k);
                Ok(())
            })
        } else {
            let sym = self.symbolic.as_ref().expect("symbolic factorisation");
            let req = faer::dyn_stack::StackReq::any_of(&[
                sym.factorize_numeric_lu_scratch::<c64>(Par::Seq, Default::default()),
                sym.solve_in_place_scratch::<c64>(q, Par::Seq),
            ]);
            let init = || (NumericLu::<usize, c64>::new(), vec![c64::new(0.0, 0.0); self.nnz()], Mat::<c64>::zeros(n, q), MemBuffer::new(req));
            for_each_line(nf, threads, init, |(num, z, rhs, buf), k| {
                self.dynamic_stiffness(omega[k], z);
                let pattern = SymbolicSparseColMatRef::new_checked(n, n, &self.col_ptr, None, &self.row_idx);
                let a = SparseColMatRef::new(pattern, z);
                let lu = sym
                    .factorize_numeric_lu(num, a, Par::Seq, MemStack::new(buf), Default::default())
                    .map_err(|_| singular(k))?;
                unit_columns(rhs, inputs);
                lu.solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, MemStack::new(buf));
                if !all_finite(rhs.as_ref()) {
                    return Err(singular(k));
                }
                write(rhs, k);
                Ok(())
            })
        }
    }
}

/// `rhs = [e_{inputs[0]}, e_{inputs[1]}, …]`.
fn unit_columns(rhs: &mut Mat<c64>, inputs: &[usize]) {
    rhs.fill(c64::new(0.0, 0.0));
    for (b, &i) in inputs.iter().enumerate() {
        rhs[(i, b)] = c64::new(1.0, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain of `n` unit masses and springs k, grounded at DoF 0, as CSC.
    fn chain(n: usize, k: f64) -> (Vec<usize>, Vec<usize>, Vec<c64>, Vec<usize>, Vec<usize>, Vec<c64>) {
        let (mut kp, mut ki, mut kv) = (vec![0], vec![], vec![]);
        for j in 0..n {
            for i in j.saturating_sub(1)..(j + 2).min(n) {
                let v = if i == j { if j == 0 || j == n - 1 { if j == 0 { 2.0 * k } else { k } } else { 2.0 * k } } else { -k };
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
        mck.dynamic_stiffness(w, &mut z);
        let mut a = Mat::<c64>::zeros(n, n);
        for j in 0..n {
            for t in mck.col_ptr[j]..mck.col_ptr[j + 1] {
                a[(mck.row_idx[t], j)] = z[t];
            }
        }
        use faer::linalg::solvers::DenseSolveCore;
        a.partial_piv_lu().inverse()
    }

    #[test]
    fn sparse_and_dense_paths_equal_the_inverse() {
        for n in [10, 200] {
            let (mp, mi, mv, kp, ki, kv) = chain(n, 1e4);
            let cv: Vec<c64> = kv.iter().map(|x| x * 1e-4).collect();
            let mck = Mck::new(
                n,
                Csc { col_ptr: &mp, row_idx: &mi, values: &mv },
                Csc { col_ptr: &kp, row_idx: &ki, values: &kv },
                Some(Csc { col_ptr: &kp, row_idx: &ki, values: &cv }),
            )
            .unwrap();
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
                        assert!((g - want).norm() < 1e-10 * want.norm(), "n={n} line {k}: {g} vs {want}");
                    }
                }
            }
        }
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
        let mck = Mck::new(n, Csc { col_ptr: &mp, row_idx: &mi, values: &mv }, Csc { col_ptr: &kp, row_idx: &ki, values: &kv }, None).unwrap();
        let mut out = vec![c64::new(0.0, 0.0); 2];
        let e = mck.receptance(&[1.37, 0.0], &[0], &[1], &mut out, 1).unwrap_err();
        assert_eq!(e.line(), Some(1), "{e}");
    }
}
