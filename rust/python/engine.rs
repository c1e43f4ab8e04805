//! `_granrs.Engine`: the compiled simulation behind `granrs.Simulation`.

use std::time::{Duration, Instant};

use glam::DVec2;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{config, slice, to_py, vec2_in, vec2_out};
use crate::relax::{FireParams, Method, RelaxOptions, RelaxSleep, Relaxer};
use crate::scene::{ContactParams, Scene};
use crate::simulation::Simulation;
use crate::space::PeriodicBox;

/// Wall time of one chunk of work between two returns to Python.
const CHUNK_TIME: Duration = Duration::from_millis(100);

/// Validates disks for a scene of the given width; raises ValueError naming the value.
#[pyfunction]
#[pyo3(signature = (width, x, z, radius, mass, fixed, first_id=0))]
pub fn validate_disks(
    width: f64,
    x: PyReadonlyArray1<'_, f64>,
    z: PyReadonlyArray1<'_, f64>,
    radius: PyReadonlyArray1<'_, f64>,
    mass: Option<PyReadonlyArray1<'_, f64>>,
    fixed: PyReadonlyArray1<'_, bool>,
    first_id: usize,
) -> PyResult<()> {
    let mut s = Scene::new(width, 0.0, 1.0, ContactParams::default()).map_err(to_py)?;
    let m = match &mass {
        Some(m) => Some(slice(m, "mass")?),
        None => None,
    };
    let fixed = slice(&fixed, "fixed")?;
    s.add_disks(slice(&x, "x")?, slice(&z, "z")?, slice(&radius, "radius")?, m, fixed)
        .map_err(|e| to_py(renumber(e, first_id)))?;
    Ok(())
}

fn renumber(e: crate::Error, first: usize) -> crate::Error {
    match e {
        crate::Error::InvalidInput(m) if first > 0 => {
            // Messages start "disk K:"; shift K to the user's numbering.
            if let Some(rest) = m.strip_prefix("disk ") {
                if let Some((k, tail)) = rest.split_once(':') {
                    if let Ok(k) = k.parse::<usize>() {
                        return crate::Error::InvalidInput(format!("disk {}:{tail}", k + first));
                    }
                }
            }
            crate::Error::InvalidInput(m)
        }
        e => e,
    }
}

/// Candidate pairs `(i, j)` within `R_i + R_j + skin`, from the chosen finder
/// ("grid" or "bvh"); an (M, 2) int64 array sorted by (i, j).
#[pyfunction]
#[pyo3(signature = (width, positions, radius, skin, finder="grid"))]
pub fn candidate_pairs<'py>(
    py: Python<'py>,
    width: f64,
    positions: PyReadonlyArray2<'py, f64>,
    radius: PyReadonlyArray1<'py, f64>,
    skin: f64,
    finder: &str,
) -> PyResult<Bound<'py, PyArray2<i64>>> {
    let f = config::parse_finder(finder)?;
    let pos = vec2_in(&positions, "positions")?;
    let r = slice(&radius, "radius")?.to_vec();
    let bx = PeriodicBox::new(width);
    let pos: Vec<DVec2> = pos.iter().map(|p| DVec2::new(bx.wrap_x(p.x), p.y)).collect();
    let fixed = vec![false; pos.len()];
    let pairs = py.detach(|| f.find(&bx, &pos, &r, &fixed, skin));
    let flat: Vec<i64> = pairs.iter().flat_map(|&(i, j)| [i as i64, j as i64]).collect();
    Ok(Array2::from_shape_vec((pairs.len(), 2), flat).expect("shape").into_pyarray(py))
}

/// The scene defaults of the core (`ContactParams::default()`, gravity, density),
/// for the Python `Scene` and the paper's parameters to read.
#[pyfunction]
pub fn scene_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let c = ContactParams::default();
    let d = PyDict::new(py);
    d.set_item("gravity", crate::scene::DEFAULT_GRAVITY)?;
    d.set_item("density", crate::scene::DEFAULT_DENSITY)?;
    d.set_item("kn", c.kn)?;
    d.set_item("kt", c.kt)?;
    d.set_item("mu", c.mu)?;
    d.set_item("mu_fixed", c.mu_fixed)?;
    d.set_item("damping_ratio", c.damping_ratio)?;
    d.set_item("clamp_normal", c.clamp_normal)?;
    Ok(d)
}

