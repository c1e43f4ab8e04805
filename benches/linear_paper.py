"""The paper's quantities in the linear regime, from the samples of a reproduce run.

    python benches/linear_paper.py CACHE_DIR [--n-samples 10] [--out FILE.json]

``CACHE_DIR`` is the ``--cache`` of ``python -m granrs reproduce`` (its samples are
reused). For each sample the linear response (`granrs.LinearSolver`, consistent
statuses) is computed for

- the 11 point loads of the paper's protocol (the ensemble of ``reproduce``), and
- a load on **every top disk** (every disk that is the top disk at some ``x``),
  measured from the loaded disk's centre,

and reports, for the 11 point loads of every sample, the linear range ``F0*`` (the
load at which the linear solution makes a first contact slip or open:
``relax["linear_range"] * F0``) and which event comes first,

and each ensemble is analysed as ``reproduce`` does: the Gaussian width ``W`` at
``w = <d>``, the fluctuation exponent at ``x = 0`` over 0.1-1, 1-10 and 0.1-10 <d>, the
plateau at ``x = 0``, the far tail (mean response beyond 60 <d> at ``w = 4 <d>``) and the
minimum of the mean. Loads on neighbouring top disks are not independent: the script
reports the correlation of the response at ``x = 0`` (``w = 4 <d>``) between two loads on
the same sample against their distance, and for the every-top ensemble bootstrap
errors that resample whole samples (honest) beside those that resample loads (which
treat correlated loads as independent).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import time

import numpy as np
import polars as pl

import granrs
from granrs import analysis
from granrs.cg import floor_stress_from_forces
from granrs.ensemble import load_positions
from granrs.linear import LinearSolver
from granrs.reproduce import _grids


def top_disks(sample, step: float) -> np.ndarray:
    """Every disk that is the top disk at some x of a grid with spacing ``step``."""
    xs = np.arange(0.0, sample.width, step)
    return np.unique([granrs.top_disk(sample, x) for x in xs])


def table_of(responses, x_d, w_d, d):
    frames = []
    for r in responses:
        x = (r["x_load"] + x_d * d) % r["width"]
        sig = floor_stress_from_forces(r["x_floor"], r["dfz"], r["width"], x, w_d * d) * r["width"] / r["F0"]
        nw, nx = sig.shape
        frames.append(pl.DataFrame({
            "sample": np.full(nw * nx, r["sample"], dtype=np.int64),
            "load": np.full(nw * nx, r["load"], dtype=np.int64),
            "x": np.tile(x_d, nw), "w": np.repeat(w_d, nx), "sigma_zz": sig.ravel()}))
    return pl.concat(frames)


def analyse(ens, d, sample_bootstrap: bool = False, seed: int = 0) -> dict:
    iw1 = int(analysis.nearest_index(ens.w, 1.0))
    iw4 = int(analysis.nearest_index(ens.w, 4.0))
    mean = ens.mean()
    g = analysis.fit_gaussian(ens.x, mean[iw1])
    out = {"n_e": int(ens.n_e), "W_d": float(g.W), "W_d_stderr": float(g.W_err)}
    for lo, hi in ((0.1, 1.0), (1.0, 10.0), (0.1, 10.0)):
        f = analysis.fluctuation_exponent(ens, x=0.0, w_min=lo, w_max=hi, bootstrap=200, seed=seed)
        out[f"exponent_{lo:g}_{hi:g}"] = float(f.exponent)
        out[f"exponent_{lo:g}_{hi:g}_stderr_loads"] = float(f.bootstrap_stderr)
        if sample_bootstrap:
            # Resample whole samples: loads of one sample are correlated.
            rng = np.random.default_rng(seed)
            samples = np.unique(ens.sample)
            v = ens.values[:, :, int(analysis.nearest_index(ens.x, 0.0))]
            rows = [np.flatnonzero(ens.sample == s) for s in samples]
            exps = []
            for _ in range(200):
                b = v[np.concatenate([rows[i] for i in rng.integers(0, len(samples), len(samples))])]
                rel = b.std(axis=0, ddof=1) / np.abs(b.mean(axis=0))
                exps.append(analysis.fit_power_law(ens.w, rel, lo, hi).exponent)
            out[f"exponent_{lo:g}_{hi:g}_stderr_samples"] = float(np.std(exps, ddof=1))
    p = analysis.plateau_table(ens, eps=0.05, x_values=[0.0]).row(0, named=True)
    out.update({"plateau_x0_delta_w_d": float(p["delta_w"]), "plateau_x0_w0_d": float(p["w0"]),
                "plateau_x0_range_d": [float(p["w_lo"]), float(p["w_hi"])]})
    far = np.abs(ens.x) >= 60.0
    out["far_tail_w4"] = float(mean[iw4][far].mean()) if far.any() else float("nan")
    out["min_mean_w4"] = float(mean[iw4].min())
    out["x_of_min_mean_w4_d"] = float(abs(ens.x[np.argmin(mean[iw4])]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cache")
    ap.add_argument("--n-samples", type=int, default=10)
    ap.add_argument("--n-loads", type=int, default=11)
    ap.add_argument("--F0", type=float, default=7.0)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    paths = sorted(glob.glob(os.path.join(a.cache, "samples-*", "sample_*.npz")))[: a.n_samples]
    samples = [granrs.Simulation.load(p) for p in paths]
    d = 1.5
    x_d, w_d = _grids(min(s.width for s in samples) / d / 2 - 0.5)
    paper, tops, ranges = [], [], []
    t_solve, n_solve, t_fact = 0.0, 0, 0.0
    for si, s in enumerate(samples):
        t0 = time.process_time()
        sol = LinearSolver(s)
        sol.stiffness()
        t_fact += time.process_time() - t0
        base = {"sample": si, "width": s.width, "F0": a.F0}
        for k, x in enumerate(load_positions(s.width, a.n_loads)):
            r = sol.point_load(float(x), F0=a.F0)
            paper.append({**base, "load": k, "x_load": float(x), "x_floor": r.x_floor, "dfz": r.dfz})
            ranges.append((r.relax["linear_range"] * a.F0, r.relax["first_event"].get("event", "")))
        ids = top_disks(s, d / 8)
        t0 = time.process_time()
        for k, disk in enumerate(ids):
            r = sol.load([disk], 0.0, -a.F0)
            tops.append({**base, "load": k, "x_load": float(s.positions[disk, 0]), "x_floor": r.x_floor,
                         "dfz": r.dfz})
        t_solve += time.process_time() - t0
        n_solve += len(ids)
        print(f"sample {si}: {len(ids)} top disks", flush=True)
    res = {"n_samples": len(samples),
           "cpu_s_per_sample_factorisation": t_fact / len(samples),
           "cpu_s_per_load": t_solve / n_solve}
    f_star = np.array([f for f, _ in ranges])
    events = [e for _, e in ranges]
    res["linear_range_paper_loads"] = {
        "n": int(len(f_star)), "median": float(np.median(f_star)),
        "quartiles": [float(np.quantile(f_star, 0.25)), float(np.quantile(f_star, 0.75))],
        "min": float(f_star.min()), "max": float(f_star.max()),
        "share_below": {f"{t:g}": float(np.mean(f_star < t)) for t in (0.01, 0.1, 1.0, 7.0)},
        "first_events": {e: events.count(e) for e in sorted(set(events))}}
    ens_paper = analysis.ensemble_from_table(table_of(paper, x_d, w_d, d))
    res["paper_11_loads"] = analyse(ens_paper, d)
    ens_tops = analysis.ensemble_from_table(table_of(tops, x_d, w_d, d), order="sample")
    res["every_top_disk"] = analyse(ens_tops, d, sample_bootstrap=True)
    # Correlation of sigma(x = 0, w = 4 <d>) between loads of one sample, by distance.
    iw4 = int(analysis.nearest_index(ens_tops.w, 4.0))
    ix0 = int(analysis.nearest_index(ens_tops.x, 0.0))
    v = ens_tops.values[:, iw4, ix0]
    resid = v - v.mean()
    xl = np.array([r["x_load"] for r in tops]) / d
    width = np.array([r["width"] for r in tops]) / d
    smp = np.array([r["sample"] for r in tops])
    bins = [0, 1, 2, 3, 5, 8, 11, 15, 20, 30, 45]
    corr = []
    for lo, hi in zip(bins, bins[1:]):
        num, den_a, den_b = 0.0, 0.0, 0.0
        for si in np.unique(smp):
            idx = np.flatnonzero(smp == si)
            dx = np.abs(xl[idx][:, None] - xl[idx][None, :])
            dx = np.minimum(dx, width[idx][0] - dx)
            m = (dx >= lo) & (dx < hi) & ~np.eye(len(idx), dtype=bool)
            ra, rb = np.broadcast_to(resid[idx][:, None], m.shape)[m], np.broadcast_to(resid[idx][None, :], m.shape)[m]
            num += float(np.sum(ra * rb))
            den_a += float(np.sum(ra * ra))
            den_b += float(np.sum(rb * rb))
        corr.append({"distance_d": [lo, hi], "correlation": num / np.sqrt(den_a * den_b) if den_a else float("nan")})
    res["every_top_disk"]["correlation_sigma_x0_w4"] = corr
    print(json.dumps(res, indent=1))
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()
