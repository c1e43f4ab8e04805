"""The energy drift the README states for velocity Verlet (an undamped, frictionless
gas of 200 disks at t_c/50, the gas of ``benches/stress_long.py``): +4.6e−5 of the
energy after 10⁵ steps, bounded rather than growing."""

import numpy as np
import pytest

import granrs


def gas(n=200, seed=3):
    """The bench's gas: radii in (0.3, 0.55) on a loose lattice, no gravity, elastic,
    frictionless, random velocities of order 1."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    scene = granrs.Scene(width=side * 1.25, gravity=0.0, mu=0.0, kt=0.0, damping_ratio=0.0)
    k = np.arange(n)
    scene.add_disks((k % side) * 1.25 + 0.6, (k // side) * 1.25 + 0.6, rng.uniform(0.3, 0.55, n))
    sim = granrs.Simulation(scene)
    sim.set_velocities(rng.uniform(-1, 1, (n, 2)))
    return sim


def energy(sim):
    e = sim.energies()
    return e["kinetic"] + e["elastic"]


def test_energy_drift_matches_the_stated_figure_and_does_not_grow():
    sim = gas()
    e0 = energy(sim)
    rel = []
    for _ in range(200):
        sim.run(1000)
        rel.append((energy(sim) - e0) / e0)
    rel = np.array(rel)
    # After 10⁵ steps: the README's +4.6e−5 (deterministic run: it must round to it).
    assert rel[99] == pytest.approx(4.6e-5, abs=0.05e-5), rel[99]
    # Symplectic: the error oscillates about an offset set by the step, it does not
    # accumulate. The second 10⁵ steps stay within 25% of the first 10⁵'s largest
    # excursion (a secular drift of the first half's size would double it).
    early, late = np.abs(rel[:100]).max(), np.abs(rel[100:]).max()
    assert late < 1.25 * early, (early, late)
    assert early < 1e-4
