"""A relaxed pile left to run: what a step costs with and without sleeping disks.

The pile: `prepare_sample(seed, n_bulk, n_floor)` (relaxed to 1e-4 <m>g, 1e-5
sqrt(g<d>)), on one thread. Two copies run ``--steps`` steps each, timed in turn
``--repeats`` times (so that a change of the machine's load falls on both): one
plain, one with every disk that stays below the pile's own tolerance (thresholds
1e-4 / 1e-5, waking at 2e-4) asleep. Printed: ns per disk-step (CPU of this
process, medians; all disks), their ratio, the awake disks and evaluated pairs per
step (the engine's counts), and the largest difference of a position between the
two after the runs (what the plain pile still creeps).

    python benches/sleep_rest.py [--n-bulk 3600 --n-floor 160] [--seed 0] [--steps 10000]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import granrs
from granrs.bench import machine

AT_REST = {"force": 1e-4, "velocity": 1e-5, "window": 20, "wake": 2e-4}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-bulk", type=int, default=3600)
    ap.add_argument("--n-floor", type=int, default=160)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sample", help="a saved relaxed sample to use instead")
    a = ap.parse_args()
    if a.sample:
        base = granrs.Simulation.load(a.sample)
    else:
        base = granrs.prepare_sample(seed=a.seed, n_bulk=a.n_bulk, n_floor=a.n_floor, threads=1, progress=False)
    plain, slept = base.copy(), base.copy()
    slept.set_sleep(AT_REST)
    plain.run(100)
    slept.run(100)
    s0 = slept.run_stats
    n = len(base)
    times = {"plain": [], "sleep": []}
    for _ in range(a.repeats):
        for name, sim in (("plain", plain), ("sleep", slept)):
            c0 = time.process_time()
            sim.run(a.steps)
            times[name].append((time.process_time() - c0) / a.steps / n * 1e9)
    s1 = slept.run_stats
    steps = s1["steps"] - s0["steps"]
    tp, ts = statistics.median(times["plain"]), statistics.median(times["sleep"])
    print(f"machine: {machine()}")
    print(f"relaxed pile of {n} disks (seed {a.seed}), {a.repeats} x {a.steps} steps each, one thread, "
          f"sleeping thresholds {AT_REST}")
    print(f"  plain:    {tp:.2f} ns per disk-step (runs {', '.join(f'{t:.2f}' for t in times['plain'])})")
    print(f"  sleeping: {ts:.3f} ns per disk-step (runs {', '.join(f'{t:.3f}' for t in times['sleep'])}); "
          f"{tp / ts:.0f}x fewer")
    print(f"  asleep: {s1['asleep']} of {int((~base.fixed).sum())} free disks; per step "
          f"{(s1['awake_disk_steps'] - s0['awake_disk_steps']) / steps:.2f} awake disks, "
          f"{(s1['pair_evals'] - s0['pair_evals']) / steps:.2f} pairs evaluated, "
          f"{s1['wakes'] - s0['wakes']} wakes")
    dx = float(np.abs(plain.positions - slept.positions).max())
    print(f"  largest position difference after the runs: {dx:.2e} (<d> = {base.mean_diameter:.3g})")


if __name__ == "__main__":
    main()
