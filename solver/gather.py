"""Final gather: irradiance at the bake points from the solved hierarchy.

A patch-constant solution averaged to vertices is ~16 % off a converged
Cycles bake of the Cornell box; gathering at each point instead uses the exact
point-to-polygon form factor to every source element (clipped to the point's
hemisphere) times a visibility fraction from shadow rays. The traversal starts
at the input triangles and opens an element into its children where it is
close to the point; where a source is partly hidden it keeps splitting it
geometrically (below the leaves, with the leaf's radiosity) so shadow edges
get stratified rays instead of noise.
"""
from __future__ import annotations

import numpy as np

from .formfactor import point_polygon
from .hierarchy import Hierarchy, children_of, sample_triangles

NEAR = 0.5  # open an element whose size exceeds this fraction of its distance
MAX_VIRTUAL_DEPTH = 3  # extra splits of a partly visible leaf (4**3 sub-triangles)
RAYS = 4
SMALL = 2e-3  # sources below this share of a point's unoccluded total get one shadow ray
POINT_BLOCK = 128


def gather_irradiance(points, normals, h: Hierarchy, b_node, caster, rng, reporter=None, on_progress=None):
    """(P, C) irradiance at points (P,3) on the side of normals (P,3) from patch radiosity b_node (2N, C)."""
    n_pts = len(points)
    channels = b_node.shape[1]
    out = np.zeros((n_pts, channels))
    bright = b_node.max(axis=1) > 0
    # roots that emit or reflect anything on either side
    roots = np.flatnonzero(bright[0:2 * h.n_roots:2] | bright[1:2 * h.n_roots:2])
    size = h.size
    for a in range(0, n_pts, POINT_BLOCK):
        idx = np.arange(a, min(n_pts, a + POINT_BLOCK))
        p_id = np.repeat(idx, len(roots))
        e_id = np.tile(roots, len(idx))
        tri = h.tri[e_id]
        depth = np.zeros(len(e_id), dtype=np.int8)
        first = True
        while len(p_id):
            p, n = points[p_id], normals[p_id]
            rel = tri - p[:, None, :]
            ahead = np.einsum("nkc,nc->nk", rel, n).max(axis=1) > 0
            c = tri.mean(axis=1)
            side = (np.einsum("nc,nc->n", p - c, h.normal[e_id]) < 0).astype(np.int64)
            b = b_node[2 * e_id + side]
            live = ahead & (b.max(axis=1) > 0)
            p_id, e_id, tri, depth, b, p, n, c, side = (x[live] for x in (p_id, e_id, tri, depth, b, p, n, c, side))
            dist = np.linalg.norm(c - p, axis=1)
            real_kids = (depth == 0) & (h.child[e_id] >= 0)
            sz = np.where(depth == 0, size[e_id], size[e_id] / 2.0 ** depth)
            near = sz > NEAR * dist
            open_real = real_kids & near
            f = point_polygon(p, n, tri)
            test = ~open_real & (f > 0)
            contrib = f * b.mean(axis=1)
            if first:  # each point's unoccluded total from the top level sets what counts as small
                total = np.bincount(p_id - a, weights=contrib, minlength=len(idx))
                first = False
            small = contrib < SMALL * total[p_id - a]
            vis = np.ones(len(p_id))
            for ti, rays in ((np.flatnonzero(test & ~small), RAYS), (np.flatnonzero(test & small), 1)):
                if len(ti) == 0:
                    continue
                side_n = h.normal[e_id[ti]] * (1.0 - 2.0 * side[ti])[:, None]  # the source's side facing p
                targets = sample_triangles(tri[ti], rays, rng)
                ok = caster.visible(np.repeat(p[ti], rays, 0), targets.reshape(-1, 3), np.repeat(n[ti], rays, 0),
                                    np.repeat(side_n, rays, 0))
                vis[ti] = ok.reshape(-1, rays).mean(axis=1)
            partial = test & ~small & (vis > 0) & (vis < 1)
            open_virtual = partial & ~real_kids & (depth < MAX_VIRTUAL_DEPTH)
            open_virtual |= test & near & ~real_kids & (depth < 1)
            open_kids = open_real | (partial & real_kids)
            done = test & ~open_virtual & ~open_kids
            np.add.at(out, p_id[done], (f[done] * vis[done])[:, None] * b[done])
            # next frontier: real children, or geometric sub-triangles of a leaf
            rk = np.flatnonzero(open_kids)
            vk = np.flatnonzero(open_virtual & ~open_kids)
            kid_ids = (h.child[e_id[rk]][:, None] + np.arange(4)).ravel()
            p_id = np.concatenate([np.repeat(p_id[rk], 4), np.repeat(p_id[vk], 4)])
            tri = np.concatenate([h.tri[kid_ids], children_of(tri[vk]).reshape(-1, 3, 3)])
            e_id = np.concatenate([kid_ids, np.repeat(e_id[vk], 4)])
            depth = np.concatenate([np.zeros(4 * len(rk), np.int8), np.repeat(depth[vk] + 1, 4).astype(np.int8)])
        if reporter is not None:
            reporter.check()
        if on_progress is not None:
            on_progress(min(n_pts, a + POINT_BLOCK) / n_pts)
    return out

