"""Video files written in H.264 (libx264, through PyAV), in the container the file's extension names.

One writer for the videos drogue makes in H.264: the annotated film (``drogue export --video``) and
synthetic films asked for in H.264 (``drogue synth --codec h264``; their default, MPEG-4 Part 2, is
OpenCV's). The container is always the one the extension names (``.mp4``,
``.mov``, ``.mkv``, ``.avi``); any other extension is refused in one line, never silently
written as something else. The stream's frame rate is the rate it plays at, which for a 200 frames/s
record played for a briefing can be lower (``playback_fps``): the recording's own rate is then said
in the file's metadata (``comment``).
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from drogue.errors import DrogueError

#: The containers drogue writes, by extension (FFmpeg's muxer names)
CONTAINERS = {".mp4": "mp4", ".mov": "mov", ".mkv": "matroska", ".avi": "avi"}


def container_of(path: str | os.PathLike) -> str:
    """The FFmpeg muxer for ``path``'s extension.

    Raises
    ------
    DrogueError
        The extension names no container drogue writes.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in CONTAINERS:
        named = suffix or "no extension"
        raise DrogueError(f"{path}: a video is written as {', '.join(CONTAINERS)} (the extension names the container), not '{named}'")
    return CONTAINERS[suffix]


class VideoWriter:
    """BGR or grey frames into an H.264 video file (PyAV: FFmpeg's muxers and libx264).

    Parameters
    ----------
    path : path
        The file to write; its extension names the container (:data:`CONTAINERS`). Written where it is
        named: callers write under a temporary name and rename it into place when whole.
    fps : float
        The rate the video plays at, frames/s.
    size : (int, int)
        Width and height, px (even for H.264's 4:2:0).
    crf : int
        H.264's constant rate factor (0 lossless, 18 visually lossless, 23 libx264's default); a
        film's grain is what costs bits.
    preset : str
        libx264's speed preset.
    keyframe_interval : int, optional
        Frames between keyframes (a seek decodes from the one before): libx264's default (250) if None.
    bframes : bool
        Whether H.264 may use B-frames (off by default: decoders then return frames in order with
        exact timestamps from the first packet on).
    metadata : dict, optional
        Container metadata (``comment``, ``title``, ...).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        fps: float,
        size: tuple[int, int],
        crf: int = 23,
        preset: str = "veryfast",
        keyframe_interval: int | None = None,
        bframes: bool = False,
        metadata: dict[str, str] | None = None,
    ):
        import av  # PyAV at first use: only a written video needs it

        if not fps > 0:
            raise DrogueError(f"{path}: frame rate {fps}: must be above 0 frames/s")
        self.path = Path(path)
        self.size = size
        self.codec = "H.264"
        self._container = av.open(str(path), mode="w", format=container_of(path))
        try:
            for key, value in (metadata or {}).items():
                self._container.metadata[key] = value
            stream = self._container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
            stream.width, stream.height = size
            stream.pix_fmt = "yuv420p"
            x264 = [] if bframes else ["bframes=0"]
            if keyframe_interval is not None:
                x264.append(f"keyint={keyframe_interval}")
            stream.options = {"crf": str(crf), "preset": preset} | ({"x264-params": ":".join(x264)} if x264 else {})
            stream.codec_context.thread_type = "AUTO"
        except Exception:
            self._container.close()
            raise
        self._stream = stream
        self._av = av

    def write(self, image: NDArray[np.uint8]) -> None:
        """One frame, (height, width, 3) BGR uint8, or (height, width) grey."""
        fmt = "bgr24" if image.ndim == 3 else "gray"
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format=fmt)
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        """The encoder flushed and the file closed (whole)."""
        try:
            for packet in self._stream.encode():
                self._container.mux(packet)
        finally:
            self._container.close()
