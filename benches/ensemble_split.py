"""Are the stated errors right at the paper's scale? Split a large run into disjoint
ensembles of the paper's size and compare their scatter with the errors they state.

    python benches/ensemble_split.py RUN_DIR [--group 10] [--n-boot 200] [--loads SCHEME] [--json OUT]

``RUN_DIR``: a ``reproduce`` output (its ``profiles.parquet``) of S samples. The
samples are split into S / group disjoint ensembles of ``group`` samples (seeds in
order: 0-9, 10-19, ...); each gets its findings and their hierarchical standard
errors (`granrs.analysis.findings`, whole samples resampled), exactly as a
``reproduce`` of that size would report them. Printed per finding: the standard
deviation of the ensembles' values (what the error should be) against the median
of their stated errors (what a user is told), with the ratio; with 10 ensembles the
standard deviation is itself uncertain by about 1/sqrt(2 * 9) = 24%, so a ratio
within about 0.6-1.5 is what honest errors give. ``--loads keep`` or ``resample``
states every finding's error with that one scheme (whole samples only, or their
loads drawn again too) instead of each finding's own, to compare the two.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import polars as pl

from granrs.analysis import ensemble_from_table
from granrs.analysis.findings import FindingsSpec, findings
from granrs.bench import machine

QUANTITIES = ("W_d", "W0_d", "exponent_0.1_10", "exponent_0.1_1", "exponent_1_10", "delta_w_d@0",
              "delta_w_d@10", "tail_mean_40", "tail_mean_60", "tail_min")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--group", type=int, default=10)
    ap.add_argument("--n-boot", type=int, default=200)
    ap.add_argument("--loads", choices=("keep", "resample"), default=None,
                    help="one resampling scheme for every finding (default: each finding's own)")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    table = pl.read_parquet(a.run / "profiles.parquet")
    samples = np.sort(table["sample"].unique().to_numpy())
    n_groups = len(samples) // a.group
    if n_groups < 3:
        raise SystemExit(f"{len(samples)} samples make {n_groups} groups of {a.group}: need at least 3")
    print(f"{a.run}: {len(samples)} samples -> {n_groups} ensembles of {a.group}; {a.n_boot} replicates each; "
          f"loads: {a.loads or 'each finding its own scheme'}; {machine()}")
    rows = []
    for g in range(n_groups):
        keep = samples[g * a.group:(g + 1) * a.group]
        ens = ensemble_from_table(table.filter(pl.col("sample").is_in(keep.tolist())))
        spec = FindingsSpec.for_ensemble(ens)
        est = findings(ens, spec, n_boot=a.n_boot, seed=g, loads=a.loads)
        rows.append({q: (est[q].value, est[q].stderr) for q in QUANTITIES if q in est})
        print(f"  ensemble {g} (samples {keep[0]}-{keep[-1]}, N_e = {ens.n_e}): "
              + ", ".join(f"{q} {v:.4g} ± {s:.2g}" for q, (v, s) in rows[-1].items() if q in ("W_d", "exponent_0.1_10", "tail_mean_40")))
    out = {"run": str(a.run), "group": a.group, "n_groups": n_groups, "n_boot": a.n_boot, "loads": a.loads or "each finding's own",
           "machine": machine(),
           "quantities": {}}
    print(f"\n{'finding':<18} {'sd of values':>13} {'median stated':>14} {'ratio':>6}   values")
    for q in QUANTITIES:
        vals = np.array([r[q][0] for r in rows if q in r])
        errs = np.array([r[q][1] for r in rows if q in r])
        ok = np.isfinite(vals) & np.isfinite(errs)
        if ok.sum() < 3:
            continue
        sd = float(np.std(vals[ok], ddof=1))
        med = float(np.median(errs[ok]))
        ratio = sd / med if med > 0 else math.nan
        out["quantities"][q] = {"values": vals.tolist(), "stated_errors": errs.tolist(), "sd_of_values": sd,
                                "median_stated_error": med, "ratio": ratio}
        print(f"{q:<18} {sd:>13.4g} {med:>14.4g} {ratio:>6.2f}   " + " ".join(f"{v:.4g}" for v in vals))
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
