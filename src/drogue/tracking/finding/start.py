"""The start: both vents found by themselves (or given), confirmed over the next frames, and refined.

A start decided on one frame can take a cloud, the sun's glare or a knot of grain for a canopy,
and report it as tracked. :class:`StartConfirmation` holds a start found by
:func:`~drogue.tracking.finding.detect.find_drogues` until every chute's canopy has been found again,
by its centre of symmetry, on each of the next :data:`CONFIRM_FRAMES` - 1 frames where its
motion takes it; the pipeline then starts the trackers on the first of those frames and tracks
the others as usual. A start that is not confirmed is dropped, and the drogues are looked for
again on the next frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, pixels_to_undistorted_pixels
from drogue.errors import DrogueError
from drogue.tracking.canopy.rim import RIM_RAYS, RimSearch, fit_rim
from drogue.tracking.finding.detect import find_drogues
from drogue.tracking.options import TrackOptions
from drogue.tracking.vent.correlate import UncertaintyModel, grey_crop
from drogue.tracking.vent.edge import fit_vent_edge
from drogue.tracking.vent.geometry import VentGeometry
from drogue.tracking.vent.structure import FilmNoise
from drogue.tracking.vent.symmetry import IN_VIEW_TO_FIND, canopy_centre_near
from drogue.vehicle import Vehicle

#: Frames a start is found on, the first included, before the trackers start on it (the first).
CONFIRM_FRAMES = 4
#: How far a canopy found again may lie from where its motion over the last frames predicts it (from where it
#: was, on the first step), pixels: the re-acquisition's agreement (vents move up to ~10 px a frame). Searched
#: further, the centre of symmetry can run off to a more symmetric patch of grain.
CONFIRM_PX = 12.0
#: A canopy found again scores at least this share of its score at the start (in heavy grain a small canopy's
#: score wanders by a third from frame to frame, about the least a canopy is taken for at the start).
CONFIRM_SCORE_SHARE = 0.6


@dataclass
class StartConfirmation:
    """A start being confirmed: each chute's vent on the frames so far, and the frames held meanwhile.

    Attributes
    ----------
    positions : list of list of (u, v)
        Per frame so far, each chute's vent (pixels of the frames as tracked).
    scores : list of float
        Each chute's canopy's score at the start (:attr:`~drogue.tracking.vent.symmetry.CanopyFit.score`).
    frame : int
        The frame the start was found on.
    """

    positions: list[list[tuple[float, float]]]
    scores: list[float]
    frame: int = 0

    @property
    def confirmed(self) -> bool:
        return len(self.positions) >= CONFIRM_FRAMES

    def predicted(self, c: int) -> tuple[float, float]:
        """Where chute c's vent should be on the next frame (where it was, before its motion is known), pixels."""
        (u1, v1) = self.positions[-1][c]
        if len(self.positions) < 2:
            return u1, v1
        (u0, v0) = self.positions[-2][c]
        return 2 * u1 - u0, 2 * v1 - v0

    def found_again(self, image: NDArray[np.uint8], geometry: list, noise: FilmNoise) -> bool:
        """Look for every chute's canopy where its motion takes it on this frame (its centre of symmetry
        within :data:`CONFIRM_PX` of the prediction, in view, scoring :data:`CONFIRM_SCORE_SHARE` of its start,
        no nearer the other vent than half a canopy); True when all are found (their positions appended),
        False when one is not (the start is dropped)."""
        found = []
        for c in range(len(self.positions[0])):
            pu, pv = self.predicted(c)
            least = CONFIRM_SCORE_SHARE * self.scores[c]
            centre = canopy_centre_near(image, noise, geometry[c], pu, pv, CONFIRM_PX, min_score=least)
            if centre is None or centre.fit.in_view < IN_VIEW_TO_FIND or math.hypot(centre.u_px - pu, centre.v_px - pv) > CONFIRM_PX:
                return False
            size = geometry[c](centre.u_px, centre.v_px).canopy_axes_px[1]
            if any(math.hypot(centre.u_px - a, centre.v_px - b) < size / 2 for o, (a, b) in enumerate(self.positions[-1]) if o != c):
                return False  # the other chute's canopy
            found.append((centre.u_px, centre.v_px))
        self.positions.append(found)
        return True


