"""Exact unoccluded form factors: differential area -> polygon (Lambert's contour formula).

    F(x, n -> P) = 1/(2 pi) * | sum_k  gamma_k * n . (R_k x R_k+1) / |R_k x R_k+1| |

with R_k the vectors from x to the polygon's vertices and gamma_k the angle
between R_k and R_k+1. The polygon is first clipped to the half-space in front
of x, so the formula holds for polygons that cross the tangent plane, and it is
exact at any distance (no 1/r^2 point approximation, which explodes at contact).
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


def _contour(r: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Lambert's sum for vertex vectors r (N, K, 3) seen from points with normals (N, 3)."""
    rn = np.roll(r, -1, axis=1)
    cx = r[..., 1] * rn[..., 2] - r[..., 2] * rn[..., 1]
    cy = r[..., 2] * rn[..., 0] - r[..., 0] * rn[..., 2]
    cz = r[..., 0] * rn[..., 1] - r[..., 1] * rn[..., 0]
    clen = np.sqrt(cx * cx + cy * cy + cz * cz)
    dot = (r * rn).sum(axis=2)
    gamma = np.arctan2(clen, dot)
    proj = cx * normals[:, None, 0] + cy * normals[:, None, 1] + cz * normals[:, None, 2]
    ok = clen > 1e-300
    term = np.where(ok, gamma * proj / np.where(ok, clen, 1.0), 0.0)
    return np.minimum(np.abs(term.sum(axis=1)) / (2 * np.pi), 1.0)


def point_polygon(points: np.ndarray, normals: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) unoccluded form factor from the point x (with unit normal n) to the polygon.

    points, normals: (N, 3); poly: (N, K, 3) vertices in order (either winding).
    Only the part of the polygon in front of x counts.
    """
    r = poly - points[:, None, :]
    height = np.einsum("nkc,nc->nk", r, normals)
    size = np.abs(r).max(axis=(1, 2))
    # polygons well in front of the point need no clipping (the common case, and the fast one)
    clear = height.min(axis=1) > 1e-9 * np.maximum(size, 1e-300)
    out = np.zeros(len(points))
    if clear.any():
        ci = np.flatnonzero(clear)  # integer indices: a boolean mask over (N, K, 3) is ~30x slower
        out[ci] = _contour(r[ci], normals[ci])
    rest = np.flatnonzero(~clear & (height.max(axis=1) > 0))
    if len(rest):
        out[rest] = _clipped(points[rest], normals[rest], poly[rest])
    return out


def _clipped(points, normals, poly):
    clipped, valid = clip_to_halfspace(points, normals, poly)
    r = clipped - points[:, None, :]
    size = np.linalg.norm(poly - poly.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    rlen = np.linalg.norm(r, axis=2)
    valid &= rlen > _DEGENERATE * np.maximum(size, 1e-300)[:, None]
    verts, any_valid = _forward_fill(clipped, valid)
    return np.where(any_valid, _contour(verts - points[:, None, :], normals), 0.0)


def regular_polygon(centre, axis_u, axis_v, radius_u, radius_v, sides=48):
    """(sides, 3) polygon with the same area as the ellipse it stands for."""
    ang = (np.arange(sides) + 0.5) * 2 * np.pi / sides
    # area of a regular n-gon inscribed in the unit circle is n/2 sin(2 pi / n)
    grow = np.sqrt(np.pi / (sides / 2 * np.sin(2 * np.pi / sides)))
    return (centre + grow * (np.cos(ang)[:, None] * radius_u * axis_u + np.sin(ang)[:, None] * radius_v * axis_v))
