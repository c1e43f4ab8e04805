"""Relaxing one region of a packing with the rest held (`granrs._region`): the region
ends static with its neighbours' forces acting, nothing outside it moves, the springs
of pairs outside it are kept, and a region of every free disk is the whole relaxation."""

from __future__ import annotations

import numpy as np
import pytest

import granrs
from granrs import _granrs
from granrs._region import active_region, relax_region


@pytest.fixture(scope="module")
def loaded():
    """A 200-disk pile with a point load of 3 <m>g on a top disk, not relaxed: its
    forces are out of balance around the loaded disk."""
    pile = granrs.prepare_sample(seed=2, n_bulk=200, n_floor=16, progress=False, threads=1, sleep=False)
    disk = granrs.top_disk(pile, 0.5 * pile.width)
    st = pile._engine.to_state()
    st["load_disk"] = np.array([disk], dtype=np.int64)
    st["load_force"] = np.array([[0.0, -3.0 * float(pile.mass[~pile.fixed].mean()) * abs(pile.gravity)]])
    st["load_t0"] = np.array([float(st["time"])])
    st["load_ramp"] = np.zeros(1)
    st["forces_stale"] = True
    return pile, disk, st


def _sim(state):
    return granrs.Simulation._around(_granrs.Engine.from_state(state), {})


def _net(state) -> np.ndarray:
    sim = _sim(state)
    f = np.hypot(*np.asarray(sim.net_forces(), dtype=float).T)
    t = np.abs(np.asarray(sim.net_torques(), dtype=float)) / np.asarray(sim.radius)
    return np.maximum(f, t)


# The relaxation stops on the net forces with the contacts' dashpots, the states
# compared here are at rest: with speeds under 1e-10 the dashpots (about 2 sqrt(m k_n)
# ~ 2e2 per unit speed) make at most 2e-8 of the difference.
KW = dict(tol_force=1e-6, tol_velocity=1e-10, method="fire", progress=False)


def test_region_ends_static_and_the_rest_stays(loaded):
    pile, disk, st = loaded
    unit = float(pile.mass[~pile.fixed].mean()) * abs(pile.gravity)
    d = float(pile.mean_diameter)
    region = active_region(st, _net(st), 0.1, 3.0 * d)
    assert disk in region and 0 < len(region) < int((~pile.fixed).sum())
    whole, info = relax_region(st, region, 2.0 * d, **KW)
    assert info["converged"] and info["steps"] > 0
    net = _net(whole)
    # The region is static with the held disks' forces on it ...
    assert net[region].max() <= (1e-6 + 2e-8) * unit
    # ... and the load went somewhere: the region moved, nothing else did.
    moved = np.abs(np.asarray(whole["positions"]) - np.asarray(st["positions"])).max(axis=1)
    out = np.ones(len(moved), dtype=bool)
    out[region] = False
    assert moved[region].max() > 0 and moved[out].max() == 0.0
    # Springs of pairs without a region disk are kept as they were.
    def springs(s):
        return {(int(i), int(j)): float(x) for i, j, x in zip(s["history_i"], s["history_j"], s["history_xi"])}
    before, after = springs(st), springs(whole)
    inr = set(int(k) for k in region)
    for (i, j), x in before.items():
        if i not in inr and j not in inr:
            assert after[(i, j)] == x
    assert any(after.get(k) != before.get(k) for k in after if k[0] in inr or k[1] in inr)
    # Outside the region the forces are those of a region that moved: not balanced
    # where it pushes on its neighbours (the whole's answer is the caller's).
    assert net[out & ~np.asarray(st["fixed"])].max() > 1e-6 * unit


def test_region_of_every_free_disk_is_the_whole(loaded):
    pile, _, st = loaded
    free = np.flatnonzero(~np.asarray(st["fixed"]))
    whole, info = relax_region(st, free, 2.0 * float(pile.mean_diameter), **KW)
    # The region's relaxation starts at rest.
    ref = _sim({**st, "order": None, "velocities": np.zeros_like(st["velocities"]), "omega": np.zeros_like(st["omega"])})
    ri = ref.relax(**KW)
    assert info["steps"] == ri["steps"]
    np.testing.assert_array_equal(np.asarray(whole["positions"])[free], np.asarray(ref.positions)[free])


def test_bad_region(loaded):
    pile, _, st = loaded
    with pytest.raises(ValueError, match="free disks only"):
        relax_region(st, np.flatnonzero(np.asarray(st["fixed"]))[:2], 1.0, **KW)
    with pytest.raises(ValueError, match="free disks only"):
        relax_region(st, np.array([], dtype=np.int64), 1.0, **KW)
    bad = {**st, "params": {**st["params"], "mu_fixed": 0.9}}
    with pytest.raises(ValueError, match="mu_fixed = 0.9"):
        relax_region(bad, np.flatnonzero(~np.asarray(st["fixed"]))[:2], 1.0, **KW)


def test_loads_on_held_disks_are_left_out(loaded):
    """A load on disks of the shell or beyond (a uniform load on the top layer): the
    region's engine carries only its own disks' loads, and the region ends static
    under them."""
    pile, disk, st = loaded
    top = granrs.top_layer(pile)
    unit = float(pile.mass[~pile.fixed].mean()) * abs(pile.gravity)
    uni = {**st, "load_disk": np.asarray(top, dtype=np.int64),
           "load_force": np.tile([[0.0, -0.5 * unit]], (len(top), 1)),
           "load_t0": np.full(len(top), float(st["time"])), "load_ramp": np.zeros(len(top))}
    d = float(pile.mean_diameter)
    one = np.zeros(len(st["radius"]))
    one[disk] = 1.0
    region = active_region(uni, one, 0.5, 1.5 * d)
    assert disk in region and set(np.asarray(top).tolist()) - set(region.tolist()), "no loaded disk left out"
    whole, info = relax_region(uni, region, 2.0 * d, **KW)
    assert info["converged"]
    assert _net(whole)[region].max() <= (1e-6 + 2e-8) * unit
