//! Variant sweeps and adjoints of a coupled FRF (connection-stiffness
//! studies, eq. 4.12 with eq. 4.1's `K⁻¹`).
//!
//! The kernel form of LM-FBS is, line by line,
//!
//! ```text
//! Y_C = D − x (Cc + Γ)⁺ y,      Cc = Bu Y Bfᵀ,  x = (Y Bfᵀ)[R,:],  y = (Bu Y)[:,Q],  D = Y[R,Q]
//! ```
//!
//! When only the connectors change — a sweep over bushing stiffnesses or
//! loss factors — `Cc`, `x`, `y` and `D` are the same for every variant: a
//! line's are read once from their [`LineSource`] — the coupling problem
//! itself ([`crate::coupling::Coupling`], the substructures' FRFs read in
//! place) or stacks gathered before ([`Blocks`]) — and [`sweep`] solves
//! `(Cc + Γ_v)` for each variant of that line, lines in parallel.
//!
//! [`adjoints`] factors each line once and returns `a = x Z` and `b = Z y`
//! (`Z = (Cc + Γ)⁻¹`) with the coupled FRF `D − a y`: the derivative of
//! `Y_C` with respect to any connector parameter `θ` is then
//! `∂Y_C/∂θ = a (∂Γ/∂θ) b` (since `∂Z = −Z ∂Γ Z`), and with `Γ = K⁻¹`,
//! `∂Γ/∂θ = −Γ (∂K/∂θ) Γ` — no finite differences, one factorisation per
//! line for every parameter.

use crate::error::{FbsError, Result};
use crate::factor::{Factorizer, LineInfo, SolveOptions};
use crate::parallel::for_each_line;
use crate::stack::{all_finite, all_finite_slice, row_major_mut, LinesMut, StackRef};
use crate::workspace;
use faer::linalg::matmul::matmul;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{c64, Accum, Mat, MatMut, MatRef, Par};

/// The flexibility `Γ_v` of every variant.
pub enum VariantFlex<'a> {
    /// One value per constraint: shape `[P, n_lines, m]` (a zero line
    /// stride broadcasts a frequency-independent value).
    Diagonal(StackRef<'a>),
    /// A full `m × m` matrix: `[P · n_l, m, m]` with `n_l` the number of
    /// lines, or `[P, m, m]` when `per_line` is false (constant over lines).
    Full { stack: StackRef<'a>, per_line: bool },
}

impl VariantFlex<'_> {
    fn n_variants(&self, nf: usize) -> usize {
        match self {
            VariantFlex::Diagonal(s) => s.n_lines(),
            VariantFlex::Full { stack, per_line } => {
                if *per_line {
                    stack.n_lines() / nf.max(1)
                } else {
                    stack.n_lines()
                }
            }
        }
    }

    fn check(&self, nf: usize, m: usize) -> Result<usize> {
        match self {
            VariantFlex::Diagonal(s) => {
                let [_, l, mm] = s.shape();
                if l != nf || mm != m {
                    return Err(FbsError::shape(
                        "interface_flexibility",
                        format!("variants are (P, {l}, {mm}) but the problem has {nf} lines and {m} constraints"),
                    ));
                }
            }
            VariantFlex::Full { stack, per_line } => {
                let [n, a, b] = stack.shape();
                if a != m || b != m || (*per_line && n % nf.max(1) != 0) {
                    return Err(FbsError::shape(
                        "interface_flexibility",
                        format!(
                            "full variants are ({n}, {a}, {b}); expected (P·{nf} or P, {m}, {m})"
                        ),
                    ));
                }
            }
        }
        Ok(self.n_variants(nf))
    }

    /// `c += Γ_v(line)`; an error names a non-finite flexibility.
    fn add(&self, mut c: MatMut<'_, c64>, v: usize, line: usize, nf: usize) -> Result<()> {
        let m = c.nrows();
        match self {
            VariantFlex::Diagonal(s) => {
                let row = s.line(v);
                for j in 0..m {
                    let g = row[(line, j)];
                    if !(g.re.is_finite() && g.im.is_finite()) {
                        return Err(non_finite(v, line));
                    }
                    c[(j, j)] += g;
                }
            }
            VariantFlex::Full { stack, per_line } => {
                let g = stack.line(if *per_line { v * nf + line } else { v });
                if !all_finite(g) {
                    return Err(non_finite(v, line));
                }
                for j in 0..m {
                    for i in 0..m {
                        c[(i, j)] += g[(i, j)];
                    }
                }
            }
        }
        Ok(())
    }
}

