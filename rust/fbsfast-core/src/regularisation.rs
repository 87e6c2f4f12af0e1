//! Regularised inversion of one line: filter factors and the choice of
//! their parameter (inverse source identification, component TPA).
//!
//! With the thin SVD `H = U Σ Vᴴ` of a line's transfer matrix (indicators ×
//! forces) and the projections `β = Uᴴ u` of the operating responses, every
//! regularised solution is `x = V diag(φᵢ/σᵢ) β` with filter factors
//!
//! - truncated SVD of rank `r`: `φᵢ = 1` for `i < r`, else 0 (eq. 4.25);
//! - Tikhonov with parameter `λ` (`min ‖Hx − u‖² + λ²‖x‖²`):
//!   `φᵢ = σᵢ² / (σᵢ² + λ²)`.
//!
//! Everything a parameter choice needs then depends only on `σᵢ`, the power
//! `pᵢ = Σ_cases |βᵢ|²` along each left singular vector (for a CSD input
//! `pᵢ = (Uᴴ S U)ᵢᵢ`) and the power `r⊥` of the responses outside the range
//! of `U`:
//!
//! - residual `ρ² = r⊥ + Σ (1 − φᵢ)² pᵢ`, solution norm `η² = Σ φᵢ² pᵢ/σᵢ²`;
//! - generalised cross-validation `G = ρ² / (m − Σ φᵢ)²` (Golub, Heath and
//!   Wahba 1979), `m` the number of indicator channels;
//! - the L-curve corner: the largest curvature of `(log ρ, log η)`, in closed
//!   form for Tikhonov (Hansen, *Regularization Tools*, `lcfun`); TSVD keeps
//!   the singular values above the Tikhonov corner's `λ`;
//! - the discrepancy principle (Morozov): the most regularised solution
//!   whose residual is within a given noise norm, `ρ ≤ τ δ`.
//!
//! The functions here are pure and per line; [`crate::inverse`] runs them
//! across lines.

/// Which filter factors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filter {
    /// Truncated SVD: keep the `r` largest singular values.
    Tsvd,
    /// Tikhonov: `σ² / (σ² + λ²)`.
    Tikhonov,
}

/// How the parameter of every line is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Choice {
    /// Keep singular values above `rtol · σ_max` (numpy's `pinv` rule).
    Cutoff(f64),
    /// The parameter given per line: `λ` (Tikhonov) or the rank (TSVD, as f64).
    Fixed,
    /// Generalised cross-validation.
    Gcv,
    /// The corner of the L-curve.
    LCurve,
    /// Residual norm within the target given per line (`τ δ`).
    Discrepancy,
    /// The singular values above the `λ` given per line, at least one (a
    /// Tikhonov `λ` for a Tikhonov filter): the TSVD rank at a Tikhonov
    /// parameter, which is how a TSVD takes the L-curve corner, per line and
    /// per band alike.
    Above,
}

/// A discrete L-curve's points closer than this fraction of its extent are not a corner ([`menger_corner`]).
pub const MENGER_FLOOR: f64 = 1e-6;

/// The Tikhonov grid of a band choice starts here when none is given (`λ / σ_max`).
pub const BAND_GRID_MIN: f64 = 1e-10;

/// The Tikhonov parameters searched, relative to each line's `σ_max`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    /// Smallest `λ / σ_max` searched; `0` — four decades below the line's
    /// smallest usable singular value (Hansen's range starts at `σ_min`,
    /// which biases a well-conditioned line: there the best `λ` is below
    /// every `σ`), and never below `16 ε σ_max`.
    pub min_ratio: f64,
    /// Points, log-spaced.
    pub n: usize,
}

impl Default for Grid {
    fn default() -> Self {
        Self {
            min_ratio: 0.0,
            n: 200,
        }
    }
}

/// A regularisation rule for every line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Regularisation {
    pub filter: Filter,
    pub choice: Choice,
    pub grid: Grid,
}

/// What the inversion of one line used and found.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LineChoice {
    /// `λ` (Tikhonov) or the rank (TSVD).
    pub parameter: f64,
    /// Singular values kept (TSVD) or with `φ > ½` (Tikhonov).
    pub rank: usize,
    /// `Σ φᵢ`: the effective number of identified forces.
    pub effective_rank: f64,
    /// Residual norm `ρ`.
    pub residual: f64,
    /// Solution norm `η`.
    pub norm: f64,
    /// The criterion at the choice (GCV value, curvature, or `ρ − target`).
    pub criterion: f64,
}

