"""Element links across a thin gap and through a slit, against integrals of the kernel.

A lamp 1 cm under a ceiling: the lamp's back and the ceiling over it exchange ~90 % of their
light, and what leaves the gap passes through a 1 cm slit. The room's level in a stiff scene
follows both (tests/benchmarks/stiff_level.py)."""
import numpy as np
import pytest

from solver.hierarchy import Hierarchy
from solver.linking import _evaluate_elements
from solver.visibility import RayCaster

Z_CEILING, GAP = 2.5, 0.01
LAMP = np.array([[1.4, 1.4], [1.6, 1.4], [1.6, 1.6], [1.4, 1.6]])


def quad(corners, z):
    a, b, c, d = (np.array([x, y, z]) for x, y in corners)
    return [np.stack([a, b, c]), np.stack([a, c, d])]


def links(tris, i, j, seed=0):
    tris = np.asarray(tris, float)
    h = Hierarchy(tris)
    caster = RayCaster(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
    z = np.zeros(len(i), dtype=np.int8)
    return h, _evaluate_elements(h, np.asarray(i), np.asarray(j), z, z, caster, np.random.default_rng(seed))


def opposed_squares(side, gap):
    """Form factor between directly opposed squares (Hottel's closed form for rectangles)."""
    x = side / gap
    return 2 / (np.pi * x * x) * (np.log((1 + x * x) / np.sqrt(1 + 2 * x * x))
                                  + 2 * x * np.sqrt(1 + x * x) * np.arctan(x / np.sqrt(1 + x * x)) - 2 * x * np.arctan(x))


@pytest.mark.parametrize("side", [0.2, 0.5, 1.3])
def test_thin_gap_exchange_matches_the_parallel_squares(side):
    """A lamp's back and the ceiling over it (two triangles each, 1 cm apart; 20-130 gaps wide):
    the summed throughput against the closed form. Bar 1e-5: these pairs get the exact double
    contour integral (measured 1e-10, 3e-11, 3e-8). The 16 points over triangles 28 gaps wide
    were 4.7 % off (the white room baked 2 % dark); the capped dense rule after them was +0.53 %
    at 20 gaps, and 16 points again from 64 gaps: +3.1 % at 50 gaps (the two rooms' 0.5 m lamps,
    which baked 1.6 % dark at a loose threshold), +1.4 % at 130."""
    lamp = np.array([[0, 0], [side, 0], [side, side], [0, side]]) + 1.4
    lamp_up = quad(lamp, Z_CEILING - GAP)  # normal +z: the lamp's back faces the ceiling
    ceiling_down = quad(lamp[::-1], Z_CEILING)  # normal -z
    h, ln = links(lamp_up + ceiling_down, [0, 0, 1, 1], [2, 3, 2, 3])
    exact = side * side * opposed_squares(side, GAP)
    assert abs(ln.G.sum() / exact - 1) < 1e-5, (ln.G.sum(), exact)


def test_slit_transfer_is_weighted_by_the_kernel():
    """A 2 x 10 cm ceiling patch 5 cm inside the lamp's rim and a wall 1.4 m away: the mean G of
    2000 independent links against the integral of V cos cos / (pi r^2) over 400k random
    point pairs (its own seed). The rays that pass the slit leave at grazing angles, where the
    kernel is small, so the plain share of passing rays made G 1.78x too large. Bar 10 %:
    measured -1.2 % (seeds 1-4 pass too; the ratio estimate of 4 rays per link is biased a
    little, and the reference's noise is ~1 %)."""
    x1 = 1.6 - 0.05
    patch = [np.array([[x1 - 0.02, 1.45, Z_CEILING], [x1, 1.55, Z_CEILING], [x1, 1.45, Z_CEILING]])]  # normal -z
    wall = [np.array([[3.0, 1.0, 2.0], [3.0, 2.0, 2.5], [3.0, 2.0, 2.0]]),  # normal -x
            np.array([[3.0, 1.0, 2.0], [3.0, 1.0, 2.5], [3.0, 2.0, 2.5]])]
    lamp_down = quad(LAMP[::-1], Z_CEILING - GAP)
    tris = patch + wall + lamp_down
    m = 2000
    h, ln = links(tris, np.zeros(m, int), np.ones(m, int))
    g = ln.G.sum() / m

    rng = np.random.default_rng(12345)
    k = 400_000
    w = rng.random((k, 2))
    fold = w.sum(1) > 1
    w[fold] = 1 - w[fold]
    t0, t1 = np.asarray(tris[0]), np.asarray(tris[1])
    p = t0[0] + w[:, :1] * (t0[1] - t0[0]) + w[:, 1:] * (t0[2] - t0[0])
    v = rng.random((k, 2))
    fold = v.sum(1) > 1
    v[fold] = 1 - v[fold]
    q = t1[0] + v[:, :1] * (t1[1] - t1[0]) + v[:, 1:] * (t1[2] - t1[0])
    d = q - p
    r2 = (d * d).sum(1)
    kern = np.maximum(-d[:, 2], 0) * np.maximum(d[:, 0], 0) / (np.pi * r2 * r2)
    caster = RayCaster(np.asarray(tris).reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
    vis = caster.visible(p, q, np.tile([0, 0, -1.0], (k, 1)), np.tile([-1.0, 0, 0], (k, 1)))
    exact = h.area[0] * h.area[1] * (kern * vis).mean()
    assert abs(g / exact - 1) < 0.10, (g, exact)
