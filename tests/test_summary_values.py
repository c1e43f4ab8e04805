"""The values in ``summary.json`` recomputed independently from what the run left on
disk (the cached samples and responses, ``profiles.parquet``): counts, width and
height, the response integral (and the bound the static tolerance puts on it), the
Gaussian fit, the fluctuation exponent, the plateaus, the linearity check.

On the shared tiny run (seconds), and on the real ``reproduce --quick`` from the
command line (``slow``: about 40 s on two idle cores)."""

import concurrent.futures as cf
import json

import numpy as np
import polars as pl
import pytest
from scipy.optimize import curve_fit

import granrs
from conftest import TINY_REPRODUCE
from granrs.ensemble import EnsembleSpec, load_positions, run_ensemble
from granrs.reproduce import QUICK


def cached_run(out, spec):
    with cf.ThreadPoolExecutor(1) as ex:
        run = run_ensemble(spec, out / "cache", executor=ex, progress=False)
    assert run.timings["prepare_s"] == [] and run.timings["point_s"] == [], "everything should be cached"
    return run


def pile_height(sim):
    """Mean over vertical lines <d>/4 apart (from x = 0) of the top of the highest disk
    crossing the line, <d> the mean free diameter; disk by disk, not line by line."""
    free = ~sim.fixed
    d = 2 * sim.radius[free].mean()
    xs = np.arange(0.0, sim.width, d / 4)
    top = np.full(len(xs), -np.inf)
    for (x, z), r in zip(sim.positions, sim.radius):
        dx = xs - x
        dx -= sim.width * np.round(dx / sim.width)
        inside = np.abs(dx) < r
        top[inside] = np.maximum(top[inside], z + np.sqrt(r * r - dx[inside] ** 2))
    return top.mean() / d


def brute_plateau(w, s, eps=0.05, w0_max=5.0):
    """Largest connected run of grid widths around some w0 in (0, w0_max) on which
    |s(w)/s(w0) − 1| < eps: (delta_w, w0, w_lo, w_hi), by trying every w0."""
    best = (-np.inf, None, None, None)
    for i0 in np.flatnonzero((w > 0) & (w < w0_max)):
        ok = np.abs(s / s[i0] - 1) < eps
        lo = hi = i0
        while lo > 0 and ok[lo - 1]:
            lo -= 1
        while hi < len(w) - 1 and ok[hi + 1]:
            hi += 1
        if w[hi] - w[lo] > best[0]:
            best = (w[hi] - w[lo], w[i0], w[lo], w[hi])
    return best


