"""The compare stage: two series aligned as ``measured(t) = reference(t - lag) + bias`` per axis and chute, with the
oscillations fitted on each side (:mod:`~drogue.compare.alignment`), and two canopy series compared quantity by
quantity (:mod:`~drogue.compare.canopies`)."""

from drogue.compare.alignment import AXES, AxisAlignment, Comparison, compare, write_comparison
from drogue.compare.canopies import QuantityComparison, canopy_report, compare_canopies

__all__ = ["AXES", "AxisAlignment", "Comparison", "QuantityComparison", "canopy_report", "compare", "compare_canopies", "write_comparison"]
