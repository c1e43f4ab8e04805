"""The compiled module is the one abi3 build (CPython's stable ABI, one wheel for every
CPython >= 3.10), and no older build shadows it."""

from __future__ import annotations

import importlib.machinery
from pathlib import Path

import granrs
from granrs import _granrs


def test_the_engine_is_the_abi3_build_and_nothing_shadows_it():
    here = Path(_granrs.__file__)
    assert here.name == "_granrs.abi3.so" or here.suffix == ".pyd", here.name
    # An extension built before the switch to abi3 (_granrs.cpython-3XX-...so) would be
    # imported in preference to _granrs.abi3.so, silently running an old engine.
    others = [p.name for p in Path(granrs.__file__).parent.glob("_granrs*")
              if p.suffix != ".pyi" and p.name != here.name
              and any(p.name.endswith(s) for s in importlib.machinery.EXTENSION_SUFFIXES)]
    assert not others, (f"stale compiled module(s) {others} beside {here.name}: delete them "
                        "(left by a build from before the abi3 wheel), then import again")
