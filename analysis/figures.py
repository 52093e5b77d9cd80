"""The paper's Figs. 1-5 from analysis results (matplotlib, no pyplot state).

Each ``plot_*`` draws on a given Axes (or a new Figure when ``ax`` is None) and
returns the Axes; each ``figure_*`` builds a complete figure. :func:`save_figure`
writes PNG and SVG. Figures are ``matplotlib.figure.Figure`` objects rendered by
the Agg canvas, so nothing here touches the global pyplot backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import LinearSegmentedColormap, Normalize
from matplotlib.figure import Figure

__all__ = [
    "plot_histogram_evolution", "plot_ks_distances", "plot_invariant", "plot_ergodicity",
    "plot_edwards", "figure_histogram_evolution", "figure_ks_distances", "figure_invariant",
    "figure_ergodicity", "figure_edwards", "save_figure", "K_CMAP",
]

#: black (k = 1) to bright yellow (k = K), as in the paper's Fig. 2: 'inferno' without its darkest purple start.
K_CMAP = LinearSegmentedColormap.from_list(
    "k_black_yellow", [(0, 0, 0)] + [colormaps["inferno"](x) for x in np.linspace(0.25, 1.0, 16)]
)


def _ax(ax, figsize=(6.4, 4.2)):
    if ax is None:
        fig = Figure(figsize=figsize, layout="constrained")
        ax = fig.add_subplot()
    return ax


def _label(measure):
    return "bulk volume" if measure == "bulk_volume" else "V"


def plot_histogram_evolution(volumes, taps=None, *, ax=None, amplitude=None, bins=60, measure="volume"):
    """Fig. 1: rho_i(V) for chosen taps i (default: 0, 1, 2, 5, 10, 20, 50, ..., last)."""
    from analysis.convergence import clean_ensemble, histogram_series

    v, _ = clean_ensemble(volumes, amplitude=amplitude)
    T = v.shape[1] - 1
    if taps is None:
        cand = [0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000]
        taps = sorted({t for t in cand if t < T} | {T})
    edges, dens = histogram_series(v, taps, bins=bins)
    ax = _ax(ax)
    cmap = colormaps["viridis"]
    centres = 0.5 * (edges[1:] + edges[:-1])
    for c, (t, d) in enumerate(zip(taps, dens)):
        ax.step(centres, d, where="mid", color=cmap(c / max(1, len(taps) - 1)), label=f"i = {t}", lw=1.2)
    ax.set_xlabel(_label(measure))
    ax.set_ylabel(r"$\rho_i(V)$")
    ax.set_title(f"histogram evolution" + (f", A = {amplitude:g}" if amplitude is not None else "")
                 + f" ({v.shape[0]} replicas)")
    ax.legend(fontsize=7, ncol=2)
    return ax


def plot_ks_distances(results, *, ax=None, amplitude=None, colorbar=True):
    """Fig. 2 panel: D[rho_i, rho_i+k] vs i coloured by k (black -> yellow), dashed eps*."""
    ax = _ax(ax)
    D, E, K = results.D, results.eps_star, results.K
    i = np.arange(D.shape[0])
    norm = Normalize(1, max(K, 2))
    # one scatter for all k, k = 1 (black) drawn last so it is on top
    kk = np.broadcast_to(np.arange(1, K + 1), D.shape)[:, ::-1].ravel()
    ii = np.broadcast_to(i[:, None], D.shape)[:, ::-1].ravel()
    dd = D[:, ::-1].ravel()
    order = np.argsort(-kk, kind="stable")
    ok = np.isfinite(dd[order])
    ax.scatter(ii[order][ok], dd[order][ok], c=kk[order][ok], cmap=K_CMAP, norm=norm, s=4,
               linewidths=0, rasterized=True)
    ax.axhline(float(np.nanmax(E)), ls="--", color="tab:blue", lw=1.2,
               label=rf"$\epsilon^*$ = {np.nanmax(E):.4f} (n = {results.n_replicas})")
    if results.I is not None:
        ax.axvline(results.I, color="tab:green", lw=1, label=f"I(A) = {results.I}")
    ax.set_yscale("log")
    ax.set_xlabel("tap i")
    ax.set_ylabel(r"$D[\rho_i, \rho_{i+k}]$")
    title = f"A = {amplitude:g}: " if amplitude is not None else ""
    ax.set_title(title + ("converged" if results.converged else "never converges"), fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    if colorbar:
        from matplotlib.cm import ScalarMappable
        sm = ScalarMappable(norm=norm, cmap=K_CMAP)
        ax.figure.colorbar(sm, ax=ax, label="k", pad=0.01)
    return ax


def plot_invariant(conv_by_amplitude, *, ax=None, measure="volume"):
    """Fig. 3: I(A) (red triangles, cubic spline guide if >= 4 points) and <V>(A) with errors (blue, twin axis)."""
    ax = _ax(ax)
    amps = sorted(conv_by_amplitude)
    I = [conv_by_amplitude[a].I for a in amps]
    ia = [a for a, x in zip(amps, I) if x is not None]
    iv = [x for x in I if x is not None]
    ax.plot(ia, iv, "^", color="tab:red", label="I(A)")
    nc = [a for a, x in zip(amps, I) if x is None]
    if nc:
        top = max(iv) if iv else 1
        ax.plot(nc, [top] * len(nc), "v", mfc="none", color="tab:red", label="never converges")
    if len(ia) >= 4:
        from scipy.interpolate import CubicSpline
        xs = np.linspace(min(ia), max(ia), 200)
        ax.plot(xs, CubicSpline(ia, iv)(xs), "-", color="tab:red", lw=1, alpha=0.7)
    elif len(ia) >= 2:
        ax.plot(ia, iv, "-", color="tab:red", lw=1, alpha=0.7)
    ax.set_xlabel("amplitude A")
    ax.set_ylabel("I(A)", color="tab:red")
    ax2 = ax.twinx()
    mv = [conv_by_amplitude[a].invariant.mean_volume for a in amps]
    se = [conv_by_amplitude[a].invariant.mean_volume_se for a in amps]
    ax2.errorbar(amps, mv, yerr=se, fmt="o-", color="tab:blue", capsize=3, label=r"$\langle V\rangle$")
    ax2.set_ylabel(rf"$\langle$ {_label(measure)} $\rangle$", color="tab:blue")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="best")
    ax.set_title("invariant properties")
    return ax


def plot_ergodicity(erg_by_amplitude, *, ax=None):
    """Fig. 4: D^A(n) vs n for each amplitude with eps*(n) (black line)."""
    ax = _ax(ax)
    cmap = colormaps["tab10"]
    keys = sorted(erg_by_amplitude, key=lambda x: (x is None, x))
    same_ens = len({erg_by_amplitude[a].n_ensemble for a in keys}) <= 1
    for c, a in enumerate(keys):
        r = erg_by_amplitude[a]
        lab = (f"A = {a:g}" if a is not None else "trajectory") + f": {getattr(r, 'outcome', '') or r.verdict}"
        ax.plot(r.n, r.D, "o-", ms=3, color=cmap(c % 10), label=lab)
        if not same_ens:  # eps*(n, n_ens) differs between amplitudes: one curve each
            ax.plot(r.n, r.eps_star, "--", color=cmap(c % 10), lw=1)
    if keys and same_ens:
        n = np.unique(np.concatenate([erg_by_amplitude[a].n for a in keys]))
        r0 = erg_by_amplitude[keys[0]]
        from analysis.ks import eps_star
        e = eps_star(n, r0.n_ensemble, r0.alpha, r0.c_method)
        ax.plot(n, e, "-", color="k", lw=1.5, label=rf"$\epsilon^*(n, {r0.n_ensemble})$")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("n (uncorrelated trajectory values)")
    ax.set_ylabel(r"$D^A(n)$")
    ax.set_title("ergodicity analysis")
    ax.legend(fontsize=7)
    return ax


def plot_edwards(results, *, ax=None, measure="volume", histograms=True):
    """Fig. 5 panel: ln(rho_A1/rho_A2) with counting errors and fits; the histograms on a twin axis."""
    ax = _ax(ax)
    r = results
    a1, a2 = r.amplitudes
    m = r.mask
    ax.errorbar(r.centres[m], r.y[m], yerr=r.sigma[m], fmt="o", ms=3, color="tab:red",
                label=rf"ln($\rho_{{{a1}}}/\rho_{{{a2}}}$)")
    x = np.linspace(r.overlap[0], r.overlap[1], 100)
    ax.plot(x, np.polyval(r.linear.coef, x), "-", color="k", lw=1,
            label=f"linear fit, slope {r.slope:.3g} ± {r.slope_err:.2g}")
    if r.local is not None:
        xc = np.linspace(r.crossover[0], r.crossover[1], 50)
        ax.plot(xc, np.polyval(r.local.coef, xc), "--", color="tab:purple", lw=1.2,
                label=f"crossover fit, slope {r.local.slope:.3g}")
    ax.set_xlabel(_label(measure))
    ax.set_ylabel("log ratio")
    ax.set_title(f"A = {a1} / {a2}: {r.verdict}", fontsize=9)
    if histograms:
        ax2 = ax.twinx()
        w = np.diff(r.edges)
        ax2.stairs(r.counts1 / r.counts1.sum() / w, r.edges, color="tab:green", label=f"A = {a1}")
        ax2.stairs(r.counts2 / r.counts2.sum() / w, r.edges, color="tab:gray", label=f"A = {a2}")
        ax2.set_ylabel(r"$\rho(V)$")
        h2, l2 = ax2.get_legend_handles_labels()
    else:
        h2, l2 = [], []
    h1, l1 = ax.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="lower left")
    return ax


def _grid(n, panel=(5.5, 3.4)):
    cols = 1 if n == 1 else 2
    rows = int(np.ceil(n / cols))
    fig = Figure(figsize=(panel[0] * cols, panel[1] * rows), layout="constrained")
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n)]
    return fig, axes


def figure_histogram_evolution(volumes, taps=None, *, amplitude=None, measure="volume"):
    ax = plot_histogram_evolution(volumes, taps, amplitude=amplitude, measure=measure)
    return ax.figure


def figure_ks_distances(conv_by_amplitude):
    amps = sorted(conv_by_amplitude)
    fig, axes = _grid(len(amps))
    for a, ax in zip(amps, axes):
        plot_ks_distances(conv_by_amplitude[a], ax=ax, amplitude=a)
    return fig


def figure_invariant(conv_by_amplitude, *, measure="volume"):
    return plot_invariant(conv_by_amplitude, measure=measure).figure


def figure_ergodicity(erg_by_amplitude):
    return plot_ergodicity(erg_by_amplitude).figure


def figure_edwards(edwards_list, *, measure="volume"):
    fig, axes = _grid(len(edwards_list))
    for r, ax in zip(edwards_list, axes):
        plot_edwards(r, ax=ax, measure=measure)
    return fig


def save_figure(fig, outdir, name, *, dpi=110) -> dict:
    """Write ``name.png`` and ``name.svg`` under ``outdir``; returns {"png": path, "svg": path}."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for ext in ("png", "svg"):
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=dpi)
        paths[ext] = p
    return paths
