"""The findings of an ensemble of point loads, each with its hierarchical error.

What ``python -m granrs reproduce`` reports, computed from the ensemble's mean
response (and, for the exponents, its spread) and resampled by samples
(:mod:`granrs.analysis.resampling`):

* ``W_d``: the half-width of the Gaussian ``A exp(−x²/W²)`` fitted to the mean
  response at ``w = 1 <d>`` (every ``x`` of the grid);
* ``W0_d``: the intrinsic width of the convolution check, ``W(w)² − w²``
  averaged over ``w = 1, 2, …, 8 <d>`` (weights from each fit's error);
* ``exponent_<lo>_<hi>``: the exponent ``p`` of ``Δσ/σ ∝ w^p`` at ``x = 0`` over
  ``lo ≤ w ≤ hi`` (0.1–10, 0.1–1 and 1–10 ``<d>``);
* ``delta_w_d@x``: the plateau width ``Δw`` (ε = 5 %) of the mean response at
  each ``x`` of the plateau table;
* ``tail_mean_<X>``: the mean response at ``w = 4 <d>`` averaged over
  ``|x| ≥ X <d>`` (both sides; only where the box reaches that far);
  ``tail_min`` and ``tail_min_x_d``: its minimum and where (``|x|``).

Each is a function of the realizations in the ensemble: resampling recomputes it
on each replicate (the fit refitted, the plateau found again). Whole samples are
resampled; for the plateau widths the loads of each drawn sample are drawn again
too (`TWO_STAGE_PREFIXES`: measured better calibrated for them). Lengths in ``<d>``,
stresses in ``F0/l``.

Examples
--------
>>> from granrs.synthetic import synthetic_ensemble
>>> from granrs.analysis import ensemble_from_table
>>> ens = ensemble_from_table(synthetic_ensemble(n_samples=4, n_loads=3, seed=0))
>>> f = FindingsSpec.for_ensemble(ens)
>>> v = f.values(ens)
>>> bool(abs(v["W_d"] - (17.5**2 + 1) ** 0.5) < 1.0)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .fits import fit_gaussians, fit_power_law, intrinsic_width, nearest_index
from .plateau import plateau_width
from .resampling import Estimate, bootstrap_components, hierarchical_bootstrap

__all__ = ["FindingsSpec", "FindingsStatistic", "EXPONENT_RANGES", "TAIL_FROM", "PLATEAU_X", "TWO_STAGE_PREFIXES", "findings",
           "findings_vs_samples", "resampling_scheme", "sample_counts"]

#: ``(w_min, w_max)`` of the fluctuation exponents, in ``<d>``.
EXPONENT_RANGES = ((0.1, 10.0), (0.1, 1.0), (1.0, 10.0))
#: ``|x|`` (``<d>``) beyond which the tail is averaged.
TAIL_FROM = (40.0, 60.0)
#: The positions of the plateau table, in ``<d>``.
PLATEAU_X = (0, 5, 10, 15, 20, 25, 30, 40)


@dataclass(frozen=True)
class FindingsSpec:
    """Where each finding is read off the ensemble's grids (the defaults are the job's).

    ``w_fit``: the width of the Gaussian fit; ``w_conv``: the widths of the
    convolution check; ``w_tail``: the width of the tail; ``x_plateau``: the
    positions of the plateau table (those inside the grid); ``tail_from``: the
    tail averages' ``|x|`` (those inside the grid); ``eps``: the plateaus' tolerance.
    """

    x_plateau: tuple = PLATEAU_X
    tail_from: tuple = TAIL_FROM
    exponent_ranges: tuple = EXPONENT_RANGES
    w_fit: float = 1.0
    w_conv: tuple = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
    w_tail: float = 4.0
    eps: float = 0.05
    #: the grid findings as continuous functions of the data: each plateau's ends at the
    #: interpolated 1 ± ε crossings (`plateau_width`'s ``refine``), the tail's minimum at
    #: the vertex of the parabola through it and its two neighbours in x. Off in the job
    #: (its plateau widths and the minimum's position stay on the grids); on, a setting's
    #: paired move is not quantized at a grid step (`granrs.bench.front`'s ``continuous``).
    continuous: bool = False
    _grid: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def for_ensemble(cls, ens, **kw) -> "FindingsSpec":
        """The spec with its plateau positions and tails cut to ``ens``'s grid."""
        spec = cls(**kw)
        xmax = float(np.max(np.abs(ens.x)))
        return cls(**{**kw, "x_plateau": tuple(x for x in spec.x_plateau if x <= xmax + 1e-9),
                      "tail_from": tuple(t for t in spec.tail_from if t < xmax)})

    def names(self) -> list[str]:
        out = ["W_d", "W0_d"] + [f"exponent_{lo:g}_{hi:g}" for lo, hi in self.exponent_ranges]
        out += [f"delta_w_d@{x:g}" for x in self.x_plateau]
        out += [f"tail_mean_{t:g}" for t in self.tail_from] + ["tail_min", "tail_min_x_d"]
        return out

    def statistic(self, ens, only=None) -> "FindingsStatistic":
        """``f(idx) -> dict``: the findings of the realizations ``idx`` of ``ens``
        (for :func:`granrs.analysis.resampling.hierarchical_bootstrap`, which calls
        its ``batch`` on many replicates at once); ``only``: the names to compute
        (default all)."""
        return FindingsStatistic(self, ens, only)

    def values(self, ens) -> dict:
        """The findings of the whole ensemble."""
        return self.statistic(ens)(np.arange(ens.n_e))


