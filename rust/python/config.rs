//! Configuration and state across the boundary: a scene (any object with the
//! attributes of `granrs.Scene`), the options (a dict), and the engine's own state
//! (`Engine.to_state` / `Engine.from_state`, a dict of arrays and plain values with
//! a format version). Each value is read by name; a missing, mistyped or
//! out-of-range one is a `ValueError` naming it.

use glam::DVec2;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::conversion::FromPyObjectOwned;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{to_py, vec2_in, vec2_out};
use crate::neighbor::Finder;
use crate::scene::{ContactParams, Scene};
use crate::simulation::{Load, Options, Simulation, Skips, SleepParams, StateArrays};

/// The name and version of the state `Engine.to_state` writes and `from_state` reads
/// (version 3 adds the engine's internal order; `from_state` reads 2 as well, whose
/// engine kept the given order, and continues it in that order).
pub(crate) const STATE_FORMAT: &str = "granrs.Engine";
pub(crate) const STATE_VERSION: u32 = 3;
const STATE_VERSIONS_READ: [u32; 2] = [2, 3];

/// The options a dict may name (`Options` fields, as Python spells them).
const OPTION_KEYS: [&str; 11] = [
    "dt",
    "force_dt",
    "skin",
    "finder",
    "threads",
    "max_overlap",
    "disable_skips",
    "parallel_min_pairs",
    "parallel_min_disks",
    "sort",
    "sleep",
];

fn bad(name: &str, e: impl Into<PyErr>, py: Python<'_>) -> PyErr {
    PyValueError::new_err(format!("{name}: {}", e.into().value(py)))
}

/// `d[key]`, `None` when missing or `None`.
fn get<'py, T: FromPyObjectOwned<'py>>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Option<T>> {
    match d.get_item(key)? {
        None => Ok(None),
        Some(v) if v.is_none() => Ok(None),
        Some(v) => v.extract::<T>().map(Some).map_err(|e| bad(key, e, d.py())),
    }
}

/// `d[key]`, which must be there.
fn need<'py, T: FromPyObjectOwned<'py>>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<T> {
    get(d, key)?.ok_or_else(|| PyValueError::new_err(format!("{key}: missing")))
}

/// The attribute `name` of `obj`.
fn attr<'py, T: FromPyObjectOwned<'py>>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<T> {
    obj.getattr(name)?.extract::<T>().map_err(|e| bad(name, e, obj.py()))
}

fn contiguous<'a, T: numpy::Element>(a: &'a PyReadonlyArray1<'_, T>, name: &str) -> PyResult<&'a [T]> {
    super::slice(a, name)
}

/// A scene from an object with `granrs.Scene`'s attributes: the scalars and the
/// arrays `x, z, radius, mass, fixed` (contiguous float64, bool for `fixed`).
pub(crate) fn scene_from(obj: &Bound<'_, PyAny>) -> PyResult<Scene> {
    let params = ContactParams {
        kn: attr(obj, "kn")?,
        kt: attr(obj, "kt")?,
        mu: attr(obj, "mu")?,
        mu_fixed: attr(obj, "mu_fixed")?,
        damping_ratio: attr(obj, "damping_ratio")?,
        clamp_normal: attr(obj, "clamp_normal")?,
    };
    let mut scene =
        Scene::new(attr(obj, "width")?, attr(obj, "gravity")?, attr(obj, "density")?, params).map_err(to_py)?;
    let arrays: [PyReadonlyArray1<f64>; 4] =
        [attr(obj, "x")?, attr(obj, "z")?, attr(obj, "radius")?, attr(obj, "mass")?];
    let fixed: PyReadonlyArray1<bool> = attr(obj, "fixed")?;
    scene
        .add_disks(
            contiguous(&arrays[0], "x")?,
            contiguous(&arrays[1], "z")?,
            contiguous(&arrays[2], "radius")?,
            Some(contiguous(&arrays[3], "mass")?),
            contiguous(&fixed, "fixed")?,
        )
        .map_err(to_py)?;
    Ok(scene)
}

pub(crate) fn parse_finder(s: &str) -> PyResult<Finder> {
    match s {
        "grid" => Ok(Finder::Grid),
        "bvh" => Ok(Finder::Bvh),
        _ => Err(PyValueError::new_err(format!("finder = {s:?}: expected \"grid\" or \"bvh\""))),
    }
}

