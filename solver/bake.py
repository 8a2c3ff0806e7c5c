"""The whole run: validate, detectors, first shot, link, refine/solve, final gather, report."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import corners
from . import lights as lightmod
from .detector import seen_points, trace_detectors
from .events import Reporter
from .gather import PARTS, gather_irradiance
from .estimate import pick, point_error, relative_rms, solution_part, work_to_threshold
from .contact import Split, split_contacts
from .frame import Frame
from .hierarchy import QUAD_BARY, Hierarchy, barycentric, triangle_frames
from .closure import ROW_SHARE, close
from .cluster import Clusters, build_clusters, faces_near, patch_groups, trapped_group
from .budget import element_budget, link_budget
from .linking import Relevance, initial_links, link_errors, new_elements, refine, split_plan
from .report import RunReport
from .scene import BakePoints, Scene, SceneError, Settings, check_input
from .solve import ROUND_TOLERANCE, TOLERANCE, Transport, solve_dual
from .visibility import RayCaster

MAX_REFLECTANCE = 0.999
ELEMENT_LIGHT_SAMPLES = 16
POINT_LIGHT_SAMPLES = 256
MAX_SAMPLE_TIMES = 8  # most times the rays and light samples a point of merged corners takes
MAX_ROUNDS = 12
# The error threshold is a target for the error the run report estimates at the bake points
# (estimate.py): a bake stops after the round whose change d at the bake points puts
# SOLUTION_PER_CHANGE x d at or under it. (Until 2026-12-22 it stopped at 3 d, and until
# 2026-12-24 d was the patches' summed |change| where the points look, 2-4x the points' own.)
EDGE_CLEARANCE = 5e-6  # of the diagonal: how far the gather keeps a point off an edge where its face ends
FACE_COS = 0.9999  # triangles sharing an edge with normals this close are one face
REFINE_SHARE = 0.05  # each round refines at least this share of the links (the worst)
MIN_GROWTH = 1.2  # a round growing leaves + links less than this has its change scaled up to it
# a round's estimate must be under this share of the larger of the two before, or refinement stops
# (not of the one two before alone: a lit room's floor went 0.011, 0.030, 0.011 and stopped there,
# a round before it met 0.004):
# the change has reached the noise of the sampling, which rounds (each ~2.3x the work) do not
# shrink (a furnished room at 0.004: 0.67, 0.65, 0.67, 0.55, 0.58, 0.43 % from 4.8k to 302k
# elements and 100 s; the Cornell box falls ~8 % a round, 0.81-0.85 over two)
STALL_SHARE = 0.9
# near that floor the estimate still falls, but far slower than the work grows (the Cornell box
# with importance: 0.84, 0.68, 0.60 % as the work went 232k, 451k, 972k; at 0.002 it ran on to
# 1M elements and the 245 s time limit, 0.49 % in view, where the round at 0.68 % had 0.46 %):
# when the rate from the larger of the two rounds before to this one (estimate ~ work^-slope)
# says the threshold needs more than SLOW_WORK times the work of the round just done, it stops
SLOW_WORK = 16.0
ESCAPE_RAYS = 16
EMITTER_ESCAPE_RAYS = 1 << 14  # rays per side shared by the emitters by power (at most 1024 per point)
COARSE_ADMISSIBLE = 2.0  # the coarse solve's admissibility (cluster.ADMISSIBLE for the links kept): 1.9 links a patch
# (1.4 bakes the Cornell box at 0.80 % in view instead of 0.94 %, but its coarse solve takes 2.2x as long at 192k)
# the coarse solve only weighs which pairs can matter: its rows close to ~1 % of B, its CG to 1e-5
COARSE_ROW_SHARE = 1e-2
COARSE_TOLERANCE = 1e-5
RELEVANT_SHARE = 0.015  # of the error threshold's share of the response per root patch: what an unsplit pair may hold
CORNER_INSET = 0.01  # of the way to the centre: where first_shot samples an element's corners


@dataclass
class BakeResult:
    combined: np.ndarray  # (P, 3) outgoing radiance, emission included
    lighting: np.ndarray  # (P, 3) irradiance / pi
    report: dict
    hierarchy: Hierarchy | None = None
    solution: "Solution | None" = None  # the solved hierarchy, for evaluating more points

    def evaluate(self, points: BakePoints, on_event=None, cancel=None):
        """(combined, lighting) at further points on the solved scene (texels, refined-mesh vertices)."""
        return self.solution.evaluate(points, on_event, cancel)


@dataclass
class View:
    """What the detectors see, for the final gather: with importance on it runs only at points
    a camera looks at (the gathered value is what the detector reads; elsewhere it changes no
    response, and the hierarchy's own value stands), unless gather_unseen."""
    sides: np.ndarray  # (2 roots,) bool: input-triangle sides some camera ray hits
    cameras: list  # the detectors, in the solver's frame
    gather_unseen: bool = False
    # (2 roots,) bool: sides trapped under an emitter (the ceiling right over a lamp 1 cm under
    # it), gathered though no camera sees them: their leaves get their light through a slit
    # that low importance leaves to a cluster link's few rays, and at one seed in three such a
    # ceiling baked 0.01 for Cycles' 19.5
    trapped: np.ndarray | None = None

    def looks_at(self, root_side, seen) -> np.ndarray:
        """(P,) bool: points on a side a camera ray hits or a trapped side (root_side: 2 root +
        side, or -1), or themselves in a camera's view (seen: seen_points of them)."""
        marked = self.sides if self.trapped is None else self.sides | self.trapped
        hit = np.where(root_side >= 0, marked[np.maximum(root_side, 0)], False)
        return hit | seen


@dataclass
class Solution:
    """Everything the final gather needs, kept so more points can be gathered after the bake."""
    scene: Scene
    settings: Settings
    v: np.ndarray
    tris_all: np.ndarray
    to_kept: np.ndarray
    rho_all: np.ndarray
    emit_all: np.ndarray
    face_ends: np.ndarray  # (T', 3) bool: edges where a face ends (the gather keeps points off them)
    hierarchy: Hierarchy
    transport: Transport
    b: np.ndarray  # (2 leaves, channels) radiosity per leaf side
    psi: np.ndarray  # (2 leaves, channels) importance per leaf side
    direct: np.ndarray  # (elements, 2, channels) first-shot irradiance
    use_importance: bool
    clusters: Clusters
    lights: list
    environment: np.ndarray
    channels: int
    split: Split | None = None  # input triangles cut along contact outlines (tris_all are the pieces)
    frame: Frame | None = None  # v and every position below are in this frame (solver.frame)
    view: View | None = None  # with importance: where the final gather runs

    @property
    def world_vertices(self) -> np.ndarray:
        """v in world space: the input's own vertices exactly, then the contact cuts' new ones."""
        w = self.frame.to_world(self.v)
        given = np.asarray(self.scene.vertices, dtype=np.float64).reshape(-1, 3)
        ok = np.isfinite(given).all(axis=1)
        w[:len(given)][ok] = given[ok]
        return w

    def cut_lines(self):
        """The contact cuts (solver.contact) as (input triangle (S,), world ends (S, 3), (S, 3),
        height of the outline above the face (S,), metres)."""
        if self.split is None:
            return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        par, a, c, height = self.split.cut_lines()
        t = np.asarray(self.scene.vertices, dtype=np.float64)[np.asarray(self.scene.triangles)[par]]
        return par, np.einsum("nk,nkc->nc", a, t), np.einsum("nk,nkc->nc", c, t), height * self.frame.size

    def evaluate(self, points: BakePoints, on_event=None, cancel=None, pieces: bool = False,
                 everywhere: bool = False):
        """points (world space) on Scene.triangles, or with pieces=True on this solution's tris_all;
        everywhere: gather at every point, also where no camera looks (see View)."""
        rep = Reporter(on_event, cancel)
        report = RunReport(self.settings)
        points = self.frame.points(points)
        if self.split is None or pieces:
            points, broken = _clean_points(points, self.v, rep, self.tris_all, self.to_kept >= 0)
        else:
            points, broken = _clean_points(points, self.v, rep, self.split.input_triangles, self.split.input_usable)
            points = BakePoints(points.positions, points.normals, self.split.place(points.triangles, points.positions))
        caster = RayCaster(self.v, self.tris_all[self.to_kept >= 0], self.settings.threads)
        try:
            rng = np.random.default_rng(self.settings.seed + 1)
            res = _reconstruct(points, self.tris_all, self.v, self.to_kept, self.rho_all, self.emit_all, self.face_ends,
                               self.hierarchy, self.transport, self.b, self.psi, self.direct,
                               self.use_importance, self.clusters, self.lights, self.environment, caster, rng,
                               self.channels, rep, report, view=None if everywhere else self.view)
            return tuple(np.where(broken[:, None], 0.0, x) for x in res)
        finally:
            caster.close()


def _relevance(h, clusters, caster, rng, rep, system, error_threshold, max_links) -> Relevance:
    """Where the first links may stay coarse: a dual solve on links that leave partly visible
    pairs unsplit, 16 shadow rays each (with 4, which had spread importance, the Cornell box's
    bakes over 12 seeds at threshold 0.01 came out 0.822 % in view against 0.742 %, and the
    curve of error against time lay 0.04-0.10 % higher), gives every root patch its
    reflectance x importance density and radiosity;
    each pair may then hold RELEVANT_SHARE of the error threshold's share of the response per
    root patch (per patch, the threshold does not depend on how coarse the coarse links are;
    0.003 of the 5x larger thresholds before 2026-12-22 baked 192k triangles with the in-view
    bias of the finer coarse links' 0.1 per link)."""
    coarse, _ = initial_links(h, clusters, caster, rng, rep, lambda f: rep.progress("link", 0.1 + 0.1 * f),
                              max_links, split_partial=False, admissible_ratio=COARSE_ADMISSIBLE)
    t, rho, emitted, r = system(coarse, row_share=COARSE_ROW_SHARE)
    b, psi, _, _, response, _ = _dual_solve(t, rho, emitted, r, None, COARSE_TOLERANCE, rep.check, caster.threads)
    # nothing is split yet: the leaves are the root patches
    patch = (2 * h.root[t.leaves][:, None] + np.arange(2)).reshape(-1)
    weight, radiosity = np.zeros(t.n), np.zeros(t.n)
    weight[patch] = (rho * psi / t.area_leaf[:, None]).mean(axis=1)
    radiosity[patch] = np.maximum(b, 0.0).mean(axis=1)
    threshold = RELEVANT_SHARE * error_threshold * max(response, 0.0) / max(t.n, 1)
    rel = Relevance.of_patches(clusters, weight, radiosity, threshold)
    rel.coarse_links = len(coarse)
    return rel


def _dual_solve(t, rho, emitted, r, guess_b, tolerance, check, threads, guess_psi=None):
    """Radiosity and (with detector values r) importance on one hierarchy, and the response
    pair <R, B>, <E, Psi>; without r, Psi is the leaf area (view-independent)."""
    b, stats_b, psi, stats_p = solve_dual(t, rho, emitted, r, guess_b, guess_psi, check, tolerance, threads)
    if r is None:
        psi = np.repeat(t.area_leaf[:, None], rho.shape[1], axis=1)
        resp = float((psi * b).sum(axis=0).mean())
        return b, psi, stats_b, [], resp, resp
    return (b, psi, stats_b, stats_p, float((r[:, None] * b).sum(axis=0).mean()),
            float((emitted * psi).sum(axis=0).mean()))


def _corner_shares(at, inverse, value, sel):
    """Each bake point's weight in the mean written at its position at (its corners there over
    all corners there: the POINT domain; inverse maps corners to points), and the sum of the
    squared means (RGB) at the positions of the points sel."""
    multiplicity = np.bincount(inverse, minlength=len(at))
    corners = np.bincount(at, weights=multiplicity)
    share = multiplicity / corners[at]
    mean = np.stack([np.bincount(at, weights=share * value[:, c], minlength=len(corners))
                     for c in range(value.shape[1])], 1)
    return share, float((mean[np.unique(at[sel])] ** 2).sum())


def _change_at_points(t, b, prev, direct, rho, patch, in_view):
    """Relative RMS change of the reflected light at the bake points' leaf patches `patch` that
    the round which turned prev into b made (in view only, if given): the transport carries
    the change of the sources to the receivers as the final gather will."""
    if in_view is not None:
        patch = patch[in_view]
    if len(patch) == 0:
        return 0.0
    light = rho[patch] * (t.irradiance(b)[patch] + direct[t.leaves].reshape(-1, b.shape[1])[patch])
    moved = rho[patch] * t.irradiance(b - prev)[patch]
    return relative_rms(moved, light)


def _nudge(pos, tri, on, v, tris_all, face_ends, caster):
    """Points moved off the edges of their triangles (tris_all[tri]) into the face: 1e-5 of the
    diagonal toward the centroid, and then, where that leaves a point closer than EDGE_CLEARANCE to
    an edge where its face ends (no coplanar triangle beyond it), straight off that edge (moved
    toward the centroid only, a corner of a 0.1 mm x 0.5 m strip under a ceiling went along the
    strip, stayed on the ceiling's plane and saw nothing). Points off any triangle stay."""
    tv = v[tris_all[np.clip(tri, 0, None)]]
    _, normal, centre = triangle_frames(tv)
    span = np.linalg.norm(centre - pos, axis=1, keepdims=True)
    p = pos + (centre - pos) * np.minimum(1e-5 * caster.diagonal / np.maximum(span, 1e-300), 0.5)
    ends = face_ends[np.clip(tri, 0, None)]  # (P, 3): edge k (opposite corner k) ends the face
    clear = EDGE_CLEARANCE * caster.diagonal
    for k in range(3):
        a, b = tv[:, (k + 1) % 3], tv[:, (k + 2) % 3]
        inward = np.cross(normal, b - a)  # in the plane, toward corner k (counter-clockwise order)
        inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-300)
        inward *= np.sign(np.einsum("nc,nc->n", tv[:, k] - a, inward))[:, None]
        short = np.maximum(clear - np.einsum("nc,nc->n", p - a, inward), 0.0)
        p += (ends[:, k] * short)[:, None] * inward
    return np.where(on[:, None], p, pos)


