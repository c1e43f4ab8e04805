"""Readers refuse garbage: save files (formats 1 to 3, and cached samples), cached
responses, LAMMPS data files and LAMMPS dumps, fuzzed with `hypothesis` from real
files (the fixtures in tests/data, and files the writers make of them).

Each case is a damaged copy: truncated, bytes flipped (in the file, or inside a
member with its checksum made right again), a field's values set to NaN, inf, a
negative radius, an id out of range, a pair twice, its dtype or shape changed, a
count made absurd, ... Each must either be read, and then hold what the file holds
(finite, radii and masses > 0, the file's own values: nothing silently changed), or
raise ``ValueError`` naming the file; never another exception, a panic, a hang
(over 5 s; an alarm stops it) or a ``MemoryError``. The cases a reader must refuse
(non-finite values, negative radii, ids out of range or twice, the wrong kind of
array) are asserted to be refused.

A seeded quick set (a few hundred cases per reader) always runs; the ``slow`` set
runs over 2,000 per reader (about a minute in all)."""

from __future__ import annotations

import io
import json
import math
import signal
import time
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import granrs
from granrs import lammps
from granrs._util import read_npz
from granrs.ensemble import read_response

DATA = Path(__file__).parent / "data"
QUICK, SLOW = 100, 1000      # examples per strategy: two strategies per reader

# ----- the contract -----------------------------------------------------------------------


class Hang(Exception):
    pass


@contextmanager
def at_most(seconds: float):
    def alarm(signum, frame):
        raise Hang(f"over {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def outcome(read, path: Path):
    """``read(path)``, or ``None`` if it raised a ``ValueError`` naming the file. Any
    other exception (a panic, ``MemoryError``, ``TypeError``, ...) or a hang fails."""
    t0 = time.perf_counter()
    with at_most(5.0):
        try:
            value = read(path)
        except ValueError as e:
            assert str(path) in str(e), f"the error does not name the file: {e}"
            assert "\n" not in str(e).strip(), f"not one line: {e!r}"
            return None
    assert time.perf_counter() - t0 < 5.0
    return value


def conf(n: int):
    return settings(max_examples=n, derandomize=True, database=None, deadline=None,
                    suppress_health_check=list(HealthCheck))


SPECIALS = [math.nan, math.inf, -math.inf, -1.0, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300, 0.5, 3.0]
BAD_FLOATS = {"nan", "inf", "-inf"}
IDS = [-1, -(2**40), 2**31, 2**32, 2**63 - 1, 0, 1, 7, 44, 45, 46, 165, 166, 10**6]

# ----- byte-level damage, any file ---------------------------------------------------------

byte_damage = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0, 1)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), min_size=1, max_size=8)),
    st.tuples(st.just("zero"), st.floats(0, 1), st.integers(1, 64)),
    st.tuples(st.just("splice"), st.floats(0, 1), st.binary(min_size=1, max_size=32)),
)


def damage_bytes(raw: bytes, how) -> bytes:
    kind = how[0]
    if kind == "truncate":
        return raw[: int(how[1] * len(raw))]
    b = bytearray(raw)
    if kind == "flip":
        for where, mask in how[1]:
            k = min(int(where * len(b)), len(b) - 1)
            b[k] ^= mask
    elif kind == "zero":
        k = int(how[1] * len(b))
        b[k:k + how[2]] = bytes(len(b[k:k + how[2]]))
    else:
        k = int(how[1] * len(b))
        b[k:k] = how[2]
    return bytes(b)