class FindingsStatistic:
    """The findings of any subset of an ensemble's realizations: ``f(idx)`` for one
    index array, ``f.batch([idx, ...])`` for many (a dict of arrays, one entry per
    replicate). The batch fits every replicate's Gaussians in one vectorised call
    (`granrs.analysis.fits.fit_gaussians`) and finds every replicate's plateaus in one
    call, so a bootstrap of a thousand replicates runs a few dozen array operations
    per step of the fits instead of a thousand fits; ``f(idx)`` is the batch of one.
    Each replicate's numbers do not depend on the others in its batch."""

    def __init__(self, spec: FindingsSpec, ens, only=None):
        self.spec = spec
        self.want = set(spec.names() if only is None else only)
        w, x, v = ens.w, ens.x, ens.values
        self.w, self.x = w, x
        self.iw_fit = int(nearest_index(w, spec.w_fit))
        self.iw_conv = np.unique(nearest_index(w, np.asarray(spec.w_conv)))
        self.iw_tail = int(nearest_index(w, spec.w_tail))
        ix0 = int(nearest_index(x, 0.0))
        self.ix_pl = (np.atleast_1d(nearest_index(x, np.asarray(spec.x_plateau, dtype=float)))
                      if spec.x_plateau else None)
        self.ax = np.abs(x)
        self.at0 = v[:, :, ix0]
        self.ranges = [(lo, hi, f"exponent_{lo:g}_{hi:g}") for lo, hi in spec.exponent_ranges]
        # Only the widths (rows) and positions (columns) the findings read are averaged,
        # not the whole (w, x) grid: a tenth of the work per replicate, with the same
        # bits (the mean of each grid point is its own sum over the realizations).
        rows = sorted({self.iw_fit, self.iw_tail, *self.iw_conv.tolist()})
        self.at = {r: k for k, r in enumerate(rows)}
        self.v_rows = np.ascontiguousarray(v[:, rows, :])
        self.v_cols = np.ascontiguousarray(v[:, :, self.ix_pl]) if self.ix_pl is not None else None

    def __call__(self, idx) -> dict:
        return {k: float(a[0]) for k, a in self.batch([idx]).items()}

    def batch(self, idx_list) -> dict[str, np.ndarray]:
        spec, want, w, x, at = self.spec, self.want, self.w, self.x, self.at
        idx_list = [np.asarray(i) for i in idx_list]
        n = len(idx_list)
        # a reduction over the realizations in their order (no BLAS): the same bits on every CPU
        mean = np.stack([self.v_rows[i].mean(axis=0) for i in idx_list])
        out: dict[str, np.ndarray] = {}
        if "W_d" in want:
            out["W_d"] = fit_gaussians(x, mean[:, at[self.iw_fit], :])["W"]
        if "W0_d" in want:
            conv = mean[:, [at[i] for i in self.iw_conv], :]
            r = fit_gaussians(x, conv.reshape(-1, x.size))
            out["W0_d"] = intrinsic_width(w[self.iw_conv], r["W"].reshape(n, -1), r["W_err"].reshape(n, -1))
        if want.intersection(r[2] for r in self.ranges):
            exps = {name: np.full(n, np.nan) for _, _, name in self.ranges}
            for b, i in enumerate(idx_list):
                if i.size < 2:
                    continue
                s0 = self.at0[i]
                with np.errstate(divide="ignore", invalid="ignore"):
                    rel = s0.std(axis=0, ddof=1) / np.abs(s0.mean(axis=0))
                for lo, hi, name in self.ranges:
                    exps[name][b] = _try(lambda: fit_power_law(w, rel, lo, hi).exponent)
            out.update(exps)
        if self.ix_pl is not None and any(k.startswith("delta_w_d@") for k in want):
            cols = np.concatenate([self.v_cols[i].mean(axis=0) for i in idx_list], axis=1)
            dw = np.atleast_1d(plateau_width(w, cols, eps=spec.eps, refine=spec.continuous).delta_w).reshape(n, -1)
            for j, xv in enumerate(spec.x_plateau):
                out[f"delta_w_d@{xv:g}"] = dw[:, j]
        tail = mean[:, at[self.iw_tail], :]
        for t in spec.tail_from:
            far = self.ax >= t
            # each replicate's mean alone (a mean over axis 1 adds in an order that
            # depends on the number of rows)
            out[f"tail_mean_{t:g}"] = np.array([row[far].mean() for row in tail])
        k = np.argmin(tail, axis=1)
        out["tail_min"] = tail[np.arange(n), k]
        out["tail_min_x_d"] = self.ax[k] if not spec.continuous else _vertex_abs_x(x, tail, k)
        return {k: np.asarray(v, dtype=float) for k, v in out.items() if k in want}