def _same_points(where, tri_ids, normals, pos, tri, nrm, diagonal, tol=1e-4):
    """(Q,) for each partner place (where, on triangle tri_ids, side normal normals) the bake
    point (pos, tri, nrm) at the same place on the same triangle side (within tol x diagonal), or -1.
    Places are matched in cells of 10 tol; a pair that a cell's face parts is found in the cells
    shifted by half of one (of the Cornell box's partners with a point of their plane at their
    place, a quarter were parted so)."""
    grid = 10.0 * tol * diagonal
    same = np.full(len(where), -1)
    for shift in (0.0, 0.5):
        keys = np.concatenate([np.column_stack([tri, np.floor(pos / grid + shift)]),
                               np.column_stack([tri_ids, np.floor(where / grid + shift)])]).astype(np.int64)
        _, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        point_of = np.full(inverse.max(initial=-1) + 1, -1)
        point_of[inverse[:len(pos)]] = np.arange(len(pos))
        found = point_of[inverse[len(pos):]]
        k = np.maximum(found, 0)
        close = np.linalg.norm(pos[k] - where, axis=1) < tol * diagonal
        facing = np.einsum("nc,nc->n", nrm[k], normals) > 0.999
        same = np.where((same < 0) & (found >= 0) & close & facing, found, same)
    return same


