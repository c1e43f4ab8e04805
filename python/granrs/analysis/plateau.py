"""Stress plateaus: the range of coarse-graining widths on which a profile is flat.

Definition (Goldenberg et al.): at a fixed position ``x`` the
plateau width ``Δw`` is the largest connected range of ``w`` on which

    |σ(w) / σ(w₀) − 1| < ε,

maximised over the reference width ``0 < w₀ < w0_max`` (``w0_max = 5 <d>`` in
the paper, ``ε = 5 %``).

Choices made here where the paper is silent:

* ``w₀`` runs over the **sampled** widths only (the grid points with
  ``w0_min < w < w0_max``); the plateau found is the one containing ``w₀``
  (the paper marks ``w₀`` on the thickened plateau of its Fig. 2). The range
  itself may extend beyond ``w0_max``.
* The range is bounded by sampled widths: ``w_lo`` and ``w_hi`` are the first
  and last grid points of the connected run, and ``Δw = w_hi − w_lo`` (so a run
  of one point has ``Δw = 0``: "no plateau"). With ``refine=True`` each end that
  does not touch the grid's end is moved to the linearly interpolated crossing
  of ``σ(w)/σ(w₀)`` with ``1 ± ε``, which gives a width that varies
  continuously with the data.
* Ties (several ``w₀`` giving the same largest ``Δw``, as happens for every
  ``w₀`` inside a grid-bounded plateau) go to the smallest such ``w₀``.
* A reference with ``σ(w₀) = 0`` or a non-finite value is skipped; if every
  candidate is skipped the result is NaN.

Lengths are in whatever unit ``w`` is given in (``<d>`` throughout granrs);
``σ`` may be in any unit, only ratios enter.

Examples
--------
>>> import numpy as np
>>> w = np.linspace(0.25, 10, 40)
>>> sigma = 1 + 0.2 * np.tanh(w - 7)       # flat below w ≈ 5
>>> p = plateau_width(w, sigma, eps=0.05)
>>> bool(p.delta_w > 4)
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Plateau", "plateau_width", "all_plateaus"]


@dataclass(frozen=True)
class Plateau:
    """Result of :func:`plateau_width`.

    Every field is a NumPy array of shape ``(n_x,)`` for a 2-D input, or a
    0-d array (use ``float(...)``) for a 1-D profile.

    Attributes
    ----------
    delta_w : plateau width ``w_hi − w_lo`` (0 when only ``w₀`` itself qualifies).
    w0 : the reference width that maximises ``Δw``.
    w_lo, w_hi : ends of the plateau (grid points, or interpolated with ``refine``).
    i0, i_lo, i_hi : grid indices of ``w₀`` and of the first/last grid point of the run (−1 if NaN).
    touches_lo, touches_hi : whether the run reaches the first / last sampled width,
        i.e. the true plateau may extend further than the grid shows.
    eps : the tolerance used.
    """

    delta_w: np.ndarray
    w0: np.ndarray
    w_lo: np.ndarray
    w_hi: np.ndarray
    i0: np.ndarray
    i_lo: np.ndarray
    i_hi: np.ndarray
    touches_lo: np.ndarray
    touches_hi: np.ndarray
    eps: float

    def to_records(self, x) -> list[dict]:
        """One dict per position with the keys of ``summary.json``'s plateau entries
        (``x_d, delta_w_d, w0_d, w_lo_d, w_hi_d``); ``x`` has shape ``(n_x,)``
        or is a scalar for a 1-D result."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        dw = np.atleast_1d(self.delta_w)
        if x.shape != dw.shape:
            raise ValueError(f"x has shape {x.shape}, the plateau result has shape {dw.shape}")
        return [
            {
                "x_d": float(xi),
                "delta_w_d": float(d),
                "w0_d": float(a),
                "w_lo_d": float(lo),
                "w_hi_d": float(hi),
            }
            for xi, d, a, lo, hi in zip(
                x, dw, np.atleast_1d(self.w0), np.atleast_1d(self.w_lo), np.atleast_1d(self.w_hi)
            )
        ]


