"""Coarse graining: contact forces -> stress fields (Eq. 1 of Goldenberg et al. and the floor stress).

Conventions
-----------
- Coordinates ``(x, z)``: ``x`` periodic with the box width, ``z`` up.
- The force of a contact ``(i, j)`` is the force **by j on i**; ``r_ij = r_i - r_j``
  (minimum image).
- Stress is **compressive positive**, in force per length (2-D). ``sigma[..., a, b]``
  has ``a, b`` in ``(x, z)``: ``sigma[..., 1, 1]`` is ``sigma_zz``.
- ``w`` is the paper's width, not a standard deviation: the Gaussian is
  ``exp(-R^2/w^2) / (pi w^2)`` (per-axis standard deviation ``w/sqrt(2)``), the
  Heaviside disk has radius ``w``, the floor's box has length ``L = w``.
- The Gaussian is cut off at ``cutoff * w`` (default 4.5, where the untruncated
  kernel has ``exp(-4.5**2) = 1.6e-9`` of its mass) and renormalised to unit mass,
  and its line integrals are the exact integrals of that truncated kernel. So the
  virial ``int sigma d^2r = 1/2 sum f_ij (x) r_ij``, the floor integral
  ``int sigma_zz dx = -sum f_iz`` and the pointwise momentum balance hold to
  round-off.

Fixed particles (``boundary``)
------------------------------
``"contact"`` (default): a fixed disk is a boundary. Its contact with a free disk
enters as the bond from the free disk's centre to the contact point (middle of the
overlap), carrying the force on the free disk; no stress is put inside the floor.
Then ``div sigma = -sum_free F_contact_i phi(r - r_i) + sum_b f_b phi(r - c_b)`` with
``f_b`` the force of the boundary on the free disk, applied at its contact point
``c_b``. ``"center"``: fixed disks are ordinary particles (bond between centres);
then ``div sigma = -sum_all F_contact_i phi(r - r_i)`` and ``int sigma`` is the full
virial. External loads and gravity act at centres: they enter only the balance,
never the contact stress.

Threads: ``threads=None`` uses rayon's global pool (``RAYON_NUM_THREADS``, default
all cores); an integer runs the call on a pool of that size. Results are
bit-identical for any thread count.

Examples
--------
>>> import numpy as np, granrs
>>> # two floor forces of -1 (pressing down) in a periodic box of width 10
>>> s = granrs.floor_stress_from_forces([2.0, 7.0], [-1.0, -1.0], 10.0, np.linspace(0, 10, 5), 1.0)
>>> s.shape
(5,)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import _granrs

__all__ = [
    "KERNELS",
    "contact_segments",
    "density",
    "density_from_arrays",
    "floor_forces",
    "floor_stress",
    "floor_stress_derivatives",
    "floor_stress_from_forces",
    "kinetic_stress",
    "kinetic_stress_from_arrays",
    "stress",
    "stress_from_contacts",
    "stress_grid",
]

KERNELS = ("gaussian", "heaviside")
_BOUNDARIES = ("contact", "center", "centre")


def _kernel(kernel: str) -> str:
    if not isinstance(kernel, str) or kernel not in KERNELS:
        raise ValueError(f"kernel = {kernel!r}: expected one of {', '.join(map(repr, KERNELS))}")
    return kernel


def _boundary(boundary: str) -> str:
    if boundary not in _BOUNDARIES:
        raise ValueError(f"boundary = {boundary!r}: expected 'contact' (bond to the contact point) or 'center'")
    return boundary


def _widths(w: Any) -> tuple[np.ndarray, bool]:
    """The widths as a 1-D float array, and whether the caller gave a scalar."""
    try:
        a = np.asarray(w, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"w = {w!r}: expected a number or a 1-D array of numbers > 0") from None
    if a.ndim > 1:
        raise ValueError(f"w: expected a scalar or a 1-D array, got shape {a.shape}")
    bad = ~(np.isfinite(a) & (a > 0))
    if np.any(bad):
        raise ValueError(f"w = {float(np.atleast_1d(a)[np.atleast_1d(bad)][0])!r}: the coarse-graining width must be a finite number > 0")
    return np.ascontiguousarray(np.atleast_1d(a)), a.ndim == 0


def _cutoff(cutoff: float | None) -> float | None:
    if cutoff is None:
        return None
    c = float(cutoff)
    if not math.isfinite(c):
        raise ValueError(f"cutoff = {cutoff!r}: must be a finite number in [1, 25] (units of w)")
    return c


def _points(points: Any) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points: expected an array of shape (P, 2) (columns x, z), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points: all coordinates must be finite")
    return np.ascontiguousarray(p)


def _line(x: Any, name: str = "x") -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim > 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {a.shape}")
    return np.ascontiguousarray(np.atleast_1d(a))


def _vec2(a: Any, name: str, n: int | None = None) -> np.ndarray:
    v = np.asarray(a, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or (n is not None and v.shape[0] != n):
        want = f"({n}, 2)" if n is not None else "(N, 2)"
        raise ValueError(f"{name}: expected shape {want}, got {v.shape}")
    return np.ascontiguousarray(v)


def _contacts_of(sim) -> dict[str, np.ndarray]:
    c = sim.contact_arrays()
    return {
        "i": np.ascontiguousarray(c["i"], dtype=np.int64),
        "j": np.ascontiguousarray(c["j"], dtype=np.int64),
        "force": np.ascontiguousarray(np.column_stack([c["fx"], c["fz"]]), dtype=np.float64),
    }


# --- floor -------------------------------------------------------------------------------
def floor_forces(sim) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``x`` (n_fixed,) and total contact forces (n_fixed, 2) on the fixed disks.

    The force is that exerted **on** the floor disk by the pile (``f_z < 0`` under a
    pile resting on it).
    """
    c = _contacts_of(sim)
    n = sim.n_disks
    f = np.zeros((n, 2))
    np.add.at(f, c["i"], c["force"])
    np.add.at(f, c["j"], -c["force"])
    fixed = np.asarray(sim.fixed, dtype=bool)
    return np.asarray(sim.positions)[fixed, 0].copy(), f[fixed]


