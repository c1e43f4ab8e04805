"""Tests of the analysis (plateaus, derivatives, fits, fluctuations) on synthetic data with known answers.

Pure NumPy: nothing here needs the compiled coarse graining. Each tolerance is
justified next to it; statistical tests use fixed seeds and bounds of about
three standard errors (or the exact answer where one exists).
"""

import numpy as np
import polars as pl
import pytest

from granrs import analysis as an
from granrs import figures
from granrs import synthetic as syn

# ------------------------------------------------------------------ plateaus

W_GRID = np.arange(1, 41) * 0.25  # 0.25 ... 10 <d>


def flat_then_steep(lo, hi, level=1.0):
    """σ = level on [lo, hi], changing by 20% per 0.25 <d> step outside (never within ε=5%)."""
    s = np.full(W_GRID.size, level)
    below, above = W_GRID < lo, W_GRID > hi
    s[below] = level * 1.2 ** np.round((lo - W_GRID[below]) / 0.25)
    s[above] = level * 1.2 ** np.round((W_GRID[above] - hi) / 0.25)
    return s


def test_plateau_known_range_and_w0():
    p = an.plateau_width(W_GRID, flat_then_steep(1.5, 4.0))
    assert (float(p.w_lo), float(p.w_hi), float(p.delta_w)) == (1.5, 4.0, 2.5)
    assert float(p.w0) == 1.5  # ties go to the smallest w0
    assert not p.touches_lo and not p.touches_hi


def test_plateau_none():
    # σ = w^-1 on a grid with ratio 1.1 between neighbours: no two points within 5%
    w = 0.2 * 1.1 ** np.arange(30)
    p = an.plateau_width(w, 1 / w)
    assert float(p.delta_w) == 0.0
    assert float(p.w_lo) == float(p.w_hi) == float(p.w0)
    assert an.all_plateaus(w, 1 / w) == []


def test_plateau_several_picks_largest():
    s = flat_then_steep(0.5, 1.5, 1.0)
    s[W_GRID >= 2.5] = flat_then_steep(3.0, 7.0, 3.0)[W_GRID >= 2.5]
    p = an.plateau_width(W_GRID, s)
    assert (float(p.w_lo), float(p.w_hi)) == (3.0, 7.0)  # extends beyond w0_max = 5
    found = [(q["w_lo"], q["w_hi"]) for q in an.all_plateaus(W_GRID, s)]
    assert found == [(3.0, 7.0), (0.5, 1.5)]


def test_plateau_touching_ends():
    p = an.plateau_width(W_GRID, flat_then_steep(0.0, 3.0))
    assert p.touches_lo and float(p.w_lo) == W_GRID[0] and float(p.w_hi) == 3.0
    q = an.plateau_width(W_GRID, flat_then_steep(4.0, 20.0))
    assert q.touches_hi and float(q.w_hi) == W_GRID[-1] and float(q.w_lo) == 4.0
    assert float(q.w0) < 5.0


def test_plateau_w0_restricted_to_open_interval():
    # the only flat part lies above w0_max: every w0 < 5 gives a run of one point
    p = an.plateau_width(W_GRID, flat_then_steep(5.5, 9.0))
    assert float(p.delta_w) == 0.0 and float(p.w0) < 5.0
    p = an.plateau_width(W_GRID, flat_then_steep(5.5, 9.0), w0_max=6.0)
    assert float(p.delta_w) == 3.5


def test_plateau_vectorised_equals_columns():
    profiles = [flat_then_steep(1.5, 4.0), flat_then_steep(0.0, 3.0), 1 / W_GRID, flat_then_steep(2.0, 8.0, -2.0)]
    p = an.plateau_width(W_GRID, np.stack(profiles, axis=1))
    for k, s in enumerate(profiles):
        q = an.plateau_width(W_GRID, s)
        assert p.delta_w[k] == q.delta_w and p.w0[k] == q.w0 and p.w_lo[k] == q.w_lo


