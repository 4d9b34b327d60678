"""The canopy's own state from the film: its rim (:mod:`drogue.tracking.canopy.rim`) read as the canopy's angular diameter,
its range under a constant inflated diameter, and its axis's tilt from the line of sight and direction.

A canopy of diameter D at range r is seen under the angle ``2 atan(D / 2 r)``; a canopy whose axis leans by theta
from the line of sight is seen as an ellipse whose minor axis is about ``cos(theta)`` of its major. From the rim's
ellipse in the vent's tangent plane the circle it is the image of follows exactly (:func:`circle_poses`);
:func:`canopy_state` gives the range, the angular diameter and the tilt with their sigmas, and the axis's two
readings (an ellipse does not say which way the canopy leans), the one the perspective points to first.
:class:`CanopyMeasurer` measures every chute's canopy on each frame next to its tracked vent.

This module is part of the tracking stage's core: arrays in, records out.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.angles import angles_to_direction, direction_to_angles
from drogue.camera import Camera, body_to_camera, camera_to_body
from drogue.tracking.canopy.rim import (
    REFINE_PX,
    RIM_RAYS,
    SEARCH_FRACTIONS,
    STEP_WINDOW_PX,
    RimFit,
    RimSearch,
    RimStatus,
    VentView,
    _ray_directions,
    fit_rim,
    rim_points,
    rim_points_beyond,
)
from drogue.vehicle import Vehicle


class CanopyRow(NamedTuple):
    """One canopy on one frame, as stored (``/canopy/<chute>``); NaN where not measured.

    Angles in degrees, range in metres; ``axis_*`` the axis's direction in the body frame in the vent direction's
    convention (pitch, yaw), ``axis_other_*`` the ellipse's other reading, ``axis_resolved`` whether the
    perspective told them apart.
    """

    angular_diameter_deg: float
    angular_diameter_sigma_deg: float
    range_m: float
    range_sigma_m: float
    tilt_deg: float
    tilt_sigma_deg: float
    axis_pitch_deg: float
    axis_yaw_deg: float
    axis_other_pitch_deg: float
    axis_other_yaw_deg: float
    axis_resolved: bool
    semi_major_px: float
    semi_minor_px: float
    rim_residual_px: float
    rim_seen: float
    status: int

    @classmethod
    def none(cls) -> CanopyRow:
        nan = float("nan")
        return cls(nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, False, nan, nan, nan, 0.0, int(RimStatus.NONE))


def ellipse_conic(centre: tuple[float, float], a: float, b: float, theta: float) -> NDArray[np.float64]:
    """The 3x3 symmetric matrix Q of an ellipse (centre, semi-axes a, b, major axis at ``theta`` rad): the points
    (x, y) on it are those with ``[x, y, 1] Q [x, y, 1]^T = 0``."""
    c, s = math.cos(theta), math.sin(theta)
    turn = np.array([[c, s], [-s, c]])
    m = turn.T @ np.diag([1 / a**2, 1 / b**2]) @ turn
    x0 = np.asarray(centre, dtype=np.float64)
    q = np.zeros((3, 3))
    q[:2, :2] = m
    q[:2, 2] = q[2, :2] = -m @ x0
    q[2, 2] = x0 @ m @ x0 - 1
    return q


def circle_poses(conic: NDArray[np.float64], radius: float) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The two circles of ``radius`` that a camera at the origin sees as ``conic`` (on the plane at unit distance):
    each one's centre and unit normal (the normal pointing away from the camera).

    The cone of rays through the conic, ``X^T Q X = 0``, has eigenvalues l1 >= l2 > 0 > l3 (Q's sign chosen so) and
    eigenvectors V; the circles' normals are ``V [+-sqrt((l1 - l2)/(l1 - l3)), 0, -sqrt((l2 - l3)/(l1 - l3))]``
    and their centres ``z0 V [+-(l3/l2) sqrt((l1 - l2)/(l1 - l3)), 0, -(l1/l2) sqrt((l2 - l3)/(l1 - l3))]``,
    ``z0 = l2 radius / sqrt(-l1 l3)`` (Chen, Wu and Wada, ICPR 2004): exact, whatever the tilt and the
    perspective. The two are one reading per side the circle may lean to; they coincide face-on.
    """
    # OpenCV's symmetric eigen-solver: LAPACK's, through numpy, costs a millisecond on a 3x3 when its threads contend
    _, values, vectors = cv2.eigen(np.ascontiguousarray(conic, dtype=np.float64))
    values, vectors = values.ravel(), vectors.T  # columns: the eigenvectors
    if (values > 0).sum() == 1:
        values = -values
    order = np.argsort(values)[::-1]
    (l1, l2, l3), vectors = values[order], vectors[:, order]
    g, h = math.sqrt(max(l1 - l2, 0.0) / (l1 - l3)), math.sqrt((l2 - l3) / (l1 - l3))
    z0 = l2 * radius / math.sqrt(-l1 * l3)
    poses = []
    for side in (1.0, -1.0):
        normal = vectors @ np.array([side * g, 0.0, -h])
        centre = z0 * (vectors @ np.array([side * (l3 / l2) * g, 0.0, -(l1 / l2) * h]))
        if centre[2] < 0:
            centre = -centre
        if normal[2] < 0:
            normal = -normal
        poses.append((centre, normal))
    return poses


