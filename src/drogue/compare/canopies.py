"""The canopies' own state compared: a measured :class:`~drogue.angles.CanopySeries` (``track --canopy``) against a
reference one (a simulated run's ``/sim/canopy``, a film's truth), per chute and quantity, with what the riser's
length does over the overlap: its change and its oscillation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drogue.angles import CANOPY_QUANTITIES, CanopySeries
from drogue.errors import DrogueError
from drogue.signal import fit_sinusoid, second_difference_noise

#: The quantities compared, when both sides have them.
COMPARED = ("riser_length_m", "range_m", "axis_from_riser_deg")

#: An oscillation of the riser's length is reported as seen when its amplitude exceeds this many times the
#: measurement's own noise a sample (from its second differences, robustly).
SEEN_FACTOR = 3.0

#: A riser's change over the record counts as one when it exceeds this (m) and :data:`SEEN_FACTOR` times the noise;
#: a reference's below it holds the riser at its length (the models without a riser).
CHANGE_M = 0.1

#: A measured change follows the reference's when within this fraction of it.
FOLLOWS_FRACTION = 0.25


@dataclass(frozen=True)
class QuantityComparison:
    """One chute's quantity, measured against the reference in the overlap (reference interpolated at the measured samples).

    Attributes
    ----------
    quantity : str
    unit : str
    samples : int
        Measured samples inside the reference's span (not-measured ones left out).
    mean_difference, rms_difference : float
        Of measured - reference, the quantity's unit.
    measured_change, reference_change : float
        The last tenth's mean less the first tenth's, the quantity's unit.
    measured_oscillation, reference_oscillation : (float, float)
        Amplitude (the unit) and frequency (Hz) of the sinusoid best fitting each (a slow drift left out).
    measured_noise : float
        The measured samples' noise, from their second differences (the median's scale), the unit.
    """

    quantity: str
    unit: str
    samples: int
    mean_difference: float
    rms_difference: float
    measured_change: float
    reference_change: float
    measured_oscillation: tuple[float, float]
    reference_oscillation: tuple[float, float]
    measured_noise: float

    def as_dict(self) -> dict:
        return {
            "quantity": self.quantity,
            "unit": self.unit,
            "samples": self.samples,
            "mean_difference": self.mean_difference,
            "rms_difference": self.rms_difference,
            "measured_change": self.measured_change,
            "reference_change": self.reference_change,
            "measured_oscillation": {"amplitude": self.measured_oscillation[0], "frequency_hz": self.measured_oscillation[1]},
            "reference_oscillation": {"amplitude": self.reference_oscillation[0], "frequency_hz": self.reference_oscillation[1]},
            "measured_noise": self.measured_noise,
        }


def compare_canopies(measured: CanopySeries, reference: CanopySeries, lag_s: float = 0.0) -> dict[str, dict[str, QuantityComparison]]:
    """Every chute both sides name, every quantity of :data:`COMPARED` both have: chute -> quantity -> comparison.

    Parameters
    ----------
    lag_s : float
        The reference's lag, s (the angles' comparison finds it): measured(t) is set against reference(t - lag).

    Raises
    ------
    DrogueError
        No chute in common, or no overlap in time.
    """
    chutes = [c for c in measured.chute_names if c in reference.chute_names]
    if not chutes:
        raise DrogueError(
            f"{measured.source} and {reference.source}: no canopy in common "
            f"(measured: {', '.join(measured.chute_names) or 'none'}; reference: {', '.join(reference.chute_names) or 'none'})"
        )
    t = measured.bet_s - lag_s
    inside = (t >= reference.bet_s[0]) & (t <= reference.bet_s[-1])
    if inside.sum() < 8:
        raise DrogueError(f"{measured.source} and {reference.source}: their canopies overlap in fewer than 8 samples")
    out: dict[str, dict[str, QuantityComparison]] = {}
    for name in chutes:
        m, r = measured.chute_names.index(name), reference.chute_names.index(name)
        out[name] = {}
        for quantity in COMPARED:
            if quantity not in measured.quantities or quantity not in reference.quantities:
                continue
            y = measured.quantities[quantity][m][inside]
            y_ref = np.interp(t[inside], reference.bet_s, reference.quantities[quantity][r])
            ok = np.isfinite(y) & np.isfinite(y_ref)
            if ok.sum() < 8:
                continue
            diff = (y - y_ref)[ok]
            out[name][quantity] = QuantityComparison(
                quantity=quantity,
                unit=CANOPY_QUANTITIES[quantity],
                samples=int(ok.sum()),
                mean_difference=float(np.mean(diff)),
                rms_difference=float(np.sqrt(np.mean(diff**2))),
                measured_change=change_over_record(np.where(ok, y, np.nan)),
                reference_change=change_over_record(np.where(ok, y_ref, np.nan)),
                measured_oscillation=fit_sinusoid(t[inside][ok], y[ok], detrend=2),
                reference_oscillation=fit_sinusoid(t[inside][ok], y_ref[ok], detrend=2),
                measured_noise=second_difference_noise(y[ok]),
            )
    return out


def canopy_report(comparison: dict[str, dict[str, QuantityComparison]]) -> dict:
    """A canopy comparison as the JSON a command prints: ``canopy`` (chute -> quantity -> figures) and
    ``canopy_findings`` (:func:`riser_findings`)."""
    return {
        "canopy": {name: {q: c.as_dict() for q, c in quantities.items()} for name, quantities in comparison.items()},
        "canopy_findings": riser_findings(comparison),
    }


def riser_findings(comparison: dict[str, dict[str, QuantityComparison]]) -> list[str]:
    """What the riser's length shows, a sentence per chute: whether it changes over the record as the reference's does
    (an elastic riser against one held at its length), and whether it oscillates above :data:`SEEN_FACTOR` times the
    measurement's noise, against the reference's oscillation."""
    lines = []
    for name, quantities in comparison.items():
        q = quantities.get("riser_length_m")
        if q is not None:
            lines.append(f"{name}: {_change_text(q)}; {_oscillation_text(q)}")
    return lines


def _change_text(q: QuantityComparison) -> str:
    """How the riser's length changes against the reference's."""
    seen = abs(q.measured_change) > max(CHANGE_M, SEEN_FACTOR * q.measured_noise)
    held = abs(q.reference_change) < CHANGE_M
    figures = f"{q.measured_change:+.2f} m over the record, the reference {q.reference_change:+.2f} m; RMS difference {q.rms_difference:.3f} m"
    if seen and held:
        return f"the riser's length changes ({figures}) where the reference holds it: an elastic riser, as the two-body model has it, is seen"
    if seen and abs(q.measured_change - q.reference_change) <= FOLLOWS_FRACTION * abs(q.reference_change):
        return f"the riser's length changes as the reference's does ({figures}): its stretch is seen as the reference has it"
    if seen:
        return f"the riser's length changes otherwise than the reference's ({figures})"
    if not held:
        return f"the riser keeps its length ({figures}): the stretch the reference has is not seen"
    return f"the riser keeps its length, as the reference's ({figures})"


def _oscillation_text(q: QuantityComparison) -> str:
    """Whether the riser's length oscillates above the noise, against the reference's oscillation."""
    amplitude, hz = q.measured_oscillation
    ref_amplitude, ref_hz = q.reference_oscillation
    if np.isfinite(amplitude) and amplitude > SEEN_FACTOR * q.measured_noise:
        if abs(hz - ref_hz) <= 0.1 * ref_hz and abs(amplitude - ref_amplitude) <= FOLLOWS_FRACTION * ref_amplitude:
            return (
                f"it oscillates as the reference's does, at {hz:.2f} Hz with {amplitude:.2f} m amplitude "
                f"(the reference: {ref_amplitude:.2f} m at {ref_hz:.2f} Hz)"
            )
        return (
            f"it oscillates at {hz:.2f} Hz with {amplitude:.2f} m amplitude (the reference: {ref_amplitude:.2f} m at "
            f"{ref_hz:.2f} Hz; a canopy breathing at that frequency would read the same: from one camera its size alone "
            "confounds them)"
        )
    return (
        f"no oscillation stands above {SEEN_FACTOR:g} times the measurement's noise, {q.measured_noise:.3f} m "
        f"(the reference's: {ref_amplitude:.3f} m at {ref_hz:.2f} Hz)"
    )


def change_over_record(x: np.ndarray) -> float:
    """The mean of the last tenth of the samples less that of the first (NaN left out)."""
    finite = x[np.isfinite(x)]
    tenth = max(1, finite.size // 10)
    return float(np.mean(finite[-tenth:]) - np.mean(finite[:tenth]))