def floor_stress_from_forces(
    x_floor, fz, width: float, x, w, kernel: str = "gaussian", *,
    cutoff: float | None = None, derivative: int = 0, threads: int | None = None,
) -> np.ndarray:
    """Floor stress ``sigma_zz(x) = -sum_i fz_i K(x - x_i)`` from raw floor forces.

    ``x_floor``: positions of the floor particles; ``fz``: vertical force acting on
    each (negative when pressed down). Summed over periodic images of period
    ``width``. ``K`` is the Gaussian ``exp(-x^2/w^2) / (sqrt(pi) w)`` or, for
    ``kernel="heaviside"``, the box ``H(L/2 - |x|) / L`` with ``L = w``.
    ``derivative`` = 1 or 2 gives the exact x-derivatives ``-sum fz_i K^(n)(x - x_i)``
    (Gaussian only: the box's are Dirac deltas).

    Returns shape ``(len(x),)`` for a scalar ``w`` and ``(len(w), len(x))`` for an
    array. Cost ``O(len(w) len(x) n_in_support)``.
    """
    kernel = _kernel(kernel)
    ws, scalar = _widths(w)
    d = int(derivative)
    if d not in (0, 1, 2):
        raise ValueError(f"derivative = {derivative!r}: expected 0, 1 or 2")
    xf = _line(x_floor, "x_floor")
    f = _line(fz, "fz")
    out = _granrs.cg_floor_stress(xf, f, float(width), _line(x), ws, kernel, _cutoff(cutoff), d, threads)
    return out[0] if scalar else out


def floor_stress(
    sim, x, w, kernel: str = "gaussian", *,
    cutoff: float | None = None, derivative: int = 0, threads: int | None = None,
) -> np.ndarray:
    """Vertical normal stress on the floor (the fixed disks) at positions ``x``.

    Gaussian ``exp(-x^2/w^2) / (sqrt(pi) w)`` or ``kernel="heaviside"`` (box of
    length ``L = w``), periodic in x, compressive positive: a pile resting on the
    floor gives ``sigma_zz > 0`` and ``int_0^width sigma_zz dx`` = the total downward
    force on the floor. ``w``: scalar -> shape ``(len(x),)``; 1-D array -> shape
    ``(len(w), len(x))``. ``derivative=1, 2``: exact x-derivatives (Gaussian).

    Examples
    --------
    >>> import numpy as np, granrs
    >>> scene = granrs.Scene(width=4.0, gravity=1.0)
    >>> _ = scene.add_disks([1.0, 3.0], [0.0, 0.0], 1.0, fixed=True)
    >>> _ = scene.add_disks([2.0], [1.70], 0.75)
    >>> sim = granrs.Simulation(scene)
    >>> s = granrs.floor_stress(sim, np.linspace(0.0, 4.0, 400, endpoint=False), 0.5)
    >>> bool(abs(s.mean() * 4.0 - (-granrs.floor_forces(sim)[1][:, 1].sum())) < 1e-9)
    True
    """
    xf, f = floor_forces(sim)
    return floor_stress_from_forces(xf, f[:, 1], sim.width, x, w, kernel, cutoff=cutoff,
                                    derivative=derivative, threads=threads)


