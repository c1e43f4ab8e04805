"""The linear response: exact invariants of the solve (the floor carries the load,
superposition), the sliding statuses, floppy modes and singular scenes, and the DEM
limit of small loads."""

import numpy as np
import pytest

import granrs
from granrs.linear import LinearResponse, LinearSolver, SingularStiffness


@pytest.fixture(scope="module")
def sample():
    return granrs.prepare_sample(seed=1, n_bulk=200, n_floor=16, tol_force=1e-8, tol_velocity=1e-9,
                                 progress=False)


@pytest.fixture(scope="module")
def frictionless():
    return granrs.prepare_sample(seed=2, n_bulk=200, n_floor=16, mu=0.0, tol_force=1e-8, tol_velocity=1e-9,
                                 progress=False)


# The solve is refined to a relative residual ~1e-14; the floor forces are sums of a
# few contact increments of size ~F0, so their total matches F0 to ~1e-13 F0. 1e-11
# leaves room for a larger sample and is far below any physical effect.
ROUND_OFF = 1e-11


@pytest.mark.parametrize("sliding", ["stick", "slide", "consistent"])
def test_floor_carries_the_load(sample, sliding):
    r = granrs.linear_response(sample, 0.4 * sample.width, F0=7.0, sliding=sliding)
    assert isinstance(r, granrs.LoadResponse) and isinstance(r, LinearResponse) and r.sim is None
    assert abs(-r.dfz.sum() - 7.0) < ROUND_OFF * 7.0
    np.testing.assert_array_equal(r.applied, [0.0, -7.0])
    assert r.relax["converged"] and r.steps == 0 and r.meta["sliding"] == sliding
    # The contact increments balance the load on every free disk.
    c = r.contacts
    net = np.zeros((sample.n_disks, 2))
    np.add.at(net, c["i"], np.stack([c["dfx"], c["dfz"]], 1))
    np.add.at(net, c["j"], -np.stack([c["dfx"], c["dfz"]], 1))
    net[r.ids] += r.force
    free = ~sample.fixed
    assert np.abs(net[free]).max() < ROUND_OFF * 7.0


def test_oblique_uniform_load_puts_its_vertical_part_on_the_floor(frictionless):
    sol = LinearSolver(frictionless)
    r = sol.uniform_load(F0=7.0, angle=45.0)
    assert abs(-r.dfz.sum() - 7.0 * np.sin(np.pi / 4)) < ROUND_OFF * 7.0
    K = sol.stiffness()
    # Frictionless: the Hessian, symmetric to the last bit (each entry is the same
    # sum of the same products).
    assert abs(K - K.T).max() == 0.0


def test_superposition_is_exact(sample):
    sol = LinearSolver(sample, sliding="stick")
    a = sol.point_load(0.2 * sample.width, F0=3.0)
    b = sol.point_load(0.7 * sample.width, F0=5.0)
    both = sol.load([a.meta["disk"], b.meta["disk"]], 0.0, [-3.0, -5.0])
    np.testing.assert_allclose(both.dfz, a.dfz + b.dfz, rtol=0, atol=ROUND_OFF * 8.0)
    np.testing.assert_allclose(both.dq, a.dq + b.dq, rtol=0, atol=ROUND_OFF * np.abs(both.dq).max())
    # Linear in F0.
    a2 = sol.point_load(0.2 * sample.width, F0=6.0)
    np.testing.assert_allclose(a2.dfz, 2 * a.dfz, rtol=0, atol=ROUND_OFF * 6.0)


def test_frictional_stiffness_is_not_symmetric(sample):
    K = LinearSolver(sample, sliding="stick").stiffness()
    asym = abs(K - K.T).max()
    # The asymmetric part is F_t/d: of the order of the tangential forces (~1), far
    # above round-off of entries ~1e4, far below k_n.
    assert 1e-3 < asym < 1e3


def _check_slip_rule(sol, r):
    """In consistent statuses a contact on the bound slides exactly when the increment
    drives its spring past the bound; returns the number of status changes."""
    drive = sol._core.slip_drive(r.dq)
    np.testing.assert_array_equal(r.contacts["sliding"], sol.on_bound & (drive > 0))
    assert r.relax["iterations"] == len(r.relax["status_changes"]) + 1
    return sum(r.relax["status_changes"])


def test_consistent_statuses_satisfy_the_slip_rule(sample):
    # With a wide tolerance some contacts count as on the bound (20 of this sample's at
    # 0.15), and the iteration has something to decide.
    sol = LinearSolver(sample, sliding="consistent", limit_tol=0.15)
    assert sol.on_bound.sum() >= 3
    changed = 0
    for x in np.linspace(0.05, 0.95, 5) * sample.width:
        changed += _check_slip_rule(sol, sol.point_load(x, F0=7.0))
    assert changed > 0, "no load changed a status: the test decides nothing"
    stick = LinearSolver(sample, sliding="stick", limit_tol=0.2).point_load(0.5 * sample.width)
    slide = LinearSolver(sample, sliding="slide", limit_tol=0.2).point_load(0.5 * sample.width)
    assert np.abs(stick.dfz - slide.dfz).max() > 1e-6


def test_cycling_statuses_raise(sample):
    # With more contacts counted on the bound (0.25: over 30 of this sample's) the
    # status iteration can go round in a circle on some loads: it then says so, and the
    # loads it solves obey the slip rule.
    sol = LinearSolver(sample, sliding="consistent", limit_tol=0.25)
    cycled = 0
    for x in np.linspace(0.05, 0.95, 5) * sample.width:
        try:
            r = sol.point_load(x, F0=7.0)
        except RuntimeError as e:
            assert "sliding statuses cycle" in str(e)
            cycled += 1
            continue
        _check_slip_rule(sol, r)
    assert cycled > 0, "no load cycled: the error path is not reached"


