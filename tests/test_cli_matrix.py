"""Every command x every kind of bad argument: a bad ``--out``, a bad number, a missing,
unreadable or unknown input. Each ends in exactly one line on stderr,
``python -m granrs COMMAND: error: ...``, naming the value and what is accepted, with
nothing on stdout and exit status 2, before any computation starts: the commands'
computations are replaced by a stub that fails the test if it is reached (and
`test_the_good_arguments_reach_the_computation` checks that, with the bad value
taken out, each command line does reach it)."""

import subprocess
import sys
from pathlib import Path

import pytest

from granrs.cli import main

DATA = Path(__file__).parent / "data"
SAMPLE = str(DATA / "save_v1.npz")


class Started(Exception):
    """A computation was reached."""


#: The computations of the commands, as `granrs.cli` calls them.
COMPUTATIONS = [
    ("granrs.reproduce", "reproduce"),
    ("granrs.study", "study_protocols"),
    ("granrs.bench.engine", "bench_engine"),
    ("granrs.bench.accuracy", "bench_accuracy"),
    ("granrs.bench.calibration", "bench_calibration"),
    ("granrs.bench.front", "bench_front"),
    ("granrs.plot", "show"),
]


@pytest.fixture
def stubbed(monkeypatch):
    import importlib

    def started(*args, **kwargs):
        raise Started()

    for module, name in COMPUTATIONS:
        monkeypatch.setattr(importlib.import_module(module), name, started)


@pytest.fixture
def files(tmp_path):
    """Paths the cases name: ``FILE`` (a plain file), ``EMPTY`` (0 bytes), ``GARBAGE``
    (text, not a save file), ``DIR`` (a folder), ``MISSING`` (nothing there)."""
    (tmp_path / "FILE").write_text("x")
    (tmp_path / "EMPTY").write_bytes(b"")
    (tmp_path / "GARBAGE.npz").write_bytes(b"this is not a zip archive\n" * 10)
    (tmp_path / "DIR").mkdir()
    return {"FILE": str(tmp_path / "FILE"), "EMPTY": str(tmp_path / "EMPTY"), "GARBAGE": str(tmp_path / "GARBAGE.npz"),
            "DIR": str(tmp_path / "DIR"), "MISSING": str(tmp_path / "MISSING.npz"), "TMP": str(tmp_path)}


#: Each command's good command line (``{TMP}`` etc. filled from `files`).
BASE = {
    "reproduce": ["reproduce", "--quick", "--out", "{TMP}/out"],
    "study": ["study", "protocol", "--quick", "--out", "{TMP}/out"],
    "bench engine": ["bench", "engine"],
    "bench accuracy": ["bench", "accuracy", "--quick", "--out", "{TMP}/out"],
    "bench calibration": ["bench", "calibration", "--quick", "--out", "{TMP}/out"],
    "bench front": ["bench", "front", "--knob", "ramp", "--values", "1,2", "--scene", "tiny", "--out", "{TMP}/out"],
    "show": ["show", SAMPLE, "--out", "{TMP}/fig.png"],
}

