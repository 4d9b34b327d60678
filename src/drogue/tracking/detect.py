"""The detect stage: find both drogues, and their vents, in a frame by themselves.

Canopies stand out against the sky by their texture (gores, tapes and ribbons give
strong local contrast where sky and clouds are smooth). A texture-energy map at
a fraction of the canopy's expected size (known from the camera and vehicle:
``f D / L`` pixels) gives one blob per canopy; inside each, the vent (the bright
hole at the apex, ringed by the dark vent band) is located by correlation with a
model of that ring, then refined to a sub-pixel centre.

In grain too heavy for the texture (and the vent hole), a colour film still shows
the gores: their edges converge on the vent (:func:`find_vents_by_gores`), which
is how a vent lost for long is found again, and the start's fallback.

Identities: the chute whose attach point lies further along +y_B is given the
detection with the larger yaw (risers attached either side of the symmetry plane
spread apart on their sides), unless the user gives ``--init`` in vehicle order.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, pixels_to_angles
from drogue.errors import DrogueError
from drogue.tracking.gores import GORE_MIN_CONVERGENCE, find_vents_by_gores
from drogue.tracking.vent_edge import fit_vent_edge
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
        Apparent canopy diameter the detector saw, pixels.
    score : float
        Correlation of the vent model at the vent (-1..1), or, for a vent found by its
        gores (:func:`find_vents_by_gores`, when the grain hides the texture), the gores'
        radial fraction (0..1).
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


def vent_model(vent_diameter_px: float, size: int | None = None) -> NDArray[np.float32]:
    """A vent as the tracker expects it: a bright hole in a dark band, on mid-grey fabric.

    Returns a square float32 template (odd size) centred on the vent.
    """
    r = vent_diameter_px / 2
    size = size or int(2 * np.ceil(r * 2.4) + 1)
    c = (size - 1) / 2
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    rho = np.hypot(xx - c, yy - c)
    hole = np.clip(r - rho + 0.5, 0, 1)
    band = np.clip(r * 1.65 - rho + 0.5, 0, 1) - hole
    return (0.55 * (1 - hole - band) + 1.0 * hole + 0.15 * band).astype(np.float32)


def texture_map(gray: NDArray[np.uint8], scale: int, canopy_diameter_px: float) -> NDArray[np.float32]:
    """Local texture energy on a frame downsampled by ``scale`` (canopies are bright on it)."""
    small = cv2.resize(gray, (gray.shape[1] // scale, gray.shape[0] // scale), interpolation=cv2.INTER_AREA).astype(np.float32)
    detail = small - cv2.GaussianBlur(small, (0, 0), 1.5)
    energy = cv2.GaussianBlur(detail * detail, (0, 0), max(1.0, canopy_diameter_px / scale / 6))
    return energy


def find_drogues(image: NDArray[np.uint8], camera: Camera, vehicle: Vehicle, frame: int = 0) -> list[VentDetection]:
    """Find every chute's vent in a frame, in vehicle order.

    Parameters
    ----------
    image : ndarray, shape (height, width, 3) or (height, width), uint8
    camera : Camera
    vehicle : Vehicle
    frame : int
        Frame number, for messages.

    Raises
    ------
    DrogueError
        If fewer canopies than the vehicle has chutes can be told apart, naming
        the frame (``--init`` gives the vents by hand).
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    canopy_px, vent_px = expected_sizes_px(camera, vehicle)
    scale = max(1, min(4, int(canopy_px // 30)))  # the canopy ~30 texture pixels across or more
    energy = texture_map(gray, scale, canopy_px)
    # matched filter: a canopy-sized disk on the texture map; its peaks are canopy candidates
    radius = max(2, int(round(canopy_px / scale / 2)))
    disk = np.zeros((2 * radius + 1, 2 * radius + 1), np.float32)
    cv2.circle(disk, (radius, radius), radius, 1.0, -1)
    response = cv2.filter2D(energy, -1, disk / disk.sum(), borderType=cv2.BORDER_CONSTANT)
    candidates = []
    suppress = response.copy()
    for _ in range(3 * len(vehicle.chutes) + 2):
        _, peak, _, (px, py) = cv2.minMaxLoc(suppress)
        if peak <= 0:
            break
        candidates.append((px * scale + (scale - 1) / 2, py * scale + (scale - 1) / 2))
        cv2.circle(suppress, (px, py), int(radius * 1.2), 0.0, -1)
    model = vent_model(vent_px)
    candidates_found = []
    yy, xx = np.mgrid[0 : energy.shape[0], 0 : energy.shape[1]]
    for cu, cv_ in candidates:
        # near the candidate first; then wider (the disk filter's peak can sit a third of a canopy off
        # its centre, toward the risers), the balance check below rejecting what is not a canopy's vent
        vent = locate_vent(gray, cu, cv_, canopy_px / 4, vent_px, model) or locate_vent(gray, cu, cv_, canopy_px / 2.5, vent_px, model)
        if vent is None or vent[2] < 0.2:
            continue
        # a vent sits at the centre of its canopy: the texture around it is balanced
        sx, sy = (vent[0] - (scale - 1) / 2) / scale, (vent[1] - (scale - 1) / 2) / scale
        near = np.hypot(xx - sx, yy - sy) < canopy_px / scale / 2
        weight = energy * near
        balance = np.hypot((weight * xx).sum() / weight.sum() - sx, (weight * yy).sum() / weight.sum() - sy) * scale
        if balance < canopy_px / 10:
            candidates_found.append((vent, balance))
    # best first; one vent per canopy (vents closer than 0.7 of a canopy diameter are the same canopy's:
    # two vents that close would put each canopy over the other's vent)
    found: list[tuple[float, float, float]] = []
    for vent, _ in sorted(candidates_found, key=lambda item: item[1]):
        if all(np.hypot(vent[0] - f[0], vent[1] - f[1]) > 0.7 * canopy_px for f in found):
            found.append(vent)
    n = len(vehicle.chutes)
    if len(found) < n and image.ndim == 3:
        # heavy grain hides the texture and the vent hole; the gores' colour is not hidden
        gores: list[tuple[float, float, float]] = []
        for g in find_vents_by_gores(image, (0, 0, image.shape[1], image.shape[0]), canopy_px, vent_px, max_vents=3 * n):
            if g.convergence >= GORE_MIN_CONVERGENCE and all(
                np.hypot(g.u_px - f[0], g.v_px - f[1]) > canopy_px / 2 for f in gores
            ):
                gores.append((g.u_px, g.v_px, g.radial_fraction))
        if len(gores) >= n:
            found = gores
    if len(found) < n:
        raise DrogueError(
            f"frame {frame}: found {len(found)} drogue vents, the vehicle has {n} "
            "(overlapping, out of view or too faint); give them with --init u,v u,v"
        )
    found = found[:n]
    return assign_identities(found, [canopy_px] * n, camera, vehicle, frame)


def locate_vent(gray: NDArray[np.uint8], u: float, v: float, search_px: float, vent_px: float,
                model: NDArray[np.float32] | None = None) -> tuple[float, float, float] | None:  # fmt: skip
    """Vent centre near (u, v): vent-model correlation over ``search_px``, then the hole's centroid.

    Returns (u, v, score) or None.
    """
    model = vent_model(vent_px) if model is None else model
    half = model.shape[0] // 2
    r = int(np.ceil(search_px)) + half
    x0, y0 = max(0, int(u) - r), max(0, int(v) - r)
    x1, y1 = min(gray.shape[1], int(u) + r + 1), min(gray.shape[0], int(v) + r + 1)
    window = gray[y0:y1, x0:x1].astype(np.float32)
    if window.shape[0] <= model.shape[0] or window.shape[1] <= model.shape[1]:
        return None
    response = cv2.matchTemplate(window, model, cv2.TM_CCOEFF_NORMED)
    _, score, _, (px, py) = cv2.minMaxLoc(response)
    cu, cv_ = x0 + px + half, y0 + py + half
    fit = fit_vent_edge(gray, cu, cv_, vent_px)
    if fit is None:
        return None
    return fit.u_px, fit.v_px, float(score)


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
