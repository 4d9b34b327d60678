"""The simulator started from the film: the initial state estimated from a measured series.

The paper's GEMASS run was initialized "shortly after drogue parachute deployment" and
then needed a bias and a phase shift to match the film. Here the start is fitted to
the film instead: the effective drogue's pitch and yaw and their rates at the run's
first measured BET come from a least-squares fit of the simulated effective angles to
the measured ones over the run's first part (default 0.5 s), so the simulated series
starts where the film does and a later comparison measures the model, not the start.

What is fitted (the scenario's other numbers stay): the attitude, as
``initial.drogue_pitch_deg`` and ``initial.drogue_yaw_deg`` (where the airflow is seen
from the body, which sets the drogue angles), and the pitch and yaw body rates
``initial.body_rates_deg_s[1:]`` (which set the drogue angles' rates); then, where the
angles demand it, ``initial.roll_deg`` (about the airflow) and the roll rate too. Roll
moves the off-axis attach points, so it shows in the drogue angles, but weakly in half a
second: it is fitted (from the four-number fit, under a loose prior around the
scenario's) and kept only if the residual shrinks by more than two more numbers would
make of noise (the Bayesian information criterion). On a ``pa1`` flight whose roll was
14 deg and 7 deg/s from the scenario's, fitting it took the error over 3.5 s from
1.2-1.3 to 0.13-0.17 deg RMS; on noisy angles (0.05 deg) whose roll the scenario had
right, fitting it regardless cost 0.1-0.4 deg, and the criterion declines it.
``initial.bet`` is set to the first measured BET. The end stays the scenario's, unless the
measured series runs longer.

The capsule's altitude and velocity are the scenario's, carried to the first measured
BET: when the film starts after the scenario's ``initial.bet``, the scenario is flown as
it is up to there (its gust and inflation schedules shifted to stay at the same BET).
Without that, on the ``pa1`` scenario, a start 0.15 s after the scenario's own (the
velocity 0.15 s out of date) left 0.57 deg RMS of effective pitch over 3.5 s, where the
right start leaves under 0.01 deg (``tests/simulate/test_match.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from drogue.angles import AngleSeries
from drogue.errors import DrogueError, StageOrderError
from drogue.scenario import Scenario, apply_overrides, scenario_from_dict
from drogue.signal import measurement_noise_deg
from drogue.simulate.flight import simulate
from drogue.timebase import format_clock

#: Fewest measured samples in the window a start is matched on (6 numbers are fitted to their 2 angles each).
MIN_MATCH_SAMPLES = 5

#: The spread of the prior on the scenario's roll (deg) and roll rate (deg/s): the fit moves them as far as the
#: measured angles, within their noise, ask for (a Gaussian prior, weighed against the angles' noise).
ROLL_PRIOR = np.array([45.0, 30.0])


#: The default window, s: a quarter of the PA-1 oscillation; long enough to fix the rates, short
#: enough that the model's own damping and stiffness (what a comparison is to measure) barely act.
DEFAULT_WINDOW_S = 0.5


@dataclass(frozen=True)
class StartMatch:
    """The initial state estimated from a measured series (:func:`match_start`).

    Attributes
    ----------
    bet_start_s : float
        The first measured BET (both effective angles finite), seconds of day: the simulation's start.
    window_s : float
        The measured series' first ``window_s`` seconds were fitted, s.
    samples : int
        Measured samples in the window.
    scenario : dict
        The scenario's values before the match: ``bet_s``, ``drogue_pitch_deg``,
        ``drogue_yaw_deg``, ``roll_deg``, ``body_rates_deg_s`` (p, q, r), ``duration_s``.
    matched : dict
        The same keys after it.
    residual_rms_deg : dict
        RMS of simulated minus measured effective ``pitch`` and ``yaw`` over the window, deg.
    measured_start_deg, simulated_start_deg : dict
        Effective ``pitch`` and ``yaw`` at ``bet_start_s``, measured and simulated, deg.
    model : str
    source : str
        The measured series' source.
    carried_s : float
        The first measured BET less the scenario's own start, s: when positive, the scenario
        was flown that long to carry its altitude and velocity to the film's start; when
        negative, the film starts first and the scenario's state is taken as the film's.
    roll_fitted : bool
        Whether roll and roll rate were fitted too (else the scenario's are kept).
    roll_evidence : float
        The information criterion's verdict on fitting them: positive, they were.
    """

    bet_start_s: float
    window_s: float
    samples: int
    scenario: dict
    matched: dict
    residual_rms_deg: dict
    measured_start_deg: dict
    simulated_start_deg: dict
    model: str
    source: str
    carried_s: float = 0.0
    roll_fitted: bool = False
    roll_evidence: float = 0.0

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


def _initial_values(sc: Scenario) -> dict:
    return {
        "bet_s": sc.bet_start_s,
        "drogue_pitch_deg": sc.drogue_pitch_deg,
        "drogue_yaw_deg": sc.drogue_yaw_deg,
        "roll_deg": sc.roll_deg,
        "body_rates_deg_s": [float(v) for v in np.degrees(sc.body_rates_rad_s)],
        "duration_s": sc.duration_s,
    }


def _carried_to(scenario: Scenario, bet_s: float, model: str) -> list[str]:
    """Overrides that move the scenario's start to ``bet_s``: if that is later than its own start, the
    altitude and the velocity it reaches there, flown as it is, and its time-dependent inputs (a gust,
    inflation schedules) shifted to stay at the same BET; if earlier, its state as it is."""
    shift = bet_s - scenario.bet_start_s
    if abs(shift) <= 1e-9:
        return []
    if shift < 0:  # the film starts first: the scenario's state is all there is, taken at the film's start
        return [f"initial.bet={bet_s!r}"]
    flown = simulate(replace(scenario, duration_s=shift + 2 * scenario.step_s), model)
    z = float(np.interp(bet_s, flown.bet_s, flown.position_m[2]))
    velocity = [float(np.interp(bet_s, flown.bet_s, flown.velocity_m_s[i])) for i in range(3)]
    out = [f"initial.bet={bet_s!r}", f"initial.altitude_m={z!r}", f"initial.velocity_m_s=[{velocity[0]!r}, {velocity[1]!r}, {velocity[2]!r}]"]
    if scenario.gust is not None:
        start, duration, _ = scenario.gust
        if start < shift:
            raise DrogueError(
                f"{scenario.source}: wind.gust starts {start:g} s after initial.bet, before the film's first measured "
                f"BET {format_clock(bet_s)} ({shift:.3f} s after it): set initial.bet to that BET or later"
            )
        out.append(f"wind.gust.start_s={start - shift!r}")
    for i, chute in enumerate(scenario.chutes):
        if chute.cds_fraction_schedule is not None:
            rows = ", ".join(f"[{float(t) - shift!r}, {float(f)!r}]" for t, f in chute.cds_fraction_schedule)
            out.append(f"chutes.{i}.cds_fraction_schedule=[{rows}]")
    return out


def match_start(scenario: Scenario, measured: AngleSeries, model: str = "legacy", window_s: float = DEFAULT_WINDOW_S) -> tuple[Scenario, StartMatch]:
    """Estimate the scenario's initial state from the first part of a measured series.

    Parameters
    ----------
    scenario : Scenario
        What to fly; its initial attitude and pitch and yaw rates are the first guess's
        fallback, and all its other numbers are kept.
    measured : AngleSeries
        A tracked run (or any series), on BET; its effective angles are matched.
    model : str
        The drogue model the match is flown with (the one the comparison will use).
    window_s : float
        Length of the measured series' first part that is fitted, s.

    Returns
    -------
    scenario : Scenario
        The matched scenario (validated, its ``raw`` updated, so it disperses as usual).
    match : StartMatch

    Raises
    ------
    DrogueError
        Fewer than :data:`MIN_MATCH_SAMPLES` measured samples in the window (naming the
        file and the window), or a window length that is not positive.
    """
    if not isinstance(measured, AngleSeries):
        raise StageOrderError(
            f"match_start needs an AngleSeries (read_angle_series, or .series() of a tracked result), got {type(measured).__name__}"
        )
    if not window_s > 0:
        raise DrogueError(f"--match-window-s {window_s}: must be > 0")
    where = measured.source or "measured series"
    before = _initial_values(scenario)
    t_all, t, pitch, yaw = _window(measured, window_s, where)
    t0 = float(t[0])
    base_overrides = _carried_to(scenario, t0, model)
    if base_overrides:
        scenario = scenario_from_dict(apply_overrides(scenario.raw, base_overrides, scenario.source), scenario.source, scenario.vehicle)
    short = replace(scenario, bet_start_s=t0, duration_s=max(float(t[-1] - t0), scenario.step_s) + 2 * scenario.step_s)
    x, evidence, flown = _fitted_start(short, model, t, pitch, yaw)
    sim_pitch, sim_yaw = flown(x)
    # the scenario's end stays where it was, unless the film runs longer
    duration = max(before["duration_s"] - (t0 - before["bet_s"]), float(t_all[-1] - t0) + scenario.step_s)
    roll = (x[4] + 180.0) % 360.0 - 180.0
    overrides = [
        f"initial.drogue_pitch_deg={x[0]!r}",
        f"initial.drogue_yaw_deg={x[1]!r}",
        f"initial.roll_deg={roll!r}",
        f"initial.body_rates_deg_s=[{x[5]!r}, {x[2]!r}, {x[3]!r}]",
        f"integration.duration_s={duration!r}",
    ]
    matched = scenario_from_dict(apply_overrides(scenario.raw, overrides, scenario.source), scenario.source, scenario.vehicle)
    match = StartMatch(
        bet_start_s=t0,
        window_s=window_s,
        samples=int(t.size),
        scenario=before,
        matched=_initial_values(matched),
        carried_s=float(t0 - before["bet_s"]),
        roll_fitted=bool(evidence > 0),
        roll_evidence=float(evidence),
        residual_rms_deg={"pitch": float(np.sqrt(np.mean((sim_pitch - pitch) ** 2))), "yaw": float(np.sqrt(np.mean((sim_yaw - yaw) ** 2)))},
        measured_start_deg={"pitch": float(pitch[0]), "yaw": float(yaw[0])},
        simulated_start_deg={"pitch": float(sim_pitch[0]), "yaw": float(sim_yaw[0])},
        model=model,
        source=where,
    )
    if not all(math.isfinite(v) for v in match.residual_rms_deg.values()):
        raise DrogueError(f"{where}: the start could not be matched (the {model} run diverges from every start tried)")
    return matched, match


def _window(measured: AngleSeries, window_s: float, where: str) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The measured samples' BETs (s, every finite one), and the window's BETs and effective pitch and yaw (deg)."""
    ok = np.isfinite(measured.effective_pitch_deg) & np.isfinite(measured.effective_yaw_deg)
    if not ok.any():
        raise DrogueError(f"{where}: no measured sample (every effective pitch or yaw is missing): nothing to match the start to")
    t_all, pitch_all, yaw_all = measured.bet_s[ok], measured.effective_pitch_deg[ok], measured.effective_yaw_deg[ok]
    t0 = float(t_all[0])
    window = t_all <= t0 + window_s + 1e-9
    t, pitch, yaw = t_all[window], pitch_all[window], yaw_all[window]
    if t.size < MIN_MATCH_SAMPLES:
        raise DrogueError(
            f"{where}: only {t.size} measured sample(s) in the first {window_s:g} s from BET {format_clock(t0)}; "
            f"matching the start needs at least {MIN_MATCH_SAMPLES} (lengthen --match-window-s)"
        )
    return t_all, t, pitch, yaw


def _fitted_start(short: Scenario, model: str, t: NDArray, pitch: NDArray, yaw: NDArray):
    """The start (drogue pitch, drogue yaw, q, r, roll, p; deg, deg/s) that flies ``short`` through the window's
    angles, the BIC's evidence for fitting the roll too, and the function that flies a start to the window's BETs."""
    from scipy.optimize import least_squares  # scipy at first use: not in every command's start

    t0 = float(t[0])
    rates = [float(v) for v in np.degrees(short.body_rates_rad_s)]
    # the first guess: the airflow where the drogues are seen, the body rates from the angles' rates
    # (for a drogue fixed in space, pitch rate ~ +q and yaw rate ~ -r)
    if t[-1] > t0:
        pitch_rate = float(np.polyfit(t - t0, pitch, 1)[0])
        yaw_rate = float(np.polyfit(t - t0, yaw, 1)[0])
    else:
        pitch_rate, yaw_rate = rates[1], -rates[2]
    roll = (short.roll_deg + 180.0) % 360.0 - 180.0  # the same attitude within the bounds (an identified start's roll wanders past 360)
    start = np.array([pitch[0], yaw[0], pitch_rate, -yaw_rate, roll, rates[0]])

    def flown(x) -> tuple[np.ndarray, np.ndarray]:
        trial = replace(
            short,
            drogue_pitch_deg=float(np.clip(x[0], -89, 89)),
            drogue_yaw_deg=float(np.clip(x[1], -89, 89)),
            roll_deg=float(x[4]),
            body_rates_rad_s=np.radians([x[5], x[2], x[3]]),
        )
        result = simulate(trial, model)
        return (np.interp(t, result.bet_s, result.effective_pitch_deg), np.interp(t, result.bet_s, result.effective_yaw_deg))

    # roll and roll rate are seen only weakly in a short window: a prior holds them near the scenario's unless
    # the angles ask otherwise, weighed against the measured angles' own noise
    prior = np.array([roll, rates[0]])
    noise = max(measurement_noise_deg(pitch), measurement_noise_deg(yaw))

    def residual(x):
        held = noise * (np.array([x[4], x[5]]) - prior) / ROLL_PRIOR
        try:
            p, y = flown(x)
        except DrogueError:  # a trial start so wild that the run diverges: a large residual, not a stop
            return np.full(2 * t.size + 2, 1e3)
        return np.concatenate([p - pitch, y - yaw, held])

    low, high = np.array([-89, -89, -2000, -2000, -360, -2000.0]), np.array([89, 89, 2000, 2000, 360, 2000.0])
    scale = np.array([1.0, 1.0, 10.0, 10.0, 10.0, 10.0])
    # first the four numbers the angles show plainly (roll and roll rate held), then all six from there: started
    # together, the weakly seen roll can wander into a far minimum (a two-body fit to a legacy flight found roll
    # -101 deg with 6x the residual of the one near 3 deg)
    primary = least_squares(
        lambda y: residual(np.concatenate([y, start[4:]]))[: 2 * t.size], start[:4], x_scale=scale[:4], bounds=(low[:4], high[:4])
    )
    held = np.concatenate([primary.x, start[4:]])
    full = least_squares(residual, held, x_scale=scale, bounds=(low, high))
    # the six numbers only where the angles demand them: by the Bayesian information criterion, the residual
    # must shrink by more than two more numbers can make of noise (they did 0.2-0.4 deg of harm on noisy angles
    # whose roll the scenario had right, and 1.1 deg of good where it was 14 deg off)
    observations = 2 * t.size
    four, six = float(np.sum(residual(held)[:observations] ** 2)), float(np.sum(full.fun[:observations] ** 2))
    evidence = observations * np.log(max(four, 1e-30) / max(six, 1e-30)) - 2 * np.log(observations)
    return [float(v) for v in (full.x if evidence > 0 else held)], evidence, flown


def pinned_to_trajectory(scenario: Scenario, trajectory) -> Scenario:
    """The scenario with its start's altitude and ground velocity taken from a best-estimated trajectory
    (:class:`drogue.trajectory.Trajectory`) at the scenario's ``initial.bet`` (a matched scenario's: the record's
    first sample) instead of the scenario's carried there; the scenario's wind then makes the velocity air-relative.

    Raises
    ------
    DrogueError
        The trajectory does not cover the start (naming both).
    """
    altitude, velocity = trajectory.at(scenario.bet_start_s)
    pinned = [f"initial.altitude_m={altitude!r}", f"initial.velocity_m_s=[{velocity[0]!r}, {velocity[1]!r}, {velocity[2]!r}]"]
    return scenario_from_dict(apply_overrides(scenario.raw, pinned, scenario.source), scenario.source, scenario.vehicle)
