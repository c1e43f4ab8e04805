//! The run loop: particle state (structure of arrays), neighbour list, forces,
//! velocity Verlet, external loads with linear ramps, instability detection.
//!
//! # Determinism
//! Results are bit-identical for any number of threads. Pair forces are computed
//! per pair (independently, in parallel or not) and summed per particle in one
//! fixed order — the order of the pair list, sorted by `(i, j)`. The serial path
//! scatters pair by pair, which adds each particle's contributions in exactly that
//! order. The parallel path splits the pair list into row blocks (fixed by the pair
//! list, not by the threads) that scatter at the same time, each into its own
//! disks, after adding the few pairs that reach them from earlier blocks: again
//! each particle's pairs in pair order (see [`crate::neighbor::blocks`]). Where
//! such pairs are not few (a disk order without spatial coherence) it evaluates
//! every pair into a buffer and gathers per particle, in the same order. Pairs
//! that do not touch contribute nothing in either path (adding `+0.0` to a sum
//! that started at `+0.0` changes no bit). Reductions are exact in any order
//! (maxima) or run serially (FIRE's sums), so they do not depend on the threads.
//! Both paths evaluate the pairs with the same kernel ([`contact::block_forces`]),
//! whose SIMD or scalar force pass is chosen per machine, never per thread.
//!
//! # Velocity Verlet
//! `v += F/m Δt/2; x += v Δt; F = F(x, v); v += F/m Δt/2`. The force evaluation sees
//! the half-step velocities (see [`crate::contact`]). Fixed disks are never
//! integrated: the integrator walks only the contiguous runs of free disks.
//!
//! The integrator reads each disk once per step: one pass does the previous
//! step's second half-kick (in [`Simulation::run`], which leaves it to the next
//! step), the first half-kick, the drift, and starts the next net forces at the
//! weights ([`Simulation::kick_drift`]). Per disk it does the operations of the
//! separate passes in their order, so fusing them changes no bit.

use std::sync::Arc;

use glam::DVec2;
use rayon::prelude::*;

use crate::contact::{self, ContactReport, Law, Pair, PairForce, Particles, Sink};
use crate::error::{Error, Result};
use crate::invalid;
use crate::neighbor::Finder;
use crate::neighbor::blocks::RowBlocks;
use crate::scene::{ContactParams, Scene};
use crate::space::PeriodicBox;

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
    /// Below this many candidate pairs the force loop stays on the calling thread
    /// (thread start-up costs more than it saves). Results do not depend on it.
    pub parallel_min_pairs: usize,
    /// Below this many free disks the integrator stays on the calling thread.
    pub parallel_min_disks: usize,
    /// Evaluate the pair forces with the portable scalar pass even where the AVX
    /// one is available (same results; see [`crate::contact::block_forces`]).
    /// For testing the fallback.
    pub scalar_kernel: bool,
    /// The work the scene lets the engine skip (all on by default).
    pub skips: Skips,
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
}

impl Skips {
    /// The names of the skips, as options and messages spell them.
    pub const NAMES: [&'static str; 4] = ["friction", "gravity", "fixed", "rebuild"];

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
                other => {
                    return Err(invalid!(
                        "disable_skips: unknown skip {other:?}; expected some of {:?} (or True for all)",
                        Self::NAMES
                    ));
                }
            }
        }
        Ok(skips)
    }

    /// Every skip on: what a scene gets by default.
    pub const ALL: Self = Self { friction: true, gravity: true, fixed: true, rebuild: true };
    /// The general path everywhere.
    pub const NONE: Self = Self { friction: false, gravity: false, fixed: false, rebuild: false };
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
            parallel_min_pairs: 4096,
            parallel_min_disks: 2048,
            scalar_kernel: false,
            skips: Skips::ALL,
        }
    }
}

/// An external force on one disk, raised linearly from 0 over `ramp` from `t0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Load {
    pub disk: u32,
    pub force: DVec2,
    pub t0: f64,
    pub ramp: f64,
}

impl Load {
    pub fn factor(&self, t: f64) -> f64 {
        if self.ramp <= 0.0 { 1.0 } else { ((t - self.t0) / self.ramp).clamp(0.0, 1.0) }
    }
}

#[derive(Clone)]
pub struct Simulation {
    pub(crate) bx: PeriodicBox,
    pub(crate) gravity: f64,
    pub(crate) density: f64,
    pub(crate) params: ContactParams,
    law: Law,
    frictional: bool,

    pub(crate) pos: Vec<DVec2>,
    pub(crate) vel: Vec<DVec2>,
    /// Predicted end-of-step velocities for the normal dashpot (see [`crate::contact`]).
    vel_pred: Vec<DVec2>,
    pub(crate) omega: Vec<f64>,
    pub(crate) force: Vec<DVec2>,
    pub(crate) torque: Vec<f64>,
    pub(crate) radius: Vec<f64>,
    pub(crate) mass: Vec<f64>,
    pub(crate) fixed: Vec<bool>,

    pub(crate) loads: Vec<Load>,

    // Neighbour list: pairs sorted by (i, j); CSR rows by i; incoming pairs by j.
    pub(crate) pairs: Vec<Pair>,
    row_start: Vec<u32>,
    in_start: Vec<u32>,
    in_pairs: Vec<u32>,
    ref_pos: Vec<DVec2>,
    pair_out: Vec<PairForce>,
    /// Row blocks of the pair list for the parallel force loop, and its buffers:
    /// copies of the cross pairs and their forces.
    blocks: RowBlocks,
    cross_pairs: Vec<Pair>,
    cross_out: Vec<PairForce>,
    pub(crate) rebuilds: u64,

