"""Save files: this version's and those of versions 1 and 2 continue bit-identically;
every id a file holds is checked against its scene, with an error naming the file and
the field."""

import json
from pathlib import Path

import numpy as np
import pytest

import granrs

DATA = Path(__file__).parent / "data"


def test_a_version_1_file_continues_as_the_engine_that_wrote_it():
    # save_v1.npz was written by the engine of save format 1 (a settling pile with
    # two loads mid-ramp and loaded tangential springs); the reference is where that
    # engine went in the next 300 steps. Bits, not tolerances: the same IEEE
    # operations in the same order must give the same numbers.
    sim = granrs.Simulation.load(DATA / "save_v1.npz")
    assert sim.metadata == {"note": "written by save format version 1"}
    assert len(sim.external_forces().nonzero()[0]) > 0 and (sim.contacts()["xi"] != 0).any()
    ref = np.load(DATA / "save_v1_after_300_steps.npz")
    sim.run(300)
    for key in ("positions", "velocities", "omega"):
        assert np.array_equal(getattr(sim, key), ref[key]), key
    assert np.array_equal(sim.net_forces(), ref["net_forces"])


def test_a_version_2_file_continues_in_its_order_as_the_engine_that_wrote_it(tmp_path):
    # save_v2.npz was written by the engine of save format 2, which kept the disks in
    # the order given (tests/data/make_save_v2.py: a settling pile with friction, a
    # damping ratio of 0.3, mu_fixed on the floor, two loads mid-ramp, 51 contacts with
    # loaded springs, 9 of them sliding); the reference is where that engine took it
    # in the next 3,000 steps. A file of version 2 has no internal order: the engine
    # continues in the given one and never resorts (three of its resort checks, every
    # 1,000 steps, fall in the run). Bits, not tolerances.
    sim = granrs.Simulation.load(DATA / "save_v2.npz")
    assert sim.metadata == {"note": "written by save format version 2"}
    assert sim.options["sort"] is False
    assert sim.params["mu_fixed"] == 0.8 and sim.params["damping_ratio"] == 0.3
    c = sim.contacts()
    assert len(sim.external_forces().nonzero()[0]) > 0 and (c["xi"] != 0).sum() == 51
    with np.load(DATA / "save_v2.npz") as f:
        meta = json.loads(bytes(f["meta"]).decode())
        assert meta["version"] == 2 and "order" not in f.files
    ref = np.load(DATA / "save_v2_after_3000_steps.npz")
    again = granrs.Simulation.load(DATA / "save_v2.npz")
    again.save(tmp_path / "v3.npz")        # the same run through this version's file
    again = granrs.Simulation.load(tmp_path / "v3.npz")
    for s in (sim, again):
        s.run(3000)
        for key in ("positions", "velocities", "omega"):
            assert np.array_equal(getattr(s, key), ref[key]), key
        assert np.array_equal(s.net_forces(), ref["net_forces"])
        assert np.array_equal(s.net_torques(), ref["net_torques"])


def test_a_version_2_run_in_this_engine_s_own_order_is_another_run():
    # What the test above rules out: the same state summed in the engine's spatial
    # order (a file of this version with an order) goes elsewhere in the last bits.
    state = granrs.Simulation.load(DATA / "save_v2.npz")._engine.to_state()
    state["options"] = {**state["options"], "sort": True}
    state["version"] = 3
    sorted_sim = granrs.Simulation._around(granrs._granrs.Engine.from_state(state), {})
    assert sorted_sim.options["sort"] is True
    sorted_sim.run(3000)
    ref = np.load(DATA / "save_v2_after_3000_steps.npz")
    assert not np.array_equal(sorted_sim.positions, ref["positions"])
    np.testing.assert_allclose(sorted_sim.positions, ref["positions"], rtol=0, atol=1e-9)


def test_another_version_is_refused_naming_the_versions_read(tmp_path):
    for version in (0, 4, "2", None):
        bad = _damaged(tmp_path, lambda a, m: m.update(version=version))
        with pytest.raises(ValueError) as e:
            granrs.Simulation.load(bad)
        assert str(e.value) == f"{bad}: save format version {version!r}; this granrs reads versions 1, 2, 3"


