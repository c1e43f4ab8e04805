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
//! [`space`] (periodic box), [`scene`] (what a scene contains), [`neighbor`]
//! (candidate pairs), [`contact`] (the contact law), [`simulation`] (the run loop),
//! [`relax`] (reaching the static state), [`stiffness`] (the linear response of a
//! static state).

pub mod cg;
pub mod contact;
pub mod error;
pub mod neighbor;
pub mod relax;
pub mod scene;
pub mod simulation;
pub mod space;
pub mod stiffness;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
pub use scene::{ContactParams, Scene};
pub use simulation::{Options, Simulation, Skips};
