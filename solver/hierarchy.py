"""Element quadtrees over the input triangles (Hanrahan 91), as structure-of-arrays.

Every element is a triangle; subdividing one at its edge midpoints gives four
similar children (0..2 at the corners, 3 in the middle, stored contiguously),
so aspect ratios never get worse. Each element has two sides (front = along
its normal, back); a *patch* is one side of one element, numbered 2*e + side.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

# Barycentric centroids of the four children: an equal-weight 4-point rule,
# exact for linear integrands, reused as receiver quadrature.
QUAD_BARY = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3], [1 / 3, 1 / 3, 1 / 3]])


def triangle_frames(tri: np.ndarray):
    """(N,3,3) triangles -> areas (N,), unit normals (N,3), centroids (N,3)."""
    c = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(c, axis=1)
    normal = c / np.maximum(length, 1e-300)[:, None]
    return 0.5 * length, normal, tri.mean(axis=1)


def barycentric(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N,3) barycentric coordinates of points p (N,3) projected into triangles t (N,3,3)."""
    e0, e1 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    d = p - t[:, 0]
    g00, g01, g11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    d0, d1 = (d * e0).sum(1), (d * e1).sum(1)
    det = np.maximum(g00 * g11 - g01 * g01, 1e-300)
    b1 = (g11 * d0 - g01 * d1) / det
    b2 = (g00 * d1 - g01 * d0) / det
    return np.stack([1 - b1 - b2, b1, b2], 1)


def children_of(tri: np.ndarray) -> np.ndarray:
    """(N,3,3) -> (N,4,3,3) midpoint subdivision."""
    v0, v1, v2 = tri[:, 0], tri[:, 1], tri[:, 2]
    m01, m12, m20 = (v0 + v1) / 2, (v1 + v2) / 2, (v2 + v0) / 2
    return np.stack([
        np.stack([v0, m01, m20], 1),
        np.stack([m01, v1, m12], 1),
        np.stack([m20, m12, v2], 1),
        np.stack([m12, m20, m01], 1),
    ], 1)


