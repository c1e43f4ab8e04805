"""Measures that tell packings apart beyond the sample report: what a load does to
the contact network (contacts that open, close or start to slide) and the
packing's incremental Poisson ratio from a uniform load; `force_measures` (weak
contacts, contacts at or near the Coulomb bound, the normal-force distribution)
lives in the report and is re-exported here. Reads `granrs.Simulation`, the
coarse graining, the report and the loads rooms."""

from __future__ import annotations

import numpy as np

from ..simulation import Simulation
from .report import FORCE_BINS, NEAR_COULOMB, bulk_diameter, force_measures

__all__ = ["FORCE_BINS", "NEAR_COULOMB", "force_measures", "contact_changes", "poisson_ratio"]

def _pair_keys(c: dict, n: int) -> np.ndarray:
    i, j = np.asarray(c["i"], dtype=np.int64), np.asarray(c["j"], dtype=np.int64)
    return np.minimum(i, j) * n + np.maximum(i, j)


def contact_changes(before: Simulation, after: Simulation) -> dict:
    """What a load did to the contact network, between the static states ``before``
    (the unloaded sample) and ``after`` (the loaded copy, same disks).

    Counts: ``n_opened`` (pairs touching before, not after), ``n_closed`` (touching
    after, not before), ``n_slid`` (sliding after and not sliding before, including
    new contacts born sliding), ``n_sliding`` (sliding after) and ``n_before`` (pairs
    touching before)."""
    if before.n_disks != after.n_disks:
        raise ValueError(f"contact_changes: {before.n_disks} disks before, {after.n_disks} after: "
                         "needs two states of the same disks")
    n = before.n_disks
    c0, c1 = before.contact_arrays(), after.contact_arrays()
    k0, k1 = _pair_keys(c0, n), _pair_keys(c1, n)
    s0 = np.asarray(c0["sliding"], dtype=bool)
    s1 = np.asarray(c1["sliding"], dtype=bool)
    was_sliding = np.isin(k1, k0[s0])
    return {
        "n_before": int(len(k0)),
        "n_opened": int(np.sum(~np.isin(k0, k1))),
        "n_closed": int(np.sum(~np.isin(k1, k0))),
        "n_slid": int(np.sum(s1 & ~was_sliding)),
        "n_sliding": int(np.sum(s1)),
    }


def poisson_ratio(sample: Simulation, F0: float = 7.0, w_d: float = 3.0, **load_kw) -> dict:
    """The packing's incremental Poisson ratio from a uniform vertical load ``F0`` on
    its top layer (`granrs.uniform_load`).

    In a laterally periodic (confined) 2-D isotropic medium, a vertical stress
    increment ``d sigma_zz`` brings ``d sigma_xx = K0 d sigma_zz`` with
    ``K0 = lambda / (lambda + 2 mu_L) = nu`` (2-D). Both increments are coarse-grained
    (Gaussian of width ``w_d <d>``) and averaged over the width and the middle 40% of
    the pile's height (``0.3 h`` to ``0.7 h``, ``h``: the highest centre).
    Returns ``nu`` (``= K0``), ``gain`` (``d sigma_zz * l / F0``, 1 for a load carried
    to the floor) and the load's contact changes (`contact_changes`)."""
    from ..cg import stress
    from .loads import uniform_load

    d = bulk_diameter(sample)
    h = float(sample.positions[~sample.fixed, 1].max())
    X, Z = np.meshgrid(np.linspace(0, sample.width, 120, endpoint=False), np.linspace(0.3 * h, 0.7 * h, 9))
    pts = np.column_stack([X.ravel(), Z.ravel()])
    s0 = stress(sample, pts, w_d * d).mean(axis=0)
    loaded = uniform_load(sample, F0=F0, angle=90.0, **{"progress": False, **load_kw})
    ds = stress(loaded.sim, pts, w_d * d).mean(axis=0) - s0
    return {"nu": float(ds[0, 0] / ds[1, 1]), "gain": float(ds[1, 1] * sample.width / F0),
            **contact_changes(sample, loaded.sim)}
