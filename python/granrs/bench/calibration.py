"""Are the stated errors right? ``python -m granrs bench calibration [--quick] --out DIR``.

It runs ``K`` independent ensembles of the same job (disjoint seeds: ensemble ``k``
deposits samples ``seed + k S`` ... ``seed + k S + S − 1``), computes every finding of
each with its hierarchical error (`granrs.analysis.findings`), and compares, per
quantity, the spread of the ``K`` estimates with the errors they state:

- ``spread``: the standard deviation of the ``K`` estimates (``ddof = 1``);
- ``mean_stderr``: the mean stated standard error;
- ``ratio = spread / mean_stderr``: the z-score standard deviation the mean stated
  error gives. It is 1 when the errors are right; from ``K`` ensembles it scatters
  by about ``1/√(2(K − 1))`` (0.27 for ``K = 8``);
- ``z_sd``: the standard deviation of the ensembles' own z-scores
  ``z_k = (Q_k − Q̄)/se_k``, ``√(Σ z_k² / (K − 1))``. Each ``se_k`` comes from ``S``
  samples and scatters itself, so even right errors give about ``√((S − 1)/(S − 3))``
  (a Student t with ``S − 1`` degrees of freedom: 1.29 for ``S = 6``);
- ``z_sd_if_independent``: the same with the errors of a bootstrap over loads, as
  if every load were independent (the errors granrs stated before): for the
  quantities where they are computed.

Scenes: the default is the quick job of ``python -m granrs reproduce --quick`` (6
samples x 4 point loads of 900 disks on 40 floor disks), ``K = 8``; ``--quick`` a
tiny one (4 samples x 3 loads of 150 disks on 16), for a smoke test in seconds.
Everything is cached (``--cache``, default ``OUT/cache``): a larger ``K`` reuses the
ensembles already run. Writes ``calibration.parquet`` (one row per ensemble and
quantity) and ``calibration.json`` (the table printed).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

__all__ = ["SCENES", "bench_calibration", "calibration_table"]

#: The ensembles: the reproduce job's quick scene, and a tiny one.
SCENES = {
    "default": dict(n_samples=6, n_loads=4, n_bulk=900, n_floor=40),
    "quick": dict(n_samples=4, n_loads=3, n_bulk=150, n_floor=16),
}
#: The quantities whose errors as if the loads were independent are also computed.
IID = ("W_d", "exponent_0.1_10", "delta_w_d@0")


def calibration_table(rows):
    """Per quantity: ``K``, the mean estimate, ``spread``, ``mean_stderr``,
    ``ratio = spread / mean_stderr``, ``z_sd`` and ``z_sd_if_independent`` (see the
    module doc) from the per-ensemble rows (``quantity, value, stderr,
    stderr_if_independent``)."""
    import polars as pl

    t = pl.DataFrame(rows) if not isinstance(rows, pl.DataFrame) else rows
    out = []
    for q in t["quantity"].unique(maintain_order=True).to_list():
        s = t.filter((pl.col("quantity") == q) & pl.col("value").is_finite() & pl.col("stderr").is_finite()
                     & (pl.col("stderr") > 0))
        k = s.height
        if k < 3:
            continue
        v, se = s["value"].to_numpy(), s["stderr"].to_numpy()
        z = (v - v.mean()) / se
        rec = {"quantity": q, "K": k, "mean": float(v.mean()), "spread": float(v.std(ddof=1)),
               "mean_stderr": float(se.mean()), "ratio": float(v.std(ddof=1) / se.mean()),
               "z_sd": float(math.sqrt(np.sum(z**2) / (k - 1)))}
        iid = s["stderr_if_independent"].to_numpy()
        if np.all(np.isfinite(iid)) and np.all(iid > 0):
            zi = (v - v.mean()) / iid
            rec["z_sd_if_independent"] = float(math.sqrt(np.sum(zi**2) / (k - 1)))
        else:
            rec["z_sd_if_independent"] = float("nan")
        out.append(rec)
    return pl.DataFrame(out)


def bench_calibration(out: str | os.PathLike = "out_calibration", quick: bool = False, n_ensembles: int = 8,
                      seed: int = 0, n_boot: int = 1000, cache_dir: str | os.PathLike | None = None,
                      max_workers: int | None = None, progress: bool | None = True):
    """Runs the calibration (module doc), prints its table and writes
    ``calibration.parquet`` and ``calibration.json`` into ``out``; returns the table."""
    import polars as pl

    from .. import analysis
    from ..analysis.findings import FindingsSpec, findings
    from ..ensemble import EnsembleSpec, process_pool, response_table, run_ensemble
    from ..protocol import paper as _paper
    from ..reproduce import _grids
    from .engine import machine

    if int(n_ensembles) != n_ensembles or n_ensembles < 3:
        raise ValueError(f"n_ensembles = {n_ensembles!r}: must be an integer >= 3")
    if int(n_boot) != n_boot or n_boot < 2:
        raise ValueError(f"n_boot = {n_boot!r}: must be an integer >= 2")
    scene = SCENES["quick" if quick else "default"]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(cache_dir) if cache_dir is not None else out / "cache"
    r_min, r_max = _paper.radii_range(None, _paper.PAPER["r_max"])
    d = r_min + r_max
    rows = []
    t0 = time.perf_counter()
    ex = process_pool(max_workers or os.cpu_count() or 1)
    try:
        for k in range(int(n_ensembles)):
            spec = EnsembleSpec(**scene, seed0=seed + k * scene["n_samples"], uniform_samples=0, linearity_loads=0)
            run = run_ensemble(spec, cache, executor=ex, progress=progress)
            width = min(run.sample(s).width for s in range(spec.n_samples))
            x_d, w_d = _grids(width / d / 2 - 0.5)
            ens = analysis.ensemble_from_table(response_table(run, x_d, w_d, d=d))
            fspec = FindingsSpec.for_ensemble(ens)
            est = findings(ens, fspec, n_boot=n_boot, seed=k, components=())
            iid = analysis.hierarchical_bootstrap(np.arange(ens.n_e), fspec.statistic(ens, only=list(IID)),
                                                  n_boot=n_boot, seed=k)
            for q, e in est.items():
                rows.append({"ensemble": k, "seed0": spec.seed0, "quantity": q, "value": e.value,
                             "stderr": e.stderr, "ci95_lo": e.ci95[0], "ci95_hi": e.ci95[1],
                             "stderr_if_independent": iid[q].stderr if q in iid else float("nan")})
    finally:
        ex.shutdown(cancel_futures=True)
    per = pl.DataFrame(rows)
    per.write_parquet(out / "calibration.parquet")
    table = calibration_table(per)
    info = {"machine": machine(), "scene": scene, "n_ensembles": int(n_ensembles), "seed": seed, "n_boot": n_boot,
            "wall_s": time.perf_counter() - t0, "table": table.to_dicts()}
    (out / "calibration.json").write_text(json.dumps(info, indent=2))
    S = scene["n_samples"]
    expect = math.sqrt((S - 1) / (S - 3)) if S > 3 else float("nan")
    print(f"calibration: {n_ensembles} ensembles of {S} samples x {scene['n_loads']} loads "
          f"({scene['n_bulk']} disks on {scene['n_floor']}), {n_boot} replicates each; {info['machine']}")
    print(f"ratio = spread / mean stated error: 1 +- {1 / math.sqrt(2 * (n_ensembles - 1)):.2f} when the errors "
          f"are right; z_sd (each ensemble's own error): about {expect:.2f} with {S} samples")
    print(f"{'quantity':<18}{'mean':>10}{'spread':>10}{'stderr':>10}{'ratio':>8}{'z_sd':>8}{'z_sd iid':>10}")
    for r in table.iter_rows(named=True):
        print(f"{r['quantity']:<18}{r['mean']:>10.4g}{r['spread']:>10.3g}{r['mean_stderr']:>10.3g}"
              f"{r['ratio']:>8.2f}{r['z_sd']:>8.2f}{r['z_sd_if_independent']:>10.2f}")
    print(f"wrote calibration.parquet, calibration.json into {out.resolve()}")
    return table
