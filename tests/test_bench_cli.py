"""``python -m granrs bench accuracy --quick`` from the command line, on the slice that
fits a test (``--knobs cutoff_floor``: the 900-disk scene, its reference relaxation,
the path-sensitivity run and the floor CG cutoffs; about 15 s of CPU)."""

import json
import math

import pytest

from granrs.cli import main


@pytest.mark.slow
def test_bench_accuracy_quick_cutoff_slice(tmp_path):
    assert main(["bench", "accuracy", "--quick", "--knobs", "cutoff_floor", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "bench.json").read_text())
    assert (tmp_path / "pareto_cutoff_floor.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert doc["scene"]["n_bulk"] == 900 and doc["scene"]["n_floor"] == 40
    recs = doc["records"]
    ref = [r for r in recs if r["knob"] == "reference" and r["value"] == "reference"]
    assert len(ref) == 1 and ref[0]["status"] == "ok" and ref[0]["error"] == 0.0
    # The reference response carries the load to its tolerance: N 1e−7 <m>g in each of
    # the loaded and unloaded states.
    f0 = doc["scene"]["load"]["F0"]
    assert abs(-sum(ref[0]["dfz"]) - f0) <= 2 * 900 * doc["reference"]["tol_force"]
    # An almost identical path (F0 (1 + 1e−6), response scaled back) moves the response
    # by more than the reference's static tolerance can resolve (1e−7 <m>g per disk,
    # against a peak of order <m>g; measured 7e−7 to 2e−6, frictional statics do not
    # scale exactly) but stays far below the knobs' percent-level errors: the floor of
    # what an error can say.
    same = [r for r in recs if r["knob"] == "reference" and r["value"] != "reference"]
    assert len(same) == 1 and 1e-7 < same[0]["error"] < 1e-3, same
    # A Gaussian cut at c w and renormalised is off by about exp(−c²) (3w: 1.2e−4,
    # 4w 1.1e−7): within a factor 3 of it, down to round-off.
    cut = [r for r in recs if r["knob"] == "cutoff_floor"]
    assert [r["value"] for r in cut] == sorted(r["value"] for r in cut) and len(cut) >= 5
    assert sum(r["default"] for r in cut) == 1
    for r in cut:
        bound = math.exp(-r["value"] ** 2)
        assert r["status"] == "ok" and r["error"] <= 3 * bound + 1e-15, r
        if bound > 1e-13:
            assert r["error"] >= bound / 3, r
