"""Time against accuracy: ``python -m granrs bench accuracy [--quick] --out DIR``.

For each knob that trades run time for accuracy, this measures the time a run
takes and the error it makes against a tight reference run on the same sample,
and writes ``bench.json`` (one record per knob value) and ``pareto_<knob>.png``
(CPU time against error, log-log, the current default marked).

What is measured
----------------
One sample is prepared with the defaults (`granrs.prepare_sample`, ``threads=1``),
then relaxed further with the reference settings: that *unloaded state* is the
common start of every loaded run below, so the knobs are measured on the load
relaxation that produces the response, not on the (path dependent) preparation.
A loaded run is the paper's point load, ``F0 = 7 <m>g`` on the top disk
at the middle of the box, ramped over `granrs.protocol.default_ramp_time` (the
``ramp`` knob changes it) and relaxed to the static state.

Knobs (one varies, the others stay at the defaults, `DEFAULTS`):

- ``dt``: the step, ``t_c / k`` (``t_c`` = `Simulation.contact_time`); a step
  above the stability limit is recorded as *refused*, a run that blows up as
  *unstable*, one that does not reach the static state in 20 times the simulated
  time of the reference as *not converged*;
- ``tolerance``: the static criterion, ``tol_force`` with ``tol_velocity =
  tol_force / 10`` (the defaults' ratio). At the default step and method every
  tolerance follows one trajectory and stops it sooner or later, so the records
  also carry ``error_same_path``, against that trajectory's tight end (the
  reference tolerances at the default step): the tolerance's own error;
- ``dissipation``: how the static state is reached: FIRE (or FIRE 2.0, ``fire2``)
  with its largest step ``fire_dt_max * dt``, Cundall's local damping with ``alpha``, or the contact
  dashpots alone (``viscous``, the paper's dynamics). A frictional packing's
  static state depends on the path to it, so this error is largely *path
  dependence*, not a convergence error: another method reaches another static
  state, not a worse approximation of the reference one, and one sample cannot
  tell which is closer to the paper's;
- ``skin``: the Verlet skin of the neighbour list (a new `Simulation` through
  `Simulation.with_options`). The neighbour list is exact for any skin, so the
  error is measured against the default-skin run and should be zero or round-off;
  the time per step is what changes;
- ``ramp``: the load's ramp time in ``sqrt(<d>/g)`` (0: a step load), against
  `RAMP_REFERENCE`, the tight reference with a slow ramp (20); the records also
  carry ``error_vs_reference`` (peak error against the default-ramp reference).
  Like the dissipation, the ramp changes the path to the static state: with
  friction the response keeps changing, slowly, as the ramp gets slower;
- ``sleep``: disks at rest put to sleep during the load's relaxation
  (`Simulation.relax`'s ``sleep``): ``None`` (no sleeping, the default) or the
  force thresholds of the stages before the tolerance's (``()``: thresholds tied to
  the tolerance alone). The records carry ``awake_disk_steps`` (the engine's count
  of free disks integrated) and ``error_same_path``, against the run without
  sleeping at the same tolerance (sleeping's own error, to weigh against the
  ``tolerance`` knob's ``error_same_path``);
- ``cutoff_floor`` and ``cutoff_field``: the Gaussian CG cutoff (units of ``w``),
  on fixed forces (the reference run's): the floor-stress response on the
  reproduce grid of ``x`` and ``w`` (0.1 to 20 ``<d>``), and the 2-D contact
  stress ``sigma_zz`` on a grid of points at ``w = 2 <d>``. Reference: cutoff 10.

Errors (dimensionless; the reference is `REFERENCE`):

- ``error``: the response ``dfz`` (change of the vertical force on each floor
  disk), relative L2: ``|dfz - dfz_ref| / |dfz_ref|``;
- ``error_peak``: ``max |dfz - dfz_ref| / max |dfz_ref|``;
- ``error_cg``: the coarse-grained response ``sigma_zz(x)`` at ``w = 1 <d>``,
  ``max |sigma - sigma_ref| / max |sigma_ref|``;
- ``error_contacts``: the static contact forces of the loaded state, matched by
  pair ``(i, j)`` (a pair missing on one side counts with force 0), relative L2;
- ``error_floor``: the static floor forces ``fz`` of the loaded state, relative L2.
Each loaded record keeps its response ``dfz`` (per floor disk, at ``scene.x_floor``),
and ``reference.dfz`` the reference's, for other comparisons.
For the cutoff knobs ``error`` is the CG error described above.

Two records of knob ``reference`` calibrate the rest: the reference run again
(its error is 0 when the engine is deterministic) and the reference with the load
scaled by ``1 + 1e-6`` (response scaled back), whose error is the floor below which
a difference between two runs says nothing about a knob.

Times: ``wall_s`` (wall clock) and ``cpu_s`` (CPU of this process, all threads)
of the load relaxation alone (or of the CG evaluation); the engine runs on one
thread. On a shared machine wall time is noisy; CPU time is plotted.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import _granrs
from ..cg import floor_stress_from_forces, stress
from ..protocol import LOAD_FIRE_DT_MAX, LOAD_RAMP, PAPER, floor_fz, prepare_sample, top_disk
from ..simulation import Simulation
from .engine import machine

__all__ = [
    "Setting", "DEFAULTS", "REFERENCE", "SWEEPS", "QUICK_SWEEPS", "TINY_SWEEPS",
    "bench_accuracy", "plot_pareto",
]

F0 = PAPER["F0"]


@dataclass(frozen=True)
class Setting:
    """Everything that a loaded run's cost and accuracy depend on.

    ``dt_fraction``: the step is ``t_c / dt_fraction``; ``skin`` in units of ``<d>``;
    ``cutoff`` in units of ``w``; ``ramp``: the load's ramp time in units of
    ``sqrt(<d>/g)``; the rest are `Simulation.relax` arguments."""

    dt_fraction: float = 50.0
    tol_force: float = 1e-4
    tol_velocity: float = 1e-5
    method: str = "fire"
    fire_dt_max: float = 2.0
    alpha: float = 0.3
    skin: float = 0.1
    cutoff: float = 4.5
    ramp: float = LOAD_RAMP
    #: Sleeping in the load's relaxation: None (none) or the stages' force thresholds.
    sleep: tuple | None = None

    def describe(self) -> dict:
        return {"dt": f"t_c/{self.dt_fraction:g}", "tol_force": self.tol_force,
                "tol_velocity": self.tol_velocity, "method": self.method,
                "fire_dt_max": self.fire_dt_max, "alpha": self.alpha, "skin_d": self.skin,
                "cutoff_w": self.cutoff, "ramp_sqrt_d_g": self.ramp,
                "sleep_stages": None if self.sleep is None else list(self.sleep)}


#: The engine's and protocol's current defaults (FIRE's largest step that of the loads).
DEFAULTS = Setting(fire_dt_max=LOAD_FIRE_DT_MAX)
#: The tight reference every run is compared with (same sample, same unloaded state).
REFERENCE = Setting(dt_fraction=200.0, tol_force=1e-7, tol_velocity=1e-8, cutoff=10.0)
#: The ramp knob's reference: the tight reference with a slow ramp (the other knobs
#: are compared at the default ramp, so that each measures its own error on one path).
RAMP_REFERENCE = replace(REFERENCE, ramp=20.0)

# Knob values. Dissipation values are (method, fire_dt_max, alpha).
SWEEPS: dict[str, tuple] = {
    "dt": (10, 20, 25, 35, 50, 75, 100),
    "tolerance": (1e-2, 1e-3, 1e-4, 1e-5, 1e-6),
    "dissipation": (("fire", 1.0, 0.3), ("fire", 2.0, 0.3), ("fire", 3.0, 0.3), ("fire2", 1.0, 0.3),
                    ("fire2", 2.0, 0.3), ("local", 2.0, 0.3), ("local", 2.0, 0.7), ("viscous", 2.0, 0.3)),
    "skin": (0.05, 0.1, 0.2, 0.4),
    "ramp": (0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0),
    "sleep": (None, (), (1e-3,), (1e-2, 1e-3), (1e-1, 1e-2, 1e-3)),
    "cutoff_floor": (2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0),
    "cutoff_field": (2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0),
}
QUICK_SWEEPS: dict[str, tuple] = {
    "dt": (10, 25, 35, 50, 75, 100),
    "tolerance": (1e-2, 1e-3, 1e-4, 1e-5, 1e-6),
    "dissipation": (("fire", 1.0, 0.3), ("fire", 2.0, 0.3), ("fire", 3.0, 0.3), ("fire2", 2.0, 0.3),
                    ("local", 2.0, 0.3), ("viscous", 2.0, 0.3)),
    "skin": (0.05, 0.1, 0.2, 0.4),
    "ramp": (0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0),
    "sleep": (None, (), (1e-2, 1e-3), (1e-1, 1e-2, 1e-3)),
    "cutoff_floor": (2.0, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0),
    "cutoff_field": (2.0, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0),
}
#: A few values per knob, for tests on a tiny scene.
TINY_SWEEPS: dict[str, tuple] = {
    "dt": (10, 25, 50, 100),
    "tolerance": (1e-2, 1e-4, 1e-6),
    "dissipation": (("fire", 1.0, 0.3), ("fire", 2.0, 0.3), ("fire2", 2.0, 0.3), ("local", 2.0, 0.3)),
    "skin": (0.05, 0.1, 0.3),
    "ramp": (0.0, 1.0, 5.0),
    "sleep": (None, (1e-2, 1e-3)),
    "cutoff_floor": (2.0, 4.5, 6.0),
    "cutoff_field": (2.0, 4.5, 6.0),
}

_SCENES = {"quick": (900, 40), "full": (3600, 160)}


def _print(message: str) -> None:
    print(message, flush=True)


def _rel(diff: np.ndarray, ref: np.ndarray, kind: str = "l2") -> float:
    """Relative error of ``diff`` against the size of ``ref`` (L2 norms, or max norms)."""
    if kind == "l2":
        num, den = float(np.linalg.norm(diff)), float(np.linalg.norm(ref))
    else:
        num, den = float(np.max(np.abs(diff), initial=0.0)), float(np.max(np.abs(ref), initial=0.0))
    if den == 0.0:
        return 0.0 if num == 0.0 else math.inf
    return num / den


def _contact_vector(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    c = sim.contact_arrays()
    key = np.asarray(c["i"], dtype=np.int64) * sim.n_disks + np.asarray(c["j"], dtype=np.int64)
    return key, np.column_stack([c["fx"], c["fz"]])


def _contact_error(a: tuple[np.ndarray, np.ndarray], ref: tuple[np.ndarray, np.ndarray]) -> float:
    """Relative L2 distance of two contact-force sets matched by pair; a missing pair has force 0."""
    keys = np.union1d(a[0], ref[0])
    fa = np.zeros((len(keys), 2))
    fr = np.zeros((len(keys), 2))
    fa[np.searchsorted(keys, a[0])] = a[1]
    fr[np.searchsorted(keys, ref[0])] = ref[1]
    return _rel(fa - fr, fr)


@dataclass
class _Run:
    """One loaded run's outcome (``status``: ok, refused, unstable, not converged)."""

    status: str
    wall_s: float = math.nan
    cpu_s: float = math.nan
    steps: int = 0
    rebuilds: int = 0
    awake_disk_steps: int = 0
    dfz: np.ndarray | None = None
    fz: np.ndarray | None = None
    contacts: tuple | None = None
    message: str = ""
    sim: Simulation | None = None


