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
  modification time while it works; a claim older than ``stale_after_s`` (by the
  file system's clock), or left by a dead process on this host, is stale and broken,
  so a killed worker's task is taken over. Results are bit-identical whoever computes
  them and are written atomically, so the rare race of two runs breaking one stale
  claim at once costs a duplicate computation, never a wrong entry. A worker of the
  default process pool that dies mid-task (killed, out of memory) breaks the pool:
  the pool is rebuilt and the unfinished tasks run again.

The tidy table (`response_table`) has one row per (sample, load, x, w) with ``x``
measured from the load (wrapped into ``[-l/2, l/2)``) and ``w`` in ``<d>``, and the
floor stress response ``sigma_zz`` in units of ``F0 / l``.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import functools
import inspect
import json
import math
import multiprocessing
import os
import socket
import threading
import time
import uuid
import warnings
import zipfile
from collections.abc import Mapping
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ._util import atomic_write, progress_bar
from .protocol import PAPER

__all__ = ["EnsembleSpec", "run_ensemble", "response_table", "load_positions", "read_response", "PROTOCOL_VERSION"]

#: Version of the algorithms behind every cached sample and response; part of every
#: cache key. Rule: bump it with any change that alters a bit of a prepared sample or
#: of a load's response without changing a parameter or a default — the engine (the
#: contact law, the integrator, the order of operations), the floor, the deposition,
#: the relaxation, the loads — which is whenever ``benches/bits_check.py`` prints new
#: fingerprints. Parameters and defaults need no bump: they are keyed by value
#: (`EnsembleSpec.key`). ``tests/test_cache.py`` pins the bits of a small sample and
#: load to this number, so that a change of the physics without a bump fails there.
PROTOCOL_VERSION = 2

#: The kinds of response an ensemble can use (`EnsembleSpec.response`).
RESPONSES = ("dem", "linear")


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
    #: how a load is answered: ``"dem"`` (a relaxed load ramp) or ``"linear"`` (the
    #: linear response of the sample at rest, `granrs.linear`)
    response: str = "dem"

    def __post_init__(self):
        for name in ("n_samples", "n_loads", "n_bulk", "n_floor"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name} = {v!r}: must be a positive integer")
        if not (math.isfinite(self.F0) and self.F0 > 0):
            raise ValueError(f"F0 = {self.F0!r}: must be a finite force > 0")
        if not 0 <= self.uniform_samples <= self.n_samples:
            raise ValueError(f"uniform_samples = {self.uniform_samples}: must be in [0, n_samples]")
        if self.response not in RESPONSES:
            raise ValueError(f"response = {self.response!r}: expected one of {', '.join(map(repr, RESPONSES))}")

    def key(self) -> str:
        """A short fingerprint of everything that changes the responses (for the cache):
        the spec (but the counts, which only say how many entries there are), the loads'
        resolved parameters, the defaults of the functions that make a response, the
        protocol's constants and `PROTOCOL_VERSION`."""
        d = asdict(self)
        for k in ("n_samples", "n_loads", "uniform_samples", "uniform_angles"):
            d.pop(k)
        if self.response == "linear":
            from .linear import LinearSolver

            d["load_kw"] = _resolved(LinearSolver.__init__, ("self", "sample"), **self.load_kw)
            return _fingerprint({**d, **_protocol_state(_linear_functions())})
        d.pop("response")  # DEM keys stay those of caches written before the field existed
        d["load_kw"] = _load_call(self.load_kw)
        return _fingerprint({**d, **_protocol_state(_load_functions())})

    def sample_key(self) -> str:
        """A fingerprint of what changes the unloaded samples (the resolved parameters
        of `granrs.prepare_sample`, the defaults of what it calls, the protocol's
        constants, `PROTOCOL_VERSION`): ensembles that differ only in their loads share
        their samples."""
        call = _resolved(_prepare_sample(), ("seed", "threads", "progress"),
                         n_bulk=self.n_bulk, n_floor=self.n_floor, **self.prepare_kw)
        return _fingerprint({"prepare_sample": call, **_protocol_state(_sample_functions())})


def _fingerprint(d: dict) -> str:
    import hashlib

    return hashlib.sha1(json.dumps(d, sort_keys=True, default=repr).encode()).hexdigest()[:10]


# --- what a cache key is made of -------------------------------------------------------

def _prepare_sample():
    from .protocol import prepare_sample

    return prepare_sample


def _sample_functions() -> list:
    """The functions whose defaults shape a sample (beyond `prepare_sample`'s own)."""
    from . import protocol
    from .simulation import Simulation

    return [f for f in (getattr(protocol, "make_floor", None), getattr(protocol, "deposit", None),
                        Simulation.__init__, Simulation.relax) if f is not None]


def _load_functions() -> list:
    """The functions whose defaults shape a response."""
    from . import protocol
    from .simulation import Simulation

    return [f for f in (protocol.apply_load, protocol.point_load, protocol.uniform_load,
                        getattr(protocol, "top_layer", None), Simulation.relax) if f is not None]


def _linear_functions() -> list:
    """The functions whose defaults shape a linear response."""
    from . import protocol
    from .linear import LinearSolver

    return [LinearSolver.__init__, LinearSolver.point_load, LinearSolver.uniform_load, protocol.top_layer]


def _resolved(fn, skip: tuple = (), **kw) -> dict:
    """The arguments of a call of ``fn`` with ``kw``, every default filled in (the
    ones in ``skip`` — what cannot change a result, or is given per task — left out).
    An unknown keyword is a ValueError naming it."""
    sig = inspect.signature(fn)
    try:
        bound = sig.bind_partial(**kw)
    except TypeError as e:
        raise ValueError(f"{fn.__name__}: {e}; accepted: {', '.join(sig.parameters)}") from None
    bound.apply_defaults()
    return {k: v for k, v in bound.arguments.items() if k not in skip}


def _load_call(load_kw: dict) -> dict:
    """The loads' keywords as `granrs.apply_load` resolves them (the point and uniform
    loads pass theirs on to it)."""
    from .protocol import apply_load

    return _resolved(apply_load, ("sample", "ids", "fx", "fz", "copy", "progress"), **load_kw)


def _defaults(fn) -> dict:
    return {name: p.default for name, p in inspect.signature(fn).parameters.items()
            if p.default is not inspect.Parameter.empty and name not in ("progress", "threads")}


def _protocol_state(functions: list) -> dict:
    """Defaults of ``functions``, the constants (upper-case names: numbers, strings,
    tuples, mappings such as ``PAPER``) of the protocol and of each of its modules,
    and `PROTOCOL_VERSION`."""
    import importlib
    import pkgutil

    from . import protocol

    modules = [protocol]
    if hasattr(protocol, "__path__"):
        modules += [importlib.import_module(f"{protocol.__name__}.{m.name}")
                    for m in pkgutil.iter_modules(protocol.__path__)]
    constants = {}
    for mod in modules:
        for k, v in vars(mod).items():
            if k.isupper() and isinstance(v, (bool, int, float, str, tuple, Mapping)):
                constants[f"{mod.__name__}.{k}"] = dict(v) if isinstance(v, Mapping) else v
    return {"defaults": {f"{f.__module__}.{f.__qualname__}": _defaults(f) for f in functions},
            "constants": constants, "protocol_version": PROTOCOL_VERSION}


def load_positions(width: float, n_loads: int, offset: float = 0.0) -> np.ndarray:
    """``n_loads`` load positions evenly spaced over the periodic width."""
    return (offset + width * (np.arange(n_loads) + 0.5) / n_loads) % width


def _unique(path: Path, what: str) -> Path:
    """A name beside ``path`` that no other process or run uses."""
    return path.with_name(f"{path.name}.{what}.{_HOST}.{os.getpid()}.{uuid.uuid4().hex[:8]}")


def _atomic_savez(path: Path, **arrays) -> None:
    with atomic_write(path) as fh:
        np.savez(fh, **arrays)


# --- checking entries ------------------------------------------------------------------

#: What a response file holds (``response_table`` and the analysis read these).
_RESPONSE_KEYS = ("x_floor", "dfz", "x_load", "width", "d")


def read_response(path: str | os.PathLike) -> dict:
    """The arrays of one cached response, checked: a ``ValueError`` naming the file
    says what is wrong with a truncated, corrupt or incomplete one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}  # reads every member: zip CRCs checked
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as e:
        raise ValueError(f"{path}: not a readable response file ({type(e).__name__}: {e})") from None
    missing = [k for k in _RESPONSE_KEYS if k not in data]
    if missing:
        raise ValueError(f"{path}: incomplete response file, missing {', '.join(missing)}")
    x, dfz = data["x_floor"], data["dfz"]
    if x.ndim != 1 or x.shape != dfz.shape:
        raise ValueError(f"{path}: x_floor {x.shape} and dfz {dfz.shape} must be 1-D arrays of one length")
    for k in _RESPONSE_KEYS:
        if not np.all(np.isfinite(data[k])):
            raise ValueError(f"{path}: {k} has non-finite values")
    return data


def _check_sample(path: Path) -> None:
    from .simulation import Simulation

    Simulation.load(path)  # raises ValueError naming the file


def _check_response(path: Path) -> None:
    read_response(path)


def _verify(path: Path, check) -> str | None:
    """``None`` if the entry is there and sound, ``"missing"``, or why it is corrupt."""
    if not path.exists():
        return "missing"
    try:
        check(path)
    except FileNotFoundError:
        return "missing"
    except ValueError as e:
        return str(e)
    return None


# --- claims: sharing the work of one cache between runs --------------------------------

_HOST = socket.gethostname()


@dataclass(frozen=True)
class Sharing:
    """How a run shares a cache: its id (in the claims it writes) and when another
    run's claim counts as abandoned."""

    run_id: str
    stale_after_s: float = 300.0

    @property
    def heartbeat_s(self) -> float:
        return self.stale_after_s / 5


def _claim_path(entry: Path) -> Path:
    return entry.with_name(entry.name + ".claim")


def _take_claim(entry: Path, sharing: Sharing) -> Path | None:
    """Creates ``<entry>.claim`` atomically; its path, or ``None`` if it exists."""
    claim = _claim_path(entry)
    tmp = _unique(claim, "new")
    tmp.write_text(json.dumps({"run": sharing.run_id, "host": _HOST, "pid": os.getpid(), "time": time.time()}))
    try:
        try:
            os.link(tmp, claim)
        except FileExistsError:
            return None
        except OSError:
            # No hard links here (some network or FUSE file systems): an exclusive create.
            if os.stat(tmp).st_nlink != 2:
                try:
                    fd = os.open(claim, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
                except FileExistsError:
                    return None
                with os.fdopen(fd, "w") as fh:
                    fh.write(tmp.read_text())
                return claim
        # NFS: link may report an error although it succeeded; the link count decides.
        return claim if os.stat(tmp).st_nlink == 2 else None
    finally:
        tmp.unlink(missing_ok=True)


def _pid_dead(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:  # a killed child not yet reaped is a zombie: dead for our purpose
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return False


def _fs_now(folder: Path) -> float:
    """The file system's clock (which sets the claims' times), read by touching a file:
    runs on machines whose clocks differ agree on it."""
    probe = folder / f".clock.{_HOST}.{os.getpid()}.{threading.get_ident()}"
    probe.touch()
    try:
        return probe.stat().st_mtime
    finally:
        probe.unlink(missing_ok=True)


def _claim_stale(claim: Path, sharing: Sharing) -> bool:
    try:
        st = claim.stat()
        info = json.loads(claim.read_text() or "{}")
    except FileNotFoundError:
        return True
    except (OSError, ValueError):
        info = {}
    if info.get("host") == _HOST and isinstance(info.get("pid"), int) and _pid_dead(info["pid"]):
        return True
    return _fs_now(claim.parent) - st.st_mtime > sharing.stale_after_s


def _break_claim(claim: Path) -> None:
    """Removes a stale claim (renamed first, so that only one run removes it)."""
    aside = _unique(claim, "stale")
    try:
        os.rename(claim, aside)
    except FileNotFoundError:
        return
    aside.unlink(missing_ok=True)


@contextlib.contextmanager
def _heartbeat(claim: Path, sharing: Sharing):
    """Refreshes the claim's time while the task runs (the engine releases the GIL)."""
    stop = threading.Event()

    def beat():
        while not stop.wait(sharing.heartbeat_s):
            try:
                os.utime(claim)
            except OSError:
                return

    t = threading.Thread(target=beat, daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join()


def _shared_entry(path: Path, check, compute, sharing: Sharing | None, note: dict) -> dict:
    """The common part of every task: use the cached entry at ``path`` if it is sound;
    otherwise claim it, compute it (``compute()`` writes it and returns a dict of
    timings) and release the claim. Returns ``note`` updated with ``cached`` (bool),
    ``wait`` (claimed by another live run: try again later) and ``corrupt`` (the
    reason, when a corrupt entry was recomputed)."""
    state = _verify(path, check)
    if state is None:
        return {**note, "cached": True, "wall_s": 0.0}
    corrupt = None if state == "missing" else state
    if sharing is None:
        claim = None
    else:
        claim = _take_claim(path, sharing)
        if claim is None:
            if not _claim_stale(_claim_path(path), sharing):
                return {**note, "wait": True}
            _break_claim(_claim_path(path))
            claim = _take_claim(path, sharing)
            if claim is None:
                return {**note, "wait": True}
    try:
        if claim is not None and _verify(path, check) is None:
            # finished by another run between our look and our claim
            return {**note, "cached": True, "wall_s": 0.0}
        with _heartbeat(claim, sharing) if claim is not None else contextlib.nullcontext():
            out = compute()
    finally:
        if claim is not None:
            claim.unlink(missing_ok=True)
    return {**note, **out, "cached": False, "corrupt": corrupt}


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

    return _shared_entry(path, _check_sample, compute, sharing, {"seed": seed, "path": str(path)})


def _response_path(cache: Path, kind: str, seed: int, index: int) -> Path:
    return cache / f"{kind}_{seed:04d}_{index:02d}.npz"


def load_task(spec: EnsembleSpec, seed: int, kind: str, index: int, cache: str,
              sharing: Sharing | None = None) -> dict:
    """Loads a copy of sample ``seed``: ``kind="point"`` at load position ``index``, or
    ``kind="uniform"`` at angle ``spec.uniform_angles[index]``; caches the floor response."""
    cache = Path(cache)
    path = _response_path(cache, kind, seed, index)
    if kind not in ("point", "uniform"):
        raise ValueError(f"kind = {kind!r}: expected 'point' or 'uniform'")

    def compute() -> dict:
        from . import protocol
        from .simulation import Simulation

        t0 = time.perf_counter()
        if spec.response == "linear":
            # One factorised stiffness per sample and process, for all its loads.
            solver = _linear_solver(str(_sample_path(cache, seed)), tuple(sorted(spec.load_kw.items())))
            sample = solver.sample
            if kind == "point":
                x_load = float(load_positions(sample.width, spec.n_loads)[index])
                r = solver.point_load(x_load, F0=spec.F0)
            else:
                x_load = 0.0
                r = solver.uniform_load(F0=spec.F0, angle=spec.uniform_angles[index])
        else:
            sample = Simulation.load(_sample_path(cache, seed))
            kw = {"progress": False, **spec.load_kw}
            if kind == "point":
                x_load = float(load_positions(sample.width, spec.n_loads)[index])
                r = protocol.point_load(sample, x_load, F0=spec.F0, **kw)
            else:
                x_load = 0.0
                r = protocol.uniform_load(sample, F0=spec.F0, angle=spec.uniform_angles[index], **kw)
        _atomic_savez(path, x_floor=r.x_floor, dfz=r.dfz, x_load=x_load, width=sample.width,
                      d=float(sample.metadata.get("sample", {}).get("mean_diameter", sample.mean_diameter)),
                      steps=r.steps, wall_s=r.wall_s, converged=bool(r.relax.get("converged", False)),
                      applied=r.applied,
                      **(protocol.contact_changes(sample, r.sim) if r.sim is not None else {}))
        return {"wall_s": time.perf_counter() - t0, "steps": r.steps}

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
        out = []
        for s in range(self.spec.n_samples):
            seed = self.spec.seed0 + s
            n = self.spec.n_loads if kind == "point" else (
                len(self.spec.uniform_angles) if s < self.spec.uniform_samples else 0)
            for k in range(n):
                data = read_response(_response_path(self.cache, kind, seed, k))
                out.append({"sample": s, "load": k, **data})
        return out

    def sample(self, s: int):
        from .simulation import Simulation

        return Simulation.load(_sample_path(self.cache, self.spec.seed0 + s))


def process_pool(max_workers: int) -> cf.ProcessPoolExecutor:
    """The default executor: a pool of fresh worker processes ("spawn"). A worker
    forked from a process whose thread pools have run (an earlier simulation, coarse
    graining or sparse solve in this process) inherits locks held by threads that do
    not exist in the child, and can hang on them."""
    return cf.ProcessPoolExecutor(max_workers=max_workers, mp_context=multiprocessing.get_context("spawn"))


def run_ensemble(
    spec: EnsembleSpec,
    cache_dir: str | os.PathLike,
    executor: cf.Executor | None = None,
    max_workers: int | None = None,
    progress: bool | None = True,
    *,
    stale_after_s: float = 300.0,
    poll_s: float = 2.0,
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
    n_tasks = spec.n_samples * (1 + spec.n_loads) + spec.uniform_samples * len(spec.uniform_angles)
    bar = progress_bar(progress, n_tasks, "ensemble", "task", leave=True)
    timings = {"prepare_s": [], "point_s": [], "uniform_s": [], "point_steps": [], "waits": 0,
               "pool_restarts": 0, "recomputed_corrupt": []}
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
                    if s < spec.uniform_samples:
                        for k in range(len(spec.uniform_angles)):
                            submit((load_task, (spec, r["seed"], "uniform", k, str(cache), sharing)))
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
