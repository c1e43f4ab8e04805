"""Numerical stability through the Python layer (the fast cases; the Rust side is
tests/stress.rs, the long cases benches/stress_long.py): heavy loads up to
100 <m>g, steps beyond the stability limit, a box too narrow, degenerate scenes.
Every failure must be a granrs error naming the step and the cause, never NaN."""

import math

import numpy as np
import pytest

import granrs


def small_pile(kn=1.5e4, n_floor=10, n_free=30, seed=0, **kw):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.6, 1.0, n_floor)
    x = np.cumsum(2 * r + 0.02) - r - 0.01
    scene = granrs.Scene(width=float(np.sum(2 * r + 0.02)), kn=kn, kt=0.5 * kn, mu=0.5)
    scene.add_disks(x, 0.0, r, fixed=True)
    per = int(scene.width // 2.05)
    k = np.arange(n_free)
    scene.add_disks((k % per) * 2.05 + 1.02, 2.2 + (k // per) * 2.05, rng.uniform(0.5, 1.0, n_free))
    return granrs.Simulation(scene, **kw)


def max_overlap_fraction(sim):
    c = sim.contact_arrays()
    r = sim.radius
    return float(np.max(c["overlap"] / np.minimum(r[c["i"]], r[c["j"]]))) if len(c["i"]) else 0.0


def floor_load(sim):
    return -float(sim.net_forces()[sim.fixed, 1].sum())


@pytest.fixture(scope="module")
def settled():
    sim = small_pile()
    assert sim.relax()["converged"]
    return sim


@pytest.mark.parametrize("load, stated", [(1.0, 0.0011), (10.0, 0.0018), (100.0, 0.014)])
def test_heavy_point_load_on_a_small_pile(settled, load, stated):
    """A point load of up to 100 <m>g on the top disk, at the paper's stiffness
    (kn = 1.5e4 <m>g/R_max). The loaded pile relaxes and the floor carries the
    weight plus the load: with every free residual below 1e-4 <m>g (relax's default),
    the balance is off by at most N 1e-4 <m>g, N = 30 disks. The largest overlap stays
    small (measured: 0.11% of the smaller radius unloaded and at 1 <m>g, 0.18% at
    10 <m>g, 1.4% at 100 <m>g; <m> = 1.9 here), far below the bound of 25% at which a
    run stops: granrs neither warns nor refuses here."""
    sim = settled.copy()
    free = np.flatnonzero(~sim.fixed)
    top = free[np.argmax(sim.positions[free, 1])]
    mean_mass = float(sim.mass[free].mean())
    sim.apply_force([top], 0.0, -load * mean_mass, ramp_time=2.0)
    info = sim.relax()
    assert info["converged"], info
    weight = float(sim.mass[free].sum())
    assert abs(floor_load(sim) - (weight + load * mean_mass)) < len(free) * 1e-4 * mean_mass
    frac = max_overlap_fraction(sim)
    # The docs state these overlaps to two figures (0.11%, 0.18%, 1.4%): the runs
    # are deterministic, so the measured value must round to the stated one.
    assert abs(frac - stated) < 0.05 * stated, frac
    assert np.isfinite(sim.positions).all()


def test_load_beyond_the_overlap_bound_is_an_error_naming_step_and_disk():
    """At kn = 1e3 <m>g/R_max a load of 100 <m>g presses the loaded disk about
    0.1 R_max into its neighbours, and on the way there the relaxation passes the
    bound of 0.25 of the smaller radius. It stops with `InstabilityError` naming the
    step, the disk and the overlap; the state is that of the last good chunk: finite,
    no NaN. With a looser bound the same load relaxes, to a static overlap of 0.2 to
    0.4 of the smaller radius (0.24 and 0.35 measured on two engine versions: the
    slips under such a load depend on the path, and the summation order sets it)."""
    sim = small_pile(kn=1e3)
    assert sim.relax()["converged"]
    free = np.flatnonzero(~sim.fixed)
    top = free[np.argmax(sim.positions[free, 1])]
    sim.apply_force([top], 0.0, -100.0 * float(sim.mass[free].mean()), ramp_time=2.0)
    with pytest.raises(granrs.InstabilityError, match=r"^step \d+: particle \d+: overlap with disk \d+ reached"):
        sim.relax()
    assert np.isfinite(sim.positions).all() and np.isfinite(sim.velocities).all()
    # A larger bound, given explicitly, accepts the same load.
    loose = small_pile(kn=1e3, max_overlap=0.9)
    assert loose.relax()["converged"]
    loose.apply_force([top], 0.0, -100.0 * float(loose.mass[free].mean()), ramp_time=2.0)
    assert loose.relax()["converged"]
    assert 0.2 < max_overlap_fraction(loose) < 0.4


def test_step_beyond_the_limit_refused_or_stopped_with_a_clear_error():
    """Above the stated limit a step is refused (ValueError naming it and the limit);
    forced at 1.5 times the limit a settled pile blows up, and the run stops with
    `InstabilityError` naming the step and a disk; the state is that at the end of
    the last completed chunk (before the named step), finite."""
    sim = small_pile()
    limit = sim.dt_limit
    with pytest.raises(ValueError, match="stability limit"):
        small_pile(dt=1.5 * limit)
    with pytest.raises(ValueError, match="stability limit"):
        sim.dt = 1.5 * limit
    with pytest.warns(RuntimeWarning, match=r"1\.50 of the two-body stability limit"):
        forced = small_pile(dt=1.5 * limit, force_dt=True)
    with pytest.raises(granrs.InstabilityError, match=r"^step \d+: particle \d+: ") as err:
        forced.run(20_000)
    step = int(str(err.value).split(":")[0].split()[1])
    assert forced.step_count < step <= 20_000
    assert np.isfinite(forced.positions).all() and np.isfinite(forced.velocities).all()


def test_width_where_a_pair_could_touch_through_two_images_is_refused():
    scene = granrs.Scene(width=3.0, gravity=0.0, mu=0.0)
    scene.add_disks([0.5, 2.0], 0.0, 1.0)
    with pytest.raises(ValueError, match=r"two periodic images.*at least 2 \(R_a \+ R_b\) = 4"):
        granrs.Simulation(scene)


def test_all_fixed_and_empty_scenes():
    """Nothing to integrate: runs advance the clock only, relax converges without a
    step, tables are empty but typed, energies are zero."""
    scene = granrs.Scene(width=10.0)
    scene.add_disks([1.0, 1.9], 0.0, 0.5, fixed=True)
    empty = granrs.Scene(width=10.0)
    for sc in (scene, empty):
        sim = granrs.Simulation(sc)
        before = sim.positions.copy()
        sim.run(100)
        assert sim.step_count == 100
        np.testing.assert_array_equal(sim.positions, before)
        info = sim.relax()
        assert info["converged"] and info["steps"] == 0
        assert sim.contacts().height == 0 and "fz" in sim.contacts().columns
        assert sim.energies() == {"kinetic": 0.0, "elastic": 0.0, "potential": 0.0}


def test_single_disk_free_fall_is_exact():
    """Velocity Verlet integrates a constant force exactly: z = z0 - g t^2/2 to
    round-off (4 n eps |z| over n steps: one or two roundings per step, adding up)."""
    scene = granrs.Scene(width=5.0, gravity=2.0)
    scene.add_disks(0.0, 50.0, 0.5)
    sim = granrs.Simulation(scene)
    n = 5000
    sim.run(n)
    t = n * sim.dt
    z = 50.0 - 0.5 * 2.0 * t * t
    assert math.isclose(sim.time, t, rel_tol=4 * n * 2.2e-16)
    assert abs(sim.positions[0, 1] - z) < 4 * n * 2.2e-16 * abs(z)


def test_overlapping_input_is_named_as_such():
    """Disks placed overlapping beyond max_overlap: the error says the input overlaps
    (not that the step is too large) and names the disks."""
    scene = granrs.Scene(width=10.0, gravity=0.0)
    scene.add_disks([2.0, 2.6, 6.0], 1.0, 0.5)
    sim = granrs.Simulation(scene)
    with pytest.raises(granrs.InstabilityError, match=r"as given overlap: disk 0 and disk 1 by 0\.800"):
        sim.run(1)
    assert sim.step_count == 0
