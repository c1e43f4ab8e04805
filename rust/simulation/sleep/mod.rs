//! Disks at rest go to sleep, and pairs between them keep their force.
//!
//! A free disk whose speed, spin, net force and torque stay below thresholds for a
//! window of consecutive steps goes to sleep: its velocity, spin and predicted
//! velocity are set to exactly zero, and it is neither integrated nor counted in a
//! quench's sums. A pair of two disks that do not move (both asleep, or asleep and
//! fixed) has a constant overlap and tangential spring and no dashpot force, so
//! its force is constant: it is evaluated once, at rest, when it goes quiet, and
//! kept ([`Sleep::pair_force`]). Each step evaluates only the pairs with an awake
//! free disk: in pair order, from a bit set of them kept on each sleep and wake, the
//! kernel's sink adding their forces to both disks' net forces as the plain step's
//! scatter does (an awake disk has every pair of it evaluated, so its sum is the
//! plain step's). The disks that are not awake but have an awake neighbour (a list
//! kept on each event), and the loaded disks, have their net forces gathered from
//! the stored force of every pair of theirs, in pair order. The kicks, the drift,
//! a quench's sums and mixing and the sleep check walk the runs of consecutive
//! awake disks (also kept on each event), with the integrator's passes.
//!
//! A sleeping disk wakes as soon as
//! - its net force or torque (the kept pairs, the evaluated ones, its weight and its
//!   load) exceeds the wake threshold: checked at the force evaluation of every step
//!   in which a pair of it was evaluated or it carries a load, so that no step runs
//!   with a sleeping disk above the threshold (it wakes before the step's second
//!   half-kick, which then moves it);
//! - an awake disk touches it: a pair of a sleeping and an awake disk whose force
//!   was zero at its last evaluation carries a force now (a contact forms, or one
//!   at zero force loads again), checked by the pair kernel's sink in the same step;
//! - it is changed from outside: velocities or spins set, a load applied or removed
//!   on it, a state imported (every disk wakes; disks added come in awake, and wake
//!   their neighbours by the contact rule).
//!
//! The contact rule replaces waking on a new candidate pair of the neighbour list
//! (an awake disk coming within the skin): that rule woke disks when the list was
//! rebuilt, which depends on where the disks were at the last rebuild, not on the
//! state, so the sleeping path changed with the skin and with a save and load. A
//! pair new to the list is not in contact at the step before (the list it replaces
//! held every contact then), so its last force is zero: the contact rule reads the
//! same with any skin and any rebuild schedule.
//!
//! The one change to the dynamics: the motion of a disk whose residuals stayed
//! below the thresholds is set to zero, as a FIRE restart does for the whole, and
//! the dashpots of its quiet pairs with it.
//!
//! Determinism: which disks sleep depends on the state alone (the per-disk counts
//! of quiet steps and the pairs' last forces are part of it; neither the skin nor
//! the rebuilds of the neighbour list enter), the lists are in the engine's internal order
//! (a function of the geometry), and the sleeping step runs serially: the bits are
//! the same for any thread count and any numbering. With every disk awake the
//! sleeping step does the operations of the plain step, in the same order (each
//! disk's pairs are summed in pair order, scattered or gathered), so it gives
//! the same bits; without sleep parameters (or with the `sleep` skip off) the
//! engine never enters this room.
//!
//! This file keeps the state, its events (sleeps, wakes, the lists kept on them) and
//! the public switches; [`forces`] the force evaluation of a sleeping step, [`settle`]
//! its integrator passes, the sleep check and the counters.

mod forces;
mod settle;

use glam::DVec2;

