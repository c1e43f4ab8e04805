"""Elastic reference for the floor response.

An isotropic, linear elastic layer of thickness ``h`` on a rigid base, periodic
with width ``l``, loaded by a vertical point force ``F`` on its top surface at
``x = 0``. The normal stress on the base (compressive positive) is the Fourier
series

    σ_zz(x) = (F/l) [1 + 2 Σ_{n≥1} T(t_n) cos(2π n x / l)],   t_n = 2π n h / l,

with the transfer function

* frictionless base:  ``T(t) = 2 (t cosh t + sinh t) / (2t + sinh 2t)``;
* bonded base:        ``T(t) = (1+κ)[(1+κ) cosh t + 2t sinh t] / [2κ cosh 2t + 4t² + 1 + κ²]``,
  ``κ = (3 − ν)/(1 + ν)`` (2-D medium, plane stress).

Both are evaluated with the factors ``e^{−t}`` pulled out, so large ``t`` never
overflows; ``T(t) ~ t e^{−t}``, and the series is summed until ``T < 1e−17``.
``T(0) = 1`` for both bases, so ``∫ σ_zz dx = F`` over one period exactly.

Units: ``x``, ``h`` and ``l`` in one length unit, ``σ_zz`` in ``F`` per that unit.
The paper's DEM response is quoted in ``F_0/l``: multiply by ``l/F``.

Examples
--------
>>> import numpy as np
>>> s = elastic_response(np.array([0.0]), h=22.0, width=170.0)
>>> 0.8 < float(s[0]) * 22.0 < 0.95      # peak ≈ 0.8–0.9 F/h
True
"""

from __future__ import annotations

import numpy as np

__all__ = ["transfer_function", "elastic_response", "kappa_2d"]

_BASES = ("frictionless", "bonded")


def kappa_2d(nu: float) -> float:
    """Kolosov constant of a 2-D (plane-stress) medium, ``κ = (3 − ν)/(1 + ν)``.

    >>> kappa_2d(1/3)
    2.0
    """
    if not (-1.0 < nu < 1.0):  # a 2-D medium allows nu up to 1
        raise ValueError(f"Poisson ratio nu must lie in (-1, 1) for a 2-D medium, got {nu}")
    return (3.0 - nu) / (1.0 + nu)


def transfer_function(t, base: str = "frictionless", nu: float = 0.3) -> np.ndarray:
    """``T(t)`` of the layer for wave-number-times-thickness ``t ≥ 0`` (see module doc).

    >>> round(float(transfer_function(0.0)), 12), round(float(transfer_function(0.0, "bonded")), 12)
    (1.0, 1.0)
    """
    t = np.asarray(t, dtype=float)
    if np.any(t < 0) or not np.all(np.isfinite(t)):
        raise ValueError("t must be finite and non-negative")
    if base not in _BASES:
        raise ValueError(f"base must be one of {_BASES}, got {base!r}")
    q = np.exp(-2.0 * t)
    e = np.exp(-t)
    if base == "frictionless":
        # 2(t cosh t + sinh t) = e^t [t(1+q) + (1−q)];  2t + sinh 2t = e^{2t} [2t q + (1−q²)/2]
        num = t * (1.0 + q) + (1.0 - q)
        den = 2.0 * t * q + 0.5 * (1.0 - q * q)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = e * num / den
        return np.where(t < 1e-8, 1.0, out)
    k = kappa_2d(nu)
    # (1+κ)cosh t + 2t sinh t = e^t [(1+κ)(1+q)/2 + t(1−q)];  2κ cosh 2t = κ e^{2t}(1+q²)
    num = (1.0 + k) * (0.5 * (1.0 + k) * (1.0 + q) + t * (1.0 - q))
    den = k * (1.0 + q * q) + (4.0 * t * t + 1.0 + k * k) * q
    return e * num / den


def elastic_response(
    x, h: float, width: float, F: float = 1.0, base: str = "frictionless", nu: float = 0.3
) -> np.ndarray:
    """Floor stress ``σ_zz(x)`` under a point load ``F`` at ``x = 0`` (see module doc).

    Parameters
    ----------
    x : positions on the base (any shape), same unit as ``h`` and ``width``.
    h : layer thickness (> 0).
    width : period ``l`` (> 0).
    F : load magnitude.
    base : ``"frictionless"`` or ``"bonded"``.
    nu : Poisson ratio (bonded base only).

    Returns
    -------
    numpy.ndarray
        σ_zz in units of F per length, compressive positive, shape of ``x``.

    Examples
    --------
    >>> x = np.linspace(-85, 85, 2048, endpoint=False)
    >>> s = elastic_response(x, 22.0, 170.0)
    >>> round(float(s.sum() * (x[1] - x[0])), 12)
    1.0
    """
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"layer thickness h must be positive, got {h}")
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"width must be positive, got {width}")
    x = np.asarray(x, dtype=float)
    # T(t) ≤ 2 t e^{-t}·(1+...) : stop once it is below 1e-17 (t ≈ 45 suffices).
    t_max = 50.0
    n_max = max(1, int(np.ceil(t_max * width / (2.0 * np.pi * h))))
    n = np.arange(1, n_max + 1)
    T = transfer_function(2.0 * np.pi * n * h / width, base=base, nu=nu)
    phase = 2.0 * np.pi / width * x[..., None] * n
    return (F / width) * (1.0 + 2.0 * np.sum(T * np.cos(phase), axis=-1))