/// Masses `ρ π R²` of disks of radii `radius` at areal density `density`.
#[pyfunction]
pub fn disk_masses<'py>(
    py: Python<'py>,
    density: f64,
    radius: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let r = slice(&radius, "radius")?;
    Ok(r.iter().map(|&r| crate::scene::disk_mass(density, r)).collect::<Vec<f64>>().into_pyarray(py))
}

/// Contact time `t_c = π / sqrt(kn / m_eff)` of two disks of masses `m_a`, `m_b`
/// (`m_b = inf`: a fixed partner).
#[pyfunction]
pub fn contact_time(kn: f64, m_a: f64, m_b: f64) -> f64 {
    crate::simulation::contact_time(kn, m_a, m_b)
}

fn parse_method(s: &str, alpha: f64) -> PyResult<Method> {
    match s {
        "fire" => Ok(Method::Fire),
        "fire2" => Ok(Method::Fire2),
        "local" => Ok(Method::LocalDamping(alpha)),
        "viscous" => Ok(Method::Viscous),
        _ => Err(PyValueError::new_err(format!(
            "method = {s:?}: expected \"fire\", \"fire2\", \"local\" or \"viscous\""
        ))),
    }
}

/// The method's FIRE parameters with `dt_max_factor = fire_dt_max` and the entries of
/// `fire` (field names of `FireParams`) on top.
fn fire_params(method: Method, fire_dt_max: f64, fire: Option<&Bound<'_, PyDict>>) -> PyResult<FireParams> {
    let mut p = FireParams { dt_max_factor: fire_dt_max, ..FireParams::of(method) };
    let Some(d) = fire else { return Ok(p) };
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        match key.as_str() {
            "dt_max_factor" => p.dt_max_factor = v.extract()?,
            "n_min" => p.n_min = v.extract()?,
            "f_inc" => p.f_inc = v.extract()?,
            "f_dec" => p.f_dec = v.extract()?,
            "alpha_start" => p.alpha_start = v.extract()?,
            "f_alpha" => p.f_alpha = v.extract()?,
            "dt_min_factor" => p.dt_min_factor = v.extract()?,
            "half_step_back" => p.half_step_back = v.extract()?,
            "initial_delay" => p.initial_delay = v.extract()?,
            "stop_uphill" => p.stop_uphill = v.extract()?,
            "per_disk_mixing" => p.per_disk_mixing = v.extract()?,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "fire: unknown parameter {key:?}; expected dt_max_factor, n_min, f_inc, f_dec, alpha_start, \
                     f_alpha, dt_min_factor, half_step_back, initial_delay, stop_uphill or per_disk_mixing"
                )));
            }
        }
    }
    Ok(p)
}

/// A relaxation's sleeping from a dict with the keys `stages`, `sleep_fraction`,
/// `wake_fraction` and `window` (the missing ones: [`RelaxSleep::default`]).
fn relax_sleep(d: &Bound<'_, PyDict>) -> PyResult<RelaxSleep> {
    let mut s = RelaxSleep::default();
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        match key.as_str() {
            "stages" => s.stages = v.extract()?,
            "sleep_fraction" => s.sleep_fraction = v.extract()?,
            "wake_fraction" => s.wake_fraction = v.extract()?,
            "window" => s.window = v.extract()?,
            "wake_sliding" => s.wake_sliding = v.extract()?,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "sleep: unknown key {key:?}; expected stages, sleep_fraction, wake_fraction, window or wake_sliding"
                )));
            }
        }
    }
    Ok(s)
}

/// Counters of sleeping (see [`crate::simulation::SleepCounters`]) into `d`.
fn put_counters(d: &Bound<'_, PyDict>, c: &crate::simulation::SleepCounters) -> PyResult<()> {
    d.set_item("awake_disk_steps", c.awake_disk_steps)?;
    d.set_item("pair_evals", c.pair_evals)?;
    d.set_item("pairs_per_step", if c.steps > 0 { c.pair_evals as f64 / c.steps as f64 } else { 0.0 })?;
    d.set_item("sleeps", c.sleeps)?;
    d.set_item("wakes", c.wakes)?;
    Ok(())
}

/// The fewest steps of a chunk after the first, as long as they take at most
/// [`MAX_STRETCH`]: a chunk's rollback copy and energy balance cost about three steps
/// of any scene (measured on a 2-vCPU Xeon: 0.2 ms against 0.077 ms per step at
/// 3,760 disks, 9 ms against 2.9 ms at 120,320), so 1.5% of 200 steps. At 120,320
/// disks a chunk of `CHUNK_TIME` would be 34 steps, its fixed costs 9% (4.5% at the
/// 64 steps that were the floor before).
const MIN_CHUNK: u64 = 200;

