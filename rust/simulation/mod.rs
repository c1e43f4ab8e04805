//! The run loop: a [`Simulation`] ties the rooms below together, one step at a
//! time, in chunks, with loads and their ramps, and rolls back on an instability.
//!
//! # Rooms
//! - [`state`]: the particle arrays (structure of arrays) and what follows from
//!   them ([`state::Derived`]), changing the state (velocities, loads, new disks),
//!   energies, export and import;
//! - [`forces`]: the net forces: body forces (weights, loads) and the pair-force
//!   loops (serial, row blocks, per-pair buffer) with their sinks;
//! - [`integrate`]: velocity Verlet: the kick, the fused kick–drift pass and its
//!   AVX copy, the contact time and the stability limit;
//! - [`fused`]: the serial step in one pass: the pair forces of a step and the
//!   first half of the next, disk by disk as their forces complete;
//! - [`guards`]: the instability checks' messages (overlap, non-finite state, a
//!   disk too fast for the step) and the energy balance checked once per chunk;
//! - [`order`]: the engine's internal (spatial) order of the disks, apart from the
//!   user's numbering, and when it is sorted again;
//! - [`quench`]: a quench's step, its second half-kick fused with FIRE's power sums;
//! - [`sleep`]: disks at rest put to sleep and the forces kept for their pairs (an
//!   approximation, off unless thresholds are set; its step runs serially).
//!
//! This module owns the struct, its options, the neighbour-list rebuild (the
//! candidate pairs from [`crate::neighbor`] with their history carried over, its
//! rows in [`crate::neighbor::csr`]) and the step loop. The rooms may import
//! [`crate::space`], [`crate::scene`], [`crate::contact`], [`crate::neighbor`],
//! [`crate::pool`] and [`crate::error`], and each other only through the methods of
//! `Simulation`; nothing here imports [`crate::relax`], [`crate::cg`] or the Python
//! bindings.
//!
//! # Determinism
//! Results are bit-identical for any number of threads. Pair forces are computed
//! per pair (independently, in parallel or not) and summed per particle in one
//! fixed order — the order of the pair list, sorted by the internal `(i, j)`; see
//! [`forces`]. Reductions are exact in any order (maxima) or run serially (FIRE's
//! sums), so they do not depend on the threads. The integrator's passes are
//! elementwise; see [`integrate`]. The internal order is a function of the scene's
//! geometry, so the same scene in any numbering gives the same bits; see [`order`].

mod forces;
mod fused;
mod guards;
mod integrate;
mod order;
mod quench;
mod sleep;
mod state;
#[cfg(test)]
mod tests;

use std::sync::Arc;

use glam::DVec2;

use crate::contact::{Law, Pair, PairForce};
use crate::error::Result;
use crate::invalid;
use crate::neighbor::Finder;
use crate::neighbor::blocks::RowBlocks;
use crate::neighbor::csr::PairRows;
use crate::pool;
use crate::scene::{ContactParams, Scene};
use crate::space::PeriodicBox;

pub use guards::ENERGY_TOLERANCE;
pub(crate) use guards::EnergyMark;
use integrate::check_dt;
pub use integrate::{PACKING_LIMIT_FRACTION, contact_time, stability};
pub use order::SORT_INTERVAL;
use sleep::Sleep;
pub use sleep::{SleepCounters, SleepParams};
use state::Derived;
pub(crate) use state::QuenchView;
pub use state::{Load, StateArrays};

/// Fixed chunk size of parallel loops and reductions (independent of the thread count).
pub(crate) const CHUNK: usize = 1024;

