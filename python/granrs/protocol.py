"""The paper's samples and loads (SPEC sections 1 and 4).

This module owns the preparation protocol of Goldenberg et al.: the floor of
fixed, non-touching disks, the sequential deposition of the bulk grains, the
relaxation to the numerically static *unloaded* state, and the loads applied to
copies of it (a point load on a top disk, a uniform load on the top layer) with
their *response* at the floor.

Units and conventions
---------------------
Lengths are in the user's units; the defaults are the paper's, ``<m> = g =
R_max = 1`` (so ``R_min = 0.5`` and ``<d> = 1.5``): the areal density is chosen
so that the *expected* bulk mass is 1 (``rho = 1 / (pi <R^2>)`` for radii
uniform in ``(R_min, R_max)``). Reports quote lengths also in ``<d>``, the
expected bulk diameter ``R_min + R_max``. ``x`` is horizontal and periodic,
``z`` vertical, gravity along ``-z``; floor centres sit at ``z = 0``.

Floor forces (`floor_fz`) are ``f_iz``, the vertical contact force exerted
*on* floor disk ``i`` by the grains (negative: the floor is pushed down); the
floor stress of SPEC section 5 is ``sigma_zz = -sum f_iz (kernel)``. A vertical
compressive load ``F0`` therefore changes ``sum_i f_iz`` by ``-F0``.

Choices made where the paper is silent (and why)
------------------------------------------------
- Floor gaps are uniform in ``floor_gap = (0.01, 0.05) R_min``: non-touching,
  far below ``2 R_min`` (nothing falls through) and small, so that the width is
  about 172 ``<d>`` for 160 floor disks (SPEC section 1).
- Deposition goes in *layers*: each layer is a random sequential adsorption of
  the next grains (radii pre-drawn, in order, so that rejection does not bias
  the size distribution) at random ``x``, horizontally disjoint from each other,
  each released from rest ``drop_gap`` (0.05 ``<d>``) above the highest disk
  under it, in the pile or still falling. The next layer goes in as soon as 90%
  (``clear_fraction``) of the previous one has landed (touched something) or
  fallen by its own diameter; new grains go in above the stragglers (the height
  rule sees them), so nothing overlaps on insertion, many grains are in flight
  at once, and none falls from much more than a diameter above what is under
  it. The last layer lands completely before the relaxation.
- Deposition runs with the physical dynamics (contact dashpots) at a step of
  ``t_c / 25`` for the lightest pair the radii allow (``deposit_dt_factor=2``:
  half the steps; packing fraction and coordination stay within the
  sample-to-sample scatter). The finished sample goes back to the engine's
  default ``t_c / 50`` before the final relaxation; that one and every loaded
  relaxation use FIRE (`granrs.Simulation.relax`), the engine's default.
- The pile height ``h`` is the mean, over vertical lines spaced by ``<d>/4``,
  of the top of the highest disk crossing the line; the packing fraction is
  measured in the band ``2 <d> < z < h - 2 <d>`` (away from floor and surface).
- Rattlers are free disks with fewer than 2 contacts, removed iteratively (under
  gravity a static sample has none: a disk with fewer than 2 contacts falls); the
  coordination number is the mean number of contacts of the other free disks
  (contacts with the floor included). Sliding contacts are those at the Coulomb
  bound (the engine's flag); the report also counts those at >= 95% of it.
- Slow removal of a load (`remove_load`) is a staircase of ``stages`` equal
  decrements over ``ramp_time`` (the engine ramps loads up, not down).

Examples
--------
>>> import granrs
>>> sample = granrs.prepare_sample(seed=1, n_bulk=200, n_floor=16, progress=False)
>>> sample.metadata["sample"]["converged"]
True
>>> resp = granrs.point_load(sample, x=0.5 * sample.width, F0=1.0, progress=False)
>>> bool(abs(-resp.dfz.sum() - 1.0) < 0.02)   # the floor carries the extra unit load
True
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._scene import Scene
from .cg import floor_forces as _cg_floor_forces
from .simulation import Simulation

__all__ = [
    "PAPER",
    "Floor",
    "LoadResponse",
    "paper_density",
    "make_floor",
    "deposit",
    "prepare_sample",
    "sample_report",
    "format_report",
    "pile_height",
    "packing_fraction",
    "rattlers",
    "floor_fz",
    "top_disk",
    "top_layer",
    "apply_load",
    "point_load",
    "uniform_load",
    "remove_load",
]

#: The paper's scene (SPEC sections 1-2), in units <m> = g = R_max = 1.
PAPER: dict[str, Any] = {
    "n_bulk": 3600,
    "n_floor": 160,
    "r_max": 1.0,
    "r_min": 0.5,
    "floor_r_min_factor": 1.2,
    "gravity": 1.0,
    "kn": 1.5e4,
    "kt_ratio": 0.5,
    "mu": 0.5,
    "damping_ratio": 1.0,
    "F0": 7.0,
    "uniform_z_min_d": 20.5,
}


#: FIRE's largest step, in units of ``dt``, when a load is relaxed. The floor
#: response's error is set by FIRE's largest step, not by ``dt`` alone
#: (``python -m granrs bench accuracy``, paper scene, against t_c/200 and
#: tolerances 1e-7/1e-8): up to 2 dt it is 1.06% of the response's peak, up to 1 dt
#: 0.46%, for 2.1x the steps. SPEC section 3 asks for well under 1% of the peak.
#: The preparation keeps FIRE's own default (2 dt): it only picks the sample.
LOAD_FIRE_DT_MAX = 1.0


def _check_positive(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} = {value!r}: must be a finite number > 0")
    return v


def _check_count(name: str, value: int, minimum: int) -> int:
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: must be an integer >= {minimum}") from None
    if v != value or v < minimum:
        raise ValueError(f"{name} = {value!r}: must be an integer >= {minimum}")
    return v


def _radii_range(r_min: float | None, r_max: float) -> tuple[float, float]:
    r_max = _check_positive("r_max", r_max)
    r_min = 0.5 * r_max if r_min is None else _check_positive("r_min", r_min)
    if r_min > r_max:
        raise ValueError(f"r_min = {r_min} > r_max = {r_max}: need r_min <= r_max")
    return r_min, r_max


def paper_density(r_min: float = 0.5, r_max: float = 1.0, mean_mass: float = 1.0) -> float:
    """Areal density giving an expected mass ``mean_mass`` to disks with radii uniform in
    ``(r_min, r_max)``: ``mean_mass / (pi <R^2>)``, ``<R^2> = (r_max^3 - r_min^3) / (3 (r_max - r_min))``.

    >>> round(paper_density(0.5, 1.0), 6)
    0.545674
    """
    r_min, r_max = _radii_range(r_min, r_max)
    if r_max > r_min:
        r2 = (r_max**3 - r_min**3) / (3.0 * (r_max - r_min))
    else:
        r2 = r_max**2
    return _check_positive("mean_mass", mean_mass) / (math.pi * r2)


# ----- the floor ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Floor:
    """A row of fixed, non-touching disks at ``z = 0`` spanning the periodic width.

    ``gaps[k]`` is the surface-to-surface gap between disk ``k`` and disk ``k + 1``
    (the last one wraps around to disk 0 through the periodic boundary).
    """

    x: np.ndarray
    radius: np.ndarray
    gaps: np.ndarray
    width: float


def make_floor(
    n_floor: int = 160,
    *,
    r_min: float | None = None,
    r_max: float = 1.0,
    radius_range: tuple[float, float] | None = None,
    floor_gap: tuple[float, float] = (0.01, 0.05),
    rng: np.random.Generator | int | None = None,
) -> Floor:
    """The floor of SPEC section 1: ``n_floor`` disks with radii uniform in
    ``radius_range`` (default ``(1.2 r_min, r_max)``), centres at ``z = 0``, separated
    by gaps uniform in ``floor_gap`` (in units of ``r_min``); the periodic width is the
    sum of the diameters and gaps. Gaps must stay in ``(0, 2)`` ``r_min`` so that
    no disk touches another and no bulk disk (radius >= ``r_min``) falls through.

    >>> f = make_floor(160, rng=0)
    >>> 170 < f.width / 1.5 < 175            # width in <d> = 1.5 R_max
    True
    """
    n_floor = _check_count("n_floor", n_floor, 2)
    r_min, r_max = _radii_range(r_min, r_max)
    lo, hi = radius_range if radius_range is not None else (1.2 * r_min, r_max)
    if not (0 < lo <= hi):
        raise ValueError(f"radius_range = {(lo, hi)}: need 0 < low <= high")
    g_lo, g_hi = (float(v) for v in floor_gap)
    if not (0.0 < g_lo <= g_hi < 2.0):
        raise ValueError(
            f"floor_gap = {floor_gap}: need 0 < low <= high < 2 (in units of r_min) so that the floor "
            "disks do not touch and no bulk disk falls through")
    rng = np.random.default_rng(rng)
    radius = rng.uniform(lo, hi, n_floor)
    gaps = rng.uniform(g_lo, g_hi, n_floor) * r_min
    step = radius + gaps + np.roll(radius, -1)       # centre k -> centre k+1
    x = np.concatenate([[0.0], np.cumsum(step[:-1])]) + radius[0]
    width = float(np.sum(2.0 * radius + gaps))
    return Floor(x=x, radius=radius, gaps=gaps, width=width)


# ----- sequential deposition -----------------------------------------------------------------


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
    """Sequential deposition (SPEC section 4, item 2): adds the grains of radii ``radii``,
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
    tries = _check_count("tries", tries, 1)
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
        check_every = _check_count("check_every", check_every, 1)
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


