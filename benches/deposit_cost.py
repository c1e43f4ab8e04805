"""Where a sample's preparation time goes, and what cheaper settings change.

Prepares the paper's sample (3,600 bulk disks on 160 floor disks, one thread) with
`granrs.prepare_sample` and splits its CPU time into: the engine's steps during the
deposition (``Simulation.run``), the landing checks (contact counts every check),
the insertion of the grains (random sequential adsorption and insertion heights:
the rest of `deposit`), and the final relaxation. For each setting (``--settings``,
keyword=value of `prepare_sample` joined by ``+``, e.g. ``clear_fraction=0.5``) and
seed it prints the split and the sample's statistics (packing fraction,
coordination, sliding contacts, floor forces), so that cheaper settings can be
judged against the seed-to-seed scatter.

    python benches/deposit_cost.py [--seeds 0,1,2] [--settings default,clear_fraction=0.5]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import granrs
from granrs import protocol as P
import importlib

D = importlib.import_module("granrs.protocol.deposit")
from granrs.bench import machine


class Meter:
    """CPU seconds and steps of the wrapped calls."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = {}
        self.steps = 0

    def wrap(self, owner, name: str, key: str):
        orig = getattr(owner, name)

        def timed(*a, **k):
            c0 = time.process_time()
            try:
                return orig(*a, **k)
            finally:
                self.cpu[key] = self.cpu.get(key, 0.0) + time.process_time() - c0
                if key == "run":
                    self.steps += int(a[1] if len(a) > 1 else k["steps"])

        setattr(owner, name, timed)
        return orig


def parse(setting: str) -> dict:
    if setting == "default":
        return {}
    out = {}
    for kv in setting.split("+"):
        k, v = kv.split("=")
        out[k] = v if k == "relax_method" else float(v)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-bulk", type=int, default=3600)
    ap.add_argument("--n-floor", type=int, default=160)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--settings", default="default")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    print(f"machine: {machine()}; load {os.getloadavg()}", flush=True)
    rows = []
    for setting in args.settings.split(","):
        kw = parse(setting)
        for seed in (int(s) for s in args.seeds.split(",")):
            m = Meter()
            orig_run = m.wrap(granrs.Simulation, "run", "run")
            orig_cc = m.wrap(D, "_contact_counts", "checks")
            try:
                c0 = time.process_time()
                s = P.prepare_sample(seed=seed, n_bulk=args.n_bulk, n_floor=args.n_floor, threads=1,
                                     progress=False, **kw)
                total = time.process_time() - c0
            finally:
                granrs.Simulation.run = orig_run
                D._contact_counts = orig_cc
            rep = s.metadata["sample"]
            t = rep["timings"]
            dep = t["deposition_cpu_s"]
            relax = t["relaxation_cpu_s"]
            _, fz = P.floor_fz(s)
            row = {"setting": setting, "seed": seed, "cpu_s": total, "deposition_cpu_s": dep,
                   "run_cpu_s": m.cpu.get("run", 0.0), "check_cpu_s": m.cpu.get("checks", 0.0),
                   "insertion_cpu_s": dep - m.cpu.get("run", 0.0) - m.cpu.get("checks", 0.0),
                   "deposition_steps": rep["deposition_steps"], "layers": rep["layers"],
                   "relax_cpu_s": relax, "relax_steps": rep["relax_steps"], "converged": rep["converged"],
                   "packing_fraction": rep["packing_fraction"], "coordination": rep["coordination"],
                   "n_rattlers": rep["n_rattlers"], "n_sliding": rep["n_sliding"],
                   "n_near_sliding": rep["n_near_sliding"], "height_d": rep["height_d"],
                   "floor_fz_cv": float(np.std(fz) / abs(np.mean(fz)))}
            rows.append(row)
            print(f"{setting:<28} seed {seed}: total {total:5.1f} s CPU = deposition {dep:5.1f} (steps {row['run_cpu_s']:.1f}"
                  f" in {row['deposition_steps']}, checks {row['check_cpu_s']:.1f}, insertion {row['insertion_cpu_s']:.1f}; "
                  f"{row['layers']} layers) + relaxation {relax:5.1f} ({rep['relax_steps']} steps) | phi "
                  f"{row['packing_fraction']:.4f} z {row['coordination']:.3f} sliding {row['n_sliding']} "
                  f"near {row['n_near_sliding']} h {row['height_d']:.2f} floor cv {row['floor_fz_cv']:.3f}",
                  flush=True)
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
