"""The paper's Figs. 1-5 from analysis results (matplotlib, no pyplot state).

Each ``plot_*`` draws on a given Axes (or a new Figure when ``ax`` is None) and
returns the Axes; each ``figure_*`` builds a complete figure. :func:`save_figure`
writes PNG and SVG. Figures are ``matplotlib.figure.Figure`` objects on the Agg
canvas, so nothing here touches the global pyplot backend.

Conventions every figure keeps (``tests/test_analysis_figures.py`` checks them):

* **units** on every axis, in brackets, in the simulation's units: lengths in
  sphere diameters a, so volumes in a^3 and densities of V in a^-3; amplitudes in
  sqrt(g a); times in sqrt(a/g); taps, lags and the equilibrium step in taps;
  pure numbers (KS distances, correlations, log ratios) marked [-];
* **scales**: a quantity is drawn on a log axis only when its values span at
  least a decade (:func:`set_scale`; ticks at 1, 2, 5 x 10^k, plainly written),
  else on a linear one; tick labels that would touch are thinned after layout
  (:func:`thin_ticks`);
* **legends never cover data**: :func:`place_legends` lays the figure out, then
  puts each legend in the first corner of its axes where it covers no line,
  point, error bar, histogram or text of any axes of the figure (shaded
  background bands excepted), and below the axes (outside) when no corner is
  free. :func:`finish` does both; every ``figure_*``, a ``plot_*`` that made its
  own figure, and :func:`save_figure` call it;
* **robust ranges**: a histogram's range leaves out only values far from all
  the others (:func:`robust_range`: beyond both the 0.5-99.5 % quantiles widened
  by a quarter of their span and Tukey's far-out fences): one sphere on top of
  the bed no longer stretches the axis, and the values left out are counted in
  the legend.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.path import Path as MplPath
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter
from matplotlib.transforms import Bbox, blended_transform_factory, offset_copy

from analysis.arrays import clean_ensemble
from analysis.convergence import Convergence
from analysis.edwards import EdwardsTest
from analysis.ergodicity import Ergodicity, ErgodicityResults, autocorrelation, integrated_time
from analysis.ks import eps_star

__all__ = [
    "plot", "plot_histogram_evolution", "plot_ks_distances", "plot_invariant", "plot_ergodicity",
    "plot_edwards", "plot_edwards_histograms", "plot_trajectory_histogram", "plot_trajectory_trace",
    "plot_autocorrelation", "figure_histogram_evolution", "figure_ks_distances", "figure_invariant",
    "figure_ergodicity", "figure_trajectories", "figure_edwards", "save_figure", "place_legends",
    "finish", "thin_ticks", "set_scale", "robust_range", "histogram_edges", "quantity_label", "K_CMAP",
    "UNIT_VOLUME", "UNIT_DENSITY", "UNIT_AMPLITUDE", "UNIT_SLOPE", "UNIT_TIME", "UNIT_TAPS", "UNIT_NONE",
]

#: black (k = 1) to bright yellow (k = K), as in the paper's Fig. 2: 'inferno' without its darkest purple start.
K_CMAP = LinearSegmentedColormap.from_list(
    "k_black_yellow", [(0, 0, 0)] + [colormaps["inferno"](x) for x in np.linspace(0.25, 1.0, 16)]
)

# Units (the simulation's: sphere diameter a, gravity g). Every axis label ends in one.
UNIT_VOLUME = r"[$a^3$]"
UNIT_DENSITY = r"[$a^{-3}$]"          # a probability density in V, and Edwards' slope 1/X
UNIT_SLOPE = r"[$a^{-3}$]"
UNIT_AMPLITUDE = r"[$\sqrt{g\,a}$]"
UNIT_TIME = r"[$\sqrt{a/g}$]"
UNIT_TAPS = "[taps]"
UNIT_NONE = "[\u2013]"               # a pure number


def quantity_label(measure: str = "volume") -> str:
    """The axis label of the measured volume, with its unit."""
    return (r"bulk volume $V_b$ " if measure == "bulk_volume" else "volume $V$ ") + UNIT_VOLUME


def _symbol(measure):
    return "V_b" if measure == "bulk_volume" else "V"


def _amp(a) -> str:
    return "trajectory" if a is None else f"A = {a:g}"


def _pair_amp(a, i, tex=False) -> str:
    """An Edwards pair's amplitude as written, A1 / A2 when the test was given none."""
    if a is not None:
        return f"{a:g}"
    return f"A_{i}" if tex else f"A{i}"


def _new_figure(figsize) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _ax(ax, figsize=(6.4, 4.2)):
    """(ax, owned): a new single-axes figure when ``ax`` is None."""
    if ax is None:
        return _new_figure(figsize).add_subplot(), True
    return ax, False


# ---------------------------------------------------------------------------- scales and ranges
def _plain(x, _pos=None) -> str:
    if x <= 0 or not math.isfinite(x):
        return ""
    e = math.floor(math.log10(x) + 1e-9)
    if -3 <= e <= 4:
        return f"{x:g}"
    m = x / 10.0 ** e
    return rf"$10^{{{e}}}$" if abs(m - 1) < 1e-6 else rf"${m:g}\times10^{{{e}}}$"


def set_scale(ax, which: str, values, *, integer: bool = False) -> str:
    """Log scale on ``which`` ('x' or 'y') when the positive ``values`` span >= 1 decade, else linear.

    Log axes get major ticks at 1, 2, 5 x 10^k (only 10^k beyond 2.5 decades), written
    plainly (0.02, 0.5, 20), and unlabelled minor ticks. Returns the scale chosen.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v) & (v > 0)]
    axis = ax.xaxis if which == "x" else ax.yaxis
    setter = ax.set_xscale if which == "x" else ax.set_yscale
    if v.size >= 2 and math.log10(v.max() / v.min()) >= 1.0:
        setter("log")
        decades = math.log10(v.max() / v.min())
        subs = (1.0, 2.0, 5.0) if decades <= 2.5 else (1.0,)
        axis.set_major_locator(LogLocator(base=10.0, subs=subs))
        axis.set_major_formatter(FuncFormatter(_plain))
        axis.set_minor_locator(LogLocator(base=10.0, subs=np.arange(2, 10) * 1.0))
        axis.set_minor_formatter(NullFormatter())
        return "log"
    setter("linear")
    axis.set_major_locator(_linear_locator(integer))
    return "linear"


def _linear_locator(integer=False):
    return MaxNLocator(nbins="auto", steps=[1, 2, 5, 10], integer=integer)


def robust_range(values, *, lo: float = 0.5, hi: float = 99.5, widen: float = 0.25,
                 k: float = 3.0) -> tuple[float, float]:
    """A plotting range that a few far outliers do not stretch.

    On each side the wider of two bounds, never wider than the data:

    * the ``lo``-``hi`` percentiles (taken at data points, not interpolated towards an
      extreme) widened by ``widen`` times their span: this one is wide for a spiky
      distribution with a long tail (a flat bed with a few spheres above it);
    * Tukey's far-out fences, quartiles -+ ``k`` IQR: wide for a compact sample, whose
      extremes a percentile cut alone would drop (a normal sample has a value beyond
      them with probability 2.6e-6 per value).

    A value beyond both is far from everything else: one sphere on top of a bed of
    spheres 30 diameters below it.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("robust_range: no finite values")
    vmin, vmax = float(v.min()), float(v.max())
    if vmax <= vmin:  # every value equal
        half = 0.5 * max(abs(vmin) * 1e-3, 1e-12)
        return vmin - half, vmax + half
    p_lo = float(np.percentile(v, lo, method="higher"))
    p_hi = float(np.percentile(v, hi, method="lower"))
    span = max(p_hi - p_lo, 0.0)
    q1, q3 = (float(q) for q in np.percentile(v, [25.0, 75.0]))
    iqr = q3 - q1
    low = min(p_lo - widen * span, q1 - k * iqr)
    high = max(p_hi + widen * span, q3 + k * iqr)
    if high <= low:
        return vmin, vmax
    return max(vmin, low), min(vmax, high)