/// The longest a chunk is stretched to [`MIN_CHUNK`] steps (Ctrl-C and the progress
/// wait for a chunk to end).
const MAX_STRETCH: Duration = Duration::from_millis(2500);

/// The fewest steps of a chunk after the first in any case: where even
/// [`MAX_STRETCH`] holds fewer steps (a step of more than 40 ms, millions of disks),
/// 64 steps keep the fixed costs under 5%.
const MIN_CHUNK_ANY: u64 = 64;

/// Steps per chunk after a chunk of `chunk` steps took `took`: about `CHUNK_TIME`,
/// at least [`MIN_CHUNK`] where those take at most [`MAX_STRETCH`] (and at least
/// [`MIN_CHUNK_ANY`]), and at most 4 times the chunk before.
fn next_chunk(chunk: u64, took: Duration) -> u64 {
    let per_step = took.as_secs_f64().max(1e-6) / chunk.max(1) as f64;
    let steps_in = |t: Duration| (t.as_secs_f64() / per_step) as u64;
    let floor = steps_in(MAX_STRETCH).clamp(MIN_CHUNK_ANY, MIN_CHUNK);
    steps_in(CHUNK_TIME).max(floor).min(chunk.saturating_mul(4).max(floor))
}

/// The chunk length [`Engine::run`] settled on, kept for the first chunk of its next
/// call while the scene keeps its size: a loop of short runs (a bench, a ramp in
/// stages) would otherwise start every call at 16 steps and pay a chunk's fixed
/// costs several times per call. Chunks change no result.
#[derive(Clone, Copy, Default)]
struct Pace {
    steps: u64,
    disks: usize,
}

#[pyclass(module = "granrs._granrs")]
#[derive(Clone)]
pub struct Engine {
    sim: Simulation,
    pace: Pace,
}

impl Engine {
    /// The simulation behind the engine, for the other binding classes.
    pub(crate) fn sim(&self) -> &Simulation {
        &self.sim
    }
}

#[pymethods]
impl Engine {
    /// An engine for `scene` (an object with `granrs.Scene`'s attributes) with the
    /// options named in `options` (a dict; see `config::options_from`).
    #[new]
    #[pyo3(signature = (scene, options=None))]
    fn new(py: Python<'_>, scene: &Bound<'_, PyAny>, options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let scene = config::scene_from(scene)?;
        let opts = config::options_from(options)?;
        let sim = py.detach(|| Simulation::new(&scene, opts)).map_err(to_py)?;
        Ok(Self { sim, pace: Pace::default() })
    }

