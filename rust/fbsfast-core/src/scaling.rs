//! Scaling of a line before an SVD, as LAPACK's `zgesdd` does.
//!
//! faer's SVD works in the floating-point range around 1: far below it
//! (largest modulus under about 1e-150) the squares it forms underflow and
//! the singular values come out wrong, far above it (over about 1e150) they
//! overflow and the iteration fails. A line whose largest entry is outside
//! `[SAFE_SMALL, SAFE_BIG]` is therefore multiplied by a power of two — exact
//! in binary floating point — that brings it to about 1, decomposed, and its
//! singular values (and pseudo-inverse) scaled back. Lines inside the range,
//! i.e. all ordinary FRF data, are decomposed as they are, bit for bit.

use faer::{c64, MatMut, MatRef};

/// Lines with a largest modulus below this are scaled up before an SVD.
pub const SAFE_SMALL: f64 = 1e-100;
/// Lines with a largest modulus above this are scaled down before an SVD.
pub const SAFE_BIG: f64 = 1e100;

/// Multiplication by `2^e`, applied as two factors so that neither over-
/// nor underflows for any exponent an f64 can need (|e| ≤ 2100).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pow2(pub i32);

impl Pow2 {
    /// The power of two that brings the largest `|re|`, `|im|` of `c` to
    /// about 1, if that largest value is outside the safe range (and
    /// non-zero, finite); None for a line decomposed as it is.
    pub fn of(c: MatRef<'_, c64>) -> Option<Pow2> {
        Self::for_max(amax(c))
    }

    /// The scaling for data whose largest `|re|`, `|im|` is `amax` (see [`Self::of`]).
    pub fn for_max(amax: f64) -> Option<Pow2> {
        if !(amax.is_finite() && amax > 0.0) || (SAFE_SMALL..=SAFE_BIG).contains(&amax) {
            return None;
        }
        Some(Pow2(-(amax.log2().round() as i32)))
    }

    /// The scaling that brings `amax` to about 1, whatever its size (for
    /// sums of squares, which leave the range far sooner).
    pub fn to_one(amax: f64) -> Option<Pow2> {
        (amax.is_finite() && amax > 0.0).then(|| Pow2(-(amax.log2().round() as i32)))
    }

    /// The inverse scaling, `2^-e`.
    pub fn inverse(self) -> Pow2 {
        Pow2(-self.0)
    }

    /// The exponent, 0 for no scaling.
    pub fn exponent(p: Option<Pow2>) -> i32 {
        p.map_or(0, |p| p.0)
    }

    /// `m *= 2^e` for any exponent (the sum of several line scales, up to
    /// about ±3300), in steps of at most `2^±1000`: every step moves the
    /// entries the same way, so none over- or underflows unless the result
    /// does.
    pub fn scale_in_place_by(e: i32, mut m: MatMut<'_, c64>) {
        let mut left = e;
        while left != 0 {
            let step = left.clamp(-1000, 1000);
            Pow2(step).scale_in_place(m.as_mut());
            left -= step;
        }
    }

    fn factors(self) -> (f64, f64) {
        let a = self.0 / 2;
        (2f64.powi(a), 2f64.powi(self.0 - a))
    }

    /// `x · 2^e`.
    #[inline]
    pub fn apply(self, x: f64) -> f64 {
        let (a, b) = self.factors();
        x * a * b
    }

    /// `z · 2^e`.
    #[inline]
    pub fn apply_c(self, z: c64) -> c64 {
        let (a, b) = self.factors();
        z * a * b
    }

    /// `dst = 2^e · src`.
    pub fn scale_into(self, mut dst: MatMut<'_, c64>, src: MatRef<'_, c64>) {
        let (a, b) = self.factors();
        for j in 0..src.ncols() {
            for i in 0..src.nrows() {
                dst[(i, j)] = src[(i, j)] * a * b;
            }
        }
    }

    /// `m *= 2^e`.
    pub fn scale_in_place(self, mut m: MatMut<'_, c64>) {
        let (a, b) = self.factors();
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                m[(i, j)] = m[(i, j)] * a * b;
            }
        }
    }
}

