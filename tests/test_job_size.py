"""The job's size and load on the command line (``--samples``, ``--loads``, ``--f0``,
``--seed``), the cache when the size changes (a grown ensemble reuses what is there,
another number of loads does not take the point responses of one for its own), the
F0/2 loads of the linearity check, and Ctrl-C."""

import concurrent.futures as cf
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from granrs import ensemble
from granrs.cli import main
from granrs.ensemble import EnsembleSpec, load_positions, read_response, response_table, run_ensemble

#: A tiny scene (as in test_cache): seconds per ensemble on a thread pool.
SMALL = dict(n_bulk=60, n_floor=8, uniform_samples=0)


def fails(capsys, command, *args) -> str:
    """Runs the command line in process: exit status 2, nothing on stdout, one error
    line and nothing else on stderr (no usage block, no traceback); returns that line."""
    with pytest.raises(SystemExit) as e:
        main([command, *args])
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    last = lines[-1]
    assert last.startswith(f"python -m granrs {command}: error: "), err
    return last


# ----- bad values --------------------------------------------------------------------------

BAD = [
    ("--samples", "0", "0: must be an integer >= 1"),
    ("--samples", "-2", "-2: must be an integer >= 1"),
    ("--samples", "2.5", "'2.5' is not an integer"),
    ("--loads", "0", "0: must be an integer >= 1"),
    ("--loads", "four", "'four' is not an integer"),
    ("--seed", "-1", "-1: must be an integer >= 0"),
    ("--seed", "1e3", "'1e3' is not an integer"),
]
BAD_F0 = [
    ("--f0", "nan", "nan: must be a finite number > 0"),
    ("--f0", "inf", "inf: must be a finite number > 0"),
    ("--f0", "-7", "-7: must be a finite number > 0"),
    ("--f0", "0", "0: must be a finite number > 0"),
    ("--f0", "heavy", "'heavy' is not a number"),
]


@pytest.mark.parametrize("option, value, says", BAD + BAD_F0)
def test_bad_sizes_and_loads_for_reproduce(capsys, tmp_path, option, value, says):
    last = fails(capsys, "reproduce", "--quick", "--out", str(tmp_path), option, value)
    assert last.endswith(f"argument {option}: {says}"), last


@pytest.mark.parametrize("option, value, says", BAD)
def test_bad_sizes_for_study(capsys, tmp_path, option, value, says):
    last = fails(capsys, "study", "protocol", "--quick", "--out", str(tmp_path), option, value)
    assert last.endswith(f"argument {option}: {says}"), last


def test_study_needs_its_reference_samples(capsys, tmp_path):
    # the quick scene loads 2 samples with the reference load: 1 sample is too few
    last = fails(capsys, "study", "protocol", "--quick", "--out", str(tmp_path), "--samples", "1")
    assert "argument --samples: 1: the quick scene applies its reference load to 2 samples" in last, last
    assert last.endswith("must be an integer >= 2"), last
    last = fails(capsys, "study", "protocol", "--scale", "mid", "--out", str(tmp_path), "--samples", "2")
    assert "argument --samples: 2: the mid scene" in last and last.endswith(">= 3"), last
    assert not list(tmp_path.iterdir()), "nothing is written for a bad value"


def test_the_options_reach_the_job(monkeypatch, tmp_path, capsys):
    import granrs.reproduce
    import granrs.study

    seen = {}

    def fake_reproduce(out, quick=False, **kw):
        seen.update(kw, quick=quick)
        return {}

    monkeypatch.setattr(granrs.reproduce, "reproduce", fake_reproduce)
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--samples", "3", "--loads", "3",
                 "--f0", "3.5", "--seed", "4"]) == 0
    assert seen["quick"] and (seen["n_samples"], seen["n_loads"], seen["F0"], seen["seed0"]) == (3, 3, 3.5, 4)
    assert seen["uniform_samples"] == 2          # the quick scene's
    seen.clear()
    monkeypatch.setattr(granrs.reproduce, "MIN_SAMPLES", 1, raising=False)
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--samples", "1"]) == 0
    assert seen["uniform_samples"] == 1          # clamped to the samples there are
    seen.clear()
    assert main(["reproduce", "--out", str(tmp_path), "--samples", "30"]) == 0
    assert seen["n_samples"] == 30 and seen["uniform_samples"] == granrs.reproduce.PAPER["uniform_samples"]
    assert not {"n_loads", "F0", "seed0"} & set(seen)   # the scene's defaults stay
    seen.clear()
    assert main(["reproduce", "--quick", "--out", str(tmp_path)]) == 0
    assert not {"n_samples", "uniform_samples", "n_loads", "F0", "seed0"} & set(seen)

    class Table:
        def select(self, cols):
            return "table"

    def fake_study(out, **kw):
        seen.update(kw)
        return Table()

    seen.clear()
    monkeypatch.setattr(granrs.study, "study_protocols", fake_study)
    assert main(["study", "protocol", "--quick", "--out", str(tmp_path), "--samples", "5", "--loads", "2",
                 "--seed", "7"]) == 0
    assert (seen["n_samples"], seen["n_loads"], seen["seed0"]) == (5, 2, 7)
    capsys.readouterr()