#: (command, kind, arguments that replace or add to the good line, what the error line
#: must contain: the value and what is accepted).
CASES = [
    # --- a bad --out ---------------------------------------------------------------------
    *[(cmd, "out", ["--out", "{FILE}"], ["{FILE}", "is a file, not a folder"])
      for cmd in ("reproduce", "study", "bench accuracy", "bench calibration", "bench front")],
    *[(cmd, "out", ["--out", "{FILE}/sub"], ["{FILE}/sub", "cannot write there"])
      for cmd in ("reproduce", "study", "bench accuracy", "bench calibration", "bench front")],
    *[(cmd, "out", ["--out", ""], ["''", "an empty path; give a folder"])
      for cmd in ("reproduce", "study", "bench accuracy", "bench calibration", "bench front")],
    ("bench engine", "out", ["--out", "{TMP}/out"], ["--out", "an option of bench accuracy, calibration and front"]),
    ("show", "out", ["--out", "{DIR}"], ["{DIR}", "is a folder; give a file name"]),
    ("show", "out", ["--out", "{TMP}/no/such/fig.png"], ["{TMP}/no/such/fig.png", "does not exist"]),
    ("show", "out", ["--out", "{FILE}/fig.png"], ["{FILE}/fig.png", "is a file, not a folder"]),
    ("show", "out", ["--out", "{TMP}/fig.txt"], ["{TMP}/fig.txt", "the suffix must be one of", ".png"]),
    ("show", "out", ["--out", ""], ["''", "give a file name"]),
    # --- a bad number --------------------------------------------------------------------
    ("reproduce", "number", ["--samples", "0"], ["--samples: 0", "must be an integer >= 1"]),
    ("reproduce", "number", ["--samples", "1"], ["--samples: 1", "must be an integer >= 2"]),
    ("reproduce", "number", ["--loads", "-4"], ["--loads: -4", "must be an integer >= 1"]),
    ("reproduce", "number", ["--loads", "two"], ["--loads: 'two'", "is not an integer"]),
    ("reproduce", "number", ["--f0", "nan"], ["--f0: nan", "must be a finite number > 0"]),
    ("reproduce", "number", ["--f0", "-7"], ["--f0: -7", "must be a finite number > 0"]),
    ("reproduce", "number", ["--seed", "-1"], ["--seed: -1", "must be an integer >= 0"]),
    ("reproduce", "number", ["--workers", "0"], ["--workers: 0", "must be an integer >= 1"]),
    ("reproduce", "number", ["--workers", "100000"], ["--workers: 100000", "must be an integer from 1 to"]),
    ("study", "number", ["--samples", "1"], ["--samples: 1", "must be an integer >= 2"]),
    ("study", "number", ["--loads", "0"], ["--loads: 0", "must be an integer >= 1"]),
    ("study", "number", ["--seed", "1.5"], ["--seed: '1.5'", "is not an integer"]),
    ("study", "number", ["--workers", "-2"], ["--workers: -2", "must be an integer >= 1"]),
    ("bench engine", "number", ["--sizes", "0"], ["--sizes: 0", "must be an integer >= 3600"]),
    ("bench engine", "number", ["--sizes", "3600", "-5"], ["--sizes: -5", "must be an integer >= 3600"]),
    ("bench engine", "number", ["--steps", "-1"], ["--steps: -1", "must be an integer >= 1"]),
    ("bench engine", "number", ["--steps", "0"], ["--steps: 0", "must be an integer >= 1"]),
    ("bench engine", "number", ["--threads", "0"], ["--threads: 0", "must be an integer >= 1"]),
    ("bench engine", "number", ["--threads", "1", "100000"], ["--threads: 100000", "must be an integer from 1 to"]),
    ("bench engine", "number", ["--repeats", "0"], ["--repeats: 0", "must be an integer >= 1"]),
    ("bench engine", "number", ["--seed", "3"], ["--seed", "an option of bench accuracy, calibration and front"]),
    ("bench accuracy", "number", ["--seed", "-1"], ["--seed: -1", "must be an integer >= 0"]),
    ("bench accuracy", "number", ["--ensembles", "5"], ["--ensembles", "an option of bench calibration"]),
    ("bench calibration", "number", ["--ensembles", "2"], ["--ensembles: 2", "must be an integer >= 3"]),
    ("bench calibration", "number", ["--workers", "0"], ["--workers: 0", "must be an integer >= 1"]),
    ("bench calibration", "number", ["--sizes", "3600"], ["--sizes", "an option of bench engine"]),
    ("show", "number", ["--w", "0"], ["--w: 0", "must be a finite number > 0"]),
    ("show", "number", ["--w", "-1"], ["--w: -1", "must be a finite number > 0"]),
    ("show", "number", ["--w", "inf"], ["--w: inf", "must be a finite number > 0"]),
    ("show", "number", ["--w", "wide"], ["--w: 'wide'", "is not a number"]),
    # --- a missing, unreadable or unknown input ------------------------------------------
    ("show", "input", ["show", "{MISSING}"], ["{MISSING}", "no such file", "written by Simulation.save"]),
    ("show", "input", ["show", "{EMPTY}"], ["{EMPTY}", "not a readable granrs save file: empty file (0 bytes)"]),
    ("show", "input", ["show", "{GARBAGE}"], ["{GARBAGE}", "not a readable granrs save file: not a .npz (zip) archive"]),
    ("show", "input", ["show", "{DIR}"], ["{DIR}", "is a folder", "written by Simulation.save"]),
    ("show", "input", ["--reference", "{MISSING}"], ["--reference: {MISSING}", "no such file"]),
    ("show", "input", ["--reference", "{EMPTY}"], ["--reference: {EMPTY}", "empty file"]),
    ("show", "input", ["--field", "zx"], ["'zx'", "choose from"]),
    *[(cmd, "input", ["--cache", "{FILE}"], ["--cache {FILE}", "is a file, not a folder"])
      for cmd in ("reproduce", "study", "bench calibration", "bench front")],
    ("reproduce", "input", ["--response", "exact"], ["'exact'", "choose from 'dem', 'linear'"]),
    ("study", "input", ["--protocols", "paper", "rain"], ["'rain'", "choose from 'gentle', 'pile', 'paper', 'mu0'"]),
    ("study", "input", ["--scale", "huge"], ["'huge'", "choose from 'quick', 'mid', 'paper'"]),
    ("bench engine", "input", ["--knobs", "dt"], ["--knobs", "an option of bench accuracy"]),
    ("bench accuracy", "input", ["--knobs", "dt", "gravity"], ["'gravity'", "choose from 'dt'"]),
    ("bench calibration", "input", ["--cache", ""], ["''", "an empty path"]),
    ("bench front", "number", ["--samples", "1"], ["--samples: 1", "must be an integer >= 2"]),
    ("bench front", "number", ["--values", "1,-2"], ["'-2'", "ramp time in sqrt(<d>/g), >= 0"]),
    ("bench front", "number", ["--values", "1,fast"], ["'fast'", "expected a number or 'default'"]),
    ("bench front", "number", ["--reference", "3"], ["--reference: '3'", "must be one of --values"]),
    ("bench front", "input", ["--knob", "speed"], ["'speed'", "choose from 'ramp', 'fire_dt_max', 'tol', 'response', 'loads'"]),
    ("bench front", "input", ["--scene", "huge"], ["'huge'", "choose from 'paper', 'quick', 'tiny'"]),
]


