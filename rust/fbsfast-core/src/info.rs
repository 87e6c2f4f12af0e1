//! The per-line report of a batched solve: rank, condition number, method
//! used and, on request, every singular value (Python's `SolveInfo`).

use crate::factor::{Factorizer, LineInfo, Used};
use crate::scaling::Pow2;
use crate::stack::LinesMut;
use crate::workspace;
use crate::Result;

/// Per-line report of a batched pseudo-inverse, kernel or coupling.
#[derive(Clone, Debug, Default)]
pub struct Info {
    pub lines: Vec<LineInfo>,
    /// `(n_lines, k)` singular values, row-major, if they were asked for
    /// (NaN on lines solved by LU, where no SVD was computed).
    pub singular_values: Option<Vec<f64>>,
    pub k: usize,
}

impl Info {
    /// The report of `n_lines` lines of an interface of size `k`; with
    /// `with_sv` room for every singular value. The only constructor.
    pub fn new(n_lines: usize, k: usize, with_sv: bool) -> Result<Self> {
        let sv = if with_sv {
            Some(workspace::vec(n_lines.saturating_mul(k), f64::NAN)?)
        } else {
            None
        };
        Ok(Info {
            lines: workspace::vec(n_lines, LineInfo::default())?,
            singular_values: sv,
            k,
        })
    }

    /// Where parallel tasks write their lines' reports.
    pub fn writer(&mut self) -> InfoLines<'_> {
        let n = self.lines.len();
        InfoLines {
            lines: LinesMut::new(&mut self.lines, n),
            sv: self
                .singular_values
                .as_deref_mut()
                .map(|s| LinesMut::new(s, n)),
        }
    }
}

/// Per-line slots of an [`Info`], written by the tasks without locks.
pub struct InfoLines<'a> {
    lines: LinesMut<'a, LineInfo>,
    sv: Option<LinesMut<'a, f64>>,
}

impl InfoLines<'_> {
    /// Record line `line`: its report and, for an SVD line, the singular
    /// values the factorizer holds.
    ///
    /// # Safety
    /// One call per line (see [`LinesMut::line`]).
    pub unsafe fn put(&self, line: usize, li: LineInfo, f: &Factorizer) {
        // SAFETY: one call per line (the caller's contract): the slots are disjoint.
        unsafe {
            self.lines.line(line)[0] = li;
            if let (Some(sv), Used::Svd) = (&self.sv, li.used) {
                sv.line(line).copy_from_slice(f.singular_values());
            }
        }
    }

    /// [`Self::put`] for a line factored as `Ĉ = 2^e C`: the singular
    /// values recorded are those of `C` (`back` = `2^-e`).
    ///
    /// # Safety
    /// One call per line (see [`LinesMut::line`]).
    pub unsafe fn put_scaled(&self, line: usize, li: LineInfo, f: &Factorizer, back: Option<Pow2>) {
        // SAFETY: as `put`, whose slot this line owns.
        unsafe {
            self.put(line, li, f);
            if let (Some(sv), Used::Svd, Some(b)) = (&self.sv, li.used, back) {
                for v in sv.line(line) {
                    *v = b.apply(*v);
                }
            }
        }
    }
}