def initial_vents(
    image: NDArray[np.uint8], camera: Camera, vehicle: Vehicle, options: TrackOptions, frame: int, vent_px: float, noise: FilmNoise
) -> list[tuple[float, float, float]]:
    """Every chute's vent on a frame and its canopy's score: found by the detector, or ``--init``'s refined by
    the vent-edge fit (score NaN).

    Raises
    ------
    DrogueError
        The detector's, when it cannot tell the drogues apart on this frame.
    """
    if options.init is None:
        detections = find_drogues(image, camera, vehicle, frame, noise)
        return [(d.u_px, d.v_px, d.score) for d in detections]
    out = []
    gray = grey_crop(image, 0, 0, image.shape[1], image.shape[0])
    for u, v in options.init:  # checked by check_init before the run file was opened
        if options.undistort == "frames":
            u, v = pixels_to_undistorted_pixels(camera, np.array([u, v]))
        fit = fit_vent_edge(gray, float(u), float(v), vent_px, iterations=3)
        if fit is None or np.hypot(fit.u_px - u, fit.v_px - v) > 2 * vent_px:
            out.append((float(u), float(v), float("nan")))
        else:
            out.append((fit.u_px, fit.v_px, float("nan")))
    return out


def check_init(options: TrackOptions, vehicle: Vehicle, size: tuple[int, int]) -> None:
    """``--init``'s vents, one per chute and inside the frame (film pixels)."""
    if options.init is None:
        return
    if len(options.init) != len(vehicle.chutes):
        raise DrogueError(f"--init: {len(options.init)} vents given, the vehicle has {len(vehicle.chutes)} chutes")
    width, height = size
    for (u, v), chute in zip(options.init, vehicle.chutes):
        if not (0 <= u < width and 0 <= v < height):
            raise DrogueError(f"--init {u:g},{v:g}: outside the {width}x{height} frame ({chute.name})")


def not_started(error: DrogueError, first_frame: int, frame: int) -> DrogueError:
    """The detector's error, saying which frames were searched when there were several."""
    return DrogueError(f"{error}" + (f" (looked for on frames {first_frame}-{frame})" if frame > first_frame else ""))


def refine_start(image: NDArray[np.uint8], u: float, v: float, vent_px: float, geometry, uncertainty: UncertaintyModel) -> tuple[float, float, float]:
    """The first frame's vent, refitted with the geometry (as every later frame is), and its sigma (pixels).

    Fitted, the sigma is the fit's as on any frame (its residual, and how far it moved the start
    the detector or ``--init`` gave: a rough start costs sigma, never a silent bias); not fitted,
    the start stands with a quarter of the vent's diameter, the scale of the detectors' scatter.
    """
    gray = grey_crop(image, 0, 0, image.shape[1], image.shape[0])
    g: VentGeometry = geometry(u, v)
    fit = fit_vent_edge(gray, u, v, vent_px, iterations=3, shape=g.shape, exclude_toward=g.confluence_px)
    shift = np.hypot(fit.u_px - u, fit.v_px - v) if fit is not None else np.inf
    if shift > max(2.0, vent_px / 3):  # the detectors' scatter is a few pixels; a fit further off is another edge
        return u, v, vent_px / 4
    return fit.u_px - g.outline_offset_px[0], fit.v_px - g.outline_offset_px[1], uncertainty.fitted_px(fit.residual_px, shift)


# --- the canopies' size at the start, against the vehicle file's ------------------------------

