"""Ensembles of loaded samples (the paper's 10 samples × 11 loads), on any executor.

One realization is one seed: `granrs.prepare_sample(seed)` gives the unloaded
sample; each of its ``n_loads`` point loads (spaced by ``l / n_loads`` > h/2) starts
from a copy of it. The work is a set of independent tasks — prepare a sample, load
a sample at one position — that run on any `concurrent.futures.Executor`: the
default process pool on one machine, or e.g. a ``dask.distributed`` client's
``get_executor()`` on a cluster. No scheduler of our own.

Everything finished is cached on disk under ``cache_dir`` (samples with
`Simulation.save`, responses as small ``.npz`` files, both written atomically), so
an interrupted run resumes where it stopped and nothing is recomputed.

An entry is named by its seed and index (``sample_<seed>.npz``,
``point_<seed>_<index>of<n_loads>.npz``, ``half_...`` likewise,
``uniform_<seed>_<angle index>.npz``), never by its rank in one run, and the
counts are not in the keys: a larger ensemble of the same ``seed0`` (``n_samples``
10 -> 30 -> 100), or one whose seeds overlap it, reuses every sample and load
already cached and computes only the new ones; ensembles that differ only in their
loads (``F0``, ``n_loads``, the load keywords) share their samples, and those that
differ only in ``n_loads`` share their uniform loads too (a point load's position
depends on ``n_loads``, hence its place in the file name).

Besides its ``n_loads`` point loads at ``F0``, each sample answers the first
``linearity_loads`` of them at ``F0 / 2`` too (kind ``"half"``: the linearity check).

Ctrl-C (``SIGINT``, to the main process alone or to the whole process group, as a
terminal sends it) stops a run of the default process pool within seconds: the
pending tasks are cancelled, the running ones interrupted (the workers ignore
``SIGINT`` between tasks, and a task stops at its next check of the signals, about
every 0.1 s in the engine, removing its claim and temporary file), a worker that
does not stop within ``interrupt_grace_s`` is terminated, and whatever claims and
temporary files the run's processes left are removed; `KeyboardInterrupt` is then
raised. Every finished entry stays, and the next run resumes from them. On an
executor the caller passes in, only the run's pending tasks are cancelled
(`stop_process_pool` stops a `process_pool` of the caller's the same way). A Ctrl-C
in the milliseconds while `process_pool` starts its workers is ignored.

The cache is safe to trust and to share:

- **Keys.** A folder's name fingerprints everything that can change what is in it:
  the resolved parameters of every call that makes an entry (the spec's values and
  keywords, and the defaults of the protocol functions and of the relaxation), the
  protocol module's constants, and `PROTOCOL_VERSION`, which covers the algorithms
  themselves. Change a default and the next run computes into a new folder.
- **Checks.** Every entry is read back and checked when a run meets it (a sample
  must load, a response must have its arrays, of matching shapes, finite; the
  ``.npz`` CRCs catch flipped bits). A corrupt entry — truncated by a crash or a full
  disk — is recomputed with a `RuntimeWarning` naming the file.
- **Sharing.** Several runs (processes, machines on a network file system) may use one
  cache at once and share the work: a task is *claimed* before it is computed, by
  creating ``<entry>.claim`` atomically (a hard link of a unique file, the classic
  NFS-safe recipe, or an exclusive create where links are not supported). Others
  skip a claimed task and come back to it. The claimant refreshes the claim's
  modification time while it works and removes it when done, unless another run
  has taken it over meanwhile (then the claim is that run's: it is neither
  refreshed nor removed). A claim older than ``stale_after_s`` (by the file
  system's clock), or left by a dead process on this host, is stale and broken,
  so a killed worker's task is taken over. Results are bit-identical whoever computes
  them and are written atomically, so the rare race of two runs breaking one stale
  claim at once costs a duplicate computation, never a wrong entry. A worker of the
  default process pool that dies mid-task (killed, out of memory) breaks the pool:
  the pool is rebuilt and the unfinished tasks run again.

The tidy table (`response_table`) has one row per (sample, load, x, w) with ``x``
measured from the load (wrapped into ``[-l/2, l/2)``) and ``w`` in ``<d>``, and the
floor stress response ``sigma_zz`` in units of the load applied over the width:
``F0 / l``, or ``(F0 / 2) / l`` for the half loads.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import functools
import json
import math
import multiprocessing
import os
import re
import signal
import threading
import time
import uuid
import warnings
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import cache_key as _keys
from ._claims import HOST as _HOST
from ._claims import Sharing
from ._claims import shared_entry as _shared_entry
from ._util import atomic_write, progress_bar
from .protocol import PAPER

__all__ = ["EnsembleSpec", "run_ensemble", "response_table", "load_positions", "read_response", "stop_process_pool",
           "PROTOCOL_VERSION", "KINDS"]

#: Version of the algorithms behind every cached sample and response; part of every
#: cache key. Rule: bump it with any change that alters a bit of a prepared sample or
#: of a load's response without changing a parameter or a default — the engine (the
#: contact law, the integrator, the order of operations), the floor, the deposition,
#: the relaxation, the loads — which is whenever ``benches/bits_check.py`` prints new
#: fingerprints. Parameters and defaults need no bump: they are keyed by value
#: (`EnsembleSpec.key`). ``tests/test_cache.py`` pins the bits of a small sample and
#: load to this number, so that a change of the physics without a bump fails there.
#: Versions: 1 the first; 2 the engine's spatial order of the disks (summation order)
#: and the forces recomputed after FIRE's restarts; 3 samples relaxed with sleeping
#: disks by default (`granrs.protocol.SAMPLE_SLEEP`), whose disks wake on contact.
PROTOCOL_VERSION = 3

#: The kinds of response an ensemble can use (`EnsembleSpec.response`).
RESPONSES = ("dem", "linear", "quasistatic")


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
    #: keywords for `granrs.prepare_sample` and for the loads (`granrs.point_load`, or
    #: `granrs.LinearSolver` with ``response="linear"``)
    prepare_kw: dict = field(default_factory=dict)
    load_kw: dict = field(default_factory=dict)
    #: how a load is answered: ``"dem"`` (a relaxed load ramp), ``"linear"`` (the
    #: linear response of the sample at rest, `granrs.linear`) or ``"quasistatic"``
    #: (the event-driven quasi-static path, `granrs.quasistatic`)
    response: str = "dem"
    #: point-load positions (the first ones of each sample) also loaded with ``F0 / 2``
    #: (kind ``"half"``), for the linearity check
    linearity_loads: int = 1

    def __post_init__(self):
        for name in ("n_samples", "n_loads", "n_bulk", "n_floor"):
            v = getattr(self, name)
            if not _is_int(v) or v < 1:
                raise ValueError(f"{name} = {v!r}: must be a positive integer")
        if not _is_int(self.seed0) or self.seed0 < 0:
            raise ValueError(f"seed0 = {self.seed0!r}: must be an integer >= 0 (the samples are seeds "
                             f"seed0 ... seed0 + n_samples - 1)")
        if not (math.isfinite(self.F0) and self.F0 > 0):
            raise ValueError(f"F0 = {self.F0!r}: must be a finite force > 0")
        if not _is_int(self.uniform_samples) or not 0 <= self.uniform_samples <= self.n_samples:
            raise ValueError(f"uniform_samples = {self.uniform_samples}: must be in [0, n_samples]")
        if not _is_int(self.linearity_loads) or not 0 <= self.linearity_loads <= self.n_loads:
            raise ValueError(f"linearity_loads = {self.linearity_loads!r}: must be an integer in [0, n_loads]")
        if self.response not in RESPONSES:
            raise ValueError(f"response = {self.response!r}: expected one of {', '.join(map(repr, RESPONSES))}")

    def key(self) -> str:
        """A short fingerprint of everything that changes the responses (for the cache):
        the spec (but the counts, which only say how many entries there are), the loads'
        resolved parameters, the defaults of the functions that make a response, the
        protocol's constants and `PROTOCOL_VERSION`.

        ``n_loads`` is left out although it moves the point loads (``load_positions(l,
        n_loads)[index]``): it is in the point (and half) responses' file names instead
        (`_response_path`), so that ensembles that differ only in their number of loads
        share one folder and its uniform responses, which do not depend on it, and
        every key written before stays valid. ``seed0`` is left out too (each file names
        its seed): ensembles of overlapping seeds share their entries. It stays in the
        key as 0, the value every key written before it was left out holds."""
        d = asdict(self)
        for k in ("n_samples", "n_loads", "uniform_samples", "uniform_angles", "linearity_loads"):
            d.pop(k)
        d["seed0"] = 0
        if self.response == "linear":
            from .linear import LinearSolver

            d["load_kw"] = _keys.resolved(LinearSolver.__init__, ("self", "sample"), **self.load_kw)
            return _keys.fingerprint({**d, **_keys.protocol_state(_keys.linear_functions(), PROTOCOL_VERSION)})
        if self.response == "quasistatic":
            from . import _handover, quasistatic

            d["load_kw"] = _keys.resolved(quasistatic.quasistatic_load,
                                          ("sample", "ids", "fx", "fz", "progress", "meta"),
                                          **self.load_kw)
            consts = {k: v for m in (quasistatic, _handover) for k, v in vars(m).items()
                      if k.isupper() and isinstance(v, (bool, int, float, str, tuple))
                      and k not in quasistatic._SAME_PATH}
            state = _keys.protocol_state(_keys.quasistatic_functions(), PROTOCOL_VERSION)
            return _keys.fingerprint({**d, "quasistatic": consts, **state})
        d.pop("response")  # DEM keys stay those of caches written before the field existed
        d["load_kw"] = _keys.load_call(self.load_kw)
        return _keys.fingerprint({**d, **_keys.protocol_state(_keys.load_functions(), PROTOCOL_VERSION)})

    def sample_key(self) -> str:
        """A fingerprint of what changes the unloaded samples (the resolved parameters
        of `granrs.prepare_sample`, the defaults of what it calls, the protocol's
        constants, `PROTOCOL_VERSION`): ensembles that differ only in their loads share
        their samples."""
        call = _keys.resolved(_keys.prepare_sample_function(), ("seed", "threads", "progress"),
                              n_bulk=self.n_bulk, n_floor=self.n_floor, **self.prepare_kw)
        state = _keys.protocol_state(_keys.sample_functions(), PROTOCOL_VERSION)
        return _keys.fingerprint({"prepare_sample": call, **state})


def _is_int(v) -> bool:
    """An integer value (an int, or a float or NumPy number equal to one); not a bool."""
    if isinstance(v, bool):
        return False
    try:
        return int(v) == v
    except (TypeError, ValueError, OverflowError):
        return False


def load_positions(width: float, n_loads: int, offset: float = 0.0) -> np.ndarray:
    """``n_loads`` load positions evenly spaced over the periodic width."""
    return (offset + width * (np.arange(n_loads) + 0.5) / n_loads) % width


def _atomic_savez(path: Path, **arrays) -> None:
    with atomic_write(path) as fh:
        np.savez(fh, **arrays)


# --- checking entries ------------------------------------------------------------------

#: What a response file holds (``response_table`` and the analysis read these).
_RESPONSE_KEYS = ("x_floor", "dfz", "x_load", "width", "d")


def read_response(path: str | os.PathLike) -> dict:
    """The arrays of one cached response, checked: a ``ValueError`` naming the file
    says what is wrong with a truncated, corrupt or incomplete one (the floor's
    ``x_floor`` and ``dfz`` 1-D float arrays of one length, finite, ``x_floor`` in
    ``[0, width]``; ``x_load``, ``width`` and ``d`` single finite numbers, ``width``
    and ``d`` > 0)."""
    from ._util import read_npz

    path = Path(path)
    data = read_npz(path, "response file")   # ValueError naming the file, or FileNotFoundError
    missing = [k for k in _RESPONSE_KEYS if k not in data]
    if missing:
        raise ValueError(f"{path}: incomplete response file, missing {', '.join(missing)}")
    for k in _RESPONSE_KEYS:
        if data[k].dtype.kind not in "fiu":
            raise ValueError(f"{path}: {k} is an array of {data[k].dtype}, expected numbers")
    x, dfz = data["x_floor"], data["dfz"]
    if x.ndim != 1 or x.shape != dfz.shape:
        raise ValueError(f"{path}: x_floor {x.shape} and dfz {dfz.shape} must be 1-D arrays of one length")
    for k in ("x_load", "width", "d"):
        if data[k].size != 1:
            raise ValueError(f"{path}: {k} has shape {data[k].shape}, expected a single number")
        data[k] = data[k].reshape(())   # as written (np.savez of a float)
    for k in _RESPONSE_KEYS:
        if not np.all(np.isfinite(data[k])):
            raise ValueError(f"{path}: {k} has non-finite values")
    for k in ("width", "d"):
        if not float(data[k].reshape(())) > 0:
            raise ValueError(f"{path}: {k} = {float(data[k].reshape(()))!r}, must be > 0")
    width = float(data["width"].reshape(()))
    if x.size and not (x.min() >= 0 and x.max() <= width):
        raise ValueError(f"{path}: x_floor spans [{x.min()!r}, {x.max()!r}], outside the periodic box "
                         f"[0, width = {width!r}]")
    return data


def _check_sample(path: Path) -> None:
    from .simulation import Simulation

    Simulation.load(path)  # raises ValueError naming the file


def _check_response(path: Path) -> None:
    read_response(path)


# --- Ctrl-C: interrupting a run and what its processes leave ----------------------------

#: In a worker of `process_pool`: whether it had a SIGINT, and whether a task runs.
_INTERRUPTED = False
_IN_TASK = False


def _worker_init() -> None:
    """The initializer of `process_pool`'s workers: a SIGINT stops the running task
    once (`KeyboardInterrupt`: its ``finally`` blocks remove its claim and temporary
    file) and makes the worker refuse the tasks still queued for it; between tasks it
    is ignored, so that an idle worker neither dies nor prints a traceback. The main
    process decides what happens next (`_stop_pool`)."""
    signal.signal(signal.SIGINT, _worker_sigint)


def _worker_sigint(signum, frame) -> None:
    global _INTERRUPTED
    first = not _INTERRUPTED
    _INTERRUPTED = True
    if first and _IN_TASK:  # once: a second one would cut the task's clean-up short
        raise KeyboardInterrupt


@contextlib.contextmanager
def _task():
    """Marks a task running in this process (for `_worker_sigint`); a worker that has
    been interrupted refuses new tasks."""
    global _IN_TASK
    if _INTERRUPTED:
        raise KeyboardInterrupt
    _IN_TASK = True
    try:
        yield
    finally:
        _IN_TASK = False


def _noop() -> None:
    return None


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored by this process for the block (only possible in the main thread;
    elsewhere nothing changes: signals reach only the main thread anyway)."""
    if not _in_main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _pool_processes(executor) -> dict:
    """The worker processes (pid -> `multiprocessing.Process`) of a process pool."""
    return dict(getattr(executor, "_processes", None) or {})


