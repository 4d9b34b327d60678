"""The selection's rules, on hand-made fits (exact: no fitting)."""

from __future__ import annotations

import numpy as np
import pytest

from drogue.diagnose.effects import EFFECTS
from drogue.diagnose.selection import (
    MAX_FOLDS,
    NOISE_FLOOR_FACTOR,
    EffectFit,
    beats,
    canonical,
    contiguous_halves,
    interleaved_folds,
    named,
    paired_difference,
    start_absorbs_gap,
    told_apart,
)
from drogue.diagnose.sets import candidate_sets, proper_subsets, selected_chain


def _fit(before: float, after: float, heldout_before: float, heldout_after: float, effects=("time_offset",), error=None) -> EffectFit:
    both = lambda v: {"pitch": v, "yaw": v}  # noqa: E731
    n = 400
    if error is None:  # white withheld errors of the given RMS
        error = heldout_after * np.random.default_rng(len(effects)).standard_normal((2, n))
        error *= heldout_after / np.sqrt(np.mean(error**2))
    return EffectFit(
        name=effects[-1] if effects else "reference",
        effects=tuple(effects),
        params={},
        param_sigmas={},
        rms_before_deg=both(before),
        rms_after_deg=both(after),
        heldout_rms_before_deg=both(heldout_before),
        heldout_rms_after_deg=both(heldout_after),
        aic_delta=-10.0,
        bic_delta=-10.0,
        side="kinematic",
        samples=n,
        heldout_error_deg=error,
    )


def test_folds_interleave_blocks_shorter_than_the_oscillation_over_the_whole_record():
    t = 46826.0 + np.arange(700) / 200  # 3.5 s
    usable = t >= t[0] + 0.2
    folds = interleaved_folds(t, usable)
    assert len(folds) == MAX_FOLDS  # 3.3 s in 7 blocks of 0.47 s, one per fold
    assert np.array_equal(np.logical_or.reduce(folds), usable) and sum(int(f.sum()) for f in folds) == usable.sum()
    spans = [t[f].max() - t[f].min() for f in folds]
    assert max(spans) < 0.5
    # 7 s: 14 blocks dealt in turn into 7 folds, each fold two blocks 3.3 s apart
    t7 = 46826.0 + np.arange(1400) / 200
    folds7 = interleaved_folds(t7, t7 >= t7[0] + 0.2)
    assert len(folds7) == MAX_FOLDS and all(t7[f].max() - t7[f].min() > 3.0 for f in folds7)
    # a short record still has four blocks
    short = t[:300]
    assert len(interleaved_folds(short, short >= short[0] + 0.2)) == 4
    first, second = contiguous_halves(usable)
    assert t[first].max() < t[second].min() and abs(int(first.sum()) - int(second.sum())) <= 1


def test_two_sets_are_told_apart_only_by_more_than_the_noise_can_make():
    rng = np.random.default_rng(3)
    noise = 0.01 * rng.standard_normal((2, 400))
    truth = _fit(0.3, 0.01, 0.3, 0.01, error=noise)
    # a rival that predicts 0.02 deg differently everywhere: told apart at a resolution of 0.001 deg, not at 0.01
    rival = _fit(0.3, 0.02, 0.3, 0.022, effects=("angle_bias",), error=noise + 0.02)
    mean, sigma = paired_difference(truth, rival, 0.001)
    assert mean == pytest.approx(np.mean((noise + 0.02) ** 2 - noise**2)) and sigma == pytest.approx(2 * 0.02 * 0.001)
    assert told_apart(truth, rival, 0.001) and not told_apart(rival, truth, 0.001)
    assert not told_apart(truth, rival, 0.01)
    # the same predictions are never told apart
    assert not told_apart(truth, truth, 1e-9)


def test_a_larger_set_must_beat_its_subset_by_the_noise_floor_withheld_and_in_the_record():
    noise = 0.01
    smaller = _fit(0.3, 0.30, 0.3, 0.30, effects=())
    # the case that made the rule: the whole record's fit barely moves (0.0111 -> 0.0102 deg) while the withheld
    # residual falls from 0.14 to 0.011 deg: the smaller set's refits fell short, the effect adds nothing
    assert not beats(_fit(0.3, 0.0102, 0.3, 0.011), _fit(0.3, 0.0111, 0.3, 0.14, effects=("angle_bias",)), noise, 1e-4)
    assert beats(_fit(0.30, 0.011, 0.32, 0.012), smaller, noise, 1e-4)
    # withheld gains just below the floor (in quadrature) are not enough
    floor = NOISE_FLOOR_FACTOR * noise
    just_below = (floor**2 + 0.01**2) ** 0.5 - 1e-4
    near = _fit(0.3, 0.3, just_below, just_below, effects=())
    assert not beats(_fit(0.30, 0.011, just_below, 0.01), near, noise, 1e-5)
    # nor a withheld gain under a tenth, nor one the record cannot resolve
    assert not beats(_fit(0.30, 0.011, 0.32, 0.295), _fit(0.3, 0.3, 0.32, 0.32, effects=()), noise, 1e-4)
    assert not beats(_fit(0.30, 0.011, 0.32, 0.012), smaller, noise, 1.0)


