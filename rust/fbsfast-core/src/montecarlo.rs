//! Monte Carlo of a coupled FRF under random FRF errors (confidence bands).
//!
//! The kernel form of LM-FBS (eq. 4.12) couples, line by line,
//!
//! ```text
//! Y_C = D − x (Cc + Γ)⁺ y,      G = [ D  x ]  = Σ_S ± P_S Y_S Q_S
//!                                   [ y  Cc ]
//! ```
//!
//! where `P_S` maps the rows of substructure `S`'s FRF block that the query
//! reads (outputs and interface DoFs) to the rows of `G` (`E_o` and the
//! signed Boolean `B` on the rows) and `Q_S` its columns (`E_i`, `Bᵀ`). A
//! random error `δY_S` of the uncertain blocks therefore changes `G` by
//! `Σ_S ± P_S δY_S Q_S`: a scatter-add of each perturbed entry through the
//! two sparse maps ([`Map`]).
//!
//! Each sample draws, per uncertain block and line,
//!
//! ```text
//! δY[k, l] = σ[k, l] z[k, l] + Y[k, l] (s_k ε_k + t_l η_l)
//! ```
//!
//! with `z`, `ε`, `η` independent standard complex circular Gaussians
//! (`E|z|² = 1`): an independent error of variance `σ²` per entry and,
//! optionally, gain (calibration) errors fully correlated along a row
//! (sensor `k`, relative std `s_k`) or a column (excitation `l`, `t_l`).
//! Each (sample, line) is then solved like a coupling line ([`Factorizer`],
//! the policy of every kernel).
//!
//! The random numbers of sample `s` on line `f` come from their own stream,
//! seeded by `(seed, s, f)` — or `(seed, s)` with common random numbers —
//! so the results do not depend on the thread count or the task order.
//! A task is one line with all its samples: the statistics (mean, standard
//! deviation, percentiles of `|Y_C|`) are computed in place without
//! holding every sample, which are written out only when asked for.

use crate::error::{FbsError, Result};
use crate::factor::{Factorizer, SolveOptions};
use crate::parallel::for_each_line;
use crate::scaling::Pow2;
use crate::stack::{all_finite_slice, row_major_mut, LinesMut};
use crate::sweep::{LineBlocks, LineSource};
use crate::workspace;
use faer::linalg::matmul::matmul;
use faer::prelude::ReborrowMut;
use faer::{c64, Accum, Mat, MatMut, MatRef, Par};
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// Where each row (or column) of an uncertain block enters `G`: entry `k`
/// goes to the `G` rows `to[ptr[k]..ptr[k + 1]]` with the weights `w` (a
/// signed Boolean, the sign of a decoupled substructure folded in). `G`'s
/// rows are the `p` outputs then the `m` constraints; its columns the `q`
/// inputs then the `m` constraints.
#[derive(Clone, Debug, Default)]
pub struct Map {
    pub ptr: Vec<usize>,
    pub to: Vec<usize>,
    pub w: Vec<f64>,
}

impl Map {
    fn len(&self) -> usize {
        self.ptr.len().saturating_sub(1)
    }

    fn check(&self, what: &str, bound: usize) -> Result<()> {
        let ok_ptr = !self.ptr.is_empty()
            && self.ptr[0] == 0
            && self.ptr.windows(2).all(|p| p[0] <= p[1])
            && *self.ptr.last().unwrap_or(&0) == self.to.len()
            && self.to.len() == self.w.len();
        if !ok_ptr {
            return Err(FbsError::shape(
                what,
                "the map's pointers, targets and weights do not fit",
            ));
        }
        if let Some(t) = self.to.iter().find(|&&t| t >= bound) {
            return Err(FbsError::shape(
                what,
                format!("target {t} is outside the {bound} rows/columns of the blocks"),
            ));
        }
        if self.w.iter().any(|w| !w.is_finite()) {
            return Err(FbsError::invalid(what, "weights must be finite"));
        }
        Ok(())
    }

    fn targets(&self, k: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let r = self.ptr[k]..self.ptr[k + 1];
        self.to[r.clone()]
            .iter()
            .copied()
            .zip(self.w[r].iter().copied())
    }
}