/// The spectral data of one line: `σ` (non-increasing), `p`, `r⊥` and `m`.
#[derive(Clone, Copy, Debug)]
pub struct Spectrum<'a> {
    pub s: &'a [f64],
    pub p: &'a [f64],
    pub outside: f64,
    pub m: usize,
}

/// How far below `σ_min` the Tikhonov search starts (per-line grid).
pub const BELOW_SMIN: f64 = 1e-4;

/// Below this fraction of `σ_max` a singular value counts as zero.
pub const ZERO_RATIO: f64 = 16.0 * f64::EPSILON;

impl Spectrum<'_> {
    fn smax(&self) -> f64 {
        self.s.first().copied().unwrap_or(0.0)
    }

    /// Singular values that can be inverted at all.
    pub fn usable(&self) -> usize {
        let floor = ZERO_RATIO * self.smax();
        self.s.iter().take_while(|&&v| v > floor && v > 0.0).count()
    }

    /// `(ρ², η², Σφ)` of the filter factors `phi(i)`.
    fn sums(&self, phi: impl Fn(usize) -> f64) -> (f64, f64, f64) {
        let mut rho2 = self.outside;
        let (mut eta2, mut dof) = (0.0, 0.0);
        for i in 0..self.s.len() {
            let f = phi(i);
            rho2 += (1.0 - f) * (1.0 - f) * self.p[i];
            if f > 0.0 {
                eta2 += f * f * self.p[i] / (self.s[i] * self.s[i]);
            }
            dof += f;
        }
        (rho2.max(0.0), eta2, dof)
    }

    /// The Tikhonov filter factor of singular value `i` (of `usable`) at
    /// `λ`: 0 for a numerically zero one, whatever `λ` — a rank-deficient
    /// line's exact Tikhonov solution tends to the minimum-norm (`pinv`)
    /// one as `λ → 0`, and at `λ = 0` it is that solution.
    fn tikhonov_phi(&self, i: usize, usable: usize, lam: f64) -> f64 {
        if i >= usable {
            return 0.0;
        }
        let s2 = self.s[i] * self.s[i];
        s2 / (s2 + lam * lam)
    }

    fn tikhonov(&self, lam: f64) -> (f64, f64, f64) {
        self.tikhonov_at(self.usable(), lam)
    }

    /// [`Self::tikhonov`] with [`Self::usable`] given (a search evaluates many `λ`).
    fn tikhonov_at(&self, usable: usize, lam: f64) -> (f64, f64, f64) {
        self.sums(|i| self.tikhonov_phi(i, usable, lam))
    }

    fn tsvd(&self, r: usize) -> (f64, f64, f64) {
        self.sums(|i| if i < r { 1.0 } else { 0.0 })
    }

    fn gcv(&self, rho2: f64, dof: f64) -> f64 {
        let t = self.m as f64 - dof;
        if t <= 1e-12 * self.m as f64 {
            f64::INFINITY
        } else {
            rho2 / (t * t)
        }
    }

    /// The Tikhonov parameters searched for this line.
    pub fn lambdas(&self, grid: &Grid) -> Vec<f64> {
        let smax = self.smax();
        let lo = if grid.min_ratio > 0.0 {
            grid.min_ratio * smax
        } else {
            let u = self.usable();
            (if u > 0 {
                self.s[u - 1] * BELOW_SMIN
            } else {
                smax
            })
            .max(ZERO_RATIO * smax)
        };
        log_space(lo, smax, grid.n.max(2))
    }

    /// Tikhonov curvature of the L-curve at `lam` (Hansen's `lcfun`).
    fn curvature(&self, usable: usize, lam: f64) -> f64 {
        let (mut eta2, mut rho2) = (0.0, self.outside);
        let (mut phi, mut psi, mut dphi, mut dpsi) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..self.s.len() {
            let s2 = self.s[i] * self.s[i];
            if i >= usable {
                rho2 += self.p[i];
                continue;
            }
            let f = s2 / (s2 + lam * lam);
            let cf = 1.0 - f;
            let xi2 = self.p[i] / s2;
            let f1 = -2.0 * f * cf / lam;
            let f2 = -f1 * (3.0 - 4.0 * f) / lam;
            eta2 += f * f * xi2;
            rho2 += cf * cf * self.p[i];
            phi += f * f1 * xi2;
            psi += cf * f1 * self.p[i];
            dphi += (f1 * f1 + f * f2) * xi2;
            dpsi += (-f1 * f1 + cf * f2) * self.p[i];
        }
        let (eta, rho) = (eta2.sqrt(), rho2.sqrt());
        if eta <= 0.0 || rho <= 0.0 {
            return f64::NEG_INFINITY;
        }
        let deta = phi / eta;
        let drho = -psi / rho;
        let ddeta = dphi / eta - deta * (deta / eta);
        let ddrho = -dpsi / rho - drho * (drho / rho);
        let (dle, dlr) = (deta / eta, drho / rho);
        let ddle = ddeta / eta - dle * dle;
        let ddlr = ddrho / rho - dlr * dlr;
        let den = (dlr * dlr + dle * dle).powf(1.5);
        if den <= 0.0 {
            return f64::NEG_INFINITY;
        }
        // Hansen's `lcfun` returns the negative of this (for a minimiser)
        (dlr * ddle - ddlr * dle) / den
    }

    fn report(
        &self,
        parameter: f64,
        (rho2, eta2, dof): (f64, f64, f64),
        rank: usize,
        criterion: f64,
    ) -> LineChoice {
        LineChoice {
            parameter,
            rank,
            effective_rank: dof,
            residual: rho2.sqrt(),
            norm: eta2.sqrt(),
            criterion,
        }
    }

    fn tikhonov_rank(&self, lam: f64) -> usize {
        self.s.iter().take_while(|&&v| v > lam && v > 0.0).count()
    }

    /// The TSVD rank at the Tikhonov parameter `lam`: the singular values
    /// above it, at least one (of the usable ones).
    fn rank_above(&self, lam: f64) -> usize {
        let usable = self.usable();
        self.tikhonov_rank(lam).clamp(1.min(usable), usable)
    }

    /// Choose the parameter of this line. `given` is the fixed parameter
    /// (`Choice::Fixed`) or the residual target `τ δ` (`Choice::Discrepancy`).
    pub fn choose(&self, reg: &Regularisation, given: f64) -> LineChoice {
        let usable = self.usable();
        match (reg.filter, reg.choice) {
            (_, Choice::Cutoff(rtol)) => {
                // numpy's rule exactly (not capped at `usable`), never a zero
                let cut = rtol * self.smax();
                let r = self.s.iter().take_while(|&&v| v > cut && v > 0.0).count();
                self.report(r as f64, self.tsvd(r), r, f64::NAN)
            }
            (Filter::Tsvd, Choice::Fixed) => {
                let r = (given.max(0.0) as usize).min(usable);
                self.report(r as f64, self.tsvd(r), r, f64::NAN)
            }
            (Filter::Tsvd, Choice::Above) => {
                let r = self.rank_above(given.max(0.0));
                self.report(r as f64, self.tsvd(r), r, f64::NAN)
            }
            (Filter::Tikhonov, Choice::Fixed | Choice::Above) => {
                let lam = given.max(0.0);
                self.report(lam, self.tikhonov(lam), self.tikhonov_rank(lam), f64::NAN)
            }
            (Filter::Tsvd, Choice::Gcv) => {
                let best = (1..=usable)
                    .map(|r| {
                        let t = self.tsvd(r);
                        (r, self.gcv(t.0, t.2))
                    })
                    .filter(|(_, g)| g.is_finite())
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                match best {
                    Some((r, g)) => self.report(r as f64, self.tsvd(r), r, g),
                    None => self.report(usable as f64, self.tsvd(usable), usable, f64::INFINITY),
                }
            }
            (Filter::Tikhonov, Choice::Gcv) => {
                let lams = self.lambdas(&reg.grid);
                let (lam, g) = lams
                    .iter()
                    .map(|&l| {
                        let t = self.tikhonov_at(usable, l);
                        (l, self.gcv(t.0, t.2))
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap_or((0.0, f64::INFINITY));
                self.report(lam, self.tikhonov(lam), self.tikhonov_rank(lam), g)
            }
            (Filter::Tikhonov, Choice::LCurve) => {
                let (lam, k) = self.tikhonov_corner(&reg.grid);
                self.report(lam, self.tikhonov(lam), self.tikhonov_rank(lam), k)
            }
            (Filter::Tsvd, Choice::LCurve) => {
                // the rank at the corner of the Tikhonov curve: the discrete
                // TSVD curve's own corner is unreliable (its few points bend
                // where noise puts them; Hansen, Rank-Deficient and Discrete
                // Ill-Posed Problems, §7.5)
                let (lam, k) = self.tikhonov_corner(&reg.grid);
                let r = self.rank_above(lam);
                self.report(r as f64, self.tsvd(r), r, k)
            }
            (Filter::Tsvd, Choice::Discrepancy) => {
                let target2 = given * given;
                let r = (0..=usable)
                    .find(|&r| self.tsvd(r).0 <= target2)
                    .unwrap_or(usable);
                let t = self.tsvd(r);
                self.report(r as f64, t, r, t.0.sqrt() - given)
            }
            (Filter::Tikhonov, Choice::Discrepancy) => {
                let lam = self.discrepancy_lambda(given, &reg.grid);
                let t = self.tikhonov(lam);
                self.report(lam, t, self.tikhonov_rank(lam), t.0.sqrt() - given)
            }
        }
    }

    /// The Tikhonov L-curve corner: the `λ` of largest curvature on the grid, and the curvature.
    fn tikhonov_corner(&self, grid: &Grid) -> (f64, f64) {
        let lams = self.lambdas(grid);
        let usable = self.usable();
        lams.iter()
            .map(|&l| (l, self.curvature(usable, l)))
            .filter(|(_, k)| k.is_finite())
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((lams[0], f64::NAN))
    }

    /// The largest `λ` whose residual is within `target` (bisection on
    /// `log λ`: `ρ(λ)` grows with `λ`); the smallest `λ` searched if no `λ`
    /// reaches it, the largest if every `λ` does.
    fn discrepancy_lambda(&self, target: f64, grid: &Grid) -> f64 {
        let lams = self.lambdas(grid);
        let (lo, hi) = (lams[0], self.smax() * 1e3);
        let t2 = target * target;
        let usable = self.usable();
        if self.tikhonov_at(usable, lo).0 > t2 {
            return lo;
        }
        if self.tikhonov_at(usable, hi).0 <= t2 {
            return hi;
        }
        let (mut a, mut b) = (lo.ln(), hi.ln());
        for _ in 0..100 {
            let c = 0.5 * (a + b);
            if self.tikhonov_at(usable, c.exp()).0 <= t2 {
                a = c;
            } else {
                b = c;
            }
            if b - a < 1e-10 {
                break;
            }
        }
        a.exp()
    }

    /// The filter factor of singular value `i` at the chosen parameter.
    pub fn filter(&self, reg: &Regularisation, chosen: &LineChoice, i: usize) -> f64 {
        let tikhonov = reg.filter == Filter::Tikhonov && !matches!(reg.choice, Choice::Cutoff(_));
        if tikhonov {
            self.tikhonov_phi(i, self.usable(), chosen.parameter)
        } else if i < chosen.rank {
            1.0
        } else {
            0.0
        }
    }

    /// The criterion curves on the common grid (band choice): for Tikhonov
    /// `λ_j = grid_j σ_max`, for TSVD ranks `1..=n_grid`; `(ρ², η², Σφ)` at each.
    pub fn curves(
        &self,
        reg: &Regularisation,
        rho2: &mut [f64],
        eta2: &mut [f64],
        dof: &mut [f64],
    ) {
        let n = rho2.len();
        match reg.filter {
            Filter::Tikhonov => {
                let smax = self.smax();
                let usable = self.usable();
                let ratios = log_space(reg.grid.min_ratio.max(f64::MIN_POSITIVE), 1.0, n);
                for (j, t) in ratios.iter().enumerate() {
                    let v = self.tikhonov_at(usable, t * smax);
                    (rho2[j], eta2[j], dof[j]) = v;
                }
            }
            Filter::Tsvd => {
                for j in 0..n {
                    let v = self.tsvd((j + 1).min(self.usable()));
                    (rho2[j], eta2[j], dof[j]) = v;
                }
            }
        }
    }
}

/// The per-line criterion curves of a band choice: `(ρ², η², Σφ)` on a
/// common grid, `(n_lines, 3, n_grid)` row-major, with each line's `σ_max`.
/// The curves and `σ_max` are in each line's own units, `(h, u)` per line in
/// `exponents` (`H_s = 2^h H`, `u_s = 2^u u`: `ρ² = 2^{−2u} ρ_s²`, `η² =
/// 2^{2(h−u)} η_s²`); an empty `exponents` means true units.
#[derive(Clone, Copy, Debug)]
pub struct BandCurves<'a> {
    pub curves: &'a [f64],
    pub n_grid: usize,
    pub sigma_max: &'a [f64],
    pub exponents: &'a [i32],
}

