"""x-derivatives of the floor response (Fig. 3 of the paper).

Two routes:

* **exact**, from the floor forces: the Gaussian floor stress
  ``σ_zz(x) = −Σ_i f_iz g_w(x − x_i)``, ``g_w(u) = exp(−u²/w²)/(√π w)``, summed
  over periodic images, is differentiated analytically:
  ``g_w' = −(2u/w²) g_w`` and ``g_w'' = (4u²/w⁴ − 2/w²) g_w``
  (:func:`gaussian_floor_stress`, :func:`mean_floor_derivatives`);
* **from a sampled profile** when only the tidy table is at hand
  (:func:`profile_derivatives`): spectral differentiation on a uniform periodic
  grid, or second-order finite differences otherwise.

Conventions: ``f_iz`` is the vertical force *on* floor disk ``i`` (negative
when the pile pushes it down), so ``σ_zz`` is compressive positive. Forces and
lengths are in the caller's units and ``σ_zz`` comes out in force per length;
pass ``F0`` to get ``σ_zz`` in units of ``F0/l`` (the paper's unit). The
kernel is cut at ``cutoff·w`` (default 7: the neglected tail is below
``exp(−49) ≈ 5e−22`` of the kernel).

Examples
--------
>>> import numpy as np
>>> s, d1, d2 = gaussian_floor_stress([0.0], [-1.0], np.array([0.0]), w=4.0, width=170.0, deriv=2)
>>> round(float(s[0] * np.sqrt(np.pi) * 4.0), 12), abs(float(d1[0])), round(float(d2[0] / s[0]), 12)
(1.0, 0.0, -0.125)
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = ["gaussian_floor_stress", "mean_floor_derivatives", "profile_derivatives"]


def gaussian_floor_stress(
    x_floor,
    f_z,
    x,
    w: float,
    width: float,
    deriv: int = 0,
    origin: float = 0.0,
    F0: float | None = None,
    cutoff: float = 7.0,
):
    """Gaussian floor stress and (optionally) its first and second x-derivatives.

    Parameters
    ----------
    x_floor, f_z : (n_f,) floor-disk positions and vertical forces on them
        (for the *response*, the loaded minus the unloaded forces).
    x : (n_x,) positions at which to evaluate, measured from ``origin``.
    w : CG width (paper convention, ``exp(−u²/w²)``), > 0.
    width : periodic box width ``l``, > 0.
    deriv : 0 returns ``σ``; 1 returns ``(σ, σ')``; 2 returns ``(σ, σ', σ'')``.
    origin : position of the load (``x`` is measured from it, as in the tidy table).
    F0 : if given, results are multiplied by ``l/F0`` (units ``F0/l``, ``F0/l/length``, ...).

    Examples
    --------
    >>> x = np.linspace(-5, 5, 1001)
    >>> s = gaussian_floor_stress([0.0], [-2.0], x, w=1.0, width=10.0)
    >>> round(float(np.sum(s) * (x[1] - x[0])), 6)       # integral = total force
    2.0
    """
    x_floor = np.asarray(x_floor, dtype=float).ravel()
    f_z = np.asarray(f_z, dtype=float).ravel()
    x = np.asarray(x, dtype=float)
    if x_floor.shape != f_z.shape:
        raise ValueError(f"x_floor {x_floor.shape} and f_z {f_z.shape} must have the same shape")
    if not (np.isfinite(w) and w > 0):
        raise ValueError(f"CG width w must be positive, got {w}")
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"width must be positive, got {width}")
    if deriv not in (0, 1, 2):
        raise ValueError(f"deriv must be 0, 1 or 2, got {deriv}")
    if F0 is not None and not (np.isfinite(F0) and F0 != 0):
        raise ValueError(f"F0 must be a non-zero force, got {F0}")
    if cutoff <= 0:
        raise ValueError(f"cutoff must be positive, got {cutoff}")
    # The compiled floor coarse graining (granrs.cg) with its exact kernel derivatives.
    from ..cg import floor_stress_from_forces

    xs = (x.ravel() + origin) % width
    scale = 1.0 if F0 is None else width / F0
    outs = [
        floor_stress_from_forces(x_floor, f_z, width, xs, float(w), cutoff=cutoff, derivative=k).reshape(x.shape)
        * scale
        for k in range(deriv + 1)
    ]
    return outs[0] if deriv == 0 else tuple(outs)


def mean_floor_derivatives(
    realizations: Iterable,
    x,
    w: float = 4.0,
    width: float | None = None,
    F0: float | None = None,
):
    """Ensemble mean of ``σ``, ``∂σ/∂x`` and ``∂²σ/∂x²`` from floor forces.

    ``realizations`` yields ``(x_floor, f_z, x_load)`` triples (the response
    forces on the floor and the position of the load) — or dicts with those
    keys. Differentiation is linear, so the derivative of the mean is the mean
    of the exact per-realization derivatives. Returns ``(σ, σ', σ'')``, each of
    shape ``x.shape``.

    Examples
    --------
    >>> r = [([0.0], [-1.0], 0.0), ([10.0], [-1.0], 10.0)]
    >>> s, d1, d2 = mean_floor_derivatives(r, np.array([0.0]), w=4.0, width=170.0)
    >>> round(float(d2[0] / s[0]), 12)
    -0.125
    """
    if width is None:
        raise ValueError("width (the periodic box width l) is required")
    acc = None
    n = 0
    for r in realizations:
        if isinstance(r, dict):
            xf, fz, x0 = r["x_floor"], r["f_z"], r.get("x_load", 0.0)
        else:
            xf, fz, x0 = r
        res = gaussian_floor_stress(xf, fz, x, w, width, deriv=2, origin=x0, F0=F0)
        acc = list(res) if acc is None else [a + b for a, b in zip(acc, res)]
        n += 1
    if n == 0:
        raise ValueError("realizations is empty")
    return tuple(a / n for a in acc)


def profile_derivatives(x, sigma, width: float | None = None, method: str = "auto"):
    """First and second x-derivatives of a sampled profile.

    Parameters
    ----------
    x : (n_x,) strictly increasing positions.
    sigma : (n_x,) or (..., n_x) profile(s) sampled at ``x``.
    width : the period ``l``; required for ``method="spectral"``.
    method : ``"spectral"`` (FFT; needs a uniform grid of exactly one period,
        ``n_x·Δx = l``), ``"fd"`` (second-order finite differences, one-sided
        at the ends; ``np.gradient`` applied twice), or ``"auto"`` (spectral when
        possible, otherwise finite differences).

    Returns
    -------
    tuple
        ``(σ', σ'')`` with the shape of ``sigma``.

    Notes
    -----
    Spectral differentiation is exact for a band-limited profile; a profile
    coarse grained with a Gaussian of width ``w`` has spectrum ``∝ exp(−k²w²/4)``,
    so a grid spacing of ``w/2`` already gives round-off accuracy.

    Examples
    --------
    >>> x = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> d1, d2 = profile_derivatives(x, np.sin(x), width=2 * np.pi)
    >>> bool(np.allclose(d1, np.cos(x)) and np.allclose(d2, -np.sin(x)))
    True
    """
    x = np.asarray(x, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    if x.ndim != 1 or x.size < 3:
        raise ValueError(f"x must be 1-D with at least 3 points, got shape {x.shape}")
    if sigma.shape[-1] != x.size:
        raise ValueError(f"sigma's last axis ({sigma.shape}) must match len(x) = {x.size}")
    dx = np.diff(x)
    if np.any(dx <= 0):
        raise ValueError("x must be strictly increasing")
    if method not in ("auto", "spectral", "fd"):
        raise ValueError(f"method must be 'auto', 'spectral' or 'fd', got {method!r}")
    uniform = np.allclose(dx, dx[0], rtol=1e-9, atol=0.0)
    one_period = width is not None and np.isclose(x.size * dx[0], width, rtol=1e-9)
    if method == "spectral" and not (uniform and one_period):
        raise ValueError(
            f"spectral differentiation needs a uniform grid covering one period: "
            f"uniform={uniform}, n_x*dx={x.size * dx[0]}, width={width}"
        )
    if method == "spectral" or (method == "auto" and uniform and one_period):
        k = 2.0 * np.pi * np.fft.fftfreq(x.size, d=dx[0])
        s_hat = np.fft.fft(sigma, axis=-1)
        k1 = 1j * k
        if x.size % 2 == 0:
            k1[x.size // 2] = 0.0  # the Nyquist mode has no odd derivative on a real grid
        d1 = np.fft.ifft(k1 * s_hat, axis=-1).real
        d2 = np.fft.ifft(-(k**2) * s_hat, axis=-1).real
        return d1, d2
    d1 = np.gradient(sigma, x, axis=-1, edge_order=2)
    d2 = np.gradient(d1, x, axis=-1, edge_order=2)
    return d1, d2
