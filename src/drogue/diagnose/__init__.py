"""The diagnose stage: where a sim-to-real gap lies and which unmodelled effect causes it.

The candidate effects and their gap models (:mod:`~drogue.diagnose.effects`), the gap's windows and covariates
(:mod:`~drogue.diagnose.gap`), the fits judged on withheld data and the rules that tell sets apart
(:mod:`~drogue.diagnose.selection`), every small set searched (:mod:`~drogue.diagnose.sets`), the sets the record
cannot tell apart and what would (:mod:`~drogue.diagnose.alternatives`), the verdict's words
(:mod:`~drogue.diagnose.verdict`) the diagnosis that strings them together (:mod:`~drogue.diagnose.diagnosis`) and its files
(:mod:`~drogue.diagnose.files`: read, and read back for a report)."""

from drogue.diagnose.diagnosis import Diagnosis, diagnose, diagnose_against_scenario, write_diagnosis
from drogue.diagnose.effects import EFFECTS, Effect
from drogue.diagnose.files import StoredDiagnosis, read_diagnosis
from drogue.diagnose.selection import EffectFit

__all__ = [
    "EFFECTS",
    "Diagnosis",
    "Effect",
    "EffectFit",
    "StoredDiagnosis",
    "diagnose",
    "diagnose_against_scenario",
    "read_diagnosis",
    "write_diagnosis",
]