def _stop_pool(executor: cf.ProcessPoolExecutor, grace_s: float) -> set[int]:
    """Stops a process pool at once: its pending tasks cancelled, a SIGINT to each
    worker (a second one, ignored, when the terminal sent it to the whole group), up to
    ``grace_s`` seconds for the running tasks to stop, then SIGTERM, then SIGKILL, for
    the workers still alive. Returns the workers' pids."""
    from multiprocessing.connection import wait

    procs = _pool_processes(executor)
    executor.shutdown(wait=False, cancel_futures=True)
    for p in procs.values():
        with contextlib.suppress(OSError):
            if p.exitcode is None:
                os.kill(p.pid, signal.SIGINT)

    def wait_all(timeout: float) -> list:
        end = time.monotonic() + timeout
        alive = list(procs.values())
        while alive and time.monotonic() < end:
            ready = set(wait([p.sentinel for p in alive], timeout=max(0.0, end - time.monotonic())))
            alive = [p for p in alive if p.sentinel not in ready]
        return alive

    for stop in ("terminate", "kill"):
        alive = wait_all(grace_s if stop == "terminate" else 2.0)
        for p in alive:
            with contextlib.suppress(OSError):
                getattr(p, stop)()
    wait_all(2.0)
    return set(procs)


#: Names of the temporary files a process (its pid in group 1) may leave in a cache
#: folder: `_util.atomic_write`'s, a claim being taken (`_claims.unique_name`), a stale claim being
#: broken, the file system clock's probe (`_claims.fs_now`).
_LEFTOVERS = (
    re.compile(r".+\.(\d+)\.[0-9a-f]{12}\.tmp"),
    re.compile(r".+\.claim\.(?:new|stale)\." + re.escape(_HOST) + r"\.(\d+)\.[0-9a-f]{8}"),
    re.compile(r"\.clock\." + re.escape(_HOST) + r"\.(\d+)\.\d+"),
)


