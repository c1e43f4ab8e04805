"""The load ramp as a knob: time against error of a point load's response.

One sample (the defaults, one thread), relaxed further to the reference
tolerances: the common unloaded state, as in ``python -m granrs bench accuracy``.
The reference is the point load F0 = 7 <m>g on the top disk at the middle of the
box ramped *slowly* (``--ref-ramp``, default 20 sqrt(<d>/g)) at the reference step
and tolerances (t_c/200, 1e-7 / 1e-8). Every other run changes the ramp time (0 is
a step load) and the relaxation (FIRE's largest step, FIRE 2.0) at the protocol's
step and tolerances; printed: steps, CPU seconds, the response's error against
the reference (relative L2 and max over floor disks as a fraction of the peak).

    python benches/ramp_front.py [--scene quick|full] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from granrs.bench import accuracy as BA
from granrs.bench import machine
from granrs.cg import floor_stress_from_forces
from granrs.protocol import floor_fz, prepare_sample, top_disk


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", choices=("quick", "full"), default="full")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ref-ramp", type=float, default=20.0, help="reference ramp, sqrt(<d>/g)")
    ap.add_argument("--ramps", default="0,0.5,1,2,3,5,10,20")
    ap.add_argument("--methods", default="fire:1,fire:2,fire2:2")
    ap.add_argument("--positions", type=int, default=1, help="load positions (evenly spaced) per setting")
    ap.add_argument("--ref-dt", type=float, default=200.0, help="reference step t_c / this")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    n_bulk, n_floor = {"quick": (900, 40), "full": (3600, 160)}[args.scene]
    print(f"machine: {machine()}; load {os.getloadavg()}", flush=True)
    c0 = time.process_time()
    sample = prepare_sample(seed=args.seed, n_bulk=n_bulk, n_floor=n_floor, threads=1, progress=False)
    rep = sample.metadata["sample"]
    d = rep["r_min"] + rep["r_max"]
    unit = math.sqrt(d / abs(sample.gravity))
    unloaded = sample.copy()
    unloaded.dt = unloaded.contact_time / BA.REFERENCE.dt_fraction
    info = unloaded.relax(tol_force=BA.REFERENCE.tol_force, tol_velocity=BA.REFERENCE.tol_velocity,
                          max_steps=3_000_000, progress=False)
    print(f"sample: {n_bulk}+{n_floor}, prepared + reference unloaded state in {time.process_time() - c0:.1f} s CPU "
          f"({rep['relax_steps']} + {info['steps']} steps)", flush=True)
    x_floor, fz0 = floor_fz(unloaded)
    xs = [unloaded.width * (0.5 + k / args.positions) % unloaded.width for k in range(args.positions)]
    benches = [BA._Bench(unloaded=unloaded, disk=top_disk(unloaded, x), ramp_unit=unit,
                         x_floor=x_floor, fz0=fz0, d=d, max_steps=3_000_000) for x in xs]
    x_cg = np.linspace(0.0, unloaded.width, int(round(unloaded.width / d * 4)), endpoint=False)
    reference = replace(BA.REFERENCE, dt_fraction=args.ref_dt, ramp=args.ref_ramp)

    def shape(dfz: np.ndarray, x0: float) -> dict:
        """Second-moment width of the response about the load, and its floor stress
        at the load for w = 1 and 4 <d> (units F0 / l)."""
        dx = (x_floor - x0 + 0.5 * unloaded.width) % unloaded.width - 0.5 * unloaded.width
        w2 = float(np.sum(-dfz * dx**2) / np.sum(-dfz))
        s1, s4 = (float(-floor_stress_from_forces(x_floor, dfz, unloaded.width, np.array([x0]), w * d)[0])
                  * unloaded.width / 7.0 for w in (1.0, 4.0))
        return {"width_d": math.sqrt(max(w2, 0.0)) / d, "sigma_w1": s1, "sigma_w4": s4}

    refs = []
    for b in benches:
        r = b.load(reference)
        print(f"reference (ramp {args.ref_ramp:g}, t_c/{args.ref_dt:g}, 1e-7/1e-8): {r.steps} steps, {r.cpu_s:.1f} s CPU, "
              f"-sum dfz {-r.dfz.sum():.6f} {shape(r.dfz, float(b.unloaded.positions[b.disk, 0]))}", flush=True)
        refs.append(r)
    rows = []
    print(f"{'method':<8} {'dt_max':>6} {'ramp':>5} {'steps':>8} {'cpu s':>7} {'error':>9} {'peak':>9}", flush=True)
    for spec in args.methods.split(","):
        method, dtm = spec.split(":")
        s = replace(BA.DEFAULTS, method=method, fire_dt_max=float(dtm))
        for ramp in (float(v) for v in args.ramps.split(",")):
            per = []
            for b, ref in zip(benches, refs):
                run = b.load(replace(s, ramp=ramp))
                e = BA._errors(run, ref, unloaded.width, x_floor, x_cg, d)
                x0 = float(b.unloaded.positions[b.disk, 0])
                sh = shape(run.dfz, x0) if run.dfz is not None else {}
                sh_ref = shape(ref.dfz, x0)
                per.append({"x": x0, "status": run.status, "steps": run.steps, "cpu_s": run.cpu_s, **e, **sh,
                            **{f"{k}_change": sh[k] / sh_ref[k] - 1 for k in sh}})
            ok = [p for p in per if p["status"] == "ok"]
            med = lambda k: float(np.median([p[k] for p in ok])) if ok else math.nan  # noqa: E731
            row = {"method": method, "fire_dt_max": float(dtm), "ramp": ramp, "steps": med("steps"),
                   "cpu_s": med("cpu_s"), "error": med("error"), "error_peak": med("error_peak"),
                   "error_peak_max": max((p["error_peak"] for p in ok), default=math.nan),
                   "mean_width_change": float(np.mean([p["width_d_change"] for p in ok])) if ok else math.nan,
                   "mean_sigma_w4_change": float(np.mean([p["sigma_w4_change"] for p in ok])) if ok else math.nan,
                   "runs": per}
            rows.append(row)
            print(f"{method:<8} {dtm:>6} {ramp:>5g} {row['steps']:>8.0f} {row['cpu_s']:>7.2f} {row['error']:>9.2e} "
                  f"{row['error_peak']:>9.2e}  (max peak {row['error_peak_max']:.2e}; mean change of width "
                  f"{row['mean_width_change']:+.2%}, of sigma(w=4<d>) {row['mean_sigma_w4_change']:+.2%})", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "scene": args.scene, "seed": args.seed,
                                         "ref_ramp": args.ref_ramp, "ref_dt": args.ref_dt, "unit": unit,
                                         "reference": [{"steps": r.steps, "cpu_s": r.cpu_s, "dfz": r.dfz.tolist()}
                                                       for r in refs],
                                         "rows": rows}, indent=1, default=float))


if __name__ == "__main__":
    main()
