"""The energy drift the accuracy page states for velocity Verlet (an undamped, frictionless
gas of 200 disks at t_c/50, the gas of ``benches/stress_long.py``): +4.6e−5 of the
energy after 10⁵ steps, bounded rather than growing."""

import numpy as np
import pytest

from granrs.bench import elastic_gas, mechanical_energy


def test_energy_drift_matches_the_stated_figure_and_does_not_grow():
    sim = elastic_gas()
    e0 = mechanical_energy(sim)
    rel = []
    for _ in range(200):
        sim.run(1000)
        rel.append((mechanical_energy(sim) - e0) / e0)
    rel = np.array(rel)
    # After 10⁵ steps: the README's +4.6e−5 (deterministic run: it must round to it).
    assert rel[99] == pytest.approx(4.6e-5, abs=0.05e-5), rel[99]
    # Symplectic: the error oscillates about an offset set by the step, it does not
    # accumulate. The second 10⁵ steps stay within 25% of the first 10⁵'s largest
    # excursion (a secular drift of the first half's size would double it).
    early, late = np.abs(rel[:100]).max(), np.abs(rel[100:]).max()
    assert late < 1.25 * early, (early, late)
    assert early < 1e-4
