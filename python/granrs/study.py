"""``python -m granrs study protocol``: what the deposition protocol and the load
size do to the packings and to the paper's findings.

For each deposition protocol (`PROTOCOLS`: `granrs.prepare_sample` keywords) an
ensemble of ``n_samples`` samples, each loaded at ``n_loads`` positions, at each
load size of `LOADS` (``<m> g``), plus the reference load `REFERENCE` on the first
``n_reference`` samples and the linear response of every sample at rest (the row
``F0 = 0``, `granrs.linear_response`) (`granrs.ensemble.run_ensemble`: cached and
parallel). One row of ``protocols.parquet`` per protocol and load size with

- the packing: ``packing_fraction``, ``coordination`` (without rattlers),
  ``coordination_all``, ``rattler_fraction``, ``near_coulomb_fraction``,
  ``weak_fraction``, ``fn_moment2`` (`granrs.protocol.force_measures`), ``nu``
  (`granrs.protocol.poisson_ratio`, on ``n_nu`` samples), ``height_d``,
  ``width_d``;
- what the load does: ``sliding_fraction`` (contacts sliding in the loaded state,
  over the contacts before), ``opened``, ``closed``, ``slid`` (per load,
  `granrs.protocol.contact_changes`);
- the findings: ``W_d`` (Gaussian fit of the mean response at ``w = <d>``),
  ``exponent_0.1_1`` and ``exponent_1_10`` (``Δσ/σ ∝ w^p`` at ``x = 0`` over those
  ranges of ``w/<d>``), ``tail_min`` and ``tail_min_x_d`` (minimum of the mean
  response at ``w = 4 <d>``, in ``F0/l``, and its ``|x|``), ``linearity`` (mean over
  the loads shared with the reference of the relative L2 distance between the
  floor-force responses per unit load, ``||Δf/F0 - Δf_ref/F_ref|| / ||Δf_ref/F_ref||``);
- the elastic layer of the protocol's own ``nu`` and mean height on a bonded and
  on a frictionless base, smoothed at ``w = 4 <d>``: ``elastic_bonded_min``,
  ``elastic_bonded_min_x_d`` and the same for ``frictionless``;
- costs: ``prepare_cpu_s`` (median CPU seconds per sample), ``load_wall_s``.

Errors (``*_err``) are bootstrap standard errors: realizations resampled for the
ensemble quantities, samples for the per-sample ones, loads for the per-load ones.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from . import analysis
from ._util import atomic_write
from .ensemble import EnsembleSpec, process_pool, response_table, run_ensemble, stop_process_pool

__all__ = ["PROTOCOLS", "LOADS", "REFERENCE", "SCALES", "study_protocols", "protocol_figure", "curves_figure",
           "markdown_table"]

#: The deposition protocols compared: name -> (what it is, `granrs.prepare_sample` keywords).
#: Lengths in ``R_max`` (``<d> = 1.5``).
PROTOCOLS: dict[str, tuple[str, dict]] = {
    "gentle": ("layers released 0.05 <d> above the surface under each grain (the default)", {}),
    "pile": ("layers released 2 <d> above the current top of the pile", {"release": "pile", "drop_gap": 3.0}),
    "paper": ("a rain of 0.2 grains per sqrt(<d>/g) and per <d> of width released above the final "
              "height of the system (the paper's literal reading)",
              {"release": "system", "feed": "rain", "rain_rate": 0.2}),
    "mu0": ("the default layers deposited without friction, mu = 0.5 set before the final relaxation",
            {"mu_dep": 0.0}),
}
#: Load sizes of the table, in ``<m> g``.
LOADS = (1.0, 7.0)
#: The reference load of the ``linearity`` column (``<m> g``).
REFERENCE = 0.1
#: Scenes: bulk and floor disks, samples, loads per sample, samples of the
#: reference load and of the Poisson ratio.
SCALES = {
    "quick": dict(n_bulk=150, n_floor=12, n_samples=2, n_loads=3, n_reference=2, n_nu=1),
    "mid": dict(n_bulk=1200, n_floor=80, n_samples=10, n_loads=11, n_reference=3, n_nu=3),
    "paper": dict(n_bulk=3600, n_floor=160, n_samples=10, n_loads=11, n_reference=3, n_nu=3),
}
_BOOT = 200
_W_TAIL = 4.0


def _nu_task(sample_path: str, out_path: str, F0: float) -> dict:
    """Poisson ratio of one cached sample (cached as JSON beside it)."""
    from .protocol import poisson_ratio
    from .simulation import Simulation

    p = Path(out_path)
    if p.exists():
        return json.loads(p.read_text())
    r = poisson_ratio(Simulation.load(sample_path), F0=F0)
    with atomic_write(p) as fh:
        fh.write(json.dumps(r).encode())
    return r


def _boot_err(values: np.ndarray, stat, rng: np.random.Generator, n: int = _BOOT) -> float:
    """Bootstrap standard error of ``stat`` over the first axis of ``values``."""
    values = np.asarray(values)
    if len(values) < 2:
        return float("nan")
    out = [stat(values[rng.integers(0, len(values), len(values))]) for _ in range(n)]
    return float(np.nanstd(out, ddof=1))


def _grids(width_d: float):
    x_d = np.arange(-math.floor(width_d / 2 - 0.5), math.floor(width_d / 2 - 0.5) + 1e-9, 1.0)
    w_d = np.round(np.concatenate([np.arange(0.1, 5.0, 0.1), np.arange(5.0, 10.01, 0.25)]), 10)
    return x_d, w_d


def _findings(ens, rng) -> dict:
    """W, exponents and the tail of one ensemble (rows of realizations)."""
    out = {}
    mean = ens.mean()
    iw1 = int(analysis.nearest_index(ens.w, 1.0))
    g = analysis.fit_gaussian(ens.x, mean[iw1])
    out["W_d"], out["W_d_err"] = float(g.W), float(g.W_err)
    for lo, hi in ((0.1, 1.0), (1.0, 10.0)):
        try:
            f = analysis.fluctuation_exponent(ens, x=0.0, w_min=lo, w_max=hi, bootstrap=_BOOT, seed=0)
            e, err = float(f.exponent), float(f.bootstrap_stderr)
        except ValueError:
            e, err = float("nan"), float("nan")
        out[f"exponent_{lo:g}_{hi:g}"], out[f"exponent_{lo:g}_{hi:g}_err"] = e, err
    iw4 = int(analysis.nearest_index(ens.w, _W_TAIL))
    v = ens.values[:, iw4, :]
    m = v.mean(axis=0)
    out["tail_min"] = float(m.min())
    out["tail_min_x_d"] = float(abs(ens.x[int(np.argmin(m))]))
    out["tail_min_err"] = _boot_err(v, lambda b: b.mean(axis=0).min(), rng)
    out["tail_min_x_d_err"] = _boot_err(v, lambda b: abs(ens.x[int(np.argmin(b.mean(axis=0)))]), rng)
    return out


def _curves(ens, name: str, F0: float):
    """The curves behind the findings: ``Δσ/σ`` at ``x = 0`` against ``w`` and the mean
    response at ``w = 4 <d>`` against ``x`` (long table: protocol, F0, curve, t, y)."""
    import polars as pl

    ix = int(analysis.nearest_index(ens.x, 0.0))
    rel = ens.std()[:, ix] / np.abs(ens.mean()[:, ix])
    iw4 = int(analysis.nearest_index(ens.w, _W_TAIL))
    m = ens.mean()[iw4]
    return pl.DataFrame({
        "protocol": [name] * (len(ens.w) + len(ens.x)), "F0": [F0] * (len(ens.w) + len(ens.x)),
        "curve": ["rel_std_x0"] * len(ens.w) + ["mean_w4"] * len(ens.x),
        "t": np.concatenate([ens.w, ens.x]), "y": np.concatenate([rel, m]),
    })


def _elastic_floor(x, nu: float, h_d: float, l_d: float, base: str) -> np.ndarray:
    """The elastic layer's floor response (F0/l) at ``x``, coarse grained like the DEM
    data: its stress on the base, as forces 0.25 <d> wide, through the floor stress's
    Gaussian at w = 4 <d>."""
    from .analysis.elastic import elastic_response
    from .cg import floor_stress_from_forces

    dx = 0.25
    xs = np.arange(-l_d / 2, l_d / 2, dx)
    sigma = elastic_response(xs, h=h_d, width=l_d, base=base, nu=nu) * l_d
    return floor_stress_from_forces(xs, -sigma * dx, l_d, x, _W_TAIL)


def _elastic(nu: float, h_d: float, l_d: float) -> dict:
    """Minimum of `_elastic_floor` on both bases, and its |x|."""
    out = {}
    xs = np.arange(-l_d / 2, l_d / 2, 0.25)
    for base in ("bonded", "frictionless"):
        if not np.isfinite(nu) or not -1 < nu < 1:
            out[f"elastic_{base}_min"] = out[f"elastic_{base}_min_x_d"] = float("nan")
            continue
        s = _elastic_floor(xs, nu, h_d, l_d, base)
        out[f"elastic_{base}_min"] = float(s.min())
        out[f"elastic_{base}_min_x_d"] = float(abs(xs[int(np.argmin(s))]))
    return out


def _per_sample(run, n_samples: int) -> dict[str, np.ndarray]:
    from .protocol import force_measures, rattlers

    cols: dict[str, list] = {k: [] for k in ("packing_fraction", "coordination", "coordination_all",
                                             "rattler_fraction", "near_coulomb_fraction", "weak_fraction",
                                             "fn_moment2", "height_d", "width_d", "prepare_cpu_s",
                                             "impact_speed_mean")}
    for s in range(n_samples):
        sim = run.sample(s)
        rep = sim.metadata.get("sample", {})
        fm = force_measures(sim)
        free = ~sim.fixed
        for k in ("packing_fraction", "coordination", "coordination_all", "height_d", "width_d"):
            cols[k].append(float(rep.get(k, float("nan"))))
        cols["rattler_fraction"].append(float(rattlers(sim)[free].mean()))
        for k in ("near_coulomb_fraction", "weak_fraction", "fn_moment2"):
            cols[k].append(fm[k])
        cols["prepare_cpu_s"].append(float(rep.get("cpu_s", float("nan"))))
        cols["impact_speed_mean"].append(float(rep.get("impact_speed_mean", float("nan"))))
    return {k: np.asarray(v) for k, v in cols.items()}


def _linearity(resp: list[dict], F0: float, ref: dict, F_ref: float) -> np.ndarray:
    """Per load shared with the reference: relative L2 distance of the responses per unit load."""
    out = []
    for r in resp:
        key = (int(r["sample"]), int(r["load"]))
        if key in ref:
            a, b = np.asarray(r["dfz"]) / F0, np.asarray(ref[key]) / F_ref
            out.append(float(np.linalg.norm(a - b) / np.linalg.norm(b)))
    return np.asarray(out)


def study_protocols(
    out: str | os.PathLike,
    quick: bool = False,
    protocols: list[str] | None = None,
    scale: str | None = None,
    cache_dir: str | os.PathLike | None = None,
    max_workers: int | None = None,
    progress: bool | None = True,
    seed0: int = 0,
    **scale_overrides,
):
    """Runs the protocol study and writes ``protocols.parquet`` and ``protocols.png``
    into ``out``; returns the table (polars). ``scale``: a key of `SCALES` (default
    ``"quick"`` with ``quick``, else ``"mid"``); ``scale_overrides`` change its entries;
    ``protocols``: names of `PROTOCOLS` (default all); ``seed0``: the first sample's
    seed (the samples are seeds ``seed0, ..., seed0 + n_samples - 1``; a larger
    ``n_samples`` on the same cache reuses what is there).

    Ctrl-C stops the study's worker pool and leaves no claim or temporary file in the
    cache (`granrs.ensemble.stop_process_pool`); the finished entries stay."""
    import polars as pl

    t_start = time.perf_counter()
    scale = ("quick" if quick else "mid") if scale is None else scale
    if scale not in SCALES:
        raise ValueError(f"scale = {scale!r}: expected one of {', '.join(map(repr, SCALES))}")
    sc = {**SCALES[scale], **scale_overrides}
    names = list(PROTOCOLS) if protocols is None else list(protocols)
    for n in names:
        if n not in PROTOCOLS:
            raise ValueError(f"protocol {n!r}: expected one of {', '.join(map(repr, PROTOCOLS))}")
    if not 1 <= sc["n_reference"] <= sc["n_samples"] or not 1 <= sc["n_nu"] <= sc["n_samples"]:
        raise ValueError(f"n_reference = {sc['n_reference']}, n_nu = {sc['n_nu']}: must be in [1, n_samples]")
    if isinstance(seed0, bool) or int(seed0) != seed0 or seed0 < 0:
        raise ValueError(f"seed0 = {seed0!r}: must be an integer >= 0")
    seed0 = int(seed0)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(cache_dir) if cache_dir is not None else out / "cache"
    rng = np.random.default_rng(0)
    rows = []
    curves = []
    ex = process_pool(max_workers or os.cpu_count() or 1)   # fresh workers: see its doc
    try:
        for name in names:
            kw = PROTOCOLS[name][1]
            # no F0/2 loads (linearity_loads=0): the study measures linearity against REFERENCE
            base = dict(n_bulk=sc["n_bulk"], n_floor=sc["n_floor"], n_loads=sc["n_loads"], uniform_samples=0,
                        linearity_loads=0, seed0=seed0, prepare_kw=kw)
            specs = {REFERENCE: EnsembleSpec(n_samples=sc["n_reference"], F0=REFERENCE, **base)}
            specs.update({F: EnsembleSpec(n_samples=sc["n_samples"], F0=F, **base) for F in LOADS})
            # The linear response (F0 -> 0): one per unit load, in the row F0 = 0.
            specs[0.0] = EnsembleSpec(n_samples=sc["n_samples"], F0=1.0, response="linear", **base)
            runs = {}
            t0 = time.perf_counter()
            # The largest load first: it prepares every sample, the others reuse them.
            for F in sorted(specs, reverse=True):
                runs[F] = run_ensemble(specs[F], cache, executor=ex, progress=progress)
            wall = time.perf_counter() - t0
            big = runs[max(LOADS)]
            samples = _per_sample(big, sc["n_samples"])
            sample_dir = big.cache.parent / f"samples-{big.spec.sample_key()}"
            nu_seeds = range(seed0, seed0 + sc["n_nu"])
            nus = list(ex.map(_nu_task,
                              [str(sample_dir / f"sample_{s:04d}.npz") for s in nu_seeds],
                              [str(sample_dir / f"nu_{s:04d}.json") for s in nu_seeds],
                              [max(LOADS)] * sc["n_nu"]))
            nu = np.array([r["nu"] for r in nus])
            common = {"protocol": name, "n_bulk": sc["n_bulk"], "n_floor": sc["n_floor"],
                      "n_samples": sc["n_samples"]}
            for k, v in samples.items():
                common[k] = float(np.nanmean(v))
                common[f"{k}_err"] = _boot_err(v, np.nanmean, rng)
            common["nu"] = float(nu.mean())
            common["nu_err"] = float(nu.std(ddof=1) / np.sqrt(len(nu))) if len(nu) > 1 else float("nan")
            common.update(_elastic(common["nu"], common["height_d"], common["width_d"]))
            ref = {(int(r["sample"]), int(r["load"])): r["dfz"] for r in runs[REFERENCE].responses("point")}
            x_d, w_d = _grids(float(np.min(samples["width_d"])))
            for F in sorted(specs):
                run = runs[F]
                resp = run.responses("point")
                ens = analysis.ensemble_from_table(response_table(run, x_d, w_d))
                row = {**common, "F0": float(F), "n_e": len(resp), **_findings(ens, rng)}
                curves.append(_curves(ens, name, float(F)))
                nb = np.array([float(r.get("n_before", np.nan)) for r in resp])
                for k in ("opened", "closed", "slid", "sliding"):
                    v = np.array([float(r.get(f"n_{k}", np.nan)) for r in resp])
                    name_k = "sliding_fraction" if k == "sliding" else k
                    vals = v / nb if k == "sliding" else v
                    if np.all(np.isnan(vals)):      # a linear response opens, closes, slides nothing
                        row[name_k] = row[f"{name_k}_err"] = float("nan")
                        continue
                    row[name_k] = float(np.nanmean(vals))
                    row[f"{name_k}_err"] = _boot_err(vals, np.nanmean, rng)
                lin = _linearity(resp, run.spec.F0, ref, REFERENCE)
                row["linearity"] = float(lin.mean()) if len(lin) else float("nan")
                row["linearity_err"] = _boot_err(lin, np.mean, rng) if len(lin) else float("nan")
                row["load_wall_s"] = float(np.median([float(r["wall_s"]) for r in resp]))
                row["converged_fraction"] = float(np.mean([bool(r["converged"]) for r in resp]))
                row["protocol_wall_s"] = wall
                rows.append(row)
    except KeyboardInterrupt:
        stop_process_pool(ex, cache)
        raise
    finally:
        ex.shutdown(cancel_futures=True)
    first = ["protocol", "F0", "packing_fraction", "coordination", "sliding_fraction", "nu", "W_d",
             "exponent_0.1_1", "exponent_1_10", "tail_min", "tail_min_x_d", "linearity"]
    table = pl.DataFrame(rows)
    table = table.select(first + [c for c in table.columns if c not in first])
    table.write_parquet(out / "protocols.parquet")
    protocol_figure(table, out / "protocols.png")
    curve_table = pl.concat(curves)
    curve_table.write_parquet(out / "protocol_curves.parquet")
    curves_figure(curve_table, table, out / "protocol_curves.png")
    (out / "protocols.json").write_text(json.dumps(
        {"scale": scale, **sc, "seed0": seed0, "protocols": {n: PROTOCOLS[n][0] for n in names}, "loads": list(LOADS),
         "reference": REFERENCE, "wall_s": time.perf_counter() - t_start}, indent=1))
    return table


def protocol_figure(table, path: str | os.PathLike) -> None:
    """Exponents, tail minimum and linearity against the load, one line per protocol."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    panels = (("exponent_0.1_1", "exponent, 0.1 < w/<d> < 1"), ("exponent_1_10", "exponent, 1 < w/<d> < 10"),
              ("tail_min", "min of mean response, w = 4 <d> (F0/l)"), ("linearity", "linearity vs F0 = 0.1"))
    for ax, (col, label) in zip(axes, panels):
        for name in table["protocol"].unique(maintain_order=True):
            t = table.filter(table["protocol"] == name).sort("F0")
            ax.errorbar(t["F0"].to_numpy(), t[col].to_numpy(), yerr=t[f"{col}_err"].to_numpy(), marker="o",
                        capsize=3, label=name)
        if col.startswith("exponent"):
            ax.axhline(-2 / 3, color="k", ls=":", lw=1, label="-2/3")
        if col == "tail_min":
            ax.axhline(0.0, color="k", ls=":", lw=1)
        ax.set_xscale("symlog", linthresh=0.1)
        ax.set_xlim(-0.03, 12.0)
        ax.set_xlabel("F0 (<m>g)")
        ax.set_title(label, fontsize=9)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def curves_figure(curves, table, path: str | os.PathLike, F0: float = 7.0) -> None:
    """Left: ``Δσ/σ`` at ``x = 0`` against ``w`` (log-log, with a ``w^(-2/3)`` guide);
    right: the mean response at ``w = 4 <d>`` against ``x``, with each protocol's
    elastic layer (bonded base, its own ``nu`` and height) dashed; at load ``F0``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import polars as pl

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.2))
    for k, name in enumerate(curves["protocol"].unique(maintain_order=True)):
        col = f"C{k}"
        c = curves.filter((pl.col("protocol") == name) & (pl.col("F0") == F0))
        r = c.filter(pl.col("curve") == "rel_std_x0")
        a.loglog(r["t"].to_numpy(), r["y"].to_numpy(), color=col, label=name)
        m = c.filter(pl.col("curve") == "mean_w4")
        x = m["t"].to_numpy()
        b.plot(x, m["y"].to_numpy(), color=col, label=name)
        row = table.filter((pl.col("protocol") == name) & (pl.col("F0") == F0))
        if row.height and np.isfinite(row["nu"][0]):
            l_d, h_d, nu = float(row["width_d"][0]), float(row["height_d"][0]), float(row["nu"][0])
            b.plot(x, _elastic_floor(x, nu, h_d, l_d, "bonded"), color=col, ls="--", lw=0.8)
    w = np.array([0.1, 10.0])
    a.loglog(w, 0.5 * w ** (-2 / 3), "k:", label="w^(-2/3)")
    a.set_xlabel("w / <d>")
    a.set_ylabel("Δσ/σ at x = 0")
    a.legend(fontsize=8)
    b.axhline(0, color="k", lw=0.5)
    b.set_xlabel("x / <d>")
    b.set_ylabel("mean response, w = 4 <d> (F0/l)")
    b.set_ylim(-0.5, None)
    b.set_title(f"F0 = {F0:g} <m>g; dashed: elastic layer, bonded base, own nu", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown_table(table, columns=None, digits: int = 3) -> str:
    """The table as Markdown, each value with its ``*_err`` as ``value ± err``."""
    columns = columns or ["protocol", "F0", "packing_fraction", "coordination", "sliding_fraction", "nu", "W_d",
                          "exponent_0.1_1", "exponent_1_10", "tail_min", "tail_min_x_d", "linearity"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in table.iter_rows(named=True):
        cells = []
        for c in columns:
            v = row[c]
            if isinstance(v, str):
                cells.append(v)
                continue
            err = row.get(f"{c}_err")
            cell = f"{v:.{digits}g}"
            if err is not None and np.isfinite(err):
                cell += f" ± {err:.1g}"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