def rezip(members: dict[str, bytes]) -> bytes:
    """An .npz of the given raw members (checksums computed anew)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    return buf.getvalue()


def members_of(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


member_damage = st.tuples(st.integers(0, 10**6), st.sampled_from(["header", "data", "any"]), byte_damage)


def damage_member(members: dict[str, bytes], how) -> bytes:
    """One member's raw .npy bytes damaged, in its header or its data, and zipped again
    with a good checksum: what the zip layer cannot catch."""
    pick, where, dmg = how
    names = sorted(members)
    name = names[pick % len(names)]
    raw = members[name]
    head = 10 + int.from_bytes(raw[8:10], "little") if raw[:6] == b"\x93NUMPY" else 0
    if where == "header":
        raw = damage_bytes(raw[:head], dmg) + raw[head:]
    elif where == "data":
        raw = raw[:head] + damage_bytes(raw[head:], dmg) if len(raw) > head else raw
    else:
        raw = damage_bytes(raw, dmg)
    return rezip({**members, name: raw})


# ----- save files --------------------------------------------------------------------------


def _save_corpus(tmp: Path) -> dict[str, tuple[dict, dict]]:
    """(arrays, meta) of real save files, by format: 1 (the fixture written by the
    engine of format 1: loads mid-ramp, loaded springs), 3 (the same state saved by
    this engine), 2 (that file as format 2 wrote it: no ``order``), and a cached
    ensemble sample (format 3, 166 disks, 255 contacts)."""
    out = {}
    granrs.Simulation.load(DATA / "save_v1.npz").save(tmp / "v3.npz")
    for name, path in (("v1", DATA / "save_v1.npz"), ("v3", tmp / "v3.npz"), ("sample", DATA / "cached_sample.npz")):
        with np.load(path) as f:
            arrays = {k: f[k] for k in f.files}
        meta = json.loads(bytes(arrays.pop("meta")).decode())
        out[name] = (arrays, meta)
    arrays, meta = out["v3"]
    arrays = {k: v for k, v in arrays.items() if k != "order"}
    meta = json.loads(json.dumps(meta))
    meta["version"] = 2
    meta["engine"]["version"] = 2
    out["v2"] = (arrays, meta)
    return out


@pytest.fixture(scope="module")
def saves(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("saves")
    corpus = _save_corpus(tmp)
    files = {}
    for name, (arrays, meta) in corpus.items():
        files[name] = write_save(tmp / f"{name}.npz", arrays, meta)
        assert outcome(granrs.Simulation.load, files[name]) is not None, name   # the corpus itself reads
    return tmp, corpus, files


def write_save(path: Path, arrays: dict, meta) -> Path:
    raw = meta if isinstance(meta, bytes) else json.dumps(meta).encode()
    np.savez(path, **arrays, meta=np.frombuffer(raw, dtype=np.uint8))
    return path


#: The file's arrays under this engine's names, whatever the format.
V1_NAMES = {"radius": "scene_radius", "mass": "scene_mass", "fixed": "scene_fixed",
            **{k: f"state_{k}" for k in granrs.simulation._V1_STATE_KEYS}}


def in_file(arrays: dict, name: str, v1: bool):
    return arrays.get(V1_NAMES[name] if v1 else name)


def check_loaded(sim: granrs.Simulation, arrays: dict, meta, v1: bool) -> None:
    """A loaded save file holds what the file holds, and a sound state."""
    n = sim.n_disks
    for name in ("positions", "velocities", "omega"):
        assert np.all(np.isfinite(getattr(sim, name))), name
    assert np.all(np.isfinite(sim.radius)) and np.all(sim.radius > 0)
    assert np.all(np.isfinite(sim.mass)) and np.all(sim.mass > 0)
    assert np.all(np.isfinite(sim.net_forces())) and math.isfinite(sim.time) and sim.step_count >= 0
    for name in ("radius", "mass", "fixed", "velocities", "omega"):
        a = in_file(arrays, name, v1)
        assert np.array_equal(getattr(sim, name), np.asarray(a).reshape(getattr(sim, name).shape)), name
    pos = np.asarray(in_file(arrays, "positions", v1), dtype=np.float64).reshape(n, 2)
    assert np.array_equal(sim.positions[:, 1], pos[:, 1])
    # x as in the file (or wrapped into the periodic box)
    x = sim.positions[:, 0]
    assert np.all((x == pos[:, 0]) | np.isclose(x, pos[:, 0] % sim.width, rtol=0, atol=1e-12 * max(1.0, sim.width)))
    hi, hj, hx = (np.asarray(in_file(arrays, k, v1)) for k in ("history_i", "history_j", "history_xi"))
    assert len({(int(i), int(j)) for i, j in zip(hi, hj)}) == len(hi)         # each pair once
    loads = in_file(arrays, "load_disk", v1)
    assert len(sim.external_forces().nonzero()[0]) <= 2 * len(loads)


saves_fields = st.sampled_from(sorted(set(V1_NAMES) | {"order"}))

save_edit = st.one_of(
    st.tuples(st.just("value"), saves_fields, st.integers(0, 10**6), st.sampled_from(SPECIALS + IDS)),
    st.tuples(st.just("dtype"), saves_fields,
              st.sampled_from(["float32", "float16", "int32", "int64", "uint64", "bool", "complex128", "<U4", "|S4",
                               ">f8", "V8"])),
    st.tuples(st.just("shape"), saves_fields, st.sampled_from(["drop", "add", "transpose", "ravel", "newaxis", "empty",
                                                              "scalar"])),
    st.tuples(st.just("remove"), saves_fields),
    st.tuples(st.just("twice"), st.sampled_from(["history", "order", "load"])),
    st.tuples(st.just("overlap_fixed")),
    st.tuples(st.just("meta"), st.sampled_from(["version", "format", "time", "step", "forces_stale", "metadata",
                                                "kn", "width", "mu", "density", "dt", "skin", "threads", "finder",
                                                "max_overlap", "damping_ratio", "engine_version", "gravity"]),
              st.sampled_from([None, -1, 0, 1, 2, 3, 7, 2**70, -(2**70), 1e308, math.nan, math.inf, -math.inf, "x",
                               [], {}, True, False, 0.5, -0.5, 1e-300])),
    st.tuples(st.just("meta_whole"), st.sampled_from([b"", b"\xff\xfe", b"[]", b"null", b"42", b'"granrs"',
                                                      b"{" * 50000, b'{"format": "granrs.Simulation"}'])),
)


def edit_save(arrays: dict, meta: dict, how, v1: bool):
    """The (arrays, meta) of a damaged copy, and whether it must be refused."""
    arrays = {k: np.array(v) for k, v in arrays.items()}
    meta = json.loads(json.dumps(meta))
    kind = how[0]
    must_refuse = False
    n = len(in_file(arrays, "radius", v1))
    key = lambda name: V1_NAMES.get(name, name) if v1 else name   # noqa: E731
    if kind in ("value", "dtype", "shape", "remove"):
        name = how[1]
        k = key(name)
        if k not in arrays:
            return arrays, meta, False
        a = arrays[k]
        if kind == "value":
            if a.size == 0:
                return arrays, meta, False
            flat = a.reshape(-1).copy()
            i = how[2] % flat.size
            v = how[3]
            if a.dtype.kind == "b":
                flat[i] = not flat[i]
            elif a.dtype.kind in "iu":
                if not (isinstance(v, int) and -(2**63) <= v < 2**63):
                    return arrays, meta, False
                flat[i] = v
                if v < 0 or v >= n:
                    must_refuse = True
            else:
                flat[i] = v
                if not math.isfinite(v):
                    must_refuse = True
                if name in ("radius", "mass") and not v > 0:
                    must_refuse = True
            arrays[k] = flat.reshape(a.shape)
        elif kind == "dtype":
            dt = np.dtype(how[2])
            try:
                arrays[k] = a.astype(dt) if dt.kind != "V" else np.zeros(a.shape, dtype=dt)
            except (ValueError, TypeError, OverflowError):
                return arrays, meta, False
            if a.size and dt.kind in "cUSV":
                must_refuse = True
            if a.size and a.dtype.kind == "f" and dt.kind in "iub":
                must_refuse = True
        elif kind == "shape":
            op = how[2]
            if op == "drop" and len(a):
                arrays[k] = a[:-1]
                must_refuse = a.ndim > 0 and name not in ("history_i", "history_j", "history_xi", "load_disk",
                                                          "load_force", "load_t0", "load_ramp")
                if name.startswith("history") or name.startswith("load"):
                    must_refuse = True   # lengths of one table differ
            elif op == "add" and len(a):
                arrays[k] = np.concatenate([a, a[-1:]])
                must_refuse = True
            elif op == "transpose" and a.ndim == 2 and a.size:
                arrays[k] = a.T.copy()
            elif op == "ravel" and a.ndim == 2 and a.size:
                arrays[k] = a.reshape(-1)
                must_refuse = not v1
            elif op == "newaxis" and a.size:
                arrays[k] = a[np.newaxis]
                must_refuse = not (v1 and name == "load_force")   # format 1 stores it flat, as (n, 2) in order
            elif op == "empty" and a.size:
                arrays[k] = a[:0]
                must_refuse = not (name.startswith("history") or name.startswith("load"))
                if name.startswith("history") or name.startswith("load"):
                    must_refuse = True
            elif op == "scalar" and a.size:
                arrays[k] = a.reshape(-1)[0]
                must_refuse = True
        else:
            del arrays[k]
            must_refuse = name != "order"
    elif kind == "twice":
        what = how[1]
        if what == "history":
            hi, hj, hx = key("history_i"), key("history_j"), key("history_xi")
            if len(arrays[hi]):
                for h in (hi, hj, hx):
                    arrays[h] = np.concatenate([arrays[h], arrays[h][:1]])
                must_refuse = True
        elif what == "order" and "order" in arrays and n > 1:
            o = arrays["order"].copy()
            o[1] = o[0]
            arrays["order"] = o
            must_refuse = True
        elif what == "load":
            ld = key("load_disk")
            if len(arrays[ld]):
                for h in ("load_disk", "load_t0", "load_ramp", "load_force"):
                    a = arrays[key(h)]
                    arrays[key(h)] = np.concatenate([a, a[:2] if (v1 and h == "load_force") else a[:1]])
    elif kind == "overlap_fixed":
        fixed = in_file(arrays, "fixed", v1)
        f = np.flatnonzero(fixed)
        if len(f) >= 2:
            p = arrays[key("positions")].copy()
            p[f[1]] = p[f[0]] + [0.1, 0.0]   # two floor disks overlapping (fixed pairs never touch: allowed)
            arrays[key("positions")] = p
    elif kind == "meta":
        field, v = how[1], how[2]
        eng = meta if v1 else meta["engine"]
        params = eng["scene"] if v1 else eng["params"]
        opts = eng["options"]
        if field in ("version", "format", "metadata"):
            meta[field] = v
            must_refuse = (field == "version" and v not in (1, 2, 3)) or field == "format" or (
                field == "metadata" and not isinstance(v, dict))
            if field == "version" and v in (1, 2, 3) and (v == 1) != v1:
                must_refuse = True
            if field == "version" and isinstance(v, bool):
                must_refuse = True
        elif field == "engine_version":
            if not v1:
                eng["version"] = v
                must_refuse = v not in (2, 3) or isinstance(v, bool)
        elif field in ("time", "step", "forces_stale"):
            eng[field] = v
            if field == "time":
                must_refuse = not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v))
            elif field == "step":
                must_refuse = not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**64)
            else:
                must_refuse = not isinstance(v, bool)
        elif field in ("kn", "width", "mu", "density", "damping_ratio", "gravity"):
            params[field] = v
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if field in ("kn", "width", "density"):
                ok = ok and v > 0
            if field in ("mu", "damping_ratio"):
                ok = ok and v >= 0
            must_refuse = not ok
        else:
            opts[field] = v
    else:
        meta = how[1]
        must_refuse = True
    return arrays, meta, must_refuse


def _one_save_case(saves, which, how):
    tmp, corpus, files = saves
    arrays, meta = corpus[which]
    v1 = which == "v1"
    arrays, meta, must_refuse = edit_save(arrays, meta, how, v1)
    path = write_save(tmp / f"case_{which}.npz", arrays, meta)
    sim = outcome(granrs.Simulation.load, path)
    if sim is None:
        return
    assert not must_refuse, f"read a file that must be refused: {how}"
    check_loaded(sim, arrays, meta, v1)
    again = tmp / "again.npz"
    sim.save(again)
    back = granrs.Simulation.load(again)
    for name in ("positions", "velocities", "omega", "radius", "mass", "fixed"):
        assert np.array_equal(getattr(back, name), getattr(sim, name)), name


def _one_save_bytes(saves, which, how, member: bool):
    tmp, corpus, files = saves
    src = files[which]
    raw = damage_member(members_of(src), how) if member else damage_bytes(src.read_bytes(), how)
    path = tmp / f"bytes_{which}.npz"
    path.write_bytes(raw)
    sim = outcome(granrs.Simulation.load, path)
    if sim is not None:
        arrays = read_npz(path, "granrs save file")   # (a zip may start anywhere: np.load would not see it)
        meta = json.loads(bytes(arrays.pop("meta")).decode())
        check_loaded(sim, arrays, meta, meta.get("version") == 1)


WHICH = st.sampled_from(["v1", "v2", "v3", "sample"])


def _save_fields_test(n, saves):
    @conf(n)
    @given(which=WHICH, how=save_edit)
    def run(which, how):
        _one_save_case(saves, which, how)
    return run


def _save_bytes_test(n, saves):
    @conf(n)
    @given(which=WHICH, member=st.booleans(), how=st.one_of(byte_damage, member_damage), data=st.data())
    def run(which, member, how, data):
        if member and how[0] in ("truncate", "flip", "zero", "splice"):
            how = data.draw(member_damage)
        elif not member and how[0] not in ("truncate", "flip", "zero", "splice"):
            how = data.draw(byte_damage)
        _one_save_bytes(saves, which, how, member)
    return run


def test_save_files_fields_quick(saves):
    _save_fields_test(QUICK, saves)()


def test_save_files_bytes_quick(saves):
    _save_bytes_test(QUICK, saves)()


@pytest.mark.slow
def test_save_files_fields(saves):
    _save_fields_test(SLOW, saves)()


@pytest.mark.slow
def test_save_files_bytes(saves):
    _save_bytes_test(SLOW, saves)()


def test_the_refusals_name_the_field(saves):
    tmp, corpus, files = saves
    cases = [
        (("value", "radius", 3, -1.0), "radius"),
        (("value", "force", 3, math.nan), "force[1] = ["),
        (("twice", "history"), "appears 2 times"),
        (("dtype", "positions", "<U4"), "positions: an array of <U4, expected floats"),
        (("meta", "time", math.inf), "time = inf: must be a finite number"),
        (("meta", "metadata", []), "metadata: a list, expected a JSON object"),
        (("meta_whole", b"[]"), "not a granrs.Simulation file"),
    ]
    for how, says in cases:
        arrays, meta, must = edit_save(*corpus["v3"], how, False)
        assert must, how
        path = write_save(tmp / "named.npz", arrays, meta)
        with pytest.raises(ValueError) as e:
            granrs.Simulation.load(path)
        assert str(path) in str(e.value) and says in str(e.value), (how, str(e.value))


def test_a_forged_count_is_refused_before_it_is_allocated(saves):
    # positions' header says 10^12 rows: refused from the header, no MemoryError
    tmp, corpus, files = saves
    m = members_of(files["v3"])
    raw = m["positions.npy"]
    head = raw[:10 + int.from_bytes(raw[8:10], "little")]
    forged = head.replace(b"(45, 2)", b"(1000000000000, 2)")
    assert forged != head
    forged = forged[:8] + (len(forged) - 10).to_bytes(2, "little") + forged[10:]
    path = tmp / "forged.npz"
    path.write_bytes(rezip({**m, "positions.npy": forged + raw[len(head):]}))
    with pytest.raises(ValueError, match=r"positions: its header says float64 of shape \(1000000000000, 2\)"):
        granrs.Simulation.load(path)


# ----- cached responses --------------------------------------------------------------------


@pytest.fixture(scope="module")
def responses(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("responses")
    with np.load(DATA / "cached_response.npz") as f:
        arrays = {k: f[k] for k in f.files}
    assert outcome(read_response, DATA / "cached_response.npz") is not None
    return tmp, arrays


resp_fields = st.sampled_from(["x_floor", "dfz", "x_load", "width", "d", "steps", "converged", "applied"])
resp_edit = st.one_of(
    st.tuples(st.just("value"), resp_fields, st.integers(0, 10**6), st.sampled_from(SPECIALS + [-1e3, 1e3])),
    st.tuples(st.just("dtype"), resp_fields, st.sampled_from(["float32", "int64", "bool", "complex128", "<U4", "|S3"])),
    st.tuples(st.just("shape"), resp_fields, st.sampled_from(["drop", "add", "newaxis", "empty", "pair"])),
    st.tuples(st.just("remove"), resp_fields),
)


def edit_response(arrays: dict, how):
    arrays = {k: np.array(v) for k, v in arrays.items()}
    kind, name = how[0], how[1]
    core = name in ("x_floor", "dfz", "x_load", "width", "d")
    a = arrays[name]
    must = False
    if kind == "value":
        flat = a.reshape(-1).copy()
        if flat.size == 0 or flat.dtype.kind == "b":
            return arrays, False
        v = how[3]
        if flat.dtype.kind != "f" and not (math.isfinite(v) and abs(v) < 2**62):
            return arrays, False
        flat[how[2] % flat.size] = v if flat.dtype.kind == "f" else int(v)
        arrays[name] = flat.reshape(a.shape)
        if core and flat.dtype.kind == "f":
            must = not math.isfinite(v) or (name in ("width", "d") and not v > 0) or (
                name == "x_floor" and not 0 <= v <= float(arrays["width"]))
    elif kind == "dtype":
        dt = np.dtype(how[2])
        arrays[name] = a.astype(dt)
        must = core and dt.kind in "cUSb"
    elif kind == "shape":
        op = how[2]
        if op == "drop" and a.ndim:
            arrays[name] = a[:-1]
            must = name in ("x_floor", "dfz")
        elif op == "add" and a.ndim:
            arrays[name] = np.concatenate([a, a[-1:]])
            must = name in ("x_floor", "dfz")
        elif op == "newaxis":
            arrays[name] = a[np.newaxis]
            must = name in ("x_floor", "dfz")
        elif op == "empty":
            arrays[name] = a.reshape(-1)[:0]
            must = name in ("x_load", "width", "d")
        elif op == "pair":
            arrays[name] = np.stack([a, a])
            must = core
    else:
        del arrays[name]
        must = core
    return arrays, must


def check_response(data: dict, arrays: dict):
    for k in ("x_floor", "dfz"):
        assert data[k].ndim == 1 and np.all(np.isfinite(data[k])) and np.array_equal(data[k], arrays[k])
    assert data["x_floor"].shape == data["dfz"].shape
    for k in ("x_load", "width", "d"):
        v = float(np.asarray(data[k]).reshape(()))
        assert math.isfinite(v) and v == float(np.asarray(arrays[k]).reshape(()))
    assert float(data["width"]) > 0 and float(data["d"]) > 0


def _response_test(n, responses):
    @conf(n)
    @given(how=resp_edit)
    def run(how):
        tmp, arrays = responses
        arrays, must = edit_response(arrays, how)
        path = tmp / "case.npz"
        np.savez(path, **arrays)
        data = outcome(read_response, path)
        if data is None:
            return
        assert not must, f"read a response that must be refused: {how}"
        check_response(data, arrays)
    return run


def _response_bytes_test(n, responses):
    @conf(n)
    @given(member=st.booleans(), dmg=byte_damage, mdmg=member_damage)
    def run(member, dmg, mdmg):
        tmp, arrays = responses
        src = DATA / "cached_response.npz"
        raw = damage_member(members_of(src), mdmg) if member else damage_bytes(src.read_bytes(), dmg)
        path = tmp / "bytes.npz"
        path.write_bytes(raw)
        data = outcome(read_response, path)
        if data is not None:
            check_response(data, read_npz(path, "response file"))
    return run


def test_responses_quick(responses):
    _response_test(QUICK, responses)()


def test_responses_bytes_quick(responses):
    _response_bytes_test(QUICK, responses)()


@pytest.mark.slow
def test_responses(responses):
    _response_test(SLOW, responses)()


@pytest.mark.slow
def test_responses_bytes(responses):
    _response_bytes_test(SLOW, responses)()


# ----- LAMMPS data files and dumps ---------------------------------------------------------

TOKENS = ["nan", "inf", "-inf", "NaN", "-1", "0", "-0", "1.5", "1e308", "1e400", "-1e400", "abc", "", "99999999999999999999",
          "2147483648", "1e-320", "3", "45", "46", "1 2", "#", "0x10", "1_0", "\x00", "é"]


text_edit = st.one_of(
    st.tuples(st.just("token"), st.integers(0, 10**6), st.integers(0, 20), st.sampled_from(TOKENS)),
    st.tuples(st.just("delete"), st.integers(0, 10**6)),
    st.tuples(st.just("duplicate"), st.integers(0, 10**6)),
    st.tuples(st.just("swap_id"), st.integers(0, 10**6), st.integers(0, 10**6)),
    st.tuples(st.just("count"), st.sampled_from([0, 1, -1, 44, 46, 10**18, 10**30, -(10**9)])),
    st.tuples(st.just("bytes"), byte_damage),
)


def edit_text(text: str, how, count_line: str) -> tuple[str, set]:
    """A damaged copy and what was written where: {(line number, column, token)}."""
    lines = text.split("\n")
    kind = how[0]
    done = set()
    if kind == "token":
        k = how[1] % len(lines)
        parts = lines[k].split(" ")
        c = how[2] % max(1, len(parts))
        if parts:
            parts[c] = how[3]
        lines[k] = " ".join(parts)
        done.add((k, c, how[3]))
    elif kind == "delete":
        del lines[how[1] % len(lines)]
    elif kind == "duplicate":
        k = how[1] % len(lines)
        lines.insert(k, lines[k])
    elif kind == "swap_id":
        # a data line's id made another line's id (duplicated)
        data = [k for k, line in enumerate(lines) if line[:1].isdigit() and len(line.split()) >= 7]
        if data:
            a, b = data[how[1] % len(data)], data[how[2] % len(data)]
            pa, pb = lines[a].split(" "), lines[b].split(" ")
            pa[0] = pb[0]
            lines[a] = " ".join(pa)
    elif kind == "count":
        for k, line in enumerate(lines):
            if line.endswith(count_line) or line == count_line:
                lines[k] = f"{how[1]} {count_line}".strip() if count_line else str(how[1])
                break
    out = "\n".join(lines)
    if kind == "bytes":
        return damage_bytes(out.encode(), how[1]).decode("utf-8", errors="surrogateescape"), done
    return out, done


@pytest.fixture(scope="module")
def lammps_files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lammps")
    sim = granrs.Simulation.load(DATA / "save_v1.npz")
    lammps.write_data(sim, tmp / "good.data")
    lammps.write_dump(sim, tmp / "good.dump")
    sim.run(10)
    lammps.write_dump(sim, tmp / "good.dump", append=True)
    assert outcome(lammps.read_data_simulation, tmp / "good.data") is not None
    assert outcome(lammps.read_dump, tmp / "good.dump") is not None
    return tmp, sim


def write_text(path: Path, text: str) -> Path:
    path.write_bytes(text.encode("utf-8", errors="surrogateescape"))
    return path


def data_must_refuse(text: str) -> bool:
    """A data file whose Atoms or Velocities lines hold a non-finite or impossible value."""
    lines = text.split("\n")
    section = None
    ids = {}
    for line in lines:
        raw = line.split("#")[0].strip()
        if raw[:1].isalpha():
            section = raw.split()[0]
            continue
        if section not in ("Atoms", "Velocities") or not raw:
            continue
        parts = raw.split()
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            return True
        use = vals[:6] + vals[7:10] if section == "Atoms" else vals[:3] + vals[6:7]
        if any(not math.isfinite(v) for v in use):
            return True
        if section == "Atoms":
            if len(vals) < 7 or vals[0] != int(vals[0]) or vals[0] < 1 or vals[1] != int(vals[1]) or vals[1] < 1:
                return True
            if not vals[2] > 0 or not vals[3] > 0:
                return True
            if any(v != int(v) for v in vals[7:10]):
                return True
            ids[vals[0]] = ids.get(vals[0], 0) + 1
    return any(c > 1 for c in ids.values())


def _data_test(n, lammps_files):
    @conf(n)
    @given(how=text_edit)
    def run(how):
        tmp, sim = lammps_files
        text, _ = edit_text((tmp / "good.data").read_text(), how, "atoms")
        path = write_text(tmp / "case.data", text)
        back = outcome(lammps.read_data_simulation, path)
        if back is None:
            return
        assert not data_must_refuse(path.read_text(errors="replace")), f"read a data file that must be refused: {how}"
        for name in ("positions", "velocities", "omega", "radius", "mass"):
            assert np.all(np.isfinite(getattr(back, name))), name
        assert np.all(back.radius > 0) and np.all(back.mass > 0) and math.isfinite(back.width) and back.width > 0
        assert np.all((back.positions[:, 0] >= 0) & (back.positions[:, 0] <= back.width))
    return run


def dump_must_refuse(frames_text: str) -> bool:
    lines = frames_text.split("\n")
    ids_seen = None
    for k, line in enumerate(lines):
        if line.startswith("ITEM: ATOMS"):
            ids_seen = set()
            continue
        if line.startswith("ITEM:"):
            ids_seen = None
            continue
        if ids_seen is not None and line.strip():
            try:
                vals = [float(p) for p in line.split()]
            except ValueError:
                return True
            if any(not math.isfinite(v) for v in vals):
                return True
            if vals and (vals[0] != int(vals[0]) or vals[0] < 1 or vals[0] in ids_seen):
                return True
            if vals:
                ids_seen.add(vals[0])
    return False


def _dump_test(n, lammps_files):
    @conf(n)
    @given(how=text_edit)
    def run(how):
        tmp, sim = lammps_files
        text, _ = edit_text((tmp / "good.dump").read_text(), how, "")
        path = write_text(tmp / "case.dump", text)
        frames = outcome(lammps.read_dump, path)
        if frames is None:
            return
        assert not dump_must_refuse(path.read_text(errors="replace")), f"read a dump that must be refused: {how}"
        for fr in frames:
            assert fr["timestep"] >= 0 and np.all(np.isfinite(fr["box"])) and np.all(fr["box"][:, 0] <= fr["box"][:, 1])
            n = None
            for key, col in fr.items():
                if key in ("timestep", "box"):
                    continue
                assert np.all(np.isfinite(col)), key
                n = len(col) if n is None else n
                assert len(col) == n, key
            if "id" in fr:
                assert len(np.unique(fr["id"])) == len(fr["id"]) and np.all(fr["id"] >= 1)
            if "radius" in fr:
                assert np.all(fr["radius"] > 0)
    return run


def test_lammps_data_quick(lammps_files):
    _data_test(2 * QUICK, lammps_files)()


def test_lammps_dump_quick(lammps_files):
    _dump_test(2 * QUICK, lammps_files)()


@pytest.mark.slow
def test_lammps_data(lammps_files):
    _data_test(2 * SLOW, lammps_files)()


@pytest.mark.slow
def test_lammps_dump(lammps_files):
    _dump_test(2 * SLOW, lammps_files)()


def test_a_disk_1e308_above_the_floor_is_read_not_a_panic(tmp_path):
    # The neighbour grid counted 1e308 / cell + 1 rows, an overflow to 0 rows and a
    # panic (found by the data-file fuzz above): the rows are capped instead.
    scene = granrs.Scene(width=12.0)
    scene.add_disks(np.arange(12) + 0.5, 0.0, 0.5, fixed=True)
    scene.add_disks(np.arange(12) + 0.5, 1.2, 0.45)
    scene.add_disks([3.0], [1e308], [0.45])
    sim = granrs.Simulation(scene)
    lammps.write_data(sim, tmp_path / "far.data")
    back = lammps.read_data_simulation(tmp_path / "far.data")
    assert np.array_equal(back.positions, sim.positions)
    back.run(5)
    assert np.all(np.isfinite(back.positions))


def test_a_box_1e20_wide_is_read_not_a_panic(tmp_path):
    # ... and 1e20 / cell columns overflowed its allocation (a panic, or an abort when
    # the allocation failed): the columns are capped like the rows.
    scene = granrs.Scene(width=1e20)
    scene.add_disks(np.arange(12) + 0.5, 0.0, 0.5, fixed=True)
    scene.add_disks(np.arange(12) + 0.5, 1.2, 0.45)
    sim = granrs.Simulation(scene)
    lammps.write_data(sim, tmp_path / "wide.data")
    back = lammps.read_data_simulation(tmp_path / "wide.data")
    assert back.width == 1e20 and np.array_equal(back.positions, sim.positions)
    back.run(5)
    assert np.all(np.isfinite(back.positions))


def test_the_capped_grid_finds_the_pairs_the_bvh_finds():
    # 30 disks in a box 400 cells wide: the grid's columns are capped at 4 n + 1 = 121,
    # three cells to a column; the run is the BVH finder's, bit for bit.
    rng = np.random.default_rng(7)
    scene = granrs.Scene(width=440.0, gravity=1.0, mu=0.5)
    x = rng.uniform(0, 440.0, 10)
    scene.add_disks(np.concatenate([x, x + 0.3, x - 0.4]) % 440.0, np.repeat([0.0, 0.9, 1.8], 10), 0.5,
                    fixed=np.repeat([True, False, False], 10))
    runs = []
    for finder in ("grid", "bvh"):
        sim = granrs.Simulation(scene, finder=finder)
        sim.run(400)
        runs.append(sim)
    assert len(runs[0].contacts()) > 0
    assert np.array_equal(runs[0].positions, runs[1].positions)
    assert np.array_equal(runs[0].net_forces(), runs[1].net_forces())
