"""A/B timing of the engine on the bench pile: ns per particle-step, medians.

    python benches/engine_ab.py [--sizes 3600,26320,105280] [--threads 1,2] [--repeats 5] [--force-parallel]

Each (size, threads) case builds the tiled pile as ``granrs.bench`` does, warms up
200 steps and prints the median and the minimum of ``repeats`` timed runs.
``--force-parallel`` runs the parallel loops at every size (a build without the
``parallel_min_*`` options does not take it).
"""
import argparse
import statistics
import time

from granrs.bench import base_pile, tiled


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="3600,26320,105280")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--work", type=float, default=3e6, help="particle-steps per timed run")
    ap.add_argument("--force-parallel", action="store_true")
    a = ap.parse_args()
    base = base_pile(progress=False)
    nb = int((~base.fixed).sum())
    for size in map(int, a.sizes.split(",")):
        for t in map(int, a.threads.split(",")):
            copies = max(1, round(size / nb))
            sim, _ = tiled(base, copies, threads=t, force_parallel=a.force_parallel)
            n = len(sim)
            sim.run(200)
            steps = max(100, int(a.work / n))
            ts = []
            for _ in range(a.repeats):
                t0 = time.perf_counter()
                sim.run(steps)
                ts.append((time.perf_counter() - t0) / steps / n * 1e9)
            print(f"{n:>7} thr={t} median {statistics.median(ts):6.1f} min {min(ts):6.1f} ns/particle-step"
                  f"  pairs/p {sim._engine.pair_count / n:.2f}", flush=True)


if __name__ == "__main__":
    main()