fn finder_name(f: Finder) -> &'static str {
    match f {
        Finder::Grid => "grid",
        Finder::Bvh => "bvh",
    }
}

/// Options from a dict naming some of [`OPTION_KEYS`]; the others keep the core's
/// defaults (`None` too).
pub(crate) fn options_from(d: Option<&Bound<'_, PyDict>>) -> PyResult<Options> {
    let mut o = Options::default();
    let Some(d) = d else { return Ok(o) };
    for key in d.keys() {
        let key: String = key.extract()?;
        if !OPTION_KEYS.contains(&key.as_str()) {
            return Err(PyValueError::new_err(format!(
                "options: unknown option {key:?}; expected some of {OPTION_KEYS:?}"
            )));
        }
    }
    o.dt = get(d, "dt")?;
    o.force_dt = get(d, "force_dt")?.unwrap_or(o.force_dt);
    o.skin = get(d, "skin")?;
    if let Some(f) = get::<String>(d, "finder")? {
        o.finder = parse_finder(&f)?;
    }
    o.threads = get(d, "threads")?;
    o.max_overlap = get(d, "max_overlap")?.unwrap_or(o.max_overlap);
    if let Some(names) = get::<Vec<String>>(d, "disable_skips")? {
        o.skips = Skips::disabling(&names).map_err(to_py)?;
    }
    o.parallel_min_pairs = get(d, "parallel_min_pairs")?.unwrap_or(o.parallel_min_pairs);
    o.parallel_min_disks = get(d, "parallel_min_disks")?.unwrap_or(o.parallel_min_disks);
    o.sort = get(d, "sort")?.unwrap_or(o.sort);
    if let Some(s) = get::<Bound<'_, PyDict>>(d, "sleep")? {
        o.sleep = Some(sleep_params_from(&s)?);
    }
    Ok(o)
}

/// Sleeping thresholds from a dict with the keys `force`, `velocity`, `window` and
/// `wake` (the missing ones: those of [`SleepParams::for_tolerances`] at 1e-4 / 1e-5).
pub(crate) fn sleep_params_from(d: &Bound<'_, PyDict>) -> PyResult<SleepParams> {
    const KEYS: [&str; 5] = ["force", "velocity", "window", "wake", "wake_sliding"];
    for key in d.keys() {
        let key: String = key.extract()?;
        if !KEYS.contains(&key.as_str()) {
            return Err(PyValueError::new_err(format!("sleep: unknown key {key:?}; expected some of {KEYS:?}")));
        }
    }
    let def = SleepParams::for_tolerances(1e-4, 1e-5);
    let p = SleepParams {
        force: get(d, "force")?.unwrap_or(def.force),
        velocity: get(d, "velocity")?.unwrap_or(def.velocity),
        window: get(d, "window")?.unwrap_or(def.window),
        wake: get(d, "wake")?.unwrap_or(def.wake),
        wake_sliding: get(d, "wake_sliding")?.unwrap_or(def.wake_sliding),
    };
    p.validate().map_err(to_py)?;
    Ok(p)
}

/// Sleeping thresholds as a dict ([`sleep_params_from`] reads it back).
pub(crate) fn sleep_params_to<'py>(py: Python<'py>, p: &SleepParams) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("force", p.force)?;
    d.set_item("velocity", p.velocity)?;
    d.set_item("window", p.window)?;
    d.set_item("wake", p.wake)?;
    d.set_item("wake_sliding", p.wake_sliding)?;
    Ok(d)
}

/// The names of the skips that `s` turns off.
fn disabled(s: Skips) -> Vec<&'static str> {
    let on = [s.friction, s.gravity, s.fixed, s.rebuild, s.sleep];
    Skips::NAMES.iter().zip(on).filter(|(_, on)| !on).map(|(n, _)| *n).collect()
}

