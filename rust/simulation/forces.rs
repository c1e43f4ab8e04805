//! The net forces of a state: the body forces (weights, external loads) and the
//! pair forces, summed per particle in one fixed order.
//!
//! Pair forces are computed per pair (independently, in parallel or not) and
//! summed per particle in the order of the pair list, sorted by `(i, j)`. The
//! serial loop scatters pair by pair, which adds each particle's contributions in
//! exactly that order. The parallel loop splits the pair list into row blocks
//! (fixed by the pair list, not by the threads) that scatter at the same time, each
//! into its own disks, after adding the few pairs that reach them from earlier
//! blocks: again each particle's pairs in pair order (see
//! [`crate::neighbor::blocks`]). Where such pairs are not few (a disk order without
//! spatial coherence) it evaluates every pair into a buffer and gathers per
//! particle, in the same order. Pairs that do not touch contribute nothing in
//! either path (adding `+0.0` to a sum that started at `+0.0` changes no bit). Both
//! paths evaluate the pairs with the same kernel ([`contact::block_forces`]), whose
//! SIMD or scalar force pass is chosen per machine, never per thread.
//!
//! Imports the contact law (its kernel, pairs and sinks) and the thread pool.

use glam::DVec2;
use rayon::prelude::*;

use super::{CHUNK, Simulation};
use crate::contact::{self, ContactReport, Fetch, Law, Pair, PairForce, Particles, Sink};
use crate::error::Result;
use crate::neighbor::blocks::RowBlocks;
use crate::pool;
use crate::space::PeriodicBox;

impl Simulation {
    // ----- forces -------------------------------------------------------------------

    pub(super) fn ensure_forces(&mut self) -> Result<()> {
        if self.forces_stale {
            if self.sleep.on() {
                return self.sleep_forces(0.0, false);
            }
            self.compute_forces(0.0, false)?;
        }
        Ok(())
    }

    /// Net forces and torques of the current state. `dt_hist` advances the
    /// tangential springs (0 leaves the history as it is); `predicted` makes the
    /// normal dashpot use the predicted velocities of a step in progress.
    pub(crate) fn compute_forces(&mut self, dt_hist: f64, predicted: bool) -> Result<()> {
        self.body_forces(false);
        self.pair_forces(dt_hist, predicted)
    }

    /// [`Self::compute_forces`] on net forces that already start at the body forces
    /// (see [`Self::body_forces`]): the pair forces added, in pair order.
    pub(super) fn pair_forces(&mut self, dt_hist: f64, predicted: bool) -> Result<()> {
        let parallel = self.parallel_pairs();
        let excess = match (self.frictional, parallel) {
            (true, false) => self.forces_serial::<true>(dt_hist, predicted),
            (false, false) => self.forces_serial::<false>(dt_hist, predicted),
            (true, true) if self.blocks.worthwhile(self.pairs.len()) => self.forces_blocks::<true>(dt_hist, predicted),
            (false, true) if self.blocks.worthwhile(self.pairs.len()) => {
                self.forces_blocks::<false>(dt_hist, predicted)
            }
            (true, true) => self.forces_parallel::<true>(dt_hist, predicted),
            (false, true) => self.forces_parallel::<false>(dt_hist, predicted),
        };
        self.forces_stale = false;
        if excess > 0.0 {
            // An evaluation that neither advances the history nor uses predicted
            // velocities is of a state as given (initial, edited or added disks).
            return Err(self.overlap_error(dt_hist == 0.0 && !predicted));
        }
        Ok(())
    }

    /// Whether the pair forces run on several threads (results do not depend on it).
    pub(super) fn parallel_pairs(&self) -> bool {
        self.threads() > 1 && self.pairs.len() >= self.parallel_min_pairs
    }

