"""Figures of docs/protocol-cost.md from the JSON files the benches write.

    python benches/plot_protocol_cost.py docs/accuracy/ramp_front.json [FIRE.json] --out docs/accuracy
writes ``ramp_front.png`` (steps per point load against the response's peak error
for each ramp and relaxation) and, given the JSON of ``fire_diagnosis.py --json``,
``fire_variants.png`` (relaxation steps of the pile released from rest, per FIRE
variant).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def ramp_front(doc: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    groups: dict[tuple, list] = {}
    for r in doc["rows"]:
        groups.setdefault((r["method"], r["fire_dt_max"]), []).append(r)
    for n, ((m, dtm), rows) in enumerate(sorted(groups.items())):
        xs, ys = [r["steps"] for r in rows], [r["error_peak"] for r in rows]
        ax.plot(xs, ys, "o-", color=f"C{n}", label=f"{m} up to {dtm:g} dt", lw=1)
        for r in rows:
            ax.annotate(f"{r['ramp']:g}", (r["steps"], r["error_peak"]), textcoords="offset points",
                        xytext=(3, 3), fontsize=7, color=f"C{n}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("steps per point load (t_c/50)")
    ax.set_ylabel("max |dfz - dfz_ref| / max |dfz_ref|")
    ax.set_title(f"load ramp (labels: ramp in sqrt(<d>/g)); reference: ramp {doc['ref_ramp']:g}, "
                 f"t_c/{doc.get('ref_dt', 200):g}, 1e-7/1e-8\n{doc['scene']} scene, seed {doc['seed']}, "
                 f"one load at the middle", fontsize=8)
    ax.grid(True, which="both", alpha=0.2)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fire_variants(doc: dict, path: Path) -> None:
    runs = [r for r in doc["runs"] if "steps" in r]
    fig, ax = plt.subplots(figsize=(6.4, 0.35 * len(runs) + 1.2))
    names = [r["variant"] for r in runs]
    ax.barh(range(len(runs)), [r["steps"] for r in runs], color="C0")
    ax.set_yticks(range(len(runs)), names, fontsize=7)
    ax.invert_yaxis()
    for k, r in enumerate(runs):
        ax.text(r["steps"], k, f" {r['steps']}", va="center", fontsize=7)
    ax.set_xlim(0, 1.15 * max(r["steps"] for r in runs))
    ax.xaxis.set_major_locator(plt.MaxNLocator(5))
    ax.set_xlabel("steps to max|F| < 1e-4 <m>g, max|v| < 1e-5 sqrt(g<d>)\n(and the same for torques and spins)",
                  fontsize=8)
    ax.set_title(f"pile released from rest: {doc['n_bulk']} + {doc['n_floor']} disks, seed {doc['seed']}",
                 fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("ramp", type=Path)
    ap.add_argument("fire", type=Path, nargs="?", default=None)
    ap.add_argument("--out", type=Path, default=Path("docs/accuracy"))
    args = ap.parse_args()
    ramp_front(json.loads(args.ramp.read_text()), args.out / "ramp_front.png")
    if args.fire is not None:
        fire_variants(json.loads(args.fire.read_text()), args.out / "fire_variants.png")


if __name__ == "__main__":
    main()
