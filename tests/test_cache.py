"""The ensemble cache: corrupt entries are recomputed (with a warning naming the file),
keys follow every default, runs that share a cache share its work, and a worker killed
mid-task is retried with the same bits."""

import concurrent.futures as cf
from concurrent.futures.process import BrokenProcessPool
import hashlib
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import granrs
from granrs import _claims, ensemble, protocol
from granrs.ensemble import EnsembleSpec, run_ensemble

SMALL = dict(n_samples=2, n_loads=2, n_bulk=60, n_floor=8, uniform_samples=0)


def bits(run):
    """Everything a run produced, as bytes: the samples' state and every response."""
    out = {}
    for s in range(run.spec.n_samples):
        sim = run.sample(s)
        out[f"sample{s}"] = sim.positions.tobytes() + sim.velocities.tobytes() + sim.omega.tobytes()
    for r in run.responses("point"):
        out[f"point{r['sample']}_{r['load']}"] = r["dfz"].tobytes() + r["x_floor"].tobytes()
    return out


def computed(run):
    t = run.timings
    return len(t["prepare_s"]) + len(t["point_s"]) + len(t["uniform_s"])


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    with cf.ThreadPoolExecutor(2) as ex:
        run = run_ensemble(EnsembleSpec(**SMALL), cache, executor=ex, progress=False)
    assert computed(run) == 2 + 4
    return cache, run, bits(run)


def copy_cache(reference, tmp_path):
    cache, run, _ = reference
    dst = tmp_path / "cache"
    shutil.copytree(cache, dst)
    return dst


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


# ----- corrupt entries --------------------------------------------------------------------

def test_a_truncated_response_is_recomputed_with_a_warning_naming_it(reference, tmp_path):
    cache = copy_cache(reference, tmp_path)
    run_dir = cache / reference[1].cache.name
    victim = run_dir / "point_0001_01of02.npz"
    truncate(victim)
    with pytest.raises(ValueError, match="point_0001_01of02.npz: not a readable response file"):
        ensemble.read_response(victim)
    with pytest.warns(RuntimeWarning, match=r"point_0001_01of02\.npz: corrupt cache entry, recomputed"):
        run = run_ensemble(EnsembleSpec(**SMALL), cache, executor=cf.ThreadPoolExecutor(1), progress=False)
    assert run.timings["recomputed_corrupt"] == [str(victim)]
    assert computed(run) == 1 and len(run.timings["point_s"]) == 1
    assert bits(run) == reference[2]


def test_a_truncated_sample_is_recomputed_with_a_warning_naming_it(reference, tmp_path):
    cache = copy_cache(reference, tmp_path)
    victim = next(cache.glob("samples-*/sample_0001.npz"))
    truncate(victim)
    with pytest.warns(RuntimeWarning, match=r"sample_0001\.npz: corrupt cache entry, recomputed"):
        run = run_ensemble(EnsembleSpec(**SMALL), cache, executor=cf.ThreadPoolExecutor(1), progress=False)
    # The sample again, bit for bit; its responses were sound and stay.
    assert len(run.timings["prepare_s"]) == 1 and computed(run) == 1
    assert bits(run) == reference[2]


def test_an_incomplete_response_and_a_damaged_file_after_the_run(reference, tmp_path):
    cache = copy_cache(reference, tmp_path)
    run_dir = cache / reference[1].cache.name
    np.savez(run_dir / "point_0000_00of02.npz", x_floor=np.zeros(3), dfz=np.zeros(4))
    with pytest.warns(RuntimeWarning, match="point_0000_00of02.npz: corrupt cache entry, recomputed.*missing"):
        run = run_ensemble(EnsembleSpec(**SMALL), cache, executor=cf.ThreadPoolExecutor(1), progress=False)
    assert bits(run) == reference[2]
    # Damaged after the run: reading it is an error naming the file, not a zipfile traceback.
    truncate(run_dir / "point_0000_01of02.npz")
    with pytest.raises(ValueError, match="point_0000_01of02.npz"):
        run.responses("point")


# ----- keys -------------------------------------------------------------------------------