def histogram_edges(samples, rng, *, combine: str = "median", max_bins: int | None = None) -> np.ndarray:
    """Common bin edges on ``rng`` for several 1-d samples drawn on one axis.

    The bin width is numpy's ``'auto'`` width (the smaller of Sturges' and
    Freedman-Diaconis') of each sample inside ``rng``, combined over the samples by
    ``combine`` ('median' or 'max': the widest, for samples of very different
    sizes); the number of bins is capped by the sample size, at most
    ``max_bins`` = max(5, 2 sqrt(n)) for the smallest sample n (and 120).
    """
    lo, hi = float(rng[0]), float(rng[1])
    widths, sizes = [], []
    for s in samples:
        x = np.asarray(s, dtype=np.float64).ravel()
        x = x[np.isfinite(x) & (x >= lo) & (x <= hi)]
        sizes.append(x.size)
        if x.size >= 2 and x.max() > x.min():
            e = np.histogram_bin_edges(x, bins="auto")
            widths.append(e[1] - e[0])
    n = min(sizes) if sizes else 0
    cap = max_bins if max_bins is not None else min(120, max(5, int(2 * math.sqrt(max(n, 1)))))
    if not widths or hi <= lo:
        nb = 5
    else:
        w = float(np.max(widths) if combine == "max" else np.median(widths))
        nb = int(math.ceil((hi - lo) / w)) if w > 0 else cap
    nb = int(min(max(nb, 5), max(cap, 5)))
    return np.linspace(lo, hi, nb + 1)


def _off_scale_note(values, rng, symbol) -> str | None:
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    below, above = v[v < rng[0]], v[v > rng[1]]
    n = below.size + above.size
    if n == 0:
        return None
    parts = []
    if below.size:
        parts.append(f"{below.size} below (min {below.min():.4g})")
    if above.size:
        parts.append(f"{above.size} above (max {above.max():.4g})")
    return f"off the axis: {n} of {v.size} values,\n" + ", ".join(parts)


def _density(x, edges, n_total):
    """Counts in ``edges`` / (n_total x width): the density of the whole sample, off-scale values included."""
    c = np.histogram(x, bins=edges)[0]
    return c / (max(n_total, 1) * np.diff(edges))


# ---------------------------------------------------------------------------- legends
_CORNERS = ("upper right", "upper left", "lower right", "lower left", "center right", "center left",
            "upper center", "lower center")


def _legend(ax, handles=None, labels=None, **kw):
    """An axes legend whose place :func:`place_legends` chooses; remembered so it can be rebuilt."""
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    kw.setdefault("fontsize", 7.5)
    kw.setdefault("framealpha", 0.9)
    ax._tapsuite_legend = (list(handles), list(labels), dict(kw))
    return ax.legend(handles, labels, loc=_CORNERS[0], **kw)


def _segments_hit(p0, p1, box) -> np.ndarray:
    """Which segments p0-p1 (arrays [m, 2], display coordinates) meet the box (Liang-Barsky)."""
    d = p1 - p0
    t0 = np.zeros(len(p0))
    t1 = np.ones(len(p0))
    ok = np.ones(len(p0), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for p, q in ((-d[:, 0], p0[:, 0] - box.x0), (d[:, 0], box.x1 - p0[:, 0]),
                     (-d[:, 1], p0[:, 1] - box.y0), (d[:, 1], box.y1 - p0[:, 1])):
            ok &= ~((p == 0) & (q < 0))
            r = q / p
            t0 = np.where(p < 0, np.maximum(t0, r), t0)
            t1 = np.where(p > 0, np.minimum(t1, r), t1)
    return ok & (t0 <= t1)


def _path_hits(path, transform, box, joined=True) -> bool:
    for poly in transform.transform_path(path).to_polygons(closed_only=False):
        poly = np.asarray(poly, dtype=np.float64)
        if poly.size == 0:
            continue
        if joined and len(poly) >= 2:
            p0, p1 = poly[:-1], poly[1:]
        else:
            p0 = p1 = poly
        good = np.isfinite(p0).all(axis=1) & np.isfinite(p1).all(axis=1)
        if good.any() and _segments_hit(p0[good], p1[good], box).any():
            return True
    return False


def _grow(box, r):
    return Bbox.from_extents(box.x0 - r, box.y0 - r, box.x1 + r, box.y1 + r)


#: gid of the shaded bands (burn-in, overlap region, ensemble spread) a legend may lie over.
BACKGROUND = "tapsuite-background"


def _axes_covered(ax, box, renderer) -> bool:
    """Does ``box`` (display coordinates) cover any drawn line, marker, error bar, scatter point,
    patch (histogram steps and fills) or text of ``ax``? Shaded background bands do not count."""
    inner = Bbox.intersection(box, ax.bbox)
    for t in ax.texts:
        if t.get_visible() and t.get_text() and t.get_window_extent(renderer).overlaps(box):
            return True
    if inner is None:
        return False
    px = renderer.points_to_pixels(1.0)
    for ln in ax.lines:
        if not ln.get_visible() or len(ln.get_xdata()) == 0:
            continue
        tr = ln.get_transform()
        path = ln.get_path()
        if ln.get_linestyle() not in ("None", "none", " ", ""):
            if _path_hits(path, tr, inner, joined=True):
                return True
        if ln.get_marker() not in (None, "None", "none", " ", ""):
            if _path_hits(path, tr, _grow(inner, 0.5 * ln.get_markersize() * px), joined=False):
                return True
    for c in ax.collections:
        if not c.get_visible():
            continue
        offs = c.get_offsets()
        if len(offs) and len(c.get_paths()) and getattr(c, "get_sizes", None) is not None \
                and len(c.get_sizes()) and type(c).__name__ == "PathCollection":
            xy = c.get_offset_transform().transform(offs)
            r = 0.5 * math.sqrt(float(np.max(c.get_sizes()))) * px
            g = _grow(inner, r)
            xy = xy[np.isfinite(xy).all(axis=1)]
            if ((xy[:, 0] >= g.x0) & (xy[:, 0] <= g.x1) & (xy[:, 1] >= g.y0) & (xy[:, 1] <= g.y1)).any():
                return True
        elif type(c).__name__ == "LineCollection":
            for p in c.get_paths():
                if _path_hits(p, c.get_transform(), inner):
                    return True
    for p in ax.patches:
        if not p.get_visible() or p.get_gid() == BACKGROUND:
            continue
        if _path_hits(p.get_path(), p.get_transform(), inner):
            return True
        if p.get_fill():  # the box may lie wholly inside a filled area (a filled histogram)
            corners = np.array([[inner.x0, inner.y0], [inner.x1, inner.y0], [inner.x0, inner.y1],
                                [inner.x1, inner.y1], [0.5 * (inner.x0 + inner.x1), 0.5 * (inner.y0 + inner.y1)]])
            for poly in p.get_transform().transform_path(p.get_path()).to_polygons(closed_only=False):
                if len(poly) >= 3 and MplPath(poly).contains_points(corners).any():
                    return True
    return False


def _covered(fig, box, renderer, pad=3.0) -> bool:
    box = _grow(box, pad)
    return any(_axes_covered(a, box, renderer) for a in fig.axes)


def _legend_below(ax, spec, renderer):
    """Rebuild the legend of ``ax`` below its tick labels and axis label (outside the axes)."""
    handles, labels, kw = spec
    leg = ax.get_legend()
    if leg is not None:
        leg.remove()
    tight = ax.get_tightbbox(renderer)
    drop_px = max(0.0, ax.bbox.y0 - tight.y0) + renderer.points_to_pixels(4.0)
    fig = ax.figure
    tr = offset_copy(ax.transAxes, fig=fig.get_figure(root=True), x=0.0, y=-drop_px * 72.0 / fig.dpi,
                     units="points")
    limit = max(ax.bbox.width, 0.95 * ax.get_tightbbox(renderer).width)
    for ncol in range(len(labels), 0, -1):
        leg = ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=tr,
                        ncols=ncol, **kw)
        if ncol == 1 or leg.get_window_extent(renderer).width <= limit:
            break
        leg.remove()
    return leg


