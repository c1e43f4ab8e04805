"""Python-level tests of the engine: the public API of scenes and simulations, input validation,
determinism, interruption, saving."""

import math

import numpy as np
import pytest

import granrs


def two_disks(**kw):
    scene = granrs.Scene(width=10.0, gravity=0.0, **kw)
    scene.add_disks([2.0, 2.95], [1.0, 1.0], 0.5)
    return scene


def small_pile(n_floor=12, n_free=40, seed=0, mu=0.5, threads=None):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.6, 1.0, n_floor)
    x = np.cumsum(2 * r + 0.02) - r - 0.01
    scene = granrs.Scene(width=float(np.sum(2 * r + 0.02)), mu=mu)
    scene.add_disks(x, 0.0, r, fixed=True)
    per = int(scene.width // 2.05)
    k = np.arange(n_free)
    scene.add_disks((k % per) * 2.05 + 1.02, 2.2 + (k // per) * 2.05, rng.uniform(0.5, 1.0, n_free))
    return granrs.Simulation(scene, threads=threads)


def test_api_names_and_shapes():
    scene = granrs.Scene(width=79.2, gravity=1.0, kn=1.5e4, kt=7.5e3, mu=0.5, damping_ratio=1.0)
    ids = scene.add_disks(np.array([1.0, 3.0]), np.array([0.0, 0.0]), np.array([0.5, 0.5]), mass=None, fixed=True)
    assert ids.dtype == np.int64 and ids.tolist() == [0, 1]
    ids = scene.add_disks(2.0, 1.2, 0.6)
    assert ids.tolist() == [2]
    sim = granrs.Simulation(scene, dt=None)
    assert math.isclose(sim.dt, sim.contact_time / 50)
    n = 3
    assert sim.positions.shape == (n, 2) and sim.velocities.shape == (n, 2)
    assert sim.omega.shape == (n,) and sim.radius.shape == (n,) and sim.mass.shape == (n,)
    assert sim.fixed.dtype == bool and sim.fixed.tolist() == [True, True, False]
    assert math.isclose(sim.mass[2], np.pi * 0.36)
    assert sim.time == 0.0 and sim.step_count == 0
    assert sim.run(10) is None
    assert sim.step_count == 10 and math.isclose(sim.time, 10 * sim.dt)
    info = sim.relax()
    assert {"steps", "max_force", "max_velocity", "converged"} <= set(info)
    assert info["converged"] and info["max_force"] < 1e-4 and info["max_velocity"] < 1e-5
    c = sim.contacts()
    assert {"i", "j", "fx", "fz", "fn", "ft", "overlap", "nx", "nz"} <= set(c.columns)
    assert (c["i"] < c["j"]).all()


def test_density_gives_the_mass():
    scene = granrs.Scene(width=10.0, density=2.5)
    scene.add_disks(1.0, 1.0, 0.4)
    assert math.isclose(scene.mass[0], 2.5 * np.pi * 0.16)


def test_contact_sign_conventions():
    # Disk 1 rests on fixed disk 0: the force BY 1 ON 0 points down, n points from 1 to 0.
    scene = granrs.Scene(width=10.0)
    scene.add_disks([5.0, 5.0], [0.0, 0.99], 0.5, fixed=[True, False])
    sim = granrs.Simulation(scene)
    c = sim.contacts()
    assert c.height == 1
    row = c.row(0, named=True)
    assert (row["i"], row["j"]) == (0, 1)
    assert row["nz"] == pytest.approx(-1.0) and row["fz"] < 0 and row["fn"] > 0
    assert row["overlap"] == pytest.approx(0.01)
    # Before any step: spring force only, zero history.
    assert row["fn"] == pytest.approx(1.5e4 * 0.01) and row["ft"] == 0.0
    # A fixed-fixed pair is never a contact.
    scene2 = granrs.Scene(width=10.0)
    scene2.add_disks([5.0, 5.9], [0.0, 0.0], 0.5, fixed=True)
    assert granrs.Simulation(scene2).contacts().height == 0


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda s: s.add_disks(1.0, 1.0, -0.5), r"radius = -0\.5"),
        (lambda s: s.add_disks(1.0, 1.0, 0.0), r"radius = 0"),
        (lambda s: s.add_disks(1.0, 1.0, np.nan), r"(?i)radius = nan"),
        (lambda s: s.add_disks(np.nan, 1.0, 0.5), r"(?i)position \(nan, 1"),
        (lambda s: s.add_disks(1.0, 1.0, 0.5, mass=0.0), r"mass = 0"),
        (lambda s: s.add_disks(1.0, 1.0, 0.5, mass=-1.0), r"mass = -1"),
        (lambda s: s.add_disks(1.0, 1.0, 6.0), r"not smaller than the periodic width 10"),
        (lambda s: s.add_disks([1.0, 2.0], [1.0, 2.0, 3.0], 0.5), r"x, z and radius: shapes x \(2,\), z \(3,\), radius \(1,\) do not match"),
    ],
)
def test_bad_disks_are_rejected_with_the_value_named(call, match):
    scene = granrs.Scene(width=10.0)
    with pytest.raises(ValueError, match=match):
        call(scene)
    assert len(scene) == 0  # nothing half-added


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(width=0.0), r"width = 0"),
        (dict(width=-3.0), r"width = -3"),
        (dict(width=10.0, kn=-1.0), r"kn = -1"),
        (dict(width=10.0, kt=-1.0), r"kt = -1"),
        (dict(width=10.0, mu=-0.1), r"mu = -0\.1"),
        (dict(width=10.0, damping_ratio=np.nan), r"damping_ratio = nan"),
    ],
)
def test_bad_scene_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        granrs.Scene(**kw)


