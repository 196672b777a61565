"""Figures: library functions that take data and return a matplotlib Figure (Agg, no screen)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection, PathCollection  # noqa: E402
from matplotlib.font_manager import FontProperties  # noqa: E402
from matplotlib.textpath import TextPath  # noqa: E402
from matplotlib.transforms import Affine2D  # noqa: E402

from .io.atomic import write_atomic  # noqa: E402


def monte_carlo_figure(results):
    """Interval plot of position and attitude error per configuration (paper Figs. 14 and 15).

    ``results``: ConfigResult list (one per configuration and method). Boxes span the runs'
    quartiles, whiskers 5-95 %; the dot is the mean, the cross the paper's Table 4 value.
    """
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), layout="constrained")
    names = list(dict.fromkeys(r.name for r in results))
    methods = list(dict.fromkeys(r.method for r in results))
    x = np.arange(len(names))
    width = 0.8 / len(methods)
    for ax, attr, k, unit in (
        (axes[0], "e_s", 0, "position error e_s (m)"),
        (axes[1], "e_o", 1, "attitude error e_o (deg)"),
    ):
        for i, m in enumerate(methods):
            rows = [next(r for r in results if r.name == n and r.method == m) for n in names]
            pos = x - 0.4 + width * (i + 0.5)
            data = [getattr(r, attr) for r in rows]
            bp = ax.boxplot(
                data,
                positions=pos,
                whis=(5, 95),
                widths=width * 0.8,
                showfliers=False,
                patch_artist=True,
            )
            for patch in bp["boxes"]:
                patch.set_facecolor(f"C{i}")
                patch.set_alpha(0.35)
            ax.plot(
                pos,
                [d.mean() for d in data],
                "o",
                color=f"C{i}",
                label=f"arraycal, {m} method (mean)",
            )
        paper = [next(r for r in results if r.name == n).paper for n in names]
        ax.plot(
            x,
            [p[k] if p else np.nan for p in paper],
            "x",
            color="C3",
            ms=10,
            mew=2,
            label="paper Table 4",
        )
        ax.set_xticks(x, names)
        ax.set_ylabel(unit)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    n = len(results[0].e_s) if results else 0
    fig.suptitle(
        f"Monte Carlo errors per configuration ({n} runs each, same data for every method)"
    )
    return fig


def save_figure(fig, path, dpi=110):
    """Save a figure as PNG atomically and close it."""
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    finally:
        plt.close(fig)


STATUS_COLOURS = {"ok": "C2", "weak": "C1", "unobservable": "C3", "failed": "k"}


def _plan_view(ax, title, outside=False):
    """Equal-aspect east/north axes with grid, legend and title; ``outside`` puts the legend
    right of the axes (where "best" would search every artist for a free corner: slow)."""
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(alpha=0.3)
    if outside:
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    else:
        ax.legend(fontsize=8, loc="best")
    ax.set_title(title)


def _draw_area(ax, area):
    """The survey area's boundary and its keep-out zones (a ``geometry.SurveyArea``)."""
    if area is None:
        return
    if area.boundary is not None:
        ax.plot(*area.boundary.exterior.xy, "-", color="k", lw=1, label="survey area")
    for i, (k, name) in enumerate(zip(area.keep_outs, area.names)):
        ax.fill(*k.exterior.xy, color="C3", alpha=0.25, label="keep-out" if i == 0 else None)
        ax.annotate(name, (k.centroid.x, k.centroid.y), fontsize=7, ha="center", color="C3")