def _check(w, sigma, eps):
    w = np.asarray(w, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    if w.ndim != 1 or w.size < 2:
        raise ValueError(f"w must be a 1-D array of at least 2 widths, got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("w contains non-finite values")
    if np.any(np.diff(w) <= 0):
        i = int(np.argmax(np.diff(w) <= 0))
        raise ValueError(f"w must be strictly increasing; w[{i}]={w[i]} >= w[{i + 1}]={w[i + 1]}")
    if sigma.ndim not in (1, 2) or sigma.shape[0] != w.size:
        raise ValueError(
            f"sigma must have shape (len(w),) or (len(w), n_x) = ({w.size}, n_x); got {sigma.shape}"
        )
    if not (np.isfinite(eps) and eps > 0):
        raise ValueError(f"eps must be a positive tolerance (e.g. 0.05), got {eps}")
    return w, sigma


def _runs_for_reference(ratio_ok, i0):
    """Grid indices (lo, hi) of the connected run of ``ratio_ok`` (n_w, n_x) containing i0."""
    n_w = ratio_ok.shape[0]
    bad = ~ratio_ok
    idx = np.arange(n_w)[:, None]
    lo = np.where(bad[:i0], idx[:i0], -1).max(axis=0, initial=-1) + 1
    hi = np.where(bad[i0 + 1 :], idx[i0 + 1 :], n_w).min(axis=0, initial=n_w) - 1
    return lo, hi


def _crossing(w_in, w_out, r_in, r_out, eps):
    """Linear interpolation of the width where the ratio leaves (1−ε, 1+ε)."""
    bound = np.where(r_out >= 1 + eps, 1 + eps, 1 - eps)
    denom = r_out - r_in
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(denom != 0, (bound - r_in) / denom, 0.0)
    t = np.clip(np.nan_to_num(t, nan=0.0), 0.0, 1.0)
    return w_in + t * (w_out - w_in)


#: Elements of the (candidates, widths, positions) arrays `plateau_width` holds at once.
_CHUNK = 1 << 21


def _widths(w, s, cands, eps, refine):
    """Plateau widths (and run ends) around each reference ``cands[c]``: arrays of
    shape (n_c, n_x); the width is ``-inf`` where the reference is 0 or not finite."""
    n_w, n_x = s.shape
    ref = s[cands]  # (n_c, n_x)
    valid = np.isfinite(ref) & (ref != 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = s[None, :, :] / np.where(valid, ref, 1.0)[:, None, :]
    ok = np.abs(ratio - 1.0) < eps  # NaN compares False: a NaN breaks the run
    rows = np.arange(cands.size)
    ok[rows, cands, :] = True
    idx = np.arange(n_w)[None, :, None]
    at = cands[:, None, None]
    bad = ~ok
    lo = np.where(bad & (idx < at), idx, -1).max(axis=1) + 1
    hi = np.where(bad & (idx > at), idx, n_w).min(axis=1) - 1
    w_lo, w_hi = w[lo], w[hi]
    if refine:
        take = lambda j: np.take_along_axis(ratio, j[:, None, :], axis=1)[:, 0, :]  # noqa: E731
        jb = np.maximum(lo - 1, 0)
        w_lo = np.where(lo > 0, _crossing(w[lo], w[jb], take(lo), take(jb), eps), w_lo)
        ja = np.minimum(hi + 1, n_w - 1)
        w_hi = np.where(hi < n_w - 1, _crossing(w[hi], w[ja], take(hi), take(ja), eps), w_hi)
    return np.where(valid, w_hi - w_lo, -np.inf), lo, hi, w_lo, w_hi


def plateau_width(
    w,
    sigma,
    eps: float = 0.05,
    w0_max: float = 5.0,
    w0_min: float = 0.0,
    refine: bool = False,
) -> Plateau:
    """Plateau width ``Δw`` of coarse-grained profiles ``σ(w)``.

    Parameters
    ----------
    w : (n_w,) strictly increasing CG widths (``<d>``).
    sigma : (n_w,) one profile, or (n_w, n_x) one profile per position — the
        layout of ``granrs.floor_stress(sim, x, w)`` for an array ``w``.
    eps : tolerance ``ε > 0`` on ``|σ(w)/σ(w₀) − 1|`` (paper: 0.05).
    w0_max, w0_min : the reference width runs over grid points with
        ``w0_min < w₀ < w0_max`` (paper: 0 and 5 ``<d>``).
    refine : interpolate the ends of the run to the ``1 ± ε`` crossings.

    Returns
    -------
    Plateau
        ``delta_w, w0, w_lo, w_hi`` (and indices and flags), one value per position.

    Examples
    --------
    >>> w = np.array([0.5, 1, 2, 3, 4, 6, 8])
    >>> s = np.array([3.0, 2.0, 2.0, 2.05, 1.98, 1.7, 1.5])
    >>> p = plateau_width(w, s)
    >>> float(p.w_lo), float(p.w_hi), float(p.delta_w)
    (1.0, 4.0, 3.0)
    """
    w, sigma = _check(w, sigma, eps)
    one_d = sigma.ndim == 1
    s = sigma[:, None] if one_d else sigma
    n_w, n_x = s.shape
    candidates = np.flatnonzero((w > w0_min) & (w < w0_max))
    if candidates.size == 0:
        raise ValueError(
            f"no sampled width lies in ({w0_min}, {w0_max}); w spans [{w[0]}, {w[-1]}]"
        )

    # Every admissible w0 at once, in chunks of candidates that bound the memory to
    # about _CHUNK elements: the same elementwise operations as one w0 at a time, so
    # the same bits; ties go to the first (smallest) w0 as a sequential strict ">"
    # would give them.
    best = np.full(n_x, -np.inf)
    best_i0 = np.full(n_x, -1)
    best_lo = np.full(n_x, -1)
    best_hi = np.full(n_x, -1)
    best_wlo = np.full(n_x, np.nan)
    best_whi = np.full(n_x, np.nan)
    per = max(1, _CHUNK // max(n_w * n_x, 1))
    for start in range(0, candidates.size, per):
        c = candidates[start : start + per]
        width, lo, hi, w_lo, w_hi = _widths(w, s, c, eps, refine)
        k = np.argmax(width, axis=0)  # the first of the largest
        cols = np.arange(n_x)
        top = width[k, cols]
        better = top > best
        best = np.where(better, top, best)
        best_i0 = np.where(better, c[k], best_i0)
        best_lo = np.where(better, lo[k, cols], best_lo)
        best_hi = np.where(better, hi[k, cols], best_hi)
        best_wlo = np.where(better, w_lo[k, cols], best_wlo)
        best_whi = np.where(better, w_hi[k, cols], best_whi)

    found = best_i0 >= 0
    delta = np.where(found, best, np.nan)
    w0 = np.where(found, w[np.maximum(best_i0, 0)], np.nan)
    out = dict(
        delta_w=delta,
        w0=w0,
        w_lo=best_wlo,
        w_hi=best_whi,
        i0=best_i0,
        i_lo=best_lo,
        i_hi=best_hi,
        touches_lo=found & (best_lo == 0),
        touches_hi=found & (best_hi == n_w - 1),
    )
    if one_d:
        out = {k: v[0] for k, v in out.items()}
    return Plateau(eps=float(eps), **{k: np.asarray(v) for k, v in out.items()})


def all_plateaus(
    w, sigma, eps: float = 0.05, w0_max: float = 5.0, w0_min: float = 0.0, min_points: int = 2
) -> list[dict]:
    """Every distinct plateau of one profile, largest first.

    For each admissible ``w₀`` the connected run of grid points with
    ``|σ(w)/σ(w₀) − 1| < ε`` around ``w₀`` is found; runs contained in another
    run are dropped, and runs of fewer than ``min_points`` grid points are not
    plateaus. The first entry (if any) is the plateau of :func:`plateau_width`.

    Returns a list of dicts with keys ``delta_w, w0, w_lo, w_hi, i_lo, i_hi``.

    Examples
    --------
    >>> w = np.arange(1.0, 11.0)
    >>> s = np.array([1, 1, 1, 1.5, 2, 2, 2, 2, 3, 4.0])
    >>> [(p["w_lo"], p["w_hi"]) for p in all_plateaus(w, s, w0_max=11)]
    [(5.0, 8.0), (1.0, 3.0)]
    """
    w, sigma = _check(w, sigma, eps)
    if sigma.ndim != 1:
        raise ValueError(f"all_plateaus takes one profile of shape (len(w),); got {sigma.shape}")
    if min_points < 1:
        raise ValueError(f"min_points must be >= 1, got {min_points}")
    runs = {}
    for i0 in np.flatnonzero((w > w0_min) & (w < w0_max)):
        ref = sigma[i0]
        if not np.isfinite(ref) or ref == 0:
            continue
        ok = np.abs(sigma / ref - 1.0) < eps
        ok[i0] = True
        lo, hi = _runs_for_reference(ok[:, None], i0)
        key = (int(lo[0]), int(hi[0]))
        if key not in runs:  # smallest w0 for a given run, as in plateau_width
            runs[key] = int(i0)
    keys = [k for k in runs if k[1] - k[0] + 1 >= min_points]
    maximal = [k for k in keys if not any(o != k and o[0] <= k[0] and k[1] <= o[1] for o in keys)]
    maximal.sort(key=lambda k: (-(w[k[1]] - w[k[0]]), k[0]))
    return [
        {
            "delta_w": float(w[hi] - w[lo]),
            "w0": float(w[runs[(lo, hi)]]),
            "w_lo": float(w[lo]),
            "w_hi": float(w[hi]),
            "i_lo": lo,
            "i_hi": hi,
        }
        for lo, hi in maximal
    ]
