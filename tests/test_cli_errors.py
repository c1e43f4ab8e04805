"""Bad command-line arguments end in one line of error (after argparse's usage line)
and exit status 2, argparse's convention — never a traceback."""

import os
import subprocess
import sys

import pytest

from granrs.cli import main


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "granrs", *args], capture_output=True, text=True, timeout=120)


def error_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert "Traceback" not in stderr, stderr
    assert lines[-1].startswith("python -m granrs reproduce: error: "), stderr
    return lines[-1]


@pytest.mark.parametrize("value, says", [("-3", "-3: must be an integer >= 1"), ("0", "0: must be"),
                                         ("two", "'two' is not an integer")])
def test_bad_worker_counts(value, says, tmp_path):
    r = run_cli("reproduce", "--quick", "--out", str(tmp_path), "--workers", value)
    assert r.returncode == 2
    assert "argument --workers: " + says in error_line(r.stderr)


def test_out_that_cannot_be_written(tmp_path):
    # A read-only folder (root may write anyway: then /sys, where nobody may create one).
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        target = locked / "out" if not os.access(locked, os.W_OK) else "/sys/granrs_out"
        r = run_cli("reproduce", "--quick", "--out", str(target))
        assert r.returncode == 2
        assert f"--out {target}: cannot write there" in error_line(r.stderr)
    finally:
        locked.chmod(0o700)


def test_out_or_cache_naming_a_file(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    for option in ("--out", "--cache"):
        args = ["reproduce", "--quick", "--out", str(tmp_path / "out"), option, str(f)]
        r = run_cli(*args)
        assert r.returncode == 2
        assert f"{option} {f}: is a file, not a folder" in error_line(r.stderr)
        with pytest.raises(SystemExit) as e:  # the same in process
            main(args)
        assert e.value.code == 2


def test_out_under_a_file_cannot_be_written(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    r = run_cli("reproduce", "--quick", "--out", str(f / "sub"))
    assert r.returncode == 2
    assert f"--out {f / 'sub'}: cannot write there" in error_line(r.stderr)
