"""The quasi-static path (`granrs.quasistatic`): its invariants, its end state as an
engine state, its events against brute force, and its complementarity solver."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import granrs
from granrs._tangent import Tangent
from granrs.protocol import floor_fz
from granrs.quasistatic import _lemke, quasistatic_load, quasistatic_response, quasistatic_uniform_load


@pytest.fixture(scope="module")
def pile():
    # Prepared without sleeping: on this pile the paths below meet no mechanism. The
    # default preparation of the same seed (sleeping in its final relaxation) ends in
    # another static state, on which the path at F0 = 3 hands over to the DEM once, and
    # a hand-over's FIRE path is not the brute force's: the comparison with fine steps
    # would measure the two DEM relaxations, not the event detection.
    return granrs.prepare_sample(seed=1, n_bulk=200, n_floor=16, progress=False, threads=1, sleep=False)


@pytest.fixture(scope="module")
def loaded(pile):
    return quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, progress=False)


def _unit(sim) -> float:
    return float(sim.mass[~sim.fixed].mean()) * abs(sim.gravity)


def test_response_integral_and_static_end(pile, loaded):
    r = loaded
    n_free = int((~pile.fixed).sum())
    tol = r.relax["tol_force"] * _unit(pile)
    # Static equilibrium of the start and the end: the floor carries the weight and
    # the load up to the residual forces, each at most tol on each free disk.
    assert abs(-r.dfz.sum() - 7.0) <= 2 * n_free * tol
    # The end state by the engine's own forces (net force and torque of every free disk).
    sim = r.sim
    free = ~sim.fixed
    assert np.abs(sim.net_forces()[free]).max() <= tol
    assert np.abs(sim.net_torques()[free] / sim.radius[free]).max() <= tol
    assert r.relax["residual_end"] <= r.relax["tol_force"]
    # The floor forces of the returned Simulation are the response's.
    _, fz = floor_fz(sim)
    assert np.abs(fz - r.fz_loaded).max() <= 1e-9
    assert r.relax["events"] == len(r.events) > 0
    kinds = {e["kind"] for e in r.events}
    assert kinds <= set(granrs.quasistatic.EVENT_KINDS)
    lams = [e["lam"] for e in r.events]
    assert lams == sorted(lams) and 0.0 <= lams[0] and lams[-1] <= 1.0


def test_end_state_continues(pile, loaded):
    sim = loaded.sim.copy()
    p0 = sim.positions.copy()
    _, fz0 = floor_fz(sim)
    info = sim.relax(tol_force=1e-6, tol_velocity=1e-7, progress=False)
    assert info["converged"]
    # Already static far below the tolerance: relax stops at its first checks and
    # nothing moves beyond round-off.
    assert info["steps"] <= 10 * 3
    assert np.abs(sim.positions - p0).max() < 1e-9 * pile.mean_diameter
    assert np.abs(floor_fz(sim)[1] - fz0).max() < 1e-6
    # Removing the load: the floor carries the weight again (each free disk static
    # to the tolerance) and the load is gone.
    info = granrs.remove_load(sim, ramp_time=1.0, stages=10, tol_force=1e-6, tol_velocity=1e-7)
    assert info["converged"]
    assert np.all(sim.external_forces() == 0)
    weight = float(sim.mass[~sim.fixed].sum()) * sim.gravity
    assert abs(-floor_fz(sim)[1].sum() - weight) <= 2 * int((~sim.fixed).sum()) * 1e-6 * _unit(sim)


def test_small_load_is_the_linear_response(pile):
    # Below the first event the path is one linear step with a Newton correction: it
    # is the linear response up to the nonlinearity of that step, O(F0^2).
    F0 = 1e-3
    r = quasistatic_response(pile, x=0.5 * pile.width, F0=F0, progress=False)
    lin = granrs.linear_response(pile, x=0.5 * pile.width, F0=F0)
    assert lin.relax["linear_range"] > 1.0          # no event up to F0
    assert r.relax["events"] == 0
    # The quasi-static start is the sample corrected to its static tolerance (1e-4),
    # whose residual moves the floor forces by about that much.
    err = np.linalg.norm(r.dfz - lin.dfz) / np.linalg.norm(lin.dfz)
    assert err < 1e-2


def test_events_against_fine_steps(pile):
    # Brute force without event detection: 400 equal load steps, each corrected by
    # the same engine law (springs clamped and released by the law as a DEM step
    # does). Its error is first order in the step at each slip reversal, so the
    # event path must agree with it to about the step (1/400) times the response.
    F0 = 3.0
    ev = quasistatic_response(pile, x=0.5 * pile.width, F0=F0, progress=False)
    fine = quasistatic_response(pile, x=0.5 * pile.width, F0=F0, progress=False, min_step=1 / 400,
                                max_step=1 / 400)
    assert fine.relax["steps"] == 400 and ev.relax["steps"] < 100
    assert ev.relax["hand_overs"] == 0 and fine.relax["hand_overs"] == 0, "a mechanism on the path"
    err = np.linalg.norm(ev.dfz - fine.dfz) / np.linalg.norm(ev.dfz)
    assert err < 5e-3
    # The first stick->slide events happen at the same loads: the brute-force path
    # first sees each contact sliding within one of its steps after the event.
    first = {}
    for e in fine.events:
        first.setdefault((e["i"], e["j"], e["kind"]), e["lam"])
    matched = 0
    for e in ev.events[:5]:
        if e["kind"] != "stick->slide":
            continue
        lam_fine = first.get((e["i"], e["j"], "stick->slide"))
        assert lam_fine is not None
        assert e["lam"] - 1e-9 <= lam_fine <= e["lam"] + 1 / 400 + 1e-9
        matched += 1
    assert matched >= 2


def test_slow_dem_ramp_approaches_it(pile):
    # The quasi-static response is the limit of slow ramps: measured on this pile at
    # F0 = 7, T = 5, 20, 80 sqrt(<d>/g) are 1.0%, 0.23% and 0.08% from it (L2). A ramp
    # four times slower must come at least twice closer.
    F0 = 7.0
    x = 0.5 * pile.width
    qs = quasistatic_response(pile, x=x, F0=F0, progress=False)
    dist = []
    for T in (5.0, 20.0):
        d = granrs.point_load(pile, x, F0=F0, ramp_time=T, tol_force=1e-7, tol_velocity=1e-8, progress=False)
        dist.append(np.linalg.norm(d.dfz - qs.dfz) / np.linalg.norm(d.dfz))
    assert dist[1] < 0.5 * dist[0]
    assert dist[1] < 5e-3


def test_uncorrected_path_drifts(pile, loaded):
    raw = quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, progress=False, correct=False)
    # Without the Newton correction the states are the linear predictor's: their
    # residual is that of the neglected nonlinearity, well above the tolerance.
    assert raw.relax["residual_end"] > 100 * loaded.relax["tol_force"]
    assert len(raw.relax["residual_drift"]) == raw.relax["steps"]


def test_oblique_uniform_load(pile):
    F0 = 2.0
    r = quasistatic_uniform_load(pile, F0=F0, angle=45.0, progress=False)
    n_free = int((~pile.fixed).sum())
    tol = r.relax["tol_force"] * _unit(pile)
    assert abs(-r.dfz.sum() - F0 * math.sin(math.radians(45))) <= 2 * n_free * tol
    # The floor takes the horizontal part too (against the sample as prepared, whose
    # free disks are static to 1e-4 <m>g each).
    fx_floor = granrs.floor_forces(r.sim)[1][:, 0].sum() - granrs.floor_forces(pile)[1][:, 0].sum()
    assert abs(fx_floor - F0 * math.cos(math.radians(45))) <= n_free * 1e-4 * _unit(pile)
    assert r.meta["kind"] == "uniform" and r.meta["angle"] == 45.0
    assert np.allclose(r.applied, [F0 * math.cos(math.radians(45)), -F0 * math.sin(math.radians(45))])


def test_dem_takes_the_load_on_after_max_hand_overs(pile, monkeypatch):
    """A path that meets a mechanism at every state: after ``max_hand_overs``
    hand-overs the DEM takes the load on to lam = 1 in doubling pushes, and the end
    is the same static state of the full load a path that reached 1 gives."""
    from granrs import quasistatic as qs

    def no_rate(self, S, mask):
        raise qs._Unstable("a mechanism everywhere (test)")

    monkeypatch.setattr(qs._Path, "_consistent", no_rate)
    r = quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, max_hand_overs=2, progress=False)
    hand = [e for e in r.events if e["kind"] == "hand-over"]
    lams = [e["lam"] for e in hand]
    # Two hand-overs of the path (pushes 1e-3, 2e-3), then the DEM's own pushes keep
    # doubling (4e-3, 8e-3, ...): after k pushes lam = (2^k - 1) 1e-3, capped at 1, so
    # the tenth reaches the full load.
    assert r.relax["dem_from"] == pytest.approx(lams[1])
    assert lams[:3] == pytest.approx([qs.HANDOVER_STEP, 3 * qs.HANDOVER_STEP, 7 * qs.HANDOVER_STEP])
    assert lams[-1] == 1.0 and len(hand) == r.relax["hand_overs"] == 10
    assert "the DEM takes the load on" in hand[2]["reason"]
    n_free = int((~pile.fixed).sum())
    tol = r.relax["tol_force"] * _unit(pile)
    assert abs(-r.dfz.sum() - 7.0) <= 2 * n_free * tol
    assert np.abs(r.sim.net_forces()[~r.sim.fixed]).max() <= tol
    # With no hand-over allowed the DEM takes over at the first mechanism.
    r0 = quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, max_hand_overs=0, progress=False)
    assert r0.relax["dem_from"] == 0.0 and r0.relax["hand_overs"] == 10


def test_hand_over_by_the_region_that_moves(pile, monkeypatch):
    """A hand-over that FIRE on the whole has not relaxed within `LOCAL_AFTER` steps
    relaxes the disks around the unbalanced ones alone, then corrects the whole by
    Newton: fewer disks than the pile in that relaxation, its steps counted, and the
    end static with the load carried as ever. Without it (`HANDOVER_LOCAL` off) the
    same hand-overs relax the whole."""
    from granrs import _handover as ho
    from granrs import quasistatic as qs

    def no_rate(self, S, mask):
        raise qs._Unstable("a mechanism everywhere (test)")

    monkeypatch.setattr(qs._Path, "_consistent", no_rate)
    monkeypatch.setattr(ho, "LOCAL_AFTER", 5)
    monkeypatch.setattr(ho, "LOCAL_RADIUS", 3.0)
    n_free = int((~pile.fixed).sum())
    tol = 1e-8 * _unit(pile)
    r = quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, max_hand_overs=2, progress=False)
    hand = [e for e in r.events if e["kind"] == "hand-over"]
    local = [e for e in hand if "local_steps" in e]
    # The path's own two hand-overs try the region; the DEM's pushes after them relax
    # the whole.
    assert len(local) == 2 and all(e["lam"] <= r.relax["dem_from"] + 1e-12 for e in local)
    assert all(0 < e["local_disks"] < n_free and e["local_steps"] > 0 for e in local)
    assert all(e["local"] == "corrected" or e["local"].startswith(("the whole relaxed", "the region rearranged"))
               for e in local)
    assert r.relax["dem_local_steps"] == sum(e["local_steps"] for e in local)
    assert np.abs(r.sim.net_forces()[~r.sim.fixed]).max() <= tol
    assert abs(-r.dfz.sum() - 7.0) <= 2 * n_free * tol
    monkeypatch.setattr(ho, "HANDOVER_LOCAL", False)
    w = quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, max_hand_overs=2, progress=False)
    assert w.relax["dem_local_steps"] == 0 and not any("local_steps" in e for e in w.events)
    assert len([e for e in w.events if e["kind"] == "hand-over"]) == len(hand)


def test_hand_overs_with_sleeping_disks(pile, monkeypatch):
    """``dem_sleep``: the hand-overs' relaxations put disks at rest to sleep (fewer
    awake disk-steps than disks times steps; without it every free disk is awake in
    every step), and the end is static to the path's tolerance all the same."""
    from granrs import quasistatic as qs

    def no_rate(self, S, mask):
        raise qs._Unstable("a mechanism everywhere (test)")

    monkeypatch.setattr(qs._Path, "_consistent", no_rate)
    n_free = int((~pile.fixed).sum())
    tol = 1e-8 * _unit(pile)
    plain = quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, max_hand_overs=0, progress=False)
    slept = quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, max_hand_overs=0, dem_sleep=True, progress=False)
    assert plain.relax["dem_awake_disk_steps"] == n_free * plain.relax["dem_steps"] > 0
    assert 0 < slept.relax["dem_awake_disk_steps"] < n_free * slept.relax["dem_steps"]
    hand = [e for e in slept.events if e["kind"] == "hand-over"]
    assert sum(e["dem_awake_disk_steps"] for e in hand) == slept.relax["dem_awake_disk_steps"]
    for r in (plain, slept):
        assert np.abs(r.sim.net_forces()[~r.sim.fixed]).max() <= tol
        assert abs(-r.dfz.sum() - 7.0) <= 2 * n_free * tol


