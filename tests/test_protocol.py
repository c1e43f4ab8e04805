"""The paper's samples (floor, deposition, loads) at a small scale: floor, deposition,
relaxation, loads and their response at the floor.

The loaded tests use a 300-disk pile on 20 floor disks (about 21 <d> wide and
15 <d> high). Tolerances on linearity, superposition and reversibility are stated
on the *integrated* response ``C(x) = sum_{x_i < x} dfz_i`` (the share of the load
carried left of x, the quantity every coarse graining inherits), as a fraction of
the load, at about three times what this sample measures: a frictional packing
relaxed with FIRE is path dependent, so these are physics with a small,
measured irreversibility, not identities; they are judged by the median over ten
samples (see `reversibility`). Medians measured over seeds 0-19: linearity F0 = 2
vs 1: 0.011; superposition: 0.005; slow removal: 0.015.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

import granrs
from granrs import protocol as P


# ----- the floor ------------------------------------------------------------------------------


def _periodic_gaps(x, r, width):
    order = np.argsort(x)
    x, r = x[order], r[order]
    nxt = np.roll(np.arange(len(x)), -1)
    dist = (x[nxt] - x) % width
    return dist - r - r[nxt]


def test_floor_of_the_paper():
    f = P.make_floor(160, rng=0)
    r_min = 0.5
    assert len(f.x) == len(f.radius) == 160
    assert np.all((f.radius > 1.2 * r_min) & (f.radius < 1.0))
    gaps = _periodic_gaps(f.x, f.radius, f.width)
    np.testing.assert_allclose(np.sort(gaps), np.sort(f.gaps), atol=1e-12)
    assert gaps.min() > 0                          # non-touching, across the periodic seam too
    assert gaps.max() < 2 * r_min                  # no bulk disk (r >= r_min) falls through
    assert gaps.max() <= 0.05 * r_min + 1e-12      # the floor's gaps: a few percent of R_min
    assert f.width == pytest.approx(np.sum(2 * f.radius + f.gaps), rel=1e-14)
    assert np.all((f.x >= 0) & (f.x < f.width))
    assert 170 < f.width / 1.5 < 175               # width in <d> = 1.5 R_max
    # Any pair, not only neighbours: the closest approach is a neighbour gap.
    dx = f.x[:, None] - f.x[None, :]
    dx -= f.width * np.round(dx / f.width)
    sep = np.abs(dx) - f.radius[:, None] - f.radius[None, :]
    np.fill_diagonal(sep, np.inf)
    assert sep.min() == pytest.approx(gaps.min(), abs=1e-12)


@pytest.mark.parametrize("kw, word", [
    ({"floor_gap": (0.0, 0.05)}, "floor_gap"),
    ({"floor_gap": (0.5, 2.5)}, "floor_gap"),
    ({"n_floor": 1}, "n_floor"),
    ({"r_min": 2.0}, "r_min"),
])
def test_floor_rejects_bad_values(kw, word):
    args = {"n_floor": 10, **kw}
    with pytest.raises(ValueError, match=word):
        P.make_floor(args.pop("n_floor"), **args)


# ----- deposition and the unloaded sample ----------------------------------------------------


@pytest.fixture(scope="module")
def sample() -> granrs.Simulation:
    return granrs.prepare_sample(seed=0, n_bulk=300, n_floor=20, progress=False)


def test_prepare_sample_signature_is_the_api():
    sig = inspect.signature(granrs.prepare_sample)
    names = list(sig.parameters)
    assert names[:3] == ["seed", "n_bulk", "n_floor"]
    assert [sig.parameters[n].default for n in names[:3]] == [0, 3600, 160]
    for kw in ("kn", "kt", "mu", "damping_ratio", "r_min", "r_max"):
        assert sig.parameters[kw].kind is inspect.Parameter.KEYWORD_ONLY


def test_deposition_puts_every_grain_in_and_relaxes(sample):
    rep = sample.metadata["sample"]
    free = ~sample.fixed
    assert free.sum() == 300 and sample.fixed.sum() == 20
    assert np.all(sample.fixed[:20])                 # the floor comes first
    # Static: the relaxation converged with the default tolerances.
    assert rep["converged"]
    assert rep["max_force"] < 1e-4 and rep["max_velocity"] < 1e-5
    assert np.abs(sample.net_forces()[free]).max() < 1e-4 * np.mean(sample.mass[free])
    # Nothing below the floor, nothing above where it could have been dropped from.
    r = sample.radius
    assert np.all(sample.positions[free, 1] - r[free] > -np.max(r[~free]))
    assert np.all(sample.positions[free, 1] > 0)
    np.testing.assert_array_equal(sample.positions[~free, 1], 0.0)
    # No overlap above a small fraction of R_min: the weight of ~15 layers over kn gives ~1e-2.
    c = sample.contact_arrays()
    assert np.max(c["overlap"]) < 0.02 * 0.5
    assert rep["max_overlap_rel"] < 0.02
    # The floor carries the whole weight (static balance, to the residuals).
    weight = sample.mass[free].sum()
    _, fz = granrs.protocol.floor_fz(sample)
    assert abs(-fz.sum() - weight) < 300 * 1e-4
    assert rep["floor_load_over_weight"] == pytest.approx(-fz.sum() / weight)


def test_units_and_defaults_of_the_paper(sample):
    free = ~sample.fixed
    p = sample.params
    assert p["kn"] == 1.5e4 and p["kt"] == 0.75e4 and p["mu"] == 0.5 and p["damping_ratio"] == 1.0
    assert np.all((sample.radius[free] >= 0.5) & (sample.radius[free] <= 1.0))
    # <m> = 1 in expectation: the sample mean of 300 masses within 4 standard errors.
    m = sample.mass[free]
    assert abs(m.mean() - 1.0) < 4 * m.std() / math.sqrt(len(m))
    assert sample.dt == pytest.approx(sample.contact_time / 50, rel=1e-15)


def test_sample_report(sample):
    rep = sample.metadata["sample"]
    d = rep["mean_diameter"]
    assert rep["width"] == sample.width and rep["width_d"] == pytest.approx(sample.width / d)
    # 300 grains of mean area pi <R^2> (= <m>/rho) fill width * h * phi.
    area = np.sum(np.pi * sample.radius[~sample.fixed] ** 2)
    h_est = area / (sample.width * rep["packing_fraction"])
    assert rep["height"] == pytest.approx(h_est, rel=0.1)
    assert 0.75 < rep["packing_fraction"] < 0.86          # random frictional disk packings
    assert 3.0 <= rep["coordination"] < 4.0                # between frictional and frictionless isostaticity
    assert rep["n_rattlers"] >= 0 and rep["n_sliding"] >= 0
    assert rep["wall_s"] > 0 and rep["deposition_steps"] > 0 and rep["layers"] >= 10
    text = granrs.format_report(rep)
    assert "packing fraction" in text and "coordination" in text and "residuals" in text
    # The report is saved with the sample.
    assert json_round_trip(rep) == rep


def json_round_trip(d):
    import json

    return json.loads(json.dumps(d))


def test_same_seed_same_sample_and_progress_bar(capsys):
    kw = {"n_bulk": 40, "n_floor": 8}
    a = granrs.prepare_sample(seed=5, progress=True, **kw)
    b = granrs.prepare_sample(seed=5, progress=False, **kw)
    c = granrs.prepare_sample(seed=6, progress=False, **kw)
    assert a.positions.tobytes() == b.positions.tobytes()
    assert a.radius.tobytes() == b.radius.tobytes()
    assert not np.array_equal(a.radius, c.radius)
    assert "deposit" in capsys.readouterr().err          # the tqdm bar


@pytest.mark.parametrize("kw, word", [
    ({"n_bulk": 0}, "n_bulk"),
    ({"n_floor": 1}, "n_floor"),
    ({"gravity": 0.0}, "gravity"),
    ({"deposit_dt_factor": 50.0}, "deposit_dt_factor"),
    ({"clear_fraction": 0.0}, "clear_fraction"),
    ({"seed": -1}, r"seed = -1: expected an integer >= 0"),
    ({"seed": 1.5}, r"seed = 1\.5: expected an integer >= 0"),
])
def test_prepare_sample_rejects_bad_values(kw, word):
    with pytest.raises(ValueError, match=word):
        granrs.prepare_sample(**{"n_bulk": 10, "n_floor": 8, "progress": False, **kw})


# ----- loads -----------------------------------------------------------------------------------


def _cum(d):
    return np.cumsum(d)


def test_top_disk_and_top_layer(sample):
    x = 0.3 * sample.width
    k = granrs.top_disk(sample, x)
    pos, r = sample.positions, sample.radius
    dx = (pos[:, 0] - x + sample.width / 2) % sample.width - sample.width / 2
    crossing = np.flatnonzero(~sample.fixed & (np.abs(dx) < r))
    top = pos[crossing, 1] + np.sqrt(r[crossing] ** 2 - dx[crossing] ** 2)
    assert k == crossing[np.argmax(top)]
    ids = granrs.top_layer(sample)
    d = sample.metadata["sample"]["mean_diameter"]
    z_min = min(20.5 * d, sample.metadata["sample"]["height"] - 0.7 * d)
    assert set(ids) == set(np.flatnonzero(~sample.fixed & (pos[:, 1] >= z_min)))
    assert 10 <= len(ids) <= 60                                   # about one layer of a 21 <d> wide pile
    with pytest.raises(ValueError, match="z_min"):
        granrs.top_layer(sample, z_min=1e6)
    with pytest.raises(ValueError, match="z_min = nan: must be a finite height"):
        granrs.top_layer(sample, z_min=float("nan"))
    with pytest.raises(ValueError, match="x"):
        granrs.top_disk(sample, float("nan"))


def test_point_load_applies_what_was_asked(sample):
    r = granrs.point_load(sample, 0.5 * sample.width, F0=7.0)
    assert r.relax["converged"]
    np.testing.assert_array_equal(r.applied, [0.0, -7.0])
    ext = r.sim.external_forces()
    assert np.count_nonzero(np.any(ext != 0, axis=1)) == 1 and ext[r.meta["disk"], 1] == -7.0
    # The sample itself is untouched (each load starts from a copy).
    assert not np.any(sample.external_forces())
    # The floor carries the extra load: the bound is the static residuals, N * tol_F <m>g per state.
    assert abs(-r.dfz.sum() - 7.0) < 2 * 300 * 1e-4
    assert r.ramp_time == pytest.approx(5 * math.sqrt(sample.metadata["sample"]["mean_diameter"]))
    assert r.steps < 60_000



def test_a_load_passes_sleeping_on_to_its_relaxation(sample):
    """``sleep`` reaches the load's relaxation: disks fall asleep (the counters say so
    and the free disks integrated fall below steps x free disks), the relaxed state still
    meets the criterion, and the floor still carries the load (the same bound as above).
    Off, the default, nothing sleeps."""
    plain = granrs.point_load(sample, 0.5 * sample.width, F0=7.0)
    r = granrs.point_load(sample, 0.5 * sample.width, F0=7.0, sleep=True)
    n_free = int((~sample.fixed).sum())
    assert plain.relax.get("sleeps", 0) == 0 and plain.disk_steps == plain.steps * n_free
    assert r.relax["converged"] and r.relax["sleeps"] > 0 and r.disk_steps < r.steps * n_free
    assert abs(-r.dfz.sum() - 7.0) < 2 * 300 * 1e-4

@pytest.mark.parametrize("angle", [90.0, 45.0])
def test_uniform_load_applies_what_was_asked(sample, angle):
    r = granrs.uniform_load(sample, F0=7.0, angle=angle)
    n_t = r.meta["n_t"]
    assert n_t == len(granrs.top_layer(sample)) == len(r.ids)
    a = math.radians(angle)
    np.testing.assert_allclose(r.applied, [7.0 * math.cos(a), -7.0 * math.sin(a)], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(r.force, np.tile([7.0 / n_t * math.cos(a), -7.0 / n_t * math.sin(a)], (n_t, 1)))
    assert abs(-r.dfz.sum() - 7.0 * math.sin(a)) < 2 * 300 * 1e-4
    # The horizontal part of the oblique load goes to the floor too.
    c0, c1 = sample.contact_arrays(), r.sim.contact_arrays()

    def fx_on_floor(sim, c):
        f = sim.fixed
        return np.sum(np.where(f[c["i"]], c["fx"], 0.0)) - np.sum(np.where(f[c["j"]], c["fx"], 0.0))

    # (the floor is pushed along +x as the load pushes, and down: dfz < 0)
    assert abs(fx_on_floor(r.sim, c1) - fx_on_floor(sample, c0) - 7.0 * math.cos(a)) < 2 * 300 * 1e-4


# Linearity, superposition and slow removal are measured on several samples and
# judged by their median: on one 300-disk sample a 1-2 <m>g point load rearranges
# some contacts in about one sample in five (measured over seeds 0-19: the
# integrated linearity error is about 0.01 of the load without a rearrangement,
# up to 0.055 with one; slow removal leaves 0.015 behind, up to 0.48), so a single
# sample tests which way its last bits fell, not the physics. A regression (a
# wrong load, a wrong floor force) moves every sample, and the median with it. Each
# tolerance is exceeded by 2-3 of those 20 samples, so the median of ten fails
# only if about half of them rearrange (under 1% for a change of the last bits).
REVERSIBILITY_SEEDS = range(10)


@pytest.fixture(scope="module")
def reversibility(sample) -> dict[str, np.ndarray]:
    rows = []
    for seed in REVERSIBILITY_SEEDS:
        s = sample if seed == 0 else granrs.prepare_sample(seed=seed, n_bulk=300, n_floor=20, progress=False)
        w = s.width
        full = granrs.point_load(s, 0.5 * w, F0=2.0)
        half = granrs.point_load(s, 0.5 * w, F0=1.0)
        assert full.meta["disk"] == half.meta["disk"]
        a = granrs.point_load(s, 0.25 * w, F0=1.0)
        b = granrs.point_load(s, 0.75 * w, F0=1.0)
        both = granrs.apply_load(s, [a.meta["disk"], b.meta["disk"]], 0.0, -1.0)
        info = granrs.remove_load(full.sim)
        assert info["converged"] and info["ramp_steps"] > 10_000
        assert not np.any(full.sim.external_forces())
        _, fz = granrs.protocol.floor_fz(full.sim)
        back = fz - full.fz_unloaded
        rows.append(dict(
            linearity=np.abs(_cum(full.dfz) - 2 * _cum(half.dfz)).max() / 2.0,
            linearity_corr=np.corrcoef(full.dfz, half.dfz)[0, 1],
            superposition=np.abs(_cum(both.dfz) - _cum(a.dfz + b.dfz)).max() / 2.0,
            superposition_corr=np.corrcoef(both.dfz, a.dfz + b.dfz)[0, 1],
            removal=np.abs(_cum(back)).max() / 2.0,
            removal_peak=np.abs(back).max() / np.abs(full.dfz).max(),
        ))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def test_response_is_linear_in_the_load(reversibility):
    # F0 = 2 against 2 x (F0 = 1) on the same disk: the integrated profiles agree to
    # a few percent of the load and the profiles in shape.
    assert np.median(reversibility["linearity"]) < 0.04, reversibility["linearity"]
    assert np.median(reversibility["linearity_corr"]) > 0.98, reversibility["linearity_corr"]


def test_two_loads_superpose(reversibility):
    assert np.median(reversibility["superposition"]) < 0.02, reversibility["superposition"]
    assert np.median(reversibility["superposition_corr"]) > 0.99, reversibility["superposition_corr"]


def test_slow_removal_returns_to_the_unloaded_floor(reversibility):
    assert np.median(reversibility["removal"]) < 0.06, reversibility["removal"]
    assert np.median(reversibility["removal_peak"]) < 0.3, reversibility["removal_peak"]


def test_load_rejects_bad_values(sample):
    with pytest.raises(ValueError, match="ramp_time"):
        granrs.point_load(sample, 1.0, ramp_time=-1.0)
    with pytest.raises(ValueError, match="fixed"):
        granrs.apply_load(sample, [0], 0.0, -1.0)          # disk 0 is a floor disk
    top = granrs.top_layer(sample)[:2]
    with pytest.raises(ValueError, match=r"fx: 3 values \(shape \(3,\)\) for 2 ids: expected a scalar or one value per id"):
        granrs.apply_load(sample, top, [0.0, 0.0, 0.0], -1.0)
    with pytest.raises(ValueError, match=r"fz: 3 values .* for 2 ids"):
        granrs.LinearSolver(sample).load(top, 0.0, [1.0, 2.0, 3.0])
    # A non-finite force or angle is refused by name, not passed on as NaN forces.
    with pytest.raises(ValueError, match="F0 = nan: must be a finite force"):
        granrs.point_load(sample, 1.0, F0=float("nan"))
    with pytest.raises(ValueError, match="F0 = inf: must be a finite force"):
        granrs.uniform_load(sample, F0=float("inf"))
    with pytest.raises(ValueError, match="angle = nan: must be a finite angle in degrees"):
        granrs.uniform_load(sample, F0=1.0, angle=float("nan"))
    with pytest.raises(ValueError, match="angle = nan"):
        granrs.LinearSolver(sample).uniform_load(1.0, angle=float("nan"))