def survey_map(passes, solution, layout=None, *, ellipse_scale=None, area=None):
    """Plan view: survey area and keep-out zones (if given), coil-on tracks, nominal and solved
    sensor positions, 2-sigma horizontal error ellipses (magnified, the factor stated), coloured
    by status. Returns a Figure. A few artists whatever the array's size: one line per pass
    (tracks thinned to a point per metre or so), one marker set and one line collection of
    ellipses per status, the labels one collection of their glyphs (``labels``)."""
    fig, ax = plt.subplots(figsize=(8.5, 7), layout="constrained")
    _draw_area(ax, area)
    for p in passes:
        on = p.nav.current_A != 0
        xy = np.where(on[:, None], p.nav.pose[:, :2], np.nan)
        ax.plot(*_thin_track(xy).T, "-", color="0.6", lw=0.8)
    ax.plot([], [], "-", color="0.6", label="coil-on track")
    ok = [s for s in solution.sensors if np.all(np.isfinite(s.cov[:2, :2]))]
    if ellipse_scale is None:
        worst = max((np.sqrt(np.linalg.eigvalsh(s.cov[:2, :2]).max()) for s in ok), default=1.0)
        span = np.ptp(np.concatenate([p.nav.pose[:, :2] for p in passes]), axis=0).max()
        ellipse_scale = float(10 ** np.floor(np.log10(max(0.02 * span / max(worst, 1e-9), 1))))
    t = np.linspace(0, 2 * np.pi, 60)
    circle = np.vstack([np.cos(t), np.sin(t)])
    for status in list(STATUS_COLOURS) + sorted(
        {s.status for s in solution.sensors} - set(STATUS_COLOURS)
    ):
        colour = STATUS_COLOURS.get(status, "k")
        mine = [s for s in solution.sensors if s.status == status]
        xy = np.array([s.pose[:2] for s in mine if np.all(np.isfinite(s.pose[:2]))])
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "o", color=colour, ms=5, label=status)
        elif mine:
            ax.plot([], [], "o", color=colour, label=status)
        rings = []
        for s in mine:
            if s in ok:
                vals, vecs = np.linalg.eigh(s.cov[:2, :2])
                ring = vecs @ (2 * np.sqrt(np.maximum(vals, 0))[:, None] * circle)
                rings.append((s.pose[:2, None] + ellipse_scale * ring).T)
        if rings:
            ax.add_collection(LineCollection(rings, colors=colour, linewidths=1))
    named = [s for s in solution.sensors if np.all(np.isfinite(s.pose[:2]))]
    labels(ax, [s.sensor_id for s in named], [s.pose[:2] for s in named])
    if layout is not None:
        ax.plot(layout.pose[:, 0], layout.pose[:, 1], "+", color="C0", ms=8, label="nominal")
    _plan_view(
        ax,
        f"Solved sensors, 2-sigma horizontal ellipses magnified x{ellipse_scale:g}",
        outside=True,
    )
    return fig


def labels(ax, names, xy, *, size_pt=7, offset_pt=(3, 3)):
    """Text ``names`` at data positions ``xy`` (n, 2), ``offset_pt`` above right of each, as
    one collection of the glyphs' outlines: 400 sensors' labels drawn in 0.1 s, against 1 s
    as 400 annotations (each laid out and rendered as a text of its own)."""
    if not len(names):
        return None
    font = FontProperties(size=size_pt)
    glyphs = PathCollection(
        [TextPath(offset_pt, str(n), prop=font) for n in names],
        offsets=np.asarray(xy, float),
        offset_transform=ax.transData,
        facecolors="k",
        edgecolors="none",
    )
    glyphs.set_transform(Affine2D().scale(1 / 72) + ax.figure.dpi_scale_trans)  # points
    glyphs.set_in_layout(False)  # inside the axes: the layout need not measure them
    glyphs.set_clip_on(False)  # a label by the axes' edge runs over it, as a text does
    ax.add_collection(glyphs, autolim=False)
    return glyphs


def _thin_track(xy, spacing_m=1.0):
    """The points (n, 2) of a track (NaN rows break it) at least ``spacing_m`` apart along
    it, with every break and end kept: the same line, drawn from fewer vertices."""
    gap = ~np.all(np.isfinite(xy), axis=1)
    step = np.r_[np.inf, np.hypot(*np.diff(np.where(gap[:, None], 0.0, xy), axis=0).T)]
    keep = gap | np.r_[gap[1:], True] | np.r_[True, gap[:-1]]
    along = np.cumsum(np.where(gap, 0.0, np.minimum(step, 1e9)))
    keep |= np.r_[True, np.diff(np.floor(along / spacing_m)) > 0]
    return xy[keep]