/// The options of a running simulation, as [`options_from`] reads them back.
pub(crate) fn options_to<'py>(py: Python<'py>, sim: &Simulation) -> PyResult<Bound<'py, PyDict>> {
    let o = sim.options();
    let d = PyDict::new(py);
    d.set_item("dt", o.dt)?;
    d.set_item("force_dt", o.force_dt)?;
    d.set_item("skin", o.skin)?;
    d.set_item("finder", finder_name(o.finder))?;
    d.set_item("threads", o.threads)?;
    d.set_item("max_overlap", o.max_overlap)?;
    d.set_item("disable_skips", disabled(o.skips))?;
    d.set_item("parallel_min_pairs", o.parallel_min_pairs)?;
    d.set_item("parallel_min_disks", o.parallel_min_disks)?;
    d.set_item("sort", o.sort)?;
    // Only where set: a state without it reads in a build before sleeping.
    if let Some(p) = &o.sleep {
        d.set_item("sleep", sleep_params_to(py, p)?)?;
    }
    Ok(d)
}

/// The scene's scalar parameters.
pub(crate) fn params_to<'py>(py: Python<'py>, sim: &Simulation) -> PyResult<Bound<'py, PyDict>> {
    let p = sim.contact_params();
    let d = PyDict::new(py);
    d.set_item("width", sim.width())?;
    d.set_item("gravity", sim.gravity())?;
    d.set_item("kn", p.kn)?;
    d.set_item("kt", p.kt)?;
    d.set_item("mu", p.mu)?;
    d.set_item("damping_ratio", p.damping_ratio)?;
    d.set_item("density", sim.density())?;
    d.set_item("clamp_normal", p.clamp_normal)?;
    d.set_item("mu_fixed", p.mu_fixed)?;
    Ok(d)
}

/// Everything needed to rebuild the engine and continue bit-identically.
pub(crate) fn state_to<'py>(py: Python<'py>, sim: &Simulation) -> PyResult<Bound<'py, PyDict>> {
    let s = sim.export_state();
    let d = PyDict::new(py);
    d.set_item("format", STATE_FORMAT)?;
    d.set_item("version", STATE_VERSION)?;
    d.set_item("params", params_to(py, sim)?)?;
    d.set_item("options", options_to(py, sim)?)?;
    d.set_item("radius", sim.radius().into_pyarray(py))?;
    d.set_item("mass", sim.mass().into_pyarray(py))?;
    d.set_item("fixed", sim.fixed().into_pyarray(py))?;
    if let Some(order) = &s.order {
        d.set_item("order", order.iter().map(|&u| i64::from(u)).collect::<Vec<_>>().into_pyarray(py))?;
    }
    d.set_item("positions", vec2_out(py, &s.pos))?;
    d.set_item("velocities", vec2_out(py, &s.vel))?;
    d.set_item("omega", s.omega.into_pyarray(py))?;
    d.set_item("force", vec2_out(py, &s.force))?;
    d.set_item("torque", s.torque.into_pyarray(py))?;
    d.set_item("history_i", s.history.iter().map(|h| h.0 as i64).collect::<Vec<_>>().into_pyarray(py))?;
    d.set_item("history_j", s.history.iter().map(|h| h.1 as i64).collect::<Vec<_>>().into_pyarray(py))?;
    d.set_item("history_xi", s.history.iter().map(|h| h.2).collect::<Vec<_>>().into_pyarray(py))?;
    d.set_item("load_disk", s.loads.iter().map(|l| l.disk as i64).collect::<Vec<_>>().into_pyarray(py))?;
    let lf: Vec<DVec2> = s.loads.iter().map(|l| l.force).collect();
    d.set_item("load_force", vec2_out(py, &lf))?;
    d.set_item("load_t0", s.loads.iter().map(|l| l.t0).collect::<Vec<_>>().into_pyarray(py))?;
    d.set_item("load_ramp", s.loads.iter().map(|l| l.ramp).collect::<Vec<_>>().into_pyarray(py))?;
    d.set_item("time", s.time)?;
    d.set_item("step", s.step)?;
    d.set_item("forces_stale", s.forces_stale)?;
    Ok(d)
}

fn array1<'py, T: numpy::Element + Copy + 'static>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Vec<T>> {
    let a: PyReadonlyArray1<T> = need(d, key)?;
    Ok(a.as_array().iter().copied().collect())
}