def canopy_state(
    rim: RimFit, camera: Camera, diameter_m: float, vent_sigma_px: float = 0.0, previous_axis_c: NDArray[np.float64] | None = None
) -> CanopyRow:
    """The canopy's angular diameter, range, tilt and axis from its rim.

    Parameters
    ----------
    rim : RimFit
    camera : Camera
    diameter_m : float
        The canopy's inflated diameter (the vehicle file's), metres: the range assumes it constant.
    vent_sigma_px : float
        The vent's own uncertainty (the tracker's), pixels: what the two readings' centres are told apart against.
    previous_axis_c : ndarray, shape (3,), optional
        The axis taken on the frame before, in the camera frame: where the perspective cannot tell the readings
        apart, the one nearer it is taken (the axis turns smoothly).

    Returns
    -------
    CanopyRow
        From the two circles of that diameter the rim's ellipse can be (:func:`circle_poses`, the same range
        either way): the range to the canopy's centre (m), the angular diameter ``2 atan(D / 2 range)`` (deg), the
        axis's tilt from the line of sight to the centre (deg), and its direction in the body frame. Which of
        the two: the canopy is taken flat with its vent at its centre (as the films ``drogue synth`` renders), so the
        reading whose centre is seen nearer the vent is taken where the two centres' images lie more than three
        joint sigmas of the rim's centre and the vent apart (:data:`RESOLVE_SIGMAS`; ``axis_resolved``: a near side
        looks larger, so the two part as the tilt grows), else the first; on later frames the one nearer the last
        frame's axis, turned over only on :data:`SWITCH_SIGMAS` (a vent a pixel off would turn it for a frame, and
        the frames after would follow it); both are kept.
        A domed canopy's vent stands off its rim's plane: there the readings' choice would need the dome's depth
        (not modelled).
    """
    a, b = rim.semi_major_t, min(rim.semi_minor_t, rim.semi_major_t)
    poses = circle_poses(ellipse_conic(rim.centre_t, a, b, rim.major_angle), diameter_m / 2)
    seen = [np.hypot(c[0] / c[2], c[1] / c[2]) for c, _ in poses]  # each centre's image from the vent's, tangent units
    joint = math.hypot(rim.sigma_centre_t, vent_sigma_px / camera.fx_px)
    nearer = int(np.argmin(seen))
    evidence = abs(seen[1] - seen[0]) / max(joint, 1e-12)  # for the reading whose centre is seen nearer the vent, in sigmas
    if previous_axis_c is not None:
        first = int(np.argmax([float(np.dot(rim.basis.T @ n, previous_axis_c)) for _, n in poses]))
        if first != nearer and evidence > SWITCH_SIGMAS:  # the axis turns smoothly: only strong evidence turns it over
            first = nearer
    else:
        first = nearer if evidence > RESOLVE_SIGMAS else 0
    resolved = first == nearer and evidence > RESOLVE_SIGMAS
    ordered = [poses[first], poses[1 - first]]
    centre, normal = ordered[0]
    range_m = float(np.linalg.norm(centre))
    tilt = math.acos(min(1.0, abs(float(np.dot(normal, centre / range_m)))))
    ratio = b / a
    sigma_ratio = ratio * math.hypot(rim.sigma_axis_t / a, rim.sigma_axis_t / b)
    angular = 2 * math.atan(diameter_m / 2 / range_m)

    (p0, p1), (y0, y1) = direction_to_angles(camera_to_body(camera, np.array([n for _, n in ordered]) @ rim.basis))
    return CanopyRow(
        angular_diameter_deg=math.degrees(angular),
        angular_diameter_sigma_deg=math.degrees(2 * rim.sigma_axis_t / (1 + a * a)),
        range_m=range_m,
        range_sigma_m=range_m * rim.sigma_axis_t / a,
        tilt_deg=math.degrees(tilt),
        tilt_sigma_deg=math.degrees(sigma_ratio / max(math.sin(tilt), 1e-3)),
        axis_pitch_deg=float(p0),
        axis_yaw_deg=float(y0),
        axis_other_pitch_deg=float(p1),
        axis_other_yaw_deg=float(y1),
        axis_resolved=bool(resolved),
        semi_major_px=a * camera.fx_px,
        semi_minor_px=b * camera.fx_px,
        rim_residual_px=rim.residual_px,
        rim_seen=rim.seen,
        status=int(rim.status),
    )


