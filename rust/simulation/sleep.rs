//! Disks at rest go to sleep, and pairs between them keep their force.
//!
//! A free disk whose speed, spin, net force and torque stay below thresholds for a
//! window of consecutive steps goes to sleep: its velocity, spin and predicted
//! velocity are set to exactly zero, and it is neither integrated nor counted in a
//! quench's sums. A pair of two disks that do not move (both asleep, or asleep and
//! fixed) has a constant overlap and tangential spring and no dashpot force, so
//! its force is constant: it is evaluated once, at rest, when it goes quiet, and
//! kept ([`Sleep::pair_force`]). Each step evaluates only the pairs with an awake
//! free disk, and gathers the net force of the disks they touch (and of the awake
//! and loaded disks) from the stored force of every pair of theirs, in pair order.
//!
//! A sleeping disk wakes as soon as
//! - its net force or torque (the kept pairs, the evaluated ones, its weight and its
//!   load) exceeds the wake threshold: checked at the force evaluation of every step
//!   in which a pair of it was evaluated or it carries a load, so that no step runs
//!   with a sleeping disk above the threshold (it wakes before the step's second
//!   half-kick, which then moves it);
//! - an awake disk comes within the neighbour skin: a new candidate pair of the
//!   neighbour list between an awake and a sleeping disk wakes the sleeping one;
//! - it is changed from outside: velocities or spins set, a load applied or removed
//!   on it, a state imported (every disk wakes; disks added come in awake, and wake
//!   their neighbours by the skin rule).
//!
//! The one change to the dynamics: the motion of a disk whose residuals stayed
//! below the thresholds is set to zero, as a FIRE restart does for the whole, and
//! the dashpots of its quiet pairs with it.
//!
//! Determinism: which disks sleep depends on the state alone (the per-disk counts
//! of quiet steps are part of it), the lists are in the engine's internal order
//! (a function of the geometry), and the sleeping step runs serially: the bits are
//! the same for any thread count and any numbering. With every disk awake the
//! sleeping step does the operations of the plain step, in the same order (the
//! gather sums each disk's pairs in pair order, as the scatter does), so it gives
//! the same bits; without sleep parameters (or with the `sleep` skip off) the
//! engine never enters this room.

use glam::DVec2;

use super::Simulation;
use super::forces::Store;
use super::integrate::{local_damping, local_damping_torque};
use crate::contact::{self, Pair, PairForce, Particles};
use crate::error::Result;
use crate::invalid;

/// When a free disk goes to sleep and when it wakes. Forces and torques (as
/// `|τ|/R`) are in units of `<m> g`, speeds and spins (as `|ω| R`) in units of
/// `sqrt(g <d>)`, as the tolerances of a relaxation (`g = 1` without gravity).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SleepParams {
    /// A disk sleeps once `|F|` and `|τ|/R` stay below `force` ...
    pub force: f64,
    /// ... and `|v|` and `|ω| R` below `velocity` ...
    pub velocity: f64,
    /// ... for `window` consecutive steps.
    pub window: u32,
    /// A sleeping disk wakes when `|F|` or `|τ|/R` exceeds `wake` (at least `force`).
    pub wake: f64,
    /// A sleeping disk also wakes when a contact of it with an awake disk comes to
    /// 95% of the Coulomb bound (`|F_t| >= 0.95 mu |F_n|`): it would slide against a
    /// neighbour that cannot give way.
    pub wake_sliding: bool,
}

impl SleepParams {
    /// The thresholds tied to the tolerances of a relaxation: a disk sleeps below
    /// half of each tolerance for 20 steps and wakes above 0.9 of the force
    /// tolerance, so that a sleeping disk passes the static criterion.
    pub fn for_tolerances(tol_force: f64, tol_velocity: f64) -> Self {
        Self {
            force: 0.5 * tol_force,
            velocity: 0.5 * tol_velocity,
            window: 20,
            wake: 0.9 * tol_force,
            wake_sliding: false,
        }
    }

