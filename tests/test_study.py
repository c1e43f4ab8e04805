"""Deposition options, the packing measures and the protocol study on tiny scenes."""

import math

import numpy as np
import pytest

import granrs
from granrs.ensemble import EnsembleSpec
from granrs.protocol import (
    FORCE_BINS,
    contact_changes,
    force_measures,
    point_load,
    poisson_ratio,
    prepare_sample,
)

TINY = dict(n_bulk=120, n_floor=12, threads=1, progress=False)


def _prep(**kw):
    return prepare_sample(seed=2, **TINY, **kw)


@pytest.fixture(scope="module")
def gentle():
    return _prep()


def test_release_height_raises_impact_speed(gentle):
    # Free fall from a height H reaches sqrt(2 g H); the checks see a lower bound of the
    # impact speed. Released 0.05 <d> above the surface, grains hit at a fraction of
    # sqrt(g <d>) (they also ride on settling grains); 2 <d> above the pile's top, at
    # about sqrt(2 * 2) = 2; above the final height (about 12 <d> here), faster still.
    pile = _prep(release="pile", drop_gap=3.0)
    system = _prep(release="system")
    v = [s.metadata["sample"]["impact_speed_mean"] for s in (gentle, pile, system)]
    assert v[0] < 1.0 < v[1] < v[2], v
    assert v[1] < math.sqrt(2 * (2 + 1.5)), v    # no faster than a fall of 2 <d> plus the pile's roughness
    assert all(s.metadata["sample"]["converged"] for s in (gentle, pile, system))


def test_single_feed_and_rain_rate():
    single = _prep(feed="single")
    assert single.metadata["sample"]["layers"] == TINY["n_bulk"]    # one grain per insertion
    slow = _prep(feed="rain", rain_rate=0.2)
    fast = _prep(feed="rain", rain_rate=1.0)
    d = 1.5
    for s, q in ((slow, 0.2), (fast, 1.0)):
        rep = s.metadata["sample"]
        # The last grain goes in no earlier than (n - 1) / (q l / <d>) after the first
        # (time unit sqrt(<d>/g)), minus one check interval of 0.05 sqrt(<d>/g).
        t_min = ((TINY["n_bulk"] - 1) / (q * rep["width"] / d) - 0.05) * math.sqrt(d)
        assert rep["deposition_time"] >= t_min, (q, rep["deposition_time"], t_min)
        assert rep["converged"]
    assert slow.metadata["sample"]["deposition_time"] > 2 * fast.metadata["sample"]["deposition_time"]


def test_frictionless_deposition_packs_denser(gentle):
    # Grains that slide freely while they settle fill the gaps. On 120 disks, seeds 0-7,
    # the packing fraction rises by 0.030-0.050 on every seed; the coordination by
    # 0.0-0.31 (mean 0.14, standard error 0.04): one seed does not show it, the mean
    # of eight does. Margins: 0.01 per seed, 0.05 on the mean (2.5 standard errors
    # below the measured mean). The finished sample has the friction it was asked for.
    mu0 = _prep(mu_dep=0.0)
    dz = []
    for seed in range(8):
        a = prepare_sample(seed=seed, **TINY).metadata["sample"]
        b = prepare_sample(seed=seed, mu_dep=0.0, **TINY).metadata["sample"]
        assert b["packing_fraction"] > a["packing_fraction"] + 0.01, (seed, a["packing_fraction"], b["packing_fraction"])
        dz.append(b["coordination"] - a["coordination"])
    assert np.mean(dz) > 0.05, dz
    b = mu0.metadata["sample"]
    assert mu0.params["mu"] == 0.5 and b["mu_dep"] == 0.0
    c = mu0.contact_arrays()
    assert np.all(np.abs(c["ft"]) <= 0.5 * np.abs(c["fn"]) * (1 + 1e-9))
    assert np.any(np.abs(c["ft"]) > 0.05 * np.abs(c["fn"]))       # friction is mobilised again


@pytest.mark.parametrize("kw, match", [
    (dict(feed="rain"), "needs rain_rate"),
    (dict(rain_rate=0.5), "is for feed = 'rain' only"),
    (dict(feed="single", clear_fraction=0.5), "is for feed = 'layer' only"),
    (dict(feed="rain", rain_rate=-1.0), "rain_rate = -1.0"),
    (dict(release="top"), "release = 'top'"),
    (dict(feed="drip"), "feed = 'drip'"),
    (dict(drop_gap=-1.0), "drop_gap = -1.0"),
    (dict(mu_dep=-0.1), "mu_dep = -0.1"),
    (dict(clear_fraction=1.5), "clear_fraction = 1.5"),
])
def test_impossible_combinations_raise(kw, match):
    with pytest.raises(ValueError, match=match):
        _prep(**kw)


