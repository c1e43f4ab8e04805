"""The sleeping step's bits: sleeping relaxations give, bit for bit, what the build
before its bookkeeping was reworked gave (digests recorded by that build, commit
296028d, in ``tests/data/sleep_step_reference_bits.json``).

The cases walk every path of the sleeping step: FIRE (released from rest and with
the deposition's velocities), FIRE 2.0, local damping (the damped kicks), waking on
sliding contacts with a window of 5 steps, a ramped point load (the loaded disks'
gather), and two threads (the sleeping step runs serially: the same bits)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import granrs

REFERENCE = json.loads((Path(__file__).parent / "data" / "sleep_step_reference_bits.json").read_text())["cases"]
COUNTERS = ("steps", "awake_disk_steps", "pair_evals", "sleeps", "wakes", "restarts", "rebuilds")


def _digest(sim: granrs.Simulation) -> str:
    h = hashlib.sha256()
    for a in (sim.positions, sim.velocities, sim.omega, sim.net_forces(), sim.net_torques()):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


_PILES: dict = {}


def _pile(seed: int, threads: int = 1) -> granrs.Simulation:
    if (seed, threads) not in _PILES:
        _PILES[seed, threads] = granrs.prepare_sample(seed=seed, n_bulk=200, n_floor=20, max_relax_steps=1,
                                                      progress=False, threads=threads)
    return _PILES[seed, threads].copy()


def _released(seed: int, threads: int = 1) -> granrs.Simulation:
    sim = _pile(seed, threads)
    sim.set_velocities(np.zeros_like(sim.velocities))
    sim.set_omega(np.zeros(len(sim)))
    return sim


def _loaded() -> granrs.Simulation:
    # A point load ramped in on the top disk of the relaxed pile.
    sim = _released(0)
    sim.relax(progress=False)
    top = int(np.argmax(sim.positions[:, 1]))
    sim.apply_force([top], 0.0, -7.0, ramp_time=50.0)
    return sim


CASES = {
    "staged seed0": (lambda: _released(0), {"sleep": {"stages": [1e-1, 1e-2, 1e-3]}}),
    "tol w5 sliding seed1": (lambda: _released(1), {"sleep": {"stages": [], "window": 5, "wake_sliding": True}}),
    "as deposited staged seed1": (lambda: _pile(1), {"sleep": {"stages": [1e-2, 1e-3]}}),
    "local damping seed0": (lambda: _released(0), {"method": "local", "sleep": {"stages": [1e-2, 1e-3]}}),
    "fire2 seed1": (lambda: _released(1), {"method": "fire2", "sleep": {"stages": [1e-2, 1e-3]}}),
    "two threads staged seed0": (lambda: _released(0, threads=2), {"sleep": {"stages": [1e-1, 1e-2, 1e-3]}}),
    "point load staged seed0": (_loaded, {"sleep": {"stages": [1e-2, 1e-3]}}),
}


@pytest.mark.parametrize("name", list(CASES))
def test_a_sleeping_relaxation_keeps_the_bits_of_the_build_before(name):
    make, kw = CASES[name]
    sim = make()
    info = sim.relax(tol_force=1e-4, tol_velocity=1e-5, max_steps=2_000_000, progress=False, **kw)
    ref = REFERENCE[name]
    assert {k: int(info[k]) for k in COUNTERS} == {k: ref[k] for k in COUNTERS}
    assert info["sleeps"] > 0, "the case must put disks to sleep"
    assert _digest(sim) == ref["digest"]
