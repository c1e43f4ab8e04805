//! # granrs
//!
//! Discrete-element simulation of 2D packings of polydisperse frictional disks,
//! coarse graining of their contact forces into continuum stress fields, and the
//! tools to find the scales on which that stress is resolution independent.
//!
//! ## Units and conventions
//! - Coordinates `(x, z)`: `x` horizontal and periodic with width `width`, `z`
//!   vertical, gravity along `−z`. Internally a `DVec2` stores `(x, z)` as `(x, y)`.
//! - The user picks the units; the paper uses `<m> = g = R_max = 1`.
//! - Pair vectors: `r_ij = r_i − r_j` (minimum image), `n = r_ij/|r_ij|` points from
//!   j to i, `t = (−n_z, n_x)`. The pair force `f_ij` is the force **by j on i**.
//! - Stress is compressive positive.
//!
//! ## Layout
//! particle → neighbour → contact → force → integrate:
//! [`error`] (the one error type), [`pool`] (thread pools), [`space`] (periodic
//! box), [`scene`] (what a scene contains), [`neighbor`] (candidate pairs and
//! their rows), [`contact`] (the contact law), [`simulation`] (the run loop; its
//! rooms: state, forces, integrate, guards), [`relax`] (reaching the static
//! state), [`stiffness`] (the stiffness of a static state: its linear response);
//! [`cg`] (coarse graining) needs only the first three. Each module imports
//! only modules before it in this list; the Python bindings (feature `python`) sit
//! on top and are the only place that imports pyo3.

pub mod cg;
pub mod contact;
pub mod error;
pub mod neighbor;
pub mod pool;
pub mod relax;
pub mod scene;
pub mod simulation;
pub mod space;
pub mod stiffness;

/// Uniform numbers in [0, 1) from a xorshift generator seeded with `seed`: the unit
/// tests' one source of reproducible scenes (no dependency, and the same numbers on
/// every machine).
#[cfg(test)]
pub(crate) fn xorshift(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
pub use scene::{ContactParams, Scene};
pub use simulation::{Options, Simulation, Skips, SleepCounters, SleepParams};
