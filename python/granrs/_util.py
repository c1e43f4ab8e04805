"""Helpers every layer shares: argument checks, progress bars, atomic file writes.

Nothing here knows about scenes or samples; each helper is the one way the package
does its job (one tqdm set-up, one temporary-file-and-rename), so that a change to
it changes every caller alike.
"""

from __future__ import annotations

import errno
import math
import os
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = ["check_positive", "check_finite", "check_count", "per_item", "progress_bar", "atomic_write", "write_error", "read_npz"]


def check_positive(name: str, value: float) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` unless finite and > 0."""
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} = {value!r}: must be a finite number > 0")
    return v


def check_finite(name: str, value: float, what: str = "number") -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` unless finite."""
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} = {value!r}: must be a finite {what}")
    return v


def check_count(name: str, value: int, minimum: int) -> int:
    """``value`` as an int, or ``ValueError`` naming ``name`` unless an integer >= ``minimum``."""
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: must be an integer >= {minimum}") from None
    if v != value or v < minimum:
        raise ValueError(f"{name} = {value!r}: must be an integer >= {minimum}")
    return v


def per_item(name: str, value: Any, shape: tuple[int, ...], what: str = "id") -> np.ndarray:
    """``value`` as a float array of ``shape`` (a scalar repeated, or one value per
    item), a fresh contiguous copy; or ``ValueError`` naming ``name``, its shape and
    what it should have been."""
    a = np.asarray(value, dtype=np.float64)
    try:
        return np.broadcast_to(a, shape).copy()
    except ValueError:
        raise ValueError(f"{name}: {a.size} values (shape {a.shape}) for {shape[0] if shape else 1} {what}s: "
                         f"expected a scalar or one value per {what}") from None


def progress_bar(progress: bool | None, total: int | None, desc: str, unit: str, *, leave: bool = False) -> Any:
    """A tqdm bar, or ``None`` when ``progress`` is false. ``progress=None`` is
    automatic: a bar only when standard error is an interactive terminal. The
    caller closes the bar (``bar.close()``) when its work ends."""
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=leave, mininterval=0.5)


@contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[IO[bytes]]:
    """Opens a temporary file beside ``path`` for binary writing and renames it onto
    ``path`` when the block ends without an error (removes it otherwise): a reader
    never sees a half-written file, and an interrupted writer leaves the old one in
    place. The temporary name is unique to the process and the call, so that several
    writers of one path (runs sharing an ensemble cache) never write into one file."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(tmp, "wb") as fh:
            yield fh
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        if e.filename not in (None, str(tmp)):
            raise   # about another file the block read: its own message names it
        raise write_error(path, e) from e
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


#: What a failed write says, for the errors that mean "no room" (the rest: the system's words).
_WRITE_REASONS = {errno.ENOSPC: "the disk is full (no space left on device)", errno.EDQUOT: "the disk quota is exceeded",
                  errno.EFBIG: "the file is too large for the file system"}


def write_error(path: str | os.PathLike, e: OSError) -> OSError:
    """The error of a failed write of ``path``: an `OSError` of the same errno (so the
    same subclass) whose message names the file and says why in words, e.g.
    ``[Errno 28] writing failed, the disk is full (no space left on device); nothing
    was written to it (an earlier file there is untouched): 'cache/point_0000.npz'``."""
    reason = _WRITE_REASONS.get(e.errno) or e.strerror or str(e)
    return OSError(e.errno, f"writing failed, {reason}; nothing was written to it "
                            "(an earlier file there is untouched)", str(path))


def read_npz(path: str | os.PathLike, what: str) -> dict:
    """Every array of the ``.npz`` archive ``path`` (one written by ``numpy.savez``),
    read without trusting it: ``ValueError`` naming the file, unless it is a zip
    archive of ``.npy`` members, each named once, of a plain (not object) dtype, whose
    header's shape and dtype account for exactly the bytes it holds (so that a
    damaged or forged count is refused before anything is allocated for it), whose
    checksum holds. ``what`` names the kind of file in the messages ("granrs save
    file"). A missing file is ``FileNotFoundError``."""
    import zipfile
    import zlib

    path = Path(path)
    try:
        size = path.stat().st_size
        if path.is_dir():
            raise IsADirectoryError(21, "is a folder")
        if size == 0:
            raise ValueError(f"{path}: not a readable {what}: empty file (0 bytes)")
        if not zipfile.is_zipfile(path):
            raise ValueError(f"{path}: not a readable {what}: not a .npz (zip) archive (truncated?)")
        out = {}
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                name = info.filename
                if not name.endswith(".npy"):
                    raise ValueError(f"{path}: member {name!r} is not a .npy array; not a {what}")
                key = name[:-4]
                if key in out:
                    raise ValueError(f"{path}: member {name!r} appears twice; not a {what}")
                with z.open(info) as fh:
                    try:
                        version = np.lib.format.read_magic(fh)
                        if version == (1, 0):
                            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                        elif version == (2, 0):
                            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                        else:
                            raise ValueError(f"format version {version}; expected 1.0 or 2.0")
                    except (zipfile.BadZipFile, zlib.error, EOFError, OSError):
                        raise
                    except Exception as e:   # numpy's header parser raises several kinds  # noqa: BLE001
                        msg = " ".join(str(e).split())[:200]
                        raise ValueError(f"{key}: unreadable .npy header ({type(e).__name__}: {msg})") from None
                    if dtype.hasobject:
                        raise ValueError(f"{key}: an array of Python objects ({dtype}); granrs never writes one")
                    count = math.prod(shape)
                    want = count * dtype.itemsize
                    have = info.file_size - fh.tell()
                    if want != have:
                        raise ValueError(f"{key}: its header says {dtype} of shape {shape} ({want:,} bytes) "
                                         f"but it holds {have:,} bytes")
                    raw = fh.read(want)
                    if len(raw) != want or fh.read(1):
                        raise ValueError(f"{key}: {len(raw):,} bytes of data for {want:,}")
                arr = np.frombuffer(raw, dtype=dtype, count=count) if count and dtype.itemsize else \
                    np.zeros(count, dtype=dtype)
                out[key] = arr.reshape(shape, order="F" if fortran else "C").copy()
        return out
    except FileNotFoundError:
        raise
    except ValueError as e:
        if str(e).startswith(f"{path}: "):
            raise
        raise ValueError(f"{path}: not a readable {what} ({e})") from None
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, KeyError, NotImplementedError, RuntimeError,
            TypeError, OverflowError, SyntaxError) as e:
        raise ValueError(f"{path}: not a readable {what} ({type(e).__name__}: {e})") from None
