"""A full disk (ENOSPC) during a cache write of `run_ensemble`: the run stops with an
error that names the file and says the disk is full, every entry written before is
still sound, nothing partial is left in the cache, and a rerun with room again
finishes the ensemble from what was kept.

The full disk is injected where the cache writes (`granrs._util.atomic_write` opens
its temporary file through the module's ``open``): from the second response on, each
file accepts its first bytes and then fails as a real full disk does, with a bare
``OSError(ENOSPC)`` naming no file. Once full, the disk stays full for every later
write, as it would.
"""

import concurrent.futures as cf
import errno
import io
import os
import threading
from pathlib import Path

import pytest

from granrs import _util
from granrs.ensemble import EnsembleSpec, read_response, run_ensemble
from granrs.simulation import Simulation

#: The tiny scene of `conftest.TINY_REPRODUCE`, without its uniform load: 2 samples, 2 + 1 loads each.
SPEC = dict(n_samples=2, n_loads=2, n_bulk=150, n_floor=16, uniform_samples=0)


class FullDisk:
    """``open`` for `granrs._util`: writes go through until the disk fills, at the
    ``fill_at``-th response file written; from then on each written file takes ``room``
    bytes and then fails with ENOSPC."""

    def __init__(self, fill_at: int = 2, room: int = 100):
        self.fill_at, self.room = fill_at, room
        self.responses = 0
        self.full = False
        self.failed: list[str] = []   # the final paths whose write failed
        self.lock = threading.Lock()

    def __call__(self, file, mode="r", *args, **kw):
        if "w" not in mode:
            return open(file, mode, *args, **kw)
        name = Path(file).name
        with self.lock:
            if not self.full and name.startswith(("point_", "half_")):
                self.responses += 1
                self.full = self.responses >= self.fill_at
            if not self.full:
                return open(file, mode, *args, **kw)
            self.failed.append(str(Path(file).with_name(name.split(".")[0] + ".npz"
                                                        if name.endswith(".tmp") else name)))
        return _FullFile(file, self.room)


class _FullFile(io.FileIO):
    """A file on a disk with ``room`` bytes left."""

    def __init__(self, file, room: int):
        super().__init__(file, "wb")
        self.room = room

    def write(self, b):
        b = memoryview(b).cast("B")
        if len(b) > self.room:
            if self.room:
                super().write(b[: self.room])   # the disk takes what fits (a partial file)
                self.room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(b)
        return super().write(b)


def entries(cache: Path) -> dict[str, bytes]:
    """Every finished cache entry (samples and responses) and its bytes."""
    return {str(p.relative_to(cache)): p.read_bytes() for p in sorted(cache.rglob("*.npz"))}


def leftovers(cache: Path) -> list[str]:
    """Whatever is not a finished entry or the spec: temporary files, claims."""
    return sorted(str(p.relative_to(cache)) for p in cache.rglob("*")
                  if p.is_file() and not (p.suffix == ".npz" or p.name == "spec.json"))


def check_sound(cache: Path, names) -> None:
    """Each entry reads back: samples with `Simulation.load`, responses with `read_response`."""
    for name in names:
        p = cache / name
        if Path(name).name.startswith("sample_"):
            Simulation.load(p)
        else:
            read_response(p)


def test_full_disk_during_cache_write_is_a_clear_error_and_the_rerun_recovers(tmp_path, monkeypatch):
    spec = EnsembleSpec(**SPEC)
    disk = FullDisk()
    monkeypatch.setattr(_util, "open", disk, raising=False)
    with cf.ThreadPoolExecutor(2) as ex, pytest.raises(OSError) as err:
        run_ensemble(spec, tmp_path, executor=ex, progress=False)
    # (leaving the `with` waited for the task still running in the other thread)
    monkeypatch.undo()

    e = err.value
    assert disk.failed, "the injected full disk was never hit"
    assert e.errno == errno.ENOSPC
    assert e.filename in disk.failed, (e.filename, disk.failed)
    msg = str(e)
    assert "the disk is full" in msg and "writing failed" in msg and Path(e.filename).name in msg, msg

    kept = entries(tmp_path)
    # The first response, and its sample, were written before the disk filled up; the
    # other sample too unless the two threads reached the second response first (its
    # preparation and the first sample's loads run side by side).
    n_samples_kept = sum(Path(n).name.startswith("sample_") for n in kept)
    n_responses_kept = sum(Path(n).name.startswith(("point_", "half_")) for n in kept)
    assert n_samples_kept >= 1 and n_responses_kept >= 1, sorted(kept)
    assert len(kept) == n_samples_kept + n_responses_kept
    # Nothing of the failed writes: neither at the entry's path nor as a temporary file or claim.
    for f in disk.failed:
        assert not Path(f).exists(), f
    assert leftovers(tmp_path) == []
    check_sound(tmp_path, kept)

    # Room again: the rerun computes only what is missing and keeps the rest as it was.
    with cf.ThreadPoolExecutor(2) as ex:
        run = run_ensemble(spec, tmp_path, executor=ex, progress=False)
    n_responses = spec.n_samples * (spec.n_loads + spec.linearity_loads)
    t = run.timings
    assert len(t["prepare_s"]) == spec.n_samples - n_samples_kept and t["recomputed_corrupt"] == []
    assert len(t["point_s"]) + len(t["half_s"]) == n_responses - n_responses_kept
    after = entries(tmp_path)
    assert len(after) == 2 + n_responses
    assert {k: after[k] for k in kept} == kept
    assert leftovers(tmp_path) == []
    check_sound(tmp_path, after)
    assert len(run.responses("point")) == spec.n_samples * spec.n_loads
