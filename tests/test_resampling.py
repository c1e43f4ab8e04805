"""The hierarchical errors: variance components recovered from ensembles with known
components, the bootstrap's 95 % intervals covering the truth at their rate, and the
exact properties of the resampling."""

import math

import numpy as np
import pytest

from granrs.analysis import ensemble_from_table
from granrs.analysis.findings import FindingsSpec, findings
from granrs.analysis.fits import convolution_check, fit_gaussian, fluctuation_exponent
from granrs.analysis.resampling import (
    bootstrap_components,
    expanded_levels,
    hierarchical_bootstrap,
    resample_indices,
    variance_components,
)
from granrs.synthetic import mean_response, noise_amplitude, synthetic_ensemble

X = np.arange(-40.0, 41.0, 2.0)
W = np.array([1.0, 4.0])
NOISE = dict(noise=0.6, exponent=-2 / 3, decay_length=20.0)


def _ensemble(S, L, share, seed):
    t = synthetic_ensemble(S, L, x=X, w=W, sample_share=share, seed=seed, **NOISE)
    return ensemble_from_table(t, order="sample")


def test_variance_components_of_a_hand_made_table():
    # two samples of two loads: means 1 and 5, within deviations +-1
    y = np.array([0.0, 2.0, 4.0, 6.0])
    g = np.array([0, 0, 1, 1])
    vc = variance_components(y, g)
    # MSW = (1+1+1+1)/(4-2) = 2; MSB = 2*((1-3)^2 + (5-3)^2)/1 = 16; sigma_b^2 = (16-2)/2 = 7
    assert vc.within == pytest.approx(math.sqrt(2.0), rel=1e-15)
    assert vc.between == pytest.approx(math.sqrt(7.0), rel=1e-15)
    assert vc.stderr == pytest.approx(math.sqrt(7 / 2 + 2 / 4), rel=1e-15)
    # equals the exact standard error of the mean over samples (ddof=1): sd(1, 5)/sqrt(2) = 2
    assert vc.stderr == pytest.approx(2.0, rel=1e-15)


@pytest.mark.parametrize("bad, match", [(([1.0, np.nan], [0, 1]), "finite"), (([1.0, 2.0], [0, 1]), ">= 2 samples"),
                                        (([1.0, 2.0, 3.0], [0, 1]), "one shape")])
def test_variance_components_refuses(bad, match):
    with pytest.raises(ValueError, match=match):
        variance_components(*bad)


@pytest.mark.parametrize("share", [0.2, 0.7])
def test_both_components_are_recovered_from_an_ensemble_with_known_ones(share):
    # 300 samples x 5 loads: the method-of-moments estimates have relative standard
    # errors of about 5 % (between) and 2 % (within) on the standard deviations;
    # tolerances are three of those.
    S, L = 300, 5
    ens = _ensemble(S, L, share, seed=11)
    m = mean_response(X, W, 170.0, 17.5)
    a = noise_amplitude(X, W, m, **NOISE)
    ix = int(np.argmin(np.abs(X)))
    y = ens.values[:, 0, ix]
    vc = variance_components(y, ens.sample)
    assert vc.between == pytest.approx(math.sqrt(share) * a[0, ix], rel=0.15)
    assert vc.within == pytest.approx(math.sqrt(1 - share) * a[0, ix], rel=0.08)
    # the bootstrap's own split (any statistic) agrees with the ANOVA for a mean
    comp = bootstrap_components(ens.sample, lambda i: y[i].mean(), n_boot=400, seed=3)["value"]
    assert comp.within == pytest.approx(vc.within, rel=0.1)
    assert comp.between == pytest.approx(vc.between, rel=0.2)
    # and the hierarchical error of the mean is the one the components imply
    est = hierarchical_bootstrap(ens.sample, lambda i: y[i].mean(), n_boot=400, seed=4)["value"]
    assert est.stderr == pytest.approx(vc.stderr, rel=0.12)
    # loads of a sample are not independent: the design effect sqrt(1 + (L - 1) share)
    assert est.stderr / vc.naive_stderr == pytest.approx(math.sqrt(1 + (L - 1) * share), rel=0.12)


