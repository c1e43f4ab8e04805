"""Synthetic ensembles in the tidy format, with known answers.

For tests of the analysis and for demonstrating the figures without running the
engine. Two generators:

* :func:`synthetic_ensemble` — the tidy table directly, from a known mean
  response and a noise of known statistics:

      σ_r(x, w) = m(x, w) + c · w^p · m(0, w) · exp(−|x|/λ) · ξ_r(x, w)

  ``m`` is the coarse-grained Gaussian ``A exp(−x²/W²)`` (exactly widened to
  ``√(W² + w²)``) or the coarse-grained elastic layer of
  :mod:`granrs.analysis.elastic`; ``ξ_r`` is a unit-variance Gaussian field with
  correlation length ``corr_length`` in x, varying smoothly with ``w``. Hence,
  in expectation, ``Δσ/σ`` at ``x = 0`` is ``c w^p`` and ``Δσ`` decays as
  ``exp(−|x|/λ)``.
* :func:`synthetic_floor_forces` + :func:`table_from_floor_forces` — per
  realization floor disks and forces (mean load share plus independent noise),
  coarse grained with the Gaussian kernel in NumPy. Uncorrelated forces give
  ``Δσ ∝ w^(−1/2)``.

Units as everywhere in the analysis: lengths in ``<d>``, stress in ``F0/l``
(so ``∫ m dx = l``).

Examples
--------
>>> t = synthetic_ensemble(n_samples=2, n_loads=3, seed=0)
>>> sorted(t.columns) == sorted(["sample", "load", "x", "w", "sigma_zz"])
True
"""

from __future__ import annotations

import numpy as np
import polars as pl

from .analysis.derivatives import gaussian_floor_stress
from .analysis.elastic import transfer_function

__all__ = [
    "default_x",
    "default_w",
    "mean_response",
    "noise_amplitude",
    "synthetic_ensemble",
    "synthetic_uniform",
    "synthetic_floor_forces",
    "table_from_floor_forces",
]


def default_x(width: float = 170.0, dx: float = 1.0) -> np.ndarray:
    """Uniform grid of one period, ``[−l/2, l/2)`` with spacing ``dx``."""
    n = int(round(width / dx))
    return -0.5 * width + np.arange(n) * (width / n)


def default_w() -> np.ndarray:
    """CG widths 0.25, 0.5, ..., 15 <d>."""
    return np.arange(1, 61) * 0.25


def mean_response(x, w, width: float = 170.0, W: float = 17.5, kind: str = "gaussian", h: float = 22.0, base: str = "frictionless"):
    """Known mean response ``m(x, w)`` in F0/l, shape (len(w), len(x)).

    ``kind="gaussian"``: the periodic sum of ``A exp(−x²/W²)`` with ``∫ = l``,
    coarse grained exactly (half-width ``√(W² + w²)``). ``kind="elastic"``: the
    elastic layer of thickness ``h`` (Fourier modes damped by ``exp(−k²w²/4)``,
    the transform of the kernel ``exp(−x²/w²)/(√π w)``).
    """
    x = np.asarray(x, dtype=float)
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if kind == "gaussian":
        Wt = np.sqrt(W**2 + w**2)[:, None]
        out = np.zeros((w.size, x.size))
        for k in range(-3, 4):
            out += np.exp(-(((x[None, :] + k * width) / Wt) ** 2))
        return out * width / (np.sqrt(np.pi) * Wt)
    if kind == "elastic":
        n = np.arange(1, int(np.ceil(50 * width / (2 * np.pi * h))) + 1)
        k = 2 * np.pi * n / width
        T = transfer_function(k * h, base=base)
        damp = np.exp(-((k[None, :] * w[:, None]) ** 2) / 4)
        return 1.0 + 2.0 * (damp * T) @ np.cos(k[:, None] * x[None, :])
    raise ValueError(f"kind must be 'gaussian' or 'elastic', got {kind!r}")


def noise_amplitude(x, w, m, noise: float, exponent: float, decay_length: float) -> np.ndarray:
    """The noise's standard deviation ``a(x, w) = c w^p m(0, w) exp(−|x|/λ)`` of
    `synthetic_ensemble` (shape ``(len(w), len(x))``), for the mean ``m`` on that grid."""
    x = np.asarray(x, dtype=float)
    w = np.asarray(w, dtype=float)
    return noise * w[:, None] ** exponent * m[:, [int(np.argmin(np.abs(x)))]] * np.exp(-np.abs(x) / decay_length)[None, :]