/// `x · 2^e` for any exponent (steps of `2^±1000`, each exact): no
/// intermediate overflow or underflow that the result itself does not have.
pub fn ldexp(mut x: f64, mut e: i32) -> f64 {
    while e > 1000 {
        x *= 2f64.powi(1000);
        e -= 1000;
    }
    while e < -1000 {
        x *= 2f64.powi(-1000);
        e += 1000;
    }
    x * 2f64.powi(e)
}

/// How a band choice searches: the rule of the pass that writes the curves
/// (a TSVD's L-curve reads the Tikhonov curve: its corner `λ`, then the rank
/// above it, the per-line rule), and its grid.
pub fn band_search(reg: &Regularisation, rank_max: usize) -> (Regularisation, usize) {
    let tikhonov_curves = reg.filter == Filter::Tikhonov || reg.choice == Choice::LCurve;
    let min_ratio = if reg.grid.min_ratio > 0.0 {
        reg.grid.min_ratio
    } else {
        BAND_GRID_MIN
    };
    let search = Regularisation {
        filter: if tikhonov_curves {
            Filter::Tikhonov
        } else {
            Filter::Tsvd
        },
        choice: reg.choice,
        grid: Grid {
            min_ratio,
            n: reg.grid.n,
        },
    };
    let n_grid = if tikhonov_curves {
        reg.grid.n.max(2)
    } else {
        rank_max.max(1)
    };
    (search, n_grid)
}

