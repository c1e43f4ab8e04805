"""A setting of the loads judged on the ensemble, paired: ``python -m granrs bench front``.

Users read the ensemble — the Gaussian width ``W``, the fluctuation exponents, the
plateau widths ``Δw`` and the far tail — not one load. So a setting of the loads (the
ramp time, FIRE's largest step, the static tolerance, ...) is judged by what it does
to those findings, on the *same* samples and the *same* load positions as a
reference setting (paired: the samples' own scatter cancels):

- **move**: each finding's value with the setting minus its value with the reference;
- **stderr**: the finding's hierarchical standard error with the reference
  (`granrs.analysis.findings`: whole samples resampled) — the error bar a user reads;
- **paired_stderr**: the hierarchical standard error of the move itself (the same
  bootstrap replicates applied to both settings): is the move resolved at all?
- **load distance**: per load, ``max_x |σ(x) − σ_ref(x)|`` of the floor stress at
  ``w = 1 <d>`` over the reference's ``max_x |σ_ref|``;
- **path noise**: the same distance between the two most expensive settings (by
  their point-load steps): the reference's own change with its setting.

The rule (`RULE`): a setting passes when every finding moves by less than
``RULE × stderr`` of the reference and no load moves by more than the largest path
noise of any load. The default of a knob is then the cheapest setting that passes
against the most expensive one.

Knobs (`KNOBS`): ``ramp`` (the load ramp in ``sqrt(<d>/g)``, with ``<d> = r_min +
r_max`` the nominal mean diameter; 0 is a step load; ``default`` the protocol's own
ramp), ``fire_dt_max`` (FIRE's largest step, in ``dt``), ``tol`` (the static force
tolerance in ``<m> g``, the velocity tolerance a tenth of it), ``response`` (``dem``,
``linear`` or ``quasistatic``: how a load is answered), and ``loads``: several at once,
such as ``ramp=2+fire_dt_max=2`` or ``response=quasistatic``. Everything is cached
(``--cache``): the samples are shared by every setting, and a rerun computes only what
is missing. Writes ``front.json`` (the table and the verdicts), ``front.parquet``
(one row per setting and finding) and ``front.png`` (cost against the largest move).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

__all__ = ["KNOBS", "RULE", "SCENES", "bench_front", "load_distances", "parse_value", "parse_values"]

#: The largest move of a finding, in units of its hierarchical standard error at the
#: reference, that a setting may make.
RULE = 0.25

#: The ensembles: the paper's (10 samples × 11 point loads, 3,600 disks on 160), the
#: reproduce job's quick one, and a tiny one (a smoke test in seconds).
SCENES = {
    "paper": dict(n_samples=10, n_loads=11, n_bulk=3600, n_floor=160),
    "quick": dict(n_samples=6, n_loads=4, n_bulk=900, n_floor=40),
    "tiny": dict(n_samples=3, n_loads=2, n_bulk=150, n_floor=16),
}


def _ramp(value, d: float, g: float) -> dict:
    if value == "default":
        return {}
    return {"ramp_time": float(value) * math.sqrt(d / g)}


def _fire_dt_max(value, d: float, g: float) -> dict:
    return {} if value == "default" else {"fire_dt_max": float(value)}


def _tol(value, d: float, g: float) -> dict:
    return {} if value == "default" else {"tol_force": float(value), "tol_velocity": float(value) / 10}


def _response(value, d: float, g: float) -> dict:
    return {} if value == "default" else {"response": value}


def _combined(value, d: float, g: float) -> dict:
    if value == "default":
        return {}
    kw = {}
    for part in value.split("+"):
        knob, v = part.split("=")
        kw.update(KNOBS[knob][1](parse_value(knob, v), d, g))
    return kw


def _spec_kw(load_kw: dict) -> dict:
    """`EnsembleSpec` keywords of a setting: ``response`` is the spec's, the rest the
    loads' keywords."""
    kw = dict(load_kw)
    response = kw.pop("response", "dem")
    return {"response": response, "load_kw": kw}


