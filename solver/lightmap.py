"""Lightmaps: irradiance at many texel samples from few gathered surface points.

The final gather costs about 1.5 ms a point (Cornell box, two cores), so a 1024^2 lightmap
gathered at every texel sample would take hours. Irradiance on a diffuse surface is smooth
except across shadow boundaries, so each lightmapped triangle gets a mesh of quadratic
(six-node) sub-triangles instead: the first mesh has nodes about ``coarse`` texels apart;
a sub-triangle is split into four where the share of the emitters a node sees departs from
the straight line between an edge's ends (a shadow boundary or a contact line crosses it),
until its nodes are ``finest`` texels apart; or where an edge midpoint's gathered value
departs from that line by more than ``tolerance`` (relative), until its nodes are
``VALUE_FINEST`` texels apart. The shadow test is exact (fixed rays, no noise), the gathered
values carry the gather's sampling noise (~2 % a point on the Cornell box), so value-driven
refinement stops where a quadratic is already finer than the noise. Texel samples then read the quadratic interpolant of their leaf; a
leaf that still wanted splitting (a discontinuity such as the line where a box stands on the
floor) is read piecewise linearly over its four halves instead, so the jump neither rings nor
spreads beyond half a leaf. Contact lines (``CutLines``: where solver.contact cut a face along
an outline lying on it) are refined like shadow edges whatever the values say, and where the
outline touches the face (a block's foot: a step) the leaves they cross read each point from
their nodes on its side of the line.

Nodes are shared: a node on an edge between two triangles of equal shading normal is
gathered once and serves both, so UV seams get the same value on both sides.

Shapes: ``corners`` (T, 3, 3) metres, ``normals`` (T, 3, 3) unit shading normals at the
corners, ``triangles`` (T,) index into ``Scene.triangles``, ``texels`` (T,) each triangle's
size in texels (``triangle_texels``: the leg of a right isosceles triangle of its UV area, or
half its longest UV edge for slivers). Values are irradiance / pi ("lighting"), (N, 3).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .hierarchy import barycentric, children_of
from .scene import AreaLight, BakePoints, PointLight, SpotLight, SunLight

COARSE = 8.0  # texels between the nodes of the first mesh
FINEST = 0.5  # texels between the nodes of the smallest sub-triangle (shadow-driven)
VALUE_FINEST = 2.0  # texels between the nodes of the smallest value-driven sub-triangle
TOLERANCE = 0.05  # relative midpoint deviation from linear that splits a sub-triangle
VISIBILITY_TOLERANCE = 0.1  # midpoint deviation of the visible share of the emitters that splits
EMITTER_POINTS = 64  # fixed points on the emitters for the visible share
FLOOR = 0.02  # deviations are relative to max(local value, FLOOR * mean value)
MAX_LEVEL = 14
CHUNK = 8192  # nodes gathered and shadow-tested at a time
SAME_SIDE = 0.1  # of a leaf's size: nodes nearer a contact line than this count as on it
TOUCH = 0.25  # of a sub-triangle's size: a contact line this close touches it (a lamp 1 mm under
# a ceiling blurs the jump over about a millimetre, so a node just beside the line is half-way)

# node order in a sub-triangle: corners 0, 1, 2, then midpoints of edges 01, 12, 20
_MID = np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5]])
_NODE_BARY = np.concatenate([np.eye(3), _MID])
_EDGES = ((0, 1, 3), (1, 2, 4), (2, 0, 5))  # (end, end, midpoint node)
_PIECES = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [4, 5, 3]])  # the four halves, as children_of orders them


@dataclass
class Surface:
    corners: np.ndarray  # (T, 3, 3) metres
    normals: np.ndarray  # (T, 3, 3) unit shading normals at the corners
    triangles: np.ndarray  # (T,) index into Scene.triangles
    texels: np.ndarray  # (T,) longest UV edge in texels

    def __post_init__(self):
        self.corners = np.asarray(self.corners, dtype=np.float64).reshape(-1, 3, 3)
        self.normals = np.asarray(self.normals, dtype=np.float64).reshape(-1, 3, 3)
        self.triangles = np.asarray(self.triangles, dtype=np.int64).reshape(-1)
        self.texels = np.asarray(self.texels, dtype=np.float64).reshape(-1)

    def __len__(self):
        return len(self.triangles)

    def points(self, tri: np.ndarray, bary: np.ndarray) -> BakePoints:
        pos = np.einsum("nk,nkc->nc", bary, self.corners[tri])
        nrm = np.einsum("nk,nkc->nc", bary, self.normals[tri])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
        return BakePoints(positions=pos, normals=nrm, triangles=self.triangles[tri])


@dataclass
class Interpolant:
    """The sub-triangle tree of every surface triangle and the lighting at its nodes."""

    surface: Surface
    bary: np.ndarray  # (S, 3, 3) corners of each sub-triangle in its surface triangle's barycentrics
    child: np.ndarray  # (S,) first of four children, -1 for a leaf
    level: np.ndarray  # (S,)
    nodes: np.ndarray  # (S, 6) index into values (leaves; -1 where not evaluated)
    values: np.ndarray  # (N, 3) lighting at the nodes
    linear: np.ndarray  # (S,) bool: leaves read piecewise linearly (unresolved at the finest size)
    stats: dict = field(default_factory=dict)
    cut_lines: "CutLines | None" = None
    on_line: np.ndarray | None = None  # (S,) bool: unresolved leaves a contact line touches

    def lookup(self, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """(n, 3) lighting at points given as surface triangle (n,) and barycentrics (n, 3)."""
        node = np.asarray(tri, dtype=np.int64).copy()  # roots are sub-triangles 0..T-1
        b = np.clip(np.asarray(bary, dtype=np.float64), 0.0, 1.0)
        b = b / np.maximum(b.sum(axis=1, keepdims=True), 1e-300)
        b_tri = b.copy()
        active = np.flatnonzero(self.child[node] >= 0)
        while len(active):
            which, b[active] = _descend(b[active])
            node[active] = self.child[node[active]] + which
            active = active[self.child[node[active]] >= 0]
        v = self.values[self.nodes[node]]  # (n, 6, 3)
        l0, l1, l2 = b[:, 0:1], b[:, 1:2], b[:, 2:3]
        shape = np.concatenate([l0 * (2 * l0 - 1), l1 * (2 * l1 - 1), l2 * (2 * l2 - 1),
                                4 * l0 * l1, 4 * l1 * l2, 4 * l2 * l0], axis=1)
        out = np.einsum("ns,nsc->nc", shape, v)
        # a quadratic overshoots next to a kink; the sub-triangle's own nodes bound it
        out = np.clip(out, v.min(axis=1), v.max(axis=1))
        lin = np.flatnonzero(self.linear[node])
        if len(lin):
            piece, lb = _descend(b[lin])
            corners = v[lin[:, None], _PIECES[piece]]  # (m, 3, 3)
            out[lin] = np.einsum("nk,nkc->nc", lb, corners)
        if self.on_line is not None:
            at = np.flatnonzero(self.on_line[node])
            if len(at):
                out[at] = self._same_side(np.asarray(tri, dtype=np.int64)[at], node[at], b_tri[at], v[at], out[at])
        return out

    def _same_side(self, tri, node, b, v, fallback):
        """Values at points b (n, 3) of leaves a contact line crosses: the mean of the leaf's
        nodes on the point's side of the nearest line (a node on the line holds the mean of both
        sides and is left out), so the jump is not spread over the leaf; fallback where no node
        is on that side."""
        cl = self.cut_lines
        pid, seg = cl.pairs(tri)
        p = b[pid, 1:]
        a, d = cl.b0[seg], cl.b1[seg] - cl.b0[seg]
        t = np.clip(np.einsum("nc,nc->n", p - a, d) / np.maximum(np.einsum("nc,nc->n", d, d), 1e-300), 0, 1)
        gap = np.linalg.norm(p - a - t[:, None] * d, axis=1)
        order = np.lexsort((gap, pid))
        lead = order[np.concatenate([[True], pid[order][1:] != pid[order][:-1]])]
        near = np.full(len(tri), -1)
        near[pid[lead]] = seg[lead]
        ok = near >= 0
        out = fallback.copy()
        if not ok.any():
            return out
        k = np.flatnonzero(ok)
        a, d = cl.b0[near[k]], cl.b1[near[k]] - cl.b0[near[k]]
        normal = np.stack([-d[:, 1], d[:, 0]], axis=1)
        side = np.einsum("nc,nc->n", b[k, 1:] - a, normal)
        nodes = np.einsum("jk,nkc->njc", _NODE_BARY, self.bary[node[k]])[:, :, 1:]  # (m, 6, 2)
        node_side = np.einsum("njc,nc->nj", nodes - a[:, None], normal)
        size = np.linalg.norm(self.bary[node[k]][:, 0, 1:] - self.bary[node[k]][:, 1, 1:], axis=1) \
            * np.linalg.norm(normal, axis=1)
        same = (node_side * np.sign(side)[:, None] > SAME_SIDE * size[:, None]) & (np.abs(side) > 0)[:, None]
        # a line whose outline stands off the face blurs over about that height: read it as a
        # step only where that is small against the leaf
        leaf = np.einsum("nkj,njc->nkc", self.bary[node[k]], self.surface.corners[tri[k]])
        sharp = cl.height[near[k]] < SAME_SIDE * np.linalg.norm(leaf[:, 1] - leaf[:, 0], axis=1)
        have = same.any(axis=1) & sharp
        mean = np.einsum("nj,njc->nc", same, v[k]) / np.maximum(same.sum(axis=1), 1)[:, None]
        out[k[have]] = mean[have]
        return out


def _descend(b):
    """Child (0..3) of a midpoint subdivision holding barycentrics b (n, 3), and b in that child.

    Child k < 3 has corner k and the two midpoints next to it; child 3 is (m12, m20, m01)."""
    corner = np.argmax(b, axis=1)
    big = b[np.arange(len(b)), corner] >= 0.5
    nb = np.where(big[:, None], 2 * b - np.eye(3)[corner], 1 - 2 * b)
    return np.where(big, corner, 3), np.clip(nb, 0.0, 1.0)


class _NodeCache:
    """Gathered values by (position, normal), so shared nodes are gathered once."""

    def __init__(self, diagonal):
        self.scale = 2.0 ** 28 / max(diagonal, 1e-30)
        self.index = {}
        self.values = []
        self.visible = []

    def keys(self, pts: BakePoints):
        q = np.concatenate([np.round(pts.positions * self.scale), np.round(pts.normals * 2.0 ** 20)], axis=1)
        return q.astype(np.int64)


def emitter_points(scene, limit=EMITTER_POINTS):
    """Fixed points on the emitters (emissive triangles, lights) and sun directions, for shadow tests.

    Returns (points (K, 3), normals (K, 3) or zeros for lights, sun_dirs (S, 3) towards the sun).
    """
    pts, nrm = [], []
    v = np.asarray(scene.vertices, dtype=np.float64)
    tris = np.asarray(scene.triangles, dtype=np.int64)
    emit = np.asarray(scene.emission, dtype=np.float64).reshape(-1, 3)
    lit = np.flatnonzero(emit.max(axis=1) > 0) if len(tris) else np.zeros(0, np.int64)
    if len(lit):
        t = v[tris[lit]]
        c = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        area = 0.5 * np.linalg.norm(c, axis=1)
        power = area * emit[lit].max(axis=1)
        keep = np.argsort(-power)[:limit]
        t, c = t[keep], c[keep]
        per = max(1, limit // len(keep))
        level = 0
        while 4 ** (level + 1) <= per:
            level += 1
        sub = t
        for _ in range(level):
            sub = children_of(sub.reshape(-1, 3, 3))
        sub = sub.reshape(len(t), -1, 3, 3)
        pts.append(sub.mean(axis=2).reshape(-1, 3))
        n = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-300)
        nrm.append(np.repeat(n, sub.shape[1], axis=0))
    suns = []
    for light in scene.lights:
        if np.max(getattr(light, "power", getattr(light, "strength", 0.0))) <= 0:
            continue
        if isinstance(light, (PointLight, SpotLight)):
            pts.append(np.asarray(light.position, dtype=np.float64)[None])
            nrm.append(np.zeros((1, 3)))
        elif isinstance(light, AreaLight):
            ax = np.asarray(light.axes, dtype=np.float64)
            g = (np.arange(4) + 0.5) / 4 - 0.5
            gx, gy = np.meshgrid(g, g)
            p = (np.asarray(light.position, float) + gx.reshape(-1, 1) * light.size_x * ax[0]
                 + gy.reshape(-1, 1) * (light.size_y if light.shape in ("RECTANGLE", "ELLIPSE") else light.size_x)
                 * ax[1])
            pts.append(p)
            nrm.append(np.repeat(ax[2][None], len(p), axis=0))
        elif isinstance(light, SunLight):
            d = -np.asarray(light.direction, dtype=np.float64)
            suns.append(d / max(np.linalg.norm(d), 1e-300))
    p = np.concatenate(pts) if pts else np.zeros((0, 3))
    n = np.concatenate(nrm) if nrm else np.zeros((0, 3))
    return p, n, np.array(suns).reshape(-1, 3)


def visible_share(pts: BakePoints, emitters, caster):
    """(N,) share of the emitter points (and suns) each point sees from its side."""
    ep, en, suns = emitters
    k = len(ep) + len(suns)
    n = len(pts.positions)
    if k == 0 or n == 0:
        return np.ones(n)
    p, nrm = pts.positions, pts.normals
    seen = np.zeros(n)
    if len(ep):
        o = np.repeat(p, len(ep), axis=0)
        on = np.repeat(nrm, len(ep), axis=0)
        tgt = np.tile(ep, (n, 1))
        tn = np.tile(en, (n, 1))
        facing = np.einsum("nc,nc->n", tgt - o, on) > 0
        tn = np.where((np.einsum("nc,nc->n", o - tgt, tn) < 0)[:, None], -tn, tn)  # the side facing o
        ok = np.zeros(len(o), dtype=bool)
        f = np.flatnonzero(facing)
        ok[f] = caster.visible(o[f], tgt[f], on[f], tn[f])
        seen += ok.reshape(n, len(ep)).sum(axis=1)
    for d in suns:
        facing = nrm @ d > 0
        ok = np.zeros(n, dtype=bool)
        f = np.flatnonzero(facing)
        ok[f] = caster.escapes(p[f], np.repeat(d[None], len(f), axis=0), nrm[f])
        seen += ok
    return seen / k


class CutLines:
    """Contact lines (solver.contact: where a block stands, a lamp under a ceiling) on the surface
    triangles, in each one's barycentrics: values jump across them without any shadow test
    seeing it, and a node on one holds the mean of both sides, which hides the jump from the
    midpoint test. Sub-triangles they touch are split to the finest size."""

    def __init__(self, surface: "Surface", parent, p0, p1, height=None):
        parent = np.asarray(parent, dtype=np.int64).reshape(-1)
        order = np.argsort(parent, kind="stable")
        ps = parent[order]
        lo = np.searchsorted(ps, surface.triangles)
        count = np.searchsorted(ps, surface.triangles, side="right") - lo
        self.start = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
        self.count = count
        owner = np.repeat(np.arange(len(surface)), count)
        seg = order[np.repeat(lo, count) + np.arange(count.sum()) - np.repeat(self.start, count)]
        corners = surface.corners[owner]
        self.b0 = barycentric(corners, np.asarray(p0, dtype=np.float64).reshape(-1, 3)[seg])[:, 1:]
        self.b1 = barycentric(corners, np.asarray(p1, dtype=np.float64).reshape(-1, 3)[seg])[:, 1:]
        # metres the outline stands off the face: 0 for a block on a floor (a step), about a
        # millimetre for a lamp under a ceiling (a ramp that wide); None: steps
        self.height = np.zeros(len(seg)) if height is None else np.asarray(height, dtype=np.float64)[seg]

    def pairs(self, tri: np.ndarray):
        """(item, segment): every line of each item's surface triangle tri (n,)."""
        reps = self.count[tri]
        item = np.repeat(np.arange(len(tri)), reps)
        seg = np.repeat(self.start[tri], reps) + np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps)
        return item, seg

    def touch(self, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """(n,) bool: does a cut line of surface triangle tri (n,) touch sub-triangle bary (n, 3, 3)?"""
        sub, seg = self.pairs(tri)
        hit = _segment_touches(bary[sub][:, :, 1:], self.b0[seg], self.b1[seg])
        return np.bincount(sub[hit], minlength=len(tri)) > 0


def _segment_touches(tri, s0, s1, tol=TOUCH):
    """(m,) bool: 2-D segments s0-s1 (m, 2) come within tol x the triangle's size of triangles
    tri (m, 3, 2) (separating axes, each with that slack)."""
    size = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    apart = np.zeros(len(tri), dtype=bool)
    for k in range(3):
        a, b, c = tri[:, k], tri[:, (k + 1) % 3], tri[:, (k + 2) % 3]
        n = np.stack([a[:, 1] - b[:, 1], b[:, 0] - a[:, 0]], axis=1)
        n *= -np.sign(np.einsum("nc,nc->n", c - a, n))[:, None]  # outward: the third corner behind
        slack = tol * size * np.linalg.norm(n, axis=1)
        apart |= (np.einsum("nc,nc->n", s0 - a, n) > slack) & (np.einsum("nc,nc->n", s1 - a, n) > slack)
    d = s1 - s0
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)
    side = np.einsum("nkc,nc->nk", tri - s0[:, None], n)
    slack = tol * size * np.linalg.norm(n, axis=1)
    return ~(apart | (side.min(axis=1) > slack) | (side.max(axis=1) < -slack))