def test_force_measures_and_contact_changes(gentle):
    fm = force_measures(gentle)
    # A probability density on the bins: integrates to one exactly.
    assert math.isclose(float(np.sum(np.asarray(fm["force_hist"]) * np.diff(FORCE_BINS))), 1.0, rel_tol=1e-12)
    assert 0.3 < fm["weak_fraction"] < 0.8 and fm["fn_moment2"] > 1.0     # <f^2> >= <f>^2
    assert 0.0 <= fm["near_coulomb_fraction"] <= 1.0
    same = contact_changes(gentle, gentle.copy())
    assert same["n_opened"] == same["n_closed"] == same["n_slid"] == 0
    r = point_load(gentle, 0.5 * gentle.width, F0=20.0, progress=False)
    ch = contact_changes(gentle, r.sim)
    # Contacts after = before - opened + closed, exactly.
    assert len(r.sim.contact_arrays()["i"]) == ch["n_before"] - ch["n_opened"] + ch["n_closed"]
    assert ch["n_before"] == len(gentle.contact_arrays()["i"])
    with pytest.raises(ValueError, match="same disks"):
        contact_changes(gentle, prepare_sample(seed=2, n_bulk=60, n_floor=12, threads=1, progress=False))


def test_poisson_ratio(gentle):
    p = poisson_ratio(gentle, F0=7.0)
    # The uniform load reaches the floor: d sigma_zz = F0/l in the bulk, up to the
    # coarse graining's share near the walls of a 12 <d> pile (10%).
    assert abs(p["gain"] - 1.0) < 0.1, p
    assert 0.0 < p["nu"] < 0.6, p          # a confined granular packing: K0 well below 1


def test_new_options_change_the_sample_key():
    a = EnsembleSpec(n_bulk=100, n_floor=10)
    b = EnsembleSpec(n_bulk=100, n_floor=10, prepare_kw={"release": "system"})
    c = EnsembleSpec(n_bulk=100, n_floor=10, prepare_kw={"mu_dep": 0.0})
    assert len({a.sample_key(), b.sample_key(), c.sample_key()}) == 3


def test_study_table(tmp_path):
    from granrs.study import study_protocols

    t = study_protocols(tmp_path, quick=True, protocols=["gentle", "mu0"], max_workers=1, progress=False,
                        n_bulk=80, n_floor=10)
    cols = ["protocol", "F0", "packing_fraction", "coordination", "sliding_fraction", "nu", "W_d",
            "exponent_0.1_1", "exponent_1_10", "tail_min", "tail_min_x_d", "linearity"]
    for c in cols[2:]:
        assert c in t.columns and f"{c}_err" in t.columns, c
    assert t.height == 2 * 4                      # two protocols, F0 = 0 (linear), 0.1, 1, 7
    assert (tmp_path / "protocols.parquet").exists() and (tmp_path / "protocols.png").exists()
    ref = t.filter(t["F0"] == 0.1)
    assert np.all(ref["linearity"].to_numpy() == 0.0)    # the reference against itself
    for row in t.iter_rows(named=True):
        assert 0.7 < row["packing_fraction"] < 0.9 and 2.5 < row["coordination"] < 4.5, row
        assert 0.0 < row["nu"] < 1.0
        if row["F0"] > 0:                          # a linear response changes no contact
            assert 0.0 <= row["sliding_fraction"] <= 1.0
        else:
            assert np.isnan(row["sliding_fraction"])
        assert row["n_e"] == 2 * 3                # every sample's every load came back
        assert np.isfinite(row["W_d"]) and row["W_d"] > 0 and np.isfinite(row["linearity"])
    mu0 = t.filter(t["protocol"] == "mu0")["packing_fraction"][0]
    gentle = t.filter(t["protocol"] == "gentle")["packing_fraction"][0]
    assert mu0 > gentle
    check_findings(t, tmp_path / "cache", n_bulk=80, n_floor=10)


def _gaussian(x, a, w):
    return a * np.exp(-((x / w) ** 2))