/// How a `Simulation` is set up beyond the scene itself.
#[derive(Clone, Debug)]
pub struct Options {
    /// Time step; `None` gives `t_c / 50`.
    pub dt: Option<f64>,
    /// Accept a step above the stability limit.
    pub force_dt: bool,
    /// Verlet skin; `None` gives `0.1 <d>`.
    pub skin: Option<f64>,
    pub finder: Finder,
    /// Worker threads; `None` uses rayon's global pool (`RAYON_NUM_THREADS`).
    pub threads: Option<usize>,
    /// Largest accepted overlap as a fraction of the smaller radius of the pair;
    /// beyond it a run stops with an instability error. It also bounds how far a
    /// disk may move in one step, `max_overlap · R_min` (smallest radius of the
    /// scene): a faster disk could pass the bound, or tunnel through another disk,
    /// between two force evaluations, and the run stops with an instability error.
    pub max_overlap: f64,
    /// Below this many candidate pairs the force loop stays on one thread
    /// (thread start-up costs more than it saves). Results do not depend on it.
    pub parallel_min_pairs: usize,
    /// Below this many free disks the integrator stays on one thread.
    pub parallel_min_disks: usize,
    /// Evaluate the pair forces with the portable scalar pass even where the AVX
    /// one is available (same results; see [`crate::contact::block_forces`]).
    /// For testing the fallback.
    pub scalar_kernel: bool,
    /// The work the scene lets the engine skip (all on by default).
    pub skips: Skips,
    /// Put disks at rest to sleep (see [`sleep`]); `None` (the default): none sleeps.
    /// Unlike the skips, sleeping changes the results: the motion of a disk whose
    /// residuals stay below the thresholds is set to zero.
    pub sleep: Option<SleepParams>,
    /// Keep the disks in the engine's spatial order (the default; see [`order`]).
    /// Off, the given order is the internal one: the same physics, summed in the
    /// order of the user's numbering, slower for a scene not numbered in space.
    pub sort: bool,
}

/// Work a scene lets the engine skip. Each skip is chosen once from the scene, by
/// picking a specialised loop (no per-contact or per-disk branch in the hot
/// loops). Turning one off runs the general path instead, which gives the same
/// results bit for bit: for checking the skips and measuring what they save.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Skips {
    /// A frictionless scene (`mu = 0`) runs the normal-only kernel: no tangential
    /// history, no torques, no spin integration.
    pub friction: bool,
    /// A scene without gravity has no weight pass.
    pub gravity: bool,
    /// Fixed disks are never integrated (the integrator walks the runs of free
    /// disks; off: every disk, fixed ones with zero inverse mass).
    pub fixed: bool,
    /// The neighbour list is rebuilt only once a disk has moved half the skin, so a
    /// packing at rest never rebuilds (off: every step).
    pub rebuild: bool,
    /// Sleeping disks (where sleep thresholds are set, see [`Options::sleep`]): off,
    /// no disk sleeps whatever the thresholds, and the engine steps as without them.
    pub sleep: bool,
}

impl Skips {
    /// The names of the skips, as options and messages spell them.
    pub const NAMES: [&'static str; 5] = ["friction", "gravity", "fixed", "rebuild", "sleep"];

    /// Every skip on except those named in `disable` (the general path runs instead);
    /// an unknown name is an error that lists the known ones.
    pub fn disabling<S: AsRef<str>>(disable: &[S]) -> Result<Self> {
        let mut skips = Self::ALL;
        for name in disable {
            match name.as_ref() {
                "friction" => skips.friction = false,
                "gravity" => skips.gravity = false,
                "fixed" => skips.fixed = false,
                "rebuild" => skips.rebuild = false,
                "sleep" => skips.sleep = false,
                other => {
                    let names: Vec<String> = Self::NAMES.iter().map(|n| format!("'{n}'")).collect();
                    return Err(invalid!(
                        "disable_skips: unknown skip '{other}'; expected some of {} (or True for all)",
                        names.join(", ")
                    ));
                }
            }
        }
        Ok(skips)
    }

    /// Every skip on: what a scene gets by default.
    pub const ALL: Self = Self { friction: true, gravity: true, fixed: true, rebuild: true, sleep: true };
    /// The general path everywhere.
    pub const NONE: Self = Self { friction: false, gravity: false, fixed: false, rebuild: false, sleep: false };
}

impl Default for Skips {
    fn default() -> Self {
        Self::ALL
    }
}

impl Default for Options {
    fn default() -> Self {
        Self {
            dt: None,
            force_dt: false,
            skin: None,
            finder: Finder::Grid,
            threads: None,
            max_overlap: 0.25,
            // Measured on a 2-core Xeon VM: two threads slower than one at 7,520
            // disks (15,600 pairs), 1.2× faster at 15,040.
            parallel_min_pairs: 32_768,
            parallel_min_disks: 16_384,
            scalar_kernel: false,
            skips: Skips::ALL,
            sleep: None,
            sort: true,
        }
    }
}

#[derive(Clone)]
pub struct Simulation {
    bx: PeriodicBox,
    gravity: f64,
    density: f64,
    params: ContactParams,
    law: Law,
    frictional: bool,