/// One parameter per band from the per-line curves, spread back to the
/// lines: returns the rule and the per-line parameter of the pass that
/// solves (`λ = t σ_max` of each line, in the units of `σ_max`, for a
/// Tikhonov filter and for a TSVD's L-curve, else a rank). The band's criterion is the sum of its
/// lines' GCV functions, or the L-curve / discrepancy of the summed curves.
/// `band[line]` is the band of each line, `m` the indicator count, `target`
/// the per-line residual target `τ δ` of a discrepancy choice.
pub fn band_parameters(
    reg: &Regularisation,
    search: &Regularisation,
    curves: &BandCurves<'_>,
    band: &[usize],
    m: usize,
    target: Option<&[f64]>,
) -> (Regularisation, Vec<f64>) {
    let ng = curves.n_grid;
    let nb = band.iter().copied().max().map_or(0, |b| b + 1);
    let mut sums = vec![0.0; nb * 3 * ng];
    let mut gcv = vec![0.0; nb * ng];
    let mut target2 = vec![0.0; nb];
    // each band's sums in its own units, 2^{-2U} for ρ² and 2^{2D} for η²
    // (U the smallest `u` of its lines, D the largest `h − u`): the lines'
    // true values may be beyond the range, their sums relative to the
    // band's largest are not
    let exps = |line: usize| match curves.exponents {
        [] => (0, 0),
        e => (e[2 * line], e[2 * line + 1]),
    };
    let (mut big_u, mut big_d) = (vec![i32::MAX; nb], vec![i32::MIN; nb]);
    for (line, &b) in band.iter().enumerate() {
        let (h, u) = exps(line);
        big_u[b] = big_u[b].min(u);
        big_d[b] = big_d[b].max(h - u);
    }
    for (line, &b) in band.iter().enumerate() {
        let (h, u) = exps(line);
        let (er, ee) = (2 * (big_u[b] - u), 2 * (h - u - big_d[b]));
        let c = &curves.curves[line * 3 * ng..(line + 1) * 3 * ng];
        let (rho2, eta2, dof) = (&c[..ng], &c[ng..2 * ng], &c[2 * ng..]);
        let dst = &mut sums[b * 3 * ng..(b + 1) * 3 * ng];
        for j in 0..ng {
            let r2 = ldexp(rho2[j], er);
            dst[j] += r2;
            dst[ng + j] += ldexp(eta2[j], ee);
            let t = m as f64 - dof[j];
            gcv[b * ng + j] += if t > 1e-12 * m as f64 {
                r2 / (t * t)
            } else {
                f64::INFINITY
            };
        }
        if let Some(t) = target {
            let tb = ldexp(t[line], big_u[b]);
            target2[b] += tb * tb;
        }
    }
    let tikhonov = search.filter == Filter::Tikhonov;
    let chosen: Vec<usize> = (0..nb)
        .map(|b| {
            let rho2 = &sums[b * 3 * ng..b * 3 * ng + ng];
            let eta2 = &sums[b * 3 * ng + ng..b * 3 * ng + 2 * ng];
            match reg.choice {
                Choice::Discrepancy => {
                    let ok = |j: &usize| rho2[*j] <= target2[b];
                    if tikhonov {
                        // the largest λ within the target
                        (0..ng).rev().find(ok).unwrap_or(0)
                    } else {
                        // the smallest rank within it
                        (0..ng).find(ok).unwrap_or(ng - 1)
                    }
                }
                Choice::LCurve => {
                    let log = |v: f64| 0.5 * v.max(f64::MIN_POSITIVE).ln();
                    let x: Vec<f64> = rho2.iter().map(|&v| log(v)).collect();
                    let y: Vec<f64> = eta2.iter().map(|&v| log(v)).collect();
                    menger_corner(&x, &y)
                }
                // GCV (the other choices do not reach a band search)
                _ => {
                    let g = &gcv[b * ng..(b + 1) * ng];
                    (0..ng)
                        .min_by(|&i, &j| {
                            let (a, c) = (g[i], g[j]);
                            a.partial_cmp(&c).unwrap_or(if a.is_nan() {
                                std::cmp::Ordering::Greater
                            } else {
                                std::cmp::Ordering::Less
                            })
                        })
                        .unwrap_or(0)
                }
            }
        })
        .collect();
    let ratios = log_space(search.grid.min_ratio.max(f64::MIN_POSITIVE), 1.0, ng);
    let values = band
        .iter()
        .enumerate()
        .map(|(line, &b)| {
            if tikhonov {
                ratios[chosen[b]] * curves.sigma_max[line]
            } else {
                (chosen[b] + 1) as f64
            }
        })
        .collect();
    let choice = if reg.filter == Filter::Tsvd && tikhonov {
        Choice::Above
    } else {
        Choice::Fixed
    };
    let solve = Regularisation {
        filter: reg.filter,
        choice,
        grid: reg.grid,
    };
    (solve, values)
}

