"""Links between elements (Hanrahan 91) and the refinement oracle (Smits 92).

A link joins two patches (element, side) in both directions at once and stores
their symmetric throughput G = A_i F_ij = A_j F_ji (m^2), so the transport
operator keeps reciprocity exactly: that makes the system symmetric (see
solve.py) and the radiosity and importance solutions exact adjoints.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cluster import VIS_RAYS as CLUSTER_RAYS
from .cluster import Clusters, approximate, end_size, sample_ends, second_order_throughput
from .formfactor import point_polygon, triangle_pair
from .hierarchy import QUAD_BARY, Hierarchy, children_of, sample_triangles
from .parallel import map_chunks, spans

PAIR_CHUNK = 1 << 13  # pairs per chunk of work (chunks run on the bake's threads)
VIS_RAYS = 4
BIG_FORM_FACTOR = 0.02  # element pairs whose form factor exceeds this ...
MORE_RAYS = 12  # ... get this many more shadow rays
PRETEST_STRATA = np.array([1, 5, 10, 14])  # of the CLUSTER_RAYS strata: cast first for first links
_PRETEST_REST = np.setdiff1d(np.arange(CLUSTER_RAYS), PRETEST_STRATA)
FAR = 0.25  # size / distance below which a link uses the 1-point rule
GAP_COS = 0.95  # close pairs this parallel, at least 4 gaps wide, get the exact rule, or 64 or 256 points ...
GAP_LEVELS = 4  # ... (4^GAP_LEVELS at most: a spacing of 1-4 gaps) where the exact rule does not hold
EXACT_ERROR = 1e-6  # form factor error of formfactor.triangle_pair (measured: 3e-7 at most)
MAX_DEPTH = 6  # levels below an input triangle (edges 1/64 of its own)
MIN_RELATIVE_AREA = 1e-7  # elements below this share of the scene's area are not split
@dataclass
class Links:
    i: np.ndarray  # (L,) element ids
    j: np.ndarray
    si: np.ndarray  # (L,) side of i facing j (0 front, 1 back)
    sj: np.ndarray
    G: np.ndarray  # (L,) throughput with visibility, m^2
    dG: np.ndarray  # (L,) error estimate of G, m^2 (the refinement oracle's: with the basis error)
    unsure: np.ndarray  # (L,) the part of G its own estimate is unsure of (sampled visibility,
    #                     quadrature, cluster formula), m^2: what the closure may rescale

    FIELDS = ("i", "j", "si", "sj", "G", "dG", "unsure")

    @classmethod
    def empty(cls):
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z.copy(), z.astype(np.int8), z.astype(np.int8), np.zeros(0), np.zeros(0), np.zeros(0))

    def __len__(self):
        return len(self.G)

    def extend(self, other: "Links"):
        for name in self.FIELDS:
            setattr(self, name, np.concatenate([getattr(self, name), getattr(other, name)]))

    def take(self, keep: np.ndarray) -> "Links":
        return Links(*(getattr(self, name)[keep] for name in self.FIELDS))


def straddles(h: Hierarchy, e, plane_of):
    """(N,) bool: does element e have vertices clearly on both sides of plane_of's plane?"""
    d = np.einsum("nkc,nc->nk", h.tri[e] - h.centroid[plane_of][:, None], h.normal[plane_of])
    tol = 1e-6 * h.size[e][:, None]
    return ((d > tol).any(axis=1)) & ((d < -tol).any(axis=1))