    pos: Vec<DVec2>,
    vel: Vec<DVec2>,
    /// Predicted end-of-step velocities for the normal dashpot (see [`crate::contact`]).
    vel_pred: Vec<DVec2>,
    omega: Vec<f64>,
    force: Vec<DVec2>,
    torque: Vec<f64>,
    radius: Vec<f64>,
    mass: Vec<f64>,
    fixed: Vec<bool>,
    /// The user's id of each internal disk, and the internal index of each user's
    /// disk (see [`order`]).
    ids: Vec<u32>,
    slot: Vec<u32>,
    sort: bool,

    /// External loads on internal disks, sorted by the user's disk id.
    loads: Vec<Load>,

    // Neighbour list: pairs sorted by (i, j), and their rows (by i, incoming by j).
    /// Invariant: every pair has `i < j < len()`. The pair kernel and the force sinks
    /// index the disk arrays without bounds checks on it (see
    /// [`crate::contact::block_forces_unchecked`]). Only [`Self::rebuild`] makes pairs (and
    /// asserts it), and [`Self::permute`] renumbers them with a permutation.
    pairs: Vec<Pair>,
    rows: PairRows,
    ref_pos: Vec<DVec2>,
    /// The per-pair forces of the gather loop (a scene kept in an incoherent order,
    /// on several threads); sized when that loop runs.
    pair_out: Vec<PairForce>,
    /// Row blocks of the pair list for the parallel force loop, and its buffers:
    /// copies of the cross pairs and their forces.
    blocks: RowBlocks,
    cross_pairs: Vec<Pair>,
    cross_out: Vec<PairForce>,
    rebuilds: u64,
    /// Resorts of the internal order by the step loop.
    sorts: u64,

