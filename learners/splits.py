"""The study's split protocol: which variations are unseen (generalisation), which trials are held out (validation).

Per pair and task there are 6 variations, two factors of 2 × 3 levels, each
repeated 4 times (paper, section 3, Generalisation and Validation):

* **Generalisation**: two variations are held out as unseen, the model is
  trained on the other four. Only unseen pairs that differ in *both* factors
  are used: with 2 × 3 levels that is 3 · 2 = 6 combinations.
* **Validation**: within each combination, 4 Monte Carlo samplings each hold
  one trial out of every training variation, so that each training trial is
  held out exactly once (a random permutation of the repetitions per
  variation, under a seed).

So one pair–task gives 6 × 4 = 24 fitted models per learner; each is scored on
its 4 held-out trials (validation) and the 8 trials of its 2 unseen
variations (generalisation).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from learners.errors import DatasetError


@dataclass(frozen=True)
class Combination:
    """One generalisation split: the unseen variation labels and the training ones."""

    index: int
    unseen: tuple[str, ...]
    train: tuple[str, ...]


@dataclass(frozen=True)
class Sampling:
    """One Monte Carlo sampling within a combination: the held-out repetition of each training variation."""

    combination: int
    index: int
    held_out: Mapping[str, int]


def generalisation_combinations(levels: Mapping[str, tuple[object, object]]) -> list[Combination]:
    """All unseen pairs differing in both factors. levels: {variation label: (level of factor 1, level of factor 2)}."""
    labels = sorted(levels)
    combos: list[Combination] = []
    for a, b in itertools.combinations(labels, 2):
        la, lb = levels[a], levels[b]
        if len(la) != 2 or len(lb) != 2:
            raise DatasetError(f"variation levels: expected two factors per variation, got {la!r} and {lb!r}")
        if la[0] != lb[0] and la[1] != lb[1]:
            train = tuple(v for v in labels if v not in (a, b))
            combos.append(Combination(index=len(combos), unseen=(a, b), train=train))
    return combos


def monte_carlo_samplings(
    combination: Combination,
    repetitions: Mapping[str, Sequence[int]],
    n_samplings: int = 4,
    seed: int = 0,
) -> list[Sampling]:
    """Samplings holding one trial out of each training variation, each trial out once.

    repetitions: {variation: the repetition numbers available}. A variation
    with fewer repetitions than n_samplings is an error (the dataset excludes
    such variations before the protocol runs).
    """
    rng = np.random.default_rng([seed, combination.index])
    orders: dict[str, list[int]] = {}
    for v in combination.train:
        reps = sorted(repetitions.get(v, ()))
        if len(reps) < n_samplings:
            raise DatasetError(f"variation {v!r}: {len(reps)} repetitions, the protocol needs {n_samplings}")
        orders[v] = [reps[i] for i in rng.permutation(len(reps))[:n_samplings]]
    return [
        Sampling(combination=combination.index, index=s, held_out={v: orders[v][s] for v in combination.train})
        for s in range(n_samplings)
    ]
