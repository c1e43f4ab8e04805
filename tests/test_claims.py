"""Claims on cache entries (runs that share a cache share its work): both ways of
creating one atomically (a hard link of a unique file, or an exclusive create where
links fail), a long task kept by its owner's heartbeat while another run polls, and a
dead owner's claim taken over only once it has gone ``stale_after_s`` without a
refresh.

Staleness is judged on the file system's clock. Here that clock is the test's own
(`Clock`): it moves only when the test moves it, the owner's heartbeat stamps the
claim with it, and the test waits for events (a task started, a heartbeat, a poll)
instead of sleeping through wall-clock margins, so that a loaded machine changes
nothing but the duration.
"""

import errno
import json
import os
import threading
from pathlib import Path

import pytest

from granrs import _claims
from granrs._claims import Sharing

WAIT_S = 60.0   # for an event that must come; only a broken run waits this long


class Clock:
    """The file system's clock, moved by the test. ``beats`` counts the refreshes of
    claims (the heartbeat's ``os.utime``), each stamped with the clock's time under
    the same lock as `advance`, so that a beat counted after an advance carries the
    new time."""

    def __init__(self, t0: float):
        self.t = t0
        self.beats = 0
        self.cond = threading.Condition()

    def advance(self, dt: float) -> None:
        with self.cond:
            self.t += dt

    def wait_beats(self, n: int) -> None:
        with self.cond:
            assert self.cond.wait_for(lambda: self.beats >= n, WAIT_S), "the owner's heartbeat stopped"


@pytest.fixture
def clock(monkeypatch):
    c = Clock(1.0e9)
    real_utime = os.utime

    def utime(path, times=None, **kw):
        if times is None and str(path).endswith(".claim"):
            with c.cond:
                real_utime(path, (c.t, c.t), **kw)
                c.beats += 1
                c.cond.notify_all()
            return
        real_utime(path, times, **kw)

    monkeypatch.setattr(_claims, "fs_now", lambda folder: c.t)
    monkeypatch.setattr(os, "utime", utime)
    return c


def stamp(path: Path, t: float) -> None:
    """Sets the file's modification time (as its owner's refresh would, at time ``t``)."""
    os.utime(path, (t, t))


def holder(claim: Path) -> str:
    return json.loads(claim.read_text())["run"]


def fail_link(code: int):
    """An ``os.link`` that fails with ``code`` and creates nothing."""
    def link(src, dst, *a, **kw):
        raise OSError(code, os.strerror(code))
    return link


def check(path: Path) -> None:
    if path.read_text() != "done":
        raise ValueError("not done")


# ----- creating a claim ---------------------------------------------------------------

def test_a_claim_is_a_hard_link_and_a_second_one_fails(tmp_path):
    entry = tmp_path / "e.npz"
    a, b = Sharing("run-a"), Sharing("run-b")
    claim = _claims.take_claim(entry, a)
    assert claim == tmp_path / "e.npz.claim" and holder(claim) == "run-a"
    info = json.loads(claim.read_text())
    assert info["pid"] == os.getpid() and info["host"] == _claims.HOST
    assert claim.stat().st_nlink == 1          # the unique file it was linked from is gone
    assert _claims.take_claim(entry, b) is None
    assert holder(claim) == "run-a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.npz.claim"]


def test_without_hard_links_a_claim_is_an_exclusive_create(tmp_path, monkeypatch):
    # A file system without hard links (some network and FUSE ones) refuses link():
    # the claim is then created with O_CREAT | O_EXCL, holding the same text.
    calls = []

    def no_link(src, dst, *a, **kw):
        calls.append((src, dst))
        fail_link(errno.EPERM)(src, dst)

    monkeypatch.setattr(os, "link", no_link)
    real_open = os.open
    flags = []

    def spy_open(path, fl, *a, **kw):
        if str(path).endswith(".claim"):
            flags.append(fl)
        return real_open(path, fl, *a, **kw)

    monkeypatch.setattr(os, "open", spy_open)
    entry = tmp_path / "e.npz"
    claim = _claims.take_claim(entry, Sharing("run-a"))
    assert claim == tmp_path / "e.npz.claim" and holder(claim) == "run-a"
    assert len(calls) == 1 and flags and all(f & os.O_EXCL and f & os.O_CREAT for f in flags)
    # A second run, on the same file system: link fails, the exclusive create finds the claim.
    assert _claims.take_claim(entry, Sharing("run-b")) is None
    assert len(calls) == 2 and holder(claim) == "run-a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.npz.claim"]


