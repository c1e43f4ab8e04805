"""Pictures of packings: force chains, coarse-grained stress maps, floor profiles.

This module owns the pictures of single states and responses (the ensemble's
figures are in `granrs.figures`). Each function draws into a matplotlib ``Axes``
(a new figure when ``ax`` is None, built with the object-oriented API on an Agg
canvas, so nothing is displayed and pyplot's state is left alone) and returns a
small record of what it drew: the artists and the numbers behind them, so that a
script (or a test) can read back exactly what is on the page.

Conventions
-----------
- Lengths are drawn in units of ``<d>`` (`Simulation.mean_diameter`), ``x``
  across and ``z`` up, with equal aspect.
- Stress is compressive positive. A *state* is drawn in ``<m> g / <d>`` (``<m>``:
  the mean mass of the free disks; scene units when gravity is 0); a *response*
  (a loaded state minus its unloaded sample) in ``F0 / l``, ``F0`` the magnitude of
  the total applied force and ``l`` the box width, the paper's unit.
- A response's field is the field of the loaded state minus that of the unloaded
  one, each coarse-grained from its own contacts; for the floor profile, the
  floor forces' difference (`LoadResponse.dfz`).

Examples
--------
>>> import numpy as np, granrs
>>> from granrs import plot
>>> scene = granrs.Scene(width=4.0, gravity=1.0)
>>> _ = scene.add_disks([1.0, 3.0], [0.0, 0.0], 1.0, fixed=True)
>>> _ = scene.add_disks([2.0], [1.40], 0.75)
>>> chains = plot.force_chains(granrs.Simulation(scene))
>>> len(chains.segments), bool(np.allclose(chains.linewidths, chains.linewidths[0]))   # two equal contacts
(2, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ForceChains", "StressMap", "FloorProfile", "COMPONENTS", "force_chains", "stress_map",
           "floor_profile", "show"]

#: The fields `stress_map` can draw: tensor components, the pressure
#: ``p = (sigma_xx + sigma_zz) / 2`` and the largest shear stress
#: ``tau = sqrt(((sigma_xx - sigma_zz) / 2)^2 + sigma_xz^2)``.
COMPONENTS = ("zz", "xx", "xz", "pressure", "shear")

_LABEL = {"zz": r"\sigma_{zz}", "xx": r"\sigma_{xx}", "xz": r"\sigma_{xz}", "pressure": "p", "shear": r"\tau"}
_XL, _ZL = r"$x\ /\ \langle d\rangle$", r"$z\ /\ \langle d\rangle$"


# --- inputs ---------------------------------------------------------------------------------

def _is_response(obj) -> bool:
    return hasattr(obj, "fz_loaded") and hasattr(obj, "sim")


def _sim_of(obj):
    """The state a picture shows: a Simulation, or a LoadResponse's loaded copy."""
    sim = obj.sim if _is_response(obj) else obj
    if not (hasattr(sim, "contact_arrays") and hasattr(sim, "positions")):
        raise ValueError(f"expected a granrs.Simulation or a granrs.LoadResponse, got {type(obj).__name__}")
    return sim


def _axes(ax, figsize):
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=150, layout="constrained")
    return fig.add_subplot()


def _figsize(sim, height: float = 2.6) -> tuple[float, float]:
    """A figure as wide as the box is long (aspect kept), between 5 and 16 inches."""
    pos, r = np.asarray(sim.positions), np.asarray(sim.radius)
    top = float(np.max(pos[:, 1] + r)) if len(r) else 1.0
    bottom = float(np.min(pos[:, 1] - r)) if len(r) else 0.0
    aspect = sim.width / max(top - bottom, 1e-12)
    w = min(16.0, max(5.0, height * aspect * 0.8))
    return w, max(1.6, min(height, w / aspect + 1.2))