    pub(crate) dt: f64,
    pub(crate) time: f64,
    pub(crate) step: u64,
    pub(crate) skin: f64,
    finder: Finder,
    max_overlap: f64,
    parallel_min_pairs: usize,
    parallel_min_disks: usize,
    pool: Option<Arc<rayon::ThreadPool>>,
    forces_stale: bool,
    /// The step follows the default `t_c / 50` when disks are added.
    auto_dt: bool,
    skips: Skips,
    /// Everything that follows from the masses, radii and fixed flags.
    d: Derived,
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
        let pool = match opts.threads {
            None => None,
            Some(0) => {
                return Err(invalid!("threads = 0: give at least 1 (or None for RAYON_NUM_THREADS)"));
            }
            Some(t) => Some(Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .map_err(|e| Error::Io(format!("cannot start {t} threads: {e}")))?,
            )),
        };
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
            loads: vec![],
            pairs: vec![],
            row_start: vec![0; n + 1],
            in_start: vec![0; n + 1],
            in_pairs: vec![],
            pair_out: vec![],
            blocks: RowBlocks::default(),
            cross_pairs: vec![],
            cross_out: vec![],
            rebuilds: 0,
            dt,
            time: 0.0,
            step: 0,
            skin,
            finder: opts.finder,
            max_overlap: opts.max_overlap,
            parallel_min_pairs: opts.parallel_min_pairs,
            parallel_min_disks: opts.parallel_min_disks,
            pool,
            forces_stale: true,
            auto_dt: opts.dt.is_none(),
            skips: opts.skips,
            d,
        };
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
    pub fn positions(&self) -> &[DVec2] {
        &self.pos
    }
    pub fn velocities(&self) -> &[DVec2] {
        &self.vel
    }
    pub fn omega(&self) -> &[f64] {
        &self.omega
    }
    pub fn radius(&self) -> &[f64] {
        &self.radius
    }
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }
    pub fn fixed(&self) -> &[bool] {
        &self.fixed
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
    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }
    pub fn loads(&self) -> &[Load] {
        &self.loads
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
    pub fn net_forces(&mut self) -> Result<&[DVec2]> {
        self.ensure_forces()?;
        Ok(&self.force)
    }
    pub fn net_torques(&mut self) -> Result<&[f64]> {
        self.ensure_forces()?;
        Ok(&self.torque)
    }
    pub(crate) fn free_runs(&self) -> &[(usize, usize)] {
        &self.d.free_runs
    }

    /// Runs `f` on this simulation's thread pool.
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        on_pool(&self.pool, f)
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

    /// External forces on every disk at the current time (ramps applied).
    pub fn external_forces(&self) -> Vec<DVec2> {
        let mut f = vec![DVec2::ZERO; self.len()];
        for l in &self.loads {
            f[l.disk as usize] += l.force * l.factor(self.time);
        }
        f
    }

    // ----- changing the state ----------------------------------------------------

    pub fn set_velocities(&mut self, v: &[DVec2]) -> Result<()> {
        if v.len() != self.len() {
            return Err(invalid!("velocities: got {} rows, expected one per disk ({})", v.len(), self.len()));
        }
        for (k, vk) in v.iter().enumerate() {
            if !vk.is_finite() {
                return Err(invalid!("velocities: disk {k} has non-finite velocity ({}, {})", vk.x, vk.y));
            }
            if self.fixed[k] && *vk != DVec2::ZERO {
                return Err(invalid!(
                    "velocities: disk {k} is fixed; its velocity must stay 0, got ({}, {})",
                    vk.x,
                    vk.y
                ));
            }
        }
        self.vel.copy_from_slice(v);
        self.forces_stale = true;
        Ok(())
    }

    pub fn set_omega(&mut self, w: &[f64]) -> Result<()> {
        if w.len() != self.len() {
            return Err(invalid!("omega: got {} values, expected one per disk ({})", w.len(), self.len()));
        }
        for (k, wk) in w.iter().enumerate() {
            if !wk.is_finite() || (self.fixed[k] && *wk != 0.0) {
                return Err(invalid!("omega: disk {k}: {wk} (must be finite, and 0 for fixed disks)"));
            }
        }
        self.omega.copy_from_slice(w);
        self.forces_stale = true;
        Ok(())
    }

    /// Constant external force on `disks`, raised linearly from 0 over `ramp_time`
    /// from now; replaces an earlier load on the same disk. A zero force removes it.
    pub fn apply_force(&mut self, disks: &[usize], f: &[DVec2], ramp_time: f64) -> Result<()> {
        if f.len() != disks.len() && f.len() != 1 {
            return Err(invalid!(
                "apply_force: {} forces for {} disks (give one, or one per disk)",
                f.len(),
                disks.len()
            ));
        }
        if !ramp_time.is_finite() || ramp_time < 0.0 {
            return Err(invalid!("ramp_time = {ramp_time}: must be a finite time >= 0"));
        }
        for (k, &d) in disks.iter().enumerate() {
            let fk = f[if f.len() == 1 { 0 } else { k }];
            if d >= self.len() {
                return Err(invalid!("apply_force: disk {d} does not exist (the scene has {} disks)", self.len()));
            }
            if self.fixed[d] {
                return Err(invalid!("apply_force: disk {d} is fixed; a force on it would have no effect"));
            }
            if !fk.is_finite() {
                return Err(invalid!("apply_force: disk {d}: force ({}, {}) must be finite", fk.x, fk.y));
            }
        }
        for (k, &d) in disks.iter().enumerate() {
            let fk = f[if f.len() == 1 { 0 } else { k }];
            self.loads.retain(|l| l.disk as usize != d);
            if fk != DVec2::ZERO {
                self.loads.push(Load { disk: d as u32, force: fk, t0: self.time, ramp: ramp_time });
            }
        }
        self.loads.sort_by_key(|l| l.disk);
        self.forces_stale = true;
        Ok(())
    }

    /// Adds disks to a running simulation (at rest), e.g. for sequential
    /// deposition; returns the index of the first. The existing disks keep their
    /// indices and contact history. Fails, adding nothing, if a value is rejected or
    /// if the lighter new disks put the current step above the stability limit.
    pub fn add_disks(
        &mut self,
        x: &[f64],
        z: &[f64],
        radius: &[f64],
        mass: Option<&[f64]>,
        fixed: &[bool],
    ) -> Result<usize> {
        let mut scene = Scene::new(self.bx.width, self.gravity, self.density, self.params.clone())?;
        scene.x.resize(self.len(), 0.0); // so that error messages number the new disks from len()
        scene.z.resize(self.len(), 0.0);
        scene.radius.resize(self.len(), 1.0);
        scene.mass.resize(self.len(), 1.0);
        scene.fixed.resize(self.len(), false);
        let first = scene.add_disks(x, z, radius, mass, fixed)?;
        let mut radius_all = self.radius.clone();
        radius_all.extend_from_slice(&scene.radius[first..]);
        let mut mass_all = self.mass.clone();
        mass_all.extend_from_slice(&scene.mass[first..]);
        let mut fixed_all = self.fixed.clone();
        fixed_all.extend_from_slice(fixed);
        crate::scene::check_width(self.bx.width, &radius_all, &fixed_all)?;
        let d = Derived::of(&self.params, &mass_all, &radius_all, &fixed_all);
        if self.auto_dt {
            self.dt = d.default_dt();
        } else {
            check_dt(self.dt, &d, false)?;
        }
        let m = x.len();
        self.pos.extend((0..m).map(|k| DVec2::new(self.bx.wrap_x(x[k]), z[k])));
        self.vel.extend(std::iter::repeat_n(DVec2::ZERO, m));
        self.vel_pred.extend(std::iter::repeat_n(DVec2::ZERO, m));
        self.omega.extend(std::iter::repeat_n(0.0, m));
        self.force.extend(std::iter::repeat_n(DVec2::ZERO, m));
        self.torque.extend(std::iter::repeat_n(0.0, m));
        self.ref_pos.extend(std::iter::repeat_n(DVec2::ZERO, m));
        self.radius = radius_all;
        self.mass = mass_all;
        self.fixed = fixed_all;
        self.d = d;
        let n = self.len();
        self.row_start.resize(n + 1, 0);
        self.in_start.resize(n + 1, 0);
        self.rebuild();
        self.forces_stale = true;
        Ok(first)
    }

    /// The time at which every load is fully applied.
    pub fn loads_complete_at(&self) -> f64 {
        self.loads.iter().map(|l| l.t0 + l.ramp).fold(f64::NEG_INFINITY, f64::max)
    }

    // ----- neighbour list ----------------------------------------------------------

    fn rebuild(&mut self) {
        let n = self.len();
        let cand = self.install(|| self.finder.find(&self.bx, &self.pos, &self.radius, &self.fixed, self.skin));
        let old = std::mem::take(&mut self.pairs);
        let zeta2 = 2.0 * self.params.damping_ratio;
        let kn = self.params.kn;
        let (mu, mu_fixed) = (self.params.mu, self.params.mu_of_fixed());
        let mut pairs = Vec::with_capacity(cand.len());
        let mut k = 0;
        for (i, j) in cand {
            while k < old.len() && (old[k].i, old[k].j) < (i, j) {
                k += 1;
            }
            let xi = if k < old.len() && old[k].i == i && old[k].j == j { old[k].xi } else { 0.0 };
            let inv = self.d.inv_mass[i as usize] + self.d.inv_mass[j as usize];
            let mu = if self.fixed[i as usize] || self.fixed[j as usize] { mu_fixed } else { mu };
            pairs.push(Pair { i, j, gamma: zeta2 * (kn / inv).sqrt(), xi, mu });
        }
        self.row_start.iter_mut().for_each(|s| *s = 0);
        self.in_start.iter_mut().for_each(|s| *s = 0);
        for p in &pairs {
            self.row_start[p.i as usize + 1] += 1;
            self.in_start[p.j as usize + 1] += 1;
        }
        for k in 0..n {
            self.row_start[k + 1] += self.row_start[k];
            self.in_start[k + 1] += self.in_start[k];
        }
        let mut fill = self.in_start.clone();
        self.in_pairs = vec![0; pairs.len()];
        for (p, pr) in pairs.iter().enumerate() {
            let s = &mut fill[pr.j as usize];
            self.in_pairs[*s as usize] = p as u32;
            *s += 1;
        }
        self.pair_out = vec![PairForce::default(); pairs.len()];
        self.blocks = RowBlocks::new(n, &pairs);
        self.cross_pairs = vec![Pair::default(); self.blocks.cross.len()];
        self.cross_out = vec![PairForce::default(); self.blocks.cross.len()];
        self.pairs = pairs;
        self.ref_pos.copy_from_slice(&self.pos);
        self.rebuilds += 1;
    }

    // ----- forces -------------------------------------------------------------------

    fn ensure_forces(&mut self) -> Result<()> {
        if self.forces_stale {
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
    fn pair_forces(&mut self, dt_hist: f64, predicted: bool) -> Result<()> {
        let parallel = self.threads() > 1 && self.pairs.len() >= self.parallel_min_pairs;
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

    /// Gravity and loads: the starting value of each disk's net force. With
    /// `started`, the integrator's pass has already set the weights and zeroed the
    /// torques of the disks it walks (see [`Self::kick_drift`]), and only the disks
    /// it does not walk (fixed ones) and the loads remain.
    fn body_forces(&mut self, started: bool) {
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
            on_pool(pool, body)
        } else {
            fill(force, torque, mass, fixed);
        }
        for l in &self.loads {
            self.force[l.disk as usize] += l.force * l.factor(self.time);
        }
    }

    fn forces_serial<const FRICTION: bool>(&mut self, dt_hist: f64, predicted: bool) -> f64 {
        let vel_n = if predicted { &self.vel_pred } else { &self.vel };
        let parts = Particles { pos: &self.pos, vel: &self.vel, vel_n, omega: &self.omega, radius: &self.radius };
        let mut sink = Scatter::<FRICTION> {
            force: &mut self.force,
            torque: &mut self.torque,
            radius: &self.radius,
            r0: 0,
            end: usize::MAX,
            excess: f64::NEG_INFINITY,
        };
        contact::block_forces::<FRICTION>(
            &mut self.pairs,
            &parts,
            &self.bx,
            &self.law,
            dt_hist,
            self.max_overlap,
            &mut sink,
        );
        sink.excess
    }

    /// The parallel force loop over row blocks (see [`crate::neighbor::blocks`]):
    /// first the cross pairs, evaluated into a buffer; then every block on its own
    /// slice of the force arrays, adding the incoming cross pairs and then its own
    /// pairs in pair order, exactly as the serial loop does. A block evaluates its
    /// cross pairs again (the same inputs give the same bits) for their force on
    /// `i` and their history.
    fn forces_blocks<const FRICTION: bool>(&mut self, dt_hist: f64, predicted: bool) -> f64 {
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
        let parts = Particles { pos, vel, vel_n, omega, radius };
        let (bx, law, max_overlap) = (&*bx, &*law, *max_overlap);
        for (c, &k) in cross_pairs.iter_mut().zip(&blocks.cross) {
            *c = pairs[k as usize];
        }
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
            cross_pairs.par_chunks_mut(CHUNK).zip(cross_out.par_chunks_mut(CHUNK)).for_each(|(ps, out)| {
                let mut sink = Store { out, excess: f64::NEG_INFINITY };
                contact::block_forces::<FRICTION>(ps, &parts, bx, law, dt_hist, max_overlap, &mut sink);
            });
            let (cross_pairs, cross_out, radius) = (&*cross_pairs, &*cross_out, parts.radius);
            work.into_par_iter()
                .map(|(b, ps, fs, ts)| {
                    let r0 = blocks.rows[b];
                    let end = blocks.rows[b + 1];
                    for &c in &blocks.cross_in[blocks.cross_in_start[b]..blocks.cross_in_start[b + 1]] {
                        let (pf, j) = (&cross_out[c as usize], cross_pairs[c as usize].j as usize);
                        fs[j - r0] -= pf.f;
                        if FRICTION {
                            ts[j - r0] -= radius[j] * pf.ft;
                        }
                    }
                    let mut sink =
                        Scatter::<FRICTION> { force: fs, torque: ts, radius, r0, end, excess: f64::NEG_INFINITY };
                    contact::block_forces::<FRICTION>(ps, &parts, bx, law, dt_hist, max_overlap, &mut sink);
                    sink.excess
                })
                .reduce(|| f64::NEG_INFINITY, f64::max)
        };
        on_pool(pool, run)
    }

    /// The parallel force loop for a pair list with many cross pairs (a disk order
    /// without spatial coherence): every pair into a per-pair buffer, then every disk
    /// gathers its pairs in pair order.
    fn forces_parallel<const FRICTION: bool>(&mut self, dt_hist: f64, predicted: bool) -> f64 {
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
            row_start,
            in_start,
            in_pairs,
            force,
            torque,
            pool,
            ..
        } = self;
        let vel_n = if predicted { &*vel_pred } else { &*vel };
        let parts = Particles { pos, vel, vel_n, omega, radius };
        let (bx, law, max_overlap) = (&*bx, &*law, *max_overlap);
        let run = move || {
            let excess = pairs
                .par_chunks_mut(CHUNK)
                .zip(pair_out.par_chunks_mut(CHUNK))
                .map(|(ps, out)| {
                    let mut sink = Store { out, excess: f64::NEG_INFINITY };
                    contact::block_forces::<FRICTION>(ps, &parts, bx, law, dt_hist, max_overlap, &mut sink);
                    sink.excess
                })
                .reduce(|| f64::NEG_INFINITY, f64::max);
            let out = &*pair_out;
            let radius = &*parts.radius;
            force.par_chunks_mut(CHUNK).zip(torque.par_chunks_mut(CHUNK)).enumerate().for_each(|(c, (fs, ts))| {
                for (o, (f, t)) in fs.iter_mut().zip(ts.iter_mut()).enumerate() {
                    let k = c * CHUNK + o;
                    let rk = radius[k];
                    for &p in &in_pairs[in_start[k] as usize..in_start[k + 1] as usize] {
                        let pf = &out[p as usize];
                        *f -= pf.f;
                        if FRICTION {
                            *t -= rk * pf.ft;
                        }
                    }
                    for pf in &out[row_start[k] as usize..row_start[k + 1] as usize] {
                        *f += pf.f;
                        if FRICTION {
                            *t -= rk * pf.ft;
                        }
                    }
                }
            });
            excess
        };
        on_pool(pool, run)
    }

    fn overlap_error(&self, as_given: bool) -> Error {
        let mut worst = (0.0, 0usize, 0usize);
        for p in &self.pairs {
            let (i, j) = (p.i as usize, p.j as usize);
            let d = self.bx.delta(self.pos[i], self.pos[j]).length();
            let ratio = (self.radius[i] + self.radius[j] - d) / self.radius[i].min(self.radius[j]);
            if ratio > worst.0 {
                worst = (ratio, i, j);
            }
        }
        let (ratio, i, j) = worst;
        let particle = if self.fixed[i] { j } else { i };
        let other = if particle == i { j } else { i };
        let cause = if as_given {
            format!(
                "the disks as given overlap: disk {particle} and disk {other} by {ratio:.3} of the smaller radius \
                 (bound max_overlap = {}); move them apart or raise max_overlap",
                self.max_overlap
            )
        } else {
            format!(
                "overlap with disk {other} reached {ratio:.3} of the smaller radius (bound {}); the step is too \
                 large (dt = {:.3e}, limit {:.3e}) or the load too strong for kn = {}",
                self.max_overlap, self.dt, self.d.dt_limit, self.params.kn
            )
        };
        Error::Instability { step: self.step, particle, cause }
    }

    fn nonfinite_error(&self) -> Error {
        let k = (0..self.len())
            .find(|&k| !(self.pos[k].is_finite() && self.vel[k].is_finite() && self.omega[k].is_finite()))
            .unwrap_or(0);
        Error::Instability {
            step: self.step,
            particle: k,
            cause: format!(
                "non-finite state (position ({}, {}), velocity ({}, {}), omega {})",
                self.pos[k].x, self.pos[k].y, self.vel[k].x, self.vel[k].y, self.omega[k]
            ),
        }
    }

    /// A disk moved more than the overlap bound in one step: a collision at that
    /// speed would pass the bound (or tunnel through) between two force evaluations.
    fn too_fast_error(&self, bound: f64) -> Error {
        let k = (0..self.len())
            .filter(|&k| !self.fixed[k])
            .max_by(|&a, &b| self.vel[a].length_squared().total_cmp(&self.vel[b].length_squared()))
            .unwrap_or(0);
        let v = self.vel[k].length();
        Error::Instability {
            step: self.step,
            particle: k,
            cause: format!(
                "moved {:.3e} in one step (speed {v:.3e}, dt = {:.3e}), more than the overlap bound {} × R_min = {bound:.3e}: \
                 a collision at this speed is not resolved (it would pass the bound or tunnel through within one step); \
                 the step is too large (limit {:.3e}) or the disk was launched too fast",
                v * self.dt,
                self.dt,
                self.max_overlap,
                self.d.dt_limit
            ),
        }
    }

    // ----- integration -------------------------------------------------------------------

    /// `v += F/m h` (and ω) on the free disks; `damp` applies Cundall's local
    /// damping `F − α |F| sign(v)` per component (0: none). A non-finite velocity
    /// is caught by the next drift.
    pub(crate) fn kick(&mut self, h: f64, damp: f64) {
        let parallel = self.parallel_disks();
        let frictional = self.frictional;
        let Self { vel, omega, force, torque, d, pool, skips, .. } = self;
        let Derived { inv_mass, inv_inertia, .. } = &*d;
        for &(s, e) in d.walked(skips.fixed) {
            let (v, f, im) = (&mut vel[s..e], &force[s..e], &inv_mass[s..e]);
            let (w, t, ii) = (&mut omega[s..e], &torque[s..e], &inv_inertia[s..e]);
            if parallel {
                let body = || {
                    v.par_chunks_mut(CHUNK)
                        .zip(f.par_chunks(CHUNK))
                        .zip(im.par_chunks(CHUNK))
                        .zip(w.par_chunks_mut(CHUNK))
                        .zip(t.par_chunks(CHUNK))
                        .zip(ii.par_chunks(CHUNK))
                        .for_each(|(((((v, f), im), w), t), ii)| kick_slice(v, f, im, w, t, ii, h, damp, frictional));
                };
                on_pool(pool, body)
            } else {
                kick_slice(v, f, im, w, t, ii, h, damp, frictional);
            }
        }
    }

    /// Whether the weight pass runs: with gravity, or with the gravity skip off.
    fn weighs(&self) -> bool {
        self.gravity != 0.0 || !self.skips.gravity
    }

    /// Large scenes on several threads also integrate in parallel (elementwise, so
    /// the results do not depend on it).
    fn parallel_disks(&self) -> bool {
        self.d.n_free >= self.parallel_min_disks && self.threads() > 1
    }

    /// The first half of a step in one pass over the disks: the half-kick
    /// `v += F/m Δt/2` (and ω, with local damping `damp`), the drift `x += v Δt`
    /// (wrapped), the predicted velocities for the dashpot, and the start of the
    /// next force evaluation: the net force of each disk walked set to its weight
    /// (0 without gravity) and its torque to 0. Returns the largest squared
    /// displacement since the last neighbour-list build (NaN if any position or
    /// velocity is not finite) and the largest squared speed.
    ///
    /// One pass rather than three (kick, drift, weights) reads each disk once; per
    /// disk it does the operations of the three passes in their order, so the
    /// results are the same bits. The forces no longer hold the net forces
    /// afterwards: `forces_stale` says so until the evaluation completes them.
    fn kick_drift(&mut self, damp: f64, pending: bool) -> (f64, f64) {
        let parallel = self.parallel_disks();
        let c = StepConsts {
            h: 0.5 * self.dt,
            dt: self.dt,
            damp,
            pending,
            frictional: self.frictional,
            weight: self.weighs().then_some(self.gravity),
            simd: !self.law.force_scalar,
        };
        let bx = self.bx;
        let Self { pos, vel, vel_pred, omega, force, torque, mass, fixed, ref_pos, d, pool, skips, .. } = self;
        let runs = d.walked(skips.fixed);
        let every = RunArrays {
            pos,
            vel,
            vel_pred,
            omega,
            force,
            torque,
            inv_mass: &d.inv_mass,
            inv_inertia: &d.inv_inertia,
            mass,
            ref_pos,
            fixed: (!skips.fixed).then_some(&fixed[..]),
        };
        // All runs in one parallel region (a tiled pile has a run per tile).
        let m = if parallel {
            on_pool(pool, || kick_drift_runs(&bx, &c, every, 0, runs, true))
        } else {
            kick_drift_runs(&bx, &c, every, 0, runs, false)
        };
        self.forces_stale = true;
        m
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
        self.ensure_forces()?;
        let (max2, maxv2) = self.kick_drift(damp, pending);
        if max2.is_nan() || max2 > 0.25 * self.skin * self.skin || !self.skips.rebuild {
            if !max2.is_finite() {
                self.step += 1;
                return Err(self.nonfinite_error());
            }
            self.rebuild();
        }
        let bound = self.max_overlap * self.d.r_min;
        if maxv2 * self.dt * self.dt > bound * bound {
            self.step += 1;
            return Err(self.too_fast_error(bound));
        }
        self.time += self.dt;
        self.step += 1;
        self.body_forces(true);
        self.pair_forces(self.dt, true)
    }

    /// Advances `steps` steps. On an instability the state is rolled back to
    /// what it was before this call and the error names the step and the disk.
    pub fn run(&mut self, steps: u64) -> Result<()> {
        let backup = self.clone();
        // Each step's second half-kick is done by the next step's first pass.
        for s in 0..steps {
            if let Err(e) = self.step_to_forces(0.0, s > 0) {
                *self = backup;
                return Err(e);
            }
        }
        if steps > 0 {
            self.kick(0.5 * self.dt, 0.0);
        }
        Ok(())
    }

    // ----- what the state looks like -------------------------------------------------------

    /// The touching pairs with their forces, from the current positions and
    /// velocities and the stored history (which is not advanced).
    pub fn contacts(&self) -> Vec<ContactReport> {
        let parts =
            Particles { pos: &self.pos, vel: &self.vel, vel_n: &self.vel, omega: &self.omega, radius: &self.radius };
        self.pairs.iter().filter_map(|p| contact::report(p, &parts, &self.bx, &self.law, self.frictional)).collect()
    }

    /// `(i, j, ξ)` of every candidate pair (ξ = 0 unless touching with a loaded spring).
    pub fn pairs_history(&self) -> Vec<(u32, u32, f64)> {
        self.pairs.iter().map(|p| (p.i, p.j, p.xi)).collect()
    }

    /// Total kinetic energy (translation + rotation) of the free disks.
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for &(s, t) in &self.d.free_runs {
            for k in s..t {
                let i = 0.5 * self.mass[k] * self.radius[k] * self.radius[k];
                e += 0.5 * self.mass[k] * self.vel[k].length_squared() + 0.5 * i * self.omega[k] * self.omega[k];
            }
        }
        e
    }

    /// Elastic energy stored in the normal and tangential springs.
    pub fn elastic_energy(&self) -> f64 {
        self.contacts()
            .iter()
            .map(|c| 0.5 * self.params.kn * c.overlap * c.overlap + 0.5 * self.params.kt * c.xi * c.xi)
            .sum()
    }

    /// Gravitational potential energy of the free disks (zero at z = 0).
    pub fn potential_energy(&self) -> f64 {
        let mut e = 0.0;
        for &(s, t) in &self.d.free_runs {
            for k in s..t {
                e += self.mass[k] * self.gravity * self.pos[k].y;
            }
        }
        e
    }

    // ----- saving -------------------------------------------------------------------------

    /// Every array needed to continue bit-identically, as used by save/load.
    pub fn export_state(&self) -> StateArrays {
        StateArrays {
            pos: self.pos.clone(),
            vel: self.vel.clone(),
            omega: self.omega.clone(),
            force: self.force.clone(),
            torque: self.torque.clone(),
            history: self.pairs.iter().filter(|p| p.xi != 0.0).map(|p| (p.i, p.j, p.xi)).collect(),
            loads: self.loads.clone(),
            time: self.time,
            step: self.step,
            forces_stale: self.forces_stale,
        }
    }

    /// Restores a state exported from a simulation of the same scene and options.
    pub fn import_state(&mut self, s: StateArrays) -> Result<()> {
        let n = self.len();
        if s.pos.len() != n || s.vel.len() != n || s.omega.len() != n || s.force.len() != n || s.torque.len() != n {
            return Err(invalid!("state arrays do not match the scene's {n} disks"));
        }
        for l in &s.loads {
            if l.disk as usize >= n {
                return Err(invalid!("load on disk {} but the scene has {n} disks", l.disk));
            }
        }
        self.pos = s.pos;
        self.vel = s.vel;
        self.omega = s.omega;
        self.force = s.force;
        self.torque = s.torque;
        self.loads = s.loads;
        self.time = s.time;
        self.step = s.step;
        self.pairs.clear();
        self.rebuild();
        let mut hist = s.history;
        hist.sort_by_key(|h| (h.0, h.1));
        let mut k = 0;
        for p in self.pairs.iter_mut() {
            while k < hist.len() && (hist[k].0, hist[k].1) < (p.i, p.j) {
                k += 1;
            }
            if k < hist.len() && (hist[k].0, hist[k].1) == (p.i, p.j) {
                p.xi = hist[k].2;
            }
        }
        if hist.iter().any(|h| h.0 as usize >= n || h.1 as usize >= n) {
            return Err(invalid!("contact history names disks beyond the scene's {n}"));
        }
        self.forces_stale = s.forces_stale;
        Ok(())
    }
}

