"""Clusters above the input triangles (Smits-Arvo-Greenberg 94, Sillion 95), and the first links.

Linking every pair of input triangles is O(k^2). Instead, the *patches* of the
input triangles (one per side) are grouped into a tree of clusters: first by
orientation (24 normal bins, so a cluster's members face roughly one way),
then by halving the longest extent. A link may join two clusters, a cluster
and an element, or two elements; a cluster link stands for every pair of
member patches with one throughput

    G = A_a A_b cos_a cos_b V / (pi r^2)      (mean normals, centre to centre)

which is symmetric, so the solve stays SPD. Its error estimate covers the
spread of distances and of cosines across the members and partial visibility;
refinement opens the larger end until links are accurate where importance
says they matter. The first links come from the top clusters by splitting
every pair that is too close for the formula (an admissibility test, as in
fast multipole methods), which leaves O(k log k) links. With a camera, a coarse
dual solve first bounds what each pair's error can do to the detector response
(linking.Relevance): pairs it cannot matter for are linked as they are, so rooms
no camera sees into keep coarse links instead of links between triangles.

Link ends are encoded in `Links.i / Links.j`: an element id e >= 0 (its side in
si / sj) or a cluster id c as -1 - c.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .hierarchy import Hierarchy, sample_triangles

ADMISSIBLE = 0.5  # (R_a + R_b) / distance below which a pair starts as one link (error-driven after)
VIS_RAYS = 16  # per cluster link, stratified over the members (finds hidden members)
FLAT_CONE = 1e-6  # radians: members this parallel count as one facing
_MIN_COS = 0.05  # relative cosine errors are measured against at least this
ENCLOSURE_RAYS = 8  # per patch, to find which patches see each other
SLIT = 0.25  # back-side hits nearer than this share of a patch's size trap it
GROUPS = 16  # visibility components kept apart in the cluster tree (the rest share two groups)


@dataclass
class Clusters:
    order: np.ndarray  # (P,) root patches (2 * triangle + side) in tree order
    lo: np.ndarray  # (C,) each cluster's members are order[lo:hi]
    hi: np.ndarray
    child_a: np.ndarray  # (C,) children as ends: -1 - cluster, or a root patch id >= 0
    child_b: np.ndarray
    top: np.ndarray  # (T,) clusters without a parent
    centre: np.ndarray  # (C, 3) area-weighted centroid
    radius: np.ndarray  # (C,) bounding radius about the centre
    area: np.ndarray  # (C,) member patch area
    normal: np.ndarray  # (C, 3) mean member normal (unit)
    cone: np.ndarray  # (C,) largest angle between the mean and a member normal, radians
    thickness: np.ndarray  # (C,) largest distance of a member vertex from the mean plane
    cum_area: np.ndarray  # (P + 1,) running patch area along `order` (area-weighted sampling)
    member_of: np.ndarray  # COO (root patch, cluster) over every membership
    cluster_of: np.ndarray
    trapped: np.ndarray  # (C,) members trapped under something (patch_groups)
    # (C, 3, 3) rows sqrt(3 lambda_k) e_k from the eigen-decomposition of the members' area
    # covariance: centre +- each row are six points with the members' mean and covariance
    sigma: np.ndarray

    def __len__(self):
        return len(self.lo)


def _normal_bins(n: np.ndarray) -> np.ndarray:
    """(P,) one of 24 orientation bins: dominant axis and sign, then the signs of the other two."""
    ax = np.argmax(np.abs(n), axis=1)
    sign = n[np.arange(len(n)), ax] > 0
    u = n[np.arange(len(n)), (ax + 1) % 3] > 0
    v = n[np.arange(len(n)), (ax + 2) % 3] > 0
    return ((ax * 2 + sign) * 2 + u) * 2 + v


def patch_groups(h: Hierarchy, caster, rng, rays: int = ENCLOSURE_RAYS) -> np.ndarray:
    """(2 n_roots,) int: the group of each patch; no cluster mixes two groups.

    A cluster spreads received flux over its members per area, so it must not mix spaces
    that cannot see each other (a room and the inside of a closed box in it): light and
    importance would leak across. Patches are joined when a ray from one hits the other
    (or both see the world): the components of that graph are the spaces. The GROUPS
    largest by area get a group each; the rest share two, split by whether a patch sees
    mostly back sides (inside closed solids), so a scene of many small closed objects
    does not make many top clusters.

    Inside each of the largest spaces, patches trapped under something (most of their rays
    end on back sides nearer than SLIT x their size: the ceiling right over a lamp 1 cm under
    it) get a group of their own, so no cluster mixes their trapped light with the room's.
    Group ids: 2 x rank + trapped for the largest spaces, 2 GROUPS + enclosed for the rest.
    """
    from .lights import cosine_directions

    n = h.n_roots
    patch = np.arange(2 * n)
    tri = patch // 2
    nrm = h.normal[tri] * (1.0 - 2.0 * (patch % 2))[:, None]
    # one cosine-distributed direction per stratum, from a random point of the patch
    uv = (np.stack([np.arange(rays), rng.random(rays)], 1)[None] + rng.random((len(patch), rays, 2))) \
        * np.array([1.0 / rays, 1.0])
    dirs = cosine_directions(uv, nrm).reshape(-1, 3)
    start = sample_triangles(h.tri[tri], 1, rng)[:, 0]
    hit, dist, _, _ = caster.first_hit(np.repeat(start + nrm * caster.offset, rays, 0), dirs)
    back = (hit >= 0) & (np.einsum("nc,nc->n", dirs, h.normal[np.maximum(hit, 0)]) > 0)
    world = 2 * n  # one node for the environment: what escapes sees it
    seen = np.where(hit >= 0, 2 * hit + back, world)
    label = _components(2 * n + 1, np.repeat(patch, rays), seen)[:-1]
    roots, comp = np.unique(label, return_inverse=True)
    area = np.bincount(comp, weights=h.area[tri])
    rank = np.empty(len(roots), dtype=np.int64)
    rank[np.argsort(-area, kind="stable")] = np.arange(len(roots))
    enclosed = back.reshape(-1, rays).mean(axis=1) > 0.5
    # a patch whose rays mostly end close by on back sides is trapped under something (the
    # ceiling right over a lamp 1 cm under it): a group apart from the rest of its space
    near = dist < SLIT * np.repeat(h.size[tri], rays)
    trapped = (back & near).reshape(-1, rays).mean(axis=1) >= 0.5
    return np.where(rank[comp] < GROUPS, 2 * rank[comp] + trapped, 2 * GROUPS + enclosed)


def trapped_group(groups: np.ndarray) -> np.ndarray:
    """Which of patch_groups' group ids hold trapped patches."""
    return (groups % 2 == 1) & (groups < 2 * GROUPS)


