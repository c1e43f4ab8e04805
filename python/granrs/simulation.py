"""`granrs.Simulation`: a running scene.

A thin layer over the compiled engine (`granrs._granrs.Engine`): arrays in and
out, tables as polars DataFrames, progress bars, files. The engine owns the whole
state — scene, options, particles, history, loads — and serializes itself
(`Engine.to_state`, `Engine.from_state`); this class keeps nothing beside it but
free-form ``metadata``. Long runs release the GIL and return to Python every
~0.1 s (or every 200 steps, where those take up to 2.5 s), so Ctrl-C stops them
cleanly with the state at a completed step.

Save files (`Simulation.save`) are ``.npz`` archives: the engine's arrays under
their own names and one JSON ``meta`` entry with the format, its version
(`SAVE_FORMAT_VERSION`), the engine's plain values and the metadata. Every array
is in the user's numbering; version 3 adds the engine's internal order of the
disks (``order``), so that a loaded run sums its forces in the same order and
continues bit-identically. Versions 1 and 2 (written by an engine that kept the
given order) are read too, and continue in the given order as they did.

Threads: the force loop runs on rayon threads. ``threads=None`` uses rayon's
global pool, sized by the ``RAYON_NUM_THREADS`` environment variable (default:
all cores); an integer gives this simulation its own pool. Results are
bit-identical for any thread count.
"""

from __future__ import annotations

import json
import math
import os
import warnings
import zipfile
from pathlib import Path
from collections.abc import Iterable

import numpy as np

from . import _granrs
from ._scene import Scene, disk_arrays
from ._util import atomic_write, per_item, progress_bar, read_npz

__all__ = ["Simulation", "SAVE_FORMAT_VERSION"]

#: The version of the save files `Simulation.save` writes; `Simulation.load` reads it, 1 and 2.
SAVE_FORMAT_VERSION = 3
_READS = (1, 2, SAVE_FORMAT_VERSION)
#: Version 1 files: the state arrays, stored as ``state_<name>``.
_V1_STATE_KEYS = (
    "positions", "velocities", "omega", "force", "torque", "history_i", "history_j", "history_xi",
    "load_disk", "load_force", "load_t0", "load_ramp",
)


#: The work-saving skips a scene may turn off (``disable_skips``), as the engine names them.
SKIPS: tuple[str, ...] = tuple(_granrs.SKIPS)

#: Fraction of the two-body stability limit (`Simulation.dt_limit`) above which a
#: step draws a warning (the engine's: FIRE's step never grows past it either): a
#: disk pressed by several neighbours has a higher top frequency than one contact,
#: and whole piles measured unstable from 0.55 (damped) to 0.80 (undamped) of the
#: two-body limit.
PACKING_LIMIT_FRACTION: float = _granrs.PACKING_LIMIT_FRACTION


def _skip_names(disable: Iterable[str] | bool) -> list[str]:
    """The skip names to turn off (the engine checks them against `SKIPS`)."""
    if disable is True:
        return list(SKIPS)
    if disable is False:
        return []
    if isinstance(disable, str):
        return [disable]
    return [str(name) for name in disable]


#: The sleeping thresholds of ``sleep=True``: those a relaxation to the default
#: tolerances (1e-4 <m>g, 1e-5 sqrt(g<d>)) uses in its last stage.
SLEEP_DEFAULTS: dict = {"force": 5e-5, "velocity": 5e-6, "window": 20, "wake": 9e-5, "wake_sliding": False}

#: A relaxation's sleeping with ``relax(sleep=True)``: thresholds tied to the
#: tolerances, tightened in stages (see `Simulation.relax`).
RELAX_SLEEP_DEFAULTS: dict = {"stages": [], "sleep_fraction": 0.5, "wake_fraction": 0.9, "window": 20,
                              "wake_sliding": False}


def _sleep_option(sleep, defaults: dict, name: str = "sleep") -> dict | None:
    """``None``/``False`` -> None, ``True`` -> the defaults, a dict -> the defaults updated."""
    if sleep is None or sleep is False:
        return None
    if sleep is True:
        return dict(defaults)
    if isinstance(sleep, dict):
        return {**defaults, **sleep}
    raise TypeError(f"{name} = {sleep!r}: expected True, False, None or a dict of thresholds")


