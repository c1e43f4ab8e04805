"""The quasi-static response to a finite load: the limit of an infinitely slow ramp,
followed as a path of linear solves from one contact event to the next.

The load grows as ``lam * F`` with ``lam`` from 0 to 1. Between two events the
statuses of the contacts (sticking, sliding in the direction of its force, open) do
not change and the response is linear: the rate ``v = dq/dlam`` solves ``K v = F``
with the tangent stiffness ``K`` of `granrs.linear` for those statuses. From a static
state at ``lam`` the path takes the smallest step ``dlam`` at which, to first order,

- a sticking contact reaches the Coulomb bound (``stick->slide``),
- a contact's normal force reaches zero (``open``),
- a gap between two disks closes (``close``),

applies it, and corrects the state back to equilibrium with the engine's own force
law (a Newton iteration, below). At the new state the statuses of the contacts on the
bound are made consistent with the next rate (``slide->stick`` where a sliding
contact's spring would now move back inside the bound; ``stick->slide`` where a
contact on the bound is driven past it): the complementarity of the contacts on the
bound, solved by re-solving with the statuses the solution asks for, as
``LinearSolver(sliding="consistent")`` does. Each change is an entry of the event
log (``lam``, ``kind``, contact ``i, j``). When the iteration meets a set of statuses
it has seen, or a trial of the other status for the contacts that changed finds a
second consistent set, the event is flagged ``non_unique``.

The state
---------
The path keeps what the engine keeps: positions and, per contact, the tangential
history ``xi``. A step from a static state A with displacement ``dq = (dx, dz, ds)``
advances each spring as the engine's step does over a slow motion, ``xi <- xi_A +
t . (dr_i - dr_j) - (ds_i + ds_j)`` (the tangent ``t`` at the step's midpoint, the
continuous integral to second order; a contact that forms in the step starts at
``xi = 0``), and the engine's contact law (``pair_law`` through
`granrs._granrs.StiffnessCore.at`) computes the forces from it, clamping a spring
beyond the bound onto it as a DEM step would. Rotations enter only through ``xi``.

The Newton correction solves ``Q(q) + lam F + W = 0`` (contact forces, load,
weight) for ``dq`` with this law, using the tangent of the current statuses: each
state between events is static to ``tol_event`` (default: the engine's own
tolerance, the sample's ``tol_force``, 1e-4 <m>g for the protocol's samples), the
start and the end to ``tol_force`` (default 1e-8 <m>g). ``correct=False`` takes the linear predictor alone (the drift of the
uncorrected path is then ``relax["residual_end"]``).

Cost
----
A factorisation of a paper sample costs about 35 ms (a solve 1.2 ms); an event
changes one contact, so the path factorises ``K`` once and updates it by Woodbury's
formula: a contact whose status or existence differs from the factorised one adds
its block's difference (its block at the current state less the factorised one), of
rank up to 3 (1 for a status change at an unchanged geometry; see
`STATUS_AT_GEOMETRY`), at one LU solve per rank. The factorisation is renewed (at the
current geometry and statuses) when the update's rank passes ``max_rank``, a solve is
inaccurate or a Newton step converges slowly.

Instabilities
-------------
Where the tangent stiffness stops being invertible with the zero modes the network
shows removed (`granrs.linear.SingularStiffness`), where the Newton correction does
not converge, or where a removed coordinate (a rattler, a freely turning disk) keeps
an unbalanced force above the engine's tolerance, the quasi-static path has reached
a mechanism. It hands over to the DEM (`granrs._handover`): FIRE at the target load,
at least `HANDOVER_STEP` further (doubled for each hand-over in a row), from where the
path got to (the failed correction's iterate of least residual, or the last static
state moved by the linear predictor of the push), relaxed to the sample's tolerance
and corrected by Newton; where FIRE on the whole has not settled in `LOCAL_AFTER`
steps, the disks around the unbalanced ones relax alone first, the rest held, and
the whole is corrected by Newton (FIRE on the whole where that fails, or where the
region rearranged rather than crept). The log's `hand-over` entry has the reason, the
DEM's steps and the region's; the path resumes from there.

Example
-------
>>> import granrs
>>> sample = granrs.prepare_sample(seed=1, n_bulk=200, n_floor=16, progress=False)
>>> r = granrs.quasistatic_response(sample, x=0.5 * sample.width, F0=1.0, progress=False)
>>> bool(abs(-r.dfz.sum() - 1.0) < 1e-6)
True
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from . import _granrs
from ._handover import HANDOVER_FIRE_DT_MAX, HANDOVER_LOCAL, HANDOVER_SLEEP, HANDOVER_START, HANDOVER_STEP  # noqa: F401
from ._handover import LOCAL_AFTER, LOCAL_FRACTION, LOCAL_MAX_MOVE, LOCAL_RADIUS, LOCAL_SHELL  # noqa: F401
from ._handover import HandOvers, _Unstable, _wrap
from ._util import check_count, check_finite, check_positive, per_item, progress_bar
from ._tangent import Tangent
from ._tangent import member as _member
from .linear import SingularStiffness
from .protocol import LoadResponse, floor_fz, top_disk, uniform_forces
from .simulation import Simulation

__all__ = ["EVENT_KINDS", "QuasiStaticResponse", "quasistatic_load", "quasistatic_response",
           "quasistatic_uniform_load"]

#: The kinds of entries of the event log.
EVENT_KINDS = ("stick->slide", "slide->stick", "open", "close", "hand-over")

#: A step goes this fraction past the predicted event, so that the contact is on the
#: far side of it (beyond the bound, separated, touching) when the law is evaluated.
OVERSHOOT = 1e-6


#: A spring within this relative distance of the Coulomb bound counts as on it.
BOUND_TOL = 1e-9

#: An event predicted again, within this step in lam, right after a step aimed at it.
STUCK_STEP = 1e-6

#: SuperLU's options for the factorisation of the tangent stiffness, which is
#: structurally symmetric: a minimum-degree ordering of its pattern, applied to rows
#: and columns alike, and diagonal pivots unless one is under a tenth of its column's
#: largest entry. On a paper sample this halves the factors' fill against a COLAMD
#: column ordering with partial pivoting (0.48 against 0.95 million entries).
SPLU_OPTIONS = {"permc_spec": "MMD_AT_PLUS_A", "diag_pivot_thresh": 0.1, "options": {"SymmetricMode": True}}

#: A contact whose status returns to one it had since the last factorisation takes
#: back the Woodbury columns of that status instead of a new LU solve.
REUSE_COLUMNS = True

#: True: a contact of the factorisation whose status changed adds the difference of
#: its two statuses' blocks at the current geometry (rank 1: the tangential force's
#: row; its geometry stays the factorisation's, as every unchanged contact's). False
#: (the default): its block at the current geometry less the factorised one (rank 3
#: once the geometry has moved). On 33 loads of paper samples the rank-1 update took
#: a third fewer LU solves but more Newton iterations, the same CPU within 2%, and
#: moved responses without a hand-over by up to 4e-4.
STATUS_AT_GEOMETRY = False

#: True: a force evaluation near the last refresh of the near pairs takes the pairs
#: in contact there and the near pairs as its candidates (every pair within the skin
#: of touching), and the law skips the grid's search of the whole packing; the same
#: contacts, so the same path to the bit. False: the grid's search at every one.
NEAR_CANDIDATES = True

#: Constants that change how the path is computed, not the path: left out of the
#: ensemble's cache keys.
_SAME_PATH = ("NEAR_CANDIDATES",)

#: A Newton iteration that reduces the residual by less than this factor refactorises
#: the tangent at the current state (once per correction).
NEWTON_RATE = 0.3


@dataclass
class QuasiStaticResponse(LoadResponse):
    """The quasi-static response: `LoadResponse` with ``sim`` the static state at
    ``lam = 1`` (a `Simulation` with the load applied, at rest), and the ``events``
    log: a list of dicts ``lam, kind, i, j`` (``kind`` in `EVENT_KINDS`; ``i, j`` are
    -1 for a hand-over) with ``non_unique`` where the statuses at that event are not
    the only consistent ones. ``relax`` holds the counts (``steps`` the path's
    steps, ``events``, ``solves``, ``factorisations``, ``force_evaluations``, of
    which ``listed_evaluations`` took the near pairs as candidates, ``hand_overs``),
    the residual at the end and the timings."""

    events: list = field(default_factory=list)


class _Path(HandOvers):
    """The quasi-static path of one load on one sample (see the module doc; its
    hand-overs to the DEM in `granrs._handover`)."""

    def __init__(self, sample: Simulation, ids, fx, fz, *, tol_force: float, tol_event: float | None,
                 min_step: float,
                 max_step: float,
                 max_rank: int, correct: bool,
                 max_newton: int, skin: float | None, dem_tol_force: float | None, max_events: int,
                 max_hand_overs: int, dem_sleep: bool | dict | None, dem_fire_dt_max: float,
                 progress: bool | None):
        self.sample = sample
        self.engine = sample._engine
        self.n = sample.n_disks
        self.fixed = np.asarray(sample.fixed, dtype=bool)
        self.free = ~self.fixed
        self.radius = np.asarray(sample.radius, dtype=float)
        self.width = float(sample.width)
        p = sample.params
        self.kt = float(p["kt"])
        g = float(sample.gravity)
        mass = np.asarray(sample.mass, dtype=float)
        self.unit_force = float(mass[self.free].mean()) * (abs(g) if g else 1.0)
        self.weight = np.zeros((self.n, 3))
        self.weight[self.free, 1] = -mass[self.free] * g
        self.ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        if np.any((self.ids < 0) | (self.ids >= self.n)):
            raise ValueError(f"ids: {self.ids[(self.ids < 0) | (self.ids >= self.n)][:10].tolist()} are not disks "
                             f"(0..{self.n - 1})")
        if np.any(self.fixed[self.ids]):
            raise ValueError(f"ids: disks {self.ids[self.fixed[self.ids]][:10].tolist()} are fixed; a load goes on "
                             f"free disks")
        self.fx, self.fz = per_item("fx", fx, self.ids.shape), per_item("fz", fz, self.ids.shape)
        if not (np.all(np.isfinite(self.fx)) and np.all(np.isfinite(self.fz))):
            raise ValueError("fx and fz must be finite")
        self.load = np.zeros((self.n, 3))
        np.add.at(self.load[:, 0], self.ids, self.fx)
        np.add.at(self.load[:, 1], self.ids, self.fz)
        tol_force = check_positive("tol_force", tol_force)
        # The forces' round-off: k_n times the spacing of doubles at the scene's size,
        # for a few contacts per disk; a tolerance below it cannot be reached.
        size = float(np.abs(np.asarray(sample.positions)).max()) + float(self.radius.max())
        self.roundoff = 8.0 * float(p["kn"]) * np.finfo(float).eps * size
        self.tol = max(tol_force * self.unit_force, self.roundoff)
        #: The engine's own tolerance (<m>g): the one the sample was prepared to.
        sample_tol = float(sample.metadata.get("sample", {}).get("tol_force", 1e-4))
        tol_event = sample_tol if tol_event is None else float(tol_event)
        if not (math.isfinite(tol_event) and tol_event > 0):
            raise ValueError(f"tol_event = {tol_event!r}: must be a finite number > 0 (or None: the sample's tol_force)")
        self.tol_event = max(tol_event * self.unit_force, self.tol)
        min_step = float(min_step)
        if not (math.isfinite(min_step) and 0 <= min_step <= 1):
            raise ValueError(f"min_step = {min_step!r}: must be in [0, 1]")
        self.min_step = min_step
        max_step = float(max_step)
        if not (math.isfinite(max_step) and min_step <= max_step <= 1 and max_step > 0):
            raise ValueError(f"max_step = {max_step!r}: must be in (0, 1] and at least min_step = {min_step!r}")
        self.max_step = max_step
        self.max_rank = check_count("max_rank", max_rank, 1)
        self.correct = bool(correct)
        self.max_newton = check_count("max_newton", max_newton, 1)
        self.dem_tol = sample_tol if dem_tol_force is None else check_positive("dem_tol_force", dem_tol_force)
        self.engine_tol = sample_tol * self.unit_force
        d = float(sample.mean_diameter)
        self.skin = 0.05 * d if skin is None else check_positive("skin", skin)
        #: A Newton step that moves a disk further than this is a mechanism's.
        self.max_move = 0.05 * float(self.radius[self.free].min())
        self.max_events = check_count("max_events", max_events, 1)
        self.max_hand_overs = check_count("max_hand_overs", max_hand_overs, 0)
        if dem_sleep is True:
            dem_sleep = dict(HANDOVER_SLEEP)
        elif dem_sleep is None or dem_sleep is False:
            dem_sleep = None
        elif not isinstance(dem_sleep, dict):
            raise TypeError(f"dem_sleep = {dem_sleep!r}: expected True, False, None or a dict of `Simulation.relax`'s "
                            f"sleep options")
        self.dem_sleep = dem_sleep
        self.dem_fire_dt_max = check_positive("dem_fire_dt_max", dem_fire_dt_max)
        #: The lam from which the DEM alone takes the load on (None: the path reached 1).
        self.dem_from: float | None = None
        #: The hand-overs' DEM work: FIRE steps, awake disk-steps, the regions' steps;
        #: and the pushes since the last quasi-static step (`_push`).
        self.dem_steps = self.dem_awake = self.dem_local = self.pushes = 0
        #: The force evaluations' candidate pairs (i, j) near `near_pos` (`_near`).
        self.candidates: tuple[np.ndarray, np.ndarray] | None = None
        self.progress = progress
        self.frictional = bool(_granrs.StiffnessCore(self.engine).frictional)
        self.events: list[dict] = []
        self.counts = {"steps": 0, "solves": 0, "factorisations": 0, "force_evaluations": 0, "hand_overs": 0,
                       "newton_iterations": 0, "consistency_iterations": 0, "non_unique": 0,
                       "reused_columns": 0, "listed_evaluations": 0}

    # --- the engine's law -------------------------------------------------------------
    def _core(self, pos: np.ndarray, hist: tuple[np.ndarray, np.ndarray, np.ndarray]):
        self.counts["force_evaluations"] += 1
        cand = self.candidates
        if cand is not None and NEAR_CANDIDATES:
            # Every pair within the skin at near_pos: while no disk has moved half the
            # skin from there, no other pair can touch (the same contacts as the grid's).
            d = pos - self.near_pos
            if float(np.einsum("ij,ij->i", d, d).max(initial=0.0)) < (0.45 * self.skin) ** 2:
                self.counts["listed_evaluations"] += 1
                return _granrs.StiffnessCore.at(self.engine, _wrap(pos, self.width), *hist, *cand)
        return _granrs.StiffnessCore.at(self.engine, _wrap(pos, self.width), *hist)

    def _residual(self, core, lam: float) -> np.ndarray:
        """Net generalised force (N, 3) on the free disks (0 on fixed ones)."""
        Q = core.contact_forces() + self.weight + lam * self.load
        Q[self.fixed] = 0.0
        if not self.frictional:
            Q[:, 2] = 0.0
        return Q

    @staticmethod
    def _history(core) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = core.contacts()
        return c["i"], c["j"], c["xi"]

    def _trial(self, A: dict, dq: np.ndarray, ref: dict | None = None):
        """The law at A's positions moved by ``dq`` (N, 3), each spring of A advanced
        over the move (module doc). A contact that is not A's starts at xi = 0 where
        it is first seen (``ref``: pair key -> the move ``(u, w)`` at which it was) and
        advances from there, so that its spring is a smooth function of ``dq``."""
        c = A["contacts"]
        i, j, xi0 = c["i"], c["j"], c["xi"]
        r0 = np.stack([c["nx"], c["nz"]], axis=1) * c["dist"][:, None]
        u_ref = np.zeros((len(i), 2))
        w_ref = np.zeros(len(i))
        if ref:
            keys = np.fromiter(ref, dtype=np.int64, count=len(ref))
            ni, nj = keys // self.n, keys % self.n
            vals = np.array([ref[int(k)] for k in keys])
            i, j = np.concatenate([i, ni]), np.concatenate([j, nj])
            xi0 = np.concatenate([xi0, np.zeros(len(keys))])
            d_new = self._delta(A["pos"], ni, nj)
            r0 = np.concatenate([r0, d_new], axis=0)
            u_ref = np.concatenate([u_ref, vals[:, :2]], axis=0)
            w_ref = np.concatenate([w_ref, vals[:, 2]])
        u = dq[i, :2] - dq[j, :2]
        w = dq[i, 2] + dq[j, 2]
        mid = r0 + 0.5 * (u + u_ref)
        mid /= np.linalg.norm(mid, axis=1)[:, None]
        t = np.stack([-mid[:, 1], mid[:, 0]], axis=1)
        xi = xi0 + np.einsum("ij,ij->i", t, u - u_ref) - (w - w_ref)
        core = self._core(A["pos"] + dq[:, :2], (i, j, xi))
        ck = core.contacts()
        if ref is not None:
            # Contacts first seen here start from this move.
            key = ck["i"] * self.n + ck["j"]
            new = key[~_member(key, np.sort(A["key"]))]
            for k in new:
                k = int(k)
                if k not in ref:
                    a, b = divmod(k, self.n)
                    ref[k] = (dq[a, 0] - dq[b, 0], dq[a, 1] - dq[b, 1], dq[a, 2] + dq[b, 2])
        return core, ck

    def _state(self, core, pos: np.ndarray, lam: float, contacts: dict | None = None) -> dict:
        c = core.contacts() if contacts is None else contacts
        return {"core": core, "contacts": c, "pos": pos, "lam": lam, "key": c["i"] * self.n + c["j"],
                "Q": self._residual(core, lam)}

    def _max_residual(self, Q: np.ndarray, removed: np.ndarray | None = None) -> tuple[float, float]:
        """Largest residual on the coordinates that take part, and on removed ones."""
        a = np.abs(Q[self.free])
        if removed is None:
            return float(a.max(initial=0.0)), 0.0
        rm = removed[self.free]
        return float(np.where(rm, 0.0, a).max(initial=0.0)), float(np.where(rm, a, 0.0).max(initial=0.0))

    # --- the tangent ------------------------------------------------------------------
    def _count_tangent(self) -> None:
        """Adds the current tangent's LU solves and reused columns to the counts (once,
        when it is replaced or the path ends)."""
        if getattr(self, "tangent", None) is not None:
            self.counts["solves"] += self.tangent.solves
            self.counts["reused_columns"] += self.tangent.reused

    def _factorise(self, S: dict, mask: np.ndarray) -> None:
        self.counts["factorisations"] += 1
        self._count_tangent()
        self.tangent = Tangent(S["core"], mask, self.n, self.frictional, self.fixed, REUSE_COLUMNS, S["contacts"],
                               splu_options=SPLU_OPTIONS, status_at_geometry=STATUS_AT_GEOMETRY)

    def _tangent_for(self, S: dict, mask: np.ndarray) -> "Tangent":
        """The tangent for the contacts of ``S`` with statuses ``mask``: updated, or
        factorised afresh when the update grows past ``max_rank`` or fails."""
        try:
            self.counts["solves"] += self.tangent.update(S["core"], mask, S["contacts"])
            if self.tangent.rank > self.max_rank:
                raise SingularStiffness("rank")
            self.tangent._cap()
        except SingularStiffness:
            self._factorise(S, mask)
        return self.tangent

    def _solve(self, S: dict, mask: np.ndarray, Q: np.ndarray) -> np.ndarray:
        T = self._tangent_for(S, mask)
        try:
            return T.solve(Q)
        except SingularStiffness:
            self._factorise(S, mask)
            return self.tangent.solve(Q)

    # --- one state: Newton ------------------------------------------------------------
    def _newton(self, A: dict, dq: np.ndarray, lam: float, mask_of, tol: float | None = None) -> dict:
        """Corrects A moved by ``dq`` to equilibrium at ``lam``; ``mask_of(core)``
        gives the statuses for the tangent at an iterate."""
        ref: dict = {}
        core, c = self._trial(A, dq, ref)
        S = self._state(core, A["pos"] + dq[:, :2], lam, c)
        if not self.correct:
            return S
        best, prev, fresh = math.inf, math.inf, False
        best_S = S
        for it in range(self.max_newton + 1):
            T = self._tangent_for(S, mask_of(S))
            r, r_removed = self._max_residual(S["Q"], T.removed())
            if r <= (self.tol if tol is None else tol):
                if r_removed > self.engine_tol:
                    raise _Unstable(f"a removed coordinate keeps a force of {r_removed:.3g}", S)
                return S
            if r < best:
                best_S = S
            if it == self.max_newton or (fresh and it >= 3 and r > 0.5 * best):
                raise _Unstable(f"the Newton correction stalls at a residual of {r:.3g} <m>g after {it} iterations",
                                best_S)
            if r > NEWTON_RATE * prev and not fresh:
                # The factorised geometry is too far from this state for some mode (a
                # disk held by few contacts): a tangent of the current state.
                self._factorise(S, mask_of(S))
                fresh = True
            best, prev = min(best, r), r
            self.counts["newton_iterations"] += 1
            ddq = self._solve(S, mask_of(S), S["Q"])
            big = float(np.abs(ddq[:, :2]).max())
            if big > self.max_move:
                raise _Unstable(f"the Newton correction moves a disk by {big:.3g} (a mechanism)", best_S)
            dq = dq + ddq
            core, c = self._trial(A, dq, ref)
            S = self._state(core, A["pos"] + dq[:, :2], lam, c)
        return S

    # --- statuses ---------------------------------------------------------------------
    def _on_bound(self, S: dict) -> np.ndarray:
        c = S["contacts"]
        if not self.frictional:
            return np.zeros(len(c["i"]), dtype=bool)
        return c["sliding"] | ((c["mu"] > 0) & (c["ratio"] >= 1.0 - BOUND_TOL))

    def _consistent(self, S: dict, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """The statuses on the bound consistent with the rate at S, starting from
        ``mask``; returns (mask, rate, non_unique)."""
        on = self._on_bound(S)
        seen = {mask.tobytes()}
        one_at_a_time = False
        non_unique = False
        for _ in range(200):
            self.counts["consistency_iterations"] += 1
            v = self._solve(S, mask, self.load)
            if not on.any():
                return mask, v, non_unique
            drive = S["core"].slip_drive(v)
            wrong = (on & (drive > 0)) != mask
            if not wrong.any():
                return mask, v, non_unique
            new = mask ^ wrong
            if new.tobytes() in seen and not one_at_a_time:
                one_at_a_time, non_unique = True, True
            if one_at_a_time:
                worst = np.flatnonzero(wrong)[np.argmax(np.abs(drive[wrong]))]
                new = mask.copy()
                new[worst] = ~new[worst]
            if new.tobytes() in seen:
                # No consistent set on this road: the complementarity problem itself.
                mask = self._lcp(S, mask, on)
                v = self._solve(S, mask, self.load)
                drive = S["core"].slip_drive(v)
                if ((on & (drive > 0)) != mask).any():
                    raise _Unstable("the sliding statuses have no consistent set (Lemke's solution is not)")
                return mask, v, True
            seen.add(new.tobytes())
            mask = new
        raise _Unstable("the sliding statuses did not settle in 200 solves")

    def _lcp(self, S: dict, mask: np.ndarray, on: np.ndarray) -> np.ndarray:
        """The statuses of the contacts on the bound from the linear complementarity
        problem of their slips (Lemke's algorithm): each contact on the bound sticks
        with a slip ``gamma >= 0`` that relaxes its spring; its drive past the bound
        ``phi = a + M gamma <= 0``, and ``gamma phi = 0``."""
        c = S["contacts"]
        B = np.flatnonzero(on)
        base = mask & ~on
        v0 = self._solve(S, base, self.load)
        _, _, dft0 = S["core"].increments(base, v0)
        a = S["core"].slip_drive(v0)[B]
        M = np.zeros((len(B), len(B)))
        for col, k in enumerate(B):
            sig = np.sign(c["ft"][k]) or np.sign(dft0[k]) or 1.0
            dF = -self.kt * sig                      # a unit slip lowers sigma F_t by k_t
            t = np.array([-c["nz"][k], c["nx"][k]])
            g = np.zeros((self.n, 3))
            i, j = int(c["i"][k]), int(c["j"][k])
            g[i, :2] += t * dF
            g[j, :2] -= t * dF
            g[i, 2] -= dF
            g[j, 2] -= dF
            g[self.fixed] = 0.0
            M[:, col] = S["core"].slip_drive(self._solve(S, base, g))[B]
            M[col, col] -= self.kt
        gamma = _lemke(-M, -a)
        if gamma is None:
            raise _Unstable("the complementarity problem of the contacts on the bound has no solution (Lemke: a ray)")
        out = base.copy()
        out[B] = gamma > 1e-12 * max(float(gamma.max(initial=0.0)), 1e-300)
        return out

    # --- events -----------------------------------------------------------------------
    def _near(self, S: dict) -> None:
        """Pairs within ``skin`` of touching and not in contact at S (gap closures)."""
        from scipy.spatial import cKDTree

        pos = _wrap(S["pos"], self.width)
        z0 = pos[:, 1].min()
        pts = np.stack([pos[:, 0], pos[:, 1] - z0], axis=1)
        span = float(pts[:, 1].max()) + 4 * self.radius.max() + self.skin + 1.0
        tree = cKDTree(pts, boxsize=[self.width, 2 * span])
        pairs = tree.query_pairs(2 * self.radius.max() + self.skin, output_type="ndarray")
        self.near_pos = S["pos"].copy()
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        i, j = pairs.min(axis=1), pairs.max(axis=1)
        ok = self.free[i] | self.free[j]
        i, j = i[ok], j[ok]
        d = self._delta(S["pos"], i, j)
        gap = np.linalg.norm(d, axis=1) - self.radius[i] - self.radius[j]
        keep = (gap < self.skin) & ~_member(i * self.n + j, np.sort(S["key"]))
        self.near = np.stack([i[keep], j[keep]], axis=1)
        # The pairs the law may find touching near here: S's contacts and the near
        # pairs, sorted (the force evaluations' candidates, `_core`).
        key = np.sort(np.concatenate([S["key"], i[keep] * self.n + j[keep]]))
        self.candidates = (key // self.n, key % self.n)

    def _delta(self, pos: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        d = pos[i] - pos[j]
        d[:, 0] -= self.width * np.round(d[:, 0] / self.width)
        return d

    def _next_event(self, S: dict, mask: np.ndarray, v: np.ndarray) -> tuple[float, list]:
        """Smallest step in lam to the next event at the rate ``v``, and what it is;
        events of the contacts in ``self.stuck`` are left to the law (not stepped to)."""
        c = S["contacts"]
        fn, ft, mu = c["fn"], c["ft"], c["mu"]
        _, dfn, dft = S["core"].increments(mask, v)
        cand = []
        with np.errstate(divide="ignore", invalid="ignore"):
            s_open = np.where(dfn < 0, -fn / np.where(dfn < 0, dfn, 1.0), np.inf)
            cand.append(("open", s_open))
            if self.frictional:
                up, down = dft - mu * dfn, dft + mu * dfn
                s_up = np.where(up > 0, (mu * fn - ft) / np.where(up > 0, up, 1.0), np.inf)
                s_down = np.where(down < 0, (-mu * fn - ft) / np.where(down < 0, down, 1.0), np.inf)
                cand.append(("stick->slide", np.where(~mask & (mu > 0), np.maximum(np.minimum(s_up, s_down), 0.0),
                                                     np.inf)))
        best, what = math.inf, []
        if self.stuck:
            key = c["i"] * self.n + c["j"]
            skip = _member(key, np.sort(np.fromiter(self.stuck, dtype=np.int64)))
            cand = [(kind, np.where(skip, np.inf, s)) for kind, s in cand]
        for kind, s in cand:
            if len(s):
                k = int(np.argmin(s))
                if s[k] < best:
                    best, what = float(s[k]), [(kind, int(c["i"][k]), int(c["j"][k]))]
        if len(self.near):
            i, j = self.near[:, 0], self.near[:, 1]
            d = self._delta(S["pos"], i, j)
            dist = np.linalg.norm(d, axis=1)
            gap = dist - self.radius[i] - self.radius[j]
            rate = np.einsum("ij,ij->i", d / dist[:, None], v[i, :2] - v[j, :2])
            with np.errstate(divide="ignore", invalid="ignore"):
                s_close = np.where((rate < 0) & (gap > 0), -gap / np.where(rate < 0, rate, -1.0), np.inf)
            if self.stuck:
                s_close = np.where(_member(i * self.n + j, np.sort(np.fromiter(self.stuck, dtype=np.int64))),
                                   np.inf, s_close)
            k = int(np.argmin(s_close))
            if s_close[k] < best:
                best, what = float(s_close[k]), [("close", int(i[k]), int(j[k]))]
        return best, what

    def _log(self, lam: float, kind: str, i: int, j: int, **extra) -> None:
        undo = {"stick->slide": "slide->stick", "slide->stick": "stick->slide"}.get(kind)
        for e in reversed(self.events):
            if e["lam"] != lam:
                break
            if (e["i"], e["j"]) == (i, j) and e["kind"] == undo:
                # A spring the correction left a hair inside the bound, sliding again
                # at the same load: no change.
                self.events.remove(e)
                return
        self.events.append({"lam": float(lam), "kind": kind, "i": int(i), "j": int(j), **extra})

    def _changes(self, A: dict, maskA: np.ndarray, B: dict) -> np.ndarray:
        """Logs what changed from the segment A (statuses ``maskA``) to the state B and
        returns B's statuses: the contacts the law clamped, and those that slid in the
        segment and end on the bound (to ``BOUND_TOL``)."""
        kA, kB = A["key"], B["key"]
        lam = B["lam"]
        sA_, sB_ = np.sort(kA), np.sort(kB)
        self.opened = kA[~_member(kA, sB_)]
        for k in self.opened:
            self._log(lam, "open", *divmod(int(k), self.n))
        for k in kB[~_member(kB, sA_)]:
            self._log(lam, "close", *divmod(int(k), self.n))
        common, ia, ib = np.intersect1d(kA, kB, return_indices=True)
        cB = B["contacts"]
        status = cB["sliding"].copy()
        sA = maskA[ia]
        status[ib] |= sA & (cB["ratio"][ib] >= 1.0 - BOUND_TOL)
        sB = status[ib]
        for k in common[~sA & sB]:
            self._log(lam, "stick->slide", *divmod(int(k), self.n))
        for k in common[sA & ~sB]:
            self._log(lam, "slide->stick", *divmod(int(k), self.n))
        return status

    # --- the path ---------------------------------------------------------------------
    def run(self) -> tuple[dict, dict, dict]:
        S = self._state(self._core(self.sample.positions.astype(float), self._history(
            _granrs.StiffnessCore(self.engine))), self.sample.positions.astype(float), 0.0)
        S0_raw = S
        mask = S["contacts"]["sliding"].copy()
        self._factorise(S, mask)
        # The unloaded state, corrected to the path's tolerance (its start).
        if self.correct:
            S = self._newton(S, np.zeros((self.n, 3)), 0.0, lambda X: X["contacts"]["sliding"])
        start = S
        S["status"] = S["contacts"]["sliding"].copy()
        bar = progress_bar(self.progress, 1000, "quasi-static path", "‰")
        residual_drift = []
        try:
            lam = 0.0
            self.near_pos = None
            self.stuck: set[int] = set()
            last: list = []
            while lam < 1.0:
                if self.dem_from is not None:
                    S = self._dem(S, min(1.0, lam + self._push()), "the DEM takes the load on")
                    lam = S["lam"]
                    continue
                moved = math.inf if self.near_pos is None else float(np.abs(S["pos"] - self.near_pos).max())
                if moved > 0.25 * self.skin or len(getattr(self, "opened", ())):
                    self._near(S)
                    self.opened = ()
                try:
                    mask, v, non_unique = self._consistent(S, S["status"].copy())
                except (_Unstable, SingularStiffness) as e:
                    # No rate from here: the DEM takes the load a little further.
                    S = self._dem(S, min(1.0, lam + self._push()), str(e), e)
                    lam = S["lam"]
                    continue
                before = len(self.events)
                for m in np.flatnonzero(mask != S["status"]):
                    kind = "stick->slide" if mask[m] else "slide->stick"
                    self._log(lam, kind, int(S["contacts"]["i"][m]), int(S["contacts"]["j"][m]))
                if non_unique:
                    self.counts["non_unique"] += 1
                    for e in self.events[before:]:
                        e["non_unique"] = True
                s, what = self._next_event(S, mask, v)
                if what and what == last and s < STUCK_STEP:
                    # The last step aimed at this event and the correction undid it (a
                    # contact at zero force on the verge of opening or closing): the
                    # law takes it in its stride from here on.
                    self.stuck.add(what[0][1] * self.n + what[0][2])
                    s, what = self._next_event(S, mask, v)
                last = what
                step = min(max(s * (1.0 + OVERSHOOT), self.min_step), self.max_step)
                target = 1.0 if lam + step >= 1.0 - 1e-12 else lam + max(step, 1e-12)
                try:
                    B = self._newton(S, (target - lam) * v, target, self._clamped,
                                     self.tol if target >= 1.0 else self.tol_event)
                except (_Unstable, SingularStiffness) as e:
                    # Near a mechanism the rate is large and the steps short: the DEM
                    # takes the load at least a push further.
                    t = max(target, min(1.0, lam + self._push()))
                    B = self._dem(S, t, str(e), e if t == target else None)
                    target = B["lam"]
                else:
                    B["status"] = self._changes(S, mask, B)
                    if self.dem_from is None:
                        self.pushes = 0
                if not self.correct:
                    residual_drift.append(self._max_residual(B["Q"])[0])
                self.counts["steps"] += 1
                S, lam = B, target
                if bar is not None:
                    bar.n = int(1000 * lam)
                    bar.refresh()
                if len(self.events) > self.max_events:
                    raise RuntimeError(f"more than max_events = {self.max_events} events before lam = 1 "
                                       f"(at lam = {lam:.6g}); raise max_events")
        finally:
            if bar is not None:
                bar.close()
        self._count_tangent()
        self.residual_drift = residual_drift
        return S0_raw, start, S


def _lemke(M: np.ndarray, q: np.ndarray, max_pivots: int = 10_000) -> np.ndarray | None:
    """A solution ``z`` of the linear complementarity problem ``w = q + M z >= 0``,
    ``z >= 0``, ``w . z = 0`` by Lemke's complementary pivoting (covering vector of
    ones), or ``None`` where it ends on a ray."""
    n = len(q)
    if n == 0 or np.all(q >= 0):
        return np.zeros(n)
    T = np.hstack([np.eye(n), -M, -np.ones((n, 1)), q[:, None]])
    basis = list(range(n))
    z0 = 2 * n

    def pivot(r: int, col: int) -> None:
        T[r] /= T[r, col]
        for i in range(n):
            if i != r and T[i, col] != 0.0:
                T[i] -= T[i, col] * T[r]

    r = int(np.argmin(q))
    pivot(r, z0)
    leaving, basis[r] = basis[r], z0
    for _ in range(max_pivots):
        entering = leaving + n if leaving < n else leaving - n
        col = T[:, entering]
        pos = col > 1e-12 * max(1.0, float(np.abs(col).max()))
        if not pos.any():
            return None
        ratios = np.where(pos, T[:, -1] / np.where(pos, col, 1.0), np.inf)
        r = int(np.argmin(ratios))
        tie = np.flatnonzero(ratios <= ratios[r] * (1 + 1e-12))
        for t in tie:
            if basis[t] == z0:
                r = int(t)
        pivot(r, entering)
        leaving, basis[r] = basis[r], entering
        if leaving == z0:
            z = np.zeros(n)
            for row, var in enumerate(basis):
                if n <= var < 2 * n:
                    z[var - n] = T[row, -1]
            return z
    return None


def quasistatic_load(sample: Simulation, ids, fx, fz, *, tol_force: float = 1e-8, tol_event: float | None = None,
                     min_step: float = 0.0, max_step: float = 1.0, max_rank: int = 64,
                     correct: bool = True, max_newton: int = 12, skin: float | None = None,
                     dem_tol_force: float | None = None, max_events: int = 100_000, max_hand_overs: int = 20,
                     dem_sleep: bool | dict | None = False, dem_fire_dt_max: float = HANDOVER_FIRE_DT_MAX,
                     progress: bool | None = None, meta: dict | None = None) -> QuasiStaticResponse:
    """The quasi-static response of the static ``sample`` to forces ``(fx, fz)`` on
    disks ``ids`` (scalars or one per id), grown from 0 along the path of the module
    doc; the sample is not changed.

    ``tol_force`` (<m>g): the residual to which the start and the end (``lam`` = 0
    and 1) are corrected (at least the forces' round-off, ``8 k_n eps L`` with ``L``
    the scene's size); ``tol_event``: the same for the states between (default None:
    the engine's own tolerance, the ``tol_force`` the sample was prepared to, 1e-4
    <m>g for the protocol's samples and for a `Simulation` without that record);
    ``min_step``: the smallest step in ``lam``
    (default 0: every event is a step; a larger one takes the events it spans in one
    step, whose law clamps and releases the springs as a DEM step does);
    ``max_step``: the largest (``min_step = max_step``: equal steps, no event
    detection, the brute-force incremental path);
    ``max_rank``: the Woodbury update's largest rank before a new factorisation;
    ``correct=False``: no Newton correction (the linear predictor's drift);
    ``skin``: pairs closer than this (default 0.05 <d>) are watched for gap
    closures; ``dem_tol_force``: the FIRE tolerance of a hand-over to the DEM (default
    the sample's; the Newton correction then takes the state on to ``tol_event``);
    ``max_hand_overs``: after this many hand-overs the DEM alone takes the load on to
    ``lam = 1``, in pushes that keep doubling (``relax["dem_from"]`` is the lam where it
    took over; None where the path reached 1 itself)."""
    w0, c0 = _time.perf_counter(), _time.process_time()
    path = _Path(sample, ids, fx, fz, tol_force=tol_force, tol_event=tol_event, min_step=min_step, max_step=max_step,
                 max_rank=max_rank, correct=correct,
                 max_newton=max_newton, skin=skin, dem_tol_force=dem_tol_force, max_events=max_events,
                 max_hand_overs=max_hand_overs, dem_sleep=dem_sleep, dem_fire_dt_max=dem_fire_dt_max,
                 progress=progress)
    raw, start, end = path.run()
    sim = path.simulation(end, 1.0)
    x_floor, fz_sample = floor_fz(sample)
    floor = np.flatnonzero(path.fixed)
    fz0 = start["core"].contact_forces()[floor, 1]
    fz1 = end["core"].contact_forces()[floor, 1]
    wall, cpu = _time.perf_counter() - w0, _time.process_time() - c0
    r_end = path._max_residual(end["Q"])[0] / path.unit_force
    kinds = {k: sum(e["kind"] == k for e in path.events) for k in EVENT_KINDS}
    relax = {"steps": path.counts["steps"], "converged": True, "events": len(path.events), "event_kinds": kinds,
             **path.counts, "residual_end": r_end, "residual_start_sample": path._max_residual(raw["Q"])[0]
             / path.unit_force, "dem_steps": path.dem_steps, "dem_awake_disk_steps": path.dem_awake,
             "dem_local_steps": path.dem_local, "dem_from": path.dem_from, "correct": path.correct,
             "fz_sample": fz_sample, "tol_force": float(tol_force), "wall_s": wall}
    if not path.correct:
        relax["residual_drift"] = [x / path.unit_force for x in path.residual_drift]
    return QuasiStaticResponse(
        sim=sim, ids=path.ids, force=np.stack([path.fx, path.fz], axis=1), x_floor=x_floor, fz_unloaded=fz0,
        fz_loaded=fz1, relax=relax, ramp_time=0.0, wall_s=wall, cpu_s=cpu,
        meta={"response": "quasistatic", **(meta or {})}, events=path.events)


def quasistatic_response(sample: Simulation, x: float, F0: float = 7.0, **kw) -> QuasiStaticResponse:
    """The quasi-static response to a vertical compressive force ``F0`` on the top disk
    at ``x`` (mirrors `granrs.point_load`; ``kw`` go to `quasistatic_load`)."""
    F0 = check_finite("F0", F0, "force")
    disk = top_disk(sample, x)
    return quasistatic_load(sample, [disk], 0.0, -F0, meta={"kind": "point", "x": float(x), "F0": F0, "disk": disk},
                            **kw)


def quasistatic_uniform_load(sample: Simulation, F0: float = 7.0, angle: float = 90.0, z_min: float | None = None,
                             **kw) -> QuasiStaticResponse:
    """``F0 / n_t`` on each of the ``n_t`` disks of `granrs.top_layer`, pushing down at
    ``angle`` degrees to the horizontal (as `granrs.uniform_load`), quasi-statically."""
    ids, fx, fz, meta = uniform_forces(sample, F0, angle, z_min)
    return quasistatic_load(sample, ids, fx, fz, meta=meta, **kw)