def plan_map(plan, layout, area=None):
    """Plan view of a survey plan: area, keep-out zones, lines in sailing order with their
    transits, and the sensors coloured by predicted 3-D position sigma; a follow-up plan shows
    the sigma before (the data already gathered) and after its lines side by side."""
    panels = [("before the follow-up", plan.before)] if plan.before is not None else []
    panels.append((f"after the {plan.kind} lines", plan.prediction))
    fig, axes = plt.subplots(
        1, len(panels), figsize=(7.5 * len(panels), 7), layout="constrained", squeeze=False
    )
    target = plan.settings.target_position_m
    values = np.concatenate([p.sigma_position_m for _, p in panels])
    finite = values[np.isfinite(values)]
    vmax = max(float(finite.max()) if finite.size else target, 2 * target)
    norm = matplotlib.colors.LogNorm(vmin=min(target / 4, vmax / 10), vmax=vmax)
    for ax, (title, pred) in zip(axes[0], panels):
        _draw_area(ax, area)
        for i, w in enumerate(plan.transits):
            ax.plot(w[:, 0], w[:, 1], ":", color="0.5", lw=0.8, label="transit" if i == 0 else None)
        for ln in plan.lines:
            (x0, y0), (x1, y1) = ln.start, ln.end
            ax.annotate(
                "", (x1, y1), (x0, y0), arrowprops={"arrowstyle": "->", "color": "C0", "lw": 1.2}
            )
            ax.annotate(ln.track_id, (x0, y0), fontsize=7, color="C0")
        ax.plot([], [], "-", color="C0", label="coil-on line")
        sp = pred.sigma_position_m
        miss = ~pred.meets(plan.settings.target)
        xy = plan.poses if plan.poses is not None else layout.pose
        sc = ax.scatter(
            xy[:, 0],
            xy[:, 1],
            c=np.where(np.isfinite(sp), sp, vmax),
            cmap="viridis",
            norm=norm,
            s=40,
            edgecolors=np.where(miss, "C3", "none"),
            linewidths=1.5,
            zorder=3,
        )
        ax.scatter([], [], s=40, facecolors="none", edgecolors="C3", label="misses the target")
        _plan_view(ax, f"predicted 3-D position sigma, {title}: {int(miss.sum())} miss")
    bar = fig.colorbar(sc, ax=axes[0].tolist(), label=f"sigma position (m); target {target} m")
    ticks = sigma_ticks(norm.vmin, norm.vmax, target)
    bar.ax.minorticks_off()
    bar.set_ticks(ticks, labels=[f"{v:g}" + (" target" if v == target else "") for v in ticks])
    fig.suptitle(
        f"{plan.kind} plan: {len(plan.lines)} lines, {plan.coil_on_length_m:.0f} m coil-on, "
        f"{plan.sailing_time_s / 60:.1f} min sailing"
    )
    return fig


def sigma_ticks(vmin, vmax, target):
    """Readable ticks for a logarithmic colour bar from ``vmin`` to ``vmax``: the 1-2-3-5 series
    inside it, with ``target`` among them (a 1-2-3-5 value too close to it is left out)."""
    decades = np.arange(np.floor(np.log10(vmin)), np.ceil(np.log10(vmax)) + 1)
    series = [m * 10**d for d in decades for m in (1, 2, 3, 5)]
    ticks = [float(f"{v:.3g}") for v in series if vmin <= v <= vmax]
    ticks = [v for v in ticks if abs(np.log10(v / target)) > 0.12] + [target]
    return sorted(ticks)


def sensor_fit_figure(fits, *, sensor_id, status, rms_nT, samples):
    """Measured against modelled field of one sensor (``fits``: ``estimate.Fit`` per pass), per
    axis along time, and the residuals below; the coil-on windows (runs of fitted samples) are
    shaded. One column per pass. The model is drawn over the measured dots (a dark line with a
    white edge), so that it shows where the dots are dense; ``status``, ``rms_nT`` (nT) and
    ``samples`` go into the title."""
    from matplotlib import patheffects

    fits = fits or []
    n = max(len(fits), 1)
    fig, axes = plt.subplots(
        2, n, figsize=(7 * n, 5.5), layout="constrained", squeeze=False, sharex="col"
    )
    edge = [patheffects.withStroke(linewidth=2.2, foreground="white")]
    for j, fit in enumerate(fits):
        top, bottom = axes[0, j], axes[1, j]
        t = fit.time_s - fit.time_s[0]
        dt = np.median(np.diff(t)) if t.size > 1 else 1.0
        breaks = np.flatnonzero(np.diff(t) > 3 * dt)
        starts, ends = np.r_[0, breaks + 1], np.r_[breaks, t.size - 1]
        for a, b in zip(starts, ends):
            for ax in (top, bottom):
                ax.axvspan(t[a], t[b], color="C2", alpha=0.08, lw=0)
        for i, axis in enumerate("xyz"):
            m, p = fit.measured_nT[:, i], fit.modelled_nT[:, i]
            gap = np.r_[np.diff(t) > 3 * dt, False]
            line = np.where(gap, np.nan, p)  # no line across coil-off gaps
            top.plot(t, m, ".", ms=2.5, color=f"C{i}", alpha=0.5, zorder=2, rasterized=True)
            top.plot(
                t,
                line,
                "-",
                lw=0.9,
                color=_darker(f"C{i}"),
                zorder=3,
                path_effects=edge,
                label=f"b{axis}",
            )
            bottom.plot(t, m - p, ".", ms=2, color=f"C{i}")
        top.set_title(f"pass {fit.pass_name}")
        top.set_ylabel("field (nT): light dots measured,\ndark lines model")
        bottom.set_ylabel("measured - model (nT)")
        bottom.set_xlabel("time from the first fitted sample (s); shaded: coil-on windows")
        top.legend(fontsize=8, loc="upper right")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    fig.suptitle(
        f"sensor {sensor_id}: {status}, residual rms {rms_nT:.3f} nT over {samples} samples"
    )
    return fig


