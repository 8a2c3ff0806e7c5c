"""Closing the transport: scale it so each leaf patch's form factors sum to what escapes it not.

Quadrature, visibility sampling and the cluster formula leave row sums a little off; at
rho = 0.999 an excess of 1e-3 would double B. A symmetric scaling (S -> D S D) closes every
row and keeps the operator symmetric (the solve stays SPD and exactly adjoint); because its
columns then close too, it conserves energy: a closed box holds emitted / (1 - rho) exactly.

Scaling a whole row also scales the links that are right, though, and moves light where the
wrong ones should have sent it: a ceiling element over a lamp 5 cm under it sees the lamp
through quadrature and the room through the gap by a few shadow rays; scaled whole, its lamp
share grew or shrank with its gap share's error, and the room came out 0.84 % bright. So the
closure first rescales only what the links are unsure of (Links.unsure: S - U + D_u U D_u),
each end by at most UNSURE_LIMIT (a link then stays within its own error bound; a larger
limit took that room to +0.07 % but made a refinement round of a stiff box jump 0.3 %), then
closes what is left with the whole-row scaling (+0.56 % there).
"""
from __future__ import annotations

import numpy as np

from .solve import Transport

CLOSURE_LIMIT = 1.25  # most one side of a link is scaled by
UNSURE_LIMIT = 2 ** 0.5  # most one side of a link's unsure part is scaled by: both, 2x (G within G +- unsure)
ROW_SHARE = 1e-4  # of B that the rows' remaining error may cost: B's error is ~ row error / (1 - rho)
MIN_TOLERANCE = 1e-7  # on every free row's ratio to its goal (rho = 0.999)
CLOSURE_MATVECS = 60  # per balance: products with the transport, the cost of a closure
MAX_FORCING = 0.5  # a Newton step's linear solve stops at this share of its residual, or less
STEP_RANGE = (0.5, 2.0)  # a Newton step changes a scaling by at most these factors


def tolerance(max_reflectance: float, row_share: float = ROW_SHARE) -> float:
    """How closely the rows must close for B to move by at most ~row_share: a row error d
    moves B by ~ rho d / (1 - rho)."""
    return max(MIN_TOLERANCE, row_share * (1.0 - max_reflectance))


def close(t: Transport, escape: np.ndarray, start: np.ndarray | None = None, max_reflectance: float = 0.999,
          row_share: float = ROW_SHARE):
    """(unsure_scale, scale), each (n,) and set on t: the closure of the transport, so that each
    leaf patch's form factors sum to 1 - (its escaping fraction), to tolerance(max_reflectance, row_share).
    Rounds start from the round before's scalings (start: (n, 2), a new leaf takes its
    parent's), which are close."""
    tol = tolerance(max_reflectance, row_share)
    target = np.clip(1.0 - escape, 0.0, 1.0)
    u = np.ones(t.n) if start is None else start[:, 0].copy()
    d = np.ones(t.n) if start is None else start[:, 1].copy()
    t.unsure_scale = t.scale = None
    sure = t.push(t.gather(np.ones(t.n), t.sure))
    want = target - sure  # what the unsure part of each row should sum to
    t.unsure_scale = balance(u, lambda x: t.push(t.gather(x, t.unsure)), t.area_leaf, want, UNSURE_LIMIT, tol)
    t.scale = balance(d, t.push_apply, t.area_leaf, target, CLOSURE_LIMIT, tol)
    return t.unsure_scale, t.scale


def balance(x: np.ndarray, apply_a, area: np.ndarray, goal: np.ndarray, limit: float, tol: float) -> np.ndarray:
    """x in [0, limit] with x * (A x) = goal (to tol) on every row that can reach it: symmetric
    matrix balancing for a nonnegative A whose area-weighted form (area * A) is symmetric.

    Newton's method (Knight & Ruiz 2013): a relative step x -> x (1 + z) solves
    (diag(r) + D A D) z = goal - r with r = x * (A x), an SPD system in the area inner product,
    by a few Jacobi-preconditioned CG steps. Its first CG step goes the way of the symmetric
    Sinkhorn step, which alone took 60 products to reach 1e-4 on an interior; Newton reaches 1e-7 in
    about 35. Rows with nothing to scale keep their x; rows held at the limit that still want
    more are left out (their x stays), and rows whose goal is 0 get x = 0.
    """
    goal = np.maximum(goal, 0.0)
    # a row the round before gave nothing to (x = 0) but that now has a goal starts afresh: the
    # steps are multiplicative, so from 0 it would stay 0. (Leaves under a lamp's back whose
    # sure part alone once exceeded their goal kept their unsure part, the slit, at 0 in every
    # later round, and the whole-row scaling gave its light to the ceiling: the stiff room +2 %.)
    x = np.where(goal > 0, np.where(x > 0, x, 1.0), 0.0)
    used = 0
    while True:
        r = x * apply_a(x)
        used += 1
        ratio = np.where(r > 1e-12, goal / np.maximum(r, 1e-300), 1.0)
        free = (r > 1e-12) & (goal > 0) & ~((x >= limit) & (ratio > 1))
        err = np.abs(ratio - 1)[free].max(initial=0.0)
        if err < tol or used >= CLOSURE_MATVECS:
            return x
        # the linear solve to sqrt(err) of its residual (Eisenstat-Walker): loose while far,
        # superlinear near the end
        z, used = _newton_step(x, r, free, apply_a, area, goal, CLOSURE_MATVECS - used, used,
                               min(MAX_FORCING, err ** 0.5))
        x = np.clip(x * np.clip(1.0 + z, *STEP_RANGE), 0.0, limit)


def _newton_step(x, r, free, apply_a, area, goal, budget, used, forcing):
    """The Newton system's solution z (zero off the free rows) to `forcing`, within
    `budget` products; returns (z, products used so far)."""
    def m(z):
        return np.where(free, area * (r * z + x * apply_a(x * z)), 0.0)

    diag = np.maximum(area * r, 1e-300)
    res = np.where(free, area * (goal - r), 0.0)
    z = np.zeros_like(x)
    pz = res / diag
    p = pz.copy()
    rz = res @ pz
    stop = forcing * np.sqrt(max(rz, 0.0))
    for _ in range(budget):
        q = m(p)
        used += 1
        pq = p @ q
        if not pq > 0:
            break
        alpha = rz / pq
        z += alpha * p
        res -= alpha * q
        pz = res / diag
        rz_new = res @ pz
        if np.sqrt(max(rz_new, 0.0)) < stop:
            break
        p = pz + (rz_new / rz) * p
        rz = rz_new
    return z, used
