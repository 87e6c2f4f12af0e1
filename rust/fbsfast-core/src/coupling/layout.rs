//! The layout of a coupling problem, built once per assembly: where each
//! global DoF lives (block, stack row, stack column), the blocks' signs
//! (`−Y` for a decoupled residual), and `Bu`, `Bf` (eq. 4.1's signed
//! Boolean operators) as per-block gathers, or the dense operators.

use super::dense::DenseOperators;
use super::gather::{prefetch_spans, weighted_runs, Run};
use super::ONE;
use crate::constraint::Constraint;
use crate::error::{FbsError, Result};
use crate::stack::StackRef;
use faer::c64;

/// No row / column for this DoF.
pub(super) const NONE: u32 = u32::MAX;

/// A stack's rows (the outputs of its DoFs) or columns (their inputs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Axis {
    Row,
    Col,
}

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

/// Constraint entries of one block: `(constraint, local DoF, weight)`.
type Entries = Vec<(usize, usize, c64)>;

/// The layout of a coupling problem, built once and reused by every call:
/// the blocks' DoF maps and signs, and `Bu`, `Bf` as per-block gathers (or
/// the dense operators). Owns everything; the arrays come with each call.
pub struct Layout {
    pub(super) specs: Vec<BlockSpec>,
    /// `+1`, or `−1` for a negated block.
    pub(super) signs: Vec<c64>,
    pub(super) offsets: Vec<usize>,
    pub(super) row_maps: Vec<Vec<u32>>,
    pub(super) col_maps: Vec<Vec<u32>>,
    /// For every global DoF: (block, DoF within the block).
    owner: Vec<(u32, u32)>,
    pub(super) n_lines: usize,
    pub(super) bu: Constraint,
    pub(super) bf: Constraint,
    /// Sparse path: `Bu`'s entries per block (stack rows), weights times the sign.
    pub(super) bu_by_block: Vec<Entries>,
    /// Sparse path: `Bf`'s entries per block as runs (stack columns):
    /// consecutive constraints on consecutive DoFs with one weight (a
    /// Boolean interface is one run).
    pub(super) bf_runs: Vec<Vec<Run>>,
    /// Per block, the spans of local columns its `Bf` runs read (prefetched).
    pub(super) bf_spans: Vec<Vec<(usize, usize)>>,
    /// Per block whose `Bf` is one run over every constraint (a Boolean
    /// interface): its first local column and the run's weight times the
    /// block's sign. Rows of `x` from such a block are a view of `Y`.
    pub(super) bf_whole: Vec<Option<(usize, c64)>>,
    /// Sparse path: the first block with `Bu` entries, where it writes every
    /// row of `Cc` once and its `Bf` is whole (a Boolean interface): its
    /// rows are written into `Cc`, not added to zeros.
    pub(super) cc_first: Option<usize>,
    /// Dense path (either operator dense): the operators per block.
    pub(super) dense: Option<DenseOperators>,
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
            layout.bu_by_block = layout.entries_by_block(&layout.bu, "Bu", Axis::Row)?;
            let bf_entries = layout.entries_by_block(&layout.bf, "Bf", Axis::Col)?;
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
    fn entries_by_block(&self, op: &Constraint, name: &str, axis: Axis) -> Result<Vec<Entries>> {
        let mut by: Vec<Entries> = vec![Vec::new(); self.specs.len()];
        if let Constraint::Sparse { rows, .. } = op {
            for (j, row) in rows.iter().enumerate() {
                for e in row {
                    let (blk, l) = self.place(axis, e.dof, name)?;
                    let w = match axis {
                        Axis::Row => e.weight * self.signs[blk],
                        Axis::Col => e.weight,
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

    /// `(block, stack row or column)` of global DoF `g` on `axis`, or an
    /// error naming `what` where the DoF has no row (it is not an output of
    /// its FRF) or no column (not an input).
    #[inline]
    pub(super) fn place(&self, axis: Axis, g: usize, what: &str) -> Result<(usize, usize)> {
        let (b, l) = self.owner(g);
        let (maps, role) = match axis {
            Axis::Row => (&self.row_maps, "an output"),
            Axis::Col => (&self.col_maps, "an input"),
        };
        match maps[b][l] {
            NONE => Err(FbsError::shape(
                what,
                format!(
                    "DoF {g} (DoF {l} of {}) is not {role} of its FRF",
                    self.specs[b].name
                ),
            )),
            i => Ok((b, i as usize)),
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
}