def _unit_force(sim) -> float:
    """``<m> g`` of the free disks (1 without gravity): the state's force unit."""
    free = ~np.asarray(sim.fixed, dtype=bool)
    g = abs(float(sim.gravity))
    if g == 0 or not free.any():
        return 1.0
    return float(np.mean(np.asarray(sim.mass)[free])) * g


def _response_unit(obj, sim) -> float:
    """``F0 / l`` of a response: the magnitude of the total applied force over the width."""
    f = np.asarray(obj.force, dtype=float)
    F0 = float(np.hypot(*f.sum(axis=0))) if f.size else 0.0
    if not F0 > 0:
        raise ValueError("the response carries no applied force (|sum of the loads| = 0): no F0 / l unit")
    return F0 / sim.width


def _wrap(x, width):
    return np.mod(x, width)


def _min_image(d, width):
    return d - width * np.round(d / width)


# --- force chains ---------------------------------------------------------------------------

@dataclass
class ForceChains:
    """What `force_chains` drew.

    ``segments`` (S, 2, 2): one segment per contact from centre ``i`` to the image
    of centre ``j`` nearest to it, in ``<d>`` (contacts across the periodic seam are
    drawn a second time, shifted by the width, so that both ends show; ``pairs``
    and ``forces`` list them twice too). ``forces`` (S,): the contact force
    magnitudes ``|f_ij|``; ``linewidths`` (S,) = ``max_linewidth * |f| / max |f|`` in
    points. ``rattlers``, ``loaded``: boolean masks over the disks.
    """

    ax: Any
    disks: Any
    chains: Any
    loads: Any
    segments: np.ndarray
    pairs: np.ndarray
    forces: np.ndarray
    linewidths: np.ndarray
    rattlers: np.ndarray
    loaded: np.ndarray


def _disk_collection(ax, xy, diam, faces, edges, lw):
    """Disks in data units, periodic images of those crossing an edge included."""
    from matplotlib.collections import EllipseCollection

    col = EllipseCollection(diam, diam, np.zeros_like(diam), units="xy", offsets=xy,
                            offset_transform=ax.transData, facecolors=faces, edgecolors=edges,
                            linewidths=lw)
    ax.add_collection(col)
    return col


