"""The report's figures: what they draw, checked on the artists (not on pixels)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from drogue.angles import AngleSeries
from drogue.report.figures import Trace, angles_figure, tracking_quality, tracks_on_frame
from drogue.tracking.status import Status


def _track(n: int, status: np.ndarray) -> pd.DataFrame:
    t = 46826.0 + np.arange(n) / 200
    return pd.DataFrame(
        {
            "bet_s": t,
            "u_px": 900 + np.arange(n),
            "v_px": 500.0 + 0 * t,
            "sigma_px": 0.1 + 0 * t,
            "score": 0.9 + 0 * t,
            "psr": 6.0 + 0 * t,
            "fb_error_px": np.nan,
            "status": status,
        }
    )


def test_tracks_on_the_frame_are_the_measured_samples_only(camera):
    status = np.full(50, Status.TRACKED)
    status[10:20] = Status.COASTED  # a prediction, not a measurement
    status[20:25] = Status.LOST
    status[25] = Status.REACQUIRED
    fig = tracks_on_frame(camera, None, {"chute1": _track(50, status)}, "tracks")
    from matplotlib.collections import PathCollection

    drawn = [c for c in fig.axes[0].collections if type(c) is PathCollection]  # the scatter (not the contours, not the arrows)
    assert len(drawn) == 1 and drawn[0].get_offsets().shape[0] == 50 - 15
    assert "principal point" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_quality_shades_the_spans_a_vent_was_not_measured():
    status = np.full(60, Status.TRACKED)
    status[10:20] = Status.LOST
    status[40:45] = Status.COASTED
    fig = tracking_quality({"chute1": _track(60, status)}, "quality")
    spans = [p for p in fig.axes[0].patches]  # axvspan polygons on the first panel
    assert len(spans) == 2


def test_an_aligned_trace_is_drawn_at_its_own_samples_moved_by_its_lag_and_bias():
    t = 46826.0 + np.arange(0, 2, 0.1)
    series = AngleSeries(t, np.zeros((0, t.size)), np.zeros((0, t.size)), (), "table", 20 + 0 * t, 5 + 0 * t, "table")
    trace = Trace(series, "table", "#1f77b4", "points", {"pitch": (0.05, 7.0), "yaw": (0.12, -1.0)})
    fig = angles_figure([trace], "aligned", span_s=(t[0], t[-1]))
    (pitch_line,), (yaw_line,) = fig.axes[0].get_lines(), fig.axes[1].get_lines()
    np.testing.assert_allclose(pitch_line.get_xdata(), t + 0.05)
    np.testing.assert_allclose(pitch_line.get_ydata(), 27.0)
    np.testing.assert_allclose(yaw_line.get_xdata(), t + 0.12)
    np.testing.assert_allclose(yaw_line.get_ydata(), 4.0)


def test_the_canopy_figure_draws_range_size_and_tilt_only_where_the_canopy_was_measured():
    from drogue.report.figures import canopy_state

    n = 40
    status = np.zeros(n, dtype=int)
    status[10:15] = 2  # not measured
    table = pd.DataFrame(
        {
            "bet_s": 46826.0 + np.arange(n) / 200,
            "range_m": 31.5 + 0.01 * np.arange(n),
            "range_sigma_m": np.full(n, 0.02),
            "angular_diameter_deg": np.full(n, 8.5),
            "tilt_deg": np.full(n, 12.0),
            "status": status,
        }
    )
    fig = canopy_state({"chute1": table}, "canopy")
    assert [ax.get_ylabel() for ax in fig.axes] == ["range, m", "angular diameter, deg", "axis tilt from the line of sight, deg"]
    line = fig.axes[0].get_lines()[0]
    drawn = np.asarray(line.get_ydata(), dtype=float)
    assert np.isnan(drawn[10:15]).all() and np.isfinite(np.delete(drawn, range(10, 15))).all()
    assert len(fig.axes[0].collections) == 1  # the +-2 sigma band
    # a simulation's predicted range beside it, dashed in the chute's colour; a chute it does not name is not drawn
    sim = pd.DataFrame({"bet_s": table.bet_s, "chute1_range_m": np.full(n, 31.0), "chute9_range_m": np.full(n, 30.0)})
    fig = canopy_state({"chute1": table}, "canopy", [("two_body", sim)], (46826.0, 46826.2))
    lines = fig.axes[0].get_lines()
    assert len(lines) == 2 and lines[1].get_linestyle() == "--" and lines[1].get_label() == "two_body: chute1"
    assert lines[1].get_color() == lines[0].get_color() and fig.axes[0].get_xlim() == (46826.0, 46826.2)
