"""Coarse-graining benchmark.

Prints medians of repeated runs for
- the floor profile: 200 widths x 1000 positions from the ~160 floor forces
  (target < 0.1 s);
- the Eq. (1) stress map of the whole 3,600-disk packing on a 400 x 60 grid at one
  w (target < 1 s);
- how the cost grows with the numbers of contacts, points and widths;
- thread scaling (threads=1 against all cores; results are bit-identical).

The packing is a real one: 160 fixed floor disks (radii U(0.6, 1), gaps 0.03), 3,600
free disks (radii U(0.5, 1), <d> = 1.5) started on a loose lattice above and relaxed
by FIRE to max|F| < 1e-4 <m>g. It is built once (a minute or so) and cached at
``--packing`` (default ``out_bench/packing_3600.npz``).

    python benches/bench_cg.py [--repeats 7] [--packing PATH]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

import granrs


def build_packing(path: Path) -> granrs.Simulation:
    if path.exists():
        return granrs.Simulation.load(path)
    rng = np.random.default_rng(0)
    xs, rs, x = [], [], 0.0
    for _ in range(160):
        r = rng.uniform(0.6, 1.0)
        xs.append(x + r)
        rs.append(r)
        x += 2 * r + 0.03
    width = x
    scene = granrs.Scene(width=width, gravity=1.0)
    scene.add_disks(np.array(xs), 0.0, np.array(rs), fixed=True)
    ncol = int(width // 2.05)
    nrow = int(np.ceil(3600 / ncol))
    X, Z = np.meshgrid((np.arange(ncol) + 0.5) * width / ncol, 2.1 + 2.05 * np.arange(nrow))
    X, Z = X.ravel()[:3600], Z.ravel()[:3600]
    scene.add_disks(X + rng.uniform(-0.02, 0.02, 3600), Z, rng.uniform(0.5, 1.0, 3600))
    sim = granrs.Simulation(scene)
    t = time.perf_counter()
    info = sim.relax(tol_force=1e-4, tol_velocity=1e-5, max_steps=2_000_000, progress=True)
    print(f"built the packing: {info['steps']} FIRE steps, {time.perf_counter() - t:.0f} s, "
          f"converged={info['converged']}")
    path.parent.mkdir(parents=True, exist_ok=True)
    sim.save(path)
    return sim


def median_time(f, repeats: int) -> float:
    f()  # warm-up (page faults, thread pool start)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--packing", type=Path, default=Path("out_bench/packing_3600.npz"))
    a = ap.parse_args()
    R = a.repeats

    sim = build_packing(a.packing)
    d = sim.mean_diameter
    c = sim.contact_arrays()
    n_contacts = len(c["i"])
    xf, ff = granrs.floor_forces(sim)
    height = sim.positions[~sim.fixed, 1].max() + 1.0
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical cores, "
          f"RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'unset')}")
    print(f"packing: {sim.n_disks} disks ({int(sim.fixed.sum())} floor), {n_contacts} contacts, "
          f"width {sim.width:.1f} = {sim.width / d:.0f} <d>, height {height:.1f}, <d> = {d:.3f}")
    print(f"medians of {R} runs after one warm-up\n")

    # --- floor profile -------------------------------------------------------------------
    x = np.linspace(0, sim.width, 1000, endpoint=False)
    ws = np.geomspace(0.1 * d, 20 * d, 200)
    fz = ff[:, 1]
    t_floor = median_time(lambda: granrs.floor_stress_from_forces(xf, fz, sim.width, x, ws), R)
    t_floor1 = median_time(lambda: granrs.floor_stress_from_forces(xf, fz, sim.width, x, ws, threads=1), R)
    print(f"floor profile, {len(ws)} w (0.1-20 <d>) x {len(x)} x from {len(xf)} forces: "
          f"{t_floor * 1e3:.1f} ms (target < 100 ms); 1 thread {t_floor1 * 1e3:.1f} ms, "
          f"speed-up {t_floor1 / t_floor:.2f}x")
    for deriv in (1, 2):
        t = median_time(lambda: granrs.floor_stress_from_forces(xf, fz, sim.width, x, ws, derivative=deriv), R)
        print(f"  derivative {deriv}: {t * 1e3:.1f} ms")
    print("  scaling with the number of widths (same 1000 x):")
    base = None
    for nw in (25, 50, 100, 200):
        wsub = np.geomspace(0.1 * d, 20 * d, nw)
        t = median_time(lambda: granrs.floor_stress_from_forces(xf, fz, sim.width, x, wsub), R)
        base = base or t / nw
        print(f"    {nw:4d} w: {t * 1e3:7.2f} ms  ({t / nw / base:.2f} x the per-width cost of 25)")
    print("  cost per width grows like w (forces inside the support) until the support "
          "covers the box; a narrow w costs the bisection only")
    for wv in (0.1 * d, d, 4 * d, 20 * d):
        t = median_time(lambda: granrs.floor_stress_from_forces(xf, fz, sim.width, x, [wv] * 20), R)
        print(f"    w = {wv / d:5.1f} <d>: {t / 20 * 1e6:8.1f} us per profile of 1000 x")

    # --- stress map ------------------------------------------------------------------------
    gx = np.linspace(0, sim.width, 400, endpoint=False)
    gz = np.linspace(0, height, 60)
    X, Z = np.meshgrid(gx, gz)
    pts = np.column_stack([X.ravel(), Z.ravel()])
    print(f"\nstress map, 400 x 60 grid over {sim.width:.0f} x {height:.0f}, {n_contacts} contacts:")
    for wd in (0.5, 1.0, 2.0, 4.0):
        w = wd * d
        t = median_time(lambda: granrs.stress(sim, pts, w), R)
        t1 = median_time(lambda: granrs.stress(sim, pts, w, threads=1), max(3, R // 2))
        flag = "  (target < 1 s)" if wd == 1.0 else ""
        print(f"  w = {wd:3.1f} <d>: {t * 1e3:8.1f} ms; 1 thread {t1 * 1e3:8.1f} ms, "
              f"speed-up {t1 / t:.2f}x{flag}")
    w = d
    print("  scaling with the number of points (w = <d>):")
    for nx_, nz_ in ((100, 15), (200, 30), (400, 60), (800, 120)):
        Xs, Zs = np.meshgrid(np.linspace(0, sim.width, nx_, endpoint=False), np.linspace(0, height, nz_))
        p = np.column_stack([Xs.ravel(), Zs.ravel()])
        t = median_time(lambda: granrs.stress(sim, p, w), R)
        print(f"    {len(p):7d} points: {t * 1e3:8.1f} ms  ({t / len(p) * 1e6:.2f} us per point)")
    print("  scaling with the number of contacts (random subsets, w = <d>, 400 x 60):")
    rng = np.random.default_rng(1)
    f = np.column_stack([c["fx"], c["fz"]])
    for frac in (0.25, 0.5, 1.0):
        k = np.sort(rng.choice(n_contacts, int(frac * n_contacts), replace=False))
        t = median_time(lambda: granrs.stress_from_contacts(sim.positions, c["i"][k], c["j"][k], f[k],
                                                            sim.width, pts, w, radius=sim.radius,
                                                            fixed=sim.fixed), R)
        print(f"    {len(k):6d} contacts: {t * 1e3:8.1f} ms")
    print("\ncost model: floor O(n_w n_x n_f(w)), n_f(w) = floor forces within c w (c = 4.5);")
    print("stress O(n_points n_c(w)), n_c(w) = contacts within c w + half a bond of the point,")
    print("so ~ contact density x pi (c w)^2: quadrupling with each doubling of w.")


if __name__ == "__main__":
    main()
