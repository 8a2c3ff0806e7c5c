"""Exact unoccluded form factors: differential area -> polygon (Lambert's contour formula).

    F(x, n -> P) = 1/(2 pi) * | sum_k  gamma_k * n . (R_k x R_k+1) / |R_k x R_k+1| |

with R_k the vectors from x to the polygon's vertices and gamma_k the angle
between R_k and R_k+1. The polygon is first clipped to the half-space in front
of x, so the formula holds for polygons that cross the tangent plane, and it is
exact at any distance (no 1/r^2 point approximation, which explodes at contact).
Convex polygons that cross the plane are summed edge by edge without building the
clipped polygon (_clipped_convex); the general clip is kept for the rest.
"""
from __future__ import annotations

import numpy as np

# Vertices closer than this (relative to the polygon's size) to the point are dropped:
# the spherical contour then jumps straight from the previous to the next vertex,
# which is the correct limit for a point on the polygon's boundary.
_DEGENERATE = 1e-12


def clip_to_halfspace(points: np.ndarray, normals: np.ndarray, poly: np.ndarray):
    """Clip polygons (N, K, 3) to {y : (y - x) . n >= 0}.

    Returns (N, 2K, 3) vertices and an (N, 2K) validity mask; invalid slots are
    filled with the previous valid vertex, so they form zero-length edges.
    """
    n_rows, k, _ = poly.shape
    d = np.einsum("nkc,nc->nk", poly - points[:, None, :], normals)
    nxt = np.roll(np.arange(k), -1)
    a, b = poly, poly[:, nxt]
    da, db = d, d[:, nxt]
    keep_a = da >= 0
    cross = (da >= 0) != (db >= 0)
    t = np.where(cross, da / np.where(cross, da - db, 1.0), 0.0)
    inter = a + t[..., None] * (b - a)
    out = np.empty((n_rows, 2 * k, 3))
    out[:, 0::2] = a
    out[:, 1::2] = inter
    valid = np.empty((n_rows, 2 * k), dtype=bool)
    valid[:, 0::2] = keep_a
    valid[:, 1::2] = cross
    return out, valid


def _forward_fill(verts, valid):
    m = verts.shape[1]
    idx = np.where(valid, np.arange(m), -1)
    filled = np.maximum.accumulate(idx, axis=1)
    last = filled[:, -1:]
    filled = np.where(filled < 0, last, filled)
    any_valid = last[:, 0] >= 0
    filled = np.where(filled < 0, 0, filled)
    return np.take_along_axis(verts, filled[..., None], axis=1), any_valid


def _contour(x: np.ndarray, y: np.ndarray, z: np.ndarray, n: tuple) -> np.ndarray:
    """Lambert's sum for vertex vectors given per coordinate, (K, N) each, seen from points
    with normals n = (nx, ny, nz), (N,) each. One (N,) pass per edge: reductions over the tiny
    vertex axis and strided xyz triples cost numpy more than the arithmetic (this runs ~10^8
    times a bake)."""
    k_count = x.shape[0]
    total = np.zeros(x.shape[1])
    for k in range(k_count):
        m = (k + 1) % k_count
        total += _edge_term(x[k], y[k], z[k], x[m], y[m], z[m], *n)
    return np.minimum(np.abs(total) / (2 * np.pi), 1.0)


def _edge_term(ax, ay, az, bx, by, bz, nx, ny, nz):
    """gamma n . (a x b) / |a x b| for the contour edge a -> b."""
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    clen = np.sqrt(cx * cx + cy * cy + cz * cz)
    gamma = np.arctan2(clen, ax * bx + ay * by + az * bz)
    # a zero cross product has a zero projection too: the term is 0, not 0/0
    return gamma * (cx * nx + cy * ny + cz * nz) / np.maximum(clen, 1e-300)


def _clipped_convex(x, y, z, height, n):
    """Lambert's sum over the part in front of the point of convex polygons given as (K, N)
    vertex vectors with their heights over the tangent plane, edge by edge: an edge keeps its
    part in front, and the segment from where the contour leaves the half-space to where it
    comes back closes it. Returns (sums (N,), ok (N,), the crossings' least distance to the
    point (N,)): rows with more than one exit are not convex, and are left to the general path.
    n: the points' normals as in _contour."""
    k_count, rows = x.shape
    inside = height >= 0
    total = np.zeros(rows)
    exit_p = np.zeros((3, rows))
    entry_p = np.zeros((3, rows))
    exits = np.zeros(rows, dtype=np.int8)
    closest = np.full(rows, np.inf)  # of the crossings, to the point
    for k in range(k_count):
        m = (k + 1) % k_count
        ia, ib = inside[k], inside[m]
        cross = ia != ib
        t = np.where(cross, height[k] / np.where(cross, height[k] - height[m], 1.0), 0.0)
        a = (x[k], y[k], z[k])
        b = (x[m], y[m], z[m])
        mid = tuple(a[c] + t * (b[c] - a[c]) for c in range(3))
        start = tuple(np.where(ia, a[c], mid[c]) for c in range(3))
        end = tuple(np.where(ib, b[c], mid[c]) for c in range(3))
        total += np.where(ia | ib, _edge_term(*start, *end, *n), 0.0)
        leave, enter = ia & ~ib, ~ia & ib
        for c in range(3):
            exit_p[c] = np.where(leave, mid[c], exit_p[c])
            entry_p[c] = np.where(enter, mid[c], entry_p[c])
        exits += leave
        closest = np.where(cross, np.minimum(closest, np.sqrt(mid[0] ** 2 + mid[1] ** 2 + mid[2] ** 2)), closest)
    total += np.where(exits == 1, _edge_term(*exit_p, *entry_p, *n), 0.0)
    return np.minimum(np.abs(total) / (2 * np.pi), 1.0), exits <= 1, closest


