"""The quasi-static response (`granrs.quasistatic_response`) against DEM point loads:
agreement as the DEM ramp grows, the DEM's slip-stick flips, and the cost.

    python benches/quasistatic_vs_dem.py agree [--sample FILE | --n-bulk 900 --n-floor 40 --seed 5]
        [--F0 0.1 1 7] [--ramps 5 20 40 80] [--loads 3] [--json OUT]
    python benches/quasistatic_vs_dem.py flips --sample FILE [--F0 7] [--ramp 5] [--every 200]
    python benches/quasistatic_vs_dem.py cost --sample FILE [FILE ...] [--loads 2] [--repeat 2] [--variants JSON]
    python benches/quasistatic_vs_dem.py profile --sample FILE [FILE ...] [--loads 2]

``agree``: for each load position and ``F0``, the DEM point load ramped over each T
(in sqrt(<d>/g)), FIRE up to 1 dt, relaxed to ``tol_force = min(1e-7, 1e-6 F0)``
(``tol_velocity`` a tenth), and the quasi-static response; printed: each ramp's
distance to the quasi-static response and the DEM's change between successive ramps,
as a relative L2 distance over the floor disks and as the largest difference over
the peak ``max |dfz|``. A prepared sample (no ``--sample``) is relaxed further to
1e-9 first, as in ``benches/linear_vs_dem.py``.

``flips``: the DEM load relaxed in chunks of ``--every`` steps, the contacts'
statuses (sliding, touching) read between chunks; counted: contacts that start or
stop sliding, open and close, against the quasi-static path's events.

``cost``: CPU seconds (this process, one thread: run with ``RAYON_NUM_THREADS=1
OMP_NUM_THREADS=1``) of the DEM point load with today's defaults and of the
quasi-static response, interleaved, ``--repeat`` times each (SciPy's modules imported
before the first timing); events and steps counted.
``--variants '[{"dem_sleep": false}, {}]'``: each keyword dict in turn at each load
(A B A B in one process), the responses' change against the first variant printed;
a key ``_SPLU_OPTIONS``, ``_REUSE_COLUMNS`` or ``_STATUS_AT_GEOMETRY`` sets that constant
of `granrs.quasistatic`.

``profile``: the quasi-static response of each load under cProfile, its time split by
the own time of the kernels (SuperLU's solves and factorisations, the engine's force
law ``StiffnessCore.at``, the other ``StiffnessCore`` calls, the hand-overs' DEM
relaxations) and the rest (Python and NumPy around them); profiled times, inflated
by the profiler in the rest more than in the kernels.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import granrs
from granrs.bench import machine
from granrs.ensemble import load_positions


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def peak(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def get_sample(a) -> granrs.Simulation:
    if a.sample:
        return granrs.Simulation.load(a.sample[0])
    s = granrs.prepare_sample(seed=a.seed, n_bulk=a.n_bulk, n_floor=a.n_floor, tol_force=1e-7, tol_velocity=1e-8,
                              threads=1, progress=False)
    s.relax(tol_force=1e-9, tol_velocity=1e-10, progress=False)
    s.metadata.setdefault("sample", {}).update(tol_force=1e-9, tol_velocity=1e-10)
    return s


def summary(r) -> str:
    k = r.relax["event_kinds"]
    return (f"{r.relax['events']} events ({', '.join(f'{n} {v}' for n, v in k.items() if v)}), "
            f"{r.relax['steps']} steps, {r.relax['factorisations']} factorisations, {r.relax['solves']} solves, "
            f"{r.relax['force_evaluations']} force evaluations, {r.relax['dem_steps']} DEM steps")


def agree(a) -> None:
    sample = get_sample(a)
    unit = granrs.protocol.default_ramp_time(sample) / granrs.protocol.LOAD_RAMP
    out = []
    for k, x in enumerate(load_positions(sample.width, a.loads)):
        for F0 in a.F0:
            c0 = time.process_time()
            qs = granrs.quasistatic_response(sample, float(x), F0=F0, progress=False)
            print(f"load {k} (x = {x:.1f}) F0 {F0:g}: quasi-static {time.process_time() - c0:.2f} s CPU, {summary(qs)}",
                  flush=True)
            prev = None
            rec = {"load": k, "x": float(x), "F0": F0, "qs_events": qs.relax["event_kinds"], "ramps": []}
            for T in a.ramps:
                tol = min(1e-7, 1e-6 * F0)
                c0 = time.process_time()
                d = granrs.point_load(sample, float(x), F0=F0, ramp_time=T * unit, tol_force=tol,
                                      tol_velocity=tol / 10, fire_dt_max=1.0, max_steps=10_000_000, progress=False)
                row = {"T": T, "steps": d.steps, "cpu_s": time.process_time() - c0,
                       "vs_qs_l2": rel(d.dfz, qs.dfz), "vs_qs_peak": peak(d.dfz, qs.dfz)}
                line = (f"  T {T:5g}: {d.steps:8d} steps {row['cpu_s']:6.1f} s; vs quasi-static: L2 "
                        f"{row['vs_qs_l2']:.2e}, peak {row['vs_qs_peak']:.2e}")
                if prev is not None:
                    row.update(change_l2=rel(d.dfz, prev), change_peak=peak(d.dfz, prev))
                    line += f"; vs previous ramp: L2 {row['change_l2']:.2e}, peak {row['change_peak']:.2e}"
                print(line, flush=True)
                rec["ramps"].append(row)
                prev = d.dfz
            out.append(rec)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"machine": machine(), "records": out}, fh, indent=1)


def flips(a) -> None:
    sample = get_sample(a)
    unit = granrs.protocol.default_ramp_time(sample) / granrs.protocol.LOAD_RAMP
    for x in load_positions(sample.width, a.loads):
        qs = granrs.quasistatic_response(sample, float(x), F0=a.F0[0], progress=False)
        print(f"x = {x:.1f}: quasi-static {summary(qs)}", flush=True)
        sim = sample.copy()
        disk = granrs.top_disk(sample, float(x))
        sim.apply_force([disk], 0.0, -a.F0[0], ramp_time=a.ramp * unit)

        def statuses():
            c = sim.contact_arrays()
            return {(int(i), int(j)): bool(s) for i, j, s in zip(c["i"], c["j"], c["sliding"])}

        before = statuses()
        counts = {"stick->slide": 0, "slide->stick": 0, "open": 0, "close": 0}
        steps = 0
        prep = sample.metadata.get("sample", {})
        while True:
            info = sim.relax(tol_force=prep.get("tol_force", 1e-4), tol_velocity=prep.get("tol_velocity", 1e-5),
                             max_steps=a.every, fire_dt_max=1.0, progress=False)
            steps += info["steps"]
            now = statuses()
            for p, s in now.items():
                if p not in before:
                    counts["close"] += 1
                elif s and not before[p]:
                    counts["stick->slide"] += 1
                elif before[p] and not s:
                    counts["slide->stick"] += 1
            counts["open"] += sum(p not in now for p in before)
            before = now
            if info["converged"] or steps > 5_000_000:
                break
        print(f"  DEM (T = {a.ramp:g}, statuses every {a.every} steps, {steps} steps): {counts}", flush=True)


#: The constants of `granrs.quasistatic` (and of its hand-overs, `granrs._handover`) a
#: variant of ``cost`` may set (as ``_NAME``), and their values at the start.
_SWITCHED = ("SPLU_OPTIONS", "REUSE_COLUMNS", "STATUS_AT_GEOMETRY", "NEAR_CANDIDATES", "HANDOVER_START",
             "HANDOVER_LOCAL", "LOCAL_AFTER", "LOCAL_RADIUS", "LOCAL_MAX_MOVE")
_DEFAULTS: dict = {}


def _import_scipy() -> None:
    """SciPy's modules the path uses, imported before any timing counts them."""
    import scipy.linalg  # noqa: F401
    import scipy.sparse.linalg  # noqa: F401
    import scipy.spatial  # noqa: F401


