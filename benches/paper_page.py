"""The tables and figures of ``docs/paper.md`` from ``reproduce`` runs, and again from the
small files they leave in ``docs/runs/`` (so the page can be rebuilt without the runs).

    python benches/paper_page.py collect NAME RUN_DIR [--tables-only]  # RUN_DIR: a reproduce --out
    python benches/paper_page.py figures NAME [NAME ...]  # docs/figures/NAME_*.png
    python benches/paper_page.py tables NAME [NAME ...]   # markdown on stdout

``collect`` (``--tables-only``: without the figures' data) copies what the page needs from a run into ``docs/runs/NAME_*``:
``summary.json``, ``convergence.parquet``, ``moments.npz`` (the figures' means and
standard deviations, `granrs.analysis.EnsembleMoments`), the uniform loads at the
position nearest x = 0 (``uniform_x0.parquet``, Fig. 1's inset) and the far tail of
the mean response (``tail.json``: at w = 4 <d>, folded over ±x, each |x| with its
hierarchical standard error, whole samples resampled). ``figures`` redraws the four
figures and the convergence figure from those files alone; ``tables`` prints the
page's tables (findings with their errors, variance components, the tail around
50 <d>, the cost ledger) with one column per run.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import polars as pl

DOCS = Path(__file__).resolve().parent.parent / "docs"
RUNS = DOCS / "runs"
FIGS = DOCS / "figures"


def _set_docs(docs: Path) -> None:
    global RUNS, FIGS
    RUNS, FIGS = Path(docs) / "runs", Path(docs) / "figures"


#: The far tail's profile: coarse-graining width and the |x| it covers, in <d> (a
#: scene narrower than 60 <d>: the outer half of its |x|).
TAIL_W = 4.0
TAIL_X = (30.0, 90.0)


def collect(name: str, run: Path, n_boot: int = 400, tables_only: bool = False) -> None:
    from granrs import analysis

    run = Path(run)
    RUNS.mkdir(parents=True, exist_ok=True)
    for f in ("summary.json", "convergence.parquet") + (() if tables_only else ("moments.npz",)):
        shutil.copyfile(run / f, RUNS / f"{name}_{f}")
    uni = pl.read_parquet(run / "uniform_profiles.parquet")
    if uni.height and not tables_only:
        x0 = uni["x"].unique().to_numpy()
        x0 = float(x0[np.argmin(np.abs(x0))])
        uni.filter(pl.col("x") == x0).write_parquet(RUNS / f"{name}_uniform_x0.parquet")
    table = pl.read_parquet(run / "profiles.parquet")
    ens = analysis.ensemble_from_table(table)
    iw = int(analysis.nearest_index(ens.w, TAIL_W))
    ax = np.round(np.abs(ens.x), 9)
    lo = min(TAIL_X[0], float(ax.max()) / 2)  # a small scene: its outer half
    xs = np.unique(ax[(ax >= lo) & (ax <= TAIL_X[1])])
    cols = [np.flatnonzero(ax == v) for v in xs]
    prof = np.stack([ens.values[:, iw, c].mean(axis=1) for c in cols], axis=1)  # (n_e, n_x): folded

    def stat(idx):
        m = prof[idx].mean(axis=0)
        return {f"{v:g}": float(m[k]) for k, v in enumerate(xs)}

    est = analysis.hierarchical_bootstrap(ens.sample, stat, n_boot=n_boot, seed=0)
    tail = {"w_d": float(ens.w[iw]), "n_e": ens.n_e, "n_boot": n_boot,
            "x_d": [float(v) for v in xs], "mean": [est[f"{v:g}"].value for v in xs],
            "stderr": [est[f"{v:g}"].stderr for v in xs]}
    (RUNS / f"{name}_tail.json").write_text(json.dumps(tail, indent=1))
    print(f"{name}: copied from {run} into {RUNS}")


def figures(names) -> None:
    from granrs import figures as F
    from granrs.analysis import EnsembleMoments

    FIGS.mkdir(parents=True, exist_ok=True)
    for name in names:
        m = EnsembleMoments.load(RUNS / f"{name}_moments.npz")
        u = RUNS / f"{name}_uniform_x0.parquet"
        uni = pl.read_parquet(u) if u.exists() else None
        F.fig1(m, uniform=uni, path=FIGS / f"{name}_fig1.png")
        F.fig2(m, path=FIGS / f"{name}_fig2.png")
        F.fig3(m, derivatives=m.derivatives, path=FIGS / f"{name}_fig3.png")
        F.fig4(m, path=FIGS / f"{name}_fig4.png")
        F.convergence_figure(pl.read_parquet(RUNS / f"{name}_convergence.parquet"),
                             path=FIGS / f"{name}_convergence.png")
        print(f"{name}: figures in {FIGS}")


def _pm(e: dict, digits: int = 2) -> str:
    v, s = e["value"], e.get("stderr", float("nan"))
    return f"{v:.{digits}f} ± {s:.{digits}f}"


FINDINGS = (
    ("W (Gaussian fit, w = ⟨d⟩), ⟨d⟩", "W_d", 2),
    ("W₀ (convolution check), ⟨d⟩", "W0_d", 2),
    ("exponent of Δσ/σ at x = 0, w = 0.1–10 ⟨d⟩", "exponent_0.1_10", 3),
    ("the same, 0.1–1 ⟨d⟩", "exponent_0.1_1", 3),
    ("the same, 1–10 ⟨d⟩", "exponent_1_10", 3),
    *((f"Δw at x = {x} ⟨d⟩", f"delta_w_d@{x}", 2) for x in (0, 5, 10, 15, 20, 25, 30, 40)),
    ("mean response beyond 40 ⟨d⟩ (w = 4 ⟨d⟩), F₀/l", "tail_mean_40", 4),
    ("the same beyond 60 ⟨d⟩", "tail_mean_60", 4),
    ("the tail's minimum, F₀/l", "tail_min", 4),
    ("where it is, ⟨d⟩", "tail_min_x_d", 1),
    ("linearity (F₀ against 2 × F₀/2), of the peak", "linearity", 3),
)


def tables(names) -> None:
    sums = {n: json.loads((RUNS / f"{n}_summary.json").read_text()) for n in names}
    head = "| quantity | " + " | ".join(
        f"{n} (N_e = {s['n_e']}, {s['response']})" for n, s in sums.items()) + " |"
    print(head)
    print("|---" * (len(names) + 1) + "|")
    for label, key, dig in FINDINGS:
        cells = [(_pm(s["estimates"][key], dig) if key in s["estimates"] else "—") for s in sums.values()]
        print(f"| {label} | " + " | ".join(cells) + " |")
    print()
    print("Variance components (per-load standard deviations: between samples / within a sample):")
    print()
    print("| quantity | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for label, key, dig in FINDINGS:
        cells = []
        for s in sums.values():
            c = s["estimates"].get(key, {}).get("components")
            cells.append("—" if not c else f"{c['between_samples_sd']:.{dig}f} / {c['within_sample_sd']:.{dig}f}")
        if any(c != "—" for c in cells):
            print(f"| {label} | " + " | ".join(cells) + " |")
    print()
    for n in names:
        t = RUNS / f"{n}_tail.json"
        if not t.exists():
            continue
        tail = json.loads(t.read_text())
        x = np.array(tail["x_d"])
        m, se = np.array(tail["mean"]), np.array(tail["stderr"])
        k = int(np.argmin(m))
        print(f"{n}: far tail at w = {tail['w_d']:g} <d> (folded), N_e = {tail['n_e']}: "
              f"lowest {m[k]:.4f} ± {se[k]:.4f} at |x| = {x[k]:g}; "
              + ", ".join(f"{x[i]:g}: {m[i]:.4f} ± {se[i]:.4f}" for i in range(0, len(x), 10)))
    print()
    print("Cost ledger (steps, disk-steps, CPU s of the tasks):")
    for n, s in sums.items():
        c = s.get("cost")
        if c:
            parts = {"deposition": c["deposition"], "final relaxation": c["final_relaxation"],
                     **{f"{k} loads": v for k, v in c["loads"].items()}, "total": c["total"]}
            print(f"- {n}: " + "; ".join(f"{k} {_num(v.get('steps'))} steps, {_num(v.get('disk_steps'))} "
                                         f"disk-steps, {_num(v.get('cpu_s'))} s" for k, v in parts.items()))
        t = s.get("time_log_s", {})
        print(f"  wall {s.get('wall_time_s', float('nan')):.0f} s: " + ", ".join(
            f"{k} {v:.1f}" for k, v in t.items() if isinstance(v, (int, float)) and k.endswith("_s")))


def _num(v) -> str:
    return "?" if v is None else f"{v:.3g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--docs", type=Path, default=DOCS, help="the docs folder (default: the project's)")
    sub = ap.add_subparsers(dest="part", required=True)
    c = sub.add_parser("collect")
    c.add_argument("name")
    c.add_argument("run", type=Path)
    c.add_argument("--n-boot", type=int, default=400)
    c.add_argument("--tables-only", action="store_true", help="no figure data (moments, uniform loads)")
    for part in ("figures", "tables"):
        sub.add_parser(part).add_argument("names", nargs="+")
    a = ap.parse_args()
    _set_docs(a.docs)
    if a.part == "collect":
        collect(a.name, a.run, a.n_boot, a.tables_only)
    elif a.part == "figures":
        figures(a.names)
    else:
        tables(a.names)


if __name__ == "__main__":
    main()
