"""The figures a referee would sign (analysis.figures): units on every axis, tick labels that do
not print over each other, legends that cover no data, a Fig. 1 range one far outlier does not
stretch, and the trajectory panels of Fig. 4 drawn from the analysis' own autocorrelation.

Every check reads the drawn figure (after ``fig.canvas.draw()``), in display coordinates, with
code of its own: nothing here asks analysis.figures whether it did its job.
"""

import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.transforms import Bbox

from analysis import figures as F
from analysis.convergence import Convergence
from analysis.edwards import EdwardsTest
from analysis.ergodicity import Ergodicity, autocorrelation
from tiny_scene import ar1

UNIT = re.compile(r"\[[^\]]+\]\s*$")


_ar = ar1


def _ensemble(rng, R, T, base, amp, tau, drift=0.0, sd=6.0, phi=0.7):
    i = np.arange(T + 1)
    # the spread narrows from 3 sd at tap 0 to sd: the narrowing Fig. 1 exists to show
    width = sd * (1 + 2 * np.exp(-i / max(tau, 1e-9)))
    return base + amp * np.exp(-i / tau) + drift * (i - T / 2) + width * _ar(rng, (R, T + 1), phi)


@pytest.fixture(scope="module")
def many():
    """300 replicas x 50 taps at three amplitudes (7.5 drifts: never converges), two long
    trajectories (6.0 offset from its ensemble: nonergodic), Edwards pairs."""
    rng = np.random.default_rng(7)
    K = 15
    ens = {6.0: _ensemble(rng, 300, 50, 1812, 40, 5), 7.5: _ensemble(rng, 300, 50, 1815, 0, 1, drift=0.15),
           8.0: _ensemble(rng, 300, 50, 1816, 40, 3)}
    conv = {a: Convergence(v, K=K, n_particles=1000, amplitude=a).run().results for a, v in ens.items()}
    traj = {6.0: 1816 + 6 * _ar(rng, (1200,), 0.8), 8.0: 1816 + 6 * _ar(rng, (1200,), 0.8)}
    erg = {a: Ergodicity(x, conv[a].invariant.samples, burn_in=20, amplitude=a).run().results
           for a, x in traj.items()}
    edw = [EdwardsTest(conv[a1].invariant.samples, conv[a2].invariant.samples, amplitudes=(a1, a2),
                       min_count=10).run().results for a1, a2 in ((6.0, 8.0), (7.5, 8.0))]
    return dict(ens=ens, conv=conv, traj=traj, erg=erg, edw=edw)


@pytest.fixture(scope="module")
def few():
    """64 replicas x 20 taps, one sphere on top of one bed (V = 152 among V ~ 120), an
    amplitude whose test cannot fail (3 replicas), and a short trajectory whose n ladder
    is 10..14 (the log axis whose tick labels used to print over each other)."""
    rng = np.random.default_rng(11)
    v = 120 + 3 * np.exp(-np.arange(21) / 4) + (0.4 + 1.2 * np.exp(-np.arange(21) / 4)) * rng.normal(size=(64, 21))
    v[17, 10] = 152.0
    w = 121 + 0.5 * rng.normal(size=(3, 21))
    conv = {4.0: Convergence(v, K=5, amplitude=4.0).run().results,
            6.0: Convergence(w, K=5, amplitude=6.0).run().results}
    traj = {4.0: 120.2 + 0.4 * rng.normal(size=33)}
    erg = {4.0: Ergodicity(traj[4.0], conv[4.0].invariant.samples, burn_in=5, amplitude=4.0).run().results}
    return dict(v=v, conv=conv, traj=traj, erg=erg)


def _figures(d):
    inv = {a: d["conv"][a].invariant.samples for a in d["erg"]}
    amp = sorted(d["conv"])[0]
    ens = d["ens"][amp] if "ens" in d else d["v"]
    figs = {
        "fig1": F.figure_histogram_evolution(ens, amplitude=amp),
        "fig2": F.figure_ks_distances(d["conv"]),
        "fig3": F.figure_invariant(d["conv"]),
        "fig4": F.figure_ergodicity(d["erg"]),
        "fig4_trajectories": F.figure_ergodicity(d["erg"], trajectories=d["traj"], invariants=inv),
    }
    if d.get("edw"):
        figs["fig5"] = F.figure_edwards(d["edw"])
    return figs


@pytest.fixture(scope="module")
def all_figures(many, few):
    out = {}
    for tag, d in (("many", many), ("few", few)):
        for name, fig in _figures(d).items():
            out[f"{tag}-{name}"] = fig
    return out