    /// Gravity and loads: the starting value of each disk's net force. With
    /// `started`, the integrator's pass has already set the weights and zeroed the
    /// torques of the disks it walks (see [`Self::kick_drift`]), and only the disks
    /// it does not walk (fixed ones) and the loads remain.
    pub(super) fn body_forces(&mut self, started: bool) {
        let parallel = self.parallel_disks() && !started;
        let (g, frictional) = (self.gravity, self.frictional);
        let weigh = self.weighs();
        let Self { force, torque, mass, fixed, pool, d, .. } = self;
        // Weight on free disks only; a scene without gravity adds nothing.
        let fill = |f: &mut [DVec2], t: &mut [f64], m: &[f64], fx: &[bool]| {
            if weigh {
                for ((f, m), fx) in f.iter_mut().zip(m).zip(fx) {
                    *f = if *fx { DVec2::ZERO } else { DVec2::new(0.0, -(m * g)) };
                }
            } else {
                f.iter_mut().for_each(|f| *f = DVec2::ZERO);
            }
            if frictional {
                t.iter_mut().for_each(|t| *t = 0.0);
            }
        };
        if started {
            // The gaps between the free runs: fixed disks, whose net force starts at 0.
            let mut s = 0;
            for &(a, b) in d.free_runs.iter().chain([&(force.len(), force.len())]) {
                force[s..a].iter_mut().for_each(|f| *f = DVec2::ZERO);
                if frictional {
                    torque[s..a].iter_mut().for_each(|t| *t = 0.0);
                }
                s = b;
            }
        } else if parallel {
            let body = || {
                force
                    .par_chunks_mut(CHUNK)
                    .zip(torque.par_chunks_mut(CHUNK))
                    .zip(mass.par_chunks(CHUNK))
                    .zip(fixed.par_chunks(CHUNK))
                    .for_each(|(((f, t), m), fx)| fill(f, t, m, fx));
            };
            pool::install(pool, body)
        } else {
            fill(force, torque, mass, fixed);
        }
        for l in &self.loads {
            self.force[l.disk as usize] += l.force * l.factor(self.time);
        }
    }

    pub(super) fn forces_serial<const FRICTION: bool>(&mut self, dt_hist: f64, predicted: bool) -> f64 {
        let vel_n = if predicted { &self.vel_pred } else { &self.vel };
        let parts = Particles::all(&self.pos, &self.vel, vel_n, &self.omega, &self.radius);
        // SAFETY: the engine's pairs have `i < j < n` (the invariant of
        // `Simulation::pairs`), and every array here holds the n disks.
        unsafe {
            let mut sink = Scatter::<FRICTION, false>::serial(&mut self.force, &mut self.torque);
            contact::block_forces_unchecked::<FRICTION, false>(
                &mut self.pairs,
                &parts,
                &self.bx,
                &self.law,
                dt_hist,
                self.max_overlap,
                &mut sink,
            )
        }
    }

    /// The parallel force loop over row blocks (see [`crate::neighbor::blocks`]):
    /// first the cross pairs, evaluated into a buffer; then every block on its own
    /// slice of the force arrays, adding the incoming cross pairs and then its own
    /// pairs in pair order, exactly as the serial loop does; its own cross pairs
    /// come from the buffer (force on `i` and history), so a block reads no disk of
    /// another.
    pub(super) fn forces_blocks<const FRICTION: bool>(&mut self, dt_hist: f64, predicted: bool) -> f64 {
        let Self {
            pos,
            vel,
            vel_pred,
            omega,
            radius,
            bx,
            law,
            max_overlap,
            pairs,
            blocks,
            cross_pairs,
            cross_out,
            force,
            torque,
            pool,
            ..
        } = self;
        let vel_n = if predicted { &*vel_pred } else { &*vel };
        let parts = Particles::all(pos, vel, vel_n, omega, radius);
        let (bx, law, max_overlap) = (&*bx, &*law, *max_overlap);
        gather_cross(blocks, pairs, cross_pairs, cross_out);
        // Each block's own slices of the pairs and of the force arrays.
        let mut work = Vec::with_capacity(blocks.len());
        let (mut ps, mut fs, mut ts) = (&mut pairs[..], &mut force[..], &mut torque[..]);
        for b in 0..blocks.len() {
            let (p, rest) = ps.split_at_mut(blocks.pairs[b + 1] - blocks.pairs[b]);
            let (f, frest) = fs.split_at_mut(blocks.rows[b + 1] - blocks.rows[b]);
            let (t, trest) = ts.split_at_mut(if FRICTION { f.len() } else { 0 });
            work.push((b, p, f, t));
            (ps, fs, ts) = (rest, frest, trest);
        }
        let run = move || {
            eval_cross::<FRICTION>(cross_pairs, cross_out, &parts, bx, law, dt_hist, max_overlap);
            let (cross_pairs, cross_out) = (&*cross_pairs, &*cross_out);
            work.into_par_iter()
                .map(|(b, ps, fs, ts)| {
                    let (r0, end) = (blocks.rows[b], blocks.rows[b + 1]);
                    incoming_cross::<FRICTION>(blocks, b, cross_pairs, cross_out, fs, ts);
                    let cross = Cross::outgoing(blocks, b, cross_pairs, cross_out);
                    let parts = Particles { end, ..parts };
                    // SAFETY: the block's pairs have `r0 ≤ i < j < n` and `i < end` (its
                    // rows; `Simulation::pairs`' invariant), `fs` holds its disks `r0..end`
                    // and `parts` every disk.
                    unsafe {
                        let mut sink = Scatter::<FRICTION, true>::block(fs, ts, r0, end, cross);
                        let kernel = contact::block_forces_unchecked::<FRICTION, true>(
                            ps,
                            &parts,
                            bx,
                            law,
                            dt_hist,
                            max_overlap,
                            &mut sink,
                        );
                        // A span: the sink keeps the excess of its pairs.
                        kernel.max(sink.excess)
                    }
                })
                .reduce(|| f64::NEG_INFINITY, f64::max)
        };
        pool::install(pool, run)
    }