def force_chains(
    state, ax=None, *, max_linewidth: float = 3.0, min_fraction: float = 0.0, disks: bool = True,
    color: str = "#1a1a1a", title: str | None = None,
) -> ForceChains:
    """Draws a packing and its force chains: a segment between the centres of each
    contacting pair, of line width proportional to the contact force ``|f_ij|``
    (``max_linewidth`` points for the largest).

    ``state``: a `granrs.Simulation` or a `granrs.LoadResponse` (its loaded state).
    Floor (fixed) disks are drawn dark grey, rattlers (free disks with fewer than two
    contacts once the other rattlers are removed, `granrs.protocol.rattlers`) with a red dashed outline,
    loaded disks (a nonzero external force) in red with an arrow along the load.
    ``min_fraction``: leave out contacts below this fraction of the largest force
    (0 draws every contact). ``disks=False`` draws the chains only.
    """
    from matplotlib.collections import LineCollection

    from .protocol import rattlers as _rattlers

    sim = _sim_of(state)
    if not (max_linewidth > 0 and math.isfinite(max_linewidth)):
        raise ValueError(f"max_linewidth = {max_linewidth!r}: expected a finite line width > 0 (points)")
    if not 0 <= min_fraction < 1:
        raise ValueError(f"min_fraction = {min_fraction!r}: expected a fraction in [0, 1)")
    ax = _axes(ax, _figsize(sim))
    d = sim.mean_diameter
    width = sim.width
    pos = np.asarray(sim.positions, dtype=float).copy()
    pos[:, 0] = _wrap(pos[:, 0], width)
    rad = np.asarray(sim.radius, dtype=float)
    fixed = np.asarray(sim.fixed, dtype=bool)
    c = sim.contact_arrays()
    i, j = np.asarray(c["i"], dtype=np.int64), np.asarray(c["j"], dtype=np.int64)
    f = np.hypot(np.asarray(c["fx"]), np.asarray(c["fz"]))
    ext = np.asarray(sim.external_forces(), dtype=float)
    loaded = np.any(ext != 0, axis=1)
    ratt = _rattlers(sim, c)

    fmax = float(f.max()) if len(f) else 0.0
    keep = f > min_fraction * fmax if fmax > 0 else np.zeros(len(f), dtype=bool)
    i, j, f = i[keep], j[keep], f[keep]
    a = pos[i]
    rij = a - pos[j]
    rij[:, 0] = _min_image(rij[:, 0], width)
    b = a - rij
    seg0 = np.stack([a, b], axis=1)
    pairs0 = np.column_stack([i, j])
    seg, pairs, forces = [seg0], [pairs0], [f]
    # a contact across the seam: draw its image on the other side too
    for shift in (-width, width):
        cross = (b[:, 0] < 0) if shift > 0 else (b[:, 0] > width)
        if cross.any():
            extra = seg0[cross].copy()
            extra[:, :, 0] += shift
            seg.append(extra)
            pairs.append(pairs0[cross])
            forces.append(f[cross])
    seg, pairs, f = np.concatenate(seg), np.concatenate(pairs), np.concatenate(forces)
    lw = max_linewidth * f / fmax if fmax > 0 else np.zeros(0)
    seg_d = seg / d

    disk_col = None
    if disks:
        faces = np.where(fixed[:, None], np.array([0.35, 0.35, 0.35, 1.0]), np.array([0.86, 0.88, 0.92, 1.0]))
        faces[ratt] = (1.0, 1.0, 1.0, 1.0)
        faces[loaded] = (0.85, 0.15, 0.12, 1.0)
        edges = np.where(fixed[:, None], np.array([0.2, 0.2, 0.2, 1.0]), np.array([0.6, 0.62, 0.68, 1.0]))
        edges[ratt] = (0.85, 0.15, 0.12, 1.0)
        xy, diam, fc, ec = [pos / d], [2 * rad / d], [faces], [edges]
        for shift in (-width, width):
            m = (pos[:, 0] + shift - rad < width) & (pos[:, 0] + shift + rad > 0)
            if m.any():
                xy.append((pos[m] + [shift, 0.0]) / d)
                diam.append(2 * rad[m] / d)
                fc.append(faces[m])
                ec.append(edges[m])
        disk_col = _disk_collection(ax, np.concatenate(xy), np.concatenate(diam), np.concatenate(fc),
                                    np.concatenate(ec), 0.3)
        # rattlers get a dashed outline drawn on top, so they stand out from the grains
        if ratt.any():
            from matplotlib.collections import EllipseCollection

            rc = EllipseCollection(2 * rad[ratt] / d, 2 * rad[ratt] / d, np.zeros(ratt.sum()), units="xy",
                                   offsets=pos[ratt] / d, offset_transform=ax.transData, facecolors="none",
                                   edgecolors=[(0.85, 0.15, 0.12, 1.0)], linewidths=0.8, linestyles="--")
            ax.add_collection(rc)

    chains = LineCollection(seg_d, linewidths=lw, colors=color, capstyle="round", zorder=3)
    ax.add_collection(chains)

    loads = None
    if loaded.any():
        e = ext[loaded]
        mag = np.hypot(e[:, 0], e[:, 1])
        u = e / mag[:, None]
        length = 3.0  # <d>
        tip = pos[loaded] / d + u * (rad[loaded, None] / d)
        loads = ax.quiver(tip[:, 0] - u[:, 0] * length, tip[:, 1] - u[:, 1] * length, u[:, 0] * length,
                          u[:, 1] * length, angles="xy", scale_units="xy", scale=1.0, color=(0.85, 0.15, 0.12),
                          width=0.004, zorder=4)

    top = float(np.max(pos[:, 1] + rad)) if len(rad) else 1.0
    bottom = float(np.min(pos[:, 1] - rad)) if len(rad) else 0.0
    pad = 0.3 * d
    if loaded.any():
        top += 3.2 * d
    ax.set_xlim(0, width / d)
    ax.set_ylim((bottom - pad) / d, (top + pad) / d)
    ax.set_aspect("equal")
    ax.set_xlabel(_XL)
    ax.set_ylabel(_ZL)
    if title is None:
        unit = r"$\langle m\rangle g$" if sim.gravity else "force units"
        title = (f"{int((~fixed).sum())} grains on {int(fixed.sum())} floor disks, {len(i)} contacts; "
                 f"line width $\\propto |f|$, largest {fmax / _unit_force(sim):.3g} {unit}")
    if title:
        ax.set_title(title, fontsize=9)
    return ForceChains(ax=ax, disks=disk_col, chains=chains, loads=loads, segments=seg_d, pairs=pairs,
                       forces=f, linewidths=lw, rattlers=ratt, loaded=loaded)


