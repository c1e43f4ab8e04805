"""LAMMPS interop: data files and dump files (``atom_style sphere``, 2D).

granrs' ``(x, z)`` plane is LAMMPS' ``(x, y)`` plane: ``z`` becomes ``y``, LAMMPS'
``z`` is 0 for every atom and its box is ``-0.5 .. 0.5`` (LAMMPS needs it to
straddle 0 in 2D). The angular velocity ``omega`` (counter-clockwise in the x–z
plane, as seen with x to the right and z up) is LAMMPS' ``omegaz``.

Masses: a LAMMPS data file gives each sphere a diameter and a *3D* density and
LAMMPS sets ``mass = density * 4/3 pi r^3`` even in a 2D run (``set density/disc``
is what gives disks ``pi r^2``). `write_data` therefore writes
``density = m / (4/3 pi r^3)`` so that LAMMPS reads back granrs' masses exactly
as they are; `read_data` inverts it.

Atom types: free disks are type 1 and fixed (floor) disks type 2, unless told
otherwise; `read_data` makes the ``fixed_types`` fixed. The data file's title line
carries the granrs scene parameters as JSON, so that `read_data` can rebuild the
same `granrs.Scene`; keywords override them (and are needed for a file LAMMPS or
another program wrote).

A LAMMPS input script reading such a file (parameters of the paper; the floor
frozen)::

    dimension 2
    boundary p f p
    atom_style sphere
    read_data sample.data
    group floor type 2
    fix freeze floor freeze
    fix 2d all enforce2d

Examples
--------
>>> import granrs, numpy as np, tempfile, os
>>> scene = granrs.Scene(width=10.0)
>>> _ = scene.add_disks([2.0, 5.0], [0.0, 3.0], [1.0, 0.7], fixed=[True, False])
>>> sim = granrs.Simulation(scene)
>>> path = os.path.join(tempfile.mkdtemp(), "two.data")
>>> granrs.lammps.write_data(sim, path)
>>> back = granrs.lammps.read_data(path)
>>> back.fixed.tolist(), np.allclose(back.mass, sim.mass, rtol=1e-15)
([True, False], True)
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ._scene import Scene
from ._util import atomic_write
from .simulation import Simulation

__all__ = ["write_data", "read_data", "read_data_simulation", "write_dump", "read_dump", "preload_mpi",
           "gran_hooke_history_input"]

_TITLE = "LAMMPS data file written by granrs (atom_style sphere, 2d; granrs z is LAMMPS y)"
_SCENE_KEYS = ("width", "gravity", "kn", "kt", "mu", "damping_ratio", "density", "clamp_normal", "mu_fixed")


def preload_mpi() -> str | None:
    """Makes LAMMPS from PyPI loadable in this process; returns why not, or None.

    The ``lammps`` wheel links ``libmpi.so.12`` from the ``mpich`` wheel, which it
    installs into the environment's ``lib`` folder, outside the loader's search
    path. This preloads that library (so that ``import lammps`` works here) and adds
    the folder to ``LD_LIBRARY_PATH`` (so that the ``lmp`` executable runs as a
    subprocess). Without the wheels it does nothing and returns None."""
    import ctypes
    import sys

    lib = Path(sys.prefix) / "lib"
    if not (lib / "libmpi.so.12").exists():
        return None
    os.environ["LD_LIBRARY_PATH"] = os.pathsep.join(p for p in (str(lib), os.environ.get("LD_LIBRARY_PATH", "")) if p)
    try:
        ctypes.CDLL(str(lib / "libmpi.so.12"), mode=ctypes.RTLD_GLOBAL)
    except OSError as e:
        return f"{lib / 'libmpi.so.12'} does not load: {e}"
    return None


def gran_hooke_history_input(sim: Simulation, data: str | os.PathLike, *, skin: float | None = None,
                             gamman: float = 0.0) -> str:
    """The LAMMPS commands that run `sim` from the data file `data` (written by
    `write_data`) with ``pair_style gran/hooke/history``: 2D, LJ units, periodic in
    x, the scene's k_n, k_t and mu, the floor (type 2) frozen, the free disks (type 1)
    integrated by ``nve/sphere disc``, gravity if the scene has it, the same step,
    the neighbour skin `skin` (default 0.1 <d>) checked every step.

    The normal dashpot is LAMMPS' ``gamman`` (default 0: none), a damping per unit
    of effective mass: its force ``m_eff gamman v_n`` is granrs'
    ``2 ζ sqrt(k_n m_eff) v_n`` for ``gamman = 2 ζ sqrt(k_n / m_eff)``, one value
    for the pairs of one ``m_eff`` only (all of them in a scene of equal masses
    without fixed disks; a fixed disk's contacts have ``m_eff`` the free disk's
    mass in both programs). No tangential dashpot, as in granrs. The dashpots of
    the two programs also see different velocities during a run: LAMMPS the
    half-step one, granrs the predicted end-of-step one (`granrs.Simulation`), so
    only forces of a state as given (``run 0``) match closely with damping."""
    p = sim.params
    skin = 0.1 * sim.mean_diameter if skin is None else float(skin)
    gamman = float(gamman)
    if not (math.isfinite(gamman) and gamman >= 0):
        raise ValueError(f"gamman = {gamman!r}: must be a finite damping rate >= 0 (per unit time)")
    gravity = f"fix grav free gravity {p['gravity']!r} vector 0 -1 0" if p["gravity"] != 0 else ""
    return f"""
        dimension 2
        units lj
        boundary p f p
        atom_style sphere
        atom_modify map array
        comm_modify vel yes
        newton off
        read_data {data}
        group free type 1
        group floor type 2
        pair_style gran/hooke/history {p["kn"]!r} {p["kt"]!r} {gamman!r} 0.0 {p["mu"]!r} 0
        pair_coeff * *
        neighbor {skin!r} bin
        neigh_modify delay 0 every 1 check yes
        fix freeze floor freeze
        fix integrate free nve/sphere disc
        {gravity}
        fix 2d all enforce2d
        timestep {sim.dt!r}
    """


def _arrays(obj):
    """(positions (N,2), velocities or None, omega or None, radius, mass, fixed, width, params, step)."""
    if isinstance(obj, Simulation):
        return (obj.positions, obj.velocities, obj.omega, obj.radius, obj.mass, obj.fixed,
                obj.width, obj.params, obj.step_count)
    if isinstance(obj, Scene):
        x = np.asarray(obj.x, float) % obj.width
        return (np.stack([x, np.asarray(obj.z, float)], axis=1), None, None, np.asarray(obj.radius, float),
                np.asarray(obj.mass, float), np.asarray(obj.fixed, bool), obj.width, obj.params(), 0)
    raise TypeError(f"expected a granrs.Simulation or granrs.Scene, got {type(obj).__name__}")


def _y_bounds(pos, rad, margin):
    if len(pos) == 0:
        return -1.0, 1.0
    return float(np.min(pos[:, 1] - rad) - margin), float(np.max(pos[:, 1] + rad) + margin)


def write_data(obj, path: str | os.PathLike, *, free_type: int = 1, fixed_type: int = 2,
               velocities: bool = True, margin: float | None = None) -> None:
    """Writes a LAMMPS data file (``atom_style sphere``) of a `Simulation` or `Scene`.

    Atom ids are granrs indices + 1; x is in ``[0, width)`` (the periodic box
    ``xlo xhi = 0 width``), the ``y`` box spans the disks with ``margin`` (default one
    largest diameter) to spare. ``velocities=True`` writes the ``Velocities`` section
    (vx, vy, 0, 0, 0, omega) of a `Simulation`. Numbers are written with 17
    significant digits, so that positions and radii read back exactly.
    """
    pos, vel, omega, rad, mass, fixed, width, params, _ = _arrays(obj)
    for name, t in (("free_type", free_type), ("fixed_type", fixed_type)):
        if int(t) != t or t < 1:
            raise ValueError(f"{name} = {t!r}: LAMMPS atom types are integers >= 1")
    n = len(rad)
    margin = (2.0 * float(np.max(rad)) if n else 1.0) if margin is None else float(margin)
    ylo, yhi = _y_bounds(pos, rad, margin)
    types = np.where(fixed, int(fixed_type), int(free_type))
    rho3 = mass / (4.0 / 3.0 * math.pi * rad**3)
    meta = json.dumps({k: params[k] for k in _SCENE_KEYS if k in params}, separators=(",", ":"))
    lines = [
        f"{_TITLE} {meta}",
        "",
        f"{n} atoms",
        f"{max(int(free_type), int(fixed_type))} atom types",
        "",
        f"0 {float(width)!r} xlo xhi",
        f"{ylo!r} {yhi!r} ylo yhi",
        "-0.5 0.5 zlo zhi",
        "",
        "Atoms # sphere",
        "",
    ]
    # Python floats print the shortest string that reads back to the same double.
    for k, (t, d, r3, x, y) in enumerate(zip(types.tolist(), (2 * rad).tolist(), rho3.tolist(),
                                            pos[:, 0].tolist(), pos[:, 1].tolist())):
        lines.append(f"{k + 1} {t} {d!r} {r3!r} {x!r} {y!r} 0 0 0 0")
    if velocities and vel is not None:
        lines += ["", "Velocities", ""]
        for k, (vx, vy, w) in enumerate(zip(vel[:, 0].tolist(), vel[:, 1].tolist(), omega.tolist())):
            lines.append(f"{k + 1} {vx!r} {vy!r} 0 0 0 {w!r}")
    with atomic_write(path) as fh:
        fh.write(("\n".join(lines) + "\n").encode())


def _parse_data(path: Path):
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not a text LAMMPS data file ({e})") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a folder, not a LAMMPS data file") from None
    lines = text.splitlines()
    if not lines:
        raise ValueError(f"{path}: empty file, not a LAMMPS data file")
    title = lines[0]
    header: dict[str, object] = {}
    sections: dict[str, list[str]] = {}
    k = 1
    known = ("Atoms", "Velocities", "Masses")
    while k < len(lines):
        raw = lines[k].split("#")[0].strip()
        k += 1
        if not raw:
            continue
        word = raw.split()[0]
        if word in known or raw in known:
            break
        parts = raw.split()
        try:
            if raw.endswith("xlo xhi"):
                header["x"] = (float(parts[0]), float(parts[1]))
            elif raw.endswith("ylo yhi"):
                header["y"] = (float(parts[0]), float(parts[1]))
            elif raw.endswith("zlo zhi"):
                header["z"] = (float(parts[0]), float(parts[1]))
            elif raw.endswith("xy xz yz"):
                if any(float(p) != 0.0 for p in parts[:3]):
                    raise ValueError(f"{path}: triclinic box ({raw!r}); granrs needs an orthogonal box")
            elif raw.endswith(" atoms"):
                header["atoms"] = int(parts[0])
                if header["atoms"] < 0:
                    raise ValueError("negative count")
            elif raw.endswith("atom types"):
                header["types"] = int(parts[0])
        except (ValueError, IndexError) as e:
            if "triclinic" in str(e):
                raise
            raise ValueError(f"{path}: bad header line {raw!r}") from None
    k -= 1
    current = None
    while k < len(lines):
        full = lines[k]
        raw = full.split("#")[0].strip()
        k += 1
        if not raw:
            continue
        if raw[0].isalpha():
            current = raw.split()[0]
            if current in sections:
                raise ValueError(f"{path}: section {current!r} appears twice")
            sections[current] = []
            if current == "Atoms" and "#" in full and full.split("#", 1)[1].strip() not in ("sphere", ""):
                raise ValueError(f"{path}: Atoms section of style {full.split('#', 1)[1].strip()!r}; "
                                 "granrs reads atom_style sphere")
            continue
        if current is None:
            raise ValueError(f"{path}: data line {raw!r} outside any section")
        sections[current].append(raw)
    return title, header, sections


def _table(path, name, rows, ncols_min, columns):
    """The section's numbers, one row per line; ``ValueError`` naming the file, the
    section, the line and the column unless every line has at least ``ncols_min``
    numbers, all finite (``columns`` names them)."""
    arr = []
    for r in rows:
        try:
            arr.append([float(v) for v in r.split()])
        except ValueError:
            raise ValueError(f"{path}: {name} line {r!r}: a value that is not a number") from None
        if len(arr[-1]) < ncols_min:
            raise ValueError(f"{path}: {name} line {r!r}: {len(arr[-1])} values, the section needs at least "
                             f"{ncols_min} per line ({' '.join(columns[:ncols_min])})")
        bad = [c for c, v in enumerate(arr[-1]) if not math.isfinite(v)]
        if bad:
            col = columns[bad[0]] if bad[0] < len(columns) else f"column {bad[0] + 1}"
            raise ValueError(f"{path}: {name} line {r!r}: {col} = {arr[-1][bad[0]]}, must be finite")
    width = min(len(r) for r in arr) if arr else ncols_min
    return np.array([r[:width] for r in arr], dtype=np.float64).reshape(-1, width)


def _integers(path, name: str, column: str, values: np.ndarray, least: int) -> np.ndarray:
    """``values`` as int64, or ``ValueError`` unless each is an integer >= ``least``."""
    bad = ~((values == np.round(values)) & (values >= least) & (values < 2.0**62))
    if np.any(bad):
        raise ValueError(f"{path}: {name} section: {column} = {values[np.argmax(bad)]!r}, must be an integer "
                         f">= {least}")
    return values.astype(np.int64)


_ATOM_COLUMNS = ("atom-ID", "atom-type", "diameter", "density", "x", "y", "z", "ix", "iy", "iz")
_VELOCITY_COLUMNS = ("atom-ID", "vx", "vy", "vz", "omegax", "omegay", "omegaz")


def _read(path, fixed_types, scene_kw):
    path = Path(path)
    title, header, sections = _parse_data(path)
    for key, what in (("atoms", "the 'N atoms' line"), ("x", "the 'xlo xhi' line")):
        if key not in header:
            raise ValueError(f"{path}: header lacks {what}; not a complete LAMMPS data file")
    n = int(header["atoms"])
    if "Atoms" not in sections:
        raise ValueError(f"{path}: no Atoms section")
    atoms = _table(path, "Atoms", sections["Atoms"], 7, _ATOM_COLUMNS)
    if len(atoms) != n:
        raise ValueError(f"{path}: header says {n} atoms, the Atoms section has {len(atoms)} (truncated?)")
    order = np.argsort(atoms[:, 0], kind="stable")
    atoms = atoms[order]
    ids = _integers(path, "Atoms", "atom-ID", atoms[:, 0], 1)
    if len(np.unique(ids)) != n:
        dup = ids[np.flatnonzero(np.diff(ids) == 0)[0]]
        raise ValueError(f"{path}: Atoms section: atom-ID {dup} appears twice (each atom once)")
    types = _integers(path, "Atoms", "atom-type", atoms[:, 1], 1)
    diam, rho3 = atoms[:, 2], atoms[:, 3]
    if np.any(diam <= 0):
        raise ValueError(f"{path}: atom {ids[np.argmax(diam <= 0)]} has diameter <= 0 (a point particle)")
    if np.any(rho3 <= 0):
        raise ValueError(f"{path}: atom {ids[np.argmax(rho3 <= 0)]} has density {rho3[np.argmax(rho3 <= 0)]!r}, "
                         f"must be > 0")
    rad = 0.5 * diam
    with np.errstate(over="ignore"):      # an overflow to inf is refused by the scene, naming the disk
        mass = rho3 * (4.0 / 3.0 * math.pi * rad**3)
    xlo, xhi = header["x"]
    if not (math.isfinite(xlo) and math.isfinite(xhi) and xhi > xlo):
        raise ValueError(f"{path}: xlo xhi = {xlo!r} {xhi!r}: must be finite with xlo < xhi (the periodic width)")
    x = atoms[:, 4] - xlo
    if atoms.shape[1] >= 10:
        image = _integers(path, "Atoms", "ix", atoms[:, 7], -(2**40))
        for c, name in ((8, "iy"), (9, "iz")):   # not used (y is bounded, z flat), but integers all the same
            _integers(path, "Atoms", name, atoms[:, c], -(2**40))
        x = x + image * (xhi - xlo)      # image flags
    y = atoms[:, 5]
    meta = {}
    brace = title.find("{")
    if title.startswith("LAMMPS data file written by granrs") and brace >= 0:
        try:
            meta = json.loads(title[brace:])
        except (json.JSONDecodeError, RecursionError):
            raise ValueError(f"{path}: unreadable granrs parameters in the title line") from None
        if not isinstance(meta, dict):
            raise ValueError(f"{path}: the granrs parameters in the title line are not a JSON object")
    params = {**meta, **scene_kw, "width": xhi - xlo}
    fixed = np.isin(types, np.asarray(list(fixed_types), dtype=np.int64))
    vel = omega = None
    if "Velocities" in sections:
        v = _table(path, "Velocities", sections["Velocities"], 7, _VELOCITY_COLUMNS)
        if len(v) != n:
            raise ValueError(f"{path}: {len(v)} velocity lines for {n} atoms")
        v = v[np.argsort(v[:, 0], kind="stable")]
        if not np.array_equal(v[:, 0], ids.astype(np.float64)):
            raise ValueError(f"{path}: Velocities atom ids do not match the Atoms ids")
        vel, omega = v[:, 1:3].copy(), v[:, 6].copy()
        vel[fixed] = 0.0
        omega[fixed] = 0.0
    try:
        scene = Scene(**{k: params[k] for k in _SCENE_KEYS if k in params})
        scene.add_disks(np.mod(x, xhi - xlo), y, rad, mass=mass, fixed=fixed)
    except (TypeError, ValueError, OverflowError) as e:
        raise ValueError(f"{path}: {' '.join(str(e).split())}") from None
    return scene, vel, omega


def read_data(path: str | os.PathLike, *, fixed_types=(2,), **scene_kw) -> Scene:
    """Reads a LAMMPS data file (``atom_style sphere``, 2D, orthogonal box periodic in x)
    into a `granrs.Scene`, in atom-id order. Masses are ``density * 4/3 pi r^3``
    (LAMMPS' rule). Atoms of ``fixed_types`` become fixed. Scene parameters come
    from the granrs title line if present, then from ``scene_kw`` (``gravity``, ``kn``,
    ``kt``, ``mu``, ``damping_ratio``, ``density``, ``clamp_normal``). A truncated or
    malformed file raises ``ValueError`` naming what is wrong."""
    return _read(path, fixed_types, scene_kw)[0]


def read_data_simulation(path: str | os.PathLike, *, fixed_types=(2,), dt: float | None = None,
                         **scene_kw) -> Simulation:
    """Like `read_data`, but returns a `granrs.Simulation` with the file's velocities and
    angular velocities (if it has a ``Velocities`` section). Contact history is not part
    of a LAMMPS data file: it starts at zero (use `Simulation.save` to continue exactly)."""
    scene, vel, omega = _read(path, fixed_types, scene_kw)
    try:
        sim = Simulation(scene, dt=dt)
        if vel is not None:
            sim.set_velocities(vel)
            sim.set_omega(omega)
    except ValueError as e:
        raise ValueError(f"{path}: {' '.join(str(e).split())}") from None
    return sim


def write_dump(sim: Simulation, path: str | os.PathLike, *, append: bool = False, free_type: int = 1,
               fixed_type: int = 2) -> None:
    """Writes (or appends, ``append=True``) one frame of a LAMMPS text dump (``dump custom``
    columns ``id type x y z vx vy vz omegaz radius mass fx fy fz``), which OVITO reads as a
    trajectory with radii, velocities, angular velocities and net forces. The timestep is
    ``sim.step_count``; the box is ``pp ff pp`` (x periodic)."""
    pos, vel, omega, rad, mass, fixed, width, _, step = _arrays(sim)
    f = sim.net_forces() if isinstance(sim, Simulation) else np.zeros_like(pos)
    if vel is None:
        vel, omega = np.zeros_like(pos), np.zeros(len(rad))
    n = len(rad)
    ylo, yhi = _y_bounds(pos, rad, 2.0 * float(np.max(rad)) if n else 1.0)
    types = np.where(fixed, int(fixed_type), int(free_type))
    out = [
        "ITEM: TIMESTEP", str(int(step)),
        "ITEM: NUMBER OF ATOMS", str(n),
        "ITEM: BOX BOUNDS pp ff pp",
        f"0 {float(width)!r}", f"{ylo!r} {yhi!r}", "-0.5 0.5",
        "ITEM: ATOMS id type x y z vx vy vz omegaz radius mass fx fy fz",
    ]
    cols = zip(types.tolist(), pos[:, 0].tolist(), pos[:, 1].tolist(), vel[:, 0].tolist(), vel[:, 1].tolist(),
               omega.tolist(), rad.tolist(), mass.tolist(), f[:, 0].tolist(), f[:, 1].tolist())
    for k, (t, x, y, vx, vy, w, r, m, fx, fy) in enumerate(cols):
        out.append(f"{k + 1} {t} {x!r} {y!r} 0 {vx!r} {vy!r} 0 {w!r} {r!r} {m!r} {fx!r} {fy!r} 0")
    with open(path, "a" if append else "w") as fh:
        fh.write("\n".join(out) + "\n")


def read_dump(path: str | os.PathLike) -> list[dict]:
    """Reads a LAMMPS text dump into a list of frames, each a dict with ``timestep``,
    ``box`` ((3, 2) array) and one NumPy array per column (by its dump name), rows in
    atom-id order. A truncated or malformed frame raises ``ValueError`` naming the
    file and the line: every value must be a finite number, ``id`` and ``type``
    integers >= 1 (each ``id`` once in a frame), ``radius`` and ``mass`` > 0, the
    timestep an integer >= 0 and each box ``lo <= hi``, and the column names distinct."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not a text LAMMPS dump ({e})") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a folder, not a LAMMPS dump") from None
    frames, k = [], 0
    while k < len(lines):
        if not lines[k].strip():
            k += 1
            continue
        try:
            if lines[k] != "ITEM: TIMESTEP":
                raise ValueError(f"expected 'ITEM: TIMESTEP', got {lines[k]!r}")
            step = int(lines[k + 1])
            if step < 0:
                raise ValueError(f"timestep {step}: must be an integer >= 0")
            if lines[k + 2] != "ITEM: NUMBER OF ATOMS":
                raise ValueError("expected 'ITEM: NUMBER OF ATOMS'")
            n = int(lines[k + 3])
            if n < 0:
                raise ValueError(f"number of atoms {n}: must be an integer >= 0")
            if not lines[k + 4].startswith("ITEM: BOX BOUNDS"):
                raise ValueError("expected 'ITEM: BOX BOUNDS'")
            box = np.array([list(map(float, lines[k + 5 + a].split()[:2])) for a in range(3)], dtype=np.float64)
            if box.shape != (3, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 0] > box[:, 1]):
                raise ValueError(f"box bounds {box.tolist()}: three lines 'lo hi', finite, lo <= hi")
            if not lines[k + 8].startswith("ITEM: ATOMS"):
                raise ValueError("expected 'ITEM: ATOMS'")
            cols = lines[k + 8].split()[2:]
            if len(set(cols)) != len(cols) or not cols:
                raise ValueError(f"columns {cols}: expected distinct names")
            rows = lines[k + 9:k + 9 + n]
            if len(rows) < n:
                raise ValueError(f"frame at timestep {step} has {len(rows)} of {n} atom lines (truncated)")
            values = [r.split() for r in rows]
            for r, v in zip(rows, values):
                if len(v) != len(cols):
                    raise ValueError(f"frame at timestep {step}: line {r!r} has {len(v)} values for {len(cols)} "
                                     f"columns")
            data = np.array(values, dtype=np.float64).reshape(n, len(cols))
            bad = ~np.isfinite(data)
            if np.any(bad):
                i, c = np.argwhere(bad)[0]
                raise ValueError(f"frame at timestep {step}: {cols[c]} = {data[i, c]} on line {rows[i]!r}, "
                                 f"must be finite")
            for c, name in enumerate(cols):
                col = data[:, c]
                if name in ("id", "type"):
                    wrong = ~((col == np.round(col)) & (col >= 1) & (col < 2.0**62))
                    if np.any(wrong):
                        raise ValueError(f"frame at timestep {step}: {name} = {col[np.argmax(wrong)]!r}, must be "
                                         f"an integer >= 1")
                if name in ("radius", "mass", "diameter") and np.any(col <= 0):
                    raise ValueError(f"frame at timestep {step}: {name} = {col[np.argmax(col <= 0)]!r}, must be > 0")
            if "id" in cols:
                ids = np.sort(data[:, cols.index("id")])
                if np.any(np.diff(ids) == 0):
                    raise ValueError(f"frame at timestep {step}: atom id {int(ids[np.argmax(np.diff(ids) == 0)])} "
                                     f"appears twice (each atom once)")
        except (IndexError, ValueError, OverflowError) as e:
            msg = " ".join(str(e).split())
            raise ValueError(f"{path}: bad LAMMPS dump near line {k + 1}: {msg}") from None
        if "id" in cols:
            data = data[np.argsort(data[:, cols.index("id")], kind="stable")]
        frame = {"timestep": step, "box": box}
        for c, name in enumerate(cols):
            frame[name] = data[:, c].astype(np.int64) if name in ("id", "type") else data[:, c]
        frames.append(frame)
        k += 9 + n
    if not frames:
        raise ValueError(f"{path}: no frame in this LAMMPS dump")
    return frames
