//! The engine's own order of the disks: a spatial order, kept apart from the
//! user's numbering.
//!
//! Every array of a [`Simulation`] is stored in its internal order: the fixed disks
//! first, then the free ones, each in the Morton (Z-curve) order of a grid of cells
//! about one disk wide. Neighbours in space are then neighbours in memory, whatever
//! order the scene came in: the pair kernel reads nearby rows, the row-block parallel
//! force loop (see [`crate::neighbor::blocks`]) finds few cross pairs, and the cost
//! per disk stays nearly flat with size. Fixed disks first keeps the free disks one
//! contiguous run for the integrator.
//!
//! The order never shows: every array in and out is in the user's numbering, every
//! disk id in and out (loads, contacts, history, error messages) is the user's, and
//! save files hold the user's numbering plus the internal order itself (so that a
//! continued run is bit-identical). `ids[k]` is the user's id of internal disk `k`,
//! `slot[u]` the internal index of user disk `u`.
//!
//! # When the order changes
//! At construction the disks are sorted by `(fixed first, cell's Morton code, x, z)`:
//! a function of the scene's geometry alone (disks at the same position, which
//! cannot be a valid scene, keep their given order). Every [`SORT_INTERVAL`] steps the
//! step loop checks whether the disks are still in cell order, and if one has
//! changed cell, sorts them again by `(fixed first, Morton code)`, keeping the current
//! order among disks of one cell, and rebuilds the neighbour list. A packing at rest
//! never resorts (nor rebuilds). Adding disks sorts them in.
//!
//! # What it does to the results
//! Pair forces are summed per disk in the internal order of its partners, and FIRE's
//! and the energies' sums run in internal order: the order sets the rounding. As it
//! is a function of the geometry (and of when the step loop resorted, itself a
//! function of the state), the same scene in any numbering gives the same bits, disk
//! for disk, for any thread count. [`super::Options::sort`] off keeps the given order
//! as the internal one, as the engine did before it sorted: the results then depend
//! on the numbering through the summation order, and save files written before the
//! engine sorted continue in that order, bit for bit.

use glam::DVec2;

use super::Simulation;
use super::state::Derived;

/// Steps between two checks of the internal order (the check is a pass over the
/// disks; a resort, when a disk changed cell, also rebuilds the neighbour list).
pub const SORT_INTERVAL: u64 = 1000;

/// The key grid: cells one largest diameter `2 R_max` wide, columns across the
/// periodic width, rows from `z = 0` with an offset so that negative heights keep
/// their order. It depends on the disks alone, not on the skin or the finder, so
/// that those change no bit.
#[derive(Clone, Copy, Debug)]
struct KeyGrid {
    nx: usize,
    cw: f64,
    ch: f64,
}

/// Row offset: heights down to `-2³⁰` cells keep their order (lower ones share row 0).
const ROW_OFFSET: f64 = (1u64 << 30) as f64;
/// Largest row and column (31 bits each, so that two interleave into 62 bits).
const CELL_MAX: f64 = ((1u64 << 31) - 1) as f64;

impl KeyGrid {
    fn new(width: f64, radius: &[f64]) -> Self {
        let rmax = radius.iter().copied().fold(0.0, f64::max);
        let cell = (2.0 * rmax).max(f64::MIN_POSITIVE);
        let nx = ((width / cell).floor() as usize).clamp(1, CELL_MAX as usize);
        Self { nx, cw: width / nx as f64, ch: cell }
    }

    /// The Morton code of the cell of a position (x already in `[0, width)`), with
    /// the fixed flag above it: fixed disks come first.
    fn key(&self, p: DVec2, fixed: bool) -> u64 {
        let cx = ((p.x / self.cw).floor().clamp(0.0, (self.nx - 1) as f64)) as u32;
        // A NaN height (caught by the step's checks) maps to row 0.
        let cz = ((p.y / self.ch).floor() + ROW_OFFSET).clamp(0.0, CELL_MAX) as u32;
        (u64::from(!fixed) << 63) | spread(cx) | (spread(cz) << 1)
    }
}

/// The bits of `v` moved to the even positions of a `u64` (for Morton codes).
fn spread(v: u32) -> u64 {
    let mut x = u64::from(v);
    x = (x | (x << 16)) & 0x0000_FFFF_0000_FFFF;
    x = (x | (x << 8)) & 0x00FF_00FF_00FF_00FF;
    x = (x | (x << 4)) & 0x0F0F_0F0F_0F0F_0F0F;
    x = (x | (x << 2)) & 0x3333_3333_3333_3333;
    (x | (x << 1)) & 0x5555_5555_5555_5555
}

/// The geometric order of disks given in any order: by key, then `x`, then `z`
/// (bits compared as totally ordered floats), then the given index. Returns the
/// permutation `perm[k_new] = k_given`.
pub(super) fn geometric_order(width: f64, pos: &[DVec2], radius: &[f64], fixed: &[bool]) -> Vec<u32> {
    let grid = KeyGrid::new(width, radius);
    let keys: Vec<u64> = pos.iter().zip(fixed).map(|(&p, &f)| grid.key(p, f)).collect();
    let mut perm: Vec<u32> = (0..pos.len() as u32).collect();
    perm.sort_unstable_by(|&a, &b| {
        let (a, b) = (a as usize, b as usize);
        keys[a].cmp(&keys[b]).then(pos[a].x.total_cmp(&pos[b].x)).then(pos[a].y.total_cmp(&pos[b].y)).then(a.cmp(&b))
    });
    perm
}