    /// The parallel force loop for a pair list with many cross pairs (a disk order
    /// without spatial coherence): every pair into a per-pair buffer, then every disk
    /// gathers its pairs in pair order.
    pub(super) fn forces_parallel<const FRICTION: bool>(&mut self, dt_hist: f64, predicted: bool) -> f64 {
        let Self {
            pos,
            vel,
            vel_pred,
            omega,
            radius,
            bx,
            law,
            max_overlap,
            pairs,
            pair_out,
            rows,
            force,
            torque,
            pool,
            ..
        } = self;
        pair_out.resize(pairs.len(), PairForce::default());
        let vel_n = if predicted { &*vel_pred } else { &*vel };
        let parts = Particles::all(pos, vel, vel_n, omega, radius);
        let (bx, law, max_overlap) = (&*bx, &*law, *max_overlap);
        let (row_start, in_start, in_pairs) = (&rows.row_start, &rows.in_start, &rows.in_pairs);
        let run = move || {
            let excess = pairs
                .par_chunks_mut(CHUNK)
                .zip(pair_out.par_chunks_mut(CHUNK))
                .map(|(ps, out)| {
                    contact::block_forces::<FRICTION, false>(ps, &parts, bx, law, dt_hist, max_overlap, &mut Store(out))
                })
                .reduce(|| f64::NEG_INFINITY, f64::max);
            let out = &*pair_out;
            force.par_chunks_mut(CHUNK).zip(torque.par_chunks_mut(CHUNK)).enumerate().for_each(|(c, (fs, ts))| {
                for (o, (f, t)) in fs.iter_mut().zip(ts.iter_mut()).enumerate() {
                    let k = c * CHUNK + o;
                    for &p in &in_pairs[in_start[k] as usize..in_start[k + 1] as usize] {
                        let pf = &out[p as usize];
                        *f -= pf.f;
                        if FRICTION {
                            *t += pf.tj;
                        }
                    }
                    for pf in &out[row_start[k] as usize..row_start[k + 1] as usize] {
                        *f += pf.f;
                        if FRICTION {
                            *t += pf.ti;
                        }
                    }
                }
            });
            excess
        };
        pool::install(pool, run)
    }

    // ----- what the state looks like -------------------------------------------------------

    /// The touching pairs with their forces, from the current positions and
    /// velocities and the stored history (which is not advanced): on the user's
    /// ids, `i < j`, sorted by `(i, j)`. A pair the engine holds the other way round
    /// is reported turned: `n` and `f` (from and on `i`) change sign; the normal and
    /// tangential components, the overlap and `ξ` do not depend on which disk is first.
    pub fn contacts(&self) -> Vec<ContactReport> {
        let mut c: Vec<ContactReport> = self
            .reports()
            .map(|mut c| {
                (c.i, c.j) = (self.ids[c.i as usize], self.ids[c.j as usize]);
                if c.i > c.j {
                    (c.i, c.j, c.f, c.n) = (c.j, c.i, -c.f, -c.n);
                }
                c
            })
            .collect();
        c.sort_unstable_by_key(|c| (c.i, c.j));
        c
    }

    /// `(i, j, ξ)` of every candidate pair (ξ = 0 unless touching with a loaded
    /// spring), on the user's ids with `i < j`, sorted.
    pub fn pairs_history(&self) -> Vec<(u32, u32, f64)> {
        self.history_of(|_| true)
    }

    /// Elastic energy stored in the normal and tangential springs, summed in the
    /// engine's pair order. The energy balance reads it twice per chunk, so it takes
    /// only the overlap of each pair from the contact law's geometry (the report's
    /// overlap, the same operations) and the stored history.
    pub fn elastic_energy(&self) -> f64 {
        let (kn, kt) = (self.params.kn, self.params.kt);
        let mut e = 0.0;
        for p in &self.pairs {
            let (i, j) = (p.i as usize, p.j as usize);
            let d = self.bx.delta(self.pos[i], self.pos[j]);
            let rs = self.radius[i] + self.radius[j];
            let g = contact::pair_geometry(d.x, d.y, rs);
            if g.on != 0.0 {
                let overlap = rs - g.dist;
                e += 0.5 * kn * overlap * overlap + 0.5 * kt * p.xi * p.xi;
            }
        }
        e
    }

