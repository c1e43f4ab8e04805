"""Engine benchmark: ``python -m granrs bench engine [--large] [--lammps]``.

Prints, for dense piles of about 3,600, 25,600 and 102,400 disks (and 10⁶ with
``--large``) resting under gravity on a floor of fixed disks, the cost per
particle-step on one thread and on all threads, steps per second, the cost per disk
relative to the smallest pile, candidate pairs and contacts per particle, the
engine's memory per disk, the neighbour-list build time of both finders (cell list
and parry's BVH), and the error figures: the floor's weight balance of the relaxed
pile (reference: the exact total weight) and the largest difference of each run
from the one-thread run of the same scene in its tiled numbering (reference: bit
identity, for any thread count and any numbering).

The larger piles are the relaxed 3,600-disk pile tiled side by side in the
periodic direction, so that every size has the same structure and contacts per
particle. Each size runs numbered as tiled (copy after copy, each in its drop
order) and numbered at random; the random numbering runs in the engine's own
spatial order (the default) and, for comparison, in the given order
(``sort=False``). With ``--lammps`` the smallest pile also runs in LAMMPS'
``gran/hooke/history`` (serial, the same step and skin, the floor frozen) in the
same process. Timings are medians of repeated runs; the machine is printed with
them, and the process's peak memory at the end.
"""

from __future__ import annotations

import os
import platform
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import _granrs
from .._scene import Scene
from ..protocol.paper import paper_density
from ..simulation import Simulation
from .skips import bench_skips

_CACHE = Path(os.environ.get("GRANRS_CACHE", Path.home() / ".cache" / "granrs"))


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    info = Path("/proc/cpuinfo")
    lines = info.read_text().splitlines() if info.is_file() else []
    names = [ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")]
    cpu = names[0] if names else cpu
    return f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}"