def _plateau_one_reference_at_a_time(w, s, eps, w0_max, refine):
    """The plateau search written as its definition reads: one w0 after another, the
    run around it, the first largest width kept (the implementation's reference)."""
    n_w, n_x = s.shape
    best = np.full(n_x, -np.inf)
    out = np.full((3, n_x), np.nan)
    for i0 in np.flatnonzero((w > 0) & (w < w0_max)):
        for j in range(n_x):
            ref = s[i0, j]
            if not (np.isfinite(ref) and ref != 0):
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = s[:, j] / ref
            ok = np.abs(ratio - 1.0) < eps
            ok[i0] = True
            lo = i0
            while lo > 0 and ok[lo - 1]:
                lo -= 1
            hi = i0
            while hi < n_w - 1 and ok[hi + 1]:
                hi += 1
            w_lo, w_hi = w[lo], w[hi]
            if refine and lo > 0:
                w_lo = an.plateau._crossing(w[lo], w[lo - 1], ratio[lo], ratio[lo - 1], eps)
            if refine and hi < n_w - 1:
                w_hi = an.plateau._crossing(w[hi], w[hi + 1], ratio[hi], ratio[hi + 1], eps)
            if w_hi - w_lo > best[j]:
                best[j] = w_hi - w_lo
                out[:, j] = (w[i0], w_lo, w_hi)
    return np.where(np.isfinite(best), best, np.nan), out


@pytest.mark.parametrize("refine", [False, True])
def test_plateau_all_references_at_once_same_bits(refine, monkeypatch):
    """All references are searched at once (in chunks of candidates); the result must
    be bit for bit the one-reference-at-a-time search, ties (flat profiles, where every
    w0 inside gives the same width) to the smallest w0, zeros and NaNs included —
    also when the chunks hold a single candidate."""
    rng = np.random.default_rng(3)
    w = np.round(np.concatenate([np.arange(0.1, 5.0, 0.1), np.arange(5.0, 20.01, 0.25)]), 10)
    n_x = 23
    # smooth decreasing profiles with noise at the 5 % scale, a few flat ones (ties),
    # a zero and a NaN in the candidates' range
    s = (1.0 + 0.6 * np.exp(-w[:, None] / rng.uniform(1, 8, n_x))) * (1 + 0.03 * rng.standard_normal((w.size, n_x)))
    s[:, 3] = 2.0
    s[10, 5] = 0.0
    s[20, 6] = np.nan
    s[:, 7] = np.nan
    want_dw, want = _plateau_one_reference_at_a_time(w, s, 0.05, 5.0, refine)
    for chunk in (an.plateau._CHUNK, 1):
        monkeypatch.setattr(an.plateau, "_CHUNK", chunk)
        p = an.plateau_width(w, s, eps=0.05, refine=refine)
        np.testing.assert_array_equal(p.delta_w, want_dw)
        np.testing.assert_array_equal(np.stack([p.w0, p.w_lo, p.w_hi]), want)
    assert np.isnan(p.delta_w[7]) and p.i0[7] == -1


def test_plateau_refine_finds_exact_crossing():
    # σ = 1 up to w = 3, then rises linearly by 0.1 per <d>: leaves 1 ± 5% at w = 3.5 exactly;
    # the grid (step 0.4) does not contain 3.5, linear interpolation of a linear segment is exact.
    w = 0.35 + 0.4 * np.arange(20)
    s = np.where(w <= 3.0, 1.0, 1.0 + 0.1 * (w - 3.0))
    # w0_max = 3 keeps the reference on the flat part (σ(w0) = 1); a w0 on the ramp
    # (σ = 1.015 at 3.15) would legitimately give a longer run.
    grid = an.plateau_width(w, s, w0_max=3.0)
    ref = an.plateau_width(w, s, w0_max=3.0, refine=True)
    assert float(grid.w_hi) == pytest.approx(3.15)  # last grid point inside
    assert float(ref.w_hi) == pytest.approx(3.5, abs=1e-12)
    assert float(ref.w_lo) == w[0]  # touching end stays at the grid end


def test_plateau_gaussian_curvature_relation():
    # σ(0, w) ∝ 1/√(W² + w²) (Gaussian response coarse grained): for small ε the plateau is
    # [0, 2W√ε] around w0 = W√(2ε) and (Δw)²|σ''|/(ε|σ|) = 8 (σ'' = -2σ/W² at w → 0).
    # Tolerance 5%: O(ε) corrections (ε = 0.5%) plus grid steps of 0.005 <d> on Δw ≈ 2.5 <d>.
    W, eps = 17.5, 0.005
    w = np.arange(1, 2001) * 0.005
    sigma = 1 / np.sqrt(W**2 + w**2)
    p = an.plateau_width(w, sigma, eps=eps)
    assert float(p.delta_w) == pytest.approx(2 * W * np.sqrt(eps), rel=0.05)
    assert float(p.w0) == pytest.approx(W * np.sqrt(2 * eps), rel=0.05)
    ratio = an.plateau_curvature_ratio(p.delta_w, -2 * sigma[0] / W**2, sigma[0], eps)
    assert float(ratio) == pytest.approx(8.0, rel=0.05)