# --- stress maps -----------------------------------------------------------------------------

@dataclass
class StressMap:
    """What `stress_map` drew: ``field`` (nz, nx), the colour values of ``mesh``, in
    units of ``unit`` (``field = stress / unit``), at the grid ``x``, ``z`` (scene
    units; the axes show ``x / <d>``, ``z / <d>``)."""

    ax: Any
    mesh: Any
    colorbar: Any
    x: np.ndarray
    z: np.ndarray
    field: np.ndarray
    unit: float
    component: str
    w: float


def _component(s: np.ndarray, component: str) -> np.ndarray:
    sxx, szz, sxz = s[..., 0, 0], s[..., 1, 1], s[..., 0, 1]
    if component == "zz":
        return szz
    if component == "xx":
        return sxx
    if component == "xz":
        return sxz
    if component == "pressure":
        return 0.5 * (sxx + szz)
    return np.sqrt((0.5 * (sxx - szz)) ** 2 + sxz**2)


def _grid(sim, w, spacing, x, z):
    d = sim.mean_diameter
    if spacing is None:
        spacing = float(np.clip(w / 4, d / 8, d / 2))
    if not (spacing > 0 and math.isfinite(spacing)):
        raise ValueError(f"spacing = {spacing!r}: expected a finite length > 0")
    if x is None:
        nx = max(2, int(math.ceil(sim.width / spacing)))
        x = (np.arange(nx) + 0.5) * (sim.width / nx)
    if z is None:
        pos, rad, free = np.asarray(sim.positions), np.asarray(sim.radius), ~np.asarray(sim.fixed, dtype=bool)
        fixed = ~free
        lo = float(np.min(pos[fixed, 1])) if fixed.any() else float(np.min(pos[:, 1] - rad))
        hi = float(np.max(pos[free, 1] + rad[free])) if free.any() else lo + d
        nz = max(2, int(math.ceil((hi - lo) / spacing)))
        z = lo + (np.arange(nz) + 0.5) * ((hi - lo) / nz)
    return np.asarray(x, dtype=float), np.asarray(z, dtype=float)


