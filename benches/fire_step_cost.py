"""What a FIRE step costs against a plain engine step, on the paper's sample (one thread).

The sample: the paper's pile of seed 0 (3,600 bulk disks on 160 floor disks) as
`prepare_sample` leaves it after the deposition (every grain in and landed, before
the final relaxation; built once with ``max_relax_steps=1`` and cached under
``--cache``, the same file as ``fire_diagnosis.py``'s), and the same pile relaxed
(the sample the loads start from, cached too). Measured in one process, on one
thread (``RAYON_NUM_THREADS=1``):

- ``point``: the point load of the protocol at the middle of the box
  (`granrs.protocol.point_load`'s defaults: 7 <m>g, ramp `LOAD_RAMP`, FIRE up to
  `LOAD_FIRE_DT_MAX` dt) relaxed to the static state;
- ``run``: a plain `Simulation.run` of as many steps on the same loaded sample;
- ``final``: the deposition's final relaxation (FIRE up to 2 dt, from the deposited
  velocities), capped at ``--final-steps`` steps (0: to the end).

Each prints wall and CPU seconds, steps and CPU ns per particle-step (all disks,
fixed ones included, as ``bench engine`` counts them; CPU time, which a busy
machine's preemptions do not inflate), and a digest of the final state
(positions, velocities, spins, net forces and torques): two builds that give the
same digests relaxed every disk to the same bits.

    python benches/fire_step_cost.py one [--json out.json]
    python benches/fire_step_cost.py ab --a DIR_A --b DIR_B [--reps 3]

``ab`` runs ``one`` in fresh processes, alternating the build (``PYTHONPATH=DIR``,
a directory holding a ``granrs`` package with its compiled module), and prints the
medians and the ratios B/A; it says whether the digests of the two builds agree.
OpenBLAS is held to one thread (its idle threads would spin on the other core).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def digest(sim) -> str:
    h = hashlib.sha256()
    for a in (sim.positions, sim.velocities, sim.omega, sim.net_forces(), sim.net_torques()):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def samples(cache: Path):
    import granrs

    cache.mkdir(parents=True, exist_ok=True)
    dep_path = cache / "deposited_3600_160_0.npz"
    if not dep_path.exists():
        s = granrs.prepare_sample(seed=0, n_bulk=3600, n_floor=160, max_relax_steps=1, threads=1, progress=False)
        s.save(dep_path)
    rel_path = cache / "relaxed_3600_160_0.npz"
    if not rel_path.exists():
        s = granrs.Simulation.load(dep_path)
        s.relax(progress=False)
        s.save(rel_path)
    return granrs.Simulation.load(dep_path), granrs.Simulation.load(rel_path)


def timed(f) -> dict:
    w0, c0 = time.perf_counter(), time.process_time()
    steps = f()
    return {"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0, "steps": steps}


def one(cache: Path, final_steps: int) -> dict:
    import granrs
    from granrs.protocol import loads

    deposited, sample = samples(cache)
    n = sample.n_disks
    out: dict = {"granrs": str(Path(granrs.__file__).parent), "n_disks": n, "threads": sample.threads}
    # The point load, as `point_load` applies it (on a copy, the sample's tolerances).
    s = sample.copy()
    disk = loads.top_disk(s, 0.5 * s.width)
    s.apply_force([disk], 0.0, -float(loads.PAPER["F0"]), ramp_time=loads.default_ramp_time(s))
    plain = s.copy()
    d = deposited.copy()
    runs = {
        "point": (s, lambda: int(s.relax(fire_dt_max=loads.LOAD_FIRE_DT_MAX, progress=False)["steps"])),
        "run": (plain, lambda: plain.run(out["point"]["steps"]) or out["point"]["steps"]),
        "final": (d, lambda: int(d.relax(max_steps=final_steps or 10_000_000, progress=False)["steps"])),
    }
    for name, (sim, f) in runs.items():
        r = timed(f)
        r["ns"] = 1e9 * r["cpu_s"] / (r["steps"] * n)
        r["digest"] = digest(sim)
        out[name] = r
    return out


def ab(a: Path, b: Path, reps: int, cache: Path, final_steps: int) -> None:
    from granrs.bench import machine

    env = dict(os.environ, RAYON_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    rows: dict[str, list[dict]] = {"A": [], "B": []}
    samples(cache)  # build the cached piles once, outside the timings
    for r in range(reps):
        for name, path in (("A", a), ("B", b)) if r % 2 == 0 else (("B", b), ("A", a)):
            cmd = [sys.executable, __file__, "one", "--cache", str(cache), "--final-steps", str(final_steps)]
            res = subprocess.run(cmd, env=dict(env, PYTHONPATH=str(path)), capture_output=True, text=True,
                                 check=True)
            row = json.loads(res.stdout.strip().splitlines()[-1])
            rows[name].append(row)
            print(f"rep {r} {name}: " + ", ".join(f"{k} {row[k]['ns']:.2f} ns ({row[k]['steps']} steps)"
                                                  for k in ("point", "run", "final")), flush=True)
    print(f"machine: {machine()}; load average now: {os.getloadavg()}")
    print(f"A: {rows['A'][0]['granrs']}\nB: {rows['B'][0]['granrs']}")
    print("CPU ns per particle-step, medians (wall-clock medians in brackets)")
    print(f"{'':<8} {'A ns':>8} {'B ns':>8} {'B/A':>6} {'[wall B/A]':>10} {'steps':>7}  digests")
    for k in ("point", "run", "final"):
        ma = statistics.median(x[k]["ns"] for x in rows["A"])
        mb = statistics.median(x[k]["ns"] for x in rows["B"])
        wa = statistics.median(x[k]["wall_s"] for x in rows["A"])
        wb = statistics.median(x[k]["wall_s"] for x in rows["B"])
        dig = {x[k]["digest"] for x in rows["A"] + rows["B"]}
        steps = {x[k]["steps"] for x in rows["A"] + rows["B"]}
        print(f"{k:<8} {ma:>8.2f} {mb:>8.2f} {mb / ma:>6.3f} {'[%.3f]' % (wb / wa):>10} "
              f"{'/'.join(map(str, sorted(steps))):>7}  "
              f"{'same' if len(dig) == 1 else 'DIFFER ' + ' '.join(sorted(dig))}")
    for name in ("A", "B"):
        fire = statistics.median(x["point"]["ns"] for x in rows[name])
        run = statistics.median(x["run"]["ns"] for x in rows[name])
        print(f"{name}: FIRE point-load step / plain step = {fire / run:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=("one", "ab"))
    ap.add_argument("--a", type=Path)
    ap.add_argument("--b", type=Path)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--final-steps", type=int, default=30_000)
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "granrs_fire")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if args.mode == "one":
        out = one(args.cache, args.final_steps)
        if args.json:
            args.json.write_text(json.dumps(out, indent=1))
        print(json.dumps(out))
    else:
        ab(args.a, args.b, args.reps, args.cache, args.final_steps)


if __name__ == "__main__":
    main()
