"""A small end-to-end run used by ``python -m granrs reproduce`` until the
ensemble pipeline lands: settle a pile on a floor, apply the paper's point load
(F0 = 7 <m> g, ramped) on the top disk nearest the middle, and record the
response of the vertical forces on the floor disks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .bench import lattice_pile


def point_load_response(sim, x_load: float, f0: float = 7.0, ramp_steps: int = 2000, **relax_kw):
    """Floor force response to a vertical point load on the top disk nearest
    ``x_load``: returns (x_floor, dfz, loaded simulation, relax report)."""
    free = np.flatnonzero(~sim.fixed)
    pos = sim.positions
    dx = (pos[free, 0] - x_load + sim.width / 2) % sim.width - sim.width / 2
    near = np.abs(dx) < 2.0
    top = free[near][np.argmax(pos[free[near], 1] + sim.radius[free[near]])]
    base = -sim.net_forces()[sim.fixed, 1]
    loaded = sim.copy()
    loaded.apply_force([top], 0.0, -f0, ramp_time=ramp_steps * sim.dt)
    info = loaded.relax(**relax_kw)
    resp = -loaded.net_forces()[sim.fixed, 1] - base
    return pos[sim.fixed, 0], resp, loaded, info


def demo_run(quick: bool, out: Path) -> dict:
    n_floor, n_bulk = (40, 900) if quick else (160, 3600)
    sim = lattice_pile(n_floor=n_floor, n_bulk=n_bulk)
    prep = sim.relax(progress=None)
    d = sim.mean_diameter
    free = ~sim.fixed
    height = float((sim.positions[free, 1] + sim.radius[free]).max())
    x_floor, resp, _, info = point_load_response(sim, sim.width / 2, tol_force=1e-6, tol_velocity=1e-6,
                                                 progress=None)
    f0 = 7.0
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = ((x_floor - sim.width / 2 + sim.width / 2) % sim.width - sim.width / 2) / d
    order = np.argsort(xs)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(xs[order], resp[order] / f0, "o-", ms=3)
    ax.set_xlabel(r"$x / \langle d \rangle$")
    ax.set_ylabel(r"$\Delta f_z / F_0$ on each floor disk")
    ax.set_title(f"point-load response, {n_bulk} disks")
    fig.tight_layout()
    fig.savefig(out / "response.png", dpi=120)
    plt.close(fig)
    return {
        "n_bulk": n_bulk,
        "n_floor": n_floor,
        "width_d": sim.width / d,
        "height_d": height / d,
        "response_integral_rel_error": abs(float(resp.sum()) - f0) / f0,
        "preparation_steps": prep["steps"],
        "load_relax_steps": info["steps"],
    }