@pytest.mark.parametrize(
    "args, match",
    [
        ((W_GRID, np.ones(40), 0.0), "eps"),
        ((W_GRID, np.ones(40), -0.1), "-0.1"),
        ((W_GRID[::-1], np.ones(40), 0.05), "increasing"),
        ((W_GRID, np.ones(39), 0.05), r"\(39,\)"),
        ((W_GRID + 10, np.ones(40), 0.05), "no sampled width"),
    ],
)
def test_plateau_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        an.plateau_width(*args)


def test_plateau_records_for_summary():
    p = an.plateau_width(W_GRID, np.stack([flat_then_steep(1.5, 4.0)] * 2, axis=1))
    rec = p.to_records([0.0, 5.0])
    assert rec[1] == {"x_d": 5.0, "delta_w_d": 2.5, "w0_d": 1.5, "w_lo_d": 1.5, "w_hi_d": 4.0}


# ------------------------------------------------------------------ table


def test_ensemble_from_table_roundtrip_and_order():
    t = syn.synthetic_ensemble(n_samples=3, n_loads=2, w=np.array([1.0, 2.0]), seed=3)
    e = an.ensemble_from_table(t)
    assert e.values.shape == (6, 2, 170)
    assert e.sample.tolist() == [0, 1, 2, 0, 1, 2] and e.load.tolist() == [0, 0, 0, 1, 1, 1]
    assert e.to_table().equals(t.sort(["sample", "load", "w", "x"]))
    es = an.ensemble_from_table(t, order="sample")
    assert es.sample.tolist() == [0, 0, 1, 1, 2, 2]
    np.testing.assert_allclose(es.mean(), e.mean(), rtol=0, atol=1e-14)


def test_ensemble_from_table_rejects_incomplete_grid():
    t = syn.synthetic_ensemble(n_samples=2, n_loads=1, w=np.array([1.0, 2.0]), seed=0)
    with pytest.raises(ValueError, match="complete grid"):
        an.ensemble_from_table(t.slice(1))
    with pytest.raises(ValueError, match="sigma_zz"):
        an.ensemble_from_table(t.drop("sigma_zz"))


# ------------------------------------------------------------------ Gaussian fit


def test_gaussian_fit_recovers_parameters_and_honest_errors():
    # iid noise of known size with absolute errors: W within 3 standard errors, and over
    # 300 noise draws the pulls (W_fit − W)/W_err have unit spread (±15%: the std of 300
    # normal pulls has a relative error of 1/√600 ≈ 4%).
    x = np.arange(-60.0, 61.0)
    A, W, noise = 8.0, 17.5, 0.2
    pulls = []
    for seed in range(300):
        y = an.gaussian(x, A, W) + noise * np.random.default_rng(seed).standard_normal(x.size)
        f = an.fit_gaussian(x, y, sigma_err=np.full(x.size, noise))
        pulls.append((f.W - W) / f.W_err)
        if seed == 0:
            assert abs(f.W - W) < 3 * f.W_err and abs(f.A - A) < 3 * f.A_err
    assert np.std(pulls) == pytest.approx(1.0, rel=0.15)
    assert abs(np.mean(pulls)) < 3 / np.sqrt(300)