@dataclass
class _Bench:
    unloaded: Simulation
    disk: int
    #: ``sqrt(<d>/g)``: the unit of `Setting.ramp`
    ramp_unit: float
    x_floor: np.ndarray
    fz0: np.ndarray
    d: float
    max_steps: int
    max_time: float | None = None

    def load(self, s: Setting, keep: bool = False, scale: float = 1.0) -> _Run:
        """The point-load relaxation with setting ``s``, from the common unloaded state
        (``keep``: the loaded simulation stays in the result). ``scale`` multiplies the
        load; the response and the forces are divided by it again."""
        base = self.unloaded
        skin = s.skin * self.d
        sim = base.copy() if math.isclose(skin, base.skin) else base.with_options(skin=skin)
        # A step above the dense-packing threshold warns; the sweep goes there on purpose,
        # so the warning is the run's message (in its record), not a warning of the run.
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            try:
                sim.dt = sim.contact_time / s.dt_fraction
            except ValueError as e:
                return _Run("refused", message=str(e))
        note = "; ".join(str(w.message) for w in caught)
        sim.apply_force([self.disk], 0.0, -F0 * scale, ramp_time=s.ramp * self.ramp_unit)
        r0 = sim.neighbor_rebuilds
        w0, c0 = time.perf_counter(), time.process_time()
        max_steps = self.max_steps
        if self.max_time is not None:
            max_steps = min(max_steps, int(math.ceil(self.max_time / sim.dt)))
        try:
            sleep = False if s.sleep is None else {"stages": list(s.sleep)}
            info = sim.relax(tol_force=s.tol_force, tol_velocity=s.tol_velocity, max_steps=max_steps,
                             method=s.method, alpha=s.alpha, fire_dt_max=s.fire_dt_max, sleep=sleep,
                             progress=False)
        except _granrs.InstabilityError as e:
            return _Run("unstable", wall_s=time.perf_counter() - w0, cpu_s=time.process_time() - c0,
                        message=str(e).splitlines()[0])
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        _, fz = floor_fz(sim)
        dfz = (fz - self.fz0) / scale
        key, f = _contact_vector(sim)
        return _Run("ok" if info["converged"] else "not converged", wall_s=wall, cpu_s=cpu,
                    steps=int(info["steps"]), rebuilds=sim.neighbor_rebuilds - r0,
                    awake_disk_steps=int(info["awake_disk_steps"]), dfz=dfz, fz=self.fz0 + dfz,
                    contacts=(key, f / scale), message=note, sim=sim if keep else None)


