//! The step in one pass over the pair list: the pair forces of a step and, disk by
//! disk as their net forces complete, the first half of the next step.
//!
//! Why: a large scene does not fit in the caches, and the separate passes (pair
//! forces, then the integrator's kick and drift) each stream every disk's data from
//! memory; on several threads each pass is also a parallel region of its own, and
//! its disks land on other cores than the next pass's. A disk's net force is
//! complete once the pair list has passed its row: the pairs are sorted by `(i, j)`
//! with `i < j`, so every pair of disk `k` is in a row `≤ k`. After the pairs up
//! to the start of row `r`, every disk below `r` has its net force and no later
//! pair reads it: its half-kicks and drift ([`super::integrate`]) run then, while
//! its data is still in the cache.
//!
//! On several threads the pass runs per row block ([`crate::neighbor::blocks`]):
//! the cross pairs first, evaluated into a buffer from the state before the step;
//! then every block on its own disks, adding the incoming cross pairs, its pairs
//! (its own cross pairs from the buffer, so that it reads no disk of another block
//! while that block drifts its disks) and drifting its disks as they complete. A
//! scene whose cross pairs are not few (a disk order without spatial coherence)
//! takes the passes apart.
//!
//! Bits: each disk's pair forces are summed in pair order by the same kernel and
//! sink as the loops apart, and the integrator's pass is elementwise with exact
//! maxima, so the fused pass gives the bits of the two passes it replaces (tests
//! run the same steps both ways, on one thread and on several).
//!
//! What it leaves to the step loop: a failed step. The pass has drifted the disks
//! before it knows that a pair overlaps too much, so [`Simulation::run`] replays a
//! failed chunk from its rollback copy with the passes apart, which fails at the
//! same step with the error of that state.

use glam::DVec2;
use rayon::prelude::*;

use super::forces::{Cross, Scatter, eval_cross, gather_cross, incoming_cross};
use super::integrate::{RunArrays, StepConsts, kick_drift_slice, max_both};
use super::state::Derived;
use super::{Simulation, Skips};
use crate::contact::{self, Law, Pair, Particles};
use crate::pool;
use crate::space::PeriodicBox;

/// Pairs evaluated between two integrator sweeps of the fused pass: enough to
/// keep the kernel's AVX groups full and its calls few, few enough that the disks
/// they complete (about 2,000) are still in the core's cache.
const FUSE_PAIRS: usize = 4096;

/// How a step runs (see [`Simulation::step_path`]).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Path {
    Serial,
    Blocks,
    Apart,
}

/// The constants of a fused pass.
#[derive(Clone, Copy)]
struct Consts<'a> {
    c: &'a StepConsts,
    bx: PeriodicBox,
    law: Law,
    dt_hist: f64,
    max_overlap: f64,
}

/// What every part of the fused pass reads: the constants, and the disks' arrays
/// that no step changes.
struct Shared<'a> {
    k: Consts<'a>,
    radius: &'a [f64],
    mass: &'a [f64],
    inv_mass: &'a [f64],
    inv_inertia: &'a [f64],
    ref_pos: &'a [DVec2],
    fixed: Option<&'a [bool]>,
    /// The free runs the integrator walks.
    runs: &'a [(usize, usize)],
}

/// The disks `r0..r1` of a part of the fused pass (every array from disk `r0`) and
/// the pairs of their rows.
struct Span<'a> {
    r0: usize,
    r1: usize,
    pos: &'a mut [DVec2],
    vel: &'a mut [DVec2],
    vel_pred: &'a mut [DVec2],
    omega: &'a mut [f64],
    force: &'a mut [DVec2],
    torque: &'a mut [f64],
    pairs: &'a mut [Pair],
}

impl Simulation {
    /// How a step of [`Simulation::run`] runs now: fused on one thread (where the
    /// force loop and the integrator run serially), fused over row blocks (where the
    /// force loop runs over them), or the passes apart.
    fn step_path(&self) -> Path {
        match self.parallel_pairs() {
            true if self.blocks.worthwhile(self.pairs.len()) => Path::Blocks,
            false if !self.parallel_disks() => Path::Serial,
            _ => Path::Apart,
        }
    }

    /// Whether [`Simulation::run`]'s steps take the fused pass.
    pub(super) fn fuses(&self) -> bool {
        !self.sleep.on() && self.step_path() != Path::Apart
    }