/// The point of largest Menger curvature of a discrete L-curve
/// `(log ρ, log η)` traced with growing `λ` (the corner bends towards the
/// origin); the last point where no curvature is finite. Points closer than
/// [`MENGER_FLOOR`] of the curve's extent to a neighbour are passed over:
/// where the curve is flat (λ far below every σ, or far above) the three
/// points nearly coincide and their curvature is rounding, not shape.
pub fn menger_corner(x: &[f64], y: &[f64]) -> usize {
    let n = x.len();
    let span = |v: &[f64]| {
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| {
                (a.min(t), b.max(t))
            });
        hi - lo
    };
    let floor = MENGER_FLOOR * span(x).max(span(y));
    let mut best = (f64::NEG_INFINITY, None);
    for j in 1..n.saturating_sub(1) {
        let (dx0, dy0) = (x[j] - x[j - 1], y[j] - y[j - 1]);
        let (dx1, dy1) = (x[j + 1] - x[j], y[j + 1] - y[j]);
        let (dx2, dy2) = (x[j + 1] - x[j - 1], y[j + 1] - y[j - 1]);
        let cross = dx0 * dy1 - dy0 * dx1;
        let (a, b, c) = (dx0.hypot(dy0), dx1.hypot(dy1), dx2.hypot(dy2));
        let d = a * b * c;
        let k = if a > floor && b > floor && d > 0.0 {
            2.0 * cross / d
        } else {
            f64::NEG_INFINITY
        };
        if k.is_finite() && k > best.0 {
            best = (k, Some(j));
        }
    }
    best.1.unwrap_or(n.saturating_sub(1))
}

