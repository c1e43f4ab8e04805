"""The load ramp in the linear regime: the DEM response to a small point load
against the linear response of the same sample at rest, for each ramp time and
FIRE's largest step; then past the first slip, and at F0 = 1 <m>g, against the
slowest ramp.

    python benches/ramp_linear.py [--part linear|slip|front ...] [--json FILE]

One sample (``prepare_sample(seed, n_bulk, n_floor)``, relaxed further to
``--tol-sample``, as in ``linear_vs_dem.py``). The linear (stick) response per unit
load of ``--candidates`` evenly spaced positions gives each its linear range
(``relax["linear_range"]``: the load at which the linear solution makes a first
contact slip or open). The ``--loads`` positions with the widest range are loaded
in the linear regime (``--F0``, each under a third of the range); the ``--slip``
positions with the narrowest range are loaded past it (``--slip-factors`` times
the range); "vs slowest" is each one's distance to the same load with the
slowest ramp and the first ``--dt-max``. Each DEM load (`granrs.point_load`) is relaxed to
``tol_force = max(1e-9, min(1e-7, 1e-6 F0))``, ``tol_velocity = tol_force / 10``,
and compared with the linear response by the relative L2 distance over the floor
disks of ``dfz / F0``. Part "front" loads the wide-range positions (``--front-on``) at ``--front-F0``
with each ramp of ``--front-ramps`` and compares each with the slowest one and with
the next slower one. Part "tol" repeats the linear-regime loads for ramps
``--tol-ramps`` with ``tol_force = max(1e-10, s F0)`` for each ``s`` of
``--tol-scales``: how much of the distance to the linear response is the static
criterion's.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import granrs
from granrs.bench import machine
from granrs.ensemble import load_positions
from granrs.linear import LinearSolver
from granrs.protocol import default_ramp_time
from granrs.protocol.loads import LOAD_RAMP


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def floats(s: str) -> list[float]:
    return [float(v) for v in s.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--n-bulk", type=int, default=900)
    ap.add_argument("--n-floor", type=int, default=40)
    ap.add_argument("--tol-sample", type=float, default=1e-9)
    ap.add_argument("--candidates", type=int, default=12, help="evenly spaced positions to choose from")
    ap.add_argument("--loads", type=int, default=3, help="positions loaded in the linear regime")
    ap.add_argument("--slip", type=int, default=2, help="positions loaded past their first slip")
    ap.add_argument("--F0", type=floats, default=[0.01, 0.1])
    ap.add_argument("--slip-factors", type=floats, default=[2.0, 5.0, 20.0], help="F0 / first-slip load")
    ap.add_argument("--ramps", type=floats, default=[0, 0.5, 1, 2, 3, 5], help="sqrt(<d>/g)")
    ap.add_argument("--dt-max", type=floats, default=[1.0, 2.0], help="FIRE's largest step / dt")
    ap.add_argument("--front-F0", type=float, default=1.0)
    ap.add_argument("--front-ramps", type=floats, default=[0, 2, 5, 10, 20, 40, 80, 160])
    ap.add_argument("--tol-scales", type=floats, default=[1e-7, 1e-5, 1e-4, 1e-3],
                    help="part tol: tol_force / F0 (floor 1e-10)")
    ap.add_argument("--tol-ramps", type=floats, default=[0, 5])
    ap.add_argument("--front-on", choices=("wide", "narrow", "both"), default="wide",
                    help="part front: the positions with the widest linear range, the narrowest, or both")
    ap.add_argument("--part", nargs="+", choices=("linear", "slip", "tol", "front"), default=["linear", "slip"])
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    print(f"machine: {machine()}; load {os.getloadavg()}", flush=True)
    t0 = time.process_time()
    sample = granrs.prepare_sample(seed=a.seed, n_bulk=a.n_bulk, n_floor=a.n_floor,
                                   tol_force=1e-7, tol_velocity=1e-8, threads=1, progress=False)
    info = sample.relax(tol_force=a.tol_sample, tol_velocity=a.tol_sample / 10, progress=False)
    sample.metadata.setdefault("sample", {}).update(tol_force=a.tol_sample, tol_velocity=a.tol_sample / 10)
    unit = default_ramp_time(sample) / LOAD_RAMP
    sol = LinearSolver(sample, sliding="stick")
    xs = load_positions(sample.width, a.candidates)
    lin = [sol.point_load(float(x), F0=1.0) for x in xs]
    rng = np.array([r.relax["linear_range"] for r in lin])
    print(f"sample {a.n_bulk}+{a.n_floor} seed {a.seed}, relaxed to {a.tol_sample:g} ({info['converged']}) "
          f"in {time.process_time() - t0:.1f} s CPU; dt = {sample.dt:.4g}, sqrt(<d>/g) = {unit:.4g} "
          f"({unit / sample.dt:.0f} steps)", flush=True)
    print("linear range (first slip / opening, <m>g) per position: "
          + ", ".join(f"x={x:.1f}: {v:.3g}" for x, v in zip(xs, rng)), flush=True)
    order = np.argsort(rng)
    wide = sorted(order[::-1][:a.loads].tolist())
    narrow = sorted(order[:a.slip].tolist())
    rows: list[dict] = []

    def load(k: int, F0: float, ramp: float, dtm: float, tol_f: float | None = None) -> tuple[dict, np.ndarray]:
        tol_f = max(1e-9, min(1e-7, 1e-6 * F0)) if tol_f is None else tol_f
        c1 = time.process_time()
        r = granrs.point_load(sample, float(xs[k]), F0=F0, ramp_time=ramp * unit, fire_dt_max=dtm,
                              tol_force=tol_f, tol_velocity=tol_f / 10, progress=False)
        resp = r.dfz / F0
        row = {"x": float(xs[k]), "linear_range": float(rng[k]), "F0": F0, "ramp": ramp, "fire_dt_max": dtm,
               "tol_force": tol_f, "steps": r.steps, "converged": bool(r.relax["converged"]), "cpu_s": time.process_time() - c1,
               "err_stick": rel(resp, lin[k].dfz)}
        return row, resp

    def regime(part: str, cases: list[tuple[int, float]]) -> None:
        print(f"\n[{part}] {'x':>6} {'range':>7} {'F0':>7} {'dt_max':>6} {'ramp':>5} {'steps':>7} {'cpu s':>6} "
              f"{'err stick':>9} {'vs slowest':>9}", flush=True)
        for k, F0 in cases:
            ref = None
            for dtm in a.dt_max:
                for ramp in sorted(a.ramps, reverse=True):
                    row, resp = load(k, F0, ramp, dtm)
                    ref = resp if ref is None else ref
                    row["part"] = part
                    row["vs_slowest"] = rel(resp, ref)
                    rows.append(row)
                    print(f"[{part}] {row['x']:6.1f} {row['linear_range']:7.3g} {F0:7.3g} {dtm:6g} {ramp:5g} "
                          f"{row['steps']:7d} {row['cpu_s']:6.2f} {row['err_stick']:9.2e} {row['vs_slowest']:9.2e}"
                          + ("" if row["converged"] else "  NOT CONVERGED"), flush=True)

    if "linear" in a.part:
        regime("linear", [(k, F0) for k in wide for F0 in a.F0])
    if "slip" in a.part:
        regime("slip", [(k, round(f * float(rng[k]), 4)) for k in narrow for f in a.slip_factors])
    if "tol" in a.part:
        print(f"\n[tol] {'x':>6} {'F0':>7} {'dt_max':>6} {'ramp':>5} {'tol/F0':>7} {'steps':>7} {'cpu s':>6} "
              f"{'err stick':>9}", flush=True)
        for k in wide:
            for F0 in a.F0:
                for dtm in a.dt_max:
                    for ramp in a.tol_ramps:
                        for sc in a.tol_scales:
                            row, _ = load(k, F0, ramp, dtm, max(1e-10, sc * F0))
                            row["part"] = "tol"
                            row["tol_scale"] = sc
                            rows.append(row)
                            print(f"[tol] {row['x']:6.1f} {F0:7.3g} {dtm:6g} {ramp:5g} {sc:7.0e} {row['steps']:7d} "
                                  f"{row['cpu_s']:6.2f} {row['err_stick']:9.2e}"
                                  + ("" if row["converged"] else "  NOT CONVERGED"), flush=True)
    if "front" in a.part:
        print(f"\n[front] F0 {a.front_F0:g}, FIRE up to {a.dt_max[0]:g} dt; vs slowest = against ramp "
              f"{max(a.front_ramps):g}, vs next = against the next slower ramp", flush=True)
        front = {"wide": wide, "narrow": narrow, "both": sorted(set(wide) | set(narrow))}[a.front_on]
        for k in front:
            resp = {}
            for ramp in sorted(a.front_ramps, reverse=True):
                row, resp[ramp] = load(k, a.front_F0, ramp, a.dt_max[0])
                row["part"] = "front"
                rows.append(row)
            slow = max(a.front_ramps)
            ramps = sorted(a.front_ramps)
            for i, ramp in enumerate(ramps):
                row = next(r for r in rows if r["part"] == "front" and r["x"] == float(xs[k]) and r["ramp"] == ramp)
                row["vs_slowest"] = rel(resp[ramp], resp[slow])
                row["vs_next"] = rel(resp[ramp], resp[ramps[i + 1]]) if i + 1 < len(ramps) else None
                print(f"[front] x {row['x']:6.1f} range {row['linear_range']:.3g} ramp {ramp:5g}: {row['steps']:7d} steps "
                      f"{row['cpu_s']:6.2f} s, vs slowest {row['vs_slowest']:.2e}, vs next "
                      f"{row['vs_next'] if row['vs_next'] is None else format(row['vs_next'], '.2e')}, "
                      f"vs linear {row['err_stick']:.2e}", flush=True)
    print(f"\nload {os.getloadavg()}; total {time.process_time() - t0:.0f} s CPU", flush=True)
    if a.json:
        a.json.write_text(json.dumps({"machine": machine(), "seed": a.seed, "n_bulk": a.n_bulk, "n_floor": a.n_floor,
                                      "tol_sample": a.tol_sample, "unit": unit, "dt": sample.dt,
                                      "positions": xs.tolist(), "linear_range": rng.tolist(), "rows": rows},
                                     indent=1))


if __name__ == "__main__":
    main()
