"""How often the hierarchical 95 % intervals cover the truth, on synthetic ensembles.

    python benches/bootstrap_coverage.py [--ensembles 200] [--boot 400]

Ensembles of 10 samples x 11 loads (the paper's shape) from
`granrs.synthetic.synthetic_ensemble` with a share ``rho`` of the noise's variance
common to a sample's loads (0, 0.3, 0.8), so that the true mean response is known.
For each resampling scheme of `granrs.analysis.resampling` (``keep``: whole samples,
the default; ``resample``: samples, then loads within them) it prints the coverage of
the 95 % interval and the standard deviation of the z-scores ``(value − truth)/stderr``
for three quantities: the mean response at ``x = 0`` (``w = 1 <d>``), the Gaussian
half-width ``W`` fitted to the mean profile (``w = 1 <d>``) and the tail mean beyond
``|x| = 20 <d>`` (``w = 4 <d>``). With 200 ensembles a coverage has a binomial error
of 1.5 %; a z-score standard deviation, with errors from 10 samples, is expected near
``√(9/7) = 1.13`` (a Student t with 9 degrees of freedom), not 1.
"""

import argparse
import json
import time

import numpy as np

from granrs.analysis import ensemble_from_table, fit_gaussian
from granrs.analysis.resampling import hierarchical_bootstrap
from granrs.bench import machine
from granrs.synthetic import mean_response, synthetic_ensemble

X = np.arange(-40.0, 41.0, 2.0)
W = np.array([1.0, 4.0])


def coverage(S, L, rho, loads, n_ens, n_boot):
    m = mean_response(X, W, 170.0, 17.5)
    ix = int(np.argmin(np.abs(X)))
    far = np.abs(X) > 20
    truth = {"center": m[0, ix], "W": fit_gaussian(X, m[0]).W, "tail": m[1, far].mean()}
    hits = dict.fromkeys(truth, 0)
    z = {k: [] for k in truth}
    for e in range(n_ens):
        v = ensemble_from_table(synthetic_ensemble(S, L, x=X, w=W, noise=0.6, sample_share=rho, seed=1000 + e),
                                order="sample").values

        def stat(idx, v=v):
            mm = v[idx].mean(axis=0)
            return {"center": mm[0, ix], "W": fit_gaussian(X, mm[0]).W, "tail": mm[1, far].mean()}

        est = hierarchical_bootstrap(np.repeat(np.arange(S), L), stat, n_boot=n_boot, seed=e, loads=loads)
        for k, t in truth.items():
            lo, hi = est[k].ci95
            hits[k] += lo <= t <= hi
            z[k].append((est[k].value - t) / est[k].stderr)
    return {k: {"coverage": hits[k] / n_ens, "z_sd": float(np.std(z[k]))} for k in truth}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ensembles", type=int, default=200)
    p.add_argument("--boot", type=int, default=400)
    p.add_argument("--json", default=None, help="also write the records here")
    a = p.parse_args()
    print(f"{a.ensembles} synthetic ensembles of 10 x 11, {a.boot} replicates each; {machine()}")
    print(f"{'rho':>5} {'loads':<9}" + "".join(f"{q + ' cover':>14}{'z_sd':>7}" for q in ("center", "W", "tail")))
    recs = []
    t0 = time.perf_counter()
    for rho in (0.0, 0.3, 0.8):
        for loads in ("keep", "resample"):
            r = coverage(10, 11, rho, loads, a.ensembles, a.boot)
            recs.append({"rho": rho, "loads": loads, **r})
            print(f"{rho:>5.1f} {loads:<9}" + "".join(f"{r[q]['coverage']:>14.3f}{r[q]['z_sd']:>7.2f}"
                                                      for q in ("center", "W", "tail")), flush=True)
    print(f"{time.perf_counter() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(recs, fh, indent=1)


if __name__ == "__main__":
    main()