def _components(n: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n,) the smallest node id of each node's connected component (edges u-v): every edge
    hooks the larger of its two roots onto the smaller, then pointer jumping flattens the
    trees; repeated until nothing changes (vectorised)."""
    label = np.arange(n)
    while True:
        lu, lv = label[u], label[v]
        low = np.minimum(lu, lv)
        new = label.copy()
        np.minimum.at(new, lu, low)
        np.minimum.at(new, lv, low)
        while True:  # pointer jumping until every node points at a root
            jumped = new[new]
            if np.array_equal(jumped, new):
                break
            new = jumped
        if np.array_equal(new, label):
            return label
        label = new


def build_clusters(h: Hierarchy, groups: np.ndarray | None = None) -> Clusters:
    """The cluster tree over the root patches of h (its input triangles, two sides each)."""
    n_roots = h.n_roots
    patch = np.arange(2 * n_roots)
    tri = patch // 2
    sign = 1.0 - 2.0 * (patch % 2)
    pnormal = h.normal[tri] * sign[:, None]
    parea = h.area[tri]
    pcentre = h.centroid[tri]
    bins = _normal_bins(pnormal)
    if groups is not None:
        bins = bins + 24 * groups
    order = patch[np.lexsort((np.arange(len(patch)), bins))]
    edges = np.flatnonzero(np.diff(bins[order])) + 1
    starts = np.concatenate([[0], edges]).astype(np.int64)
    ends = np.concatenate([edges, [len(order)]]).astype(np.int64)
    los, his, parents, slots = [], [], [], []
    # level-synchronous halving: ranges of `order` with more than one member are split at
    # their median along their longest extent
    lo, hi = starts, ends
    parent = np.full(len(lo), -1, dtype=np.int64)
    slot = np.zeros(len(lo), dtype=np.int8)
    first_id = 0
    while len(lo):
        ids = first_id + np.arange(len(lo))
        los.append(lo)
        his.append(hi)
        parents.append(parent)
        slots.append(slot)
        first_id += len(lo)
        big = hi - lo > 1
        lo_b, hi_b, id_b = lo[big], hi[big], ids[big]
        if len(lo_b) == 0:
            break
        # sort members of each splitting range along its longest bounding-box axis
        seg = np.repeat(np.arange(len(lo_b)), hi_b - lo_b)
        pos = ranges(lo_b, hi_b)
        c = pcentre[order[pos]]
        mn = np.full((len(lo_b), 3), np.inf)
        mx = np.full((len(lo_b), 3), -np.inf)
        np.minimum.at(mn, seg, c)
        np.maximum.at(mx, seg, c)
        axis = np.argmax(mx - mn, axis=1)
        key = c[np.arange(len(c)), axis[seg]]
        sorted_pos = pos[np.lexsort((key, seg))]
        order[pos] = order[sorted_pos]
        mid = (lo_b + hi_b) // 2
        lo = np.concatenate([lo_b, mid])
        hi = np.concatenate([mid, hi_b])
        parent = np.concatenate([id_b, id_b])
        slot = np.concatenate([np.zeros(len(lo_b), np.int8), np.ones(len(lo_b), np.int8)])
    lo, hi = np.concatenate(los), np.concatenate(his)
    parent, slot = np.concatenate(parents), np.concatenate(slots)
    n_c = len(lo)
    # a single-member range is the root patch itself, not a cluster
    single = hi - lo == 1
    keep = ~single
    new_id = np.full(n_c, -1, dtype=np.int64)
    new_id[keep] = np.arange(keep.sum())
    end = np.where(single, order[np.minimum(lo, len(order) - 1)], -1 - new_id)
    child_a = np.full(n_c, 0, dtype=np.int64)
    child_b = np.full(n_c, 0, dtype=np.int64)
    has_parent = parent >= 0
    child_a[parent[has_parent & (slot == 0)]] = end[has_parent & (slot == 0)]
    child_b[parent[has_parent & (slot == 1)]] = end[has_parent & (slot == 1)]
    top_all = np.flatnonzero(~has_parent)
    top_ends = end[top_all]
    lo, hi, child_a, child_b = lo[keep], hi[keep], child_a[keep], child_b[keep]
    # membership COO and per-cluster geometry
    member_pos = ranges(lo, hi)
    cluster_of = np.repeat(np.arange(len(lo)), hi - lo)
    member_of = order[member_pos]
    area = np.bincount(cluster_of, weights=parea[member_of], minlength=len(lo))
    w = parea[member_of][:, None]
    centre = np.stack([np.bincount(cluster_of, weights=(w * pcentre[member_of])[:, k], minlength=len(lo))
                       for k in range(3)], 1) / np.maximum(area, 1e-300)[:, None]
    nsum = np.stack([np.bincount(cluster_of, weights=(w * pnormal[member_of])[:, k], minlength=len(lo))
                     for k in range(3)], 1)
    normal = nsum / np.maximum(np.linalg.norm(nsum, axis=1, keepdims=True), 1e-300)
    cosm = np.einsum("nc,nc->n", pnormal[member_of], normal[cluster_of])
    cone = np.zeros(len(lo))
    np.maximum.at(cone, cluster_of, np.arccos(np.clip(cosm, -1.0, 1.0)))
    corner = h.tri[member_of // 2]  # (M, 3, 3)
    reach = np.linalg.norm(corner - centre[cluster_of][:, None], axis=2).max(axis=1)
    radius = np.zeros(len(lo))
    np.maximum.at(radius, cluster_of, reach)
    depth = np.abs(np.einsum("mkc,mc->mk", corner - centre[cluster_of][:, None], normal[cluster_of])).max(axis=1)
    thickness = np.zeros(len(lo))
    np.maximum.at(thickness, cluster_of, depth)
    cum_area = np.concatenate([[0.0], np.cumsum(parea[order])])
    sigma = _sigma_points(h.tri[tri], parea, member_of, cluster_of, centre, area)
    # top ends that are single patches (a bin with one member) stay as patches
    trapped = np.zeros(len(lo), dtype=bool) if groups is None else trapped_group(groups[order[lo]])
    return Clusters(order, lo, hi, child_a, child_b, top_ends, centre, radius, area, normal, cone, thickness,
                    cum_area, member_of, cluster_of, trapped, sigma)


def _sigma_points(corners, parea, member_of, cluster_of, centre, area):
    """(C, 3, 3) sigma-point offsets of the clusters' area distributions (see Clusters.sigma).

    From each patch's second moment A (S + c c^T), with S = (1/12) sum_k (v_k - c)(v_k - c)^T a
    triangle's own covariance, summed over the members: per patch, not per membership, which
    would hold a 3 x 3 matrix for every (patch, ancestor) pair."""
    c = corners.mean(axis=1)
    own = corners - c[:, None]
    moment = parea[:, None, None] * (np.einsum("pkc,pkd->pcd", own, own) / 12.0 + np.einsum("pc,pd->pcd", c, c))
    cov = np.empty((len(area), 3, 3))
    for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
        cov[:, a, b] = np.bincount(cluster_of, weights=moment[member_of, a, b], minlength=len(area))
        cov[:, a, b] = cov[:, a, b] / np.maximum(area, 1e-300) - centre[:, a] * centre[:, b]
        cov[:, b, a] = cov[:, a, b]
    lam, vec = np.linalg.eigh(cov)
    return (np.sqrt(3.0 * np.maximum(lam, 0.0))[:, :, None] * np.swapaxes(vec, 1, 2)).astype(np.float32)


def ranges(lo, hi):
    """Concatenation of arange(lo[k], hi[k]) for all k, vectorised."""
    counts = hi - lo
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return starts + np.arange(total)


# --- ends: geometry shared by clusters and elements --------------------------------------

def end_geometry(h: Hierarchy, cl: Clusters, e: np.ndarray, s: np.ndarray):
    """Centre, bounding radius, area, side-facing unit normal, normal cone and thickness of link ends."""
    centre, area, normal = _centre_area_normal(h, cl, e, s)
    is_c = e < 0
    c = np.where(is_c, -1 - e, 0)
    el = np.where(is_c, 0, e)
    el_radius = np.linalg.norm(h.tri[el] - h.centroid[el][:, None], axis=2).max(axis=1)
    radius = np.where(is_c, cl.radius[c], el_radius)
    cone = np.where(is_c, cl.cone[c], 0.0)
    thick = np.where(is_c, cl.thickness[c], 0.0)
    return centre, radius, area, normal, cone, thick


def _centre_area_normal(h: Hierarchy, cl: Clusters, e: np.ndarray, s: np.ndarray):
    """Centre, area and side-facing unit normal of link ends (the part of end_geometry that
    second_order_throughput needs)."""
    is_c = e < 0
    c, el = -1 - e[is_c], e[~is_c]
    centre, normal, area = np.empty((len(e), 3)), np.empty((len(e), 3)), np.empty(len(e))
    centre[is_c], centre[~is_c] = cl.centre[c], h.centroid[el]
    area[is_c], area[~is_c] = cl.area[c], h.area[el]
    normal[is_c] = cl.normal[c]
    normal[~is_c] = h.normal[el] * (1.0 - 2.0 * s[~is_c])[:, None]
    return centre, area, normal


def end_size(h: Hierarchy, cl: Clusters, e: np.ndarray) -> np.ndarray:
    is_c = e < 0
    return np.where(is_c, 2.0 * cl.radius[np.where(is_c, -1 - e, 0)], h.size[np.where(is_c, 0, e)])


def _cos_bounds(cos_c, spread):
    """Smallest and largest cosine over members whose angle differs from acos(cos_c) by <= spread."""
    theta = np.arccos(np.clip(cos_c, -1.0, 1.0))
    return np.cos(np.minimum(theta + spread, np.pi)), np.cos(np.maximum(theta - spread, 0.0))


def approximate(h: Hierarchy, cl: Clusters, i, si, j, sj, admissible_ratio: float | None = None):
    """Cluster-formula throughput of pairs with at least one cluster end.

    Returns (G0 without visibility, relative error, excluded, admissible, error where the
    centres do not face, upper bound on the unoccluded throughput): excluded pairs cannot
    exchange light (no member of one end faces any member of the other).
    """
    ca, ra, aa, na, ka, ta = end_geometry(h, cl, i, si)
    cb, rb, ab, nb, kb, tb = end_geometry(h, cl, j, sj)
    d = cb - ca
    r = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    d /= r[:, None]
    ratio = np.minimum((ra + rb) / r, 1e6)
    beta = np.arcsin(np.minimum(ratio, 1.0))
    cos_a = np.einsum("nc,nc->n", na, d)
    cos_b = -np.einsum("nc,nc->n", nb, d)
    lo_a, hi_a = _cos_bounds(cos_a, ka + beta)
    lo_b, hi_b = _cos_bounds(cos_b, kb + beta)
    excluded = (hi_a <= 0) | (hi_b <= 0)
    # a flat end (one plane, one facing) sees nothing that lies wholly on or behind its plane
    tol = 1e-7 * (ra + rb)
    excluded |= (ka <= FLAT_CONE) & (ta <= tol) & (_reach(cb - ca, na, nb, rb, tb) <= tol)
    excluded |= (kb <= FLAT_CONE) & (tb <= tol) & (_reach(ca - cb, nb, na, ra, ta) <= tol)
    g0 = aa * ab * np.maximum(cos_a, 0) * np.maximum(cos_b, 0) / (np.pi * np.maximum(r * r, 1e-300))
    g0 = np.minimum(g0, np.minimum(aa, ab))  # G = A_a F_ab <= min(A_a, A_b)
    # the centre-point formula is exact for linear variation across the ends, so its error is
    # second order: in the spread of distances and in the spread of cosines over the members
    spread_a = (np.maximum(cos_a, 0) - np.maximum(lo_a, 0)) / np.maximum(cos_a, _MIN_COS)
    spread_b = (np.maximum(cos_b, 0) - np.maximum(lo_b, 0)) / np.maximum(cos_b, _MIN_COS)
    rel = ratio ** 2 + spread_a ** 2 + spread_b ** 2 + (lo_a < 0) + (lo_b < 0)
    rel = np.minimum(rel, 2.0)
    admissible = ratio < (ADMISSIBLE if admissible_ratio is None else admissible_ratio)
    # the largest cosines any members can have, over pi, times the areas: divided by a squared
    # distance and capped at the smaller area, the most the ends can exchange at that distance
    most = aa * ab * np.maximum(hi_a, 0) * np.maximum(hi_b, 0) / np.pi
    # where the centres do not face, some members still may: at the centres' distance
    g_up = np.minimum(most / np.maximum(r * r, 1e-300), np.minimum(aa, ab))
    dg_blind = np.where(g0 > 0, 0.0, g_up)
    # a bound: no pair of members is nearer than the gap between the bounding spheres
    gap = np.maximum(r - ra - rb, 0.0)
    bound = np.minimum(most / np.maximum(gap * gap, 1e-300), np.minimum(aa, ab))
    return g0, rel, excluded, admissible, dg_blind, bound


def _end_spread(h: Hierarchy, cl: Clusters, e: np.ndarray):
    """(N, 3, 3) offsets from each end's centre and (N,) whether they are a cluster's: a cluster's
    six points centre +- its sigma rows, a triangle's three points halfway to its corners, have
    the end's area mean and covariance."""
    is_c = e < 0
    out = np.empty((len(e), 3, 3))
    out[is_c] = cl.sigma[-1 - e[is_c]]
    el = e[~is_c]
    out[~is_c] = (h.tri[el] - h.centroid[el][:, None]) / 2.0
    return out, is_c


