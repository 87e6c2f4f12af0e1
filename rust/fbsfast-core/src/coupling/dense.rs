//! The coupling blocks for a general dense `B`, by matrix products.
//!
//! `Bu Y Bfᵀ`, `x = (Y Bfᵀ)[R,:]` and `y = (Bu Y)[:,Q]` are products with
//! the dense operators, restricted per substructure to the DoFs that are
//! actually read: the rows `R ∪ supp(Bu)` and columns `supp(Bf)` for
//! `Y Bfᵀ`, the rows `supp(Bu)` and columns `Q` for `Bu Y`. Besides saving
//! work when `B` has zero columns, this keeps a NaN in an unused entry of
//! `Y` out of the result (`0 · NaN` is NaN in a product).

use super::layout::{Axis, Layout};
use crate::error::Result;
use crate::stack::StackRef;
use crate::workspace;
use faer::linalg::matmul::matmul;
use faer::prelude::ReborrowMut;
use faer::{c64, Accum, Mat, MatMut, Par};

const ONE: c64 = c64::new(1.0, 0.0);

/// What one substructure contributes.
pub(super) struct DenseBlock {
    /// Local rows of `T = Y_b Bf_bᵀ`: `supp(Bu)` first, then the other rows of `R`.
    t_rows: Vec<usize>,
    n_u: usize,
    /// Local columns in `supp(Bf)`.
    f_cols: Vec<usize>,
    /// Selected output columns in this block: `(position in Q, local)`.
    q_cols: Vec<(usize, usize)>,
    /// `Bf[:, f_cols]ᵀ` (|f| × m) and `Bu[:, u rows]` (m × |u|).
    bf_t: Mat<c64>,
    bu: Mat<c64>,
}

/// `Bu`, `Bf` as dense matrices with their supports: built once per layout.
pub(super) struct DenseOperators {
    bu: Mat<c64>,
    bf: Mat<c64>,
    su: Vec<bool>,
    sf: Vec<bool>,
}

impl DenseOperators {
    pub(super) fn new(layout: &Layout) -> Result<Self> {
        let (bu, bf) = (layout.bu.to_dense(), layout.bf.to_dense());
        let (su, sf) = (support(&bu), support(&bf));
        Ok(Self { bu, bf, su, sf })
    }
}

/// The dense path of a coupling.
pub(super) struct DensePlan {
    blocks: Vec<DenseBlock>,
    /// For every selected row `r`: (block, row of that block's `T`).
    x_rows: Vec<(usize, usize)>,
}

/// Per-task buffers of the dense path.
pub(super) struct DenseWork {
    g1: Vec<Mat<c64>>,
    t: Vec<Mat<c64>>,
    g2: Vec<Mat<c64>>,
    s: Vec<Mat<c64>>,
}

impl DensePlan {
    /// The plan for the layout `y` (its DoFs map to stack rows and
    /// columns), the selected `rows` and `cols`; an error where a needed DoF
    /// has no row or column in its stack.
    pub(super) fn new(
        ops: &DenseOperators,
        y: &Layout,
        rows: &[usize],
        cols: &[usize],
    ) -> Result<Self> {
        let offsets = &y.offsets;
        let (bu, bf, su, sf) = (&ops.bu, &ops.bf, &ops.su, &ops.sf);
        let nb = offsets.len() - 1;
        let m = bu.nrows();
        let mut blocks = Vec::with_capacity(nb);
        let mut t_pos = vec![(0usize, 0usize); offsets[nb]];
        for b in 0..nb {
            let (o, e) = (offsets[b], offsets[b + 1]);
            // global DoFs of T's rows: supp(Bu) first, then the rest of R
            let u_dofs: Vec<usize> = (o..e).filter(|&g| su[g]).collect();
            let mut in_t = vec![false; e - o];
            let mut t_dofs = u_dofs.clone();
            u_dofs.iter().for_each(|&g| in_t[g - o] = true);
            for &g in rows {
                if (o..e).contains(&g) && !in_t[g - o] {
                    in_t[g - o] = true;
                    t_dofs.push(g);
                }
            }
            for (i, &g) in t_dofs.iter().enumerate() {
                t_pos[g] = (b, i);
            }
            let f_dofs: Vec<usize> = (o..e).filter(|&g| sf[g]).collect();
            let t_rows = t_dofs
                .iter()
                .map(|&g| {
                    y.place(Axis::Row, g, if su[g] { "Bu" } else { "rows" })
                        .map(|x| x.1)
                })
                .collect::<Result<Vec<_>>>()?;
            let f_cols = f_dofs
                .iter()
                .map(|&g| y.place(Axis::Col, g, "Bf").map(|x| x.1))
                .collect::<Result<Vec<_>>>()?;
            let mut q_cols = Vec::new();
            for (p, &g) in cols.iter().enumerate() {
                if (o..e).contains(&g) {
                    q_cols.push((p, y.place(Axis::Col, g, "cols")?.1));
                }
            }
            blocks.push(DenseBlock {
                n_u: u_dofs.len(),
                bf_t: Mat::from_fn(f_dofs.len(), m, |i, k| bf[(k, f_dofs[i])]),
                bu: Mat::from_fn(m, u_dofs.len(), |k, i| bu[(k, u_dofs[i])]),
                t_rows,
                f_cols,
                q_cols,
            });
        }
        let x_rows = rows.iter().map(|&g| t_pos[g]).collect();
        Ok(DensePlan { blocks, x_rows })
    }