def _evaluate_elements(h: Hierarchy, i, j, si, sj, caster, rng):
    """Links between element patches (i, si) and (j, sj): exact contour over the larger,
    4-point quadrature over the smaller, shadow rays. Pairs whose requested sides do not
    face each other are dropped (another side pair carries their exchange)."""
    swap = h.area[i] > h.area[j]  # integrate over the smaller element, exactly over the larger
    a = np.where(swap, j, i)
    b = np.where(swap, i, j)
    side_a = np.where(swap, sj, si).astype(np.int8)
    side_b = np.where(swap, si, sj).astype(np.int8)
    ca, cb = h.centroid[a], h.centroid[b]
    na, nb = h.normal[a], h.normal[b]
    sa = 1.0 - 2.0 * side_a
    sb = 1.0 - 2.0 * side_b
    # an element across the other's plane sends to (or sees) both of its sides: its
    # quadrature points are masked to the requested side and the link is flagged
    across = straddles(h, b, a) | straddles(h, a, b)
    facing = ((np.einsum("nc,nc->n", cb - ca, na) * sa >= 0) & (np.einsum("nc,nc->n", ca - cb, nb) * sb >= 0))
    # coplanar pairs exchange nothing (both planar, same plane)
    size = np.maximum(h.size[a], h.size[b])
    tb = h.tri[b]
    off_plane = np.abs(np.einsum("nkc,nc->nk", tb - ca[:, None], na)).max(axis=1)
    live = (off_plane > 1e-9 * size) & (facing | across)
    n = len(a)
    q = len(QUAD_BARY)
    xq = np.einsum("qk,nkc->nqc", QUAD_BARY, h.tri[a])
    side_na = na * sa[:, None]
    # far pairs: the centre point alone (1-point rule, error ~ (size/distance)^2)
    ratio = size / np.maximum(np.linalg.norm(cb - ca, axis=1), 1e-300)
    far = (ratio < FAR) & ~across
    f_mean = np.zeros(n)
    dg0 = np.zeros(n)
    fi = np.flatnonzero(far & live)
    if len(fi):
        f_c = point_polygon(xq[fi, 3], side_na[fi], tb[fi])
        f_mean[fi] = f_c
        dg0[fi] = h.area[a[fi]] * f_c * ratio[fi] ** 2
    ni = np.flatnonzero(~far & live)

    def kernel(sel, xs):
        """(len(sel), m) form factors from points xs (len(sel), m, 3) of a to b; only points
        on b's requested side receive from that side."""
        m = xs.shape[1]
        f = point_polygon(xs.reshape(-1, 3), np.repeat(side_na[sel], m, axis=0),
                          np.repeat(tb[sel], m, axis=0)).reshape(-1, m)
        return f * (np.einsum("nqc,nc->nq", xs - cb[sel, None], nb[sel]) * sb[sel, None] > 0)

    if len(ni):
        # close pairs (bounding spheres nearer than a's size: walls meeting, a lamp under a
        # ceiling) exchange most of their light where they nearly touch, which 4 interior points
        # miss (a ceiling triangle beside a lamp 2 cm below it came out 5x too weak, the lamp's
        # form factors summed to 0.95 and the room baked 1.5 % dark): 16 points over a's four
        # children; their error is the 4-point rule's (against the 16, or against its centre
        # where that says more: with less refinement a block's foot baked 5 % dark)
        reach = np.linalg.norm(h.tri[a[ni]] - ca[ni, None], axis=2).max(axis=1) + \
            np.linalg.norm(tb[ni] - cb[ni, None], axis=2).max(axis=1)
        close = np.linalg.norm(cb[ni] - ca[ni], axis=1) - reach < h.size[a[ni]]
        f4 = kernel(ni, xq[ni])
        f_mean[ni] = f4.mean(axis=1)
        # quadrature error: the 4-point rule against its own centre point (the 1-point rule)
        dg0[ni] = h.area[a[ni]] * np.abs(f_mean[ni] - f4[:, 3])
        nc = ni[close]
        if len(nc):
            x16 = np.einsum("qk,njkc->njqc", QUAD_BARY, children_of(h.tri[a[nc]])).reshape(len(nc), -1, 3)
            f16 = kernel(nc, x16).mean(axis=1)
            dg0[nc] = np.maximum(dg0[nc], h.area[a[nc]] * np.abs(f16 - f_mean[nc]))
            f_mean[nc] = f16
            _thin_gaps(h, a, b, nc, sa, sb, kernel, f16, f_mean, dg0)
    g0 = h.area[a] * f_mean
    vis = np.ones(n)
    test = np.flatnonzero(g0 > 0)
    if len(test):
        # stratified random ends on both (fixed start points would see a partly hidden element
        # only from inside: a ceiling above a lamp 1 cm under it sees the room from its rim)
        targets = sample_triangles(tb[test], VIS_RAYS, rng).reshape(-1, 3)
        starts = xq[test][:, np.arange(VIS_RAYS) % q].reshape(-1, 3)
        n_start = np.repeat(na[test] * sa[test, None], VIS_RAYS, 0)
        n_target = np.repeat(nb[test] * sb[test, None], VIS_RAYS, 0)
        ok = caster.visible(starts, targets, n_start, n_target)
        vis[test] = kernel_weighted(ok, starts, targets, n_start, n_target, VIS_RAYS)
        # pairs with a large form factor get more rays, from the same start points: a visibility
        # error there moves much light (in a room of two-triangle walls, 4 rays found or missed
        # the lamp's shadow on the ceiling by seed, and the floor's level moved with it by 2.8 %;
        # rays from random starts instead shifted the kernel-weighted share by +1-3 % near a lamp)
        big = np.flatnonzero(f_mean[test] > BIG_FORM_FACTOR)
        if len(big):
            big_ids, m = test[big], VIS_RAYS + MORE_RAYS
            p_all = xq[big_ids][:, np.arange(m) % q].reshape(-1, 3)
            q_all = np.concatenate([targets.reshape(len(test), VIS_RAYS, 3)[big],
                                    sample_triangles(tb[big_ids], MORE_RAYS, rng)], 1).reshape(-1, 3)
            np_all = np.repeat(na[big_ids] * sa[big_ids, None], m, 0)
            nq_all = np.repeat(nb[big_ids] * sb[big_ids, None], m, 0)
            extra = (np.arange(len(p_all)) % m) >= VIS_RAYS
            ok_all = np.empty(len(p_all), dtype=bool)
            ok_all[~extra] = np.asarray(ok).reshape(len(test), VIS_RAYS)[big].ravel()
            ok_all[extra] = caster.visible(p_all[extra], q_all[extra], np_all[extra], nq_all[extra])
            vis[big_ids] = kernel_weighted(ok_all, p_all, q_all, np_all, nq_all, m)
    partial = (vis > 0) & (vis < 1)
    G = g0 * vis
    # constant elements misrepresent a close, strong transfer (corners): the error of the
    # piecewise-constant basis grows like (size / distance)^2 times the transfer itself
    small_ratio = h.size[a] / np.maximum(np.linalg.norm(cb - ca, axis=1), 1e-300)
    unsure = np.minimum(dg0 * vis + g0 * partial * 0.5 + G * across, G)
    dG = unsure + G * np.minimum(small_ratio, 1.0) ** 2
    si_out = np.where(swap, side_b, side_a)
    sj_out = np.where(swap, side_a, side_b)
    keep = g0 > 0
    return Links(i[keep], j[keep], si_out[keep], sj_out[keep], G[keep], dG[keep], unsure[keep])