def lattice_pile(n_floor: int = 160, n_bulk: int = 3600, seed: int = 0, mu: float = 0.5) -> Simulation:
    """A pile ready to settle: a floor of fixed touching-gap disks at z = 0 (radii in
    (1.2 R_min, R_max), gaps 0.02) and bulk disks (radii in (R_min, R_max)) on a loose
    square lattice above it. Units <m> = g = R_max = 1."""
    rng = np.random.default_rng(seed)
    rmin, rmax = 0.5, 1.0
    r = rng.uniform(1.2 * rmin, rmax, n_floor)
    x = np.cumsum(2 * r + 0.02) - r - 0.01
    width = float(np.sum(2 * r + 0.02))
    density = paper_density(rmin, rmax)     # the mean bulk mass is 1
    scene = Scene(width=width, mu=mu, density=density)
    scene.add_disks(x, 0.0, r, fixed=True)
    per_row = int(width // 2.05)
    k = np.arange(n_bulk)
    bx = (k % per_row) * 2.05 + 1.02 + rng.uniform(-0.01, 0.01, n_bulk)
    bz = 2.2 + (k // per_row) * 2.05
    scene.add_disks(bx, bz, rng.uniform(rmin, rmax, n_bulk))
    return Simulation(scene)


def elastic_gas(n: int = 200, seed: int = 3) -> Simulation:
    """The stress benches' gas: ``n`` disks (radii in (0.3, 0.55)) on a loose lattice
    in a periodic box without gravity, elastic (ζ = 0) and frictionless, random
    velocities of order 1: its mechanical energy (`mechanical_energy`) is conserved
    up to the integrator's error."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    scene = Scene(width=side * 1.25, gravity=0.0, mu=0.0, kt=0.0, damping_ratio=0.0)
    k = np.arange(n)
    scene.add_disks((k % side) * 1.25 + 0.6, (k // side) * 1.25 + 0.6, rng.uniform(0.3, 0.55, n))
    sim = Simulation(scene)
    sim.set_velocities(rng.uniform(-1, 1, (n, 2)))
    return sim


def mechanical_energy(sim: Simulation) -> float:
    """Kinetic plus elastic energy (a scene without gravity)."""
    e = sim.energies()
    return e["kinetic"] + e["elastic"]


def base_pile(progress: bool = True) -> Simulation:
    """The relaxed 3,600-disk pile, cached on disk after the first build."""
    path = _CACHE / "bench_pile_3600.npz"
    if path.exists():
        try:
            return Simulation.load(path)
        except ValueError:
            path.unlink()
    sim = lattice_pile()
    print("building the 3,600-disk pile (once; cached in %s) ..." % path, flush=True)
    info = sim.relax(max_steps=2_000_000, progress=progress)
    print(f"  relaxed in {info['steps']} steps, {info['wall_s']:.1f} s", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    sim.save(path)
    return sim


def tiled(base: Simulation, copies: int, threads: int | None, force_parallel: bool = False,
          shuffle_seed: int | None = None, sort: bool = True) -> tuple[Simulation, np.ndarray]:
    """`copies` side-by-side copies of `base` in a box `copies` times as wide, and the
    tiled index of each disk (the identity unless `shuffle_seed` numbers the disks at
    random). With `force_parallel`, several threads run the parallel loops at any size
    (serial thresholds 0; the results are the same). `sort` as `Simulation`'s."""
    pos, w = base.positions, base.width
    n = len(base.radius) * copies
    x = np.concatenate([pos[:, 0] + c * w for c in range(copies)])
    cols = {"z": np.tile(pos[:, 1], copies), "radius": np.tile(base.radius, copies),
            "mass": np.tile(base.mass, copies), "fixed": np.tile(base.fixed, copies)}
    site = np.arange(n) if shuffle_seed is None else np.random.default_rng(shuffle_seed).permutation(n)
    scene = Scene(**{k: v for k, v in base.params.items() if k != "width"}, width=w * copies)
    scene.add_disks(x[site], cols["z"][site], cols["radius"][site], mass=cols["mass"][site], fixed=cols["fixed"][site])
    serial_below = 0 if force_parallel else None
    sim = Simulation(scene, dt=base.dt, threads=threads, parallel_min_pairs=serial_below,
                     parallel_min_disks=serial_below, sort=sort)
    return sim, site


def _time_run(sim: Simulation, steps: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.run(steps)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _peak_rss_mb() -> float:
    """The process's peak resident memory so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def bench_lammps(base: Simulation, steps: int, repeats: int) -> tuple[float, float, float] | None:
    """LAMMPS' ``gran/hooke/history`` against granrs on one thread, on `base`, timed in
    turn round after round (so that the machine's drifts hit both): ns per
    particle-step of each (medians) and the median of the rounds' ratios; None
    without a working LAMMPS. LAMMPS runs serially with the same step, skin 0.1 <d>
    checked every step, the floor frozen, gravity on the free disks, no dashpots
    (see `granrs.lammps.gran_hooke_history_input`; they cost the same)."""
    from .. import lammps as glmp
    why_not = glmp.preload_mpi()
    try:
        from lammps import lammps
        lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    except Exception as e:  # noqa: BLE001 - no module, or a wheel whose libraries do not load
        print(f"LAMMPS: not available ({type(e).__name__}: {e}{'; ' + why_not if why_not else ''})")
        return None
    mine, _ = tiled(base, 1, threads=1)
    mine.run(200)
    n = len(base.radius)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "pile.data"
        glmp.write_data(base, data)
        lmp.commands_string(glmp.gran_hooke_history_input(base, data) + """
            run 100
        """)
        t_lmp, t_mine = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            lmp.command(f"run {steps}")
            t_lmp.append(time.perf_counter() - t0)
            t_mine.append(_time_run(mine, steps, 1))
        lmp.close()
    ns = lambda t: statistics.median(t) / steps / n * 1e9  # noqa: E731
    return ns(t_lmp), ns(t_mine), statistics.median(a / b for a, b in zip(t_lmp, t_mine))


def bench_engine(sizes=(3600, 25600, 102400), steps: int | None = None, threads=None, repeats: int = 3,
                 force_parallel: bool = False, large: bool = False, lammps: bool = False) -> list[dict]:
    """Times the piles (see the module doc). `force_parallel` runs the parallel
    loops on several threads at every size; by default scenes below the serial
    thresholds (`Simulation`'s ``parallel_min_pairs``) stay on one thread. `large`
    adds a pile of 10⁶ disks; `lammps` times LAMMPS on the smallest pile."""
    base = base_pile()
    n_base_bulk = int((~base.fixed).sum())
    all_threads = os.cpu_count() or 1
    thread_counts = sorted(set(threads or [1, all_threads]))
    fixed = base.fixed
    floor = -base.net_forces()[fixed, 1].sum()
    weight = float(base.mass[~fixed].sum() * base.gravity)
    balance = abs(floor - weight) / weight
    sizes = tuple(sizes) + ((1_000_000,) if large else ())
    print(f"machine: {machine()}")
    print(f"dt = {base.dt:.4g} (t_c/50), skin = 0.1 <d>, median of {repeats} interleaved runs"
          + (", parallel loops at every size" if force_parallel else ""))
    print(f"relaxed 3,600-disk pile: floor force vs total weight, relative error {balance:.2e} "
          f"(tol_force 1e-4 <m>g per disk)\n")
    header = (f"{'disks':>9} {'numbering':>9} {'order':>7} {'thr':>4} {'ns/particle-step':>17} {'steps/s':>9}"
              f" {'x smallest':>10} {'pairs/p':>8} {'contacts/p':>10} {'bytes/disk':>10} {'grid ms':>8}"
              f" {'bvh ms':>8} {'max |dx| vs tiled 1 thr':>23}")
    print(header)
    rows = []
    unit = None
    for size in sizes:
        copies = max(1, round(size / n_base_bulk))
        ref_pos = None
        runs = [("tiled", "engine", t) for t in thread_counts]
        runs += [("random", "engine", 1), ("random", "given", 1)]
        if size >= 1_000_000:
            runs = [("tiled", "engine", 1), ("random", "engine", 1)] + [("random", "engine", t)
                                                                       for t in thread_counts if t > 1]
        # Every configuration of a size is built and warmed up first, then timed in
        # turn, round after round: the machine's drifts spread over all of them.
        sims = []
        for numbering, order, t in runs:
            sim, site = tiled(base, copies, threads=t, force_parallel=force_parallel,
                              shuffle_seed=None if numbering == "tiled" else 1, sort=order == "engine")
            sim.run(200 if len(sim) < 500_000 else 20)
            sims.append((numbering, order, t, sim, site))
        n = len(sims[0][3])
        # About 0.4 s per timing, and at least 200 steps: the chunks of a run (about
        # 0.1 s, at least 64 steps) each pay a rollback copy and an energy balance,
        # which a short timing would count more often than a long run does.
        nsteps = steps or max(200, int(1.6e7 / n))
        walls = [[] for _ in sims]
        for _ in range(repeats):
            for k, (_, _, _, sim, _) in enumerate(sims):
                walls[k].append(_time_run(sim, nsteps, 1))
        for k, (numbering, order, t, sim, site) in enumerate(sims):
            wall = statistics.median(walls[k])
            ns = wall / nsteps / n * 1e9
            if unit is None:
                unit = ns
            ncont = sim.contacts().height
            pos = np.empty((n, 2))
            pos[site] = sim.positions     # back to the tiled numbering
            # Every run of a size takes the same steps: compare with the first.
            if ref_pos is None:
                ref_pos, err = pos, 0.0
            else:
                err = float(np.abs(pos - ref_pos).max())
            builds = {}
            if numbering == "tiled" and t == thread_counts[0]:
                for finder in ("grid", "bvh"):
                    tb = []
                    for _ in range(repeats):
                        t0 = time.perf_counter()
                        _granrs.candidate_pairs(sim.width, sim.positions, sim.radius, 0.1 * sim.mean_diameter,
                                                finder)
                        tb.append(time.perf_counter() - t0)
                    builds[finder] = statistics.median(tb) * 1e3
            row = dict(disks=n, numbering=numbering, order=order, threads=t, ns_per_particle_step=ns,
                       steps_per_s=1 / (wall / nsteps), relative_to_smallest=ns / unit,
                       pairs_per_particle=sim._engine.pair_count / n, contacts_per_particle=ncont / n,
                       bytes_per_disk=sim.memory_bytes / n, rebuilds=sim.neighbor_rebuilds,
                       grid_build_ms=builds.get("grid"), bvh_build_ms=builds.get("bvh"), difference=err)
            rows.append(row)
            fmt = lambda v: f"{v:>8.2f}" if v is not None else f"{'-':>8}"  # noqa: E731
            print(f"{n:>9} {numbering:>9} {order:>7} {t:>4} {ns:>17.1f} {row['steps_per_s']:>9.1f}"
                  f" {ns / unit:>10.2f} {row['pairs_per_particle']:>8.2f} {row['contacts_per_particle']:>10.2f}"
                  f" {row['bytes_per_disk']:>10.0f} {fmt(builds.get('grid'))} {fmt(builds.get('bvh'))}"
                  f" {err:>23.1e}", flush=True)
        del sims
    print(f"\npeak resident memory of this process: {_peak_rss_mb():.0f} MiB")
    if lammps:
        nsteps = steps or max(200, int(1.6e7 / len(base.radius)))
        got = bench_lammps(base, nsteps, repeats)
        if got is not None:
            ns_lmp, ns_mine, ratio = got
            print(f"LAMMPS gran/hooke/history, {len(base.radius)} disks, serial: {ns_lmp:.1f} ns/particle-step; "
                  f"granrs one thread, timed in turn with it: {ns_mine:.1f}; granrs {ratio:.2f}x faster "
                  f"(median of the rounds' ratios)")
            rows.append(dict(disks=len(base.radius), engine="lammps", threads=1, ns_per_particle_step=ns_lmp,
                             granrs_ns_per_particle_step=ns_mine, speedup=ratio))
    bench_skips(base, repeats=repeats)
    return rows
