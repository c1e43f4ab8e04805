"""The sample report's counts against an independent recount: rattlers by a k-core
peeling of a brute-force contact graph, sliding contacts from the contact law applied
to the state (see `test_statics.outside_forces`), and its other figures from their
definitions."""

import numpy as np
import pytest

import granrs
from test_statics import outside_forces


def brute_contacts(sim):
    """Touching pairs (i < j, not both fixed) by brute force with the minimum image."""
    pos, rad, fixed, w = sim.positions, sim.radius, sim.fixed, sim.width
    i, j = np.triu_indices(len(rad), 1)
    d = pos[i] - pos[j]
    d[:, 0] -= w * np.round(d[:, 0] / w)
    touch = (np.hypot(d[:, 0], d[:, 1]) < rad[i] + rad[j]) & ~(fixed[i] & fixed[j])
    return list(zip(i[touch].tolist(), j[touch].tolist()))


def peel_rattlers(sim, pairs):
    """Free disks outside the 2-core of the contact graph (fixed disks never peel):
    repeatedly remove a free disk with fewer than two remaining contacts, one at a
    time from a queue."""
    nbr = {k: set() for k in range(sim.n_disks)}
    for a, b in pairs:
        nbr[a].add(b)
        nbr[b].add(a)
    gone = set()
    queue = [k for k in nbr if not sim.fixed[k] and len(nbr[k]) < 2]
    while queue:
        k = queue.pop()
        if k in gone:
            continue
        gone.add(k)
        for m in nbr[k]:
            nbr[m].discard(k)
            if not sim.fixed[m] and m not in gone and len(nbr[m]) < 2:
                queue.append(m)
        nbr[k].clear()
    return gone


@pytest.fixture(scope="module")
def sample():
    return granrs.prepare_sample(seed=2, n_bulk=150, n_floor=16, progress=False)


def recount_sliding(sim):
    """Contacts whose spring sits at the Coulomb bound: |k_t ξ| >= μ |F_n| (F_n from the
    state), counted from the recomputed law."""
    p = sim.params
    _, _, c = outside_forces(sim)
    hist = sim.contact_arrays()
    mu_fixed = p["mu"] if p.get("mu_fixed") is None else p["mu_fixed"]
    mu = np.where(sim.fixed[c["i"]] | sim.fixed[c["j"]], mu_fixed, p["mu"])
    fn = np.abs(c["fn"])
    trial = p["kt"] * np.abs(hist["xi"])
    return int(np.sum((trial >= mu * fn * (1 - 1e-9)) & (mu * fn > 0)))


def test_counts_of_a_prepared_sample_match_a_recount(sample):
    rep = granrs.sample_report(sample)
    stored = sample.metadata["sample"]  # made by prepare_sample from the same state
    for k in ("n_contacts", "n_rattlers", "n_sliding", "coordination"):
        assert stored[k] == rep[k], k
    pairs = brute_contacts(sample)
    assert rep["n_contacts"] == len(pairs)
    assert rep["n_rattlers"] == len(peel_rattlers(sample, pairs))
    assert rep["n_sliding"] == recount_sliding(sample)
    # Under gravity a static disk needs two contacts: no rattlers in a relaxed sample.
    assert rep["n_rattlers"] == 0
    # Coordination: mean contacts of the free non-rattlers, floor contacts included.
    free = ~sample.fixed
    cnt = np.zeros(sample.n_disks, int)
    for a, b in pairs:
        cnt[a] += 1
        cnt[b] += 1
    assert rep["coordination"] == pytest.approx(cnt[free].mean(), rel=1e-12)
    # Each free residual is below 1e−4 <m>g and the weight is N <m>g: the floor carries
    # it to 1e−4 relative at worst.
    assert rep["floor_load_over_weight"] == pytest.approx(1.0, abs=1e-4)


def test_rattlers_are_peeled_iteratively_and_sliding_contacts_counted():
    """A relaxed pile with three disks added on top: a chain A–B–T (T a disk of the
    pile) and a lone disk C. C and A have fewer than two contacts; B has two (A and T)
    until A is peeled: 3 rattlers, of which a single pass would find 2. Then a shove
    makes contacts slide."""
    sim = granrs.prepare_sample(seed=4, n_bulk=60, n_floor=8, progress=False)
    free = np.flatnonzero(~sim.fixed)
    t = free[np.argmax(sim.positions[free, 1] + sim.radius[free])]
    xt, zt = sim.positions[t]
    rt = sim.radius[t]
    r = 0.5
    zb = zt + rt + r - 1e-3
    sim.add_disks([xt, xt, (xt + sim.width / 2) % sim.width], [zb, zb + 2 * r - 1e-3, zt + 20.0], r)
    pairs = brute_contacts(sim)
    mine = peel_rattlers(sim, pairs)
    rep = granrs.sample_report(sim)
    assert len(mine) == 3 and rep["n_rattlers"] == 3
    assert granrs.protocol.rattlers(sim).sum() == 3
    # Sliding: a sideways kick to every free disk, a few steps, then the recount.
    kicked = sim.copy()
    v = np.where(kicked.fixed[:, None], 0.0, [0.05, 0.0])
    kicked.set_velocities(v)
    kicked.run(40)
    rep = granrs.sample_report(kicked)
    n = recount_sliding(kicked)
    assert n > 0, "the kick should make contacts slide"
    assert rep["n_sliding"] == n