def second_order_throughput(h: Hierarchy, cl: Clusters, i, si, j, sj):
    """(N,) unoccluded throughput of pairs with a cluster end, to second order in the ends' extents.

    The centre-point formula A_a A_b cos cos / (pi r^2) is the kernel at the centres; the mean
    of the kernel over the ends differs from it by half its curvature times their covariance,
    which sigma points capture exactly (summed over a lamp's links to the floor clusters near
    ADMISSIBLE, the centre value was 2.3 % off, these 0.03 %: test_cluster.py)."""
    ca, aa, na = _centre_area_normal(h, cl, i, si)
    cb, ab, nb = _centre_area_normal(h, cl, j, sj)
    d = cb - ca
    d_n_a, d_n_b, d_d = (np.einsum("nc,nc->n", d, x) for x in (na, nb, d))

    def kernel(cos_a_r, cos_b_r, r2):
        return np.maximum(cos_a_r, 0.0) * np.maximum(cos_b_r, 0.0) / (np.pi * np.maximum(r2 * r2, 1e-300))

    centre = kernel(d_n_a, -d_n_b, d_d)

    def mean_over(offsets, is_c, sign):
        """The kernel's mean with one end moved by its offsets (sign -1: the end is a, at d - o)."""
        o_na, o_nb, o_d = (np.einsum("nkc,nc->nk", offsets, x) for x in (na, nb, d))
        o_o = np.einsum("nkc,nkc->nk", offsets, offsets)
        total = 0.0
        for pm in (1.0, -1.0):  # the other half of a cluster's six points
            s = sign * pm
            k = kernel(d_n_a[:, None] + s * o_na, -(d_n_b[:, None] + s * o_nb), d_d[:, None] + 2 * s * o_d + o_o)
            total = total + np.where(is_c | (pm > 0), k.sum(axis=1), 0.0)
        return total / np.where(is_c, 6.0, 3.0)

    over_a = mean_over(*_end_spread(h, cl, i), -1.0)
    over_b = mean_over(*_end_spread(h, cl, j), 1.0)
    # where the centres do not face, moving the ends along their mean normals' planes would
    # invent an exchange the members need not have: such pairs keep none (approximate's blind
    # error stands for what they might exchange)
    g = aa * ab * np.where(centre > 0, np.maximum(over_a + over_b - centre, 0.0), 0.0)
    return np.minimum(g, np.minimum(aa, ab))