    pub fn validate(&self) -> Result<()> {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        if !(ok(self.force) && ok(self.velocity) && ok(self.wake)) || self.wake < self.force || self.window == 0 {
            return Err(invalid!(
                "sleep: force = {}, velocity = {}, wake = {}, window = {}: need finite thresholds >= 0, \
                 wake >= force and a window of at least 1 step",
                self.force,
                self.velocity,
                self.wake,
                self.window
            ));
        }
        Ok(())
    }
}

/// What sleeping did and saved, counted over every step since the engine was made
/// (also without sleeping: then every free disk is awake and every pair evaluated).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SleepCounters {
    /// Steps taken.
    pub steps: u64,
    /// Free disks integrated, summed over the steps.
    pub awake_disk_steps: u64,
    /// Pairs evaluated, summed over the steps.
    pub pair_evals: u64,
    /// Disks that went to sleep, and that woke.
    pub sleeps: u64,
    pub wakes: u64,
}

/// The sleeping state of a simulation (see the module doc). Empty and unused while
/// `params` is `None`.
#[derive(Clone, Debug, Default)]
pub(super) struct Sleep {
    pub(super) params: Option<SleepParams>,
    /// Per disk (internal order): asleep, and consecutive quiet steps.
    pub(super) asleep: Vec<bool>,
    quiet: Vec<u32>,
    /// The awake free disks, ascending; the pairs with an awake free disk (in the
    /// order the events made it: the order of evaluation changes no bit); whether
    /// each pair is in that list, and where; the pairs gone quiet since the kept
    /// forces were last brought up to date.
    awake: Vec<u32>,
    active: Vec<u32>,
    pair_active: Vec<bool>,
    active_pos: Vec<u32>,
    pending: Vec<u32>,
    /// The last force of every pair (kept for the quiet ones).
    pair_force: Vec<PairForce>,
    /// The lists follow the flags; the kept forces are those of the pairs at rest.
    lists_ok: bool,
    kept_ok: bool,
    /// Scratch: the active pairs and their forces, the disks to gather and their stamps.
    buf_pairs: Vec<Pair>,
    buf_out: Vec<PairForce>,
    gather: Vec<u32>,
    stamp: Vec<u32>,
    stamp_now: u32,
    pub(super) counters: SleepCounters,
}

impl Sleep {
    pub(super) fn new(n: usize, params: Option<SleepParams>) -> Self {
        Self { params, asleep: vec![false; n], quiet: vec![0; n], stamp: vec![0; n], ..Self::default() }
    }

    pub(super) fn on(&self) -> bool {
        self.params.is_some()
    }

    /// The sleeping flags while sleeping (internal order).
    pub(super) fn flags(&self) -> Option<&[bool]> {
        self.on().then_some(&self.asleep[..])
    }

    /// Makes this a copy of `src`, reusing its buffers (every field named).
    pub(super) fn copy_from(&mut self, src: &Sleep) {
        let Sleep {
            params,
            asleep,
            quiet,
            awake,
            active,
            pair_active,
            active_pos,
            pending,
            pair_force,
            lists_ok,
            kept_ok,
            buf_pairs: _,
            buf_out: _,
            gather: _,
            stamp,
            stamp_now,
            counters,
        } = src;
        self.params = *params;
        self.asleep.clone_from(asleep);
        self.quiet.clone_from(quiet);
        self.awake.clone_from(awake);
        self.active.clone_from(active);
        self.pair_active.clone_from(pair_active);
        self.active_pos.clone_from(active_pos);
        self.pending.clone_from(pending);
        self.pair_force.clone_from(pair_force);
        (self.lists_ok, self.kept_ok, self.stamp_now, self.counters) = (*lists_ok, *kept_ok, *stamp_now, *counters);
        self.stamp.clone_from(stamp);
    }

    /// Disks `n_old..n` added, awake.
    pub(super) fn extend(&mut self, n: usize) {
        self.asleep.resize(n, false);
        self.quiet.resize(n, 0);
        self.stamp.resize(n, 0);
        self.lists_ok = false;
    }

    /// The per-disk state moved with the disks (`out[k] = v[perm[k]]`).
    pub(super) fn permute(&mut self, perm: &[u32]) {
        self.asleep = perm.iter().map(|&k| self.asleep[k as usize]).collect();
        self.quiet = perm.iter().map(|&k| self.quiet[k as usize]).collect();
        self.lists_ok = false;
    }

