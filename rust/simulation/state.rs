//! The state of a simulation: the particle arrays (structure of arrays, on
//! [`Simulation`]), what follows from the masses, radii and fixed flags
//! ([`Derived`]), the external loads, and every change of the state from outside
//! the step: velocities, spins, loads, new disks, export and import. Energies are
//! read here too. Everything in and out is in the user's numbering (the arrays are
//! kept in the engine's own order, see [`super::order`]). Imports the scene and the
//! error type; nothing of the force loops or the integrator.

use glam::DVec2;

use super::Simulation;
use super::integrate::{check_dt, stability};
use crate::error::Result;
use crate::invalid;
use crate::scene::{ContactParams, Scene};

/// The free disks' motion as a quench sees it ([`Simulation::quench_view`]).
pub(crate) struct QuenchView<'a> {
    pub vel: &'a mut [DVec2],
    pub omega: &'a mut [f64],
    pub force: &'a [DVec2],
    pub torque: &'a [f64],
    pub mass: &'a [f64],
    pub radius: &'a [f64],
    pub free_runs: &'a [(usize, usize)],
    pub frictional: bool,
    /// Which disks sleep (`None`: none; a sleeping disk is not mixed).
    pub asleep: Option<&'a [bool]>,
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

/// A full copy of the evolving state (see [`Simulation::export_state`]), in the
/// user's numbering.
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
    /// The engine's internal order (user ids by internal index), so that a
    /// continued run sums in the same order; `None` for an engine that keeps the
    /// given order, or a state from before the engine sorted.
    pub order: Option<Vec<u32>>,
}

/// What follows from the masses, radii and fixed flags: inverse masses, the runs
/// of free disks the integrator walks, the scales of the tolerances, the contact
/// time and the stability limit.
#[derive(Clone, Debug)]
pub(super) struct Derived {
    pub(super) inv_mass: Vec<f64>,
    pub(super) inv_inertia: Vec<f64>,
    /// Contiguous runs `[start, end)` of free disks.
    pub(super) free_runs: Vec<(usize, usize)>,
    /// The one run of every disk, for the integrator's general path.
    pub(super) every_run: [(usize, usize); 1],
    pub(super) n_free: usize,
    pub(super) mean_free_mass: f64,
    pub(super) mean_diameter: f64,
    /// Smallest radius of all disks (infinite without disks).
    pub(super) r_min: f64,
    pub(super) t_contact: f64,
    pub(super) dt_limit: f64,
}

impl Derived {
    /// The runs of disks the integrator walks: the free ones, or every disk when
    /// the fixed-disk skip is off (fixed ones have zero inverse mass).
    pub(super) fn walked(&self, skip_fixed: bool) -> &[(usize, usize)] {
        if skip_fixed { &self.free_runs } else { &self.every_run }
    }

    pub(super) fn of(p: &ContactParams, mass: &[f64], radius: &[f64], fixed: &[bool]) -> Self {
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
        // The means are summed in the order of the values, so that they do not
        // depend on the order of the disks.
        let mut free_mass: Vec<f64> = (0..n).filter(|&k| !fixed[k]).map(|k| mass[k]).collect();
        free_mass.sort_by(f64::total_cmp);
        let n_free = free_mass.len();
        let mean_free_mass = if n_free > 0 { free_mass.iter().sum::<f64>() / n_free as f64 } else { 1.0 };
        let mut diam: Vec<f64> = (0..n).filter(|&k| n_free == 0 || !fixed[k]).map(|k| 2.0 * radius[k]).collect();
        diam.sort_by(f64::total_cmp);
        let mean_diameter = if diam.is_empty() { 1.0 } else { diam.iter().sum::<f64>() / diam.len() as f64 };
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

    /// Makes this a copy of `src`, reusing its buffers (every field named).
    pub(super) fn copy_from(&mut self, src: &Derived) {
        let Derived {
            inv_mass,
            inv_inertia,
            free_runs,
            every_run,
            n_free,
            mean_free_mass,
            mean_diameter,
            r_min,
            t_contact,
            dt_limit,
        } = src;
        self.inv_mass.clone_from(inv_mass);
        self.inv_inertia.clone_from(inv_inertia);
        self.free_runs.clone_from(free_runs);
        (self.every_run, self.n_free, self.mean_free_mass, self.mean_diameter) =
            (*every_run, *n_free, *mean_free_mass, *mean_diameter);
        (self.r_min, self.t_contact, self.dt_limit) = (*r_min, *t_contact, *dt_limit);
    }

    pub(super) fn default_dt(&self) -> f64 {
        if self.t_contact.is_finite() { self.t_contact / 50.0 } else { 1.0 }
    }
}

impl Simulation {
    // ----- changing the state ----------------------------------------------------

