"""The skips seen from Python: ``disable_skips`` runs the general path with the same
results, bit for bit; ``cull=False`` coarse-grains over every contact with the same
field up to round-off; unknown names are refused."""

import numpy as np
import pytest

import granrs


def _pile(mu=0.5, gravity=1.0, seed=0):
    rng = np.random.default_rng(seed)
    scene = granrs.Scene(width=24.0, gravity=gravity, mu=mu)
    scene.add_disks(np.arange(16) * 1.5 + 0.75, 0.0, 0.7, fixed=True)
    x = (np.arange(60) % 10) * 2.4 + 1.2
    z = 2.0 + (np.arange(60) // 10) * 2.2
    scene.add_disks(x, z, rng.uniform(0.5, 1.0, 60))
    return scene


@pytest.mark.parametrize("mu,gravity,disable", [
    (0.0, 1.0, ["friction"]), (0.5, 0.0, ["gravity"]), (0.5, 1.0, ["fixed"]), (0.5, 1.0, ["rebuild"]),
    (0.0, 0.0, True),
])
def test_general_path_gives_identical_results(mu, gravity, disable):
    scene = _pile(mu, gravity)
    a, b = granrs.Simulation(scene), granrs.Simulation(scene, disable_skips=disable)
    v = np.random.default_rng(1).uniform(-1.5, 1.5, (len(a), 2))
    v[a.fixed] = 0.0
    a.set_velocities(v)
    b.set_velocities(v)
    seen = 0
    for _ in range(6):
        a.run(1000)
        b.run(1000)
        seen = max(seen, a.contacts().height)
    assert seen > 0, "the disks should collide"
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    np.testing.assert_array_equal(a.omega, b.omega)
    np.testing.assert_array_equal(a.net_forces(), b.net_forces())
    if disable is True or "rebuild" in disable:
        assert b.neighbor_rebuilds >= 6000 > a.neighbor_rebuilds


def test_disabled_skips_survive_save_and_copy(tmp_path):
    sim = granrs.Simulation(_pile(), disable_skips=["rebuild"])
    sim.save(tmp_path / "s.npz")
    for other in (granrs.Simulation.load(tmp_path / "s.npz"), sim.copy()):
        r0 = other.neighbor_rebuilds
        other.run(10)
        assert other.neighbor_rebuilds == r0 + 10


def test_unknown_skip_is_refused():
    with pytest.raises(ValueError, match="unknown skip 'gravitation'"):
        granrs.Simulation(_pile(), disable_skips=["gravitation"])


def test_unculled_stress_equals_binned_stress():
    sim = granrs.Simulation(_pile())
    sim.relax(tol_force=1e-3, tol_velocity=1e-3)
    X, Z = np.meshgrid(np.linspace(-2, 26, 40), np.linspace(0, 10, 12))
    pts = np.column_stack([X.ravel(), Z.ravel()])
    for kernel, w in (("gaussian", 1.0), ("heaviside", 2.0)):
        binned = granrs.stress(sim, pts, w, kernel)
        every = granrs.stress(sim, pts, w, kernel, cull=False)
        scale = np.abs(every).max()
        assert scale > 0
        np.testing.assert_allclose(binned, every, rtol=0, atol=1e-13 * scale)