def _per_coordinate(poly: np.ndarray, points: np.ndarray):
    """(K, N) C-ordered arrays x, y, z of the vectors from the points (N, 3) to the vertices
    (N, K, 3) (left to itself, numpy would lay the result out like the transposed input)."""
    n, k, _ = poly.shape
    out = np.empty((3, k, n))
    for c in range(3):
        np.subtract(poly[:, :, c].T, points[:, c], out=out[c])
    return out[0], out[1], out[2]


def _per_component(v: np.ndarray) -> tuple:
    """(N, 3) -> three contiguous (N,) arrays."""
    return tuple(np.ascontiguousarray(v[:, c]) for c in range(3))


def point_polygon(points: np.ndarray, normals: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) unoccluded form factor from the point x (with unit normal n) to the polygon.

    points, normals: (N, 3); poly: (N, K, 3) vertices in order (either winding).
    Only the part of the polygon in front of x counts.
    """
    x, y, z = _per_coordinate(poly, points)
    n = _per_component(normals)
    height = x * n[0] + y * n[1] + z * n[2]
    size = np.maximum(np.maximum(np.abs(x).max(axis=0), np.abs(y).max(axis=0)), np.abs(z).max(axis=0))
    # polygons well in front of the point need no clipping (the common case, and the fast one)
    clear = height.min(axis=0) > 1e-9 * np.maximum(size, 1e-300)
    out = np.zeros(len(points))
    if clear.all():
        return _contour(x, y, z, n)
    if clear.any():
        ci = np.flatnonzero(clear)  # integer indices: a boolean mask over (N, K, 3) is ~30x slower
        out[ci] = _contour(x[:, ci], y[:, ci], z[:, ci], tuple(c[ci] for c in n))
    rest = np.flatnonzero(~clear & (height.max(axis=0) > 0))
    if len(rest):
        xr, yr, zr, hr = x[:, rest], y[:, rest], z[:, rest], height[:, rest]
        # a vertex at the point itself (contact) is dropped by the general path, whose contour
        # then jumps from its neighbour to its neighbour; so are crossings at the point
        # (the polygon's span, from the point-relative vertices already laid out per coordinate)
        dx, dy, dz = (c - c.mean(axis=0) for c in (xr, yr, zr))
        span = np.sqrt((dx * dx + dy * dy + dz * dz).max(axis=0))
        tiny = 1e3 * _DEGENERATE * np.maximum(span, 1e-300)
        f, ok, closest = _clipped_convex(xr, yr, zr, hr, tuple(c[rest] for c in n))
        near = (np.sqrt(xr * xr + yr * yr + zr * zr) <= tiny).any(axis=0) | (closest <= tiny)
        out[rest] = f
        slow = rest[near | ~ok]
        if len(slow):
            out[slow] = _clipped(points[slow], normals[slow], poly[slow])
    return out


def _clipped(points, normals, poly):
    """The general clip, for any polygon: vertices at the point are dropped (see _DEGENERATE)."""
    clipped, valid = clip_to_halfspace(points, normals, poly)
    r = clipped - points[:, None, :]
    size = np.linalg.norm(poly - poly.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    rlen = np.linalg.norm(r, axis=2)
    valid &= rlen > _DEGENERATE * np.maximum(size, 1e-300)[:, None]
    verts, any_valid = _forward_fill(clipped, valid)
    return np.where(any_valid, _contour(*_per_coordinate(verts, points), _per_component(normals)), 0.0)


def regular_polygon(centre, axis_u, axis_v, radius_u, radius_v, sides=48):
    """(sides, 3) polygon with the same area as the ellipse it stands for."""
    ang = (np.arange(sides) + 0.5) * 2 * np.pi / sides
    # area of a regular n-gon inscribed in the unit circle is n/2 sin(2 pi / n)
    grow = np.sqrt(np.pi / (sides / 2 * np.sin(2 * np.pi / sides)))
    return (centre + grow * (np.cos(ang)[:, None] * radius_u * axis_u + np.sin(ang)[:, None] * radius_v * axis_v))
