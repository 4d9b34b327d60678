"""The report's figures: plain functions from records to matplotlib figures (no file I/O).

Each returns a :class:`matplotlib.figure.Figure` built with the object-oriented API (no
pyplot state), so figures can be made in any thread or process and saved as PNG, SVG
and PDF pages by :mod:`drogue.report.document`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import FuncFormatter
from numpy.typing import NDArray

from drogue.angles import AngleSeries
from drogue.camera import Camera, pixels_to_undistorted_pixels
from drogue.timebase import format_clock
from drogue.tracking.status import MEASURED, Status

# One colour per meaning, in every figure (docs/report.md): a colour names a source, a chute or the corrected
# model, never two of them.
#: Colours of the other sources (simulations, tables), in the order they are given: ``drogue run`` gives the
#: scenario as given first (blue) and as identified second (purple), which the identification's and the
#: diagnosis's figures draw in the same colours.
PALETTE = ("#1f77b4", "#9467bd", "#bcbd22", "#e377c2", "#7f7f7f", "#aec7e8")
TRACKED_COLOUR = "#000000"
MANUAL_COLOUR = "#ff7f0e"
#: The synthetic film's truth, when given: grey and dashed, under the others.
TRUTH_COLOUR = "#555555"
#: The model with the diagnosed effects added.
CORRECTED_COLOUR = "#2ca02c"
#: Per-chute colours (tracks on the frame, quality panels, the canopies' state): no source's.
CHUTE_COLOURS = ("#17becf", "#8c564b", "#d62728", "#ff9896")
#: The scenario as given and as identified (the first two sources' colours).
GIVEN_COLOUR, IDENTIFIED_COLOUR = PALETTE[0], PALETTE[1]


@dataclass(frozen=True)
class Trace:
    """One series as a figure draws it.

    Attributes
    ----------
    series : AngleSeries
    label : str
    colour : str
    style : str
        "line" (a dense series), "points" (sparse: manual clicks, a published table),
        "dashed" (a synthetic film's truth).
    shifts : dict of str to (float, float), optional
        Per axis (lag s, bias deg): the series drawn aligned on another.
    clip_s : (float, float), optional
        The BET range drawn, seconds of day (an aligned series: the range it was aligned on).
    sigma : dict of str to ndarray, optional
        Per axis, each sample's standard uncertainty, deg: drawn as a +-2 sigma band (the tracked run's).
    """

    series: AngleSeries
    label: str
    colour: str
    style: str = "line"
    shifts: dict[str, tuple[float, float]] | None = None
    clip_s: tuple[float, float] | None = None
    sigma: dict[str, NDArray[np.float64]] | None = None

    def points(self, axis: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """BET and angle of one axis, moved by its ``shifts[axis]`` = (lag s, bias deg) when given:
        a series aligned on another is drawn at (t + lag, value + bias), its own samples, not resampled,
        and only within ``clip_s`` (the BET range it was aligned on) when given."""
        t, values = self.series.bet_s, self.series.axis(axis)
        if self.shifts and axis in self.shifts:
            lag, bias = self.shifts[axis]
            t, values = t + lag, values + bias
        if self.clip_s is not None:
            inside = (t >= self.clip_s[0] - 1e-9) & (t <= self.clip_s[1] + 1e-9)
            t, values = t[inside], values[inside]
        return t, values


def _bet_axis(ax, label: bool = True) -> None:
    """BET as HH:MM:SS.ss on the x axis (labelled on the bottom panel only)."""
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: format_clock(round(x, 2))[:-1]))
    if label:
        ax.set_xlabel("BET (HH:MM:SS)")
    ax.grid(True, alpha=0.3)


def _finish_panels(axes, title: str, span_s: tuple[float, float] | None) -> None:
    """Stacked panels against BET: the span shown, the title on top, the top panel's legend under the bottom
    one, as part of that axes' layout (a page that lays the figure out again, the PDF's with a title and a
    caption around it, keeps the legend clear of everything else)."""
    if span_s is not None:
        margin = 0.02 * (span_s[1] - span_s[0])
        axes[0].set_xlim(span_s[0] - margin, span_s[1] + margin)
    axes[0].set_title(title)
    handles, labels = axes[0].get_legend_handles_labels()
    ncols = 2 if max(map(len, labels), default=0) < 55 else 1
    axes[-1].legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncols=ncols, fontsize=8, frameon=False)


def _draw(ax, trace: Trace, axis: str) -> None:
    t, values = trace.points(axis)
    if trace.sigma is not None and axis in trace.sigma and trace.shifts is None and trace.clip_s is None:
        sigma = np.asarray(trace.sigma[axis], float)
        ax.fill_between(t, values - 2 * sigma, values + 2 * sigma, color=trace.colour, alpha=0.25, lw=0, label=f"{trace.label} +-2 sigma")
    if trace.style == "points":
        ax.plot(t, values, "o", ms=3.5, color=trace.colour, label=trace.label, mfc="none")
    elif trace.style == "dashed":
        ax.plot(t, values, "--", lw=1.1, color=trace.colour, label=trace.label)
    else:
        ax.plot(t, values, "-", lw=1.4 if trace.colour == TRACKED_COLOUR else 1.2, color=trace.colour, label=trace.label)


def angles_figure(
    traces: list[Trace], title: str, band: pd.DataFrame | None = None, band_label: str = "", span_s: tuple[float, float] | None = None
) -> Figure:
    """Effective drogue pitch and yaw against BET, every trace overlaid (the paper's figures 7-11).

    Parameters
    ----------
    traces : list of Trace
        Drawn in order (the tracked run first, so the others are drawn over it).
    band : DataFrame, optional
        A Monte Carlo's ``bet_s``, ``pitch_deg_p5``, ``pitch_deg_p95``, ``yaw_deg_p5``,
        ``yaw_deg_p95`` (and ``*_p50``): drawn as a shaded 5-95 % band under the traces.
    span_s : (float, float), optional
        The BET range shown (default: everything drawn), seconds of day.
    """
    fig = Figure(figsize=(10, 6.8), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for ax, axis, name in zip(axes, ("pitch", "yaw"), ("pitch φ", "yaw ξ")):
        if band is not None:
            ax.fill_between(band.bet_s, band[f"{axis}_deg_p5"], band[f"{axis}_deg_p95"], color="0.8", label=f"{band_label} 5-95 %")
            ax.plot(band.bet_s, band[f"{axis}_deg_p50"], "--", color="0.45", lw=1.0, label=f"{band_label} median")
        for trace in traces:
            _draw(ax, trace, axis)
        ax.set_ylabel(f"drogue {name}, deg")
        _bet_axis(ax, label=axis == "yaw")
    _finish_panels(axes, title, span_s)
    return fig


def residuals_figure(
    residuals: list[tuple[str, str, str, NDArray, NDArray, NDArray]],
    band: tuple[NDArray, NDArray, NDArray] | None,
    title: str,
    span_s: tuple[float, float] | None = None,
) -> Figure:
    """Measured minus each source after its alignment, per axis against BET, over the tracked run's +-2 sigma.

    Parameters
    ----------
    residuals : list of (label, colour, style, bet_s, pitch_deg, yaw_deg)
        Each source's residual (measured - aligned source), deg; style "line" or "points".
    band : (bet_s, sigma_pitch_deg, sigma_yaw_deg), optional
        The tracked run's standard uncertainty per sample, drawn as a +-2 sigma band about zero.
    """
    fig = Figure(figsize=(10, 5.8), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for k, (ax, axis) in enumerate(zip(axes, ("pitch", "yaw"))):
        if band is not None:
            t, sigma = band[0], band[1 + k]
            ax.fill_between(t, -2 * sigma, 2 * sigma, color="0.7", lw=0, label="tracked +-2 sigma")
        ax.axhline(0, color="0.4", lw=0.8)
        for label, colour, style, t, pitch, yaw in residuals:
            values = pitch if axis == "pitch" else yaw
            if style == "points":
                ax.plot(t, values, "o", ms=3.5, mfc="none", color=colour, label=label)
            else:
                ax.plot(t, values, "-", lw=1.1, color=colour, label=label)
        ax.set_ylabel(f"{axis}: measured - source, deg", fontsize=9)
        _bet_axis(ax, label=axis == "yaw")
    _finish_panels(axes, title, span_s)
    return fig


def tracks_on_frame(camera: Camera, image: NDArray[np.uint8] | None, tracks: dict[str, pd.DataFrame], title: str, frame_label: str = "") -> Figure:
    """The vents' tracks on a frame of the film, over the lens distortion field (the paper's figure 6).

    Parameters
    ----------
    camera : Camera
        The film's calibration (its distortion field is drawn).
    image : ndarray (h, w, 3) or (h, w), optional
        A stored frame (any scale of the film's size), shown dimmed under the tracks.
    tracks : dict of chute name to DataFrame
        ``u_px``, ``v_px`` (distorted film pixels) and ``status`` per frame; the measured
        samples (tracked, re-acquired) are drawn, one colour per chute (a coasted or lost
        vent's position is a prediction, not a measurement).
    frame_label : str
        Which frame lies underneath ("frame 200, BET 13:00:27.245"), said in the legend.
    """
    w, h = camera.width_px, camera.height_px
    tracks = {name: table[np.isin(table.status.to_numpy(), MEASURED)] for name, table in tracks.items()}
    # the figure's shape follows the frame's (with room for the labels and the legend): no blank band
    fig = Figure(figsize=(11, 10.25 * h / w + 0.85), layout="constrained")
    ax = fig.subplots()
    extent = (-0.5, w - 0.5, h - 0.5, -0.5)
    if image is not None:
        shown = image[..., ::-1] if image.ndim == 3 else np.repeat(image[..., None], 3, axis=-1)  # BGR -> RGB
        # dimmed toward white once here, drawn opaque: no alpha compositing in each of the three formats
        shown = (255 - 0.45 * (255 - shown.astype(np.float32))).astype(np.uint8)
        ax.imshow(shown, extent=extent, interpolation="nearest")
        if frame_label:
            ax.plot([], [], "s", color="0.75", label=f"underneath: {frame_label}")
    # the distortion field: how far each film pixel lies from its ideal (pinhole) place
    gu, gv = np.meshgrid(np.linspace(0, w - 1, 49), np.linspace(0, h - 1, 28))
    grid = np.stack([gu, gv], axis=-1)
    shift = pixels_to_undistorted_pixels(camera, grid) - grid
    magnitude = np.hypot(shift[..., 0], shift[..., 1])
    levels = [lv for lv in (1, 2, 5, 10, 20, 30, 40, 60) if lv < magnitude.max()]
    contours = ax.contour(gu, gv, magnitude, levels=levels, colors="#555555", linewidths=0.7)
    ax.clabel(contours, fmt="%g px", fontsize=7)
    step = (slice(None, None, 4), slice(None, None, 4))
    ax.quiver(gu[step], gv[step], shift[..., 0][step], -shift[..., 1][step], color="#777777", angles="xy", scale_units="xy", scale=0.25, width=0.0015)
    ax.plot([camera.cx_px], [camera.cy_px], "+", color="k", ms=12, mew=1.5, label="principal point")
    for c, (name, table) in enumerate(tracks.items()):
        colour = CHUTE_COLOURS[c % len(CHUTE_COLOURS)]
        ax.scatter(table.u_px, table.v_px, color=colour, s=6, linewidths=0, label=f"{name}: {len(table)} measured frames")
        first = table[["u_px", "v_px"]].dropna()
        if len(first):
            u, v = first.iloc[0]
            ax.annotate(
                f"{name} (start)",
                (u, v),
                xytext=(8, -8),
                textcoords="offset points",
                fontsize=8,
                color=colour,
                bbox={"boxstyle": "round", "fc": "white", "ec": colour, "alpha": 0.9},
            )
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u, film pixels")
    ax.set_ylabel("v, film pixels")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="lower right")
    return fig


def _spans(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Index ranges [a, b] of the True runs of a mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1))


def tracking_quality(tracks: dict[str, pd.DataFrame], title: str, lost_codes: tuple[int, ...] = (Status.COASTED, Status.LOST)) -> Figure:
    """Tracking quality against BET: peak score, vent uncertainty, peak-to-sidelobe ratio and
    forward-backward drift per chute, with the spans a vent was not measured shaded.

    Parameters
    ----------
    tracks : dict of chute name to DataFrame
        ``bet_s``, ``score``, ``sigma_px``, ``psr``, ``status``, ``fb_error_px`` per frame.
    lost_codes : tuple of int
        Status codes that are not measurements (coasted 1, lost 2).
    """
    fig = Figure(figsize=(10, 8.5), layout="constrained")
    axes = fig.subplots(5, 1, sharex=True, height_ratios=[1, 1, 1, 1, 0.6])
    panels = (
        ("score", "peak score (NCC)", False),
        ("sigma_px", "uncertainty, px", True),
        ("psr", "peak-to-sidelobe", False),
        ("fb_error_px", "forward-backward, px", False),
    )
    for c, (name, table) in enumerate(tracks.items()):
        colour = CHUTE_COLOURS[c % len(CHUTE_COLOURS)]
        t = table.bet_s.to_numpy()
        for ax, (column, label, log) in zip(axes, panels):
            values = table[column].to_numpy(dtype=float)
            style = "." if column == "fb_error_px" else "-"
            ax.plot(t, values, style, color=colour, lw=0.9, ms=2.5, label=name)
            ax.set_ylabel(label, fontsize=8)
            if log and np.isfinite(values).any() and np.nanmin(values) > 0:
                ax.set_yscale("log")
        status = table.status.to_numpy()
        axes[-1].step(t, status + 0.08 * c, where="mid", color=colour, lw=1.0, label=name)
        not_measured = np.isin(status, lost_codes)
        for a, b in _spans(not_measured):
            for ax in axes:
                ax.axvspan(t[a], t[min(b + 1, t.size - 1)], color=colour, alpha=0.12, lw=0)
    axes[-1].set_yticks([0, 1, 2, 3], ["tracked", "coasted", "lost", "re-acquired"], fontsize=7)
    axes[-1].set_ylabel("status", fontsize=8)
    for ax in axes:
        _bet_axis(ax, label=ax is axes[-1])
    axes[0].legend(fontsize=8, loc="lower left")
    axes[0].set_title(title)
    return fig


def canopy_state(
    tables: dict[str, pd.DataFrame], title: str, predicted: list[tuple[str, pd.DataFrame]] = (), span_s: tuple[float, float] | None = None
) -> Figure:
    """The canopies' own state against BET (``track --canopy``): range with its +-2 sigma band, angular diameter and
    the axis's tilt from the line of sight, per chute; frames not measured are left out (no line across them).

    Parameters
    ----------
    tables : dict of chute name to DataFrame
        The ``/canopy/<chute>`` tables: ``bet_s``, ``range_m``, ``range_sigma_m``, ``angular_diameter_deg``,
        ``tilt_deg``, ``status`` (2: not measured) per frame.
    predicted : list of (label, DataFrame)
        Simulations' ``/sim/canopy`` tables (``bet_s``, ``<chute>_range_m``): each one's range drawn dashed beside
        the measured one, in the chute's colour.
    span_s : (float, float), optional
        The BET span shown (the film's), s.
    """
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for c, (name, table) in enumerate(tables.items()):
        colour = CHUTE_COLOURS[c % len(CHUTE_COLOURS)]
        t = table.bet_s.to_numpy(dtype=float)
        measured = table.status.to_numpy(dtype=int) != 2
        for ax, column, label in (
            (axes[0], "range_m", "range, m"),
            (axes[1], "angular_diameter_deg", "angular diameter, deg"),
            (axes[2], "tilt_deg", "axis tilt from the line of sight, deg"),
        ):
            values = np.where(measured, table[column].to_numpy(dtype=float), np.nan)
            ax.plot(t, values, "-", color=colour, lw=0.9, label=name)
            ax.set_ylabel(label, fontsize=8)
        band = 2 * np.where(measured, table.range_sigma_m.to_numpy(dtype=float), np.nan)
        ranges = np.where(measured, table.range_m.to_numpy(dtype=float), np.nan)
        axes[0].fill_between(t, ranges - band, ranges + band, color=colour, alpha=0.2, lw=0)
        for k, (label, sim) in enumerate(predicted):
            if f"{name}_range_m" in sim.columns:
                style = ("--", ":", "-.")[k % 3]
                axes[0].plot(sim.bet_s, sim[f"{name}_range_m"], style, color=colour, lw=1.0, label=f"{label}: {name}")
    for ax in axes:
        _bet_axis(ax, label=ax is axes[-1])
        if span_s is not None:
            ax.set_xlim(*span_s)
    axes[0].legend(fontsize=8, loc="lower left")
    axes[0].set_title(title)
    return fig


def gap_map(bet_s: NDArray, residual: dict[str, NDArray], windows: list, title: str, reference_colour: str = IDENTIFIED_COLOUR) -> Figure:
    """The gap, axis by time: each axis' residual (after the comparison's bias and lag) as a colour strip
    against BET, with the windows where it concentrates outlined.

    Parameters
    ----------
    bet_s : ndarray (N,)
    residual : dict of axis to ndarray (N,)
        Deg; NaN where left out.
    windows : list of Window
    reference_colour : str
        The colour of what the residual is against (the identified scenario's, by default).
    """
    fig = Figure(figsize=(10, 3.6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True, height_ratios=[1, 2])
    values = np.vstack([residual[a] for a in ("pitch", "yaw")])
    limit = float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 1.0
    t = np.asarray(bet_s, float)
    edges = np.concatenate([[t[0]], 0.5 * (t[1:] + t[:-1]), [t[-1]]]) if t.size > 1 else np.array([t[0] - 0.5, t[0] + 0.5])
    mesh = axes[0].pcolormesh(edges, [0, 1, 2], values, cmap="RdBu_r", vmin=-limit, vmax=limit, shading="flat")
    axes[0].set_yticks([0.5, 1.5], ["pitch", "yaw"])
    fig.colorbar(mesh, ax=axes[0], label="residual, deg", shrink=0.9)
    for axis, style in (("pitch", "-"), ("yaw", "--")):  # the residual against the reference, in its colour
        axes[1].plot(t, residual[axis], style, lw=1.0, color=reference_colour, label=axis)
    for w in windows:
        row = 0 if w.axis == "pitch" else 1
        axes[0].add_patch(Rectangle((w.t_start_s, row), w.t_end_s - w.t_start_s, 1, fill=False, ec="k", lw=1.5))
        axes[1].axvspan(w.t_start_s, w.t_end_s, color="0.85", lw=0)
    axes[1].axhline(0, color="0.5", lw=0.8)
    axes[1].set_ylabel("residual, deg")
    axes[1].legend(fontsize=8, loc="upper right")
    for ax in axes:
        _bet_axis(ax, label=ax is axes[-1])
    axes[0].set_title(title)
    return fig


def correction_overlay(
    bet_s: NDArray,
    measured: tuple[NDArray, NDArray],
    reference: tuple[NDArray, NDArray],
    corrected: tuple[NDArray, NDArray] | None,
    title: str,
    corrected_label: str = "",
    colours: tuple[str, str] = (GIVEN_COLOUR, IDENTIFIED_COLOUR),
    labels: tuple[str, str] = ("reference", "corrected"),
) -> Figure:
    """Measured, reference and the reference corrected (identified, or with the selected effects), per axis, and
    the residuals before and after the correction beneath; ``colours`` and ``labels`` those of the reference and
    the corrected one."""
    fig = Figure(figsize=(10, 7.2), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True, height_ratios=[2, 1, 2, 1])
    for k, name in enumerate(("pitch", "yaw")):
        ax, res = axes[2 * k], axes[2 * k + 1]
        ax.plot(bet_s, measured[k], "-", color=TRACKED_COLOUR, lw=1.3, label="measured")
        ax.plot(bet_s, reference[k], "--", color=colours[0], lw=1.1, label=labels[0])
        res.plot(bet_s, measured[k] - reference[k], "-", color=colours[0], lw=1.0, label=f"measured minus {labels[0]}")
        if corrected is not None:
            ax.plot(bet_s, corrected[k], "-", color=colours[1], lw=1.1, label=f"{labels[1]}: {corrected_label}" if corrected_label else labels[1])
            res.plot(bet_s, measured[k] - corrected[k], "-", color=colours[1], lw=1.0, label=f"measured minus {labels[1]}")
        ax.set_ylabel(f"{name}, deg")
        res.set_ylabel("residual, deg", fontsize=8)
        res.axhline(0, color="0.5", lw=0.8)
        for a in (ax, res):
            _bet_axis(a, label=a is axes[-1])
    axes[0].set_title(title)
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    return fig
