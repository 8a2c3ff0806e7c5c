"""The solved hierarchy as geometry: a conforming triangle mesh over the elements, per object.

Blender 2.4x's radiosity could "Add New Meshes" from its elements; ours follow importance, so
the detail lands where the camera needs it. The output elements are the solver's leaves, split
further where the colours gathered at an element's edge midpoints differ from the linear colours
the mesh would show there (importance-weighted), and merged back towards the input triangles when
a face budget asks for it. Elements of different depths meet in T-junctions (a vertex of the finer
side in the middle of the coarser side's edge); the coarse element is triangulated through those
vertices, so the mesh is watertight and its vertex colours are continuous. Colours come from the
final gather at the mesh's vertices (``BakeResult.evaluate``), not from the patch constants.

Vertices are identified exactly: each element corner is a point of its input triangle's dyadic
lattice (integer barycentrics with denominator 2**(depth + 1)), named by the input vertex, the
input edge (between two welded input vertices) or the input triangle it lies on. Input vertices
of one object closer than a tolerance relative to the object's size are welded first, so two
input triangles meeting along an edge name the lattice points on it alike.

    meshes, info = bake_meshes(result, objects, max_faces=100_000, error_threshold=0.01)
    meshes[0].positions, meshes[0].faces, meshes[0].combined, meshes[0].error, ...

All positions are world space, metres. No bpy.
"""
from __future__ import annotations

import dataclasses
import itertools
import time
from dataclasses import dataclass

import numpy as np

from .hierarchy import barycentric
from .scene import BakePoints

WELD_TOLERANCE = 1e-6  # input vertices of one object closer than this share of its diagonal are one
MAX_COARSEN_ROUNDS = 64
OUTPUT_MAX_DEPTH = 8  # output elements go at most this many levels below their input triangle


@dataclass
class RefinedMesh:
    """One object's conforming mesh over the output elements (leaves, or ancestors after coarsening)."""

    triangles: np.ndarray  # (T,) all-triangle (Scene.triangles) indices this mesh covers
    positions: np.ndarray  # (V, 3) welded vertices, world metres
    faces: np.ndarray  # (F, 3) vertex indices, counter-clockwise around the solver's face normal
    face_root: np.ndarray  # (F,) Scene.triangles index of the input triangle each face lies in
    corner_bary: np.ndarray  # (F, 3, 3) barycentrics of each corner in face_root (its vertex order)
    face_element: np.ndarray  # (F,) solver hierarchy element (leaf or coarsened ancestor) it lies in
    level: np.ndarray  # (F,) depth of the face's output element below its input triangle (0 = itself)
    importance: np.ndarray  # (F,) importance density of the written side, / its largest value in the scene
    combined: np.ndarray  # (F, 3, 3) outgoing radiance at each corner (gathered at its vertex)
    lighting: np.ndarray  # (F, 3, 3) irradiance / pi at each corner
    error: np.ndarray  # (F,) estimated error of the face's linear colours, quantity's units (NaN: not measured)


@dataclass
class _Conforming:
    """The conforming triangulation of a set of elements, before it is split into objects."""

    faces_key: np.ndarray  # (F, 3) index into keys
    face_root: np.ndarray  # (F,) kept-triangle index
    face_element: np.ndarray  # (F,) index of the element (in the arrays given) it triangulates
    corner_lattice: np.ndarray  # (F, 3, 3) float: corner barycentrics * N in face_root
    keys: np.ndarray  # (K, 4) canonical vertex names
    key_pos: np.ndarray  # (K, 3)
    t_junctions: int = 0


def weld(points: np.ndarray, tol: float) -> np.ndarray:
    """(N,) label of each point: the smallest index among the points within ~tol of it (transitively).

    Points closer than tol / 2 in every coordinate share a cell of one of eight grids offset by
    half a cell, so no pair is missed at a cell boundary.
    """
    n = len(points)
    label = np.arange(n)
    if n == 0 or not tol > 0:
        return label
    q = np.asarray(points, dtype=np.float64) / tol
    cells = [np.unique(np.floor(q + np.array(off)).astype(np.int64), axis=0, return_inverse=True)[1].reshape(-1)
             for off in itertools.product((0.0, 0.5), repeat=3)]
    while True:
        before = label.copy()
        for inv in cells:
            low = np.full(inv.max() + 1, n)
            np.minimum.at(low, inv, label)
            label = low[inv]
        label = label[label]
        if np.array_equal(label, before):
            return label