#: The two readings of a rim are told apart by where the vent is seen, by this many joint sigmas of the rim's centre
#: and the vent; an axis followed from frame to frame is turned over to the other reading only on SWITCH_SIGMAS.
RESOLVE_SIGMAS = 3.0
SWITCH_SIGMAS = 6.0
#: A rim fitted on a frame this many frames before is searched next to; older ones are not (a first fit again).
PREVIOUS_FRAMES = 2
#: A fit whose rim points lie further than this from its ellipse (robust RMS, pixels) is not taken.
MAX_RESIDUAL_PX = 2.5
#: A canopy whose vent is not measured on a frame is taken to cover where its rim was last fitted, up to this many
#: frames before, grown by COVER_GROWTH_PX a frame since (a canopy the tracker lost is still on the film).
COVER_FRAMES = 40
COVER_GROWTH_PX = 1.0
#: After a rim's first fit, this many frames' searches also look for a further ring out to PROBE_PX (a first fit can
#: lock on an inner ring: a ribbon's edge where the canopy's own is pale against the sky; each probe moves it out).
PROBE_FRAMES = 12


class CanopyMeasurer:
    """Every chute's canopy measured on each frame next to its tracked vent (the state: each rim's last fit).

    Rays whose rim would fall out of the frame, or over another canopy (where the geometry puts it about that
    canopy's vent, with the search's margin; a canopy whose vent the tracker has lost, where its rim was last fitted:
    :data:`COVER_FRAMES`), are not searched; a fit of less than :data:`MIN_POINTS` rays, less
    than :data:`MIN_SPAN_DEG` of the turn, or a residual above :data:`MAX_RESIDUAL_PX`, is no measurement.
    """

    def __init__(self, camera: Camera, vehicle: Vehicle):
        self.camera, self.vehicle = camera, vehicle
        mounting = camera.require_mounting()
        self._rotation, self._position = mounting.rotation, mounting.position_m  # camera to body, the camera in B
        self.previous: list[tuple[int, RimFit] | None] = [None] * len(vehicle.chutes)
        self.last_seen: list[tuple[int, VentView, RimFit] | None] = [None] * len(vehicle.chutes)  # each rim's last fit, kept
        self.first_fitted: list[float] = [-math.inf] * len(vehicle.chutes)  # the frame of each rim's last first fit
        self.axis: list[NDArray[np.float64] | None] = [None] * len(vehicle.chutes)  # each canopy's last axis taken (camera frame)

    def measure(
        self, f: int, image: NDArray[np.uint8], vents: list[tuple[float, float] | None], vent_sigmas_px: list[float] | None = None
    ) -> list[CanopyRow]:
        """Each chute's :class:`CanopyRow` on frame ``f`` (film pixels; ``vents``: each chute's measured vent, or None;
        ``vent_sigmas_px``: their uncertainties, pixels)."""
        searches = [self._search(c, f, vents[c]) for c in range(len(self.vehicle.chutes))]
        covers = [(s.view.u, s.view.v, s.expected_px) if s is not None else self._cover(c, f) for c, s in enumerate(searches)]
        for c, search in enumerate(searches):
            if search is not None:
                search.blocked = self._blocked(c, search, covers, image.shape)
        self._search_steady(image, f, searches)
        rows = []
        for c, chute in enumerate(self.vehicle.chutes):
            search = searches[c]
            rim = self._fit(image, f, c, search) if search is not None else None
            if rim is None:
                rows.append(CanopyRow.none())
                continue
            sigma = float(vent_sigmas_px[c]) if vent_sigmas_px is not None and np.isfinite(vent_sigmas_px[c]) else 0.0
            row = canopy_state(rim, self.camera, chute.inflated_diameter_m, sigma, self.axis[c] if search.previous is not None else None)
            self.axis[c] = body_to_camera(self.camera, angles_to_direction(row.axis_pitch_deg, row.axis_yaw_deg))
            rows.append(row)
        return rows

    def _search(self, c: int, f: int, vent: tuple[float, float] | None) -> RimSearch | None:
        """Chute ``c``'s rim search on frame ``f`` about its measured ``vent`` (film pixels; None: no search): next
        to its last fit if that is within :data:`PREVIOUS_FRAMES`."""
        if vent is None:
            return None
        earlier = self.previous[c]
        previous = earlier[1] if earlier is not None and 0 < abs(f - earlier[0]) <= PREVIOUS_FRAMES else None
        view = VentView.at(self.camera, *vent)
        radius_t = self.vehicle.chutes[c].inflated_diameter_m / 2 / self._range_m(c, view.ray_c)
        return RimSearch(view, radius_t, previous=previous)

    def _search_steady(self, image: NDArray[np.uint8], f: int, searches: list[RimSearch | None]) -> None:
        """The rims next to the last frame's, of every canopy at once (the per-call cost is most of a canopy's), into
        their searches; probed further out within :data:`PROBE_FRAMES` of a canopy's first fit."""
        chutes = [c for c, s in enumerate(searches) if s is not None and s.previous is not None]
        if not chutes:
            return
        steady = [searches[c] for c in chutes]
        probing = any(0 <= f - self.first_fitted[c] < PROBE_FRAMES for c in chutes)
        found = (rim_points_beyond if probing else rim_points)(
            image,
            np.array([s.view.u for s in steady]),
            np.array([s.view.v for s in steady]),
            np.array([s.expected_px for s in steady]),
            np.array([s.blocked for s in steady]),
        )
        for k, search in enumerate(steady):
            if probing:
                search.points_px, search.further_px = found[0][k], found[1][k]
            else:
                search.points_px = found[k]

    def _fit(self, image: NDArray[np.uint8], f: int, c: int, search: RimSearch) -> RimFit | None:
        """Chute ``c``'s rim on frame ``f``, kept as its last fit, or None (and its last fit forgotten) where it is no
        measurement. A rim lost next to its last fit is searched for from scratch at once."""
        first = search.previous is None  # a first fit: it, and the frames just after it, probe further out
        rim = fit_rim(image, search, probe=first)
        if rim is None and not first:
            rim = fit_rim(image, RimSearch(search.view, search.radius_t, search.blocked), probe=True)
            first = True
        if first:
            self.first_fitted[c] = f
        radius_t = search.radius_t
        if (
            rim is None
            or rim.residual_px > MAX_RESIDUAL_PX
            or not (SEARCH_FRACTIONS[0] * radius_t <= rim.semi_major_t <= SEARCH_FRACTIONS[1] * radius_t)
        ):
            self.previous[c] = None
            return None
        self.previous[c] = (f, rim)
        self.last_seen[c] = (f, search.view, rim)
        return rim

    def _range_m(self, c: int, ray_c: NDArray[np.float64]) -> float:
        """The camera to chute ``c``'s vent seen along ``ray_c`` (unit, camera frame), the vent at the trailing distance
        from the attach point (the far intersection of the ray with that sphere, as the vent's direction takes it), m."""
        chute = self.vehicle.chutes[c]
        ray = self._rotation @ ray_c
        offset = self._position - chute.attach_point_m
        b = float(ray @ offset)
        return -b + math.sqrt(max(b * b - (float(offset @ offset) - chute.trailing_distance_m**2), 0.0))

    def _cover(self, c: int, f: int) -> tuple[float, float, NDArray[np.float64]] | None:
        """Where chute ``c``, its vent not measured on frame ``f``, may cover another canopy's rim: its rim's last fit
        within :data:`COVER_FRAMES` (vent, film pixels; the rim's distance along each ray, pixels), grown by
        :data:`COVER_GROWTH_PX` a frame since; None if there is none."""
        last = self.last_seen[c]
        if last is None or not 0 < f - last[0] <= COVER_FRAMES:
            return None
        _, view, rim = last
        radii = view.ray_radii(rim.ellipse)
        return view.u, view.v, radii + COVER_GROWTH_PX * (f - last[0])

    @staticmethod
    def _blocked(c: int, search: RimSearch, covers: list, shape: tuple[int, ...]) -> NDArray[np.bool_]:
        """The rays of chute ``c`` (``search``: its view, last fit, predicted radius and expected rim) whose search (where
        its rim is expected, out to the search's reach; on a first fit out to :data:`SEARCH_FRACTIONS`) leaves the
        frame, or whose rim lies over another canopy (``covers``: each chute's vent and rim along its rays, or None;
        within it, with the search's margin): behind it, or in front of it, where the rim lies against the other's
        fabric and the other's own rim may cross it (searched, those took a canopy's angular diameter on ``harsh``
        from 0.5 to 2.4 % RMS)."""
        view, previous, expected = search.view, search.previous, search.expected_px
        margin = REFINE_PX + STEP_WINDOW_PX
        directions = _ray_directions()
        reach = (expected if previous is not None else expected * SEARCH_FRACTIONS[1]) + margin
        x, y = view.u + directions[:, 0] * reach, view.v + directions[:, 1] * reach
        blocked = (x < 1) | (y < 1) | (x > shape[1] - 2) | (y > shape[0] - 2) | ~np.isfinite(expected)
        rim_x, rim_y = view.u + directions[:, 0] * expected, view.v + directions[:, 1] * expected
        for o, other in enumerate(covers):
            if o == c or other is None:
                continue
            other_u, other_v, other_expected = other
            angle = np.arctan2(rim_y - other_v, rim_x - other_u) % (2 * np.pi)
            # the other's rim along the direction from its vent to each of this rim's points
            their_rim = np.interp(angle, 2 * np.pi * np.arange(RIM_RAYS) / RIM_RAYS, other_expected, period=2 * np.pi)
            blocked |= np.hypot(rim_x - other_u, rim_y - other_v) < their_rim + margin
        return blocked