def _sweep(folders, pids: set[int]) -> list[Path]:
    """Removes what the processes ``pids`` of this host left in ``folders`` (their
    claims and temporary files), once they are stopped; returns the paths removed.
    Another run's files (other pids, other hosts) stay."""
    removed = []
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            name = path.name
            if name.endswith(".claim"):
                try:
                    info = json.loads(path.read_text() or "{}")
                except (OSError, ValueError):
                    continue
                mine = info.get("host") == _HOST and info.get("pid") in pids
            else:
                m = next((m for m in (rx.fullmatch(name) for rx in _LEFTOVERS) if m), None)
                mine = m is not None and int(m.group(1)) in pids
            if mine:
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                removed.append(path)
    return removed


def stop_process_pool(executor: cf.ProcessPoolExecutor, cache_dir: str | os.PathLike | None = None,
                      grace_s: float = 3.0) -> None:
    """Stops a pool of `process_pool` after a Ctrl-C (see the module doc) and removes
    the claims and temporary files its workers and this process left in every folder
    under ``cache_dir``. For the callers that hand `run_ensemble` a pool of their own
    (`granrs.study`): `run_ensemble` does this itself for the pool it makes."""
    with _sigint_ignored():   # a second Ctrl-C does not cut the clean-up short
        pids = _stop_pool(executor, grace_s) | {os.getpid()}
        if cache_dir is not None and Path(cache_dir).is_dir():
            _sweep([Path(cache_dir), *(p for p in Path(cache_dir).iterdir() if p.is_dir())], pids)