def _errors(run: _Run, ref: _Run, width: float, x_floor: np.ndarray, x_cg: np.ndarray, w_cg: float) -> dict:
    if run.dfz is None:
        return {k: None for k in ("error", "error_peak", "error_cg", "error_contacts", "error_floor")}
    s = floor_stress_from_forces(x_floor, run.dfz, width, x_cg, w_cg)
    s_ref = floor_stress_from_forces(x_floor, ref.dfz, width, x_cg, w_cg)
    return {
        "error": _rel(run.dfz - ref.dfz, ref.dfz),
        "error_peak": _rel(run.dfz - ref.dfz, ref.dfz, "max"),
        "error_cg": _rel(s - s_ref, s_ref, "max"),
        "error_contacts": _contact_error(run.contacts, ref.contacts),
        "error_floor": _rel(run.fz - ref.fz, ref.fz),
    }


def _time_call(fn: Callable[[], Any], min_s: float = 0.2) -> tuple[Any, float, float, int]:
    """Calls ``fn`` until ``min_s`` of wall time has passed; returns (result, wall, cpu per call, calls)."""
    w0, c0, n = time.perf_counter(), time.process_time(), 0
    while True:
        out = fn()
        n += 1
        wall = time.perf_counter() - w0
        if wall >= min_s:
            return out, wall / n, (time.process_time() - c0) / n, n


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _value_label(knob: str, value: Any) -> str:
    if knob == "reference":
        return "reference"
    if knob == "dt":
        return f"t_c/{value:g}"
    if knob == "tolerance":
        return f"{value:.0e}/{value / 10:.0e}"
    if knob == "dissipation":
        m, dtm, a = value
        return {"fire": f"fire {dtm:g}dt", "fire2": f"fire2 {dtm:g}dt", "local": f"local a={a:g}",
                "viscous": "viscous"}[m]
    if knob == "skin":
        return f"{value:g}<d>"
    if knob == "ramp":
        return f"ramp {value:g}"
    if knob == "sleep":
        return "no sleep" if value is None else "sleep " + (",".join(f"{t:g}" for t in value) or "tol")
    return f"{value:g}w"


