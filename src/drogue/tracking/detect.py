"""The detect stage: find both drogues, and their vents, in a frame by themselves.

From cues every drogue film has, whatever its colours: a canopy's edges (gores, seams,
ribbons, bands, its rim) run to its vent or round it, so where they vote for a centre
(:func:`~drogue.tracking.structure.vote_peaks`, on structure maps in units of their own noise)
are the candidates; each is moved to the point about which the image is most nearly rings
plus gores, and scored by that and by a sharp rim all round at the canopy's predicted size
(:func:`~drogue.tracking.symmetry.find_canopies`). That point is the vent to a few tenths
of a pixel; the first frame's vent-edge fit (:func:`drogue.tracking.pipeline.track_film`) refines it
where the hole shows.

Identities: the chute whose attach point lies further along +y_B is given the
detection with the larger yaw (risers attached either side of the symmetry plane
spread apart on their sides), unless the user gives ``--init`` in vehicle order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, pixels_to_angles
from drogue.errors import DrogueError
from drogue.tracking.geometry import vent_geometry
from drogue.tracking.structure import FilmNoise, riser_darkness
from drogue.tracking.symmetry import find_canopies
from drogue.vehicle import Vehicle

#: Every drogue found must score at least this share of the best one's.
SAME_FILM_SHARE = 0.6
#: A point from which the image is this many grey levels dark (or more) in the direction opposite to a chute's
#: riser is on a riser, not at a vent: from a vent the riser leaves toward its attach point only, and behind it
#: lies the canopy's fabric. In heavy grain a riser's straight dark line can outvote a small canopy's centre; on the
#: dev looks points on a riser show 43-62 levels, true vents up to 29 (a dark gore opposite the riser).
RISER_BEHIND_LEVELS = 36.0


@dataclass(frozen=True)
class VentDetection:
    """A drogue found in a frame.

    Attributes
    ----------
    chute : str
        Chute name (vehicle order).
    u_px, v_px : float
        Vent centre, distorted pixels.
    canopy_diameter_px : float
        Apparent canopy diameter the detector expected, pixels.
    score : float
        How clearly a canopy is centred there
        (:attr:`~drogue.tracking.symmetry.CanopyFit.score`, 0..1).
    frame : int
    """

    chute: str
    u_px: float
    v_px: float
    canopy_diameter_px: float
    score: float
    frame: int


def expected_sizes_px(camera: Camera, vehicle: Vehicle) -> tuple[float, float]:
    """Apparent canopy and vent diameters at the nominal trailing distance, pixels (chute 1)."""
    chute = vehicle.chutes[0]
    return (camera.fx_px * chute.inflated_diameter_m / chute.trailing_distance_m,
            camera.fx_px * chute.vent_diameter_m / chute.trailing_distance_m)  # fmt: skip


def find_drogues(image: NDArray[np.uint8], camera: Camera, vehicle: Vehicle, frame: int = 0,
                 noise: FilmNoise | None = None) -> list[VentDetection]:  # fmt: skip
    """Find every chute's vent in a frame, in vehicle order.

    Parameters
    ----------
    image : ndarray, shape (height, width, 3) or (height, width), uint8
    camera : Camera
    vehicle : Vehicle
    frame : int
        Frame number, for messages.
    noise : FilmNoise or None
        The film's noise (None: measured on this frame).

    Raises
    ------
    DrogueError
        If fewer canopies than the vehicle has chutes can be told apart, naming
        the frame (``--init`` gives the vents by hand).
    """
    canopy_px, vent_px = expected_sizes_px(camera, vehicle)
    noise = FilmNoise(image) if noise is None else noise
    n = len(vehicle.chutes)
    geometry = [vent_geometry(camera, vehicle, c) for c in range(n)]
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    found: list[tuple[float, float, float]] = []
    for more in (0, 6):  # points on a riser left out; when some were, the search goes deeper (a riser votes strongly)
        candidates = find_canopies(image, (0, 0, image.shape[1], image.shape[0]), geometry[0], vent_px, noise, n + more)
        found = [(c.u_px, c.v_px, c.fit.score) for c in candidates if not on_a_riser(gray, c.u_px, c.v_px, geometry)]
        if len(found) == len(candidates) or len(found) >= n + 1:
            break
    found = found[:n + 1]
    # a film's drogues show alike (within 0.66 of each other on every dev look); a much poorer second
    # one is a cloud taken for the drogue not yet in view
    found = [f for f in found if f[2] >= SAME_FILM_SHARE * found[0][2]]
    if len(found) < n:
        raise DrogueError(
            f"frame {frame}: found {len(found)} drogue vents, the vehicle has {n} "
            "(overlapping, out of view or too faint); give them with --init u,v u,v"
        )
    return assign_identities(found[:n], [canopy_px] * n, camera, vehicle, frame)


def on_a_riser(gray: NDArray, u: float, v: float, geometry: list) -> bool:
    """Whether (u, v) lies on a riser rather than at a vent: dark (by :data:`RISER_BEHIND_LEVELS`) in the
    direction opposite to some chute's riser from there, where a vent has its canopy's fabric.

    ``geometry`` per chute: :func:`~drogue.tracking.geometry.vent_geometry`'s callable."""
    behind = []
    for g in geometry:
        confluence = g(u, v).confluence_px
        behind.append(math.degrees(math.atan2(confluence[1] - v, confluence[0] - u)) + 180.0)
    major, minor = geometry[0](u, v).canopy_axes_px
    return max(riser_darkness(gray, u, v, math.sqrt(major * minor), behind)) >= RISER_BEHIND_LEVELS


def assign_identities(points: list[tuple[float, float, float]], diameters: list[float], camera: Camera,
                      vehicle: Vehicle, frame: int) -> list[VentDetection]:  # fmt: skip
    """Give detections the vehicle's chute names: larger yaw to the chute further along +y_B."""
    uv = np.array([[p[0], p[1]] for p in points])
    _, yaw = pixels_to_angles(camera, uv)
    by_yaw = np.argsort(-yaw)
    by_side = sorted(range(len(vehicle.chutes)), key=lambda i: -vehicle.chutes[i].attach_point_body_m[1])
    out: list[VentDetection | None] = [None] * len(vehicle.chutes)
    for chute_index, detection_index in zip(by_side, by_yaw):
        u, v, score = points[detection_index]
        out[chute_index] = VentDetection(chute=vehicle.chutes[chute_index].name, u_px=u, v_px=v,
                                         canopy_diameter_px=diameters[detection_index], score=score, frame=frame)  # fmt: skip
    return [d for d in out if d is not None]