def _reusable(where, tri_ids, normals, places, pos, tri, nrm, gathered_at, caster):
    """(Q,) for each partner place (where, on triangle tri_ids, side normal normals, sampled at
    places) the bake point (pos, tri, nrm, sampled at gathered_at) that stands for it, or -1:
    one on the same triangle side (a wall's own corner at a floor's corner), or on another
    triangle of its plane whose sample place its own sees (the floor's fan around a vertex at a
    wall's foot, where a Blender corner lies on one triangle of its face; not the floor under a
    block beside it). 373 of the Cornell box's 657 partners gathered anew were the latter."""
    same = _same_points(where, tri_ids, normals, pos, tri, nrm, caster.diagonal)
    # in place of the triangle, the direction it faces (the wall's and the floor's corners at a
    # vertex are then apart). A second pass catches what the first cannot: where two points of
    # one direction share a place (the floor's corners under a block and beside it) _same_points
    # offers the last, so the reversed order offers the other; and a normal on a bin's edge
    # falls inside the bins shifted by half of one
    for order, shift in ((np.arange(len(pos)), 0.0), (np.arange(len(pos))[::-1], 0.5)):
        key_q, key_p = _direction_key(normals, shift), _direction_key(nrm, shift)
        other = np.flatnonzero(same < 0)
        alike = _same_points(where[other], key_q[other], normals[other], pos[order], key_p[order], nrm[order],
                             caster.diagonal)
        found = np.flatnonzero(alike >= 0)
        offered = order[alike[found]]
        sees = caster.visible(places[other[found]], gathered_at[offered])
        same[other[found[sees]]] = offered[sees]
    return same


def _direction_key(normals, shift=0.0):
    """(N,) int64 naming each unit normal's direction to a hundredth (bins moved by shift of one)."""
    q = np.floor(np.asarray(normals) * 100.0 + shift).astype(np.int64) + 128
    return (q[:, 0] * 256 + q[:, 1]) * 256 + q[:, 2]


def _face_ends(v, tris):
    """(T, 3) bool: edge k of each triangle (opposite corner k) is not shared with a coplanar
    triangle facing the same way: the face ends there (a room's corner, an object's rim)."""
    tv = v[tris]
    _, normal, _ = triangle_frames(tv)
    a = np.roll(tv, -1, axis=1).reshape(-1, 3)  # edge k runs from corner k+1 to corner k+2
    b = np.roll(tv, 1, axis=1).reshape(-1, 3)
    d = np.sign(a - b)
    a_first = d[np.arange(len(d)), np.argmax(d != 0, axis=1)] < 0  # lexicographic order of the ends
    key = np.concatenate([np.where(a_first[:, None], a, b), np.where(a_first[:, None], b, a)], axis=1)
    _, edge = np.unique(key, axis=0, return_inverse=True)
    edge = edge.reshape(-1)
    # every pair of uses of one edge (few per edge): coplanar and facing the same way continues the face
    order = np.argsort(edge, kind="stable")
    start = np.searchsorted(edge[order], edge[order])
    count = np.bincount(edge)[edge[order]]
    me = np.repeat(order, count)
    other = order[np.repeat(start, count) + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)]
    n = np.repeat(normal, 3, axis=0)
    same = (me != other) & (np.einsum("nc,nc->n", n[me], n[other]) > FACE_COS)
    continues = np.zeros(len(edge), dtype=bool)
    continues[me[same]] = True
    return ~continues.reshape(-1, 3)


def _unit_bary(b):
    b = np.clip(b, 0, 1)
    return b / np.maximum(b.sum(axis=1, keepdims=True), 1e-300)


def _validate_settings(s: Settings, scene: Scene | None = None, points: BakePoints | None = None):
    """One-line SceneError for settings, array shapes or cameras that cannot work (before any work)."""
    def number(name, x, ok, want, integer=False):
        real = isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
        if not (real and np.isfinite(x) and ok(x) and (not integer or float(x).is_integer())):
            raise SceneError(f"{name} must be {want} (got {x!r})")

    number("error_threshold", s.error_threshold, lambda x: x > 0, "a number > 0")
    number("max_elements", s.max_elements, lambda x: x >= 0, "a whole number >= 0 (0 = from the memory available)",
           True)
    number("max_links", s.max_links, lambda x: x >= 0, "a whole number >= 0 (0 = from the memory available)", True)
    number("time_limit", s.time_limit, lambda x: x >= 0, "a finite number of seconds >= 0 (0 = no limit)")
    number("seed", s.seed, lambda x: x >= 0, "a whole number >= 0", True)
    number("threads", s.threads, lambda x: x >= 1, "a whole number >= 1", True)
    if scene is not None and points is not None:
        check_input(scene, points)


def _clean_scene(scene: Scene, rep: Reporter):
    """Finite, non-degenerate triangles; reflectance in [0, 0.999]; emission finite and >= 0."""
    v = np.asarray(scene.vertices, dtype=np.float64).reshape(-1, 3)
    tris = np.asarray(scene.triangles, dtype=np.int64).reshape(-1, 3)
    if len(tris) and (tris.min() < 0 or tris.max() >= len(v)):
        raise SceneError("triangle indices out of range")
    rho_in = np.asarray(scene.reflectance, dtype=np.float64).reshape(-1, 3)
    emit_in = np.asarray(scene.emission, dtype=np.float64).reshape(-1, 3)
    for what, a in (("reflectance", rho_in), ("emission", emit_in)):
        if not np.isfinite(a).all():
            rep.warn("export", f"non-finite {what} on {int((~np.isfinite(a)).any(1).sum())} triangles set to 0")
    rho = np.where(np.isfinite(rho_in), rho_in, 0.0)
    emit = np.where(np.isfinite(emit_in), emit_in, 0.0)
    finite = np.isfinite(v[tris]).all(axis=(1, 2)) if len(tris) else np.zeros(0, bool)
    if (~finite).any():
        rep.warn("export", f"{int((~finite).sum())} triangles with NaN/inf coordinates ignored")
    # a non-finite vertex would poison the scene's bounding box (ray offsets, embree's frame);
    # only the ignored triangles use it, so any finite position will do
    bad_v = ~np.isfinite(v).all(axis=1)
    if bad_v.any():
        v = v.copy()
        v[bad_v] = v[~bad_v][0] if (~bad_v).any() else 0.0
    t = np.where(finite[:, None, None], v[tris], 0.0)
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    extent = np.linalg.norm(np.ptp(t[finite].reshape(-1, 3), axis=0)) if finite.any() else 0.0
    usable = finite & (area > (1e-14 * extent) ** 2) & (area > 0)
    if (finite & ~usable).any():
        rep.warn("export", f"{int((finite & ~usable).sum())} zero-area triangles take no part in transport")
    # a face given twice (same corners, either winding) is one surface: light it once, or the room
    # sees it twice; the brightest copy stays, points on the others bake on it (_clean_points)
    twin = _twins(v, tris, usable, prefer=emit.sum(axis=1))
    copies = np.flatnonzero(usable & (twin != np.arange(len(tris))))
    if len(copies):
        usable[copies] = False
        rep.warn("export", f"{len(copies)} duplicate triangles (the same corners as another) lit once")
    if (rho >= 1).any():
        rep.warn("export", f"reflectance >= 1 on {int((rho >= 1).any(1).sum())} triangles clamped to {MAX_REFLECTANCE}")
    if (rho < 0).any() or (emit < 0).any():
        rep.warn("export", "negative reflectance or emission set to 0")
    # below 1e-9 a reflectance is black to any display, and 1/rho must not overflow in the solve
    rho = np.where(rho < 1e-9, 0.0, np.minimum(rho, MAX_REFLECTANCE))
    emit = np.maximum(emit, 0.0)
    return v, tris, rho, emit, usable


