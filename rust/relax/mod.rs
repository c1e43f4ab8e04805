//! Reaching the numerically static state: every free disk's force, torque, velocity and spin below the tolerances, held for a few checks.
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
//!   on top of the contact dashpots, with the step allowed to grow to `2 Δt`: a full
//!   velocity-Verlet step, then the velocity mixing and the step adaptation.
//! - `Fire2`: FIRE 2.0 (Guénolé et al., Comput. Mater. Sci. 175, 109584 (2020)) on the
//!   same degrees of freedom: the power `P = F·v` is taken before the step, the
//!   mixing acts inside the step (on the half-kicked velocities, before the drift), on
//!   `P <= 0` the disks move back half a step and stop, the step grows only
//!   `n_min` steps after the last `P <= 0` and is neither cut nor `alpha` reset during
//!   the first `n_min` steps (the initial delay), and it never falls below `dt_min`.
//! - `LocalDamping(α)`: Cundall's local damping, `F − α |F| sign(v)` per component.
//! - `Viscous`: the contact dashpots alone (the physical dynamics).
//!
//! Frictional statics depend on the path: each method ends in a slightly different
//! static packing with slightly different forces.

use crate::error::Result;
use crate::invalid;
use crate::simulation::{PACKING_LIMIT_FRACTION, QuenchView, Simulation, SleepCounters, SleepParams};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    Fire,
    Fire2,
    LocalDamping(f64),
    Viscous,
}

impl Method {
    pub fn name(&self) -> &'static str {
        match self {
            Method::Fire => "fire",
            Method::Fire2 => "fire2",
            Method::LocalDamping(_) => "local",
            Method::Viscous => "viscous",
        }
    }
}

/// FIRE parameters; steps as multiples of the simulation's step `Δt`.
/// `dt_max_factor` 2 was measured stable on dense packings, 5 blew up; the step
/// also never grows past half the two-body stability limit. `n_min`: for `Fire`,
/// consecutive steps with `P > 0` before the step grows; for `Fire2`, steps since
/// the last `P <= 0` (their `N_delay`), and the length of the initial delay.
/// `dt_min_factor`, `half_step_back` and `initial_delay` act in `Fire2` only.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FireParams {
    pub dt_max_factor: f64,
    pub n_min: u32,
    pub f_inc: f64,
    pub f_dec: f64,
    pub alpha_start: f64,
    pub f_alpha: f64,
    pub dt_min_factor: f64,
    pub half_step_back: bool,
    pub initial_delay: bool,
    /// While the whole moves downhill (`P > 0`), a disk that moves against its own
    /// force and torque stops instead of being mixed.
    pub stop_uphill: bool,
    /// Each disk's velocity turns towards its own force with its own speed
    /// (`alpha |v_k| F_k/|F_k|`) instead of the whole's (`alpha |v| F_k/|F|`).
    pub per_disk_mixing: bool,
}

impl FireParams {
    /// Bitzek et al. (2006), their recommended values.
    pub fn bitzek() -> Self {
        Self {
            dt_max_factor: 2.0,
            n_min: 5,
            f_inc: 1.1,
            f_dec: 0.5,
            alpha_start: 0.1,
            f_alpha: 0.99,
            dt_min_factor: 0.0,
            half_step_back: false,
            initial_delay: false,
            stop_uphill: false,
            per_disk_mixing: false,
        }
    }

    /// Guénolé et al. (2020), their recommended values (`N_delay` 20, `alpha_start`
    /// 0.25, `dt_min` 0.02 `Δt`), except the largest step: theirs, `10 Δt`, is far past
    /// a dense packing's stability; it stays at `2 Δt`.
    pub fn guenole() -> Self {
        Self {
            dt_max_factor: 2.0,
            n_min: 20,
            f_inc: 1.1,
            f_dec: 0.5,
            alpha_start: 0.25,
            f_alpha: 0.99,
            dt_min_factor: 0.02,
            half_step_back: true,
            initial_delay: true,
            stop_uphill: false,
            per_disk_mixing: false,
        }
    }

    /// The recommended parameters of a method (Bitzek's for the others, unused).
    pub fn of(method: Method) -> Self {
        match method {
            Method::Fire2 => Self::guenole(),
            _ => Self::bitzek(),
        }
    }
}

