"""Shared test setup: LAMMPS from PyPI.

The ``lammps`` wheel (a test dependency) links ``libmpi.so.12`` from the ``mpich``
wheel, which it installs into the environment's ``lib`` folder, outside the
loader's search path. Preloading that library lets ``import lammps`` work in this
process, and adding the folder to ``LD_LIBRARY_PATH`` lets the ``lmp`` executable
run as a subprocess. Without the wheels nothing changes and the LAMMPS tests skip.
"""

import ctypes
import os
import sys
from pathlib import Path

_lib = Path(sys.prefix) / "lib"
if (_lib / "libmpi.so.12").exists():
    os.environ["LD_LIBRARY_PATH"] = os.pathsep.join(
        p for p in (str(_lib), os.environ.get("LD_LIBRARY_PATH", "")) if p)
    try:
        ctypes.CDLL(str(_lib / "libmpi.so.12"), mode=ctypes.RTLD_GLOBAL)
    except OSError:
        pass