def test_woodbury_columns_come_back(pile):
    """A contact that returns to a status it had since the factorisation takes its
    Woodbury columns back (no new LU solve), and the updated tangent solves as a
    fresh factorisation of the same statuses does."""
    from granrs import quasistatic as qs

    core = granrs._granrs.StiffnessCore(pile._engine)
    n, fixed = pile.n_disks, np.asarray(pile.fixed, dtype=bool)
    frictional = bool(core.frictional)
    c = core.contacts()
    mask0 = c["sliding"].copy()
    rng = np.random.default_rng(0)
    # Contacts between two free disks (a change acts on coordinates the base keeps).
    both = np.flatnonzero(~fixed[c["i"]] & ~fixed[c["j"]] & (c["mu"] > 0))
    flip = rng.choice(both, 4, replace=False)
    m1 = mask0.copy()
    m1[flip] = ~m1[flip]
    m2 = m1.copy()
    m2[flip[:2]] = mask0[flip[:2]]
    Q = rng.standard_normal((n, 3))
    opts = dict(splu_options=qs.SPLU_OPTIONS, status_at_geometry=qs.STATUS_AT_GEOMETRY)
    T = Tangent(core, mask0, n, frictional, fixed, reuse=True, **opts)
    fresh_solves = []
    for m in (m1, m2, m1):
        spent = T.update(core, m)
        fresh_solves.append(spent)
        direct = Tangent(core, m, n, frictional, fixed, **opts).solve(Q)
        assert np.allclose(T.solve(Q), direct, rtol=0.0, atol=1e-9 * np.abs(direct).max())
    keys = c["i"][flip[:2]] * n + c["j"][flip[:2]]
    back = sum(T.mods[int(k)][2].shape[1] for k in keys)
    assert back > 0 and T.reused == back and fresh_solves[2] == 0
    # Without reuse the return costs its solves again.
    T = Tangent(core, mask0, n, frictional, fixed, reuse=False, **opts)
    spent = [T.update(core, m) for m in (m1, m2, m1)]
    assert T.reused == 0 and spent[2] == back