    /// The neighbour list changed: the kept forces are to be found again.
    pub(super) fn rebuilt(&mut self) {
        self.lists_ok = false;
        self.kept_ok = false;
    }

    /// Bytes held (see [`Simulation::memory_bytes`]).
    pub(super) fn bytes(&self) -> usize {
        fn b<T>(v: &Vec<T>) -> usize {
            v.capacity() * std::mem::size_of::<T>()
        }
        b(&self.asleep)
            + b(&self.quiet)
            + b(&self.awake)
            + b(&self.active)
            + b(&self.pair_active)
            + b(&self.active_pos)
            + b(&self.pending)
            + b(&self.pair_force)
            + b(&self.buf_pairs)
            + b(&self.buf_out)
            + b(&self.gather)
            + b(&self.stamp)
    }
}

impl Simulation {
    // ----- from outside -------------------------------------------------------------

    /// The sleeping thresholds in use (`None`: no disk sleeps).
    pub fn sleep_params(&self) -> Option<SleepParams> {
        self.sleep.params
    }

    /// Sets the sleeping thresholds (`None`: every disk wakes and none sleeps from
    /// now on; the engine then steps as it does without sleeping). Ignored, as
    /// `None`, where the `sleep` skip is off. Disks asleep stay asleep under new
    /// thresholds unless their force exceeds the new wake threshold.
    pub fn set_sleep(&mut self, params: Option<SleepParams>) -> Result<()> {
        if let Some(p) = &params {
            p.validate()?;
        }
        let params = params.filter(|_| self.skips.sleep);
        let was = self.sleep.on();
        self.sleep.params = params;
        match (was, params.is_some()) {
            (true, false) => {
                // Every disk awake again, at rest; the net forces are those of the state.
                self.sleep.asleep.iter_mut().for_each(|a| *a = false);
                self.sleep.quiet.iter_mut().for_each(|q| *q = 0);
            }
            (false, true) => {
                self.sleep.asleep.iter_mut().for_each(|a| *a = false);
                self.sleep.quiet.iter_mut().for_each(|q| *q = 0);
                self.sleep.rebuilt();
            }
            (true, true) => self.wake_over_threshold(),
            (false, false) => {}
        }
        Ok(())
    }

    /// What sleeping did so far (see [`SleepCounters`]).
    pub fn sleep_counters(&self) -> SleepCounters {
        self.sleep.counters
    }

    /// How many free disks are asleep now.
    pub fn asleep_count(&self) -> usize {
        if !self.sleep.on() {
            return 0;
        }
        self.sleep.asleep.iter().filter(|a| **a).count()
    }

    /// Whether each disk is asleep, in the user's numbering.
    pub fn asleep(&self) -> Vec<bool> {
        if !self.sleep.on() {
            return vec![false; self.len()];
        }
        self.in_user_order(&self.sleep.asleep)
    }

    /// Wakes every disk (an outside change of the whole state).
    pub(super) fn wake_all(&mut self) {
        if !self.sleep.on() {
            return;
        }
        let woken = self.sleep.asleep.iter().filter(|a| **a).count();
        self.sleep.counters.wakes += woken as u64;
        self.sleep.asleep.iter_mut().for_each(|a| *a = false);
        self.sleep.quiet.iter_mut().for_each(|q| *q = 0);
        self.sleep.lists_ok = false;
    }

    /// Wakes internal disk `k` (an outside change of it).
    pub(super) fn wake_disk(&mut self, k: usize) {
        if self.sleep.on() {
            self.wake(k);
        }
    }

    fn wake(&mut self, k: usize) {
        self.sleep.quiet[k] = 0;
        if self.sleep.asleep[k] {
            self.sleep.asleep[k] = false;
            self.sleep.counters.wakes += 1;
            self.flipped(k);
        }
    }

