"""``python -m granrs reproduce``: the paper's job end to end.

1. an ensemble of samples, each loaded at ``n_loads`` positions (`granrs.ensemble`),
   plus the uniform vertical and 45° loads on the first samples;
2. the floor-stress responses coarse-grained on one shared grid of ``x`` (from the
   load) and ``w`` (tidy table, ``profiles.parquet``);
3. the analysis (plateaus, fits, fluctuations) and the paper's four figures;
4. ``summary.json`` with the measured quantities and a log of where time went.

``--quick`` runs a small ensemble on a small scene (minutes); without it, the
paper's scale: 10 samples × 11 point loads of 3,600 disks on 160 floor disks.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from . import analysis
from .ensemble import EnsembleSpec, load_positions, response_table, run_ensemble
from .protocol import paper as _paper

QUICK = dict(n_samples=6, n_loads=4, n_bulk=900, n_floor=40, uniform_samples=2)
#: The paper's ensemble (`granrs.protocol.PAPER`), with the uniform loads on 3 samples.
PAPER = {**{k: _paper.PAPER[k] for k in ("n_samples", "n_loads", "n_bulk", "n_floor")}, "uniform_samples": 3}


def _grids(half_width_d: float):
    """The shared grids: x every 1 <d> over the narrowest box, w from 0.1 to 20 <d>."""
    x_d = np.arange(-math.floor(half_width_d), math.floor(half_width_d) + 1e-9, 1.0)
    w_d = np.round(np.concatenate([np.arange(0.1, 5.0, 0.1), np.arange(5.0, 20.01, 0.25)]), 10)
    return x_d, w_d


def reproduce(out: str | os.PathLike, quick: bool = False, executor=None, max_workers: int | None = None,
              cache_dir: str | os.PathLike | None = None, progress: bool | None = True, **overrides) -> dict:
    """Runs the job and writes the figures, ``profiles.parquet`` and ``summary.json``
    into ``out``; returns the summary. ``overrides`` change `EnsembleSpec` fields
    (``response="linear"``: every load is the linear response of its sample at rest,
    `granrs.linear`, instead of a relaxed DEM load)."""
    import polars as pl

    from . import figures, protocol

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = EnsembleSpec(**{**(QUICK if quick else PAPER), **overrides})
    cache = Path(cache_dir) if cache_dir is not None else out / "cache"
    log = {}

    run = run_ensemble(spec, cache, executor=executor, max_workers=max_workers, progress=progress)
    log["ensemble_s"] = run.timings["total_s"]

    t0 = time.perf_counter()
    samples = [run.sample(s) for s in range(spec.n_samples)]
    reports = [s.metadata.get("sample", {}) for s in samples]
    r_min, r_max = _paper.radii_range(spec.prepare_kw.get("r_min"), spec.prepare_kw.get("r_max", _paper.PAPER["r_max"]))
    d = r_max + r_min  # <d>: the mean diameter of radii uniform in (r_min, r_max)
    widths = np.array([s.width for s in samples])
    x_d, w_d = _grids(widths.min() / d / 2 - 0.5)
    table = response_table(run, x_d, w_d, d=d)
    table.write_parquet(out / "profiles.parquet")
    uni = response_table(run, x_d, w_d, kind="uniform", d=d)
    angles = {k: ("vertical" if a == 90.0 else "oblique") for k, a in enumerate(spec.uniform_angles)}
    uni = uni.with_columns(pl.col("load").replace_strict(angles, return_dtype=pl.Utf8).alias("kind"))
    uni.write_parquet(out / "uniform_profiles.parquet")
    log["coarse_graining_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    ens = analysis.ensemble_from_table(table)
    point = run.responses("point")
    integrals = np.array([-r["dfz"].sum() for r in point])
    # exact derivatives of the mean response at w = 4 <d>, from the floor forces
    x_scene = x_d * d
    d1 = np.zeros_like(x_d)
    d2 = np.zeros_like(x_d)
    for r in point:
        w_l = float(r["width"])
        # raw units (force / length, per length, per length²) -> F0/l per <d> and per <d>²
        _, a, b = analysis.gaussian_floor_stress(r["x_floor"], r["dfz"], x_scene, 4.0 * d, w_l, deriv=2,
                                                 origin=float(r["x_load"]))
        d1 += a * (w_l / spec.F0) * d
        d2 += b * (w_l / spec.F0) * d * d
    d1 /= len(point)
    d2 /= len(point)
    iw1 = int(analysis.nearest_index(ens.w, 1.0))
    mean = ens.mean()
    gfit = analysis.fit_gaussian(ens.x, mean[iw1])
    conv = analysis.convolution_check(ens.x, ens.w[(ens.w >= 1) & (ens.w <= 8)],
                                      mean[(ens.w >= 1) & (ens.w <= 8)])
    # The paper fits Δσ/σ ∝ w^p over its whole range of w; the sub-ranges show where
    # the curve bends (recorded too).
    w_lo_fit, w_hi_fit = (0.1, 10.0)
    expo = analysis.fluctuation_exponent(ens, x=0.0, w_min=w_lo_fit, w_max=w_hi_fit, bootstrap=200, seed=0)
    expo_ranges = []
    for lo, hi in ((0.1, 1.0), (1.0, 10.0)):
        f = analysis.fluctuation_exponent(ens, x=0.0, w_min=lo, w_max=hi, bootstrap=200, seed=0)
        expo_ranges.append({"w_min_d": lo, "w_max_d": hi, "exponent": float(f.exponent),
                            "stderr": float(f.bootstrap_stderr)})
    x_plateau = [x for x in (0, 5, 10, 15, 20, 25, 30, 40) if x <= ens.x.max()]
    plateaus = analysis.plateau_table(ens, eps=0.05, x_values=x_plateau)
    pl_records = [
        {"x_d": float(r["x"]), "delta_w_d": float(r["delta_w"]), "w0_d": float(r["w0"]),
         "w_lo_d": float(r["w_lo"]), "w_hi_d": float(r["w_hi"])}
        for r in plateaus.iter_rows(named=True)
    ]
    log["analysis_s"] = time.perf_counter() - t0

    # linearity: the response to F0/2, doubled, against the response to F0 (sample 0, load 0)
    t0 = time.perf_counter()
    x0 = float(load_positions(samples[0].width, spec.n_loads)[0])
    if spec.response == "linear":
        from .linear import LinearSolver

        half = LinearSolver(samples[0], **spec.load_kw).point_load(x0, F0=spec.F0 / 2)
    else:
        half = protocol.point_load(samples[0], x0, F0=spec.F0 / 2, **{"progress": False, **spec.load_kw})
    full = point[0]
    from .cg import floor_stress_from_forces

    xs = (x0 + x_scene) % samples[0].width
    s_full = floor_stress_from_forces(full["x_floor"], full["dfz"], samples[0].width, xs, 2.0 * d)
    s_half = floor_stress_from_forces(half.x_floor, half.dfz, samples[0].width, xs, 2.0 * d)
    linearity = float(np.abs(s_full - 2 * s_half).max() / np.abs(s_full).max())
    log["linearity_check_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    figures.all_figures(table, out, uniform=uni if uni.height else None, derivatives=(d1, d2))
    log["figures_s"] = time.perf_counter() - t0

    t = run.timings
    summary = {
        "n_bulk": spec.n_bulk,
        "n_floor": spec.n_floor,
        "width_d": float(np.mean(widths) / d),
        "height_d": float(np.mean([r.get("height_d", float("nan")) for r in reports])),
        "n_samples": spec.n_samples,
        "n_loads_per_sample": spec.n_loads,
        "n_e": len(point),
        "response_integral_rel_error": float(abs(integrals.mean() - spec.F0) / spec.F0),
        "gaussian_fit_W_d": float(gfit.W),
        "gaussian_fit_W_d_stderr": float(gfit.W_err),
        "gaussian_fit_w_d": float(ens.w[iw1]),
        "convolution_W0_d": float(conv.W0),
        "convolution_max_rel_dev": float(conv.max_abs_rel_dev),
        "fluctuation_exponent": float(expo.exponent),
        "fluctuation_exponent_stderr": float(expo.bootstrap_stderr),
        "fluctuation_fit_w_range_d": [w_lo_fit, w_hi_fit],
        "fluctuation_exponent_by_range": expo_ranges,
        "plateau": pl_records,
        "linearity_rel_error": linearity,
        "point_load_steps_median": float(np.median(t["point_steps"])) if t["point_steps"] else None,
        "time_log_s": {
            **log,
            "prepare_per_sample_median_s": float(np.median(t["prepare_s"])) if t["prepare_s"] else None,
            "point_load_median_s": float(np.median(t["point_s"])) if t["point_s"] else None,
            "loads_total_s": float(np.sum(t["point_s"]) + np.sum(t["uniform_s"])),
            "workers": max_workers or os.cpu_count(),
        },
        "quick": bool(quick),
        "response": spec.response,
        "sliding": spec.load_kw.get("sliding", "consistent") if spec.response == "linear" else None,
    }
    summary["wall_time_s"] = time.perf_counter() - t_start
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