def test_a_start_refitted_fit_that_does_not_predict_its_halves_is_the_start_absorbing_the_gap():
    # in-sample 0.24 deg, the halves predicted each from the other to 2.64 deg of a 3.02 deg gap: fits, does not predict
    fit = _fit(3.0, 0.24, 3.02, 0.5, effects=("initial_state", "wind"))
    assert start_absorbs_gap(fit, halves_deg=2.64, gap_deg=3.02)
    # the same numbers without the start refitted, or halves that take most of the gap away, are not
    assert not start_absorbs_gap(_fit(3.0, 0.24, 3.02, 0.5, effects=("time_offset",)), halves_deg=2.64, gap_deg=3.02)
    assert not start_absorbs_gap(fit, halves_deg=1.2, gap_deg=3.02)
    assert not start_absorbs_gap(fit, halves_deg=float("nan"), gap_deg=3.02)


def test_a_start_matched_on_the_record_is_matched_again_with_every_dynamics_change():
    # an independent start (the scenario's own) stands unless initial_state is selected; one matched on the record
    # is matched again beside every dynamics effect, unnamed
    assert canonical(["drogue_force"]) == {"drogue_force"} and canonical(["drogue_force", "initial_state"]) == {"drogue_force", "initial_state"}
    assert canonical(["drogue_force"], start_matched=True) == {"drogue_force", "start_rematched"}
    assert canonical(["drogue_force", "initial_state"], start_matched=True) == {"drogue_force", "start_rematched"}
    assert canonical(["angle_bias", "initial_state"], start_matched=True) == {"angle_bias", "initial_state"}
    assert named(("start_rematched", "drogue_force", "angle_bias")) == ["drogue_force", "angle_bias"]


def test_every_set_of_up_to_three_is_searched_once_and_subsets_include_the_reference():
    legacy = [e for e in EFFECTS.values() if e.name != "legacy_alignment"]
    # 9 candidates: every combination of up to three, 9 + 36 + 84
    sets = candidate_sets(legacy)
    assert len(sets) == len(set(sets)) == 9 + 36 + 84 and all(len(named(tuple(s))) <= 3 for s in sets)
    # with the start matched on the record, initial_state beside a dynamics effect is that effect's set:
    # 5 measurement-side effects, initial_state, 3 dynamics: 25 measurement-side sets, 16 with initial_state among
    # them, 3 x 16 + 3 x 6 + 1 with dynamics
    matched = candidate_sets(legacy, start_matched=True)
    assert len(matched) == 25 + 16 + 3 * 16 + 3 * 6 + 1 and frozenset({"start_rematched", "drogue_force"}) in matched
    subsets = proper_subsets(frozenset({"start_rematched", "drogue_force", "angle_bias"}), start_matched=True)
    assert frozenset() in subsets and frozenset({"angle_bias"}) in subsets and frozenset({"start_rematched", "drogue_force"}) in subsets
    assert len(subsets) == 3
    assert set(proper_subsets(frozenset({"initial_state", "drogue_force"}))) == {
        frozenset(),
        frozenset({"initial_state"}),
        frozenset({"drogue_force"}),
    }


def test_the_selected_set_is_told_as_nested_steps_each_against_the_one_before():
    a = _fit(0.3, 0.1, 0.3, 0.12, effects=("angle_bias",))
    b = _fit(0.3, 0.2, 0.3, 0.22, effects=("time_offset",))
    both = _fit(0.3, 0.011, 0.3, 0.012, effects=("angle_bias", "time_offset"))
    fits = {frozenset(f.effects): f for f in (a, b, both)}
    chain = selected_chain(both, fits)
    assert [s.name for s in chain] == ["angle_bias", "time_offset"]
    assert chain[1].heldout_rms_before_deg == a.heldout_rms_after_deg and chain[0].heldout_rms_before_deg == a.heldout_rms_before_deg
