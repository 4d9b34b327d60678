"""The simulator started from the film: the initial state estimated from a measured series.

The paper's GEMASS run was initialized "shortly after drogue parachute deployment" and
then needed a bias and a phase shift to match the film. Here the start is fitted to
the film instead: the effective drogue's pitch and yaw and their rates at the run's
first measured BET come from a least-squares fit of the simulated effective angles to
the measured ones over the run's first part (default 0.5 s), so the simulated series
starts where the film does and a later comparison measures the model, not the start.

What is fitted (the scenario's other numbers stay): ``initial.bet`` (set to the first
measured BET, not fitted), ``initial.drogue_pitch_deg`` and ``initial.drogue_yaw_deg``
(where the airflow is seen from the body) and the pitch and yaw body rates
``initial.body_rates_deg_s[1:]``, which set the drogue angles' rates. The duration is
made to cover the whole measured series if it is longer than the scenario's.

The capsule's velocity, altitude and roll rate stay the scenario's, so they should be
the flight's at the film's first measured BET: on the ``pa1`` scenario, a start found
0.15 s after the scenario's own time (its velocity then 0.15 s out of date) leaves
0.57 deg RMS of effective pitch over 3.5 s, where the right start leaves under 0.01 deg
(``tests/simulate/test_match.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from drogue.angles import AngleSeries
from drogue.errors import DrogueError, StageOrderError
from drogue.scenario import Scenario, apply_overrides, scenario_from_dict
from drogue.simulate.flight import simulate
from drogue.timebase import format_clock

#: Fewest measured samples in the window a start is matched on (4 numbers are fitted to them).
MIN_MATCH_SAMPLES = 5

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
        ``drogue_yaw_deg``, ``body_rates_deg_s`` (p, q, r), ``duration_s``.
    matched : dict
        The same keys after it.
    residual_rms_deg : dict
        RMS of simulated minus measured effective ``pitch`` and ``yaw`` over the window, deg.
    measured_start_deg, simulated_start_deg : dict
        Effective ``pitch`` and ``yaw`` at ``bet_start_s``, measured and simulated, deg.
    model : str
    source : str
        The measured series' source.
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

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


def _initial_values(sc: Scenario) -> dict:
    return {"bet_s": sc.bet_start_s, "drogue_pitch_deg": sc.drogue_pitch_deg, "drogue_yaw_deg": sc.drogue_yaw_deg,
            "body_rates_deg_s": [float(v) for v in np.degrees(sc.body_rates_rad_s)], "duration_s": sc.duration_s}  # fmt: skip


def match_start(scenario: Scenario, measured: AngleSeries, model: str = "legacy",
                window_s: float = DEFAULT_WINDOW_S) -> tuple[Scenario, StartMatch]:  # fmt: skip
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
    from scipy.optimize import least_squares

    if not isinstance(measured, AngleSeries):
        raise StageOrderError(f"match_start needs an AngleSeries (read_angle_series, or .series() of a tracked result), "
                              f"got {type(measured).__name__}")  # fmt: skip
    if not window_s > 0:
        raise DrogueError(f"--match-window-s {window_s}: must be > 0")
    where = measured.source or "measured series"
    ok = np.isfinite(measured.effective_pitch_deg) & np.isfinite(measured.effective_yaw_deg)
    if not ok.any():
        raise DrogueError(f"{where}: no measured sample (every effective pitch or yaw is missing): nothing to match the start to")
    t_all, pitch_all, yaw_all = measured.bet_s[ok], measured.effective_pitch_deg[ok], measured.effective_yaw_deg[ok]
    t0 = float(t_all[0])
    window = t_all <= t0 + window_s + 1e-9
    t, pitch, yaw = t_all[window], pitch_all[window], yaw_all[window]
    if t.size < MIN_MATCH_SAMPLES:
        raise DrogueError(f"{where}: only {t.size} measured sample(s) in the first {window_s:g} s from BET {format_clock(t0)}; "
                          f"matching the start needs at least {MIN_MATCH_SAMPLES} (lengthen --match-window-s)")  # fmt: skip
    span = float(t[-1] - t0)
    rates = [float(v) for v in np.degrees(scenario.body_rates_rad_s)]
    # the first guess: the airflow where the drogues are seen, the body rates from the angles' rates
    # (for a drogue fixed in space, pitch rate ~ +q and yaw rate ~ -r)
    if span > 0:
        pitch_rate = float(np.polyfit(t - t0, pitch, 1)[0])
        yaw_rate = float(np.polyfit(t - t0, yaw, 1)[0])
    else:
        pitch_rate, yaw_rate = rates[1], -rates[2]
    start = np.array([pitch[0], yaw[0], pitch_rate, -yaw_rate])
    short = replace(scenario, bet_start_s=t0, duration_s=max(span, scenario.step_s) + 2 * scenario.step_s)

    def flown(x) -> tuple[np.ndarray, np.ndarray]:
        trial = replace(short, drogue_pitch_deg=float(np.clip(x[0], -89, 89)), drogue_yaw_deg=float(np.clip(x[1], -89, 89)),
                        body_rates_rad_s=np.radians([rates[0], x[2], x[3]]))  # fmt: skip
        result = simulate(trial, model)
        return (np.interp(t, result.bet_s, result.effective_pitch_deg), np.interp(t, result.bet_s, result.effective_yaw_deg))

    def residual(x):
        try:
            p, y = flown(x)
        except DrogueError:  # a trial start so wild that the run diverges: a large residual, not a stop
            return np.full(2 * t.size, 1e3)
        return np.concatenate([p - pitch, y - yaw])

    fit = least_squares(residual, start, x_scale=[1.0, 1.0, 10.0, 10.0], bounds=([-89, -89, -2000, -2000], [89, 89, 2000, 2000]))
    x = [float(v) for v in fit.x]
    sim_pitch, sim_yaw = flown(x)
    duration = max(scenario.duration_s, float(t_all[-1] - t0) + scenario.step_s)
    overrides = [f"initial.bet={t0!r}", f"initial.drogue_pitch_deg={x[0]!r}", f"initial.drogue_yaw_deg={x[1]!r}",
                 f"initial.body_rates_deg_s=[{rates[0]!r}, {x[2]!r}, {x[3]!r}]", f"integration.duration_s={duration!r}"]  # fmt: skip
    matched = scenario_from_dict(apply_overrides(scenario.raw, overrides, scenario.source), scenario.source, scenario.vehicle)
    match = StartMatch(
        bet_start_s=t0, window_s=window_s, samples=int(t.size), scenario=_initial_values(scenario), matched=_initial_values(matched),
        residual_rms_deg={"pitch": float(np.sqrt(np.mean((sim_pitch - pitch) ** 2))), "yaw": float(np.sqrt(np.mean((sim_yaw - yaw) ** 2)))},
        measured_start_deg={"pitch": float(pitch[0]), "yaw": float(yaw[0])},
        simulated_start_deg={"pitch": float(sim_pitch[0]), "yaw": float(sim_yaw[0])}, model=model, source=where,
    )  # fmt: skip
    if not all(math.isfinite(v) for v in match.residual_rms_deg.values()):
        raise DrogueError(f"{where}: the start could not be matched (the {model} run diverges from every start tried)")
    return matched, match
