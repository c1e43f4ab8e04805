"""The tangent stiffness of the quasi-static path (`granrs.quasistatic`): one LU
factorisation of a base stiffness and Woodbury's low-rank update for the contacts whose
status or existence differs from the base.

A change of a contact's status changes its block of ``K``: the update ``K = K0 + U V^T``
adds, per contact, the difference of its block (a status flip, or a contact that opens
or forms). A solve with the updated ``K`` is one LU solve plus the capacitance system of
the update; the columns ``K0^-1 U`` of a contact are kept, and with ``reuse`` a contact
that returns to a status it had since the factorisation takes its columns back. SuperLU
(SciPy's ``splu``) factorises; its options (ordering, pivoting) are the caller's.
"""

from __future__ import annotations

import numpy as np

from .linear import PIVOT_TOL, SingularStiffness

__all__ = ["Tangent", "member"]


def member(a: np.ndarray, sorted_b: np.ndarray) -> np.ndarray:
    """``a in b`` elementwise, for ``b`` sorted."""
    if len(sorted_b) == 0:
        return np.zeros(len(a), dtype=bool)
    at = np.minimum(np.searchsorted(sorted_b, a), len(sorted_b) - 1)
    return sorted_b[at] == a


class Tangent:
    """The tangent stiffness of one set of statuses: an LU factorisation of a base
    ``K0`` (``core0`` with ``mask0``) and the Woodbury update ``K = K0 + U V^T`` for
    the contacts whose status or existence differs from the base."""

    def __init__(self, core, mask: np.ndarray, n_disks: int, frictional: bool, fixed: np.ndarray,
                 reuse: bool = True, contacts: dict | None = None, *, splu_options: dict | None = None,
                 status_at_geometry: bool = False):
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        self.n_disks = n_disks
        self.status_at_geometry = status_at_geometry
        self.fixed = fixed
        self.per_disk = 3 if frictional else 2
        rattlers, free_rot = core.floppy(mask)
        indptr, indices, data, dof_disk, dof_comp = core.assemble(mask, rattlers, free_rot)
        n = len(dof_disk)
        removed = f"{len(rattlers)} rattlers and {len(free_rot)} free rotations removed"
        if n == 0:
            raise SingularStiffness(f"no coordinate is held by the contacts ({removed})")
        self.K0 = sp.csr_array((data, indices, indptr), shape=(n, n))
        try:
            self.lu = splu(self.K0.tocsc(), **(splu_options or {}))
        except RuntimeError as e:
            raise SingularStiffness(f"the stiffness ({n} coordinates, {removed}) is singular: {e}") from None
        u = np.abs(self.lu.U.diagonal())
        if not np.all(np.isfinite(u)) or np.any(u <= PIVOT_TOL * u.max()):
            raise SingularStiffness(f"the stiffness ({n} coordinates, {removed}) has vanishing pivots")
        self.rattlers, self.free_rotations = rattlers, free_rot
        self.n = n
        self.index = np.full((n_disks, 3), -1, dtype=np.int64)
        self.index[dof_disk, dof_comp] = np.arange(n)
        self.dof_disk, self.dof_comp = dof_disk, dof_comp
        self._removed = None
        c = core.contacts() if contacts is None else contacts
        self.key0 = c["i"] * n_disks + c["j"]
        self.order0 = np.argsort(self.key0)
        self.sorted0 = self.key0[self.order0]
        self.blocks0 = core.blocks(mask, np.arange(len(self.key0), dtype=np.int64))
        self.mask0 = mask.copy()
        #: Per changed contact (by pair key): (mode, gidx, Wu (n_loc x r), Z (n_loc x r), Y (n x r)).
        self.mods: dict[int, tuple] = {}
        #: Changes left since they were made, by (pair key, mode): a contact that
        #: returns to a status it had since the factorisation takes its columns back
        #: (with ``reuse``) rather than a new LU solve.
        self.spare: dict[tuple[int, int], tuple] = {}
        self.reuse = reuse
        self.reused = 0
        self._capacitance = None
        self.solves = 0
        #: The core and statuses of the last update (an update again to the same is none).
        self._last: tuple | None = None

    # --- the update -------------------------------------------------------------------
    @property
    def rank(self) -> int:
        return sum(m[2].shape[1] for m in self.mods.values())

    def update(self, core, mask: np.ndarray, contacts: dict | None = None) -> int:
        """Makes the tangent that of the contacts of ``core`` (``contacts``: its
        ``contacts()`` where the caller has them) with statuses ``mask`` (contacts
        unchanged from the base keep the base's block; a changed one takes its block at
        ``core``'s geometry). Returns the number of LU solves spent."""
        if self._last is not None and self._last[0] is core and np.array_equal(self._last[1], mask):
            return 0
        c = core.contacts() if contacts is None else contacts
        key = c["i"] * self.n_disks + c["j"]
        # Modes: 0 stick, 1 slide (as the blocks take them), -1 absent (opened).
        at = np.searchsorted(self.sorted0, key)
        found = at < len(self.sorted0)
        found[found] = self.sorted0[at[found]] == key[found]
        b = np.where(found, self.order0[np.minimum(at, len(self.order0) - 1)], -1)
        changed = ~found | (self.mask0[np.maximum(b, 0)] != mask)
        want: dict[int, tuple[int, int]] = {int(key[m]): (int(mask[m]), int(m)) for m in np.flatnonzero(changed)}
        for k in self.key0[~member(self.key0, np.sort(key))]:
            want[int(k)] = (-1, -1)
        pos0 = {int(self.key0[bb]): int(bb) for bb in b[changed] if bb >= 0}
        pos0.update({k: int(np.flatnonzero(self.key0 == k)[0]) for k, (mode, _) in want.items() if mode < 0})
        spent = 0
        for k in list(self.mods):
            if k not in want or self.mods[k][0] != want[k][0]:
                # Kept for the contact's return to this status (its solve is not redone).
                m = self.mods.pop(k)
                self.spare[(k, m[0])] = m
                self._capacitance = None
        if self.reuse:
            for k, (mode, m) in want.items():
                if k not in self.mods and (k, mode) in self.spare:
                    self.mods[k] = self.spare.pop((k, mode))
                    self.reused += self.mods[k][2].shape[1]
                    self._capacitance = None
        need = [m for k, (mode, m) in want.items() if k not in self.mods and mode >= 0]
        new_blocks = dict(zip(need, core.blocks(mask, np.asarray(need, dtype=np.int64)))) if need else {}
        # With ``status_at_geometry``, a contact of the factorisation with another status:
        # its block with that status less its block with the factorised one, both at
        # this geometry (rank 1).
        flip = [m for k, (mode, m) in want.items() if k not in self.mods and mode >= 0 and k in pos0]
        old_blocks = {}
        if flip and self.status_at_geometry:
            fl = np.asarray(flip, dtype=np.int64)
            was = mask.copy()
            was[fl] = ~mask[fl]
            old_blocks = dict(zip(flip, core.blocks(was, fl)))
        fresh = []
        for k, (mode, m) in want.items():
            if k in self.mods:
                continue
            i, j = divmod(k, self.n_disks)
            b = pos0.get(k)
            D = np.zeros((6, 6))
            if mode >= 0:
                D += new_blocks[m]
            if b is not None:
                D -= old_blocks[m] if m in old_blocks else self.blocks0[b]
            gidx = np.concatenate([self.index[i], self.index[j]])
            keep = gidx >= 0
            lost = ~keep & np.repeat(~self.fixed[[i, j]], 3) & (np.arange(6) % 3 < self.per_disk)
            scale = max(float(np.abs(D).max()), 1e-300)
            if lost.any() and (np.abs(D[lost]).max() > 1e-12 * scale or np.abs(D[:, lost]).max() > 1e-12 * scale):
                # A coordinate the base removed (a rattler, a free rotation) takes part now.
                raise SingularStiffness(f"contact ({i}, {j}) acts on a coordinate the factorisation removed")
            gidx, D = gidx[keep], D[np.ix_(keep, keep)]
            r = 0
            if len(gidx):
                Us, s, Vt = np.linalg.svd(D)
                r = int(np.sum(s > 1e-12 * max(s[0], 1.0)))
            if r == 0:
                self.mods[k] = (mode, gidx[:0], np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((self.n, 0)))
                continue
            fresh.append((k, mode, gidx, Us[:, :r] * s[:r], Vt[:r].T))
        if fresh:
            U = np.zeros((self.n, sum(f[3].shape[1] for f in fresh)))
            col = 0
            for k, mode, gidx, Wu, Z in fresh:
                U[gidx, col:col + Wu.shape[1]] = Wu
                col += Wu.shape[1]
            Y = self.lu.solve(U)
            spent += U.shape[1]
            col = 0
            for k, mode, gidx, Wu, Z in fresh:
                r = Wu.shape[1]
                self.mods[k] = (mode, gidx, Wu, Z, Y[:, col:col + r])
                col += r
            self._capacitance = None
        self._last = (core, mask.copy())
        return spent

    def _cap(self):
        if self._capacitance is None:
            import scipy.linalg as sla

            mods = [m for m in self.mods.values() if m[2].shape[1]]
            if not mods:
                self._capacitance = (None, None, None)
            else:
                Yall = np.concatenate([m[4] for m in mods], axis=1)
                rows = [m[3].T @ Yall[m[1]] for m in mods]
                C = np.eye(Yall.shape[1]) + np.concatenate(rows, axis=0)
                cond = np.linalg.cond(C)
                if not np.isfinite(cond) or cond > 1e12:
                    raise SingularStiffness(f"the updated stiffness is singular (capacitance condition {cond:.3g})")
                self._capacitance = (Yall, sla.lu_factor(C), mods)
        return self._capacitance

    def matvec(self, x: np.ndarray) -> np.ndarray:
        y = self.K0 @ x
        for mode, gidx, Wu, Z, Y in self.mods.values():
            y[gidx] += Wu @ (Z.T @ x[gidx])
        return y

    def _solve_raw(self, b: np.ndarray) -> np.ndarray:
        import scipy.linalg as sla

        y = self.lu.solve(b)
        self.solves += 1
        Yall, C, mods = self._cap()
        if Yall is None:
            return y
        z = np.concatenate([m[3].T @ y[m[1]] for m in mods])
        return y - Yall @ sla.lu_solve(C, z)

    def solve(self, Q: np.ndarray) -> np.ndarray:
        """``dq`` (N, 3) of ``K dq = Q`` (Q per disk, (N, 3)); zero on removed coordinates."""
        b = Q[self.dof_disk, self.dof_comp]
        nb = max(float(np.linalg.norm(b)), np.finfo(float).tiny)
        x = self._solve_raw(b)
        r = b - self.matvec(x)
        res = float(np.linalg.norm(r)) / nb
        if res > 1e-12:
            # One step of iterative refinement.
            x = x + self._solve_raw(r)
            res = float(np.linalg.norm(b - self.matvec(x))) / nb
        if not (np.all(np.isfinite(x)) and res < 1e-8):
            raise SingularStiffness(f"the updated stiffness left a relative residual {res:.3g}")
        dq = np.zeros((self.n_disks, 3))
        dq[self.dof_disk, self.dof_comp] = x
        return dq

    def removed(self) -> np.ndarray:
        """(N, 3) mask of the coordinates of free disks that take no part (not to be
        written to: kept for the next call)."""
        if self._removed is None:
            out = np.ones((self.n_disks, 3), dtype=bool)
            out[self.dof_disk, self.dof_comp] = False
            self._removed = out
        return self._removed
