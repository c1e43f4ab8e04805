"""Does a point load's response converge as its ramp gets slower?

The common unloaded state of ``benches/ramp_front.py`` (the sample relaxed to the
reference tolerances), loaded at ``--positions`` top disks with F0 = 7 <m>g
ramped over T = 5, 10, 20, 40, 80 sqrt(<d>/g), each relaxed to the reference
tolerances (1e-7 / 1e-8) with FIRE up to 1 dt at t_c/50. Printed: the
response's change from each ramp to the next (max over floor disks, fraction of
the peak; relative L2), and the steps.

``--F0 1e-6`` is the control: a load too small to make anything slide shows
whether the unloaded sample itself drifts while a slow ramp runs.

    python benches/ramp_convergence.py [--scene full] [--ramps 5,10,20,40,80] [--F0 7]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from granrs.bench import machine
from granrs.protocol import floor_fz, prepare_sample, top_disk


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", choices=("quick", "full"), default="full")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ramps", default="5,10,20,40,80")
    ap.add_argument("--positions", type=int, default=2)
    ap.add_argument("--dt-fraction", type=float, default=50.0)
    ap.add_argument("--F0", type=float, default=7.0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    n_bulk, n_floor = {"quick": (900, 40), "full": (3600, 160)}[args.scene]
    print(f"machine: {machine()}; load {os.getloadavg()}", flush=True)
    sample = prepare_sample(seed=args.seed, n_bulk=n_bulk, n_floor=n_floor, threads=1, progress=False)
    rep = sample.metadata["sample"]
    d = rep["r_min"] + rep["r_max"]
    unit = math.sqrt(d / abs(sample.gravity))
    unloaded = sample.copy()
    unloaded.dt = unloaded.contact_time / 200
    unloaded.relax(tol_force=1e-7, tol_velocity=1e-8, max_steps=3_000_000, progress=False)
    _, fz0 = floor_fz(unloaded)
    ramps = [float(v) for v in args.ramps.split(",")]
    out = []
    for p in range(args.positions):
        x = unloaded.width * (0.5 + p / args.positions) % unloaded.width
        disk = top_disk(unloaded, x)
        prev = None
        for T in ramps:
            s = unloaded.copy()
            s.dt = s.contact_time / args.dt_fraction
            s.apply_force([disk], 0.0, -args.F0, ramp_time=T * unit)
            c0 = time.process_time()
            info = s.relax(tol_force=1e-7, tol_velocity=1e-8, max_steps=5_000_000, fire_dt_max=1.0, progress=False)
            cpu = time.process_time() - c0
            dfz = floor_fz(s)[1] - fz0
            line = (f"x={x / d:6.1f} <d> ramp {T:5g}: {info['steps']:7d} steps {cpu:6.1f} s CPU, "
                    f"max|dfz| / F0 = {np.abs(dfz).max() / args.F0:.3e}")
            rec = {"x_d": x / d, "ramp": T, "steps": info["steps"], "cpu_s": cpu, "dfz": dfz.tolist()}
            if prev is not None:
                peak = np.abs(dfz - prev).max() / np.abs(dfz).max()
                l2 = np.linalg.norm(dfz - prev) / np.linalg.norm(dfz)
                line += f"  vs previous ramp: peak {peak:.2e}, L2 {l2:.2e}"
                rec.update({"change_peak": peak, "change_l2": l2})
            print(line, flush=True)
            out.append(rec)
            prev = dfz
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "scene": args.scene, "records": out}, default=float))


if __name__ == "__main__":
    main()