def stress_map(
    state, w: float, component: str = "zz", ax=None, *, reference=None, kernel: str = "gaussian",
    spacing: float | None = None, x=None, z=None, cmap: str | None = None, vmin: float | None = None,
    vmax: float | None = None, colorbar: bool = True, cax=None, title: str | None = None, **cg_kw,
) -> StressMap:
    """Draws a coarse-grained stress field (Eq. 1, `granrs.stress_grid`) at width ``w``
    (scene units, the paper's Gaussian width) over the pile.

    ``component``: one of `COMPONENTS` (``"zz"``, ``"xx"``, ``"xz"``, ``"pressure"``,
    ``"shear"``). ``state``: a `granrs.Simulation` (its own field, in ``<m>g/<d>``) or
    a loaded state with ``reference`` = the unloaded sample, or a
    `granrs.LoadResponse` with ``reference`` = the sample it was loaded from: then
    the response's field, loaded minus unloaded, in ``F0/l``. The grid is cell
    centres ``spacing`` apart (default ``w/4`` clipped to ``[<d>/8, <d>/2]``) over the
    width and from the floor centres to the top of the pile, or the given ``x``,
    ``z``. Colours: a sequential map for a state's normal stresses, a diverging one
    centred on 0 for a response and for ``xz``. ``colorbar=False`` draws none; ``cax``
    puts it into that Axes. ``cg_kw`` go to `granrs.stress`.
    """
    from .cg import stress_grid

    if component not in COMPONENTS:
        raise ValueError(f"component = {component!r}: expected one of {', '.join(map(repr, COMPONENTS))}")
    w = float(w)
    if not (w > 0 and math.isfinite(w)):
        raise ValueError(f"w = {w!r}: the coarse-graining width must be a finite number > 0")
    sim = _sim_of(state)
    if _is_response(state) and reference is None:
        raise ValueError("a LoadResponse holds the loaded state only: pass reference=<the unloaded sample> "
                         "to draw its response")
    if reference is not None:
        reference = _sim_of(reference)
        if reference.n_disks != sim.n_disks or reference.width != sim.width:
            raise ValueError(f"reference: {reference.n_disks} disks in width {reference.width}, but the state has "
                             f"{sim.n_disks} in width {sim.width}: not the same sample")
    xs, zs = _grid(sim, w, spacing, x, z)
    s = stress_grid(sim, xs, zs, w, kernel, **cg_kw)
    response = reference is not None
    if response:
        s = s - stress_grid(reference, xs, zs, w, kernel, **cg_kw)
        if _is_response(state):
            unit = _response_unit(state, sim)
        else:
            ext = np.asarray(sim.external_forces()) - np.asarray(reference.external_forces())
            F0 = float(np.hypot(*ext.sum(axis=0)))
            unit = F0 / sim.width if F0 > 0 else 1.0
        unit_label = r"F_0/l"
    else:
        unit = _unit_force(sim) / sim.mean_diameter
        unit_label = r"\langle m\rangle g/\langle d\rangle" if sim.gravity else r"\mathrm{force/length}"
    field = _component(s, component) / unit

    ax = _axes(ax, _figsize(sim))
    d = sim.mean_diameter
    diverging = response or component == "xz"
    if diverging:
        lim = float(np.max(np.abs(field))) if field.size else 1.0
        vmin = -lim if vmin is None else vmin
        vmax = lim if vmax is None else vmax
        cmap = cmap or "RdBu_r"
    else:
        cmap = cmap or "magma"
    mesh = ax.pcolormesh(xs / d, zs / d, field, shading="nearest", cmap=cmap, vmin=vmin, vmax=vmax,
                         rasterized=True)
    ax.set_aspect("equal")
    ax.set_xlim(0, sim.width / d)
    ax.set_ylim(zs[0] / d - 0.5 * (zs[1] - zs[0]) / d, zs[-1] / d + 0.5 * (zs[1] - zs[0]) / d)
    ax.set_xlabel(_XL)
    ax.set_ylabel(_ZL)
    sym = _LABEL[component]
    label = (r"$\Delta " if response else "$") + sym + r"\ /\ (" + unit_label + ")$"
    cb = None
    if colorbar:
        cb = (ax.figure.colorbar(mesh, ax=ax, shrink=0.9, pad=0.01, aspect=12) if cax is None
              else ax.figure.colorbar(mesh, cax=cax))
        cb.set_label(label)
    if title is None:
        what = "response" if response else "state"
        title = f"{what}: coarse-grained ${sym}$ at $w = {w / d:.3g}\\,\\langle d\\rangle$ ({kernel})"
    if title:
        ax.set_title(title, fontsize=9)
    return StressMap(ax=ax, mesh=mesh, colorbar=cb, x=xs, z=zs, field=field, unit=unit, component=component, w=w)