use super::Simulation;
use crate::contact::{Pair, PairForce};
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
    /// The awake free disks, ascending, and as runs of consecutive disks `[s, e)`
    /// (made from the list when it changed: `runs_ok`); the pairs with an awake free
    /// disk, a bit per pair (a set of pair indices walked in ascending order), and
    /// how many; the pairs gone quiet since the kept forces were last brought up to
    /// date.
    awake: Vec<u32>,
    awake_runs: Vec<(usize, usize)>,
    runs_ok: bool,
    active: Bits,
    n_active: usize,
    pending: Vec<u32>,
    /// The last force of every pair (kept for the quiet ones).
    pair_force: Vec<Kept>,
    /// The lists follow the flags; the kept forces are those of the pairs at rest.
    lists_ok: bool,
    kept_ok: bool,
    /// The awake disks' net forces hold their weights and their torques 0, as the
    /// drift pass left them (cleared by a wake, new lists and the evaluation).
    weighed: bool,
    /// Per disk, how many of its pairs have an awake free disk on the other side;
    /// the disks not awake (asleep or fixed) with such a pair, whose net forces are
    /// gathered at every step (in no particular order: the order of the gather
    /// changes no bit), and where each is in that list (`u32::MAX`: not in it).
    nbr_awake: Vec<u32>,
    boundary: Vec<u32>,
    bpos: Vec<u32>,
    /// Scratch: copies of the active pairs and their indices, the disks to gather.
    buf_pairs: Vec<Pair>,
    buf_idx: Vec<u32>,
    gather: Vec<u32>,
    fell: Vec<usize>,
    pub(super) counters: SleepCounters,
}

