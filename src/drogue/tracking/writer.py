"""The edge of the tracking pipeline: tracks and angles written to the run file block by block as
the film is tracked, the stored frames' annotations, and the film's records at its end."""

from __future__ import annotations

from dataclasses import asdict, fields, replace
from typing import Protocol

import numpy as np
import pandas as pd

from drogue.camera import Camera, undistorted_pixels_to_pixels
from drogue.runfile import ANGLES_SCHEMA, CANOPY_SCHEMA, angles_schema
from drogue.sync import Sync
from drogue.timebase import foxglove_time
from drogue.tracking.attach_angles import TrackedAngles, track_angles
from drogue.tracking.canopy.state import CanopyRow
from drogue.tracking.frames.video import DecodeReport
from drogue.tracking.options import TrackOptions
from drogue.tracking.results import FilmTrack, VentRow, assemble, dropped_frames
from drogue.tracking.status import Status
from drogue.vehicle import Vehicle


class Weave(Protocol):
    """Each frame's gate weave, as :class:`~drogue.tracking.frames.weave.WeaveRegistration` (or a stored run's) gives it."""

    @property
    def registered(self) -> bool: ...

    def known(self, frames_fed: int, ended: bool = False) -> int: ...

    def weave_px(self, first: int, stop: int) -> np.ndarray: ...


class StoredWeave:
    """A run file's ``/track/weave`` (every frame's, known), for a run written again from it (``track --marks``)."""

    def __init__(self, weave_px: np.ndarray):
        self._weave = np.asarray(weave_px, dtype=float)
        self.registered = True

    def known(self, frames_fed: int, ended: bool = False) -> int:
        return frames_fed

    def weave_px(self, first: int, stop: int) -> np.ndarray:
        return self._weave[first:stop]


WEAVE_SCHEMA = {
    "title": "drogue.GateWeave",
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("bet_s", "frame", "weave_dx_px", "weave_dy_px")},
}


def without_weave(track: FilmTrack, weave_px: np.ndarray) -> FilmTrack:
    """The track with each frame's weave (F, 2) taken out of its vents' film pixels."""
    return replace(track, u_px=track.u_px - weave_px[None, :, 0], v_px=track.v_px - weave_px[None, :, 1])


def canopy_schema() -> dict:
    """JSON schema of a ``/canopy/<chute>`` message: the frame, and :class:`~drogue.tracking.canopy.state.CanopyRow`'s fields."""
    numbers = ("bet_s", "frame", "film_time_s", *(k for k in CanopyRow._fields if k != "axis_resolved"))
    return {
        "title": CANOPY_SCHEMA,
        "type": "object",
        "properties": {k: {"type": "number"} for k in numbers} | {"axis_resolved": {"type": "boolean"}},
    }


def canopy_table(bet_s, frame, film_time_s, rows: list[CanopyRow]):
    """One chute's canopy rows as the ``/canopy/<chute>`` topic's table (a row per frame)."""
    table = pd.DataFrame(rows, columns=CanopyRow._fields) if rows else pd.DataFrame(columns=CanopyRow._fields)
    table = table.astype({"axis_resolved": bool, "status": np.int64})
    table.insert(0, "film_time_s", np.asarray(film_time_s, dtype=float))
    table.insert(0, "frame", np.asarray(frame).astype(np.int64))
    table.insert(0, "bet_s", np.asarray(bet_s, dtype=float))
    return table


def to_film_pixels(camera: Camera, options: TrackOptions, u, v):
    """Tracker pixels -> distorted film pixels (a no-op unless frames were undistorted)."""
    if options.undistort != "frames":
        return u, v
    uv = undistorted_pixels_to_pixels(camera, np.stack([np.asarray(u, float), np.asarray(v, float)], axis=-1))
    return uv[..., 0], uv[..., 1]


