"""The canopy's own state: its rim found and fitted as an ellipse (:mod:`~drogue.tracking.canopy.rim`), read as the
angular diameter, range and axis (:mod:`~drogue.tracking.canopy.state`)."""