impl Sleep {
    pub(super) fn new(n: usize, params: Option<SleepParams>) -> Self {
        Self { params, asleep: vec![false; n], quiet: vec![0; n], ..Self::default() }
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
            awake_runs,
            runs_ok,
            active,
            n_active,
            pending,
            pair_force,
            lists_ok,
            kept_ok,
            weighed,
            buf_pairs: _,
            buf_idx: _,
            gather: _,
            fell: _,
            nbr_awake,
            boundary,
            bpos,
            counters,
        } = src;
        self.params = *params;
        self.asleep.clone_from(asleep);
        self.quiet.clone_from(quiet);
        self.awake.clone_from(awake);
        self.awake_runs.clone_from(awake_runs);
        self.active.0.clone_from(&active.0);
        (self.runs_ok, self.n_active) = (*runs_ok, *n_active);
        self.pending.clone_from(pending);
        self.pair_force.clone_from(pair_force);
        (self.lists_ok, self.kept_ok, self.weighed, self.counters) = (*lists_ok, *kept_ok, *weighed, *counters);
        self.nbr_awake.clone_from(nbr_awake);
        self.boundary.clone_from(boundary);
        self.bpos.clone_from(bpos);
    }

    /// Disks `n_old..n` added, awake.
    pub(super) fn extend(&mut self, n: usize) {
        self.asleep.resize(n, false);
        self.quiet.resize(n, 0);
        self.lists_ok = false;
        self.runs_ok = false;
    }

    /// The per-disk state moved with the disks (`out[k] = v[perm[k]]`).
    pub(super) fn permute(&mut self, perm: &[u32]) {
        self.asleep = perm.iter().map(|&k| self.asleep[k as usize]).collect();
        self.quiet = perm.iter().map(|&k| self.quiet[k as usize]).collect();
        self.lists_ok = false;
        self.runs_ok = false;
    }

    /// The neighbour list changed: the kept forces are to be found again.
    pub(super) fn rebuilt(&mut self) {
        self.lists_ok = false;
        self.kept_ok = false;
    }

    /// Disk `k` put in the boundary list or taken out of it, as it now belongs there
    /// or not (not awake, with a pair of an awake free disk).
    fn place(&mut self, k: usize, fixed: &[bool]) {
        let want = (fixed[k] || self.asleep[k]) && self.nbr_awake[k] > 0;
        let at = self.bpos[k];
        if want && at == u32::MAX {
            self.bpos[k] = self.boundary.len() as u32;
            self.boundary.push(k as u32);
        } else if !want && at != u32::MAX {
            let at = at as usize;
            self.boundary.swap_remove(at);
            if at < self.boundary.len() {
                self.bpos[self.boundary[at] as usize] = at as u32;
            }
            self.bpos[k] = u32::MAX;
        }
    }

    /// The runs of awake disks made again from the list where it changed.
    fn refresh_runs(&mut self) {
        if self.runs_ok {
            return;
        }
        self.awake_runs.clear();
        for &k in &self.awake {
            let k = k as usize;
            match self.awake_runs.last_mut() {
                Some((_, e)) if *e == k => *e = k + 1,
                _ => self.awake_runs.push((k, k + 1)),
            }
        }
        self.runs_ok = true;
    }

    /// The runs of awake disks as they stand (see [`Simulation::awake_runs_now`]).
    pub(super) fn runs(&self) -> &[(usize, usize)] {
        &self.awake_runs
    }

    /// Bytes held (see [`Simulation::memory_bytes`]).
    pub(super) fn bytes(&self) -> usize {
        fn b<T>(v: &Vec<T>) -> usize {
            v.capacity() * std::mem::size_of::<T>()
        }
        b(&self.asleep)
            + b(&self.quiet)
            + b(&self.awake)
            + b(&self.awake_runs)
            + b(&self.active.0)
            + b(&self.pending)
            + b(&self.pair_force)
            + b(&self.buf_pairs)
            + b(&self.buf_idx)
            + b(&self.gather)
            + b(&self.fell)
            + b(&self.nbr_awake)
            + b(&self.boundary)
            + b(&self.bpos)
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
                // No pair's last force is known yet (none is read before a disk sleeps).
                self.sleep.pair_force.clear();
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
        self.sleep.runs_ok = false;
        self.sleep.weighed = false;
    }

    /// Wakes internal disk `k` (an outside change of it).
    pub(super) fn wake_disk(&mut self, k: usize) {
        if self.sleep.on() {
            self.wake(k);
        }
    }

    fn wake(&mut self, k: usize) {
        self.sleep.quiet[k] = 0;
        self.sleep.weighed = false;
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
        let changed = match (s.asleep[k], s.awake.binary_search(&k32)) {
            (true, Ok(at)) => {
                s.awake.remove(at);
                true
            }
            (false, Err(at)) => {
                s.awake.insert(at, k32);
                true
            }
            _ => false,
        };
        if !changed {
            return;
        }
        if s.runs_ok {
            if s.asleep[k] {
                run_remove(&mut s.awake_runs, k);
            } else {
                run_insert(&mut s.awake_runs, k);
            }
        }
        let incoming = r.in_pairs[r.in_start[k] as usize..r.in_start[k + 1] as usize].iter().copied();
        for p in incoming.chain(r.row_start[k]..r.row_start[k + 1]) {
            let p = p as usize;
            let (i, j) = (pairs[p].i as usize, pairs[p].j as usize);
            let other = if i == k { j } else { i };
            if s.asleep[k] {
                s.nbr_awake[other] -= 1;
            } else {
                s.nbr_awake[other] += 1;
            }
            s.place(other, fixed);
            let a = (!fixed[i] && !s.asleep[i]) || (!fixed[j] && !s.asleep[j]);
            if a == s.active.get(p) {
                continue;
            }
            s.active.put(p, a);
            if a {
                s.n_active += 1;
            } else {
                s.n_active -= 1;
                s.pending.push(p as u32);
            }
        }
        s.place(k, fixed);
    }

    /// Wakes every sleeping disk whose net force or torque is above the wake
    /// threshold (after the thresholds changed).
    fn wake_over_threshold(&mut self) {
        let (_, _, wake2) = self.thresholds2();
        for k in 0..self.len() {
            if self.sleep.asleep[k] && self.over_wake(k, wake2) {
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

    /// Whether disk `k`'s net force or torque is above the wake threshold
    /// (`wake2`, squared: see [`Self::thresholds2`]).
    fn over_wake(&self, k: usize, wake2: f64) -> bool {
        let r = self.radius[k];
        self.force[k].length_squared() > wake2
            || (self.frictional && (self.torque[k] / r) * (self.torque[k] / r) > wake2)
    }

    /// The awake free disks, ascending (internal order), while sleeping.
    pub(crate) fn awake_disks(&self) -> &[u32] {
        &self.sleep.awake
    }

    // ----- the neighbour list ---------------------------------------------------------

    /// After a rebuild: the pairs' last forces follow them to the new list
    /// (`old_of_new[p]`: pair `p`'s index in the list before, `u32::MAX` for a pair new
    /// to the list, whose last force is zero: no contact of the step before was
    /// missing from the list it replaces).
    pub(super) fn sleep_after_rebuild(&mut self, old_of_new: &[u32], n_old: usize) {
        let s = &mut self.sleep;
        if s.pair_force.len() == n_old {
            let old = std::mem::take(&mut s.pair_force);
            s.pair_force =
                old_of_new.iter().map(|&o| if o == u32::MAX { Kept::default() } else { old[o as usize] }).collect();
        } else {
            s.pair_force.clear();
        }
        s.active.resize(0);
        s.active.resize(old_of_new.len());
        s.rebuilt();
    }

    /// The pairs were put in a new order (`order[p]`: the index before of pair `p`):
    /// their last forces follow them.
    pub(super) fn sleep_pairs_reordered(&mut self, order: &[u32]) {
        let s = &mut self.sleep;
        if s.pair_force.len() == order.len() {
            s.pair_force = order.iter().map(|&o| s.pair_force[o as usize]).collect();
        }
        s.rebuilt();
    }

    /// Brings the lists up to date with the flags: the awake disks, the pairs to
    /// evaluate, and the kept force of every pair at rest (evaluated at rest, without
    /// advancing its spring, where it just went quiet or the list is new); the net
    /// forces of the disks whose kept pairs changed are gathered again, and a
    /// sleeping one among them above the wake threshold wakes (and so on).
    pub(super) fn sleep_lists(&mut self) {
        if self.sleep.lists_ok && self.sleep.pending.is_empty() {
            self.sleep.refresh_runs();
            return;
        }
        loop {
            if !self.sleep.lists_ok {
                self.full_lists();
            }
            let s = &mut self.sleep;
            let np = self.pairs.len();
            let mut quieted = std::mem::take(&mut s.pending);
            quieted.retain(|&p| (p as usize) < np && !s.active.get(p as usize));
            quieted.sort_unstable();
            quieted.dedup();
            if quieted.is_empty() {
                break;
            }
            // Evaluated at rest: both disks still (zero velocities), the spring kept;
            // padded to groups of four (copies of the last pair, whose results are
            // dropped), which the kernel's AVX pass takes whole.
            let mut bp: Vec<Pair> = quieted.iter().map(|&p| self.pairs[p as usize]).collect();
            bp.resize(bp.len().next_multiple_of(4), bp[bp.len() - 1]);
            let mut out = vec![PairForce::default(); bp.len()];
            self.eval_pairs(&mut bp, &mut out, 0.0, false);
            let mut touched = vec![];
            for (c, &p) in quieted.iter().enumerate() {
                self.pairs[p as usize].xi = bp[c].xi;
                self.sleep.pair_force[p as usize] = Kept::of(&out[c]);
                touched.push(bp[c].i);
                touched.push(bp[c].j);
            }
            touched.sort_unstable();
            touched.dedup();
            self.gather_and_wake(&touched);
        }
        self.sleep.refresh_runs();
    }

    /// The lists made afresh from the flags; the pairs now quiet that were not, or
    /// every quiet one where the kept forces are not those of the list, are left
    /// pending.
    fn full_lists(&mut self) {
        let n = self.len();
        let Self { sleep: s, fixed, pairs, .. } = self;
        s.lists_ok = true;
        s.runs_ok = false;
        s.weighed = false;
        s.awake.clear();
        s.awake.extend((0..n as u32).filter(|&k| !fixed[k as usize] && !s.asleep[k as usize]));
        let np = pairs.len();
        if s.pair_force.len() != np {
            s.pair_force.resize(np, Kept::default());
            s.active.resize(np);
            s.kept_ok = false;
        }
        s.n_active = 0;
        for (p, pair) in pairs.iter().enumerate() {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let a = (!fixed[i] && !s.asleep[i]) || (!fixed[j] && !s.asleep[j]);
            if a {
                s.n_active += 1;
            } else if s.active.get(p) || !s.kept_ok {
                s.pending.push(p as u32);
            }
            s.active.put(p, a);
        }
        s.kept_ok = true;
        // The boundary afresh.
        s.nbr_awake.clear();
        s.nbr_awake.resize(n, 0);
        for pair in pairs.iter() {
            let (i, j) = (pair.i as usize, pair.j as usize);
            if !fixed[i] && !s.asleep[i] {
                s.nbr_awake[j] += 1;
            }
            if !fixed[j] && !s.asleep[j] {
                s.nbr_awake[i] += 1;
            }
        }
        s.boundary.clear();
        s.bpos.clear();
        s.bpos.resize(n, u32::MAX);
        for k in 0..n {
            s.place(k, fixed);
        }
    }
}

/// Disk `k` (not in them) added to `runs` (sorted, disjoint `[s, e)`, none adjacent
/// to another), merged with the runs it touches.
fn run_insert(runs: &mut Vec<(usize, usize)>, k: usize) {
    let at = runs.partition_point(|r| r.0 <= k);
    let left = at > 0 && runs[at - 1].1 == k;
    let right = at < runs.len() && runs[at].0 == k + 1;
    match (left, right) {
        (true, true) => {
            runs[at - 1].1 = runs[at].1;
            runs.remove(at);
        }
        (true, false) => runs[at - 1].1 = k + 1,
        (false, true) => runs[at].0 = k,
        (false, false) => runs.insert(at, (k, k + 1)),
    }
}

/// Disk `k` (in them) taken out of `runs` (as [`run_insert`]), its run cut in two
/// where `k` was inside it.
fn run_remove(runs: &mut Vec<(usize, usize)>, k: usize) {
    let at = runs.partition_point(|r| r.0 <= k) - 1;
    let (s, e) = runs[at];
    assert!(s <= k && k < e, "disk {k} is not in a run of awake disks");
    if e - s == 1 {
        runs.remove(at);
    } else if s == k {
        runs[at].0 = k + 1;
    } else if e == k + 1 {
        runs[at].1 = k;
    } else {
        runs[at].1 = k;
        runs.insert(at + 1, (k + 1, e));
    }
}

/// What the gather reads of a pair's last force: the force on `i` and the torques on
/// both disks (the rest of a [`PairForce`] is not kept: a smaller array to walk).
#[derive(Clone, Copy, Debug, Default)]
struct Kept {
    f: DVec2,
    ti: f64,
    tj: f64,
}

impl Kept {
    #[inline(always)]
    fn of(pf: &PairForce) -> Self {
        Self { f: pf.f, ti: pf.ti, tj: pf.tj }
    }
}

/// A set of pair indices, a bit each, walked in ascending order.
#[derive(Clone, Debug, Default)]
struct Bits(Vec<u64>);

impl Bits {
    /// Room for indices `0..n`; those from `n` on cleared.
    fn resize(&mut self, n: usize) {
        self.0.resize(n.div_ceil(64), 0);
        if n % 64 != 0 {
            *self.0.last_mut().expect("a word") &= (1u64 << (n % 64)) - 1;
        }
    }

    #[inline]
    fn get(&self, p: usize) -> bool {
        self.0[p / 64] >> (p % 64) & 1 != 0
    }

    #[inline]
    fn put(&mut self, p: usize, on: bool) {
        let (w, b) = (p / 64, 1u64 << (p % 64));
        if on { self.0[w] |= b } else { self.0[w] &= !b }
    }

    /// `f` on every index in the set, ascending.
    #[inline]
    fn for_each(&self, mut f: impl FnMut(usize)) {
        for (w, &word) in self.0.iter().enumerate() {
            let mut bits = word;
            while bits != 0 {
                f(w * 64 + bits.trailing_zeros() as usize);
                bits &= bits - 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The runs kept on each event are the runs made afresh from the sorted list,
    /// through random wakes and sleeps (runs merging, splitting, growing at either
    /// end and vanishing).
    #[test]
    fn runs_kept_on_events_match_the_runs_made_from_the_list() {
        let mut next = crate::xorshift(2024);
        let n = 200;
        let mut sleep = Sleep::new(n, None);
        let mut on = vec![false; n];
        sleep.refresh_runs();
        for _ in 0..5000 {
            let k = ((next() * n as f64) as usize).min(n - 1);
            if on[k] {
                run_remove(&mut sleep.awake_runs, k);
            } else {
                run_insert(&mut sleep.awake_runs, k);
            }
            on[k] = !on[k];
            let kept = sleep.awake_runs.clone();
            sleep.awake = (0..n as u32).filter(|&k| on[k as usize]).collect();
            sleep.runs_ok = false;
            sleep.refresh_runs();
            assert_eq!(kept, sleep.awake_runs);
        }
    }

    #[test]
    fn the_bit_set_walks_its_indices_in_ascending_order() {
        let mut b = Bits::default();
        b.resize(300);
        let set = [0, 5, 63, 64, 65, 127, 200, 299];
        for &p in &set {
            b.put(p, true);
        }
        b.put(5, false);
        let mut got = vec![];
        b.for_each(|p| got.push(p));
        assert_eq!(got, [0, 63, 64, 65, 127, 200, 299]);
        assert!(b.get(299) && !b.get(5));
        b.resize(100);
        b.resize(300);
        let mut got = vec![];
        b.for_each(|p| got.push(p));
        assert_eq!(got, [0, 63, 64, 65], "indices past a shrink are cleared");
    }
}
