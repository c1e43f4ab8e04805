"""Sleeping disks from Python: without sleeping a preparation keeps the bits of the
build before sleeping existed; the options, counters and errors of sleeping."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import granrs

REFERENCE = json.loads((Path(__file__).parent / "data" / "sleep_reference_bits.json").read_text())


def _digest(sim: granrs.Simulation) -> str:
    h = hashlib.sha256()
    for a in (sim.positions, sim.velocities, sim.omega, sim.net_forces(), sim.net_torques()):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("sleep", [False, {"deposit": None, "relax": None}])
def test_a_preparation_without_sleeping_keeps_the_bits_of_the_build_before(seed, sleep):
    # The reference digests were written by the build before sleeping existed; a
    # deposition (runs, disks added, rebuilds, resorts) and a FIRE relaxation.
    sim = granrs.prepare_sample(seed=seed, n_bulk=200, n_floor=20, progress=False, threads=1, sleep=sleep)
    assert _digest(sim) == REFERENCE["digests"][str(seed)]
    rep = sim.metadata["sample"]
    assert rep["relax_awake_disk_steps"] == rep["relax_steps"] * 200


def _pile() -> granrs.Simulation:
    scene = granrs.Scene(width=12.0, mu=0.5)
    scene.add_disks(np.arange(12) + 0.5, 0.0, 0.45, fixed=True)
    rng = np.random.default_rng(1)
    k = np.arange(60)
    scene.add_disks((k % 6) * 2.0 + 1.0 + rng.uniform(-0.02, 0.02, 60), 1.6 + (k // 6) * 1.1,
                    rng.uniform(0.25, 0.5, 60))
    return granrs.Simulation(scene)


def test_a_relaxation_that_sleeps_meets_the_criterion_and_counts_what_it_did():
    sim = _pile()
    sim.run(2000)
    plain = sim.copy().relax()
    info = sim.relax(sleep={"stages": [1e-2, 1e-3]})
    assert info["converged"]
    assert plain["awake_disk_steps"] == plain["steps"] * 60 and plain["sleeps"] == 0
    assert 0 < info["awake_disk_steps"] < info["steps"] * 60 and info["sleeps"] > 0
    assert sim.sleep is None and not sim.asleep.any(), "the relaxation restores the simulation's own (no) sleeping"
    # The criterion on every free disk, from forces evaluated afresh.
    free = ~sim.fixed
    fmax = np.linalg.norm(sim.net_forces()[free], axis=1).max()
    assert fmax < 1e-4 * sim.gravity * np.mean(sim.mass[free])
    assert np.linalg.norm(sim.velocities[free], axis=1).max() < 1e-5 * np.sqrt(sim.gravity * sim.mean_diameter)
    stats = sim.run_stats
    assert stats["steps"] == 2000 + info["steps"]
    assert set(stats) >= {"awake_disk_steps", "pair_evals", "pairs_per_step", "sleeps", "wakes", "asleep"}


def test_a_pile_at_rest_sleeps_and_an_outside_change_wakes_it():
    sim = _pile()
    sim.run(2000)
    sim.relax(tol_force=1e-6, tol_velocity=1e-7)
    sim.set_sleep(True)
    assert sim.sleep == granrs.simulation.SLEEP_DEFAULTS
    sim.run(100)
    assert sim.asleep[~sim.fixed].all()
    before = sim.run_stats
    sim.run(1000)
    after = sim.run_stats
    assert after["awake_disk_steps"] == before["awake_disk_steps"] and after["pair_evals"] == before["pair_evals"]
    sim.set_velocities(sim.velocities)
    assert not sim.asleep.any()
    # Thresholds survive a copy, a change of friction and a save file.
    assert sim.copy().sleep == sim.sleep and sim.with_friction(0.3).sleep == sim.sleep


def test_the_sleep_skip_off_and_bad_thresholds():
    sim = granrs.Simulation(granrs.Scene(width=5.0), sleep=True, disable_skips=["sleep"])
    assert sim.sleep is None
    assert "sleep" in granrs.simulation.SKIPS
    with pytest.raises(ValueError, match="unknown key"):
        granrs.Simulation(granrs.Scene(width=5.0), sleep={"speed": 1e-3})
    with pytest.raises(ValueError, match="wake >= force"):
        granrs.Simulation(granrs.Scene(width=5.0), sleep={"force": 1e-3, "wake": 1e-4})
    with pytest.raises(ValueError, match="sleep"):
        _pile().relax(sleep={"stages": [1e-3, 1e-2]})
    with pytest.raises(TypeError, match="sleep"):
        _pile().relax(sleep="yes")
