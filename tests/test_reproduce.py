"""The paper's job end to end on a tiny scene: every output, the executor path,
resuming from the cache."""

import concurrent.futures as cf
import json

import numpy as np
import polars as pl
import pytest

from conftest import TINY_REPRODUCE as TINY  # the shared tiny run (fixture ``tiny_run``)
from granrs.ensemble import EnsembleSpec, response_table, run_ensemble


def test_reproduce_writes_every_output_with_the_required_keys(tiny_run):
    out, summary = tiny_run
    for name in ("fig1.png", "fig2.png", "fig3.png", "fig4.png", "profiles.parquet", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    on_disk = json.loads((out / "summary.json").read_text())
    required = {
        "n_bulk", "n_floor", "width_d", "height_d", "n_samples", "n_loads_per_sample", "n_e",
        "response_integral_rel_error", "gaussian_fit_W_d", "fluctuation_exponent",
        "fluctuation_exponent_stderr", "plateau", "linearity_rel_error", "wall_time_s",
    }
    assert required <= set(on_disk)
    assert on_disk["n_e"] == 4 and on_disk["n_bulk"] == 150
    assert {"x_d", "delta_w_d", "w0_d", "w_lo_d", "w_hi_d"} <= set(on_disk["plateau"][0])
    # the floor carries the load: each response integrates to F0 within the static tolerance
    assert on_disk["response_integral_rel_error"] < 1e-2
    table = pl.read_parquet(out / "profiles.parquet")
    assert table.columns == ["sample", "load", "x", "w", "sigma_zz"]
    assert table["sample"].n_unique() == 2 and table["load"].n_unique() == 2


def test_thread_and_process_pools_give_identical_responses(tiny_run, tmp_path):
    out, _ = tiny_run
    spec = EnsembleSpec(**{**TINY, "n_samples": 1})
    with cf.ProcessPoolExecutor(max_workers=2) as ex:
        run = run_ensemble(spec, tmp_path / "proc", executor=ex, progress=False)
    threaded = run_ensemble(spec, out / "cache", progress=False)  # already cached by the thread pool
    a = run.responses("point")
    b = threaded.responses("point")
    assert len(a) == len(b) == 2
    for ra, rb in zip(a, b):
        assert np.array_equal(ra["dfz"], rb["dfz"])


def test_an_interrupted_ensemble_resumes_without_recomputing(tmp_path):
    spec = EnsembleSpec(**{**TINY, "n_samples": 1, "uniform_samples": 0})
    first = run_ensemble(spec, tmp_path, executor=cf.ThreadPoolExecutor(1), progress=False)
    cache = first.cache
    # "interrupt": lose one response, keep the sample and the other response
    lost = cache / "point_0000_01of02.npz"
    kept = cache / "point_0000_00of02.npz"
    before = kept.stat().st_mtime_ns
    ref = np.load(lost)["dfz"]
    lost.unlink()
    second = run_ensemble(spec, tmp_path, executor=cf.ThreadPoolExecutor(1), progress=False)
    assert second.timings["prepare_s"] == []          # the sample was not prepared again
    # another load on the same samples reuses them
    other = run_ensemble(EnsembleSpec(**{**TINY, "n_samples": 1, "uniform_samples": 0, "F0": 3.5}), tmp_path,
                         executor=cf.ThreadPoolExecutor(1), progress=False)
    assert other.cache != cache and other.timings["prepare_s"] == []
    assert len(second.timings["point_s"]) == 1        # only the lost load was recomputed
    assert kept.stat().st_mtime_ns == before
    assert np.array_equal(np.load(lost)["dfz"], ref)  # and it came out the same
    t = response_table(second, np.array([0.0]), np.array([1.0]))
    assert t.height == 2


def test_bad_ensemble_spec():
    with pytest.raises(ValueError, match="n_samples = 0"):
        EnsembleSpec(n_samples=0)
    with pytest.raises(ValueError, match="F0"):
        EnsembleSpec(F0=-1.0)