/// One uncertain FRF block (`r × c` per line) and its error model.
pub struct Uncertain<'a> {
    pub rows: Map,
    pub cols: Map,
    /// Independent part: `σ = √E|δY|²` `(n_lines, r, c)`, C order.
    pub std: Option<&'a [f64]>,
    /// The nominal block `(n_lines, r, c)`, C order (needed by the gains).
    pub nominal: Option<&'a [c64]>,
    /// Relative complex std of a gain error per row `(n_lines, r)`.
    pub row_gain: Option<&'a [f64]>,
    /// Relative complex std of a gain error per column `(n_lines, c)`.
    pub col_gain: Option<&'a [f64]>,
}

impl Uncertain<'_> {
    fn check(&self, k: usize, nf: usize, g_rows: usize, g_cols: usize) -> Result<()> {
        let what = |s: &str| format!("uncertain block {k}: {s}");
        self.rows.check(&what("rows"), g_rows)?;
        self.cols.check(&what("cols"), g_cols)?;
        let (r, c) = (self.rows.len(), self.cols.len());
        let sized = |name: &str, len: Option<usize>, want: usize| -> Result<()> {
            match len {
                Some(l) if l != want => Err(FbsError::shape(
                    what(name),
                    format!("{l} values, expected {want}"),
                )),
                _ => Ok(()),
            }
        };
        sized("std", self.std.map(<[f64]>::len), nf * r * c)?;
        sized("nominal", self.nominal.map(<[c64]>::len), nf * r * c)?;
        sized("row_gain", self.row_gain.map(<[f64]>::len), nf * r)?;
        sized("col_gain", self.col_gain.map(<[f64]>::len), nf * c)?;
        if (self.row_gain.is_some() || self.col_gain.is_some()) && self.nominal.is_none() {
            return Err(FbsError::option(
                what("nominal"),
                "gain errors need the nominal block",
            ));
        }
        for (name, v) in [
            ("std", self.std),
            ("row_gain", self.row_gain),
            ("col_gain", self.col_gain),
        ] {
            if let Some(i) = v.and_then(|v| v.iter().position(|x| !(x.is_finite() && *x >= 0.0))) {
                let line = i / (v.unwrap().len() / nf.max(1)).max(1);
                return Err(FbsError::invalid(
                    &what(name),
                    format!("must be finite and >= 0 (line {line})"),
                ));
            }
        }
        if let Some(h) = self.nominal {
            if !all_finite_slice(h) {
                return Err(FbsError::non_finite(
                    what("nominal"),
                    "is not finite".to_string(),
                    None,
                ));
            }
        }
        Ok(())
    }
}

/// A block's entries as they land in a column-major `G` of leading
/// dimension `ld`: entry `entry[t]` (`k·c + l`) is added at `off[t]` with
/// the weight `w[t]` — the two maps' products, formed once per call.
struct Scatter {
    entry: Vec<usize>,
    off: Vec<usize>,
    w: Vec<f64>,
}

impl Scatter {
    fn of(u: &Uncertain<'_>, ld: usize) -> Scatter {
        let (r, c) = (u.rows.len(), u.cols.len());
        let mut sc = Scatter {
            entry: Vec::new(),
            off: Vec::new(),
            w: Vec::new(),
        };
        for k in 0..r {
            for l in 0..c {
                for (gr, wr) in u.rows.targets(k) {
                    for (gc, wc) in u.cols.targets(l) {
                        sc.entry.push(k * c + l);
                        sc.off.push(gr + gc * ld);
                        sc.w.push(wr * wc);
                    }
                }
            }
        }
        sc
    }
}

/// What a Monte Carlo run computes; `levels` are percent in `[0, 100]`.
pub struct Request<'a> {
    pub n_samples: usize,
    pub seed: u64,
    /// One random pattern per sample for every line (scaled by each line's σ).
    pub common_random_numbers: bool,
    pub levels: &'a [f64],
}