    /// Disk `k` fell asleep or woke: the awake disks and the pairs of `k` follow
    /// (where the lists are valid; otherwise they are made afresh).
    fn flipped(&mut self, k: usize) {
        if !self.sleep.lists_ok {
            return;
        }
        let Self { sleep: s, fixed, pairs, rows: r, .. } = self;
        let k32 = k as u32;
        match (s.asleep[k], s.awake.binary_search(&k32)) {
            (true, Ok(at)) => {
                s.awake.remove(at);
            }
            (false, Err(at)) => s.awake.insert(at, k32),
            _ => {}
        }
        let incoming = r.in_pairs[r.in_start[k] as usize..r.in_start[k + 1] as usize].iter().copied();
        for p in incoming.chain(r.row_start[k]..r.row_start[k + 1]) {
            let p = p as usize;
            let (i, j) = (pairs[p].i as usize, pairs[p].j as usize);
            let a = (!fixed[i] && !s.asleep[i]) || (!fixed[j] && !s.asleep[j]);
            if a == s.pair_active[p] {
                continue;
            }
            s.pair_active[p] = a;
            if a {
                s.active_pos[p] = s.active.len() as u32;
                s.active.push(p as u32);
            } else {
                let at = s.active_pos[p] as usize;
                s.active.swap_remove(at);
                if at < s.active.len() {
                    s.active_pos[s.active[at] as usize] = at as u32;
                }
                s.active_pos[p] = u32::MAX;
                s.pending.push(p as u32);
            }
        }
    }

    /// Wakes every sleeping disk whose net force or torque is above the wake
    /// threshold (after the thresholds changed).
    fn wake_over_threshold(&mut self) {
        for k in 0..self.len() {
            if self.sleep.asleep[k] && self.over_wake(k) {
                self.wake(k);
            }
        }
        self.sleep_lists();
    }

    /// The absolute thresholds, squared: `(sleep force, sleep speed, wake force)`.
    fn thresholds2(&self) -> (f64, f64, f64) {
        let p = self.sleep.params.expect("sleeping");
        let g = if self.gravity != 0.0 { self.gravity.abs() } else { 1.0 };
        let fs = self.d.mean_free_mass * g;
        let vs = (g * self.d.mean_diameter).sqrt();
        let sq = |x: f64| x * x;
        (sq(p.force * fs), sq(p.velocity * vs), sq(p.wake * fs))
    }

    fn over_wake(&self, k: usize) -> bool {
        let (_, _, wake2) = self.thresholds2();
        let r = self.radius[k];
        self.force[k].length_squared() > wake2
            || (self.frictional && (self.torque[k] / r) * (self.torque[k] / r) > wake2)
    }

    /// The awake free disks, ascending (internal order), while sleeping.
    pub(crate) fn awake_disks(&self) -> &[u32] {
        &self.sleep.awake
    }

    // ----- the neighbour list ---------------------------------------------------------

    /// After a rebuild: a new candidate pair between an awake free disk and a
    /// sleeping one wakes the sleeping one (`new[p]`: pair `p` was not in the list
    /// before).
    pub(super) fn sleep_after_rebuild(&mut self, new: &[bool]) {
        self.sleep.rebuilt();
        // The flags as they were at the rebuild: a disk woken here wakes no other.
        let awake = |k: usize| !self.fixed[k] && !self.sleep.asleep[k];
        let mut woken = vec![];
        for (pair, _) in self.pairs.iter().zip(new).filter(|(_, n)| **n) {
            let (i, j) = (pair.i as usize, pair.j as usize);
            if awake(i) && self.sleep.asleep[j] {
                woken.push(j);
            } else if awake(j) && self.sleep.asleep[i] {
                woken.push(i);
            }
        }
        for k in woken {
            self.wake(k);
        }
    }

