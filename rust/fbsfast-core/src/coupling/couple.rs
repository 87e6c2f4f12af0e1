//! A coupling of one call: a [`Layout`], the arrays and the requested rows
//! `R` and columns `Q`, planned once (the DoFs mapped to stack rows and
//! columns, grouped per block, in runs), and the coupled FRF
//! `Y_C[R,Q] = Y[R,Q] − x · Cc⁺ · y` (eqs. 4.1–4.6 as eq. 4.12) line by
//! line: one factorisation of `Cc`, `Cc⁺` applied to the thinner side, and
//! the product assembled by row tiles that stay in cache.

use super::dense::{DensePlan, DenseWork};
use super::gather::{runs, Run, PREFETCH_X_BYTES};
use super::layout::{Axis, Flexibility, Layout};
use super::ONE;
use crate::error::{FbsError, Result};
use crate::factor::{Factorizer, LineInfo, SolveOptions};
use crate::info::Info;
use crate::parallel::for_each_line;
use crate::stack::{all_finite_slice, row_major, row_major_mut, LinesMut, StackRef};
use crate::workspace;
use faer::linalg::matmul::matmul;
use faer::{c64, Accum, Mat, Par};

/// Selected DoFs of one block: `(position in the selection, local index)`.
type Picked = Vec<(usize, usize)>;

/// A coupling problem of one call: a [`Layout`], the arrays, the selection.
pub struct Coupling<'a> {
    pub(super) layout: &'a Layout,
    pub(super) ys: Vec<StackRef<'a>>,
    pub(super) flex: Flexibility<'a>,
    pub(super) p: usize,
    pub(super) q: usize,
    pub(super) rows: Vec<usize>,
    pub(super) cols: Vec<usize>,
    // Index lists, per block, so that each needed row of Y is read once.
    pub(super) rows_by_block: Vec<Picked>,
    pub(super) row_owner: Vec<(usize, usize)>,
    /// Per output row, how many rows from it on are a view of one block's
    /// `Y` (see [`x_views`]); 0 where `x` must be gathered.
    pub(super) x_view: Vec<usize>,
    pub(super) col_runs: Vec<Vec<Run>>,
    pub(super) dense: Option<DensePlan>,
}

impl Layout {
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
            .map(|&g| self.place(Axis::Row, g, "rows"))
            .collect::<Result<_>>()?;
        let col_owner: Vec<(usize, usize)> = cols
            .iter()
            .map(|&g| self.place(Axis::Col, g, "cols"))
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

    pub(super) fn check_selection(&self) -> Result<()> {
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
    pub(super) fn work(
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
}

/// Per output row `r`, the number of rows `r, r+1, …` whose `x` rows are
/// one view of a stack: the same block, consecutive stack rows, and a
/// block whose `Bf` is one whole run (`bf_whole`). 0 where `x` is gathered.
pub(super) fn x_views(
    row_owner: &[(usize, usize)],
    bf_whole: &[Option<(usize, c64)>],
) -> Vec<usize> {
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
pub(super) const MIN_VIEW_WIDTH: usize = 44;

/// Rows of a tile of `width` complex values per row: about 256 KiB (in L2
/// with the operands), in multiples of 24 rows, the height of faer's
/// complex GEMM micro-kernel.
fn tile_rows(width: usize) -> usize {
    ((16384 / width.max(1)) / 24 * 24).clamp(24, 1536)
}

/// A task's workspace: the factorizer and the gathered blocks.
pub(super) struct Work {
    pub(super) f: Factorizer,
    pub(super) b: Bufs,
}

/// The gathered blocks of a line; `x` and `y` are row-major so that gathers stream.
pub(super) struct Bufs {
    /// `Cc`, row-major (m × m).
    pub(super) c: Vec<c64>,
    /// `x = (Y Bfᵀ)[R,:]` (p × m), or one row tile of it when `tiled_x`.
    pub(super) x: Vec<c64>,
    pub(super) tiled_x: bool,
    /// The tiles' rows are prefetched into L2 before the factorisation.
    pub(super) prefetch_x: bool,
    pub(super) yy: Vec<c64>,
    pub(super) w: Mat<c64>,
    pub(super) dense: Option<DenseWork>,
}
