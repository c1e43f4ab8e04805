"""Ensembles of loaded samples (SPEC section 4, item 5), on any executor.

One realization is one seed: `granrs.prepare_sample(seed)` gives the unloaded
sample; each of its ``n_loads`` point loads (spaced by ``l / n_loads`` > h/2) starts
from a copy of it. The work is a set of independent tasks — prepare a sample, load
a sample at one position — that run on any `concurrent.futures.Executor`: the
default process pool on one machine, or e.g. a ``dask.distributed`` client's
``get_executor()`` on a cluster. No scheduler of our own.

Everything finished is cached on disk under ``cache_dir`` (samples with
`Simulation.save`, responses as small ``.npz`` files, both written atomically), so
an interrupted run resumes where it stopped and nothing is recomputed.

The tidy table (`response_table`) has one row per (sample, load, x, w) with ``x``
measured from the load (wrapped into ``[-l/2, l/2)``) and ``w`` in ``<d>``, and the
floor stress response ``sigma_zz`` in units of ``F0 / l``.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ._util import atomic_write, progress_bar
from .protocol import LOAD_FIRE_DT_MAX, PAPER

__all__ = ["EnsembleSpec", "run_ensemble", "response_table", "load_positions"]


@dataclass(frozen=True)
class EnsembleSpec:
    """What an ensemble contains. Lengths in the scene's units unless named ``_d``."""

    n_samples: int = PAPER["n_samples"]
    n_loads: int = PAPER["n_loads"]
    n_bulk: int = PAPER["n_bulk"]
    n_floor: int = PAPER["n_floor"]
    F0: float = PAPER["F0"]
    seed0: int = 0
    #: angles (degrees to the horizontal) of the uniform loads, on the first ``uniform_samples`` samples
    uniform_angles: tuple = (90.0, 45.0)
    uniform_samples: int = 2
    #: keywords for `granrs.prepare_sample` and for the loads (`granrs.point_load`)
    prepare_kw: dict = field(default_factory=dict)
    load_kw: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("n_samples", "n_loads", "n_bulk", "n_floor"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name} = {v!r}: must be a positive integer")
        if not (math.isfinite(self.F0) and self.F0 > 0):
            raise ValueError(f"F0 = {self.F0!r}: must be a finite force > 0")
        if not 0 <= self.uniform_samples <= self.n_samples:
            raise ValueError(f"uniform_samples = {self.uniform_samples}: must be in [0, n_samples]")

    def key(self) -> str:
        """A short fingerprint of everything that changes the responses (for the cache)."""
        d = asdict(self)
        for k in ("n_samples", "n_loads", "uniform_samples", "uniform_angles"):
            d.pop(k)
        # Protocol defaults that change a response without appearing in the spec.
        d["load_fire_dt_max"] = d["load_kw"].get("fire_dt_max", LOAD_FIRE_DT_MAX)
        return _fingerprint(d)

    def sample_key(self) -> str:
        """A fingerprint of what changes the unloaded samples: ensembles that differ
        only in their loads share their samples."""
        return _fingerprint({"n_bulk": self.n_bulk, "n_floor": self.n_floor, "prepare_kw": self.prepare_kw})


def _fingerprint(d: dict) -> str:
    import hashlib

    return hashlib.sha1(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:10]


def load_positions(width: float, n_loads: int, offset: float = 0.0) -> np.ndarray:
    """``n_loads`` load positions evenly spaced over the periodic width."""
    return (offset + width * (np.arange(n_loads) + 0.5) / n_loads) % width


def _atomic_savez(path: Path, **arrays) -> None:
    with atomic_write(path) as fh:
        np.savez(fh, **arrays)


# --- tasks (module level, so that process pools can pickle them) -----------------------

def _sample_path(cache: Path, seed: int) -> Path:
    """Samples live beside the responses' folder, in one keyed by `EnsembleSpec.sample_key`."""
    return cache.parent / f"samples-{cache.name.split('@')[1]}" / f"sample_{seed:04d}.npz"


