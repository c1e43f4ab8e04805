"""The paper's parameters: the one home that every layer reads.

Goldenberg et al.'s scene in units ``<m> = g = R_max = 1``. The contact law's and
the scene's defaults (gravity, ``kn``, ``kt``, ``mu``, the damping ratio) belong to
the engine's core (its scene module, ``ContactParams::default``); `PAPER` reads
them from it through `granrs._granrs.scene_defaults`, as `granrs.Scene` does, so
the Rust engine, `granrs.Scene`, `granrs.prepare_sample`, the ensembles and
``python -m granrs reproduce`` cannot disagree. What the core does not know lives
here: the numbers of disks, the radii, the floor, the load, the ensemble's size.

Keys of `PAPER`: ``n_bulk``, ``n_floor`` (disks), ``r_max``, ``r_min`` (bulk radii),
``floor_r_min_factor`` (floor radii from ``factor * r_min`` to ``r_max``),
``floor_gap`` (floor gaps, in ``r_min``), ``mean_mass`` (expected bulk mass, which
fixes the density, `paper_density`), ``gravity``, ``kn``, ``kt_ratio`` (``kt / kn``),
``mu``, ``damping_ratio`` (the engine's), ``F0`` (the load, ``<m> g``),
``uniform_z_min_d`` (the top layer of the uniform load, in ``<d>``), ``n_samples``
and ``n_loads`` (the ensemble: samples, point loads per sample).
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Any

from .. import _granrs
from .._util import check_positive

__all__ = ["PAPER", "paper_density", "radii_range"]

_CORE = _granrs.scene_defaults()

#: The paper's scene, read-only.
PAPER: MappingProxyType[str, Any] = MappingProxyType({
    "n_bulk": 3600,
    "n_floor": 160,
    "r_max": 1.0,
    "r_min": 0.5,
    "floor_r_min_factor": 1.2,
    "floor_gap": (0.01, 0.05),
    "mean_mass": 1.0,
    "gravity": _CORE["gravity"],
    "kn": _CORE["kn"],
    "kt_ratio": _CORE["kt"] / _CORE["kn"],
    "mu": _CORE["mu"],
    "damping_ratio": _CORE["damping_ratio"],
    "F0": 7.0,
    "uniform_z_min_d": 20.5,
    "n_samples": 10,
    "n_loads": 11,
})


def radii_range(r_min: float | None, r_max: float) -> tuple[float, float]:
    """``(r_min, r_max)`` checked; ``r_min=None`` takes the paper's ratio ``r_min / r_max``."""
    r_max = check_positive("r_max", r_max)
    r_min = PAPER["r_min"] / PAPER["r_max"] * r_max if r_min is None else check_positive("r_min", r_min)
    if r_min > r_max:
        raise ValueError(f"r_min = {r_min} > r_max = {r_max}: need r_min <= r_max")
    return r_min, r_max


def paper_density(r_min: float = PAPER["r_min"], r_max: float = PAPER["r_max"],
                  mean_mass: float = PAPER["mean_mass"]) -> float:
    """Areal density giving an expected mass ``mean_mass`` to disks with radii uniform in
    ``(r_min, r_max)``: ``mean_mass / (pi <R^2>)``, ``<R^2> = (r_max^3 - r_min^3) / (3 (r_max - r_min))``.

    >>> round(paper_density(0.5, 1.0), 6)
    0.545674
    """
    r_min, r_max = radii_range(r_min, r_max)
    if r_max > r_min:
        r2 = (r_max**3 - r_min**3) / (3.0 * (r_max - r_min))
    else:
        r2 = r_max**2
    return check_positive("mean_mass", mean_mass) / (math.pi * r2)