def test_keys_follow_every_default_and_the_protocol_version(monkeypatch):
    spec = EnsembleSpec(**SMALL)
    key, skey = spec.key(), spec.sample_key()
    assert (spec.key(), spec.sample_key()) == (key, skey)          # stable
    changes = {
        "a load default": (protocol.apply_load.__kwdefaults__, "max_steps", True, False),
        "a load's FIRE step": (protocol.apply_load.__kwdefaults__, "fire_dt_max", True, False),
        "a preparation default": (protocol.prepare_sample.__kwdefaults__, "clear_fraction", False, True),
        "a deposition default": (protocol.deposit.__kwdefaults__, "tries", False, True),
        "the relaxation's hold": (granrs.Simulation.relax.__kwdefaults__, "hold", True, True),
    }
    for what, (defaults, name, load, sample) in changes.items():
        assert name in defaults, f"{what}: no default {name!r} any more; pick another"
        with monkeypatch.context() as m:
            m.setitem(defaults, name, 0.123 if not isinstance(defaults[name], int) else defaults[name] + 1)
            assert (spec.key() != key) == load, what
            assert (spec.sample_key() != skey) == sample, what
    with monkeypatch.context() as m:
        m.setattr(protocol, "LOAD_FIRE_DT_MAX", 0.5)
        assert spec.key() != key and spec.sample_key() != skey  # a constant of the protocol
    with monkeypatch.context() as m:
        m.setattr(ensemble, "PROTOCOL_VERSION", ensemble.PROTOCOL_VERSION + 1)
        assert spec.key() != key and spec.sample_key() != skey
    # Given values count like defaults; keywords that cannot change a result do not.
    assert EnsembleSpec(**SMALL, load_kw={"max_steps": 2_000_000}).key() == key
    assert EnsembleSpec(**SMALL, load_kw={"max_steps": 1_000_000}).key() != key
    assert EnsembleSpec(**SMALL, prepare_kw={"tol_force": 1e-4}).sample_key() == skey
    assert EnsembleSpec(**SMALL, prepare_kw={"threads": 2, "progress": True}).sample_key() == skey
    with pytest.raises(ValueError, match="apply_load: .*'tol_forse'"):
        EnsembleSpec(**SMALL, load_kw={"tol_forse": 1e-4}).key()


def test_changing_a_default_recomputes(reference, tmp_path, monkeypatch):
    cache = copy_cache(reference, tmp_path)
    monkeypatch.setitem(protocol.apply_load.__kwdefaults__, "max_steps", 1_999_999)
    run = run_ensemble(EnsembleSpec(**SMALL), cache, executor=cf.ThreadPoolExecutor(1), progress=False)
    assert run.cache != cache / reference[1].cache.name
    assert run.timings["prepare_s"] == [] and len(run.timings["point_s"]) == 4  # samples shared


def test_the_protocol_version_pins_the_bits(reference):
    """The bits of a small sample and its loads, recorded with the PROTOCOL_VERSION they
    belong to (bit-identical on every x86-64 CPU and thread count). If this fails, the
    physics changed: bump `granrs.ensemble.PROTOCOL_VERSION` (old caches then
    recompute) and record the new digest under the new number."""
    # 2: the engine's spatial order of the disks (summation order), and the forces
    # recomputed after FIRE's restarts. 3: samples relaxed with sleeping disks.
    digests = {1: "78c6ce1da337f5b2", 2: "55bb3ffa10500429", 3: "9f2bb927fa817539"}
    b = reference[2]
    digest = hashlib.sha256(b"".join(b[k] for k in sorted(b))).hexdigest()[:16]
    assert ensemble.PROTOCOL_VERSION in digests, f"record the digest {digest} for this version"
    assert digest == digests[ensemble.PROTOCOL_VERSION], (
        f"the samples or loads changed (digest {digest}) without a bump of PROTOCOL_VERSION")


# ----- sharing one cache ------------------------------------------------------------------

