"""A review: a film, the run tracked from it, the frames sampled for clicking, the journal, and the results.

:class:`Review` is what the verify server serves and what ``--clicks CSV`` feeds: the
sampled frames (decoded once, as JPEG, undistorted and raw), the tracker's points on them
(shown only once a frame is clicked: the reviewer is blind to the tracker), the clicks, and
at the end the manual angles by both methods, their agreement with the tracker, and the
run file's manual topics.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from drogue.camera import Camera, undistort_frame
from drogue.diagnose.gap import residual_windows, spearman
from drogue.errors import DrogueError
from drogue.runfile import ANGLES_SCHEMA, angles_schema, read_run, rewrite_run
from drogue.tracking.correction.retrack import belongs
from drogue.tracking.frames.video import FilmReader
from drogue.verify.manual import AXES, agreement, camera_model_angles, effective_angles, paper_method_angles, rim_diameter_px
from drogue.verify.session import Journal, replay, to_both, validate_event


@dataclass
class SampledFrame:
    index: int
    bet_s: float
    jpeg: dict[str, bytes]  # view -> JPEG


class Review:
    """The verification of one tracked run against its film.

    Parameters
    ----------
    film, run_path : path
    camera : Camera
        The calibration the run was tracked with (the run's own attachment by default, see the CLI).
    vehicle : Vehicle
    every : int
        Every Nth frame is sampled (the paper clicked every 10th).
    journal_path : path, optional
        Default ``<run>.clicks.jsonl``.
    frames : list of int, optional
        The frames to sample instead (``--start`` takes only the first).
    """

    def __init__(self, film, run_path, camera: Camera, vehicle, every: int = 10, journal_path=None, frames: list[int] | None = None):
        self.film, self.run_path = Path(film), Path(run_path)
        if not self.film.is_file():
            raise DrogueError(f"{self.film}: film not found")
        self.run = read_run(self.run_path)
        if "tracking" not in self.run.metadata:
            raise DrogueError(f"{self.run_path}: not a tracked run (no 'tracking' metadata): verify checks `track`'s output")
        reason = belongs(self.film, self.run)
        if reason:
            raise DrogueError(reason)
        if every < 1:
            raise DrogueError(f"--every {every}: must be at least 1")
        self.camera, self.vehicle = camera, vehicle
        self.chutes = tuple(c.name for c in vehicle.chutes)
        self.tracks = {c: self.run.frame(f"/track/{c}") for c in self.chutes if f"/track/{c}" in self.run.topics}
        if set(self.tracks) != set(self.chutes):
            raise DrogueError(f"{self.run_path}: has tracks for {', '.join(self.tracks) or 'no chute'}, the vehicle has {', '.join(self.chutes)}")
        first = next(iter(self.tracks.values()))
        count = len(first)
        self.frame_bet = dict(zip(first.frame.astype(int), first.bet_s))
        self.frames = frames if frames is not None else list(range(0, count, every))
        self.journal = Journal(journal_path or self.run_path.with_name(self.run_path.name + ".clicks.jsonl"))
        self._images: dict[int, SampledFrame] = {}

    # --- the frames -----------------------------------------------------------------------------

    def decode(self, progress=None) -> None:
        """Decode the sampled frames once (in film order), keeping each as JPEG, undistorted and raw."""
        wanted = set(self.frames)
        reader = FilmReader(self.film)
        info = reader.info
        if (info.width_px, info.height_px) != self.camera.size:
            reader.close()
            raise DrogueError(
                f"{self.film}: the film is {info.width_px}x{info.height_px}, the calibration {self.camera.width_px}x{self.camera.height_px}"
            )
        try:
            for frame in reader:
                if frame.index in wanted:
                    views = {"raw": frame.image, "undistorted": undistort_frame(self.camera, frame.image)}
                    jpeg = {name: cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes() for name, image in views.items()}
                    self._images[frame.index] = SampledFrame(frame.index, float(self.frame_bet.get(frame.index, np.nan)), jpeg)
                    if progress is not None:
                        progress(len(self._images), len(wanted))
                if frame.index >= max(wanted):
                    break
        finally:
            reader.close()
        missing = sorted(wanted - set(self._images))
        if missing:
            raise DrogueError(f"{self.film}: frame {missing[0]} could not be decoded (the run has {len(self.frame_bet)} frames)")

    def jpeg(self, frame: int, view: str) -> bytes:
        if frame not in self._images:
            raise DrogueError(f"frame {frame} is not one of the session's sampled frames")
        return self._images[frame].jpeg["raw" if view == "raw" else "undistorted"]

    # --- the clicks ------------------------------------------------------------------------------

    def click(self, event: dict) -> dict:
        """Validate and journal a click (from the page or a CSV): the same path for both."""
        return self.journal.append(validate_event(event, self.frames, self.chutes, self.camera.size))

    def import_csv(self, path: str | os.PathLike) -> int:
        """Clicks made elsewhere (``frame``, ``chute``, ``u_px``, ``v_px``, optional ``kind``, ``view``), journaled
        through :meth:`click`. Returns how many."""
        path = Path(path)
        try:
            table = pd.read_csv(path, comment="#", skipinitialspace=True)
        except (FileNotFoundError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            raise DrogueError(f"{path}: not a readable clicks CSV ({str(exc).splitlines()[0]})") from None
        for column in ("frame", "chute"):
            if column not in table.columns:
                raise DrogueError(f"{path}: column '{column}' is missing (frame, chute, u_px, v_px[, kind, view])")
        for row, record in enumerate(table.to_dict(orient="records"), start=1):
            event = {k: v for k, v in record.items() if not (isinstance(v, float) and np.isnan(v))}
            try:
                self.click(event | {"client": f"csv:{path.name}"})
            except DrogueError as exc:
                raise DrogueError(f"{path}: row {row}: {exc}") from None
        return len(table)

    def state(self) -> dict:
        return replay(self.journal.events, self.chutes)

    def done(self, frame: int) -> bool:
        marks = self.state().get(frame)
        return marks is not None and all(m.done for m in marks.values())

    def resume_frame(self) -> int:
        """The first sampled frame not yet clicked (the last one when all are)."""
        state = self.state()
        for frame in self.frames:
            marks = state.get(frame)
            if marks is None or not all(m.done for m in marks.values()):
                return frame
        return self.frames[-1]

    def marked_count(self) -> tuple[int, int]:
        """(frames marked, frames sampled): a frame is marked when each chute's vent is clicked or marked not visible."""
        return sum(self.done(f) for f in self.frames), len(self.frames)

    def clicked_frames(self) -> int:
        """How many sampled frames have a vent click still standing (undone clicks not counted): what a write would carry."""
        state = self.state()
        return sum(any(m.vent is not None for m in state.get(f, {}).values()) for f in self.frames)

    def previous_marks(self, frame: int) -> dict:
        """Per chute, the user's own vent click on the nearest earlier sampled frame that has one (film and
        undistorted pixels, and that frame): which canopy is which, shown faintly, without the tracker's points."""
        state = self.state()
        out = {}
        for c in self.chutes:
            for earlier in reversed([f for f in self.frames if f < frame]):
                m = state.get(earlier, {}).get(c)
                if m is not None and m.vent is not None:
                    film_px, ideal_px = to_both(self.camera, *m.vent)
                    out[c] = {"frame": earlier, "u_px": film_px[0], "v_px": film_px[1], "u_ideal_px": ideal_px[0], "v_ideal_px": ideal_px[1]}
                    break
        return out

    def frame_view(self, frame: int) -> dict:
        """What the page shows of a frame: the clicks, the user's own marks on an earlier frame (faint: which canopy is
        which), and, once it is clicked, the tracker's points and the differences."""
        marks = self.state().get(frame, {c: None for c in self.chutes})
        out: dict = {
            "frame": frame,
            "bet_s": self.frame_bet.get(frame),
            "done": self.done(frame),
            "chutes": {},
            "previous": self.previous_marks(frame),
        }
        for c in self.chutes:
            m = marks.get(c)
            entry: dict = {"vent": None, "not_visible": False, "rim": []}
            if m is not None:
                entry["not_visible"] = m.not_visible
                for u, v, view in m.rim:
                    film_px, ideal_px = to_both(self.camera, u, v, view)
                    entry["rim"].append({"u_px": film_px[0], "v_px": film_px[1], "u_ideal_px": ideal_px[0], "v_ideal_px": ideal_px[1]})
                if m.vent is not None:
                    film_px, ideal_px = to_both(self.camera, *m.vent)
                    entry["vent"] = {
                        "u_px": film_px[0],
                        "v_px": film_px[1],
                        "u_ideal_px": ideal_px[0],
                        "v_ideal_px": ideal_px[1],
                        "clicked_view": m.vent[2],
                    }
            if out["done"]:  # blind until then
                row = self.tracks[c].iloc[frame]
                tracker = {
                    "u_px": float(row.u_px),
                    "v_px": float(row.v_px),
                    "u_ideal_px": float(row.u_ideal_px),
                    "v_ideal_px": float(row.v_ideal_px),
                    "status": int(row.status),
                }
                entry["tracker"] = tracker
                if entry["vent"] is not None and np.isfinite(tracker["u_px"]):
                    entry["difference_px"] = float(np.hypot(entry["vent"]["u_px"] - tracker["u_px"], entry["vent"]["v_px"] - tracker["v_px"]))
            out["chutes"][c] = entry
        return out

    # --- the results -------------------------------------------------------------------------------

    def table(self) -> pd.DataFrame:
        """Per sampled frame and chute: the click (as clicked, film and undistorted pixels), the rim diameter, the
        manual angles by the camera model, and the tracker's angles at that frame."""
        angles = self.run.frame("/drogue/angles")
        rows = []
        state = self.state()
        for frame in self.frames:
            marks = state.get(frame)
            for k, c in enumerate(self.chutes):
                m = marks.get(c) if marks else None
                row = {
                    "frame": frame,
                    "bet_s": self.frame_bet.get(frame),
                    "chute": c,
                    "visible": not (m and m.not_visible),
                    "clicked": bool(m and m.vent is not None),
                }
                if m and m.vent is not None:
                    film_px, ideal_px = to_both(self.camera, *m.vent)
                    pitch, yaw, _ = camera_model_angles(self.camera, self.vehicle, k, ideal_px)
                    row |= {
                        "u_clicked_px": m.vent[0],
                        "v_clicked_px": m.vent[1],
                        "clicked_view": m.vent[2],
                        "u_px": film_px[0],
                        "v_px": film_px[1],
                        "u_ideal_px": ideal_px[0],
                        "v_ideal_px": ideal_px[1],
                        "pitch_deg": float(pitch),
                        "yaw_deg": float(yaw),
                    }
                if m and len(m.rim) >= 2:
                    # the canopy's diameter as the manual method measured it: on the film's pixels (no undistortion)
                    rim = np.array([to_both(self.camera, u, v, view)[0] for u, v, view in m.rim])
                    row["diameter_px"] = rim_diameter_px(rim)
                tracked, track = angles.iloc[frame], self.tracks[c].iloc[frame]
                row |= {
                    "tracker_pitch_deg": float(tracked.get(f"{c}_pitch_deg", np.nan)),
                    "tracker_yaw_deg": float(tracked.get(f"{c}_yaw_deg", np.nan)),
                    "tracker_u_px": float(track.u_px),
                    "tracker_v_px": float(track.v_px),
                }
                rows.append(row)
        return pd.DataFrame(rows)

    def results(self) -> dict:
        """The manual angles by both methods, their difference, and their agreement with the tracker."""
        table = self.table()
        if table.empty or not table.get("clicked", pd.Series(dtype=bool)).any():
            raise DrogueError(f"{self.journal.path}: no vent has been clicked yet")
        frames = self.frames
        per = {c: table[table.chute == c].set_index("frame").reindex(frames) for c in self.chutes}
        pitch = np.array([per[c]["pitch_deg"].to_numpy(float) if "pitch_deg" in per[c] else np.full(len(frames), np.nan) for c in self.chutes])
        yaw = np.array([per[c]["yaw_deg"].to_numpy(float) if "yaw_deg" in per[c] else np.full(len(frames), np.nan) for c in self.chutes])
        eff_pitch, eff_yaw = effective_angles(pitch, yaw)
        film_px = np.array([per[c][["u_px", "v_px"]].to_numpy(float) if "u_px" in per[c] else np.full((len(frames), 2), np.nan) for c in self.chutes])
        diameters = np.array(
            [per[c]["diameter_px"].to_numpy(float) if "diameter_px" in per[c] else np.full(len(frames), np.nan) for c in self.chutes]
        )
        paper_pitch, paper_yaw = paper_method_angles(self.camera, self.vehicle, film_px, diameters)
        tracked = self.run.frame("/drogue/angles").set_index(np.arange(len(self.run.frame("/drogue/angles")))).iloc[frames]
        agreements = []
        for k, c in enumerate(self.chutes):
            for axis, values in (("pitch", pitch[k]), ("yaw", yaw[k])):
                agreements.append(agreement(values - tracked[f"{c}_{axis}_deg"].to_numpy(float), axis, c))
        for axis, values in (("pitch", eff_pitch), ("yaw", eff_yaw)):
            agreements.append(agreement(values - tracked[f"{axis}_deg"].to_numpy(float), axis, "effective"))
        methods = [agreement(p - q, axis, "effective") for axis, p, q in (("pitch", paper_pitch, eff_pitch), ("yaw", paper_yaw, eff_yaw))]
        pixel = {
            c: float(np.sqrt(np.nanmean((per[c]["u_px"] - per[c]["tracker_u_px"]) ** 2 + (per[c]["v_px"] - per[c]["tracker_v_px"]) ** 2)))
            if "u_px" in per[c] and per[c]["u_px"].notna().any()
            else None
            for c in self.chutes
        }
        chute_columns = {f"{c}_{axis}_deg": (pitch if axis == "pitch" else yaw)[k] for k, c in enumerate(self.chutes) for axis in AXES}
        series = pd.DataFrame(
            {
                "frame": frames,
                "bet_s": [self.frame_bet.get(f) for f in frames],
                "pitch_deg": eff_pitch,
                "yaw_deg": eff_yaw,
                "paper_pitch_deg": paper_pitch,
                "paper_yaw_deg": paper_yaw,
                **chute_columns,
            }
        )
        return {
            "frames": len(frames),
            "clicked": int(table.clicked.sum()),
            "not_visible": int((~table.visible).sum()),
            "agreement": [a.as_dict() for a in agreements],
            "methods_difference": [a.as_dict() for a in methods],
            "pixel_rms_px": pixel,
            "where": self._where(frames, eff_pitch - tracked["pitch_deg"].to_numpy(float), eff_yaw - tracked["yaw_deg"].to_numpy(float), film_px),
            "series": series,
            "table": table,
        }

    def _where(self, frames: list[int], pitch_difference, yaw_difference, film_px) -> dict:
        """Where the manual-tracker disagreement concentrates: its windows in time, and its rank correlation with the
        vents' distance from the principal point (the paper's manual outliers were in the frame's corner)."""
        t = np.array([self.frame_bet.get(f, np.nan) for f in frames], float)
        difference = {"pitch": np.asarray(pitch_difference, float), "yaw": np.asarray(yaw_difference, float)}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a frame with no vent clicked: NaN
            radius = np.nanmean(np.hypot(film_px[..., 0] - self.camera.cx_px, film_px[..., 1] - self.camera.cy_px), axis=0)
        correlation = {}
        for axis, d in difference.items():
            ok = np.isfinite(d) & np.isfinite(radius)
            correlation[axis] = spearman(radius[ok], np.abs(d[ok])) if ok.sum() >= 4 else None
        return {"windows": [w.__dict__ for w in residual_windows(t, difference)], "image_radius_spearman": correlation}

    def write_manual_topics(self) -> dict:
        """Rewrite the run file with the manual topics: ``/manual/<chute>`` (per clicked frame: pixels as clicked, film and
        undistorted, the rim diameter, visibility), ``/manual/angles`` (``drogue.DrogueAngles``: the camera model's
        per-chute and effective angles, and the paper's method's) and metadata ``manual`` (the agreement)."""
        results = self.results()
        series = results["series"].dropna(subset=["bet_s"])
        table = results["table"]

        def add(writer) -> None:
            for c in self.chutes:
                rows = table[table.chute == c].drop(columns=["chute", "clicked_view"], errors="ignore").dropna(subset=["bet_s"])
                rows = rows.assign(visible=rows.visible.astype(int), clicked=rows.clicked.astype(int))  # numbers, as the schema says
                writer.add_topic(
                    f"/manual/{c}",
                    "drogue.ManualClick",
                    {"title": "drogue.ManualClick", "type": "object", "properties": {k: {"type": "number"} for k in rows.columns}},
                )
                writer.write_frame(f"/manual/{c}", rows)
            schema = angles_schema(len(self.chutes))
            schema["properties"] |= {"paper_pitch_deg": {"type": "number"}, "paper_yaw_deg": {"type": "number"}, "frame": {"type": "number"}}
            writer.add_topic("/manual/angles", ANGLES_SCHEMA, schema)
            writer.write_frame("/manual/angles", series)
            writer.add_metadata(
                "manual",
                {
                    "journal": str(self.journal.path),
                    "frames": results["frames"],
                    "clicked": results["clicked"],
                    "agreement": results["agreement"],
                    "methods_difference": results["methods_difference"],
                    "pixel_rms_px": results["pixel_rms_px"],
                    "where": results["where"],
                },
            )

        rewrite_run(self.run_path, add, drop_topics=("/manual/",), drop_metadata=("manual",))
        self.run = read_run(self.run_path)
        return results
