"""Ensemble statistics and fits of the floor response.

Input is the **tidy table** of the ensemble: a ``polars.DataFrame`` with one row
per (realization, position, width) and columns

    sample (int), load (int, load index within the sample),
    x (float, distance from the load in <d>, wrapped into [−l/2, l/2)),
    w (float, CG width in <d>), sigma_zz (float, response in F0/l).

:func:`ensemble_from_table` turns it into an :class:`Ensemble` of arrays
``values[r, i_w, i_x]``; everything else works on that (or on plain arrays).

Choices made here where the paper is silent:

* **Realization order.** "The first ``N_e`` realizations" are taken in
  *interleaved* order — sorted by (load, sample): load 0 of every sample, then
  load 1 of every sample, ... — so that a small ``N_e`` spans as many
  independent samples as possible. ``order="sample"`` gives sample-major order.
* **Standard deviation** ``Δσ`` over the ensemble uses ``ddof=1`` (NaN for ``N_e = 1``).
* **Stated uncertainties** are one standard error: from the least-squares covariance
  (scaled by the residuals unless absolute errors are given) for the Gaussian,
  from ordinary least squares in log space for power laws and exponential
  decays. Points at different ``w`` (or ``x``) come from the same realizations
  and are correlated, so the OLS error of the fluctuation exponent is too small;
  :func:`fluctuation_exponent` also offers a bootstrap over realizations.
* Grid lookups (``x = 0``, ``w = 4 <d>``) take the nearest sampled value and
  report the value used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import polars as pl

from .derivatives import profile_derivatives
from .plateau import plateau_width

__all__ = [
    "Ensemble",
    "ensemble_from_table",
    "nearest_index",
    "gaussian",
    "GaussianFit",
    "fit_gaussian",
    "fit_gaussians",
    "ConvolutionCheck",
    "convolution_check",
    "intrinsic_width",
    "PowerLawFit",
    "fit_power_law",
    "relative_std",
    "fluctuation_exponent",
    "decay_lengths",
    "plateau_table",
    "plateau_vs_ensemble_size",
    "plateau_curvature_ratio",
    "curvature_check",
]

_COLUMNS = ("sample", "load", "x", "w", "sigma_zz")


# ---------------------------------------------------------------- the table


@dataclass(frozen=True)
class Ensemble:
    """Responses of ``n_r`` realizations on a common (w, x) grid.

    Attributes: ``w`` (n_w,), ``x`` (n_x,), ``values`` (n_r, n_w, n_x) in F0/l,
    ``sample`` and ``load`` (n_r,) identifying each realization, in the order used
    for "the first N_e".
    """

    w: np.ndarray
    x: np.ndarray
    values: np.ndarray
    sample: np.ndarray
    load: np.ndarray

    @property
    def n_e(self) -> int:
        return self.values.shape[0]

    def _take(self, n_e):
        if n_e is None:
            return self.values
        if not (1 <= int(n_e) <= self.n_e):
            raise ValueError(f"n_e must be in [1, {self.n_e}], got {n_e}")
        return self.values[: int(n_e)]

    def subset(self, idx) -> "Ensemble":
        """The realizations with indices ``idx`` (in that order)."""
        idx = np.asarray(idx, dtype=int)
        return Ensemble(self.w, self.x, self.values[idx], self.sample[idx], self.load[idx])

    def mean(self, n_e: int | None = None) -> np.ndarray:
        """Mean response (n_w, n_x) over the first ``n_e`` realizations (all if None)."""
        return self._take(n_e).mean(axis=0)

    def std(self, n_e: int | None = None, ddof: int = 1) -> np.ndarray:
        """Ensemble standard deviation ``Δσ`` (n_w, n_x); NaN when ``n_e <= ddof``."""
        v = self._take(n_e)
        if v.shape[0] <= ddof:
            return np.full(v.shape[1:], np.nan)
        return v.std(axis=0, ddof=ddof)

    def to_table(self) -> pl.DataFrame:
        """Back to the tidy table (rows sorted by sample, load, w, x)."""
        n_r, n_w, n_x = self.values.shape
        df = pl.DataFrame(
            {
                "sample": np.repeat(self.sample, n_w * n_x).astype(np.int64),
                "load": np.repeat(self.load, n_w * n_x).astype(np.int64),
                "x": np.tile(self.x, n_r * n_w),
                "w": np.tile(np.repeat(self.w, n_x), n_r),
                "sigma_zz": self.values.ravel(),
            }
        )
        return df.sort(["sample", "load", "w", "x"])


def ensemble_from_table(table, order: str = "interleaved") -> Ensemble:
    """Arrays from the tidy table; every realization must cover the same (w, x) grid.

    ``order``: ``"interleaved"`` (sorted by load then sample, the default; see module
    doc) or ``"sample"`` (sorted by sample then load). An :class:`Ensemble` is
    returned unchanged, and so are `granrs.analysis.EnsembleMoments` (what the
    figures need of an ensemble, without its realizations).

    Examples
    --------
    >>> t = pl.DataFrame({"sample": [0, 0, 1, 1], "load": [0, 0, 0, 0],
    ...                   "x": [0.0, 1.0, 0.0, 1.0], "w": [2.0] * 4,
    ...                   "sigma_zz": [1.0, 2.0, 3.0, 4.0]})
    >>> e = ensemble_from_table(t)
    >>> e.values.shape, e.mean().tolist()
    ((2, 1, 2), [[2.0, 3.0]])
    """
    from .moments import EnsembleMoments

    if isinstance(table, (Ensemble, EnsembleMoments)):
        return table
    if not isinstance(table, pl.DataFrame):
        raise ValueError(f"table must be a polars.DataFrame, got {type(table).__name__}")
    missing = [c for c in _COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"table lacks columns {missing}; needs {list(_COLUMNS)}")
    if order not in ("interleaved", "sample"):
        raise ValueError(f"order must be 'interleaved' or 'sample', got {order!r}")
    if table.height == 0:
        raise ValueError("table is empty")
    keys = ["load", "sample"] if order == "interleaved" else ["sample", "load"]
    t = table.select(list(_COLUMNS)).sort([*keys, "w", "x"])
    w = np.unique(t["w"].to_numpy())
    x = np.unique(t["x"].to_numpy())
    real = t.select(keys).unique(maintain_order=True)
    n_r = real.height
    if t.height != n_r * w.size * x.size or t.select(["sample", "load", "w", "x"]).is_duplicated().any():
        raise ValueError(
            f"table is not a complete grid: {t.height} rows for {n_r} realizations x "
            f"{w.size} widths x {x.size} positions (each realization needs every (w, x) once)"
        )
    values = t["sigma_zz"].to_numpy().astype(float).reshape(n_r, w.size, x.size)
    return Ensemble(
        w=w,
        x=x,
        values=values,
        sample=real["sample"].to_numpy().astype(np.int64),
        load=real["load"].to_numpy().astype(np.int64),
    )


def nearest_index(grid, value) -> np.ndarray:
    """Index (or indices) of the grid point(s) nearest to ``value``."""
    grid = np.asarray(grid, dtype=float)
    v = np.asarray(value, dtype=float)
    return np.abs(grid[:, None] - v.ravel()[None, :]).argmin(axis=0).reshape(v.shape)


# ---------------------------------------------------------------- Gaussian fit


def gaussian(x, A, W):
    """``A exp(−x²/W²)`` (the paper's Gaussian, ``W`` a half-width, not a std)."""
    return A * np.exp(-((np.asarray(x) / W) ** 2))


@dataclass(frozen=True)
class GaussianFit:
    """``A exp(−x²/W²)`` fitted to a profile; ``*_err`` are one standard error."""

    A: float
    W: float
    A_err: float
    W_err: float
    chi2_red: float
    n: int


def _gaussian_guess(x, y, q):
    """The starting point of each row's fit (``q > 0`` marks the points used): the
    largest |σ| for ``A``, and for ``W`` √2 times the rms |x| of the positive part."""
    used = q > 0
    A0 = y[np.arange(y.shape[0]), np.argmax(np.where(used, np.abs(y), -np.inf), axis=1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = np.where(used, np.clip(y / A0[:, None], 0, None), 0.0)
    spread = _rowsum(pos * x**2)
    W0 = np.sqrt(2.0 * spread / np.maximum(_rowsum(pos), 1e-300))
    span = np.where(used, x, -np.inf).max(axis=1) - np.where(used, x, np.inf).min(axis=1)
    W0 = np.where(W0 > 0, W0, span / 4)
    return A0, W0


def _rowsum(a):
    """Each row's sum, added left to right: the same bits for a row alone or among any
    others (``sum(axis=1)`` adds in an order that depends on the number of rows)."""
    return np.cumsum(a, axis=1)[:, -1]


def _normal(x, x2, y, q, A, W):
    """Cost, gradient and the 2×2 normal matrix of ``q (A e − y)``, ``e = exp(−x²/W²)``
    (``x2 = 2 x²``)."""
    e = np.exp(-((x / W[:, None]) ** 2))
    ja = q * e
    r = A[:, None] * ja - q * y
    jw = ja * (A / W**3)[:, None] * x2
    return (_rowsum(r * r), _rowsum(ja * r), _rowsum(jw * r), _rowsum(ja * ja), _rowsum(ja * jw),
            _rowsum(jw * jw))


def fit_gaussians(x, sigma, sigma_err=None, x_max: float | None = None, max_iter: int = 1000) -> dict:
    """:func:`fit_gaussian` on every row of ``sigma`` (shape ``(m, n)``) at once.

    Levenberg–Marquardt in ``(A, W)`` with the exact Jacobian, the rows vectorised:
    each row's step solves its own damped 2×2 normal equations (Marquardt's scaling of
    the diagonal), taken where the cost falls (damping ÷10) and refused otherwise
    (×10). A row has converged when its step changes both parameters by less than
    1e−10 of themselves (the Gauss–Newton steps shrink quadratically near the
    minimum, so the last step taken is far below that); a row that does not converge
    in ``max_iter`` steps (a noisy profile far from a Gaussian can take a few hundred;
    a row stops being stepped once it has converged), has fewer than 3 usable points,
    or starts from zero gets NaN. Written here rather than a loop of ``scipy.optimize.curve_fit`` calls, which
    spend a millisecond per fit in Python around the same two-parameter problem and
    stop at a relative change of the cost of 1.5e−8 (up to a few 1e−6 from the minimum
    in ``W``); the bootstraps fit thousands of profiles.

    Each row's fit is the same to the last bit alone or among any other rows.

    Returns a dict of ``(m,)`` arrays: ``A, W, A_err, W_err, chi2_red, n``.
    """
    x = np.asarray(x, dtype=float)
    y = np.atleast_2d(np.asarray(sigma, dtype=float))
    if x.ndim != 1 or y.shape[1] != x.size:
        raise ValueError(f"x {x.shape} must be 1-D and sigma {y.shape} have len(x) columns")
    q = np.isfinite(y).astype(float)
    absolute = sigma_err is not None
    if absolute:
        err = np.broadcast_to(np.asarray(sigma_err, dtype=float), y.shape)
        good = np.isfinite(err) & (err > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            q = np.where(good, q / np.where(good, err, 1.0), 0.0)
    if x_max is not None:
        if not x_max > 0:
            raise ValueError(f"x_max must be positive, got {x_max}")
        q = np.where(np.abs(x) <= x_max, q, 0.0)
    y = np.where(q > 0, y, 0.0)
    x2 = 2 * x**2
    n_used = np.sum(q > 0, axis=1)
    A, W = _gaussian_guess(x, y, q)
    m = y.shape[0]
    lam = np.full(m, 1e-3)
    active = (n_used >= 3) & np.isfinite(A) & (A != 0) & np.isfinite(W) & (W > 0)
    done = np.zeros(m, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        cost, g1, g2, a11, a12, a22 = _normal(x, x2, y, q, A, W)
    for _ in range(int(max_iter)):
        live = active & ~done
        if not live.any():
            break
        i = np.flatnonzero(live) if not live.all() else slice(None)
        d11, d22 = a11[i] * (1 + lam[i]), a22[i] * (1 + lam[i])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            det = d11 * d22 - a12[i] ** 2
            dA = -(d22 * g1[i] - a12[i] * g2[i]) / det
            dW = -(d11 * g2[i] - a12[i] * g1[i]) / det
            tA, tW = A[i] + dA, W[i] + dW
            t = _normal(x, x2, y[i], q[i], tA, tW)
        idx = np.arange(m)[i]
        tiny = (np.abs(dA) <= 1e-10 * np.abs(A[i])) & (np.abs(dW) <= 1e-10 * np.abs(W[i]))
        ok = np.isfinite(t[0]) & (t[0] <= cost[i]) & np.isfinite(tA) & np.isfinite(tW) & (tW != 0)
        j = idx[ok]
        A[j], W[j] = tA[ok], tW[ok]
        cost[j], g1[j], g2[j], a11[j], a12[j], a22[j] = (v[ok] for v in t)
        lam[j] = np.maximum(lam[j] / 10, 1e-12)
        k = idx[~ok]
        lam[k] = lam[k] * 10
        done[idx[tiny]] = True
        done[k[lam[k] > 1e16]] = True  # no step of any damping lowers the cost: at the minimum
    ok = active & done
    dof = np.maximum(n_used - 2, 1)
    scale = np.ones(m) if absolute else cost / dof
    with np.errstate(divide="ignore", invalid="ignore"):
        det = a11 * a22 - a12**2
        A_err = np.sqrt(scale * a22 / det)
        W_err = np.sqrt(scale * a11 / det)
    nan = np.full(m, np.nan)
    return {
        "A": np.where(ok, A, nan),
        "W": np.where(ok, np.abs(W), nan),
        "A_err": np.where(ok, A_err, nan),
        "W_err": np.where(ok, W_err, nan),
        "chi2_red": np.where(ok, cost / dof, nan),
        "n": n_used,
    }


def fit_gaussian(x, sigma, sigma_err=None, x_max: float | None = None) -> GaussianFit:
    """Least-squares fit of ``A exp(−x²/W²)`` to ``sigma(x)``.

    The fit is :func:`fit_gaussians` on one row; a fit that does not converge raises
    ``RuntimeError``.

    Parameters
    ----------
    x, sigma : (n,) positions from the load (<d>) and response (F0/l).
    sigma_err : optional (n,) standard errors of ``sigma`` (e.g. ``Δσ/√N_e``);
        when given they are taken as absolute, otherwise the covariance is scaled
        by the residual variance.
    x_max : fit only ``|x| ≤ x_max`` (the paper's Gaussian fails in the tail,
        where the response turns negative).

    Examples
    --------
    >>> x = np.linspace(-60, 60, 121)
    >>> f = fit_gaussian(x, gaussian(x, 8.0, 17.5) + 0.01 * np.cos(x))
    >>> round(f.W, 1), round(f.A, 1)
    (17.5, 8.0)
    """
    x = np.asarray(x, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    if x.shape != sigma.shape or x.ndim != 1:
        raise ValueError(f"x {x.shape} and sigma {sigma.shape} must be 1-D of the same length")
    if sigma_err is not None and np.shape(sigma_err) != x.shape:
        raise ValueError(f"sigma_err {np.shape(sigma_err)} must match x {x.shape}")
    r = fit_gaussians(x, sigma[None, :], None if sigma_err is None else np.asarray(sigma_err, float)[None, :], x_max)
    if r["n"][0] < 3:
        raise ValueError(f"need at least 3 usable points to fit a Gaussian, got {int(r['n'][0])}")
    if not np.isfinite(r["W"][0]):
        raise RuntimeError("the Gaussian fit did not converge")
    return GaussianFit(A=float(r["A"][0]), W=float(r["W"][0]), A_err=float(r["A_err"][0]),
                       W_err=float(r["W_err"][0]), chi2_red=float(r["chi2_red"][0]), n=int(r["n"][0]))


@dataclass(frozen=True)
class ConvolutionCheck:
    """Widths ``W(w)`` fitted at each CG width against ``√(W₀² + w²)``.

    ``table`` has columns ``w, W, W_err, W_pred, rel_dev`` (``rel_dev = W/W_pred − 1``);
    ``W0 ± W0_err`` is the intrinsic width fitted to all ``W(w)²``;
    ``max_abs_rel_dev`` the worst relative deviation.
    """

    table: pl.DataFrame
    W0: float
    W0_err: float
    max_abs_rel_dev: float


def _intrinsic_sq(w, W, W_err):
    """``W₀²``, the weighted mean of ``W² − w²`` along the last axis (weights
    ``1/(2 W W_err)²``, all 1 in a row where no error is positive; each row's sums
    added left to right), and the weights and whether they came from the errors."""
    var = (2 * W * W_err) ** 2
    wt = np.where(var > 0, 1.0 / np.where(var > 0, var, 1.0), 0.0)
    from_errors = np.any(wt > 0, axis=-1, keepdims=True)
    wt = np.where(from_errors, wt, 1.0)
    with np.errstate(invalid="ignore", over="ignore"):  # a runaway fit's W² may overflow: NaN
        W0sq = np.cumsum(wt * (W**2 - w**2), axis=-1)[..., -1] / np.cumsum(wt, axis=-1)[..., -1]
    return W0sq, wt, from_errors[..., 0]


def intrinsic_width(w, W, W_err) -> np.ndarray:
    """``W₀`` of :func:`convolution_check` from fitted widths ``W`` (and their errors)
    at the CG widths ``w`` (the last axis; any leading axes are separate checks): the
    root of the weighted mean of ``W² − w²``, NaN where that is not positive or a
    width is NaN."""
    W, W_err = np.asarray(W, dtype=float), np.asarray(W_err, dtype=float)
    W0sq, _, _ = _intrinsic_sq(w, W, W_err)
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(W), axis=-1) & (W0sq > 0)
    return np.where(ok, np.sqrt(np.where(ok, W0sq, 1.0)), np.nan)


def convolution_check(x, w, mean, x_max: float | None = None, mean_err=None) -> ConvolutionCheck:
    """Check that coarse graining widens the Gaussian as ``√(W₀² + w²)``.

    A Gaussian response of half-width ``W₀`` convolved with the floor kernel
    ``exp(−x²/w²)/(√π w)`` is a Gaussian of half-width ``√(W₀² + w²)``.
    Each row ``mean[i]`` (response at width ``w[i]``) is fitted by
    :func:`fit_gaussian`; then ``W₀²`` is the weighted mean of ``W(w)² − w²``
    (weights ``1/(2 W W_err)²``).

    Parameters: ``x`` (n_x,), ``w`` (n_w,), ``mean`` (n_w, n_x), optional
    ``mean_err`` (n_w, n_x) and ``x_max`` passed to :func:`fit_gaussian`.
    """
    x = np.asarray(x, dtype=float)
    w = np.asarray(w, dtype=float)
    mean = np.asarray(mean, dtype=float)
    if mean.shape != (w.size, x.size):
        raise ValueError(f"mean must have shape (len(w), len(x)) = {(w.size, x.size)}, got {mean.shape}")
    if mean_err is not None and np.shape(mean_err) != mean.shape:
        raise ValueError(f"mean_err {np.shape(mean_err)} must match mean {mean.shape}")
    fits = fit_gaussians(x, mean, None if mean_err is None else np.asarray(mean_err, dtype=float), x_max)
    if np.any(fits["n"] < 3):
        raise ValueError(f"need at least 3 usable points to fit a Gaussian, got {int(fits['n'].min())}")
    if not np.all(np.isfinite(fits["W"])):
        raise RuntimeError(f"the Gaussian fit did not converge at w = {w[~np.isfinite(fits['W'])].tolist()}")
    W, We = fits["W"], fits["W_err"]
    W0sq, wt, from_errors = _intrinsic_sq(w, W, We)   # as `intrinsic_width` (the findings' W0)
    W0sq = float(W0sq)
    if not W0sq > 0:
        raise ValueError(f"fitted widths are narrower than the CG widths (W0² = {W0sq:.3g})")
    W0 = math.sqrt(W0sq)
    W0sq_err = 1.0 / np.sqrt(np.sum(wt)) if from_errors else np.std(W**2 - w**2, ddof=1) / np.sqrt(w.size)
    W_pred = np.sqrt(W0sq + w**2)
    rel = W / W_pred - 1.0
    table = pl.DataFrame({"w": w, "W": W, "W_err": We, "W_pred": W_pred, "rel_dev": rel})
    return ConvolutionCheck(table, float(W0), float(W0sq_err / (2 * W0)), float(np.max(np.abs(rel))))


# ---------------------------------------------------------------- fluctuations


@dataclass(frozen=True)
class PowerLawFit:
    """``y = prefactor · w^exponent`` fitted in log-log by ordinary least squares.

    ``stderr`` is the OLS standard error of the exponent; ``bootstrap_stderr``
    (NaN unless requested) the standard deviation of the exponent over bootstrap
    resamples of the realizations; ``w_range`` the widths used.
    """

    exponent: float
    stderr: float
    prefactor: float
    n: int
    w_range: tuple[float, float]
    bootstrap_stderr: float = float("nan")
    extra: dict = field(default_factory=dict)


def _ols(u, v) -> tuple[float, float, float]:
    """Ordinary least squares ``v = a + b u``: ``(b, a, stderr of b)`` (the formulas of
    ``scipy.stats.linregress``, without its per-call overhead: the bootstraps call it
    thousands of times)."""
    um, vm = u.mean(), v.mean()
    du, dv = u - um, v - vm
    sxx = float(np.sum(du * du))  # NumPy's own sums, not BLAS: the same bits on every CPU
    b = float(np.sum(du * dv)) / sxx
    a = float(vm - b * um)
    n = u.size
    sse = float(np.sum((dv - b * du) ** 2))
    return b, a, (float(np.sqrt(sse / (n - 2) / sxx)) if n > 2 else float("nan"))


def fit_power_law(w, y, w_min: float | None = None, w_max: float | None = None) -> PowerLawFit:
    """Fit ``log y = log C + p log w`` on ``w_min ≤ w ≤ w_max`` (finite, positive y only).

    Examples
    --------
    >>> w = np.linspace(1, 10, 20)
    >>> f = fit_power_law(w, 3 * w ** (-2 / 3))
    >>> round(f.exponent, 6), round(f.prefactor, 6)
    (-0.666667, 3.0)
    """
    w = np.asarray(w, dtype=float)
    y = np.asarray(y, dtype=float)
    if w.shape != y.shape or w.ndim != 1:
        raise ValueError(f"w {w.shape} and y {y.shape} must be 1-D of the same length")
    keep = np.isfinite(y) & (y > 0) & (w > 0)
    if w_min is not None:
        keep &= w >= w_min
    if w_max is not None:
        keep &= w <= w_max
    if keep.sum() < 3:
        raise ValueError(
            f"need at least 3 positive points in [{w_min}, {w_max}] to fit a power law, got {int(keep.sum())}"
        )
    slope, intercept, stderr = _ols(np.log(w[keep]), np.log(y[keep]))
    return PowerLawFit(
        exponent=slope,
        stderr=stderr,
        prefactor=float(np.exp(intercept)),
        n=int(keep.sum()),
        w_range=(float(w[keep].min()), float(w[keep].max())),
    )


def relative_std(ens, x: float = 0.0, n_e: int | None = None):
    """``(w, Δσ/|σ|)`` at the sampled position nearest to ``x``, over the first ``n_e``."""
    ens = ensemble_from_table(ens)
    ix = int(nearest_index(ens.x, x))
    return ens.w, ens.std(n_e)[:, ix] / np.abs(ens.mean(n_e)[:, ix])


def fluctuation_exponent(
    ens,
    x: float = 0.0,
    n_e: int | None = None,
    w_min: float | None = None,
    w_max: float | None = None,
    bootstrap: int = 0,
    seed: int = 0,
) -> PowerLawFit:
    """Exponent of ``Δσ/σ ∝ w^p`` at ``x`` (paper: ``p ≈ −2/3`` at ``x = 0``).

    ``bootstrap > 0`` resamples the realizations with replacement that many times
    (``numpy.random.default_rng(seed)``) and reports the spread of the refitted
    exponent as ``bootstrap_stderr`` — the honest error bar, since the OLS error
    ignores the correlation between widths. ``extra`` holds ``x_used``.

    Examples
    --------
    >>> from granrs.synthetic import synthetic_ensemble
    >>> t = synthetic_ensemble(exponent=-2/3, seed=1)
    >>> f = fluctuation_exponent(t, w_min=1, w_max=10, bootstrap=50)
    >>> bool(abs(f.exponent + 2/3) < 3 * f.bootstrap_stderr)
    True
    """
    ens = ensemble_from_table(ens)
    if bootstrap < 0:
        raise ValueError(f"bootstrap must be >= 0, got {bootstrap}")
    sub = ens.subset(np.arange(ens.n_e if n_e is None else int(n_e)))
    if sub.n_e < 2:
        raise ValueError(f"need at least 2 realizations for a standard deviation, got {sub.n_e}")
    ix = int(nearest_index(sub.x, x))
    w, rel = relative_std(sub, sub.x[ix])
    fit = fit_power_law(w, rel, w_min, w_max)
    boot = float("nan")
    if bootstrap:
        rng = np.random.default_rng(seed)
        v = sub.values[:, :, ix]
        exps = []
        for _ in range(bootstrap):
            b = v[rng.integers(0, sub.n_e, sub.n_e)]
            r = b.std(axis=0, ddof=1) / np.abs(b.mean(axis=0))
            try:
                exps.append(fit_power_law(w, r, w_min, w_max).exponent)
            except ValueError:
                continue
        boot = float(np.std(exps, ddof=1)) if len(exps) > 1 else float("nan")
    return PowerLawFit(
        fit.exponent, fit.stderr, fit.prefactor, fit.n, fit.w_range, boot, {"x_used": float(sub.x[ix])}
    )


def decay_lengths(
    ens,
    w_values=None,
    n_e: int | None = None,
    x_min: float = 0.0,
    x_max: float | None = None,
) -> pl.DataFrame:
    """Exponential decay length of ``Δσ`` vs ``|x|``, one per CG width.

    Fits ``log Δσ = log B − |x|/λ`` by OLS on ``x_min ≤ |x| ≤ x_max`` (both sides
    of the load). Returns columns ``w, decay_length, decay_length_err, amplitude, n``
    (``decay_length_err`` from the slope's standard error).

    Examples
    --------
    >>> from granrs.synthetic import synthetic_ensemble
    >>> t = synthetic_ensemble(decay_length=12.0, seed=2)
    >>> d = decay_lengths(t, w_values=[4.0], x_max=40)
    >>> bool(abs(d["decay_length"][0] - 12) < 1.5)
    True
    """
    from scipy import stats  # here: importing scipy.stats takes seconds, and the job never needs it

    ens = ensemble_from_table(ens)
    iw = np.arange(ens.w.size) if w_values is None else np.unique(nearest_index(ens.w, w_values))
    std = ens.std(n_e)
    ax = np.abs(ens.x)
    rows = []
    for i in np.atleast_1d(iw):
        keep = (ax >= x_min) & np.isfinite(std[i]) & (std[i] > 0)
        if x_max is not None:
            keep &= ax <= x_max
        if keep.sum() < 3:
            raise ValueError(f"need >= 3 positive Δσ values in |x| ∈ [{x_min}, {x_max}] at w={ens.w[i]}")
        r = stats.linregress(ax[keep], np.log(std[i, keep]))
        lam = -1.0 / r.slope
        rows.append(
            {
                "w": float(ens.w[i]),
                "decay_length": float(lam),
                "decay_length_err": float(r.stderr / r.slope**2),
                "amplitude": float(np.exp(r.intercept)),
                "n": int(keep.sum()),
            }
        )
    return pl.DataFrame(rows)


# ---------------------------------------------------------------- plateaus of the ensemble


def plateau_table(ens, eps: float = 0.05, n_e: int | None = None, x_values=None, **plateau_kw) -> pl.DataFrame:
    """Plateau of the mean response at each position (all sampled x, or the nearest to ``x_values``).

    Columns ``x, delta_w, w0, w_lo, w_hi, touches_lo, touches_hi``; keyword
    arguments go to :func:`granrs.analysis.plateau_width` (``w0_max``, ``refine``, ...).
    """
    ens = ensemble_from_table(ens)
    ix = np.arange(ens.x.size) if x_values is None else np.atleast_1d(nearest_index(ens.x, x_values))
    p = plateau_width(ens.w, ens.mean(n_e)[:, ix], eps=eps, **plateau_kw)
    return pl.DataFrame(
        {
            "x": ens.x[ix],
            "delta_w": p.delta_w,
            "w0": p.w0,
            "w_lo": p.w_lo,
            "w_hi": p.w_hi,
            "touches_lo": p.touches_lo,
            "touches_hi": p.touches_hi,
        }
    )


def plateau_vs_ensemble_size(
    ens,
    n_e_values,
    x_values=(0.0,),
    eps: float = 0.05,
    method: str = "first",
    n_draws: int = 20,
    seed: int = 0,
    **plateau_kw,
) -> pl.DataFrame:
    """``Δw`` of the mean over sub-ensembles of size ``N_e`` (paper Fig. 3 inset).

    ``method="first"``: the first ``N_e`` realizations (interleaved order, see
    module doc); ``delta_w_std`` is NaN. ``method="random"``: ``n_draws`` random
    subsets without replacement (``numpy.random.default_rng(seed)``); ``delta_w``
    is the mean over draws and ``delta_w_std`` their standard deviation.

    Returns columns ``n_e, x, delta_w, delta_w_std`` (one row per N_e and x).
    """
    ens = ensemble_from_table(ens)
    if method not in ("first", "random"):
        raise ValueError(f"method must be 'first' or 'random', got {method!r}")
    n_e_values = [int(n) for n in np.atleast_1d(n_e_values)]
    bad = [n for n in n_e_values if not 1 <= n <= ens.n_e]
    if bad:
        raise ValueError(f"n_e values {bad} outside [1, {ens.n_e}]")
    if method == "random" and n_draws < 1:
        raise ValueError(f"n_draws must be >= 1, got {n_draws}")
    ix = np.atleast_1d(nearest_index(ens.x, x_values))
    rng = np.random.default_rng(seed)
    rows = []
    for n in n_e_values:
        if method == "first":
            p = plateau_width(ens.w, ens.mean(n)[:, ix], eps=eps, **plateau_kw)
            dw, sd = p.delta_w, np.full(ix.size, np.nan)
        else:
            draws = []
            for _ in range(n_draws):
                idx = rng.choice(ens.n_e, size=n, replace=False)
                m = ens.values[idx][:, :, ix].mean(axis=0)
                draws.append(plateau_width(ens.w, m, eps=eps, **plateau_kw).delta_w)
            draws = np.array(draws)
            dw = draws.mean(axis=0)
            sd = draws.std(axis=0, ddof=1) if n_draws > 1 else np.full(ix.size, np.nan)
        for k, i in enumerate(ix):
            rows.append({"n_e": n, "x": float(ens.x[i]), "delta_w": float(dw[k]), "delta_w_std": float(sd[k])})
    return pl.DataFrame(rows)


def plateau_curvature_ratio(delta_w, d2sigma, sigma, eps: float = 0.05) -> np.ndarray:
    """``(Δw)² |∂²σ/∂x²| / (ε |σ|)`` — the paper's relation says this is of order 1.

    For a Gaussian response of half-width ``W`` at ``x = 0`` coarse grained from
    ``w → 0`` the exact small-ε value is 8 (plateau from 0 to ``2W√ε`` around
    ``w₀ = W√(2ε)``, curvature ``2σ/W²``), so "≈" means "up to a factor of order 1".

    >>> float(plateau_curvature_ratio(2.0, 0.01, 1.0, eps=0.04))
    1.0
    """
    if not (np.isfinite(eps) and eps > 0):
        raise ValueError(f"eps must be positive, got {eps}")
    delta_w, d2sigma, sigma = np.broadcast_arrays(
        np.asarray(delta_w, float), np.asarray(d2sigma, float), np.asarray(sigma, float)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        return delta_w**2 * np.abs(d2sigma) / (eps * np.abs(sigma))


def curvature_check(
    ens, eps: float = 0.05, w_deriv: float = 4.0, n_e: int | None = None, derivatives=None, width=None, **plateau_kw
) -> tuple[pl.DataFrame, dict]:
    """Test ``(Δw)² |σ''| ≈ ε |σ|`` at every sampled x of the mean response.

    ``derivatives``: optional ``(σ', σ'')`` at the ensemble's x (e.g. exact ones
    from :func:`granrs.analysis.mean_floor_derivatives`); otherwise they are taken
    from the sampled mean profile at the width nearest ``w_deriv`` with
    :func:`granrs.analysis.profile_derivatives` (``width`` enables the spectral route).

    Returns ``(table, summary)``: table columns ``x, delta_w, sigma, d1, d2, ratio``;
    summary ``{"w_deriv_used", "median_ratio", "spearman_dw_vs_abs_d2", "spearman_dw_vs_abs_d1"}``
    (the paper finds Δw anti-correlated with |σ''| rather than with |σ'|).
    """
    ens = ensemble_from_table(ens)
    iw = int(nearest_index(ens.w, w_deriv))
    mean = ens.mean(n_e)
    s = mean[iw]
    if derivatives is None:
        d1, d2 = profile_derivatives(ens.x, s, width=width)
    else:
        d1, d2 = (np.asarray(a, dtype=float) for a in derivatives)
        if d1.shape != ens.x.shape or d2.shape != ens.x.shape:
            raise ValueError(f"derivatives must each have shape {ens.x.shape}")
    p = plateau_width(ens.w, mean, eps=eps, **plateau_kw)
    ratio = plateau_curvature_ratio(p.delta_w, d2, s, eps)
    table = pl.DataFrame({"x": ens.x, "delta_w": p.delta_w, "sigma": s, "d1": d1, "d2": d2, "ratio": ratio})
    fin = np.isfinite(ratio)
    from scipy import stats  # here: importing scipy.stats takes seconds, and the job never needs it

    summary = {
        "w_deriv_used": float(ens.w[iw]),
        "median_ratio": float(np.median(ratio[fin])) if fin.any() else float("nan"),
        "spearman_dw_vs_abs_d2": float(stats.spearmanr(p.delta_w, np.abs(d2)).statistic),
        "spearman_dw_vs_abs_d1": float(stats.spearmanr(p.delta_w, np.abs(d1)).statistic),
    }
    return table, summary