    dt: f64,
    time: f64,
    step: u64,
    skin: f64,
    finder: Finder,
    max_overlap: f64,
    parallel_min_pairs: usize,
    parallel_min_disks: usize,
    pool: Option<Arc<rayon::ThreadPool>>,
    /// The thread count asked for (`None`: rayon's global pool).
    threads: Option<usize>,
    forces_stale: bool,
    /// The step follows the default `t_c / 50` when disks are added.
    auto_dt: bool,
    skips: Skips,
    /// Everything that follows from the masses, radii and fixed flags.
    d: Derived,
    /// Sleeping disks and the forces kept for their pairs (see [`sleep`]).
    sleep: Sleep,
    /// The buffers of the last chunk's rollback copy, kept for the next chunk.
    spare: Spare,
}

/// A rollback copy of a simulation, kept between chunks so that the next copy
/// reuses its buffers (see [`Simulation::checkpoint`]). A clone of a simulation
/// starts without one.
struct Spare(Option<Box<Simulation>>);

impl Clone for Spare {
    fn clone(&self) -> Self {
        Spare(None)
    }
}
impl Simulation {
    pub fn new(scene: &Scene, opts: Options) -> Result<Self> {
        scene.contact.validate()?;
        let n = scene.len();
        let bx = PeriodicBox::new(scene.width);
        if !(opts.max_overlap > 0.0 && opts.max_overlap.is_finite()) {
            return Err(invalid!("max_overlap = {}: must be a finite fraction > 0", opts.max_overlap));
        }
        crate::scene::check_width(scene.width, &scene.radius, &scene.fixed)?;
        let pos: Vec<DVec2> = (0..n).map(|k| DVec2::new(bx.wrap_x(scene.x[k]), scene.z[k])).collect();
        let d = Derived::of(&scene.contact, &scene.mass, &scene.radius, &scene.fixed);
        let dt = match opts.dt {
            None => d.default_dt(),
            Some(dt) => {
                check_dt(dt, &d, opts.force_dt)?;
                dt
            }
        };
        let mean_diameter = d.mean_diameter;
        let skin = opts.skin.unwrap_or(0.1 * mean_diameter);
        if !skin.is_finite() || skin < 0.0 {
            return Err(invalid!("skin = {skin}: must be a finite length >= 0"));
        }
        let pool = pool::build(opts.threads)?;
        if let Some(p) = &opts.sleep {
            p.validate()?;
        }
        let mut sim = Self {
            bx,
            gravity: scene.gravity,
            density: scene.density,
            params: scene.contact.clone(),
            law: Law { force_scalar: opts.scalar_kernel, ..Law::new(&scene.contact) },
            frictional: scene.contact.frictional() || !opts.skips.friction,
            vel: vec![DVec2::ZERO; n],
            vel_pred: vec![DVec2::ZERO; n],
            omega: vec![0.0; n],
            force: vec![DVec2::ZERO; n],
            torque: vec![0.0; n],
            ref_pos: pos.clone(),
            pos,
            radius: scene.radius.clone(),
            mass: scene.mass.clone(),
            fixed: scene.fixed.clone(),
            ids: (0..n as u32).collect(),
            slot: (0..n as u32).collect(),
            sort: opts.sort,
            loads: vec![],
            pairs: vec![],
            rows: PairRows::default(),
            pair_out: vec![],
            blocks: RowBlocks::default(),
            cross_pairs: vec![],
            cross_out: vec![],
            rebuilds: 0,
            sorts: 0,
            dt,
            time: 0.0,
            step: 0,
            skin,
            finder: opts.finder,
            max_overlap: opts.max_overlap,
            parallel_min_pairs: opts.parallel_min_pairs,
            parallel_min_disks: opts.parallel_min_disks,
            pool,
            threads: opts.threads,
            forces_stale: true,
            auto_dt: opts.dt.is_none(),
            skips: opts.skips,
            d,
            sleep: Sleep::new(n, opts.sleep.filter(|_| opts.skips.sleep)),
            spare: Spare(None),
        };
        if sim.sort {
            sim.sort_geometrically();
        }
        sim.rebuild();
        Ok(sim)
    }

    // ----- accessors -------------------------------------------------------------