    /// The pair forces of the step in progress (its history advanced, the dashpot on
    /// the predicted velocities), then, for each disk whose net force is complete,
    /// the step's pending second half-kick and the next step's first half-kick,
    /// drift and weight ([`Self::kick_drift`] with `pending`). Returns the largest
    /// overlap excess (> 0: the step failed) and the maxima of the drift. A scene
    /// that [`Self::fuses`] no longer (its neighbour list rebuilt into another
    /// shape) takes the passes apart, with the same results.
    pub(super) fn forces_and_next_drift(&mut self) -> (f64, (f64, f64)) {
        let c = self.step_consts(0.0, true);
        let got = match (self.step_path(), self.frictional) {
            (Path::Apart, _) => {
                if self.pair_forces(self.dt, true).is_err() {
                    // The failed step, for the replay to state.
                    return (f64::INFINITY, (0.0, 0.0));
                }
                return (f64::NEG_INFINITY, self.kick_drift(0.0, true));
            }
            (Path::Serial, true) => self.fused::<true>(&c),
            (Path::Serial, false) => self.fused::<false>(&c),
            (Path::Blocks, true) => self.fused_blocks::<true>(&c),
            (Path::Blocks, false) => self.fused_blocks::<false>(&c),
        };
        self.forces_stale = true;
        got
    }

    /// The fused pass on one thread: the whole scene as one span.
    fn fused<const FRICTION: bool>(&mut self, c: &StepConsts) -> (f64, (f64, f64)) {
        let n = self.len();
        let k = Consts { c, bx: self.bx, law: self.law, dt_hist: self.dt, max_overlap: self.max_overlap };
        let Self { pos, vel, vel_pred, omega, force, torque, radius, mass, fixed, ref_pos, pairs, d, skips, .. } = self;
        let sh = Shared::of(k, radius, mass, ref_pos, fixed, d, skips);
        let span = Span { r0: 0, r1: n, pos, vel, vel_pred, omega, force, torque, pairs };
        span_pass::<FRICTION, false>(&sh, span, Cross::default())
    }

    /// The fused pass over row blocks, in parallel: the cross pairs into their
    /// buffer, then every block's span with its incoming and its own cross pairs.
    fn fused_blocks<const FRICTION: bool>(&mut self, c: &StepConsts) -> (f64, (f64, f64)) {
        let k = Consts { c, bx: self.bx, law: self.law, dt_hist: self.dt, max_overlap: self.max_overlap };
        let Self {
            pos,
            vel,
            vel_pred,
            omega,
            force,
            torque,
            radius,
            mass,
            fixed,
            ref_pos,
            pairs,
            blocks,
            cross_pairs,
            cross_out,
            d,
            skips,
            pool,
            ..
        } = self;
        let sh = Shared::of(k, radius, mass, ref_pos, fixed, d, skips);
        gather_cross(blocks, pairs, cross_pairs, cross_out);
        let (blocks, sh) = (&*blocks, &sh);
        let run = move || {
            let k = &sh.k;
            let parts = Particles::all(pos, vel, vel_pred, omega, sh.radius);
            eval_cross::<FRICTION>(cross_pairs, cross_out, &parts, &k.bx, &k.law, k.dt_hist, k.max_overlap);
            // Each block's span: its rows of every disk array, and its pairs.
            let mut spans = Vec::with_capacity(blocks.len());
            let mut rest = Span { r0: 0, r1: pos.len(), pos, vel, vel_pred, omega, force, torque, pairs };
            for b in 0..blocks.len() {
                let (span, tail) = rest.split(blocks.rows[b + 1], blocks.pairs[b + 1] - blocks.pairs[b]);
                spans.push((b, span));
                rest = tail;
            }
            let (cross_pairs, cross_out) = (&*cross_pairs, &*cross_out);
            spans
                .into_par_iter()
                .map(|(b, span)| {
                    incoming_cross::<FRICTION>(blocks, b, cross_pairs, cross_out, span.force, span.torque);
                    span_pass::<FRICTION, true>(sh, span, Cross::outgoing(blocks, b, cross_pairs, cross_out))
                })
                .reduce(|| (f64::NEG_INFINITY, (0.0, 0.0)), |a, b| (a.0.max(b.0), max_both(a.1, b.1)))
        };
        pool::install(pool, run)
    }
}

impl<'a> Shared<'a> {
    fn of(
        k: Consts<'a>,
        radius: &'a [f64],
        mass: &'a [f64],
        ref_pos: &'a [DVec2],
        fixed: &'a [bool],
        d: &'a Derived,
        skips: &Skips,
    ) -> Self {
        Self {
            k,
            radius,
            mass,
            inv_mass: &d.inv_mass,
            inv_inertia: &d.inv_inertia,
            ref_pos,
            fixed: (!skips.fixed).then_some(fixed),
            runs: d.walked(skips.fixed),
        }
    }
}

