//! Reaching the numerically static state (SPEC section 3).
//!
//! The run stops when, over all free disks, `max |F| < tol_force <m> g`,
//! `max |τ|/R < tol_force <m> g`, `max |v| < tol_velocity sqrt(g <d>)` and
//! `max |ω| R < tol_velocity sqrt(g <d>)`, on `hold` consecutive checks, and every
//! ramped load is fully applied. `<m>` and `<d>` are the mean mass and diameter of
//! the free disks; without gravity, `g = 1` in these scales.
//!
//! The dissipation that gets there is an explicit choice ([`Method`]):
//! - `Fire` (default): the FIRE quench of Bitzek et al. (2006) on the translational
//!   and rotational degrees of freedom together (rotations as `ω R` against `τ/R`),
//!   on top of the contact dashpots, with the step allowed to grow to `2 Δt`.
//! - `LocalDamping(α)`: Cundall's local damping, `F − α |F| sign(v)` per component.
//! - `Viscous`: the contact dashpots alone (the physical dynamics).
//!
//! Frictional statics depend on the path: each method ends in a slightly different
//! static packing with slightly different forces.

use crate::error::Result;
use crate::invalid;
use crate::simulation::{PACKING_LIMIT_FRACTION, Simulation};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    Fire,
    LocalDamping(f64),
    Viscous,
}

impl Method {
    pub fn name(&self) -> &'static str {
        match self {
            Method::Fire => "fire",
            Method::LocalDamping(_) => "local",
            Method::Viscous => "viscous",
        }
    }
}

/// FIRE parameters (Bitzek et al. 2006, their recommended values; `dt_max` as a
/// multiple of the simulation's step: 2 measured stable on dense packings, 5 blew up).
/// The step never grows past half the two-body stability limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FireParams {
    pub dt_max_factor: f64,
    pub n_min: u32,
    pub f_inc: f64,
    pub f_dec: f64,
    pub alpha_start: f64,
    pub f_alpha: f64,
}