# --- floor profiles --------------------------------------------------------------------------

@dataclass
class FloorProfile:
    """What `floor_profile` drew: one line per width, ``x`` (P,) the abscissa in ``<d>``
    (from the load for a point-load response), ``sigma`` (len(w), P) the ordinates in
    units of ``unit`` (``sigma = floor stress / unit``), ``w`` the widths (scene units)."""

    ax: Any
    lines: list
    x: np.ndarray
    sigma: np.ndarray
    w: np.ndarray
    unit: float


def floor_profile(
    state, w, ax=None, *, reference=None, x=None, kernel: str = "gaussian", centered: bool | None = None,
    title: str | None = None, **cg_kw,
) -> FloorProfile:
    """Draws the floor stress ``sigma_zz(x)`` (`granrs.floor_stress_from_forces`) at one or
    several widths ``w`` (scene units).

    ``state``: a `granrs.LoadResponse` (its floor response, ``dfz``, in ``F0/l``), a
    `granrs.Simulation` (the floor stress of that state in ``<m>g/<d>``) or a loaded
    state with ``reference`` = its unloaded sample (their difference, in ``F0/l``).
    ``x``: positions (scene units, default 2,000 across the width). ``centered``
    (default: True for a point load) measures ``x`` from the load, wrapped into
    ``[-l/2, l/2)``.
    """
    from .cg import floor_forces, floor_stress_from_forces

    sim = _sim_of(state)
    ws = np.atleast_1d(np.asarray(w, dtype=float))
    if ws.ndim != 1 or not np.all(np.isfinite(ws) & (ws > 0)):
        raise ValueError(f"w = {w!r}: expected one width or a 1-D array of widths, finite and > 0")
    x0 = None
    if _is_response(state):
        xf, fz = np.asarray(state.x_floor), np.asarray(state.dfz)
        unit = _response_unit(state, sim)
        if state.meta.get("kind") == "point":
            x0 = float(state.meta["x"])
        response = True
    else:
        xf, f = floor_forces(sim)
        fz = f[:, 1]
        response = reference is not None
        if response:
            ref = _sim_of(reference)
            xr, fr = floor_forces(ref)
            if len(xr) != len(xf):
                raise ValueError(f"reference: {len(xr)} floor disks, the state has {len(xf)}: not the same sample")
            fz = fz - fr[:, 1]
            ext = np.asarray(sim.external_forces()) - np.asarray(ref.external_forces())
            F0 = float(np.hypot(*ext.sum(axis=0)))
            unit = F0 / sim.width if F0 > 0 else 1.0
            loaded = np.flatnonzero(np.any(ext != 0, axis=1))
            if len(loaded) == 1:
                x0 = float(np.asarray(sim.positions)[loaded[0], 0])
        else:
            unit = _unit_force(sim) / sim.mean_diameter
    width, d = sim.width, sim.mean_diameter
    centered = (x0 is not None) if centered is None else bool(centered)
    if centered and x0 is None:
        raise ValueError("centered=True needs a single load position (a point-load response)")
    if x is None:
        n = 2000
        x_rel = (np.arange(n) / n - 0.5) * width if centered else np.arange(n) / n * width
    else:
        x_rel = np.asarray(x, dtype=float)
    x_at = _wrap(x_rel + x0, width) if centered else x_rel
    sig = np.atleast_2d(floor_stress_from_forces(xf, fz, width, x_at, ws, kernel, **cg_kw)) / unit
    if sig.shape[0] != len(ws):
        sig = sig.reshape(len(ws), -1)

    ax = _axes(ax, (6.4, 3.6))
    from matplotlib import colormaps

    cm = colormaps["viridis"]
    lines = []
    for k, wk in enumerate(ws):
        col = cm(0.85 * k / max(1, len(ws) - 1)) if len(ws) > 1 else "k"
        (ln,) = ax.plot(x_rel / d, sig[k], color=col, lw=1.3, label=f"$w = {wk / d:.3g}\\,\\langle d\\rangle$")
        lines.append(ln)
    if response:
        ax.axhline(0.0, color="0.6", lw=0.6, zorder=0)
    ax.set_xlabel(r"$x - x_{\mathrm{load}}\ /\ \langle d\rangle$" if centered else _XL)
    unit_label = r"F_0/l" if response else (r"\langle m\rangle g/\langle d\rangle" if sim.gravity else r"\mathrm{force/length}")
    ax.set_ylabel((r"$\Delta\sigma_{zz}" if response else r"$\sigma_{zz}") + r"\ /\ (" + unit_label + ")$")
    ax.set_xlim(x_rel.min() / d, x_rel.max() / d)
    if len(ws) > 1 or response:
        ax.legend(frameon=False, fontsize=8)
    if title is None:
        title = "floor response" if response else "floor stress"
    if title:
        ax.set_title(title, fontsize=9)
    return FloorProfile(ax=ax, lines=lines, x=x_rel / d, sigma=sig, w=ws, unit=unit)