def floor_stress_derivatives(
    sim, x, w, *, cutoff: float | None = None, threads: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(sigma_zz, d sigma_zz/dx, d^2 sigma_zz/dx^2)`` of the Gaussian floor profile, each
    shaped as `floor_stress` returns; exact derivatives of the kernel, not finite differences."""
    return tuple(  # type: ignore[return-value]
        floor_stress(sim, x, w, "gaussian", cutoff=cutoff, derivative=d, threads=threads) for d in (0, 1, 2)
    )


# --- 2-D fields ------------------------------------------------------------------------------
def _stress_raw(width, positions, radius, fixed, i, j, force, points, w, kernel, cutoff, boundary, threads,
                cull=True):
    kernel = _kernel(kernel)
    boundary = _boundary(boundary)
    ws, scalar = _widths(w)
    pts = _points(points)
    out = [
        _granrs.cg_stress(float(width), positions, radius, fixed, i, j, force, pts, float(wk), kernel,
                          _cutoff(cutoff), boundary, threads, bool(cull))
        for wk in ws
    ]
    return out[0] if scalar else np.stack(out)


def _disk_arrays(positions, radius, fixed, n_hint=None):
    pos = _vec2(positions, "positions")
    n = pos.shape[0]
    r = np.zeros(n) if radius is None else np.asarray(radius, dtype=np.float64)
    fx = np.zeros(n, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool)
    r = np.ascontiguousarray(np.broadcast_to(r, (n,)))
    fx = np.ascontiguousarray(np.broadcast_to(fx, (n,)))
    return pos, r, fx


def stress_from_contacts(
    positions, i, j, force, width: float, points, w, kernel: str = "gaussian", *,
    radius=None, fixed=None, cutoff: float | None = None, boundary: str = "contact",
    threads: int | None = None, cull: bool = True,
) -> np.ndarray:
    """Eq. (1) contact stress from raw arrays (e.g. a LAMMPS dump).

    ``positions`` (N, 2) centres; ``i``, ``j`` (M,) contact indices; ``force`` (M, 2)
    the force **by j on i**; ``radius`` (N,) and ``fixed`` (N,) bool are needed only
    for ``boundary="contact"`` with fixed disks. ``points`` (P, 2). Returns
    ``(P, 2, 2)`` (scalar ``w``) or ``(len(w), P, 2, 2)``.
    """
    if radius is None and fixed is not None and np.any(fixed) and _boundary(boundary) == "contact":
        raise ValueError("boundary='contact' with fixed disks needs their radii (radius=...) to place the contact points")
    pos, r, fx = _disk_arrays(positions, radius, fixed)
    ii = np.ascontiguousarray(np.asarray(i, dtype=np.int64).ravel())
    jj = np.ascontiguousarray(np.asarray(j, dtype=np.int64).ravel())
    f = _vec2(force, "force", len(ii))
    return _stress_raw(width, pos, r, fx, ii, jj, f, points, w, kernel, cutoff, boundary, threads, cull)


def stress(
    sim, points, w, kernel: str = "gaussian", *,
    cutoff: float | None = None, boundary: str = "contact", threads: int | None = None, cull: bool = True,
) -> np.ndarray:
    """Eq. (1) contact stress of a `granrs.Simulation` at ``points`` ((P, 2): x, z).

    ``sigma_ab(r) = 1/2 sum_{i != j} f_ij,a r_ij,b int_0^1 ds phi(r - r_i + s r_ij)``,
    compressive positive, with the closed-form line integrals. Returns ``(P, 2, 2)``
    ``sigma[p, a, b]``, ``a, b`` in ``(x, z)``; for an array ``w``, ``(len(w), P, 2, 2)``.
    ``kernel``: ``"gaussian"`` | ``"heaviside"``. See the module doc for ``boundary``.
    Each point visits only the contacts within the kernel's support (binned);
    ``cull=False`` visits every contact instead (the same field up to round-off in
    the order of the sums; for checking and measuring the binning).

    Examples
    --------
    >>> import numpy as np, granrs
    >>> scene = granrs.Scene(width=10.0, gravity=0.0, mu=0.0)
    >>> _ = scene.add_disks([4.0, 5.9], [0.0, 0.0], 1.0)
    >>> sim = granrs.Simulation(scene)
    >>> s = granrs.stress(sim, [[4.95, 0.0]], 1.0)
    >>> bool(s[0, 0, 0] > 0 and abs(s[0, 1, 1]) < 1e-12)   # pushed apart along x: compressive sigma_xx
    True
    """
    c = _contacts_of(sim)
    pos, r, fx = _disk_arrays(sim.positions, sim.radius, sim.fixed)
    return _stress_raw(sim.width, pos, r, fx, c["i"], c["j"], c["force"], points, w, kernel, cutoff,
                       boundary, threads, cull)


def stress_grid(sim, x, z, w, kernel: str = "gaussian", **kw) -> np.ndarray:
    """Eq. (1) on the grid ``x`` (nx,) by ``z`` (nz,): shape ``(nz, nx, 2, 2)`` (scalar ``w``)."""
    xs, zs = _line(x, "x"), _line(z, "z")
    X, Z = np.meshgrid(xs, zs)
    s = stress(sim, np.column_stack([X.ravel(), Z.ravel()]), w, kernel, **kw)
    return s.reshape(s.shape[:-3] + (len(zs), len(xs), 2, 2))


def contact_segments(sim=None, *, boundary: str = "contact", positions=None, radius=None, fixed=None,
                     i=None, j=None, force=None, width=None) -> dict[str, np.ndarray]:
    """The bonds of Eq. (1) as arrays ``a``, ``b``, ``force`` (S, 2): the stress is
    ``sum_s force_s (x) (a_s - b_s) psi_s``, and its divergence is ``-force_s`` smeared at
    ``a_s`` plus ``+force_s`` at ``b_s``. From a simulation or from raw arrays."""
    if sim is not None:
        c = _contacts_of(sim)
        positions, radius, fixed, width = sim.positions, sim.radius, sim.fixed, sim.width
        i, j, force = c["i"], c["j"], c["force"]
    pos, r, fx = _disk_arrays(positions, radius, fixed)
    ii = np.ascontiguousarray(np.asarray(i, dtype=np.int64).ravel())
    jj = np.ascontiguousarray(np.asarray(j, dtype=np.int64).ravel())
    a, b, f = _granrs.cg_segments(float(width), pos, r, fx, ii, jj, _vec2(force, "force", len(ii)),
                                  _boundary(boundary))
    return {"a": a, "b": b, "force": f}


def density_from_arrays(positions, values, width: float, points, w, kernel: str = "gaussian", *,
                        cutoff: float | None = None, threads: int | None = None) -> np.ndarray:
    """CG density ``sum_i values_i phi(r - r_i)`` (periodic in x) at ``points``.

    ``values``: (N,) or (N, k) per-particle quantities (mass -> density, momentum ->
    momentum density, forces -> force density). Returns (P,) or (P, k);
    with an array ``w``, a leading ``len(w)`` axis.
    """
    kernel = _kernel(kernel)
    ws, scalar = _widths(w)
    pos = _vec2(positions, "positions")
    v = np.asarray(values, dtype=np.float64)
    flat = v.ndim == 1
    v2 = np.ascontiguousarray(v.reshape(len(v), -1) if v.ndim else v.reshape(1, 1))
    if v2.shape[0] != pos.shape[0]:
        raise ValueError(f"values: expected {pos.shape[0]} rows (one per position), got shape {v.shape}")
    pts = _points(points)
    out = [
        _granrs.cg_density(float(width), pos, v2, pts, float(wk), kernel, _cutoff(cutoff), threads)
        for wk in ws
    ]
    out = [o[:, 0] if flat else o for o in out]
    return out[0] if scalar else np.stack(out)


def density(sim, points, w, values=None, kernel: str = "gaussian", **kw) -> np.ndarray:
    """CG density of ``values`` (default: the masses of the free disks) of a simulation."""
    if values is None:
        values = np.where(np.asarray(sim.fixed), 0.0, np.asarray(sim.mass))
    return density_from_arrays(sim.positions, values, sim.width, points, w, kernel, **kw)


def kinetic_stress_from_arrays(positions, velocities, mass, width: float, points, w,
                               kernel: str = "gaussian", *, cutoff: float | None = None,
                               threads: int | None = None) -> np.ndarray:
    """Kinetic stress ``sum_i m_i v'_i (x) v'_i phi(r - r_i)``, ``v' = v - V(r)`` with
    ``V = p / rho`` the CG velocity; positive (a pressure) in the compressive-positive
    convention of Eq. (1). Returns (P, 2, 2) (or ``(len(w), P, 2, 2)``)."""
    kernel = _kernel(kernel)
    ws, scalar = _widths(w)
    pos = _vec2(positions, "positions")
    vel = _vec2(velocities, "velocities", pos.shape[0])
    m = np.ascontiguousarray(np.broadcast_to(np.asarray(mass, dtype=np.float64), (pos.shape[0],)))
    pts = _points(points)
    out = [
        _granrs.cg_kinetic_stress(float(width), pos, vel, m, pts, float(wk), kernel, _cutoff(cutoff), threads)
        for wk in ws
    ]
    return out[0] if scalar else np.stack(out)


def kinetic_stress(sim, points, w, kernel: str = "gaussian", **kw) -> np.ndarray:
    """Kinetic stress of the free disks of a simulation (see `kinetic_stress_from_arrays`)."""
    free = ~np.asarray(sim.fixed, dtype=bool)
    return kinetic_stress_from_arrays(np.asarray(sim.positions)[free], np.asarray(sim.velocities)[free],
                                      np.asarray(sim.mass)[free], sim.width, points, w, kernel, **kw)
