"""The canopies' own state compared: a measured :class:`~drogue.angles.CanopySeries` (``track --canopy``) against a
reference one (a simulated run's ``/sim/canopy``, a film's truth), per chute and quantity, with what the riser's
length does over the overlap: its change and its oscillation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drogue.angles import CANOPY_QUANTITIES, CanopySeries
from drogue.errors import DrogueError
from drogue.signal import fit_sinusoid

#: The quantities compared, when both sides have them.
COMPARED = ("riser_length_m", "range_m", "axis_from_riser_deg")

#: An oscillation of the riser's length is reported as seen when its amplitude exceeds this many times the
#: measurement's own noise a sample (from its second differences, robustly).
SEEN_FACTOR = 3.0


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
                measured_change=_change(np.where(ok, y, np.nan)),
                reference_change=_change(np.where(ok, y_ref, np.nan)),
                measured_oscillation=fit_sinusoid(t[inside][ok], y[ok], detrend=2),
                reference_oscillation=fit_sinusoid(t[inside][ok], y_ref[ok], detrend=2),
                measured_noise=_noise(y[ok]),
            )
    return out


def riser_findings(comparison: dict[str, dict[str, QuantityComparison]]) -> list[str]:
    """What the riser's length shows, a sentence per chute: its change against the reference's, and an oscillation
    seen (its amplitude above :data:`SEEN_FACTOR` times the scatter about the reference) or not."""
    lines = []
    for name, quantities in comparison.items():
        q = quantities.get("riser_length_m")
        if q is None:
            continue
        amplitude, hz = q.measured_oscillation
        ref_amplitude, ref_hz = q.reference_oscillation
        text = (
            f"{name}: the riser's length changes {q.measured_change:+.2f} m over the overlap "
            f"(the reference {q.reference_change:+.2f} m; RMS difference {q.rms_difference:.3f} m)"
        )
        if np.isfinite(amplitude) and amplitude > SEEN_FACTOR * q.measured_noise:
            text += (
                f"; it oscillates at {hz:.2f} Hz with {amplitude:.2f} m amplitude (the reference: {ref_amplitude:.2f} m at "
                f"{ref_hz:.2f} Hz; a canopy breathing at that frequency would read the same: from one camera its size "
                "alone confounds them)"
            )
        else:
            text += (
                f"; no oscillation stands above {SEEN_FACTOR:g} times the measurement's noise, {q.measured_noise:.3f} m "
                f"(the reference's: {ref_amplitude:.3f} m at {ref_hz:.2f} Hz)"
            )
        lines.append(text)
    return lines


def _noise(samples: np.ndarray) -> float:
    """A smooth series' noise a sample, from its second differences (the median's scale)."""
    second = np.diff(samples, 2)
    return float(np.median(np.abs(second - np.median(second))) / 0.6745 / np.sqrt(6.0)) if second.size else float("nan")


def _change(x: np.ndarray) -> float:
    """The mean of the last tenth of the samples less that of the first (NaN left out)."""
    finite = x[np.isfinite(x)]
    tenth = max(1, finite.size // 10)
    return float(np.mean(finite[-tenth:]) - np.mean(finite[:tenth]))
