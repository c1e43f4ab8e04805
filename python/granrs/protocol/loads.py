"""Loads on copies of a sample and their response at the floor (the paper's protocol):
the point load on the top disk, the uniform load on the top layer, slow load
removal. Reads the paper's parameters, the sample report's measurements and
`granrs.Simulation`."""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from .._util import check_count, check_finite, per_item
from ..simulation import Simulation
from .paper import PAPER
from .report import bulk_diameter, floor_fz, pile_height

__all__ = ["LOAD_FIRE_DT_MAX", "LOAD_RAMP", "LoadResponse", "top_disk", "top_layer", "default_ramp_time", "apply_load",
           "point_load", "uniform_load", "remove_load"]

#: FIRE's largest step, in units of ``dt``, when a load is relaxed. The floor
#: response's error is set by FIRE's largest step, not by ``dt`` alone
#: (``python -m granrs bench accuracy``, paper scene, against t_c/200 and
#: tolerances 1e-7/1e-8): up to 2 dt it is 1.06% of the response's peak, up to 1 dt
#: 0.46%, for 2.1x the steps; the aim is well under 1% of the peak.
#: The preparation keeps FIRE's own default (2 dt): it only picks the sample.
LOAD_FIRE_DT_MAX = 1.0

#: The load ramp, in units of ``sqrt(<d>/g)`` (`default_ramp_time`): comparable to a
#: loaded sample's relaxation time, as in the paper. Shorter ramps make the loading
#: more dynamic and the static state more dependent on the step (``python -m granrs
#: bench accuracy``, paper scene, a point load at the middle, FIRE up to 1 dt against
#: t_c/200 and tolerances 1e-7/1e-8 on the same ramp: 0.46% of the response's peak at
#: 5, 0.60% at 3, 2.75% at 2). Against a slow ramp (20) every ramp up to 5 is 4-8% of
#: the peak away: with friction the ramp chooses the path, like the dissipation.
LOAD_RAMP = 5.0


def top_disk(sim: Simulation, x: float) -> int:
    """The free disk seen first from above along the vertical line at ``x``
    (periodic): the top particle at ``x`` (point load)."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"x = {x!r}: must be finite")
    pos, rad, free = sim.positions, sim.radius, ~sim.fixed
    dx = pos[:, 0] - x
    dx -= sim.width * np.round(dx / sim.width)
    h2 = rad**2 - dx**2
    ok = free & (h2 > 0)
    if not ok.any():
        raise ValueError(f"x = {x}: no free disk crosses this vertical line")
    top = np.where(ok, pos[:, 1] + np.sqrt(np.clip(h2, 0, None)), -np.inf)
    return int(np.argmax(top))


def top_layer(sim: Simulation, z_min: float | None = None) -> np.ndarray:
    """Indices of the free disks with centres at ``z >= z_min`` (uniform load).

    Default ``z_min = min(20.5 <d>, h - 0.7 <d>)`` (``h``: `pile_height`): the paper's
    20.5 <d> in the paper's scene (there ``h ≈ 21.2 <d>`` and this takes about 140
    disks, the paper's ≈150), and in a lower scene the top layer cut at the same
    depth below its surface."""
    d = bulk_diameter(sim)
    if z_min is None:
        z_min = min(PAPER["uniform_z_min_d"] * d, pile_height(sim) - 0.7 * d)
    z_min = check_finite("z_min", z_min, "height")
    ids = np.flatnonzero(~sim.fixed & (sim.positions[:, 1] >= z_min))
    if len(ids) == 0:
        raise ValueError(f"z_min = {z_min}: no free disk has its centre that high")
    return ids


def uniform_forces(sample: Simulation, F0: float, angle: float, z_min: float | None = None):
    """The disks of `top_layer` (``z_min``) and the force on each, ``F0 / n_t`` pushing
    down at ``angle`` degrees to the horizontal: ``(ids, fx, fz, meta)``, ``meta`` the
    load's record (kind, F0, angle, n_t). The uniform loads of every response use it."""
    F0 = check_finite("F0", F0, "force")
    a = math.radians(check_finite("angle", angle, "angle in degrees"))
    ids = top_layer(sample, z_min)
    f = F0 / len(ids)
    return ids, f * math.cos(a), -f * math.sin(a), {"kind": "uniform", "F0": F0, "angle": float(angle),
                                                    "n_t": int(len(ids))}


@dataclass
class LoadResponse:
    """A loaded, relaxed copy of a sample and its response at the floor.

    ``dfz = fz_loaded - fz_unloaded`` per floor disk (at ``x_floor``); for a vertical
    compressive load ``F0``, ``-dfz.sum() ≈ F0``. ``applied`` is the total external
    force (x, z) at the end, ``relax`` the relaxation's dict, ``wall_s`` and ``cpu_s``
    its wall-clock and CPU (this process, all threads) seconds.
    """

    sim: Simulation
    ids: np.ndarray
    force: np.ndarray
    x_floor: np.ndarray
    fz_unloaded: np.ndarray
    fz_loaded: np.ndarray
    relax: dict
    ramp_time: float
    wall_s: float
    cpu_s: float = float("nan")
    meta: dict = field(default_factory=dict)

    @property
    def dfz(self) -> np.ndarray:
        return self.fz_loaded - self.fz_unloaded

    @property
    def applied(self) -> np.ndarray:
        return self.sim.external_forces().sum(axis=0)

    @property
    def steps(self) -> int:
        return int(self.relax["steps"])

    @property
    def disk_steps(self) -> int:
        """The free disks the load's relaxation integrated, summed over its steps (0
        without a simulated state)."""
        return int(self.relax.get("awake_disk_steps", 0))


