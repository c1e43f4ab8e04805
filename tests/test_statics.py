"""The numerically static state checked from outside.

`Simulation.relax` reports its own residuals; here the forces, torques, velocities
and spins of the state it returns are recomputed in NumPy from the positions, the
radii, the masses, the velocities and the contact history alone — every pair by
brute force with the minimum image, the linear Cundall–Strack law written out here —
and compared with the tolerances, and the hold rule (``hold`` consecutive passing
checks ``check_every`` steps apart) is checked by replaying the relaxation with fewer
steps.
"""

import numpy as np
import pytest

import granrs


def pile(seed=3, n_floor=12, n_free=60, mu=0.5, mu_fixed=None):
    """Fixed floor disks at z = 0 and free disks on a loose lattice above them."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.6, 1.0, n_floor)
    x = np.cumsum(2 * r + 0.02) - r - 0.01
    scene = granrs.Scene(width=float(np.sum(2 * r + 0.02)), mu=mu, mu_fixed=mu_fixed)
    scene.add_disks(x, 0.0, r, fixed=True)
    per = int(scene.width // 2.05)
    k = np.arange(n_free)
    scene.add_disks((k % per) * 2.05 + 1.02, 2.2 + (k // per) * 2.05, rng.uniform(0.5, 1.0, n_free))
    return granrs.Simulation(scene)


def outside_forces(sim):
    """Net force (N, 2) and torque (N,) on every disk, from the state alone.

    Contact law: n = r_ij/|r_ij| from j to i, t = (−n_z, n_x), overlap δ; on i the
    force F_n n + F_t t with F_n = k_n δ − γ v_n, γ = 2 ζ sqrt(k_n m_eff) (m_eff = the
    free disk's mass against a fixed one), F_t = −k_t ξ clipped to μ|F_n|; on j the
    opposite; torques −R_i F_t and −R_j F_t. Plus gravity on the free disks and the
    external loads. The history ξ of each touching pair is the one state variable
    that positions and velocities do not give.
    """
    p = sim.params
    kn, kt, zeta, g, width = p["kn"], p["kt"], p["damping_ratio"], p["gravity"], p["width"]
    mu = p["mu"]
    mu_fixed = p.get("mu_fixed")
    mu_fixed = mu if mu_fixed is None else mu_fixed
    pos, vel, om = sim.positions, sim.velocities, sim.omega
    rad, mass, fixed = sim.radius, sim.mass, sim.fixed
    n = len(rad)
    hist = {(int(i), int(j)): xi for i, j, xi in zip(*(sim.contact_arrays()[c] for c in ("i", "j", "xi")))}
    i, j = np.triu_indices(n, 1)
    keep = ~(fixed[i] & fixed[j])
    i, j = i[keep], j[keep]
    d = pos[i] - pos[j]
    d[:, 0] -= width * np.round(d[:, 0] / width)
    dist = np.hypot(d[:, 0], d[:, 1])
    touch = dist < rad[i] + rad[j]
    i, j, d, dist = i[touch], j[touch], d[touch], dist[touch]
    nrm = d / dist[:, None]
    tan = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
    delta = rad[i] + rad[j] - dist
    m_eff = np.where(fixed[i], mass[j], np.where(fixed[j], mass[i], mass[i] * mass[j] / (mass[i] + mass[j])))
    gamma = 2 * zeta * np.sqrt(kn * m_eff)
    vn = np.einsum("ij,ij->i", vel[i] - vel[j], nrm)
    fn = kn * delta - gamma * vn
    xi = np.array([hist.get((int(a), int(b)), 0.0) for a, b in zip(i, j)])
    mu_pair = np.where(fixed[i] | fixed[j], mu_fixed, mu)
    lim = mu_pair * np.abs(fn)
    ft = np.clip(-kt * xi, -lim, lim)
    f = fn[:, None] * nrm + ft[:, None] * tan
    force = np.zeros((n, 2))
    torque = np.zeros(n)
    np.add.at(force, i, f)
    np.add.at(force, j, -f)
    np.add.at(torque, i, -rad[i] * ft)
    np.add.at(torque, j, -rad[j] * ft)
    force[:, 1] -= np.where(fixed, 0.0, mass * g)
    force += sim.external_forces()
    contacts = {"i": i, "j": j, "fx": f[:, 0], "fz": f[:, 1], "fn": fn, "ft": ft}
    return force, torque, contacts


def outside_residuals(sim):
    """The four residuals in the tolerance units: |F| and |τ|/R in <m>g, |v| and
    |ω|R in sqrt(g<d>), over the free disks (<m>, <d>: their mean mass and diameter)."""
    force, torque, _ = outside_forces(sim)
    free = ~sim.fixed
    g = abs(sim.params["gravity"])
    m, d = sim.mass[free].mean(), 2 * sim.radius[free].mean()
    fs, vs = m * g, np.sqrt(g * d)
    r = sim.radius[free]
    return {
        "max_force": np.hypot(*force[free].T).max() / fs,
        "max_torque": (np.abs(torque[free]) / r).max() / fs,
        "max_velocity": np.hypot(*sim.velocities[free].T).max() / vs,
        "max_omega": (np.abs(sim.omega[free]) * r).max() / vs,
    }


def passes(res, tol_f, tol_v):
    return (res["max_force"] < tol_f and res["max_torque"] < tol_f
            and res["max_velocity"] < tol_v and res["max_omega"] < tol_v)


@pytest.mark.parametrize("method, mu_fixed", [("fire", None), ("local", None), ("fire", 0.0)])
def test_relaxed_state_is_static_when_recomputed_from_outside(method, mu_fixed):
    """The returned state meets the tolerances by an independent recomputation, and
    the contact forces it reports are the ones the law gives for that state."""
    tol_f, tol_v = 1e-4, 1e-5
    sim = pile(mu_fixed=mu_fixed)
    info = sim.relax(tol_f, tol_v, method=method)
    assert info["converged"], info
    res = outside_residuals(sim)
    assert passes(res, tol_f, tol_v), res
    # The engine's residuals come from the forces of its last step, whose dashpots
    # saw the step's predicted velocities (and FIRE then mixes or zeroes the
    # velocities): they differ from these by up to γ |Δv| ≈ 240 × 1e−5, so only the
    # verdict is compared, and the velocities, which are the same numbers.
    assert passes(info, tol_f, tol_v)
    assert res["max_velocity"] == pytest.approx(info["max_velocity"], rel=1e-12, abs=1e-300)
    assert res["max_omega"] == pytest.approx(info["max_omega"], rel=1e-12, abs=1e-300)
    force, torque, mine = outside_forces(sim)
    free = ~sim.fixed
    fscale = sim.mass[free].mean() * sim.params["gravity"]
    # Contact table: same pairs, same forces (both from the current state).
    c = sim.contact_arrays()
    assert np.array_equal(c["i"], mine["i"]) and np.array_equal(c["j"], mine["j"])
    scale = np.abs(c["fz"]).max()
    for k in ("fx", "fz", "ft"):
        np.testing.assert_allclose(c[k], mine[k], rtol=0, atol=1e-12 * scale)
    # The floor carries the weight, to N tol_F <m>g at most.
    floor = -sim.net_forces()[sim.fixed, 1].sum()
    weight = sim.mass[free].sum() * sim.params["gravity"]
    assert abs(floor - weight) < free.sum() * tol_f * fscale


def test_the_hold_rule_from_outside():
    """Converged after S steps means: checks every 10 steps, the last three (at S − 20,
    S − 10 and S) pass, the one before (S − 30) fails — otherwise the relaxation would
    have stopped 10 steps earlier; with ``hold=1`` it stops at the first passing
    check. The trace of every check shows both; replaying the same relaxation with
    ``max_steps`` = S − 30 ... S stops at exactly those states (the run is
    deterministic, and reports the residuals the trace holds), and the converged one
    passes when recomputed from outside. (The checks before S are not compared with an
    outside recomputation: the engine's residual sees the dashpots at the step's
    half-step velocities, the outside one at the final velocities, which may differ
    by more than the tolerance while the disks still move at about 1e−5.)"""
    tol_f, tol_v = 1e-4, 1e-5
    start = pile(seed=5)
    info = start.copy().relax(tol_f, tol_v, trace=True)
    assert info["converged"]
    s, trace = info["steps"], info["trace"]
    keys = ("max_force", "max_torque", "max_velocity", "max_omega")
    row = {int(step): i for i, step in enumerate(trace["step"])}
    ok = {step: passes({k: trace[k][i] for k in keys}, tol_f, tol_v) for step, i in row.items()}
    assert s % 10 == 0 and s >= 40 and max(row) == s
    assert [ok[s - k] for k in (30, 20, 10, 0)] == [False, True, True, True]
    assert not any(ok[t] and ok[t + 10] and ok[t + 20] for t in row if t + 20 < s)
    for k in (30, 20, 10, 0):
        sim = start.copy()
        r = sim.relax(tol_f, tol_v, max_steps=s - k)
        assert r["steps"] == s - k
        assert r["converged"] == (k == 0), (k, r)
        assert all(r[key] == trace[key][row[s - k]] for key in keys), (k, r)
    assert passes(outside_residuals(sim), tol_f, tol_v)
    # hold = 1 stops at the first passing check (its trajectory is the same up to
    # there): one rule, seen from both ends.
    one = start.copy().relax(tol_f, tol_v, hold=1)
    first = min(t for t in row if ok[t])
    assert one["converged"] and one["steps"] == first <= s - 20, (one, first, s)


def test_a_prepared_sample_is_static_when_recomputed_from_outside():
    """The same check on a sample from the paper's preparation (deposition, then
    FIRE), at its own tolerances."""
    sim = granrs.prepare_sample(seed=1, n_bulk=150, n_floor=16, progress=False)
    rep = sim.metadata["sample"]
    tol_f = rep.get("tol_force", 1e-4)
    tol_v = rep.get("tol_velocity", 1e-5)
    assert passes(outside_residuals(sim), tol_f, tol_v), outside_residuals(sim)