    /// The report of every touching pair, in the engine's pair order and numbering.
    pub(super) fn reports(&self) -> impl Iterator<Item = ContactReport> + '_ {
        let parts = Particles::all(&self.pos, &self.vel, &self.vel, &self.omega, &self.radius);
        self.pairs.iter().filter_map(move |p| contact::report(p, &parts, &self.bx, &self.law, self.frictional))
    }
}

/// Adds each pair's force to its two disks, in pair order: the serial force loop,
/// and one row block of the parallel one. `force[0]` and `torque[0]` are disk
/// `r0`'s. A pair whose `j` lies at or beyond `end` (a cross pair of the block,
/// which the kernel does not evaluate: see [`Particles`]) takes its force and
/// advanced history from `cross`, the block's cross pairs evaluated beforehand, in
/// pair order; its force on `j` is left to the block that holds `j`.
///
/// Without `SPAN` (the serial loop, and the fused pass on one thread) the sink
/// holds every disk from disk 0 (`r0 = 0`, no pair beyond `end`), so it neither
/// offsets nor tests the indices, and the kernel takes the excess of the pairs;
/// with `SPAN` it keeps the excess of its pairs (the cross pairs' from `cross`).
///
/// It indexes the net forces without bounds checks (see [`Scatter::block`] for what
/// its creator promises): the checks cost 4% of the serial step at 3,760 disks.
pub(super) struct Scatter<'a, 'c, const FRICTION: bool, const SPAN: bool> {
    force: &'a mut [DVec2],
    torque: &'a mut [f64],
    r0: usize,
    end: usize,
    cross: Cross<'c>,
    /// With `SPAN`, the largest overlap excess of its pairs (see
    /// [`PairForce::excess`]); `−∞` without.
    pub(super) excess: f64,
}

/// A block's cross pairs as evaluated beforehand, with a cursor: their forces, and
/// the pairs with their advanced histories.
#[derive(Clone, Copy, Default)]
pub(super) struct Cross<'a> {
    out: &'a [PairForce],
    pairs: &'a [Pair],
    next: usize,
}

impl<'a> Cross<'a> {
    /// Block `b`'s own cross pairs (those leaving it), from the buffers of every
    /// block's (indexed as [`RowBlocks::cross`]).
    pub(super) fn outgoing(blocks: &RowBlocks, b: usize, cross_pairs: &'a [Pair], cross_out: &'a [PairForce]) -> Self {
        let (pairs, out) = blocks.outgoing(b, cross_pairs, cross_out);
        Self { out, pairs, next: 0 }
    }
}

/// Copies the row blocks' cross pairs into their buffer (sized here, with the
/// buffer of their forces): the first part of the loops over row blocks.
pub(super) fn gather_cross(
    blocks: &RowBlocks,
    pairs: &[Pair],
    cross_pairs: &mut Vec<Pair>,
    cross_out: &mut Vec<PairForce>,
) {
    cross_pairs.clear();
    cross_pairs.extend(blocks.cross.iter().map(|&k| pairs[k as usize]));
    cross_out.resize(blocks.cross.len(), PairForce::default());
}

/// Evaluates the gathered cross pairs in parallel from the state before the blocks
/// run (their histories advanced in the buffer), their forces into `cross_out`.
/// Their disks lie far apart in memory: both are fetched ahead.
#[allow(clippy::too_many_arguments)]
pub(super) fn eval_cross<const FRICTION: bool>(
    cross_pairs: &mut [Pair],
    cross_out: &mut [PairForce],
    parts: &Particles,
    bx: &PeriodicBox,
    law: &Law,
    dt_hist: f64,
    max_overlap: f64,
) {
    let parts = Particles { fetch: Fetch::Both, ..*parts };
    cross_pairs.par_chunks_mut(CHUNK).zip(cross_out.par_chunks_mut(CHUNK)).for_each(|(ps, out)| {
        // Their excess is taken where the blocks meet them (see `Scatter`).
        contact::block_forces::<FRICTION, false>(ps, &parts, bx, law, dt_hist, max_overlap, &mut Store(out));
    });
}

impl<'a, 'c, const FRICTION: bool, const SPAN: bool> Scatter<'a, 'c, FRICTION, SPAN> {
    /// The sink of the serial loop: every disk, from disk 0.
    ///
    /// # Safety
    /// As for [`Self::block`]: every pair handed to it has `i < j < force.len()`.
    pub(super) unsafe fn serial(force: &'a mut [DVec2], torque: &'a mut [f64]) -> Self {
        // SAFETY: the caller's promise is `block`'s with `r0 = 0`, `end = ∞`.
        unsafe { Self::block(force, torque, 0, usize::MAX, Cross::default()) }
    }

