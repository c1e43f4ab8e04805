"""granrs against a real LAMMPS (the PyPI wheel, a test dependency): the forces and
torques of a granrs packing computed by ``pair_style gran/hooke/history`` with the
same k_n, k_t and μ, on the packing as given and after one step in which contacts
rub onto the Coulomb bound, after ten steps, with the normal dashpot (LAMMPS'
``gamman`` matched to granrs' damping ratio), and the data file round trip through
LAMMPS.

Skipped when the ``lammps`` module is not installed or cannot load, except in CI
(``CI=true``), which installs it with the ``test`` extra: there a missing or broken
LAMMPS fails these tests.
"""

import math
import os

import numpy as np
import pytest

import granrs
from granrs import lammps as glmp

IN_CI = os.environ.get("CI") == "true"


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
        lmp.close()
        return None, "this LAMMPS has no pair style gran/hooke/history"
    return lmp, None


_LMP, _WHY_NOT = _lammps()
if _LMP is not None:
    _LMP.close()


@pytest.fixture(autouse=True)
def _need_lammps():
    if _LMP is None:
        if IN_CI:
            pytest.fail(f"LAMMPS is needed by these tests and CI (CI=true) must have it: {_WHY_NOT}")
        pytest.skip(str(_WHY_NOT))


def _scene(sample, **kw):
    """The sample's disks in a scene without gravity and without damping (``kw``:
    other parameters), with the sample's masses unless ``kw`` gives ``mass``."""
    p = sample.params
    mass = kw.pop("mass", sample.mass)
    keep = kw.pop("keep", np.ones(sample.n_disks, bool))
    scene = granrs.Scene(width=sample.width, **{"gravity": 0.0, "kn": p["kn"], "kt": p["kt"], "mu": p["mu"],
                                                 "damping_ratio": 0.0, **kw})
    scene.add_disks(sample.positions[keep, 0], sample.positions[keep, 1], sample.radius[keep],
                    mass=np.broadcast_to(mass, sample.mass.shape)[keep], fixed=sample.fixed[keep])
    return scene


def _stirred(scene, v, w, seed=0):
    """A simulation of ``scene`` whose free disks move at random (velocities of
    standard deviation ``v``, spins ``w``), so that contacts rub and their springs load."""
    sim = granrs.Simulation(scene)
    rng = np.random.default_rng(seed)
    free = ~sim.fixed
    sim.set_velocities(np.where(free[:, None], rng.normal(0, v, (len(free), 2)), 0.0))
    sim.set_omega(np.where(free, rng.normal(0, w, len(free)), 0.0))
    return sim


@pytest.fixture(scope="module")
def sample():
    """A deposited, relaxed granrs sample (its overlaps carry the pile's weight)."""
    return granrs.prepare_sample(seed=3, n_bulk=150, n_floor=16, progress=False)


@pytest.fixture(scope="module")
def packing(sample):
    """The sample without gravity and damping, its disks moving gently (springs load
    slowly: 0.02 and 0.05 <d>/t)."""
    return _stirred(_scene(sample), 0.02, 0.05)


@pytest.fixture(scope="module")
def rubbing(sample):
    """The same disks moving faster and spinning (0.1 and 1.0): in one step of
    2.4e−4 the springs of many contacts load past μ F_n and are held at the bound."""
    return _stirred(_scene(sample), 0.1, 1.0)


def lammps_forces(sim, steps, tmp_path, *, gamman=0.0, then=""):
    """LAMMPS' per-atom forces and torques (free disks: the floor is frozen) after
    ``steps`` steps from the state of ``sim``, same step, then the commands ``then``."""
    glmp.write_data(sim, tmp_path / "in.data")
    from lammps import lammps

    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    lmp.commands_string(glmp.gran_hooke_history_input(sim, tmp_path / "in.data", skin=0.3, gamman=gamman) + f"""
        run {steps}
        {then}
        write_dump free custom {tmp_path / "out.dump"} id x y vx vy omegaz fx fy tqz modify sort id format float %.17g
    """)
    lmp.close()
    return glmp.read_dump(tmp_path / "out.dump")[0]


def on_the_bound(sim) -> int:
    """Contacts whose tangential force is μ |F_n| (to rounding): held at the Coulomb bound."""
    c = sim.contact_arrays()
    mu = sim.params["mu"]
    return int(np.sum((np.abs(c["fn"]) > 0) & (np.abs(c["ft"]) >= mu * np.abs(c["fn"]) * (1 - 1e-12))))


