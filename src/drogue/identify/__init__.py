"""The identify stage: a scenario's free numbers fitted to a measured series by output error (the simulator flown
from each trial scenario), with their sigmas, correlations and a withheld-data check
(:mod:`~drogue.identify.output_error`)."""

from drogue.identify.files import read_identification, write_identification
from drogue.identify.output_error import FittedNumber, Identification, identify

__all__ = ["FittedNumber", "Identification", "identify", "read_identification", "write_identification"]
