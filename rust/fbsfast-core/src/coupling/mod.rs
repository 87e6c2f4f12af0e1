//! LM-FBS coupling, restricted to the requested blocks (eqs. 4.1–4.6).
//!
//! The dual assembly of substructures with admittances `Y = blockdiag(Y_A,
//! Y_B, …)`, compatibility `Bu` and equilibrium `Bf` (m × n) is
//!
//! ```text
//! Y_C = Y − Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y
//! ```
//!
//! with `Γ` the interface flexibility: `K⁻¹` of the connectors in eq. 4.1,
//! zero for a rigid interface. For two substructures and Boolean `B` this is
//! eq. 4.1: `Bu Y Bfᵀ + Γ = H_A[ca,ca] + H_B[cb,cb] + K⁻¹ = Cc`, and every
//! block of eqs. 4.2–4.6 is `Y[R,Q] − x · Cc⁺ · y` (eq. 4.12) with
//! `x = (Y Bfᵀ)[R, :]` and `y = (Bu Y)[:, Q]`. Decoupling is the same
//! expression with a negated admittance block: the [`Layout`] carries the
//! sign of each block, so a negated FRF is never copied.
//!
//! Two levels:
//!
//! - a [`Layout`] is built once per assembly: where each global DoF lives
//!   (block, stack row, stack column), the signs, and `Bu`/`Bf` as per-block
//!   gathers. It owns everything and borrows no array;
//! - a [`Coupling`] borrows a layout and the arrays of one call, for the
//!   requested rows `R` and columns `Q`, and computes.
//!
//! Only the requested rows and columns are computed, and the block diagonal
//! is never formed: `Y` is a list of per-substructure stacks read in place.
//! For signed Boolean (sparse-row) `B`, `Cc`, `x` and `y` are gathers with
//! signs; a dense `B` is applied with matrix products.

mod dense;

use crate::constraint::Constraint;
use crate::error::{FbsError, Position, Result};
use crate::factor::{Factorizer, LineInfo, SolveOptions};
use crate::info::Info;
use crate::parallel::for_each_line;
use crate::scaling::Pow2;
use crate::stack::{all_finite_slice, row_major, row_major_mut, LinesMut, StackRef, StridedRow};
use crate::workspace;
use dense::{DenseOperators, DensePlan, DenseWork};
use faer::linalg::matmul::matmul;
#[cfg(test)]
use faer::MatRef;
use faer::{c64, Accum, Mat, MatMut, Par};

const ZERO: c64 = c64::new(0.0, 0.0);
const ONE: c64 = c64::new(1.0, 0.0);

/// No row / column for this DoF.
const NONE: u32 = u32::MAX;

/// One substructure of a [`Layout`]: the shape of its stack and where each
/// of its DoFs is in it.
///
/// DoF `l` of the block is row `rows[l]` and column `cols[l]` of its stack,
/// or has no row (no measured output) / no column (no excitation) there. A
/// square admittance maps DoF `l` to row and column `l`; a measured FRF with
/// different output and input sets maps each DoF to where it is.
#[derive(Clone, Debug)]
pub struct BlockSpec {
    /// How error messages call the block (e.g. `"Y[1]"`, a substructure name).
    pub name: String,
    /// `(n_lines, rows, cols)` of its stack.
    pub shape: [usize; 3],
    pub rows: Vec<Option<usize>>,
    pub cols: Vec<Option<usize>>,
    /// The block enters as `−Y` (the residual substructure of a decoupling).
    pub negated: bool,
}

impl BlockSpec {
    /// A square admittance `(n_lines, n, n)`: DoF `l` is row and column `l`.
    pub fn square(name: impl Into<String>, shape: [usize; 3]) -> Self {
        let maps: Vec<Option<usize>> = (0..shape[1]).map(Some).collect();
        Self {
            name: name.into(),
            shape,
            rows: maps.clone(),
            cols: maps,
            negated: false,
        }
    }
}

/// Stacks with their [`BlockSpec`]s: the `Y = blockdiag(Y_0, Y_1, …)` of one
/// call (a convenience for building a [`Layout`] from arrays at hand).
pub struct BlockDiag<'a> {
    stacks: Vec<StackRef<'a>>,
    specs: Vec<BlockSpec>,
}

impl<'a> BlockDiag<'a> {
    /// Square admittances; `names[b]` is how error messages call block `b`.
    pub fn new(blocks: Vec<StackRef<'a>>, names: Vec<String>) -> Result<Self> {
        for (y, name) in blocks.iter().zip(&names) {
            let [l, r, c] = y.shape();
            if r != c {
                return Err(FbsError::shape(
                    name,
                    format!("admittance must be square per line, got ({l}, {r}, {c})"),
                ));
            }
        }
        let specs = blocks
            .iter()
            .zip(names)
            .map(|(y, n)| BlockSpec::square(n, y.shape()))
            .collect();
        Ok(Self {
            stacks: blocks,
            specs,
        })
    }

    /// Rectangular FRF stacks whose DoFs map to rows (`rows[b][l]`) and
    /// columns (`cols[b][l]`); `None` where the DoF has no row or column.
    pub fn with_maps(
        blocks: Vec<StackRef<'a>>,
        names: Vec<String>,
        rows: Vec<Vec<Option<usize>>>,
        cols: Vec<Vec<Option<usize>>>,
    ) -> Result<Self> {
        if names.len() != blocks.len() || rows.len() != blocks.len() || cols.len() != blocks.len() {
            return Err(FbsError::shape(
                "Y",
                "names, row maps and column maps must be given for every block",
            ));
        }
        let specs = blocks
            .iter()
            .zip(names)
            .zip(rows.into_iter().zip(cols))
            .map(|((y, name), (rows, cols))| BlockSpec {
                name,
                shape: y.shape(),
                rows,
                cols,
                negated: false,
            })
            .collect();
        Ok(Self {
            stacks: blocks,
            specs,
        })
    }

    pub fn specs(&self) -> &[BlockSpec] {
        &self.specs
    }
    pub fn stacks(&self) -> &[StackRef<'a>] {
        &self.stacks
    }
}

