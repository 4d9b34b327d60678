"""A track corrected by hand: a `harsh` film started 40 px off one vent, brought back by a few marks.

    python benchmarks/bench_marks.py [--seed 11] [--frames 700] [--marks 3] [--look NAME] [--json out.json]
    python benchmarks/bench_marks.py --long 20000 [--json out.json]     # the time one mark takes on a long film

Renders a `harsh` film (its truth exact), tracks it
  alone    : from its own start (found and confirmed), the tracker's best;
  wrong    : from a start given by hand 40 px right of chute 1's vent (chute 2's exact);
and corrects the wrong-start run as a user of `drogue verify --fix` would, one mark at a time, each followed by
the page's re-track (incremental: only the frames next to the new mark): the first mark on frame 0, on the chute
that is off; each next one on the longest run of frames where a vent can be seen and the track is not on it (not
measured, or more than 3 px off), not within 10 frames of a mark of that chute, on its first frame (the truth says
where the vent is and whether it can be seen; a person scrubbing the page sees both). Scores each run
against the truth (in-view frames measured, RMS, share within 1 px, reports while the vent is out of view or hidden,
identity swaps) and times each correction against the whole track of the same film in the same run. Prints JSON.

``--long N``: a `pa1` film of N frames (PA-1's 16 mm reel ran some 20,000), tracked whole, then corrected from one
mark on its middle frame (chute 1's vent, from the truth): the seconds that takes, against the whole track's.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))
from drogue import sync as sync_stage  # noqa: E402
from drogue import synth  # noqa: E402
from drogue.calibration import load_camera  # noqa: E402
from drogue.runfile import provenance, read_run  # noqa: E402
from drogue.runfile.reader import vent_track  # noqa: E402
from drogue.tracking.correction.marks import Mark, write_marks  # noqa: E402
from drogue.tracking.correction.retrack import track_with_marks  # noqa: E402
from drogue.tracking.pipeline import TrackOptions, track_film  # noqa: E402
from drogue.vehicle import load_vehicle  # noqa: E402
from score import score_chute  # noqa: E402

SYNC = sync_stage.resolve([sync_stage.parse_offset("BET=film+11:20:54.890")], 200.0)
CHUTES = ("chute1", "chute2")
OFF_PX = 40.0
NEAR_A_MARK = 10  # frames: a stretch this close to a mark of its chute counts as marked in
OFF_VENT_PX = 3.0  # a track this far from the vent is off it, as a person sees on the page


def truth_px(truth: pd.DataFrame, chute: str, frame: int) -> tuple[float, float]:
    return float(truth[f"{chute}_u_px"][frame] + truth.weave_dx_px[frame]), float(truth[f"{chute}_v_px"][frame] + truth.weave_dy_px[frame])


def visible(truth: pd.DataFrame, chute: str) -> np.ndarray:
    return truth[f"{chute}_vent_in_frame"].to_numpy() & ~truth[f"{chute}_occluded"].to_numpy()


def score(run_path: Path, truth: pd.DataFrame) -> dict:
    run = read_run(run_path)
    out: dict = {}
    shown, ok_all, within = 0, 0, 0
    squares = []
    for c, other in zip(CHUTES, reversed(CHUTES)):
        t = vent_track(run, c)
        measured = np.isin(t.status.to_numpy(dtype=int), (0, 3, 4))
        u = np.where(measured, t.u_px.to_numpy(dtype=float), np.nan)
        v = np.where(measured, t.v_px.to_numpy(dtype=float), np.nan)
        s = score_chute(truth, c, u, v, other)
        tu, tv = zip(*(truth_px(truth, c, f) for f in range(len(truth))))
        error = np.hypot(u - np.array(tu), v - np.array(tv))
        seen = visible(truth, c)
        s["measured_share_of_in_view"] = s["reported_visible"] / max(1, s["visible_frames"])
        ou, ov = zip(*(truth_px(truth, other, f) for f in range(len(truth))))
        to_other = np.hypot(u - np.array(ou), v - np.array(ov))
        apart = np.hypot(np.array(tu) - np.array(ou), np.array(tv) - np.array(ov))
        # a swap: reported nearer the other vent; how far the two vents were apart tells a crossing from a jump
        s["swap_frames"] = [(int(f), round(float(error[f]), 2), round(float(apart[f]), 1)) for f in np.nonzero(measured & (to_other < error))[0]]
        s["within_1px_share_of_in_view"] = float(np.mean((error <= 1.0)[seen]))
        out[c] = s
        shown += int(seen.sum())
        ok_all += s["reported_visible"]
        within += int(((error <= 1.0) & seen).sum())
        squares += list(error[seen & measured] ** 2)
    out["both"] = {
        "measured_share_of_in_view": ok_all / max(1, shown),
        "rms_px": float(np.sqrt(np.mean(squares))) if squares else None,
        "within_1px_share_of_in_view": within / max(1, shown),
        "reported_while_out_of_view": sum(out[c]["reported_while_out_of_view"] for c in CHUTES),
        "identity_swaps": sum(out[c]["identity_swaps"] for c in CHUTES),
    }
    return out


def next_mark(run_path: Path, truth: pd.DataFrame, marked: set[tuple[int, str]]) -> Mark | None:
    """The mark a user scrubbing the `--fix` page would make next: on the longest run of frames where a vent can be
    seen and the track is not on it (not measured, or more than OFF_VENT_PX off: the page shows both), runs closer
    than 3 frames joined, not within NEAR_A_MARK frames of a mark of that chute; on its first frame."""
    from drogue.verify.fix import STRETCH_GAP_FRAMES, _runs

    run = read_run(run_path)
    candidates = []
    for c in CHUTES:
        t = vent_track(run, c)
        measured = np.isin(t.status.to_numpy(dtype=int), (0, 3, 4))
        tu, tv = (np.array(x) for x in zip(*(truth_px(truth, c, f) for f in range(len(truth)))))
        off = np.hypot(t.u_px.to_numpy(dtype=float) - tu, t.v_px.to_numpy(dtype=float) - tv)
        seen = visible(truth, c)
        wrong = seen & (~measured | ~(off <= OFF_VENT_PX))
        for first, last in _runs(wrong, STRETCH_GAP_FRAMES):
            if any(m_chute == c and first - NEAR_A_MARK <= f <= last + NEAR_A_MARK for f, m_chute in marked):
                continue  # marked in, or just beside: a user goes on to the next one
            candidates.append((int(wrong[first : last + 1].sum()), first, c))
    if not candidates:
        return None
    _, frame, chute = max(candidates)
    return Mark(frame, chute, *truth_px(truth, chute, frame))


def long_film(frames: int, folder: Path, camera, vehicle) -> dict:
    """One mark on the middle frame of a long `pa1` film: the correction's time against the whole track's."""
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=frames, seed=3), camera, vehicle)
    path = folder / "long.mov"
    started = time.perf_counter()
    synth.write_film(film, path, workers=2)
    rendered = time.perf_counter() - started
    options = TrackOptions(film_start_s=float(film.truth.film_time_s[0]))
    run = folder / "out" / "long.mcap"
    started = time.perf_counter()
    track_film(path, run, camera, vehicle, SYNC, options, provenance(inputs=[path]))
    whole = time.perf_counter() - started
    middle = frames // 2
    write_marks(folder / "marks.csv", [Mark(middle, "chute1", *truth_px(film.truth, "chute1", middle))])
    started = time.perf_counter()
    done = track_with_marks(path, run, folder / "marks.csv", camera, vehicle, SYNC, options, 200.0, provenance(inputs=[path]))
    correction, note = done.correction, done.note
    seconds = time.perf_counter() - started
    return {
        "frames": frames,
        "render_s": rendered,
        "whole_track_s": whole,
        "one_mark_s": seconds,
        "of_whole_track": seconds / whole,
        "retracked_frames": int(correction.retracked.sum()),
        "note": note,
        "film_mb": path.stat().st_size / 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--frames", type=int, default=700)
    parser.add_argument("--marks", type=int, default=3)
    parser.add_argument("--look", default=None, help="a look family (synth --look), on top of the preset's noise")
    parser.add_argument("--json", default=None)
    parser.add_argument("--keep", default=None, help="a folder to keep the film, its truth and the runs in (default: a temporary one)")
    parser.add_argument("--long", type=int, default=0, help="instead: one mark on a pa1 film of this many frames, timed")
    args = parser.parse_args()
    camera, vehicle = load_camera(), load_vehicle()
    if args.long:
        with tempfile.TemporaryDirectory(prefix="bench-marks-") as folder:
            result = long_film(args.long, Path(folder), camera, vehicle)
        text = json.dumps(result, indent=1)
        print(text)
        if args.json:
            Path(args.json).write_text(text)
        return
    with tempfile.TemporaryDirectory(prefix="bench-marks-") as scratch:
        folder = Path(args.keep or scratch)
        folder.mkdir(parents=True, exist_ok=True)
        look = synth.film_look("harsh", args.look, args.seed)
        film = synth.plan_film(synth.SynthSpec(preset="harsh", frames=args.frames, seed=args.seed), camera, vehicle, look=look)
        vehicle = film.vehicle  # the canopies the film shows (a look may scale them): what the tracker is told
        path = folder / "harsh.mov"
        synth.write_film(film, path)
        truth = film.truth
        truth.to_csv(folder / "harsh.truth.csv", index=False)
        start = float(truth.film_time_s[0])
        result: dict = {"seed": args.seed, "frames": args.frames, "look": args.look}
        started = time.perf_counter()
        track_film(path, folder / "alone" / "harsh.mcap", camera, vehicle, SYNC, TrackOptions(film_start_s=start), provenance(inputs=[path]))
        result["whole_track_s"] = time.perf_counter() - started
        result["alone"] = score(folder / "alone" / "harsh.mcap", truth)
        wrong = [(truth_px(truth, "chute1", 0)[0] + OFF_PX, truth_px(truth, "chute1", 0)[1]), truth_px(truth, "chute2", 0)]
        options = TrackOptions(film_start_s=start, init=wrong)
        run = folder / "out" / "harsh.mcap"
        track_film(path, run, camera, vehicle, SYNC, options, provenance(inputs=[path]))
        result["wrong_start"] = score(run, truth)
        marks: list[Mark] = [Mark(0, "chute1", *truth_px(truth, "chute1", 0))]
        result["corrections"] = []
        while True:
            write_marks(folder / "marks.csv", marks)
            started = time.perf_counter()
            done = track_with_marks(path, run, folder / "marks.csv", camera, vehicle, SYNC, options, 200.0, provenance(inputs=[path]))
            correction, note = done.correction, done.note
            seconds = time.perf_counter() - started
            result["corrections"].append(
                {
                    "mark": marks[-1].as_dict(),
                    "seconds": seconds,
                    "of_whole_track": seconds / result["whole_track_s"],
                    "retracked_frames": int(correction.retracked.sum()),
                    "note": note,
                    "score": score(run, truth),
                }
            )
            if len(marks) == args.marks:
                break
            following = next_mark(run, truth, {(m.frame, m.chute) for m in marks})
            if following is None:
                break
            marks.append(following)
        result["corrected"] = result["corrections"][-1]["score"]
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)


if __name__ == "__main__":
    main()
