"""Claims on cache entries: runs that share a cache share its work.

A task that finds its entry missing (or corrupt) claims it before computing it: it
creates ``<entry>.claim`` atomically (a hard link of a unique file, or an exclusive
create where the file system has no links), keeps the claim's time fresh by a
heartbeat while it computes, and removes it when the entry is written. Another run that
finds the claim waits and polls; a claim whose owner is dead (same host, no such
process) or whose time has gone ``stale_after_s`` without a refresh (judged on the file
system's clock, so machines whose clocks differ agree) is broken and taken over. The
claims' temporary names carry the host and the process, so that a run can sweep what
its own killed processes left (`granrs.ensemble`).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from ._util import write_error

__all__ = ["Sharing", "shared_entry"]

def unique_name(path: Path, what: str) -> Path:
    """A name beside ``path`` that no other process or run uses."""
    return path.with_name(f"{path.name}.{what}.{HOST}.{os.getpid()}.{uuid.uuid4().hex[:8]}")


def verify(path: Path, check) -> str | None:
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


HOST = socket.gethostname()


@dataclass(frozen=True)
class Sharing:
    """How a run shares a cache: its id (in the claims it writes) and when another
    run's claim counts as abandoned."""

    run_id: str
    stale_after_s: float = 300.0

    @property
    def heartbeat_s(self) -> float:
        return self.stale_after_s / 5


def claim_path(entry: Path) -> Path:
    return entry.with_name(entry.name + ".claim")


def take_claim(entry: Path, sharing: Sharing) -> Path | None:
    """Creates ``<entry>.claim`` atomically; its path, or ``None`` if it exists."""
    claim = claim_path(entry)
    tmp = unique_name(claim, "new")
    try:
        try:
            tmp.write_text(json.dumps({"run": sharing.run_id, "host": HOST, "pid": os.getpid(), "time": time.time()}))
        except OSError as e:   # a full disk: the error names the claim, nothing is left of it
            raise write_error(claim, e) from e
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
                try:
                    with os.fdopen(fd, "w") as fh:
                        fh.write(tmp.read_text())
                except OSError as e:   # no half-written claim stays behind
                    claim.unlink(missing_ok=True)
                    raise write_error(claim, e) from e
                return claim
        # NFS: link may report an error although it succeeded; the link count decides.
        return claim if os.stat(tmp).st_nlink == 2 else None
    finally:
        tmp.unlink(missing_ok=True)


def pid_dead(pid: int) -> bool:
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


def fs_now(folder: Path) -> float:
    """The file system's clock (which sets the claims' times), read by touching a file:
    runs on machines whose clocks differ agree on it."""
    probe = folder / f".clock.{HOST}.{os.getpid()}.{threading.get_ident()}"
    probe.touch()
    try:
        return probe.stat().st_mtime
    finally:
        probe.unlink(missing_ok=True)


def claim_stale(claim: Path, sharing: Sharing) -> bool:
    try:
        st = claim.stat()
        info = json.loads(claim.read_text() or "{}")
    except FileNotFoundError:
        return True
    except (OSError, ValueError):
        info = {}
    if info.get("host") == HOST and isinstance(info.get("pid"), int) and pid_dead(info["pid"]):
        return True
    return fs_now(claim.parent) - st.st_mtime > sharing.stale_after_s


def break_claim(claim: Path) -> None:
    """Removes a stale claim (renamed first, so that only one run removes it)."""
    aside = unique_name(claim, "stale")
    try:
        os.rename(claim, aside)
    except FileNotFoundError:
        return
    aside.unlink(missing_ok=True)


def ours(claim: Path, sharing: Sharing) -> bool:
    """Whether ``claim`` is still this run's: not broken as stale and taken by another
    run (a run stopped longer than ``stale_after_s``, a suspended machine)."""
    try:
        return json.loads(claim.read_text()).get("run") == sharing.run_id
    except FileNotFoundError:
        return False
    except (OSError, ValueError, AttributeError):
        return True   # unreadable: leave the decision to the time stamp


def release_claim(claim: Path, sharing: Sharing) -> None:
    """Removes this run's claim; one another run has taken over is theirs, and stays."""
    if ours(claim, sharing):
        claim.unlink(missing_ok=True)


@contextlib.contextmanager
def heartbeat(claim: Path, sharing: Sharing):
    """Refreshes the claim's time while the task runs (the engine releases the GIL),
    as long as the claim is this run's."""
    stop = threading.Event()

    def beat():
        while not stop.wait(sharing.heartbeat_s):
            if not ours(claim, sharing):
                return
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


def shared_entry(path: Path, check, compute, sharing: Sharing | None, note: dict) -> dict:
    """The common part of every task: use the cached entry at ``path`` if it is sound;
    otherwise claim it, compute it (``compute()`` writes it and returns a dict of
    timings) and release the claim. Returns ``note`` updated with ``cached`` (bool),
    ``wait`` (claimed by another live run: try again later) and ``corrupt`` (the
    reason, when a corrupt entry was recomputed)."""
    state = verify(path, check)
    if state is None:
        return {**note, "cached": True, "wall_s": 0.0}
    corrupt = None if state == "missing" else state
    if sharing is None:
        claim = None
    else:
        claim = take_claim(path, sharing)
        if claim is None:
            if not claim_stale(claim_path(path), sharing):
                return {**note, "wait": True}
            break_claim(claim_path(path))
            claim = take_claim(path, sharing)
            if claim is None:
                return {**note, "wait": True}
    try:
        if claim is not None and verify(path, check) is None:
            # finished by another run between our look and our claim
            return {**note, "cached": True, "wall_s": 0.0}
        with heartbeat(claim, sharing) if claim is not None else contextlib.nullcontext():
            out = compute()
    finally:
        if claim is not None:
            release_claim(claim, sharing)
    return {**note, **out, "cached": False, "corrupt": corrupt}
