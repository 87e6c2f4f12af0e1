//! The units of one line: every line is solved at unit scale.
//!
//! The transfer matrix and the responses of a line are each multiplied by a
//! power of two that brings their largest entry to about 1 (exact in binary
//! floating point, subnormal inputs included):
//!
//! ```text
//! H_s = 2^a H,   u_s = 2^b u   (a CSD: S_s = 2^{2b} S)
//! σ_s = 2^a σ,   λ_s = 2^a λ,   ρ_s = 2^b ρ,   f = 2^{a−b} f_s   (S_ff = 2^{2(a−b)} S_ff,s)
//! ```
//!
//! so the squares the choice of a parameter forms (`σ²`, `|Uᴴu|²`, `λ²`,
//! `‖f‖²`) stay far from over- and underflow whatever the data's units, and
//! the choice (GCV, L-curve, discrepancy) is the same at every scale. Only
//! the answer, scaled back, may leave the floating-point range: that line is
//! then refused ([`FbsError::Overflow`]), never returned as `inf`.

use super::*;

pub(super) use crate::regularisation::ldexp;

/// The exponent `e` that brings `amax` to about 1 (`amax · 2^e ∈ [0.7, 1.5]`); 0 for zero data.
fn to_one(amax: f64) -> i32 {
    Pow2::to_one(amax).map_or(0, |p| p.0)
}

/// `x ← f(x)` on every element, along the unit stride where there is one
/// (the forces are row-major: a column-wise walk would touch a new cache
/// line at every element).
fn each_mut(o: MatMut<'_, c64>, mut f: impl FnMut(c64) -> c64) {
    let mut o = if o.row_stride() == 1 {
        o
    } else {
        o.transpose_mut()
    };
    let (rows, cols) = o.shape();
    if rows == 0 {
        return;
    }
    for j in 0..cols {
        if o.row_stride() == 1 {
            // SAFETY: as in `each`; `o` is borrowed mutably for the walk.
            let col = unsafe { std::slice::from_raw_parts_mut(o.ptr_at_mut(0, j), rows) };
            col.iter_mut().for_each(|z| *z = f(*z));
        } else {
            (0..rows).for_each(|i| o[(i, j)] = f(o[(i, j)]));
        }
    }
}

/// The largest `|re|`, `|im|` of a run of values, and whether all are
/// finite: eight independent lanes, branch-free (it vectorises; a running
/// `f64::max` does not, and this pass reads every response of every line).
fn amax_run(d: &[c64]) -> (f64, bool) {
    const EXP: u64 = 0x7ff0_0000_0000_0000;
    let (mut a, mut bad) = ([0.0f64; 8], [0u64; 8]);
    let mut lane = |k: usize, x: f64| {
        let v = x.abs();
        a[k] = if v > a[k] { v } else { a[k] };
        bad[k] |= u64::from(x.to_bits() & EXP == EXP);
    };
    let chunks = d.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for (k, z) in c.iter().enumerate() {
            lane(2 * k, z.re);
            lane(2 * k + 1, z.im);
        }
    }
    for z in rest {
        lane(0, z.re);
        lane(1, z.im);
    }
    (
        a.iter().fold(0.0f64, |m, &v| m.max(v)),
        bad.iter().all(|&b| b == 0),
    )
}

/// The largest `|re|`, `|im|` of a line, or None where an entry is not
/// finite (one pass: the finiteness check and the scale together), along
/// the unit stride where there is one (the operating data are row-major: a
/// column-wise walk would touch a new cache line at every element).
fn amax(c: MatRef<'_, c64>) -> Option<f64> {
    let c = if c.row_stride() == 1 {
        c
    } else {
        c.transpose()
    };
    let (rows, cols) = c.shape();
    let (mut a, mut finite) = (0.0f64, true);
    let mut strided = Vec::new();
    for j in 0..cols {
        let (m, ok) = if c.row_stride() == 1 && rows > 0 {
            // SAFETY: with a unit row stride, column j is `rows` consecutive values.
            amax_run(unsafe { std::slice::from_raw_parts(c.ptr_at(0, j), rows) })
        } else {
            strided.clear();
            strided.extend((0..rows).map(|i| c[(i, j)]));
            amax_run(&strided)
        };
        a = a.max(m);
        finite &= ok;
    }
    finite.then_some(a)
}

/// `z · 2^e` as one product where `2^e` is a normal number (one rounding:
/// the same as [`ldexp`]'s), else in [`ldexp`]'s steps.
fn times(e: i32) -> impl Fn(c64) -> c64 {
    let k = if e.abs() <= 1000 { ldexp(1.0, e) } else { 0.0 };
    move |z| {
        if k > 0.0 {
            z * k
        } else {
            c64::new(ldexp(z.re, e), ldexp(z.im, e))
        }
    }
}

/// `dst = 2^e src`.
pub(super) fn scale_into(mut dst: MatMut<'_, c64>, src: MatRef<'_, c64>, e: i32) {
    dst.copy_from(src);
    if e != 0 {
        each_mut(dst, times(e));
    }
}

/// `o *= 2^e`, refusing a line whose answer leaves the floating-point range.
pub(super) fn scale_back(o: MatMut<'_, c64>, e: i32, line: usize) -> Result<()> {
    let mut finite = true;
    let t = times(e);
    each_mut(o, |z| {
        let v = if e == 0 { z } else { t(z) };
        finite &= v.re.is_finite() && v.im.is_finite();
        v
    });
    if finite {
        Ok(())
    } else {
        Err(FbsError::Overflow {
            what: "forces".into(),
            line,
        })
    }
}

