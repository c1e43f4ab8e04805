"""What FIRE with per-disk mixing changes in a prepared sample: statistics over many seeds.

Each seed's sample is prepared twice on one thread: `prepare_sample(seed, n_bulk,
n_floor)` as it is, and the same call with its final relaxation given
``fire={"per_disk_mixing": True}`` (each disk's velocity turned towards its own force
at its own speed, instead of FIRE's mixing with the speed and force of the whole
pile). Everything else is `prepare_sample`'s own code: the floor, the deposition
and the arguments of the final relaxation (the relaxation starts from the
deposition's velocities); the option is added to that one `Simulation.relax` call
only while `prepare_sample` runs (the uniform load of nu is relaxed with plain FIRE
on both samples). Measured: packing fraction, coordination without rattlers,
contacts at >= 95% of the Coulomb bound, the floor forces' std / mean, the
incremental Poisson ratio nu of a uniform load of 7 <m>g on the top layer
(`granrs.protocol.poisson_ratio`), the final relaxation's steps, FIRE restarts and
CPU seconds, and the whole preparation's CPU seconds. Printed: per seed, and for
each statistic the mean and its standard error over the seeds for both, the mean
of the paired differences with its standard error, and the difference in units of
the seed-to-seed standard deviation and of its paired standard error.

    python benches/fire_mixing_deposition.py [--n-bulk 1200 --n-floor 80] [--seeds 0-19]
                                             [--no-nu] [--json out.json] [--append]
                                             [--check-bits SEED]

``--check-bits SEED`` first prepares that seed with the option hook set to
``{"per_disk_mixing": False}`` and checks that positions, velocities and the
relaxation's steps are those of the plain `prepare_sample`, bit for bit (so the
hook changes nothing but the mixing). ``--append`` keeps the rows already in
``--json`` and prepares only the seeds they lack.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import granrs
from granrs.bench import machine
from granrs.protocol import poisson_ratio
from granrs.protocol.report import floor_fz
from granrs.simulation import Simulation

VARIANT = {"per_disk_mixing": True}
STATS = ["packing_fraction", "coordination", "n_near_sliding", "floor_cv", "nu"]
COSTS = ["relax_steps", "relax_restarts", "relax_cpu_s", "cpu_s"]


def prepare(seed: int, n_bulk: int, n_floor: int, fire: dict | None) -> tuple[Simulation, dict]:
    """`prepare_sample` of ``seed`` on one thread, its final relaxation given ``fire``.

    While `prepare_sample` runs, `Simulation.relax` is wrapped: it adds ``fire`` (if
    not None) to the call, which is otherwise `prepare_sample`'s own, and keeps the
    relaxation's info (FIRE restarts, which the sample report does not hold)."""
    infos: list[dict] = []
    plain_relax = Simulation.relax

    def relax(self, *args, **kw):
        if fire is not None:
            if kw.get("fire") is not None:
                raise RuntimeError("prepare_sample's relaxation already sets fire")
            kw["fire"] = dict(fire)
        info = plain_relax(self, *args, **kw)
        infos.append(info)
        return info

    c0 = time.process_time()
    Simulation.relax = relax
    try:
        sim = granrs.prepare_sample(seed=seed, n_bulk=n_bulk, n_floor=n_floor, threads=1, progress=False, sleep=False)
    finally:
        Simulation.relax = plain_relax
    cpu = time.process_time() - c0
    if len(infos) != 1:
        raise RuntimeError(f"prepare_sample called relax {len(infos)} times, expected once")
    return sim, {"cpu_s": cpu, "relax_restarts": int(infos[0]["restarts"])}


def measure(seed: int, n_bulk: int, n_floor: int, fire: dict | None, with_nu: bool) -> dict:
    sim, extra = prepare(seed, n_bulk, n_floor, fire)
    rep = sim.metadata["sample"]
    _, fz = floor_fz(sim)
    row = {k: rep[k] for k in ("packing_fraction", "coordination", "n_near_sliding", "relax_steps",
                               "converged", "max_force", "max_velocity")}
    row["floor_cv"] = float(np.std(fz) / abs(np.mean(fz)))
    row["relax_cpu_s"] = rep["timings"]["relaxation_cpu_s"]
    row["deposition_cpu_s"] = rep["timings"]["deposition_cpu_s"]
    row.update(extra)
    row["nu"] = poisson_ratio(sim)["nu"] if with_nu else float("nan")
    return row