#: knob -> (what its values are, the loads' keywords of a value).
KNOBS = {
    "ramp": ("ramp time in sqrt(<d>/g), >= 0 (0: a step load)", _ramp),
    "fire_dt_max": ("FIRE's largest step in dt, > 0", _fire_dt_max),
    "tol": ("static force tolerance in <m> g, > 0 (velocity: a tenth of it)", _tol),
    "response": ("how a load is answered: dem, linear or quasistatic", _response),
    "loads": ("settings of the other knobs joined by '+', such as ramp=2+fire_dt_max=2", _combined),
}


def parse_value(knob: str, v):
    """One value of ``knob`` (see `parse_values`)."""
    if knob not in KNOBS:
        raise ValueError(f"knob = {knob!r}: expected one of {', '.join(map(repr, KNOBS))}")
    if v == "default":
        return v
    if knob == "response":
        from ..ensemble import RESPONSES

        if v not in RESPONSES:
            raise ValueError(f"response value {v!r}: expected one of {', '.join(RESPONSES)}")
        return v
    if knob == "loads":
        parts = [p.strip() for p in str(v).split("+")]
        seen = set()
        for part in parts:
            name, eq, val = part.partition("=")
            if not eq or name not in KNOBS or name == "loads" or name in seen:
                raise ValueError(f"loads value {v!r}: expected {KNOBS['loads'][0]} (knobs: "
                                 f"{', '.join(k for k in KNOBS if k != 'loads')}, each once)")
            seen.add(name)
            parse_value(name, val)
        return "+".join(parts)
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{knob} value {v!r}: expected a number or 'default' ({KNOBS[knob][0]})") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and knob != "ramp"):
        raise ValueError(f"{knob} value {v!r}: expected {KNOBS[knob][0]}")
    return x


def parse_values(knob: str, values) -> list:
    """The knob's values: numbers (``"default"``: the protocol's own), checked; a
    ``ValueError`` names a bad one and what is accepted."""
    if knob not in KNOBS:
        raise ValueError(f"knob = {knob!r}: expected one of {', '.join(map(repr, KNOBS))}")
    if isinstance(values, str):
        values = [v.strip() for v in values.split(",") if v.strip()]
    out = [parse_value(knob, v) for v in values]
    if len(out) < 2:
        raise ValueError(f"values {values!r}: a front needs at least two settings of {knob}")
    if len(set(map(str, out))) != len(out):
        raise ValueError(f"values {values!r}: each setting once")
    return out


def load_distances(ens, ref, iw: int) -> np.ndarray:
    """Per realization: ``max_x |σ − σ_ref|`` at width index ``iw`` over
    ``max_x |σ_ref|`` (two `granrs.analysis.Ensemble` of the same realizations)."""
    a, b = ens.values[:, iw, :], ref.values[:, iw, :]
    return np.abs(a - b).max(axis=1) / np.abs(b).max(axis=1)


def _label(knob: str, value) -> str:
    if knob == "loads" and value != "default":
        return str(value)   # already "knob=value+..."
    return f"{knob}={value:g}" if isinstance(value, float) else f"{knob}={value}"


def _cost(run) -> dict:
    rs = run.responses("point")
    steps = [int(r["steps"]) for r in rs]
    cpu = [float(r["cpu_s"]) for r in rs if "cpu_s" in r]
    return {"point_steps_median": float(np.median(steps)), "point_steps_total": int(sum(steps)),
            "point_cpu_s_total": float(sum(cpu)) if len(cpu) == len(rs) else None}