def test_samples_below_what_the_job_needs(capsys, tmp_path, monkeypatch):
    import granrs.reproduce

    monkeypatch.setattr(granrs.reproduce, "MIN_SAMPLES", 2, raising=False)
    last = fails(capsys, "reproduce", "--quick", "--out", str(tmp_path), "--samples", "1")
    assert "argument --samples: 1: must be an integer >= 2" in last, last


def test_bad_specs():
    with pytest.raises(ValueError, match="seed0 = -1: must be an integer >= 0"):
        EnsembleSpec(seed0=-1)
    with pytest.raises(ValueError, match=r"linearity_loads = 3: must be an integer in \[0, n_loads\]"):
        EnsembleSpec(n_loads=2, linearity_loads=3)
    with pytest.raises(ValueError, match="linearity_loads = -1"):
        EnsembleSpec(linearity_loads=-1)
    with pytest.raises(ValueError, match="n_samples = 2.5"):
        EnsembleSpec(n_samples=2.5)
    with pytest.raises(ValueError, match="F0 = nan"):
        EnsembleSpec(F0=float("nan"))
    assert EnsembleSpec(n_loads=2, linearity_loads=0).linearity_loads == 0


def test_counts_are_not_in_the_key():
    base = EnsembleSpec(n_samples=2, n_loads=2, **SMALL)
    for other in (dict(n_samples=9), dict(n_loads=5), dict(linearity_loads=0), dict(seed0=3)):
        s = EnsembleSpec(**{**SMALL, "n_samples": 2, "n_loads": 2, **other})
        assert (s.key(), s.sample_key()) == (base.key(), base.sample_key()), other


# ----- the cache when the size changes -----------------------------------------------------

def mtimes(folder: Path) -> dict:
    return {p.relative_to(folder): p.stat().st_mtime_ns for p in folder.rglob("*.npz")}


def test_a_grown_ensemble_computes_only_the_new_samples(tmp_path):
    def run(n, seed0=0):
        spec = EnsembleSpec(n_samples=n, n_loads=2, seed0=seed0, **{**SMALL, "uniform_samples": min(1, n)})
        with cf.ThreadPoolExecutor(2) as ex:
            return run_ensemble(spec, tmp_path, executor=ex, progress=False)

    first = run(1)
    t = first.timings
    assert (len(t["prepare_s"]), len(t["point_s"]), len(t["half_s"]), len(t["uniform_s"])) == (1, 2, 1, 2)
    before = mtimes(tmp_path)
    assert len(before) == 1 + 2 + 1 + 2
    second = run(2)
    t = second.timings
    assert second.cache == first.cache
    # only sample 1: prepared, and its 2 point loads and its F0/2 load (no uniform loads)
    assert (len(t["prepare_s"]), len(t["point_s"]), len(t["half_s"]), len(t["uniform_s"])) == (1, 2, 1, 0)
    after = mtimes(tmp_path)
    assert {k: after[k] for k in before} == before, "the first sample's files were rewritten"
    assert len(after) == len(before) + 4
    assert [r["sample"] for r in second.responses("point")] == [0, 0, 1, 1]
    # the same samples again: nothing computed; seed 1 alone: nothing but its uniform
    # loads (those go on a run's first sample)
    for n, seed0, uniform in ((2, 0, 0), (1, 1, 2)):
        t = run(n, seed0).timings
        assert t["prepare_s"] == t["point_s"] == t["half_s"] == [], (n, seed0)
        assert len(t["uniform_s"]) == uniform
    now = mtimes(tmp_path)
    assert {k: now[k] for k in after} == after


