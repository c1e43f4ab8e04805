"""Relaxing one region of a packing with the rest held in place.

A quasi-static path that meets a mechanism (`granrs.quasistatic`) hands the load over
to the DEM, and most of such a relaxation is a few disks creeping out of an unstable
state while the rest of the packing waits for them: FIRE integrates every disk for
thousands of steps in which only a handful move. `relax_region` runs FIRE on the
disks of a region alone, with a shell of disks around it held fixed (their contacts
with the region act, as in the whole packing), so that a step costs the region, not
the packing. The rest of the packing then answers the region's new state elastically,
which a Newton correction of the whole does in a few solves (the caller's part).

The region's engine is a scene of its own: the region's disks, free, and the shell's,
fixed, with their positions, springs and loads; the contact law and the parameters
are the packing's. Held disks are fixed disks of that scene, so the law must treat a
contact with a fixed disk as any other: a scene whose fixed disks have a friction
coefficient of their own (``mu_fixed``) is refused.
"""

from __future__ import annotations

import numpy as np

from . import _granrs

__all__ = ["active_region", "relax_region"]


def _pairs_within(pos: np.ndarray, width: float, centres: np.ndarray, reach: float) -> np.ndarray:
    """Indices of the disks within ``reach`` (centre to centre) of any disk of
    ``centres``, periodic in x."""
    from scipy.spatial import cKDTree

    z0 = pos[:, 1].min()
    pts = np.stack([np.mod(pos[:, 0], width), pos[:, 1] - z0], axis=1)
    span = float(pts[:, 1].max()) + 2.0 * reach + 1.0
    tree = cKDTree(pts, boxsize=[width, 2.0 * span])
    near = tree.query_ball_point(pts[centres], reach)
    return np.unique(np.concatenate([np.asarray(k, dtype=np.int64) for k in near] + [centres]))


def active_region(state: dict, force: np.ndarray, fraction: float, radius: float) -> np.ndarray:
    """The free disks within ``radius`` (centre to centre) of a free disk whose net
    force ``force`` (N,) is at least ``fraction`` of the largest."""
    fixed = np.asarray(state["fixed"], dtype=bool)
    f = np.where(fixed, 0.0, force)
    hot = np.flatnonzero(f >= fraction * f.max())
    pos = np.asarray(state["positions"], dtype=float)
    region = _pairs_within(pos, float(state["params"]["width"]), hot, radius)
    return region[~fixed[region]]


def relax_region(state: dict, region: np.ndarray, shell: float, **relax_kw) -> tuple[dict, dict]:
    """FIRE (`Simulation.relax` with ``relax_kw``) on the disks ``region`` of the engine
    state ``state`` (`Engine.to_state`), the disks within ``shell`` of them held fixed
    and the others left out. Returns the whole state with the region's disks moved
    and its springs updated (every velocity zero, forces to be evaluated again), and
    the relaxation's info."""
    from .simulation import Simulation

    if state["params"].get("mu_fixed") is not None and state["params"]["mu_fixed"] != state["params"]["mu"]:
        raise ValueError(f"mu_fixed = {state['params']['mu_fixed']!r} differs from mu = {state['params']['mu']!r}: "
                         f"a held disk's contacts would take the fixed disks' friction")
    n = len(state["radius"])
    region = np.unique(np.asarray(region, dtype=np.int64))
    fixed = np.asarray(state["fixed"], dtype=bool)
    if len(region) == 0 or np.any(fixed[region]):
        raise ValueError("region: needs free disks only, and at least one")
    pos = np.asarray(state["positions"], dtype=float)
    radius = np.asarray(state["radius"], dtype=float)
    sub = _pairs_within(pos, float(state["params"]["width"]), region, 2.0 * float(radius.max()) + float(shell))
    inv = np.full(n, -1, dtype=np.int64)
    inv[sub] = np.arange(len(sub))
    in_region = np.zeros(n, dtype=bool)
    in_region[region] = True

    part = dict(state)
    for k in ("radius", "mass", "fixed", "positions", "velocities", "omega", "force", "torque"):
        part[k] = np.ascontiguousarray(np.asarray(state[k])[sub])
    part["velocities"] = np.zeros_like(part["velocities"])
    part["omega"] = np.zeros_like(part["omega"])
    part["fixed"] = part["fixed"] | ~in_region[sub]
    part["order"] = None
    hi, hj = np.asarray(state["history_i"]), np.asarray(state["history_j"])
    hx = np.asarray(state["history_xi"], dtype=float)
    keep = (inv[hi] >= 0) & (inv[hj] >= 0) & (in_region[hi] | in_region[hj])
    # The springs of the pairs with a region disk (pairs of held disks are not the
    # region's engine's); `sub` is sorted, so i < j survives the renumbering.
    part["history_i"], part["history_j"], part["history_xi"] = inv[hi[keep]], inv[hj[keep]], hx[keep]
    # Loads on the region's disks (a held disk does not move: its load is not the
    # region's, and the engine refuses a load on a fixed disk).
    ld = np.asarray(state["load_disk"], dtype=np.int64)
    on = in_region[ld]
    part["load_disk"] = inv[ld[on]]
    for k in ("load_force", "load_t0", "load_ramp"):
        part[k] = np.ascontiguousarray(np.asarray(state[k])[on])
    part["forces_stale"] = True
    sim = Simulation._around(_granrs.Engine.from_state(part), {})
    info = sim.relax(**relax_kw)
    out = sim._engine.to_state()

    whole = dict(state)
    new_pos = pos.copy()
    moved = np.asarray(out["positions"], dtype=float)
    local = in_region[sub]
    new_pos[sub[local]] = moved[local]
    whole["positions"] = new_pos
    whole["velocities"] = np.zeros((n, 2))
    whole["omega"] = np.zeros(n)
    # Springs: the region's pairs (a region disk in them) from the region's engine, the
    # others as they were.
    touches = in_region[hi] | in_region[hj]
    oi, oj = np.asarray(out["history_i"]), np.asarray(out["history_j"])
    ox = np.asarray(out["history_xi"], dtype=float)
    gi, gj = sub[oi], sub[oj]
    mine = in_region[gi] | in_region[gj]
    i = np.concatenate([hi[~touches], gi[mine]])
    j = np.concatenate([hj[~touches], gj[mine]])
    xi = np.concatenate([hx[~touches], ox[mine]])
    order = np.lexsort((j, i))
    whole["history_i"], whole["history_j"], whole["history_xi"] = i[order], j[order], xi[order]
    whole["forces_stale"] = True
    return whole, info
