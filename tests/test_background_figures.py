"""The job's figures drawn in a worker process while the errors run: the same PNG
bytes as drawn in the job's own process, and drawn there when no worker can start."""

import numpy as np
import pytest

from granrs import analysis, figures, reproduce
from granrs.synthetic import synthetic_ensemble


@pytest.fixture
def run_dir(tmp_path):
    ens = analysis.ensemble_from_table(synthetic_ensemble(3, 2, w=np.geomspace(0.2, 10, 14), seed=1))
    d1, d2 = np.gradient(ens.mean()[5], ens.x), np.gradient(np.gradient(ens.mean()[5], ens.x), ens.x)
    analysis.EnsembleMoments.from_ensemble(ens, derivatives=(d1, d2)).save(tmp_path / "moments.npz")
    return tmp_path, ens, (d1, d2)


def _pngs(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("fig*.png"))}


def test_the_worker_draws_the_figures_the_job_would(run_dir, tmp_path_factory):
    out, ens, der = run_dir
    figs = reproduce._BackgroundFigures(out, None)
    assert figs.job is not None   # a worker started (the fallback is the next test)
    figs.finish(ens, derivatives=der)
    here = tmp_path_factory.mktemp("here")
    figures.all_figures(ens, here, derivatives=der)
    got, want = _pngs(out), _pngs(here)
    assert sorted(got) == ["fig1.png", "fig2.png", "fig3.png", "fig4.png"]
    assert got == want


def test_without_a_worker_the_figures_are_drawn_in_the_job(run_dir, monkeypatch):
    out, ens, der = run_dir
    import granrs.ensemble

    def no_pool(n):
        raise OSError("no processes here")

    monkeypatch.setattr(granrs.ensemble, "process_pool", no_pool)
    figs = reproduce._BackgroundFigures(out, None)
    assert figs.job is None and figs.pool is None
    figs.finish(ens, derivatives=der)
    assert sorted(_pngs(out)) == ["fig1.png", "fig2.png", "fig3.png", "fig4.png"]
