"""The preparation of a sample: floor, sequential
deposition, relaxation to the static unloaded state, and its report. Ties the
floor, deposition and report rooms together; its defaults are the paper's
(`granrs.protocol.paper`)."""

from __future__ import annotations

import time as _time

import numpy as np

from .. import _granrs
from .._scene import Scene
from .._util import check_count, check_positive, progress_bar
from ..simulation import RELAX_SLEEP_DEFAULTS, SLEEP_DEFAULTS, Simulation, _sleep_option
from .deposit import check_deposition, deposit
from .floor import make_floor
from .paper import PAPER, paper_density, radii_range
from .report import sample_report

__all__ = ["prepare_sample", "SAMPLE_SLEEP"]

#: How `prepare_sample` sleeps by default: not in the deposition, and in the final
#: relaxation with thresholds tightened in stages (10^-1, 10^-2, 10^-3 <m>g, then the
#: tolerance), a disk falling asleep below 0.05 of a stage's thresholds. Measured on
#: 20 seeds of a 1,200-grain pile (docs: Cost of the protocol, "What sleeping changes
#: in the samples"): a third of the relaxation's disk-steps, and every statistic of
#: the samples within a quarter of its seed-to-seed spread of the plain preparation.
#: ``sleep=False`` gives the preparation without sleeping (the bits of version 2 of
#: the protocol).
SAMPLE_SLEEP: dict = {"deposit": None, "relax": {"stages": [1e-1, 1e-2, 1e-3], "sleep_fraction": 0.05}}