# ----- measurements on a sample --------------------------------------------------------------


def _bulk_d(sim: Simulation) -> float:
    free = ~sim.fixed
    return float(np.mean(2 * sim.radius[free])) if np.any(free) else float(np.mean(2 * sim.radius))


def pile_height(sim: Simulation, spacing: float | None = None) -> float:
    """Mean height of the pile's top surface: over vertical lines ``spacing`` apart
    (default ``<d>/4``), the top of the highest disk crossing each line, averaged."""
    spacing = _bulk_d(sim) / 4 if spacing is None else _check_positive("spacing", spacing)
    pos, rad, width = sim.positions, sim.radius, sim.width
    xs = np.arange(0.0, width, spacing)
    top = np.full(len(xs), -np.inf)
    for start in range(0, len(xs), 256):
        xb = xs[start:start + 256]
        dx = pos[None, :, 0] - xb[:, None]
        dx -= width * np.round(dx / width)
        h2 = rad[None, :] ** 2 - dx**2
        zt = np.where(h2 > 0, pos[None, :, 1] + np.sqrt(np.clip(h2, 0, None)), -np.inf)
        top[start:start + 256] = zt.max(axis=1)
    return float(np.mean(top))


def _area_below(zc: np.ndarray, r: np.ndarray, y: float) -> np.ndarray:
    u = np.clip((y - zc) / r, -1.0, 1.0)
    return r**2 * (u * np.sqrt(1 - u**2) + np.arcsin(u) + np.pi / 2)


