"""The report stage: tracked, manual and simulated runs overlaid, aligned and tabulated, with the identification and
the diagnosis, as HTML and PDF (:mod:`~drogue.report.document`, its tables in :mod:`~drogue.report.tables`, its
figures in :mod:`~drogue.report.figures`, the PDF in :mod:`~drogue.report.pdf`), and the film annotated with the track
(:mod:`~drogue.report.overlay`, ``export --video``)."""

from drogue.report.document import build_report, write_report
from drogue.report.overlay import write_overlay_video
from drogue.report.tables import Report

__all__ = ["Report", "build_report", "write_overlay_video", "write_report"]
