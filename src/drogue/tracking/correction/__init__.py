"""Correction by hand: hand marks read and checked (:mod:`~drogue.tracking.correction.marks`), the track re-run
through them (:mod:`~drogue.tracking.correction.correct`), and the corrected run file written from an earlier one
(:mod:`~drogue.tracking.correction.retrack`)."""
