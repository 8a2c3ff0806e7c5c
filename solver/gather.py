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

from .cluster import Clusters
from .corners import NEAR_EDGE, TOUCH, touching
from .formfactor import point_polygon
from .hierarchy import Hierarchy, barycentric, children_of, sample_triangles
from .parallel import map_chunks

NEAR = 0.5  # open an element whose size exceeds this fraction of its distance
MAX_VIRTUAL_DEPTH = 4  # extra splits of a partly visible leaf (4**4 sub-triangles)
RAYS = 4
BRIGHT = 0.05  # sources above this share of a point's unoccluded total whose rays all agree ...
BRIGHT_RAYS = 12  # ... get this many more before they count as wholly seen or hidden
SMALL = 2e-3  # sources below this share of a point's unoccluded total get one shadow ray
POINT_BLOCK = 256  # points per block: larger blocks spend less time in Python (and its lock), more memory
PARTS = 4  # parts of the points, run on the bake's threads
NEAR_CLUSTER = 0.1  # a cluster smaller than this fraction of its distance counts as one source
CLUSTER_RAYS = 4  # shadow rays from a point to a far cluster (stratified over its members)
CORNER_BARY = np.array([[0.98, 0.01, 0.01], [0.01, 0.98, 0.01], [0.01, 0.01, 0.98]])