def test_gaussian_fits_at_once_agree_with_scipy_curve_fit():
    """The vectorised Levenberg–Marquardt reaches the least-squares minimum that
    scipy's curve_fit (MINPACK) reaches when run to tight tolerances, row by row:
    parameters within 1e-6 relative (measured: 5e-8 at worst, MINPACK's own stopping
    point at xtol = ftol = 1e-14) and standard errors within 1e-5; its cost is never
    above that of curve_fit at its defaults (which stop at a relative cost change of
    1.5e-8, up to 5e-6 away in W); with and without absolute errors, with x_max and
    with missing points; a profile it cannot fit is NaN."""
    from scipy import optimize

    rng = np.random.default_rng(11)
    x = np.arange(-80.0, 81.0)
    rows, errs = [], []
    for k in range(40):
        A, W = rng.uniform(0.5, 9), rng.uniform(4, 30)
        noise = rng.uniform(0.002, 0.3) * A
        y = an.gaussian(x, A, W) + noise * rng.standard_normal(x.size) - 0.05 * A * np.cos(x / 15)
        rows.append(y)
        errs.append(np.full(x.size, noise))
    Y, E = np.array(rows), np.array(errs)
    Y[3, 10:14] = np.nan
    for err, x_max in ((None, None), (E, None), (None, 50.0)):
        got = an.fit_gaussians(x, Y, err, x_max)
        for i in range(Y.shape[0]):
            keep = np.isfinite(Y[i]) & (np.abs(x) <= (x_max or np.inf))
            kw = dict(p0=[Y[i, keep].max(), 10.0], sigma=None if err is None else err[i, keep],
                      absolute_sigma=err is not None, maxfev=20000)
            p, cov = optimize.curve_fit(an.gaussian, x[keep], Y[i, keep], xtol=1e-14, ftol=1e-14, **kw)
            assert got["W"][i] == pytest.approx(abs(p[1]), rel=1e-6)
            assert got["A"][i] == pytest.approx(p[0], rel=1e-6)
            q = 1.0 if err is None else err[i, keep]
            cost = lambda A, W: np.sum(((an.gaussian(x[keep], A, W) - Y[i, keep]) / q) ** 2)  # noqa: E731
            p_default, _ = optimize.curve_fit(an.gaussian, x[keep], Y[i, keep], **kw)
            assert cost(got["A"][i], got["W"][i]) <= cost(*p_default) * (1 + 1e-14)
            assert got["W_err"][i] == pytest.approx(np.sqrt(cov[1, 1]), rel=1e-5)
            assert got["A_err"][i] == pytest.approx(np.sqrt(cov[0, 0]), rel=1e-5)
    # A small scene's noisy, two-humped mean profile (17 floor points) that takes the
    # iteration a few hundred steps from its start: it still reaches MINPACK's minimum.
    xs = np.arange(-8.0, 9.0)
    ys = np.array([0.7801, 0.0562, -0.0199, 0.1323, 0.3758, 1.0712, 1.9898, 2.2987, 1.8937, 1.4833, 1.2115, 0.7905,
                   0.3645, 0.2534, 0.7202, 1.5609, 1.8622])
    slow = an.fit_gaussians(xs, ys[None])
    p, _ = optimize.curve_fit(an.gaussian, xs, ys, p0=[ys.max(), 10.0], xtol=1e-14, ftol=1e-14, maxfev=20000)
    assert slow["W"][0] == pytest.approx(abs(p[1]), rel=1e-6) and slow["A"][0] == pytest.approx(p[0], rel=1e-6)
    bad = an.fit_gaussians(x, np.stack([np.zeros(x.size), np.r_[1.0, 2.0, np.full(x.size - 2, np.nan)]]))
    assert np.isnan(bad["W"]).all()
    with pytest.raises(ValueError, match="at least 3 usable points"):
        an.fit_gaussian(x[:2], np.array([1.0, 2.0]))


def test_convolution_check_exact_and_noisy():
    x, w = syn.default_x(), syn.default_w()[3::4]
    exact = an.convolution_check(x, w, syn.mean_response(x, w), x_max=60)
    assert exact.W0 == pytest.approx(17.5, rel=1e-6) and exact.max_abs_rel_dev < 1e-6
    # noisy ensemble: the mean has ≈1-3% noise, correlated over ≈ w, at ≈35 points
    # across the peak; W moves by well under 1%.
    e = an.ensemble_from_table(syn.synthetic_ensemble(w=w, seed=4))
    c = an.convolution_check(e.x, e.w, e.mean(), x_max=60)
    assert c.W0 == pytest.approx(17.5, rel=0.01) and c.max_abs_rel_dev < 0.01
    # a response that does NOT widen as √(W² + w²) fails the check
    wrong = np.stack([an.gaussian(x, 1.0, 17.5 + wi) for wi in w])
    assert an.convolution_check(x, w, wrong).max_abs_rel_dev > 0.05


# ------------------------------------------------------------------ fluctuations