/// What follows from the masses, radii and fixed flags: inverse masses, the runs
/// of free disks the integrator walks, the scales of the tolerances, the contact
/// time and the stability limit.
#[derive(Clone, Debug)]
struct Derived {
    inv_mass: Vec<f64>,
    inv_inertia: Vec<f64>,
    /// Contiguous runs `[start, end)` of free disks.
    free_runs: Vec<(usize, usize)>,
    /// The one run of every disk, for the integrator's general path.
    every_run: [(usize, usize); 1],
    n_free: usize,
    mean_free_mass: f64,
    mean_diameter: f64,
    /// Smallest radius of all disks (infinite without disks).
    r_min: f64,
    t_contact: f64,
    dt_limit: f64,
}

impl Derived {
    /// The runs of disks the integrator walks: the free ones, or every disk when
    /// the fixed-disk skip is off (fixed ones have zero inverse mass).
    fn walked(&self, skip_fixed: bool) -> &[(usize, usize)] {
        if skip_fixed { &self.free_runs } else { &self.every_run }
    }

    fn of(p: &ContactParams, mass: &[f64], radius: &[f64], fixed: &[bool]) -> Self {
        let n = mass.len();
        let inv_mass = (0..n).map(|k| if fixed[k] { 0.0 } else { 1.0 / mass[k] }).collect();
        let inv_inertia =
            (0..n).map(|k| if fixed[k] { 0.0 } else { 2.0 / (mass[k] * radius[k] * radius[k]) }).collect();
        let mut free_runs = Vec::new();
        let mut k = 0;
        while k < n {
            if fixed[k] {
                k += 1;
                continue;
            }
            let s = k;
            while k < n && !fixed[k] {
                k += 1;
            }
            free_runs.push((s, k));
        }
        let mut free_mass: Vec<f64> = (0..n).filter(|&k| !fixed[k]).map(|k| mass[k]).collect();
        let n_free = free_mass.len();
        let mean_free_mass = if n_free > 0 { free_mass.iter().sum::<f64>() / n_free as f64 } else { 1.0 };
        let diam: Vec<f64> = (0..n).filter(|&k| n_free == 0 || !fixed[k]).map(|k| 2.0 * radius[k]).collect();
        let mean_diameter = if diam.is_empty() { 1.0 } else { diam.iter().sum::<f64>() / diam.len() as f64 };
        free_mass.sort_by(f64::total_cmp);
        let m_eff_min = match free_mass.len() {
            0 => f64::INFINITY,
            1 => free_mass[0],
            _ => free_mass[0] * free_mass[1] / (free_mass[0] + free_mass[1]),
        };
        let (t_contact, dt_limit) = stability(p, m_eff_min);
        let r_min = radius.iter().copied().fold(f64::INFINITY, f64::min);
        Self {
            inv_mass,
            inv_inertia,
            free_runs,
            every_run: [(0, n)],
            n_free,
            mean_free_mass,
            mean_diameter,
            r_min,
            t_contact,
            dt_limit,
        }
    }

