"""The calibration bench: its table's arithmetic on ensembles of known spread, and a
smoke run of the bench itself on the tiny scene."""

import json

import numpy as np
import polars as pl
import pytest

from granrs.bench.calibration import bench_calibration, calibration_table


def test_right_errors_give_a_ratio_of_one_and_too_small_ones_show():
    # 40 ensembles whose estimates scatter by exactly their stated error 0.3, and whose
    # "independent" errors are half of it. The ratio's sampling error is
    # 1/sqrt(2 (K - 1)) = 0.11: tolerances of three of those.
    rng = np.random.default_rng(4)
    v = 17.0 + 0.3 * rng.standard_normal(40)
    rows = pl.DataFrame({"quantity": ["W_d"] * 40, "value": v, "stderr": np.full(40, 0.3),
                         "stderr_if_independent": np.full(40, 0.15)})
    r = calibration_table(rows).row(0, named=True)
    assert r["K"] == 40 and r["mean_stderr"] == pytest.approx(0.3)
    assert r["ratio"] == pytest.approx(1.0, abs=0.34)
    assert r["z_sd_if_independent"] == pytest.approx(2 * r["z_sd"], rel=1e-12)
    # quantities with fewer than 3 usable ensembles are left out
    few = rows.with_columns(pl.when(pl.arange(0, 40) < 38).then(np.nan).otherwise(pl.col("stderr")).alias("stderr"))
    assert calibration_table(few).height == 0


def test_the_bench_runs_and_writes_its_table(tmp_path, capsys):
    table = bench_calibration(tmp_path, quick=True, n_ensembles=3, n_boot=30, progress=False)
    printed = capsys.readouterr().out
    assert "ratio" in printed and "W_d" in printed
    per = pl.read_parquet(tmp_path / "calibration.parquet")
    assert sorted(per["ensemble"].unique().to_list()) == [0, 1, 2]
    assert sorted(per["seed0"].unique().to_list()) == [0, 4, 8]  # disjoint seeds, 4 samples each
    info = json.loads((tmp_path / "calibration.json").read_text())
    assert info["n_ensembles"] == 3 and len(info["table"]) == table.height > 0
