"""Every small set of candidate effects fitted jointly, and the sets the record cannot tell apart.

:func:`search_sets` fits every set of up to :data:`MAX_SET_SIZE` candidates (the start refitted with every
dynamics one), each on the whole record and on the interleaved withheld folds
(:func:`~drogue.diagnose.selection.evaluate`), from the best fit of its subsets. A set is *admissible* when it
beats every smaller subset of it, the reference alone included (:func:`~drogue.diagnose.selection.beats`: the
withheld gain, the noise floor, told apart sample by sample); of the admissible sets, those the record cannot
tell from the best on withheld data are the *alternatives*, ranked by parsimony (fewest effects, then fewest
parameters, then the withheld error); the first is the selected set. A re-simulating set whose contiguous
halves show the start absorbing the gap is set aside. No I/O.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np

from drogue.diagnose.effects import EFFECTS, START_NAMES, Effect, GapContext
from drogue.diagnose.selection import (
    NOISE_FLOOR_FACTOR,
    EffectFit,
    beats,
    canonical,
    effect_named,
    named,
    resolution_deg,
    start_absorbs_gap,
    told_apart,
    total_rms_deg,
    withheld_halves_deg,
)

#: The largest set searched (counted as the verdict names it: the start beside a dynamics effect is not counted).
MAX_SET_SIZE = 3

#: The most alternatives a verdict lists.
MAX_ALTERNATIVES = 5


@dataclass(frozen=True)
class SetSearch:
    """What :func:`search_sets` found.

    Attributes
    ----------
    reference : EffectFit
        Nothing added: the reference as given, on the same folds.
    fits : dict
        Every set fitted, by its canonical set of names.
    selected : list of EffectFit
        The first-ranked set as a chain of nested subsets, smallest first, each step's ``name`` the effect it adds and
        its ``before`` figures the step before's (empty: nothing selected).
    alternatives : list of EffectFit
        The admissible sets the record cannot tell from the best on withheld data, first-ranked first (the selected set
        is the first; empty when nothing is selected).
    absorbing : list of EffectFit
        Re-simulating sets set aside as the start absorbing the gap.
    skipped : int
        Sets not fitted: a subset already within the noise floor, which no larger set can beat by it.
    resolution_deg : float
        What the record resolves of a mean over it (:func:`~drogue.diagnose.selection.resolution_deg`), deg.
    """

    reference: EffectFit
    fits: dict[frozenset[str], EffectFit]
    selected: list[EffectFit]
    alternatives: list[EffectFit]
    absorbing: list[EffectFit]
    skipped: int = 0
    resolution_deg: float = float("nan")


def candidate_sets(tried: list[Effect], start_matched: bool = False) -> list[frozenset[str]]:
    """Every set of up to :data:`MAX_SET_SIZE` of the ``tried`` candidates, as fitted (:func:`canonical`), smallest first."""
    names = [e.name for e in tried]
    found: dict[frozenset[str], None] = {}
    for size in range(1, MAX_SET_SIZE + 1):
        for combination in itertools.combinations(names, size):
            found.setdefault(canonical(combination, start_matched))
    return sorted(found, key=lambda s: (len(named(tuple(s))), len(s), [list(EFFECTS).index(n) for n in _ordered(s) if n in EFFECTS]))


def _ordered(names) -> list[str]:
    """A set's names in the library's order, the start first (the order its parameters are fitted in)."""
    order = list(EFFECTS)
    return sorted(names, key=lambda n: (n not in START_NAMES, order.index(n) if n in order else -1))


def _size(fit_or_set) -> int:
    names = fit_or_set.effects if isinstance(fit_or_set, EffectFit) else tuple(fit_or_set)
    return len(named(tuple(names)))


def _own_parameters(names) -> int:
    return sum(len(EFFECTS[n].params) for n in named(tuple(names)))


def proper_subsets(names: frozenset[str], start_matched: bool = False) -> list[frozenset[str]]:
    """A fitted set's proper subsets as fitted (the empty set, the reference, included)."""
    out = set()
    members = sorted(named(tuple(names)))
    for size in range(len(members) + 1):
        for combination in itertools.combinations(members, size):
            subset = canonical(combination, start_matched)
            if subset != names:
                out.add(subset)
    return sorted(out, key=len)


def _starts_for(names: frozenset[str], fits: dict, starts: dict, matched: bool) -> tuple[dict, dict[str, str]]:
    """Where a set's fit starts: beside the comparison's lag and bias (``starts``), each effect's values from the best
    fitted subset holding it (the lowest in-sample residual), the start's from the start fitted alone; and, for an
    effect with other starts taken from a subset, what that subset's fit found of its other minima (the
    ``inherited`` of :func:`~drogue.diagnose.selection.evaluate`)."""
    out = dict(starts)
    inherited: dict[str, str] = {}
    subsets = [fits[s] for s in proper_subsets(names, matched) if s in fits and s]
    for name in names:
        holding = [f for f in subsets if name in f.effects or (name in START_NAMES and START_NAMES & set(f.effects))]
        if holding:
            best = min(holding, key=lambda f: f.rss)
            k = 0
            for effect in best.effects:
                size = len(effect_named(effect).params)
                if effect == name or (name in START_NAMES and effect in START_NAMES):
                    out[name] = np.asarray(best.x[k : k + size])
                k += size
            if effect_named(name).other_starts:
                found = {p: why for p, why in best.unidentified.items() if p in effect_named(name).params and why.startswith("the record fits")}
                inherited |= found or {name: ""}
    return out, inherited


