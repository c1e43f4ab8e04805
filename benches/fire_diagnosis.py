"""Why a FIRE relaxation takes the steps it takes (measurements, not guesses).

The pile: the paper's sample (3,600 bulk disks on 160 floor disks, seed 0) right
after `granrs.protocol.deposit` (every grain in and landed, before the final
relaxation), at the engine's step t_c/50, released from rest (all velocities and
spins set to 0). It is built once with the project's own `prepare_sample`
(``max_relax_steps=1``) and cached under ``--cache``.

Each variant relaxes a copy to tol_force 1e-4 <m>g / tol_velocity 1e-5 sqrt(g<d>)
on one thread with a trace of every check (every 10 steps). Printed per variant:
steps, FIRE restarts (P <= 0), CPU seconds, and from the same trace the step at
which shorter criteria would have stopped the same path:

- ``F``: max |F| only; ``F+v``: max |F| and max |v| (no torque or spin residual);
- ``all``: the four residuals (granrs' criterion); ``hold 1``: one passing check
  instead of 3 consecutive ones.

With ``--where 10000,30000,50000,70000`` it also stops the default relaxation
after those steps (the same path: each run starts again from the released pile)
and counts, in the deep bulk (centres below h - 3 <d>) and in all, the disks with
|F| > 1e-2 <m>g and with |v| > 1e-3 sqrt(g<d>), and the free disks with fewer than
two contacts: where the residuals that hold the relaxation up are.

``--rebuild all`` starts instead from a new simulation with the same disks (the
contacts' history starts afresh); ``--rebuild no-loose`` from one without the free
disks that have fewer than two contacts (grains still bouncing or rolling on the
surface).

    python benches/fire_diagnosis.py [--n-bulk 3600 --n-floor 160] [--variants a,b] [--where N,..]
                                     [--rebuild all|no-loose]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import granrs
from granrs.bench import machine

VARIANTS: dict[str, tuple[str, dict]] = {
    # name: (method, fire parameter overrides)
    "fire 2dt (default)": ("fire", {}),
    "fire 1dt": ("fire", {"dt_max_factor": 1.0}),
    "fire 3dt": ("fire", {"dt_max_factor": 3.0}),
    "fire no dt cut": ("fire", {"f_dec": 1.0}),
    "fire2 (Guenole 2dt)": ("fire2", {}),
    "fire2 Bitzek params": ("fire2", {"n_min": 5, "alpha_start": 0.1, "half_step_back": False,
                                      "initial_delay": False, "dt_min_factor": 0.0}),
    "fire2 no half-step back": ("fire2", {"half_step_back": False}),
    "fire2 no initial delay": ("fire2", {"initial_delay": False}),
    "fire2 3dt": ("fire2", {"dt_max_factor": 3.0}),
    "fire stop uphill": ("fire", {"stop_uphill": True}),
    "fire2 stop uphill": ("fire2", {"stop_uphill": True}),
    "fire2 stop uphill 3dt": ("fire2", {"stop_uphill": True, "dt_max_factor": 3.0}),
    "fire per-disk mixing": ("fire", {"per_disk_mixing": True}),
    "fire2 per-disk mixing": ("fire2", {"per_disk_mixing": True}),
    "fire2 per-disk mixing 3dt": ("fire2", {"per_disk_mixing": True, "dt_max_factor": 3.0}),
}


def pile(n_bulk: int, n_floor: int, seed: int, cache: Path) -> granrs.Simulation:
    path = cache / f"deposited_{n_bulk}_{n_floor}_{seed}.npz"
    if path.exists():
        return granrs.Simulation.load(path)
    t0 = time.perf_counter()
    s = granrs.prepare_sample(seed=seed, n_bulk=n_bulk, n_floor=n_floor, max_relax_steps=1, threads=1,
                              progress=False)
    print(f"deposited in {time.perf_counter() - t0:.1f} s", flush=True)
    cache.mkdir(parents=True, exist_ok=True)
    s.save(path)
    return s


def stop_step(tr: dict, keys: tuple[str, ...], tol: dict, hold: int) -> int | None:
    ok = np.ones(len(tr["step"]), dtype=bool)
    for k in keys:
        ok &= tr[k] < tol[k]
    run = 0
    for i, good in enumerate(ok):
        run = run + 1 if good else 0
        if run >= hold:
            return int(tr["step"][i])
    return None


def rebuilt(base: granrs.Simulation, drop_loose: bool) -> granrs.Simulation:
    keep = np.ones(base.n_disks, dtype=bool)
    if drop_loose:
        c = base.contact_arrays()
        cnt = np.bincount(c["i"], minlength=base.n_disks) + np.bincount(c["j"], minlength=base.n_disks)
        keep = base.fixed | (cnt >= 2)
        print(f"dropping {int((~keep).sum())} free disks with fewer than 2 contacts")
    scene = granrs.Scene(**base.params)
    scene.add_disks(base.positions[keep, 0], base.positions[keep, 1], base.radius[keep], mass=base.mass[keep],
                    fixed=base.fixed[keep])
    return granrs.Simulation(scene, dt=base.dt)


def where(base: granrs.Simulation, stops: list[int]) -> None:
    from granrs.protocol import pile_height

    d = float(np.mean(2 * base.radius[~base.fixed]))
    h, n = pile_height(base), base.n_disks
    print(f"pile height {h / d:.2f} <d>; 'deep': centres below h - 3 <d>")
    for steps in stops:
        s = base.copy()
        s.relax(max_steps=steps, progress=False)
        f = np.linalg.norm(s.net_forces(), axis=1)
        v = np.linalg.norm(s.velocities, axis=1) / np.sqrt(d)
        c = s.contact_arrays()
        cnt = np.bincount(c["i"], minlength=n) + np.bincount(c["j"], minlength=n)
        free = ~s.fixed
        deep = free & (s.positions[:, 1] < h - 3 * d)
        print(f"after {steps:6d} steps: |F| > 1e-2: {int((f[free] > 1e-2).sum()):4d} (deep {int((f[deep] > 1e-2).sum()):3d},"
              f" deep max {f[deep].max():.1e}); |v| > 1e-3: {int((v[free] > 1e-3).sum()):4d} (deep "
              f"{int((v[deep] > 1e-3).sum()):3d}, deep max {v[deep].max():.1e}); free disks with < 2 contacts: "
              f"{int(((cnt < 2) & free).sum())}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-bulk", type=int, default=3600)
    ap.add_argument("--n-floor", type=int, default=160)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "granrs_fire")
    ap.add_argument("--variants", default=None, help="comma-separated subset of: " + ", ".join(VARIANTS))
    ap.add_argument("--keep-velocities", action="store_true", help="start from the deposited velocities")
    ap.add_argument("--where", default=None, help="comma-separated step counts (see the module doc)")
    ap.add_argument("--rebuild", choices=("all", "no-loose"), default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    base = pile(args.n_bulk, args.n_floor, args.seed, args.cache)
    if args.rebuild is not None:
        base = rebuilt(base, args.rebuild == "no-loose")
    if not args.keep_velocities:
        base.set_velocities(np.zeros((base.n_disks, 2)))
        base.set_omega(np.zeros(base.n_disks))
    if args.where:
        where(base, [int(v) for v in args.where.split(",")])
        if args.variants is None:
            return
    names = list(VARIANTS) if args.variants is None else [v.strip() for v in args.variants.split(",")]
    print(f"machine: {machine()}; load: {os.getloadavg()}")
    print(f"pile: {base.n_disks} disks ({int((~base.fixed).sum())} free), dt = t_c/"
          f"{base.contact_time / base.dt:.3g}, half the stability limit = {0.5 * base.dt_limit / base.dt:.2f} dt, "
          f"{'deposited velocities' if args.keep_velocities else 'released from rest'}")
    tol = {"max_force": 1e-4, "max_torque": 1e-4, "max_velocity": 1e-5, "max_omega": 1e-5}
    crit = {"F": ("max_force",), "F+v": ("max_force", "max_velocity"),
            "all": ("max_force", "max_torque", "max_velocity", "max_omega")}
    print(f"{'variant':<26} {'steps':>7} {'restarts':>8} {'cpu s':>6} {'F':>7} {'F+v':>7} {'all h1':>7} "
          f"{'last':>14}")
    out = []
    for name in names:
        method, over = VARIANTS[name]
        s = base.copy()
        c0 = time.process_time()
        try:
            info = s.relax(method=method, fire=over or None, trace=True, max_steps=600_000, progress=False)
        except Exception as e:  # an unstable variant is a result too
            print(f"{name:<26} failed: {str(e).splitlines()[0][:90]}", flush=True)
            out.append({"variant": name, "failed": str(e).splitlines()[0]})
            continue
        cpu = time.process_time() - c0
        tr = info["trace"]
        st = {k: stop_step(tr, v, tol, 3) for k, v in crit.items()}
        h1 = stop_step(tr, crit["all"], tol, 1)
        # which residual passed last (granrs' criterion, hold 3)
        first = {k: stop_step(tr, (k,), tol, 3) for k in tol}
        last = max(first, key=lambda k: first[k] or 10**12)
        print(f"{name:<26} {info['steps']:>7} {info['restarts']:>8} {cpu:>6.1f} {st['F']!s:>7} {st['F+v']!s:>7} "
              f"{h1!s:>7} {last:>14}", flush=True)
        out.append({"variant": name, "method": method, "fire": over, "steps": info["steps"],
                    "converged": info["converged"], "restarts": info["restarts"], "cpu_s": cpu,
                    "stop_F": st["F"], "stop_F_v": st["F+v"], "stop_all": st["all"], "stop_all_hold1": h1,
                    "first_pass": first, "dt_factor_mean": float(np.mean(tr["dt_factor"])),
                    "dt_factor_final": float(tr["dt_factor"][-1])})
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "n_bulk": args.n_bulk, "n_floor": args.n_floor,
                                         "seed": args.seed, "keep_velocities": args.keep_velocities,
                                         "runs": out}, indent=1))


if __name__ == "__main__":
    main()