def prepare_task(spec: EnsembleSpec, seed: int, cache: str) -> dict:
    """Prepares (or finds in the cache) the unloaded sample of ``seed``."""
    from .protocol import prepare_sample

    path = _sample_path(Path(cache), seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        return {"seed": seed, "cached": True, "wall_s": 0.0}
    t0 = time.perf_counter()
    kw = {"threads": 1, "progress": False, **spec.prepare_kw}
    sim = prepare_sample(seed=seed, n_bulk=spec.n_bulk, n_floor=spec.n_floor, **kw)
    sim.save(path)
    return {"seed": seed, "cached": False, "wall_s": time.perf_counter() - t0}


def load_task(spec: EnsembleSpec, seed: int, kind: str, index: int, cache: str) -> dict:
    """Loads a copy of sample ``seed``: ``kind="point"`` at load position ``index``, or
    ``kind="uniform"`` at angle ``spec.uniform_angles[index]``; caches the floor response."""
    from . import protocol
    from .simulation import Simulation

    cache = Path(cache)
    path = cache / f"{kind}_{seed:04d}_{index:02d}.npz"
    if path.exists():
        return {"seed": seed, "kind": kind, "index": index, "cached": True, "wall_s": 0.0}
    t0 = time.perf_counter()
    sample = Simulation.load(_sample_path(cache, seed))
    kw = {"progress": False, **spec.load_kw}
    if kind == "point":
        x_load = float(load_positions(sample.width, spec.n_loads)[index])
        r = protocol.point_load(sample, x_load, F0=spec.F0, **kw)
    elif kind == "uniform":
        x_load = 0.0
        r = protocol.uniform_load(sample, F0=spec.F0, angle=spec.uniform_angles[index], **kw)
    else:
        raise ValueError(f"kind = {kind!r}: expected 'point' or 'uniform'")
    _atomic_savez(path, x_floor=r.x_floor, dfz=r.dfz, x_load=x_load, width=sample.width,
                  d=float(sample.metadata.get("sample", {}).get("mean_diameter", sample.mean_diameter)),
                  steps=r.steps, wall_s=r.wall_s, converged=bool(r.relax.get("converged", False)),
                  applied=r.applied)
    return {"seed": seed, "kind": kind, "index": index, "cached": False, "wall_s": time.perf_counter() - t0,
            "steps": r.steps}


# --- running ---------------------------------------------------------------------------

@dataclass
class EnsembleRun:
    spec: EnsembleSpec
    cache: Path
    timings: dict

    def responses(self, kind: str = "point") -> list[dict]:
        """The cached responses of ``kind`` as dicts of arrays, in (sample, index) order."""
        out = []
        for s in range(self.spec.n_samples):
            seed = self.spec.seed0 + s
            n = self.spec.n_loads if kind == "point" else (
                len(self.spec.uniform_angles) if s < self.spec.uniform_samples else 0)
            for k in range(n):
                path = self.cache / f"{kind}_{seed:04d}_{k:02d}.npz"
                with np.load(path) as f:
                    out.append({"sample": s, "load": k, **{key: f[key] for key in f.files}})
        return out

    def sample(self, s: int):
        from .simulation import Simulation

        return Simulation.load(_sample_path(self.cache, self.spec.seed0 + s))


def run_ensemble(
    spec: EnsembleSpec,
    cache_dir: str | os.PathLike,
    executor: cf.Executor | None = None,
    max_workers: int | None = None,
    progress: bool | None = True,
) -> EnsembleRun:
    """Runs (or resumes) the ensemble of ``spec``, caching under ``cache_dir/<spec key>``.

    ``executor``: any `concurrent.futures.Executor` (default: a process pool with
    ``max_workers`` processes, one thread each — the fastest use of a machine's cores
    for many independent relaxations). Samples are prepared first; each sample's
    loads are submitted as soon as it is ready.
    """
    # responses in <key>@<sample key>/, samples in samples-<sample key>/
    cache = Path(cache_dir) / f"{spec.key()}@{spec.sample_key()}"
    cache.mkdir(parents=True, exist_ok=True)
    (cache / "spec.json").write_text(json.dumps(asdict(spec), indent=1, default=str))
    own = executor is None
    if own:
        executor = cf.ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1)
    seeds = [spec.seed0 + s for s in range(spec.n_samples)]
    n_tasks = spec.n_samples * (1 + spec.n_loads) + spec.uniform_samples * len(spec.uniform_angles)
    bar = progress_bar(progress, n_tasks, "ensemble", "task", leave=True)
    timings = {"prepare_s": [], "point_s": [], "uniform_s": [], "point_steps": []}
    t0 = time.perf_counter()
    try:
        pending = {executor.submit(prepare_task, spec, seed, str(cache)) for seed in seeds}
        while pending:
            done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                r = fut.result()
                if bar is not None:
                    bar.update(1)
                if "kind" not in r:
                    if not r["cached"]:
                        timings["prepare_s"].append(r["wall_s"])
                    s = r["seed"] - spec.seed0
                    for k in range(spec.n_loads):
                        pending.add(executor.submit(load_task, spec, r["seed"], "point", k, str(cache)))
                    if s < spec.uniform_samples:
                        for k in range(len(spec.uniform_angles)):
                            pending.add(executor.submit(load_task, spec, r["seed"], "uniform", k, str(cache)))
                elif not r["cached"]:
                    timings[f"{r['kind']}_s"].append(r["wall_s"])
                    if r["kind"] == "point":
                        timings["point_steps"].append(r["steps"])
    finally:
        if bar is not None:
            bar.close()
        if own:
            executor.shutdown(cancel_futures=True)
    timings["total_s"] = time.perf_counter() - t0
    return EnsembleRun(spec=spec, cache=cache, timings=timings)


def response_table(run: EnsembleRun, x_d, w_d, kind: str = "point", kernel: str = "gaussian", d: float | None = None):
    """The tidy polars table of floor-stress responses: columns ``sample, load, x, w,
    sigma_zz`` with ``x`` from the load and ``w`` in ``<d>`` (``d``: the length of
    ``<d>``; default each sample's mean bulk diameter), ``sigma_zz`` in ``F0 / l``."""
    import polars as pl

    from .cg import floor_stress_from_forces

    x_d = np.asarray(x_d, dtype=float)
    w_d = np.asarray(w_d, dtype=float)
    frames = []
    for r in run.responses(kind):
        dd, width = float(r["d"] if d is None else d), float(r["width"])
        x = (float(r["x_load"]) + x_d * dd) % width
        sig = floor_stress_from_forces(r["x_floor"], r["dfz"], width, x, w_d * dd, kernel=kernel)
        sig = sig * width / run.spec.F0
        nw, nx = sig.shape
        frames.append(pl.DataFrame({
            "sample": np.full(nw * nx, r["sample"], dtype=np.int64),
            "load": np.full(nw * nx, r["load"], dtype=np.int64),
            "x": np.tile(x_d, nw),
            "w": np.repeat(w_d, nx),
            "sigma_zz": sig.ravel(),
        }))
    if not frames:
        schema = {"sample": pl.Int64, "load": pl.Int64, "x": pl.Float64, "w": pl.Float64, "sigma_zz": pl.Float64}
        return pl.DataFrame(schema=schema)
    return pl.concat(frames)
