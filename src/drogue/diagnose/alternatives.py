"""When one record cannot tell two sets of effects apart: the sets it cannot, and what would tell them apart.

The selected set comes first (:func:`~drogue.diagnose.sets.search_sets`); each other set the record cannot
tell from the best on withheld data is an :class:`Alternative`, with the record length at which the two
would be told apart (both flown on, from the scenario, until their predictions' difference clears the
same test the search applies, with the resolution a longer record brings) and the measurements that
separate their effects (a trajectory for a wind, a second camera for a mounting, ...). No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from drogue.diagnose.effects import EFFECTS, START, GapContext, GapModel
from drogue.diagnose.selection import DIFFERENCE_SIGMAS, EffectFit, effect_named, named
from drogue.errors import DrogueError
from drogue.simulate import simulate

#: A longer record is looked for up to this many times the record's length (and at most MAX_RECORD_S).
LONGER_RECORD_FACTOR = 8.0
MAX_RECORD_S = 60.0

#: What measures an effect independently of the drogue angles, by effect: said where one set has the effect and the
#: other does not.
SEPARATES = {
    "wind": "a best-estimated trajectory (--trajectory), for the wind the capsule drifts with",
    "camera_misalignment": "a second camera, or a fixed feature in the frame (a star, the horizon, the vehicle's structure), for the mounting",
    "lens_distortion": "a lens calibration at the film's focus, for k1",
    "time_offset": "a sync pair against an independent clock (an event on the film and in the BET), for the clock",
    "chute_averaging": "each chute's own angles, for the weighting",
    "angle_bias": "a reference with a known flow angle, for an offset",
    "drogue_force": "the canopies' range from `track --canopy`, for the pull",
    "amplitude_dependent_cmq": "a record at another amplitude, for Cm_q's dependence on it",
    "legacy_alignment": "the canopies' range from `track --canopy`, for the riser's direction",
    START.name: "the film's frames from the first exposure on, for the start",
}


@dataclass(frozen=True)
class Alternative:
    """A set of effects the record cannot tell from the selected one on withheld data (or the selected one itself).

    Attributes
    ----------
    effects : tuple of str
        As the verdict names them.
    fit : EffectFit
    record_s : float or None
        The record length, s, at which this set and the selected one would be told apart (both flown on from the
        scenario); None for the selected set, or where none up to ``longest_s`` would.
    longest_s : float or None
        How long a record was looked at, s (None: no scenario to fly on with).
    separate : list of str
        What would tell the two apart besides a longer record: a measurement for each effect one has and the other lacks.
    """

    effects: tuple[str, ...]
    fit: EffectFit
    record_s: float | None = None
    longest_s: float | None = None
    separate: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        return {
            "effects": list(self.effects),
            "params": self.fit.params,
            "param_sigmas": self.fit.param_sigmas,
            "unidentified": self.fit.unidentified,
            "heldout_rms_deg": self.fit.heldout_total_deg,
            "rms_deg": float(math.sqrt(np.mean([v * v for v in self.fit.rms_after_deg.values()]))),
            "record_s_to_tell_apart": self.record_s,
            "longest_record_tried_s": self.longest_s,
            "would_tell_apart": list(self.separate),
            "fit": self.fit.as_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> Alternative:
        """An alternative as :meth:`as_dict` stored it."""
        return cls(
            tuple(data["effects"]),
            EffectFit.from_dict(data["fit"]),
            data["record_s_to_tell_apart"],
            data["longest_record_tried_s"],
            tuple(data["would_tell_apart"]),
        )

    def text(self) -> str:
        """One line: the set, its withheld error, and what would tell it from the selected one."""
        head = f"{' + '.join(self.effects)} (withheld {self.fit.heldout_total_deg:.3g} deg)"
        ways = []
        if self.record_s is not None:
            ways.append(f"a record of {self.record_s:.1f} s")
        elif self.longest_s is not None:
            ways.append(f"no record up to {self.longest_s:.0f} s (they predict alike)")
        return head + (": told apart by " + "; ".join([*ways[:1], *self.separate]) if ways or self.separate else "")


def alternatives_of(fits: list[EffectFit], context: GapContext, resolution: float) -> list[Alternative]:
    """The selected set (``fits[0]``) and the others the record cannot tell from it, each with what would tell it
    apart (:func:`longer_record_s`, :data:`SEPARATES`)."""
    if not fits:
        return []
    first = fits[0]
    out = [Alternative(tuple(named(first.effects)), first)]
    for fit in fits[1:]:
        mine, theirs = set(named(fit.effects)), set(named(first.effects))
        separate = tuple(SEPARATES[n] for n in sorted(mine ^ theirs, key=list(EFFECTS).index) if not (n == "wind" and context.trajectory is not None))
        record_s, longest = longer_record_s(first, fit, context, resolution)
        out.append(Alternative(tuple(named(fit.effects)), fit, record_s, longest, separate))
    return out


def longer_record_s(first: EffectFit, other: EffectFit, context: GapContext, resolution: float) -> tuple[float | None, float | None]:
    """The record length (s) at which ``first`` and ``other``, flown on from the scenario with their fitted
    parameters, would be told apart: their predictions' RMS difference over the record clears
    2 x DIFFERENCE_SIGMAS x the resolution a record that long brings (``resolution``, deg, shrinking as the square
    root of its length); None if none up to the longest looked at. Returns it and the longest (None, None without
    a scenario to fly on with)."""
    scenario = context.scenario
    if scenario is None:
        return None, None
    t0, t1 = float(context.bet_s[0]), float(context.bet_s[-1])
    span = max(t1 - t0, 1e-3)
    longest = min(LONGER_RECORD_FACTOR * span, MAX_RECORD_S)
    step = float(np.median(np.diff(context.bet_s)))
    t = np.arange(t0, t0 + longest, step)
    extended_scenario = replace(scenario, duration_s=float(t[-1] - scenario.bet_start_s + 0.5))
    try:
        reference = simulate(extended_scenario, context.model).series("reference, flown on")
        extended = replace(context, bet_s=t, scenario=extended_scenario, reference=reference, trajectory=None, start_measurement=None)
        predictions = [GapModel(extended, [effect_named(n) for n in f.effects]).predict(np.asarray(f.x)) for f in (first, other)]
    except DrogueError:
        return None, longest
    difference = np.sqrt(0.5 * ((predictions[0][0] - predictions[1][0]) ** 2 + (predictions[0][1] - predictions[1][1]) ** 2))
    ok = np.isfinite(difference)
    squared = np.cumsum(np.where(ok, difference**2, 0.0))
    counted = np.maximum(np.cumsum(ok), 1)
    length = t - t0 + step
    rms = np.sqrt(squared / counted)
    needed = 2 * DIFFERENCE_SIGMAS * resolution * np.sqrt(span / np.maximum(length, 1e-9))
    beyond = np.nonzero((length > span) & (rms > needed))[0]
    return (float(length[beyond[0]]) if beyond.size else None), float(longest)
