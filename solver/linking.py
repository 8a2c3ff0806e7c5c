"""Links between elements (Hanrahan 91) and the refinement oracle (Smits 92).

A link joins two patches (element, side) in both directions at once and stores
their symmetric throughput G = A_i F_ij = A_j F_ji (m^2), so the transport
operator keeps reciprocity exactly: that makes the system symmetric (see
solve.py) and the radiosity and importance solutions exact adjoints.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .formfactor import point_polygon
from .hierarchy import QUAD_BARY, Hierarchy

PAIR_CHUNK = 1 << 15
VIS_RAYS = 4
FAR = 0.25  # size / distance below which a link uses the 1-point rule
MAX_DEPTH = 6  # levels below an input triangle (edges 1/64 of its own)
MIN_RELATIVE_AREA = 1e-7  # elements below this share of the scene's area are not split


@dataclass
class Links:
    i: np.ndarray  # (L,) element ids
    j: np.ndarray
    si: np.ndarray  # (L,) side of i facing j (0 front, 1 back)
    sj: np.ndarray
    G: np.ndarray  # (L,) throughput with visibility, m^2
    dG: np.ndarray  # (L,) error estimate of G, m^2

    @classmethod
    def empty(cls):
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z.copy(), z.astype(np.int8), z.astype(np.int8), np.zeros(0), np.zeros(0))

    def __len__(self):
        return len(self.G)

    def extend(self, other: "Links"):
        for name in ("i", "j", "si", "sj", "G", "dG"):
            setattr(self, name, np.concatenate([getattr(self, name), getattr(other, name)]))

    def take(self, keep: np.ndarray) -> "Links":
        return Links(self.i[keep], self.j[keep], self.si[keep], self.sj[keep], self.G[keep], self.dG[keep])


def straddles(h: Hierarchy, e, plane_of):
    """(N,) bool: does element e have vertices clearly on both sides of plane_of's plane?"""
    d = np.einsum("nkc,nc->nk", h.tri[e] - h.centroid[plane_of][:, None], h.normal[plane_of])
    tol = 1e-6 * h.size[e][:, None]
    return ((d > tol).any(axis=1)) & ((d < -tol).any(axis=1))


def _evaluate_chunk(h: Hierarchy, i, j, caster, rng):
    swap = h.area[i] > h.area[j]  # integrate over the smaller element, exactly over the larger
    a = np.where(swap, j, i)
    b = np.where(swap, i, j)
    ca, cb = h.centroid[a], h.centroid[b]
    na, nb = h.normal[a], h.normal[b]
    sa = np.where(np.einsum("nc,nc->n", cb - ca, na) >= 0, 1.0, -1.0)
    sb = np.where(np.einsum("nc,nc->n", ca - cb, nb) >= 0, 1.0, -1.0)
    tb = h.tri[b]
    # coplanar pairs exchange nothing (both planar, same plane)
    size = np.maximum(h.size[a], h.size[b])
    off_plane = np.abs(np.einsum("nkc,nc->nk", tb - ca[:, None], na)).max(axis=1)
    live = off_plane > 1e-9 * size
    n = len(a)
    q = len(QUAD_BARY)
    xq = np.einsum("qk,nkc->nqc", QUAD_BARY, h.tri[a])
    side_na = na * sa[:, None]
    # far pairs: the centre point alone (1-point rule, error ~ (size/distance)^2)
    ratio = size / np.maximum(np.linalg.norm(cb - ca, axis=1), 1e-300)
    far = ratio < FAR
    f_mean = np.zeros(n)
    dg0 = np.zeros(n)
    fi = np.flatnonzero(far & live)
    if len(fi):
        f_c = point_polygon(xq[fi, 3], side_na[fi], tb[fi])
        f_mean[fi] = f_c
        dg0[fi] = h.area[a[fi]] * f_c * ratio[fi] ** 2
    ni = np.flatnonzero(~far & live)
    if len(ni):
        f = point_polygon(xq[ni].reshape(-1, 3), np.repeat(side_na[ni], q, axis=0),
                          np.repeat(tb[ni], q, axis=0)).reshape(-1, q)
        f_mean[ni] = f.mean(axis=1)
        # quadrature error: the 4-point rule against its own centre point (the 1-point rule)
        dg0[ni] = h.area[a[ni]] * np.abs(f_mean[ni] - f[:, 3])
    g0 = h.area[a] * f_mean
    vis = np.ones(n)
    test = np.flatnonzero(g0 > 0)
    if len(test):
        from .hierarchy import sample_triangles

        targets = sample_triangles(tb[test], VIS_RAYS, rng)
        starts = xq[test][:, np.arange(VIS_RAYS) % q]
        ok = caster.visible(starts.reshape(-1, 3), targets.reshape(-1, 3),
                            np.repeat(na[test] * sa[test, None], VIS_RAYS, 0),
                            np.repeat(nb[test] * sb[test, None], VIS_RAYS, 0))
        vis[test] = ok.reshape(-1, VIS_RAYS).mean(axis=1)
    partial = (vis > 0) & (vis < 1)
    G = g0 * vis
    # an element across the other's plane sends to (or sees) both of its sides, which one
    # link cannot hold: flag it with its whole throughput so refinement splits it
    across = straddles(h, b, a) | straddles(h, a, b)
    # constant elements misrepresent a close, strong transfer (corners): the error of the
    # piecewise-constant basis grows like (size / distance)^2 times the transfer itself
    small_ratio = h.size[a] / np.maximum(np.linalg.norm(cb - ca, axis=1), 1e-300)
    dG = dg0 * vis + g0 * partial * 0.5 + G * across + G * np.minimum(small_ratio, 1.0) ** 2
    side_a = (sa < 0).astype(np.int8)
    side_b = (sb < 0).astype(np.int8)
    si = np.where(swap, side_b, side_a)
    sj = np.where(swap, side_a, side_b)
    keep = g0 > 0
    return Links(i[keep], j[keep], si[keep], sj[keep], G[keep], dG[keep])


