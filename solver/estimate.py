"""The final error estimate, at the bake points: what the run report's totals give as
``estimated_error``, a relative RMS of the reflected light over the points it is meant for
(with importance: the points on faces the camera sees), the measure the benchmarks use.

Two parts, added in quadrature:

* noise: the gather's own Monte Carlo error (shadow-ray visibility, light samples),
  measured by gathering a random sample of the points a second time with independent
  random numbers: half the mean squared difference is one gather's variance;
* solution: what the hierarchy still gets wrong, from the change each refinement round made
  at the points (carried there by the transport: the gather re-does the first bounce from the
  solved radiosity, so the points see the solution's error through one bounce): if rounds
  shrink the error by a factor r, what is left after the last round is its change times
  r / (1 - r), r taken from the last two rounds.

What neither part sees (a systematic bias of the reconstruction itself) is not in it; the
benchmarks (tests/benchmarks/run.py) set this estimate against the measured error.
"""
from __future__ import annotations

import numpy as np

NOISE_POINTS = 128  # points gathered twice for the noise part
MAX_RATIO = 0.9  # largest shrink factor per round the solution part assumes


def pick(candidates: np.ndarray, rng) -> np.ndarray:
    """Up to NOISE_POINTS of the candidate point ids, at random, sorted."""
    if len(candidates) <= NOISE_POINTS:
        return candidates
    return np.sort(rng.choice(candidates, NOISE_POINTS, replace=False))


def relative_rms(diff: np.ndarray, value: np.ndarray) -> float:
    den = float((value ** 2).sum())
    return float(np.sqrt((diff ** 2).sum() / den)) if den > 0 else 0.0


def remaining_error(changes: list) -> float:
    """The solution part from the per-round changes at the points: if rounds shrink the error
    by a factor r each, the error left after the last is its change times r / (1 - r), with r
    the ratio of the last two changes (capped: a round that changed more than the one before
    counts as r = MAX_RATIO)."""
    if not changes:
        return 0.0
    if len(changes) == 1:
        return float(changes[-1])
    r = min(changes[-1] / changes[-2], MAX_RATIO) if changes[-2] > 0 else MAX_RATIO
    return float(changes[-1] * r / (1.0 - r))


def point_error(twice_a, twice_b, solution: float, points: int) -> dict:
    """twice_a / twice_b (T, 3) the reflected radiance of the re-gathered sample, from the bake
    and from the second gather; solution the solution part; points how many the estimate is for."""
    noise = relative_rms(twice_a - twice_b, twice_a) / np.sqrt(2.0)
    return {"estimated_error": float(np.hypot(noise, solution)), "noise": float(noise),
            "solution": float(solution), "points": int(points), "regathered": int(len(twice_a))}
