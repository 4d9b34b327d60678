"""The detect stage: find both drogues, and their vents, in a frame by themselves.

From cues every drogue film has, whatever its colours: a canopy's edges (gores, seams,
ribbons, bands, its rim) run to its vent or round it, so where they vote for a centre
(:func:`~drogue.tracking.vent.structure.vote_peaks`, on structure maps in units of their own noise)
are the candidates; each is moved to the point about which the image is most nearly rings
plus gores, and scored by that and by a sharp rim all round at the canopy's predicted size
(:func:`~drogue.tracking.vent.symmetry.find_canopies`). That point is the vent to a few tenths
of a pixel; the first frame's vent-edge fit (:func:`drogue.tracking.pipeline.track_film`) refines it
where the hole shows.

Identities: the chute whose attach point lies further along +y_B is given the
detection with the larger yaw (risers attached either side of the symmetry plane
spread apart on their sides), unless the user gives ``--init`` in vehicle order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, pixels_to_angles
from drogue.errors import DrogueError
from drogue.tracking.vent.geometry import vent_geometry
from drogue.tracking.vent.structure import FilmNoise
from drogue.tracking.vent.symmetry import find_canopies
from drogue.vehicle import Vehicle

#: Every drogue found must score at least this share of the best one's.
SAME_FILM_SHARE = 0.6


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
        (:attr:`~drogue.tracking.vent.symmetry.CanopyFit.score`, 0..1).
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
    return (camera.fx_px * chute.inflated_diameter_m / chute.trailing_distance_m, camera.fx_px * chute.vent_diameter_m / chute.trailing_distance_m)


def find_drogues(image: NDArray[np.uint8], camera: Camera, vehicle: Vehicle, frame: int = 0, noise: FilmNoise | None = None) -> list[VentDetection]:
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
    found = [
        (c.u_px, c.v_px, c.fit.score)
        for c in find_canopies(image, (0, 0, image.shape[1], image.shape[0]), vent_geometry(camera, vehicle, 0), vent_px, noise, n)
    ]
    # a film's drogues show alike (within 0.66 of each other on every dev look); a much poorer second
    # one is a cloud taken for the drogue not yet in view
    found = [f for f in found if f[2] >= SAME_FILM_SHARE * found[0][2]]
    if len(found) < n:
        raise DrogueError(
            f"frame {frame}: found {len(found)} drogue vents, the vehicle has {n} "
            "(overlapping, out of view or too faint); give them with --init u,v u,v"
        )
    return assign_identities(found[:n], [canopy_px] * n, camera, vehicle, frame)


def assign_identities(
    points: list[tuple[float, float, float]], diameters: list[float], camera: Camera, vehicle: Vehicle, frame: int
) -> list[VentDetection]:
    """Give detections the vehicle's chute names: larger yaw to the chute further along +y_B."""
    uv = np.array([[p[0], p[1]] for p in points])
    _, yaw = pixels_to_angles(camera, uv)
    by_yaw = np.argsort(-yaw)
    by_side = sorted(range(len(vehicle.chutes)), key=lambda i: -vehicle.chutes[i].attach_point_body_m[1])
    out: list[VentDetection | None] = [None] * len(vehicle.chutes)
    for chute_index, detection_index in zip(by_side, by_yaw):
        u, v, score = points[detection_index]
        out[chute_index] = VentDetection(
            chute=vehicle.chutes[chute_index].name, u_px=u, v_px=v, canopy_diameter_px=diameters[detection_index], score=score, frame=frame
        )
    return [d for d in out if d is not None]