fn non_finite(variant: usize, line: usize) -> FbsError {
    FbsError::non_finite(
        "interface_flexibility",
        format!("variant {variant} is not finite at line {line} (first offending line)"),
        Some(line),
    )
}

/// The shared blocks of the kernel form, `(n_lines, …)` each.
pub struct Blocks<'a> {
    pub cc: StackRef<'a>,
    pub x: StackRef<'a>,
    pub y: StackRef<'a>,
    pub d: StackRef<'a>,
}

impl Blocks<'_> {
    /// `(n_lines, m, p, q)` after checking that the blocks fit together.
    pub(crate) fn dims(&self) -> Result<(usize, usize, usize, usize)> {
        let [nf, m, m2] = self.cc.shape();
        let [nx, p, mx] = self.x.shape();
        let [ny, my, q] = self.y.shape();
        let [nd, pd, qd] = self.d.shape();
        if m != m2 || mx != m || my != m || pd != p || qd != q || nx != nf || ny != nf || nd != nf {
            return Err(FbsError::shape(
                "blocks",
                format!(
                    "Cc ({nf}, {m}, {m2}), x ({nx}, {p}, {mx}), y ({ny}, {my}, {q}) and D ({nd}, {pd}, {qd}) do not fit"
                ),
            ));
        }
        Ok((nf, m, p, q))
    }

    pub(crate) fn check_line(&self, line: usize) -> Result<()> {
        self.cc.check_line_finite("Cc", line)?;
        self.x.check_line_finite("x", line)?;
        self.y.check_line_finite("y", line)?;
        self.d.check_line_finite("D", line)
    }
}

/// Where the blocks of each line come from: the coupling problem itself
/// ([`crate::coupling::Coupling`]: gathered from the substructures' FRFs,
/// line by line, into a per-thread scratch) or stacks gathered before
/// ([`Blocks`]). The sweeps, the adjoints and the Monte Carlo read a line
/// through it once.
pub trait LineSource: Sync {
    /// Per-thread memory of a gather.
    type Scratch: Send;
    /// `(n_lines, m, p, q)`, the shapes checked.
    fn dims(&self) -> Result<(usize, usize, usize, usize)>;
    /// One thread's scratch.
    fn scratch(&self) -> Result<Self::Scratch>;
    /// Line `line`'s `Cc` (m × m), `x` (p × m), `y` (m × q) and `D` (p × q)
    /// into the given matrices; a non-finite value is an error naming it.
    fn fill(
        &self,
        scratch: &mut Self::Scratch,
        line: usize,
        blocks: [MatMut<'_, c64>; 4],
    ) -> Result<()>;
}

impl LineSource for Blocks<'_> {
    type Scratch = ();

    fn dims(&self) -> Result<(usize, usize, usize, usize)> {
        Blocks::dims(self)
    }

    fn scratch(&self) -> Result<()> {
        Ok(())
    }

    fn fill(
        &self,
        _: &mut (),
        line: usize,
        [mut c, mut x, mut y, mut d]: [MatMut<'_, c64>; 4],
    ) -> Result<()> {
        self.check_line(line)?;
        c.copy_from(self.cc.line(line));
        x.copy_from(self.x.line(line));
        y.copy_from(self.y.line(line));
        d.copy_from(self.d.line(line));
        Ok(())
    }
}

/// One line's blocks, as read from a [`LineSource`].
pub(crate) struct LineBlocks {
    pub(crate) cc: Mat<c64>,
    pub(crate) x: Mat<c64>,
    pub(crate) y: Mat<c64>,
    pub(crate) d: Mat<c64>,
}

impl LineBlocks {
    pub(crate) fn new(m: usize, p: usize, q: usize) -> Result<Self> {
        Ok(Self {
            cc: workspace::mat(m, m)?,
            x: workspace::mat(p, m)?,
            y: workspace::mat(m, q)?,
            d: workspace::mat(p, q)?,
        })
    }