def packing_fraction(sim: Simulation, z_lo: float | None = None, z_hi: float | None = None) -> float:
    """Area fraction of the free disks between ``z_lo`` and ``z_hi`` (exact disk-slab
    intersections); defaults ``2 <d>`` and ``h - 2 <d>`` (`pile_height`)."""
    d = _bulk_d(sim)
    z_lo = 2 * d if z_lo is None else float(z_lo)
    z_hi = pile_height(sim) - 2 * d if z_hi is None else float(z_hi)
    if not z_hi > z_lo:
        raise ValueError(f"packing_fraction: empty band z_lo = {z_lo:.4g} >= z_hi = {z_hi:.4g}")
    free = ~sim.fixed
    zc, r = sim.positions[free, 1], sim.radius[free]
    area = _area_below(zc, r, z_hi) - _area_below(zc, r, z_lo)
    return float(area.sum() / (sim.width * (z_hi - z_lo)))


def rattlers(sim: Simulation, contacts: dict | None = None) -> np.ndarray:
    """Boolean mask of the rattlers: free disks with fewer than 2 contacts, removed
    iteratively (a contact with a rattler does not count)."""
    c = sim.contact_arrays() if contacts is None else contacts
    i, j = np.asarray(c["i"]), np.asarray(c["j"])
    n, fixed = sim.n_disks, sim.fixed
    out = np.zeros(n, dtype=bool)
    while True:
        keep = ~(out[i] | out[j])
        cnt = np.bincount(i[keep], minlength=n) + np.bincount(j[keep], minlength=n)
        new = (~fixed) & (~out) & (cnt < 2)
        if not new.any():
            return out
        out |= new


