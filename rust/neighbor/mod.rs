//! Candidate pairs: which disks may touch before the next rebuild.
//!
//! A pair `(i, j)`, `i < j`, is a candidate when `|r_ij| < R_i + R_j + skin`
//! (minimum image in x); pairs of two fixed disks are never candidates. The list
//! is rebuilt only when some disk has moved by more than `skin / 2` since the
//! last build, so a packing at rest never rebuilds.
//!
//! Two finders produce the same sorted pair set: a uniform cell list
//! ([`grid`], the default, faster at every size measured) and parry's BVH
//! ([`bvh`], kept as an independent oracle for tests). The force loops read the
//! list through its rows ([`csr`]) and its row blocks ([`blocks`]), both built
//! from the `(i, j)` of the pairs alone. This module imports only the periodic
//! box; nothing of the contact law or the simulation.

pub mod blocks;
pub mod bvh;
pub mod csr;
pub mod grid;

use glam::DVec2;

use crate::space::PeriodicBox;

/// Which algorithm finds candidate pairs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Finder {
    #[default]
    Grid,
    Bvh,
}

impl Finder {
    /// All candidate pairs, sorted by `(i, j)` with `i < j`.
    pub fn find(self, bx: &PeriodicBox, pos: &[DVec2], radius: &[f64], fixed: &[bool], skin: f64) -> Vec<(u32, u32)> {
        match self {
            Finder::Grid => grid::candidate_pairs(bx, pos, radius, fixed, skin),
            Finder::Bvh => bvh::candidate_pairs(bx, pos, radius, fixed, skin),
        }
    }
}

/// The test applied to every candidate by both finders.
#[inline]
pub(crate) fn is_candidate(
    bx: &PeriodicBox,
    pos: &[DVec2],
    radius: &[f64],
    fixed: &[bool],
    skin: f64,
    i: usize,
    j: usize,
) -> bool {
    if fixed[i] && fixed[j] {
        return false;
    }
    let cut = radius[i] + radius[j] + skin;
    bx.delta(pos[i], pos[j]).length_squared() < cut * cut
}
