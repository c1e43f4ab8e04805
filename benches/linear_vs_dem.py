"""The DEM response to small point loads against the linear response of the same
sample at rest, for each sliding status.

    python benches/linear_vs_dem.py [--n-bulk 900 --n-floor 40] [--seeds 5] [--loads 3] [--out FILE.json]
    python benches/linear_vs_dem.py --sample CACHE/samples-*/sample_0000.npz --F0 0.1 1 7

For each sample (prepared, then relaxed further to ``--tol-sample``), each load
position and each ``F0``, the DEM response per unit load (`granrs.point_load`, relaxed
to ``tol_force = max(1e-9, min(1e-7, 1e-6 F0))``, ``tol_velocity = tol_force / 10``;
round-off in the forces of a pile this size is about ``k_n ulp(x) ~ 1e-10``) is compared
with the linear one (`granrs.LinearSolver`) by the relative L2 distance over the floor
disks, ``|dfz_DEM / F0 - dfz_lin| / |dfz_lin|``; each load's ``F0*`` (the sticking
linear response's ``linear_range``: the load at which a first contact reaches the
Coulomb bound or opens) is printed with it. Frictional samples (``mu = 0.5``) are
loaded at F0 = 0.01, 0.1, 1, 7 <m>g, frictionless ones at 1e-4 ... 1e-1 (they are far
more fragile). The statuses are compared at the default tolerance for "on the Coulomb
bound" and at a wide one (``--wide-tol``), where some contacts count as on the bound.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import granrs
from granrs.ensemble import load_positions
from granrs.linear import LIMIT_TOL, LinearSolver


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-bulk", type=int, default=900)
    ap.add_argument("--n-floor", type=int, default=40)
    ap.add_argument("--seeds", type=int, nargs="+", default=[5])
    ap.add_argument("--loads", type=int, default=3)
    ap.add_argument("--mu", type=float, nargs="+", default=[0.5, 0.0])
    ap.add_argument("--tol-sample", type=float, default=1e-9)
    ap.add_argument("--wide-tol", type=float, default=0.05)
    ap.add_argument("--F0", type=float, nargs="+", default=None, help="loads (default: by friction, above)")
    ap.add_argument("--sample", nargs="+", default=None,
                    help="saved samples to use instead of preparing (e.g. a reproduce cache's)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rows = []
    if a.sample:
        a.mu = [granrs.Simulation.load(a.sample[0]).params["mu"]]
        a.seeds = list(range(len(a.sample)))
    for mu in a.mu:
        F0s = a.F0 or ([0.01, 0.1, 1.0, 7.0] if mu > 0 else [1e-4, 1e-3, 1e-2, 1e-1])
        for seed in a.seeds:
            t0 = time.perf_counter()
            if a.sample:
                sample = granrs.Simulation.load(a.sample[seed])
            else:
                sample = granrs.prepare_sample(seed=seed, n_bulk=a.n_bulk, n_floor=a.n_floor, mu=mu,
                                               tol_force=1e-7, tol_velocity=1e-8, threads=1, progress=False)
            info = sample.relax(tol_force=a.tol_sample, tol_velocity=a.tol_sample / 10, progress=False)
            sample.metadata.setdefault("sample", {}).update(tol_force=a.tol_sample, tol_velocity=a.tol_sample / 10)
            print(f"mu {mu} seed {seed}: prepared in {time.perf_counter() - t0:.1f} s, "
                  f"relaxed to {a.tol_sample:g} ({info['converged']})", flush=True)
            solvers = {(s, tol): LinearSolver(sample, sliding=s, limit_tol=tol)
                       for s in ("stick", "slide", "consistent") for tol in (LIMIT_TOL, a.wide_tol)}
            for (s, tol), sol in solvers.items():
                if s == "stick":
                    print(f"  limit_tol {tol:g}: {int(sol.on_bound.sum())} of {len(sol.on_bound)} contacts "
                          f"on the Coulomb bound", flush=True)
            for k, x in enumerate(load_positions(sample.width, a.loads)):
                lin = {}
                for (s, tol), sol in solvers.items():
                    try:
                        lin[f"{s}@{tol:g}"] = sol.point_load(float(x), F0=1.0)
                    except RuntimeError as e:      # a cycle of the consistent statuses
                        print(f"  load {k}: {s}@{tol:g}: {e}", flush=True)
                stick = lin.get(f"stick@{LIMIT_TOL:g}")
                f_star = float(stick.relax["linear_range"]) if stick is not None else float("nan")
                print(f"  load {k}: the sticking linear response stays exact up to F0* = {f_star:.3g} "
                      f"(first event: a contact {stick.relax['first_event'].get('event', '-') if stick else '-'})",
                      flush=True)
                dem = {}
                for F0 in F0s:
                    tol_f = max(1e-9, min(1e-7, 1e-6 * F0))
                    t1 = time.perf_counter()
                    r = granrs.point_load(sample, float(x), F0=F0, tol_force=tol_f, tol_velocity=tol_f / 10,
                                          progress=False)
                    dem[F0] = r.dfz / F0
                    row = {"mu": mu, "seed": seed, "load": k, "F0": F0, "F0_star": f_star, "steps": r.steps,
                           "converged": bool(r.relax["converged"]), "wall_s": time.perf_counter() - t1,
                           **{f"err_{name}": rel(dem[F0], l.dfz) for name, l in lin.items()},
                           "consistent_iterations": lin[f"consistent@{a.wide_tol:g}"].relax["iterations"]
                           if f"consistent@{a.wide_tol:g}" in lin else None}
                    rows.append(row)
                    print(f"  load {k} F0 {F0:g}: {r.steps} steps, " + ", ".join(
                        f"{n} {row['err_' + n]:.2e}" for n in lin), flush=True)
                for F0a, F0b in zip(F0s, F0s[1:]):
                    rows.append({"mu": mu, "seed": seed, "load": k, "pair": [F0a, F0b],
                                 "dem_vs_dem": rel(dem[F0a], dem[F0b])})
    # Medians over loads and samples.
    print("\nmedian relative L2 distance to the linear response (over samples and loads):")
    for mu in a.mu:
        sub = [r for r in rows if r["mu"] == mu and "F0" in r]
        names = sorted({k[4:] for r in sub for k in r if k.startswith("err_")})
        for F0 in sorted({r["F0"] for r in sub}):
            med = {n: float(np.median([r["err_" + n] for r in sub if r["F0"] == F0 and "err_" + n in r]))
                   for n in names}
            print(f"  mu {mu} F0 {F0:g}: " + ", ".join(f"{n} {v:.2e}" for n, v in med.items()))
        pairs = [r for r in rows if r["mu"] == mu and "pair" in r]
        for p in sorted({tuple(r["pair"]) for r in pairs}):
            v = float(np.median([r["dem_vs_dem"] for r in pairs if tuple(r["pair"]) == p]))
            print(f"  mu {mu} DEM {p[0]:g} vs {p[1]:g}: {v:.2e}")
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
