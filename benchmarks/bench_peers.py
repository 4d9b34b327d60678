"""OpenCV's own trackers (CSRT, KCF) on a synthetic film, scored like drogue's tracker.

Runs in its own environment, because opencv-contrib and drogue's opencv-python-headless
cannot share one:

    python -m venv /tmp/peers && /tmp/peers/bin/pip install opencv-contrib-python-headless pandas
    /tmp/peers/bin/python benchmarks/bench_peers.py FILM.mov FILM.truth.csv

Each chute gets its own tracker, started on a box of the vent template's size centred on
the true vent at frame 0 (a generous start: the peers are not asked to find the drogues);
its box centre is the vent estimate. Prints one JSON line per tracker.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))
from score import score_chute  # noqa: E402

BOX = 37  # the same size as drogue's vent template


def run(film: str, truth_csv: str, kind: str) -> dict:
    truth = pd.read_csv(truth_csv)
    chutes = sorted({c[: -len("_u_px")] for c in truth.columns if c.endswith("_u_px") and "ideal" not in c})
    capture = cv2.VideoCapture(film)
    ok, frame = capture.read()
    make = {"CSRT": cv2.TrackerCSRT.create, "KCF": cv2.TrackerKCF.create}[kind]
    trackers = []
    for chute in chutes:
        t = make()
        u, v = truth[f"{chute}_u_px"][0] + truth.weave_dx_px[0], truth[f"{chute}_v_px"][0] + truth.weave_dy_px[0]
        t.init(frame, (int(round(u - BOX / 2)), int(round(v - BOX / 2)), BOX, BOX))
        trackers.append(t)
    n = len(truth)
    est = {c: (np.full(n, np.nan), np.full(n, np.nan)) for c in chutes}
    for c in chutes:
        est[c][0][0], est[c][1][0] = truth[f"{c}_u_px"][0], truth[f"{c}_v_px"][0]
    spent = 0.0
    for f in range(1, n):
        ok, frame = capture.read()
        if not ok:
            break
        started = time.perf_counter()
        for chute, t in zip(chutes, trackers):
            found, (x, y, w, h) = t.update(frame)
            if found:
                est[chute][0][f], est[chute][1][f] = x + w / 2 - 0.5, y + h / 2 - 0.5
        spent += time.perf_counter() - started
    result = {"tracker": kind, "film": film, "frames": n, "tracking_fps": (n - 1) / spent}
    for i, chute in enumerate(chutes):
        result[chute] = score_chute(truth, chute, *est[chute], other=chutes[1 - i])
    return result


if __name__ == "__main__":
    for kind in ("CSRT", "KCF"):
        print(json.dumps(run(sys.argv[1], sys.argv[2], kind)))