def test_step_above_stability_limit_refused_unless_forced():
    scene = two_disks()
    sim = granrs.Simulation(scene)
    limit = sim.dt_limit
    assert sim.dt < limit
    with pytest.raises(ValueError, match="stability limit"):
        granrs.Simulation(scene, dt=1.5 * limit)
    with pytest.raises(ValueError, match="dt = -1"):
        granrs.Simulation(scene, dt=-1.0)
    with pytest.warns(RuntimeWarning, match=r"1\.50 of the two-body stability limit"):
        assert granrs.Simulation(scene, dt=1.5 * limit, force_dt=True).dt == 1.5 * limit
    with pytest.raises(ValueError, match="stability limit"):
        sim.dt = 2 * limit


def test_instability_is_a_granrs_error_naming_step_and_disk():
    scene = granrs.Scene(width=10.0, gravity=0.0, damping_ratio=0.0)
    scene.add_disks([2.0, 2.9], [1.0, 1.0], 0.5)
    with pytest.warns(RuntimeWarning, match="stability limit"):
        sim = granrs.Simulation(scene, dt=0.05, force_dt=True)
    with pytest.raises(granrs.InstabilityError, match=r"step \d+: particle [01]"):
        sim.run(1000)
    assert np.isfinite(sim.positions).all() and np.isfinite(sim.velocities).all()


def test_bad_run_arguments():
    sim = granrs.Simulation(two_disks())
    with pytest.raises(ValueError, match="steps = -1"):
        sim.run(-1)
    with pytest.raises(ValueError, match="tol_force = 0"):
        sim.relax(tol_force=0.0)
    with pytest.raises(ValueError, match="method"):
        sim.relax(method="magic")
    with pytest.raises(ValueError, match="disk 7 does not exist"):
        sim.apply_force([7], 0.0, -1.0)
    with pytest.raises(ValueError, match=r"expected shape \(N, 2\)|rows"):
        sim.set_velocities(np.zeros((3, 2)))


def test_external_force_ramp_and_replacement():
    scene = granrs.Scene(width=10.0, gravity=0.0, mu=0.0)
    scene.add_disks([2.0, 6.0], [1.0, 1.0], 0.5)
    sim = granrs.Simulation(scene)
    ramp = 100 * sim.dt
    sim.apply_force([0], 0.0, -2.0, ramp_time=ramp)
    sim.run(50)
    assert sim.external_forces()[0, 1] == pytest.approx(-1.0, rel=1e-9)
    sim.run(100)
    assert sim.external_forces()[0, 1] == -2.0
    sim.apply_force([0], 1.0, 0.0)  # replaces
    assert sim.external_forces()[0].tolist() == [1.0, 0.0]
    # A free disk under a constant force accelerates at F/m.
    v0 = sim.velocities[0, 0]
    sim.run(100)
    assert sim.velocities[0, 0] - v0 == pytest.approx(100 * sim.dt / sim.mass[0], rel=1e-9)


