"""Where the vents are when no track says: the detector over a whole frame (:mod:`~drogue.tracking.finding.detect`),
the start found and confirmed over the next frames (:mod:`~drogue.tracking.finding.start`), and a lost vent found again
(:mod:`~drogue.tracking.finding.reacquire`)."""