def test_another_number_of_loads_does_not_reuse_point_responses(tmp_path):
    def run(n_loads):
        spec = EnsembleSpec(n_samples=1, n_loads=n_loads, **{**SMALL, "uniform_samples": 1})
        with cf.ThreadPoolExecutor(2) as ex:
            return run_ensemble(spec, tmp_path, executor=ex, progress=False)

    two = run(2)
    before = mtimes(tmp_path)
    three = run(3)
    t = three.timings
    # the sample and the uniform loads are shared; all 3 point loads (and the F0/2 one) are new
    assert t["prepare_s"] == [] and t["uniform_s"] == []
    assert len(t["point_s"]) == 3 and len(t["half_s"]) == 1
    assert three.cache == two.cache
    after = mtimes(tmp_path)
    assert {k: after[k] for k in before} == before
    width = float(three.responses("point")[0]["width"])
    for run_, n in ((two, 2), (three, 3)):
        got = [float(r["x_load"]) for r in run_.responses("point")]
        assert np.allclose(got, load_positions(width, n)), (n, got)
        half = run_.responses("half")
        assert len(half) == 1 and float(half[0]["x_load"]) == got[0]
    # and the 2-load run, again, finds its own
    assert run(2).timings["point_s"] == []


def test_the_half_loads_of_a_linear_response_give_the_point_table(tmp_path, capsys):
    spec = EnsembleSpec(n_samples=2, n_loads=2, linearity_loads=2, response="linear", **SMALL)
    with cf.ThreadPoolExecutor(2) as ex:
        run = run_ensemble(spec, tmp_path, executor=ex, progress=True)
    n_tasks = 2 * (1 + 2 + 2)
    assert re.search(rf"\b{n_tasks}/{n_tasks}\b", capsys.readouterr().err), "the bar counts the F0/2 loads"
    names = sorted(p.name for p in run.cache.glob("half_*.npz"))
    assert names == ["half_0000_00of02.npz", "half_0000_01of02.npz", "half_0001_00of02.npz",
                     "half_0001_01of02.npz"]
    point, half = run.responses("point"), run.responses("half")
    assert [(r["sample"], r["load"]) for r in half] == [(r["sample"], r["load"]) for r in point]
    for p, h in zip(point, half):
        assert float(h["x_load"]) == float(p["x_load"])
        assert np.allclose(2 * h["dfz"], p["dfz"], rtol=1e-9, atol=1e-12 * np.abs(p["dfz"]).max())
    x_d, w_d = np.arange(-3.0, 3.5, 1.0), np.array([0.5, 1.0, 2.0])
    tp, th = response_table(run, x_d, w_d), response_table(run, x_d, w_d, kind="half")
    assert tp.height == th.height == 4 * len(x_d) * len(w_d)
    assert np.allclose(th["sigma_zz"].to_numpy(), tp["sigma_zz"].to_numpy(), rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="kind = 'double'"):
        run.responses("double")


def test_sweep_removes_only_this_runs_leftovers(tmp_path):
    host, me, other = ensemble._HOST, os.getpid(), 4_000_000
    mine = [f"sample_0000.npz.{me}.0123456789ab.tmp", f"point_0000_00of02.npz.claim.new.{host}.{me}.0123abcd",
            f"x.claim.stale.{host}.{me}.0123abcd", f".clock.{host}.{me}.12345"]
    theirs = [f"sample_0000.npz.{other}.0123456789ab.tmp", "point_0000_01of02.npz", "spec.json"]
    for name in mine + theirs:
        (tmp_path / name).write_text("x")
    (tmp_path / "a.npz.claim").write_text(json.dumps({"host": host, "pid": me}))
    (tmp_path / "b.npz.claim").write_text(json.dumps({"host": host, "pid": other}))
    (tmp_path / "c.npz.claim").write_text(json.dumps({"host": "elsewhere", "pid": me}))
    removed = ensemble._sweep([tmp_path], {me})
    assert sorted(p.name for p in removed) == sorted(mine + ["a.npz.claim"])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(theirs + ["b.npz.claim", "c.npz.claim"])


# ----- Ctrl-C ------------------------------------------------------------------------------