impl Default for FireParams {
    fn default() -> Self {
        Self::bitzek()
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
    /// FIRE's parameters; `None`: the method's own (`FireParams::of`).
    pub fire: Option<FireParams>,
    /// Keep the residuals, step and FIRE state of every check ([`Relaxer::trace`]).
    pub trace: bool,
    /// Put disks at rest to sleep during the relaxation (`None`: none sleeps).
    pub sleep: Option<RelaxSleep>,
}

/// Sleeping during a relaxation (see [`crate::simulation::SleepParams`]), with
/// thresholds tied to the tolerances and tightened in stages. Stage `s` has the
/// force threshold `t_s` (in `<m> g`; `stages`, then `tol_force` last) and the speed
/// threshold `t_s tol_velocity / tol_force`: a disk sleeps below `sleep_fraction` of
/// both for `window` steps and wakes above `wake_fraction` of the force threshold.
/// The relaxation moves to the next stage at the first check at which every free
/// disk is below the stage's thresholds; the disks asleep whose force is above the
/// new wake threshold wake then. A sleeping disk has no motion and (the last stage's
/// `wake_fraction` below 1) a force below the tolerance: the static criterion,
/// checked on every disk, holds for it.
#[derive(Clone, Debug, PartialEq)]
pub struct RelaxSleep {
    /// Force thresholds of the stages before the tolerance's, decreasing; those not
    /// above `tol_force` are left out.
    pub stages: Vec<f64>,
    pub sleep_fraction: f64,
    pub wake_fraction: f64,
    pub window: u32,
    /// See [`SleepParams::wake_sliding`].
    pub wake_sliding: bool,
}

impl Default for RelaxSleep {
    fn default() -> Self {
        Self { stages: vec![], sleep_fraction: 0.5, wake_fraction: 0.9, window: 20, wake_sliding: false }
    }
}

impl RelaxSleep {
    fn validate(&self) -> Result<()> {
        let ok = self.stages.iter().all(|t| t.is_finite() && *t > 0.0)
            && self.stages.windows(2).all(|w| w[1] < w[0])
            && self.sleep_fraction > 0.0
            && self.sleep_fraction <= self.wake_fraction
            && self.wake_fraction < 1.0
            && self.window >= 1;
        if !ok {
            return Err(invalid!(
                "sleep: {self:?}; need decreasing stage thresholds > 0, 0 < sleep_fraction <= wake_fraction < 1 \
                 and a window of at least 1 step"
            ));
        }
        Ok(())
    }