    /// Brings the lists up to date with the flags: the awake disks, the pairs to
    /// evaluate, and the kept force of every pair at rest (evaluated at rest, without
    /// advancing its spring, where it just went quiet or the list is new); the net
    /// forces of the disks whose kept pairs changed are gathered again, and a
    /// sleeping one among them above the wake threshold wakes (and so on).
    pub(super) fn sleep_lists(&mut self) {
        loop {
            if !self.sleep.lists_ok {
                self.full_lists();
            }
            let s = &mut self.sleep;
            let np = self.pairs.len();
            let mut quieted = std::mem::take(&mut s.pending);
            quieted.retain(|&p| (p as usize) < np && !s.pair_active[p as usize]);
            quieted.sort_unstable();
            quieted.dedup();
            if quieted.is_empty() {
                break;
            }
            // Evaluated at rest: both disks still (zero velocities), the spring kept.
            let mut bp: Vec<Pair> = quieted.iter().map(|&p| self.pairs[p as usize]).collect();
            let mut out = vec![PairForce::default(); bp.len()];
            self.eval_pairs(&mut bp, &mut out, 0.0, false);
            let mut touched = vec![];
            for (c, &p) in quieted.iter().enumerate() {
                self.pairs[p as usize].xi = bp[c].xi;
                self.sleep.pair_force[p as usize] = out[c];
                touched.push(bp[c].i);
                touched.push(bp[c].j);
            }
            touched.sort_unstable();
            touched.dedup();
            self.gather_and_wake(&touched);
        }
    }

    /// The lists made afresh from the flags; the pairs now quiet that were not, or
    /// every quiet one where the kept forces are not those of the list, are left
    /// pending.
    fn full_lists(&mut self) {
        let n = self.len();
        let Self { sleep: s, fixed, pairs, .. } = self;
        s.lists_ok = true;
        s.awake.clear();
        s.awake.extend((0..n as u32).filter(|&k| !fixed[k as usize] && !s.asleep[k as usize]));
        let np = pairs.len();
        if s.pair_force.len() != np {
            s.pair_force.resize(np, PairForce::default());
            s.pair_active.resize(np, false);
            s.kept_ok = false;
        }
        s.active_pos.clear();
        s.active_pos.resize(np, u32::MAX);
        s.active.clear();
        for (p, pair) in pairs.iter().enumerate() {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let a = (!fixed[i] && !s.asleep[i]) || (!fixed[j] && !s.asleep[j]);
            if a {
                s.active_pos[p] = s.active.len() as u32;
                s.active.push(p as u32);
            } else if s.pair_active[p] || !s.kept_ok {
                s.pending.push(p as u32);
            }
            s.pair_active[p] = a;
        }
        s.kept_ok = true;
    }

    /// Evaluates `pairs` (copies of the engine's) into `out`; returns the largest
    /// overlap excess.
    fn eval_pairs(&self, pairs: &mut [Pair], out: &mut [PairForce], dt_hist: f64, predicted: bool) -> f64 {
        let vel_n = if predicted { &self.vel_pred } else { &self.vel };
        let parts = Particles::all(&self.pos, &self.vel, vel_n, &self.omega, &self.radius);
        let mut sink = Store(out);
        if self.frictional {
            contact::block_forces::<true, false>(
                pairs,
                &parts,
                &self.bx,
                &self.law,
                dt_hist,
                self.max_overlap,
                &mut sink,
            )
        } else {
            contact::block_forces::<false, false>(
                pairs,
                &parts,
                &self.bx,
                &self.law,
                dt_hist,
                self.max_overlap,
                &mut sink,
            )
        }
    }

    /// The loads at the current time as `(internal disk, force)`, sorted by disk.
    fn load_table(&self) -> Vec<(u32, DVec2)> {
        let mut t: Vec<(u32, DVec2)> = self.loads.iter().map(|l| (l.disk, l.force * l.factor(self.time))).collect();
        t.sort_by_key(|l| l.0);
        t
    }

    /// Disk `k`'s net force and torque from its weight, its load and the last force
    /// of each of its pairs, in pair order (the operations of the plain loops).
    fn gather_disk(&mut self, k: usize, loads: &[(u32, DVec2)]) {
        let mut f =
            if self.weighs() && !self.fixed[k] { DVec2::new(0.0, -(self.mass[k] * self.gravity)) } else { DVec2::ZERO };
        if let Ok(l) = loads.binary_search_by_key(&(k as u32), |l| l.0) {
            f += loads[l].1;
        }
        let mut t = 0.0;
        let pf = &self.sleep.pair_force;
        let r = &self.rows;
        for &p in &r.in_pairs[r.in_start[k] as usize..r.in_start[k + 1] as usize] {
            f -= pf[p as usize].f;
            t += pf[p as usize].tj;
        }
        for c in &pf[r.row_start[k] as usize..r.row_start[k + 1] as usize] {
            f += c.f;
            t += c.ti;
        }
        self.force[k] = f;
        if self.frictional {
            self.torque[k] = t;
        }
    }

