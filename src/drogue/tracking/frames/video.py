"""The frames stage: frame-accurate decoding of a film, with its faults reported.

A :class:`FilmReader` decodes every frame in order (in a background thread, so
decoding overlaps the tracking), numbers them itself and checks what the
container says: the frame count, the frame rate and each frame's timestamp. It
records decoding faults (a read that fails before the container's last frame: a
truncated or corrupt file) and duplicated frames (a frame whose difference from
the previous one is far below the film's normal frame-to-frame change: a
telecine or digitization fault), each with its frame number. Dropped frames do
not change the picture, only the motion; :func:`dropped_frames` finds them from
the tracked motion of both drogues.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.errors import DrogueError

# FFmpeg's own log lines ("moov atom not found") say what drogue's one-line errors say, in a form a user
# cannot act on: quiet unless the user asks for them (OPENCV_FFMPEG_LOGLEVEL=16 shows its errors)
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


@dataclass(frozen=True)
class FilmInfo:
    """What the container says about a film.

    Attributes
    ----------
    path : Path
    width_px, height_px : int
    fps : float
        Frame rate the container declares.
    frame_count : int
        Frames the container declares (0 if it does not say).
    codec : str
        FourCC.
    """

    path: Path
    width_px: int
    height_px: int
    fps: float
    frame_count: int
    codec: str


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Attributes
    ----------
    index : int
        Film frame number, counted by the reader from 0 (the video frames it was told to
        skip, a pulldown's repeats, are not counted).
    container_time_s : float
        The container's timestamp of the frame, s (NaN if it gives none).
    image : ndarray, shape (height, width, 3), uint8
        BGR pixels.
    video_index : int
        The frame's number in the movie (``index`` unless frames were skipped).
    """

    index: int
    container_time_s: float
    image: NDArray[np.uint8]
    video_index: int = -1


#: A frame that changed less than this share of the film's median frame-to-frame change repeats the one before (the
#: duplicated frames a track reports). A repeated exposure changes by 0.7 % of the median in H.264, 4-6 % in MPEG-4
#: Part 2 (the codec's own noise); an H.264 film's quieter frames (its rate control smoothing the grain harder on
#: some) by 20-25 % of it. A video-rate transfer's pulldown scan keeps a quarter (telecine.REPEAT_RATIO): there a
#: repeat re-encoded from H.264 changes by up to 24 %, and repeats are what it looks for
DUPLICATE_RATIO = 0.1