def _twins(v, tris, usable, extra=None, prefer=None):
    """(T,) for each usable (and ``extra``) triangle the usable one with the same corners (in any
    order, to 1e-9 of the usable geometry's extent) that stands for them all: the highest
    ``prefer``, then the first; -1 where there is none."""
    twin = np.full(len(tris), -1)
    ids = np.flatnonzero(usable if extra is None else usable | extra)
    if not len(ids) or not usable.any():
        return twin
    extent = max(float(np.linalg.norm(np.ptp(v[tris[usable]].reshape(-1, 3), axis=0))), 1e-300)
    r = np.round(v[tris[ids]] / extent * 1e9).astype(np.int64)
    order = np.lexsort((r[:, :, 2], r[:, :, 1], r[:, :, 0]), axis=-1)
    key = r[np.arange(len(ids))[:, None], order].reshape(-1, 9)
    inv = np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)
    u = usable[ids]
    u_ids, u_inv = ids[u], inv[u]
    p = np.zeros(len(u_ids)) if prefer is None else np.asarray(prefer, dtype=np.float64)[u_ids]
    o = np.lexsort((u_ids, -p, u_inv))  # by group, then the highest prefer, then the first
    g = u_inv[o]
    lead = np.concatenate([[True], g[1:] != g[:-1]])
    first = np.full(inv.max() + 1, -1)
    first[g[lead]] = u_ids[o][lead]
    twin[ids] = first[inv]
    return twin


def _clean_points(points: BakePoints, v: np.ndarray, rep: Reporter, tris=None, usable=None):
    """Bake points with a NaN/inf position or normal are not gathered; points on a duplicate
    triangle bake on the one it copies. Returns (clean points, broken mask)."""
    pos = np.asarray(points.positions, dtype=np.float64).reshape(-1, 3)
    nrm = np.asarray(points.normals, dtype=np.float64).reshape(-1, 3)
    broken = ~(np.isfinite(pos).all(axis=1) & np.isfinite(nrm).all(axis=1))
    if tris is not None and len(tris):
        on = np.asarray(points.triangles, dtype=np.int64)
        twin = _twins(v, tris, usable, np.isfinite(v[tris]).all(axis=(1, 2)) & ~usable)
        moved = (on >= 0) & (on < len(tris))
        moved[moved] = twin[on[moved]] >= 0
        if moved.any():
            on = on.copy()
            on[moved] = twin[on[moved]]
            points = BakePoints(points.positions, points.normals, on)
    if not broken.any():
        return points, broken
    rep.warn("export", f"{int(broken.sum())} bake points with NaN/inf position or normal baked as 0")
    pos, nrm = pos.copy(), nrm.copy()
    pos[broken], nrm[broken] = v[0] if len(v) else 0.0, (0.0, 0.0, 1.0)
    tri = np.where(broken, -1, np.asarray(points.triangles, dtype=np.int64))
    return BakePoints(pos, nrm, tri), broken


def _emits(emit, usable, lights, env):
    powered = [lt for lt in lights if np.max(getattr(lt, "power", getattr(lt, "strength", 0))) > 0]
    return (emit[usable].max(initial=0) > 0) or bool(powered) or np.max(env) > 0, powered


def _grey(rho, emit, lights, env):
    cols = [rho, emit, np.asarray(env, dtype=np.float64)[None]]
    cols += [np.asarray(getattr(lt, "power", getattr(lt, "strength", np.zeros(3))), dtype=np.float64)[None] for lt in lights]
    return all(np.allclose(c[:, 0:1], c, rtol=1e-12, atol=0) for c in cols)


