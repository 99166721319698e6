"""A local refinement after NSGA-II: per sweep direction, a batched (1+λ) search around the
selected plan's design, then the rest of the budget on the direction that did best.

Why: on a large bed the default budget (B4: 16 × 8) leaves NSGA-II with a front whose every
member shares one sweep direction, and the continuous variables (overlap, side and end reach,
scans, the mount) barely tuned. Evaluated by hand on B4 (2026-12-18), the selected design with
its sweep switched from atan(2) to 0 and ~350 perturbations of the rest reached 99.63 % in
5293 s, against the selected 98.86 % in 6205 s.

The walk moves to a trial when it lowers ``missed m² + weight × time s``, ``weight`` making the
start's whole mission time worth ``COVERAGE_MARGIN`` of the target: coverage first, time to
break ties — the selection rule's order. (Walking by the selection rule itself drifts to quick
plans: each step may give up its margin of coverage.) What every walk saw is appended to the
optimiser's members and reduced to the distinct non-dominated ones, so that the front stays a
front and the selection works on it as before. Deterministic for a given ``rng``; ``evals`` = 0
is the identity.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: design indices of the sweep direction (seed, offset): set per direction, never perturbed
SWEEP_SEED, SWEEP_OFFSET = 4, 5
#: the perturbation's scale, as a share of each variable's range
SIGMA = 0.15
#: the first round's share of the budget, spread over the directions
FIRST_ROUND = 0.5


@dataclass
class _Walk:
    x: np.ndarray          # where it stands
    score: float
    seen_x: list[np.ndarray]
    seen_f: list[np.ndarray]


def refine(X: np.ndarray, F: np.ndarray, evaluate: Callable[[np.ndarray], np.ndarray],
           pick: Callable[[np.ndarray], int], lo: np.ndarray, hi: np.ndarray, n_seeds: int,
           evals: int, batch: int, rng: np.random.Generator, search: list[int],
           weight_share: float) -> tuple[np.ndarray, np.ndarray, int]:
    """``(X, F, evaluations)``: the members plus what the walks found, distinct and
    non-dominated in ``search``. ``evaluate`` maps rows of designs to rows of all objectives
    ([missed m², path m, time s, energy J]); ``pick`` is the selection rule on rows of
    objectives, whose member the walks start from; ``weight_share`` × the target area is what
    the start's mission time is worth in the walks' score."""
    if evals <= 0 or n_seeds <= 0:
        return X, F, 0
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    i = pick(F)
    start = X[i]
    weight = weight_share / max(float(F[i, 2]), 1e-9)
    free = [k for k in range(len(lo)) if k not in (SWEEP_SEED, SWEEP_OFFSET) and hi[k] > lo[k]]

    def score(f: np.ndarray) -> float:
        return float(f[0] + weight * f[2])

    def walk(w: _Walk, evals: int) -> None:
        """``evals`` evaluations of ``w``, in batches of ``batch`` trials."""
        for k in range(0, evals, batch):
            trial = np.repeat(w.x[None, :], min(batch, evals - k), axis=0)
            for row in trial:
                for j in rng.choice(free, size=int(rng.integers(1, 4)), replace=False):
                    row[j] = np.clip(row[j] + rng.normal(0.0, SIGMA) * (hi[j] - lo[j]),
                                     lo[j], hi[j])
            out = evaluate(trial)
            w.seen_x.append(trial)
            w.seen_f.append(out)
            best = int(np.argmin([score(f) for f in out]))
            if score(out[best]) < w.score:
                w.x, w.score = trial[best], score(out[best])

    starts = np.repeat(start[None, :], n_seeds, axis=0)
    starts[:, SWEEP_SEED], starts[:, SWEEP_OFFSET] = np.arange(n_seeds) + 0.5, 0.0
    walks = [_Walk(x, score(f), [x[None, :]], [f[None, :]])
             for x, f in zip(starts, evaluate(starts), strict=True)]
    first = max(0, int(evals * FIRST_ROUND) - n_seeds) // n_seeds
    for w in walks:
        walk(w, first)
    spent = n_seeds + first * n_seeds
    walk(min(walks, key=lambda w: w.score), max(0, evals - spent))
    spent = max(spent, evals)
    X = np.vstack([X, *(x for w in walks for x in w.seen_x)])
    F = np.vstack([F, *(f for w in walks for f in w.seen_f)])
    _, first_of = np.unique(F[:, search], axis=0, return_index=True)
    X, F = X[np.sort(first_of)], F[np.sort(first_of)]
    keep = NonDominatedSorting().do(F[:, search], only_non_dominated_front=True)
    return X[keep], F[keep], spent