def check_findings(table, cache, **overrides):
    """``W_d``, both exponents, ``tail_min`` and ``tail_min_x_d`` of every row recomputed
    from the cached responses alone: the floor stress summed directly over the floor
    forces and their periodic images, the mean and spread over the realizations, a
    Gaussian fit to full precision and a straight line in log-log."""
    import concurrent.futures as cf

    from scipy.optimize import curve_fit

    from granrs.ensemble import run_ensemble
    from granrs.study import LOADS, PROTOCOLS, REFERENCE, SCALES, _grids

    sc = {**SCALES["quick"], **overrides}
    d = 1.5   # <d> of the default radii
    checked = fitted = 0
    for row in table.iter_rows(named=True):
        F = row["F0"]
        base = dict(n_bulk=sc["n_bulk"], n_floor=sc["n_floor"], n_loads=sc["n_loads"], uniform_samples=0,
                    linearity_loads=0, seed0=0, prepare_kw=PROTOCOLS[row["protocol"]][1])
        if F == 0.0:
            spec = EnsembleSpec(n_samples=sc["n_samples"], F0=1.0, response="linear", **base)
        else:
            spec = EnsembleSpec(n_samples=sc["n_reference"] if F == REFERENCE else sc["n_samples"], F0=F, **base)
            assert F == REFERENCE or F in LOADS
        with cf.ThreadPoolExecutor(1) as ex:
            run = run_ensemble(spec, cache, executor=ex, progress=False)
        assert run.timings["point_s"] == [] and run.timings["prepare_s"] == [], "everything should be cached"
        # The grid the study uses: whole <d> from the load over the narrowest sample.
        widths = [run.sample(s).width / d for s in range(spec.n_samples)]
        x_d, w_d = _grids(min(widths))
        assert x_d[0] == -x_d[-1] and np.all(np.diff(x_d) == 1.0)
        values = []
        images = np.arange(-12, 13)   # |m| l > 12 * 13 <d>: far beyond 4.5 w for w <= 10 <d>
        for r in run.responses("point"):
            rd, width = float(r["d"]), float(r["width"])
            x = float(r["x_load"]) + x_d * rd
            xf, fz = np.asarray(r["x_floor"]), np.asarray(r["dfz"])
            dx = x[:, None, None] - xf[None, :, None] - images[None, None, :] * width
            sig = np.array([-(fz[None, :, None] * np.exp(-((dx / (w * rd)) ** 2))).sum(axis=(1, 2))
                            / (np.sqrt(np.pi) * w * rd) for w in w_d])
            values.append(sig * width / spec.F0)          # in F0 / l
        v = np.array(values)
        assert len(v) == row["n_e"] == spec.n_samples * spec.n_loads
        mean = v.mean(axis=0)
        # The engine's Gaussian stops at 4.5 w (it loses exp(-4.5^2) = 1.6e-9 of its
        # mass), the sum here runs over every image: the profiles agree to ~1e-8 of
        # F0/l, far inside every tolerance below.
        iw1 = int(np.argmin(np.abs(w_d - 1.0)))
        (_, W), _ = curve_fit(_gaussian, x_d, mean[iw1], p0=[mean[iw1].max(), 5.0], ftol=1e-15, xtol=1e-15,
                              gtol=1e-15, maxfev=20000)
        if row["W_d_err"] < row["W_d"]:
            # The study's fit stops at curve_fit's default tolerances (ftol 1.5e-8 on the
            # squared residuals: ~1e-4 of W; measured up to 1.5e-6 here), far inside its
            # own error bar.
            assert row["W_d"] == pytest.approx(abs(W), rel=2e-4), row
            assert abs(row["W_d"] - abs(W)) < 0.1 * row["W_d_err"], row
            fitted += 1
        else:
            # A profile flat across the whole (tiny) width: no Gaussian width to find,
            # A exp(-x²/W²) is a constant for any W far beyond it, and both fits run off
            # along that valley (measured: W = 2e4 <d> ± 9e10 on one row of 8 here).
            assert row["W_d"] > 100 * min(widths) and abs(W) > 100 * min(widths), (row, W)
        ix = int(np.argmin(np.abs(x_d)))
        rel = v[:, :, ix].std(axis=0, ddof=1) / np.abs(mean[:, ix])
        for lo, hi in ((0.1, 1.0), (1.0, 10.0)):
            keep = (w_d >= lo - 1e-9) & (w_d <= hi + 1e-9) & np.isfinite(rel) & (rel > 0)
            got = row[f"exponent_{lo:g}_{hi:g}"]
            if keep.sum() < 3:
                assert np.isnan(got), row
                continue
            p = np.polyfit(np.log(w_d[keep]), np.log(rel[keep]), 1)[0]
            # A least-squares line either way, through profiles that differ by ~1e-8
            # relative where the mean at x = 0 is small (w ~ 10 <d>): measured up to 1.1e-8
            # of the exponent.
            assert got == pytest.approx(p, rel=1e-6, abs=1e-9), (row, lo, hi)
        iw4 = int(np.argmin(np.abs(w_d - 4.0)))
        m4 = v[:, iw4, :].mean(axis=0)
        # measured: up to 3e-10 of F0/l
        assert row["tail_min"] == pytest.approx(m4.min(), rel=1e-6, abs=1e-7), row
        assert row["tail_min_x_d"] == abs(x_d[int(np.argmin(m4))]), row
        checked += 1
    assert checked == table.height and fitted >= table.height // 2, (checked, fitted)
