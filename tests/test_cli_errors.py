"""Bad command-line arguments end in one line of error (after argparse's usage line)
and exit status 2, argparse's convention — never a traceback."""

import os
import subprocess
import sys

import pytest

from granrs.cli import main


def fails(capsys, *args) -> str:
    """Runs the command line in process; it must exit with status 2 and one error line."""
    with pytest.raises(SystemExit) as e:
        main(list(args))
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("python -m granrs reproduce: error: "), err
    return last


@pytest.mark.parametrize("value, says", [("-3", "-3: must be an integer >= 1"), ("0", "0: must be"),
                                         ("two", "'two' is not an integer")])
def test_bad_worker_counts(capsys, value, says, tmp_path):
    last = fails(capsys, "reproduce", "--quick", "--out", str(tmp_path), "--workers", value)
    assert "argument --workers: " + says in last


def test_out_that_cannot_be_written(capsys, tmp_path):
    # A read-only folder (root may write anyway: then /sys, where nobody may create one).
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        target = locked / "out" if not os.access(locked, os.W_OK) else "/sys/granrs_out"
        assert f"--out {target}: cannot write there" in fails(capsys, "reproduce", "--quick", "--out", str(target))
    finally:
        locked.chmod(0o700)


def test_out_or_cache_naming_a_file(capsys, tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    for option in ("--out", "--cache"):
        last = fails(capsys, "reproduce", "--quick", "--out", str(tmp_path / "out"), option, str(f))
        assert f"{option} {f}: is a file, not a folder" in last
    last = fails(capsys, "reproduce", "--quick", "--out", str(f / "sub"))
    assert f"--out {f / 'sub'}: cannot write there" in last


def test_the_real_command_exits_with_status_2_and_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "granrs", "reproduce", "--workers", "-3", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1] == (
        "python -m granrs reproduce: error: argument --workers: -3: must be an integer >= 1")


def test_bench_help_names_every_accuracy_knob(capsys):
    """`--knobs` accepts the keys of the accuracy sweeps; its help must name each one
    (a knob added to the sweeps and forgotten in the help fails here)."""
    from granrs.bench.accuracy import SWEEPS

    with pytest.raises(SystemExit) as e:
        main(["bench", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    line = text[text.index("accuracy: a subset of"):].split(")")[0]
    missing = [k for k in SWEEPS if k not in line.replace(",", " ").split()]
    assert not missing, (missing, line)
