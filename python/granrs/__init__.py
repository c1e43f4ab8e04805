"""granrs — fast, accurate mechanics of 2D granular packings.

Discrete-element simulation of polydisperse frictional disks (Cundall–Strack),
coarse graining of the contact forces into stress fields, and the analysis of
stress plateaus and fluctuations (Goldenberg et al.).

Coordinates are ``(x, z)``: ``x`` periodic, ``z`` vertical, gravity along ``-z``.
The force of a pair ``(i, j)`` is the force by ``j`` on ``i``; stress is
compressive positive.
"""

from . import lammps
from ._granrs import InstabilityError, __version__
from ._scene import Scene
from .cg import (
    KERNELS,
    contact_segments,
    density,
    density_from_arrays,
    floor_forces,
    floor_stress,
    floor_stress_derivatives,
    floor_stress_from_forces,
    kinetic_stress,
    kinetic_stress_from_arrays,
    stress,
    stress_from_contacts,
    stress_grid,
)
from .protocol import (
    LoadResponse,
    apply_load,
    format_report,
    make_floor,
    point_load,
    prepare_sample,
    remove_load,
    sample_report,
    top_disk,
    top_layer,
    uniform_load,
)
from .linear import LinearSolver, linear_response
from .quasistatic import QuasiStaticResponse, quasistatic_load, quasistatic_response, quasistatic_uniform_load
from .simulation import Simulation

__all__ = [
    "InstabilityError", "Scene", "Simulation", "__version__",
    # coarse graining (granrs.cg)
    "KERNELS", "contact_segments", "density", "density_from_arrays", "floor_forces", "floor_stress",
    "floor_stress_derivatives", "floor_stress_from_forces", "kinetic_stress", "kinetic_stress_from_arrays",
    "stress", "stress_from_contacts", "stress_grid",
    # the paper's samples and loads (granrs.protocol); LAMMPS interop (granrs.lammps)
    "lammps", "LoadResponse", "apply_load", "format_report", "make_floor", "point_load", "prepare_sample",
    "remove_load", "sample_report", "top_disk", "top_layer", "uniform_load",
    # the linear response of a static sample (granrs.linear)
    "LinearSolver", "linear_response",
    # the quasi-static response to a finite load (granrs.quasistatic)
    "QuasiStaticResponse", "quasistatic_load", "quasistatic_response", "quasistatic_uniform_load",
]

# Heavy subpackages (scipy, matplotlib) load on first use: `import granrs` stays fast.
_LAZY = ("analysis", "ensemble", "figures", "plot", "reproduce", "synthetic", "bench")


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'granrs' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
