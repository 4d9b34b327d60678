"""The candidate effects a diagnosis tries: small parametric changes to the measurement or to the simulation.

Each effect is a named set of parameters (:class:`Effect`); :class:`GapModel` turns any
set of active effects and their parameter values into the measured angles they predict
from the reference, so that the diagnosis (:mod:`drogue.diagnose.diagnosis`) can fit
them, alone or together, by least squares. The prediction is built in the order the
world works:

1. dynamics (re-simulate the scenario, from the start matched to the measurement,
   with ``drogue_force``, ``wind``, ``amplitude_dependent_cmq`` or ``legacy_alignment``
   changed), else the reference series as given;
2. the clock (``time_offset``: the prediction at ``t - lag``);
3. the camera (``camera_misalignment``, a rotation of the camera about its own axes;
   ``lens_distortion``, an error of the radial coefficient k1): each chute's riser
   direction is taken to the vent, seen by the true camera, and read back through the
   nominal calibration, as the tracker does (:func:`drogue.angles.ray_to_riser_direction`);
4. the averaging (``chute_averaging``: the effective drogue as a weighted mean of the
   chutes' directions instead of the even one);
5. ``angle_bias``: constant pitch and yaw offsets.

No I/O; everything vectorized over samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.angles import AngleSeries
from drogue.camera import Camera
from drogue.compare.alignment import Interpolant
from drogue.errors import DrogueError
from drogue.signal import ar1_effective_samples
from drogue.simulate import simulate
from drogue.simulate.flight import monte_carlo

Side = Literal["measurement", "kinematic", "dynamics"]


@dataclass(frozen=True)
class Effect:
    """One candidate effect.

    Attributes
    ----------
    name : str
    params : tuple of str
        Parameter names, with their unit in the name (``bias_pitch_deg``).
    start : tuple of float
        The values at which the effect does nothing.
    scale : tuple of float
        A typical size of each parameter (for the optimizer's steps, and the prior's spread).
    lower, upper : tuple of float
        Bounds.
    side : str
        "measurement" (the camera, the tracker), "kinematic" (the clock, the averaging) or
        "dynamics" (the simulation).
    needs : frozenset of str
        What it needs to be tried: "camera" (a calibration with its mounting), "chutes"
        (per-chute angles in the reference), "scenario", "two_body" (a two-body scenario).
    description : str
    other_starts : tuple of tuple of float
        Further points a fit of the effect also starts from (offsets from the first fit, in units of ``scale``),
        for a parameter the record sees only through its square near doing nothing (a crosswind: its sign).
    """

    name: str
    params: tuple[str, ...]
    start: tuple[float, ...]
    scale: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    side: Side
    needs: frozenset[str]
    description: str
    other_starts: tuple[tuple[float, ...], ...] = ()


#: The start refitted: with every dynamics effect (a change of the dynamics changes the start that best matches the
#: measurement), and alone as a candidate of its own (the scenario's start is not the flight's). Offsets from the
#: scenario's start; every re-simulating fit holds it to what the film's first frames show
#: (:class:`StartMeasurement`), so that it cannot trade for a cause.
START = Effect(
    "initial_state",
    ("start_pitch_deg", "start_yaw_deg", "start_q_deg_s", "start_r_deg_s", "start_roll_deg", "start_p_deg_s"),
    (0.0,) * 6,
    (0.5, 0.5, 5.0, 5.0, 5.0, 5.0),
    (-20.0, -20.0, -200.0, -200.0, -360.0, -200.0),
    (20.0, 20.0, 200.0, 200.0, 360.0, 200.0),
    "dynamics",
    frozenset({"scenario"}),
    "the scenario's start is not the flight's: the attitude (drogue pitch and yaw, roll) and the body rates at the first "
    "measured BET differ from the scenario's",
)

#: The start re-matched: where the scenario's start was matched on the record itself (``drogue diagnose --scenario``),
#: a change of the dynamics changes the start that matches it, so every set with a dynamics effect refits the start
#: too, unnamed (the start as matched is not a cause; :func:`~drogue.diagnose.selection.canonical`).
REMATCH = replace(START, name="start_rematched", description="the start matched on the record, matched again with the dynamics changed")

#: The names a refitted start goes by.
START_NAMES = frozenset({START.name, REMATCH.name})

#: The library, in a fixed order (it is the order of the tables).
EFFECTS: dict[str, Effect] = {
    e.name: e
    for e in (
        Effect(
            "angle_bias",
            ("bias_pitch_deg", "bias_yaw_deg"),
            (0.0, 0.0),
            (1.0, 1.0),
            (-30.0, -30.0),
            (30.0, 30.0),
            "measurement",
            frozenset(),
            "constant offsets of pitch and yaw (a flow angle in the wake, a reference offset)",
        ),
        Effect(
            "time_offset",
            ("lag_s",),
            (0.0,),
            (0.02,),
            (-1.0,),
            (1.0,),
            "kinematic",
            frozenset(),
            "the measured series' clock lags the reference's by lag_s (both axes alike: a sync error)",
        ),
        Effect(
            "camera_misalignment",
            ("rotation_x_deg", "rotation_y_deg", "rotation_z_deg"),
            (0.0, 0.0, 0.0),
            (0.5, 0.5, 0.5),
            (-15.0, -15.0, -15.0),
            (15.0, 15.0, 15.0),
            "measurement",
            frozenset({"camera"}),
            "the camera rotated about its own axes (x right, y down, z optical) from its calibrated mounting",
        ),
        Effect(
            "lens_distortion",
            ("delta_k1",),
            (0.0,),
            (0.005,),
            (-0.2,),
            (0.2,),
            "measurement",
            frozenset({"camera"}),
            "the lens's radial coefficient k1 is not the calibration's: an error that grows toward the frame's edges",
        ),
        Effect(
            "chute_averaging",
            ("first_chute_weight",),
            (0.5,),
            (0.1,),
            (0.0,),
            (1.0,),
            "kinematic",
            frozenset({"chutes"}),
            "the measured effective drogue weighs the chutes unevenly (one chute's angles, or positions averaged)",
        ),
        START,
        Effect(
            "drogue_force",
            ("drogue_force_factor",),
            (1.0,),
            (0.1,),
            (0.2,),
            (3.0,),
            "dynamics",
            frozenset({"scenario"}),
            "both drogues' pull scaled: a factor on wake_q_ratio x CdS (the capsule's wake, or the drag area: every drogue model "
            "takes them as their product, so no drogue-angle record tells them apart)",
        ),
        Effect(
            "wind",
            ("wind_along_track_m_s", "wind_cross_track_m_s"),
            (0.0, 0.0),
            (2.0, 2.0),
            (-30.0, -30.0),
            (30.0, 30.0),
            "dynamics",
            frozenset({"scenario"}),
            "a wind added to the scenario's, along the air-relative path's horizontal direction at the start "
            "(a tailwind positive) and across it (from the left positive: toward the track's right)",
            ((0.0, 1.5), (0.0, -1.5)),
        ),
        Effect(
            "amplitude_dependent_cmq",
            ("cmq_offset", "cmq_slope_per_45deg"),
            (0.0, 0.0),
            (0.05, 0.05),
            (-1.0, -1.0),
            (1.0, 1.0),
            "dynamics",
            frozenset({"scenario"}),
            "the capsule's Cm_q changed by an offset and by a part growing with the total angle of attack",
        ),
        Effect(
            "legacy_alignment",
            ("legacy_alignment",),
            (0.0,),
            (0.2,),
            (0.0,),
            (1.0,),
            "dynamics",
            frozenset({"scenario", "two_body"}),
            "a two-body model's pull on the capsule turned toward -(attach-point airspeed), the Apollo premise",
        ),
    )
}

#: The ground velocity's uncertainty a best-estimated trajectory is taken to have, m/s (a BET's from radar and GPS).
TRAJECTORY_SIGMA_M_S = 0.1


#: The film's first frames that no fit uses (within LAG_REACH_S of the scenario's start) measure the start when there are
#: at least this many of them.
MIN_START_SAMPLES = 5


@dataclass(frozen=True)
class StartMeasurement:
    """What the film's first frames show of the start: the effective pitch and yaw and their rates at ``bet_s``, with
    their sigmas, from a quadratic through the first frames no fit uses (:func:`measure_start`). Every re-simulating
    fit takes them as four measurements (:meth:`GapModel.start_rows`: the prediction at the same frames through the
    same quadratic, so the quadratic's own error over the frames cancels), so the start is held to what the film
    shows and only what it does not show (roll, roll rate) is free to trade.

    Attributes
    ----------
    bet_s : float
        Where they are taken (the middle of the first frames), BET, s.
    frames_bet_s : ndarray (n,)
        The first frames' BETs, s.
    operator : ndarray (2, n)
        The quadratic's value and slope at ``bet_s`` as weights on the frames' angles (deg -> deg, deg/s).
    values : ndarray (4,)
        Pitch (deg), yaw (deg), pitch rate (deg/s), yaw rate (deg/s).
    sigmas : ndarray (4,)
        Their sigmas, same units (the quadratic's covariance, its residual's serial correlation counted).
    weight_deg : float
        What one sigma weighs in a fit's residual, deg: the angles' noise times sqrt(n / n_eff), a measurement of the
        start counted as the angles' own chi-square counts them (a fit that leaves more than the noise weighs it in
        proportion, :meth:`~drogue.diagnose.selection._Fitter.fit`).
    noise_deg : float
        The angles' noise the weight is made of, deg.
    """

    bet_s: float
    frames_bet_s: NDArray[np.float64]
    operator: NDArray[np.float64]
    values: NDArray[np.float64]
    sigmas: NDArray[np.float64]
    weight_deg: float
    noise_deg: float

    @property
    def samples(self) -> int:
        return int(self.frames_bet_s.size)

    def of(self, pitch_deg: NDArray, yaw_deg: NDArray) -> NDArray[np.float64]:
        """Angles at the first frames (deg) as the four numbers: pitch, yaw, their rates (deg, deg/s)."""
        p, y = self.operator @ pitch_deg, self.operator @ yaw_deg
        return np.array([p[0], y[0], p[1], y[1]])

    def as_dict(self) -> dict:
        names = ("pitch_deg", "yaw_deg", "pitch_rate_deg_s", "yaw_rate_deg_s")
        return {
            "bet_s": self.bet_s,
            "samples": self.samples,
            **{n: float(v) for n, v in zip(names, self.values)},
            **{f"{n}_sigma": float(v) for n, v in zip(names, self.sigmas)},
        }


def measure_start(t: NDArray, pitch: NDArray, yaw: NDArray, first_used_s: float, noise_deg: float) -> StartMeasurement | None:
    """The start as the film's first frames show it (:class:`StartMeasurement`): a quadratic in time through the
    measured samples before ``first_used_s`` (BET, s; those no fit uses), per axis; None with fewer than
    :data:`MIN_START_SAMPLES` of them.

    Parameters
    ----------
    t : ndarray (N,)
        BET, s.
    pitch, yaw : ndarray (N,)
        Effective angles, deg.
    first_used_s : float
        The first BET a fit uses, s.
    noise_deg : float
        The angles' noise, deg (the floor of the sigmas' scale).
    """
    head = t < first_used_s
    n = int(head.sum())
    if n < MIN_START_SAMPLES:
        return None
    th = t[head]
    middle = 0.5 * (th[0] + th[-1])
    design = np.stack([np.ones(n), th - middle, (th - middle) ** 2], axis=1)
    inverse = np.linalg.pinv(design.T @ design)
    operator = (inverse @ design.T)[:2]
    variances, factors = [], []
    for series in (pitch[head], yaw[head]):
        residual = series - design @ (inverse @ design.T @ series)
        factor = n / ar1_effective_samples(residual)
        scale = max(float(np.sqrt(np.sum(residual**2) / max(n - 3, 1))), noise_deg)
        variances.append(np.diag(inverse)[:2] * scale**2 * factor)
        factors.append(factor)
    weight = noise_deg * math.sqrt(max(factors))
    m = StartMeasurement(float(middle), th, operator, np.zeros(4), np.ones(4), float(weight), float(noise_deg))
    sd = np.sqrt(np.array([variances[0][0], variances[1][0], variances[0][1], variances[1][1]]))
    return replace(m, values=m.of(pitch[head], yaw[head]), sigmas=sd)


@dataclass
class GapContext:
    """What the effects act on: the measured samples, the reference, and what the effects need.

    Attributes
    ----------
    bet_s : ndarray (N,)
        The measured samples' BET, seconds of day (finite samples only).
    pitch_deg, yaw_deg : ndarray (N,)
        The measured effective drogue's angles there, deg.
    reference : AngleSeries
        The series the effects are applied to (dynamics effects replace it by re-simulation).
    camera : Camera or None
        The calibration, with its mounting (for the camera effects).
    attach_points_m : ndarray (C, 3) or None
        Each chute's attach point in B, m (the vehicle file), in the reference's chute order.
    trailing_distance_m : ndarray (C,) or None
    scenario : Scenario or None
        The scenario, started where the measurement starts (for the dynamics effects).
    model : str
        The drogue model the scenario is flown with.
    trajectory : Trajectory or None
        A best-estimated trajectory (:class:`drogue.trajectory.Trajectory`): its ground velocity over the
        record is fitted beside the angles whenever the scenario is re-simulated (the capsule drifts with
        the wind: that is what pins the wind).
    velocity_weight_deg_per_m_s : float
        What one m/s of the trajectory's velocity weighs against one degree of angle in those fits
        (the angles' noise over the trajectory's, :data:`TRAJECTORY_SIGMA_M_S`).
    start_measurement : StartMeasurement or None
        What the film's first frames show of the start (held in every fit that refits it).
    start_matched : bool
        Whether the scenario's start was matched on this record (then every dynamics set re-matches it,
        :data:`REMATCH`).
    """

    bet_s: NDArray[np.float64]
    pitch_deg: NDArray[np.float64]
    yaw_deg: NDArray[np.float64]
    reference: AngleSeries
    camera: Camera | None = None
    attach_points_m: NDArray[np.float64] | None = None
    trailing_distance_m: NDArray[np.float64] | None = None
    scenario: object | None = None
    model: str = "legacy"
    trajectory: object | None = None
    velocity_weight_deg_per_m_s: float = 0.0
    start_measurement: StartMeasurement | None = None
    start_matched: bool = False

    @property
    def trajectory_bet_s(self) -> NDArray[np.float64]:
        """The trajectory's samples inside the record (empty without a trajectory), BET, s."""
        if self.trajectory is None:
            return np.empty(0)
        t = np.asarray(self.trajectory.bet_s, float)
        return t[(t >= self.bet_s[0]) & (t <= self.bet_s[-1])]

    def available(self, effect: Effect) -> str:
        """ "" if the effect can be tried here, else why not (one sentence)."""
        if "camera" in effect.needs and (self.camera is None or self.camera.mounting is None):
            return "needs a calibration with its mounting (--calib)"
        if "camera" in effect.needs and self.attach_points_m is None:
            return "needs the vehicle's attach points and trailing distance"
        if "chutes" in effect.needs and len(self.reference.chute_names) < 2:
            return "needs per-chute angles in the reference"
        if "scenario" in effect.needs and self.scenario is None:
            return "needs a scenario to re-simulate (--scenario)"
        if "two_body" in effect.needs and self.model != "two_body":
            return "applies to a two-body reference (--model two_body)"
        return ""


