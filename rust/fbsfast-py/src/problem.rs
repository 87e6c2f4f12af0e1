//! `CouplingProblem`: an LM-FBS problem built once, solved many times.
//!
//! The [`Layout`] (index maps, signs, `Bu`/`Bf` as gathers) is built when
//! the object is made; the arrays are held by reference (never copied, a
//! negated block is a sign) and viewed afresh, without copies, by each call.
//! `uses_gathers` tells, for a dense operator alone, whether a problem would
//! apply it as gathers.

use crate::convert::{
    self, constraint, info_tuple, run_detached, stack, stack_diag, Operator, Solved,
};
use crate::options::Options;
use fbsfast_core::c64;
use fbsfast_core::coupling::{BlockSpec, Coupling, Flexibility, Layout};
use fbsfast_core::stack::StackRef;
use numpy::{PyArray2, PyArray3, PyArray4, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// The interface flexibility Γ as given: one value per constraint and line
/// `(n_lines, m)` or a full matrix per line `(n_lines, m, m)`.
#[derive(FromPyObject)]
pub enum FlexArg<'py> {
    Full(Bound<'py, PyArray3<c64>>),
    Diagonal(Bound<'py, PyArray2<c64>>),
}

enum FlexArray {
    Full(Py<PyArray3<c64>>),
    Diagonal(Py<PyArray2<c64>>),
}

/// Borrowed views of the arrays of one call.
struct Views<'py> {
    ys: Vec<PyReadonlyArray3<'py, c64>>,
    full: Option<PyReadonlyArray3<'py, c64>>,
    diag: Option<PyReadonlyArray2<'py, c64>>,
}

/// `(λ, x, direct, info)` of [`CouplingProblem::forces`].
type Forces<'py> = (
    Bound<'py, PyArray3<c64>>,
    Option<Bound<'py, PyArray3<c64>>>,
    Option<Bound<'py, PyArray3<c64>>>,
    Option<Bound<'py, PyTuple>>,
);

type Quad<'py> = (
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
);

type Triple<'py> = (
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
);

/// An LM-FBS coupling problem `Y − Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y` (eqs. 4.1–4.6):
/// substructure FRF stacks, their DoF maps and signs, `Bu`/`Bf`, `Γ`.
#[pyclass(frozen, module = "fbsfast._core")]
pub struct CouplingProblem {
    layout: Layout,
    blocks: Vec<Py<PyArray3<c64>>>,
    flex: Option<FlexArray>,
}

impl CouplingProblem {
    fn views<'py>(&self, py: Python<'py>) -> PyResult<Views<'py>> {
        let ys = self
            .blocks
            .iter()
            .map(|b| b.bind(py).try_readonly().map_err(borrow_error))
            .collect::<PyResult<_>>()?;
        let (full, diag) = match &self.flex {
            None => (None, None),
            Some(FlexArray::Full(g)) => {
                (Some(g.bind(py).try_readonly().map_err(borrow_error)?), None)
            }
            Some(FlexArray::Diagonal(g)) => {
                (None, Some(g.bind(py).try_readonly().map_err(borrow_error)?))
            }
        };
        Ok(Views { ys, full, diag })
    }

    /// Run `f` on the coupling of rows × cols of this problem's arrays.
    fn with_coupling<R>(
        &self,
        py: Python<'_>,
        rows: &[usize],
        cols: &[usize],
        f: impl FnOnce(&Coupling<'_>) -> PyResult<R>,
    ) -> PyResult<R> {
        let v = self.views(py)?;
        let ys: Vec<StackRef<'_>> =
            v.ys.iter()
                .zip(self.layout.specs())
                .map(|(y, s)| stack(&s.name, y))
                .collect::<PyResult<_>>()?;
        let flex = match (&v.full, &v.diag) {
            (Some(g), _) => Flexibility::Full(stack("interface_flexibility", g)?),
            (_, Some(g)) => Flexibility::Diagonal(stack_diag("interface_flexibility", g)?),
            _ => Flexibility::None,
        };
        let cp = self
            .layout
            .coupling(&ys, flex, rows, cols)
            .map_err(convert::to_py)?;
        f(&cp)
    }
}

fn borrow_error(e: numpy::BorrowError) -> PyErr {
    PyValueError::new_err(format!("a substructure array is being written to: {e}"))
}