def test_listed_candidates_take_the_same_path(pile, loaded, monkeypatch):
    """The force evaluations near the last refresh of the near pairs take those pairs
    as their candidates instead of the grid's search: the same contacts, so the same
    path to the bit (events, response and end state), with most evaluations listed."""
    from granrs import quasistatic as qs

    r = loaded
    assert 0 < r.relax["listed_evaluations"] <= r.relax["force_evaluations"]
    monkeypatch.setattr(qs, "NEAR_CANDIDATES", False)
    g = quasistatic_response(pile, x=0.5 * pile.width, F0=7.0, progress=False)
    assert g.relax["listed_evaluations"] == 0
    assert g.events == r.events
    assert np.array_equal(g.dfz, r.dfz)
    assert np.array_equal(g.sim.positions, r.sim.positions)
    assert g.relax["force_evaluations"] == r.relax["force_evaluations"]
    # The engine's call with a list: the grid's contacts, and a list out of order refused.
    core = granrs._granrs.StiffnessCore(pile._engine)
    c = core.contacts()
    pos = np.asarray(pile.positions, dtype=float)
    listed = granrs._granrs.StiffnessCore.at(pile._engine, pos, c["i"], c["j"], c["xi"], c["i"], c["j"]).contacts()
    grid = granrs._granrs.StiffnessCore.at(pile._engine, pos, c["i"], c["j"], c["xi"]).contacts()
    assert all(np.array_equal(listed[k], grid[k]) for k in grid)
    with pytest.raises(ValueError, match="must be sorted"):
        granrs._granrs.StiffnessCore.at(pile._engine, pos, c["i"], c["j"], c["xi"],
                                      np.ascontiguousarray(c["i"][::-1]), np.ascontiguousarray(c["j"][::-1]))
    with pytest.raises(ValueError, match="both or neither"):
        granrs._granrs.StiffnessCore.at(pile._engine, pos, c["i"], c["j"], c["xi"], c["i"], None)


