"""The rendered world's motion, clock and perturbations: what a synthetic film shows, before its look.

The "reality" perturbations (:class:`Perturbations`) change the camera, the clock or
the frame sequence *of the rendered world only*; the calibration and vehicle files
stay as they are, so a later stage can be tested on data whose effect it was not told
about.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue import pa1
from drogue.angles import AngleSeries, CanopySeries, angles_to_direction
from drogue.camera import Camera, Mounting
from drogue.errors import DrogueError
from drogue.timebase import format_clock
from drogue.vehicle import Chute, Vehicle

#: PA-1 film time when the drogues came into view (the paper), the paper's offset sync, the film's rate.
PA1_FILM_START_S, PA1_BET_MINUS_FILM_S, PA1_FPS = pa1.FILM_START_S, pa1.BET_MINUS_FILM_S, pa1.FPS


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
        return AngleSeries(
            bet_s=np.asarray(bet_s, float),
            pitch_deg=np.stack(pitches),
            yaw_deg=np.stack(yaws),
            chute_names=tuple(chute_names),
            source="coning motion",
        )


@dataclass(frozen=True)
class CanopyMotion:
    """Each canopy's own motion beyond its riser's direction (all zero, the default: it rides the riser rigidly).

    The riser stretches: the vent lies ``stretch_m sin(2 pi stretch_hz t + phase)`` further from the attach point
    along the riser than its trailing distance (the two-body model's elastic riser). The canopy's axis (its disk's
    normal, from the skirt towards the vent) leans from the riser by ``tilt_deg sin(2 pi tilt_hz t + phase)``, in a
    plane through the riser that turns about it at ``tilt_turn_hz`` (a drogue whose pull is not along its riser).
    Each chute has its own phases.

    Attributes
    ----------
    stretch_m : float
        Amplitude of the riser's stretch, metres.
    stretch_hz : float
        Its frequency, Hz.
    tilt_deg : float
        Amplitude of the axis's lean from the riser, degrees.
    tilt_hz, tilt_turn_hz : float
        The lean's frequency and that of its plane's turning about the riser, Hz.
    """

    stretch_m: float = 0.0
    stretch_hz: float = 1.2
    tilt_deg: float = 0.0
    tilt_hz: float = 0.4
    tilt_turn_hz: float = 0.1

    def riser_length_m(self, chute: Chute, chute_index: int, bet_s: NDArray[np.float64], bet_zero_s: float) -> NDArray[np.float64]:
        """Attach point to vent at BETs ``bet_s`` (any shape; motion time counts from ``bet_zero_s``), metres."""
        t = np.asarray(bet_s) - bet_zero_s
        return chute.trailing_distance_m + self.stretch_m * np.sin(2 * np.pi * self.stretch_hz * t + 1.7 * chute_index)

    def axis_b(
        self, riser_b: NDArray[np.float64], chute: Chute, chute_index: int, bet_s: NDArray[np.float64], bet_zero_s: float
    ) -> NDArray[np.float64]:
        """The canopy's axis (unit vectors, shape of ``riser_b``) for riser directions ``riser_b`` (..., 3) at BETs ``bet_s`` (...)."""
        d = riser_b / np.linalg.norm(riser_b, axis=-1, keepdims=True)
        if self.tilt_deg == 0:
            return d
        t = (np.asarray(bet_s) - bet_zero_s)[..., None]
        helper = np.broadcast_to(np.array([0.0, 0.0, 1.0]), d.shape)
        p = np.cross(d, helper)
        p /= np.linalg.norm(p, axis=-1, keepdims=True)
        q = np.cross(d, p)
        turn = 2 * np.pi * self.tilt_turn_hz * t + 0.9 + 2.3 * chute_index
        lean = np.radians(self.tilt_deg) * np.sin(2 * np.pi * self.tilt_hz * t + 0.4 + 1.1 * chute_index)
        return np.cos(lean) * d + np.sin(lean) * (np.cos(turn) * p + np.sin(turn) * q)


@dataclass(frozen=True)
class FlownCanopy:
    """Each canopy's riser length and axis as a flight gave them: a simulated run's ``/sim/canopy`` (the two-body
    riser's stretch, its canopy's lean into its own airflow), in place of a :class:`CanopyMotion`.

    Attributes
    ----------
    series : CanopySeries
        With ``riser_length_m``, ``axis_pitch_deg`` and ``axis_yaw_deg`` for every chute of the vehicle.
    """

    series: CanopySeries

    def _chute(self, chute: Chute) -> int:
        if chute.name not in self.series.chute_names:
            raise DrogueError(f"{self.series.source}: no canopy for chute {chute.name} (have: {', '.join(self.series.chute_names)})")
        return self.series.chute_names.index(chute.name)

    def check(self, chutes: tuple[Chute, ...], bet_start_s: float, bet_end_s: float) -> None:
        """Refuse a flight without a vehicle's chute, a quantity, or the film's time span."""
        missing = [q for q in ("riser_length_m", "axis_pitch_deg", "axis_yaw_deg") if q not in self.series.quantities]
        if missing:
            raise DrogueError(f"{self.series.source}: the canopies have no {', '.join(missing)}")
        for chute in chutes:
            self._chute(chute)
        if bet_start_s < self.series.bet_s[0] or bet_end_s > self.series.bet_s[-1]:
            raise DrogueError(
                f"{self.series.source}: its canopies cover BET {format_clock(self.series.bet_s[0])}..{format_clock(self.series.bet_s[-1])}, "
                f"the film needs {format_clock(bet_start_s)}..{format_clock(bet_end_s)}"
            )

    def _at(self, quantity: str, c: int, bet_s: NDArray[np.float64]) -> NDArray[np.float64]:
        from scipy.interpolate import CubicSpline  # scipy at first use: not in every command's start

        return CubicSpline(self.series.bet_s, self.series.quantities[quantity][c])(np.asarray(bet_s))

    def riser_length_m(self, chute: Chute, chute_index: int, bet_s: NDArray[np.float64], bet_zero_s: float) -> NDArray[np.float64]:
        """Attach point to vent at BETs ``bet_s`` (any shape), metres: the flight's."""
        return self._at("riser_length_m", self._chute(chute), bet_s)

    def axis_b(
        self, riser_b: NDArray[np.float64], chute: Chute, chute_index: int, bet_s: NDArray[np.float64], bet_zero_s: float
    ) -> NDArray[np.float64]:
        """The canopy's axis in B (unit vectors, shape of ``riser_b``) at BETs ``bet_s``: the flight's."""
        c = self._chute(chute)
        return angles_to_direction(self._at("axis_pitch_deg", c, bet_s), self._at("axis_yaw_deg", c, bet_s))


def splayed(series: AngleSeries, vehicle: Vehicle, splay_deg: float, canopy: CanopySeries | None = None) -> tuple[AngleSeries, CanopySeries | None]:
    """A flight's per-chute angles spread ``splay_deg`` each way in yaw (the chute attached further along +y_B to
    +yaw), as real drogues fly apart and a simulator's, side by side, do not; the canopies' axes (``canopy``) turned
    with them.
    """
    side = {c.name: float(np.sign(c.attach_point_m[1])) for c in vehicle.chutes}
    offset = np.array([splay_deg * side.get(name, 0.0) for name in series.chute_names])[:, None]
    spread = AngleSeries(series.bet_s, series.pitch_deg, series.yaw_deg + offset, series.chute_names, series.source, kind=series.kind)
    if canopy is None or "axis_yaw_deg" not in canopy.quantities:
        return spread, canopy
    turned = np.array([splay_deg * side.get(name, 0.0) for name in canopy.chute_names])[:, None]
    quantities = dict(canopy.quantities, axis_yaw_deg=canopy.quantities["axis_yaw_deg"] + turned)
    return spread, replace(canopy, quantities=quantities)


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


def perturbed_camera(camera: Camera, perturbations: Perturbations) -> Camera:
    """The camera of the rendered world: the calibration with the perturbations applied."""
    mounting = camera.require_mounting()
    rotation, _ = cv2.Rodrigues(np.radians(np.asarray(perturbations.mounting_error_deg, float)))
    R = mounting.rotation @ rotation  # a rotation of the camera about its own axes
    dk = perturbations.lens_error
    return replace(
        camera,
        k1=camera.k1 + dk[0],
        k2=camera.k2 + dk[1],
        p1=camera.p1 + dk[2],
        p2=camera.p2 + dk[3],
        k3=camera.k3 + dk[4],
        mounting=Mounting(
            R_body_from_camera=tuple(tuple(float(v) for v in row) for row in R), camera_position_body_m=mounting.camera_position_body_m
        ),
    )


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
    return FrameTiming(
        exposure=exposure,
        film_time_s=film_time,
        bet_s=bet,
        duplicate=np.asarray(duplicate),
        dropped_before=np.asarray(dropped_before, dtype=np.int64),
    )
