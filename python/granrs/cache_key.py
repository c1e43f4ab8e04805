"""Cache keys: a fingerprint of everything that can change a cached sample or response.

A key hashes the resolved arguments of the calls that make an entry (every default
filled in), the defaults of the functions those calls go through, the upper-case
constants of the protocol and of each of its modules, and the protocol's version
(`granrs.ensemble.PROTOCOL_VERSION`, which covers the algorithms themselves). Options
added after keys were first written leave a key out when they have the value that
gives the old bits (`_NEUTRAL_OPTIONS`), so that every key written before stays valid.
`granrs.ensemble.EnsembleSpec.key` and ``sample_key`` put these pieces together.
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Mapping

__all__ = ["fingerprint", "resolved", "load_call", "protocol_state", "prepare_sample_function",
           "sample_functions", "load_functions", "linear_functions", "quasistatic_functions"]


#: Options added after cache keys were first written, with the values that leave the
#: bits as they were: a key leaves such an option out when it has one of them (and,
#: sleeping off everywhere, the constants of sleeping), so every key written before
#: stays valid. Sleeping off gives the bits of the engine before it could sleep
#: (``tests/test_sleep.py`` checks the preparation against digests of that build).
_NEUTRAL_OPTIONS = {"sleep": (False, None),
                    # 20 was the fixed limit (beyond it the path raised; now the DEM takes
                    # the load on): every response written before it became an option is
                    # the same
                    "max_hand_overs": (20,)}
_SLEEP_CONSTANTS = ("SLEEP_DEFAULTS", "SAMPLE_SLEEP")


def _neutral(name: str, value) -> bool:
    return any(value is v or (type(value) is type(v) and value == v) for v in _NEUTRAL_OPTIONS[name])


def _without_neutral(d):
    """``d`` with every neutral option (`_NEUTRAL_OPTIONS`) left out, recursively."""
    if isinstance(d, dict):
        return {k: _without_neutral(v) for k, v in d.items()
                if not (k in _NEUTRAL_OPTIONS and _neutral(k, v))}
    return d


def _mentions_sleep(d) -> bool:
    if isinstance(d, dict):
        return any(k == "sleep" or _mentions_sleep(v) for k, v in d.items())
    return False


def fingerprint(d: dict) -> str:
    import hashlib

    d = _without_neutral(d)
    if not _mentions_sleep(d):
        consts = d.get("constants")
        if isinstance(consts, dict):
            d = {**d, "constants": {k: v for k, v in consts.items() if not k.endswith(_SLEEP_CONSTANTS)}}
    return hashlib.sha1(json.dumps(d, sort_keys=True, default=repr).encode()).hexdigest()[:10]


# --- what a cache key is made of -------------------------------------------------------

def prepare_sample_function():
    from .protocol import prepare_sample

    return prepare_sample


def sample_functions() -> list:
    """The functions whose defaults shape a sample (beyond `prepare_sample`'s own)."""
    from . import protocol
    from .simulation import Simulation

    return [f for f in (getattr(protocol, "make_floor", None), getattr(protocol, "deposit", None),
                        Simulation.__init__, Simulation.relax) if f is not None]


def load_functions() -> list:
    """The functions whose defaults shape a response."""
    from . import protocol
    from .simulation import Simulation

    return [f for f in (protocol.apply_load, protocol.point_load, protocol.uniform_load,
                        getattr(protocol, "top_layer", None), Simulation.relax) if f is not None]


def linear_functions() -> list:
    """The functions whose defaults shape a linear response."""
    from . import protocol
    from .linear import LinearSolver

    return [LinearSolver.__init__, LinearSolver.point_load, LinearSolver.uniform_load, protocol.top_layer]


def quasistatic_functions() -> list:
    """The functions whose defaults shape a quasi-static response."""
    from . import protocol
    from .quasistatic import quasistatic_load, quasistatic_response, quasistatic_uniform_load

    return [quasistatic_load, quasistatic_response, quasistatic_uniform_load, protocol.top_layer]


def resolved(fn, skip: tuple = (), **kw) -> dict:
    """The arguments of a call of ``fn`` with ``kw``, every default filled in (the
    ones in ``skip`` — what cannot change a result, or is given per task — left out).
    An unknown keyword is a ValueError naming it."""
    sig = inspect.signature(fn)
    try:
        bound = sig.bind_partial(**kw)
    except TypeError as e:
        raise ValueError(f"{fn.__name__}: {e}; accepted: {', '.join(sig.parameters)}") from None
    bound.apply_defaults()
    return {k: v for k, v in bound.arguments.items() if k not in skip}


def load_call(load_kw: dict) -> dict:
    """The loads' keywords as `granrs.apply_load` resolves them (the point and uniform
    loads pass theirs on to it)."""
    from .protocol import apply_load

    return resolved(apply_load, ("sample", "ids", "fx", "fz", "copy", "progress"), **load_kw)


def _defaults(fn) -> dict:
    return {name: p.default for name, p in inspect.signature(fn).parameters.items()
            if p.default is not inspect.Parameter.empty and name not in ("progress", "threads")}


def protocol_state(functions: list, version: int) -> dict:
    """Defaults of ``functions``, the constants (upper-case names: numbers, strings,
    tuples, mappings such as ``PAPER``) of the protocol and of each of its modules,
    and the protocol's ``version`` (`granrs.ensemble.PROTOCOL_VERSION`)."""
    import importlib
    import pkgutil

    from . import protocol

    modules = [protocol]
    if hasattr(protocol, "__path__"):
        modules += [importlib.import_module(f"{protocol.__name__}.{m.name}")
                    for m in pkgutil.iter_modules(protocol.__path__)]
    constants = {}
    for mod in modules:
        for k, v in vars(mod).items():
            if k.isupper() and isinstance(v, (bool, int, float, str, tuple, Mapping)):
                constants[f"{mod.__name__}.{k}"] = dict(v) if isinstance(v, Mapping) else v
    return {"defaults": {f"{f.__module__}.{f.__qualname__}": _defaults(f) for f in functions},
            "constants": constants, "protocol_version": version}