impl<'a> Span<'a> {
    /// The disks before `row` with the first `n_pairs` pairs, and the rest.
    fn split(self, row: usize, n_pairs: usize) -> (Self, Self) {
        let at = row - self.r0;
        let (pos, pos2) = self.pos.split_at_mut(at);
        let (vel, vel2) = self.vel.split_at_mut(at);
        let (vel_pred, vel_pred2) = self.vel_pred.split_at_mut(at);
        let (omega, omega2) = self.omega.split_at_mut(at);
        let (force, force2) = self.force.split_at_mut(at);
        let (torque, torque2) = self.torque.split_at_mut(at);
        let (pairs, pairs2) = self.pairs.split_at_mut(n_pairs);
        (
            Self { r0: self.r0, r1: row, pos, vel, vel_pred, omega, force, torque, pairs },
            Self {
                r0: row,
                r1: self.r1,
                pos: pos2,
                vel: vel2,
                vel_pred: vel_pred2,
                omega: omega2,
                force: force2,
                torque: torque2,
                pairs: pairs2,
            },
        )
    }
}

/// The fused pass over one span: the pairs `FUSE_PAIRS` at a time, and after each
/// run of them the free disks whose rows it has passed. `cross` holds the span's
/// own cross pairs (pairs to disks beyond `r1`), evaluated beforehand.
fn span_pass<const FRICTION: bool, const SPAN: bool>(sh: &Shared, sp: Span, cross: Cross) -> (f64, (f64, f64)) {
    let Span { r0, r1, pos, vel, vel_pred, omega, force, torque, pairs } = sp;
    let mut acc = (0.0, 0.0);
    let mut cross = cross;
    let mut excess = f64::NEG_INFINITY;
    // The disks below `done` have been integrated; `run` is the first free run not
    // wholly below it.
    let mut done = r0;
    let mut run = sh.runs.partition_point(|r| r.1 <= r0);
    let np = pairs.len();
    let mut p0 = 0;
    loop {
        let p1 = (p0 + FUSE_PAIRS).min(np);
        {
            let parts = Particles { first: r0, end: r1, ..Particles::all(pos, vel, vel_pred, omega, sh.radius) };
            // SAFETY: the span's pairs have `r0 ≤ i < r1` and `i < j < n` (its rows;
            // the invariant of `Simulation::pairs`); `parts` and the net forces hold
            // its disks `r0..r1` (indexed from `r0`), the radii every disk.
            unsafe {
                let mut sink = Scatter::<FRICTION, SPAN>::block(force, torque, r0, r1, cross);
                let kernel = contact::block_forces_unchecked::<FRICTION, SPAN>(
                    &mut pairs[p0..p1],
                    &parts,
                    &sh.k.bx,
                    &sh.k.law,
                    sh.k.dt_hist,
                    sh.k.max_overlap,
                    &mut sink,
                );
                // The kernel's excess without `SPAN`, the sink's with it.
                excess = excess.max(kernel).max(sink.excess);
                cross = sink.cross();
            }
        }
        let complete = if p1 < np { pairs[p1].i as usize } else { r1 };
        // The free disks in [done, complete), run by run.
        while run < sh.runs.len() && sh.runs[run].0 < complete {
            let (s, e) = (sh.runs[run].0.max(done), sh.runs[run].1.min(complete));
            if s < e {
                let (a, b) = (s - r0, e - r0);
                let span = RunArrays {
                    pos: &mut pos[a..b],
                    vel: &mut vel[a..b],
                    vel_pred: &mut vel_pred[a..b],
                    omega: &mut omega[a..b],
                    force: &mut force[a..b],
                    torque: &mut torque[a..b],
                    inv_mass: &sh.inv_mass[s..e],
                    inv_inertia: &sh.inv_inertia[s..e],
                    mass: &sh.mass[s..e],
                    ref_pos: &sh.ref_pos[s..e],
                    fixed: sh.fixed.map(|f| &f[s..e]),
                };
                acc = max_both(acc, kick_drift_slice(&sh.k.bx, sh.k.c, span));
            }
            if sh.runs[run].1 > complete {
                break;
            }
            run += 1;
        }
        done = complete;
        if p1 == np {
            break;
        }
        p0 = p1;
    }
    (excess, acc)
}