impl Default for FireParams {
    fn default() -> Self {
        Self { dt_max_factor: 2.0, n_min: 5, f_inc: 1.1, f_dec: 0.5, alpha_start: 0.1, f_alpha: 0.99 }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct RelaxOptions {
    pub tol_force: f64,
    pub tol_velocity: f64,
    pub max_steps: u64,
    pub method: Method,
    /// Steps between two checks of the residuals.
    pub check_every: u64,
    /// Consecutive passing checks required.
    pub hold: u32,
    pub fire: FireParams,
}

impl Default for RelaxOptions {
    fn default() -> Self {
        Self {
            tol_force: 1e-4,
            tol_velocity: 1e-5,
            max_steps: 10_000_000,
            method: Method::Fire,
            check_every: 10,
            hold: 3,
            fire: FireParams::default(),
        }
    }
}

/// The largest residuals over the free disks, in the units of the tolerances.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Residuals {
    pub max_force: f64,
    pub max_torque: f64,
    pub max_velocity: f64,
    pub max_omega: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RelaxReport {
    pub steps: u64,
    pub converged: bool,
    pub residuals: Residuals,
    pub method: Method,
    pub rebuilds: u64,
}

/// Residuals of the current state (forces from the last evaluation).
pub fn residuals(sim: &mut Simulation) -> Result<Residuals> {
    let g = if sim.gravity() != 0.0 { sim.gravity().abs() } else { 1.0 };
    let fscale = sim.mean_free_mass() * g;
    let vscale = (g * sim.mean_diameter()).sqrt();
    sim.net_forces()?;
    let mut r = Residuals::default();
    let (f, t, v, w, rad) = (sim.last_forces(), sim.last_torques(), sim.velocities(), sim.omega(), sim.radius());
    for &(s, e) in sim.free_runs() {
        for k in s..e {
            r.max_force = r.max_force.max(f[k].length());
            r.max_torque = r.max_torque.max(t[k].abs() / rad[k]);
            r.max_velocity = r.max_velocity.max(v[k].length());
            r.max_omega = r.max_omega.max(w[k].abs() * rad[k]);
        }
    }
    r.max_force /= fscale;
    r.max_torque /= fscale;
    r.max_velocity /= vscale;
    r.max_omega /= vscale;
    Ok(r)
}

/// A relaxation in progress; it can be advanced in chunks (so that a caller can
/// report progress and stop cleanly) and keeps FIRE's state between them.
pub struct Relaxer {
    opts: RelaxOptions,
    dt0: f64,
    alpha: f64,
    n_positive: u32,
    steps: u64,
    passed: u32,
    last: Residuals,
    done: bool,
    converged: bool,
    rebuilds0: u64,
}

impl Relaxer {
    pub fn new(sim: &Simulation, opts: RelaxOptions) -> Result<Self> {
        for (name, v) in [("tol_force", opts.tol_force), ("tol_velocity", opts.tol_velocity)] {
            if !v.is_finite() || v <= 0.0 {
                return Err(invalid!("{name} = {v}: must be a finite number > 0"));
            }
        }
        if opts.check_every == 0 || opts.hold == 0 {
            return Err(invalid!("check_every and hold must be >= 1"));
        }
        if let Method::LocalDamping(a) = opts.method {
            if !(0.0..1.0).contains(&a) {
                return Err(invalid!("local damping alpha = {a}: must be in [0, 1)"));
            }
        }
        let f = opts.fire;
        if !(f.dt_max_factor >= 1.0 && f.f_inc > 1.0 && f.f_dec > 0.0 && f.f_dec < 1.0) {
            return Err(invalid!("FIRE parameters out of range: {f:?}"));
        }
        Ok(Self {
            alpha: opts.fire.alpha_start,
            opts,
            dt0: sim.dt(),
            n_positive: 0,
            steps: 0,
            passed: 0,
            last: Residuals::default(),
            done: false,
            converged: false,
            rebuilds0: sim.rebuild_count(),
        })
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }
    pub fn done(&self) -> bool {
        self.done
    }
    pub fn last_residuals(&self) -> Residuals {
        self.last
    }
    pub fn max_steps(&self) -> u64 {
        self.opts.max_steps
    }

    /// Advances by at most `chunk` steps; returns true once finished (converged or
    /// out of steps). On an instability the simulation is rolled back to its
    /// state at the start of this chunk.
    pub fn advance(&mut self, sim: &mut Simulation, chunk: u64) -> Result<bool> {
        if self.done {
            return Ok(true);
        }
        let backup = sim.clone();
        let mark = sim.energy_mark();
        // A chunk is one period of the energy balance (`Simulation::run`'s check).
        match self.advance_inner(sim, chunk).and_then(|d| sim.check_energy(&mark).map(|()| d)) {
            Ok(d) => Ok(d),
            Err(e) => {
                *sim = backup;
                sim.set_dt_unchecked(self.dt0);
                self.done = true;
                Err(e)
            }
        }
    }

    fn advance_inner(&mut self, sim: &mut Simulation, chunk: u64) -> Result<bool> {
        let damp = match self.opts.method {
            Method::LocalDamping(a) => a,
            _ => 0.0,
        };
        let loads_done_at = sim.loads_complete_at();
        if sim.n_free() == 0 {
            // Nothing can move: static as it stands, without a step.
            self.converged = true;
            self.finish(sim);
            return Ok(true);
        }
        for _ in 0..chunk {
            if self.steps >= self.opts.max_steps {
                self.finish(sim);
                return Ok(true);
            }
            sim.step_once(damp)?;
            self.steps += 1;
            if self.opts.method == Method::Fire {
                self.fire_update(sim);
            }
            if self.steps % self.opts.check_every == 0 {
                self.last = residuals(sim)?;
                let r = self.last;
                let ok = r.max_force < self.opts.tol_force
                    && r.max_torque < self.opts.tol_force
                    && r.max_velocity < self.opts.tol_velocity
                    && r.max_omega < self.opts.tol_velocity
                    && sim.time() >= loads_done_at;
                self.passed = if ok { self.passed + 1 } else { 0 };
                if self.passed >= self.opts.hold {
                    self.converged = true;
                    self.finish(sim);
                    return Ok(true);
                }
            }
        }
        Ok(false)
    }

    fn finish(&mut self, sim: &mut Simulation) {
        sim.set_dt_unchecked(self.dt0);
        if let Ok(r) = residuals(sim) {
            self.last = r;
        }
        self.done = true;
    }

    /// Ends the relaxation early (e.g. on Ctrl-C): restores the step.
    pub fn abort(&mut self, sim: &mut Simulation) {
        self.finish(sim);
    }

    pub fn report(&self, sim: &Simulation) -> RelaxReport {
        RelaxReport {
            steps: self.steps,
            converged: self.converged,
            residuals: self.last,
            method: self.opts.method,
            rebuilds: sim.rebuild_count() - self.rebuilds0,
        }
    }

    /// FIRE's velocity mixing and step adaptation, after a completed step.
    /// Sums run serially in index order: deterministic for any thread count.
    fn fire_update(&mut self, sim: &mut Simulation) {
        let fp = self.opts.fire;
        let (mut p, mut v2, mut f2) = (0.0, 0.0, 0.0);
        let frictional = sim.frictional();
        let (force, torque, vel, omega, radius) =
            (sim.last_forces(), sim.last_torques(), sim.velocities(), sim.omega(), sim.radius());
        for &(s, e) in sim.free_runs() {
            for k in s..e {
                let (f, v) = (force[k], vel[k]);
                p += f.dot(v);
                v2 += v.length_squared();
                f2 += f.length_squared();
                if frictional {
                    let r = radius[k];
                    p += torque[k] * omega[k];
                    v2 += (omega[k] * r).powi(2);
                    f2 += (torque[k] / r).powi(2);
                }
            }
        }
        if p > 0.0 {
            if f2 > 0.0 {
                let mix = self.alpha * (v2 / f2).sqrt();
                sim.mix_velocities(1.0 - self.alpha, mix);
            }
            self.n_positive += 1;
            if self.n_positive > fp.n_min {
                // Never past the packing's share of the two-body stability limit
                // (unless the step itself is): dense packings, stiffer than one contact, were measured
                // unstable between 0.5 and 0.7 of it (tests/stress.rs).
                let cap = (self.dt0 * fp.dt_max_factor).min((PACKING_LIMIT_FRACTION * sim.dt_limit()).max(self.dt0));
                let dt = (sim.dt() * fp.f_inc).min(cap);
                sim.set_dt_unchecked(dt);
                self.alpha *= fp.f_alpha;
            }
        } else if p < 0.0 {
            sim.stop_free_disks();
            sim.set_dt_unchecked(sim.dt() * fp.f_dec);
            self.alpha = fp.alpha_start;
            self.n_positive = 0;
        }
    }
}

/// Runs a relaxation to the end in one call.
pub fn relax(sim: &mut Simulation, opts: RelaxOptions) -> Result<RelaxReport> {
    let mut r = Relaxer::new(sim, opts)?;
    while !r.advance(sim, 10_000)? {}
    Ok(r.report(sim))
}
