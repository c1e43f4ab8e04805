"""What the dissipation used to reach the static state does.

The same deposited sample (same seed, so the deposition is identical) is relaxed
with FIRE, Cundall's local damping and the contact dashpots alone. Printed per
method: relaxation steps and wall seconds, and how far the static floor forces and
the response to a point load (F0 = 7 <m>g at the middle) are from FIRE's.

    python benches/relax_methods.py            # 900 bulk disks on 40 floor disks
    python benches/relax_methods.py --full     # the paper's 3,600 on 160
"""

import argparse
import time

import numpy as np

import granrs
from granrs.bench import machine
from granrs.protocol import floor_fz


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    n_bulk, n_floor = (3600, 160) if args.full else (900, 40)
    print(f"machine: {machine()}; {n_bulk} bulk disks on {n_floor}, seed {args.seed}, tol 1e-4 / 1e-5")
    rows = {}
    for method in ("fire", "local", "viscous"):
        t0 = time.perf_counter()
        s = granrs.prepare_sample(seed=args.seed, n_bulk=n_bulk, n_floor=n_floor, relax_method=method,
                                  max_relax_steps=3_000_000, threads=1, progress=False, sleep=False)
        wall = time.perf_counter() - t0
        rep = s.metadata["sample"]
        _, fz = floor_fz(s)
        resp = granrs.point_load(s, 0.5 * s.width, method=method, progress=False)
        rows[method] = dict(steps=rep["relax_steps"], converged=rep["converged"], wall=wall, fz=fz,
                            dfz=resp.dfz, load_steps=resp.steps, coord=rep["coordination"])
    ref = rows["fire"]
    print(f"{'method':>8} {'relax steps':>11} {'prep s':>7} {'coord.':>6} {'floor fz vs FIRE':>17}"
          f" {'response vs FIRE':>17} {'load steps':>10}")
    for m, r in rows.items():
        dfloor = np.linalg.norm(r["fz"] - ref["fz"]) / np.linalg.norm(ref["fz"])
        dresp = np.linalg.norm(r["dfz"] - ref["dfz"]) / np.linalg.norm(ref["dfz"])
        print(f"{m:>8} {r['steps']!s:>11} {r['wall']:>7.1f} {r['coord']:>6.3f} {dfloor:>17.3e} {dresp:>17.3e}"
              f" {r['load_steps']:>10}")
    print("(floor fz / response: relative L2 distance of the per-floor-disk vertical forces)")


if __name__ == "__main__":
    main()