def sample_report(sim: Simulation, relax_info: dict | None = None) -> dict:
    """What a user needs to know about a static sample: width and height (also in
    ``<d>``), packing fraction, coordination, rattlers, sliding contacts, overlaps,
    the floor load against the weight, and (if given) the relaxation residuals."""
    c = sim.contact_arrays()
    d = _bulk_d(sim)
    fixed = sim.fixed
    free = ~fixed
    h = pile_height(sim)
    ratt = rattlers(sim, c)
    i, j = c["i"], c["j"]
    active = ~(ratt[i] | ratt[j])
    n = sim.n_disks
    cnt = np.bincount(i[active], minlength=n) + np.bincount(j[active], minlength=n)
    cnt_all = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    core = free & ~ratt
    r_small = np.minimum(sim.radius[i], sim.radius[j]) if len(i) else np.zeros(0)
    x_floor, fz_floor = floor_fz(sim)
    weight = float(np.sum(sim.mass[free])) * sim.gravity
    try:
        phi = packing_fraction(sim)
    except ValueError:
        phi = float("nan")
    rep = {
        "n_bulk": int(free.sum()),
        "n_floor": int(fixed.sum()),
        "mean_diameter": d,
        "width": sim.width,
        "width_d": sim.width / d,
        "height": h,
        "height_d": h / d,
        "aspect_ratio": sim.width / h,
        "packing_fraction": phi,
        "n_contacts": int(len(i)),
        "coordination": float(cnt[core].mean()) if core.any() else float("nan"),
        "coordination_all": float(cnt_all[free].mean()) if free.any() else float("nan"),
        "n_rattlers": int(ratt.sum()),
        "n_sliding": int(np.sum(c["sliding"])),
        # Contacts close to the Coulomb bound (|ft| >= 0.95 mu |fn|): those a load can make slide.
        "n_near_sliding": int(np.sum(np.abs(c["ft"]) >= 0.95 * sim.params["mu"] * np.abs(c["fn"])))
        if sim.params["mu"] > 0 else 0,
        "max_overlap_rel": float(np.max(c["overlap"] / r_small)) if len(i) else 0.0,
        "min_z_bulk": float(np.min(sim.positions[free, 1])) if free.any() else float("nan"),
        "floor_load_over_weight": float(-fz_floor.sum() / weight) if weight else float("nan"),
        "dt": sim.dt,
        "time": sim.time,
        "step_count": sim.step_count,
    }
    if relax_info is not None:
        rep.update({
            "converged": bool(relax_info["converged"]),
            "relax_steps": int(relax_info["steps"]),
            "max_force": float(relax_info["max_force"]),
            "max_torque": float(relax_info.get("max_torque", float("nan"))),
            "max_velocity": float(relax_info["max_velocity"]),
            "max_omega": float(relax_info.get("max_omega", float("nan"))),
        })
    return rep


def format_report(rep: dict) -> str:
    """A few readable lines from a `sample_report` (or ``sim.metadata["sample"]``)."""
    lines = [
        f"sample: {rep['n_bulk']} bulk disks on {rep['n_floor']} floor disks, <d> = {rep['mean_diameter']:.4g}",
        f"  width {rep['width']:.4g} = {rep['width_d']:.2f} <d>, height {rep['height']:.4g} = "
        f"{rep['height_d']:.2f} <d> (aspect {rep['aspect_ratio']:.2f}), packing fraction {rep['packing_fraction']:.4f}",
        f"  {rep['n_contacts']} contacts, coordination {rep['coordination']:.3f} without rattlers "
        f"({rep['coordination_all']:.3f} all), {rep['n_rattlers']} rattlers, {rep['n_sliding']} sliding contacts "
        f"({rep['n_near_sliding']} at >= 95% of the Coulomb bound)",
        f"  max overlap {rep['max_overlap_rel']:.2e} of the smaller radius; floor load / weight = "
        f"{rep['floor_load_over_weight']:.6f}",
    ]
    if "relax_steps" in rep:
        lines.append(
            f"  relaxation: {rep['relax_steps']} steps, converged={rep['converged']}, residuals "
            f"max|F| {rep['max_force']:.2e} <m>g, max|v| {rep['max_velocity']:.2e} sqrt(g<d>), "
            f"max|tau|/R {rep['max_torque']:.2e}, max|w|R {rep['max_omega']:.2e}")
    if "wall_s" in rep:
        t = rep["timings"]
        lines.append(
            f"  wall time {rep['wall_s']:.1f} s, CPU {rep['cpu_s']:.1f} s (deposition {t['deposition_s']:.1f} s "
            f"in {rep['deposition_steps']} steps, {rep['layers']} layers; relaxation {t['relaxation_s']:.1f} s)")
    return "\n".join(lines)


