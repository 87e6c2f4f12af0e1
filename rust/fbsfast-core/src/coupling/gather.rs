//! The gathers of the sparse path: `Cc = Bu Y Bfᵀ` (plus `Γ`), `x = (Y
//! Bfᵀ)[R,:]`, `y = (Bu Y)[:,Q]` and `Y[R,Q]` read from the stacks in place
//! (eqs. 4.1–4.6 with signed Boolean `B`: gathers with signs, never
//! products), each needed row of `Y` once, in runs of consecutive DoFs,
//! the rows a few steps ahead prefetched by hand; and the first non-finite
//! input value a line read, named.

use super::couple::{Bufs, Coupling};
use super::layout::{Flexibility, NONE};
use super::{ONE, ZERO};
use crate::error::{FbsError, Position, Result};
use crate::stack::{all_finite_slice, row_major_mut, StridedRow};
use faer::{c64, MatMut};

impl Coupling<'_> {
    /// Gather line `line`'s `Cc + Γ`, `x` (unless tiled) and `y`; an error
    /// names the first non-finite input value they read.
    pub(super) fn gather(&self, wk: &mut Bufs, line: usize) -> Result<()> {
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

    /// Rows `r0..r1` of `x = (Y Bfᵀ)[R,:]` into `xt` (sparse path), each
    /// row prefetched a few rows ahead.
    pub(super) fn gather_x_rows(&self, line: usize, r0: usize, r1: usize, xt: &mut [c64]) {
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
    pub(super) fn gather_direct_rows(&self, line: usize, r0: usize, r1: usize, dst: &mut [c64]) {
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
    pub(super) fn locate_non_finite(&self, line: usize) -> FbsError {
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

/// A run of DoFs consecutive both in the destination (`pos`, a selection
/// position or a constraint) and in the block (`local`), with one weight.
#[derive(Clone, Copy, Debug)]
pub(super) struct Run {
    pub(super) pos: usize,
    pub(super) local: usize,
    pub(super) len: usize,
    pub(super) weight: c64,
}

/// Maximal runs of a block's picked DoFs that are consecutive in both the
/// selection and the block (a whole block selected in order is one run).
pub(super) fn runs(picked: &[(usize, usize)]) -> Vec<Run> {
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
pub(super) fn weighted_runs(entries: &[(usize, usize, c64)]) -> Vec<Run> {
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
pub(super) const PREFETCH_X_BYTES: usize = 256 * 1024;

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
pub(super) fn prefetch_spans(runs: &[Run]) -> Vec<(usize, usize)> {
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