def _renderer(fig):
    """Draw the figure (once: the checks do not change it; a test that does clears ``_checked``)."""
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    if not getattr(fig, "_checked", False):
        fig.canvas.draw()
        fig._checked = True
    return fig.canvas.get_renderer()


def _drawn_ticklabels(axis):
    """The tick labels actually drawn (major and minor): visible, non-empty, at a tick inside the view."""
    lo, hi = sorted(axis.get_view_interval())
    tol = 1e-9 * max(1.0, abs(lo), abs(hi))
    out = []
    for tick in axis.get_major_ticks() + axis.get_minor_ticks():
        if not lo - tol <= tick.get_loc() <= hi + tol:
            continue
        for lab in (tick.label1, tick.label2):
            if lab.get_visible() and lab.get_text().strip():
                out.append(lab)
    return out


def _shrink(b, d=0.5):
    return Bbox.from_extents(b.x0 + d, b.y0 + d, b.x1 - d, b.y1 - d)


def _densify(xy, step=1.0):
    """Points every ``step`` pixels along a polyline (display coordinates), NaN breaks dropped."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return xy
    p0, p1 = xy[:-1], xy[1:]
    ok = np.isfinite(p0).all(1) & np.isfinite(p1).all(1)
    p0, p1 = p0[ok], p1[ok]
    n = np.maximum(1, np.ceil(np.hypot(*(p1 - p0).T) / step)).astype(int)
    t = np.concatenate([np.arange(k) / k for k in n]) if len(n) else np.empty(0)
    rep0, rep1 = np.repeat(p0, n, axis=0), np.repeat(p1, n, axis=0)
    return np.vstack([rep0 + (rep1 - rep0) * t[:, None], xy[-1:]])


def _data_points(ax):
    """Display coordinates of everything plotted in ``ax`` that is data: line vertices and the
    lines between them, markers, scatter points, error bars, histogram steps (patch outlines),
    restricted to the axes' area (what is drawn). Shaded background bands are not data."""
    pts = []
    for ln in ax.lines:
        if not ln.get_visible() or len(ln.get_xdata()) == 0:
            continue
        xy = ln.get_transform().transform(ln.get_xydata())
        pts.append(_densify(xy) if ln.get_linestyle() not in ("None", "none", "", " ") else xy)
    for c in ax.collections:
        if not c.get_visible():
            continue
        if type(c).__name__ == "PathCollection":
            pts.append(c.get_offset_transform().transform(c.get_offsets()))
        else:
            for p in c.get_paths():
                pts.append(_densify(c.get_transform().transform(p.vertices)))
    for p in ax.patches:
        if p.get_visible() and p.get_gid() != F.BACKGROUND:
            pts.append(_densify(p.get_transform().transform(p.get_path().vertices)))
    if not pts:
        return np.empty((0, 2))
    xy = np.vstack([np.asarray(p, dtype=float).reshape(-1, 2) for p in pts])
    xy = xy[np.isfinite(xy).all(1)]
    b = ax.bbox
    inside = (xy[:, 0] >= b.x0) & (xy[:, 0] <= b.x1) & (xy[:, 1] >= b.y0) & (xy[:, 1] <= b.y1)
    return xy[inside]


def _legends(fig):
    legs = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    return legs + list(fig.legends)


# ---------------------------------------------------------------------------- the checks
def assert_units(fig):
    """Every axis that shows tick labels has a label ending in a unit in brackets."""
    _renderer(fig)
    for ax in fig.axes:
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            if not axis.get_visible() or not _drawn_ticklabels(axis):
                continue
            label = axis.get_label().get_text()
            assert UNIT.search(label), f"{name} axis of {ax.get_title()!r} has no unit: label {label!r}"


def assert_ticklabels_apart(fig):
    """No two drawn tick labels of the figure overlap (any axes, any axis)."""
    _renderer(fig)
    boxes = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_visible():
                boxes += [(lab.get_text(), _shrink(lab.get_window_extent())) for lab in _drawn_ticklabels(axis)]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not boxes[i][1].overlaps(boxes[j][1]), \
                f"tick labels {boxes[i][0]!r} and {boxes[j][0]!r} overlap"


def assert_legends_clear(fig):
    """No legend's box contains a plotted data point of any axes of the figure."""
    r = _renderer(fig)
    for leg in _legends(fig):
        box = leg.get_window_extent(r)
        for ax in fig.axes:
            xy = _data_points(ax)
            inside = (xy[:, 0] > box.x0) & (xy[:, 0] < box.x1) & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1)
            assert not inside.any(), (
                f"legend {[t.get_text() for t in leg.get_texts()][:2]} covers {int(inside.sum())} data "
                f"point(s) of axes {ax.get_title()!r}, e.g. {xy[inside][0]}")