def _thin_gaps(h: Hierarchy, a, b, nc, sa, sb, kernel, f16, f_mean, dg0):
    """Close pairs across a thin gap (nearly parallel, a at least 4 gaps wide: a lamp 1 cm under a
    ceiling); f_mean and dg0 (indexed by pair) are updated in place. The kernel steps from ~1 to
    ~0 across about a gap, so 16 points over an a several gaps wide gave the lamp's back 0.36-1.4
    of its form factors, and the white room (rho 0.97) baked 2 % dark. Pairs each wholly in front
    of the other get the exact unoccluded throughput (formfactor.triangle_pair); the rest 64 or
    256 points over a, 1-4 gaps apart, where a is at most 32 gaps wide."""
    na, nb, ca, cb = h.normal[a[nc]], h.normal[b[nc]], h.centroid[a[nc]], h.centroid[b[nc]]
    gap = np.abs(np.einsum("nc,nc->n", ca - cb, nb))
    size = h.size[a[nc]]
    levels = np.ceil(np.log2(size / np.maximum(gap, 1e-300)))
    thin = (np.abs(np.einsum("nc,nc->n", na, nb)) > GAP_COS) & (levels >= 2)
    ta, tb = h.tri[a[nc]], h.tri[b[nc]]
    tol = 1e-9 * np.maximum(size, h.size[b[nc]])[:, None]
    front = ((np.einsum("nkc,nc->nk", tb - ca[:, None], na) * sa[nc, None] > tol).all(axis=1)
             & (np.einsum("nkc,nc->nk", ta - cb[:, None], nb) * sb[nc, None] > tol).all(axis=1))
    exact = np.flatnonzero(thin & front)
    if len(exact):
        # (a form factor is at most 1 either way; a 1e4:1 sliver under a ceiling is within 3e-10)
        g = np.minimum(triangle_pair(ta[exact], tb[exact]), np.minimum(h.area[a[nc[exact]]], h.area[b[nc[exact]]]))
        f_mean[nc[exact]] = g / h.area[a[nc[exact]]]
        dg0[nc[exact]] = EXACT_ERROR * h.area[a[nc[exact]]]
    # the other thin pairs: the dense rule, where it can step across the gap (finer gaps keep the
    # 16 points; before the exact rule, dense points for the Cornell box's lamp 1 mm under its
    # ceiling doubled the linking's time)
    dense = np.where(thin & ~front & (levels <= GAP_LEVELS + 1), np.minimum(levels, GAP_LEVELS), 0)
    for lv in range(3, GAP_LEVELS + 1):
        sel = np.flatnonzero(dense == lv)
        if not len(sel):
            continue
        tri = ta[sel]
        for _ in range(lv - 1):
            tri = children_of(tri).reshape(-1, 3, 3)
        f = kernel(nc[sel], np.einsum("qk,nkc->nqc", QUAD_BARY, tri).reshape(len(sel), -1, 3)).mean(axis=1)
        # the error of a rule 2-4x finer than the 16 points: a quarter of their difference
        dg0[nc[sel]] = 0.25 * h.area[a[nc[sel]]] * np.abs(f - f16[sel])
        f_mean[nc[sel]] = f