def test_threads_give_bit_identical_results():
    a = small_pile(threads=1)
    b = small_pile(threads=2)
    assert (a.threads, b.threads) == (1, 2)
    a.run(3000)
    b.run(3000)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.omega, b.omega)


def test_serial_thresholds_do_not_change_results(tmp_path):
    # Thresholds 0: the small pile runs the parallel force and integrator loops on
    # two threads; the default keeps it on the calling thread.
    serial = small_pile(threads=2)
    scene = granrs.Scene(width=serial.width, mu=0.5)
    scene.add_disks(serial.positions[:, 0], serial.positions[:, 1], serial.radius, fixed=serial.fixed)
    forced = granrs.Simulation(scene, threads=2, parallel_min_pairs=0, parallel_min_disks=0)
    serial.run(3000)
    forced.run(3000)
    assert np.array_equal(serial.positions, forced.positions)
    assert np.array_equal(serial.velocities, forced.velocities)
    assert np.array_equal(serial.omega, forced.omega)
    assert np.array_equal(serial.net_forces(), forced.net_forces())
    path = tmp_path / "forced.npz"
    forced.save(path)
    again = granrs.Simulation.load(path)
    assert again.options["parallel_min_pairs"] == 0 and again.options["parallel_min_disks"] == 0
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="parallel_min_pairs"):
            granrs.Simulation(scene, parallel_min_pairs=bad)


def test_the_split_of_a_run_into_calls_and_chunks_changes_no_bit():
    # One call of 2,000 steps (chunks of 16, then growing) against calls of 1, 7,
    # 300 and 1,692 steps: the later calls start from the chunk length the earlier
    # ones settled on, so the chunk boundaries fall elsewhere; no bit may move.
    whole, split = small_pile(), small_pile()
    whole.run(2000)
    for steps in (1, 7, 300, 1692):
        split.run(steps)
    assert split.step_count == whole.step_count == 2000
    for name in ("positions", "velocities", "omega"):
        assert np.array_equal(getattr(split, name), getattr(whole, name)), name
    assert np.array_equal(split.net_forces(), whole.net_forces())


def test_copy_is_independent():
    sim = small_pile()
    sim.run(500)
    twin = sim.copy()
    sim.run(500)
    assert twin.step_count == 500 and sim.step_count == 1000
    twin.run(500)
    assert np.array_equal(twin.positions, sim.positions)


def test_save_and_load_continue_bit_identically(tmp_path):
    sim = small_pile()
    sim.run(800)
    sim.apply_force([len(sim) - 1], 0.3, -1.0, ramp_time=200 * sim.dt)
    sim.run(100)
    sim.metadata["note"] = "mid-ramp"
    path = tmp_path / "state.npz"
    sim.save(path)
    again = granrs.Simulation.load(path)
    assert again.metadata == {"note": "mid-ramp"}
    assert again.step_count == sim.step_count and again.time == sim.time
    sim.run(700)
    again.run(700)
    for attr in ("positions", "velocities", "omega"):
        assert np.array_equal(getattr(sim, attr), getattr(again, attr)), attr
    ca, cb = sim.contact_arrays(), again.contact_arrays()
    assert np.array_equal(ca["xi"], cb["xi"]) and np.array_equal(ca["fz"], cb["fz"])


def test_corrupt_or_truncated_save_file(tmp_path):
    sim = small_pile()
    path = tmp_path / "s.npz"
    sim.save(path)
    data = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="trunc.npz"):
        granrs.Simulation.load(tmp_path / "trunc.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="junk.npz"):
        granrs.Simulation.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="other.npz"):
        granrs.Simulation.load(tmp_path / "other.npz")


def test_interrupted_run_leaves_a_consistent_state():
    sim = small_pile()
    calls = []

    def stop(done, total):
        calls.append(done)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sim._engine.run(10_000, stop)
    assert calls and sim.step_count == calls[0] < 10_000
    assert np.isfinite(sim.positions).all()
    # It continues as if never interrupted.
    ref = small_pile()
    ref.run(sim.step_count + 100)
    sim.run(100)
    assert np.array_equal(ref.positions, sim.positions)