def test_path_without_mechanisms_has_no_dem_finish(loaded):
    assert loaded.relax["dem_from"] is None


def test_bad_input(pile):
    with pytest.raises(ValueError, match="tol_force"):
        quasistatic_response(pile, x=1.0, F0=1.0, tol_force=0.0)
    with pytest.raises(ValueError, match="min_step"):
        quasistatic_response(pile, x=1.0, F0=1.0, min_step=2.0)
    with pytest.raises(ValueError, match="fixed"):
        quasistatic_load(pile, [int(np.flatnonzero(pile.fixed)[0])], 0.0, -1.0)
    with pytest.raises(ValueError, match="F0"):
        quasistatic_response(pile, x=1.0, F0=float("nan"))
    with pytest.raises(ValueError, match="max_hand_overs = -1"):
        quasistatic_response(pile, x=1.0, F0=1.0, max_hand_overs=-1)
    with pytest.raises(ValueError, match="dem_fire_dt_max"):
        quasistatic_response(pile, x=1.0, F0=1.0, dem_fire_dt_max=0.0)
    with pytest.raises(TypeError, match="dem_sleep"):
        quasistatic_response(pile, x=1.0, F0=1.0, dem_sleep="yes")
    # Each option refused by name, with what it accepts, before any work is done.
    for kw, msg in [({"max_step": 2.0}, r"max_step = 2.0: must be in \(0, 1\]"),
                    ({"max_rank": 0}, "max_rank = 0: must be an integer >= 1"),
                    ({"max_newton": 0}, "max_newton = 0: must be an integer >= 1"),
                    ({"max_newton": 2.5}, "max_newton = 2.5: must be an integer >= 1"),
                    ({"max_events": 0}, "max_events = 0: must be an integer >= 1"),
                    ({"skin": -0.1}, "skin = -0.1: must be a finite number > 0"),
                    ({"skin": float("nan")}, "skin = nan: must be a finite number > 0"),
                    ({"dem_tol_force": 0.0}, "dem_tol_force = 0.0: must be a finite number > 0"),
                    ({"tol_event": float("inf")}, "tol_event = inf: must be a finite number > 0")]:
        with pytest.raises(ValueError, match=msg):
            quasistatic_response(pile, x=1.0, F0=1.0, **kw)


