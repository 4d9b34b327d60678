"""The diagnosis's verdict: which side the gap is on, with the evidence, and what a test engineer does about
each selected effect (:mod:`drogue.diagnose.diagnosis`). No I/O."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from drogue.compare.alignment import AXES
from drogue.diagnose.effects import EFFECTS, track_axes
from drogue.diagnose.gap import MIN_SPEARMAN, Covariate
from drogue.diagnose.selection import MIN_HELDOUT_GAIN, NOISE_FLOOR_FACTOR, EffectFit, named

if TYPE_CHECKING:
    from collections.abc import Sequence

    from drogue.compare.alignment import Comparison
    from drogue.diagnose.alternatives import Alternative
    from drogue.diagnose.effects import GapContext

#: A selected set whose withheld residual stays above this many times the measurement's noise leaves the rest unexplained.
UNEXPLAINED_FACTOR = 3.0

#: Parameters this many typical sizes (Effect.scale) from doing nothing are flagged as implausible in the verdict.
IMPLAUSIBLE_SCALES = 10.0


#: The effects whose signature is a residual growing with a covariate: the covariate is evidence where one is selected
SIGNATURES = {
    "image_radius_px": {"lens_distortion", "camera_misalignment"},
    "amplitude_deg": {"amplitude_dependent_cmq"},
    "angular_rate_deg_s": {"time_offset", "drogue_force"},
    "drogue_angle_deg": {"angle_bias", "chute_averaging"},
}


def side_and_evidence(selected: list[EffectFit], covariates: list[Covariate], noise_deg: float, gap_deg: float) -> tuple[str, list[str]]:
    evidence = []
    for step in selected:
        removed = 1 - step.heldout_total_deg / max(step.heldout_before_total_deg, 1e-12)
        evidence.append(
            f"{step.name} ({EFFECTS[step.name].side} side) removes {100 * removed:.0f} % of the withheld gap "
            f"left before it (BIC {step.bic_delta:+.0f})"
        )
    # a dependence on a covariate is evidence where it passes its own test (Covariate.significant), or where an effect
    # whose signature it is was selected on withheld data (the lens's grows toward the frame's edges): a smooth
    # residual over one oscillation correlates with any smooth covariate by chance, so the rank alone says nothing
    chosen = {s.name for s in selected}
    strongest: dict[str, Covariate] = {}
    for cv in covariates:
        corroborated = bool(chosen & SIGNATURES.get(cv.name, set())) and abs(cv.spearman) >= MIN_SPEARMAN
        if (cv.significant or corroborated) and (cv.name not in strongest or abs(cv.spearman) > abs(strongest[cv.name].spearman)):
            strongest[cv.name] = cv
    hints = {
        "image_radius_px": ("toward the frame's edges", "toward the frame's centre"),
        "angular_rate_deg_s": ("with the angular rate", "as the angular rate falls"),
        "amplitude_deg": ("with the oscillation's amplitude", "as the oscillation's amplitude falls"),
        "drogue_angle_deg": ("with the drogue's angle", "as the drogue's angle falls"),
    }
    for name, cv in sorted(strongest.items(), key=lambda kv: -abs(kv[1].spearman)):
        why = (
            f"on {cv.effective_samples:.0f} effective samples"
            if cv.significant
            else f"as {' and '.join(sorted(chosen & SIGNATURES[name]))} explains, selected on withheld data"
        )
        evidence.append(f"the {cv.axis} residual grows {hints[name][0 if cv.spearman > 0 else 1]}: rank correlation {cv.spearman:+.2f}, {why}")
    if not selected:
        if gap_deg <= NOISE_FLOOR_FACTOR * noise_deg:
            return "none", [
                f"the gap ({gap_deg:.2g} deg RMS) is within {NOISE_FLOOR_FACTOR:g} times the measurement's noise "
                f"({noise_deg:.2g} deg): nothing to explain"
            ]
        return "none", evidence or [
            f"no candidate effect shrinks the withheld gap by {100 * MIN_HELDOUT_GAIN:.0f} % (and by "
            f"{NOISE_FLOOR_FACTOR:g} times the noise) with the information criterion's agreement"
        ]
    sides = {"measurement" if EFFECTS[s.name].side in ("measurement", "kinematic") else "dynamics" for s in selected}
    return (sides.pop() if len(sides) == 1 else "both"), evidence


def action(name: str, params: dict[str, float], scenario=None, camera=None) -> str:
    """What to do about a selected effect with its fitted ``params``, and how: for a dynamics effect the ``--set``
    keys ``drogue simulate`` takes (from the diagnosed ``scenario``'s values)."""
    p = params
    if name == "angle_bias":
        return (
            f"offset the reference by {p['bias_pitch_deg']:+.3g} deg pitch and {p['bias_yaw_deg']:+.3g} deg yaw, or look for a "
            "flow-angle bias in the capsule's wake"
        )
    if name == "time_offset":
        return f"re-check the film-to-BET sync: the measured clock lags by {p['lag_s']:+.4f} s (add it to track's --sync offset)"
    if name == "camera_misalignment":
        return (
            f"correct the calibration's camera mounting by the rotation ({p['rotation_x_deg']:+.3g}, {p['rotation_y_deg']:+.3g}, "
            f"{p['rotation_z_deg']:+.3g}) deg about the camera's x, y, z axes"
        )
    if name == "lens_distortion":
        k1 = f": k1 {camera.k1 + p['delta_k1']:.5g} instead of {camera.k1:.5g}" if camera is not None else f" (k1 {p['delta_k1']:+.4g})"
        return f"recalibrate the lens{k1}"
    if name == "chute_averaging":
        return (
            f"compare per chute: the measured effective drogue weighs the first chute {p['first_chute_weight']:.2f}, not evenly "
            "(one chute's angles, or positions averaged)"
        )
    chutes = list(getattr(scenario, "chutes", ()) or ())
    if name == "drogue_force":
        f = p["drogue_force_factor"]
        keys = " ".join(f"--set chutes.{k}.cds_m2={c.cds_m2 * f:.4g}" for k, c in enumerate(chutes))
        return (
            (f"scale the drogues' pull by {f:.3f}: {keys} (or wake_q_ratio by the same factor: the angles see only their product)")
            if keys
            else f"scale the drogues' pull (wake_q_ratio x CdS) by {f:.3f}"
        )
    if name == "wind":
        if scenario is None:
            return "add the fitted wind to the scenario's"
        along, right = track_axes(scenario)
        total = np.asarray(scenario.wind_m_s, float) + p["wind_along_track_m_s"] * along + p["wind_cross_track_m_s"] * right
        return (
            f"--set wind.velocity_m_s=[{total[0]:.3g}, {total[1]:.3g}, {total[2]:.3g}]: the scenario's wind "
            f"[{', '.join(f'{v:.3g}' for v in scenario.wind_m_s)}] m/s plus the fitted one (the value replaces the scenario's)"
        )
    if name == "amplitude_dependent_cmq":
        if scenario is None:
            return "revise the capsule's Cm_q table (offset and amplitude dependence)"
        aoa = np.asarray(scenario.aero.total_aoa_deg, float)
        table = np.asarray(scenario.aero.cmq, float) + p["cmq_offset"] + p["cmq_slope_per_45deg"] * aoa / 45.0
        return f"revise the capsule's Cm_q table: --set aero.cmq=[{', '.join(f'{v:.3g}' for v in table)}]"
    if name == "legacy_alignment":
        keys = " ".join(f"--set chutes.{k}.legacy_alignment={p['legacy_alignment']:.3g}" for k in range(len(chutes)))
        return f"turn the two-body model's pull toward the attach-point velocity (the Apollo legacy premise): {keys}".rstrip(": ")
    if name == "initial_state":
        if scenario is None:
            return "start the scenario where the film's first frames show it"
        rates = np.degrees(np.asarray(scenario.body_rates_rad_s, float)) + [p["start_p_deg_s"], p["start_q_deg_s"], p["start_r_deg_s"]]
        return (
            f"start the scenario where the film shows it: --set initial.drogue_pitch_deg={scenario.drogue_pitch_deg + p['start_pitch_deg']:.4g} "
            f"--set initial.drogue_yaw_deg={scenario.drogue_yaw_deg + p['start_yaw_deg']:.4g} "
            f"--set initial.roll_deg={scenario.roll_deg + p['start_roll_deg']:.4g} "
            f"--set initial.body_rates_deg_s=[{rates[0]:.4g}, {rates[1]:.4g}, {rates[2]:.4g}]"
        )
    raise ValueError(f"no action for {name}")


def effect_text(name: str, fit: EffectFit, scenario, camera) -> str:
    """One selected effect in the verdict: its parameters with their sigmas, then what to do (only with identifiable
    values; a parameter that is not is given with what would pin it)."""
    effect = EFFECTS[name]
    numbers = ", ".join(f"{k} {fit.params[k]:.4g} ± {fit.param_sigmas[k]:.2g}" for k in effect.params)
    weak = [k for k in effect.params if k in fit.unidentified]
    text = f"{name} ({numbers})"
    if not weak:
        return f"{text}: {action(name, fit.params, scenario, camera)}"
    why = [f"{k} is not identifiable ({fit.unidentified[k]})" for k in weak]
    pin = " a best-estimated trajectory (--trajectory) would pin it" if name == "wind" else " a longer record, or one with more motion, would pin it"
    if len(weak) == len(effect.params):
        return f"{text}: {'; '.join(why)}, so no value is given to apply;{pin}"
    return f"{text}: {'; '.join(why)} (not a value to apply;{pin}); {action(name, fit.params, scenario, camera)} for the rest"


def verdict_text(
    comparison: Comparison,
    tried: list[EffectFit],
    selected: list[EffectFit],
    absorbing: list[EffectFit],
    side: str,
    noise_deg: float,
    context: GapContext | None = None,
    alternatives: Sequence[Alternative] = (),
) -> str:
    """The verdict, from the comparison, the candidates tried alone, what the selection chose (``selected``, each step's
    fit) and set aside (``absorbing``), the side, and the measurement's noise (deg); ``context`` names the scenario and
    camera an action refers to; ``alternatives``: the selected set first, then those the record cannot tell from it."""
    rms = ", ".join(f"{axis} {comparison.axes[axis].rms_before_deg:.3g}" for axis in AXES)
    gap = max(comparison.axes[axis].rms_before_deg for axis in AXES)
    absorbed = ""
    if absorbing:
        a = absorbing[0]
        in_sample = math.sqrt(np.mean([v * v for v in a.rms_after_deg.values()]))
        absorbed = (
            f" {' + '.join(named(a.effects))} was set aside: it fits the record to {in_sample:.3g} deg in-sample but predicts "
            f"the record's halves, each from the other, only to {a.halves_deg:.3g} deg (from {a.heldout_before_total_deg:.3g}): "
            f"the start absorbing the gap, not a cause."
        )
    if not selected:
        tried_text = f" (tried {', '.join(e.name for e in tried)})" if tried else ""
        if gap <= NOISE_FLOOR_FACTOR * noise_deg:
            return (
                f"No gap beyond the measurement's noise: RMS {rms} deg, within {NOISE_FLOOR_FACTOR:g} times the noise of about "
                f"{noise_deg:.2g} deg; nothing is selected{tried_text}."
            )
        if gap <= UNEXPLAINED_FACTOR * noise_deg:
            return (
                f"The measurement and the reference agree within the measurement's noise (RMS {rms} deg, noise about "
                f"{noise_deg:.2g} deg){tried_text}.{absorbed}"
            )
        return (
            f"No candidate effect explains the gap (RMS {rms} deg) on withheld data: none shrinks it by "
            f"{100 * MIN_HELDOUT_GAIN:.0f} % with the information criterion's agreement{tried_text}; the reference does not move like "
            f"the measurement (a model-structure difference, or an effect outside the library).{absorbed}"
        )
    last = selected[-1]
    removed = 1 - last.heldout_total_deg / max(selected[0].heldout_before_total_deg, 1e-12)
    chosen = named(last.effects)
    scenario, camera = (context.scenario, context.camera) if context is not None else (None, None)
    text = (
        f"The gap (RMS {rms} deg) is {'on both sides' if side == 'both' else f'on the {side} side'}: {' + '.join(chosen)} "
        f"{'removes' if len(chosen) == 1 else 'remove'} "
        f"{100 * removed:.0f} % of it on withheld data. " + ". ".join(effect_text(n, last, scenario, camera) for n in chosen)
    )
    noise = noise_deg
    if last.heldout_total_deg > UNEXPLAINED_FACTOR * noise:
        text += (
            f". What remains ({last.heldout_total_deg:.3g} deg on withheld data, against the measurement's noise of about "
            f"{noise:.2g} deg) no candidate explains: the reference does not move like the measurement"
        )
    implausible = [
        k
        for e in chosen
        for k, start, scale in zip(EFFECTS[e].params, EFFECTS[e].start, EFFECTS[e].scale)
        if abs(last.params[k] - start) > IMPLAUSIBLE_SCALES * scale
    ]
    if implausible:
        text += f"; {', '.join(implausible)} {'is' if len(implausible) == 1 else 'are'} implausibly large: read as a symptom, not a value"
    if len(alternatives) > 1:
        text += (
            f". The record cannot tell {' + '.join(chosen)} from "
            + "; from ".join(a.text() for a in alternatives[1:])
            + " (each within the noise of it on withheld data; first-ranked: the fewest effects)"
        )
    return text + "." + absorbed
