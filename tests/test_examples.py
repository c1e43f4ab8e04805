"""The examples people copy run: the README's Python block, and every docstring example
of the installed package (each module's doctests, as ``--doctest-modules`` would run
them, but on the installed granrs, so the same test works with an editable install
and with a wheel)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import granrs

ROOT = Path(__file__).resolve().parent.parent


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", path.read_text(), flags=re.M | re.S)


def test_readme_example_runs(capsys):
    blocks = _python_blocks(ROOT / "README.md")
    assert len(blocks) == 1, "the README has one Python example"
    exec(compile(blocks[0], "README.md", "exec"), {"__name__": "__readme__"})
    # what the example prints: converged, the floor carries the weight, the floor
    # stress integrates to the floor load
    assert capsys.readouterr().out.split() == ["True", "1.0", "1.0"]


def _modules() -> list[str]:
    """Every module of the installed package that has docstring examples."""
    names = [granrs.__name__]
    for info in pkgutil.walk_packages(granrs.__path__, prefix="granrs."):
        if not info.name.endswith("__main__"):
            names.append(info.name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    return sorted(n for n in names if any(t.examples for t in finder.find(importlib.import_module(n), n)))


@pytest.mark.parametrize("name", _modules())
def test_docstring_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(module, name) if t.examples]
    for t in tests:
        runner.run(t)
    result = runner.summarize(verbose=False)
    assert result.attempted > 0
    assert result.failed == 0, f"{result.failed} of {result.attempted} docstring examples of {name} failed (output above)"


def test_the_public_modules_have_examples():
    """The modules a user starts from each show an example (so the doctests above cover them)."""
    finder = doctest.DocTestFinder(exclude_empty=True)
    for name in ("granrs.cg", "granrs.simulation", "granrs.protocol", "granrs.plot", "granrs.lammps",
                 "granrs.analysis.plateau", "granrs.figures"):
        module = importlib.import_module(name)
        assert sum(len(t.examples) for t in finder.find(module, name)) > 0, name
