"""Synthetic PA-1 films with exact ground truth: the project's test bench.

What a frame is made of, in the order it is composed:

1. the *ideal* (pinhole) view on a canvas a little larger than the frame: a sky
   gradient with drifting clouds, a fixed sun glare, the two ribbon drogues as 3-D
   disks facing along their risers (vent, gores, ribbons with gaps, vent and skirt
   bands, breathing, slow spin) averaged over sub-frame instants of the exposure
   (motion blur), the suspension lines and risers in front of them, and a static
   piece of the capsule's structure in one corner;
2. the lens: the canvas is remapped through the camera model itself (for every
   distorted pixel, the ideal pixel ``K undistort(uv)``), so the distorted image
   agrees with :func:`drogue.camera.project_body_points` by construction; gate
   weave shifts the map;
3. the film: vignetting, exposure flicker, grain, dust specks.

The truth (:func:`compute_truth`) is computed from the same geometry with the
camera model, never measured from the image. Everything random comes from one
seed, planned per frame up front, so a film is the same bit for bit whatever the
number of worker processes.

The geometry comes from the calibration and vehicle files the tracker reads. The
"reality" perturbations (:class:`Perturbations`) change the camera, the clock or
the frame sequence *of the rendered world only*; the files stay as they are, so a
later stage can be tested on data whose effect it was not told about.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.angles import AngleSeries, angles_to_direction, direction_to_angles, effective_direction
from drogue.camera import Camera, Mounting, body_to_camera, normalized_to_pixels, pixels_to_undistorted_pixels, project_camera_points
from drogue.errors import DrogueError
from drogue.timebase import format_clock, parse_clock
from drogue.vehicle import Chute, Vehicle

#: PA-1 film time when the drogues came into view (the paper), and the paper's offset sync.
PA1_FILM_START_S = parse_clock("01:39:31.355")
PA1_BET_MINUS_FILM_S = parse_clock("11:20:54.890")
PA1_FPS = 200.0

# --- settings ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ConingMotion:
    """A damped coning motion of the two drogues (the built-in ``--motion coning``).

    Effective pitch ``mean + A_p e^(-zeta w t) cos(w t)``, yaw
    ``A_y e^(-zeta w t) sin(w t + skew)``; each chute is offset by its share of the
    spread (which may itself oscillate, so the chutes cross) plus a small wobble.

    Attributes
    ----------
    period_s : float
        Oscillation period, s (the PA-1 film: about 2.1 s).
    mean_pitch_deg, pitch_amplitude_deg, yaw_amplitude_deg : float
        Degrees.
    damping_ratio : float
        Of the envelope.
    yaw_skew_deg : float
        Phase of yaw against pitch beyond the 90 deg of pure coning; non-zero
        tilts the ellipse so the extremes fall in the frame's corners.
    phase_deg : float
        Phase of the oscillation at the motion's time origin (0: pitch at its maximum).
    spread_yaw_deg, spread_pitch_deg : float
        Half the separation of the two chutes in yaw and pitch, degrees.
    spread_period_s : float or None
        If set, the separation oscillates with this period (the chutes cross and
        overlap in the image); None keeps it constant.
    wobble_deg, wobble_period_s : float
        Per-chute independent motion, degrees and seconds.
    """

    period_s: float = 2.1
    mean_pitch_deg: float = 24.0
    pitch_amplitude_deg: float = 19.0
    yaw_amplitude_deg: float = 21.0
    damping_ratio: float = 0.04
    yaw_skew_deg: float = 0.0
    phase_deg: float = 0.0
    spread_yaw_deg: float = 6.0
    spread_pitch_deg: float = 1.5
    spread_period_s: float | None = None
    wobble_deg: float = 0.8
    wobble_period_s: float = 0.9

    def series(self, bet_s: NDArray[np.float64], chute_names: tuple[str, ...], bet_zero_s: float) -> AngleSeries:
        """Sample the motion at ``bet_s`` (motion time counts from ``bet_zero_s``)."""
        t = np.asarray(bet_s, dtype=np.float64) - bet_zero_s
        w = 2 * np.pi / self.period_s
        envelope = np.exp(-self.damping_ratio * w * t)
        angle = w * t + np.radians(self.phase_deg)
        pitch = self.mean_pitch_deg + self.pitch_amplitude_deg * envelope * np.cos(angle)
        yaw = self.yaw_amplitude_deg * envelope * np.sin(angle + np.radians(self.yaw_skew_deg))
        spread = np.ones_like(t) if self.spread_period_s is None else np.cos(2 * np.pi * t / self.spread_period_s)
        pitches, yaws = [], []
        for i, _ in enumerate(chute_names):
            side = 1.0 if i % 2 == 0 else -1.0
            phase = 1.7 * i
            wob = self.wobble_deg * np.sin(2 * np.pi * t / self.wobble_period_s + phase)
            pitches.append(pitch + side * self.spread_pitch_deg * spread + 0.6 * wob)
            yaws.append(yaw + side * self.spread_yaw_deg * spread + wob * np.cos(phase))
        return AngleSeries(bet_s=np.asarray(bet_s, float), pitch_deg=np.stack(pitches), yaw_deg=np.stack(yaws),
                           chute_names=tuple(chute_names), source="coning motion")  # fmt: skip


@dataclass(frozen=True)
class FilmLook:
    """How the film looks: scene, lens and film effects.

    Attributes
    ----------
    exposure_s : float
        Shutter open time per frame, s (motion blur).
    blur_subframes : int
        Sub-frame instants averaged over the exposure (1 = no motion blur).
    grain_sigma : float
        Film grain standard deviation, 8-bit levels.
    grain_size_px : float
        Grain correlation length, pixels.
    flicker : float
        Exposure flicker, relative standard deviation per frame.
    canopy_contrast : float
        1 = full contrast of canopy against sky; lower is hazier.
    vignetting : float
        Relative darkening at the frame's corners.
    gate_weave_px : float
        Standard deviation of the whole-image shift, pixels (0 = none).
    dust_per_frame : float
        Mean number of dust specks per frame.
    breathing : float
        Relative amplitude of the inflated diameter's oscillation.
    breathing_hz : float
    spin_deg_s : float
        Canopy rotation about its axis, deg/s.
    cloud_cover : float
        0 (clear) .. 1.
    cloud_drift_px_s : float
    glare : float
        Sun glare strength (8-bit levels at the glare's peak).
    suspension_lines : bool
        Draw the risers and suspension lines.
    capsule_structure : bool
        Draw the static piece of capsule structure in the lower-left corner.
    """

    exposure_s: float = 1 / 400
    blur_subframes: int = 4
    grain_sigma: float = 4.0
    grain_size_px: float = 0.8
    flicker: float = 0.02
    canopy_contrast: float = 1.0
    vignetting: float = 0.18
    gate_weave_px: float = 0.0
    dust_per_frame: float = 0.0
    breathing: float = 0.03
    breathing_hz: float = 1.3
    spin_deg_s: float = 8.0
    cloud_cover: float = 0.35
    cloud_drift_px_s: float = 12.0
    glare: float = 45.0
    suspension_lines: bool = True
    capsule_structure: bool = True


@dataclass(frozen=True)
class Preset:
    """A named look with its coning motion."""

    look: FilmLook
    motion: ConingMotion
    leaves_frame: bool = False  # the preset's motion takes a drogue out of the frame on purpose


PRESETS: dict[str, Preset] = {
    "clean": Preset(
        look=FilmLook(blur_subframes=1, grain_sigma=0.0, flicker=0.0, vignetting=0.0, breathing=0.0, spin_deg_s=0.0,
                      cloud_cover=0.0, glare=0.0),
        motion=ConingMotion(),
    ),
    "pa1": Preset(
        look=FilmLook(grain_sigma=3.0, grain_size_px=0.6, gate_weave_px=0.15, dust_per_frame=0.3),
        motion=ConingMotion(),
    ),
    "harsh": Preset(
        look=FilmLook(exposure_s=1 / 200, blur_subframes=6, grain_sigma=9.0, grain_size_px=1.1, flicker=0.05,
                      canopy_contrast=0.45, vignetting=0.3, gate_weave_px=0.4, dust_per_frame=1.5, breathing=0.05,
                      spin_deg_s=20.0, cloud_cover=0.6, glare=80.0),
        motion=ConingMotion(mean_pitch_deg=27.0, pitch_amplitude_deg=29.0, phase_deg=100.0, yaw_amplitude_deg=24.0, yaw_skew_deg=60.0,
                            damping_ratio=0.02, spread_yaw_deg=7.0, spread_period_s=2.6, wobble_deg=1.2),
        leaves_frame=True,
    ),
}  # fmt: skip


@dataclass(frozen=True)
class Perturbations:
    """What the rendered world does that the calibration does not know. All off by default.

    Attributes
    ----------
    mounting_error_deg : (float, float, float)
        Rotation vector (camera frame, degrees) applied to the true mounting.
    lens_error : (float, float, float, float, float)
        Added to the true k1, k2, p1, p2, k3.
    clock_offset_s : float
        True BET minus the BET the nominal sync gives, at the first exposure, s.
    clock_drift_ppm : float
        The film clock's rate error: true elapsed time = nominal * (1 + ppm 1e-6).
    dropped_exposures : tuple of int
        Exposures (counted from 0) missing from the film.
    duplicated_exposures : tuple of int
        Exposures scanned twice (the copy follows the original).
    """

    mounting_error_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lens_error: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    clock_offset_s: float = 0.0
    clock_drift_ppm: float = 0.0
    dropped_exposures: tuple[int, ...] = ()
    duplicated_exposures: tuple[int, ...] = ()

    @property
    def any(self) -> bool:
        return self != Perturbations()


@dataclass(frozen=True)
class FilmClock:
    """The film's nominal clock and the nominal sync to BET.

    Attributes
    ----------
    fps : float
        Frames per second.
    film_start_s : float
        Film time of the first exposure, s (a timecode, e.g. 01:39:31.355).
    bet_minus_film_s : float
        The nominal sync: BET = film time + this, s.
    """

    fps: float = PA1_FPS
    film_start_s: float = PA1_FILM_START_S
    bet_minus_film_s: float = PA1_BET_MINUS_FILM_S


# --- geometry helpers -------------------------------------------------------------------------


def perturbed_camera(camera: Camera, perturbations: Perturbations) -> Camera:
    """The camera of the rendered world: the calibration with the perturbations applied."""
    mounting = camera.require_mounting()
    rotation, _ = cv2.Rodrigues(np.radians(np.asarray(perturbations.mounting_error_deg, float)))
    R = mounting.rotation @ rotation  # a rotation of the camera about its own axes
    dk = perturbations.lens_error
    return replace(
        camera,
        k1=camera.k1 + dk[0], k2=camera.k2 + dk[1], p1=camera.p1 + dk[2], p2=camera.p2 + dk[3], k3=camera.k3 + dk[4],
        mounting=Mounting(R_body_from_camera=tuple(tuple(float(v) for v in row) for row in R),
                          camera_position_body_m=mounting.camera_position_body_m),
    )  # fmt: skip


@dataclass(frozen=True)
class FrameTiming:
    """Which exposure each frame of the film shows, and when.

    Attributes (all shape (F,))
    ----------
    exposure : int
        Exposure index (0 = first exposure of the film).
    film_time_s : float
        The film clock's time of that exposure (nominal), s.
    bet_s : float
        The true BET of the exposure's centre, s.
    duplicate : bool
        The frame repeats the previous frame's exposure.
    dropped_before : int
        Exposures missing between this frame and the previous one.
    """

    exposure: NDArray[np.int64]
    film_time_s: NDArray[np.float64]
    bet_s: NDArray[np.float64]
    duplicate: NDArray[np.bool_]
    dropped_before: NDArray[np.int64]


def plan_timing(frames: int, clock: FilmClock, perturbations: Perturbations) -> FrameTiming:
    """Map film frames to exposures and times, with the drop/duplicate/clock perturbations."""
    if frames < 1:
        raise DrogueError(f"--frames {frames}: must be at least 1")
    dropped = set(perturbations.dropped_exposures)
    duplicated = set(perturbations.duplicated_exposures)
    exposures, duplicate, dropped_before = [], [], []
    e, gap = 0, 0
    while len(exposures) < frames:
        if e in dropped:
            gap += 1
            e += 1
            continue
        exposures.append(e)
        duplicate.append(False)
        dropped_before.append(gap)
        gap = 0
        if e in duplicated and len(exposures) < frames:
            exposures.append(e)
            duplicate.append(True)
            dropped_before.append(0)
        e += 1
    exposure = np.asarray(exposures, dtype=np.int64)
    elapsed = exposure / clock.fps
    film_time = clock.film_start_s + elapsed
    bet = film_time + clock.bet_minus_film_s + perturbations.clock_offset_s + elapsed * perturbations.clock_drift_ppm * 1e-6
    return FrameTiming(exposure=exposure, film_time_s=film_time, bet_s=bet, duplicate=np.asarray(duplicate),
                       dropped_before=np.asarray(dropped_before, dtype=np.int64))  # fmt: skip


def canopy_diameter_m(chute: Chute, index: int, look: FilmLook, bet_s: NDArray[np.float64], bet_zero_s: float) -> NDArray[np.float64]:
    """Inflated diameter with breathing, metres, at the given BETs."""
    t = np.asarray(bet_s) - bet_zero_s
    return chute.inflated_diameter_m * (1 + look.breathing * np.sin(2 * np.pi * look.breathing_hz * t + 2.1 * index))


# --- truth -------------------------------------------------------------------------------------


def compute_truth(camera: Camera, vehicle: Vehicle, series: AngleSeries, timing: FrameTiming,
                  look: FilmLook, weave_px: NDArray[np.float64], bet_zero_s: float) -> pd.DataFrame:  # fmt: skip
    """The ground truth of every frame, from the geometry and the camera model.

    Parameters
    ----------
    camera : Camera
        The rendered world's camera (perturbations applied).
    vehicle : Vehicle
    series : AngleSeries
        Per-chute angles; chute order = vehicle order.
    timing : FrameTiming
    look : FilmLook
    weave_px : ndarray, shape (F, 2)
        Gate weave of each frame, pixels (the image content's displacement).
    bet_zero_s : float
        Motion time origin (breathing phase).

    Returns
    -------
    DataFrame
        One row per frame: ``frame``, ``exposure``, ``film_time_s``, ``bet_s``,
        ``duplicate``, ``dropped_before``, ``weave_dx_px``, ``weave_dy_px``, the
        effective ``pitch_deg``/``yaw_deg``, and per chute ``<chute>_pitch_deg``,
        ``_yaw_deg``, ``_u_px``, ``_v_px`` (distorted, the camera model's
        projection without weave: the image shows the vent at ``u + weave_dx``),
        ``_u_ideal_px``, ``_v_ideal_px`` (undistorted pinhole pixels),
        ``_diameter_px`` (apparent canopy diameter), ``_range_m`` (camera to vent),
        ``_vent_in_frame``, ``_canopy_in_frame`` (fraction of the rim inside),
        ``_occluded`` (the vent is behind the other canopy).
    """
    pitch, yaw = series.at(timing.bet_s)
    mounting = camera.require_mounting()
    table: dict[str, NDArray] = {
        "frame": np.arange(timing.exposure.size), "exposure": timing.exposure, "film_time_s": timing.film_time_s,
        "bet_s": timing.bet_s, "duplicate": timing.duplicate, "dropped_before": timing.dropped_before,
        "weave_dx_px": weave_px[:, 0], "weave_dy_px": weave_px[:, 1],
    }  # fmt: skip
    eff_pitch, eff_yaw = direction_to_angles(effective_direction(*angles_to_direction(pitch, yaw)))
    table["pitch_deg"], table["yaw_deg"] = eff_pitch, eff_yaw
    ideal_centres, radii_px, ranges = [], [], []
    w, h = camera.width_px, camera.height_px
    for c, chute in enumerate(vehicle.chutes):
        name = chute.name
        d_b = angles_to_direction(pitch[c], yaw[c])
        vent_c = body_to_camera(camera, chute.vent_position_body_m(d_b) - mounting.position_m)
        uv = project_camera_points(camera, vent_c)
        ideal = normalized_to_pixels(camera, vent_c[:, :2] / vent_c[:, 2:3])
        rng = np.linalg.norm(vent_c, axis=1)
        diameter = canopy_diameter_m(chute, c, look, timing.bet_s, bet_zero_s)
        diameter_px = camera.fx_px * diameter / rng
        # fraction of the canopy rim inside the frame
        n_c = body_to_camera(camera, d_b)
        e1, e2 = _disk_basis(n_c)
        angles = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        circle = np.cos(angles)[None, :, None] * e1[:, None, :] + np.sin(angles)[None, :, None] * e2[:, None, :]
        rim = vent_c[:, None, :] + (diameter[:, None, None] / 2) * circle
        rim_uv = project_camera_points(camera, rim)
        inside = (rim_uv[..., 0] >= 0) & (rim_uv[..., 0] <= w - 1) & (rim_uv[..., 1] >= 0) & (rim_uv[..., 1] <= h - 1)
        table[f"{name}_pitch_deg"], table[f"{name}_yaw_deg"] = pitch[c], yaw[c]
        table[f"{name}_u_px"], table[f"{name}_v_px"] = uv[:, 0], uv[:, 1]
        table[f"{name}_u_ideal_px"], table[f"{name}_v_ideal_px"] = ideal[:, 0], ideal[:, 1]
        table[f"{name}_diameter_px"] = diameter_px
        table[f"{name}_range_m"] = rng
        table[f"{name}_vent_in_frame"] = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1) & (vent_c[:, 2] > 0)
        table[f"{name}_canopy_in_frame"] = inside.mean(axis=1)
        ideal_centres.append(ideal)
        radii_px.append(diameter_px / 2)
        ranges.append(rng)
    for a, chute in enumerate(vehicle.chutes):
        occluded = np.zeros(timing.exposure.size, dtype=bool)
        for b in range(len(vehicle.chutes)):
            if b != a:
                gap = np.linalg.norm(ideal_centres[a] - ideal_centres[b], axis=1)
                occluded |= (ranges[b] < ranges[a]) & (gap < radii_px[b])
        table[f"{chute.name}_occluded"] = occluded
    return pd.DataFrame(table)


def _disk_basis(normal: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors (..., 3) perpendicular to ``normal`` and each other (e1 ~ camera x)."""
    n = normal / np.linalg.norm(normal, axis=-1, keepdims=True)
    helper = np.broadcast_to(np.array([0.0, 1.0, 0.0]), n.shape)
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(n, e1)
    return e1, e2


# --- the frame plan: everything random, decided up front ------------------------------------------


@dataclass
class FramePlan:
    """Per-frame inputs of the renderer (everything random already drawn).

    Shapes: F frames, K sub-frame instants, C chutes.
    """

    vent_c: NDArray[np.float64]        # (F, K, C, 3) vent in camera frame, m
    normal_c: NDArray[np.float64]      # (F, K, C, 3) canopy axis (riser direction) in camera frame
    diameter_m: NDArray[np.float64]    # (F, K, C)
    spin_rad: NDArray[np.float64]      # (F, K, C)
    attach_c: NDArray[np.float64]      # (C, 3) attach points in camera frame, m
    weave_px: NDArray[np.float64]      # (F, 2)
    gain: NDArray[np.float64]          # (F,) exposure (flicker)
    grain_offset: NDArray[np.int64]    # (F, 2)
    cloud_offset: NDArray[np.int64]    # (F, 2)
    dust: list[NDArray[np.float64]] = field(default_factory=list)  # per frame (n, 4): x, y, radius, level


def plan_frames(camera: Camera, vehicle: Vehicle, series: AngleSeries, timing: FrameTiming, look: FilmLook,
                seed: int, bet_zero_s: float) -> FramePlan:  # fmt: skip
    """Draw every random quantity and sample the motion at the sub-frame instants."""
    rng = np.random.default_rng([seed, 1])
    frames = timing.exposure.size
    k = max(1, int(look.blur_subframes))
    offsets = ((np.arange(k) + 0.5) / k - 0.5) * look.exposure_s if k > 1 else np.zeros(1)
    instants = timing.bet_s[:, None] + offsets[None, :]  # (F, K)
    pitch, yaw = series.at(instants.ravel())
    mounting = camera.require_mounting()
    chutes = vehicle.chutes
    vent_c = np.empty((frames, k, len(chutes), 3))
    normal_c = np.empty_like(vent_c)
    diameter = np.empty((frames, k, len(chutes)))
    spin = np.empty_like(diameter)
    for c, chute in enumerate(chutes):
        d_b = angles_to_direction(pitch[c], yaw[c])
        vent_c[:, :, c] = body_to_camera(camera, chute.vent_position_body_m(d_b) - mounting.position_m).reshape(frames, k, 3)
        normal_c[:, :, c] = body_to_camera(camera, d_b).reshape(frames, k, 3)
        diameter[:, :, c] = canopy_diameter_m(chute, c, look, instants, bet_zero_s)
        spin[:, :, c] = np.radians(look.spin_deg_s * (instants - bet_zero_s) + 37.0 * c)
    attach_c = body_to_camera(camera, np.array([ch.attach_point_m for ch in chutes]) - mounting.position_m)

    def ar1(sigma: float, rho: float, shape: tuple[int, ...]) -> NDArray[np.float64]:
        out = np.zeros(shape)
        noise = rng.standard_normal(shape)
        out[0] = noise[0] * sigma
        for i in range(1, shape[0]):
            out[i] = rho * out[i - 1] + math.sqrt(1 - rho**2) * sigma * noise[i]
        return out

    weave = ar1(look.gate_weave_px, 0.6, (frames, 2)) if look.gate_weave_px > 0 else np.zeros((frames, 2))
    gain = 1.0 + (ar1(look.flicker, 0.3, (frames,)) if look.flicker > 0 else np.zeros(frames))
    grain_offset = rng.integers(0, _GRAIN_MARGIN, size=(frames, 2))
    elapsed = timing.bet_s - timing.bet_s[0]
    drift = look.cloud_drift_px_s * elapsed
    cloud_offset = np.stack([np.round(drift * 0.8), np.round(drift * 0.35)], axis=1).astype(np.int64)
    dust = []
    for _ in range(frames):
        n = rng.poisson(look.dust_per_frame) if look.dust_per_frame > 0 else 0
        specks = np.column_stack([rng.uniform(0, camera.width_px, n), rng.uniform(0, camera.height_px, n),
                                  rng.uniform(0.7, 2.8, n), rng.choice([25.0, 235.0], n, p=[0.7, 0.3])])  # fmt: skip
        dust.append(specks)
    return FramePlan(vent_c=vent_c, normal_c=normal_c, diameter_m=diameter, spin_rad=spin, attach_c=attach_c,
                     weave_px=weave, gain=gain, grain_offset=grain_offset, cloud_offset=cloud_offset, dust=dust)  # fmt: skip


# --- the renderer ----------------------------------------------------------------------------------

_MARGIN = 72            # ideal-canvas margin around the frame, px (covers the barrel distortion and weave)
_GRAIN_MARGIN = 64      # grain tile margin for random crops, px
_CLOUD_TRAVEL = 160     # sky texture margin for the cloud drift, px

_WHITE = np.array([222.0, 226.0, 230.0])   # BGR, backlit white nylon
_ORANGE = np.array([40.0, 105.0, 232.0])   # BGR, international orange
_TAPE = 0.45                                # radial tapes and bands darken the fabric by this factor
_LINE_BGR = np.array([48.0, 48.0, 54.0])


def _blend(roi: NDArray[np.uint8], premultiplied: NDArray[np.float32], transmission: NDArray[np.float32]) -> None:
    """In place: ``roi = roi * transmission + premultiplied`` (float maths, rounded back to uint8)."""
    mixed = roi.astype(np.float32)
    cv2.multiply(mixed, transmission.astype(np.float32, copy=False), dst=mixed)
    cv2.add(mixed, premultiplied.astype(np.float32, copy=False), dst=mixed)
    roi[...] = cv2.convertScaleAbs(mixed)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], scales: tuple[int, ...]) -> NDArray[np.float32]:
    """Fractal noise in [0, 1]: octaves of upsampled white noise."""
    h, w = shape
    total = np.zeros(shape, np.float32)
    weight = 0.0
    for i, scale in enumerate(scales):
        small = rng.standard_normal((max(2, h // scale + 2), max(2, w // scale + 2))).astype(np.float32)
        big = cv2.resize(small, (w + 2 * scale, h + 2 * scale), interpolation=cv2.INTER_CUBIC)[scale : scale + h, scale : scale + w]
        amplitude = 0.55**i
        total += amplitude * big
        weight += amplitude
    total /= weight
    return (total - total.min()) / (total.max() - total.min() + 1e-9)


class SceneRenderer:
    """Renders frames of one film. Build once (the static layers are costly), then
    call :meth:`render` per frame; a pure function of the frame's plan.

    Parameters
    ----------
    camera : Camera
        The rendered world's camera.
    vehicle : Vehicle
    look : FilmLook
    seed : int
    """

    def __init__(self, camera: Camera, vehicle: Vehicle, look: FilmLook, seed: int):
        self.camera, self.vehicle, self.look = camera, vehicle, look
        w, h = camera.width_px, camera.height_px
        self.canvas_size = (w + 2 * _MARGIN, h + 2 * _MARGIN)
        rng = np.random.default_rng([seed, 2])
        # lens: for each distorted output pixel, the ideal canvas pixel it sees
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        ideal = pixels_to_undistorted_pixels(camera, np.stack([u, v], axis=-1))
        if not np.all(np.isfinite(ideal)):
            raise DrogueError("the lens model cannot be inverted over the whole frame; check the distortion")
        self.map_x = (ideal[..., 0] + _MARGIN).astype(np.float32)
        self.map_y = (ideal[..., 1] + _MARGIN).astype(np.float32)
        self.sky = self._make_sky(rng)
        self.glare = self._make_glare()
        self.structure = self._make_structure() if look.capsule_structure else None
        radius = np.hypot((u - camera.cx_px) / (w / 2), (v - camera.cy_px) / (h / 2)) / math.sqrt(2)
        vignette = 1.0 - look.vignetting * np.clip(radius, 0, 1.3) ** 2
        self.vignette = cv2.merge([np.round(vignette * 255).astype(np.uint8)] * 3)  # 255 = 1
        if look.grain_sigma > 0:
            tile = rng.standard_normal((h + _GRAIN_MARGIN, w + _GRAIN_MARGIN)).astype(np.float32)
            if look.grain_size_px > 0.3:
                tile = cv2.GaussianBlur(tile, (0, 0), look.grain_size_px)
            tile = np.round(tile * (look.grain_sigma / tile.std()))
            # luminance grain (the same in every channel), split in two saturating uint8 layers
            self.grain = (cv2.merge([np.clip(tile, 0, 255).astype(np.uint8)] * 3),
                          cv2.merge([np.clip(-tile, 0, 255).astype(np.uint8)] * 3))
        else:
            self.grain = None
        self._canvas = np.empty((self.canvas_size[1], self.canvas_size[0], 3), np.uint8)
        self._line_mask = np.zeros((self.canvas_size[1], self.canvas_size[0]), np.uint8)
        self._textures = [self._make_canopy_texture(chute) for chute in vehicle.chutes]

    # static layers -------------------------------------------------------------------------

    def _make_sky(self, rng: np.random.Generator) -> NDArray[np.float32]:
        cw, ch = self.canvas_size
        h, w = ch + _CLOUD_TRAVEL, cw + _CLOUD_TRAVEL
        rows = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
        top, bottom = np.array([196.0, 150.0, 104.0], np.float32), np.array([228.0, 204.0, 178.0], np.float32)
        sky = np.broadcast_to(top + (bottom - top) * rows, (h, w, 3)).copy()
        if self.look.cloud_cover > 0:
            noise = _smooth_noise(rng, (h, w), (256, 128, 64, 24, 10))
            threshold = 1.0 - self.look.cloud_cover
            density = np.clip((noise - threshold) / 0.18, 0, 1) ** 1.5
            cloud = np.array([238.0, 238.0, 240.0], np.float32)
            shade = (0.88 + 0.12 * _smooth_noise(rng, (h, w), (48, 16)))[..., None]
            sky = sky * (1 - density[..., None]) + cloud * shade * density[..., None]
        return np.clip(np.round(sky), 0, 255).astype(np.uint8)

    def _make_glare(self) -> NDArray[np.uint8] | None:
        if self.look.glare <= 0:
            return None
        cw, ch = self.camera.size  # veiling glare is a lens effect: laid on the distorted frame
        v, u = np.mgrid[0:ch, 0:cw].astype(np.float32)
        sun = np.array([cw + 50.0, -90.0], np.float32)  # just outside the top-right corner
        r = np.hypot(u - sun[0], v - sun[1])
        glow = np.exp(-r / 520.0) + 0.35 * np.exp(-r / 170.0)
        # a faint flare streak through the frame centre
        direction = np.array([cw / 2, ch / 2], np.float32) - sun
        direction /= np.linalg.norm(direction)
        across = np.abs((u - sun[0]) * direction[1] - (v - sun[1]) * direction[0])
        streak = 0.12 * np.exp(-across / 6.0) * np.exp(-r / 1400.0)
        layer = (self.look.glare * (glow + streak)).astype(np.float32)
        layer = np.repeat(layer[..., None], 3, axis=2) * np.array([0.9, 0.97, 1.0], np.float32)
        return np.clip(np.round(layer), 0, 255).astype(np.uint8)

    def _make_structure(self) -> tuple[tuple[slice, slice], NDArray[np.float32], NDArray[np.float32]]:
        """A piece of the capsule (back-shell edge and a bracket) in the lower-left corner.

        Drawn in the ideal canvas at the place whose distorted image is the
        corner, so it is distorted like the rest of the scene.
        """
        cam = self.camera
        w, h = cam.width_px, cam.height_px
        t = np.linspace(0, 1, 40)
        edge = np.column_stack([t * 0.30 * w, h * (0.70 + 0.30 * t**1.6)])  # curved back-shell edge
        outline = np.vstack([[[-_MARGIN + 1.0, h * 0.70]], edge, [[0.30 * w, h + _MARGIN - 1.0], [-_MARGIN + 1.0, h + _MARGIN - 1.0]]])
        inside_frame = np.clip(outline, [0, 0], [w - 1, h - 1])
        ideal = pixels_to_undistorted_pixels(cam, inside_frame) + _MARGIN
        ideal[outline[:, 0] < 0, 0] = 0
        ideal[outline[:, 1] > h - 1, 1] = self.canvas_size[1] - 1
        mask = np.zeros((self.canvas_size[1], self.canvas_size[0]), np.uint8)
        cv2.fillPoly(mask, [np.round(ideal * 16).astype(np.int32)], 255, cv2.LINE_AA, shift=4)
        corners = np.array([[0.05 * w, 0.80 * h], [0.13 * w, 0.78 * h], [0.14 * w, 0.83 * h], [0.06 * w, 0.86 * h]])
        bracket = pixels_to_undistorted_pixels(cam, corners) + _MARGIN
        cv2.fillConvexPoly(mask, np.round(bracket * 16).astype(np.int32), 255, cv2.LINE_AA, shift=4)
        ys, xs = np.nonzero(mask)
        box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
        alpha = (mask[box].astype(np.float32) / 255.0)[..., None]
        alpha3 = np.repeat(alpha, 3, axis=2)
        hh, ww = alpha.shape[:2]
        yy, xx = np.mgrid[0:hh, 0:ww].astype(np.float32)
        base = 52.0 + 26.0 * (xx / ww) - 12.0 * (yy / hh)
        color = np.stack([base * 1.02, base, base * 0.96], axis=-1).astype(np.float32)
        # a bright rim along the edge (sunlit lip) and a bolt row
        edge_ideal = pixels_to_undistorted_pixels(cam, edge) + _MARGIN - [box[1].start, box[0].start]
        lip = np.zeros((hh, ww), np.uint8)
        cv2.polylines(lip, [np.round(edge_ideal * 16).astype(np.int32)], False, 255, 3, cv2.LINE_AA, shift=4)
        for p in edge_ideal[4:36:4]:
            q = p + [6.0, 14.0]
            cv2.circle(lip, (int(q[0] * 16), int(q[1] * 16)), 3 * 16, 160, -1, cv2.LINE_AA, shift=4)
        color += (lip.astype(np.float32) / 255.0 * 110.0)[..., None]
        return box, color * alpha3, 1.0 - alpha3

    # per-frame layers --------------------------------------------------------------------------

    def _make_canopy_texture(self, chute: Chute) -> tuple[NDArray[np.float32], float]:
        """The canopy seen from the riser side, in its own plane: premultiplied BGRA.

        Returns the texture (N, N, 4) and its scale in texels per metre. One texel
        is half an image pixel at the nominal trailing distance; the texture is
        evaluated with 3x3 supersampling, so its edges are antialiased.
        """
        look = self.look
        texels_per_m = 2.0 * self.camera.fx_px / chute.trailing_distance_m
        R = chute.inflated_diameter_m / 2
        n = int(math.ceil(2 * R * 1.04 * texels_per_m)) | 1  # odd: the vent centre is a texel centre
        centre = (n - 1) / 2
        sub = 3
        acc = np.zeros((n, n, 4), np.float64)
        vent_r = chute.vent_diameter_m / 2
        ribbons = 11
        haze = self.sky.reshape(-1, 3)[::9973].mean(axis=0)
        for i in range(sub):
            for j in range(sub):
                ty, tx = np.mgrid[0:n, 0:n].astype(np.float64)
                x = (tx + (j + 0.5) / sub - 0.5 - centre) / texels_per_m
                y = (ty + (i + 0.5) / sub - 0.5 - centre) / texels_per_m
                rho = np.hypot(x, y)
                theta = np.arctan2(y, x)
                disk = rho <= R
                hole = rho >= vent_r
                # ribbons (concentric) with gaps through which the sky shows
                phase = (rho - vent_r) / ((R - vent_r) / ribbons)
                ribbon = (phase - np.floor(phase)) < 0.72
                opacity = disk * hole * np.where(ribbon, 1.0, 0.42)
                # gores: orange and white panels, radial tapes on the seams, vent and skirt bands
                gore_pos = theta * chute.gores / (2 * np.pi)
                gore = np.floor(gore_pos).astype(np.int64) % chute.gores
                seam_m = np.abs(gore_pos - np.round(gore_pos)) * 2 * np.pi * rho / chute.gores
                dark = (seam_m < 0.045) | (np.abs(rho - vent_r - 0.09) < 0.09) | (np.abs(R - rho - 0.07) < 0.07)
                orange = ((gore // 3) % 2 == 0)[..., None]
                fabric = np.where(orange, _ORANGE, _WHITE) * (0.82 + 0.18 * (rho / R))[..., None]
                fabric = fabric * np.where(dark, _TAPE, 1.0)[..., None]
                fabric = haze + look.canopy_contrast * (fabric - haze)
                acc[..., :3] += fabric * opacity[..., None]
                acc[..., 3] += opacity
        return (acc / sub**2).astype(np.float32), texels_per_m

    def _canopy(self, canvas: NDArray[np.float32], plan: FramePlan, f: int, c: int) -> None:
        """Composite chute ``c`` into the canvas, averaged over the sub-frame instants (motion blur).

        A disk in space projects to the ideal image by a homography,
        ``H = K [e1 e2 V]`` from disk-plane metres; the texture is warped with it.
        """
        cam, chute = self.camera, self.vehicle.chutes[c]
        texture, texels_per_m = self._textures[c]
        k = plan.vent_c.shape[1]
        vents = plan.vent_c[f, :, c]
        if np.any(vents[:, 2] <= 1.0):
            return
        radii = plan.diameter_m[f, :, c] / 2
        centre = normalized_to_pixels(cam, vents[:, :2] / vents[:, 2:3]) + _MARGIN
        extent = cam.fx_px * radii / vents[:, 2] * 1.6 + 3  # generous: oblique views stretch the disk
        x0 = int(max(0, np.floor(np.min(centre[:, 0] - extent))))
        x1 = int(min(canvas.shape[1], np.ceil(np.max(centre[:, 0] + extent)) + 1))
        y0 = int(max(0, np.floor(np.min(centre[:, 1] - extent))))
        y1 = int(min(canvas.shape[0], np.ceil(np.max(centre[:, 1] + extent)) + 1))
        if x1 <= x0 or y1 <= y0:
            return
        K_roi = cam.K.copy()
        K_roi[0, 2] += _MARGIN - x0
        K_roi[1, 2] += _MARGIN - y0
        t_centre = (texture.shape[0] - 1) / 2
        acc = np.zeros((y1 - y0, x1 - x0, 4), np.float32)
        for s in range(k):
            e1, e2 = _disk_basis(plan.normal_c[f, s, c])
            spin = plan.spin_rad[f, s, c]
            a1 = math.cos(spin) * e1 + math.sin(spin) * e2
            a2 = -math.sin(spin) * e1 + math.cos(spin) * e2
            scale = (radii[s] / (chute.inflated_diameter_m / 2)) / texels_per_m  # metres per texel
            disk_from_texture = np.array([[scale, 0, -t_centre * scale], [0, scale, -t_centre * scale], [0, 0, 1.0]])
            H = K_roi @ np.column_stack([a1, a2, vents[s]]) @ disk_from_texture
            acc += cv2.warpPerspective(texture, H, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        if k > 1:
            acc *= np.float32(1.0 / k)
        _blend(canvas[y0:y1, x0:x1], acc[..., :3], np.repeat(1 - acc[..., 3:4], 3, axis=2))

    def _lines(self, canvas: NDArray[np.float32], plan: FramePlan, f: int, c: int) -> None:
        """Risers and suspension lines of chute ``c`` at mid-exposure, in front of the canopies."""
        cam, chute = self.camera, self.vehicle.chutes[c]
        mid = plan.vent_c.shape[1] // 2
        V, n, R = plan.vent_c[f, mid, c], plan.normal_c[f, mid, c], plan.diameter_m[f, mid, c] / 2
        if V[2] <= 1.0:
            return
        attach = plan.attach_c[c]
        confluence = V - n * chute.suspension_line_length_m
        e1, e2 = _disk_basis(n)
        angles = plan.spin_rad[f, mid, c] + 2 * np.pi * np.arange(chute.gores) / chute.gores
        rim = V + R * (np.cos(angles)[:, None] * e1 + np.sin(angles)[:, None] * e2)

        def to_canvas(p: NDArray[np.float64]) -> NDArray[np.float64]:
            p = np.atleast_2d(p)
            return normalized_to_pixels(cam, p[:, :2] / p[:, 2:3]) + _MARGIN

        mask = self._line_mask
        q = to_canvas(confluence)[0]
        pts = [q]
        line_level = 120  # thin lines: partial coverage
        for r in to_canvas(rim):
            cv2.line(mask, tuple(np.round(q * 16).astype(int)), tuple(np.round(r * 16).astype(int)), line_level, 1, cv2.LINE_AA, shift=4)
            pts.append(r)
        # the riser, from where it enters the view (4 m in front of the camera) to the confluence
        z_near = 4.0
        if confluence[2] > z_near:
            s = (z_near - attach[2]) / (confluence[2] - attach[2]) if attach[2] < z_near else 0.0
            near = attach + s * (confluence - attach)
            a, b = to_canvas(near)[0], q
            width_a = max(1.0, cam.fx_px * 0.05 / near[2])
            width_b = max(1.0, cam.fx_px * 0.05 / confluence[2])
            along = b - a
            if np.linalg.norm(along) > 1e-6:
                perp = np.array([-along[1], along[0]]) / np.linalg.norm(along)
                quad = np.array([a + perp * width_a / 2, b + perp * width_b / 2, b - perp * width_b / 2, a - perp * width_a / 2])
                cv2.fillConvexPoly(mask, np.round(quad * 16).astype(np.int32), 200, cv2.LINE_AA, shift=4)
                pts += list(quad)
        pts = np.array(pts)
        x0 = int(max(0, np.floor(pts[:, 0].min()) - 2))
        x1 = int(min(canvas.shape[1], np.ceil(pts[:, 0].max()) + 3))
        y0 = int(max(0, np.floor(pts[:, 1].min()) - 2))
        y1 = int(min(canvas.shape[0], np.ceil(pts[:, 1].max()) + 3))
        if x1 <= x0 or y1 <= y0:
            return
        m = (mask[y0:y1, x0:x1].astype(np.float32) / 255.0)[..., None]
        _blend(canvas[y0:y1, x0:x1], m * _LINE_BGR.astype(np.float32), np.repeat(1 - m, 3, axis=2))
        mask[y0:y1, x0:x1] = 0

    def render(self, plan: FramePlan, f: int) -> NDArray[np.uint8]:
        """Frame ``f`` of the plan as a BGR uint8 image (height, width, 3)."""
        cw, ch = self.canvas_size
        ox, oy = (int(v) % _CLOUD_TRAVEL for v in plan.cloud_offset[f])
        canvas = self._canvas
        np.copyto(canvas, self.sky[oy : oy + ch, ox : ox + cw])
        order = np.argsort(-np.linalg.norm(plan.vent_c[f, 0], axis=1))  # far chute first
        for c in order:
            self._canopy(canvas, plan, f, int(c))
        if self.look.suspension_lines:
            for c in order:
                self._lines(canvas, plan, f, int(c))
        if self.structure is not None:
            box, premultiplied, transmission = self.structure
            _blend(canvas[box], premultiplied, transmission)
        dx, dy = plan.weave_px[f]
        if dx or dy:
            image = cv2.remap(canvas, self.map_x - np.float32(dx), self.map_y - np.float32(dy), cv2.INTER_LINEAR)
        else:
            image = cv2.remap(canvas, self.map_x, self.map_y, cv2.INTER_LINEAR)
        # the film: uint8 arithmetic saturates, as exposure does
        out = cv2.multiply(image, self.vignette, scale=float(plan.gain[f]) / 255.0)
        if self.glare is not None:
            cv2.add(out, self.glare, dst=out)
        if self.grain is not None:
            gx, gy = (int(v) for v in plan.grain_offset[f])
            h, w = out.shape[:2]
            cv2.add(out, self.grain[0][gy : gy + h, gx : gx + w], dst=out)
            cv2.subtract(out, self.grain[1][gy : gy + h, gx : gx + w], dst=out)
        for x, y, r, level in plan.dust[f]:
            cv2.circle(out, (int(x * 16), int(y * 16)), int(r * 16), (level, level, level), -1, cv2.LINE_AA, shift=4)
        return out


# --- the whole film -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SynthSpec:
    """Everything that decides a synthetic film (with the camera and vehicle files)."""

    preset: str = "pa1"
    frames: int = 700
    seed: int = 1
    clock: FilmClock = FilmClock()
    perturbations: Perturbations = Perturbations()
    allow_out_of_frame: bool | None = None  # None: the preset decides

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class SynthFilm:
    """A planned film: truth and the renderer's inputs, before any pixel is drawn."""

    spec: SynthSpec
    camera_true: Camera
    vehicle: Vehicle
    look: FilmLook
    series: AngleSeries
    timing: FrameTiming
    plan: FramePlan
    truth: pd.DataFrame
    bet_zero_s: float


def plan_film(spec: SynthSpec, camera: Camera, vehicle: Vehicle, series: AngleSeries | None = None,
              look: FilmLook | None = None) -> SynthFilm:  # fmt: skip
    """Plan a film: timing, motion, truth and every random draw; check the truth is renderable.

    Parameters
    ----------
    spec : SynthSpec
    camera : Camera
        The calibration (the perturbations are applied on top for rendering).
    vehicle : Vehicle
    series : AngleSeries or None
        Per-chute angles (``--angles``); None uses the preset's coning motion.
    look : FilmLook or None
        Overrides the preset's look (its motion is kept).

    Raises
    ------
    DrogueError
        An unknown preset, an angle series that does not cover the film or does
        not name the vehicle's chutes, or a vent that leaves the frame when that
        is not allowed (naming the frame, chute and BET).
    """
    if spec.preset not in PRESETS:
        raise DrogueError(f"--preset {spec.preset!r}: unknown (choose from {', '.join(PRESETS)})")
    preset = PRESETS[spec.preset]
    look = preset.look if look is None else look
    camera_true = perturbed_camera(camera, spec.perturbations)
    timing = plan_timing(spec.frames, spec.clock, spec.perturbations)
    names = tuple(c.name for c in vehicle.chutes)
    half = look.exposure_s / 2
    if series is None:
        bet_zero = float(timing.bet_s[0])
        grid = np.arange(timing.bet_s[0] - 0.05, timing.bet_s[-1] + 0.05, 0.001)
        series = preset.motion.series(grid, names, bet_zero)
    else:
        missing = [n for n in names if n not in series.chute_names]
        if missing:
            raise DrogueError(f"{series.source}: no angles for chute(s) {', '.join(missing)} of the vehicle (have: {', '.join(series.chute_names)})")
        order = [series.chute_names.index(n) for n in names]
        series = replace(series, pitch_deg=series.pitch_deg[order], yaw_deg=series.yaw_deg[order], chute_names=names)
        series.check()
        bet_zero = float(series.bet_s[0])
        if timing.bet_s[0] - half < series.bet_s[0] or timing.bet_s[-1] + half > series.bet_s[-1]:
            raise DrogueError(
                f"{series.source}: covers BET {format_clock(series.bet_s[0])}..{format_clock(series.bet_s[-1])} but the "
                f"film needs {format_clock(timing.bet_s[0] - half)}..{format_clock(timing.bet_s[-1] + half)} "
                f"({spec.frames} frames from film time {format_clock(spec.clock.film_start_s)})"
            )
    plan = plan_frames(camera_true, vehicle, series, timing, look, spec.seed, bet_zero)
    truth = compute_truth(camera_true, vehicle, series, timing, look, plan.weave_px, bet_zero)
    allow = preset.leaves_frame if spec.allow_out_of_frame is None else spec.allow_out_of_frame
    if not allow:
        for chute in vehicle.chutes:
            out = np.nonzero(~truth[f"{chute.name}_vent_in_frame"].to_numpy())[0]
            if out.size:
                f = int(out[0])
                raise DrogueError(
                    f"{series.source}: {chute.name}'s vent leaves the frame at frame {f} (BET {format_clock(truth.bet_s[f])}, "
                    f"pitch {truth[f'{chute.name}_pitch_deg'][f]:.1f} deg, yaw {truth[f'{chute.name}_yaw_deg'][f]:.1f} deg); "
                    "pass --allow-out-of-frame to render it with the frames marked out of view"
                )
    return SynthFilm(spec=spec, camera_true=camera_true, vehicle=vehicle, look=look, series=series,
                     timing=timing, plan=plan, truth=truth, bet_zero_s=bet_zero)  # fmt: skip


# worker-process state: the renderer is built once in the parent and inherited by fork
_WORKER: dict[str, object] = {}


def _render_in_worker(f: int) -> NDArray[np.uint8]:
    renderer: SceneRenderer = _WORKER["renderer"]  # type: ignore[assignment]
    return renderer.render(_WORKER["plan"], f)  # type: ignore[arg-type]


def render_frames(film: SynthFilm, workers: int = 1) -> Iterator[NDArray[np.uint8]]:
    """Yield the film's frames in order (BGR uint8), rendered by ``workers`` processes.

    1 (the default) renders in this process, where OpenCV already spreads each
    remap and warp over the cores; more processes only pay off on many cores,
    since every 6 MB frame must be sent back (``0`` = one per core). The frames
    are the same bit for bit whatever the number of workers.
    """
    renderer = SceneRenderer(film.camera_true, film.vehicle, film.look, film.spec.seed)
    n = film.timing.exposure.size
    duplicate = film.timing.duplicate
    workers = (os.cpu_count() or 1) if workers <= 0 else workers
    previous: NDArray[np.uint8] | None = None
    if workers == 1 or n < 4:
        for f in range(n):
            # a duplicated frame is the same film frame scanned twice: the same image, grain and all
            previous = previous if duplicate[f] and previous is not None else renderer.render(film.plan, f)
            yield previous
        return
    import multiprocessing as mp

    _WORKER["renderer"], _WORKER["plan"] = renderer, film.plan
    try:
        with mp.get_context("fork").Pool(workers) as pool:
            for f, image in enumerate(pool.imap(_render_in_worker, range(n), chunksize=2)):
                previous = previous if duplicate[f] and previous is not None else image
                yield previous
    finally:
        _WORKER.clear()


def write_film(film: SynthFilm, path: str | os.PathLike, workers: int = 1,
               progress: Callable[[int], None] | None = None) -> None:  # fmt: skip
    """Render the film into a video file (``mp4v`` in a QuickTime ``.mov``), atomically.

    Rendering and encoding overlap (the encoder runs in a thread, fed through a
    short queue). The video is written under a temporary name, its frame count
    checked on reading back, then renamed into place.
    """
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    cam = film.camera_true
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), film.spec.clock.fps, cam.size)
    if not writer.isOpened():
        raise DrogueError(f"{path}: OpenCV cannot open an mp4v video writer here")
    import queue
    import threading

    frames: queue.Queue = queue.Queue(maxsize=4)
    failure: list[BaseException] = []

    def encode() -> None:
        while (frame := frames.get()) is not None:
            try:
                writer.write(frame)
            except BaseException as exc:  # surfaced in the main thread
                failure.append(exc)

    encoder = threading.Thread(target=encode, name="synth-encoder", daemon=True)
    encoder.start()
    try:
        for i, frame in enumerate(render_frames(film, workers)):
            if failure:
                raise failure[0]
            frames.put(frame)
            if progress is not None:
                progress(i + 1)
    except BaseException:
        frames.put(None)
        encoder.join()
        writer.release()
        tmp.unlink(missing_ok=True)
        raise
    frames.put(None)
    encoder.join()
    writer.release()
    if failure:
        tmp.unlink(missing_ok=True)
        raise failure[0]
    check = cv2.VideoCapture(str(tmp))
    count = int(check.get(cv2.CAP_PROP_FRAME_COUNT))
    check.release()
    if count != film.timing.exposure.size:
        tmp.unlink(missing_ok=True)
        raise DrogueError(f"{path}: wrote {film.timing.exposure.size} frames but the file reads back {count}")
    os.replace(tmp, path)


def truth_angle_table(film: SynthFilm) -> pd.DataFrame:
    """The truth as a drogue angle series (``drogue.DrogueAngles`` fields), one row per frame."""
    names = [c.name for c in film.vehicle.chutes]
    columns = ["bet_s", "pitch_deg", "yaw_deg"] + [f"{n}_{a}" for n in names for a in ("pitch_deg", "yaw_deg")]
    return film.truth[columns]


def write_truth(film: SynthFilm, stem: os.PathLike | str, provenance_record: dict, attachments: dict[str, bytes]) -> tuple[str, str]:
    """Write the truth of a film as ``<stem>.truth.mcap`` and ``<stem>.truth.csv`` (atomically).

    The MCAP holds ``/truth/angles`` (a ``drogue.DrogueAngles`` series on the true
    BET), ``/truth/frames`` (every truth column per frame) and
    ``/camera/calibration`` (the rendered world's camera), with metadata records
    ``synth`` (the spec, the look, the motion), ``perturbations`` and
    ``camera_true``, and the calibration and vehicle files attached.
    """
    from pathlib import Path

    from drogue.runfile import ANGLES_SCHEMA, RunWriter, angles_schema, camera_calibration_message

    stem = Path(stem)
    mcap_path = stem.with_name(stem.name + ".truth.mcap")
    csv_path = stem.with_name(stem.name + ".truth.csv")
    truth = film.truth
    frames_schema = {"title": "drogue.SynthTruthFrame", "type": "object",
                     "properties": {c: {"type": "boolean" if truth[c].dtype == bool else "number"} for c in truth.columns}}  # fmt: skip
    with RunWriter(mcap_path, provenance_record) as run:
        run.add_topic("/camera/calibration", "foxglove.CameraCalibration")
        run.add_topic("/truth/angles", ANGLES_SCHEMA, angles_schema(len(film.vehicle.chutes)))
        run.add_topic("/truth/frames", "drogue.SynthTruthFrame", frames_schema)
        run.write("/camera/calibration", float(truth.bet_s.iloc[0]), camera_calibration_message(film.camera_true, float(truth.bet_s.iloc[0])))
        run.write_frame("/truth/angles", truth_angle_table(film))
        run.write_frame("/truth/frames", truth)
        preset = PRESETS[film.spec.preset]
        run.add_metadata("synth", {"spec": film.spec.to_dict(), "look": asdict(film.look), "motion": asdict(preset.motion),
                                   "angles_source": film.series.source, "bet_zero_s": film.bet_zero_s})  # fmt: skip
        run.add_metadata("perturbations", asdict(film.spec.perturbations))
        cam = film.camera_true
        run.add_metadata("camera_true", {"fx_px": cam.fx_px, "fy_px": cam.fy_px, "cx_px": cam.cx_px, "cy_px": cam.cy_px,
                                         "D": list(cam.D), "R_body_from_camera": cam.require_mounting().R_body_from_camera,
                                         "camera_position_body_m": cam.require_mounting().camera_position_body_m})  # fmt: skip
        for name, data in attachments.items():
            run.attach(name, data, "application/yaml" if name.endswith((".yaml", ".yml")) else "text/csv")
    tmp = csv_path.with_name(f".{csv_path.name}.{os.getpid()}.partial")
    truth.to_csv(tmp, index=False, float_format="%.6f")
    os.replace(tmp, csv_path)
    return str(mcap_path), str(csv_path)
