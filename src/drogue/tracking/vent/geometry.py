"""The vent's geometry on the image: the outline shape and the lines' confluence a vent has where it is seen, and
which canopy may cover which vent (part of the correlate stage; :func:`drogue.tracking.pipeline.track_film` uses both)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.angles import ray_to_riser_direction
from drogue.camera import Camera, normalized_to_pixels, pixels_to_camera_rays, pixels_to_normalized, project_camera_points
from drogue.vehicle import Vehicle

#: Side of the image cells over which a vent's predicted geometry is taken as constant, pixels
#: (on the pa1 and harsh films the outline offset then differs from its exact value by 0.01 px at most).
GEOMETRY_CELL_PX = 32
#: Radii of the canopy's polar grid (:attr:`VentGeometry.canopy_grid_px`),
#: as fractions of the inflated radius: from just outside the vent to just past the rim.
CANOPY_GRID_RADII = np.linspace(0.14, 1.15, 28)
#: Angles of the canopy's polar grid, radians.
CANOPY_GRID_ANGLES = np.linspace(0.0, 2 * np.pi, 96, endpoint=False)


@dataclass(frozen=True)
class VentGeometry:
    """What the geometry predicts about a vent's image at a pixel.

    Attributes
    ----------
    shape : (float, float)
        Minor/major axis ratio and major-axis angle (deg) of the vent's outline.
    confluence_px : (float, float)
        Image of the suspension lines' confluence.
    range_m : float
        Camera to vent, metres.
    canopy_radius_px : float
        Apparent radius of the inflated canopy, pixels.
    outline_offset_px : (float, float)
        Centre of the vent outline's image minus the image of the vent centre, pixels
        (perspective and distortion move the one from the other, by up to about
        0.1 px far off the axis; subtract it from a fitted outline centre).
    canopy_axes_px : (float, float)
        Full major and minor axes of the canopy's image, pixels: off the axis the
        projection stretches it (at the edge of the PA-1 frame to about twice
        ``2 canopy_radius_px`` radially).
    canopy_grid_px : ndarray, shape (radii, angles, 2) or None
        Where points of the canopy's disk at polar coordinates about the vent (radii
        :data:`CANOPY_GRID_RADII` of the inflated radius, angles
        evenly spaced) are seen, as offsets from the vent's image, pixels: the canopy's
        own polar grid under the camera's perspective and distortion.
    """

    shape: tuple[float, float]
    confluence_px: tuple[float, float]
    range_m: float = float("nan")
    canopy_radius_px: float = float("nan")
    outline_offset_px: tuple[float, float] = (0.0, 0.0)
    canopy_axes_px: tuple[float, float] = (float("nan"), float("nan"))
    canopy_grid_px: NDArray[np.float32] | None = field(default=None, compare=False, repr=False)


def vent_geometry(camera: Camera, vehicle: Vehicle, c: int, ideal_pixels: bool = False):
    """A function (u, v) -> :class:`VentGeometry` for chute ``c``.

    The vent seen at (u, v) lies on that pixel's ray at the trailing distance from the
    attach point; its rim circle, projected by the camera model, gives the outline's
    shape, and the confluence (the suspension line length in front of it, along the
    riser) its image. ``ideal_pixels``: (u, v) are undistorted pinhole pixels.
    It is evaluated once per ``GEOMETRY_CELL_PX`` square cell of the image, at the cell's
    centre, and reused anywhere in the cell with the confluence shifted with the vent
    (a vent oscillating under its drogue revisits the same hundred or so cells).
    """
    chute = vehicle.chutes[c]
    mounting = camera.require_mounting()
    R = mounting.rotation
    t = np.linspace(0, 2 * np.pi, 48, endpoint=False)

    def to_pixels(p_c: NDArray) -> NDArray:
        if ideal_pixels:
            return normalized_to_pixels(camera, p_c[..., :2] / p_c[..., 2:3])
        return project_camera_points(camera, p_c)

    cells: dict[tuple[int, int], VentGeometry] = {}  # the geometry at each cell's centre: it changes slowly across the image

    def geometry(u: float, v: float) -> VentGeometry:
        key = (int(u // GEOMETRY_CELL_PX), int(v // GEOMETRY_CELL_PX))
        cu, cv = (key[0] + 0.5) * GEOMETRY_CELL_PX, (key[1] + 0.5) * GEOMETRY_CELL_PX
        g = cells.get(key)
        if g is None:
            g = cells[key] = _evaluate(cu, cv)
        # the confluence moves with the vent; its offset from it changes slowly
        du, dv = u - cu, v - cv
        return VentGeometry(
            shape=g.shape,
            confluence_px=(g.confluence_px[0] + du, g.confluence_px[1] + dv),
            range_m=g.range_m,
            canopy_radius_px=g.canopy_radius_px,
            outline_offset_px=g.outline_offset_px,
            canopy_axes_px=g.canopy_axes_px,
            canopy_grid_px=g.canopy_grid_px,
        )

    def _evaluate(u: float, v: float) -> VentGeometry:
        if ideal_pixels:
            xy = pixels_to_normalized(camera, np.array([u, v]))
            ray_c = np.array([xy[0], xy[1], 1.0])
        else:
            ray_c = pixels_to_camera_rays(camera, np.array([u, v]))
        ray_b = R @ (ray_c / np.linalg.norm(ray_c))
        d = ray_to_riser_direction(mounting.position_m, ray_b, chute.attach_point_m, chute.trailing_distance_m)
        vent_b = chute.attach_point_m + chute.trailing_distance_m * d
        vent_c = R.T @ (vent_b - mounting.position_m)
        n_c = R.T @ d
        e1 = np.array([n_c[2], 0.0, -n_c[0]]) / math.hypot(n_c[2], n_c[0])  # y_C x n
        e2 = np.cross(n_c, e1)
        circle = np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2
        rim = vent_c + chute.vent_diameter_m / 2 * circle
        canopy = vent_c + chute.inflated_diameter_m / 2 * circle
        grid_dirs = np.cos(CANOPY_GRID_ANGLES)[None, :, None] * e1 + np.sin(CANOPY_GRID_ANGLES)[None, :, None] * e2
        grid = vent_c + (chute.inflated_diameter_m / 2 * CANOPY_GRID_RADII)[:, None, None] * grid_dirs
        # one projection for the vent rim, the canopy's, the vent centre, the confluence and the canopy's grid
        projected = to_pixels(np.vstack([rim, canopy, vent_c, vent_c - n_c * chute.suspension_line_length_m, grid.reshape(-1, 3)]))
        grid_px = projected[2 * t.size + 2 :].reshape(grid.shape[0], grid.shape[1], 2)
        projected = projected[: 2 * t.size + 2]
        n = t.size
        (ex, ey), (a, b), angle = cv2.fitEllipse(projected[:n].astype(np.float32))
        shape = (b / a, angle) if a >= b else (a / b, angle + 90.0)
        _, canopy_axes, _ = cv2.fitEllipse(projected[n : 2 * n].astype(np.float32))
        centre, confluence = projected[-2], projected[-1]
        range_m = float(np.linalg.norm(vent_c))
        return VentGeometry(
            shape=shape,
            confluence_px=(float(confluence[0]), float(confluence[1])),
            range_m=range_m,
            canopy_radius_px=float(camera.fx_px * chute.inflated_diameter_m / 2 / range_m),
            outline_offset_px=(float(ex - centre[0]), float(ey - centre[1])),
            canopy_axes_px=(float(max(canopy_axes)), float(min(canopy_axes))),
            canopy_grid_px=(grid_px - centre).astype(np.float32),
        )

    return geometry


def covering_matrix(lost: list[bool], predicted: list[tuple[float, float]], geometry: list) -> list[list[bool]]:
    """covering[n][c]: canopy n is nearer than vent c and spans its predicted place (pixels).

    A lost vent's canopy covers nothing: its position is its last measurement carried
    along (:meth:`~drogue.tracking.vent.correlate.VentTracker.carry`), not where its canopy is.
    """
    C = len(predicted)
    return [
        [
            n != c
            and not lost[n]
            and geometry[n].range_m < geometry[c].range_m
            and math.hypot(predicted[n][0] - predicted[c][0], predicted[n][1] - predicted[c][1]) < geometry[n].canopy_radius_px
            for c in range(C)
        ]
        for n in range(C)
    ]