def _lattice(h, elements, kept_tri, v, n_lat):
    """(E, 3, 3) integer barycentrics * n_lat of the elements' corners in their input triangles."""
    root_tri = v[kept_tri[h.root[elements]]]  # (E, 3, 3)
    corners = h.tri[elements]
    b = np.stack([barycentric(root_tri, corners[:, k]) for k in range(3)], axis=1)
    lat = np.rint(b * n_lat).astype(np.int64)
    return lat


def _keys(lat, roots, canon):
    """Canonical names (M, 4) of lattice points lat (M, 3) in kept triangles roots (M,).

    canon (kept, 3): welded input-vertex id of each corner. A point on an input vertex is
    (0, id, 0, 0); on an input edge (1, low id, high id, weight of the low-id end); inside a
    triangle (2, triangle, i1, i2).
    """
    c = canon[roots]
    zero = lat == 0
    nz = zero.sum(axis=1)
    keys = np.zeros((len(lat), 4), dtype=np.int64)
    # vertices
    at_v = nz >= 2
    k = np.argmax(lat, axis=1)
    keys[at_v, 0] = 0
    keys[at_v, 1] = c[at_v, k[at_v]]
    # edges
    at_e = nz == 1
    m = np.argmax(zero, axis=1)  # the corner with weight 0
    a = (m + 1) % 3
    b = (m + 2) % 3
    rows = np.arange(len(lat))
    ca, cb = c[rows, a], c[rows, b]
    ia, ib = lat[rows, a], lat[rows, b]
    low_first = ca < cb
    keys[at_e, 0] = 1
    keys[at_e, 1] = np.where(low_first, ca, cb)[at_e]
    keys[at_e, 2] = np.where(low_first, cb, ca)[at_e]
    keys[at_e, 3] = np.where(low_first, ia, ib)[at_e]
    # interior
    at_f = nz == 0
    keys[at_f, 0] = 2
    keys[at_f, 1] = roots[at_f]
    keys[at_f, 2] = lat[at_f, 1]
    keys[at_f, 3] = lat[at_f, 2]
    return keys


def _key_positions(keys, lat, roots, canon_pos, tri_pos, n_lat):
    """Positions computed from the canonical name, so every triangle naming a point gets the same bits."""
    pos = np.zeros((len(keys), 3))
    t = keys[:, 0]
    v = t == 0
    pos[v] = canon_pos[keys[v, 1]]
    e = t == 1
    w = keys[e, 3:4] / n_lat
    pos[e] = w * canon_pos[keys[e, 1]] + (1 - w) * canon_pos[keys[e, 2]]
    f = t == 2
    pos[f] = np.einsum("nk,nkc->nc", lat[f] / n_lat, tri_pos[roots[f]])
    return pos