def check_summary(out, spec, summary):
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    s = on_disk
    run = cached_run(out, spec)
    samples = [run.sample(k) for k in range(spec.n_samples)]
    point = run.responses("point")
    d = 1.5  # <d> = r_min + r_max of the default radii

    assert (s["n_bulk"], s["n_floor"], s["n_samples"], s["n_loads_per_sample"]) == (
        spec.n_bulk, spec.n_floor, spec.n_samples, spec.n_loads)
    assert s["n_e"] == len(point) == spec.n_samples * spec.n_loads
    assert s["width_d"] == pytest.approx(np.mean([x.width for x in samples]) / d, rel=1e-14)
    assert s["height_d"] == pytest.approx(np.mean([pile_height(x) for x in samples]), rel=1e-12)

    # The mean response integrates to F0 up to the static tolerance: each state's free
    # residuals are below tol <m>g per disk, so the floor misses at most N tol <m>g of
    # its load in the loaded and in the unloaded state.
    integral = np.mean([-r["dfz"].sum() for r in point])
    rel = abs(integral - spec.F0) / spec.F0
    assert s["response_integral_rel_error"] == pytest.approx(rel, rel=1e-9, abs=1e-15)
    tol = samples[0].metadata["sample"]["tol_force"]
    mean_mass = samples[0].mass[~samples[0].fixed].mean()
    assert rel <= 2 * spec.n_bulk * tol * mean_mass / spec.F0

    # The ensemble from the table on disk.
    t = pl.read_parquet(out / "profiles.parquet").sort(["load", "sample", "w", "x"])
    w = np.unique(t["w"].to_numpy())
    x = np.unique(t["x"].to_numpy())
    n_real = t.select(["sample", "load"]).unique().height
    v = t["sigma_zz"].to_numpy().reshape(n_real, len(w), len(x))
    mean = v.mean(axis=0)

    # Gaussian fit A exp(−x²/W²) of the mean response at w = 1 <d>, here to full
    # precision. The run's fit stops at curve_fit's default tolerances (ftol 1.5e−8 on
    # the squared residuals: ~1e−4 on W; measured 5e−5), far inside its error bar.
    iw = int(np.argmin(np.abs(w - 1.0)))
    (a, width), _ = curve_fit(lambda xx, a, ww: a * np.exp(-(xx / ww) ** 2), x, mean[iw],
                              p0=[mean[iw].max(), 10.0], ftol=1e-15, xtol=1e-15, gtol=1e-15)
    assert s["gaussian_fit_w_d"] == w[iw]
    assert s["gaussian_fit_W_d"] == pytest.approx(abs(width), rel=2e-4)
    assert abs(s["gaussian_fit_W_d"] - abs(width)) < 0.1 * s["gaussian_fit_W_d_stderr"]

    # Δσ/σ ∝ w^p at x = 0 over 0.1 ≤ w ≤ 10 <d>: a straight line in log-log.
    ix = int(np.argmin(np.abs(x)))
    relstd = v[:, :, ix].std(axis=0, ddof=1) / np.abs(mean[:, ix])
    keep = (w >= 0.1 - 1e-12) & (w <= 10 + 1e-12)
    p = np.polyfit(np.log(w[keep]), np.log(relstd[keep]), 1)[0]
    assert s["fluctuation_exponent"] == pytest.approx(p, rel=1e-9)
    assert s["fluctuation_exponent_stderr"] > 0

    # Plateaus: the largest range found by trying every w0.
    for rec in s["plateau"]:
        j = int(np.argmin(np.abs(x - rec["x_d"])))
        dw, w0, lo, hi = brute_plateau(w, mean[:, j])
        assert rec["delta_w_d"] == pytest.approx(dw, abs=1e-12), rec
        assert rec["w_hi_d"] - rec["w_lo_d"] == pytest.approx(rec["delta_w_d"], abs=1e-12)
        ok = np.abs(mean[:, j] / mean[np.argmin(np.abs(w - rec["w0_d"])), j] - 1) < 0.05
        inside = (w >= rec["w_lo_d"] - 1e-12) & (w <= rec["w_hi_d"] + 1e-12)
        assert ok[inside].all() and 0 < rec["w0_d"] < 5, rec

    # Linearity: the response to F0/2, doubled, against that to F0 (load 0 of every
    # sample), Gaussian floor profiles at w = 2 <d>, largest difference over the
    # largest value; the summary gives the mean over the samples.
    lins = []
    for k, sample in enumerate(samples):
        x0 = float(load_positions(sample.width, spec.n_loads)[0])
        half = granrs.point_load(sample, x0, F0=spec.F0 / 2, progress=False)
        full = next(r for r in point if r["sample"] == k and r["load"] == 0)
        xs = (x0 + x * d) % sample.width
        s_full = granrs.floor_stress_from_forces(full["x_floor"], full["dfz"], sample.width, xs, 2 * d)
        s_half = granrs.floor_stress_from_forces(half.x_floor, half.dfz, sample.width, xs, 2 * d)
        lins.append(np.abs(s_full - 2 * s_half).max() / np.abs(s_full).max())
    assert s["linearity_loads"] == len(samples)
    assert s["linearity_rel_error"] == pytest.approx(np.mean(lins), rel=1e-12)

    # The cost ledger: sums over the cache entries. Every free disk is integrated on
    # every step of a load (the engine skips none there), so its disk-steps are its
    # steps times the free disks; the deposition integrates at most every bulk disk on
    # each step, and at least the first batch; the final relaxation lets disks at rest
    # sleep (the samples' default), so it integrates at most every free disk on each
    # step, and its disk-steps are the engine's count of the awake ones.
    c = s["cost"]
    reps = [x.metadata["sample"] for x in samples]
    n_free = [int((~x.fixed).sum()) for x in samples]
    assert c["deposition"]["steps"] == sum(r["deposition_steps"] for r in reps)
    assert 0 < c["deposition"]["disk_steps"] <= sum(r["deposition_steps"] * n for r, n in zip(reps, n_free))
    assert c["final_relaxation"]["steps"] == sum(r["relax_steps"] for r in reps)
    assert c["final_relaxation"]["disk_steps"] == sum(r["relax_awake_disk_steps"] for r in reps)
    for r, n in zip(reps, n_free):
        assert 0 < r["relax_awake_disk_steps"] <= r["relax_steps"] * n
    for kind in ("point", "half", "uniform"):
        rs = run.responses(kind)
        led = c["loads"][kind]
        assert led["n"] == led["recorded"] == len(rs) > 0
        assert led["steps"] == sum(int(r["steps"]) for r in rs)
        assert led["disk_steps"] == sum(int(r["steps"]) * n_free[r["sample"]] for r in rs)
        assert led["cpu_s"] == pytest.approx(sum(float(r["cpu_s"]) for r in rs), rel=1e-12)
    parts = [c["deposition"], c["final_relaxation"], *c["loads"].values()]
    for key in ("steps", "disk_steps", "cpu_s"):
        assert c["total"][key] == pytest.approx(sum(p[key] for p in parts), rel=1e-12)
    assert c["total"]["cpu_s"] > 0

    log = s["time_log_s"]
    parts = ("ensemble_s", "coarse_graining_s", "analysis_s", "linearity_check_s", "figures_s")
    assert s["wall_time_s"] >= sum(log[k] for k in parts)


def test_the_tiny_run_summary_holds_what_its_files_say(tiny_run):
    out, summary = tiny_run
    check_summary(out, EnsembleSpec(**{**QUICK, **TINY_REPRODUCE}), summary)


@pytest.mark.slow
def test_reproduce_quick_from_the_command_line(tmp_path, capsys):
    from granrs.cli import main

    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    summary = json.loads(printed[: printed.rindex("}") + 1])
    assert summary["quick"] is True
    check_summary(tmp_path, EnsembleSpec(**QUICK), summary)