@pytest.mark.parametrize("check", [assert_units, assert_ticklabels_apart, assert_legends_clear])
def test_every_figure(all_figures, check):
    for name, fig in all_figures.items():
        try:
            check(fig)
        except AssertionError as exc:
            raise AssertionError(f"{name}: {exc}") from None


def test_checks_can_fail():
    """The three checks catch what they are for, on figures made badly on purpose."""
    from matplotlib.figure import Figure
    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(np.linspace(0, 9, 200), np.linspace(0, 9, 200), "o", ms=2, label="data")
    ax.legend(loc="center")
    ax.set_xlabel("V")
    with pytest.raises(AssertionError, match="no unit"):
        assert_units(fig)
    with pytest.raises(AssertionError, match="covers"):
        assert_legends_clear(fig)
    ax.set_xscale("log")
    ax.set_xlim(10, 14)  # the old Fig. 4: minor tick labels over less than a decade
    ax.xaxis.set_minor_formatter(lambda x, _: f"{x:.6f}")
    fig._checked = False
    with pytest.raises(AssertionError, match="overlap"):
        assert_ticklabels_apart(fig)


# ---------------------------------------------------------------------------- Fig. 1
def _legend_texts(fig):
    return [t.get_text() for leg in _legends(fig) for t in leg.get_texts()]


def test_fig1_range_leaves_out_one_far_outlier_and_counts_it(few):
    fig = F.figure_histogram_evolution(few["v"], amplitude=4.0)
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert hi < 130 and lo > 110, (lo, hi)  # not stretched to 152
    taps = F._default_taps(20)
    shown = few["v"][:, taps]
    assert ((shown < lo) | (shown > hi)).sum() == 1
    notes = [t for t in _legend_texts(fig) if "off the axis" in t]
    assert len(notes) == 1 and re.match(r"off the axis: 1 of %d values\b" % shown.size, notes[0]), notes
    assert "152" in notes[0]
    # bins for the data: far fewer than 60 for 64 replicas
    (steps,) = {len(p.get_data().values) for p in ax.patches}
    assert 5 <= steps <= 16


def test_fig1_without_outliers_has_no_note_and_full_range(many):
    fig = F.figure_histogram_evolution(many["ens"][8.0], [0, 5, 50], amplitude=8.0)
    assert not [t for t in _legend_texts(fig) if "off the axis" in t]
    shown = many["ens"][8.0][:, [0, 5, 50]]
    lo, hi = fig.axes[0].get_xlim()
    assert lo <= shown.min() + 1e-9 or ((shown < lo).sum() + (shown > hi).sum()) == 0


def test_robust_range_and_bins():
    rng = np.random.default_rng(0)
    x = rng.normal(size=64)
    lo, hi = F.robust_range(np.append(x, 40.0))
    assert hi < 5 and lo >= x.min()
    assert F.robust_range(x) == (x.min(), x.max())  # no outlier: the whole sample
    assert len(F.histogram_edges([x], (x.min(), x.max()))) - 1 <= 16
    assert len(F.histogram_edges([rng.normal(size=100000)], (-4, 4))) - 1 <= 120


# ---------------------------------------------------------------------------- scales
def test_log_only_over_a_decade(many, few):
    fig = F.figure_ergodicity(few["erg"])
    assert fig.axes[0].get_xscale() == "linear"  # n = 10..14
    fig2 = F.figure_ks_distances(many["conv"])
    assert fig2.axes[0].get_yscale() == "log"  # D from ~1 to ~0.03
    from matplotlib.figure import Figure
    ax = Figure().add_subplot()
    assert F.set_scale(ax, "y", [0.05, 0.3]) == "linear" and F.set_scale(ax, "y", [0.01, 0.5]) == "log"


# ---------------------------------------------------------------------------- Fig. 3
def test_fig3_never_converges_is_a_labelled_lower_bound(many, few):
    fig = F.figure_invariant(many["conv"])
    r = many["conv"][7.5]
    assert not r.converged and r.testable
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert f"> {r.taps - r.K} taps" in texts
    ax = fig.axes[0]
    # no I(A) marker drawn at 7.5 other than the bound's own arrow (nothing that reads as I = a value)
    at = [ln for ln in ax.lines if ln.get_marker() == "^" and 7.5 in np.asarray(ln.get_xdata())]
    assert all(float(np.asarray(ln.get_ydata())[list(ln.get_xdata()).index(7.5)]) > r.taps - r.K for ln in at)
    fig_few = F.figure_invariant(few["conv"])
    assert "cannot tell" in [t.get_text() for ax in fig_few.axes for t in ax.texts]