def test_interrupted_relax_restores_the_step():
    sim = small_pile()
    dt = sim.dt

    def stop(steps, f, v):
        if steps > 100:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sim._engine.relax(progress=stop)
    assert sim.dt == dt


def test_add_disks_to_a_running_simulation_keeps_indices_and_history():
    sim = small_pile()
    sim.run(2000)
    before = sim.contact_arrays()
    ids = sim.add_disks(3.0, 60.0, 0.7)
    assert ids.tolist() == [len(sim) - 1]
    after = sim.contact_arrays()
    assert np.array_equal(before["i"], after["i"]) and np.array_equal(before["xi"], after["xi"])
    with pytest.raises(ValueError, match="radius = -1"):
        sim.add_disks(3.0, 70.0, -1.0)


def test_progress_bar_runs():
    sim = small_pile()
    sim.run(200, progress=True)
    info = sim.relax(progress=True, max_steps=500)
    assert info["steps"] == 500 and not info["converged"]


def test_frictionless_scene_keeps_no_spin():
    sim = small_pile(mu=0.0)
    sim.run(3000)
    assert not sim.omega.any()
    assert not sim.contact_arrays()["xi"].any()


def test_step_above_half_the_two_body_limit_warns_of_packings():
    import warnings

    scene = granrs.Scene(width=10.0, gravity=0.0)
    scene.add_disks([2.0, 4.0], [1.0, 1.0], 0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sim = granrs.Simulation(scene)              # t_c/50: far below, silent
        sim.dt = 0.45 * sim.dt_limit
    with pytest.warns(RuntimeWarning, match="dense packing"):
        sim.dt = 0.6 * sim.dt_limit
    with pytest.warns(RuntimeWarning, match="0.90 of the two-body stability limit"):
        granrs.Simulation(scene, dt=0.9 * sim.dt_limit)


def _numbered_lattice(perm, sort=True):
    """A compressed 20 x 20 lattice (three and four contacts a disk, so that the
    order of a sum shows) with random velocities, its disks numbered by ``perm``
    (disk ``u`` is site ``perm[u]``)."""
    rng = np.random.default_rng(4)
    site = np.arange(400)
    x, z = 0.725 + 1.45 * (site % 20), 0.725 + 1.45 * (site // 20)
    r, v = rng.uniform(0.727, 0.731, 400), rng.normal(0.0, 0.3, (400, 2))
    scene = granrs.Scene(width=29.0, gravity=0.0, mu=0.5, damping_ratio=0.2)
    scene.add_disks(x[perm], z[perm], r[perm])
    sim = granrs.Simulation(scene, sort=sort)
    sim.set_velocities(v[perm])
    return sim


def test_any_numbering_of_a_scene_gives_the_same_bits():
    # The engine keeps its own spatial order, a function of the geometry, and
    # resorts it as disks change cells: the same scene numbered two ways runs the
    # same sums, so every disk ends with the same bits. Kept in the given order
    # (sort=False), the numbering sets the summation order and the runs part.
    perm = np.random.default_rng(7).permutation(400)
    runs = {}
    for sort in (True, False):
        a, b = _numbered_lattice(np.arange(400), sort), _numbered_lattice(perm, sort)
        for s in (a, b):
            s.run(2500)
        back = np.empty((400, 2))
        back[perm] = b.positions
        runs[sort] = (a, back)
        c = b.contacts()
        ij = np.sort(np.stack([perm[c["i"].to_numpy()], perm[c["j"].to_numpy()]], 1), axis=1)
        ref = a.contacts()
        assert sorted(map(tuple, ij)) == sorted(zip(ref["i"].to_list(), ref["j"].to_list()))
    a, back = runs[True]
    assert a.resorts >= 1 and np.array_equal(a.positions, back)
    a, back = runs[False]
    assert a.resorts == 0 and not np.array_equal(a.positions, back)
    np.testing.assert_allclose(a.positions, back, rtol=0, atol=1e-6)
    # What the engine holds per disk: positions, velocities, forces, the neighbour list.
    assert 150 < runs[True][0].memory_bytes / 400 < 1000