# --- tasks (module level, so that process pools can pickle them) -----------------------

def _sample_path(cache: Path, seed: int) -> Path:
    """Samples live beside the responses' folder, in one keyed by `EnsembleSpec.sample_key`."""
    return cache.parent / f"samples-{cache.name.split('@')[1]}" / f"sample_{seed:04d}.npz"


def prepare_task(spec: EnsembleSpec, seed: int, cache: str, sharing: Sharing | None = None) -> dict:
    """Prepares (or finds in the cache) the unloaded sample of ``seed``."""
    path = _sample_path(Path(cache), seed)
    path.parent.mkdir(parents=True, exist_ok=True)

    def compute() -> dict:
        from .protocol import prepare_sample

        t0 = time.perf_counter()
        kw = {"threads": 1, "progress": False, **spec.prepare_kw}
        sim = prepare_sample(seed=seed, n_bulk=spec.n_bulk, n_floor=spec.n_floor, **kw)
        sim.save(path)  # atomic, through a temporary file of its own
        return {"wall_s": time.perf_counter() - t0}

    with _task():
        return _shared_entry(path, _check_sample, compute, sharing, {"seed": seed, "path": str(path)})


#: The kinds of load of an ensemble: ``point`` (``F0`` at each of the ``n_loads``
#: positions), ``half`` (``F0 / 2`` at the first ``linearity_loads`` of them) and
#: ``uniform`` (``F0`` spread over the top layer, at each of ``uniform_angles``).
KINDS = ("point", "half", "uniform")