def annotation(track_samples: list[tuple[str, float, float, int]], bet_s: float, scale: float = 1.0) -> dict:
    """``foxglove.ImageAnnotations`` of the vents (film pixels) on an image ``scale`` times the film's size."""
    colours = {0: (0.1, 1.0, 0.2), 1: (1.0, 0.8, 0.0), 2: (1.0, 0.1, 0.1), 3: (0.2, 0.7, 1.0), 4: (1.0, 0.3, 1.0)}
    names = {0: "tracked", 1: "coasted", 2: "lost", 3: "re-acquired", 4: "marked"}
    stamp = foxglove_time(bet_s)
    circles, texts = [], []
    for name, u, v, status in track_samples:
        if not np.isfinite(u):
            continue
        r, g, b = colours[status]
        # Foxglove's pixel origin is the top-left corner of the top-left pixel: half a pixel from OpenCV's
        x, y = (u + 0.5) * scale, (v + 0.5) * scale
        circles.append(
            {
                "timestamp": stamp,
                "position": {"x": x, "y": y},
                "diameter": 24.0 * scale,
                "thickness": 2.0,
                "fill_color": {"r": 0, "g": 0, "b": 0, "a": 0},
                "outline_color": {"r": r, "g": g, "b": b, "a": 1.0},
            }
        )
        texts.append(
            {
                "timestamp": stamp,
                "position": {"x": x + 16 * scale, "y": y - 15 * scale},
                "text": f"{name} {names[status]}",
                "font_size": 14.0,
                "text_color": {"r": r, "g": g, "b": b, "a": 1.0},
                "background_color": {"r": 0, "g": 0, "b": 0, "a": 0.5},
            }
        )
    return {"circles": circles, "points": [], "texts": texts}


def track_summary(track: FilmTrack, angles: TrackedAngles, sync: Sync) -> dict:
    """Per chute: frames measured/coasted/lost, forward-backward drift, the attach-point correction."""
    out: dict = {
        "frames": int(track.frame.size),
        "partial": track.partial_reason,
        "duplicated_frames": track.decode.duplicated_frames(),
        "dropped_before_frames": dropped_frames(track),
        "timestamp_faults": track.decode.timestamp_faults,
        "sync": {"used": sync.used, "bet_minus_film_s": sync.bet_minus_film_s, "checks": [asdict(c) for c in sync.checks]},
        "chutes": {},
        "repeated_frames": list(track.pulldown.repeated_frames) if track.pulldown else [],
        "frame_warnings": (track.pulldown.warnings() if track.pulldown else []) + track.warnings,
    }
    for c, name in enumerate(track.chute_names):
        status = track.status[c]
        fb = track.fb_error_px[c]
        corr = angles.attach_correction_deg[c]
        out["chutes"][name] = {
            "tracked": int((status == Status.TRACKED).sum()),
            "coasted": int((status == Status.COASTED).sum()),
            "lost": int((status == Status.LOST).sum()),
            "reacquired": int((status == Status.REACQUIRED).sum()),
            "marked": int((status == Status.MARKED).sum()),
            "keyframe_renewals": int(track.rekeys[c]),
            "median_sigma_px": float(np.nanmedian(track.sigma_px[c])) if np.isfinite(track.sigma_px[c]).any() else None,
            "fb_rms_px": float(np.sqrt(np.nanmean(fb**2))) if np.isfinite(fb).any() else None,
            "fb_max_px": float(np.nanmax(fb)) if np.isfinite(fb).any() else None,
            "attach_correction_mean_deg": float(np.nanmean(corr)) if np.isfinite(corr).any() else None,
            "attach_correction_max_deg": float(np.nanmax(corr)) if np.isfinite(corr).any() else None,
        }
    return out


STREAM_FRAMES = 25
"""Frames per block of tracks and angles written as the film is tracked (1/8 s of PA-1 film;
with the run file's 32 KB chunks, a killed run is recoverable to within its last ~60 frames,
at 0.2 ms of CPU a frame: a block's tables cost ~5 ms whatever their length)."""


