"""What a report says first, in sentences with numbers: how far the model departs from the track as given, after
identification and after the diagnosed effects, the verdict and what to do, and how well the tracker holds to a
truth or clicks; and the flight the film is of.

Plain functions from the report's records to text; the figures behind each number are in the report's tables.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence

import numpy as np
import yaml

from drogue.compare.alignment import AXES
from drogue.report.tables import Source
from drogue.runfile import Run


def flight_line(run: Run) -> str:
    """The flight the film is of and its date: the vehicle file's name (attached to the run) and the test date."""
    name = ""
    if "vehicle.yaml" in run.attachments:
        try:
            name = str(yaml.safe_load(run.attachments["vehicle.yaml"]).get("name", ""))
        except (yaml.YAMLError, AttributeError):
            name = ""
    date = run.test_date if isinstance(run.test_date, dt.date) else None
    when = f"test of {date.day} {date:%B %Y}" if date else ""
    return ", ".join(x for x in (name, when) if x)


def _rms(values) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if values.size else float("nan")


def _pair(pitch: float, yaw: float, decimals: int = 2) -> str:
    return f"{pitch:.{decimals}f} deg RMS in pitch and {yaw:.{decimals}f} deg in yaw"


def headline(tracked: Source, others: Sequence[Source], identification=None, diagnosis=None, tracked_sigma=None) -> list[str]:
    """The report's first sentences.

    Parameters
    ----------
    tracked : Source
    others : sequence of Source
        Aligned on the tracked run (simulations, clicks, references).
    identification : Identification, optional
    diagnosis : Diagnosis or StoredDiagnosis, optional
    tracked_sigma : dict of axis to ndarray, optional
        The tracked run's standard uncertainty per sample, deg.

    Returns
    -------
    list of str
        One sentence (or two) per finding, in the order an analyst reads them.
    """
    out = []
    sims = [o for o in others if o.role == "simulated"]
    if identification is not None and identification.curves:
        c = identification.curves
        before = [_rms(c[f"measured_{a}_deg"] - c[f"before_{a}_deg"]) for a in AXES]
        after = [_rms(c[f"measured_{a}_deg"] - c[f"fitted_{a}_deg"]) for a in AXES]
        out.append(f"As given, the model departs from the track by {_pair(*before)}, flown from a start matched on the film.")
        halves = identification.withheld_rms_deg
        free = [n.key for n in identification.numbers if not n.key.startswith("initial.")]
        out.append(
            f"After identification ({len(free)} numbers, {', '.join(free)}, fitted with the start over the whole "
            f"record, {identification.model} model), {_pair(*after)}; a fit to either half predicts the other to "
            f"{halves['first_half']:.2f} and {halves['second_half']:.2f} deg (pitch and yaw pooled)."
        )
    elif sims:
        first = sims[0]
        axes = first.comparison.axes
        out.append(
            f"As given, the model ({first.label}) departs from the track by {_pair(*(axes[a].rms_before_deg for a in AXES))}; "
            f"after its best bias and lag, {axes['pitch'].rms_after_deg:.2f} and {axes['yaw'].rms_after_deg:.2f} deg."
        )
    if diagnosis is not None:
        out += _diagnosis_sentences(diagnosis)
    for source in others:
        if source.role == "manual" or source.series.kind == "truth":
            out.append(_tracker_sentence(source, tracked_sigma))
    return out


def _diagnosis_sentences(diagnosis) -> list[str]:
    """After the diagnosed effects, the verdict's first sentence, and what to do."""
    table = diagnosis.residuals()
    out = []
    if diagnosis.selected and "pitch_residual_corrected_deg" in table.columns:
        effects = diagnosis.selected[-1].effects
        before = [_rms(table[f"{a}_residual_deg"]) for a in AXES]
        after = [_rms(table[f"{a}_residual_corrected_deg"]) for a in AXES]
        last = diagnosis.selected[-1]
        share = 1 - last.heldout_total_deg / last.heldout_before_total_deg if last.heldout_before_total_deg > 0 else float("nan")
        out.append(
            f"After the diagnosed effects ({' + '.join(e.replace('_', ' ') for e in effects)}), {_pair(*after)} "
            f"(from {before[0]:.2f} and {before[1]:.2f} against the model the diagnosis starts from); on withheld data "
            f"they remove {100 * share:.0f} % of the gap."
        )
    first = diagnosis.verdict.split(". ")[0].rstrip(".")
    out.append(f"Verdict: {first}.")
    actions = diagnosis.actions()
    if actions:
        out.append("What to do: " + " ".join(f"{a['action'].rstrip('.')}." for a in actions))
    return out


def _tracker_sentence(source: Source, tracked_sigma) -> str:
    """The tracker against a truth or clicks: its RMS after the bias, against its own +-2 sigma."""
    axes = source.comparison.axes
    what = "the clicks" if source.role == "manual" else "the truth"
    text = f"Against {what} ({source.key}), the tracker is off by {_pair(*(axes[a].rms_after_deg for a in AXES), decimals=3)} after a bias of "
    text += f"{axes['pitch'].bias_deg:+.3f} and {axes['yaw'].bias_deg:+.3f} deg"
    if tracked_sigma is not None:
        sigma = [float(np.nanmedian(tracked_sigma[a])) for a in AXES]
        text += f"; its own +-2 sigma is +-{2 * sigma[0]:.3f} and +-{2 * sigma[1]:.3f} deg (median)"
    return text + "."
