"""The four figures of Goldenberg et al., drawn from the tidy table.

Each ``figN(table, ..., path=None)`` returns a :class:`matplotlib.figure.Figure`
and, if ``path`` is given, writes it as a PNG. Figures are built with the
object-oriented API (``matplotlib.figure.Figure``, Agg canvas): nothing is
displayed and pyplot's global state is left alone, so they are safe in worker
processes and on headless machines.

``table`` is the tidy ensemble table (columns ``sample, load, x, w, sigma_zz``;
lengths in ``<d>``, stress in ``F0/l``) or a :class:`granrs.analysis.Ensemble`.

Examples
--------
>>> from granrs.synthetic import synthetic_ensemble
>>> fig = fig2(synthetic_ensemble(n_samples=2, n_loads=2))
>>> len(fig.axes)
1
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .analysis.fits import (
    ensemble_from_table,
    nearest_index,
    plateau_vs_ensemble_size,
    relative_std,
)
from .analysis.derivatives import profile_derivatives
from .analysis.plateau import plateau_width

__all__ = ["fig1", "fig2", "fig3", "fig4", "all_figures", "convergence_figure"]

_W = r"$w\ /\ \langle d\rangle$"
_X = r"$x\ /\ \langle d\rangle$"
_S = r"$\sigma_{zz}\ /\ (F_0/l)$"


def _new(figsize=(6.4, 4.6)):
    fig = Figure(figsize=figsize, dpi=150, layout="constrained")
    return fig, fig.add_subplot()


def _save(fig, path):
    if path is not None:
        from ._util import atomic_write

        with atomic_write(path) as fh:  # whole or not at all
            fig.savefig(fh, dpi=150, format="png")
    return fig


def _available(n_e_values, n_max):
    vals = sorted({int(n) for n in n_e_values if 1 <= int(n) <= n_max})
    if n_max not in vals:
        vals.append(n_max)
    return vals


def fig1(table, uniform=None, n_e_values=(1, 10, 50, 110), x: float = 0.0, uniform_x: float = 0.0, path=None):
    """Mean response at ``x = 0`` vs ``w`` for several ``N_e`` (paper Fig. 1).

    ``n_e_values`` not available in the table are dropped; the full ensemble is
    always drawn. ``uniform``: optional tidy table of the uniform loads with an
    extra column ``kind`` (``"vertical"``, ``"oblique"``); the inset shows, at the
    position nearest ``uniform_x``, its mean over samples (solid) and its first
    sample (dashed).
    """
    ens = ensemble_from_table(table)
    ix = int(nearest_index(ens.x, x))
    fig, ax = _new()
    cmap = _colors(len(_available(n_e_values, ens.n_e)))
    for c, n in zip(cmap, _available(n_e_values, ens.n_e)):
        ax.plot(ens.w, ens.mean(n)[:, ix], "-o", ms=2.5, lw=1.3, color=c, label=rf"$N_e = {n}$")
    ax.set_xlabel(_W)
    ax.set_ylabel(_S)
    ax.set_xlim(0, ens.w.max())
    ax.set_title(rf"Mean response at $x = {ens.x[ix]:g}\,\langle d\rangle$ (Gaussian CG)", fontsize=10)
    ax.legend(loc="lower left", fontsize=8, frameon=False)
    if uniform is not None:
        _uniform_inset(ax, uniform, uniform_x)
    return _save(fig, path)


def _uniform_inset(ax, uniform, uniform_x):
    import polars as pl

    if "kind" not in uniform.columns:
        raise ValueError("the uniform-load table needs a 'kind' column ('vertical' / 'oblique')")
    ins = ax.inset_axes([0.58, 0.52, 0.39, 0.42])
    labels = {"vertical": r"$90^\circ$", "oblique": r"$45^\circ$"}
    for c, kind in zip(("C0", "C3", "C2", "C4"), uniform["kind"].unique(maintain_order=True).to_list()):
        ens = ensemble_from_table(uniform.filter(pl.col("kind") == kind).drop("kind"))
        ix = int(nearest_index(ens.x, uniform_x))
        ins.plot(ens.w, ens.mean()[:, ix], "-", color=c, lw=1.2, label=f"{labels.get(kind, kind)}, mean of {ens.n_e}")
        ins.plot(ens.w, ens.values[0, :, ix], "--", color=c, lw=0.8, label=f"{labels.get(kind, kind)}, one sample")
    ins.set_ylim(0, 1.25)
    ins.set_xlim(0, None)
    ins.set_xlabel(_W, fontsize=7, labelpad=1)
    ins.set_ylabel(r"$\sigma_{zz}$", fontsize=7, labelpad=1)
    ins.tick_params(labelsize=6)
    ins.legend(fontsize=5.5, frameon=False, loc="lower right")
    ins.set_title("uniform loads", fontsize=7, pad=2)


def _colors(n):
    from matplotlib import colormaps

    cm = colormaps["viridis"]
    return [cm(v) for v in np.linspace(0.0, 0.85, max(n, 1))]


def fig2(table, x_values=(0, 5, 10, 15, 20, 25, 30, 40), eps: float = 0.05, n_e=None, path=None, **plateau_kw):
    """Mean response at several ``x`` vs ``w`` with the plateaus thickened and ``w₀`` marked (paper Fig. 2).

    Plateaus from :func:`granrs.analysis.plateau_width` with tolerance ``eps``
    (``plateau_kw`` forwarded: ``w0_max``, ``refine``, ...); ``n_e`` None = full ensemble.
    """
    ens = ensemble_from_table(table)
    ix = np.unique(np.atleast_1d(nearest_index(ens.x, x_values)))
    mean = ens.mean(n_e)[:, ix]
    p = plateau_width(ens.w, mean, eps=eps, **plateau_kw)
    fig, ax = _new()
    for k, (c, i) in enumerate(zip(_colors(ix.size), ix)):
        ax.plot(ens.w, mean[:, k], "-", lw=0.9, color=c, label=rf"$x = {ens.x[i]:g}$")
        lo, hi, i0 = int(p.i_lo[k]), int(p.i_hi[k]), int(p.i0[k])
        if i0 >= 0:
            ax.plot(ens.w[lo : hi + 1], mean[lo : hi + 1, k], "-", lw=3.5, color=c, solid_capstyle="round")
            ax.plot(ens.w[i0], mean[i0, k], "o", ms=5, color="k", zorder=5)
    ax.set_xlabel(_W)
    ax.set_ylabel(_S)
    ax.set_xlim(0, ens.w.max())
    ax.set_title(
        rf"Mean response, $N_e = {ens.n_e if n_e is None else n_e}$; plateaus ($\epsilon = {100 * eps:g}\%$) thick, "
        r"$\bullet$ = $w_0$",
        fontsize=10,
    )
    ax.legend(fontsize=7, frameon=False, ncol=2, loc="upper right", title=r"$x/\langle d\rangle$", title_fontsize=7)
    return _save(fig, path)


def fig3(
    table,
    eps: float = 0.05,
    w_deriv: float = 4.0,
    derivatives=None,
    width: float | None = None,
    x_max: float | None = 60.0,
    inset_x=(0, 10, 20, 30),
    n_e_values=None,
    path=None,
    **plateau_kw,
):
    """Plateau width ``Δw`` vs ``x`` with the derivatives of the response at ``w = 4 <d>`` (paper Fig. 3).

    ``derivatives``: optional ``(σ', σ'')`` at the table's x (exact, from
    :func:`granrs.analysis.mean_floor_derivatives`); otherwise they are computed
    from the sampled mean at the width nearest ``w_deriv`` (spectral if ``width``
    is given and the x grid is one uniform period). ``σ''`` is drawn multiplied
    by a power of ten (said in the legend) to share the axis with ``σ'``.
    Layout: ``Δw`` on top, the derivatives below it on the same x axis, and
    the paper's inset (``Δw`` vs ``N_e``, first ``N_e`` realizations, at
    ``inset_x``) as a side panel — an inset would hide the curves.
    """
    ens = ensemble_from_table(table)
    iw = int(nearest_index(ens.w, w_deriv))
    mean = ens.mean()
    p = plateau_width(ens.w, mean, eps=eps, **plateau_kw)
    if derivatives is None:
        d1, d2 = profile_derivatives(ens.x, mean[iw], width=width)
    else:
        d1, d2 = (np.asarray(a, dtype=float) for a in derivatives)
        if d1.shape != ens.x.shape or d2.shape != ens.x.shape:
            raise ValueError(f"derivatives must each have shape {ens.x.shape}")
    sel = np.ones(ens.x.size, bool) if x_max is None else np.abs(ens.x) <= x_max
    show_ne = ens.n_e > 1 and bool(inset_x)
    fig = Figure(figsize=(9.0, 5.4) if show_ne else (6.4, 5.4), dpi=150, layout="constrained")
    gs = fig.add_gridspec(2, 2 if show_ne else 1, width_ratios=[2.3, 1] if show_ne else None, height_ratios=[1.3, 1])
    ax = fig.add_subplot(gs[0, 0])
    axd = fig.add_subplot(gs[1, 0], sharex=ax)
    ax.plot(ens.x[sel], p.delta_w[sel], "-", color="k", lw=1.6)
    ax.set_ylabel(r"$\Delta w\ /\ \langle d\rangle$")
    ax.set_ylim(0, None)
    ax.tick_params(labelbottom=False)
    ax.set_title(rf"Plateau width, $N_e = {ens.n_e}$, $\epsilon = {100 * eps:g}\%$", fontsize=10)
    m1 = np.nanmax(np.abs(d1[sel])) or 1.0
    m2 = np.nanmax(np.abs(d2[sel])) or 1.0
    scale = 10.0 ** np.round(np.log10(m1 / m2))
    s_lab = "" if scale == 1 else f"{scale:g}" + r"$\times$"
    axd.plot(ens.x[sel], d1[sel], "-", color="C0", lw=1.1, label=r"$\partial\sigma_{zz}/\partial x$")
    axd.plot(ens.x[sel], scale * d2[sel], "-", color="C3", lw=1.1, label=s_lab + r"$\partial^2\sigma_{zz}/\partial x^2$")
    axd.axhline(0, color="0.6", lw=0.5)
    axd.set_xlabel(_X)
    axd.set_ylabel(r"$F_0/l$ per $\langle d\rangle^k$")
    axd.legend(fontsize=7, frameon=False, loc="lower left", title=rf"mean response at $w = {ens.w[iw]:g}\,\langle d\rangle$", title_fontsize=7)
    if show_ne:
        if n_e_values is None:
            n_e_values = sorted({n for n in (1, 2, 5, 10, 20, 30, 40, 50, 70, 90, 110) if n <= ens.n_e} | {ens.n_e})
        d = plateau_vs_ensemble_size(ens, n_e_values, inset_x, eps=eps, **plateau_kw)
        ins = fig.add_subplot(gs[:, 1])
        xs = np.unique(d["x"].to_numpy())
        for c, xv in zip(_colors(xs.size), xs):
            dd = d.filter(d["x"] == xv)
            ins.plot(dd["n_e"], dd["delta_w"], "-o", ms=3, lw=1.0, color=c, label=rf"$x={xv:g}$")
        ins.set_xlabel(r"$N_e$ (first $N_e$ realizations)")
        ins.set_ylabel(r"$\Delta w\ /\ \langle d\rangle$")
        ins.set_ylim(0, None)
        ins.set_title(r"$\Delta w$ vs $N_e$", fontsize=10)
        ins.legend(fontsize=7, frameon=False, title=r"$x/\langle d\rangle$", title_fontsize=7)
    return _save(fig, path)


def _fold(x, v):
    """Average a profile over ±x: returns (|x| values, mean over both sides)."""
    ax = np.round(np.abs(x), 9)
    u, inv = np.unique(ax, return_inverse=True)
    cnt = np.bincount(inv)
    return u, np.stack([np.bincount(inv, weights=row) / cnt for row in np.atleast_2d(v)])


def fig4(table, w_values=(1, 2, 4, 8), n_e_values=(10, 50, 110), x: float = 0.0, x_max: float | None = 85.0, path=None):
    """Mean response (solid) and its standard deviation (dashed) vs ``|x|`` for several ``w``;
    inset: relative standard deviation at ``x = 0`` vs ``w`` for several ``N_e``, log-log (paper Fig. 4).

    Profiles at ``±x`` are averaged (variances for ``Δσ``). The log axis shows
    only positive values: where the mean turns negative (``|x| ≈ 50 <d>`` in the
    paper) its curve drops out, as in the paper's "sharp drop".
    """
    ens = ensemble_from_table(table)
    iw = np.unique(np.atleast_1d(nearest_index(ens.w, w_values)))
    mean, var = ens.mean()[iw], ens.std()[iw] ** 2
    u, mf = _fold(ens.x, mean)
    _, vf = _fold(ens.x, var)
    sel = np.ones(u.size, bool) if x_max is None else u <= x_max
    fig, ax = _new()
    for k, (c, i) in enumerate(zip(_colors(iw.size), iw)):
        m = np.where(mf[k] > 0, mf[k], np.nan)
        ax.semilogy(u[sel], m[sel], "-", color=c, lw=1.4, label=rf"$\langle\sigma_{{zz}}\rangle$, $w = {ens.w[i]:g}$")
        ax.semilogy(u[sel], np.sqrt(vf[k])[sel], "--", color=c, lw=1.1, label=rf"$\Delta\sigma_{{zz}}$, $w = {ens.w[i]:g}$")
    ax.set_xlabel(r"$|x|\ /\ \langle d\rangle$")
    ax.set_ylabel(r"$\langle\sigma_{zz}\rangle,\ \Delta\sigma_{zz}\ \ /\ (F_0/l)$")
    ax.set_xlim(0, u[sel].max())
    ax.set_title(rf"Mean (solid) and standard deviation (dashed), $N_e = {ens.n_e}$", fontsize=10)
    ax.legend(fontsize=6.5, frameon=False, ncol=2, loc="lower left")
    ns = [n for n in _available(n_e_values, ens.n_e) if n >= 2]
    if ns:
        ins = ax.inset_axes([0.62, 0.6, 0.35, 0.36])
        for c, n in zip(_colors(len(ns)), ns):
            w, rel = relative_std(ens, x, n)
            ok = np.isfinite(rel) & (rel > 0)
            ins.loglog(w[ok], rel[ok], "-", color=c, lw=1.0, label=rf"$N_e={n}$")
        w, rel = relative_std(ens, x)
        ok = np.isfinite(rel) & (rel > 0)
        if ok.sum() >= 2:
            wr = np.array([w[ok].min(), w[ok].max()])
            r0 = np.exp(np.mean(np.log(rel[ok]) + (2 / 3) * np.log(w[ok])))
            ins.loglog(wr, 0.6 * r0 * wr ** (-2 / 3), ":", color="k", lw=1.0, label=r"$\propto w^{-2/3}$")
        ins.set_xlabel(_W, fontsize=7, labelpad=1)
        ins.set_ylabel(r"$\Delta\sigma_{zz}/\sigma_{zz}$ at $x=0$", fontsize=7, labelpad=1)
        ins.tick_params(labelsize=6, which="both")
        ins.legend(fontsize=5.5, frameon=False)
    return _save(fig, path)


def all_figures(table, out_dir, uniform=None, width: float | None = None, derivatives=None, eps: float = 0.05):
    """Write ``fig1.png`` … ``fig4.png`` into ``out_dir``; returns their paths."""
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ens = ensemble_from_table(table)
    paths = [out / f"fig{k}.png" for k in (1, 2, 3, 4)]
    fig1(ens, uniform=uniform, path=paths[0])
    fig2(ens, eps=eps, path=paths[1])
    fig3(ens, eps=eps, width=width, derivatives=derivatives, path=paths[2])
    fig4(ens, path=paths[3])
    return paths


#: What the convergence figure draws: (quantity, axis label, the paper's value or None).
CONVERGENCE_PANELS = (
    ("W_d", r"$W\ /\ \langle d\rangle$ (Gaussian fit, $w = \langle d\rangle$)", 17.5),
    ("exponent_0.1_10", r"exponent of $\Delta\sigma/\sigma$, $0.1 \leq w/\langle d\rangle \leq 10$", -2 / 3),
    ("delta_w_d@0", r"$\Delta w\ /\ \langle d\rangle$ at $x = 0$", None),
    ("tail", r"far tail (mean response, $w = 4\langle d\rangle$)", None),
)


def convergence_figure(table, path=None):
    """The findings against the ensemble size ``N_e`` (whole samples), each with its
    95 % interval (`granrs.analysis.findings.findings_vs_samples`'s table). The tail
    panel shows the mean beyond ``|x| = 40 <d>`` where the box reaches it, else the
    tail's minimum; dotted lines mark the paper's values."""
    import polars as pl

    fig = Figure(figsize=(9.0, 6.4), dpi=150, layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    names = set(table["quantity"].to_list())
    for ax, (q, label, paper) in zip(axes, CONVERGENCE_PANELS):
        if q == "tail":
            q = "tail_mean_40" if "tail_mean_40" in names else "tail_min"
            label = label if q == "tail_mean_40" else r"tail minimum (mean response, $w = 4\langle d\rangle$)"
            label += (r", $|x| \geq 40\langle d\rangle$" if q == "tail_mean_40" else "")
        t = table.filter(pl.col("quantity") == q).sort("n_e")
        if t.height:
            n, v = t["n_e"].to_numpy(), t["value"].to_numpy()
            lo, hi = t["ci95_lo"].to_numpy(), t["ci95_hi"].to_numpy()
            err = np.vstack([np.clip(v - lo, 0, None), np.clip(hi - v, 0, None)])
            err = np.where(np.isfinite(err), err, 0.0)
            ax.errorbar(n, v, yerr=err, fmt="o-", ms=4, capsize=3, color="C0", label="95 % interval (samples resampled)")
        if paper is not None:
            ax.axhline(paper, ls=":", color="k", lw=1.0, label="paper")
        if q.startswith("tail"):
            ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_xscale("log")
        if t.height:
            ax.set_xticks(n, [str(int(k)) for k in n])
            ax.minorticks_off()
        ax.set_xlabel(r"$N_e$ (loads; whole samples)")
        ax.set_ylabel(label, fontsize=8)
        ax.legend(fontsize=7, frameon=False)
    return _save(fig, path)
