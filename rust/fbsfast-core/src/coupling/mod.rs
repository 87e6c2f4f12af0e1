//! LM-FBS coupling, restricted to the requested blocks (eqs. 4.1–4.6).
//!
//! The dual assembly of substructures with admittances `Y = blockdiag(Y_A,
//! Y_B, …)`, compatibility `Bu` and equilibrium `Bf` (m × n) is
//!
//! ```text
//! Y_C = Y − Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y
//! ```
//!
//! with `Γ` the interface flexibility: `K⁻¹` of the connectors in eq. 4.1,
//! zero for a rigid interface. For two substructures and Boolean `B` this is
//! eq. 4.1: `Bu Y Bfᵀ + Γ = H_A[ca,ca] + H_B[cb,cb] + K⁻¹ = Cc`, and every
//! block of eqs. 4.2–4.6 is `Y[R,Q] − x · Cc⁺ · y` (eq. 4.12) with
//! `x = (Y Bfᵀ)[R, :]` and `y = (Bu Y)[:, Q]`. Decoupling is the same
//! expression with a negated admittance block: the [`Layout`] carries the
//! sign of each block, so a negated FRF is never copied.
//!
//! Two levels:
//!
//! - a [`Layout`] is built once per assembly: where each global DoF lives
//!   (block, stack row, stack column), the signs, and `Bu`/`Bf` as per-block
//!   gathers. It owns everything and borrows no array;
//! - a [`Coupling`] borrows a layout and the arrays of one call, for the
//!   requested rows `R` and columns `Q`, and computes.
//!
//! Only the requested rows and columns are computed, and the block diagonal
//! is never formed: `Y` is a list of per-substructure stacks read in place.
//! For signed Boolean (sparse-row) `B`, `Cc`, `x` and `y` are gathers with
//! signs; a dense `B` is applied with matrix products.
//!
//! The files:
//!
//! - `layout`: the blocks' DoF maps, the signs and the operators of a
//!   [`Layout`], and the one DoF → stack row / column map;
//! - `couple`: a [`Coupling`] of one call (its selection planned once) and
//!   the coupled FRF line by line, `Y[R,Q] − x Cc⁺ y` by row tiles;
//! - `gather`: `Cc`, `x`, `y` and `Y[R,Q]` gathered from the stacks with
//!   signs, in runs, the rows prefetched a few ahead; the non-finite input
//!   located;
//! - `queries`: the other results of a coupling: the gathered blocks, the
//!   adjoint factors, the interface forces, the interface singular values;
//! - `dense`: the blocks for a general dense `B`, by matrix products;
//! - `tests` (test builds only): every path against a dense reference.

mod couple;
mod dense;
mod gather;
mod layout;
mod queries;
#[cfg(test)]
mod tests;

pub use couple::Coupling;
pub use layout::{BlockDiag, BlockSpec, Flexibility, Layout};
pub use queries::GatherScratch;

use faer::c64;

const ZERO: c64 = c64::new(0.0, 0.0);
const ONE: c64 = c64::new(1.0, 0.0);
