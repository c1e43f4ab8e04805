"""``python -m granrs reproduce``: the paper's job end to end.

1. an ensemble of samples, each loaded at ``n_loads`` positions (`granrs.ensemble`),
   plus the uniform vertical and 45° loads on the first samples;
2. the floor-stress responses coarse-grained on one shared grid of ``x`` (from the
   load) and ``w`` (tidy table, ``profiles.parquet``);
3. the analysis (plateaus, fits, fluctuations) and the paper's four figures;
4. every finding with its hierarchical error (`granrs.analysis.findings`: whole
   samples resampled, since the loads of one sample share its packing), and the
   same findings for sub-ensembles of 3, 6, 12, ... samples (``convergence.parquet``,
   ``convergence.png``), and ``moments.npz``: what the figures draw, in a small file
   (`granrs.analysis.EnsembleMoments`);
5. ``summary.json`` with the measured quantities and a log of where time went.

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
from ._util import atomic_write
from .ensemble import EnsembleSpec, response_table, run_ensemble
from .protocol import paper as _paper

#: The fewest samples of a run: the errors resample whole samples.
MIN_SAMPLES = 2

QUICK = dict(n_samples=6, n_loads=4, n_bulk=900, n_floor=40, uniform_samples=2)
#: The paper's ensemble (`granrs.protocol.PAPER`), with the uniform loads on 3 samples.
PAPER = {**{k: _paper.PAPER[k] for k in ("n_samples", "n_loads", "n_bulk", "n_floor")}, "uniform_samples": 3}


def _grids(half_width_d: float):
    """The shared grids: x every 1 <d> over the narrowest box, w from 0.1 to 20 <d>."""
    x_d = np.arange(-math.floor(half_width_d), math.floor(half_width_d) + 1e-9, 1.0)
    w_d = np.round(np.concatenate([np.arange(0.1, 5.0, 0.1), np.arange(5.0, 20.01, 0.25)]), 10)
    return x_d, w_d


def _write_parquet(table, path: Path) -> None:
    """Written whole or not at all (an interrupted run leaves no half file)."""
    with atomic_write(path) as fh:
        table.write_parquet(fh)


def _draw_figures(out: str, moments: str, uniform: str | None) -> None:
    """Figs. 1-4 from a run's ``moments.npz`` (and its uniform loads' table)."""
    import polars as pl

    from . import figures
    from .analysis import EnsembleMoments

    m = EnsembleMoments.load(moments)
    figures.all_figures(m, out, uniform=None if uniform is None else pl.read_parquet(uniform),
                        derivatives=m.derivatives)


class _BackgroundFigures:
    """Figs. 1-4 drawn in a worker process (`granrs.ensemble.process_pool`) from the
    run's moments while this process computes the errors: they need nothing of the
    analysis, and drawing them takes seconds that would otherwise add to the run. A
    worker that cannot start or fails leaves the drawing to `finish`, in this process."""

    def __init__(self, out: Path, uniform):
        self.out, self.uniform, self.pool, self.job = out, uniform, None, None
        try:
            from .ensemble import process_pool

            self.pool = process_pool(1)
            uni = None if uniform is None else str(out / "uniform_profiles.parquet")
            self.job = self.pool.submit(_draw_figures, str(out), str(out / "moments.npz"), uni)
        except Exception:  # no worker to be had: the figures are drawn here, in finish
            self.stop()

    def stop(self) -> None:
        """Stops the worker (after an error or a Ctrl-C in this process)."""
        if self.pool is not None:
            from .ensemble import stop_process_pool

            stop_process_pool(self.pool, grace_s=1.0)
            self.pool = None

    def finish(self, ens, derivatives) -> None:
        """Waits for the figures; draws them here if the worker could not."""
        from . import figures

        ok = False
        if self.job is not None:
            try:
                self.job.result()
                ok = True
            except Exception as e:  # the worker broke: draw them here instead
                import warnings

                warnings.warn(f"the figures' worker failed ({type(e).__name__}: {e}); drawing them here",
                              RuntimeWarning, stacklevel=2)
            finally:
                self.pool.shutdown()
                self.pool = None
        if not ok:
            figures.all_figures(ens, self.out, uniform=self.uniform, derivatives=derivatives)


def _with_size(base: dict, overrides: dict) -> dict:
    """The scene's ensemble with ``overrides``; the uniform loads stay on at most as
    many samples as there are."""
    spec = {**base, **overrides}
    if "uniform_samples" not in overrides:
        spec["uniform_samples"] = min(base["uniform_samples"], spec.get("n_samples", base["n_samples"]))
    return spec


def _linearity(pairs: list[tuple[dict, dict]], x_scene: np.ndarray, w: float) -> np.ndarray:
    """Per load answered at ``F0`` and ``F0/2``: ``max |σ(F0) − 2 σ(F0/2)| / max |σ(F0)|``
    of the floor stress at width ``w`` on the grid ``x_scene`` (from the load)."""
    from .cg import floor_stress_from_forces

    out = []
    for full, half in pairs:
        width = float(full["width"])
        xs = (float(full["x_load"]) + x_scene) % width
        s_full = floor_stress_from_forces(full["x_floor"], full["dfz"], width, xs, w)
        s_half = floor_stress_from_forces(half["x_floor"], half["dfz"], width, xs, w)
        out.append(float(np.abs(s_full - 2 * s_half).max() / np.abs(s_full).max()))
    return np.asarray(out)


_COST = ("steps", "disk_steps", "cpu_s")


def _ledger_entry(items: list[dict]) -> dict:
    """Sums of steps, disk-steps and CPU seconds over ``items``; a field that an entry
    lacks (made by an older version) is left out of its sum, and ``recorded`` counts
    the entries that hold all three."""
    out: dict = {"n": len(items)}
    for key in _COST:
        vals = [float(np.asarray(it[key]).reshape(())) for it in items if it.get(key) is not None]
        out[key] = (float(sum(vals)) if key == "cpu_s" else int(sum(vals))) if vals else None
    out["recorded"] = sum(all(it.get(k) is not None for k in _COST) for it in items)
    return out


def cost_ledger(reports: list[dict], responses: dict[str, list[dict]]) -> dict:
    """What the ensemble cost, from its cache entries (a run that found them cached
    reports the cost of making them): the samples' deposition and final relaxation,
    and each kind of load, each in steps, disk-steps (free disks integrated, summed
    over the steps) and CPU seconds of the process that made it (one thread per task).
    A linear response's factorisation is not in its loads' CPU. ``total`` is None for
    a field that some part did not record."""
    ledger = {
        "deposition": _ledger_entry([{"steps": r.get("deposition_steps"), "disk_steps": r.get("deposition_awake_disk_steps"),
                                      "cpu_s": r.get("timings", {}).get("deposition_cpu_s")} for r in reports]),
        "final_relaxation": _ledger_entry([{"steps": r.get("relax_steps"), "disk_steps": r.get("relax_awake_disk_steps"),
                                            "cpu_s": r.get("timings", {}).get("relaxation_cpu_s")} for r in reports]),
        "loads": {kind: _ledger_entry(rs) for kind, rs in responses.items()},
    }
    parts = [ledger["deposition"], ledger["final_relaxation"], *ledger["loads"].values()]
    ledger["total"] = {key: (None if any(p[key] is None for p in parts if p["n"])
                             else sum(p[key] or 0 for p in parts)) for key in _COST}
    return ledger


def reproduce(out: str | os.PathLike, quick: bool = False, executor=None, max_workers: int | None = None,
              cache_dir: str | os.PathLike | None = None, progress: bool | None = True, n_boot: int = 1000,
              boot_seed: int = 0, **overrides) -> dict:
    """Runs the job and writes the figures, ``profiles.parquet``, ``convergence.parquet``
    (+ ``convergence.png``) and ``summary.json`` into ``out``; returns the summary.
    ``overrides`` change `EnsembleSpec` fields (``n_samples``, ``n_loads``, ``F0``,
    ``seed0``; ``response="linear"``: every load is the linear response of its sample at
    rest, `granrs.linear`, instead of a relaxed DEM load). ``n_boot`` replicates of the
    hierarchical bootstrap (``boot_seed``: its seed) give every error."""
    import polars as pl

    from . import figures
    from ._util import progress_bar
    from .analysis.findings import FindingsSpec, findings, findings_vs_samples, resampling_scheme

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = EnsembleSpec(**_with_size(QUICK if quick else PAPER, overrides))
    if spec.n_samples < MIN_SAMPLES:
        raise ValueError(f"n_samples = {spec.n_samples}: the errors resample whole samples, so at least "
                         f"{MIN_SAMPLES} are needed")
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
    _write_parquet(table, out / "profiles.parquet")
    uni = response_table(run, x_d, w_d, kind="uniform", d=d)
    angles = {k: ("vertical" if a == 90.0 else "oblique") for k, a in enumerate(spec.uniform_angles)}
    uni = uni.with_columns(pl.col("load").replace_strict(angles, return_dtype=pl.Utf8).alias("kind"))
    _write_parquet(uni, out / "uniform_profiles.parquet")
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
    # What the figures draw, small enough to keep (the table is 16 MB per 110 loads); the
    # four figures are drawn from it in a process of their own while the errors run.
    analysis.EnsembleMoments.from_ensemble(ens, derivatives=(d1, d2)).save(out / "moments.npz")
    figs = _BackgroundFigures(out, uni if uni.height else None)
    try:
        mean = ens.mean()
        in_conv = (ens.w >= 1) & (ens.w <= 8)
        conv = analysis.convolution_check(ens.x, ens.w[in_conv], mean[in_conv])
        fspec = FindingsSpec.for_ensemble(ens)
        # findings resamples each scheme's findings on its own n_boot replicates
        schemes = {resampling_scheme(n) for n in fspec.names()}
        bar = progress_bar(progress, n_boot * len(schemes), "errors", "replicate")
        est = findings(ens, fspec, n_boot=n_boot, seed=boot_seed, progress=None if bar is None else bar.update)
        if bar is not None:
            bar.close()
        # For comparison, labelled as such: the errors if the N_e loads were independent.
        iid_names = ["W_d", "exponent_0.1_10", "delta_w_d@0"]
        iid = analysis.hierarchical_bootstrap(np.arange(ens.n_e), fspec.statistic(ens, only=iid_names),
                                              n_boot=max(2, n_boot // 2), seed=boot_seed)
        gfit = analysis.fit_gaussian(ens.x, mean[int(analysis.nearest_index(ens.w, fspec.w_fit))])
        plateaus = analysis.plateau_table(ens, eps=fspec.eps, x_values=list(fspec.x_plateau))
        pl_records = []
        for xv, r in zip(fspec.x_plateau, plateaus.iter_rows(named=True)):
            e = est[f"delta_w_d@{xv:g}"]
            pl_records.append({"x_d": float(r["x"]), "delta_w_d": float(r["delta_w"]), "delta_w_d_stderr": e.stderr,
                               "delta_w_d_ci95": list(e.ci95), "w0_d": float(r["w0"]), "w_lo_d": float(r["w_lo"]),
                               "w_hi_d": float(r["w_hi"])})
        log["analysis_s"] = time.perf_counter() - t0

        # linearity: the response to F0/2, doubled, against the response to F0, on the
        # first load of every sample; resampled by samples like everything else
        t0 = time.perf_counter()
        full = {(r["sample"], r["load"]): r for r in point}
        half = run.responses("half")
        pairs = [(full[(h["sample"], h["load"])], h) for h in half]
        lin = _linearity(pairs, x_scene, 2.0 * d)
        lin_groups = np.array([h["sample"] for h in half])
        if len(np.unique(lin_groups)) >= 2:
            lin_est = analysis.hierarchical_bootstrap(lin_groups, lambda i: lin[i].mean(), n_boot=n_boot,
                                                      seed=boot_seed)["value"]
        else:
            lin_est = analysis.Estimate(float(lin.mean()) if lin.size else float("nan"), float("nan"),
                                        (float("nan"), float("nan")), 0)
        log["linearity_check_s"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        conv_only = ["W_d", "exponent_0.1_10", "exponent_0.1_1", "exponent_1_10", "delta_w_d@0",
                     *(f"tail_mean_{t:g}" for t in fspec.tail_from), "tail_min", "tail_min_x_d"]
        conv_table = findings_vs_samples(ens, fspec, n_boot=max(2, n_boot // 4), seed=boot_seed, only=conv_only)
        _write_parquet(conv_table, out / "convergence.parquet")
        figures.convergence_figure(conv_table, path=out / "convergence.png")
    except BaseException:
        figs.stop()
        raise
    figs.finish(ens, derivatives=(d1, d2))
    log["figures_s"] = time.perf_counter() - t0

    t = run.timings
    expo = est["exponent_0.1_10"]
    summary = {
        "n_bulk": spec.n_bulk,
        "n_floor": spec.n_floor,
        "width_d": float(np.mean(widths) / d),
        "height_d": float(np.mean([r.get("height_d", float("nan")) for r in reports])),
        "n_samples": spec.n_samples,
        "n_loads_per_sample": spec.n_loads,
        "n_e": len(point),
        "F0": spec.F0,
        "seed": spec.seed0,
        "response_integral_rel_error": float(abs(integrals.mean() - spec.F0) / spec.F0),
        "gaussian_fit_W_d": est["W_d"].value,
        "gaussian_fit_W_d_stderr": est["W_d"].stderr,
        "gaussian_fit_W_d_ci95": list(est["W_d"].ci95),
        "gaussian_fit_W_d_fit_only_stderr": float(gfit.W_err),
        "gaussian_fit_w_d": float(ens.w[int(analysis.nearest_index(ens.w, fspec.w_fit))]),
        "convolution_W0_d": est["W0_d"].value,
        "convolution_W0_d_stderr": est["W0_d"].stderr,
        "convolution_max_rel_dev": float(conv.max_abs_rel_dev),
        "fluctuation_exponent": expo.value,
        "fluctuation_exponent_stderr": expo.stderr,
        "fluctuation_exponent_ci95": list(expo.ci95),
        "fluctuation_fit_w_range_d": [0.1, 10.0],
        "fluctuation_exponent_by_range": [
            {"w_min_d": lo, "w_max_d": hi, "exponent": est[f"exponent_{lo:g}_{hi:g}"].value,
             "stderr": est[f"exponent_{lo:g}_{hi:g}"].stderr, "ci95": list(est[f"exponent_{lo:g}_{hi:g}"].ci95)}
            for lo, hi in fspec.exponent_ranges
        ],
        "plateau": pl_records,
        "tail": {
            "w_d": fspec.w_tail,
            "mean_beyond": [{"x_d": tf, **est[f"tail_mean_{tf:g}"].to_dict()} for tf in fspec.tail_from],
            "min": est["tail_min"].to_dict(),
            "min_x_d": est["tail_min_x_d"].to_dict(),
        },
        "linearity_rel_error": lin_est.value,
        "linearity_rel_error_stderr": lin_est.stderr,
        "linearity_rel_error_ci95": list(lin_est.ci95),
        "linearity_loads": int(lin.size),
        "estimates": {**{k: e.to_dict() for k, e in est.items()}, "linearity": lin_est.to_dict()},
        "load_level_errors": {
            "note": ("standard errors of a bootstrap over the N_e loads as if they were independent: too small, "
                     "since the loads of a sample share its packing; for comparison only"),
            **{k: e.stderr for k, e in iid.items()},
        },
        "errors": {
            "stderr": ("hierarchical: the spread (half the central 68.3%) of bootstrap replicates that draw whole "
                       "samples with replacement, each with all its loads (the plateau widths: each with its loads "
                       "drawn again), times sqrt(S/(S-1))"),
            "ci95": "the expanded percentile interval of the same replicates (Hesterberg 2015)",
            "components": ("between_samples_sd and within_sample_sd: per-load standard deviations, so that "
                           "stderr ~ sqrt(between^2/S + within^2/N_e)"),
            "n_boot": n_boot,
            "seed": boot_seed,
        },
        "cost": cost_ledger(reports, {"point": point, "half": half, "uniform": run.responses("uniform")}),
        "point_load_steps_median": float(np.median(t["point_steps"])) if t["point_steps"] else None,
        "time_log_s": {
            **log,
            "prepare_per_sample_median_s": float(np.median(t["prepare_s"])) if t["prepare_s"] else None,
            "point_load_median_s": float(np.median(t["point_s"])) if t["point_s"] else None,
            "loads_total_s": float(np.sum(t["point_s"]) + np.sum(t["uniform_s"]) + np.sum(t.get("half_s", []))),
            "workers": max_workers or os.cpu_count(),
        },
        "quick": bool(quick),
        "response": spec.response,
        "sliding": spec.load_kw.get("sliding", "consistent") if spec.response == "linear" else None,
    }
    summary["wall_time_s"] = time.perf_counter() - t_start
    with atomic_write(out / "summary.json") as fh:
        fh.write(json.dumps(summary, indent=2).encode())
    return summary