/// `n` log-spaced values from `lo` to `hi` (both included).
pub fn log_space(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if n == 1 || lo >= hi {
        return vec![hi; n.max(1)];
    }
    let (a, b) = (lo.ln(), hi.ln());
    (0..n)
        .map(|j| (a + (b - a) * j as f64 / (n - 1) as f64).exp())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spectrum<'a>(s: &'a [f64], p: &'a [f64]) -> Spectrum<'a> {
        Spectrum {
            s,
            p,
            outside: 0.1,
            m: 10,
        }
    }

    #[test]
    fn tikhonov_residual_grows_with_lambda() {
        let s = [10.0, 3.0, 1.0, 0.1, 0.01];
        let p = [5.0, 2.0, 1.0, 0.5, 0.2];
        let sp = spectrum(&s, &p);
        let mut last = 0.0;
        for l in log_space(1e-4, 100.0, 50) {
            let r = sp.tikhonov(l).0;
            assert!(r >= last);
            last = r;
        }
    }

    #[test]
    fn discrepancy_meets_its_target() {
        let s = [10.0, 3.0, 1.0, 0.1, 0.01];
        let p = [5.0, 2.0, 1.0, 0.5, 0.2];
        let sp = spectrum(&s, &p);
        let reg = Regularisation {
            filter: Filter::Tikhonov,
            choice: Choice::Discrepancy,
            grid: Grid::default(),
        };
        let c = sp.choose(&reg, 1.2);
        assert!((c.residual - 1.2).abs() < 1e-6, "{c:?}");
    }

    #[test]
    fn cutoff_keeps_what_numpy_keeps() {
        let s = [10.0, 1.0, 1e-16];
        let p = [1.0, 1.0, 1.0];
        let sp = spectrum(&s, &p);
        let reg = Regularisation {
            filter: Filter::Tsvd,
            choice: Choice::Cutoff(1e-15),
            grid: Grid::default(),
        };
        assert_eq!(sp.choose(&reg, 0.0).rank, 2);
    }

    #[test]
    fn the_rank_above_a_lambda_is_the_tsvd_lcurve_rule() {
        let s = [10.0, 3.0, 1.0, 0.1, 0.01];
        let p = [5.0, 2.0, 1.0, 0.5, 0.2];
        let sp = spectrum(&s, &p);
        let above = |lam: f64| {
            let reg = Regularisation {
                filter: Filter::Tsvd,
                choice: Choice::Above,
                grid: Grid::default(),
            };
            sp.choose(&reg, lam).rank
        };
        assert_eq!(above(2.0), 2);
        assert_eq!(above(0.5), 3);
        assert_eq!(above(100.0), 1); // at least one
                                     // per line, the L-curve's rank is the rank above its Tikhonov corner
        let lc = Regularisation {
            filter: Filter::Tsvd,
            choice: Choice::LCurve,
            grid: Grid::default(),
        };
        let (lam, _) = sp.tikhonov_corner(&lc.grid);
        assert_eq!(sp.choose(&lc, 0.0).rank, above(lam));
    }

    #[test]
    fn the_menger_corner_is_the_bend_not_the_rounding_of_a_flat_end() {
        // an L: flat in x for small λ (with rounding-level wiggles), then flat in y
        let mut x = Vec::new();
        let mut y = Vec::new();
        for j in 0..20 {
            x.push(1.0 + 1e-13 * ((j * 7919) % 13) as f64);
            y.push(10.0 - 0.5 * j as f64);
        }
        for j in 1..20 {
            x.push(1.0 + 0.5 * j as f64);
            y.push(0.5);
        }
        assert_eq!(menger_corner(&x, &y), 19);
    }

    #[test]
    fn a_band_choice_sums_its_lines() {
        // two lines, one band each and then one band for both: GCV of the sum
        let (ng, m) = (3, 4);
        // (rho2, eta2, dof) per line on a 3-point rank grid
        let curves = [
            4.0, 1.0, 0.5, /* eta2 */ 1.0, 2.0, 3.0, /* dof */ 1.0, 2.0, 3.0, //
            4.0, 3.0, 2.9, /* eta2 */ 1.0, 2.0, 3.0, /* dof */ 1.0, 2.0, 3.0,
        ];
        let reg = Regularisation {
            filter: Filter::Tsvd,
            choice: Choice::Gcv,
            grid: Grid::default(),
        };
        let bc = BandCurves {
            curves: &curves,
            n_grid: ng,
            sigma_max: &[1.0, 1.0],
            exponents: &[],
        };
        // per line: G = rho2 / (m - dof)^2
        let (_, own) = band_parameters(&reg, &reg, &bc, &[0, 1], m, None);
        assert_eq!(own, vec![2.0, 1.0]); // 4/9, 1/4, 1/2 and 4/9, 3/4, 2.9
        let (solve, shared) = band_parameters(&reg, &reg, &bc, &[0, 0], m, None);
        assert_eq!(shared, vec![1.0, 1.0]); // 8/9, 4/4, 3.4
        assert_eq!(solve.choice, Choice::Fixed);
    }
}