#: Multiples of the vehicle file's canopy radius the rim is searched about (each search spans 0.6..1.45 of its
#: radius): together from 0.3 to 2.9 times the vehicle file's canopy, the random looks' 0.48..2.0 within it
SIZE_SEARCH_SCALES = (0.5, 0.7, 1.0, 1.4, 2.0)
#: A ring counts as clean where the ellipse fits it to within this robust RMS, px, on at least half the rays
CLEAN_RING_RESIDUAL_PX = 1.0
#: The canopy measured at least this many times the vehicle file's is larger than it: the measurement is the
#: outermost clean ring, a lower bound of the rim (a faint rim leaves an inner ribbon's ring: 0.75 of it at
#: worst over 44 random looks but for one chute of two, missed for a smaller ring), so a larger one is certain; at
#: pa1's motion the canopy spans 0.96..1.06 of it
LARGER_THAN_FILE = 1.25
#: Every chute's canopy measured at most this share of the vehicle file's is smaller than it (below the inner rings a
#: faint rim leaves, with a margin; one chute's alone may be a ring inside a rim the search missed)
SMALLER_THAN_FILE = 0.6


@dataclass(frozen=True)
class CanopySize:
    """A chute's canopy measured on the start frame against the vehicle file's (:func:`canopy_sizes`).

    Attributes
    ----------
    chute : str
    measured_px : float
        Diameter of the outermost clean ring about the vent (the ellipse's mean diameter at the focal length),
        px; NaN where none was found. A lower bound of the canopy's: a faint rim is missed for a ring inside it.
    expected_px : float
        The vehicle file's canopy at its trailing distance, px.
    """

    chute: str
    measured_px: float
    expected_px: float

    @property
    def ratio(self) -> float:
        return self.measured_px / self.expected_px


def canopy_sizes(image: NDArray[np.uint8], camera: Camera, vehicle: Vehicle, vents: list[tuple[float, float]]) -> list[CanopySize]:
    """Each chute's canopy measured about its vent on one frame, searched from 0.3 to 2.9 times the vehicle file's.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8
        The film's frame (distorted pixels).
    camera : Camera
    vehicle : Vehicle
    vents : list of (float, float)
        Each chute's vent, film pixels, in vehicle order.
    """
    sizes = []
    for chute, (u, v) in zip(vehicle.chutes, vents):
        radius_t = chute.inflated_diameter_m / 2 / chute.trailing_distance_m
        clean = []
        for scale in SIZE_SEARCH_SCALES:
            fit = fit_rim(image, RimSearch.at(camera, u, v, radius_t * scale))
            if fit is not None and fit.points >= RIM_RAYS // 2 and fit.residual_px < CLEAN_RING_RESIDUAL_PX:
                clean.append((fit.semi_major_t + fit.semi_minor_t) * camera.fx_px)
        sizes.append(CanopySize(chute.name, max(clean) if clean else math.nan, 2 * radius_t * camera.fx_px))
    return sizes


def size_mismatch(sizes: list[CanopySize], vehicle: Vehicle) -> str:
    """One line where the canopies are certainly larger, or smaller, than the vehicle file's ("" otherwise): larger
    where any chute's measures :data:`LARGER_THAN_FILE` times it, smaller where every chute's measures at most
    :data:`SMALLER_THAN_FILE` of it."""
    ratios = [s.ratio for s in sizes if np.isfinite(s.ratio)]
    if not ratios:
        return ""
    if max(ratios) >= LARGER_THAN_FILE:  # certain for one chute (a lower bound), so for the vehicle file's canopies
        word = "at least"
    elif len(ratios) == len(sizes) and all(r <= SMALLER_THAN_FILE for r in ratios):
        word = "about"
    else:
        return ""
    measured = " and ".join(f"{s.measured_px:.0f}" for s in sizes if np.isfinite(s.measured_px))
    return (
        f"the canopies on the first frame measure {word} {measured} px across, the vehicle file's "
        f"({vehicle.source or vehicle.name}) {sizes[0].expected_px:.0f} px: not this film's canopies? "
        "give the film's own with --vehicle"
    )