/// Where the statistics go, each C order: `mean` `(nf, p, q)`, `std` and
/// `magnitude_std` `(nf, p, q)`, `percentiles` `(len(levels), nf, p, q)`,
/// `samples` `(n, nf, p, q)` if kept.
pub struct Statistics<'a> {
    pub mean: &'a mut [c64],
    pub std: &'a mut [f64],
    pub magnitude_std: &'a mut [f64],
    pub percentiles: &'a mut [f64],
    pub samples: Option<&'a mut [c64]>,
}

struct Work<S> {
    f: Factorizer,
    /// The line's blocks as read, once per line.
    base: LineBlocks,
    scratch: S,
    /// `G = [[D, x], [y, Cc]]`, column-major, leading dimension `p + m`.
    g: Vec<c64>,
    w: Mat<c64>,
    y: Vec<c64>,
    mag: Vec<f64>,
    sorted: Vec<f64>,
    z: Vec<c64>,
}

/// A standard complex circular Gaussian (`E|z|² = 1`).
fn complex_normal(rng: &mut Xoshiro256PlusPlus) -> c64 {
    let re: f64 = StandardNormal.sample(rng);
    let im: f64 = StandardNormal.sample(rng);
    c64::new(re, im) * std::f64::consts::FRAC_1_SQRT_2
}

/// SplitMix64's finaliser: a bijection of `u64` that scrambles every bit.
fn mix(mut h: u64) -> u64 {
    h = h.wrapping_add(0x9E37_79B9_7F4A_7C15);
    h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 31)
}

/// The stream of sample `s` on line `line`: the key `(seed, s, line)`
/// hashed by nested bijections (`mix(mix(mix(seed) ^ s) ^ line)`), so
/// neighbouring seeds, samples and lines give unrelated streams.
fn stream(seed: u64, s: usize, line: Option<usize>) -> Xoshiro256PlusPlus {
    let h = mix(mix(seed) ^ s as u64);
    let h = mix(h ^ line.map_or(u64::MAX, |l| l as u64));
    Xoshiro256PlusPlus::seed_from_u64(h)
}