def test_a_link_that_reports_an_error_but_succeeded_is_a_claim(tmp_path, monkeypatch):
    # NFS: the reply to a link() that succeeded may be lost, and the retried call
    # fails; the link count of the unique file says whether the claim is ours.
    real_link = os.link

    def link_then_fail(src, dst, *a, **kw):
        real_link(src, dst, *a, **kw)
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "link", link_then_fail)
    entry = tmp_path / "e.npz"
    claim = _claims.take_claim(entry, Sharing("run-a"))
    assert claim is not None and holder(claim) == "run-a"
    # A failing link with the claim already there (another run's): not ours, untouched.
    monkeypatch.setattr(os, "link", fail_link(errno.EIO))
    assert _claims.take_claim(entry, Sharing("run-b")) is None
    assert holder(claim) == "run-a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.npz.claim"]


def test_a_full_disk_while_writing_an_exclusive_claim_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(os, "link", fail_link(errno.EPERM))
    real_fdopen = os.fdopen

    class Full:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

        def write(self, _):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fdopen", lambda fd, *a, **kw: Full(real_fdopen(fd, *a, **kw)))
    with pytest.raises(OSError, match="disk is full") as e:
        _claims.take_claim(tmp_path / "e.npz", Sharing("run-a"))
    assert e.value.errno == errno.ENOSPC and "e.npz.claim" in str(e.value)
    assert list(tmp_path.iterdir()) == []


# ----- a long task and a poller ---------------------------------------------------------

def test_a_task_longer_than_stale_after_s_is_not_taken_over_while_its_owner_lives(tmp_path, clock):
    # The owner's task runs until the test lets it finish; meanwhile the clock moves
    # 0.6 stale_after_s at a time, to 6 stale_after_s in all, and after each move
    # (and the heartbeat that follows it) the other run polls. Every poll must find
    # a live claim. (The real seconds of stale_after_s only set the heartbeat's pace,
    # every stale_after_s / 5.)
    stale = 0.25
    owner, poller = Sharing("owner", stale), Sharing("poller", stale)
    entry = tmp_path / "e.npz"
    claim = tmp_path / "e.npz.claim"
    started, finish = threading.Event(), threading.Event()
    out = {}

    def compute():
        started.set()
        assert finish.wait(WAIT_S)
        entry.write_text("done")
        return {"wall_s": 0.0}

    def taken_over():
        raise AssertionError("the poller took over a live claim")

    def own():
        try:
            out["owner"] = _claims.shared_entry(entry, check, compute, owner, {"who": "owner"})
        except BaseException as e:  # noqa: BLE001 - reported below
            out["error"] = e

    t = threading.Thread(target=own)
    t.start()
    try:
        assert started.wait(WAIT_S)
        stamp(claim, clock.t)
        for k in range(10):
            with clock.cond:
                seen = clock.beats
            clock.advance(0.6 * stale)
            clock.wait_beats(seen + 1)
            # refreshed at the clock's new time (to the file system's timestamp resolution)
            assert abs(clock.t - claim.stat().st_mtime) < 1e-3, "the claim was not refreshed"
            assert _claims.shared_entry(entry, check, taken_over, poller, {}) == {"wait": True}
            assert holder(claim) == "owner"
        assert clock.t >= 1.0e9 + 5.9 * stale
    finally:
        finish.set()
        t.join(WAIT_S)
    assert "error" not in out, out.get("error")
    assert out["owner"]["cached"] is False and out["owner"]["who"] == "owner"
    assert not claim.exists()
    assert _claims.shared_entry(entry, check, taken_over, poller, {})["cached"] is True