def kernel_weighted(ok, p, q, n_p, n_q, per):
    """(N,) visible share of each pair's `per` rays p -> q (N * per, 3 each, normals facing each
    other), each ray weighted by the kernel cos cos / r^2 at its ends: the ratio estimate of
    (integral of V K) / (integral of K), the G a link needs. The plain share of rays is biased
    where visibility follows the kernel: through the slit beside a lamp 1 cm under a ceiling,
    the rays that pass leave at grazing angles and the plain share was 1.8-2.5x too high."""
    seen = np.ascontiguousarray(ok, dtype=bool).reshape(-1, per)
    share = (seen.view(np.uint8) @ np.ones(per, np.uint16)) / per  # 2.5x faster than seen.mean(axis=1)
    part = np.flatnonzero((share > 0) & (share < 1))  # all or none seen: the weights change nothing
    if len(part):
        rays = (part[:, None] * per + np.arange(per)).ravel()
        d = q[rays] - p[rays]
        r2 = np.maximum(np.einsum("nc,nc->n", d, d), 1e-300)
        k = (np.maximum(np.einsum("nc,nc->n", d, n_p[rays]), 0) * np.maximum(-np.einsum("nc,nc->n", d, n_q[rays]), 0)
             / (r2 * r2)).reshape(-1, per)
        total = k.sum(axis=1)
        share[part] = np.where(total > 0, (k * seen[part]).sum(axis=1) / np.maximum(total, 1e-300), share[part])
    return share


def _cluster_visibility(h: Hierarchy, cl: Clusters, i, si, j, sj, caster, rng, strata) -> np.ndarray:
    """(N,) share of shadow rays that pass between the ends, one ray per stratum given (of
    CLUSTER_RAYS strata along each end's members)."""
    if len(i) == 0:
        return np.ones(0)
    pa, na = sample_ends(h, cl, i, si, CLUSTER_RAYS, rng, strata)
    # pair strata from opposite ends of the two orders
    pb, nb = sample_ends(h, cl, j, sj, CLUSTER_RAYS, rng, CLUSTER_RAYS - 1 - np.asarray(strata))
    pa, pb, na, nb = (x.reshape(-1, 3) for x in (pa, pb, na, nb))
    return kernel_weighted(caster.visible(pa, pb, na, nb), pa, pb, na, nb, len(strata))