def _response_path(cache: Path, kind: str, seed: int, index: int, n_loads: int) -> Path:
    """A point (or half) load's position is ``load_positions(l, n_loads)[index]``: its
    file names ``n_loads`` too, so that runs with other numbers of loads never take it
    for one of theirs (`EnsembleSpec.key` leaves ``n_loads`` out)."""
    if kind == "uniform":
        return cache / f"{kind}_{seed:04d}_{index:02d}.npz"
    return cache / f"{kind}_{seed:04d}_{index:02d}of{n_loads:02d}.npz"


def _load_force(spec: EnsembleSpec, kind: str) -> float:
    """The force a load of ``kind`` applies: ``F0``, or ``F0 / 2`` for ``"half"``."""
    return spec.F0 / 2 if kind == "half" else spec.F0


def load_task(spec: EnsembleSpec, seed: int, kind: str, index: int, cache: str,
              sharing: Sharing | None = None) -> dict:
    """Loads a copy of sample ``seed``: ``kind="point"`` at load position ``index``,
    ``kind="half"`` there with ``F0 / 2``, or ``kind="uniform"`` at angle
    ``spec.uniform_angles[index]``; caches the floor response."""
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r}: expected one of {', '.join(map(repr, KINDS))}")
    cache = Path(cache)
    path = _response_path(cache, kind, seed, index, spec.n_loads)
    force = _load_force(spec, kind)

    def compute() -> dict:
        from . import protocol
        from .simulation import Simulation

        t0 = time.perf_counter()
        if spec.response == "linear":
            # One factorised stiffness per sample and process, for all its loads.
            solver = _linear_solver(str(_sample_path(cache, seed)), tuple(sorted(spec.load_kw.items())))
            sample = solver.sample
            if kind != "uniform":
                x_load = float(load_positions(sample.width, spec.n_loads)[index])
                r = solver.point_load(x_load, F0=force)
            else:
                x_load = 0.0
                r = solver.uniform_load(F0=spec.F0, angle=spec.uniform_angles[index])
        elif spec.response == "quasistatic":
            from .quasistatic import quasistatic_response, quasistatic_uniform_load

            sample = Simulation.load(_sample_path(cache, seed))
            kw = {"progress": False, **spec.load_kw}
            if kind != "uniform":
                x_load = float(load_positions(sample.width, spec.n_loads)[index])
                r = quasistatic_response(sample, x_load, F0=force, **kw)
            else:
                x_load = 0.0
                r = quasistatic_uniform_load(sample, F0=spec.F0, angle=spec.uniform_angles[index], **kw)
        else:
            sample = Simulation.load(_sample_path(cache, seed))
            kw = {"progress": False, **spec.load_kw}
            if kind != "uniform":
                x_load = float(load_positions(sample.width, spec.n_loads)[index])
                r = protocol.point_load(sample, x_load, F0=force, **kw)
            else:
                x_load = 0.0
                r = protocol.uniform_load(sample, F0=spec.F0, angle=spec.uniform_angles[index], **kw)
        _atomic_savez(path, x_floor=r.x_floor, dfz=r.dfz, x_load=x_load, width=sample.width,
                      d=float(sample.metadata.get("sample", {}).get("mean_diameter", sample.mean_diameter)),
                      steps=r.steps, disk_steps=r.disk_steps, wall_s=r.wall_s, cpu_s=r.cpu_s,
                      converged=bool(r.relax.get("converged", False)),
                      applied=r.applied,
                      **(protocol.contact_changes(sample, r.sim) if r.sim is not None else {}))
        return {"wall_s": time.perf_counter() - t0, "steps": r.steps}

    with _task():
        return _shared_entry(path, _check_response, compute, sharing,
                             {"seed": seed, "kind": kind, "index": index, "path": str(path)})