# ----- preparation ---------------------------------------------------------------------------


def prepare_sample(
    seed: int = 0,
    n_bulk: int = 3600,
    n_floor: int = 160,
    *,
    r_max: float = 1.0,
    r_min: float | None = None,
    floor_radius_range: tuple[float, float] | None = None,
    floor_gap: tuple[float, float] = (0.01, 0.05),
    gravity: float = 1.0,
    kn: float = 1.5e4,
    kt: float | None = None,
    mu: float = 0.5,
    damping_ratio: float = 1.0,
    density: float | None = None,
    mu_fixed: float | None = None,
    dt: float | None = None,
    deposit_dt_factor: float = 2.0,
    drop_gap: float | None = None,
    clear_fraction: float = 0.9,
    tol_force: float = 1e-4,
    tol_velocity: float = 1e-5,
    relax_method: str = "fire",
    max_relax_steps: int = 2_000_000,
    threads: int | None = None,
    progress: bool | None = True,
) -> Simulation:
    """The relaxed, unloaded sample of SPEC section 4 (items 1-2), as a `granrs.Simulation`.

    Lays the floor (`make_floor`), deposits ``n_bulk`` grains with radii uniform in
    ``(r_min, r_max)`` (`deposit`) and relaxes to the numerically static state
    (``sim.relax(tol_force, tol_velocity, method=relax_method)``). Everything random
    comes from ``numpy.random.default_rng(seed)``: the same seed gives the same
    sample, bit for bit.

    Defaults are the paper's, in units ``<m> = g = R_max = 1``: ``r_min = r_max / 2``,
    ``kn = 1.5e4``, ``kt = 0.5 kn``, ``mu = 0.5``, critical normal damping, and
    ``density = paper_density(r_min, r_max)`` (expected bulk mass 1).

    Parameters
    ----------
    seed : seed of the NumPy generator (floor radii and gaps, bulk radii, drop positions).
    n_bulk, n_floor : numbers of bulk grains and floor disks (the width follows from the floor).
    r_max, r_min : bulk radii range (length unit; ``r_min`` defaults to ``r_max / 2``).
    floor_radius_range : floor radii range, default ``(1.2 r_min, r_max)``.
    floor_gap : floor gaps range in units of ``r_min`` (see `make_floor`).
    gravity, kn, kt, mu, damping_ratio, density, mu_fixed : the `granrs.Scene`
        parameters (``kt`` defaults to ``0.5 kn``; ``mu_fixed``, the friction between
        grains and floor, to ``mu``).
    dt : step of the finished sample (default ``t_c / 50``, the engine's).
    deposit_dt_factor : deposition step in units of ``t_c / 50`` of the lightest possible pair.
    drop_gap, clear_fraction : see `deposit`.
    tol_force, tol_velocity, relax_method, max_relax_steps : the final relaxation
        (`granrs.Simulation.relax`); loads on this sample reuse them by default.
    threads : engine threads (``None``: ``RAYON_NUM_THREADS`` / all cores).
    progress : show tqdm bars.

    Notes
    -----
    The sample report (`sample_report` plus timings and the deposition counters) is
    stored in ``sim.metadata["sample"]``; print it with
    ``print(granrs.format_report(sim.metadata["sample"]))``. ``progress`` shows a
    tqdm bar (grains inserted, then the relaxation).

    Examples
    --------
    >>> import granrs
    >>> sim = granrs.prepare_sample(seed=0, n_bulk=300, n_floor=24, progress=False)
    >>> rep = sim.metadata["sample"]
    >>> rep["n_bulk"], rep["n_floor"], rep["converged"]
    (300, 24, True)
    """
    w_start, c_start = _time.perf_counter(), _time.process_time()
    n_bulk = _check_count("n_bulk", n_bulk, 1)
    n_floor = _check_count("n_floor", n_floor, 2)
    r_min, r_max = _radii_range(r_min, r_max)
    gravity = _check_positive("gravity", gravity)       # deposition needs it along -z
    kt = 0.5 * kn if kt is None else kt
    density = paper_density(r_min, r_max) if density is None else _check_positive("density", density)
    rng = np.random.default_rng(seed)
    floor = make_floor(n_floor, r_min=r_min, r_max=r_max, radius_range=floor_radius_range,
                       floor_gap=floor_gap, rng=rng)
    radii = rng.uniform(r_min, r_max, n_bulk)
    scene = Scene(width=floor.width, gravity=gravity, kn=kn, kt=kt, mu=mu,
                  damping_ratio=damping_ratio, density=density, mu_fixed=mu_fixed)
    scene.add_disks(floor.x, np.zeros(n_floor), floor.radius, fixed=True)
    # The skin follows the bulk grains, not the floor (the scene has no free disk yet).
    sim = Simulation(scene, dt=None, skin=0.1 * (r_min + r_max), threads=threads)
    # The deposition step: a multiple of t_c / 50 for the lightest pair the radii allow
    # (so that it stays valid whatever grains come in).
    t_c = math.pi * math.sqrt(0.5 * density * math.pi * r_min**2 / kn)
    deposit_dt_factor = _check_positive("deposit_dt_factor", deposit_dt_factor)
    if deposit_dt_factor > 5:
        raise ValueError(f"deposit_dt_factor = {deposit_dt_factor}: at most 5 (a step of t_c / 10)")
    sim.dt = deposit_dt_factor * t_c / 50
    w_floor = _time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_bulk, desc="deposit", unit="disk", leave=False)
    try:
        dep = deposit(sim, radii, rng, drop_gap=drop_gap, clear_fraction=clear_fraction, bar=bar)
    finally:
        if bar is not None:
            bar.close()
    # From here on, the step of the finished scene: t_c / 50 of its lightest pair
    # (the engine's default), or the user's.
    sim.dt = sim.contact_time / 50 if dt is None else float(dt)
    w_dep, c_dep = _time.perf_counter(), _time.process_time()
    info = sim.relax(tol_force=tol_force, tol_velocity=tol_velocity, max_steps=max_relax_steps,
                     method=relax_method, progress=bool(progress))
    w_relax, c_relax = _time.perf_counter(), _time.process_time()
    rep = sample_report(sim, info)
    rep.update({
        "seed": int(seed) if isinstance(seed, (int, np.integer)) else repr(seed),
        "layers": dep["layers"],
        "deposition_steps": dep["steps"],
        "deposition_time": dep["time"],
        "relax_method": relax_method,
        "deposit_dt": deposit_dt_factor * t_c / 50,
        "clear_fraction": clear_fraction,
        "tol_force": tol_force,
        "tol_velocity": tol_velocity,
        "floor_gap_min_rel": float(floor.gaps.min() / r_min),
        "floor_gap_max_rel": float(floor.gaps.max() / r_min),
        "r_min": r_min,
        "r_max": r_max,
        "density": density,
        "timings": {"floor_s": w_floor - w_start, "deposition_s": w_dep - w_floor,
                    "relaxation_s": w_relax - w_dep, "report_s": _time.perf_counter() - w_relax,
                    "deposition_cpu_s": c_dep - c_start, "relaxation_cpu_s": c_relax - c_dep},
        "wall_s": _time.perf_counter() - w_start,
        "cpu_s": _time.process_time() - c_start,
    })
    sim.metadata["sample"] = rep
    return sim