class _LeafFlux:
    """Leaf patches ordered as their input-triangle patches are in the cluster tree, with
    their running flux (area x radiosity): a cluster's members' leaves are one contiguous
    range, so points can be drawn by flux at leaf resolution (the bright rim of a ceiling
    beside a lamp must not borrow the visibility of the rest of its triangle)."""

    def __init__(self, h: Hierarchy, cl: Clusters, b_node):
        leaves = h.leaves()
        patch_leaf = np.concatenate([2 * leaves, 2 * leaves + 1])
        root_patch = np.concatenate([2 * h.root[leaves], 2 * h.root[leaves] + 1])
        pos = np.empty(len(cl.order), dtype=np.int64)
        pos[cl.order] = np.arange(len(cl.order))
        key = pos[root_patch]
        sort = np.argsort(key, kind="stable")
        self.patch = patch_leaf[sort]
        flux = h.area[self.patch // 2] * np.maximum(b_node[self.patch], 0).mean(axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(flux)])
        self.start = np.searchsorted(key[sort], np.arange(len(cl.order) + 1))  # patch position -> first leaf

    def sample(self, h: Hierarchy, lo, hi, count, rng):
        """(N, count, 3) points and side normals drawn by flux from patch-order ranges [lo, hi), and
        (N,) their total flux."""
        a, b = self.start[lo], self.start[hi]
        c0, c1 = self.cum[a], self.cum[b]
        u = c0[:, None] + (np.arange(count) + rng.random((len(lo), count))) / count * (c1 - c0)[:, None]
        k = np.searchsorted(self.cum, u.ravel(), side="right") - 1
        k = np.clip(k, np.repeat(a, count), np.repeat(b - 1, count))
        leaf_patch = self.patch[k]
        pts = sample_triangles(h.tri[leaf_patch // 2][:, None].reshape(-1, 3, 3), 1, rng).reshape(len(lo), count, 3)
        nrm = (h.normal[leaf_patch // 2] * (1.0 - 2.0 * (leaf_patch % 2))[:, None]).reshape(len(lo), count, 3)
        return pts, nrm, c1 - c0


def _add_rows(out, rows, values, lo: int, n: int):
    """out[rows] += values for rows in [lo, lo + n) (np.add.at, by bincount: several times faster)."""
    for c in range(values.shape[1]):
        out[lo:lo + n, c] += np.bincount(rows - lo, weights=values[:, c], minlength=n)


def _far_clusters(points, normals, idx, h: Hierarchy, cl: Clusters, b_cluster, flux_table, caster, rng, out,
                  times=None):
    """Descend the cluster tree for points idx: far clusters add their formula contribution
    to out; returns (point ids, root patch ids) of the input-triangle patches reached."""
    top = cl.top
    p_id = np.repeat(idx, len(top))
    dark = b_cluster.max(axis=1) <= 0
    end = np.tile(top, len(idx))
    done_p, done_patch = [], []
    while len(p_id):
        patch = end >= 0
        done_p.append(p_id[patch])
        done_patch.append(end[patch])
        p_id, c = p_id[~patch], -1 - end[~patch]
        p, n = points[p_id], normals[p_id]
        d = cl.centre[c] - p
        r = np.maximum(np.sqrt(np.einsum("nc,nc->n", d, d)), 1e-300)
        d /= r[:, None]
        beta = np.arcsin(np.minimum(cl.radius[c] / r, 1.0))
        cos_p = np.einsum("nc,nc->n", n, d)
        cos_c = -np.einsum("nc,nc->n", cl.normal[c], d)
        theta_p = np.arccos(np.clip(cos_p, -1, 1))
        theta_c = np.arccos(np.clip(cos_c, -1, 1))
        # nothing of the cluster is in front of the point, or no member faces it
        unseen = (theta_p - beta >= np.pi / 2) | (theta_c - beta - cl.cone[c] >= np.pi / 2) | dark[c]
        # a trapped cluster (the ceiling over a lamp under it) is mostly hidden: 4 rays are noise
        # also a cluster across the point's horizon or seen edge-on: its samples behind either
        # plane add nothing (the kernel clamps both cosines), so the estimate stays unbiased and
        # its noise is on a small contribution. Descending such clusters to their triangles made
        # a point in the first of 13 rooms along a corridor reach 3466 triangles, 1600 of them
        # 16-64 m away down the corridor (1450 and 210 without)
        far = (cl.radius[c] < NEAR_CLUSTER * r) & ~unseen & ~cl.trapped[c]
        fi = np.flatnonzero(far)
        if len(fi):
            # a far cluster is one source, estimated without its centre: member points drawn by
            # flux (area x radiosity), irradiance = total flux x mean of kernel x visibility
            # a point standing for several (times) draws as many sets of samples
            own = fi if times is None else np.repeat(fi, times[p_id[fi]])
            cf = c[own]
            x, nx, total = flux_table.sample(h, cl.lo[cf], cl.hi[cf], CLUSTER_RAYS, rng)
            pr = np.repeat(p[own], CLUSTER_RAYS, 0)
            nr = np.repeat(n[own], CLUSTER_RAYS, 0)
            x, nx = x.reshape(-1, 3), nx.reshape(-1, 3)
            d = x - pr
            d2 = np.maximum(np.einsum("nc,nc->n", d, d), 1e-300)
            kern = np.maximum(np.einsum("nc,nc->n", nr, d), 0) * np.maximum(-np.einsum("nc,nc->n", nx, d), 0) \
                / (np.pi * d2 * d2)
            ok = caster.visible(pr, x, nr, nx)
            e = total * (kern * ok).reshape(-1, CLUSTER_RAYS).mean(axis=1)
            if times is not None:
                e = np.bincount(np.searchsorted(fi, own), weights=e, minlength=len(fi)) / times[p_id[fi]]
            cf = c[fi]
            bc = b_cluster[cf]
            colour = bc / np.maximum(bc.mean(axis=1, keepdims=True), 1e-300)
            _add_rows(out, p_id[fi], e[:, None] * colour, int(idx[0]), len(idx))
        split = np.flatnonzero(~far & ~unseen)
        p_id = np.repeat(p_id[split], 2)
        end = np.stack([cl.child_a[c[split]], cl.child_b[c[split]]], 1).ravel()
    if not done_p:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(done_p), np.concatenate(done_patch)


def gather_irradiance(points, normals, h: Hierarchy, b_node, caster, rng, reporter=None, on_progress=None,
                      clusters: Clusters | None = None, touches: list | None = None, first_shot=None,
                      part_of: np.ndarray | None = None, times: np.ndarray | None = None):
    """(P, C) irradiance at points (P,3) on the side of normals (P,3) from patch radiosity b_node
    (element patches 2N, then one row per cluster). With clusters, the traversal starts at the
    top of the cluster tree, so far-away groups of triangles cost one formula and a few rays.
    With a list `touches`, the sources that touch a point (a wall meeting its floor) are
    appended to it as `Touch`es, for solver.corners. first_shot(part) -> f(patches (n,)) ->
    (n, 3, C): the reflected first-shot light (rho x direct irradiance) at each element patch's
    corners, one f per part of the points; the pieces a leaf is split into below the hierarchy
    then vary linearly with it about the leaf's value (the top of a wall grazed by a lamp just
    under the ceiling is dark at the ceiling and bright a few centimetres down, and a ceiling
    point beside it sees mostly that top strip).

    The points are gathered in parts, each on one of caster.threads: part_of (P,) >= 0
    names each point's (the bake gives slabs of the scene, so a part's first-shot
    values are mostly its own, in every gather); without it, all are one part.

    times (P,) >= 1: how many points each stands for (the merged corners of a vertex): its shadow
    rays are that many times as many, as the points' own gathers would have cast."""
    n_pts = len(points)
    out = np.zeros((n_pts, b_node.shape[1]))
    bright = b_node[:2 * len(h)].max(axis=1) > 0  # per element patch
    flux_table = _LeafFlux(h, clusters, b_node) if clusters is not None else None
    if part_of is None:
        part_of = np.zeros(n_pts, dtype=np.int64)
    order = np.argsort(part_of, kind="stable")
    n_parts = int(part_of.max(initial=-1)) + 1
    bounds = np.searchsorted(part_of[order], np.arange(n_parts + 1))
    parts = [k for k in range(n_parts) if bounds[k + 1] > bounds[k]]
    pts, nrm = points[order], normals[order]
    times = None if times is None else np.asarray(times, dtype=np.int64)[order]

    def part(_, k, gen):
        found = [] if touches is not None else None
        shot = first_shot(k) if first_shot is not None else None
        for a in range(bounds[k], bounds[k + 1], POINT_BLOCK):
            _gather_block(np.arange(a, min(bounds[k + 1], a + POINT_BLOCK)), pts, nrm, h, b_node, bright, caster,
                          gen, clusters, flux_table, found, shot, out, reporter, times)
        return found

    done = map_chunks(part, parts, rng, caster.threads,
                      None if on_progress is None else lambda k, total: on_progress(k / total))
    result = np.empty_like(out)
    result[order] = out
    if touches is not None:
        for found in done:
            for touch in found:
                touch.point = order[touch.point]
            touches.extend(found)
    return result


def _shadow_rays(caster, p, n, tri, side_n, rays, probes, per, rng):
    """Shadow rays from points p (N, 3) (normals n) to triangles tri (N, 3, 3) (side normals
    side_n): `rays` stratified random targets on each, per[i] times over (None: once), and one
    to each probe (barycentric rows). Returns (random rays that passed (N,), random rays cast (N,),
    probe rays that passed (N,))."""
    own = np.arange(len(p)) if per is None else np.repeat(np.arange(len(p)), per)
    targets = np.concatenate([sample_triangles(tri[own], rays, rng).reshape(-1, 3),
                              np.einsum("qk,nkc->nqc", probes, tri).reshape(-1, 3)])
    by = np.concatenate([np.repeat(own, rays), np.repeat(np.arange(len(p)), len(probes))])
    ok = caster.visible(p[by], targets, n[by], side_n[by]).astype(np.float64)
    n_random = len(own) * rays
    hit = np.bincount(by[:n_random], weights=ok[:n_random], minlength=len(p))
    cast = np.bincount(by[:n_random], minlength=len(p)).astype(np.float64)
    return hit, cast, np.bincount(by[n_random:], weights=ok[n_random:], minlength=len(p))


def _gather_block(idx, points, normals, h: Hierarchy, b_node, bright, caster, rng, clusters, flux_table, touches,
                  first_shot, out, reporter=None, times=None):
    """gather_irradiance for the points idx (a contiguous run), added to out[idx]; checks for
    cancellation at every level of the traversal (a block of points near clutter takes ~0.3 s)."""
    a = int(idx[0])
    size = h.size
    if clusters is None:
        # roots that emit or reflect anything on either side
        roots = np.flatnonzero(bright[0:2 * h.n_roots:2] | bright[1:2 * h.n_roots:2])
        p_id = np.repeat(idx, len(roots))
        e_id = np.tile(roots, len(idx))
        want = np.full(len(e_id), -1)
    else:
        p_id, patch = _far_clusters(points, normals, idx, h, clusters, b_node[2 * len(h):], flux_table, caster,
                                    rng, out, times)
        e_id, want = patch // 2, patch % 2
    tri = h.tri[e_id]
    depth = np.zeros(len(e_id), dtype=np.int8)
    first = True
    while len(p_id):
        if reporter is not None:
            reporter.check()
        p, n = points[p_id], normals[p_id]
        rel = tri - p[:, None, :]
        h_corner = np.einsum("nkc,nc->nk", rel, n)
        ahead = (h_corner[:, 0] > 0) | (h_corner[:, 1] > 0) | (h_corner[:, 2] > 0)
        c = (tri[:, 0] + tri[:, 1] + tri[:, 2]) / 3.0
        side = (np.einsum("nc,nc->n", p - c, h.normal[e_id]) < 0).astype(np.int64)
        # a patch reached through a cluster stands for one side only
        live = np.flatnonzero(ahead & bright[2 * e_id + side] & ((want < 0) | (want == side)))
        p_id, e_id, tri, depth, p, n, c, side = (x[live] for x in (p_id, e_id, tri, depth, p, n, c, side))
        b = b_node[2 * e_id + side]
        if first_shot is not None and (depth > 0).any():
            # pieces of leaves near the point (far ones are seen at about one angle: their mean)
            v = np.flatnonzero(depth > 0)
            leaf_c = h.tri[e_id[v]].mean(axis=1) - p[v]
            v = v[size[e_id[v]] > NEAR * np.sqrt(np.einsum("nc,nc->n", leaf_c, leaf_c))]
            corner = first_shot(2 * e_id[v] + side[v])
            lam = barycentric(h.tri[e_id[v]], c[v])
            b[v] = np.maximum(b[v] + np.einsum("mk,mkc->mc", lam, corner) - corner.mean(axis=1), 0.0)
        dc = c - p
        dist = np.sqrt(np.einsum("nc,nc->n", dc, dc))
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
        mixed = np.zeros(len(p_id), dtype=bool)
        per = None if times is None else times[p_id]
        for ti, rays, probes in ((np.flatnonzero(test & ~small), RAYS, CORNER_BARY),
                                 (np.flatnonzero(test & small), 1, CORNER_BARY[:0])):
            if len(ti) == 0:
                continue
            side_n = h.normal[e_id[ti]] * (1.0 - 2.0 * side[ti])[:, None]  # the source's side facing p
            # stratified random targets estimate the visible share; rays to points near the
            # corners find shadow edges that the random ones happen to miss
            hit, cast, hit_probes = _shadow_rays(caster, p[ti], n[ti], tri[ti], side_n, rays, probes,
                                                 None if per is None else per[ti], rng)
            vis[ti] = hit / cast
            mixed[ti] = (hit + hit_probes > 0) & (hit + hit_probes < cast + len(probes))
        # a bright source whose few rays all agree is checked again with more: a lamp a block
        # partly hides from a point on the floor beside it passed all 7 rays at about 1 seed in
        # 15, and the point came out 35 % bright
        again = np.flatnonzero(test & ~small & ~mixed & (contrib > BRIGHT * total[p_id - a]))
        if len(again):
            side_n = h.normal[e_id[again]] * (1.0 - 2.0 * side[again])[:, None]
            hit, cast, _ = _shadow_rays(caster, p[again], n[again], tri[again], side_n, BRIGHT_RAYS, CORNER_BARY[:0],
                                        None if per is None else per[again], rng)
            seen = vis[again] > 0  # all of the first rays passed (else all failed)
            mixed[again] = np.where(seen, hit < cast, hit > 0)
            vis[again] = (vis[again] * (cast / BRIGHT_RAYS * RAYS) + hit) / (cast / BRIGHT_RAYS * (RAYS + BRIGHT_RAYS))
        partial = test & ~small & mixed
        open_virtual = partial & ~real_kids & (depth < MAX_VIRTUAL_DEPTH)
        open_virtual |= test & near & ~real_kids & (depth < 1)
        open_kids = open_real | (partial & real_kids)
        done = test & ~open_virtual & ~open_kids
        _add_rows(out, p_id[done], (f[done] * vis[done])[:, None] * b[done], a, len(idx))
        if touches is not None:
            reach = np.maximum(NEAR_EDGE * size[e_id], TOUCH * caster.diagonal)
            near_done = np.flatnonzero(done & (dist - sz < reach))
            touches.append(touching(p_id[near_done], p[near_done], n[near_done], tri[near_done], e_id[near_done],
                                    side[near_done], (f * vis)[near_done], b[near_done], reach[near_done],
                                    TOUCH * caster.diagonal))
        # next frontier: real children, or geometric sub-triangles of a leaf
        rk = np.flatnonzero(open_kids)
        vk = np.flatnonzero(open_virtual & ~open_kids)
        kid_ids = (h.child[e_id[rk]][:, None] + np.arange(4)).ravel()
        p_id = np.concatenate([np.repeat(p_id[rk], 4), np.repeat(p_id[vk], 4)])
        tri = np.concatenate([h.tri[kid_ids], children_of(tri[vk]).reshape(-1, 3, 3)])
        e_id = np.concatenate([kid_ids, np.repeat(e_id[vk], 4)])
        depth = np.concatenate([np.zeros(4 * len(rk), np.int8), np.repeat(depth[vk] + 1, 4).astype(np.int8)])
        want = np.full(len(p_id), -1)

