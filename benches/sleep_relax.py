"""Which relaxation lets a deposited pile settle region by region: sleeping disks.

The piles: `prepare_sample(seed, n_bulk, n_floor, max_relax_steps=1, sleep=False)`
(every grain in and landed, before the final relaxation), built once and cached under
``--cache``. Each variant relaxes a copy on one thread to the protocol's
tolerances (1e-4 <m>g, 1e-5 sqrt(g<d>)), either released from rest (velocities
and spins set to 0, as `benches/fire_diagnosis.py`) or as `prepare_sample` does
(``--as-deposited``: the velocities the deposition left). Printed per variant and
seed: steps, awake disk-steps (free disks integrated, summed over the steps; the
engine's own count), their ratio to the plain relaxation's steps x free disks,
pairs evaluated per step, sleeps, wakes, CPU seconds, and the largest change of
a floor disk's vertical force against the plain relaxation (in <m>g).

    python benches/sleep_relax.py [--n-bulk 1200 --n-floor 80] [--seeds 0,1,2,3]
                                  [--variants plain,tol,staged] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import granrs
from granrs.bench import machine

#: name: relax's ``sleep`` (None: no sleeping).
VARIANTS: dict[str, dict | None] = {
    "plain": None,
    "tol": {"stages": []},
    "tol w5": {"stages": [], "window": 5},
    "staged 1e-2,1e-3": {"stages": [1e-2, 1e-3]},
    "staged 1e-1..1e-3": {"stages": [1e-1, 1e-2, 1e-3]},
    # `granrs.protocol.SAMPLE_SLEEP`'s relaxation: what `prepare_sample` does by default.
    "staged 1e-1..1e-3 s0.05": {"stages": [1e-1, 1e-2, 1e-3], "sleep_fraction": 0.05},
    "staged 1e-2,1e-3 w5": {"stages": [1e-2, 1e-3], "window": 5},
    "staged 1e-2,1e-3 s0.1": {"stages": [1e-2, 1e-3], "sleep_fraction": 0.1},
}


def pile(cache: Path, n_bulk: int, n_floor: int, seed: int) -> granrs.Simulation:
    path = cache / f"pile_{n_bulk}_{seed}.npz"
    if path.exists():
        return granrs.Simulation.load(path)
    sim = granrs.prepare_sample(seed=seed, n_bulk=n_bulk, n_floor=n_floor, max_relax_steps=1, progress=False,
                                threads=1, sleep=False)
    cache.mkdir(parents=True, exist_ok=True)
    sim.save(path)
    return sim


def relax_variant(base: granrs.Simulation, sleep: dict | None, released: bool) -> dict:
    sim = base.copy()
    if released:
        sim.set_velocities(np.zeros_like(sim.velocities))
        sim.set_omega(np.zeros(len(sim)))
    c0 = time.process_time()
    info = sim.relax(tol_force=1e-4, tol_velocity=1e-5, max_steps=2_000_000, progress=False,
                     **({} if sleep is None else {"sleep": sleep}))
    info["cpu_s"] = time.process_time() - c0
    fixed = sim.fixed
    info["floor_fz"] = sim.net_forces()[fixed, 1]
    info["n_free"] = int((~fixed).sum())
    return info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-bulk", type=int, default=1200)
    ap.add_argument("--n-floor", type=int, default=80)
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--variants", default="plain,tol,staged 1e-2,1e-3")
    ap.add_argument("--as-deposited", action="store_true", help="keep the deposition's velocities")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/granrs_sleep_piles"))
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    names = [v for v in a.variants.split(";")] if ";" in a.variants else a.variants.split(",")
    # "staged 1e-2,1e-3" holds a comma: rejoin the pieces that are not variant names.
    merged, cur = [], ""
    for piece in names:
        cur = piece if not cur else cur + "," + piece
        if cur in VARIANTS:
            merged.append(cur)
            cur = ""
    if cur:
        raise SystemExit(f"unknown variant {cur!r}; known: {list(VARIANTS)}")
    print(f"machine: {machine()}")
    print(f"piles: {a.n_bulk} bulk on {a.n_floor} floor disks, {'as deposited' if a.as_deposited else 'released from rest'},"
          " relaxed to 1e-4 / 1e-5, one thread")
    print(f"{'variant':<30} {'seed':>4} {'steps':>8} {'awake disk-steps':>17} {'vs plain':>9} {'pairs/step':>10}"
          f" {'sleeps':>7} {'wakes':>7} {'CPU s':>7} {'max |dfz| floor':>15}")
    rows = []
    for seed in [int(s) for s in a.seeds.split(",")]:
        base = pile(a.cache, a.n_bulk, a.n_floor, seed)
        ref = None
        for name in (["plain"] if "plain" not in merged else []) + merged:
            info = relax_variant(base, VARIANTS[name], not a.as_deposited)
            if name == "plain":
                ref = info
            plain_ds = ref["steps"] * ref["n_free"]
            dfz = float(np.abs(info["floor_fz"] - ref["floor_fz"]).max())
            row = {k: v for k, v in info.items() if k not in ("floor_fz", "trace")}
            row.update(variant=name, seed=seed, vs_plain=info["awake_disk_steps"] / plain_ds, max_dfz=dfz,
                       plain_steps=ref["steps"])
            rows.append(row)
            print(f"{name:<30} {seed:>4} {info['steps']:>8} {info['awake_disk_steps']:>17} {row['vs_plain']:>9.3f}"
                  f" {info['pairs_per_step']:>10.0f} {info['sleeps']:>7} {info['wakes']:>7} {info['cpu_s']:>7.1f}"
                  f" {dfz:>15.2e}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