def test_95_percent_intervals_cover_the_truth_in_90_to_99_percent_of_200_ensembles():
    # The paper's shape (10 samples x 11 loads), a third of the noise shared by a
    # sample's loads; quantities with known true values: the mean response at
    # x = 0 (w = 1), the tail mean beyond |x| = 20 (w = 4), and a nonlinear one, the
    # rms width of the mean profile over |x| <= 30.
    S, L, share, n_ens = 10, 11, 0.3, 200
    m = mean_response(X, W, 170.0, 17.5)
    ix = int(np.argmin(np.abs(X)))
    far = np.abs(X) >= 20
    core = np.abs(X) <= 30

    def rms(profile):
        return math.sqrt(np.sum(X[core] ** 2 * profile[core]) / np.sum(profile[core]))

    truth = {"center": m[0, ix], "tail": m[1, far].mean(), "rms": rms(m[0])}
    hits = dict.fromkeys(truth, 0)
    for e in range(n_ens):
        v = _ensemble(S, L, share, seed=1000 + e).values

        def stat(idx, v=v):
            mm = v[idx].mean(axis=0)
            return {"center": mm[0, ix], "tail": mm[1, far].mean(), "rms": rms(mm[0])}

        est = hierarchical_bootstrap(np.repeat(np.arange(S), L), stat, n_boot=300, seed=e)
        for k, t in truth.items():
            lo, hi = est[k].ci95
            hits[k] += lo <= t <= hi
    cover = {k: h / n_ens for k, h in hits.items()}
    assert all(0.90 <= c <= 0.99 for c in cover.values()), cover


def test_the_same_seed_gives_the_same_errors_and_another_seed_others():
    ens = ensemble_from_table(synthetic_ensemble(4, 3, w=np.geomspace(0.1, 10, 12), sample_share=0.3, seed=5))
    spec = FindingsSpec.for_ensemble(ens, x_plateau=(0, 10), tail_from=(20.0,))
    a = findings(ens, spec, n_boot=40, seed=1, n_boot_components=20)
    b = findings(ens, spec, n_boot=40, seed=1, n_boot_components=20)
    c = findings(ens, spec, n_boot=40, seed=2, n_boot_components=20)
    assert {k: e.to_dict() for k, e in a.items()} == {k: e.to_dict() for k, e in b.items()}
    assert all(math.isfinite(e.stderr) for e in a.values()), a
    assert a["W_d"].stderr != c["W_d"].stderr
    assert a["W_d"].components is not None and a["exponent_0.1_10"].components is None


def test_findings_values_are_the_analysis_of_the_whole_ensemble():
    ens = ensemble_from_table(synthetic_ensemble(n_samples=3, n_loads=4, seed=2, sample_share=0.5))
    spec = FindingsSpec.for_ensemble(ens)
    v = spec.values(ens)
    assert v["W_d"] == fit_gaussian(ens.x, ens.mean()[int(np.argmin(abs(ens.w - 1)))]).W
    iw_conv = np.unique([int(np.argmin(abs(ens.w - c))) for c in spec.w_conv])
    assert v["W0_d"] == convolution_check(ens.x, ens.w[iw_conv], ens.mean()[iw_conv]).W0
    assert v["exponent_1_10"] == pytest.approx(fluctuation_exponent(ens, w_min=1, w_max=10).exponent, rel=1e-12)
    iw = int(np.argmin(abs(ens.w - 4)))
    assert v["tail_mean_40"] == pytest.approx(ens.mean()[iw][np.abs(ens.x) >= 40].mean(), rel=1e-12)
    assert v["tail_min"] == ens.mean()[iw].min()
    # the box (170 <d>) reaches 60 <d> and the plateau table's 40 <d>
    assert {"tail_mean_60", "delta_w_d@40"} <= set(v)


def test_a_replicate_is_the_same_alone_or_in_a_batch():
    """The bootstraps compute replicates many at a time (`FindingsStatistic.batch`,
    vectorised fits and plateau searches); each replicate's findings must be bit for
    bit those of the replicate computed alone, whatever else is in its batch, and the
    bootstrap must give the errors a loop over single replicates gives."""
    ens = ensemble_from_table(synthetic_ensemble(5, 3, w=np.geomspace(0.1, 12, 30), sample_share=0.3, seed=8))
    spec = FindingsSpec.for_ensemble(ens, x_plateau=(0, 10, 20), tail_from=(20.0, 40.0))
    f = spec.statistic(ens)
    reps = resample_indices(ens.sample, 23, seed=4, loads="resample") + [np.arange(ens.n_e)]
    batch = f.batch(reps)
    for b in (0, 7, 23):
        one = f(reps[b])
        assert set(one) == set(batch) == set(spec.names())
        for k, v in one.items():
            assert np.array_equal(v, batch[k][b], equal_nan=True), (k, b)
    assert f.batch(reps[3:9])["W_d"].tolist() == batch["W_d"][3:9].tolist()

    def one_at_a_time(idx):
        return f(idx)

    a = hierarchical_bootstrap(ens.sample, f, n_boot=150, seed=2)
    b = hierarchical_bootstrap(ens.sample, one_at_a_time, n_boot=150, seed=2)
    assert {k: e.to_dict() for k, e in a.items()} == {k: e.to_dict() for k, e in b.items()}