def _reach(offset, m, n_other, r_other, t_other):
    """Bound on how far in front of a plane (normal m, through the origin of offset) an end
    reaches: its centre's height plus its slab (normal n_other, half-thickness t_other, radius r_other)."""
    c = np.einsum("nc,nc->n", n_other, m)
    return np.einsum("nc,nc->n", offset, m) + t_other * np.abs(c) + r_other * np.sqrt(np.maximum(1 - c * c, 0))


def sample_ends(h: Hierarchy, cl: Clusters, e: np.ndarray, s: np.ndarray, count: int, rng, strata=None):
    """(N, m, 3) area-uniform points on link ends (on a random member patch of a cluster)
    and (N, m, 3) the side-facing normals there: one per stratum of ``count`` along a
    cluster's members, for the strata given (m of them; default all)."""
    cum = cl.cum_area
    strata = np.arange(count) if strata is None else np.asarray(strata)
    m = len(strata)

    is_c = e < 0
    c = np.where(is_c, -1 - e, 0)
    n = len(e)
    tri_id = np.repeat(np.where(is_c, 0, e), m)
    side = np.repeat(s, m).astype(np.int64)
    if is_c.any():
        lo_a = cum[cl.lo[c]]
        hi_a = cum[cl.hi[c]]
        # stratified along the tree order, which is spatially coherent
        strata = (strata + rng.random((n, m))) / count
        u = lo_a[:, None] + strata * (hi_a - lo_a)[:, None]
        k = np.clip(np.searchsorted(cum, u.ravel(), side="right") - 1, 0, len(cl.order) - 1)
        # zero-weight members are never chosen: keep each sample inside its cluster's range
        k = np.clip(k, np.repeat(cl.lo[c], m), np.repeat(cl.hi[c] - 1, m))
        member = np.repeat(is_c, m)
        tri_id = np.where(member, cl.order[k] // 2, tri_id)
        side = np.where(member, cl.order[k] % 2, side)
    pts = sample_triangles(h.tri[tri_id][:, None].reshape(-1, 3, 3), 1, rng).reshape(n, m, 3)
    nrm = (h.normal[tri_id] * (1.0 - 2.0 * side)[:, None]).reshape(n, m, 3)
    return pts, nrm


def faces_near(points: np.ndarray, normals: np.ndarray, h: Hierarchy, cl: Clusters, reach: float,
               flat: float) -> np.ndarray:
    """(P,) bool: an input triangle comes within reach of the point (P, 3) that does not lie in
    its plane (normals (P, 3); a triangle lies in it when its corners are within flat of it).
    The cluster tree's bounding spheres prune the search."""
    p_id = np.repeat(np.arange(len(points)), len(cl.top))
    end = np.tile(cl.top, len(points))
    near = np.zeros(len(points), dtype=bool)
    while len(p_id):
        at_patch = end >= 0
        q, tri = p_id[at_patch], h.tri[end[at_patch] // 2]
        off_plane = np.abs(np.einsum("nkc,nc->nk", tri - points[q][:, None], normals[q])).max(axis=1) > flat
        near[q[off_plane & (_point_triangle_distance(points[q], tri) < reach)]] = True
        p_id, c = p_id[~at_patch], -1 - end[~at_patch]
        gap = np.linalg.norm(cl.centre[c] - points[p_id], axis=1) - cl.radius[c]
        keep = (gap < reach) & ~near[p_id]
        p_id, c = np.repeat(p_id[keep], 2), c[keep]
        end = np.stack([cl.child_a[c], cl.child_b[c]], 1).ravel()
    return near


def _point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(N,) distance from points (N, 3) to triangles (N, 3, 3)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.einsum("nc,nc->n", n, n)
    inside = nn > 0
    for u, w in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("nc,nc->n", np.cross(w - u, p - u), n) >= 0
    to_plane = np.abs(np.einsum("nc,nc->n", p - a, n)) / np.sqrt(np.maximum(nn, 1e-300))
    to_edge = np.full(len(p), np.inf)
    for u, w in ((a, b), (b, c), (c, a)):
        e = w - u
        s = np.clip(np.einsum("nc,nc->n", p - u, e) / np.maximum(np.einsum("nc,nc->n", e, e), 1e-300), 0.0, 1.0)
        to_edge = np.minimum(to_edge, np.linalg.norm(p - (u + s[:, None] * e), axis=1))
    return np.where(inside, to_plane, to_edge)
