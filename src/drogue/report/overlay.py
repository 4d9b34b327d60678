"""A film to show: every frame with each vent's track, its uncertainty, its status and the drogue angles
drawn on it (``drogue export RUN --video OUT.mp4``).

What an analyst shows in a briefing and a reviewer scrubs through: the run file's own numbers on the
film they came from, frame by frame, at the film's rate. Drawing is a plain function of a frame and a
row of the run (:func:`draw_frame`); :func:`write_overlay_video` decodes the film, draws and encodes
(H.264 through PyAV where it is installed, else OpenCV's MPEG-4), written under a temporary name and
renamed into place.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.camera import Camera, undistort_frame
from drogue.errors import DrogueError
from drogue.runfile import Run, vent_track
from drogue.timebase import format_clock
from drogue.tracking.frames.video import FilmReader
from drogue.tracking.status import Status
from drogue.videofile import VideoWriter, container_of

#: Per-chute colours, BGR: the verify page's (light blue, red, green, purple), readable on sky, canopy and panel.
CHUTE_BGR = ((247, 195, 79), (80, 83, 239), (102, 187, 102), (188, 71, 171))
#: The uncertainty drawn: 2.45 sigma, the 95 % region of an isotropic 2-D Gaussian.
ELLIPSE_SIGMAS = 2.45
#: The reticle's ticks run from this radius to twice it, video pixels: clear of the vent and of its uncertainty.
RETICLE_PX = 10
STATUS_NAMES = {Status.TRACKED: "tracked", Status.COASTED: "coasted", Status.LOST: "LOST", Status.REACQUIRED: "re-acquired"}


@dataclass(frozen=True)
class VentMark:
    """One chute on one frame, as drawn.

    Attributes
    ----------
    chute : str
    u_px, v_px : float
        Where the vent is drawn (film or undistorted pixels, as the video shows), NaN if unknown.
    sigma_px : float
        Its standard uncertainty per image axis, px.
    status : int
        :class:`~drogue.tracking.status.Status`.
    pitch_deg, yaw_deg : float
        The chute's drogue angles, deg.
    """

    chute: str
    u_px: float
    v_px: float
    sigma_px: float
    status: int
    pitch_deg: float
    yaw_deg: float


def draw_frame(
    image: NDArray[np.uint8], marks: list[VentMark], bet_s: float, frame: int, pitch_deg: float, yaw_deg: float, scale: float = 1.0
) -> NDArray[np.uint8]:
    """The frame with each vent's mark, its 2.45-sigma circle, its status, and the angles panel.

    A measured vent (tracked, re-acquired) gets a reticle (four outlined ticks, clear of the vent) and its
    2.45-sigma circle to scale; a coasted one a dashed ring at its prediction; a lost one no mark, only
    its status in the panel, in capitals (``LOST``).

    Parameters
    ----------
    image : ndarray, shape (h, w, 3), uint8
        The frame (BGR), already scaled by ``scale`` from the film's size.
    marks : list of VentMark
        In film pixels (unscaled).
    bet_s : float
        The frame's BET, seconds of day.
    pitch_deg, yaw_deg : float
        The effective drogue's angles, deg.
    scale : float
        The image's size over the film's.
    """
    out = image.copy()
    font = cv2.FONT_HERSHEY_SIMPLEX
    for k, mark in enumerate(marks):
        colour = CHUTE_BGR[k % len(CHUTE_BGR)]
        if not (np.isfinite(mark.u_px) and np.isfinite(mark.v_px)) or mark.status == Status.LOST:
            continue
        x, y = (mark.u_px + 0.5) * scale - 0.5, (mark.v_px + 0.5) * scale - 0.5  # pixel centres at integers, at any scale

        def fixed(px: float, py: float) -> tuple[int, int]:
            return int(round(px * 16)), int(round(py * 16))  # cv2's fixed point: 4 fractional bits

        radius = ELLIPSE_SIGMAS * (mark.sigma_px if np.isfinite(mark.sigma_px) else 1.0) * scale
        axes = (max(int(radius * 16), 16), max(int(radius * 16), 16))
        if mark.status == Status.COASTED:  # a prediction, not a measurement: a dashed ring, no cross
            for start in range(0, 360, 30):
                cv2.ellipse(out, fixed(x, y), (2 * RETICLE_PX * 16,) * 2, 0, start, start + 15, colour, 2, cv2.LINE_AA, shift=4)
        else:
            for width, tone in ((4, (0, 0, 0)), (2, colour)):  # outlined, so it shows on any background
                for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                    cv2.line(
                        out,
                        fixed(x + RETICLE_PX * dx, y + RETICLE_PX * dy),
                        fixed(x + 2 * RETICLE_PX * dx, y + 2 * RETICLE_PX * dy),
                        tone,
                        width,
                        cv2.LINE_AA,
                        shift=4,
                    )
        cv2.ellipse(out, fixed(x, y), axes, 0, 0, 360, colour, 1, cv2.LINE_AA, shift=4)  # the uncertainty, to scale
        label = f"{mark.chute} {STATUS_NAMES.get(Status(mark.status), '?')}"
        (w, h), _ = cv2.getTextSize(label, font, 0.5, 1)
        at = (int(x + 2 * RETICLE_PX + 4), int(y - 2 * RETICLE_PX - 4))
        cv2.rectangle(out, (at[0] - 3, at[1] - h - 4), (at[0] + w + 3, at[1] + 5), (0, 0, 0), -1)
        cv2.putText(out, label, at, font, 0.5, colour, 1, cv2.LINE_AA)
    lines = [
        (f"frame {frame}  BET {format_clock(bet_s)}", (255, 255, 255)),
        (f"effective  pitch {pitch_deg:7.2f}  yaw {yaw_deg:7.2f} deg" if np.isfinite(pitch_deg) else "effective  not measured", (255, 255, 255)),
    ]
    for k, mark in enumerate(marks):
        measured = mark.status in (Status.TRACKED, Status.REACQUIRED)
        angles = f"pitch {mark.pitch_deg:7.2f}  yaw {mark.yaw_deg:7.2f}" if np.isfinite(mark.pitch_deg) else "no angles"
        sigma = f"  sigma {mark.sigma_px:.2f} px" if measured and np.isfinite(mark.sigma_px) else ""
        lines.append((f"{mark.chute:<8} {STATUS_NAMES.get(Status(mark.status), '?'):<11} {angles}{sigma}", CHUTE_BGR[k % len(CHUTE_BGR)]))
    size = max(0.45, 0.55 * scale)
    height = int(26 * size / 0.55)
    width = int(max(cv2.getTextSize(text, font, size, 1)[0][0] for text, _ in lines)) + 16
    panel = out[4 : 10 + height * len(lines), 4 : 4 + width]
    panel[:] = (panel * 0.2).astype(np.uint8)  # a dark panel under the text, whatever the film's exposure
    for i, (text, colour) in enumerate(lines):
        cv2.putText(out, text, (12, 4 + height * (i + 1) - 6), font, size, colour, 1, cv2.LINE_AA)
    return out


def overlay_rows(run: Run, camera: Camera | None, undistorted: bool) -> tuple[pd.DataFrame, list[str]]:
    """Per tracked frame: ``frame``, ``bet_s``, the effective angles and per chute ``<chute>_u``, ``_v``,
    ``_sigma``, ``_status``, ``_pitch``, ``_yaw`` (the pixels in the view drawn)."""
    chutes = [t.removeprefix("/track/") for t in run.topics_with_schema("drogue.VentTrack")]
    if not chutes or "/drogue/angles" not in run.topics:
        raise DrogueError(f"{run.path}: not a tracked run (no /track/<chute> and /drogue/angles topics): nothing to draw")
    angles = run.frame("/drogue/angles")
    first = vent_track(run, chutes[0])
    table = pd.DataFrame({"frame": first.frame.to_numpy(int), "bet_s": first.bet_s.to_numpy(float)})
    by_bet = angles.set_index(angles.bet_s.round(6))
    at = table.bet_s.round(6)
    table["pitch"] = by_bet.pitch_deg.reindex(at).to_numpy(float)
    table["yaw"] = by_bet.yaw_deg.reindex(at).to_numpy(float)
    for chute in chutes:
        track = vent_track(run, chute)
        u, v = ("u_ideal_px", "v_ideal_px") if undistorted else ("u_px", "v_px")
        table[f"{chute}_u"] = track[u].to_numpy(float)
        table[f"{chute}_v"] = track[v].to_numpy(float)
        table[f"{chute}_sigma"] = track.sigma_px.to_numpy(float)
        table[f"{chute}_status"] = track.status.to_numpy(int)
        table[f"{chute}_pitch"] = by_bet[f"{chute}_pitch_deg"].reindex(at).to_numpy(float) if f"{chute}_pitch_deg" in by_bet else np.nan
        table[f"{chute}_yaw"] = by_bet[f"{chute}_yaw_deg"].reindex(at).to_numpy(float) if f"{chute}_yaw_deg" in by_bet else np.nan
    return table, chutes


def film_of(run: Run) -> Path | None:
    """The film a tracked run was made from, as its provenance names it (None if that is not a file here)."""
    for name in run.input_sha256():
        if Path(name).suffix.lower() not in (".yaml", ".yml", ".csv", ".json", ".mcap") and Path(name).is_file():
            return Path(name)
    return None


def write_overlay_video(
    run: Run,
    film: str | os.PathLike,
    out: str | os.PathLike,
    camera: Camera | None = None,
    undistorted: bool = False,
    scale: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
    playback_fps: float | None = None,
) -> dict:
    """Write the film with the run drawn on every tracked frame, at the film's rate.

    Parameters
    ----------
    run : Run
        A tracked run file.
    film : path
        The film it was tracked from.
    out : path
        The video to write, H.264 in the container its extension names (``.mp4``, ``.mov``, ``.mkv``, ``.avi``);
        written under a temporary name, renamed into place when whole.
    camera : Camera, optional
        For ``undistorted``: the frames undistorted and the ideal pixels drawn.
    scale : float
        The video's size over the film's (even dimensions are kept for H.264).
    playback_fps : float, optional
        The rate the video plays at, frames/s (a 200 frames/s record at 30 for a briefing: 6.7 times slower); the
        record's own rate if None. The file's ``comment`` says both.

    Returns
    -------
    dict
        ``frames``, ``fps`` (the record's), ``playback_fps``, ``codec``, ``size``, ``out``.

    Raises
    ------
    DrogueError
        The run is not a tracked run, or the film does not hold its frames.
    """

    container_of(out)  # the extension names a container drogue writes, checked before anything is read
    if playback_fps is not None and not playback_fps > 0:
        raise DrogueError(f"--playback-fps {playback_fps:g}: must be above 0 frames/s")
    rows, chutes = overlay_rows(run, camera, undistorted)
    if undistorted and camera is None:
        raise DrogueError(f"{run.path}: --undistorted needs the camera calibration (the run holds none)")
    reader, fps = _open_film(run, film, camera, chutes, int(rows.frame.max()))
    width, height = reader.info.width_px, reader.info.height_px
    size = (max(2, int(round(width * scale / 2)) * 2), max(2, int(round(height * scale / 2)) * 2))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.partial{out.suffix}")
    by_frame = {int(f): i for i, f in enumerate(rows.frame)}
    written = 0
    plays = playback_fps or fps
    comment = f"drogue export --video of {Path(film).name}: recorded at {fps:g} frames/s, plays at {plays:g}" + (
        f" ({fps / plays:.3g} times slower than life)" if plays != fps else " (real time)"
    )
    try:
        encoder = VideoWriter(tmp, plays, size, metadata={"comment": comment, "title": f"{Path(film).name} tracked"})
        try:
            for frame in _frames(reader):
                i = by_frame.get(frame.index)
                if i is None:
                    continue
                image = undistort_frame(camera, frame.image) if undistorted else frame.image
                encoder.write(_drawn(image, rows.iloc[i], chutes, frame.index, size))
                written += 1
                if progress is not None:
                    progress(written, len(rows))
        finally:
            encoder.close()
        if written < len(rows):
            raise DrogueError(f"{film}: only {written} of the run's {len(rows)} frames could be decoded")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return {"frames": written, "fps": fps, "playback_fps": plays, "codec": encoder.codec, "size": list(size), "out": str(out), "comment": comment}


def _open_film(run: Run, film: str | os.PathLike, camera: Camera | None, chutes: list[str], last_frame: int) -> tuple[FilmReader, float]:
    """The film read as the run tracked it (without a pulldown's repeated frames, on its top fields if it was), and
    the record's rate, frames/s (the run's own film times', else the film's).

    Raises
    ------
    DrogueError
        The film is not the run's: another size than its calibration's, or fewer frames than it tracked.
    """
    film_time = vent_track(run, chutes[0]).film_time_s.to_numpy(float)
    steps = np.diff(film_time[np.isfinite(film_time)])
    fps = float(1.0 / np.median(steps)) if steps.size else 0.0
    # a transfer with pulldown was tracked without its repeated frames (and on its top fields): drawn the same way
    repeated = run.metadata_json("frame_rate", "repeated_frames", []) or []
    reader = FilmReader(film, fps=fps or None, skip=repeated, deinterlace=bool(run.metadata_json("frame_rate", "deinterlaced", False)))
    width, height = reader.info.width_px, reader.info.height_px
    if camera is not None and (width, height) != (camera.width_px, camera.height_px):
        reader.close()
        raise DrogueError(
            f"{film}: the film is {width}x{height}, the run's calibration {camera.width_px}x{camera.height_px}: not the film this run tracked"
        )
    if last_frame >= reader.film_frame_count > 0:
        reader.close()
        raise DrogueError(f"{film}: holds {reader.film_frame_count} frames, the run tracked frames up to {last_frame}: not the film this run tracked")
    return reader, fps or reader.fps


def _drawn(image: NDArray[np.uint8], row: pd.Series, chutes: list[str], frame: int, size: tuple[int, int]) -> NDArray[np.uint8]:
    """One frame (BGR or grey, the film's size) at the video's ``size`` with its row of the track drawn."""
    width = image.shape[1]
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if size != (width, image.shape[0]):
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    marks = [
        VentMark(c, row[f"{c}_u"], row[f"{c}_v"], row[f"{c}_sigma"], int(row[f"{c}_status"]), row[f"{c}_pitch"], row[f"{c}_yaw"]) for c in chutes
    ]
    return draw_frame(image, marks, float(row.bet_s), frame, float(row.pitch), float(row.yaw), size[0] / width)


def _frames(reader) -> Iterator:
    try:
        yield from reader
    finally:
        reader.close()
