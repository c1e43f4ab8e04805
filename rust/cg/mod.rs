//! Coarse graining: contact forces → continuum stress fields.
//!
//! Three independent choices, as in MercuryCG:
//! - the CG *function* ([`kernel`]): Gaussian `exp(−R²/w²)/(π w²)` in the paper's `w`
//!   (not a standard deviation) with a cutoff, the Heaviside disk, and their 1-D
//!   forms for the floor; closed-form line integrals in [`line`];
//! - the *coordinates* averaged over: field points in the periodic strip
//!   ([`stress`], binned by [`cells`]) or the floor line ([`floor`]);
//! - the *fields*: Eq. (1) contact stress, kinetic stress, CG densities of any
//!   per-particle quantity, and the floor stress with its x-derivatives.
//!
//! Conventions (those of the crate): `x` periodic with period `width`, `z` up;
//! the force of a pair `(i, j)` is the force **by j on i**, `r_ij = r_i − r_j`
//! (minimum image); stress is compressive positive, in force per length (2-D).
//! Everything here is plain arrays in, arrays out: contacts from a
//! [`crate::Simulation`] or from another code (LAMMPS) go through the same path.
//!
//! Parallelism: field points (and floor rows) are split over rayon threads; every
//! value is summed by one thread in a fixed order, so results are bit-identical for
//! any thread count. [`with_threads`] runs a call on a pool of a given size.

pub mod cells;
pub mod floor;
pub mod kernel;
pub mod line;
pub mod stress;

pub use floor::floor_stress;
pub use kernel::{
    Box1d, CgFunction, DEFAULT_CUTOFF, FloorFunction, FloorKernel, Gaussian, Gaussian1d, Heaviside, Kernel, KernelKind,
};
pub use stress::{
    Boundary, Contacts, Segment, contact_segments, density_at, kinetic_stress_at, stress_at, stress_at_with, virial,
};

use crate::error::Result;

/// Runs `f` on a rayon pool of `threads` threads (`None`: the global pool, sized
/// by `RAYON_NUM_THREADS`, default all cores).
pub fn with_threads<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    Ok(crate::pool::install(&crate::pool::build(threads)?, f))
}
