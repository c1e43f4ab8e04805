"""What each skip saves: part of ``python -m granrs bench engine``.

Every skip is chosen by the scene (a specialised loop, no per-contact branch) and
can be turned off with ``Simulation(..., disable_skips=[...])`` (engine) or
``granrs.stress(..., cull=False)`` (coarse graining) to run the general path
instead. For each, on the relaxed 3,600-disk pile on one thread, this prints the
cost of the general path and of the skip and the largest difference between their
results (reference: the general path; the skips are exact, so it should read 0 for
the engine and round-off for the coarse graining).

Sleeping disks (``Simulation(..., sleep=...)``) are not exact: the motion of a disk
whose residuals stay below the thresholds is set to zero. Its row times the pile
at rest with every disk asleep (thresholds at ten times the pile's own tolerance,
1e-3 <m>g and 1e-4 sqrt(g<d>), waking at twice that) against the plain run, and the
difference is that of the approximation (what the plain run's disks still creep).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from .._scene import Scene
from ..simulation import Simulation


def _interleaved(fns, repeats: int) -> list[float]:
    """Median wall time of each callable, timed in turn within each repeat, so that
    a change of machine load affects them alike."""
    times = [[] for _ in fns]
    for _ in range(repeats):
        for t, fn in zip(times, fns):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def _variant(base: Simulation, change: dict, disable) -> Simulation:
    pos = base.positions
    scene = Scene(**{**base.params, **change})
    scene.add_disks(pos[:, 0], pos[:, 1], base.radius, mass=base.mass, fixed=base.fixed)
    return Simulation(scene, dt=base.dt, threads=1, disable_skips=disable)


def _state(sim: Simulation) -> np.ndarray:
    return np.concatenate([sim.positions.ravel(), sim.velocities.ravel(), sim.omega])


def bench_skips(base: Simulation, steps: int = 1000, repeats: int = 5) -> list[dict]:
    """Times each skip against its general path; returns one record per skip."""
    cases = [
        # label, scene change, skip names, what the general path does instead
        ("frictionless kernel (mu = 0)", {"mu": 0.0}, ["friction"], "frictional kernel with mu = 0"),
        ("no weight pass (gravity = 0)", {"gravity": 0.0}, ["gravity"], "weight pass with g = 0"),
        ("fixed disks not integrated", {}, ["fixed"], "every disk integrated"),
        ("no rebuild at rest", {}, ["rebuild"], "neighbour list rebuilt every step"),
        ("all of them (mu = 0, g = 0)", {"mu": 0.0, "gravity": 0.0}, True, "general path everywhere"),
    ]
    n = len(base)
    print(f"\nskips ({n:,}-disk pile: {int(base.fixed.sum())} fixed, 1 thread, {steps} steps, median of {repeats}):")
    print(f"  {'skip':<30} {'general ns':>10} {'skip ns':>8} {'saved':>6} {'max |Δ| vs general':>19}  general path")
    rows = []
    for label, change, disable, general_desc in cases:
        fast, slow = _variant(base, change, ()), _variant(base, change, disable)
        fast.run(100)
        slow.run(100)
        t_fast, t_slow = (t / steps / n * 1e9 for t in _interleaved([lambda: fast.run(steps),
                                                                     lambda: slow.run(steps)], repeats))
        diff = float(np.abs(_state(fast) - _state(slow)).max())
        row = dict(skip=label, general_ns=t_slow, skip_ns=t_fast, saved=1 - t_fast / t_slow, difference=diff,
                   rebuilds_skip=fast.neighbor_rebuilds, rebuilds_general=slow.neighbor_rebuilds)
        rows.append(row)
        print(f"  {label:<30} {t_slow:>10.1f} {t_fast:>8.1f} {row['saved']:>6.0%} {diff:>19.1e}  {general_desc}",
              flush=True)
    rows.append(_bench_sleep(base, steps, repeats))
    rows.append(_bench_cull(base, repeats))
    return rows


#: The sleeping row's thresholds: ten times the relaxed pile's own tolerance (a pile
#: relaxed to 1e-4 / 1e-5 is below them everywhere, and every disk sleeps).
SLEEP_AT_REST = {"force": 1e-3, "velocity": 1e-4, "window": 20, "wake": 2e-3}


def _bench_sleep(base: Simulation, steps: int, repeats: int) -> dict:
    n = len(base)
    # Copies of the relaxed state itself (with its contact history: a scene rebuilt
    # from the positions alone would not be at rest).
    plain, slept = base.with_options(threads=1), base.with_options(threads=1)
    slept.set_sleep(SLEEP_AT_REST)
    plain.run(100)
    slept.run(100)
    s0 = slept.run_stats
    t_fast, t_slow = (t / steps / n * 1e9 for t in _interleaved([lambda: slept.run(steps),
                                                                 lambda: plain.run(steps)], repeats))
    s1 = slept.run_stats
    awake = (s1["awake_disk_steps"] - s0["awake_disk_steps"]) / (s1["steps"] - s0["steps"])
    diff = float(np.abs(_state(slept) - _state(plain)).max())
    label = "sleeping disks (pile at rest)"
    row = dict(skip=label, general_ns=t_slow, skip_ns=t_fast, saved=1 - t_fast / t_slow, difference=diff,
               asleep=s1["asleep"], awake_per_step=awake, pairs_per_step=(s1["pair_evals"] - s0["pair_evals"])
               / (s1["steps"] - s0["steps"]))
    print(f"  {label:<30} {t_slow:>10.1f} {t_fast:>8.1f} {row['saved']:>6.0%} {diff:>19.1e}  every disk integrated, "
          f"every pair evaluated ({s1['asleep']} of {int((~base.fixed).sum())} asleep, {awake:.1f} awake disks and "
          f"{row['pairs_per_step']:.1f} pairs per step; an approximation: Δ is what the plain run still creeps)",
          flush=True)
    return row


def _bench_cull(base: Simulation, repeats: int) -> dict:
    from ..cg import stress

    d = base.mean_diameter
    x = np.linspace(0.0, base.width, 100)
    z = np.linspace(2 * d, 0.8 * base.positions[:, 1].max(), 20)
    X, Z = np.meshgrid(x, z)
    pts = np.column_stack([X.ravel(), Z.ravel()])
    fields = {cull: stress(base, pts, d, threads=1, cull=cull) for cull in (True, False)}
    t_on, t_off = _interleaved([lambda: stress(base, pts, d, threads=1, cull=True),
                                lambda: stress(base, pts, d, threads=1, cull=False)], repeats)
    times = {True: t_on, False: t_off}
    scale = float(np.abs(fields[False]).max())
    diff = float(np.abs(fields[True] - fields[False]).max()) / scale
    ncont = base.contacts().height
    label = "CG visits contacts in support"
    print(f"  {label:<30} {times[False] * 1e3:>8.0f}ms {times[True] * 1e3:>6.0f}ms "
          f"{1 - times[True] / times[False]:>6.0%} {diff:>19.1e}  every contact from every point "
          f"({len(pts)} points, w = <d>, {ncont} contacts; Δ relative to max |σ|)", flush=True)
    return dict(skip=label, general_ms=times[False] * 1e3, skip_ms=times[True] * 1e3,
                saved=1 - times[True] / times[False], difference=diff)
