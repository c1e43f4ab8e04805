"""One home per fact: the Python layers read the engine's defaults and formulas,
and the shared helpers do what every caller relies on."""

import numpy as np
import pytest

import granrs
from granrs import _granrs
from granrs._util import atomic_write
from granrs.protocol import PAPER


def test_scene_and_paper_defaults_are_the_engines():
    core = _granrs.scene_defaults()
    scene = granrs.Scene(width=10.0)
    for key in ("gravity", "kn", "kt", "mu", "damping_ratio", "density", "clamp_normal"):
        assert getattr(scene, key) == core[key]
    assert PAPER["kn"] == core["kn"] and PAPER["kt_ratio"] * PAPER["kn"] == core["kt"]
    with pytest.raises(TypeError):
        PAPER["kn"] = 1.0          # read-only: one home, not a copy to edit


def test_disk_mass_is_the_numpy_expression_bit_for_bit():
    # Masses used to be computed in Python as density * np.pi * r**2; the engine's
    # one formula must give the same bits, or saved samples would not continue alike.
    r = np.random.default_rng(0).uniform(0.3, 1.7, 1000)
    for rho in (1.0, 0.5456740906007841, 2.5):
        assert np.array_equal(_granrs.disk_masses(rho, r), rho * np.pi * r**2)


def test_contact_time_is_the_simulations():
    scene = granrs.Scene(width=20.0, gravity=0.0)
    scene.add_disks([2.0, 5.0, 9.0], [0.0, 0.0, 0.0], [0.5, 0.7, 0.9])
    sim = granrs.Simulation(scene)
    m = np.sort(sim.mass)
    assert sim.contact_time == _granrs.contact_time(scene.kn, m[0], m[1])
    assert _granrs.contact_time(4.0, 1.0, np.inf) == pytest.approx(np.pi / 2, rel=1e-15)


def test_unknown_skip_names_the_known_ones():
    scene = granrs.Scene(width=10.0)
    scene.add_disks([1.0], [1.0], [0.5])
    with pytest.raises(ValueError, match="colour.*friction"):
        granrs.Simulation(scene, disable_skips=["colour"])


def test_atomic_write_keeps_the_old_file_when_the_writer_fails(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_write(path) as fh:
            fh.write(b"half")
            raise RuntimeError("interrupted")
    assert path.read_bytes() == b"old"
    assert list(tmp_path.iterdir()) == [path]     # no temporary file left behind
    with atomic_write(path) as fh:
        fh.write(b"new")
    assert path.read_bytes() == b"new"
