"""What sleeping changes in a prepared sample: statistics over many seeds.

Each seed's sample is prepared twice on one thread, `prepare_sample(seed, n_bulk,
n_floor)` without sleeping and with ``sleep=VARIANT`` (the deposition's runs and/or
the final relaxation), and measured: packing fraction, coordination without
rattlers, contacts at >= 95% of the Coulomb bound, the floor forces' std / mean,
and the incremental Poisson ratio nu of a uniform load of 7 <m>g on the top layer
(`granrs.protocol.poisson_ratio`, relaxed without sleeping). Printed: per seed, and
for each statistic the mean and its standard error over the seeds for both, the
mean of the paired differences with its standard error, and the difference in
units of the seed-to-seed standard deviation; the cost: engine steps and awake
disk-steps of the deposition and of the final relaxation, CPU seconds.

    python benches/sleep_deposition.py [--n-bulk 1200 --n-floor 80] [--seeds 0-19]
                                       [--variant staged] [--json out.json]
                                       [--plain-from earlier.json] [--append]

``--plain-from`` takes the plain rows of an earlier run (the same bits: they are not
prepared again; their CPU seconds are then the earlier run's, not interleaved).
``--append`` keeps the rows already in ``--json`` (the same variant) and prepares only
the seeds they lack, so a run can be extended to more seeds or resumed.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import granrs
from granrs.bench import machine
from granrs.protocol import poisson_ratio
from granrs.protocol.report import floor_fz

#: name: `prepare_sample`'s ``sleep``.
VARIANTS: dict[str, dict] = {
    "relax staged": {"relax": {"stages": [1e-1, 1e-2, 1e-3]}},
    "relax tol": {"relax": {"stages": []}},
    "relax staged 1e-2": {"relax": {"stages": [1e-2, 1e-3]}},
    "relax staged, wake on sliding": {"relax": {"stages": [1e-1, 1e-2, 1e-3], "wake_sliding": True}},
    "relax staged 1e-3": {"relax": {"stages": [1e-3]}},
    "relax staged, window 100": {"relax": {"stages": [1e-1, 1e-2, 1e-3], "window": 100}},
    "relax staged, window 200": {"relax": {"stages": [1e-1, 1e-2, 1e-3], "window": 200}},
    "relax staged, sleep_fraction 0.1": {"relax": {"stages": [1e-1, 1e-2, 1e-3], "sleep_fraction": 0.1}},
    "relax staged, wake_fraction 0.55": {"relax": {"stages": [1e-1, 1e-2, 1e-3], "wake_fraction": 0.55}},
    "relax staged 1e-2, wake_fraction 0.55": {"relax": {"stages": [1e-2, 1e-3], "wake_fraction": 0.55}},
    "relax staged, sleep_fraction 0.2": {"relax": {"stages": [1e-1, 1e-2, 1e-3], "sleep_fraction": 0.2}},
    "relax staged, sleep_fraction 0.05": {"relax": {"stages": [1e-1, 1e-2, 1e-3], "sleep_fraction": 0.05}},
    "relax staged, sleep_fraction 0.1, window 100": {"relax": {"stages": [1e-1, 1e-2, 1e-3], "sleep_fraction": 0.1,
                                                               "window": 100}},
    "relax staged 1e-2, window 100": {"relax": {"stages": [1e-2, 1e-3], "window": 100}},
    "deposit 1e-3 + relax staged": {"deposit": {"force": 1e-3, "velocity": 1e-4, "wake": 2e-3, "window": 20},
                                    "relax": {"stages": [1e-1, 1e-2, 1e-3]}},
    "deposit 1e-2 + relax staged": {"deposit": {"force": 1e-2, "velocity": 1e-3, "wake": 2e-2, "window": 20},
                                    "relax": {"stages": [1e-1, 1e-2, 1e-3]}},
}

STATS = ["packing_fraction", "coordination", "n_near_sliding", "floor_cv", "nu"]


def measure(seed: int, n_bulk: int, n_floor: int, sleep, with_nu: bool) -> dict:
    c0 = time.process_time()
    sim = granrs.prepare_sample(seed=seed, n_bulk=n_bulk, n_floor=n_floor, threads=1, progress=False, sleep=sleep)
    cpu = time.process_time() - c0
    rep = sim.metadata["sample"]
    _, fz = floor_fz(sim)
    row = {k: rep[k] for k in ("packing_fraction", "coordination", "n_near_sliding", "relax_steps",
                               "deposition_steps", "deposition_awake_disk_steps", "relax_awake_disk_steps")}
    row["floor_cv"] = float(np.std(fz) / abs(np.mean(fz)))
    row["cpu_s"] = cpu
    row["nu"] = poisson_ratio(sim)["nu"] if with_nu else float("nan")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-bulk", type=int, default=1200)
    ap.add_argument("--n-floor", type=int, default=80)
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--variant", default="relax staged", choices=list(VARIANTS))
    ap.add_argument("--no-nu", action="store_true")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--plain-from", type=Path,
                    help="the plain samples' rows of an earlier run (the same bits: not prepared again)")
    ap.add_argument("--append", action="store_true",
                    help="keep the rows already in --json (same variant) and prepare the missing seeds only")
    a = ap.parse_args()
    earlier = {}
    if a.plain_from:
        earlier = {r["seed"]: r["plain"] for r in json.loads(a.plain_from.read_text())["rows"]}
    lo, _, hi = a.seeds.partition("-")
    seeds = list(range(int(lo), int(hi) + 1)) if hi else [int(s) for s in a.seeds.split(",")]
    print(f"machine: {machine()}")
    print(f"prepare_sample({a.n_bulk} bulk, {a.n_floor} floor), one thread, sleep = {VARIANTS[a.variant]}")
    rows = []
    if a.append and a.json and a.json.exists():
        old = json.loads(a.json.read_text())
        if old["sleep"] != VARIANTS[a.variant]:
            raise SystemExit(f"{a.json}: holds variant {old['sleep']}, not {VARIANTS[a.variant]}")
        rows = [r for r in old["rows"] if r["seed"] in seeds]
        print(f"{a.json}: kept seeds {[r['seed'] for r in rows]}")
    done = {r["seed"] for r in rows}
    for seed in seeds:
        if seed in done:
            continue
        # Interleaved: the plain sample, then the sleeping one, seed by seed.
        plain = earlier[seed] if seed in earlier else measure(seed, a.n_bulk, a.n_floor, False, not a.no_nu)
        slept = measure(seed, a.n_bulk, a.n_floor, VARIANTS[a.variant], not a.no_nu)
        rows.append({"seed": seed, "plain": plain, "sleep": slept})
        print(f"seed {seed:>3}: " + "  ".join(f"{k} {plain[k]:.4g}/{slept[k]:.4g}" for k in STATS)
              + f"  relax awake disk-steps {plain['relax_awake_disk_steps']}/{slept['relax_awake_disk_steps']}"
              f"  deposition {plain['deposition_awake_disk_steps']}/{slept['deposition_awake_disk_steps']}"
              f"  CPU s {plain['cpu_s']:.1f}/{slept['cpu_s']:.1f}", flush=True)
        if a.json:
            a.json.write_text(json.dumps({"variant": a.variant, "sleep": VARIANTS[a.variant], "rows": rows}, indent=1))
    rows.sort(key=lambda r: r["seed"])
    n = len(rows)
    print(f"\n{n} seeds: mean ± standard error (plain | sleeping | paired difference | difference / seed-to-seed std"
          " | difference / paired standard error)")
    for k in STATS + ["relax_steps", "relax_awake_disk_steps", "deposition_awake_disk_steps", "cpu_s"]:
        p = np.array([r["plain"][k] for r in rows], float)
        s = np.array([r["sleep"][k] for r in rows], float)
        if np.all(np.isnan(p)):
            continue
        d = s - p
        se = lambda x: x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else float("nan")  # noqa: E731
        print(f"  {k:<28} {p.mean():.5g} ± {se(p):.2g} | {s.mean():.5g} ± {se(s):.2g} | "
              f"{d.mean():+.3g} ± {se(d):.2g} | {d.mean() / p.std(ddof=1) if n > 1 else float('nan'):+.2f} | "
              f"{d.mean() / se(d) if n > 1 and se(d) > 0 else float('nan'):+.1f}")
    for k in ("relax_steps", "relax_awake_disk_steps", "cpu_s"):
        p = sum(r["plain"][k] for r in rows)
        s = sum(r["sleep"][k] for r in rows)
        print(f"  {k}: sleeping / plain, summed over the seeds: {s / p:.3f}")


if __name__ == "__main__":
    main()
