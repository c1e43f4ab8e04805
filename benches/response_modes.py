"""What the fluctuations of single point-load responses are made of.

Reads ``profiles.parquet`` of ``python -m granrs reproduce --out DIR``. Each
realization's response at w = 4 <d> is fitted by its own Gaussian hump (amplitude
A, centre x0, width W; the intrinsic width is sqrt(W^2 - w^2)). At x = 0 and each w
the script prints the relative ensemble spread of the raw response and of the
residual after subtracting each realization's hump (smoothed to that w), and the
power-law exponents of both over 0.1-1, 1-10 and 0.1-10 <d>.

Caveat: the hump is fitted at w = 4 <d>, so it absorbs the residual's large-scale
part by construction; the residual's exponent above a few <d> is an upper bound on
how fast local fluctuations die out, not a measurement of it. What the script does
show is how much of the spread the three shape parameters carry.

    python benches/response_modes.py out
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import polars as pl
from scipy.optimize import curve_fit


def hump(x, A, x0, W):
    return A * np.exp(-0.5 * ((x - x0) / W) ** 2) / (np.sqrt(2 * np.pi) * W)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path, help="output directory of `python -m granrs reproduce`")
    ap.add_argument("--fit-w", type=float, default=4.0, help="CG width of the hump fits, in <d>")
    args = ap.parse_args()
    df = pl.read_parquet(args.out / "profiles.parquet")
    wf = args.fit_w
    fits = {}
    for (s, load), sub in df.filter(pl.col("w") == wf).sort("x").group_by(["sample", "load"]):
        x, y = sub["x"].to_numpy(), sub["sigma_zz"].to_numpy()
        fits[(s, load)], _ = curve_fit(hump, x, y, p0=[y.sum() * (x[1] - x[0]), 0.0, 15.0])
    P = np.array(list(fits.values()))
    print(f"{len(fits)} realizations; hump fits at w = {wf:g} <d>: A = {P[:, 0].mean():.1f} ± {P[:, 0].std():.1f}, "
          f"x0 spread {P[:, 1].std():.2f} <d>, W = {P[:, 2].mean():.2f} ± {P[:, 2].std():.2f} <d> (mean ± sd)")
    rows = []
    print(f"{'w':>5} {'mean':>8} {'raw sd/mean':>12} {'residual sd/mean':>17}")
    for w in sorted(df["w"].unique().to_list()):
        sub = df.filter((pl.col("w") == w) & (pl.col("x") == 0.0))
        if sub.height == 0:
            continue
        raw = sub["sigma_zz"].to_numpy()
        smooth = []
        for s, load in zip(sub["sample"].to_list(), sub["load"].to_list()):
            A, x0, W = fits[(s, load)]
            smooth.append(hump(0.0, A, x0, np.sqrt(max(W**2 - wf**2, 1.0) + w**2)))
        res = raw - np.array(smooth)
        m = raw.mean()
        rows.append((w, raw.std() / m, res.std() / m))
        print(f"{w:>5.1f} {m:>8.4f} {raw.std() / m:>12.3f} {res.std() / m:>17.3f}")
    R = np.array(rows)
    for lo, hi in ((0.1, 1.0), (1.0, 10.0), (0.1, 10.0)):
        sel = (R[:, 0] >= lo - 1e-9) & (R[:, 0] <= hi + 1e-9)
        e_raw = np.polyfit(np.log(R[sel, 0]), np.log(R[sel, 1]), 1)[0]
        e_res = np.polyfit(np.log(R[sel, 0]), np.log(R[sel, 2]), 1)[0]
        print(f"exponent over {lo:g}-{hi:g} <d>: raw {e_raw:+.2f}, residual {e_res:+.2f}")


if __name__ == "__main__":
    main()