/// Responses scaled by a factor of at most this exponent are read in place
/// (the factor folded into their products): their squares stay in the
/// normal range, so the products are the scaled copy's, bit for bit.
const IN_PLACE: i32 = 400;

/// The responses of a line at unit scale, `2^e u` (a CSD: `2^e S`): a view
/// with its factor, or (`e` beyond [`IN_PLACE`]) a scaled copy.
#[derive(Clone, Copy)]
pub(super) struct ScaledU<'a> {
    v: MatRef<'a, c64>,
    alpha: f64,
}

impl<'a> ScaledU<'a> {
    /// `2^e u`, in place where it can be, else copied to `copy`.
    pub fn new(u: MatRef<'a, c64>, e: i32, copy: &'a mut Mat<c64>) -> Self {
        if e.abs() <= IN_PLACE {
            ScaledU {
                v: u,
                alpha: ldexp(1.0, e),
            }
        } else {
            scale_into(copy.as_mut(), u, e);
            ScaledU {
                v: copy.as_ref(),
                alpha: 1.0,
            }
        }
    }

    pub fn ncols(&self) -> usize {
        self.v.ncols()
    }

    /// `dst = a · 2^e u`.
    pub fn product<L>(&self, dst: MatMut<'_, c64>, a: MatRef<'_, L>)
    where
        L: faer::traits::Conjugate<Canonical = c64>,
    {
        matmul(
            dst,
            Accum::Replace,
            a,
            self.v,
            c64::new(self.alpha, 0.0),
            Par::Seq,
        );
    }

    /// `‖2^e u‖_F²`.
    pub fn frob2(&self) -> f64 {
        frob2(self.v) * (self.alpha * self.alpha)
    }

    /// `tr 2^e S` (a CSD).
    pub fn trace(&self) -> f64 {
        (0..self.v.nrows()).map(|i| self.v[(i, i)].re).sum::<f64>() * self.alpha
    }
}

/// The scaling of one line (see the module docs): `H_s = 2^h H`, `u_s = 2^u u`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Units {
    pub h: i32,
    pub u: i32,
}

impl Units {
    /// The exponents of a line: `h` from the FRFs, `u` from the spectra (a
    /// CSD's entries are squares of the responses: half its exponent, so
    /// that `S_s = 2^{2u} S` stays Hermitian and exact).
    /// None where `h` or `u` holds a non-finite entry (the caller names it).
    pub fn of(h: MatRef<'_, c64>, u: MatRef<'_, c64>, csd: bool) -> Option<Self> {
        let hu = to_one(amax(h)?);
        let au = to_one(amax(u)?);
        // a CSD: the exponent of √(amax S), rounded down (so that S · 4^k has
        // exponent u + k, and its line the same numbers): S is scaled by an
        // even power
        let uu = if csd { au.div_euclid(2) } else { au };
        Some(Units { h: hu, u: uu })
    }

    /// The exponent of the responses' own data (`2u` for a CSD).
    pub fn data(self, csd: bool) -> i32 {
        if csd {
            2 * self.u
        } else {
            self.u
        }
    }

    /// The exponent of the forces (`2(h − u)` for their CSD).
    pub fn forces(self, csd: bool) -> i32 {
        if csd {
            2 * (self.h - self.u)
        } else {
            self.h - self.u
        }
    }

    /// A given parameter in the line's units: `λ` scales with `H`, a
    /// residual target with `u`, a rank not at all.
    pub fn given(self, reg: &Regularisation, given: f64) -> f64 {
        let lambda = (reg.filter == Filter::Tikhonov && reg.choice == Choice::Fixed)
            || reg.choice == Choice::Above;
        if lambda {
            ldexp(given, self.h)
        } else if reg.choice == Choice::Discrepancy {
            ldexp(given, self.u)
        } else {
            given
        }
    }

    /// The report in the true units: `λ` and `σ` by `2^−h`, `ρ` by `2^−u`,
    /// `‖f‖` by `2^{h−u}`, the GCV value by `2^−2u` (a curvature is
    /// unchanged by the scaling).
    pub fn write_report(
        self,
        dst: &mut [f64],
        reg: &Regularisation,
        c: &LineChoice,
        s_scaled: &[f64],
    ) {
        let mut c = *c;
        if reg.filter == Filter::Tikhonov && !matches!(reg.choice, Choice::Cutoff(_)) {
            c.parameter = ldexp(c.parameter, -self.h);
        }
        c.criterion = match reg.choice {
            Choice::Gcv => ldexp(c.criterion, -2 * self.u),
            Choice::Discrepancy => ldexp(c.criterion, -self.u),
            _ => c.criterion,
        };
        c.residual = ldexp(c.residual, -self.u);
        c.norm = ldexp(c.norm, self.h - self.u);
        let (a, b) = (
            s_scaled.first().copied().unwrap_or(0.0),
            s_scaled.last().copied().unwrap_or(0.0),
        );
        write_report(dst, &c, &[ldexp(a, -self.h), ldexp(b, -self.h)]);
        // the condition number from the scaled values (the true ones may underflow)
        dst[8] = if b > 0.0 { a / b } else { f64::INFINITY };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ldexp_is_exact_and_reaches_every_exponent() {
        assert_eq!(ldexp(1.5, 3), 12.0);
        assert_eq!(ldexp(1.0, -1074), f64::from_bits(1));
        assert_eq!(ldexp(ldexp(0.75, -1060), 1060), 0.75);
        assert_eq!(ldexp(ldexp(0.75, 1023), -2000), ldexp(0.75, -977));
        assert!(ldexp(1.0, 1100).is_infinite());
        assert_eq!(ldexp(1.0, -1100), 0.0);
    }
}
