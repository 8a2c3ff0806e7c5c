"""Cut input triangles along the outlines of geometry that touches them.

Where a block stands on the floor or a lamp hangs a millimetre under the ceiling, a floor
(ceiling) triangle is partly covered: the covered part is dark (or lit only by the lamp's
back) while the rest sees the room. An element straddling the outline averages the two, and
a point beside the contact gathers most of its light from that element: the feet of the
Cornell blocks baked 60 % dark. Refinement cannot help (at any depth some element straddles),
so the outlines become edges before the hierarchy is built: each triangle is cut along the
lines of the boundary and fold edges of other surfaces that lie on it (within a small gap)
and cross its interior. A cut that was not needed only refines the mesh, so the test can be
generous.

Two faces in one plane over the same area (z-fighting in a render) are one surface: cut along
each other's outlines, the pieces of the less bright (else the later) one that lie on the other
stand down, and points on them bake on the other.

Triangles that are cut keep their index for their first piece; the other pieces are
appended, each with its parent and its corners' barycentrics in the parent.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .hierarchy import barycentric

CONTACT_GAP = 0.01  # an edge lies on a triangle within this share of the scene diagonal ...
CONTACT_SIZE = 0.5  # ... and of the triangle's size (0.2 missed a lamp 5 cm under 25 cm ceiling cells: +3 %)
FOLD_COS = 0.999  # an edge between faces turning more than this bounds a flat piece
MIN_CUT = 1e-3  # of the triangle's size: no piece thinner than this is cut off
COINCIDENT = 1e-5  # of the diagonal (and 1e-3 of the piece's size): two faces this close are one
MAX_CELLS = 20_000_000  # triangle-cell pairs in the broad phase before the grid gets coarser


@dataclass
class Split:
    vertices: np.ndarray  # (V', 3): the input vertices, then the pieces' corners
    triangles: np.ndarray  # (T', 3): input triangles (a cut one replaced by its first piece), then the rest
    parent: np.ndarray  # (T',) input triangle of each piece
    bary: np.ndarray  # (T', 3, 3) barycentrics of each piece's corners in its parent
    input_triangles: np.ndarray  # (T, 3)
    input_usable: np.ndarray  # (T,) bool
    cut: np.ndarray  # (T,) bool: input triangles that were cut
    cover: np.ndarray  # (T',) the piece that stands for this one where two coincide, else -1
    edges: tuple = ()  # (parent (E,), ends (E, 3), (E, 3), height (E,)): the cut polygons' edges
    # before fanning, and how far the outline that made each stands off the face (inf: none did)

    def extend(self, per_input: np.ndarray) -> np.ndarray:
        """Per-input-triangle values (T, ...) -> per-piece values (T', ...)."""
        return np.asarray(per_input)[self.parent]

    def pieces_of(self, tri_ids: np.ndarray) -> np.ndarray:
        """All piece indices of the input triangles tri_ids, in their order, then the extra pieces."""
        tri_ids = np.asarray(tri_ids, dtype=np.int64)
        n = len(self.input_triangles)
        mine = np.zeros(n, dtype=bool)
        mine[tri_ids[(tri_ids >= 0) & (tri_ids < n)]] = True
        extra = n + np.flatnonzero(mine[self.parent[n:]])
        return np.concatenate([tri_ids, extra])

    def locate(self, tri_ids: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """(P,) the piece of input triangle tri_ids (P,) that holds each point (-1 stays -1)."""
        tri_ids = np.asarray(tri_ids, dtype=np.int64).copy()
        n = len(self.input_triangles)
        ok = (tri_ids >= 0) & (tri_ids < n)
        moving = np.flatnonzero(ok & self.cut[np.clip(tri_ids, 0, n - 1)])
        if not len(moving):
            return tri_ids
        extra_parent = self.parent[n:]
        order = np.argsort(extra_parent, kind="stable")
        start = np.searchsorted(extra_parent[order], tri_ids[moving])
        count = np.searchsorted(extra_parent[order], tri_ids[moving], side="right") - start
        # each point against its triangle's first piece and every appended one
        reps = 1 + count
        pid = np.repeat(moving, reps)
        offs = np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps)
        cand = np.where(offs == 0, tri_ids[pid], n + order[np.repeat(start, reps) + np.maximum(offs - 1, 0)])
        bc = barycentric(self.vertices[self.triangles[cand]], np.asarray(positions, dtype=np.float64)[pid])
        score = bc.min(axis=1)
        best = np.lexsort((-score, pid))
        lead = np.concatenate([[True], pid[best][1:] != pid[best][:-1]])
        tri_ids[pid[best][lead]] = cand[best][lead]
        return tri_ids

    def settle(self, pieces: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """(P,) points on pieces another stands for move to the covering surface's piece that
        holds them (best barycentric among the pieces of the input triangles covering theirs)."""
        pieces = np.asarray(pieces, dtype=np.int64).copy()
        ok = pieces >= 0
        moving = np.flatnonzero(ok & (self.cover[np.maximum(pieces, 0)] >= 0))
        if not len(moving):
            return pieces
        positions = np.asarray(positions, dtype=np.float64)
        covered = np.flatnonzero(self.cover >= 0)
        for par in np.unique(self.parent[pieces[moving]]):
            pts = moving[self.parent[pieces[moving]] == par]
            mine = covered[self.parent[covered] == par]
            cand = np.flatnonzero(np.isin(self.parent, np.unique(self.parent[self.cover[mine]])) & (self.cover < 0))
            bc = barycentric(np.repeat(self.vertices[self.triangles[cand]][None], len(pts), 0).reshape(-1, 3, 3),
                             np.repeat(positions[pts], len(cand), 0)).reshape(len(pts), len(cand), 3)
            pieces[pts] = cand[bc.min(axis=2).argmax(axis=1)]
        return pieces

    def place(self, tri_ids: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """(P,) the piece that bakes each point given on input triangle tri_ids (locate, then settle)."""
        return self.settle(self.locate(tri_ids, positions), positions)

    def cut_lines(self):
        """The lines the cuts run along: (input triangle (S,), barycentrics of both ends in it
        (S, 3) each, height (S,) of the outline above the face), one per piece edge inside its
        parent (an edge two pieces share, once)."""
        if not self.edges or not len(self.edges[0]):
            return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        par, a, c, height = self.edges
        # both ends on one side of the parent: its boundary; and only triangles that were cut
        inner = ~((a < 1e-9) & (c < 1e-9)).any(axis=1) & self.cut[par]
        par, a, c, height = par[inner], a[inner], c[inner], height[inner]
        ka, kc = np.round(a * 1e9).astype(np.int64), np.round(c * 1e9).astype(np.int64)
        diff = kc - ka  # each edge's ends in lexicographic order, so both pieces' copies match
        first_a = diff[np.arange(len(diff)), np.argmax(diff != 0, axis=1)] >= 0
        lo, hi = np.where(first_a[:, None], ka, kc), np.where(first_a[:, None], kc, ka)
        _, first = np.unique(np.concatenate([par[:, None], lo, hi], axis=1), axis=0, return_index=True)
        return par[first], a[first], c[first], height[first]

    def to_parent(self, piece: np.ndarray, bary_in_piece: np.ndarray):
        """(input triangle, barycentrics in it) of points given in pieces: bary (..., 3)."""
        return self.parent[piece], np.einsum("...k,...kj->...j", bary_in_piece, self.bary[piece])


def _frames(tv):
    e1 = tv[:, 1] - tv[:, 0]
    n = np.cross(e1, tv[:, 2] - tv[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    return n, e1, np.cross(n, e1)


def _outline_edges(v, tris, ids, normals, diag):
    """(E, 2, 3) edges of the usable triangles ids that bound a flat piece of surface: on one
    face only, on three or more, or between faces that turn (vertices welded by position)."""
    key = np.round((v - v.min(axis=0)) / (diag * 1e-7)).astype(np.int64)
    weld = np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)
    corners = tris[ids]
    half = np.stack([corners, np.roll(corners, -1, axis=1)], axis=2).reshape(-1, 2)  # (3n, 2) vertex ids
    wk = np.sort(weld[half], axis=1)
    owner = np.repeat(np.arange(len(ids)), 3)
    _, first, inv, count = np.unique(wk, axis=0, return_index=True, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    keep = count != 2
    pair = np.flatnonzero(count == 2)
    if len(pair):
        o = np.argsort(inv, kind="stable")
        starts = np.searchsorted(inv[o], pair)
        a, b = owner[o[starts]], owner[o[starts + 1]]
        keep[pair] = np.abs(np.einsum("nc,nc->n", normals[a], normals[b])) < FOLD_COS
    sel = first[keep]
    return v[half[sel]]


def _pairs(seg, tv, gap, diag):
    """(triangle, edge) candidates: an edge sample falls in a grid cell of the triangle's
    bounding box (grown by its gap). Cells about a triangle's size keep both lists short."""
    lo = np.minimum(tv.reshape(-1, 3).min(axis=0), seg.reshape(-1, 3).min(axis=0)) - gap.max()
    ext = np.ptp(tv, axis=1).max(axis=1)
    cell = max(float(np.median(ext)), diag / 512)
    while True:
        tl = np.floor((tv.min(axis=1) - gap[:, None] - lo) / cell).astype(np.int64)
        th = np.floor((tv.max(axis=1) + gap[:, None] - lo) / cell).astype(np.int64)
        span = th - tl + 1
        per = span.prod(axis=1)
        if per.sum() <= MAX_CELLS:
            break
        cell *= 2
    dims = np.maximum(th.max(axis=0), np.floor((seg.reshape(-1, 3).max(axis=0) - lo) / cell).astype(np.int64)) + 1

    def cid(ijk):
        return (ijk[..., 0] * dims[1] + ijk[..., 1]) * dims[2] + ijk[..., 2]

    # edge samples at half-cell spacing
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    k = np.minimum(np.ceil(2 * length / cell).astype(np.int64), 4096) + 1
    e_of = np.repeat(np.arange(len(seg)), k)
    t = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(np.maximum(k - 1, 1), k)
    p = seg[e_of, 0] + t[:, None] * (seg[e_of, 1] - seg[e_of, 0])
    s_cell = cid(np.floor((p - lo) / cell).astype(np.int64))
    key = np.unique(s_cell * len(seg) + e_of)  # (cell, edge) sorted by cell
    sc = np.stack([key // len(seg), key % len(seg)], 1)
    # triangle cells
    t_of = np.repeat(np.arange(len(tv)), per)
    r = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
    sp = span[t_of]
    ijk = tl[t_of] + np.stack([r // (sp[:, 1] * sp[:, 2]), (r // sp[:, 2]) % sp[:, 1], r % sp[:, 2]], 1)
    c = cid(ijk)
    a = np.searchsorted(sc[:, 0], c)
    b = np.searchsorted(sc[:, 0], c, side="right")
    n = b - a
    tri = np.repeat(t_of, n)
    edge = sc[np.repeat(a, n) + np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n), 1]
    pair = np.unique(tri * len(seg) + edge)
    return np.stack([pair // len(seg), pair % len(seg)], 1)


def _cuts(seg, tv, normals, e1, e2, size, gap, pairs):
    """(triangle, line normal (2), offset, height of the outline above the plane) in each
    triangle's plane frame, one per distinct line."""
    ti, ei = pairs[:, 0], pairs[:, 1]
    o = tv[ti, 0]
    a, b = seg[ei, 0] - o, seg[ei, 1] - o
    n = normals[ti]
    near = (np.abs(np.einsum("nc,nc->n", a, n)) <= gap[ti]) & (np.abs(np.einsum("nc,nc->n", b, n)) <= gap[ti])

    def flat(x):
        return np.stack([np.einsum("nc,nc->n", x, e1[ti]), np.einsum("nc,nc->n", x, e2[ti])], 1)

    a2, b2 = flat(a), flat(b)
    corners = np.stack([flat(tv[ti, k] - o) for k in range(3)], 1)  # (m, 3, 2)
    d = b2 - a2
    dl = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    m2 = np.stack([-d[:, 1], d[:, 0]], 1) / dl[:, None]  # unit normal of the line
    side = np.einsum("nkc,nc->nk", corners - a2[:, None], m2)
    tol = MIN_CUT * size[ti]
    crosses = (side.max(axis=1) > tol) & (side.min(axis=1) < -tol) & (dl > tol)
    # the segment itself must overlap the triangle: clip its parameter range by the three edges
    t0, t1 = np.zeros(len(ti)), np.ones(len(ti))
    for k in range(3):
        p, q = corners[:, k], corners[:, (k + 1) % 3]
        inward = np.stack([-(q - p)[:, 1], (q - p)[:, 0]], 1)  # left of p->q: inside (counter-clockwise)
        f0 = np.einsum("nc,nc->n", a2 - p, inward)
        fd = np.einsum("nc,nc->n", d, inward)
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = -f0 / fd
        t0 = np.where(fd > 0, np.maximum(t0, tc), t0)
        t1 = np.where(fd < 0, np.minimum(t1, tc), t1)
        t1 = np.where((fd == 0) & (f0 < 0), -1.0, t1)
    overlaps = (t1 - t0) * dl > tol
    ok = near & crosses & overlaps
    height = np.maximum(np.abs(np.einsum("nc,nc->n", a, n)), np.abs(np.einsum("nc,nc->n", b, n)))[ok]
    ti, m2, off = ti[ok], m2[ok], np.einsum("nc,nc->n", a2[ok], m2[ok])
    # one line per direction and offset (the collinear edges of a block's foot are one cut)
    flip = (m2[:, 0] < 0) | ((m2[:, 0] == 0) & (m2[:, 1] < 0))
    m2[flip] *= -1
    off[flip] *= -1
    key = np.column_stack([ti, np.round(m2 * 1e5), np.round(off / size[ti] * 1e5)]).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    lowest = np.full(len(first), np.inf)
    np.minimum.at(lowest, inv.reshape(-1), height)  # of the collinear edges, the nearest to the plane
    order = np.argsort(first)
    first = first[order]
    return ti[first], m2[first], off[first], lowest[order]


def _split_polygon(poly, m, off, tol):
    """Convex polygon (K, 2) cut by the line m.x = off: both sides, or None if it does not cross."""
    s = poly @ m - off
    if s.max() <= tol or s.min() >= -tol:
        return None
    sides = ([], [])
    k = len(poly)
    for i in range(k):
        p, q, sp, sq = poly[i], poly[(i + 1) % k], s[i], s[(i + 1) % k]
        if sp >= -tol:
            sides[0].append(p)
        if sp <= tol:
            sides[1].append(p)
        if (sp > tol and sq < -tol) or (sp < -tol and sq > tol):
            x = p + (q - p) * (sp / (sp - sq))
            sides[0].append(x)
            sides[1].append(x)
    return [np.array(x) for x in sides if len(x) >= 3]


def split_contacts(v: np.ndarray, tris: np.ndarray, usable: np.ndarray, prefer=None) -> Split | None:
    """Cut the usable triangles along the outlines lying on them, and find the pieces that
    another coincides with (prefer (T,): which of two coincident pieces stays, higher first,
    then the lower input index). None when there is nothing to do."""
    ids = np.flatnonzero(usable)
    if len(ids) < 2:
        return None
    tv = v[tris[ids]]
    diag = float(np.linalg.norm(np.ptp(tv.reshape(-1, 3), axis=0)))
    if diag <= 0:
        return None
    normals, e1, e2 = _frames(tv)
    size = np.sqrt(0.5 * np.linalg.norm(np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]), axis=1))
    gap = np.minimum(CONTACT_GAP * diag, CONTACT_SIZE * size)
    seg = _outline_edges(v, tris, ids, normals, diag)
    ti = np.zeros(0, dtype=np.int64)
    if len(seg):
        ti, m2, off, height = _cuts(seg, tv, normals, e1, e2, size, gap, _pairs(seg, tv, gap, diag))
    n_in = len(tris)
    new_v, new_t, new_parent, new_bary = [], [], [], []
    edge_parent, edge_a, edge_b, edge_h = [], [], [], []
    replace = {}
    base = len(v)
    cut = np.zeros(n_in, dtype=bool)
    bounds = np.flatnonzero(np.concatenate([[True], ti[1:] != ti[:-1], [True]])) if len(ti) else np.zeros(1, int)
    # each cut triangle in its own 2D frame (corner 0 at the origin) and that frame's inverse
    cut_t = ti[bounds[:-1]]
    rel = tv[cut_t] - tv[cut_t, :1]
    frame2 = np.stack([np.einsum("nkc,nc->nk", rel, e1[cut_t]), np.einsum("nkc,nc->nk", rel, e2[cut_t])],
                      axis=2)  # (cut, 3, 2)
    edges2 = np.stack([frame2[:, 1] - frame2[:, 0], frame2[:, 2] - frame2[:, 0]], axis=2)
    det = edges2[:, 0, 0] * edges2[:, 1, 1] - edges2[:, 0, 1] * edges2[:, 1, 0]
    inv2 = np.stack([np.stack([edges2[:, 1, 1], -edges2[:, 0, 1]], 1),
                     np.stack([-edges2[:, 1, 0], edges2[:, 0, 0]], 1)], 1) / np.where(det == 0, 1.0, det)[:, None, None]
    for n_cut, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        t = ti[a]
        tri2 = frame2[n_cut]
        tol_line = 1e-6 * size[t]
        pieces = [tri2]
        for j in range(a, b):
            nxt = []
            for poly in pieces:
                parts = _split_polygon(poly, m2[j], off[j], MIN_CUT * size[t] * 0.5)
                nxt.extend(parts if parts else [poly])
            pieces = nxt
        if len(pieces) < 2:
            continue
        # barycentrics of every piece corner in the 2D triangle, fanned into triangles
        inv = inv2[n_cut]
        tri_bary = []
        for poly in pieces:
            uv = (poly - tri2[0]) @ inv.T
            bc = np.concatenate([1 - uv.sum(axis=1, keepdims=True), uv], axis=1)
            after = np.arange(1, len(bc) + 1) % len(bc)  # each corner's successor round the polygon
            edge_parent.append(np.full(len(bc), ids[t]))
            edge_a.append(bc)
            edge_b.append(bc[after])
            # the line each edge lies on, for how far the outline that cut it stands off the face
            q = poly[after]
            lines = np.arange(a, b)
            on = (np.abs(poly @ m2[lines].T - off[lines]) < tol_line) \
                & (np.abs(q @ m2[lines].T - off[lines]) < tol_line)
            edge_h.append(np.where(on.any(axis=1), np.where(on, height[lines], np.inf).min(axis=1), np.inf))
            for k in range(1, len(poly) - 1):
                tri_bary.append(bc[[0, k, k + 1]])
        tri_bary = np.array(tri_bary)
        area = np.abs(np.cross(tri_bary[:, 1, 1:] - tri_bary[:, 0, 1:], tri_bary[:, 2, 1:] - tri_bary[:, 0, 1:]))
        tri_bary = tri_bary[area > 1e-12]
        if len(tri_bary) < 2:
            continue
        src = ids[t]
        cut[src] = True
        corner_pos = np.einsum("pkj,jc->pkc", tri_bary, v[tris[src]])
        vid = base + np.arange(3 * len(tri_bary)).reshape(-1, 3)
        base += 3 * len(tri_bary)
        new_v.append(corner_pos.reshape(-1, 3))
        replace[src] = (vid[0], tri_bary[0])
        new_t.append(vid[1:])
        new_parent.append(np.full(len(tri_bary) - 1, src))
        new_bary.append(tri_bary[1:])
    triangles = tris.copy()
    bary = np.broadcast_to(np.eye(3), (n_in, 3, 3)).copy()
    for src, (vid, bc) in replace.items():
        triangles[src] = vid
        bary[src] = bc
    out = Split(vertices=np.concatenate([v] + new_v), triangles=np.concatenate([triangles] + new_t),
                parent=np.concatenate([np.arange(n_in)] + new_parent),
                bary=np.concatenate([bary] + new_bary), input_triangles=tris,
                input_usable=np.asarray(usable, dtype=bool), cut=cut,
                cover=np.full(len(triangles) + sum(len(t) for t in new_t), -1),
                edges=(np.concatenate(edge_parent), np.concatenate(edge_a), np.concatenate(edge_b),
                       np.concatenate(edge_h)) if edge_parent else ())
    prefer = np.zeros(n_in) if prefer is None else np.asarray(prefer, dtype=np.float64)
    out.cover = _coincident(out, np.asarray(usable, dtype=bool)[out.parent], prefer[out.parent], diag)
    if not cut.any() and (out.cover < 0).all():
        return None
    return out


def _coincident(split: Split, usable, prefer, diag):
    """(T',) for each piece the piece it coincides with where that one stays, else -1.

    Two faces in one plane over the same area are one surface (Cycles shows one of them at
    random, z-fighting): both in the transport would double what the room sees of it. Cut along
    each other's outlines, a piece lies inside the other face or outside it; inside, the
    preferred face (the brighter, else the earlier input) stays."""
    ids = np.flatnonzero(usable)
    tv = split.vertices[split.triangles[ids]]
    n, _, _ = _frames(tv)
    size = np.sqrt(0.5 * np.linalg.norm(np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]), axis=1))
    tol = np.minimum(COINCIDENT * diag, COINCIDENT * 100 * size)
    c = tv.mean(axis=1)
    pairs = _pairs(np.stack([c, c], 1), tv, tol, diag)
    y, x = pairs[:, 0], pairs[:, 1]  # piece x's centre in the cells of piece y
    other = x != y
    y, x = y[other], x[other]
    lo, hi = tv.min(axis=1), tv.max(axis=1)  # per piece, not per pair: pairs are ~50 a piece
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) + tol[:, None]
    near = (np.abs(c[x] - mid[y]) <= half[y]).all(axis=1)
    x, y = x[near], y[near]
    ok = np.abs(np.einsum("nc,nc->n", n[x], n[y])) > FOLD_COS
    ok &= np.abs(np.einsum("nc,nc->n", c[x] - tv[y, 0], n[y])) <= tol[y]
    x, y = x[ok], y[ok]
    inside = barycentric(tv[y], c[x]).min(axis=1) > 1e-6
    x, y = x[inside], y[inside]
    px, py = prefer[ids[x]], prefer[ids[y]]
    wins = (py > px) | ((py == px) & (split.parent[ids[y]] < split.parent[ids[x]]))
    x, y = x[wins], y[wins]
    cover = np.full(len(split.triangles), -1)
    cover[ids[x]] = ids[y]
    # a cover that is itself covered hands on to its own (the chain ends: prefer/index fall)
    for _ in range(8):
        nxt = np.where(cover >= 0, cover[np.maximum(cover, 0)], -1)
        if (nxt < 0).all():
            break
        cover = np.where(nxt >= 0, nxt, cover)
    return cover
