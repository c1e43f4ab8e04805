"""`granrs.analysis.EnsembleMoments`: what the figures draw of an ensemble, kept in a
small file — the same numbers as the ensemble's, the same figures, and what ``reproduce``
writes."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from granrs import figures
from granrs.analysis import FIGURE_N_E, EnsembleMoments, ensemble_from_table
from granrs.synthetic import synthetic_ensemble


@pytest.fixture(scope="module")
def ens():
    # 12 samples x 10 loads = 120 realizations: every size the figures draw is there.
    return ensemble_from_table(synthetic_ensemble(n_samples=12, n_loads=10, seed=3))


def test_moments_are_the_ensembles(ens):
    m = EnsembleMoments.from_ensemble(ens)
    assert m.n_values == (*FIGURE_N_E, 120) and m.n_e == ens.n_e == 120
    for n in m.n_values:
        assert np.array_equal(m.mean(n), ens.mean(n))
        assert np.array_equal(m.std(n), ens.std(n), equal_nan=True)
    assert np.array_equal(m.mean(), ens.mean()) and np.array_equal(m.std(), ens.std())
    assert np.isnan(m.std(1)).all()  # one realization has no spread (ddof = 1)


def test_what_is_not_kept_is_refused(ens):
    m = EnsembleMoments.from_ensemble(ens, n_values=(1, 10))
    assert m.n_values == (1, 10, 120)
    with pytest.raises(ValueError, match=r"n_e = 7 is not kept: these moments have N_e in \(1, 10, 120\)"):
        m.mean(7)
    with pytest.raises(ValueError, match="ddof = 0"):
        m.std(10, ddof=0)
    with pytest.raises(AttributeError, match="not the realizations"):
        m.values
    with pytest.raises(ValueError, match="derivatives must be"):
        EnsembleMoments.from_ensemble(ens, derivatives=(np.zeros(3), np.zeros(3)))


def test_save_and_load(ens, tmp_path):
    d = (np.linspace(-1, 1, ens.x.size), np.cos(ens.x))
    m = EnsembleMoments.from_ensemble(ens, derivatives=d)
    m.save(tmp_path / "m.npz")
    back = EnsembleMoments.load(tmp_path / "m.npz")
    assert back.n_values == m.n_values
    pairs = [(back.w, m.w), (back.x, m.x), (back.means, m.means), (back.derivatives[0], d[0]),
             (back.derivatives[1], d[1])]
    for a, b in pairs:
        assert np.array_equal(a, b)
    assert np.array_equal(back.stds, m.stds, equal_nan=True)
    (tmp_path / "bad.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="bad.npz"):
        EnsembleMoments.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match="not an EnsembleMoments file"):
        EnsembleMoments.load(tmp_path / "other.npz")


def test_figures_from_the_moments_are_the_same_pixels(ens, tmp_path):
    d1, d2 = np.gradient(ens.mean()[3], ens.x), np.gradient(np.gradient(ens.mean()[3], ens.x), ens.x)
    m = EnsembleMoments.from_ensemble(ens, derivatives=(d1, d2))
    a = figures.all_figures(ens, tmp_path / "a", derivatives=(d1, d2))
    b = figures.all_figures(m, tmp_path / "b", derivatives=m.derivatives)
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    # A figure that needs the realizations says so instead of drawing something else.
    from granrs.analysis import plateau_vs_ensemble_size

    with pytest.raises(AttributeError, match="realizations"):
        plateau_vs_ensemble_size(m, [5], method="random")


def test_reproduce_writes_the_moments_of_its_table(tiny_run):
    out, _ = tiny_run
    m = EnsembleMoments.load(out / "moments.npz")
    ens = ensemble_from_table(pl.read_parquet(out / "profiles.parquet"))
    assert m.n_e == ens.n_e
    assert np.array_equal(m.mean(), ens.mean())
    assert m.derivatives is not None and m.derivatives[0].shape == ens.x.shape


def test_paper_page_rebuilds_from_its_small_files(tiny_run, tmp_path):
    """``benches/paper_page.py``: collect a run's small files, then redraw its figures
    and print its tables from them alone (the run folder gone)."""
    import json
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    out, summary = tiny_run
    run = tmp_path / "run"
    shutil.copytree(out, run, ignore=shutil.ignore_patterns("cache"))
    script = Path(__file__).resolve().parent.parent / "benches" / "paper_page.py"
    docs = tmp_path / "docs"

    def page(*args):
        return subprocess.run([sys.executable, str(script), "--docs", str(docs), *args], check=True,
                              capture_output=True, text=True).stdout

    page("collect", "tiny", str(run), "--n-boot", "20")
    shutil.rmtree(run)
    small = sorted(p.name for p in (docs / "runs").iterdir())
    assert small == ["tiny_convergence.parquet", "tiny_moments.npz", "tiny_summary.json", "tiny_tail.json",
                     "tiny_uniform_x0.parquet"]
    assert sum(p.stat().st_size for p in (docs / "runs").iterdir()) < 2_000_000
    page("figures", "tiny")
    assert sorted(p.name for p in (docs / "figures").iterdir()) == [
        "tiny_convergence.png", "tiny_fig1.png", "tiny_fig2.png", "tiny_fig3.png", "tiny_fig4.png"]
    text = page("tables", "tiny")
    w = summary["estimates"]["W_d"]
    assert f"| W (Gaussian fit, w = ⟨d⟩), ⟨d⟩ | {w['value']:.2f} ± {w['stderr']:.2f} |" in text
    tail = json.loads((docs / "runs" / "tiny_tail.json").read_text())
    assert len(tail["x_d"]) == len(tail["mean"]) == len(tail["stderr"]) > 0
