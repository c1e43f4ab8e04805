"""Measurements on a static sample: pile height, packing fraction, rattlers,
floor forces, contact-force measures (`force_measures`), and the sample report
that gathers them (`sample_report`, `format_report`). Reads `granrs.Simulation` and the coarse graining's floor forces."""

from __future__ import annotations

import numpy as np

from .._util import check_positive
from ..cg import floor_forces as _cg_floor_forces
from ..simulation import Simulation

__all__ = ["FORCE_BINS", "NEAR_COULOMB", "force_measures", "bulk_diameter", "pile_height", "packing_fraction", "rattlers", "floor_fz", "sample_report",
           "format_report"]


def bulk_diameter(sim: Simulation) -> float:
    """``<d>`` measured: the mean diameter of the free disks (of every disk if none is free)."""
    free = ~sim.fixed
    return float(np.mean(2 * sim.radius[free])) if np.any(free) else float(np.mean(2 * sim.radius))


def pile_height(sim: Simulation, spacing: float | None = None) -> float:
    """Mean height of the pile's top surface: over vertical lines ``spacing`` apart
    (default ``<d>/4``), the top of the highest disk crossing each line, averaged."""
    spacing = bulk_diameter(sim) / 4 if spacing is None else check_positive("spacing", spacing)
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
    d = bulk_diameter(sim)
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


#: Bin edges of the normal-force distribution, in units of the mean normal force.
FORCE_BINS = np.round(np.arange(0.0, 5.01, 0.25), 10)
#: A contact is "near the Coulomb bound" when ``|f_t| >= NEAR_COULOMB * mu |f_n|``.
NEAR_COULOMB = 0.95


def _pair_mu(sim: Simulation, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """The friction coefficient of each pair: ``mu_fixed`` (default ``mu``) where a disk is fixed."""
    p = sim.params
    mu_f = p["mu"] if p.get("mu_fixed") is None else p["mu_fixed"]
    fixed = sim.fixed
    return np.where(fixed[i] | fixed[j], mu_f, p["mu"])


def force_measures(sim: Simulation, contacts: dict | None = None) -> dict:
    """Contact-force measures of a static sample, over its touching pairs.

    ``sliding_fraction``: the share of contacts at the Coulomb bound (the engine's
    flag); ``near_coulomb_fraction``: at ``|f_t| >= 0.95 mu f_n`` (`NEAR_COULOMB`);
    ``weak_fraction``: with ``f_n`` below the mean ``<f_n>``; ``fn_mean``;
    ``fn_moment2`` ``= <f_n^2> / <f_n>^2``; ``force_hist``: the probability density
    of ``f_n / <f_n>`` on `FORCE_BINS` (the last bin also holds everything above),
    a list, so that the result stays JSON-serialisable.
    """
    c = sim.contact_arrays() if contacts is None else contacts
    fn, ft = np.asarray(c["fn"]), np.asarray(c["ft"])
    n = len(fn)
    if n == 0:
        nan = float("nan")
        return {"n_contacts": 0, "sliding_fraction": nan, "near_coulomb_fraction": nan, "weak_fraction": nan,
                "fn_mean": nan, "fn_moment2": nan, "force_hist": [nan] * (len(FORCE_BINS) - 1)}
    mu = _pair_mu(sim, np.asarray(c["i"]), np.asarray(c["j"]))
    mean = float(fn.mean())
    f = fn / mean if mean > 0 else fn
    hist, _ = np.histogram(np.clip(f, FORCE_BINS[0], FORCE_BINS[-1] - 1e-12), bins=FORCE_BINS, density=True)
    return {
        "n_contacts": int(n),
        "sliding_fraction": float(np.mean(c["sliding"])),
        "near_coulomb_fraction": float(np.mean((mu > 0) & (np.abs(ft) >= NEAR_COULOMB * mu * np.abs(fn)))),
        "weak_fraction": float(np.mean(fn < mean)),
        "fn_mean": mean,
        "fn_moment2": float(np.mean(f**2)),
        "force_hist": [float(h) for h in hist],
    }


def sample_report(sim: Simulation, relax_info: dict | None = None) -> dict:
    """What a user needs to know about a static sample: width and height (also in
    ``<d>``), packing fraction, coordination, rattlers, sliding contacts, overlaps,
    the floor load against the weight, the contact-force measures of
`force_measures` (weak and near-Coulomb fractions,
    the normal-force distribution) and (if given) the relaxation residuals."""
    c = sim.contact_arrays()
    d = bulk_diameter(sim)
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
    # Weak contacts, contacts at or near the Coulomb bound, the normal-force distribution.
    rep.update({k: v for k, v in force_measures(sim, c).items() if k != "n_contacts"})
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
        f"({rep['n_near_sliding']} at >= 95% of the Coulomb bound), "
        f"{100 * rep.get('weak_fraction', float('nan')):.1f}% weak (f_n < <f_n>)",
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


def floor_fz(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    """``(x_floor, fz)``: positions of the fixed (floor) disks, in index order, and the
    vertical contact force on each of them from the grains (negative = pushed down);
    the z column of `granrs.floor_forces`."""
    x, f = _cg_floor_forces(sim)
    return x, f[:, 1]

