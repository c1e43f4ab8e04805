//! The force evaluation of a sleeping step: the pairs with an awake free disk
//! evaluated in pair order and scattered, the kept forces gathered for the disks next
//! to them and the loaded ones, and the wakes that the step's forces call for.

use glam::DVec2;

use super::super::Simulation;
use super::super::forces::Store;
use super::{Kept, Sleep};
use crate::contact::{self, Pair, PairForce, Particles, Sink};
use crate::error::Result;

impl Simulation {
    /// Evaluates `pairs` (copies of the engine's) into `out`; returns the largest
    /// overlap excess.
    pub(super) fn eval_pairs(&self, pairs: &mut [Pair], out: &mut [PairForce], dt_hist: f64, predicted: bool) -> f64 {
        let vel_n = if predicted { &self.vel_pred } else { &self.vel };
        let parts = Particles::all(&self.pos, &self.vel, vel_n, &self.omega, &self.radius);
        let mut sink = Store(out);
        let kernel =
            if self.frictional { contact::block_forces::<true, false> } else { contact::block_forces::<false, false> };
        kernel(pairs, &parts, &self.bx, &self.law, dt_hist, self.max_overlap, &mut sink)
    }

    /// The loads at the current time as `(internal disk, force)`, sorted by disk.
    fn load_table(&self) -> Vec<(u32, DVec2)> {
        let mut t: Vec<(u32, DVec2)> = self.loads.iter().map(|l| (l.disk, l.force * l.factor(self.time))).collect();
        t.sort_by_key(|l| l.0);
        t
    }

    /// The net force and torque of each of `disks` from its weight, its load and the
    /// last force of each of its pairs, in pair order (the operations of the plain
    /// loops).
    fn gather_disks(&mut self, disks: &[u32], loads: &[(u32, DVec2)]) {
        let weight = self.weighs().then_some(self.gravity);
        let frictional = self.frictional;
        let Self { sleep, rows: r, force, torque, mass, fixed, .. } = self;
        let pf = &sleep.pair_force;
        for &k in disks {
            let k = k as usize;
            let mut f = match weight {
                Some(g) if !fixed[k] => DVec2::new(0.0, -(mass[k] * g)),
                _ => DVec2::ZERO,
            };
            if !loads.is_empty() {
                if let Ok(l) = loads.binary_search_by_key(&(k as u32), |l| l.0) {
                    f += loads[l].1;
                }
            }
            let mut t = 0.0;
            for &p in &r.in_pairs[r.in_start[k] as usize..r.in_start[k + 1] as usize] {
                f -= pf[p as usize].f;
                t += pf[p as usize].tj;
            }
            for c in &pf[r.row_start[k] as usize..r.row_start[k + 1] as usize] {
                f += c.f;
                t += c.ti;
            }
            force[k] = f;
            if frictional {
                torque[k] = t;
            }
        }
    }

    // ----- the step -----------------------------------------------------------------

    /// The net forces while sleeping: the pairs with an awake disk evaluated (`dt_hist`
    /// and `predicted` as [`Simulation::pair_forces`]), and the net force of every
    /// awake disk, every disk of an evaluated pair and every loaded one brought up to
    /// date; a sleeping one among them above the wake threshold wakes, before the
    /// step's second half-kick.
    ///
    /// The awake disks' net forces start at their weights (torques at 0); the active
    /// pairs, copied in pair order into a buffer, go through the pair kernel, whose
    /// sink writes each pair's advanced spring back to the list, keeps its force and
    /// adds it to both disks' net forces, in pair order, as the plain step's scatter
    /// does. An awake disk has every pair of it active, so its sum is the plain
    /// step's, term by term. The other disks of the evaluated pairs (asleep or fixed:
    /// their kept pairs are not in the buffer) and the loaded disks are then gathered
    /// afresh from the pairs' stored forces, in pair order, over what the scatter
    /// left them: the same operations, in the same order, as gathering every disk.
    pub(in crate::simulation) fn sleep_forces(&mut self, dt_hist: f64, predicted: bool) -> Result<()> {
        self.sleep_lists();
        let sliding = self.frictional && self.sleep.params.is_some_and(|p| p.wake_sliding);
        let mut woken = vec![];
        let excess = if self.frictional {
            self.eval_active::<true>(dt_hist, predicted, sliding, &mut woken)
        } else {
            self.eval_active::<false>(dt_hist, predicted, sliding, &mut woken)
        };
        self.forces_stale = false;
        if excess > 0.0 {
            return Err(self.overlap_error(dt_hist == 0.0 && !predicted));
        }
        // The disks to gather, each once: the boundary, and the loaded disks.
        let s = &mut self.sleep;
        let mut gather = std::mem::take(&mut s.gather);
        gather.clear();
        gather.extend_from_slice(&s.boundary);
        for l in &self.loads {
            if s.bpos[l.disk as usize] == u32::MAX {
                gather.push(l.disk);
            }
        }
        self.gather_and_wake(&gather);
        for k in woken {
            let k = k as usize;
            if self.sleep.asleep[k] {
                self.wake(k);
            }
        }
        self.sleep.gather = gather;
        // The disks woken take the step's second half-kick.
        self.sleep_lists();
        Ok(())
    }