def command_line(cmd: str, change: list[str], files: dict) -> list[str]:
    """The good line of ``cmd`` with ``change`` applied: an option already there gets the
    new value(s); a positional (``show``'s sample) is replaced; anything else is added."""
    line = list(BASE[cmd])
    if not change:
        pass
    elif change[0] == "show":              # show's sample
        line[1] = change[1]
    elif change[0] in line:
        k = line.index(change[0])
        line[k:k + 2] = change
    else:
        line += change
    return [a.format(**files) for a in line]


@pytest.mark.parametrize("cmd, kind, change, says", CASES,
                         ids=[f"{c}-{k}-{' '.join(a)}" for c, k, a, _ in CASES])
def test_a_bad_argument_is_one_line_on_stderr_and_exit_status_2(stubbed, files, capsys, cmd, kind, change, says):
    argv = command_line(cmd, change, files)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2, argv
    out, err = capsys.readouterr()
    assert out == "", out
    lines = err.splitlines()
    assert len(lines) == 1 and err.endswith("\n"), err
    assert lines[0].startswith(f"python -m granrs {cmd.split()[0]}: error: "), err
    for s in says:
        assert s.format(**files) in lines[0], (s, err)


@pytest.mark.parametrize("cmd", list(BASE))
def test_the_good_arguments_reach_the_computation(stubbed, files, cmd):
    with pytest.raises(Started):
        main(command_line(cmd, [], files))


def test_the_matrix_covers_every_command_and_kind():
    from granrs.cli import _BENCH_OPTIONS

    assert set(BASE) == {"reproduce", "study", "show"} | {f"bench {w}" for w in _BENCH_OPTIONS}
    for cmd in BASE:
        assert {k for c, k, _, _ in CASES if c == cmd} == {"out", "number", "input"}, cmd


def test_the_real_command_line(tmp_path):
    # The three: --out under a file, an empty sample, a pile of no disks.
    (tmp_path / "FILE").write_text("x")
    (tmp_path / "EMPTY").write_bytes(b"")
    for args, says in [
        (["study", "protocol", "--out", str(tmp_path / "FILE" / "sub")], "cannot write there (Not a directory)"),
        (["show", str(tmp_path / "EMPTY"), "--out", str(tmp_path / "x.png")], "empty file (0 bytes)"),
        (["bench", "engine", "--sizes", "0"], "argument --sizes: 0: must be an integer >= 3600"),
    ]:
        r = subprocess.run([sys.executable, "-m", "granrs", *args], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stdout == "", (args, r)
        assert len(r.stderr.splitlines()) == 1 and says in r.stderr, (args, r.stderr)