def bench_front(knob: str, values, reference=None, out: str | os.PathLike = "out_front", scene: str = "paper",
                n_samples: int | None = None, n_loads: int | None = None, seed: int = 0, n_boot: int = 400,
                cache_dir: str | os.PathLike | None = None, max_workers: int | None = None,
                progress: bool | None = True, continuous: bool = False) -> dict:
    """Runs the paired front of ``knob`` over ``values`` (module doc) against
    ``reference`` (one of the values; default the most expensive by point-load
    steps), prints its table, writes ``front.json``, ``front.parquet`` and
    ``front.png`` into ``out`` and returns the ``front.json`` dict. ``continuous``:
    judge the grid findings (plateau widths, the tail minimum's position) as
    continuous functions of the data (`FindingsSpec.continuous`) instead of on the
    grids, where a move is 0 or at least one grid step."""
    import polars as pl

    from .. import analysis
    from ..analysis.findings import FindingsSpec, findings, resampling_scheme
    from ..ensemble import EnsembleSpec, process_pool, response_table, run_ensemble
    from ..protocol import paper as _paper
    from ..reproduce import _grids
    from .engine import machine

    values = parse_values(knob, values)
    if scene not in SCENES:
        raise ValueError(f"scene = {scene!r}: expected one of {', '.join(map(repr, SCENES))}")
    if reference is not None:
        reference = parse_value(knob, reference)
        if reference not in values:
            raise ValueError(f"reference = {reference!r}: must be one of the values {values}")
    if int(n_boot) != n_boot or n_boot < 2:
        raise ValueError(f"n_boot = {n_boot!r}: must be an integer >= 2")
    size = dict(SCENES[scene])
    if n_samples is not None:
        size["n_samples"] = int(n_samples)
    if n_loads is not None:
        size["n_loads"] = int(n_loads)
    if size["n_samples"] < 2:
        raise ValueError(f"n_samples = {size['n_samples']}: the errors resample whole samples, so at least 2")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(cache_dir) if cache_dir is not None else out / "cache"
    r_min, r_max = _paper.radii_range(None, _paper.PAPER["r_max"])
    d = r_min + r_max
    g = abs(_paper.PAPER["gravity"])
    t0 = time.perf_counter()
    runs = {}
    ex = process_pool(max_workers or os.cpu_count() or 1)
    try:
        for v in values:
            spec = EnsembleSpec(**size, seed0=seed, uniform_samples=0, linearity_loads=0,
                                **_spec_kw(KNOBS[knob][1](v, d, g)))
            runs[v] = run_ensemble(spec, cache, executor=ex, progress=progress)
    finally:
        ex.shutdown(cancel_futures=True)
    costs = {v: _cost(r) for v, r in runs.items()}
    by_cost = sorted(values, key=lambda v: costs[v]["point_steps_total"])
    ref_v = by_cost[-1] if reference is None else reference
    width = min(runs[ref_v].sample(s).width for s in range(size["n_samples"]))
    x_d, w_d = _grids(width / d / 2 - 0.5)
    ens = {v: analysis.ensemble_from_table(response_table(r, x_d, w_d, d=d)) for v, r in runs.items()}
    ref = ens[ref_v]
    for v, e in ens.items():
        if not (np.array_equal(e.sample, ref.sample) and np.array_equal(e.load, ref.load)):
            raise RuntimeError(f"{_label(knob, v)}: its realizations differ from the reference's (not paired)")
    fspec = FindingsSpec.for_ensemble(ref, continuous=bool(continuous))
    names = fspec.names()
    est_ref = findings(ref, fspec, n_boot=n_boot, seed=seed, components=())
    iw = int(analysis.nearest_index(ref.w, fspec.w_fit))
    # The reference's own path noise: its two most expensive settings, load by load.
    noise = load_distances(ens[by_cost[-2]], ens[by_cost[-1]], iw)
    rows, settings = [], []
    for v in values:
        e = ens[v]
        vals = fspec.values(e)
        f_v, f_r = fspec.statistic(e), fspec.statistic(ref)
        paired = {}
        for scheme in ("keep", "resample"):
            mine = [n for n in names if resampling_scheme(n) == scheme]

            def diff_batch(idx_list, mine=mine):
                a, b = f_v.batch(idx_list), f_r.batch(idx_list)
                return {n: a[n] - b[n] for n in mine}

            def diff(idx, batch=diff_batch):
                return {n: float(v[0]) for n, v in batch([idx]).items()}

            diff.batch = diff_batch   # the replicates many at a time, as the findings' own

            paired.update(analysis.hierarchical_bootstrap(ref.sample, diff, n_boot=n_boot, seed=seed,
                                                          loads=scheme))
        worst = 0.0
        for n in names:
            r = est_ref[n]
            move = vals[n] - r.value
            ratio = abs(move) / r.stderr if r.stderr > 0 else float("nan")
            if math.isfinite(ratio):
                worst = max(worst, ratio)
            elif math.isfinite(r.value) and not math.isfinite(vals[n]):
                worst = float("inf")   # a finding the reference has and this setting loses
            rows.append({"setting": _label(knob, v), "quantity": n, "value": vals[n], "reference": r.value,
                         "move": move, "stderr": r.stderr, "paired_stderr": paired[n].stderr,
                         "move_over_stderr": ratio})
        dist = load_distances(e, ref, iw)
        settings.append({
            "setting": _label(knob, v), "value": v, "load_kw": KNOBS[knob][1](v, d, g), **costs[v],
            "worst_move_over_stderr": worst, "max_load_distance": float(dist.max()),
            "median_load_distance": float(np.median(dist)),
            "passes": bool(worst < RULE and dist.max() <= noise.max()),
        })
    cheapest = next((s["setting"] for s in sorted(settings, key=lambda s: s["point_steps_total"]) if s["passes"]),
                    None)
    info = {"machine": machine(), "knob": knob, "scene": scene, **size, "seed": seed, "n_boot": n_boot,
            "continuous": bool(continuous),
            "reference": _label(knob, ref_v), "path_noise": {"between": [_label(knob, by_cost[-2]),
                                                                         _label(knob, by_cost[-1])],
                                                             "max": float(noise.max()),
                                                             "median": float(np.median(noise))},
            "rule": RULE, "cheapest_passing": cheapest, "settings": settings, "wall_s": time.perf_counter() - t0}
    pl.DataFrame(rows).write_parquet(out / "front.parquet")
    (out / "front.json").write_text(json.dumps(info, indent=2, default=str))
    _figure(settings, out / "front.png", knob, info["reference"])
    print(f"front of {knob}: {size['n_samples']} samples x {size['n_loads']} loads ({size['n_bulk']} disks on "
          f"{size['n_floor']}), reference {info['reference']}, {n_boot} replicates; {info['machine']}")
    print(f"path noise ({' vs '.join(info['path_noise']['between'])}): max {noise.max():.4f}, "
          f"median {np.median(noise):.4f} of the peak")
    print(f"{'setting':<20}{'steps/load':>12}{'worst |move|/se':>17}{'max load dist':>15}{'passes':>8}")
    for s in settings:
        print(f"{s['setting']:<20}{s['point_steps_median']:>12.0f}{s['worst_move_over_stderr']:>17.3f}"
              f"{s['max_load_distance']:>15.4f}{str(s['passes']):>8}")
    print(f"cheapest passing: {cheapest}; wrote front.json, front.parquet, front.png into {out.resolve()}")
    return info


def _figure(settings: list[dict], path: Path, knob: str, reference: str) -> None:
    """Cost (median point-load steps) against the largest move of a finding."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for s in settings:
        y = s["worst_move_over_stderr"]
        if not math.isfinite(y):
            continue
        ax.scatter(s["point_steps_median"], max(y, 1e-3), color="C2" if s["passes"] else "C3", zorder=3)
        ax.annotate(s["setting"].split("=", 1)[1], (s["point_steps_median"], max(y, 1e-3)),
                    textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.axhline(RULE, color="0.4", ls="--", lw=1, label=f"rule: {RULE} stderr")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("point-load steps (median)")
    ax.set_ylabel("largest |move| / hierarchical stderr")
    ax.set_title(f"{knob}: paired against {reference}", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