/// The interface flexibility `Γ` added to `Bu Y Bfᵀ` (eq. 4.1's `K⁻¹`).
#[derive(Clone, Copy)]
pub enum Flexibility<'a> {
    /// Rigid coupling.
    None,
    /// A full `(n_lines, m, m)` matrix per line.
    Full(StackRef<'a>),
    /// One value per constraint and line, as an `(n_lines, 1, m)` stack.
    Diagonal(StackRef<'a>),
}

/// Selected DoFs of one block: `(position in the selection, local index)`.
type Picked = Vec<(usize, usize)>;

/// A run of DoFs consecutive both in the destination (`pos`, a selection
/// position or a constraint) and in the block (`local`), with one weight.
#[derive(Clone, Copy, Debug)]
struct Run {
    pos: usize,
    local: usize,
    len: usize,
    weight: c64,
}

/// Constraint entries of one block: `(constraint, local DoF, weight)`.
type Entries = Vec<(usize, usize, c64)>;

/// The layout of a coupling problem, built once and reused by every call:
/// the blocks' DoF maps and signs, and `Bu`, `Bf` as per-block gathers (or
/// the dense operators). Owns everything; the arrays come with each call.
pub struct Layout {
    specs: Vec<BlockSpec>,
    /// `+1`, or `−1` for a negated block.
    signs: Vec<c64>,
    offsets: Vec<usize>,
    row_maps: Vec<Vec<u32>>,
    col_maps: Vec<Vec<u32>>,
    /// For every global DoF: (block, DoF within the block).
    owner: Vec<(u32, u32)>,
    n_lines: usize,
    bu: Constraint,
    bf: Constraint,
    /// Sparse path: `Bu`'s entries per block (stack rows), weights times the sign.
    bu_by_block: Vec<Entries>,
    /// Sparse path: `Bf`'s entries per block as runs (stack columns):
    /// consecutive constraints on consecutive DoFs with one weight (a
    /// Boolean interface is one run).
    bf_runs: Vec<Vec<Run>>,
    /// Per block, the spans of local columns its `Bf` runs read (prefetched).
    bf_spans: Vec<Vec<(usize, usize)>>,
    /// Per block whose `Bf` is one run over every constraint (a Boolean
    /// interface): its first local column and the run's weight times the
    /// block's sign. Rows of `x` from such a block are a view of `Y`.
    bf_whole: Vec<Option<(usize, c64)>>,
    /// Sparse path: the first block with `Bu` entries, where it writes every
    /// row of `Cc` once and its `Bf` is whole (a Boolean interface): its
    /// rows are written into `Cc`, not added to zeros.
    cc_first: Option<usize>,
    /// Dense path (either operator dense): the operators per block.
    dense: Option<DenseOperators>,
}

impl Layout {
    /// Check the blocks' maps and the operators (`Bf` defaults to `Bu`).
    pub fn new(specs: Vec<BlockSpec>, bu: Constraint, bf: Option<Constraint>) -> Result<Self> {
        if specs.is_empty() {
            return Err(FbsError::shape("Y", "no substructure given"));
        }
        let nf = specs[0].shape[0];
        if nf == 0 {
            return Err(FbsError::shape("Y", "has no frequency lines"));
        }
        let mut offsets = vec![0];
        let mut owner = Vec::new();
        let (mut row_maps, mut col_maps) = (Vec::new(), Vec::new());
        for (b, spec) in specs.iter().enumerate() {
            let [l, r, c] = spec.shape;
            let name = &spec.name;
            if l != nf {
                return Err(FbsError::shape(
                    name,
                    format!(
                        "has {l} lines but {} has {nf}: all substructures need the same frequency lines",
                        specs[0].name
                    ),
                ));
            }
            let n = spec.rows.len();
            if n == 0 || r == 0 || c == 0 {
                return Err(FbsError::shape(name, "has no DoFs"));
            }
            if spec.cols.len() != n {
                return Err(FbsError::shape(
                    name,
                    "row and column maps differ in length",
                ));
            }
            if r > NONE as usize || c > NONE as usize || n > NONE as usize {
                return Err(FbsError::shape(name, "has too many rows or columns"));
            }
            let check = |m: &[Option<usize>], len: usize, what: &str| -> Result<Vec<u32>> {
                m.iter()
                    .map(|x| match *x {
                        None => Ok(NONE),
                        Some(i) if i < len => Ok(i as u32),
                        Some(i) => Err(FbsError::shape(
                            name,
                            format!("{what} map points at {what} {i} of {len}"),
                        )),
                    })
                    .collect()
            };
            row_maps.push(check(&spec.rows, r, "row")?);
            col_maps.push(check(&spec.cols, c, "column")?);
            owner.extend((0..n).map(|i| (b as u32, i as u32)));
            offsets.push(offsets[b] + n);
        }
        let n = offsets[specs.len()];
        let bf = bf.unwrap_or_else(|| bu.clone());
        let m = bu.nrows();
        // the one home of these checks (the Python layer only converts types)
        for (name, op) in [("Bu", &bu), ("Bf", &bf)] {
            if op.nrows() == 0 {
                return Err(FbsError::invalid(
                    name,
                    "has no rows (no interface constraint)",
                ));
            }
            if op.ncols() != n {
                let w = op.ncols();
                return Err(FbsError::invalid(
                    name,
                    format!("has {w} columns but Y has {n} DoFs ({name} must be (m, {n}))"),
                ));
            }
        }
        if bf.nrows() != m {
            return Err(FbsError::invalid(
                "Bf",
                format!("has {} rows but Bu has {m}", bf.nrows()),
            ));
        }
        let signs = specs
            .iter()
            .map(|s| if s.negated { -ONE } else { ONE })
            .collect();
        let mut layout = Self {
            specs,
            signs,
            offsets,
            row_maps,
            col_maps,
            owner,
            n_lines: nf,
            bu,
            bf,
            bu_by_block: Vec::new(),
            bf_runs: Vec::new(),
            bf_spans: Vec::new(),
            bf_whole: Vec::new(),
            cc_first: None,
            dense: None,
        };
        // Both operators take the same path: dense if either is.
        if layout.bu.is_sparse() && layout.bf.is_sparse() {
            layout.bu_by_block = layout.entries_by_block(&layout.bu, "Bu", true)?;
            let bf_entries = layout.entries_by_block(&layout.bf, "Bf", false)?;
            layout.bf_runs = bf_entries.iter().map(|e| weighted_runs(e)).collect();
            layout.bf_spans = layout
                .bf_runs
                .iter()
                .map(|runs| prefetch_spans(runs))
                .collect();
            layout.bf_whole = (layout.bf_runs.iter().zip(&layout.signs))
                .map(|(runs, &sign)| match runs.as_slice() {
                    [r] if r.pos == 0 && r.len == m => Some((r.local, sign * r.weight)),
                    _ => None,
                })
                .collect();
            layout.cc_first = layout
                .bu_by_block
                .iter()
                .position(|e| !e.is_empty())
                .filter(|&b| {
                    let mut seen = vec![false; m];
                    let entries = &layout.bu_by_block[b];
                    layout.bf_whole[b].is_some()
                        && entries.len() == m
                        && entries
                            .iter()
                            .all(|&(j, _, _)| !std::mem::replace(&mut seen[j], true))
                });
        } else {
            layout.dense = Some(DenseOperators::new(&layout)?);
        }
        Ok(layout)
    }

    /// A sparse operator's entries per block, as `(constraint, stack row or
    /// column, weight)`; `Bu`'s weights carry the block's sign (every product
    /// with `Y_b` passes through one `Bu_b` or one `x` gather, never both).
    fn entries_by_block(&self, op: &Constraint, name: &str, as_row: bool) -> Result<Vec<Entries>> {
        let mut by: Vec<Entries> = vec![Vec::new(); self.specs.len()];
        if let Constraint::Sparse { rows, .. } = op {
            for (j, row) in rows.iter().enumerate() {
                for e in row {
                    let (blk, l) = if as_row {
                        self.row_of(e.dof, name)?
                    } else {
                        self.col_of(e.dof, name)?
                    };
                    let w = if as_row {
                        e.weight * self.signs[blk]
                    } else {
                        e.weight
                    };
                    by[blk].push((j, l, w));
                }
            }
        }
        Ok(by)
    }

    pub fn n_dofs(&self) -> usize {
        *self.offsets.last().unwrap()
    }
    pub fn n_lines(&self) -> usize {
        self.n_lines
    }
    pub fn n_constraints(&self) -> usize {
        self.bu.nrows()
    }
    pub fn n_blocks(&self) -> usize {
        self.specs.len()
    }
    pub fn specs(&self) -> &[BlockSpec] {
        &self.specs
    }
    pub fn uses_gathers(&self) -> bool {
        self.dense.is_none()
    }

    #[inline(always)]
    fn owner(&self, g: usize) -> (usize, usize) {
        let (b, l) = self.owner[g];
        (b as usize, l as usize)
    }

    /// `(block, stack row)` of global DoF `g`, or an error naming `what`.
    fn row_of(&self, g: usize, what: &str) -> Result<(usize, usize)> {
        let (b, l) = self.owner(g);
        match self.row_maps[b][l] {
            NONE => Err(FbsError::shape(
                what,
                format!(
                    "DoF {g} (DoF {l} of {}) is not an output of its FRF",
                    self.specs[b].name
                ),
            )),
            r => Ok((b, r as usize)),
        }
    }

    /// `(block, stack column)` of global DoF `g`, or an error naming `what`.
    fn col_of(&self, g: usize, what: &str) -> Result<(usize, usize)> {
        let (b, l) = self.owner(g);
        match self.col_maps[b][l] {
            NONE => Err(FbsError::shape(
                what,
                format!(
                    "DoF {g} (DoF {l} of {}) is not an input of its FRF",
                    self.specs[b].name
                ),
            )),
            c => Ok((b, c as usize)),
        }
    }

    /// Check a flexibility against the layout: `(n_lines, m, m)` or `(n_lines, 1, m)`.
    pub fn check_flexibility(&self, flex: &Flexibility<'_>) -> Result<()> {
        let (nf, m) = (self.n_lines, self.n_constraints());
        match flex {
            Flexibility::None => Ok(()),
            Flexibility::Full(s) if s.shape() == [nf, m, m] => Ok(()),
            Flexibility::Diagonal(s) if s.shape() == [nf, 1, m] => Ok(()),
            Flexibility::Full(s) => {
                let [a, b, c] = s.shape();
                Err(FbsError::shape(
                    "interface_flexibility",
                    format!("has shape ({a}, {b}, {c}), expected ({nf}, {m}, {m}) or ({nf}, {m})"),
                ))
            }
            Flexibility::Diagonal(s) => {
                let [a, _, c] = s.shape();
                Err(FbsError::shape(
                    "interface_flexibility",
                    format!("has shape ({a}, {c}), expected ({nf}, {m}) or ({nf}, {m}, {m})"),
                ))
            }
        }
    }

    /// Check the arrays of a call against the layout.
    pub fn check_stacks(&self, ys: &[StackRef<'_>]) -> Result<()> {
        if ys.len() != self.specs.len() {
            return Err(FbsError::shape(
                "Y",
                format!(
                    "{} arrays given for {} substructures",
                    ys.len(),
                    self.specs.len()
                ),
            ));
        }
        for (y, spec) in ys.iter().zip(&self.specs) {
            if y.shape() != spec.shape {
                let ([a, b, c], [d, e, f]) = (y.shape(), spec.shape);
                return Err(FbsError::shape(
                    &spec.name,
                    format!(
                        "has shape ({a}, {b}, {c}) but the layout was built for ({d}, {e}, {f})"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The coupling of the arrays `ys` (one per block, in the layout's order)
    /// for global DoFs `rows` (outputs) and `cols` (inputs).
    pub fn coupling<'a>(
        &'a self,
        ys: &[StackRef<'a>],
        flex: Flexibility<'a>,
        rows: &[usize],
        cols: &[usize],
    ) -> Result<Coupling<'a>> {
        self.check_stacks(ys)?;
        self.check_flexibility(&flex)?;
        let n = self.n_dofs();
        for (name, sel) in [("rows", rows), ("cols", cols)] {
            if let Some(&bad) = sel.iter().find(|&&g| g >= n) {
                return Err(FbsError::shape(
                    name,
                    format!("index {bad} is out of range for {n} DoFs"),
                ));
            }
        }
        let nb = self.specs.len();
        // Everything below indexes the stacks: DoFs are mapped to their
        // rows (outputs: R, supp(Bu)) and columns (inputs: Q, supp(Bf)) once.
        let row_owner: Vec<(usize, usize)> = rows
            .iter()
            .map(|&g| self.row_of(g, "rows"))
            .collect::<Result<_>>()?;
        let col_owner: Vec<(usize, usize)> = cols
            .iter()
            .map(|&g| self.col_of(g, "cols"))
            .collect::<Result<_>>()?;
        let group = |owners: &[(usize, usize)]| {
            let mut by: Vec<Picked> = vec![Vec::new(); nb];
            for (pos, &(b, l)) in owners.iter().enumerate() {
                by[b].push((pos, l));
            }
            by
        };
        let rows_by_block = group(&row_owner);
        let x_view = x_views(&row_owner, &self.bf_whole);
        let col_runs = group(&col_owner)
            .iter()
            .map(|picked| runs(picked))
            .collect();
        let dense = match &self.dense {
            Some(ops) => Some(DensePlan::new(ops, self, rows, cols)?),
            None => None,
        };
        Ok(Coupling {
            layout: self,
            ys: ys.to_vec(),
            flex,
            p: rows.len(),
            q: cols.len(),
            rows_by_block,
            row_owner,
            x_view,
            col_runs,
            rows: rows.to_vec(),
            cols: cols.to_vec(),
            dense,
        })
    }
}

/// A coupling problem of one call: a [`Layout`], the arrays, the selection.
pub struct Coupling<'a> {
    layout: &'a Layout,
    ys: Vec<StackRef<'a>>,
    flex: Flexibility<'a>,
    p: usize,
    q: usize,
    rows: Vec<usize>,
    cols: Vec<usize>,
    // Index lists, per block, so that each needed row of Y is read once.
    rows_by_block: Vec<Picked>,
    row_owner: Vec<(usize, usize)>,
    /// Per output row, how many rows from it on are a view of one block's
    /// `Y` (see [`x_views`]); 0 where `x` must be gathered.
    x_view: Vec<usize>,
    col_runs: Vec<Vec<Run>>,
    dense: Option<DensePlan>,
}

impl<'a> Coupling<'a> {
    pub fn n_lines(&self) -> usize {
        self.layout.n_lines
    }
    pub fn n_constraints(&self) -> usize {
        self.layout.n_constraints()
    }
    /// `(p, q)`: the shape of each output line.
    pub fn out_shape(&self) -> (usize, usize) {
        (self.p, self.q)
    }
    pub fn uses_gathers(&self) -> bool {
        self.dense.is_none()
    }

    fn check_selection(&self) -> Result<()> {
        if self.p == 0 {
            return Err(FbsError::shape("rows", "is empty"));
        }
        if self.q == 0 {
            return Err(FbsError::shape("cols", "is empty"));
        }
        Ok(())
    }

    /// A task's workspace: the factorizer for `rhs` right-hand sides and the
    /// gathered blocks, `x` whole or (sparse path) `x_rows` of it, a tile.
    fn work(
        &self,
        opts: SolveOptions,
        rhs: usize,
        x_rows: usize,
        tiled: bool,
        w: (usize, usize),
    ) -> Result<Work> {
        let m = self.n_constraints();
        // the dense path computes x whole
        let x_rows = if self.dense.is_some() { self.p } else { x_rows };
        let sizes = [m, m * m, x_rows * m, m * self.q];
        if sizes.iter().any(|&s| s > isize::MAX as usize / 16) {
            return Err(FbsError::Memory {
                what: "the coupling workspace".into(),
                bytes: usize::MAX,
            });
        }
        Ok(Work {
            f: Factorizer::new(m, m, rhs, opts)?,
            b: Bufs {
                c: workspace::cvec(m * m)?,
                x: workspace::cvec(x_rows * m)?,
                tiled_x: self.dense.is_none() && (tiled || x_rows < self.p),
                // (a few hundred kB at most: more would stall on the queue of
                // outstanding misses and push the factors out of cache; narrow
                // rows are gathered instead, each a few rows after its prefetch)
                prefetch_x: tiled
                    && x_rows > 0
                    && self.views_x()
                    && self.p * m * 16 <= PREFETCH_X_BYTES,
                yy: workspace::cvec(m * self.q)?,
                w: workspace::mat(w.0, w.1)?,
                dense: self.dense.as_ref().map(|d| d.work(m)).transpose()?,
            },
        })
    }

    /// Couple every line into `out` (`(n_lines, p, q)`, C-contiguous).
    pub fn run(
        &self,
        opts: &SolveOptions,
        out: &mut [c64],
        with_sv: bool,
        threads: usize,
    ) -> Result<Info> {
        opts.truncation.validate()?;
        self.check_selection()?;
        let nf = self.n_lines();
        let (p, q) = self.out_shape();
        let m = self.n_constraints();
        if out.len() != nf * p * q {
            return Err(FbsError::shape(
                "out",
                "output buffer does not match (n_lines, p, q)",
            ));
        }
        let mut info = Info::new(nf, m, with_sv)?;
        let right = q <= p;
        // Right-hand kernels need x only row tile by row tile (after the
        // solve): gathered per tile in `assemble`, never in full.
        let tiled = right && self.dense.is_none();
        let x_rows = if tiled { tile_rows(q + m).min(p) } else { p };
        let opts = SolveOptions {
            singular_values: with_sv,
            ..*opts
        };
        {
            let out_lines = LinesMut::new(out, nf);
            let info_lines = info.writer();
            let init = || {
                if right {
                    self.work(opts, q, x_rows, tiled, (m, q))
                } else {
                    self.work(opts, p, x_rows, false, (p, m))
                }
            };
            for_each_line(nf, threads, init, |wk, line| {
                // SAFETY: the driver hands out each line once.
                let dst = unsafe { out_lines.line(line) };
                let li = self.couple_line(wk, line, dst, right)?;
                unsafe { info_lines.put(line, li, &wk.f) };
                Ok(())
            })?;
        }
        Ok(info)
    }

    /// Gather line `line`'s `Cc + Γ`, `x` (unless tiled) and `y`; an error
    /// names the first non-finite input value they read.
    fn gather(&self, wk: &mut Bufs, line: usize) -> Result<()> {
        let m = self.n_constraints();
        let x_finite = match (&self.dense, &mut wk.dense) {
            (Some(plan), Some(dw)) => {
                plan.gather(
                    &self.ys,
                    &self.layout.signs,
                    line,
                    dw,
                    row_major_mut(&mut wk.c, m, m),
                    Some((&mut wk.x, &mut wk.yy)),
                );
                all_finite_slice(&wk.x)
            }
            // (a tiled x is checked through the result, like Y[R,Q])
            _ => self.gather_sparse(wk, line),
        };
        self.add_flexibility(row_major_mut(&mut wk.c, m, m), line);
        if x_finite && all_finite_slice(&wk.c) && all_finite_slice(&wk.yy) {
            Ok(())
        } else {
            Err(self.locate_non_finite(line))
        }
    }

    fn couple_line(
        &self,
        wk: &mut Work,
        line: usize,
        dst: &mut [c64],
        right: bool,
    ) -> Result<LineInfo> {
        let (m, p, q) = (self.n_constraints(), self.p, self.q);
        let Work { f, b } = wk;
        self.gather(b, line)?;
        // the closure rewrites w and the tiles; Cc stays as gathered
        let c = std::mem::take(&mut b.c);
        let cm = row_major(&c, m, m);
        let li = f.factor(cm, line).and_then(|li| {
            f.apply_or_refactor(li, cm, line, "the coupled FRF", |f| {
                if right {
                    f.solve_right(row_major(&b.yy, m, q), b.w.as_mut());
                } else {
                    f.solve_left(row_major(&b.x, p, m), b.w.as_mut());
                }
                if self.assemble(b, line, dst, right) {
                    return Ok(true);
                }
                // Y[R,Q] is checked through the result: a NaN there reaches it.
                match self.locate_non_finite(line) {
                    e @ FbsError::NonFinite { .. } => Err(e),
                    _ => Ok(false),
                }
            })
        });
        b.c = c;
        li
    }

    /// `out = Y[R,Q] − x W` (right) or `Y[R,Q] − W y` (left), by row tiles
    /// small enough that the copy, the product and the finite check of a
    /// tile happen in cache: the output is written to memory once.
    /// Returns whether every value is finite.
    fn assemble(&self, wk: &mut Bufs, line: usize, dst: &mut [c64], right: bool) -> bool {
        let (p, q) = self.out_shape();
        let m = self.n_constraints();
        // a tile's x rows share the cache with its output rows
        let tile = tile_rows(if wk.tiled_x { q + m } else { q });
        let mut r0 = 0;
        while r0 < p {
            let mut r1 = (r0 + tile).min(p);
            let (b, lr) = self.row_owner[r0];
            let view = self.x_view[r0];
            let in_place =
                right && wk.tiled_x && self.views_x() && (view >= r1 - r0 || view >= MIN_VIEW_ROWS);
            if in_place {
                r1 = r1.min(r0 + view);
            }
            let d = &mut dst[r0 * q..r1 * q];
            if in_place {
                // x's rows of this tile are a block of Y: a view, no copy;
                // and Y[R,Q] = 0 when no input lies in that block
                let (l0, a) = self.layout.bf_whole[b].expect("x_view implies bf_whole");
                let x = self.ys[b].line(line).submatrix(lr, l0, r1 - r0, m);
                let acc = if self.col_runs[b].is_empty() {
                    Accum::Replace
                } else {
                    self.gather_direct_rows(line, r0, r1, d);
                    Accum::Add
                };
                matmul(
                    row_major_mut(d, r1 - r0, q),
                    acc,
                    x,
                    wk.w.as_ref(),
                    -a,
                    Par::Seq,
                );
                if !all_finite_slice(d) {
                    return false;
                }
                r0 = r1;
                continue;
            }
            self.gather_direct_rows(line, r0, r1, d);
            let out = row_major_mut(d, r1 - r0, q);
            if right {
                let x = if wk.tiled_x {
                    // x's rows of this tile, (Y Bfᵀ)[r0..r1, :], straight into cache
                    let xt = &mut wk.x[..(r1 - r0) * m];
                    self.gather_x_rows(line, r0, r1, xt);
                    row_major(xt, r1 - r0, m)
                } else {
                    row_major(&wk.x, p, m).subrows(r0, r1 - r0)
                };
                matmul(out, Accum::Add, x, wk.w.as_ref(), -ONE, Par::Seq);
            } else {
                matmul(
                    out,
                    Accum::Add,
                    wk.w.as_ref().subrows(r0, r1 - r0),
                    row_major(&wk.yy, m, q),
                    -ONE,
                    Par::Seq,
                );
            }
            if !all_finite_slice(d) {
                return false;
            }
            r0 = r1;
        }
        true
    }

    /// Whether rows of `x` that are a block of `Y` are multiplied in place
    /// (wide enough: [`MIN_VIEW_WIDTH`]) rather than gathered into the tile.
    fn views_x(&self) -> bool {
        self.n_constraints() >= MIN_VIEW_WIDTH
    }

    /// Rows `r0..r1` of `x = (Y Bfᵀ)[R,:]` into `xt` (sparse path), each
    /// row prefetched a few rows ahead.
    fn gather_x_rows(&self, line: usize, r0: usize, r1: usize, xt: &mut [c64]) {
        let m = self.n_constraints();
        let ahead = |r: usize| {
            if let Some(&(b, lr)) = self.row_owner.get(r) {
                prefetch_span(
                    self.ys[b].row(line, lr),
                    &self.layout.bf_spans[b],
                    Cache::L1,
                );
            }
        };
        (r0..r0 + PREFETCH_ROWS).for_each(ahead);
        for r in r0..r1 {
            ahead(r + PREFETCH_ROWS);
            let (b, lr) = self.row_owner[r];
            let d = &mut xt[(r - r0) * m..(r - r0 + 1) * m];
            self.x_row(self.ys[b].row(line, lr), b, d);
        }
    }

    /// One row of `x = (Y Bfᵀ)[R,:]` from the row `row` of block `b`:
    /// written at once where `Bf` is whole on that block (one pass over
    /// `d`), else zeroed and summed run by run.
    #[inline]
    fn x_row(&self, row: StridedRow<'_>, b: usize, d: &mut [c64]) {
        let lay = self.layout;
        if let Some((l0, a)) = lay.bf_whole[b] {
            scaled_copy(row, l0, d, a);
        } else {
            d.fill(ZERO);
            axpy_runs(row, &lay.bf_runs[b], d, lay.signs[b]);
        }
    }

    /// `x = (Y Bfᵀ)[R,:]`, `y = (Bu Y)[:,Q]` and `Cc = Bu Y Bfᵀ` by gathers:
    /// each needed row of Y is read once, in runs of consecutive DoFs.
    /// Returns whether every value of `x` is finite (checked row by row
    /// while it is in cache; `Cc` and `y` are checked by the caller).
    ///
    /// The rows are short pieces of long rows of `Y` (a 60-DoF interface of
    /// a 261-DoF block reads 960 of every 4176 bytes), each on its own page:
    /// the hardware prefetcher hardly starts on them, so the rows a few
    /// steps ahead are prefetched by hand.
    fn gather_sparse(&self, wk: &mut Bufs, line: usize) -> bool {
        let (m, q) = (self.n_constraints(), self.q);
        wk.yy.fill(ZERO);
        let lay = self.layout;
        if lay.cc_first.is_none() {
            wk.c.fill(ZERO);
        }
        let mut finite = true;
        for (b, yb) in self.ys.iter().enumerate() {
            let bf_runs = &lay.bf_runs[b];
            let bf_span = &lay.bf_spans[b];
            let bu = &lay.bu_by_block[b];
            for &(_, la, _) in bu.iter().take(PREFETCH_ROWS) {
                prefetch_span(yb.row(line, la), bf_span, Cache::L1);
            }
            for (k, &(j, la, wa)) in bu.iter().enumerate() {
                if let Some(&(_, next, _)) = bu.get(k + PREFETCH_ROWS) {
                    prefetch_span(yb.row(line, next), bf_span, Cache::L1);
                }
                let row = yb.row(line, la);
                axpy_runs(row, &self.col_runs[b], &mut wk.yy[j * q..(j + 1) * q], wa);
                let d = &mut wk.c[j * m..(j + 1) * m];
                match bf_runs.as_slice() {
                    // (wa holds the block's sign, the run's weight does not)
                    [r] if lay.cc_first == Some(b) => scaled_copy(row, r.local, d, wa * r.weight),
                    _ => axpy_runs(row, bf_runs, d, wa),
                }
            }
            if wk.tiled_x {
                if !wk.prefetch_x {
                    continue;
                }
                // x is read after the factorisation: ask for its rows now, into
                // L2, so that they arrive while the LU computes
                for &(_, lr) in &self.rows_by_block[b] {
                    prefetch_span(yb.row(line, lr), bf_span, Cache::L2);
                }
                continue;
            }
            if bf_runs.is_empty() {
                for &(r, _) in &self.rows_by_block[b] {
                    wk.x[r * m..(r + 1) * m].fill(ZERO);
                }
                continue;
            }
            let rows = &self.rows_by_block[b];
            for &(_, lr) in rows.iter().take(PREFETCH_ROWS) {
                prefetch_span(yb.row(line, lr), bf_span, Cache::L1);
            }
            for (k, &(r, lr)) in rows.iter().enumerate() {
                if let Some(&(_, next)) = rows.get(k + PREFETCH_ROWS) {
                    prefetch_span(yb.row(line, next), bf_span, Cache::L1);
                }
                let d = &mut wk.x[r * m..(r + 1) * m];
                self.x_row(yb.row(line, lr), b, d);
                finite &= all_finite_slice(d);
            }
        }
        finite
    }

    /// The gathered blocks of the kernel form, line by line: `Cc = Bu Y Bfᵀ + Γ`
    /// (m × m), `x = (Y Bfᵀ)[R,:]` (p × m), `y = (Bu Y)[:,Q]` (m × q) and
    /// `Y[R,Q]` (p × q), each `(n_lines, …)` row-major, so that
    /// `Y_C = Y[R,Q] − x Cc⁺ y` (eq. 4.12). Transfer path analysis and
    /// connector sweeps work on these.
    pub fn blocks(
        &self,
        c_out: &mut [c64],
        x_out: &mut [c64],
        y_out: &mut [c64],
        d_out: &mut [c64],
        threads: usize,
    ) -> Result<()> {
        self.check_selection()?;
        let nf = self.n_lines();
        let (p, q) = self.out_shape();
        let m = self.n_constraints();
        if c_out.len() != nf * m * m
            || x_out.len() != nf * p * m
            || y_out.len() != nf * m * q
            || d_out.len() != nf * p * q
        {
            return Err(FbsError::shape(
                "out",
                "block buffers do not match the problem",
            ));
        }
        let (cl, xl, yl, dl) = (
            LinesMut::new(c_out, nf),
            LinesMut::new(x_out, nf),
            LinesMut::new(y_out, nf),
            LinesMut::new(d_out, nf),
        );
        let init = || self.work(SolveOptions::default(), 1, p, false, (0, 0));
        for_each_line(nf, threads, init, |wk, line| {
            let b = &mut wk.b;
            self.gather(b, line)?;
            // SAFETY: the driver hands out each line once.
            let d = unsafe { dl.line(line) };
            self.gather_direct_rows(line, 0, p, d);
            if !all_finite_slice(d) {
                return Err(self.locate_non_finite(line));
            }
            unsafe {
                cl.line(line).copy_from_slice(&b.c);
                xl.line(line).copy_from_slice(&b.x);
                yl.line(line).copy_from_slice(&b.yy);
            }
            Ok(())
        })
    }

    /// The coupled FRF with its adjoint factors, from one factorisation per
    /// line and the blocks read in place: `Y_C = Y[R,Q] − a y` `(n_lines, p,
    /// q)`, `a = x Cc⁻¹` `(n_lines, p, m)` and `b = Cc⁻¹ y` `(n_lines, m,
    /// q)`, so that `∂Y_C = −a ∂Cc b` (what first-order uncertainty
    /// propagation and sensitivities need; the blocks are never gathered into
    /// memory). The interface matrix must be invertible: a truncated
    /// pseudo-inverse has no such derivative, and a line that needs one is an
    /// [`FbsError::Singular`] — the rule of [`crate::sweep::adjoints`] on
    /// gathered blocks.
    pub fn adjoints(
        &self,
        opts: &SolveOptions,
        yc: &mut [c64],
        a: &mut [c64],
        b: &mut [c64],
        threads: usize,
    ) -> Result<()> {
        opts.truncation.validate()?;
        self.check_selection()?;
        let nf = self.n_lines();
        let (p, q) = self.out_shape();
        let m = self.n_constraints();
        if yc.len() != nf * p * q || a.len() != nf * p * m || b.len() != nf * m * q {
            return Err(FbsError::shape(
                "out",
                "adjoint buffers do not match the problem",
            ));
        }
        let (yl, al, bl) = (
            LinesMut::new(yc, nf),
            LinesMut::new(a, nf),
            LinesMut::new(b, nf),
        );
        // x's rows all one view of Y (a Boolean interface): read in place,
        // checked through `a`, which any non-finite value of x reaches
        let x_in_place = self.dense.is_none() && self.x_view.first() == Some(&p);
        let init = || self.work(*opts, p.max(q), p, x_in_place, (0, 0));
        for_each_line(nf, threads, init, |wk, line| {
            let Work { f, b: bufs } = wk;
            self.gather(bufs, line)?;
            let c = row_major(&bufs.c, m, m);
            let li = crate::sweep::factor_invertible(f, c, line)?;
            // SAFETY: the driver hands out each line once.
            let (ya, aa, ba) = unsafe { (yl.line(line), al.line(line), bl.line(line)) };
            let (xb, xl0) = self.row_owner[0];
            f.apply_or_refactor(li, c, line, crate::sweep::ADJOINTS, |f| {
                if x_in_place {
                    let (l0, w) = self.layout.bf_whole[xb].expect("x_view implies bf_whole");
                    let x = self.ys[xb].line(line).submatrix(xl0, l0, p, m);
                    f.solve_left(x, row_major_mut(aa, p, m));
                    if w != ONE {
                        aa.iter_mut().for_each(|z| *z *= w);
                    }
                } else {
                    f.solve_left(row_major(&bufs.x, p, m), row_major_mut(aa, p, m));
                }
                f.solve_right(row_major(&bufs.yy, m, q), row_major_mut(ba, m, q));
                self.gather_direct_rows(line, 0, p, ya);
                matmul(
                    row_major_mut(ya, p, q),
                    Accum::Add,
                    row_major(aa, p, m),
                    row_major(&bufs.yy, m, q),
                    -ONE,
                    Par::Seq,
                );
                if all_finite_slice(ya) && all_finite_slice(aa) && all_finite_slice(ba) {
                    return Ok(true);
                }
                // Y[R,Q] is checked through the result: a NaN there reaches it.
                match self.locate_non_finite(line) {
                    e @ FbsError::NonFinite { .. } => Err(e),
                    _ => Ok(false),
                }
            })?;
            Ok(())
        })
    }

    /// The interface forces per unit input, `λ = Cc⁺ y = (Bu Y Bfᵀ + Γ)⁺ (Bu
    /// Y)[:, Q]` (m × q per line; eqs. 4.7–4.11: `R = −λ` is the force on the
    /// first substructure of each pair), into `lam` `(n_lines, m, q)`; with
    /// `terms`, also `x = (Y Bfᵀ)[R,:]` `(n_lines, p, m)` and `Y[R,Q]`
    /// `(n_lines, p, q)`, so that the coupled FRF is `Y[R,Q] − x λ` and its
    /// path contributions are the terms of that product.
    pub fn forces(
        &self,
        opts: &SolveOptions,
        lam: &mut [c64],
        terms: Option<(&mut [c64], &mut [c64])>,
        with_sv: bool,
        threads: usize,
    ) -> Result<Info> {
        opts.truncation.validate()?;
        if self.q == 0 {
            return Err(FbsError::shape("cols", "is empty"));
        }
        let nf = self.n_lines();
        let (p, q) = self.out_shape();
        let m = self.n_constraints();
        let with_terms = terms.is_some();
        if lam.len() != nf * m * q {
            return Err(FbsError::shape(
                "out",
                "force buffer does not match (n_lines, m, q)",
            ));
        }
        let (x_out, d_out) = match terms {
            Some((x, d)) => {
                if x.len() != nf * p * m || d.len() != nf * p * q {
                    return Err(FbsError::shape(
                        "out",
                        "term buffers do not match the problem",
                    ));
                }
                (Some(LinesMut::new(x, nf)), Some(LinesMut::new(d, nf)))
            }
            None => (None, None),
        };
        let mut info = Info::new(nf, m, with_sv)?;
        let opts = SolveOptions {
            singular_values: with_sv,
            ..*opts
        };
        {
            let lam_lines = LinesMut::new(lam, nf);
            let info_lines = info.writer();
            let x_rows = if with_terms { p } else { 0 };
            let init = || self.work(opts, q, x_rows, false, (0, 0));
            for_each_line(nf, threads, init, |wk, line| {
                let Work { f, b } = wk;
                self.gather(b, line)?;
                let c = row_major(&b.c, m, m);
                // SAFETY: the driver hands out each line once.
                let dst = unsafe { lam_lines.line(line) };
                let li = f.factor(c, line)?;
                let li = f.apply_or_refactor(li, c, line, "the interface forces", |f| {
                    f.solve_right(row_major(&b.yy, m, q), row_major_mut(dst, m, q));
                    Ok(all_finite_slice(dst))
                })?;
                if let (Some(xo), Some(dd)) = (&x_out, &d_out) {
                    let d = unsafe { dd.line(line) };
                    self.gather_direct_rows(line, 0, p, d);
                    if !all_finite_slice(d) {
                        return Err(self.locate_non_finite(line));
                    }
                    unsafe { xo.line(line) }.copy_from_slice(&b.x);
                }
                unsafe { info_lines.put(line, li, f) };
                Ok(())
            })?;
        }
        Ok(info)
    }

    /// The singular values of `Cc = Bu Y Bfᵀ + Γ` of every line,
    /// `(n_lines, m)` row-major, non-increasing; the coupling itself is not
    /// computed (diagnostics of the interface problem, §4.1–4.2.1).
    pub fn interface_singular_values(&self, threads: usize) -> Result<Vec<f64>> {
        use faer::linalg::svd::{self, ComputeSvdVectors};
        let nf = self.n_lines();
        let m = self.n_constraints();
        let mut sv = workspace::vec(nf.saturating_mul(m), 0.0)?;
        let lines = LinesMut::new(&mut sv, nf);
        let req = svd::svd_scratch::<c64>(
            m,
            m,
            ComputeSvdVectors::No,
            ComputeSvdVectors::No,
            Par::Seq,
            Default::default(),
        );
        let init = || {
            Ok((
                self.work(SolveOptions::default(), 1, 0, false, (0, 0))?,
                faer::diag::Diag::<c64>::zeros(m),
                workspace::buffer(req)?,
            ))
        };
        for_each_line(nf, threads, init, |(wk, s, buf), line| {
            self.gather(&mut wk.b, line)?;
            // far from 1: decompose 2^e Cc (exact, in place), scale back below
            let scale = Pow2::of(row_major(&wk.b.c, m, m));
            if let Some(p) = scale {
                p.scale_in_place(row_major_mut(&mut wk.b.c, m, m));
            }
            svd::svd(
                row_major(&wk.b.c, m, m),
                s.as_mut(),
                None,
                None,
                Par::Seq,
                faer::dyn_stack::MemStack::new(buf),
                Default::default(),
            )
            .map_err(|_| FbsError::NoConvergence { line })?;
            // SAFETY: the driver hands out each line once.
            let out = unsafe { lines.line(line) };
            let sc = s.column_vector();
            let back = scale.map(Pow2::inverse);
            for i in 0..m {
                out[i] = back.map_or(sc[i].re, |b| b.apply(sc[i].re));
            }
            Ok(())
        })?;
        Ok(sv)
    }

    fn add_flexibility(&self, mut c: MatMut<'_, c64>, line: usize) {
        match &self.flex {
            Flexibility::None => {}
            Flexibility::Full(g) => {
                for j in 0..c.ncols() {
                    for i in 0..c.nrows() {
                        c[(i, j)] += g.at(line, i, j);
                    }
                }
            }
            Flexibility::Diagonal(g) => {
                for i in 0..c.nrows() {
                    c[(i, i)] += g.at(line, 0, i);
                }
            }
        }
    }

    /// Rows `r0..r1` of `Y[R, Q]` into `dst` (zero across substructures),
    /// with the blocks' signs.
    fn gather_direct_rows(&self, line: usize, r0: usize, r1: usize, dst: &mut [c64]) {
        let q = self.q;
        let multi = self.ys.len() > 1;
        for r in r0..r1 {
            let (b, lr) = self.row_owner[r];
            let d = &mut dst[(r - r0) * q..(r - r0 + 1) * q];
            if multi {
                d.fill(ZERO);
            }
            copy_runs(self.ys[b].row(line, lr), &self.col_runs[b], d);
            if self.layout.signs[b] != ONE {
                for r in &self.col_runs[b] {
                    d[r.pos..r.pos + r.len].iter_mut().for_each(|z| *z = -*z);
                }
            }
        }
    }

    /// Name the first non-finite input value read by `line` (its stack
    /// row and column).
    fn locate_non_finite(&self, line: usize) -> FbsError {
        let lay = self.layout;
        let mut used_row = lay.bu.support();
        let mut used_col = lay.bf.support();
        self.rows.iter().for_each(|&g| used_row[g] = true);
        self.cols.iter().for_each(|&g| used_col[g] = true);
        let mut first: Option<(usize, usize, usize, c64)> = None;
        for (b, yb) in self.ys.iter().enumerate() {
            let o = lay.offsets[b];
            let n = lay.row_maps[b].len();
            // a DoF without a row (column) in its stack is never read
            for i in (0..n).filter(|&i| used_row[o + i] && lay.row_maps[b][i] != NONE) {
                let r = lay.row_maps[b][i] as usize;
                for j in (0..n).filter(|&j| used_col[o + j] && lay.col_maps[b][j] != NONE) {
                    let c = lay.col_maps[b][j] as usize;
                    let v = yb.at(line, r, c);
                    if !(v.re.is_finite() && v.im.is_finite())
                        && first.is_none_or(|f| (f.0, f.1, f.2) > (b, r, c))
                    {
                        first = Some((b, r, c, v));
                    }
                }
            }
            if let Some((b, r, c, v)) = first {
                return FbsError::NonFinite {
                    arg: lay.specs[b].name.clone(),
                    at: Position {
                        line,
                        row: r,
                        col: c,
                    },
                    value: (v.re, v.im),
                };
            }
        }
        if let Flexibility::Full(g) | Flexibility::Diagonal(g) = &self.flex {
            if let Err(e) = g.check_line_finite("interface_flexibility", line) {
                return e;
            }
        }
        FbsError::Overflow {
            what: "the gathered interface problem".into(),
            line,
        }
    }
}

/// Per output row `r`, the number of rows `r, r+1, …` whose `x` rows are
/// one view of a stack: the same block, consecutive stack rows, and a
/// block whose `Bf` is one whole run (`bf_whole`). 0 where `x` is gathered.
fn x_views(row_owner: &[(usize, usize)], bf_whole: &[Option<(usize, c64)>]) -> Vec<usize> {
    let mut out = vec![0; row_owner.len()];
    for r in (0..row_owner.len()).rev() {
        let (b, lr) = row_owner[r];
        if bf_whole.get(b).is_some_and(|w| w.is_some()) {
            out[r] = 1 + match row_owner.get(r + 1) {
                Some(&(nb, nl)) if nb == b && nl == lr + 1 => out[r + 1],
                _ => 0,
            };
        }
    }
    out
}

/// The fewest rows of `x` multiplied as a view of `Y` (unless they are all
/// the tile has): the height of faer's complex GEMM micro-kernel; shorter
/// runs are gathered into the tile with their neighbours.
const MIN_VIEW_ROWS: usize = 24;

/// The narrowest rows of `x` multiplied as a view of `Y`. Narrower rows are
/// short pieces of long rows (30 values: 7.5 cache lines of a 3.7 kB row),
/// which faer's GEMM reads one at a time, waiting on each; gathered into
/// the tile, each prefetched a few rows ahead (and no burst before the LU),
/// they arrive while the previous rows are copied. On the 2-core Zen 3 VM,
/// `lm_fbs` one thread, 201 × m × 6: gathered 1.28× the view at m = 30,
/// 1.11× at 40; the view 1.05× at 48 and 1.04–1.09× at 60.
const MIN_VIEW_WIDTH: usize = 44;

/// Rows of a tile of `width` complex values per row: about 256 KiB (in L2
/// with the operands), in multiples of 24 rows, the height of faer's
/// complex GEMM micro-kernel.
fn tile_rows(width: usize) -> usize {
    ((16384 / width.max(1)) / 24 * 24).clamp(24, 1536)
}

/// Maximal runs of a block's picked DoFs that are consecutive in both the
/// selection and the block (a whole block selected in order is one run).
fn runs(picked: &[(usize, usize)]) -> Vec<Run> {
    let mut out: Vec<Run> = Vec::new();
    for &(pos, local) in picked {
        match out.last_mut() {
            Some(r) if r.pos + r.len == pos && r.local + r.len == local => r.len += 1,
            _ => out.push(Run {
                pos,
                local,
                len: 1,
                weight: ONE,
            }),
        }
    }
    out
}

/// `(constraint, local, weight)` entries as weighted runs (sorted by constraint).
fn weighted_runs(entries: &[(usize, usize, c64)]) -> Vec<Run> {
    let mut e = entries.to_vec();
    e.sort_by_key(|&(k, l, _)| (k, l));
    let mut out: Vec<Run> = Vec::new();
    for (pos, local, weight) in e {
        match out.last_mut() {
            Some(r) if r.pos + r.len == pos && r.local + r.len == local && r.weight == weight => {
                r.len += 1
            }
            _ => out.push(Run {
                pos,
                local,
                len: 1,
                weight,
            }),
        }
    }
    out
}

/// `dst[run] = row[run]` for every run: a `memcpy` for contiguous rows.
#[inline]
fn copy_runs(row: StridedRow<'_>, runs: &[Run], dst: &mut [c64]) {
    match row.as_slice() {
        Some(src) => {
            for r in runs {
                dst[r.pos..r.pos + r.len].copy_from_slice(&src[r.local..r.local + r.len]);
            }
        }
        None => {
            for r in runs {
                for t in 0..r.len {
                    dst[r.pos + t] = row.get(r.local + t);
                }
            }
        }
    }
}

/// `dst[run] += w · run.weight · row[run]` for every run.
#[inline]
fn axpy_runs(row: StridedRow<'_>, runs: &[Run], dst: &mut [c64], w: c64) {
    for r in runs {
        let d = &mut dst[r.pos..r.pos + r.len];
        let a = w * r.weight;
        match row.as_slice() {
            Some(src) => axpy(d, &src[r.local..r.local + r.len], a),
            None => {
                for (t, d) in d.iter_mut().enumerate() {
                    *d += a * row.get(r.local + t);
                }
            }
        }
    }
}

/// `d += a · s`, with the signed-Boolean weights ±1 (and real ones) as
/// additions and real scalings rather than complex products.
#[inline]
fn axpy(d: &mut [c64], s: &[c64], a: c64) {
    if a == ONE {
        d.iter_mut().zip(s).for_each(|(d, s)| *d += s);
    } else if a == -ONE {
        d.iter_mut().zip(s).for_each(|(d, s)| *d -= s);
    } else if a.im == 0.0 {
        let a = a.re;
        d.iter_mut().zip(s).for_each(|(d, s)| *d += s * a);
    } else {
        d.iter_mut().zip(s).for_each(|(d, s)| *d += a * s);
    }
}

/// `d = a · row[l0..l0 + d.len()]`, the signed-Boolean weights ±1 without
/// products.
#[inline]
fn scaled_copy(row: StridedRow<'_>, l0: usize, d: &mut [c64], a: c64) {
    let n = d.len();
    match row.as_slice() {
        Some(src) => {
            let s = &src[l0..l0 + n];
            if a == ONE {
                d.copy_from_slice(s);
            } else if a == -ONE {
                d.iter_mut().zip(s).for_each(|(d, s)| *d = -s);
            } else {
                d.iter_mut().zip(s).for_each(|(d, s)| *d = a * s);
            }
        }
        None => d
            .iter_mut()
            .enumerate()
            .for_each(|(t, d)| *d = a * row.get(l0 + t)),
    }
}

/// How many rows ahead the gathers prefetch: enough to cover the memory
/// latency with the copy of the rows in between.
const PREFETCH_ROWS: usize = 4;

/// The largest `x` whose rows are prefetched into L2 before the factorisation.
const PREFETCH_X_BYTES: usize = 256 * 1024;

/// Which cache a prefetch fills.
#[derive(Clone, Copy)]
enum Cache {
    /// Every level (the rows about to be read).
    L1,
    /// The second level only (rows read after the factorisation).
    L2,
}

/// Ask for the cache lines of `row[lo..hi]` for every span (a hint: no
/// effect on results, nothing on targets without a prefetch instruction).
#[inline(always)]
fn prefetch_span(row: StridedRow<'_>, spans: &[(usize, usize)], cache: Cache) {
    #[cfg(target_arch = "x86_64")]
    if let Some(src) = row.as_slice() {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0, _MM_HINT_T2};
        for &(lo, hi) in spans {
            let (lo, hi) = (lo.min(src.len()), hi.min(src.len()));
            if lo >= hi {
                continue;
            }
            let bytes = (hi - lo) * std::mem::size_of::<c64>();
            let base = src[lo..].as_ptr() as *const i8;
            // SAFETY: every address prefetched lies within src[lo..hi]
            // (a prefetch never faults, but stay in bounds all the same).
            let at = |off: usize| unsafe {
                match cache {
                    Cache::L1 => _mm_prefetch::<_MM_HINT_T0>(base.add(off)),
                    Cache::L2 => _mm_prefetch::<_MM_HINT_T2>(base.add(off)),
                }
            };
            (0..bytes).step_by(64).for_each(at);
            at(bytes - 1);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (row, spans, cache);
}

/// The runs' local columns as a few spans to prefetch: runs closer than
/// a cache line or two are merged.
fn prefetch_spans(runs: &[Run]) -> Vec<(usize, usize)> {
    let mut cols: Vec<(usize, usize)> = runs.iter().map(|r| (r.local, r.local + r.len)).collect();
    cols.sort_unstable();
    let mut out: Vec<(usize, usize)> = Vec::new();
    for (lo, hi) in cols {
        match out.last_mut() {
            Some(last) if lo <= last.1 + 8 => last.1 = last.1.max(hi),
            _ => out.push((lo, hi)),
        }
    }
    out
}

/// A task's workspace: the factorizer and the gathered blocks.
struct Work {
    f: Factorizer,
    b: Bufs,
}

/// The gathered blocks of a line; `x` and `y` are row-major so that gathers stream.
struct Bufs {
    /// `Cc`, row-major (m × m).
    c: Vec<c64>,
    /// `x = (Y Bfᵀ)[R,:]` (p × m), or one row tile of it when `tiled_x`.
    x: Vec<c64>,
    tiled_x: bool,
    /// The tiles' rows are prefetched into L2 before the factorisation.
    prefetch_x: bool,
    yy: Vec<c64>,
    w: Mat<c64>,
    dense: Option<DenseWork>,
}

/// A dense reference `Y − Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y` for tests.
#[cfg(test)]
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factor::{Method, Used};
    use crate::linalg::tests::random_stack;
    use faer::linalg::solvers::DenseSolveCore;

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
                        s[l * n * n + i * n + j] =
                            d[l * n * n + i * n + j] + d[l * n * n + j * n + i];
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
                                assert!(
                                    d < 1e-9 * (1.0 + want.norm()),
                                    "a line {l} ({gi},{k}): {d}"
                                );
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
        let mk = || {
            BlockDiag::new(vec![StackRef::from_slice(&ya, [2, 3, 3])], vec!["Y".into()]).unwrap()
        };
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
        let err = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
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
        let err = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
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
        let y =
            BlockDiag::new(vec![StackRef::from_slice(&ya, [3, 3, 3])], vec!["Y".into()]).unwrap();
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

    fn max_diff(a: &[c64], b: &[c64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).norm())
            .fold(0.0, f64::max)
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
            assert!(max_diff(&got.0, &want.0) < 1e-12, "run, {case}");
            for k in 0..4 {
                assert!(
                    max_diff(&got.1[k], &want.1[k]) < 1e-12,
                    "blocks[{k}], {case}"
                );
            }
            for k in 0..3 {
                assert!(
                    max_diff(&got.2[k], &want.2[k]) < 1e-12,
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
        assert!(max_diff(&fo[1], &bl[1]) < 1e-15, "x");
        assert!(max_diff(&fo[2], &bl[3]) < 1e-15, "Y[R,Q]");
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
                    let err = max_diff(&got[k], &want[k]);
                    assert!(
                        err < 1e-13,
                        "{what}, dense={dense}, threads={threads}: {err}"
                    );
                }
                assert!(max_diff(&got[0], &coupled) < 1e-12, "Y_C is the coupling");
            }
            // wrong buffers are an error, not a panic
            let mut short = vec![ZERO; 1];
            let (mut a, mut bb) = (vec![ZERO; nf * p * m], vec![ZERO; nf * m * q]);
            assert!(cp.adjoints(&opts, &mut short, &mut a, &mut bb, 1).is_err());
        }
    }
}