# --- one picture of a saved sample ---------------------------------------------------------------

def show(sim, path=None, *, w: float | None = None, component: str | None = "zz", reference=None,
         dpi: int = 150):
    """One figure of a state: its force chains and, unless ``component=None``, its
    coarse-grained ``component`` map at ``w`` (default ``<d>``) beneath them, and
    its floor stress, on one x axis; written to ``path`` (PNG) when given. With
    ``reference`` (the unloaded sample of a loaded state) the map and the floor
    profile are the response, loaded minus unloaded. Returns the Figure. This is
    what ``python -m granrs show SAMPLE.npz --out FILE.png`` draws."""
    from matplotlib.figure import Figure

    sim = _sim_of(sim)
    d = sim.mean_diameter
    w = d if w is None else float(w)
    pos, rad = np.asarray(sim.positions), np.asarray(sim.radius)
    height = float(np.max(pos[:, 1] + rad) - np.min(pos[:, 1] - rad)) + 0.6 * d if len(rad) else d
    if np.any(np.asarray(sim.external_forces()) != 0):
        height += 3.2 * d  # the load arrows above the pile
    aspect = sim.width / height
    fig_w = float(np.clip(3.0 + 1.6 * aspect, 6.0, 16.0))
    ax_h = (fig_w - 1.4) / aspect
    if component is None:
        fig = Figure(figsize=(fig_w, ax_h + 0.9), dpi=dpi, layout="constrained")
        force_chains(sim, fig.add_subplot())
    else:
        prof_h = 1.7
        fig = Figure(figsize=(fig_w, 2 * ax_h + prof_h + 1.9), dpi=dpi, layout="constrained")
        gs = fig.add_gridspec(3, 2, width_ratios=[1.0, 0.018], height_ratios=[ax_h, ax_h, prof_h])
        ax0 = fig.add_subplot(gs[0, 0])
        ax1 = fig.add_subplot(gs[1, 0], sharex=ax0)
        ax2 = fig.add_subplot(gs[2, 0], sharex=ax0)
        force_chains(sim, ax0)
        stress_map(sim, w, component, ax1, reference=reference, cax=fig.add_subplot(gs[1, 1]))
        ax1.set_ylim(ax0.get_ylim())  # the same box as the force chains above
        what = "floor response" if reference is not None else "floor stress"
        floor_profile(sim, w, ax2, reference=reference, centered=False,
                      title=f"{what} at $w = {w / d:.3g}\\,\\langle d\\rangle$")
        ax2.set_xlim(0, sim.width / d)
        for a in (ax0, ax1):
            a.set_xlabel("")
    if path is not None:
        fig.savefig(path, dpi=dpi)
    return fig