# ---------------------------------------------------------------------------- Fig. 4
def test_fig4_trajectory_panels(many):
    inv = {a: many["conv"][a].invariant.samples for a in many["erg"]}
    fig = F.figure_ergodicity(many["erg"], trajectories=many["traj"], invariants=inv)
    titles = [ax.get_title() for ax in fig.axes]
    for a in many["erg"]:
        assert f"A = {a:g}: histograms" in titles
        assert f"A = {a:g}: the trajectory tap by tap" in titles
        ax = fig.axes[titles.index(f"A = {a:g}: autocorrelation")]
        r = many["erg"][a]
        rho = autocorrelation(many["traj"][a][r.burn_in:])  # the analysis' own function
        (acf,) = [ln for ln in ax.lines if ln.get_label().startswith(r"$\rho(t)$")]
        t = np.asarray(acf.get_xdata()).astype(int)
        np.testing.assert_allclose(acf.get_ydata(), rho[t])
        assert any(np.allclose(ln.get_xdata(), r.tau_int) and "tau_{int}" in ln.get_label() for ln in ax.lines)
        # the overlay: the trajectory's histogram and the ensemble's on the same axes
        hx = fig.axes[titles.index(f"A = {a:g}: histograms")]
        labels = [p.get_label() for p in hx.patches]
        assert any(lab.startswith("trajectory") for lab in labels) and any(lab.startswith("ensemble") for lab in labels)


def test_report_figure_4_has_the_trajectory_panels(tmp_path):
    from analysis.io import VolumeData
    from analysis.report import write_figures
    rng = np.random.default_rng(5)
    d = VolumeData(source="f", measure="volume", amplitudes=[1.0],
                   ensembles={1.0: 50 + _ar(rng, (100, 12), 0.5)}, trajectories={1.0: 50 + _ar(rng, (300,), 0.5)})
    paths = write_figures(d, tmp_path, K=3)
    assert paths["fig4_ergodicity"]["png"].stat().st_size > 0
    # the call site passes the trajectory and the ensemble: the figure has the trajectory row
    from matplotlib.image import imread
    h, w = imread(paths["fig4_ergodicity"]["png"]).shape[:2]
    assert h > 1.5 * 4.4 * 110 and w > 12 * 110  # 14 x (4.4 + 3.6) inches at 110 dpi, not the lone panel


def test_save_figure_places_legends_of_a_figure_built_from_panels(many, tmp_path):
    fig = F._new_figure((6, 4))
    ax = fig.add_subplot()
    F.plot_edwards(many["edw"][0], ax=ax, histograms=False)
    leg = ax.get_legend()
    leg.set_loc("center")  # somebody else's choice: over the points
    leg.set_bbox_to_anchor(None)
    F.save_figure(fig, tmp_path, "edw")
    fig._checked = False
    assert_legends_clear(fig)
    assert (tmp_path / "edw.png").stat().st_size > 0


def test_figures_plot_draws_the_analysis_classes(many):
    """figures.plot of Convergence, Ergodicity, EdwardsTest (with no amplitudes given) makes
    their own figures, which keep the same rules."""
    rng = np.random.default_rng(2)
    c = Convergence(many["ens"][8.0], K=15, amplitude=8.0).run()
    e = Ergodicity(many["traj"][8.0], c.results.invariant.samples, burn_in=20).run()
    t = EdwardsTest(100 + rng.normal(size=2000), 100.3 + rng.normal(size=2000)).run()
    for ax in (F.plot(c), F.plot(e), F.plot(t)):
        for check in (assert_units, assert_ticklabels_apart, assert_legends_clear):
            check(ax.figure)
    assert F.plot(t).figure.axes[0].get_title().startswith("A1 / A2: ")


def test_fig2_threshold_line_is_inside_the_frame(few):
    """eps* drawn at the very edge of the axes hides in the frame (it did for D_max < eps*)."""
    import dataclasses
    v = 100 + np.random.default_rng(6).normal(size=(10, 21))  # n = 10: eps* = 0.729
    c = Convergence(v, K=5).run().results
    D = c.D.copy()  # distances from 0.1 to 0.7, as in the validation study's A = 4.5 (edmd.h5)
    D[np.isfinite(D)] = np.clip(D[np.isfinite(D)], 0.1, 0.7)
    D[3, 0] = 0.1
    c = dataclasses.replace(c, D=D)
    fig = F.figure_ks_distances({4.5: c, **few["conv"]})
    r = _renderer(fig)
    for ax in fig.axes[:-1]:  # the last axes is the colour bar
        (eps,) = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
        y = eps.get_transform().transform([[0, eps.get_ydata()[0]]])[0, 1]
        assert ax.bbox.y0 + 3 < y < ax.bbox.y1 - 3, (ax.get_title(), y, ax.bbox)
    del r
