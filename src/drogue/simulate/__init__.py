"""The simulate stage: a 6-DOF capsule under drogues, with four drogue models.

The capsule is a rigid body: position and velocity in a flat-earth frame E
(x east, y north, z up, metres), attitude as the quaternion body -> E, body rates
in B (origin at the CG, x_B along the symmetry axis toward the apex and the
drogues). Forces: gravity, the capsule's aerodynamics from tables against total
angle of attack (axial, normal, moment about the moment reference point moved to
the CG, Cm_q), and the drogues, by one of four models:

``legacy``
    The Apollo model: each drogue pulls ``q_chute * CDS`` along -(v_attach - wind),
    with v_attach = v_cg + omega x r_attach and q_chute = wake_q_ratio * q; the
    moment arm lags the motion and damps it.
``equivalent``
    No drogue directions: the chutes' equivalent Cm_alpha and Cm_q (the paper's
    equations 4 and 12, Cm_alpha = -CDS R / (S l), Cm_q = -2 CDS R^2 / (S l^2),
    R the CG-to-attach-point distance, times wake_q_ratio) added to the capsule's,
    acting on the angle between the attach-point line and the airflow; the drag at
    the CG.
``cg_aligned``
    The drag along the CG's airspeed, applied at the attach point (the wind-frame
    approach of JSBSim-like tools): static stiffness, no rate damping.
``two_body``
    Each drogue a point mass (canopy plus enclosed and added air) on an elastic
    riser (spring and damper, slack when compressed) from its attach point, with
    its drag on its own airspeed.

Drogue angles are reported in the tracker's convention: d = unit vector from the
attach point toward the canopy (the force direction) in B, pitch = atan2(d_z, d_x),
yaw = atan2(d_y, d_x); for ``equivalent``, which has no drogue direction, the
direction the legacy premise gives, -(v_attach - wind).

Integration: fixed-step classical Runge-Kutta (RK4) at ``integration.step_s``
(default 0.02 s), then the outputs are interpolated to ``output_rate_hz`` (default
200 Hz, the film's rate) by cubic splines through the steps. The fastest dynamics
(the riser, ~11 rad/s) have omega * dt = 0.2, far inside RK4's stability limit
(2.8), and halving the step changes the pa1 drogue angles by less than 1e-4 deg
(``tests/test_simulate.py``). The equations, RK4 and the resampling are one numba
kernel for every model, one run or a batch of any size (:mod:`~drogue.simulate.kernel`,
compiled at the first run, then loaded from numba's cache; ``docs/simulate.md``).

A run that diverges (NaN, body rates beyond 50 rad/s, a quaternion that blows up,
the ground) stops with a message naming the step and the time; a Monte Carlo
flags its diverged runs and keeps the others.

Modules: :mod:`~drogue.simulate.kernel` (the compiled equations, integrator and resampling),
:mod:`~drogue.simulate.batch` (scenarios packed for it, batches flown on threads),
:mod:`~drogue.simulate.flight` (one run, a Monte Carlo, their results),
:mod:`~drogue.simulate.match` (the start fitted to a film),
:mod:`~drogue.simulate.files` (tables and run files).
"""

from drogue.signal import oscillation_period_and_damping
from drogue.simulate.files import angles_table, canopy_series, canopy_table, state_table, write_monte_carlo_run, write_sim_run
from drogue.simulate.flight import (
    MODELS,
    MONTE_CARLO_FIELDS,
    Model,
    MonteCarloResult,
    SimResult,
    merge_monte_carlo,
    monte_carlo,
    monte_carlo_batches,
    quaternion_to_matrix,
    simulate,
    standard_density,
)

__all__ = [
    "MONTE_CARLO_FIELDS",
    "MODELS",
    "Model",
    "MonteCarloResult",
    "SimResult",
    "angles_table",
    "canopy_series",
    "canopy_table",
    "merge_monte_carlo",
    "monte_carlo",
    "monte_carlo_batches",
    "oscillation_period_and_damping",
    "quaternion_to_matrix",
    "simulate",
    "standard_density",
    "state_table",
    "write_monte_carlo_run",
    "write_sim_run",
]
