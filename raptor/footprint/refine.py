"""A local refinement after NSGA-II: per sweep direction, a batched (1+λ) search around the
selected plan's design.

Why: on a large bed the default budget (B4: 16 × 8) leaves NSGA-II with a front whose every
member shares one sweep direction, and the continuous variables (overlap, side and end reach,
scans, the mount) barely tuned. Evaluated by hand on B4 (2026-12-18), the selected design with
its sweep switched from atan(2) to 0 and ~350 perturbations of the rest reached 99.63 % in
5293 s, against the selected 98.86 % in 6205 s. So the refinement starts, for each seed
direction, from the selected design with that direction, and keeps moving to the member the
selection rule would pick among what that direction has seen.

The result is appended to the optimiser's members and reduced to the non-dominated ones again,
so that the front stays a front and the selection works on it as before. Deterministic for a
given ``rng``. ``evals`` = 0 is the identity.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: design indices of the sweep direction (seed, offset): set per direction, never perturbed
SWEEP_SEED, SWEEP_OFFSET = 4, 5
#: the perturbation's scale, as a share of each variable's range
SIGMA = 0.15


def refine(X: np.ndarray, F: np.ndarray, evaluate: Callable[[np.ndarray], np.ndarray],
           pick: Callable[[np.ndarray], int], lo: np.ndarray, hi: np.ndarray, n_seeds: int,
           evals: int, batch: int, rng: np.random.Generator,
           search: list[int]) -> tuple[np.ndarray, np.ndarray, int]:
    """``(X, F, evaluations)``: the members plus what the search found, non-dominated in
    ``search``. ``evaluate`` maps rows of designs to rows of all objectives; ``pick`` is the
    selection rule on rows of objectives."""
    if evals <= 0 or n_seeds <= 0:
        return X, F, 0
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    start = X[pick(F)]
    free = [k for k in range(len(lo)) if k not in (SWEEP_SEED, SWEEP_OFFSET) and hi[k] > lo[k]]
    per_seed = max(batch, evals // n_seeds)
    spent = 0
    xs, fs = [X], [F]
    for k in range(n_seeds):
        cur = start.copy()
        cur[SWEEP_SEED], cur[SWEEP_OFFSET] = k + 0.5, 0.0
        seen_x = cur[None, :]
        seen_f = evaluate(seen_x)
        used = 1
        while used < per_seed:
            n = min(batch, per_seed - used)
            trial = np.repeat(cur[None, :], n, axis=0)
            for row in trial:
                for j in rng.choice(free, size=int(rng.integers(1, 4)), replace=False):
                    row[j] = np.clip(row[j] + rng.normal(0.0, SIGMA) * (hi[j] - lo[j]),
                                     lo[j], hi[j])
            seen_x = np.vstack([seen_x, trial])
            seen_f = np.vstack([seen_f, evaluate(trial)])
            used += n
            cur = seen_x[pick(seen_f)]
        spent += used
        xs.append(seen_x)
        fs.append(seen_f)
    X, F = np.vstack(xs), np.vstack(fs)
    keep = NonDominatedSorting().do(F[:, search], only_non_dominated_front=True)
    return X[keep], F[keep], spent
