"""Engine benchmark: ``python -m granrs bench engine``.

Prints, for dense piles of about 3,600, 25,600 and 102,400 disks resting under
gravity on a floor of fixed disks, the cost per particle-step on one thread and on
all threads, steps per second, candidate pairs and contacts per particle, the
neighbour-list build time of both finders (cell list and parry's BVH), and two
error figures: the floor's weight balance of the relaxed pile (reference: the
exact total weight) and the largest difference between the all-threads and
one-thread runs (reference: bit identity).

The larger piles are the relaxed 3,600-disk pile tiled side by side in the
periodic direction, so that every size has the same structure and contacts per
particle. Timings are medians of repeated runs; the machine is printed with them.
"""

from __future__ import annotations

import os
import platform
import statistics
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


def tiled(base: Simulation, copies: int, threads: int | None, force_parallel: bool = False) -> Simulation:
    """`copies` side-by-side copies of `base` in a box `copies` times as wide. With
    `force_parallel`, several threads run the parallel loops at any size (serial
    thresholds 0; the results are the same)."""
    pos, w = base.positions, base.width
    scene = Scene(**{k: v for k, v in base.params.items() if k != "width"}, width=w * copies)
    for c in range(copies):
        scene.add_disks(pos[:, 0] + c * w, pos[:, 1], base.radius, mass=base.mass, fixed=base.fixed)
    serial_below = 0 if force_parallel else None
    return Simulation(scene, dt=base.dt, threads=threads, parallel_min_pairs=serial_below,
                      parallel_min_disks=serial_below)


def _time_run(sim: Simulation, steps: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.run(steps)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_engine(sizes=(3600, 25600, 102400), steps: int | None = None, threads=None, repeats: int = 3,
                 force_parallel: bool = False) -> list[dict]:
    """Times the piles (see the module doc). `force_parallel` runs the parallel
    loops on several threads at every size; by default scenes below the serial
    thresholds (`Simulation`'s ``parallel_min_pairs``) stay on one thread."""
    base = base_pile()
    n_base_bulk = int((~base.fixed).sum())
    all_threads = os.cpu_count() or 1
    thread_counts = sorted(set(threads or [1, all_threads]))
    fixed = base.fixed
    floor = -base.net_forces()[fixed, 1].sum()
    weight = float(base.mass[~fixed].sum() * base.gravity)
    balance = abs(floor - weight) / weight
    print(f"machine: {machine()}")
    print(f"dt = {base.dt:.4g} (t_c/50), skin = 0.1 <d>, median of {repeats} runs"
          + (", parallel loops at every size" if force_parallel else ""))
    print(f"relaxed 3,600-disk pile: floor force vs total weight, relative error {balance:.2e} "
          f"(tol_force 1e-4 <m>g per disk)\n")
    header = (f"{'disks':>8} {'thr':>4} {'ns/particle-step':>17} {'steps/s':>9} {'pairs/p':>8} {'contacts/p':>10}"
              f" {'rebuilds':>8} {'grid build ms':>13} {'bvh build ms':>12} {'max |Δx| vs 1 thr':>17}")
    print(header)
    rows = []
    for size in sizes:
        copies = max(1, round(size / n_base_bulk))
        ref_pos = None
        for t in thread_counts:
            sim = tiled(base, copies, threads=t, force_parallel=force_parallel)
            n = len(sim)
            sim.run(200)
            nsteps = steps or max(200, int(3e6 / n))
            wall = _time_run(sim, nsteps, repeats)
            ns = wall / nsteps / n * 1e9
            ncont = sim.contacts().height
            pos = sim.positions
            if ref_pos is None:
                ref_pos, err_thr = pos, 0.0
            else:
                err_thr = float(np.abs(pos - ref_pos).max())
            builds = {}
            for finder in ("grid", "bvh"):
                tb = []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    _granrs.candidate_pairs(sim.width, pos, sim.radius, 0.1 * sim.mean_diameter, finder)
                    tb.append(time.perf_counter() - t0)
                builds[finder] = statistics.median(tb) * 1e3
            row = dict(disks=n, threads=t, ns_per_particle_step=ns, steps_per_s=1 / (wall / nsteps),
                       pairs_per_particle=sim._engine.pair_count / n, contacts_per_particle=ncont / n,
                       rebuilds=sim.neighbor_rebuilds, grid_build_ms=builds["grid"], bvh_build_ms=builds["bvh"],
                       thread_difference=err_thr)
            rows.append(row)
            print(f"{n:>8} {t:>4} {ns:>17.1f} {row['steps_per_s']:>9.0f} {row['pairs_per_particle']:>8.2f}"
                  f" {row['contacts_per_particle']:>10.2f} {row['rebuilds']:>8} {builds['grid']:>13.2f}"
                  f" {builds['bvh']:>12.2f} {err_thr:>17.1e}", flush=True)
    bench_skips(base, repeats=repeats)
    return rows

