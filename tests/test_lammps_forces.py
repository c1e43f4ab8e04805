"""granrs against a real LAMMPS (the PyPI wheel, a test dependency): the forces and
torques of a granrs packing computed by ``pair_style gran/hooke/history`` with the
same k_n, k_t and μ and damping off, on the packing as given and after steps that
load the tangential springs, and the data file round trip through LAMMPS.

Skipped when the ``lammps`` module is not installed or cannot load.
"""

import numpy as np
import pytest

import granrs
from granrs import lammps as glmp


def _lammps():
    """``(lmp, None)``, or ``(None, why not)``."""
    try:
        from lammps import lammps
    except ImportError:
        return None, "the lammps module is not installed"
    try:
        lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    except Exception as e:  # noqa: BLE001 - a wheel whose libraries do not load
        from conftest import LAMMPS_PRELOAD_ERROR

        return None, f"the lammps module does not load ({e}; {LAMMPS_PRELOAD_ERROR or 'MPI preloaded'})"
    if not lmp.has_style("pair", "gran/hooke/history"):
        return None, "this LAMMPS has no pair style gran/hooke/history"
    return lmp, None


_LMP, _WHY_NOT = _lammps()
pytestmark = pytest.mark.skipif(_LMP is None, reason=str(_WHY_NOT))


@pytest.fixture(scope="module")
def packing():
    """A deposited, relaxed granrs sample re-made without gravity and without damping,
    given small random velocities and spins so that contacts rub (their springs load)."""
    sample = granrs.prepare_sample(seed=3, n_bulk=150, n_floor=16, progress=False)
    p = sample.params
    scene = granrs.Scene(width=sample.width, gravity=0.0, kn=p["kn"], kt=p["kt"], mu=p["mu"], damping_ratio=0.0)
    scene.add_disks(sample.positions[:, 0], sample.positions[:, 1], sample.radius, mass=sample.mass,
                    fixed=sample.fixed)
    sim = granrs.Simulation(scene)
    rng = np.random.default_rng(0)
    free = ~sim.fixed
    sim.set_velocities(np.where(free[:, None], rng.normal(0, 0.02, (len(free), 2)), 0.0))
    sim.set_omega(np.where(free, rng.normal(0, 0.05, len(free)), 0.0))
    return sim


def lammps_forces(sim, steps, tmp_path):
    """LAMMPS' per-atom forces and torques (free disks: the floor is frozen) after
    ``steps`` steps from the state of ``sim``, same step."""
    glmp.write_data(sim, tmp_path / "in.data")
    lmp, _ = _lammps()
    lmp.commands_string(glmp.gran_hooke_history_input(sim, tmp_path / "in.data", skin=0.3) + f"""
        run {steps}
        write_dump free custom {tmp_path / "out.dump"} id x y vx vy omegaz fx fy tqz modify sort id format float %.17g
    """)
    lmp.close()
    return glmp.read_dump(tmp_path / "out.dump")[0]


@pytest.mark.parametrize("steps", [0, 1, 10])
def test_gran_hooke_history_forces_equal_granrs(packing, steps, tmp_path):
    sim = packing.copy()
    if steps:
        sim.run(steps)
    else:
        sim.net_forces()  # the forces of the state as given, zero history
    f = lammps_forces(packing, steps, tmp_path)
    free = np.flatnonzero(~sim.fixed)
    assert np.array_equal(f["id"] - 1, free)
    mine = sim.net_forces()[free]
    tq = sim.net_torques()[free]
    scale = np.abs(mine).max()
    assert scale > 1.0 and (steps == 0 or np.abs(tq).max() > 1e-3), "the packing must carry real forces"
    # Same law, same integrator, the operations in another order. Forces of ~10 come
    # from overlaps of ~6e−4 of positions of ~10, so a rounding of the positions is
    # ~3e−12 of a force: measured 1.9e−12 (as given) and 4.6e−12 (one step, five
    # contacts sliding) of the largest force. LAMMPS also keeps its spring as a 3-D
    # vector projected on the new tangent plane each step, which shortens it by
    # (dθ)²/2 ≈ 3e−11 per step against granrs' scalar (the contacts turn by
    # dθ ≈ 7e−6 per step here); with the stiff dynamics amplifying both, 10 steps
    # differ by 5e−11 (25 steps: 2.8e−10; 500: 5e−9). Bound: 1e−9.
    np.testing.assert_allclose(f["fx"], mine[:, 0], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(f["fy"], mine[:, 1], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(f["tqz"], tq, rtol=0, atol=1e-9 * scale)
    # and the trajectories agree
    np.testing.assert_allclose(f["x"], sim.positions[free, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(f["y"], sim.positions[free, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(f["omegaz"], sim.omega[free], rtol=0, atol=1e-9)


def test_a_data_file_written_by_lammps_reads_back_into_the_same_simulation(packing, tmp_path):
    glmp.write_data(packing, tmp_path / "in.data")
    lmp, _ = _lammps()
    lmp.commands_string(f"""
        dimension 2
        boundary p f p
        atom_style sphere
        read_data {tmp_path / "in.data"}
        write_data {tmp_path / "lammps.data"}
    """)
    lmp.close()
    p = packing.params
    back = glmp.read_data_simulation(tmp_path / "lammps.data", gravity=0.0, kn=p["kn"], kt=p["kt"], mu=p["mu"],
                                     damping_ratio=0.0)
    np.testing.assert_array_equal(back.positions, packing.positions)
    np.testing.assert_array_equal(back.velocities, packing.velocities)
    np.testing.assert_array_equal(back.omega, packing.omega)
    np.testing.assert_array_equal(back.fixed, packing.fixed)
    # LAMMPS writes diameters (and densities) with 16 significant digits, one short of
    # a double's round trip: they come back to within 5e−16 relative.
    np.testing.assert_allclose(back.radius, packing.radius, rtol=1e-15, atol=0)
    np.testing.assert_allclose(back.mass, packing.mass, rtol=2e-15, atol=0)