def _evaluate_clusters(h: Hierarchy, cl: Clusters, i, j, si, sj, caster, rng, partial_out=None, approx=None,
                       loose=None):
    """Links with a cluster end: the cluster formula, shadow rays between random members.

    With `partial_out` (a list), partly visible pairs are not linked: their indices into the
    input go to the list instead, for the caller to split (first links must not leak), except
    the pairs `loose` marks (bool, per input pair), which are linked as they are after the
    few rays that the pretest casts (their error bound holds whatever the visibility).
    Without it, every pair gets one ray per stratum (CLUSTER_RAYS).
    `approx`: approximate()'s result for these pairs, when the caller has it already.
    """
    _, rel, excluded, _, blind, _ = approximate(h, cl, i, si, j, sj) if approx is None else approx
    live = np.flatnonzero(~excluded)
    i, j, si, sj, rel, blind = i[live], j[live], si[live], sj[live], rel[live], blind[live]
    g0 = second_order_throughput(h, cl, i, si, j, sj)
    if partial_out is None:
        vis = _cluster_visibility(h, cl, i, si, j, sj, caster, rng, np.arange(CLUSTER_RAYS))
        rays = np.full(len(i), CLUSTER_RAYS)
    else:
        # a few strata first: a pair they already find partly visible is split without the
        # rest (the same decision as with all the rays: 63 % of the first pairs tested at 8
        # rooms were split)
        vis = _cluster_visibility(h, cl, i, si, j, sj, caster, rng, PRETEST_STRATA)
        more_rays = (vis == 0) | (vis == 1)
        if loose is not None:
            more_rays &= ~loose[live]
        rest = np.flatnonzero(more_rays)
        more = _cluster_visibility(h, cl, i[rest], si[rest], j[rest], sj[rest], caster, rng, _PRETEST_REST)
        vis[rest] = (len(PRETEST_STRATA) * vis[rest] + len(_PRETEST_REST) * more) / CLUSTER_RAYS
        rays = np.where(more_rays, CLUSTER_RAYS, len(PRETEST_STRATA))
    partial = (vis > 0) & (vis < 1)
    G = g0 * vis
    # members hidden from the other end would still get their area's share of the flux
    # (clusters spread it per area): a partly visible cluster link is wrong by up to g0
    # no ray of n getting through still leaves a visible share of about 1 / (n + 1) possible (a
    # slit: a ceiling over a lamp 1 cm under it sends ~10 % of its light out past the rim, which
    # rays between random members rarely find): hidden cluster links keep that as their error,
    # so refinement looks again where it matters (element links, far more numerous, do not)
    dG = G * rel + g0 * partial + blind + g0 * (vis == 0) / (rays + 1)
    ok = np.ones(len(G), dtype=bool)
    if partial_out is not None:
        split = partial if loose is None else partial & ~loose[live]
        partial_out.extend([live[split], int((partial & ~split).sum())])  # and how many were spared
        ok = ~split
    return Links(i[ok], j[ok], si[ok].astype(np.int8), sj[ok].astype(np.int8), G[ok], dG[ok],
                 np.minimum(dG, G)[ok])


def concat(parts) -> Links:
    if not parts:
        return Links.empty()
    return Links(*(np.concatenate([getattr(p, k) for p in parts]) for k in Links.FIELDS))


def evaluate(h: Hierarchy, cl: Clusters, i, j, si, sj, caster, rng, reporter=None) -> Links:
    """Links for the pairs of ends (i, si)-(j, sj); ends < 0 are clusters."""
    def chunk(k, span, gen):
        sl = slice(*span)
        ii, jj, ssi, ssj = i[sl], j[sl], si[sl], sj[sl]
        el = (ii >= 0) & (jj >= 0)
        parts = []
        if el.any():
            parts.append(_evaluate_elements(h, ii[el], jj[el], ssi[el], ssj[el], caster, gen))
        if (~el).any():
            parts.append(_evaluate_clusters(h, cl, ii[~el], jj[~el], ssi[~el], ssj[~el], caster, gen))
        if reporter is not None:
            reporter.check()
        return concat(parts)

    return concat(map_chunks(chunk, spans(len(i), PAIR_CHUNK), rng, caster.threads))