fn array2(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<DVec2>> {
    let a: PyReadonlyArray2<f64> = need(d, key)?;
    vec2_in(&a, key)
}

/// Disk ids as the core's `u32`; a negative or too large one names the field.
fn ids(v: &[i64], field: &str) -> PyResult<Vec<u32>> {
    v.iter()
        .enumerate()
        .map(|(k, &i)| {
            u32::try_from(i).map_err(|_| PyValueError::new_err(format!("{field}[{k}] = {i}: a disk id must be >= 0")))
        })
        .collect()
}

/// The engine of a state written by [`state_to`] (format versions 2 and 3).
pub(crate) fn state_from(py: Python<'_>, d: &Bound<'_, PyDict>) -> PyResult<Simulation> {
    let format: String = need(d, "format")?;
    let version: u32 = need(d, "version")?;
    if format != STATE_FORMAT || !STATE_VERSIONS_READ.contains(&version) {
        return Err(PyValueError::new_err(format!(
            "state format {format:?} version {version}: this granrs reads {STATE_FORMAT:?} versions \
             {STATE_VERSIONS_READ:?}"
        )));
    }
    let p: Bound<'_, PyDict> = need(d, "params")?;
    let params = ContactParams {
        kn: need(&p, "kn")?,
        kt: need(&p, "kt")?,
        mu: need(&p, "mu")?,
        mu_fixed: get(&p, "mu_fixed")?,
        damping_ratio: need(&p, "damping_ratio")?,
        clamp_normal: need(&p, "clamp_normal")?,
    };
    let mut scene =
        Scene::new(need(&p, "width")?, need(&p, "gravity")?, need(&p, "density")?, params).map_err(to_py)?;
    let pos = array2(d, "positions")?;
    let (radius, mass, fixed) = (array1::<f64>(d, "radius")?, array1::<f64>(d, "mass")?, array1::<bool>(d, "fixed")?);
    for (name, len) in [("radius", radius.len()), ("mass", mass.len()), ("fixed", fixed.len())] {
        if len != pos.len() {
            return Err(PyValueError::new_err(format!(
                "{name}: {len} values, but positions has {} rows (one per disk)",
                pos.len()
            )));
        }
    }
    let x: Vec<f64> = pos.iter().map(|p| p.x).collect();
    let z: Vec<f64> = pos.iter().map(|p| p.y).collect();
    scene.add_disks(&x, &z, &radius, Some(&mass), &fixed).map_err(to_py)?;
    let o: Option<Bound<'_, PyDict>> = get(d, "options")?;
    let mut opts = options_from(o.as_ref())?;
    if version < 3 {
        // Written by an engine that kept the given order: continue in it.
        opts.sort = false;
    }
    let order = match d.get_item("order")? {
        Some(v) if !v.is_none() => Some(ids(&array1::<i64>(d, "order")?, "order")?),
        _ => None,
    };
    let (hi, hj) =
        (ids(&array1::<i64>(d, "history_i")?, "history_i")?, ids(&array1::<i64>(d, "history_j")?, "history_j")?);
    let hx = array1::<f64>(d, "history_xi")?;
    if hi.len() != hj.len() || hi.len() != hx.len() {
        return Err(PyValueError::new_err(format!(
            "history_i, history_j, history_xi: lengths {}, {}, {} differ",
            hi.len(),
            hj.len(),
            hx.len()
        )));
    }
    let ld = ids(&array1::<i64>(d, "load_disk")?, "load_disk")?;
    let lf = array2(d, "load_force")?;
    let (lt, lr) = (array1::<f64>(d, "load_t0")?, array1::<f64>(d, "load_ramp")?);
    if ld.len() != lf.len() || ld.len() != lt.len() || ld.len() != lr.len() {
        return Err(PyValueError::new_err(format!(
            "load_disk, load_force, load_t0, load_ramp: lengths {}, {}, {}, {} differ",
            ld.len(),
            lf.len(),
            lt.len(),
            lr.len()
        )));
    }
    let state = StateArrays {
        pos,
        vel: array2(d, "velocities")?,
        omega: array1(d, "omega")?,
        force: array2(d, "force")?,
        torque: array1(d, "torque")?,
        history: (0..hx.len()).map(|k| (hi[k], hj[k], hx[k])).collect(),
        loads: (0..ld.len()).map(|k| Load { disk: ld[k], force: lf[k], t0: lt[k], ramp: lr[k] }).collect(),
        time: need(d, "time")?,
        step: need(d, "step")?,
        forces_stale: need(d, "forces_stale")?,
        order,
    };
    py.detach(|| {
        let mut sim = Simulation::new(&scene, opts)?;
        sim.import_state(state)?;
        Ok(sim)
    })
    .map_err(to_py)
}
