"""The accuracy bench (`granrs.bench.accuracy`) on a tiny scene: 150 bulk disks on 12
floor disks, a few values per knob, a few seconds.

Only what is guaranteed is asserted. On a scene this small the point-load response
is very path dependent (scaling the load by 1 + 1e-6 changes it by about 5%), so
the error of the step and of the dissipation need not fall monotonically here;
what must hold:
- the reference run again gives the same response bit for bit (determinism);
- the tolerance knob runs one trajectory (same step, same method) and stops it
  earlier or later: a tighter tolerance takes at least as many steps, and the
  tightest one is closer to that trajectory's tight end than the loosest;
- the neighbour list is exact for any skin: the response and the contact forces
  do not depend on it (to round-off);
- a Gaussian cut at ``c w`` and renormalised is off by about ``exp(-c^2)``: the CG
  error falls as the cutoff grows and stays within a few times that bound.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import granrs
from granrs.bench.accuracy import SWEEPS, TINY_SWEEPS, bench_accuracy


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("accuracy")
    d = bench_accuracy(out, (150, 12), sweeps=TINY_SWEEPS, log=None)
    d["_out"] = out
    return d


def _recs(doc, knob):
    return [r for r in doc["records"] if r["knob"] == knob]


def test_every_knob_has_records_with_finite_times_and_errors(doc):
    for knob, values in TINY_SWEEPS.items():
        recs = _recs(doc, knob)
        assert len(recs) == len(values), knob
        ok = [r for r in recs if r["status"] == "ok"]
        assert len(ok) >= 2, (knob, [r["status"] for r in recs])
        for r in ok:
            assert math.isfinite(r["wall_s"]) and r["wall_s"] > 0, r
            assert math.isfinite(r["cpu_s"]) and r["cpu_s"] >= 0, r
            assert math.isfinite(r["error"]) and r["error"] >= 0, r
        assert sum(r["default"] for r in recs) == 1, knob
    # only the step and the dissipation can be refused, blow up or fail to converge, and it says so
    for r in doc["records"]:
        if r["status"] in ("refused", "unstable"):
            assert r["knob"] == "dt" and r["message"], r
        elif r["status"] != "ok":
            assert r["status"] == "not converged" and r["knob"] in ("dt", "dissipation"), r


def test_a_step_past_the_packing_threshold_says_so_in_its_record(doc):
    # The sweep's largest steps are past the dense-packing threshold: the engine's warning
    # goes into that run's record (not out as a warning of the bench), the others have none.
    recs = [r for r in _recs(doc, "dt") if r["status"] != "refused"]
    warned = [r for r in recs if "stability limit" in r["message"]]
    assert warned and len(warned) < len(recs), [(r["value"], r["status"], r["message"][:40]) for r in recs]
    assert all(r["message"] == "" for r in doc["records"] if r["knob"] != "dt" and r["status"] == "ok")


def test_the_json_file_matches(doc):
    on_disk = json.loads((doc["_out"] / "bench.json").read_text())
    assert len(on_disk["records"]) == len(doc["records"])
    assert on_disk["machine"] and on_disk["reference"]["dt"] == "t_c/200"
    keys = {"knob", "value", "wall_s", "cpu_s", "steps", "error"}
    assert all(keys <= set(r) for r in on_disk["records"])
    n_floor = on_disk["scene"]["n_floor"]
    assert len(on_disk["reference"]["dfz"]) == len(on_disk["scene"]["x_floor"]) == n_floor
    # the response carries the load: -sum dfz = F0 (static state, vertical load)
    assert abs(-sum(on_disk["reference"]["dfz"]) - 7.0) < 1e-3


def test_the_reference_run_again_has_error_zero(doc):
    again = [r for r in _recs(doc, "reference") if r["value"] == "reference"]
    assert len(again) == 1
    r = again[0]
    assert r["status"] == "ok" and r["steps"] == doc["reference"]["steps"]
    for k in ("error", "error_peak", "error_cg", "error_contacts", "error_floor"):
        assert r[k] == 0.0, k


def test_the_path_sensitivity_is_recorded_and_small_against_the_load(doc):
    # A load 1e-6 larger gives a response within a few tens of percent: not a blow-up.
    pert = [r for r in _recs(doc, "reference") if r["value"] != "reference"]
    assert len(pert) == 1 and pert[0]["status"] == "ok"
    assert 0.0 <= pert[0]["error"] < 0.5


def test_a_tighter_tolerance_continues_the_same_trajectory(doc):
    recs = sorted(_recs(doc, "tolerance"), key=lambda r: -r["value"])     # loosest first
    steps = [r["steps"] for r in recs]
    assert steps == sorted(steps)
    same = [r["error_same_path"] for r in recs]
    assert same[-1] < same[0]
    assert all(r["same_path_tight_steps"] >= steps[-1] for r in recs)


def test_the_skin_does_not_change_the_result(doc):
    recs = _recs(doc, "skin")
    steps = {r["steps"] for r in recs}
    assert len(steps) == 1
    for r in recs:
        assert r["error"] <= 1e-12 and r["error_contacts"] <= 1e-12, r


def test_the_cutoff_error_follows_the_gaussian_tail(doc):
    for knob in ("cutoff_floor", "cutoff_field"):
        recs = sorted(_recs(doc, knob), key=lambda r: r["value"])
        errs = [r["error"] for r in recs]
        assert all(b < a for a, b in zip(errs, errs[1:])), (knob, errs)
        for r in recs:
            assert r["error"] < 10 * math.exp(-r["value"] ** 2) + 1e-13, (knob, r["value"], r["error"])


def test_the_plots_are_written(doc):
    for knob in TINY_SWEEPS:
        p = doc["_out"] / f"pareto_{knob}.png"
        assert p.is_file() and p.stat().st_size > 5000, p


def test_bad_input_names_the_value(tmp_path):
    with pytest.raises(ValueError, match="scene = 'huge'"):
        bench_accuracy(tmp_path, "huge", log=None)
    with pytest.raises(ValueError, match="knob = 'colour'"):
        bench_accuracy(tmp_path, (20, 4), knobs=("colour",), log=None)
    assert set(TINY_SWEEPS) == set(SWEEPS)


def test_with_options_keeps_the_state_and_changes_the_skin():
    sample = granrs.prepare_sample(seed=2, n_bulk=60, n_floor=8, threads=1, progress=False)
    sample.apply_force([int(np.argmax(sample.positions[:, 1]))], 0.0, -1.0, ramp_time=0.5)
    sample.run(50)
    wide = sample.with_options(skin=3 * sample.skin)
    assert wide.skin == pytest.approx(3 * sample.skin)
    assert wide.dt == sample.dt and wide.time == sample.time and wide.step_count == sample.step_count
    np.testing.assert_array_equal(wide.positions, sample.positions)
    np.testing.assert_array_equal(wide.external_forces(), sample.external_forces())
    a, b = sample.contact_arrays(), wide.contact_arrays()
    np.testing.assert_array_equal(a["xi"], b["xi"])
    sample.run(500)
    wide.run(500)
    np.testing.assert_allclose(wide.positions, sample.positions, rtol=0, atol=1e-12)


def test_a_load_cannot_settle_before_its_ramp_ends(doc):
    # The static criterion waits for every load to be fully applied: a run with ramp T
    # takes at least T / (fire_dt_max dt) steps (FIRE's step never exceeds fire_dt_max dt).
    sc = doc["scene"]
    dt = sc["contact_time"] / 50.0
    recs = [r for r in doc["records"] if r["knob"] == "ramp"]
    assert recs and all(r["baseline"].startswith("reference, ramp") for r in recs)
    for r in recs:
        T = r["value"] * sc["load"]["ramp_unit"]
        assert r["status"] == "ok"
        assert r["steps"] >= T / (r["setting"]["fire_dt_max"] * dt) - 1, r


def test_the_sleep_knob_counts_the_disks_it_integrates(doc):
    recs = {r["label"]: r for r in _recs(doc, "sleep")}
    plain = recs["no sleep"]
    assert plain["default"] and plain["awake_disk_steps"] == plain["steps"] * 150
    for label, r in recs.items():
        if label != "no sleep" and r["status"] == "ok":
            assert 0 < r["awake_disk_steps"] < r["steps"] * 150, r
            assert math.isfinite(r["error_same_path"]) and r["error_same_path"] >= 0, r