    /// The awake disks' net forces started at their weights, and the active pairs
    /// evaluated in pair order through [`Active`]; leaves in `woken` the disks of the
    /// pairs whose contact formed and (with `sliding`) of those at the sliding bound.
    /// Returns the largest overlap excess.
    fn eval_active<const FRICTION: bool>(
        &mut self,
        dt_hist: f64,
        predicted: bool,
        sliding: bool,
        woken: &mut Vec<u32>,
    ) -> f64 {
        let weight = self.weighs().then_some(self.gravity);
        let Self { sleep: s, pairs, pos, vel, vel_pred, omega, radius, force, torque, mass, bx, law, .. } = self;
        // (The drift pass has done it, unless a disk woke since.)
        let runs: &[(usize, usize)] = if std::mem::take(&mut s.weighed) { &[] } else { &s.awake_runs };
        for &(a, e) in runs {
            for k in a..e {
                force[k] = match weight {
                    Some(g) => DVec2::new(0.0, -(mass[k] * g)),
                    None => DVec2::ZERO,
                };
            }
            if FRICTION {
                torque[a..e].iter_mut().for_each(|t| *t = 0.0);
            }
        }
        let Sleep { active, n_active, buf_pairs, buf_idx, pair_force, .. } = s;
        buf_pairs.clear();
        buf_idx.clear();
        buf_pairs.reserve(*n_active);
        buf_idx.reserve(*n_active);
        let cap = buf_pairs.capacity().min(buf_idx.capacity());
        let (bp, bi) = (buf_pairs.as_mut_ptr(), buf_idx.as_mut_ptr());
        let mut c = 0;
        active.for_each(|p| {
            assert!(c < cap, "more active pairs than counted");
            // SAFETY: `c` is below both buffers' capacity (just checked).
            unsafe {
                bp.add(c).write(pairs[p]);
                bi.add(c).write(p as u32);
            }
            c += 1;
        });
        // SAFETY: the first `c` entries of both were written above.
        unsafe {
            buf_pairs.set_len(c);
            buf_idx.set_len(c);
        }
        // Padded to groups of four (copies of the last pair, whose results the sink
        // drops), which the kernel's AVX pass takes whole.
        if let Some(&last) = buf_pairs.last() {
            while buf_pairs.len() % 4 != 0 {
                buf_pairs.push(last);
            }
        }
        let vel_n = if predicted { &*vel_pred } else { &*vel };
        let parts = Particles::all(pos, vel, vel_n, omega, radius);
        let n = force.len();
        assert!(buf_idx.len() <= buf_pairs.len() && pair_force.len() == pairs.len(), "a force per pair");
        assert!(torque.len() == n && radius.len() == n, "a torque per disk");
        let mut sink = Active::<FRICTION> { pairs, pair_force, idx: buf_idx, force, torque, sliding, woken };
        // SAFETY: the buffer holds copies of the engine's pairs, which have
        // `i < j < n` (the invariant of `Simulation::pairs`), and `parts` every disk.
        unsafe {
            contact::block_forces_unchecked::<FRICTION, false>(
                buf_pairs,
                &parts,
                bx,
                law,
                dt_hist,
                self.max_overlap,
                &mut sink,
            )
        }
    }

    /// The net force of each of `disks` gathered from its pairs' stored forces (and its
    /// weight and load), then every sleeping one of them over the wake threshold woken.
    pub(super) fn gather_and_wake(&mut self, disks: &[u32]) {
        let loads = self.load_table();
        self.gather_disks(disks, &loads);
        let (_, _, wake2) = self.thresholds2();
        for &k in disks {
            let k = k as usize;
            if self.sleep.asleep[k] && self.over_wake(k, wake2) {
                self.wake(k);
            }
        }
    }
}

/// The sink of the sleeping step's pair kernel (see [`Simulation::sleep_forces`]):
/// pair `k` of the buffer is pair `idx[k]` of the list. Writes the advanced spring
/// back to the list, adds the force to both disks' net forces (as the plain step's
/// scatter does), keeps it, and notes the disks of a pair whose force was zero at
/// its last evaluation and is not now (a contact that forms), and with `sliding`
/// those of a pair at the sliding bound.
struct Active<'a, const FRICTION: bool> {
    pairs: &'a mut [Pair],
    pair_force: &'a mut [Kept],
    idx: &'a [u32],
    force: &'a mut [DVec2],
    torque: &'a mut [f64],
    sliding: bool,
    woken: &'a mut Vec<u32>,
}

impl<const FRICTION: bool> Sink for Active<'_, FRICTION> {
    #[inline(always)]
    fn put(&mut self, k: usize, pair: &mut Pair, pf: PairForce) {
        if k >= self.idx.len() {
            // The padding.
            return;
        }
        let (i, j) = (pair.i as usize, pair.j as usize);
        // SAFETY: `k` is below `idx`'s length (just checked); `idx` holds indices of the list (each indexed it, checked,
        // when the buffer was filled; `pair_force` has its length, checked there); `i < j < n` (the engine's pairs'
        // invariant), and `force` and `torque` hold the n disks (checked there).
        let p = unsafe { *self.idx.get_unchecked(k) } as usize;
        unsafe {
            if FRICTION {
                self.pairs.get_unchecked_mut(p).xi = pair.xi;
            }
            *self.force.get_unchecked_mut(i) += pf.f;
            if FRICTION {
                *self.torque.get_unchecked_mut(i) += pf.ti;
            }
            *self.force.get_unchecked_mut(j) -= pf.f;
            if FRICTION {
                *self.torque.get_unchecked_mut(j) += pf.tj;
            }
            let last = self.pair_force.get_unchecked_mut(p);
            if last.f == DVec2::ZERO && pf.f != DVec2::ZERO {
                // A contact forms (or loads again): its sleeping disk wakes.
                self.woken.push(pair.i);
                self.woken.push(pair.j);
            }
            *last = Kept::of(&pf);
        }
        if self.sliding {
            let (ft2, f2) = (pf.ft * pf.ft, pf.f.length_squared());
            let bound = 0.95 * pair.mu;
            if f2 > 0.0 && ft2 >= bound * bound * (f2 - ft2) {
                self.woken.push(pair.i);
                self.woken.push(pair.j);
            }
        }
    }
}
