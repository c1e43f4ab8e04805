"""Does a frictionless floor make the mean point-load response dip? The same ensemble
with and without friction between the grains and the floor disks.

Runs `granrs.reproduce` twice on the paper's scene (3,600 bulk disks on 160 floor
disks), ``--samples`` samples (seeds 0, 1, ...) x 11 point loads at ``--F0``, no
uniform loads and no linearity check:

- ``frictional``: the protocol's samples (the floor's friction is the grains', 0.5);
  these are the paper run's samples, so a cache that holds them is reused;
- ``frictionless``: ``prepare_sample(mu_fixed=0)``: grain-floor contacts without
  friction from the deposition on (the samples are deposited afresh: another key).

and prints, for each, the Gaussian width ``W`` of the mean response (fit at
``w = <d>``), and at ``w = 4 <d>`` the mean response over ``30 <= |x| < 40``,
``40 <= |x| < 50`` and beyond 60 ``<d>`` and its minimum (in ``F0 / l``), with the
hierarchical standard errors of the summaries (whole samples resampled), and the
same bands and minimum of each sample's own mean (its 11 loads). The two
ensembles are independent (different samples), so a difference is weighed against
the two errors combined. Everything goes to ``OUT/frictional`` and
``OUT/frictionless`` (each a `reproduce` output) and ``OUT/frictionless_floor.json``.

    python benches/frictionless_floor.py OUT [--samples 4] [--F0 1] [--cache CACHE] [--n-boot 1000]
    python benches/frictionless_floor.py OUT --n-bulk 150 --n-floor 16 --samples 2 --n-boot 50   # a check

Cost on one thread: the frictionless samples' preparation (about 30 s of CPU each)
and ``2 x samples x 11`` point loads (about 7 s each): 806 s of CPU for the defaults
on a shared 2-core Xeon VM, the frictional samples taken from a cache; ``--samples 10``
on that run's cache, 1,172 s more.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path

import numpy as np
import polars as pl

from granrs.bench import machine
from granrs.reproduce import reproduce

BANDS = ((30.0, 40.0), (40.0, 50.0), (60.0, float("inf")))


def cpu_s() -> float:
    """CPU seconds of this process and of its finished children (the ensemble's workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _bands_of(m: pl.DataFrame) -> dict:
    x, s = np.abs(m["x"].to_numpy()), m["sigma_zz"].to_numpy()
    out = {}
    for lo, hi in BANDS:
        sel = (x >= lo) & (x < hi)
        out[f"mean_{lo:g}_{hi:g}"] = float(s[sel].mean()) if sel.any() else float("nan")
    k = int(np.argmin(s))
    out["min"], out["min_x_d"] = float(s[k]), float(m["x"][k])
    return out


def bands(profiles: Path, w: float = 4.0) -> dict:
    """Mean of the mean response at CG width ``w`` over each band of ``|x|``, and its
    minimum, in F0 / l: of the whole ensemble and of each sample's loads."""
    t = pl.read_parquet(profiles)
    ws = np.unique(t["w"].to_numpy())
    wk = float(ws[np.argmin(np.abs(ws - w))])
    t = t.filter(pl.col("w") == wk)
    out = {"w_d": wk, **_bands_of(t.group_by("x").agg(pl.col("sigma_zz").mean()).sort("x"))}
    out["per_sample"] = {int(k): _bands_of(t.filter(pl.col("sample") == k).group_by("x")
                                          .agg(pl.col("sigma_zz").mean()).sort("x"))
                         for k in sorted(set(t["sample"].to_list()))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--F0", type=float, default=1.0, help="point load, in <m>g (default 1)")
    ap.add_argument("--cache", type=Path, default=None, help="cache of samples and responses (default OUT/cache)")
    ap.add_argument("--n-boot", type=int, default=1000)
    ap.add_argument("--n-bulk", type=int, default=None, help="bulk disks (default the paper's 3,600)")
    ap.add_argument("--n-floor", type=int, default=None, help="floor disks (default the paper's 160)")
    args = ap.parse_args()
    cache = args.cache or args.out / "cache"
    print(f"machine: {machine()}; load average at start: {os.getloadavg()}")
    size = {k: v for k, v in (("n_bulk", args.n_bulk), ("n_floor", args.n_floor)) if v is not None}
    rows = {}
    for name, prep in (("frictional", {}), ("frictionless", {"mu_fixed": 0.0})):
        c0, w0 = cpu_s(), time.perf_counter()
        s = reproduce(args.out / name, cache_dir=cache, max_workers=1, progress=False, n_boot=args.n_boot,
                             n_samples=args.samples, F0=args.F0, uniform_samples=0, linearity_loads=0,
                             prepare_kw=prep, **size)
        tail = {e["x_d"]: e for e in s["tail"]["mean_beyond"]}
        rows[name] = {
            "prepare_kw": prep, "n_e": s["n_e"], "W_d": s["gaussian_fit_W_d"],
            "W_d_stderr": s["gaussian_fit_W_d_stderr"],
            "tail_beyond": {f"{k:g}": {"value": v["value"], "stderr": v["stderr"]} for k, v in tail.items()},
            "tail_min": s["tail"]["min"], "tail_min_x_d": s["tail"]["min_x_d"],
            "bands_w4": bands(args.out / name / "profiles.parquet"),
            "height_d": s["height_d"], "cost": s["cost"],
            "cpu_s": cpu_s() - c0, "wall_s": time.perf_counter() - w0,
        }
        r, led = rows[name], s["cost"]
        made = {k: led[k]["cpu_s"] or 0.0 for k in ("deposition", "final_relaxation")}
        pt = led["loads"]["point"]
        print(f"{name}: {r['n_e']} loads, height {r['height_d']:.2f} <d>; this run {r['cpu_s']:.0f} s CPU "
              f"({r['wall_s']:.0f} s wall); as recorded when made (cached or not): samples "
              f"{made['deposition'] + made['final_relaxation']:.0f} s CPU, point loads {pt['cpu_s'] or 0:.0f} s CPU, "
              f"{(pt['steps'] or 0) / max(pt['n'], 1):.0f} steps per load", flush=True)
    print(f"\nF0 = {args.F0:g} <m>g, {args.samples} samples x 11 loads; errors: hierarchical standard errors")
    print(f"{'':<34} {'frictional':>18} {'frictionless':>18} {'diff / err':>11}")

    def line(label, a, ea, b, eb):
        z = (b - a) / np.hypot(ea, eb) if ea and eb else float("nan")
        print(f"{label:<34} {a:>10.4f} ± {ea:<6.4f} {b:>10.4f} ± {eb:<6.4f} {z:>11.1f}")

    fr, fl = rows["frictional"], rows["frictionless"]
    line("W (<d>), fit at w = <d>", fr["W_d"], fr["W_d_stderr"], fl["W_d"], fl["W_d_stderr"])
    for k in fr["tail_beyond"]:
        a, b = fr["tail_beyond"][k], fl["tail_beyond"][k]
        line(f"mean beyond {k} <d> (F0/l, w = 4)", a["value"], a["stderr"], b["value"], b["stderr"])
    line("tail minimum (F0/l, w = 4)", fr["tail_min"]["value"], fr["tail_min"]["stderr"],
         fl["tail_min"]["value"], fl["tail_min"]["stderr"])
    print(f"{'tail minimum at |x| (<d>)':<34} {fr['tail_min_x_d']['value']:>18.1f} "
          f"{fl['tail_min_x_d']['value']:>18.1f}")
    for k in fr["bands_w4"]:
        if k.startswith("mean_"):
            print(f"{'mean over |x| in ' + k[5:].replace('_', '-') + ' (F0/l)':<34} {fr['bands_w4'][k]:>18.4f} "
                  f"{fl['bands_w4'][k]:>18.4f}")
    print("\nper sample (the mean of its loads at w = 4 <d>, F0/l): |x| in 30-40, 40-50, 60-; minimum at x")
    for name, r in rows.items():
        for k, b in r["bands_w4"]["per_sample"].items():
            print(f"  {name:<13} sample {k}: " + " ".join(f"{b[m]:>8.4f}" for m in b if m.startswith("mean_"))
                  + f"; {b['min']:>8.4f} at {b['min_x_d']:g}")
    (args.out / "frictionless_floor.json").write_text(json.dumps(
        {"machine": machine(), "F0": args.F0, "samples": args.samples, "n_boot": args.n_boot, "runs": rows},
        indent=1))


if __name__ == "__main__":
    main()