def _drawn_ticklabels(axis):
    lo, hi = sorted(axis.get_view_interval())
    tol = 1e-9 * max(1.0, abs(lo), abs(hi))
    return [lab for tick in axis.get_major_ticks() + axis.get_minor_ticks() if lo - tol <= tick.get_loc() <= hi + tol
            for lab in (tick.label1, tick.label2) if lab.get_visible() and lab.get_text().strip()]


def _crowded(axis, renderer) -> bool:
    boxes = sorted((lab.get_window_extent(renderer) for lab in _drawn_ticklabels(axis)),
                   key=lambda b: (b.x0, b.y0))
    gap = renderer.points_to_pixels(2.0)
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            if _grow(boxes[i], 0.5 * gap).overlaps(_grow(boxes[j], 0.5 * gap)):
                return True
    return False


def _thin_once(fig, renderer) -> bool:
    """Fewer ticks on every axis whose drawn tick labels touch; True if any changed."""
    changed = False
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if not axis.get_visible() or not _crowded(axis, renderer):
                continue
            loc = axis.get_major_locator()
            n = len(_drawn_ticklabels(axis))
            if not isinstance(axis.get_minor_formatter(), NullFormatter):
                axis.set_minor_formatter(NullFormatter())  # labelled minor ticks go first
                changed = True
            elif isinstance(loc, MaxNLocator):
                loc.set_params(nbins=max(1, n - 2))
                changed = True
            elif isinstance(loc, LogLocator):
                subs = np.atleast_1d(getattr(loc, "_subs", (1.0,)))
                if subs.size > 1:
                    loc.set_params(subs=(1.0,))
                else:
                    loc.set_params(numticks=max(2, n - 1))
                changed = True
    return changed