def _as_ends(x):
    """Cluster-tree ends (-1 - cluster, or root patch 2t + side) -> (link end, side)."""
    return np.where(x < 0, x, x // 2), np.where(x < 0, 0, x % 2).astype(np.int8)


@dataclass
class Relevance:
    """How much a pair of link ends can matter to the detectors, from a coarse dual solve.

    Per end (root patch 2 t + side, then cluster c at 2 roots + c) the most any member patch
    has of reflectance x importance per area (`weight`) and of radiosity (`radiosity`). A
    pair's transfer error is at most its unoccluded throughput bound times the larger of
    weight_a radiosity_b and weight_b radiosity_a; below `threshold` (the detector response's
    share the caller grants one pair) the pair is linked as it is, however coarse.
    """
    weight: np.ndarray
    radiosity: np.ndarray
    threshold: float
    n_patches: int
    loose_links: int = 0  # pairs linked as they are because of this
    coarse_links: int = 0  # links of the coarse solve it came from

    @classmethod
    def of_patches(cls, cl: Clusters, weight, radiosity, threshold):
        """From per root patch values: clusters take their members' largest."""
        def up(x):
            top = np.zeros(len(cl))
            np.maximum.at(top, cl.cluster_of, x[cl.member_of])
            return np.concatenate([x, top])
        return cls(up(weight), up(radiosity), float(threshold), len(weight))

    def bound(self, ea, sa, eb, sb, throughput):
        a = np.where(ea >= 0, 2 * ea + sa, self.n_patches - 1 - ea)
        b = np.where(eb >= 0, 2 * eb + sb, self.n_patches - 1 - eb)
        return throughput * np.maximum(self.weight[a] * self.radiosity[b], self.weight[b] * self.radiosity[a])


def _link_or_split(h: Hierarchy, cl: Clusters, ea, sa, eb, sb, caster, rng, split_partial: bool, reporter=None,
                   relevance: Relevance | None = None, admissible_ratio: float | None = None):
    """Pairs with a cluster end, in chunks (a round holds millions, and 16 shadow rays per
    pair made the temporaries, not the links, the bake's peak memory): admissible pairs are
    linked, and partly visible ones too unless ``split_partial``; with ``relevance``, so are
    pairs whose error cannot matter to the detectors. Returns (links, indices of the pairs to
    split, how many pairs relevance let through that would have been split)."""
    def chunk(k, span, gen):
        s, e = span
        approx = approximate(h, cl, ea[s:e], sa[s:e], eb[s:e], sb[s:e], admissible_ratio)
        excluded, admissible = approx[2], approx[3]
        loose = np.zeros(e - s, dtype=bool)
        if relevance is not None:
            loose = ~excluded & (relevance.bound(ea[s:e], sa[s:e], eb[s:e], sb[s:e], approx[5])
                                 <= relevance.threshold)
        ok_local = np.flatnonzero(~excluded & (admissible | loose))
        ok = s + ok_local
        split = [s + np.flatnonzero(~excluded & ~admissible & ~loose)]
        linked, hidden = Links.empty(), None
        if len(ok):
            hidden = [] if split_partial else None
            linked = _evaluate_clusters(h, cl, ea[ok], eb[ok], sa[ok], sb[ok], caster, gen, hidden,
                                        tuple(x[ok_local] for x in approx), loose[ok_local])
            if hidden:
                split.append(ok[hidden[0]])
        if reporter is not None:
            reporter.check()
        # loose pairs the geometry alone would have split: not admissible, or partly visible
        spared = int((loose & ~excluded & ~admissible).sum()) + (hidden[1] if hidden else 0)
        return linked, np.concatenate(split), spared

    done = map_chunks(chunk, spans(len(ea), PAIR_CHUNK), rng, caster.threads)
    split = np.sort(np.concatenate([x[1] for x in done])) if done else np.zeros(0, np.int64)
    return concat([x[0] for x in done]), split, sum(x[2] for x in done)


def initial_links(h: Hierarchy, cl: Clusters, caster, rng, reporter=None, on_progress=None,
                  max_links: int | None = None, split_partial: bool = True,
                  relevance: Relevance | None = None, admissible_ratio: float | None = None) -> tuple[Links, bool]:
    """Links from the top of the cluster tree down to pairs the cluster formula can hold.

    Every pair of member patches is covered exactly once: a pair of ends is linked when it
    is admissible (far and facing), dropped when it cannot exchange light, and otherwise
    replaced by the pairs of the larger end's children; a cluster's own interior becomes the
    pairs (and interiors) of its two children. Pairs of input-triangle patches get exact links.

    Once splitting would pass ``max_links``, pairs are linked where they are (cluster formula,
    partial visibility and a large error estimate that refinement can act on); only cluster
    interiors are still opened, which adds at most one link per cluster. So are partly visible
    pairs without ``split_partial`` (then tested with one shadow ray per stratum), and pairs
    whose error ``relevance`` bounds below its threshold. Returns (links, whether the budget
    stopped the splitting).
    """
    top = cl.top
    k = len(top)
    a_idx, b_idx = np.triu_indices(k, 1)
    pa, pb = top[a_idx], top[b_idx]
    inside = top[top < 0]  # clusters whose interior still needs linking
    parts = []
    rounds = 0
    made = 0
    full = False
    while len(pa) or len(inside):
        rounds += 1
        # interiors: the children's pair, and their own interiors
        c = -1 - inside
        pa = np.concatenate([pa, cl.child_a[c]])
        pb = np.concatenate([pb, cl.child_b[c]])
        kids = np.concatenate([cl.child_a[c], cl.child_b[c]])
        inside = kids[kids < 0]
        ea, sa = _as_ends(pa)
        eb, sb = _as_ends(pb)
        el = (ea >= 0) & (eb >= 0)
        if el.any():
            parts.append(evaluate(h, cl, ea[el], eb[el], sa[el], sb[el], caster, rng, reporter))
            made += len(parts[-1])
        m = np.flatnonzero(~el)
        ea, sa, eb, sb, pa, pb = ea[m], sa[m], eb[m], sb[m], pa[m], pb[m]
        linked, split, spared = _link_or_split(h, cl, ea, sa, eb, sb, caster, rng, split_partial and not full,
                                               reporter, relevance, admissible_ratio)
        if relevance is not None:
            relevance.loose_links += spared
        parts.append(linked)
        made += len(linked)
        # each split pair becomes two or more: past the budget, link them as they are
        full = full or (max_links is not None and made + 2 * len(split) > max_links)
        if full and len(split):
            parts.append(evaluate(h, cl, ea[split], eb[split], sa[split], sb[split], caster, rng, reporter))
            made += len(parts[-1])
            split = split[:0]
        pa, pb, ea, eb = pa[split], pb[split], ea[split], eb[split]
        # open the larger end (a cluster; a patch is opened only through its partner)
        size_a, size_b = end_size(h, cl, ea), end_size(h, cl, eb)
        open_a = (pa < 0) & ((size_a >= size_b) | (pb >= 0))
        opened = np.where(open_a, pa, pb)
        other = np.where(open_a, pb, pa)
        oc = -1 - opened
        pa = np.concatenate([cl.child_a[oc], cl.child_b[oc]])
        pb = np.concatenate([other, other])
        if reporter is not None:
            reporter.check()
        if on_progress is not None:
            on_progress(min(1.0, rounds / 40))
    return concat(parts), full


def link_errors(links: Links, pi, pj, rho_node, psi_density, b_node):
    """(L,) importance-weighted error of each link: the larger of its two directions.

    pi, pj: the links' node ids (Transport.pi / pj); rho_node, psi_density, b_node:
    (nodes, C) reflectance, importance per area and radiosity of every node (element
    side or cluster). A link's contribution to the detector response is
    rho_i * (Psi_i / A_i) * G_ij * B_j; its error uses dG instead of G.
    """
    e_ij = (rho_node[pi] * psi_density[pi] * b_node[pj]).mean(axis=1)
    e_ji = (rho_node[pj] * psi_density[pj] * b_node[pi]).mean(axis=1)
    return links.dG * np.maximum(e_ij, e_ji)


def split_plan(h: Hierarchy, cl: Clusters, links: Links, chosen: np.ndarray, total_area):
    """Which end of each chosen link refinement opens: (can (len(chosen),) bool, split_i bool).

    Links whose ends cannot be split (elements at the minimum size) have can = False.
    """
    i, j = links.i[chosen], links.j[chosen]
    el = (i >= 0) & (j >= 0)
    ie, je = np.maximum(i, 0), np.maximum(j, 0)
    splittable_i = (i >= 0) & (h.area[ie] > MIN_RELATIVE_AREA * total_area) & (h.level[ie] < MAX_DEPTH)
    splittable_j = (j >= 0) & (h.area[je] > MIN_RELATIVE_AREA * total_area) & (h.level[je] < MAX_DEPTH)
    # element pairs: split the smaller element (the receiver quadrature runs over it and the
    # contour is exact over the larger, so that is where the error lives) -- unless one lies
    # across the other's plane (split that one) or the larger is partly hidden (split the larger)
    across_i, across_j = straddles(h, ie, je), straddles(h, je, ie)
    g0_share = links.G[chosen] / np.maximum(links.dG[chosen], 1e-300)
    larger_i = h.area[ie] >= h.area[je]
    split_i_el = np.where(across_i != across_j, across_i, np.where(g0_share < 1.0, larger_i, ~larger_i))
    # with a cluster end: open the larger end; an element end only if it can be split
    size_i, size_j = end_size(h, cl, i), end_size(h, cl, j)
    j_locked = (j >= 0) & ~splittable_j
    split_i_cl = np.where(i < 0, (size_i >= size_j) | j_locked, splittable_i & (size_i > size_j))
    split_i = np.where(el, split_i_el, split_i_cl)
    can = np.where(split_i, (i < 0) | splittable_i, (j < 0) | splittable_j)
    return can, split_i


def new_elements(h: Hierarchy, links: Links, chosen: np.ndarray, can, split_i) -> np.ndarray:
    """(len(chosen),) the leaf each chosen link's refinement would give children, -1 for none
    (a cluster end, an element split before, or a link that cannot be refined)."""
    opened = np.where(split_i, links.i[chosen], links.j[chosen])
    fresh = can & (opened >= 0)
    fresh[fresh] = h.child[opened[fresh]] < 0
    return np.where(fresh, opened, -1)


def refine(h: Hierarchy, cl: Clusters, links: Links, chosen: np.ndarray, caster, rng, total_area,
           reporter=None, plan=None):
    """Replace the chosen links by links to the children of one of their ends (split_plan;
    ``plan``: its result for these links, when the caller has it already).

    Returns (new Links, kept mask over the old links, ids of newly split elements).
    Links whose ends cannot be split (elements at the minimum size) stay as they are.
    """
    can, split_i = split_plan(h, cl, links, chosen, total_area) if plan is None else plan
    chosen, split_i = chosen[can], split_i[can]
    i, j = links.i[chosen], links.j[chosen]
    si, sj = links.si[chosen], links.sj[chosen]
    keep = np.ones(len(links), dtype=bool)
    keep[chosen] = False
    opened = np.where(split_i, i, j)
    opened_side = np.where(split_i, si, sj)
    other = np.where(split_i, j, i)
    other_side = np.where(split_i, sj, si)
    before = len(h)
    # elements: four children on the same side
    e = np.flatnonzero(opened >= 0)
    uniq = np.unique(opened[e])
    kids = h.subdivide(uniq)[np.searchsorted(uniq, opened[e])] if len(e) else np.zeros((0, 4), np.int64)
    # clusters: their two children (clusters or input-triangle patches)
    c = np.flatnonzero(opened < 0)
    cid = -1 - opened[c]
    ka, sa = _as_ends(cl.child_a[cid])
    kb, sb = _as_ends(cl.child_b[cid])
    new_open = np.concatenate([kids.ravel(), ka, kb])
    new_open_side = np.concatenate([np.repeat(opened_side[e], 4), sa, sb]).astype(np.int8)
    new_other = np.concatenate([np.repeat(other[e], 4), other[c], other[c]])
    new_other_side = np.concatenate([np.repeat(other_side[e], 4), other_side[c], other_side[c]]).astype(np.int8)
    new_split_i = np.concatenate([np.repeat(split_i[e], 4), split_i[c], split_i[c]])
    ni = np.where(new_split_i, new_open, new_other)
    nj = np.where(new_split_i, new_other, new_open)
    nsi = np.where(new_split_i, new_open_side, new_other_side).astype(np.int8)
    nsj = np.where(new_split_i, new_other_side, new_open_side).astype(np.int8)
    new = evaluate(h, cl, ni, nj, nsi, nsj, caster, rng, reporter)
    return new, keep, np.arange(before, len(h))
