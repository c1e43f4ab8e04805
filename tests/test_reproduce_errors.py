"""What reproduce says about its errors: every finding with a hierarchical error and
interval, the variance components of W and the tail, the errors that are not
hierarchical labelled as such, and the convergence table over whole samples."""

import json
import math

import numpy as np
import polars as pl

from granrs.analysis import ensemble_from_table
from granrs.analysis.findings import FindingsSpec


def test_every_finding_has_a_hierarchical_error_and_interval(tiny_run):
    out, summary = tiny_run
    on_disk = json.loads((out / "summary.json").read_text())
    est = on_disk["estimates"]
    ens = ensemble_from_table(pl.read_parquet(out / "profiles.parquet"))
    names = FindingsSpec.for_ensemble(ens).names()
    assert set(names) | {"linearity"} == set(est)
    for name, e in est.items():
        assert {"value", "stderr", "ci95", "n_boot"} <= set(e), name
        if math.isfinite(e["value"]) and e["n_boot"] > 1:
            lo, hi = e["ci95"]
            assert lo <= hi and e["stderr"] >= 0, (name, e)
    # the summary's own keys are those estimates
    assert on_disk["gaussian_fit_W_d"] == est["W_d"]["value"]
    assert on_disk["gaussian_fit_W_d_stderr"] == est["W_d"]["stderr"]
    assert on_disk["fluctuation_exponent_stderr"] == est["exponent_0.1_10"]["stderr"]
    assert on_disk["plateau"][0]["delta_w_d_stderr"] == est["delta_w_d@0"]["stderr"]
    assert on_disk["tail"]["min"] == est["tail_min"]
    # components where promised, with the errors they imply
    for name in ("W_d", "tail_min"):
        c = est[name]["components"]
        assert c["between_samples_sd"] >= 0 and c["within_sample_sd"] >= 0
        S, N = on_disk["n_samples"], on_disk["n_e"]
        assert math.isclose(c["stderr_from_components"],
                            math.sqrt(c["between_samples_sd"] ** 2 / S + c["within_sample_sd"] ** 2 / N))
    # the errors that are not hierarchical say what they are
    assert "independent" in on_disk["load_level_errors"]["note"]
    assert "gaussian_fit_W_d_fit_only_stderr" in on_disk
    assert on_disk["errors"]["n_boot"] >= 2


def test_the_linearity_check_uses_a_half_load_on_every_sample(tiny_run):
    out, summary = tiny_run
    assert summary["linearity_loads"] == summary["n_samples"]
    assert 0 <= summary["linearity_rel_error"] < 1


def test_convergence_table_grows_by_whole_samples(tiny_run):
    out, summary = tiny_run
    t = pl.read_parquet(out / "convergence.parquet")
    assert set(t.columns) == {"n_samples", "n_e", "quantity", "value", "stderr", "ci95_lo", "ci95_hi"}
    assert t["n_samples"].max() == summary["n_samples"]
    assert np.all(t["n_e"].to_numpy() == t["n_samples"].to_numpy() * summary["n_loads_per_sample"])
    # at the full size the convergence table's value is the summary's
    full = t.filter((pl.col("n_samples") == summary["n_samples"]) & (pl.col("quantity") == "W_d"))
    assert full["value"][0] == summary["gaussian_fit_W_d"]
    assert (out / "convergence.png").stat().st_size > 0