    fn default_dt(&self) -> f64 {
        if self.t_contact.is_finite() { self.t_contact / 50.0 } else { 1.0 }
    }
}

fn check_dt(dt: f64, d: &Derived, force: bool) -> Result<()> {
    if !dt.is_finite() || dt <= 0.0 {
        return Err(invalid!("dt = {dt}: the time step must be a finite number > 0"));
    }
    if dt > d.dt_limit && !force {
        return Err(invalid!(
            "dt = {dt} is above the stability limit {:.6e} of velocity Verlet for the stiffest contact \
             (t_c = {:.6e}; the default t_c/50 is {:.6e}); pass a smaller dt or force it",
            d.dt_limit,
            d.t_contact,
            d.t_contact / 50.0
        ));
    }
    Ok(())
}

/// A full copy of the evolving state (see [`Simulation::export_state`]).
#[derive(Clone, Debug, PartialEq)]
pub struct StateArrays {
    pub pos: Vec<DVec2>,
    pub vel: Vec<DVec2>,
    pub omega: Vec<f64>,
    pub force: Vec<DVec2>,
    pub torque: Vec<f64>,
    pub history: Vec<(u32, u32, f64)>,
    pub loads: Vec<Load>,
    pub time: f64,
    pub step: u64,
    pub forces_stale: bool,
}