    pub fn len(&self) -> usize {
        self.pos.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
    // Per-disk arrays come out in the user's numbering (copies; the engine keeps
    // its own order, see [`order`]).
    pub fn positions(&self) -> Vec<DVec2> {
        self.in_user_order(&self.pos)
    }
    pub fn velocities(&self) -> Vec<DVec2> {
        self.in_user_order(&self.vel)
    }
    pub fn omega(&self) -> Vec<f64> {
        self.in_user_order(&self.omega)
    }
    pub fn radius(&self) -> Vec<f64> {
        self.in_user_order(&self.radius)
    }
    pub fn mass(&self) -> Vec<f64> {
        self.in_user_order(&self.mass)
    }
    pub fn fixed(&self) -> Vec<bool> {
        self.in_user_order(&self.fixed)
    }
    pub fn width(&self) -> f64 {
        self.bx.width
    }
    pub fn gravity(&self) -> f64 {
        self.gravity
    }
    pub fn density(&self) -> f64 {
        self.density
    }
    pub fn contact_params(&self) -> &ContactParams {
        &self.params
    }
    pub fn dt(&self) -> f64 {
        self.dt
    }
    pub fn dt_limit(&self) -> f64 {
        self.d.dt_limit
    }
    pub fn contact_time(&self) -> f64 {
        self.d.t_contact
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn step_count(&self) -> u64 {
        self.step
    }
    pub fn skin(&self) -> f64 {
        self.skin
    }
    pub fn rebuild_count(&self) -> u64 {
        self.rebuilds
    }
    /// How often the step loop sorted the disks again (see [`order`]).
    pub fn sort_count(&self) -> u64 {
        self.sorts
    }
    /// Bytes the engine holds for its state: every per-disk and per-pair array at
    /// its allocated capacity (the neighbour list, its rows and blocks included).
    /// After its first run the engine also keeps a rollback copy of about the same
    /// size (see [`Simulation::checkpoint`]), not counted here.
    pub fn memory_bytes(&self) -> usize {
        fn b<T>(v: &Vec<T>) -> usize {
            v.capacity() * std::mem::size_of::<T>()
        }
        let disks = b(&self.pos)
            + b(&self.vel)
            + b(&self.vel_pred)
            + b(&self.omega)
            + b(&self.force)
            + b(&self.torque)
            + b(&self.radius)
            + b(&self.mass)
            + b(&self.fixed)
            + b(&self.ids)
            + b(&self.slot)
            + b(&self.ref_pos)
            + b(&self.d.inv_mass)
            + b(&self.d.inv_inertia)
            + b(&self.d.free_runs);
        let (r, k) = (&self.rows, &self.blocks);
        let pairs = b(&self.pairs)
            + b(&self.pair_out)
            + b(&self.cross_pairs)
            + b(&self.cross_out)
            + b(&r.row_start)
            + b(&r.in_start)
            + b(&r.in_pairs)
            + b(&k.rows)
            + b(&k.pairs)
            + b(&k.cross)
            + b(&k.cross_in)
            + b(&k.cross_in_start);
        disks + pairs + self.sleep.bytes() + b(&self.loads) + std::mem::size_of::<Self>()
    }
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }
    /// The loads, on the user's disk ids, sorted by them.
    pub fn loads(&self) -> Vec<Load> {
        self.loads.iter().map(|l| Load { disk: self.ids[l.disk as usize], ..*l }).collect()
    }
    pub fn mean_free_mass(&self) -> f64 {
        self.d.mean_free_mass
    }
    pub fn mean_diameter(&self) -> f64 {
        self.d.mean_diameter
    }
    pub fn n_free(&self) -> usize {
        self.d.n_free
    }
    /// Whether the frictional kernel runs (the scene has friction, or the
    /// frictionless skip is off).
    pub fn frictional(&self) -> bool {
        self.frictional
    }
    pub fn skips(&self) -> Skips {
        self.skips
    }
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
    }
    /// Net force on each disk from the last force evaluation (contacts, gravity, loads).
    pub fn net_forces(&mut self) -> Result<Vec<DVec2>> {
        self.ensure_forces()?;
        Ok(self.in_user_order(&self.force))
    }
    pub fn net_torques(&mut self) -> Result<Vec<f64>> {
        self.ensure_forces()?;
        Ok(self.in_user_order(&self.torque))
    }
    /// Brings the net forces up to date (internal order; for the quench).
    pub(crate) fn update_forces(&mut self) -> Result<()> {
        self.ensure_forces()
    }
    pub(crate) fn free_runs(&self) -> &[(usize, usize)] {
        &self.d.free_runs
    }

    /// The options this simulation runs with, as [`Simulation::new`] takes them:
    /// the step in use (forced, since it was accepted once) and the skin in use.
    pub fn options(&self) -> Options {
        Options {
            dt: Some(self.dt),
            force_dt: true,
            skin: Some(self.skin),
            finder: self.finder,
            threads: self.threads,
            max_overlap: self.max_overlap,
            parallel_min_pairs: self.parallel_min_pairs,
            parallel_min_disks: self.parallel_min_disks,
            scalar_kernel: self.law.force_scalar,
            skips: self.skips,
            sleep: self.sleep.params,
            sort: self.sort,
        }
    }

    /// The scene as it stands: the current positions, the disks and the contact law.
    pub fn scene(&self) -> Scene {
        Scene {
            width: self.bx.width,
            gravity: self.gravity,
            density: self.density,
            contact: self.params.clone(),
            x: self.slot.iter().map(|&k| self.pos[k as usize].x).collect(),
            z: self.slot.iter().map(|&k| self.pos[k as usize].y).collect(),
            radius: self.radius(),
            mass: self.mass(),
            fixed: self.fixed(),
        }
    }

    /// A new simulation in this one's state (positions, velocities, contact
    /// history, loads, time, step) with other options. The neighbour list is built
    /// afresh for the new skin and finder: the contacts and their forces are the
    /// same, so a run continues as this one would, up to the order in which pair
    /// forces are summed.
    pub fn with_options(&self, opts: Options) -> Result<Self> {
        let mut sim = Self::new(&self.scene(), opts)?;
        sim.import_state(self.export_state())?;
        Ok(sim)
    }