def test_load_on_a_rattler_is_refused(sample):
    sim = sample.copy()
    # A disk in the air, touching nothing: a rattler.
    top = sim.positions[:, 1].max() + 5.0
    (d,) = sim.add_disks([0.5 * sim.width], [top], [0.6])
    sol = LinearSolver(sim)
    assert list(sol.floppy()["rattlers"]) == [d]
    with pytest.raises(ValueError, match=r"floppy coordinates.*disk %d" % d):
        sol.load([d], 0.0, -1.0)
    # Loads elsewhere are unaffected.
    r = sol.point_load(0.3 * sim.width, F0=1.0)
    assert abs(-r.dfz.sum() - 1.0) < ROUND_OFF


def test_singular_scene_is_a_clear_error():
    # A periodic row of touching free disks with no floor: every disk has two
    # contacts, but the row translates freely (a zero mode the contact network does
    # not show).
    n, r = 12, 0.5
    width = n * 2 * r * 0.999
    scene = granrs.Scene(width=width, gravity=0.0, mu=0.0)
    scene.add_disks(np.arange(n) * width / n, np.full(n, 3.0), np.full(n, r))
    sim = granrs.Simulation(scene)
    with pytest.raises(SingularStiffness, match="singular"):
        LinearSolver(sim).load([0], 0.0, -1.0)


def test_bad_arguments_name_the_value(sample):
    with pytest.raises(ValueError, match="sliding = 'sticky'"):
        LinearSolver(sample, sliding="sticky")
    with pytest.raises(ValueError, match="limit_tol"):
        LinearSolver(sample, limit_tol=2.0)
    sol = LinearSolver(sample)
    with pytest.raises(ValueError, match="fixed"):
        sol.load([0], 0.0, -1.0)
    with pytest.raises(ValueError, match="not disks"):
        sol.load([10**6], 0.0, -1.0)


def test_dem_response_tends_to_the_linear_one(sample):
    # The DEM response per unit load at F0 = 0.01 <m>g, relaxed to 1e-9 <m>g, against
    # the linear one: on the 900-disk sample of the docs they differ by a few 1e-4
    # (relative L2 over the floor); 1e-2 leaves room for this smaller sample while
    # being far below the 5% by which F0 = 1 already differs.
    x = 0.5 * sample.width
    lin = LinearSolver(sample).point_load(x, F0=1.0)
    dem = granrs.point_load(sample, x, F0=0.01, tol_force=1e-9, tol_velocity=1e-10, progress=False)
    err = np.linalg.norm(dem.dfz / 0.01 - lin.dfz) / np.linalg.norm(lin.dfz)
    assert err < 1e-2, err


def test_reproduce_with_linear_responses(tmp_path):
    import concurrent.futures as cf
    import json

    from granrs.ensemble import EnsembleSpec, run_ensemble
    from granrs.reproduce import reproduce

    tiny = dict(n_samples=2, n_loads=2, n_bulk=150, n_floor=16, uniform_samples=1)
    with cf.ThreadPoolExecutor(max_workers=1) as ex:
        summary = reproduce(tmp_path, quick=True, executor=ex, progress=False, response="linear", **tiny)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["response"] == "linear" and on_disk["sliding"] == "consistent"
    assert on_disk["n_e"] == 4 and summary["point_load_steps_median"] == 0
    # Exact balance and exact linearity, to round-off.
    assert on_disk["response_integral_rel_error"] < ROUND_OFF
    assert on_disk["linearity_rel_error"] < ROUND_OFF
    for name in ("fig1.png", "fig2.png", "fig3.png", "fig4.png", "profiles.parquet"):
        assert (tmp_path / name).stat().st_size > 0, name
    # Linear and DEM responses live under different cache keys, the samples are shared.
    lin = EnsembleSpec(**tiny, response="linear")
    dem = EnsembleSpec(**tiny)
    assert lin.key() != dem.key() and lin.sample_key() == dem.sample_key()
    run = run_ensemble(lin, tmp_path / "cache", progress=False)   # all cached
    r = run.responses("point")[1]
    sample = run.sample(r["sample"])
    direct = LinearSolver(sample).point_load(float(r["x_load"]), F0=lin.F0)
    np.testing.assert_array_equal(r["dfz"], direct.dfz)
    with pytest.raises(ValueError, match="response = 'fem'"):
        EnsembleSpec(response="fem")


def test_linear_range_is_where_the_first_contact_slips_or_opens(sample):
    sol = LinearSolver(sample, sliding="stick")
    r = sol.point_load(0.5 * sample.width, F0=1.0)
    s = r.relax["linear_range"]
    assert 0 < s < np.inf
    c = sol.contacts
    fn = c["fn"] + s * r.contacts["dfn"]
    ft = c["ft"] + s * r.contacts["dft"]
    excess = np.abs(ft) - c["mu"] * fn
    k = [(i, j) for i, j in zip(c["i"], c["j"])].index(r.relax["first_event"]["contact"])
    # The named contact is on the bound (or opens) at that scale, to round-off of
    # forces ~1; below it, no contact is beyond the bound or open.
    if r.relax["first_event"]["event"] == "opens":
        assert abs(fn[k]) < 1e-9
    else:
        assert abs(excess[k]) < 1e-9 * c["fn"][k]
    below = 1 - 1e-6
    fn_b = c["fn"] + below * s * r.contacts["dfn"]
    ft_b = c["ft"] + below * s * r.contacts["dft"]
    assert np.all(fn_b > 0) and np.all(np.abs(ft_b) <= c["mu"] * fn_b)
