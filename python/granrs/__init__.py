"""granrs — fast, accurate mechanics of 2D granular packings.

Discrete-element simulation of polydisperse frictional disks (Cundall–Strack),
coarse graining of the contact forces into stress fields, and the analysis of
stress plateaus and fluctuations (Goldenberg et al.).

Coordinates are ``(x, z)``: ``x`` periodic, ``z`` vertical, gravity along ``-z``.
The force of a pair ``(i, j)`` is the force by ``j`` on ``i``; stress is
compressive positive.
"""

from ._granrs import InstabilityError, __version__
from ._scene import Scene
from .simulation import Simulation

__all__ = ["InstabilityError", "Scene", "Simulation", "__version__"]

# The paper's samples and loads (SPEC section 4); LAMMPS interop.
from . import lammps  # noqa: E402
from .protocol import (  # noqa: E402
    LoadResponse,
    apply_load,
    floor_forces,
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

__all__ += [
    "lammps", "LoadResponse", "apply_load", "floor_forces", "format_report", "make_floor",
    "point_load", "prepare_sample", "remove_load", "sample_report", "top_disk", "top_layer",
    "uniform_load",
]