    /// Everything needed to rebuild this engine and continue bit-identically: a dict
    /// of arrays and plain values with `format` and `version` (see `from_state`).
    fn to_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config::state_to(py, &self.sim)
    }

    /// The engine of a dict written by `to_state`; every value and disk id is
    /// checked (a `ValueError` names the field).
    #[staticmethod]
    fn from_state(py: Python<'_>, state: &Bound<'_, PyDict>) -> PyResult<Self> {
        Ok(Self { sim: config::state_from(py, state)?, pace: Pace::default() })
    }

    /// A new engine in this one's state with other options (`None` keeps one).
    #[pyo3(signature = (skin=None, finder=None, threads=None, max_overlap=None))]
    fn with_options(
        &self,
        py: Python<'_>,
        skin: Option<f64>,
        finder: Option<&str>,
        threads: Option<usize>,
        max_overlap: Option<f64>,
    ) -> PyResult<Self> {
        let mut o = self.sim.options();
        if let Some(s) = skin {
            o.skin = Some(s);
        }
        if let Some(f) = finder {
            o.finder = config::parse_finder(f)?;
        }
        if let Some(t) = threads {
            o.threads = Some(t);
        }
        if let Some(m) = max_overlap {
            o.max_overlap = m;
        }
        let sim = &self.sim;
        Ok(Self { sim: py.detach(|| sim.with_options(o)).map_err(to_py)?, pace: Pace::default() })
    }

    /// The scene's scalar parameters (width, gravity, kn, kt, mu, damping_ratio,
    /// density, clamp_normal, mu_fixed).
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config::params_to(py, &self.sim)
    }
    /// The options in use, as the constructor takes them.
    #[getter]
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config::options_to(py, &self.sim)
    }
    #[getter]
    fn gravity(&self) -> f64 {
        self.sim.gravity()
    }
    #[getter]
    fn density(&self) -> f64 {
        self.sim.density()
    }
    #[getter]
    fn n_disks(&self) -> usize {
        self.sim.len()
    }
    fn __len__(&self) -> usize {
        self.sim.len()
    }

    /// Advances `steps` steps in chunks of about 0.1 s (at least 200 steps where
    /// those take up to 2.5 s; see [`next_chunk`]) with the GIL released.
    /// `progress(done, total)` is called between chunks.
    #[pyo3(signature = (steps, progress=None))]
    fn run(&mut self, py: Python<'_>, steps: u64, progress: Option<Py<PyAny>>) -> PyResult<()> {
        let mut done = 0u64;
        let n_disks = self.sim.len();
        let mut chunk = if self.pace.disks == n_disks && self.pace.steps > 0 { self.pace.steps } else { 16 };
        // Nothing changes the state between chunks: each starts from the energy
        // balance's mark of the one before.
        let mut mark = None;
        while done < steps {
            let n = chunk.min(steps - done);
            let t0 = Instant::now();
            let (sim, mark) = (&mut self.sim, &mut mark);
            py.detach(|| sim.run_from(n, mark)).map_err(to_py)?;
            done += n;
            chunk = next_chunk(n, t0.elapsed());
            self.pace = Pace { steps: chunk, disks: n_disks };
            py.check_signals()?;
            if let Some(cb) = &progress {
                cb.call1(py, (done, steps))?;
            }
        }
        Ok(())
    }

    /// Relaxes to the static state; returns the report as a dict.
    #[pyo3(signature = (tol_force=1e-4, tol_velocity=1e-5, max_steps=10_000_000, method="fire", alpha=0.3,
                        check_every=10, hold=3, fire_dt_max=2.0, fire=None, trace=false, sleep=None,
                        progress=None))]
    #[allow(clippy::too_many_arguments)]
    fn relax<'py>(
        &mut self,
        py: Python<'py>,
        tol_force: f64,
        tol_velocity: f64,
        max_steps: u64,
        method: &str,
        alpha: f64,
        check_every: u64,
        hold: u32,
        fire_dt_max: f64,
        fire: Option<Bound<'py, PyDict>>,
        trace: bool,
        sleep: Option<Bound<'py, PyDict>>,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let method = parse_method(method, alpha)?;
        let sleep = sleep.as_ref().map(relax_sleep).transpose()?;
        let opts = RelaxOptions {
            tol_force,
            tol_velocity,
            max_steps,
            method,
            check_every,
            hold,
            fire: Some(fire_params(method, fire_dt_max, fire.as_ref())?),
            trace,
            sleep,
        };
        let mut relaxer = Relaxer::new(&self.sim, opts).map_err(to_py)?;
        let t_start = Instant::now();
        let mut chunk = 16u64;
        loop {
            let t0 = Instant::now();
            let sim = &mut self.sim;
            let r = &mut relaxer;
            let finished = py.detach(|| r.advance(sim, chunk)).map_err(to_py)?;
            chunk = next_chunk(chunk, t0.elapsed());
            if let Err(e) = py.check_signals() {
                relaxer.abort(&mut self.sim);
                return Err(e);
            }
            if let Some(cb) = &progress {
                let res = relaxer.last_residuals();
                if let Err(e) = cb.call1(py, (relaxer.steps(), res.max_force, res.max_velocity)) {
                    relaxer.abort(&mut self.sim);
                    return Err(e);
                }
            }
            if finished {
                break;
            }
        }
        let rep = relaxer.report(&self.sim);
        let d = PyDict::new(py);
        d.set_item("steps", rep.steps)?;
        d.set_item("converged", rep.converged)?;
        d.set_item("max_force", rep.residuals.max_force)?;
        d.set_item("max_torque", rep.residuals.max_torque)?;
        d.set_item("max_velocity", rep.residuals.max_velocity)?;
        d.set_item("max_omega", rep.residuals.max_omega)?;
        d.set_item("method", rep.method.name())?;
        d.set_item("rebuilds", rep.rebuilds)?;
        d.set_item("restarts", rep.restarts)?;
        put_counters(&d, &rep.counters)?;
        d.set_item("wall_s", t_start.elapsed().as_secs_f64())?;
        if trace {
            let rows = relaxer.trace();
            let col =
                |f: &dyn Fn(&crate::relax::TraceRow) -> f64| rows.iter().map(f).collect::<Vec<f64>>().into_pyarray(py);
            let t = PyDict::new(py);
            t.set_item("step", rows.iter().map(|r| r.step).collect::<Vec<u64>>().into_pyarray(py))?;
            t.set_item("time", col(&|r| r.time))?;
            t.set_item("dt_factor", col(&|r| r.dt_factor))?;
            t.set_item("alpha", col(&|r| r.alpha))?;
            t.set_item("restarts", rows.iter().map(|r| r.restarts).collect::<Vec<u64>>().into_pyarray(py))?;
            t.set_item("max_force", col(&|r| r.residuals.max_force))?;
            t.set_item("max_torque", col(&|r| r.residuals.max_torque))?;
            t.set_item("max_velocity", col(&|r| r.residuals.max_velocity))?;
            t.set_item("max_omega", col(&|r| r.residuals.max_omega))?;
            d.set_item("trace", t)?;
        }
        Ok(d)
    }

    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec2_out(py, &self.sim.positions())
    }
    #[getter]
    fn velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec2_out(py, &self.sim.velocities())
    }
    #[getter]
    fn omega<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.sim.omega().into_pyarray(py)
    }
    #[getter]
    fn radius<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.sim.radius().into_pyarray(py)
    }
    #[getter]
    fn mass<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.sim.mass().into_pyarray(py)
    }
    /// Bytes the engine holds for its state (see `granrs.Simulation.memory_bytes`).
    #[getter]
    fn memory_bytes(&self) -> usize {
        self.sim.memory_bytes()
    }
    /// How often the engine sorted its disks again while running.
    #[getter]
    fn sort_count(&self) -> u64 {
        self.sim.sort_count()
    }
    #[getter]
    fn fixed<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        self.sim.fixed().into_pyarray(py)
    }
    #[getter]
    fn time(&self) -> f64 {
        self.sim.time()
    }
    #[getter]
    fn step_count(&self) -> u64 {
        self.sim.step_count()
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.sim.dt()
    }
    #[setter]
    fn set_dt(&mut self, dt: f64) -> PyResult<()> {
        self.sim.set_dt(dt, false).map_err(to_py)
    }
    fn force_dt(&mut self, dt: f64) -> PyResult<()> {
        self.sim.set_dt(dt, true).map_err(to_py)
    }
    #[getter]
    fn dt_limit(&self) -> f64 {
        self.sim.dt_limit()
    }
    #[getter]
    fn contact_time(&self) -> f64 {
        self.sim.contact_time()
    }
    #[getter]
    fn skin(&self) -> f64 {
        self.sim.skin()
    }
    #[getter]
    fn rebuilds(&self) -> u64 {
        self.sim.rebuild_count()
    }
    #[getter]
    fn pair_count(&self) -> usize {
        self.sim.pair_count()
    }
    #[getter]
    fn threads(&self) -> usize {
        self.sim.threads()
    }
    #[getter]
    fn width(&self) -> f64 {
        self.sim.width()
    }
    #[getter]
    fn mean_diameter(&self) -> f64 {
        self.sim.mean_diameter()
    }
    #[getter]
    fn mean_free_mass(&self) -> f64 {
        self.sim.mean_free_mass()
    }
    #[getter]
    fn frictional(&self) -> bool {
        self.sim.frictional()
    }

    /// Steps, awake disk-steps, evaluated pairs (and per step), sleeps and wakes
    /// since the engine was made, and the disks asleep now.
    #[getter]
    fn sleep_counters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.sim.sleep_counters();
        let d = PyDict::new(py);
        d.set_item("steps", c.steps)?;
        put_counters(&d, &c)?;
        d.set_item("asleep", self.sim.asleep_count())?;
        Ok(d)
    }
    /// Whether each disk is asleep now.
    #[getter]
    fn asleep<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        self.sim.asleep().into_pyarray(py)
    }
    /// The sleeping thresholds in use (a dict), or None.
    #[getter]
    fn sleep<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.sim.sleep_params().map(|p| config::sleep_params_to(py, &p)).transpose()
    }
    /// Sets the sleeping thresholds (a dict, see `Simulation`), or None for none.
    fn set_sleep(&mut self, params: Option<Bound<'_, PyDict>>) -> PyResult<()> {
        let p = params.as_ref().map(config::sleep_params_from).transpose()?;
        self.sim.set_sleep(p).map_err(to_py)
    }

    fn set_velocities(&mut self, v: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let v = vec2_in(&v, "velocities")?;
        self.sim.set_velocities(&v).map_err(to_py)
    }
    fn set_omega(&mut self, w: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        self.sim.set_omega(slice(&w, "omega")?).map_err(to_py)
    }

    /// Adds disks at rest to the running simulation; returns the first new index.
    #[pyo3(signature = (x, z, radius, mass, fixed))]
    fn add_disks(
        &mut self,
        x: PyReadonlyArray1<'_, f64>,
        z: PyReadonlyArray1<'_, f64>,
        radius: PyReadonlyArray1<'_, f64>,
        mass: Option<PyReadonlyArray1<'_, f64>>,
        fixed: PyReadonlyArray1<'_, bool>,
    ) -> PyResult<usize> {
        let m = match &mass {
            Some(m) => Some(slice(m, "mass")?),
            None => None,
        };
        let fixed = slice(&fixed, "fixed")?;
        self.sim.add_disks(slice(&x, "x")?, slice(&z, "z")?, slice(&radius, "radius")?, m, fixed).map_err(to_py)
    }

    /// External force `(fx, fz)` on each disk of `ids`, ramped from 0 over `ramp_time`.
    fn apply_force(
        &mut self,
        ids: PyReadonlyArray1<'_, i64>,
        fx: PyReadonlyArray1<'_, f64>,
        fz: PyReadonlyArray1<'_, f64>,
        ramp_time: f64,
    ) -> PyResult<()> {
        let ids = slice(&ids, "ids")?;
        let mut disks = Vec::with_capacity(ids.len());
        for &i in ids {
            if i < 0 {
                return Err(PyValueError::new_err(format!("apply_force: disk id {i} is negative")));
            }
            disks.push(i as usize);
        }
        let (fx, fz) = (slice(&fx, "fx")?, slice(&fz, "fz")?);
        if fx.len() != fz.len() {
            return Err(PyValueError::new_err("apply_force: fx and fz must have the same length"));
        }
        let f: Vec<DVec2> = fx.iter().zip(fz).map(|(&a, &b)| DVec2::new(a, b)).collect();
        self.sim.apply_force(&disks, &f, ramp_time).map_err(to_py)
    }

    /// External forces at the current time, (N, 2).
    fn external_forces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec2_out(py, &self.sim.external_forces())
    }

    /// Net force (contacts + gravity + loads) on every disk, (N, 2).
    fn net_forces<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let f = self.sim.net_forces().map_err(to_py)?;
        Ok(vec2_out(py, &f))
    }
    fn net_torques<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let t = self.sim.net_torques().map_err(to_py)?;
        Ok(t.into_pyarray(py))
    }

    /// Touching pairs as a dict of 1-D arrays (see `granrs.Simulation.contacts`).
    fn contact_arrays<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.sim.contacts();
        let d = PyDict::new(py);
        d.set_item("i", c.iter().map(|c| c.i as i64).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("j", c.iter().map(|c| c.j as i64).collect::<Vec<_>>().into_pyarray(py))?;
        let col = |f: &dyn Fn(&crate::contact::ContactReport) -> f64| c.iter().map(f).collect::<Vec<f64>>();
        d.set_item("fx", col(&|c| c.f.x).into_pyarray(py))?;
        d.set_item("fz", col(&|c| c.f.y).into_pyarray(py))?;
        d.set_item("fn", col(&|c| c.fn_).into_pyarray(py))?;
        d.set_item("ft", col(&|c| c.ft).into_pyarray(py))?;
        d.set_item("overlap", col(&|c| c.overlap).into_pyarray(py))?;
        d.set_item("nx", col(&|c| c.n.x).into_pyarray(py))?;
        d.set_item("nz", col(&|c| c.n.y).into_pyarray(py))?;
        d.set_item("xi", col(&|c| c.xi).into_pyarray(py))?;
        d.set_item("sliding", c.iter().map(|c| c.sliding).collect::<Vec<bool>>().into_pyarray(py))?;
        Ok(d)
    }

    fn kinetic_energy(&self) -> f64 {
        self.sim.kinetic_energy()
    }
    fn elastic_energy(&self) -> f64 {
        self.sim.elastic_energy()
    }
    fn potential_energy(&self) -> f64 {
        self.sim.potential_energy()
    }

    fn copy(&self) -> Self {
        self.clone()
    }
    fn __copy__(&self) -> Self {
        self.clone()
    }
    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }
}