/// NumPy's default (`"linear"`) percentile of sorted values.
fn percentile(sorted: &[f64], level: f64) -> f64 {
    let n = sorted.len();
    let pos = level / 100.0 * (n - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    let t = pos - lo as f64;
    sorted[lo] + (sorted[hi] - sorted[lo]) * t
}

/// Monte Carlo statistics of `Y_C` per line (see the module docs).
pub fn monte_carlo<S: LineSource>(
    src: &S,
    parts: &[Uncertain<'_>],
    req: &Request<'_>,
    opts: &SolveOptions,
    out: Statistics<'_>,
    threads: usize,
) -> Result<()> {
    opts.truncation.validate()?;
    let (nf, m, p, q) = src.dims()?;
    let n = req.n_samples;
    if n < 2 {
        return Err(FbsError::invalid("n", "must be at least 2 (samples)"));
    }
    if let Some(l) = req.levels.iter().find(|l| !(0.0..=100.0).contains(*l)) {
        return Err(FbsError::invalid(
            "q",
            format!("(percentile levels) must be in [0, 100], got {l}"),
        ));
    }
    for (k, u) in parts.iter().enumerate() {
        u.check(k, nf, p + m, q + m)?;
    }
    let pq = p * q;
    let nl = req.levels.len();
    if out.mean.len() != nf * pq
        || out.std.len() != nf * pq
        || out.magnitude_std.len() != nf * pq
        || out.percentiles.len() != nl * nf * pq
        || out.samples.as_ref().is_some_and(|s| s.len() != n * nf * pq)
    {
        return Err(FbsError::shape(
            "out",
            "buffers do not match the statistics",
        ));
    }
    if nf == 0 {
        return Ok(());
    }
    let mean = LinesMut::new(out.mean, nf);
    let std = LinesMut::new(out.std, nf);
    let mstd = LinesMut::new(out.magnitude_std, nf);
    let pct = LinesMut::new(out.percentiles, nl * nf);
    let samples = out.samples.map(|s| LinesMut::new(s, n * nf));
    let right = q <= p;
    let zlen = parts
        .iter()
        .map(|u| u.rows.len() * u.cols.len() + u.rows.len() + u.cols.len())
        .max()
        .unwrap_or(0);
    let ld = p + m;
    let scatters: Vec<Scatter> = parts.iter().map(|u| Scatter::of(u, ld)).collect();
    let init = || {
        Ok(Work {
            f: Factorizer::new(m, m, if right { q } else { p }, *opts)?,
            base: LineBlocks::new(m, p, q)?,
            scratch: src.scratch()?,
            g: workspace::cvec(ld * (q + m))?,
            w: if right {
                workspace::mat(m, q)?
            } else {
                workspace::mat(p, m)?
            },
            y: workspace::cvec(pq)?,
            mag: workspace::vec(n * pq, 0.0)?,
            sorted: workspace::vec(n, 0.0)?,
            z: workspace::cvec(zlen)?,
        })
    };
    let minus = c64::new(-1.0, 0.0);
    let zero = c64::new(0.0, 0.0);
    for_each_line(nf, threads, init, |wk, line| {
        wk.base.read(src, &mut wk.scratch, line)?;
        // SAFETY: the driver hands out each line once; the sample slots
        // s·nf + line are this line's only.
        let (mean_l, std_l, mstd_l) = unsafe { (mean.line(line), std.line(line), mstd.line(line)) };
        mean_l.fill(zero);
        std_l.fill(0.0);
        mstd_l.fill(0.0);
        let mut mag_mean = vec![0.0; pq];
        // The statistics are accumulated in units of 2^-e, the power of two
        // of the first sample's largest entry: squared deviations leave
        // float64 beyond about 1e±154, the samples themselves do not. The
        // scaling is exact, so ordinary data gives the same bits.
        let mut unit: Option<Pow2> = None;
        for s in 0..n {
            let Work {
                f,
                base: b,
                g,
                w,
                y,
                mag,
                z,
                ..
            } = wk;
            let mut gm = MatMut::from_column_major_slice_mut(g, ld, q + m);
            gm.rb_mut().get_mut(..p, ..q).copy_from(b.d.as_ref());
            gm.rb_mut().get_mut(..p, q..).copy_from(b.x.as_ref());
            gm.rb_mut().get_mut(p.., ..q).copy_from(b.y.as_ref());
            gm.rb_mut().get_mut(p.., q..).copy_from(b.cc.as_ref());
            let mut rng = stream(req.seed, s, (!req.common_random_numbers).then_some(line));
            for (u, sc) in parts.iter().zip(&scatters) {
                let (r, c) = (u.rows.len(), u.cols.len());
                let at = line * r * c;
                // the draws, always in the same order (independent, rows, columns)
                let ni = if u.std.is_some() { r * c } else { 0 };
                let nr = if u.row_gain.is_some() { r } else { 0 };
                let nc = if u.col_gain.is_some() { c } else { 0 };
                let (zi, zg) = z[..r * c + nr + nc].split_at_mut(r * c);
                let (zr, zc) = zg.split_at_mut(nr);
                match u.std {
                    Some(sd) => {
                        for (v, &sg) in zi.iter_mut().zip(&sd[at..at + r * c]) {
                            *v = complex_normal(&mut rng) * sg;
                        }
                    }
                    None => zi.fill(zero),
                }
                debug_assert!(ni == 0 || ni == zi.len());
                if nr + nc > 0 {
                    for v in zr.iter_mut().chain(zc.iter_mut()) {
                        *v = complex_normal(&mut rng);
                    }
                    // gain errors: δY[k, l] += Y[k, l] (s_k ε_k + t_l η_l)
                    let h = u
                        .nominal
                        .expect("checked: gains come with the nominal block");
                    for k in 0..r {
                        let ek = u.row_gain.map_or(zero, |rg| zr[k] * rg[line * r + k]);
                        for l in 0..c {
                            let el = u.col_gain.map_or(zero, |cg| zc[l] * cg[line * c + l]);
                            zi[k * c + l] += h[at + k * c + l] * (ek + el);
                        }
                    }
                }
                for t in 0..sc.off.len() {
                    g[sc.off[t]] += zi[sc.entry[t]] * sc.w[t];
                }
            }
            let gv = MatRef::from_column_major_slice(g, ld, q + m);
            let cc = gv.get(p.., q..);
            let li = f.factor_uncertified(cc, line)?;
            let what = "D - x @ pinv(Cc) @ y of a sample";
            f.apply_or_refactor(li, cc, line, what, |f| {
                let mut o = row_major_mut(y, p, q);
                o.copy_from(gv.get(..p, ..q));
                if right {
                    f.solve_right(gv.get(p.., ..q), w.as_mut());
                    matmul(o, Accum::Add, gv.get(..p, q..), w.as_ref(), minus, Par::Seq);
                } else {
                    f.solve_left(gv.get(..p, q..), w.as_mut());
                    matmul(o, Accum::Add, w.as_ref(), gv.get(p.., ..q), minus, Par::Seq);
                }
                Ok(all_finite_slice(y))
            })?;
            if let Some(sm) = &samples {
                // SAFETY: slot s·nf + line belongs to this line's task only.
                unsafe { sm.line(s * nf + line) }.copy_from_slice(y);
            }
            if s == 0 {
                unit = Pow2::to_one(y.iter().fold(0.0, |a, v| a.max(v.re.abs()).max(v.im.abs())));
            }
            // Welford updates: the mean and the sums of squared deviations
            let inv = 1.0 / (s + 1) as f64;
            for e in 0..pq {
                let v = unit.map_or(y[e], |u| u.apply_c(y[e]));
                let dm = v - mean_l[e];
                mean_l[e] += dm * inv;
                std_l[e] += (dm.conj() * (v - mean_l[e])).re;
                let a = v.norm();
                mag[s * pq + e] = a;
                let da = a - mag_mean[e];
                mag_mean[e] += da * inv;
                mstd_l[e] += da * (a - mag_mean[e]);
            }
        }
        let nn = n as f64;
        let back = |x: f64| unit.map_or(x, |u| u.inverse().apply(x));
        for e in 0..pq {
            mean_l[e] = unit.map_or(mean_l[e], |u| u.inverse().apply_c(mean_l[e]));
            std_l[e] = back((std_l[e].max(0.0) / nn).sqrt());
            mstd_l[e] = back((mstd_l[e].max(0.0) / nn).sqrt());
            for s in 0..n {
                wk.sorted[s] = wk.mag[s * pq + e];
            }
            wk.sorted.sort_unstable_by(f64::total_cmp);
            for (j, &lv) in req.levels.iter().enumerate() {
                // SAFETY: slot j·nf + line is this line's only.
                let dst = unsafe { pct.line(j * nf + line) };
                dst[e] = back(percentile(&wk.sorted, lv));
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::tests::random_stack;
    use crate::stack::StackRef;
    use crate::sweep::Blocks;

    fn identity_map(n: usize, offset: usize) -> Map {
        Map {
            ptr: (0..=n).collect(),
            to: (offset..offset + n).collect(),
            w: vec![1.0; n],
        }
    }

    /// mean, std, magnitude std, percentiles, samples
    type Run = (Vec<c64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<c64>);

    struct Case {
        bufs: [Vec<c64>; 4],
        nf: usize,
        m: usize,
        p: usize,
        q: usize,
    }

    fn case(nf: usize, m: usize, p: usize, q: usize) -> Case {
        let mut c = random_stack([nf, m, m], 5);
        for k in 0..nf {
            for j in 0..m {
                c[(k * m + j) * m + j] += c64::new(4.0 * m as f64, 0.0);
            }
        }
        Case {
            bufs: [
                c,
                random_stack([nf, p, m], 6),
                random_stack([nf, m, q], 7),
                random_stack([nf, p, q], 8),
            ],
            nf,
            m,
            p,
            q,
        }
    }

    fn run(cs: &Case, parts: &[Uncertain<'_>], n: usize, crn: bool, threads: usize) -> Run {
        let (nf, m, p, q) = (cs.nf, cs.m, cs.p, cs.q);
        let b = Blocks {
            cc: StackRef::from_slice(&cs.bufs[0], [nf, m, m]),
            x: StackRef::from_slice(&cs.bufs[1], [nf, p, m]),
            y: StackRef::from_slice(&cs.bufs[2], [nf, m, q]),
            d: StackRef::from_slice(&cs.bufs[3], [nf, p, q]),
        };
        let levels = [2.5, 50.0, 97.5];
        let req = Request {
            n_samples: n,
            seed: 11,
            common_random_numbers: crn,
            levels: &levels,
        };
        let pq = nf * p * q;
        let mut mean = vec![c64::new(0.0, 0.0); pq];
        let (mut sd, mut ms, mut pc) = (vec![0.0; pq], vec![0.0; pq], vec![0.0; 3 * pq]);
        let mut smp = vec![c64::new(0.0, 0.0); n * pq];
        let out = Statistics {
            mean: &mut mean,
            std: &mut sd,
            magnitude_std: &mut ms,
            percentiles: &mut pc,
            samples: Some(&mut smp),
        };
        let opts = SolveOptions {
            method: crate::factor::Method::Lu,
            ..Default::default()
        };
        monte_carlo(&b, parts, &req, &opts, out, threads).unwrap();
        (mean, sd, ms, pc, smp)
    }

    /// An error on the D block only (outputs × inputs, no interface DoF)
    /// enters `Y_C` one to one: the statistics are those of the draws.
    #[test]
    fn an_error_outside_the_interface_passes_through() {
        let cs = case(3, 4, 2, 3);
        let (nf, p, q) = (3, 2, 3);
        let sigma: Vec<f64> = (0..nf * p * q).map(|i| 0.1 + 0.01 * i as f64).collect();
        let part = Uncertain {
            rows: identity_map(p, 0),
            cols: identity_map(q, 0),
            std: Some(&sigma),
            nominal: None,
            row_gain: None,
            col_gain: None,
        };
        let n = 20_000;
        let (mean, sd, _, _, smp) = run(&cs, &[part], n, false, 2);
        // the nominal coupling: the zero-std run's samples
        let zero = vec![0.0; nf * p * q];
        let none = Uncertain {
            rows: identity_map(p, 0),
            cols: identity_map(q, 0),
            std: Some(&zero),
            nominal: None,
            row_gain: None,
            col_gain: None,
        };
        let (m0, s0, _, _, smp0) = run(&cs, &[none], 2, false, 1);
        assert!(s0.iter().all(|&v| v == 0.0));
        assert_eq!(smp0[..nf * p * q], m0[..]);
        for e in 0..nf * p * q {
            let err = (mean[e] - m0[e]).norm();
            assert!(err < 5.0 * sigma[e] / (n as f64).sqrt(), "mean {e}: {err}");
            let rel = sd[e] / sigma[e] - 1.0;
            assert!(rel.abs() < 5.0 / (n as f64).sqrt(), "std {e}: {rel}");
            // each sample is the nominal plus its own draw: finite, distinct
            assert!(smp[e] != smp[nf * p * q + e]);
        }
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let cs = case(7, 5, 3, 2);
        let (nf, m, p) = (7, 5, 3);
        // an uncertain block on the outputs and the interface rows, interface columns
        let rows = Map {
            ptr: (0..=p + m).collect(),
            to: (0..p + m).collect(),
            w: (0..p + m)
                .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
                .collect(),
        };
        let sigma: Vec<f64> = (0..nf * (p + m) * m)
            .map(|i| 0.05 + 1e-3 * i as f64)
            .collect();
        let nominal = random_stack([nf, p + m, m], 9);
        let rg: Vec<f64> = vec![0.02; nf * (p + m)];
        let cg: Vec<f64> = vec![0.03; nf * m];
        let part = || Uncertain {
            rows: rows.clone(),
            cols: identity_map(m, 2),
            std: Some(&sigma),
            nominal: Some(&nominal),
            row_gain: Some(&rg),
            col_gain: Some(&cg),
        };
        for crn in [false, true] {
            let a = run(&cs, &[part()], 50, crn, 1);
            let b = run(&cs, &[part()], 50, crn, 3);
            assert_eq!(a.0, b.0);
            assert_eq!(a.1, b.1);
            assert_eq!(a.3, b.3);
            assert_eq!(a.4, b.4);
            // percentiles are ordered
            let pq = a.1.len();
            for e in 0..pq {
                assert!(a.3[e] <= a.3[pq + e] && a.3[pq + e] <= a.3[2 * pq + e]);
            }
        }
    }

    /// Every block and σ times `2^±996` (about 1e±300): the statistics
    /// are the unit-scale ones times the same power of two (issue 31: the
    /// squared deviations under- or overflowed beyond about 1e±154).
    #[test]
    fn statistics_are_homogeneous_over_the_whole_range() {
        let (nf, m, p, q) = (3, 4, 2, 3);
        let cs = case(nf, m, p, q);
        let sigma: Vec<f64> = (0..nf * (p + m) * m)
            .map(|i| 0.05 + 1e-3 * i as f64)
            .collect();
        // the outputs and interface rows × the interface columns
        fn part(p: usize, m: usize, q: usize, sg: &[f64]) -> Uncertain<'_> {
            Uncertain {
                rows: identity_map(p + m, 0),
                cols: identity_map(m, q),
                std: Some(sg),
                nominal: None,
                row_gain: None,
                col_gain: None,
            }
        }
        let r0 = run(&cs, &[part(p, m, q, &sigma)], 200, false, 1);
        assert!(r0.1.iter().all(|&v| v > 0.0));
        for e in [-996, 996] {
            let k = Pow2(e);
            let scaled = Case {
                bufs: cs
                    .bufs
                    .clone()
                    .map(|b| b.iter().map(|&z| k.apply_c(z)).collect()),
                ..cs
            };
            let sg: Vec<f64> = sigma.iter().map(|&v| k.apply(v)).collect();
            let r = run(&scaled, &[part(p, m, q, &sg)], 200, false, 1);
            let close = |a: f64, b: f64| (k.inverse().apply(a) - b).abs() <= 1e-12 * b.abs();
            for i in 0..r0.0.len() {
                let back = k.inverse().apply_c(r.0[i]);
                assert!(
                    (back - r0.0[i]).norm() <= 1e-12 * r0.0[i].norm(),
                    "mean {e} {i}"
                );
                assert!(
                    close(r.1[i], r0.1[i]),
                    "std {e} {i}: {} {}",
                    r.1[i],
                    r0.1[i]
                );
                assert!(close(r.2[i], r0.2[i]), "|Y| std {e} {i}");
            }
            for i in 0..r0.3.len() {
                assert!(close(r.3[i], r0.3[i]), "percentile {e} {i}");
            }
        }
    }

    #[test]
    fn neighbouring_keys_give_unrelated_streams() {
        use rand_xoshiro::rand_core::RngCore;
        let mut seen = std::collections::HashSet::new();
        for seed in 0..8u64 {
            for s in 0..8 {
                for line in [None, Some(0), Some(1), Some(7)] {
                    assert!(seen.insert(stream(seed, s, line).next_u64()));
                }
            }
        }
    }

    #[test]
    fn bad_maps_and_values_are_named() {
        let cs = case(2, 3, 1, 1);
        let bad = Map {
            ptr: vec![0, 1],
            to: vec![9],
            w: vec![1.0],
        };
        let sd = vec![0.1; 2];
        let part = Uncertain {
            rows: bad,
            cols: identity_map(1, 0),
            std: Some(&sd),
            nominal: None,
            row_gain: None,
            col_gain: None,
        };
        let b = Blocks {
            cc: StackRef::from_slice(&cs.bufs[0], [2, 3, 3]),
            x: StackRef::from_slice(&cs.bufs[1], [2, 1, 3]),
            y: StackRef::from_slice(&cs.bufs[2], [2, 3, 1]),
            d: StackRef::from_slice(&cs.bufs[3], [2, 1, 1]),
        };
        let req = Request {
            n_samples: 4,
            seed: 0,
            common_random_numbers: false,
            levels: &[50.0],
        };
        let mut mean = vec![c64::new(0.0, 0.0); 2];
        let (mut s1, mut s2, mut s3) = (vec![0.0; 2], vec![0.0; 2], vec![0.0; 2]);
        let out = Statistics {
            mean: &mut mean,
            std: &mut s1,
            magnitude_std: &mut s2,
            percentiles: &mut s3,
            samples: None,
        };
        let e = monte_carlo(&b, &[part], &req, &SolveOptions::default(), out, 1).unwrap_err();
        assert!(e.to_string().contains("rows"), "{e}");
    }
}
