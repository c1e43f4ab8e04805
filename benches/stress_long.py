"""The long stress cases (the fast ones are tests/stress.rs and tests/test_stress.py).

1. Energy drift of an undamped, frictionless gas over 10^6 steps at t_c/50: the
   relative energy error at checkpoints (velocity Verlet is symplectic: the error
   should oscillate at O((dt/t_c)^2), with no secular growth).
2. The same against the step: t_c/100 ... t_c/10, 2*10^5 steps each; the error
   should scale as dt^2.
3. The stability threshold of a whole packing (a relaxed pile), against the stated
   two-body limit, for several damping ratios and kt/kn: bisection of the step at
   which a perturbation of the static state grows.

Prints tables; about 5 minutes on one core.  Usage: python benches/stress_long.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import granrs
from granrs.bench import elastic_gas, mechanical_energy


def drift_vs_steps(total: int, n: int = 200) -> None:
    sim = elastic_gas(n)
    e0 = mechanical_energy(sim)
    print(f"\n1. Undamped frictionless gas, {n} disks, dt = t_c/50, {total:,} steps")
    print(f"{'steps':>10} {'(E-E0)/E0':>12} {'max |dE|/E0 so far':>20} {'wall s':>8}")
    worst, done, t0 = 0.0, 0, time.perf_counter()
    checkpoints = sorted({int(total * f) for f in (1e-3, 1e-2, 0.1, 0.25, 0.5, 0.75, 1.0)})
    chunk = max(total // 1000, 1)
    while done < total:
        step = min(chunk, total - done)
        sim.run(step)
        done += step
        rel = (mechanical_energy(sim) - e0) / e0
        worst = max(worst, abs(rel))
        if done in checkpoints or (checkpoints and done >= checkpoints[0]):
            while checkpoints and done >= checkpoints[0]:
                checkpoints.pop(0)
            print(f"{done:>10,} {rel:>+12.2e} {worst:>20.2e} {time.perf_counter() - t0:>8.1f}")
    print(f"   final relative error {(mechanical_energy(sim) - e0) / e0:+.2e}, largest {worst:.2e}")


def drift_vs_dt(steps: int, n: int = 200) -> None:
    print(f"\n2. Same gas, {steps:,} steps per step size (max |dE|/E0 over 200 checkpoints)")
    print(f"{'dt/t_c':>8} {'max |dE|/E0':>12} {'ratio to (dt/t_c)^2':>20}")
    for frac in (1 / 100, 1 / 50, 1 / 25, 1 / 10):
        sim = elastic_gas(n)
        sim.dt = frac * sim.contact_time
        e0, worst = mechanical_energy(sim), 0.0
        for _ in range(200):
            sim.run(steps // 200)
            worst = max(worst, abs(mechanical_energy(sim) - e0) / e0)
        print(f"{frac:>8.3f} {worst:>12.2e} {worst / frac**2:>20.3f}")


def pile(zeta: float, kt_ratio: float, seed: int = 0, n_floor: int = 16, n_free: int = 80) -> granrs.Simulation:
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.6, 1.0, n_floor)
    x = np.cumsum(2 * r + 0.02) - r - 0.01
    mu = 0.5 if kt_ratio > 0 else 0.0
    scene = granrs.Scene(width=float(np.sum(2 * r + 0.02)), kt=kt_ratio * 1.5e4, mu=mu, damping_ratio=zeta)
    scene.add_disks(x, 0.0, r, fixed=True)
    per = int(scene.width // 2.05)
    k = np.arange(n_free)
    scene.add_disks((k % per) * 2.05 + 1.02, 2.2 + (k // per) * 2.05, rng.uniform(0.5, 1.0, n_free))
    return granrs.Simulation(scene)


def grows(base: granrs.Simulation, dt: float, steps: int, rng) -> bool:
    """From the static state, a velocity perturbation of 1e-6 sqrt(g <d>): does the
    largest speed grow past 100 times it (or the run stop with an error)?"""
    sim = base.copy()
    sim.dt = dt  # below the stated limit: the setter refuses more
    v = np.where(sim.fixed[:, None], 0.0, rng.normal(0, 1e-6, (len(sim), 2)))
    sim.set_velocities(v)
    try:
        sim.run(steps)
    except granrs.InstabilityError:
        return True
    return float(np.abs(sim.velocities).max()) > 1e-4


def packing_threshold(steps: int) -> None:
    print(f"\n3. Stability threshold of a relaxed pile (16 floor + 80 free disks), {steps:,} steps per probe")
    print(f"{'zeta':>5} {'kt/kn':>6} {'threshold / stated two-body limit':>34}")
    for zeta, ktr in ((0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 0.5), (1.0, 1.0), (0.25, 1.0)):
        base = pile(zeta if zeta > 0 else 1.0, ktr)
        if not base.relax()["converged"]:
            print(f"{zeta:>5} {ktr:>6}  (did not relax)")
            continue
        if zeta == 0.0:
            # The same static packing, undamped.
            sc = granrs.Scene(width=base.width, kt=ktr * 1.5e4, mu=0.5 if ktr else 0.0, damping_ratio=0.0)
            sc.add_disks(base.positions[:, 0], base.positions[:, 1], base.radius, mass=base.mass, fixed=base.fixed)
            base = granrs.Simulation(sc)
        rng = np.random.default_rng(1)
        limit = base.dt_limit
        lo, hi = 0.1, 1.0
        if grows(base, lo * limit, steps, rng) or not grows(base, hi * limit, steps, rng):
            print(f"{zeta:>5} {ktr:>6}  (no threshold in [0.1, 1] of the stated limit)")
            continue
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            if grows(base, mid * limit, steps, rng):
                hi = mid
            else:
                lo = mid
        print(f"{zeta:>5} {ktr:>6} {0.5 * (lo + hi):>34.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10x fewer steps")
    a = ap.parse_args()
    q = 10 if a.quick else 1
    t0 = time.perf_counter()
    drift_vs_steps(1_000_000 // q)
    drift_vs_dt(200_000 // q)
    packing_threshold(20_000 // q)
    print(f"\ntotal wall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