@functools.lru_cache(maxsize=2)
def _linear_solver(sample_path: str, load_kw: tuple):
    """The linear solver of a cached sample (kept for the next load of the same sample
    in this process)."""
    from .linear import LinearSolver
    from .simulation import Simulation

    return LinearSolver(Simulation.load(sample_path), **dict(load_kw))


# --- running ---------------------------------------------------------------------------

@dataclass
class EnsembleRun:
    spec: EnsembleSpec
    cache: Path
    timings: dict

    def responses(self, kind: str = "point") -> list[dict]:
        """The cached responses of ``kind`` as dicts of arrays, in (sample, index) order.
        A file damaged since the run is a ``ValueError`` naming it (`run_ensemble`
        again recomputes it)."""
        if kind not in KINDS:
            raise ValueError(f"kind = {kind!r}: expected one of {', '.join(map(repr, KINDS))}")
        out = []
        for s in range(self.spec.n_samples):
            seed = self.spec.seed0 + s
            n = {"point": self.spec.n_loads, "half": self.spec.linearity_loads,
                 "uniform": len(self.spec.uniform_angles) if s < self.spec.uniform_samples else 0}[kind]
            for k in range(n):
                data = read_response(_response_path(self.cache, kind, seed, k, self.spec.n_loads))
                out.append({"sample": s, "load": k, **data})
        return out

    def sample(self, s: int):
        from .simulation import Simulation

        return Simulation.load(_sample_path(self.cache, self.spec.seed0 + s))


def process_pool(max_workers: int) -> cf.ProcessPoolExecutor:
    """The default executor: a pool of fresh worker processes ("spawn"). A worker
    forked from a process whose thread pools have run (an earlier simulation, coarse
    graining or sparse solve in this process) inherits locks held by threads that do
    not exist in the child, and can hang on them.

    Its workers handle Ctrl-C as the module doc says (`_worker_init`). They are all
    started here, with SIGINT ignored for the moment of their start (from the main
    thread): a child inherits that, so a Ctrl-C while it is still starting up (before
    its initializer runs) does not kill it with a traceback."""
    pool = cf.ProcessPoolExecutor(max_workers=max_workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_worker_init)
    with _sigint_ignored():
        for _ in range(max_workers):   # each submission starts a worker while none is idle
            pool.submit(_noop)
    return pool


