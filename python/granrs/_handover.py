"""The quasi-static path's hand-overs to the DEM (`granrs.quasistatic`): where the path
meets a mechanism (a tangent stiffness that is singular, statuses with no consistent
set, a Newton correction that stalls), FIRE relaxes the packing at the load, and the
path resumes from the static state it finds.

A hand-over starts where the path got to (`HANDOVER_START`) and relaxes, where FIRE
on the whole does not settle at once, the region around the unbalanced disks alone
(`HANDOVER_LOCAL`, with `granrs._region`), the rest of the packing held, then
corrects the whole by Newton; a region that rearranges (rather than creeps), or a
correction that fails, hands the relaxation to FIRE on the whole. `HandOvers` is the
part of the path (`granrs.quasistatic._Path`) that does this; the constants are read
at each hand-over, so that setting one here changes the next.
"""

from __future__ import annotations

import numpy as np

from . import _granrs
from .linear import SingularStiffness
from .simulation import Simulation

__all__ = ["HANDOVER_FIRE_DT_MAX", "HANDOVER_LOCAL", "HANDOVER_SLEEP", "HANDOVER_START", "HANDOVER_STEP",
           "HandOvers", "LOCAL_AFTER", "LOCAL_FRACTION", "LOCAL_MAX_MOVE", "LOCAL_RADIUS", "LOCAL_SHELL"]

#: Where no consistent rate exists, or the correction of a step fails, the DEM takes
#: the load at least this much further (in lam; doubled for each hand-over in a row).
HANDOVER_STEP = 1e-3

#: FIRE's largest step in a hand-over's relaxation, in units of ``dt``
#: (``dem_fire_dt_max``): most of a hand-over's steps are the slow escape of a few
#: disks from the unstable state, about halved against the DEM load's 1 dt
#: (`granrs.protocol.LOAD_FIRE_DT_MAX`); which nearby static state FIRE finds changes with it.
HANDOVER_FIRE_DT_MAX = 2.0

#: The sleeping of a hand-over's FIRE relaxation (``dem_sleep=True``; see
#: `Simulation.relax`): disks at rest sleep, in stages of force thresholds above the
#: hand-over's tolerance (those at or below it are dropped), so that the relaxation
#: costs the region that rearranges, not the whole packing.
HANDOVER_SLEEP = {"stages": [1e-1, 1e-2, 1e-3], "sleep_fraction": 0.05}

#: Where a hand-over's FIRE relaxation starts. ``"static"``: the last static state,
#: with the load pushed on. ``"iterate"``: where the path got to on its way, the Newton
#: iterate of least residual of the correction that failed, or the last static state
#: moved by the linear predictor of the push (statuses as they were) where no rate was
#: consistent: the elastic response to the push is then in place, and FIRE has the
#: rearrangement to relax, not the whole packing's response to the push.
HANDOVER_START = "iterate"

#: A hand-over relaxes the region that rearranges alone (`granrs._region`): FIRE on
#: the whole for `LOCAL_AFTER` steps; if it has not converged, FIRE on the disks within
#: `LOCAL_RADIUS` <d> of those whose net force is at least `LOCAL_FRACTION` of the
#: largest, a shell of `LOCAL_SHELL` <d> around them held; then the Newton correction
#: of the whole, and FIRE on the whole where that fails.
HANDOVER_LOCAL = True
LOCAL_AFTER = 200
LOCAL_RADIUS = 6.0
LOCAL_SHELL = 2.0
LOCAL_FRACTION = 0.1
LOCAL_MAX_MOVE = 0.01


def _wrap(pos: np.ndarray, width: float) -> np.ndarray:
    """Positions with x wrapped into the periodic cell."""
    out = pos.copy()
    out[:, 0] = np.mod(out[:, 0], width)
    return out


class _Unstable(RuntimeError):
    """The quasi-static path cannot go on from this state (a mechanism); ``state``: the
    Newton iterate of least residual on the way, where there was one."""

    def __init__(self, message: str, state: dict | None = None):
        super().__init__(message)
        self.state = state



