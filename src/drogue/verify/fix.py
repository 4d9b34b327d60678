"""Correcting a track by hand on the verify page (``drogue verify FILM --run RUN --fix``).

Not blind: this is correction, not verification. Any frame of the film is shown with the tracker's
points and their status; the page jumps to the stretches where a vent is lost or its track is
uncertain (:func:`stretches`); the user drags a vent to where it is (or clicks it there), and every
mark is saved at once into a marks file (``<run stem>.marks.csv`` beside the run, written atomically),
the same file ``track --marks`` reads. The page's re-track button runs that correction on the run file
itself (only the frames next to new marks are re-tracked) and shows the corrected track.

Frames are decoded when asked for (from a seek: a film of 20,000 frames is not decoded to be
corrected), the last few kept as JPEG.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, undistort_frame
from drogue.errors import DrogueError
from drogue.runfile import provenance, read_run
from drogue.runfile.reader import vent_track
from drogue.tracking.correction.marks import Mark, marks_from_records, read_marks, write_marks
from drogue.tracking.correction.retrack import belongs, run_setup, track_with_marks
from drogue.tracking.frames.video import read_film_frames
from drogue.tracking.status import MEASURED, Status
from drogue.verify.session import to_both

#: A measured vent whose uncertainty is above this is shown as a low-confidence stretch, pixels.
LOW_CONFIDENCE_SIGMA_PX = 1.0
#: ... or whose forward-backward disagreement is above this, pixels.
LOW_CONFIDENCE_FB_PX = 2.0
#: ... for at least this many frames.
MIN_LOW_CONFIDENCE_FRAMES = 3
#: Stretches closer than this many frames are one.
STRETCH_GAP_FRAMES = 3
#: Decoded frames kept (as JPEG, per view).
CACHED_FRAMES = 24

STATUS_NAMES = {s.value: s.name.lower().replace("reacquired", "re-acquired") for s in Status}


@dataclass(frozen=True)
class Stretch:
    """Frames of one chute the user should look at: ``kind`` "lost" (coasted or lost: no vent measured), "low
    confidence" (measured, but uncertain or disagreeing with the backward pass), or "mark far from the tracker" (a
    hand mark the tracker had the vent far from: a correction, or a mistake; :func:`far_marks`)."""

    chute: str
    first: int
    last: int
    kind: str

    def as_dict(self) -> dict:
        return {"chute": self.chute, "first": self.first, "last": self.last, "kind": self.kind, "frames": self.last - self.first + 1}


def _runs(flags: NDArray[np.bool_], gap: int) -> list[tuple[int, int]]:
    """(first, last) of the runs of True, runs closer than ``gap`` frames joined."""
    idx = np.nonzero(flags)[0]
    if idx.size == 0:
        return []
    out = [[int(idx[0]), int(idx[0])]]
    for i in idx[1:]:
        if i - out[-1][1] <= gap:
            out[-1][1] = int(i)
        else:
            out.append([int(i), int(i)])
    return [(a, b) for a, b in out]


def stretches(chute: str, status: NDArray, sigma_px: NDArray, fb_error_px: NDArray) -> list[Stretch]:
    """A chute's lost and low-confidence stretches, in frame order.

    Low confidence: a measured vent's sigma above :data:`LOW_CONFIDENCE_SIGMA_PX` and twice the chute's median
    (in heavy grain every sigma is near a pixel: only the worst stand out), or its forward-backward
    disagreement above :data:`LOW_CONFIDENCE_FB_PX`, for :data:`MIN_LOW_CONFIDENCE_FRAMES` frames or more.
    """
    measured = np.isin(status, MEASURED) & (status != Status.MARKED)
    sigma, fb = np.nan_to_num(sigma_px), np.nan_to_num(fb_error_px)
    typical = float(np.median(sigma[measured])) if measured.any() else 0.0
    uncertain = measured & ((sigma > max(LOW_CONFIDENCE_SIGMA_PX, 2 * typical)) | (fb > LOW_CONFIDENCE_FB_PX))
    lost = [Stretch(chute, a, b, "lost") for a, b in _runs(~np.isin(status, MEASURED), STRETCH_GAP_FRAMES)]
    low = [Stretch(chute, a, b, "low confidence") for a, b in _runs(uncertain, STRETCH_GAP_FRAMES) if b - a + 1 >= MIN_LOW_CONFIDENCE_FRAMES]
    return sorted(lost + low, key=lambda s: (s.first, s.chute))


def far_marks(corrections: list[dict]) -> list[Stretch]:
    """The hand marks a correction found far from the tracker's vent (the run's ``tracking`` ``corrections``), each a
    one-frame stretch: a deliberate correction and a mistaken mark look alike to the tracker, so the user is shown both."""
    out = []
    for r in corrections:
        if not r.get("far"):
            continue
        mark = r["mark"]
        sigmas = r.get("sigmas")
        how = f"{sigmas:.0f} sigma" if isinstance(sigmas, int | float) and np.isfinite(sigmas) else "where the tracker had no vent"
        out.append(Stretch(mark["chute"], int(mark["frame"]), int(mark["frame"]), f"mark far from the tracker ({how})"))
    return out


class FixSession:
    """A tracked run corrected by hand on the verify page.

    Parameters
    ----------
    film, run_path : path
    camera : Camera
        The calibration the run was tracked with.
    vehicle : Vehicle
    marks_path : path, optional
        Where the marks are saved (default ``<run stem>.marks.csv`` beside the run); marks already there are
        taken up, else the run's own (a run corrected before).
    """

    def __init__(self, film, run_path, camera: Camera, vehicle, marks_path=None):

        self.film, self.run_path = Path(film), Path(run_path)
        if not self.film.is_file():
            raise DrogueError(f"{self.film}: film not found")
        self.camera, self.vehicle = camera, vehicle
        self.chutes = tuple(c.name for c in vehicle.chutes)
        self._load()
        reason = belongs(self.film, self.run)
        if reason:
            raise DrogueError(reason)
        self.marks_path = Path(marks_path) if marks_path else self.run_path.with_name(self.run_path.stem + ".marks.csv")
        if self.marks_path.is_file():
            marks = read_marks(self.marks_path, self.chutes, len(self.frames), camera.size)
        else:
            marks = marks_from_records(self.run.hand_marks)
        self.marks: dict[tuple[int, str], Mark] = {(m.frame, m.chute): m for m in marks}
        self._jpegs: OrderedDict[tuple[int, str], bytes] = OrderedDict()
        self._decoding = threading.Lock()

    def _load(self) -> None:

        self.run = read_run(self.run_path)
        if "tracking" not in self.run.metadata:
            raise DrogueError(f"{self.run_path}: not a tracked run (no 'tracking' metadata): --fix corrects `track`'s output")
        self.tracks = {c: vent_track(self.run, c) for c in self.chutes if f"/track/{c}" in self.run.topics}
        if set(self.tracks) != set(self.chutes):
            raise DrogueError(f"{self.run_path}: has tracks for {', '.join(self.tracks) or 'no chute'}, the vehicle has {', '.join(self.chutes)}")
        first = self.tracks[self.chutes[0]]
        self.frames = list(range(len(first)))
        self.frame_bet = first.bet_s.to_numpy(dtype=float)
        self.stretches: list[Stretch] = []
        for c, t in self.tracks.items():
            self.stretches += stretches(c, t.status.to_numpy(dtype=int), t.sigma_px.to_numpy(dtype=float), t.fb_error_px.to_numpy(dtype=float))
        self.stretches += far_marks(self.run.metadata_json("tracking", "corrections", []) or [])
        self.stretches.sort(key=lambda s: (s.first, s.chute))

    # --- the frames ------------------------------------------------------------------------------

    def jpeg(self, frame: int, view: str) -> bytes:
        """A frame as JPEG, ``undistorted`` or ``raw``, decoded from a seek when asked for."""
        self._check_frame(frame)
        key = (frame, "raw" if view == "raw" else "undistorted")
        with self._decoding:
            if key not in self._jpegs:
                repeated = self.run.metadata_json("frame_rate", "repeated_frames", []) or []
                deinterlace = bool((self.run.metadata_json("tracking", "options", {}) or {}).get("deinterlace"))
                (decoded,) = read_film_frames(self.film, frame, frame, skip=repeated, deinterlace=deinterlace)
                image = decoded.image if key[1] == "raw" else undistort_frame(self.camera, decoded.image)
                self._jpegs[key] = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes()
                while len(self._jpegs) > CACHED_FRAMES:
                    self._jpegs.popitem(last=False)
            self._jpegs.move_to_end(key)
            return self._jpegs[key]

    def _check_frame(self, frame: int) -> None:
        if not 0 <= frame < len(self.frames):
            raise DrogueError(f"frame {frame} is not in the run (frames 0..{len(self.frames) - 1})")

    # --- what the page shows -----------------------------------------------------------------------

    def frame_view(self, frame: int) -> dict:
        """A frame's tracker points (with status and uncertainty) and marks, in film and undistorted pixels."""
        self._check_frame(frame)
        out: dict = {"frame": frame, "bet_s": float(self.frame_bet[frame]), "done": False, "chutes": {}, "previous": {}}
        for c in self.chutes:
            row = self.tracks[c].iloc[frame]
            status = int(row.status)
            entry: dict = {
                "vent": None,
                "not_visible": False,
                "rim": [],
                "tracker": {
                    "u_px": float(row.u_px),
                    "v_px": float(row.v_px),
                    "u_ideal_px": float(row.u_ideal_px),
                    "v_ideal_px": float(row.v_ideal_px),
                    "status": status,
                    "status_name": STATUS_NAMES.get(status, str(status)),
                    "sigma_px": float(row.sigma_px),
                },
            }
            mark = self.marks.get((frame, c))
            if mark is not None:
                film_px, ideal_px = to_both(self.camera, mark.u_px, mark.v_px, "raw")
                entry["vent"] = {"u_px": film_px[0], "v_px": film_px[1], "u_ideal_px": ideal_px[0], "v_ideal_px": ideal_px[1], "clicked_view": "raw"}
                if status in MEASURED and np.isfinite(row.u_px):
                    entry["difference_px"] = float(np.hypot(mark.u_px - row.u_px, mark.v_px - row.v_px))
            out["chutes"][c] = entry
        return out

    def resume_frame(self) -> int:
        """The first stretch to look at (frame 0 when there is none)."""
        return self.stretches[0].first if self.stretches else 0

    def done(self, frame: int) -> bool:
        return False

    # --- the marks ----------------------------------------------------------------------------------

    def click(self, event: dict) -> dict:
        """A vent placed (``kind`` "vent": ``chute``, ``u_px``, ``v_px`` as clicked in ``view``) or taken back (``undo``:
        the chute's mark on the frame), saved into the marks file before the answer."""
        try:
            frame = int(event["frame"])
        except (KeyError, TypeError, ValueError):
            raise DrogueError("a mark needs a frame number") from None
        self._check_frame(frame)
        chute = str(event.get("chute", ""))
        if chute not in self.chutes:
            raise DrogueError(f"frame {frame}: unknown chute {chute!r} (the vehicle's: {', '.join(self.chutes)})")
        kind = str(event.get("kind", "vent"))
        if kind == "undo":
            if self.marks.pop((frame, chute), None) is None:
                raise DrogueError(f"frame {frame}: {chute} has no mark to take back")
        elif kind == "vent":
            view = str(event.get("view", "undistorted"))
            if view not in ("undistorted", "raw"):
                raise DrogueError(f"frame {frame}: unknown view {view!r} (undistorted or raw)")
            try:
                u, v = float(event["u_px"]), float(event["v_px"])
            except (KeyError, TypeError, ValueError):
                raise DrogueError(f"frame {frame}: a mark needs u_px and v_px") from None
            width, height = self.camera.size
            if not (np.isfinite(u) and np.isfinite(v) and -0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
                raise DrogueError(f"frame {frame}: the mark ({u:.1f}, {v:.1f}) is outside the {width}x{height} image")
            film_px, _ = to_both(self.camera, u, v, view)
            self.marks[(frame, chute)] = Mark(frame, chute, float(film_px[0]), float(film_px[1]))
        else:
            raise DrogueError(f"frame {frame}: a correction is a vent mark or an undo, not {kind!r}")
        write_marks(self.marks_path, list(self.marks.values()))
        return {"frame": frame, "chute": chute, "kind": kind, "marks": len(self.marks)}

    def retrack(self, argv: list[str] | None = None) -> dict:
        """The run file corrected from the marks (only the frames next to new ones re-tracked), and reloaded."""
        if not self.marks:
            raise DrogueError("no marks yet: drag a vent to where it is first")
        options, sync, fps = run_setup(self.run)
        record = provenance(inputs=[self.film, self.marks_path], argv=argv)
        done = track_with_marks(self.film, self.run_path, self.marks_path, self.camera, self.vehicle, sync, options, fps, record)
        correction, note = done.correction, done.note
        self._load()
        return {
            "note": note,
            "reports": [r.as_dict() for r in correction.reports],
            "stretches": [s.as_dict() for s in self.stretches],
            "marks_file": str(self.marks_path),
            "run": str(self.run_path),
        }

    def marked_count(self) -> int:
        return len(self.marks)


def session_fields(fix: FixSession) -> dict:
    """What the page needs beyond a review's: the stretches and the marks file."""
    return {
        "stretches": [s.as_dict() for s in fix.stretches],
        "marks_file": str(fix.marks_path),
        # the same correction from the command line (track writes <out>/<film stem>.mcap)
        "command": f"track {fix.film} --out {fix.run_path.parent} --marks {fix.marks_path}" if fix.run_path.stem == fix.film.stem else "",
    }
