"""Sequential deposition: grains added layer by layer
to a running simulation, each released from rest just above what is under it.
Reads `granrs.Simulation` only."""

from __future__ import annotations

import math
import time as _time
from typing import Any

import numpy as np

from .._util import check_count
from ..simulation import Simulation

__all__ = ["deposit"]


def _insertion_height(pos: np.ndarray, rad: np.ndarray, width: float, x: float, r: float) -> float:
    """Lowest centre height at ``x`` for a disk of radius ``r`` clear of every disk (pos, rad)."""
    dx = pos[:, 0] - x
    dx -= width * np.round(dx / width)
    reach = rad + r
    m = np.abs(dx) < reach
    if not np.any(m):
        return -np.inf
    return float(np.max(pos[m, 1] + np.sqrt(reach[m] ** 2 - dx[m] ** 2)))


def _contact_counts(sim: Simulation) -> np.ndarray:
    c = sim.contact_arrays()
    n = sim.n_disks
    return np.bincount(c["i"], minlength=n) + np.bincount(c["j"], minlength=n)


def deposit(
    sim: Simulation,
    radii: np.ndarray,
    rng: np.random.Generator,
    *,
    drop_gap: float | None = None,
    tries: int = 30,
    clear_fraction: float = 0.9,
    check_every: int | None = None,
    max_wait_steps: int = 200_000,
    bar: Any = None,
) -> dict:
    """Sequential deposition: adds the grains of radii ``radii``,
    in order, to the running simulation ``sim``, layer by layer, and returns when every
    grain is in and has landed (not yet relaxed).

    Each layer is built by random sequential adsorption: the next grain tries up to
    ``tries`` random ``x`` (from ``rng``) where it is horizontally clear of the grains
    already in this layer, and is released from rest ``drop_gap`` (default
    ``0.05 <d>``) above the highest disk under it; the first grain that finds no
    room closes the layer. The run continues until a fraction ``clear_fraction`` of
    the layer (all of the last one) has touched something or fallen by its own
    diameter (checked every ``check_every`` steps, default about ``0.05 sqrt(<d>/g)``;
    at most ``max_wait_steps``), then the next layer goes in.

    Returns counters: layers, steps, time, wall_s.
    """
    radii = np.asarray(radii, dtype=np.float64)
    if radii.ndim != 1 or not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise ValueError("radii: must be a 1-D array of finite radii > 0")
    tries = check_count("tries", tries, 1)
    if not (0.0 < float(clear_fraction) <= 1.0):
        raise ValueError(f"clear_fraction = {clear_fraction!r}: must be in (0, 1]")
    d_mean = float(np.mean(2 * radii)) if len(radii) else 1.0
    drop_gap = 0.05 * d_mean if drop_gap is None else float(drop_gap)
    if not (math.isfinite(drop_gap) and drop_gap >= 0):
        raise ValueError(f"drop_gap = {drop_gap!r}: must be a finite length >= 0")
    g = abs(sim.gravity) if sim.gravity != 0 else None
    if g is None:
        raise ValueError("gravity = 0: sequential deposition needs gravity along -z")
    if check_every is not None:
        check_every = check_count("check_every", check_every, 1)
    width = sim.width
    t0, s0, w0 = sim.time, sim.step_count, _time.perf_counter()
    k, layers, n = 0, 0, len(radii)
    while k < n:
        pos, rad = sim.positions, sim.radius
        lx: list[float] = []
        lr: list[float] = []
        lz: list[float] = []
        while k < n:
            r = radii[k]
            placed = False
            for _ in range(tries):
                x = float(rng.uniform(0.0, width))
                if lx:
                    dx = np.asarray(lx) - x
                    dx -= width * np.round(dx / width)
                    if np.any(np.abs(dx) < np.asarray(lr) + r):
                        continue
                z = max(_insertion_height(pos, rad, width, x, r), r) + drop_gap
                lx.append(x)
                lr.append(r)
                lz.append(z)
                placed = True
                break
            if not placed:
                break
            k += 1
        if not lx:
            raise ValueError(
                f"deposition: no room for a grain of radius {radii[k]:.4g} in a box of width {width:.4g}")
        ids = sim.add_disks(np.asarray(lx), np.asarray(lz), np.asarray(lr))
        z_start, diam = np.asarray(lz), 2 * np.asarray(lr)
        layers += 1
        if bar is not None:
            bar.update(len(ids))
            bar.set_postfix_str(f"layer {layers}, t={sim.time:.1f}", refresh=True)
        # The step is known once free disks are in (it follows the lightest pair).
        every = check_every or max(1, int(round(0.05 * math.sqrt(d_mean / g) / sim.dt)))
        waited = 0
        landed = np.zeros(len(ids), dtype=bool)
        while True:
            sim.run(every)
            waited += every
            landed |= _contact_counts(sim)[ids] > 0          # sticky: a bounce still counts
            clear = landed | (z_start - sim.positions[ids, 1] >= diam)
            # The last layer lands completely before the relaxation starts.
            need = clear_fraction if k < n else 1.0
            if clear.mean() >= need or waited >= max_wait_steps:
                break
    return {"layers": layers, "steps": sim.step_count - s0, "time": sim.time - t0,
            "wall_s": _time.perf_counter() - w0}
