"""Sequential deposition: grains added to a running
simulation, released from rest at random horizontal positions. Where they are
released (`RELEASES`) and how they are fed in (`FEEDS`: layer by layer, one at a
time, or a rain at a given rate) are options; the default is the gentlest
reading, layers released just above what is under each grain. Reads
`granrs.Simulation` only."""

from __future__ import annotations

import math
import time as _time
from typing import Any

import numpy as np

from .._util import check_count
from ..simulation import Simulation

__all__ = ["deposit", "RELEASES", "FEEDS", "LOOSE_PACKING"]

#: Where a grain is released: ``drop_gap`` above the highest disk under it
#: ("surface"), above the top of the pile anywhere in the box ("pile"), or above
#: the final height of the system ("system", estimated with `LOOSE_PACKING`).
RELEASES = ("surface", "pile", "system")
#: How grains go in: random sequential layers ("layer"), one grain after the
#: previous one has landed ("single"), or a rain of ``rain_rate`` grains per unit
#: time and per ``<d>`` of width ("rain").
FEEDS = ("layer", "single", "rain")
#: Packing fraction used to estimate the final height for ``release="system"``:
#: below every packing fraction a static pile of these disks reaches (random loose
#: packing of 2-D disks is about 0.77), so the estimate lies above the final top.
LOOSE_PACKING = 0.70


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


def check_deposition(release: str = "surface", feed: str = "layer", drop_gap: float | None = None,
                     rain_rate: float | None = None, clear_fraction: float | None = None) -> None:
    """Raises ValueError for deposition options that cannot go together (see `deposit`)."""
    if release not in RELEASES:
        raise ValueError(f"release = {release!r}: expected one of {', '.join(map(repr, RELEASES))}")
    if feed not in FEEDS:
        raise ValueError(f"feed = {feed!r}: expected one of {', '.join(map(repr, FEEDS))}")
    if feed == "rain":
        if rain_rate is None:
            raise ValueError("feed = 'rain' needs rain_rate (grains per unit time and per <d> of width)")
        if not (math.isfinite(float(rain_rate)) and float(rain_rate) > 0):
            raise ValueError(f"rain_rate = {rain_rate!r}: must be a finite rate > 0")
    elif rain_rate is not None:
        raise ValueError(f"rain_rate = {rain_rate!r} is for feed = 'rain' only (feed = {feed!r})")
    if clear_fraction is not None:
        if feed != "layer":
            raise ValueError(f"clear_fraction = {clear_fraction!r} is for feed = 'layer' only (feed = {feed!r}: "
                             "a single grain or a rain does not wait for a layer)")
        if not (0.0 < float(clear_fraction) <= 1.0):
            raise ValueError(f"clear_fraction = {clear_fraction!r}: must be in (0, 1]")
    if drop_gap is not None and not (math.isfinite(float(drop_gap)) and float(drop_gap) >= 0):
        raise ValueError(f"drop_gap = {drop_gap!r}: must be a finite length >= 0")


