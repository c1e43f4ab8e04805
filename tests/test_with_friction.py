"""Simulation.with_friction: the same state under another Coulomb coefficient."""

import numpy as np
import pytest

import granrs


def _sheared_pair(mu=0.5):
    # A free disk in the pocket of two fixed ones, pushed sideways: its springs load up
    # (the disk is held, the contacts stick with |F_t| well above 0.01 |F_n|).
    scene = granrs.Scene(width=20.0, gravity=1.0, mu=mu)
    scene.add_disks([9.0, 11.0], 0.0, 1.0, fixed=True)
    scene.add_disks(10.0, np.sqrt(3.0) - 1e-3, 1.0)
    sim = granrs.Simulation(scene)
    sim.apply_force([2], 0.3, 0.0)
    sim.relax(tol_force=1e-8, progress=False)
    return sim


def test_the_state_is_carried_over_and_the_new_bound_holds():
    sim = _sheared_pair()
    c0 = sim.contacts()
    assert len(c0) == 2 and (c0["ft"].abs() > 0.05 * c0["fn"].abs()).any()
    low = sim.with_friction(0.01)
    assert low.params["mu"] == 0.01 and sim.params["mu"] == 0.5
    for a in ("positions", "velocities", "omega"):
        assert np.array_equal(getattr(low, a), getattr(sim, a))
    assert low.time == sim.time and low.step_count == sim.step_count
    np.testing.assert_array_equal(low.external_forces(), sim.external_forces())
    low.run(1)
    c1 = low.contacts()
    # one step later the spring beyond the new bound has been clamped to it
    assert len(c1) == 2 and (c1["ft"].abs() <= 0.01 * c1["fn"].abs() * (1 + 1e-12)).all()


def test_the_same_friction_continues_bit_for_bit():
    sim = _sheared_pair()
    same = sim.with_friction(0.5)
    sim.run(200)
    same.run(200)
    assert np.array_equal(sim.positions, same.positions) and np.array_equal(sim.omega, same.omega)


@pytest.mark.parametrize("mu, mu_fixed", [(-0.1, None), (float("nan"), None), ("a", None), (0.5, -1.0)])
def test_bad_coefficients_are_refused_naming_the_value(mu, mu_fixed):
    sim = _sheared_pair()
    with pytest.raises(ValueError, match="must be a finite number >= 0"):
        sim.with_friction(mu, mu_fixed)