def _variant(v: dict) -> dict:
    """A variant's keywords of `quasistatic_response`; a key ``_NAME`` sets the
    constant ``NAME`` of `granrs.quasistatic` for it (one of `_SWITCHED`; the others
    back to their values at the start). Returns the keywords without those."""
    from granrs import _handover, quasistatic

    def put(name, value):
        # Where the constant is read (the hand-overs' in their own module), and in
        # the path's module, whose constants the cache keys take.
        for m in (quasistatic, _handover):
            if hasattr(m, name):
                setattr(m, name, value)

    kw = {}
    for k in _DEFAULTS:
        put(k, _DEFAULTS[k])
    for k, val in v.items():
        if k.startswith("_"):
            if k[1:] not in _DEFAULTS:
                raise SystemExit(f"{k}: not a constant of granrs.quasistatic the bench switches ({list(_DEFAULTS)})")
            put(k[1:], val)
        else:
            kw[k] = val
    return kw


def cost(a) -> None:
    import copy

    from granrs import quasistatic as q

    _import_scipy()
    _DEFAULTS.update({k: copy.deepcopy(getattr(q, k)) for k in _SWITCHED})
    variants = json.loads(a.variants) if a.variants else [{}]
    names = [json.dumps(v, sort_keys=True) for v in variants]
    rows = []
    for path in a.sample:
        sample = granrs.Simulation.load(path)
        for x in load_positions(sample.width, a.loads):
            for rep in range(a.repeat):
                c0 = time.process_time()
                d = granrs.point_load(sample, float(x), progress=False)
                dem = time.process_time() - c0
                row, first = [dem], None
                for name, v in zip(names, variants):
                    kw = _variant(v)
                    c0 = time.process_time()
                    qs = granrs.quasistatic_response(sample, float(x), F0=7.0, progress=False, **kw)
                    qcpu = time.process_time() - c0
                    row.append(qcpu)
                    line = (f"{os.path.basename(path)} x = {x:.1f} rep {rep}: DEM {dem:.2f} s CPU ({d.steps} steps), "
                            f"quasi-static{' ' + name if len(variants) > 1 else ''} {qcpu:.2f} s CPU ({summary(qs)}, "
                            f"{qs.relax.get('dem_awake_disk_steps', 0)} awake disk-steps); ratio {dem / qcpu:.2f}; "
                            f"DEM vs quasi-static L2 {rel(d.dfz, qs.dfz):.2e} (peak {peak(d.dfz, qs.dfz):.2e})")
                    if first is None:
                        first = qs.dfz
                    else:
                        line += f"; vs the first variant L2 {rel(qs.dfz, first):.2e} (peak {peak(qs.dfz, first):.2e})"
                    print(line, flush=True)
                rows.append(row)
    _variant({})
    r = np.array(rows)
    dem = r[:, 0]
    print(f"{len(r)} loads: DEM median {np.median(dem):.2f} s, sum {dem.sum():.1f} s")
    for k, name in enumerate(names):
        q = r[:, k + 1]
        print(f"quasi-static {name}: median {np.median(q):.2f} s, sum {q.sum():.1f} s; median ratio "
              f"{np.median(dem / q):.2f} (range {np.min(dem / q):.2f}-{np.max(dem / q):.2f}), ratio of the sums "
              f"{dem.sum() / q.sum():.2f}" + (f"; against the first variant: median {np.median(q / r[:, 1]):.3f}, "
                                              f"sum {q.sum() / r[:, 1].sum():.3f}" if k else ""))


