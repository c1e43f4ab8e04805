"""The floor: a row of fixed, non-touching disks at ``z = 0``
whose radii and gaps set the periodic width. Reads the paper's parameters
(`granrs.protocol.paper`); knows nothing of simulations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._util import check_count
from .paper import PAPER, radii_range

__all__ = ["Floor", "make_floor"]


@dataclass(frozen=True)
class Floor:
    """A row of fixed, non-touching disks at ``z = 0`` spanning the periodic width.

    ``gaps[k]`` is the surface-to-surface gap between disk ``k`` and disk ``k + 1``
    (the last one wraps around to disk 0 through the periodic boundary).
    """

    x: np.ndarray
    radius: np.ndarray
    gaps: np.ndarray
    width: float


def make_floor(
    n_floor: int = PAPER["n_floor"],
    *,
    r_min: float | None = None,
    r_max: float = PAPER["r_max"],
    radius_range: tuple[float, float] | None = None,
    floor_gap: tuple[float, float] = PAPER["floor_gap"],
    rng: np.random.Generator | int | None = None,
) -> Floor:
    """The paper's floor: ``n_floor`` disks with radii uniform in
    ``radius_range`` (default ``(1.2 r_min, r_max)``), centres at ``z = 0``, separated
    by gaps uniform in ``floor_gap`` (in units of ``r_min``); the periodic width is the
    sum of the diameters and gaps. Gaps must stay in ``(0, 2)`` ``r_min`` so that
    no disk touches another and no bulk disk (radius >= ``r_min``) falls through.

    >>> f = make_floor(160, rng=0)
    >>> 170 < f.width / 1.5 < 175            # width in <d> = 1.5 R_max
    True
    """
    n_floor = check_count("n_floor", n_floor, 2)
    r_min, r_max = radii_range(r_min, r_max)
    lo, hi = radius_range if radius_range is not None else (PAPER["floor_r_min_factor"] * r_min, r_max)
    if not (0 < lo <= hi):
        raise ValueError(f"radius_range = {(lo, hi)}: need 0 < low <= high")
    g_lo, g_hi = (float(v) for v in floor_gap)
    if not (0.0 < g_lo <= g_hi < 2.0):
        raise ValueError(
            f"floor_gap = {floor_gap}: need 0 < low <= high < 2 (in units of r_min) so that the floor "
            "disks do not touch and no bulk disk falls through")
    rng = np.random.default_rng(rng)
    radius = rng.uniform(lo, hi, n_floor)
    gaps = rng.uniform(g_lo, g_hi, n_floor) * r_min
    step = radius + gaps + np.roll(radius, -1)       # centre k -> centre k+1
    x = np.concatenate([[0.0], np.cumsum(step[:-1])]) + radius[0]
    width = float(np.sum(2.0 * radius + gaps))
    return Floor(x=x, radius=radius, gaps=gaps, width=width)

