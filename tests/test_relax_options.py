"""Relaxation options from Python: FIRE 2.0, FIRE parameters and the trace."""

import numpy as np
import pytest

import granrs


def _pile() -> granrs.Simulation:
    rng = np.random.default_rng(3)
    r = rng.uniform(0.6, 1.0, 12)
    x = np.cumsum(2 * r + 0.05) - r
    scene = granrs.Scene(width=float(np.sum(2 * r + 0.05)), mu=0.5)
    scene.add_disks(x, 0.0, r, fixed=True)
    k = np.arange(40)
    scene.add_disks((k % 8) * 2.3 + 1.2, 2.5 + (k // 8) * 2.2, rng.uniform(0.5, 1.0, 40))
    return granrs.Simulation(scene)


def test_fire2_converges_with_a_trace_of_every_check():
    sim = _pile()
    info = sim.relax(method="fire2", trace=True, progress=False)
    assert info["converged"] and info["method"] == "fire2"
    tr = info["trace"]
    assert len(tr["step"]) == info["steps"] // 10
    assert np.all(np.diff(tr["restarts"]) >= 0) and tr["restarts"][-1] == info["restarts"]
    # the last three checks pass the default tolerances, in their units
    assert np.all(tr["max_force"][-3:] < 1e-4) and np.all(tr["max_velocity"][-3:] < 1e-5)


def test_fire_parameters_change_the_path():
    a, b = _pile(), _pile()
    ia = a.relax(method="fire", progress=False)
    ib = b.relax(method="fire", fire={"dt_max_factor": 1.0}, progress=False)
    assert ia["converged"] and ib["converged"]
    assert ia["steps"] != ib["steps"]


def test_unknown_or_bad_fire_parameters_are_refused():
    with pytest.raises(ValueError, match='unknown parameter "dt_maxx"'):
        _pile().relax(fire={"dt_maxx": 2.0}, progress=False)
    with pytest.raises(ValueError, match="FIRE parameters out of range"):
        _pile().relax(method="fire2", fire={"f_dec": 0.0}, progress=False)
    with pytest.raises(ValueError, match="fire2"):
        _pile().relax(method="fire3", progress=False)