class HandOvers:
    """The hand-overs of a quasi-static path (mixed into `granrs.quasistatic._Path`,
    whose state, tangent, Newton correction and log they use)."""

    # --- the DEM ----------------------------------------------------------------------
    def simulation(self, S: dict, lam: float) -> Simulation:
        """A `Simulation` in the state S at rest with the load ``lam F`` applied."""
        st = self.engine.to_state()
        st["positions"] = np.ascontiguousarray(_wrap(S["pos"], self.width))
        st["velocities"] = np.zeros((self.n, 2))
        st["omega"] = np.zeros(self.n)
        st["force"] = np.zeros((self.n, 2))
        st["torque"] = np.zeros(self.n)
        c = S["contacts"]
        st["history_i"], st["history_j"] = c["i"].astype(np.int64), c["j"].astype(np.int64)
        st["history_xi"] = c["xi"].astype(np.float64)
        ids = self.ids
        F = np.zeros((len(ids), 2))
        F[:, 0], F[:, 1] = lam * self.fx, lam * self.fz
        uniq, inv = np.unique(ids, return_inverse=True)
        Fu = np.zeros((len(uniq), 2))
        np.add.at(Fu, inv, F)
        st["load_disk"] = uniq.astype(np.int64)
        st["load_force"] = Fu
        st["load_t0"] = np.full(len(uniq), float(st["time"]))
        st["load_ramp"] = np.zeros(len(uniq))
        st["forces_stale"] = True
        return Simulation._around(_granrs.Engine.from_state(st), self.sample.metadata)

    def _fire(self, sim: Simulation, max_steps: int = 2_000_000) -> dict:
        """A hand-over's FIRE relaxation of ``sim`` (the DEM's tolerances and step)."""
        return sim.relax(tol_force=self.dem_tol, tol_velocity=self.dem_tol / 10, max_steps=max_steps,
                         method="fire", fire_dt_max=self.dem_fire_dt_max,
                         sleep=False if self.dem_sleep is None else self.dem_sleep, progress=False)

    def _from_engine(self, A: dict, st: dict, lam: float) -> dict:
        """The path's state of the engine state ``st`` (`Engine.to_state`), its
        positions kept continuous with A's (no jump of a width across the seam)."""
        pos = A["pos"].copy()
        new = np.asarray(st["positions"], dtype=float)
        dx = new[:, 0] - pos[:, 0]
        pos[:, 0] += dx - self.width * np.round(dx / self.width)
        pos[:, 1] = new[:, 1]
        hist = (np.asarray(st["history_i"]), np.asarray(st["history_j"]), np.asarray(st["history_xi"]))
        return self._state(self._core(pos, hist), pos, lam)

    def _start(self, A: dict, lam: float, e: Exception | None) -> dict:
        """Where a hand-over from the static state A to ``lam`` starts its relaxation
        (`HANDOVER_START`)."""
        if HANDOVER_START != "iterate" or self.dem_from is not None:
            return A
        state = getattr(e, "state", None)
        if state is not None:
            return state
        try:
            v = self._solve(A, A["status"], self.load)
        except SingularStiffness:
            return A
        dq = (lam - A["lam"]) * v
        if float(np.abs(dq[:, :2]).max()) > self.max_move:
            return A
        core, c = self._trial(A, dq)
        return self._state(core, A["pos"] + dq[:, :2], lam, c)

    def _region(self, X: dict, lam: float, sim: Simulation, entry: dict) -> tuple[dict | None, Simulation]:
        """The region's relaxation of a hand-over (`HANDOVER_LOCAL`) from ``sim``, which
        FIRE on the whole has not relaxed in `LOCAL_AFTER` steps: the state corrected
        to the path's tolerance, or None where the whole must relax, and the packing to
        relax it from: ``sim`` as it was where the region rearranged (a disk moved more
        than `LOCAL_MAX_MOVE` <d>), where the region left it where only the correction
        failed."""
        from ._region import active_region, relax_region

        d = float(self.sample.mean_diameter)
        st = sim._engine.to_state()
        f = np.hypot(*np.asarray(sim.net_forces(), dtype=float).T)
        region = active_region(st, f, LOCAL_FRACTION, LOCAL_RADIUS * d)
        whole, info = relax_region(st, region, LOCAL_SHELL * d, tol_force=self.dem_tol,
                                   tol_velocity=self.dem_tol / 10, max_steps=2_000_000, method="fire",
                                   fire_dt_max=self.dem_fire_dt_max, progress=False)
        move = float(np.hypot(*(np.asarray(whole["positions"]) - np.asarray(st["positions"]))[region].T).max())
        entry.update(local_disks=int(len(region)), local_steps=int(info["steps"]), local_move=move / d)
        entry["dem_awake_disk_steps"] += int(info["awake_disk_steps"])
        if move > LOCAL_MAX_MOVE * d:
            # Not a creep: how the rearrangement spreads is the whole's to find, from
            # where it was before the region's relaxation.
            entry["local"] = f"the region rearranged (a disk moved {move / d:.3g} <d>): the whole relaxed"
            return None, sim
        sim = Simulation._around(_granrs.Engine.from_state(whole), self.sample.metadata)
        S = self._from_engine(X, whole, lam)
        try:
            S = self._corrected(S, lam)
        except (_Unstable, SingularStiffness) as e:
            entry["local"] = f"the whole relaxed: {e}"
            return None, sim
        entry["local"] = "corrected"
        return S, sim

    def _corrected(self, B: dict, lam: float) -> dict:
        """A DEM state B (static to the DEM's tolerance) factorised with the statuses
        the law gives it and corrected by Newton to the path's tolerance at ``lam``
        (``correct=False``: B as it is);
        `_Unstable` or `SingularStiffness` where that fails (B then stays factorised)."""
        B["status"] = B["contacts"]["sliding"].copy()
        self._factorise(B, B["status"])
        if not self.correct:
            return B
        S = self._newton(B, np.zeros((self.n, 3)), lam, self._clamped, self.tol if lam >= 1.0 else self.tol_event)
        S["status"] = S["contacts"]["sliding"].copy()
        return S

    def _hand_over(self, A: dict, lam: float, why: str, e: Exception | None = None) -> tuple[dict, bool]:
        """The DEM's relaxation at ``lam`` from A (or from where the path got to,
        `HANDOVER_START`), logged: the state and whether it is corrected already."""
        X = self._start(A, lam, e)
        sim = self.simulation(X, lam)
        entry = {"reason": why, "dem_steps": 0, "dem_awake_disk_steps": 0}
        S = None
        if HANDOVER_LOCAL and self.correct and self.dem_from is None:
            info = self._fire(sim, LOCAL_AFTER)
            entry["dem_steps"] += int(info["steps"])
            entry["dem_awake_disk_steps"] += int(info["awake_disk_steps"])
            if not info["converged"]:
                S, sim = self._region(X, lam, sim, entry)
        if S is None:
            info = self._fire(sim)
            entry["dem_steps"] += int(info["steps"])
            entry["dem_awake_disk_steps"] += int(info["awake_disk_steps"])
        entry["converged"] = bool(info["converged"]) if S is None else True
        self.counts["hand_overs"] += 1
        self.dem_steps += entry["dem_steps"]
        self.dem_awake += entry["dem_awake_disk_steps"]
        self.dem_local += entry.get("local_steps", 0)
        self._log(lam, "hand-over", -1, -1, **entry)
        if S is not None:
            return S, True
        return self._from_engine(X, sim._engine.to_state(), lam), False

    @staticmethod
    def _clamped(X: dict) -> np.ndarray:
        """Statuses for the tangent at a Newton iterate: the contacts the law clamps."""
        return X["contacts"]["sliding"].copy()

    def _push(self) -> float:
        """How far in lam a hand-over takes the load: `HANDOVER_STEP`, doubled for
        each hand-over since the last quasi-static step (and, once the DEM alone takes
        the load on, for each hand-over since then)."""
        self.pushes += 1
        return HANDOVER_STEP * 2.0 ** (self.pushes - 1)

    def _dem(self, A: dict, lam: float, why: str, e: Exception | None = None) -> dict:
        if self.dem_from is None and self.counts["hand_overs"] >= self.max_hand_overs:
            # A path that keeps meeting mechanisms: the DEM takes the rest of the load,
            # in pushes that keep doubling (a few more hand-overs to lam = 1).
            self.dem_from = float(A["lam"])
            why = f"{why}; after {self.max_hand_overs} hand-overs the DEM takes the load on to lam = 1"
        B, corrected = self._hand_over(A, lam, why, e)
        if corrected:
            return B
        try:
            # The DEM's state is static to its tolerance: on to the path's.
            return self._corrected(B, lam)
        except (_Unstable, SingularStiffness) as e:
            self.events[-1]["correction"] = f"not corrected: {e}"
            self._factorise(B, B["status"])
            return B