def test_two_concurrent_runs_share_the_work_and_agree(reference, tmp_path):
    spec = EnsembleSpec(**SMALL)
    runs = [None, None]
    start = threading.Barrier(2)

    def go(k):
        start.wait()
        with cf.ThreadPoolExecutor(1) as ex:
            runs[k] = run_ensemble(spec, tmp_path, executor=ex, progress=False, poll_s=0.02)

    threads = [threading.Thread(target=go, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # Every task computed once, by one of the two; both see the same entries.
    assert computed(runs[0]) + computed(runs[1]) == 2 + 4
    assert runs[0].timings["waits"] + runs[1].timings["waits"] > 0
    assert bits(runs[0]) == bits(runs[1]) == reference[2]
    assert not list(tmp_path.rglob("*.claim")), "claims left behind"


def test_stale_claims_expire_and_fresh_ones_are_waited_for(reference, tmp_path, monkeypatch):
    # Two claims of a run on another machine: one an hour old (stale: taken over at
    # once), one its owner refreshes, then abandons. The file system's clock is the
    # test's: it moves only after the run has polled the fresh claim, 0.4 stale_after_s
    # per poll with a refresh while the owner lives (2.4 stale_after_s in all), then
    # 0.3 per poll without one. Driven by the polls, not by wall-clock margins: a
    # loaded machine changes how long it takes, not what the run sees.
    spec = EnsembleSpec(**SMALL)
    stale = 300.0
    run_dir = tmp_path / f"{spec.key()}@{spec.sample_key()}"
    samples = tmp_path / f"samples-{spec.sample_key()}"
    samples.mkdir(parents=True)
    foreign = json.dumps({"run": "other", "host": "another-machine", "pid": 12345})
    fresh = samples / "sample_0000.npz.claim"
    old = samples / "sample_0001.npz.claim"
    fresh.write_text(foreign)
    old.write_text(foreign)
    clock = {"t": 1.0e9}
    os.utime(fresh, (clock["t"], clock["t"]))
    os.utime(old, (clock["t"] - 3600, clock["t"] - 3600))
    cond = threading.Condition()
    seen = {"polls": 0, "fresh_stale_at": None, "old_stale": None}
    claim_stale = _claims.claim_stale

    def watched(claim, sharing):
        with cond:
            r = claim_stale(claim, sharing)
            if claim == fresh:
                seen["polls"] += 1
                if r and seen["fresh_stale_at"] is None:
                    seen["fresh_stale_at"] = clock["t"]
            elif claim == old and seen["old_stale"] is None:
                seen["old_stale"] = r
            cond.notify_all()
        return r

    monkeypatch.setattr(_claims, "fs_now", lambda folder: clock["t"])
    monkeypatch.setattr(_claims, "claim_stale", watched)
    out = {}

    def go():
        try:
            out["run"] = run_ensemble(spec, tmp_path, executor=cf.ThreadPoolExecutor(1), progress=False,
                                      stale_after_s=stale, poll_s=0.01)
        except BaseException as e:  # noqa: BLE001 - reported below
            out["error"] = e

    def next_poll(step: float, refresh: bool) -> None:
        """Waits for the run's next poll of the fresh claim, then moves the clock."""
        with cond:
            n = seen["polls"]
            assert cond.wait_for(lambda: seen["polls"] > n or "error" in out, 120), "the run stopped polling"
            clock["t"] += step
            if refresh:
                os.utime(fresh, (clock["t"], clock["t"]))

    t = threading.Thread(target=go)
    t.start()
    try:
        for _ in range(6):
            next_poll(0.4 * stale, refresh=True)
        last_refresh = clock["t"]
        with cond:
            assert seen["fresh_stale_at"] is None, "a refreshed claim was taken over"
        while True:
            with cond:
                if seen["fresh_stale_at"] is not None or "error" in out:
                    break
            next_poll(0.3 * stale, refresh=False)
    finally:
        t.join(300)
    assert "error" not in out, out.get("error")
    # The old claim was stale at once; the fresh one after 4 polls without a refresh
    # (1.2 stale_after_s), not after 3 (0.9).
    assert seen["old_stale"] is True
    assert seen["fresh_stale_at"] - last_refresh == pytest.approx(1.2 * stale, rel=1e-9)
    run = out["run"]
    assert computed(run) == 6 and bits(run) == reference[2]
    assert run.cache == run_dir and not list(tmp_path.rglob("*.claim"))


def test_a_worker_killed_mid_task_is_retried_with_the_same_bits(reference, tmp_path):
    spec = EnsembleSpec(**SMALL)
    result = {}

    def go():
        try:
            result["run"] = run_ensemble(spec, tmp_path, max_workers=2, progress=False, poll_s=0.05)
        except BaseException as e:  # noqa: BLE001 - reported below
            result["error"] = e

    t = threading.Thread(target=go)
    t.start()
    killed = None
    deadline = time.monotonic() + 60
    while killed is None and time.monotonic() < deadline and t.is_alive():
        for claim in tmp_path.rglob("*.claim"):
            try:
                pid = json.loads(claim.read_text())["pid"]
            except (OSError, ValueError, KeyError):
                continue
            if pid != os.getpid():
                os.kill(pid, signal.SIGKILL)
                killed = claim.name
                break
        time.sleep(0.002)
    t.join(120)
    assert killed is not None, "no task was caught running"
    assert "error" not in result, result.get("error")
    run = result["run"]
    assert run.timings["pool_restarts"] >= 1
    assert bits(run) == reference[2]
    assert not list(tmp_path.rglob("*.claim"))


class Inline(cf.Executor):
    """Runs each task in `submit`; refuses the submissions numbered in `refuse` (from 1)
    as a process pool does once one of its workers has died."""

    def __init__(self, refuse=()):
        self.refuse, self.calls = set(refuse), 0

    def submit(self, fn, *args, **kwargs):
        self.calls += 1
        if self.calls in self.refuse:
            raise BrokenProcessPool("a worker died")
        fut = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 - handed to the caller, as a pool does
            fut.set_exception(e)
        return fut


def test_a_pool_that_breaks_between_its_results_and_the_next_submission_is_replaced(
        reference, tmp_path, monkeypatch):
    """A worker can die after the pool's last result and before the run submits the
    next task (the loads of a sample just prepared): the pool then refuses the task.
    The run gives its tasks to a new pool, with the same bits; a pool the caller
    handed in is the caller's, and its failure is raised."""
    pools = []

    def pool(max_workers):
        # The first pool refuses its third submission (a load, after both samples).
        pools.append(Inline(refuse={3} if not pools else ()))
        return pools[-1]

    monkeypatch.setattr(ensemble, "process_pool", pool)
    run = run_ensemble(EnsembleSpec(**SMALL), tmp_path / "own", max_workers=1, progress=False)
    assert run.timings["pool_restarts"] == 1 and len(pools) == 2
    assert computed(run) == 2 + 4 and bits(run) == reference[2]
    with pytest.raises(BrokenProcessPool):
        run_ensemble(EnsembleSpec(**SMALL), tmp_path / "given", executor=Inline(refuse={3}), progress=False)
    # A pool that breaks again and again: given up after 3 restarts per worker.
    monkeypatch.setattr(ensemble, "process_pool", lambda max_workers: Inline(refuse=range(1, 100)))
    with pytest.raises(BrokenProcessPool, match="broke 4 times"):
        run_ensemble(EnsembleSpec(**SMALL), tmp_path / "always", max_workers=1, progress=False)


def test_sleeping_off_keeps_the_keys_written_before_it_existed(monkeypatch):
    """Sleeping off gives the bits of the engine before it could sleep (the digests of
    tests/test_sleep.py), so its options and constants stay out of the keys: with
    ``sleep=False`` the paper's ensemble has the keys of version 2 of the protocol's
    bits but for the version itself. The default sleeps (version 3): its own keys."""
    spec = EnsembleSpec()
    off = EnsembleSpec(prepare_kw={"sleep": False}, load_kw={})
    assert off.sample_key() != spec.sample_key()
    on = EnsembleSpec(prepare_kw={"sleep": True})
    assert len({on.sample_key(), off.sample_key(), spec.sample_key()}) == 3
    # with sleeping on, its thresholds are part of the sample key, and not when it is off
    from granrs.protocol import prepare

    key_on, key_default, key_off = on.sample_key(), spec.sample_key(), off.sample_key()
    monkeypatch.setitem(prepare.SLEEP_DEFAULTS, "window", prepare.SLEEP_DEFAULTS["window"] + 1)
    assert on.sample_key() != key_on
    assert off.sample_key() == key_off
    monkeypatch.setitem(prepare.SAMPLE_SLEEP, "relax", {"stages": [1e-2, 1e-3], "sleep_fraction": 0.05})
    assert spec.sample_key() != key_default and off.sample_key() == key_off
    monkeypatch.undo()
    monkeypatch.setattr(ensemble, "PROTOCOL_VERSION", 2)
    assert (off.key(), off.sample_key()) == ("687e3bd56d", "93afb83b55")
