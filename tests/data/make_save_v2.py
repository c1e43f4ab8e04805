"""Writes save_v2.npz and save_v2_after_3000_steps.npz into the folder given: a state
saved by the engine of save format 2, which kept the disks in the given order, and
where that engine took it in the next 3,000 steps (tests/test_save_files.py).

Run with granrs of commit 15b51cc (the last before the engine's spatial order):
``git worktree add /tmp/old 15b51cc``, ``maturin develop --release`` there in a
virtual environment of its own, then ``python make_save_v2.py tests/data``. The
same files come out on any number of threads."""
import sys
import numpy as np
import granrs
from granrs import simulation

assert simulation.SAVE_FORMAT_VERSION == 2, simulation.SAVE_FORMAT_VERSION
out = sys.argv[1]
rng = np.random.default_rng(20)
# A floor of 12 fixed disks and 50 grains dropped on it in a loose, jittered lattice,
# friction, damping below critical, mu_fixed on the floor: settling, with sliding.
scene = granrs.Scene(width=24.0, gravity=1.0, mu=0.5, damping_ratio=0.3, mu_fixed=0.8)
scene.add_disks(np.arange(12) * 2.0 + 1.0, 0.0, rng.uniform(0.9, 1.0, 12), fixed=True)
k = np.arange(50)
scene.add_disks(1.1 + 2.2 * (k % 10) + rng.uniform(-0.05, 0.05, 50), 2.05 + 2.05 * (k // 10),
                rng.uniform(0.5, 1.0, 50))
sim = granrs.Simulation(scene)
sim.set_velocities(rng.normal(0.0, 0.3, (62, 2)) * (~sim.fixed)[:, None])
sim.set_omega(rng.normal(0.0, 0.3, 62) * ~sim.fixed)
sim.run(15000)
top = int(np.argmax(np.where(sim.fixed, -np.inf, sim.positions[:, 1])))
side = int(np.argmin(np.where(sim.fixed, np.inf, np.abs(sim.positions[:, 0] - 5.0) + sim.positions[:, 1])))
sim.apply_force([top, side], [0.5, -0.3], [-2.0, -1.0], ramp_time=5.0)
sim.run(300)
sim.metadata = {"note": "written by save format version 2"}
sim.save(f"{out}/save_v2.npz")
c = sim.contact_arrays()
print("contacts", len(c["i"]), "loaded springs", int(np.sum(c["xi"] != 0)) if "xi" in c else None,
      "sliding", int(np.sum(np.abs(c["ft"]) >= 0.5 * np.abs(c["fn"]) * (1 - 1e-12))), "step", sim.step_count)
print("speed max", np.abs(sim.velocities).max())
start = sim.positions.copy()
sim.run(3000)
print("moved max", np.abs(sim.positions - start).max())
np.savez_compressed(f"{out}/save_v2_after_3000_steps.npz", positions=sim.positions, velocities=sim.velocities,
                    omega=sim.omega, net_forces=sim.net_forces(), net_torques=sim.net_torques())