    /// Runs `f` on this simulation's thread pool.
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        pool::install(&self.pool, f)
    }

    /// Switches between the AVX pair kernel (where available; the default) and the
    /// portable scalar one (see [`Options::scalar_kernel`]).
    pub fn set_scalar_kernel(&mut self, scalar: bool) {
        self.law.force_scalar = scalar;
    }

    /// Changes the time step (checked against the stability limit unless forced).
    pub fn set_dt(&mut self, dt: f64, force: bool) -> Result<()> {
        check_dt(dt, &self.d, force)?;
        self.dt = dt;
        self.auto_dt = false;
        Ok(())
    }

    pub(crate) fn set_dt_unchecked(&mut self, dt: f64) {
        self.dt = dt;
    }

    /// External forces on every disk at the current time (ramps applied), in the
    /// user's numbering.
    pub fn external_forces(&self) -> Vec<DVec2> {
        let mut f = vec![DVec2::ZERO; self.len()];
        for l in &self.loads {
            f[self.user_id(l.disk as usize)] += l.force * l.factor(self.time);
        }
        f
    }

    // ----- neighbour list ----------------------------------------------------------

    fn rebuild(&mut self) {
        let n = self.len();
        let cand = self.install(|| self.finder.find(&self.bx, &self.pos, &self.radius, &self.fixed, self.skin));
        // The invariant of `pairs`, which the kernels rely on.
        assert!(cand.iter().all(|&(i, j)| i < j && (j as usize) < n), "a candidate pair outside i < j < n");
        let old = std::mem::take(&mut self.pairs);
        let zeta2 = 2.0 * self.params.damping_ratio;
        let kn = self.params.kn;
        let (mu, mu_fixed) = (self.params.mu, self.params.mu_of_fixed());
        let mut pairs = Vec::with_capacity(cand.len());
        let sleeping = self.sleep.on();
        let mut old_of_new = vec![];
        let mut k = 0;
        for &(i, j) in &cand {
            while k < old.len() && (old[k].i, old[k].j) < (i, j) {
                k += 1;
            }
            let found = k < old.len() && old[k].i == i && old[k].j == j;
            if sleeping {
                old_of_new.push(if found { k as u32 } else { u32::MAX });
            }
            let xi = if found { old[k].xi } else { 0.0 };
            let inv = self.d.inv_mass[i as usize] + self.d.inv_mass[j as usize];
            let mu = if self.fixed[i as usize] || self.fixed[j as usize] { mu_fixed } else { mu };
            pairs.push(Pair { i, j, gamma: zeta2 * (kn / inv).sqrt(), xi, mu });
        }
        self.rows = PairRows::new(n, &cand);
        // Sized by the loop that uses it (a scene in the engine's order never does).
        self.pair_out = vec![];
        self.blocks = RowBlocks::new(n, &cand);
        // Sized by the loops over row blocks (a serial run never uses them).
        self.cross_pairs = vec![];
        self.cross_out = vec![];
        self.pairs = pairs;
        self.ref_pos.copy_from_slice(&self.pos);
        self.rebuilds += 1;
        if sleeping {
            self.sleep_after_rebuild(&old_of_new, old.len());
        }
    }

    /// One velocity-Verlet step with optional local damping.
    pub(crate) fn step_once(&mut self, damp: f64) -> Result<()> {
        self.step_to_forces(damp, false)?;
        self.kick(0.5 * self.dt, damp);
        Ok(())
    }

    /// A step up to its second half-kick, which is left to the caller: the
    /// next step's pass does it with `pending` (see [`StepConsts::pending`]), or
    /// [`Self::kick`] after the last step.
    fn step_to_forces(&mut self, damp: f64, pending: bool) -> Result<()> {
        if self.sleep.on() {
            // The second half-kick is never left pending while sleeping.
            assert!(!pending, "a sleeping step with a pending half-kick");
            self.ensure_forces()?;
            self.sleep_lists();
            let drift = self.sleep_kick_drift(damp);
            self.after_drift(drift, false)?;
            return self.sleep_forces(self.dt, true);
        }
        self.ensure_forces()?;
        let drift = self.kick_drift(damp, pending);
        self.after_drift(drift, true)?;
        self.pair_forces(self.dt, true)
    }

