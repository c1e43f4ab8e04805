"""Fingerprints of the state after short runs of the bench piles (positions,
velocities, spins, net forces and torques, contact history), for checking that a
change of the engine leaves every bit as it was:

    python benches/bits_check.py > before.txt   # on the old build
    python benches/bits_check.py | diff before.txt -

``--force-parallel`` runs the parallel loops on two threads at every size (the
3,760-disk pile included); its lines must equal the default's.
"""
import argparse
import hashlib

import numpy as np

from granrs.bench import base_pile, tiled


def digest(sim) -> str:
    h = hashlib.sha256()
    for a in (sim.positions, sim.velocities, sim.omega, sim.net_forces(), sim.net_torques()):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(np.asarray(sim._engine.pairs_history()).tobytes() if hasattr(sim._engine, "pairs_history") else b"")
    h.update(str(sim.contacts().sort(["i", "j"]).to_numpy().tobytes()).encode())
    return h.hexdigest()[:16]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--force-parallel", action="store_true")
    a = ap.parse_args()
    base = base_pile(progress=False)
    for copies, steps in ((1, 3000), (7, 400)):
        for t in (1, 2):
            sim, _ = tiled(base, copies, threads=t, force_parallel=a.force_parallel)
            # Stir the pile so that contacts open, close and slide.
            rng = np.random.default_rng(1)
            v = rng.normal(0, 0.3, sim.positions.shape)
            v[sim.fixed] = 0
            sim.set_velocities(v)
            sim.run(steps)
            print(copies, t, digest(sim), sim.neighbor_rebuilds, flush=True)


if __name__ == "__main__":
    main()
