"""The pictures of the documentation: a paper-scale sample (``docs/figures/show_sample.png``,
what ``python -m granrs show`` draws) and its response to a point load at the middle
(``docs/figures/response.png``: force chains of the loaded state, the response's
sigma_zz map and its floor profile at several widths, around the load).

    python benches/pictures.py [OUT_DIR]      # default: docs/figures
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import granrs
from granrs import plot


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    sample = granrs.prepare_sample(seed=0, progress=False)
    print(f"sample: {time.perf_counter() - t0:.1f} s")
    plot.show(sample, out / "show_sample.png", dpi=110)

    d, l = sample.mean_diameter, sample.width
    x_load = l / 2
    t0 = time.perf_counter()
    r = granrs.point_load(sample, x_load, F0=7.0, progress=False)
    print(f"point load: {time.perf_counter() - t0:.1f} s, {r.steps} steps")
    half = 45.0 * d  # the window drawn around the load
    fig = Figure(figsize=(9.6, 8.0), dpi=110, layout="constrained")
    gs = fig.add_gridspec(3, 1, height_ratios=[1.0, 1.0, 1.1])
    ax0 = fig.add_subplot(gs[0])
    ax1 = fig.add_subplot(gs[1], sharex=ax0)
    ax2 = fig.add_subplot(gs[2])
    plot.force_chains(r, ax0, title=f"loaded state: $F_0 = 7\\,\\langle m\\rangle g$ on the top disk at "
                                    f"$x = {x_load / d:.1f}\\,\\langle d\\rangle$; line width $\\propto |f|$")
    xs = np.arange(x_load - half, x_load + half, d / 4)
    # colours saturate at +-15 F0/l (the peak under the load is about 35) to show the
    # spreading below it
    sm = plot.stress_map(r, 2 * d, "zz", ax1, reference=sample, x=xs, colorbar=False, vmin=-15.0, vmax=15.0,
                         title=r"response: $\Delta\sigma_{zz}$ (loaded minus unloaded) at $w = 2\,\langle d\rangle$")
    cb = fig.colorbar(sm.mesh, cax=ax1.inset_axes([1.012, 0.0, 0.018, 1.0]), extend="both")
    cb.set_label(r"$\Delta\sigma_{zz}\ /\ (F_0/l)$")
    for a in (ax0, ax1):
        a.set_xlim((x_load - half) / d, (x_load + half) / d)
    ax1.set_ylim(ax0.get_ylim())  # the same box for both panels
    ax0.set_xlabel("")
    plot.floor_profile(r, np.array([0.25, 1.0, 4.0]) * d, ax2, x=np.linspace(-half, half, 1500),
                       title="floor response")
    fig.savefig(out / "response.png", dpi=110)
    print(f"wrote {out / 'show_sample.png'} and {out / 'response.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent / "docs" / "figures")
