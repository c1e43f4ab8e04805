"""The paper's samples and loads.

This package owns the preparation protocol of Goldenberg et al.: the floor of
fixed, non-touching disks, the sequential deposition of the bulk grains, the
relaxation to the numerically static *unloaded* state, and the loads applied to
copies of it (a point load on a top disk, a uniform load on the top layer) with
their *response* at the floor. One room per job, each importing only the rooms
above it in this list (and `granrs.Simulation`, `granrs.Scene`, `granrs.cg`):

- `paper`: the paper's parameters (`PAPER`, `paper_density`), the one home
  every layer reads;
- `floor`: the floor (`make_floor`);
- `deposit`: sequential deposition (`deposit`);
- `report`: measurements on a sample (`pile_height`, `packing_fraction`,
  `rattlers`, `floor_fz`, `force_measures`, `sample_report`, `format_report`);
- `prepare`: floor, deposition and relaxation together (`prepare_sample`);
- `loads`: loads and their response (`apply_load`, `point_load`,
  `uniform_load`, `remove_load`, `LoadResponse`);
- `measures`: a load's contact changes and the Poisson ratio
  (`contact_changes`, `poisson_ratio`).

Every public name is importable from ``granrs.protocol`` itself.

Units and conventions
---------------------
Lengths are in the user's units; the defaults are the paper's, ``<m> = g =
R_max = 1`` (so ``R_min = 0.5`` and ``<d> = 1.5``): the areal density is chosen
so that the *expected* bulk mass is 1 (``rho = 1 / (pi <R^2>)`` for radii
uniform in ``(R_min, R_max)``). Reports quote lengths also in ``<d>``, the
expected bulk diameter ``R_min + R_max``. ``x`` is horizontal and periodic,
``z`` vertical, gravity along ``-z``; floor centres sit at ``z = 0``.

Floor forces (`floor_fz`) are ``f_iz``, the vertical contact force exerted
*on* floor disk ``i`` by the grains (negative: the floor is pushed down); the
floor stress is ``sigma_zz = -sum f_iz (kernel)``. A vertical
compressive load ``F0`` therefore changes ``sum_i f_iz`` by ``-F0``.

Choices made where the paper is silent (and why)
------------------------------------------------
- Floor gaps are uniform in ``floor_gap = (0.01, 0.05) R_min``: non-touching,
  far below ``2 R_min`` (nothing falls through) and small, so that the width is
  about 172 ``<d>`` for 160 floor disks.
- Deposition goes by default in *layers* (`deposit` also releases grains above
  the top of the pile or of the final system, one at a time or as a rain, and
  deposits at another friction coefficient ``mu_dep``): each layer is a random sequential adsorption of
  the next grains (radii pre-drawn, in order, so that rejection does not bias
  the size distribution) at random ``x``, horizontally disjoint from each other,
  each released from rest ``drop_gap`` (0.05 ``<d>``) above the highest disk
  under it, in the pile or still falling. The next layer goes in as soon as 90%
  (``clear_fraction``) of the previous one has landed (touched something) or
  fallen by its own diameter; new grains go in above the stragglers (the height
  rule sees them), so nothing overlaps on insertion, many grains are in flight
  at once, and none falls from much more than a diameter above what is under
  it. The last layer lands completely before the relaxation.
- Deposition runs with the physical dynamics (contact dashpots) at a step of
  ``t_c / 25`` for the lightest pair the radii allow (``deposit_dt_factor=2``:
  half the steps; packing fraction and coordination stay within the
  sample-to-sample scatter). The finished sample goes back to the engine's
  default ``t_c / 50`` before the final relaxation; that one and every loaded
  relaxation use FIRE (`granrs.Simulation.relax`), the engine's default.
- The pile height ``h`` is the mean, over vertical lines spaced by ``<d>/4``,
  of the top of the highest disk crossing the line; the packing fraction is
  measured in the band ``2 <d> < z < h - 2 <d>`` (away from floor and surface).
- Rattlers are free disks with fewer than 2 contacts, removed iteratively (under
  gravity a static sample has none: a disk with fewer than 2 contacts falls); the
  coordination number is the mean number of contacts of the other free disks
  (contacts with the floor included). Sliding contacts are those at the Coulomb
  bound (the engine's flag); the report also counts those at >= 95% of it.
- Slow removal of a load (`remove_load`) is a staircase of ``stages`` equal
  decrements over ``ramp_time`` (the engine ramps loads up, not down).

Examples
--------
>>> import granrs
>>> sample = granrs.prepare_sample(seed=1, n_bulk=200, n_floor=16, progress=False)
>>> sample.metadata["sample"]["converged"]
True
>>> resp = granrs.point_load(sample, x=0.5 * sample.width, F0=1.0, progress=False)
>>> bool(abs(-resp.dfz.sum() - 1.0) < 0.02)   # the floor carries the extra unit load
True
"""

from __future__ import annotations

from .deposit import FEEDS, RELEASES, deposit
from .floor import Floor, make_floor
from .loads import (
    LOAD_FIRE_DT_MAX,
    LOAD_RAMP,
    LoadResponse,
    apply_load,
    default_ramp_time,
    point_load,
    remove_load,
    top_disk,
    top_layer,
    uniform_forces,
    uniform_load,
)
from .measures import contact_changes, poisson_ratio
from .paper import PAPER, paper_density
from .prepare import SAMPLE_SLEEP, prepare_sample
from .report import FORCE_BINS, NEAR_COULOMB, floor_fz, force_measures, format_report, packing_fraction, pile_height, rattlers, sample_report

__all__ = [
    "PAPER",
    "Floor",
    "LoadResponse",
    "paper_density",
    "make_floor",
    "deposit",
    "RELEASES",
    "FEEDS",
    "force_measures",
    "FORCE_BINS",
    "NEAR_COULOMB",
    "contact_changes",
    "poisson_ratio",
    "prepare_sample",
    "SAMPLE_SLEEP",
    "sample_report",
    "format_report",
    "pile_height",
    "packing_fraction",
    "rattlers",
    "floor_fz",
    "top_disk",
    "top_layer",
    "apply_load",
    "point_load",
    "uniform_load",
    "remove_load",
    "LOAD_FIRE_DT_MAX",
    "LOAD_RAMP",
    "default_ramp_time",
]