#: The kernels of `profile`: a category and the names (as cProfile gives them) it takes.
_KERNELS = {
    "LU solves": ("'solve' of 'SuperLU'",),
    "LU factorisations": ("gstrf",),
    "force evaluations": ("built-in method at",),
    "other StiffnessCore calls": ("'assemble'", "'blocks'", "'floppy'", "'contacts'", "'increments'",
                                  "'slip_drive'", "'contact_forces'"),
    "hand-overs' DEM": ("'relax' of 'granrs._granrs.Engine'",),
}


def profile(a) -> None:
    import cProfile
    import pstats

    _import_scipy()

    total = dict.fromkeys([*_KERNELS, "rest"], 0.0)
    for path in a.sample:
        sample = granrs.Simulation.load(path)
        for x in load_positions(sample.width, a.loads):
            pr = cProfile.Profile()
            pr.enable()
            qs = granrs.quasistatic_response(sample, float(x), F0=7.0, progress=False)
            pr.disable()
            row = dict.fromkeys(total, 0.0)
            for (_, _, name), (_, _, own, _, _) in pstats.Stats(pr).stats.items():
                kind = next((k for k, pats in _KERNELS.items() if any(p in name for p in pats)), "rest")
                row[kind] += own
            for k, v in row.items():
                total[k] += v
            print(f"{os.path.basename(path)} x = {x:.1f}: {summary(qs)}; profiled {sum(row.values()):.2f} s: "
                  + ", ".join(f"{k} {v:.2f}" for k, v in row.items()), flush=True)
    t = sum(total.values())
    print(f"all: profiled {t:.2f} s: " + ", ".join(f"{k} {v:.2f} ({v / t:.0%})" for k, v in total.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("part", choices=("agree", "flips", "cost", "profile"))
    ap.add_argument("--sample", nargs="+", default=None)
    ap.add_argument("--n-bulk", type=int, default=900)
    ap.add_argument("--n-floor", type=int, default=40)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--F0", type=float, nargs="+", default=[7.0])
    ap.add_argument("--ramps", type=float, nargs="+", default=[5.0, 20.0, 40.0, 80.0])
    ap.add_argument("--ramp", type=float, default=5.0)
    ap.add_argument("--every", type=int, default=200)
    ap.add_argument("--loads", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", default=None)
    ap.add_argument("--variants", default=None,
                    help="cost: a JSON list of keyword dicts of quasistatic_response, run in turn at each load "
                         f"(keys {', '.join('_' + k for k in _SWITCHED)}: those constants of granrs.quasistatic); "
                         "the first is the reference of the responses' change")
    a = ap.parse_args()
    print(f"machine: {machine()}; load average {os.getloadavg()}", flush=True)
    {"agree": agree, "flips": flips, "cost": cost, "profile": profile}[a.part](a)


if __name__ == "__main__":
    main()
