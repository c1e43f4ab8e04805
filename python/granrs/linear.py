"""Linear response of a static packing: one sparse solve ``K dq = dQ`` instead of a
dynamic load ramp.

The stiffness ``K = -dQ/dq`` of a sample at rest is the Jacobian of the engine's own
net forces for the free disks' coordinates ``q = (x, z, s)``, ``s = R theta``, and
their generalised forces ``Q = (F_x, F_z, tau / R)`` (fixed disks carry no
coordinate): normal and tangential springs, the tangential history advanced exactly
as the engine advances it, the geometric terms of forces that turn with the contact
normal, periodic images. It is assembled in Rust (``granrs._granrs.StiffnessCore``)
and factorised here with SuperLU (`scipy.sparse.linalg.splu`): once per set of
sliding statuses, then any number of loads.

Without friction ``K`` is the symmetric Hessian of the elastic energy; with friction
it is not symmetric (the tangential spring turns with the normal, and a sliding force
follows the normal force), hence an LU factorisation rather than Cholesky.

Sliding statuses of the contacts on the Coulomb bound (``|k_t xi| >= (1 - limit_tol)
mu F_n``; contacts with ``mu = 0`` always slide):

- ``"stick"``: every spring elastic;
- ``"slide"``: every contact on the bound slides, ``F_t = sigma mu F_n``;
- ``"consistent"`` (default): a contact on the bound slides only when the increment
  drives its spring past the bound; solved from "all stick" and re-solved with the
  statuses the solution asks for until none changes; if changing all wrong statuses
  at once goes round in a circle, only the most wrong one changes per solve from then
  on, and a set of statuses seen again is an error.

Zero modes of the contact network are removed and reported: rattlers (free disks held
by fewer than two contacts, found iteratively) lose all their coordinates, disks none
of whose contacts sticks lose their rotation. A load on a removed coordinate is a
`ValueError`; a factorisation that meets another singularity raises `SingularStiffness`.

Example
-------
>>> import granrs
>>> sample = granrs.prepare_sample(seed=1, n_bulk=200, n_floor=16, progress=False)
>>> r = granrs.linear_response(sample, x=0.5 * sample.width, F0=1.0)
>>> bool(abs(-r.dfz.sum() - 1.0) < 1e-9)
True
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _granrs
from ._util import check_finite, per_item
from .protocol import LoadResponse, floor_fz, top_disk, uniform_forces

__all__ = ["SLIDING", "LinearSolver", "LinearResponse", "SingularStiffness", "linear_response"]

#: The sliding statuses a solver accepts.
SLIDING = ("stick", "slide", "consistent")

#: Relative tolerance for "on the Coulomb bound", ``|k_t xi| >= (1 - LIMIT_TOL) mu F_n``.
#: The linear response is the limit of vanishing loads, in which only a contact exactly
#: on the bound can slide; this allows for the round-off of a spring the engine reset to
#: the bound and for the small motion of a state relaxed to a finite tolerance.
LIMIT_TOL = 1e-6

#: A pivot of the LU factors smaller than this times the largest one counts as zero.
PIVOT_TOL = 1e-13


class SingularStiffness(ValueError):
    """The stiffness is singular beyond the zero modes that were removed (the message
    names how many pivots vanished and what was removed)."""


@dataclass
class LinearResponse(LoadResponse):
    """The linear response to a load: `LoadResponse` with ``sim = None`` (no loaded
    state is simulated) and the increments themselves.

    ``dfz`` is the increment of the vertical contact force on each floor disk (exact,
    not a difference of two states), ``dq`` the displacement ``(dx, dz, ds)`` of every
    disk (zero for fixed disks and removed coordinates), ``contacts`` the force
    increments per contact (``i, j, dfx, dfz`` of the force by j on i, ``dfn, dft``, and
    ``sliding``); ``relax`` holds ``steps = 0``, ``converged``, the status
    ``iterations`` and the ``status_changes`` of each, and the timings.
    """

    dq: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    contacts: dict = field(default_factory=dict)
    floor_df: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def dfz(self) -> np.ndarray:
        return self.floor_df[:, 1]

    @property
    def applied(self) -> np.ndarray:
        return self.force.sum(axis=0)


@dataclass
class _System:
    """One factorised stiffness (one set of sliding statuses)."""

    K: Any
    lu: Any
    dof_disk: np.ndarray
    dof_comp: np.ndarray
    rattlers: np.ndarray
    free_rotations: np.ndarray
    assemble_s: float
    factor_s: float


def _check_sliding(sliding: str) -> str:
    if sliding not in SLIDING:
        raise ValueError(f"sliding = {sliding!r}: expected one of {', '.join(map(repr, SLIDING))}")
    return sliding


class LinearSolver:
    """The stiffness of a static sample, factorised for many loads.

    Parameters
    ----------
    sample : a static `granrs.Simulation` (its velocities are ignored: the state at rest).
    sliding : ``"stick"``, ``"slide"`` or ``"consistent"`` (module doc).
    limit_tol : relative tolerance for a contact on the Coulomb bound (`LIMIT_TOL`).
    max_iterations : at most this many solves per load with ``"consistent"``.

    Notes
    -----
    Loads: `point_load` (top disk at any ``x``), `uniform_load` (90° or 45°, any angle),
    `load` (any forces, and torques, on any disks); `stiffness` gives ``K``.
    """

    def __init__(self, sample, sliding: str = "consistent", *, limit_tol: float = LIMIT_TOL,
                 max_iterations: int = 50):
        self.sliding = _check_sliding(sliding)
        limit_tol = float(limit_tol)
        if not (0.0 <= limit_tol < 1.0):
            raise ValueError(f"limit_tol = {limit_tol!r}: must be in [0, 1)")
        if int(max_iterations) != max_iterations or max_iterations < 1:
            raise ValueError(f"max_iterations = {max_iterations!r}: must be a positive integer")
        self.max_iterations = int(max_iterations)
        self.limit_tol = limit_tol
        self.sample = sample
        t0 = _time.perf_counter()
        self._core = _granrs.StiffnessCore(sample._engine)
        #: The contacts at rest: i, j, nx, nz, dist, fn, ft, mu, ratio (|k_t xi| / (mu F_n)).
        self.contacts = self._core.contacts()
        self.frictional = bool(self._core.frictional)
        self.n_disks = int(self._core.n_disks)
        self.fixed = np.asarray(sample.fixed, dtype=bool)
        self.radius = np.asarray(sample.radius, dtype=float)
        cc = self.contacts
        #: Contacts on the Coulomb bound whose status is a choice (those with mu = 0 always slide).
        self.on_bound = (self.frictional & (cc["mu"] > 0) & (cc["ratio"] >= 1.0 - limit_tol)) if len(cc["i"]) else \
            np.zeros(0, dtype=bool)
        self.x_floor, self.fz_unloaded = floor_fz(sample)
        self._floor = np.flatnonzero(self.fixed)
        self._systems: dict[bytes, _System] = {}
        self.setup_s = _time.perf_counter() - t0

    # --- systems -------------------------------------------------------------------

    def _system(self, mask: np.ndarray) -> _System:
        key = mask.tobytes()
        sys_ = self._systems.get(key)
        if sys_ is not None:
            return sys_
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        t0 = _time.perf_counter()
        rattlers, free_rot = self._core.floppy(mask)
        indptr, indices, data, dof_disk, dof_comp = self._core.assemble(mask, rattlers, free_rot)
        n = len(dof_disk)
        K = sp.csr_array((data, indices, indptr), shape=(n, n))
        t1 = _time.perf_counter()
        removed = f"{len(rattlers)} rattlers and {len(free_rot)} free rotations removed"
        if n == 0:
            raise SingularStiffness(f"no coordinate is held by the contacts ({removed})")
        try:
            lu = splu(K.tocsc(), permc_spec="COLAMD")
        except RuntimeError as e:  # SuperLU: "Factor is exactly singular"
            raise SingularStiffness(f"the stiffness ({n} coordinates, {removed}) is singular: {e}") from None
        u = np.abs(lu.U.diagonal())
        small = int(np.sum(u <= PIVOT_TOL * u.max()))
        if small or not np.all(np.isfinite(u)):
            raise SingularStiffness(
                f"the stiffness ({n} coordinates, {removed}) is singular: {small} of its LU pivots are "
                f"below {PIVOT_TOL:g} of the largest (a zero mode the contact network does not show)")
        sys_ = _System(K=K, lu=lu, dof_disk=dof_disk, dof_comp=dof_comp, rattlers=rattlers,
                       free_rotations=free_rot, assemble_s=t1 - t0, factor_s=_time.perf_counter() - t1)
        self._systems[key] = sys_
        return sys_

    def _mask(self, sliding: str) -> np.ndarray:
        if sliding == "slide":
            return self.on_bound.copy()
        return np.zeros(len(self.on_bound), dtype=bool)

    def stiffness(self, sliding: str | None = None):
        """``K`` as a `scipy.sparse.csr_array` over the coordinates that take part
        (`coordinates`), for ``"stick"`` or ``"slide"`` (default: the solver's status;
        ``"consistent"`` gives the all-stick ``K`` it starts from)."""
        sliding = _check_sliding(self.sliding if sliding is None else sliding)
        return self._system(self._mask(sliding)).K

    def coordinates(self, sliding: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(disk, component)`` of each row and column of `stiffness` (component 0: x,
        1: z, 2: s = R theta)."""
        sliding = _check_sliding(self.sliding if sliding is None else sliding)
        s = self._system(self._mask(sliding))
        return s.dof_disk, s.dof_comp

    def floppy(self, sliding: str | None = None) -> dict:
        """The removed zero modes: ``rattlers`` (disk indices) and ``free_rotations``."""
        sliding = _check_sliding(self.sliding if sliding is None else sliding)
        s = self._system(self._mask(sliding))
        return {"rattlers": s.rattlers, "free_rotations": s.free_rotations}

    # --- loads ---------------------------------------------------------------------

    def _solve_once(self, mask: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, _System, float]:
        s = self._system(mask)
        bad = np.flatnonzero(self.fixed & np.any(Q[:, :2] != 0, axis=1))
        if len(bad):
            raise ValueError(f"a load on fixed disks {bad[:10].tolist()}: only free disks carry coordinates")
        active = np.zeros((self.n_disks, 3), dtype=bool)
        active[s.dof_disk, s.dof_comp] = True
        lost = np.argwhere((Q != 0) & ~active & ~self.fixed[:, None])
        if len(lost):
            names = {0: "x", 1: "z", 2: "torque"}
            where = ", ".join(f"disk {d} ({names[c]})" for d, c in lost[:10])
            raise ValueError(
                f"a load on {len(lost)} floppy coordinates ({where}): nothing resists it "
                f"({len(s.rattlers)} rattlers, {len(s.free_rotations)} free rotations removed)")
        rhs = Q[s.dof_disk, s.dof_comp]
        x = s.lu.solve(rhs)
        # One step of iterative refinement brings the residual to round-off.
        x = x + s.lu.solve(rhs - s.K @ x)
        res = float(np.linalg.norm(s.K @ x - rhs) / max(np.linalg.norm(rhs), np.finfo(float).tiny))
        if not (np.all(np.isfinite(x)) and res < 1e-8):
            raise SingularStiffness(f"the solve left a relative residual {res:.3g}: the stiffness is "
                                    f"numerically singular for this load")
        dq = np.zeros((self.n_disks, 3))
        dq[s.dof_disk, s.dof_comp] = x
        return dq, s, res

    def load(self, ids, fx, fz, torque=None, *, meta: dict | None = None) -> LinearResponse:
        """The linear response to forces ``(fx, fz)`` (and torques ``torque``) on disks
        ``ids`` (scalars or one per id; repeated ids add up)."""
        w0, c0 = _time.perf_counter(), _time.process_time()
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        if np.any((ids < 0) | (ids >= self.n_disks)):
            raise ValueError(f"ids: {ids[(ids < 0) | (ids >= self.n_disks)][:10].tolist()} are not disks "
                             f"(0..{self.n_disks - 1})")
        fx, fz = per_item("fx", fx, ids.shape), per_item("fz", fz, ids.shape)
        tq = np.zeros(ids.shape) if torque is None else per_item("torque", torque, ids.shape)
        if not (np.all(np.isfinite(fx)) and np.all(np.isfinite(fz)) and np.all(np.isfinite(tq))):
            raise ValueError("fx, fz and torque must be finite")
        if not self.frictional and np.any(tq != 0):
            raise ValueError("torque: a frictionless scene has no rotational coordinates")
        Q = np.zeros((self.n_disks, 3))
        np.add.at(Q[:, 0], ids, fx)
        np.add.at(Q[:, 1], ids, fz)
        np.add.at(Q[:, 2], ids, tq / self.radius[ids])
        mask = self._mask(self.sliding)
        changes: list[int] = []
        seen = {mask.tobytes()}
        one_at_a_time = False
        while True:
            dq, s, res = self._solve_once(mask, Q)
            if self.sliding != "consistent" or not self.on_bound.any():
                break
            drive = self._core.slip_drive(dq)
            wrong = (self.on_bound & (drive > 0)) != mask
            if not wrong.any():
                break
            new = mask ^ wrong
            if new.tobytes() in seen and not one_at_a_time:
                # Changing every wrong status at once went round in a circle: change
                # only the most wrong one per solve from here on.
                one_at_a_time = True
            if one_at_a_time:
                worst = np.flatnonzero(wrong)[np.argmax(np.abs(drive[wrong]))]
                new = mask.copy()
                new[worst] = ~new[worst]
            n_changed = int(np.sum(new != mask))
            changes.append(n_changed)
            if new.tobytes() in seen:
                raise RuntimeError(f"sliding statuses cycle after {len(changes)} iterations "
                                   f"({n_changed} contacts change back): no consistent set was found")
            if len(changes) >= self.max_iterations:
                raise RuntimeError(f"sliding statuses still changing after {self.max_iterations} iterations "
                                   f"(last: {n_changed} contacts); raise max_iterations")
            seen.add(new.tobytes())
            mask = new
        df, dfn, dft = self._core.increments(mask, dq)
        c = self.contacts
        i, j = c["i"], c["j"]
        force_on = np.zeros((self.n_disks, 2))
        np.add.at(force_on, i, df)
        np.add.at(force_on, j, -df)
        factor, event = self._linear_range(mask, dfn, dft)
        wall, cpu = _time.perf_counter() - w0, _time.process_time() - c0
        floor_df = force_on[self._floor]
        relax = {
            "steps": 0, "converged": True, "residual": res, "iterations": len(changes) + 1,
            "status_changes": changes, "one_at_a_time": one_at_a_time, "n_sliding": int(mask.sum()), "n_on_bound": int(self.on_bound.sum()),
            "n_rattlers": int(len(s.rattlers)), "n_free_rotations": int(len(s.free_rotations)),
            "assemble_s": s.assemble_s, "factor_s": s.factor_s,
            "linear_range": factor, "first_event": event,
        }
        return LinearResponse(
            sim=None, ids=ids, force=np.stack([fx, fz], axis=1), x_floor=self.x_floor,
            fz_unloaded=self.fz_unloaded, fz_loaded=self.fz_unloaded + floor_df[:, 1], relax=relax,
            ramp_time=0.0, wall_s=wall, cpu_s=cpu,
            meta={"response": "linear", "sliding": self.sliding, **(meta or {})},
            dq=dq, floor_df=floor_df,
            contacts={"i": i, "j": j, "dfx": df[:, 0], "dfz": df[:, 1], "dfn": dfn, "dft": dft, "sliding": mask},
        )

    def _linear_range(self, mask: np.ndarray, dfn: np.ndarray, dft: np.ndarray) -> tuple[float, dict]:
        """The factor by which the load can be scaled before the linear solution makes a
        first contact open (``F_n + s dF_n = 0``) or a sticking one reach the Coulomb
        bound (``|F_t + s dF_t| = mu (F_n + s dF_n)``), and that contact."""
        c = self.contacts
        fn, ft, mu = c["fn"], c["ft"], c["mu"]
        if len(fn) == 0:
            return math.inf, {}
        with np.errstate(divide="ignore", invalid="ignore"):
            s_open = np.where(dfn < 0, -fn / np.where(dfn < 0, dfn, 1.0), np.inf)
            if self.frictional:
                up, down = dft - mu * dfn, dft + mu * dfn
                s_up = np.where(up > 0, (mu * fn - ft) / np.where(up > 0, up, 1.0), np.inf)
                s_down = np.where(down < 0, (-mu * fn - ft) / np.where(down < 0, down, 1.0), np.inf)
                s_slip = np.where(~mask & (mu > 0), np.maximum(np.minimum(s_up, s_down), 0.0), np.inf)
            else:
                s_slip = np.full(len(fn), np.inf)
        k_open, k_slip = int(np.argmin(s_open)), int(np.argmin(s_slip))
        if s_open[k_open] <= s_slip[k_slip]:
            k, what, factor = k_open, "opens", float(s_open[k_open])
        else:
            k, what, factor = k_slip, "reaches the Coulomb bound", float(s_slip[k_slip])
        return factor, {"contact": (int(c["i"][k]), int(c["j"][k])), "event": what}

    def point_load(self, x: float, F0: float = 7.0) -> LinearResponse:
        """Vertical compressive force ``F0`` on the top disk at ``x`` (`granrs.top_disk`)."""
        F0 = check_finite("F0", F0, "force")
        disk = top_disk(self.sample, x)
        return self.load([disk], 0.0, -F0, meta={"kind": "point", "x": float(x), "F0": F0, "disk": disk})

    def uniform_load(self, F0: float = 7.0, angle: float = 90.0, z_min: float | None = None) -> LinearResponse:
        """``F0 / n_t`` on each of the ``n_t`` disks of `granrs.top_layer`, pushing down at
        ``angle`` degrees to the horizontal (as `granrs.uniform_load`)."""
        ids, fx, fz, meta = uniform_forces(self.sample, F0, angle, z_min)
        return self.load(ids, fx, fz, meta=meta)


def linear_response(sample, x: float, F0: float = 7.0, sliding: str = "consistent", **kw) -> LinearResponse:
    """The linear response to a point load ``F0`` on the top disk at ``x`` (mirrors
    `granrs.point_load`; returns a `LoadResponse`, see `LinearResponse`). ``kw`` go to
    `LinearSolver`; for many loads on one sample build the solver once."""
    return LinearSolver(sample, sliding=sliding, **kw).point_load(x, F0)
