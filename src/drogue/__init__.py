"""drogue: drogue parachute motion from on-board film.

Tracking, manual verification, simulation of the Apollo legacy drogue damping
model, comparison and diagnosis of the sim-to-real gap. The curated front door is
:mod:`drogue.api`; the stages are one module each (see the README).
"""

__version__ = "0.1.0"