def test_a_claim_no_one_refreshes_is_taken_over_once_stale_and_not_before(tmp_path, clock):
    # A claim of a run on another machine (its process cannot be looked up) that
    # stopped refreshing it: waited for up to stale_after_s on the clock, taken over
    # the poll after.
    stale = 300.0
    poller = Sharing("poller", stale)
    entry = tmp_path / "e.npz"
    claim = tmp_path / "e.npz.claim"
    claim.write_text(json.dumps({"run": "other", "host": "another-machine", "pid": 12345}))
    stamp(claim, clock.t)
    computed = []

    def compute():
        computed.append(clock.t)
        assert holder(claim) == "poller"      # its own claim, made after breaking the stale one
        entry.write_text("done")
        return {"wall_s": 0.0}

    for _ in range(4):                         # 0.25, 0.5, 0.75, 1.0 stale_after_s: still waited for
        clock.advance(0.25 * stale)
        assert _claims.shared_entry(entry, check, compute, poller, {}) == {"wait": True}
        assert holder(claim) == "other"
    clock.advance(0.01 * stale)
    r = _claims.shared_entry(entry, check, compute, poller, {})
    assert r["cached"] is False and computed == [clock.t]
    assert not claim.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["e.npz"]


def test_a_claim_of_a_dead_process_on_this_host_is_taken_over_at_once(tmp_path, clock):
    import subprocess
    import sys

    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                           check=True)
    dead = int(child.stdout)      # reaped: no process has this id (until the system reuses it)
    entry = tmp_path / "e.npz"
    claim = tmp_path / "e.npz.claim"
    claim.write_text(json.dumps({"run": "gone", "host": _claims.HOST, "pid": dead}))
    stamp(claim, clock.t)

    def compute():
        entry.write_text("done")
        return {"wall_s": 0.0}

    assert _claims.pid_dead(dead)
    assert _claims.shared_entry(entry, check, compute, Sharing("poller", 300.0), {})["cached"] is False
    assert not claim.exists()


def test_an_owner_whose_claim_was_taken_over_leaves_the_new_claim_alone(tmp_path, clock, monkeypatch):
    # An owner stopped longer than stale_after_s (a suspended machine) has had its
    # claim broken and taken by another run. Resumed, it neither refreshes that claim
    # nor removes it when its task ends: the claim is the other run's.
    stale = 0.25
    owner, poller = Sharing("owner", stale), Sharing("poller", stale)
    entry = tmp_path / "e.npz"
    claim = tmp_path / "e.npz.claim"
    started, finish = threading.Event(), threading.Event()
    looked = threading.Condition()
    verdicts = []
    ours = _claims.ours

    def watched(c, sharing):
        r = ours(c, sharing)
        with looked:
            verdicts.append((sharing.run_id, r))
            looked.notify_all()
        return r

    monkeypatch.setattr(_claims, "ours", watched)

    def compute():
        started.set()
        assert finish.wait(WAIT_S)
        entry.write_text("done")
        return {"wall_s": 0.0}

    out = {}
    t = threading.Thread(target=lambda: out.update(r=_claims.shared_entry(entry, check, compute, owner, {})))
    t.start()
    try:
        assert started.wait(WAIT_S)
        _claims.break_claim(claim)
        assert _claims.take_claim(entry, poller) == claim
        stamp(claim, clock.t - 1000.0)
        # the owner's heartbeat looks once more, finds the claim another's and stops
        with looked:
            assert looked.wait_for(lambda: ("owner", False) in verdicts, WAIT_S)
        assert claim.stat().st_mtime == pytest.approx(clock.t - 1000.0, abs=1e-3)
    finally:
        finish.set()
        t.join(WAIT_S)
    assert out["r"]["cached"] is False
    assert holder(claim) == "poller" and claim.stat().st_mtime == pytest.approx(clock.t - 1000.0, abs=1e-3)
