//! The serial step in one pass over the pair list: the pair forces of a step and,
//! disk by disk as their net forces complete, the first half of the next step.
//!
//! Why: a large scene does not fit in the caches, and the separate passes (pair
//! forces, then the integrator's kick and drift) each stream every disk's data from
//! memory. A disk's net force is complete once the pair list has passed its row:
//! the pairs are sorted by `(i, j)` with `i < j`, so every pair of disk `k` is in a
//! row `≤ k`. After the pairs up to the start of row `r`, every disk below `r`
//! has its net force, and no later pair reads it: its half-kicks and drift
//! ([`super::integrate`]) run then, while its data is still in the cache.
//!
//! Bits: each disk's pair forces are summed in pair order by the same kernel and
//! sink as the serial loop, and the integrator's pass is elementwise with exact
//! maxima, so the fused pass gives the bits of the two passes it replaces (tests
//! run the same steps both ways).
//!
//! What it leaves to the step loop: a failed step. The pass has drifted the disks
//! before it knows that a pair overlaps too much, so [`Simulation::run`] replays a
//! failed chunk from its rollback copy with the passes apart, which fails at the
//! same step with the error of that state.

use super::Simulation;
use super::forces::Scatter;
use super::integrate::{RunArrays, StepConsts, kick_drift_slice, max_both};
use crate::contact::{self, Particles};

/// Pairs evaluated between two integrator sweeps of the fused pass: enough to
/// keep the kernel's AVX groups full (32 pairs each), few enough that the disks
/// they complete are still in the first-level cache.
const FUSE_PAIRS: usize = 4096;

impl Simulation {
    /// Whether [`Simulation::run`]'s steps take the fused pass: when both the force
    /// loop and the integrator run serially.
    pub(super) fn fuses(&self) -> bool {
        let parallel_pairs = self.threads() > 1 && self.pairs.len() >= self.parallel_min_pairs;
        !parallel_pairs && !self.parallel_disks()
    }

    /// The pair forces of the step in progress (its history advanced, the dashpot on
    /// the predicted velocities), then, for each disk whose net force is complete,
    /// the step's pending second half-kick and the next step's first half-kick,
    /// drift and weight ([`Self::kick_drift`] with `pending`). Returns the largest
    /// overlap excess (> 0: the step failed) and the maxima of the drift.
    pub(super) fn forces_and_next_drift(&mut self) -> (f64, (f64, f64)) {
        let c = self.step_consts(0.0, true);
        let got = if self.frictional { self.fused::<true>(&c) } else { self.fused::<false>(&c) };
        self.forces_stale = true;
        got
    }

    fn fused<const FRICTION: bool>(&mut self, c: &StepConsts) -> (f64, (f64, f64)) {
        let n = self.len();
        let (dt_hist, max_overlap, bx, law) = (self.dt, self.max_overlap, self.bx, self.law);
        let Self { pos, vel, vel_pred, omega, force, torque, radius, mass, fixed, ref_pos, pairs, d, skips, .. } = self;
        let runs = d.walked(skips.fixed);
        let fixed = (!skips.fixed).then_some(&fixed[..]);
        let mut acc = (0.0, 0.0);
        let mut excess = f64::NEG_INFINITY;
        // The disks below `done` have been integrated; `run` is the first free run
        // not wholly below it.
        let (mut done, mut run, mut p0) = (0, 0, 0);
        let np = pairs.len();
        loop {
            let p1 = (p0 + FUSE_PAIRS).min(np);
            {
                let parts = Particles { pos, vel, vel_n: vel_pred, omega, radius };
                let mut sink = Scatter::<FRICTION>::serial(force, torque, radius);
                contact::block_forces::<FRICTION>(
                    &mut pairs[p0..p1],
                    &parts,
                    &bx,
                    &law,
                    dt_hist,
                    max_overlap,
                    &mut sink,
                );
                excess = excess.max(sink.excess);
            }
            let complete = if p1 < np { pairs[p1].i as usize } else { n };
            // The free disks in [done, complete), run by run.
            while run < runs.len() && runs[run].0 < complete {
                let (s, e) = (runs[run].0.max(done), runs[run].1.min(complete));
                if s < e {
                    let span = RunArrays {
                        pos: &mut pos[s..e],
                        vel: &mut vel[s..e],
                        vel_pred: &mut vel_pred[s..e],
                        omega: &mut omega[s..e],
                        force: &mut force[s..e],
                        torque: &mut torque[s..e],
                        inv_mass: &d.inv_mass[s..e],
                        inv_inertia: &d.inv_inertia[s..e],
                        mass: &mass[s..e],
                        ref_pos: &ref_pos[s..e],
                        fixed: fixed.map(|f| &f[s..e]),
                    };
                    acc = max_both(acc, kick_drift_slice(&bx, c, span));
                }
                if runs[run].1 > complete {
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
}