def test_continuous_findings_move_by_less_than_a_grid_step():
    """With ``continuous=True`` the tail minimum's position is the vertex of the
    parabola through the grid minimum and its neighbours (exact for a parabola), and a
    small change of the data moves a plateau width by less than one grid step, where
    the grid findings jump by a whole step or not at all."""
    from granrs.analysis.findings import _vertex_abs_x

    x = np.arange(-10.0, 11.0)
    f = np.stack([(x - 3.3) ** 2, (x + 6.75) ** 2 + 1, np.abs(x)])
    k = np.argmin(f, axis=1)
    got = _vertex_abs_x(x, f, k)
    assert got[0] == pytest.approx(3.3, abs=1e-12) and got[1] == pytest.approx(6.75, abs=1e-12)
    assert got[2] == 0.0  # |x| is not a parabola but its vertex is on the grid point
    ens = ensemble_from_table(synthetic_ensemble(4, 3, w=np.geomspace(0.1, 12, 30), sample_share=0.3, seed=8))
    cont = FindingsSpec.for_ensemble(ens, x_plateau=(0, 10), continuous=True)
    grid = FindingsSpec.for_ensemble(ens, x_plateau=(0, 10))
    a, b = cont.values(ens), grid.values(ens)
    bumped = ens.subset(np.arange(ens.n_e))
    bumped.values[:] = ens.values * (1 + 1e-4 * np.linspace(0, 1, ens.w.size))[None, :, None]
    a2, b2 = cont.values(bumped), grid.values(bumped)
    steps = np.diff(ens.w)
    for name in ("delta_w_d@0", "delta_w_d@10"):
        assert 0 < abs(a2[name] - a[name]) < steps.min(), (name, a[name], a2[name])
        assert b2[name] == b[name]   # the grid finding does not see so small a change
    assert {k: v for k, v in a.items() if not k.startswith(("delta_w", "tail_min_x"))} == \
        {k: v for k, v in b.items() if not k.startswith(("delta_w", "tail_min_x"))}


def test_resampling_draws_whole_samples():
    g = np.repeat([7, 8, 9], [2, 3, 4])          # unequal samples, labels not from 0
    members = [set(np.flatnonzero(g == s)) for s in (7, 8, 9)]
    for idx in resample_indices(g, 50, seed=0, loads="keep"):
        # the replicate is a union of whole samples, each in its own order
        seen = [m for m in members if set(idx) & m]
        assert all(set(idx) & m == m for m in seen)
        assert sorted(np.bincount(g[idx], minlength=10)[[7, 8, 9]] % np.array([2, 3, 4])) == [0, 0, 0]
    for idx in resample_indices(g, 50, seed=0, loads="only"):
        assert np.array_equal(np.bincount(g[idx], minlength=10)[[7, 8, 9]], [2, 3, 4])
    a = resample_indices(g, 5, seed=3, loads="resample")
    assert all(np.array_equal(x, y) for x, y in zip(a, resample_indices(g, 5, seed=3, loads="resample")))


def test_expanded_percentile_levels():
    lo, hi = expanded_levels(10)
    assert lo == pytest.approx(0.0086, abs=2e-4) and hi == pytest.approx(1 - lo, rel=1e-12)
    # many samples: the ordinary 2.5 % and 97.5 %
    assert expanded_levels(10_000)[0] == pytest.approx(0.025, abs=2e-4)
    with pytest.raises(ValueError, match="n_samples = 1"):
        expanded_levels(1)


def test_a_bootstrap_needs_two_samples_and_a_known_scheme():
    with pytest.raises(ValueError, match=">= 2 samples"):
        hierarchical_bootstrap(np.zeros(5, int), lambda i: 1.0, n_boot=10)
    with pytest.raises(ValueError, match="loads = 'all'"):
        hierarchical_bootstrap(np.arange(4) // 2, lambda i: 1.0, n_boot=10, loads="all")
    with pytest.raises(ValueError, match="n_boot = 1"):
        resample_indices(np.arange(4) // 2, 1)


def test_sub_ensembles_double_in_samples_up_to_the_whole():
    from granrs.analysis.findings import findings_vs_samples, sample_counts

    assert sample_counts(10) == [3, 6, 10] and sample_counts(6) == [3, 6] and sample_counts(2) == [2]
    assert sample_counts(100) == [3, 6, 12, 24, 48, 100] and sample_counts(30) == [3, 6, 12, 24, 30]
    ens = _ensemble(3, 2, 0.3, seed=8)
    with pytest.raises(ValueError, match=r"counts \[4\]"):
        findings_vs_samples(ens, counts=[2, 4])