def check_bits(seed: int, n_bulk: int, n_floor: int) -> None:
    plain, _ = prepare(seed, n_bulk, n_floor, None)
    hooked, _ = prepare(seed, n_bulk, n_floor, {"per_disk_mixing": False})
    keys = ("positions", "velocities", "omega")
    same = all(np.array_equal(getattr(plain, k), getattr(hooked, k)) for k in keys)
    steps = (plain.metadata["sample"]["relax_steps"], hooked.metadata["sample"]["relax_steps"])
    print(f"check: seed {seed}, plain prepare_sample against the hook with per_disk_mixing False: "
          f"state {'identical' if same else 'DIFFERENT'} ({', '.join(keys)}), relax steps {steps[0]} / {steps[1]}",
          flush=True)
    if not same or steps[0] != steps[1]:
        raise SystemExit("the hook changes the plain preparation")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-bulk", type=int, default=1200)
    ap.add_argument("--n-floor", type=int, default=80)
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--no-nu", action="store_true")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--append", action="store_true",
                    help="keep the rows already in --json and prepare the missing seeds only")
    ap.add_argument("--check-bits", type=int, metavar="SEED",
                    help="first check that the hook with per_disk_mixing False gives plain bits on SEED")
    a = ap.parse_args()
    lo, _, hi = a.seeds.partition("-")
    seeds = list(range(int(lo), int(hi) + 1)) if hi else [int(s) for s in a.seeds.split(",")]
    print(f"machine: {machine()}")
    print(f"prepare_sample({a.n_bulk} bulk, {a.n_floor} floor), one thread, final relaxation fire = {VARIANT}")
    if a.check_bits is not None:
        check_bits(a.check_bits, a.n_bulk, a.n_floor)
    rows = []
    if a.append and a.json and a.json.exists():
        old = json.loads(a.json.read_text())
        if (old["n_bulk"], old["n_floor"], old["fire"]) != (a.n_bulk, a.n_floor, VARIANT):
            raise SystemExit(f"{a.json}: holds another scene or variant")
        rows = [r for r in old["rows"] if r["seed"] in seeds]
        print(f"{a.json}: kept seeds {[r['seed'] for r in rows]}")
    done = {r["seed"] for r in rows}
    for seed in seeds:
        if seed in done:
            continue
        # Interleaved: the plain sample, then the variant, seed by seed.
        plain = measure(seed, a.n_bulk, a.n_floor, None, not a.no_nu)
        var = measure(seed, a.n_bulk, a.n_floor, VARIANT, not a.no_nu)
        rows.append({"seed": seed, "plain": plain, "variant": var})
        print(f"seed {seed:>3}: " + "  ".join(f"{k} {plain[k]:.5g}/{var[k]:.5g}" for k in STATS)
              + f"  relax steps {plain['relax_steps']}/{var['relax_steps']}"
              f"  restarts {plain['relax_restarts']}/{var['relax_restarts']}"
              f"  relax CPU s {plain['relax_cpu_s']:.2f}/{var['relax_cpu_s']:.2f}"
              f"  prepare CPU s {plain['cpu_s']:.2f}/{var['cpu_s']:.2f}", flush=True)
        if a.json:
            a.json.write_text(json.dumps({"n_bulk": a.n_bulk, "n_floor": a.n_floor, "fire": VARIANT,
                                          "machine": machine(), "rows": rows}, indent=1))
    rows.sort(key=lambda r: r["seed"])
    n = len(rows)
    print(f"\n{n} seeds: mean ± standard error (plain | per-disk mixing | paired difference"
          " | difference / seed-to-seed std of plain | difference / paired standard error)")

    def se(x):
        return x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else float("nan")

    for k in STATS + COSTS:
        p = np.array([r["plain"][k] for r in rows], float)
        s = np.array([r["variant"][k] for r in rows], float)
        if np.all(np.isnan(p)):
            continue
        d = s - p
        sd = p.std(ddof=1) if n > 1 else float("nan")
        print(f"  {k:<18} {p.mean():.5g} ± {se(p):.2g} | {s.mean():.5g} ± {se(s):.2g} | "
              f"{d.mean():+.3g} ± {se(d):.2g} | {d.mean() / sd if sd > 0 else float('nan'):+.2f} | "
              f"{d.mean() / se(d) if n > 1 and se(d) > 0 else float('nan'):+.1f}   (plain seed-to-seed std {sd:.3g})")
    for k in COSTS:
        p = sum(r["plain"][k] for r in rows)
        s = sum(r["variant"][k] for r in rows)
        ratios = [r["variant"][k] / r["plain"][k] for r in rows]
        print(f"  {k}: per-disk mixing / plain, summed over the seeds: {s / p:.3f}"
              f" (per seed: median {np.median(ratios):.3f}, {min(ratios):.3f}-{max(ratios):.3f})")
    print(f"  all converged: plain {all(r['plain']['converged'] for r in rows)}, "
          f"per-disk mixing {all(r['variant']['converged'] for r in rows)}")


if __name__ == "__main__":
    main()
