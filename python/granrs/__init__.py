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
from . import analysis

__all__ = ["InstabilityError", "Scene", "Simulation", "__version__"]