def test_lemke_against_enumeration():
    rng = np.random.default_rng(3)
    for n in (1, 3, 6):
        for _ in range(20):
            A = rng.standard_normal((n, n))
            B = rng.standard_normal((n, n))
            # Positive definite symmetric part (not symmetric, as the stiffness): a P-matrix.
            M = A @ A.T + np.eye(n) + (B - B.T)
            q = rng.standard_normal(n)
            z = _lemke(M, q)
            assert z is not None
            w = q + M @ z
            assert np.all(z >= -1e-12) and np.all(w >= -1e-10) and abs(z @ w) < 1e-9
            # A P-matrix LCP has one solution: the enumeration of the complementary bases finds the same.
            for S in itertools.product((0, 1), repeat=n):
                S = np.array(S, dtype=bool)
                if not S.any():
                    zz = np.zeros(n)
                else:
                    zz = np.zeros(n)
                    zz[S] = np.linalg.solve(M[np.ix_(S, S)], -q[S])
                ww = q + M @ zz
                if np.all(zz >= -1e-12) and np.all(ww >= -1e-10):
                    assert np.allclose(zz, z, atol=1e-8)


def test_ensemble_tasks(tmp_path):
    from granrs import ensemble

    kw = dict(n_samples=1, n_loads=2, n_bulk=120, n_floor=12, F0=1.0, uniform_samples=1, uniform_angles=(90.0,))
    qs_spec = ensemble.EnsembleSpec(response="quasistatic", **kw)
    keys = {ensemble.EnsembleSpec(response=r, **kw).key() for r in ensemble.RESPONSES}
    assert len(keys) == len(ensemble.RESPONSES)      # each response has its own cache entries
    assert ensemble.EnsembleSpec(response="quasistatic", load_kw={"tol_event": 1e-6}, **kw).key() != qs_spec.key()
    assert qs_spec.sample_key() == ensemble.EnsembleSpec(**kw).sample_key()   # the samples are shared
    cache = tmp_path / f"{qs_spec.key()}@{qs_spec.sample_key()}"
    cache.mkdir()
    ensemble.prepare_task(qs_spec, 0, str(cache))
    for kind, index in (("point", 1), ("uniform", 0)):
        ensemble.load_task(qs_spec, 0, kind, index, str(cache))
        entry = np.load(ensemble._response_path(cache, kind, 0, index, qs_spec.n_loads))
        sample = granrs.Simulation.load(ensemble._sample_path(cache, 0))
        if kind == "point":
            x = float(ensemble.load_positions(sample.width, 2)[1])
            direct = quasistatic_response(sample, x, F0=1.0, progress=False)
        else:
            direct = quasistatic_uniform_load(sample, F0=1.0, angle=90.0, progress=False)
        # The cached entry is the response itself (the path is deterministic).
        assert np.array_equal(entry["dfz"], direct.dfz)