def test_power_law_fit_recovers_exponent_with_honest_stderr():
    w = np.geomspace(0.5, 15, 25)
    pulls = []
    for seed in range(300):
        y = 0.3 * w ** (-2 / 3) * np.exp(0.05 * np.random.default_rng(seed).standard_normal(w.size))
        f = an.fit_power_law(w, y)
        pulls.append((f.exponent + 2 / 3) / f.stderr)
        if seed == 0:
            assert abs(f.exponent + 2 / 3) < 3 * f.stderr
    assert np.std(pulls) == pytest.approx(1.0, rel=0.15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fluctuation_exponent_on_synthetic_ensemble(seed):
    # Δσ/σ = 0.3 w^(-2/3) at x = 0 in expectation. The widths share realizations, so the
    # OLS error is too small; the bootstrap error (≈0.045 here) is the one to use.
    t = syn.synthetic_ensemble(exponent=-2 / 3, seed=seed)
    f = an.fluctuation_exponent(t, w_min=1, w_max=10, bootstrap=100, seed=seed)
    assert abs(f.exponent + 2 / 3) < 3 * f.bootstrap_stderr
    assert f.bootstrap_stderr > f.stderr


def _floor_table(kind, n=200):
    x, w = np.arange(-85.0, 85.0), np.arange(1, 31) * 0.5
    rs = []
    for r in range(n):
        xf, fz = syn.synthetic_floor_forces(W=None, noise=0.5, seed=r)
        if kind == "anti":  # η_k = (ζ_k − ζ_{k+1})/√2: long-wavelength force noise suppressed
            z = np.random.default_rng(1000 + r).standard_normal(161)
            fz = -(1 / 160) * (1 + 0.5 * (z[:-1] - z[1:]) / np.sqrt(2))
        rs.append((r, 0, xf, fz, 0.0))
    return syn.table_from_floor_forces(rs, x, w, 170.0)


def test_uncorrelated_floor_forces_give_minus_one_half():
    # uncorrelated forces: a 1-D average over ≈ w independent floor forces, Δσ ∝ w^(-1/2);
    # anti-correlated neighbours give a steeper decay (w^(-3/2) for this differenced noise).
    f = an.fluctuation_exponent(_floor_table("iid"), w_min=2, w_max=12, bootstrap=100)
    assert abs(f.exponent + 0.5) < 3 * f.bootstrap_stderr
    g = an.fluctuation_exponent(_floor_table("anti"), w_min=2, w_max=12, bootstrap=100)
    assert abs(g.exponent + 1.5) < 3 * g.bootstrap_stderr + 0.1  # +0.1: finite-w corrections


def test_decay_lengths_recovered():
    # Δσ ∝ exp(-|x|/12). Each Δσ over 110 realizations has ≈7% error (1/√(2·110)),
    # correlated over ≈ √(2² + w²) <d>; over |x| ≤ 40 that pins λ to a few percent: 10% bound.
    t = syn.synthetic_ensemble(decay_length=12.0, seed=5)
    d = an.decay_lengths(t, w_values=[1.0, 4.0, 8.0], x_max=40)
    assert d["w"].to_list() == [1.0, 4.0, 8.0]
    np.testing.assert_allclose(d["decay_length"].to_numpy(), 12.0, rtol=0.10)
    assert not np.allclose(an.decay_lengths(syn.synthetic_ensemble(decay_length=24.0, seed=5), w_values=[4.0], x_max=40)["decay_length"][0], 12.0, rtol=0.10)


def test_plateau_vs_ensemble_size_consistency():
    t = syn.synthetic_ensemble(n_samples=4, n_loads=5, seed=6)
    e = an.ensemble_from_table(t)
    first = an.plateau_vs_ensemble_size(e, [1, 5, 20], [0.0, 10.0])
    full = an.plateau_table(e, x_values=[0.0, 10.0])
    assert first.filter(pl.col("n_e") == 20)["delta_w"].to_list() == full["delta_w"].to_list()
    one = an.plateau_width(e.w, e.values[0][:, an.nearest_index(e.x, [0.0, 10.0])])
    assert first.filter(pl.col("n_e") == 1)["delta_w"].to_list() == one.delta_w.tolist()
    rnd = an.plateau_vs_ensemble_size(e, [20], [0.0], method="random", n_draws=5)
    assert rnd["delta_w_std"][0] == 0.0  # every subset of all 20 is the whole ensemble
    with pytest.raises(ValueError, match="21"):
        an.plateau_vs_ensemble_size(e, [21])


def test_curvature_check_on_exact_gaussian_response():
    # noise-free coarse-grained Gaussian, σ(0, w) ∝ (W² + w²)^(-1/2). Closed form at x = 0:
    # every w0 < 5 reaches down to the first grid point (σ(0)/σ(w0) < 1.05 needs w0 < 5.6);
    # the largest admissible grid w0 (4.875) reaches up to w_hi² = (W² + w0²)/0.95² − W².
    W, eps = 17.5, 0.05
    x, w = syn.default_x(), np.arange(1, 81) * 0.125
    t = an.Ensemble(w, x, syn.mean_response(x, w)[None], np.array([0]), np.array([0]))
    table, summary = an.curvature_check(t, eps=eps, width=170.0)
    assert summary["w_deriv_used"] == 4.0
    row = table.filter(pl.col("x") == 0.0)
    w_hi = np.sqrt((W**2 + 4.875**2) / (1 - eps) ** 2 - W**2)
    expected_dw = np.floor(w_hi / 0.125) * 0.125 - 0.125
    assert row["delta_w"][0] == pytest.approx(expected_dw, abs=1e-12)
    # σ'' at x = 0 of a Gaussian of half-width √(W² + 16): −2σ/(W² + 16), spectral to round-off
    assert row["d2"][0] == pytest.approx(-2 * row["sigma"][0] / (W**2 + 16), rel=1e-8)
    assert row["ratio"][0] == pytest.approx(expected_dw**2 * 2 / (W**2 + 16) / eps, rel=1e-8)


# ------------------------------------------------------------------ derivatives


def test_floor_stress_derivatives_exact():
    rng = np.random.default_rng(7)
    xf = rng.uniform(-85, 85, 160)
    fz = -rng.uniform(0.5, 1.5, 160) / 160
    x = np.linspace(-85, 85, 341)
    s, d1, d2 = an.gaussian_floor_stress(xf, fz, x, 4.0, 170.0, deriv=2)
    h = 1e-3  # central differences: error ≈ h²/6 |σ'''| ≈ 1e-9 relative
    sp = an.gaussian_floor_stress(xf, fz, x + h, 4.0, 170.0)
    sm = an.gaussian_floor_stress(xf, fz, x - h, 4.0, 170.0)
    np.testing.assert_allclose(d1, (sp - sm) / (2 * h), atol=1e-6 * np.abs(d1).max())
    np.testing.assert_allclose(d2, (sp - 2 * s + sm) / h**2, atol=1e-4 * np.abs(d2).max())
    # periodic: x = -85 and x = +85 are the same point; the integral is the total force
    np.testing.assert_allclose(s[0], s[-1], rtol=1e-12)
    assert np.sum(s[:-1]) * 0.5 == pytest.approx(-fz.sum(), rel=1e-12)
    # F0 scaling gives F0/l units
    s2 = an.gaussian_floor_stress(xf, fz, x, 4.0, 170.0, F0=0.5)
    np.testing.assert_allclose(s2, s * 170.0 / 0.5)


def test_mean_floor_derivatives_is_mean_of_realizations_with_origin():
    r1 = ([0.0, 30.0], [-1.0, -0.5], 0.0)
    r2 = ([50.0, 80.0], [-1.0, -0.5], 50.0)  # the same pattern shifted with its load
    x = np.array([-3.0, 0.0, 10.0, 30.0])
    m = an.mean_floor_derivatives([r1, r2], x, w=4.0, width=170.0)
    one = an.gaussian_floor_stress(*r1[:2], x, 4.0, 170.0, deriv=2)
    for a, b in zip(m, one):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def test_profile_derivatives_spectral_and_fd():
    rng = np.random.default_rng(8)
    xf, fz = rng.uniform(-85, 85, 160), -rng.uniform(0.5, 1.5, 160)
    x = syn.default_x(170.0, 1.0)
    s, d1, d2 = an.gaussian_floor_stress(xf, fz, x, 4.0, 170.0, deriv=2)
    # spectrum ∝ exp(-k²w²/4): at the Nyquist k = π the modes are e^{-39}: round-off accuracy
    e1, e2 = an.profile_derivatives(x, s, width=170.0)
    np.testing.assert_allclose(e1, d1, atol=1e-9 * np.abs(d1).max())
    np.testing.assert_allclose(e2, d2, atol=1e-9 * np.abs(d2).max())
    # finite differences on a non-periodic window, dx = 0.25: O(dx² σ''''/12) away from the edges
    xs = np.arange(-30, 30.001, 0.25)
    s, d1, d2 = an.gaussian_floor_stress(xf, fz, xs, 4.0, 170.0, deriv=2)
    f1, f2 = an.profile_derivatives(xs, s)
    inner = slice(4, -4)
    np.testing.assert_allclose(f1[inner], d1[inner], atol=5e-3 * np.abs(d1).max())
    np.testing.assert_allclose(f2[inner], d2[inner], atol=2e-2 * np.abs(d2).max())
    with pytest.raises(ValueError, match="one period"):
        an.profile_derivatives(xs, s, width=170.0, method="spectral")


# ------------------------------------------------------------------ elastic reference


@pytest.mark.parametrize("base, nu", [("frictionless", 0.3), ("bonded", 0.3), ("bonded", 0.0)])
def test_elastic_reference_shape(base, nu):
    # elastic layer: peak ≈ 0.8-0.9 F/h (the frictionless base at l/h = 7.7 gives 0.92),
    # FWHM ≈ 1.1 h, ∫σ dx = F exactly (trapezoid on a periodic grid is exact for the series).
    h, l, F = 22.0, 170.0, 7.0
    x = np.linspace(-l / 2, l / 2, 4096, endpoint=False)
    s = an.elastic_response(x, h, l, F=F, base=base, nu=nu)
    assert 0.8 <= s.max() * h / F <= 0.95
    half = x[s >= s.max() / 2]
    assert 1.0 <= (half.max() - half.min()) / h <= 1.2
    assert np.sum(s) * (x[1] - x[0]) == pytest.approx(F, rel=1e-12)
    assert np.argmax(s) == np.argmin(np.abs(x))


def test_elastic_negative_dip_frictionless_not_bonded_stiff():
    h, l = 22.0, 170.0
    x = np.linspace(0, l / 2, 2049)
    s = an.elastic_response(x, h, l)
    assert s.min() < 0 and 1.5 <= x[np.argmin(s)] / h <= 2.5
    assert an.elastic_response(x, h, l, base="bonded", nu=0.45).min() > 0


def test_elastic_transfer_function_no_overflow_and_matches_direct_form():
    t = np.linspace(0.01, 5, 50)
    direct = 2 * (t * np.cosh(t) + np.sinh(t)) / (2 * t + np.sinh(2 * t))
    np.testing.assert_allclose(an.transfer_function(t), direct, rtol=1e-12)
    k = an.kappa_2d(0.3)
    direct_b = (1 + k) * ((1 + k) * np.cosh(t) + 2 * t * np.sinh(t)) / (2 * k * np.cosh(2 * t) + 4 * t**2 + 1 + k**2)
    np.testing.assert_allclose(an.transfer_function(t, "bonded", 0.3), direct_b, rtol=1e-12)
    with np.errstate(over="raise", invalid="raise", divide="raise"):  # t up to 1e4: the plain cosh form would overflow
        big = an.transfer_function(np.array([500.0, 1e4]), "bonded")
        assert np.all(np.isfinite(big)) and np.all(big < 1e-200)
        assert np.all(np.isfinite(an.elastic_response(np.array([0.0]), 50.0, 10.0)))
    with pytest.raises(ValueError, match="base"):
        an.transfer_function(1.0, "glued")


# ------------------------------------------------------------------ figures


def test_figures_write_png(tmp_path):
    t = syn.synthetic_ensemble(n_samples=3, n_loads=4, w=np.arange(1, 25) * 0.5, seed=9)
    u = syn.synthetic_uniform(n_samples=2, w=np.arange(1, 25) * 0.5)
    paths = figures.all_figures(t, tmp_path, uniform=u, width=170.0)
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    # fig2: one thick plateau segment and one w0 marker per position
    fig = figures.fig2(t, x_values=(0, 10, 20))
    lines = fig.axes[0].get_lines()
    assert sum(ln.get_linewidth() > 3 for ln in lines) == 3
    assert sum(ln.get_marker() == "o" for ln in lines) == 3
    # fig1: only the available N_e (1 and the full 12) are drawn
    assert [ln.get_label() for ln in figures.fig1(t).axes[0].get_lines()] == ["$N_e = 1$", "$N_e = 10$", "$N_e = 12$"]
