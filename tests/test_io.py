"""Saving, loading and LAMMPS files: exact continuation and round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

import granrs
from granrs import lammps


def _state(sim: granrs.Simulation) -> dict:
    c = sim.contact_arrays()
    return {
        "positions": sim.positions, "velocities": sim.velocities, "omega": sim.omega,
        "forces": sim.net_forces(), "time": np.array([sim.time]), "step": np.array([sim.step_count]),
        "i": c["i"], "j": c["j"], "xi": c["xi"], "fx": c["fx"], "fz": c["fz"],
    }


def _assert_identical(a: granrs.Simulation, b: granrs.Simulation) -> None:
    sa, sb = _state(a), _state(b)
    for k in sa:
        assert sa[k].shape == sb[k].shape, k
        # Bit identity: compare the bytes, so that -0.0 vs 0.0 or NaNs would show.
        assert sa[k].tobytes() == sb[k].tobytes(), k


@pytest.fixture(scope="module")
def pile() -> granrs.Simulation:
    """A small frictional pile still in motion (so that velocities and history matter)."""
    rng = np.random.default_rng(3)
    floor = granrs.make_floor(12, rng=rng)
    scene = granrs.Scene(width=floor.width, density=granrs.protocol.paper_density())
    scene.add_disks(floor.x, np.zeros(12), floor.radius, fixed=True)
    n = 60
    x = (np.arange(n) % 10 + 0.5) * floor.width / 10 + rng.uniform(-0.2, 0.2, n)
    z = 1.6 + 2.05 * (np.arange(n) // 10)
    scene.add_disks(x, z, rng.uniform(0.5, 1.0, n))
    sim = granrs.Simulation(scene)
    sim.run(16000)                              # landed, still settling
    return sim


def test_save_load_continues_bit_identically(pile, tmp_path):
    a = pile.copy()
    a.metadata["note"] = {"seed": 3}
    a.save(tmp_path / "a.npz")
    b = granrs.Simulation.load(tmp_path / "a.npz")
    assert b.metadata == {"note": {"seed": 3}}
    assert len(a.contact_arrays()["i"]) > 50          # a real contact network with history
    assert np.any(a.contact_arrays()["xi"] != 0)
    _assert_identical(a, b)
    a.run(1500)
    b.run(1500)
    _assert_identical(a, b)


def test_save_load_during_a_load_ramp(pile, tmp_path):
    a = pile.copy()
    top = int(np.argmax(a.positions[:, 1]))
    a.apply_force([top], 0.3, -2.0, ramp_time=2000 * a.dt)
    a.run(700)                                  # in the middle of the ramp
    a.save(tmp_path / "ramp.npz")
    b = granrs.Simulation.load(tmp_path / "ramp.npz")
    np.testing.assert_array_equal(a.external_forces(), b.external_forces())
    a.run(2000)
    b.run(2000)                                 # through the end of the ramp
    _assert_identical(a, b)
    np.testing.assert_array_equal(b.external_forces()[top], [0.3, -2.0])


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_corrupt_save_file_is_a_clear_value_error(pile, tmp_path, damage):
    pile.save(tmp_path / "good.npz")
    raw = (tmp_path / "good.npz").read_bytes()
    bad = tmp_path / "bad.npz"
    bad.write_bytes({"truncate": raw[: len(raw) // 2], "garbage": b"not a zip file at all" * 10,
                     "empty": b""}[damage])
    with pytest.raises(ValueError, match="bad.npz"):
        granrs.Simulation.load(bad)


def test_lammps_data_round_trip(pile, tmp_path):
    path = tmp_path / "pile.data"
    lammps.write_data(pile, path)
    text = path.read_text()
    assert "Atoms # sphere" in text and f"{pile.n_disks} atoms" in text and "-0.5 0.5 zlo zhi" in text
    # LAMMPS' 3D density: mass = density * 4/3 pi r^3, even in 2D.
    lines = text.splitlines()
    first = lines[lines.index("Atoms # sphere") + 2]
    _, typ, diam, rho, *_ = first.split()
    assert int(typ) == 2                                   # disk 0 is a floor disk
    r = float(diam) / 2
    assert math.isclose(float(rho) * 4 / 3 * math.pi * r**3, pile.mass[0], rel_tol=1e-15)

    scene = lammps.read_data(path)
    np.testing.assert_array_equal(scene.x, pile.positions[:, 0])    # 17 digits: exact
    np.testing.assert_array_equal(scene.z, pile.positions[:, 1])
    np.testing.assert_array_equal(scene.radius, pile.radius)
    np.testing.assert_array_equal(scene.fixed, pile.fixed)
    np.testing.assert_allclose(scene.mass, pile.mass, rtol=4e-16)   # via the density: one rounding
    assert scene.width == pile.width
    assert scene.params() == pile.params | {"width": pile.width}

    sim = lammps.read_data_simulation(path)
    np.testing.assert_array_equal(sim.velocities, pile.velocities)
    np.testing.assert_array_equal(sim.omega, pile.omega)


def test_lammps_data_from_another_program(tmp_path):
    """A hand-written file (no granrs title, image flags, ids out of order)."""
    path = tmp_path / "other.data"
    rho3 = 2.0
    path.write_text(
        "some other writer\n\n3 atoms\n2 atom types\n\n-5.0 5.0 xlo xhi\n-1 10 ylo yhi\n-0.5 0.5 zlo zhi\n\n"
        "Atoms # sphere\n\n"
        f"2 1 1.0 {rho3} 4.5 2.0 0.0 -1 0 0\n"
        f"1 2 2.0 {rho3} -4.0 0.0 0.0 0 0 0\n"
        f"3 1 1.5 {rho3} 0.0 3.0 0.0 0 0 0\n"
    )
    scene = lammps.read_data(path, gravity=1.0, kn=2e4, mu=0.3)
    assert scene.width == 10.0 and scene.kn == 2e4 and scene.mu == 0.3
    np.testing.assert_allclose(scene.x, [1.0, -0.5 + 10.0, 5.0])   # shifted to [0, width), unwrapped
    np.testing.assert_allclose(scene.z, [0.0, 2.0, 3.0])
    np.testing.assert_array_equal(scene.fixed, [True, False, False])
    np.testing.assert_allclose(scene.mass, rho3 * 4 / 3 * math.pi * np.array([1.0, 0.5, 0.75]) ** 3)


@pytest.mark.parametrize("cut", [0.5, 0.9])
def test_truncated_lammps_data_is_a_value_error(pile, tmp_path, cut):
    path = tmp_path / "pile.data"
    lammps.write_data(pile, path, velocities=False)
    text = path.read_text()
    path.write_text(text[: int(len(text) * cut)].rsplit("\n", 1)[0] + "\n")
    with pytest.raises(ValueError, match="atoms"):
        lammps.read_data(path)


def test_lammps_data_rejects_other_atom_styles(tmp_path):
    path = tmp_path / "full.data"
    path.write_text("x\n\n1 atoms\n\n0 1 xlo xhi\n0 1 ylo yhi\n-0.5 0.5 zlo zhi\n\nAtoms # full\n\n1 1 1 0 0 0 0\n")
    with pytest.raises(ValueError, match="full"):
        lammps.read_data(path)


def test_lammps_dump_frames(pile, tmp_path):
    path = tmp_path / "traj.dump"
    a = pile.copy()
    lammps.write_dump(a, path)
    a.run(100)
    lammps.write_dump(a, path, append=True)
    frames = lammps.read_dump(path)
    assert [f["timestep"] for f in frames] == [pile.step_count, pile.step_count + 100]
    last = frames[-1]
    np.testing.assert_array_equal(last["x"], a.positions[:, 0])
    np.testing.assert_array_equal(last["y"], a.positions[:, 1])
    np.testing.assert_array_equal(last["vy"], a.velocities[:, 1])
    np.testing.assert_array_equal(last["omegaz"], a.omega)
    np.testing.assert_array_equal(last["radius"], a.radius)
    np.testing.assert_array_equal(last["fy"], a.net_forces()[:, 1])
    np.testing.assert_array_equal(last["type"], np.where(a.fixed, 2, 1))
    assert last["box"][0].tolist() == [0.0, a.width]
    # A truncated trajectory is refused, not silently shortened.
    text = path.read_text()
    path.write_text(text[: len(text) - 200])
    with pytest.raises(ValueError, match="truncated"):
        lammps.read_dump(path)


def _lammps_executable():
    import os
    import shutil

    return os.environ.get("GRANRS_LMP") or shutil.which("lmp") or shutil.which("lmp_serial")


@pytest.mark.skipif(_lammps_executable() is None, reason="no LAMMPS executable (set GRANRS_LMP or put lmp on PATH)")
def test_lammps_itself_reads_our_data_file(pile, tmp_path):
    """LAMMPS reads the data file and gets granrs' positions, radii, velocities and masses."""
    import subprocess

    lammps.write_data(pile, tmp_path / "pile.data")
    (tmp_path / "in.check").write_text(
        "dimension 2\nboundary p f p\natom_style sphere\nread_data pile.data\nrun 0\n"
        "write_dump all custom check.dump id type x y z radius mass vx vy omegaz "
        "modify sort id format float %.17g\n")
    subprocess.run([_lammps_executable(), "-in", "in.check", "-log", "none", "-screen", "none"],
                   cwd=tmp_path, check=True, timeout=120)
    f = lammps.read_dump(tmp_path / "check.dump")[0]
    np.testing.assert_array_equal(f["x"], pile.positions[:, 0])
    np.testing.assert_array_equal(f["y"], pile.positions[:, 1])
    np.testing.assert_array_equal(f["radius"], pile.radius)
    np.testing.assert_array_equal(f["vy"], pile.velocities[:, 1])
    np.testing.assert_array_equal(f["omegaz"], pile.omega)
    np.testing.assert_array_equal(f["type"], np.where(pile.fixed, 2, 1))
    np.testing.assert_allclose(f["mass"], pile.mass, rtol=1e-15)      # LAMMPS' 4/3 pi r^3 rule