def _threshold(name: str, value: int | None) -> int | None:
    """A serial threshold: ``None`` (the engine's default) or a count >= 0."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} = {value!r}: expected a count >= 0 (or None for the default)")
    return int(value)


class Simulation:
    """A scene in motion: velocity Verlet with the Cundall–Strack law.

    Parameters
    ----------
    scene : the `granrs.Scene` to run (copied; later changes to it do not apply).
    dt : time step; ``None`` gives ``t_c / 50`` with ``t_c = pi sqrt(m_eff,min / kn)``.
        A step above the stability limit (``sim.dt_limit``) raises ``ValueError``
        unless ``force_dt=True``.
    skin : Verlet skin of the neighbour list; ``None`` gives ``0.1 <d>``.
    finder : candidate-pair search, ``"grid"`` (cell list, default) or ``"bvh"`` (parry).
    threads : worker threads (``None``: ``RAYON_NUM_THREADS`` / all cores).
    max_overlap : overlap, as a fraction of the smaller radius, beyond which a run
        stops with `granrs.InstabilityError`; a disk that moves more than
        ``max_overlap * R_min`` in one step (``R_min``: the smallest radius) stops it
        too, since a collision at that speed is not resolved.
    disable_skips : names of the work-saving skips to turn off, for checking and
        measuring them (the results are the same, bit for bit): ``"friction"`` (a
        frictionless scene runs the normal-only kernel: no history, no torques),
        ``"gravity"`` (no weight pass without gravity), ``"fixed"`` (fixed disks are
        not integrated), ``"rebuild"`` (the neighbour list is rebuilt only when a disk
        has moved half the skin; off: every step). ``True`` turns all off.
    parallel_min_pairs : below this many candidate pairs the step stays on one
        thread, where handing work between threads costs more than it saves
        (``None``: 32768, about 16,000 disks of a dense pile: on a 2-core Xeon VM,
        two threads were slower than one at 7,520 disks and 1.2x faster at 15,040).
        Results do not depend on it, bit for bit; 0 runs every scene in parallel
        when ``threads`` is above 1.
    parallel_min_disks : the same for the integrator's passes outside ``run`` (a
        relaxation's steps), in free disks (``None``: 16384).
    sort : keep the disks in the engine's own spatial order (default). The engine
        stores its arrays with neighbours in space next to each other in memory
        (fixed disks first, then the free ones along a Z-order curve of cells about a
        disk wide, sorted again every 1,000 steps if a disk changed cell), which keeps
        the cost per disk flat however the scene is numbered. It never shows: every
        array and disk id in and out is in the given numbering. As the order is a
        function of the geometry, the same scene in any numbering gives the same
        results, bit for bit. ``False`` keeps the given order as the engine's (the
        summation order then follows the numbering; slower for a scene not numbered
        in space).
    sleep : put disks at rest to sleep (default ``None``: none sleeps). ``True`` or a
        dict of thresholds (``force``, ``velocity`` in the units of `relax`'s
        tolerances, ``window`` in steps, ``wake``; missing keys from
        `SLEEP_DEFAULTS`): a free disk whose ``|F|``, ``|τ|/R`` stay below ``force``
        and ``|v|``, ``|ω| R`` below ``velocity`` for ``window`` consecutive steps is
        stopped and no longer integrated; pairs of disks at rest keep their force;
        a sleeping disk wakes when its force exceeds ``wake``, when an awake disk
        touches it (a contact forms), or when it is changed from outside (and, with
        ``wake_sliding``, when a contact of it with an awake disk comes to 95% of the
        Coulomb bound). This is an approximation (the motion of disks below the thresholds is set to zero); a
        sleeping run is serial, and bit-identical for any thread count and
        numbering. ``disable_skips=["sleep"]`` turns it off.

    Examples
    --------
    >>> import granrs
    >>> scene = granrs.Scene(width=10.0, gravity=0.0, mu=0.0, damping_ratio=0.0)
    >>> _ = scene.add_disks([2.0, 4.0], [0.0, 0.0], 0.5)
    >>> sim = granrs.Simulation(scene)
    >>> sim.set_velocities([[1.0, 0.0], [-1.0, 0.0]])
    >>> sim.run(2000)
    >>> bool(sim.velocities[0, 0] < 0)   # they bounced
    True
    """

    def __init__(
        self,
        scene: Scene,
        dt: float | None = None,
        *,
        force_dt: bool = False,
        skin: float | None = None,
        finder: str = "grid",
        threads: int | None = None,
        max_overlap: float = 0.25,
        disable_skips: Iterable[str] | bool = (),
        parallel_min_pairs: int | None = None,
        parallel_min_disks: int | None = None,
        sort: bool = True,
        sleep: bool | dict | None = None,
    ) -> None:
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a granrs.Scene, got {type(scene).__name__}")
        options = {
            "dt": dt, "force_dt": bool(force_dt), "skin": skin, "finder": finder,
            "threads": threads, "max_overlap": float(max_overlap),
            "disable_skips": _skip_names(disable_skips),
            "parallel_min_pairs": _threshold("parallel_min_pairs", parallel_min_pairs),
            "parallel_min_disks": _threshold("parallel_min_disks", parallel_min_disks),
            "sort": bool(sort),
            "sleep": _sleep_option(sleep, SLEEP_DEFAULTS),
        }
        self._engine = _granrs.Engine(scene, options)
        if not (self._engine.dt_limit > 0 and self._engine.dt > 0):
            # masses or stiffnesses so extreme (subnormal) that no contact has a time scale
            raise ValueError(f"the two-body stability limit is {self._engine.dt_limit!r} and the step "
                             f"{self._engine.dt!r}: the disks' masses and the stiffness (kn = "
                             f"{scene.params.get('kn')!r}) give no contact time > 0")
        self._warn_packing_limit()
        #: Free-form JSON-serialisable notes (e.g. how a sample was prepared); saved with the simulation.
        self.metadata: dict = {}

    @classmethod
    def _around(cls, engine: _granrs.Engine, metadata: dict) -> "Simulation":
        """A `Simulation` around ``engine`` (a copy of ``metadata``): how copies and
        loaded files are made; the engine carries everything else."""
        new = cls.__new__(cls)
        new._engine = engine
        new.metadata = json.loads(json.dumps(metadata))
        return new

    # --- state -----------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """(N, 2) array of centres: columns x (wrapped into [0, width)), z."""
        return self._engine.positions

    @property
    def velocities(self) -> np.ndarray:
        """(N, 2) array of velocities (vx, vz)."""
        return self._engine.velocities

    @property
    def omega(self) -> np.ndarray:
        """(N,) angular velocities (counter-clockwise in the x–z plane positive)."""
        return self._engine.omega

    @property
    def radius(self) -> np.ndarray:
        return self._engine.radius

    @property
    def mass(self) -> np.ndarray:
        return self._engine.mass

    @property
    def fixed(self) -> np.ndarray:
        return self._engine.fixed

    @property
    def time(self) -> float:
        return self._engine.time

    @property
    def step_count(self) -> int:
        return self._engine.step_count

    @property
    def dt(self) -> float:
        """The time step in use."""
        return self._engine.dt

    @dt.setter
    def dt(self, value: float) -> None:
        self._engine.dt = float(value)
        self._warn_packing_limit()

    def _warn_packing_limit(self) -> None:
        ratio = self.dt / self.dt_limit
        if ratio > PACKING_LIMIT_FRACTION:
            warnings.warn(
                f"dt = {self.dt:.4g} is {ratio:.2f} of the two-body stability limit {self.dt_limit:.4g}: a "
                f"dense packing, stiffer than one contact, is unstable above about {PACKING_LIMIT_FRACTION} of it "
                "(measured thresholds 0.55-0.8, benches/stress_long.py); runs may rattle and relax() may not "
                "converge", RuntimeWarning, stacklevel=3)

    @property
    def dt_limit(self) -> float:
        """Stability limit of velocity Verlet for the stiffest two-body contact."""
        return self._engine.dt_limit

    @property
    def contact_time(self) -> float:
        """Shortest contact time t_c = pi sqrt(m_eff,min / kn)."""
        return self._engine.contact_time

    @property
    def width(self) -> float:
        return self._engine.width

    @property
    def gravity(self) -> float:
        return self._engine.gravity

    @property
    def params(self) -> dict:
        """Scene parameters (width, gravity, kn, kt, mu, damping_ratio, density, clamp_normal, mu_fixed)."""
        return self._engine.params

    @property
    def options(self) -> dict:
        """The engine options in use (``dt`` the step in use, ``skin`` the skin in use),
        as `Simulation` takes them."""
        return self._engine.options

    @property
    def n_disks(self) -> int:
        return self._engine.n_disks

    def __len__(self) -> int:
        return self.n_disks

    @property
    def mean_diameter(self) -> float:
        """<d>: mean diameter of the free disks."""
        return self._engine.mean_diameter

    @property
    def threads(self) -> int:
        return self._engine.threads

    @property
    def neighbor_rebuilds(self) -> int:
        """How many times the neighbour list has been built (1 after construction)."""
        return self._engine.rebuilds

    @property
    def resorts(self) -> int:
        """How many times the engine sorted its disks again into its spatial order
        while running (every 1,000 steps at most, when a disk changed cell; see
        ``sort``). Invisible in the results' numbering."""
        return self._engine.sort_count

    @property
    def sleep(self) -> dict | None:
        """The sleeping thresholds in use (see ``sleep`` of `Simulation`), or None."""
        return self._engine.sleep

    def set_sleep(self, sleep: bool | dict | None) -> None:
        """Sets the sleeping thresholds (as ``sleep`` of `Simulation`); ``None`` or
        ``False`` wakes every disk and stops sleeping."""
        self._engine.set_sleep(_sleep_option(sleep, SLEEP_DEFAULTS))

    @property
    def asleep(self) -> np.ndarray:
        """(N,) whether each disk is asleep now."""
        return self._engine.asleep

    @property
    def run_stats(self) -> dict:
        """What the engine integrated and evaluated since it was made: ``steps``,
        ``awake_disk_steps`` (free disks integrated, summed over the steps),
        ``pair_evals`` and ``pairs_per_step`` (pairs evaluated), ``sleeps`` and
        ``wakes`` (disks that went to sleep and woke), and ``asleep`` (disks asleep
        now). Without sleeping every free disk is awake and every pair evaluated."""
        return dict(self._engine.sleep_counters)

    @property
    def memory_bytes(self) -> int:
        """Bytes the engine holds for this simulation's state (per-disk and per-pair
        arrays at their allocated size, neighbour list included). After its first
        run the engine also keeps a rollback copy of about the same size (a chunk
        that goes numerically wrong is undone from it), not counted here."""
        return self._engine.memory_bytes

    def set_velocities(self, v) -> None:
        """Sets all velocities from an (N, 2) array (fixed disks must get 0)."""
        self._engine.set_velocities(np.ascontiguousarray(v, dtype=np.float64).reshape(-1, 2))

    def set_omega(self, w) -> None:
        """Sets all angular velocities from an (N,) array."""
        self._engine.set_omega(np.ascontiguousarray(np.broadcast_to(np.asarray(w, float), (self.n_disks,))))

    def add_disks(self, x, z, radius, mass=None, fixed=False) -> np.ndarray:
        """Adds disks at rest to the running simulation (e.g. for sequential
        deposition); returns their indices. Existing disks keep their indices and
        contact history. ``mass=None`` gives ``density * pi * r**2``."""
        x, z, radius, mass_a, fixed_a = disk_arrays(x, z, radius, mass, fixed)
        first = self._engine.add_disks(x, z, radius, mass_a, fixed_a)
        return np.arange(first, first + len(x), dtype=np.int64)

    def apply_force(self, ids, fx, fz, ramp_time: float = 0.0) -> None:
        """Constant external force on disks ``ids`` (added to gravity), raised linearly
        from 0 over ``ramp_time`` starting now; replaces an earlier load on the same
        disks. ``fx``/``fz`` are scalars or one value per id. A zero force removes the load."""
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        fx, fz = per_item("fx", fx, ids.shape), per_item("fz", fz, ids.shape)
        self._engine.apply_force(np.ascontiguousarray(ids), fx, fz, float(ramp_time))

    def external_forces(self) -> np.ndarray:
        """(N, 2) external forces at the current time (ramps applied)."""
        return self._engine.external_forces()

    def net_forces(self) -> np.ndarray:
        """(N, 2) net force on each disk: contacts + gravity + external loads."""
        return self._engine.net_forces()

    def net_torques(self) -> np.ndarray:
        return self._engine.net_torques()

    def energies(self) -> dict:
        """Kinetic, elastic (springs) and gravitational potential energy."""
        e = self._engine
        return {"kinetic": e.kinetic_energy(), "elastic": e.elastic_energy(), "potential": e.potential_energy()}

    # --- running ---------------------------------------------------------------------
    def run(self, steps: int, progress: bool | None = None) -> None:
        """Advances ``steps`` steps. ``progress=True`` shows a tqdm bar (``None``:
        only on an interactive terminal).

        Raises `granrs.InstabilityError` (naming the step and the disk) if the run
        goes numerically wrong — an overlap or a one-step move beyond the bounds, a
        non-finite state, or a chunk (about 0.1 s of work, at least
        200 steps where those take up to 2.5 s) that gains more than a
        quarter of the energy in play beyond the work of the loads; the state is
        then that before the failing chunk.
        """
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps = {steps}: must be >= 0")
        bar = progress_bar(progress, steps, "run", "step")
        try:
            cb = None
            if bar is not None:
                def cb(done, total):
                    bar.n = done
                    bar.refresh()
            self._engine.run(steps, cb)
        finally:
            if bar is not None:
                bar.close()

    def relax(
        self,
        tol_force: float = 1e-4,
        tol_velocity: float = 1e-5,
        max_steps: int = 10_000_000,
        *,
        method: str = "fire",
        alpha: float = 0.3,
        check_every: int = 10,
        hold: int = 3,
        fire_dt_max: float = 2.0,
        fire: dict | None = None,
        trace: bool = False,
        sleep: bool | dict = False,
        progress: bool | None = None,
    ) -> dict:
        """Runs to the numerically static state.

        Stops when, over the free disks, ``max |F| < tol_force <m> g`` and
        ``max |v| < tol_velocity sqrt(g <d>)`` (and likewise ``|τ|/R`` and ``|ω| R``),
        on ``hold`` consecutive checks ``check_every`` steps apart, with every ramped
        load fully applied.

        ``method``: ``"fire"`` (default; the FIRE quench of Bitzek et al. 2006, step up
        to ``fire_dt_max * dt``), ``"fire2"`` (FIRE 2.0 of Guénolé et al. 2020: mixing
        inside the step, half a step back on ``P <= 0``, an initial delay, a smallest
        step), ``"local"`` (Cundall's local damping with ``alpha``) or ``"viscous"``
        (contact dashpots only). Each reaches a slightly different static packing.
        ``fire``: FIRE parameters over the method's recommended ones (keys
        ``dt_max_factor``, ``n_min``, ``f_inc``, ``f_dec``, ``alpha_start``, ``f_alpha``,
        ``dt_min_factor``, ``half_step_back``, ``initial_delay``, ``stop_uphill``, ``per_disk_mixing``; steps in units of
        ``dt``); ``dt_max_factor`` defaults to ``fire_dt_max``.

        ``sleep``: put disks at rest to sleep during the relaxation (``True`` or a dict
        over `RELAX_SLEEP_DEFAULTS`): stage ``s`` has the force threshold ``t_s``
        (``stages``, decreasing, then ``tol_force`` last) and the speed threshold
        ``t_s tol_velocity / tol_force``; a disk sleeps below ``sleep_fraction`` of both
        for ``window`` steps and wakes above ``wake_fraction`` of the force threshold
        (and, with ``wake_sliding``, when a contact of it with an awake disk comes to
        95% of the Coulomb bound);
        the next stage starts at the first check at which every free disk is below the
        stage's thresholds. The criterion is checked on every disk, asleep or not;
        the simulation's own thresholds (``sleep`` of `Simulation`) are restored at
        the end. An approximation, see `Simulation`.

        Returns a dict: steps, converged, max_force, max_torque, max_velocity,
        max_omega (in the tolerance units), method, rebuilds, restarts (FIRE's
        ``P <= 0`` events), awake_disk_steps, pair_evals, pairs_per_step, sleeps,
        wakes (see `run_stats`), wall_s; with ``trace``, also ``trace``: a dict of arrays,
        one entry per check (step, time, dt_factor, alpha, restarts and the four
        residuals).
        """
        bar = progress_bar(progress, None, f"relax ({method})", "step")
        try:
            cb = None
            if bar is not None:
                def cb(steps, f, v):
                    bar.n = steps
                    bar.set_postfix_str(f"max|F|={f:.1e} max|v|={v:.1e}", refresh=True)
            return dict(self._engine.relax(
                tol_force=float(tol_force), tol_velocity=float(tol_velocity), max_steps=int(max_steps),
                method=method, alpha=float(alpha), check_every=int(check_every), hold=int(hold),
                fire_dt_max=float(fire_dt_max), fire=None if fire is None else dict(fire), trace=bool(trace),
                sleep=_sleep_option(sleep, RELAX_SLEEP_DEFAULTS), progress=cb,
            ))
        finally:
            if bar is not None:
                bar.close()

    # --- contacts ----------------------------------------------------------------------
    def contact_arrays(self) -> dict[str, np.ndarray]:
        """The touching pairs as a dict of 1-D NumPy arrays (columns of `contacts`)."""
        return self._engine.contact_arrays()

    def contacts(self):
        """The touching pairs (i < j) as a polars DataFrame.

        Columns: ``i, j, fx, fz`` (force exerted BY j ON i, dashpot included),
        ``fn, ft`` (normal / tangential components along ``n`` and ``t = (-nz, nx)``),
        ``overlap``, ``nx, nz`` (``n`` points from j to i), ``xi`` (tangential spring
        history) and ``sliding``. Pairs of two fixed disks are not contacts. Before any
        step the forces are those of the positions and velocities as given, with
        zero history.
        """
        import polars as pl

        return pl.DataFrame(self.contact_arrays())

    # --- copies and files ------------------------------------------------------------------
    def copy(self) -> "Simulation":
        """An independent deep copy (contact history included)."""
        return self._around(self._engine.copy(), self.metadata)

    __copy__ = copy

    def with_options(
        self,
        *,
        skin: float | None = None,
        finder: str | None = None,
        threads: int | None = None,
        max_overlap: float | None = None,
    ) -> "Simulation":
        """A new simulation in the same state (positions, velocities, contact history,
        loads, time, step and metadata) with other engine options; ``None`` keeps the
        current value of that option. The step ``dt`` is kept as it is.

        The neighbour list is built afresh for the new ``skin``/``finder``: the
        contacts and their forces are the same, so a run continues as the original
        would, up to the order in which pair forces are summed.

        >>> import granrs
        >>> scene = granrs.Scene(width=10.0, gravity=0.0, mu=0.0)
        >>> _ = scene.add_disks([4.0, 5.9], [0.0, 0.0], 1.0)
        >>> sim = granrs.Simulation(scene)
        >>> wide = sim.with_options(skin=0.5)
        >>> wide.skin, bool((wide.positions == sim.positions).all())
        (0.5, True)
        """
        if threads is not None:
            threads = _threshold("threads", threads)
        engine = self._engine.with_options(skin=None if skin is None else float(skin), finder=finder, threads=threads,
                                           max_overlap=None if max_overlap is None else float(max_overlap))
        return self._around(engine, self.metadata)

    def with_friction(self, mu: float, mu_fixed: float | None = None) -> "Simulation":
        """A new simulation in the same state (positions, velocities, contact history,
        loads, time, step and metadata) with Coulomb coefficient ``mu`` between free
        disks and ``mu_fixed`` against fixed ones (``None``: ``mu``), e.g. to deposit
        at one friction and relax at another. A tangential spring beyond the new bound
        is clamped to it at the next step, as the contact law clamps any spring.

        >>> import granrs
        >>> scene = granrs.Scene(width=10.0, gravity=0.0, mu=0.5)
        >>> _ = scene.add_disks([4.0, 5.9], [0.0, 0.0], 1.0)
        >>> granrs.Simulation(scene).with_friction(0.2).params["mu"]
        0.2
        """
        for name, value in (("mu", mu), ("mu_fixed", mu_fixed)):
            if value is None and name == "mu_fixed":
                continue
            try:
                ok = math.isfinite(float(value)) and float(value) >= 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"{name} = {value!r}: must be a finite number >= 0")
        state = self._engine.to_state()
        state["params"] = {**state["params"], "mu": float(mu),
                           "mu_fixed": None if mu_fixed is None else float(mu_fixed)}
        return self._around(_granrs.Engine.from_state(state), self.metadata)

    @property
    def skin(self) -> float:
        """Verlet skin of the neighbour list (a length)."""
        return self._engine.skin

    def __deepcopy__(self, memo) -> "Simulation":
        return self.copy()

    def save(self, path: str | os.PathLike) -> None:
        """Saves everything needed to continue bit-identically to one ``.npz`` file
        (scene, options, state, contact history, loads, time, metadata), written
        atomically."""
        state = self._engine.to_state()
        arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
        engine = {k: v for k, v in state.items() if k not in arrays}
        meta = {"format": "granrs.Simulation", "version": SAVE_FORMAT_VERSION, "engine": engine,
                "metadata": self.metadata}
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        with atomic_write(path) as fh:
            np.savez_compressed(fh, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Simulation":
        """Loads a simulation written by `save` (this version's files, and those of
        versions 1 and 2); it continues bit-identically. A truncated or corrupt file, one of another
        version, or one whose values do not fit its scene (a disk id out of range, a
        load on a fixed disk, ...) raises ``ValueError`` naming the file and the field;
        nothing is half-loaded."""
        path = Path(path)
        data = read_npz(path, "granrs save file")   # ValueError naming the file, or FileNotFoundError
        try:
            if "meta" not in data:
                raise KeyError("meta")
            meta = json.loads(bytes(data.pop("meta")).decode())
            if not isinstance(meta, dict) or meta.get("format") != "granrs.Simulation":
                raise ValueError("meta: not a granrs.Simulation file")
            version = meta.get("version")
            if version not in _READS or isinstance(version, bool):
                raise ValueError(f"save format version {version!r}; this granrs reads versions "
                                 f"{', '.join(map(str, _READS))}")
            metadata = meta.get("metadata", {})
            if not isinstance(metadata, dict):
                raise ValueError(f"metadata: a {type(metadata).__name__}, expected a JSON object")
            if version == 1:
                state = _state_v1(meta, data)
            else:
                if not isinstance(meta.get("engine"), dict):
                    raise ValueError("engine: missing or not a JSON object")
                state = {**meta["engine"], **data}
            _check_state(state)
            engine = _granrs.Engine.from_state(state)
        except (KeyError, TypeError, AttributeError, json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
            raise ValueError(f"{path}: incomplete or corrupt granrs save file ({type(e).__name__}: {e})") from None
        except (ValueError, OverflowError) as e:
            raise ValueError(f"{path}: {e}") from None
        return cls._around(engine, metadata)

    def __repr__(self) -> str:
        return (f"Simulation(n_disks={self.n_disks}, width={self.width:g}, dt={self.dt:.3g}, "
                f"time={self.time:.4g}, steps={self.step_count})")


def _state_v1(meta: dict, data: dict) -> dict:
    """The engine state (`Engine.from_state`) of a version 1 save file: the scene's
    parameters and arrays, the options and the state arrays, stored apart."""
    state = {f"{k}": data[f"state_{k}"] for k in _V1_STATE_KEYS}
    state["load_force"] = state["load_force"].reshape(-1, 2)
    state.update(radius=data["scene_radius"], mass=data["scene_mass"], fixed=data["scene_fixed"])
    state.update(format="granrs.Engine", version=2, params=meta["scene"], options=meta["options"],
                 time=meta["time"], step=meta["step"], forces_stale=meta["forces_stale"])
    return state


#: The arrays of an engine state and the kind of number each holds ("f": floats, "i":
#: integers, "b": booleans), with the number of columns of the 2-D ones.
_STATE_ARRAYS = {
    "positions": ("f", 2), "velocities": ("f", 2), "force": ("f", 2), "load_force": ("f", 2),
    "omega": ("f", 1), "torque": ("f", 1), "radius": ("f", 1), "mass": ("f", 1), "history_xi": ("f", 1),
    "load_t0": ("f", 1), "load_ramp": ("f", 1), "fixed": ("b", 1), "history_i": ("i", 1), "history_j": ("i", 1),
    "load_disk": ("i", 1), "order": ("i", 1),
}


def _check_state(state: dict) -> None:
    """What `Engine.from_state` does not check of a save file's state: each array's kind
    of number and shape, forces, torques and time finite, and no contact pair twice
    (``ValueError`` naming the field). The arrays are cast to the engine's types here
    (float64, int64, bool), exactly: a value that does not fit is refused."""
    for name, (kind, ndim) in _STATE_ARRAYS.items():
        if name not in state or (name == "order" and state[name] is None):
            continue
        a = state[name]
        if not isinstance(a, np.ndarray):
            raise ValueError(f"{name}: a {type(a).__name__}, expected an array")
        ok = {"f": a.dtype.kind == "f", "i": a.dtype.kind in "iu", "b": a.dtype.kind == "b"}[kind]
        # An empty array (no loads, no history) may come back as float64 from any writer.
        if not ok and not (a.size == 0 and a.dtype.kind in "fiub"):
            raise ValueError(f"{name}: an array of {a.dtype}, expected "
                             f"{ {'f': 'floats', 'i': 'integers', 'b': 'booleans'}[kind]}")
        if ndim == 2 and not (a.ndim == 2 and a.shape[1] == 2) and not (a.size == 0):
            raise ValueError(f"{name}: shape {a.shape}, expected (n, 2)")
        if ndim == 1 and a.ndim != 1:
            raise ValueError(f"{name}: shape {a.shape}, expected a 1-D array")
        target = {"f": np.float64, "i": np.int64, "b": np.bool_}[kind]
        if kind == "i" and a.dtype.kind == "u" and a.size and int(a.max()) > np.iinfo(np.int64).max:
            raise ValueError(f"{name}: a value {int(a.max())} too large for a disk id")
        b = np.ascontiguousarray(a.astype(target)).reshape((-1, 2) if ndim == 2 else (-1,))
        state[name] = b
    for name in ("force", "torque"):
        if name in state and not np.all(np.isfinite(state[name])):
            k = int(np.argmin(np.isfinite(state[name]).reshape(len(state[name]), -1).all(axis=1)))
            raise ValueError(f"{name}[{k}] = {state[name][k]}: must be finite")
    for group, keys in (("params", ("width", "gravity", "kn", "kt", "mu", "damping_ratio", "density", "mu_fixed")),
                        ("options", ("dt", "skin", "max_overlap", "threads", "parallel_min_pairs",
                                     "parallel_min_disks"))):
        d = state.get(group)
        for k in keys if isinstance(d, dict) else ():
            if isinstance(d.get(k), bool):
                raise ValueError(f"{group}.{k} = {d[k]!r}: a number, not true or false")
    t = state.get("time", 0.0)
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise ValueError(f"time = {t!r}: must be a finite number")
    step = state.get("step", 0)
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise ValueError(f"step = {step!r}: must be an integer >= 0")
    if "history_i" in state and "history_j" in state and len(state["history_i"]) == len(state["history_j"]):
        pairs = np.stack([state["history_i"], state["history_j"]], axis=1)
        if len(pairs):
            uniq, first, counts = np.unique(pairs, axis=0, return_index=True, return_counts=True)
            if np.any(counts > 1):
                k = int(first[np.argmax(counts > 1)])
                raise ValueError(f"history_i[{k}], history_j[{k}] = ({pairs[k, 0]}, {pairs[k, 1]}): the pair "
                                 f"appears {int(counts.max())} times (each contact once)")