class GapModel:
    """The measured angles a set of active effects predicts from the reference.

    Parameters
    ----------
    context : GapContext
    effects : list of Effect
        The active effects; their parameters are concatenated, in this order, into the
        vector :meth:`predict` takes.
    """

    def __init__(self, context: GapContext, effects: list[Effect]):
        self.context = context
        self.effects = list(effects)
        self.names = [e.name for e in self.effects]
        self.slices: dict[str, slice] = {}
        k = 0
        for e in self.effects:
            self.slices[e.name] = slice(k, k + len(e.params))
            k += len(e.params)
        self.size = k
        self._base_cache: dict = {}
        self._spline_cache: dict = {}
        self._bases: dict = {}  # (id of the base, BETs) -> (base, pitch, yaw, per chute): the last few
        self._offset: dict = {}  # (BETs, per chute) -> the reference less the scenario as given

    def start(self) -> NDArray[np.float64]:
        return np.concatenate([np.asarray(e.start, float) for e in self.effects]) if self.effects else np.empty(0)

    def scale(self) -> NDArray[np.float64]:
        return np.concatenate([np.asarray(e.scale, float) for e in self.effects]) if self.effects else np.empty(0)

    def bounds(self) -> tuple[NDArray, NDArray]:
        if not self.effects:
            return np.empty(0), np.empty(0)
        return (
            np.concatenate([np.asarray(e.lower, float) for e in self.effects]),
            np.concatenate([np.asarray(e.upper, float) for e in self.effects]),
        )

    def params_of(self, x: NDArray, name: str) -> NDArray[np.float64] | None:
        return None if name not in self.slices else np.asarray(x[self.slices[name]], float)

    # --- the prediction, stage by stage ------------------------------------------------------

    @property
    def dynamics(self) -> bool:
        """Whether the prediction re-simulates the scenario."""
        return any(e.side == "dynamics" for e in self.effects)

    def _flown(self, x: NDArray) -> tuple[AngleSeries, NDArray[np.float64]] | None:
        """The scenario re-simulated with the active dynamics effects: its angles, and its ground velocity at the
        trajectory's samples ((3, M), m/s); None without a dynamics effect."""
        if not self.dynamics:
            return None
        key = self._key(x)
        cached = self._base_cache.get(key)
        if cached is None:
            result = simulate(self._scenario(x), self.context.model)
            at = self.context.trajectory_bet_s
            velocity = _velocity_at(at, result.bet_s, result.velocity_m_s)
            cached = (result.series(), velocity)
            self._remember(key, cached)
        if isinstance(cached, str):  # a run of a batch that diverged
            raise DrogueError(f"the re-simulation diverged: {cached}")
        return cached

    def _key(self, x: NDArray) -> tuple[float, ...]:
        return tuple(float(v) for e in self.effects if e.side == "dynamics" for v in x[self.slices[e.name]])

    def _scenario(self, x: NDArray):
        return changed_scenario(self.context.scenario, {e.name: x[self.slices[e.name]] for e in self.effects if e.side == "dynamics"})

    def _remember(self, key: tuple, value) -> None:
        if len(self._base_cache) > 256:
            self._base_cache.clear()
        self._base_cache[key] = value

    def prefetch(self, xs: list[NDArray]) -> None:
        """Fly the scenario for every parameter vector not flown yet in one vectorized batch
        (:func:`~drogue.simulate.flight.monte_carlo`: a finite-difference Jacobian's columns), so that
        :meth:`predict` finds them; a run that diverges makes its :meth:`predict` raise."""
        if not self.dynamics:
            return
        todo: dict[tuple, NDArray] = {}
        for x in xs:
            key = self._key(np.asarray(x, float))
            if key not in self._base_cache:
                todo.setdefault(key, np.asarray(x, float))
        if len(todo) < 2:
            return

        angles = ("pitch_deg", "yaw_deg", "effective_pitch_deg", "effective_yaw_deg", "velocity_m_s")
        result = monte_carlo([self._scenario(x) for x in todo.values()], self.context.model, keep_all_diverged=True, fields=angles)
        f, at = result.fields, self.context.trajectory_bet_s
        for k, key in enumerate(todo):
            if k in result.diverged:
                self._remember(key, result.diverged[k])
                continue
            series = AngleSeries(
                result.bet_s,
                f["pitch_deg"][k],
                f["yaw_deg"][k],
                result.chute_names,
                "re-simulated",
                f["effective_pitch_deg"][k],
                f["effective_yaw_deg"][k],
                "simulated",
            )
            velocity = _velocity_at(at, result.bet_s, f["velocity_m_s"][k])
            self._remember(key, (series, velocity))

    def velocity_residual(self, x: NDArray) -> NDArray[np.float64]:
        """The trajectory's ground velocity minus the re-simulated one at its samples, weighed into degrees
        (``velocity_weight_deg_per_m_s``), east then north then up: (3 M,); empty without a trajectory or a dynamics
        effect (the measurement-side effects leave the flight as it is)."""
        flown = self._flown(x)
        c = self.context
        if flown is None or c.trajectory is None:
            return np.empty(0)
        at = c.trajectory_bet_s
        measured = np.array([np.interp(at, c.trajectory.bet_s, c.trajectory.velocity_m_s[i]) for i in range(3)])
        return (c.velocity_weight_deg_per_m_s * (measured - flown[1])).ravel()

    def start_rows(self, x: NDArray) -> NDArray[np.float64]:
        """The start's measurement (:class:`StartMeasurement`) against the prediction at the same first frames through
        the same quadratic: pitch, yaw and their rates, predicted minus measured over their sigmas, times the
        measurement's weight (deg): (4,); empty when the set does not refit the start or the film's first frames
        measure no start."""
        return self.predict_with_start(x)[2]

    def predict_with_start(self, x: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`predict` at the measured samples and :meth:`start_rows`, in one pass through the camera (a fit
        asks for both at every trial): pitch (N,), yaw (N,), deg, and the start's rows (4,) or (0,)."""
        m = self.context.start_measurement
        if m is None or not START_NAMES & set(self.slices):
            p, y = self.predict(x)
            return p, y, np.empty(0)
        n = self.context.bet_s.size
        when = np.concatenate([self._when(x, self.context.bet_s, False), self._when(x, m.frames_bet_s, True)])
        p, y = self._seen(x, when)
        return p[:n], y[:n], m.weight_deg * (m.of(p[n:], y[n:]) - m.values) / m.sigmas

    def _interpolants(self, base: AngleSeries, effective: bool):
        """A function of BET giving a base series' per-chute (or effective) pitch and yaw, (C, N) each, deg: one cubic
        spline through every series at once when the base has no gap (a re-simulation: the same spline as the
        Interpolant's; :class:`_SplineWeights` makes it a matrix product at BETs asked for again), else an
        :class:`~drogue.compare.alignment.Interpolant` per series (NaN across gaps); NaN outside the base. Built once."""
        key = (id(base), effective)
        found = self._spline_cache.get(key)
        if found is None or found[0] is not base:
            if not effective:
                series = [*base.pitch_deg, *base.yaw_deg]
            else:
                series = [base.effective_pitch_deg, base.effective_yaw_deg]
            stacked = np.array(series, float)
            steps = np.diff(base.bet_s)
            if steps.size >= 3 and np.all(np.isfinite(stacked)) and steps.min() > 0 and steps.max() <= 1.5 * np.median(steps):
                weights = _SplineWeights.of(base.bet_s)

                def at(t: NDArray) -> NDArray:
                    return weights.apply(t, stacked)
            else:
                pieces = [Interpolant(base.bet_s, y) for y in series]

                def at(t: NDArray) -> NDArray:
                    return np.array([f(t) for f in pieces])

            if len(self._spline_cache) > 256:
                self._spline_cache.clear()
            found = self._spline_cache[key] = (base, at)
        return found[1]

    def _base_at(self, x: NDArray, when: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
        """The base's per-chute riser pitch and yaw at the BETs ``when`` ((C, N) each, deg; NaN outside it) and whether
        they are per chute (else one row, the effective drogue's), kept for the last few bases and BETs asked for: a
        fit's measurement-side Jacobian columns share them.

        Without a dynamics effect the base is the reference. With one, it is the reference plus what the
        re-simulation changes: the scenario flown with the effects less the scenario flown as given, per chute where the
        reference and the simulation have the same chutes, else on the effective drogue; so a reference that is not the
        simulator's own (another model's table, a flight whose chutes fly apart) keeps what the simulator does not
        model, and every set starts from the same reference."""
        flown = self._flown(x)
        changed = None if flown is None else flown[0]
        key = (id(changed), hash(when.tobytes()))
        found = self._bases.get(key)
        if found is not None and found[0] is changed:
            return found[1:]
        reference = self.context.reference
        per_chute = bool(reference.chute_names) and (changed is None or tuple(changed.chute_names) == tuple(reference.chute_names))
        if changed is None:
            pitch, yaw = self.base_angles(reference, when, effective=not per_chute)
        else:
            pitch, yaw = self.base_angles(changed, when, effective=not per_chute)
            offset = self._reference_offset(when, per_chute)
            pitch, yaw = pitch + offset[0], yaw + offset[1]
        if len(self._bases) >= 4:  # a fit asks for the BETs of a few clock offsets in turn
            self._bases.pop(next(iter(self._bases)))
        pitch, yaw = np.ascontiguousarray(pitch), np.ascontiguousarray(yaw)
        self._bases[key] = (changed, pitch, yaw, per_chute)
        return pitch, yaw, per_chute

    def _reference_offset(self, when: NDArray, per_chute: bool) -> tuple[NDArray, NDArray]:
        """The reference less the scenario flown as given, at the BETs ``when`` (pitch, yaw: (C, N) or (1, N), deg)."""
        key = (hash(when.tobytes()), per_chute)
        found = self._offset.get(key)
        if found is None:
            flown = self._flown(self.start())[0]  # every effect at doing nothing: the scenario as given
            rp, ry = self.base_angles(self.context.reference, when, effective=not per_chute)
            fp, fy = self.base_angles(flown, when, effective=not per_chute)
            if len(self._offset) >= 8:  # a lag's BETs are asked for once each
                self._offset.pop(next(iter(self._offset)))
            found = self._offset[key] = (rp - fp, ry - fy)
        return found

    def base_angles(self, base: AngleSeries, t: NDArray, effective: bool = False) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A base series' per-chute pitch and yaw at the BETs ``t`` ((C, N) each, deg; one row of the effective drogue for a
        series without chutes, or with ``effective``), NaN outside it and across its gaps."""
        angles = self._interpolants(base, effective or not base.chute_names)(np.asarray(t, float))
        return angles[: angles.shape[0] // 2], angles[angles.shape[0] // 2 :]

    def predict(self, x: NDArray, at: NDArray | None = None, hold: bool = False) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Predicted effective pitch and yaw (deg) at the measured samples (or at ``at``), NaN where the reference has none
        (``hold``: the reference held at its ends instead, as the start's measurement is taken where a clock offset can
        reach before the re-simulation's start).

        Raises
        ------
        DrogueError
            A re-simulation that diverges (the caller treats it as a bad trial).
        """
        t = self.context.bet_s if at is None else np.asarray(at, float)
        return self._seen(x, self._when(x, t, hold))

    def _when(self, x: NDArray, t: NDArray, hold: bool) -> NDArray[np.float64]:
        """The base's BETs seen at the measurement's BETs ``t`` ((N,), s): less the clock offset, held inside the
        reference and the re-simulation with ``hold``."""
        lag = self.params_of(x, "time_offset")
        when = t - (lag[0] if lag is not None else 0.0)
        if hold:
            spans = [self.context.reference.bet_s] + ([self._flown(x)[0].bet_s] if self.dynamics else [])
            when = np.clip(when, max(b[0] for b in spans), min(b[-1] for b in spans))
        return when

    def _seen(self, x: NDArray, when: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The effective pitch and yaw (deg, (N,) each) the measurement reads where the base is at the BETs ``when``."""
        c = self.context
        pitch, yaw, per_chute = self._base_at(x, when)  # (C, N) each
        if per_chute:
            attach, trail = c.attach_points_m, c.trailing_distance_m
        else:  # a table of the effective drogue: one pseudo-chute at the mean attach point
            attach = None if c.attach_points_m is None else c.attach_points_m.mean(axis=0, keepdims=True)
            trail = None if c.trailing_distance_m is None else np.array([c.trailing_distance_m.mean()])
        rotation = self.params_of(x, "camera_misalignment")
        delta_k1 = self.params_of(x, "lens_distortion")
        chutes = pitch.shape[0]
        weight = self.params_of(x, "chute_averaging")
        if chutes > 1 and weight is not None:
            weights = np.full(chutes, (1.0 - float(weight[0])) / (chutes - 1))
            weights[0] = float(weight[0])
        else:
            weights = np.full(chutes, 1.0 / chutes)
        camera_on = rotation is not None or delta_k1 is not None
        if camera_on:
            mounting = c.camera.require_mounting()
            turn = np.eye(3) if rotation is None else cv2.Rodrigues(np.radians(np.asarray(rotation, float)))[0]
            frame = np.asarray(mounting.rotation, float), np.asarray(mounting.position_m, float), turn
            lens = np.array([c.camera.k1, c.camera.k2, c.camera.k3, c.camera.p1, c.camera.p2], float)
            at = np.asarray(attach, float), np.asarray(trail, float)
        else:
            frame, lens, at = (np.eye(3), np.zeros(3), np.eye(3)), np.zeros(5), (np.zeros((chutes, 3)), np.ones(chutes))
        k1 = 0.0 if delta_k1 is None else float(delta_k1[0])
        from drogue.diagnose.kernel import seen_angles  # numba at the first prediction: not in every command's start

        p, y = seen_angles(pitch, yaw, camera_on, *at, *frame, lens, k1, weights)
        bias = self.params_of(x, "angle_bias")
        if bias is not None:
            p, y = p + bias[0], y + bias[1]
        return p, y


class _SplineWeights:
    """The cubic spline through values on one grid of BETs, as a linear map: the spline is linear in the values, so
    spline(t) = W @ values, and a cubic spline's weights fall by about 3.7 times a knot away from the point, so each
    row of W is kept over the knots within BAND of its interval (what is dropped is below 1e-10 of the values). The
    rows come from the splines of PROBES combs (the knots j = p mod PROBES, one spline fit for the grid): inside a
    row's window each comb has one knot, the others lie beyond BAND. Every re-simulation of a diagnosis shares its grid
    and is asked for at the same few sets of BETs, so W is built once per grid and set of BETs, for any BETs at the
    cost of a gather (a lag's BETs too)."""

    BAND = 18
    PROBES = 2 * BAND + 2

    _grids: dict[int, _SplineWeights] = {}

    def __init__(self, grid: NDArray[np.float64]):
        from scipy.interpolate import CubicSpline  # scipy at first use: not in every command's start

        self.grid = grid
        self.probes = min(self.PROBES, grid.size)
        combs = (np.arange(grid.size)[:, None] % self.probes == np.arange(self.probes)).astype(float)
        coefficients = CubicSpline(grid, combs).c  # (4, G - 1, probes)
        banded = self.probes == self.PROBES
        self.offsets = np.arange(-self.BAND, self.BAND + 2) if banded else np.arange(grid.size)  # (K,) knots from each interval
        intervals = np.arange(grid.size - 1)[:, None]
        self.columns = intervals + self.offsets if banded else np.broadcast_to(self.offsets, (grid.size - 1, grid.size))
        self.valid = (self.columns >= 0) & (self.columns < grid.size)
        self.columns = np.clip(self.columns, 0, grid.size - 1)
        # each interval's window of the combs' coefficients, (G - 1, K, 4): one contiguous row per interval asked for
        self.window = np.ascontiguousarray(coefficients[:, intervals, self.columns % self.probes].transpose(1, 2, 0))
        self.first, self.last = grid[0] - 1e-12, grid[-1] + 1e-12
        self.matrices: dict[int, tuple] = {}

    @classmethod
    def of(cls, grid: NDArray[np.float64]) -> _SplineWeights:
        key = hash(np.asarray(grid, float).tobytes())
        found = cls._grids.get(key)
        if found is None or found.grid.size != grid.size:
            if len(cls._grids) > 16:
                cls._grids.clear()
            found = cls._grids[key] = cls(np.array(grid, float))
        return found

    def _matrix(self, t: NDArray[np.float64]):
        """W at the BETs ``t`` ((N,), s) as a sparse (N, G) matrix, and NaN outside the grid (else 0): (N,)."""
        from scipy.sparse import csr_matrix  # scipy at first use: not in every command's start

        g = self.grid.size
        interval = np.clip(np.searchsorted(self.grid, t, side="right") - 1, 0, g - 2)
        dx = (t - self.grid[interval])[:, None]
        c = self.window[interval]  # (N, K, 4)
        weights = np.where(self.valid[interval], ((c[..., 0] * dx + c[..., 1]) * dx + c[..., 2]) * dx + c[..., 3], 0.0)
        k = self.offsets.size
        banded = csr_matrix((weights.ravel(), self.columns[interval].ravel(), np.arange(t.size + 1) * k), shape=(t.size, g))
        return banded, np.where((t >= self.first) & (t <= self.last), 0.0, np.nan)

    def apply(self, t: NDArray, values: NDArray) -> NDArray:
        """The spline through ``values`` ((S, G): S series on the grid) at the BETs ``t`` ((N,), s): (S, N), NaN
        outside the grid."""
        t = np.asarray(t, float)
        key = hash(t.tobytes())
        matrix = self.matrices.get(key)
        if matrix is None:
            if len(self.matrices) >= 32:  # a lag's BETs are asked for a few times each: the oldest go
                self.matrices.pop(next(iter(self.matrices)))
            matrix = self.matrices[key] = self._matrix(t)
        banded, outside = matrix
        return (banded @ values.T).T + outside


def _velocity_at(at: NDArray, bet_s: NDArray, velocity_m_s: NDArray) -> NDArray[np.float64]:
    """A flight's ground velocity ((3, T), m/s) at the BETs ``at``: (3, M), NaN outside the flight."""
    return np.array([np.interp(at, bet_s, velocity_m_s[i], left=np.nan, right=np.nan) for i in range(3)])


def track_axes(scenario) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The wind effect's axes in E (east, north, up): along the air-relative path's horizontal direction at the
    scenario's start, and across it toward the path's right (east when the capsule flies north); unit vectors.
    A path with no horizontal motion takes north as its direction."""
    air = np.asarray(scenario.velocity_m_s, float) - np.asarray(scenario.wind_m_s, float)
    horizontal = np.array([air[0], air[1], 0.0])
    size = float(np.linalg.norm(horizontal))
    along = horizontal / size if size > 1e-6 else np.array([0.0, 1.0, 0.0])
    return along, np.array([along[1], -along[0], 0.0])


def changed_scenario(scenario, changes: dict[str, NDArray]):
    """The scenario with the dynamics effects' parameter values applied (a copy; validated values only)."""
    if scenario is None:
        raise DrogueError("a dynamics effect needs a scenario to re-simulate")
    chutes = list(scenario.chutes)
    aero = scenario.aero
    wind = scenario.wind_m_s
    for name, x in changes.items():
        x = np.asarray(x, float)
        if name == "drogue_force":
            chutes = [replace(ch, cds_m2=ch.cds_m2 * float(x[0])) for ch in chutes]
        elif name == "legacy_alignment":
            chutes = [replace(ch, legacy_alignment=float(x[0])) for ch in chutes]
        elif name == "wind":
            along, right = track_axes(scenario)
            wind = np.asarray(wind, float) + x[0] * along + x[1] * right
        elif name == "amplitude_dependent_cmq":
            aoa = np.asarray(aero.total_aoa_deg, float)
            aero = replace(aero, cmq=np.asarray(aero.cmq, float) + x[0] + x[1] * aoa / 45.0)
        elif name in START_NAMES:
            rates = np.asarray(scenario.body_rates_rad_s, float) + np.radians([x[5], x[2], x[3]])
            scenario = replace(
                scenario,
                drogue_pitch_deg=float(np.clip(scenario.drogue_pitch_deg + x[0], -89, 89)),
                drogue_yaw_deg=float(np.clip(scenario.drogue_yaw_deg + x[1], -89, 89)),
                roll_deg=scenario.roll_deg + x[4],
                body_rates_rad_s=rates,
            )
        else:
            raise ValueError(f"{name} is not a dynamics effect")
    return replace(scenario, chutes=tuple(chutes), aero=aero, wind_m_s=wind)
