"""`granrs.Scene`: what a scene contains, before it runs.

The defaults (gravity, density, the contact law) are the engine core's, read from
it (`granrs._granrs.scene_defaults`) so that Python and Rust share one home; the
paper's values (`granrs.protocol.PAPER`) read the same. A disk's mass
``density * pi * r**2`` is computed by the core too (`granrs._granrs.disk_masses`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import _granrs

__all__ = ["Scene", "disk_arrays"]

_DEFAULTS = _granrs.scene_defaults()


def _finite(name: str, value: float, *, positive: bool = False, nonneg: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0) or (nonneg and v < 0):
        need = "> 0" if positive else ">= 0" if nonneg else "finite"
        raise ValueError(f"{name} = {value!r}: must be a finite number {need}".replace("number finite", "number"))
    return v


def disk_arrays(x, z, radius, mass=None, fixed=False):
    """Broadcasts the per-disk inputs against each other into contiguous 1-D arrays:
    ``(x, z, radius, mass or None, fixed)``."""
    arrays = [np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (x, z, radius)]
    try:
        x, z, radius = np.broadcast_arrays(*arrays)
    except ValueError:
        shapes = ", ".join(f"{k} {a.shape}" for k, a in zip(("x", "z", "radius"), arrays))
        raise ValueError(f"x, z and radius: shapes {shapes} do not match: expected scalars or one value "
                         f"per disk") from None
    if x.ndim != 1:
        raise ValueError(f"x, z, radius must be 1-D (got shape {x.shape})")
    n = len(x)
    fixed_a = np.ascontiguousarray(np.broadcast_to(np.asarray(fixed, dtype=bool), (n,)))
    mass_a = None if mass is None else np.ascontiguousarray(np.broadcast_to(np.asarray(mass, dtype=np.float64), (n,)))
    x, z, radius = (np.ascontiguousarray(a) for a in (x, z, radius))
    return x, z, radius, mass_a, fixed_a


@dataclass
class Scene:
    """A periodic 2D box of disks with gravity and the Cundall–Strack contact law.

    Coordinates are ``(x, z)``: ``x`` horizontal and periodic with period ``width``,
    ``z`` vertical with gravity along ``-z``. Units are the user's; the paper uses
    ``<m> = g = R_max = 1``.

    Parameters
    ----------
    width : periodic box width in x (required, > 0).
    gravity : g along -z; 0 switches gravity off.
    kn, kt : normal and tangential spring stiffness (kn > 0, kt >= 0).
    mu : Coulomb friction; 0 is frictionless (no history or torques are kept).
    damping_ratio : normal dashpot as a fraction of critical, per pair.
    density : areal density giving masses ``density * pi * r**2`` when none are given.
    clamp_normal : clamp the normal force at zero (default: not clamped, as LAMMPS).
    mu_fixed : Coulomb friction of contacts between a free and a fixed disk (a floor
        or wall of another material); ``None`` (default): ``mu``.

    Examples
    --------
    >>> import granrs
    >>> scene = granrs.Scene(width=10.0, gravity=0.0, mu=0.0)
    >>> ids = scene.add_disks([1.0, 3.0], [0.0, 0.0], 0.5)
    >>> ids.tolist()
    [0, 1]
    """

    width: float
    gravity: float = _DEFAULTS["gravity"]
    kn: float = _DEFAULTS["kn"]
    kt: float = _DEFAULTS["kt"]
    mu: float = _DEFAULTS["mu"]
    damping_ratio: float = _DEFAULTS["damping_ratio"]
    density: float = _DEFAULTS["density"]
    clamp_normal: bool = _DEFAULTS["clamp_normal"]
    mu_fixed: float | None = None
    x: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    z: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    radius: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    mass: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    fixed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)

    def __post_init__(self) -> None:
        self.width = _finite("width", self.width, positive=True)
        self.gravity = _finite("gravity", self.gravity)
        self.kn = _finite("kn", self.kn, positive=True)
        self.kt = _finite("kt", self.kt, nonneg=True)
        self.mu = _finite("mu", self.mu, nonneg=True)
        self.damping_ratio = _finite("damping_ratio", self.damping_ratio, nonneg=True)
        self.density = _finite("density", self.density, positive=True)
        if self.mu_fixed is not None:
            self.mu_fixed = _finite("mu_fixed", self.mu_fixed, nonneg=True)

    def __len__(self) -> int:
        return len(self.x)

    @property
    def n_disks(self) -> int:
        return len(self.x)

    def add_disks(self, x, z, radius, mass=None, fixed=False) -> np.ndarray:
        """Adds disks and returns their indices (int64).

        ``x``, ``z``, ``radius`` (and ``mass``, ``fixed``) are 1-D arrays or scalars,
        broadcast against each other. ``mass=None`` gives ``density * pi * r**2``.
        Fixed disks are never integrated and count as infinitely heavy in contacts.
        Nothing is added if any value is rejected (``ValueError`` names it).
        """
        x, z, radius, mass_a, fixed_a = disk_arrays(x, z, radius, mass, fixed)
        n = len(x)
        _granrs.validate_disks(self.width, x, z, radius, mass_a, fixed_a, first_id=len(self))
        if mass_a is None:
            mass_a = _granrs.disk_masses(self.density, radius)
        first = len(self)
        self.x = np.concatenate([self.x, x])
        self.z = np.concatenate([self.z, z])
        self.radius = np.concatenate([self.radius, radius])
        self.mass = np.concatenate([self.mass, mass_a])
        self.fixed = np.concatenate([self.fixed, fixed_a])
        return np.arange(first, first + n, dtype=np.int64)

    def params(self) -> dict:
        """The scalar parameters as a plain dict (for saving)."""
        return {
            "width": self.width,
            "gravity": self.gravity,
            "kn": self.kn,
            "kt": self.kt,
            "mu": self.mu,
            "damping_ratio": self.damping_ratio,
            "density": self.density,
            "clamp_normal": bool(self.clamp_normal),
            "mu_fixed": self.mu_fixed,
        }