def _vertex_abs_x(x, f, k):
    """``|x|`` of the vertex of the parabola through ``f[:, k-1:k+2]`` (each row's
    minimum ``k`` and its neighbours, on the evenly spaced ``x``); ``|x[k]|`` where
    ``k`` is at an end of the grid or the three points are not convex."""
    rows = np.arange(f.shape[0])
    inner = (k > 0) & (k < x.size - 1)
    km, kp = np.clip(k - 1, 0, x.size - 1), np.clip(k + 1, 0, x.size - 1)
    fm, f0, fp = f[rows, km], f[rows, k], f[rows, kp]
    curv = fp - 2 * f0 + fm
    h = x[1] - x[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(inner & (curv > 0), -0.5 * h * (fp - fm) / np.where(curv > 0, curv, 1.0), 0.0)
    return np.abs(x[k] + shift)


def _try(fn) -> float:
    try:
        return float(fn())
    except (ValueError, RuntimeError):  # a fit that fails (curve_fit: RuntimeError)
        return float("nan")


#: The findings whose errors draw the loads again within each drawn sample (the
#: two-stage bootstrap, ``loads="resample"``) instead of keeping them: the plateau
#: widths. A plateau width is a discontinuous function of the mean profile (it jumps
#: when σ(w)/σ(w₀) crosses 1 ± ε at another width); with few samples the whole-sample
#: replicates under-state its spread (measured on 8 independent quick ensembles of
#: 6 samples: the estimates scattered 1.76× the mean stated error), and the extra
#: draw of loads brings it to 1.07 (``docs/accuracy.md``). Every other finding keeps
#: the whole samples, which the synthetic ensembles show calibrated.
TWO_STAGE_PREFIXES = ("delta_w_d@",)


def resampling_scheme(name: str) -> str:
    """``"resample"`` for the findings of `TWO_STAGE_PREFIXES`, else ``"keep"``."""
    return "resample" if name.startswith(TWO_STAGE_PREFIXES) else "keep"


def findings(ens, spec: FindingsSpec | None = None, n_boot: int = 1000, seed: int = 0,
             components: tuple = ("W_d", "tail_mean_40", "tail_mean_60", "tail_min"), n_boot_components: int = 500,
             progress=None, loads: str | None = None) -> dict[str, Estimate]:
    """Every finding of ``ens`` (an `granrs.analysis.Ensemble` with its ``sample``
    labels) as an `Estimate`: value, hierarchical standard error, 95 % interval; the
    ``components`` also carry their variance components (between samples, between
    loads of a sample; `granrs.analysis.resampling.bootstrap_components`). Each
    finding is resampled by its `resampling_scheme` (``loads``: one scheme for all
    instead). The same ``seed`` gives the same errors."""
    spec = FindingsSpec.for_ensemble(ens) if spec is None else spec
    names = spec.names()
    groups: dict[str, list[str]] = {}
    for n in names:
        groups.setdefault(loads or resampling_scheme(n), []).append(n)
    est: dict[str, Estimate] = {}
    for scheme, only in groups.items():
        est.update(hierarchical_bootstrap(ens.sample, spec.statistic(ens, only=only), n_boot=n_boot, seed=seed,
                                          loads=scheme, progress=progress))
    est = {n: est[n] for n in names if n in est}
    want = [c for c in components if c in est]
    if want and ens.n_e > len(np.unique(ens.sample)):
        comp = bootstrap_components(ens.sample, spec.statistic(ens, only=want), n_boot=n_boot_components,
                                    seed=seed + 7)
        for k in want:
            e = est[k]
            if math.isfinite(e.value):
                est[k] = Estimate(e.value, e.stderr, e.ci95, e.n_boot, comp[k])
    return est


def sample_counts(n_samples: int) -> list[int]:
    """The sub-ensembles of the convergence table: 3, 6, 12, ... samples (doubling, up
    to ``n_samples / 1.2``), then ``n_samples`` itself. They start at 3 because an error
    from 2 samples rests on one degree of freedom (its interval is little more than
    the range of 3 distinct replicates); a run of 2 samples gives ``[2]``."""
    if n_samples < 2:
        return []
    out, s = [], 3
    while s < n_samples / 1.2:
        out.append(s)
        s *= 2
    return out + [n_samples]


def findings_vs_samples(ens, spec: FindingsSpec | None = None, counts=None, n_boot: int = 400, seed: int = 0,
                        only=None, progress=None):
    """The findings of the sub-ensembles of the first ``s`` samples (whole samples,
    in the order of their labels), for each ``s`` of ``counts`` (default
    `sample_counts`): does an estimate settle as the ensemble grows? A polars table
    with columns ``n_samples, n_e, quantity, value, stderr, ci95_lo, ci95_hi``;
    ``only``: the quantities (default all)."""
    import polars as pl

    spec = FindingsSpec.for_ensemble(ens) if spec is None else spec
    labels = np.unique(ens.sample)
    counts = sample_counts(labels.size) if counts is None else [int(c) for c in counts]
    bad = [c for c in counts if not 2 <= c <= labels.size]
    if bad:
        raise ValueError(f"counts {bad}: each must be in [2, {labels.size}] (the ensemble's samples)")
    rows = []
    for c in counts:
        sub = ens.subset(np.flatnonzero(np.isin(ens.sample, labels[:c])))
        names = spec.names() if only is None else list(only)
        est = {}
        for scheme in ("keep", "resample"):
            mine = [n for n in names if resampling_scheme(n) == scheme]
            if mine:
                est.update(hierarchical_bootstrap(sub.sample, spec.statistic(sub, only=mine), n_boot=n_boot,
                                                  seed=seed, loads=scheme, progress=progress))
        est = {n: est[n] for n in names if n in est}
        for name, e in est.items():
            rows.append({"n_samples": c, "n_e": sub.n_e, "quantity": name, "value": e.value, "stderr": e.stderr,
                         "ci95_lo": e.ci95[0], "ci95_hi": e.ci95[1]})
    return pl.DataFrame(rows)