    pub(crate) fn read<S: LineSource>(
        &mut self,
        src: &S,
        scratch: &mut S::Scratch,
        line: usize,
    ) -> Result<()> {
        src.fill(
            scratch,
            line,
            [
                self.cc.as_mut(),
                self.x.as_mut(),
                self.y.as_mut(),
                self.d.as_mut(),
            ],
        )
    }
}

struct Work<S> {
    f: Factorizer,
    c: Mat<c64>,
    w: Mat<c64>,
    line: LineBlocks,
    scratch: S,
}

/// `dst = D − x C⁺ y` for the line factored in `wk.f` (its matrix in `wk.c`,
/// its blocks in `wk.line`).
fn coupled_line<S>(
    wk: &mut Work<S>,
    li: LineInfo,
    line: usize,
    right: bool,
    dst: &mut [c64],
) -> Result<()> {
    let minus = c64::new(-1.0, 0.0);
    let Work {
        f, c, w, line: b, ..
    } = wk;
    let (p, q) = (b.d.nrows(), b.d.ncols());
    let what = "D - x @ pinv(Cc + Γ) @ y";
    f.apply_or_refactor(li, c.as_ref(), line, what, |f| {
        let mut out = row_major_mut(dst, p, q);
        out.copy_from(b.d.as_ref());
        if right {
            f.solve_right(b.y.as_ref(), w.rb_mut());
            matmul(out, Accum::Add, b.x.as_ref(), w.rb(), minus, Par::Seq);
        } else {
            f.solve_left(b.x.as_ref(), w.rb_mut());
            matmul(out, Accum::Add, w.rb(), b.y.as_ref(), minus, Par::Seq);
        }
        Ok(all_finite_slice(dst))
    })?;
    Ok(())
}

/// Every variant's coupled FRF: `out[v, k] = D_k − x_k (Cc_k + Γ_v,k)⁺ y_k`,
/// `out` C-contiguous `(P, n_lines, p, q)`, the blocks read from `src`. A
/// task is a line: its blocks are read once and every variant is solved on
/// them (they stay in cache). With [`Method::Lu`](crate::factor::Method::Lu)
/// each matrix gets a plain LU (the SVD only where a pivot is exactly zero
/// or a result overflows); the other methods apply as in the coupling.
pub fn sweep<S: LineSource>(
    src: &S,
    flex: &VariantFlex<'_>,
    opts: &SolveOptions,
    out: &mut [c64],
    threads: usize,
) -> Result<()> {
    opts.truncation.validate()?;
    let (nf, m, p, q) = src.dims()?;
    let n_var = flex.check(nf, m)?;
    if out.len() != n_var * nf * p * q {
        return Err(FbsError::shape(
            "out",
            format!("buffer does not match ({n_var}, {nf}, {p}, {q})"),
        ));
    }
    if n_var == 0 || nf == 0 {
        return Ok(());
    }
    let right = q <= p;
    let slots = LinesMut::new(out, n_var * nf);
    let init = || {
        Ok(Work {
            f: Factorizer::new(m, m, if right { q } else { p }, *opts)?,
            c: workspace::mat(m, m)?,
            w: if right {
                workspace::mat(m, q)?
            } else {
                workspace::mat(p, m)?
            },
            line: LineBlocks::new(m, p, q)?,
            scratch: src.scratch()?,
        })
    };
    // a task a line: its blocks read once, every variant solved on them
    for_each_line(nf, threads, init, |wk, line| {
        wk.line.read(src, &mut wk.scratch, line)?;
        for v in 0..n_var {
            wk.c.copy_from(wk.line.cc.as_ref());
            flex.add(wk.c.as_mut(), v, line, nf)?;
            let li = wk.f.factor_uncertified(wk.c.as_ref(), line)?;
            // SAFETY: slot v·nf + line belongs to this line's task only.
            let dst = unsafe { slots.line(v * nf + line) };
            coupled_line(wk, li, line, right, dst)?;
        }
        Ok(())
    })
}

/// One factorisation per line: the coupled FRF `D − a y` and the adjoint
/// blocks `a = x Z` `(n_lines, p, m)`, `b = Z y` `(n_lines, m, q)` with
/// `Z = Cc⁻¹` (`Cc` already holding `Γ`). A line where the factorisation
/// keeps fewer than `m` singular values (singular, or truncated by the
/// options) is an error naming it.
/// What an adjoint computation's overflow error names.
pub(crate) const ADJOINTS: &str = "x @ inv(Cc) and inv(Cc) @ y";

/// Line `line`'s `Cc + Γ` factored for the adjoints `a = x Cc⁻¹`, `b = Cc⁻¹
/// y`: `∂Z = −Z ∂Cc Z` holds for an inverse only, and a truncated
/// (rank-deficient) pseudo-inverse has no such derivative, so a line that
/// needs one is an [`FbsError::Singular`]. The one rule of every adjoint
/// computation (gathered blocks here, in place in [`crate::coupling`]).
pub(crate) fn factor_invertible(
    f: &mut Factorizer,
    c: MatRef<'_, c64>,
    line: usize,
) -> Result<LineInfo> {
    let li = f.factor(c, line)?;
    if li.rank < c.nrows() {
        return Err(FbsError::Singular {
            what: "Cc + Γ (sensitivities and adjoints need an invertible interface matrix)".into(),
            line,
        });
    }
    Ok(li)
}

pub fn adjoints(
    blocks: &Blocks<'_>,
    opts: &SolveOptions,
    yc: &mut [c64],
    a: &mut [c64],
    b: &mut [c64],
    threads: usize,
) -> Result<()> {
    opts.truncation.validate()?;
    let (nf, m, p, q) = blocks.dims()?;
    if yc.len() != nf * p * q || a.len() != nf * p * m || b.len() != nf * m * q {
        return Err(FbsError::shape("out", "buffers do not match the blocks"));
    }
    let (yl, al, bl) = (
        LinesMut::new(yc, nf),
        LinesMut::new(a, nf),
        LinesMut::new(b, nf),
    );
    let init = || Factorizer::new(m, m, p.max(q), *opts);
    for_each_line(nf, threads, init, |f, line| {
        blocks.check_line(line)?;
        let c = blocks.cc.line(line);
        let li = factor_invertible(f, c, line)?;
        // SAFETY: each line is handed to exactly one task.
        let (ya, aa, ba) = unsafe { (yl.line(line), al.line(line), bl.line(line)) };
        f.apply_or_refactor(li, c, line, ADJOINTS, |f| {
            f.solve_left(blocks.x.line(line), row_major_mut(aa, p, m));
            f.solve_right(blocks.y.line(line), row_major_mut(ba, m, q));
            let mut out = row_major_mut(ya, p, q);
            out.copy_from(blocks.d.line(line));
            let av: MatRef<'_, c64> = crate::stack::row_major(aa, p, m);
            let minus = c64::new(-1.0, 0.0);
            matmul(out, Accum::Add, av, blocks.y.line(line), minus, Par::Seq);
            Ok(all_finite_slice(ya) && all_finite_slice(aa) && all_finite_slice(ba))
        })?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::tests::random_stack;
    use faer::linalg::solvers::DenseSolveCore;

    /// A random, well-conditioned problem: `(Cc, x, y, D)` buffers.
    pub(super) fn problem(nf: usize, m: usize, p: usize, q: usize, seed: u64) -> [Vec<c64>; 4] {
        let mut c = random_stack([nf, m, m], seed);
        for k in 0..nf {
            for j in 0..m {
                c[(k * m + j) * m + j] += c64::new(4.0 * m as f64, 0.0);
            }
        }
        [
            c,
            random_stack([nf, p, m], seed + 1),
            random_stack([nf, m, q], seed + 2),
            random_stack([nf, p, q], seed + 3),
        ]
    }

    pub(super) fn blocks<'a>(
        b: &'a [Vec<c64>; 4],
        nf: usize,
        m: usize,
        p: usize,
        q: usize,
    ) -> Blocks<'a> {
        Blocks {
            cc: StackRef::from_slice(&b[0], [nf, m, m]),
            x: StackRef::from_slice(&b[1], [nf, p, m]),
            y: StackRef::from_slice(&b[2], [nf, m, q]),
            d: StackRef::from_slice(&b[3], [nf, p, q]),
        }
    }

    #[test]
    fn sweep_equals_each_variant_alone() {
        let (nf, m, p, q, nv) = (7, 5, 3, 2, 4);
        let bufs = problem(nf, m, p, q, 1);
        let [c, x, y, d] = &bufs;
        let blocks = blocks(&bufs, nf, m, p, q);
        let g = random_stack([nv, nf, m], 5);
        let flex = VariantFlex::Diagonal(StackRef::from_slice(&g, [nv, nf, m]));
        let mut out = vec![c64::new(0.0, 0.0); nv * nf * p * q];
        sweep(&blocks, &flex, &SolveOptions::default(), &mut out, 2).unwrap();
        // reference: the inverse by faer's LU on each (variant, line), then D − x Z y
        for v in 0..nv {
            for k in 0..nf {
                let cm = Mat::<c64>::from_fn(m, m, |i, j| {
                    c[(k * m + i) * m + j]
                        + if i == j {
                            g[(v * nf + k) * m + j]
                        } else {
                            c64::new(0.0, 0.0)
                        }
                });
                let z = cm.partial_piv_lu().inverse();
                let xm = Mat::<c64>::from_fn(p, m, |i, j| x[(k * p + i) * m + j]);
                let ym = Mat::<c64>::from_fn(m, q, |i, j| y[(k * m + i) * q + j]);
                let want = &xm * &z * &ym;
                for i in 0..p {
                    for j in 0..q {
                        let w = d[(k * p + i) * q + j] - want[(i, j)];
                        let got = out[((v * nf + k) * p + i) * q + j];
                        assert!((got - w).norm() < 1e-10 * w.norm().max(1.0));
                    }
                }
            }
        }
    }

    #[test]
    fn adjoints_refuse_a_singular_line() {
        let (nf, m, p, q) = (3, 4, 1, 1);
        let mut bufs = problem(nf, m, p, q, 11);
        for v in &mut bufs[0][m * m..2 * m * m] {
            *v = c64::new(0.0, 0.0); // line 1: Cc = 0
        }
        let b = blocks(&bufs, nf, m, p, q);
        let z = c64::new(0.0, 0.0);
        let (mut yc, mut a, mut bb) = (
            vec![z; nf * p * q],
            vec![z; nf * p * m],
            vec![z; nf * m * q],
        );
        let e = adjoints(&b, &SolveOptions::default(), &mut yc, &mut a, &mut bb, 2).unwrap_err();
        assert_eq!(e.line(), Some(1));
        assert!(e.to_string().contains("invertible"), "{e}");
    }

    #[test]
    fn adjoints_give_the_derivative() {
        let (nf, m, p, q) = (3, 4, 2, 3);
        let bufs = problem(nf, m, p, q, 7);
        let c = &bufs[0];
        let blocks = blocks(&bufs, nf, m, p, q);
        let z = c64::new(0.0, 0.0);
        let (mut yc, mut a, mut b) = (
            vec![z; nf * p * q],
            vec![z; nf * p * m],
            vec![z; nf * m * q],
        );
        adjoints(
            &blocks,
            &SolveOptions::default(),
            &mut yc,
            &mut a,
            &mut b,
            2,
        )
        .unwrap();
        // perturb Cc[1, 1] of line 2 by h: central difference of Y_C = D − x Cc⁻¹ y
        let (k, j, h) = (2, 1, 1e-6);
        let coupled = |eps: f64| {
            let mut cc = c.clone();
            cc[(k * m + j) * m + j] += c64::new(eps, 0.0);
            let g = vec![z; nf * m];
            let bl = Blocks {
                cc: StackRef::from_slice(&cc, [nf, m, m]),
                ..Blocks {
                    cc: blocks.cc,
                    x: blocks.x,
                    y: blocks.y,
                    d: blocks.d,
                }
            };
            let mut out = vec![z; nf * p * q];
            sweep(
                &bl,
                &VariantFlex::Diagonal(StackRef::from_slice(&g, [1, nf, m])),
                &SolveOptions::default(),
                &mut out,
                1,
            )
            .unwrap();
            out
        };
        let (plus, minus) = (coupled(h), coupled(-h));
        for r in 0..p {
            for s in 0..q {
                let fd = (plus[(k * p + r) * q + s] - minus[(k * p + r) * q + s]) / (2.0 * h);
                let an = a[(k * p + r) * m + j] * b[(k * m + j) * q + s];
                assert!(
                    (fd - an).norm() < 1e-6 * an.norm().max(1e-3),
                    "{fd} vs {an}"
                );
            }
        }
    }
}

#[cfg(test)]
mod timing {
    use super::*;
    use crate::factor::Method;
    use crate::linalg::tests::random_stack;

