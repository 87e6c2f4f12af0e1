//! Rigid interface displacement modes of a virtual point (van der Seijs et al. 2013;
//! the 6 × 6 point FRFs of §4.4, eq. 4.56).
//!
//! A virtual point (VP) is an origin `o` and a right-handed orthonormal frame
//! (the rows of `A` are its x, y, z axes in global coordinates). Under a
//! rigid motion of the interface — a translation `t` and a small rotation
//! `θ` of the VP, both in the VP frame — a sensor at `p` measuring along the
//! unit direction `e` reads
//!
//! ```text
//! u = e'ᵀ (t + θ × d') = e'ᵀ t + (d' × e')ᵀ θ,    d' = A (p − o),  e' = A e,
//! ```
//!
//! so its row of the displacement IDM matrix `R_u` is `[e'ᵀ, (d' × e')ᵀ]`.
//! An impact of unit force along `e` at `p` loads the VP with the force `e'`
//! and the moment `d' × e'`: the same row, now of `R_f` (`m = R_fᵀ f`). A
//! rotational sensor (or an applied moment) sees only `θ`: `[0, e'ᵀ]`. The
//! weighted pseudo-inverses `T_u`, `T_f` are formed by the caller.

use crate::error::{FbsError, Result};
use nalgebra::{Matrix3, Vector3};

/// What a channel measures (or what an excitation applies).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A displacement (or force) along the direction.
    Translation,
    /// A rotation (or moment) about the direction.
    Rotation,
}

/// Tolerance on unit directions and on the orthonormality of VP axes.
pub const UNIT_TOL: f64 = 1e-6;

/// A virtual point: origin and frame.
#[derive(Clone, Copy, Debug)]
pub struct VirtualPoint {
    origin: Vector3<f64>,
    axes: Matrix3<f64>,
}

impl VirtualPoint {
    /// `axes[i]` is the VP's i-th axis in global coordinates; the frame must
    /// be orthonormal and right-handed (within [`UNIT_TOL`]).
    pub fn new(origin: [f64; 3], axes: [[f64; 3]; 3]) -> Result<Self> {
        let a = Matrix3::from_fn(|i, j| axes[i][j]);
        if !a.iter().chain(origin.iter()).all(|v| v.is_finite()) {
            return Err(FbsError::shape(
                "virtual point",
                "origin and axes must be finite",
            ));
        }
        let gram = a * a.transpose();
        let off = (gram - Matrix3::identity()).abs().max();
        if off > UNIT_TOL {
            return Err(FbsError::shape(
                "axes",
                format!("the virtual point's axes are not orthonormal (|A Aᵀ − I| = {off:.3e})"),
            ));
        }
        if a.determinant() < 0.0 {
            return Err(FbsError::shape(
                "axes",
                "the virtual point's axes are left-handed",
            ));
        }
        Ok(Self {
            origin: Vector3::from(origin),
            axes: a,
        })
    }

    /// The IDM row `[e'ᵀ, (d' × e')ᵀ]` (or `[0, e'ᵀ]` for a rotation).
    pub fn rigid_row(&self, position: [f64; 3], direction: [f64; 3], kind: Kind) -> [f64; 6] {
        let e = self.axes * Vector3::from(direction);
        let d = self.axes * (Vector3::from(position) - self.origin);
        let (t, r) = match kind {
            Kind::Translation => (e, d.cross(&e)),
            Kind::Rotation => (Vector3::zeros(), e),
        };
        [t.x, t.y, t.z, r.x, r.y, r.z]
    }
}

/// The `(n, 6)` row-major rigid IDM matrix of `n` channels (or impacts).
///
/// Directions must be unit vectors (an error names the first that is not).
pub fn rigid_idms(
    vp: &VirtualPoint,
    positions: &[[f64; 3]],
    directions: &[[f64; 3]],
    kinds: &[Kind],
) -> Result<Vec<f64>> {
    let n = positions.len();
    if directions.len() != n || kinds.len() != n {
        return Err(FbsError::shape(
            "directions",
            format!(
                "{} positions, {} directions and {} kinds must match",
                n,
                directions.len(),
                kinds.len()
            ),
        ));
    }
    let mut out = Vec::with_capacity(6 * n);
    for (i, (p, e)) in positions.iter().zip(directions).enumerate() {
        if !p.iter().chain(e.iter()).all(|v| v.is_finite()) {
            return Err(FbsError::non_finite(
                "positions",
                format!("of channel {i} are not finite"),
                None,
            ));
        }
        let norm = Vector3::from(*e).norm();
        if (norm - 1.0).abs() > UNIT_TOL {
            return Err(FbsError::shape(
                "directions",
                format!("channel {i}: direction has norm {norm:.6}, not 1"),
            ));
        }
        let row = vp.rigid_row(*p, *e, kinds[i]);
        if !row.iter().all(|v| v.is_finite()) {
            // finite positions far from the point (≥ 1e154 m): the moment arms overflow
            return Err(FbsError::invalid(
                "positions",
                format!(
                    "of channel {i} are too far from the virtual point: its rigid row overflows"
                ),
            ));
        }
        out.extend_from_slice(&row);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const EYE: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

    #[test]
    fn rigid_rotation_is_reproduced() {
        // θ = (0, 0, 1) about the origin moves p = (1, 0, 0) along +y.
        let vp = VirtualPoint::new([0.0; 3], EYE).unwrap();
        let row = vp.rigid_row([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], Kind::Translation);
        assert_eq!(row, [0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        // the same sensor seen from a VP rotated 90° about z: its axes are
        // x' = y, y' = −x, z' = z; the sensor direction is then +x'.
        let vp = VirtualPoint::new(
            [0.0; 3],
            [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        )
        .unwrap();
        let row = vp.rigid_row([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], Kind::Translation);
        let want = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        for (a, b) in row.iter().zip(want) {
            assert!((a - b).abs() < 1e-15);
        }
        let row = vp.rigid_row([5.0, 0.0, 0.0], [0.0, 0.0, 1.0], Kind::Rotation);
        assert_eq!(row, [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn bad_frames_and_directions_are_errors() {
        let skew = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(VirtualPoint::new([0.0; 3], skew).is_err());
        let left = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
        assert!(VirtualPoint::new([0.0; 3], left)
            .unwrap_err()
            .to_string()
            .contains("left-handed"));
        let vp = VirtualPoint::new([0.0; 3], EYE).unwrap();
        let e = rigid_idms(
            &vp,
            &[[0.0; 3]; 2],
            &[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]],
            &[Kind::Translation; 2],
        )
        .unwrap_err();
        assert!(e.to_string().contains("channel 1"));
    }
}