def top_field(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """The frame's top field (its even lines, OpenCV's row 0 first) with the odd lines interpolated between them.

    Parameters
    ----------
    image : ndarray, shape (h, w) or (h, w, c), uint8
    """
    out = image.copy()
    even = image[0::2].astype(np.uint16)
    below = np.concatenate([even[1:], even[-1:]], axis=0)  # the last odd line, if any, copies the line above
    out[1::2] = ((even[: out[1::2].shape[0]] + below[: out[1::2].shape[0]] + 1) // 2).astype(np.uint8)
    return out


@dataclass
class DecodeReport:
    """Faults found while decoding, filled in as the frames are read.

    Attributes
    ----------
    frames_read : int
    decode_error : str
        Empty if the whole film decoded; otherwise what failed and at which frame.
    timestamp_faults : list of (int, float)
        Frames whose container timestamp is off the frame-rate grid by more than
        a quarter frame: (frame, offset in frames).
    frame_difference : list of float
        Mean absolute change of the green channel (grey for a grey film) from the
        previous frame, on every 4th pixel of 16 rows spread over the frame, per
        frame handed out (NaN for the first). Sampled in the consumer's thread.
        Whole rows, not a grid: a just-decoded frame is not in this core's cache,
        and a 16x16 grid's 8,000 scattered reads cost 0.23 ms at 1080p, the same
        number of samples along rows 0.04 ms.
    """

    frames_read: int = 0
    decode_error: str = ""
    timestamp_faults: list[tuple[int, float]] = field(default_factory=list)
    frame_difference: list[float] = field(default_factory=list)
    duplicated: list[int] | None = None  # as found by an earlier decode (a run file's record), instead of the differences

    @property
    def complete(self) -> bool:
        return not self.decode_error

    def duplicated_frames(self, ratio: float = DUPLICATE_RATIO) -> list[int]:
        """Frames that repeat the previous one: change below ``ratio`` times the median change."""
        if self.duplicated is not None:
            return list(self.duplicated)
        diffs = np.asarray(self.frame_difference[1:], dtype=float)
        if diffs.size < 3:
            return []
        median = float(np.median(diffs))
        if median <= 0:
            return []
        return [int(i) + 1 for i in np.nonzero(diffs < ratio * median)[0]]


def probe(path: str | os.PathLike) -> FilmInfo:
    """Open a film and read what its container declares.

    Raises
    ------
    DrogueError
        If the file is missing or OpenCV cannot open it as a video.
    """
    path = Path(path)
    if not path.is_file():
        raise DrogueError(f"{path}: video file not found")
    if path.stat().st_size == 0:
        raise DrogueError(f"{path}: the file is empty (0 bytes)")
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise DrogueError(f"{path}: not a readable video (FFmpeg cannot open it: not a film, or cut short before its index)")
        fourcc = int(capture.get(cv2.CAP_PROP_FOURCC))
        codec = "".join(chr((fourcc >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00")
        info = FilmInfo(
            path=path,
            width_px=int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            height_px=int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            fps=float(capture.get(cv2.CAP_PROP_FPS)),
            frame_count=max(0, int(capture.get(cv2.CAP_PROP_FRAME_COUNT))),
            codec=codec,
        )
    finally:
        capture.release()
    if info.width_px <= 0 or info.height_px <= 0:
        raise DrogueError(f"{path}: the container gives no frame size (corrupt header?)")
    return info


class FilmReader:
    """Decode a film frame by frame, in order, in a background thread.

    Iterate to get :class:`Frame` records; :attr:`report` holds the faults found.
    Only a few frames are held at a time (streaming).

    Parameters
    ----------
    path : path
    fps : float or None
        The camera's frame rate, kept for the caller (default: the container's). Timestamps are
        checked against the container's own rate: they are the movie's times, not the camera's.
    queue_frames : int
        Decoded frames buffered ahead of the consumer.
    skip : iterable of int
        Video frames not handed out (a pulldown's repeated frames: :mod:`drogue.tracking.frames.telecine`).
    deinterlace : bool
        Hand out each frame's top field, its other lines interpolated.
    """

    def __init__(self, path: str | os.PathLike, fps: float | None = None, queue_frames: int = 4, skip=(), deinterlace: bool = False):
        self.info = probe(path)
        self.fps = fps or self.info.fps
        self.skip = frozenset(int(k) for k in skip)
        self.deinterlace = deinterlace
        self.report = DecodeReport()
        self._queue: queue.Queue = queue.Queue(maxsize=queue_frames)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _decode(self) -> None:
        capture = cv2.VideoCapture(str(self.info.path))
        index = 0
        try:
            while not self._stop.is_set():
                ok, image = capture.read()
                if not ok or image is None:
                    if self.info.frame_count and index < self.info.frame_count:
                        self.report.decode_error = (
                            f"{self.info.path}: decoding failed at frame {index} of the {self.info.frame_count} "
                            "the container declares (truncated or corrupt file)"
                        )
                    break
                if image.shape[:2] != (self.info.height_px, self.info.width_px):
                    self.report.decode_error = (
                        f"{self.info.path}: frame {index} is {image.shape[1]}x{image.shape[0]}, "
                        f"the film is {self.info.width_px}x{self.info.height_px}"
                    )
                    break
                if self.deinterlace:
                    image = top_field(image)
                stamp = capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
                if self.info.fps > 0 and np.isfinite(stamp) and index > 0:
                    offset = stamp * self.info.fps - index
                    if abs(offset) > 0.25:
                        self.report.timestamp_faults.append((index, float(offset)))
                self._put(Frame(index=index, container_time_s=stamp, image=image))
                index += 1
        except cv2.error as exc:  # corrupt data inside the stream
            self.report.decode_error = f"{self.info.path}: decoding failed at frame {index}: {str(exc).strip().splitlines()[-1]}"
        finally:
            capture.release()
            self.report.frames_read = index
            self._put(None)

    def _put(self, item: Frame | None) -> None:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def __iter__(self) -> Iterator[Frame]:
        self._thread = threading.Thread(target=self._decode, name="film-decoder", daemon=True)
        self._thread.start()
        previous: NDArray[np.int16] | None = None
        film_index = 0
        try:
            while (item := self._queue.get()) is not None:
                if item.index in self.skip:
                    continue
                item = Frame(index=film_index, container_time_s=item.container_time_s, image=item.image, video_index=item.index)
                film_index += 1
                image = item.image
                step = max(1, image.shape[0] // 16)
                rows = image[step // 2 :: step, ::4]
                sample = (rows[..., 1] if image.ndim == 3 else rows).astype(np.int16)
                self.report.frame_difference.append(float("nan") if previous is None else float(np.mean(np.abs(sample - previous))))
                previous = sample
                yield item
        finally:
            self.close()

    @property
    def film_frame_count(self) -> int:
        """Film frames the container's count holds once the skipped video frames are left out (0 if unknown)."""
        return max(0, self.info.frame_count - len(self.skip)) if self.info.frame_count else 0

    def close(self) -> None:
        """Stop decoding (safe to call twice)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None


def read_film_frames(path: str | os.PathLike, first: int, last: int, skip=(), deinterlace: bool = False) -> list[Frame]:
    """Film frames ``first`` .. ``last`` (inclusive, film numbering: the ``skip``-ped video frames left out), decoded
    from a seek to the first of them.

    A re-track from hand marks needs a few hundred frames of a long film, forwards and backwards; decoding
    from the start would cost the whole film's decode. The seek is checked: the container's timestamp of the
    first frame decoded must be that frame's (to a quarter frame); a container that cannot seek to the frame
    (its timestamps say otherwise) is decoded from its start instead.

    Raises
    ------
    DrogueError
        A frame of the range cannot be decoded.
    """
    info = probe(path)
    skipped = frozenset(int(k) for k in skip)
    wanted: list[int] = []  # the video frames of the film frames asked for, the skipped ones left out
    film, index = 0, 0
    while film <= last:
        if index not in skipped:
            if film >= first:
                wanted.append(index)
            film += 1
        index += 1
    start = wanted[0]
    if start > 0:
        capture = cv2.VideoCapture(str(path))
        capture.set(cv2.CAP_PROP_POS_FRAMES, start)
        if int(round(capture.get(cv2.CAP_PROP_POS_FRAMES))) != start:
            capture.release()
        else:
            frames = _decoded(info, capture, start, wanted, first, deinterlace, check_seek=True)
            if frames is not None:
                return frames
    # no seek asked for, or the container cannot seek to the frame: decoded from its start
    return _decoded(info, cv2.VideoCapture(str(path)), 0, wanted, first, deinterlace, check_seek=False)


def _decoded(
    info: FilmInfo, capture: cv2.VideoCapture, position: int, wanted: list[int], first: int, deinterlace: bool, check_seek: bool
) -> list[Frame] | None:
    """The ``wanted`` video frames (film frames from ``first``) read from ``capture``, which is at video frame
    ``position``; None when ``check_seek`` and the first frame's timestamp says the seek landed elsewhere."""
    keep, frames, film_index = set(wanted), [], first
    try:
        while position <= wanted[-1]:
            ok, image = capture.read()
            if not ok or image is None:
                raise DrogueError(
                    f"{info.path}: video frame {position} could not be decoded (film frames {first}..{first + len(wanted) - 1} asked for)"
                )
            if check_seek and not frames and info.fps > 0:
                stamp = capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
                if np.isfinite(stamp) and abs(stamp * info.fps - position) > 0.25:
                    return None
            if position in keep:
                if deinterlace:
                    image = top_field(image)
                frames.append(Frame(index=film_index, container_time_s=float("nan"), image=image, video_index=position))
                film_index += 1
            position += 1
    finally:
        capture.release()
    return frames


def decode_only_throughput(path: str | os.PathLike, max_frames: int | None = None) -> float:
    """Frames per second of plain ``cv2.VideoCapture.read`` on a film (the benchmark baseline)."""
    capture = cv2.VideoCapture(str(path))
    started = time.perf_counter()
    n = 0
    while max_frames is None or n < max_frames:
        ok, _ = capture.read()
        if not ok:
            break
        n += 1
    elapsed = time.perf_counter() - started
    capture.release()
    return n / elapsed if elapsed > 0 else float("nan")