/// Applies `perm` (`out[k] = v[perm[k]]`) to one array.
pub(super) fn permuted<T: Copy>(v: &[T], perm: &[u32]) -> Vec<T> {
    perm.iter().map(|&k| v[k as usize]).collect()
}

impl Simulation {
    /// The step loop's check of the order (every [`SORT_INTERVAL`] steps): sorts the
    /// disks again, stably by cell key, if one changed cell; returns whether it did
    /// (the neighbour list is then rebuilt).
    pub(super) fn resort_if_needed(&mut self) -> bool {
        let grid = KeyGrid::new(self.bx.width, &self.radius);
        let keys: Vec<u64> = self.pos.iter().zip(&self.fixed).map(|(&p, &f)| grid.key(p, f)).collect();
        if keys.is_sorted() {
            return false;
        }
        let mut perm: Vec<u32> = (0..self.len() as u32).collect();
        perm.sort_by_key(|&k| keys[k as usize]); // stable: disks of one cell keep their order
        self.permute(&perm);
        self.rebuild();
        self.sorts += 1;
        true
    }

    /// Puts the disks in the geometric order of [`geometric_order`] (construction, and
    /// after disks are added); the caller rebuilds the neighbour list.
    pub(super) fn sort_geometrically(&mut self) {
        let perm = geometric_order(self.bx.width, &self.pos, &self.radius, &self.fixed);
        self.permute(&perm);
    }

    /// Moves internal disk `perm[k]` to `k` for every `k`: every per-disk array, the
    /// ids, the loads' disks and the pairs' history (a pair keeps its spring `ξ` when
    /// its two disks swap places: `ξ` does not depend on which disk is first). The
    /// pairs are then those of the last build, renumbered: the caller rebuilds the
    /// neighbour list (its rows and blocks). The identity does nothing.
    pub(super) fn permute(&mut self, perm: &[u32]) {
        if perm.iter().enumerate().all(|(k, &p)| p as usize == k) {
            return;
        }
        let n = self.len();
        let mut new_of_old = vec![0u32; n];
        for (k, &p) in perm.iter().enumerate() {
            new_of_old[p as usize] = k as u32;
        }
        self.pos = permuted(&self.pos, perm);
        self.vel = permuted(&self.vel, perm);
        self.vel_pred = permuted(&self.vel_pred, perm);
        self.omega = permuted(&self.omega, perm);
        self.force = permuted(&self.force, perm);
        self.torque = permuted(&self.torque, perm);
        self.radius = permuted(&self.radius, perm);
        self.mass = permuted(&self.mass, perm);
        self.fixed = permuted(&self.fixed, perm);
        self.ref_pos = permuted(&self.ref_pos, perm);
        self.sleep.permute(perm);
        self.ids = permuted(&self.ids, perm);
        for (k, &u) in self.ids.iter().enumerate() {
            self.slot[u as usize] = k as u32;
        }
        for l in &mut self.loads {
            l.disk = new_of_old[l.disk as usize];
        }
        for p in &mut self.pairs {
            let (a, b) = (new_of_old[p.i as usize], new_of_old[p.j as usize]);
            (p.i, p.j) = (a.min(b), a.max(b));
        }
        if self.sleep.on() {
            // The pairs' last forces, which the sleeping step reads, follow them.
            let mut order: Vec<u32> = (0..self.pairs.len() as u32).collect();
            order.sort_unstable_by_key(|&p| (self.pairs[p as usize].i, self.pairs[p as usize].j));
            self.pairs = order.iter().map(|&p| self.pairs[p as usize]).collect();
            self.sleep_pairs_reordered(&order);
        } else {
            self.pairs.sort_unstable_by_key(|p| (p.i, p.j));
        }
        self.d = Derived::of(&self.params, &self.mass, &self.radius, &self.fixed);
    }

    /// The user's id of internal disk `k`.
    pub(super) fn user_id(&self, k: usize) -> usize {
        self.ids[k] as usize
    }

    /// The internal index of user disk `u`.
    pub(super) fn internal(&self, u: usize) -> usize {
        self.slot[u] as usize
    }

    /// A per-disk array in the user's numbering.
    pub(super) fn in_user_order<T: Copy>(&self, v: &[T]) -> Vec<T> {
        permuted(v, &self.slot)
    }

    /// A per-disk array given in the user's numbering, in internal order.
    pub(super) fn in_internal_order<T: Copy>(&self, v: &[T]) -> Vec<T> {
        permuted(v, &self.ids)
    }

    /// The internal order, as user ids by internal index (what a save file keeps).
    pub fn internal_order(&self) -> &[u32] {
        &self.ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_codes_interleave_the_bits() {
        assert_eq!(spread(0b1011), 0b1000101);
        assert_eq!(spread(u32::MAX), 0x5555_5555_5555_5555);
        let g = KeyGrid { nx: 8, cw: 1.0, ch: 1.0 };
        let base = g.key(DVec2::new(0.5, 0.5), false);
        // x is the even bit, z the odd one; fixed disks first.
        assert_eq!(g.key(DVec2::new(1.5, 0.5), false) - base, 1);
        assert_eq!(g.key(DVec2::new(0.5, 1.5), false) - base, 2);
        assert!(g.key(DVec2::new(7.5, 900.0), true) < base);
        // Below z = 0 the order holds; x at the right edge stays in the last column.
        assert!(g.key(DVec2::new(0.5, -3.5), false) < g.key(DVec2::new(0.5, -2.5), false));
        assert_eq!(g.key(DVec2::new(8.0, 0.5), false), g.key(DVec2::new(7.5, 0.5), false));
    }
}