    /// What a step does between its drift and its pair forces, given the drift's
    /// largest squared displacement and speed: the checks, the order's check, the
    /// neighbour list, the clock and (with `body`) the body forces.
    fn after_drift(&mut self, (max2, maxv2): (f64, f64), body: bool) -> Result<()> {
        self.count_step();
        if !max2.is_finite() {
            self.step += 1;
            return Err(self.nonfinite_error());
        }
        // The order's check every SORT_INTERVAL steps (a resort rebuilds).
        let resorted = self.sort && (self.step + 1) % SORT_INTERVAL == 0 && self.resort_if_needed();
        if !resorted && (max2 > 0.25 * self.skin * self.skin || !self.skips.rebuild) {
            self.rebuild();
        }
        let bound = self.max_overlap * self.d.r_min;
        if maxv2 * self.dt * self.dt > bound * bound {
            self.step += 1;
            return Err(self.too_fast_error(bound));
        }
        self.time += self.dt;
        self.step += 1;
        if body {
            self.body_forces(true);
        }
        Ok(())
    }

    /// `steps` steps of [`Self::run`], the last one's second half-kick included, and
    /// the energy balance; with `fused`, the serial steps in one pass each (see
    /// [`fused`]).
    fn chunk(&mut self, steps: u64, mark: &EnergyMark, fused: bool) -> Result<EnergyMark> {
        if steps == 0 {
            return self.check_energy(mark);
        }
        if self.sleep.on() {
            for _ in 0..steps {
                self.step_to_forces(0.0, false)?;
                self.kick(0.5 * self.dt, 0.0);
                self.settle();
            }
            return self.check_energy(mark);
        }
        if fused {
            self.ensure_forces()?;
            let drift = self.kick_drift(0.0, false);
            self.after_drift(drift, true)?;
            for _ in 1..steps {
                let (excess, drift) = self.forces_and_next_drift();
                if excess > 0.0 {
                    return Err(self.overlap_error(false));
                }
                self.after_drift(drift, true)?;
            }
            self.pair_forces(self.dt, true)?;
        } else {
            // Each step's second half-kick is done by the next step's first pass.
            for s in 0..steps {
                self.step_to_forces(0.0, s > 0)?;
            }
        }
        self.kick(0.5 * self.dt, 0.0);
        self.check_energy(mark)
    }

    /// Advances `steps` steps. On an instability the state is rolled back to
    /// what it was before this call and the error names the step and the disk.
    /// The call is one chunk of the energy balance ([`guards`]): a run that
    /// creates energy is an instability too.
    pub fn run(&mut self, steps: u64) -> Result<()> {
        self.run_from(steps, &mut None)
    }

    /// [`Self::run`] as one of consecutive chunks: `carried`, the energy balance's
    /// mark left by the chunk before (when nothing has changed the state since),
    /// saves evaluating the energies at the start; it is left holding the mark of the
    /// state after this chunk (`None` after an error).
    pub(crate) fn run_from(&mut self, steps: u64, carried: &mut Option<EnergyMark>) -> Result<()> {
        let backup = self.checkpoint();
        let mark = match carried.take() {
            Some(m) if m.step == self.step => m,
            _ => self.energy_mark(),
        };
        let fused = self.fuses();
        let mut result = self.entered(|sim| sim.chunk(steps, &mark, fused));
        if result.is_err() && fused {
            // The fused pass drifts the disks before it knows that a step failed: the
            // passes apart, from the copy, give the same bits up to the failed step
            // and its error as of that step's state.
            self.copy_from(&backup);
            result = self.entered(|sim| sim.chunk(steps, &mark, false));
        }
        self.end_chunk(backup, result.is_ok());
        *carried = result.as_ref().ok().cloned();
        result.map(|_| ())
    }

    /// Runs `f` on this simulation from a thread of its pool (see [`pool::enter`]):
    /// how a chunk of steps runs.
    pub(crate) fn entered<R: Send>(&mut self, f: impl FnOnce(&mut Self) -> R + Send) -> R {
        let pool = self.pool.clone();
        pool::enter(&pool, || f(self))
    }