def triangle_texels(uv_tris: np.ndarray) -> np.ndarray:
    """(T,) size of UV triangles (T, 3, 2) in UV units: max(sqrt(2 area), longest edge / 2)."""
    e1, e2 = uv_tris[:, 1] - uv_tris[:, 0], uv_tris[:, 2] - uv_tris[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    longest = np.max(np.linalg.norm(uv_tris - np.roll(uv_tris, 1, axis=1), axis=2), axis=1)
    return np.maximum(np.sqrt(2.0 * area), longest / 2.0)


def _initial_levels(surface: Surface, coarse: float) -> np.ndarray:
    # a sub-triangle's nodes are half its edge apart
    want = np.maximum(surface.texels, 1e-9) / (2.0 * coarse)
    return np.clip(np.ceil(np.log2(np.maximum(want, 1.0))), 0, MAX_LEVEL).astype(np.int64)


def first_points(surface: Surface, coarse: float = COARSE) -> BakePoints:
    """The nodes of the first mesh (hand them to ``bake`` so its final gather seeds the lightmap)."""
    tri, bary = _uniform(surface, _initial_levels(surface, coarse))
    t6 = np.repeat(tri, 6)
    b6 = np.einsum("jk,skc->sjc", _NODE_BARY, bary).reshape(-1, 3)
    return surface.points(t6, b6)


def _uniform(surface, levels):
    """Leaves of each triangle's uniform subdivision to its level: (tri (S,), bary (S, 3, 3))."""
    tri = np.arange(len(surface))
    bary = np.repeat(np.eye(3)[None], len(surface), axis=0)
    out_t, out_b = [], []
    for lev in range(int(levels.max(initial=0)) + 1):
        done = levels[tri] <= lev
        out_t.append(tri[done])
        out_b.append(bary[done])
        tri, bary = np.repeat(tri[~done], 4), children_of(bary[~done]).reshape(-1, 3, 3)
        if not len(tri):
            break
    return np.concatenate(out_t), np.concatenate(out_b)


def build(surface: Surface, gather, scene=None, caster=None, coarse=COARSE, finest=FINEST, tolerance=TOLERANCE,
          seed_points: BakePoints | None = None, seed_values: np.ndarray | None = None, check=None,
          on_progress=None, cut_lines: CutLines | None = None) -> Interpolant:
    """Refine the sub-triangle meshes of ``surface`` and return the interpolant.

    gather(BakePoints) -> (n, 3) lighting. seed_points / seed_values: points already gathered
    (e.g. the bake's own final gather at ``first_points``). scene + caster: shadow-boundary
    test against the scene's emitters (skipped without them). check(): raises to cancel.
    cut_lines: contact lines, refined to the finest size like shadow boundaries.
    """
    diag = float(np.linalg.norm(np.ptp(surface.corners.reshape(-1, 3), axis=0))) if len(surface) else 1.0
    cache = _NodeCache(diag)
    emitters = emitter_points(scene) if scene is not None and caster is not None else None
    values, shares = [], []

    def add(pts: BakePoints, vals=None):
        """Indices of pts in the cache, gathering (and shadow-testing) the new ones."""
        keys = cache.keys(pts)
        uniq, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inv = inv.reshape(-1)
        rows = [r.tobytes() for r in uniq]
        idx = np.array([cache.index.get(r, -1) for r in rows], dtype=np.int64)
        new = np.flatnonzero(idx < 0)
        for a in range(0, len(new), CHUNK):  # chunks: bounded memory, and cancel is checked often
            part = new[a:a + CHUNK]
            sel = first[part]
            sub = BakePoints(pts.positions[sel], pts.normals[sel], pts.triangles[sel])
            got = np.asarray(vals[sel] if vals is not None else gather(sub), dtype=np.float64).reshape(-1, 3)
            share = visible_share(sub, emitters, caster) if emitters is not None else np.ones(len(sel))
            base = sum(len(v) for v in values)
            values.append(got)
            shares.append(share)
            for j, r in enumerate(part):
                cache.index[rows[r]] = base + j
            idx[part] = base + np.arange(len(part))
            if check is not None:
                check()
        return idx[inv]

    if seed_points is not None and seed_values is not None and len(seed_points.positions):
        add(seed_points, np.asarray(seed_values))

    levels = _initial_levels(surface, coarse)
    # the tree: roots 0..T-1 are the surface triangles, split uniformly down to their first level
    bary_all = [np.repeat(np.eye(3)[None], len(surface), axis=0)]
    tri_all = [np.arange(len(surface))]
    level_all = [np.zeros(len(surface), np.int64)]
    child = [np.full(len(surface), -1, np.int64)]
    count = len(surface)
    active = np.arange(len(surface))
    forced = levels > 0
    leaves, leaf_nodes, leaf_linear, leaf_on_line = [], [], [], []
    gathered_before = sum(len(v) for v in values)
    rounds = 0
    mean_value = None
    while len(active):
        a_tri = np.concatenate(tri_all)[active]
        a_bary = np.concatenate(bary_all)[active]
        a_lev = np.concatenate(level_all)[active]
        split = forced.copy()
        unresolved = np.zeros(len(active), dtype=bool)
        touched = np.zeros(len(active), dtype=bool)
        nodes = np.full((len(active), 6), -1, np.int64)
        ev = np.flatnonzero(~forced)
        if len(ev):
            rounds += 1
            b6 = np.einsum("jk,skc->sjc", _NODE_BARY, a_bary[ev]).reshape(-1, 3)
            idx = add(surface.points(np.repeat(a_tri[ev], 6), b6)).reshape(-1, 6)
            nodes[ev] = idx
            val = np.concatenate(values)[idx]  # (m, 6, 3)
            lum = val.mean(axis=2)
            if mean_value is None:
                mean_value = max(float(lum.mean()), 1e-300)
            vis = np.concatenate(shares)[idx]
            scale = np.maximum(lum[:, :3].mean(axis=1), FLOOR * mean_value)
            dev = np.zeros(len(ev))
            vdev = np.zeros(len(ev))
            for i, j, m in _EDGES:
                dev = np.maximum(dev, np.abs(lum[:, m] - 0.5 * (lum[:, i] + lum[:, j])) / scale)
                vdev = np.maximum(vdev, np.abs(vis[:, m] - 0.5 * (vis[:, i] + vis[:, j])))
            # node spacing of this sub-triangle, in texels
            spacing = surface.texels[a_tri[ev]] / 2.0 ** (a_lev[ev] + 1)
            deeper = a_lev[ev] < MAX_LEVEL
            room_v = (spacing / 2 >= finest) & deeper
            room_d = (spacing / 2 >= max(finest, VALUE_FINEST)) & deeper
            want_v, want_d = vdev > VISIBILITY_TOLERANCE, dev > tolerance
            if cut_lines is not None:
                touched[ev] = cut_lines.touch(a_tri[ev], a_bary[ev])
                want_v |= touched[ev]
            split[ev] = (room_v & want_v) | (room_d & want_d)
            unresolved[ev] = (want_v | want_d) & ~split[ev]
        keep = np.flatnonzero(~split)
        leaves.append(active[keep])
        leaf_nodes.append(nodes[keep])
        leaf_linear.append(unresolved[keep])
        leaf_on_line.append((unresolved & touched)[keep])
        s = np.flatnonzero(split)
        if len(s):
            kids = children_of(a_bary[s]).reshape(-1, 3, 3)
            first = count + 4 * np.arange(len(s))
            ch = np.concatenate(child)
            ch[active[s]] = first
            child = [ch, np.full(4 * len(s), -1, np.int64)]
            bary_all.append(kids)
            tri_all.append(np.repeat(a_tri[s], 4))
            lev = np.repeat(a_lev[s] + 1, 4)
            level_all.append(lev)
            new_active = count + np.arange(4 * len(s))
            count += 4 * len(s)
            forced = levels[np.repeat(a_tri[s], 4)] > lev
            active = new_active
        else:
            active = np.zeros(0, np.int64)
        if check is not None:
            check()
        if on_progress is not None:
            on_progress(sum(len(v) for v in values))
    node_table = np.full((count, 6), -1, np.int64)
    node_table[np.concatenate(leaves)] = np.concatenate(leaf_nodes)
    linear = np.zeros(count, dtype=bool)
    linear[np.concatenate(leaves)] = np.concatenate(leaf_linear)
    vals = np.concatenate(values) if values else np.zeros((0, 3))
    ch = np.concatenate(child)
    stats = {"nodes": int(len(vals)), "gathered": int(len(vals) - gathered_before), "seeded": gathered_before,
             "leaves": int((ch < 0).sum()), "unresolved": int(linear.sum()), "rounds": rounds,
             "max_level": int(np.concatenate(level_all).max(initial=0))}
    on_line = None
    if cut_lines is not None:  # unresolved leaves a contact line crosses: read side by side
        on_line = np.zeros(count, dtype=bool)
        on_line[np.concatenate(leaves)] = np.concatenate(leaf_on_line)
        stats["on_contact_lines"] = int(on_line.sum())
    return Interpolant(surface, np.concatenate(bary_all), ch, np.concatenate(level_all), node_table,
                       np.maximum(vals, 0.0), linear, stats, cut_lines, on_line)
