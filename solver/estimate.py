"""The final error estimate, at the bake points: what the run report's totals give as
``estimated_error``, a relative RMS of the reflected light over the points it is meant for
(with importance: the points on faces the camera sees), the measure the benchmarks use.

Two parts, added in quadrature:

* noise: the gather's own Monte Carlo error (shadow-ray visibility, light samples),
  measured by gathering a random sample of the points a second time with independent
  random numbers: half the mean squared difference is one gather's variance;
* solution: what the hierarchy still gets wrong, in proportion to the change the last
  refinement round made to the radiosity the bake points see (SOLUTION_PER_CHANGE). An
  extrapolation from the last two rounds' changes (error left = change r / (1 - r)) was
  within 2x of the measured error in 6 of 12 bakes: the ratio r of two rounds jumps, and
  near r = 1 the formula blows up.

What neither part sees (a systematic bias of the reconstruction itself) is not in it; the
benchmarks (tests/benchmarks/run.py) set this estimate against the measured error.
"""
from __future__ import annotations

import numpy as np

NOISE_POINTS = 128  # points gathered twice for the noise part
# measured error left after the last round per unit of its change: 0.6 put 9 of 11 bakes with
# importance within 2x of their in-view error against the Cycles references (Cornell, two rooms,
# white room at thresholds 0.2 ... 0.005, courtyard; 2026-12-18, after points at concave edges
# were solved with the faces they touch, which took the in-view errors to 0.6-1 %, where
# the change no longer shrinks them; 1.8 had fitted the errors before that). docs/benchmarks.md
# checks it on all scenes
SOLUTION_PER_CHANGE = 0.6


def pick(candidates: np.ndarray, rng) -> np.ndarray:
    """Up to NOISE_POINTS of the candidate point ids, at random, sorted."""
    if len(candidates) <= NOISE_POINTS:
        return candidates
    return np.sort(rng.choice(candidates, NOISE_POINTS, replace=False))


def relative_rms(diff: np.ndarray, value: np.ndarray) -> float:
    den = float((value ** 2).sum())
    return float(np.sqrt((diff ** 2).sum() / den)) if den > 0 else 0.0


def solution_part(last_change: float) -> float:
    """The error the hierarchy leaves, from the relative change the last round made."""
    return SOLUTION_PER_CHANGE * float(last_change)


def point_error(twice_a, twice_b, solution: float, points: int) -> dict:
    """twice_a / twice_b (T, 3) the reflected radiance of the re-gathered sample, from the bake
    and from the second gather; solution the solution part; points how many the estimate is for."""
    noise = relative_rms(twice_a - twice_b, twice_a) / np.sqrt(2.0)
    return {"estimated_error": float(np.hypot(noise, solution)), "noise": float(noise),
            "solution": float(solution), "points": int(points), "regathered": int(len(twice_a))}