    pub fn set_velocities(&mut self, v: &[DVec2]) -> Result<()> {
        if v.len() != self.len() {
            return Err(invalid!("velocities: got {} rows, expected one per disk ({})", v.len(), self.len()));
        }
        for (k, vk) in v.iter().enumerate() {
            if !vk.is_finite() {
                return Err(invalid!("velocities: disk {k} has non-finite velocity ({}, {})", vk.x, vk.y));
            }
            if self.fixed[self.internal(k)] && *vk != DVec2::ZERO {
                return Err(invalid!(
                    "velocities: disk {k} is fixed; its velocity must stay 0, got ({}, {})",
                    vk.x,
                    vk.y
                ));
            }
        }
        self.vel = self.in_internal_order(v);
        self.forces_stale = true;
        self.wake_all();
        Ok(())
    }

    pub fn set_omega(&mut self, w: &[f64]) -> Result<()> {
        if w.len() != self.len() {
            return Err(invalid!("omega: got {} values, expected one per disk ({})", w.len(), self.len()));
        }
        for (k, wk) in w.iter().enumerate() {
            if !wk.is_finite() || (self.fixed[self.internal(k)] && *wk != 0.0) {
                return Err(invalid!("omega: disk {k}: {wk} (must be finite, and 0 for fixed disks)"));
            }
        }
        self.omega = self.in_internal_order(w);
        self.forces_stale = true;
        self.wake_all();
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
            if self.fixed[self.internal(d)] {
                return Err(invalid!("apply_force: disk {d} is fixed; a force on it would have no effect"));
            }
            if !fk.is_finite() {
                return Err(invalid!("apply_force: disk {d}: force ({}, {}) must be finite", fk.x, fk.y));
            }
        }
        for (k, &d) in disks.iter().enumerate() {
            let fk = f[if f.len() == 1 { 0 } else { k }];
            let d = self.internal(d);
            self.wake_disk(d);
            self.loads.retain(|l| l.disk as usize != d);
            if fk != DVec2::ZERO {
                self.loads.push(Load { disk: d as u32, force: fk, t0: self.time, ramp: ramp_time });
            }
        }
        self.sort_loads();
        self.forces_stale = true;
        Ok(())
    }

    /// The loads in the order of the user's disk ids (which a resort keeps).
    fn sort_loads(&mut self) {
        let ids = &self.ids;
        self.loads.sort_by_key(|l| ids[l.disk as usize]);
    }