def sample_triangles(tri: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """(N,3,3) -> (N, count, 3) uniform points, stratified over `count` strata when count is 4**k."""
    u = rng.random((len(tri), count, 2))
    u0, u1 = u[..., 0], u[..., 1]
    past = u0 + u1 > 1  # fold onto the triangle: 1 - u past the diagonal
    a, b = np.where(past, 1.0 - u0, u0), np.where(past, 1.0 - u1, u1)
    if count == 1:  # barycentric weights: a third of the time of the broadcast below
        w = np.empty((len(tri), 3))
        w[:, 1], w[:, 2] = a[:, 0], b[:, 0]
        w[:, 0] = 1.0 - a[:, 0] - b[:, 0]
        return np.einsum("nk,nkc->nc", w, tri)[:, None]
    sub = _strata(count)
    if sub is not None:  # the sample of stratum s goes into the s-th sub-triangle
        o, e1, e2 = sub[:, 0], sub[:, 1] - sub[:, 0], sub[:, 2] - sub[:, 0]
        a, b = o[:, 0] + a * e1[:, 0] + b * e2[:, 0], o[:, 1] + a * e1[:, 1] + b * e2[:, 1]
    v0 = tri[:, None, 0]
    return v0 + a[..., None] * (tri[:, None, 1] - v0) + b[..., None] * (tri[:, None, 2] - v0)


@lru_cache(maxsize=None)
def _strata(count: int):
    """(count, 3, 2) (u, v) corners of a `levels`-deep subdivision of the unit triangle, or None
    when count is not a power of 4 above 1."""
    levels = int(round(np.log(count) / np.log(4))) if count > 1 else 0
    if levels == 0 or 4 ** levels != count:
        return None
    sub = np.eye(3)[None]
    for _ in range(levels):
        sub = children_of_bary(sub)
    return sub[:, :, 1:]


def children_of_bary(sub: np.ndarray) -> np.ndarray:
    """Subdivide barycentric triangles (S,3,3) -> (4S,3,3), keeping stratum order."""
    return children_of(sub).reshape(-1, 3, 3)


class Hierarchy:
    """All elements ever made; leaves are the ones without children."""

    def __init__(self, triangles: np.ndarray):
        n = len(triangles)
        self.tri = np.asarray(triangles, dtype=np.float64)
        self.area, self.normal, self.centroid = triangle_frames(self.tri)
        self.size = self._longest_edge(self.tri)  # (N,) longest edge, metres
        self.parent = np.full(n, -1, dtype=np.int64)
        self.child = np.full(n, -1, dtype=np.int64)  # first of four children, -1 for a leaf
        self.level = np.zeros(n, dtype=np.int16)
        self.root = np.arange(n, dtype=np.int64)  # input triangle each element lies in
        self.n_roots = n

    def __len__(self):
        return len(self.area)

    @staticmethod
    def _longest_edge(t):
        return np.max(np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2), axis=1)

    def subdivide(self, ids: np.ndarray) -> np.ndarray:
        """Give leaves `ids` four children each; returns (len(ids), 4) child ids (existing ones reused)."""
        ids = np.unique(np.asarray(ids, dtype=np.int64))
        new = ids[self.child[ids] < 0]
        first = len(self.area)
        if len(new):
            kids = children_of(self.tri[new]).reshape(-1, 3, 3)
            area, normal, centroid = triangle_frames(kids)
            normal[:] = np.repeat(self.normal[new], 4, axis=0)  # children keep the exact parent plane
            self.tri = np.concatenate([self.tri, kids])
            self.area = np.concatenate([self.area, area])
            self.normal = np.concatenate([self.normal, normal])
            self.centroid = np.concatenate([self.centroid, centroid])
            self.size = np.concatenate([self.size, np.repeat(self.size[new] / 2, 4)])
            self.parent = np.concatenate([self.parent, np.repeat(new, 4)])
            self.child = np.concatenate([self.child, np.full(4 * len(new), -1, dtype=np.int64)])
            self.level = np.concatenate([self.level, np.repeat(self.level[new] + 1, 4).astype(np.int16)])
            self.root = np.concatenate([self.root, np.repeat(self.root[new], 4)])
            self.child[new] = first + 4 * np.arange(len(new))
        return self.child[ids][:, None] + np.arange(4)

    def leaves(self) -> np.ndarray:
        return np.flatnonzero(self.child < 0)

    def locate(self, roots: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Leaf element containing each point given as (input triangle, barycentric (N,3))."""
        node = np.asarray(roots, dtype=np.int64).copy()
        b = np.asarray(bary, dtype=np.float64).copy()
        active = np.flatnonzero(self.child[node] >= 0)
        while len(active):
            bb = b[active]
            corner = np.argmax(bb, axis=1)
            big = bb[np.arange(len(bb)), corner] > 0.5
            which = np.where(big, corner, 3)
            nb = np.where(big[:, None], 2 * bb - np.eye(3)[corner], 1 - 2 * bb)
            # child 3 is (m12, m20, m01): its barycentrics are 1 - 2b in that vertex order
            node[active] = self.child[node[active]] + which
            b[active] = np.clip(nb, 0.0, 1.0)
            active = active[self.child[node[active]] >= 0]
        return node

    def ancestors(self, leaves: np.ndarray):
        """COO pairs (row into `leaves`, ancestor-or-self element id) for push-pull."""
        rows = [np.arange(len(leaves))]
        cols = [leaves]
        node = leaves
        idx = np.arange(len(leaves))
        while True:
            up = self.parent[node]
            keep = up >= 0
            if not keep.any():
                break
            node, idx = up[keep], idx[keep]
            rows.append(idx)
            cols.append(node)
        return np.concatenate(rows), np.concatenate(cols)