def _draw(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _root(fig):
    fig = fig.get_figure(root=True)
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    return fig


def thin_ticks(fig, *, rounds: int = 6) -> bool:
    """Fewer major ticks on every axis whose drawn tick labels would touch (after a draw).

    Labelled minor ticks lose their labels first; then a MaxNLocator gets fewer bins,
    and a log axis keeps only its decades (then fewer). Returns whether any axis changed.
    """
    fig = _root(fig)
    thinned = False
    for _ in range(rounds):
        if not _thin_once(fig, _draw(fig)):
            break
        thinned = True
    return thinned


def _signature(fig):
    return tuple((id(ax), len(ax.get_children()), ax.get_legend() is not None) for ax in fig.axes)


def finish(fig):
    """Lay a figure out for print: tick labels that would touch thinned (:func:`thin_ticks`),
    legends placed clear of the data (:func:`place_legends`). Returns the (root) figure.

    :func:`save_figure` calls it again only if the figure changed since.
    """
    fig = _root(fig)
    _reset_legends(fig)
    r = _draw(fig)
    for _ in range(6):
        if not _thin_once(fig, r):
            break
        r = _draw(fig)
    if _place(fig, r):  # some legend went outside, the layout moved: check the ticks again
        r = _draw(fig)
        for _ in range(6):
            if not _thin_once(fig, r):
                break
            r = _draw(fig)
    fig._tapsuite_finished = _signature(fig)
    return fig


def _specs(fig):
    return [(ax, ax._tapsuite_legend) for ax in fig.axes if getattr(ax, "_tapsuite_legend", None)]


def _reset_legends(fig):
    for ax, (h, lab, kw) in _specs(fig):
        old = ax.get_legend()
        if old is not None:
            old.remove()
        ax.legend(h, lab, loc=_CORNERS[0], **kw)


def _place(fig, r) -> bool:
    """Corners first, else below; the figure drawn with the legends in their first corner."""
    below = []
    for ax, spec in _specs(fig):
        leg = ax.get_legend()
        for loc in _CORNERS:
            leg.set_loc(loc)
            if not _covered(fig, leg.get_window_extent(r), r):
                break
        else:
            below.append((ax, spec))
    for ax, spec in below:
        _legend_below(ax, spec, r)
    return bool(below)


def place_legends(fig):
    """Put every legend made by this module where it covers no data (see the module docstring).

    Lays the figure out (a draw), tries the corners of each legend's axes in turn,
    and moves a legend that fits no corner below its axes, outside them; the
    layout engine then makes room for it. Idempotent: each call starts again from
    the corners. Returns the (root) figure.
    """
    fig = _root(fig)
    if _specs(fig):
        _reset_legends(fig)
        if _place(fig, _draw(fig)):
            _draw(fig)
    return fig


# ---------------------------------------------------------------------------- Fig. 1
def _default_taps(T):
    cand = [0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000]
    return sorted({t for t in cand if t < T} | {T})


def plot_histogram_evolution(volumes, taps=None, *, ax=None, amplitude=None, bins="auto", measure="volume",
                             range="robust"):
    """Fig. 1: rho_i(V) for chosen taps i (default: 0, 1, 2, 5, 10, 20, 50, ..., last).

    ``bins``: "auto" (:func:`histogram_edges`: numpy's 'auto' width per tap, median over
    the taps, at most 2 sqrt(n) bins for n replicas), an int or an array of edges.
    ``range``: "robust" (:func:`robust_range` of the values shown), None (the full range)
    or (lo, hi). Values outside the range are counted in the legend; the densities are
    those of all n replicas (off-scale ones included), so their areas are comparable.
    """
    v, _ = clean_ensemble(volumes, amplitude=amplitude)
    T = v.shape[1] - 1
    taps = _default_taps(T) if taps is None else sorted({int(t) for t in taps})
    bad = [t for t in taps if not 0 <= t <= T]
    if bad:
        raise ValueError(f"histogram taps {bad} out of range [0, {T}]")
    data = v[:, taps]
    if range == "robust":
        rng = robust_range(data)
    elif range is None:
        rng = (float(data.min()), float(data.max()))
    else:
        rng = (float(range[0]), float(range[1]))
    if isinstance(bins, str) and bins == "auto":
        edges = histogram_edges([data[:, c] for c in np.arange(len(taps))], rng)
    else:
        edges = np.histogram_bin_edges(data, bins=bins, range=rng)
    ax, owned = _ax(ax)
    cmap = colormaps["viridis"]
    for c, t in enumerate(taps):
        ax.stairs(_density(data[:, c], edges, v.shape[0]), edges, lw=1.3,
                  color=cmap(0.9 * c / max(1, len(taps) - 1)), label=f"i = {t}")
    ax.set_xlim(edges[0], edges[-1])
    ax.set_ylim(0, None)
    sym = _symbol(measure)
    ax.set_xlabel(quantity_label(measure))
    ax.set_ylabel(rf"$\rho_i({sym})$ " + UNIT_DENSITY)
    ax.set_title(("histogram evolution" + (f", {_amp(amplitude)}" if amplitude is not None else "")
                  + f" ({v.shape[0]} replicas, {edges.size - 1} bins)"), fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    note = _off_scale_note(data, rng, sym)
    if note:
        handles.append(Line2D([], [], ls="none", marker="none"))
        labels.append(note)
    _legend(ax, handles, labels, title="tap i")
    if owned:
        finish(ax.figure)
    return ax


# ---------------------------------------------------------------------------- Fig. 2
_KS_KEYS = (r"$\epsilon^*(n, n)$: the critical KS distance", "I(A): the equilibrium step")

def _k_colorbar(fig, axes, K):
    from matplotlib.cm import ScalarMappable
    cb = fig.colorbar(ScalarMappable(norm=Normalize(1, max(K, 2)), cmap=K_CMAP), ax=axes,
                      label="lag k " + UNIT_TAPS, pad=0.01)
    cb.ax.yaxis.set_major_locator(_linear_locator(True))
    return cb


def plot_ks_distances(results, *, ax=None, amplitude=None, colorbar=True, legend=True):
    """Fig. 2 panel: D[rho_i, rho_i+k] vs i coloured by k (black -> yellow), dashed eps*.

    The title carries the verdict, I(A), eps* and n; ``legend=False`` leaves the key of the
    two lines to the caller (:func:`figure_ks_distances` draws one for all panels).
    """
    ax, owned = _ax(ax)
    D, E, K = results.D, results.eps_star, results.K
    i = np.arange(D.shape[0])
    norm = Normalize(1, max(K, 2))
    # one scatter for all k, k = 1 (black) drawn last so it is on top
    kk = np.broadcast_to(np.arange(1, K + 1), D.shape)[:, ::-1].ravel()
    ii = np.broadcast_to(i[:, None], D.shape)[:, ::-1].ravel()
    dd = D[:, ::-1].ravel()
    order = np.argsort(-kk, kind="stable")
    ok = np.isfinite(dd[order]) & (dd[order] > 0)
    ax.scatter(ii[order][ok], dd[order][ok], c=kk[order][ok], cmap=K_CMAP, norm=norm,
               s=4.0 if ok.sum() > 2000 else 9.0, linewidths=0, rasterized=True)
    eps = float(np.nanmax(E)) if np.isfinite(E).any() else float("nan")
    if math.isfinite(eps):
        ax.axhline(eps, ls="--", color="tab:blue", lw=1.2, label=_KS_KEYS[0])
    if results.I is not None:
        ax.axvline(results.I, color="tab:green", lw=1.2, label=_KS_KEYS[1])
    scale = set_scale(ax, "y", np.concatenate([dd[np.isfinite(dd)], [eps] if math.isfinite(eps) else []]))
    if math.isfinite(eps):  # the threshold clear of the frame, not hidden in it
        finite = dd[np.isfinite(dd) & (dd > 0)]
        top = max(eps, float(finite.max()) if finite.size else eps)
        lo = ax.get_ylim()[0]
        ax.set_ylim(lo, top * 1.25 if scale == "log" else top + 0.06 * (top - min(lo, eps)))
    ax.set_xlim(-0.5, max(D.shape[0] - 0.5, 1))
    ax.xaxis.set_major_locator(_linear_locator(True))
    ax.set_xlabel("tap i " + UNIT_TAPS)
    ax.set_ylabel(r"$D[\rho_i, \rho_{i+k}]$ " + UNIT_NONE)
    state = results.verdict or ("converged" if results.converged else "never converges")
    if results.I is not None:
        state += f" at I(A) = {results.I}"
    ax.set_title((f"{_amp(amplitude)}: " if amplitude is not None else "") + state
                 + (rf"  ($\epsilon^*$ = {eps:.3g}, n = {results.n_replicas})" if math.isfinite(eps) else ""),
                 fontsize=9)
    if legend:
        _legend(ax)
    if colorbar:
        _k_colorbar(ax.figure, ax, K)
    if owned:
        finish(ax.figure)
    return ax


# ---------------------------------------------------------------------------- Fig. 3
def _runs(flags):
    """Index runs of consecutive True values."""
    out, cur = [], []
    for j, f in enumerate(flags):
        if f:
            cur.append(j)
        elif cur:
            out.append(cur)
            cur = []
    if cur:
        out.append(cur)
    return out


def plot_invariant(conv_by_amplitude, *, ax=None, measure="volume", volume_ax=None):
    """Fig. 3: the equilibrium step I(A) (red triangles; a monotone PCHIP guide through >= 3
    neighbouring converged amplitudes) and <V>(A) with standard errors (blue).

    <V> goes on ``volume_ax`` when given; with ``ax=None`` a two-panel figure (I above,
    <V> below, sharing A) is made; with only ``ax`` given, on a twin axis of it.
    An amplitude that never converges has only a lower bound, I(A) > T - K (the last tap
    the criterion could test): an upward arrow from that bound, labelled "> n taps". One
    whose test cannot fail is marked "cannot tell". Their <V> (from the last tap only) is
    drawn hollow. Returns the I(A) Axes.
    """
    owned = ax is None
    if owned:
        fig = _new_figure((6.4, 6.0))
        ax, volume_ax = fig.subplots(2, 1, sharex=True)
    twin = volume_ax is None
    amps = sorted(conv_by_amplitude)
    res = [conv_by_amplitude[a] for a in amps]
    conv = [r.I is not None for r in res]
    ia = [a for a, r in zip(amps, res) if r.I is not None]
    iv = [r.I for r in res if r.I is not None]
    red = "tab:red"
    ax.plot(ia, iv, "^", color=red, ms=7, ls="none", label="I(A): equilibrium step")
    for run in _runs(conv):
        xa = [amps[j] for j in run]
        ya = [res[j].I for j in run]
        if len(run) >= 3:
            from scipy.interpolate import PchipInterpolator
            xs = np.linspace(min(xa), max(xa), 200)
            ax.plot(xs, PchipInterpolator(xa, ya)(xs), "-", color=red, lw=1, alpha=0.6)
        elif len(run) == 2:
            ax.plot(xa, ya, "-", color=red, lw=1, alpha=0.6)
    never = [(a, r) for a, r in zip(amps, res) if r.I is None and r.testable]
    untestable = [a for a, r in zip(amps, res) if r.I is None and not r.testable]
    bounds = [max(r.taps - r.K, 0) for _, r in never]
    top = max(iv + bounds + [1])
    arrow = 0.16 * top
    for (a, r), b in zip(never, bounds):  # a lower bound: a bar at T - K and an arrow up from it
        ax.plot([a, a], [b, b + arrow], "-", color=red, lw=1.5)
        ax.plot([a], [b + arrow], "^", color=red, ms=6)
        ax.plot([a], [b], "_", color=red, ms=12, mew=2)
        ax.annotate(f"> {b} taps", (a, b + arrow), xytext=(0, 5), textcoords="offset points",
                    ha="center", va="bottom", fontsize=8, color=red)
    if never:
        ax.plot([], [], ls="none", marker=r"$\uparrow$", ms=10, color=red,
                label="never converges: I(A) > T \u2212 K")
    ax.set_ylim(-0.06 * top, (1.4 if never else 1.15) * top)
    x_data_y_axes = blended_transform_factory(ax.transData, ax.transAxes)
    for a in untestable:
        ax.text(a, 0.5, "cannot tell", transform=x_data_y_axes, rotation=90, ha="center", va="center",
                fontsize=8, color="0.35")
    ax.yaxis.set_major_locator(_linear_locator(True))
    ax.set_ylabel("equilibrium step I(A) " + UNIT_TAPS, color=red if twin else "k")
    vax = ax.twinx() if twin else volume_ax
    blue = "tab:blue"
    sym = _symbol(measure)
    mv = np.array([r.invariant.mean_volume for r in res])
    se = np.array([r.invariant.mean_volume_se for r in res])
    vax.plot(amps, mv, "-", color=blue, lw=1)
    c_idx = [j for j, f in enumerate(conv) if f]
    n_idx = [j for j, f in enumerate(conv) if not f]
    if c_idx:
        vax.errorbar([amps[j] for j in c_idx], mv[c_idx], yerr=se[c_idx], fmt="o", color=blue, capsize=3,
                     label=rf"$\langle {sym}\rangle$ over the taps past I(A)")
    if n_idx:
        vax.errorbar([amps[j] for j in n_idx], mv[n_idx], yerr=se[n_idx], fmt="o", mfc="white", color=blue,
                     capsize=3, label=rf"$\langle {sym}\rangle$ at the last tap (not converged)")
    vax.set_ylabel(rf"invariant $\langle {sym}\rangle$ " + UNIT_VOLUME, color=blue if twin else "k")
    vax.yaxis.set_major_locator(_linear_locator())
    lo = float(np.nanmin(mv - np.nan_to_num(se)))
    hi = float(np.nanmax(mv + np.nan_to_num(se)))
    pad = 0.15 * (hi - lo) if hi > lo else max(abs(hi) * 1e-3, 1e-9)
    vax.set_ylim(lo - pad, hi + pad)
    if len(amps) > 1:
        span = amps[-1] - amps[0]
        ax.set_xlim(amps[0] - 0.08 * span, amps[-1] + 0.08 * span)
    xlabel = "tap amplitude A " + UNIT_AMPLITUDE
    title = r"equilibrium step I(A) and invariant $\langle " + sym + r"\rangle$(A)"
    if twin:
        ax.set_xlabel(xlabel)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = vax.get_legend_handles_labels()
        _legend(ax, h1 + h2, l1 + l2)
    else:
        vax.set_xlabel(xlabel)
        if ax.get_shared_x_axes().joined(ax, vax):
            ax.tick_params(labelbottom=False)
        else:
            ax.set_xlabel(xlabel)
        vax.set_xlim(ax.get_xlim())
        _legend(ax)
        _legend(vax)
    ax.set_title(title, fontsize=10)
    if owned:
        finish(ax.figure)
    return ax


# ---------------------------------------------------------------------------- Fig. 4
def plot_ergodicity(erg_by_amplitude, *, ax=None):
    """Fig. 4: D^A(n) vs n for each amplitude with eps*(n) (black line)."""
    ax, owned = _ax(ax)
    cmap = colormaps["tab10"]
    keys = sorted(erg_by_amplitude, key=lambda x: (x is None, x))
    same_ens = len({erg_by_amplitude[a].n_ensemble for a in keys}) <= 1
    xs, ys = [], []
    for c, a in enumerate(keys):
        r = erg_by_amplitude[a]
        ax.plot(r.n, r.D, "o-", ms=3.5, color=cmap(c % 10),
                label=f"{_amp(a)}: {getattr(r, 'outcome', '') or r.verdict}")
        xs.append(r.n)
        ys.append(r.D)
        if not same_ens:  # eps*(n, n_ens) differs between amplitudes: one curve each
            ax.plot(r.n, r.eps_star, "--", color=cmap(c % 10), lw=1,
                    label=rf"$\epsilon^*(n, {r.n_ensemble})$")
            ys.append(r.eps_star)
    if keys and same_ens:
        n = np.unique(np.concatenate([erg_by_amplitude[a].n for a in keys]))
        r0 = erg_by_amplitude[keys[0]]
        e = np.asarray(eps_star(n, r0.n_ensemble, r0.alpha, r0.c_method), dtype=np.float64).reshape(-1)
        ax.plot(n, e, "-", color="k", lw=1.5, label=rf"$\epsilon^*(n, {r0.n_ensemble})$, $\alpha$ = {r0.alpha:g}")
        ys.append(e)
    if xs:
        set_scale(ax, "x", np.concatenate(xs), integer=True)
        set_scale(ax, "y", np.concatenate(ys))
    ax.set_xlabel("n, uncorrelated trajectory values " + UNIT_NONE)
    ax.set_ylabel(r"$D^A(n)$ " + UNIT_NONE)
    ax.set_title("ergodicity: trajectory against the invariant ensemble", fontsize=10)
    _legend(ax)
    if owned:
        finish(ax.figure)
    return ax


def plot_trajectory_histogram(trajectory, invariant, *, ax=None, burn_in=0, amplitude=None, measure="volume",
                              results=None):
    """The trajectory's histogram (taps past the burn-in) over the invariant ensemble's, on common bins.

    Bins: :func:`histogram_edges` (the wider 'auto' width of the two samples) on the
    :func:`robust_range` of both; off-scale values are counted in the legend.
    ``results`` (an ErgodicityResults) adds tau_int and the uncorrelated count to the label.
    """
    ax, owned = _ax(ax)
    x = np.asarray(trajectory, dtype=np.float64)[int(burn_in):]
    x = x[np.isfinite(x)]
    ens = np.asarray(invariant, dtype=np.float64)
    ens = ens[np.isfinite(ens)]
    both = np.concatenate([x, ens])
    rng = robust_range(both)
    edges = histogram_edges([x, ens], rng, combine="max")
    lab = f"trajectory, {x.size} taps after {int(burn_in)}"
    if results is not None:
        lab += f"\n({results.n_uncorrelated} uncorrelated, " + rf"$\tau_{{int}}$ = {results.tau_int:.3g} taps)"
    ax.stairs(_density(ens, edges, ens.size), edges, fill=True, color="0.6", alpha=0.45, lw=0)
    ax.stairs(_density(ens, edges, ens.size), edges, color="0.25", lw=1.2,
              label=f"ensemble, {ens.size} replicas")
    ax.stairs(_density(x, edges, x.size), edges, color="tab:red", lw=1.5, label=lab)
    ax.set_xlim(edges[0], edges[-1])
    ax.set_ylim(0, None)
    sym = _symbol(measure)
    ax.set_xlabel(quantity_label(measure))
    ax.set_ylabel(rf"$\rho({sym})$ " + UNIT_DENSITY)
    ax.set_title(f"{_amp(amplitude)}: histograms" if amplitude is not None else "histograms", fontsize=9)
    handles, labels = ax.get_legend_handles_labels()
    note = _off_scale_note(both, rng, sym)
    if note:
        handles.append(Line2D([], [], ls="none", marker="none"))
        labels.append(note)
    _legend(ax, handles, labels)
    if owned:
        finish(ax.figure)
    return ax


def plot_trajectory_trace(trajectory, *, ax=None, burn_in=0, invariant=None, amplitude=None, measure="volume",
                          stride=None):
    """V against tap for the long trajectory: the burn-in shaded, the invariant ensemble's mean
    +- one standard deviation as a band, and (``stride``) the uncorrelated subsample's taps marked
    (up to 400 of them). Beyond 2000 taps the raw trace is drawn faint under its means over
    blocks of max(stride, L/300) taps past the burn-in."""
    ax, owned = _ax(ax)
    x = np.asarray(trajectory, dtype=np.float64)
    taps = np.arange(x.size)
    b = int(burn_in)
    if b > 0:
        ax.axvspan(-0.5, b - 0.5, color="0.85", lw=0, label=f"burn-in ({b} taps)", gid=BACKGROUND)
    vals = [x[np.isfinite(x)]]
    if invariant is not None:
        ens = np.asarray(invariant, dtype=np.float64)
        ens = ens[np.isfinite(ens)]
        m, s = float(ens.mean()), float(ens.std(ddof=1)) if ens.size > 1 else 0.0
        ax.axhspan(m - s, m + s, color="0.6", alpha=0.3, lw=0, gid=BACKGROUND)
        ax.axhline(m, color="0.1", lw=1.2, ls="--", label=rf"ensemble mean $\pm$ s.d. ({ens.size})", zorder=4)
        vals.append(np.array([m - s, m + s]))
    long = x.size > 2000
    ax.plot(taps, x, "-", color="tab:red", lw=0.4 if long else 0.7, alpha=0.35 if long else 1.0,
            label="trajectory", rasterized=x.size > 5000)
    if long:  # the raw trace is a band: block means show a drift it would hide
        w = max(int(stride or 1), x.size // 300)
        nb = (x.size - b) // w
        if nb >= 2:
            blocks = x[b:b + nb * w].reshape(nb, w).mean(axis=1)
            ax.plot(b + (np.arange(nb) + 0.5) * w - 0.5, blocks, "-", color="darkred", lw=1.3,
                    label=f"means over {w} taps", zorder=3)
    if stride is not None and stride > 0:
        sub = taps[b::int(stride)]
        if sub.size <= 400:
            ax.plot(sub, x[sub], "o", ms=2.5, color="k", ls="none", label=f"subsample: every {stride} taps")
    rng = robust_range(np.concatenate(vals))
    pad = 0.06 * (rng[1] - rng[0])
    ax.set_ylim(rng[0] - pad, rng[1] + pad)
    ax.set_xlim(-0.5, max(x.size - 0.5, 1))
    ax.xaxis.set_major_locator(_linear_locator(True))
    ax.set_xlabel("tap " + UNIT_TAPS)
    ax.set_ylabel(quantity_label(measure))
    ax.set_title(f"{_amp(amplitude)}: the trajectory tap by tap" if amplitude is not None
                 else "the trajectory tap by tap", fontsize=9)
    handles, labels = ax.get_legend_handles_labels()
    off = _off_scale_note(x, rng, _symbol(measure))
    if off:
        handles.append(Line2D([], [], ls="none", marker="none"))
        labels.append(off)
    _legend(ax, handles, labels)
    if owned:
        finish(ax.figure)
    return ax


def plot_autocorrelation(series, *, ax=None, burn_in=0, window_c=5.0, max_lag=None, amplitude=None):
    """rho(t) of the trajectory past the burn-in, with tau_int and Sokal's window M marked.

    ``series`` is the trajectory (rho, tau_int and M are then computed by
    :func:`analysis.ergodicity.autocorrelation` and :func:`analysis.ergodicity.integrated_time`)
    or an ``ErgodicityResults`` (its own acf, tau_int and window are drawn).
    """
    ax, owned = _ax(ax)
    if isinstance(series, ErgodicityResults):
        rho, tau, M, stride = series.acf, series.tau_int, series.window, series.stride
    else:
        rho = autocorrelation(np.asarray(series, dtype=np.float64)[int(burn_in):])
        tau, M = integrated_time(rho, window_c)
        stride = max(1, int(math.ceil(2.0 * tau)))
    n = rho.size
    L = int(max_lag) if max_lag is not None else int(min(n - 1, max(3 * M, 10 * tau, 20)))
    L = max(1, min(L, n - 1))
    t = np.arange(L + 1)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.plot(t, rho[: L + 1], "-", color="tab:purple", lw=1.3, marker="o" if L <= 60 else None, ms=2.5,
            label=r"$\rho(t)$, %d taps" % n)
    ax.axvline(tau, color="tab:orange", lw=1.5, ls="--", label=rf"$\tau_{{int}}$ = {tau:.3g} taps")
    ax.axvline(M, color="0.3", lw=1, ls=":", label=f"Sokal window M = {M} (stride {stride})")
    ax.set_xlim(0, L)
    lo = float(min(0.0, np.nanmin(rho[: L + 1])))
    ax.set_ylim(lo - 0.05 * (1 - lo), 1.05)
    ax.xaxis.set_major_locator(_linear_locator(True))
    ax.set_xlabel("lag t " + UNIT_TAPS)
    ax.set_ylabel(r"autocorrelation $\rho(t)$ " + UNIT_NONE)
    ax.set_title(f"{_amp(amplitude)}: autocorrelation" if amplitude is not None else "autocorrelation",
                 fontsize=9)
    _legend(ax)
    if owned:
        finish(ax.figure)
    return ax


# ---------------------------------------------------------------------------- Fig. 5
def plot_edwards_histograms(results, *, ax=None, measure="volume"):
    """Fig. 5's upper panel: rho_A1(V) and rho_A2(V) on the test's common bins, the overlap shaded."""
    ax, owned = _ax(ax)
    r = results
    a1, a2 = r.amplitudes
    w = np.diff(r.edges)
    ax.axvspan(r.edges[:-1][r.mask][0], r.edges[1:][r.mask][-1], color="0.92", lw=0, gid=BACKGROUND)
    ax.stairs(r.counts1 / r.counts1.sum() / w, r.edges, color="tab:green", lw=1.3,
              label=f"{'A = ' if a1 is not None else ''}{_pair_amp(a1, 1)} ({int(r.counts1.sum())})")
    ax.stairs(r.counts2 / r.counts2.sum() / w, r.edges, color="tab:gray", lw=1.3,
              label=f"{'A = ' if a2 is not None else ''}{_pair_amp(a2, 2)} ({int(r.counts2.sum())})")
    ax.set_ylim(0, None)
    sym = _symbol(measure)
    ax.set_ylabel(rf"$\rho({sym})$ " + UNIT_DENSITY)
    ax.set_xlabel(quantity_label(measure))
    _legend(ax)
    if owned:
        finish(ax.figure)
    return ax


def plot_edwards(results, *, ax=None, measure="volume", histograms=True, hist_ax=None):
    """Fig. 5 panel: ln(rho_A1/rho_A2) with counting errors and fits.

    The histograms go on their own axes above it (never on a twin axis over the
    points): ``hist_ax`` when given; with ``ax=None`` and ``histograms`` a two-panel
    figure is made. Returns the log-ratio Axes.
    """
    r = results
    a1, a2 = r.amplitudes
    s1, s2 = _pair_amp(a1, 1, tex=True), _pair_amp(a2, 2, tex=True)
    owned = ax is None
    if owned:
        fig = _new_figure((6.4, 5.6) if histograms else (6.4, 4.2))
        if histograms:
            hist_ax, ax = fig.subplots(2, 1, sharex=True, height_ratios=[1, 1.6])
        else:
            ax = fig.add_subplot()
    m = r.mask
    ax.errorbar(r.centres[m], r.y[m], yerr=r.sigma[m], fmt="o", ms=3.5, color="tab:red", capsize=0,
                label=rf"ln($\rho_{{{s1}}}/\rho_{{{s2}}}$), {int(m.sum())} bins")
    x = np.linspace(r.overlap[0], r.overlap[1], 100)
    ax.plot(x, np.polyval(r.linear.coef, x), "-", color="k", lw=1,
            label=(f"linear fit: slope {r.slope:.3g} $\\pm$ {r.slope_err:.2g} " + UNIT_SLOPE
                   + f"\n$\\chi^2$/dof = {r.linear.chi2:.3g}/{r.linear.dof}"))
    if r.local is not None:
        xc = np.linspace(r.crossover[0], r.crossover[1], 50)
        ax.plot(xc, np.polyval(r.local.coef, xc), "--", color="tab:purple", lw=1.2,
                label=f"crossover fit: slope {r.local.slope:.3g} " + UNIT_SLOPE)
    ax.set_xlabel(quantity_label(measure))
    ax.set_ylabel(rf"ln($\rho_{{{s1}}}/\rho_{{{s2}}}$) " + UNIT_NONE)
    pair = f"{_pair_amp(a1, 1)} / {_pair_amp(a2, 2)}"
    title = ("A = " + pair if a1 is not None and a2 is not None else pair) + f": {r.verdict}" + (
        f" (linear fit p = {r.linear.p_value:.2g}, F test of a quadratic term p = {r.f_p_value:.2g})"
        if math.isfinite(r.f_p_value) else f" (linear fit p = {r.linear.p_value:.2g})")
    _legend(ax)
    if histograms and hist_ax is not None:
        plot_edwards_histograms(r, ax=hist_ax, measure=measure)
        hist_ax.set_title(title, fontsize=9)
        if hist_ax.get_shared_x_axes().joined(hist_ax, ax):
            hist_ax.tick_params(labelbottom=False)
            hist_ax.set_xlabel("")
        lo = max(r.overlap[0] - 0.6 * (r.overlap[1] - r.overlap[0]), r.edges[0])
        hi = min(r.overlap[1] + 0.6 * (r.overlap[1] - r.overlap[0]), r.edges[-1])
        c = r.counts1 + r.counts2
        cum = np.cumsum(c) / max(c.sum(), 1)
        lo = min(lo, r.edges[int(np.searchsorted(cum, 0.002))])
        hi = max(hi, r.edges[min(int(np.searchsorted(cum, 0.998)) + 1, r.edges.size - 1)])
        ax.set_xlim(lo, hi)
    else:
        ax.set_title(title, fontsize=9)
    if owned:
        finish(ax.figure)
    return ax


# ---------------------------------------------------------------------------- whole figures
def _grid(n, panel=(5.5, 3.4)):
    cols = 1 if n == 1 else 2
    rows = int(np.ceil(n / cols))
    fig = _new_figure((panel[0] * cols, panel[1] * rows))
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n)]
    return fig, axes


def figure_histogram_evolution(volumes, taps=None, *, amplitude=None, measure="volume", bins="auto",
                               range="robust"):
    fig = _new_figure((7.4, 4.2))
    plot_histogram_evolution(volumes, taps, ax=fig.add_subplot(), amplitude=amplitude, measure=measure,
                             bins=bins, range=range)
    return finish(fig)


def figure_ks_distances(conv_by_amplitude):
    """Fig. 2: one panel per amplitude, one colour bar for the lag k when every panel has the same K."""
    amps = sorted(conv_by_amplitude)
    fig, axes = _grid(len(amps), panel=(5.6, 3.6))
    ks = {conv_by_amplitude[a].K for a in amps}
    shared = len(ks) == 1
    for a, ax in zip(amps, axes):
        plot_ks_distances(conv_by_amplitude[a], ax=ax, amplitude=a, colorbar=not shared, legend=False)
    keys = {}
    for ax in axes:  # one key for every panel, below them all (outside every axes)
        for h, lab in zip(*ax.get_legend_handles_labels()):
            keys.setdefault(lab, h)
    if keys:
        fig.legend(list(keys.values()), list(keys), loc="outside lower center", ncols=len(keys), fontsize=8)
    if shared and axes:
        _k_colorbar(fig, axes, ks.pop())
    return finish(fig)


def figure_invariant(conv_by_amplitude, *, measure="volume"):
    """Fig. 3: I(A) above <V>(A), sharing the amplitude axis (no twin axes over each other's points)."""
    fig = _new_figure((6.4, 6.0))
    ax, vax = fig.subplots(2, 1, sharex=True)
    plot_invariant(conv_by_amplitude, ax=ax, volume_ax=vax, measure=measure)
    return finish(fig)


def _trajectory_row(axes, a, r, trajectory, invariant, measure):
    plot_trajectory_histogram(trajectory, invariant, ax=axes[0], burn_in=r.burn_in, amplitude=a,
                              measure=measure, results=r)
    plot_trajectory_trace(trajectory, ax=axes[1], burn_in=r.burn_in, invariant=invariant, amplitude=a,
                          measure=measure, stride=r.stride)
    plot_autocorrelation(r, ax=axes[2], amplitude=a)


def figure_trajectories(erg_by_amplitude, trajectories, invariants, *, measure="volume"):
    """One row per amplitude with a trajectory: its histogram over the ensemble's, V(tap) and rho(t).

    ``trajectories[A]``: the whole trajectory (burn-in included; the results' burn_in
    is shaded); ``invariants[A]``: the invariant ensemble sample it was tested against.
    """
    keys = [a for a in sorted(erg_by_amplitude, key=lambda x: (x is None, x)) if a in trajectories]
    fig = _new_figure((14.0, 3.6 * max(1, len(keys))))
    if not keys:
        return fig
    axes = fig.subplots(len(keys), 3, squeeze=False)
    for row, a in zip(axes, keys):
        _trajectory_row(row, a, erg_by_amplitude[a], trajectories[a], invariants[a], measure)
    return finish(fig)


def figure_ergodicity(erg_by_amplitude, *, trajectories=None, invariants=None, measure="volume"):
    """Fig. 4: D^A(n) against eps*(n).

    With ``trajectories`` and ``invariants`` ({A: array}, as for :func:`figure_trajectories`)
    the figure also shows, one row per amplitude, the trajectory's histogram over the
    ensemble's, the trajectory tap by tap, and its autocorrelation with tau_int marked.
    """
    keys = [a for a in sorted(erg_by_amplitude, key=lambda x: (x is None, x))
            if trajectories is not None and invariants is not None and a in trajectories and a in invariants]
    if not keys:
        fig = _new_figure((7.4, 4.4))
        plot_ergodicity(erg_by_amplitude, ax=fig.add_subplot())
        return finish(fig)
    fig = _new_figure((14.0, 4.4 + 3.6 * len(keys)))
    top, bottom = fig.subfigures(2, 1, height_ratios=[4.4, 3.6 * len(keys)])
    gs = top.add_gridspec(1, 4)
    plot_ergodicity(erg_by_amplitude, ax=top.add_subplot(gs[0, 1:3]))
    axes = bottom.subplots(len(keys), 3, squeeze=False)
    for row, a in zip(axes, keys):
        _trajectory_row(row, a, erg_by_amplitude[a], trajectories[a], invariants[a], measure)
    return finish(fig)


def figure_edwards(edwards_list, *, measure="volume"):
    """Fig. 5: per pair of amplitudes, the two histograms above the log ratio and its fits."""
    n = len(edwards_list)
    cols = 1 if n == 1 else 2
    rows = int(np.ceil(n / cols))
    fig = _new_figure((6.4 * cols, 5.8 * rows))
    subs = np.atleast_1d(fig.subfigures(rows, cols, squeeze=False).ravel())
    for r, sf in zip(edwards_list, subs):
        hist_ax, ax = sf.subplots(2, 1, sharex=True, height_ratios=[1, 1.6])
        plot_edwards(r, ax=ax, hist_ax=hist_ax, measure=measure)
    return finish(fig)


def save_figure(fig, outdir, name, *, dpi=110) -> dict:
    """Write ``name.png`` and ``name.svg`` under ``outdir``; returns {"png": path, "svg": path}.

    The figure is finished first (:func:`finish`) unless it has not changed since, so a
    figure assembled from ``plot_*`` panels is saved with its ticks thinned and its
    legends clear of the data.
    """
    fig = _root(fig)
    if getattr(fig, "_tapsuite_finished", None) != _signature(fig):
        finish(fig)
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for ext in ("png", "svg"):
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=dpi)
        paths[ext] = p
    return paths


def plot(analysis, *, ax=None, **kw):
    """The figure panel of a run analysis class: :class:`~analysis.convergence.Convergence`
    (Fig. 2, :func:`plot_ks_distances`), :class:`~analysis.ergodicity.Ergodicity` (Fig. 4,
    :func:`plot_ergodicity`) or :class:`~analysis.edwards.EdwardsTest` (:func:`plot_edwards`).

    The classes compute; this module draws them (figures is a leaf: nothing of the
    analysis imports it).
    """
    if getattr(analysis, "results", None) is None:
        raise ValueError(f"{type(analysis).__name__} has no results to plot: call run() first")
    if isinstance(analysis, Convergence):
        return plot_ks_distances(analysis.results, ax=ax, amplitude=analysis.amplitude, **kw)
    if isinstance(analysis, Ergodicity):
        return plot_ergodicity({analysis.amplitude: analysis.results}, ax=ax, **kw)
    if isinstance(analysis, EdwardsTest):
        return plot_edwards(analysis.results, ax=ax, **kw)
    raise TypeError(f"no figure for {type(analysis).__name__}; plot Convergence, Ergodicity or EdwardsTest")