    /// Adds disks to a running simulation (at rest), e.g. for sequential
    /// deposition; returns the index of the first. The existing disks keep their
    /// indices and contact history; the new ones are sorted into the internal
    /// order. Fails, adding nothing, if a value is rejected or if the lighter new
    /// disks put the current step above the stability limit.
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
        let n0 = self.ids.len() as u32;
        self.ids.extend(n0..n0 + m as u32);
        self.slot.extend(n0..n0 + m as u32);
        self.radius = radius_all;
        self.mass = mass_all;
        self.fixed = fixed_all;
        self.d = d;
        self.sleep.extend(self.len());
        if self.sort {
            self.sort_geometrically();
        }
        self.rebuild();
        self.forces_stale = true;
        Ok(first)
    }

    /// Net forces of the last evaluation, as they stand (not brought up to date:
    /// see [`Simulation::net_forces`]), in internal order.
    pub(crate) fn last_forces(&self) -> &[DVec2] {
        &self.force
    }

    /// Net torques of the last evaluation, as they stand, in internal order.
    pub(crate) fn last_torques(&self) -> &[f64] {
        &self.torque
    }

    /// The velocities, spins and radii in internal order (the quench's residuals and
    /// sums walk them with [`Simulation::free_runs`]).
    pub(crate) fn motion(&self) -> (&[DVec2], &[f64], &[f64]) {
        (&self.vel, &self.omega, &self.radius)
    }

    /// A quench's velocity mixing on the free disks (FIRE): `v ← keep v + mix F`
    /// and, with friction, `ω ← keep ω + mix τ/R²`. The forces stay those of the
    /// last evaluation, as the quench acts between two steps on the step's forces
    /// (unlike [`Simulation::set_velocities`], which makes them stale).
    pub(crate) fn mix_velocities(&mut self, keep: f64, mix: f64) {
        let frictional = self.frictional;
        if self.sleep.on() {
            // The awake disks only: a sleeping one stays at rest.
            self.awake_runs_now();
            let Self { vel, omega, force, torque, radius, sleep, .. } = self;
            for &(s, e) in sleep.runs() {
                for k in s..e {
                    vel[k] = vel[k] * keep + force[k] * mix;
                    if frictional {
                        let r2 = radius[k] * radius[k];
                        omega[k] = omega[k] * keep + torque[k] / r2 * mix;
                    }
                }
            }
            return;
        }
        for &(s, e) in &self.d.free_runs {
            for k in s..e {
                self.vel[k] = self.vel[k] * keep + self.force[k] * mix;
                if frictional {
                    let r2 = self.radius[k] * self.radius[k];
                    self.omega[k] = self.omega[k] * keep + self.torque[k] / r2 * mix;
                }
            }
        }
    }

    /// Stops every free disk (`v = 0`, `ω = 0`): a quench's restart. The forces are
    /// then stale: the next evaluation is of the stopped state, whose dashpots carry
    /// nothing. (Kept, the last evaluation's dashpot forces would stand for motion
    /// that was stopped, and a residual check right after a restart could pass on a
    /// state whose forces at rest are above the tolerance.)
    pub(crate) fn stop_free_disks(&mut self) {
        for &(s, e) in &self.d.free_runs {
            for k in s..e {
                self.vel[k] = DVec2::ZERO;
                self.omega[k] = 0.0;
            }
        }
        self.forces_stale = true;
    }

    /// A quench's view of the free disks' motion: their velocities and spins to
    /// change, with the forces of the last evaluation, the masses and the radii to
    /// read (FIRE's variants, see [`crate::relax`]). The forces stay those of the
    /// last evaluation, as in [`Simulation::mix_velocities`].
    pub(crate) fn quench_view(&mut self) -> QuenchView<'_> {
        QuenchView {
            asleep: self.sleep.flags(),
            vel: &mut self.vel,
            omega: &mut self.omega,
            force: &self.force,
            torque: &self.torque,
            mass: &self.mass,
            radius: &self.radius,
            free_runs: &self.d.free_runs,
            frictional: self.frictional,
        }
    }

    /// Moves every free disk back by `h v` (FIRE 2.0's correction on `P <= 0`), into
    /// the box; the forces are then stale, and the neighbour list is rebuilt if a disk
    /// is now more than half the skin from where it was at the last build (the
    /// list's exactness condition, as after a drift).
    pub(crate) fn step_back(&mut self, h: f64) {
        let mut max2: f64 = 0.0;
        for &(s, e) in &self.d.free_runs {
            for k in s..e {
                let x = self.pos[k] - self.vel[k] * h;
                self.pos[k] = DVec2::new(self.bx.wrap_x(x.x), x.y);
                max2 = max2.max(self.bx.delta(self.pos[k], self.ref_pos[k]).length_squared());
            }
        }
        if max2 > 0.25 * self.skin * self.skin || !self.skips.rebuild {
            self.rebuild();
        }
        self.forces_stale = true;
    }

    /// The time at which every load is fully applied.
    pub fn loads_complete_at(&self) -> f64 {
        self.loads.iter().map(|l| l.t0 + l.ramp).fold(f64::NEG_INFINITY, f64::max)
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

    /// Every array needed to continue bit-identically, as used by save/load, in the
    /// user's numbering, with the internal order.
    pub fn export_state(&self) -> StateArrays {
        StateArrays {
            pos: self.positions(),
            vel: self.velocities(),
            omega: self.omega(),
            force: self.in_user_order(&self.force),
            torque: self.in_user_order(&self.torque),
            history: self.history_of(|p| p.xi != 0.0),
            loads: self.loads(),
            time: self.time,
            step: self.step,
            forces_stale: self.forces_stale,
            order: self.sort.then(|| self.ids.clone()),
        }
    }

    /// `(i, j, ξ)` of the candidate pairs that pass `keep`, on the user's ids with
    /// `i < j`, sorted.
    pub(super) fn history_of(&self, keep: impl Fn(&crate::contact::Pair) -> bool) -> Vec<(u32, u32, f64)> {
        let mut h: Vec<(u32, u32, f64)> = self
            .pairs
            .iter()
            .filter(|p| keep(p))
            .map(|p| {
                let (a, b) = (self.ids[p.i as usize], self.ids[p.j as usize]);
                (a.min(b), a.max(b), p.xi)
            })
            .collect();
        h.sort_unstable_by_key(|h| (h.0, h.1));
        h
    }

    /// Restores a state exported from a simulation of the same scene and options.
    /// Every array and id is checked first (lengths, finite values, disk ids in
    /// range, loads on free disks, history on pairs `i < j` that are not both
    /// fixed, the internal order a permutation of the disks): on an error nothing
    /// has changed, and the message names the field. An engine that sorts takes the
    /// state's internal order (and keeps its own without one).
    pub fn import_state(&mut self, s: StateArrays) -> Result<()> {
        let n = self.len();
        let lens = [
            ("positions", s.pos.len()),
            ("velocities", s.vel.len()),
            ("omega", s.omega.len()),
            ("force", s.force.len()),
        ];
        for (name, len) in lens.into_iter().chain([("torque", s.torque.len())]) {
            if len != n {
                return Err(invalid!("{name}: {len} rows, but the scene has {n} disks (one row per disk)"));
            }
        }
        if let Some(k) = (0..n).find(|&k| !(s.pos[k].is_finite() && s.vel[k].is_finite() && s.omega[k].is_finite())) {
            return Err(invalid!(
                "disk {k}: position ({}, {}), velocity ({}, {}), omega {}: must be finite",
                s.pos[k].x,
                s.pos[k].y,
                s.vel[k].x,
                s.vel[k].y,
                s.omega[k]
            ));
        }
        let id_range = |field: &str, k: usize, id: u32| {
            if id as usize >= n {
                Err(invalid!("{field}[{k}] = {id}: no such disk (the scene has {n}, ids 0 to {})", n.saturating_sub(1)))
            } else {
                Ok(id as usize)
            }
        };
        for (k, l) in s.loads.iter().enumerate() {
            let d = id_range("load_disk", k, l.disk)?;
            if self.fixed[self.internal(d)] {
                return Err(invalid!("load_disk[{k}] = {d}: disk {d} is fixed; a load needs a free disk"));
            }
            if !(l.force.is_finite() && l.t0.is_finite() && l.ramp.is_finite() && l.ramp >= 0.0) {
                return Err(invalid!(
                    "load {k} on disk {d}: force ({}, {}), t0 {}, ramp {}: must be finite, the ramp >= 0",
                    l.force.x,
                    l.force.y,
                    l.t0,
                    l.ramp
                ));
            }
        }
        for (k, h) in s.history.iter().enumerate() {
            let (i, j) = (id_range("history_i", k, h.0)?, id_range("history_j", k, h.1)?);
            if i >= j {
                return Err(invalid!("history_i[{k}], history_j[{k}] = ({i}, {j}): a pair is stored with i < j"));
            }
            if self.fixed[self.internal(i)] && self.fixed[self.internal(j)] {
                return Err(invalid!(
                    "history_i[{k}], history_j[{k}] = ({i}, {j}): both disks are fixed, which never touch"
                ));
            }
            if !h.2.is_finite() {
                return Err(invalid!("history_xi[{k}] = {}: must be finite", h.2));
            }
        }
        if let Some(order) = &s.order {
            let mut seen = vec![false; n];
            if order.len() != n {
                return Err(invalid!("order: {} ids, but the scene has {n} disks (one per disk)", order.len()));
            }
            for (k, &u) in order.iter().enumerate() {
                let u = id_range("order", k, u)?;
                if std::mem::replace(&mut seen[u], true) {
                    return Err(invalid!("order[{k}] = {u}: disk {u} appears twice (the order is a permutation)"));
                }
            }
        }
        self.pairs.clear();
        if let (Some(order), true) = (&s.order, self.sort) {
            // Internal disk k is to be user disk order[k], now at slot[order[k]].
            let perm: Vec<u32> = order.iter().map(|&u| self.slot[u as usize]).collect();
            self.permute(&perm);
        }
        self.pos = self.in_internal_order(&s.pos);
        self.vel = self.in_internal_order(&s.vel);
        self.omega = self.in_internal_order(&s.omega);
        self.force = self.in_internal_order(&s.force);
        self.torque = self.in_internal_order(&s.torque);
        self.loads = s.loads.iter().map(|l| Load { disk: self.slot[l.disk as usize], ..*l }).collect();
        self.sort_loads();
        self.time = s.time;
        self.step = s.step;
        self.wake_all();
        self.rebuild();
        let mut hist: Vec<(u32, u32, f64)> = s
            .history
            .iter()
            .map(|&(i, j, xi)| {
                let (a, b) = (self.slot[i as usize], self.slot[j as usize]);
                (a.min(b), a.max(b), xi)
            })
            .collect();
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
        self.forces_stale = s.forces_stale;
        Ok(())
    }
}