def bake(scene: Scene, points: BakePoints, settings: Settings | None = None, on_event=None, cancel=None) -> BakeResult:
    settings = settings or Settings()
    rep = Reporter(on_event, cancel)
    report = RunReport(settings)
    _validate_settings(settings, scene, points)
    rep.status("export", "checking the scene", 0.0)
    world_scene = scene
    frame = Frame.of(scene.vertices, scene.triangles)
    scene, points = frame.scene(scene), frame.points(points)
    v, tris_all, rho_all, emit_all, usable = _clean_scene(scene, rep)
    points, broken = _clean_points(points, v, rep, tris_all, usable)
    split = split_contacts(v, tris_all, usable, prefer=emit_all.sum(axis=1))
    if split is not None:
        # from here on the triangles are the pieces; points move to the piece they lie in
        v, tris_all = split.vertices, split.triangles
        rho_all, emit_all = split.extend(rho_all), split.extend(emit_all)
        usable = split.extend(usable) & (split.cover < 0)
        points = BakePoints(points.positions, points.normals, split.place(points.triangles, points.positions))
        report.contact_cuts = {"triangles": int(split.cut.sum()), "pieces": int(split.cut[split.parent].sum()),
                               "coincident": int((split.cover >= 0).sum())}
        if (split.cover >= 0).any():
            rep.warn("export", f"{int((split.cover >= 0).sum())} pieces of faces lying on other faces lit once")
    env = np.maximum(np.nan_to_num(np.asarray(scene.environment, dtype=np.float64)), 0.0)
    emits, lights = _emits(emit_all, usable, scene.lights, env)
    if not emits:
        raise SceneError("nothing emits light: no emissive faces, no powered lights and a black world")
    kept = np.flatnonzero(usable)
    if len(kept) == 0:
        raise SceneError("the scene has no usable faces")
    to_kept = np.full(len(tris_all), -1)
    to_kept[kept] = np.arange(len(kept))
    tris, rho_t, emit_t = tris_all[kept], rho_all[kept], emit_all[kept]
    channels = 1 if _grey(rho_t, emit_t, lights, env) else 3
    if channels == 1:
        report.skip("colour", "grey scene: one channel solved instead of three")
    rho_c, emit_c = rho_t[:, :channels], emit_t[:, :channels]
    rng = np.random.default_rng(settings.seed)
    caster = RayCaster(v, tris, settings.threads)
    h = Hierarchy(v[tris])
    total_area = float(h.area.sum())
    have_direct = bool(lights) or env.max() > 0
    if not lights:
        report.skip("lights", "no powered lights: no light pass")
    if env.max() <= 0:
        report.skip("environment", "black world: no environment rays")
    try:
        # detectors -> importance
        hits = None
        if settings.use_importance:
            if scene.detectors:
                rep.status("detector", "tracing camera rays", 0.02)
                hits = trace_detectors(scene.detectors, caster, v, tris)
                if len(hits.weight) == 0:
                    rep.warn("detector", "no camera sees any surface: baking view-independently")
                    hits = None
            else:
                rep.warn("detector", "no camera: baking view-independently (importance off)")
        in_view = None  # (2 roots,) face sides the camera sees: the points the final estimate is for
        view = None
        if hits is None:
            report.skip("importance", "view-independent bake (importance off or no camera)")
            report.importance = False
        else:
            report.importance = True
            in_view = np.bincount(2 * hits.triangle + hits.side, minlength=2 * len(tris)) > 0
            view = View(in_view, list(scene.detectors), settings.gather_unseen)

        # first shot from lights and the world, per element side
        def element_direct(ids):
            out = np.zeros((len(ids), 2, channels))
            if not have_direct or len(ids) == 0:
                return out
            q = len(QUAD_BARY)
            pts = np.einsum("qk,nkc->nqc", QUAD_BARY, h.tri[ids]).reshape(-1, 3)
            for side, sign in ((0, 1.0), (1, -1.0)):
                nrm = np.repeat(h.normal[ids] * sign, q, 0)
                e = lightmod.direct_irradiance(pts, nrm, lights, env, caster, rng, ELEMENT_LIGHT_SAMPLES, rep)
                out[:, side] = e.reshape(len(ids), q, 3).mean(axis=1)[:, :channels]
            return out

        def element_escape(ids):
            """(n, 2) share of each side's cosine-weighted hemisphere that leaves the scene.

            The closure scales every element's form factors to 1 - this, so an emitter's
            estimate sets how much of its light the whole scene gets: emitters cast more rays."""
            out = np.zeros((len(ids), 2))
            q = len(QUAD_BARY)
            # rays per point by the element's share of the emitted power: 16, 64, 256 or 1024
            power = emit_t[h.root[ids]].sum(axis=1) * h.area[ids]
            share = power / max(float((emit_t.sum(axis=1) * h.area[:h.n_roots]).sum()), 1e-300)
            want = np.clip(EMITTER_ESCAPE_RAYS * share / q, ESCAPE_RAYS, 1024)
            rays_of = ESCAPE_RAYS * 4 ** np.round(np.log(want / ESCAPE_RAYS) / np.log(4)).astype(int)
            for rays in np.unique(rays_of):
                sel = np.flatnonzero(rays_of == rays)
                pts = np.einsum("qk,nkc->nqc", QUAD_BARY, h.tri[ids[sel]]).reshape(-1, 3)
                for side, sign in ((0, 1.0), (1, -1.0)):
                    nrm = np.repeat(h.normal[ids[sel]] * sign, q, 0)
                    e = lightmod.direct_irradiance(pts, nrm, [], np.full(3, 1 / np.pi), caster, rng, int(rays), rep)
                    out[sel, side] = e[:, 0].reshape(len(sel), q).mean(axis=1)
            return out

        rep.status("direct", "first shot from lights and world", 0.05)
        direct = element_direct(np.arange(len(h)))
        escape = element_escape(np.arange(len(h)))
        rep.status("link", f"clustering and linking {h.n_roots} input faces", 0.1)
        groups = patch_groups(h, caster, rng)
        clusters = build_clusters(h, groups)
        if view is not None:
            view.trapped = _trapped_by_emitters(h, trapped_group(groups), emit_c)
        max_links, links_trimmed = link_budget(settings.max_links)
        max_elements, elements_trimmed = element_budget(settings.max_elements)
        for what, asked, trimmed, got in (("link", settings.max_links, links_trimmed, max_links),
                                          ("element", settings.max_elements, elements_trimmed, max_elements)):
            if trimmed:
                rep.warn("link", f"{what} budget of {asked} is more than the memory available holds: {got}")

        def system(links, scale_prev=None, row_share=ROW_SHARE):
            """The transport on the current leaves with its closure (a new leaf's scaling starts
            from its parent's), and per leaf patch reflectance, emission and detector values."""
            t = Transport(h, links, clusters)
            t.threads = caster.threads
            leaves = t.leaves
            root = h.root[leaves]
            rho = np.repeat(rho_c[root], 2, axis=0)
            emitted = np.repeat(np.pi * emit_c[root], 2, axis=0) + rho * direct[leaves].reshape(-1, channels)
            start = None
            if scale_prev is not None:
                was = np.where(leaves < len(scale_prev), leaves, h.parent[leaves])
                start = scale_prev[was].reshape(-1, 2)
            close(t, escape[leaves].reshape(-1), start, float(rho_c.max(initial=0.0)), row_share)  # sets scalings on t
            r = None
            if hits is not None:
                pos = np.full(len(h), -1)
                pos[leaves] = np.arange(len(leaves))
                where = 2 * pos[h.locate(hits.triangle, hits.bary)] + hits.side
                r = np.bincount(where, weights=hits.weight, minlength=t.n)
            return t, rho, emitted, r

        relevance = None
        if hits is not None:
            relevance = _relevance(h, clusters, caster, rng, rep, system, settings.error_threshold, max_links)
        links, capped = initial_links(h, clusters, caster, rng, rep,
                                      lambda f: rep.progress("link", 0.2 + 0.1 * f), max_links, relevance=relevance)
        report.link_budget = {"max_links": max_links, "max_elements": max_elements, "first_links": len(links),
                              "first_links_capped": capped}
        if relevance is not None:
            report.link_budget.update(coarse_links=relevance.coarse_links, loose_links=relevance.loose_links)
            if relevance.loose_links:
                report.skip("splitting", f"{relevance.loose_links} cluster pairs linked unsplit: a coarse solve "
                            f"bounds their importance-weighted error below {RELEVANT_SHARE:g} x the error "
                            "threshold's share of the response per root patch")
        if capped:
            rep.warn("link", f"link budget of {max_links} reached while linking: {len(links)} coarse first links")
        report.add_stage("link")

        t0 = time.perf_counter()
        # bake points as (input triangle, barycentric, side) for locating them among the leaves
        bp_tri = to_kept[np.clip(np.asarray(points.triangles, dtype=np.int64), 0, len(to_kept) - 1)]
        bp_ok = (np.asarray(points.triangles) >= 0) & (bp_tri >= 0)
        bake_root = bp_tri[bp_ok]
        bake_bary = _unit_bary(barycentric(v[tris[bake_root]], np.asarray(points.positions, float)[bp_ok]))
        bake_side = (np.einsum("nc,nc->n", np.asarray(points.normals, float)[bp_ok], h.normal[bake_root]) < 0)

        def pos_of(root_ids, bary):
            where = np.full(len(h), -1)
            where[h.leaves()] = np.arange(len(h.leaves()))
            return where[h.locate(root_ids, bary)]

        b_node_prev = None
        scale_prev = None  # (elements, 2 sides, 2) the round before's closure scalings of each leaf side
        point_change = []  # per round: the change it made at the bake points (reported)
        estimates = []  # per round: the estimated error the stopping rule sees
        works = []  # per round: leaves + links
        bake_in_view = None if in_view is None else in_view[2 * bake_root + bake_side]
        eps = None
        work_before = 0
        budget_hit = False
        links_full = False
        cut = False
        for rnd in range(MAX_ROUNDS + 1):
            t, rho, emitted, r = system(links, scale_prev)
            leaves = t.leaves
            scale_prev = np.ones((len(h), 2, 2))
            scale_prev[leaves] = np.stack([t.unsure_scale, t.scale], 1).reshape(-1, 2, 2)
            # radiosity starts from the round before (a new leaf from its parent's value);
            # importance from R / d, which keeps it exactly 0 where no path from a camera leads
            # (started from the round before, such patches came out at -1e-22)
            guess_b = None
            if b_node_prev is not None:
                was = 2 * np.where(leaves < len(b_node_prev) // 2, leaves, h.parent[leaves])
                guess_b = b_node_prev[np.repeat(was, 2) + np.tile([0, 1], len(leaves))]
            b, psi, stats_b, stats_p, resp_rb, resp_epsi = _dual_solve(t, rho, emitted, r, guess_b, ROUND_TOLERANCE,
                                                                      rep.check, caster.threads)
            response = max(resp_rb, 1e-300)
            rho_node = t.from_roots(np.repeat(rho_c, 2, axis=0))
            b_node = np.stack([t.pull(b[:, c]) for c in range(channels)], 1)
            psi_node = np.stack([t.pull_sum(psi[:, c]) for c in range(channels)], 1) / t.area_node[:, None]
            err = link_errors(links, t.pi, t.pj, rho_node, psi_node, b_node)
            bound = float(err.sum() / response)
            # a-posteriori estimate: how much the last refinement moved the importance-weighted
            # solution (new leaves compare with the parent they were split from)
            if b_node_prev is None:
                est, change = bound, None
            else:
                # the change of the light the bake points receive (signed: where a split only
                # redistributes a parent's light among its children, the receivers' kernels
                # average it out, as the final gather will)
                bake_patch = 2 * pos_of(bake_root, bake_bary) + bake_side
                change = _change_at_points(t, b, guess_b, direct, rho, bake_patch, bake_in_view)
                point_change.append(change)
                est = solution_part(change)
            b_node_prev = b_node[:t.n_elem]
            estimates.append(est)
            report.iteration(elements=len(h), leaves=len(leaves), links=len(links), rays=caster.rays_cast,
                             estimated_error=est, link_error_bound=bound, response_rb=resp_rb,
                             point_change=point_change[-1] if rnd > 0 else None,
                             response_epsi=resp_epsi,
                             cg_iterations=[s[0] for s in stats_b] + [s[0] for s in stats_p],
                             residual=max([s[1] for s in stats_b + stats_p], default=0.0))
            rep.progress("refine", 0.3 + 0.4 * min(1.0, rnd / MAX_ROUNDS),
                         f"round {rnd}: {len(h)} elements, {len(links)} links, est. error {est:.3g}")
            # refinement adds leaves (element splits) and links (cluster and element splits)
            work = len(leaves) + len(links)
            works.append(work)
            grew = work / max(work_before, 1)
            work_before = work
            # a round that grew the work less than MIN_GROWTH changed the solution less than a
            # full round would: its change counts scaled up to one of MIN_GROWTH (a loose
            # threshold stops after a small round: the Cornell box at 0.04 after one), except
            # after a round a budget cut short (at 48.6k triangles the element budget held rounds
            # below that growth, and ten more rounds met the threshold in 70 % of the bake)
            stretch = 1.0 if cut else max((MIN_GROWTH - 1) / max(grew - 1, 1e-9), 1.0)
            if rnd > 0 and est * stretch <= settings.error_threshold:
                break
            # (not after a round a budget cut short: its small change is the budget's, and the
            # next rounds still move light within it)
            if rnd >= 3 and not cut and est > STALL_SHARE * max(estimates[-3], estimates[-2]):
                report.stop_reason = "estimate stopped falling"
                rep.warn("refine", f"error threshold {settings.error_threshold:g} not reached: the estimate went "
                                   f"{estimates[-3]:.3g}, {estimates[-2]:.3g} -> {est:.3g} over two rounds (sampling "
                                   "noise, which more rounds do not reduce)")
                break
            need = work_to_threshold(estimates[-3:], works[-3:], settings.error_threshold) if rnd >= 3 else 1.0
            if not cut and need > SLOW_WORK:
                report.stop_reason = "estimate falls too slowly"
                rep.warn("refine", f"error threshold {settings.error_threshold:g} not reached: the estimate went "
                                   f"{estimates[-3]:.3g}, {estimates[-2]:.3g} -> {est:.3g} while the work grew "
                                   f"{works[-1] / works[-3]:.1f}x; at that rate the threshold needs about "
                                   f"{min(need, 1e6):.3g}x the work of this round")
                break
            if rnd == MAX_ROUNDS:
                report.stop_reason = "round limit reached"
                break
            if settings.time_limit and time.perf_counter() - t0 > settings.time_limit:
                report.stop_reason = "time limit"
                break
            if len(links) == 0:  # nothing exchanges light: no refinement to do
                report.stop_reason = "no links to refine"
                break
            # a falling threshold: 4x lower each round, and at least the worst fifth of the links
            # (cluster links split into few, so rounds must refine enough to be worth a solve)
            top = np.percentile(err, 100 * (1 - REFINE_SHARE))
            eps = top if eps is None else min(eps / 4, top)
            chosen = np.flatnonzero((err > eps) & (err > 0))
            room = max_elements - len(h)
            cut = False  # did a budget trim this round's refinement?
            if room < 4:
                budget_hit = True
                break
            chosen = chosen[np.argsort(-err[chosen])]
            can, split_i = split_plan(h, clusters, links, chosen, total_area)
            splits = new_elements(h, links, chosen, can, split_i)
            grows = np.flatnonzero(splits >= 0)
            uniq, first = np.unique(splits[grows], return_index=True)
            if 4 * len(uniq) > room:  # keep the worst links whose splits fit in the budget
                rank = np.empty(len(uniq), dtype=np.int64)
                rank[np.argsort(first)] = np.arange(len(uniq))
                fits = np.ones(len(chosen), dtype=bool)
                fits[grows] = rank[np.searchsorted(uniq, splits[grows])] < room // 4
                chosen, can, split_i = chosen[fits], can[fits], split_i[fits]
                budget_hit = cut = True
            # a split replaces a link by up to four: keep the worst that fit in the link budget
            link_room = (max_links - len(links)) // 3
            if len(chosen) > link_room:
                chosen, can, split_i = (x[:max(link_room, 0)] for x in (chosen, can, split_i))
                links_full = cut = True
                if len(chosen) == 0:
                    break
            new, keep, fresh = refine(h, clusters, links, chosen, caster, rng, total_area, rep, (can, split_i))
            if keep.all():
                report.stop_reason = "converged at minimum element size"
                break
            links = links.take(keep)
            links.extend(new)
            direct = np.concatenate([direct, element_direct(fresh)])
            escape = np.concatenate([escape, element_escape(fresh)])
        if budget_hit:
            report.stop_reason = "element budget reached"
            rep.warn("refine", f"element budget of {max_elements} reached")
        if links_full:
            report.stop_reason = "link budget reached" if not budget_hit else "element and link budgets reached"
            rep.warn("refine", f"link budget of {max_links} reached")
        # the rounds' solves stopped at ROUND_TOLERANCE: polish the last one (its response pair
        # is the report's, equal to 1e-6)
        # (importance from its own loose solution on this hierarchy, not from the round before)
        b, psi, stats_b, stats_p, resp_rb, resp_epsi = _dual_solve(t, rho, emitted, r, b, TOLERANCE, rep.check,
                                                                   caster.threads, psi)
        report.iterations[-1].update(response_rb=resp_rb, response_epsi=resp_epsi,
                                     residual=max([x[1] for x in stats_b + stats_p], default=0.0))
        report.iterations[-1]["cg_iterations"] += [x[0] for x in stats_b] + [x[0] for x in stats_p]
        report.add_stage("refine")
        # the links are not needed past here: the gather's peak is then its own
        t.finish(b)
        n_links, links, err, keep, new = len(links), None, None, None, None

        # final gather at the bake points
        rep.status("gather", f"final gather at {len(points.positions)} points", 0.7)
        face_ends = _face_ends(v, tris_all)
        res = _reconstruct(points, tris_all, v, to_kept, rho_all, emit_all, face_ends, h, t, b, psi, direct,
                           hits is not None, clusters,
                           lights, env, caster, rng, channels, rep, report, view=view,
                           estimate={"solution": solution_part(change) if change is not None else bound,
                                     "in_view": in_view, "average_corners": settings.average_corners})
        report.add_stage("gather")
    finally:
        caster.close()
    report.finish(caster, h, n_links)
    rep.emit("DONE", "done", f"baked {len(points.positions)} points in {report.total_seconds():.2f} s", 1.0)
    report.warnings = list(rep.warnings)
    solution = Solution(world_scene, settings, v, tris_all, to_kept, rho_all, emit_all, face_ends, h, t, b, psi, direct,
                        hits is not None, clusters, lights, env, channels, split, frame, view)
    combined, lighting = (np.where(broken[:, None], 0.0, x) for x in res)
    return BakeResult(combined, lighting, report.as_dict(), h, solution)


def _first_shot(h, kept_to_all, rho_all, emit_all, lights, env, caster, rng, channels, rep):
    """first_shot for gather_irradiance, or None when nothing emits: rho x the irradiance from
    emitting faces, lights and world at the corners of element patches (2 element + side),
    gathered when first asked for (only leaves the final gather splits near a point are).
    Each part of the gather has a cache and a generator of its own, kept from one gather to
    the next, so what a part finds does not depend on what another did first."""
    emit_root = np.pi * emit_all[kept_to_all[h.root]][:, :channels]
    if emit_root.max(initial=0.0) <= 0 and not lights and env.max() <= 0:
        return None
    emit_node = np.repeat(emit_root, 2, axis=0)
    seed = int(rng.integers(2 ** 63))
    parts = {}

    def part(k):
        if k not in parts:
            parts[k] = _FirstShotCache(2 * len(h), channels, np.random.default_rng([seed, k]))
        cache = parts[k]

        def first_shot(patch):
            need = cache.missing(patch)
            if len(need):
                e, side = need // 2, need % 2
                n_s = np.repeat(h.normal[e] * (1.0 - 2.0 * side)[:, None], 3, axis=0)
                corners = h.tri[e] + (h.tri[e].mean(axis=1, keepdims=True) - h.tri[e]) * CORNER_INSET
                at = corners.reshape(-1, 3) + n_s * caster.offset
                irr = gather_irradiance(at, n_s, h, emit_node, caster, cache.rng, rep)
                if lights or env.max() > 0:
                    irr += lightmod.direct_irradiance(at, n_s, lights, env, caster, cache.rng, ELEMENT_LIGHT_SAMPLES,
                                                      rep)[:, :channels]
                cache.add(need, rho_all[kept_to_all[h.root[e]]][:, None, :channels] * irr.reshape(len(e), 3, channels))
            return cache.get(patch)

        return first_shot

    return part


class _FirstShotCache:
    """(3, C) values for some of n patches: a slot per patch, values in a growing array (a
    dense (n, 3, C) array per part would be 4 x 29 MB at 200k elements)."""

    def __init__(self, n, channels, rng):
        self.slot = np.full(n, -1, dtype=np.int32)
        self.values = np.zeros((64, 3, channels))
        self.used = 0
        self.rng = rng

    def missing(self, patch):
        return np.unique(patch[self.slot[patch] < 0])

    def add(self, patch, values):
        end = self.used + len(patch)
        if end > len(self.values):
            grown = np.zeros((max(end, 2 * len(self.values)),) + self.values.shape[1:])
            grown[:self.used] = self.values[:self.used]
            self.values = grown
        self.values[self.used:end] = values
        self.slot[patch] = np.arange(self.used, end, dtype=np.int32)
        self.used = end

    def get(self, patch):
        return self.values[self.slot[patch]]


def _trapped_by_emitters(h: Hierarchy, trapped: np.ndarray, emit: np.ndarray, pairs: int = 1 << 22) -> np.ndarray:
    """(2 roots,) bool: the trapped root sides (patch_groups) within reach of an emitting root
    triangle (centroids nearer than the two sizes): the ceiling over a lamp, not the floor
    inside a box, which is dark however it is linked. At most `pairs` side-emitter pairs at once
    (an emissive mesh can have thousands of triangles)."""
    out = np.zeros_like(trapped)
    sides = np.flatnonzero(trapped)
    emitters = np.flatnonzero(emit.max(axis=1) > 0)
    if len(emitters) == 0:
        return out
    block = max(1, pairs // len(emitters))
    for a in range(0, len(sides), block):
        s = sides[a:a + block]
        d = h.centroid[s // 2][:, None] - h.centroid[emitters][None]
        reach = h.size[s // 2][:, None] + h.size[emitters][None]
        out[s] = (np.einsum("tec,tec->te", d, d) < reach * reach).any(axis=1)
    return out


def _plain_corners(first, key, pos_in, nrm_in, on, h, clusters, caster):
    """(U,) for each bake point first (U,) of the corner key (position, normal, face direction)
    the point it is gathered as: the corners of one vertex are one point where they would gather
    the same light, with the same position and normal, all on kept faces and no surface off their
    plane within corners.TOUCH of the scene diagonal (the corners sit 1e-5 of it apart, inside
    their own faces). A vertex of a flat face is 3.4 corners on average on the Cornell box; at a
    block's foot or a room's edge they stay apart."""
    _, rep_of, group = np.unique(key[first, :6], axis=0, return_index=True, return_inverse=True)
    group = group.reshape(-1)
    size = np.bincount(group)
    whole = np.bincount(group, weights=on, minlength=len(size)) == size
    check = np.flatnonzero((size > 1) & whole)
    rep = np.arange(len(first))
    if len(check):
        at = first[rep_of[check]]
        near = faces_near(pos_in[at], nrm_in[at], h, clusters, corners.TOUCH * caster.diagonal, 1e-6 * caster.diagonal)
        plain = np.zeros(len(size), dtype=bool)
        plain[check[~near]] = True
        rep = np.where(plain[group], rep_of[group], rep)
    return rep


def _reconstruct(points, tris_all, v, to_kept, rho_all, emit_all, face_ends, h, t, b, psi, direct, use_imp, clusters,
                 lights, env, caster, rng, channels, rep, report, view: View | None = None, estimate=None):
    """(combined, lighting) at the points; with estimate ({"solution": the solution part of the
    estimate, "in_view": (2 roots,) bool or None}) also report.estimate (solver.estimate);
    with a view (importance on) the final gather runs only where it says."""
    pos_in = np.asarray(points.positions, dtype=np.float64).reshape(-1, 3)
    nrm_in = np.asarray(points.normals, dtype=np.float64).reshape(-1, 3)
    tri_in = np.asarray(points.triangles, dtype=np.int64).reshape(-1)
    n_all = len(pos_in)
    lighting = np.zeros((n_all, 3))
    combined = np.zeros((n_all, 3))
    if n_all == 0:
        return combined, lighting
    nrm_in = nrm_in / np.maximum(np.linalg.norm(nrm_in, axis=1, keepdims=True), 1e-300)
    # corners are gathered from just inside their own face (see the nudge below), so only
    # corners with the same position, normal and face direction are one point: where a block
    # stands on the floor, the corners under it and beside it differ, as in Cycles
    safe = np.clip(tri_in, 0, len(tris_all) - 1)
    toward = v[tris_all[safe]].mean(axis=1) - pos_in
    toward /= np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-300)
    key = np.round(np.concatenate([pos_in / caster.diagonal * 1e7, nrm_in * 1e6, toward * 1e3],
                                  axis=1)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    pos, nrm, tri = pos_in[first], nrm_in[first], tri_in[first]
    k = to_kept[np.clip(tri, 0, len(to_kept) - 1)]
    k = np.where(tri >= 0, k, -1)
    # a point is gathered unless its face side has zero importance or (importance on) no camera looks at it
    leaf_patch = np.full(len(pos), -1)
    side_of = np.zeros(len(pos), dtype=np.int64)
    psi_zero = np.zeros(len(pos), dtype=bool)
    on = k >= 0
    if on.any():
        leaf = h.locate(k[on], _unit_bary(barycentric(v[tris_all[to_kept >= 0][k[on]]], pos[on])))
        lpos = np.full(len(h), -1)
        lpos[t.leaves] = np.arange(len(t.leaves))
        side = (np.einsum("nc,nc->n", nrm[on], h.normal[leaf]) < 0).astype(np.int64)
        leaf_patch[on] = 2 * lpos[leaf] + side
        side_of[on] = side
        if use_imp:
            # importance of the point's input-triangle side, not of its leaf: a leaf too small to
            # catch a camera ray (and lit by no reflection) has zero importance yet is in view
            psi_zero[on] = t.pull_sum(psi.max(axis=1))[2 * k[on] + side] <= 0
    seen = None if view is None else seen_points(view.cameras, caster, pos, nrm)  # by the points themselves
    unseen = np.zeros(len(pos), dtype=bool)
    if view is not None and not view.gather_unseen:
        unseen = ~view.looks_at(np.where(on, 2 * k + side_of, -1), seen)
    gather = ~psi_zero & ~unseen
    # the hierarchy's value where a point is not gathered
    element_irr = np.zeros((len(pos), channels))
    element_irr[on] = (t.solved_irradiance + direct[t.leaves].reshape(-1, channels))[leaf_patch[on]]
    corners_in = np.ones(len(pos), dtype=np.int64)  # the bake points a point stands for
    kept, merged = np.unique(_plain_corners(first, key, pos_in, nrm_in, on, h, clusters, caster), return_inverse=True)
    report.gather_points["bake_points"] += len(pos)
    report.gather_points["merged_points"] += len(kept)
    if len(kept) < len(pos):
        # a merged point is gathered if any of its corners would be, and otherwise takes their mean
        gather = np.bincount(merged, weights=gather, minlength=len(kept)) > 0
        psi_zero = np.bincount(merged, weights=~psi_zero, minlength=len(kept)) == 0
        element_irr = np.stack([np.bincount(merged, weights=element_irr[:, c]) for c in range(channels)], 1) \
            / np.bincount(merged)[:, None]
        corners_in = np.bincount(merged)
        first, inverse = first[kept], merged[inverse]
        pos, nrm, tri, k, leaf_patch, side_of, on = (x[kept] for x in (pos, nrm, tri, k, leaf_patch, side_of, on))
        seen = None if seen is None else seen[kept]
    # the position of each point: a vertex's corners there are averaged into its colour (POINT domain)
    at = np.unique(np.round(pos / caster.diagonal * 1e7).astype(np.int64), axis=0, return_inverse=True)[1].reshape(-1)
    if use_imp:
        # if the camera needs any corner of a vertex, gather them all
        gather = (np.bincount(at, weights=gather, minlength=len(pos)) > 0)[at]
    n_zero, n_unseen = int((~gather & psi_zero).sum()), int((~gather & ~psi_zero).sum())
    if n_zero:
        report.skip("gather", f"{n_zero} bake points have zero importance: element values used, no gather")
    if n_unseen:
        report.skip("gather", f"{n_unseen} bake points no camera sees: element values used, no gather "
                              "(Settings.gather_unseen gathers them too)")
    # nudge into the face and off it, so points on edges see neighbouring faces from inside
    p = _nudge(pos, tri, on, v, tris_all, face_ends, caster) + nrm * caster.offset
    irr = np.zeros((len(pos), channels))
    g = np.flatnonzero(gather)
    b_node = np.stack([t.pull(b[:, c]) for c in range(channels)], 1)

    kept_to_all = np.flatnonzero(to_kept >= 0)
    first_shot = _first_shot(h, kept_to_all, rho_all, emit_all, lights, env, caster, rng, channels, rep)

    # the gather's parts are slabs across the gathered points' longest extent, the same slabs in
    # every gather (points, partners, the estimate's second gather), so each part's first-shot
    # cache holds what its points need
    spread = p[g] if len(g) else p
    axis = int(np.argmax(np.ptp(spread, axis=0))) if len(spread) else 0
    edges = np.quantile(spread[:, axis], np.arange(1, PARTS) / PARTS) if len(spread) else np.zeros(PARTS - 1)

    def gathered(at, normals, gen, on_progress=None, touches=None, stands_for=None):
        """(len(at), C) irradiance at positions `at`: the hierarchy's light and the lights'. A point
        that stands_for several merged corners casts that many times the shadow rays and light
        samples, as the corners' own gathers would have (the traversal and its form factors, most
        of a gather's time, are done once)."""
        times = None if stands_for is None else np.minimum(stands_for, MAX_SAMPLE_TIMES)
        e = gather_irradiance(at, normals, h, b_node, caster, gen, rep, on_progress, clusters, touches, first_shot,
                              np.searchsorted(edges, at[:, axis], side="right"), times)
        if lights or env.max() > 0:
            times = np.ones(len(at), dtype=np.int64) if times is None else times
            for m in np.unique(times):
                w = np.flatnonzero(times == m)
                e[w] += lightmod.direct_irradiance(at[w], normals[w], lights, env, caster, gen, POINT_LIGHT_SAMPLES * m,
                                                   rep)[:, :channels]
        return e

    def face_values(tri_ids):
        return rho_all[tri_ids][:, :channels], emit_all[tri_ids][:, :channels]

    def gathered_at_edges(ids, gen, on_progress=None, count=False):
        """gathered() at points ids, with points at concave edges solved with the faces they touch
        (solver.corners); count: add them to the report."""
        found = []
        e = gathered(p[ids], nrm[ids], gen, on_progress, found, corners_in[ids])
        touches = corners.Touch.join(found, channels)
        if len(touches.point) == 0:
            return e

        def partners(where, inside, element, side):
            tri_ids = kept_to_all[h.root[element]]
            n_q = h.normal[element] * (1.0 - 2.0 * side)[:, None]
            # the partner's own sample place: just inside its triangle, toward `inside`
            span = np.linalg.norm(inside - where, axis=1, keepdims=True)
            w = where + (inside - where) * np.minimum(1e-5 * caster.diagonal / np.maximum(span, 1e-300), 0.5)
            q = _nudge(w, tri_ids, np.ones(len(w), bool), v, tris_all, face_ends, caster) + n_q * caster.offset
            # a partner at a point just gathered reuses that point's value and touches instead of
            # gathering again
            same = _reusable(where, tri_ids, n_q, q, pos[ids], tri[ids], nrm[ids], p[ids], caster)
            reuse, fresh = np.flatnonzero(same >= 0), np.flatnonzero(same < 0)
            q[reuse] = p[ids][same[reuse]]
            n_q[reuse] = nrm[ids][same[reuse]]
            q_e = e[np.maximum(same, 0)].copy()
            q_found = []
            q_e[fresh] = gathered(q[fresh], n_q[fresh], gen, None, q_found)
            q_touch = corners.Touch.join(q_found, channels)
            q_touch.point = fresh[q_touch.point]
            q_touch = corners.Touch.join([q_touch, touches.of_points(same[reuse], reuse)], channels)
            if count:
                report.edge_points["partners"] += len(q)
                report.edge_points["reused"] += len(reuse)
            return (q_e, *face_values(tri_ids), q, n_q, q_touch)

        if count:
            report.edge_points["points"] += len(np.unique(touches.point))
        rho_p, emit_p = (np.where((tri[ids] >= 0)[:, None], x, 0.0) for x in face_values(np.clip(tri[ids], 0, None)))
        return corners.couple(e, rho_p, emit_p, p[ids], nrm[ids], touches, h, partners,
                              corners.TOUCH * caster.diagonal)

    if len(g):
        irr[g] = gathered_at_edges(g, rng, lambda f: rep.progress("gather", 0.7 + 0.25 * f), count=True)
    s = np.flatnonzero(~gather)
    if len(s):
        irr[s] = element_irr[s]
    irr = np.maximum(irr, 0.0)

    def rgb(x):
        return np.repeat(x, 3, axis=1) if channels == 1 else x

    lit = rgb(irr) / np.pi
    safe_tri = np.clip(tri, 0, None)
    rho_p = np.where((tri >= 0)[:, None], rho_all[safe_tri], 0.0)
    emit_p = np.where((tri >= 0)[:, None], emit_all[safe_tri], 0.0)
    comb = emit_p + rho_p * lit
    if estimate is not None:
        # the points the estimate is for: gathered, on a face side a camera sees, and seen by it
        # themselves (the benchmarks' in-view set; if none is, the face sides'). A vertex hidden on
        # a seen face (the ceiling right over a lamp 1 cm under it) is baked, as the face's visible
        # part interpolates it, but would dominate a relative RMS: in the two rooms it held 89 % of
        # the squared light and put the noise part at 0.04 %, where the gather's spread at the seen
        # vertices is 0.19 %
        sel = g[leaf_patch[g] >= 0]
        if estimate.get("in_view") is not None:
            on_side = estimate["in_view"][2 * k[sel] + side_of[sel]]
            both = on_side if seen is None else on_side & seen[sel]
            sel = sel[both if both.any() else on_side]
        twice = pick(sel, rng)
        again = gathered_at_edges(twice, np.random.default_rng(rng.integers(2 ** 63))) if len(twice) else np.zeros((0, channels))
        share = energy = None
        if estimate.get("average_corners"):
            share, energy = _corner_shares(at, inverse, rho_p * lit, sel)
            share = share[twice]
        report.estimate = point_error(rho_p[twice] * lit[twice], rho_p[twice] * rgb(np.maximum(again, 0.0)) / np.pi,
                                      estimate["solution"], len(sel), share, energy)
    return comb[inverse], lit[inverse]
