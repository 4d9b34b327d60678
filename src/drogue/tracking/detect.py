"""The detect stage: find both drogues, and their vents, in a frame by themselves.

From cues every drogue film has, whatever its colours: a canopy is a compact blob dense
with edges (gores, seams, ribbons, its rim) against a smooth sky, and the radial edges of
its gores and seams run straight to the vent (:func:`~drogue.tracking.gores.find_vents_by_gores`,
on a structure map that takes every channel in units of its own noise). The point they
converge on is the vent, to a pixel or so; the first frame's vent-edge fit
(:func:`drogue.track.track_film`) refines it where the hole shows.

Identities: the chute whose attach point lies further along +y_B is given the
detection with the larger yaw (risers attached either side of the symmetry plane
spread apart on their sides), unless the user gives ``--init`` in vehicle order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, pixels_to_angles
from drogue.errors import DrogueError
from drogue.tracking.gores import GORE_MIN_CONVERGENCE, FilmNoise, find_vents_by_gores
from drogue.vehicle import Vehicle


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
        How clearly the canopy's radial edges converge there
        (:attr:`~drogue.tracking.gores.GoreVent.convergence`, 0..1).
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
    from drogue.tracking.geometry import vent_geometry

    canopy_px, vent_px = expected_sizes_px(camera, vehicle)
    geometry = vent_geometry(camera, vehicle, 0)

    def canopy_at(u: float, v: float) -> float:
        major, minor = geometry(u, v).canopy_axes_px
        return math.sqrt(major * minor)

    n = len(vehicle.chutes)
    found: list[tuple[float, float, float]] = []
    # best converging first; one vent per canopy (vents closer than 0.7 of a canopy diameter are the
    # same canopy's: two vents that close would put each canopy over the other's vent)
    for g in sorted(find_vents_by_gores(image, (0, 0, image.shape[1], image.shape[0]), canopy_at, vent_px, max_vents=3 * n, noise=noise),
                    key=lambda g: -g.convergence):  # fmt: skip
        if g.convergence >= GORE_MIN_CONVERGENCE and all(math.hypot(g.u_px - f[0], g.v_px - f[1]) > 0.7 * canopy_at(g.u_px, g.v_px) for f in found):
            found.append((g.u_px, g.v_px, g.convergence))
    if len(found) < n:
        raise DrogueError(
            f"frame {frame}: found {len(found)} drogue vents, the vehicle has {n} "
            "(overlapping, out of view or too faint); give them with --init u,v u,v"
        )
    return assign_identities(found[:n], [canopy_px] * n, camera, vehicle, frame)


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