    /// The sink of the row block of disks `r0..end`.
    ///
    /// # Safety
    /// Every pair handed to [`Sink::put`] has `r0 ≤ i < r0 + force.len()` and, if
    /// `j < end`, `r0 ≤ j < r0 + force.len()`; without `SPAN`, every pair has
    /// `j < end` too (the sink writes `j` without testing it). The engine's pairs
    /// hold this by [`Simulation`](super::Simulation)'s invariant, and its row
    /// blocks'. Checked here: with friction as many torques as forces, and without
    /// `SPAN` that the sink starts at disk 0 and ends at or beyond the last.
    pub(super) unsafe fn block(
        force: &'a mut [DVec2],
        torque: &'a mut [f64],
        r0: usize,
        end: usize,
        cross: Cross<'c>,
    ) -> Self {
        assert!(!FRICTION || torque.len() == force.len(), "a torque per net force");
        assert!(SPAN || (r0 == 0 && end >= force.len()), "a sink without SPAN holds every disk");
        Self { force, torque, r0, end, cross, excess: f64::NEG_INFINITY }
    }

    /// The block's cross pairs with the cursor where this sink left it.
    pub(super) fn cross(&self) -> Cross<'c> {
        self.cross
    }
}

impl<const FRICTION: bool, const SPAN: bool> Sink for Scatter<'_, '_, FRICTION, SPAN> {
    #[inline(always)]
    fn put(&mut self, _: usize, pair: &mut Pair, mut pf: PairForce) {
        let (i, j) = (pair.i as usize, pair.j as usize);
        if SPAN && j >= self.end {
            let c = self.cross.next;
            pf = self.cross.out[c];
            pair.xi = self.cross.pairs[c].xi;
            self.cross.next = c + 1;
        }
        // Without `SPAN`, `r0 = 0` (checked in `block`) and every `j < end` (promised).
        let r0 = if SPAN { self.r0 } else { 0 };
        // SAFETY: `i - r0` and, where `j < end` (every pair without `SPAN`), `j - r0`
        // are below `force.len()`, and `torque.len()` with friction (the creator's
        // promise, see `block`).
        unsafe {
            *self.force.get_unchecked_mut(i - r0) += pf.f;
            if FRICTION {
                *self.torque.get_unchecked_mut(i - r0) += pf.ti;
            }
            if !SPAN || j < self.end {
                *self.force.get_unchecked_mut(j - r0) -= pf.f;
                if FRICTION {
                    *self.torque.get_unchecked_mut(j - r0) += pf.tj;
                }
            }
        }
        if SPAN {
            self.excess = self.excess.max(pf.excess);
        }
    }

    #[inline(always)]
    fn prefetch(&self, j: usize) {
        #[cfg(target_arch = "x86_64")]
        if j < self.end {
            use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
            // SAFETY: prefetching has no effect on memory; the addresses are in the slices.
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(self.force.as_ptr().add(j - self.r0) as *const i8);
                if FRICTION {
                    _mm_prefetch::<_MM_HINT_T0>(self.torque.as_ptr().add(j - self.r0) as *const i8);
                }
            }
        }
    }
}

/// Adds the forces of block `b`'s incoming cross pairs (from earlier blocks) to its
/// disks' slices `fs`, `ts` (from the block's first disk): the first terms of their
/// sums, in pair order.
pub(super) fn incoming_cross<const FRICTION: bool>(
    blocks: &RowBlocks,
    b: usize,
    cross_pairs: &[Pair],
    cross_out: &[PairForce],
    fs: &mut [DVec2],
    ts: &mut [f64],
) {
    let r0 = blocks.rows[b];
    for &c in &blocks.cross_in[blocks.cross_in_start[b]..blocks.cross_in_start[b + 1]] {
        let (pf, j) = (&cross_out[c as usize], cross_pairs[c as usize].j as usize);
        fs[j - r0] -= pf.f;
        if FRICTION {
            ts[j - r0] += pf.tj;
        }
    }
}

/// Stores each pair's force in a per-pair buffer (of the run handed to the kernel).
pub(super) struct Store<'a>(pub(super) &'a mut [PairForce]);

impl Sink for Store<'_> {
    #[inline(always)]
    fn put(&mut self, k: usize, _: &mut Pair, pf: PairForce) {
        self.0[k] = pf;
    }
}