def concat(parts) -> Links:
    if not parts:
        return Links.empty()
    return Links(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("i", "j", "si", "sj", "G", "dG")))


def evaluate(h: Hierarchy, i: np.ndarray, j: np.ndarray, caster, rng, reporter=None) -> Links:
    parts = []
    for s in range(0, len(i), PAIR_CHUNK):
        parts.append(_evaluate_chunk(h, i[s:s + PAIR_CHUNK], j[s:s + PAIR_CHUNK], caster, rng))
        if reporter is not None:
            reporter.check()
    return concat(parts)


def initial_links(h: Hierarchy, caster, rng, reporter=None, on_progress=None) -> Links:
    """Every pair of input triangles (i < j), streamed in row blocks; O(k^2), see clustering."""
    n = h.n_roots
    parts = []
    rows_per_block = max(1, PAIR_CHUNK // max(n, 1))
    for r0 in range(0, n, rows_per_block):
        rows = np.arange(r0, min(n, r0 + rows_per_block))
        i = np.repeat(rows, n)
        j = np.tile(np.arange(n), len(rows))
        keep = j > i
        parts.append(evaluate(h, i[keep], j[keep], caster, rng, reporter))
        if on_progress is not None:
            on_progress(min(1.0, (r0 + len(rows)) * (2 * n - r0 - len(rows)) / max(n * n, 1)))
    return concat(parts)


def link_errors(links: Links, rho_node, psi_density, b_node):
    """(L,) importance-weighted error of each link: the larger of its two directions.

    rho_node, psi_density, b_node: (patches, C) reflectance, importance per area and
    radiosity of every patch (element side). A link's contribution to the detector
    response is rho_i * (Psi_i / A_i) * G_ij * B_j; its error uses dG instead of G.
    """
    pi = 2 * links.i + links.si
    pj = 2 * links.j + links.sj
    e_ij = (rho_node[pi] * psi_density[pi] * b_node[pj]).mean(axis=1)
    e_ji = (rho_node[pj] * psi_density[pj] * b_node[pi]).mean(axis=1)
    return links.dG * np.maximum(e_ij, e_ji)


def refine(h: Hierarchy, links: Links, chosen: np.ndarray, caster, rng, total_area, reporter=None):
    """Replace the chosen links by links to the children of one of their elements.

    Returns (new Links, kept mask over the old links, ids of newly split elements).
    Links whose elements are both at the minimum size stay as they are.
    """
    i, j = links.i[chosen], links.j[chosen]
    # split the smaller element: the receiver quadrature runs over it and the contour is exact
    # over the larger, so that is where the error lives -- unless one lies across the other's
    # plane (split that one) or the larger is partly hidden (split the larger)
    across_i, across_j = straddles(h, i, j), straddles(h, j, i)
    g0_share = links.G[chosen] / np.maximum(links.dG[chosen], 1e-300)
    larger_i = h.area[i] >= h.area[j]
    split_i = np.where(across_i != across_j, across_i, np.where(g0_share < 1.0, larger_i, ~larger_i))
    big = np.where(split_i, i, j)
    ok = (h.area[big] > MIN_RELATIVE_AREA * total_area) & (h.level[big] < MAX_DEPTH)
    chosen, i, j, split_i, big = chosen[ok], i[ok], j[ok], split_i[ok], big[ok]
    keep = np.ones(len(links), dtype=bool)
    keep[chosen] = False
    before = len(h)
    uniq = np.unique(big)
    kids_per_link = h.subdivide(uniq)[np.searchsorted(uniq, big)]  # (n, 4)
    other = np.where(split_i, j, i)
    ni = np.where(split_i[:, None], kids_per_link, other[:, None]).ravel()
    nj = np.where(split_i[:, None], other[:, None], kids_per_link).ravel()
    new = evaluate(h, ni, nj, caster, rng, reporter)
    return new, keep, np.arange(before, len(h))
