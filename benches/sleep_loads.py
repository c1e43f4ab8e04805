"""Does sleeping change a point load's floor response? Against the tolerance's own error.

A prepared sample (``--sample file.npz``, a `granrs.Simulation.save` file such as a
cached ensemble sample; or ``prepare_sample(seed, n_bulk, n_floor)`` on one thread)
takes the protocol's point load of `PAPER` F0 on the top disk at each ``--x``
(fractions of the width; `granrs.protocol.point_load`, with its ramp and FIRE step). Each load is relaxed on one thread, in this order:

- ``tol``: the sample's tolerances (the protocol's load), without sleeping;
- each ``--variants`` entry: the same tolerances, with ``relax``'s ``sleep``;
- ``tol/10``: both tolerances divided by 10, without sleeping: the reference.

For each, the floor response ``dfz`` (the floor disks' vertical force, loaded minus
unloaded) is compared with the reference's at every floor disk: printed, relative to
the reference's peak ``max |dfz|``, the largest error over all x and over the far
tail (floor disks farther than ``--tail`` <d> from the load, periodic; where the
sample is that wide), and the far tail's error relative to the tail's own largest
response; the cost: steps, awake disk-steps (the engine's count of free disks
integrated), CPU seconds. The tolerance's own error is the ``tol`` row: sleeping
passes where its errors stay at or below it.

    python benches/sleep_loads.py [--sample sample_0000.npz | --seed 0 --n-bulk 3600 --n-floor 160]
                                  [--x 0.5,0.25] [--variants tol-only,1e-3,1e-2+1e-3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import granrs
from granrs.bench import machine
from granrs.protocol import PAPER, point_load
from granrs.protocol.loads import top_disk
from granrs.protocol.report import bulk_diameter, floor_fz

#: name: relax's ``sleep`` (the stages in <m>g, then the tolerance).
VARIANTS: dict[str, dict] = {
    "tol-only": {"stages": []},
    "1e-3": {"stages": [1e-3]},
    "1e-2+1e-3": {"stages": [1e-2, 1e-3]},
    "1e-1+1e-2+1e-3": {"stages": [1e-1, 1e-2, 1e-3]},
    # Sleeping below 0.05 and waking above 0.1 of the tolerance: the disks at rest
    # are held to the reference's tolerance.
    "tol-only f0.05/0.1": {"stages": [], "sleep_fraction": 0.05, "wake_fraction": 0.1},
}


def relax_load(sample, x0: float, tol_force: float, tol_velocity: float, sleep) -> dict:
    """The protocol's point load at ``x0`` on a copy of ``sample``, relaxed
    (`granrs.protocol.point_load`): dfz, steps, awake disk-steps, CPU seconds."""
    r = point_load(sample, x0, tol_force=tol_force, tol_velocity=tol_velocity, sleep=sleep or False,
                   progress=False)
    if not r.relax["converged"]:
        raise RuntimeError(f"the load at x = {x0} did not converge: {r.relax}")
    return {"dfz": r.dfz.tolist(), "steps": r.steps, "awake_disk_steps": r.disk_steps,
            "sleeps": int(r.relax.get("sleeps", 0)), "cpu_s": r.cpu_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sample", type=Path, help="a saved sample (default: prepare one)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-bulk", type=int, default=3600)
    ap.add_argument("--n-floor", type=int, default=160)
    ap.add_argument("--x", default="0.5,0.25", help="load positions, fractions of the width")
    ap.add_argument("--variants", default="tol-only,1e-3", help=f"of {list(VARIANTS)}")
    ap.add_argument("--tail", type=float, default=40.0, help="the far tail: |x - x_load| > tail <d>")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    variants = [v for v in a.variants.split(",") if v]
    for v in variants:
        if v not in VARIANTS:
            raise SystemExit(f"--variants: {v!r} is not one of {list(VARIANTS)}")
    print(f"machine: {machine()}")
    if a.sample:
        sample = granrs.Simulation.load(a.sample)
        what = str(a.sample)
    else:
        sample = granrs.prepare_sample(seed=a.seed, n_bulk=a.n_bulk, n_floor=a.n_floor, threads=1, progress=False)
        what = f"prepare_sample(seed={a.seed}, n_bulk={a.n_bulk}, n_floor={a.n_floor})"
    prep = sample.metadata.get("sample", {})
    tf, tv = prep.get("tol_force", 1e-4), prep.get("tol_velocity", 1e-5)
    d = bulk_diameter(sample)
    xf, _ = floor_fz(sample)
    print(f"sample: {what}; {len(sample.positions)} disks, width {sample.width / d:.1f} <d>; "
          f"tolerances {tf:g} / {tv:g}; point load {PAPER['F0']} <m>g; one thread")
    out = {"sample": what, "width_d": sample.width / d, "tol_force": tf, "tol_velocity": tv,
           "tail_d": a.tail, "loads": []}
    runs = [("tol", tf, tv, None)] + [(v, tf, tv, VARIANTS[v]) for v in variants] + [("tol/10", tf / 10, tv / 10, None)]
    for frac in (float(s) for s in a.x.split(",")):
        x0 = frac * sample.width
        disk = top_disk(sample, x0)
        xl = sample.positions[disk, 0]
        dx = xf - xl
        dx -= sample.width * np.round(dx / sample.width)
        tail = np.abs(dx) > a.tail * d
        res = {name: relax_load(sample, x0, f, v, s) for name, f, v, s in runs}
        ref = np.array(res["tol/10"]["dfz"])
        peak = np.abs(ref).max()
        tail_peak = np.abs(ref[tail]).max() if tail.any() else float("nan")
        print(f"\nload at x = {frac:g} width (disk {disk}); reference peak {peak:.4g} <m>g; "
              f"{int(tail.sum())} of {len(xf)} floor disks beyond {a.tail:g} <d>, their largest response "
              f"{tail_peak:.3g} <m>g")
        print(f"  {'run':<16} {'max err / peak':>15} {'tail err / peak':>16} {'tail err / tail':>16} "
              f"{'steps':>8} {'awake disk-steps':>17} {'vs tol':>7} {'CPU s':>7}")
        base = res["tol"]
        for name, _, _, _ in runs:
            r = res[name]
            err = np.abs(np.array(r["dfz"]) - ref)
            r["max_err_rel"] = float(err.max() / peak)
            r["tail_err_rel"] = float(err[tail].max() / peak) if tail.any() else float("nan")
            r["tail_err_rel_tail"] = float(err[tail].max() / tail_peak) if tail.any() else float("nan")
            print(f"  {name:<16} {r['max_err_rel']:>15.3e} {r['tail_err_rel']:>16.3e} {r['tail_err_rel_tail']:>16.3e} "
                  f"{r['steps']:>8} {r['awake_disk_steps']:>17} {r['awake_disk_steps'] / base['awake_disk_steps']:>7.3f} "
                  f"{r['cpu_s']:>7.1f}", flush=True)
        out["loads"].append({"x_frac": frac, "disk": disk, "peak": float(peak), "tail_peak": float(tail_peak),
                             "n_tail": int(tail.sum()), "x_floor_rel_d": (dx / d).tolist(),
                             "runs": res})
        if a.json:
            a.json.write_text(json.dumps(out))


if __name__ == "__main__":
    main()