def test_a_file_of_this_version_continues_bit_identically(tmp_path):
    sim = granrs.Simulation.load(DATA / "save_v1.npz")
    sim.save(tmp_path / "s.npz")
    again = granrs.Simulation.load(tmp_path / "s.npz")
    assert again.options == sim.options and again.params == sim.params
    sim.run(200)
    again.run(200)
    assert np.array_equal(sim.positions, again.positions)
    assert np.array_equal(sim.net_forces(), again.net_forces())
    meta = json.loads(bytes(np.load(tmp_path / "s.npz")["meta"]).decode())
    assert meta["version"] == granrs.simulation.SAVE_FORMAT_VERSION


def _damaged(tmp_path, edit) -> Path:
    """A copy of a good file of this version with ``edit(arrays, meta)`` applied."""
    good = tmp_path / "good.npz"
    granrs.Simulation.load(DATA / "save_v1.npz").save(good)
    with np.load(good) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(bytes(arrays.pop("meta")).decode())
    edit(arrays, meta)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    return bad


def _set(key, index, value):
    def edit(arrays, meta):
        a = arrays[key].copy()
        a[index] = value
        arrays[key] = a
    return edit


@pytest.mark.parametrize("edit, message", [
    (_set("history_i", 0, -1), r"history_i\[0\] = -1: a disk id must be >= 0"),
    (_set("history_j", 1, 10_000), r"history_j\[1\] = 10000: no such disk \(the scene has 45"),
    (_set("load_disk", 1, 45), r"load_disk\[1\] = 45: no such disk"),
    (_set("load_disk", 0, -3), r"load_disk\[0\] = -3: a disk id must be >= 0"),
    (_set("load_disk", 0, 0), r"load_disk\[0\] = 0: disk 0 is fixed; a load needs a free disk"),
    (_set("history_j", 0, 0), r"history_i\[0\], history_j\[0\] = \(0, 0\): a pair is stored with i < j"),
    (_set("omega", 5, np.nan), r"disk 5: .*must be finite"),
    (lambda a, m: a.pop("history_xi"), r"history_xi: missing"),
    (lambda a, m: m.update(version=7), r"save format version 7; this granrs reads versions 1, 2"),
])
def test_a_file_that_does_not_fit_its_scene_names_the_file_and_the_field(tmp_path, edit, message):
    bad = _damaged(tmp_path, edit)
    with pytest.raises(ValueError, match=message) as e:
        granrs.Simulation.load(bad)
    assert str(bad) in str(e.value)


def test_the_fixture_has_the_disks_the_cases_above_assume():
    sim = granrs.Simulation.load(DATA / "save_v1.npz")
    assert sim.n_disks == 45 and sim.fixed[0] and not sim.fixed[-1]
    with np.load(DATA / "save_v1.npz") as f:
        assert len(f["state_history_i"]) >= 2 and len(f["state_load_disk"]) == 2


def test_a_sorted_engine_saved_after_resorts_continues_bit_identically(tmp_path):
    # An engine in its own spatial order (the default) resorts every 1,000 steps when
    # disks change cell; the file keeps that order (a permutation of the disks, the
    # arrays themselves in the given numbering), and the loaded engine takes it, so
    # that it sums in the same order.
    rng = np.random.default_rng(4)
    scene = granrs.Scene(width=29.0, gravity=0.0, mu=0.5, damping_ratio=0.2)
    k = np.arange(400)
    scene.add_disks(0.725 + 1.45 * (k % 20), 0.725 + 1.45 * (k // 20), rng.uniform(0.727, 0.731, 400))
    sim = granrs.Simulation(scene)
    sim.set_velocities(rng.normal(0.0, 0.3, (400, 2)))
    sim.run(1500)
    sim.save(tmp_path / "s.npz")
    again = granrs.Simulation.load(tmp_path / "s.npz")
    with np.load(tmp_path / "s.npz") as f:
        order = f["order"]
        assert sorted(order) == list(range(400)) and (order != np.arange(400)).any()
        assert np.array_equal(f["positions"], sim.positions)
    assert np.array_equal(again._engine.to_state()["order"], order)
    for s in (sim, again):
        s.run(1500)
    assert np.array_equal(sim.positions, again.positions)
    assert np.array_equal(sim.net_forces(), again.net_forces())