def prepare_sample(
    seed: int = 0,
    n_bulk: int = PAPER["n_bulk"],
    n_floor: int = PAPER["n_floor"],
    *,
    r_max: float = PAPER["r_max"],
    r_min: float | None = None,
    floor_radius_range: tuple[float, float] | None = None,
    floor_gap: tuple[float, float] = PAPER["floor_gap"],
    gravity: float = PAPER["gravity"],
    kn: float = PAPER["kn"],
    kt: float | None = None,
    mu: float = PAPER["mu"],
    damping_ratio: float = PAPER["damping_ratio"],
    density: float | None = None,
    mu_fixed: float | None = None,
    dt: float | None = None,
    deposit_dt_factor: float = 2.0,
    release: str = "surface",
    feed: str = "layer",
    drop_gap: float | None = None,
    rain_rate: float | None = None,
    clear_fraction: float | None = None,
    mu_dep: float | None = None,
    tol_force: float = 1e-4,
    tol_velocity: float = 1e-5,
    relax_method: str = "fire",
    max_relax_steps: int = 2_000_000,
    threads: int | None = None,
    sleep: bool | dict | None = SAMPLE_SLEEP,
    progress: bool | None = True,
) -> Simulation:
    """The relaxed, unloaded sample of the paper's protocol, as a `granrs.Simulation`.

    Lays the floor (`make_floor`), deposits ``n_bulk`` grains with radii uniform in
    ``(r_min, r_max)`` (`deposit`) and relaxes to the numerically static state
    (``sim.relax(tol_force, tol_velocity, method=relax_method)``). Everything random
    comes from ``numpy.random.default_rng(seed)``: the same seed gives the same
    sample, bit for bit.

    Defaults are the paper's (`granrs.protocol.PAPER`, units ``<m> = g = R_max = 1``):
    ``r_min = r_max / 2``, ``kn = 1.5e4``, ``kt = 0.5 kn``, ``mu = 0.5``, critical normal
    damping, and ``density = paper_density(r_min, r_max)`` (expected bulk mass 1).

    Parameters
    ----------
    seed : seed of the NumPy generator (floor radii and gaps, bulk radii, drop positions).
    n_bulk, n_floor : numbers of bulk grains and floor disks (the width follows from the floor).
    r_max, r_min : bulk radii range (length unit; ``r_min`` defaults to ``r_max / 2``).
    floor_radius_range : floor radii range, default ``(1.2 r_min, r_max)``.
    floor_gap : floor gaps range in units of ``r_min`` (see `make_floor`).
    gravity, kn, kt, mu, damping_ratio, density, mu_fixed : the `granrs.Scene`
        parameters (``kt`` defaults to ``0.5 kn``; ``mu_fixed``, the friction between
        grains and floor, to ``mu``).
    dt : step of the finished sample (default ``t_c / 50``, the engine's).
    deposit_dt_factor : deposition step in units of ``t_c / 50`` of the lightest possible pair.
    release, feed, drop_gap, rain_rate, clear_fraction : the deposition (`deposit`):
        where grains are released (``"surface"``, ``"pile"``, ``"system"``) and how
        they go in (``"layer"``, ``"single"``, ``"rain"`` at ``rain_rate``); the
        defaults are layers released ``0.05 <d>`` above the surface under each grain.
    mu_dep : friction coefficient during the deposition (grains and floor alike;
        default ``mu``); ``mu`` and ``mu_fixed`` are set before the final relaxation.
    tol_force, tol_velocity, relax_method, max_relax_steps : the final relaxation
        (`granrs.Simulation.relax`); loads on this sample reuse them by default.
    threads : engine threads (``None``: ``RAYON_NUM_THREADS`` / all cores).
    sleep : put disks at rest to sleep (an approximation; see `granrs.Simulation`).
        Default `SAMPLE_SLEEP`: in the final relaxation only, with staged thresholds.
        A dict with ``"deposit"`` (thresholds of `Simulation`'s ``sleep``, or None)
        and ``"relax"`` (``relax``'s ``sleep``, or None) chooses each; ``True`` sleeps
        in the deposition (`granrs.simulation.SLEEP_DEFAULTS`) and in the final
        relaxation (`granrs.simulation.RELAX_SLEEP_DEFAULTS`); ``False`` or ``None``
        never (the bits of a preparation without sleeping). The sample returned does
        not sleep.
    progress : show tqdm bars.

    Notes
    -----
    The sample report (`sample_report` plus timings and the deposition counters) is
    stored in ``sim.metadata["sample"]``; print it with
    ``print(granrs.format_report(sim.metadata["sample"]))``. ``progress`` shows a
    tqdm bar (grains inserted, then the relaxation).

    Examples
    --------
    >>> import granrs
    >>> sim = granrs.prepare_sample(seed=0, n_bulk=300, n_floor=24, progress=False)
    >>> rep = sim.metadata["sample"]
    >>> rep["n_bulk"], rep["n_floor"], rep["converged"]
    (300, 24, True)
    """
    w_start, c_start = _time.perf_counter(), _time.process_time()
    n_bulk = check_count("n_bulk", n_bulk, 1)
    n_floor = check_count("n_floor", n_floor, 2)
    r_min, r_max = radii_range(r_min, r_max)
    gravity = check_positive("gravity", gravity)       # deposition needs it along -z
    kt = PAPER["kt_ratio"] * kn if kt is None else kt
    density = paper_density(r_min, r_max) if density is None else check_positive("density", density)
    check_deposition(release, feed, drop_gap, rain_rate, clear_fraction)
    if mu_dep is not None and not (np.isfinite(mu_dep) and mu_dep >= 0):
        raise ValueError(f"mu_dep = {mu_dep!r}: must be a finite friction coefficient >= 0")
    if sleep is True:
        sleep_dep, sleep_relax = dict(SLEEP_DEFAULTS), dict(RELAX_SLEEP_DEFAULTS)
    elif isinstance(sleep, dict):
        unknown = set(sleep) - {"deposit", "relax"}
        if unknown:
            raise ValueError(f"sleep: unknown keys {sorted(unknown)}; expected 'deposit' and 'relax'")
        sleep_dep = _sleep_option(sleep.get("deposit"), SLEEP_DEFAULTS, "sleep['deposit']")
        sleep_relax = _sleep_option(sleep.get("relax"), RELAX_SLEEP_DEFAULTS, "sleep['relax']")
    elif sleep is False or sleep is None:
        sleep_dep = sleep_relax = None
    else:
        raise TypeError(f"sleep = {sleep!r}: expected True, False, None or a dict with 'deposit' and 'relax'")
    try:
        rng = np.random.default_rng(seed)
    except (TypeError, ValueError) as e:
        raise ValueError(f"seed = {seed!r}: expected an integer >= 0 (or a seed numpy.random.default_rng "
                         f"takes): {e}") from None
    floor = make_floor(n_floor, r_min=r_min, r_max=r_max, radius_range=floor_radius_range,
                       floor_gap=floor_gap, rng=rng)
    radii = rng.uniform(r_min, r_max, n_bulk)
    dep_mu, dep_mu_fixed = (mu, mu_fixed) if mu_dep is None else (float(mu_dep), float(mu_dep))
    scene = Scene(width=floor.width, gravity=gravity, kn=kn, kt=kt, mu=dep_mu,
                  damping_ratio=damping_ratio, density=density, mu_fixed=dep_mu_fixed)
    scene.add_disks(floor.x, np.zeros(n_floor), floor.radius, fixed=True)
    # The skin follows the bulk grains, not the floor (the scene has no free disk yet).
    sim = Simulation(scene, dt=None, skin=0.1 * (r_min + r_max), threads=threads, sleep=sleep_dep)
    # The deposition step: a multiple of t_c / 50 for the lightest pair the radii allow
    # (so that it stays valid whatever grains come in).
    m_min = float(_granrs.disk_masses(density, np.array([r_min]))[0])
    t_c = _granrs.contact_time(kn, m_min, m_min)
    deposit_dt_factor = check_positive("deposit_dt_factor", deposit_dt_factor)
    if deposit_dt_factor > 5:
        raise ValueError(f"deposit_dt_factor = {deposit_dt_factor}: at most 5 (a step of t_c / 10)")
    sim.dt = deposit_dt_factor * t_c / 50
    w_floor = _time.perf_counter()
    bar = progress_bar(bool(progress), n_bulk, "deposit", "disk")
    try:
        dep = deposit(sim, radii, rng, release=release, feed=feed, drop_gap=drop_gap, rain_rate=rain_rate,
                      clear_fraction=clear_fraction, bar=bar)
    finally:
        if bar is not None:
            bar.close()
    dep_stats = sim.run_stats   # before with_friction, which makes a new engine
    if mu_dep is not None:
        sim = sim.with_friction(mu, mu_fixed)
    # From here on, the step of the finished scene: t_c / 50 of its lightest pair
    # (the engine's default), or the user's.
    sim.dt = sim.contact_time / 50 if dt is None else float(dt)
    w_dep, c_dep = _time.perf_counter(), _time.process_time()
    sim.set_sleep(None)
    info = sim.relax(tol_force=tol_force, tol_velocity=tol_velocity, max_steps=max_relax_steps,
                     method=relax_method, progress=bool(progress),
                     **({} if sleep_relax is None else {"sleep": sleep_relax}))
    w_relax, c_relax = _time.perf_counter(), _time.process_time()
    rep = sample_report(sim, info)
    rep.update({
        "seed": int(seed) if isinstance(seed, (int, np.integer)) else repr(seed),
        "layers": dep["layers"],
        "deposition_steps": dep["steps"],
        "deposition_time": dep["time"],
        "relax_method": relax_method,
        "deposit_dt": deposit_dt_factor * t_c / 50,
        "clear_fraction": 0.9 if clear_fraction is None and feed == "layer" else clear_fraction,
        "release": release,
        "feed": feed,
        "drop_gap": dep["drop_gap"],
        "rain_rate": rain_rate,
        "mu_dep": mu if mu_dep is None else float(mu_dep),
        "impact_speed_mean": dep["impact_speed_mean"],
        "impact_speed_max": dep["impact_speed_max"],
        "tol_force": tol_force,
        "tol_velocity": tol_velocity,
        "sleep": {"deposit": sleep_dep, "relax": sleep_relax},
        "deposition_awake_disk_steps": dep_stats["awake_disk_steps"],
        "deposition_pair_evals": dep_stats["pair_evals"],
        "relax_awake_disk_steps": info["awake_disk_steps"],
        "floor_gap_min_rel": float(floor.gaps.min() / r_min),
        "floor_gap_max_rel": float(floor.gaps.max() / r_min),
        "r_min": r_min,
        "r_max": r_max,
        "density": density,
        "timings": {"floor_s": w_floor - w_start, "deposition_s": w_dep - w_floor,
                    "relaxation_s": w_relax - w_dep, "report_s": _time.perf_counter() - w_relax,
                    "deposition_cpu_s": c_dep - c_start, "relaxation_cpu_s": c_relax - c_dep},
        "wall_s": _time.perf_counter() - w_start,
        "cpu_s": _time.process_time() - c_start,
    })
    sim.metadata["sample"] = rep
    return sim