def _setting_for(knob: str, value: Any, base: Setting = DEFAULTS) -> Setting:
    if knob == "dt":
        return replace(base, dt_fraction=float(value))
    if knob == "tolerance":
        return replace(base, tol_force=float(value), tol_velocity=float(value) / 10)
    if knob == "dissipation":
        m, dtm, a = value
        return replace(base, method=m, fire_dt_max=float(dtm), alpha=float(a))
    if knob == "skin":
        return replace(base, skin=float(value))
    if knob == "ramp":
        return replace(base, ramp=float(value))
    if knob == "sleep":
        return replace(base, sleep=None if value is None else tuple(float(t) for t in value))
    if knob in ("cutoff_floor", "cutoff_field"):
        return replace(base, cutoff=float(value))
    raise ValueError(f"knob = {knob!r}: expected one of {sorted(SWEEPS)}")


def _is_default(knob: str, value: Any) -> bool:
    return knob != "reference" and _setting_for(knob, value) == DEFAULTS


def bench_accuracy(
    out: str | Path,
    scene: str | tuple[int, int] = "quick",
    *,
    seed: int = 0,
    sweeps: dict[str, tuple] | None = None,
    knobs: tuple[str, ...] | None = None,
    check_reference: bool = True,
    path_sensitivity: float | None = 1e-6,
    max_steps: int = 3_000_000,
    max_time_factor: float = 20.0,
    plots: bool = True,
    log: Callable[[str], None] | None = _print,
) -> dict:
    """Runs the accuracy bench and writes ``bench.json`` and ``pareto_<knob>.png`` into ``out``.

    ``scene``: ``"quick"`` (900 bulk disks on 40 floor disks), ``"full"`` (the paper's
    3,600 on 160) or ``(n_bulk, n_floor)``. ``sweeps``: the knob values (default
    `QUICK_SWEEPS` for ``"quick"``, `SWEEPS` otherwise); ``knobs``: a subset of them.
    ``check_reference``: run the reference a second time and record its error
    (zero when the engine is deterministic). ``path_sensitivity``: also run the
    reference with the load scaled by ``1 + path_sensitivity`` (response scaled back),
    whose error shows how much an almost-identical path changes the result: the
    floor below which no knob's error means anything (``None``: skip). A run is
    stopped, as *not converged*, after ``max_steps`` or after ``max_time_factor`` times
    the simulated time the reference run took, whichever comes first. Returns the
    JSON document.
    """
    if isinstance(scene, str):
        if scene not in _SCENES:
            raise ValueError(f"scene = {scene!r}: expected 'quick', 'full' or (n_bulk, n_floor)")
        name, (n_bulk, n_floor) = scene, _SCENES[scene]
    else:
        n_bulk, n_floor = (int(v) for v in scene)
        name = f"{n_bulk}/{n_floor}"
    if sweeps is None:
        sweeps = QUICK_SWEEPS if name == "quick" else SWEEPS
    knobs = tuple(sweeps) if knobs is None else tuple(knobs)
    for k in knobs:
        if k not in SWEEPS:
            raise ValueError(f"knob = {k!r}: expected one of {sorted(SWEEPS)}")
        if k not in sweeps:
            raise ValueError(f"knob = {k!r} has no values in sweeps (it has {sorted(sweeps)})")
    say = log or (lambda _m: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    say(f"machine: {machine()}")
    say(f"sample: {n_bulk} bulk disks on {n_floor} floor disks, seed {seed}, defaults, 1 thread")
    w0, c0 = time.perf_counter(), time.process_time()
    sample = prepare_sample(seed=seed, n_bulk=n_bulk, n_floor=n_floor, threads=1, progress=False)
    prep = {"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0,
            "relax_steps": int(sample.metadata["sample"]["relax_steps"])}
    rep = sample.metadata["sample"]
    d = rep["r_min"] + rep["r_max"]       # the protocol's <d>: the expected bulk diameter
    # The common unloaded state: the sample relaxed further with the reference settings.
    unloaded = sample.copy()
    unloaded.dt = unloaded.contact_time / REFERENCE.dt_fraction
    w0 = time.perf_counter()
    info = unloaded.relax(tol_force=REFERENCE.tol_force, tol_velocity=REFERENCE.tol_velocity,
                          max_steps=max_steps, method=REFERENCE.method, fire_dt_max=REFERENCE.fire_dt_max,
                          progress=False)
    if not info["converged"]:
        raise RuntimeError(f"the unloaded reference state did not converge in {max_steps} steps")
    prep.update({"unloaded_reference_steps": int(info["steps"]), "unloaded_reference_wall_s":
                 time.perf_counter() - w0})
    x_floor, fz0 = floor_fz(unloaded)
    g = abs(unloaded.gravity) if unloaded.gravity else 1.0
    b = _Bench(unloaded=unloaded, disk=top_disk(unloaded, 0.5 * unloaded.width),
               ramp_unit=math.sqrt(d / g), x_floor=x_floor, fz0=fz0, d=d, max_steps=max_steps)
    say(f"  prepared in {prep['wall_s']:.1f} s ({prep['relax_steps']} relaxation steps); reference unloaded "
        f"state: {info['steps']} more steps. width {unloaded.width / d:.1f} <d>, t_c = "
        f"{unloaded.contact_time:.4g}, dt limit = t_c/{unloaded.contact_time / unloaded.dt_limit:.3g}")

    say("reference: " + ", ".join(f"{k} {v}" for k, v in REFERENCE.describe().items()))
    ref = b.load(REFERENCE, keep=True)
    if ref.status != "ok":
        raise RuntimeError(f"the reference run ended {ref.status}: {ref.message}")
    # A run that has not reached the static state after max_time_factor times the reference's
    # simulated time is stopped and recorded as not converged.
    b.max_time = max_time_factor * ref.steps * unloaded.contact_time / REFERENCE.dt_fraction
    say(f"  {ref.steps} steps, {ref.wall_s:.1f} s wall, {ref.cpu_s:.1f} s CPU; "
        f"-sum dfz = {-ref.dfz.sum():.6f} (F0 = {F0:g}); other runs stop after {b.max_time:.4g} time units "
        f"({max_time_factor:g} x the reference's)")
    x_cg = np.linspace(0.0, unloaded.width, int(round(unloaded.width / d * 4)), endpoint=False)
    w_err = 1.0 * d

    ref_sim = ref.sim         # the reference loaded state: its forces are the CG knobs' input

    records: list[dict] = []
    total = sum(len(sweeps[k]) for k in knobs) + int(check_reference) + int(path_sensitivity is not None)
    count = [0]
    header = (f"{'':>7} {'knob':<12} {'value':<14} {'status':<8} {'steps':>8} {'wall s':>8} {'cpu s':>8}"
              f" {'error':>9} {'peak':>9} {'cg w=1':>9} {'contacts':>9} {'same path':>9}")
    say(header)

    def emit(rec: dict) -> None:
        count[0] += 1
        records.append(rec)
        say(f"[{count[0]:>2}/{total:<2}] {rec['knob']:<12} {rec['label']:<14} {rec['status']:<8} "
            f"{_fmt(rec.get('steps')):>8} {_fmt(rec['wall_s']):>8} {_fmt(rec['cpu_s']):>8} "
            f"{_fmt(rec.get('error')):>9} {_fmt(rec.get('error_peak')):>9} {_fmt(rec.get('error_cg')):>9} "
            f"{_fmt(rec.get('error_contacts')):>9} {_fmt(rec.get('error_same_path')):>9}")

    def record(knob: str, value: Any, run: _Run, errs: dict, baseline: str, setting: Setting) -> dict:
        return {
            "knob": knob, "value": value if not isinstance(value, tuple) else list(value),
            "label": _value_label(knob, value), "default": _is_default(knob, value),
            "status": run.status, "message": run.message, "wall_s": run.wall_s, "cpu_s": run.cpu_s,
            "steps": run.steps, "rebuilds": run.rebuilds, "awake_disk_steps": run.awake_disk_steps,
            "ns_per_particle_step": (run.cpu_s / run.steps / unloaded.n_disks * 1e9) if run.steps else None,
            **errs, "baseline": baseline, "setting": setting.describe(),
            "dfz": None if run.dfz is None else [float(v) for v in run.dfz],
        }

    if check_reference:
        again = b.load(REFERENCE)
        emit(record("reference", "reference", again, _errors(again, ref, unloaded.width, x_floor, x_cg, w_err),
                    "reference", REFERENCE))

    if path_sensitivity is not None:
        eps = float(path_sensitivity)
        pert = b.load(REFERENCE, scale=1.0 + eps)
        rec = record("reference", "reference", pert, _errors(pert, ref, unloaded.width, x_floor, x_cg, w_err),
                     "reference", REFERENCE)
        rec.update({"value": f"F0 (1 + {eps:g})", "label": f"F0(1+{eps:g})"})
        emit(rec)

    cache: dict[Setting, _Run] = {}

    def loaded(s: Setting) -> _Run:
        if s not in cache:
            cache[s] = b.load(s)
        return cache[s]

    def ramp_reference() -> _Run:
        r = loaded(RAMP_REFERENCE)
        if r.status != "ok":
            raise RuntimeError(f"the slow-ramp reference ended {r.status}: {r.message}")
        return r

    for knob in knobs:
        for value in sweeps[knob]:
            s = _setting_for(knob, value)
            if knob in ("dt", "dissipation"):
                run = loaded(s)
                emit(record(knob, value, run, _errors(run, ref, unloaded.width, x_floor, x_cg, w_err),
                            "reference", s))
            elif knob == "tolerance":
                # Same step and method as the defaults: one trajectory, stopped earlier or later;
                # its tight end (the reference tolerances at the default step) isolates the tolerance.
                run = loaded(s)
                errs = _errors(run, ref, unloaded.width, x_floor, x_cg, w_err)
                tight = loaded(replace(DEFAULTS, tol_force=REFERENCE.tol_force, tol_velocity=REFERENCE.tol_velocity))
                same = _errors(run, tight, unloaded.width, x_floor, x_cg, w_err)
                errs.update({"error_same_path": same["error"], "error_contacts_same_path": same["error_contacts"],
                             "same_path_tight_steps": tight.steps})
                emit(record(knob, value, run, errs, "reference", s))
            elif knob == "skin":
                run = b.load(s)     # timed afresh: the default run may have been timed long before
                base = loaded(DEFAULTS)
                errs = _errors(run, base, unloaded.width, x_floor, x_cg, w_err)
                errs["error_vs_reference"] = _errors(run, ref, unloaded.width, x_floor, x_cg, w_err)["error"]
                emit(record(knob, value, run, errs, "default skin", s))
            elif knob == "ramp":
                # Against the slow-ramp reference; the same-ramp reference's error rides along.
                run = loaded(s)
                errs = _errors(run, ramp_reference(), unloaded.width, x_floor, x_cg, w_err)
                errs["error_vs_reference"] = _errors(run, ref, unloaded.width, x_floor, x_cg, w_err)["error_peak"]
                emit(record(knob, value, run, errs, f"reference, ramp {RAMP_REFERENCE.ramp:g}", s))
            elif knob == "sleep":
                # Against the reference, and against the run without sleeping at the
                # same tolerance: sleeping's own error.
                run = loaded(s)
                errs = _errors(run, ref, unloaded.width, x_floor, x_cg, w_err)
                plain = loaded(DEFAULTS)
                same = _errors(run, plain, unloaded.width, x_floor, x_cg, w_err)
                errs.update({"error_same_path": same["error"], "error_contacts_same_path": same["error_contacts"],
                             "awake_fraction": run.awake_disk_steps / max(1, plain.awake_disk_steps)})
                emit(record(knob, value, run, errs, "reference", s))
            elif knob == "cutoff_floor":
                emit(_cutoff_floor_record(value, ref, x_floor, unloaded.width, d, record, s))
            elif knob == "cutoff_field":
                emit(_cutoff_field_record(value, ref_sim, d, record, s))

    doc = {
        "machine": machine(),
        "scene": {"name": name, "n_bulk": n_bulk, "n_floor": n_floor, "seed": seed, "n_disks": unloaded.n_disks,
                  "width_d": unloaded.width / d, "mean_diameter": d, "contact_time": unloaded.contact_time,
                  "dt_limit": unloaded.dt_limit, "dt_limit_fraction": unloaded.contact_time / unloaded.dt_limit,
                  "load": {"F0": F0, "disk": b.disk, "x": 0.5 * unloaded.width,
                           "ramp_time": DEFAULTS.ramp * b.ramp_unit, "ramp_unit": b.ramp_unit},
                  "x_floor": [float(v) for v in x_floor],
                  "preparation": prep},
        "reference": {**REFERENCE.describe(), "steps": ref.steps, "wall_s": ref.wall_s, "cpu_s": ref.cpu_s,
                      "dfz": [float(v) for v in ref.dfz],
                      "cutoff_reference_w": REFERENCE.cutoff, "max_time_factor": max_time_factor,
                      "max_time": b.max_time,
                      "note": "every loaded run starts from the sample relaxed with the reference settings; "
                              "errors are against the reference run's response and loaded state"},
        "defaults": DEFAULTS.describe(),
        "errors": {
            "error": "response dfz per floor disk, |dfz - dfz_ref|_2 / |dfz_ref|_2 (cutoff knobs: CG error)",
            "error_peak": "max |dfz - dfz_ref| / max |dfz_ref|",
            "error_cg": "floor stress of the response at w = 1 <d>, max |s - s_ref| / max |s_ref|",
            "error_contacts": "contact forces of the loaded static state matched by (i, j), relative L2",
            "error_floor": "floor forces fz of the loaded static state, relative L2",
            "error_same_path": "tolerance knob: response vs the run at the default step and method with the "
                               "reference tolerances (the same trajectory, stopped later), relative L2",
        },
        "records": records,
        "total_wall_s": time.perf_counter() - t_start,
    }
    (out / "bench.json").write_text(json.dumps(doc, indent=1, default=_json_default))
    if plots:
        for knob in knobs:
            plot_pareto(doc, knob, out / f"pareto_{knob}.png")
    say(f"wrote bench.json and {len(knobs) if plots else 0} plots into {out.resolve()} "
        f"({doc['total_wall_s']:.0f} s)")
    return doc


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _cutoff_floor_record(value, ref: _Run, x_floor, width, d, record, s: Setting) -> dict:
    """Floor-stress response on the reproduce grid (x every <d>/4, w from 0.1 to 20 <d>)."""
    x = np.linspace(0.0, width, int(round(width / d * 4)), endpoint=False)
    w = d * np.round(np.concatenate([np.arange(0.1, 5.0, 0.1), np.arange(5.0, 20.01, 0.25)]), 10)
    s_ref = floor_stress_from_forces(x_floor, ref.dfz, width, x, w, cutoff=REFERENCE.cutoff, threads=1)
    sig, wall, cpu, calls = _time_call(
        lambda: floor_stress_from_forces(x_floor, ref.dfz, width, x, w, cutoff=float(value), threads=1))
    per_w = np.max(np.abs(sig - s_ref), axis=1) / np.max(np.abs(s_ref), axis=1)
    errs = {"error": float(per_w.max()), "error_peak": None, "error_cg": None, "error_contacts": None,
            "error_floor": None, "calls": calls, "w_of_max_error_d": float(w[np.argmax(per_w)] / d)}
    run = _Run("ok", wall_s=wall, cpu_s=cpu)
    return record("cutoff_floor", float(value), run, errs, f"cutoff {REFERENCE.cutoff:g} w", s)


def _cutoff_field_record(value, ref_sim: Simulation, d, record, s: Setting) -> dict:
    """2-D contact stress sigma_zz at w = 2 <d> on a grid of points spaced <d> inside the pile."""
    w = 2.0 * d
    pos = ref_sim.positions[~ref_sim.fixed]
    xs = np.arange(0.5 * d, ref_sim.width, d)
    zs = np.arange(d, float(pos[:, 1].max()), d)
    X, Z = np.meshgrid(xs, zs)
    pts = np.column_stack([X.ravel(), Z.ravel()])
    s_ref = stress(ref_sim, pts, w, cutoff=REFERENCE.cutoff, threads=1)[:, 1, 1]
    sig, wall, cpu, calls = _time_call(lambda: stress(ref_sim, pts, w, cutoff=float(value), threads=1)[:, 1, 1])
    errs = {"error": _rel(sig - s_ref, s_ref, "max"), "error_peak": None, "error_cg": None,
            "error_contacts": None, "error_floor": None, "calls": calls, "points": len(pts), "w_d": 2.0}
    run = _Run("ok", wall_s=wall, cpu_s=cpu)
    return record("cutoff_field", float(value), run, errs, f"cutoff {REFERENCE.cutoff:g} w", s)


_TITLES = {
    "ramp": "load ramp, sqrt(<d>/g) (against a slow-ramp reference)",
    "dt": "time step (others at defaults)",
    "tolerance": "static tolerance tol_force / tol_velocity",
    "dissipation": "dissipation to the static state (largely path dependence)",
    "skin": "neighbour skin (error vs the default skin)",
    "cutoff_floor": "CG cutoff, floor response (x, w grid)",
    "cutoff_field": "CG cutoff, 2-D sigma_zz at w = 2 <d>",
}


def plot_pareto(doc: dict, knob: str, path: str | Path) -> None:
    """``pareto_<knob>.png``: CPU seconds against error, log-log, each point labelled with
    its value, the default as a star, the Pareto front (no other point both faster and
    more accurate) as a line. Errors of exactly 0 are drawn at the bottom edge and
    said so; refused and unstable values are listed under the plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = [r for r in doc["records"] if r["knob"] == knob]
    ok = [r for r in recs if r.get("error") is not None and math.isfinite(r["cpu_s"]) and r["cpu_s"] > 0]
    bad = [f"{r['label']}: {r['status']}" for r in recs if r not in ok]
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    errs = [r["error"] for r in ok]
    pos = [e for e in errs if e > 0]
    floor = (min(pos) / 10) if pos else 1e-16
    ys = [e if e > 0 else floor for e in errs]
    xs = [r["cpu_s"] for r in ok]
    for n, (r, x, y) in enumerate(zip(ok, xs, ys)):
        marker, size = ("*", 160) if r["default"] else ("o", 36)
        color = "C3" if r["default"] else ("C0" if r["status"] == "ok" else "C1")
        ax.scatter([x], [y], marker=marker, s=size, color=color, zorder=3)
        lab = r["label"] + ("" if r["error"] > 0 else " (error 0)") + ("" if r["status"] == "ok" else f" ({r['status']})")
        # staggered, so that values of about the same cost stay readable
        ax.annotate(lab, (x, y), textcoords="offset points", xytext=(4, 4 - 9 * (n % 3)), fontsize=7)
    # Pareto front: sorted by time, keep points more accurate than every faster one.
    front, best = [], math.inf
    for x, y in sorted((x, y) for r, x, y in zip(ok, xs, ys) if r["status"] == "ok"):
        if y < best:
            front.append((x, y))
            best = y
    if len(front) > 1:
        ax.plot(*zip(*front), color="0.6", lw=1, zorder=1, label="Pareto front")
        ax.legend(fontsize=7, loc="lower left")
    if knob == "tolerance":
        same = [(r["cpu_s"], r["error_same_path"]) for r in ok if r.get("error_same_path")]
        if same:
            ax.scatter(*zip(*same), marker="s", s=30, facecolors="none", edgecolors="C2", zorder=2,
                       label="vs same step, reference tolerances")
            ax.legend(fontsize=7, loc="lower left")
    pert = [r for r in doc["records"] if r["knob"] == "reference" and r["value"] != "reference"
            and r.get("error")]
    if pert and knob in ("dt", "tolerance", "dissipation"):
        ax.axhline(pert[0]["error"], color="C1", ls="--", lw=1,
                   label=f"path sensitivity: reference with {pert[0]['value']}")
        ax.legend(fontsize=7, loc="lower left")
    ax.set_xscale("log")
    ax.set_yscale("log")
    # short tick labels: "2" rather than "2 x 10^0", so that minor ticks do not collide
    from matplotlib.ticker import FormatStrFormatter

    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(FormatStrFormatter("%g"))
    unit = "CG call" if knob.startswith("cutoff") else "load relaxation"
    ax.set_xlabel(f"CPU seconds per {unit}")
    what = doc["errors"]["error"] if not knob.startswith("cutoff") else "max |s - s_ref| / max |s_ref|"
    base = ok[0]["baseline"] if ok else "reference"
    ax.set_ylabel(f"error vs {base}")
    sc = doc["scene"]
    ax.set_title(f"{_TITLES.get(knob, knob)}\n{sc['n_bulk']} + {sc['n_floor']} disks; error: {what}",
                 fontsize=8)
    notes = []
    if bad:
        notes.append("not plotted: " + "; ".join(bad))
    if any(e == 0 for e in errs):
        notes.append(f"error exactly 0 drawn at {floor:.0e}")
    if notes:
        fig.text(0.01, 0.01, "\n".join(notes), fontsize=6, va="bottom")
    ax.grid(True, which="both", alpha=0.2)
    fig.tight_layout(rect=(0, 0.04 if notes else 0, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)
