//! Experimental modal analysis: modal parameters from measured FRFs
//! (issue 33).
//!
//! - [`lscf`]: the poles and modal participation vectors of every model order
//!   by the poly-reference least-squares complex frequency-domain estimator
//!   (p-LSCF, "PolyMAX"; Guillaume et al. 2003, Peeters et al. 2004), from one
//!   assembly of the reduced normal equations.

pub mod lscf;

pub use lscf::{eigenvalues, lscf, min_lines, LscfParams, LscfPoles};