def _find(keys_all, queries):
    """Index into keys_all of each query row, -1 where absent."""
    if len(queries) == 0:
        return np.zeros(0, dtype=np.int64)
    both = np.concatenate([keys_all, queries])
    _, first, inv = np.unique(both, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    hit = first[inv[len(keys_all):]]
    return np.where(hit < len(keys_all), hit, -1)


def _conform(roots, lat, level, canon, canon_pos, n_lat) -> _Conforming:
    """Triangulate elements so no vertex of one lies inside an edge of another.

    roots (E,) kept-triangle index, lat (E, 3, 3) integer corner barycentrics * n_lat,
    level (E,) depth below the input triangle (an edge spans n_lat >> level lattice steps).
    An element with vertices of finer neighbours on one edge is fanned from the opposite
    corner; with them on several edges, from a new vertex at its centroid.
    """
    tri_pos = canon_pos[canon]  # (kept, 3, 3) welded input-triangle corners
    flat_lat = lat.reshape(-1, 3)
    flat_roots = np.repeat(roots, 3)
    corner_keys = _keys(flat_lat, flat_roots, canon)
    keys, first, inv = np.unique(corner_keys, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1, 3)
    key_pos = _key_positions(keys, flat_lat[first], flat_roots[first], canon_pos, tri_pos, n_lat)

    # vertices of other elements strictly inside each element's edges. Elements come from midpoint
    # splits of input triangles that share whole edges, so a vertex at a quarter of an edge means
    # the neighbour there was split twice, and its first split put a vertex at the midpoint: look
    # for midpoints, and inside the halves only where one was found.
    step = n_lat >> level.astype(np.int64)
    seg_e = np.repeat(np.arange(len(roots)), 3)
    seg_k = np.tile(np.arange(3), len(roots))
    seg_a = lat[seg_e, seg_k]
    seg_b = lat[seg_e, (seg_k + 1) % 3]
    seg_n = np.repeat(step, 3)  # segment length in lattice steps
    found_e, found_k, found_s, found_lat, found_hit = [], [], [], [], []
    while True:
        live = seg_n >= 2
        seg_e, seg_k, seg_a, seg_b, seg_n = seg_e[live], seg_k[live], seg_a[live], seg_b[live], seg_n[live]
        if len(seg_e) == 0:
            break
        mid = (seg_a + seg_b) // 2
        hit = _find(keys, _keys(mid, roots[seg_e], canon))
        ok = hit >= 0
        found_e.append(seg_e[ok])
        found_k.append(seg_k[ok])
        found_s.append(np.abs(mid[ok] - lat[seg_e[ok], seg_k[ok]]).max(axis=1))
        found_lat.append(mid[ok])
        found_hit.append(hit[ok])
        e2, k2, n2 = np.repeat(seg_e[ok], 2), np.repeat(seg_k[ok], 2), np.repeat(seg_n[ok] // 2, 2)
        a2 = np.stack([seg_a[ok], mid[ok]], 1).reshape(-1, 3)
        b2 = np.stack([mid[ok], seg_b[ok]], 1).reshape(-1, 3)
        seg_e, seg_k, seg_a, seg_b, seg_n = e2, k2, a2, b2, n2
    q_elem = np.concatenate(found_e) if found_e else np.zeros(0, dtype=np.int64)
    hit = np.zeros(0, dtype=np.int64)
    if len(q_elem):
        q_edge, q_s = np.concatenate(found_k), np.concatenate(found_s)
        q_lat, hit = np.concatenate(found_lat), np.concatenate(found_hit)

    plain = np.ones(len(roots), dtype=bool)
    plain[q_elem] = False
    faces = [inv[plain]]
    face_el = [np.flatnonzero(plain)]
    face_lat = [lat[plain].astype(np.float64)]
    extra_keys, extra_pos = [], []
    if len(q_elem):
        order = np.lexsort((q_s, q_edge, q_elem))
        q_elem, q_edge, q_lat, hit = q_elem[order], q_edge[order], q_lat[order], hit[order]
        starts = np.flatnonzero(np.r_[True, q_elem[1:] != q_elem[:-1]])
        ends = np.r_[starts[1:], len(q_elem)]
        n_keys = len(keys)
        for a, b in zip(starts, ends):
            e = int(q_elem[a])
            loop_k, loop_l = [], []
            edges = q_edge[a:b]
            for k in range(3):
                loop_k.append(inv[e, k])
                loop_l.append(lat[e, k])
                sel = np.flatnonzero(edges == k) + a
                loop_k.extend(hit[sel])
                loop_l.extend(q_lat[sel])
            loop_k = np.array(loop_k)
            loop_l = np.array(loop_l, dtype=np.float64)
            m = len(loop_k)
            used = np.unique(edges)
            if len(used) == 1:
                # fan from the corner opposite the split edge: no new vertex
                start = int(np.flatnonzero(loop_k == inv[e, (int(used[0]) + 2) % 3])[0])
                idx = np.roll(np.arange(m), -start)
                tri = np.stack([np.full(m - 2, idx[0]), idx[1:-1], idx[2:]], axis=1)
                faces.append(loop_k[tri])
                face_lat.append(loop_l[tri])
            else:
                # fan from the element's centroid, a new vertex inside it (named by 3 x centroid)
                total = lat[e].sum(axis=0)
                extra_keys.append([3, roots[e], total[1], total[2]])
                extra_pos.append(key_pos[inv[e]].mean(axis=0))
                ck = n_keys + len(extra_keys) - 1
                nxt = np.roll(np.arange(m), -1)
                faces.append(np.stack([np.full(m, ck), loop_k, loop_k[nxt]], axis=1))
                face_lat.append(np.stack([np.repeat(total[None] / 3.0, m, 0), loop_l, loop_l[nxt]], axis=1))
            face_el.append(np.full(len(faces[-1]), e))
    if extra_keys:
        keys = np.concatenate([keys, np.array(extra_keys, dtype=np.int64)])
        key_pos = np.concatenate([key_pos, np.array(extra_pos)])
    face_el = np.concatenate(face_el)
    return _Conforming(np.concatenate(faces), roots[face_el], face_el, np.concatenate(face_lat),
                       keys, key_pos, t_junctions=int(len(np.unique(hit))))


def _group_scores(h, parents, b_front, psi_front):
    """Importance-weighted variation the split of each parent resolved: collapse the smallest first."""
    kids = h.child[parents][:, None] + np.arange(4)
    var = (h.area[kids] * np.abs(b_front[kids] - b_front[parents][:, None])).sum(axis=1)
    return psi_front[parents] * var


class _Shading:
    """Gathered values at named points, each gathered once.

    A point is a vertex name and the normal it is shaded with (the input triangle's, or its
    interpolated corner normals on smooth faces): corners at one vertex with one normal share one
    gather, so the colours are continuous across every edge inside a flat or smooth region;
    faces meeting at a crease get their own.
    """

    def __init__(self, solution, kept_all, corner_normals, n_lat, on_event, cancel):
        self.solution, self.kept_all = solution, kept_all
        self.corner_normals, self.n_lat = corner_normals, n_lat
        self.on_event, self.cancel = on_event, cancel
        self.names = np.zeros((0, 7), dtype=np.int64)
        self.combined = np.zeros((0, 3))
        self.lighting = np.zeros((0, 3))

    def ids(self, roots, keys, pos, lat):
        """Point index of each (kept triangle roots (M,), names keys (M, 4), positions (M, 3),
        lattice barycentrics lat (M, 3))."""
        if len(roots) == 0:
            return np.zeros(0, dtype=np.int64)
        nrm = np.einsum("mk,mkc->mc", lat / self.n_lat, self.corner_normals[roots])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
        names = np.column_stack([keys, np.rint(nrm * 1e5).astype(np.int64)])
        uniq, first, inv = np.unique(names, axis=0, return_index=True, return_inverse=True)
        hit = _find(self.names, uniq)
        miss = np.flatnonzero(hit < 0)
        if len(miss):
            r = roots[first[miss]]
            pts = BakePoints(positions=pos[first[miss]], normals=nrm[first[miss]], triangles=self.kept_all[r])
            # everywhere: the mesh is split where gathered values change, which element values
            # (unseen points) do in steps at every element edge
            c, li = self.solution.evaluate(pts, self.on_event, self.cancel, pieces=True, everywhere=True)
            hit[miss] = len(self.names) + np.arange(len(miss))
            self.names = np.concatenate([self.names, uniq[miss]])
            self.combined = np.concatenate([self.combined, c])
            self.lighting = np.concatenate([self.lighting, li])
        return hit[inv.reshape(-1)]


def _element_points(lat, roots, canon, canon_pos, n_lat):
    """Names and positions of each element's corners and edge midpoints: (E, 6) rows, 0..2 corners,
    3..5 the midpoints of edges 0-1, 1-2, 2-0."""
    mids = (lat + np.roll(lat, -1, axis=1)) // 2
    pts = np.concatenate([lat, mids], axis=1).reshape(-1, 3)
    r = np.repeat(roots, 6)
    keys = _keys(pts, r, canon)
    return r, keys, _key_positions(keys, pts, r, canon_pos, canon_pos[canon], n_lat), pts


def _subdivide_lattice(lat):
    """(S, 3, 3) -> (4S, 3, 3) children at edge midpoints, in the hierarchy's child order."""
    v0, v1, v2 = lat[:, 0], lat[:, 1], lat[:, 2]
    m01, m12, m20 = (v0 + v1) // 2, (v1 + v2) // 2, (v2 + v0) // 2
    return np.stack([np.stack([v0, m01, m20], 1), np.stack([m01, v1, m12], 1),
                     np.stack([m20, m12, v2], 1), np.stack([m12, m20, m01], 1)], 1).reshape(-1, 3, 3)


def _piece_normals(split, tri_ids, pieces, cn):
    """(len(pieces), 3, 3) corner normals of the pieces, interpolated from their input triangles'."""
    slot = np.full(len(split.input_triangles), -1)
    slot[tri_ids] = np.arange(len(tri_ids))
    out = np.einsum("pkj,pjc->pkc", split.bary[pieces], cn[slot[split.parent[pieces]]])
    return out / np.maximum(np.linalg.norm(out, axis=2, keepdims=True), 1e-300)


def bake_meshes(result, objects, max_faces: int = 100_000, error_threshold: float = 0.01,
                quantity: str = "COMBINED", corner_normals=None, inspect: bool = False,
                max_depth: int = OUTPUT_MAX_DEPTH,
                weld_tolerance: float = WELD_TOLERANCE, on_event=None, cancel=None):
    """Conforming meshes over the solved leaves, one per object, coloured by the final gather.

    result: solver.bake's BakeResult. objects: list of (T,) int arrays of Scene.triangles
    indices, one per output object. quantity: 'COMBINED' or 'LIGHTING', the one whose error
    drives the mesh. corner_normals: None, or per object None or (T, 3, 3) unit normals at its
    triangles' corners (smooth faces: Cycles shades them with the interpolated split normal);
    default: each input triangle's own normal. inspect: measure the error of every face (else only
    of elements that may still split; the others' error is NaN).

    1. Output elements start as the solver's leaves. If their conforming mesh has more than
       max_faces faces (all objects together), sibling leaves whose split changed the
       importance-weighted radiosity least merge back into their parent until it fits; if even
       the input triangles do not fit, those are output.
    2. Every element's corners and edge midpoints are gathered. Where the midpoint value
       differs from the mean of its edge's ends (what the mesh's linear colours show there) by
       more than error_threshold x the object's brightest value, weighted by the element's
       importance relative to the mean importance of the surfaces a camera needs, the element is split at its midpoints (which become its
       children's corners, so no gather is wasted); repeated down to max_depth levels below
       the input triangle while the face budget allows. The solver's hierarchy is not changed.
    3. The final elements' conforming triangulation is split into objects.

    Returns (list of RefinedMesh, info dict: faces, vertices, t_junctions, budget_reached, ...).
    """
    t0 = time.perf_counter()
    sol = result.solution
    h = sol.hierarchy
    t = sol.transport
    v = sol.world_vertices  # output positions and gathered points are world space
    v_frame = np.asarray(sol.v, dtype=np.float64)  # the hierarchy's corners are in the solver's frame
    tris_all = np.asarray(sol.tris_all)
    to_kept = np.asarray(sol.to_kept)
    kept_tri = tris_all[to_kept >= 0]  # (kept, 3) vertex indices
    kept_all = np.flatnonzero(to_kept >= 0)  # kept index -> solver triangle (a piece where contacts cut)
    cuts = sol.split
    if cuts is not None:  # objects and their corner normals move to the pieces of their triangles
        given = [np.asarray(ids, dtype=np.int64) for ids in objects]
        objects = [cuts.pieces_of(ids) for ids in given]
        if corner_normals is not None:
            corner_normals = [None if cn is None else _piece_normals(cuts, ids, pieces, np.asarray(cn, float))
                              for ids, pieces, cn in zip(given, objects, corner_normals)]

    # the kept triangles of each object, and their welded corners
    owner = np.full(len(kept_tri), -1)
    canon = kept_tri.copy()
    for o, tri_ids in enumerate(objects):
        k = to_kept[np.asarray(tri_ids, dtype=np.int64)]
        k = k[k >= 0]
        owner[k] = o
        if len(k) == 0:
            continue
        vid = np.unique(kept_tri[k])
        p = v[vid]
        diag = float(np.linalg.norm(np.ptp(p, axis=0)))
        lab = weld(p, weld_tolerance * max(diag, 1e-300))
        remap = np.arange(len(v))
        remap[vid] = vid[lab]
        canon[k] = remap[kept_tri[k]]

    # per-element radiosity and importance density of the written (front) side
    b_node = t.pull(np.asarray(sol.b).mean(axis=1))[0::2]
    psi_node = (t.pull_sum(np.asarray(sol.psi).mean(axis=1)) / t.area_node)[0::2]

    out = t.leaves[owner[h.root[t.leaves]] >= 0]
    # lattice one level below the deepest element, so every element's edge midpoints are on it
    n_lat = 1 << (max(int(max_depth), int(h.level.max(initial=0))) + 1)

    def conform_solver(els):
        return _conform(h.root[els], _lattice(h, els, kept_tri, v_frame, n_lat), h.level[els], canon, v, n_lat)

    budget_reached = False
    coarsened = 0
    conf = conform_solver(out)
    for _ in range(MAX_COARSEN_ROUNDS):
        if len(conf.faces_key) <= max_faces:
            break
        budget_reached = True
        in_out = np.zeros(len(h), dtype=bool)
        in_out[out] = True
        par = np.unique(h.parent[out])
        par = par[par >= 0]
        par = par[in_out[h.child[par][:, None] + np.arange(4)].all(axis=1)]
        if len(par) == 0:
            break  # only input triangles left
        count = min(len(par), max(1, -(-(len(conf.faces_key) - max_faces) // 3)))
        pick = par[np.argsort(_group_scores(h, par, b_node, psi_node), kind="stable")[:count]]
        in_out[(h.child[pick][:, None] + np.arange(4)).ravel()] = False
        in_out[pick] = True
        coarsened += len(pick)
        out = np.flatnonzero(in_out)
        conf = conform_solver(out)

    # output elements in lattice form; src = the solver element each lies in, par = its parent's lattice
    e_root, e_lat, e_level, e_src = h.root[out], _lattice(h, out, kept_tri, v_frame, n_lat), h.level[out].astype(
        np.int64), out
    e_has_par = h.parent[out] >= 0
    e_par = np.zeros_like(e_lat)
    e_par[e_has_par] = _lattice(h, h.parent[out][e_has_par], kept_tri, v_frame, n_lat)
    top = psi_node[out].max(initial=0.0)
    imp_node = psi_node / top if top > 0 else np.zeros_like(psi_node)
    # refinement weighs the error by importance relative to its area-weighted mean over the
    # surfaces any camera needs (Smits' error x importance): average importance refines to the
    # threshold, more important surfaces further, surfaces no camera needs not at all
    seen = psi_node[out] > 0
    mean_imp = (psi_node[out] * h.area[out])[seen].sum() / max(h.area[out][seen].sum(), 1e-300)
    weight_node = psi_node / mean_imp if mean_imp > 0 else np.zeros_like(psi_node)
    kn = np.repeat(h.normal[:len(kept_tri), None], 3, axis=1)  # (kept, 3, 3) corner normals
    for tri_ids, cn in zip(objects, corner_normals or [None] * len(objects)):
        if cn is not None:
            k = to_kept[np.asarray(tri_ids, dtype=np.int64)]
            kn[k[k >= 0]] = np.asarray(cn, dtype=np.float64)[k >= 0]
    # every vertex is gathered, also where the solver would use patch values: the mesh is geometry
    # that may be looked at from anywhere, and a leaf too small to catch a camera ray has zero
    # importance even in the middle of the view
    gatherer = dataclasses.replace(sol, use_importance=False)
    shading = _Shading(gatherer, kept_all, kn, n_lat, on_event, cancel)
    value = "combined" if quantity == "COMBINED" else "lighting"
    split_rounds = 0
    splits = 0

    def surplus(lat, roots):
        """(S,) largest gap between the gathered value at an edge midpoint and its edge's mean."""
        r6, k6, p6, l6 = _element_points(lat, roots, canon, v, n_lat)
        ids = shading.ids(r6, k6, p6, l6).reshape(-1, 6)  # gathers first: it grows the arrays
        vals = getattr(shading, value)[ids]  # (S, 6, 3)
        ends = 0.5 * (vals[:, 0:3] + np.roll(vals[:, 0:3], -1, axis=1))
        return np.abs(vals[:, 3:6] - ends).max(axis=(1, 2))

    while True:
        splitting = not budget_reached and split_rounds < max_depth
        err = np.full(len(e_root), np.nan)
        if not splitting and not inspect:
            break
        # every corner is gathered (the mesh needs it anyway); the brightest sets the tolerance
        r3, l3 = np.repeat(e_root, 3), e_lat.reshape(-1, 3)
        k3 = _keys(l3, r3, canon)
        ids = shading.ids(r3, k3, _key_positions(k3, l3, r3, v, v[canon], n_lat), l3)
        corner_vals = getattr(shading, value)[ids].reshape(-1, 3, 3)
        peak = np.zeros(len(objects))
        np.maximum.at(peak, owner[e_root], corner_vals.max(axis=(1, 2)))
        tol = error_threshold * np.maximum(peak[owner[e_root]], 1e-300)
        # probe (gather at edge midpoints) what may split: an input triangle, or an element whose
        # parent's linear colours missed by more than the tolerance (its corners are the parent's
        # midpoints, so that costs no gather); with inspection, everything is measured
        may = (weight_node[e_src] > 0) & (e_level < max_depth)
        hp = np.flatnonzero(may & e_has_par)
        if len(hp):
            may[hp] = surplus(e_par[hp], e_root[hp]) * weight_node[e_src[hp]] > tol[hp]
        sel = np.arange(len(e_root)) if inspect else np.flatnonzero(may)
        if len(sel):
            err[sel] = surplus(e_lat[sel], e_root[sel])
        if not splitting or len(sel) == 0:
            break
        score = np.nan_to_num(err * weight_node[e_src] / tol)
        want = np.flatnonzero((score > 1.0) & may)
        if len(want) == 0:
            break
        want = want[np.argsort(-score[want], kind="stable")]
        count = min(len(want), (max_faces - len(conf.faces_key)) // 6)
        accepted = None
        while count > 0:
            split = np.zeros(len(e_root), dtype=bool)
            split[want[:count]] = True
            n_root = np.concatenate([e_root[~split], np.repeat(e_root[split], 4)])
            n_lat_e = np.concatenate([e_lat[~split], _subdivide_lattice(e_lat[split])])
            n_level = np.concatenate([e_level[~split], np.repeat(e_level[split] + 1, 4)])
            n_src = np.concatenate([e_src[~split], np.repeat(e_src[split], 4)])
            n_has = np.concatenate([e_has_par[~split], np.ones(4 * split.sum(), dtype=bool)])
            n_par = np.concatenate([e_par[~split], np.repeat(e_lat[split], 4, axis=0)])
            trial = _conform(n_root, n_lat_e, n_level, canon, v, n_lat)
            if len(trial.faces_key) <= max_faces:
                accepted = (n_root, n_lat_e, n_level, n_src, n_has, n_par, trial)
                break
            count //= 2
        if count < len(want):
            budget_reached = True
        if accepted is None:
            break
        e_root, e_lat, e_level, e_src, e_has_par, e_par, conf = accepted
        splits += count
        split_rounds += 1

    # colours at every face corner (fan centroids are gathered here)
    corner_roots = np.repeat(conf.face_root, 3)
    corner_ids = shading.ids(corner_roots, conf.keys[conf.faces_key.ravel()], conf.key_pos[conf.faces_key.ravel()],
                             conf.corner_lattice.reshape(-1, 3)).reshape(-1, 3)
    meshes = []
    face_owner = owner[conf.face_root]
    for o, tri_ids in enumerate(objects):
        sel = np.flatnonzero(face_owner == o)
        used, local = np.unique(conf.faces_key[sel], return_inverse=True)
        el = conf.face_element[sel]
        face_root, corner_bary = kept_all[conf.face_root[sel]], conf.corner_lattice[sel] / n_lat
        if cuts is not None:  # corners in the input triangle, not in its piece
            face_root, corner_bary = cuts.to_parent(face_root, corner_bary)
        meshes.append(RefinedMesh(
            triangles=np.asarray(tri_ids if cuts is None else given[o], dtype=np.int64),
            positions=conf.key_pos[used],
            faces=local.reshape(-1, 3),
            face_root=face_root,
            corner_bary=corner_bary,
            face_element=e_src[el],
            level=e_level[el],
            importance=imp_node[e_src[el]],
            combined=shading.combined[corner_ids[sel]],
            lighting=shading.lighting[corner_ids[sel]],
            error=err[el],
        ))
    info = {
        "faces": int(len(conf.faces_key)),
        "vertices": int(sum(len(m.positions) for m in meshes)),
        "elements": int(len(e_root)),
        "t_junctions": int(conf.t_junctions),
        "max_faces": int(max_faces),
        "budget_reached": bool(budget_reached),
        "coarsened": int(coarsened),
        "output_splits": int(splits),
        "points_gathered": int(len(shading.names)),
        "importance_mean": float(mean_imp / top) if top > 0 else 0.0,
        "seconds": time.perf_counter() - t0,
    }
    return meshes, info