    // ----- the step -----------------------------------------------------------------

    /// The net forces while sleeping: the pairs with an awake disk evaluated (`dt_hist`
    /// and `predicted` as [`Simulation::pair_forces`]), and the net force gathered of
    /// every awake disk, every disk of an evaluated pair and every loaded one; a
    /// sleeping one among them above the wake threshold wakes, before the step's
    /// second half-kick.
    pub(super) fn sleep_forces(&mut self, dt_hist: f64, predicted: bool) -> Result<()> {
        self.sleep_lists();
        let mut bp = std::mem::take(&mut self.sleep.buf_pairs);
        let mut out = std::mem::take(&mut self.sleep.buf_out);
        bp.clear();
        bp.extend(self.sleep.active.iter().map(|&p| self.pairs[p as usize]));
        out.resize(bp.len(), PairForce::default());
        let excess = self.eval_pairs(&mut bp, &mut out, dt_hist, predicted);
        let sliding = self.frictional && self.sleep.params.is_some_and(|p| p.wake_sliding);
        let mut slid = vec![];
        for (c, &p) in self.sleep.active.iter().enumerate() {
            self.pairs[p as usize].xi = bp[c].xi;
            self.sleep.pair_force[p as usize] = out[c];
            if sliding {
                let (pf, pair) = (&out[c], &bp[c]);
                let (ft2, f2) = (pf.ft * pf.ft, pf.f.length_squared());
                let bound = 0.95 * pair.mu;
                if f2 > 0.0 && ft2 >= bound * bound * (f2 - ft2) {
                    slid.push(pair.i);
                    slid.push(pair.j);
                }
            }
        }
        (self.sleep.buf_pairs, self.sleep.buf_out) = (bp, out);
        self.forces_stale = false;
        if excess > 0.0 {
            return Err(self.overlap_error(dt_hist == 0.0 && !predicted));
        }
        // The disks to gather, each once.
        let s = &mut self.sleep;
        s.stamp_now = s.stamp_now.wrapping_add(1);
        if s.stamp_now == 0 {
            s.stamp.iter_mut().for_each(|x| *x = 0);
            s.stamp_now = 1;
        }
        let now = s.stamp_now;
        let mut gather = std::mem::take(&mut s.gather);
        gather.clear();
        let mut put = |k: u32, stamp: &mut [u32]| {
            if stamp[k as usize] != now {
                stamp[k as usize] = now;
                gather.push(k);
            }
        };
        for &k in &s.awake {
            put(k, &mut s.stamp);
        }
        for &p in &s.active {
            put(self.pairs[p as usize].i, &mut s.stamp);
            put(self.pairs[p as usize].j, &mut s.stamp);
        }
        for l in &self.loads {
            put(l.disk, &mut s.stamp);
        }
        self.gather_and_wake(&gather);
        for k in slid {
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

    /// The net force of each of `disks` gathered from its pairs' stored forces (and its
    /// weight and load), then every sleeping one of them over the wake threshold woken.
    fn gather_and_wake(&mut self, disks: &[u32]) {
        let loads = self.load_table();
        for &k in disks {
            self.gather_disk(k as usize, &loads);
        }
        for &k in disks {
            let k = k as usize;
            if self.sleep.asleep[k] && self.over_wake(k) {
                self.wake(k);
            }
        }
    }

    /// The first half of a sleeping step on the awake disks: the half-kick (with
    /// local damping `damp`), the drift and the predicted velocities, as
    /// [`Simulation::kick_drift`] does per disk. Returns its maxima.
    pub(super) fn sleep_kick_drift(&mut self, damp: f64) -> (f64, f64) {
        let (h, dt) = (0.5 * self.dt, self.dt);
        let (mut disp2, mut speed2, mut finite) = (0.0f64, 0.0f64, true);
        for i in 0..self.sleep.awake.len() {
            let k = self.sleep.awake[i] as usize;
            self.half_kick_disk(k, h, damp);
            let (f, im, v) = (self.force[k], self.d.inv_mass[k], self.vel[k]);
            self.vel_pred[k] = v + f * (h * im);
            let mut p = self.pos[k] + v * dt;
            p.x = self.bx.wrap_x(p.x);
            self.pos[k] = p;
            let d2 = self.bx.delta(p, self.ref_pos[k]).length_squared();
            disp2 = disp2.max(d2);
            speed2 = speed2.max(v.length_squared());
            finite &= d2.is_finite();
        }
        self.forces_stale = true;
        (if finite { disp2 } else { f64::NAN }, speed2)
    }

    /// The second half-kick `v += F/m h` on the awake disks (with local damping).
    pub(super) fn sleep_kick(&mut self, h: f64, damp: f64) {
        for i in 0..self.sleep.awake.len() {
            let k = self.sleep.awake[i] as usize;
            self.half_kick_disk(k, h, damp);
        }
    }

    /// The half-kick of disk `k`: `v += F/m h` and `ω += τ/I h` (with local damping
    /// `damp`), the operations of the plain step's kick, in its order.
    fn half_kick_disk(&mut self, k: usize, h: f64, damp: f64) {
        let frictional = self.frictional;
        let (f, im) = (self.force[k], self.d.inv_mass[k]);
        if damp > 0.0 {
            let v = self.vel[k];
            self.vel[k] += local_damping(f, v, damp) * (h * im);
        } else {
            self.vel[k] += f * (h * im);
        }
        if frictional {
            let (t, w) = (self.torque[k], self.omega[k]);
            let td = if damp > 0.0 { local_damping_torque(t, w, damp) } else { t };
            self.omega[k] += td * (h * self.d.inv_inertia[k]);
        }
    }

    /// The end of a step while sleeping: every awake disk whose residuals are below
    /// the sleep thresholds counts a quiet step, and goes to sleep (at rest) after a
    /// window of them; the lists follow. Nothing without sleeping.
    pub(crate) fn settle(&mut self) -> bool {
        if !self.sleep.on() {
            return false;
        }
        let (f2, v2, _) = self.thresholds2();
        let window = self.sleep.params.expect("sleeping").window;
        let frictional = self.frictional;
        let mut fell = vec![];
        for a in 0..self.sleep.awake.len() {
            let k = self.sleep.awake[a] as usize;
            let r = self.radius[k];
            let mut quiet = self.force[k].length_squared() < f2 && self.vel[k].length_squared() < v2;
            if frictional {
                let (t, w) = (self.torque[k] / r, self.omega[k] * r);
                quiet &= t * t < f2 && w * w < v2;
            }
            let q = &mut self.sleep.quiet[k];
            *q = if quiet { *q + 1 } else { 0 };
            if *q >= window {
                fell.push(k);
            }
        }
        let any = !fell.is_empty();
        for k in fell {
            self.sleep.asleep[k] = true;
            self.vel[k] = DVec2::ZERO;
            self.vel_pred[k] = DVec2::ZERO;
            self.omega[k] = 0.0;
            self.sleep.counters.sleeps += 1;
            self.flipped(k);
        }
        if any {
            self.sleep_lists();
        }
        any
    }

    /// Counts a step (with or without sleeping).
    pub(super) fn count_step(&mut self) {
        let c = &mut self.sleep.counters;
        c.steps += 1;
        if self.sleep.params.is_some() {
            c.awake_disk_steps += self.sleep.awake.len() as u64;
            c.pair_evals += self.sleep.active.len() as u64;
        } else {
            c.awake_disk_steps += self.d.n_free as u64;
            c.pair_evals += self.pairs.len() as u64;
        }
    }
}

impl Simulation {
    /// How many free disks are awake (while sleeping).
    pub(super) fn sleep_awake_len(&self) -> usize {
        self.sleep.awake.len()
    }
}