class ResultStream:
    """The run file's tracks and angles, written block by block as the frames are tracked.

    Every sample's angles depend on that sample alone, so the blocks' angles are the whole
    film's to within 1e-7 deg (OpenCV's iterative point undistortion rounds by the batch it
    is handed); :meth:`angles` gives them back joined, as written. The forward-backward drift, known only when the backward
    passes end, goes to its own topic ``/track/forward_backward`` at the end (the
    ``fb_error_px`` field of ``/track/<chute>`` stays null).
    """

    def __init__(
        self, run, names: tuple[str, ...], camera: Camera, vehicle: Vehicle, sync: Sync, options: TrackOptions, fps: float, weave: Weave | None = None
    ):
        self.run, self.names, self.camera, self.vehicle, self.sync, self.options, self.fps = run, names, camera, vehicle, sync, options, fps
        self.weave = weave
        self.written = 0
        self.blocks: list[TrackedAngles] = []
        track_schema = {
            "title": "drogue.VentTrack",
            "type": "object",
            "properties": {
                k: {"type": "number"}
                for k in (
                    "bet_s",
                    "frame",
                    "film_time_s",
                    "u_px",
                    "v_px",
                    "u_ideal_px",
                    "v_ideal_px",
                    "sigma_px",
                    "score",
                    "psr",
                    "status",
                    "fb_error_px",
                )
            },
        }
        schema = angles_schema(len(names))
        for n in range(1, len(names) + 1):
            for key in ("sigma_pitch_deg", "sigma_yaw_deg", "status"):
                schema["properties"][f"chute{n}_{key}"] = {"type": "number"}
        schema["properties"]["sigma_pitch_deg"] = {"type": "number"}
        schema["properties"]["sigma_yaw_deg"] = {"type": "number"}
        run.add_topic("/drogue/angles", ANGLES_SCHEMA, schema)
        for name in names:
            run.add_topic(f"/track/{name}", "drogue.VentTrack", track_schema)
        if options.canopy:
            for name in names:
                run.add_topic(f"/canopy/{name}", CANOPY_SCHEMA, canopy_schema())

    def block(self, rows: list[list[VentRow]], report: DecodeReport, canopies: list[list[CanopyRow]] | None = None, flush: bool = False) -> None:
        """Write the rows not yet written, if a block's worth (or all of them with ``flush``), as far as the weave is
        known (the angles are made from the vents with each frame's weave taken out); ``canopies``: each frame's
        canopy rows, as many as ``rows`` (None: the canopies are not measured)."""
        stop = len(rows) if self.weave is None else self.weave.known(len(rows), ended=flush)
        if stop - self.written < (1 if flush else STREAM_FRAMES):
            return
        start = self.written
        track = assemble(self.names, rows[start:stop], self.fps, self.options, report, [0] * len(self.names), "", first_frame=start)
        if self.options.undistort == "frames":
            track.u_px, track.v_px = to_film_pixels(self.camera, self.options, track.u_px, track.v_px)
        weave = self.weave.weave_px(start, stop) if self.weave is not None and self.weave.registered else None
        angles = track_angles(track if weave is None else without_weave(track, weave), self.camera, self.vehicle, self.sync)
        if canopies is not None and len(canopies) < len(rows):  # interrupted between a frame's track and its canopies
            canopies.extend([[CanopyRow.none()] * len(self.names)] * (len(rows) - len(canopies)))
        self._write(track, angles, None if canopies is None else canopies[start:stop], weave)
        self.blocks.append(angles)
        self.written = stop
        self.run.flush()

    def _write(self, track: FilmTrack, angles: TrackedAngles, canopies: list[list[CanopyRow]] | None, weave: np.ndarray | None = None) -> None:

        table = {
            "bet_s": angles.bet_s,
            "pitch_deg": angles.effective_pitch_deg,
            "yaw_deg": angles.effective_yaw_deg,
            "sigma_pitch_deg": angles.sigma_effective_pitch_deg,
            "sigma_yaw_deg": angles.sigma_effective_yaw_deg,
        }
        tables = {}
        for c, name in enumerate(self.names):
            table |= {
                f"{name}_pitch_deg": angles.pitch_deg[c],
                f"{name}_yaw_deg": angles.yaw_deg[c],
                f"{name}_sigma_pitch_deg": angles.sigma_pitch_deg[c],
                f"{name}_sigma_yaw_deg": angles.sigma_yaw_deg[c],
                f"{name}_status": track.status[c].astype(np.int64),
            }
            tables[f"/track/{name}"] = pd.DataFrame(
                {
                    "bet_s": angles.bet_s,
                    "frame": track.frame.astype(np.int64),
                    "film_time_s": track.film_time_s,
                    "u_px": track.u_px[c],
                    "v_px": track.v_px[c],
                    "u_ideal_px": angles.u_ideal_px[c],
                    "v_ideal_px": angles.v_ideal_px[c],
                    "sigma_px": track.sigma_px[c],
                    "score": track.score[c],
                    "psr": track.psr[c],
                    "status": track.status[c].astype(np.int64),
                    "fb_error_px": np.full(track.frame.size, np.nan),
                }
            )
            if canopies is not None:
                tables[f"/canopy/{name}"] = canopy_table(angles.bet_s, track.frame, track.film_time_s, [frame[c] for frame in canopies])
        tables["/drogue/angles"] = pd.DataFrame(table)
        if weave is not None:
            if not self.run.has_topic("/track/weave"):
                self.run.add_topic("/track/weave", WEAVE_SCHEMA["title"], WEAVE_SCHEMA)
            frame = track.frame.astype(np.int64)
            tables["/track/weave"] = pd.DataFrame({"bet_s": angles.bet_s, "frame": frame, "weave_dx_px": weave[:, 0], "weave_dy_px": weave[:, 1]})
        self.run.write_frames(tables)  # frame by frame across the topics: a cut leaves them equal, to one frame

    def angles(self) -> TrackedAngles:
        """The angles of every block written, joined: what the run file holds."""
        joined = {}
        for f in fields(TrackedAngles):
            values = [getattr(b, f.name) for b in self.blocks]
            joined[f.name] = np.concatenate(values, axis=-1) if isinstance(values[0], np.ndarray) else values[0]
        return TrackedAngles(**joined)

    def finish(self, track: FilmTrack, angles: TrackedAngles, tracking_extra: dict | None = None) -> None:
        """The forward-backward drift and the film's records, once it is all tracked."""
        names, sync, options = self.names, self.sync, self.options
        self.run.add_topic(
            "/track/forward_backward",
            "drogue.ForwardBackward",
            {
                "title": "drogue.ForwardBackward",
                "type": "object",
                "properties": {k: {"type": "number"} for k in ("bet_s", "frame", *[f"{n}_fb_error_px" for n in names])},
            },
        )
        drift = {f"{n}_fb_error_px": track.fb_error_px[c] for c, n in enumerate(names)}
        self.run.write_frame("/track/forward_backward", pd.DataFrame({"bet_s": angles.bet_s, "frame": track.frame.astype(np.int64)} | drift))
        summary = track_summary(track, angles, sync)
        self.run.add_metadata(
            "sync", {"used": sync.used, "bet_minus_film_s": sync.bet_minus_film_s, "checks": summary["sync"]["checks"], "warnings": sync.warnings()}
        )
        self.run.add_metadata(
            "decode",
            {
                "frames": summary["frames"],
                "container_frame_count": track.decode.frames_read,
                "error": track.decode.decode_error,
                "duplicated_frames": summary["duplicated_frames"],
                "dropped_before_frames": summary["dropped_before_frames"],
                "timestamp_faults": summary["timestamp_faults"],
            },
        )
        self.run.add_metadata(
            "tracking",
            {
                "options": {k: v for k, v in asdict(options).items() if k != "init"} | {"init": options.init},
                "chutes": summary["chutes"],
                "warnings": track.warnings,
            }
            | (tracking_extra or {}),
        )