def _field(rng, n_x, dx, corr_length):
    """Unit-variance periodic Gaussian field, Gaussian correlation of length corr_length."""
    white = rng.standard_normal(n_x)
    if corr_length <= 0:
        return white
    k = 2 * np.pi * np.fft.fftfreq(n_x, d=dx)
    filt = np.exp(-((k * corr_length) ** 2) / 4)
    f = np.fft.ifft(np.fft.fft(white) * filt).real
    return f / np.sqrt(np.sum(filt**2) / n_x)


def synthetic_ensemble(
    n_samples: int = 10,
    n_loads: int = 11,
    x=None,
    w=None,
    width: float = 170.0,
    W: float = 17.5,
    kind: str = "gaussian",
    noise: float = 0.3,
    exponent: float = -2.0 / 3.0,
    decay_length: float = 20.0,
    corr_length: float = 2.0,
    seed: int = 0,
    sample_share: float = 0.0,
) -> pl.DataFrame:
    """Tidy table of ``n_samples × n_loads`` synthetic responses (see module doc).

    Parameters
    ----------
    x, w : grids (defaults :func:`default_x`, :func:`default_w`).
    W, kind, width : the mean response (:func:`mean_response`).
    noise, exponent : ``c`` and ``p`` of ``Δσ/σ = c w^p`` at ``x = 0`` (w in <d>).
    decay_length : ``λ`` of ``Δσ ∝ exp(−|x|/λ)`` (``inf`` for none).
    corr_length : correlation length ``ℓ`` of the noise in x; at width ``w`` the
        noise has a Gaussian correlation of length ``√(ℓ² + w²)`` (as if coarse grained).
    seed : ``numpy.random.default_rng(seed)``.
    sample_share : the share ``ρ`` of the noise's variance that a sample's loads have
        in common (0: every load independent; 1: the loads of one sample identical).
        The noise of load ``j`` of sample ``s`` is ``√ρ ζ_s + √(1 − ρ) ξ_sj`` with
        ``ζ_s`` and ``ξ_sj`` independent fields of the kind above, so at every
        ``(x, w)`` the variance components are known: between samples
        ``ρ a(x, w)²`` and within a sample ``(1 − ρ) a(x, w)²``, ``a`` the noise
        amplitude (`noise_amplitude`).

    Notes
    -----
    The noise field of each realization is ``cos θ(w) ξ₁(x) + sin θ(w) ξ₂(x)``
    with ``θ`` going from 0 to π/2 linearly in ``log w`` across the grid: unit
    variance at every ``w``, smooth in ``w``, decorrelating between small and large ``w``.
    """
    if n_samples < 1 or n_loads < 1:
        raise ValueError(f"n_samples and n_loads must be >= 1, got {n_samples}, {n_loads}")
    if noise < 0:
        raise ValueError(f"noise must be >= 0, got {noise}")
    if decay_length <= 0:
        raise ValueError(f"decay_length must be positive, got {decay_length}")
    if not 0.0 <= sample_share <= 1.0:
        raise ValueError(f"sample_share = {sample_share!r}: must be in [0, 1]")
    x = default_x(width) if x is None else np.asarray(x, dtype=float)
    w = default_w() if w is None else np.asarray(w, dtype=float)
    if np.any(w <= 0):
        raise ValueError("w must be positive")
    rng = np.random.default_rng(seed)
    m = mean_response(x, w, width, W, kind)
    amp = noise_amplitude(x, w, m, noise, exponent, decay_length)
    lw = np.log(w)
    theta = 0.5 * np.pi * (lw - lw.min()) / max(np.ptp(lw), 1e-300)
    dx = float(np.median(np.diff(x))) if x.size > 1 else 1.0
    n_r = n_samples * n_loads
    k = 2 * np.pi * np.fft.fftfreq(x.size, d=dx)
    # correlation length grows with the CG width, as coarse graining would make it
    filt = np.exp(-(k[None, :] ** 2) * (corr_length**2 + w[:, None] ** 2) / 4)
    filt /= np.sqrt(np.sum(filt**2, axis=1, keepdims=True) / x.size)
    c, s_ = np.cos(theta)[:, None], np.sin(theta)[:, None]

    def field():
        wh = np.fft.fft(rng.standard_normal((2, x.size)), axis=-1)
        xi1 = np.fft.ifft(wh[0][None, :] * filt, axis=-1).real
        xi2 = np.fft.ifft(wh[1][None, :] * filt, axis=-1).real
        return c * xi1 + s_ * xi2

    vals = np.empty((n_r, w.size, x.size))
    a_s, a_l = np.sqrt(sample_share), np.sqrt(1.0 - sample_share)
    for si in range(n_samples):
        common = field() if sample_share > 0 else 0.0
        for j in range(n_loads):
            vals[si * n_loads + j] = m + amp * (a_s * common + a_l * field())
    sample = np.repeat(np.arange(n_samples), n_loads)
    load = np.tile(np.arange(n_loads), n_samples)
    return pl.DataFrame(
        {
            "sample": np.repeat(sample, w.size * x.size).astype(np.int64),
            "load": np.repeat(load, w.size * x.size).astype(np.int64),
            "x": np.tile(x, n_r * w.size),
            "w": np.tile(np.repeat(w, x.size), n_r),
            "sigma_zz": vals.ravel(),
        }
    )