def _hopeless(names: frozenset[str], fits: dict, floor: float, matched: bool) -> bool:
    """Whether no fit of the set can win: a subset of it already fits, or predicts, within the noise floor, which the
    set would have to take away (removed in quadrature from less than the floor is less than the floor)."""
    for subset in proper_subsets(names, matched):
        fit = fits.get(subset)
        if fit is not None and subset and (fit.heldout_total_deg < floor or total_rms_deg(fit.rms_after_deg) < floor):
            return True
    return False


def search_sets(
    tried: list[Effect],
    context: GapContext,
    usable,
    folds,
    starts: dict,
    run,
    noise_deg: float,
    reference: EffectFit,
    select: bool = True,
    fitted: tuple[EffectFit, ...] = (),
) -> SetSearch:
    """Fit every candidate set (:func:`candidate_sets`) level by level, each from its subsets' fits, and rank them
    (see the module's docstring). ``run`` fits a list of :func:`~drogue.diagnose.selection.evaluate` argument tuples
    (in processes); ``reference``: the reference alone on the same folds; ``starts``: the comparison's lag and bias,
    and the start fitted alone; ``fitted``: sets fitted already. ``select`` False (a gap within the noise floor): each candidate alone, nothing
    selected."""
    floor = NOISE_FLOOR_FACTOR * noise_deg
    fits: dict[frozenset[str], EffectFit] = {frozenset(): reference} | {frozenset(f.effects): f for f in fitted}
    matched = context.start_matched
    sets = candidate_sets(tried, matched)
    expected = sum(1 for s in sets if _size(s) <= (MAX_SET_SIZE if select else 1) and s not in fits)
    if hasattr(run, "expect"):  # the progress: every set of the levels searched not fitted yet, less those proved out
        run.expect(expected)
    skipped = 0
    for size in range(1, (MAX_SET_SIZE if select else 1) + 1):
        level = [s for s in sets if _size(s) == size and s not in fits]
        todo = [s for s in level if not _hopeless(s, fits, floor, matched)]
        skipped += len(level) - len(todo)
        if hasattr(run, "expect") and len(todo) < len(level):
            run.expect(expected - skipped)
        calls = [([effect_named(n) for n in _ordered(s)], context, usable, folds, *_starts_for(s, fits, starts, matched)) for s in todo]
        for fit in run(calls):
            fits[frozenset(fit.effects)] = fit
    if not select:
        return SetSearch(reference, fits, [], [], [], skipped)
    resolution = resolution_deg(list(fits.values()))
    admissible = [
        f for key, f in fits.items() if key and all(beats(f, fits[s], noise_deg, resolution) for s in proper_subsets(key, matched) if s in fits)
    ]
    gap = reference.heldout_total_deg
    absorbing: list[EffectFit] = []
    while admissible:
        best = min(admissible, key=lambda f: f.heldout_total_deg)
        tied = [f for f in admissible if f is best or not told_apart(best, f, resolution)]
        tied.sort(key=lambda f: (_size(f), _own_parameters(f.effects), f.heldout_total_deg))
        first = tied[0]
        halves = withheld_halves_deg(first, context, usable, starts) if START_NAMES & set(first.effects) else float("nan")
        if start_absorbs_gap(first, halves, gap):
            absorbing.append(replace(first, halves_deg=halves))
            admissible = [f for f in admissible if f is not first]
            continue
        chain = selected_chain(first, fits, matched)
        return SetSearch(reference, fits, chain, tied[:MAX_ALTERNATIVES], absorbing, skipped, resolution)
    return SetSearch(reference, fits, [], [], absorbing, skipped, resolution)


def selected_chain(chosen: EffectFit, fits: dict[frozenset[str], EffectFit], start_matched: bool = False) -> list[EffectFit]:
    """The chosen set as nested subsets, smallest first: below each, its best fitted subset (on withheld data) with one
    effect fewer; each step named for the effect it adds, its ``before`` figures the step before's (the first's the
    reference's)."""
    chain = [chosen]
    while _size(chain[0]) > 1:
        key = frozenset(chain[0].effects)
        smaller = [fits[s] for s in proper_subsets(key, start_matched) if s in fits and s and _size(s) == _size(key) - 1]
        if not smaller:
            break
        chain.insert(0, min(smaller, key=lambda f: f.heldout_total_deg))
    steps = []
    for fit in chain:
        before = steps[-1] if steps else None
        added = [n for n in named(fit.effects) if before is None or n not in named(before.effects)]
        step = replace(fit, name=added[-1] if added else fit.name)
        if before is not None:
            step = replace(step, rms_before_deg=before.rms_after_deg, heldout_rms_before_deg=before.heldout_rms_after_deg)
        steps.append(step)
    return steps