#[inline(always)]
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Adds each pair's force to its two disks, in pair order: the serial force loop,
/// and one row block of the parallel one. `force[0]` and `torque[0]` are disk
/// `r0`'s; the force on a `j` at or beyond `end` (a cross pair of the block) is left
/// to the block that holds `j`.
struct Scatter<'a, const FRICTION: bool> {
    force: &'a mut [DVec2],
    torque: &'a mut [f64],
    radius: &'a [f64],
    r0: usize,
    end: usize,
    /// The largest overlap excess seen (see [`PairForce::excess`]).
    excess: f64,
}

impl<const FRICTION: bool> Sink for Scatter<'_, FRICTION> {
    #[inline(always)]
    fn put(&mut self, _: usize, pair: &Pair, pf: PairForce) {
        let (i, j) = (pair.i as usize, pair.j as usize);
        self.force[i - self.r0] += pf.f;
        if FRICTION {
            self.torque[i - self.r0] -= self.radius[i] * pf.ft;
        }
        if j < self.end {
            self.force[j - self.r0] -= pf.f;
            if FRICTION {
                self.torque[j - self.r0] -= self.radius[j] * pf.ft;
            }
        }
        self.excess = self.excess.max(pf.excess);
    }
}

/// Stores each pair's force in a per-pair buffer (of the run handed to the kernel).
struct Store<'a> {
    out: &'a mut [PairForce],
    excess: f64,
}

impl Sink for Store<'_> {
    #[inline(always)]
    fn put(&mut self, k: usize, _: &Pair, pf: PairForce) {
        self.out[k] = pf;
        self.excess = self.excess.max(pf.excess);
    }
}

/// Runs `f` on `pool`, or on rayon's global pool (`RAYON_NUM_THREADS`) if none.
fn on_pool<R: Send>(pool: &Option<Arc<rayon::ThreadPool>>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// `max` that propagates NaN (`f64::max` drops it).
#[inline]
fn max_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) }
}

/// `v += F/m h` and `ω += τ/I h` on a run of free disks; `damp` is Cundall's local
/// damping `F − α |F| sign(v)` per component (0: none).
#[allow(clippy::too_many_arguments)]
#[inline]
fn kick_slice(
    v: &mut [DVec2],
    f: &[DVec2],
    im: &[f64],
    w: &mut [f64],
    t: &[f64],
    ii: &[f64],
    h: f64,
    damp: f64,
    frictional: bool,
) {
    if damp > 0.0 {
        for ((v, f), im) in v.iter_mut().zip(f).zip(im) {
            let fd = DVec2::new(f.x - damp * f.x.abs() * sign(v.x), f.y - damp * f.y.abs() * sign(v.y));
            *v += fd * (h * im);
        }
    } else {
        // Branch-free, so that it vectorises.
        for ((v, f), im) in v.iter_mut().zip(f).zip(im) {
            *v += *f * (h * im);
        }
    }
    if frictional {
        for ((w, t), ii) in w.iter_mut().zip(t).zip(ii) {
            let td = if damp > 0.0 { t - damp * t.abs() * sign(*w) } else { *t };
            *w += td * (h * ii);
        }
    }
}

/// The constants of the first half of a step (see [`Simulation::kick_drift`]).
#[derive(Clone, Copy, Debug)]
struct StepConsts {
    /// The half step `Δt/2`, of the half-kick and of the dashpot's prediction.
    h: f64,
    dt: f64,
    /// Cundall's local damping (0: none).
    damp: f64,
    /// The previous step's second half-kick is still to be done: the pass does it
    /// first, with the same forces and step, as [`Simulation::kick`] would have
    /// (one pass less per step in [`Simulation::run`]).
    pending: bool,
    frictional: bool,
    /// Gravity where the weight pass runs; `None`: net forces start at 0.
    weight: Option<f64>,
    /// Run the AVX pass where the CPU has it (see [`Options::scalar_kernel`]).
    simd: bool,
}

/// One run of disks, as [`Simulation::kick_drift`] walks it.
struct RunArrays<'a> {
    pos: &'a mut [DVec2],
    vel: &'a mut [DVec2],
    vel_pred: &'a mut [DVec2],
    omega: &'a mut [f64],
    force: &'a mut [DVec2],
    torque: &'a mut [f64],
    inv_mass: &'a [f64],
    inv_inertia: &'a [f64],
    mass: &'a [f64],
    ref_pos: &'a [DVec2],
    /// The fixed flags where the run may hold fixed disks (`None`: all are free).
    fixed: Option<&'a [bool]>,
}

impl<'a> RunArrays<'a> {
    fn len(&self) -> usize {
        self.pos.len()
    }