def _darker(colour, factor=0.6):
    """``colour`` with its RGB scaled by ``factor`` (darker for factor < 1)."""
    r, g, b = matplotlib.colors.to_rgb(colour)
    return (r * factor, g * factor, b * factor)


def study_figure(result, most=15):
    """A study (``arraycal.study.StudyResult``): predicted sigma against the Monte Carlo spread,
    3-D position (m) and largest attitude angle (deg), one dot per sensor (filled where the plan
    predicts the target met), the target dashed and the diagonal dotted; and the ``most``
    sensors most likely to miss, their p_meet with its Wilson interval."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), layout="constrained")
    s = result.sensors
    pm = np.array([x.predicted_meets for x in s], bool)
    for ax, pred, spread, target, unit in (
        (axes[0], "predicted_sigma_position_m", "spread_position_m", "position_m", "m"),
        (axes[1], "predicted_sigma_attitude_deg", "spread_attitude_deg", "attitude_deg", "deg"),
    ):
        x = np.array([getattr(v, pred) for v in s], float)
        y = np.array([getattr(v, spread) for v in s], float)
        ax.plot(x[pm], y[pm], "o", color="C0", label="predicted to meet")
        ax.plot(x[~pm], y[~pm], "o", mfc="none", color="C3", label="predicted to miss")
        top = np.nanmax(np.concatenate([x, y, [getattr(result.target, target)]])) * 1.1
        ax.plot([0, top], [0, top], ":", color="0.4", label="spread = prediction")
        ax.axvline(getattr(result.target, target), ls="--", color="0.6")
        ax.axhline(getattr(result.target, target), ls="--", color="0.6", label="target")
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.set_xlabel(f"plan's predicted 1-sigma ({unit})")
        ax.set_ylabel(f"Monte Carlo RMS error ({unit})")
        ax.grid(alpha=0.3)
    axes[0].set_title("3-D position")
    axes[1].set_title("largest attitude angle")
    axes[0].legend(fontsize=8)
    worst = result.most_likely_to_miss(most)[::-1]
    p = np.array([w.p_meet for w in worst])
    lo = np.clip(p - np.array([w.p_meet_interval[0] for w in worst]), 0, None)
    hi = np.clip(np.array([w.p_meet_interval[1] for w in worst]) - p, 0, None)
    colours = ["C0" if w.predicted_meets else "C3" for w in worst]
    rows = np.arange(len(worst))
    axes[2].barh(rows, p, xerr=[lo, hi], color=colours, alpha=0.7)
    axes[2].scatter(p, rows, c=colours, marker="D", s=18, zorder=3)
    axes[2].set_yticks(rows, [w.sensor_id for w in worst])
    axes[2].set_xlim(0, 1)
    axes[2].set_xlabel("p_meet (95 % Wilson interval)")
    axes[2].set_title("sensors most likely to miss (red: predicted to miss)")
    axes[2].grid(alpha=0.3, axis="x")
    lo_all, hi_all = result.p_all_meet_interval
    fig.suptitle(
        f"{result.runs} runs: every sensor meets the target in {100 * result.p_all_meet:.0f} % "
        f"({100 * lo_all:.0f}-{100 * hi_all:.0f} %); the plan predicts "
        f"{result.predicted_meeting} of {len(s)} to meet it"
    )
    return fig
