"""One vent measured on one frame: its outline and the risers' confluence on the image
(:mod:`~drogue.tracking.vent.geometry`), the edge of the vent's hole (:mod:`~drogue.tracking.vent.edge`), the film's
noise and edge structure (:mod:`~drogue.tracking.vent.structure`), the canopy's radial symmetry
(:mod:`~drogue.tracking.vent.symmetry`) and the correlation match with its uncertainty
(:mod:`~drogue.tracking.vent.correlate`)."""