def run_ensemble(
    spec: EnsembleSpec,
    cache_dir: str | os.PathLike,
    executor: cf.Executor | None = None,
    max_workers: int | None = None,
    progress: bool | None = True,
    *,
    stale_after_s: float = 300.0,
    poll_s: float = 2.0,
    interrupt_grace_s: float = 3.0,
) -> EnsembleRun:
    """Runs (or resumes) the ensemble of ``spec``, caching under ``cache_dir/<spec key>``.

    ``executor``: any `concurrent.futures.Executor` (default: a process pool with
    ``max_workers`` processes, one thread each — the fastest use of a machine's cores
    for many independent relaxations). Samples are prepared first; each sample's
    loads are submitted as soon as it is ready.

    Runs that share ``cache_dir`` (at once, from any machine that mounts it) share the
    work (see the module doc): a task another run has claimed is tried again every
    ``poll_s`` seconds until its entry appears, or until the claim has not been
    refreshed for ``stale_after_s`` seconds (its run died), when this run takes it
    over. A corrupt entry is recomputed with a `RuntimeWarning` naming the file.

    Ctrl-C (`KeyboardInterrupt`) stops the run's own pool (``executor=None``), giving
    the running tasks ``interrupt_grace_s`` seconds to stop before their workers are
    terminated, and removes the claims and temporary files its processes left (module
    doc); with an executor of the caller's, only this run's pending tasks are
    cancelled. The `KeyboardInterrupt` is raised again; the finished entries stay.
    """
    if not (math.isfinite(stale_after_s) and stale_after_s > 0):
        raise ValueError(f"stale_after_s = {stale_after_s!r}: must be a finite time > 0")
    if not (math.isfinite(poll_s) and poll_s > 0):
        raise ValueError(f"poll_s = {poll_s!r}: must be a finite time > 0")
    # responses in <key>@<sample key>/, samples in samples-<sample key>/
    cache = Path(cache_dir) / f"{spec.key()}@{spec.sample_key()}"
    cache.mkdir(parents=True, exist_ok=True)
    with atomic_write(cache / "spec.json") as fh:
        fh.write(json.dumps(asdict(spec), indent=1, default=str).encode())
    sharing = Sharing(run_id=f"{_HOST}.{os.getpid()}.{uuid.uuid4().hex[:8]}", stale_after_s=float(stale_after_s))
    own = executor is None
    n_workers = max_workers or os.cpu_count() or 1
    if own:
        executor = process_pool(n_workers)
    seeds = [spec.seed0 + s for s in range(spec.n_samples)]
    n_tasks = (spec.n_samples * (1 + spec.n_loads + spec.linearity_loads)
               + spec.uniform_samples * len(spec.uniform_angles))
    bar = progress_bar(progress, n_tasks, "ensemble", "task", leave=True)
    timings = {"prepare_s": [], "point_s": [], "half_s": [], "uniform_s": [], "point_steps": [], "waits": 0,
               "pool_restarts": 0, "recomputed_corrupt": []}
    pids: set[int] = set()   # the workers of the pools this run made (for the clean-up after a Ctrl-C)
    t0 = time.perf_counter()
    tasks: dict[cf.Future, tuple] = {}   # future -> (function, args), to resubmit
    later: list[tuple[float, tuple]] = []  # (when, (function, args)): claimed elsewhere
    unsent: list[tuple] = []  # tasks a broken pool refused or failed, for the next pool

    def submit(task: tuple) -> None:
        try:
            tasks[executor.submit(task[0], *task[1])] = task
        except BrokenProcessPool:
            # A worker died since the pool's last result (the pool refuses new work
            # from then on): the task goes to the next pool.
            if not own:
                raise
            unsent.append(task)

    def restart() -> None:
        # A worker died mid-task (killed, out of memory): every task of the pool not
        # done yet fails with it. A new pool runs them again, with those the broken one
        # refused; what it did finish is kept. The dead worker's claims are stale (its
        # process is gone).
        nonlocal executor
        timings["pool_restarts"] += 1
        lost = [f for f in tasks if not f.done() or isinstance(f.exception(), BrokenProcessPool)]
        broken = unsent + [tasks.pop(f) for f in lost]
        unsent.clear()
        pids.update(_pool_processes(executor))
        executor.shutdown(wait=False, cancel_futures=True)
        executor = process_pool(n_workers)
        for t in broken:
            submit(t)

    try:
        for seed in seeds:
            submit((prepare_task, (spec, seed, str(cache), sharing)))
        while tasks or later or unsent:
            if unsent:
                if timings["pool_restarts"] >= 3 * n_workers:
                    raise BrokenProcessPool(f"the worker pool broke {timings['pool_restarts'] + 1} times")
                restart()
                continue
            if not tasks:
                time.sleep(max(0.0, min(w for w, _ in later) - time.monotonic()))
            else:
                timeout = max(0.0, min(w for w, _ in later) - time.monotonic()) if later else None
                cf.wait(list(tasks), timeout=timeout, return_when=cf.FIRST_COMPLETED)
            now = time.monotonic()
            for item in [x for x in later if x[0] <= now]:
                later.remove(item)
                submit(item[1])
            for fut in [f for f in list(tasks) if f.done()]:
                task = tasks.pop(fut)
                try:
                    r = fut.result()
                except BrokenProcessPool:
                    if not own:
                        raise
                    unsent.append(task)   # the loop's next turn starts the new pool
                    break
                if r.get("wait"):
                    timings["waits"] += 1
                    later.append((time.monotonic() + poll_s, task))
                    if bar is not None:
                        bar.set_postfix_str(f"{len(later)} claimed by another run", refresh=True)
                    continue
                if r.get("corrupt"):
                    timings["recomputed_corrupt"].append(r["path"])
                    warnings.warn(f"{r['path']}: corrupt cache entry, recomputed ({r['corrupt']})",
                                  RuntimeWarning, stacklevel=2)
                if bar is not None:
                    bar.update(1)
                if "kind" not in r:
                    if not r["cached"]:
                        timings["prepare_s"].append(r["wall_s"])
                    s = r["seed"] - spec.seed0
                    for k in range(spec.n_loads):
                        submit((load_task, (spec, r["seed"], "point", k, str(cache), sharing)))
                    for k in range(spec.linearity_loads):
                        submit((load_task, (spec, r["seed"], "half", k, str(cache), sharing)))
                    if s < spec.uniform_samples:
                        for k in range(len(spec.uniform_angles)):
                            submit((load_task, (spec, r["seed"], "uniform", k, str(cache), sharing)))
                elif not r["cached"]:
                    timings[f"{r['kind']}_s"].append(r["wall_s"])
                    if r["kind"] == "point":
                        timings["point_steps"].append(r["steps"])
    except KeyboardInterrupt:
        with _sigint_ignored():   # a second Ctrl-C does not cut the clean-up short
            for f in tasks:
                f.cancel()
            if own:
                pids.update(_stop_pool(executor, interrupt_grace_s))
                _sweep([cache, _sample_path(cache, 0).parent], pids | {os.getpid()})
        raise
    finally:
        # A task that failed (a full disk, a bad value) ends the run: what has not
        # started yet is not started (on the caller's executor too).
        for f in tasks:
            f.cancel()
        if bar is not None:
            bar.close()
        if own:
            executor.shutdown(cancel_futures=True)
    timings["total_s"] = time.perf_counter() - t0
    return EnsembleRun(spec=spec, cache=cache, timings=timings)


def response_table(run: EnsembleRun, x_d, w_d, kind: str = "point", kernel: str = "gaussian", d: float | None = None):
    """The tidy polars table of floor-stress responses: columns ``sample, load, x, w,
    sigma_zz`` with ``x`` from the load and ``w`` in ``<d>`` (``d``: the length of
    ``<d>``; default each sample's mean bulk diameter), ``sigma_zz`` in units of the
    load applied over the width: ``F0 / l``, or ``(F0 / 2) / l`` for ``kind="half"``
    (a linear response gives the same table for both)."""
    import polars as pl

    from .cg import floor_stress_from_forces

    x_d = np.asarray(x_d, dtype=float)
    w_d = np.asarray(w_d, dtype=float)
    frames = []
    for r in run.responses(kind):
        dd, width = float(r["d"] if d is None else d), float(r["width"])
        x = (float(r["x_load"]) + x_d * dd) % width
        sig = floor_stress_from_forces(r["x_floor"], r["dfz"], width, x, w_d * dd, kernel=kernel)
        sig = sig * width / _load_force(run.spec, kind)   # in units of the load applied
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