#[pymethods]
impl CouplingProblem {
    /// `blocks[b]` `(n_lines, rows_b, cols_b)` complex128; `names[b]` how
    /// messages call it; `bu`/`bf` dense `(m, n)` or CSR `(indptr, indices,
    /// data, m, n)` (`bf` None: `Bf = Bu`); `row_maps[b][l]` / `col_maps[b][l]`
    /// the stack row / column of DoF `l` of block `b` or -1 (None: square
    /// blocks); `negated[b]` for `−Y_b`; `flexibility` `(n_lines, m)` or
    /// `(n_lines, m, m)`.
    #[new]
    #[pyo3(signature = (blocks, names, bu, bf=None, *, row_maps=None, col_maps=None, negated=None, flexibility=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        blocks: Vec<Bound<'_, PyArray3<c64>>>,
        names: Vec<String>,
        bu: Operator<'_>,
        bf: Option<Operator<'_>>,
        row_maps: Option<Vec<Vec<i64>>>,
        col_maps: Option<Vec<Vec<i64>>>,
        negated: Option<Vec<bool>>,
        flexibility: Option<FlexArg<'_>>,
    ) -> PyResult<Self> {
        let nb = blocks.len();
        if names.len() != nb {
            return Err(PyValueError::new_err("names must name every block"));
        }
        let negated = negated.unwrap_or_else(|| vec![false; nb]);
        if negated.len() != nb {
            return Err(PyValueError::new_err(
                "negated must be given for every block",
            ));
        }
        let mut specs = Vec::with_capacity(nb);
        for (b, (y, name)) in blocks.iter().zip(&names).enumerate() {
            let ro = y.readonly();
            let sv = stack(name, &ro)?;
            let mut spec = BlockSpec::square(name.clone(), sv.shape());
            spec.negated = negated[b];
            specs.push(spec);
        }
        match (row_maps, col_maps) {
            (None, None) => {
                if let Some(s) = specs.iter().find(|s| s.shape[1] != s.shape[2]) {
                    let [l, r, c] = s.shape;
                    return Err(PyValueError::new_err(format!(
                        "{}: admittance must be square per line, got ({l}, {r}, {c})",
                        s.name
                    )));
                }
            }
            (Some(r), Some(c)) if r.len() == nb && c.len() == nb => {
                let opt = |v: Vec<i64>| -> Vec<Option<usize>> {
                    v.into_iter().map(|i| usize::try_from(i).ok()).collect()
                };
                for (spec, (r, c)) in specs.iter_mut().zip(r.into_iter().zip(c)) {
                    spec.rows = opt(r);
                    spec.cols = opt(c);
                }
            }
            _ => {
                return Err(PyValueError::new_err(
                    "row_maps and col_maps must both be given, one per block",
                ))
            }
        }
        let bu = constraint("Bu", &bu)?;
        let bf = bf.as_ref().map(|b| constraint("Bf", b)).transpose()?;
        let layout = Layout::new(specs, bu, bf).map_err(convert::to_py)?;
        const GAMMA: &str = "interface_flexibility";
        let flex = match flexibility {
            None => None,
            Some(FlexArg::Full(g)) => {
                let ro = g.readonly();
                let view = Flexibility::Full(stack(GAMMA, &ro)?);
                layout.check_flexibility(&view).map_err(convert::to_py)?;
                Some(FlexArray::Full(g.clone().unbind()))
            }
            Some(FlexArg::Diagonal(g)) => {
                let ro = g.readonly();
                let view = Flexibility::Diagonal(stack_diag(GAMMA, &ro)?);
                layout.check_flexibility(&view).map_err(convert::to_py)?;
                Some(FlexArray::Diagonal(g.clone().unbind()))
            }
        };
        Ok(Self {
            layout,
            blocks: blocks.into_iter().map(Bound::unbind).collect(),
            flex,
        })
    }

    /// Number of DoFs `n` of `Y = blockdiag(…)`.
    #[getter]
    fn n_dofs(&self) -> usize {
        self.layout.n_dofs()
    }
    /// Number of interface constraints `m` (rows of `Bu`).
    #[getter]
    fn n_constraints(&self) -> usize {
        self.layout.n_constraints()
    }
    #[getter]
    fn n_lines(&self) -> usize {
        self.layout.n_lines()
    }
    #[getter]
    fn n_blocks(&self) -> usize {
        self.layout.n_blocks()
    }
    /// Whether `Bu`, `Bf` are applied as gathers (sparse rows) rather than products.
    #[getter]
    fn uses_gathers(&self) -> bool {
        self.layout.uses_gathers()
    }

    fn __repr__(&self) -> String {
        format!(
            "CouplingProblem({} blocks, {} DoFs, {} constraints, {} lines, {})",
            self.layout.n_blocks(),
            self.layout.n_dofs(),
            self.layout.n_constraints(),
            self.layout.n_lines(),
            if self.layout.uses_gathers() {
                "gathers"
            } else {
                "dense B"
            }
        )
    }

    /// The coupled FRF `Y_C[rows, cols]` `(n_lines, p, q)` and, with
    /// `return_info`, the per-line report.
    #[pyo3(signature = (rows, cols, options, return_info=false))]
    fn couple<'py>(
        &self,
        py: Python<'py>,
        rows: Vec<usize>,
        cols: Vec<usize>,
        options: Options,
        return_info: bool,
    ) -> PyResult<Solved<'py>> {
        self.with_coupling(py, &rows, &cols, |cp| {
            let (p, q) = cp.out_shape();
            let (opts, threads) = (options.solve, options.threads);
            convert::solved(py, [cp.n_lines(), p, q], return_info, |buf| {
                cp.run(&opts, buf, return_info, threads)
            })
        })
    }

    /// The gathered kernel blocks `(Cc, x, y, direct)`: `(nf, m, m)`,
    /// `(nf, p, m)`, `(nf, m, q)`, `(nf, p, q)`, with `Y_C = direct − x Cc⁺ y`.
    #[pyo3(signature = (rows, cols, threads))]
    fn blocks<'py>(
        &self,
        py: Python<'py>,
        rows: Vec<usize>,
        cols: Vec<usize>,
        threads: usize,
    ) -> PyResult<Quad<'py>> {
        self.with_coupling(py, &rows, &cols, |cp| {
            let (nf, m) = (cp.n_lines(), cp.n_constraints());
            let (p, q) = cp.out_shape();
            let c = convert::zeros::<c64, numpy::Ix3>(py, &[nf, m, m])?;
            let x = convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, m])?;
            let y = convert::zeros::<c64, numpy::Ix3>(py, &[nf, m, q])?;
            let d = convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, q])?;
            {
                let (mut cw, mut xw, mut yw, mut dw) =
                    (c.readwrite(), x.readwrite(), y.readwrite(), d.readwrite());
                let (cb, xb, yb, db) = (
                    cw.as_slice_mut()?,
                    xw.as_slice_mut()?,
                    yw.as_slice_mut()?,
                    dw.as_slice_mut()?,
                );
                run_detached(py, || cp.blocks(cb, xb, yb, db, threads))?;
            }
            Ok((c, x, y, d))
        })
    }

    /// `(Y_C, a, b)`: the coupled FRF `Y[rows, cols] − a y` and its adjoint
    /// factors `a = x Cc⁻¹` `(nf, p, m)`, `b = Cc⁻¹ y` `(nf, m, q)` from one
    /// factorisation per line, the blocks read in place (an invertible
    /// interface matrix is required).
    #[pyo3(signature = (rows, cols, options))]
    fn adjoints<'py>(
        &self,
        py: Python<'py>,
        rows: Vec<usize>,
        cols: Vec<usize>,
        options: Options,
    ) -> PyResult<Triple<'py>> {
        self.with_coupling(py, &rows, &cols, |cp| {
            let (nf, m) = (cp.n_lines(), cp.n_constraints());
            let (p, q) = cp.out_shape();
            let yc = convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, q])?;
            let a = convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, m])?;
            let b = convert::zeros::<c64, numpy::Ix3>(py, &[nf, m, q])?;
            {
                let (mut yw, mut aw, mut bw) = (yc.readwrite(), a.readwrite(), b.readwrite());
                let (yb, ab, bb) = (yw.as_slice_mut()?, aw.as_slice_mut()?, bw.as_slice_mut()?);
                run_detached(py, || {
                    cp.adjoints(&options.solve, yb, ab, bb, options.threads)
                })?;
            }
            Ok((yc, a, b))
        })
    }

    /// Every variant's coupled FRF `Y[rows, cols] − x (Cc + Γ_v)⁺ y` `(P, nf,
    /// p, q)`, the blocks read in place line by line (`Cc` with this
    /// problem's own `Γ`; `flex_diag` / `flex_full` as `_core.sweep`).
    #[pyo3(signature = (rows, cols, flex_diag, flex_full, full_per_line, options))]
    #[allow(clippy::too_many_arguments)]
    fn sweep<'py>(
        &self,
        py: Python<'py>,
        rows: Vec<usize>,
        cols: Vec<usize>,
        flex_diag: Option<PyReadonlyArray3<'py, c64>>,
        flex_full: Option<PyReadonlyArray3<'py, c64>>,
        full_per_line: bool,
        options: Options,
    ) -> PyResult<Bound<'py, PyArray4<c64>>> {
        self.with_coupling(py, &rows, &cols, |cp| {
            crate::sweep::run_sweep(py, cp, flex_diag, flex_full, full_per_line, options)
        })
    }

    /// Monte Carlo statistics of `Y[rows, cols]` coupled under the FRF
    /// errors of `parts` (as `_core.monte_carlo`), the blocks read in place
    /// line by line: `(mean, std, magnitude_std, percentiles, samples)`.
    #[pyo3(signature = (rows, cols, parts, n, seed, common_random_numbers, levels, keep_samples, options))]
    #[allow(clippy::too_many_arguments)]
    fn monte_carlo<'py>(
        &self,
        py: Python<'py>,
        rows: Vec<usize>,
        cols: Vec<usize>,
        parts: Vec<crate::sweep::UncertainArgs<'py>>,
        n: usize,
        seed: u64,
        common_random_numbers: bool,
        levels: Vec<f64>,
        keep_samples: bool,
        options: Options,
    ) -> PyResult<Bound<'py, PyTuple>> {
        self.with_coupling(py, &rows, &cols, |cp| {
            let sampling = crate::sweep::Sampling {
                parts,
                n,
                seed,
                common_random_numbers,
                levels,
                keep_samples,
            };
            crate::sweep::run_monte_carlo(py, cp, sampling, options)
        })
    }

    /// Interface forces per unit input `λ = Cc⁺ (Bu Y)[:, cols]` `(nf, m, q)`
    /// (eqs. 4.7–4.11); with `rows`, also `x = (Y Bfᵀ)[rows, :]` and
    /// `Y[rows, cols]` (`Y_C = Y[rows, cols] − x λ`, the path terms); with
    /// `return_info` the per-line report. Returns `(λ, x, direct, info)`,
    /// None for what was not asked.
    #[pyo3(signature = (cols, options, rows=None, return_info=false))]
    fn forces<'py>(
        &self,
        py: Python<'py>,
        cols: Vec<usize>,
        options: Options,
        rows: Option<Vec<usize>>,
        return_info: bool,
    ) -> PyResult<Forces<'py>> {
        let with_terms = rows.is_some();
        let rows = rows.unwrap_or_default();
        if with_terms && rows.is_empty() {
            return Err(PyValueError::new_err("rows is empty"));
        }
        self.with_coupling(py, &rows, &cols, |cp| {
            let (nf, m) = (cp.n_lines(), cp.n_constraints());
            let (p, q) = cp.out_shape();
            let lam = convert::zeros::<c64, numpy::Ix3>(py, &[nf, m, q])?;
            let terms = if with_terms {
                Some((
                    convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, m])?,
                    convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, q])?,
                ))
            } else {
                None
            };
            let info = {
                let mut lw = lam.readwrite();
                let lb = lw.as_slice_mut()?;
                match &terms {
                    Some((x, d)) => {
                        let (mut xw, mut dw) = (x.readwrite(), d.readwrite());
                        let (xb, db) = (xw.as_slice_mut()?, dw.as_slice_mut()?);
                        run_detached(py, || {
                            cp.forces(
                                &options.solve,
                                lb,
                                Some((xb, db)),
                                return_info,
                                options.threads,
                            )
                        })?
                    }
                    None => run_detached(py, || {
                        cp.forces(&options.solve, lb, None, return_info, options.threads)
                    })?,
                }
            };
            let info = if return_info {
                Some(info_tuple(py, info)?)
            } else {
                None
            };
            let (x, d) = match terms {
                Some((x, d)) => (Some(x), Some(d)),
                None => (None, None),
            };
            Ok((lam, x, d, info))
        })
    }

    /// Singular values `(n_lines, m)` of the interface matrix `Bu Y Bfᵀ + Γ`.
    #[pyo3(signature = (threads))]
    fn interface_singular_values<'py>(
        &self,
        py: Python<'py>,
        threads: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.with_coupling(py, &[], &[], |cp| {
            let (nf, m) = (cp.n_lines(), cp.n_constraints());
            let sv = run_detached(py, || cp.interface_singular_values(threads))?;
            numpy::PyArray1::from_vec(py, sv).reshape([nf, m])
        })
    }
}

/// Whether a dense `(m, n)` operator would be applied as gathers.
#[pyfunction]
pub fn uses_gathers(b: PyReadonlyArray2<'_, c64>) -> PyResult<bool> {
    Ok(convert::constraint("B", &convert::Operator::Dense(b))?.is_sparse())
}
