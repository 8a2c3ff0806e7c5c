"""The final error estimate, at the bake points: what the run report's totals give as
``estimated_error``, a relative RMS of the reflected light over the points it is meant for
(with importance: the points a camera sees, on face sides it sees), the measure the benchmarks
use.

Two parts, added in quadrature:

* noise: the gather's own Monte Carlo error (shadow-ray visibility, light samples),
  measured by gathering a random sample of the points a second time with independent
  random numbers: half the mean squared difference is one gather's variance. Where the
  bake writes the mean of the corners at one position (a vertex colour in Blender's POINT
  domain, as Cycles writes it), the noise is that of the means: each corner gathers with
  random numbers of its own, so four corners halve it;
* solution: what the hierarchy still gets wrong, in proportion to the change the last
  refinement round made to the light the bake points receive (SOLUTION_PER_CHANGE): the
  relative RMS at those points of the transport of the radiosity's change. The change is
  signed, as the final gather sees it: a split that moves a parent's light among its children
  changes the patches a lot (the sum of |change| over the patches the points see, used until
  2026-12-24, was 2-4x the points' change in the courtyard and grew from round to round while
  the error did not) but the points' receiving kernels average it out. An extrapolation from
  the last two rounds' changes (error left = change r / (1 - r)) was within 2x of the
  measured error in 6 of 12 bakes: the ratio r of two rounds jumps, and near r = 1 the
  formula blows up.

What neither part sees (a systematic bias of the reconstruction itself) is not in it; the
benchmarks (tests/benchmarks/run.py) set this estimate against the measured error.
"""
from __future__ import annotations

import numpy as np

NOISE_POINTS = 128  # points gathered twice for the noise part
# measured error left after the last round per unit of its change at the points. Fitted on 44
# bakes that stopped by the old rule (Cornell box, courtyard, two rooms, white room; thresholds
# 0.04 ... 0.004; importance on and off; seeds 0 and 1): 1.5, 2 and 3 put 30, 35 and 26 of them
# within 2x of the measured error. Bakes stopping by this rule (tests/benchmarks/estimate_check.py,
# 48 bakes): 20 of 24 with importance, 14 of 24 without (docs/benchmarks.md, "The estimate at the
# bake points", 2026-12-24). Not seen: the error's floor at tight thresholds (Cornell box 0.7 %)
SOLUTION_PER_CHANGE = 2.0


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


def work_to_threshold(estimates, works, threshold: float) -> float:
    """How many times the work of the last round the estimate needs to reach the threshold if it
    keeps falling as it did over these rounds: a power law, estimate ~ work^-slope, from the
    larger of the rounds before the last (as the stall rule: one noisy round, 1.2 %, 2.7 %,
    0.98 % in a small room, must not read as a slow fall). 1 when it is there already, inf when
    it did not fall."""
    last, w_last = float(estimates[-1]), float(works[-1])
    if last <= threshold:
        return 1.0
    k = int(np.argmax(estimates[:-1]))
    fell, grew = np.log(estimates[k] / last), np.log(w_last / max(works[k], 1.0))
    if fell <= 0:
        return float("inf")
    if grew <= 0:
        return 1.0
    return float(np.exp(np.log(last / threshold) * grew / fell))


def point_error(twice_a, twice_b, solution: float, points: int, share=None, written_energy=None) -> dict:
    """twice_a / twice_b (T, 3) the reflected radiance of the re-gathered sample, from the bake
    and from the second gather; solution the solution part; points how many the estimate is for
    (the sample is drawn uniformly from them). With corners averaged: share (T,) each sampled
    point's weight in the mean written at its position, and written_energy the sum of the squared
    written values (RGB) at the positions of all `points`."""
    d2 = ((twice_a - twice_b) ** 2).sum(axis=1) / 2.0  # one gather's variance per point
    noise_points = relative_rms(twice_a - twice_b, twice_a) / np.sqrt(2.0)
    noise = noise_points
    if share is not None and len(twice_a):
        noise = float(np.sqrt(points / len(twice_a) * (share ** 2 * d2).sum() / written_energy)) \
            if written_energy > 0 else 0.0
    return {"estimated_error": float(np.hypot(noise, solution)), "noise": float(noise),
            "noise_points": float(noise_points), "solution": float(solution), "points": int(points),
            "regathered": int(len(twice_a))}
