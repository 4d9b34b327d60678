"""Scoring shared by the tracking benchmarks: tracked vent pixels against the synthetic truth.

Standalone (numpy and pandas only) so the OpenCV-peer benchmark can use it from its own environment.
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def score_chute(truth: pd.DataFrame, chute: str, u: np.ndarray, v: np.ndarray, other: str) -> dict:
    """Errors of one chute's track (NaN = not reported) against the truth (image position: projection + weave).

    An identity swap is a reported sample nearer the other chute's vent than its own.
    """
    tu = truth[f"{chute}_u_px"].to_numpy() + truth.weave_dx_px.to_numpy()
    tv = truth[f"{chute}_v_px"].to_numpy() + truth.weave_dy_px.to_numpy()
    ou = truth[f"{other}_u_px"].to_numpy() + truth.weave_dx_px.to_numpy()
    ov = truth[f"{other}_v_px"].to_numpy() + truth.weave_dy_px.to_numpy()
    visible = truth[f"{chute}_vent_in_frame"].to_numpy() & ~truth[f"{chute}_occluded"].to_numpy()
    reported = np.isfinite(u) & np.isfinite(v)
    error = np.hypot(u - tu, v - tv)
    to_other = np.hypot(u - ou, v - ov)
    ok = reported & visible
    return {
        "visible_frames": int(visible.sum()),
        "reported_visible": int(ok.sum()),
        "reported_while_out_of_view": int((reported & ~visible).sum()),
        "rms_px": float(np.sqrt(np.mean(error[ok] ** 2))) if ok.any() else None,
        "max_px": float(np.max(error[ok])) if ok.any() else None,
        "median_px": float(np.median(error[ok])) if ok.any() else None,
        "identity_swaps": int((reported & (to_other < error)).sum()),
    }
