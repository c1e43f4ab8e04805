"""Ensembles on a dask.distributed cluster: `run_ensemble` with a LocalCluster of two
worker processes (``client.get_executor()``) gives bit-identical tables to the
process pool. Skipped when dask is not installed (``pip install 'granrs[dask]'``)."""

from __future__ import annotations

import concurrent.futures as cf
import logging

import numpy as np
import pytest

from granrs.ensemble import EnsembleSpec, response_table, run_ensemble

distributed = pytest.importorskip("distributed")

TINY = EnsembleSpec(n_samples=2, n_loads=2, n_bulk=150, n_floor=16, uniform_samples=1)


@pytest.fixture(scope="module")
def client():
    # two worker processes of one thread each, like the default process pool; no
    # dashboard (it needs a free port and bokeh)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


def test_dask_cluster_gives_the_process_pool_bits(client, tmp_path):
    with cf.ProcessPoolExecutor(max_workers=2) as ex:
        pool = run_ensemble(TINY, tmp_path / "pool", executor=ex, progress=False)
    on_dask = run_ensemble(TINY, tmp_path / "dask", executor=client.get_executor(), progress=False)
    # the dask run computed everything itself (a separate cache), on the cluster's workers
    assert len(on_dask.timings["prepare_s"]) == TINY.n_samples
    assert len(on_dask.timings["point_s"]) == TINY.n_samples * TINY.n_loads
    assert len(on_dask.timings["uniform_s"]) == TINY.uniform_samples * len(TINY.uniform_angles)
    x_d, w_d = np.arange(-5.0, 5.5, 0.5), np.array([0.25, 0.5, 1.0, 2.0, 4.0])
    for kind in ("point", "uniform"):
        a = response_table(pool, x_d, w_d, kind=kind)
        b = response_table(on_dask, x_d, w_d, kind=kind)
        assert a.height > 0
        assert a.equals(b), kind  # bit for bit, every column
        for ra, rb in zip(pool.responses(kind), on_dask.responses(kind)):
            assert np.array_equal(ra["dfz"], rb["dfz"]) and int(ra["steps"]) == int(rb["steps"])
    for s in range(TINY.n_samples):
        assert np.array_equal(pool.sample(s).positions, on_dask.sample(s).positions)
