"""The sleeping step's bits: sleeping relaxations give, bit for bit, what the build
that made waking a matter of contacts gave (digests in
``tests/data/sleep_step_reference_bits.json``, written by ``python
tests/test_sleep_bits.py --record``; a rework of the sleeping step's bookkeeping must
keep them), and the same bits with any skin and after a save and load: which disks
sleep depends on the state alone, not on when the neighbour list was rebuilt.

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
#: What the skin may change: how often the list is rebuilt and how many candidate
#: pairs (in contact or not) are evaluated, nothing else.
PHYSICAL = tuple(c for c in COUNTERS if c not in ("rebuilds", "pair_evals"))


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


def _relaxed(sim: granrs.Simulation, kw: dict, counters=COUNTERS) -> tuple[dict, str]:
    """The case's relaxation of ``sim``: its ``counters`` and the digest of the end state."""
    info = sim.relax(tol_force=1e-4, tol_velocity=1e-5, max_steps=2_000_000, progress=False, **kw)
    return {k: int(info[k]) for k in counters}, _digest(sim)


@pytest.mark.parametrize("name", list(CASES))
def test_a_sleeping_relaxation_keeps_the_bits_of_the_build_before(name):
    make, kw = CASES[name]
    counts, digest = _relaxed(make(), kw)
    ref = REFERENCE[name]
    assert counts == {k: ref[k] for k in COUNTERS}
    assert counts["sleeps"] > 0, "the case must put disks to sleep"
    assert digest == ref["digest"]


@pytest.mark.parametrize("name", ["staged seed0", "tol w5 sliding seed1", "point load staged seed0"])
def test_the_sleeping_path_is_the_same_with_any_skin_and_after_a_save_and_load(name, tmp_path):
    make, kw = CASES[name]
    base = make()
    skin = base.skin
    want = _relaxed(base.copy(), kw, PHYSICAL)
    assert want[0]["sleeps"] > 0
    for factor in (0.25, 4.0):
        assert _relaxed(base.with_options(skin=factor * skin), kw, PHYSICAL) == want, f"skin x {factor}"
    base.save(tmp_path / "pile.npz")
    assert _relaxed(granrs.Simulation.load(tmp_path / "pile.npz"), kw, PHYSICAL) == want, "saved and loaded"


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python tests/test_sleep_bits.py --record  (rewrites the reference digests)")
    cases = {}
    for name, (make, kw) in CASES.items():
        counts, digest = _relaxed(make(), kw)
        cases[name] = {"digest": digest, **counts}
        print(name, cases[name])
    path = Path(__file__).parent / "data" / "sleep_step_reference_bits.json"
    what = ("sha256 of positions, velocities, omega, net forces and net torques (float64 bytes, user numbering) "
            "after sleeping relaxations of piles from prepare_sample(seed, n_bulk=200, n_floor=20, "
            "max_relax_steps=1) (tests/test_sleep_bits.py makes them), with the relaxation's counters, recorded "
            "by the build whose sleeping disks wake when an awake disk touches them (no longer on a new "
            "candidate pair of the neighbour list)")
    path.write_text(json.dumps({"what": what, "cases": cases}, indent=1) + "\n")
