"""The selection's rules, on hand-made fits (exact: no fitting)."""

from __future__ import annotations

from drogue.diagnose.selection import NOISE_FLOOR_FACTOR, EffectFit, accepted, needed, start_absorbs_gap


def _fit(before: float, after: float, heldout_before: float, heldout_after: float, effects=("time_offset",), bic: float = -10.0) -> EffectFit:
    both = lambda v: {"pitch": v, "yaw": v}  # noqa: E731
    return EffectFit(
        name=effects[-1],
        effects=tuple(effects),
        params={},
        param_sigmas={},
        rms_before_deg=both(before),
        rms_after_deg=both(after),
        heldout_rms_before_deg=both(heldout_before),
        heldout_rms_after_deg=both(heldout_after),
        aic_delta=bic,
        bic_delta=bic,
        side="kinematic",
        samples=100,
    )


def test_a_step_must_clear_the_noise_floor_withheld_and_in_the_record():
    noise = 0.01
    # the case that made the rule: the whole record's fit barely moves (0.0111 -> 0.0102 deg) while the withheld
    # residual falls from 0.14 to 0.011 deg: the smaller set's half refits fell short, the effect adds nothing
    assert not accepted(_fit(0.0111, 0.0102, 0.14, 0.011), noise)
    # a real effect removes the noise floor from both
    assert accepted(_fit(0.30, 0.011, 0.32, 0.012), noise)
    # withheld and in-sample gains just below the floor (in quadrature) are not enough
    floor = NOISE_FLOOR_FACTOR * noise
    just_below = (floor**2 + 0.01**2) ** 0.5 - 1e-4
    assert not accepted(_fit(0.30, 0.011, just_below, 0.01), noise)
    assert accepted(_fit(0.30, 0.011, just_below + 2e-4, 0.01), noise)
    # the information criterion must agree, and the withheld gap must shrink by a tenth
    assert not accepted(_fit(0.30, 0.011, 0.32, 0.012, bic=1.0), noise)
    assert not accepted(_fit(0.30, 0.011, 0.32, 0.295), noise)


def test_an_effect_is_kept_only_if_dropping_it_costs_what_adding_it_must_bring():
    noise = 0.01
    full = _fit(0.30, 0.0102, 0.30, 0.011)
    # without it: withheld 0.14, but the whole record's fit the same to the noise: not needed
    assert not needed(full, _fit(0.30, 0.0111, 0.30, 0.14), noise)
    assert needed(full, _fit(0.30, 0.08, 0.30, 0.14), noise)


def test_a_start_refitted_fit_that_does_not_predict_is_the_start_absorbing_the_gap():
    # in-sample 0.24 deg, withheld 3.02 -> 2.64 deg: fits, does not predict
    assert start_absorbs_gap(_fit(3.0, 0.24, 3.02, 2.64, effects=("start", "wind")), gap_deg=3.02)
    # the same numbers without the start refitted, or a fit that takes most of the withheld gap away, are not
    assert not start_absorbs_gap(_fit(3.0, 0.24, 3.02, 2.64, effects=("time_offset",)), gap_deg=3.02)
    assert not start_absorbs_gap(_fit(3.0, 0.24, 3.02, 1.2, effects=("start", "wind")), gap_deg=3.02)
    # a later step is judged on the whole gap, not on what the earlier steps left: a bias took 0.88 deg of withheld
    # gap to 0.21, a Cm_q change with the start refitted fits the rest to the noise in-sample and predicts 0.13 deg
    assert not start_absorbs_gap(_fit(0.18, 0.016, 0.21, 0.13, effects=("start", "angle_bias", "amplitude_dependent_cmq")), gap_deg=0.88)
    assert start_absorbs_gap(_fit(0.18, 0.016, 0.21, 0.13, effects=("start", "angle_bias", "amplitude_dependent_cmq")), gap_deg=0.21)