def default_ramp_time(sim: Simulation) -> float:
    """Default load ramp: `LOAD_RAMP` ``sqrt(<d>/g)`` (``<d>``: the free disks' mean
    diameter; ``g = 1`` without gravity)."""
    g = abs(sim.gravity) if sim.gravity else 1.0
    return LOAD_RAMP * math.sqrt(bulk_diameter(sim) / g)


def apply_load(
    sample: Simulation,
    ids,
    fx,
    fz,
    *,
    ramp_time: float | None = None,
    tol_force: float | None = None,
    tol_velocity: float | None = None,
    max_steps: int = 2_000_000,
    method: str | None = None,
    fire_dt_max: float = LOAD_FIRE_DT_MAX,
    sleep: bool | dict = False,
    copy: bool = True,
    progress: bool | None = None,
) -> LoadResponse:
    """Loads a copy of ``sample`` (``copy=False``: the sample itself) with forces
    ``(fx, fz)`` on disks ``ids`` (scalars or one per id), ramped linearly from 0 over
    ``ramp_time`` (default `default_ramp_time`), relaxes to the static state with the
    tolerances and method of the sample's preparation (unless given; FIRE's step up
    to ``fire_dt_max * dt``, see `LOAD_FIRE_DT_MAX`), and returns the `LoadResponse`
    (floor forces of the loaded minus the unloaded state). ``sleep``: the
    relaxation's sleeping disks (`granrs.Simulation.relax`), off by default: measured
    on the paper's sample, every threshold that saves work makes the far tail of the
    response several times as wrong as the static tolerance does."""
    prep = sample.metadata.get("sample", {})
    tol_force = prep.get("tol_force", 1e-4) if tol_force is None else tol_force
    tol_velocity = prep.get("tol_velocity", 1e-5) if tol_velocity is None else tol_velocity
    method = prep.get("relax_method", "fire") if method is None else method
    ramp_time = default_ramp_time(sample) if ramp_time is None else float(ramp_time)
    if not (math.isfinite(ramp_time) and ramp_time >= 0):
        raise ValueError(f"ramp_time = {ramp_time!r}: must be a finite time >= 0")
    ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
    fx, fz = per_item("fx", fx, ids.shape), per_item("fz", fz, ids.shape)
    x_floor, fz0 = floor_fz(sample)
    w0, c0 = _time.perf_counter(), _time.process_time()
    sim = sample.copy() if copy else sample
    sim.apply_force(ids, fx, fz, ramp_time=ramp_time)
    info = sim.relax(tol_force=tol_force, tol_velocity=tol_velocity, max_steps=max_steps,
                     method=method, fire_dt_max=fire_dt_max, sleep=sleep, progress=progress)
    wall, cpu = _time.perf_counter() - w0, _time.process_time() - c0
    _, fz1 = floor_fz(sim)
    return LoadResponse(sim=sim, ids=ids, force=np.stack([fx, fz], axis=1), x_floor=x_floor,
                        fz_unloaded=fz0, fz_loaded=fz1, relax=info, ramp_time=ramp_time, wall_s=wall,
                        cpu_s=cpu)


def point_load(sample: Simulation, x: float, F0: float = PAPER["F0"], **kw) -> LoadResponse:
    """Point load: vertical compressive force ``F0`` (``<m> g``) on the
    top disk at ``x`` (`top_disk`), ramped and held until static (`apply_load` keywords)."""
    F0 = check_finite("F0", F0, "force")
    disk = top_disk(sample, x)
    r = apply_load(sample, [disk], 0.0, -F0, **kw)
    r.meta.update({"kind": "point", "x": float(x), "F0": float(F0), "disk": disk})
    return r


def uniform_load(sample: Simulation, F0: float = PAPER["F0"], angle: float = 90.0, z_min: float | None = None,
                 **kw) -> LoadResponse:
    """Uniform load: ``F0 / n_t`` on each of the ``n_t`` disks of
    `top_layer` (``z_min``), pushing down at ``angle`` degrees to the horizontal
    (90: vertical; 45: components ``(F cos 45°, -F sin 45°)``)."""
    ids, fx, fz, meta = uniform_forces(sample, F0, angle, z_min)
    r = apply_load(sample, ids, fx, fz, **kw)
    r.meta.update(meta)
    return r


def remove_load(
    sim: Simulation,
    ids=None,
    ramp_time: float | None = None,
    stages: int = 100,
    *,
    tol_force: float = 1e-4,
    tol_velocity: float = 1e-5,
    max_steps: int = 2_000_000,
    method: str = "fire",
    fire_dt_max: float = LOAD_FIRE_DT_MAX,
    progress: bool | None = None,
) -> dict:
    """Slow removal of the external loads on ``ids`` (default: every loaded disk) of
    ``sim``, in place: ``stages`` equal decrements over ``ramp_time`` (default
    `default_ramp_time`), then relaxation to the static state; returns the relax dict
    (its ``steps`` count the final relaxation, ``ramp_steps`` the staircase before it)."""
    ext = sim.external_forces()
    if ids is None:
        ids = np.flatnonzero(np.any(ext != 0, axis=1))
    ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
    stages = check_count("stages", stages, 1)
    ramp_time = default_ramp_time(sim) if ramp_time is None else float(ramp_time)
    f = ext[ids]
    per_stage = max(1, int(round(ramp_time / stages / sim.dt)))
    for s in range(1, stages + 1):
        frac = 1.0 - s / stages
        sim.apply_force(ids, f[:, 0] * frac, f[:, 1] * frac)
        if s < stages:
            sim.run(per_stage)
    info = sim.relax(tol_force=tol_force, tol_velocity=tol_velocity, max_steps=max_steps,
                     method=method, fire_dt_max=fire_dt_max, progress=progress)
    info["ramp_steps"] = per_stage * (stages - 1)
    return info
