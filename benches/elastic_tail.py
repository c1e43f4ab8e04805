"""Why the mean point-load response has no negative dip: elasticity with the
packing's own Poisson ratio, on a base that does or does not slip.

Reads the output of ``python -m granrs reproduce --out DIR`` (its
``profiles.parquet``, ``summary.json`` and the cached samples) and

1. measures the packing's incremental Poisson ratio on a few of its samples: a
   uniform vertical load on the top layer raises sigma_zz by F/l everywhere; in a
   laterally periodic (confined) 2-D isotropic medium sigma_xx rises by nu times
   that (K0 = lambda / (lambda + 2 mu) = nu in 2-D). Both are coarse-grained
   (Gaussian, w = 3 <d>) over the middle 40% of the pile's height;
2. fits the mean response at w = 4 <d> with the elastic layer of
   `granrs.analysis.elastic_response` (height free, that nu, the same Gaussian
   smoothing), for a bonded (no-slip) base and a frictionless one, and prints each
   model's minimum and its far tail against the data's.

    python benches/elastic_tail.py out            # after reproduce --out out
    python benches/elastic_tail.py out --samples 5 --F0 7 70 --cache CACHE
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import polars as pl
from scipy.optimize import least_squares

import granrs
from granrs.analysis.elastic import elastic_response
from granrs.bench import machine
from granrs.protocol import uniform_load


def poisson_ratio(sample: granrs.Simulation, F0: float) -> tuple[float, float]:
    """(K0 = d sigma_xx / d sigma_zz, d sigma_zz * l / F0) under a uniform vertical load F0."""
    d = sample.mean_diameter
    h = sample.positions[~sample.fixed, 1].max()
    X, Z = np.meshgrid(np.linspace(0, sample.width, 120, endpoint=False), np.linspace(0.3 * h, 0.7 * h, 9))
    pts = np.column_stack([X.ravel(), Z.ravel()])
    s0 = granrs.stress(sample, pts, 3 * d).mean(axis=0)
    s1 = granrs.stress(uniform_load(sample, F0=F0, angle=90.0, progress=False).sim, pts, 3 * d).mean(axis=0)
    ds = s1 - s0
    return float(ds[0, 0] / ds[1, 1]), float(ds[1, 1] * sample.width / F0)


def fit_layer(x, y, width, h0, nu, base, w):
    """Least-squares height of the elastic layer, smoothed by the Gaussian of width w."""
    xs = np.arange(-width / 2, width / 2, 0.25)
    dx = ((xs[:, None] - x[None, :] + width / 2) % width) - width / 2
    smooth = np.exp(-0.5 * (dx / w) ** 2) / (np.sqrt(2 * np.pi) * w) * 0.25

    def model(hh):
        return (elastic_response(xs, h=hh, width=width, base=base, nu=nu) * width) @ smooth

    r = least_squares(lambda p: model(p[0]) - y, x0=[h0], bounds=([2.0], [10 * h0]))
    return float(r.x[0]), model(r.x[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path, help="output directory of `python -m granrs reproduce`")
    ap.add_argument("--samples", type=int, default=3, help="samples for the Poisson ratio (default 3)")
    ap.add_argument("--F0", type=float, nargs="+", default=[7.0], help="uniform load(s), total, in <m>g")
    ap.add_argument("--cache", type=Path, default=None, help="the run's cache (default OUT/cache)")
    ap.add_argument("--w", type=float, default=4.0, help="CG width of the compared profile, in <d>")
    args = ap.parse_args()
    summary = json.loads((args.out / "summary.json").read_text())
    width, height = summary["width_d"], summary["height_d"]
    print(f"machine: {machine()}\nrun: {args.out} ({summary['n_e']} point loads, l = {width:.1f}, "
          f"h = {height:.1f} <d>)\n")
    cache = args.cache or args.out / "cache"
    files = sorted(cache.glob("samples-*/sample_*.npz"))[: args.samples]
    if not files:
        raise SystemExit(f"no cached samples under {cache} (give the run's --cache)")
    nus = []
    for F0 in args.F0:
        for f in files:
            k0, gain = poisson_ratio(granrs.Simulation.load(f), F0)
            nus.append(k0)
            print(f"uniform load {F0:g} <m>g on {f.name}: d sigma_zz = {gain:.3f} F0/l, K0 = nu = {k0:.3f}")
    nu = float(np.mean(nus))
    print(f"\nPoisson ratio: {nu:.3f} +- {np.std(nus, ddof=1) / np.sqrt(len(nus)) if len(nus) > 1 else 0:.3f}\n")
    df = pl.read_parquet(args.out / "profiles.parquet").filter(pl.col("w") == args.w)
    if df.height == 0:
        raise SystemExit(f"no profile at w = {args.w} <d> in {args.out / 'profiles.parquet'}")
    m = df.group_by("x").agg(pl.col("sigma_zz").mean()).sort("x")
    x, y = m["x"].to_numpy(), m["sigma_zz"].to_numpy()
    mid, far = (np.abs(x) >= 40) & (np.abs(x) < 60), np.abs(x) >= 60
    print(f"mean response at w = {args.w:g} <d>, in F0/l: data 40<=|x|<60 {y[mid].mean():+.4f}, "
          f"|x|>=60 {y[far].mean():+.4f}, min {y.min():+.4f}")
    print(f"{'base':>13} {'nu':>5} {'h fit':>6} {'rms':>7} {'min':>8} {'at |x|':>6} {'40-60':>8} {'>=60':>8}")
    for base in ("bonded", "frictionless"):
        for n in sorted({0.2, 0.3, round(nu, 3)}):
            h, f = fit_layer(x, y, width, height, n, base, args.w)
            print(f"{base:>13} {n:>5.3g} {h:>6.1f} {np.sqrt(np.mean((f - y) ** 2)):>7.4f} {f.min():>+8.4f} "
                  f"{abs(x[np.argmin(f)]):>6.0f} {f[mid].mean():>+8.4f} {f[far].mean():>+8.4f}")


if __name__ == "__main__":
    main()