# ----- floor forces and loads ------------------------------------------------------------------


def floor_fz(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    """``(x_floor, fz)``: positions of the fixed (floor) disks, in index order, and the
    vertical contact force on each of them from the grains (negative = pushed down);
    the z column of `granrs.floor_forces`."""
    x, f = _cg_floor_forces(sim)
    return x, f[:, 1]


def top_disk(sim: Simulation, x: float) -> int:
    """The free disk seen first from above along the vertical line at ``x``
    (periodic): the top particle at ``x`` (point load, SPEC section 4)."""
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

    Default ``z_min = min(20.5 <d>, h - 0.7 <d>)`` (``h``: `pile_height`): SPEC's
    20.5 <d> in the paper's scene (there ``h ≈ 21.2 <d>`` and this takes about 140
    disks, the paper's ≈150), and in a lower scene the top layer cut at the same
    depth below its surface."""
    d = _bulk_d(sim)
    if z_min is None:
        z_min = min(PAPER["uniform_z_min_d"] * d, pile_height(sim) - 0.7 * d)
    ids = np.flatnonzero(~sim.fixed & (sim.positions[:, 1] >= float(z_min)))
    if len(ids) == 0:
        raise ValueError(f"z_min = {z_min}: no free disk has its centre that high")
    return ids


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


def default_ramp_time(sim: Simulation) -> float:
    """Default load ramp: ``5 sqrt(<d>/g)`` (about 30k steps of ``t_c/50`` in the paper
    scene), comparable to the measured relaxation time of a loaded sample."""
    g = abs(sim.gravity) if sim.gravity else 1.0
    return 5.0 * math.sqrt(_bulk_d(sim) / g)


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
    copy: bool = True,
    progress: bool | None = None,
) -> LoadResponse:
    """Loads a copy of ``sample`` (``copy=False``: the sample itself) with forces
    ``(fx, fz)`` on disks ``ids`` (scalars or one per id), ramped linearly from 0 over
    ``ramp_time`` (default `default_ramp_time`), relaxes to the static state with the
    tolerances and method of the sample's preparation (unless given; FIRE's step up
    to ``fire_dt_max * dt``, see `LOAD_FIRE_DT_MAX`), and returns the `LoadResponse`
    (floor forces of the loaded minus the unloaded state)."""
    prep = sample.metadata.get("sample", {})
    tol_force = prep.get("tol_force", 1e-4) if tol_force is None else tol_force
    tol_velocity = prep.get("tol_velocity", 1e-5) if tol_velocity is None else tol_velocity
    method = prep.get("relax_method", "fire") if method is None else method
    ramp_time = default_ramp_time(sample) if ramp_time is None else float(ramp_time)
    if not (math.isfinite(ramp_time) and ramp_time >= 0):
        raise ValueError(f"ramp_time = {ramp_time!r}: must be a finite time >= 0")
    ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
    fx = np.broadcast_to(np.asarray(fx, dtype=np.float64), ids.shape).copy()
    fz = np.broadcast_to(np.asarray(fz, dtype=np.float64), ids.shape).copy()
    x_floor, fz0 = floor_fz(sample)
    w0, c0 = _time.perf_counter(), _time.process_time()
    sim = sample.copy() if copy else sample
    sim.apply_force(ids, fx, fz, ramp_time=ramp_time)
    info = sim.relax(tol_force=tol_force, tol_velocity=tol_velocity, max_steps=max_steps,
                     method=method, fire_dt_max=fire_dt_max, progress=progress)
    wall, cpu = _time.perf_counter() - w0, _time.process_time() - c0
    _, fz1 = floor_fz(sim)
    return LoadResponse(sim=sim, ids=ids, force=np.stack([fx, fz], axis=1), x_floor=x_floor,
                        fz_unloaded=fz0, fz_loaded=fz1, relax=info, ramp_time=ramp_time, wall_s=wall,
                        cpu_s=cpu)


def point_load(sample: Simulation, x: float, F0: float = 7.0, **kw) -> LoadResponse:
    """Point load (SPEC section 4): vertical compressive force ``F0`` (``<m> g``) on the
    top disk at ``x`` (`top_disk`), ramped and held until static (`apply_load` keywords)."""
    disk = top_disk(sample, x)
    r = apply_load(sample, [disk], 0.0, -float(F0), **kw)
    r.meta.update({"kind": "point", "x": float(x), "F0": float(F0), "disk": disk})
    return r


def uniform_load(sample: Simulation, F0: float = 7.0, angle: float = 90.0, z_min: float | None = None,
                 **kw) -> LoadResponse:
    """Uniform load (SPEC section 4): ``F0 / n_t`` on each of the ``n_t`` disks of
    `top_layer` (``z_min``), pushing down at ``angle`` degrees to the horizontal
    (90: vertical; 45: components ``(F cos 45°, -F sin 45°)``)."""
    ids = top_layer(sample, z_min)
    f = float(F0) / len(ids)
    a = math.radians(float(angle))
    r = apply_load(sample, ids, f * math.cos(a), -f * math.sin(a), **kw)
    r.meta.update({"kind": "uniform", "F0": float(F0), "angle": float(angle), "n_t": int(len(ids))})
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
    stages = _check_count("stages", stages, 1)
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
