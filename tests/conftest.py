"""Shared test setup: LAMMPS from PyPI.

The ``lammps`` wheel (a test dependency) needs the MPI library of the ``mpich``
wheel, outside the loader's search path: `granrs.lammps.preload_mpi` loads it into
this process. Without the wheels nothing changes and the LAMMPS tests skip; a
preload that fails is kept in `LAMMPS_PRELOAD_ERROR` for their skip reason.
"""

from granrs.lammps import preload_mpi

LAMMPS_PRELOAD_ERROR: str | None = preload_mpi()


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