/// The largest `|re|`, `|im|` of `c` (NaN or inf where an entry is not
/// finite), along its unit stride where it has one: every line of the
/// batched kernels is read once more for it, so it must cost little.
pub fn amax(c: MatRef<'_, c64>) -> f64 {
    // |x| of a finite f64 orders as its bits without the sign (a loop
    // that vectorises); NaN's bits are above inf's
    const ABS: u64 = !(1u64 << 63);
    let of_slice = |s: &[c64], top: u64| {
        s.iter().fold(top, |t, z| {
            t.max(z.re.to_bits() & ABS).max(z.im.to_bits() & ABS)
        })
    };
    let mut top = 0u64;
    let (m, n) = (c.nrows(), c.ncols());
    let (rs, cs) = (c.row_stride(), c.col_stride());
    if m * n > 0 && ((cs == 1 && rs == n as isize) || (rs == 1 && cs == m as isize)) {
        // SAFETY: with these strides the m·n entries are one contiguous run from the first
        let all = unsafe { std::slice::from_raw_parts(c.as_ptr(), m * n) };
        return f64::from_bits(of_slice(all, 0));
    }
    if cs == 1 {
        for i in 0..c.nrows() {
            if let Some(r) = c.row(i).try_as_row_major() {
                top = of_slice(r.as_slice(), top);
            }
        }
    } else if rs == 1 {
        for j in 0..c.ncols() {
            if let Some(col) = c.col(j).try_as_col_major() {
                top = of_slice(col.as_slice(), top);
            }
        }
    } else {
        for j in 0..c.ncols() {
            for i in 0..c.nrows() {
                let z = c[(i, j)];
                top = top.max(z.re.to_bits() & ABS).max(z.im.to_bits() & ABS);
            }
        }
    }
    f64::from_bits(top)
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn ordinary_lines_are_left_alone_and_extreme_ones_brought_to_one() {
        let m = Mat::from_fn(2, 2, |i, j| c64::new(1.0 + i as f64, j as f64));
        assert_eq!(Pow2::of(m.as_ref()), None);
        for s in [1e-170, 1e-310, 1e160, 1e300] {
            let t = Mat::from_fn(2, 2, |i, j| m[(i, j)] * s);
            let p = Pow2::of(t.as_ref()).unwrap();
            let mut u = Mat::<c64>::zeros(2, 2);
            p.scale_into(u.as_mut(), t.as_ref());
            let amax = (0..2)
                .flat_map(|i| (0..2).map(move |j| (i, j)))
                .map(|(i, j)| u[(i, j)].re.abs().max(u[(i, j)].im.abs()))
                .fold(0.0, f64::max);
            assert!((0.5..=2.0).contains(&amax), "{s}: {amax}");
            // exact: scaling back gives the input bit for bit (no denormals here)
            if s > 1e-300 {
                p.inverse().scale_in_place(u.as_mut());
                assert_eq!(u, t);
            }
        }
        let zero = Mat::<c64>::zeros(2, 2);
        assert_eq!(Pow2::of(zero.as_ref()), None);
    }

    #[test]
    fn amax_reads_every_layout() {
        let m = Mat::from_fn(3, 4, |i, j| c64::new(i as f64 - 5.0, -(j as f64) * 2.0));
        // column-major, its transpose (row-major), a strided view
        assert_eq!(amax(m.as_ref()), 6.0);
        assert_eq!(amax(m.as_ref().transpose()), 6.0);
        assert_eq!(amax(m.as_ref().subrows(1, 2).subcols(0, 3)), 4.0);
        let mut n = m.clone();
        n[(2, 3)] = c64::new(f64::NAN, 0.0);
        assert!(amax(n.as_ref()).is_nan());
        n[(2, 3)] = c64::new(0.0, f64::NEG_INFINITY);
        assert_eq!(amax(n.as_ref()), f64::INFINITY);
    }
}