    /// The disks before `mid` and those from `mid` on.
    fn split_at(self, mid: usize) -> (Self, Self) {
        let (pos, pos2) = self.pos.split_at_mut(mid);
        let (vel, vel2) = self.vel.split_at_mut(mid);
        let (vel_pred, vel_pred2) = self.vel_pred.split_at_mut(mid);
        let (omega, omega2) = self.omega.split_at_mut(mid);
        let (force, force2) = self.force.split_at_mut(mid);
        let (torque, torque2) = self.torque.split_at_mut(mid);
        let (inv_mass, inv_mass2) = self.inv_mass.split_at(mid);
        let (inv_inertia, inv_inertia2) = self.inv_inertia.split_at(mid);
        let (mass, mass2) = self.mass.split_at(mid);
        let (ref_pos, ref_pos2) = self.ref_pos.split_at(mid);
        let (fixed, fixed2) = match self.fixed {
            Some(f) => {
                let (a, b) = f.split_at(mid);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        (
            Self { pos, vel, vel_pred, omega, force, torque, inv_mass, inv_inertia, mass, ref_pos, fixed },
            Self {
                pos: pos2,
                vel: vel2,
                vel_pred: vel_pred2,
                omega: omega2,
                force: force2,
                torque: torque2,
                inv_mass: inv_mass2,
                inv_inertia: inv_inertia2,
                mass: mass2,
                ref_pos: ref_pos2,
                fixed: fixed2,
            },
        )
    }
}

/// The maxima of two parts of a run: exact in any order; NaN is carried explicitly.
fn max_both(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (max_nan(a.0, b.0), a.1.max(b.1))
}

/// [`kick_drift_slice`] on `CHUNK`-sized pieces of a run, in parallel (by halving,
/// which allocates nothing). Each disk is handled on its own and the maxima are
/// exact, so the results do not depend on how the run is cut.
fn kick_drift_par(bx: &PeriodicBox, c: &StepConsts, run: RunArrays) -> (f64, f64) {
    let n = run.len();
    if n <= CHUNK {
        return kick_drift_slice(bx, c, run);
    }
    let (a, b) = run.split_at((n / CHUNK).div_ceil(2) * CHUNK);
    let (ma, mb) = rayon::join(|| kick_drift_par(bx, c, a), || kick_drift_par(bx, c, b));
    max_both(ma, mb)
}

/// [`kick_drift_slice`] on `runs` (sorted, disjoint `[start, end)`) of `arrays`,
/// which hold the disks from `first` on; in parallel (split between runs, and
/// within a run by [`kick_drift_par`]) or not. The disks between runs are not
/// touched.
fn kick_drift_runs(
    bx: &PeriodicBox,
    c: &StepConsts,
    arrays: RunArrays,
    first: usize,
    runs: &[(usize, usize)],
    parallel: bool,
) -> (f64, f64) {
    match runs {
        [] => (0.0, 0.0),
        &[(s, e)] => {
            let run = arrays.split_at(s - first).1.split_at(e - s).0;
            if parallel { kick_drift_par(bx, c, run) } else { kick_drift_slice(bx, c, run) }
        }
        _ if !parallel => {
            let mut rest = (arrays, first);
            let mut m = (0.0, 0.0);
            for &(s, e) in runs {
                let (_, tail) = rest.0.split_at(s - rest.1);
                let (run, tail) = tail.split_at(e - s);
                m = max_both(m, kick_drift_slice(bx, c, run));
                rest = (tail, e);
            }
            m
        }
        _ => {
            let (left, right) = runs.split_at(runs.len() / 2);
            let (a, b) = arrays.split_at(right[0].0 - first);
            let (ma, mb) = rayon::join(
                || kick_drift_runs(bx, c, a, first, left, true),
                || kick_drift_runs(bx, c, b, right[0].0, right, true),
            );
            max_both(ma, mb)
        }
    }
}

/// The maxima as a pass accumulates them: the largest squared displacement and
/// speed, and whether every displacement was finite.
#[derive(Clone, Copy)]
struct Maxima {
    disp2: f64,
    speed2: f64,
    finite: bool,
}

/// The fused half-kick, drift and weight of a run of disks (see
/// [`Simulation::kick_drift`]); returns the largest squared displacement since the
/// last build (NaN if any is not finite) and the largest squared speed.
///
/// On x86-64 with AVX, undamped runs of free disks go two disks at a time through
/// [`kick_drift_avx`], which does the same IEEE operations as the scalar
/// [`kick_drift_one`] (no fused multiply-add, the same order, the same wrap), so
/// the choice changes no bit; `tests` check this on wrapped, edge and non-finite
/// positions.
#[inline]
fn kick_drift_slice(bx: &PeriodicBox, c: &StepConsts, mut run: RunArrays) -> (f64, f64) {
    let mut acc = Maxima { disp2: 0.0, speed2: 0.0, finite: true };
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if c.simd && c.damp == 0.0 && run.fixed.is_none() && is_x86_feature_detected!("avx") {
        // SAFETY: AVX has just been detected on this CPU.
        (done, acc) = unsafe { kick_drift_avx(bx, c, &mut run) };
    }
    for k in done..run.len() {
        kick_drift_one(bx, c, &mut run, k, &mut acc);
    }
    (if acc.finite { acc.disp2 } else { f64::NAN }, acc.speed2)
}

/// Disk `k` of a run: the reference for the operations of the fused pass (those
/// of the separate kick, drift and weight passes it replaces, in their order).
#[inline(always)]
fn kick_drift_one(bx: &PeriodicBox, c: &StepConsts, r: &mut RunArrays, k: usize, acc: &mut Maxima) {
    let (h, damp, im) = (c.h, c.damp, r.inv_mass[k]);
    let f = r.force[k];
    // The pending half-kick of the previous step, then this step's.
    for _ in 0..1 + c.pending as usize {
        if damp > 0.0 {
            let v = r.vel[k];
            let fd = DVec2::new(f.x - damp * f.x.abs() * sign(v.x), f.y - damp * f.y.abs() * sign(v.y));
            r.vel[k] += fd * (h * im);
        } else {
            r.vel[k] += f * (h * im);
        }
        if c.frictional {
            let (t, w) = (r.torque[k], r.omega[k]);
            let td = if damp > 0.0 { t - damp * t.abs() * sign(w) } else { t };
            r.omega[k] += td * (h * r.inv_inertia[k]);
        }
    }
    if c.frictional {
        r.torque[k] = 0.0;
    }
    // Drift.
    let v = r.vel[k];
    r.vel_pred[k] = v + f * (h * im);
    let mut p = r.pos[k] + v * c.dt;
    p.x = bx.wrap_x(p.x);
    r.pos[k] = p;
    let d2 = bx.delta(p, r.ref_pos[k]).length_squared();
    acc.disp2 = acc.disp2.max(d2);
    acc.speed2 = acc.speed2.max(v.length_squared());
    // ω only acts through positions, so a bad spin is caught a step later.
    acc.finite &= d2.is_finite();
    // The start of the next net force.
    r.force[k] = match c.weight {
        Some(g) if !r.fixed.is_some_and(|fx| fx[k]) => DVec2::new(0.0, -(r.mass[k] * g)),
        _ => DVec2::ZERO,
    };
}

/// [`kick_drift_one`] on disks `[0, 4⌊n/4⌋)` of an undamped run of free disks,
/// four at a time (an AVX register holds `x, z` of two disks). Returns how many
/// disks it did and the maxima so far.
///
/// Every lane does the scalar operations: products and sums are rounded one by one
/// (AVX without FMA), `x² + z²` is one horizontal add (in the scalar order), and
/// the minimum image is [`PeriodicBox::min_image_x`]'s two compare-and-select
/// steps. Two rare cases leave the straight path, for four disks at once: a disk
/// outside `[0, width)` after the drift goes through [`PeriodicBox::wrap_x`]
/// itself (which keeps an `x` inside as it is), and the compare-and-select runs
/// only where a separation from the reference position exceeds half the width (a
/// disk that crossed the seam since the last build; elsewhere it selects nothing).
/// The maxima take `vmaxpd` with the running maximum second, which keeps it where
/// the new value is NaN as `f64::max` does; non-finite displacements are counted
/// apart.
///
/// Four disks rather than two: one branch for the rare cases, and the horizontal
/// adds and maxima of four disks in one register, on a core that splits 256-bit
/// operations in halves (two disks at a time took 1.5 times as long).
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn kick_drift_avx(bx: &PeriodicBox, c: &StepConsts, r: &mut RunArrays) -> (usize, Maxima) {
    use std::arch::x86_64::*;
    let n4 = r.len() / 4 * 4;
    // DVec2 is `repr(C)` `{x, y}`: the disks' coordinates as a flat f64 array.
    let pos = r.pos.as_mut_ptr() as *mut f64;
    let vel = r.vel.as_mut_ptr() as *mut f64;
    let vel_pred = r.vel_pred.as_mut_ptr() as *mut f64;
    let force = r.force.as_mut_ptr() as *mut f64;
    let ref_pos = r.ref_pos.as_ptr() as *const f64;
    let (im, mass) = (r.inv_mass.as_ptr(), r.mass.as_ptr());
    let (omega, torque, ii) = (r.omega.as_mut_ptr(), r.torque.as_mut_ptr(), r.inv_inertia.as_ptr());
    let (w, half) = (bx.width, 0.5 * bx.width);
    let inf = f64::INFINITY;
    let hv = _mm256_set1_pd(c.h);
    let dtv = _mm256_set1_pd(c.dt);
    let zero = _mm256_setzero_pd();
    let width = _mm256_set1_pd(w);
    // The minimum image acts on x only: the z lanes compare against ±∞, never true.
    let half_hi = _mm256_setr_pd(half, inf, half, inf);
    let half_lo = _mm256_setr_pd(-half, -inf, -half, -inf);
    let infv = _mm256_set1_pd(inf);
    let sign_bit = _mm256_set1_pd(-0.0);
    let g = _mm256_set1_pd(c.weight.unwrap_or(0.0));
    let (mut disp2, mut speed2, mut bad) = (zero, zero, zero);
    let pending = c.pending;
    // Two disks of a register, `x, z` each, with `h / m` of both: `[h/m_k, h/m_k, h/m_k+1, h/m_k+1]`.
    let step = |k: usize, fc: __m256d| {
        // SAFETY (all loads and stores): k + 1 < n4 <= len of every array of the run.
        unsafe {
            let x2 = 2 * k;
            let mut v = _mm256_loadu_pd(vel.add(x2));
            if pending {
                v = _mm256_add_pd(v, fc);
            }
            let v = _mm256_add_pd(v, fc);
            _mm256_storeu_pd(vel.add(x2), v);
            _mm256_storeu_pd(vel_pred.add(x2), _mm256_add_pd(v, fc));
            let p = _mm256_add_pd(_mm256_loadu_pd(pos.add(x2)), _mm256_mul_pd(v, dtv));
            let inside = _mm256_and_pd(_mm256_cmp_pd(p, zero, _CMP_GE_OQ), _mm256_cmp_pd(p, width, _CMP_LT_OQ));
            (v, p, inside)
        }
    };
    let mut k = 0;
    while k < n4 {
        // SAFETY (all loads and stores): k + 3 < n4 <= len of every array of the run.
        unsafe {
            // [h/m_k, h/m_k, h/m_k+1, h/m_k+1] from two adjacent scalars (`h · im` as the scalar pass).
            let spread = |p: *const f64| _mm256_permute_pd(_mm256_broadcast_pd(&*(p as *const __m128d)), 0b1100);
            let (xa, xb) = (2 * k, 2 * k + 4);
            let fa = _mm256_loadu_pd(force.add(xa));
            let fb = _mm256_loadu_pd(force.add(xb));
            let fca = _mm256_mul_pd(fa, _mm256_mul_pd(hv, spread(im.add(k))));
            let fcb = _mm256_mul_pd(fb, _mm256_mul_pd(hv, spread(im.add(k + 2))));
            let (va, mut pa, ina) = step(k, fca);
            let (vb, mut pb, inb) = step(k + 2, fcb);
            if _mm256_movemask_pd(_mm256_and_pd(ina, inb)) & 0b0101 != 0b0101 {
                // A disk leaves the box: `wrap_x` itself (which keeps an x inside as it is).
                let mut l = [0.0; 8];
                _mm256_storeu_pd(l.as_mut_ptr(), pa);
                _mm256_storeu_pd(l.as_mut_ptr().add(4), pb);
                for x in l.iter_mut().step_by(2) {
                    *x = bx.wrap_x(*x);
                }
                pa = _mm256_loadu_pd(l.as_ptr());
                pb = _mm256_loadu_pd(l.as_ptr().add(4));
            }
            _mm256_storeu_pd(pos.add(xa), pa);
            _mm256_storeu_pd(pos.add(xb), pb);
            let mut da = _mm256_sub_pd(pa, _mm256_loadu_pd(ref_pos.add(xa)));
            let mut db = _mm256_sub_pd(pb, _mm256_loadu_pd(ref_pos.add(xb)));
            let far = |d| _mm256_or_pd(_mm256_cmp_pd(d, half_hi, _CMP_GT_OQ), _mm256_cmp_pd(d, half_lo, _CMP_LT_OQ));
            if _mm256_movemask_pd(_mm256_or_pd(far(da), far(db))) != 0 {
                // The minimum image of a disk that crossed the seam since the last build.
                let image = |mut d| {
                    d = _mm256_blendv_pd(d, _mm256_sub_pd(d, width), _mm256_cmp_pd(d, half_hi, _CMP_GT_OQ));
                    _mm256_blendv_pd(d, _mm256_add_pd(d, width), _mm256_cmp_pd(d, half_lo, _CMP_LT_OQ))
                };
                (da, db) = (image(da), image(db));
            }
            // Lanes [k, k+2, k+1, k+3] (the order does not matter to the maxima).
            let d2 = _mm256_hadd_pd(_mm256_mul_pd(da, da), _mm256_mul_pd(db, db));
            disp2 = _mm256_max_pd(d2, disp2);
            bad = _mm256_or_pd(bad, _mm256_cmp_pd(d2, infv, _CMP_NLT_UQ));
            speed2 = _mm256_max_pd(_mm256_hadd_pd(_mm256_mul_pd(va, va), _mm256_mul_pd(vb, vb)), speed2);
            // Weights `(0, −m g)`, the sign flipped as `-` does: [w_k, w_k+1, w_k+2, w_k+3]
            // interleaved with the zero x components, two disks per 128-bit store.
            let (lo, hi) = if c.weight.is_some() {
                let wk = _mm256_xor_pd(_mm256_mul_pd(_mm256_loadu_pd(mass.add(k)), g), sign_bit);
                (_mm256_unpacklo_pd(zero, wk), _mm256_unpackhi_pd(zero, wk))
            } else {
                (zero, zero)
            };
            _mm_storeu_pd(force.add(xa), _mm256_castpd256_pd128(lo));
            _mm_storeu_pd(force.add(xa + 2), _mm256_castpd256_pd128(hi));
            _mm_storeu_pd(force.add(xb), _mm256_extractf128_pd(lo, 1));
            _mm_storeu_pd(force.add(xb + 2), _mm256_extractf128_pd(hi, 1));
            if c.frictional {
                let tc = _mm256_mul_pd(_mm256_loadu_pd(torque.add(k)), _mm256_mul_pd(hv, _mm256_loadu_pd(ii.add(k))));
                let mut wk = _mm256_loadu_pd(omega.add(k));
                if pending {
                    wk = _mm256_add_pd(wk, tc);
                }
                let wk = _mm256_add_pd(wk, tc);
                _mm256_storeu_pd(omega.add(k), wk);
                _mm256_storeu_pd(torque.add(k), zero);
            }
        }
        k += 4;
    }
    let mut l = [[0.0; 4]; 2];
    // SAFETY: stores into local arrays of four.
    unsafe {
        _mm256_storeu_pd(l[0].as_mut_ptr(), disp2);
        _mm256_storeu_pd(l[1].as_mut_ptr(), speed2);
    }
    let acc = Maxima {
        disp2: l[0].iter().copied().fold(0.0, f64::max),
        speed2: l[1].iter().copied().fold(0.0, f64::max),
        finite: _mm256_movemask_pd(bad) == 0,
    };
    (n4, acc)
}

/// Fraction of the two-body stability limit ([`stability`]) a step should stay
/// under in a packing: a disk pressed by several neighbours has a higher top
/// frequency than one contact, and whole piles measured unstable from 0.55
/// (damped) to 0.80 (undamped) of the two-body limit. FIRE's step never grows
/// past it; the Python front warns above it.
pub const PACKING_LIMIT_FRACTION: f64 = 0.5;

/// The contact time `t_c = π / sqrt(k_n / m_eff)` of two disks of masses `m_a` and
/// `m_b` (`m_eff = m_a m_b / (m_a + m_b)`); `m_b = ∞` is a fixed partner.
pub fn contact_time(kn: f64, m_a: f64, m_b: f64) -> f64 {
    let m_eff = if m_b.is_infinite() { m_a } else { m_a * m_b / (m_a + m_b) };
    std::f64::consts::PI / (kn / m_eff).sqrt()
}

/// Shortest contact time `t_c = π sqrt(m_eff,min / k_n)` and the stability limit
/// of velocity Verlet for the stiffest two-body contact.
///
/// Normal mode: a damped oscillator `ω_n = sqrt(k_n/m_eff)`, damping ratio ζ. With
/// the dashpot on the predicted end-of-step velocity (see [`crate::contact`]) the
/// amplification matrix of one step has spectral radius 1 at
/// `ω_n Δt = 2 (sqrt(1 + 4ζ²) − 2ζ)` (the limit of the half-step dashpot at 2ζ:
/// 2 for ζ = 0, 0.83 for ζ = 0.5, 0.47 for ζ = 1). Tangential mode: the contact
/// points of two solid disks see an inverse mass `3/m_eff` (translation plus
/// rotation, `I = m R²/2`), so `ω_t = sqrt(3 k_t / m_eff)`, undamped: `ω_t Δt < 2`.
/// Both are checked empirically by a test. Dense packings, where a disk has
/// several contacts, are stiffer than this two-body bound: keep `Δt` well below it
/// (the default `t_c/50` is 0.02 t_c; the limit is 0.15 t_c for ζ = 1).
pub fn stability(p: &ContactParams, m_eff_min: f64) -> (f64, f64) {
    if !m_eff_min.is_finite() {
        return (f64::INFINITY, f64::INFINITY);
    }
    let wn = (p.kn / m_eff_min).sqrt();
    let z = p.damping_ratio;
    let limit_n = 2.0 * ((1.0 + 4.0 * z * z).sqrt() - 2.0 * z) / wn;
    let limit_t = if p.frictional() { 2.0 / (3.0 * p.kt / m_eff_min).sqrt() } else { f64::INFINITY };
    (contact_time(p.kn, m_eff_min, f64::INFINITY), limit_n.min(limit_t))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 100 × 100 square lattice of unit disks, 0.05 apart, periodic in x, no
    /// gravity, random velocities (so that contacts open, close and slide); the
    /// disks in a random order when `shuffle`.
    fn lattice(shuffle: bool, threads: usize) -> Simulation {
        let (nx, nz) = (100usize, 100usize);
        let mut idx: Vec<usize> = (0..nx * nz).collect();
        let mut state = 12345u64;
        let mut next = || {
            // xorshift: deterministic and good enough for a permutation and speeds.
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        if shuffle {
            for k in (1..idx.len()).rev() {
                idx.swap(k, (next() * (k + 1) as f64) as usize);
            }
        }
        let x: Vec<f64> = idx.iter().map(|&k| 1.025 + 2.05 * (k % nx) as f64).collect();
        let z: Vec<f64> = idx.iter().map(|&k| 1.025 + 2.05 * (k / nx) as f64).collect();
        let params = ContactParams { mu: 0.5, damping_ratio: 0.3, ..ContactParams::default() };
        let mut s = Scene::new(2.05 * nx as f64, 0.0, 1.0, params).unwrap();
        s.add_disks(&x, &z, &vec![1.0; nx * nz], None, &vec![false; nx * nz]).unwrap();
        let opts =
            Options { threads: Some(threads), parallel_min_pairs: 0, parallel_min_disks: 0, ..Default::default() };
        let mut sim = Simulation::new(&s, opts).unwrap();
        let v: Vec<DVec2> = (0..nx * nz).map(|_| DVec2::new(next() - 0.5, next() - 0.5) * 2.0).collect();
        sim.set_velocities(&v).unwrap();
        sim
    }

    /// Positions, velocities, spins, net forces and the contact history.
    type State = (Vec<DVec2>, Vec<DVec2>, Vec<f64>, Vec<DVec2>, Vec<(u32, u32, f64)>);

    fn state(sim: &mut Simulation) -> State {
        let f = sim.net_forces().unwrap().to_vec();
        (sim.positions().to_vec(), sim.velocities().to_vec(), sim.omega().to_vec(), f, sim.pairs_history())
    }

    /// Both parallel force loops (row blocks for a spatially ordered scene, the
    /// per-pair buffer for a shuffled one) give the serial loop's bits.
    #[test]
    fn parallel_force_loops_match_the_serial_one() {
        for shuffle in [false, true] {
            let (mut one, mut two) = (lattice(shuffle, 1), lattice(shuffle, 2));
            assert!(one.blocks.len() > 3, "several row blocks expected");
            assert_eq!(two.blocks.worthwhile(two.pairs.len()), !shuffle, "which parallel loop runs");
            one.run(400).unwrap();
            two.run(400).unwrap();
            assert!(one.contacts().iter().any(|c| c.sliding), "the run should have sliding contacts");
            assert!(one.rebuild_count() > 1, "the run should rebuild its neighbour list");
            assert_eq!(two.blocks.worthwhile(two.pairs.len()), !shuffle);
            assert!(state(&mut one) == state(&mut two), "1 and 2 threads differ (shuffled: {shuffle})");
        }
    }

    /// The integrator's parallel pass over several runs of free disks (between rows
    /// of fixed disks, each run longer than a chunk) gives the serial pass's bits,
    /// under gravity.
    #[test]
    fn parallel_integrator_over_runs_matches_the_serial_one() {
        let run = |threads: usize| {
            let (nx, nz) = (100usize, 100usize);
            let fixed: Vec<bool> = (0..nx * nz).map(|k| (k / nx) % 25 == 0).collect();
            let x: Vec<f64> = (0..nx * nz).map(|k| 1.025 + 2.05 * (k % nx) as f64).collect();
            let z: Vec<f64> = (0..nx * nz).map(|k| 1.025 + 2.05 * (k / nx) as f64).collect();
            let params = ContactParams { mu: 0.5, damping_ratio: 0.3, ..ContactParams::default() };
            let mut s = Scene::new(2.05 * nx as f64, 1.0, 1.0, params).unwrap();
            s.add_disks(&x, &z, &vec![1.0; nx * nz], None, &fixed).unwrap();
            let opts =
                Options { threads: Some(threads), parallel_min_pairs: 0, parallel_min_disks: 0, ..Default::default() };
            let mut sim = Simulation::new(&s, opts).unwrap();
            let v: Vec<DVec2> =
                (0..nx * nz)
                    .map(|k| {
                        if fixed[k] {
                            DVec2::ZERO
                        } else {
                            DVec2::new((k % 7) as f64 - 3.0, (k % 5) as f64 - 2.0) * 0.3
                        }
                    })
                    .collect();
            sim.set_velocities(&v).unwrap();
            assert!(sim.free_runs().len() == 4 && sim.free_runs().iter().all(|r| r.1 - r.0 > CHUNK));
            sim.run(300).unwrap();
            sim
        };
        let (mut one, mut two) = (run(1), run(2));
        assert!(one.rebuild_count() > 1, "the run should rebuild its neighbour list");
        assert!(state(&mut one) == state(&mut two), "1 and 2 threads differ");
    }
    /// `run` leaves each step's second half-kick to the next step's pass: one run
    /// of many steps, runs of one step and whole steps one by one give the same bits.
    #[test]
    fn deferred_half_kick_gives_the_same_steps() {
        let (mut long, mut short, mut whole) = (lattice(false, 1), lattice(false, 1), lattice(false, 1));
        long.run(300).unwrap();
        for _ in 0..300 {
            short.run(1).unwrap();
            whole.step_once(0.0).unwrap();
        }
        assert!(long.rebuild_count() > 1, "the run should rebuild its neighbour list");
        let s = state(&mut long);
        assert!(s == state(&mut short), "run(300) and 300 × run(1) differ");
        assert!(s == state(&mut whole), "run(300) and 300 whole steps differ");
    }
    /// The AVX pass of the fused kick and drift gives the scalar pass's bits: for
    /// disks that stay inside, cross the seam either way, land on the edges (a tiny
    /// negative `x`, one just below the width), move far from their reference
    /// position either way round, and have non-finite values; with and without
    /// friction and weight, and an odd count (the last disk goes through the scalar
    /// pass in both), with and without the previous step's pending half-kick.
    #[test]
    fn fused_drift_avx_matches_scalar() {
        let bx = PeriodicBox::new(10.0);
        let mut state = 987654321u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let n = 1001;
        let mut pos: Vec<DVec2> = (0..n).map(|_| DVec2::new(10.0 * next(), 5.0 * next() - 1.0)).collect();
        let mut vel: Vec<DVec2> = (0..n).map(|_| DVec2::new(next() - 0.5, next() - 0.5)).collect();
        let force: Vec<DVec2> = (0..n).map(|_| DVec2::new(next() - 0.5, next() - 0.5) * 100.0).collect();
        let mut ref_pos: Vec<DVec2> = pos.iter().map(|p| *p + DVec2::new(next() - 0.5, next() - 0.5)).collect();
        let edges = [0.0, -0.0, -1e-18, 1e-300, 10.0 - 1e-15, 9.999_999, 10.0, 10.5, -0.5, 25.0, -13.0];
        for (k, &x) in edges.iter().enumerate() {
            pos[3 * k] = DVec2::new(x, 1.0);
            vel[3 * k] = DVec2::ZERO;
            // Just beyond half the width from the reference, both ways round.
            ref_pos[3 * k + 1] = DVec2::new(pos[3 * k + 1].x + if k % 2 == 0 { 5.000_001 } else { -5.000_001 }, 0.0);
        }
        pos[40] = DVec2::new(f64::NAN, 1.0);
        vel[43] = DVec2::new(f64::INFINITY, 0.0);
        vel[47] = DVec2::new(0.0, f64::NAN);
        let omega: Vec<f64> = (0..n).map(|_| next() - 0.5).collect();
        let torque: Vec<f64> = (0..n).map(|_| next() - 0.5).collect();
        let mass: Vec<f64> = (0..n).map(|_| 0.5 + next()).collect();
        let inv_mass: Vec<f64> = mass.iter().map(|m| 1.0 / m).collect();
        let inv_inertia: Vec<f64> = mass.iter().map(|m| 2.0 / m).collect();
        for finite_only in [true, false] {
            for frictional in [false, true] {
                for (weight, pending) in [(None, false), (Some(1.0), false), (None, true), (Some(1.0), true)] {
                    let run = |simd: bool| {
                        let c = StepConsts { h: 0.05, dt: 0.1, damp: 0.0, pending, frictional, weight, simd };
                        let (mut p, mut v, mut vp) = (pos.clone(), vel.clone(), vec![DVec2::ZERO; n]);
                        let (mut w, mut f, mut t) = (omega.clone(), force.clone(), torque.clone());
                        if finite_only {
                            for k in [40, 43, 47] {
                                p[k] = DVec2::ONE;
                                v[k] = DVec2::ONE;
                            }
                        }
                        let r = RunArrays {
                            pos: &mut p,
                            vel: &mut v,
                            vel_pred: &mut vp,
                            omega: &mut w,
                            force: &mut f,
                            torque: &mut t,
                            inv_mass: &inv_mass,
                            inv_inertia: &inv_inertia,
                            mass: &mass,
                            ref_pos: &ref_pos,
                            fixed: None,
                        };
                        let m = kick_drift_slice(&bx, &c, r);
                        let bits2 =
                            |a: &[DVec2]| a.iter().flat_map(|d| [d.x.to_bits(), d.y.to_bits()]).collect::<Vec<_>>();
                        let bits = |a: &[f64]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        (m.0.to_bits(), m.1.to_bits(), bits2(&p), bits2(&v), bits2(&vp), bits2(&f), bits(&w), bits(&t))
                    };
                    let (simd, scalar) = (run(true), run(false));
                    assert!(
                        simd == scalar,
                        "AVX and scalar passes differ (finite {finite_only}, friction {frictional}, weight {weight:?}, pending {pending})"
                    );
                    assert_eq!(
                        f64::from_bits(scalar.0).is_nan(),
                        !finite_only,
                        "NaN displacement iff a disk is not finite"
                    );
                }
            }
        }
        assert!(pos.iter().zip(&vel).any(|(p, v)| !(0.0..10.0).contains(&(p.x + 0.1 * v.x))), "some disk must wrap");
    }
}
