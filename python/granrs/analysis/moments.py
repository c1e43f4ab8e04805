"""What the figures draw of an ensemble, in a file small enough to keep.

The tidy table of a paper-scale run (``profiles.parquet``) holds every load's
coarse-grained response on the (w, x) grid: 16 MB for 110 loads, 160 MB for 1,100.
The four figures need much less: the mean response and its standard deviation over
the first ``N_e`` realizations for a few ``N_e`` (the curves of Fig. 1, the inset of
Fig. 3, the inset of Fig. 4, and the whole ensemble), plus the derivatives of the
mean at ``w = 4 <d>``. `EnsembleMoments` keeps exactly that, computed by the same
calls (`granrs.analysis.Ensemble.mean` and ``.std``) the figures make on the full
ensemble, so the figures drawn from it are the same pixels; ``reproduce`` writes it
as ``moments.npz`` next to the table.

>>> from granrs.synthetic import synthetic_ensemble
>>> from granrs.analysis import ensemble_from_table
>>> ens = ensemble_from_table(synthetic_ensemble(n_samples=3, n_loads=4))
>>> m = EnsembleMoments.from_ensemble(ens)
>>> m.n_values, bool((m.mean(10) == ens.mean(10)).all())
((1, 2, 5, 10, 12), True)
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass

import numpy as np

__all__ = ["FIGURE_N_E", "EnsembleMoments"]

#: The ensemble sizes the figures draw (besides the whole ensemble): Fig. 1's
#: curves, the N_e axis of Fig. 3's inset, Fig. 4's inset.
FIGURE_N_E = (1, 2, 5, 10, 20, 30, 40, 50, 70, 90, 110)

_FORMAT = 1


@dataclass(frozen=True)
class EnsembleMoments:
    """Mean and standard deviation (``ddof = 1``) of an ensemble's responses over
    its first ``N_e`` realizations, for each ``N_e`` in ``n_values``.

    Attributes: ``w`` (n_w,), ``x`` (n_x,) in ``<d>``; ``n_values`` (k,) ascending,
    the last the whole ensemble (``n_e``); ``means``, ``stds`` (k, n_w, n_x) in
    ``F0/l`` (``stds`` NaN for ``N_e = 1``); ``derivatives``: ``(σ', σ'')`` of the
    mean at the table's x (Fig. 3), or None. Has what `granrs.figures` reads of an
    `Ensemble` (``w, x, n_e, mean(n), std(n)``), not the realizations."""

    w: np.ndarray
    x: np.ndarray
    n_values: tuple
    means: np.ndarray
    stds: np.ndarray
    derivatives: tuple | None = None

    @classmethod
    def from_ensemble(cls, ens, n_values=FIGURE_N_E, derivatives=None) -> "EnsembleMoments":
        """The moments of ``ens`` (an `Ensemble` or a tidy table) for the sizes in
        ``n_values`` that it has, and for its whole size."""
        from .fits import ensemble_from_table

        ens = ensemble_from_table(ens)
        ns = sorted({int(n) for n in n_values if 1 <= int(n) <= ens.n_e} | {ens.n_e})
        means = np.stack([ens.mean(n) for n in ns])
        stds = np.stack([ens.std(n) for n in ns])
        if derivatives is not None:
            derivatives = tuple(np.asarray(a, dtype=float) for a in derivatives)
            if len(derivatives) != 2 or any(a.shape != ens.x.shape for a in derivatives):
                raise ValueError(f"derivatives must be (d1, d2), each of shape {ens.x.shape}")
        return cls(ens.w.copy(), ens.x.copy(), tuple(ns), means, stds, derivatives)

    @property
    def n_e(self) -> int:
        return int(self.n_values[-1])

    def _index(self, n_e) -> int:
        n = self.n_e if n_e is None else int(n_e)
        try:
            return self.n_values.index(n)
        except ValueError:
            raise ValueError(f"n_e = {n_e!r} is not kept: these moments have N_e in {self.n_values}") from None

    def mean(self, n_e: int | None = None) -> np.ndarray:
        """Mean response (n_w, n_x) over the first ``n_e`` realizations (all if None)."""
        return self.means[self._index(n_e)]

    def std(self, n_e: int | None = None, ddof: int = 1) -> np.ndarray:
        """Standard deviation (n_w, n_x) over the first ``n_e`` realizations; kept for ``ddof = 1``."""
        if ddof != 1:
            raise ValueError(f"ddof = {ddof!r}: the moments keep the standard deviation with ddof = 1")
        return self.stds[self._index(n_e)]

    @property
    def values(self):
        raise AttributeError("EnsembleMoments keeps the means and standard deviations, not the realizations: "
                             "this needs the tidy table (profiles.parquet) or an Ensemble")

    def save(self, path: str | os.PathLike) -> None:
        """Writes an ``.npz`` (whole or not at all)."""
        from .._util import atomic_write

        arrays = {"format": np.array(_FORMAT), "w": self.w, "x": self.x, "n_values": np.array(self.n_values),
                  "means": self.means, "stds": self.stds}
        if self.derivatives is not None:
            arrays["d1"], arrays["d2"] = self.derivatives
        with atomic_write(path) as fh:
            np.savez_compressed(fh, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "EnsembleMoments":
        """Reads what `save` wrote; a ValueError names a file that is not such a file."""
        try:
            z = np.load(path)
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError(f"{path}: not an EnsembleMoments file of format {_FORMAT} (not an .npz)")
            with z:
                if "format" not in z or int(z["format"]) != _FORMAT:
                    raise ValueError(f"{path}: not an EnsembleMoments file of format {_FORMAT}")
                der = (z["d1"], z["d2"]) if "d1" in z else None
                return cls(z["w"], z["x"], tuple(int(n) for n in z["n_values"]), z["means"], z["stds"], der)
        except (OSError, KeyError, EOFError, zipfile.BadZipFile) as e:
            raise ValueError(f"{path}: cannot read EnsembleMoments ({e})") from None
        except ValueError as e:
            if str(path) in str(e):
                raise
            raise ValueError(f"{path}: not an EnsembleMoments file ({e})") from None