    pub(super) fn work(&self, m: usize) -> Result<DenseWork> {
        let mk = |r: usize, c: usize| workspace::mat(r, c);
        let b = &self.blocks;
        Ok(DenseWork {
            g1: b
                .iter()
                .map(|b| mk(b.t_rows.len(), b.f_cols.len()))
                .collect::<Result<_>>()?,
            t: b.iter()
                .map(|b| mk(b.t_rows.len(), m))
                .collect::<Result<_>>()?,
            g2: b
                .iter()
                .map(|b| mk(b.n_u, b.q_cols.len()))
                .collect::<Result<_>>()?,
            s: b.iter()
                .map(|b| mk(m, b.q_cols.len()))
                .collect::<Result<_>>()?,
        })
    }

    /// `Cc = Bu Y Bfᵀ` into `c`; with `xy`, also `x` (p × m) and `y` (m × q),
    /// row-major; block `b` enters with `signs[b]` (−1: negated).
    pub(super) fn gather(
        &self,
        ys: &[StackRef<'_>],
        signs: &[c64],
        line: usize,
        dw: &mut DenseWork,
        mut c: MatMut<'_, c64>,
        xy: Option<(&mut [c64], &mut [c64])>,
    ) {
        let m = c.nrows();
        c.fill(c64::new(0.0, 0.0));
        for (b, (blk, y)) in self.blocks.iter().zip(ys).enumerate() {
            // T_b = Y_b[t_rows, f_cols] · Bf[:, f_cols]ᵀ
            let g1 = &mut dw.g1[b];
            for (i, &r) in blk.t_rows.iter().enumerate() {
                let row = y.row(line, r);
                for (j, &f) in blk.f_cols.iter().enumerate() {
                    g1[(i, j)] = row.get(f);
                }
            }
            matmul(
                dw.t[b].as_mut(),
                Accum::Replace,
                g1.as_ref(),
                blk.bf_t.as_ref(),
                signs[b],
                Par::Seq,
            );
            // Cc += Bu[:, u] · T_b[u rows]
            matmul(
                c.rb_mut(),
                Accum::Add,
                blk.bu.as_ref(),
                dw.t[b].as_ref().subrows(0, blk.n_u),
                ONE,
                Par::Seq,
            );
        }
        let Some((x, yy)) = xy else { return };
        for (r, &(b, i)) in self.x_rows.iter().enumerate() {
            let t = &dw.t[b];
            for k in 0..m {
                x[r * m + k] = t[(i, k)];
            }
        }
        let q = yy.len() / m.max(1);
        yy.fill(c64::new(0.0, 0.0));
        for (b, (blk, y)) in self.blocks.iter().zip(ys).enumerate() {
            // S_b = Bu[:, u] · Y_b[u, Q_b]
            let g2 = &mut dw.g2[b];
            for i in 0..blk.n_u {
                let row = y.row(line, blk.t_rows[i]);
                for (j, &(_, l)) in blk.q_cols.iter().enumerate() {
                    g2[(i, j)] = row.get(l);
                }
            }
            matmul(
                dw.s[b].as_mut(),
                Accum::Replace,
                blk.bu.as_ref(),
                g2.as_ref(),
                signs[b],
                Par::Seq,
            );
            for (j, &(pos, _)) in blk.q_cols.iter().enumerate() {
                for k in 0..m {
                    yy[k * q + pos] = dw.s[b][(k, j)];
                }
            }
        }
    }
}

/// Columns of `b` with a non-zero entry.
fn support(b: &Mat<c64>) -> Vec<bool> {
    (0..b.ncols())
        .map(|j| (0..b.nrows()).any(|i| b[(i, j)] != c64::new(0.0, 0.0)))
        .collect()
}
