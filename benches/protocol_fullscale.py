"""Full-scale checks of the paper's protocol (floor, deposition, loads), with timings.

Prepares the paper's sample (3,600 bulk disks on 160 floor disks), then loads
copies of it and prints, for each loaded relaxation, its steps and seconds, and
the paper's checks on the floor response ``dfz`` (raw forces on the floor disks):

- the total: ``-sum(dfz)`` against ``F0`` (``F0 sin 45°`` for the oblique load);
- convergence: the response at the default tolerances against tighter ones;
- linearity: ``F0`` against ``2 x (F0/2)``;
- superposition: two loads together against the sum of each alone;
- reversibility: the floor after a slow removal against the unloaded floor.

Differences are quoted on the raw per-disk response (max over floor disks, as a
fraction of the response's peak) and on the integrated response
``C(x) = sum_{x_i < x} dfz_i`` (max over x, as a fraction of the load), which is
what any coarse graining of width >> <d> inherits.

    python benches/protocol_fullscale.py [--seed 0] [--threads 1] [--out DIR]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

import granrs
from granrs import protocol as P


def diff(a: np.ndarray, b: np.ndarray, load: float) -> str:
    raw = np.abs(a - b).max() / np.abs(a).max()
    cum = np.abs(np.cumsum(a) - np.cumsum(b)).max() / load
    return f"raw {raw:6.2%} of peak, integrated {cum:6.2%} of load, corr {np.corrcoef(a, b)[0, 1]:.4f}"


def line(name: str, r: P.LoadResponse) -> None:
    print(f"  {name:<28} {r.steps:7d} steps {r.wall_s:5.1f} s ({r.cpu_s:4.1f} s CPU)  converged={r.relax['converged']}  "
          f"-sum dfz = {-r.dfz.sum():.5f}  peak |dfz| = {np.abs(r.dfz).max():.4f}  "
          f"max|F| {r.relax['max_force']:.1e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="engine threads (the target is one core)")
    ap.add_argument("--out", type=Path, default=None, help="write the sample (.npz, LAMMPS .data) here")
    ap.add_argument("--F0", type=float, default=7.0)
    args = ap.parse_args()

    t0, c0 = time.perf_counter(), time.process_time()
    sample = granrs.prepare_sample(seed=args.seed, threads=args.threads)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(granrs.format_report(sample.metadata["sample"]))
    print(f"preparation: {wall:.1f} s wall, {cpu:.1f} s CPU, threads={sample.threads}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        sample.save(args.out / f"sample_{args.seed}.npz")
        granrs.lammps.write_data(sample, args.out / f"sample_{args.seed}.data")

    F0, w = args.F0, sample.width
    print(f"\nloaded relaxations (F0 = {F0} <m>g, ramp {P.default_ramp_time(sample):.3g} = 5 sqrt(<d>/g), FIRE):")
    full = P.point_load(sample, 0.5 * w, F0)
    line("point, x = l/2", full)
    tight = P.point_load(sample, 0.5 * w, F0, tol_force=1e-5, tol_velocity=1e-6)
    line("point, tol 1e-5/1e-6", tight)
    half = P.point_load(sample, 0.5 * w, F0 / 2)
    line("point, F0/2", half)
    quarter = P.point_load(sample, 0.5 * w, F0 / 4)
    line("point, F0/4", quarter)
    a = P.point_load(sample, 0.25 * w, F0)
    line("point, x = l/4", a)
    b = P.point_load(sample, 0.75 * w, F0)
    line("point, x = 3l/4", b)
    a2 = P.point_load(sample, 0.25 * w, F0 / 2)
    line("point, x = l/4, F0/2", a2)
    b2 = P.point_load(sample, 0.75 * w, F0 / 2)
    line("point, x = 3l/4, F0/2", b2)
    both = P.apply_load(sample, [a.meta["disk"], b.meta["disk"]], 0.0, -F0)
    line("two points, l/4 and 3l/4", both)
    uv = P.uniform_load(sample, F0, 90.0)
    line(f"uniform vertical, n_t={uv.meta['n_t']}", uv)
    uo = P.uniform_load(sample, F0, 45.0)
    line(f"uniform 45 deg, n_t={uo.meta['n_t']}", uo)
    print(f"  (uniform 45 deg: -sum dfz should be F0 sin 45 = {F0 * math.sin(math.pi / 4):.5f})")

    removals = {}
    for name, r in (("l/2", full), ("l/4", a)):
        loaded = r.sim.copy()
        t1 = time.process_time()
        info = P.remove_load(loaded)
        removals[name] = P.floor_fz(loaded)[1] - r.fz_unloaded
        print(f"  {'slow removal at ' + name:<28} {info['ramp_steps'] + info['steps']:7d} steps "
              f"({info['ramp_steps']} staircase) {time.process_time() - t1:5.1f} s CPU  converged={info['converged']}")

    steps = [r.steps for r in (full, half, quarter, a, b, a2, b2, both, uv, uo)]
    secs = [r.cpu_s for r in (full, half, quarter, a, b, a2, b2, both, uv, uo)]
    print(f"\nper loaded relaxation: {np.mean(steps):.0f} steps (range {min(steps)}-{max(steps)}), "
          f"{np.mean(secs):.1f} s CPU (range {min(secs):.1f}-{max(secs):.1f}); 110 loads: "
          f"{110 * np.mean(secs) / 60:.1f} min")
    print("\nchecks on the floor response:")
    print(f"  convergence (default vs tight tolerances): {diff(tight.dfz, full.dfz, F0)}")
    print(f"  linearity at l/2 (F0 vs 2 x F0/2):         {diff(full.dfz, 2 * half.dfz, F0)}")
    print(f"  linearity at l/2 (F0/2 vs 2 x F0/4):       {diff(half.dfz, 2 * quarter.dfz, F0 / 2)}")
    print(f"  linearity at l/4 (F0 vs 2 x F0/2):         {diff(a.dfz, 2 * a2.dfz, F0)}")
    print(f"  linearity at 3l/4 (F0 vs 2 x F0/2):        {diff(b.dfz, 2 * b2.dfz, F0)}")
    print(f"  superposition (both vs sum):               {diff(both.dfz, a.dfz + b.dfz, 2 * F0)}")
    for name, r in (("l/2", full), ("l/4", a)):
        back = removals[name]
        print(f"  reversibility at {name:<4} (removed vs unloaded): raw {np.abs(back).max() / np.abs(r.dfz).max():6.2%} "
              f"of peak, integrated {np.abs(np.cumsum(back)).max() / F0:6.2%} of load")


if __name__ == "__main__":
    main()