def synthetic_uniform(
    n_samples: int = 5, x=None, w=None, width: float = 170.0, noise: float = 0.05, corr_length: float = 0.5, seed: int = 0
) -> pl.DataFrame:
    """Responses to uniform loads (``kind`` = ``"vertical"``, mean 1, and ``"oblique"``,
    45°, mean ``sin 45°``, in F0/l), with relative noise ``noise · w^(−1/2)``.

    Columns ``kind, sample, load, x, w, sigma_zz`` (``load`` is 0)."""
    x = default_x(width) if x is None else np.asarray(x, dtype=float)
    w = default_w() if w is None else np.asarray(w, dtype=float)
    rng = np.random.default_rng(seed)
    dx = float(np.median(np.diff(x))) if x.size > 1 else 1.0
    frames = []
    for kind, level in (("vertical", 1.0), ("oblique", np.sin(np.pi / 4))):
        for s in range(n_samples):
            xi = _field(rng, x.size, dx, corr_length)
            v = level * (1 + noise * w[:, None] ** -0.5 * xi[None, :])
            frames.append(
                pl.DataFrame(
                    {
                        "kind": [kind] * v.size,
                        "sample": np.full(v.size, s, dtype=np.int64),
                        "load": np.zeros(v.size, dtype=np.int64),
                        "x": np.tile(x, w.size),
                        "w": np.repeat(w, x.size),
                        "sigma_zz": v.ravel(),
                    }
                )
            )
    return pl.concat(frames)


def synthetic_floor_forces(
    n_floor: int = 160,
    width: float = 170.0,
    W: float | None = 17.5,
    F0: float = 1.0,
    noise: float = 0.5,
    x_load: float = 0.0,
    seed: int = 0,
):
    """One realization of floor disks and the vertical forces on them.

    Disks at ``l(k + u_k)/n_floor`` with ``u_k`` uniform in (0, 1) (independent
    positions per realization); forces ``f_k = −F0 · s_k · (1 + noise · η_k)``,
    ``η_k`` independent standard normal, ``s_k`` the share of the load of a
    Gaussian response of half-width ``W`` centred on ``x_load`` (uniform share
    ``1/n_floor`` if ``W`` is None). Returns ``(x_floor, f_z)``.
    """
    if n_floor < 1:
        raise ValueError(f"n_floor must be >= 1, got {n_floor}")
    rng = np.random.default_rng(seed)
    xf = width * (np.arange(n_floor) + rng.uniform(0, 1, n_floor)) / n_floor - 0.5 * width
    if W is None:
        share = np.full(n_floor, 1.0 / n_floor)
    else:
        u = (xf - x_load + 0.5 * width) % width - 0.5 * width
        share = np.exp(-((u / W) ** 2)) * (width / n_floor) / (np.sqrt(np.pi) * W)
    fz = -F0 * share * (1 + noise * rng.standard_normal(n_floor))
    return xf, fz


def table_from_floor_forces(realizations, x, w, width: float, F0: float = 1.0) -> pl.DataFrame:
    """Tidy table from ``(sample, load, x_floor, f_z, x_load)`` tuples, coarse grained
    with the Gaussian floor kernel (:func:`granrs.analysis.gaussian_floor_stress`), in F0/l."""
    x = np.asarray(x, dtype=float)
    w = np.atleast_1d(np.asarray(w, dtype=float))
    frames = []
    for sample, load, xf, fz, x0 in realizations:
        v = np.stack([gaussian_floor_stress(xf, fz, x, wi, width, origin=x0, F0=F0) for wi in w])
        frames.append(
            pl.DataFrame(
                {
                    "sample": np.full(v.size, sample, dtype=np.int64),
                    "load": np.full(v.size, load, dtype=np.int64),
                    "x": np.tile(x, w.size),
                    "w": np.repeat(w, x.size),
                    "sigma_zz": v.ravel(),
                }
            )
        )
    if not frames:
        raise ValueError("realizations is empty")
    return pl.concat(frames)