def compare(sim, f, rtol, *, positions=1e-12, spins=1e-9):
    """granrs' net forces and torques of the free disks against LAMMPS' (``f``), to
    ``rtol`` of the largest force, and the trajectories. Returns the largest force."""
    free = np.flatnonzero(~sim.fixed)
    assert np.array_equal(f["id"] - 1, free)
    mine = sim.net_forces()[free]
    tq = sim.net_torques()[free]
    scale = np.abs(mine).max()
    np.testing.assert_allclose(f["fx"], mine[:, 0], rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(f["fy"], mine[:, 1], rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(f["tqz"], tq, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(f["x"], sim.positions[free, 0], rtol=0, atol=positions)
    np.testing.assert_allclose(f["y"], sim.positions[free, 1], rtol=0, atol=positions)
    np.testing.assert_allclose(f["omegaz"], sim.omega[free], rtol=0, atol=spins)
    return scale


@pytest.mark.parametrize("steps", [0, 1])
def test_gran_hooke_history_forces_equal_granrs_as_given_and_after_one_step(rubbing, steps, tmp_path):
    sim = rubbing.copy()
    if steps:
        sim.run(steps)
        # The step loaded every spring by v_t Δt; where that passed μ F_n, the spring
        # was cut back to the bound, in LAMMPS as in granrs.
        assert on_the_bound(sim) >= 50, on_the_bound(sim)     # measured: 96 of 254
    else:
        sim.net_forces()  # the forces of the state as given, zero history
    f = lammps_forces(rubbing, steps, tmp_path)
    # Same law, same integrator, the operations in another order. Forces of ~10 come
    # from overlaps of ~6e−4 of positions of ~10, so a rounding of the positions is
    # ~3e−12 of a force: measured 4.1e−12 (as given) and 2.1e−12 (one step) of the
    # largest force. Bound: 1e−11.
    scale = compare(sim, f, 1e-11)
    assert scale > 1.0 and (steps == 0 or np.abs(sim.net_torques()).max() > 1e-3), "the packing must carry real forces"


def test_gran_hooke_history_forces_after_ten_steps(packing, tmp_path):
    sim = packing.copy()
    sim.run(10)
    f = lammps_forces(packing, 10, tmp_path)
    # LAMMPS keeps its spring as a 3-D vector projected on the new tangent plane each
    # step, which shortens it by (dθ)²/2 ≈ 3e−11 per step against granrs' scalar (the
    # contacts turn by dθ ≈ 7e−6 per step here); with the stiff dynamics amplifying
    # that and the rounding, 10 steps differ by 4e−11 of the largest force (25 steps:
    # 2.8e−10; 500: 5e−9). Bound: 1e−9.
    scale = compare(sim, f, 1e-9)
    assert scale > 1.0 and np.abs(sim.net_torques()).max() > 1e-3


@pytest.fixture(scope="module")
def damped(sample):
    """The sample's free disks alone (no floor), each of the mean free mass, with a
    damping ratio of 0.5: every pair has m_eff = m/2, so one LAMMPS ``gamman``,
    2 ζ sqrt(k_n / m_eff), is granrs' dashpot 2 ζ sqrt(k_n m_eff) of every pair.
    Moving at 0.03 and spinning at 1.0: dashpot and springs both give forces of ~25."""
    free = ~sample.fixed
    m = float(sample.mass[free].mean())
    scene = _scene(sample, keep=free, mass=m, damping_ratio=0.5)
    sim = _stirred(scene, 0.03, 1.0, seed=1)
    assert not sim.fixed.any() and np.all(sim.mass == m)
    gamman = 2 * 0.5 * math.sqrt(sim.params["kn"] / (m / 2))
    return sim, gamman


def _damping_on(sim, zeta):
    """``sim`` with its damping ratio set to ``zeta`` and its forces recomputed on its
    state as it stands (velocities and springs), as LAMMPS' ``run 0`` does."""
    state = sim._engine.to_state()
    state["params"] = {**state["params"], "damping_ratio": zeta}
    state["forces_stale"] = True
    return granrs.Simulation._around(granrs._granrs.Engine.from_state(state), {})


def test_the_normal_dashpot_equals_lammps_gamman(damped, tmp_path):
    sim, gamman = damped
    # As given: zero history, the dashpot on the given velocities.
    f = lammps_forces(sim, 0, tmp_path, gamman=gamman)
    undamped = _damping_on(sim, 0.0).net_forces()
    scale = compare(sim, f, 1e-11)
    assert np.abs(sim.net_forces() - undamped).max() > 0.5 * scale, "the dashpot must carry real forces"
    # One undamped step loads the springs (some to the Coulomb bound); then the
    # dashpot is switched on and the forces of that state are evaluated, the springs
    # held at the bound of the damped normal force. (A damped step would not compare:
    # granrs' dashpot sees the predicted end-of-step velocity, LAMMPS' the half-step
    # one, a difference of F/m Δt/2 by design; see `gran_hooke_history_input`.)
    # LAMMPS keeps its pair style and the springs when the style is given again with
    # other coefficients.
    undamped_sim = _damping_on(sim, 0.0)
    undamped_sim.run(1)
    stepped = _damping_on(undamped_sim, 0.5)
    kn, kt, mu = (sim.params[k] for k in ("kn", "kt", "mu"))
    f = lammps_forces(sim, 1, tmp_path,
                      then=f"pair_style gran/hooke/history {kn!r} {kt!r} {gamman!r} 0.0 {mu!r} 0\nrun 0")
    n_bound = on_the_bound(stepped)
    assert n_bound >= 25, n_bound
    # Rounding as in the undamped case: measured 1.4e−12 (as given) and 6.5e−13 (after
    # the step, 53 of 243 contacts at the bound) of the largest force. A gamman 1e−3
    # off shows as ~1e−3.
    scale = compare(stepped, f, 1e-11)
    assert np.abs(stepped.net_forces() - undamped_sim.net_forces()).max() > 0.5 * scale
    assert np.abs(stepped.net_torques()).max() > 1e-3


def test_a_data_file_written_by_lammps_reads_back_into_the_same_simulation(packing, tmp_path):
    from lammps import lammps

    glmp.write_data(packing, tmp_path / "in.data")
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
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


def test_gamman_must_be_a_rate(packing, tmp_path):
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"gamman = .*: must be a finite damping rate >= 0"):
            glmp.gran_hooke_history_input(packing, tmp_path / "in.data", gamman=bad)