    /// The stages' force thresholds, the tolerance's last.
    fn thresholds(&self, tol_force: f64) -> Vec<f64> {
        let mut t: Vec<f64> = self.stages.iter().copied().filter(|&t| t > tol_force).collect();
        t.push(tol_force);
        t
    }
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
            fire: None,
            trace: false,
            sleep: None,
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

/// One check of a traced relaxation: after `step` steps, at simulated `time`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TraceRow {
    pub step: u64,
    pub time: f64,
    /// The step in use, in units of the simulation's own step.
    pub dt_factor: f64,
    pub alpha: f64,
    /// `P <= 0` events (FIRE's restarts) so far.
    pub restarts: u64,
    pub residuals: Residuals,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RelaxReport {
    pub steps: u64,
    pub converged: bool,
    pub residuals: Residuals,
    pub method: Method,
    pub rebuilds: u64,
    /// FIRE's `P <= 0` events.
    pub restarts: u64,
    /// Steps, awake disk-steps, evaluated pairs, sleeps and wakes of the relaxation.
    pub counters: SleepCounters,
}

/// Residuals of the current state (forces from the last evaluation).
///
/// The largest force and speed are the square roots of the largest squared norms:
/// the square root is correctly rounded and monotonic, so this is the largest of
/// the norms bit for bit, for one root instead of one per disk.
pub fn residuals(sim: &mut Simulation) -> Result<Residuals> {
    let g = if sim.gravity() != 0.0 { sim.gravity().abs() } else { 1.0 };
    let fscale = sim.mean_free_mass() * g;
    let vscale = (g * sim.mean_diameter()).sqrt();
    sim.update_forces()?;
    let (f, t) = (sim.last_forces(), sim.last_torques());
    let (v, w, rad) = sim.motion();
    let (mut f2, mut torque, mut v2, mut omega) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for &(s, e) in sim.free_runs() {
        for k in s..e {
            f2 = f2.max(f[k].length_squared());
            torque = torque.max(t[k].abs() / rad[k]);
            v2 = v2.max(v[k].length_squared());
            omega = omega.max(w[k].abs() * rad[k]);
        }
    }
    Ok(Residuals {
        max_force: f2.sqrt() / fscale,
        max_torque: torque / fscale,
        max_velocity: v2.sqrt() / vscale,
        max_omega: omega / vscale,
    })
}

/// A relaxation in progress; it can be advanced in chunks (so that a caller can
/// report progress and stop cleanly) and keeps FIRE's state between them.
pub struct Relaxer {
    opts: RelaxOptions,
    fire: FireParams,
    dt0: f64,
    alpha: f64,
    /// `Fire`: consecutive steps with `P > 0`; `Fire2`: steps since the last `P <= 0`.
    n_positive: u32,
    restarts: u64,
    trace: Vec<TraceRow>,
    steps: u64,
    passed: u32,
    last: Residuals,
    done: bool,
    converged: bool,
    rebuilds0: u64,
    /// The power of the state, where the last step's fused pass found it.
    power: Option<(f64, f64, f64)>,
    /// Each step's passes fused (the default); off: the separate passes, the
    /// reference of the tests (the same bits).
    fused: bool,
    /// Sleeping: the stages' force thresholds, the stage now, and the simulation's
    /// own thresholds (restored at the end); `None` until the first step.
    stages: Vec<f64>,
    stage: usize,
    own_sleep: Option<Option<SleepParams>>,
    counters0: SleepCounters,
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
        if let Some(s) = &opts.sleep {
            s.validate()?;
        }
        if let Method::LocalDamping(a) = opts.method {
            if !(0.0..1.0).contains(&a) {
                return Err(invalid!("local damping alpha = {a}: must be in [0, 1)"));
            }
        }
        let f = opts.fire.unwrap_or(FireParams::of(opts.method));
        let ok = f.dt_max_factor >= 1.0
            && f.dt_max_factor.is_finite()
            && f.f_inc >= 1.0
            && f.f_inc.is_finite()
            && f.f_dec > 0.0
            && f.f_dec <= 1.0
            && (0.0..1.0).contains(&f.alpha_start)
            && f.f_alpha > 0.0
            && f.f_alpha <= 1.0
            && (0.0..=1.0).contains(&f.dt_min_factor);
        if !ok {
            return Err(invalid!(
                "FIRE parameters out of range: {f:?}; need dt_max_factor >= 1, f_inc >= 1, 0 < f_dec <= 1, \
                 0 <= alpha_start < 1, 0 < f_alpha <= 1, 0 <= dt_min_factor <= 1"
            ));
        }
        let stages = opts.sleep.as_ref().map(|s| s.thresholds(opts.tol_force)).unwrap_or_default();
        Ok(Self {
            alpha: f.alpha_start,
            fire: f,
            opts,
            dt0: sim.dt(),
            n_positive: 0,
            restarts: 0,
            trace: vec![],
            steps: 0,
            passed: 0,
            last: Residuals::default(),
            done: false,
            converged: false,
            rebuilds0: sim.rebuild_count(),
            power: None,
            fused: true,
            stages,
            stage: 0,
            own_sleep: None,
            counters0: sim.sleep_counters(),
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
    /// The checks so far, if the options asked for a trace.
    pub fn trace(&self) -> &[TraceRow] {
        &self.trace
    }

    /// Advances by at most `chunk` steps; returns true once finished (converged or
    /// out of steps). On an instability the simulation is rolled back to its
    /// state at the start of this chunk.
    pub fn advance(&mut self, sim: &mut Simulation, chunk: u64) -> Result<bool> {
        if self.done {
            return Ok(true);
        }
        let backup = sim.checkpoint();
        let mark = sim.energy_mark();
        // A chunk is one period of the energy balance (`Simulation::run`'s check).
        let result = sim.entered(|sim| self.advance_inner(sim, chunk).and_then(|d| sim.check_energy(&mark).map(|_| d)));
        sim.end_chunk(backup, result.is_ok());
        match result {
            Ok(d) => Ok(d),
            Err(e) => {
                sim.set_dt_unchecked(self.dt0);
                self.restore_sleep(sim);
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
        if self.own_sleep.is_none() {
            self.own_sleep = Some(sim.sleep_params());
            if self.opts.sleep.is_some() {
                sim.set_sleep(Some(self.stage_params()))?;
            }
        }
        let sleeping = sim.sleep_params().is_some();
        if sim.n_free() == 0 {
            // Nothing can move: static as it stands, without a step.
            self.converged = true;
            self.finish(sim);
            return Ok(true);
        }
        // Local damping and the dashpots leave each step's second half-kick to the
        // next step's pass (as `Simulation::run`), done before a check and at the end.
        let deferred = matches!(self.opts.method, Method::LocalDamping(_) | Method::Viscous) && self.fused && !sleeping;
        let mut pending = false;
        let kick = |sim: &mut Simulation, pending: &mut bool| {
            if std::mem::take(pending) {
                sim.kick(0.5 * sim.dt(), damp);
            }
        };
        // The power of the state as it stands, known from the last step's fused pass
        // (the state is the caller's between chunks: found afresh).
        self.power = None;
        // Where FIRE's mixing already did the sleep check (in the same pass).
        let mut settled: Option<bool> = None;
        for _ in 0..chunk {
            if self.steps >= self.opts.max_steps {
                kick(sim, &mut pending);
                self.finish(sim);
                return Ok(true);
            }
            match self.opts.method {
                Method::Fire => {
                    let pw = if self.fused {
                        sim.step_power()?
                    } else {
                        sim.step_once(0.0)?;
                        sim.power()
                    };
                    self.steps += 1;
                    settled = self.fire_update(sim, pw);
                }
                Method::Fire2 => {
                    self.fire2_before_step(sim)?;
                    if self.fused {
                        self.power = Some(sim.step_power()?);
                    } else {
                        sim.step_once(0.0)?;
                    }
                    self.steps += 1;
                }
                _ if deferred => {
                    sim.step_deferred(damp, pending)?;
                    pending = true;
                    self.steps += 1;
                }
                _ => {
                    sim.step_once(damp)?;
                    self.steps += 1;
                }
            }
            let fell = match settled.take() {
                Some(fell) => fell,
                None => sleeping && sim.settle(),
            };
            if fell {
                // Disks stopped: the power of the state is to be found again.
                self.power = None;
            }
            if self.steps % self.opts.check_every == 0 {
                kick(sim, &mut pending);
                self.last = residuals(sim)?;
                let r = self.last;
                if self.opts.trace {
                    self.trace.push(TraceRow {
                        step: self.steps,
                        time: sim.time(),
                        dt_factor: sim.dt() / self.dt0,
                        alpha: self.alpha,
                        restarts: self.restarts,
                        residuals: r,
                    });
                }
                let ok = r.max_force < self.opts.tol_force
                    && r.max_torque < self.opts.tol_force
                    && r.max_velocity < self.opts.tol_velocity
                    && r.max_omega < self.opts.tol_velocity
                    && sim.time() >= loads_done_at;
                self.passed = if ok { self.passed + 1 } else { 0 };
                if self.stage + 1 < self.stages.len() {
                    let t = self.stages[self.stage];
                    let tv = t * self.opts.tol_velocity / self.opts.tol_force;
                    if r.max_force < t && r.max_torque < t && r.max_velocity < tv && r.max_omega < tv {
                        self.stage += 1;
                        sim.set_sleep(Some(self.stage_params()))?;
                    }
                }
                if self.passed >= self.opts.hold {
                    self.converged = true;
                    self.finish(sim);
                    return Ok(true);
                }
            }
        }
        kick(sim, &mut pending);
        Ok(false)
    }

    /// The sleeping thresholds of the stage now.
    fn stage_params(&self) -> SleepParams {
        let s = self.opts.sleep.as_ref().expect("sleeping");
        let t = self.stages[self.stage];
        let tv = t * self.opts.tol_velocity / self.opts.tol_force;
        SleepParams {
            force: s.sleep_fraction * t,
            velocity: s.sleep_fraction * tv,
            window: s.window,
            wake: s.wake_fraction * t,
            wake_sliding: s.wake_sliding,
        }
    }

    /// Gives the simulation its own sleeping thresholds back.
    fn restore_sleep(&mut self, sim: &mut Simulation) {
        if let Some(own) = self.own_sleep.take() {
            if self.opts.sleep.is_some() {
                sim.set_sleep(own).expect("the simulation's own thresholds were valid");
            }
        }
    }

    /// The stage of the sleeping thresholds (0 for the first; the last is the tolerance's).
    pub fn sleep_stage(&self) -> usize {
        self.stage
    }

    fn finish(&mut self, sim: &mut Simulation) {
        sim.set_dt_unchecked(self.dt0);
        self.restore_sleep(sim);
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
            restarts: self.restarts,
            counters: {
                let (a, b) = (sim.sleep_counters(), self.counters0);
                SleepCounters {
                    steps: a.steps - b.steps,
                    awake_disk_steps: a.awake_disk_steps - b.awake_disk_steps,
                    pair_evals: a.pair_evals - b.pair_evals,
                    sleeps: a.sleeps - b.sleeps,
                    wakes: a.wakes - b.wakes,
                }
            },
        }
    }

    /// The largest step FIRE may take: `dt_max_factor Δt`, never past the packing's
    /// share of the two-body stability limit (unless the step itself is): dense
    /// packings, stiffer than one contact, were measured unstable between 0.5 and 0.7
    /// of it (tests/stress.rs).
    fn dt_cap(&self, sim: &Simulation) -> f64 {
        (self.dt0 * self.fire.dt_max_factor).min((PACKING_LIMIT_FRACTION * sim.dt_limit()).max(self.dt0))
    }

    /// Disk `k`'s own mixing factor `alpha |u_k| / |g_k|`, `u = (v, ω R)`, `g = (F, τ/R)`
    /// (0 for a disk without force).
    fn disk_mix(q: &QuenchView<'_>, k: usize, alpha: f64) -> f64 {
        let (mut u2, mut g2) = (q.vel[k].length_squared(), q.force[k].length_squared());
        if q.frictional {
            let r = q.radius[k];
            u2 += (q.omega[k] * r).powi(2);
            g2 += (q.torque[k] / r).powi(2);
        }
        if g2 > 0.0 { alpha * (u2 / g2).sqrt() } else { 0.0 }
    }

    /// Whether disk `k` moves against its own net force and torque (`F·v + τ ω < 0`).
    fn uphill(q: &QuenchView<'_>, k: usize) -> bool {
        q.force[k].dot(q.vel[k]) + q.torque[k] * q.omega[k] < 0.0
    }

    /// The mixing `v <- keep v + (mix - pre/m) F`, `ω <- keep ω + (mix/R² - pre/I) τ` on
    /// the free disks, `mix` per disk with `per_disk_mixing` (`alpha |u_k|/|g_k|`), and
    /// a disk moving against its own force stopped instead with `stop_uphill`.
    fn mix(sim: &mut Simulation, fp: &FireParams, alpha: f64, keep: f64, mix: f64, pre: f64) {
        let q = sim.quench_view();
        for &(s, e) in q.free_runs {
            for k in s..e {
                if q.asleep.is_some_and(|a| a[k]) {
                    continue;
                }
                if fp.stop_uphill && Self::uphill(&q, k) {
                    q.vel[k] = glam::DVec2::ZERO;
                    q.omega[k] = 0.0;
                    continue;
                }
                let mix = if fp.per_disk_mixing { Self::disk_mix(&q, k, alpha) } else { mix };
                let m = q.mass[k];
                q.vel[k] = q.vel[k] * keep + q.force[k] * (mix - pre / m);
                if q.frictional {
                    let r2 = q.radius[k] * q.radius[k];
                    q.omega[k] = q.omega[k] * keep + q.torque[k] * (mix / r2 - pre / (0.5 * m * r2));
                }
            }
        }
    }

    /// FIRE 2.0's work before a velocity-Verlet step (the forces are those of the
    /// current state). With `P > 0` the mixing `v <- (1 - alpha) v' + alpha |v|/|F| F`
    /// of the half-kicked velocities `v' = v + F/m Δt/2` is folded into the
    /// velocities before the step: they become `(1 - alpha) v + (alpha |v|/|F| -
    /// alpha Δt/(2m)) F`, which the step's first half-kick turns into the mixed
    /// velocities before the drift (likewise `ω` with `τ/R²` and `I = m R²/2`).
    /// With `P <= 0` (and something moving) the disks go back `Δt/2 v` and stop.
    fn fire2_before_step(&mut self, sim: &mut Simulation) -> Result<()> {
        let fp = self.fire;
        sim.update_forces()?;
        let (p, v2, f2) = self.power.take().unwrap_or_else(|| sim.power());
        if p > 0.0 {
            // This step mixes with the current alpha; the step it takes may grow.
            let alpha = self.alpha;
            self.n_positive = self.n_positive.saturating_add(1);
            if self.n_positive > fp.n_min {
                let dt = (sim.dt() * fp.f_inc).min(self.dt_cap(sim));
                sim.set_dt_unchecked(dt);
                self.alpha *= fp.f_alpha;
            }
            if f2 > 0.0 {
                let mix = alpha * (v2 / f2).sqrt();
                Self::mix(sim, &fp, alpha, 1.0 - alpha, mix, alpha * 0.5 * sim.dt());
            }
        } else if v2 > 0.0 {
            self.restarts += 1;
            self.n_positive = 0;
            let delayed = fp.initial_delay && self.steps < u64::from(fp.n_min);
            if !delayed {
                self.alpha = fp.alpha_start;
                let dt = sim.dt() * fp.f_dec;
                if dt >= fp.dt_min_factor * self.dt0 {
                    sim.set_dt_unchecked(dt);
                }
            }
            if fp.half_step_back {
                sim.step_back(0.5 * sim.dt());
            }
            sim.stop_free_disks();
        }
        Ok(())
    }

    /// FIRE's velocity mixing and step adaptation, after a completed step of power
    /// `(P, |v|², |F|²)` ([`Simulation::power`]: summed serially in index order,
    /// deterministic for any thread count).
    ///
    /// While sleeping, the plain mixing and the end of the step's sleep check go in
    /// one pass ([`Simulation::mix_and_settle`]): then returns whether a disk went to
    /// sleep, else `None` (the check is the caller's).
    fn fire_update(&mut self, sim: &mut Simulation, (p, v2, f2): (f64, f64, f64)) -> Option<bool> {
        let fp = self.fire;
        let mut settled = None;
        if p > 0.0 {
            if f2 > 0.0 {
                let mix = self.alpha * (v2 / f2).sqrt();
                if fp.stop_uphill || fp.per_disk_mixing {
                    Self::mix(sim, &fp, self.alpha, 1.0 - self.alpha, mix, 0.0);
                } else {
                    settled = sim.mix_and_settle(1.0 - self.alpha, mix);
                    if settled.is_none() {
                        sim.mix_velocities(1.0 - self.alpha, mix);
                    }
                }
            }
            self.n_positive += 1;
            if self.n_positive > fp.n_min {
                let dt = (sim.dt() * fp.f_inc).min(self.dt_cap(sim));
                sim.set_dt_unchecked(dt);
                self.alpha *= fp.f_alpha;
            }
        } else if p < 0.0 {
            self.restarts += 1;
            sim.stop_free_disks();
            sim.set_dt_unchecked(sim.dt() * fp.f_dec);
            self.alpha = fp.alpha_start;
            self.n_positive = 0;
        }
        settled
    }
}

/// Runs a relaxation to the end in one call.
pub fn relax(sim: &mut Simulation, opts: RelaxOptions) -> Result<RelaxReport> {
    let mut r = Relaxer::new(sim, opts)?;
    while !r.advance(sim, 10_000)? {}
    Ok(r.report(sim))
}

#[cfg(test)]
mod tests;

/// A timing, not a check of the physics (run it on demand:
/// `cargo test --release --lib -- --ignored --nocapture fire_step_cost`): FIRE with
/// the fused passes against the separate ones (the passes of the build before them,
/// but for the residual checks), and a plain run, on a pile of 3,600 free disks
/// settled by 20,000 FIRE steps, one thread, in 41 blocks of 300 steps from the same
/// state, alternated, so that a machine's varying load falls on both alike. Prints
/// the minima and medians of ns per particle-step (all disks; on a shared machine
/// the minimum is the least disturbed) and asserts that the two paths end every
/// block in the same bits.
#[cfg(test)]
mod timing;
