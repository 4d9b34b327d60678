"""How to track a film: the options every stage of the tracking pipeline reads."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from drogue import pa1
from drogue.tracking.vent.correlate import TrackerSettings

PA1_SYNC = pa1.SYNC


@dataclass(frozen=True)
class TrackOptions:
    """How to track a film.

    Attributes
    ----------
    init : list of (u, v) or None
        Vent pixels on the first frame, in vehicle chute order; None finds them.
    undistort : "points" or "frames"
        Track on the film as it is and undistort the tracked points (default), or
        undistort every frame first and track on the ideal view.
    image_every : int
        Store every Nth frame (JPEG) with the track annotations; 0 stores none.
    image_scale : float
        Size of the stored frames relative to the film's (0.5: 960x540 for a 1080p
        scan, a third of the cost of full size, which would take a quarter of the
        tracking's time); the annotations are drawn at the same scale.
    film_start_s : float
        Film time of the first frame, s.
    fps : float or None
        The camera's frame rate, frames/s: film time is frame / fps (default: the camera
        file's, else the container's unless it is a video rate: :func:`drogue.timebase.resolve_frame_rate`).
    settings : TrackerSettings
    forward_backward : bool
        Run the backward pass to measure drift.
    backward_stride : int
        The backward pass steps this many frames at a time (the forward pass steps every
        frame): 4 quarters its cost and still re-tracks every segment end to end, so
        drift and lock-on to the wrong thing still show; the forward-backward
        disagreement is then reported on every fourth frame (50 a second at 200 frames/s).
    scale_calibration : bool
        A film scanned at another resolution than the calibration's is tracked with
        the calibration scaled to it (otherwise it is refused).
    start_within_s : float
        Without ``init``: how far into the film (s of film) both drogues are looked for, on
        every 20th of a second, when they are not both in view on the first frame; the
        frames before they are found are recorded with both vents lost.
    deinterlace : bool
        Track each frame's top field (a transfer with a field pulldown: its combed frames).
    canopy : bool
        Also measure each canopy's rim next to its tracked vent, every frame (angular diameter, range, tilt and
        axis: :mod:`drogue.tracking.canopy.state`), into ``/canopy/<chute>``.
    register_weave : bool
        Register each frame's gate weave against what the frame shows fixed to the camera and take it out of the
        vents before the angles are made (:mod:`drogue.tracking.frames.weave`); where nothing fixed is in view,
        nothing is taken out and the run file says why.
    """

    init: list[tuple[float, float]] | None = None
    undistort: Literal["points", "frames"] = "points"
    image_every: int = 10
    image_scale: float = 0.5
    film_start_s: float = 0.0
    fps: float | None = None
    settings: TrackerSettings = field(default_factory=TrackerSettings)
    forward_backward: bool = True
    backward_stride: int = 4
    scale_calibration: bool = False
    start_within_s: float = 2.0
    deinterlace: bool = False
    canopy: bool = False
    register_weave: bool = True
