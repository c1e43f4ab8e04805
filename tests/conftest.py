"""Shared test setup: LAMMPS from PyPI.

The ``lammps`` wheel (a test dependency) links ``libmpi.so.12`` from the ``mpich``
wheel, which it installs into the environment's ``lib`` folder, outside the
loader's search path. Preloading that library lets ``import lammps`` work in this
process, and adding the folder to ``LD_LIBRARY_PATH`` lets the ``lmp`` executable
run as a subprocess. Without the wheels nothing changes and the LAMMPS tests skip;
a preload that fails is kept in `LAMMPS_PRELOAD_ERROR` for their skip reason.
"""

import ctypes
import os
import sys
from pathlib import Path

_lib = Path(sys.prefix) / "lib"
LAMMPS_PRELOAD_ERROR: str | None = None
if (_lib / "libmpi.so.12").exists():
    os.environ["LD_LIBRARY_PATH"] = os.pathsep.join(
        p for p in (str(_lib), os.environ.get("LD_LIBRARY_PATH", "")) if p)
    try:
        ctypes.CDLL(str(_lib / "libmpi.so.12"), mode=ctypes.RTLD_GLOBAL)
    except OSError as e:
        LAMMPS_PRELOAD_ERROR = f"{_lib / 'libmpi.so.12'} does not load: {e}"


# ----- one tiny run of the paper's job, shared by the test files that look at it -----------

import concurrent.futures as _cf  # noqa: E402

import pytest  # noqa: E402

#: ``reproduce`` on a tiny scene: every stage runs, in seconds.
TINY_REPRODUCE = dict(n_samples=2, n_loads=2, n_bulk=150, n_floor=16, uniform_samples=1)


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """``(out, summary)`` of `granrs.reproduce.reproduce` on `TINY_REPRODUCE` (a thread pool)."""
    from granrs.reproduce import reproduce

    out = tmp_path_factory.mktemp("reproduce")
    with _cf.ThreadPoolExecutor(max_workers=2) as ex:
        summary = reproduce(out, quick=True, executor=ex, progress=False, **TINY_REPRODUCE)
    return out, summary
