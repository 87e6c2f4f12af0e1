//! # fbsfast-core
//!
//! The per-line numerics of FRF based substructuring (FBS), pure Rust, no
//! Python: faer for the dense linear algebra, rayon across spectral lines.
//!
//! Everything works on frequency-first stacks `(n_lines, rows, cols)` of
//! complex matrices ([`stack::StackRef`]); every line is independent and is
//! computed by the same sequential faer code whatever the thread count.
//!
//! - [`auralisation`]: overlap-add block convolution of force signals through impulse responses (time-domain TPA);
//! - [`checksum`]: HDF5's Fletcher-32 of a chunk read straight from the file;
//! - [`truncation`]: which singular values a pseudo-inverse keeps (eqs. 4.23–4.25);
//! - [`factor`]: SVD, LU or QR of one line's interface matrix and `Cc⁺ y`, `x Cc⁺`;
//! - [`small_lu`]: the unblocked LU of a small interface matrix and its few-column solve (LAPACK's packed form);
//! - [`householder`]: the blocked Householder QR of a tall line (faer's format, plain norms);
//! - `cvec`: the complex vector kernels of the sweeps (`t −= a·z`, `t·z`, `Σ conj(a)·b`; AVX2 forms; overflow-safe `1/z`);
//! - [`ema`]: poles and participation vectors of every model order by poly-reference LSCF (PolyMAX);
//! - [`linalg`]: batched `svd`, `pinv` and the kernel `x Cc⁺ y` (eq. 4.12);
//! - [`constraint`]: signed Boolean / dense `B` as gathers;
//! - [`coupling`]: LM-FBS `Y − Y Bfᵀ (Bu Y Bfᵀ + K⁻¹)⁺ Bu Y` (eqs. 4.1–4.6);
//! - [`transform`]: constant `L · Y[rows, cols] · R` per line (virtual points; §4.4's 6 × 6 point FRFs);
//! - [`vpt`]: rigid interface displacement modes of a virtual point (nalgebra);
//! - [`sweep`]: variant sweeps over connectors and adjoints for sensitivities;
//! - [`montecarlo`]: Monte Carlo of a coupled FRF under random FRF errors (confidence bands);
//! - [`hybrid`]: System Equivalent Model Mixing (SEMM), fused per line;
//! - [`regularisation`]: filter factors (TSVD, Tikhonov) and their choice per line (GCV, L-curve, discrepancy);
//! - [`inverse`]: blocked / interface / pseudo-forces from operating spectra or CSDs (component TPA);
//! - [`info`]: the per-line report (rank, condition, method, singular values);
//! - [`parallel`]: the per-line driver and thread pools;
//! - [`scaling`]: lines far from 1 scaled by a power of two before an SVD;
//! - [`workspace`]: fallible allocation of every per-task buffer.

pub mod auralisation;
pub mod checksum;
pub mod conditioning;
pub mod constraint;
pub mod coupling;
pub(crate) mod cvec;
pub mod direct;
pub mod ema;
pub mod error;
pub mod factor;
pub mod householder;
pub mod hybrid;
pub mod info;
pub mod inverse;
pub mod linalg;
pub mod montecarlo;
pub mod parallel;
pub mod regularisation;
pub mod scaling;
pub mod small_lu;
pub mod spectral;
pub mod stack;
pub mod sweep;
pub mod synthesis;
pub mod transform;
pub mod truncation;
pub mod vpt;
pub mod workspace;

pub use error::{FbsError, Result};
pub use faer::c64;
