"""Progress bars (tqdm, on stderr): shown when asked for, with the right counts;
absent by default when stderr is not a terminal."""

import concurrent.futures as cf
import re

import numpy as np

import granrs
from granrs.ensemble import EnsembleSpec, run_ensemble


def falling_disks():
    scene = granrs.Scene(width=20.0)
    scene.add_disks(np.arange(20) + 0.5, 0.0, 0.5, fixed=True)
    k = np.arange(20)
    scene.add_disks(k + 0.5, 2.0 + (k % 2), 0.4)
    return granrs.Simulation(scene)


def renders(err: str) -> list[str]:
    """The successive states of the bars (tqdm redraws with carriage returns)."""
    return [s.strip() for s in re.split(r"[\r\n]", err) if s.strip()]


def test_run_and_relax_bars(capsys):
    sim = falling_disks()
    sim.run(3000)  # default: no terminal here, so no bar
    assert capsys.readouterr().err == ""
    sim.run(3000, progress=True)
    lines = renders(capsys.readouterr().err)
    assert any(re.match(r"run: +100%.*\b3000/3000\b", s) for s in lines), lines
    info = sim.relax(progress=True)
    lines = renders(capsys.readouterr().err)
    assert info["converged"]
    # the relaxation's bar counts steps and shows the residuals as it goes
    last = [s for s in lines if s.startswith("relax (fire)")][-1]
    assert re.search(r"max\|F\|=[0-9.e+-]+ max\|v\|=[0-9.e+-]+", last), last
    steps = int(re.search(r"(\d+)step", last.replace(" ", "")).group(1))
    assert 0 < steps <= info["steps"]


def test_sample_and_ensemble_bars(capsys, tmp_path):
    granrs.prepare_sample(seed=0, n_bulk=40, n_floor=8, progress=True)
    lines = renders(capsys.readouterr().err)
    assert any(s.startswith("deposit") and "40/40" in s for s in lines), lines
    spec = EnsembleSpec(n_samples=1, n_loads=2, n_bulk=40, n_floor=8, uniform_samples=0)
    with cf.ThreadPoolExecutor(1) as ex:
        run_ensemble(spec, tmp_path, executor=ex, progress=True)
    lines = renders(capsys.readouterr().err)
    # the sample, its 2 point loads and the F0/2 load of the linearity check
    assert any(re.match(r"ensemble: +100%.*\b4/4\b", s) for s in lines), lines
    with cf.ThreadPoolExecutor(1) as ex:
        run_ensemble(spec, tmp_path, executor=ex, progress=None)  # not a terminal: no bar
    assert "ensemble" not in capsys.readouterr().err