def _stubborn(folder: str) -> None:
    """A task that leaves a temporary file and ignores SIGINT (as a long call into C
    that never checks the signals would)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    (Path(folder) / f"sample_0000.npz.{os.getpid()}.0123456789ab.tmp").write_text("half")
    time.sleep(120)


def test_a_worker_that_does_not_stop_is_terminated_and_its_files_removed(tmp_path):
    pool = ensemble.process_pool(1)
    sub = tmp_path / "samples-x"
    sub.mkdir()
    fut = pool.submit(_stubborn, str(sub))
    deadline = time.monotonic() + 60
    while not list(sub.glob("*.tmp")) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert list(sub.glob("*.tmp")), "the task did not start"
    t0 = time.monotonic()
    ensemble.stop_process_pool(pool, tmp_path, grace_s=0.5)
    assert time.monotonic() - t0 < 10
    assert not list(sub.iterdir())
    with pytest.raises(Exception):   # its worker was terminated: the pool is broken
        fut.result(timeout=10)
    pool.shutdown()


#: ``python -m granrs reproduce`` on a tiny scene (its quick scene made tiny).
DRIVER = textwrap.dedent("""
    import signal
    import sys

    # A terminal's foreground job: SIGINT raises KeyboardInterrupt. (A job started in
    # the background of a non-interactive shell inherits SIGINT ignored, and Python
    # then keeps it ignored: the test must not depend on how pytest was started.)
    signal.signal(signal.SIGINT, signal.default_int_handler)

    if __name__ == "__main__":   # the workers are spawned: they import this file
        import granrs.reproduce as job

        job.QUICK = {**job.QUICK, "n_bulk": 150, "n_floor": 16}
        from granrs.cli import main

        sys.exit(main(sys.argv[1:]))
""")


def partial_files(folder: Path) -> list[str]:
    """Claims, temporary files, and entries that do not read back."""
    from granrs.simulation import Simulation

    bad = [str(p) for p in folder.rglob("*") if p.is_file() and (
        p.name.endswith((".tmp", ".claim")) or ".claim." in p.name or p.name.startswith(".clock."))]
    from granrs.analysis import EnsembleMoments

    for p in folder.rglob("*.npz"):
        try:
            if p.name == "moments.npz":  # the run's figure data, not a cache entry
                EnsembleMoments.load(p)
            else:
                Simulation.load(p) if p.name.startswith("sample_") else read_response(p)
        except ValueError as e:
            bad.append(f"{p}: {e}")
    return bad


def messages(err: str) -> list[str]:
    """stderr without the progress bar's renders."""
    return [s.strip() for s in re.split(r"[\r\n]", err) if s.strip() and not s.strip().startswith("ensemble:")]


@pytest.mark.parametrize("to", ["group", "main"])
def test_ctrl_c_stops_cleanly_and_the_rerun_resumes(tmp_path, to):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    out = tmp_path / "out"
    cmd = [sys.executable, str(driver), "reproduce", "--quick", "--samples", "3", "--loads", "4",
           "--workers", "2", "--out", str(out)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)   # its own process group, as a terminal's job
    try:
        # The signal goes in mid-run: once the first point load is cached (well after
        # the pool and its workers have started), with about 20 tasks still to go.
        deadline = time.monotonic() + 90
        while not list(out.glob("cache/*/point_*.npz")) and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.01)
        assert p.poll() is None, p.communicate()
        assert list(out.glob("cache/*/point_*.npz")), "no point load cached in 90 s"
        t0 = time.monotonic()
        if to == "group":
            os.killpg(p.pid, signal.SIGINT)      # the terminal's Ctrl-C: the main process and its workers
        else:
            p.send_signal(signal.SIGINT)         # the main process alone
        stdout, stderr = p.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, stderr
    assert stdout == "" and "Traceback" not in stderr, stderr
    lines = messages(stderr)
    assert len(lines) == 1 and lines[0].startswith("python -m granrs reproduce: interrupted; "), stderr
    assert took < 20, f"took {took:.1f} s to stop"
    assert partial_files(out) == []
    finished = mtimes(out / "cache")
    assert finished, "the finished entries were removed"
    assert not (out / "summary.json").exists()
    # the rerun takes up from there
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_samples"] == 3 and summary["n_loads_per_sample"] == 4
    now = mtimes(out / "cache")
    assert {k: now[k] for k in finished} == finished, "entries finished before the interrupt were recomputed"
    assert len(now) == 3 + 3 * 4 + 3 + 2 * 2        # samples, point, half and uniform loads (2 samples)
    assert partial_files(out) == []