def deposit(
    sim: Simulation,
    radii: np.ndarray,
    rng: np.random.Generator,
    *,
    release: str = "surface",
    feed: str = "layer",
    drop_gap: float | None = None,
    rain_rate: float | None = None,
    tries: int = 30,
    clear_fraction: float | None = None,
    check_every: int | None = None,
    max_wait_steps: int = 200_000,
    bar: Any = None,
) -> dict:
    """Sequential deposition: adds the grains of radii ``radii``,
    in order, to the running simulation ``sim``, each from rest at a random ``x`` (from
    ``rng``), and returns when every grain is in and has landed (not yet relaxed).

    Where a grain is released (``release``, one of `RELEASES`):

    - ``"surface"`` (default): ``drop_gap`` (default ``0.05 <d>``) above the highest
      disk under it, in the pile or still falling;
    - ``"pile"``: its bottom ``drop_gap`` above the current top of the pile (the highest
      disk anywhere in the box that touches something);
    - ``"system"``: its bottom ``drop_gap`` above the final height of the system,
      estimated from the grains' total area at packing fraction `LOOSE_PACKING`.

    In the last two a grain never starts lower than ``0.05 <d>`` above the disks
    under it (grains still in flight included), so nothing overlaps on insertion.

    How grains go in (``feed``, one of `FEEDS`):

    - ``"layer"`` (default): each layer is a random sequential adsorption: the next
      grain tries up to ``tries`` random ``x`` where it is horizontally clear of the
      grains already in this layer; the first grain that finds no room closes the
      layer. The run continues until a fraction ``clear_fraction`` (default 0.9) of
      the layer (all of the last one) has touched something or fallen by its own
      diameter, then the next layer goes in;
    - ``"single"``: one grain at a time; the next goes in when it has touched something;
    - ``"rain"``: ``rain_rate`` grains per unit time (``sqrt(<d>/g)``) and per ``<d>``
      of width, put in at the checks (a random sequential adsorption among those
      of one check); after the last one, the run continues until every grain has
      touched something.

    Checks every ``check_every`` steps (default about ``0.05 sqrt(<d>/g)``); each wait
    lasts at most ``max_wait_steps``. Options that cannot go together (``rain_rate``
    without a rain, ``clear_fraction`` without layers, a rain without a rate) raise
    ValueError (`check_deposition`).

    Returns counters: layers (insertion batches), steps, time, wall_s, and the grains'
    measured impact speeds in ``sqrt(g <d>)`` (``impact_speed_mean``,
    ``impact_speed_max``): the largest speed seen at a check up to the first check at
    which the grain touches something (a lower bound of the speed at impact).
    """
    check_deposition(release, feed, drop_gap, rain_rate, clear_fraction)
    radii = np.asarray(radii, dtype=np.float64)
    if radii.ndim != 1 or not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise ValueError("radii: must be a 1-D array of finite radii > 0")
    tries = check_count("tries", tries, 1)
    clear_fraction = 0.9 if clear_fraction is None else float(clear_fraction)
    d_mean = float(np.mean(2 * radii)) if len(radii) else 1.0
    drop_gap = 0.05 * d_mean if drop_gap is None else float(drop_gap)
    g = abs(sim.gravity) if sim.gravity != 0 else None
    if g is None:
        raise ValueError("gravity = 0: sequential deposition needs gravity along -z")
    if check_every is not None:
        check_every = check_count("check_every", check_every, 1)
    width = sim.width
    t0, s0, w0 = sim.time, sim.step_count, _time.perf_counter()
    k, layers, n = 0, 0, len(radii)
    min_gap = 0.05 * d_mean
    z_system = None
    if release == "system":
        pos, rad = sim.positions, sim.radius
        base = float(np.max(pos[:, 1] + rad)) if len(rad) else 0.0
        area = math.pi * float(np.sum(radii**2) + np.sum(rad[~sim.fixed] ** 2))
        z_system = base + area / (LOOSE_PACKING * width) + drop_gap
    # Every grain put in, and what the checks saw of it.
    all_ids: list[np.ndarray] = []
    seen_speed: list[np.ndarray] = []
    touched: list[np.ndarray] = []

    def pile_top() -> float:
        pos, rad = sim.positions, sim.radius
        on = sim.fixed | (_contact_counts(sim) > 0)
        return float(np.max(pos[on, 1] + rad[on])) if np.any(on) else -np.inf

    def release_z(x: float, r: float, pos: np.ndarray, rad: np.ndarray, top: float) -> float:
        clear = max(_insertion_height(pos, rad, width, x, r), r)
        if release == "surface":
            return clear + drop_gap
        target = (top + drop_gap + r) if release == "pile" else (z_system + r)
        return max(target, clear + min_gap)

    def batch(limit: int) -> tuple[list[float], list[float], list[float]]:
        nonlocal k
        pos, rad = sim.positions, sim.radius
        top = pile_top() if release == "pile" else 0.0
        lx: list[float] = []
        lr: list[float] = []
        lz: list[float] = []
        while k < n and len(lx) < limit:
            r = radii[k]
            placed = False
            for _ in range(tries):
                x = float(rng.uniform(0.0, width))
                if lx:
                    dx = np.asarray(lx) - x
                    dx -= width * np.round(dx / width)
                    if np.any(np.abs(dx) < np.asarray(lr) + r):
                        continue
                lx.append(x)
                lr.append(r)
                lz.append(release_z(x, r, pos, rad, top))
                placed = True
                break
            if not placed:
                break
            k += 1
        return lx, lr, lz

    def add(lx, lr, lz) -> np.ndarray:
        nonlocal layers
        ids = sim.add_disks(np.asarray(lx), np.asarray(lz), np.asarray(lr))
        all_ids.append(ids)
        seen_speed.append(np.zeros(len(ids)))
        touched.append(np.zeros(len(ids), dtype=bool))
        layers += 1
        if bar is not None:
            bar.update(len(ids))
            bar.set_postfix_str(f"batch {layers}, t={sim.time:.1f}", refresh=True)
        return ids

    def observe() -> np.ndarray:
        """Updates the impact speeds; returns the contact counts of every disk."""
        cnt = _contact_counts(sim)
        vel = sim.velocities
        for ids, sp, tc in zip(all_ids, seen_speed, touched):
            open_ = ~tc
            if open_.any():
                v = np.hypot(vel[ids[open_], 0], vel[ids[open_], 1])
                sp[open_] = np.maximum(sp[open_], v)
                tc[open_] = cnt[ids[open_]] > 0
        return cnt

    def step_every() -> int:
        # The step is known once free disks are in (it follows the lightest pair).
        return check_every or max(1, int(round(0.05 * math.sqrt(d_mean / g) / sim.dt)))

    if feed in ("layer", "single"):
        while k < n:
            lx, lr, lz = batch(1 if feed == "single" else n)
            if not lx:
                raise ValueError(
                    f"deposition: no room for a grain of radius {radii[k]:.4g} in a box of width {width:.4g}")
            ids = add(lx, lr, lz)
            z_start, diam = np.asarray(lz), 2 * np.asarray(lr)
            every = step_every()
            waited = 0
            landed = np.zeros(len(ids), dtype=bool)
            while True:
                sim.run(every)
                waited += every
                landed |= observe()[ids] > 0          # sticky: a bounce still counts
                if feed == "single":
                    clear = landed
                else:
                    clear = landed | (z_start - sim.positions[ids, 1] >= diam)
                # The last layer lands completely before the relaxation starts.
                need = clear_fraction if (k < n and feed == "layer") else 1.0
                if clear.mean() >= need or waited >= max_wait_steps:
                    break
    else:  # rain
        owed = 0.0
        every = None
        while k < n:
            if every is not None:
                owed += float(rain_rate) * (width / d_mean) * every * sim.dt / math.sqrt(d_mean / g)
            want = max(1, int(owed)) if every is None else int(owed)
            if want:
                lx, lr, lz = batch(want)
                if not lx:
                    raise ValueError(
                        f"deposition: no room for a grain of radius {radii[k]:.4g} in a box of width {width:.4g}")
                add(lx, lr, lz)
                owed -= len(lx)
            every = step_every()
            sim.run(every)
            observe()
        waited = 0
        while waited < max_wait_steps and not all(tc.all() for tc in touched):
            sim.run(every)
            waited += every
            observe()
    speeds = np.concatenate(seen_speed) / math.sqrt(g * d_mean) if seen_speed else np.zeros(0)
    return {"layers": layers, "steps": sim.step_count - s0, "time": sim.time - t0,
            "wall_s": _time.perf_counter() - w0, "drop_gap": drop_gap,
            "impact_speed_mean": float(speeds.mean()) if len(speeds) else float("nan"),
            "impact_speed_max": float(speeds.max()) if len(speeds) else float("nan")}