    /// A copy of the whole state to roll a chunk back to, written into the buffers
    /// of the previous chunk's copy (no allocation, no fresh pages: for a large scene
    /// a fresh copy costs more than a step). Hand it back with [`Self::end_chunk`].
    pub(crate) fn checkpoint(&mut self) -> Box<Simulation> {
        match self.spare.0.take() {
            Some(mut copy) => {
                copy.copy_from(self);
                copy
            }
            None => Box::new(self.clone()),
        }
    }

    /// Ends a chunk begun with [`Self::checkpoint`]: keeps the state (`ok`) or goes
    /// back to the copy; the copy's buffers are kept for the next chunk.
    pub(crate) fn end_chunk(&mut self, mut copy: Box<Simulation>, ok: bool) {
        if !ok {
            std::mem::swap(self, &mut *copy);
        }
        self.spare = Spare(Some(copy));
    }

    /// Makes this simulation a copy of `src` (as `clone`), reusing its buffers.
    /// Every field is named, so that a new one cannot be forgotten.
    fn copy_from(&mut self, src: &Simulation) {
        let Simulation {
            bx,
            gravity,
            density,
            params,
            law,
            frictional,
            pos,
            vel,
            vel_pred,
            omega,
            force,
            torque,
            radius,
            mass,
            fixed,
            ids,
            slot,
            sort,
            loads,
            pairs,
            rows,
            ref_pos,
            pair_out,
            blocks,
            cross_pairs,
            cross_out,
            rebuilds,
            sorts,
            dt,
            time,
            step,
            skin,
            finder,
            max_overlap,
            parallel_min_pairs,
            parallel_min_disks,
            pool,
            threads,
            forces_stale,
            auto_dt,
            skips,
            d,
            sleep,
            spare: _,
        } = src;
        (self.bx, self.gravity, self.density, self.law, self.frictional) = (*bx, *gravity, *density, *law, *frictional);
        self.params.clone_from(params);
        self.pos.clone_from(pos);
        self.vel.clone_from(vel);
        self.vel_pred.clone_from(vel_pred);
        self.omega.clone_from(omega);
        self.force.clone_from(force);
        self.torque.clone_from(torque);
        self.radius.clone_from(radius);
        self.mass.clone_from(mass);
        self.fixed.clone_from(fixed);
        self.ids.clone_from(ids);
        self.slot.clone_from(slot);
        self.sort = *sort;
        self.loads.clone_from(loads);
        self.pairs.clone_from(pairs);
        let PairRows { row_start, in_start, in_pairs } = rows;
        self.rows.row_start.clone_from(row_start);
        self.rows.in_start.clone_from(in_start);
        self.rows.in_pairs.clone_from(in_pairs);
        self.ref_pos.clone_from(ref_pos);
        // Scratch, written before every read: sized, not copied.
        self.pair_out.resize(pair_out.len(), PairForce::default());
        let RowBlocks { rows: b_rows, pairs: b_pairs, cross, cross_in, cross_in_start } = blocks;
        self.blocks.rows.clone_from(b_rows);
        self.blocks.pairs.clone_from(b_pairs);
        self.blocks.cross.clone_from(cross);
        self.blocks.cross_in.clone_from(cross_in);
        self.blocks.cross_in_start.clone_from(cross_in_start);
        self.cross_pairs.resize(cross_pairs.len(), Pair::default());
        self.cross_out.resize(cross_out.len(), PairForce::default());
        (self.rebuilds, self.sorts, self.dt, self.time, self.step) = (*rebuilds, *sorts, *dt, *time, *step);
        (self.skin, self.finder, self.max_overlap) = (*skin, *finder, *max_overlap);
        (self.parallel_min_pairs, self.parallel_min_disks) = (*parallel_min_pairs, *parallel_min_disks);
        self.pool.clone_from(pool);
        self.threads = *threads;
        (self.forces_stale, self.auto_dt, self.skips) = (*forces_stale, *auto_dt, *skips);
        self.d.copy_from(d);
        self.sleep.copy_from(sleep);
    }
}