    /// `cargo test --release -- --ignored sweep_timing --nocapture`
    #[test]
    #[ignore]
    fn sweep_timing() {
        let (nf, m, p, q, nv) = (2048, 30, 1, 2, 50);
        let bufs = super::tests::problem(nf, m, p, q, 1);
        let blocks = super::tests::blocks(&bufs, nf, m, p, q);
        let g = random_stack([nv, nf, m], 5);
        let flex = VariantFlex::Diagonal(StackRef::from_slice(&g, [nv, nf, m]));
        let mut out = vec![c64::new(0.0, 0.0); nv * nf * p * q];
        for method in [Method::Svd, Method::Lu] {
            let opts = SolveOptions {
                method,
                ..Default::default()
            };
            let t = std::time::Instant::now();
            sweep(&blocks, &flex, &opts, &mut out, 1).unwrap();
            let dt = t.elapsed().as_secs_f64();
            println!(
                "{method:?}: {:.2} us per (variant, line), 1 thread",
                dt * 1e6 / (nv * nf) as f64
            );
        }
        // where the time of one line goes: faer's LU alone, then the certified
        // factorisation (LU + 1-norm condition estimate), at m = 30 and 60
        for m in [30usize, 60, 120] {
            let bufs = super::tests::problem(64, m, 1, 1, 9);
            let cc = StackRef::from_slice(&bufs[0], [64, m, m]);
            let mut a = Mat::<c64>::zeros(m, m);
            let mut perm = vec![0usize; m];
            let mut perm_inv = vec![0usize; m];
            let mut buf = faer::dyn_stack::MemBuffer::new(
                faer::linalg::lu::partial_pivoting::factor::lu_in_place_scratch::<usize, c64>(
                    m,
                    m,
                    Par::Seq,
                    Default::default(),
                ),
            );
            let n = 20000;
            let t = std::time::Instant::now();
            for k in 0..n {
                a.copy_from(cc.line(k % 64));
                faer::linalg::lu::partial_pivoting::factor::lu_in_place(
                    a.as_mut(),
                    &mut perm,
                    &mut perm_inv,
                    Par::Seq,
                    faer::dyn_stack::MemStack::new(&mut buf),
                    Default::default(),
                );
            }
            let lu = t.elapsed().as_secs_f64() * 1e6 / n as f64;
            let mut f = Factorizer::new(m, m, 1, SolveOptions::default()).unwrap();
            let t = std::time::Instant::now();
            let mut used_lu = 0;
            for k in 0..n {
                let li = f.factor(cc.line(k % 64), k).unwrap();
                used_lu += (li.used == crate::factor::Used::Lu) as usize;
            }
            let cert = t.elapsed().as_secs_f64() * 1e6 / n as f64;
            let plain_opts = SolveOptions {
                method: Method::Lu,
                ..Default::default()
            };
            let mut f = Factorizer::new(m, m, 1, plain_opts).unwrap();
            let t = std::time::Instant::now();
            for k in 0..n {
                f.factor(cc.line(k % 64), k).unwrap();
            }
            let plain = t.elapsed().as_secs_f64() * 1e6 / n as f64;
            println!(
                "m = {m}: faer LU {lu:.2} us, fbsfast LU {plain:.2} us, certified LU {cert:.2} us \
                 ({used_lu} of {n} by LU)"
            );
        }
    }
}
