"""Helpers every layer shares: argument checks, progress bars, atomic file writes.

Nothing here knows about scenes or samples; each helper is the one way the package
does its job (one tqdm set-up, one temporary-file-and-rename), so that a change to
it changes every caller alike.
"""

from __future__ import annotations

import math
import os
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = ["check_positive", "check_count", "progress_bar", "atomic_write"]


def check_positive(name: str, value: float) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` unless finite and > 0."""
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} = {value!r}: must be a finite number > 0")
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
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
